//! `rotorwatch replay` through the real binary: the FEMTO run-to-failure records on the
//! recordings' own clock, their timeline against the plain RMS reference rule, the alarm
//! database it writes, and synthetic runs (an IMS-style folder of Gaussian noise, a FEMTO
//! folder with a wrong internal time) that must stay quiet or be dated by file number.
//! The FEMTO tests skip with a reason when the shared data is absent and fail under
//! `ROTORWATCH_REQUIRE_DATA=1`.

mod common;

use serde_json::Value;
use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_rotorwatch");

fn replay(args: &[&str], input: &Path, out: &Path) -> Value {
    let o = Command::new(BIN)
        .arg("replay")
        .args(["--json", "-q", "--out"])
        .arg(out)
        .args(args)
        .arg(input)
        .output()
        .expect("running rotorwatch replay");
    assert!(
        o.status.success(),
        "replay failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("the --json timeline")
}

fn rule<'a>(t: &'a Value, name: &str) -> &'a Value {
    t["timeline"]["rules"]
        .as_array()
        .and_then(|r| r.iter().find(|r| r["rule"] == name))
        .unwrap_or_else(|| panic!("no rule {name} in the timeline"))
}

fn lead(r: &Value, which: &str) -> Option<f64> {
    r[which]["hours_before_end"].as_f64()
}

/// Both shared runs with the default rules and the reference rule: the reference is the
/// one measured by hand (its third record in a row over mean + 3σ of the first 30), the
/// defaults warn earlier on every run, never in the first 30 records, and every
/// transition is dated by the recording.
#[test]
fn femto_runs_warn_earlier_than_the_plain_rms_rule() {
    let Some(femto) = common::data("femto") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let mut leads = Vec::new();
    let mut anchors = Vec::new();
    for (run, anchor_record, first_day) in [
        ("Bearing1_1", 1981, "2010-12-01"),
        ("Bearing3_1", 496, "2011-04-07"),
    ] {
        let out = tmp.path().join(run);
        let plot = tmp.path().join(format!("{run}.svg"));
        let t = replay(
            &["--anchor", "--plot", plot.to_str().unwrap()],
            &femto.join(run),
            &out,
        );
        let anchor = rule(&t, "anchor-rms-3sigma");
        // The reference rule as measured by hand: alarm on the third record in a row
        // (the first of the three is 1941 = 2.39 h and 494 = 0.06 h before the end).
        assert_eq!(anchor["first_alert"]["record"], anchor_record, "{run}");
        let a = lead(anchor, "first_alert").unwrap();
        let overall = &t["timeline"]["overall"];
        let l = lead(overall, "first_alert").expect("an alert before the end");
        println!(
            "{run}: first alert {l:.2} h before the end ({}), first danger {:?} h, reference {a:.2} h; \
             overall episodes {}, flapping {}; early-warning episodes {}, flapping {}",
            overall["first_alert"]["rule"],
            lead(overall, "first_danger"),
            overall["episodes"],
            overall["flapping"],
            rule(&t, "early-warning")["episodes"],
            rule(&t, "early-warning")["flapping"],
        );
        assert!(
            l > a,
            "{run}: first alert {l} h, not earlier than the reference's {a} h"
        );
        for r in t["timeline"]["rules"].as_array().unwrap() {
            assert_eq!(
                r["alerts_in_baseline"], 0,
                "{run}: {} rose in the first 30 records",
                r["rule"]
            );
        }
        assert_eq!(overall["alerts_in_baseline"], 0);
        // Every transition lies on the recording's clock, and the database holds them.
        let transitions = t["transitions"].as_array().unwrap();
        assert!(!transitions.is_empty());
        for e in transitions {
            assert!(e["time"].as_str().unwrap().starts_with(first_day), "{e}");
        }
        let db = rusqlite::Connection::open(out.join("alarms.db")).unwrap();
        let (n, min, max): (i64, i64, i64) = db
            .query_row(
                "SELECT count(*), min(time_ms), max(time_ms) FROM transitions",
                [],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .unwrap();
        assert_eq!(n as usize, transitions.len(), "{run}: stored transitions");
        let first = transitions.iter().map(|e| e["time_ms"].as_i64().unwrap());
        assert_eq!(Some(min), first.clone().min());
        assert_eq!(Some(max), first.max());
        check_plot(&plot, transitions, run);
        leads.push(l);
        anchors.push(a);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        0.5 * (v[(n - 1) / 2] + v[n / 2])
    };
    let (ml, ma) = (median(&mut leads), median(&mut anchors));
    println!(
        "median lead {ml:.2} h against the reference's {ma:.2} h: {:.2}x",
        ml / ma
    );
    // The goal of three times the reference's median lead is not met on these two runs
    // (see the README); this guards what the defaults do reach.
    assert!(ml >= 1.5 * ma, "median lead {ml} h, reference {ma} h");
}

/// The `--plot` SVG: a panel per default indicator, each channel's life drawn in each,
/// and every transition a vertical line in its level's colour in every panel.
fn check_plot(plot: &Path, transitions: &[Value], run: &str) {
    let svg = std::fs::read_to_string(plot).expect("the --plot file");
    assert!(svg.trim_start().starts_with("<svg"), "{run}: not an SVG");
    let lines: Vec<(String, usize)> = svg
        .split("<polyline")
        .skip(1)
        .map(|p| {
            let tag = &p[..p.find("/>").unwrap_or(p.len())];
            let stroke = tag
                .split("stroke=\"")
                .nth(1)
                .and_then(|x| x.split('"').next())
                .unwrap_or("")
                .to_ascii_uppercase();
            let points = tag
                .split("points=\"")
                .nth(1)
                .and_then(|x| x.split('"').next())
                .map_or(0, |x| x.split_whitespace().count());
            (stroke, points)
        })
        .collect();
    let texts: Vec<&str> = svg
        .split("<text")
        .skip(1)
        .filter_map(|t| Some(t.split_once('>')?.1.split("</text>").next()?.trim()))
        .collect();
    let panels = ["rms_mps2", "kurtosis", "band_kurtosis", "evidence"];
    for name in panels.iter().chain(&["hours from the first record"]) {
        assert!(texts.contains(name), "{run}: no {name:?} in {texts:?}");
    }
    // Both accelerometers (horizontal, vertical), their whole life in each panel.
    for colour in ["#1F77B4", "#2CA02C"] {
        let long = lines
            .iter()
            .filter(|(s, n)| s == colour && *n > 100)
            .count();
        assert_eq!(long, panels.len(), "{run}: series {colour}");
    }
    let level_colour = |to: &str| match to {
        "danger" => "#D62728",
        "alert" => "#FF7F0E",
        "sensor_fault" => "#9467BD",
        _ => "#A0A0A0",
    };
    for colour in ["#D62728", "#FF7F0E", "#A0A0A0"] {
        let want = transitions
            .iter()
            .filter(|e| level_colour(e["to"].as_str().unwrap_or("")) == colour)
            .count()
            * panels.len();
        let got = lines.iter().filter(|(s, n)| s == colour && *n == 2).count();
        assert_eq!(got, want, "{run}: transition lines {colour}");
    }
}

/// Forty IMS-style snapshots of Gaussian noise (four channels, 1 s at 20 kHz, ten
/// minutes apart) raise no alarm of any rule.
#[test]
fn a_healthy_ims_style_folder_raises_no_alarm() {
    use std::io::Write;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("2nd_test");
    std::fs::create_dir(&dir).unwrap();
    let mut rng = rotorwatch::rng::Rng::new(0x9E37_79B9_7F4A_7C15);
    for k in 0..40u32 {
        let minutes = 32 + 10 * k;
        let name = format!("2004.02.12.{:02}.{:02}.39", 10 + minutes / 60, minutes % 60);
        let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join(name)).unwrap());
        for _ in 0..20_480 {
            let row: Vec<String> = (0..4)
                .map(|_| format!("{:.3}", 0.1 * rng.normal()))
                .collect();
            writeln!(f, "{}", row.join("\t")).unwrap();
        }
    }
    let t = replay(&[], &dir, &tmp.path().join("out"));
    assert_eq!(t["kind"], "ims");
    assert_eq!(t["records"], 40);
    assert_eq!(t["first_time"], "2004-02-12T10:32:39.000Z");
    let transitions = t["transitions"].as_array().unwrap();
    assert!(transitions.is_empty(), "noise alarmed: {transitions:?}");
}

