//! Notification delivery against receivers that misbehave: `rotorwatch serve` as its own
//! process, frames through real iceoryx2 shared memory, a real SQLite file, and a webhook
//! receiver in this test whose answer to each attempt the test chooses (refusals, 410
//! Gone, an outage), so that the ids, dead letters, pauses and recovery times are those a
//! real receiver sees.

use rotorwatch::ingest::shm::FramePublisher;
use serde_json::Value;
use std::collections::{HashMap, HashSet};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

mod stack;

use stack::{BIN, Daemon, OPS_TOKEN as TOKEN, SECRET, free_port, request, unique, wait_until};

fn get_json(port: u16, path: &str) -> Value {
    stack::must_get_json(port, path).1
}

fn config(dir: &Path, stream: &str, hook_url: &str, extra: &str) -> PathBuf {
    stack::rms_limit_config(
        dir,
        stream,
        2,
        &format!(
            r#"[[alarms.webhooks]]
name = "hook"
url = "{hook_url}"
secret = "{SECRET}"
timeout_ms = 1000
{extra}"#
        ),
    )
}

fn publisher(stream: &str) -> FramePublisher {
    stack::publisher(stream, 2)
}

/// Sends `frames` frames of a tone whose amplitude steps between 1 and 4 every 12
/// frames (channel b at 0.6 of it): each step is a transition of both channels.
fn publish(p: &mut FramePublisher, seq: &mut u64, frames: u64) {
    for _ in 0..frames {
        let a = if (*seq / 12) % 2 == 1 { 4.0 } else { 1.0 };
        stack::send_tone(p, seq, 2, a);
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// One request the receiver got, and its answer.
#[derive(Debug, Clone)]
struct Hit {
    at: Instant,
    id: String,
    status: u16,
    body: String,
}

/// The answer to an attempt: given the webhook id and how many earlier attempts of that
/// id the receiver saw.
type Policy = Box<dyn FnMut(&str, usize) -> u16 + Send>;

/// A webhook receiver on loopback that answers as its policy says and records every
/// request.
struct Hook {
    hits: Arc<Mutex<Vec<Hit>>>,
    policy: Arc<Mutex<Policy>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Hook {
    fn start(port: u16, policy: Policy) -> Hook {
        let hits = Arc::new(Mutex::new(Vec::<Hit>::new()));
        let policy = Arc::new(Mutex::new(policy));
        let stop = Arc::new(AtomicBool::new(false));
        let listener = TcpListener::bind(("127.0.0.1", port)).unwrap();
        listener.set_nonblocking(true).unwrap();
        let (h, p, s) = (hits.clone(), policy.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                let Ok((conn, _)) = listener.accept() else {
                    std::thread::sleep(Duration::from_millis(2));
                    continue;
                };
                conn.set_nonblocking(false).unwrap();
                conn.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
                let mut r = BufReader::new(conn.try_clone().unwrap());
                let mut headers = HashMap::new();
                let mut line = String::new();
                if r.read_line(&mut line).is_err() {
                    continue;
                }
                loop {
                    line.clear();
                    if r.read_line(&mut line).is_err() {
                        break;
                    }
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
                let _ = r.read_exact(&mut body);
                let id = headers.get("webhook-id").cloned().unwrap_or_default();
                let seen = h.lock().unwrap().iter().filter(|x| x.id == id).count();
                let status = (p.lock().unwrap())(&id, seen);
                h.lock().unwrap().push(Hit {
                    at: Instant::now(),
                    id,
                    status,
                    body: String::from_utf8_lossy(&body).into_owned(),
                });
                let mut conn = conn;
                let _ = conn.write_all(
                    format!(
                        "HTTP/1.1 {status} X\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
                    )
                    .as_bytes(),
                );
            }
        });
        Hook {
            hits,
            policy,
            stop,
            thread: Some(thread),
        }
    }

    fn set(&self, policy: Policy) {
        *self.policy.lock().unwrap() = policy;
    }

    fn hits(&self) -> Vec<Hit> {
        self.hits.lock().unwrap().clone()
    }

    fn delivered(&self) -> Vec<String> {
        self.hits()
            .into_iter()
            .filter(|h| (200..300).contains(&h.status))
            .map(|h| h.id)
            .collect()
    }
}

impl Drop for Hook {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn notifications(port: u16) -> Value {
    get_json(port, "/api/v1/notifications")
}

fn pending(port: u16) -> usize {
    notifications(port)["pending"]
        .as_array()
        .map_or(usize::MAX, |a| a.len())
}

fn committed(port: u16) -> usize {
    get_json(port, "/api/v1/alarms/history?limit=1000")["transitions"]
        .as_array()
        .unwrap()
        .len()
}

fn metric(port: u16, line_start: &str) -> Option<f64> {
    let m = request(port, "GET", "/metrics", &[], b"").unwrap().1;
    m.lines()
        .find_map(|l| l.strip_prefix(line_start))
        .and_then(|v| v.trim().parse().ok())
}

#[test]
fn webhook_ids_are_unique_across_daemons_and_a_reset_and_kept_on_redelivery() {
    let hook_port = free_port();
    // Every id is refused with a 503 once, then taken: each delivery is a redelivery.
    let hook = Hook::start(
        hook_port,
        Box::new(|_, seen| if seen == 0 { 503 } else { 204 }),
    );
    let url = format!("http://127.0.0.1:{hook_port}/hook");
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let mut runs = 0;
    let mut run = |dir: &Path| {
        let stream = unique("ids");
        let cfg = config(dir, &stream, &url, "");
        let d = Daemon::start(&cfg, free_port(), &[]);
        let mut p = publisher(&stream);
        let mut seq = 0;
        publish(&mut p, &mut seq, 60);
        wait_until("transitions", Duration::from_secs(20), || {
            committed(d.port) >= 4
        });
        wait_until("the outbox drained", Duration::from_secs(60), || {
            pending(d.port) == 0
        });
        runs += 1;
        committed(d.port)
    };
    let mut sent = 0;
    sent += run(dirs[0].path());
    sent += run(dirs[1].path());
    // The first daemon's database is reset: the same transition ids start again.
    std::fs::remove_dir_all(dirs[0].path().join("data")).unwrap();
    sent += run(dirs[0].path());
    assert_eq!(runs, 3);
    let delivered = hook.delivered();
    let distinct: HashSet<&String> = delivered.iter().collect();
    eprintln!(
        "{} notifications from two daemons and one reset database: {} delivered, {} distinct ids",
        sent,
        delivered.len(),
        distinct.len()
    );
    assert_eq!(delivered.len(), sent, "each committed transition delivered");
    assert_eq!(
        distinct.len(),
        delivered.len(),
        "an id was delivered twice: {delivered:?}"
    );
    let hits = hook.hits();
    for id in &delivered {
        assert!(
            hits.iter().any(|h| &h.id == id && h.status == 503),
            "{id} was delivered on its retry, under the same id"
        );
    }
}

#[test]
fn a_refused_notification_is_a_dead_letter_and_the_others_flow() {
    let dir = tempfile::tempdir().unwrap();
    let hook_port = free_port();
    // The first notification is one the receiver can never take.
    let poison = Arc::new(Mutex::new(None::<String>));
    let p2 = poison.clone();
    let hook = Hook::start(
        hook_port,
        Box::new(move |id, _| {
            let mut p = p2.lock().unwrap();
            let first = p.get_or_insert_with(|| id.to_string());
            if first == id { 400 } else { 204 }
        }),
    );
    let stream = unique("poison");
    let cfg = config(
        dir.path(),
        &stream,
        &format!("http://127.0.0.1:{hook_port}/hook"),
        "",
    );
    let d = Daemon::start(&cfg, free_port(), &[]);
    let mut p = publisher(&stream);
    let mut seq = 0;
    publish(&mut p, &mut seq, 60);
    wait_until("transitions", Duration::from_secs(20), || {
        committed(d.port) >= 4
    });
    wait_until(
        "every other notification delivered",
        Duration::from_secs(30),
        || pending(d.port) == 0,
    );
    let poison = poison.lock().unwrap().clone().unwrap();
    let hits = hook.hits();
    let refused: Vec<&Hit> = hits.iter().filter(|h| h.id == poison).collect();
    assert_eq!(refused.len(), 3, "tried max_refusals times: {refused:?}");
    let n = notifications(d.port);
    let dead = n["dead_letters"].as_array().unwrap();
    assert_eq!(dead.len(), 1, "{n}");
    assert_eq!(dead[0]["message_id"], poison.as_str());
    let why = dead[0]["last_error"].as_str().unwrap();
    assert!(why.contains("refused") && why.contains("400"), "{why}");
    let total = committed(d.port);
    let delivered: HashSet<String> = hook.delivered().into_iter().collect();
    assert_eq!(delivered.len(), total - 1, "all but the refused one");
    let first_refusal = refused[0].at;
    let next = hits
        .iter()
        .find(|h| h.id != poison && h.at > first_refusal)
        .unwrap()
        .at;
    eprintln!(
        "the notification after the refused one went {:.2} s after the first refusal ({} refusals, {} others delivered)",
        (next - first_refusal).as_secs_f64(),
        refused.len(),
        delivered.len()
    );
    let m = request(d.port, "GET", "/metrics", &[], b"").unwrap().1;
    assert!(
        m.contains("rotorwatch_notification_deliveries_total{outcome=\"refused\",sink=\"hook\"} 1"),
        "{m}"
    );
}

#[test]
fn http_410_pauses_the_sink_visibly_and_a_resume_delivers_what_waited() {
    let dir = tempfile::tempdir().unwrap();
    let hook_port = free_port();
    let hook = Hook::start(hook_port, Box::new(|_, _| 410));
    // Alertmanager's place: it takes everything, and hears of the paused sink.
    let am_port = free_port();
    let am = Hook::start(am_port, Box::new(|_, _| 200));
    let stream = unique("gone");
    let cfg = config(
        dir.path(),
        &stream,
        &format!("http://127.0.0.1:{hook_port}/hook"),
        &format!("[alarms.alertmanager]\nurl = \"http://127.0.0.1:{am_port}\"\nresend_s = 600\n"),
    );
    // The sink-paused alerts Alertmanager received, as (endsAt - startsAt, sink), seconds.
    let sink_alerts = || -> Vec<(f64, String)> {
        am.hits()
            .iter()
            .filter_map(|h| serde_json::from_str::<Value>(&h.body).ok())
            .flat_map(|v| v.as_array().cloned().unwrap_or_default())
            .filter(|a| a["labels"]["alertname"] == "RotorwatchNotificationSinkPaused")
            .map(|a| {
                let t = |k: &str| {
                    a[k].as_str()
                        .and_then(|s| s.parse::<jiff::Timestamp>().ok())
                        .map_or(f64::NAN, |t| t.as_millisecond() as f64 / 1e3)
                };
                (
                    t("endsAt") - t("startsAt"),
                    a["labels"]["sink"].as_str().unwrap_or("").to_string(),
                )
            })
            .collect()
    };
    let d = Daemon::start(&cfg, free_port(), &[]);
    let mut p = publisher(&stream);
    let mut seq = 0;
    publish(&mut p, &mut seq, 36);
    let paused = |port: u16| notifications(port)["sinks"][0]["state"] == "paused";
    wait_until("the sink paused", Duration::from_secs(20), || {
        paused(d.port)
    });
    let n = notifications(d.port);
    assert_eq!(n["sinks"][0]["name"], "hook");
    assert!(
        n["sinks"][0]["reason"].as_str().unwrap().contains("410"),
        "{n}"
    );
    assert_eq!(
        metric(d.port, "rotorwatch_notification_sink_paused{sink=\"hook\"}"),
        Some(1.0)
    );
    assert!(
        d.log().contains("410 Gone: sink paused"),
        "warned: {}",
        d.log()
    );
    // An alert of its own, firing with a lease (four re-send intervals).
    wait_until(
        "Alertmanager told of the paused sink",
        Duration::from_secs(10),
        || {
            sink_alerts()
                .iter()
                .any(|(lease, sink)| sink == "hook" && *lease > 600.0)
        },
    );
    // Paused: nothing more is sent, later transitions queue, none is born dead.
    publish(&mut p, &mut seq, 36);
    wait_until("more transitions", Duration::from_secs(20), || {
        committed(d.port) >= 4
    });
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(hook.hits().len(), 1, "one attempt, then quiet");
    let n = notifications(d.port);
    assert!(n["dead_letters"].as_array().unwrap().is_empty(), "{n}");
    assert_eq!(
        n["pending"].as_array().unwrap().len(),
        committed(d.port),
        "{n}"
    );
    // The receiver is back; the API resumes the sink with the ack right only.
    hook.set(Box::new(|_, _| 204));
    let resume = "/api/v1/notifications/hook/resume";
    let (s, _) = request(d.port, "POST", resume, &[], b"").unwrap();
    assert_eq!(s, 401);
    let bearer = format!("Bearer {TOKEN}");
    let (s, b) = request(
        d.port,
        "POST",
        "/api/v1/notifications/nope/resume",
        &[("Authorization", &bearer)],
        b"",
    )
    .unwrap();
    assert_eq!(s, 404, "{b}");
    let asked = Instant::now();
    let (s, b) = request(d.port, "POST", resume, &[("Authorization", &bearer)], b"").unwrap();
    assert_eq!(s, 200, "{b}");
    assert_eq!(serde_json::from_str::<Value>(&b).unwrap()["resumed"], true);
    wait_until("what waited delivered", Duration::from_secs(20), || {
        pending(d.port) == 0
    });
    let waited = committed(d.port);
    eprintln!(
        "410: paused; {waited} notifications waited and went out {:.2} s after the resume",
        asked.elapsed().as_secs_f64()
    );
    let delivered: HashSet<String> = hook.delivered().into_iter().collect();
    assert_eq!(delivered.len(), waited);
    // ... and resolved once resumed: it ends when it is sent, not a lease (2,400 s) later.
    wait_until(
        "Alertmanager told of the resume",
        Duration::from_secs(10),
        || {
            sink_alerts()
                .last()
                .is_some_and(|(lasted, sink)| sink == "hook" && *lasted < 600.0)
        },
    );
    assert_eq!(
        metric(d.port, "rotorwatch_notification_sink_paused{sink=\"hook\"}"),
        Some(0.0)
    );
    // Paused again; resumed from the command line, in the database.
    hook.set(Box::new(|_, _| 410));
    publish(&mut p, &mut seq, 36);
    wait_until("paused again", Duration::from_secs(20), || paused(d.port));
    hook.set(Box::new(|_, _| 204));
    let out = Command::new(BIN)
        .args(["notifications", "list", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("hook\tpaused"),
        "{text}"
    );
    let out = Command::new(BIN)
        .args(["notifications", "resume", "hook", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("resumed"), "{text}");
    wait_until(
        "delivered after the CLI resume",
        Duration::from_secs(20),
        || pending(d.port) == 0,
    );
    assert_eq!(
        hook.delivered().into_iter().collect::<HashSet<_>>().len(),
        committed(d.port)
    );
    let out = Command::new(BIN)
        .args(["notifications", "resume", "nope", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "an unknown sink");
}

#[test]
fn deliveries_resume_within_seconds_of_the_receivers_return() {
    let dir = tempfile::tempdir().unwrap();
    let hook_port = free_port();
    let stream = unique("recover");
    let cfg = config(
        dir.path(),
        &stream,
        &format!("http://127.0.0.1:{hook_port}/hook"),
        "",
    );
    let d = Daemon::start(&cfg, free_port(), &[]);
    let mut p = publisher(&stream);
    let mut seq = 0;
    publish(&mut p, &mut seq, 36);
    wait_until("transitions", Duration::from_secs(20), || {
        committed(d.port) >= 2
    });
    // 20 s with nothing listening, then 25 s of 503: an uncapped doubling would by then
    // wait 16 s and more between two attempts.
    let down = Instant::now();
    std::thread::sleep(Duration::from_secs(20));
    let hook = Hook::start(hook_port, Box::new(|_, _| 503));
    let unavailable = Instant::now();
    std::thread::sleep(Duration::from_secs(25));
    hook.set(Box::new(|_, _| 204));
    let back = Instant::now();
    wait_until("the first delivery", Duration::from_secs(60), || {
        !hook.delivered().is_empty()
    });
    let hits = hook.hits();
    let tries: Vec<Instant> = hits
        .iter()
        .filter(|h| h.status == 503)
        .map(|h| h.at)
        .collect();
    let first = hits.iter().find(|h| h.status == 204).unwrap().at - back;
    let gaps: Vec<f64> = std::iter::once(unavailable)
        .chain(tries.iter().copied())
        .chain(std::iter::once(back))
        .collect::<Vec<_>>()
        .windows(2)
        .map(|w| (w[1] - w[0]).as_secs_f64())
        .collect();
    let widest = gaps.iter().copied().fold(0.0, f64::max);
    let attempts = metric(
        d.port,
        "rotorwatch_notification_deliveries_total{outcome=\"retry\",sink=\"hook\"}",
    )
    .unwrap();
    let outage = (back - down).as_secs_f64();
    eprintln!(
        "{outage:.0} s of outage ({attempts} attempts, {:.2}/s; {} answered 503, at most {widest:.2} s apart): the first delivery came {:.2} s after the receiver was back",
        attempts / outage,
        tries.len(),
        first.as_secs_f64()
    );
    assert!(tries.len() >= 3, "attempts while it answered 503: {gaps:?}");
    assert!(widest < 8.0, "attempts {gaps:?} s apart");
    assert!(
        first < Duration::from_secs(8),
        "first delivery {first:?} after the return"
    );
    assert!(attempts / outage < 1.0, "no hammering: {attempts} attempts");
    wait_until("drained", Duration::from_secs(30), || pending(d.port) == 0);
}

#[test]
fn secrets_in_webhook_urls_and_the_data_dir_are_not_shown() {
    let dir = tempfile::tempdir().unwrap();
    let closed = free_port();
    let stream = unique("redact");
    let cfg = config(
        dir.path(),
        &stream,
        &format!("http://user:PASSWORD@127.0.0.1:{closed}/hooks/PATHTOKEN?token=QUERYTOKEN"),
        "",
    );
    let d = Daemon::start(&cfg, free_port(), &[]);
    let mut p = publisher(&stream);
    let mut seq = 0;
    publish(&mut p, &mut seq, 36);
    wait_until("a failed attempt", Duration::from_secs(20), || {
        notifications(d.port)["pending"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r["attempts"].as_i64().unwrap_or(0) >= 1)
    });
    let body = request(d.port, "GET", "/api/v1/notifications", &[], b"")
        .unwrap()
        .1;
    for secret in ["PASSWORD", "PATHTOKEN", "QUERYTOKEN"] {
        assert!(!body.contains(secret), "{secret} shown: {body}");
    }
    assert!(body.contains("last_error"), "{body}");
    let data_dir = dir.path().join("data").display().to_string();
    for path in ["/api/v1/channels", "/api/v1/channels/a"] {
        let body = request(d.port, "GET", path, &[], b"").unwrap().1;
        assert!(!body.contains(&data_dir), "{path} shows {data_dir}: {body}");
    }
    let report = get_json(d.port, "/api/v1/channels/a");
    assert!(
        report["report"]["signature_match"]["unavailable"]
            .as_str()
            .is_some_and(|r| r.contains("<data_dir>/signatures.json")),
        "{report}"
    );
}
