//! Discrete/random separation in the frequency domain: the block's spectrum with its
//! discrete components (shaft, gear and electrical lines) brought down to the local noise
//! floor, leaving the random part, where the cyclostationary impacts of a bearing defect
//! lie.
//!
//! Antoni & Randall ("Unsupervised noise cancellation for vibration signals: part II — a
//! novel frequency-domain algorithm", MSSP 2004) separate by the ratio of the spectra of
//! two delayed segments (discrete/random separation, DRS); Smith & Randall (MSSP 2015)
//! use DRS before the fast kurtogram and the squared envelope spectrum (their method 3).
//! This module does something simpler, for three reasons: it needs no extra transform
//! (the block's spectrum, formed for the cepstrum pre-whitening, is edited where it lies),
//! it has no delay or filter length to choose, and its one threshold comes from the
//! false-alarm probability the analysis already works to.
//!
//! A bin is a line when its power stands above ln(bins / false_alarm) times its local
//! floor: under noise each bin's power is exponential (two degrees of freedom), so
//! P(p > t·mean) = e^−t, and over `bins` bins the expected count of false lines is
//! `false_alarm`. Lines are found in the spectrum's Hann view (the rectangular spectrum
//! convolved with [−¼, ½, −¼], no transform), whose sidelobes fall fast, so a strong
//! line's skirts do not raise the floor of its neighbours. The rectangular bins are tested
//! too (a line between bins leaks into its neighbours there, and that leakage is as
//! discrete as the line), against the same floor, rescaled. The floor is the median of
//! the 192 bins around a bin divided by ln 2 (the median of an exponential power is ln 2
//! times its mean): a median ignores the few lines among them. A flagged bin and its two
//! neighbours are brought down to the floor, keeping their phase; nothing is raised. The
//! residual is not whitened: it keeps the spectral shape (the resonances that amplify
//! the impacts), which is what makes it a view other than the whitened one.

use super::envelope::Whitened;
use super::peaks::median_in_place;

/// Bins in the window of the local floor: wide enough that the lines in it (a few per
/// shaft order) stay a minority for the median, narrow enough to follow a resonance
/// (19 Hz at 0.1 Hz bins).
pub const FLOOR_BINS: usize = 192;

/// The floor is re-estimated every this many bins (a median per bin would cost 30 times
/// more and the floor changes little over 32 bins).
const FLOOR_STEP: usize = 32;

/// Mean power of the Hann view over that of the rectangular spectrum for white noise:
/// ¼ + 2·(1/16).
const HANN_POWER: f32 = 0.375;

/// What a separation removed.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Separation {
    /// Bins brought down to the floor.
    pub removed_bins: usize,
    /// Fraction of the block's power (bins 1 to Nyquist) removed.
    pub removed_power_fraction: f64,
    /// A bin was a line above this multiple of its local mean power.
    pub threshold_ratio: f64,
}

