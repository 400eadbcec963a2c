//! Diagnosis accuracy on the real recordings: every record of `cwru/` and `mfpt/` under
//! one rule, the first 30 (healthy) records of each FEMTO run, and `--segment`-style
//! blocks of the IMS excerpt, whose last two snapshots are flat.
//!
//! Everything the harness needs comes from the data set's own `manifest.csv` files
//! (sample rate, speed, the fault that was seeded), so another folder with the same
//! layout is checked by the same rule. The data directory is `$ROTORWATCH_DATA`, else
//! `../shared/data`; when it is absent the tests say why and pass, and with
//! `ROTORWATCH_REQUIRE_DATA=1` they fail.
//!
//! Harness choices, the same for every record: the drive-end channel and the 6205 for
//! CWRU drive-end data sets, the fan-end channel and the 6203 for fan-end ones; CWRU
//! records are brought to 12 kHz by an integer anti-alias decimation where their rate is
//! a multiple of it (the data set's README: otherwise the 48 kHz normal record differs
//! from the 12 kHz fault records by its rate alone).

use rotorwatch::bearing::Catalogue;
use rotorwatch::diagnosis::{Analyzer, FaultClass, Report, Settings, Window};
use rotorwatch::dsp::resample::lowpass_fir;
use rotorwatch::ingest::file::read_recording;
use std::collections::BTreeMap;

mod common;
#[path = "common/records.rs"]
mod records;
use common::data;
use records::{analyse, cwru_channel, manifest, num, truth, upsample_by_two};

#[derive(Default)]
struct Tally {
    /// (truth, verdict) -> count
    confusion: BTreeMap<(FaultClass, FaultClass), usize>,
    lines: Vec<String>,
}

impl Tally {
    fn add(&mut self, name: &str, truth: FaultClass, r: &Report) {
        *self.confusion.entry((truth, r.verdict.class)).or_default() += 1;
        self.lines.push(format!(
            "{name:<28} {:<11} -> {}",
            truth.id(),
            r.verdict.summary()
        ));
    }

    fn correct(&self, class: FaultClass) -> (usize, usize) {
        let total = self
            .confusion
            .iter()
            .filter(|((t, _), _)| *t == class)
            .map(|(_, n)| n)
            .sum();
        let right = self.confusion.get(&(class, class)).copied().unwrap_or(0);
        (right, total)
    }

    /// Records given a defect class other than their own (the worst outcome: a
    /// confident wrong class; "unclassified" and "normal" are not counted here).
    fn wrong_class(&self) -> usize {
        self.confusion
            .iter()
            .filter(|((t, v), _)| {
                t != v && FaultClass::DEFECTS.contains(v) && *t != FaultClass::Normal
            })
            .map(|(_, n)| n)
            .sum()
    }

    fn print(&self, title: &str) {
        println!("== {title}");
        for l in &self.lines {
            println!("{l}");
        }
        println!("confusion (truth -> verdict: count):");
        for ((t, v), n) in &self.confusion {
            println!("  {:<11} -> {:<13} {n}", t.id(), v.id());
        }
    }
}

