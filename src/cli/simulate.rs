//! `rotorwatch simulate`: runs the two-rotor / ball-bearing / gear-coupling model of
//! `crate::sim` and writes the sensor signal (WAV or CSV), a summary (text or JSON) and
//! optionally a plot. Every invalid parameter — in the file or on the command line — is
//! reported at once, before anything runs.

use super::UsageError;
use crate::bearing::Catalogue;
use crate::ingest::file::{csv, wav};
use crate::sim::params::{PAPER_RIG, ParamsError, Problem, Problems, RawParams};
use crate::sim::summary::{Summary, summarize};
use crate::sim::{self, ChannelSpec, Params, SimError};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `rotorwatch simulate`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  rotorwatch simulate --rpm 600 --fault ball --out ball.wav --json\n  rotorwatch simulate --rpm 1000 --fault inner --size 0.3e-3 --seconds 2 --out inner.csv\n  rotorwatch simulate --bearing cwru-6205 --fault outer --out 6205.wav --plot 6205.png"
)]
pub struct SimulateArgs {
    /// Parameter file (TOML, the format of config/paper_rig.toml). Default: the shipped
    /// paper rig.
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Shaft speed, r/min.
    #[arg(long)]
    pub rpm: Option<f64>,
    /// Defect: none, ball, inner or outer.
    #[arg(long)]
    pub fault: Option<String>,
    /// Defect width, m (e.g. 0.5e-3).
    #[arg(long, value_name = "M")]
    pub size: Option<f64>,
    /// Defective bearing, 1..3.
    #[arg(long = "fault-bearing", value_name = "N")]
    pub fault_bearing: Option<u32>,
    /// Bearing geometry from the catalogue (config/bearings.toml) for all three bearings.
    #[arg(long)]
    pub bearing: Option<String>,
    /// Recorded seconds after the transient.
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Shaft periods of transient to discard (the paper: 500).
    #[arg(long = "transient-periods", value_name = "N")]
    pub transient_periods: Option<f64>,
    /// RK4 step, s.
    #[arg(long)]
    pub dt: Option<f64>,
    /// Output node: d1, r1..r7, d2.
    #[arg(long)]
    pub node: Option<String>,
    /// Output direction: y (vertical) or z (horizontal).
    #[arg(long)]
    pub dir: Option<String>,
    /// Output quantity: displacement, velocity or acceleration.
    #[arg(long)]
    pub quantity: Option<String>,
    /// Output sample rate, Hz.
    #[arg(long)]
    pub rate: Option<f64>,
    /// Random slip: RMS cage-speed fluctuation as a fraction (0.01 = 1 %; real bearings
    /// slip 1–2 %). Default: none, the paper's exact kinematics.
    #[arg(long, value_name = "FRACTION")]
    pub slip: Option<f64>,
    /// Sensor model: additive white noise at this SNR, dB.
    #[arg(long, value_name = "DB")]
    pub snr: Option<f64>,
    /// Sensor model: absolute white-noise floor, RMS in the output unit (m/s² for
    /// acceleration), like a real machine's background.
    #[arg(long, value_name = "RMS")]
    pub noise: Option<f64>,
    /// Sensor model: mounted resonance at this frequency, Hz.
    #[arg(long, value_name = "HZ")]
    pub resonance: Option<f64>,
    /// Seed of the sensor noise.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output file, .wav (32-bit float) or .csv, in SI units (m, m/s, m/s²).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Plot of the signal, its spectrum and its envelope spectrum (.png or .svg).
    #[arg(long, value_name = "OUT")]
    pub plot: Option<PathBuf>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum OutKind {
    Wav,
    Csv,
}

fn extension(p: &Path) -> String {
    p.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default()
}

/// Applies the command-line overrides to the raw parameters, so that validation sees
/// (and names) them by their key paths.
fn apply_overrides(raw: &mut RawParams, a: &SimulateArgs) {
    if let Some(v) = a.rpm {
        raw.sim.rpm = v;
    }
    if let Some(v) = &a.fault {
        raw.defect.kind = v.to_ascii_lowercase();
        raw.defect.enabled = None;
    }
    if let Some(v) = a.size {
        raw.defect.width = v;
    }
    if let Some(v) = a.fault_bearing {
        raw.defect.bearing = v;
    }
    if let Some(v) = &a.bearing {
        raw.bearing.name = Some(v.clone());
        raw.bearing.Z = None;
        raw.bearing.d_ball = None;
        raw.bearing.D_pitch = None;
        raw.bearing.alpha = None;
    }
    if let Some(v) = a.seconds {
        raw.sim.record_seconds = v;
    }
    if let Some(v) = a.transient_periods {
        raw.sim.transient_periods = v;
    }
    if let Some(v) = a.dt {
        raw.sim.dt = v;
    }
    if let Some(v) = &a.node {
        raw.output.node = v.clone();
    }
    if let Some(v) = &a.dir {
        raw.output.direction = v.clone();
    }
    if let Some(v) = &a.quantity {
        raw.output.quantity = v.clone();
    }
    if let Some(v) = a.rate {
        raw.output.rate_hz = v;
    }
    if let Some(v) = a.slip {
        raw.bearing.slip_rms = v;
    }
    if a.snr.is_some() || a.resonance.is_some() || a.noise.is_some() {
        raw.sensor.enabled = true;
    }
    if let Some(v) = a.snr {
        raw.sensor.snr_db = Some(v);
    }
    if let Some(v) = a.noise {
        raw.sensor.noise_rms = v;
    }
    if let Some(v) = a.resonance {
        raw.sensor.resonance_hz = v;
    }
    if let Some(v) = a.seed {
        raw.sensor.seed = v;
    }
}

/// Reads, overrides and validates everything; returns the parameters or every problem.
fn resolve(args: &SimulateArgs) -> Result<(Params, Option<OutKind>)> {
    let text = match &args.params {
        Some(p) => std::fs::read_to_string(p)
            .with_context(|| format!("reading parameters {}", p.display()))?,
        None => PAPER_RIG.to_string(),
    };
    let source = args.params.as_ref().map_or_else(
        || "built-in config/paper_rig.toml".to_string(),
        |p| p.display().to_string(),
    );
    let mut raw: RawParams = toml::from_str(&text).map_err(|e| UsageError {
        message: format!("{source}: {e}"),
    })?;
    apply_overrides(&mut raw, args);
    let mut problems = Vec::new();
    let out_kind = match &args.out {
        None => None,
        Some(p) => match extension(p).as_str() {
            "wav" => Some(OutKind::Wav),
            "csv" => Some(OutKind::Csv),
            e => {
                problems.push(Problem {
                    path: "--out".into(),
                    message: format!("unknown extension {e:?} (use .wav or .csv)"),
                });
                None
            }
        },
    };
    if let Some(p) = &args.plot
        && !matches!(extension(p).as_str(), "png" | "svg")
    {
        problems.push(Problem {
            path: "--plot".into(),
            message: "use a .png or .svg file".into(),
        });
    }
    if out_kind == Some(OutKind::Wav) && raw.output.rate_hz.fract() != 0.0 {
        problems.push(Problem {
            path: "output.rate_hz".into(),
            message: format!(
                "a WAV file needs a whole number of hertz, got {}",
                raw.output.rate_hz
            ),
        });
    }
    let params = match Params::from_raw(&raw, &Catalogue::builtin()) {
        Ok(p) => Some(p),
        Err(ParamsError::Invalid(Problems(list))) => {
            problems.extend(list);
            None
        }
        Err(e) => return Err(e.into()),
    };
    if !problems.is_empty() || params.is_none() {
        return Err(UsageError {
            message: format!(
                "invalid parameters ({source} with the command line), {} problem(s):\n  {}",
                problems.len(),
                problems
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join("\n  ")
            ),
        }
        .into());
    }
    Ok((params.expect("checked"), out_kind))
}

/// Runs `rotorwatch simulate`.
///
/// # Errors
/// A [`UsageError`] listing every invalid parameter; otherwise any failure of the static
/// solve or of writing the outputs, with its context.
///
/// # Panics
/// Never: the channels looked up after the run are the ones it was asked to record.
pub fn run(args: &SimulateArgs) -> Result<ExitCode> {
    let (params, out_kind) = resolve(args)?;
    let prepared = match sim::prepare(&params) {
        Ok(p) => p,
        Err(SimError::Params(ParamsError::Invalid(list))) => {
            return Err(UsageError {
                message: format!("invalid parameters:\n  {list}"),
            }
            .into());
        }
        Err(e) => return Err(e).context("preparing the simulation"),
    };

    let main = params.output;
    let mut channels = vec![main];
    for extra in [ChannelSpec::BEARING1_DISP, ChannelSpec::BEARING1_ACCEL] {
        if !channels.contains(&extra) {
            channels.push(extra);
        }
    }
    let total = ((params.transient_seconds() + params.record_seconds) / params.dt) as u64;
    // A bar only for runs that take more than a moment (~0.7 µs per step).
    let bar = (total > 1_000_000).then(|| {
        let b = indicatif::ProgressBar::with_draw_target(
            Some(total),
            indicatif::ProgressDrawTarget::stderr(),
        );
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} [{bar:40}] {percent:>3}% {elapsed_precise} (eta {eta})",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        b.set_message(format!(
            "simulating {} s",
            (total as f64 * params.dt).round()
        ));
        b
    });
    let t0 = Instant::now();
    let run = sim::integrate(prepared, &channels, &mut |done, _| {
        if let Some(b) = &bar {
            b.set_position(done);
        }
    });
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let wall_s = t0.elapsed().as_secs_f64();

    let find = |spec: ChannelSpec| {
        run.signals
            .iter()
            .find(|s| s.spec == spec)
            .expect("recorded")
    };
    let mut output = find(main).clone();
    if let Some(sensor) = &params.sensor {
        sim::output::apply_sensor(sensor, &mut output.samples, output.rate_hz);
    }
    let summary = summarize(
        &run,
        &output,
        find(ChannelSpec::BEARING1_DISP),
        find(ChannelSpec::BEARING1_ACCEL),
    );

    if let (Some(path), Some(kind)) = (&args.out, out_kind) {
        let x: Vec<f32> = output.samples.iter().map(|v| *v as f32).collect();
        match kind {
            OutKind::Wav => wav::write(path, output.rate_hz as u32, &[&x])?,
            OutKind::Csv => {
                let name = output.spec.name();
                csv::write(path, output.rate_hz, &[&name], &[&x])?;
            }
        }
    }
    if let Some(path) = &args.plot {
        plot::draw(path, &output, &summary)
            .with_context(|| format!("plotting {}", path.display()))?;
    }
    if args.json {
        let mut v = serde_json::to_value(&summary)?;
        v["wall_time_s"] = serde_json::json!(wall_s);
        v["out"] = serde_json::json!(args.out.as_ref().map(|p| p.display().to_string()));
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", report(&summary, wall_s, args.out.as_deref()));
    }
    Ok(ExitCode::SUCCESS)
}