/// The random part of the block whose spectrum `w` holds (its whitened bins and raw
/// power): a spectrum with the same length and rate whose `bins` are the block's own
/// (not whitened) less its discrete lines, written into the vectors of `spare`. A
/// `false_alarm` of 0.001 flags, on a block of pure noise, a bin in one block of a
/// thousand.
pub fn separate(
    w: &Whitened,
    false_alarm: f64,
    spare: Option<Whitened>,
    scratch: &mut Vec<f32>,
) -> (Whitened, Separation) {
    let (mut bins, mut power) =
        spare.map_or_else(|| (Vec::new(), Vec::new()), |s| (s.bins, s.raw_power));
    let m = w.bins.len();
    bins.clear();
    bins.extend(w.bins.iter().zip(&w.raw_power).map(|(c, &p)| c * p.sqrt()));
    // The Hann view's power, bins 1..m−1 (the edges are zero in a whitened spectrum).
    power.clear();
    power.resize(m, 0.0);
    for k in 1..m.saturating_sub(1) {
        let h = bins[k] * 0.5 - (bins[k - 1] + bins[k + 1]) * 0.25;
        power[k] = h.norm_sqr();
    }
    let tested = m.saturating_sub(2).max(1);
    // Two tests per bin (Hann view and rectangular).
    let t = (2.0 * tested as f64 / false_alarm).ln();
    let mut floor = vec![0.0f32; m.div_ceil(FLOOR_STEP)];
    for (i, f) in floor.iter_mut().enumerate() {
        let centre = i * FLOOR_STEP + FLOOR_STEP / 2;
        let lo = centre.saturating_sub(FLOOR_BINS / 2).max(1);
        let hi = (lo + FLOOR_BINS).min(m.saturating_sub(1));
        let lo = hi.saturating_sub(FLOOR_BINS).max(1);
        scratch.clear();
        scratch.extend_from_slice(&power[lo..hi.max(lo)]);
        *f = if scratch.is_empty() {
            0.0
        } else {
            median_in_place(scratch) / std::f32::consts::LN_2
        };
    }
    let floor_at = |k: usize| floor[k / FLOOR_STEP];
    let total: f64 = w.raw_power[1..m.saturating_sub(1).max(1)]
        .iter()
        .map(|&p| f64::from(p))
        .sum();
    let mut flagged = vec![false; m];
    for k in 1..m.saturating_sub(1) {
        let f = f64::from(floor_at(k));
        flagged[k] = f > 0.0
            && (f64::from(power[k]) > t * f
                || f64::from(w.raw_power[k]) > t * f / f64::from(HANN_POWER));
    }
    let mut removed_bins = 0usize;
    let mut removed = 0.0f64;
    for k in 1..m.saturating_sub(1) {
        let near = flagged[k] || flagged[k - 1] || flagged[k + 1];
        if !near {
            continue;
        }
        let target = floor_at(k) / HANN_POWER;
        let p = w.raw_power[k];
        if p > target {
            bins[k] = w.bins[k] * target.sqrt();
            removed_bins += 1;
            removed += f64::from(p - target);
        }
    }
    for (p, c) in power.iter_mut().zip(&bins) {
        *p = c.norm_sqr();
    }
    let residual = Whitened {
        fs_hz: w.fs_hz,
        n: w.n,
        bins,
        raw_power: power,
    };
    (
        residual,
        Separation {
            removed_bins,
            removed_power_fraction: if total > 0.0 { removed / total } else { 0.0 },
            threshold_ratio: t,
        },
    )
}

