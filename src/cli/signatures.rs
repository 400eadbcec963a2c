//! `rotorwatch signatures build|list|show`: the fault-signature library — built from the
//! rotor model for every bearing of a configuration, listed, and shown line by line.

use super::UsageError;
use crate::bearing::Catalogue;
use crate::signatures::library::{LibraryFile, SignatureClass};
use crate::signatures::vector::SLOTS;
use crate::signatures::{
    BuildError, BuildProgress, BuildRequest, DEFAULT_LIBRARY_PATH, Library, LibraryError,
    LibrarySpec, build,
};
use crate::sim::params::PAPER_RIG;
use anyhow::{Context, Result};
use serde::Deserialize;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Arguments of `rotorwatch signatures`.
#[derive(Debug, clap::Args)]
pub struct SignaturesArgs {
    /// What to do with the library.
    #[command(subcommand)]
    pub command: SignaturesCommand,
}

/// The `signatures` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum SignaturesCommand {
    /// Simulate every bearing of the configuration (without --config or --bearing: every
    /// bearing of the catalogue) over the speed grid, healthy and with outer-race,
    /// inner-race and ball defects of each size, analyse each record as live data is
    /// analysed, and write the library. Entries whose inputs did not change are reused
    /// from the existing library.
    #[command(
        after_help = "The configuration is the daemon's TOML file: its [signatures] table (speed grid rpm_from, rpm_to, rpm_step; sizes_m; record_seconds; transient_periods; rate_hz; noise_rms; slip_rms; seed; model) and the bearing of each [[channels]] entry are read, every other key is ignored. Without --config the defaults are used (600-1800 r/min every 60, sizes 0.3 and 0.6 mm, 2 s per record, sensor noise 0.2 m/s² RMS, 1 % random slip). When neither the configuration nor --bearing names a bearing, every bearing of the catalogue is built: without arguments, the library that `rotorwatch analyze` reads by default.\n\nExamples:\n  rotorwatch signatures build\n  rotorwatch signatures build --config rotorwatch.toml\n  rotorwatch signatures build --bearing cwru-6205 --bearing mfpt --library lib.json"
    )]
    Build(BuildArgs),
    /// Print what a library holds: provenance, grid, bearings and entries.
    List(LibraryArgs),
    /// Print the signatures of one or every bearing at one speed, line by line.
    #[command(
        after_help = "Each column is one class (and defect size); each row one line of the envelope spectrum, named in the order domain (multiples of the bearing's defect frequencies). A cell is the line's strength in [0, 1): 0.55 is a line just significant, near 1 an overwhelming one.\n\nExample:\n  rotorwatch signatures show --bearing cwru-6205 --rpm 1750"
    )]
    Show(ShowArgs),
}

/// Arguments of `signatures build`.
#[derive(Debug, clap::Args)]
pub struct BuildArgs {
    /// The daemon's configuration (TOML); its `[signatures]` table and `channels[].bearing`
    /// are read, every other key ignored.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Build for this bearing of the catalogue (repeatable); replaces the configuration's
    /// bearings.
    #[arg(long = "bearing", value_name = "NAME")]
    pub bearings: Vec<String>,
    /// The library file. Default: <data_dir>/signatures.json of the configuration, else
    /// rotorwatch-data/signatures.json.
    #[arg(long, value_name = "PATH")]
    pub library: Option<PathBuf>,
    /// Worker threads. Default: every core.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Simulate everything again instead of reusing unchanged entries.
    #[arg(long)]
    pub force: bool,
}

