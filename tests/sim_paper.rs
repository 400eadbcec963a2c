//! The paper's findings (Lu Xin, Zhang Junhong et al., figs. 4–5 and section 2.4; the
//! model and its resolutions in `rotorwatch::sim`) as tests of `rotorwatch::sim`, on the shipped parameters at 600 and
//! 1000 r/min.
//!
//! Run time: the paper discards 500 shaft periods; these tests start from the static
//! equilibrium and discard [`TRANSIENT_PERIODS`] periods instead (the slowest linearised
//! mode, 132 Hz with a few % damping, has decayed by then — the periodicity test checks
//! it), then record 4 s. Each case runs once and is shared between the tests.

use rotorwatch::bearing::{Catalogue, DefectFrequencies};
use rotorwatch::sim::spectrum::{
    Spectrum, amplitude_spectrum, band_limited, envelope_spectrum, kurtosis, rms, squared_envelope,
};
use rotorwatch::sim::{self, ChannelSpec, Params};
use std::sync::OnceLock;

/// Shaft periods discarded in the tests (the paper: 500).
const TRANSIENT_PERIODS: f64 = 30.0;
/// Recorded seconds (as the paper's figures).
const RECORD_S: f64 = 4.0;
/// Output rate of the tests, Hz.
const RATE: f64 = 25_600.0;
/// The high-frequency band of the acceleration: above the bearing-frequency lines and
/// their low harmonics (2VC at 1000 r/min is 240 Hz), up to the pass band of the output.
const HF_BAND: (f64, f64) = (500.0, 10_000.0);

struct Case {
    params: Params,
    freqs: DefectFrequencies,
    disp: Vec<f64>,
    acc: Vec<f64>,
    load_sum_n: f64,
}

fn params(kind: &str, rpm: f64, dt: f64, periods: f64, secs: f64) -> Params {
    let mut raw = Params::paper_rig_raw();
    raw.defect.kind = kind.into();
    raw.sim.rpm = rpm;
    raw.sim.dt = dt;
    raw.sim.transient_periods = periods;
    raw.sim.record_seconds = secs;
    raw.output.rate_hz = RATE;
    Params::from_raw(&raw, &Catalogue::builtin()).expect("test parameters are valid")
}

fn simulate(p: Params) -> Case {
    let run = sim::run(
        &p,
        &[ChannelSpec::BEARING1_DISP, ChannelSpec::BEARING1_ACCEL],
        &mut |_, _| {},
    )
    .expect("simulation runs");
    let load_sum_n = run
        .prepared
        .static_solution
        .bearing_loads_n
        .iter()
        .map(|l| l[0])
        .sum();
    let mut signals = run.signals.into_iter();
    Case {
        freqs: p.geometry.frequencies_at_rpm(p.rpm),
        params: p,
        disp: signals.next().unwrap().samples,
        acc: signals.next().unwrap().samples,
        load_sum_n,
    }
}

