//! `rotorwatch replay`: a recorded run through the daemon's analysis and alarm path, on
//! the recording's own clock, as fast as the machine goes; prints the timeline (first
//! alert and first danger per rule and overall, hours before the last record, flapping),
//! writes the alarm database (and the condition history) that `serve` shows, and draws
//! the indicators over the life with `--plot`.

use super::UsageError;
use crate::alarms::rules::{Level, RawRuleKind, RawRuleSpec};
use crate::bearing::Catalogue;
use crate::config::{
    AlarmsConfig, AnalysisConfig, ChannelConfig, HttpConfig, ServeConfig, SpeedSource,
    StreamConfig, Unit,
};
use crate::runtime::replay::{
    Dating, Event, InputKind, ReplayOptions, ReplayOutcome, Run, Timeline, discover, femto_rpm,
    format_time, parse_time, read_record, replay, timeline,
};
use anyhow::{Context, Result, anyhow};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

/// Arguments of `rotorwatch replay`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:
  rotorwatch replay ../shared/data/femto/Bearing1_1
  rotorwatch replay --json --anchor ../shared/data/femto/Bearing3_1
  rotorwatch replay --period 600 --bearing ims-za2115 --rpm 2000 a.mat b.mat c.mat
Then: rotorwatch serve --config <out>/config.toml shows the alarms and the history of the run
(or serve --history <out>/history.db with another configuration).")]
pub struct ReplayArgs {
    /// A FEMTO run folder (acc_NNNNN.csv), an IMS test folder (files named
    /// YYYY.MM.DD.HH.MM.SS), or recordings (.mat, .wav, .csv) with --period.
    #[arg(required = true, value_name = "INPUT")]
    pub inputs: Vec<PathBuf>,
    /// The daemon's configuration: channels (their `index` is the column of the file),
    /// bearings, alarm rules. Without it: FEMTO and IMS defaults, or --bearing/--rpm.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Where the alarm database, the history and the effective configuration go
    /// (default `./replay-<run name>`); replaced if it holds an earlier replay.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seconds between records of a list of files (and the nominal spacing of a FEMTO
    /// run, 10 s by default, used to date a record whose own time is wrong).
    #[arg(long, value_name = "S")]
    pub period: Option<f64>,
    /// The first record's time (`YYYY-MM-DD[THH:MM:SS]`, UTC) of a list of files, or the
    /// date of a FEMTO run that no manifest dates.
    #[arg(long, value_name = "TIME")]
    pub start: Option<String>,
    /// Without --config: the bearing (a catalogue name) for a list of files.
    #[arg(long, value_name = "NAME")]
    pub bearing: Option<String>,
    /// Without --config: the shaft speed, r/min (FEMTO: from the run's condition).
    #[arg(long, value_name = "RPM")]
    pub rpm: Option<f64>,
    /// Without --config: the unit of the files' samples (g or m/s^2; default g).
    #[arg(long, value_name = "UNIT", default_value = "g")]
    pub unit: String,
    /// Also run the plain reference rule: RMS of the first channel, baseline mean and σ
    /// of the first 30 records, alert when 3 records in a row exceed mean + 3σ.
    #[arg(long)]
    pub anchor: bool,
    /// Print the timeline as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Draw the indicators over the life with the alarm transitions marked (.png/.svg).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// The indicators to draw (comma-separated: rms_mps2, kurtosis, band_kurtosis,
    /// evidence, velocity_rms_mm_s, crest_factor).
    #[arg(
        long,
        value_name = "LIST",
        default_value = "rms_mps2,kurtosis,band_kurtosis,evidence",
        value_delimiter = ','
    )]
    pub indicators: Vec<String>,
    /// Threads for the channels of a record (0: one per core).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub threads: usize,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The name of the reference rule of `--anchor`.
pub const ANCHOR_RULE: &str = "anchor-rms-3sigma";

/// The reference rule: RMS of `channel`, mean + 3σ of the first 30 records, 3 in a row.
pub fn anchor_rule(channel: &str) -> RawRuleSpec {
    RawRuleSpec {
        name: ANCHOR_RULE.into(),
        kind: RawRuleKind::Baseline {
            indicator: "rms_mps2".into(),
            windows: 30,
            k_alert: 3.0,
            k_danger: 6.0,
        },
        channels: vec![channel.into()],
        hysteresis: 0.0,
        on_delay: 3,
        off_delay: 1,
        latch: false,
    }
}

fn usage(msg: impl Into<String>) -> anyhow::Error {
    UsageError {
        message: msg.into(),
    }
    .into()
}

