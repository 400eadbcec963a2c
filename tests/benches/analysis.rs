//! The analysis chain's cost: one whole CWRU record (reading excluded; kurtogram, SES,
//! indicators and verdict included), one daemon window of 65,536 samples, and the bare
//! FFTs that window performs, replayed, so that their ratio can be read side by side.
//!
//! `cargo bench --bench analysis`. The record is `cwru/105.mat` from `$ROTORWATCH_DATA`
//! (default `../shared/data`); without it a synthetic impulse train of the same length
//! stands in, and the bench says so.

use criterion::{Criterion, criterion_group, criterion_main};
use rotorwatch::bearing::Catalogue;
use rotorwatch::diagnosis::{Analyzer, Settings};
use rotorwatch::dsp::test_util::impulse_train;
use rotorwatch::dsp::{Complex32, FftEngine, Transform};
use rotorwatch::ingest::file::read_recording;
use std::hint::black_box;
use std::path::{Path, PathBuf};

fn record() -> (Vec<f32>, f64, f64, &'static str) {
    let root = std::env::var_os("ROTORWATCH_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data"));
    match read_recording(&root.join("cwru/105.mat")) {
        Ok(rec) => {
            let rpm = rec.shaft_speed_rpm.as_ref().map_or(1797.0, |s| s.value);
            (
                rec.channel("DE").unwrap().samples.clone(),
                12_000.0,
                rpm / 60.0,
                "cwru/105.mat DE",
            )
        }
        Err(e) => {
            eprintln!("{e}; benchmarking a synthetic impulse train instead");
            (
                impulse_train(12_000.0, 121_265, 162.0, 3_000.0, 0.03, 0.3, 1),
                12_000.0,
                29.95,
                "synthetic",
            )
        }
    }
}

fn replay(fft: &mut FftEngine, log: &[Transform], real: &mut Vec<f32>, spec: &mut Vec<Complex32>) {
    for t in log {
        match *t {
            Transform::Real(n) => {
                real.resize(n, 0.5);
                spec.resize(n / 2 + 1, Complex32::new(0.0, 0.0));
                fft.rfft(&mut real[..n], &mut spec[..n / 2 + 1]);
            }
            Transform::RealInverse(n) => {
                real.resize(n, 0.0);
                spec.resize(n / 2 + 1, Complex32::new(0.1, 0.0));
                fft.irfft(&mut spec[..n / 2 + 1], &mut real[..n]);
            }
            Transform::Complex(n, d) => {
                spec.resize(n, Complex32::new(0.1, 0.2));
                fft.cfft(&mut spec[..n], d);
            }
        }
    }
}

fn bench(c: &mut Criterion) {
    let (x, fs, shaft_hz, name) = record();
    let cat = Catalogue::builtin();
    let bearing = cat.get("cwru-6205").unwrap().clone();
    let mut analyzer = Analyzer::new(Settings::default());
    // Warm the plans so that planning is not timed.
    let r = analyzer.analyze(&x, fs, shaft_hz, &bearing);
    eprintln!(
        "{name}: {} samples, verdict: {}",
        x.len(),
        r.verdict.summary
    );
    c.bench_function("analyze whole CWRU record (121k samples)", |b| {
        b.iter(|| black_box(analyzer.analyze(black_box(&x), fs, shaft_hz, &bearing)))
    });

    // One daemon window: 65,536 samples.
    let w = &x[..65_536];
    analyzer.analyze(w, fs, shaft_hz, &bearing);
    analyzer.fft_mut().start_log();
    analyzer.analyze(w, fs, shaft_hz, &bearing);
    let log = analyzer.fft_mut().take_log();
    let points: usize = log
        .iter()
        .map(|t| match *t {
            Transform::Real(n) | Transform::RealInverse(n) | Transform::Complex(n, _) => n,
        })
        .sum();
    eprintln!(
        "one 65536-sample window performs {} transforms ({points} points in all)",
        log.len()
    );
    let mut group = c.benchmark_group("window 65536");
    group.bench_function("analysis", |b| {
        b.iter(|| black_box(analyzer.analyze(black_box(w), fs, shaft_hz, &bearing)))
    });
    let mut fft = FftEngine::new();
    let (mut real, mut spec) = (Vec::new(), Vec::new());
    replay(&mut fft, &log, &mut real, &mut spec);
    group.bench_function("bare FFTs of the analysis", |b| {
        b.iter(|| replay(&mut fft, black_box(&log), &mut real, &mut spec))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
