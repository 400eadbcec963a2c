//! From the integrator's rate to the sensor's: band-limited fractional resampling with a
//! Kaiser-windowed sinc anti-alias filter, and the optional sensor model (a mounted
//! resonance and additive white noise at a given SNR).

use super::params::Sensor;
use crate::rng::Rng;
use std::f64::consts::PI;

/// Stop-band attenuation of the anti-alias filter, dB.
pub const ANTI_ALIAS_ATTENUATION_DB: f64 = 80.0;
/// Pass band of the resampled signal as a fraction of the output rate (flat to 0.4·fs, with
/// the rejection band from the output Nyquist frequency 0.5·fs).
pub const PASS_BAND_FRACTION: f64 = 0.4;

const TABLE_RES: usize = 512;

/// A resampler from `in_rate_hz` to a lower (or equal) `out_rate_hz`.
#[derive(Debug, Clone)]
pub struct Resampler {
    in_rate_hz: f64,
    out_rate_hz: f64,
    half_len: usize,
    /// Kernel at u = k / TABLE_RES input samples, k = 0 ..= half_len·TABLE_RES + 1.
    table: Vec<f64>,
    identity: bool,
}

fn bessel_i0(x: f64) -> f64 {
    let mut sum = 1.0;
    let mut term = 1.0;
    let q = x * x / 4.0;
    for k in 1..200 {
        term *= q / (k as f64 * k as f64);
        sum += term;
        if term < 1e-17 * sum {
            break;
        }
    }
    sum
}

impl Resampler {
    /// Designs the filter: cut-off halfway between the pass-band edge 0.4·fs_out and the
    /// output Nyquist frequency, Kaiser window for [`ANTI_ALIAS_ATTENUATION_DB`], length
    /// from Kaiser's formula for that transition band.
    ///
    /// # Panics
    /// If a rate is not positive or `out_rate_hz > in_rate_hz`.
    pub fn new(in_rate_hz: f64, out_rate_hz: f64) -> Resampler {
        assert!(
            in_rate_hz > 0.0 && out_rate_hz > 0.0,
            "rates must be positive"
        );
        assert!(
            out_rate_hz <= in_rate_hz * (1.0 + 1e-12),
            "only down-sampling is supported"
        );
        if ((in_rate_hz - out_rate_hz) / in_rate_hz).abs() < 1e-12 {
            return Resampler {
                in_rate_hz,
                out_rate_hz,
                half_len: 0,
                table: vec![1.0],
                identity: true,
            };
        }
        let ratio = out_rate_hz / in_rate_hz;
        let fc = 0.5 * (PASS_BAND_FRACTION + 0.5) * ratio; // cycles per input sample
        let transition = (0.5 - PASS_BAND_FRACTION) * ratio;
        let a = ANTI_ALIAS_ATTENUATION_DB;
        let beta = 0.1102 * (a - 8.7);
        let taps = (a - 7.95) / (2.285 * 2.0 * PI * transition);
        let half_len = (taps / 2.0).ceil() as usize + 1;
        let n = half_len * TABLE_RES + 2;
        let i0b = bessel_i0(beta);
        let table = (0..n)
            .map(|k| {
                let u = k as f64 / TABLE_RES as f64;
                let r = u / half_len as f64;
                if r >= 1.0 {
                    return 0.0;
                }
                let x = 2.0 * fc * u;
                let sinc = if x == 0.0 {
                    1.0
                } else {
                    (PI * x).sin() / (PI * x)
                };
                2.0 * fc * sinc * bessel_i0(beta * (1.0 - r * r).sqrt()) / i0b
            })
            .collect();
        Resampler {
            in_rate_hz,
            out_rate_hz,
            half_len,
            table,
            identity: false,
        }
    }

    /// Input samples the kernel reaches on each side of an output instant; a record
    /// should extend that far beyond the output span.
    pub fn half_len(&self) -> usize {
        self.half_len
    }

    /// Output rate, Hz.
    pub fn out_rate_hz(&self) -> f64 {
        self.out_rate_hz
    }

