//! What the daemon's process tests share (serve, alarms, deployment, viewer): the
//! external programs they need, a `rotorwatch serve --demo` child process on a free
//! loopback port, unique names and ports, polling, and a plain HTTP/1.1 client (the tests
//! need no HTTP crate for a few requests on loopback).

#![allow(dead_code)]

use serde_json::Value;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The daemon under test, built by cargo for this test run.
pub const BIN: &str = env!("CARGO_BIN_EXE_rotorwatch");

/// The repository root.
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The program `name` on PATH (or under /usr/sbin, /sbin), or `None` after saying why.
/// With `ROTORWATCH_REQUIRE_DATA=1` (as CI sets) a missing program fails the test.
pub fn tool(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let dirs = std::env::split_paths(&path).chain(["/usr/sbin".into(), "/sbin".into()]);
    for d in dirs {
        let p = d.join(name);
        if p.is_file() {
            return Some(p);
        }
    }
    let why = format!(
        "{name} not found on PATH (Debian: apt-get install {}; .ci/run installs it)",
        match name {
            "promtool" => "prometheus",
            "amtool" => "prometheus-alertmanager",
            "systemd-analyze" => "systemd",
            other => other,
        }
    );
    if std::env::var("ROTORWATCH_REQUIRE_DATA").as_deref() == Ok("1") {
        panic!("{why}; ROTORWATCH_REQUIRE_DATA=1 requires it");
    }
    eprintln!("skipping: {why}");
    None
}

/// A free TCP port on loopback (bound and released; the race with another process taking
/// it in between is harmless on a test machine).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// A name no other test process uses.
pub fn unique(what: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "{what}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// One HTTP/1.1 request on loopback: (status, body). `None` when nothing answers.
pub fn http(method: &str, port: u16, path: &str) -> Option<(u16, String)> {
    request(port, method, path, &[], b"")
}

/// One HTTP/1.1 request on loopback with headers and a body: (status, body, with a
/// chunked body's framing undone). `None` when nothing answers.
pub fn request(
    port: u16,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: &[u8],
) -> Option<(u16, String)> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(20))).ok()?;
    let mut head = format!(
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\nContent-Length: {}\r\n",
        body.len()
    );
    for (k, v) in headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str("\r\n");
    s.write_all(head.as_bytes()).ok()?;
    s.write_all(body).ok()?;
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).ok()?;
    let text = String::from_utf8_lossy(&buf).into_owned();
    let (head, body) = text.split_once("\r\n\r\n")?;
    let status = head.split_whitespace().nth(1)?.parse().ok()?;
    let chunked = head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked");
    let body = if chunked {
        let mut out = String::new();
        let mut rest = body;
        while let Some((len, tail)) = rest.split_once("\r\n") {
            let n = usize::from_str_radix(len.trim(), 16).ok()?;
            if n == 0 {
                break;
            }
            out.push_str(tail.get(..n)?);
            rest = tail.get(n + 2..)?;
        }
        out
    } else {
        body.to_string()
    };
    Some((status, body))
}

/// A GET whose body must be JSON: (status, value); panics, naming the path, otherwise.
pub fn must_get_json(port: u16, path: &str) -> (u16, Value) {
    let (status, body) = http("GET", port, path).unwrap_or_else(|| panic!("GET {path} failed"));
    let v = serde_json::from_str(&body).unwrap_or_else(|e| panic!("GET {path}: {e}: {body}"));
    (status, v)
}

