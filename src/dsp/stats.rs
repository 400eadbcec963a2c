//! Time-domain statistics of a block: mean, RMS, peak, crest factor, kurtosis, and the
//! checks that say whether a block carries a signal at all (flat line, clipping, too few
//! quantisation levels).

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
    /// Samples within 0.1 % of the extreme value of their sign, counted when at least
    /// three sit there (an ADC at its ceiling).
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
        let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n as f64;
        let (mut m2, mut m4, mut peak) = (0.0f64, 0.0f64, 0.0f64);
        let (mut hi, mut lo) = (f32::MIN, f32::MAX);
        for &v in x {
            let d = f64::from(v) - mean;
            let d2 = d * d;
            m2 += d2;
            m4 += d2 * d2;
            peak = peak.max(d.abs());
            hi = hi.max(v);
            lo = lo.min(v);
        }
        m2 /= n as f64;
        m4 /= n as f64;
        let rms = m2.sqrt();
        let (crest, kurtosis) = if m2 > 0.0 {
            (peak / rms, m4 / (m2 * m2))
        } else {
            (0.0, 0.0)
        };
        let near = |v: f32, ext: f32| (v - ext).abs() <= 1e-3 * ext.abs().max(f32::MIN_POSITIVE);
        let at_hi = x.iter().filter(|&&v| near(v, hi)).count();
        let at_lo = x.iter().filter(|&&v| near(v, lo)).count();
        let clipped = [at_hi, at_lo].iter().filter(|&&c| c >= 3).sum();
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
    pub fn no_signal_reason(&self) -> Option<String> {
        if self.n == 0 {
            return Some("empty block".into());
        }
        if self.rms == 0.0 {
            return Some("flat line: every sample has the same value".into());
        }
        if self.levels < 48 {
            return Some(format!(
                "only {} distinct sample values (RMS {:.3e}): the machine is stopped or the sensor is dead",
                self.levels, self.rms
            ));
        }
        None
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
    use crate::dsp::test_util::Lcg;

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
        let mut rng = Lcg::new(11);
        let x: Vec<f32> = (0..200_000).map(|_| rng.normal() as f32).collect();
        let s = TimeStats::of(&x);
        assert!((s.kurtosis - 3.0).abs() < 0.05, "{}", s.kurtosis);
        assert_eq!(s.clipped, 0);
    }

    #[test]
    fn flat_and_quantised_blocks_are_no_signal() {
        assert!(TimeStats::of(&[1.0; 100]).no_signal_reason().is_some());
        let mut rng = Lcg::new(2);
        // A stopped rig recorded with 0.001 quantisation: a few levels only.
        let x: Vec<f32> = (0..20480)
            .map(|_| ((rng.normal() * 0.002 / 0.001).round() * 0.001) as f32)
            .collect();
        let s = TimeStats::of(&x);
        assert!(s.no_signal_reason().is_some(), "levels {}", s.levels);
    }

    #[test]
    fn clipping_is_counted() {
        let mut x: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.1).sin()).collect();
        for v in x.iter_mut().take(10) {
            *v = 6.653;
        }
        assert!(TimeStats::of(&x).clipped >= 10);
    }
}
