//! Recording readers against the real shared data set (CWRU, MFPT, IMS, FEMTO), writer
//! round trips, and robustness on truncated and garbled copies of real files.
//!
//! The data directory is `$ROTORWATCH_DATA`, else `../shared/data` next to the crate.
//! When it is absent the data tests print why and pass; with `ROTORWATCH_REQUIRE_DATA=1`
//! they fail instead.
//!
//! Reference sample values were obtained independently with Python: `scipy.io.loadmat`
//! (scipy 1.x) for the MAT files and the text of the CSV files; metadata comes from the
//! data set's `manifest.csv` files and README.

use rotorwatch::ingest::file::{
    Format, ReadError, ReadErrorKind, Recording, csv, mat, read_recording, wav,
};
use rotorwatch::rng::Rng;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

mod common;
use common::data;

fn read_ok(path: &Path) -> Recording {
    match read_recording(path) {
        Ok(r) => r,
        Err(e) => panic!("{e}"),
    }
}

/// Files in `dir` with extension `ext`, sorted.
fn files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    v.sort();
    v
}

/// Rows of a simple manifest CSV (no quoted commas in the columns used), header skipped.
fn manifest(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("manifest.csv")).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn assert_close(got: f32, want: f64, what: &str) {
    let tol = 1e-6 * want.abs().max(1e-3);
    assert!(
        (f64::from(got) - want).abs() <= tol,
        "{what}: got {got}, want {want}"
    );
}

