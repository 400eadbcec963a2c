//! Spectra of a block: the amplitude-corrected one-sided Hann spectrum, the analytic
//! signal, and integration from acceleration to velocity in the frequency domain.

use super::fft::{Direction, FftEngine};
use rustfft::num_complex::Complex32;

/// The periodic Hann window of length `n` (its DFT has exactly three non-zero bins, which
/// is what makes the amplitude correction exact on a bin).
pub fn hann(n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| {
            let ph = std::f64::consts::TAU * i as f64 / n as f64;
            (0.5 - 0.5 * ph.cos()) as f32
        })
        .collect()
}

/// One-sided amplitude spectrum with a Hann window, corrected so that a sinusoid of
/// amplitude A centred on a bin reads A. Returns N/2 + 1 amplitudes in the signal's unit;
/// bin k is at k·fs/N.
pub fn amplitude_spectrum(fft: &mut FftEngine, x: &[f32]) -> Vec<f32> {
    let n = x.len();
    let w = hann(n);
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n.max(1) as f64;
    let mut buf: Vec<f32> = x
        .iter()
        .zip(&w)
        .map(|(&v, &wv)| (f64::from(v) - mean) as f32 * wv)
        .collect();
    let mut out = vec![Complex32::new(0.0, 0.0); n / 2 + 1];
    fft.rfft(&mut buf, &mut out);
    let gain: f64 = w.iter().map(|&v| f64::from(v)).sum();
    let last = out.len() - 1;
    out.iter()
        .enumerate()
        .map(|(k, c)| {
            let two = if k == 0 || (k == last && n.is_multiple_of(2)) {
                1.0
            } else {
                2.0
            };
            (two * f64::from(c.norm()) / gain) as f32
        })
        .collect()
}

/// The analytic signal x + i·H{x}: the FFT with negative frequencies removed and positive
/// ones doubled, transformed back.
pub fn analytic_signal(fft: &mut FftEngine, x: &[f32]) -> Vec<Complex32> {
    let n = x.len();
    let mut buf: Vec<Complex32> = x.iter().map(|&v| Complex32::new(v, 0.0)).collect();
    fft.cfft(&mut buf, Direction::Forward);
    let half = n / 2;
    for (k, c) in buf.iter_mut().enumerate() {
        let g = if k == 0 || (n.is_multiple_of(2) && k == half) {
            1.0
        } else if k < n.div_ceil(2) {
            2.0
        } else {
            0.0
        };
        *c *= g / n as f32;
    }
    fft.cfft(&mut buf, Direction::Inverse);
    buf
}

/// Integrates an acceleration block to velocity in the frequency domain, keeping only
/// `band_hz` (ISO 20816 uses 10–1000 Hz): V(f) = A(f) / (i2πf). The result is in the
/// acceleration unit times seconds (m/s for m/s²).
pub fn integrate_to_velocity(
    fft: &mut FftEngine,
    accel: &[f32],
    fs_hz: f64,
    band_hz: (f64, f64),
) -> Vec<f32> {
    let n = accel.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let mut buf = accel.to_vec();
    let mut spec = vec![Complex32::new(0.0, 0.0); n / 2 + 1];
    fft.rfft(&mut buf, &mut spec);
    let df = fs_hz / n as f64;
    for (k, c) in spec.iter_mut().enumerate() {
        let f = k as f64 * df;
        if f < band_hz.0 || f > band_hz.1 || k == 0 {
            *c = Complex32::new(0.0, 0.0);
        } else {
            let w = (std::f64::consts::TAU * f) as f32;
            // 1/(i w) = -i / w
            *c = Complex32::new(c.im / w, -c.re / w) / n as f32;
        }
    }
    let mut out = vec![0.0f32; n];
    fft.irfft(&mut spec, &mut out);
    out
}

