//! The HTTP API without a socket and without shared memory: the router over a detached
//! read model of the monitor (fed samples by the test, analysed as an analysis thread
//! would), a real alarm engine over a real SQLite file, every route and every error
//! response through `tower::ServiceExt::oneshot`.

use axum::Router;
use axum::body::Body;
use axum::http::{Request, StatusCode};
use rotorwatch::alarms::engine::{AlarmEngine, Outlets};
use rotorwatch::alarms::store::Store;
use rotorwatch::bearing::Catalogue;
use rotorwatch::config::ServeConfig;
use rotorwatch::http::{AlarmApi, AppState, router};
use rotorwatch::metrics::Metrics;
use rotorwatch::monitor::{ReadModel, ReportSink};
use serde_json::Value;
use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tower::ServiceExt;

const TOKEN: &str = "ack-token-0123456789";
const BASELINE_ONLY: &str = "baseline-token-0123456789";
const FS: f64 = 12_000.0;

fn config(dir: &std::path::Path) -> ServeConfig {
    let text = format!(
        r#"
data_dir = "{data}"
[analysis]
window = 4096
hop = 1024
[[streams]]
name = "oneshot"
channels = 2
sample_rate_hz = {FS}
max_frame_samples = 4096
[[channels]]
id = "a"
stream = "oneshot"
index = 0
machine = "m1"
bearing = "cwru-6205"
speed = {{ source = "fixed", rpm = 1800 }}
[[channels]]
id = "b"
stream = "oneshot"
index = 1
machine = "m1"
bearing = "cwru-6205"
speed = {{ source = "fixed", rpm = 1800 }}
[[alarms.rules]]
name = "rms"
kind = "limit"
indicator = "rms_mps2"
alert = 2.0
danger = 5.0
hysteresis = 0.1
on_delay = 1
off_delay = 1
"#,
        data = dir.join("data").display()
    );
    ServeConfig::from_toml(&text, &Catalogue::builtin()).expect("a valid configuration")
}

/// The API over a detached model: (router, model, engine, metrics).
struct Api {
    app: Router,
    model: ReadModel,
    engine: AlarmEngine,
    metrics: Arc<Metrics>,
    _dir: tempfile::TempDir,
}

fn api() -> Api {
    api_with(
        vec![
            (
                "ops".to_string(),
                TOKEN.to_string(),
                vec!["ack".to_string()],
            ),
            (
                "tuner".to_string(),
                BASELINE_ONLY.to_string(),
                vec!["baseline".to_string()],
            ),
        ],
        |_| {},
    )
}

fn api_with(tokens: Vec<(String, String, Vec<String>)>, tweak: impl FnOnce(&mut AppState)) -> Api {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path());
    std::fs::create_dir_all(&cfg.data_dir).unwrap();
    let model = ReadModel::detached(&cfg, &Catalogue::builtin()).unwrap();
    let db = cfg.data_dir.join("alarms.sqlite");
    let engine = AlarmEngine::start(
        Store::open(&db).unwrap(),
        cfg.alarms.rules().unwrap(),
        model.channels.clone(),
        model.streams.iter().map(|s| s.stats.clone()).collect(),
        Outlets {
            sinks: vec![],
            alertmanager_lease: None,
            wake: Arc::new(tokio::sync::Notify::new()),
            retention: rotorwatch::alarms::store::Retention {
                max_age: std::time::Duration::from_secs(86_400),
                transitions: 1_000_000,
                notifications: 1_000_000,
            },
        },
        Arc::new(|_, _| {}),
    )
    .unwrap();
    let metrics = Arc::new(Metrics::new());
    metrics.register_monitor(&model);
    let alarms = AlarmApi::new(&engine, Store::open(&db).unwrap(), tokens);
    let mut state = AppState::new(model.clone(), metrics.clone(), alarms).unwrap();
    tweak(&mut state);
    Api {
        app: router(Arc::new(state)),
        model,
        engine,
        metrics,
        _dir: dir,
    }
}

/// A tone of amplitude `amp` m/s² at 157 Hz, a window long.
fn tone(amp: f32, n: usize) -> Vec<f32> {
    (0..n)
        .map(|i| amp * (2.0 * std::f32::consts::PI * 157.0 * i as f32 / FS as f32).sin())
        .collect()
}

