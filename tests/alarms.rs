//! Alarms end to end: `rotorwatch serve` as its own process, frames through real iceoryx2
//! shared memory from this test, a real SQLite file, a real webhook receiver (a plain
//! HTTP server in this test) and, when installed, the real Alertmanager binary.
//!
//! The signal is a tone whose amplitude steps up and down, against a limit rule on the
//! RMS with one-window delays, so that every few frames the alarm rises or falls.

use rotorwatch::alarms::notify::{secret_key, sign};
use rotorwatch::ingest::shm::FramePublisher;
use serde_json::Value;
use std::collections::{HashMap, HashSet};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

mod stack;

use stack::{Daemon, OPS_TOKEN as TOKEN, SECRET, free_port, request, unique, wait_until};

const BASELINE_ONLY: &str = "baseline-token-0123456789";

fn get_json(port: u16, path: &str) -> (u16, Value) {
    stack::must_get_json(port, path)
}

fn config(dir: &Path, stream: &str, extra: &str) -> PathBuf {
    stack::rms_limit_config(
        dir,
        stream,
        2,
        &format!(
            r#"[[alarms.tokens]]
name = "tuner"
token = "{BASELINE_ONLY}"
rights = ["baseline"]
{extra}"#
        ),
    )
}

/// Sends `frames` frames whose tone amplitude is `amp(frame)` on both channels (channel
/// b at 0.6 of it), `pause` apart, continuing the sequence from `*seq`.
fn publish(
    p: &mut FramePublisher,
    seq: &mut u64,
    frames: u64,
    pause: Duration,
    amp: impl Fn(u64) -> f64,
) {
    for _ in 0..frames {
        let a = amp(*seq);
        stack::send_tone(p, seq, 2, a);
        std::thread::sleep(pause);
    }
}

fn publisher(stream: &str) -> FramePublisher {
    stack::publisher(stream, 2)
}

/// A webhook receiver: records (webhook-id, channel, transition id) of every request
/// whose signature verifies; counts bad signatures.
#[derive(Default)]
struct Received {
    ids: Vec<String>,
    by_channel: HashMap<String, Vec<i64>>,
    bad_signatures: usize,
}

fn receiver(
    port: u16,
    stop: Arc<AtomicBool>,
) -> (Arc<Mutex<Received>>, std::thread::JoinHandle<()>) {
    let got = Arc::new(Mutex::new(Received::default()));
    let g = got.clone();
    let listener = TcpListener::bind(("127.0.0.1", port)).unwrap();
    listener.set_nonblocking(true).unwrap();
    let key = secret_key(SECRET);
    let t = std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            let Ok((s, _)) = listener.accept() else {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            };
            s.set_nonblocking(false).unwrap();
            let mut r = BufReader::new(s.try_clone().unwrap());
            let mut headers = HashMap::new();
            let mut line = String::new();
            r.read_line(&mut line).unwrap();
            loop {
                line.clear();
                r.read_line(&mut line).unwrap();
                let l = line.trim_end();
                if l.is_empty() {
                    break;
                }
                if let Some((k, v)) = l.split_once(':') {
                    headers.insert(k.trim().to_ascii_lowercase(), v.trim().to_string());
                }
            }
            let len: usize = headers
                .get("content-length")
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
            let mut body = vec![0; len];
            r.read_exact(&mut body).unwrap();
            let body = String::from_utf8(body).unwrap();
            let id = headers.get("webhook-id").cloned().unwrap_or_default();
            let ts: i64 = headers
                .get("webhook-timestamp")
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
            let sig = headers
                .get("webhook-signature")
                .cloned()
                .unwrap_or_default();
            {
                let mut g = g.lock().unwrap();
                if sig == sign(&key, &id, ts, &body) {
                    let v: Value = serde_json::from_str(&body).unwrap();
                    let ch = v["data"]["channel"].as_str().unwrap().to_string();
                    let tid: i64 = id.split('_').nth(1).unwrap().parse().unwrap();
                    g.ids.push(id);
                    g.by_channel.entry(ch).or_default().push(tid);
                } else {
                    g.bad_signatures += 1;
                }
            }
            let mut s = s;
            let _ = s.write_all(b"HTTP/1.1 204 No Content\r\nConnection: close\r\n\r\n");
        }
    });
    (got, t)
}

