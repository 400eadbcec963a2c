//! Small spectral helpers for the simulator's summary and its tests: an amplitude
//! spectrum, a squared envelope spectrum of a band, a band-limited copy of a signal,
//! statistics and peak look-up. Deliberately simple (one transform of the whole record,
//! allocating); the analysis chain proper lives in `crate::dsp`.

use realfft::RealFftPlanner;
use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use std::f64::consts::PI;

/// A one-sided amplitude spectrum on a uniform grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Bin spacing, Hz.
    pub df_hz: f64,
    /// Amplitude per bin (a sinusoid of amplitude A on a bin reads A).
    pub amp: Vec<f64>,
}

impl Spectrum {
    /// Frequency of bin `k`, Hz.
    pub fn freq(&self, k: usize) -> f64 {
        k as f64 * self.df_hz
    }

    /// Largest amplitude within ±`tol_hz` of `f_hz`, with its frequency (Hz, amplitude).
    pub fn peak_near(&self, f_hz: f64, tol_hz: f64) -> (f64, f64) {
        let lo = ((f_hz - tol_hz) / self.df_hz).floor().max(0.0) as usize;
        let hi = (((f_hz + tol_hz) / self.df_hz).ceil() as usize).min(self.amp.len() - 1);
        let mut best = (f_hz, 0.0);
        for k in lo..=hi {
            if self.amp[k] > best.1 {
                best = (self.freq(k), self.amp[k]);
            }
        }
        best
    }

    /// Median amplitude in [f_lo, f_hi] Hz: the local floor.
    ///
    /// # Panics
    /// If the band holds no bin of the spectrum.
    pub fn median_in(&self, f_lo: f64, f_hi: f64) -> f64 {
        let lo = (f_lo / self.df_hz).floor().max(0.0) as usize;
        let hi = ((f_hi / self.df_hz).ceil() as usize).min(self.amp.len() - 1);
        let mut v: Vec<f64> = self.amp[lo..=hi].to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    /// The `n` largest local maxima in [f_lo, f_hi] Hz, strongest first (Hz, amplitude).
    pub fn top_peaks(&self, f_lo: f64, f_hi: f64, n: usize) -> Vec<(f64, f64)> {
        let lo = ((f_lo / self.df_hz).ceil() as usize).max(1);
        let hi = ((f_hi / self.df_hz).floor() as usize).min(self.amp.len() - 2);
        let mut p: Vec<(f64, f64)> = (lo..=hi)
            .filter(|&k| self.amp[k] > self.amp[k - 1] && self.amp[k] >= self.amp[k + 1])
            .map(|k| (self.freq(k), self.amp[k]))
            .collect();
        p.sort_by(|a, b| b.1.total_cmp(&a.1));
        p.truncate(n);
        p
    }
}

/// Hann-windowed, amplitude-corrected one-sided spectrum of `x` (mean removed).
///
/// # Panics
/// If `x` is empty.
pub fn amplitude_spectrum(x: &[f64], rate_hz: f64) -> Spectrum {
    let n = x.len();
    let mean = x.iter().sum::<f64>() / n as f64;
    let mut buf: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(i, v)| (v - mean) * hann(i, n))
        .collect();
    let mut planner = RealFftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(n);
    let mut out = fft.make_output_vec();
    fft.process(&mut buf, &mut out)
        .expect("buffer sizes from the plan");
    // Hann coherent gain 1/2; one-sided doubling.
    let scale = 2.0 / (0.5 * n as f64);
    Spectrum {
        df_hz: rate_hz / n as f64,
        amp: out.iter().map(|c| c.norm() * scale).collect(),
    }
}

fn hann(i: usize, n: usize) -> f64 {
    0.5 - 0.5 * (2.0 * PI * i as f64 / n as f64).cos()
}

