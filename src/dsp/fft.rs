//! Planned FFTs with reused scratch: one [`FftEngine`] per analysis thread keeps the
//! rustfft/realfft plans (cached by length) and one scratch buffer, so that the hot path
//! allocates nothing once every length has been seen.

use realfft::RealFftPlanner;
use rustfft::num_complex::Complex32;
use rustfft::{FftDirection, FftPlanner};

/// Direction of a complex transform.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// e^{-i2πkn/N}: time to frequency.
    Forward,
    /// e^{+i2πkn/N}, unnormalised: frequency to time.
    Inverse,
}

/// Cached FFT plans and scratch. Not `Sync`: give each thread its own.
pub struct FftEngine {
    real: RealFftPlanner<f32>,
    complex: FftPlanner<f32>,
    scratch: Vec<Complex32>,
    transforms: u64,
    log: Option<Vec<Transform>>,
}

/// One transform as performed, for [`FftEngine::start_log`]: what a benchmark replays to
/// time the bare FFTs of an analysis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transform {
    /// Real forward of this length.
    Real(usize),
    /// Real inverse of this length.
    RealInverse(usize),
    /// Complex of this length.
    Complex(usize, Direction),
}

impl Default for FftEngine {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for FftEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FftEngine")
            .field("scratch_len", &self.scratch.len())
            .field("transforms", &self.transforms)
            .finish()
    }
}

impl FftEngine {
    /// An engine with no plans yet.
    pub fn new() -> Self {
        FftEngine {
            real: RealFftPlanner::new(),
            complex: FftPlanner::new(),
            scratch: Vec::new(),
            transforms: 0,
            log: None,
        }
    }

    /// Transforms performed so far (used to relate analysis time to FFT time).
    pub fn transforms(&self) -> u64 {
        self.transforms
    }

    /// Starts recording every transform performed (allocates; for benchmarks).
    pub fn start_log(&mut self) {
        self.log = Some(Vec::new());
    }

    /// Stops recording and returns the transforms performed since [`Self::start_log`].
    pub fn take_log(&mut self) -> Vec<Transform> {
        self.log.take().unwrap_or_default()
    }

    fn note(&mut self, t: Transform) {
        self.transforms += 1;
        if let Some(log) = &mut self.log {
            log.push(t);
        }
    }

    fn scratch(&mut self, len: usize) -> &mut [Complex32] {
        if self.scratch.len() < len {
            self.scratch.resize(len, Complex32::new(0.0, 0.0));
        }
        &mut self.scratch[..len]
    }

    /// Real-to-complex forward transform, unnormalised. `input` (length N) is used as
    /// scratch and left in an unspecified state; `output` has length N/2 + 1.
    ///
    /// # Panics
    /// If `output.len() != input.len() / 2 + 1`.
    pub fn rfft(&mut self, input: &mut [f32], output: &mut [Complex32]) {
        let plan = self.real.plan_fft_forward(input.len());
        let need = plan.get_scratch_len();
        let scratch = self.scratch(need);
        plan.process_with_scratch(input, output, scratch)
            .expect("rfft: output length must be N/2 + 1");
        self.note(Transform::Real(input.len()));
    }

    /// Complex-to-real inverse transform, unnormalised (the result is N times the
    /// signal). `input` (length N/2 + 1) is used as scratch; its imaginary parts at DC and
    /// Nyquist are ignored.
    ///
    /// # Panics
    /// If `input.len() != output.len() / 2 + 1`.
    pub fn irfft(&mut self, input: &mut [Complex32], output: &mut [f32]) {
        let plan = self.real.plan_fft_inverse(output.len());
        input[0].im = 0.0;
        if output.len().is_multiple_of(2)
            && let Some(last) = input.last_mut()
        {
            last.im = 0.0;
        }
        let need = plan.get_scratch_len();
        let scratch = self.scratch(need);
        plan.process_with_scratch(input, output, scratch)
            .expect("irfft: input length must be N/2 + 1");
        self.note(Transform::RealInverse(output.len()));
    }

    /// In-place complex transform, unnormalised.
    pub fn cfft(&mut self, buf: &mut [Complex32], direction: Direction) {
        let dir = match direction {
            Direction::Forward => FftDirection::Forward,
            Direction::Inverse => FftDirection::Inverse,
        };
        let plan = self.complex.plan_fft(buf.len(), dir);
        let need = plan.get_inplace_scratch_len();
        let scratch = self.scratch(need);
        plan.process_with_scratch(buf, scratch);
        self.note(Transform::Complex(buf.len(), direction));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::test_util::{Lcg, naive_dft};

    #[test]
    fn rfft_matches_naive_dft() {
        let mut rng = Lcg::new(7);
        let mut fft = FftEngine::new();
        for n in [8usize, 60, 256, 1000] {
            let x: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
            let want = naive_dft(&x);
            let mut input = x.clone();
            let mut out = vec![Complex32::new(0.0, 0.0); n / 2 + 1];
            fft.rfft(&mut input, &mut out);
            let scale = (n as f64).sqrt();
            for (k, (a, b)) in out.iter().zip(&want).enumerate() {
                let err = ((a.re as f64 - b.0).powi(2) + (a.im as f64 - b.1).powi(2)).sqrt();
                assert!(err < 1e-4 * scale, "n={n} k={k} err={err}");
            }
        }
    }

    #[test]
    fn inverse_undoes_forward() {
        let mut rng = Lcg::new(3);
        let mut fft = FftEngine::new();
        let n = 512;
        let x: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
        let mut input = x.clone();
        let mut spec = vec![Complex32::new(0.0, 0.0); n / 2 + 1];
        fft.rfft(&mut input, &mut spec);
        let mut back = vec![0.0f32; n];
        fft.irfft(&mut spec, &mut back);
        for (a, b) in x.iter().zip(&back) {
            assert!((a - b / n as f32).abs() < 1e-5);
        }
        let mut c: Vec<Complex32> = x.iter().map(|&v| Complex32::new(v, -v)).collect();
        fft.cfft(&mut c, Direction::Forward);
        fft.cfft(&mut c, Direction::Inverse);
        for (a, b) in x.iter().zip(&c) {
            assert!((a - b.re / n as f32).abs() < 1e-5 && (a + b.im / n as f32).abs() < 1e-5);
        }
    }
}
