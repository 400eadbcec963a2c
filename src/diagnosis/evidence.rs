//! Turning a spectral peak into evidence against noise.
//!
//! Under the null hypothesis (no line, only the floor), a Welch-averaged power bin with ν
//! degrees of freedom is distributed as the floor's mean times χ²_ν/ν, i.e. Gamma with
//! shape a = ν/2. The probability that the floor alone puts a value at least as high as
//! the observed peak somewhere in a search window of W bins is 1 − (1 − Q(a, a·r))^W,
//! with r = peak / floor mean and Q the regularised upper incomplete gamma function. The
//! evidence is −log10 of that probability: 3 means one chance in a thousand, whatever the
//! record, the band or the resolution.
//!
//! The floor's mean is not known, though: it is estimated from the median of the bins
//! around the window, and a floor estimated a little low makes every peak look stronger.
//! Far in the tail this matters a great deal (at a ratio of 13, a floor 10 % low
//! multiplies the probability by e^1.3). So the ratio is held against its distribution
//! with the floor estimated: peak and floor are independent Gamma variables, and their
//! ratio follows Fisher's F(ν, ν_f), where ν_f, the floor's degrees of freedom, follow
//! from the number of bins the median reads, the median's efficiency for a Gamma
//! population, and the correlation of neighbouring bins under a Hann window.

/// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms; relative error below 1e-13).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, &c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// ln Q(a, x), the log of the regularised upper incomplete gamma function, accurate far
/// into the tail (where Q itself would underflow).
pub fn ln_gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    let lead = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        // Series for P, Q = 1 − P.
        let mut sum = 1.0 / a;
        let mut term = sum;
        let mut ap = a;
        for _ in 0..500 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        let p = (lead + sum.ln()).exp();
        (1.0 - p).max(1e-300).ln()
    } else {
        // Continued fraction for Q (modified Lentz).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..500 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        lead + h.ln()
    }
}

/// The mean of a Gamma(a) population from its median (Wilson–Hilferty): a robust floor
/// estimate from the median of the surrounding bins.
pub fn mean_from_median(median: f64, dof: f64) -> f64 {
    let a = (dof / 2.0).max(0.5);
    let t = 1.0 - 1.0 / (9.0 * a);
    median / (t * t * t)
}

/// ln I_x(p, q), the log of the regularised incomplete beta function, accurate far into
/// the lower tail (small x), by its continued fraction (modified Lentz).
pub fn ln_beta_i(p: f64, q: f64, x: f64) -> f64 {
    ln_beta_i_with(p, q, ln_gamma(q), x)
}

/// As [`ln_beta_i`], given ln Γ(q).
fn ln_beta_i_with(p: f64, q: f64, ln_gamma_q: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if x >= 1.0 {
        return 0.0;
    }
    let ln_front = p * x.ln() + q * (-x).ln_1p() - (ln_gamma(p) + ln_gamma_q - ln_gamma(p + q));
    if x < (p + 1.0) / (p + q + 2.0) {
        ln_front + beta_cf(p, q, x).ln() - p.ln()
    } else {
        let upper = (ln_front + beta_cf(q, p, 1.0 - x).ln() - q.ln()).exp();
        (1.0 - upper).max(1e-300).ln()
    }
}

fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    let tiny = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < tiny {
        d = tiny;
    }
    d = 1.0 / d;
    let mut h = d;
    // One Lentz step with partial numerator `aa`: the factor it multiplies h by.
    let mut step = |aa: f64| {
        d = 1.0 + aa * d;
        if d.abs() < tiny {
            d = tiny;
        }
        c = 1.0 + aa / c;
        if c.abs() < tiny {
            c = tiny;
        }
        d = 1.0 / d;
        d * c
    };
    for m in 1..2000 {
        let m = f64::from(m);
        let m2 = 2.0 * m;
        h *= step(m * (b - m) * x / ((qam + m2) * (a + m2)));
        let del = step(-(a + m) * (qab + m) * x / ((a + m2) * (qap + m2)));
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// How the floor a peak is held against was estimated: the median of `bins` bins of
/// the same spectrum, formed with a Hann window (`hann`: neighbouring bins correlated)
/// or with none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorEstimate {
    /// Bins the median read.
    pub bins: usize,
    /// Whether the spectrum was formed with a Hann window.
    pub hann: bool,
}

