//! Where samples come from: recordings on disk (MATLAB v5 `.mat`, WAV, CSV).
//!
//! Edge module: may do I/O.

pub mod file;