/// Polls `ok` every 20 ms until it holds, or panics with `what` after `timeout`.
pub fn wait_until(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(
            t0.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A GET whose body is JSON.
pub fn get_json(port: u16, path: &str) -> Option<(u16, Value)> {
    let (status, body) = http("GET", port, path)?;
    Some((status, serde_json::from_str(&body).ok()?))
}

/// Percent-encoding of a URL query value (everything but the unreserved characters).
pub fn encode(s: &str) -> String {
    let mut out = String::with_capacity(s.len() * 3);
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || b"-_.~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// Polls `f` every 200 ms until it returns `Some`, or panics with `what` after `limit`.
pub fn wait_for<T>(what: &str, limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        if t0.elapsed() > limit {
            panic!("timed out after {limit:?} waiting for {what}");
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// `rotorwatch serve --demo` as a child process on its own port, stream and directory;
/// killed when dropped.
pub struct Demo {
    child: Child,
    /// Its HTTP port on 127.0.0.1.
    pub port: u16,
    /// Its working directory (the demo's data directory lands here).
    pub dir: tempfile::TempDir,
    log: PathBuf,
}

impl Demo {
    /// Starts the demo with channel demo-ball's defect after `fault_after_s` seconds and
    /// waits until both channels have an analysed window.
    pub fn start(fault_after_s: f64) -> Demo {
        Demo::start_with_env(fault_after_s, &[])
    }

    /// As [`Demo::start`], with extra environment variables for the daemon (an API token).
    pub fn start_with_env(fault_after_s: f64, env: &[(&str, &str)]) -> Demo {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let port = free_port();
        let log = dir.path().join("rotorwatch.log");
        let child = Command::new(BIN)
            .args(["serve", "--demo", "--bind", &format!("127.0.0.1:{port}")])
            .args(["--fault-after", &fault_after_s.to_string()])
            .args(["--demo-stream", &unique("demo")])
            .envs(env.iter().copied())
            .current_dir(dir.path())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("a log file"))
            .spawn()
            .expect("rotorwatch serve --demo starts");
        let mut demo = Demo {
            child,
            port,
            dir,
            log,
        };
        demo.wait_analysed();
        demo
    }

    fn wait_analysed(&mut self) {
        let port = self.port;
        let t0 = Instant::now();
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                panic!("rotorwatch serve --demo exited ({status}):\n{}", self.log());
            }
            let ready = get_json(port, "/api/v1/channels").is_some_and(|(s, v)| {
                s == 200
                    && v["channels"].as_array().is_some_and(|cs| {
                        cs.len() == 2 && cs.iter().all(|c| c["windows"].as_u64() >= Some(1))
                    })
            });
            if ready {
                return;
            }
            if t0.elapsed() > Duration::from_secs(90) {
                panic!(
                    "the demo analysed no window of both channels in 90 s:\n{}",
                    self.log()
                );
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// What the daemon logged so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Demo {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Sample rate of the streams that the alarm tests publish, Hz.
pub const FS: f64 = 12_000.0;
/// Samples per channel of one of their frames.
pub const N: usize = 1024;
/// The webhook secret of their sinks.
pub const SECRET: &str = "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw";
/// The token with the `ack` right.
pub const OPS_TOKEN: &str = "ack-token-0123456789";

/// A configuration file in `dir` for the alarm tests: `channels` (1 or 2) channels `a`
/// and `b` of `stream`, a 4096-sample window every 1024, one limit rule on the RMS
/// (alert 2, danger 5 m/s², one window each way), the `ack` token, then `extra` (sinks,
/// more tokens, retention).
pub fn rms_limit_config(dir: &Path, stream: &str, channels: usize, extra: &str) -> PathBuf {
    let path = dir.join("rotorwatch.toml");
    let mut text = format!(
        r#"
data_dir = "{data}"
[analysis]
window = 4096
hop = 1024
kurtogram_every = 8
[[streams]]
name = "{stream}"
channels = {channels}
sample_rate_hz = {FS}
max_frame_samples = {N}
stale_after_ms = 60000
"#,
        data = dir.join("data").display()
    );
    for (index, id) in ["a", "b"].iter().take(channels).enumerate() {
        text.push_str(&format!(
            r#"[[channels]]
id = "{id}"
stream = "{stream}"
index = {index}
machine = "m1"
bearing = "cwru-6205"
speed = {{ source = "fixed", rpm = 1800 }}
"#
        ));
    }
    text.push_str(&format!(
        r#"[[alarms.rules]]
name = "rms"
kind = "limit"
indicator = "rms_mps2"
alert = 2.0
danger = 5.0
hysteresis = 0.1
on_delay = 1
off_delay = 1
[[alarms.tokens]]
name = "ops"
token = "{OPS_TOKEN}"
rights = ["ack"]
{extra}
"#
    ));
    std::fs::write(&path, text).expect("the configuration is written");
    path
}

/// A publisher on `stream` for frames of `channels` × [`N`] samples, once the daemon
/// has subscribed.
pub fn publisher(stream: &str, channels: usize) -> rotorwatch::ingest::shm::FramePublisher {
    let p = rotorwatch::ingest::shm::FramePublisher::new(
        stream,
        rotorwatch::ingest::shm::PublisherOptions {
            max_block: Duration::from_millis(200),
            max_frame_len: channels * N,
            own_signals: true,
        },
    )
    .expect("a publisher");
    assert!(p.wait_for_subscribers(1, Duration::from_secs(10)));
    p
}

/// Sends frame `*seq` of a 437 Hz tone of amplitude `amp` m/s² on every channel of the
/// publisher (the second channel at 0.6 of it), and counts it.
pub fn send_tone(
    p: &mut rotorwatch::ingest::shm::FramePublisher,
    seq: &mut u64,
    channels: usize,
    amp: f64,
) {
    use rotorwatch::ingest::frame::{FRAME_ABI_VERSION, FrameHeader};
    let mut payload = Vec::with_capacity(channels * N);
    for gain in [1.0, 0.6].iter().take(channels) {
        for i in 0..N {
            let t = (*seq as usize * N + i) as f64 / FS;
            payload.push((gain * amp * (std::f64::consts::TAU * 437.0 * t).sin()) as f32);
        }
    }
    let h = FrameHeader {
        version: FRAME_ABI_VERSION,
        channel_count: channels as u32,
        samples_per_channel: N as u32,
        sample_rate_hz: FS,
        seq: *seq,
        first_sample_index: *seq * N as u64,
        ..FrameHeader::default()
    };
    p.send(&h, &payload).expect("the frame is sent");
    *seq += 1;
}

/// `rotorwatch serve --config FILE` as a child process on `port`, its log in a file
/// beside the configuration; killed when dropped.
pub struct Daemon {
    child: Option<Child>,
    /// Its HTTP port on 127.0.0.1.
    pub port: u16,
    log: PathBuf,
}

impl Daemon {
    /// Starts the daemon with `args` after the configuration and waits until `/healthz`
    /// answers. A token from the test's own environment is not passed on.
    pub fn start(config: &Path, port: u16, args: &[&str]) -> Daemon {
        let log = config.with_extension(format!("{port}.log"));
        let child = Command::new(BIN)
            .args(["serve", "--config"])
            .arg(config)
            .args(["--bind", &format!("127.0.0.1:{port}")])
            .args(args)
            .env_remove("ROTORWATCH_API_TOKEN")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("a log file"))
            .spawn()
            .expect("rotorwatch serve starts");
        let mut d = Daemon {
            child: Some(child),
            port,
            log,
        };
        let t0 = Instant::now();
        while request(port, "GET", "/healthz", &[], b"").is_none_or(|(s, _)| s != 200) {
            if let Some(Ok(Some(status))) = d.child.as_mut().map(Child::try_wait) {
                panic!("rotorwatch serve exited ({status}):\n{}", d.log());
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "/healthz did not answer within 20 s:\n{}",
                d.log()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        d
    }

    /// Kills the daemon with SIGKILL, as a crash or the OOM killer would.
    pub fn kill9(mut self) {
        if let Some(mut c) = self.child.take() {
            Command::new("kill")
                .args(["-KILL", &c.id().to_string()])
                .status()
                .expect("kill runs");
            c.wait().expect("the killed daemon is reaped");
        }
    }

    /// What the daemon logged so far.
    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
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
