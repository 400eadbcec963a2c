//! Cepstrum pre-whitening and the squared envelope spectrum (SES) of a band.
//!
//! The whole block is transformed once and whitened, X/|X| (cepstrum pre-whitening: the
//! real cepstrum set to zero except at quefrency 0). That removes the discrete shaft, gear
//! and coupling components that would otherwise beat in the envelope and make lines of
//! their own, and it leaves a stationary signal whose bands the kurtogram and the SES both
//! read without transforming the block again. The SES of a band: the band's bins shifted
//! to baseband and inverse-transformed (twice oversampled, so that squaring does not
//! alias) give the analytic, decimated band signal z; |z|² is cut into Hann segments at
//! 50 % overlap, each less its mean is transformed, and the power is averaged (Welch).
//! Averaging K segments gives each SES bin about 2K/1.056 degrees of freedom under noise
//! (Welch's result for a Hann window at 50 % overlap), which [`crate::diagnosis`] uses to
//! turn a peak into a probability.

use super::fft::{Direction, FftEngine};
use super::spectrum::hann;
use rustfft::num_complex::Complex32;

/// A frequency band, in hertz, with the kurtogram cell it came from.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Band {
    /// Lower edge, Hz.
    pub lo_hz: f64,
    /// Upper edge, Hz.
    pub hi_hz: f64,
    /// Kurtogram level (0, 1, 1.6, 2, 2.6 …); 0 is the full band.
    pub level: f64,
    /// Spectral kurtosis of the band's envelope (0 for Gaussian noise), if computed.
    pub kurtosis: f64,
}

impl Band {
    /// Bandwidth, Hz.
    pub fn width_hz(&self) -> f64 {
        self.hi_hz - self.lo_hz
    }

    /// Centre frequency, Hz.
    pub fn centre_hz(&self) -> f64 {
        0.5 * (self.lo_hz + self.hi_hz)
    }
}

/// The largest power of two not above `n` (1 for 0).
pub fn prev_pow2(n: usize) -> usize {
    if n == 0 {
        1
    } else {
        1 << (usize::BITS - 1 - n.leading_zeros())
    }
}

fn is_smooth(mut n: usize) -> bool {
    if n == 0 {
        return false;
    }
    for p in [2, 3, 5, 7] {
        while n.is_multiple_of(p) {
            n /= p;
        }
    }
    n == 1
}

/// The largest 7-smooth number (2^a·3^b·5^c·7^d, a fast FFT length) not above `n`.
pub fn prev_smooth(n: usize) -> usize {
    (1..=n.max(1)).rev().find(|&m| is_smooth(m)).unwrap_or(1)
}

/// The smallest 7-smooth number not below `n`.
pub fn next_smooth(n: usize) -> usize {
    (n.max(1)..).find(|&m| is_smooth(m)).unwrap_or(n)
}

/// The cepstrum-pre-whitened spectrum of a whole block: X/|X| over the longest fast FFT
/// length that fits in the block (7-smooth; under 1 % shorter than the block for blocks
/// over 10,000 samples), DC and Nyquist zeroed.
#[derive(Debug, Clone)]
pub struct Whitened {
    /// Sample rate, Hz.
    pub fs_hz: f64,
    /// Samples transformed.
    pub n: usize,
    /// n/2 + 1 unit-magnitude bins; bin k is at k·fs/n.
    pub bins: Vec<Complex32>,
    /// |X|² of the block before whitening (rectangular window), bin by bin: what the
    /// velocity RMS reads without transforming again.
    pub raw_power: Vec<f32>,
}

impl Whitened {
    /// Bin spacing, Hz.
    pub fn df_hz(&self) -> f64 {
        self.fs_hz / self.n as f64
    }

    /// RMS of the velocity in `band_hz` of the (acceleration) block, by Parseval on the
    /// raw spectrum, dividing each bin by (2πf)²: the block's unit times seconds.
    pub fn velocity_rms(&self, band_hz: (f64, f64)) -> f64 {
        super::spectrum::velocity_rms_from_power(&self.raw_power, self.n, self.df_hz(), band_hz)
    }
}

