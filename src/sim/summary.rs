//! The figures a run reports: static bearing loads, natural frequencies, statistics of the
//! output signal, and the spectrum lines of bearing 1 named by defect family (VC, 2VC,
//! VC ± k·FTF in the displacement; FTF, 2xBSF ± k·FTF, BPFO, BPFI ± 1x in the squared
//! envelope of the acceleration), each with its height over the local floor.

use super::params::{BEARING_NODES, Params};
use super::spectrum::{self, Spectrum};
use super::{Run, Signal};
use crate::bearing::DefectFrequencies;

/// Lower edge of the high-frequency band of the acceleration, Hz (above the low
/// harmonics of the bearing lines at the paper's speeds).
pub const HF_BAND_LOW_HZ: f64 = 500.0;

/// One bearing's static load.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BearingLoad {
    /// Bearing number 1..3.
    pub bearing: usize,
    /// Node it sits at.
    pub node: &'static str,
    /// Vertical force on the shaft, N.
    pub fy_n: f64,
    /// Horizontal force on the shaft, N.
    pub fz_n: f64,
}

/// The static point.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StaticSummary {
    /// Loads of the three bearings.
    pub bearing_loads: Vec<BearingLoad>,
    /// Sum of the vertical loads, N.
    pub load_sum_n: f64,
    /// Weight of the rotor, N.
    pub weight_n: f64,
    /// Coupling force on r2 (y, z), N.
    pub coupling_force_n: [f64; 2],
    /// Vertical displacement of bearing 1, m.
    pub bearing1_y_m: f64,
    /// Newton iterations.
    pub newton_iterations: usize,
}

/// Statistics of a signal.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SignalStats {
    /// Channel name, e.g. `r1_y_acceleration`.
    pub channel: String,
    /// SI unit.
    pub unit: &'static str,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Samples.
    pub samples: usize,
    /// RMS about the mean.
    pub rms: f64,
    /// Largest |x − mean|.
    pub peak: f64,
    /// Kurtosis (3 for Gaussian noise).
    pub kurtosis: f64,
}

impl SignalStats {
    /// Statistics of `s`.
    pub fn of(s: &Signal) -> SignalStats {
        SignalStats::of_samples(s.spec.name(), s.spec.quantity.unit(), s.rate_hz, &s.samples)
    }

    fn of_samples(channel: String, unit: &'static str, rate_hz: f64, x: &[f64]) -> SignalStats {
        let mean = x.iter().sum::<f64>() / x.len().max(1) as f64;
        SignalStats {
            channel,
            unit,
            rate_hz,
            samples: x.len(),
            rms: spectrum::rms(x),
            peak: x.iter().fold(0.0f64, |m, v| m.max((v - mean).abs())),
            kurtosis: spectrum::kurtosis(x),
        }
    }
}

/// A predicted line looked up in a spectrum.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NamedLine {
    /// Name by family: `VC`, `2VC+FTF`, `2xBSF-FTF`, `BPFI+1x` …
    pub name: String,
    /// Predicted frequency, Hz.
    pub freq_hz: f64,
    /// Where the largest bin within ±2 bins is, Hz.
    pub found_hz: f64,
    /// Its amplitude (m for displacement, (m/s²)² for the squared envelope).
    pub amplitude: f64,
    /// Amplitude over the median of the spectrum within ±10 Hz.
    pub over_floor: f64,
}

/// One of the strongest observed lines, with the family name it matches, if any.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ObservedLine {
    /// Frequency, Hz.
    pub freq_hz: f64,
    /// Amplitude.
    pub amplitude: f64,
    /// Amplitude over the local median.
    pub over_floor: f64,
    /// Family names of the predicted lines within 2 bins, joined by ` = ` where several
    /// coincide (this bearing's geometry makes many coincide).
    pub name: Option<String>,
}

