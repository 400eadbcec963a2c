//! Bearing diagnosis from one block of vibration: the defect-line indicators of every
//! family against the local floor of the squared envelope spectrum, the sidebands the
//! fault physics predicts, and a verdict with the evidence that carries it.
//!
//! Core module: pure and synchronous; depends on [`crate::dsp`] and [`crate::bearing`].
//!
//! The chain, per block (DESIGN.md section 4): time statistics and velocity RMS; cepstrum
//! pre-whitening of the whole block; the fast kurtogram over the bands wide enough to
//! hold the widest defect family with its sidebands; the squared envelope spectrum of a
//! few candidate bands (the full whitened band, the kurtogram's best band, and its best
//! band elsewhere); in each, every line of every class tested for evidence against noise
//! ([`evidence`]); the class whose *own* lines (those no other class predicts within the
//! slip tolerance) carry the most evidence wins, when that evidence clears a threshold
//! that accounts for every line and band tried.

pub mod analyzer;
pub mod evidence;
pub mod lines;
pub mod rules;
pub mod speed;
pub mod verdict;

pub use analyzer::{Analyzer, Report, Settings, Speed};
pub use lines::{LineCheck, LineKind};
pub use verdict::{ClassEvidence, FaultClass, Reason, Verdict};