/// Arguments naming a library.
#[derive(Debug, clap::Args)]
pub struct LibraryArgs {
    /// The library file.
    #[arg(long, value_name = "PATH", default_value = DEFAULT_LIBRARY_PATH)]
    pub library: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `signatures show`.
#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    /// The library file.
    #[arg(long, value_name = "PATH", default_value = DEFAULT_LIBRARY_PATH)]
    pub library: PathBuf,
    /// The bearing to show. Default: every bearing of the library.
    #[arg(long)]
    pub bearing: Option<String>,
    /// The grid speed to show, r/min (the nearest grid speed is taken). Default: the
    /// middle of the grid.
    #[arg(long)]
    pub rpm: Option<f64>,
    /// Print the bearing's signatures as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// The part of the daemon's configuration this command reads; other keys are ignored.
#[derive(Debug, Default, Deserialize)]
struct ConfigView {
    #[serde(default)]
    data_dir: Option<PathBuf>,
    #[serde(default)]
    signatures: LibrarySpec,
    #[serde(default)]
    channels: Vec<ChannelView>,
}

#[derive(Debug, Deserialize)]
struct ChannelView {
    #[serde(default)]
    bearing: Option<String>,
}

/// Runs `rotorwatch signatures …`.
///
/// # Errors
/// Bad arguments or configuration (a [`UsageError`]), a library that cannot be read or
/// written, a simulation that fails.
pub fn run(args: &SignaturesArgs) -> Result<ExitCode> {
    match &args.command {
        SignaturesCommand::Build(a) => run_build(a),
        SignaturesCommand::List(a) => run_list(a),
        SignaturesCommand::Show(a) => run_show(a),
    }
}

fn usage(message: String) -> anyhow::Error {
    UsageError { message }.into()
}

fn run_build(args: &BuildArgs) -> Result<ExitCode> {
    let (view, config_dir) = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading configuration {}", p.display()))?;
            let view: ConfigView =
                toml::from_str(&text).map_err(|e| usage(format!("{}: {e}", p.display())))?;
            (view, p.parent().map(Path::to_path_buf))
        }
        None => (ConfigView::default(), None),
    };
    let spec = view.signatures.clone();
    let mut bearings: Vec<String> = if args.bearings.is_empty() {
        view.channels
            .iter()
            .filter_map(|c| c.bearing.clone())
            .collect()
    } else {
        args.bearings.clone()
    };
    let mut seen = std::collections::BTreeSet::new();
    bearings.retain(|b| seen.insert(b.clone()));
    let catalogue = Catalogue::builtin();
    if bearings.is_empty() {
        // Nothing names a bearing: the library `analyze` reads by default, of every
        // bearing it knows.
        bearings = catalogue.names().into_iter().map(String::from).collect();
        eprintln!(
            "rotorwatch: {}: building every bearing of the catalogue ({})",
            if args.config.is_some() {
                "the configuration's channels name no bearing"
            } else {
                "no --config or --bearing"
            },
            bearings.join(", ")
        );
    }
    let library_path = args
        .library
        .clone()
        .unwrap_or_else(|| match &view.data_dir {
            Some(d) => d.join("signatures.json"),
            None => PathBuf::from(DEFAULT_LIBRARY_PATH),
        });
    let (model_toml, model_source) = match &spec.model {
        Some(m) => {
            let path = match &config_dir {
                Some(dir) if m.is_relative() => dir.join(m),
                _ => m.clone(),
            };
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("reading signatures.model {}", path.display()))?;
            (text, path.display().to_string())
        }
        None => (
            PAPER_RIG.to_string(),
            "built-in config/paper_rig.toml".to_string(),
        ),
    };
    let previous = if args.force {
        None
    } else {
        match Library::load(&library_path) {
            Ok(lib) => Some(lib),
            Err(LibraryError::Missing { .. }) => None,
            Err(e) => {
                eprintln!("rotorwatch: {e}; building it anew");
                None
            }
        }
    };
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    if threads == 0 {
        return Err(usage("--threads must be at least 1".into()));
    }
    let created = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let req = BuildRequest {
        spec: &spec,
        model_toml: &model_toml,
        model_source: &model_source,
        catalogue: &catalogue,
        bearings: &bearings,
        previous: previous.as_ref(),
        threads,
        path: &library_path,
        created_unix_s: created,
    };
    let bar =
        indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::stderr());
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} {elapsed_precise} (eta {eta})",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(format!("signatures of {}", bearings.join(", ")));
    let t0 = Instant::now();
    let built = build(&req, &mut |p: BuildProgress| {
        bar.set_length(p.total as u64);
        bar.set_position(p.done as u64);
    });
    bar.finish_and_clear();
    let built = match built {
        Ok(b) => b,
        Err(e @ BuildError::Invalid(_)) => return Err(usage(e.to_string())),
        Err(e) => return Err(e.into()),
    };
    let wall = t0.elapsed().as_secs_f64();
    built
        .library
        .save(&library_path)
        .with_context(|| "saving the signature library")?;
    let file = built.library.file();
    let speeds = spec.speeds_rpm();
    println!(
        "built {} signatures of {} ({} speeds {}–{} r/min, sizes {} mm) in {:.1} s on {} threads: {} simulated, {} reused",
        file.bearings
            .iter()
            .map(|b| b.signatures.len())
            .sum::<usize>(),
        bearings.join(", "),
        speeds.len(),
        spec.rpm_from,
        speeds.last().copied().unwrap_or(spec.rpm_to),
        spec.sizes_m
            .iter()
            .map(|&s| millimetres(s))
            .collect::<Vec<_>>()
            .join(", "),
        wall,
        threads,
        built.simulated,
        built.reused
    );
    println!(
        "wrote {} (format {}, parameter hash {})",
        library_path.display(),
        file.format_version,
        file.parameter_hash
    );
    Ok(ExitCode::SUCCESS)
}

