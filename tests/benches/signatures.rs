//! The signature library's cost: building the library of one bearing (cwru-6205; healthy
//! plus outer race, inner race and ball at 2 sizes; 20 speeds, 1230–1800 r/min; 2 s
//! recorded each; every core), timed once and printed because one build takes many
//! seconds, and matching one report against it (criterion), which the daemon does once
//! per window.
//!
//! `cargo bench --bench signatures`.

use criterion::{Criterion, criterion_group, criterion_main};
use rotorwatch::bearing::Catalogue;
use rotorwatch::diagnosis::{Analyzer, Settings, Window};
use rotorwatch::signatures::{
    BuildRequest, Library, LibrarySpec, SignatureClass, build, simulate_record,
};
use rotorwatch::sim::params::PAPER_RIG;
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

fn one_bearing() -> (Library, LibrarySpec) {
    let spec = LibrarySpec {
        rpm_from: 1230.0,
        rpm_to: 1800.0,
        rpm_step: 30.0,
        sizes_m: vec![0.3e-3, 0.6e-3],
        record_seconds: 2.0,
        ..LibrarySpec::default()
    };
    let cat = Catalogue::builtin();
    let bearings = vec!["cwru-6205".to_string()];
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let t0 = Instant::now();
    let built = build(
        &BuildRequest {
            spec: &spec,
            model_toml: PAPER_RIG,
            model_source: "built-in",
            catalogue: &cat,
            bearings: &bearings,
            previous: None,
            threads,
            path: Path::new("bench-signatures.json"),
            created_unix_s: 0,
        },
        &mut |_| {},
    )
    .expect("the bench library builds");
    let s = t0.elapsed().as_secs_f64();
    eprintln!(
        "build of one bearing (cwru-6205, {} speeds, {} signatures, {} s each) on {threads} threads: {s:.1} s",
        spec.speeds_rpm().len(),
        built.simulated,
        spec.record_seconds
    );
    (built.library, spec)
}

fn bench(c: &mut Criterion) {
    let (lib, spec) = one_bearing();
    let cat = Catalogue::builtin();
    let b = cat.get("cwru-6205").unwrap();
    // A report the library has not seen: between grid speeds, another size and seed.
    let (x, fs) = simulate_record(
        &spec,
        PAPER_RIG,
        &cat,
        "cwru-6205",
        1745.0,
        SignatureClass::Ball,
        0.45e-3,
        77,
    )
    .unwrap();
    let report = Analyzer::new(Settings::default()).analyze(Window::new(&x, fs, 1745.0 / 60.0, b));
    let m = lib.match_report("cwru-6205", &report).unwrap();
    eprintln!("the benched match: {}", m.summary);
    c.bench_function("match one report (cwru-6205, 1745 r/min)", |bn| {
        bn.iter(|| lib.match_report(black_box("cwru-6205"), black_box(&report)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
