//! Signal processing for vibration analysis: planned FFTs with reused scratch, the
//! amplitude-corrected Hann spectrum, the analytic signal, cepstrum pre-whitening,
//! discrete/random separation, the squared envelope spectrum of a band, the fast
//! kurtogram, time-domain statistics, peak search with interpolation, integration to
//! velocity, and anti-alias decimation and resampling.
//!
//! Core module: pure and synchronous; depends on rustfft, realfft and bytemuck (to view
//! a real block as complex pairs without `unsafe`) only. Samples are `f32` (what sensors
//! deliver and what the FFTs run fastest on); long sums are `f64`, joined from short
//! blocks summed in `f32` lanes.

pub mod drs;
pub mod envelope;
pub mod fft;
pub mod kurtogram;
pub mod peaks;
pub mod resample;
pub mod spectrum;
pub mod stats;

pub use envelope::{Band, EnvelopeSpectrum, Whitened};
pub use fft::{Direction, FftEngine, Transform};
pub use kurtogram::{Kurtogram, KurtogramCell};
pub use stats::TimeStats;

pub use rustfft::num_complex::Complex32;

/// Small deterministic helpers for the tests of this module and its callers.
#[doc(hidden)]
pub mod test_util {
    use crate::rng::Rng;

    /// The DFT by its definition, O(N²), in f64: the oracle for the FFT-based code.
    /// Returns bins 0..=N/2 as (re, im).
    pub fn naive_dft(x: &[f32]) -> Vec<(f64, f64)> {
        let n = x.len();
        (0..=n / 2)
            .map(|k| {
                let mut re = 0.0;
                let mut im = 0.0;
                for (i, &v) in x.iter().enumerate() {
                    let ph = -std::f64::consts::TAU * (k * i % n) as f64 / n as f64;
                    re += f64::from(v) * ph.cos();
                    im += f64::from(v) * ph.sin();
                }
                (re, im)
            })
            .collect()
    }

    /// A train of decaying resonance impulses in white noise: impulses every
    /// `1/rep_hz` seconds (with a little jitter), each ringing at `res_hz` with damping
    /// ratio `zeta`, plus Gaussian noise of standard deviation `noise`.
    pub fn impulse_train(
        fs: f64,
        n: usize,
        rep_hz: f64,
        res_hz: f64,
        zeta: f64,
        noise: f64,
        seed: u64,
    ) -> Vec<f32> {
        let mut rng = Rng::new(seed);
        let mut x: Vec<f64> = (0..n).map(|_| noise * rng.normal()).collect();
        let wn = std::f64::consts::TAU * res_hz;
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let ring = ((8.0 / (zeta * wn)) * fs) as usize;
        let mut t0 = 0.013;
        while ((t0 * fs) as usize) < n {
            let i0 = (t0 * fs) as usize;
            for j in 0..ring.min(n - i0) {
                let t = j as f64 / fs;
                x[i0 + j] += (-zeta * wn * t).exp() * (wd * t).sin();
            }
            t0 += (1.0 + 0.01 * (rng.uniform() - 0.5)) / rep_hz;
        }
        x.into_iter().map(|v| v as f32).collect()
    }
}