fn case(kind: &'static str, rpm: f64) -> &'static Case {
    static CELLS: [OnceLock<Case>; 8] = [const { OnceLock::new() }; 8];
    let i = match (kind, rpm as u32) {
        ("none", 600) => 0,
        ("ball", 600) => 1,
        ("none", 1000) => 2,
        ("ball", 1000) => 3,
        ("inner", 600) => 4,
        ("outer", 600) => 5,
        ("inner", 1000) => 6,
        ("outer", 1000) => 7,
        _ => unreachable!("no such case"),
    };
    CELLS[i].get_or_init(|| simulate(params(kind, rpm, 1e-5, TRANSIENT_PERIODS, RECORD_S)))
}

fn disp_spectrum(c: &Case) -> Spectrum {
    amplitude_spectrum(&c.disp, RATE)
}

fn acc_envelope(c: &Case) -> Spectrum {
    envelope_spectrum(&c.acc, RATE, HF_BAND.0, HF_BAND.1)
}

/// Amplitude of the line nearest `f` (±2 bins of 0.25 Hz).
fn line(s: &Spectrum, f: f64) -> f64 {
    s.peak_near(f, 2.0 * s.df_hz).1
}

/// A line's height over the median of the spectrum within ±10 Hz.
fn over_floor(s: &Spectrum, f: f64) -> f64 {
    line(s, f) / s.median_in(f - 10.0, f + 10.0)
}

/// Whether `f` is an integer multiple of `base` within `tol` (fraction of base).
fn is_multiple(f: f64, base: f64, tol: f64) -> bool {
    let k = (f / base).round();
    k >= 1.0 && (f - k * base).abs() <= tol * base
}

#[test]
fn static_bearing_loads_carry_the_rotor_weight() {
    for rpm in [600.0, 1000.0] {
        let c = case("none", rpm);
        let w = c.params.weight_n();
        // Acceptance: within 0.5 %.
        let err = (c.load_sum_n - w).abs() / w;
        assert!(err < 0.005, "loads sum {} N vs weight {w} N", c.load_sum_n);
    }
}

#[test]
fn healthy_response_is_periodic() {
    // Shaft (f_r) and cage-pass (VC = 187/26 f_r for this bearing) excitations share the
    // period 26/f_r; the healthy motion must repeat with it.
    for rpm in [600.0, 1000.0] {
        let c = case("none", rpm);
        let shift = (26.0 / c.freqs.shaft_hz * RATE).round() as usize;
        let n = c.disp.len() - shift;
        let a = &c.disp[..n];
        let b = &c.disp[shift..];
        let mean = a.iter().sum::<f64>() / n as f64;
        let diff = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt();
        let size = a.iter().map(|x| (x - mean).powi(2)).sum::<f64>().sqrt();
        // Tolerance: 1 % of the dynamic part (the transient left after 30 periods is far
        // below that).
        assert!(
            diff < 0.01 * size,
            "{rpm} r/min: mismatch {:.2e} of the motion",
            diff / size
        );
    }
}

#[test]
fn healthy_spectrum_has_vc_and_2vc_and_no_defect_lines() {
    for rpm in [600.0, 1000.0] {
        let c = case("none", rpm);
        let s = disp_spectrum(c);
        let vc = c.freqs.bpfo_hz;
        let a_vc = line(&s, vc);
        // VC and 2VC stand far above the floor (a factor 100 = 40 dB).
        assert!(
            over_floor(&s, vc) > 100.0,
            "{rpm}: VC {:.1}",
            over_floor(&s, vc)
        );
        assert!(
            over_floor(&s, 2.0 * vc) > 100.0,
            "{rpm}: 2VC {:.1}",
            over_floor(&s, 2.0 * vc)
        );
        // Nothing at FTF or 2xBSF: below 1e-3 of the VC line (-60 dB).
        for (name, f) in [
            ("FTF", c.freqs.ftf_hz),
            ("2xBSF", 2.0 * c.freqs.bsf_hz),
            ("VC-FTF", vc - c.freqs.ftf_hz),
            ("VC+FTF", vc + c.freqs.ftf_hz),
        ] {
            assert!(
                line(&s, f) < 1e-3 * a_vc,
                "{rpm} r/min: healthy {name} {:.2e} vs VC {a_vc:.2e}",
                line(&s, f)
            );
        }
    }
}

#[test]
fn ball_defect_puts_ftf_sidebands_beside_vc_and_its_multiples() {
    for rpm in [600.0, 1000.0] {
        let h = disp_spectrum(case("none", rpm));
        let c = case("ball", rpm);
        let s = disp_spectrum(c);
        let (vc, ftf) = (c.freqs.bpfo_hz, c.freqs.ftf_hz);
        for k in [1.0, 2.0] {
            for side in [-1.0, 1.0] {
                let f = k * vc + side * ftf;
                // A sideband must be a clear line (10x its local floor) and at least 100x the
                // healthy level at the same frequency.
                assert!(
                    over_floor(&s, f) > 10.0,
                    "{rpm}: {f:.2} Hz only {:.1}x floor",
                    over_floor(&s, f)
                );
                assert!(
                    line(&s, f) > 100.0 * line(&h, f),
                    "{rpm}: {f:.2} Hz {:.2e} vs healthy {:.2e}",
                    line(&s, f),
                    line(&h, f)
                );
            }
        }
    }
}

#[test]
fn ball_defect_envelope_is_led_by_ftf_and_2xbsf_families() {
    for rpm in [600.0, 1000.0] {
        let c = case("ball", rpm);
        let e = acc_envelope(c);
        let (ftf, bsf2) = (c.freqs.ftf_hz, 2.0 * c.freqs.bsf_hz);
        // The ten strongest envelope lines below 3x 2xBSF are all on the FTF grid
        // (2xBSF = 15 FTF for this bearing, so 2xBSF ± k FTF lies on it too); tolerance 2 %
        // of FTF plus a bin.
        let top = e.top_peaks(1.0, 3.0 * bsf2, 10);
        for (f, _) in &top {
            let tol = 0.02 + e.df_hz / ftf;
            assert!(
                is_multiple(*f, ftf, tol),
                "{rpm}: envelope line {f} Hz not on the FTF grid: {top:?}"
            );
        }
        // The strongest line is FTF itself (bursts once per cage revolution).
        assert!(
            (top[0].0 - ftf).abs() <= 2.0 * e.df_hz,
            "{rpm}: strongest {top:?}"
        );
        // 2xBSF and its FTF sidebands stand out of the floor (a factor 5).
        for k in [-1.0, 0.0, 1.0] {
            let f = bsf2 + k * ftf;
            assert!(
                over_floor(&e, f) > 5.0,
                "{rpm}: 2xBSF{k:+}FTF {:.1}x floor",
                over_floor(&e, f)
            );
        }
        // No shaft line leads: 1x is below the FTF line.
        assert!(line(&e, c.freqs.shaft_hz) < line(&e, ftf));
    }
}

#[test]
fn ball_defect_bursts_once_per_cage_revolution() {
    let c = case("ball", 600.0);
    let env = squared_envelope(&c.acc, RATE, HF_BAND.0, HF_BAND.1);
    // Smooth over 3 defect strikes (1/2xBSF = 15.8 ms), so one burst is one hump.
    let w = (3.0 / (2.0 * c.freqs.bsf_hz) * RATE) as usize;
    let mut smooth = vec![0.0; env.len() - w];
    let mut acc: f64 = env[..w].iter().sum();
    for i in 0..smooth.len() {
        smooth[i] = acc / w as f64;
        acc += env[i + w] - env[i];
    }
    let period = RATE / c.freqs.ftf_hz;
    let revs = (smooth.len() as f64 / period).floor() as usize;
    assert!(revs >= 15, "record holds {revs} cage revolutions");
    let mut peaks = Vec::new();
    for r in 0..revs {
        let seg = &smooth[(r as f64 * period) as usize..((r + 1) as f64 * period) as usize];
        let (imax, max) = seg
            .iter()
            .enumerate()
            .fold((0, 0.0f64), |b, (i, v)| if *v > b.1 { (i, *v) } else { b });
        let mut sorted = seg.to_vec();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        // A burst: the hump is 5x the revolution's median envelope.
        assert!(
            max > 5.0 * median,
            "revolution {r}: max/median {:.1}",
            max / median
        );
        peaks.push(r as f64 * period + imax as f64);
    }
    // Successive bursts are one cage period apart, within 10 %.
    for pair in peaks.windows(2) {
        let gap = (pair[1] - pair[0]) / period;
        assert!(
            (gap - 1.0).abs() < 0.10,
            "burst spacing {gap:.3} cage periods"
        );
    }
}

#[test]
fn ball_defect_raises_acceleration_kurtosis() {
    for rpm in [600.0, 1000.0] {
        let kh = kurtosis(&case("none", rpm).acc);
        let kb = kurtosis(&case("ball", rpm).acc);
        // "Several times": at least 3x the healthy value, and impulsive (above 6).
        assert!(
            kb > 3.0 * kh && kb > 6.0,
            "{rpm}: kurtosis ball {kb:.2} vs healthy {kh:.2}"
        );
    }
}

#[test]
fn faster_shaft_leaves_high_frequency_level_while_1x_grows() {
    let (a, b) = (case("ball", 600.0), case("ball", 1000.0));
    let hf = |c: &Case| rms(&band_limited(&c.acc, RATE, HF_BAND.0, HF_BAND.1));
    let change = hf(b) / hf(a) - 1.0;
    // Acceptance: the high-frequency acceleration RMS changes by less than 30 %.
    assert!(change.abs() < 0.30, "HF RMS change {:.1} %", 100.0 * change);
    // The 1x displacement (unbalance, ∝ ω²) grows: at least by half the ω² ratio 2.78.
    let x1 = |c: &Case| line(&disp_spectrum(c), c.freqs.shaft_hz);
    let growth = x1(b) / x1(a);
    assert!(growth > 1.39, "1x displacement grows only x{growth:.2}");
}

#[test]
fn inner_race_defect_shows_bpfi_with_shaft_sidebands() {
    for rpm in [600.0, 1000.0] {
        let c = case("inner", rpm);
        let e = acc_envelope(c);
        let (fi, fr) = (c.freqs.bpfi_hz, c.freqs.shaft_hz);
        for (name, f) in [
            ("BPFI", fi),
            ("BPFI-1x", fi - fr),
            ("BPFI+1x", fi + fr),
            ("1x", fr),
        ] {
            // Each line 5x its local floor.
            assert!(
                over_floor(&e, f) > 5.0,
                "{rpm}: {name}: {:.1}x floor",
                over_floor(&e, f)
            );
        }
        // The envelope is modulated by the shaft, not the cage: the FTF line stays low.
        assert!(
            line(&e, c.freqs.ftf_hz) < 0.2 * line(&e, fi),
            "{rpm}: FTF line"
        );
    }
}

#[test]
fn outer_race_defect_shows_bpfo_harmonics() {
    for rpm in [600.0, 1000.0] {
        let c = case("outer", rpm);
        let e = acc_envelope(c);
        let fo = c.freqs.bpfo_hz;
        // The five strongest envelope lines are BPFO harmonics (tolerance 2 bins).
        let top = e.top_peaks(1.0, 6.0 * fo, 5);
        for (f, _) in &top {
            assert!(
                is_multiple(*f, fo, 2.0 * e.df_hz / fo),
                "{rpm}: line {f} Hz is no BPFO harmonic: {top:?}"
            );
        }
        // A fixed defect sees every ball alike: no cage modulation to speak of.
        assert!(
            line(&e, c.freqs.ftf_hz) < 0.05 * line(&e, fo),
            "{rpm}: FTF line"
        );
    }
}

#[test]
fn halving_the_step_changes_the_faulty_rms_by_under_one_percent() {
    // Shorter runs (10 periods of transient, 1 s recorded) of each defect at 600 r/min.
    for kind in ["ball", "inner", "outer"] {
        let a = simulate(params(kind, 600.0, 1e-5, 10.0, 1.0));
        let b = simulate(params(kind, 600.0, 5e-6, 10.0, 1.0));
        for (name, x, y) in [
            ("acceleration", &a.acc, &b.acc),
            ("displacement", &a.disp, &b.disp),
        ] {
            let change = (rms(x) / rms(y) - 1.0).abs();
            assert!(
                change < 0.01,
                "{kind}: {name} RMS changes {:.2} %",
                100.0 * change
            );
        }
    }
}

/// `rotorwatch simulate … --out x.wav` then `rotorwatch analyze x.wav --bearing paper
/// --rpm 600` names the injected fault. The signal is made realistic as a recording would
/// be: 1 % random slip of the cage (without it every defect signal is exactly periodic and
/// pre-whitening removes it as a discrete component) and a 0.05 m/s² RMS background noise
/// (without it the healthy varying-compliance line at VC = BPFO is the only content).
#[test]
fn analyze_names_the_fault_that_simulate_injected() {
    let exe = env!("CARGO_BIN_EXE_rotorwatch");
    let dir = tempfile::tempdir().unwrap();
    for (fault, expect) in [
        ("none", "normal"),
        ("ball", "ball defect"),
        ("inner", "inner race defect"),
        ("outer", "outer race defect"),
    ] {
        let wav = dir.path().join(format!("{fault}.wav"));
        let out = std::process::Command::new(exe)
            .args([
                "simulate",
                "--rpm",
                "600",
                "--fault",
                fault,
                "--seconds",
                "4",
            ])
            .args([
                "--transient-periods",
                "30",
                "--slip",
                "0.01",
                "--noise",
                "0.05",
            ])
            .arg("--out")
            .arg(&wav)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "simulate: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let out = std::process::Command::new(exe)
            .arg("analyze")
            .arg(&wav)
            .args(["--bearing", "paper", "--rpm", "600", "--quiet"])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "analyze: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let verdict = text.split_once(": ").map(|x| x.1).unwrap_or("");
        assert!(verdict.starts_with(expect), "{fault}: {text}");
    }
}

/// `--json` carries the static loads, the natural frequencies, the statistics and the named
/// lines; invalid parameters are all reported with exit code 2 before anything runs.
#[test]
fn simulate_json_summary_and_invalid_parameters() {
    let exe = env!("CARGO_BIN_EXE_rotorwatch");
    let out = std::process::Command::new(exe)
        .args([
            "simulate",
            "--rpm",
            "600",
            "--fault",
            "ball",
            "--seconds",
            "2",
        ])
        .args(["--transient-periods", "10", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let st = &v["static_point"];
    let (sum, w) = (
        st["load_sum_n"].as_f64().unwrap(),
        st["weight_n"].as_f64().unwrap(),
    );
    assert!((sum - w).abs() < 0.005 * w, "{sum} vs {w}");
    assert_eq!(st["bearing_loads"].as_array().unwrap().len(), 3);
    let nat: Vec<f64> = v["natural_frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(nat.len(), 18);
    assert!(nat.windows(2).all(|p| p[0] <= p[1]) && nat[0] > 0.0);
    assert!(v["output"]["kurtosis"].as_f64().unwrap() > 6.0);
    assert!(v["output"]["rms"].as_f64().unwrap() > 0.0);
    assert_eq!(v["envelope_top"][0]["name"], "FTF");
    let names: Vec<&str> = v["displacement_lines"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    for n in ["VC", "2VC", "VC-FTF", "VC+FTF", "FTF", "2xBSF"] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
    }

    let out = std::process::Command::new(exe)
        .args(["simulate", "--rpm=-1", "--node", "r9", "--dt", "0.01"])
        .args(["--out", "x.mp3"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    for key in ["sim.rpm", "output.node", "--out", "output.rate_hz"] {
        assert!(err.contains(key), "{key} not reported: {err}");
    }
}

/// The verdict on a 2 s record of the rotor model `model` (TOML text) with bearing `name`
/// and a 0.3 mm defect of `class` (healthy: none), 1 % cage slip and `noise_rms` m/s² of
/// background, sampled at `rate_hz`.
#[allow(clippy::too_many_arguments)]
fn simulated_verdict(
    analyzer: &mut rotorwatch::diagnosis::Analyzer,
    model: &str,
    catalogue: &Catalogue,
    name: &str,
    rate_hz: f64,
    noise_rms: f64,
    rpm: f64,
    class: rotorwatch::signatures::SignatureClass,
    seed: u64,
) -> rotorwatch::diagnosis::Verdict {
    let spec = rotorwatch::signatures::LibrarySpec {
        rate_hz,
        noise_rms,
        ..Default::default()
    };
    let (x, fs) = rotorwatch::signatures::simulate_record(
        &spec, model, catalogue, name, rpm, class, 0.3e-3, seed,
    )
    .unwrap();
    analyzer
        .analyze(rotorwatch::diagnosis::Window::new(
            &x,
            fs,
            rpm / 60.0,
            catalogue.get(name).unwrap(),
        ))
        .verdict
}

/// The catalogue bearings the simulation surveys put into the rotor model.
const CATALOGUE_BEARINGS: [&str; 6] = [
    "cwru-6205",
    "cwru-6203",
    "mfpt",
    "femto",
    "ims-za2115",
    "paper",
];

/// `f(analyzer, i, case)` for every case, on two threads with an analyzer each; the
/// results in the order of the cases.
fn on_two_threads<C: Sync, T: Send>(
    cases: &[C],
    f: impl Fn(&mut rotorwatch::diagnosis::Analyzer, usize, &C) -> T + Sync,
) -> Vec<T> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let done = Mutex::new(Vec::with_capacity(cases.len()));
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                let mut analyzer = rotorwatch::diagnosis::Analyzer::new(
                    rotorwatch::diagnosis::Settings::default(),
                );
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(case) = cases.get(i) else {
                        break;
                    };
                    let r = f(&mut analyzer, i, case);
                    done.lock().unwrap().push((i, r));
                }
            });
        }
    });
    let mut done = done.into_inner().unwrap();
    done.sort_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, r)| r).collect()
}

