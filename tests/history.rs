//! The condition history and burst streams, end to end: `rotorwatch serve` as a separate
//! process, fed through real iceoryx2 shared memory (by this test process's publisher, or
//! by `rotorwatch publish`), its history read back over real HTTP and straight from the
//! SQLite file it writes. Every test has its own stream name, port and directory.

use rotorwatch::history::{HistoryReader, indicator_index};
use rotorwatch::ingest::frame::{FRAME_ABI_VERSION, FrameHeader};
use rotorwatch::ingest::shm::{FramePublisher, PublisherOptions};
use serde_json::Value;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod stack;

use stack::{BIN, free_port, unique, wait_until};

fn get_json(port: u16, path: &str) -> (u16, Value) {
    stack::must_get_json(port, path)
}

/// A daemon process; SIGKILLed if a test fails before it stops it.
struct Daemon {
    child: Option<Child>,
    port: u16,
    dir: tempfile::TempDir,
}

impl Daemon {
    fn start(config: &str) -> Daemon {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rotorwatch.toml");
        let config = format!(
            "data_dir = \"{}\"\n{config}",
            dir.path().join("data").display()
        );
        std::fs::write(&path, config).unwrap();
        let port = free_port();
        let child = Command::new(BIN)
            .args(["serve", "--config"])
            .arg(&path)
            .args(["--bind", &format!("127.0.0.1:{port}")])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut d = Daemon {
            child: Some(child),
            port,
            dir,
        };
        wait_until("the daemon's /healthz", Duration::from_secs(20), || {
            if let Some(c) = d.child.as_mut()
                && let Ok(Some(status)) = c.try_wait()
            {
                let mut err = String::new();
                c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
                panic!("the daemon exited with {status}: {err}");
            }
            stack::http("GET", port, "/healthz").is_some_and(|(s, _)| s == 200)
        });
        d
    }

    fn history(&self) -> PathBuf {
        self.dir.path().join("data").join("history.sqlite")
    }

    fn kill9(&mut self) {
        let mut c = self.child.take().unwrap();
        c.kill().unwrap();
        c.wait().unwrap();
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            c.kill().ok();
            c.wait().ok();
        }
    }
}

/// `n` samples per channel of a 157 Hz tone in noise, starting at stream sample `at`.
fn tone(at: u64, n: usize, channels: usize, fs: f64) -> Vec<f32> {
    let mut payload = Vec::with_capacity(n * channels);
    for c in 0..channels {
        for i in 0..n {
            let k = at as usize + i;
            let t = k as f64 / fs;
            let noise = ((k * 2_654_435_761usize + c * 97) % 1000) as f64 / 1000.0 - 0.5;
            payload.push(((std::f64::consts::TAU * 157.0 * t).sin() + noise) as f32);
        }
    }
    payload
}

fn channel_config(stream: &str, extra_stream: &str, history: &str) -> String {
    format!(
        r#"
[analysis]
window = 8192
hop = 2048
[[streams]]
name = "{stream}"
channels = 1
sample_rate_hz = 12000
max_frame_samples = 1024
{extra_stream}
[[channels]]
id = "a"
stream = "{stream}"
index = 0
bearing = "cwru-6205"
speed = {{ source = "fixed", rpm = 1800 }}
[history]
{history}
"#
    )
}

