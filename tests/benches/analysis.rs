//! The analysis chain's cost: one whole CWRU record (reading excluded; kurtogram, SES,
//! indicators and verdict included), one daemon window of 65,536 samples, and the bare
//! FFTs that window performs, replayed, so that their ratio can be read side by side; and
//! the daemon's steady state: a 65,536-sample window at 25.6 kHz analysed with the
//! kurtogram of an earlier window (the daemon reuses it for 3 windows of 4), plus the
//! spectra and lines it serves.
//!
//! `cargo bench --bench analysis`. The record is `cwru/105.mat` from `$ROTORWATCH_DATA`
//! (default `../shared/data`); without it a synthetic impulse train of the same length
//! stands in, and the bench says so.
//!
//! With `ROTORWATCH_BENCH_REPEAT=K` the binary skips criterion and runs each case K times
//! in `measured_*` functions, for an instruction count that other builds on the machine
//! do not disturb:
//! `valgrind --tool=callgrind --collect-atstart=no --toggle-collect='*measured_steady*' target/release/deps/analysis-…`.
//!
//! With `ROTORWATCH_BENCH_RATIO=K` it skips criterion and times K pairs, each one analysis
//! of a window followed by the replay of its bare FFTs, and prints the medians and the
//! median of the pairs' ratios. On a shared machine whose speed drifts from one second to
//! the next, two criterion groups run a few seconds apart can disagree on the ratio by a
//! third; a ratio taken within each pair, a millisecond apart, does not drift so.

use criterion::{Criterion, criterion_group};
use rotorwatch::bearing::{BearingGeometry, Catalogue};
use rotorwatch::diagnosis::{Analyzer, Report, Settings, Speed, Window};
use rotorwatch::dsp::test_util::impulse_train;
use rotorwatch::dsp::{Complex32, FftEngine, Kurtogram, Transform};
use rotorwatch::ingest::file::read_recording;
use rotorwatch::monitor::report::{envelope_view, lines_view};
use rotorwatch::rng::Rng;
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

/// A daemon channel's window: 65,536 samples at 25.6 kHz of a machine at 1800 r/min, an
/// outer-race impact series ringing at 3 kHz in noise, with a 1x line (as the throughput
/// bench publishes on every fourth channel).
fn daemon_window(bearing: &BearingGeometry) -> (Vec<f32>, f64, f64) {
    let (fs, shaft_hz) = (25_600.0, 30.0);
    let bpfo = bearing.orders().at(shaft_hz).bpfo_hz;
    let mut rng = Rng::new(17);
    let x = impulse_train(fs, 65_536, bpfo, 3_000.0, 0.03, 0.0, 5)
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let t = i as f64 / fs;
            (f64::from(v) + 0.3 * rng.normal() + 0.2 * (std::f64::consts::TAU * shaft_hz * t).sin())
                as f32
        })
        .collect();
    (x, fs, shaft_hz)
}