#[test]
fn cwru_and_mfpt_records_under_one_rule() {
    let (Some(cwru), Some(mfpt)) = (data("cwru"), data("mfpt")) else {
        return;
    };
    let mut analyzer = Analyzer::new(Settings::default());
    let mut t = Tally::default();
    for row in manifest(&cwru) {
        let (channel, bearing) = cwru_channel(&row);
        let r = analyse(
            &mut analyzer,
            &cwru.join(&row["file"]),
            channel,
            num(&row, "fs_hz"),
            num(&row, "rpm"),
            bearing,
            Some(12_000.0),
        );
        t.add(&row["file"], truth(&row["fault"]), &r);
    }
    let mut m = Tally::default();
    for row in manifest(&mfpt) {
        let r = analyse(
            &mut analyzer,
            &mfpt.join(&row["file"]),
            "gs",
            num(&row, "fs_hz"),
            num(&row, "rpm"),
            "mfpt",
            None,
        );
        m.add(&row["file"], truth(&row["fault"]), &r);
    }
    t.print("CWRU");
    m.print("MFPT");
    let (ir, ir_n) = t.correct(FaultClass::InnerRace);
    let (or, or_n) = t.correct(FaultClass::OuterRace);
    let (ball, ball_n) = t.correct(FaultClass::Ball);
    let (normal, normal_n) = t.correct(FaultClass::Normal);
    let (m_ir, m_ir_n) = m.correct(FaultClass::InnerRace);
    let (m_or, m_or_n) = m.correct(FaultClass::OuterRace);
    println!(
        "CWRU: inner {ir}/{ir_n}, outer {or}/{or_n}, ball {ball}/{ball_n}, normal {normal}/{normal_n}; \
         wrong defect class {}; MFPT: inner {m_ir}/{m_ir_n}, outer {m_or}/{m_or_n}",
        t.wrong_class()
    );
    // What the rule achieves on the developer set (the targets are inner 12/12 and outer
    // 9/9; tests/benches/README.md gives what stands and why).
    if ir_n == 12 && or_n == 9 && ball_n == 12 {
        assert!(ir >= 9, "inner race {ir}/{ir_n}");
        assert!(or >= 6, "outer race {or}/{or_n}");
        assert!(ball >= 8, "ball {ball}/{ball_n}");
    }
    assert_eq!(normal, normal_n, "every normal record reads normal");
    assert_eq!(m_ir + m_or, m_ir_n + m_or_n, "MFPT every record");
    let records = ir_n + or_n + ball_n;
    assert!(
        t.wrong_class() * 20 <= records,
        "{} records given a confident wrong defect class",
        t.wrong_class()
    );
}

/// Every CWRU drive-end fault record that has `channel`, analysed on that channel as
/// `bearing` and tallied against the drive-end truth; `each` sees every record's file,
/// truth and report.
fn tally_channel(
    cwru: &std::path::Path,
    channel: &str,
    bearing: &str,
    mut each: impl FnMut(&str, FaultClass, &Report),
) -> Tally {
    let mut analyzer = Analyzer::new(Settings::default());
    let mut t = Tally::default();
    for row in manifest(cwru) {
        if !row["channels"].split(';').any(|c| c.trim() == channel)
            || !row["dataset"].contains("DE")
        {
            continue;
        }
        let r = analyse(
            &mut analyzer,
            &cwru.join(&row["file"]),
            channel,
            num(&row, "fs_hz"),
            num(&row, "rpm"),
            bearing,
            Some(12_000.0),
        );
        let seeded = truth(&row["fault"]);
        each(&row["file"], seeded, &r);
        t.add(&row["file"], seeded, &r);
    }
    t
}

/// The fan-end channel of the drive-end fault records, analysed as the fan-end bearing
/// (the 6203, which is healthy in these records): what it shows is the other bearing's
/// fault and the shaft. The 6203's defect orders lie near whole numbers and near the
/// 6205's lines (its BSF 1.994x and 2xBSF 3.988x on the 2x and 4x shaft lines, its
/// 2xBSF − FTF at 3.607x beside the 6205's BPFO at 3.585x), so this is where a rule that
/// takes a shaft line or another bearing's line for this bearing's shows itself. A race
/// defect of the 6203 is always wrong here; a ball verdict is tolerated only on the ball
/// records, whose cage modulation (0.398x) falls within the low-frequency resolution of
/// the 6203's FTF (0.381x).
#[test]
fn the_fan_end_channel_does_not_read_the_drive_end_fault_as_its_own_race_defect() {
    let Some(cwru) = data("cwru") else {
        return;
    };
    let mut ball_on_other = Vec::new();
    let t = tally_channel(&cwru, "FE", "cwru-6203", |file, seeded, r| {
        if r.verdict.class == FaultClass::Ball && seeded != FaultClass::Ball {
            ball_on_other.push(file.to_string());
        }
    });
    t.print("CWRU fan-end channel, analysed as the fan-end 6203 (truth: the drive-end fault)");
    let race: usize = t
        .confusion
        .iter()
        .filter(|((_, v), _)| matches!(v, FaultClass::OuterRace | FaultClass::InnerRace))
        .map(|(_, n)| n)
        .sum();
    assert_eq!(race, 0, "records read as a race defect of the healthy 6203");
    assert!(
        ball_on_other.is_empty(),
        "non-ball records read as a ball defect of the healthy 6203: {ball_on_other:?}"
    );
}

