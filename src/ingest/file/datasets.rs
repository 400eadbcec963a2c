//! The data-set conventions of MAT files: how the public bearing data sets name their
//! variables, and how those variables become a [`Recording`]. The file format itself
//! (tags, padding, compression, arrays) is [`super::mat`]; this module only reads the
//! [`MatVariable`]s it gives.
//!
//! * **CWRU** (Case Western Reserve University Bearing Data Center): `Xnnn_DE_time`,
//!   `Xnnn_FE_time`, `Xnnn_BA_time`, `XnnnRPM`.
//! * **MFPT** (Society for Machinery Failure Prevention Technology): a struct `bearing`
//!   with fields `gs`, `sr`, `rate`.
//! * **Anything else** (the IMS matrices among them): numeric vectors and narrow matrices.

use super::mat::{MatClass, MatVariable};
use super::{Channel, Format, ReadError, ReadErrorKind, Recording, Sourced};
use std::path::Path;

/// Smallest vector taken as a signal by the generic mapping.
const MIN_SIGNAL_LEN: usize = 16;
/// Largest number of channels taken from the columns (or rows) of one matrix.
const MAX_MATRIX_CHANNELS: usize = 64;

/// `X105_DE_time` → (`105`, `DE`).
fn cwru_signal(name: &str) -> Option<(&str, &str)> {
    let rest = name.strip_prefix('X')?;
    let (num, kind) = rest.split_once('_')?;
    let kind = kind.strip_suffix("_time")?;
    (is_digits(num) && matches!(kind, "DE" | "FE" | "BA")).then_some((num, kind))
}

/// `X105RPM` → `105`.
fn cwru_rpm(name: &str) -> Option<&str> {
    let num = name.strip_prefix('X')?.strip_suffix("RPM")?;
    is_digits(num).then_some(num)
}

fn is_digits(s: &str) -> bool {
    !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit())
}

/// Record numbers compare as numbers: `098` equals `98`.
fn same_number(a: &str, b: &str) -> bool {
    let a = a.trim_start_matches('0');
    let b = b.trim_start_matches('0');
    a == b
}

/// The record number a file name starts with: `105.mat` → `105`, `130@6_0.mat` → `130`.
fn stem_number(path: &Path) -> Option<&str> {
    let stem = path.file_stem()?.to_str()?;
    let end = stem
        .bytes()
        .position(|b| !b.is_ascii_digit())
        .unwrap_or(stem.len());
    (end > 0).then(|| &stem[..end])
}