    #[inline]
    fn kernel(&self, u: f64) -> f64 {
        let x = u.abs() * TABLE_RES as f64;
        let k = x as usize;
        if k + 1 >= self.table.len() {
            return 0.0;
        }
        let f = x - k as f64;
        self.table[k] * (1.0 - f) + self.table[k + 1] * f
    }

    /// One output sample at input position `c` (in input samples from `x[0]`); input
    /// beyond the ends of `x` counts as absent (the kernel is cut).
    #[inline]
    pub fn sample_at(&self, x: &[f64], c: f64) -> f64 {
        if self.identity {
            let i = c.round() as isize;
            return if i >= 0 && (i as usize) < x.len() {
                x[i as usize]
            } else {
                0.0
            };
        }
        let l = self.half_len as isize;
        let ci = c.floor() as isize;
        let lo = (ci - l + 1).max(0);
        let hi = (ci + l).min(x.len() as isize - 1);
        let mut acc = 0.0;
        for n in lo..=hi {
            acc += x[n as usize] * self.kernel(c - n as f64);
        }
        acc
    }

    /// Input samples per output sample.
    pub fn ratio(&self) -> f64 {
        self.in_rate_hz / self.out_rate_hz
    }

    /// `n_out` output samples; output sample k is at input position `start + k·fs_in/fs_out`
    /// (in input samples). Input beyond the ends counts as absent (the kernel is cut).
    pub fn process(&self, x: &[f64], start: f64, n_out: usize) -> Vec<f64> {
        let step = self.ratio();
        (0..n_out)
            .map(|k| self.sample_at(x, start + k as f64 * step))
            .collect()
    }
}

/// The sensor model as a filter that keeps its state between blocks: the mounted
/// resonance (second order, unity gain at low frequency, bilinear transform pre-warped at
/// the resonance), then additive white Gaussian noise of a set RMS.
#[derive(Debug, Clone)]
pub struct SensorFilter {
    /// b0, b1, b2, a1, a2 of the resonance, if any.
    coef: Option<[f64; 5]>,
    /// x[n-1], x[n-2], y[n-1], y[n-2]; `None` until the first sample primes it at rest.
    state: Option<[f64; 4]>,
    sigma: f64,
    rng: Rng,
    spare: Option<f64>,
}

impl SensorFilter {
    /// The filter of `sensor` at `rate_hz`, with noise of RMS `noise_sigma`.
    pub fn new(sensor: &Sensor, rate_hz: f64, noise_sigma: f64) -> SensorFilter {
        let coef = sensor.resonance.map(|(f0, zeta)| {
            let w0 = 2.0 * PI * f0;
            let k = w0 / (w0 / (2.0 * rate_hz)).tan();
            let a0 = k * k + 2.0 * zeta * w0 * k + w0 * w0;
            let b0 = w0 * w0 / a0;
            [
                b0,
                2.0 * b0,
                b0,
                (2.0 * w0 * w0 - 2.0 * k * k) / a0,
                (k * k - 2.0 * zeta * w0 * k + w0 * w0) / a0,
            ]
        });
        SensorFilter {
            coef,
            state: None,
            sigma: noise_sigma,
            rng: Rng::new(sensor.seed ^ 0x9e37_79b9_7f4a_7c15),
            spare: None,
        }
    }

    /// Sets the RMS of the additive noise.
    pub fn set_noise_sigma(&mut self, sigma: f64) {
        self.sigma = sigma;
    }

    /// The resonance, in place.
    pub fn resonate(&mut self, x: &mut [f64]) {
        let Some([b0, b1, b2, a1, a2]) = self.coef else {
            return;
        };
        let Some(&first) = x.first() else {
            return;
        };
        // Start at rest on the first sample, so that a DC offset rings no transient.
        let [mut x1, mut x2, mut y1, mut y2] = self.state.unwrap_or([first; 4]);
        for s in x.iter_mut() {
            let y = b0 * *s + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
            x2 = x1;
            x1 = *s;
            y2 = y1;
            y1 = y;
            *s = y;
        }
        self.state = Some([x1, x2, y1, y2]);
    }

