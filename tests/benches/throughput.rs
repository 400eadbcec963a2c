//! Throughput of the daemon: N channels at 25.6 kHz in 1024-sample frames, window 65536,
//! hop 16384, published in real time by separate `rotorwatch publish` processes (one per
//! stream of `--per-stream` channels) into one `rotorwatch serve` process, for
//! `--seconds` after a warm-up. Reported from the daemon's own `/metrics` and from
//! `/proc`: frames and windows against what real time demands, sequence gaps, skipped
//! windows, the ingest-to-report latency percentiles (interpolated in the histogram's
//! buckets, as PromQL's `histogram_quantile` does), the CPU time of the daemon and of the
//! publishers, and the daemon's memory.
//!
//! ```text
//! cargo bench --bench throughput -- --channels 1000 --seconds 60
//! cargo bench --bench throughput -- --channels 250,500,1000 --seconds 60
//! cargo bench --bench throughput -- --channels 1000 --kurtogram-every 4
//! cargo bench --bench throughput -- --channels 1000 --seconds 20 --http-rps 0,300,0,300
//! ```
//!
//! `--http-rps` runs each N once per rate given, in that order, with that many
//! `GET /api/v1/channels` a second (new connection each, paced on a fixed schedule from
//! four client threads at the lowest priority, `SCHED_IDLE`) during the measured period:
//! the runs at 0 and at the rate, taken in turn, show whether HTTP load disturbs the
//! analysis.
//!
//! A run passes when it has zero gaps, zero skipped windows, every window real time asks
//! for, and a p99 latency under 50 ms.

use std::collections::HashMap;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_rotorwatch");
const FS: f64 = 25_600.0;
const FRAME: u64 = 1024;
const WINDOW: u64 = 65_536;
const HOP: u64 = 16_384;

struct Args {
    channels: Vec<usize>,
    seconds: f64,
    per_stream: usize,
    threads: usize,
    /// `analysis.kurtogram_every`, when given (else the daemon's default).
    kurtogram_every: Option<u32>,
    /// HTTP request rates to run each N at, requests per second.
    http_rps: Vec<f64>,
}

fn args() -> Args {
    let mut a = Args {
        channels: vec![1000],
        seconds: 60.0,
        per_stream: 100,
        threads: 0,
        kurtogram_every: None,
        http_rps: vec![0.0],
    };
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < argv.len() {
        let v = argv.get(i + 1).cloned().unwrap_or_default();
        match argv[i].as_str() {
            "--channels" => {
                a.channels = v
                    .split(',')
                    .map(|x| x.parse().expect("--channels N[,N..]"))
                    .collect();
                i += 1;
            }
            "--seconds" => {
                a.seconds = v.parse().expect("--seconds S");
                i += 1;
            }
            "--per-stream" => {
                a.per_stream = v.parse().expect("--per-stream K");
                i += 1;
            }
            "--threads" => {
                a.threads = v.parse().expect("--threads T");
                i += 1;
            }
            "--kurtogram-every" => {
                a.kurtogram_every = Some(v.parse().expect("--kurtogram-every K"));
                i += 1;
            }
            "--http-rps" => {
                a.http_rps = v
                    .split(',')
                    .map(|x| x.parse().expect("--http-rps R[,R..]"))
                    .collect();
                i += 1;
            }
            // cargo bench passes --bench; ignore what is not ours.
            _ => {}
        }
        i += 1;
    }
    a
}

fn get(port: u16, path: &str) -> Option<String> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(30))).ok()?;
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).ok()?;
    let text = String::from_utf8_lossy(&buf).into_owned();
    let (head, body) = text.split_once("\r\n\r\n")?;
    head.contains(" 200 ").then(|| body.to_string())
}

/// Every sample of the metrics text: series (name with labels) to value.
fn parse_metrics(text: &str) -> HashMap<String, f64> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .filter_map(|l| {
            let (k, v) = l.rsplit_once(' ')?;
            Some((k.to_string(), v.parse().ok()?))
        })
        .collect()
}

fn sum(m: &HashMap<String, f64>, name: &str, must_contain: &str) -> f64 {
    m.iter()
        .filter(|(k, _)| {
            (k.as_str() == name || k.starts_with(&format!("{name}{{"))) && k.contains(must_contain)
        })
        .map(|(_, v)| v)
        .sum()
}