/// A width in metres as millimetres, without float noise: `0.18`, `0.6`.
fn millimetres(m: f64) -> String {
    let s = format!("{:.4}", m * 1e3);
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn load(path: &Path) -> Result<Library> {
    Library::load(path).map_err(|e| match e {
        LibraryError::Missing { .. } => usage(e.to_string()),
        other => other.into(),
    })
}

fn run_list(args: &LibraryArgs) -> Result<ExitCode> {
    let lib = load(&args.library)?;
    let f = lib.file();
    if args.json {
        #[derive(serde::Serialize)]
        struct Entry<'a> {
            name: &'a str,
            designation: &'a str,
            signatures: usize,
            rpm: (f64, f64),
        }
        #[derive(serde::Serialize)]
        struct Out<'a> {
            path: String,
            format_version: u32,
            software_version: &'a str,
            chain_revision: &'a str,
            created_unix_s: u64,
            parameter_hash: &'a str,
            model_source: &'a str,
            spec: &'a LibrarySpec,
            bearings: Vec<Entry<'a>>,
        }
        let out = Out {
            path: args.library.display().to_string(),
            format_version: f.format_version,
            software_version: &f.software_version,
            chain_revision: &f.chain_revision,
            created_unix_s: f.created_unix_s,
            parameter_hash: &f.parameter_hash,
            model_source: &f.model_source,
            spec: &f.spec,
            bearings: f
                .bearings
                .iter()
                .map(|b| Entry {
                    name: &b.name,
                    designation: &b.designation,
                    signatures: b.signatures.len(),
                    rpm: speed_range(b),
                })
                .collect(),
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print!("{}", list_text(&args.library, f));
    }
    Ok(ExitCode::SUCCESS)
}

fn speed_range(b: &crate::signatures::library::BearingSignatures) -> (f64, f64) {
    let lo = b
        .signatures
        .iter()
        .map(|s| s.rpm)
        .fold(f64::INFINITY, f64::min);
    let hi = b.signatures.iter().map(|s| s.rpm).fold(0.0, f64::max);
    (lo, hi)
}

