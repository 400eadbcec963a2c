//! The figures a run reports (being written).