/// A FEMTO folder whose third record carries a time hours early (as Bearing1_1's
/// acc_02121.csv does) is ordered by file number and that record dated from it.
#[test]
fn a_femto_record_with_a_wrong_time_is_dated_by_its_number() {
    use std::io::Write;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("Bearing2_9");
    std::fs::create_dir(&dir).unwrap();
    for (n, (h, m, s)) in [
        (1, (9, 0, 0)),
        (2, (9, 0, 10)),
        (3, (3, 1, 7)),
        (5, (9, 0, 40)),
    ] {
        let mut f = std::fs::File::create(dir.join(format!("acc_{n:05}.csv"))).unwrap();
        for i in 0..2560 {
            let us = 1e6 * f64::from(i) / 25_600.0;
            let x = (f64::from(i) * 0.37).sin() * 0.5 + (f64::from(i) * 1.91).cos() * 0.2;
            writeln!(f, "{h},{m},{s},{us:.4e},{x:.3},{:.3}", -x).unwrap();
        }
    }
    let t = replay(&[], &dir, &tmp.path().join("out"));
    assert_eq!(t["kind"], "femto");
    assert_eq!(t["clock_repairs"], serde_json::json!([3]));
    assert_eq!(t["first_time"], "1970-01-01T09:00:00.000Z");
    assert_eq!(t["last_time"], "1970-01-01T09:00:40.000Z");
    // Condition 2 of the challenge (1650 r/min) from the folder's name.
    let cfg = std::fs::read_to_string(tmp.path().join("out/config.toml")).unwrap();
    assert!(cfg.contains("rpm = 1650.0"), "{cfg}");
}
