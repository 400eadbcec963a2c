//! The separated view on every shared recording and variant, one JSON line each (the
//! report without its kurtogram), for the survey in tests/benches/README.md: CWRU drive
//! end at 12 kHz, decimated to 6 kHz and brought to 24 and 48 kHz as
//! `tests/accuracy.rs` does, its base and fan-end channels, MFPT and FEMTO early life.
//! Ignored (it is a survey, not a check): `SEPARATED_VIEW_OUT=survey.jsonl cargo test
//! --release --test separated_view -- --ignored`.

use rotorwatch::bearing::Catalogue;
use rotorwatch::diagnosis::{Analyzer, Report, Settings, Window};
use rotorwatch::dsp::resample::{decimate, lowpass_fir};
use rotorwatch::ingest::file::read_recording;
use std::io::Write;

mod common;
#[path = "common/records.rs"]
#[allow(dead_code)]
mod records;
use common::data;
use records::{manifest, num, upsample_by_two};

fn line(out: &mut impl Write, set: &str, name: &str, truth: &str, r: &Report) {
    let mut v = serde_json::to_value(r).unwrap();
    v.as_object_mut().unwrap().remove("kurtogram");
    let o = serde_json::json!({"set": set, "file": name, "truth": truth, "report": v});
    writeln!(out, "{o}").unwrap();
}

#[test]
#[ignore]
fn survey() {
    let out_path =
        std::env::var("SEPARATED_VIEW_OUT").unwrap_or_else(|_| "separated_view.jsonl".into());
    let mut out = std::io::BufWriter::new(std::fs::File::create(out_path).unwrap());
    let cat = Catalogue::builtin();
    let mut a = Analyzer::new(Settings::default()).with_separated_view();
    let h = lowpass_fir(0.24, 255);
    if let Some(cwru) = data("cwru") {
        for row in manifest(&cwru) {
            let rec = read_recording(&cwru.join(&row["file"])).unwrap();
            let fs = num(&row, "fs_hz");
            let rpm = num(&row, "rpm");
            let b6205 = cat.get("cwru-6205").unwrap();
            let de = &rec.channel("DE").unwrap().samples;
            let (x, fs) = if fs > 12_000.0 {
                (decimate(de, (fs / 12_000.0) as usize), 12_000.0)
            } else {
                (de.clone(), fs)
            };
            let truth = row["fault"].clone();
            let r = a.analyze(Window::new(&x, fs, rpm / 60.0, b6205));
            line(&mut out, "cwru12", &row["file"], &truth, &r);
            let d = decimate(&x, 2);
            let r = a.analyze(Window::new(&d, fs / 2.0, rpm / 60.0, b6205));
            line(&mut out, "cwru6", &row["file"], &truth, &r);
            let seed = row["file"].len() as u64;
            let x2 = upsample_by_two(&x, &h, seed);
            let r = a.analyze(Window::new(&x2, 2.0 * fs, rpm / 60.0, b6205));
            line(&mut out, "cwru24", &row["file"], &truth, &r);
            let x4 = upsample_by_two(&x2, &h, seed + 7);
            let r = a.analyze(Window::new(&x4, 4.0 * fs, rpm / 60.0, b6205));
            line(&mut out, "cwru48", &row["file"], &truth, &r);
            for (ch, bearing, set) in [("BA", "cwru-6205", "cwruBA"), ("FE", "cwru-6203", "cwruFE")]
            {
                if let Some(c) = rec.channel(ch) {
                    if fs != num(&row, "fs_hz") {
                        continue;
                    }
                    let r = a.analyze(Window::new(
                        &c.samples,
                        fs,
                        rpm / 60.0,
                        cat.get(bearing).unwrap(),
                    ));
                    line(&mut out, set, &row["file"], &truth, &r);
                }
            }
        }
    }
    if let Some(mfpt) = data("mfpt") {
        for row in manifest(&mfpt) {
            let rec = read_recording(&mfpt.join(&row["file"])).unwrap();
            let c = rec.channel("gs").or_else(|| rec.channels.first()).unwrap();
            let r = a.analyze(Window::new(
                &c.samples,
                num(&row, "fs_hz"),
                num(&row, "rpm") / 60.0,
                cat.get("mfpt").unwrap(),
            ));
            line(&mut out, "mfpt", &row["file"], &row["fault"], &r);
        }
    }
    if let Some(femto) = data("femto") {
        for row in manifest(&femto)
            .iter()
            .filter(|r| r["label"].trim() == "early")
        {
            let rec = read_recording(&femto.join(&row["file"])).unwrap();
            for ch in ["horiz", "vert"] {
                let c = rec.channel(ch).unwrap();
                let r = a.analyze(Window::new(
                    &c.samples,
                    num(row, "fs_hz"),
                    num(row, "rpm") / 60.0,
                    cat.get("femto").unwrap(),
                ));
                line(
                    &mut out,
                    "femto",
                    &format!("{} {ch}", row["file"]),
                    "normal",
                    &r,
                );
            }
        }
    }
}