/// Degrees of freedom of a floor mean estimated as `floor` says, from bins of `dof`
/// degrees of freedom each: those of a Gamma estimate with the same relative variance.
/// The median of M bins of a Gamma(a) population (mean 1) has the relative variance
/// 1/(4·M·(f(m)·m)²), f the density and m the median (2.1/M for the exponential, against
/// 1/M for the mean: the median reads half as many bins' worth); a Hann window correlates
/// a bin with its neighbours (|ρ|² = 4/9 for the next, 1/36 for the one after), which
/// multiplies the variance of an estimate from many bins by 1 + 2·(4/9 + 1/36).
pub fn floor_dof(dof: f64, floor: FloorEstimate) -> f64 {
    FloorEvidence::new(dof).floor_dof(floor)
}

/// What [`evidence_over_floor`] computes from the degrees of freedom alone (Γ functions,
/// logarithms and an exponential), computed once for a spectrum whose many lines share
/// them instead of once a line.
#[derive(Debug, Clone, Copy)]
pub struct FloorEvidence {
    dof: f64,
    /// ln Γ(dof / 2).
    ln_gamma_a: f64,
    /// The divisor of [`floor_dof`] per bin, without and with a Hann window.
    per_bin: [f64; 2],
}

impl FloorEvidence {
    /// The parts of the evidence of bins with `dof` degrees of freedom.
    pub fn new(dof: f64) -> FloorEvidence {
        let a = (dof / 2.0).max(0.5);
        let t = 1.0 - 1.0 / (9.0 * a);
        let m = t * t * t;
        let ln_gamma_a = ln_gamma(a);
        let ln_fm_m = a * a.ln() + a * m.ln() - a * m - ln_gamma_a;
        let per_bin = 0.25 * (-2.0 * ln_fm_m).exp();
        let hann = 1.0 + 2.0 * (4.0 / 9.0 + 1.0 / 36.0);
        FloorEvidence {
            dof,
            // The same value unless dof < 1, where `a` was raised to 0.5.
            ln_gamma_a: if a == dof / 2.0 {
                ln_gamma_a
            } else {
                ln_gamma(dof / 2.0)
            },
            per_bin: [per_bin, per_bin * hann],
        }
    }

    /// [`floor_dof`] of these bins.
    pub fn floor_dof(&self, floor: FloorEstimate) -> f64 {
        2.0 * floor.bins.max(1) as f64 / self.per_bin[usize::from(floor.hann)]
    }

    /// [`evidence_over_floor`] of these bins.
    pub fn evidence(&self, ratio: f64, window_bins: usize, floor: FloorEstimate) -> f64 {
        if ratio.is_nan() || ratio <= 0.0 {
            return 0.0;
        }
        let a = self.dof / 2.0;
        let b = self.floor_dof(floor) / 2.0;
        // P(F(2a, 2b) > r) = I_x(b, a) with x = b / (b + a·r).
        let ln_q = ln_beta_i_with(b, a, self.ln_gamma_a, b / (b + a * ratio));
        window_evidence(ln_q, window_bins)
    }
}

/// Evidence (−log10 probability) that a peak of `ratio` times the floor, the largest of
/// `window_bins` bins with `dof` degrees of freedom each, is not the floor alone, with the
/// floor estimated as `floor` says (module documentation). Capped at 300.
pub fn evidence_over_floor(ratio: f64, dof: f64, window_bins: usize, floor: FloorEstimate) -> f64 {
    if ratio.is_nan() || ratio <= 0.0 {
        return 0.0;
    }
    FloorEvidence::new(dof).evidence(ratio, window_bins, floor)
}

