//! The readers' memory is bounded: a zlib bomb in a `.mat` and a 40 MB one-line CSV are
//! refused with a clear error, by the library and by `rotorwatch analyze` as its own
//! process, without the allocations they ask for.

use rotorwatch::ingest::file::{ReadErrorKind, ReadLimits, csv, mat};
use std::io::Write;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_rotorwatch");

/// A MAT v5 file whose one compressed element announces a 3 GiB array: the zlib stream
/// holds the tag and 1 MiB of zeros, and the element is padded to 3 MiB, so that its
/// announced size stays within deflate's 1032:1 ratio of the element's size.
fn zlib_bomb() -> Vec<u8> {
    let mut header = vec![b' '; 128];
    let text = b"MATLAB 5.0 MAT-file, a zlib bomb";
    header[..text.len()].copy_from_slice(text);
    header[124..126].copy_from_slice(&0x0100u16.to_le_bytes());
    header[126..128].copy_from_slice(b"IM");
    let announced: u32 = 3 << 30;
    let mut inner = Vec::new();
    inner.extend_from_slice(&14u32.to_le_bytes()); // miMATRIX
    inner.extend_from_slice(&announced.to_le_bytes());
    inner.resize(8 + (1 << 20), 0);
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    z.write_all(&inner).unwrap();
    let mut data = z.finish().unwrap();
    data.resize(3 << 20, 0);
    let mut file = header;
    file.extend_from_slice(&15u32.to_le_bytes()); // miCOMPRESSED
    file.extend_from_slice(&(data.len() as u32).to_le_bytes());
    file.extend_from_slice(&data);
    file
}

#[test]
fn a_zlib_bomb_is_refused_by_the_limit_on_inflated_bytes() {
    let bomb = zlib_bomb();
    let e = mat::parse_variables(&bomb).unwrap_err();
    assert!(matches!(e, ReadErrorKind::TooLarge(_)), "{e}");
    let text = e.to_string();
    assert!(
        text.contains("3221225480 bytes") && text.contains("ROTORWATCH_READ_MAX_MB"),
        "{text}"
    );

    // The limit is the caller's: a smaller one refuses a smaller announcement.
    let small = ReadLimits {
        max_bytes: 1 << 10,
        ..ReadLimits::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bomb.mat");
    std::fs::write(&path, &bomb).unwrap();
    let e = mat::read_within(&path, &small).unwrap_err();
    assert!(matches!(e.kind, ReadErrorKind::TooLarge(_)), "{e}");

    // `analyze` as its own process: a clear error and an exit, not an abort.
    let out = Command::new(BIN)
        .arg("analyze")
        .arg(&path)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.code().is_some(),
        "ended by a signal: {:?}",
        out.status
    );
    assert!(!out.status.success());
    assert!(err.contains("too large"), "{err}");
}

#[test]
fn a_forty_megabyte_line_of_csv_is_refused_before_it_is_split() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("one-line.csv");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    for _ in 0..10_000_000 {
        f.write_all(b"1.5,").unwrap();
    }
    f.write_all(b"1.5\n").unwrap();
    drop(f);
    assert!(std::fs::metadata(&path).unwrap().len() > 40_000_000);
    let e = csv::read_within(&path, &ReadLimits::default()).unwrap_err();
    assert!(matches!(e.kind, ReadErrorKind::TooLarge(_)), "{e}");
    assert!(
        e.to_string().contains("line 1 is 40000003 bytes long"),
        "{e}"
    );

    // A file larger than the whole-file limit is refused before it is read.
    let e = csv::read_within(
        &path,
        &ReadLimits {
            max_bytes: 1 << 20,
            ..ReadLimits::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("more than the limit"), "{e}");

    let out = Command::new(BIN)
        .arg("analyze")
        .arg(&path)
        .args(["--fs", "12000"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("too large"), "{err}");

    // Many columns on short lines are refused too.
    let wide = dir.path().join("wide.csv");
    let row = vec!["1"; csv::MAX_COLUMNS + 1].join(",");
    std::fs::write(&wide, format!("{row}\n{row}\n")).unwrap();
    let e = csv::read_within(&wide, &ReadLimits::default()).unwrap_err();
    assert!(matches!(e.kind, ReadErrorKind::TooLarge(_)), "{e}");
}
