//! The shared-memory ingest through real iceoryx2 between two processes: the `rotorwatch`
//! binary on one side (`publish` or `ingest-check`), this test process (the library's
//! publisher or ingest thread) or a second binary on the other.
//!
//! Every test has its own stream name (process id and a counter), so parallel tests never
//! share a service. The CWRU test reads `$ROTORWATCH_DATA` (default `../shared/data`);
//! without it it says why and passes, with `ROTORWATCH_REQUIRE_DATA=1` it fails.

mod common;
use common::data;
use rotorwatch::ingest::file::{read_recording, wav};
use rotorwatch::ingest::frame::{FRAME_ABI_VERSION, FrameHeader, Reject, StreamSpec};
use rotorwatch::ingest::shm::{FramePublisher, PublisherOptions};
use rotorwatch::ingest::stream::{Ingest, IngestConfig};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_rotorwatch");

/// A stream name no other test (or test run) uses.
fn stream_name(what: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "test-{what}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Runs a child to its end with a deadline; returns (exit ok, stdout, stderr).
fn finish(child: Child, deadline: Duration) -> (bool, String, String) {
    let t0 = Instant::now();
    let mut child = child;
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if t0.elapsed() > deadline {
            child.kill().ok();
            panic!("child did not finish in {deadline:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn spawn(args: &[&str]) -> Child {
    Command::new(BIN)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

fn wait_until(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(t0.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn a_cwru_record_replayed_at_max_rate_arrives_whole_in_another_process() {
    let Some(path) = data("cwru/105.mat") else {
        return;
    };
    let rec = read_recording(&path).unwrap();
    let len = rec.len() as u64;
    let frame = 1000u64; // not a divisor: the last frame of each pass is short
    // Ten passes (--loop): far more frames than a subscriber buffers, so the publisher's
    // backpressure is what keeps the stream whole.
    let passes = 10;
    let frames = passes * len.div_ceil(frame);
    let s = stream_name("cwru");
    let sub = spawn(&[
        "ingest-check",
        "--stream",
        &s,
        "--channels",
        "2",
        "--rate",
        "12000",
        "--frames",
        &frames.to_string(),
        "--seconds",
        "30",
        "--json",
    ]);
    let publ = spawn(&[
        "publish",
        "--stream",
        &s,
        "--file",
        path.to_str().unwrap(),
        "--channel",
        "DE",
        "--channel",
        "FE",
        "--fs",
        "12000",
        "--frame-samples",
        &frame.to_string(),
        "--rate",
        "max",
        "--loop",
        "--frames",
        &frames.to_string(),
        "--wait-for-subscriber",
        "20",
        "--max-block-ms",
        "5000",
        "--json",
        "-q",
    ]);
    let (pok, pout, perr) = finish(publ, Duration::from_secs(40));
    assert!(pok, "publish failed: {perr}");
    let p = json(&pout);
    assert_eq!(p["frames"], frames);
    assert_eq!(p["samples_per_channel"], passes * len);
    assert_eq!(p["dropped_deliveries"], 0);
    let (sok, sout, serr) = finish(sub, Duration::from_secs(40));
    assert!(sok, "ingest-check failed: {serr}\n{sout}");
    let r = json(&sout);
    assert_eq!(r["frames"], frames, "{r}");
    assert_eq!(r["samples_per_channel"], passes * len, "{r}");
    assert_eq!(r["missed_frames"], 0, "{r}");
    assert_eq!(r["gaps"], 0, "{r}");
    assert_eq!(r["rejected_total"], 0, "{r}");
    assert_eq!(r["last_seq"], frames - 1, "{r}");
    // CWRU 105: 1797 r/min from the file's X105RPM.
    assert!((r["shaft_speed_hz"].as_f64().unwrap() - 1797.0 / 60.0).abs() < 1e-9);
}

/// One malformed frame to send, and the reason it must be rejected for.
struct Fault {
    reason: Reject,
    /// Whether the frame uses up a sequence number (a frame with a wrong version has no
    /// trustworthy `seq`, and one that goes backwards does not advance it).
    takes_seq: bool,
    make: fn(&mut FrameHeader, &mut Vec<f32>),
}

#[test]
fn b_every_malformed_frame_through_shared_memory_is_rejected_by_reason() {
    const N: u32 = 128;
    let faults = [
        Fault {
            reason: Reject::Version,
            takes_seq: false,
            make: |h, _| h.version = 2,
        },
        Fault {
            reason: Reject::ChannelCount,
            takes_seq: true,
            make: |h, p| {
                h.channel_count = 3;
                p.resize(3 * N as usize, 0.1);
            },
        },
        Fault {
            reason: Reject::Length,
            takes_seq: true,
            make: |_, p| p.truncate(2 * N as usize - 3),
        },
        Fault {
            reason: Reject::Length,
            takes_seq: true,
            make: |h, p| {
                h.samples_per_channel = 300; // above --max-frame-samples
                p.resize(600, 0.1);
            },
        },
        Fault {
            reason: Reject::SampleRateInvalid,
            takes_seq: true,
            make: |h, _| h.sample_rate_hz = 0.0,
        },
        Fault {
            reason: Reject::SampleRateChanged,
            takes_seq: true,
            make: |h, _| h.sample_rate_hz = 12_800.0,
        },
        Fault {
            reason: Reject::NonFinite,
            takes_seq: true,
            make: |_, p| p[17] = f32::NAN,
        },
        Fault {
            reason: Reject::NonFinite,
            takes_seq: true,
            make: |_, p| p[200] = f32::INFINITY,
        },
        Fault {
            reason: Reject::SeqBackwards,
            takes_seq: false,
            make: |h, _| h.seq -= 2,
        },
    ];
    let lead = 3u64;
    let good_frames = lead + faults.len() as u64;
    let s = stream_name("faults");
    let sub = spawn(&[
        "ingest-check",
        "--stream",
        &s,
        "--channels",
        "2",
        "--max-frame-samples",
        "256",
        "--frames",
        &good_frames.to_string(),
        "--seconds",
        "30",
        "--json",
    ]);
    let mut publ = FramePublisher::new(
        &s,
        PublisherOptions {
            max_block: Duration::from_secs(5),
            max_frame_len: 1024,
            own_signals: true,
        },
    )
    .unwrap();
    assert!(
        publ.wait_for_subscribers(1, Duration::from_secs(20)),
        "no subscriber"
    );
    let mut seq = 0u64;
    let mut index = 0u64;
    let good = |seq: u64, index: u64| {
        let h = FrameHeader {
            version: FRAME_ABI_VERSION,
            channel_count: 2,
            samples_per_channel: N,
            sample_rate_hz: 12_000.0,
            seq,
            first_sample_index: index,
            ..FrameHeader::default()
        };
        let p: Vec<f32> = (0..2 * N).map(|i| (i as f32 * 0.01).sin()).collect();
        (h, p)
    };
    let send_good = |publ: &mut FramePublisher, seq: &mut u64, index: &mut u64| {
        let (h, p) = good(*seq, *index);
        assert_eq!(publ.send(&h, &p).unwrap(), 1);
        *seq += 1;
        *index += u64::from(N);
    };
    for _ in 0..lead {
        send_good(&mut publ, &mut seq, &mut index);
    }
    for f in &faults {
        let (mut h, mut p) = good(seq, index);
        (f.make)(&mut h, &mut p);
        assert_eq!(publ.send(&h, &p).unwrap(), 1, "{:?}", f.reason);
        if f.takes_seq {
            seq += 1;
        }
        send_good(&mut publ, &mut seq, &mut index);
    }
    let (ok, out, err) = finish(sub, Duration::from_secs(40));
    assert!(ok, "ingest-check failed: {err}\n{out}");
    let r = json(&out);
    assert_eq!(r["frames"], good_frames, "{r}");
    assert_eq!(r["samples_per_channel"], good_frames * u64::from(N), "{r}");
    for reason in Reject::ALL {
        let want = faults.iter().filter(|f| f.reason == reason).count();
        assert_eq!(r["rejected"][reason.name()], want, "{reason:?}: {r}");
    }
    assert_eq!(r["rejected_total"], faults.len(), "{r}");
    assert_eq!(r["missed_frames"], 0, "{r}");
    assert_eq!(r["restarts"], 0, "{r}");
    assert_eq!(r["last_seq"], seq - 1, "{r}");
}

#[test]
fn c_a_publisher_killed_with_sigkill_goes_stale_and_its_successor_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let wav_path = dir.path().join("tone.wav");
    let x: Vec<f32> = (0..12_000).map(|i| (i as f32 * 0.05).sin() * 0.3).collect();
    wav::write(&wav_path, 12_000, &[&x]).unwrap();
    let s = stream_name("restart");
    let ingest = Ingest::start(IngestConfig {
        stream: s.clone(),
        spec: StreamSpec {
            channel_count: 1,
            sample_rate_hz: Some(12_000.0),
            max_samples_per_channel: 4096,
        },
        scale_to_mps2: vec![9.80665],
        ring_capacity: 8192,
        stale_after: Duration::from_millis(300),
        own_signals: true,
        burst: false,
    })
    .unwrap();
    let publish = || {
        spawn(&[
            "publish",
            "--stream",
            &s,
            "--file",
            wav_path.to_str().unwrap(),
            "--frame-samples",
            "240",
            "--rate",
            "realtime",
            "--loop",
            "-q",
        ])
    };
    let st = ingest.stats();
    let frames = || st.frames.load(Ordering::Relaxed);
    let stale = || st.stale.load(Ordering::Relaxed);

    let mut first = publish();
    wait_until(
        "frames of the first publisher",
        Duration::from_secs(20),
        || frames() >= 10 && !stale(),
    );
    first.kill().unwrap(); // SIGKILL
    first.wait().unwrap();
    let killed = Instant::now();
    wait_until("the stream to go stale", Duration::from_secs(5), stale);
    let to_stale = killed.elapsed();
    let before = frames();
    let events = st.stale_events.load(Ordering::Relaxed);

    let mut second = publish();
    let restarted = Instant::now();
    wait_until(
        "the second publisher's first frame",
        Duration::from_secs(20),
        || frames() > before && !stale(),
    );
    let to_recover = restarted.elapsed();
    wait_until(
        "frames of the second publisher",
        Duration::from_secs(20),
        || frames() >= before + 10 && !stale(),
    );
    eprintln!(
        "stale {:.0} ms after the SIGKILL (stale_after 300 ms); first frame {:.0} ms after the restart",
        to_stale.as_secs_f64() * 1e3,
        to_recover.as_secs_f64() * 1e3
    );
    second.kill().unwrap();
    second.wait().unwrap();

    // The ring holds the newest samples, scaled from g to m/s².
    let mut out = vec![0.0f32; 4096];
    assert!(ingest.copy_latest(0, &mut out).is_some());
    let peak = out.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!((peak - 0.3 * 9.80665).abs() < 0.01, "peak {peak}");

    let r = ingest.stop().unwrap();
    assert!(r.restarts >= 1, "{r:?}");
    assert!(r.recoveries >= 1 && r.stale_events >= events, "{r:?}");
    assert_eq!(r.rejected_total, 0, "{r:?}");
}

#[test]
fn d_the_publisher_does_not_block_on_a_subscriber_killed_with_sigkill() {
    let s = stream_name("deadsub");
    let mut sub = spawn(&[
        "ingest-check",
        "--stream",
        &s,
        "--channels",
        "1",
        "--seconds",
        "60",
    ]);
    let mut publ = FramePublisher::new(
        &s,
        PublisherOptions {
            max_block: Duration::from_millis(20),
            max_frame_len: 64,
            own_signals: true,
        },
    )
    .unwrap();
    assert!(publ.wait_for_subscribers(1, Duration::from_secs(20)));
    sub.kill().unwrap();
    sub.wait().unwrap();
    let mut h = FrameHeader {
        version: FRAME_ABI_VERSION,
        channel_count: 1,
        samples_per_channel: 64,
        sample_rate_hz: 1000.0,
        ..FrameHeader::default()
    };
    let p = vec![0.0f32; 64];
    let t0 = Instant::now();
    // More frames than the dead subscriber's buffer holds.
    for _ in 0..600 {
        publ.send(&h, &p).unwrap();
        h.seq += 1;
    }
    let took = t0.elapsed();
    eprintln!(
        "600 frames to a SIGKILLed subscriber in {:.0} ms, {} dropped",
        took.as_secs_f64() * 1e3,
        publ.dropped()
    );
    assert!(
        took < Duration::from_secs(5),
        "600 sends took {took:?} ({} dropped)",
        publ.dropped()
    );
}
