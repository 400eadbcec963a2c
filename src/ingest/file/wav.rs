//! WAV recordings, read and written with `hound`.
//!
//! Role: read RIFF WAVE files (PCM integer 8, 16, 24 or 32 bit, scaled to [-1, 1), and
//! 32-bit IEEE float; any channel count, named `ch0`, `ch1`…; sample rate from the header)
//! into a [`Recording`], and write 32-bit float WAV files, which is how the simulator
//! stores its output. The [`WriteError`] type is shared by the WAV and CSV writers.

use super::{Channel, Format, ReadError, ReadErrorKind, Recording, Sourced};
use std::path::{Path, PathBuf};

/// What went wrong writing a recording. Its `Display` names the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: cannot write: {kind}", path.display())]
pub struct WriteError {
    /// The file being written.
    pub path: PathBuf,
    /// What is wrong.
    pub kind: WriteErrorKind,
}

/// The reasons a recording cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteErrorKind {
    /// The file could not be created or written.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// The arguments describe no valid recording (no channels, unequal lengths, bad rate).
    #[error("invalid input: {0}")]
    InvalidInput(String),
}

impl WriteError {
    /// An error about `path`.
    pub fn new(path: &Path, kind: WriteErrorKind) -> Self {
        WriteError {
            path: path.to_path_buf(),
            kind,
        }
    }
}

/// True for hound's ways of saying the file ended early.
fn is_eof(e: &std::io::Error) -> bool {
    e.kind() == std::io::ErrorKind::UnexpectedEof
        || e.to_string().contains("Failed to read enough bytes")
}

/// Maps a `hound` error to the reader's error kinds; `eof` describes an early end.
fn read_kind(err: hound::Error, eof: impl FnOnce() -> String) -> ReadErrorKind {
    match err {
        hound::Error::IoError(e) if is_eof(&e) => ReadErrorKind::Truncated(eof()),
        hound::Error::IoError(e) => ReadErrorKind::Io(e),
        hound::Error::FormatError(m) => {
            ReadErrorKind::Corrupt(format!("not a valid WAV file: {m}"))
        }
        hound::Error::Unsupported => {
            ReadErrorKind::Unsupported("a WAV feature hound does not read".into())
        }
        hound::Error::TooWide => {
            ReadErrorKind::Corrupt("sample bits exceed the sample container".into())
        }
        hound::Error::UnfinishedSample => {
            ReadErrorKind::Truncated("the data ends in the middle of a sample".into())
        }
        hound::Error::InvalidSampleFormat => {
            ReadErrorKind::Unsupported("unsupported sample format".into())
        }
    }
}

/// Reads a WAV recording: channels `ch0`, `ch1`…, integer PCM scaled to [-1, 1), float
/// as stored; sample rate from the header.
///
/// # Errors
/// [`ReadError`] naming the file: unreadable, truncated, not a WAV file, an unsupported
/// sample format (64-bit float, compressed), or no samples.
pub fn read(path: &Path) -> Result<Recording, ReadError> {
    let err = |kind| ReadError::new(path, kind);
    let file_len = std::fs::metadata(path)
        .map_err(|e| err(ReadErrorKind::Io(e)))?
        .len();
    if file_len == 0 {
        return Err(err(ReadErrorKind::Truncated("the file is empty".into())));
    }
    let reader = hound::WavReader::open(path).map_err(|e| {
        err(read_kind(e, || {
            format!(
                "the file ({file_len} bytes) ends inside the WAV header or a chunk it announces"
            )
        }))
    })?;
    let spec = reader.spec();
    let n_ch = usize::from(spec.channels);
    if n_ch == 0 {
        return Err(err(ReadErrorKind::Corrupt(
            "the header announces 0 channels".into(),
        )));
    }
    if spec.sample_rate == 0 {
        return Err(err(ReadErrorKind::Corrupt(
            "the header announces a sample rate of 0 Hz".into(),
        )));
    }
    // Preallocate no more than the file can hold, whatever the header claims.
    let bytes_per_sample = usize::from(spec.bits_per_sample.div_ceil(8).max(1));
    let announced = reader.len() as usize;
    let fits = usize::try_from(file_len).unwrap_or(usize::MAX) / bytes_per_sample;
    let frames_cap = announced.min(fits) / n_ch;
    let mut channels: Vec<Vec<f32>> = (0..n_ch).map(|_| Vec::with_capacity(frames_cap)).collect();

    let mut push = |i: usize, x: f32| channels[i % n_ch].push(x);
    let mut count = 0usize;
    let truncated = |count: usize, e: hound::Error| {
        read_kind(e, || {
            format!("the data ends after {count} of the {announced} samples the header announces")
        })
    };
    match (spec.sample_format, spec.bits_per_sample) {
        (hound::SampleFormat::Float, 32) => {
            let mut reader = reader;
            for s in reader.samples::<f32>() {
                let x = s.map_err(|e| err(truncated(count, e)))?;
                push(count, x);
                count += 1;
            }
        }
        (hound::SampleFormat::Int, bits @ 1..=32) => {
            // Full scale is 2^(bits-1): the result lies in [-1, 1).
            let scale = 1.0 / 2f64.powi(i32::from(bits) - 1);
            let mut reader = reader;
            for s in reader.samples::<i32>() {
                let x = s.map_err(|e| err(truncated(count, e)))?;
                push(count, (f64::from(x) * scale) as f32);
                count += 1;
            }
        }
        (format, bits) => {
            return Err(err(ReadErrorKind::Unsupported(format!(
                "{bits}-bit {} samples; rotorwatch reads 8/16/24/32-bit integer and 32-bit \
                 float WAV",
                match format {
                    hound::SampleFormat::Float => "float",
                    hound::SampleFormat::Int => "integer",
                }
            ))));
        }
    }
    // An incomplete last frame (a length not a multiple of the channel count) is dropped.
    let frames = count / n_ch;
    for c in &mut channels {
        c.truncate(frames);
    }
    if frames == 0 {
        return Err(err(ReadErrorKind::NoSignal(
            "the data chunk holds no samples".into(),
        )));
    }
    Ok(Recording {
        path: path.to_path_buf(),
        format: Format::Wav,
        channels: channels
            .into_iter()
            .enumerate()
            .map(|(i, samples)| Channel {
                name: format!("ch{i}"),
                source: format!("WAV channel {i}"),
                samples,
            })
            .collect(),
        sample_rate_hz: Some(Sourced::new(f64::from(spec.sample_rate), "WAV header")),
        shaft_speed_rpm: None,
    })
}

