//! `rotorwatch analyze`: reads recordings, finds their sample rate, speed and bearing
//! (from the file where it can, saying where each value came from), runs the analysis
//! chain and prints a report for a person, JSON for programs, or a plot.

use super::UsageError;
use crate::bearing::{BearingGeometry, Catalogue, Family};
use crate::diagnosis::{Analyzer, FaultClass, Report, Settings, Speed, Window};
use crate::dsp::resample::decimate;
use crate::ingest::file::{Recording, Sourced, read_recording};
use crate::monitor::report::MatchView;
use crate::signatures::{DEFAULT_LIBRARY_PATH, Library, LibraryError, build_command};
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Standard gravity, m/s² per g (ISO 80000-3).
pub const G_MPS2: f64 = 9.806_65;

/// Arguments of `rotorwatch analyze`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  rotorwatch analyze ../shared/data/cwru/105.mat\n  rotorwatch analyze recording.wav --rpm 600 --bearing paper --unit m/s2\n  rotorwatch analyze ../shared/data/ims/OF.mat --rpm 2000 --bearing ims-za2115 --fs 20000 --segment 20480\n  rotorwatch analyze ../shared/data/cwru/*.mat --json"
)]
pub struct AnalyzeArgs {
    /// Recordings to analyse (.mat, .wav, .csv).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Channel to analyse, by name (DE, FE, BA for CWRU; gs for MFPT; horiz or vert for
    /// FEMTO; ch0… otherwise). Default: DE when present, else the first channel.
    #[arg(long)]
    pub channel: Option<String>,
    /// Shaft speed in r/min, overriding the file's own.
    #[arg(long, conflicts_with = "rpm_near")]
    pub rpm: Option<f64>,
    /// Estimate the shaft speed of each block from its own spectrum (the comb of shaft
    /// harmonics 1x–5x that stands highest over its floor) within ±--rpm-tolerance of this
    /// nominal speed, r/min, instead of taking it from the file: for a recording without a
    /// tachometer, or whose speed is only the nameplate's. Where no comb stands out the
    /// nominal speed is used, and the report says so.
    #[arg(long, value_name = "RPM")]
    pub rpm_near: Option<f64>,
    /// Relative search range of --rpm-near.
    #[arg(
        long,
        value_name = "FRACTION",
        default_value_t = 0.05,
        requires = "rpm_near"
    )]
    pub rpm_tolerance: f64,
    /// Sample rate in Hz, overriding the file's own (needed when neither the file nor a
    /// manifest.csv beside it gives one).
    #[arg(long)]
    pub fs: Option<f64>,
    /// Bearing from the catalogue (see config/bearings.toml). Default: inferred from the
    /// file (CWRU drive end / fan end, MFPT, FEMTO) where it can be.
    #[arg(long)]
    pub bearing: Option<String>,
    /// A bearing catalogue to use instead of the built-in one.
    #[arg(long, value_name = "FILE")]
    pub bearings: Option<PathBuf>,
    /// Unit of the samples: g or m/s2 (for the velocity RMS and the statistics).
    #[arg(long, default_value = "g")]
    pub unit: String,
    /// Decimate by this integer factor (with an anti-alias filter) before analysis.
    #[arg(long, default_value_t = 1)]
    pub decimate: usize,
    /// Analyse consecutive blocks of N samples, one line each, instead of the whole file.
    #[arg(long, value_name = "N")]
    pub segment: Option<usize>,
    /// Use this demodulation band (Hz, LO:HI) instead of the kurtogram's.
    #[arg(long, value_name = "LO:HI")]
    pub band: Option<String>,
    /// Print JSON (one object per file) instead of the report.
    #[arg(long)]
    pub json: bool,
    /// Draw the spectrum and the envelope spectrum with the defect frequencies marked
    /// (.svg or .png). With several files, the file stem is added to the name.
    #[arg(long, value_name = "OUT")]
    pub plot: Option<PathBuf>,
    /// Print only the one-line summary per file.
    #[arg(long, short)]
    pub quiet: bool,
    /// The fault-signature library to match each report against (`rotorwatch signatures
    /// build`). The match is printed beside the verdict and never changes it; without a
    /// usable library the output says why the match is unavailable.
    #[arg(long, value_name = "PATH", default_value = DEFAULT_LIBRARY_PATH)]
    pub library: PathBuf,
}

