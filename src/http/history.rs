//! The history endpoints: a channel's trend of one indicator, its snapshots, and one
//! snapshot's spectra and waveform. Each request opens its own read-only connection on a
//! blocking thread (never on the async workers); errors are the API's JSON errors.

use super::{ApiError, bad_param, check_params, time_param};
use crate::history::{HistoryError, HistoryReader, INDICATORS, TrendQuery, indicator_index};
use axum::extract::{Path, Query, State};
use axum::http::StatusCode;
use axum::routing::get;
use axum::{Json, Router};
use serde_json::{Value, json};
use std::collections::HashMap;
use std::sync::Arc;

/// Largest `points` of a trend request.
pub const MAX_POINTS: usize = 5000;
/// Default `points`.
pub const DEFAULT_POINTS: usize = 500;
/// Largest `limit` of a snapshot list.
pub const MAX_SNAPSHOTS: usize = 1000;
/// Default span of a request without `since`: the day before `until`.
pub const DEFAULT_SPAN_MS: i64 = 24 * 3_600_000;

/// What the history endpoints need.
#[derive(Debug, Clone)]
pub struct HistoryApi {
    /// The history file.
    pub path: std::path::PathBuf,
    /// The channels the API knows (others are 404).
    pub channels: Arc<Vec<String>>,
}

type Shared = Arc<HistoryApi>;

/// The routes of [`router`], as (method, path).
pub const ROUTES: &[(&str, &str)] = &[
    ("get", "/api/v1/channels/{id}/trend"),
    ("get", "/api/v1/channels/{id}/snapshots"),
    ("get", "/api/v1/channels/{id}/snapshots/{sid}"),
];

/// The history routes, to be merged into the main router.
pub fn router(api: HistoryApi) -> Router {
    Router::new()
        .route("/api/v1/channels/{id}/trend", get(trend))
        .route("/api/v1/channels/{id}/snapshots", get(snapshots))
        .route("/api/v1/channels/{id}/snapshots/{sid}", get(snapshot))
        .with_state(Arc::new(api))
}

fn known(s: &HistoryApi, id: &str) -> Result<(), ApiError> {
    if s.channels.iter().any(|c| c == id) {
        Ok(())
    } else {
        Err(ApiError::unknown_channel(id))
    }
}

fn store_error(e: HistoryError) -> ApiError {
    ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "history", e.to_string())
}

/// Runs `f` with a reader of the history on a blocking thread.
async fn with_reader<T: Send + 'static>(
    s: &HistoryApi,
    f: impl FnOnce(&HistoryReader) -> Result<T, HistoryError> + Send + 'static,
) -> Result<T, ApiError> {
    let path = s.path.clone();
    tokio::task::spawn_blocking(move || {
        if !path.exists() {
            return Err(ApiError::new(
                StatusCode::NOT_FOUND,
                "no_history",
                format!("no history database at {}", path.display()),
            ));
        }
        let r = HistoryReader::open(&path).map_err(store_error)?;
        f(&r).map_err(store_error)
    })
    .await
    .map_err(|e| ApiError::new(StatusCode::INTERNAL_SERVER_ERROR, "history", e.to_string()))?
}

/// `since` and `until` of a request (default: the day before the newest row).
fn span(q: &HashMap<String, String>, newest: Option<i64>) -> Result<(i64, i64), ApiError> {
    let until = match q.get("until") {
        Some(v) => time_param("until", v)?,
        None => newest.map_or_else(crate::alarms::notify::now_ms, |t| t + 1),
    };
    let since = match q.get("since") {
        Some(v) => time_param("since", v)?,
        None => until - DEFAULT_SPAN_MS,
    };
    if since >= until {
        return Err(bad_param(format!(
            "since ({since}) must be before until ({until})"
        )));
    }
    Ok((since, until))
}

async fn trend(
    State(s): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Json<Value>, ApiError> {
    check_params(&q, &["indicator", "since", "until", "points"])?;
    known(&s, &id)?;
    let name = q.get("indicator").map_or("rms_mps2", String::as_str);
    let indicator = indicator_index(name).ok_or_else(|| {
        bad_param(format!(
            "indicator={name:?}; use one of {}",
            INDICATORS.join(", ")
        ))
    })?;
    let points = match q.get("points") {
        None => DEFAULT_POINTS,
        Some(v) => match v.parse::<usize>() {
            Ok(n) if (1..=MAX_POINTS).contains(&n) => n,
            _ => {
                return Err(bad_param(format!("points={v:?}; use 1 to {MAX_POINTS}")));
            }
        },
    };
    let q2 = q.clone();
    let t = with_reader(&s, move |r| {
        let (since_ms, until_ms) = match span(&q2, r.newest_ms()?) {
            Ok(v) => v,
            Err(e) => return Ok(Err(e)),
        };
        r.trend(&TrendQuery {
            channel: id,
            indicator,
            since_ms,
            until_ms,
            points,
        })
        .map(Ok)
    })
    .await??;
    Ok(Json(json!(t)))
}

async fn snapshots(
    State(s): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
) -> Result<Json<Value>, ApiError> {
    check_params(&q, &["since", "until", "limit"])?;
    known(&s, &id)?;
    let limit = match q.get("limit") {
        None => 100,
        Some(v) => match v.parse::<usize>() {
            Ok(n) if (1..=MAX_SNAPSHOTS).contains(&n) => n,
            _ => {
                return Err(bad_param(format!("limit={v:?}; use 1 to {MAX_SNAPSHOTS}")));
            }
        },
    };
    let list = with_reader(&s, move |r| {
        let newest = r.newest_ms()?;
        let (since, until) = match span(&q, newest) {
            Ok(v) => v,
            Err(e) => return Ok(Err(e)),
        };
        r.snapshots(&id, since, until, limit)
            .map(|l| Ok((since, until, l)))
    })
    .await??;
    Ok(Json(
        json!({"since_ms": list.0, "until_ms": list.1, "snapshots": list.2}),
    ))
}

async fn snapshot(
    State(s): State<Shared>,
    Path((id, sid)): Path<(String, String)>,
) -> Result<Json<Value>, ApiError> {
    known(&s, &id)?;
    let sid: i64 = sid
        .parse()
        .map_err(|_| bad_param(format!("snapshot id {sid:?} is not a number")))?;
    let cid = id.clone();
    let found = with_reader(&s, move |r| r.snapshot(&cid, sid)).await?;
    match found {
        Some(d) => Ok(Json(json!(d))),
        None => Err(ApiError::new(
            StatusCode::NOT_FOUND,
            "unknown_snapshot",
            format!(
                "channel {id:?} has no snapshot {sid}; GET /api/v1/channels/{id}/snapshots lists them"
            ),
        )),
    }
}