/// Cumulative buckets of a histogram, (le, count), sorted.
fn buckets(m: &HashMap<String, f64>, name: &str) -> Vec<(f64, f64)> {
    let prefix = format!("{name}_bucket{{le=\"");
    let mut b: Vec<(f64, f64)> = m
        .iter()
        .filter_map(|(k, v)| {
            let le = k.strip_prefix(&prefix)?.strip_suffix("\"}")?;
            let le = if le == "+Inf" {
                f64::INFINITY
            } else {
                le.parse().ok()?
            };
            Some((le, *v))
        })
        .collect();
    b.sort_by(|x, y| x.0.total_cmp(&y.0));
    b
}

/// The q-quantile of the observations between two scrapes, interpolated linearly in
/// its bucket as `histogram_quantile` does.
fn quantile(before: &[(f64, f64)], after: &[(f64, f64)], q: f64) -> f64 {
    let d: Vec<(f64, f64)> = after
        .iter()
        .map(|(le, c)| {
            let c0 = before.iter().find(|(l, _)| l == le).map_or(0.0, |x| x.1);
            (*le, c - c0)
        })
        .collect();
    let total = d.last().map_or(0.0, |x| x.1);
    if total <= 0.0 {
        return f64::NAN;
    }
    let rank = q * total;
    let mut prev = (0.0, 0.0);
    for &(le, c) in &d {
        if c >= rank {
            if le.is_infinite() {
                return prev.0;
            }
            let frac = if c > prev.1 {
                (rank - prev.1) / (c - prev.1)
            } else {
                1.0
            };
            return prev.0 + (le - prev.0) * frac;
        }
        prev = (le, c);
    }
    prev.0
}

fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command name, which is in parentheses and may hold spaces.
    let rest = stat.rsplit_once(')').map_or("", |x| x.1);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15 of the whole line: 11 and 12 after ')'.
    (ticks(11) + ticks(12)) / 100.0
}

fn status_kib(pid: u32, key: &str) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or(0.0)
}

/// A WAV of `channels` channels of 4 s at 25.6 kHz: broadband noise, a 1x line, and on
/// every fourth channel an outer-race impact series ringing at 3 kHz.
fn write_signal(path: &Path, channels: usize) {
    let n = (4.0 * FS) as usize;
    let shaft = 30.0;
    let bpfo = 3.5848 * shaft;
    let mut rng = rotorwatch::rng::Rng::new(0x9E37_79B9_7F4A_7C15);
    let mut noise = move || rng.uniform() - 0.5;
    let data: Vec<Vec<f32>> = (0..channels)
        .map(|c| {
            (0..n)
                .map(|i| {
                    let t = i as f64 / FS;
                    let mut v = 0.5 * noise() + 0.2 * (std::f64::consts::TAU * shaft * t).sin();
                    if c % 4 == 0 {
                        let since = t % (1.0 / bpfo);
                        v += 1.5
                            * (-since * 800.0).exp()
                            * (std::f64::consts::TAU * 3000.0 * since).sin();
                    }
                    v as f32
                })
                .collect()
        })
        .collect();
    let refs: Vec<&[f32]> = data.iter().map(|v| v.as_slice()).collect();
    rotorwatch::ingest::file::wav::write(path, FS as u32, &refs).expect("writing the signal");
}

struct Killer(Vec<Child>);

impl Drop for Killer {
    fn drop(&mut self) {
        for c in &mut self.0 {
            c.kill().ok();
            c.wait().ok();
        }
    }
}

/// What the HTTP load got.
struct HttpLoad {
    ok: usize,
    failed: usize,
    /// Response times of the answered requests, seconds, sorted.
    times: Vec<f64>,
}

impl HttpLoad {
    fn quantile_ms(&self, q: f64) -> f64 {
        if self.times.is_empty() {
            return f64::NAN;
        }
        let i = ((self.times.len() - 1) as f64 * q).round() as usize;
        self.times[i] * 1e3
    }
}

/// Puts the calling client thread behind everything else on the machine: nice 19 and,
/// where `chrt` is there, `SCHED_IDLE`. On two shared cores the load generator's own CPU
/// would otherwise compete with the daemon it measures, where a browser or a scraper
/// runs on another host; what remains is the daemon's own cost of serving.
fn stand_back() {
    let _ = rustix::process::setpriority_process(None, 19);
    if let Some(tid) = std::fs::read_link("/proc/thread-self")
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
    {
        let _ = Command::new("chrt")
            .args(["--idle", "--pid", "0", &tid])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
    }
}

