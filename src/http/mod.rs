//! The HTTP API (axum): health and readiness, channels and their latest reports, spectra
//! with defect-frequency markers, the OpenAPI document, and `/metrics`.
//!
//! Every error is JSON, `{"error": {"code": "...", "message": "..."}}`, with the status
//! that fits: 404 for an unknown channel or path, 400 for a bad query parameter, 404
//! `no_data` for a channel that has no analysed window yet.

use crate::alarms::engine::{AlarmShared, Request};
use crate::alarms::notify::{now_ms, parse_rfc3339};
use crate::alarms::rules::Level;
use crate::alarms::store::{HistoryFilter, Store};
use crate::bearing::Family;
use crate::dsp::FftEngine;
use crate::metrics::Metrics;
use crate::monitor::report::family_id;
use crate::monitor::{Channel, Monitor};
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

/// The transform engine of the raw spectra formed on request (its plans are kept between
/// requests; requests take turns, a millisecond each).
static RAW_FFT: std::sync::LazyLock<std::sync::Mutex<FftEngine>> =
    std::sync::LazyLock::new(|| std::sync::Mutex::new(FftEngine::new()));

/// What the handlers share.
#[derive(Debug)]
pub struct AppState {
    /// The running monitor.
    pub monitor: Arc<Monitor>,
    /// The metrics registry.
    pub metrics: Arc<Metrics>,
    /// The alarm side.
    pub alarms: AlarmApi,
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

/// The router with every route.
pub fn router(state: Shared) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .route("/api/v1/channels", get(channels))
        .route("/api/v1/channels/{id}", get(channel))
        .route("/api/v1/channels/{id}/spectrum", get(spectrum))
        .route("/api/v1/streams", get(streams))
        .route("/api/v1/openapi.json", get(openapi))
        .route("/api/v1/alarms", get(alarms))
        .route("/api/v1/alarms/history", get(history))
        .route("/api/v1/alarms/{id}/ack", post(ack))
        .route("/api/v1/channels/{id}/baseline/reset", post(baseline_reset))
        .route("/api/v1/notifications", get(notifications))
        .layer(DefaultBodyLimit::max(MAX_BODY))
        .fallback(not_found)
        .with_state(state)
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

async fn index() -> Html<&'static str> {
    Html(include_str!("index.html"))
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
    let depth = s
        .alarms
        .store
        .lock()
        .map_err(|_| ())
        .and_then(|st| st.outbox_depth().map_err(|_| ()));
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

async fn channels(State(s): State<Shared>) -> Json<Value> {
    let list: Vec<Value> = s.monitor.channels.iter().map(|c| summary(&s, c)).collect();
    Json(json!({ "channels": list }))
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
    if let Some(k) = q
        .keys()
        .find(|k| !matches!(k.as_str(), "kind" | "harmonics"))
    {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "bad_parameter",
            format!("unknown query parameter {k:?}; use kind=raw|envelope and harmonics=1..20"),
        ));
    }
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
            monitor.raw_spectrum(&channel, &mut fft)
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
        "band_hz": view.band_hz,
        "frequency_hz": view.frequency_hz,
        "values": view.values,
        "markers": markers(&r.defect_frequencies_hz, harmonics, max_hz),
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

async fn history(
    State(s): State<Shared>,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Json<Value>, ApiError> {
    check_params(&q, &["channel", "level", "since", "until", "limit"])?;
    let mut f = HistoryFilter {
        limit: 100,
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
    if let Some(v) = q.get("limit") {
        f.limit = match v.parse::<usize>() {
            Ok(n) if (1..=10_000).contains(&n) => n,
            _ => return Err(bad_param(format!("limit={v:?}; use 1 to 10000"))),
        };
    }
    let rows = s
        .alarms
        .store
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .history(&f)
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "store", e.to_string()))?;
    Ok(Json(json!({ "transitions": rows })))
}

/// The caller's name when its bearer token grants `right`.
fn authorize(s: &AppState, headers: &HeaderMap, right: &str) -> Result<String, Response> {
    let unauthorized = |m: &str| {
        let mut r = ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", m).into_response();
        r.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            axum::http::HeaderValue::from_static("Bearer"),
        );
        r
    };
    let Some(value) = headers.get(header::AUTHORIZATION) else {
        return Err(unauthorized(
            "this endpoint needs an Authorization: Bearer <token> header",
        ));
    };
    let Some(token) = value.to_str().ok().and_then(|v| v.strip_prefix("Bearer ")) else {
        return Err(unauthorized(
            "the Authorization header must be Bearer <token>",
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
        None => Err(unauthorized("unknown token")),
        Some((who, rights)) if rights.iter().any(|r| r == right) => Ok(who.clone()),
        Some((who, _)) => Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "forbidden",
            format!("token {who:?} lacks the right {right:?}"),
        )
        .into_response()),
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
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let who = match authorize(&s, &headers, "ack") {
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
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    let who = match authorize(&s, &headers, "baseline") {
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

async fn notifications(State(s): State<Shared>) -> Result<Json<Value>, ApiError> {
    let st = s.alarms.store.lock().unwrap_or_else(|p| p.into_inner());
    let (pending, dead, delivered) = st
        .notifications(100)
        .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "store", e.to_string()))?;
    Ok(Json(json!({
        "pending": pending,
        "dead_letters": dead,
        "delivered": delivered,
    })))
}