#[test]
fn bursts_through_shared_memory_are_analysed_whole_and_their_history_is_served() {
    let stream = unique("burst");
    let daemon = Daemon::start(&channel_config(
        &stream,
        "mode = \"burst\"\nburst_period_s = 0.6\nstale_after_ms = 300",
        "snapshot_every_min = 0.005",
    ));
    let mut publisher = FramePublisher::new(
        &stream,
        PublisherOptions {
            max_block: Duration::from_millis(200),
            max_frame_len: 1024,
            own_signals: true,
        },
    )
    .unwrap();
    assert!(publisher.wait_for_subscribers(1, Duration::from_secs(10)));
    // Six bursts of 3000 samples (a quarter second at 12 kHz, far short of the 8192
    // window), each as three frames, 0.6 s apart: longer than the stale time of a
    // continuous stream.
    let (fs, burst, bursts) = (12_000.0, 3000usize, 6u64);
    let (mut seq, mut at) = (0u64, 0u64);
    for b in 0..bursts {
        let t0 = Instant::now();
        for part in 0..3 {
            let n = burst / 3;
            let header = FrameHeader {
                version: FRAME_ABI_VERSION,
                channel_count: 1,
                samples_per_channel: n as u32,
                sample_rate_hz: fs,
                seq,
                first_sample_index: at,
                flags: FrameHeader::burst_flags(0, part == 0, part == 2, b as u32 + 40),
                ..FrameHeader::default()
            };
            publisher.send(&header, &tone(at, n, 1, fs)).unwrap();
            seq += 1;
            at += n as u64;
        }
        std::thread::sleep(Duration::from_millis(600).saturating_sub(t0.elapsed()));
    }
    wait_until("a report of every burst", Duration::from_secs(20), || {
        let (s, c) = get_json(daemon.port, "/api/v1/channels/a");
        s == 200 && c["report"]["window_number"].as_u64() == Some(bursts)
    });
    let (_, c) = get_json(daemon.port, "/api/v1/channels/a");
    let r = &c["report"];
    assert_eq!(
        r["window_samples"], burst as u64,
        "one burst, one block: {r}"
    );
    assert_eq!(r["first_sample_index"], (bursts - 1) * burst as u64);
    let (_, s) = get_json(daemon.port, "/api/v1/streams");
    let st = &s["streams"][0];
    assert_eq!(
        st["stale_events"], 0,
        "silence between bursts is not stale: {st}"
    );
    assert_eq!(st["gaps"], 0, "{st}");

    // The history: a trend row per burst, committed within a second or so.
    let trend = |q: &str| get_json(daemon.port, &format!("/api/v1/channels/a/trend?{q}"));
    wait_until("six trend rows", Duration::from_secs(10), || {
        let (s, t) = trend("indicator=kurtosis&points=50");
        s == 200
            && t["points"]
                .as_array()
                .is_some_and(|p| p.iter().map(|x| x["n"].as_u64().unwrap()).sum::<u64>() == bursts)
    });
    let (_, t) = trend("indicator=rms_mps2&points=2");
    let points = t["points"].as_array().unwrap();
    assert!(!points.is_empty() && points.len() <= 2, "{t}");
    for p in points {
        let (lo, mean, hi) = (
            p["min"].as_f64().unwrap(),
            p["mean"].as_f64().unwrap(),
            p["max"].as_f64().unwrap(),
        );
        assert!(lo <= mean && mean <= hi && lo > 0.3 && hi < 1.0, "{p}");
    }
    let (s, e) = trend("indicator=nope");
    assert_eq!(
        (s, e["error"]["code"].as_str()),
        (400, Some("bad_parameter"))
    );
    assert_eq!(trend("points=0").0, 400);
    assert_eq!(trend("points=5001").0, 400);
    assert_eq!(trend("since=2000&until=1000").0, 400);
    assert_eq!(trend("colour=red").0, 400);
    let (s, e) = get_json(daemon.port, "/api/v1/channels/zz/trend");
    assert_eq!(
        (s, e["error"]["code"].as_str()),
        (404, Some("unknown_channel"))
    );
    // A span with no history is an empty trend, not an error.
    let (s, t) = trend("since=0&until=1000");
    assert_eq!((s, t["points"].as_array().map(Vec::len)), (200, Some(0)));

    // Snapshots: the first burst's at least, with its spectra and its waveform whole.
    let (s, l) = get_json(daemon.port, "/api/v1/channels/a/snapshots");
    assert_eq!(s, 200, "{l}");
    let list = l["snapshots"].as_array().unwrap();
    assert!(!list.is_empty(), "{l}");
    assert_eq!(list[0]["reason"]["kind"], "periodic");
    let id = list[0]["id"].as_i64().unwrap();
    let (s, snap) = get_json(daemon.port, &format!("/api/v1/channels/a/snapshots/{id}"));
    assert_eq!(s, 200);
    assert_eq!(snap["waveform"].as_array().unwrap().len(), burst);
    let raw = snap["raw"]["values"].as_array().unwrap();
    assert!(!raw.is_empty() && raw.len() <= 1024);
    let f = snap["raw"]["frequency_hz"].as_array().unwrap();
    let top = raw
        .iter()
        .zip(f)
        .max_by(|a, b| a.0.as_f64().partial_cmp(&b.0.as_f64()).unwrap())
        .unwrap();
    assert!(
        (top.1.as_f64().unwrap() - 157.0).abs() < 5.0,
        "the tone: {top:?}"
    );
    let (s, e) = get_json(daemon.port, "/api/v1/channels/a/snapshots/999999");
    assert_eq!(
        (s, e["error"]["code"].as_str()),
        (404, Some("unknown_snapshot"))
    );
    assert_eq!(
        get_json(daemon.port, "/api/v1/channels/a/snapshots/x").0,
        400
    );
    let metrics = stack::http("GET", daemon.port, "/metrics").unwrap().1;
    assert!(
        metrics.contains("rotorwatch_history_rows_total{kind=\"trend\"} 6"),
        "{}",
        metrics
            .lines()
            .filter(|l| l.contains("history"))
            .collect::<Vec<_>>()
            .join("\n")
    );
}