fn rms(x: &[f32]) -> f64 {
    (x.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
}

// ---------------------------------------------------------------------------------------
// CWRU
// ---------------------------------------------------------------------------------------

#[test]
fn every_cwru_file_matches_the_manifest() {
    let Some(dir) = data("cwru") else { return };
    let rows = manifest(&dir);
    assert_eq!(
        rows.len(),
        files(&dir, "mat").len(),
        "manifest lists every file"
    );
    for row in &rows {
        let (file, rpm, channels, samples) = (&row[0], &row[3], &row[7], &row[8]);
        let path = dir.join(file);
        let rec = read_ok(&path);
        assert_eq!(rec.format, Format::Mat);
        let want: Vec<&str> = channels.split(';').collect();
        assert_eq!(rec.channel_names(), want, "{file}");
        let n: usize = samples.parse().unwrap();
        assert!(rec.channels.iter().all(|c| c.samples.len() == n), "{file}");
        assert!(
            rec.sample_rate_hz.is_none(),
            "{file}: CWRU files carry no rate"
        );
        let number: u32 = file.trim_end_matches(".mat").parse().unwrap();
        if number >= 3000 {
            // Records 3001-3007 have no RPM variable (the manifest gives nominal speeds).
            assert!(rec.shaft_speed_rpm.is_none(), "{file}");
        } else {
            let speed = rec.shaft_speed_rpm.as_ref().expect(file);
            assert_eq!(speed.value, rpm.parse::<f64>().unwrap(), "{file}");
            assert_eq!(speed.source, format!("variable X{number:03}RPM"));
        }
    }
}

#[test]
fn cwru_105_channels_speed_and_samples() {
    let Some(dir) = data("cwru") else { return };
    let rec = read_ok(&dir.join("105.mat"));
    assert_eq!(rec.channel_names(), ["DE", "FE", "BA"]);
    assert_eq!(rec.len(), 121_265);
    let speed = rec.shaft_speed_rpm.as_ref().unwrap();
    assert_eq!(speed.value, 1797.0);
    assert_eq!(speed.source, "variable X105RPM");
    let de = rec.channel("DE").unwrap();
    assert_eq!(de.source, "variable X105_DE_time");
    // scipy.io.loadmat("105.mat")["X105_DE_time"][[0, 1, 1000, -1], 0]
    assert_close(de.samples[0], -0.08300435129740519, "DE[0]");
    assert_close(de.samples[1], -0.19573433133732535, "DE[1]");
    assert_close(de.samples[1000], -0.1739680239520958, "DE[1000]");
    assert_close(de.samples[121_264], 0.26736822355289425, "DE[-1]");
    let fe = rec.channel("FE").unwrap();
    assert_close(fe.samples[0], -0.40207454545454546, "FE[0]");
    let ba = rec.channel("BA").unwrap();
    assert_close(ba.samples[1000], -4.023738872403561e-05, "BA[1000]");
}

#[test]
fn cwru_3001_has_one_de_channel_from_another_record_number() {
    let Some(dir) = data("cwru") else { return };
    let rec = read_ok(&dir.join("3001.mat"));
    assert_eq!(rec.channel_names(), ["DE"]);
    assert_eq!(rec.channels[0].source, "variable X056_DE_time");
    assert_eq!(rec.len(), 120_801);
    assert!(rec.shaft_speed_rpm.is_none());
    // scipy.io.loadmat("3001.mat")["X056_DE_time"][[0, 1000, -1], 0]
    assert_close(rec.channels[0].samples[0], 1.8379673, "DE[0]");
    assert_close(rec.channels[0].samples[1000], -0.1802567, "DE[1000]");
    assert_close(rec.channels[0].samples[120_800], 0.984698, "DE[-1]");
}

#[test]
fn cwru_97_normal_baseline() {
    let Some(dir) = data("cwru") else { return };
    let rec = read_ok(&dir.join("97.mat"));
    assert_eq!(rec.channel_names(), ["DE", "FE"]);
    assert_eq!(rec.len(), 243_938);
    assert_eq!(rec.shaft_speed_rpm.as_ref().unwrap().value, 1796.0);
    // scipy.io.loadmat("97.mat"): X097_DE_time[0], X097_FE_time[1000]
    assert_close(rec.channels[0].samples[0], 0.05319692307692307, "DE[0]");
    assert_close(
        rec.channels[1].samples[1000],
        -0.07971636363636364,
        "FE[1000]",
    );
}

#[test]
fn cwru_rpm_is_a_small_uint16_element_widened() {
    let Some(dir) = data("cwru") else { return };
    let bytes = std::fs::read(dir.join("105.mat")).unwrap();
    let vars = mat::parse_variables(&bytes).unwrap();
    let names: Vec<&str> = vars.iter().map(|v| v.name.as_str()).collect();
    assert_eq!(
        names,
        ["X105_DE_time", "X105_FE_time", "X105_BA_time", "X105RPM"]
    );
    let rpm = &vars[3];
    assert_eq!(rpm.class, mat::MatClass::Double);
    assert_eq!(rpm.dims, [1, 1]);
    assert_eq!(rpm.scalar(), Some(1797.0));
    assert_eq!(vars[0].dims, [121_265, 1]);
}

#[test]
fn reading_a_cwru_file_is_fast() {
    let Some(dir) = data("cwru") else { return };
    let path = dir.join("3001.mat"); // about 1 MB
    read_ok(&path); // warm the page cache
    let start = std::time::Instant::now();
    for _ in 0..5 {
        read_ok(&path);
    }
    let each = start.elapsed() / 5;
    eprintln!("3001.mat read in {each:?}");
    assert!(each.as_millis() < 200, "reading 1 MB took {each:?}");
}

// ---------------------------------------------------------------------------------------
// MFPT
// ---------------------------------------------------------------------------------------

#[test]
fn every_mfpt_file_matches_the_manifest() {
    let Some(dir) = data("mfpt") else { return };
    let rows = manifest(&dir);
    assert_eq!(rows.len(), files(&dir, "mat").len());
    for row in &rows {
        let (file, fs, rpm, samples) = (&row[0], &row[2], &row[3], &row[8]);
        let rec = read_ok(&dir.join(file));
        assert_eq!(rec.channel_names(), ["gs"], "{file}");
        assert_eq!(rec.channels[0].source, "struct field bearing.gs");
        assert_eq!(rec.len(), samples.parse::<usize>().unwrap(), "{file}");
        let rate = rec.sample_rate_hz.as_ref().unwrap();
        assert_eq!(rate.value, fs.parse::<f64>().unwrap(), "{file}");
        assert_eq!(rate.source, "struct field bearing.sr");
        let speed = rec.shaft_speed_rpm.as_ref().unwrap();
        assert_eq!(speed.value, rpm.parse::<f64>().unwrap(), "{file}");
        assert_eq!(speed.source, "struct field bearing.rate (25 Hz)");
    }
}

#[test]
fn mfpt_inner_race_1_values_and_struct() {
    let Some(dir) = data("mfpt") else { return };
    let path = dir.join("InnerRaceFault_vload_1.mat");
    let rec = read_ok(&path);
    assert_eq!(rec.len(), 146_484);
    assert_eq!(rec.sample_rate_hz.as_ref().unwrap().value, 48_828.0);
    assert_eq!(rec.shaft_speed_rpm.as_ref().unwrap().value, 1500.0);
    // scipy.io.loadmat(...)["bearing"][0, 0]["gs"][[0, 1, -1], 0]
    let gs = &rec.channels[0].samples;
    assert_close(gs[0], -0.1762558, "gs[0]");
    assert_close(gs[1], -0.5284473, "gs[1]");
    assert_close(gs[146_483], -0.3933298, "gs[-1]");

    let vars = mat::parse_variables(&std::fs::read(&path).unwrap()).unwrap();
    let bearing = vars.iter().find(|v| v.name == "bearing").unwrap();
    match &bearing.value {
        mat::MatValue::Struct { field_names, .. } => {
            assert_eq!(field_names, &["rate", "load", "gs", "sr"]);
        }
        other => panic!("bearing is not a struct: {other:?}"),
    }
    assert_eq!(bearing.field("load").unwrap().text(), Some("0"));
    // Both are double-class arrays whose values are stored as miUINT8 / miUINT16 small
    // elements (scipy.io.loadmat(..., mat_dtype=True) gives float64 for both).
    assert_eq!(bearing.field("rate").unwrap().class, mat::MatClass::Double);
    assert_eq!(bearing.field("rate").unwrap().scalar(), Some(25.0));
    assert_eq!(bearing.field("sr").unwrap().class, mat::MatClass::Double);
    assert_eq!(bearing.field("sr").unwrap().scalar(), Some(48_828.0));
    // scipy: BPFO 81.125, BPFI 118.875, BSF 63.91, FTF 14.8375 (1×1 doubles)
    let scalar = |n: &str| vars.iter().find(|v| v.name == n).unwrap().scalar().unwrap();
    assert_eq!(scalar("BPFO"), 81.125);
    assert_eq!(scalar("BPFI"), 118.875);
    assert_eq!(scalar("BSF"), 63.91);
    assert_eq!(scalar("FTF"), 14.8375);
}

// ---------------------------------------------------------------------------------------
// IMS
// ---------------------------------------------------------------------------------------

#[test]
fn ims_of_is_one_generic_channel() {
    let Some(dir) = data("ims") else { return };
    for path in files(&dir, "mat") {
        read_ok(&path);
    }
    let rec = read_ok(&dir.join("OF.mat"));
    assert_eq!(rec.channel_names(), ["data"]);
    assert_eq!(rec.channels[0].source, "variable data");
    assert_eq!(rec.len(), 122_880);
    assert!(rec.sample_rate_hz.is_none() && rec.shaft_speed_rpm.is_none());
    let x = &rec.channels[0].samples;
    // scipy.io.loadmat("OF.mat")["data"][[0, 1000, -1], 0]
    assert_close(x[0], -0.796, "data[0]");
    assert_close(x[1000], 0.151, "data[1000]");
    assert_close(x[122_879], -0.002, "data[-1]");
    // The data set's README, per-snapshot RMS: 0.387, 0.725, 0.462, 0.484, 0.002, 0.002.
    let want = [0.387, 0.725, 0.462, 0.484, 0.002, 0.002];
    for (block, w) in x.chunks(20_480).zip(want) {
        assert!((rms(block) - w).abs() < 0.001, "rms {} vs {w}", rms(block));
    }
}

// ---------------------------------------------------------------------------------------
// FEMTO
// ---------------------------------------------------------------------------------------

/// Every 10th file of each bearing, plus the file with the odd internal time stamp.
fn femto_sample(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for bearing in ["Bearing1_1", "Bearing3_1"] {
        let all = files(&dir.join(bearing), "csv");
        assert!(!all.is_empty(), "{bearing} has files");
        out.extend(all.into_iter().step_by(10));
    }
    out.push(dir.join("Bearing1_1/acc_02121.csv"));
    out
}

#[test]
fn femto_sample_reads_with_derived_rate() {
    let Some(dir) = data("femto") else { return };
    for path in femto_sample(&dir) {
        let rec = read_ok(&path);
        let name = path.display();
        assert_eq!(rec.format, Format::Csv);
        assert_eq!(rec.channel_names(), ["horiz", "vert"], "{name}");
        assert_eq!(rec.channels[0].source, "column 5");
        assert_eq!(rec.channels[1].source, "column 6");
        assert_eq!(rec.len(), 2560, "{name}");
        let rate = rec.sample_rate_hz.as_ref().unwrap();
        assert_eq!(rate.value, 25_600.0, "{name}");
        assert!(rate.source.starts_with("time columns"), "{}", rate.source);
        assert!(rec.shaft_speed_rpm.is_none());
    }
}

#[test]
fn femto_first_record_values_and_rms() {
    let Some(dir) = data("femto") else { return };
    let rec = read_ok(&dir.join("Bearing1_1/acc_00001.csv"));
    // First line of the file: 9,39,39,65664,0.552,-0.146
    assert_eq!(rec.channels[0].samples[0], 0.552);
    assert_eq!(rec.channels[1].samples[0], -0.146);
    // Second line: 9,39,39,65703,0.501,-0.48
    assert_eq!(rec.channels[0].samples[1], 0.501);
    assert_eq!(rec.channels[1].samples[1], -0.48);
    // The data set's README: RMS over the first 30 records of Bearing1_1 is 0.55 (horiz) and 0.47
    // (vert).
    let (mut h, mut v) = (Vec::new(), Vec::new());
    for i in 1..=30 {
        let r = read_ok(&dir.join(format!("Bearing1_1/acc_{i:05}.csv")));
        h.extend_from_slice(&r.channels[0].samples);
        v.extend_from_slice(&r.channels[1].samples);
    }
    assert!((rms(&h) - 0.55).abs() < 0.006, "horiz rms {}", rms(&h));
    assert!((rms(&v) - 0.47).abs() < 0.006, "vert rms {}", rms(&v));
}

// ---------------------------------------------------------------------------------------
// Robustness: truncated and garbled copies of real files
// ---------------------------------------------------------------------------------------

/// Reads `path` (a damaged copy), failing the test if the reader panics or returns an
/// error that does not name the file. With `ROTORWATCH_SHOW_ERRORS` set, prints the
/// errors.
fn read_damaged(path: &Path, what: &str) -> Result<Recording, ReadError> {
    let result = catch_unwind(AssertUnwindSafe(|| read_recording(path)))
        .unwrap_or_else(|_| panic!("reader panicked on {what} ({})", path.display()));
    if let Err(e) = &result {
        let name = path.file_name().unwrap().to_string_lossy();
        let msg = e.to_string();
        assert!(
            msg.contains(&*name),
            "{what}: message without file name: {msg}"
        );
        if std::env::var_os("ROTORWATCH_SHOW_ERRORS").is_some() {
            eprintln!("{what}: {msg}");
        }
    }
    result
}

/// Offsets of the element tags in a MAT-file: the top level, and inside uncompressed
/// matrices (one level of sub-elements).
fn mat_tag_offsets(bytes: &[u8]) -> Vec<usize> {
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().unwrap()) as usize;
    let mut tags = Vec::new();
    let mut off = 128;
    while off + 8 <= bytes.len() {
        tags.push(off);
        let (ty, n) = (u32_at(off), u32_at(off + 4));
        if ty == 14 {
            let end = off + 8 + n;
            let mut sub = off + 8;
            while sub + 8 <= end {
                tags.push(sub);
                let first = u32_at(sub);
                sub += if first >> 16 != 0 {
                    8
                } else {
                    8 + u32_at(sub + 4).div_ceil(8) * 8
                };
            }
        }
        off += 8 + if ty == 15 { n } else { n.div_ceil(8) * 8 };
    }
    tags
}

