//! Anti-alias decimation by an integer factor and band-limited resampling to any rate,
//! both with Kaiser-windowed sinc filters.

use std::f64::consts::PI;

/// Zeroth-order modified Bessel function of the first kind (series), for the Kaiser
/// window.
fn bessel_i0(x: f64) -> f64 {
    let mut sum = 1.0;
    let mut term = 1.0;
    let q = x * x / 4.0;
    for k in 1..64 {
        term *= q / (k * k) as f64;
        sum += term;
        if term < 1e-17 * sum {
            break;
        }
    }
    sum
}

fn kaiser(t: f64, half_width: f64, beta: f64) -> f64 {
    let r = t / half_width;
    if r.abs() >= 1.0 {
        0.0
    } else {
        bessel_i0(beta * (1.0 - r * r).sqrt()) / bessel_i0(beta)
    }
}

fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-12 {
        1.0
    } else {
        (PI * x).sin() / (PI * x)
    }
}

/// Kaiser β for about 90 dB stop-band attenuation (Kaiser's formula, 0.1102·(A − 8.7)).
const BETA_90_DB: f64 = 0.1102 * (90.0 - 8.7);

/// A linear-phase low-pass FIR: cut-off `cutoff` as a fraction of the sample rate
/// (0 < cutoff < 0.5), `taps` coefficients (odd), unit gain at DC.
pub fn lowpass_fir(cutoff: f64, taps: usize) -> Vec<f32> {
    let taps = taps | 1;
    let mid = (taps / 2) as f64;
    let mut h: Vec<f64> = (0..taps)
        .map(|i| {
            let t = i as f64 - mid;
            2.0 * cutoff * sinc(2.0 * cutoff * t) * kaiser(t, mid + 1.0, BETA_90_DB)
        })
        .collect();
    let sum: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v /= sum);
    h.into_iter().map(|v| v as f32).collect()
}

/// Decimates by an integer `factor` after an anti-alias low-pass at 0.45·(fs/factor)
/// (90 dB stop band from the new Nyquist frequency). Only the kept outputs are computed;
/// the group delay is compensated, so output sample j sits at input sample j·factor.
pub fn decimate(x: &[f32], factor: usize) -> Vec<f32> {
    if factor <= 1 {
        return x.to_vec();
    }
    // Transition from 0.4 to 0.5 of the new rate: width 0.1/factor of fs.
    let taps = ((90.0 - 8.0) / (2.285 * 2.0 * PI * 0.1 / factor as f64)) as usize + 1;
    let h = lowpass_fir(0.45 / factor as f64, taps);
    let half = h.len() / 2;
    let n_out = x.len().div_ceil(factor);
    let mut out = Vec::with_capacity(n_out);
    for j in 0..n_out {
        let c = j * factor;
        let mut acc = 0.0f32;
        for (i, &hv) in h.iter().enumerate() {
            let idx = c as isize + i as isize - half as isize;
            if idx >= 0 && (idx as usize) < x.len() {
                acc += hv * x[idx as usize];
            }
        }
        out.push(acc);
    }
    out
}

/// Resamples from `fs_in` to `fs_out` (any ratio) by band-limited interpolation with a
/// Kaiser-windowed sinc whose cut-off is 0.45 of the lower of the two rates.
pub fn resample(x: &[f32], fs_in: f64, fs_out: f64) -> Vec<f32> {
    if x.is_empty() || !(fs_in > 0.0 && fs_out > 0.0) {
        return Vec::new();
    }
    if (fs_in - fs_out).abs() < 1e-9 * fs_in {
        return x.to_vec();
    }
    let cutoff_hz = 0.45 * fs_in.min(fs_out);
    let fc = cutoff_hz / fs_in; // cut-off in cycles per input sample
    // Half-width in input samples: enough zero crossings for ~90 dB with a transition
    // band of 0.05 of the lower rate.
    let transition = 0.05 * fs_in.min(fs_out) / fs_in;
    let half = ((90.0 - 8.0) / (2.285 * 2.0 * PI * transition) / 2.0).ceil() + 1.0;
    let n_out = ((x.len() as f64) * fs_out / fs_in).floor() as usize;
    let mut out = Vec::with_capacity(n_out);
    for j in 0..n_out {
        let t = j as f64 * fs_in / fs_out;
        let lo = (t - half).ceil().max(0.0) as usize;
        let hi = ((t + half).floor() as usize).min(x.len() - 1);
        let mut acc = 0.0f64;
        for (i, &xv) in x.iter().enumerate().take(hi + 1).skip(lo) {
            let d = t - i as f64;
            acc += f64::from(xv) * 2.0 * fc * sinc(2.0 * fc * d) * kaiser(d, half, BETA_90_DB);
        }
        out.push(acc as f32);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::fft::FftEngine;
    use crate::dsp::spectrum::amplitude_spectrum;

    fn tone(fs: f64, f: f64, n: usize) -> Vec<f32> {
        (0..n)
            .map(|i| (std::f64::consts::TAU * f * i as f64 / fs).sin() as f32)
            .collect()
    }

    #[test]
    fn decimation_keeps_the_band_and_rejects_aliases() {
        let mut fft = FftEngine::new();
        let fs = 48_000.0;
        let n = 48_000 * 2;
        // 1000 Hz stays; 10 kHz would alias to 2 kHz at 12 kHz and must be gone.
        let x: Vec<f32> = tone(fs, 1000.0, n)
            .iter()
            .zip(tone(fs, 10_000.0, n))
            .map(|(a, b)| a + b)
            .collect();
        let y = decimate(&x, 4);
        assert_eq!(y.len(), n / 4);
        let seg = &y[1000..1000 + 16384];
        let a = amplitude_spectrum(&mut fft, seg);
        let df = 12_000.0 / 16384.0;
        let at = |f: f64| {
            let k = (f / df).round() as usize;
            crate::dsp::peaks::max_in_range(&a, k - 3, k + 3)
                .unwrap()
                .height
        };
        assert!((at(1000.0) - 1.0).abs() < 0.05, "{}", at(1000.0));
        assert!(at(2000.0) < 1e-4, "alias {}", at(2000.0));
    }

    #[test]
    fn resampling_preserves_a_tone() {
        let mut fft = FftEngine::new();
        let x = tone(100_000.0, 440.0, 100_000);
        let y = resample(&x, 100_000.0, 25_600.0);
        assert_eq!(y.len(), 25_600);
        // Compare with the tone sampled directly at the new rate, away from the edges.
        let want = tone(25_600.0, 440.0, 25_600);
        for i in 200..25_400 {
            assert!(
                (y[i] - want[i]).abs() < 2e-3,
                "sample {i}: {} vs {}",
                y[i],
                want[i]
            );
        }
        let a = amplitude_spectrum(&mut fft, &y[..16384]);
        assert!(a.iter().cloned().fold(0.0f32, f32::max) > 0.9);
    }
}
