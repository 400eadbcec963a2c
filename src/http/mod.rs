//! The HTTP API (axum): health and readiness, channels and their latest reports, spectra
//! with defect-frequency markers, waveforms, the OpenAPI document, and `/metrics`.
//!
//! The built-in viewer (`/`, `index.html`) draws its charts with uPlot (MIT, by Leon
//! Sorokin, vendored under `vendor/` with its licence and embedded in the binary): about
//! 50 KB, no dependencies, canvas-drawn and fast with 65,536-point series, and the library
//! of Grafana's time-series panels. A hand-written canvas engine would need its own axes,
//! ticks, zoom and cursor code; the heavier libraries are several times its size.
//!
//! Every error is JSON, `{"error": {"code": "...", "message": "..."}}`, with the status
//! that fits: 404 for an unknown channel or path, 400 for a bad query parameter, 404
//! `no_data` for a channel that has no analysed window yet.

pub mod history;
pub mod palette;

use crate::alarms::engine::{AlarmShared, Request};
use crate::alarms::notify::{now_ms, parse_rfc3339, redact_urls};
use crate::alarms::rules::Level;
use crate::alarms::store::{HistoryFilter, Store};
use crate::bearing::Family;
use crate::dsp::FftEngine;
use crate::metrics::Metrics;
use crate::monitor::report::family_id;
use crate::monitor::{Channel, ReadModel};
use axum::body::Bytes;
use axum::extract::DefaultBodyLimit;
use axum::extract::rejection::BytesRejection;
use axum::extract::{Path, Query, State};
use axum::http::HeaderMap;
use axum::http::{StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::routing::post;
use axum::{Json, Router};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;

pub mod server;

/// The transform engine of the raw spectra formed on request (its plans are kept between
/// requests; requests take turns, a millisecond each).
static RAW_FFT: std::sync::LazyLock<std::sync::Mutex<FftEngine>> =
    std::sync::LazyLock::new(|| std::sync::Mutex::new(FftEngine::new()));

/// What the handlers share.
#[derive(Debug)]
pub struct AppState {
    /// The monitor's latest state.
    pub monitor: ReadModel,
    /// The metrics registry.
    pub metrics: Arc<Metrics>,
    /// The alarm side.
    pub alarms: AlarmApi,
    /// Requests by matched route.
    pub http: HttpMetrics,
    /// Longest time to answer a request.
    pub request_timeout: std::time::Duration,
    /// The connection loop's counters.
    pub connections: Arc<server::ConnectionStats>,
    /// The serialised channel list and when it was made: a burst of polls serialises it
    /// once per [`CHANNELS_MAX_AGE`], not once per request.
    channels_cache: std::sync::Mutex<Option<(std::time::Instant, Bytes)>>,
    /// Routes served beside [`ROUTES`] by routers merged in (the history's), as
    /// (method, path); listed by `GET /api/v1/routes`.
    pub extra_routes: Vec<(&'static str, &'static str)>,
}

/// Longest a served channel list lags the live state.
pub const CHANNELS_MAX_AGE: std::time::Duration = std::time::Duration::from_millis(200);

/// The address a request came from, set by the connection loop.
#[derive(Debug, Clone, Copy)]
pub struct Peer(pub std::net::SocketAddr);

impl AppState {
    /// The state of a router over `monitor`, registering the request metrics in
    /// `metrics`' registry.
    ///
    /// # Errors
    /// When the registry holds the request metrics already (one state per registry).
    pub fn new(
        monitor: ReadModel,
        metrics: Arc<Metrics>,
        alarms: AlarmApi,
    ) -> prometheus::Result<AppState> {
        Ok(AppState {
            http: HttpMetrics::register(&metrics.registry)?,
            request_timeout: std::time::Duration::from_secs(10),
            connections: Arc::default(),
            channels_cache: std::sync::Mutex::new(None),
            extra_routes: Vec::new(),
            monitor,
            metrics,
            alarms,
        })
    }
}

impl AlarmApi {
    /// The alarm endpoints' view of `engine`, reading the history through `store` (a
    /// connection of their own), with bearer `tokens` as (who, token, rights).
    pub fn new(
        engine: &crate::alarms::engine::AlarmEngine,
        store: Store,
        tokens: Vec<(String, String, Vec<String>)>,
    ) -> AlarmApi {
        AlarmApi {
            requests: engine.sender(),
            shared: engine.shared.clone(),
            store: std::sync::Mutex::new(store),
            reads_need_token: tokens.iter().any(|(_, _, r)| r.iter().any(|r| r == "read")),
            tokens,
            guard: AuthGuard::default(),
            sinks: Vec::new(),
        }
    }

    /// The same, with the configured notification sinks named (webhook names, and
    /// `alertmanager`), so that their states are shown and they can be resumed.
    pub fn with_sinks(mut self, sinks: Vec<String>) -> AlarmApi {
        self.sinks = sinks;
        self
    }
}

/// Requests counted and timed by matched route (the route's pattern, never the path
/// asked for, so that the labels stay bounded).
#[derive(Debug, Clone)]
pub struct HttpMetrics {
    requests: prometheus::IntCounterVec,
    seconds: prometheus::HistogramVec,
    auth_failures: prometheus::IntCounterVec,
}

impl HttpMetrics {
    /// The request metrics, registered in `registry`.
    ///
    /// # Errors
    /// When `registry` holds them already.
    pub fn register(registry: &prometheus::Registry) -> prometheus::Result<HttpMetrics> {
        let requests = prometheus::IntCounterVec::new(
            prometheus::Opts::new(
                "rotorwatch_http_requests_total",
                "HTTP requests answered, by matched route, method and status.",
            ),
            &["route", "method", "status"],
        )?;
        let seconds = prometheus::HistogramVec::new(
            prometheus::HistogramOpts::new(
                "rotorwatch_http_request_duration_seconds",
                "Time to answer an HTTP request (to its headers), by matched route.",
            )
            .buckets(vec![0.001, 0.005, 0.025, 0.1, 0.5, 2.5, 10.0]),
            &["route"],
        )?;
        let auth_failures = prometheus::IntCounterVec::new(
            prometheus::Opts::new(
                "rotorwatch_http_auth_failures_total",
                "Requests refused for their credentials, by reason (missing, malformed, unknown_token, forbidden, rate_limited).",
            ),
            &["reason"],
        )?;
        registry.register(Box::new(requests.clone()))?;
        registry.register(Box::new(seconds.clone()))?;
        registry.register(Box::new(auth_failures.clone()))?;
        Ok(HttpMetrics {
            requests,
            seconds,
            auth_failures,
        })
    }
}

/// Counts and times a request under its matched route (`unmatched` for the fallback).
async fn track(
    State(s): State<Shared>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let route = req
        .extensions()
        .get::<axum::extract::MatchedPath>()
        .map_or("unmatched", |m| m.as_str())
        .to_owned();
    let method = req.method().as_str().to_owned();
    let t0 = std::time::Instant::now();
    let response = next.run(req).await;
    s.http
        .seconds
        .with_label_values(&[route.as_str()])
        .observe(t0.elapsed().as_secs_f64());
    s.http
        .requests
        .with_label_values(&[route.as_str(), method.as_str(), response.status().as_str()])
        .inc();
    response
}

/// What the alarm endpoints need.
pub struct AlarmApi {
    /// Requests to the engine.
    pub requests: std::sync::mpsc::SyncSender<Request>,
    /// The engine's shared state.
    pub shared: Arc<AlarmShared>,
    /// A connection of the API's own.
    pub store: std::sync::Mutex<Store>,
    /// Bearer tokens: (who, token, rights).
    pub tokens: Vec<(String, String, Vec<String>)>,
    /// The configured notification sinks (webhook names, and `alertmanager`).
    pub sinks: Vec<String>,
    /// Some token has the `read` right: then every read but the probes needs one.
    pub reads_need_token: bool,
    /// Failed authentications by peer.
    pub guard: AuthGuard,
}

/// Failed authentications by peer address: a peer that fails [`AUTH_MAX_FAILURES`] times
/// within [`AUTH_WINDOW`] is answered 429 without its token being looked at until the
/// window ends, so that guessing is slow; and the log gets a line at the first failure and
/// at each doubling, not one per attempt.
#[derive(Debug, Default)]
pub struct AuthGuard {
    peers: std::sync::Mutex<HashMap<Option<std::net::IpAddr>, (std::time::Instant, u32)>>,
}

/// Failures of one peer that make it wait.
pub const AUTH_MAX_FAILURES: u32 = 10;
/// The window the failures are counted over.
pub const AUTH_WINDOW: std::time::Duration = std::time::Duration::from_secs(60);
/// Peers remembered at most (the oldest windows are forgotten first).
const AUTH_PEERS: usize = 4096;

impl AuthGuard {
    /// How long `peer` must still wait, when it has failed too often.
    fn waiting(&self, peer: Option<std::net::IpAddr>) -> Option<std::time::Duration> {
        let peers = self.peers.lock().unwrap_or_else(|p| p.into_inner());
        let (since, n) = peers.get(&peer)?;
        let left = AUTH_WINDOW.checked_sub(since.elapsed())?;
        (*n >= AUTH_MAX_FAILURES).then_some(left)
    }

    /// Counts a failure of `peer`; returns its failures in the window.
    fn failed(&self, peer: Option<std::net::IpAddr>) -> u32 {
        let mut peers = self.peers.lock().unwrap_or_else(|p| p.into_inner());
        if peers.len() >= AUTH_PEERS && !peers.contains_key(&peer) {
            peers.retain(|_, (since, _)| since.elapsed() < AUTH_WINDOW);
            if peers.len() >= AUTH_PEERS
                && let Some(oldest) = peers.iter().min_by_key(|(_, (t, _))| *t).map(|(k, _)| *k)
            {
                peers.remove(&oldest);
            }
        }
        let e = peers.entry(peer).or_insert((std::time::Instant::now(), 0));
        if e.0.elapsed() >= AUTH_WINDOW {
            *e = (std::time::Instant::now(), 0);
        }
        e.1 = e.1.saturating_add(1);
        e.1
    }
}

impl std::fmt::Debug for AlarmApi {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AlarmApi")
            .field("tokens", &self.tokens.len())
            .finish_non_exhaustive()
    }
}

