//! Fuzzing of every parser on stable Rust: proptest mutates the bytes of real inputs (a
//! data set's `.mat`, a FEMTO CSV, the deployment configuration, a WAV and frames as the
//! daemon receives them) — bytes flipped, set, inserted, deleted, chunks repeated, the end
//! cut — and each parser must return a value or an error, never panic, and never take
//! more than [`MEMORY_BOUND`] of resident memory at once (the peak is measured around
//! every case).
//!
//! The normal run tries a few hundred cases per parser. A long run sets
//! `ROTORWATCH_FUZZ_CASES` (for example 1000000) and prints executions per second:
//! `ROTORWATCH_FUZZ_CASES=1000000 cargo test --release --test fuzz -- --nocapture`.

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use rotorwatch::bearing::Catalogue;
use rotorwatch::config::ServeConfig;
use rotorwatch::ingest::file::{ReadLimits, csv, mat, wav};
use rotorwatch::ingest::frame::{
    ChannelRing, FrameHeader, Ownership, SeqTracker, StreamSpec, deinterleave, validate,
};
use std::time::Instant;

mod common;

/// Most resident bytes any one case may add.
const MEMORY_BOUND: usize = 256 << 20;

/// Peak resident memory of this process since the last [`reset_peak`], bytes (Linux
/// `VmHWM`); `None` where /proc does not tell.
fn peak_rss() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Resident memory now, bytes (`VmRSS`).
fn rss() -> Option<usize> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: usize = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Starts a new peak from the resident memory now (Linux: `5` to `clear_refs`).
fn reset_peak() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// One mutation of a byte string.
#[derive(Debug, Clone)]
enum Edit {
    Flip(usize, u8),
    Set(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    Repeat(usize, usize),
    Cut(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    let interesting = prop_oneof![Just(0u8), Just(0xff), Just(0x7f), Just(0x80), any::<u8>()];
    prop_oneof![
        (any::<usize>(), 1u8..=255).prop_map(|(i, b)| Edit::Flip(i, b)),
        (any::<usize>(), interesting).prop_map(|(i, b)| Edit::Set(i, b)),
        (
            any::<usize>(),
            proptest::collection::vec(any::<u8>(), 1..16)
        )
            .prop_map(|(i, b)| Edit::Insert(i, b)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Edit::Delete(i, n)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Edit::Repeat(i, n)),
        any::<usize>().prop_map(Edit::Cut),
    ]
}

fn apply(seed: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for e in edits {
        let len = b.len().max(1);
        match e {
            Edit::Flip(i, x) => {
                if let Some(v) = b.get_mut(i % len) {
                    *v ^= x;
                }
            }
            Edit::Set(i, x) => {
                if let Some(v) = b.get_mut(i % len) {
                    *v = *x;
                }
            }
            Edit::Insert(i, x) => {
                let at = i % (b.len() + 1);
                b.splice(at..at, x.iter().copied());
            }
            Edit::Delete(i, n) => {
                let at = i % len;
                let end = (at + n).min(b.len());
                if at < end {
                    b.drain(at..end);
                }
            }
            Edit::Repeat(i, n) => {
                let at = i % len;
                let end = (at + n).min(b.len());
                let chunk: Vec<u8> = b.get(at..end).map(<[u8]>::to_vec).unwrap_or_default();
                b.splice(end..end, chunk);
            }
            Edit::Cut(i) => b.truncate(i % (b.len() + 1)),
        }
    }
    b
}

fn cases() -> u32 {
    std::env::var("ROTORWATCH_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300)
}

/// Runs `target` on mutations of `seed`; panics (the test fails) on a panic inside it or a
/// case beyond the memory bound. Prints executions per second.
fn fuzz(name: &str, seed: &[u8], target: impl FnMut(&[u8])) {
    let target = std::cell::RefCell::new(target);
    let mut runner = TestRunner::new(Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    });
    let t0 = Instant::now();
    let worst = std::cell::Cell::new(0usize);
    let result = runner.run(&proptest::collection::vec(edit(), 1..8), |edits| {
        let input = apply(seed, &edits);
        reset_peak();
        let base = rss().unwrap_or(0);
        (target.borrow_mut())(&input);
        let peak = peak_rss().unwrap_or(0).saturating_sub(base);
        worst.set(worst.get().max(peak));
        prop_assert!(
            peak <= MEMORY_BOUND,
            "{name}: a case took {peak} bytes at once (bound {MEMORY_BOUND})"
        );
        Ok(())
    });
    let dt = t0.elapsed().as_secs_f64();
    let n = cases();
    eprintln!(
        "fuzz {name}: {n} executions in {dt:.1} s ({:.0}/s), seed {} bytes, peak {:.1} MiB, no crash",
        f64::from(n) / dt,
        seed.len(),
        worst.get() as f64 / (1 << 20) as f64
    );
    if let Err(e) = result {
        panic!("fuzz {name}: {e}");
    }
}

#[test]
fn fuzz_frame_decoder() {
    // A good frame of two channels as bytes: the 56-byte header, then the payload.
    let h = FrameHeader {
        version: rotorwatch::ingest::frame::FRAME_ABI_VERSION,
        channel_count: 2,
        samples_per_channel: 16,
        sample_rate_hz: 12_000.0,
        seq: 7,
        first_sample_index: 112,
        ..FrameHeader::default()
    };
    let mut seed = Vec::new();
    for v in [h.version, h.channel_count, h.samples_per_channel, h.flags] {
        seed.extend_from_slice(&v.to_le_bytes());
    }
    seed.extend_from_slice(&h.sample_rate_hz.to_le_bytes());
    for v in [h.seq, h.first_sample_index, h.timestamp_ns] {
        seed.extend_from_slice(&v.to_le_bytes());
    }
    seed.extend_from_slice(&h.shaft_speed_hz.to_le_bytes());
    for i in 0..32 {
        seed.extend_from_slice(&(i as f32 * 0.1).to_le_bytes());
    }
    let spec = StreamSpec {
        channel_count: 2,
        sample_rate_hz: None,
        max_samples_per_channel: 64,
    };
    let mut rings = vec![ChannelRing::new(256), ChannelRing::new(256)];
    let mut seq = SeqTracker::new();
    let mut owner = Ownership::new();
    let mut t = 0u64;
    fuzz("frame", &seed, |b| {
        let u32_at = |o: usize| {
            b.get(o..o + 4)
                .map_or(0, |x| u32::from_le_bytes(x.try_into().unwrap()))
        };
        let u64_at = |o: usize| {
            b.get(o..o + 8)
                .map_or(0, |x| u64::from_le_bytes(x.try_into().unwrap()))
        };
        let h = FrameHeader {
            version: u32_at(0),
            channel_count: u32_at(4),
            samples_per_channel: u32_at(8),
            flags: u32_at(12),
            sample_rate_hz: f64::from_bits(u64_at(16)),
            seq: u64_at(24),
            first_sample_index: u64_at(32),
            timestamp_ns: u64_at(40),
            shaft_speed_hz: f64::from_bits(u64_at(48)),
        };
        let payload: Vec<f32> = b
            .get(56..)
            .unwrap_or_default()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        t += 1_000_000;
        let origin = u128::from(u32_at(0) & 1);
        if owner.admit(origin, t, 50_000_000, 2_000_000_000).is_err() {
            return;
        }
        if seq.observe(origin, h.seq).is_err() {
            return;
        }
        if validate(&h, &payload, &spec, Some(12_000.0)).is_ok() {
            deinterleave(
                &payload,
                h.samples_per_channel as usize,
                &mut rings,
                &[1.0, 1.0],
            );
            let _ = h.shaft_speed_hz();
        }
    });
}

#[test]
fn fuzz_configuration() {
    let seed = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/deploy/rotorwatch.toml"
    ))
    .expect("deploy/rotorwatch.toml");
    let catalogue = Catalogue::builtin();
    fuzz("config", &seed, |b| {
        if let Ok(text) = std::str::from_utf8(b)
            && let Ok(cfg) = ServeConfig::from_toml(text, &catalogue)
        {
            let _ = cfg.alarms.rules();
        }
    });
}