/// One steady-state window of the daemon: the window copied out of its ring (here, out
/// of `x`) into `buf`, the analysis with a reused kurtogram on that copy, and what the
/// daemon forms from it for serving (the envelope view and the lines; the raw spectrum
/// is formed only when asked for).
fn steady_window(
    analyzer: &mut Analyzer,
    x: &[f32],
    buf: &mut Vec<f32>,
    fs: f64,
    shaft_hz: f64,
    bearing: &BearingGeometry,
    k: &Kurtogram,
) -> usize {
    buf.clear();
    buf.extend_from_slice(x);
    let r = analyzer
        .analyze(Window::consuming(buf, fs, Speed::Known(shaft_hz), bearing).reusing(Some(k)));
    let env = r.chosen_band().map(|b| envelope_view(&b.ses));
    let lines = lines_view(&r);
    black_box(&r);
    env.map_or(0, |e| e.values.len()) + lines.len()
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

/// The transforms of one analysis of `x`, as performed.
fn transforms_of(analyzer: &mut Analyzer, run: impl Fn(&mut Analyzer) -> Report) -> Vec<Transform> {
    run(analyzer);
    analyzer.fft_mut().start_log();
    run(analyzer);
    let log = analyzer.fft_mut().take_log();
    let points: usize = log
        .iter()
        .map(|t| match *t {
            Transform::Real(n) | Transform::RealInverse(n) | Transform::Complex(n, _) => n,
        })
        .sum();
    eprintln!("  {} transforms ({points} points in all)", log.len());
    log
}

/// The real forward FFT of the engine (rustfft's complex FFT of half the length, then
/// the separation of the two spectra) beside realfft's, at the lengths an analysis uses.
fn bench_real_fft(c: &mut Criterion) {
    use realfft::RealFftPlanner;
    let mut rng = Rng::new(5);
    for n in [65_536usize, 16_384, 120_960] {
        let x: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
        let mut group = c.benchmark_group(format!("real FFT of {n} samples"));
        let (mut input, mut out) = (x.clone(), vec![Complex32::new(0.0, 0.0); n / 2 + 1]);
        let mut fft = FftEngine::new();
        group.bench_function("FftEngine::rfft", |b| {
            b.iter(|| {
                input.copy_from_slice(&x);
                fft.rfft(&mut input, &mut out);
                black_box(&out);
            })
        });
        let plan = RealFftPlanner::<f32>::new().plan_fft_forward(n);
        let mut scratch = plan.make_scratch_vec();
        group.bench_function("realfft", |b| {
            b.iter(|| {
                input.copy_from_slice(&x);
                plan.process_with_scratch(&mut input, &mut out, &mut scratch)
                    .unwrap();
                black_box(&out);
            })
        });
        group.finish();
    }
}

fn bench(c: &mut Criterion) {
    bench_real_fft(c);
    let (x, fs, shaft_hz, name) = record();
    let cat = Catalogue::builtin();
    let bearing = cat.get("cwru-6205").unwrap().clone();
    let mut analyzer = Analyzer::new(Settings::default());
    // Warm the plans so that planning is not timed.
    let r = analyzer.analyze(Window::new(&x, fs, shaft_hz, &bearing));
    eprintln!(
        "{name}: {} samples, verdict: {}",
        x.len(),
        r.verdict.summary()
    );
    c.bench_function("analyze whole CWRU record (121k samples)", |b| {
        b.iter(|| black_box(analyzer.analyze(Window::new(black_box(&x), fs, shaft_hz, &bearing))))
    });

    // One daemon window: 65,536 samples.
    let w = &x[..65_536];
    eprintln!("one 65536-sample window of {name}:");
    let log = transforms_of(&mut analyzer, |a| {
        a.analyze(Window::new(w, fs, shaft_hz, &bearing))
    });
    let mut group = c.benchmark_group("window 65536");
    group.bench_function("analysis", |b| {
        b.iter(|| black_box(analyzer.analyze(Window::new(black_box(w), fs, shaft_hz, &bearing))))
    });
    let mut fft = FftEngine::new();
    let (mut real, mut spec) = (Vec::new(), Vec::new());
    replay(&mut fft, &log, &mut real, &mut spec);
    group.bench_function("bare FFTs of the analysis", |b| {
        b.iter(|| replay(&mut fft, black_box(&log), &mut real, &mut spec))
    });
    group.finish();

    // The daemon's steady state: 25.6 kHz, kurtogram reused.
    let (dx, dfs, dshaft) = daemon_window(&bearing);
    let k = analyzer
        .analyze(Window::new(&dx, dfs, dshaft, &bearing))
        .kurtogram
        .unwrap();
    let r = analyzer.analyze(Window::new(&dx, dfs, dshaft, &bearing).reusing(Some(&k)));
    eprintln!(
        "daemon window (65536 samples at 25.6 kHz, kurtogram reused): verdict: {}",
        r.verdict.summary()
    );
    let log = transforms_of(&mut analyzer, |a| {
        a.analyze(Window::new(&dx, dfs, dshaft, &bearing).reusing(Some(&k)))
    });
    c.bench_function(
        "time-domain statistics of one window (65536 samples)",
        |b| b.iter(|| black_box(rotorwatch::dsp::TimeStats::of(black_box(&dx)))),
    );
    let mut rng = Rng::new(3);
    let noise: Vec<f32> = (0..dx.len()).map(|_| rng.normal() as f32).collect();
    c.bench_function(
        "time-domain statistics of white noise (65536 samples)",
        |b| b.iter(|| black_box(rotorwatch::dsp::TimeStats::of(black_box(&noise)))),
    );
    let mut group = c.benchmark_group("daemon window 65536 at 25.6 kHz, kurtogram reused");
    let mut buf = Vec::new();
    group.bench_function("analysis and served views", |b| {
        b.iter(|| {
            black_box(steady_window(
                &mut analyzer,
                black_box(&dx),
                &mut buf,
                dfs,
                dshaft,
                &bearing,
                &k,
            ))
        })
    });
    replay(&mut fft, &log, &mut real, &mut spec);
    group.bench_function("bare FFTs of the analysis", |b| {
        b.iter(|| replay(&mut fft, black_box(&log), &mut real, &mut spec))
    });
    group.finish();
}

#[inline(never)]
fn measured_record(
    a: &mut Analyzer,
    x: &[f32],
    fs: f64,
    shaft_hz: f64,
    b: &BearingGeometry,
    k: usize,
) {
    for _ in 0..k {
        black_box(a.analyze(Window::new(black_box(x), fs, shaft_hz, b)));
    }
}

#[inline(never)]
fn measured_window(
    a: &mut Analyzer,
    x: &[f32],
    fs: f64,
    shaft_hz: f64,
    b: &BearingGeometry,
    k: usize,
) {
    for _ in 0..k {
        black_box(a.analyze(Window::new(black_box(x), fs, shaft_hz, b)));
    }
}

#[inline(never)]
fn measured_steady(
    a: &mut Analyzer,
    x: &[f32],
    fs: f64,
    shaft_hz: f64,
    b: &BearingGeometry,
    kurtogram: &Kurtogram,
    k: usize,
) {
    let mut buf = Vec::new();
    for _ in 0..k {
        black_box(steady_window(
            a,
            black_box(x),
            &mut buf,
            fs,
            shaft_hz,
            b,
            kurtogram,
        ));
    }
}

#[inline(never)]
fn measured_bare_ffts(fft: &mut FftEngine, log: &[Transform], k: usize) {
    let (mut real, mut spec) = (Vec::new(), Vec::new());
    for _ in 0..k {
        replay(fft, black_box(log), &mut real, &mut spec);
    }
}

/// The cases run `k` times each, without criterion (for callgrind).
fn repeat(k: usize) {
    let (x, fs, shaft_hz, name) = record();
    let cat = Catalogue::builtin();
    let bearing = cat.get("cwru-6205").unwrap().clone();
    let mut a = Analyzer::new(Settings::default());
    a.analyze(Window::new(&x, fs, shaft_hz, &bearing));
    measured_record(&mut a, &x, fs, shaft_hz, &bearing, k);
    let w = &x[..65_536];
    eprintln!("one 65536-sample window of {name}:");
    let log = transforms_of(&mut a, |a| {
        a.analyze(Window::new(w, fs, shaft_hz, &bearing))
    });
    measured_window(&mut a, w, fs, shaft_hz, &bearing, k);
    let mut fft = FftEngine::new();
    measured_bare_ffts(&mut fft, &log, 1);
    measured_bare_ffts(&mut fft, &log, k);
    let (dx, dfs, dshaft) = daemon_window(&bearing);
    let kg = a
        .analyze(Window::new(&dx, dfs, dshaft, &bearing))
        .kurtogram
        .unwrap();
    eprintln!("daemon window:");
    transforms_of(&mut a, |a| {
        a.analyze(Window::new(&dx, dfs, dshaft, &bearing).reusing(Some(&kg)))
    });
    measured_steady(&mut a, &dx, dfs, dshaft, &bearing, &kg, k);
}

/// Median and the 10th and 90th percentiles of `v` (sorted in place).
fn quantiles(v: &mut [f64]) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.1), at(0.9))
}