fn pending(port: u16) -> usize {
    get_json(port, "/api/v1/notifications").1["pending"]
        .as_array()
        .map_or(usize::MAX, |a| a.len())
}

/// Every committed transition, newest first, page by page.
fn transitions(port: u16) -> Vec<Value> {
    let mut out = Vec::new();
    let mut path = "/api/v1/alarms/history?limit=1000".to_string();
    loop {
        let page = get_json(port, &path).1;
        out.extend(page["transitions"].as_array().unwrap().iter().cloned());
        match page["next_before"].as_i64() {
            Some(id) => path = format!("/api/v1/alarms/history?limit=1000&before={id}"),
            None => return out,
        }
    }
}

/// Every notification arrived once, signed, in order per channel, and matches the
/// committed transitions one for one.
fn check_deliveries(got: &Received, committed: &[Value]) {
    assert_eq!(got.bad_signatures, 0);
    let unique: HashSet<&String> = got.ids.iter().collect();
    // msg_<transition>_<sink>_<the database's nonce>
    let nonces: HashSet<&str> = got
        .ids
        .iter()
        .map(|id| id.rsplit_once('_').unwrap().1)
        .collect();
    assert_eq!(nonces.len(), 1, "one database, one nonce: {nonces:?}");
    let nonce = nonces.into_iter().next().unwrap_or_default();
    let want: HashSet<String> = committed
        .iter()
        .map(|t| format!("msg_{}_hook_{nonce}", t["id"]))
        .collect();
    assert_eq!(
        unique.len(),
        want.len(),
        "received {} distinct of {} committed",
        unique.len(),
        want.len()
    );
    assert!(
        unique.iter().all(|id| want.contains(*id)),
        "received {unique:?}, committed {want:?}"
    );
    for (ch, ids) in &got.by_channel {
        let mut sorted = ids.clone();
        sorted.dedup();
        assert!(
            sorted.windows(2).all(|w| w[0] < w[1]),
            "channel {ch} out of order: {ids:?}"
        );
    }
}

#[test]
fn a_receiver_outage_delays_notifications_but_loses_none() {
    let dir = tempfile::tempdir().unwrap();
    let stream = unique("outage");
    let hook_port = free_port();
    let cfg = config(
        dir.path(),
        &stream,
        &format!(
            "[[alarms.webhooks]]\nname = \"hook\"\nurl = \"http://127.0.0.1:{hook_port}/hook\"\nsecret = \"{SECRET}\"\ntimeout_ms = 500\n"
        ),
    );
    let d = Daemon::start(&cfg, free_port(), &["--no-build-signatures"]);
    let mut p = publisher(&stream);
    let mut seq = 0;
    // While nobody listens on the receiver's port: steps of 12 frames up and down.
    publish(&mut p, &mut seq, 96, Duration::from_millis(10), |s| {
        if (s / 12) % 2 == 1 { 4.0 } else { 1.0 }
    });
    wait_until(
        "transitions while the receiver is down",
        Duration::from_secs(20),
        || transitions(d.port).len() >= 4,
    );
    let (_, n) = get_json(d.port, "/api/v1/notifications");
    assert!(
        n["pending"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["attempts"].as_i64().unwrap() >= 1),
        "attempted and failed: {n}"
    );
    let stop = Arc::new(AtomicBool::new(false));
    let (got, t) = receiver(hook_port, stop.clone());
    publish(&mut p, &mut seq, 48, Duration::from_millis(10), |s| {
        if (s / 12) % 2 == 1 { 4.0 } else { 1.0 }
    });
    wait_until(
        "every notification delivered",
        Duration::from_secs(60),
        || pending(d.port) == 0,
    );
    let committed = transitions(d.port);
    std::thread::sleep(Duration::from_millis(300));
    check_deliveries(&got.lock().unwrap(), &committed);
    let got = got.lock().unwrap();
    assert_eq!(got.ids.len(), committed.len(), "none twice");
    let m = request(d.port, "GET", "/metrics", &[], b"").unwrap().1;
    assert!(
        m.contains("rotorwatch_notification_deliveries_total{outcome=\"retry\",sink=\"hook\"}"),
        "retries counted"
    );
    stop.store(true, Ordering::Relaxed);
    t.join().unwrap();
}

