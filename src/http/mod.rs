//! The HTTP API (axum): health and readiness, channels and their latest reports, spectra
//! with defect-frequency markers, the OpenAPI document, and `/metrics`.
//!
//! Every error is JSON, `{"error": {"code": "...", "message": "..."}}`, with the status
//! that fits: 404 for an unknown channel or path, 400 for a bad query parameter, 404
//! `no_data` for a channel that has no analysed window yet.

use crate::bearing::Family;
use crate::metrics::Metrics;
use crate::monitor::report::family_id;
use crate::monitor::{Channel, Monitor};
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// What the handlers share.
#[derive(Debug)]
pub struct AppState {
    /// The running monitor.
    pub monitor: Arc<Monitor>,
    /// The metrics registry.
    pub metrics: Arc<Metrics>,
}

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
    let view = if kind == "raw" {
        &latest.raw
    } else {
        latest.envelope.as_ref().ok_or_else(|| {
            ApiError::new(
                StatusCode::NOT_FOUND,
                "no_data",
                format!(
                    "channel {id:?}: the latest window had no signal, so no envelope spectrum ({})",
                    latest.report.verdict.summary
                ),
            )
        })?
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
