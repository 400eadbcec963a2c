//! Planned FFTs with reused scratch: one [`FftEngine`] per analysis thread keeps the
//! rustfft/realfft plans (cached by length) and one scratch buffer, so that the hot path
//! allocates nothing once every length has been seen.

use realfft::RealFftPlanner;
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftDirection, FftPlanner};
use std::collections::HashMap;
use std::sync::Arc;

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
    /// Plans of the even-length real forward transform, by length.
    packed: HashMap<usize, PackedReal>,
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
            packed: HashMap::new(),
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
        scratch_of(&mut self.scratch, len)
    }

    /// Real-to-complex forward transform, unnormalised. `input` (length N) is used as
    /// scratch and left in an unspecified state; `output` has length N/2 + 1.
    ///
    /// An even N is transformed as N/2 complex samples (the even samples as real parts,
    /// the odd ones as imaginary parts) by rustfft, and the two interleaved spectra are
    /// separated in `split_packed`: what realfft does, with the separation written so
    /// that it vectorises (realfft's took half as long as the complex FFT before it). An
    /// odd N goes to realfft.
    ///
    /// # Panics
    /// If `output.len() != input.len() / 2 + 1`.
    pub fn rfft(&mut self, input: &mut [f32], output: &mut [Complex32]) {
        let n = input.len();
        assert_eq!(
            output.len(),
            n / 2 + 1,
            "rfft: output length must be N/2 + 1"
        );
        if n >= 4 && n.is_multiple_of(2) {
            let complex = &mut self.complex;
            let plan = self
                .packed
                .entry(n)
                .or_insert_with(|| PackedReal::new(n, complex));
            let scratch = scratch_of(&mut self.scratch, plan.fft.get_outofplace_scratch_len());
            let packed: &mut [Complex32] = bytemuck::cast_slice_mut(input);
            plan.fft
                .process_outofplace_with_scratch(packed, &mut output[..n / 2], scratch);
            split_packed(output, &plan.tw, &plan.tw_rot);
        } else {
            let plan = self.real.plan_fft_forward(n);
            let need = plan.get_scratch_len();
            let scratch = self.scratch(need);
            plan.process_with_scratch(input, output, scratch)
                .expect("rfft: output length must be N/2 + 1");
        }
        self.note(Transform::Real(n));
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

/// The first `len` values of `scratch`, grown when it is shorter.
fn scratch_of(scratch: &mut Vec<Complex32>, len: usize) -> &mut [Complex32] {
    if scratch.len() < len {
        scratch.resize(len, Complex32::new(0.0, 0.0));
    }
    &mut scratch[..len]
}

/// The plan of an even-length real forward transform: the complex FFT of half the length
/// and the twiddles of the separation, w_i = ½·e^{−2πi·i/N} for 1 ≤ i < N/4, laid out as
/// the separation reads them: `tw` holds (Re w_i, Im w_i), `tw_rot` (Im w_i, −Re w_i).
struct PackedReal {
    fft: Arc<dyn Fft<f32>>,
    tw: Vec<f32>,
    tw_rot: Vec<f32>,
}

impl PackedReal {
    fn new(n: usize, planner: &mut FftPlanner<f32>) -> PackedReal {
        let pairs = (n / 2 - 1) / 2;
        let (mut tw, mut tw_rot) = (Vec::with_capacity(2 * pairs), Vec::with_capacity(2 * pairs));
        for i in 1..=pairs {
            let angle = -std::f64::consts::TAU * i as f64 / n as f64;
            let (re, im) = ((0.5 * angle.cos()) as f32, (0.5 * angle.sin()) as f32);
            tw.extend([re, im]);
            tw_rot.extend([im, -re]);
        }
        PackedReal {
            fft: planner.plan_fft_forward(n / 2),
            tw,
            tw_rot,
        }
    }
}

/// Separates the spectrum of a real block of N samples from the FFT Z of its N/2
/// even/odd pairs, held in `out[..N/2]`, into `out[..=N/2]`. With E and O the spectra of
/// the even and the odd samples, Z[k] = E[k] + i·O[k], and
/// X[k] = E[k] + e^{−2πik/N}·O[k], where E[k] = (Z[k] + Z*[N/2−k])/2 and
/// O[k] = (Z[k] − Z*[N/2−k])/(2i). Bins k and N/2 − k are formed together from the same
/// two values a = Z[k], b = Z[N/2 − k]: with s = a + b, d = a − b, h = (Re s, Im d)/2
/// and t = Im s·w_k + Re d·(Im w_k, −Re w_k), X[k] = h + t and X[N/2 − k] = (h − t)*.
fn split_packed(out: &mut [Complex32], tw: &[f32], tw_rot: &[f32]) {
    let half = out.len() - 1;
    let z0 = out[0];
    out[0] = Complex32::new(z0.re + z0.im, 0.0);
    out[half] = Complex32::new(z0.re - z0.im, 0.0);
    let pairs = (half - 1) / 2;
    if half.is_multiple_of(2) {
        // Bin N/4 pairs with itself: X[N/4] = Z*[N/4].
        out[half / 2].im = -out[half / 2].im;
    }
    // out[1..=pairs] pairs with out[half − pairs..half], in reverse, read as plain f32.
    let (low, high) = out.split_at_mut(half - pairs);
    let low: &mut [f32] = bytemuck::cast_slice_mut(&mut low[1..=pairs]);
    let high: &mut [f32] = bytemuck::cast_slice_mut(&mut high[..pairs]);
    let (tw, tw_rot) = (&tw[..2 * pairs], &tw_rot[..2 * pairs]);
    // Two bins at a time, as four lanes (re, im, re, im): the low half forwards, the high
    // half from its end, each of its chunks holding its two bins in the other order.
    let mut lo = low.chunks_exact_mut(4);
    let mut hi = high.rchunks_exact_mut(4);
    let mut w = tw.chunks_exact(4);
    let mut wr = tw_rot.chunks_exact(4);
    for (((l, h), w), r) in (&mut lo).zip(&mut hi).zip(&mut w).zip(&mut wr) {
        let a = [l[0], l[1], l[2], l[3]];
        let b = [h[2], h[3], h[0], h[1]];
        let (x, y) = split_lanes(a, b, [w[0], w[1], w[2], w[3]], [r[0], r[1], r[2], r[3]]);
        l.copy_from_slice(&x);
        h.copy_from_slice(&[y[2], y[3], y[0], y[1]]);
    }
    // An odd number of pairs leaves the last low bin and the first high one.
    let (l, h) = (lo.into_remainder(), hi.into_remainder());
    if l.len() == 2 {
        let (w, r) = (w.remainder(), wr.remainder());
        let (x, y) = split_lanes(
            [l[0], l[1], 0.0, 0.0],
            [h[0], h[1], 0.0, 0.0],
            [w[0], w[1], 0.0, 0.0],
            [r[0], r[1], 0.0, 0.0],
        );
        l.copy_from_slice(&x[..2]);
        h.copy_from_slice(&y[..2]);
    }
}

/// [`split_packed`] for two pairs of bins, lane by lane: `a` the low bins, `b` their
/// partners, `w` and `r` the twiddles and their rotations. Returns the new low bins and
/// the new partners.
#[inline(always)]
fn split_lanes(a: [f32; 4], b: [f32; 4], w: [f32; 4], r: [f32; 4]) -> ([f32; 4], [f32; 4]) {
    let s: [f32; 4] = std::array::from_fn(|i| a[i] + b[i]);
    let d: [f32; 4] = std::array::from_fn(|i| a[i] - b[i]);
    let h = [0.5 * s[0], 0.5 * d[1], 0.5 * s[2], 0.5 * d[3]];
    let si = [s[1], s[1], s[3], s[3]];
    let dr = [d[0], d[0], d[2], d[2]];
    let t: [f32; 4] = std::array::from_fn(|i| si[i] * w[i] + dr[i] * r[i]);
    let x = std::array::from_fn(|i| h[i] + t[i]);
    let sign = [1.0, -1.0, 1.0, -1.0];
    let y = std::array::from_fn(|i| (h[i] - t[i]) * sign[i]);
    (x, y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::test_util::naive_dft;
    use crate::rng::Rng;

    #[test]
    fn rfft_matches_naive_dft() {
        let mut rng = Rng::new(7);
        let mut fft = FftEngine::new();
        // Lengths of 4m and 4m + 2 (the separation's two cases, with an odd and an even
        // number of bin pairs), and odd lengths (realfft's transform).
        for n in [4usize, 6, 8, 10, 15, 18, 60, 99, 256, 998, 1000] {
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
        let mut rng = Rng::new(3);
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
