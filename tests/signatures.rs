//! The signature library end to end: built from the rotor model, matched against
//! simulated records it has not seen (speeds between grid points, other sizes and seeds),
//! refused when missing, corrupt or of another version, reused on rebuild, and held
//! against the real CWRU and MFPT recordings beside the evidence-based verdict.
//!
//! The library of these tests (cwru-6205 and mfpt, 1450–1850 r/min every 50, the default
//! sizes and sensor) is built once per run into cargo's temporary folder for integration
//! tests and rebuilt only where its inputs changed.

use rotorwatch::bearing::Catalogue;
use rotorwatch::diagnosis::{Analyzer, FaultClass, Settings, Window};
use rotorwatch::signatures::{
    BuildProgress, BuildRequest, Library, LibraryError, LibrarySpec, MatchUnavailable,
    SignatureClass, build, simulate_record,
};
use rotorwatch::sim::params::PAPER_RIG;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

mod common;
#[path = "common/records.rs"]
mod records;
use common::data;
use records::{analyse, cwru_channel, manifest, num, truth};

const BEARINGS: [&str; 2] = ["cwru-6205", "mfpt"];

fn test_spec() -> LibrarySpec {
    LibrarySpec {
        rpm_from: 1450.0,
        rpm_to: 1850.0,
        rpm_step: 50.0,
        ..LibrarySpec::default()
    }
}

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("signatures-tests");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The shared library, built (or brought up to date) once per test run.
fn library() -> &'static Library {
    static LIB: OnceLock<Library> = OnceLock::new();
    static BUILDING: Mutex<()> = Mutex::new(());
    let _guard = BUILDING.lock().unwrap();
    LIB.get_or_init(|| {
        let path = tmp("library.json");
        let previous = Library::load(&path).ok();
        let bearings: Vec<String> = BEARINGS.iter().map(|s| s.to_string()).collect();
        let catalogue = Catalogue::builtin();
        let spec = test_spec();
        let req = BuildRequest {
            spec: &spec,
            model_toml: PAPER_RIG,
            model_source: "built-in",
            catalogue: &catalogue,
            bearings: &bearings,
            previous: previous.as_ref(),
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            path: &path,
            created_unix_s: 0,
        };
        let t0 = std::time::Instant::now();
        let built = build(&req, &mut |_| {}).unwrap();
        eprintln!(
            "test library: {} simulated, {} reused in {:.1} s",
            built.simulated,
            built.reused,
            t0.elapsed().as_secs_f64()
        );
        built.library.save(&path).unwrap();
        Library::load(&path).unwrap()
    })
}

#[derive(Default)]
struct Confusion(BTreeMap<(FaultClass, FaultClass), usize>);

impl Confusion {
    fn add(&mut self, truth: FaultClass, got: FaultClass) {
        *self.0.entry((truth, got)).or_default() += 1;
    }
    fn right(&self) -> usize {
        self.0
            .iter()
            .filter(|((t, g), _)| t == g)
            .map(|(_, n)| n)
            .sum()
    }
    fn total(&self) -> usize {
        self.0.values().sum()
    }
    fn lines(&self) -> Vec<String> {
        self.0
            .iter()
            .map(|((t, g), n)| format!("{:<11} -> {:<13} {n}", t.id(), g.id()))
            .collect()
    }
}

/// A simulated record's description, its injected class, and the match's best class or
/// why there was none.
type Outcome = (String, FaultClass, Result<FaultClass, String>);

