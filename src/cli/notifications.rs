//! `rotorwatch notifications`: the state of each notification sink, and resuming one that
//! HTTP 410 Gone paused — through a running daemon's API, or in the alarm database
//! directly (the daemon sees the change within a second).

use super::UsageError;
use crate::alarms::notify::{ALERTMANAGER, now_ms};
use crate::alarms::store::Store;
use crate::config::API_TOKEN_ENV;
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `rotorwatch notifications`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:\n  \
rotorwatch notifications list --url http://127.0.0.1:8080\n  \
ROTORWATCH_API_TOKEN=... rotorwatch notifications resume hook --url http://127.0.0.1:8080\n  \
rotorwatch notifications resume hook --config /etc/rotorwatch/rotorwatch.toml\n\n\
A sink is paused when its receiver answers 410 Gone: its notifications wait in the outbox \
and new ones queue behind them until it is resumed. Through --url the resume needs a token \
with the ack right (--token or ROTORWATCH_API_TOKEN).")]
pub struct NotificationsArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: Action,
}

/// What `rotorwatch notifications` does.
#[derive(Debug, clap::Subcommand)]
pub enum Action {
    /// Show each sink: delivering or paused, and its pending notifications.
    List(Target),
    /// Resume a paused sink: its pending notifications go out again, oldest first.
    Resume {
        /// The sink: a webhook's name, or `alertmanager`.
        sink: String,
        /// Where the sink lives.
        #[command(flatten)]
        target: Target,
    },
}

/// A running daemon or its configuration file.
#[derive(Debug, clap::Args)]
pub struct Target {
    /// The daemon's base URL, e.g. http://127.0.0.1:8080.
    #[arg(long, value_name = "URL", conflicts_with = "config")]
    pub url: Option<String>,
    /// The daemon's configuration: its alarm database is changed directly.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The bearer token (default: the environment variable ROTORWATCH_API_TOKEN).
    #[arg(long, value_name = "TOKEN", requires = "url")]
    pub token: Option<String>,
}

fn usage(message: impl Into<String>) -> anyhow::Error {
    UsageError {
        message: message.into(),
    }
    .into()
}

/// Runs `rotorwatch notifications`.
///
/// # Errors
/// A bad configuration or an unknown sink (2); a daemon or database that cannot be
/// reached (1).
pub fn run(a: &NotificationsArgs) -> Result<ExitCode> {
    match &a.action {
        Action::List(t) => match (&t.url, &t.config) {
            (Some(url), _) => {
                let (status, body) = http(url, "GET", "/api/v1/notifications", None)?;
                if status != 200 {
                    anyhow::bail!("{url} answered {status}: {body}");
                }
                let v: serde_json::Value =
                    serde_json::from_str(&body).context("the daemon's answer is not JSON")?;
                for s in v["sinks"].as_array().into_iter().flatten() {
                    println!(
                        "{}\t{}\tpending {}{}",
                        s["name"].as_str().unwrap_or("?"),
                        s["state"].as_str().unwrap_or("?"),
                        s["pending"],
                        s["reason"]
                            .as_str()
                            .map_or(String::new(), |r| format!("\t{r}"))
                    );
                }
                Ok(ExitCode::SUCCESS)
            }
            (None, Some(cfg)) => {
                let (store, sinks) = open(cfg)?;
                for name in sinks {
                    let st = store.sink(&name)?;
                    let paused = st.as_ref().is_some_and(|s| s.paused_ms.is_some());
                    println!(
                        "{name}\t{}\tpending {}{}",
                        if paused { "paused" } else { "delivering" },
                        store.pending_of(&name)?,
                        st.and_then(|s| s.reason)
                            .map_or(String::new(), |r| format!("\t{r}"))
                    );
                }
                Ok(ExitCode::SUCCESS)
            }
            (None, None) => Err(usage("give --url URL or --config FILE")),
        },
        Action::Resume { sink, target } => match (&target.url, &target.config) {
            (Some(url), _) => {
                let token = target
                    .token
                    .clone()
                    .or_else(|| std::env::var(API_TOKEN_ENV).ok())
                    .ok_or_else(|| {
                        usage(format!(
                            "resuming through the API needs a token with the ack right: --token or {API_TOKEN_ENV}"
                        ))
                    })?;
                let path = format!("/api/v1/notifications/{sink}/resume");
                let (status, body) = http(url, "POST", &path, Some(&token))?;
                match status {
                    200 => {
                        println!("{sink}: {body}");
                        Ok(ExitCode::SUCCESS)
                    }
                    400..=499 => Err(usage(format!("{url} answered {status}: {body}"))),
                    _ => anyhow::bail!("{url} answered {status}: {body}"),
                }
            }
            (None, Some(cfg)) => {
                let (store, sinks) = open(cfg)?;
                if !sinks.contains(sink) {
                    return Err(usage(format!(
                        "no sink {sink:?} in {}; its sinks are: {}",
                        cfg.display(),
                        sinks.join(", ")
                    )));
                }
                if store.resume_sink(sink, now_ms())? {
                    println!("{sink}: resumed ({} pending)", store.pending_of(sink)?);
                } else {
                    println!("{sink}: was not paused");
                }
                Ok(ExitCode::SUCCESS)
            }
            (None, None) => Err(usage("give --url URL or --config FILE")),
        },
    }
}

/// The configuration's alarm database and its sinks.
fn open(cfg: &std::path::Path) -> Result<(Store, Vec<String>)> {
    let c = super::serve::load_config(cfg)?;
    let db = if c.alarms.database.is_absolute() {
        c.alarms.database.clone()
    } else {
        c.data_dir.join(&c.alarms.database)
    };
    if !db.exists() {
        return Err(usage(format!(
            "no alarm database at {} (the daemon of {} has not run yet?)",
            db.display(),
            cfg.display()
        )));
    }
    let sinks = c
        .alarms
        .webhooks
        .iter()
        .map(|w| w.name.clone())
        .chain(c.alarms.alertmanager.as_ref().map(|_| ALERTMANAGER.into()))
        .collect();
    Ok((Store::open(&db)?, sinks))
}

/// One request to the daemon: (status, body).
fn http(base: &str, method: &str, path: &str, token: Option<&str>) -> Result<(u16, String)> {
    if !(base.starts_with("http://") || base.starts_with("https://")) {
        return Err(usage(format!(
            "--url {base:?}: must be an http:// or https:// URL"
        )));
    }
    let url = format!("{}{path}", base.trim_end_matches('/'));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(async {
        let client = reqwest::Client::new();
        let mut req = match method {
            "POST" => client.post(&url),
            _ => client.get(&url),
        }
        .timeout(std::time::Duration::from_secs(10));
        if let Some(t) = token {
            req = req.bearer_auth(t);
        }
        let r = req
            .send()
            .await
            .map_err(|e| anyhow::anyhow!("{}: {}", base, e.without_url()))?;
        let status = r.status().as_u16();
        let body = r.text().await.unwrap_or_default();
        Ok((status, body))
    })
}
