//! Replay speed: `rotorwatch replay` of a FEMTO run (default rules, two channels), timed
//! end to end as a user runs it (reading the files, analysing every record, the alarm
//! engine and its database), on `--threads` threads (default 2).
//!
//! ```text
//! cargo bench --bench replay
//! cargo bench --bench replay -- --run Bearing3_1 --repeat 5 --threads 2
//! ```
//! It prints the wall time, the milliseconds per record, the recording's time replayed
//! per second (which the shared runs, thinned to every k-th record, flatter), and what
//! counts for a live sensor: a record stands for 10 s of a FEMTO run, so the speed
//! against real time is 10 s over the time per record, and a whole run of N records
//! (Bearing1_1 has 2803) takes N times the time per record. The target: 1000x real time,
//! a 7.8 h run in under 28 s.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

const BIN: &str = env!("CARGO_BIN_EXE_rotorwatch");

fn main() {
    let mut run = "Bearing1_1".to_string();
    let mut repeat = 3usize;
    let mut threads = 2usize;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        match a.as_str() {
            "--run" => run = it.next().expect("--run NAME"),
            "--repeat" => repeat = it.next().and_then(|v| v.parse().ok()).expect("--repeat N"),
            "--threads" => threads = it.next().and_then(|v| v.parse().ok()).expect("--threads N"),
            _ => {}
        }
    }
    let root = std::env::var_os("ROTORWATCH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    let input = root.join("femto").join(&run);
    if !input.exists() {
        eprintln!(
            "skipping: {} not found (set ROTORWATCH_DATA)",
            input.display()
        );
        return;
    }
    let full_records: f64 = match run.as_str() {
        "Bearing1_1" => 2803.0,
        "Bearing3_1" => 515.0,
        _ => 0.0,
    };
    let tmp = tempfile::tempdir().expect("a temporary directory");
    let mut best = f64::INFINITY;
    let mut last = serde_json::Value::Null;
    for i in 0..repeat {
        let t0 = Instant::now();
        let o = Command::new(BIN)
            .args([
                "replay",
                "--json",
                "-q",
                "--threads",
                &threads.to_string(),
                "--out",
            ])
            .arg(tmp.path().join(format!("r{i}")))
            .arg(&input)
            .output()
            .expect("running rotorwatch replay");
        let wall = t0.elapsed().as_secs_f64();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        last = serde_json::from_slice(&o.stdout).expect("the --json timeline");
        println!("replay {run} #{i}: {wall:.2} s");
        best = best.min(wall);
    }
    let records = last["records"].as_f64().unwrap_or(1.0);
    let per_record = best / records;
    println!(
        "{run}: {records} records in {best:.2} s (best of {repeat}, {threads} threads): {:.1} ms per record; \
         {:.0}x the recording's span; {:.0}x real time at one record per 10 s",
        per_record * 1e3,
        last["duration_h"].as_f64().unwrap_or(0.0) * 3600.0 / best,
        10.0 / per_record
    );
    if full_records > 0.0 {
        println!(
            "the whole run ({full_records} records) at this pace: {:.1} s",
            full_records * per_record
        );
    }
}