/// Another sensor position: the base accelerometer (BA) of the drive-end fault records,
/// analysed as the drive-end 6205 by the same rule. The path from the bearing to the base
/// is longer and passes more joints, so the impacts arrive weaker and with other
/// resonances, and a record may fall to "normal"; it must never be given another
/// defect's class. Measured: inner race 9 of 9, outer race 6 of 9 (197–199 normal, as on
/// the drive end), ball 5 of 9 (185–187, 222, 223; 118–120 and 224 normal), no wrong
/// class.
#[test]
fn the_base_accelerometer_reads_the_drive_end_fault_by_the_same_rule_and_never_as_another() {
    let Some(cwru) = data("cwru") else {
        return;
    };
    let t = tally_channel(&cwru, "BA", "cwru-6205", |_, _, _| {});
    t.print("CWRU base accelerometer, analysed as the drive-end 6205");
    let seen: usize = t.confusion.values().sum();
    assert!(
        seen > 0,
        "no record with a BA channel in {}",
        cwru.display()
    );
    for class in [
        FaultClass::InnerRace,
        FaultClass::OuterRace,
        FaultClass::Ball,
    ] {
        let (right, total) = t.correct(class);
        println!("BA {}: {right}/{total}", class.id());
    }
    assert_eq!(
        t.wrong_class(),
        0,
        "records given another defect's class on the BA channel"
    );
}

/// The same machines at other sample rates: every 12 kHz drive-end record of the CWRU set
/// brought to 24 kHz and to 48 kHz (the rate of CWRU's 48k sets), by one or two stages of
/// zero-stuffing and a low-pass at 0.24 of the new rate (a 255-tap Kaiser FIR with 90 dB
/// of stop band), each stage adding a white acquisition floor 80 dB under the record's
/// RMS in place of the numerically empty band a resampled record would otherwise have
/// above the old Nyquist frequency (a real acquisition always has one). The kurtogram
/// then sees two or four times the levels and bands it saw, the SES other lengths, and
/// the rule must not name another defect class: a record may fall to "normal" or
/// "unclassified", never to a wrong family. Measured: the same class on 31 of 33 records
/// at 24 kHz (224, lines of both ball and inner race; 199, unexplained lines at 10.0 and
/// 502.7 Hz) and on 31 of 33 at 48 kHz (224, a lone BSF line; 198, an unexplained 6.2 Hz
/// line), all read "abnormal, no defect family".
#[test]
fn at_other_sample_rates_no_record_changes_to_another_defect_class() {
    let Some(cwru) = data("cwru") else {
        return;
    };
    let h = lowpass_fir(0.24, 255);
    let cat = Catalogue::builtin();
    let mut analyzer = Analyzer::new(Settings::default());
    let (mut same, mut records) = ([0usize; 2], 0usize);
    let mut wrong = Vec::new();
    for row in manifest(&cwru) {
        let fs = num(&row, "fs_hz");
        let (channel, bearing) = cwru_channel(&row);
        if fs != 12_000.0 || channel != "DE" {
            continue;
        }
        let path = cwru.join(&row["file"]);
        let rpm = num(&row, "rpm");
        let here = analyse(&mut analyzer, &path, channel, fs, rpm, bearing, None);
        let rec = read_recording(&path).unwrap_or_else(|e| panic!("{e}"));
        let seed = row["file"].len() as u64;
        let x2 = upsample_by_two(&rec.channel(channel).unwrap().samples, &h, seed);
        let x4 = upsample_by_two(&x2, &h, seed + 7);
        let seeded = truth(&row["fault"]);
        records += 1;
        let mut line = format!(
            "{:<10} {:<11} 12 kHz: {:<13}",
            row["file"],
            seeded.id(),
            here.verdict.class.id()
        );
        for (i, (y, factor)) in [(&x2, 2.0), (&x4, 4.0)].into_iter().enumerate() {
            let there = analyzer.analyze(Window::new(
                y,
                factor * fs,
                rpm / 60.0,
                cat.get(bearing).unwrap(),
            ));
            let v = there.verdict.class;
            if v == here.verdict.class {
                same[i] += 1;
            }
            let khz = factor * fs / 1000.0;
            line.push_str(&format!(" {khz:.0} kHz: {:<13}", v.id()));
            if FaultClass::DEFECTS.contains(&v) && v != seeded {
                wrong.push(format!(
                    "{} at {khz:.0} kHz: {}",
                    row["file"],
                    there.verdict.summary()
                ));
            } else if v != here.verdict.class {
                line.push_str(&format!(" ({})", there.verdict.summary()));
            }
        }
        println!("{line}");
    }
    println!(
        "same class as at 12 kHz: {} of {records} at 24 kHz, {} of {records} at 48 kHz",
        same[0], same[1]
    );
    assert!(wrong.is_empty(), "wrong defect classes: {wrong:?}");
    if records == 33 {
        assert!(
            same[0] >= 30 && same[1] >= 30,
            "only {} (24 kHz) and {} (48 kHz) of {records} keep their class",
            same[0],
            same[1]
        );
    }
}