/// The signature match of one report, as printed beside the verdict: the daemon's view
/// of it, and the library file it came from.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MatchOutcome {
    /// The library file.
    pub library: PathBuf,
    /// Whether a match was made, why not, or the match.
    #[serde(flatten)]
    pub view: MatchView,
}

impl MatchOutcome {
    fn of(
        library: &std::result::Result<Library, LibraryError>,
        path: &Path,
        bearing: &str,
        report: &Report,
    ) -> MatchOutcome {
        let view = match library {
            Err(e @ LibraryError::Io { .. }) => MatchView::unavailable(e.to_string()),
            Err(e) => MatchView::unavailable(format!(
                "{e} (build one with `{}`)",
                build_command(path, &[bearing])
            )),
            Ok(lib) if lib.bearing(bearing).is_none() => {
                let mut names = lib.bearing_names();
                names.push(bearing);
                MatchView::unavailable(format!(
                    "{} has no signatures of the bearing {bearing} (add them with `{}`)",
                    path.display(),
                    build_command(path, &names)
                ))
            }
            Ok(lib) => MatchView::matched(lib, bearing, report),
        };
        MatchOutcome {
            library: path.to_path_buf(),
            view,
        }
    }

    /// A short form for one-line output: `ball 0.74` or `unavailable`.
    fn short(&self) -> String {
        match &self.view.result {
            Some(m) => format!("{} {:.2}", m.best.id(), m.similarity),
            None => "unavailable".into(),
        }
    }

    /// The lines of the human report.
    fn text(&self) -> String {
        let mut s = String::new();
        match &self.view.result {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "match     {} (signatures of {}, {:.0}–{:.0} r/min interpolated)",
                    m.summary,
                    self.library.display(),
                    m.between_rpm.0,
                    m.between_rpm.1
                );
                let _ = writeln!(
                    s,
                    "          similarity: {}",
                    m.classes
                        .iter()
                        .map(|c| format!("{} {:.2}", c.class, c.similarity))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "match     unavailable: {}; the verdict stands on the evidence alone",
                    self.view.unavailable.as_deref().unwrap_or("no library")
                );
            }
        }
        s
    }
}

/// Everything resolved about one recording before analysis.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Prepared {
    /// The file.
    pub file: PathBuf,
    /// Channel analysed.
    pub channel: String,
    /// Where the channel's samples came from.
    pub channel_source: String,
    /// Sample rate after decimation, Hz, with its source.
    pub fs_hz: Sourced<f64>,
    /// Shaft speed, r/min, with its source.
    pub speed_rpm: Sourced<f64>,
    /// Bearing name, with its source.
    pub bearing: Sourced<String>,
    /// Scale from the file's unit to m/s².
    #[serde(skip)]
    pub to_mps2: f64,
    /// Samples (after decimation).
    #[serde(skip)]
    pub samples: Vec<f32>,
}