/// Another bearing, with known truth: the fan-end 6203 of the CWRU rig, whose defect
/// orders lie near whole numbers (BPFO 3.053x beside 3x, BPFI 4.947x beside 5x, 2xBSF
/// 3.988x within a bin of 4x), put into the rotor model at the CWRU speeds and sampled at
/// the CWRU rate, 2 s each, with 1 % cage slip and a background noise from a quiet
/// machine's 0.2 m/s² to 8 m/s² (where a 0.3 mm defect's lines stand only 10–15 dB over
/// the floor). The rules that keep a shaft harmonic from being read as this bearing's line
/// must not cost its own lines: every record's verdict names the injected class, except
/// that under the 8 m/s² background a defect record may read "normal" (its lines stand
/// 9–11 dB over the floor of an SES of two Welch segments, which is not significant
/// evidence) but never another class. Measured: 47 of 48; the miss is the inner race at
/// 1730 r/min under 8 m/s², read normal against the estimated floor (its best line,
/// 2xBPFI, at evidence 5.3 beside a BPFI at 2.8).
#[test]
fn the_verdict_names_simulated_faults_of_a_bearing_whose_orders_lie_near_whole_numbers() {
    use rotorwatch::diagnosis::{Analyzer, FaultClass, Settings};
    use rotorwatch::signatures::SignatureClass;
    let catalogue = Catalogue::builtin();
    let mut analyzer = Analyzer::new(Settings::default());
    let (mut right, mut total, mut buried) = (0usize, 0usize, 0usize);
    let mut misses = Vec::new();
    for (ni, noise_rms) in [0.2, 3.0, 8.0].into_iter().enumerate() {
        for (ri, rpm) in [1730.0, 1750.0, 1772.0, 1797.0].into_iter().enumerate() {
            for (ci, class) in SignatureClass::ALL.into_iter().enumerate() {
                let seed = 20_000 + (ni * 100 + ri * 10 + ci) as u64;
                let v = simulated_verdict(
                    &mut analyzer,
                    rotorwatch::sim::params::PAPER_RIG,
                    &catalogue,
                    "cwru-6203",
                    12_000.0,
                    noise_rms,
                    rpm,
                    class,
                    seed,
                );
                total += 1;
                let line = format!(
                    "6203 {rpm} r/min {} noise {noise_rms} m/s²: {}",
                    class.sim_kind(),
                    v.summary()
                );
                println!("{line}");
                if v.class == class.fault_class() {
                    right += 1;
                } else if noise_rms >= 8.0 && v.class == FaultClass::Normal {
                    buried += 1;
                } else {
                    misses.push(line);
                }
            }
        }
    }
    println!("verdict names the injected class: {right} of {total}; buried in 8 m/s²: {buried}");
    assert!(misses.is_empty(), "{misses:#?}");
    assert!(
        buried <= 4,
        "{buried} of the 16 records under 8 m/s² read normal (at most a quarter may)"
    );
}