    /// The noise, in place.
    pub fn add_noise(&mut self, x: &mut [f64]) {
        if self.sigma <= 0.0 {
            return;
        }
        for s in x.iter_mut() {
            let g = match self.spare.take() {
                Some(g) => g,
                None => {
                    let (g0, g1) = self.rng.gauss_pair();
                    self.spare = Some(g1);
                    g0
                }
            };
            *s += self.sigma * g;
        }
    }
}

/// RMS noise of `sensor` for a signal of RMS `signal_rms`: the SNR part and the absolute
/// floor, added in power.
pub fn noise_sigma(sensor: &Sensor, signal_rms: f64) -> f64 {
    let relative = sensor
        .snr_db
        .map_or(0.0, |snr_db| signal_rms / 10f64.powf(snr_db / 20.0));
    relative.hypot(sensor.noise_rms)
}

/// Applies the sensor model in place to a whole record sampled at `rate_hz`: the mounted
/// resonance, then white Gaussian noise of RMS [`noise_sigma`] of the resonated record.
pub fn apply_sensor(sensor: &Sensor, x: &mut [f64], rate_hz: f64) {
    let mut f = SensorFilter::new(sensor, rate_hz, 0.0);
    f.resonate(x);
    let n = x.len().max(1) as f64;
    let mean = x.iter().sum::<f64>() / n;
    let rms = (x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n).sqrt();
    f.set_noise_sigma(noise_sigma(sensor, rms));
    f.add_noise(x);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(f: f64, fs: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| (2.0 * PI * f * i as f64 / fs).sin())
            .collect()
    }

    #[test]
    fn pass_band_tone_survives_and_alias_is_suppressed() {
        let (fin, fout) = (100_000.0, 25_600.0);
        let r = Resampler::new(fin, fout);
        let n = 100_000;
        let l = r.half_len() as f64;
        // 5 kHz (pass band) keeps its amplitude within 0.1 %.
        let x = tone(5_000.0, fin, n);
        let y = r.process(&x, l, 20_000);
        let expect: Vec<f64> = (0..20_000)
            .map(|k| (2.0 * PI * 5_000.0 * (l + k as f64 * fin / fout) / fin).sin())
            .collect();
        let err = y
            .iter()
            .zip(&expect)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(err < 1e-3, "pass-band error {err}");
        // 20 kHz would alias to 5.6 kHz; it must come out below -70 dB.
        let x = tone(20_000.0, fin, n);
        let y = r.process(&x, l, 20_000);
        let peak = y.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(peak < 10f64.powf(-70.0 / 20.0), "alias peak {peak}");
    }

    #[test]
    fn noise_has_the_requested_snr() {
        let mut x = tone(100.0, 25_600.0, 256_000);
        let clean = x.clone();
        let s = Sensor {
            resonance: None,
            snr_db: Some(20.0),
            noise_rms: 0.0,
            seed: 7,
        };
        apply_sensor(&s, &mut x, 25_600.0);
        let noise: f64 = x
            .iter()
            .zip(&clean)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>();
        let sig: f64 = clean.iter().map(|a| a * a).sum::<f64>();
        let snr = 10.0 * (sig / noise).log10();
        assert!((snr - 20.0).abs() < 0.1, "SNR {snr} dB");
    }

    #[test]
    fn resonance_amplifies_at_its_frequency() {
        let fs = 25_600.0;
        let s = Sensor {
            resonance: Some((5_000.0, 0.05)),
            snr_db: None,
            noise_rms: 0.0,
            seed: 0,
        };
        let gain = |f: f64| {
            let mut x = tone(f, fs, 51_200);
            apply_sensor(&s, &mut x, fs);
            x[25_600..].iter().fold(0.0f64, |m, v| m.max(v.abs()))
        };
        // A second-order resonance peaks at 1/(2ζ) = 10 and passes low frequencies at 1.
        assert!((gain(5_000.0) - 10.0).abs() < 0.5, "{}", gain(5_000.0));
        assert!((gain(100.0) - 1.0).abs() < 0.01, "{}", gain(100.0));
    }
}
