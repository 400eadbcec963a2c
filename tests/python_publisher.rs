//! The Python DAQ publisher of `deploy/python`, as an integrator uses it: installed with
//! pip (iceoryx2's own binding from PyPI) in a fresh virtual environment, it publishes a
//! real CWRU recording from a numpy array into a running `rotorwatch serve`, which
//! diagnoses it and counts every frame and sample.
//!
//! Needs `python3` with `venv` and PyPI; without them the test says why and passes,
//! unless `ROTORWATCH_REQUIRE_DATA=1`.

mod common;
mod stack;

use common::data;
use serde_json::Value;
use stack::{BIN, free_port, get_json, root, tool, unique, wait_until};
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// Writes `channels` as a `.npy` array of little-endian f32, shape (channels, samples).
fn write_npy(path: &Path, channels: &[&[f32]]) {
    let n = channels[0].len();
    let dict = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {n}), }}",
        channels.len()
    );
    // Magic, version 1.0, header length; the header padded to a multiple of 64 bytes.
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let header = format!("{dict}{}\n", " ".repeat(pad));
    let mut out = Vec::with_capacity(10 + header.len() + 4 * n * channels.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for c in channels {
        for v in *c {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::File::create(path)
        .and_then(|mut f| f.write_all(&out))
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

fn metric(text: &str, name: &str, stream: &str) -> Option<f64> {
    text.lines()
        .filter(|l| l.starts_with(name) && l.contains(&format!("stream=\"{stream}\"")))
        .filter(|l| l[name.len()..].starts_with('{'))
        .map(|l| l.rsplit_once(' ').and_then(|(_, v)| v.parse::<f64>().ok()))
        .sum()
}

#[test]
fn the_python_publisher_sends_a_cwru_record_the_daemon_diagnoses_and_counts() {
    let Some(record) = data("cwru/105.mat") else {
        return;
    };
    let Some(python) = tool("python3") else {
        return;
    };
    let rec = rotorwatch::ingest::file::read_recording(&record).expect("the CWRU record");
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("105.npy");
    let channels: Vec<&[f32]> = rec.channels.iter().map(|c| c.samples.as_slice()).collect();
    write_npy(&npy, &channels);

    // A fresh environment with the package and its pinned iceoryx2 from PyPI.
    let venv = dir.path().join("venv");
    let made = Command::new(&python)
        .args(["-m", "venv"])
        .arg(&venv)
        .output()
        .unwrap();
    assert!(
        made.status.success(),
        "python3 -m venv: {}",
        String::from_utf8_lossy(&made.stderr)
    );
    // From a copy: pip builds a local project in place, and the tree stays clean.
    let pkg = dir.path().join("rotorwatch-publisher");
    std::fs::create_dir(&pkg).unwrap();
    for f in ["pyproject.toml", "rotorwatch_publisher.py"] {
        std::fs::copy(root().join("deploy/python").join(f), pkg.join(f)).unwrap();
    }
    let pip = Command::new(venv.join("bin/pip"))
        .args(["install", "--quiet", "--disable-pip-version-check"])
        .arg(&pkg)
        .output()
        .unwrap();
    assert!(
        pip.status.success(),
        "pip install deploy/python: {}{}",
        String::from_utf8_lossy(&pip.stdout),
        String::from_utf8_lossy(&pip.stderr)
    );
    let version = Command::new(venv.join("bin/python"))
        .args([
            "-c",
            "import importlib.metadata as m; print(m.version('iceoryx2'))",
        ])
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&version.stdout).trim(), "0.10.0");

    let stream = unique("py");
    let rpm = 1797.0;
    let config = dir.path().join("rotorwatch.toml");
    std::fs::write(
        &config,
        format!(
            r#"data_dir = "{data}"
[analysis]
window = 65536
hop = 16384
[[streams]]
name = "{stream}"
channels = {count}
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
            data = dir.path().join("data").display(),
            count = channels.len()
        ),
    )
    .unwrap();
    let port = free_port();
    let log = dir.path().join("serve.log");
    let mut daemon = Command::new(BIN)
        .args(["serve", "--no-build-signatures", "--config"])
        .arg(&config)
        .args(["--bind", &format!("127.0.0.1:{port}")])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    struct Kill<'a>(&'a mut std::process::Child);
    impl Drop for Kill<'_> {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let _kill = Kill(&mut daemon);
    wait_until("the daemon's /healthz", Duration::from_secs(30), || {
        stack::http("GET", port, "/healthz").is_some_and(|(s, _)| s == 200)
    });

    let out = Command::new(venv.join("bin/rotorwatch-publish"))
        .args(["--stream", &stream, "--npy"])
        .arg(&npy)
        .args(["--fs", "12000", "--rate", "max", "--frame-samples", "1024"])
        .args(["--wait-for-subscriber", "10"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rotorwatch-publish: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let published: Value = serde_json::from_slice(&out.stdout).unwrap();
    let frames = published["frames"].as_f64().unwrap();
    let samples = published["samples_per_channel"].as_f64().unwrap();
    assert_eq!(samples, rec.len() as f64);
    assert_eq!(frames, (rec.len() as f64 / 1024.0).ceil());

    // Every frame arrived and none was rejected; the last window ends at the record's end
    // (the shorter last frame included), and the diagnosis is the record's.
    wait_until(
        "the window at the end of the record",
        Duration::from_secs(60),
        || {
            get_json(port, "/api/v1/channels/de").is_some_and(|(_, c)| {
                c["report"]["first_sample_index"].as_f64() == Some(samples - 65_536.0)
            })
        },
    );
    let (_, text) = stack::http("GET", port, "/metrics").expect("/metrics");
    assert_eq!(
        metric(&text, "rotorwatch_frames_received_total", &stream),
        Some(frames),
        "{text}"
    );
    assert_eq!(
        metric(&text, "rotorwatch_samples_received_total", &stream),
        Some(samples)
    );
    assert_eq!(
        metric(&text, "rotorwatch_frames_rejected_total", &stream),
        Some(0.0)
    );
    assert_eq!(
        metric(&text, "rotorwatch_sequence_gaps_total", &stream),
        Some(0.0)
    );
    let (_, c) = get_json(port, "/api/v1/channels/de").unwrap();
    assert_eq!(
        c["report"]["verdict"]["class"], "inner_race",
        "{}",
        c["report"]["verdict"]["summary"]
    );
    assert_eq!(c["report"]["sample_rate_hz"], 12000.0);
}
