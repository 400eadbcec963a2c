//! Two publishers on one stream: two `rotorwatch publish` processes send to the same
//! iceoryx2 service that one `rotorwatch serve` process subscribes to. The second one's
//! frames are refused with a reason of their own, counted, and the channel's sensor rule
//! raises a fault; the first publisher's frames go on being analysed.

use serde_json::Value;
use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

mod stack;

use stack::{BIN, free_port, get_json, must_get_json, unique, wait_until};

struct Kill(Child);

impl Drop for Kill {
    fn drop(&mut self) {
        self.0.kill().ok();
        self.0.wait().ok();
    }
}

fn publisher(stream: &str, wav: &std::path::Path) -> Kill {
    Kill(
        Command::new(BIN)
            .args(["publish", "--stream", stream, "--file"])
            .arg(wav)
            .args(["--loop", "--quiet", "--frame-samples", "1024"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

fn stream_stats(port: u16) -> Value {
    must_get_json(port, "/api/v1/streams").1["streams"][0].clone()
}

#[test]
fn a_second_publisher_is_refused_counted_and_raises_a_sensor_fault() {
    let dir = tempfile::tempdir().unwrap();
    let stream = unique("twopub");
    let fs = 12_000u32;
    let tone: Vec<f32> = (0..3 * fs as usize)
        .map(|i| (std::f32::consts::TAU * 157.0 * i as f32 / fs as f32).sin())
        .collect();
    let wav = dir.path().join("tone.wav");
    rotorwatch::ingest::file::wav::write(&wav, fs, &[&tone]).unwrap();
    let cfg = dir.path().join("rotorwatch.toml");
    std::fs::write(
        &cfg,
        format!(
            r#"
data_dir = "{data}"
[analysis]
window = 4096
hop = 2048
[[streams]]
name = "{stream}"
channels = 1
sample_rate_hz = {fs}
max_frame_samples = 1024
stale_after_ms = 2000
[[channels]]
id = "a"
stream = "{stream}"
index = 0
machine = "m1"
bearing = "cwru-6205"
speed = {{ source = "fixed", rpm = 1800 }}
"#,
            data = dir.path().join("data").display()
        ),
    )
    .unwrap();
    let port = free_port();
    let mut daemon = Kill(
        Command::new(BIN)
            .args(["serve", "--config"])
            .arg(&cfg)
            .args(["--bind", &format!("127.0.0.1:{port}")])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    wait_until("/healthz", Duration::from_secs(20), || {
        get_json(port, "/healthz").is_some_and(|(s, _)| s == 200)
    });
    let _first = publisher(&stream, &wav);
    wait_until(
        "frames of the first publisher",
        Duration::from_secs(20),
        || stream_stats(port)["frames"].as_u64().unwrap_or(0) >= 20,
    );
    let before = stream_stats(port);
    assert_eq!(before["rejected"]["second_publisher"], 0, "{before}");
    let _second = publisher(&stream, &wav);
    wait_until(
        "the second publisher's frames refused",
        Duration::from_secs(20),
        || {
            stream_stats(port)["rejected"]["second_publisher"]
                .as_u64()
                .unwrap_or(0)
                >= 20
        },
    );
    let frames_then = stream_stats(port)["frames"].as_u64().unwrap();
    wait_until(
        "a sensor fault on the channel",
        Duration::from_secs(20),
        || {
            must_get_json(port, "/api/v1/alarms").1["alarms"]
                .as_array()
                .is_some_and(|a| {
                    a.iter()
                        .any(|x| x["rule"] == "sensor" && x["level"] == "sensor_fault")
                })
        },
    );
    // The first publisher's frames still go through, at its own pace: not two mixed.
    std::thread::sleep(Duration::from_millis(1000));
    let s = stream_stats(port);
    let accepted = s["frames"].as_u64().unwrap() - frames_then;
    let refused = s["rejected"]["second_publisher"].as_u64().unwrap();
    assert!(accepted >= 5, "the first publisher goes on: {s}");
    // Real time at 12 kHz in frames of 1024: about 11.7 frames a second each; two mixed
    // would double the accepted rate and count restarts.
    assert!(
        accepted <= 20,
        "only one publisher accepted: {accepted} in 1 s: {s}"
    );
    assert_eq!(s["restarts"], before["restarts"], "no restart counted: {s}");
    let m = stack::http("GET", port, "/metrics").unwrap().1;
    assert!(
        m.lines()
            .any(|l| l.starts_with("rotorwatch_frames_rejected_total")
                && l.contains("reason=\"second_publisher\"")
                && !l.ends_with(" 0")),
        "the reason's own counter"
    );
    eprintln!("accepted {accepted} in 1 s, refused {refused} so far");
    daemon.0.kill().ok();
    let mut err = String::new();
    if let Some(mut e) = daemon.0.stderr.take() {
        e.read_to_string(&mut err).ok();
    }
    assert!(!err.contains("panicked"), "{err}");
}