fn to_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// Maps parsed variables to a recording, recognising the dataset layouts:
///
/// * **CWRU** (`Xnnn_DE_time`, `Xnnn_FE_time`, `Xnnn_BA_time`, `XnnnRPM`): channels `DE`,
///   `FE`, `BA`, speed from `XnnnRPM`, no sample rate (the files do not carry it).
///   Variables are selected by record number: the prefix equal to the number the file name
///   starts with; else, if there is only one prefix (3001.mat holds `X056_DE_time`), that
///   one; else all of them, with channels named `X098_DE`… and no speed.
/// * **MFPT** (a struct with a numeric vector field `gs`, e.g. `bearing`): channel `gs`,
///   sample rate from field `sr`, speed from field `rate` (shaft Hz) × 60. Other variables
///   are ignored.
/// * **Anything else**: every real numeric vector of at least 16 values is a channel
///   named after its variable; an N×M matrix with M ≤ 64 gives M channels `name[0]`…
///   (columns; rows when the matrix is wide). Channels shorter than the longest are left
///   out. No sample rate or speed.
///
/// # Errors
/// [`ReadErrorKind::NoSignal`] when no variable gives a channel;
/// [`ReadErrorKind::Unsupported`] when the selected CWRU channels differ in length.
pub fn to_recording(path: &Path, vars: &[MatVariable]) -> Result<Recording, ReadError> {
    let err = |kind| ReadError::new(path, kind);
    let make = |channels, sample_rate_hz, shaft_speed_rpm| Recording {
        path: path.to_path_buf(),
        format: Format::Mat,
        channels,
        sample_rate_hz,
        shaft_speed_rpm,
    };

    // CWRU.
    let signals: Vec<(&MatVariable, &str, &str)> = vars
        .iter()
        .filter(|v| v.is_real_vector() && v.numel() > 0)
        .filter_map(|v| cwru_signal(&v.name).map(|(num, kind)| (v, num, kind)))
        .collect();
    if !signals.is_empty() {
        let mut prefixes: Vec<&str> = Vec::new();
        for &(_, num, _) in &signals {
            if !prefixes.iter().any(|p| same_number(p, num)) {
                prefixes.push(num);
            }
        }
        let stem = stem_number(path);
        let matching: Option<&str> =
            stem.and_then(|s| prefixes.iter().copied().find(|p| same_number(p, s)));
        let (chosen, prefixed_names): (Vec<&str>, bool) = match matching {
            Some(p) => (vec![p], false),
            None if prefixes.len() == 1 => (prefixes.clone(), false),
            None => (prefixes.clone(), true),
        };
        let channels: Vec<Channel> = signals
            .iter()
            .filter(|(_, num, _)| chosen.iter().any(|p| same_number(p, num)))
            .map(|&(v, num, kind)| Channel {
                name: if prefixed_names {
                    format!("X{num}_{kind}")
                } else {
                    kind.to_string()
                },
                source: format!("variable {}", v.name),
                samples: to_f32(v.numeric().unwrap_or(&[])),
            })
            .collect();
        if let Some(first) = channels.first() {
            let n = first.samples.len();
            if channels.iter().any(|c| c.samples.len() != n) {
                let lens: Vec<String> = channels
                    .iter()
                    .map(|c| format!("{} has {}", c.name, c.samples.len()))
                    .collect();
                return Err(err(ReadErrorKind::Unsupported(format!(
                    "channels of unequal length ({}); name the file after one record number \
                     to select it",
                    lens.join(", ")
                ))));
            }
        }
        let speed = match chosen.as_slice() {
            [p] => vars.iter().find_map(|v| {
                let num = cwru_rpm(&v.name)?;
                if !same_number(num, p) {
                    return None;
                }
                let rpm = v.scalar().filter(|x| x.is_finite() && *x > 0.0)?;
                Some(Sourced::new(rpm, format!("variable {}", v.name)))
            }),
            _ => None,
        };
        return Ok(make(channels, None, speed));
    }

    // MFPT: a struct with a signal field `gs`.
    for v in vars.iter().filter(|v| v.class == MatClass::Struct) {
        let Some(gs) = v.field("gs") else { continue };
        if !gs.is_real_vector() || gs.numel() < MIN_SIGNAL_LEN {
            continue;
        }
        let positive = |field: &str| {
            v.field(field)
                .and_then(MatVariable::scalar)
                .filter(|x| x.is_finite() && *x > 0.0)
        };
        let rate = positive("sr").map(|sr| Sourced::new(sr, format!("struct field {}.sr", v.name)));
        let speed = positive("rate")
            .map(|hz| Sourced::new(hz * 60.0, format!("struct field {}.rate ({hz} Hz)", v.name)));
        let channel = Channel {
            name: "gs".into(),
            source: format!("struct field {}.gs", v.name),
            samples: to_f32(gs.numeric().unwrap_or(&[])),
        };
        return Ok(make(vec![channel], rate, speed));
    }

    // Generic: numeric vectors and narrow matrices.
    let mut channels = Vec::new();
    for v in vars
        .iter()
        .filter(|v| v.is_real_signal_class() && v.dims.len() == 2)
    {
        let data = v.numeric().unwrap_or(&[]);
        let (rows, cols) = (v.dims[0], v.dims[1]);
        if rows == 1 || cols == 1 {
            if data.len() >= MIN_SIGNAL_LEN {
                channels.push(Channel {
                    name: v.name.clone(),
                    source: format!("variable {}", v.name),
                    samples: to_f32(data),
                });
            }
        } else if cols <= rows && cols <= MAX_MATRIX_CHANNELS && rows >= MIN_SIGNAL_LEN {
            for (j, column) in data.chunks_exact(rows).enumerate() {
                channels.push(Channel {
                    name: format!("{}[{j}]", v.name),
                    source: format!("variable {}(:,{})", v.name, j + 1),
                    samples: to_f32(column),
                });
            }
        } else if rows < cols && rows <= MAX_MATRIX_CHANNELS && cols >= MIN_SIGNAL_LEN {
            for i in 0..rows {
                channels.push(Channel {
                    name: format!("{}[{i}]", v.name),
                    source: format!("variable {}({},:)", v.name, i + 1),
                    samples: data
                        .iter()
                        .skip(i)
                        .step_by(rows)
                        .map(|&x| x as f32)
                        .collect(),
                });
            }
        }
    }
    let longest = channels.iter().map(|c| c.samples.len()).max().unwrap_or(0);
    channels.retain(|c| c.samples.len() == longest);
    if channels.is_empty() {
        let listed: Vec<String> = vars.iter().map(MatVariable::describe).collect();
        let msg = if listed.is_empty() {
            "the file holds no variables".to_string()
        } else {
            format!(
                "no numeric vector of at least {MIN_SIGNAL_LEN} values; variables: {}",
                listed.join(", ")
            )
        };
        return Err(err(ReadErrorKind::NoSignal(msg)));
    }
    Ok(make(channels, None, None))
}