/// Whitens a block (see [`Whitened`]). Returns `None` for a block of fewer than 16
/// samples.
pub fn whiten(fft: &mut FftEngine, fs_hz: f64, x: &[f32]) -> Option<Whitened> {
    whiten_reusing(fft, fs_hz, x, &mut Vec::new(), None)
}

/// As [`whiten`], with the transform's input copied into `buf` and the result written
/// into the vectors of `spare` (a `Whitened` no longer needed), so that a caller that
/// whitens block after block allocates nothing.
pub fn whiten_reusing(
    fft: &mut FftEngine,
    fs_hz: f64,
    x: &[f32],
    buf: &mut Vec<f32>,
    spare: Option<Whitened>,
) -> Option<Whitened> {
    if x.len() < 16 {
        return None;
    }
    let n = prev_smooth(x.len());
    buf.clear();
    buf.extend_from_slice(&x[..n]);
    whiten_in_place(fft, fs_hz, buf, spare)
}

/// As [`whiten_reusing`], transforming `x` where it lies: its first 7-smooth length of
/// samples is overwritten with scratch (the rest is left alone), and no copy is made.
pub fn whiten_in_place(
    fft: &mut FftEngine,
    fs_hz: f64,
    x: &mut [f32],
    spare: Option<Whitened>,
) -> Option<Whitened> {
    if x.len() < 16 {
        return None;
    }
    let n = prev_smooth(x.len());
    let x = &mut x[..n];
    let (mut bins, mut raw_power) =
        spare.map_or_else(|| (Vec::new(), Vec::new()), |w| (w.bins, w.raw_power));
    // No mean removal: the mean lands in bin 0 alone (rectangular window), which is
    // zeroed below.
    // Every bin is written by the transform: no need to clear what a spare held.
    bins.resize(n / 2 + 1, Complex32::new(0.0, 0.0));
    fft.rfft(x, &mut bins);
    raw_power.clear();
    raw_power.extend(bins.iter_mut().map(|c| {
        let p = c.norm_sqr();
        let scale = if p > 0.0 { 1.0 / p.sqrt() } else { 0.0 };
        *c *= scale;
        p
    }));
    bins[0] = Complex32::new(0.0, 0.0);
    if n.is_multiple_of(2) {
        let last = bins.len() - 1;
        bins[last] = Complex32::new(0.0, 0.0);
    }
    Some(Whitened {
        fs_hz,
        n,
        bins,
        raw_power,
    })
}

/// The bin range [lo, hi) of a band in a whitened spectrum (never empty, never DC).
pub fn band_bins(w: &Whitened, band: &Band) -> (usize, usize) {
    let df = w.df_hz();
    let m = w.bins.len();
    let lo = ((band.lo_hz / df).round().max(1.0) as usize).min(m - 1);
    let hi = ((band.hi_hz / df).round() as usize).clamp(lo + 1, m);
    (lo, hi)
}

/// How the length of a band's inverse transform is rounded up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FastLen {
    /// The next 7-smooth length: the least padding.
    Smooth,
    /// The next power of two, or three times a power of two when that is shorter: the
    /// fastest transforms (radix 4 and 2, one radix-3 pass) at up to a third more points.
    Radix23,
}

/// The complex envelope of a band: its bins shifted to baseband and inverse-transformed
/// over `oversample` (≥ 1) times as many points (rounded up by `len`), into `z`.
/// Returns the envelope's sample rate, Hz.
pub fn band_envelope(
    fft: &mut FftEngine,
    w: &Whitened,
    band: &Band,
    oversample: f64,
    len: FastLen,
    z: &mut Vec<Complex32>,
) -> f64 {
    let (lo, hi) = band_bins(w, band);
    let want = ((hi - lo) as f64 * oversample.max(1.0)).ceil() as usize;
    let m = match len {
        FastLen::Smooth => next_smooth(want),
        FastLen::Radix23 => {
            let p2 = want.next_power_of_two();
            let p3 = 3 * want.div_ceil(3).next_power_of_two();
            p2.min(p3)
        }
    }
    .max(2);
    z.clear();
    z.extend_from_slice(&w.bins[lo..hi]);
    z.resize(m, Complex32::new(0.0, 0.0));
    fft.cfft(z, Direction::Inverse);
    w.fs_hz * m as f64 / w.n as f64
}