#[test]
fn fuzz_mat() {
    let Some(path) = common::data("ims/OF.mat") else {
        return;
    };
    let seed = std::fs::read(&path).unwrap();
    let limits = ReadLimits {
        max_bytes: 64 << 20,
        max_line_bytes: 1 << 20,
    };
    fuzz("mat", &seed, |b| {
        if let Ok(vars) = mat::parse_variables_within(b, &limits) {
            let _ = mat::to_recording(&path, &vars);
        }
    });
}

#[test]
fn fuzz_csv() {
    let Some(path) = common::data("femto/Bearing1_1/acc_00001.csv") else {
        return;
    };
    // The first lines of the real file, so that a case stays fast.
    let full = std::fs::read(&path).unwrap();
    let cut = full
        .iter()
        .enumerate()
        .filter(|(_, b)| **b == b'\n')
        .nth(199)
        .map_or(full.len(), |(i, _)| i + 1);
    let seed = full[..cut].to_vec();
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("case.csv");
    let limits = ReadLimits::default();
    fuzz("csv", &seed, |b| {
        std::fs::write(&file, b).unwrap();
        let _ = csv::read_within(&file, &limits);
    });
}

#[test]
fn fuzz_wav() {
    let dir = tempfile::tempdir().unwrap();
    let seed_path = dir.path().join("seed.wav");
    let x: Vec<f32> = (0..512).map(|i| (i as f32 * 0.05).sin()).collect();
    let y: Vec<f32> = x.iter().map(|v| v * 0.5).collect();
    wav::write(&seed_path, 12_000, &[&x, &y]).unwrap();
    let seed = std::fs::read(&seed_path).unwrap();
    let file = dir.path().join("case.wav");
    fuzz("wav", &seed, |b| {
        std::fs::write(&file, b).unwrap();
        let _ = wav::read(&file);
    });
}