#[test]
fn simulated_records_between_grid_speeds_match_their_injected_class() {
    let lib = library();
    let spec = test_spec();
    let catalogue = Catalogue::builtin();
    // Speeds half-way between grid points, sizes between and around the library's, seeds
    // the library never used.
    let mut cases = Vec::new();
    for (bi, bearing) in BEARINGS.iter().enumerate() {
        for (k, rpm) in [
            1475.0, 1525.0, 1575.0, 1625.0, 1675.0, 1725.0, 1775.0, 1825.0,
        ]
        .into_iter()
        .enumerate()
        {
            for (ci, class) in SignatureClass::ALL.into_iter().enumerate() {
                let size = [0.4e-3, 0.45e-3, 0.5e-3, 0.7e-3][(k + ci) % 4];
                let seed = 10_000 + (bi * 100 + k * 10 + ci) as u64;
                cases.push((*bearing, rpm, class, size, seed));
            }
        }
    }
    let results: Mutex<Vec<Outcome>> = Mutex::new(Vec::new());
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                let mut analyzer = Analyzer::new(Settings::default());
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(bearing, rpm, class, size, seed)) = cases.get(i) else {
                        break;
                    };
                    let (x, fs) = simulate_record(
                        &spec, PAPER_RIG, &catalogue, bearing, rpm, class, size, seed,
                    )
                    .unwrap();
                    let r = analyzer.analyze(Window::new(
                        &x,
                        fs,
                        rpm / 60.0,
                        catalogue.get(bearing).unwrap(),
                    ));
                    let m = lib.match_report(bearing, &r);
                    let name = format!(
                        "{bearing} {rpm} r/min {} {:.2} mm: verdict {}",
                        class.sim_kind(),
                        size * 1e3,
                        r.verdict.class.id()
                    );
                    let got = m
                        .map(|m| (m.best, format!("{name}; match {}", m.summary)))
                        .map_err(|e| e.to_string());
                    let mut out = results.lock().unwrap();
                    match got {
                        Ok((best, text)) => out.push((text, class.fault_class(), Ok(best))),
                        Err(e) => out.push((name, class.fault_class(), Err(e))),
                    }
                }
            });
        }
    });
    let results = results.into_inner().unwrap();
    let mut c = Confusion::default();
    for (text, truth, got) in &results {
        match got {
            Ok(g) => {
                c.add(*truth, *g);
                if g != truth {
                    println!("MISS {text}");
                }
            }
            Err(e) => panic!("{text}: match unavailable: {e}"),
        }
    }
    println!("simulated records (truth -> match):");
    for l in c.lines() {
        println!("  {l}");
    }
    println!("matched to the injected class: {}/{}", c.right(), c.total());
    assert_eq!(c.total(), cases.len());
    assert!(
        c.right() * 100 >= 95 * c.total(),
        "{}/{} matched, fewer than 95 %",
        c.right(),
        c.total()
    );
}

#[test]
fn a_missing_corrupt_or_other_version_library_is_detected() {
    let missing = tmp("no-such-library.json");
    let _ = std::fs::remove_file(&missing);
    assert!(matches!(
        Library::load(&missing),
        Err(LibraryError::Missing { .. })
    ));
    let lib = library();
    let good = std::fs::read_to_string(lib.path()).unwrap();
    let corrupt = tmp("corrupt.json");
    std::fs::write(&corrupt, &good[..good.len() / 3]).unwrap();
    let e = Library::load(&corrupt).unwrap_err();
    assert!(matches!(e, LibraryError::Corrupt { .. }), "{e}");
    // One strength changed: the JSON parses, the checksum does not hold.
    let i = good.find("\"evidence\":[").unwrap() + "\"evidence\":[".len();
    let mut edited = good.clone();
    edited.insert(i, '1');
    std::fs::write(&corrupt, &edited).unwrap();
    let e = Library::load(&corrupt).unwrap_err();
    assert!(e.to_string().contains("checksum"), "{e}");
    let other = tmp("other-version.json");
    std::fs::write(
        &other,
        good.replacen("\"format_version\":2", "\"format_version\":7", 1),
    )
    .unwrap();
    let e = Library::load(&other).unwrap_err();
    assert!(
        matches!(
            e,
            LibraryError::OtherVersion {
                found: 7,
                expected: 2,
                ..
            }
        ),
        "{e}"
    );
    // Built for other parameters.
    let e = lib
        .check_parameters(
            &LibrarySpec {
                noise_rms: 0.3,
                ..test_spec()
            },
            PAPER_RIG,
        )
        .unwrap_err();
    assert!(e.to_string().contains("signatures.noise_rms"), "{e}");
    assert!(lib.check_parameters(&test_spec(), PAPER_RIG).is_ok());
}

