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
