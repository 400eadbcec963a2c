//! `rotorwatch serve` and `rotorwatch check-config`.

use super::UsageError;
use crate::bearing::Catalogue;
use crate::config::{ConfigError, ServeConfig};
use crate::runtime::{self, LogFormat, ServeOptions, demo::DemoOptions};
use anyhow::Result;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// The demo's stream name unless `--demo-stream` gives another.
pub const DEFAULT_DEMO_STREAM: &str = "demo";

/// Arguments of `rotorwatch serve`.
#[derive(Debug, clap::Args)]
#[command(
    group(clap::ArgGroup::new("what").required(true).args(["config", "demo"])),
    after_help = "Examples:\n  rotorwatch serve --demo\n  rotorwatch serve --config /etc/rotorwatch/rotorwatch.toml --log-format json\n\n\
The daemon subscribes to every stream of the config (iceoryx2 services rotorwatch/<stream>), \
analyses every channel in sliding windows and serves, by default on http://127.0.0.1:8080:\n  \
/                          the spectrum viewer\n  \
/api/v1/channels           channels with their latest verdict\n  \
/api/v1/channels/{id}      the latest report\n  \
/api/v1/channels/{id}/spectrum?kind=raw|envelope\n  \
/metrics /healthz /readyz /api/v1/openapi.json\n\n\
--demo needs no config: an in-process publisher sends the simulated compressor rotor (the \
paper's rig at 600 r/min) through shared memory; channel demo-healthy stays healthy and \
channel demo-ball develops a ball defect after --fault-after seconds.\n\n\
SIGINT or SIGTERM stops it in order (HTTP, ingest, the windows in flight) and exits 0."
)]
pub struct ServeArgs {
    /// The configuration file (TOML; `rotorwatch check-config FILE` checks it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Run the embedded demo instead of a config.
    #[arg(long)]
    pub demo: bool,
    /// Listen on this address instead of the config's (e.g. 127.0.0.1:9090).
    #[arg(long, value_name = "ADDR")]
    pub bind: Option<String>,
    /// Keep the state (alarm database) here instead of the config's data_dir (the demo's
    /// default is ./rotorwatch-data).
    #[arg(long = "data-dir", value_name = "DIR")]
    pub data_dir: Option<PathBuf>,
    /// Show (and keep) the condition history in this SQLite file instead of the
    /// config's, e.g. the history.db a `rotorwatch replay` wrote.
    #[arg(long, value_name = "DB")]
    pub history: Option<PathBuf>,
    /// Demo: seconds before channel demo-ball's bearing has a ball defect.
    #[arg(
        long = "fault-after",
        default_value_t = 60.0,
        value_name = "S",
        requires = "demo"
    )]
    pub fault_after: f64,
    /// Demo: the stream name (default demo; the label `stream` of its metrics stays the
    /// same across restarts). A second demo on the same host needs a name of its own.
    #[arg(long = "demo-stream", value_name = "NAME", requires = "demo")]
    pub demo_stream: Option<String>,
    /// Do not build a missing or stale signature library at start: the match stays
    /// unavailable until `rotorwatch signatures build --config FILE` has built it.
    #[arg(long = "no-build-signatures")]
    pub no_build_signatures: bool,
    /// Log format on stderr; RUST_LOG filters (default info).
    #[arg(long = "log-format", value_enum, default_value_t = LogFormat::Human)]
    pub log_format: LogFormat,
    /// Longest wait for the threads at shutdown, seconds.
    #[arg(long = "shutdown-timeout", default_value_t = 10.0, value_name = "S")]
    pub shutdown_timeout: f64,
}

/// Arguments of `rotorwatch check-config`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Prints every problem with its key path (e.g. channels[2].bearing: ...) and exits 2, \
or prints a summary and exits 0. The daemon runs the same check before it starts anything."
)]
pub struct CheckConfigArgs {
    /// The configuration file.
    pub file: PathBuf,
    /// Print the configuration with every default filled in, as JSON.
    #[arg(long)]
    pub json: bool,
}

fn usage(message: impl Into<String>) -> anyhow::Error {
    UsageError {
        message: message.into(),
    }
    .into()
}