/// The configuration of a replay without `--config`: one stream, one channel per column
/// of the first record, the bearing and speed of the run.
fn default_config(args: &ReplayArgs, run: &Run, out: &Path) -> Result<ServeConfig> {
    let unit = match args.unit.as_str() {
        "g" => Unit::G,
        "m/s^2" | "m/s2" => Unit::MetresPerSecondSquared,
        u => return Err(usage(format!("--unit {u:?}: use g or m/s^2"))),
    };
    let first = read_record(run.kind, &run.records[0].path)?;
    let (bearing, rpm, names, rate): (String, Option<f64>, Vec<String>, Option<f64>) =
        match run.kind {
            InputKind::Femto => (
                args.bearing.clone().unwrap_or_else(|| "femto".into()),
                args.rpm.or_else(|| femto_rpm(&run.name)),
                vec!["horiz".into(), "vert".into()],
                None,
            ),
            // IMS: the Rexnord ZA-2115 at 2000 r/min, 20 kHz (the IMS readme).
            InputKind::Ims => (
                args.bearing.clone().unwrap_or_else(|| "ims-za2115".into()),
                args.rpm.or(Some(2000.0)),
                (1..=first.channels.len())
                    .map(|i| format!("ch{i}"))
                    .collect(),
                Some(20_000.0),
            ),
            InputKind::Files => (
                args.bearing.clone().ok_or_else(|| {
                    usage("recordings without --config need --bearing (a catalogue name) and --rpm")
                })?,
                args.rpm,
                first.channels.iter().map(|c| c.name.clone()).collect(),
                None,
            ),
        };
    let rpm = rpm.ok_or_else(|| {
        usage(format!(
            "no shaft speed for {}: give --rpm or a --config",
            run.name
        ))
    })?;
    let names = if names.len() > first.channels.len() {
        names[..first.channels.len()].to_vec()
    } else {
        names
    };
    let samples = first.len() as u32;
    let stream = "replay".to_string();
    let channels = names
        .iter()
        .enumerate()
        .map(|(i, n)| ChannelConfig {
            id: n
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || "_-.".contains(c) {
                        c
                    } else {
                        '_'
                    }
                })
                .collect(),
            stream: stream.clone(),
            index: i as u32,
            site: String::new(),
            point: String::new(),
            direction: String::new(),
            machine: run.name.clone(),
            bearing: bearing.clone(),
            unit,
            scale: 1.0,
            speed: SpeedSource::Fixed { rpm },
            band_hz: None,
        })
        .collect();
    Ok(ServeConfig {
        data_dir: out.to_path_buf(),
        http: HttpConfig::default(),
        analysis: AnalysisConfig::default(),
        streams: vec![StreamConfig {
            name: stream,
            channels: names.len() as u32,
            sample_rate_hz: first.sample_rate_hz.as_ref().map(|s| s.value).or(rate),
            max_frame_samples: samples.clamp(1, 1 << 20),
            stale_after_ms: 60_000,
            // Each record is a burst: 0.1 s every 10 s (FEMTO), 1 s every 10 min (IMS).
            mode: crate::config::StreamMode::Burst,
            burst_period_s: Some(match run.kind {
                InputKind::Femto => args
                    .period
                    .unwrap_or(crate::runtime::replay::FEMTO_PERIOD_S),
                InputKind::Ims => 600.0,
                InputKind::Files => args.period.unwrap_or(1.0),
            }),
            max_burst_samples: samples.clamp(262_144, 1 << 24),
        }],
        channels,
        alarms: AlarmsConfig::default(),
        history: crate::config::HistoryConfig::default(),
        signatures: crate::signatures::LibrarySpec::default(),
    })
}

/// The timeline as printed and as `--json` gives it.
#[derive(Debug, Serialize)]
pub struct ReplayReport {
    /// The run's name.
    pub run: String,
    /// Its kind.
    pub kind: InputKind,
    /// Records replayed.
    pub records: usize,
    /// The first record's time.
    pub first_time: String,
    /// The last record's time.
    pub last_time: String,
    /// Hours from the first record to the last.
    pub duration_h: f64,
    /// Records dated by their number because their own time was inconsistent.
    pub clock_repairs: Vec<u64>,
    /// Records not replayed, with why.
    pub errors: Vec<String>,
    /// Wall time of the replay, seconds.
    pub wall_s: f64,
    /// The recording's time replayed per second of wall time.
    pub speed_x_real_time: f64,
    /// Wall time per record, ms.
    pub ms_per_record: f64,
    /// The baseline records counted for `alerts_in_baseline`.
    pub baseline_records: usize,
    /// Per rule and overall.
    pub timeline: Timeline,
    /// Every transition.
    pub transitions: Vec<Event>,
    /// The alarm database written.
    pub alarms_db: PathBuf,
    /// The condition history written, if any.
    pub history_db: Option<PathBuf>,
    /// The effective configuration written (for `serve --config`).
    pub config: PathBuf,
}