/// Largest request body accepted, bytes.
pub const MAX_BODY: usize = 16 * 1024;

/// A JSON error with its status.
#[derive(Debug)]
pub struct ApiError {
    status: StatusCode,
    code: &'static str,
    message: String,
}

impl ApiError {
    /// An error of `status` with a machine `code` and a human `message`.
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        ApiError {
            status,
            code,
            message: message.into(),
        }
    }

    fn unknown_channel(id: &str) -> Self {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "unknown_channel",
            format!("no channel {id:?}; GET /api/v1/channels lists them"),
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (
            self.status,
            Json(json!({"error": {"code": self.code, "message": self.message}})),
        )
            .into_response()
    }
}

type Shared = Arc<AppState>;

/// Declares the served routes once: [`ROUTES`] lists them and [`router`] is built from
/// the same list, so that the OpenAPI document can be checked against what is served.
macro_rules! served {
    ($($method:ident $path:literal => $handler:ident),* $(,)?) => {
        /// Every route the router serves, as (method, path), the method in lower case as
        /// the OpenAPI document keys it. `src/http/openapi.json` describes each.
        pub const ROUTES: &[(&str, &str)] = &[$((stringify!($method), $path)),*];

        fn with_routes(r: Router<Shared>) -> Router<Shared> {
            r$(.route($path, $method($handler)))*
        }
    };
}

