//! What the tests on the real recordings share: the data sets' `manifest.csv` rows, the
//! truth they name, the analysis of one record as the harness performs it, and a record
//! at twice its rate. Included with `#[path]` by the test files that read the manifests
//! (not by every user of `common`, which would then carry these unused).

use rotorwatch::bearing::Catalogue;
use rotorwatch::diagnosis::{Analyzer, FaultClass, Report, Window};
use rotorwatch::dsp::resample::decimate;
use rotorwatch::ingest::file::read_recording;
use std::collections::BTreeMap;
use std::path::Path;

/// Rows of a manifest.csv as maps from column name to cell (cells may be quoted).
pub fn manifest(dir: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("manifest.csv")).expect("manifest.csv");
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(|s| s.trim().to_string())
        .collect();
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let mut cells = Vec::new();
            let mut cur = String::new();
            let mut quoted = false;
            for ch in l.chars() {
                match ch {
                    '"' => quoted = !quoted,
                    ',' if !quoted => cells.push(std::mem::take(&mut cur)),
                    _ => cur.push(ch),
                }
            }
            cells.push(cur);
            header.iter().cloned().zip(cells).collect()
        })
        .collect()
}

/// The number that leads a manifest cell (`1797 (nominal; …)` reads 1797).
pub fn num(row: &BTreeMap<String, String>, key: &str) -> f64 {
    row[key]
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("manifest column {key} of {:?} is not a number", row["file"]))
}

/// The class a manifest's fault column names (`outer@6` is an outer race).
pub fn truth(fault: &str) -> FaultClass {
    match fault.split('@').next().unwrap() {
        "normal" => FaultClass::Normal,
        "inner" => FaultClass::InnerRace,
        "outer" => FaultClass::OuterRace,
        "ball" => FaultClass::Ball,
        other => panic!("unknown fault {other:?} in manifest"),
    }
}

/// The channel and bearing of a CWRU row: the fan end and its 6203 for fan-end data
/// sets, else the drive end and its 6205.
pub fn cwru_channel(row: &BTreeMap<String, String>) -> (&'static str, &'static str) {
    if row["dataset"].contains("FE") {
        ("FE", "cwru-6203")
    } else {
        ("DE", "cwru-6205")
    }
}

/// Analyses `channel` of the recording at `path` (else its first channel) as `bearing`,
/// brought to `target_fs` by an integer anti-alias decimation where its rate is a
/// multiple of it.
pub fn analyse(
    analyzer: &mut Analyzer,
    path: &Path,
    channel: &str,
    fs: f64,
    rpm: f64,
    bearing: &str,
    target_fs: Option<f64>,
) -> Report {
    let rec = read_recording(path).unwrap_or_else(|e| panic!("{e}"));
    let ch = rec
        .channel(channel)
        .or_else(|| rec.channels.first())
        .unwrap();
    let (x, fs) = match target_fs {
        Some(t) if fs > t && (fs / t).fract() == 0.0 => {
            let k = (fs / t) as usize;
            (decimate(&ch.samples, k), fs / k as f64)
        }
        _ => (ch.samples.clone(), fs),
    };
    let cat = Catalogue::builtin();
    analyzer.analyze(Window::new(&x, fs, rpm / 60.0, cat.get(bearing).unwrap()))
}

/// `x` at twice its rate: zero-stuffed, low-passed by `h` (gain 2, delay compensated),
/// plus a white Gaussian floor 80 dB under its RMS (a fixed generator seeded by `seed`).
// Used by the tests at other sample rates only (accuracy, separated view).
#[allow(dead_code)]
pub fn upsample_by_two(x: &[f32], h: &[f32], seed: u64) -> Vec<f32> {
    let mid = h.len() / 2;
    let n = 2 * x.len();
    let rms = (x.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / x.len() as f64).sqrt();
    let sigma = 1e-4 * rms;
    let mut rng = rotorwatch::rng::Rng::new(seed);
    (0..n)
        .map(|j| {
            // Output j sums h[k]·s[j + mid − k] over the stuffed input s, whose odd
            // samples are zero: only the k of j + mid's parity contribute.
            let mut acc = 0.0f64;
            let mut k = (j + mid) % 2;
            while k < h.len() {
                let t = j + mid;
                if t >= k {
                    let i = t - k;
                    if i.is_multiple_of(2) && i / 2 < x.len() {
                        acc += f64::from(h[k]) * f64::from(x[i / 2]);
                    }
                }
                k += 2;
            }
            let g = rng.normal();
            (2.0 * acc + sigma * g) as f32
        })
        .collect()
}