/// Everything `rotorwatch simulate --json` prints about a run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Shaft speed, r/min.
    pub rpm: f64,
    /// Bearing catalogue name (`custom` for a geometry given in the parameters).
    pub bearing: String,
    /// Rolling elements.
    pub bearing_z: u32,
    /// Ball diameter, m.
    pub bearing_ball_m: f64,
    /// Pitch diameter, m.
    pub bearing_pitch_m: f64,
    /// Defect kind.
    pub defect: &'static str,
    /// Defective bearing 1..3 (0 when healthy).
    pub defect_bearing: usize,
    /// Defect width, m (0 when healthy).
    pub defect_width_m: f64,
    /// Defect depth from eq. 1, m (0 when healthy).
    pub defect_depth_m: f64,
    /// Characteristic frequencies of the bearing at this speed, Hz.
    pub frequencies: DefectFrequencies,
    /// Static point.
    pub static_point: StaticSummary,
    /// Undamped natural frequencies at the static point, Hz.
    pub natural_frequencies_hz: Vec<f64>,
    /// RK4 step, s.
    pub dt_s: f64,
    /// RK4 steps taken.
    pub steps: u64,
    /// Discarded transient, s.
    pub transient_s: f64,
    /// The output channel.
    pub output: SignalStats,
    /// Vertical displacement of bearing 1.
    pub bearing1_displacement: SignalStats,
    /// Vertical acceleration of bearing 1, high-pass above [`HF_BAND_LOW_HZ`].
    pub bearing1_hf_acceleration: SignalStats,
    /// Band of the high-frequency acceleration and of its envelope, Hz.
    pub hf_band_hz: [f64; 2],
    /// Predicted lines in the displacement spectrum of bearing 1.
    pub displacement_lines: Vec<NamedLine>,
    /// Predicted lines in the squared envelope spectrum of the bearing-1 acceleration.
    pub envelope_lines: Vec<NamedLine>,
    /// The strongest envelope lines below 4·BPFI, named where they match.
    pub envelope_top: Vec<ObservedLine>,
}

fn signed(k: i32, unit: &str) -> String {
    match k {
        0 => String::new(),
        1 => format!("+{unit}"),
        -1 => format!("-{unit}"),
        k if k > 0 => format!("+{k}{unit}"),
        k => format!("{k}{unit}"),
    }
}

fn harmonic(h: u32, name: &str) -> String {
    if h == 1 {
        name.to_string()
    } else if name.starts_with(|c: char| c.is_ascii_digit()) {
        format!("{h}x{name}")
    } else {
        format!("{h}{name}")
    }
}

/// Predicted displacement lines: 1x, FTF, 2xBSF, and VC, 2VC, 3VC with ±1, ±2 FTF.
pub fn displacement_candidates(f: &DefectFrequencies) -> Vec<(String, f64)> {
    let mut v = vec![
        ("1x".to_string(), f.shaft_hz),
        ("FTF".to_string(), f.ftf_hz),
        ("2xBSF".to_string(), 2.0 * f.bsf_hz),
    ];
    for h in 1..=3u32 {
        for k in [0, -1, 1, -2, 2] {
            v.push((
                format!("{}{}", harmonic(h, "VC"), signed(k, "FTF")),
                f64::from(h) * f.bpfo_hz + f64::from(k) * f.ftf_hz,
            ));
        }
    }
    v
}

/// Predicted envelope lines: harmonics 1–6 of the shaft, FTF, BPFO, BPFI and 2xBSF, and for
/// harmonics 1–4 the sidebands 2xBSF ± 1, 2 FTF and BPFI, BPFO ± 1, 2 x shaft; simplest
/// names first, so that where several coincide (2xBSF + 2·FTF = BPFO for the paper's
/// bearing) the plain family leads.
pub fn envelope_candidates(f: &DefectFrequencies) -> Vec<(String, f64)> {
    let mut v = Vec::new();
    for h in 1..=6u32 {
        let hf = f64::from(h);
        v.push((format!("{h}x"), hf * f.shaft_hz));
        v.push((harmonic(h, "FTF"), hf * f.ftf_hz));
        v.push((harmonic(h, "BPFO"), hf * f.bpfo_hz));
        v.push((harmonic(h, "BPFI"), hf * f.bpfi_hz));
        v.push((harmonic(h, "2xBSF"), hf * 2.0 * f.bsf_hz));
    }
    for h in 1..=4u32 {
        let hf = f64::from(h);
        for k in [-1, 1, -2, 2] {
            let kf = f64::from(k);
            v.push((
                format!("{}{}", harmonic(h, "2xBSF"), signed(k, "FTF")),
                hf * 2.0 * f.bsf_hz + kf * f.ftf_hz,
            ));
            v.push((
                format!("{}{k:+}x", harmonic(h, "BPFI")),
                hf * f.bpfi_hz + kf * f.shaft_hz,
            ));
            v.push((
                format!("{}{k:+}x", harmonic(h, "BPFO")),
                hf * f.bpfo_hz + kf * f.shaft_hz,
            ));
        }
    }
    v
}

fn look_up(s: &Spectrum, name: &str, f: f64) -> NamedLine {
    let (found_hz, amplitude) = s.peak_near(f, 2.0 * s.df_hz);
    let floor = s.median_in((f - 10.0).max(0.0), f + 10.0);
    NamedLine {
        name: name.to_string(),
        freq_hz: f,
        found_hz,
        amplitude,
        over_floor: if floor > 0.0 {
            amplitude / floor
        } else {
            f64::INFINITY
        },
    }
}