/// A squared envelope spectrum, Welch-averaged over segments of the squared envelope.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EnvelopeSpectrum {
    /// The demodulation band.
    pub band: Band,
    /// Frequency of bin k is k·df_hz.
    pub df_hz: f64,
    /// Mean power per bin over the segments, relative to the squared mean of the squared
    /// envelope (dimensionless: the whitened signal has no unit).
    pub power: Vec<f32>,
    /// Segments averaged.
    pub segments: usize,
    /// Equivalent degrees of freedom of one bin under noise.
    pub dof: f64,
    /// Up to where the SES is exact (no folded content, within the band's reach), Hz.
    pub valid_hz: f64,
    /// Spectral kurtosis of the band's envelope (median over sub-blocks), computed on
    /// the way.
    pub kurtosis: f64,
}

impl EnvelopeSpectrum {
    /// The frequency of bin position `k` (fractional), Hz.
    pub fn freq_hz(&self, k: f64) -> f64 {
        k * self.df_hz
    }

    /// The highest frequency the SES covers, Hz.
    pub fn max_hz(&self) -> f64 {
        self.df_hz * (self.power.len().saturating_sub(1)) as f64
    }
}

/// Work buffers of [`ses`], kept between calls.
#[derive(Debug, Default)]
pub struct SesScratch {
    pub(crate) z: Vec<Complex32>,
    pub(crate) sks: Vec<f64>,
    e: Vec<f32>,
    seg: Vec<f32>,
    spec: Vec<Complex32>,
    /// Hann windows by length (an analysis uses two or three lengths, over and over),
    /// each with its power Σw².
    windows: Vec<(Vec<f32>, f64)>,
}

