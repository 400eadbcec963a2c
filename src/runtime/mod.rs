//! Wiring of the daemon: logs, the monitor (ingest, scheduler, analysis pool), metrics, the
//! HTTP server on a small tokio runtime, the demo publisher, signals and an orderly
//! shutdown.
//!
//! Shutdown on SIGINT or SIGTERM: the HTTP server stops accepting and finishes the
//! requests in flight; the demo publisher stops; the scheduler stops cutting windows; the
//! analysis threads finish the windows already queued; the ingest threads stop; every
//! thread is joined within the deadline, and the process exits 0.

pub mod demo;
pub mod replay;
pub mod signatures;

use crate::alarms::engine::{AlarmEngine, EngineSink, Outlets, labels};
use crate::alarms::notify::{ALERTMANAGER, AlertmanagerSink, Notifier, WebhookSink, secret_key};
use crate::alarms::store::{Retention, Store};
use crate::bearing::Catalogue;
use crate::config::ServeConfig;
use crate::http::AlarmApi;
use crate::http::{AppState, router};
use crate::ingest::stream::IngestStats;
use crate::metrics::Metrics;
use crate::monitor::{Channel, Latest, Monitor, ReportSink, StreamHandle};
use anyhow::{Context, Result};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tracing::{info, warn};

/// How the daemon logs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Human,
    /// One JSON object per line.
    Json,
}

/// Sets up tracing once: `RUST_LOG` filters (default `info`), on stderr; colours only
/// when stderr is a terminal (not in a journal or a file), or never with `NO_COLOR`.
pub fn init_logging(format: LogFormat) {
    use std::io::IsTerminal;
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let colour = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    let b = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(colour)
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Human => b.try_init(),
        LogFormat::Json => b.json().flatten_event(true).try_init(),
    };
}

/// What `serve` runs.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The configuration (validated).
    pub config: ServeConfig,
    /// Run the demo publisher too.
    pub demo: Option<demo::DemoOptions>,
    /// Longest wait for threads at shutdown.
    pub shutdown_deadline: Duration,
    /// The configuration file it was read from (for the hints in the log).
    pub config_path: Option<std::path::PathBuf>,
    /// Build the signature library's missing entries in the background at start.
    pub build_signatures: bool,
}

/// Where each channel report goes: the metrics, the alarm engine, and a log line per
/// verdict change.
struct ReportFanout {
    metrics: Arc<Metrics>,
    engine: std::sync::OnceLock<EngineSink>,
    last: Vec<std::sync::Mutex<Option<crate::diagnosis::FaultClass>>>,
    index: std::collections::HashMap<String, usize>,
}

impl ReportSink for ReportFanout {
    fn report(&self, c: &Channel, latest: &Arc<Latest>) {
        self.metrics.report(c, latest);
        if let Some(e) = self.engine.get() {
            e.report(c, latest);
        }
        let Some(&i) = self.index.get(&c.id) else {
            return;
        };
        let class = latest.report.verdict.class;
        let mut last = self.last[i].lock().unwrap_or_else(|p| p.into_inner());
        if *last != Some(class) {
            info!(
                channel = %c.id,
                machine = %c.machine,
                class = class.id(),
                summary = %latest.report.verdict.summary,
                "verdict"
            );
            *last = Some(class);
        }
    }
}

/// The counters of one stream that [`watch_streams`] logs when they move.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct StreamCounters {
    stale_events: u64,
    recoveries: u64,
    gaps: u64,
    rejected: u64,
    restarts: u64,
}

impl StreamCounters {
    fn of(st: &IngestStats) -> StreamCounters {
        StreamCounters {
            stale_events: st.stale_events.load(Ordering::Relaxed),
            recoveries: st.recoveries.load(Ordering::Relaxed),
            gaps: st.gaps.load(Ordering::Relaxed),
            rejected: st.rejected.iter().map(|a| a.load(Ordering::Relaxed)).sum(),
            restarts: st.restarts.load(Ordering::Relaxed),
        }
    }
}

/// Watches the streams' counters and logs what changed: stale, recovered, gaps, rejects.
fn watch_streams(streams: &[StreamHandle], seen: &mut Vec<StreamCounters>) {
    if seen.len() != streams.len() {
        *seen = vec![StreamCounters::default(); streams.len()];
    }
    for (s, last) in streams.iter().zip(seen.iter_mut()) {
        let st: &IngestStats = &s.stats;
        let now = StreamCounters::of(st);
        if now.stale_events > last.stale_events {
            warn!(stream = %s.name, "stream stale: no good frame within its stale time");
        }
        if now.recoveries > last.recoveries {
            info!(stream = %s.name, "stream recovered");
        }
        if now.gaps > last.gaps {
            warn!(stream = %s.name, gaps = now.gaps - last.gaps, missed_total = st.missed_frames.load(Ordering::Relaxed), "sequence gaps");
        }
        if now.rejected > last.rejected {
            let snap = st.snapshot(&s.name);
            warn!(stream = %s.name, rejected = now.rejected - last.rejected, by_reason = ?snap.rejected, "frames rejected (malformed, or from a second publisher)");
        }
        if now.restarts > last.restarts {
            info!(stream = %s.name, "publisher restarted");
        }
        *last = now;
    }
}