/// Every catalogue bearing in the rotor model, with known truth: healthy and 0.3 mm outer,
/// inner and ball defects at 600, 1200 and 1800 r/min, background noise 0.2, 3 and 8 m/s²,
/// sampled at 12 kHz and at the library's 25.6 kHz (432 records). The worst outcome of a
/// rule is a confident wrong class, so no defect record may be named another defect: a
/// record whose lines the noise buries reads "normal" or "abnormal, no defect family".
/// The model's healthy bearing is not silent: its varying compliance shakes it at the
/// ball-pass frequency of the outer race (VC = Z·FTF = BPFO), which at the higher speeds
/// and the lowest noise can stand in the envelope as an outer race's line does; so a
/// healthy record may read "outer race", and never another class. Measured: 363 of 432
/// named as injected, no defect record given another defect's class, one healthy record
/// (the 6205 at 1800 r/min, 0.2 m/s², 25.6 kHz) read as outer race on its VC line.
#[test]
fn no_simulated_record_of_any_catalogue_bearing_is_given_a_wrong_defect_class() {
    use rotorwatch::diagnosis::FaultClass;
    use rotorwatch::signatures::SignatureClass;
    let catalogue = Catalogue::builtin();
    let mut cases = Vec::new();
    for rate in [12_000.0, 25_600.0] {
        for name in CATALOGUE_BEARINGS {
            for noise in [0.2, 3.0, 8.0] {
                for rpm in [600.0, 1200.0, 1800.0] {
                    for class in SignatureClass::ALL {
                        cases.push((rate, name, noise, rpm, class));
                    }
                }
            }
        }
    }
    let outcomes = on_two_threads(
        &cases,
        |analyzer, i, &(rate_hz, name, noise_rms, rpm, class)| {
            let v = simulated_verdict(
                analyzer,
                rotorwatch::sim::params::PAPER_RIG,
                &catalogue,
                name,
                rate_hz,
                noise_rms,
                rpm,
                class,
                40_000 + i as u64,
            );
            let text = format!(
                "{name} {rpm} r/min {} noise {noise_rms} m/s² at {rate_hz} Hz: {}",
                class.sim_kind(),
                v.summary()
            );
            (text, class.fault_class(), v.class)
        },
    );
    let right = outcomes.iter().filter(|(_, t, v)| t == v).count();
    let wrong: Vec<&String> = outcomes
        .iter()
        .filter(|(_, t, v)| {
            t != v
                && FaultClass::DEFECTS.contains(v)
                && !(*t == FaultClass::Normal && *v == FaultClass::OuterRace)
        })
        .map(|(text, _, _)| text)
        .collect();
    let vc = outcomes
        .iter()
        .filter(|(_, t, v)| *t == FaultClass::Normal && *v == FaultClass::OuterRace)
        .count();
    for (text, t, v) in &outcomes {
        if t != v {
            println!("miss: {text}");
        }
    }
    println!(
        "injected class named on {right} of {}; wrong defect class on {}; healthy read as \
         outer race on the VC line: {vc}",
        outcomes.len(),
        wrong.len()
    );
    assert_eq!(outcomes.len(), cases.len());
    assert!(wrong.is_empty(), "{wrong:#?}");
}