/// Reads and validates a config file; a file that is missing, unreadable, not UTF-8 or
/// not a valid configuration is a [`UsageError`] (exit 2: a restart cannot mend it).
///
/// # Errors
/// As above, naming the file and what is wrong.
pub fn load_config(path: &Path) -> Result<ServeConfig> {
    let bytes = std::fs::read(path).map_err(|e| {
        usage(format!(
            "cannot read the config file {}: {e}",
            path.display()
        ))
    })?;
    let text = String::from_utf8(bytes).map_err(|e| {
        usage(format!(
            "the config file {} is not UTF-8 text (invalid byte at offset {})",
            path.display(),
            e.utf8_error().valid_up_to()
        ))
    })?;
    ServeConfig::from_toml(&text, &Catalogue::builtin()).map_err(|e| match e {
        ConfigError::Parse(m) => usage(format!("{}: {m}", path.display())),
        ConfigError::Invalid(_) => usage(format!("{}: {e}", path.display())),
    })
}

/// Runs `rotorwatch check-config`.
///
/// # Errors
/// As [`load_config`].
pub fn check(a: &CheckConfigArgs) -> Result<ExitCode> {
    let cfg = load_config(&a.file)?;
    // A variable this shell does not see may be set for the service; a short one is wrong
    // anywhere.
    if let Err(p) = cfg.resolve_tokens(&|k| std::env::var(k).ok(), false) {
        return Err(usage(format!(
            "{}: {}",
            a.file.display(),
            ConfigError::Invalid(p)
        )));
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&cfg)?);
    } else {
        println!(
            "{}: ok — {} stream(s), {} channel(s), window {} samples, hop {}, HTTP on {}",
            a.file.display(),
            cfg.streams.len(),
            cfg.channels.len(),
            cfg.analysis.window,
            cfg.analysis.hop(),
            cfg.http.bind
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `rotorwatch serve`.
///
/// # Errors
/// A [`UsageError`] for a bad config or flag; a start-up failure with its context.
pub fn run(a: &ServeArgs) -> Result<ExitCode> {
    if !(a.shutdown_timeout.is_finite() && a.shutdown_timeout > 0.0) {
        return Err(usage(
            "--shutdown-timeout must be a positive number of seconds",
        ));
    }
    if !(a.fault_after.is_finite() && a.fault_after >= 0.0) {
        return Err(usage("--fault-after must be a number of seconds ≥ 0"));
    }
    let (mut config, demo) = if a.demo {
        let stream = a
            .demo_stream
            .clone()
            .unwrap_or_else(|| DEFAULT_DEMO_STREAM.to_string());
        let cfg = crate::runtime::demo::config(&stream);
        let demo = DemoOptions {
            stream,
            rpm: 600.0,
            fault_after: Duration::from_secs_f64(a.fault_after),
        };
        (cfg, Some(demo))
    } else {
        let path = a
            .config
            .as_ref()
            .ok_or_else(|| usage("give --config FILE or --demo"))?;
        (load_config(path)?, None)
    };
    if let Some(b) = &a.bind {
        config.http.bind = b.clone();
    }
    if let Some(d) = &a.data_dir {
        config.data_dir = d.clone();
    }
    if let Some(h) = &a.history {
        config.history.enabled = true;
        config.history.database = std::path::absolute(h).unwrap_or_else(|_| h.clone());
    }
    let mut problems = config.validate(&Catalogue::builtin());
    if let Err(p) = config.resolve_tokens(&|k| std::env::var(k).ok(), true) {
        problems.extend(p);
    }
    for (i, w) in config.alarms.webhooks.iter().enumerate() {
        if let (None, Some(var)) = (&w.secret, &w.secret_env)
            && std::env::var_os(var).is_none()
        {
            problems.push(crate::config::Problem {
                path: format!("alarms.webhooks[{i}].secret_env"),
                message: format!("the environment variable {var} is not set"),
            });
        }
    }
    if !problems.is_empty() {
        return Err(usage(ConfigError::Invalid(problems).to_string()));
    }
    runtime::init_logging(a.log_format);
    runtime::serve(ServeOptions {
        config,
        demo,
        shutdown_deadline: Duration::from_secs_f64(a.shutdown_timeout),
        config_path: if a.demo { None } else { a.config.clone() },
        build_signatures: !a.no_build_signatures,
    })?;
    Ok(ExitCode::SUCCESS)
}