/// A unit-magnitude bin at the phase of `c` (zero stays zero).
#[cfg(test)]
fn phase(c: rustfft::num_complex::Complex32) -> rustfft::num_complex::Complex32 {
    let n = c.norm();
    if n > 0.0 { c / n } else { c }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::envelope::{Band, SesScratch, ses, whiten};
    use crate::dsp::fft::FftEngine;
    use crate::dsp::test_util::impulse_train;
    use crate::rng::Rng;

    const FS: f64 = 12_000.0;

    fn noise(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = Rng::new(seed);
        (0..n).map(|_| rng.normal() as f32).collect()
    }

    fn bin_of(w: &Whitened, hz: f64) -> usize {
        (hz / w.df_hz()).round() as usize
    }

    #[test]
    fn pure_noise_loses_almost_no_bin() {
        let mut fft = FftEngine::new();
        let mut scratch = Vec::new();
        let mut removed = 0;
        for seed in 0..20 {
            let x = noise(120_000, seed);
            let w = whiten(&mut fft, FS, &x).unwrap();
            let (r, s) = separate(&w, 0.001, None, &mut scratch);
            removed += s.removed_bins;
            if s.removed_bins == 0 {
                // Untouched: the block's own bins.
                for k in 1..w.bins.len() - 1 {
                    let want = w.bins[k] * w.raw_power[k].sqrt();
                    assert!((r.bins[k] - want).norm() <= 1e-5 * want.norm().max(1e-9));
                }
            }
        }
        // 20 blocks at a false-alarm rate of 0.001: a flagged bin removes at most three,
        // so even one false line in all of them would be rare.
        assert!(removed <= 3, "{removed} bins removed from pure noise");
    }

    #[test]
    fn a_sine_goes_and_the_impacts_stay() {
        let mut fft = FftEngine::new();
        let n = 120_000;
        let rep = 97.0;
        // Jittered impacts ringing at 3 kHz (random at the ringing frequency), a strong
        // sine at 3,010.3 Hz inside the same band and one at 150 Hz, in noise.
        let imp = impulse_train(FS, n, rep, 3_000.0, 0.05, 0.0, 3);
        let mut rng = Rng::new(9);
        let x: Vec<f32> = imp
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let t = i as f64 / FS;
                let s = 3.0 * (std::f64::consts::TAU * 3_010.3 * t).sin()
                    + 5.0 * (std::f64::consts::TAU * 150.0 * t).sin();
                (f64::from(v) + s + 0.1 * rng.normal()) as f32
            })
            .collect();
        let w = whiten(&mut fft, FS, &x).unwrap();
        let (r, s) = separate(&w, 0.001, None, &mut Vec::new());
        assert!(s.removed_bins > 0);
        for hz in [3_010.3, 150.0] {
            let k = bin_of(&w, hz);
            let before = w.raw_power[k - 2..=k + 2]
                .iter()
                .cloned()
                .fold(0.0, f32::max);
            let after = r.raw_power[k - 2..=k + 2]
                .iter()
                .cloned()
                .fold(0.0, f32::max);
            assert!(after < 1e-3 * before, "{hz} Hz: {before} -> {after}");
        }
        // Phase kept where a bin was brought down.
        let k = bin_of(&w, 150.0);
        assert!((phase(r.bins[k]) - w.bins[k]).norm() < 1e-4);
        // The SES of the band around the ringing shows the repetition rate, much as the
        // block without the sines would.
        let band = Band {
            lo_hz: 2_500.0,
            hi_hz: 3_500.0,
            level: 2.0,
            kurtosis: 0.0,
        };
        let mut sc = SesScratch::default();
        let line = |w: &Whitened, sc: &mut SesScratch| {
            let e = ses(&mut FftEngine::new(), w, band, 0.75, 1_000.0, sc);
            let k0 = (rep / e.df_hz).round() as usize;
            let peak = e.power[k0 - 3..=k0 + 3].iter().cloned().fold(0.0, f32::max);
            let mut v = e.power[k0 + 10..k0 + 60].to_vec();
            peak / median_in_place(&mut v)
        };
        let separated = line(&r, &mut sc);
        let with_sines = line(&w, &mut sc);
        assert!(separated > 30.0, "separated: line {separated} x floor");
        assert!(
            separated > 3.0 * with_sines,
            "separated {separated} vs raw whitened {with_sines}"
        );
    }

    #[test]
    fn a_strong_line_does_not_raise_the_floor_beside_it() {
        // A sine 100 dB over the noise between two bins: its rectangular skirts reach far,
        // its Hann view's do not; the floor beside it stays the noise's and the bins
        // 10 bins away are brought down only as far as that floor.
        let mut fft = FftEngine::new();
        let mut x = noise(120_000, 4);
        for (i, v) in x.iter_mut().enumerate() {
            *v += (1e5f64.sqrt() * (std::f64::consts::TAU * 1_000.05 * i as f64 / FS).sin()) as f32;
        }
        let w = whiten(&mut fft, FS, &x).unwrap();
        let (r, _) = separate(&w, 0.001, None, &mut Vec::new());
        let k = bin_of(&w, 1_000.05);
        let mut far = r.raw_power[k + 200..k + 400].to_vec();
        let floor = median_in_place(&mut far);
        let mut near = r.raw_power[k - 30..k + 30].to_vec();
        let near_med = median_in_place(&mut near);
        assert!(
            near_med < 3.0 * floor,
            "beside the line {near_med}, far {floor}"
        );
        let top = r.raw_power[k - 3..=k + 3]
            .iter()
            .cloned()
            .fold(0.0, f32::max);
        assert!(top < 10.0 * floor, "the line's bins {top}, floor {floor}");
    }
}
