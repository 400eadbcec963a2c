//! The `rotorwatch` binary as a user runs it: `analyze` on real recordings (report, JSON,
//! plots, segments, several files) and its errors for bad input.

use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::data;

fn rotorwatch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args(args)
        .output()
        .expect("run rotorwatch")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn analyze_reports_an_inner_race_record_with_its_sources() {
    let Some(f) = data("cwru/105.mat") else {
        return;
    };
    let o = rotorwatch(&["analyze", f.to_str().unwrap()]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        out.contains("variable X105RPM"),
        "speed source missing:\n{out}"
    );
    assert!(
        out.contains("the data set's manifest.csv"),
        "rate source missing:\n{out}"
    );
    assert!(out.contains("BPFI"), "{out}");
    assert!(out.contains("verdict   inner race defect"), "{out}");
}

#[test]
fn analyze_json_is_one_object_per_file() {
    let (Some(a), Some(b)) = (
        data("cwru/130.mat"),
        data("mfpt/InnerRaceFault_vload_1.mat"),
    ) else {
        return;
    };
    let o = rotorwatch(&[
        "analyze",
        "--json",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    let objs: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(objs.len(), 2);
    assert_eq!(objs[0]["report"]["verdict"]["class"], "outer_race");
    assert_eq!(objs[1]["report"]["verdict"]["class"], "inner_race");
    assert_eq!(objs[1]["fs_hz"]["source"], "struct field bearing.sr");
    assert!(
        objs[0]["report"]["frequencies"]["bpfo_hz"]
            .as_f64()
            .unwrap()
            > 100.0
    );
}

#[test]
fn analyze_draws_svg_and_png_plots() {
    let Some(f) = data("cwru/222.mat") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for ext in ["svg", "png"] {
        let out = dir.path().join(format!("p.{ext}"));
        let o = rotorwatch(&[
            "analyze",
            f.to_str().unwrap(),
            "--plot",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o).1);
        let bytes = std::fs::read(&out).unwrap();
        assert!(bytes.len() > 10_000, "{ext} plot is {} bytes", bytes.len());
        if ext == "svg" {
            let s = String::from_utf8(bytes).unwrap();
            assert!(s.contains("2xBSF") && s.contains("BPFO"), "markers missing");
        } else {
            assert_eq!(&bytes[1..4], b"PNG");
        }
    }
}

#[test]
fn segments_of_the_ims_excerpt_end_in_no_signal() {
    let Some(f) = data("ims/OF.mat") else { return };
    let o = rotorwatch(&[
        "analyze",
        f.to_str().unwrap(),
        "--rpm",
        "2000",
        "--fs",
        "20000",
        "--bearing",
        "ims-za2115",
        "--segment",
        "20480",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    let blocks: Vec<&str> = out.lines().filter(|l| l.starts_with("block ")).collect();
    assert_eq!(blocks.len(), 6, "{out}");
    assert!(
        blocks[4].contains("no signal") && blocks[5].contains("no signal"),
        "{out}"
    );
    assert!(!blocks[0].contains("no signal"));
}

#[test]
fn a_speed_estimated_from_the_spectrum_finds_the_files_own_and_keeps_the_verdict() {
    let Some(f) = data("cwru/130.mat") else {
        return;
    };
    let f = f.to_str().unwrap();
    // The file says 1796 r/min; searched for within ±5 % of 1750, from the spectrum alone.
    let o = rotorwatch(&["analyze", f, "-q", "--rpm-near", "1750"]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("outer race defect"), "{out}");
    let rpm: f64 = out
        .split("(speed ")
        .nth(1)
        .and_then(|t| t.split(" r/min, estimated)").next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no estimated speed in {out}"));
    assert!((rpm - 1796.0).abs() < 0.005 * 1796.0, "{rpm} r/min");
    // The full report gives the estimate and the defect frequencies at it.
    let o = rotorwatch(&["analyze", f, "--rpm-near", "1750"]);
    let (out, _) = text(&o);
    assert!(out.contains("at the nominal speed: FTF"), "{out}");
    assert!(out.contains("estimated from 5 shaft harmonics"), "{out}");
    // A speed given and a speed to estimate contradict each other; a range wider than
    // half the speed is no nominal speed.
    let o = rotorwatch(&["analyze", f, "--rpm", "1796", "--rpm-near", "1750"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("cannot be used with"), "{}", text(&o).1);
    let o = rotorwatch(&["analyze", f, "--rpm-near", "1750", "--rpm-tolerance", "0.7"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("--rpm-tolerance 0.7"), "{}", text(&o).1);
    let o = rotorwatch(&["analyze", f, "--rpm-near=-5"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("not positive"), "{}", text(&o).1);
    // Noise has no shaft comb: the nominal speed stands, and the line says so.
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("noise.csv");
    let mut state = 12_345u64;
    let rows: String = (0..40_000)
        .map(|_| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            format!("{}\n", (state >> 40) as f64 / f64::from(1u32 << 24) - 0.5)
        })
        .collect();
    std::fs::write(&csv, rows).unwrap();
    let o = rotorwatch(&[
        "analyze",
        csv.to_str().unwrap(),
        "-q",
        "--fs",
        "10000",
        "--bearing",
        "paper",
        "--rpm-near",
        "600",
    ]);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        out.contains("(speed 600.0 r/min, nominal: no shaft comb stands out)"),
        "{out}"
    );
}

#[test]
fn missing_metadata_and_bad_files_are_clear_errors() {
    let Some(f) = data("ims/OF.mat") else { return };
    // The IMS manifest gives rate and speed, but nothing says which bearing: exit 2.
    let o = rotorwatch(&["analyze", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("--bearing"), "{}", text(&o).1);
    // A bare CSV carries neither rate nor speed: each is asked for in turn.
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("bare.csv");
    let rows: String = (0..4096)
        .map(|i| format!("{}\n", ((i as f64) * 0.7).sin()))
        .collect();
    std::fs::write(&csv, rows).unwrap();
    let o = rotorwatch(&["analyze", csv.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("--fs"), "{}", text(&o).1);
    let o = rotorwatch(&["analyze", csv.to_str().unwrap(), "--fs", "10000"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("--rpm"), "{}", text(&o).1);
    let o = rotorwatch(&[
        "analyze",
        csv.to_str().unwrap(),
        "--fs",
        "10000",
        "--rpm",
        "600",
        "--bearing",
        "paper",
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
    // A truncated copy: exit 1, the file named, no panic.
    let Some(src) = data("cwru/105.mat") else {
        return;
    };
    let bad = dir.path().join("105.mat");
    let bytes = std::fs::read(src).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap();
    let o = rotorwatch(&["analyze", bad.to_str().unwrap(), "--fs", "12000"]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("105.mat") && err.contains("truncated"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    // An unknown bearing lists the catalogue.
    let o = rotorwatch(&[
        "analyze",
        src_str(&data("cwru/105.mat").unwrap()),
        "--bearing",
        "6025",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).1.contains("cwru-6205"));
}

fn src_str(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn help_explains_the_subcommands() {
    let o = rotorwatch(&["analyze", "--help"]);
    let (out, _) = text(&o);
    assert!(o.status.success());
    for flag in [
        "--channel",
        "--rpm",
        "--bearing",
        "--json",
        "--plot",
        "--segment",
    ] {
        assert!(out.contains(flag), "{flag} missing from --help");
    }
}

/// The command between the backticks that follow `lead` in `text`.
fn hinted_command<'a>(text: &'a str, lead: &str) -> &'a str {
    let at = text
        .find(lead)
        .unwrap_or_else(|| panic!("no {lead:?} in:\n{text}"));
    let rest = &text[at + lead.len()..];
    let start = rest.find('`').expect("a command in backticks") + 1;
    let len = rest[start..].find('`').expect("the closing backtick");
    &rest[start..start + len]
}

/// Runs a hint as a user would type it, in `dir`.
fn run_hint(command: &str, dir: &Path) -> Output {
    let words: Vec<&str> = command.split_whitespace().collect();
    assert_eq!(words[0], "rotorwatch", "{command}");
    Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args(&words[1..])
        .current_dir(dir)
        .output()
        .expect("run the hinted command")
}

#[test]
fn the_hint_of_a_missing_library_builds_one_that_analyze_then_matches_against() {
    let Some(f) = data("cwru/130.mat") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let lib = dir.path().join("lib.json");
    let analyze = || {
        rotorwatch(&[
            "analyze",
            f.to_str().unwrap(),
            "--library",
            lib.to_str().unwrap(),
        ])
    };
    let o = analyze();
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    let hint = hinted_command(&out, "build one with ");
    assert_eq!(
        hint,
        format!(
            "rotorwatch signatures build --bearing cwru-6205 --library {}",
            lib.display()
        )
    );
    let built = run_hint(hint, dir.path());
    let (bout, berr) = text(&built);
    assert!(built.status.success(), "{hint}: {berr}");
    assert!(bout.contains("wrote"), "{bout}");
    let o = analyze();
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        out.contains("match     fits the"),
        "no match after running the hint:\n{out}"
    );
    // A library without the file's bearing names the command that adds it and keeps
    // the bearings it has.
    let Some(m) = data("mfpt/InnerRaceFault_vload_1.mat") else {
        return;
    };
    let o = rotorwatch(&[
        "analyze",
        m.to_str().unwrap(),
        "--library",
        lib.to_str().unwrap(),
    ]);
    let (out, _) = text(&o);
    assert_eq!(
        hinted_command(&out, "add them with "),
        format!(
            "rotorwatch signatures build --bearing cwru-6205 --bearing mfpt --library {}",
            lib.display()
        )
    );
}

#[test]
fn signatures_build_without_bearings_builds_the_catalogue() {
    let dir = tempfile::tempdir().unwrap();
    // One grid speed, one size: the catalogue's bearings in seconds.
    let cfg = dir.path().join("grid.toml");
    std::fs::write(
        &cfg,
        "data_dir = \"state\"\n[signatures]\nrpm_from = 1750.0\nrpm_to = 1750.0\nrpm_step = 50.0\nsizes_m = [0.0003, 0.0006]\n",
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args(["signatures", "build", "--config"])
        .arg(&cfg)
        .current_dir(dir.path())
        .output()
        .unwrap();
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("building every bearing of the catalogue"),
        "{err}"
    );
    let list = Command::new(env!("CARGO_BIN_EXE_rotorwatch"))
        .args([
            "signatures",
            "list",
            "--json",
            "--library",
            "state/signatures.json",
        ])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let (lout, lerr) = text(&list);
    assert!(list.status.success(), "{lerr}\n{out}");
    let v: serde_json::Value = serde_json::from_str(&lout).unwrap();
    let names: Vec<&str> = v["bearings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["name"].as_str().unwrap())
        .collect();
    let catalogue = rotorwatch::bearing::Catalogue::builtin();
    assert_eq!(names, catalogue.names(), "{out}");
}