async fn shutdown_signal() -> &'static str {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = match signal(SignalKind::terminate()) {
        Ok(s) => s,
        Err(e) => {
            warn!("cannot listen for SIGTERM: {e}");
            let _ = tokio::signal::ctrl_c().await;
            return "SIGINT";
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => "SIGINT",
        _ = term.recv() => "SIGTERM",
    }
}

/// Opens the condition history of `cfg` (when `[history] enabled`), with its metrics.
///
/// # Errors
/// When the history database cannot be opened.
pub fn open_history(
    cfg: &ServeConfig,
    metrics: &Metrics,
) -> Result<(
    Option<crate::history::History>,
    Option<Arc<crate::history::live::HistorySink>>,
)> {
    use crate::history::{History, HistoryOptions, history_path, live};
    if !cfg.history.enabled {
        return Ok((None, None));
    }
    let path = history_path(cfg);
    let h = History::open(&path, HistoryOptions::from_config(&cfg.history))
        .context("opening the history database (set data_dir or [history] database)")?;
    let _ = metrics
        .registry
        .register(Box::new(live::HistoryMetrics::new(h.stats())));
    let sink = h.writer().map(|w| Arc::new(live::HistorySink::new(w)));
    info!(database = %path.display(), "history open");
    Ok((Some(h), sink))
}

/// Runs the daemon on `[http] bind` until SIGINT or SIGTERM.
///
/// # Errors
/// When a stream cannot be subscribed, the HTTP address cannot be bound, or the runtime
/// cannot start — each with what to do about it.
pub fn serve(opts: ServeOptions) -> Result<()> {
    let bind = opts.config.http.bind.clone();
    let listener = std::net::TcpListener::bind(&bind).with_context(|| {
        format!("cannot listen on {bind}; is another daemon running? Choose another address with --bind or [http] bind")
    })?;
    run(opts, listener, async {
        let which = shutdown_signal().await;
        info!(signal = which, "shutting down");
    })
}

