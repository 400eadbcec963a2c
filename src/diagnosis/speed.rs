//! Shaft speed from the spectrum of a block, near a nominal speed: the comb of shaft
//! harmonics (1x to [`HARMONICS`]x) that rises furthest above its local floor. A machine
//! without a tachometer still shows its running speed: unbalance at 1x, misalignment at 2x,
//! looseness as a series of harmonics.
//!
//! The search steps the candidate speed by a fraction of a bin of the highest harmonic, so
//! the estimate is finer than one bin of the fundamental; the answer carries the evidence
//! of the comb so that a caller can refuse an estimate that noise alone would give.

use crate::dsp::peaks::median;

/// Harmonics of the shaft that the comb adds up.
pub const HARMONICS: usize = 5;

/// A harmonic counts as seen when its line is this many times its floor (the median):
/// 10 dB. Under noise a bin's power is exponential, so one bin passes with probability
/// exp(−10·ln 2) ≈ 0.1 %, and two harmonics at the same candidate speed almost never do.
pub const SEEN_RATIO: f64 = 10.0;

/// An estimated shaft speed.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SpeedEstimate {
    /// Shaft speed, Hz.
    pub shaft_hz: f64,
    /// Mean over the harmonics of 10·log10(line / local median), dB.
    pub comb_snr_db: f64,
    /// Harmonics whose line stands [`SEEN_RATIO`] over their floor.
    pub harmonics_seen: usize,
}

/// Estimates the shaft speed within `nominal_hz · (1 ± tolerance)` from `power`, a
/// one-sided power spectrum with bins `df_hz` apart. Returns `None` when the range is
/// empty, the spectrum too short, or fewer than two harmonics stand [`SEEN_RATIO`] above
/// their floor (no comb: the nominal speed is as good a guess as any).
pub fn estimate_shaft_hz(
    power: &[f32],
    df_hz: f64,
    nominal_hz: f64,
    tolerance: f64,
    scratch: &mut Vec<f32>,
) -> Option<SpeedEstimate> {
    if !(df_hz > 0.0 && nominal_hz > 0.0 && tolerance > 0.0) || power.len() < 16 {
        return None;
    }
    let lo = nominal_hz * (1.0 - tolerance);
    let hi = nominal_hz * (1.0 + tolerance);
    let top_bin = |h: usize| (h as f64 * hi / df_hz).ceil() as usize + 1;
    // Only the harmonics whose whole search range lies in the spectrum.
    let harmonics = (1..=HARMONICS)
        .take_while(|&h| top_bin(h) < power.len())
        .count();
    if harmonics == 0 || (hi - lo) / df_hz < 0.5 && lo / df_hz < 2.0 {
        return None;
    }
    // The floor of each harmonic: the median of the spectrum over its search range
    // widened on both sides by the range itself.
    let floors: Vec<f64> = (1..=harmonics)
        .map(|h| {
            let h = h as f64;
            let width = h * (hi - lo);
            let a = (((h * lo - width) / df_hz).floor().max(1.0)) as usize;
            let b = (((h * hi + width) / df_hz).ceil() as usize).min(power.len() - 1);
            f64::from(median(&power[a..=b], scratch)).max(f64::MIN_POSITIVE)
        })
        .collect();
    // The line of a harmonic: the larger of the two bins around h·f.
    let line = |f: f64, h: usize| -> f64 {
        let k = h as f64 * f / df_hz;
        let i = k.floor() as usize;
        let p = power[i].max(power[(i + 1).min(power.len() - 1)]);
        f64::from(p)
    };
    let step = df_hz / (4.0 * harmonics as f64);
    let steps = ((hi - lo) / step).ceil() as usize;
    let mut best: Option<(f64, f64)> = None;
    for s in 0..=steps {
        let f = lo + s as f64 * step;
        let score: f64 = (1..=harmonics)
            .map(|h| (line(f, h) / floors[h - 1]).max(1e-12).ln())
            .sum();
        if best.is_none_or(|(_, b)| score > b) {
            best = Some((f, score));
        }
    }
    let (f, score) = best?;
    let seen = (1..=harmonics)
        .filter(|&h| line(f, h) / floors[h - 1] >= SEEN_RATIO)
        .count();
    if seen < 2.min(harmonics) {
        return None;
    }
    Some(SpeedEstimate {
        shaft_hz: f,
        comb_snr_db: 10.0 * score / std::f64::consts::LN_10 / harmonics as f64,
        harmonics_seen: seen,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// |X|² of noise plus shaft harmonics at `f0`, bin spacing `df`.
    fn spectrum(f0: f64, df: f64, amp: f64, seed: u64) -> Vec<f32> {
        let n = 8192;
        let fs = df * (2 * n) as f64;
        let mut rng = Rng::new(seed);
        let x: Vec<f64> = (0..2 * n)
            .map(|i| {
                let t = i as f64 / fs;
                let s: f64 = (1..=4)
                    .map(|h| amp / h as f64 * (std::f64::consts::TAU * h as f64 * f0 * t).sin())
                    .sum();
                s + rng.normal()
            })
            .collect();
        // A plain DFT at the bins we need would be slow; use the crate's FFT.
        let mut fft = crate::dsp::FftEngine::default();
        let mut buf: Vec<f32> = x.iter().map(|v| *v as f32).collect();
        let mut bins = vec![crate::dsp::Complex32::new(0.0, 0.0); n + 1];
        fft.rfft(&mut buf, &mut bins);
        bins.iter().map(|c| c.norm_sqr()).collect()
    }

    #[test]
    fn the_comb_is_found_off_nominal_and_finer_than_a_bin() {
        let df = 0.5;
        let truth = 29.37;
        let p = spectrum(truth, df, 0.3, 1);
        let e = estimate_shaft_hz(&p, df, 30.0, 0.05, &mut Vec::new()).unwrap();
        assert!((e.shaft_hz - truth).abs() < df / 4.0, "{e:?}");
        assert!(e.harmonics_seen >= 3, "{e:?}");
    }

    #[test]
    fn noise_alone_gives_no_estimate() {
        let found = (1..=40)
            .filter(|&seed| {
                let p = spectrum(29.37, 0.5, 0.0, seed);
                estimate_shaft_hz(&p, 0.5, 30.0, 0.05, &mut Vec::new()).is_some()
            })
            .count();
        assert_eq!(found, 0, "noise gave a speed in {found} of 40 spectra");
    }

    #[test]
    fn impossible_inputs_give_no_estimate() {
        let p = spectrum(29.37, 0.5, 0.3, 3);
        assert_eq!(
            estimate_shaft_hz(&p, 0.0, 30.0, 0.05, &mut Vec::new()),
            None
        );
        assert_eq!(estimate_shaft_hz(&p, 0.5, 1e9, 0.05, &mut Vec::new()), None);
        assert_eq!(
            estimate_shaft_hz(&p[..8], 0.5, 30.0, 0.05, &mut Vec::new()),
            None
        );
    }
}