impl Api {
    /// Stops the engine, once the router (which holds a sender to it) is gone.
    fn stop(self) {
        let Api { app, engine, .. } = self;
        drop(app);
        engine.stop();
    }

    /// Feeds a window to channel `id` and hands its report to the metrics and the engine,
    /// as the monitor's sink does.
    fn feed(&self, id: &str, amp: f32) {
        let latest = self
            .model
            .feed(id, &tone(amp, 4096), FS)
            .expect("a window analysed");
        let c = self.model.channel(id).unwrap();
        self.metrics.report(c, &latest);
        self.engine.sink().report(c, &latest);
    }

    async fn call(
        &self,
        method: &str,
        uri: &str,
        headers: &[(&str, &str)],
        body: Vec<u8>,
    ) -> (StatusCode, String) {
        let mut req = Request::builder().method(method).uri(uri);
        for (k, v) in headers {
            req = req.header(*k, *v);
        }
        let response = self
            .app
            .clone()
            .oneshot(req.body(Body::from(body)).unwrap())
            .await
            .unwrap();
        let status = response.status();
        let bytes = axum::body::to_bytes(response.into_body(), 64 << 20)
            .await
            .unwrap();
        (status, String::from_utf8_lossy(&bytes).into_owned())
    }

    async fn get(&self, uri: &str) -> (StatusCode, Value) {
        let (status, body) = self.call("GET", uri, &[], vec![]).await;
        let v = serde_json::from_str(&body).unwrap_or_else(|e| panic!("GET {uri}: {e}: {body}"));
        (status, v)
    }
}

/// A request and the error it must get: method, path, headers, body, status, code.
type Case<'a> = (
    &'a str,
    String,
    Vec<(&'a str, &'a str)>,
    &'a [u8],
    StatusCode,
    &'a str,
);

/// The `code` of a JSON error body.
fn code(body: &str) -> String {
    let v: Value = serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {body}"));
    v["error"]["code"].as_str().unwrap_or("").to_string()
}