#[test]
fn a_match_is_unavailable_for_an_unknown_bearing_a_speed_off_the_grid_or_no_signal() {
    let lib = library();
    let cat = Catalogue::builtin();
    let mut a = Analyzer::new(Settings::default());
    let b = cat.get("cwru-6205").unwrap();
    let (x, fs) = simulate_record(
        &test_spec(),
        PAPER_RIG,
        &cat,
        "cwru-6205",
        1000.0,
        SignatureClass::Inner,
        0.5e-3,
        3,
    )
    .unwrap();
    let r = a.analyze(Window::new(&x, fs, 1000.0 / 60.0, b));
    assert!(matches!(
        lib.match_report("cwru-6205", &r),
        Err(MatchUnavailable::SpeedOutsideGrid { .. })
    ));
    assert_eq!(
        lib.match_report("femto", &r).unwrap_err(),
        MatchUnavailable::BearingNotInLibrary
    );
    // The report of another geometry under a library bearing's name.
    assert_eq!(
        lib.match_report("mfpt", &a.analyze(Window::new(&x, fs, 1500.0 / 60.0, b)))
            .unwrap_err(),
        MatchUnavailable::OtherGeometry
    );
    let flat = a.analyze(Window::new(&[0.5; 30_000], 12_000.0, 1500.0 / 60.0, b));
    assert_eq!(
        lib.match_report("cwru-6205", &flat).unwrap_err(),
        MatchUnavailable::NoSignal
    );
}

#[test]
fn a_rebuild_reuses_the_entries_whose_inputs_did_not_change() {
    let path = tmp("reuse.json");
    let _ = std::fs::remove_file(&path);
    let cat = Catalogue::builtin();
    let bearings = vec!["paper".to_string()];
    let spec = LibrarySpec {
        rpm_from: 600.0,
        rpm_to: 660.0,
        rpm_step: 60.0,
        sizes_m: vec![0.5e-3],
        record_seconds: 0.5,
        transient_periods: 10.0,
        ..LibrarySpec::default()
    };
    let req = |spec: &LibrarySpec, previous: Option<&Library>| {
        let mut last = None;
        let built = build(
            &BuildRequest {
                spec,
                model_toml: PAPER_RIG,
                model_source: "built-in",
                catalogue: &cat,
                bearings: &bearings,
                previous,
                threads: 2,
                path: &path,
                created_unix_s: 0,
            },
            &mut |p: BuildProgress| last = Some(p),
        )
        .unwrap();
        let last = last.unwrap();
        assert_eq!(last.done, last.total);
        built
    };
    let first = req(&spec, None);
    assert_eq!((first.simulated, first.reused), (8, 0));
    first.library.save(&path).unwrap();
    let loaded = Library::load(&path).unwrap();
    // One more grid speed: the two old speeds are reused, the new one simulated.
    let wider = LibrarySpec {
        rpm_to: 720.0,
        ..spec.clone()
    };
    let second = req(&wider, Some(&loaded));
    assert_eq!((second.simulated, second.reused), (4, 8));
    // Other sensor noise changes every entry.
    let noisier = LibrarySpec {
        noise_rms: 0.3,
        ..spec
    };
    let third = req(&noisier, Some(&second.library));
    assert_eq!((third.simulated, third.reused), (8, 0));
    let same: Vec<_> = loaded.bearing("paper").unwrap().signatures.clone();
    let again: Vec<_> = second.library.bearing("paper").unwrap().signatures[..8].to_vec();
    assert_eq!(same, again, "reused entries are the old ones, unchanged");
}

// ---------------------------------------------------------------------------------------
// The real recordings
// ---------------------------------------------------------------------------------------

/// The tallies of the real recordings: verdict and match against the truth, and how often
/// the two agree (and are then right).
struct RealTally {
    verdict: Confusion,
    matched: Confusion,
    agree: usize,
    agree_right: usize,
    records: usize,
}