#[test]
fn a_daemon_killed_mid_burst_restores_its_alarms_and_delivers_every_notification() {
    let dir = tempfile::tempdir().unwrap();
    let stream = unique("kill9");
    let hook_port = free_port();
    let stop = Arc::new(AtomicBool::new(false));
    let (got, t) = receiver(hook_port, stop.clone());
    let cfg = config(
        dir.path(),
        &stream,
        &format!(
            "[[alarms.webhooks]]\nname = \"hook\"\nurl = \"http://127.0.0.1:{hook_port}/hook\"\nsecret = \"{SECRET}\"\n"
        ),
    );
    let port = free_port();
    let d = Daemon::start(&cfg, port, &["--no-build-signatures"]);
    let mut p = publisher(&stream);
    let mut seq = 0;
    let steps = |s: u64| [1.0, 4.0, 9.0, 4.0][((s / 8) % 4) as usize];
    publish(&mut p, &mut seq, 80, Duration::from_millis(5), steps);
    // Mid-burst: the frames keep coming while the daemon dies.
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(150));
        d.kill9();
    });
    publish(&mut p, &mut seq, 60, Duration::from_millis(5), steps);
    killer.join().unwrap();
    drop(p);
    let d = Daemon::start(&cfg, port, &["--no-build-signatures"]);
    let committed = transitions(d.port);
    assert!(
        committed.len() >= 6,
        "a burst of transitions: {}",
        committed.len()
    );
    // The restored levels are those of each alarm's last committed transition.
    let (_, alarms) = get_json(d.port, "/api/v1/alarms?all=true");
    for a in alarms["alarms"].as_array().unwrap() {
        let last = committed.iter().find(|t| t["alarm_id"] == a["id"]);
        let want = last.map_or("ok", |t| t["to"].as_str().unwrap());
        assert_eq!(a["level"], want, "alarm {a}");
    }
    wait_until(
        "the outbox drained after the restart",
        Duration::from_secs(30),
        || pending(d.port) == 0,
    );
    std::thread::sleep(Duration::from_millis(300));
    check_deliveries(&got.lock().unwrap(), &committed);
    stop.store(true, Ordering::Relaxed);
    t.join().unwrap();
}

/// Method, path, headers, body, expected status and error code.
type BadRequest<'a> = (
    &'a str,
    String,
    Vec<(&'a str, &'a str)>,
    &'a [u8],
    u16,
    &'a str,
);