fn hours(e: &Option<Event>) -> String {
    match e {
        Some(e) => format!(
            "{:>7.2} h before end (record {}, #{} of the replay, {}, {})",
            e.hours_before_end, e.record, e.position, e.time, e.channel
        ),
        None => "      none".into(),
    }
}

fn print_report(r: &ReplayReport) {
    println!(
        "replay {} ({:?}): {} records, {} to {} ({:.2} h), {:.2} s wall, {:.0}x real time, {:.2} ms per record",
        r.run,
        r.kind,
        r.records,
        r.first_time,
        r.last_time,
        r.duration_h,
        r.wall_s,
        r.speed_x_real_time,
        r.ms_per_record
    );
    if !r.clock_repairs.is_empty() {
        println!(
            "  records dated by their number (their own time was inconsistent): {:?}",
            r.clock_repairs
        );
    }
    for e in &r.errors {
        println!("  not replayed: {e}");
    }
    for t in r.timeline.rules.iter().chain([&r.timeline.overall]) {
        println!("{}:", t.rule);
        println!("  first alert  {}", hours(&t.first_alert));
        println!("  first danger {}", hours(&t.first_danger));
        println!(
            "  episodes {}, flapping (cleared before the final one) {}, rises in the first {} records {}",
            t.episodes, t.flapping, r.baseline_records, t.alerts_in_baseline
        );
    }
    println!(
        "alarms: {}; history: {}; serve it: rotorwatch serve --config {}",
        r.alarms_db.display(),
        r.history_db
            .as_ref()
            .map_or_else(|| "not written".into(), |p| p.display().to_string()),
        r.config.display()
    );
}