/// RMS of the velocity in `band_hz` of an acceleration block, by Parseval on its
/// rectangular-window spectrum (no time signal is formed).
pub fn velocity_rms(fft: &mut FftEngine, accel: &[f32], fs_hz: f64, band_hz: (f64, f64)) -> f64 {
    let n = accel.len();
    if n < 2 {
        return 0.0;
    }
    let mut buf = accel.to_vec();
    let mut spec = vec![Complex32::new(0.0, 0.0); n / 2 + 1];
    fft.rfft(&mut buf, &mut spec);
    let power: Vec<f32> = spec.iter().map(|c| c.norm_sqr()).collect();
    velocity_rms_from_power(&power, n, fs_hz / n as f64, band_hz)
}

/// RMS of the velocity in `band_hz` from |X|² of an `n`-sample acceleration block's
/// real FFT (bins `df_hz` apart), each bin divided by (2πf)²: the block's unit times
/// seconds.
pub fn velocity_rms_from_power(power: &[f32], n: usize, df_hz: f64, band_hz: (f64, f64)) -> f64 {
    if power.len() < 2 || n == 0 {
        return 0.0;
    }
    let last = power.len() - 1;
    let lo = ((band_hz.0 / df_hz).ceil().max(1.0) as usize).min(last + 1);
    let hi = ((band_hz.1 / df_hz).floor().max(0.0) as usize).min(last);
    if lo > hi {
        return 0.0;
    }
    // Σ two·p_k/(2π k df)², with the constant 2/(2π df)² taken out of the sum and the
    // Nyquist bin of an even length (counted once, not twice) added on its own. Four
    // partial sums, so that the additions do not wait on each other.
    let nyquist_alone = hi == last && n.is_multiple_of(2);
    let top = if nyquist_alone { hi } else { hi + 1 };
    let mut acc = [0.0f64; 4];
    let body = &power[lo..top];
    let lanes = body.chunks_exact(4);
    let rest = lanes.remainder();
    let mut k = lo as f64;
    for c in lanes {
        for (j, (a, &p)) in acc.iter_mut().zip(c).enumerate() {
            let kk = k + j as f64;
            *a += f64::from(p) / (kk * kk);
        }
        k += 4.0;
    }
    for (j, &p) in rest.iter().enumerate() {
        let kk = k + j as f64;
        acc[j] += f64::from(p) / (kk * kk);
    }
    let mut sum = acc.iter().sum::<f64>();
    if nyquist_alone {
        let kk = hi as f64;
        sum += 0.5 * f64::from(power[hi]) / (kk * kk);
    }
    let w = std::f64::consts::TAU * df_hz;
    (2.0 * sum / (w * w)).sqrt() / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn amplitude_of_a_sine_on_a_bin_is_exact() {
        let mut fft = FftEngine::new();
        let (n, fs) = (4096usize, 4096.0);
        let x: Vec<f32> = (0..n)
            .map(|i| 3.0 * (std::f64::consts::TAU * 100.0 * i as f64 / fs).sin() as f32)
            .collect();
        let a = amplitude_spectrum(&mut fft, &x);
        assert!((a[100] - 3.0).abs() < 1e-3, "{}", a[100]);
        assert!(a[300] < 1e-4);
    }

    #[test]
    fn parseval_holds_for_the_real_fft() {
        let mut rng = Rng::new(5);
        let mut fft = FftEngine::new();
        let n = 2048;
        let x: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
        let energy_t: f64 = x.iter().map(|&v| f64::from(v) * f64::from(v)).sum();
        let mut buf = x.clone();
        let mut spec = vec![Complex32::new(0.0, 0.0); n / 2 + 1];
        fft.rfft(&mut buf, &mut spec);
        let mut energy_f = 0.0;
        for (k, c) in spec.iter().enumerate() {
            let two = if k == 0 || k == n / 2 { 1.0 } else { 2.0 };
            energy_f += two * f64::from(c.norm_sqr());
        }
        energy_f /= n as f64;
        assert!((energy_t - energy_f).abs() / energy_t < 1e-5);
    }

    #[test]
    fn analytic_signal_of_cosine_has_unit_envelope() {
        let mut fft = FftEngine::new();
        let n = 1024;
        let x: Vec<f32> = (0..n)
            .map(|i| (std::f64::consts::TAU * 37.0 * i as f64 / n as f64).cos() as f32)
            .collect();
        let z = analytic_signal(&mut fft, &x);
        for (i, c) in z.iter().enumerate() {
            assert!((c.norm() - 1.0).abs() < 1e-4, "{i}");
            assert!((c.re - x[i]).abs() < 1e-4);
        }
    }

    #[test]
    fn the_velocity_sum_equals_the_bin_by_bin_one() {
        let mut rng = Rng::new(8);
        for (n, band) in [
            (4096usize, (10.0, 1000.0)),
            (4096, (0.0, 1e9)),
            (4095, (0.0, 1e9)),
            (1000, (3.0, 7.0)),
            (64, (20.0, 10.0)),
        ] {
            let power: Vec<f32> = (0..n / 2 + 1).map(|_| rng.normal().abs() as f32).collect();
            let df = 0.5;
            let last = power.len() - 1;
            let mut want = 0.0f64;
            for (k, &p) in power.iter().enumerate().skip(1) {
                let f = k as f64 * df;
                if f < band.0 || f > band.1 {
                    continue;
                }
                let two = if k == last && n % 2 == 0 { 1.0 } else { 2.0 };
                let w = std::f64::consts::TAU * f;
                want += two * f64::from(p) / (w * w);
            }
            let want = want.sqrt() / n as f64;
            let got = velocity_rms_from_power(&power, n, df, band);
            assert!(
                (got - want).abs() <= 1e-12 * want.max(1e-300),
                "n {n} band {band:?}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn velocity_of_a_sine_acceleration() {
        // a = A sin(wt)  =>  v = -A/w cos(wt), RMS A/(w sqrt 2).
        let mut fft = FftEngine::new();
        let (fs, n, f, amp) = (10_000.0, 10_000usize, 50.0, 9.81f64);
        let x: Vec<f32> = (0..n)
            .map(|i| (amp * (std::f64::consts::TAU * f * i as f64 / fs).sin()) as f32)
            .collect();
        let want = amp / (std::f64::consts::TAU * f) / 2f64.sqrt();
        let got = velocity_rms(&mut fft, &x, fs, (10.0, 1000.0));
        assert!((got - want).abs() / want < 1e-4, "{got} vs {want}");
        let v = integrate_to_velocity(&mut fft, &x, fs, (10.0, 1000.0));
        let rms = (v.iter().map(|&s| f64::from(s).powi(2)).sum::<f64>() / n as f64).sqrt();
        assert!((rms - want).abs() / want < 1e-4);
        // Outside the band: nothing.
        assert!(velocity_rms(&mut fft, &x, fs, (100.0, 1000.0)) < want * 1e-3);
    }
}

#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Parseval for any length and content: the one-sided power of the real FFT equals
        /// the signal's energy.
        #[test]
        fn parseval_for_any_block(x in proptest::collection::vec(-10.0f32..10.0, 2..600)) {
            let mut fft = FftEngine::new();
            let n = x.len();
            let energy_t: f64 = x.iter().map(|&v| f64::from(v).powi(2)).sum();
            let mut buf = x.clone();
            let mut spec = vec![Complex32::new(0.0, 0.0); n / 2 + 1];
            fft.rfft(&mut buf, &mut spec);
            let mut energy_f = 0.0;
            for (k, c) in spec.iter().enumerate() {
                let nyquist = n.is_multiple_of(2) && k == n / 2;
                let two = if k == 0 || nyquist { 1.0 } else { 2.0 };
                energy_f += two * f64::from(c.norm_sqr());
            }
            energy_f /= n as f64;
            prop_assert!((energy_t - energy_f).abs() <= 1e-4 * energy_t.max(1.0));
        }

        /// The amplitude spectrum is linear: scaling the block scales every bin.
        #[test]
        fn amplitude_spectrum_scales(x in proptest::collection::vec(-1.0f32..1.0, 64..512), g in 0.1f32..10.0) {
            let mut fft = FftEngine::new();
            let a = amplitude_spectrum(&mut fft, &x);
            let y: Vec<f32> = x.iter().map(|v| v * g).collect();
            let b = amplitude_spectrum(&mut fft, &y);
            for (p, q) in a.iter().zip(&b) {
                prop_assert!((p * g - q).abs() <= 1e-4 * (1.0 + q.abs()));
            }
        }
    }
}