fn report(s: &Summary, wall_s: f64, out: Option<&Path>) -> String {
    use std::fmt::Write as _;
    let mut r = String::new();
    let f = &s.frequencies;
    let _ = writeln!(
        r,
        "rotor at {} r/min, bearing {} (Z {}, d {:.3} mm, D {:.3} mm), defect {}{}",
        s.rpm,
        s.bearing,
        s.bearing_z,
        s.bearing_ball_m * 1e3,
        s.bearing_pitch_m * 1e3,
        s.defect,
        if s.defect_bearing > 0 {
            format!(
                " on bearing {} (width {:.3} mm, depth {:.2} um)",
                s.defect_bearing,
                s.defect_width_m * 1e3,
                s.defect_depth_m * 1e6
            )
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        r,
        "  lines: 1x {:.3} Hz, FTF {:.3}, 2xBSF {:.3}, VC=BPFO {:.3}, BPFI {:.3}",
        f.shaft_hz,
        f.ftf_hz,
        2.0 * f.bsf_hz,
        f.bpfo_hz,
        f.bpfi_hz
    );
    let st = &s.static_point;
    let _ = writeln!(
        r,
        "  static loads: {} N (sum {:.2} N, weight {:.2} N)",
        st.bearing_loads
            .iter()
            .map(|b| format!("B{} {:.1}", b.bearing, b.fy_n))
            .collect::<Vec<_>>()
            .join(", "),
        st.load_sum_n,
        st.weight_n
    );
    let nat = &s.natural_frequencies_hz;
    let _ = writeln!(
        r,
        "  natural frequencies: {} Hz",
        nat.iter()
            .map(|x| format!("{x:.0}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    let o = &s.output;
    let _ = writeln!(
        r,
        "  output {}: RMS {:.4e} {}, peak {:.4e}, kurtosis {:.2}",
        o.channel, o.rms, o.unit, o.peak, o.kurtosis,
    );
    let _ = writeln!(
        r,
        "  bearing 1 vertical acceleration, {:.0}-{:.0} Hz: RMS {:.4e} m/s^2, kurtosis {:.2}",
        s.hf_band_hz[0],
        s.hf_band_hz[1],
        s.bearing1_hf_acceleration.rms,
        s.bearing1_hf_acceleration.kurtosis
    );
    let _ = writeln!(r, "  strongest lines of its squared envelope spectrum:");
    for l in s.envelope_top.iter().take(8) {
        let _ = writeln!(
            r,
            "    {:8.2} Hz  {:8.1}x floor  {}",
            l.freq_hz,
            l.over_floor,
            l.name.as_deref().unwrap_or("-")
        );
    }
    let _ = writeln!(
        r,
        "  {} RK4 steps of {} s in {:.2} s{}",
        s.steps,
        s.dt_s,
        wall_s,
        out.map(|p| format!("; wrote {}", p.display()))
            .unwrap_or_default()
    );
    r
}

mod plot {
    //! `--plot`: the output signal, its spectrum and the squared envelope spectrum of its
    //! high-frequency band, with the bearing's lines marked.

    use crate::sim::Signal;
    use crate::sim::spectrum;
    use crate::sim::summary::Summary;
    use anyhow::{Result, anyhow};
    use plotters::prelude::*;
    use std::path::Path;

    const FONT_PATHS: [&str; 3] = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
        "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    ];

    fn ensure_font() -> Result<()> {
        static LOADED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        let ok = *LOADED.get_or_init(|| {
            let env = std::env::var("ROTORWATCH_FONT").ok();
            for p in env.iter().map(String::as_str).chain(FONT_PATHS) {
                if let Ok(bytes) = std::fs::read(p) {
                    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                    if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                        .is_ok()
                    {
                        return true;
                    }
                }
            }
            false
        });
        if ok {
            Ok(())
        } else {
            Err(anyhow!(
                "no TrueType font for the labels: install fonts-dejavu-core or set ROTORWATCH_FONT"
            ))
        }
    }

    pub(super) fn draw(path: &Path, sig: &Signal, s: &Summary) -> Result<()> {
        ensure_font()?;
        let svg = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
        if svg {
            let root = SVGBackend::new(path, (1200, 1000)).into_drawing_area();
            panels(&root, sig, s)?;
            root.present().map_err(|e| anyhow!("{e}"))?;
        } else {
            let root = BitMapBackend::new(path, (1200, 1000)).into_drawing_area();
            panels(&root, sig, s)?;
            root.present().map_err(|e| anyhow!("{e}"))?;
        }
        Ok(())
    }

    fn panels<DB: DrawingBackend>(
        root: &DrawingArea<DB, plotters::coord::Shift>,
        sig: &Signal,
        s: &Summary,
    ) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        let e = |x: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{x}");
        root.fill(&WHITE).map_err(e)?;
        let areas = root.split_evenly((3, 1));
        let fs = sig.rate_hz;
        let x = &sig.samples;
        let unit = sig.spec.quantity.unit();
        // 1: the first half second (or less) of the signal.
        let n = x.len().min((0.5 * fs) as usize).max(2);
        let (lo, hi) = x[..n]
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
        let pad = 0.05 * (hi - lo).max(1e-30);
        let mut c = ChartBuilder::on(&areas[0])
            .caption(
                format!(
                    "{} at {} r/min, defect {}",
                    sig.spec.name(),
                    s.rpm,
                    s.defect
                ),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..n as f64 / fs, (lo - pad)..(hi + pad))
            .map_err(e)?;
        c.configure_mesh()
            .x_desc("time, s")
            .y_desc(unit)
            .draw()
            .map_err(e)?;
        c.draw_series(LineSeries::new(
            x[..n].iter().enumerate().map(|(i, v)| (i as f64 / fs, *v)),
            BLUE,
        ))
        .map_err(e)?;

        let f = &s.frequencies;
        let marks = [
            ("FTF", f.ftf_hz, RGBColor(148, 103, 189)),
            ("2xBSF", 2.0 * f.bsf_hz, RGBColor(23, 190, 207)),
            ("VC", f.bpfo_hz, RGBColor(214, 39, 40)),
            ("BPFI", f.bpfi_hz, RGBColor(255, 127, 14)),
        ];
        let fmax = 3.2 * f.bpfi_hz;
        // 2: amplitude spectrum, 3: squared envelope spectrum of the HF band.
        let spec = spectrum::amplitude_spectrum(x, fs);
        let env = spectrum::envelope_spectrum(x, fs, s.hf_band_hz[0], s.hf_band_hz[1]);
        for (area, sp, title) in [
            (&areas[1], &spec, "amplitude spectrum".to_string()),
            (
                &areas[2],
                &env,
                format!(
                    "squared envelope spectrum, band {:.0}-{:.0} Hz",
                    s.hf_band_hz[0], s.hf_band_hz[1]
                ),
            ),
        ] {
            let kmax = ((fmax / sp.df_hz) as usize).min(sp.amp.len() - 1);
            let top = sp.amp[1..=kmax].iter().fold(0.0f64, |m, v| m.max(*v)) * 1.1;
            let mut c = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(80)
                .build_cartesian_2d(0.0..fmax, 0.0..top.max(1e-30))
                .map_err(e)?;
            c.configure_mesh()
                .x_desc("frequency, Hz")
                .draw()
                .map_err(e)?;
            for (name, f0, col) in marks {
                let mut h = 1.0;
                while h * f0 < fmax {
                    let fx = h * f0;
                    let series = c
                        .draw_series(LineSeries::new([(fx, 0.0), (fx, top)], col.mix(0.5)))
                        .map_err(e)?;
                    if h == 1.0 {
                        series
                            .label(format!("{name} and harmonics"))
                            .legend(move |(x, y)| PathElement::new([(x, y), (x + 15, y)], col));
                    }
                    h += 1.0;
                }
            }
            c.configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
            c.draw_series(LineSeries::new(
                (1..=kmax).map(|k| (sp.freq(k), sp.amp[k])),
                BLACK,
            ))
            .map_err(e)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{Direction, Quantity};
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Wrap {
        #[command(flatten)]
        args: SimulateArgs,
    }

    fn parse(v: &[&str]) -> SimulateArgs {
        Wrap::parse_from(std::iter::once("simulate").chain(v.iter().copied())).args
    }

    #[test]
    fn every_invalid_parameter_is_reported_before_running() {
        let a = parse(&[
            "--rpm=-5", "--node", "r9", "--dt", "0.01", "--out", "x.mp3", "--fault", "cage",
        ]);
        let err = resolve(&a).unwrap_err();
        let text = format!("{err:#}");
        for key in ["sim.rpm", "output.node", "--out", "defect.kind"] {
            assert!(text.contains(key), "{key} missing: {text}");
        }
        assert!(err.downcast_ref::<UsageError>().is_some());
    }

    #[test]
    fn overrides_reach_the_parameters() {
        let a = parse(&[
            "--rpm",
            "1000",
            "--fault",
            "outer",
            "--size",
            "0.3e-3",
            "--node",
            "d2",
            "--dir",
            "z",
            "--quantity",
            "disp",
            "--rate",
            "12800",
            "--bearing",
            "cwru-6205",
        ]);
        let (p, kind) = resolve(&a).unwrap();
        assert_eq!(kind, None);
        assert_eq!(p.rpm, 1000.0);
        assert_eq!(p.defect.kind.name(), "outer");
        assert_eq!(p.defect.width_m, 0.3e-3);
        assert_eq!(p.output.node, sim::Node::D2);
        assert_eq!(p.output.direction, Direction::Z);
        assert_eq!(p.output.quantity, Quantity::Displacement);
        assert_eq!(p.output_rate_hz, 12_800.0);
        assert_eq!(p.geometry.n_elements, 9);
    }
}
