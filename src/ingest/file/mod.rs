//! Recordings on disk: MATLAB v5 `.mat` (CWRU, MFPT, IMS), WAV and CSV (FEMTO and plain
//! one-column-per-channel files), read into a [`Recording`]; WAV and CSV written back.
//!
//! Every value taken from a file says where it came from ([`Sourced`]), so that a report
//! can tell the analyst "speed 1797 r/min from variable X105RPM". A truncated, corrupt or
//! unsupported file gives a [`ReadError`] naming the file and what is wrong; no input
//! panics.

pub mod csv;
pub mod datasets;
pub mod mat;
pub mod wav;

use std::fmt;
use std::path::{Path, PathBuf};

/// How much memory a reader may take for one file: the bytes read or inflated from it
/// and the length of one text line. A file beyond them is refused with a clear error,
/// never read into an allocation the machine cannot make.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadLimits {
    /// Most bytes of one file, and most bytes inflated from its compressed elements in
    /// all.
    pub max_bytes: usize,
    /// Longest line of a text file, bytes.
    pub max_line_bytes: usize,
}

/// The environment variable that sets [`ReadLimits::max_bytes`] in MiB.
pub const MAX_MB_ENV: &str = "ROTORWATCH_READ_MAX_MB";

impl Default for ReadLimits {
    /// 1 GiB per file (the public data sets' largest files are tens of MB) and 1 MiB per
    /// line (a row of a few thousand channels).
    fn default() -> Self {
        ReadLimits {
            max_bytes: 1 << 30,
            max_line_bytes: 1 << 20,
        }
    }
}

impl ReadLimits {
    /// The defaults, with `max_bytes` from [`MAX_MB_ENV`] when it holds a whole number of
    /// MiB.
    pub fn from_env() -> ReadLimits {
        let mut l = ReadLimits::default();
        if let Some(mb) = std::env::var(MAX_MB_ENV)
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .filter(|mb| *mb > 0)
        {
            l.max_bytes = mb.saturating_mul(1 << 20);
        }
        l
    }

    /// Reads `path` whole when its size is within `max_bytes`.
    ///
    /// # Errors
    /// [`ReadErrorKind::Io`] when it cannot be read, [`ReadErrorKind::TooLarge`] when it
    /// is larger than the limit.
    pub fn read_file(&self, path: &Path) -> Result<Vec<u8>, ReadErrorKind> {
        use std::io::Read;
        let f = std::fs::File::open(path)?;
        let len = f.metadata()?.len();
        if len > self.max_bytes as u64 {
            return Err(ReadErrorKind::TooLarge(format!(
                "the file is {len} bytes, more than the limit of {} ({MAX_MB_ENV} sets it in MiB)",
                self.max_bytes
            )));
        }
        let mut bytes = Vec::with_capacity(len as usize);
        f.take(self.max_bytes as u64 + 1).read_to_end(&mut bytes)?;
        if bytes.len() > self.max_bytes {
            return Err(ReadErrorKind::TooLarge(format!(
                "the file grew beyond the limit of {} bytes while read",
                self.max_bytes
            )));
        }
        Ok(bytes)
    }
}

/// A value and where it came from (a variable in the file, a header field, a flag, a
/// convention).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Sourced<T> {
    /// The value.
    pub value: T,
    /// Where it came from, for a person: `variable X105RPM`, `struct field bearing.sr`.
    pub source: String,
}

impl<T> Sourced<T> {
    /// A value with its source.
    pub fn new(value: T, source: impl Into<String>) -> Self {
        Sourced {
            value,
            source: source.into(),
        }
    }
}

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// Channel name: `DE`, `FE`, `BA` for CWRU (from the variable name), `gs` for MFPT,
    /// `horiz`/`vert` for FEMTO, `ch0`… when the file has no names.
    pub name: String,
    /// Where the samples came from (`variable X105_DE_time`, `column 5`).
    pub source: String,
    /// Samples in the file's unit (g for CWRU, MFPT and FEMTO).
    pub samples: Vec<f32>,
}

/// File formats rotorwatch reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// MATLAB Level 5 MAT-file.
    Mat,
    /// RIFF WAVE, PCM integer or IEEE float.
    Wav,
    /// Comma-separated text.
    Csv,
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Format::Mat => "MATLAB v5",
            Format::Wav => "WAV",
            Format::Csv => "CSV",
        })
    }
}

/// A recording read from disk: channels of equal length and whatever metadata the file
/// carried.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The file read.
    pub path: PathBuf,
    /// Its format.
    pub format: Format,
    /// The channels, in file order. Never empty; all of the same length.
    pub channels: Vec<Channel>,
    /// Sample rate, when the file carries it (MFPT `bearing.sr`, WAV header, FEMTO time
    /// columns).
    pub sample_rate_hz: Option<Sourced<f64>>,
    /// Shaft speed, when the file carries it (CWRU `XnnnRPM`, MFPT `bearing.rate`).
    pub shaft_speed_rpm: Option<Sourced<f64>>,
}

impl Recording {
    /// Samples per channel.
    pub fn len(&self) -> usize {
        self.channels.first().map_or(0, |c| c.samples.len())
    }

    /// True when the channels hold no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The channel whose name equals `name` (ASCII case-insensitive).
    pub fn channel(&self, name: &str) -> Option<&Channel> {
        self.channels
            .iter()
            .find(|c| c.name.eq_ignore_ascii_case(name))
    }

    /// Channel names, for messages.
    pub fn channel_names(&self) -> Vec<&str> {
        self.channels.iter().map(|c| c.name.as_str()).collect()
    }
}

/// What went wrong reading a recording. Its `Display` names the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", path.display())]
pub struct ReadError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong.
    pub kind: ReadErrorKind,
}

/// The reasons a recording cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadErrorKind {
    /// The file could not be opened or read.
    #[error("cannot read the file: {0}")]
    Io(#[from] std::io::Error),
    /// The extension names no format rotorwatch reads.
    #[error("unsupported file type {0:?}; rotorwatch reads .mat, .wav and .csv")]
    UnsupportedType(String),
    /// The file ends before a structure it announces.
    #[error("truncated: {0}")]
    Truncated(String),
    /// The bytes contradict the format.
    #[error("corrupt: {0}")]
    Corrupt(String),
    /// A valid file using a feature rotorwatch does not read.
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// The file is valid but holds no signal to analyse.
    #[error("no signal: {0}")]
    NoSignal(String),
    /// The file, its inflated content or one of its lines exceeds [`ReadLimits`].
    #[error("too large: {0}")]
    TooLarge(String),
}

impl ReadError {
    /// An error about `path`.
    pub fn new(path: &Path, kind: ReadErrorKind) -> Self {
        ReadError {
            path: path.to_path_buf(),
            kind,
        }
    }
}

/// Reads a recording, choosing the reader by the file extension.
///
/// # Errors
/// [`ReadError`] naming the file: unreadable, unsupported type, truncated or corrupt.
pub fn read_recording(path: &Path) -> Result<Recording, ReadError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "mat" => mat::read(path),
        "wav" => wav::read(path),
        "csv" | "txt" => csv::read(path),
        _ => Err(ReadError::new(path, ReadErrorKind::UnsupportedType(ext))),
    }
}