/// Writes `bytes` as `name` in `dir`.
fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Truncated copies at each cut: every one must be an error naming the file.
fn check_truncations(tmp: &Path, stem: &str, ext: &str, bytes: &[u8], cuts: &[(usize, &str)]) {
    for &(cut, where_) in cuts {
        assert!(cut < bytes.len());
        let name = format!("{stem}_cut{cut}.{ext}");
        let path = put(tmp, &name, &bytes[..cut]);
        let result = read_damaged(&path, &format!("cut at {cut} ({where_})"));
        match (ext, result) {
            ("mat", Ok(_)) => panic!("{name}: truncated at {cut} ({where_}) read as Ok"),
            ("mat", Err(e)) => assert!(
                matches!(e.kind, ReadErrorKind::Truncated(_)),
                "{name} ({where_}): {e}"
            ),
            (_, _) => {}
        }
        std::fs::remove_file(&path).unwrap();
    }
}

/// Garbled copies: 1 to 3 bytes changed, at the `targets` offsets (tags, length fields;
/// each target covers 8 bytes) in every other copy and anywhere in the others. Binary
/// files get random bit flips; text files (`alphabet` given) get characters from the
/// alphabet, so that the damage reaches the parser rather than the UTF-8 check.
fn check_garbles(
    tmp: &Path,
    stem: &str,
    ext: &str,
    bytes: &[u8],
    targets: &[usize],
    alphabet: Option<&[u8]>,
    seed: u64,
) {
    let mut rng = Rng::new(seed);
    let mut errors = 0;
    let copies: usize = 40;
    for k in 0..copies {
        let mut copy = bytes.to_vec();
        let changes = 1 + rng.below(3);
        for _ in 0..changes {
            let pos = if k.is_multiple_of(2) && !targets.is_empty() {
                targets[rng.below(targets.len())] + rng.below(8)
            } else {
                rng.below(copy.len())
            };
            let pos = pos.min(copy.len() - 1);
            match alphabet {
                Some(a) => copy[pos] = a[rng.below(a.len())],
                None => copy[pos] ^= 1 << rng.below(8),
            }
        }
        let name = format!("{stem}_garbled{k}.{ext}");
        let path = put(tmp, &name, &copy);
        if read_damaged(&path, &format!("garbled copy {k}")).is_err() {
            errors += 1;
        }
        std::fs::remove_file(&path).unwrap();
    }
    eprintln!("{stem}: {errors} of {copies} garbled copies gave errors, none panicked");
}