served! {
    get "/" => index,
    get "/vendor/uPlot.iife.min.js" => uplot_js,
    get "/vendor/uPlot.min.css" => uplot_css,
    get "/vendor/uPlot.LICENSE" => uplot_licence,
    get "/healthz" => healthz,
    get "/readyz" => readyz,
    get "/metrics" => metrics,
    get "/api/v1/channels" => channels,
    get "/api/v1/channels/{id}" => channel,
    get "/api/v1/channels/{id}/spectrum" => spectrum,
    get "/api/v1/streams" => streams,
    get "/api/v1/openapi.json" => openapi,
    get "/api/v1/alarms" => alarms,
    get "/api/v1/alarms/history" => history,
    post "/api/v1/alarms/{id}/ack" => ack,
    post "/api/v1/channels/{id}/baseline/reset" => baseline_reset,
    get "/api/v1/notifications" => notifications,
    post "/api/v1/notifications/{sink}/resume" => resume_sink,
    get "/api/v1/channels/{id}/waveform" => waveform,
    get "/api/v1/routes" => routes,
}

/// `GET /api/v1/routes`: the paths this daemon serves (the history's too, when it keeps
/// one), so that a client such as the viewer learns its features from the routes
/// themselves rather than from a document that could be incomplete.
async fn routes(State(s): State<Shared>) -> Json<Value> {
    let mut paths: Vec<&str> = ROUTES.iter().map(|(_, p)| *p).collect();
    paths.extend(s.extra_routes.iter().map(|(_, p)| *p));
    paths.dedup();
    Json(json!({ "routes": paths }))
}

/// The router with every route of [`ROUTES`].
pub fn router(state: Shared) -> Router {
    with_routes(Router::new())
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .fallback(not_found)
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            read_guard,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            limit_time,
        ))
        .layer(axum::middleware::from_fn_with_state(state.clone(), track))
        .with_state(state)
}

/// Answers 503 `timeout` to a request not answered within the configured time.
async fn limit_time(
    State(s): State<Shared>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    match tokio::time::timeout(s.request_timeout, next.run(req)).await {
        Ok(r) => r,
        Err(_) => ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "timeout",
            format!(
                "no answer within {} ms; ask for less (a smaller limit) or try again",
                s.request_timeout.as_millis()
            ),
        )
        .into_response(),
    }
}

/// With a token that has the `read` right configured, every read but the probes
/// (`/healthz`, `/readyz`) and the viewer's page needs a token with that right.
async fn read_guard(
    State(s): State<Shared>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let read = matches!(
        *req.method(),
        axum::http::Method::GET | axum::http::Method::HEAD
    );
    if s.alarms.reads_need_token
        && read
        && !matches!(req.uri().path(), "/healthz" | "/readyz" | "/")
    {
        let peer = req.extensions().get::<Peer>().map(|p| p.0.ip());
        if let Err(r) = authorize(&s, req.headers(), peer, "read") {
            return r;
        }
    }
    next.run(req).await
}

async fn not_found(uri: axum::http::Uri) -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "not_found",
        format!(
            "no route {}; GET /api/v1/openapi.json lists them",
            uri.path()
        ),
    )
}

/// The viewer's page with the palette filled in.
static INDEX: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| {
    include_str!("index.html").replace("/*PALETTE*/null", &palette::json())
});

async fn index() -> Html<&'static str> {
    Html(INDEX.as_str())
}

async fn uplot_js() -> Response {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        include_str!("vendor/uPlot.iife.min.js"),
    )
        .into_response()
}

async fn uplot_licence() -> &'static str {
    include_str!("vendor/uPlot.LICENSE")
}

async fn uplot_css() -> Response {
    (
        [(header::CONTENT_TYPE, "text/css; charset=utf-8")],
        include_str!("vendor/uPlot.min.css"),
    )
        .into_response()
}

async fn healthz(State(s): State<Shared>) -> Json<Value> {
    Json(json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "channels": s.monitor.channels.len(),
        "streams": s.monitor.streams.len(),
    }))
}

async fn readyz(State(s): State<Shared>) -> Response {
    let waiting: Vec<&str> = s
        .monitor
        .streams
        .iter()
        .filter(|st| st.stats.frames.load(Ordering::Relaxed) == 0)
        .map(|st| st.name.as_str())
        .collect();
    if waiting.is_empty() {
        Json(json!({"status": "ready"})).into_response()
    } else {
        (
            StatusCode::SERVICE_UNAVAILABLE,
            Json(json!({
                "status": "waiting",
                "message": format!("no frame yet from stream(s): {}", waiting.join(", ")),
                "waiting_for": waiting,
            })),
        )
            .into_response()
    }
}

async fn metrics(State(s): State<Shared>) -> Response {
    s.metrics.refresh(&s.monitor);
    let sinks = s.alarms.sinks.clone();
    let m = s.metrics.clone();
    let depth = with_store(&s, move |st| {
        let paused: Vec<(&str, bool)> = sinks
            .iter()
            .map(|n| (n.as_str(), st.sink_paused(n).unwrap_or(false)))
            .collect();
        m.set_sinks_paused(&paused);
        m.set_database_bytes(st.disk_bytes());
        st.outbox_depth()
    })
    .await;
    if let Ok((pending, dead, oldest)) = depth {
        let age = oldest.map_or(0.0, |t| (now_ms() - t).max(0) as f64 / 1e3);
        s.metrics.set_outbox(
            pending,
            dead,
            age,
            s.alarms.shared.dropped.load(Ordering::Relaxed),
        );
    }
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        s.metrics.encode(),
    )
        .into_response()
}