fn list_text(path: &Path, f: &LibraryFile) -> String {
    let mut s = String::new();
    let sp = &f.spec;
    let _ = writeln!(s, "library   {}", path.display());
    let _ = writeln!(
        s,
        "format    {} version {}, built by rotorwatch {} (chain revision {}) at UNIX time {}",
        f.format, f.format_version, f.software_version, f.chain_revision, f.created_unix_s
    );
    let _ = writeln!(
        s,
        "params    hash {}; model {} (hash {})",
        f.parameter_hash, f.model_source, f.model_hash
    );
    let _ = writeln!(
        s,
        "grid      {}–{} r/min every {}; sizes {} mm; {} s per record after {} shaft periods; {} Hz; noise {} m/s² RMS; slip {} %",
        sp.rpm_from,
        sp.rpm_to,
        sp.rpm_step,
        sp.sizes_m
            .iter()
            .map(|&v| millimetres(v))
            .collect::<Vec<_>>()
            .join(", "),
        sp.record_seconds,
        sp.transient_periods,
        sp.rate_hz,
        sp.noise_rms,
        sp.slip_rms * 100.0
    );
    for b in &f.bearings {
        let (lo, hi) = speed_range(b);
        let count = |c: SignatureClass| b.signatures.iter().filter(|s| s.class == c).count();
        // How often the analysis itself named the injected class.
        let named = b
            .signatures
            .iter()
            .filter(|s| s.verdict == s.class.fault_class().id())
            .count();
        let _ = writeln!(
            s,
            "bearing   {} — {}: {} signatures, {}–{} r/min (healthy {}, outer {}, inner {}, ball {}); the verdict names the injected class in {} of them",
            b.name,
            b.designation,
            b.signatures.len(),
            lo,
            hi,
            count(SignatureClass::Healthy),
            count(SignatureClass::Outer),
            count(SignatureClass::Inner),
            count(SignatureClass::Ball),
            named
        );
    }
    s
}

fn run_show(args: &ShowArgs) -> Result<ExitCode> {
    let lib = load(&args.library)?;
    let f = lib.file();
    let chosen: Vec<_> = match &args.bearing {
        Some(name) => vec![lib.bearing(name).ok_or_else(|| {
            usage(format!(
                "the library has no bearing {name:?}; it has {}",
                lib.bearing_names().join(", ")
            ))
        })?],
        None => f.bearings.iter().collect(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&chosen)?);
        return Ok(ExitCode::SUCCESS);
    }
    for b in chosen {
        let mut speeds: Vec<f64> = b.signatures.iter().map(|s| s.rpm).collect();
        speeds.sort_by(f64::total_cmp);
        speeds.dedup();
        if speeds.is_empty() {
            continue;
        }
        let want = args.rpm.unwrap_or(speeds[speeds.len() / 2]);
        let rpm = speeds
            .iter()
            .copied()
            .min_by(|a, b| (a - want).abs().total_cmp(&(b - want).abs()))
            .expect("not empty");
        let mut cols: Vec<_> = b.signatures.iter().filter(|s| s.rpm == rpm).collect();
        cols.sort_by(|a, b| {
            a.class
                .cmp(&b.class)
                .then(a.size_m.unwrap_or(0.0).total_cmp(&b.size_m.unwrap_or(0.0)))
        });
        let mut s = String::new();
        let o = b.orders;
        let _ = writeln!(
            s,
            "{} — {} at {rpm} r/min; orders FTF {:.3}x BSF {:.3}x BPFO {:.3}x BPFI {:.3}x",
            b.name, b.designation, o[0], o[1], o[2], o[3]
        );
        let _ = write!(s, "  {:<12}", "line");
        for c in &cols {
            let head = match c.size_m {
                Some(m) => format!("{} {:.1}mm", c.class.sim_kind(), m * 1e3),
                None => "healthy".into(),
            };
            let _ = write!(s, " {head:>12}");
        }
        let _ = writeln!(s);
        for (i, label) in lib.file().slots.iter().enumerate().take(SLOTS) {
            let _ = write!(s, "  {label:<12}");
            for c in &cols {
                let v = c.vector()[i];
                let cell = if v >= 0.5 {
                    format!("{v:.2}*")
                } else {
                    format!("{v:.2} ")
                };
                let _ = write!(s, " {cell:>12}");
            }
            let _ = writeln!(s);
        }
        let _ = write!(s, "  {:<12}", "verdict");
        for c in &cols {
            let _ = write!(s, " {:>12}", c.verdict);
        }
        let _ = writeln!(s);
        let _ = write!(s, "  {:<12}", "kurtosis");
        for c in &cols {
            let _ = write!(s, " {:>12.1}", c.kurtosis);
        }
        let _ = writeln!(s);
        print!("{s}");
    }
    Ok(ExitCode::SUCCESS)
}
