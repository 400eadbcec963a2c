//! The analysis-chain version is bumped on purpose: this test pins the essential numbers
//! of a few fixed inputs (simulated records with fixed seeds, and short excerpts of real
//! records when the data is present) together with the [`CHAIN_VERSION`] they belong to.
//! A change that moves a result fails here until the version is bumped and the pinned
//! figures are updated with it, so a signature library built by another chain is rebuilt,
//! and a change that moves nothing (a comment, a refactor, a test) rebuilds nothing.

use rotorwatch::CHAIN_VERSION;
use rotorwatch::bearing::Catalogue;
use rotorwatch::diagnosis::{Analyzer, Report, Settings, Window};
use rotorwatch::ingest::file::read_recording;
use rotorwatch::signatures::vector::evidence_of;
use rotorwatch::signatures::{LibrarySpec, SignatureClass, simulate_record};
use rotorwatch::sim::params::PAPER_RIG;

mod common;
use common::data;

/// The chain version the figures below were taken with.
const PINNED_VERSION: u32 = 1;

/// The essential numbers of a report: verdict, score, threshold, band, statistics, and
/// every signature slot's evidence. Rounded so that the last bits of a floating-point
/// sum (which may differ between FFT code paths of different processors) do not show.
fn essentials(r: &Report) -> String {
    let (evidence, threshold) = evidence_of(r);
    let band = r.chosen_band().map(|b| b.ses.band);
    format!(
        "{} {:?} score {:.2} line threshold {:.2} band {} kurtosis {:.3} velocity {:.4e} signature threshold {:.2} evidence [{}]",
        r.verdict.class.id(),
        r.verdict.strength,
        r.verdict.score,
        r.line_threshold,
        band.map_or("none".into(), |b| format!("{:.0}-{:.0}", b.lo_hz, b.hi_hz)),
        r.stats.kurtosis,
        r.velocity_rms_unit_s,
        threshold,
        evidence
            .iter()
            .map(|e| format!("{e:.1}"))
            .collect::<Vec<_>>()
            .join(" ")
    )
}

fn check(name: &str, got: &str, pinned: &str) {
    assert_eq!(
        CHAIN_VERSION, PINNED_VERSION,
        "CHAIN_VERSION is {CHAIN_VERSION} but the figures here were pinned with version {PINNED_VERSION}: \
         re-pin them (the output of this test names them) and set PINNED_VERSION"
    );
    assert_eq!(
        got, pinned,
        "{name}: the analysis result changed without a new CHAIN_VERSION; if the change \
         is meant, bump CHAIN_VERSION (src/lib.rs) and pin the new figures with it"
    );
}

fn simulated(class: SignatureClass, size_m: f64, seed: u64) -> String {
    let cat = Catalogue::builtin();
    let rpm = 1750.0;
    let (x, fs) = simulate_record(
        &LibrarySpec::default(),
        PAPER_RIG,
        &cat,
        "cwru-6205",
        rpm,
        class,
        size_m,
        seed,
    )
    .expect("the library's own simulation");
    let mut a = Analyzer::new(Settings::default());
    let r = a.analyze(Window::new(
        &x,
        fs,
        rpm / 60.0,
        cat.get("cwru-6205").unwrap(),
    ));
    essentials(&r)
}

#[test]
fn a_simulated_outer_race_record_gives_its_pinned_result() {
    let got = simulated(SignatureClass::Outer, 0.3e-3, 7);
    println!("{got}");
    check("simulated outer race", &got, PINNED_OUTER);
}

#[test]
fn a_simulated_ball_record_gives_its_pinned_result() {
    let got = simulated(SignatureClass::Ball, 0.6e-3, 11);
    println!("{got}");
    check("simulated ball", &got, PINNED_BALL);
}

/// The first `n` samples of `channel` of a real record, analysed at `rpm` as `bearing`.
fn real(
    path: &std::path::Path,
    channel: &str,
    n: usize,
    fs: f64,
    rpm: f64,
    bearing: &str,
) -> String {
    let rec = read_recording(path).unwrap_or_else(|e| panic!("{e}"));
    let ch = rec
        .channel(channel)
        .unwrap_or_else(|| panic!("{channel} in {}", path.display()));
    let x = &ch.samples[..n.min(ch.samples.len())];
    let cat = Catalogue::builtin();
    let mut a = Analyzer::new(Settings::default());
    essentials(&a.analyze(Window::new(x, fs, rpm / 60.0, cat.get(bearing).unwrap())))
}

#[test]
fn a_short_cwru_excerpt_gives_its_pinned_result() {
    let Some(cwru) = data("cwru") else {
        return;
    };
    let got = real(
        &cwru.join("105.mat"),
        "DE",
        32_768,
        12_000.0,
        1797.0,
        "cwru-6205",
    );
    println!("{got}");
    check("cwru 105.mat excerpt", &got, PINNED_CWRU_105);
}

#[test]
fn a_short_mfpt_excerpt_gives_its_pinned_result() {
    let Some(mfpt) = data("mfpt") else {
        return;
    };
    let got = real(
        &mfpt.join("OuterRaceFault_vload_1.mat"),
        "gs",
        48_828,
        48_828.0,
        1500.0,
        "mfpt",
    );
    println!("{got}");
    check("mfpt outer race excerpt", &got, PINNED_MFPT_OUTER);
}

// The figures of the fixed inputs at PINNED_VERSION.
const PINNED_OUTER: &str = "outer_race Some(Strong) score 418.35 line threshold 5.12 band 0-12800 kurtosis 3.635 velocity 4.7531e-4 signature threshold 5.12 evidence [59.4 108.7 134.1 137.1 0.1 0.0 0.0 135.3 0.0 1.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0 135.1 2.3 11.3 0.3 0.0 0.0 0.2]";
const PINNED_BALL: &str = "ball Some(Strong) score 164.19 line threshold 5.12 band 0-12800 kurtosis 16.291 velocity 6.7143e-4 signature threshold 5.12 evidence [22.5 4.3 5.2 5.1 23.5 0.0 0.0 6.2 0.0 0.0 0.8 0.0 0.0 22.4 24.3 28.1 18.0 17.0 17.3 6.2 5.4 6.3 13.2 27.1 27.3 27.1]";
const PINNED_CWRU_105: &str = "inner_race Some(Strong) score 101.30 line threshold 5.12 band 0-6000 kurtosis 5.279 velocity 2.2896e-5 signature threshold 5.12 evidence [0.4 0.6 43.9 5.9 38.1 3.5 4.2 44.0 6.8 5.4 29.1 9.0 8.7 4.1 3.5 0.1 0.9 0.0 0.0 1.3 0.0 0.0 1.0 0.9 0.0 0.6]";
const PINNED_MFPT_OUTER: &str = "outer_race Some(Clear) score 8.48 line threshold 5.11 band 0-24414 kurtosis 4.659 velocity 1.9378e-4 signature threshold 5.11 evidence [13.0 5.7 3.0 0.6 0.5 0.0 0.0 3.0 0.0 0.0 0.8 0.0 0.0 0.2 0.0 0.0 0.5 0.0 0.0 0.0 0.0 0.0 0.3 0.0 0.2 0.1]";