/// Runs the daemon, serving HTTP on `listener`, until `shutdown` completes; then stops
/// in order (see the module's documentation).
///
/// # Errors
/// When a stream cannot be subscribed, the listener cannot be used, or the runtime
/// cannot start — each with what to do about it.
pub fn run(
    opts: ServeOptions,
    listener: std::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let cfg = &opts.config;
    let catalogue = Catalogue::builtin();
    let rules = cfg
        .alarms
        .rules()
        .context("the alarm rules are invalid (rotorwatch check-config names each problem)")?;
    let env = |name: &str, what: &str| {
        std::env::var(name).with_context(|| {
            format!("{what} names the environment variable {name}, which is not set")
        })
    };
    let tokens = cfg
        .resolve_tokens(&|k| std::env::var(k).ok(), true)
        .map_err(|p| anyhow::anyhow!(crate::config::ConfigError::Invalid(p).to_string()))?;
    let mut webhooks = Vec::new();
    for w in &cfg.alarms.webhooks {
        let secret = match (&w.secret, &w.secret_env) {
            (Some(v), _) => v.clone(),
            (None, Some(var)) => env(var, &format!("webhook {:?}", w.name))?,
            (None, None) => String::new(),
        };
        webhooks.push(WebhookSink {
            name: w.name.clone(),
            url: w.url.clone(),
            key: secret_key(&secret),
            timeout: Duration::from_millis(w.timeout_ms),
            max_age: Duration::from_secs(w.max_age_s),
            max_refusals: w.max_refusals,
        });
    }
    let alertmanager = cfg.alarms.alertmanager.as_ref().map(|a| AlertmanagerSink {
        url: a.url.clone(),
        resend: Duration::from_secs(a.resend_s),
        timeout: Duration::from_millis(a.timeout_ms),
        max_age: Duration::from_secs(a.max_age_s),
        max_refusals: a.max_refusals,
    });
    let db = if cfg.alarms.database.is_absolute() {
        cfg.alarms.database.clone()
    } else {
        cfg.data_dir.join(&cfg.alarms.database)
    };
    let open = || {
        Store::open(&db).context("opening the alarm database (set data_dir or [alarms] database)")
    };
    let (engine_store, notifier_store, api_store) = (open()?, open()?, open()?);
    info!(database = %db.display(), webhooks = webhooks.len(), alertmanager = alertmanager.is_some(), "alarm store open");

    let metrics = Arc::new(Metrics::new());
    let sink = Arc::new(ReportFanout {
        metrics: metrics.clone(),
        engine: std::sync::OnceLock::new(),
        last: cfg.channels.iter().map(|_| Default::default()).collect(),
        index: cfg
            .channels
            .iter()
            .enumerate()
            .map(|(i, c)| (c.id.clone(), i))
            .collect(),
    });
    let (history, history_sink) = open_history(cfg, &metrics)?;
    let tee = Arc::new(crate::history::live::Tee(
        sink.clone(),
        history_sink.clone(),
    ));
    let monitor = Monitor::start(cfg, &catalogue, tee).context("starting the monitor")?;
    if let Some(h) = &history_sink {
        h.attach(&monitor.streams, &monitor.channels);
    }
    let model = monitor.read_model();
    metrics.register_monitor(&model);
    metrics.register_alarms(&monitor.channels, &rules);
    metrics.register_sinks(
        &webhooks
            .iter()
            .map(|w| w.name.clone())
            .chain(
                alertmanager
                    .is_some()
                    .then(|| crate::alarms::notify::ALERTMANAGER.to_string()),
            )
            .collect::<Vec<_>>(),
    );
    signatures::ensure(
        cfg,
        &monitor.library,
        &metrics,
        opts.config_path.as_deref(),
        opts.build_signatures,
    );
    let wake = Arc::new(tokio::sync::Notify::new());
    let engine = {
        let m = metrics.clone();
        let h = history_sink.clone();
        AlarmEngine::start(
            engine_store,
            rules.clone(),
            monitor.channels.clone(),
            monitor.streams.iter().map(|s| s.stats.clone()).collect(),
            Outlets {
                sinks: webhooks.iter().map(|w| w.name.clone()).collect(),
                alertmanager_lease: alertmanager.as_ref().map(|a| a.resend.saturating_mul(4)),
                wake: wake.clone(),
                retention: Retention {
                    max_age: Duration::from_secs(cfg.alarms.retain_days.saturating_mul(86_400)),
                    transitions: cfg.alarms.retain_transitions,
                    notifications: cfg.alarms.retain_notifications,
                },
            },
            Arc::new(move |v, t| {
                m.on_alarm(v, t);
                if let Some(h) = &h {
                    h.on_alarm(v, t);
                }
            }),
        )
        .context("starting the alarm engine")?
    };
    let _ = sink.engine.set(engine.sink());
    drop(sink);
    info!(
        streams = monitor.streams.len(),
        channels = monitor.channels.len(),
        window = monitor.window,
        hop = monitor.hop,
        "monitor started"
    );
    let demo = match &opts.demo {
        Some(d) => Some(demo::start(d.clone()).context("starting the demo publisher")?),
        None => None,
    };
    let sink_names: Vec<String> = webhooks
        .iter()
        .map(|w| w.name.clone())
        .chain(alertmanager.as_ref().map(|_| ALERTMANAGER.to_string()))
        .collect();
    let notifier = {
        let m = metrics.clone();
        Notifier::new(
            notifier_store,
            webhooks,
            alertmanager,
            labels(&monitor.channels),
            Arc::new(move |sink, outcome| m.on_delivery(sink, outcome)),
        )
        .with_rule_kinds(
            rules
                .iter()
                .map(|r| (r.name.clone(), r.kind.name()))
                .collect(),
        )
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(cfg.http.threads)
        .max_blocking_threads(BLOCKING_THREADS)
        .thread_name("http")
        .on_thread_start(yield_to_analysis)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let address = listener
        .local_addr()
        .map_or_else(|_| cfg.http.bind.clone(), |a| a.to_string());
    let mut state = AppState::new(
        model.clone(),
        metrics.clone(),
        AlarmApi::new(&engine, api_store, tokens).with_sinks(sink_names),
    )
    .context("registering the HTTP metrics")?;
    state.request_timeout = Duration::from_millis(cfg.http.request_timeout_ms);
    if history.is_some() {
        state.extra_routes = crate::http::history::ROUTES.to_vec();
    }
    let state = Arc::new(state);
    let limits = crate::http::server::Limits {
        max_connections: cfg.http.max_connections,
        header_read_timeout: Duration::from_millis(cfg.http.header_read_timeout_ms),
    };
    let total = opts.shutdown_deadline;
    // When the shutdown began: every later step takes its share of the one deadline.
    let began = Arc::new(std::sync::OnceLock::<Instant>::new());
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let shutdown = {
        let began = began.clone();
        async move {
            shutdown.await;
            let _ = began.set(Instant::now());
            // The notifier stops with the listener, not after the last connection.
            let _ = stop_tx.send(true);
        }
    };
    let history_api = history.as_ref().map(|h| crate::http::history::HistoryApi {
        path: h.path().to_path_buf(),
        channels: Arc::new(cfg.channels.iter().map(|c| c.id.clone()).collect()),
    });
    let served: Result<()> = rt.block_on(async {
        let listener = listener
            .set_nonblocking(true)
            .and_then(|()| tokio::net::TcpListener::from_std(listener))
            .with_context(|| format!("cannot serve HTTP on {address}"))?;
        info!(address = %address, max_connections = limits.max_connections, "HTTP listening");
        let mut notifier = tokio::spawn(notifier.run(wake, stop_rx));
        let seen = Arc::new(std::sync::Mutex::new(Vec::new()));
        let watcher = {
            let (model, seen) = (model.clone(), seen.clone());
            tokio::spawn(async move {
                let mut tick = tokio::time::interval(Duration::from_millis(500));
                loop {
                    tick.tick().await;
                    watch_streams(
                        &model.streams,
                        &mut seen.lock().unwrap_or_else(|p| p.into_inner()),
                    );
                }
            })
        };
        let app = match history_api {
            Some(api) => router(state.clone()).merge(crate::http::history::router(api)),
            None => router(state.clone()),
        };
        crate::http::server::serve(
            listener,
            app,
            limits,
            state.connections.clone(),
            shutdown,
            total.mul_f64(HTTP_SHARE),
        )
        .await;
        watcher.abort();
        // What changed since the last tick is logged before the exit, not lost.
        watch_streams(
            &model.streams,
            &mut seen.lock().unwrap_or_else(|p| p.into_inner()),
        );
        let until = share_end(&began, total, NOTIFIER_SHARE);
        let left = until.saturating_duration_since(Instant::now());
        if tokio::time::timeout(left, &mut notifier).await.is_err() {
            notifier.abort();
            warn!("the notifier was still delivering at its share of the shutdown deadline: what it had not delivered stays in the outbox, sent at the next start");
        }
        Ok(())
    });
    drop(state);
    // The runtime (and the router's state) goes first, then the publisher, then the pool,
    // then the alarm engine once the pool's last reports are in; each within the deadline.
    let until = share_end(&began, total, RUNTIME_SHARE);
    rt.shutdown_timeout(until.saturating_duration_since(Instant::now()));
    if let Some(d) = demo {
        d.stop();
    }
    drop(model);
    let until = share_end(&began, total, MONITOR_SHARE);
    let summary = monitor.shutdown(until.saturating_duration_since(Instant::now()));
    let until = share_end(&began, total, 1.0);
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let stopper = std::thread::Builder::new()
        .name("engine-stop".into())
        .spawn(move || {
            engine.stop();
            let _ = done_tx.send(());
        });
    if stopper.is_ok()
        && done_rx
            .recv_timeout(until.saturating_duration_since(Instant::now()))
            .is_err()
    {
        warn!(
            "the alarm engine had not stopped by the shutdown deadline; its committed transitions are safe in the database"
        );
    }
    if let Some(h) = history {
        h.close();
    }
    info!(
        windows = summary.windows,
        abandoned = summary.abandoned,
        threads_left = summary.threads_left,
        "stopped"
    );
    for e in &summary.ingest_errors {
        warn!("ingest: {e}");
    }
    served
}

/// Threads the HTTP runtime may block in (SQLite reads, spectra): few, so that a burst
/// of requests queues instead of crowding the analysis threads.
const BLOCKING_THREADS: usize = 4;

/// Shares of the shutdown deadline, from the signal: the HTTP connections' grace ends
/// at 40 %, the notifier's at 50 %, the runtime's at 60 %, the analysis pool's at 90 %,
/// and the alarm engine has the rest.
const HTTP_SHARE: f64 = 0.4;
const NOTIFIER_SHARE: f64 = 0.5;
const RUNTIME_SHARE: f64 = 0.6;
const MONITOR_SHARE: f64 = 0.9;

/// When the share `share` of the deadline `total` ends, counted from the shutdown's start
/// (now, if it has not been marked).
fn share_end(began: &std::sync::OnceLock<Instant>, total: Duration, share: f64) -> Instant {
    *began.get_or_init(Instant::now) + total.mul_f64(share)
}

/// Lowers the priority of an HTTP thread below the analysis threads' (nice 10), so that a
/// flood of requests takes the cores the analysis leaves.
fn yield_to_analysis() {
    let _ = rustix::process::setpriority_process(None, 10);
}