#[test]
fn bad_requests_get_json_errors_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let stream = unique("bad");
    let cfg = config(dir.path(), &stream, "");
    let d = Daemon::start(&cfg, free_port(), &["--no-build-signatures"]);
    let mut p = publisher(&stream);
    let mut seq = 0;
    publish(&mut p, &mut seq, 16, Duration::from_millis(5), |_| 4.0);
    wait_until("an alert", Duration::from_secs(20), || {
        get_json(d.port, "/api/v1/alarms").1["alarms"]
            .as_array()
            .is_some_and(|a| !a.is_empty())
    });
    let before = get_json(d.port, "/api/v1/alarms?all=true").1;
    let id = before["alarms"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["level"] == "alert")
        .unwrap()["id"]
        .clone();
    let ack = format!("/api/v1/alarms/{id}/ack");
    let bearer = format!("Bearer {TOKEN}");
    let other = format!("Bearer {BASELINE_ONLY}");
    let big = vec![b' '; 20_000];
    let cases: Vec<BadRequest> = vec![
        ("POST", ack.clone(), vec![], b"", 401, "unauthorized"),
        (
            "POST",
            ack.clone(),
            vec![("Authorization", "Bearer wrong-token-0000000")],
            b"",
            401,
            "unauthorized",
        ),
        (
            "POST",
            ack.clone(),
            vec![("Authorization", "Basic abc")],
            b"",
            401,
            "unauthorized",
        ),
        (
            "POST",
            ack.clone(),
            vec![("Authorization", &other)],
            b"",
            403,
            "forbidden",
        ),
        (
            "POST",
            "/api/v1/alarms/999999/ack".into(),
            vec![("Authorization", &bearer)],
            b"",
            404,
            "unknown_alarm",
        ),
        (
            "POST",
            "/api/v1/alarms/abc/ack".into(),
            vec![("Authorization", &bearer)],
            b"",
            400,
            "bad_parameter",
        ),
        (
            "POST",
            ack.clone(),
            vec![("Authorization", &bearer)],
            b"{\"comment\": ",
            400,
            "bad_body",
        ),
        (
            "POST",
            ack.clone(),
            vec![("Authorization", &bearer)],
            b"[1, 2]",
            400,
            "bad_body",
        ),
        (
            "POST",
            ack.clone(),
            vec![("Authorization", &bearer)],
            &big,
            413,
            "body_too_large",
        ),
        (
            "POST",
            "/api/v1/channels/zz/baseline/reset".into(),
            vec![("Authorization", &other)],
            b"",
            404,
            "unknown_channel",
        ),
        (
            "POST",
            "/api/v1/channels/a/baseline/reset".into(),
            vec![("Authorization", &bearer)],
            b"",
            403,
            "forbidden",
        ),
        (
            "GET",
            "/api/v1/alarms/history?level=panic".into(),
            vec![],
            b"",
            400,
            "bad_parameter",
        ),
        (
            "GET",
            "/api/v1/alarms/history?since=yesterday".into(),
            vec![],
            b"",
            400,
            "bad_parameter",
        ),
        (
            "GET",
            "/api/v1/alarms/history?channel=zz".into(),
            vec![],
            b"",
            404,
            "unknown_channel",
        ),
        (
            "GET",
            "/api/v1/alarms/history?limit=0".into(),
            vec![],
            b"",
            400,
            "bad_parameter",
        ),
        (
            "GET",
            "/api/v1/alarms?all=maybe".into(),
            vec![],
            b"",
            400,
            "bad_parameter",
        ),
    ];
    for (method, path, headers, body, status, code) in &cases {
        let (s, b) = request(d.port, method, path, headers, body).unwrap();
        let v: Value = serde_json::from_str(&b)
            .unwrap_or_else(|e| panic!("{method} {path}: not JSON ({e}): {b}"));
        assert_eq!(
            (s, v["error"]["code"].as_str()),
            (*status, Some(*code)),
            "{method} {path}: {b}"
        );
    }
    let after = get_json(d.port, "/api/v1/alarms?all=true").1;
    let strip = |v: &Value| -> Vec<(Value, Value, Value)> {
        v["alarms"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| (a["id"].clone(), a["level"].clone(), a["acked"].clone()))
            .collect()
    };
    assert_eq!(
        strip(&before),
        strip(&after),
        "bad requests changed nothing"
    );
    // And the good ones work.
    let (s, b) = request(
        d.port,
        "POST",
        &ack,
        &[("Authorization", &bearer)],
        b"{\"comment\": \"seen\"}",
    )
    .unwrap();
    assert_eq!(s, 200, "{b}");
    assert_eq!(
        serde_json::from_str::<Value>(&b).unwrap()["alarm"]["acked"],
        true
    );
    let (s, b) = request(
        d.port,
        "POST",
        "/api/v1/channels/a/baseline/reset",
        &[("Authorization", &other)],
        b"",
    )
    .unwrap();
    assert_eq!(s, 200, "{b}");
    let (s, h) = get_json(
        d.port,
        "/api/v1/alarms/history?channel=a&level=alert&since=2020-01-01T00:00:00Z",
    );
    assert_eq!(s, 200);
    assert!(
        h["transitions"]
            .as_array()
            .unwrap()
            .iter()
            .all(|t| t["channel"] == "a" && t["to"] == "alert")
    );
    assert!(!h["transitions"].as_array().unwrap().is_empty());
    let ev = &h["transitions"][0]["evidence"];
    assert!(
        ev["verdict"].is_object() && ev["envelope_excerpt"]["values"].is_array(),
        "{ev}"
    );
}