/// Outer-race defects away from the load zone, with known truth: the CWRU set seeds them
/// at 6 o'clock (in the load zone, which gravity puts at the bottom), 3 o'clock and
/// 12 o'clock (Smith & Randall 2015, sec. 4), and a real plant has them anywhere. Every
/// catalogue bearing in the rotor model with a 0.3 mm outer-race defect 45°, 90° and 180°
/// from the load-zone centre, at 600, 1200 and 1800 r/min, under 0.2, 3 and 8 m/s² of
/// background, sampled at 12 kHz (162 records). Out of the load zone the rolling elements
/// pass the defect unloaded and strike it weakly or not at all, so the record may read
/// "normal" or "abnormal, no defect family"; it must never be named an inner-race or ball
/// defect. The test prints its tally (tests/benches/README.md gives the current one).
#[test]
fn outer_race_defects_out_of_the_load_zone_are_never_named_another_defect() {
    use rotorwatch::diagnosis::FaultClass;
    use rotorwatch::signatures::SignatureClass;
    let catalogue = Catalogue::builtin();
    let at_zero = "angle_from_load_zone = 0.0";
    assert!(
        rotorwatch::sim::params::PAPER_RIG.contains(at_zero),
        "the shipped model sets the outer-race defect's angle"
    );
    let models: Vec<(&str, String)> = [("4:30", 45f64), ("3:00", 90.0), ("12:00", 180.0)]
        .into_iter()
        .map(|(clock, angle)| {
            let model = rotorwatch::sim::params::PAPER_RIG.replace(
                at_zero,
                &format!("angle_from_load_zone = {}", angle.to_radians()),
            );
            (clock, model)
        })
        .collect();
    let mut cases = Vec::new();
    for (clock, model) in &models {
        for name in CATALOGUE_BEARINGS {
            for noise in [0.2, 3.0, 8.0] {
                for rpm in [600.0, 1200.0, 1800.0] {
                    cases.push((*clock, model.as_str(), name, noise, rpm));
                }
            }
        }
    }
    let outcomes = on_two_threads(
        &cases,
        |analyzer, i, &(clock, model, name, noise_rms, rpm)| {
            let v = simulated_verdict(
                analyzer,
                model,
                &catalogue,
                name,
                12_000.0,
                noise_rms,
                rpm,
                SignatureClass::Outer,
                50_000 + i as u64,
            );
            let text = format!(
                "{name} outer race at {clock} {rpm} r/min noise {noise_rms} m/s²: {}",
                v.summary()
            );
            (text, clock, v.class)
        },
    );
    assert_eq!(outcomes.len(), cases.len());
    for clock in ["4:30", "3:00", "12:00"] {
        let mut tally: std::collections::BTreeMap<&str, usize> = Default::default();
        for (_, c, v) in &outcomes {
            if *c == clock {
                *tally.entry(v.id()).or_default() += 1;
            }
        }
        println!("outer race at {clock}: {tally:?}");
    }
    let wrong: Vec<&String> = outcomes
        .iter()
        .filter(|(_, _, v)| FaultClass::DEFECTS.contains(v) && *v != FaultClass::OuterRace)
        .map(|(text, _, _)| text)
        .collect();
    for (text, _, v) in &outcomes {
        if *v != FaultClass::OuterRace {
            println!("not outer: {text}");
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
}