#[test]
fn early_life_femto_records_read_healthy() {
    let Some(femto) = data("femto") else {
        return;
    };
    let mut analyzer = Analyzer::new(Settings::default());
    let mut faults = Vec::new();
    let mut seen = 0;
    for row in manifest(&femto).iter().filter(|r| r["label"] == "early") {
        for channel in ["horiz", "vert"] {
            let r = analyse(
                &mut analyzer,
                &femto.join(&row["file"]),
                channel,
                num(row, "fs_hz"),
                num(row, "rpm"),
                "femto",
                None,
            );
            seen += 1;
            if FaultClass::DEFECTS.contains(&r.verdict.class) {
                faults.push(format!(
                    "{} {channel}: {}",
                    row["file"],
                    r.verdict.summary()
                ));
            }
        }
    }
    println!(
        "FEMTO early-life blocks analysed: {seen}; read as a fault: {}",
        faults.len()
    );
    assert!(seen >= 60, "expected the first 30 records of two runs");
    assert!(
        faults.is_empty(),
        "healthy records read as faults:\n{}",
        faults.join("\n")
    );
}

#[test]
fn ims_flat_snapshots_are_no_signal_not_healthy() {
    let Some(ims) = data("ims") else {
        return;
    };
    let rows = manifest(&ims);
    let row = &rows[0];
    let rec = read_recording(&ims.join(&row["file"])).unwrap();
    let x = &rec.channels[0].samples;
    let fs = num(row, "fs_hz");
    let cat = Catalogue::builtin();
    let mut analyzer = Analyzer::new(Settings::default());
    let verdicts: Vec<FaultClass> = x
        .chunks_exact(20_480)
        .map(|block| {
            analyzer
                .analyze(Window::new(
                    block,
                    fs,
                    num(row, "rpm") / 60.0,
                    cat.get("ims-za2115").unwrap(),
                ))
                .verdict
                .class
        })
        .collect();
    println!("IMS snapshots: {verdicts:?}");
    assert_eq!(verdicts.len(), 6);
    assert_eq!(
        &verdicts[4..],
        &[FaultClass::NoSignal, FaultClass::NoSignal]
    );
    assert!(verdicts[..4].iter().all(|v| *v != FaultClass::NoSignal));
}