/// The squared envelope spectrum of `band` of the whitened block `w`, with a bin spacing
/// of about `df_hz` (the nearest power-of-two segment of the envelope; never coarser than
/// the block allows), Hann segments at 50 % overlap, free of aliasing up to `reach_hz`.
///
/// |z|² of a band of width B has content up to B; sampled at o·B, what lies above o·B/2
/// folds back, but the fold reaches down only to (o − 1)·B. So o = 1 + reach/B (at most
/// 2) keeps everything below `reach_hz` exact while a wide band is not oversampled for
/// nothing.
pub fn ses(
    fft: &mut FftEngine,
    w: &Whitened,
    band: Band,
    df_hz: f64,
    reach_hz: f64,
    sc: &mut SesScratch,
) -> EnvelopeSpectrum {
    let width = band.width_hz().max(f64::MIN_POSITIVE);
    let oversample = (1.0 + reach_hz / width).clamp(1.0, 2.0);
    let rate = band_envelope(fft, w, &band, oversample, FastLen::Smooth, &mut sc.z);
    let m = sc.z.len();
    sc.e.clear();
    sc.e.extend(sc.z.iter().map(|c| c.norm_sqr()));
    let kurtosis = super::kurtogram::robust_sk_of_power(&sc.e, &mut sc.sks);
    let want = (rate / df_hz.max(1e-9)).round().max(4.0) as usize;
    let seg_len = want.next_power_of_two().min(prev_pow2(m)).max(4);
    let hop = seg_len / 2;
    let segments = (m - seg_len) / hop + 1;
    let wi = match sc.windows.iter().position(|w| w.0.len() == seg_len) {
        Some(i) => i,
        None => {
            let w = hann(seg_len);
            let power = w.iter().map(|&v| f64::from(v).powi(2)).sum();
            sc.windows.push((w, power));
            sc.windows.len() - 1
        }
    };
    let (win, win_power) = (&sc.windows[wi].0, sc.windows[wi].1);
    // The buffers stay at the longest length seen and lend a prefix: every value of the
    // prefix is written before it is read, so growing them (zero-filling) band after
    // band of a different length would be work for nothing.
    let bins = seg_len / 2 + 1;
    if sc.seg.len() < seg_len {
        sc.seg.resize(seg_len, 0.0);
    }
    if sc.spec.len() < bins {
        sc.spec.resize(bins, Complex32::new(0.0, 0.0));
    }
    let (seg, spec) = (&mut sc.seg[..seg_len], &mut sc.spec[..bins]);
    let total_mean = super::stats::mean(&sc.e);
    let norm = 1.0 / (segments as f64 * win_power * total_mean * total_mean).max(f64::MIN_POSITIVE);
    // The squared envelope less its mean over the whole block: a segment's own mean
    // differs by a slow wobble that the Hann window keeps within the first two bins,
    // below every line tested.
    let m32 = total_mean as f32;
    // The first segment's powers are written (0 + p is p, bit for bit), the others
    // added, and the last one's sum is scaled as it is formed: no zeroed vector and no
    // pass of its own for the normalisation.
    let mut power = Vec::with_capacity(bins);
    for s in 0..segments {
        let part = &sc.e[s * hop..s * hop + seg_len];
        for ((d, &v), &wv) in seg.iter_mut().zip(part).zip(win) {
            *d = (v - m32) * wv;
        }
        fft.rfft(seg, spec);
        let scale = |p: f32| (f64::from(p) * norm) as f32;
        match (s == 0, s + 1 == segments) {
            (true, true) => power.extend(spec.iter().map(|c| scale(c.norm_sqr()))),
            (true, false) => power.extend(spec.iter().map(|c| c.norm_sqr())),
            (false, false) => {
                for (p, c) in power.iter_mut().zip(spec.iter()) {
                    *p += c.norm_sqr();
                }
            }
            (false, true) => {
                for (p, c) in power.iter_mut().zip(spec.iter()) {
                    *p = scale(*p + c.norm_sqr());
                }
            }
        }
    }
    let k = segments as f64;
    EnvelopeSpectrum {
        band,
        df_hz: rate / seg_len as f64,
        power,
        segments,
        dof: if segments > 1 { 2.0 * k / 1.056 } else { 2.0 },
        valid_hz: ((oversample - 1.0) * width).min(width),
        kurtosis,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::test_util::impulse_train;
    use crate::rng::Rng;

    #[test]
    fn whitening_into_spare_vectors_gives_the_same_result() {
        let mut rng = Rng::new(13);
        let mut fft = FftEngine::default();
        let a: Vec<f32> = (0..5000).map(|_| rng.normal() as f32).collect();
        let b: Vec<f32> = (0..3000).map(|_| rng.normal() as f32).collect();
        let mut buf = Vec::new();
        let wa = whiten_reusing(&mut fft, 100.0, &a, &mut buf, None).unwrap();
        let wb = whiten_reusing(&mut fft, 100.0, &b, &mut buf, Some(wa)).unwrap();
        let direct = whiten(&mut fft, 100.0, &b).unwrap();
        assert_eq!(wb.n, direct.n);
        assert_eq!(wb.bins, direct.bins);
        assert_eq!(wb.raw_power, direct.raw_power);
    }

    #[test]
    fn ses_of_an_impulse_train_shows_the_repetition_frequency() {
        let mut fft = FftEngine::new();
        let fs = 12_000.0;
        let x = impulse_train(fs, 120_000, 97.0, 3_000.0, 0.03, 0.3, 1);
        let w = whiten(&mut fft, fs, &x).unwrap();
        let band = Band {
            lo_hz: 2_000.0,
            hi_hz: 4_000.0,
            level: 2.0,
            kurtosis: 0.0,
        };
        let mut sc = SesScratch::default();
        let e = ses(&mut fft, &w, band, 0.75, 2_000.0, &mut sc);
        assert!(
            e.df_hz < 1.0 && e.segments >= 8,
            "df {} K {}",
            e.df_hz,
            e.segments
        );
        let mut scratch = Vec::new();
        for h in 1..=3 {
            let k0 = (97.0 * h as f64 / e.df_hz).round() as usize;
            let peak = e.power[k0 - 3..=k0 + 3]
                .iter()
                .cloned()
                .fold(0.0f32, f32::max);
            let floor = crate::dsp::peaks::median(&e.power[k0 + 10..k0 + 60], &mut scratch);
            assert!(
                peak > 30.0 * floor,
                "harmonic {h}: peak {peak} floor {floor}"
            );
        }
    }

    #[test]
    fn ses_after_a_longer_band_gives_the_same_bits_as_fresh_scratch() {
        // The scratch lends a prefix of buffers left longer (and dirty) by an earlier
        // band: nothing of it may leak into a shorter band's spectrum.
        let mut fft = FftEngine::new();
        let fs = 12_000.0;
        let x = impulse_train(fs, 60_000, 97.0, 3_000.0, 0.03, 0.3, 2);
        let w = whiten(&mut fft, fs, &x).unwrap();
        let band = |lo_hz, hi_hz| Band {
            lo_hz,
            hi_hz,
            level: 2.0,
            kurtosis: 0.0,
        };
        let mut used = SesScratch::default();
        let wide = ses(&mut fft, &w, band(0.0, 6_000.0), 0.5, 2_000.0, &mut used);
        for (b, df) in [
            (band(2_000.0, 4_000.0), 0.75),
            (band(3_000.0, 3_500.0), 2.0),
        ] {
            let again = ses(&mut fft, &w, b, df, 2_000.0, &mut used);
            let fresh = ses(&mut fft, &w, b, df, 2_000.0, &mut SesScratch::default());
            assert!(again.power.len() < wide.power.len());
            assert_eq!(again.segments, fresh.segments);
            let bits =
                |e: &EnvelopeSpectrum| e.power.iter().map(|p| p.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&again), bits(&fresh));
        }
    }

    #[test]
    fn whitened_bins_have_unit_magnitude_and_smooth_length() {
        let mut fft = FftEngine::new();
        let x = impulse_train(10_000.0, 121_265, 50.0, 2_000.0, 0.05, 0.1, 4);
        let w = whiten(&mut fft, 10_000.0, &x).unwrap();
        assert!(
            w.n <= x.len() && w.n as f64 > 0.99 * x.len() as f64,
            "{}",
            w.n
        );
        assert!(is_smooth(w.n));
        for c in &w.bins[1..w.bins.len() - 1] {
            assert!((c.norm() - 1.0).abs() < 1e-4);
        }
    }

    #[test]
    fn velocity_from_the_whitening_transform_matches_the_direct_one() {
        let mut fft = FftEngine::new();
        let (fs, n) = (12_000.0, 120_000usize);
        let x: Vec<f32> = (0..n)
            .map(|i| (9.81 * (std::f64::consts::TAU * 50.0 * i as f64 / fs).sin()) as f32)
            .collect();
        let w = whiten(&mut fft, fs, &x).unwrap();
        let direct = crate::dsp::spectrum::velocity_rms(&mut fft, &x, fs, (10.0, 1000.0));
        let want = 9.81 / (std::f64::consts::TAU * 50.0) / 2f64.sqrt();
        assert!((w.velocity_rms((10.0, 1000.0)) - want).abs() / want < 1e-3);
        assert!((direct - want).abs() / want < 1e-3);
    }

    #[test]
    fn ses_floor_of_noise_is_flat_and_chi_square_like() {
        let mut fft = FftEngine::new();
        let mut rng = Rng::new(21);
        let x: Vec<f32> = (0..120_000).map(|_| rng.normal() as f32).collect();
        let w = whiten(&mut fft, 12_000.0, &x).unwrap();
        let band = Band {
            lo_hz: 0.0,
            hi_hz: 6_000.0,
            level: 0.0,
            kurtosis: 0.0,
        };
        let e = ses(&mut fft, &w, band, 1.0, 6_000.0, &mut SesScratch::default());
        // Mean over [10, 1000] Hz near the mean of the whole (no line, no slope), and the
        // spread matches the degrees of freedom: var/mean² = 2/dof.
        let lo = (10.0 / e.df_hz) as usize;
        let hi = (1000.0 / e.df_hz) as usize;
        let v = &e.power[lo..hi];
        let mean = v.iter().map(|&p| f64::from(p)).sum::<f64>() / v.len() as f64;
        let var = v
            .iter()
            .map(|&p| (f64::from(p) - mean).powi(2))
            .sum::<f64>()
            / v.len() as f64;
        let ratio = var / (mean * mean);
        let want = 2.0 / e.dof;
        assert!(
            (ratio / want - 1.0).abs() < 0.35,
            "var/mean² {ratio} vs 2/dof {want}"
        );
    }
}