/// Evidence (−log10 probability) that a peak of `ratio` times the floor mean, the largest
/// of `window_bins` bins with `dof` degrees of freedom each, is not the floor alone, the
/// floor's mean being known. Capped at 300.
pub fn evidence(ratio: f64, dof: f64, window_bins: usize) -> f64 {
    if ratio.is_nan() || ratio <= 0.0 {
        return 0.0;
    }
    let a = dof / 2.0;
    window_evidence(ln_gamma_q(a, a * ratio), window_bins)
}

/// Evidence of the largest of `window_bins` bins, each over the level with probability
/// exp(`ln_q`).
fn window_evidence(ln_q: f64, window_bins: usize) -> f64 {
    let w = window_bins.max(1) as f64;
    // p_window = 1 − (1 − q)^W; for small q this is W·q.
    let q = ln_q.exp();
    let p = if q > 1e-8 {
        -(w * (-q).ln_1p()).exp_m1()
    } else {
        (w.ln() + ln_q).exp()
    };
    let ln_p = if p > 0.0 { p.ln() } else { w.ln() + ln_q };
    // + 0.0 turns a −0.0 into 0.0.
    (-ln_p / std::f64::consts::LN_10).clamp(0.0, 300.0) + 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn ln_gamma_of_integers_and_halves() {
        assert!((ln_gamma(1.0)).abs() < 1e-12);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-12);
    }

    #[test]
    fn q_of_the_exponential_and_chi_square() {
        // a = 1: Q(1, x) = e^{-x}.
        for x in [0.1, 1.0, 5.0, 40.0, 300.0] {
            assert!((ln_gamma_q(1.0, x) + x).abs() < 1e-9 * x.max(1.0), "x={x}");
        }
        // a = 2: Q(2, x) = (1 + x) e^{-x}.
        for x in [0.5f64, 3.0, 30.0] {
            let want = (1.0 + x).ln() - x;
            assert!((ln_gamma_q(2.0, x) - want).abs() < 1e-9, "x={x}");
        }
    }

    #[test]
    fn evidence_is_calibrated_on_simulated_floors() {
        // Draw chi-square(ν)/ν bins, take the max of a window, and check that evidence ≥ 2
        // happens about 1 % of the time.
        let mut rng = Rng::new(99);
        let (dof, w, trials) = (8usize, 5usize, 20_000usize);
        let mut hits = 0;
        for _ in 0..trials {
            let mut best = 0.0f64;
            for _ in 0..w {
                let v: f64 = (0..dof).map(|_| rng.normal().powi(2)).sum::<f64>() / dof as f64;
                best = best.max(v);
            }
            if evidence(best, dof as f64, w) >= 2.0 {
                hits += 1;
            }
        }
        let rate = hits as f64 / trials as f64;
        assert!((rate - 0.01).abs() < 0.004, "false-alarm rate {rate}");
    }

    #[test]
    fn the_incomplete_beta_matches_closed_forms() {
        // I_x(1, q) = 1 − (1 − x)^q and I_x(p, 1) = x^p.
        for (q, x) in [(3.0f64, 0.2f64), (40.0, 0.01), (0.5, 0.9)] {
            let want = (1.0 - (1.0 - x).powf(q)).ln();
            assert!((ln_beta_i(1.0, q, x) - want).abs() < 1e-9, "q={q} x={x}");
        }
        for (p, x) in [(2.0f64, 0.3f64), (50.0, 0.5), (7.5, 0.99)] {
            assert!(
                (ln_beta_i(p, 1.0, x) - p * x.ln()).abs() < 1e-9,
                "p={p} x={x}"
            );
        }
        // Far in the tail: I_x(200, 1) = x^200 with x = 0.01 is 1e-400.
        assert!((ln_beta_i(200.0, 1.0, 0.01) - 200.0 * 0.01f64.ln()).abs() < 1e-6);
    }

    #[test]
    fn a_floor_of_many_bins_is_as_good_as_a_known_one() {
        let many = FloorEstimate {
            bins: 1_000_000,
            hann: false,
        };
        for (r, dof, w) in [(8.0, 2.0, 5), (3.0, 38.0, 12), (20.0, 2.0, 1)] {
            let known = evidence(r, dof, w);
            let estimated = evidence_over_floor(r, dof, w, many);
            assert!(
                (known - estimated).abs() < 0.01 * known,
                "{known} {estimated}"
            );
        }
    }

    /// The floor taken, as the analysis takes it, from the median of the bins around the
    /// window: the evidence must keep its meaning. Held against a known floor instead, the
    /// same peaks would pass evidence 3 several times as often as one in a thousand.
    #[test]
    fn evidence_is_calibrated_against_a_floor_estimated_from_a_median() {
        let mut rng = Rng::new(41);
        let trials = 200_000usize;
        for (dof, w, bins) in [(2usize, 5usize, 40usize), (2, 12, 90), (8, 5, 40)] {
            let floor = FloorEstimate { bins, hann: false };
            let (mut hits, mut naive) = (0usize, 0usize);
            let mut around = vec![0f32; bins];
            let draw =
                |rng: &mut Rng| (0..dof).map(|_| rng.normal().powi(2)).sum::<f64>() / dof as f64;
            for _ in 0..trials {
                let best = (0..w).map(|_| draw(&mut rng)).fold(0.0, f64::max);
                for v in around.iter_mut() {
                    *v = draw(&mut rng) as f32;
                }
                let m = f64::from(crate::dsp::peaks::median_in_place(&mut around));
                let ratio = best / mean_from_median(m, dof as f64);
                if evidence_over_floor(ratio, dof as f64, w, floor) >= 3.0 {
                    hits += 1;
                }
                if evidence(ratio, dof as f64, w) >= 3.0 {
                    naive += 1;
                }
            }
            let rate = hits as f64 / trials as f64;
            let naive = naive as f64 / trials as f64;
            println!(
                "dof {dof} window {w} floor {bins}: {rate:.5} (known-floor formula {naive:.5})"
            );
            assert!((0.0004..0.0016).contains(&rate), "false-alarm rate {rate}");
            assert!(naive > 1.5 * rate, "the known-floor formula: {naive}");
        }
    }

    #[test]
    fn median_to_mean() {
        // Exponential (dof 2): median ln 2.
        assert!((mean_from_median(std::f64::consts::LN_2, 2.0) - 1.0).abs() < 0.02);
    }
}

