//! Bearing diagnosis from one block of vibration: the defect-line indicators of every
//! family against the local floor of the squared envelope spectrum, the sidebands the
//! fault physics predicts, and a verdict with the evidence that carries it.
//!
//! Core module: pure and synchronous; depends on [`crate::dsp`] and [`crate::bearing`].
//!
//! # The chain, per block
//!
//! 1. **Time statistics** (RMS, peak, crest factor, kurtosis, clipping, quantisation
//!    levels: a block that moves over a few ADC levels only is "no signal", never
//!    "healthy") and the velocity RMS over 10–1000 Hz (the ISO 20816 band), integrated in
//!    the frequency domain.
//! 2. **Cepstrum pre-whitening** of the whole block (X/|X|): shaft, gear and coupling
//!    lines no longer beat in the envelope. A healthy CWRU record's raw envelope shows a
//!    line at 5.41x shaft speed, right on the 6205's BPFI, made by such beats.
//! 3. **The fast kurtogram** (J. Antoni, "Fast computation of the kurtogram for the
//!    detection of transient faults", Mechanical Systems and Signal Processing 21, 2007;
//!    the 1/3-binary tree) on the whitened spectrum, over the bands wide enough to hold
//!    three BPFI harmonics with their 1x sidebands; each band's spectral kurtosis is the
//!    median over eight sub-blocks, so that one isolated knock cannot win.
//! 4. **The squared envelope spectrum** (Welch, Hann, 50 % overlap) of three candidate
//!    bands: the whole whitened band, the kurtogram's best band, and its best band
//!    elsewhere. A narrow candidate starts above the highest line the spectrum is searched
//!    for: a band that holds the defect and shaft lines themselves demodulates their beats
//!    (two lines f1, f2 in the band put a line at |f1 − f2| in its envelope).
//! 5. **Lines and their evidence** ([`lines`], [`evidence`]). Each family's fundamental
//!    is searched within the slip tolerance (±2 %), at least 1.5 bins but never more than
//!    the slip plus half a bin (at an FTF near 12 Hz in a 1.35 Hz bin, 1.5 bins would be
//!    ±17 %); its harmonics and sidebands (BPFI ± 1x, 2xBSF ± FTF) are then searched where
//!    the fundamental was found. A line's strength is its evidence against the local floor,
//!    −log10 of the probability that the floor alone puts such a peak in that window; a
//!    line counts when that probability, times every line and band tried, is below the
//!    false-alarm rate (10⁻³ by default).
//! 6. **The verdict** ([`verdict`]). A class scores only when it shows a family: its
//!    fundamental; or the fundamental found under the threshold with both its modulation
//!    sidebands significant (three lines at their predicted places that noise does not
//!    make together); or two carriers. A sideband counts only beside a carrier that can
//!    carry it (a modulation sideband is the carrier times a Fourier coefficient of a
//!    non-negative modulation, so never more than 6 dB over it). Lines on a shaft harmonic
//!    prove nothing, and neither do lines that the kinematics put within a bin of one
//!    (the 6203's BSF at 1.994x) unless they carry both their modulation sidebands. The
//!    winner's comb (carriers with ±1…4x and ±FTF, ±2FTF sidebands) explains away the
//!    lines other classes share with it (for the 6205: 3·BPFO ≈ 2·BPFI, 9·FTF = BPFO). If
//!    another class keeps a quarter of the winner's score, or a stronger envelope line in
//!    any band matches no family, the verdict is "abnormal, no defect family", with those
//!    lines named. A ball verdict needs its spin series (2xBSF, two of its harmonics, or a
//!    harmonic with an FTF sideband), or an FTF family of two lines or more (the load zone
//!    gates a ball's impacts into a pulse-shaped modulation with several FTF harmonics;
//!    one FTF line alone is a wobble at the cage rate). A raw-spectrum line at FTF without
//!    impacts reads as the cage.
//!
//! An honest "abnormal, no defect family" is preferred to a confident wrong class:
//! `tests/accuracy.rs` and `tests/sim_paper.rs` check that no record of the public data
//! sets and no simulated defect record of their surveys is given another defect's class.

pub mod analyzer;
pub mod evidence;
pub mod lines;
pub mod rules;
pub mod speed;
pub mod verdict;

pub use analyzer::{Analyzer, Report, Settings, Speed, Window};
pub use lines::{LineCheck, LineKind};
pub use verdict::{ClassEvidence, FaultClass, Reason, Verdict};