/// Writes a 32-bit float WAV file with one channel per slice (all of equal length),
/// interleaved as WAV requires.
///
/// # Errors
/// [`WriteErrorKind::InvalidInput`] for no channels, more than 65535 channels, channels
/// of unequal length or a sample rate of 0; [`WriteErrorKind::Io`] when the file cannot be
/// written.
pub fn write(path: &Path, sample_rate_hz: u32, channels: &[&[f32]]) -> Result<(), WriteError> {
    let invalid = |m: String| WriteError::new(path, WriteErrorKind::InvalidInput(m));
    let Some(first) = channels.first() else {
        return Err(invalid("no channels to write".into()));
    };
    let n_ch = u16::try_from(channels.len()).map_err(|_| {
        invalid(format!(
            "{} channels; WAV holds at most 65535",
            channels.len()
        ))
    })?;
    if sample_rate_hz == 0 {
        return Err(invalid("sample rate of 0 Hz".into()));
    }
    let len = first.len();
    if let Some((i, c)) = channels.iter().enumerate().find(|(_, c)| c.len() != len) {
        return Err(invalid(format!(
            "channels of unequal length: channel 0 has {len} samples, channel {i} has {}",
            c.len()
        )));
    }
    let spec = hound::WavSpec {
        channels: n_ch,
        sample_rate: sample_rate_hz,
        bits_per_sample: 32,
        sample_format: hound::SampleFormat::Float,
    };
    let io = |e: hound::Error| {
        let kind = match e {
            hound::Error::IoError(e) => WriteErrorKind::Io(e),
            other => WriteErrorKind::InvalidInput(other.to_string()),
        };
        WriteError::new(path, kind)
    };
    let mut writer = hound::WavWriter::create(path, spec).map_err(io)?;
    for i in 0..len {
        for c in channels {
            writer.write_sample(c[i]).map_err(io)?;
        }
    }
    writer.finalize().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_int(path: &Path, bits: u16, channels: u16, samples: &[i32]) {
        let spec = hound::WavSpec {
            channels,
            sample_rate: 12_000,
            bits_per_sample: bits,
            sample_format: hound::SampleFormat::Int,
        };
        let mut w = hound::WavWriter::create(path, spec).unwrap();
        for &s in samples {
            match bits {
                8 => w.write_sample(s as i8).unwrap(),
                16 => w.write_sample(s as i16).unwrap(),
                _ => w.write_sample(s).unwrap(),
            }
        }
        w.finalize().unwrap();
    }

    #[test]
    fn integer_pcm_is_scaled_to_unit_range() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [(u16, [i32; 4], [f32; 4]); 4] = [
            (8, [-128, 64, 127, 0], [-1.0, 0.5, 127.0 / 128.0, 0.0]),
            (16, [-32768, 16384, -1, 0], [-1.0, 0.5, -1.0 / 32768.0, 0.0]),
            (
                24,
                [-8_388_608, 4_194_304, 1, 0],
                [-1.0, 0.5, 1.0 / 8_388_608.0, 0.0],
            ),
            (
                32,
                [i32::MIN, 1 << 30, 0, -(1 << 29)],
                [-1.0, 0.5, 0.0, -0.25],
            ),
        ];
        for (bits, samples, want) in cases {
            let path = dir.path().join(format!("i{bits}.wav"));
            write_int(&path, bits, 2, &samples);
            let r = read(&path).unwrap();
            assert_eq!(r.channel_names(), ["ch0", "ch1"], "{bits} bit");
            assert_eq!(r.channels[0].samples, [want[0], want[2]], "{bits} bit");
            assert_eq!(r.channels[1].samples, [want[1], want[3]], "{bits} bit");
            assert_eq!(r.sample_rate_hz.as_ref().unwrap().value, 12_000.0);
        }
    }

    #[test]
    fn three_channels_deinterleave() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("three.wav");
        let (a, b, c) = ([1.0f32, 2.0], [3.0f32, 4.0], [5.0f32, 6.0]);
        write(&path, 100, &[&a, &b, &c]).unwrap();
        let r = read(&path).unwrap();
        assert_eq!(r.channel_names(), ["ch0", "ch1", "ch2"]);
        assert_eq!(r.channels[2].samples, c);
        assert_eq!(r.channels[1].source, "WAV channel 1");
    }

    #[test]
    fn empty_and_foreign_files() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.wav");
        write(&path, 100, &[&[]]).unwrap();
        let e = read(&path).unwrap_err();
        assert!(matches!(e.kind, ReadErrorKind::NoSignal(_)), "{e}");
        let path = dir.path().join("text.wav");
        std::fs::write(
            &path,
            b"this is no RIFF file, just some text to fill 44 bytes",
        )
        .unwrap();
        let e = read(&path).unwrap_err();
        assert!(matches!(e.kind, ReadErrorKind::Corrupt(_)), "{e}");
        assert!(e.to_string().contains("text.wav"));
    }
}