/// Reports a second: a hop of 2048 samples at 12 kHz.
const REPORT_RATE: f64 = 12_000.0 / 2048.0;

/// A continuous stream of tone frames in real time from a thread of this process, until
/// dropped.
struct Feeder {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

fn publish(stream: &str) -> Feeder {
    use std::sync::atomic::{AtomicBool, Ordering};
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let name = stream.to_string();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    // The publisher is not Send: it lives on the thread that sends.
    let thread = std::thread::spawn(move || {
        let mut publisher = FramePublisher::new(
            &name,
            PublisherOptions {
                max_block: Duration::from_millis(200),
                max_frame_len: 1024,
                own_signals: false,
            },
        )
        .unwrap();
        ready_tx
            .send(publisher.wait_for_subscribers(1, Duration::from_secs(10)))
            .unwrap();
        let (fs, n) = (12_000.0, 512usize);
        let t0 = Instant::now();
        let mut seq = 0u64;
        while !s.load(Ordering::Relaxed) {
            let at = seq * n as u64;
            let header = FrameHeader {
                version: FRAME_ABI_VERSION,
                channel_count: 1,
                samples_per_channel: n as u32,
                sample_rate_hz: fs,
                seq,
                first_sample_index: at,
                ..FrameHeader::default()
            };
            if publisher.send(&header, &tone(at, n, 1, fs)).is_err() {
                return;
            }
            seq += 1;
            let due = Duration::from_secs_f64((seq * n as u64) as f64 / fs);
            std::thread::sleep(due.saturating_sub(t0.elapsed()));
        }
    });
    assert!(ready_rx.recv().unwrap(), "the daemon subscribed");
    Feeder {
        stop,
        thread: Some(thread),
    }
}

impl Drop for Feeder {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().ok();
        }
    }
}

fn trend_count(path: &Path) -> (u64, i64) {
    let r = HistoryReader::open(path).unwrap();
    let rows = r.trend_rows("a", 0, i64::MAX).unwrap();
    assert!(
        rows.iter()
            .all(|row| row.values[indicator_index("rms_mps2").unwrap()].is_finite())
    );
    (rows.len() as u64, rows.last().map_or(0, |r| r.time_ms))
}

