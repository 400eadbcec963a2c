//! Time-domain statistics of a block: mean, RMS, peak, crest factor, kurtosis, and the
//! checks that say whether a block carries a signal at all (flat line, clipping, too few
//! quantisation levels).

/// The mean of `x` in f64, summed in eight independent lanes (fast, and no worse
/// rounding than one running sum). 0 for an empty slice.
pub fn mean(x: &[f32]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let mut acc = [0.0f64; 8];
    let chunks = x.chunks_exact(8);
    let rest: f64 = chunks.remainder().iter().map(|&v| f64::from(v)).sum();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f64::from(v);
        }
    }
    (acc.iter().sum::<f64>() + rest) / x.len() as f64
}

/// The mean of `x` with the largest and smallest sample, in one pass: sums in eight `f32`
/// lanes per block of [`BLOCK`] samples joined in `f64` (as [`moments_about`]), extremes
/// by comparisons rather than `f32::max`, which must handle NaN. `x` must not be empty.
fn mean_and_range(x: &[f32]) -> (f64, f32, f32) {
    let mut sum = 0.0f64;
    let (mut his, mut los) = ([f32::MIN; 8], [f32::MAX; 8]);
    for block in x.chunks(BLOCK) {
        let mut acc = [0.0f32; 8];
        let lanes = block.chunks_exact(8);
        let rest = lanes.remainder();
        for c in lanes {
            for j in 0..8 {
                let v = c[j];
                acc[j] += v;
                his[j] = if v > his[j] { v } else { his[j] };
                los[j] = if v < los[j] { v } else { los[j] };
            }
        }
        for &v in rest {
            acc[0] += v;
            his[0] = if v > his[0] { v } else { his[0] };
            los[0] = if v < los[0] { v } else { los[0] };
        }
        sum += acc.iter().map(|&v| f64::from(v)).sum::<f64>();
    }
    let hi = his.iter().fold(f32::MIN, |a, &b| if b > a { b } else { a });
    let lo = los.iter().fold(f32::MAX, |a, &b| if b < a { b } else { a });
    (sum / x.len() as f64, hi, lo)
}

/// Samples summed in `f32` lanes before their sums join the `f64` totals: short enough
/// that a lane's rounding stays near 1e-5 relative, long enough to vectorise.
const BLOCK: usize = 512;

/// Σq and Σq² of a short block (up to a few hundred values), each in eight `f32` lanes
/// of its own, returned in `f64`: one running sum waits on its own latency at every
/// value, and with both sums in one loop the compiler pairs each lane's two sums in a
/// register and leaves the arithmetic scalar. What the statistics and the spectral
/// kurtosis sum, block by block.
pub(crate) fn sum_and_sum_of_squares(q: &[f32]) -> (f64, f64) {
    let (mut a1, mut a2) = ([0.0f32; 8], [0.0f32; 8]);
    let lanes = q.chunks_exact(8);
    let rest = lanes.remainder();
    for c in lanes.clone() {
        for j in 0..8 {
            a1[j] += c[j];
        }
    }
    for c in lanes {
        for j in 0..8 {
            a2[j] += c[j] * c[j];
        }
    }
    for &v in rest {
        a1[0] += v;
        a2[0] += v * v;
    }
    (
        a1.iter().map(|&v| f64::from(v)).sum(),
        a2.iter().map(|&v| f64::from(v)).sum(),
    )
}

/// Σ(x − mean)², Σ(x − mean)⁴ (eight `f32` lanes per block of [`BLOCK`] samples, the
/// block sums added in `f64`) and the counts of samples equal to `hi` and to `lo`.
fn moments_about(x: &[f32], mean: f64, hi: f32, lo: f32) -> (f64, f64, usize, usize) {
    let m = mean as f32;
    let (mut s2, mut s4) = (0.0f64, 0.0f64);
    let (mut at_hi, mut at_lo) = (0usize, 0usize);
    // One buffer for every block: every value of its prefix is written before it is read.
    let mut squares = [0.0f32; BLOCK];
    for block in x.chunks(BLOCK) {
        let squares = &mut squares[..block.len()];
        // The samples at the extremes are counted in `u32` lanes (four to a register) in
        // the pass that forms the squares: counted with `filter().count()` over the
        // whole slice the comparisons went two to a register into 64-bit counts, and
        // took half the time of these statistics; in passes of their own they read the
        // block twice more.
        let (mut n_hi, mut n_lo) = (0u32, 0u32);
        for (q, &v) in squares.iter_mut().zip(block) {
            let d = v - m;
            *q = d * d;
            n_hi += u32::from(v == hi);
            n_lo += u32::from(v == lo);
        }
        let (q1, q2) = sum_and_sum_of_squares(squares);
        s2 += q1;
        s4 += q2;
        at_hi += n_hi as usize;
        at_lo += n_lo as usize;
    }
    (s2, s4, at_hi, at_lo)
}