#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// A higher peak is never weaker evidence, and a wider window never stronger.
        #[test]
        fn evidence_is_monotone(r in 0.5f64..60.0, dr in 0.01f64..5.0, dof in 2.0f64..80.0, w in 1usize..50) {
            prop_assert!(evidence(r + dr, dof, w) >= evidence(r, dof, w) - 1e-9);
            prop_assert!(evidence(r, dof, w + 5) <= evidence(r, dof, w) + 1e-9);
        }

        /// The same with an estimated floor. And in the tail, where lines are judged (a
        /// peak twice the floor or more), a floor read from more bins is surer, so the
        /// same peak is never weaker evidence over it, nor stronger than over a known
        /// floor. (Below the floor's mean it is the other way round: a surer floor makes
        /// a low peak likelier, and the evidence there is near zero anyway.)
        #[test]
        fn evidence_over_an_estimated_floor_is_monotone(r in 0.5f64..60.0, t in 2.0f64..60.0, dr in 0.01f64..5.0, dof in 2.0f64..80.0, w in 1usize..50, bins in 8usize..400, hann in any::<bool>()) {
            let f = FloorEstimate { bins, hann };
            let more = FloorEstimate { bins: bins + 20, hann };
            prop_assert!(evidence_over_floor(r + dr, dof, w, f) >= evidence_over_floor(r, dof, w, f) - 1e-9);
            prop_assert!(evidence_over_floor(t, dof, w, more) >= evidence_over_floor(t, dof, w, f) - 1e-9);
            prop_assert!(evidence_over_floor(t, dof, w, f) <= evidence(t, dof, w) + 1e-6);
        }
    }
}