#[test]
fn a_daemon_killed_mid_write_loses_at_most_the_last_second_of_history() {
    let stream = unique("crash");
    let mut daemon = Daemon::start(&channel_config(&stream, "", "snapshot_every_min = 0.01"));
    let publisher = publish(&stream);
    // A report every 2048 samples of the simulator's rate (several a second).
    wait_until("two seconds of reports", Duration::from_secs(30), || {
        get_json(daemon.port, "/api/v1/channels/a").1["report"]["window_number"]
            .as_u64()
            .is_some_and(|w| w >= 20)
    });
    std::thread::sleep(Duration::from_millis(1500));
    let (_, c) = get_json(daemon.port, "/api/v1/channels/a");
    let windows = c["report"]["window_number"].as_u64().unwrap();
    let last_ms = c["report"]["time_unix_ms"].as_i64().unwrap();
    daemon.kill9();
    drop(publisher);
    let (rows, newest) = trend_count(&daemon.history());
    // Every report made more than a second (and a commit's length) before the kill is in
    // the file: the reports of the last second are all that may be missing.
    let rate = REPORT_RATE;
    assert!(rows <= windows + 2, "{rows} rows of {windows} reports");
    assert!(
        newest >= last_ms - 1500,
        "the newest row ({newest}) is more than 1.5 s older than the last report ({last_ms})"
    );
    assert!(
        rows as f64 >= windows as f64 - 1.5 * rate.max(1.0) - 2.0,
        "{rows} rows of {windows} reports"
    );
    let r = HistoryReader::open(&daemon.history()).unwrap();
    let [_, _, snaps, _] = r.counts().unwrap();
    assert!(snaps >= 1, "a snapshot of the first report");
}

#[test]
fn retention_folds_and_deletes_old_history_while_the_daemon_runs() {
    let stream = unique("keep");
    // Full resolution for about one second, one-second buckets kept about four seconds.
    let daemon = Daemon::start(&channel_config(
        &stream,
        "",
        "full_resolution_h = 0.0003\naggregate_s = 1\ntrend_days = 0.00005\nsnapshot_days = 0.00005\nsnapshot_every_min = 0.005\nretention_every_s = 0.5",
    ));
    let publisher = publish(&stream);
    wait_until("ten seconds of reports", Duration::from_secs(60), || {
        get_json(daemon.port, "/api/v1/channels/a").1["report"]["window_number"]
            .as_u64()
            .is_some_and(|w| w >= 10)
    });
    let t0 = Instant::now();
    let path = daemon.history();
    let mut folded = false;
    let mut deleted = false;
    while t0.elapsed() < Duration::from_secs(30) && !(folded && deleted) {
        std::thread::sleep(Duration::from_millis(500));
        let r = HistoryReader::open(&path).unwrap();
        let [raw, agg, _, _] = r.counts().unwrap();
        let newest = r.newest_ms().unwrap().unwrap();
        let rows = r.trend_rows("a", 0, i64::MAX).unwrap();
        let oldest = rows.first().map_or(newest, |r| r.time_ms);
        folded |= agg > 0 && newest - oldest < 3_000;
        let metrics = stack::http("GET", daemon.port, "/metrics").unwrap().1;
        let windows = get_json(daemon.port, "/api/v1/channels/a").1["report"]["window_number"]
            .as_u64()
            .unwrap();
        // What is left is bounded by the spans, not by the reports made.
        deleted |= metrics.lines().any(|l| {
            l.starts_with("rotorwatch_history_retention_deleted_total") && !l.ends_with(" 0")
        }) && raw + agg < windows
            && {
                let t = get_json(
                    daemon.port,
                    &format!(
                        // A minute back in 1000 buckets of 60 ms: the first bucket with
                        // data starts within 60 ms of the oldest row that is left.
                        "/api/v1/channels/a/trend?since={}&until={}&points=1000",
                        newest - 60_000,
                        newest + 1
                    ),
                )
                .1;
                let first = t["points"][0]["time_ms"].as_i64().unwrap_or(0);
                first >= newest - 6_000
            };
    }
    drop(publisher);
    assert!(folded, "old full-resolution rows were folded into buckets");
    assert!(deleted, "rows past their age were deleted");
}