/// Runs `rotorwatch analyze`.
///
/// # Errors
/// A file that cannot be read or lacks what the analysis needs, or bad arguments.
pub fn run(args: &AnalyzeArgs) -> Result<ExitCode> {
    let catalogue = match &args.bearings {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading bearing catalogue {}", p.display()))?;
            Catalogue::from_toml(&text).map_err(|e| UsageError {
                message: format!("{}: {e}", p.display()),
            })?
        }
        None => Catalogue::builtin(),
    };
    let to_mps2 = match args.unit.as_str() {
        "g" => G_MPS2,
        "m/s2" | "m/s^2" | "mps2" => 1.0,
        other => {
            return Err(UsageError {
                message: format!("--unit {other:?}: use g or m/s2"),
            }
            .into());
        }
    };
    let band = match &args.band {
        None => None,
        Some(s) => Some(parse_band(s)?),
    };
    if args.decimate == 0 {
        return Err(UsageError {
            message: "--decimate must be at least 1".into(),
        }
        .into());
    }
    // The separated view is shown, never weighed (see `Report::separated`).
    let mut analyzer = Analyzer::new(Settings {
        fixed_band_hz: band,
        ..Settings::default()
    })
    .with_separated_view();
    let library = Library::load(&args.library);
    if let Err(e) = &library
        && (args.json || args.quiet || args.files.len() > 1)
    {
        match e {
            LibraryError::Io { .. } => eprintln!("rotorwatch: signature match unavailable: {e}"),
            _ => eprintln!(
                "rotorwatch: signature match unavailable: {e} (build one with `{}`)",
                build_command(&args.library, &[])
            ),
        }
    }
    let many = args.files.len() > 1;
    let mut totals: BTreeMap<&'static str, usize> = BTreeMap::new();
    let mut failures = 0usize;
    for file in &args.files {
        let outcome = prepare(args, file, &catalogue, to_mps2).and_then(|p| {
            let bearing = catalogue
                .get(&p.bearing.value)
                .expect("bearing resolved from the catalogue");
            analyse_one(args, &mut analyzer, &library, &p, bearing, many)
        });
        match outcome {
            Ok(classes) => {
                for c in classes {
                    *totals.entry(c.label()).or_default() += 1;
                }
            }
            Err(e) => {
                failures += 1;
                if !many {
                    return Err(e);
                }
                eprintln!("rotorwatch: {}: {e:#}", file.display());
            }
        }
    }
    if many && !args.json {
        let parts: Vec<String> = totals.iter().map(|(k, v)| format!("{v} {k}")).collect();
        println!(
            "total: {} files analysed, {} failed; verdicts: {}",
            args.files.len() - failures,
            failures,
            if parts.is_empty() {
                "none".into()
            } else {
                parts.join(", ")
            }
        );
    }
    Ok(if failures > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn parse_band(s: &str) -> Result<(f64, f64)> {
    let bad = || UsageError {
        message: format!("--band {s:?}: expected LO:HI in Hz, e.g. 2000:4000"),
    };
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let lo: f64 = a.trim().parse().map_err(|_| bad())?;
    let hi: f64 = b.trim().parse().map_err(|_| bad())?;
    if !(lo >= 0.0 && hi > lo) {
        return Err(bad().into());
    }
    Ok((lo, hi))
}

/// Reads a file and resolves channel, sample rate, speed and bearing.
///
/// # Errors
/// The file cannot be read, or a value the analysis needs is nowhere to be found.
pub fn prepare(
    args: &AnalyzeArgs,
    file: &Path,
    catalogue: &Catalogue,
    to_mps2: f64,
) -> Result<Prepared> {
    let rec = read_recording(file)?;
    let manifest = manifest_row(file);
    let channel = match &args.channel {
        Some(name) => rec.channel(name).ok_or_else(|| UsageError {
            message: format!(
                "{}: no channel {name:?}; the file has {}",
                file.display(),
                rec.channel_names().join(", ")
            ),
        })?,
        None => rec.channel("DE").unwrap_or(&rec.channels[0]),
    };
    let fs = resolve(
        (args.fs, "--fs"),
        rec.sample_rate_hz.as_ref(),
        manifest.as_ref().and_then(|m| m.fs_hz),
    )
    .ok_or_else(|| UsageError {
        message: format!(
            "{}: the sample rate is not in the file (and no manifest.csv beside it names it); pass --fs HZ",
            file.display()
        ),
    })?;
    let speed = match args.rpm_near {
        Some(rpm) => {
            if !(args.rpm_tolerance > 0.0 && args.rpm_tolerance < 0.5) {
                return Err(UsageError {
                    message: format!(
                        "--rpm-tolerance {} must lie between 0 and 0.5 (a fraction of the nominal speed)",
                        args.rpm_tolerance
                    ),
                }
                .into());
            }
            Sourced::new(
                rpm,
                format!(
                    "nominal, --rpm-near; each block's speed is estimated from its spectrum within ±{:.1} %",
                    args.rpm_tolerance * 100.0
                ),
            )
        }
        None => resolve(
            (args.rpm, "--rpm"),
            rec.shaft_speed_rpm.as_ref(),
            manifest.as_ref().and_then(|m| m.rpm),
        )
        .ok_or_else(|| UsageError {
            message: format!(
                "{}: the shaft speed is not in the file; pass --rpm R, or --rpm-near R to estimate it from the spectrum",
                file.display()
            ),
        })?,
    };
    if !(fs.value > 0.0 && fs.value.is_finite()) {
        return Err(UsageError {
            message: format!(
                "{}: sample rate {} Hz is not positive",
                file.display(),
                fs.value
            ),
        }
        .into());
    }
    if !(speed.value > 0.0 && speed.value.is_finite()) {
        return Err(UsageError {
            message: format!(
                "{}: shaft speed {} r/min is not positive",
                file.display(),
                speed.value
            ),
        }
        .into());
    }
    let bearing = match &args.bearing {
        Some(b) => Sourced::new(b.clone(), "--bearing"),
        None => infer_bearing(&rec, channel).ok_or_else(|| UsageError {
            message: format!(
                "{}: cannot tell which bearing this sensor watches; pass --bearing NAME (one of: {})",
                file.display(),
                catalogue.names().join(", ")
            ),
        })?,
    };
    if catalogue.get(&bearing.value).is_none() {
        return Err(UsageError {
            message: format!(
                "unknown bearing {:?}; the catalogue has {}",
                bearing.value,
                catalogue.names().join(", ")
            ),
        }
        .into());
    }
    let mut samples = channel.samples.clone();
    let mut fs_hz = fs;
    if args.decimate > 1 {
        samples = decimate(&samples, args.decimate);
        fs_hz = Sourced::new(
            fs_hz.value / args.decimate as f64,
            format!("{}, decimated by {}", fs_hz.source, args.decimate),
        );
    }
    Ok(Prepared {
        file: file.to_path_buf(),
        channel: channel.name.clone(),
        channel_source: channel.source.clone(),
        fs_hz,
        speed_rpm: speed,
        bearing,
        to_mps2,
        samples,
    })
}

/// A value from the first place that has it: the command line, the file, the data set's
/// manifest — with where it came from.
fn resolve(
    flag: (Option<f64>, &str),
    in_file: Option<&Sourced<f64>>,
    in_manifest: Option<f64>,
) -> Option<Sourced<f64>> {
    flag.0
        .map(|v| Sourced::new(v, flag.1))
        .or_else(|| in_file.cloned())
        .or_else(|| in_manifest.map(|v| Sourced::new(v, "the data set's manifest.csv")))
}

/// Which bearing a channel watches, where the file says so by its layout: a CWRU
/// drive-end or fan-end variable, the MFPT `bearing` struct, a FEMTO PRONOSTIA file.
fn infer_bearing(
    rec: &Recording,
    channel: &crate::ingest::file::Channel,
) -> Option<Sourced<String>> {
    let src = &channel.source;
    if src.contains("_DE_time") {
        return Some(Sourced::new(
            "cwru-6205".into(),
            "CWRU drive-end variable (SKF 6205)",
        ));
    }
    if src.contains("_FE_time") {
        return Some(Sourced::new(
            "cwru-6203".into(),
            "CWRU fan-end variable (SKF 6203)",
        ));
    }
    if src.contains("bearing.gs") {
        return Some(Sourced::new("mfpt".into(), "MFPT struct bearing"));
    }
    if rec.channel("horiz").is_some() && rec.channel("vert").is_some() {
        return Some(Sourced::new("femto".into(), "FEMTO PRONOSTIA file layout"));
    }
    None
}

/// A row of a `manifest.csv` beside a recording (the data sets' sidecar format:
/// `file,dataset,fs_hz,rpm,…`).
#[derive(Debug, Clone)]
struct ManifestRow {
    fs_hz: Option<f64>,
    rpm: Option<f64>,
}

fn manifest_row(file: &Path) -> Option<ManifestRow> {
    // The manifest sits beside the file, or one folder up with paths like
    // `Bearing1_1/acc_00001.csv` (FEMTO).
    let parent = file.parent()?;
    for dir in [Some(parent), parent.parent()].into_iter().flatten() {
        let Ok(text) = std::fs::read_to_string(dir.join("manifest.csv")) else {
            continue;
        };
        let rel = file
            .strip_prefix(dir)
            .ok()?
            .to_string_lossy()
            .replace('\\', "/");
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next()?.split(',').map(str::trim).collect();
        let col = |name: &str| header.iter().position(|h| *h == name);
        let (file_col, fs_col, rpm_col) = (col("file")?, col("fs_hz"), col("rpm"));
        for line in lines {
            let cells = split_csv(line);
            if cells.get(file_col).map(|c| c.trim()) != Some(rel.as_str()) {
                continue;
            }
            let num = |c: Option<usize>| {
                c.and_then(|i| cells.get(i))
                    .and_then(|v| v.split_whitespace().next())
                    .and_then(|v| v.parse::<f64>().ok())
            };
            return Some(ManifestRow {
                fs_hz: num(fs_col),
                rpm: num(rpm_col),
            });
        }
    }
    None
}

fn split_csv(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    for ch in line.chars() {
        match ch {
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(std::mem::take(&mut cur)),
            _ => cur.push(ch),
        }
    }
    out.push(cur);
    out
}

/// The JSON object printed per file (or per block with `--segment`).
#[derive(Debug, serde::Serialize)]
struct JsonOut<'a> {
    #[serde(flatten)]
    prepared: &'a Prepared,
    block: Option<(usize, usize)>,
    report: &'a Report,
    signature_match: &'a MatchOutcome,
}