#[tokio::test]
async fn every_route_answers_without_shared_memory() {
    let api = api();
    let mut seen = BTreeSet::new();
    let mut hit = |route: &str| {
        seen.insert(route.to_string());
    };

    let (s, html) = api.call("GET", "/", &[], vec![]).await;
    assert_eq!(s, StatusCode::OK);
    assert!(html.contains("<html"), "the viewer page");
    hit("/");

    let (s, v) = api.get("/healthz").await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("ok")));
    assert_eq!(v["channels"], 2);
    hit("/healthz");

    // No frame yet: not ready, and no report.
    let (s, v) = api.get("/readyz").await;
    assert_eq!(s, StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(v["waiting_for"][0], "oneshot");
    let (s, v) = api.get("/api/v1/channels/a").await;
    assert_eq!(s, StatusCode::OK);
    assert!(v["report"].is_null());
    let (s, v) = api.get("/api/v1/channels/a/spectrum?kind=envelope").await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::NOT_FOUND, Some("no_data"))
    );

    api.feed("a", 4.0);
    api.feed("b", 0.5);

    let (s, v) = api.get("/readyz").await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("ready")));
    hit("/readyz");

    let (s, v) = api.get("/api/v1/channels").await;
    assert_eq!(s, StatusCode::OK);
    let list = v["channels"].as_array().unwrap();
    assert_eq!(list.len(), 2);
    assert_eq!(list[0]["id"], "a");
    assert!(list[0]["verdict"]["class"].is_string(), "{}", list[0]);
    hit("/api/v1/channels");

    let (s, v) = api.get("/api/v1/channels/a").await;
    assert_eq!(s, StatusCode::OK);
    let rms = v["report"]["stats"]["rms_mps2"].as_f64().unwrap();
    assert!((rms - 4.0 / 2f64.sqrt()).abs() < 0.05, "rms {rms}");
    hit("/api/v1/channels/{id}");

    for kind in ["raw", "envelope"] {
        let (s, v) = api
            .get(&format!(
                "/api/v1/channels/a/spectrum?kind={kind}&harmonics=3"
            ))
            .await;
        assert_eq!(s, StatusCode::OK, "{kind}: {v}");
        assert_eq!(v["kind"], kind);
        let (f, y) = (
            v["frequency_hz"].as_array().unwrap(),
            v["values"].as_array().unwrap(),
        );
        assert!(!f.is_empty() && f.len() == y.len(), "{kind}");
        assert!(!v["markers"].as_array().unwrap().is_empty());
    }
    // The raw spectrum's peak is the tone.
    let (_, v) = api.get("/api/v1/channels/a/spectrum").await;
    let (f, y) = (
        v["frequency_hz"].as_array().unwrap(),
        v["values"].as_array().unwrap(),
    );
    let peak = (0..y.len())
        .max_by(|&i, &j| y[i].as_f64().unwrap().total_cmp(&y[j].as_f64().unwrap()))
        .unwrap();
    assert!(
        (f[peak].as_f64().unwrap() - 157.0).abs() < 6.0,
        "peak at {}",
        f[peak]
    );
    hit("/api/v1/channels/{id}/spectrum");

    let (s, v) = api.get("/api/v1/streams").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["streams"][0]["stream"], "oneshot");
    assert!(v["streams"][0]["frames"].as_u64().unwrap() >= 1);
    hit("/api/v1/streams");

    let (s, doc) = api.get("/api/v1/openapi.json").await;
    assert_eq!(s, StatusCode::OK);
    hit("/api/v1/openapi.json");

    // The engine commits the alert on its own thread.
    let t0 = Instant::now();
    let alarm = loop {
        let (_, v) = api.get("/api/v1/alarms").await;
        if let Some(a) = v["alarms"].as_array().and_then(|a| a.first()).cloned() {
            break a;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no alarm raised");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert_eq!(
        (alarm["channel"].as_str(), alarm["level"].as_str()),
        (Some("a"), Some("alert"))
    );
    let (s, v) = api.get("/api/v1/alarms?all=true").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(
        v["alarms"].as_array().unwrap().len(),
        2,
        "one rule on two channels"
    );
    hit("/api/v1/alarms");

    let (s, v) = api
        .get("/api/v1/alarms/history?channel=a&level=alert")
        .await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["transitions"].as_array().unwrap().len(), 1, "{v}");
    hit("/api/v1/alarms/history");

    let ack = format!("/api/v1/alarms/{}/ack", alarm["id"]);
    let bearer = format!("Bearer {TOKEN}");
    let (s, body) = api
        .call(
            "POST",
            &ack,
            &[("Authorization", &bearer)],
            br#"{"comment":"seen"}"#.to_vec(),
        )
        .await;
    assert_eq!(s, StatusCode::OK, "{body}");
    let v: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(v["alarm"]["acked"], true);
    hit("/api/v1/alarms/{id}/ack");

    let tuner = format!("Bearer {BASELINE_ONLY}");
    let (s, body) = api
        .call(
            "POST",
            "/api/v1/channels/a/baseline/reset",
            &[("Authorization", &tuner)],
            vec![],
        )
        .await;
    assert_eq!(s, StatusCode::OK, "{body}");
    hit("/api/v1/channels/{id}/baseline/reset");

    let (s, v) = api.get("/api/v1/notifications").await;
    assert_eq!(s, StatusCode::OK);
    assert!(
        v["pending"].is_array() && v["dead_letters"].is_array(),
        "{v}"
    );
    hit("/api/v1/notifications");

    // No sink is configured here: a resume names an unknown one.
    let (s, body) = api
        .call(
            "POST",
            "/api/v1/notifications/hook/resume",
            &[("Authorization", &bearer)],
            vec![],
        )
        .await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{body}");
    hit("/api/v1/notifications/{sink}/resume");

    let (s, v) = api.get("/api/v1/channels/a/waveform?points=512").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    hit("/api/v1/channels/{id}/waveform");

    let (s, v) = api.get("/api/v1/routes").await;
    assert_eq!(s, StatusCode::OK);
    let listed: BTreeSet<String> = v["routes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_str().unwrap().to_string())
        .collect();
    let declared: BTreeSet<String> = rotorwatch::http::ROUTES
        .iter()
        .map(|(_, p)| p.to_string())
        .collect();
    assert_eq!(listed, declared, "GET /api/v1/routes lists what is served");
    hit("/api/v1/routes");

    for asset in [
        "/vendor/uPlot.iife.min.js",
        "/vendor/uPlot.min.css",
        "/vendor/uPlot.LICENSE",
    ] {
        let (s, text) = api.call("GET", asset, &[], vec![]).await;
        assert_eq!(s, StatusCode::OK, "{asset}");
        assert!(text.len() > 500, "{asset}: {} bytes", text.len());
        hit(asset);
    }

    let (s, text) = api.call("GET", "/metrics", &[], vec![]).await;
    assert_eq!(s, StatusCode::OK);
    assert!(
        text.contains("rotorwatch_frames_received_total{stream=\"oneshot\"}"),
        "stream series"
    );
    // Requests are counted by the route's pattern, not by the path asked for.
    assert!(
        text.contains(r#"rotorwatch_http_requests_total{method="GET",route="/api/v1/channels/{id}",status="200"}"#),
        "{text}"
    );
    assert!(!text.contains(r#"route="/api/v1/channels/a""#));
    hit("/metrics");

    // Every documented path was exercised, but the history's: its routes are merged in
    // only where a history database is open (tests/history.rs covers them).
    let documented: BTreeSet<String> = doc["paths"]
        .as_object()
        .unwrap()
        .keys()
        .filter(|p| {
            !rotorwatch::http::history::ROUTES
                .iter()
                .any(|(_, h)| h == p)
        })
        .cloned()
        .collect();
    assert_eq!(
        documented, seen,
        "the routes of openapi.json and of this test"
    );
    api.stop();
}

#[tokio::test]
async fn every_error_is_json_with_its_status_and_code() {
    let api = api();
    // Before any window.
    let (s, body) = api
        .call("GET", "/api/v1/channels/a/spectrum", &[], vec![])
        .await;
    assert_eq!(
        (s, code(&body).as_str()),
        (StatusCode::NOT_FOUND, "no_data")
    );

    api.feed("a", 4.0);
    let t0 = Instant::now();
    let id = loop {
        let (_, v) = api.get("/api/v1/alarms").await;
        if let Some(id) = v["alarms"][0]["id"].as_i64() {
            break id;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "no alarm raised");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let ack = format!("/api/v1/alarms/{id}/ack");
    let bearer = format!("Bearer {TOKEN}");
    let other = format!("Bearer {BASELINE_ONLY}");
    let big = vec![b' '; 20_000];
    #[rustfmt::skip]
    let cases: Vec<Case> = vec![
        ("GET", "/nowhere".into(), vec![], b"", StatusCode::NOT_FOUND, "not_found"),
        ("GET", "/api/v1/channels/zz".into(), vec![], b"", StatusCode::NOT_FOUND, "unknown_channel"),
        ("GET", "/api/v1/channels/zz/spectrum".into(), vec![], b"", StatusCode::NOT_FOUND, "unknown_channel"),
        ("GET", "/api/v1/channels/a/spectrum?kind=cepstrum".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/channels/a/spectrum?harmonics=0".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/channels/a/spectrum?harmonics=21".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/channels/a/spectrum?zoom=2".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/channels/b/spectrum?kind=raw".into(), vec![], b"", StatusCode::NOT_FOUND, "no_data"),
        ("GET", "/api/v1/alarms?all=maybe".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms?active=1".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?level=panic".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?since=yesterday".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?until=2026-13-01T00:00:00Z".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?since=2026-02-31T00:00:00Z".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?since=9999999999999999-01-01T00:00:00Z".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?since=10000-01-01T00:00:00Z".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?limit=1001".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?limit=10000".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?before=-3".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/notifications?limit=100000".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/notifications?sink=x".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?limit=0".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?limit=many".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("GET", "/api/v1/alarms/history?channel=zz".into(), vec![], b"", StatusCode::NOT_FOUND, "unknown_channel"),
        ("GET", "/api/v1/alarms/history?order=asc".into(), vec![], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("POST", ack.clone(), vec![], b"", StatusCode::UNAUTHORIZED, "unauthorized"),
        ("POST", ack.clone(), vec![("Authorization", "Bearer wrong-token-0000000")], b"", StatusCode::UNAUTHORIZED, "unauthorized"),
        ("POST", ack.clone(), vec![("Authorization", "Basic abc")], b"", StatusCode::UNAUTHORIZED, "unauthorized"),
        ("POST", ack.clone(), vec![("Authorization", &other)], b"", StatusCode::FORBIDDEN, "forbidden"),
        ("POST", "/api/v1/alarms/999999/ack".into(), vec![("Authorization", &bearer)], b"", StatusCode::NOT_FOUND, "unknown_alarm"),
        ("POST", "/api/v1/alarms/abc/ack".into(), vec![("Authorization", &bearer)], b"", StatusCode::BAD_REQUEST, "bad_parameter"),
        ("POST", ack.clone(), vec![("Authorization", &bearer)], b"{\"comment\": ", StatusCode::BAD_REQUEST, "bad_body"),
        ("POST", ack.clone(), vec![("Authorization", &bearer)], b"[1, 2]", StatusCode::BAD_REQUEST, "bad_body"),
        ("POST", ack.clone(), vec![("Authorization", &bearer)], &big, StatusCode::PAYLOAD_TOO_LARGE, "body_too_large"),
        ("POST", "/api/v1/channels/zz/baseline/reset".into(), vec![("Authorization", &other)], b"", StatusCode::NOT_FOUND, "unknown_channel"),
        ("POST", "/api/v1/channels/a/baseline/reset".into(), vec![("Authorization", &bearer)], b"", StatusCode::FORBIDDEN, "forbidden"),
        ("POST", "/api/v1/channels/a/baseline/reset".into(), vec![], b"", StatusCode::UNAUTHORIZED, "unauthorized"),
    ];
    for (method, uri, headers, body, status, want) in cases {
        let (s, text) = api.call(method, &uri, &headers, body.to_vec()).await;
        assert_eq!(
            (s, code(&text).as_str()),
            (status, want),
            "{method} {uri}: {text}"
        );
        if s == StatusCode::UNAUTHORIZED {
            // The 401 names the scheme.
            let req = Request::builder().method(method).uri(&uri);
            let mut req = req;
            for (k, v) in &headers {
                req = req.header(*k, *v);
            }
            let r = api
                .app
                .clone()
                .oneshot(req.body(Body::empty()).unwrap())
                .await
                .unwrap();
            assert_eq!(r.headers()["www-authenticate"], "Bearer");
        }
    }
    // Nothing changed: the alarm is still unacknowledged.
    let (_, v) = api.get("/api/v1/alarms").await;
    assert_eq!(v["alarms"][0]["acked"], false, "{v}");
    api.stop();
}

/// Waits for the engine to have committed `n` transitions.
async fn wait_transitions(api: &Api, n: usize) {
    let t0 = Instant::now();
    loop {
        let (_, v) = api.get("/api/v1/alarms/history?limit=1000").await;
        if v["transitions"].as_array().is_some_and(|a| a.len() >= n) {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "fewer than {n} transitions"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test]
async fn the_history_pages_by_cursor_and_times_are_bounded() {
    let api = api();
    // Up and down: each window a transition (one-window delays).
    for i in 0..8 {
        api.feed("a", if i % 2 == 0 { 4.0 } else { 0.5 });
        wait_transitions(&api, i + 1).await;
    }
    let (_, all) = api.get("/api/v1/alarms/history?limit=1000").await;
    let all: Vec<i64> = all["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_i64().unwrap())
        .collect();
    assert_eq!(all.len(), 8);
    let mut paged = Vec::new();
    let mut uri = "/api/v1/alarms/history?limit=3".to_string();
    loop {
        let (s, v) = api.get(&uri).await;
        assert_eq!(s, StatusCode::OK, "{v}");
        let page = v["transitions"].as_array().unwrap();
        assert!(page.len() <= 3);
        paged.extend(page.iter().map(|t| t["id"].as_i64().unwrap()));
        match v["next_before"].as_i64() {
            Some(id) => uri = format!("/api/v1/alarms/history?limit=3&before={id}"),
            None => break,
        }
    }
    assert_eq!(paged, all, "the pages, newest first, hold every row once");

    // A year beyond 9999 is refused, not wrapped into the past.
    let (s, v) = api
        .get("/api/v1/alarms/history?since=9999999999999999-01-01T00:00:00Z")
        .await;
    assert_eq!(
        (s, v["error"]["code"].as_str()),
        (StatusCode::BAD_REQUEST, Some("bad_parameter"))
    );
    // The last time there is: nothing after it.
    let (s, v) = api
        .get("/api/v1/alarms/history?since=9999-12-30T00:00:00Z")
        .await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["transitions"].as_array().unwrap().len(), 0, "{v}");
    // Offsets are understood: one hour east is one hour earlier in UTC.
    let (_, z) = api
        .get("/api/v1/alarms/history?since=2000-01-01T01:00:00Z")
        .await;
    let (_, plus) = api
        .get("/api/v1/alarms/history?since=2000-01-01T02:00:00%2B01:00")
        .await;
    assert_eq!(z["transitions"], plus["transitions"]);
    assert_eq!(z["transitions"].as_array().unwrap().len(), 8);

    let (s, v) = api.get("/api/v1/notifications?limit=5").await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert!(v["next_before"].is_null(), "no sink, nothing queued: {v}");
    api.stop();
}

#[tokio::test]
async fn a_read_token_guards_every_read_but_the_probes() {
    const READER: &str = "read-token-0123456789";
    let api = api_with(
        vec![(
            "grafana".to_string(),
            READER.to_string(),
            vec!["read".to_string()],
        )],
        |_| {},
    );
    let bearer = format!("Bearer {READER}");
    for uri in [
        "/api/v1/channels",
        "/api/v1/channels/a",
        "/api/v1/alarms",
        "/api/v1/alarms/history",
        "/api/v1/notifications",
        "/api/v1/streams",
        "/metrics",
    ] {
        let (s, body) = api.call("GET", uri, &[], vec![]).await;
        assert_eq!(
            (s, code(&body).as_str()),
            (StatusCode::UNAUTHORIZED, "unauthorized"),
            "{uri}"
        );
        let (s, body) = api
            .call("GET", uri, &[("Authorization", &bearer)], vec![])
            .await;
        assert_eq!(s, StatusCode::OK, "{uri}: {body}");
    }
    for uri in ["/healthz", "/readyz", "/"] {
        let (s, _) = api.call("GET", uri, &[], vec![]).await;
        assert_ne!(s, StatusCode::UNAUTHORIZED, "{uri} stays open for probes");
    }
    // A read token does not acknowledge.
    let (s, body) = api
        .call(
            "POST",
            "/api/v1/alarms/1/ack",
            &[("Authorization", &bearer)],
            vec![],
        )
        .await;
    assert_eq!(
        (s, code(&body).as_str()),
        (StatusCode::FORBIDDEN, "forbidden")
    );
    api.stop();
}

#[tokio::test]
async fn repeated_auth_failures_make_the_peer_wait_and_are_counted() {
    let api = api();
    for i in 0..rotorwatch::http::AUTH_MAX_FAILURES {
        let (s, _) = api
            .call(
                "POST",
                "/api/v1/alarms/1/ack",
                &[("Authorization", "Bearer guess-0000000000000")],
                vec![],
            )
            .await;
        assert_eq!(s, StatusCode::UNAUTHORIZED, "attempt {i}");
    }
    // Even the right token waits now: the guesser cannot tell a hit.
    let bearer = format!("Bearer {TOKEN}");
    let req = Request::builder()
        .method("POST")
        .uri("/api/v1/alarms/1/ack")
        .header("Authorization", &bearer)
        .body(Body::empty())
        .unwrap();
    let r = api.app.clone().oneshot(req).await.unwrap();
    assert_eq!(r.status(), StatusCode::TOO_MANY_REQUESTS);
    let wait: u64 = r.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=61).contains(&wait), "retry after {wait} s");
    let (_, text) = api.call("GET", "/metrics", &[], vec![]).await;
    assert!(
        text.contains(r#"rotorwatch_http_auth_failures_total{reason="unknown_token"} 10"#),
        "{text}"
    );
    assert!(
        text.contains(r#"rotorwatch_http_auth_failures_total{reason="rate_limited"} 1"#),
        "{text}"
    );
    api.stop();
}