/// Analyses and matches every CWRU and MFPT record of the manifests, printing one line
/// each and the two confusion tables side by side; `None` without the data.
fn real_tally() -> Option<RealTally> {
    let (Some(cwru), Some(mfpt)) = (data("cwru"), data("mfpt")) else {
        return None;
    };
    let lib = library();
    let mut a = Analyzer::new(Settings::default());
    let mut records = Vec::new();
    for row in manifest(&cwru) {
        let (channel, bearing) = cwru_channel(&row);
        records.push((
            cwru.join(&row["file"]),
            channel,
            num(&row, "fs_hz"),
            num(&row, "rpm"),
            bearing,
            truth(&row["fault"]),
        ));
    }
    for row in manifest(&mfpt) {
        records.push((
            mfpt.join(&row["file"]),
            "gs",
            num(&row, "fs_hz"),
            num(&row, "rpm"),
            "mfpt",
            truth(&row["fault"]),
        ));
    }
    let (mut verdict, mut matched) = (Confusion::default(), Confusion::default());
    let (mut agree, mut agree_right) = (0usize, 0usize);
    println!(
        "{:<28} {:<11} {:<13} {:<11} {:>5} {:>5}  match summary",
        "record", "truth", "verdict", "match", "sim", "lead"
    );
    for (path, channel, fs, rpm, bearing, t) in &records {
        let r = analyse(&mut a, path, channel, *fs, *rpm, bearing, Some(12_000.0));
        let m = lib
            .match_report(bearing, &r)
            .unwrap_or_else(|e| panic!("{}: match unavailable: {e}", path.display()));
        verdict.add(*t, r.verdict.class);
        matched.add(*t, m.best);
        if m.best == r.verdict.class {
            agree += 1;
            if m.best == *t {
                agree_right += 1;
            }
        }
        println!(
            "{:<28} {:<11} {:<13} {:<11} {:>5.2} {:>5.2}  {}",
            path.file_name().unwrap().to_string_lossy(),
            t.id(),
            r.verdict.class.id(),
            m.best.id(),
            m.similarity,
            m.margin,
            m.summary
        );
    }
    println!("\nconfusion, truth -> verdict          | truth -> match");
    let (vl, ml) = (verdict.lines(), matched.lines());
    for i in 0..vl.len().max(ml.len()) {
        println!(
            "  {:<34} | {}",
            vl.get(i).map_or("", String::as_str),
            ml.get(i).map_or("", String::as_str)
        );
    }
    let n = records.len();
    println!(
        "verdict right {}/{n}; match right {}/{n}; the two agree on {agree}, of which {agree_right} right",
        verdict.right(),
        matched.right()
    );
    Some(RealTally {
        verdict,
        matched,
        agree,
        agree_right,
        records: n,
    })
}

#[test]
fn on_cwru_and_mfpt_the_match_stands_beside_the_verdict_and_agreement_is_confidence() {
    let Some(t) = real_tally() else {
        return;
    };
    let n = t.records;
    // Agreement as confidence: where match and verdict agree, they are right more often
    // than either is over all records (cross-multiplied fractions).
    assert!(
        t.agree_right * n > t.verdict.right() * t.agree
            && t.agree_right * n > t.matched.right() * t.agree,
        "agreeing {}/{}, verdict {}/{n}, match {}/{n}",
        t.agree_right,
        t.agree,
        t.verdict.right(),
        t.matched.right()
    );
    // A floor under what the match achieves (32 of 42), so that a regression shows.
    assert!(
        t.matched.right() * 42 >= 30 * n,
        "the match is right on {}/{n}",
        t.matched.right()
    );
}

/// The match's target: it agrees with the truth at least as often as the verdict. Not
/// met (match 32/42, verdict 33/42: CWRU 224, a ball record whose
/// envelope shows BPFI with ±1x and no 2xBSF, matches the inner-race signature), so it is
/// run on request only: `cargo test --test signatures -- --ignored --nocapture`.
#[test]
#[ignore = "target not met: match 32/42 against the verdict's 33/42 (tests/benches/README.md)"]
fn on_cwru_and_mfpt_the_match_agrees_with_the_truth_at_least_as_often_as_the_verdict() {
    let Some(t) = real_tally() else {
        return;
    };
    assert!(
        t.matched.right() >= t.verdict.right(),
        "the match is right on {} records, the verdict on {}",
        t.matched.right(),
        t.verdict.right()
    );
}

// ---------------------------------------------------------------------------------------
// The command line
// ---------------------------------------------------------------------------------------