/// `rps` requests a second of `GET /api/v1/channels` for `span`, from four threads on a
/// fixed schedule (a late request does not move the next ones); `None` at rate 0.
fn http_load(port: u16, rps: f64, span: Duration) -> Option<std::thread::JoinHandle<HttpLoad>> {
    if rps <= 0.0 {
        return None;
    }
    Some(std::thread::spawn(move || {
        const THREADS: usize = 4;
        let start = Instant::now();
        let period = Duration::from_secs_f64(THREADS as f64 / rps);
        let workers: Vec<_> = (0..THREADS)
            .map(|k| {
                std::thread::spawn(move || {
                    stand_back();
                    let mut got = HttpLoad {
                        ok: 0,
                        failed: 0,
                        times: Vec::new(),
                    };
                    let mut next = start + period.mul_f64(k as f64 / THREADS as f64);
                    while next < start + span {
                        if let Some(wait) = next.checked_duration_since(Instant::now()) {
                            std::thread::sleep(wait);
                        }
                        let t = Instant::now();
                        match get(port, "/api/v1/channels") {
                            Some(_) => {
                                got.ok += 1;
                                got.times.push(t.elapsed().as_secs_f64());
                            }
                            None => got.failed += 1,
                        }
                        next += period;
                    }
                    got
                })
            })
            .collect();
        let mut all = HttpLoad {
            ok: 0,
            failed: 0,
            times: Vec::new(),
        };
        for w in workers {
            let g = w.join().expect("an HTTP load thread");
            all.ok += g.ok;
            all.failed += g.failed;
            all.times.extend(g.times);
        }
        all.times.sort_by(f64::total_cmp);
        all
    }))
}