fn stream_status(s: &AppState, c: &Channel) -> Value {
    let st = &s.monitor.streams[c.stream_index].stats;
    json!({
        "name": c.stream,
        "stale": st.stale.load(Ordering::Relaxed),
        "frames": st.frames.load(Ordering::Relaxed),
    })
}

fn summary(s: &AppState, c: &Channel) -> Value {
    let latest = c.latest();
    let r = latest.as_ref().map(|l| &l.report);
    json!({
        "id": c.id,
        "machine": c.machine,
        "site": c.place[0],
        "point": c.place[1],
        "direction": c.place[2],
        "unit": c.unit,
        "bearing": c.bearing_name,
        "stream": stream_status(s, c),
        "index": c.index,
        "windows": c.windows.load(Ordering::Relaxed),
        "verdict": r.map(|r| json!({
            "class": r.verdict.class,
            "strength": r.verdict.strength,
            "summary": r.verdict.summary,
            "reason": r.verdict.reason,
        })),
        "shaft_rpm": r.map(|r| r.shaft_rpm),
        "velocity_rms_mm_s": r.map(|r| r.stats.velocity_rms_mm_s),
        "time_unix_ms": r.map(|r| r.time_unix_ms),
    })
}

async fn channels(State(s): State<Shared>) -> Response {
    let mut cache = s.channels_cache.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((made, body)) = cache.as_ref()
        && made.elapsed() < CHANNELS_MAX_AGE
    {
        return json_bytes(body.clone());
    }
    let list: Vec<Value> = s.monitor.channels.iter().map(|c| summary(&s, c)).collect();
    let body = Bytes::from(json!({ "channels": list }).to_string());
    *cache = Some((std::time::Instant::now(), body.clone()));
    json_bytes(body)
}

async fn channel(State(s): State<Shared>, Path(id): Path<String>) -> Result<Json<Value>, ApiError> {
    let c = s
        .monitor
        .channel(&id)
        .ok_or_else(|| ApiError::unknown_channel(&id))?;
    let latest = c.latest();
    Ok(Json(json!({
        "id": c.id,
        "machine": c.machine,
        "site": c.place[0],
        "point": c.place[1],
        "direction": c.place[2],
        "unit": c.unit,
        "bearing": c.bearing_name,
        "stream": stream_status(&s, c),
        "index": c.index,
        "windows": c.windows.load(Ordering::Relaxed),
        "report": latest.as_ref().map(|l| &l.report),
    })))
}

/// Markers of every defect family's harmonics (and the shaft's) at the report's speed,
/// up to `max_hz`.
fn markers(f: &crate::bearing::DefectFrequencies, harmonics: u32, max_hz: f64) -> Vec<Value> {
    let mut out = Vec::new();
    for h in 1..=harmonics {
        let hz = f64::from(h) * f.shaft_hz;
        if hz <= max_hz {
            out.push(json!({"label": format!("{h}x"), "family": "shaft", "harmonic": h, "hz": hz}));
        }
    }
    for fam in Family::ALL {
        for h in 1..=harmonics {
            let hz = f64::from(h) * f.of(fam);
            if hz > max_hz {
                break;
            }
            let label = if h == 1 {
                fam.label().to_string()
            } else {
                format!("{h}x{}", fam.label())
            };
            out.push(json!({"label": label, "family": family_id(fam), "harmonic": h, "hz": hz}));
        }
    }
    out
}