#[test]
fn damaged_cwru_file_never_panics() {
    let Some(dir) = data("cwru") else { return };
    let bytes = std::fs::read(dir.join("105.mat")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let n = bytes.len();
    let cuts = [
        (0, "empty"),
        (10, "inside the header text"),
        (127, "inside the endian indicator"),
        (132, "inside the first tag"),
        (140, "inside the array flags tag"),
        (180, "inside the name element"),
        (1184, "inside the first signal's data"),
        (n / 2, "inside the second signal's data"),
        (n - 60, "inside the RPM matrix header"),
        (n - 4, "inside the RPM small element"),
        (n - 1, "one byte short"),
    ];
    check_truncations(tmp.path(), "105", "mat", &bytes, &cuts);
    // The truncation message names the variable and the offsets.
    let path = put(tmp.path(), "105.mat", &bytes[..1000]);
    let msg = read_damaged(&path, "cut at 1000").unwrap_err().to_string();
    assert!(msg.contains("105.mat"), "{msg}");
    assert!(msg.contains("variable X105_DE_time"), "{msg}");
    assert!(msg.contains("offset 128"), "{msg}");
    assert!(msg.contains("864 left"), "{msg}");
    let tags = mat_tag_offsets(&bytes);
    assert!(tags.len() > 10, "tags found: {tags:?}");
    check_garbles(tmp.path(), "105", "mat", &bytes, &tags, None, 0x105);
}

#[test]
fn damaged_mfpt_file_never_panics() {
    let Some(dir) = data("mfpt") else { return };
    let bytes = std::fs::read(dir.join("InnerRaceFault_vload_1.mat")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let n = bytes.len();
    let tags = mat_tag_offsets(&bytes);
    assert!(
        tags.len() >= 5,
        "one compressed element per variable: {tags:?}"
    );
    let second = tags[1];
    let cuts = [
        (64, "inside the header text"),
        (130, "inside the first compressed element's tag"),
        (150, "inside the zlib stream's start"),
        (n / 2, "inside the compressed struct"),
        (second + 4, "inside the second compressed element's tag"),
        (second + 20, "inside the second compressed element"),
        (n - 1, "one byte short"),
    ];
    check_truncations(tmp.path(), "mfpt", "mat", &bytes, &cuts);
    check_garbles(tmp.path(), "mfpt", "mat", &bytes, &tags, None, 0x3f97);
    // A flipped byte in the middle of the deflate stream must not pass silently.
    let mut copy = bytes.clone();
    copy[n / 3] ^= 0x55;
    let path = put(tmp.path(), "mfpt_flip.mat", &copy);
    let err = read_damaged(&path, "flip in deflate data").unwrap_err();
    assert!(
        matches!(err.kind, ReadErrorKind::Corrupt(_)),
        "flip in deflate data: {err}"
    );
}

#[test]
fn damaged_femto_file_never_panics() {
    let Some(dir) = data("femto") else { return };
    let bytes = std::fs::read(dir.join("Bearing1_1/acc_00001.csv")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let n = bytes.len();
    let cuts = [
        (0, "empty"),
        (5, "inside the first line"),
        (n / 2 + 3, "inside a line"),
        (n - 2, "inside the last value"),
    ];
    check_truncations(tmp.path(), "acc_00001", "csv", &bytes, &cuts);
    // A line cut after its third column is an error naming the line.
    let text = String::from_utf8(bytes.clone()).unwrap();
    let cut = text.match_indices('\n').nth(99).unwrap().0 + 12;
    let path = put(tmp.path(), "acc_00001.csv", &bytes[..cut]);
    let msg = read_damaged(&path, "cut inside line 101")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("line 101"), "{msg}");
    // Garbles: flipped bytes anywhere (commas, digits, line breaks).
    check_garbles(
        tmp.path(),
        "acc_00001",
        "csv",
        &bytes,
        &[],
        Some(b"0123456789.,;-+e \n\tx"),
        0xfe70,
    );
    let mut copy = bytes.clone();
    copy[text.match_indices('\n').nth(9).unwrap().0 + 3] = b'x';
    let path = put(tmp.path(), "acc_00001.csv", &copy);
    let msg = read_damaged(&path, "letter in line 11")
        .unwrap_err()
        .to_string();
    assert!(msg.contains("line 11, column"), "{msg}");
}

// ---------------------------------------------------------------------------------------
// Writers and dispatch
// ---------------------------------------------------------------------------------------

#[test]
fn wav_round_trip_is_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("sim.wav");
    let a: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.01).sin() * 3.5).collect();
    let b: Vec<f32> = (0..1000).map(|i| -(i as f32) * 1e-3).collect();
    wav::write(&path, 25_600, &[&a, &b]).unwrap();
    let rec = read_ok(&path);
    assert_eq!(rec.format, Format::Wav);
    assert_eq!(rec.channel_names(), ["ch0", "ch1"]);
    assert_eq!(rec.channels[0].samples, a);
    assert_eq!(rec.channels[1].samples, b);
    let rate = rec.sample_rate_hz.unwrap();
    assert_eq!(rate.value, 25_600.0);
    assert_eq!(rate.source, "WAV header");
}