/// Runs `rotorwatch replay`.
///
/// # Errors
/// Bad arguments or configuration (exit 2), an unreadable run, a database failure.
pub fn run(args: &ReplayArgs) -> Result<ExitCode> {
    let start_ms = match &args.start {
        Some(s) => Some(parse_time(s).ok_or_else(|| {
            usage(format!(
                "--start {s:?}: use YYYY-MM-DD or YYYY-MM-DDTHH:MM:SS"
            ))
        })?),
        None => None,
    };
    for i in &args.indicators {
        if !crate::runtime::replay::Point::NAMES.contains(&i.as_str()) {
            return Err(usage(format!(
                "--indicators: {i:?}; use any of {}",
                crate::runtime::replay::Point::NAMES.join(", ")
            )));
        }
    }
    let run = discover(
        &args.inputs,
        Dating {
            start_ms,
            period_s: args.period,
        },
    )
    .map_err(|e| usage(format!("{e:#}")))?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("replay-{}", run.name)));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let catalogue = Catalogue::builtin();
    let mut cfg = match &args.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            ServeConfig::from_toml(&text, &catalogue)
                .map_err(|e| usage(format!("{}: {e}", p.display())))?
        }
        None => default_config(args, &run, &out)?,
    };
    cfg.data_dir = out.clone();
    if args.anchor {
        let mut rules = cfg.alarms.raw_rules();
        let first = cfg
            .channels
            .first()
            .ok_or_else(|| usage("the configuration has no channel"))?
            .id
            .clone();
        rules.push(anchor_rule(&first));
        cfg.alarms.rules = rules;
    }
    let problems = cfg.validate(&catalogue);
    if !problems.is_empty() {
        let list: Vec<String> = problems
            .iter()
            .map(|p| format!("{}: {}", p.path, p.message))
            .collect();
        return Err(usage(format!("the configuration: {}", list.join("; "))));
    }
    let alarms_db = out.join("alarms.db");
    for f in ["alarms.db", "alarms.db-wal", "alarms.db-shm"] {
        let p = out.join(f);
        if p.exists() {
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    cfg.alarms.database = PathBuf::from("alarms.db");
    let history_db = out.join("history.db");
    for f in ["history.db", "history.db-wal", "history.db-shm"] {
        let p = out.join(f);
        if p.exists() {
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    cfg.history.enabled = true;
    cfg.history.database = PathBuf::from("history.db");
    let config_path = out.join("config.toml");
    std::fs::write(
        &config_path,
        toml::to_string(&cfg).context("writing the effective configuration")?,
    )
    .with_context(|| format!("writing {}", config_path.display()))?;
    let progress = (!args.quiet).then(|| {
        let bar = indicatif::ProgressBar::new(run.records.len() as u64);
        bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} records, {eta} left")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let f: Arc<dyn Fn(usize, usize) + Send + Sync> =
            Arc::new(move |i, _| bar.set_position(i as u64 + 1));
        f
    });
    let outcome: ReplayOutcome = replay(
        &run,
        &ReplayOptions {
            config: cfg.clone(),
            alarms_db: alarms_db.clone(),
            history_db: Some(history_db.clone()),
            threads: args.threads,
            progress,
        },
    )?;
    let rules: Vec<String> = cfg
        .alarms
        .raw_rules()
        .iter()
        .map(|r| r.name.clone())
        .collect();
    let baseline = crate::alarms::rules::EarlyWarning::BASELINE as usize;
    let tl = timeline(&outcome.events, &rules, baseline, &[ANCHOR_RULE]);
    let (first_ms, last_ms) = (
        run.records[0].time_ms,
        run.records.last().map_or(0, |r| r.time_ms),
    );
    let span_s = (last_ms - first_ms) as f64 / 1e3;
    let report = ReplayReport {
        run: run.name.clone(),
        kind: run.kind,
        records: outcome.records,
        first_time: format_time(first_ms),
        last_time: format_time(last_ms),
        duration_h: span_s / 3600.0,
        clock_repairs: run.clock_repairs.clone(),
        errors: outcome.errors.clone(),
        wall_s: outcome.wall_s,
        speed_x_real_time: span_s / outcome.wall_s.max(1e-9),
        ms_per_record: outcome.wall_s * 1e3 / outcome.records.max(1) as f64,
        baseline_records: baseline,
        timeline: tl,
        transitions: outcome.events.clone(),
        alarms_db,
        history_db: Some(history_db),
        config: config_path,
    };
    if let Some(p) = &args.plot {
        draw_trend(p, &outcome, &args.indicators, first_ms)
            .with_context(|| format!("drawing {}", p.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    Ok(ExitCode::SUCCESS)
}

/// Draws the chosen indicators of every channel against hours from the first record,
/// one panel each, with the alarm transitions as vertical lines (orange alert, red
/// danger, grey back to ok).
///
/// # Errors
/// An unknown extension, no font, or a write failure.
pub fn draw_trend(
    target: &Path,
    outcome: &ReplayOutcome,
    indicators: &[String],
    first_ms: i64,
) -> Result<()> {
    use plotters::prelude::*;
    super::plot::ensure_font()?;
    let ext = target
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let size = (1200, 260 * indicators.len().max(1) as u32 + 40);
    match ext.as_str() {
        "svg" => {
            let root = SVGBackend::new(target, size).into_drawing_area();
            trend_on(&root, outcome, indicators, first_ms)?;
            root.present().map_err(|e| anyhow!("{e}"))
        }
        "png" => {
            let root = BitMapBackend::new(target, size).into_drawing_area();
            trend_on(&root, outcome, indicators, first_ms)?;
            root.present().map_err(|e| anyhow!("{e}"))
        }
        _ => Err(usage(format!(
            "--plot {}: use a .png or .svg file",
            target.display()
        ))),
    }
}

fn trend_on<DB: plotters::prelude::DrawingBackend>(
    root: &plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    outcome: &ReplayOutcome,
    indicators: &[String],
    first_ms: i64,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    use plotters::prelude::*;
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e}");
    root.fill(&WHITE).map_err(err)?;
    let colours = [
        RGBColor(31, 119, 180),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
    ];
    let h = |ms: i64| (ms - first_ms) as f64 / 3.6e6;
    let x_max = outcome
        .series
        .iter()
        .flat_map(|s| s.1.last())
        .map(|p| h(p.time_ms))
        .fold(1e-3, f64::max);
    let panels = root.split_evenly((indicators.len().max(1), 1));
    for (panel, name) in panels.iter().zip(indicators) {
        let values: Vec<f64> = outcome
            .series
            .iter()
            .flat_map(|s| s.1.iter().filter_map(|p| p.get(name)))
            .filter(|v| v.is_finite())
            .collect();
        let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo, hi)
        } else {
            (0.0, 1.0)
        };
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(panel)
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(60)
            .caption(name, ("sans-serif", 16))
            .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("hours from the first record")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(err)?;
        for e in &outcome.events {
            let c = match e.to {
                Level::Danger => RGBColor(214, 39, 40),
                Level::Alert => RGBColor(255, 127, 14),
                Level::SensorFault => RGBColor(148, 103, 189),
                Level::Ok => RGBColor(160, 160, 160),
            };
            let x = h(e.time_ms);
            chart
                .draw_series(LineSeries::new(
                    [(x, lo - pad), (x, hi + pad)],
                    c.stroke_width(1),
                ))
                .map_err(err)?;
        }
        for (i, (id, pts)) in outcome.series.iter().enumerate() {
            let c = colours[i % colours.len()];
            chart
                .draw_series(LineSeries::new(
                    pts.iter().filter_map(|p| {
                        p.get(name)
                            .filter(|v| v.is_finite())
                            .map(|v| (h(p.time_ms), v))
                    }),
                    c.stroke_width(1),
                ))
                .map_err(err)?
                .label(id.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], c));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}