async fn spectrum(
    State(s): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Json<Value>, ApiError> {
    let c = s
        .monitor
        .channel(&id)
        .ok_or_else(|| ApiError::unknown_channel(&id))?;
    if let Some(k) = q.keys().find(|k| {
        !matches!(
            k.as_str(),
            "kind" | "harmonics" | "from_hz" | "to_hz" | "points"
        )
    }) {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "bad_parameter",
            format!(
                "unknown query parameter {k:?}; use kind=raw|envelope, harmonics=1..20, from_hz, to_hz and points=16..{MAX_POINTS}"
            ),
        ));
    }
    let range = Range::parse(&q)?;
    let kind = q.get("kind").map_or("raw", |k| k.as_str());
    if !matches!(kind, "raw" | "envelope") {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "bad_parameter",
            format!("kind={kind:?}; use kind=raw or kind=envelope"),
        ));
    }
    let harmonics = match q.get("harmonics") {
        None => 5,
        Some(v) => match v.parse::<u32>() {
            Ok(h) if (1..=20).contains(&h) => h,
            _ => {
                return Err(ApiError::new(
                    StatusCode::BAD_REQUEST,
                    "bad_parameter",
                    format!("harmonics={v:?}; use a whole number from 1 to 20"),
                ));
            }
        },
    };
    let latest = c.latest().ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "no_data",
            format!("channel {id:?} has no analysed window yet"),
        )
    })?;
    let raw = if kind == "raw" {
        let (monitor, channel) = (s.monitor.clone(), c.clone());
        let formed = tokio::task::spawn_blocking(move || {
            let mut fft = RAW_FFT.lock().unwrap_or_else(|p| p.into_inner());
            let (amplitude, df, first) = monitor.raw_amplitude(&channel, &mut fft)?;
            let mut view = crate::monitor::report::raw_view(&[], df);
            (view.frequency_hz, view.values) = range.reduce(&amplitude, df);
            Some((view, first))
        })
        .await
        .map_err(|e| {
            ApiError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                format!("forming the spectrum of channel {id:?} failed: {e}"),
            )
        })?;
        Some(formed.ok_or_else(|| {
            ApiError::new(
                StatusCode::NOT_FOUND,
                "no_data",
                format!("channel {id:?}: its ring holds no whole window (the stream restarted?)"),
            )
        })?)
    } else {
        None
    };
    let (view, first_sample_index) = if let Some((view, first)) = &raw {
        (view, *first)
    } else {
        let view = latest.envelope.as_ref().ok_or_else(|| {
            ApiError::new(
                StatusCode::NOT_FOUND,
                "no_data",
                format!(
                    "channel {id:?}: the latest window had no signal, so no envelope spectrum ({})",
                    latest.report.verdict.summary
                ),
            )
        })?;
        (view, latest.report.first_sample_index)
    };
    // The envelope spectrum is kept as served (peak-held); its range is cut from that.
    let cut;
    let view = if raw.is_none() && range.is_set() {
        let mut v = view.clone();
        (v.frequency_hz, v.values) = range.cut(&view.frequency_hz, &view.values);
        cut = v;
        &cut
    } else {
        view
    };
    let max_hz = view
        .frequency_hz
        .last()
        .map_or(0.0, |v| f64::from(*v))
        .max(view.resolution_hz);
    let r = &latest.report;
    Ok(Json(json!({
        "channel": c.id,
        "kind": view.kind,
        "unit": view.unit,
        "time_unix_ms": r.time_unix_ms,
        "window_number": r.window_number,
        "first_sample_index": first_sample_index,
        "sample_rate_hz": r.sample_rate_hz,
        "shaft_hz": r.shaft_hz,
        "resolution_hz": view.resolution_hz,
        "range_hz": [range.from_hz, range.to_hz.min(max_hz)],
        "band_hz": view.band_hz,
        "frequency_hz": view.frequency_hz,
        "values": view.values,
        "markers": markers(&r.defect_frequencies_hz, harmonics, max_hz),
    })))
}

/// Largest number of points of a spectrum or waveform answer.
pub const MAX_POINTS: usize = 65_536;

/// The frequency range and point count a spectrum request asks for.
#[derive(Debug, Clone, Copy)]
struct Range {
    from_hz: f64,
    to_hz: f64,
    points: usize,
}

impl Range {
    fn parse(q: &HashMap<String, String>) -> Result<Range, ApiError> {
        let hz = |name: &str| -> Result<Option<f64>, ApiError> {
            q.get(name)
                .map(|v| match v.parse::<f64>() {
                    Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
                    _ => Err(bad_param(format!(
                        "{name}={v:?}; use a frequency in Hz, 0 or more"
                    ))),
                })
                .transpose()
        };
        let from_hz = hz("from_hz")?.unwrap_or(0.0);
        let to_hz = hz("to_hz")?.unwrap_or(f64::INFINITY);
        if to_hz <= from_hz {
            return Err(bad_param(format!(
                "to_hz={to_hz} is not above from_hz={from_hz}"
            )));
        }
        let points = match q.get("points") {
            None => crate::monitor::report::SPECTRUM_POINTS,
            Some(v) => match v.parse::<usize>() {
                Ok(n) if (16..=MAX_POINTS).contains(&n) => n,
                _ => {
                    return Err(bad_param(format!(
                        "points={v:?}; use a whole number from 16 to {MAX_POINTS}"
                    )));
                }
            },
        };
        Ok(Range {
            from_hz,
            to_hz,
            points,
        })
    }

    fn is_set(&self) -> bool {
        self.from_hz > 0.0 || self.to_hz.is_finite()
    }

    /// The bins of `values` (bin k at k·df) in the range, peak-held to at most `points`.
    fn reduce(&self, values: &[f32], df: f64) -> (Vec<f32>, Vec<f32>) {
        let lo = ((self.from_hz / df).floor() as usize).min(values.len());
        let hi = ((self.to_hz / df).ceil().min(values.len() as f64 - 1.0) as usize + 1)
            .clamp(lo, values.len());
        let (mut f, v) = crate::monitor::report::peak_hold(&values[lo..hi], df, self.points);
        let offset = (lo as f64 * df) as f32;
        for x in &mut f {
            *x += offset;
        }
        (f, v)
    }

    /// The points of a served spectrum in the range, peak-held to at most `points`.
    fn cut(&self, f: &[f32], v: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let inside: Vec<usize> = (0..f.len())
            .filter(|&i| (self.from_hz..=self.to_hz).contains(&f64::from(f[i])))
            .collect();
        let group = inside.len().div_ceil(self.points).max(1);
        let mut fo = Vec::new();
        let mut vo = Vec::new();
        for chunk in inside.chunks(group) {
            let best = chunk
                .iter()
                .copied()
                .fold(chunk[0], |b, i| if v[i] > v[b] { i } else { b });
            fo.push(f[best]);
            vo.push(v[best]);
        }
        (fo, vo)
    }
}