#[test]
fn wav_writer_refuses_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("bad.wav");
    assert!(wav::write(&path, 1000, &[]).is_err());
    assert!(wav::write(&path, 0, &[&[0.0]]).is_err());
    let e = wav::write(&path, 1000, &[&[0.0, 1.0], &[0.0]]).unwrap_err();
    assert!(e.to_string().contains("bad.wav"), "{e}");
}

#[test]
fn truncated_wav_never_panics() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("full.wav");
    let x: Vec<f32> = (0..500).map(|i| i as f32).collect();
    wav::write(&path, 8000, &[&x, &x]).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    for cut in [0, 3, 11, 20, 30, 43, 44, 47, 100, bytes.len() - 1] {
        let p = put(tmp.path(), &format!("cut{cut}.wav"), &bytes[..cut]);
        let r = read_damaged(&p, &format!("WAV cut at {cut}"));
        assert!(r.is_err(), "WAV cut at {cut} read as Ok");
    }
    let targets: Vec<usize> = (0..44).step_by(4).collect();
    check_garbles(tmp.path(), "full", "wav", &bytes, &targets, None, 0x3a7);
}

#[test]
fn csv_round_trip_with_time_axis() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("sim.csv");
    let a: Vec<f32> = (0..3000)
        .map(|i| (i as f32 * 0.37).cos() * 2.25e-3)
        .collect();
    let b: Vec<f32> = (0..3000).map(|i| i as f32 * -1.5).collect();
    for fs in [12_000.0, 25_600.0, 2_560.5] {
        csv::write(&path, fs, &["acc_x", "acc_y"], &[&a, &b]).unwrap();
        let rec = read_ok(&path);
        assert_eq!(rec.channel_names(), ["acc_x", "acc_y"]);
        assert_eq!(rec.channels[0].samples, a);
        assert_eq!(rec.channels[1].samples, b);
        assert_eq!(rec.channels[1].source, "column 3");
        let rate = rec.sample_rate_hz.unwrap();
        assert_eq!(rate.value, fs);
        assert!(rate.source.starts_with("column time_s"), "{}", rate.source);
    }
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(
        text.starts_with("time_s,acc_x,acc_y\n0,"),
        "{}",
        &text[..40]
    );
}

