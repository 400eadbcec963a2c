//! SIGTERM honours `--shutdown-timeout` whatever holds the daemon: a webhook receiver that
//! answers slowly but successfully, and hundreds of idle or half-sent HTTP connections.
//! `rotorwatch serve` runs as its own process, fed through real iceoryx2 shared memory;
//! what was not delivered stays in the real SQLite outbox.

use rotorwatch::ingest::shm::FramePublisher;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

mod stack;

use stack::{BIN, free_port, must_get_json, request, unique, wait_until};

/// How long the receiver takes to answer each notification (successfully).
const SLOW: Duration = Duration::from_secs(4);

fn config(dir: &Path, stream: &str, hook_port: u16) -> std::path::PathBuf {
    stack::rms_limit_config(
        dir,
        stream,
        1,
        &format!(
            r#"[[alarms.webhooks]]
name = "slow"
url = "http://127.0.0.1:{hook_port}/hook"
secret = "{}"
timeout_ms = 30000"#,
            stack::SECRET
        ),
    )
}

/// A receiver that reads each request whole, waits [`SLOW`], and answers 204: slow, but
/// every delivery succeeds. Counts the requests it has begun to answer.
fn slow_receiver(port: u16, stop: Arc<AtomicBool>) -> Arc<AtomicUsize> {
    let begun = Arc::new(AtomicUsize::new(0));
    let listener = TcpListener::bind(("127.0.0.1", port)).unwrap();
    listener.set_nonblocking(true).unwrap();
    let b = begun.clone();
    std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            let Ok((s, _)) = listener.accept() else {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            };
            let b = b.clone();
            std::thread::spawn(move || {
                s.set_nonblocking(false).ok();
                let mut r = BufReader::new(s.try_clone().unwrap());
                let mut len = 0usize;
                let mut line = String::new();
                while r.read_line(&mut line).is_ok_and(|n| n > 0) {
                    let l = line.trim_end().to_ascii_lowercase();
                    if l.is_empty() {
                        break;
                    }
                    if let Some(v) = l.strip_prefix("content-length:") {
                        len = v.trim().parse().unwrap_or(0);
                    }
                    line.clear();
                }
                let mut body = vec![0; len];
                let _ = r.read_exact(&mut body);
                b.fetch_add(1, Ordering::Relaxed);
                std::thread::sleep(SLOW);
                let mut s = s;
                let _ = s.write_all(b"HTTP/1.1 204 No Content\r\nConnection: close\r\n\r\n");
            });
        }
    });
    begun
}

fn publish(p: &mut FramePublisher, seq: &mut u64, frames: u64, amp: impl Fn(u64) -> f64) {
    for _ in 0..frames {
        let a = amp(*seq);
        stack::send_tone(p, seq, 1, a);
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn outbox_pending(db: &Path) -> i64 {
    let c = rusqlite::Connection::open(db).unwrap();
    c.query_row(
        "SELECT COUNT(*) FROM outbox WHERE delivered_ms IS NULL AND dead_ms IS NULL",
        [],
        |r| r.get(0),
    )
    .unwrap()
}

#[test]
fn sigterm_exits_within_the_timeout_under_a_slow_receiver_and_idle_connections() {
    let dir = tempfile::tempdir().unwrap();
    let stream = unique("sigterm");
    let hook_port = free_port();
    let stop = Arc::new(AtomicBool::new(false));
    let begun = slow_receiver(hook_port, stop.clone());
    let cfg = config(dir.path(), &stream, hook_port);
    let port = free_port();
    let timeout_s = 2.0;
    let mut child = Command::new(BIN)
        .args(["serve", "--config"])
        .arg(&cfg)
        .args(["--bind", &format!("127.0.0.1:{port}")])
        .args(["--shutdown-timeout", &timeout_s.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_until("/healthz", Duration::from_secs(20), || {
        request(port, "GET", "/healthz", &[], b"").is_some_and(|(s, _)| s == 200)
    });
    let mut p = stack::publisher(&stream, 1);
    let mut seq = 0;
    // Steps up and down: a transition every few frames, each a notification.
    publish(&mut p, &mut seq, 96, |s| {
        if (s / 12) % 2 == 1 { 4.0 } else { 1.0 }
    });
    wait_until(
        "several notifications queued",
        Duration::from_secs(20),
        || {
            must_get_json(port, "/api/v1/notifications").1["pending"]
                .as_array()
                .is_some_and(|a| a.len() >= 3)
        },
    );
    wait_until("a delivery in progress", Duration::from_secs(20), || {
        begun.load(Ordering::Relaxed) >= 1
    });
    // 200 connections that never finish a request: half send nothing, half stop in the
    // middle of their headers.
    let mut idle = Vec::new();
    for i in 0..200 {
        let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
        if i % 2 == 1 {
            s.write_all(b"GET /api/v1/channels HTTP/1.1\r\nHost: x\r\n")
                .unwrap();
        }
        idle.push(s);
    }
    std::thread::sleep(Duration::from_millis(200));
    let t0 = Instant::now();
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break Some(st);
        }
        if t0.elapsed() > Duration::from_secs(60) {
            break None;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let took = t0.elapsed();
    if status.is_none() {
        child.kill().ok();
        child.wait().ok();
    }
    stop.store(true, Ordering::Relaxed);
    drop(idle);
    let status = status.expect("the daemon exited within a minute of SIGTERM");
    eprintln!(
        "exit {:.2} s after SIGTERM (timeout {timeout_s} s)",
        took.as_secs_f64()
    );
    assert!(status.success(), "exit status {status:?}");
    // The bound is the configured timeout; the slack covers process exit on a loaded
    // machine, far below the receiver's 4 s per message or any connection's patience.
    assert!(
        took < Duration::from_secs_f64(timeout_s + 1.5),
        "exited {took:?} after SIGTERM with --shutdown-timeout {timeout_s}"
    );
    let left = outbox_pending(&dir.path().join("data").join("alarms.sqlite"));
    assert!(left >= 1, "undelivered notifications stay in the outbox");
}
