//! Turning a spectral peak into evidence against noise.
//!
//! Under the null hypothesis (no line, only the floor), a Welch-averaged power bin with ν
//! degrees of freedom is distributed as the floor's mean times χ²_ν/ν, i.e. Gamma with
//! shape a = ν/2. The probability that the floor alone puts a value at least as high as
//! the observed peak somewhere in a search window of W bins is 1 − (1 − Q(a, a·r))^W,
//! with r = peak / floor mean and Q the regularised upper incomplete gamma function. The
//! evidence is −log10 of that probability: 3 means one chance in a thousand, whatever the
//! record, the band or the resolution.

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

/// Evidence (−log10 probability) that a peak of `ratio` times the floor mean, the largest
/// of `window_bins` bins with `dof` degrees of freedom each, is not the floor alone.
/// Capped at 300.
pub fn evidence(ratio: f64, dof: f64, window_bins: usize) -> f64 {
    if ratio.is_nan() || ratio <= 0.0 {
        return 0.0;
    }
    let a = dof / 2.0;
    let ln_q = ln_gamma_q(a, a * ratio);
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
    use crate::dsp::test_util::Lcg;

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
        let mut rng = Lcg::new(99);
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
    }
}