/// Consecutive samples at one extreme that make a flat top.
const FLAT_RUN: usize = 3;

/// Samples in runs of at least [`FLAT_RUN`] equal to `hi` or to `lo`.
fn flat_top_samples(x: &[f32], hi: f32, lo: f32) -> usize {
    let mut total = 0;
    for rail in [hi, lo] {
        let mut run = 0usize;
        for &v in x {
            if v == rail {
                run += 1;
            } else {
                if run >= FLAT_RUN {
                    total += run;
                }
                run = 0;
            }
        }
        if run >= FLAT_RUN {
            total += run;
        }
    }
    total
}

/// Statistics of one block of samples (after removing its mean, except `mean`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TimeStats {
    /// Number of samples.
    pub n: usize,
    /// Arithmetic mean (the DC offset), in the signal's unit.
    pub mean: f64,
    /// Root mean square about the mean.
    pub rms: f64,
    /// Largest |x − mean|.
    pub peak: f64,
    /// peak / rms; 0 for a flat block.
    pub crest: f64,
    /// Fourth standardised moment (3 for Gaussian noise); 0 for a flat block.
    pub kurtosis: f64,
    /// Samples held at the block's largest or smallest value for at least three
    /// consecutive samples: the flat top of an ADC or amplifier at its rail. (A sine or a
    /// bounded noise only comes near its extremes; it does not stay on one exact value.)
    pub clipped: usize,
    /// Distinct sample values, counted up to 256 (more are reported as 256).
    pub levels: usize,
}

impl TimeStats {
    /// Computes the statistics of `x`.
    pub fn of(x: &[f32]) -> TimeStats {
        let n = x.len();
        if n == 0 {
            return TimeStats {
                n,
                mean: 0.0,
                rms: 0.0,
                peak: 0.0,
                crest: 0.0,
                kurtosis: 0.0,
                clipped: 0,
                levels: 0,
            };
        }
        // Two passes: the mean with the extremes, then the moments about the mean with
        // the samples at the extremes.
        let (mean, hi, lo) = mean_and_range(x);
        let (m2_sum, m4_sum, at_hi, at_lo) = moments_about(x, mean, hi, lo);
        let peak = (f64::from(hi) - mean).max(mean - f64::from(lo));
        let m2 = m2_sum / n as f64;
        let m4 = m4_sum / n as f64;
        let rms = m2.sqrt();
        let (crest, kurtosis) = if m2 > 0.0 {
            (peak / rms, m4 / (m2 * m2))
        } else {
            (0.0, 0.0)
        };
        // Only a block that touches an extreme three times can hold a flat top there.
        let clipped = if at_hi.max(at_lo) >= FLAT_RUN && hi > lo {
            flat_top_samples(x, hi, lo)
        } else {
            0
        };
        TimeStats {
            n,
            mean,
            rms,
            peak,
            crest,
            kurtosis,
            clipped,
            levels: distinct_levels(x, 256),
        }
    }

    /// Why this block carries no usable vibration signal, if it does not: all samples
    /// equal, or the signal moves over so few quantisation levels that it is the ADC's
    /// noise of a stopped machine or a dead sensor.
    pub fn no_signal_reason(&self) -> Option<NoSignal> {
        if self.n == 0 {
            return Some(NoSignal::Empty);
        }
        if !(self.rms.is_finite() && self.mean.is_finite()) {
            return Some(NoSignal::NotFinite);
        }
        if self.rms == 0.0 {
            return Some(NoSignal::Flat);
        }
        if self.levels < 48 {
            return Some(NoSignal::FewLevels {
                levels: self.levels,
                rms: self.rms,
            });
        }
        None
    }
}

/// Why a block carries no usable vibration signal.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NoSignal {
    /// The block holds no samples.
    Empty,
    /// Some samples are NaN or infinite.
    NotFinite,
    /// Every sample has the same value.
    Flat,
    /// The signal moves over fewer than 48 quantisation levels: the ADC's noise of a
    /// stopped machine or a dead sensor.
    FewLevels {
        /// Distinct sample values.
        levels: usize,
        /// RMS of the block, in its unit.
        rms: f64,
    },
}