/// The newest window of a channel's samples, in m/s²: the whole window, or the part
/// `from_s..to_s` seconds into it, as at most `points` buckets, each the minimum and the
/// maximum of its samples (a bucket of one sample is that sample twice).
async fn waveform(
    State(s): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Json<Value>, ApiError> {
    let c = s
        .monitor
        .channel(&id)
        .ok_or_else(|| ApiError::unknown_channel(&id))?;
    check_params(&q, &["points", "from_s", "to_s"])?;
    let points = match q.get("points") {
        None => 4096,
        Some(v) => match v.parse::<usize>() {
            Ok(n) if (16..=MAX_POINTS).contains(&n) => n,
            _ => {
                return Err(bad_param(format!(
                    "points={v:?}; use a whole number from 16 to {MAX_POINTS}"
                )));
            }
        },
    };
    let secs = |name: &str| -> Result<Option<f64>, ApiError> {
        q.get(name)
            .map(|v| match v.parse::<f64>() {
                Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
                _ => Err(bad_param(format!(
                    "{name}={v:?}; use seconds into the window, 0 or more"
                ))),
            })
            .transpose()
    };
    let (from_s, to_s) = (secs("from_s")?, secs("to_s")?);
    let (x, fs, first) = s.monitor.latest_waveform(c).ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "no_data",
            format!("channel {id:?}: its ring holds no whole window yet"),
        )
    })?;
    let n = x.len();
    let lo = from_s.map_or(0, |t| ((t * fs).floor() as usize).min(n));
    let hi = to_s.map_or(n, |t| ((t * fs).ceil() as usize).min(n));
    if hi <= lo {
        return Err(bad_param(format!(
            "the range {lo}..{hi} of the {n} samples is empty; to_s must be above from_s"
        )));
    }
    let part = &x[lo..hi];
    let group = part.len().div_ceil(points).max(1);
    let mut time_s = Vec::with_capacity(part.len() / group + 1);
    let mut min = Vec::with_capacity(part.len() / group + 1);
    let mut max = Vec::with_capacity(part.len() / group + 1);
    for (g, chunk) in part.chunks(group).enumerate() {
        time_s.push(((lo + g * group) as f64 / fs) as f32);
        min.push(chunk.iter().copied().fold(f32::INFINITY, f32::min));
        max.push(chunk.iter().copied().fold(f32::NEG_INFINITY, f32::max));
    }
    Ok(Json(json!({
        "channel": c.id,
        "unit": "m/s^2",
        "sample_rate_hz": fs,
        "first_sample_index": first,
        "window_samples": n,
        "samples_per_point": group,
        "time_s": time_s,
        "min": min,
        "max": max,
    })))
}

async fn streams(State(s): State<Shared>) -> Json<Value> {
    let list: Vec<Value> = s
        .monitor
        .streams
        .iter()
        .map(|st| json!(st.stats.snapshot(&st.name)))
        .collect();
    Json(json!({ "streams": list }))
}

async fn openapi() -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        include_str!("openapi.json"),
    )
        .into_response()
}

fn bad_param(message: String) -> ApiError {
    ApiError::new(StatusCode::BAD_REQUEST, "bad_parameter", message)
}

fn check_params(q: &HashMap<String, String>, allowed: &[&str]) -> Result<(), ApiError> {
    match q.keys().find(|k| !allowed.contains(&k.as_str())) {
        Some(k) => Err(bad_param(format!(
            "unknown query parameter {k:?}; use {}",
            allowed.join(", ")
        ))),
        None => Ok(()),
    }
}

async fn alarms(
    State(s): State<Shared>,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Json<Value>, ApiError> {
    check_params(&q, &["all"])?;
    let all = match q.get("all").map(String::as_str) {
        None | Some("false") => false,
        Some("true") => true,
        Some(v) => return Err(bad_param(format!("all={v:?}; use true or false"))),
    };
    let list: Vec<Value> = s
        .alarms
        .shared
        .alarms
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .iter()
        .filter(|a| all || a.level != Level::Ok)
        .map(|a| json!(a))
        .collect();
    Ok(Json(json!({ "alarms": list })))
}

/// A time parameter: Unix milliseconds or RFC 3339 UTC.
fn time_param(name: &str, v: &str) -> Result<i64, ApiError> {
    v.parse::<i64>()
        .ok()
        .or_else(|| parse_rfc3339(v))
        .ok_or_else(|| {
            bad_param(format!(
                "{name}={v:?}; use Unix milliseconds or RFC 3339 UTC such as 2026-12-12T10:00:00Z"
            ))
        })
}

/// Most rows in one page of the history or the outbox: a page stays a few megabytes
/// whatever the database holds; `next_before` leads to the next.
pub const MAX_PAGE: usize = 1000;

/// Runs `f` on the API's database connection on a blocking thread, so that SQLite never
/// holds an async worker (the probes and the other routes keep answering).
async fn with_store<T: Send + 'static>(
    s: &Shared,
    f: impl FnOnce(&Store) -> Result<T, crate::alarms::store::StoreError> + Send + 'static,
) -> Result<T, ApiError> {
    let s = s.clone();
    tokio::task::spawn_blocking(move || {
        let st = s.alarms.store.lock().unwrap_or_else(|p| p.into_inner());
        f(&st)
    })
    .await
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string()))?
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "store", e.to_string()))
}

/// The `limit` and `before` parameters of a paged list.
fn page_params(q: &HashMap<String, String>) -> Result<(usize, Option<i64>), ApiError> {
    let limit = match q.get("limit") {
        None => 100,
        Some(v) => match v.parse::<usize>() {
            Ok(n) if (1..=MAX_PAGE).contains(&n) => n,
            _ => {
                return Err(bad_param(format!(
                    "limit={v:?}; use 1 to {MAX_PAGE}, and next_before for the next page"
                )));
            }
        },
    };
    let before = match q.get("before") {
        None => None,
        Some(v) => match v.parse::<i64>() {
            Ok(n) if n > 0 => Some(n),
            _ => {
                return Err(bad_param(format!(
                    "before={v:?}; use the next_before of the previous page"
                )));
            }
        },
    };
    Ok((limit, before))
}