/// Times `pairs` pairs of (`analysis`, `ffts`), one after the other, and prints the
/// medians and the median ratio within a pair.
fn paired(label: &str, pairs: usize, mut analysis: impl FnMut(), mut ffts: impl FnMut()) {
    use std::time::Instant;
    for _ in 0..pairs.min(20) {
        analysis();
        ffts();
    }
    let (mut ta, mut tf, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..pairs {
        let t0 = Instant::now();
        analysis();
        let t1 = Instant::now();
        ffts();
        let t2 = Instant::now();
        let (a, f) = ((t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64());
        ta.push(a);
        tf.push(f);
        ratio.push(a / f);
    }
    let (a, _, _) = quantiles(&mut ta);
    let (f, _, _) = quantiles(&mut tf);
    let (r, r10, r90) = quantiles(&mut ratio);
    println!(
        "{label}: {pairs} pairs; analysis median {:.1} us, its bare FFTs median {:.1} us; ratio within a pair: median {r:.2} (10-90 %: {r10:.2}-{r90:.2})",
        a * 1e6,
        f * 1e6
    );
}

/// The window analyses against their bare FFTs, pair by pair (no criterion).
fn ratios(pairs: usize) {
    let (x, fs, shaft_hz, name) = record();
    let cat = Catalogue::builtin();
    let bearing = cat.get("cwru-6205").unwrap().clone();
    let mut a = Analyzer::new(Settings::default());
    let w = &x[..65_536];
    eprintln!("one 65536-sample window of {name}:");
    let log = transforms_of(&mut a, |a| {
        a.analyze(Window::new(w, fs, shaft_hz, &bearing))
    });
    let mut fft = FftEngine::new();
    let (mut real, mut spec) = (Vec::new(), Vec::new());
    paired(
        &format!("window 65536 of {name}"),
        pairs,
        || {
            black_box(a.analyze(Window::new(black_box(w), fs, shaft_hz, &bearing)));
        },
        || replay(&mut fft, black_box(&log), &mut real, &mut spec),
    );
    let (dx, dfs, dshaft) = daemon_window(&bearing);
    let kg = a
        .analyze(Window::new(&dx, dfs, dshaft, &bearing))
        .kurtogram
        .unwrap();
    eprintln!("daemon window:");
    let log = transforms_of(&mut a, |a| {
        a.analyze(Window::new(&dx, dfs, dshaft, &bearing).reusing(Some(&kg)))
    });
    let mut buf = Vec::new();
    paired(
        "daemon window 65536 at 25.6 kHz, kurtogram reused, with served views",
        pairs,
        || {
            black_box(steady_window(
                &mut a,
                black_box(&dx),
                &mut buf,
                dfs,
                dshaft,
                &bearing,
                &kg,
            ));
        },
        || replay(&mut fft, black_box(&log), &mut real, &mut spec),
    );
}

criterion_group!(benches, bench);

fn main() {
    if let Some(k) = std::env::var("ROTORWATCH_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        repeat(k);
        return;
    }
    if let Some(k) = std::env::var("ROTORWATCH_BENCH_RATIO")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        ratios(k);
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