/// `x` with everything outside [f_lo, f_hi] Hz removed (brick-wall in the frequency
/// domain of the whole record).
///
/// # Panics
/// If `x` is empty.
pub fn band_limited(x: &[f64], rate_hz: f64, f_lo: f64, f_hi: f64) -> Vec<f64> {
    let n = x.len();
    let mut planner = RealFftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(n);
    let inv = planner.plan_fft_inverse(n);
    let mut buf = x.to_vec();
    let mut spec = fwd.make_output_vec();
    fwd.process(&mut buf, &mut spec).expect("plan sizes");
    let df = rate_hz / n as f64;
    for (k, c) in spec.iter_mut().enumerate() {
        let f = k as f64 * df;
        if f < f_lo || f > f_hi {
            *c = Complex::new(0.0, 0.0);
        }
    }
    // The DC and Nyquist bins must be real for the inverse real transform.
    spec[0].im = 0.0;
    if let Some(last) = spec.last_mut() {
        last.im = 0.0;
    }
    let mut out = inv.make_output_vec();
    inv.process(&mut spec, &mut out).expect("plan sizes");
    let s = 1.0 / n as f64;
    out.iter_mut().for_each(|v| *v *= s);
    out
}

/// The squared envelope of the band [f_lo, f_hi] Hz of `x`: |analytic signal|².
pub fn squared_envelope(x: &[f64], rate_hz: f64, f_lo: f64, f_hi: f64) -> Vec<f64> {
    let n = x.len();
    let mut planner = FftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(n);
    let inv = planner.plan_fft_inverse(n);
    let mut buf: Vec<Complex<f64>> = x.iter().map(|v| Complex::new(*v, 0.0)).collect();
    fwd.process(&mut buf);
    let df = rate_hz / n as f64;
    for (k, c) in buf.iter_mut().enumerate() {
        let f = k as f64 * df;
        // Keep positive frequencies in the band (doubled), drop the rest: analytic signal.
        if k == 0 || k >= n.div_ceil(2) || f < f_lo || f > f_hi {
            *c = Complex::new(0.0, 0.0);
        } else {
            *c *= 2.0;
        }
    }
    inv.process(&mut buf);
    let s = 1.0 / n as f64;
    buf.iter().map(|c| (c * s).norm_sqr()).collect()
}

/// Amplitude spectrum of the squared envelope of the band [f_lo, f_hi] Hz.
pub fn envelope_spectrum(x: &[f64], rate_hz: f64, f_lo: f64, f_hi: f64) -> Spectrum {
    amplitude_spectrum(&squared_envelope(x, rate_hz, f_lo, f_hi), rate_hz)
}

/// Root mean square about the mean.
pub fn rms(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n).sqrt()
}

/// Kurtosis (fourth standardised moment; 3 for Gaussian noise, 1.5 for a sinusoid).
pub fn kurtosis(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let m2 = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n;
    let m4 = x.iter().map(|v| (v - m).powi(4)).sum::<f64>() / n;
    m4 / (m2 * m2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn amplitude_of_a_bin_centred_tone() {
        let fs = 1000.0;
        let n = 4000;
        let x: Vec<f64> = (0..n)
            .map(|i| 0.7 * (2.0 * PI * 50.0 * i as f64 / fs).sin() + 0.2)
            .collect();
        let s = amplitude_spectrum(&x, fs);
        let (f, a) = s.peak_near(50.0, 1.0);
        assert!((f - 50.0).abs() < 1e-9 && (a - 0.7).abs() < 1e-9, "{f} {a}");
        assert!((kurtosis(&x) - 1.5).abs() < 1e-6);
    }

    #[test]
    fn envelope_of_an_amplitude_modulated_carrier() {
        let fs = 10_000.0;
        let n = 20_000;
        // (1 + 0.5 cos 2π·7t)·sin 2π·1000t: squared envelope has a line at 7 Hz of
        // amplitude 2·0.5 = 1 (and 0.125 at 14 Hz).
        let x: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                (1.0 + 0.5 * (2.0 * PI * 7.0 * t).cos()) * (2.0 * PI * 1000.0 * t).sin()
            })
            .collect();
        let e = envelope_spectrum(&x, fs, 500.0, 1500.0);
        let (_, a7) = e.peak_near(7.0, 0.1);
        let (_, a14) = e.peak_near(14.0, 0.1);
        assert!((a7 - 1.0).abs() < 1e-3, "{a7}");
        assert!((a14 - 0.125).abs() < 1e-3, "{a14}");
    }
}