/// A page of the history, serialised straight from the rows.
#[derive(serde::Serialize)]
struct HistoryPage {
    transitions: Vec<crate::alarms::store::TransitionRow>,
    /// The `before` of the next page; null on the last.
    next_before: Option<i64>,
}

async fn history(
    State(s): State<Shared>,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Response, ApiError> {
    check_params(
        &q,
        &["channel", "level", "since", "until", "limit", "before"],
    )?;
    let (limit, before_id) = page_params(&q)?;
    let mut f = HistoryFilter {
        limit,
        before_id,
        ..Default::default()
    };
    if let Some(c) = q.get("channel") {
        if s.monitor.channel(c).is_none() {
            return Err(ApiError::unknown_channel(c));
        }
        f.channel = Some(c.clone());
    }
    if let Some(l) = q.get("level") {
        let level = Level::parse(l).ok_or_else(|| {
            bad_param(format!(
                "level={l:?}; use ok, alert, danger or sensor_fault"
            ))
        })?;
        f.level = Some(level.name().to_string());
    }
    if let Some(v) = q.get("since") {
        f.since_ms = Some(time_param("since", v)?);
    }
    if let Some(v) = q.get("until") {
        f.until_ms = Some(time_param("until", v)?);
    }
    // The rows and their serialisation stay off the async workers.
    with_store(&s, move |st| {
        let rows = st.history(&f)?;
        let next_before = (rows.len() == f.limit)
            .then(|| rows.last().map(|r| r.id))
            .flatten();
        Ok(serde_json::to_vec(&HistoryPage {
            transitions: rows,
            next_before,
        }))
    })
    .await?
    .map(json_bytes)
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string()))
}

/// A response of serialised JSON.
fn json_bytes(body: impl Into<axum::body::Body>) -> Response {
    ([(header::CONTENT_TYPE, "application/json")], body.into()).into_response()
}

/// The caller's name when its bearer token grants `right`. A failure is counted by
/// reason, logged (at the first failure of a peer and at each doubling) and held against
/// the peer ([`AuthGuard`]).
fn authorize(
    s: &AppState,
    headers: &HeaderMap,
    peer: Option<std::net::IpAddr>,
    right: &str,
) -> Result<String, Response> {
    let guard = &s.alarms.guard;
    if let Some(wait) = guard.waiting(peer) {
        s.http
            .auth_failures
            .with_label_values(&["rate_limited"])
            .inc();
        let mut r = ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            "too_many_failures",
            format!(
                "{AUTH_MAX_FAILURES} failed authentications within {} s; wait {} s",
                AUTH_WINDOW.as_secs(),
                wait.as_secs() + 1
            ),
        )
        .into_response();
        if let Ok(v) = axum::http::HeaderValue::from_str(&(wait.as_secs() + 1).to_string()) {
            r.headers_mut().insert(header::RETRY_AFTER, v);
        }
        return Err(r);
    }
    let fail = |reason: &'static str, r: Response| {
        s.http.auth_failures.with_label_values(&[reason]).inc();
        let n = guard.failed(peer);
        if n.is_power_of_two() {
            let peer = peer.map_or_else(|| "unknown".to_string(), |p| p.to_string());
            tracing::warn!(peer = %peer, reason, right, failures_in_window = n, "authentication failed");
        }
        r
    };
    let unauthorized = |m: &str| {
        let mut r = ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", m).into_response();
        r.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            axum::http::HeaderValue::from_static("Bearer"),
        );
        r
    };
    let Some(value) = headers.get(header::AUTHORIZATION) else {
        return Err(fail(
            "missing",
            unauthorized("this endpoint needs an Authorization: Bearer <token> header"),
        ));
    };
    let Some(token) = value.to_str().ok().and_then(|v| v.strip_prefix("Bearer ")) else {
        return Err(fail(
            "malformed",
            unauthorized("the Authorization header must be Bearer <token>"),
        ));
    };
    // Compare every token in full, so the time taken says nothing about a near miss.
    let found = s.alarms.tokens.iter().fold(None, |hit, (who, t, rights)| {
        let same = t.len() == token.len()
            && t.bytes()
                .zip(token.bytes())
                .fold(0u8, |a, (x, y)| a | (x ^ y))
                == 0;
        if same { Some((who, rights)) } else { hit }
    });
    match found {
        None => Err(fail("unknown_token", unauthorized("unknown token"))),
        Some((who, rights)) if rights.iter().any(|r| r == right) => Ok(who.clone()),
        Some((who, _)) => Err(fail(
            "forbidden",
            ApiError::new(
                StatusCode::FORBIDDEN,
                "forbidden",
                format!("token {who:?} lacks the right {right:?}"),
            )
            .into_response(),
        )),
    }
}

/// An optional JSON object body.
fn json_body(body: Result<Bytes, BytesRejection>) -> Result<Option<Value>, ApiError> {
    let bytes = body.map_err(|e| {
        let status = e.status();
        if status == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(
                status,
                "body_too_large",
                format!("the body exceeds {MAX_BODY} bytes"),
            )
        } else {
            ApiError::new(status, "bad_body", e.body_text())
        }
    })?;
    if bytes.iter().all(|b| b.is_ascii_whitespace()) {
        return Ok(None);
    }
    match serde_json::from_slice::<Value>(&bytes) {
        Ok(v @ Value::Object(_)) => Ok(Some(v)),
        Ok(_) => Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "bad_body",
            "the body must be a JSON object",
        )),
        Err(e) => Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "bad_body",
            format!("malformed JSON: {e}"),
        )),
    }
}

fn engine_busy() -> ApiError {
    ApiError::new(
        StatusCode::SERVICE_UNAVAILABLE,
        "busy",
        "the alarm engine is busy; try again",
    )
}