/// Summarises a run. `displacement` and `acceleration` are the vertical signals of
/// bearing 1 (any signal of the run can stand in; the names say what they are).
pub fn summarize(
    run: &Run,
    output: &Signal,
    displacement: &Signal,
    acceleration: &Signal,
) -> Summary {
    let p: &Params = &run.prepared.params;
    let f = p.geometry.frequencies_at_rpm(p.rpm);
    let st = &run.prepared.static_solution;
    let bearing_loads = st
        .bearing_loads_n
        .iter()
        .enumerate()
        .map(|(b, l)| BearingLoad {
            bearing: b + 1,
            node: BEARING_NODES[b].name(),
            fy_n: l[0],
            fz_n: l[1],
        })
        .collect();
    let rate = acceleration.rate_hz;
    let hf_band = [
        HF_BAND_LOW_HZ.max(3.0 * f.bpfi_hz).min(0.2 * rate),
        (0.4 * rate).min(10_000.0_f64.max(0.2 * rate)),
    ];
    let hf = spectrum::band_limited(&acceleration.samples, rate, hf_band[0], hf_band[1]);
    let ds = spectrum::amplitude_spectrum(&displacement.samples, displacement.rate_hz);
    let es = spectrum::envelope_spectrum(&acceleration.samples, rate, hf_band[0], hf_band[1]);
    let dc = displacement_candidates(&f);
    let ec = envelope_candidates(&f);
    let envelope_top = es
        .top_peaks(0.5, 4.0 * f.bpfi_hz, 12)
        .into_iter()
        .map(|(fr, a)| {
            let floor = es.median_in((fr - 10.0).max(0.0), fr + 10.0);
            ObservedLine {
                freq_hz: fr,
                amplitude: a,
                over_floor: if floor > 0.0 {
                    a / floor
                } else {
                    f64::INFINITY
                },
                name: {
                    let names: Vec<&str> = ec
                        .iter()
                        .filter(|(_, c)| (c - fr).abs() <= 2.0 * es.df_hz)
                        .map(|(n, _)| n.as_str())
                        .collect();
                    (!names.is_empty()).then(|| names.join(" = "))
                },
            }
        })
        .collect();
    let defective = p.defect.kind != super::DefectKind::None;
    Summary {
        rpm: p.rpm,
        bearing: p.geometry.name.clone(),
        bearing_z: p.geometry.n_elements,
        bearing_ball_m: p.geometry.ball_diameter_m,
        bearing_pitch_m: p.geometry.pitch_diameter_m,
        defect: p.defect.kind.name(),
        defect_bearing: if defective { p.defect.bearing + 1 } else { 0 },
        defect_width_m: if defective { p.defect.width_m } else { 0.0 },
        defect_depth_m: if defective { p.defect_depth_m() } else { 0.0 },
        frequencies: f,
        static_point: StaticSummary {
            bearing_loads,
            load_sum_n: st.bearing_loads_n.iter().map(|l| l[0]).sum(),
            weight_n: p.weight_n(),
            coupling_force_n: st.coupling_force_n,
            bearing1_y_m: st.q[2],
            newton_iterations: st.iterations,
        },
        natural_frequencies_hz: run.prepared.natural_hz.clone(),
        dt_s: p.dt,
        steps: run.steps,
        transient_s: run.record_start_s,
        output: SignalStats::of(output),
        bearing1_displacement: SignalStats::of(displacement),
        bearing1_hf_acceleration: SignalStats::of_samples(
            format!("{}_hf", acceleration.spec.name()),
            acceleration.spec.quantity.unit(),
            rate,
            &hf,
        ),
        hf_band_hz: hf_band,
        displacement_lines: dc.iter().map(|(n, fr)| look_up(&ds, n, *fr)).collect(),
        envelope_lines: ec.iter().map(|(n, fr)| look_up(&es, n, *fr)).collect(),
        envelope_top,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bearing::Catalogue;

    #[test]
    fn candidate_names_read_as_an_analyst_writes_them() {
        let f = Catalogue::builtin()
            .get("paper")
            .unwrap()
            .frequencies_at_rpm(600.0);
        let d: Vec<String> = displacement_candidates(&f)
            .into_iter()
            .map(|c| c.0)
            .collect();
        for n in ["VC", "VC-FTF", "2VC+FTF", "3VC-2FTF", "FTF", "2xBSF"] {
            assert!(d.iter().any(|x| x == n), "{n} missing from {d:?}");
        }
        let e: Vec<String> = envelope_candidates(&f).into_iter().map(|c| c.0).collect();
        for n in [
            "1x",
            "2x",
            "FTF",
            "2FTF",
            "BPFO",
            "2BPFO",
            "BPFI+1x",
            "BPFI-2x",
            "2xBSF-FTF",
            "2x2xBSF",
        ] {
            assert!(e.iter().any(|x| x == n), "{n} missing from {e:?}");
        }
    }
}
