//! `rotorwatch serve` as a separate process, fed through real iceoryx2 shared memory by a
//! second process (`rotorwatch publish`) or by this test process (the library's
//! publisher, for the malformed frames), and read over real HTTP.
//!
//! Every test has its own stream name and port, so parallel tests never meet. The CWRU
//! record is read from `$ROTORWATCH_DATA` (default `../shared/data`); without it a test
//! says why and passes, with `ROTORWATCH_REQUIRE_DATA=1` it fails.

mod common;
use common::data;
use rotorwatch::ingest::frame::{FRAME_ABI_VERSION, FrameHeader, Reject};
use rotorwatch::ingest::shm::{FramePublisher, PublisherOptions};
use serde_json::Value;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod stack;

use stack::{BIN, free_port, unique, wait_until};

fn get(port: u16, path: &str) -> Option<(u16, String)> {
    stack::http("GET", port, path)
}

fn get_json(port: u16, path: &str) -> (u16, Value) {
    stack::must_get_json(port, path)
}

/// The value of the metric line `name{labels}` (labels in any order, all given ones
/// present), summed over matching series.
fn metric(text: &str, name: &str, labels: &[(&str, &str)]) -> Option<f64> {
    let mut found = None;
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let Some((series, value)) = line.rsplit_once(' ') else {
            continue;
        };
        let (n, l) = series.split_once('{').unwrap_or((series, ""));
        if n != name {
            continue;
        }
        if labels
            .iter()
            .all(|(k, v)| l.contains(&format!("{k}=\"{v}\"")))
        {
            *found.get_or_insert(0.0) += value.parse::<f64>().unwrap();
        }
    }
    found
}

/// A daemon process; SIGKILLed if a test fails before it stops it.
struct Daemon {
    child: Option<Child>,
    port: u16,
    _dir: tempfile::TempDir,
}

impl Daemon {
    fn start(config: &str) -> Daemon {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rotorwatch.toml");
        // Each daemon keeps its state (the alarm database) in its own directory.
        let config = format!(
            "data_dir = \"{}\"\n{config}",
            dir.path().join("data").display()
        );
        std::fs::write(&path, config).unwrap();
        let port = free_port();
        let child = Command::new(BIN)
            .args(["serve", "--no-build-signatures", "--config"])
            .arg(&path)
            .args(["--bind", &format!("127.0.0.1:{port}")])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut d = Daemon {
            child: Some(child),
            port,
            _dir: dir,
        };
        wait_until("the daemon's /healthz", Duration::from_secs(20), || {
            if let Some(c) = d.child.as_mut()
                && let Ok(Some(status)) = c.try_wait()
            {
                let mut err = String::new();
                c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
                panic!("the daemon exited with {status}: {err}");
            }
            get(port, "/healthz").is_some_and(|(s, _)| s == 200)
        });
        d
    }

    fn metrics(&self) -> String {
        get(self.port, "/metrics").expect("GET /metrics").1
    }

    fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }

    /// SIGTERM, then the exit status and stderr.
    fn terminate(mut self, deadline: Duration) -> (bool, String) {
        let mut child = self.child.take().unwrap();
        let ok = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -TERM failed");
        let t0 = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if t0.elapsed() > deadline {
                child.kill().ok();
                panic!("the daemon did not stop within {deadline:?} of SIGTERM");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut err = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        (status.success(), err)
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

/// The shaft speed of a record from its data set's manifest.
fn manifest_rpm(path: &Path) -> f64 {
    let manifest = path.parent().unwrap().join("manifest.csv");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let name = path.file_name().unwrap().to_str().unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "rpm").unwrap();
    let line = text
        .lines()
        .find(|l| l.split(',').next() == Some(name))
        .unwrap_or_else(|| panic!("{name} not in {}", manifest.display()));
    line.split(',').nth(col).unwrap().parse().unwrap()
}

#[test]
fn a_cwru_inner_race_record_published_by_another_process_is_diagnosed_and_counted() {
    let Some(path) = data("cwru/105.mat") else {
        return;
    };
    let rpm = manifest_rpm(&path);
    let stream = unique("cwru");
    let daemon = Daemon::start(&format!(
        r#"
[analysis]
window = 65536
hop = 16384
[[streams]]
name = "{stream}"
channels = 3
sample_rate_hz = 12000
max_frame_samples = 1024
[[channels]]
id = "de"
stream = "{stream}"
index = 0
machine = "cwru-rig"
bearing = "cwru-6205"
unit = "g"
speed = {{ source = "fixed", rpm = {rpm} }}
"#
    ));
    let (status, ready) = get_json(daemon.port, "/readyz");
    assert_eq!(status, 503, "not ready before any frame: {ready}");
    let out = Command::new(BIN)
        .args(["publish", "--stream", &stream, "--file"])
        .arg(&path)
        .args([
            "--fs",
            "12000",
            "--rate",
            "realtime",
            "--frame-samples",
            "1024",
            "--wait-for-subscriber",
            "10",
            "--json",
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let published: Value = serde_json::from_slice(&out.stdout).unwrap();
    let frames = published["frames"].as_f64().unwrap();
    let samples = published["samples_per_channel"].as_f64().unwrap();
    assert_eq!(published["dropped_deliveries"], 0);
    // The last window ends at the last sample published. At real time the window of the
    // last hop is cut before the record's tail arrives, so only the window the daemon cuts
    // once the stream has gone quiet can end there.
    wait_until(
        "the window at the end of the record",
        Duration::from_secs(30),
        || {
            let (_, c) = get_json(daemon.port, "/api/v1/channels/de");
            c["report"]["first_sample_index"].as_f64() == Some(samples - 65_536.0)
        },
    );
    let (status, c) = get_json(daemon.port, "/api/v1/channels/de");
    assert_eq!(status, 200);
    let r = &c["report"];
    assert_eq!(
        r["verdict"]["class"], "inner_race",
        "{}",
        r["verdict"]["summary"]
    );
    assert_eq!(r["shaft_rpm"].as_f64(), Some(rpm));
    assert!(
        r["stats"]["rms_mps2"].as_f64().unwrap() > 0.5,
        "g scaled to m/s²: {r}"
    );
    let m = daemon.metrics();
    let s = [("stream", stream.as_str())];
    assert_eq!(
        metric(&m, "rotorwatch_frames_received_total", &s),
        Some(frames)
    );
    assert_eq!(
        metric(&m, "rotorwatch_samples_received_total", &s),
        Some(samples)
    );
    assert_eq!(metric(&m, "rotorwatch_sequence_gaps_total", &s), Some(0.0));
    assert_eq!(metric(&m, "rotorwatch_frames_missed_total", &s), Some(0.0));
    assert_eq!(
        metric(&m, "rotorwatch_frames_rejected_total", &s),
        Some(0.0)
    );
    let ch = [("channel", "de")];
    assert_eq!(
        metric(
            &m,
            "rotorwatch_verdict_class",
            &[("channel", "de"), ("class", "inner_race")]
        ),
        Some(1.0)
    );
    assert!(
        metric(
            &m,
            "rotorwatch_defect_line_snr_decibels",
            &[("channel", "de"), ("defect", "bpfi")]
        )
        .unwrap()
            > 6.0
    );
    assert!(metric(&m, "rotorwatch_windows_analyzed_total", &ch).unwrap() >= 1.0);
    assert!(metric(&m, "rotorwatch_window_processing_seconds_count", &[]).unwrap() >= 1.0);
    let (status, _) = get_json(daemon.port, "/readyz");
    assert_eq!(status, 200);

    // The spectra with their markers, and the errors of the API.
    let (status, sp) = get_json(daemon.port, "/api/v1/channels/de/spectrum?kind=envelope");
    assert_eq!(status, 200);
    let n = sp["values"].as_array().unwrap().len();
    assert!(n > 100 && n <= 4096 && sp["frequency_hz"].as_array().unwrap().len() == n);
    let bpfi = rpm / 60.0 * 5.4152;
    assert!(
        sp["markers"].as_array().unwrap().iter().any(|m| m["label"] == "BPFI"
            && (m["hz"].as_f64().unwrap() - bpfi).abs() < 0.01 * bpfi),
        "{}",
        sp["markers"]
    );
    // The raw spectrum is formed on request from the newest window in the ring: with the
    // record over, the window of the last report.
    let (status, sp) = get_json(daemon.port, "/api/v1/channels/de/spectrum");
    assert_eq!((status, sp["kind"].as_str()), (200, Some("raw")));
    assert_eq!(sp["first_sample_index"].as_f64(), Some(samples - 65_536.0));
    assert_eq!(sp["window_number"], r["window_number"]);
    let fs = r["sample_rate_hz"].as_f64().unwrap();
    assert!((sp["resolution_hz"].as_f64().unwrap() - fs / 65_536.0).abs() < 1e-9);
    let amplitudes: Vec<f64> = sp["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let top = amplitudes.iter().cloned().fold(0.0, f64::max);
    let peak = r["stats"]["peak_mps2"].as_f64().unwrap();
    assert!(
        amplitudes.len() <= 4096 && top > 0.0 && top <= peak,
        "{} points, largest amplitude {top} m/s² against the peak {peak} m/s²",
        amplitudes.len()
    );
    for (path, code, what) in [
        ("/api/v1/channels/nope", 404, "unknown_channel"),
        ("/api/v1/channels/nope/spectrum", 404, "unknown_channel"),
        (
            "/api/v1/channels/de/spectrum?kind=cepstrum",
            400,
            "bad_parameter",
        ),
        (
            "/api/v1/channels/de/spectrum?harmonics=0",
            400,
            "bad_parameter",
        ),
        (
            "/api/v1/channels/de/spectrum?colour=red",
            400,
            "bad_parameter",
        ),
        ("/api/v2/nothing", 404, "not_found"),
    ] {
        let (status, e) = get_json(daemon.port, path);
        assert_eq!(
            (status, e["error"]["code"].as_str()),
            (code, Some(what)),
            "{path}: {e}"
        );
    }
    let (status, api) = get_json(daemon.port, "/api/v1/openapi.json");
    assert_eq!(status, 200);
    assert!(api["paths"]["/api/v1/channels/{id}/spectrum"].is_object());

    let (ok, log) = daemon.terminate(Duration::from_secs(15));
    assert!(ok, "exit status after SIGTERM: {log}");
    assert!(
        log.contains("shutting down") && log.contains("stopped"),
        "{log}"
    );
}

fn tone_frame(seq: u64, n: usize, channels: usize, fs: f64) -> (FrameHeader, Vec<f32>) {
    let mut payload = Vec::with_capacity(n * channels);
    for c in 0..channels {
        for i in 0..n {
            let t = (seq as usize * n + i) as f64 / fs;
            let noise = (((seq as usize * n + i) * 2_654_435_761usize + c * 97) % 1000) as f64
                / 1000.0
                - 0.5;
            payload.push(((std::f64::consts::TAU * 157.0 * t).sin() + noise) as f32);
        }
    }
    let header = FrameHeader {
        version: FRAME_ABI_VERSION,
        channel_count: channels as u32,
        samples_per_channel: n as u32,
        sample_rate_hz: fs,
        seq,
        first_sample_index: seq * n as u64,
        ..FrameHeader::default()
    };
    (header, payload)
}

#[test]
fn every_malformed_frame_is_rejected_by_reason_and_the_good_ones_after_it_are_served() {
    let stream = unique("bad");
    let daemon = Daemon::start(&format!(
        r#"
[analysis]
window = 8192
hop = 2048
[[streams]]
name = "{stream}"
channels = 2
max_frame_samples = 1024
[[channels]]
id = "a"
stream = "{stream}"
index = 0
bearing = "cwru-6205"
speed = {{ source = "fixed", rpm = 1800 }}
[[channels]]
id = "b"
stream = "{stream}"
index = 1
bearing = "cwru-6205"
speed = {{ source = "fixed", rpm = 1800 }}
"#
    ));
    let mut publisher = FramePublisher::new(
        &stream,
        PublisherOptions {
            max_block: Duration::from_millis(200),
            max_frame_len: 4 * 1024,
            own_signals: true,
        },
    )
    .unwrap();
    assert!(publisher.wait_for_subscribers(1, Duration::from_secs(10)));
    let (n, fs) = (1024, 12_000.0);
    let mut seq = 0;
    let mut good = 0u64;
    let mut send_good = |publisher: &mut FramePublisher, seq: &mut u64, k: usize| {
        for _ in 0..k {
            let (h, p) = tone_frame(*seq, n, 2, fs);
            publisher.send(&h, &p).unwrap();
            *seq += 1;
            good += 1;
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    send_good(&mut publisher, &mut seq, 12);
    wait_until("the first windows", Duration::from_secs(20), || {
        let (_, c) = get_json(daemon.port, "/api/v1/channels/a");
        c["windows"].as_u64().unwrap_or(0) >= 1
    });
    let windows_before = get_json(daemon.port, "/api/v1/channels/a").1["windows"]
        .as_u64()
        .unwrap();
    // Each kind of malformed frame, with the reason it must be counted under. Every one
    // but the wrong-version frame (whose header cannot be trusted at all) moves the
    // sequence on, so the good frames after them continue without a gap.
    let mut bad: Vec<(Reject, FrameHeader, Vec<f32>)> = Vec::new();
    let (h3, p3) = tone_frame(seq, n, 3, fs);
    bad.push((Reject::ChannelCount, h3, p3));
    let (h, p) = tone_frame(seq + 1, n, 2, fs);
    bad.push((
        Reject::Length,
        FrameHeader {
            samples_per_channel: 1000,
            ..h
        },
        p,
    ));
    let (h, p) = tone_frame(seq + 2, n, 2, fs);
    bad.push((
        Reject::SampleRateInvalid,
        FrameHeader {
            sample_rate_hz: 0.0,
            ..h
        },
        p,
    ));
    let (h, p) = tone_frame(seq + 3, n, 2, fs);
    bad.push((
        Reject::SampleRateChanged,
        FrameHeader {
            sample_rate_hz: 24_000.0,
            ..h
        },
        p,
    ));
    let (h, mut p) = tone_frame(seq + 4, n, 2, fs);
    p[100] = f32::NAN;
    bad.push((Reject::NonFinite, h, p));
    let (h, mut p) = tone_frame(seq + 5, n, 2, fs);
    p[n + 7] = f32::INFINITY;
    bad.push((Reject::NonFinite, h, p));
    let (h, p) = tone_frame(seq + 6, n, 2, fs);
    bad.push((Reject::SeqBackwards, FrameHeader { seq: 3, ..h }, p));
    let (h, p) = tone_frame(seq + 6, n, 2, fs);
    bad.push((Reject::Version, FrameHeader { version: 2, ..h }, p));
    for (_, h, p) in &bad {
        publisher.send(h, p).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    seq += 6;
    send_good(&mut publisher, &mut seq, 12);
    let s = stream.as_str();
    wait_until("every good frame counted", Duration::from_secs(20), || {
        metric(
            &daemon.metrics(),
            "rotorwatch_frames_received_total",
            &[("stream", s)],
        ) == Some(good as f64)
    });
    let m = daemon.metrics();
    for r in Reject::ALL {
        let want = bad.iter().filter(|(why, _, _)| *why == r).count() as f64;
        assert_eq!(
            metric(
                &m,
                "rotorwatch_frames_rejected_total",
                &[("stream", s), ("reason", r.name())]
            ),
            Some(want),
            "reason {}",
            r.name()
        );
    }
    assert_eq!(
        metric(&m, "rotorwatch_sequence_gaps_total", &[("stream", s)]),
        Some(0.0)
    );
    wait_until(
        "windows from the frames after the bad ones",
        Duration::from_secs(20),
        || {
            let (_, c) = get_json(daemon.port, "/api/v1/channels/a");
            c["windows"].as_u64().unwrap_or(0) > windows_before
        },
    );
    let (_, streams) = get_json(daemon.port, "/api/v1/streams");
    assert_eq!(streams["streams"][0]["rejected_total"], bad.len());
    assert_eq!(get(daemon.port, "/healthz").unwrap().0, 200);
}

#[test]
fn a_publisher_killed_with_sigkill_makes_the_stream_stale_and_a_new_one_recovers_it() {
    let Some(path) = data("cwru/105.mat") else {
        return;
    };
    let stream = unique("kill");
    let daemon = Daemon::start(&format!(
        r#"
[analysis]
window = 16384
hop = 4096
[[streams]]
name = "{stream}"
channels = 1
sample_rate_hz = 12000
max_frame_samples = 1024
stale_after_ms = 300
[[channels]]
id = "de"
stream = "{stream}"
index = 0
bearing = "cwru-6205"
unit = "g"
speed = {{ source = "fixed", rpm = 1797 }}
"#
    ));
    let publish = || {
        Command::new(BIN)
            .args(["publish", "--stream", &stream, "--file"])
            .arg(&path)
            .args(["--channel", "DE", "--fs", "12000", "--loop", "--quiet"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let windows = || {
        get_json(daemon.port, "/api/v1/channels/de").1["windows"]
            .as_u64()
            .unwrap()
    };
    let stale = || get_json(daemon.port, "/api/v1/channels/de").1["stream"]["stale"] == true;
    let mut first = publish();
    wait_until(
        "windows from the first publisher",
        Duration::from_secs(20),
        || windows() >= 2,
    );
    assert!(!stale());
    let killed = Command::new("kill")
        .args(["-KILL", &first.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    first.wait().unwrap();
    wait_until("the stream reported stale", Duration::from_secs(10), stale);
    let s = stream.as_str();
    assert_eq!(
        metric(
            &daemon.metrics(),
            "rotorwatch_stream_stale",
            &[("stream", s)]
        ),
        Some(1.0)
    );
    let before = windows();
    let mut second = publish();
    wait_until("the stream recovered", Duration::from_secs(20), || !stale());
    wait_until("new windows", Duration::from_secs(20), || {
        windows() > before + 1
    });
    let m = daemon.metrics();
    assert_eq!(
        metric(&m, "rotorwatch_stream_stale", &[("stream", s)]),
        Some(0.0)
    );
    assert!(metric(&m, "rotorwatch_publisher_restarts_total", &[("stream", s)]).unwrap() >= 1.0);
    assert!(metric(&m, "rotorwatch_stream_stale_events_total", &[("stream", s)]).unwrap() >= 1.0);
    let pid = daemon.pid();
    second.kill().ok();
    second.wait().ok();
    let (ok, log) = daemon.terminate(Duration::from_secs(15));
    assert!(ok, "daemon {pid}: {log}");
    assert!(
        log.contains("stream stale") && log.contains("stream recovered"),
        "{log}"
    );
}

#[test]
fn check_config_lists_every_problem_and_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(
        &path,
        r#"
[analysis]
window = 1000
[[streams]]
name = "s 1"
channels = 1
[[channels]]
id = "x"
stream = "s2"
index = 0
bearing = "nope"
speed = { source = "fixed", rpm = 0 }
"#,
    )
    .unwrap();
    let out = Command::new(BIN)
        .arg("check-config")
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    for p in [
        "analysis.window",
        "streams[0].name",
        "channels[0].stream",
        "channels[0].bearing",
        "channels[0].speed.rpm",
    ] {
        assert!(err.contains(p), "{p} missing from: {err}");
    }
    // The same file stops `serve` before anything starts.
    let out = Command::new(BIN)
        .args(["serve", "--no-build-signatures", "--config"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    // A file that is missing, not a file, or not UTF-8 is a configuration error too:
    // exit 2, so that systemd's RestartPreventExitStatus=2 does not restart in a loop.
    let latin1 = dir.path().join("latin1.toml");
    std::fs::write(&latin1, b"data_dir = \"/var/lib/r\xf6torwatch\"\n").unwrap();
    for (file, says) in [
        (PathBuf::from("/no/such/file.toml"), "/no/such/file.toml"),
        (dir.path().to_path_buf(), "cannot read the config file"),
        (latin1, "not UTF-8"),
    ] {
        for cmd in [&["check-config"][..], &["serve", "--config"][..]] {
            let out = Command::new(BIN).args(cmd).arg(&file).output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(
                out.status.code(),
                Some(2),
                "{cmd:?} {}: {err}",
                file.display()
            );
            assert!(err.contains(says), "{err}");
        }
    }
}

#[test]
fn check_config_bounds_every_duration_and_token() {
    let dir = tempfile::tempdir().unwrap();
    let base = r#"
[[streams]]
name = "s1"
channels = 1
[[channels]]
id = "x"
stream = "s1"
index = 0
bearing = "cwru-6205"
speed = { source = "fixed", rpm = 1800 }
"#;
    let check = |extra: &str, env: &[(&str, &str)]| {
        let path = dir.path().join("c.toml");
        std::fs::write(&path, format!("{base}{extra}")).unwrap();
        let out = Command::new(BIN)
            .arg("check-config")
            .arg(&path)
            .env_remove("ROTORWATCH_API_TOKEN")
            .envs(env.iter().copied())
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    assert_eq!(check("", &[]).0, Some(0));
    for (extra, key) in [
        (
            "[alarms.alertmanager]\nurl = \"http://127.0.0.1:9093\"\nresend_s = 4611686018427387904\n",
            "alarms.alertmanager.resend_s",
        ),
        (
            "[alarms.alertmanager]\nurl = \"http://127.0.0.1:9093\"\nmax_age_s = 18446744073709551615\n",
            "alarms.alertmanager.max_age_s",
        ),
        (
            "[[alarms.webhooks]]\nname = \"h\"\nurl = \"http://127.0.0.1:1/\"\nsecret = \"s\"\nmax_age_s = 18446744073709551000\n",
            "alarms.webhooks[0].max_age_s",
        ),
        (
            "[[alarms.webhooks]]\nname = \"h\"\nurl = \"http://127.0.0.1:1/\"\nsecret = \"s\"\ntimeout_ms = 18446744073709551000\n",
            "alarms.webhooks[0].timeout_ms",
        ),
        ("[alarms]\nretain_days = 0\n", "alarms.retain_days"),
    ] {
        let (code, err) = check(extra, &[]);
        assert_eq!(code, Some(2), "{extra}: {err}");
        assert!(err.contains(key), "{key} missing from: {err}");
    }
    let env_token =
        "[[alarms.tokens]]\nname = \"ops\"\ntoken_env = \"RW_TEST_TOKEN\"\nrights = [\"ack\"]\n";
    let (code, err) = check(env_token, &[("RW_TEST_TOKEN", "x")]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("alarms.tokens[0].token") && err.contains("RW_TEST_TOKEN"),
        "{err}"
    );
    assert_eq!(
        check(env_token, &[("RW_TEST_TOKEN", "a-long-enough-token-1")]).0,
        Some(0)
    );
    let (code, err) = check("", &[("ROTORWATCH_API_TOKEN", "short")]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("ROTORWATCH_API_TOKEN"), "{err}");
    // The daemon refuses a short token from the environment before it starts.
    let path = dir.path().join("c.toml");
    std::fs::write(&path, format!("{base}{env_token}")).unwrap();
    let out = Command::new(BIN)
        .args(["serve", "--config"])
        .arg(&path)
        .env("RW_TEST_TOKEN", "x")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(BIN)
        .args(["serve", "--config"])
        .arg(&path)
        .env_remove("RW_TEST_TOKEN")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "a token variable not set");
}

/// (method, path) of every operation of the OpenAPI document.
fn documented_operations(doc: &Value) -> std::collections::BTreeSet<(String, String)> {
    let methods = [
        "get", "put", "post", "delete", "options", "head", "patch", "trace",
    ];
    doc["paths"]
        .as_object()
        .expect("paths")
        .iter()
        .flat_map(|(path, item)| {
            methods
                .iter()
                .filter(|m| item.get(**m).is_some())
                .map(|m| (m.to_string(), path.clone()))
                .collect::<Vec<_>>()
        })
        .collect()
}

#[test]
fn the_openapi_document_lists_every_served_route_and_no_other() {
    let doc: Value = serde_json::from_str(include_str!("../src/http/openapi.json"))
        .expect("src/http/openapi.json is JSON");
    let documented = documented_operations(&doc);
    let served: std::collections::BTreeSet<(String, String)> = rotorwatch::http::ROUTES
        .iter()
        .chain(rotorwatch::http::history::ROUTES)
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    let undocumented: Vec<_> = served.difference(&documented).collect();
    let unserved: Vec<_> = documented.difference(&served).collect();
    assert!(
        undocumented.is_empty(),
        "served but missing from src/http/openapi.json: {undocumented:?}"
    );
    assert!(
        unserved.is_empty(),
        "in src/http/openapi.json but not served: {unserved:?}"
    );

    // ROUTES is what the router serves: each answers on a running daemon (an error of its
    // own at worst, never the fallback's not_found nor a 405), and the daemon serves the
    // document of the file.
    let demo = stack::Demo::start(3600.0);
    for (method, path) in rotorwatch::http::ROUTES {
        let p = path.replace("{id}", "demo-healthy");
        let (status, body) = stack::http(&method.to_uppercase(), demo.port, &p)
            .unwrap_or_else(|| panic!("{method} {p}: no answer"));
        let code = serde_json::from_str::<Value>(&body)
            .ok()
            .and_then(|v| v["error"]["code"].as_str().map(String::from));
        assert!(
            status != 405 && code.as_deref() != Some("not_found"),
            "{method} {p}: {status} {body}"
        );
    }
    let (status, body) = stack::http("GET", demo.port, "/api/v1/not-a-route").unwrap();
    assert_eq!(status, 404, "{body}");
    let (status, served_doc) = stack::must_get_json(demo.port, "/api/v1/openapi.json");
    assert_eq!((status, &served_doc), (200, &doc));
}

/// `rotorwatch serve` with `args`, its stderr in `log`.
fn spawn_serve(args: &[&str], log: &Path, dir: &Path) -> Child {
    Command::new(BIN)
        .arg("serve")
        .args(args)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        self.0.kill().ok();
        self.0.wait().ok();
    }
}

#[test]
fn the_daemon_builds_the_library_it_lacks_in_the_background_and_matches_from_then_on() {
    let Some(path) = data("cwru/130.mat") else {
        return;
    };
    let rpm = manifest_rpm(&path);
    let dir = tempfile::tempdir().unwrap();
    let stream = unique("sigbuild");
    let cfg = dir.path().join("rotorwatch.toml");
    // Two grid speeds around the record's: 14 entries.
    std::fs::write(
        &cfg,
        format!(
            r#"data_dir = "{data}"
[analysis]
window = 65536
hop = 16384
[signatures]
rpm_from = 1750.0
rpm_to = 1800.0
rpm_step = 50.0
[[streams]]
name = "{stream}"
channels = 3
sample_rate_hz = 12000
max_frame_samples = 1024
[[channels]]
id = "de"
stream = "{stream}"
index = 0
machine = "cwru-rig"
bearing = "cwru-6205"
unit = "g"
speed = {{ source = "fixed", rpm = {rpm} }}
"#,
            data = dir.path().join("data").display()
        ),
    )
    .unwrap();
    let port = free_port();
    let log = dir.path().join("serve.log");
    let bind = format!("127.0.0.1:{port}");
    let cfg_s = cfg.to_str().unwrap();
    let child = KillOnDrop(spawn_serve(
        &["--config", cfg_s, "--bind", &bind],
        &log,
        dir.path(),
    ));
    let metric_of = |name: &str| -> Option<f64> {
        let (_, text) = get(port, "/metrics")?;
        metric(&text, name, &[])
    };
    wait_until(
        "the background build to finish",
        Duration::from_secs(180),
        || {
            metric_of("rotorwatch_signature_build_pending_entries") == Some(0.0)
                && metric_of("rotorwatch_signature_build_entries_total") == Some(14.0)
        },
    );
    let said = std::fs::read_to_string(&log).unwrap();
    assert!(
        said.contains("building what it lacks in the background"),
        "{said}"
    );
    assert!(said.contains("signature library built"), "{said}");
    let out = Command::new(BIN)
        .args(["publish", "--stream", &stream, "--file"])
        .arg(&path)
        .args(["--fs", "12000", "--rate", "max", "--frame-samples", "1024"])
        .args(["--wait-for-subscriber", "10", "--quiet"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    wait_until("a matched report", Duration::from_secs(60), || {
        let (_, c) = get_json(port, "/api/v1/channels/de");
        c["report"]["signature_match"]["available"] == true
    });
    drop(child);

    // The hint in the log does beforehand what the daemon did: every entry is there.
    let hint = {
        let lead = "to build it beforehand: `";
        let at = said
            .find(lead)
            .unwrap_or_else(|| panic!("no hint in:\n{said}"))
            + lead.len();
        said[at..at + said[at..].find('`').unwrap()].to_string()
    };
    assert_eq!(
        hint,
        format!("rotorwatch signatures build --config {cfg_s}")
    );
    let words: Vec<&str> = hint.split_whitespace().collect();
    let out = Command::new(BIN)
        .args(&words[1..])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let printed = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(printed.contains("0 simulated, 14 reused"), "{printed}");

    // Started again, the daemon finds the library complete and builds nothing.
    let log2 = dir.path().join("serve2.log");
    let port2 = free_port();
    let bind2 = format!("127.0.0.1:{port2}");
    let _again = KillOnDrop(spawn_serve(
        &["--config", cfg_s, "--bind", &bind2],
        &log2,
        dir.path(),
    ));
    wait_until(
        "the restarted daemon's /metrics",
        Duration::from_secs(20),
        || get(port2, "/metrics").is_some_and(|(s, _)| s == 200),
    );
    let said = std::fs::read_to_string(&log2).unwrap();
    assert!(said.contains("signature library loaded"), "{said}");
    let (_, text) = get(port2, "/metrics").unwrap();
    assert_eq!(
        metric(&text, "rotorwatch_signature_build_entries_total", &[]),
        Some(0.0)
    );
}

#[test]
fn the_demo_builds_its_library_without_calling_it_missing() {
    let demo = stack::Demo::start(3600.0);
    wait_until("the demo's library", Duration::from_secs(120), || {
        demo.log().contains("signature library built")
    });
    let log = demo.log();
    for line in log.lines().filter(|l| l.contains("WARN")) {
        assert!(
            !line.contains("signature") && !line.contains("build one"),
            "the demo warns while it builds its own library: {line}"
        );
    }
    wait_until(
        "a matched report of demo-ball",
        Duration::from_secs(60),
        || {
            let (_, c) = get_json(demo.port, "/api/v1/channels/demo-ball");
            c["report"]["signature_match"]["available"] == true
        },
    );
}

#[test]
fn the_demo_stream_keeps_its_name_and_a_second_demo_on_it_refuses_to_start() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let bind = format!("127.0.0.1:{port}");
    let log = dir.path().join("demo.log");
    let _first = KillOnDrop(spawn_serve(&["--demo", "--bind", &bind], &log, dir.path()));
    wait_until("the demo's frames", Duration::from_secs(60), || {
        get(port, "/metrics").is_some_and(|(_, m)| {
            metric(
                &m,
                "rotorwatch_frames_received_total",
                &[("stream", "demo")],
            )
            .is_some_and(|n| n > 0.0)
        })
    });
    let (_, streams) = get_json(port, "/api/v1/streams");
    assert_eq!(streams["streams"][0]["stream"], "demo", "{streams}");
    // Transitions of every channel and rule are there from the start, at 0, and the
    // limits of the ISO 20816 rule (group 2, rigid) are exported in m/s.
    let (_, m) = get(port, "/metrics").unwrap();
    for channel in ["demo-healthy", "demo-ball"] {
        for to in ["ok", "alert", "danger", "sensor_fault"] {
            assert!(
                metric(
                    &m,
                    "rotorwatch_alarm_transitions_total",
                    &[
                        ("channel", channel),
                        ("rule", "bearing-verdict"),
                        ("to", to)
                    ]
                )
                .is_some(),
                "no transitions series of {channel} to {to}"
            );
        }
        for (level, v) in [("zone_b", 0.0014), ("alert", 0.0028), ("danger", 0.0045)] {
            let got = metric(
                &m,
                "rotorwatch_alarm_limit",
                &[("channel", channel), ("kind", "iso20816"), ("level", level)],
            );
            assert!(
                got.is_some_and(|g| (g - v).abs() < 1e-12),
                "{channel} {level}: {got:?}"
            );
        }
    }
    // The window indicators, under their names, once a window is analysed.
    wait_until(
        "an analysed window of demo-ball",
        Duration::from_secs(60),
        || {
            get(port, "/metrics").is_some_and(|(_, m)| {
                metric(&m, "rotorwatch_kurtosis", &[("channel", "demo-ball")]).is_some()
                    && metric(&m, "rotorwatch_crest_factor", &[("channel", "demo-ball")]).is_some()
            })
        },
    );

    let log2 = dir.path().join("demo2.log");
    let mut second = spawn_serve(
        &["--demo", "--bind", &format!("127.0.0.1:{}", free_port())],
        &log2,
        dir.path(),
    );
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = second.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            second.kill().ok();
            panic!("a second demo on the stream demo kept running");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let said = std::fs::read_to_string(&log2).unwrap();
    assert!(!status.success());
    assert!(said.contains("--demo-stream"), "{said}");
}