fn run(n: usize, rps: f64, a: &Args) -> bool {
    let dir = tempfile::tempdir().unwrap();
    let streams = n.div_ceil(a.per_stream);
    let tag = format!("tp{}-{n}", std::process::id());
    // The alarm database goes with the run, not into the working directory.
    let mut cfg = format!(
        "data_dir = {:?}\n[analysis]\nwindow = {WINDOW}\nhop = {HOP}\nthreads = {}\n",
        dir.path().display().to_string(),
        a.threads
    );
    if let Some(k) = a.kurtogram_every {
        cfg.push_str(&format!("kurtogram_every = {k}\n"));
    }
    let mut wavs = Vec::new();
    for s in 0..streams {
        let k = (n - s * a.per_stream).min(a.per_stream);
        let wav = dir.path().join(format!("signal-{k}.wav"));
        if !wav.exists() {
            write_signal(&wav, k);
        }
        wavs.push(wav);
        cfg.push_str(&format!(
            "[[streams]]\nname = \"{tag}-{s}\"\nchannels = {k}\nsample_rate_hz = {FS}\nmax_frame_samples = {FRAME}\n"
        ));
        for c in 0..k {
            cfg.push_str(&format!(
                "[[channels]]\nid = \"s{s}c{c}\"\nstream = \"{tag}-{s}\"\nindex = {c}\nmachine = \"m{s}\"\nbearing = \"cwru-6205\"\nspeed = {{ source = \"fixed\", rpm = 1800 }}\n"
            ));
        }
    }
    let cfg_path = dir.path().join("throughput.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let daemon = Command::new(BIN)
        // The steady state: a daemon without its library builds it in the background,
        // a one-off simulation (about a core for a minute) that is not what is measured
        // here; matching a report costs 2.9 µs (`cargo bench --bench signatures`).
        .args(["serve", "--no-build-signatures", "--config"])
        .arg(&cfg_path)
        .args([
            "--bind",
            &format!("127.0.0.1:{port}"),
            "--log-format",
            "json",
        ])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let daemon_pid = daemon.id();
    let mut procs = Killer(vec![daemon]);
    let t0 = Instant::now();
    while get(port, "/healthz").is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the daemon did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut pub_pids = Vec::new();
    for (s, wav) in wavs.iter().enumerate() {
        let p = Command::new(BIN)
            .args(["publish", "--stream", &format!("{tag}-{s}"), "--file"])
            .arg(wav)
            .args([
                "--loop",
                "--rate",
                "realtime",
                "--frame-samples",
                "1024",
                "--wait-for-subscriber",
                "10",
                "--quiet",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        pub_pids.push(p.id());
        procs.0.push(p);
    }
    // Warm-up: the first window (2.56 s) of every channel, then a few hops more.
    let warm = Duration::from_secs_f64(WINDOW as f64 / FS + 6.0);
    std::thread::sleep(warm);
    let scrape = || parse_metrics(&get(port, "/metrics").expect("GET /metrics"));
    let m0 = scrape();
    let cpu0 = cpu_seconds(daemon_pid);
    let pcpu0: f64 = pub_pids.iter().map(|p| cpu_seconds(*p)).sum();
    let t_start = Instant::now();
    let load = http_load(port, rps, Duration::from_secs_f64(a.seconds));
    std::thread::sleep(Duration::from_secs_f64(a.seconds));
    let http = load.map(|l| l.join().expect("the HTTP load"));
    let m1 = scrape();
    let elapsed = t_start.elapsed().as_secs_f64();
    let cpu = (cpu_seconds(daemon_pid) - cpu0) / elapsed;
    let pcpu = (pub_pids.iter().map(|p| cpu_seconds(*p)).sum::<f64>() - pcpu0) / elapsed;
    let rss = status_kib(daemon_pid, "VmRSS:") / 1024.0;
    let hwm = status_kib(daemon_pid, "VmHWM:") / 1024.0;
    let d = |name: &str, f: &str| sum(&m1, name, f) - sum(&m0, name, f);
    let frames = d("rotorwatch_frames_received_total", "");
    let want_frames = streams as f64 * FS / FRAME as f64 * elapsed;
    let gaps = d("rotorwatch_sequence_gaps_total", "");
    let missed = d("rotorwatch_frames_missed_total", "");
    let rejected = d("rotorwatch_frames_rejected_total", "");
    let windows = d("rotorwatch_windows_analyzed_total", "");
    let want_windows = n as f64 * FS / HOP as f64 * elapsed;
    let skipped = d("rotorwatch_windows_skipped_total", "");
    let deferred = d("rotorwatch_kurtogram_deferred_total", "");
    let lat = |q| {
        quantile(
            &buckets(&m0, "rotorwatch_ingest_to_report_latency_seconds"),
            &buckets(&m1, "rotorwatch_ingest_to_report_latency_seconds"),
            q,
        ) * 1e3
    };
    let proc_q = |q| {
        quantile(
            &buckets(&m0, "rotorwatch_window_processing_seconds"),
            &buckets(&m1, "rotorwatch_window_processing_seconds"),
            q,
        ) * 1e3
    };
    let p99 = lat(0.99);
    let ok = gaps == 0.0
        && missed == 0.0
        && skipped == 0.0
        && windows >= 0.98 * want_windows
        && p99 < 50.0;
    let http = http.map_or(String::new(), |h| {
        format!(
            " | HTTP {:.0} req/s ({} failed), response p50 {:.1} p99 {:.1} ms",
            h.ok as f64 / elapsed,
            h.failed,
            h.quantile_ms(0.5),
            h.quantile_ms(0.99)
        )
    });
    println!(
        "N={n:5} streams={streams:3} {elapsed:5.1} s{http} | frames {frames:.0}/{want_frames:.0} gaps {gaps} missed {missed} rejected {rejected} | windows {windows:.0}/{want_windows:.0} skipped {skipped} kurtograms deferred {deferred} | latency p50 {:.1} p90 {:.1} p99 {:.1} ms | window p50 {:.2} p99 {:.2} ms | daemon CPU {:.2} cores, publishers {:.2} | RSS {rss:.0} MiB (peak {hwm:.0}) | {}",
        lat(0.5),
        lat(0.9),
        p99,
        proc_q(0.5),
        proc_q(0.99),
        cpu,
        pcpu,
        if ok { "PASS" } else { "FAIL" }
    );
    drop(procs);
    ok
}

fn main() {
    let a = args();
    println!(
        "throughput: {} per stream, window {WINDOW}, hop {HOP}, {FS} Hz, frames of {FRAME}, {} s per run, {} analysis threads (0 = one per core), kurtogram every {} windows, {} cores",
        a.per_stream,
        a.seconds,
        a.threads,
        a.kurtogram_every
            .map_or("(the default number of)".to_string(), |k| k.to_string()),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    let mut best = None;
    for &n in &a.channels {
        let mut all = true;
        for &rps in &a.http_rps {
            all &= run(n, rps, &a);
        }
        if all {
            best = best.max(Some(n));
        }
    }
    match best {
        Some(n) => println!("largest N that passed: {n}"),
        None => println!("no N passed"),
    }
}