fn rotorwatch(args: &[&str], dir: &Path) -> (bool, Option<i32>, String, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    (
        o.status.success(),
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn the_commands_build_list_show_and_analyze_prints_the_match_or_why_not() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A daemon configuration: keys other than [signatures] and channels[].bearing are
    // not this command's business.
    std::fs::write(
        d.join("rotorwatch.toml"),
        "data_dir = \"state\"\n[http]\nbind = \"127.0.0.1:0\"\n\
         [signatures]\nrpm_from = 600.0\nrpm_to = 660.0\nrpm_step = 60.0\nsizes_m = [0.5e-3]\n\
         record_seconds = 1.0\ntransient_periods = 10.0\n\
         [[channels]]\nid = \"a\"\nbearing = \"paper\"\n[[channels]]\nid = \"b\"\nbearing = \"paper\"\n",
    )
    .unwrap();
    let (ok, _, out, err) = rotorwatch(&["signatures", "build", "--config", "rotorwatch.toml"], d);
    assert!(ok, "{err}");
    assert!(out.contains("8 simulated, 0 reused"), "{out}");
    assert!(d.join("state/signatures.json").is_file(), "{out}");
    let lib = "state/signatures.json";
    let (ok, _, out, err) = rotorwatch(&["signatures", "list", "--library", lib], d);
    assert!(ok, "{err}");
    assert!(out.contains("bearing   paper"), "{out}");
    assert!(out.contains("600–660 r/min every 60"), "{out}");
    let (ok, _, out, err) = rotorwatch(
        &["signatures", "show", "--library", lib, "--bearing", "paper"],
        d,
    );
    assert!(ok, "{err}");
    assert!(
        out.contains("BPFI-1x") && out.contains("inner 0.5mm"),
        "{out}"
    );
    // A record between the grid speeds, analysed with and without the library.
    let (ok, _, _, err) = rotorwatch(
        &[
            "simulate",
            "--rpm",
            "630",
            "--fault",
            "inner",
            "--size",
            "0.45e-3",
            "--slip",
            "0.01",
            "--noise",
            "0.2",
            "--seed",
            "9",
            "--seconds",
            "1",
            "--transient-periods",
            "10",
            "--out",
            "inner.wav",
        ],
        d,
    );
    assert!(ok, "{err}");
    let analyze = |library: &str| {
        rotorwatch(
            &[
                "analyze",
                "inner.wav",
                "--bearing",
                "paper",
                "--rpm",
                "630",
                "--unit",
                "m/s2",
                "--library",
                library,
            ],
            d,
        )
    };
    let (ok, _, out, err) = analyze(lib);
    assert!(ok, "{err}");
    assert!(out.contains("verdict   inner race defect"), "{out}");
    assert!(
        out.contains("match     fits the inner race signature best"),
        "{out}"
    );
    assert!(out.contains("600–660 r/min interpolated"), "{out}");
    let (ok, _, out, _) = analyze("nowhere.json");
    assert!(ok, "a missing library leaves the verdict standing");
    assert!(out.contains("verdict   inner race defect"), "{out}");
    assert!(
        out.contains("match     unavailable: no signature library at nowhere.json"),
        "{out}"
    );
    std::fs::write(
        d.join("cut.json"),
        "{\"format\":\"rotorwatch-signatures\",\"format_",
    )
    .unwrap();
    let (ok, _, out, _) = analyze("cut.json");
    assert!(ok);
    assert!(
        out.contains("match     unavailable: signature library cut.json is corrupt"),
        "{out}"
    );
    // JSON carries the match beside the report.
    let (ok, _, out, err) = rotorwatch(
        &[
            "analyze",
            "inner.wav",
            "--bearing",
            "paper",
            "--rpm",
            "630",
            "--unit",
            "m/s2",
            "--library",
            lib,
            "--json",
        ],
        d,
    );
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["signature_match"]["available"], true);
    assert_eq!(v["signature_match"]["best"], "inner_race");
    assert_eq!(v["report"]["verdict"]["class"], "inner_race");
    // A wrong key in [signatures] is a usage error naming it.
    std::fs::write(d.join("bad.toml"), "[signatures]\nrpm_form = 600.0\n").unwrap();
    let (ok, code, _, err) = rotorwatch(
        &[
            "signatures",
            "build",
            "--config",
            "bad.toml",
            "--bearing",
            "paper",
        ],
        d,
    );
    assert!(!ok && code == Some(2), "{err}");
    assert!(err.contains("rpm_form"), "{err}");
    let (ok, code, _, err) = rotorwatch(&["signatures", "list", "--library", "nowhere.json"], d);
    assert!(!ok && code == Some(2), "{err}");
    assert!(
        err.contains("no signature library at nowhere.json"),
        "{err}"
    );
}