fn analyse_one(
    args: &AnalyzeArgs,
    analyzer: &mut Analyzer,
    library: &std::result::Result<Library, LibraryError>,
    p: &Prepared,
    bearing: &BearingGeometry,
    many: bool,
) -> Result<Vec<FaultClass>> {
    let shaft_hz = p.speed_rpm.value / 60.0;
    let speed = if args.rpm_near.is_some() {
        Speed::Estimate {
            nominal_hz: shaft_hz,
            tolerance: args.rpm_tolerance,
        }
    } else {
        Speed::Known(shaft_hz)
    };
    let fs = p.fs_hz.value;
    let blocks: Vec<(usize, usize)> = match args.segment {
        Some(0) => {
            return Err(UsageError {
                message: "--segment must be at least 1 sample".into(),
            }
            .into());
        }
        Some(n) => (0..p.samples.len() / n)
            .map(|i| (i * n, (i + 1) * n))
            .collect(),
        None => vec![(0, p.samples.len())],
    };
    if blocks.is_empty() {
        return Err(UsageError {
            message: format!(
                "{}: {} samples, fewer than one segment of {}",
                p.file.display(),
                p.samples.len(),
                args.segment.unwrap_or(0)
            ),
        }
        .into());
    }
    let mut classes = Vec::new();
    if !args.json && !args.quiet && !many {
        print!("{}", header_text(p, bearing, args.rpm_near.is_some()));
    }
    for (bi, &(a, b)) in blocks.iter().enumerate() {
        let report = analyzer.analyze(Window::with_speed(&p.samples[a..b], fs, speed, bearing));
        classes.push(report.verdict.class);
        let matched = MatchOutcome::of(library, &args.library, &p.bearing.value, &report);
        if args.json {
            let out = JsonOut {
                prepared: p,
                block: args.segment.map(|_| (a, b)),
                report: &report,
                signature_match: &matched,
            };
            println!("{}", serde_json::to_string(&out)?);
        } else if many || args.quiet {
            let name = p.file.file_name().map_or_else(
                || p.file.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            let block = args
                .segment
                .map_or(String::new(), |_| format!(" block {}", bi + 1));
            println!(
                "{name}{block}: {}{} [signature match: {}]",
                report.verdict.summary(),
                estimated_speed(args, &report),
                matched.short()
            );
        } else if args.segment.is_some() {
            println!(
                "block {} [{a}..{b}) {:.2} s: RMS {:.3} kurtosis {:.1}: {}{} [signature match: {}]",
                bi + 1,
                a as f64 / fs,
                report.stats.rms,
                report.stats.kurtosis,
                report.verdict.summary(),
                estimated_speed(args, &report),
                matched.short()
            );
        } else {
            print!("{}", report_text(p, &report));
            print!("{}", matched.text());
        }
        if let Some(out) = &args.plot {
            let target = if many || args.segment.is_some() {
                let stem = p
                    .file
                    .file_stem()
                    .map_or("plot".into(), |s| s.to_string_lossy().into_owned());
                let suffix = args
                    .segment
                    .map_or(String::new(), |_| format!("-{}", bi + 1));
                let ext = out
                    .extension()
                    .map_or("svg".into(), |e| e.to_string_lossy().into_owned());
                let base = out.with_extension("");
                PathBuf::from(format!("{}-{stem}{suffix}.{ext}", base.display()))
            } else {
                out.clone()
            };
            super::plot::draw(&target, p, &p.samples[a..b], &report)
                .with_context(|| format!("drawing {}", target.display()))?;
            if !args.json {
                eprintln!("plot written to {}", target.display());
            }
        }
    }
    Ok(classes)
}

/// ` (speed 1796.2 r/min, estimated)` after a one-line summary, when --rpm-near asked for
/// an estimate; nothing otherwise.
fn estimated_speed(args: &AnalyzeArgs, r: &Report) -> String {
    if args.rpm_near.is_none() {
        return String::new();
    }
    let how = if r.nominal_speed_used {
        "nominal: no shaft comb stands out"
    } else {
        "estimated"
    };
    format!(" (speed {:.1} r/min, {how})", r.shaft_hz * 60.0)
}

fn header_text(p: &Prepared, bearing: &BearingGeometry, estimating: bool) -> String {
    let mut s = String::new();
    let fs = p.fs_hz.value;
    let f = bearing.frequencies_at_rpm(p.speed_rpm.value);
    let _ = writeln!(s, "file      {}", p.file.display());
    let _ = writeln!(
        s,
        "channel   {} ({}), {} samples at {} Hz ({}), {:.2} s",
        p.channel,
        p.channel_source,
        p.samples.len(),
        fs,
        p.fs_hz.source,
        p.samples.len() as f64 / fs
    );
    let _ = writeln!(
        s,
        "speed     {:.1} r/min = {:.3} Hz ({})",
        p.speed_rpm.value, f.shaft_hz, p.speed_rpm.source
    );
    let _ = writeln!(
        s,
        "bearing   {} — {} ({})",
        bearing.name, bearing.designation, p.bearing.source
    );
    // With --rpm-near these are the nominal speed's; each report gives its own.
    let at = if estimating {
        "at the nominal speed: "
    } else {
        ""
    };
    let _ = writeln!(
        s,
        "          {at}FTF {:.2} Hz  BSF {:.2} Hz  2xBSF {:.2} Hz  BPFO {:.2} Hz  BPFI {:.2} Hz",
        f.ftf_hz,
        f.bsf_hz,
        f.of(Family::TwoBsf),
        f.bpfo_hz,
        f.bpfi_hz
    );
    s
}

/// The report for a person.
pub fn report_text(p: &Prepared, r: &Report) -> String {
    let mut s = String::new();
    let st = &r.stats;
    let unit = if p.to_mps2 == 1.0 { "m/s²" } else { "g" };
    if !r.speed_note.is_empty() {
        let f = &r.frequencies;
        let _ = writeln!(
            s,
            "speed     {:.1} r/min = {:.3} Hz ({}); at this speed FTF {:.2} Hz  BSF {:.2} Hz  2xBSF {:.2} Hz  BPFO {:.2} Hz  BPFI {:.2} Hz",
            r.shaft_hz * 60.0,
            r.shaft_hz,
            r.speed_note,
            f.ftf_hz,
            f.bsf_hz,
            f.of(Family::TwoBsf),
            f.bpfo_hz,
            f.bpfi_hz
        );
    }
    let _ = writeln!(
        s,
        "stats     RMS {:.4} {unit}  peak {:.3} {unit}  crest {:.2}  kurtosis {:.2}  velocity RMS {:.3} mm/s (10–1000 Hz){}",
        st.rms,
        st.peak,
        st.crest,
        st.kurtosis,
        r.velocity_rms_unit_s * p.to_mps2 * 1e3,
        if st.clipped > 0 {
            format!("  CLIPPED: {} samples at the extreme", st.clipped)
        } else {
            String::new()
        }
    );
    if let Some(b) = r.chosen_band() {
        let band = b.ses.band;
        let _ = writeln!(
            s,
            "band      {:.0}–{:.0} Hz ({}, level {:.1}, spectral kurtosis {:.2}); SES {:.2} Hz/bin, {} segments",
            band.lo_hz, band.hi_hz, b.role, band.level, band.kurtosis, b.ses.df_hz, b.ses.segments
        );
        let _ = writeln!(
            s,
            "lines     (significant from evidence {:.1}: −log10 of the chance that noise makes such a peak)",
            r.line_threshold
        );
        let _ = writeln!(
            s,
            "          {:<12} {:>9} {:>9} {:>7} {:>8}  ",
            "line", "expect Hz", "found Hz", "SNR dB", "evidence"
        );
        // Shaft harmonics are listed only where they stand out.
        for l in b.lines.iter().filter(|l| {
            l.testable && (l.class != FaultClass::Normal || l.evidence >= r.line_threshold)
        }) {
            let mark = if l.evidence >= r.line_threshold {
                "*"
            } else {
                ""
            };
            let shared = if l.unique { "" } else { " (shared)" };
            // A sideband counts only beside a carrier that can carry it.
            let orphan = if l.carrier_found || l.evidence < r.line_threshold {
                ""
            } else {
                " (not its carrier's: carrier absent or far weaker)"
            };
            let _ = writeln!(
                s,
                "          {:<12} {:>9.2} {:>9.2} {:>7.1} {:>8.1}  {mark}{shared}{orphan}",
                l.label, l.expected_hz, l.found_hz, l.snr_db, l.evidence
            );
        }
        let peaks: Vec<String> = b
            .top_peaks
            .iter()
            .map(|p| {
                format!(
                    "{:.1} Hz ({:.2}x, {:+.0} dB, ev {:.0})",
                    p.hz,
                    p.hz / r.shaft_hz,
                    p.snr_db,
                    p.evidence
                )
            })
            .collect();
        let _ = writeln!(s, "peaks     {}", peaks.join(", "));
        let _ = writeln!(s, "classes   {}", class_scores(&b.classes));
    }
    for (i, b) in r.bands.iter().enumerate() {
        if Some(i) == r.chosen {
            continue;
        }
        let band = b.ses.band;
        let _ = writeln!(
            s,
            "also      {:.0}–{:.0} Hz ({}, SK {:.2}): {}; peaks {}",
            band.lo_hz,
            band.hi_hz,
            b.role,
            band.kurtosis,
            class_scores(&b.classes),
            b.top_peaks
                .iter()
                .take(5)
                .map(|p| format!(
                    "{:.1} Hz ({:.2}x, {:+.0} dB, ev {:.0})",
                    p.hz,
                    p.hz / r.shaft_hz,
                    p.snr_db,
                    p.evidence
                ))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let Some(v) = &r.separated {
        let _ = writeln!(
            s,
            "separated discrete lines removed: {} bins ({:.0} % of the power, bins above {:.1}x their floor); lines from evidence {:.1}; not weighed in the verdict",
            v.separation.removed_bins,
            100.0 * v.separation.removed_power_fraction,
            v.separation.threshold_ratio,
            v.line_threshold
        );
        for (i, b) in v.bands.iter().enumerate() {
            let band = b.ses.band;
            let lines: Vec<String> = b
                .lines
                .iter()
                .filter(|l| {
                    l.testable && l.class != FaultClass::Normal && l.evidence >= v.line_threshold
                })
                .map(|l| format!("{} {:.2} Hz ev {:.1}", l.label, l.found_hz, l.evidence))
                .collect();
            let _ = writeln!(
                s,
                "          {}{:.0}–{:.0} Hz ({}, SK {:.2}): {}; lines {}",
                if Some(i) == v.chosen { "* " } else { "" },
                band.lo_hz,
                band.hi_hz,
                b.role,
                band.kurtosis,
                class_scores(&b.classes),
                if lines.is_empty() {
                    "none significant".to_string()
                } else {
                    lines.join(", ")
                }
            );
        }
        let _ = writeln!(s, "          alone it would read: {}", v.verdict.summary());
    }
    let _ = writeln!(s, "verdict   {}", r.verdict.summary());
    for e in &r.verdict.evidence {
        let _ = writeln!(s, "          - {e}");
    }
    s
}

/// The class scores of one envelope spectrum, cage excluded: `outer race 12.3, …`.
fn class_scores(classes: &[crate::diagnosis::ClassEvidence]) -> String {
    classes
        .iter()
        .filter(|c| c.class != FaultClass::Cage)
        .map(|c| format!("{} {:.1}", c.class, c.score))
        .collect::<Vec<_>>()
        .join(", ")
}