#[test]
fn csv_writer_refuses_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("bad.csv");
    assert!(csv::write(&path, 1000.0, &["a"], &[]).is_err());
    assert!(csv::write(&path, 1000.0, &["a", "b"], &[&[0.0]]).is_err());
    assert!(csv::write(&path, 0.0, &["a"], &[&[0.0]]).is_err());
    assert!(csv::write(&path, 1000.0, &["a,b"], &[&[0.0]]).is_err());
    let e = csv::write(&path, 1000.0, &["a", "b"], &[&[0.0], &[]]).unwrap_err();
    assert!(e.to_string().contains("bad.csv"), "{e}");
}

#[test]
fn unsupported_extension_and_missing_file() {
    let tmp = tempfile::tempdir().unwrap();
    let path = put(tmp.path(), "signal.flac", b"fLaC");
    let e = read_recording(&path).unwrap_err();
    assert!(matches!(e.kind, ReadErrorKind::UnsupportedType(ref x) if x == "flac"));
    assert!(e.to_string().contains("signal.flac"));
    let e = read_recording(&tmp.path().join("absent.mat")).unwrap_err();
    assert!(matches!(e.kind, ReadErrorKind::Io(_)), "{e}");
    // .txt goes to the text reader.
    let path = put(tmp.path(), "plain.txt", b"1 2\n3 4\n5 6\n");
    let rec = read_ok(&path);
    assert_eq!(rec.channel_names(), ["ch0", "ch1"]);
    assert_eq!(rec.channels[1].samples, [2.0, 4.0, 6.0]);
}

#[test]
fn mat_without_signal_is_no_signal() {
    let Some(dir) = data("mfpt") else { return };
    // Keep only the header and the last compressed element (a scalar): no signal.
    let bytes = std::fs::read(dir.join("InnerRaceFault_vload_1.mat")).unwrap();
    let tags = mat_tag_offsets(&bytes);
    let last = *tags.last().unwrap();
    let mut copy = bytes[..128].to_vec();
    copy.extend_from_slice(&bytes[last..]);
    let tmp = tempfile::tempdir().unwrap();
    let path = put(tmp.path(), "scalars.mat", &copy);
    let e = read_recording(&path).unwrap_err();
    assert!(matches!(e.kind, ReadErrorKind::NoSignal(_)), "{e}");
    assert!(e.to_string().contains("1×1 double"), "{e}");
}