async fn ack(
    State(s): State<Shared>,
    Path(id): Path<String>,
    peer: Option<axum::Extension<Peer>>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let who = match authorize(&s, &headers, peer.map(|p| p.0.0.ip()), "ack") {
        Ok(w) => w,
        Err(r) => return r,
    };
    let run = async {
        let id: i64 = id.parse().map_err(|_| {
            bad_param(format!(
                "alarm id {id:?} is not a number; GET /api/v1/alarms lists them"
            ))
        })?;
        json_body(body)?;
        let (tx, rx) = tokio::sync::oneshot::channel();
        s.alarms
            .requests
            .try_send(Request::Ack(id, who, tx))
            .map_err(|_| engine_busy())?;
        match rx.await.map_err(|_| engine_busy())? {
            Ok(Some(a)) => Ok(Json(json!({ "alarm": a }))),
            Ok(None) => Err(ApiError::new(
                StatusCode::NOT_FOUND,
                "unknown_alarm",
                format!("no alarm {id}; GET /api/v1/alarms?all=true lists them"),
            )),
            Err(e) => Err(ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "store", e)),
        }
    };
    match run.await {
        Ok(j) => j.into_response(),
        Err(e) => e.into_response(),
    }
}

async fn baseline_reset(
    State(s): State<Shared>,
    Path(id): Path<String>,
    peer: Option<axum::Extension<Peer>>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let who = match authorize(&s, &headers, peer.map(|p| p.0.0.ip()), "baseline") {
        Ok(w) => w,
        Err(r) => return r,
    };
    let run = async {
        let ci = s
            .monitor
            .channels
            .iter()
            .position(|c| c.id == id)
            .ok_or_else(|| ApiError::unknown_channel(&id))?;
        json_body(body)?;
        let (tx, rx) = tokio::sync::oneshot::channel();
        s.alarms
            .requests
            .try_send(Request::ResetBaseline(ci, who, tx))
            .map_err(|_| engine_busy())?;
        match rx.await.map_err(|_| engine_busy())? {
            Ok(n) => Ok(Json(json!({ "channel": id, "baseline_rules_reset": n }))),
            Err(e) => Err(ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "store", e)),
        }
    };
    match run.await {
        Ok(j) => j.into_response(),
        Err(e) => e.into_response(),
    }
}

/// Each configured sink's state: paused or delivering, and its pending rows.
fn sink_states(
    sinks: &[String],
    st: &Store,
) -> Result<Vec<Value>, crate::alarms::store::StoreError> {
    let mut out = Vec::with_capacity(sinks.len());
    for name in sinks {
        let state = st.sink(name)?;
        let paused = state.as_ref().and_then(|x| x.paused_ms);
        out.push(json!({
            "name": name,
            "state": if paused.is_some() { "paused" } else { "delivering" },
            "paused_since_ms": paused,
            "reason": state.as_ref().and_then(|x| x.reason.clone()),
            "resumed_ms": state.as_ref().and_then(|x| x.resumed_ms),
            "pending": st.pending_of(name)?,
        }));
    }
    Ok(out)
}

async fn notifications(
    State(s): State<Shared>,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Response, ApiError> {
    check_params(&q, &["limit", "before"])?;
    let (limit, before) = page_params(&q)?;
    let names = s.alarms.sinks.clone();
    let (pending, dead, delivered, sinks) = with_store(&s, move |st| {
        let (mut pending, mut dead, delivered) = st.notifications_before(limit, before)?;
        for r in pending.iter_mut().chain(dead.iter_mut()) {
            r.last_error = r.last_error.as_deref().map(redact_urls);
        }
        Ok((pending, dead, delivered, sink_states(&names, st)?))
    })
    .await?;
    // A full list may go on: the next page starts below the newer of the two lists' last
    // rows, so that no row is skipped (rows of the other list may show again).
    let last = |rows: &[crate::alarms::store::OutboxRow]| {
        (rows.len() == limit)
            .then(|| rows.last().map(|r| r.id))
            .flatten()
    };
    let next_before = last(&pending).max(last(&dead));
    Ok(Json(json!({
        "sinks": sinks,
        "pending": pending,
        "dead_letters": dead,
        "delivered": delivered,
        "next_before": next_before,
    }))
    .into_response())
}

async fn resume_sink(
    State(s): State<Shared>,
    Path(sink): Path<String>,
    peer: Option<axum::Extension<Peer>>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let who = match authorize(&s, &headers, peer.map(|p| p.0.0.ip()), "ack") {
        Ok(w) => w,
        Err(r) => return r,
    };
    let run = || -> Result<Json<Value>, ApiError> {
        if !s.alarms.sinks.contains(&sink) {
            return Err(ApiError::new(
                StatusCode::NOT_FOUND,
                "unknown_sink",
                format!("no sink {sink:?}; GET /api/v1/notifications lists them"),
            ));
        }
        json_body(body)?;
        let st = s.alarms.store.lock().unwrap_or_else(|p| p.into_inner());
        let store_err = |e: crate::alarms::store::StoreError| {
            ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "store", e.to_string())
        };
        let resumed = st.resume_sink(&sink, now_ms()).map_err(store_err)?;
        if resumed {
            tracing::info!(sink = %sink, who, "sink resumed");
        }
        let state = sink_states(&s.alarms.sinks, &st)
            .map_err(store_err)?
            .into_iter()
            .find(|v| v["name"] == sink.as_str());
        Ok(Json(json!({ "resumed": resumed, "sink": state })))
    };
    match run() {
        Ok(j) => j.into_response(),
        Err(e) => e.into_response(),
    }
}