fn alertmanager_bin() -> Option<PathBuf> {
    for p in ["/usr/bin/prometheus-alertmanager", "/usr/bin/alertmanager"] {
        if Path::new(p).exists() {
            return Some(PathBuf::from(p));
        }
    }
    let why = "the Alertmanager binary is not installed (apt-get install prometheus-alertmanager)";
    if std::env::var("ROTORWATCH_REQUIRE_DATA").as_deref() == Ok("1") {
        panic!("{why}; ROTORWATCH_REQUIRE_DATA=1 requires it");
    }
    eprintln!("skipping: {why}");
    None
}

#[test]
fn a_real_alertmanager_lists_the_alarm_and_sees_it_resolve() {
    let Some(am) = alertmanager_bin() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let am_port = free_port();
    let cluster_port = free_port();
    let am_cfg = dir.path().join("am.yml");
    std::fs::write(
        &am_cfg,
        "route:\n  receiver: none\nreceivers:\n  - name: none\n",
    )
    .unwrap();
    let am_child = Command::new(&am)
        .arg(format!("--config.file={}", am_cfg.display()))
        .arg(format!(
            "--storage.path={}",
            dir.path().join("am-data").display()
        ))
        .arg(format!("--web.listen-address=127.0.0.1:{am_port}"))
        .arg(format!("--cluster.listen-address=127.0.0.1:{cluster_port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    struct Kill(Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            self.0.kill().ok();
            self.0.wait().ok();
        }
    }
    let _am = Kill(am_child);
    wait_until("Alertmanager ready", Duration::from_secs(20), || {
        request(am_port, "GET", "/-/ready", &[], b"").is_some_and(|(s, _)| s == 200)
    });
    let stream = unique("am");
    let cfg = config(
        dir.path(),
        &stream,
        &format!("[alarms.alertmanager]\nurl = \"http://127.0.0.1:{am_port}\"\nresend_s = 1\n"),
    );
    let d = Daemon::start(&cfg, free_port(), &["--no-build-signatures"]);
    let mut p = publisher(&stream);
    let mut seq = 0;
    publish(&mut p, &mut seq, 16, Duration::from_millis(5), |_| 4.0);
    let firing = || -> Vec<Value> {
        let (_, v) = get_json(am_port, "/api/v2/alerts");
        v.as_array()
            .unwrap()
            .iter()
            .filter(|a| a["labels"]["alertname"] == "RotorwatchAlarm")
            .cloned()
            .collect()
    };
    wait_until("the alarm in Alertmanager", Duration::from_secs(20), || {
        firing().iter().any(|a| {
            a["labels"]["channel"] == "a"
                && a["labels"]["level"] == "alert"
                && a["labels"]["severity"] == "warning"
                && a["status"]["state"] == "active"
        })
    });
    let a = firing()
        .into_iter()
        .find(|a| a["labels"]["channel"] == "a")
        .unwrap();
    assert_eq!(a["labels"]["machine"], "m1");
    assert_eq!(a["labels"]["bearing"], "cwru-6205");
    assert_eq!(a["labels"]["rule"], "rms");
    publish(&mut p, &mut seq, 16, Duration::from_millis(5), |_| 1.0);
    wait_until(
        "the alarm resolved in Alertmanager",
        Duration::from_secs(20),
        || {
            !firing()
                .iter()
                .any(|a| a["labels"]["channel"] == "a" && a["status"]["state"] == "active")
        },
    );
    let m = request(d.port, "GET", "/metrics", &[], b"").unwrap().1;
    assert!(
        m.contains(
            "rotorwatch_notification_deliveries_total{outcome=\"delivered\",sink=\"alertmanager\"}"
        ),
        "{m}"
    );
}