impl std::fmt::Display for NoSignal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NoSignal::Empty => f.write_str("empty block"),
            NoSignal::NotFinite => {
                f.write_str("the block holds samples that are not finite numbers (NaN or infinity)")
            }
            NoSignal::Flat => f.write_str("flat line: every sample has the same value"),
            NoSignal::FewLevels { levels, rms } => write!(
                f,
                "only {levels} distinct sample values (RMS {rms:.3e}): the machine is stopped or the sensor is dead"
            ),
        }
    }
}

fn distinct_levels(x: &[f32], cap: usize) -> usize {
    // A small open-addressing set of bit patterns: exact and allocation-bounded.
    let mut table = [u32::MAX; 1024];
    let mut count = 0;
    for &v in x {
        let bits = if v == 0.0 { 0 } else { v.to_bits() };
        let mut h = (bits.wrapping_mul(0x9E37_79B1) >> 22) as usize;
        loop {
            if table[h] == bits {
                break;
            }
            if table[h] == u32::MAX {
                table[h] = bits;
                count += 1;
                if count >= cap {
                    return cap;
                }
                break;
            }
            h = (h + 1) & 1023;
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn sine_has_known_moments() {
        let x: Vec<f32> = (0..48000)
            .map(|i| 2.0 * (std::f32::consts::TAU * i as f32 / 480.0).sin() + 0.5)
            .collect();
        let s = TimeStats::of(&x);
        assert!((s.mean - 0.5).abs() < 1e-4, "mean {}", s.mean);
        assert!((s.rms - 2.0 / 2f64.sqrt()).abs() < 1e-3);
        assert!((s.crest - 2f64.sqrt()).abs() < 1e-3);
        assert!((s.kurtosis - 1.5).abs() < 1e-2, "kurtosis {}", s.kurtosis);
        assert!(s.no_signal_reason().is_none());
    }

    #[test]
    fn gaussian_kurtosis_is_three() {
        let mut rng = Rng::new(11);
        let x: Vec<f32> = (0..200_000).map(|_| rng.normal() as f32).collect();
        let s = TimeStats::of(&x);
        assert!((s.kurtosis - 3.0).abs() < 0.05, "{}", s.kurtosis);
        assert_eq!(s.clipped, 0);
    }

    #[test]
    fn flat_and_quantised_blocks_are_no_signal() {
        assert!(TimeStats::of(&[1.0; 100]).no_signal_reason().is_some());
        let mut rng = Rng::new(2);
        // A stopped rig recorded with 0.001 quantisation: a few levels only.
        let x: Vec<f32> = (0..20480)
            .map(|_| ((rng.normal() * 0.002 / 0.001).round() * 0.001) as f32)
            .collect();
        let s = TimeStats::of(&x);
        assert!(s.no_signal_reason().is_some(), "levels {}", s.levels);
    }

    #[test]
    fn non_finite_samples_are_no_signal() {
        let mut x: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.1).sin()).collect();
        x[500] = f32::NAN;
        assert_eq!(
            TimeStats::of(&x).no_signal_reason(),
            Some(NoSignal::NotFinite)
        );
        x[500] = f32::INFINITY;
        assert!(TimeStats::of(&x).no_signal_reason().is_some());
    }

    #[test]
    fn clipping_is_counted() {
        let mut x: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.1).sin()).collect();
        for v in x.iter_mut().take(10) {
            *v = 6.653;
        }
        assert!(TimeStats::of(&x).clipped >= 10);
    }

    #[test]
    fn a_slow_sine_and_bounded_noise_are_not_clipping_but_a_clamp_is() {
        // A 30 Hz shaft line at 25.6 kHz dwells near its peaks (a dozen samples within
        // 0.1 % of each), and uniform noise has hard bounds: neither is a flat top.
        let mut rng = Rng::new(5);
        let sine: Vec<f32> = (0..65_536)
            .map(|i| (std::f64::consts::TAU * 30.0 * i as f64 / 25_600.0).sin() as f32)
            .collect();
        assert_eq!(TimeStats::of(&sine).clipped, 0);
        let bounded: Vec<f32> = sine
            .iter()
            .map(|&v| 0.2 * v + (rng.uniform() - 0.5) as f32)
            .collect();
        assert_eq!(TimeStats::of(&bounded).clipped, 0);
        // The same sine through an amplifier that saturates at ±0.8: every sample beyond.
        let clamped: Vec<f32> = sine.iter().map(|&v| v.clamp(-0.8, 0.8)).collect();
        let beyond = sine.iter().filter(|v| v.abs() >= 0.8).count();
        assert_eq!(TimeStats::of(&clamped).clipped, beyond);
    }
}
