//! The daemon's configuration: the TOML schema of `rotorwatch serve --config FILE`, its
//! defaults, the embedded demo configuration, and a validation that reports every problem
//! at once, each with its key path (`channels[2].bearing: ...`), before anything starts.
//!
//! Pure: the file is read by the caller; this module turns text into a checked value.
//!
//! ```toml
//! data_dir = "/var/lib/rotorwatch"
//!
//! [http]
//! bind = "127.0.0.1:8080"
//!
//! [analysis]
//! window = 65536          # samples, a power of two
//! hop = 16384             # samples between reports
//!
//! [[streams]]
//! name = "rig1"           # iceoryx2 service rotorwatch/rig1
//! channels = 2
//! sample_rate_hz = 25600
//!
//! [[channels]]
//! id = "rig1-de"
//! stream = "rig1"
//! index = 0
//! machine = "compressor-1"
//! bearing = "cwru-6205"
//! unit = "g"
//! speed = { source = "tachometer", fallback_rpm = 1797 }
//! ```

use crate::alarms::rules::{RawRuleSpec, RuleSpec};
use crate::bearing::Catalogue;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The whole configuration of one daemon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServeConfig {
    /// Where the daemon keeps its state (signature library, alarm database).
    #[serde(default = "default_data_dir")]
    pub data_dir: PathBuf,
    /// The HTTP server.
    #[serde(default)]
    pub http: HttpConfig,
    /// How every channel is analysed (a channel may override the band).
    #[serde(default)]
    pub analysis: AnalysisConfig,
    /// The shared-memory streams to subscribe to.
    #[serde(default)]
    pub streams: Vec<StreamConfig>,
    /// The sensors, each a channel of a stream.
    #[serde(default)]
    pub channels: Vec<ChannelConfig>,
    /// Alarm rules, history and notifications.
    #[serde(default)]
    pub alarms: AlarmsConfig,
    /// The fault-signature library's grid and sensor model (`rotorwatch signatures
    /// build --config` builds `<data_dir>/signatures.json` from it; the daemon refuses a
    /// library built for other values).
    #[serde(default)]
    pub signatures: crate::signatures::LibrarySpec,
    /// The condition history: trends, spectrum snapshots, retention.
    #[serde(default)]
    pub history: HistoryConfig,
}

/// The condition history (`[history]`): what is kept of every channel and for how long.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistoryConfig {
    /// Keep a history at all (default true).
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// The SQLite file, relative to `data_dir` unless absolute (default history.sqlite).
    #[serde(default = "default_history_database")]
    pub database: PathBuf,
    /// A spectrum snapshot of each channel this often, minutes (default 10; 0: only at
    /// alarm transitions).
    #[serde(default = "default_snapshot_every_min")]
    pub snapshot_every_min: f64,
    /// Every report's indicators are kept this long, hours (default 2).
    #[serde(default = "default_full_resolution_h")]
    pub full_resolution_h: f64,
    /// Older trend rows are folded into min/mean/max over buckets this wide, s (default 60).
    #[serde(default = "default_aggregate_s")]
    pub aggregate_s: f64,
    /// Buckets older than this are folded again into wider ones, days (default 2).
    #[serde(default = "default_coarse_after_days")]
    pub coarse_after_days: f64,
    /// Width of those wider buckets, s (default 1800).
    #[serde(default = "default_coarse_aggregate_s")]
    pub coarse_aggregate_s: f64,
    /// Every periodic snapshot is kept this long, hours (default 24); older ones are
    /// thinned to one per `snapshot_sparse_every_h` (those of alarm transitions stay).
    #[serde(default = "default_snapshot_dense_h")]
    pub snapshot_dense_h: f64,
    /// One periodic snapshot per this many hours is kept beyond `snapshot_dense_h`
    /// (default 24).
    #[serde(default = "default_snapshot_sparse_every_h")]
    pub snapshot_sparse_every_h: f64,
    /// The downsampled trend is kept this long, days (default 90).
    #[serde(default = "default_retention_days")]
    pub trend_days: f64,
    /// Snapshots are kept this long, days (default 90).
    #[serde(default = "default_retention_days")]
    pub snapshot_days: f64,
    /// Largest size of the file's live pages, MiB (default 9500, about 10 GB); the oldest
    /// data goes first beyond it.
    #[serde(default = "default_history_max_mb")]
    pub max_mb: u64,
    /// Points of each snapshot spectrum, peak-held (default 1024).
    #[serde(default = "default_snapshot_points")]
    pub snapshot_points: usize,
    /// Samples of each snapshot waveform, the newest of the window (default 4096).
    #[serde(default = "default_waveform_samples")]
    pub waveform_samples: usize,
    /// Retention (folding, age, size) runs this often, s (default 60).
    #[serde(default = "default_retention_every_s")]
    pub retention_every_s: f64,
}

fn default_true() -> bool {
    true
}
fn default_history_database() -> PathBuf {
    PathBuf::from("history.sqlite")
}
fn default_snapshot_every_min() -> f64 {
    10.0
}
fn default_full_resolution_h() -> f64 {
    2.0
}
fn default_aggregate_s() -> f64 {
    60.0
}
fn default_coarse_after_days() -> f64 {
    2.0
}
fn default_coarse_aggregate_s() -> f64 {
    1800.0
}
fn default_snapshot_dense_h() -> f64 {
    24.0
}
fn default_snapshot_sparse_every_h() -> f64 {
    24.0
}
fn default_retention_days() -> f64 {
    90.0
}
fn default_history_max_mb() -> u64 {
    // 10 GB (decimal), the budget of 1000 channels over 90 days.
    9_500
}
fn default_snapshot_points() -> usize {
    1024
}
fn default_waveform_samples() -> usize {
    4096
}
fn default_retention_every_s() -> f64 {
    60.0
}

impl Default for HistoryConfig {
    fn default() -> Self {
        HistoryConfig {
            enabled: true,
            database: default_history_database(),
            snapshot_every_min: default_snapshot_every_min(),
            full_resolution_h: default_full_resolution_h(),
            aggregate_s: default_aggregate_s(),
            coarse_after_days: default_coarse_after_days(),
            coarse_aggregate_s: default_coarse_aggregate_s(),
            snapshot_dense_h: default_snapshot_dense_h(),
            snapshot_sparse_every_h: default_snapshot_sparse_every_h(),
            trend_days: default_retention_days(),
            snapshot_days: default_retention_days(),
            max_mb: default_history_max_mb(),
            snapshot_points: default_snapshot_points(),
            waveform_samples: default_waveform_samples(),
            retention_every_s: default_retention_every_s(),
        }
    }
}

impl HistoryConfig {
    /// Every problem of the table, with key paths under `history.`.
    pub fn validate(&self) -> Vec<Problem> {
        let mut out = Problems::new();
        let mut bad = |k: &str, message: String| out.push(format!("history.{k}"), message);
        if self.database.as_os_str().is_empty() {
            bad("database", "must not be empty".into());
        }
        let finite = |v: f64| v.is_finite() && v >= 0.0;
        if !finite(self.snapshot_every_min) || self.snapshot_every_min > 100_000.0 {
            bad(
                "snapshot_every_min",
                format!(
                    "{}; must be 0 (only at transitions) or a positive number of minutes",
                    self.snapshot_every_min
                ),
            );
        }
        if !(finite(self.full_resolution_h) && self.full_resolution_h <= 24.0 * 3660.0) {
            bad(
                "full_resolution_h",
                format!(
                    "{}; must be a number of hours from 0",
                    self.full_resolution_h
                ),
            );
        }
        if !(self.aggregate_s.is_finite() && (1.0..=86_400.0).contains(&self.aggregate_s)) {
            bad(
                "aggregate_s",
                format!("{}; must be from 1 to 86400 s", self.aggregate_s),
            );
        }
        if !(self.coarse_aggregate_s.is_finite()
            && (self.aggregate_s..=86_400.0 * 7.0).contains(&self.coarse_aggregate_s))
        {
            bad(
                "coarse_aggregate_s",
                format!(
                    "{}; must be from aggregate_s ({} s) to 604800 s",
                    self.coarse_aggregate_s, self.aggregate_s
                ),
            );
        }
        if !(finite(self.coarse_after_days) && self.coarse_after_days <= 3660.0) {
            bad(
                "coarse_after_days",
                format!("{}; must be from 0 to 3660 days", self.coarse_after_days),
            );
        }
        if !(finite(self.snapshot_dense_h) && self.snapshot_dense_h <= 24.0 * 3660.0) {
            bad(
                "snapshot_dense_h",
                format!(
                    "{}; must be a number of hours from 0",
                    self.snapshot_dense_h
                ),
            );
        }
        if !(self.snapshot_sparse_every_h.is_finite()
            && (0.01..=24.0 * 366.0).contains(&self.snapshot_sparse_every_h))
        {
            bad(
                "snapshot_sparse_every_h",
                format!(
                    "{}; must be from 0.01 to 8784 h",
                    self.snapshot_sparse_every_h
                ),
            );
        }
        for (k, v) in [
            ("trend_days", self.trend_days),
            ("snapshot_days", self.snapshot_days),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 3660.0) {
                bad(k, format!("{v}; must be in (0, 3660] days"));
            }
        }
        if self.trend_days * 24.0 < self.full_resolution_h {
            bad(
                "trend_days",
                format!(
                    "{} days is shorter than full_resolution_h ({} h)",
                    self.trend_days, self.full_resolution_h
                ),
            );
        }
        if self.max_mb == 0 || self.max_mb > 16 * 1024 * 1024 {
            bad(
                "max_mb",
                format!("{}; must be from 1 to 16777216 MiB", self.max_mb),
            );
        }
        if !(16..=65_536).contains(&self.snapshot_points) {
            bad(
                "snapshot_points",
                format!("{}; must be from 16 to 65536", self.snapshot_points),
            );
        }
        if self.waveform_samples > 1 << 20 {
            bad(
                "waveform_samples",
                format!("{}; at most 1048576", self.waveform_samples),
            );
        }
        if !(self.retention_every_s.is_finite()
            && (0.1..=86_400.0).contains(&self.retention_every_s))
        {
            bad(
                "retention_every_s",
                format!("{}; must be from 0.1 to 86400 s", self.retention_every_s),
            );
        }
        out.into_vec()
    }
}

/// Alarms: rules, the database, the sinks and the API tokens.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlarmsConfig {
    /// The SQLite file, relative to `data_dir` unless absolute (default alarms.sqlite).
    #[serde(default = "default_database")]
    pub database: PathBuf,
    /// The rules (default: verdict, ISO 20816-3 group 2 rigid, sensor faults).
    #[serde(default)]
    pub rules: Vec<RawRuleSpec>,
    /// Webhook sinks.
    #[serde(default)]
    pub webhooks: Vec<WebhookConfig>,
    /// The Alertmanager sink.
    #[serde(default)]
    pub alertmanager: Option<AlertmanagerConfig>,
    /// Bearer tokens of the mutating endpoints.
    #[serde(default)]
    pub tokens: Vec<TokenConfig>,
    /// Transitions, and notifications no longer pending, older than this are deleted,
    /// days (default 400).
    #[serde(default = "default_retain_days")]
    pub retain_days: u64,
    /// At most this many transitions are kept, the newest (default 1000000).
    #[serde(default = "default_retain_rows")]
    pub retain_transitions: u64,
    /// At most this many delivered or dead notifications are kept, the newest (default
    /// 1000000); pending ones are never deleted.
    #[serde(default = "default_retain_rows")]
    pub retain_notifications: u64,
}

fn default_retain_days() -> u64 {
    400
}
fn default_retain_rows() -> u64 {
    1_000_000
}

/// Bounds of the durations, rates and sizes of a configuration: beyond them a value is a
/// typing error, and keeping to them keeps every sum with a timestamp far from overflow.
pub mod bounds {
    /// Longest per-attempt timeout of a sink, ms (10 min).
    pub const MAX_TIMEOUT_MS: u64 = 600_000;
    /// Longest a notification is retried, s (366 days).
    pub const MAX_AGE_S: u64 = 366 * 86_400;
    /// Longest Alertmanager re-send interval, s (1 day).
    pub const MAX_RESEND_S: u64 = 86_400;
    /// Most attempts of a refused notification.
    pub const MAX_REFUSALS: u32 = 100;
    /// Longest stale-stream delay, ms (1 day).
    pub const MAX_STALE_MS: u64 = 86_400_000;
    /// Highest sample rate, Hz (10 MHz, beyond any vibration acquisition).
    pub const MAX_SAMPLE_RATE_HZ: f64 = 1.0e7;
    /// Most samples per channel in one frame.
    pub const MAX_FRAME_SAMPLES: u32 = 1 << 20;
    /// Longest retention, days (100 years).
    pub const MAX_RETAIN_DAYS: u64 = 36_500;
    /// Most rows kept of transitions or of notifications.
    pub const MAX_RETAIN_ROWS: u64 = 1_000_000_000;
    /// Most kurtogram reuse.
    pub const MAX_KURTOGRAM_EVERY: u32 = 10_000;
}

fn default_database() -> PathBuf {
    PathBuf::from("alarms.sqlite")
}

impl Default for AlarmsConfig {
    fn default() -> Self {
        AlarmsConfig {
            database: default_database(),
            rules: Vec::new(),
            webhooks: Vec::new(),
            alertmanager: None,
            tokens: Vec::new(),
            retain_days: default_retain_days(),
            retain_transitions: default_retain_rows(),
            retain_notifications: default_retain_rows(),
        }
    }
}

impl AlarmsConfig {
    /// The rules in force as written: the configured ones, or the defaults.
    pub fn raw_rules(&self) -> Vec<RawRuleSpec> {
        if self.rules.is_empty() {
            RawRuleSpec::defaults()
        } else {
            self.rules.clone()
        }
    }

    /// The rules in force, typed.
    ///
    /// # Errors
    /// Every problem of every rule, each at its key path (`alarms.rules[2].indicator`),
    /// when any rule is invalid.
    pub fn rules(&self) -> Result<Vec<RuleSpec>, Problems> {
        let mut problems = Problems::new();
        let typed: Vec<RuleSpec> = self
            .raw_rules()
            .iter()
            .enumerate()
            .filter_map(|(i, r)| r.typed(&format!("alarms.rules[{i}]"), &mut problems))
            .collect();
        problems.into_result(typed)
    }
}

/// A webhook sink.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WebhookConfig {
    /// Name (a metric label).
    pub name: String,
    /// URL to POST to.
    pub url: String,
    /// Signing secret (`whsec_<base64>` or any string).
    #[serde(default)]
    pub secret: Option<String>,
    /// Environment variable holding the secret instead.
    #[serde(default)]
    pub secret_env: Option<String>,
    /// Per-attempt timeout, ms (default 5000).
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
    /// Retry for this long before a notification is a dead letter, s (default 86400).
    #[serde(default = "default_max_age_s")]
    pub max_age_s: u64,
    /// Attempts of a notification the receiver refuses (a 4xx other than 408, 410, 425
    /// and 429) before it is a dead letter (default 3).
    #[serde(default = "default_max_refusals")]
    pub max_refusals: u32,
}

/// The Alertmanager sink.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlertmanagerConfig {
    /// Base URL, e.g. http://127.0.0.1:9093.
    pub url: String,
    /// Re-send active alarms this often, s (default 30).
    #[serde(default = "default_resend_s")]
    pub resend_s: u64,
    /// Per-attempt timeout, ms (default 5000).
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
    /// Retry a transition for this long, s (default 86400).
    #[serde(default = "default_max_age_s")]
    pub max_age_s: u64,
    /// Attempts of a transition Alertmanager refuses (a 4xx) before it is a dead letter
    /// (default 3).
    #[serde(default = "default_max_refusals")]
    pub max_refusals: u32,
}

fn default_max_refusals() -> u32 {
    3
}

fn default_timeout_ms() -> u64 {
    5_000
}
fn default_max_age_s() -> u64 {
    86_400
}
fn default_resend_s() -> u64 {
    30
}

/// An API token.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TokenConfig {
    /// Who (stored with each acknowledgement).
    pub name: String,
    /// The token.
    #[serde(default)]
    pub token: Option<String>,
    /// Environment variable holding the token instead.
    #[serde(default)]
    pub token_env: Option<String>,
    /// What it may do: `ack`, `baseline`, `read` (once a token has `read`, every read but
    /// the probes needs a token with it).
    pub rights: Vec<String>,
}

pub(crate) fn default_data_dir() -> PathBuf {
    PathBuf::from("rotorwatch-data")
}

/// The HTTP server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HttpConfig {
    /// Address and port to listen on (default 127.0.0.1:8080: local only).
    #[serde(default = "default_bind")]
    pub bind: String,
    /// Connections served at once; more are closed at accept.
    #[serde(default = "default_max_connections")]
    pub max_connections: usize,
    /// Longest wait for a request's headers, and for the next request of an idle
    /// connection, milliseconds.
    #[serde(default = "default_header_read_timeout_ms")]
    pub header_read_timeout_ms: u64,
    /// Longest time to answer a request, milliseconds (503 `timeout` after it).
    #[serde(default = "default_request_timeout_ms")]
    pub request_timeout_ms: u64,
    /// Threads of the HTTP runtime (kept few, so that requests never crowd the analysis).
    #[serde(default = "default_http_threads")]
    pub threads: usize,
}

fn default_max_connections() -> usize {
    256
}

fn default_header_read_timeout_ms() -> u64 {
    5_000
}

fn default_request_timeout_ms() -> u64 {
    10_000
}

fn default_http_threads() -> usize {
    2
}

fn default_bind() -> String {
    "127.0.0.1:8080".into()
}

impl Default for HttpConfig {
    fn default() -> Self {
        HttpConfig {
            bind: default_bind(),
            max_connections: default_max_connections(),
            header_read_timeout_ms: default_header_read_timeout_ms(),
            request_timeout_ms: default_request_timeout_ms(),
            threads: default_http_threads(),
        }
    }
}

/// How windows are cut and analysed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalysisConfig {
    /// Analysis threads; 0 means one per core.
    #[serde(default)]
    pub threads: usize,
    /// Window length, samples (a power of two, default 65536).
    #[serde(default = "default_window")]
    pub window: usize,
    /// Samples between two windows of a channel (default window / 4).
    #[serde(default)]
    pub hop: Option<usize>,
    /// The kurtogram (demodulation band) is computed anew every this many windows of a
    /// channel, and reused in between (default 4).
    #[serde(default = "default_kurtogram_every")]
    pub kurtogram_every: u32,
    /// Relative slip tolerance of the defect lines (default 0.02).
    #[serde(default = "default_slip")]
    pub slip: f64,
    /// Harmonics tested per defect family (default 3).
    #[serde(default = "default_harmonics")]
    pub harmonics: u32,
    /// Family-wise false-alarm probability of a line test (default 0.001).
    #[serde(default = "default_false_alarm")]
    pub false_alarm: f64,
    /// A fixed demodulation band `[lo, hi]`, Hz, instead of the kurtogram's.
    #[serde(default)]
    pub band_hz: Option<[f64; 2]>,
}

fn default_window() -> usize {
    65_536
}
fn default_kurtogram_every() -> u32 {
    4
}
fn default_slip() -> f64 {
    0.02
}
fn default_harmonics() -> u32 {
    3
}
fn default_false_alarm() -> f64 {
    0.001
}

impl Default for AnalysisConfig {
    fn default() -> Self {
        AnalysisConfig {
            threads: 0,
            window: default_window(),
            hop: None,
            kurtogram_every: default_kurtogram_every(),
            slip: default_slip(),
            harmonics: default_harmonics(),
            false_alarm: default_false_alarm(),
            band_hz: None,
        }
    }
}

impl AnalysisConfig {
    /// The hop in samples.
    pub fn hop(&self) -> usize {
        self.hop.unwrap_or(self.window / 4).max(1)
    }
}

/// One shared-memory stream (one iceoryx2 service, one publisher at a time).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StreamConfig {
    /// Stream name: the service is `rotorwatch/<name>`.
    pub name: String,
    /// Channels in every frame.
    pub channels: u32,
    /// Sample rate every frame must carry, Hz (default: the first good frame's, and no
    /// change after it).
    #[serde(default)]
    pub sample_rate_hz: Option<f64>,
    /// Largest samples per channel in one frame (default 65536).
    #[serde(default = "default_max_frame")]
    pub max_frame_samples: u32,
    /// A stream with no good frame for this long is stale, ms (default 2000); a burst
    /// stream is stale when no frame came for two burst periods and this.
    #[serde(default = "default_stale_ms")]
    pub stale_after_ms: u64,
    /// `continuous` (default: windows cut from a ring every hop) or `burst` (each burst
    /// of the sensor analysed whole, as one block; see the frame ABI's burst flags).
    #[serde(default)]
    pub mode: StreamMode,
    /// A burst stream's period, s: how often a burst comes (required with `mode = "burst"`).
    #[serde(default)]
    pub burst_period_s: Option<f64>,
    /// Largest burst kept whole, samples per channel (default 262144); a longer burst is
    /// analysed over its newest this many samples.
    #[serde(default = "default_max_burst")]
    pub max_burst_samples: u32,
}

/// How a stream's samples come.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StreamMode {
    /// Without a break; windows are cut from the ring every hop.
    #[default]
    Continuous,
    /// In bursts every `burst_period_s`; each burst is one block.
    Burst,
}

pub(crate) fn default_max_burst() -> u32 {
    262_144
}

impl StreamConfig {
    /// The time without frames after which the stream is stale, ms.
    pub fn stale_after_ms(&self) -> u64 {
        match (self.mode, self.burst_period_s) {
            (StreamMode::Burst, Some(p)) if p.is_finite() && p > 0.0 => self
                .stale_after_ms
                .saturating_add((2000.0 * p).min(1e15) as u64),
            _ => self.stale_after_ms,
        }
    }
}

fn default_max_frame() -> u32 {
    65_536
}
pub(crate) fn default_stale_ms() -> u64 {
    2_000
}

/// The unit a channel is published in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Unit {
    /// Metres per second squared.
    #[serde(rename = "m/s^2", alias = "m/s2")]
    MetresPerSecondSquared,
    /// Standard gravity, 9.80665 m/s².
    #[serde(rename = "g")]
    G,
}

impl Unit {
    /// The factor from this unit to m/s².
    pub fn to_mps2(self) -> f64 {
        match self {
            Unit::MetresPerSecondSquared => 1.0,
            Unit::G => 9.80665,
        }
    }
}

/// Where a channel's shaft speed comes from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "source", rename_all = "snake_case", deny_unknown_fields)]
pub enum SpeedSource {
    /// A constant speed.
    Fixed {
        /// Shaft speed, r/min.
        rpm: f64,
    },
    /// The tachometer value the publisher puts in each frame header; `fallback_rpm` while
    /// no frame carries one.
    Tachometer {
        /// Speed to use while the header has none, r/min.
        #[serde(default)]
        fallback_rpm: Option<f64>,
    },
    /// Estimated from the spectrum of each window: the shaft-harmonic comb that fits best
    /// within `tolerance` (relative) of `nominal_rpm`.
    Estimate {
        /// Nominal speed, r/min.
        nominal_rpm: f64,
        /// Relative search range around it (default 0.05).
        #[serde(default = "default_speed_tolerance")]
        tolerance: f64,
    },
}

fn default_speed_tolerance() -> f64 {
    0.05
}

/// One sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelConfig {
    /// Channel id: in URLs and metric labels (letters, digits, '_', '-', '.').
    pub id: String,
    /// The stream that carries it.
    pub stream: String,
    /// Its index among the stream's channels, from 0.
    pub index: u32,
    /// The machine it is mounted on (a metric label).
    #[serde(default)]
    pub machine: String,
    /// The bearing it watches: a name of the catalogue (`config/bearings.toml`).
    pub bearing: String,
    /// The published unit.
    #[serde(default = "default_unit")]
    pub unit: Unit,
    /// An extra factor applied after the unit (a sensitivity correction), default 1.
    #[serde(default = "default_scale")]
    pub scale: f64,
    /// The shaft speed.
    pub speed: SpeedSource,
    /// A fixed demodulation band for this channel, Hz.
    #[serde(default)]
    pub band_hz: Option<[f64; 2]>,
    /// The site of its machine, for grouping in the viewer (optional).
    #[serde(default)]
    pub site: String,
    /// The measurement point on the machine, such as "NDE bearing" (optional).
    #[serde(default)]
    pub point: String,
    /// The sensor's direction at that point: "horizontal", "vertical", "axial" (optional).
    #[serde(default)]
    pub direction: String,
}

fn default_unit() -> Unit {
    Unit::MetresPerSecondSquared
}
fn default_scale() -> f64 {
    1.0
}

impl ChannelConfig {
    /// The factor from published samples to m/s².
    pub fn scale_to_mps2(&self) -> f64 {
        self.unit.to_mps2() * self.scale
    }
}

pub use crate::problems::{Problem, Problems};

/// Why a configuration cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Not TOML of this schema (a syntax error, an unknown key, a wrong type).
    #[error("{0}")]
    Parse(String),
    /// Well-formed, but with problems; every one is listed.
    #[error("{} problem(s):\n  {}", .0.len(), .0.iter().map(|p| p.to_string()).collect::<Vec<_>>().join("\n  "))]
    Invalid(Vec<Problem>),
}

/// Largest window accepted (2^20 samples, 41 s at 25.6 kHz).
pub const MAX_WINDOW: usize = 1 << 20;
/// Smallest window accepted.
pub const MIN_WINDOW: usize = 4096;

/// The same rule as the stream names of the transport: letters, digits, '_', '-', '.'.
fn bad_name_char(s: &str) -> Option<char> {
    s.chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')))
}

impl ServeConfig {
    /// Parses and validates `text`.
    ///
    /// # Errors
    /// [`ConfigError::Parse`] with the TOML error (line, column, key) or
    /// [`ConfigError::Invalid`] with every problem found.
    pub fn from_toml(text: &str, catalogue: &Catalogue) -> Result<ServeConfig, ConfigError> {
        let cfg: ServeConfig =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        let problems = cfg.validate(catalogue);
        if problems.is_empty() {
            Ok(cfg)
        } else {
            Err(ConfigError::Invalid(problems))
        }
    }

    /// The stream named `name`.
    pub fn stream(&self, name: &str) -> Option<&StreamConfig> {
        self.streams.iter().find(|s| s.name == name)
    }

    /// Every problem of the configuration, in key order.
    pub fn validate(&self, catalogue: &Catalogue) -> Vec<Problem> {
        let mut out = Problems::new();
        let mut bad = |path: String, message: String| out.push(path, message);
        if self.data_dir.as_os_str().is_empty() {
            bad("data_dir".into(), "must not be empty".into());
        }
        if self.http.bind.parse::<std::net::SocketAddr>().is_err() {
            bad(
                "http.bind".into(),
                format!(
                    "{:?} is not an address:port such as 127.0.0.1:8080",
                    self.http.bind
                ),
            );
        }
        let h = &self.http;
        if !(1..=65_536).contains(&h.max_connections) {
            bad(
                "http.max_connections".into(),
                format!("{}; use 1 to 65536", h.max_connections),
            );
        }
        for (key, v) in [
            ("http.header_read_timeout_ms", h.header_read_timeout_ms),
            ("http.request_timeout_ms", h.request_timeout_ms),
        ] {
            if !(100..=3_600_000).contains(&v) {
                bad(key.into(), format!("{v}; use 100 ms to one hour (3600000)"));
            }
        }
        if !(1..=16).contains(&h.threads) {
            bad("http.threads".into(), format!("{}; use 1 to 16", h.threads));
        }
        let a = &self.analysis;
        if a.threads > 256 {
            bad(
                "analysis.threads".into(),
                format!("{} threads; at most 256 (0 = one per core)", a.threads),
            );
        }
        if !a.window.is_power_of_two() || !(MIN_WINDOW..=MAX_WINDOW).contains(&a.window) {
            bad(
                "analysis.window".into(),
                format!(
                    "{} samples; must be a power of two from {MIN_WINDOW} to {MAX_WINDOW}",
                    a.window
                ),
            );
        }
        if let Some(h) = a.hop
            && (h == 0 || h > a.window)
        {
            bad(
                "analysis.hop".into(),
                format!("{h} samples; must be from 1 to the window ({})", a.window),
            );
        }
        if !(1..=bounds::MAX_KURTOGRAM_EVERY).contains(&a.kurtogram_every) {
            bad(
                "analysis.kurtogram_every".into(),
                format!(
                    "{}; must be 1 to {}",
                    a.kurtogram_every,
                    bounds::MAX_KURTOGRAM_EVERY
                ),
            );
        }
        if !(a.slip > 0.0 && a.slip <= 0.2) {
            bad(
                "analysis.slip".into(),
                format!("{}; must be in (0, 0.2]", a.slip),
            );
        }
        if !(1..=10).contains(&a.harmonics) {
            bad(
                "analysis.harmonics".into(),
                format!("{}; must be 1 to 10", a.harmonics),
            );
        }
        if !(a.false_alarm > 0.0 && a.false_alarm < 0.5) {
            bad(
                "analysis.false_alarm".into(),
                format!("{}; must be a probability in (0, 0.5)", a.false_alarm),
            );
        }
        if let Some(b) = a.band_hz {
            check_band(&mut bad, "analysis.band_hz", b);
        }
        if self.streams.is_empty() {
            bad(
                "streams".into(),
                "no stream: add at least one [[streams]] table".into(),
            );
        }
        for (i, s) in self.streams.iter().enumerate() {
            let p = |k: &str| format!("streams[{i}].{k}");
            if s.name.is_empty() || s.name.len() > 200 {
                bad(p("name"), "must be 1 to 200 characters".into());
            } else if let Some(c) = bad_name_char(&s.name) {
                bad(
                    p("name"),
                    format!(
                        "{:?} has {c:?}; use letters, digits, '_', '-' or '.'",
                        s.name
                    ),
                );
            }
            if self.streams[..i].iter().any(|o| o.name == s.name) {
                bad(
                    p("name"),
                    format!("{:?} is used by an earlier stream", s.name),
                );
            }
            if !(1..=4096).contains(&s.channels) {
                bad(p("channels"), format!("{}; must be 1 to 4096", s.channels));
            }
            if let Some(r) = s.sample_rate_hz
                && !(r.is_finite() && r > 0.0 && r <= bounds::MAX_SAMPLE_RATE_HZ)
            {
                bad(
                    p("sample_rate_hz"),
                    format!(
                        "{r}; must be a positive rate in Hz, at most {:e}",
                        bounds::MAX_SAMPLE_RATE_HZ
                    ),
                );
            }
            if !(1..=bounds::MAX_FRAME_SAMPLES).contains(&s.max_frame_samples) {
                bad(
                    p("max_frame_samples"),
                    format!(
                        "{}; must be 1 to {}",
                        s.max_frame_samples,
                        bounds::MAX_FRAME_SAMPLES
                    ),
                );
            }
            in_range(
                &mut bad,
                p("stale_after_ms"),
                s.stale_after_ms,
                1,
                bounds::MAX_STALE_MS,
                "ms",
            );
            match (s.mode, s.burst_period_s) {
                (StreamMode::Burst, None) => bad(
                    p("burst_period_s"),
                    "a burst stream needs its period, s (how often a burst comes)".into(),
                ),
                (_, Some(v)) if !(v.is_finite() && v > 0.0 && v <= 86_400.0 * 31.0) => bad(
                    p("burst_period_s"),
                    format!("{v}; must be a positive number of seconds, at most 31 days"),
                ),
                (StreamMode::Continuous, Some(_)) => bad(
                    p("burst_period_s"),
                    "only a burst stream (mode = \"burst\") has a period".into(),
                ),
                _ => {}
            }
            if !(64..=1 << 24).contains(&s.max_burst_samples) {
                bad(
                    p("max_burst_samples"),
                    format!("{}; must be from 64 to 16777216", s.max_burst_samples),
                );
            }
            if !self.channels.iter().any(|c| c.stream == s.name) {
                bad(p("name"), format!("no channel reads stream {:?}", s.name));
            }
        }
        if self.channels.is_empty() {
            bad(
                "channels".into(),
                "no channel: add at least one [[channels]] table".into(),
            );
        }
        for (i, c) in self.channels.iter().enumerate() {
            let p = |k: &str| format!("channels[{i}].{k}");
            if c.id.is_empty() || c.id.len() > 100 {
                bad(p("id"), "must be 1 to 100 characters".into());
            } else if let Some(ch) = bad_name_char(&c.id) {
                bad(
                    p("id"),
                    format!(
                        "{:?} has {ch:?}; use letters, digits, '_', '-' or '.'",
                        c.id
                    ),
                );
            }
            if self.channels[..i].iter().any(|o| o.id == c.id) {
                bad(p("id"), format!("{:?} is used by an earlier channel", c.id));
            }
            match self.stream(&c.stream) {
                None if self.streams.is_empty() => bad(
                    p("stream"),
                    format!("no stream {:?}; none is configured", c.stream),
                ),
                None => bad(
                    p("stream"),
                    format!(
                        "no stream {:?}; streams are: {}",
                        c.stream,
                        self.streams
                            .iter()
                            .map(|s| s.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ),
                Some(s) => {
                    if c.index >= s.channels {
                        bad(
                            p("index"),
                            format!(
                                "{}; stream {:?} has channels 0 to {}",
                                c.index,
                                s.name,
                                s.channels.saturating_sub(1)
                            ),
                        );
                    }
                    if let Some(o) = self.channels[..i]
                        .iter()
                        .find(|o| o.stream == c.stream && o.index == c.index)
                    {
                        bad(
                            p("index"),
                            format!(
                                "channel {} of {:?} is already {:?}",
                                c.index, c.stream, o.id
                            ),
                        );
                    }
                }
            }
            if catalogue.get(&c.bearing).is_none() {
                bad(
                    p("bearing"),
                    format!(
                        "{:?} is not in the catalogue; known: {}",
                        c.bearing,
                        catalogue.names().join(", ")
                    ),
                );
            }
            if !(c.scale.is_finite() && c.scale != 0.0) {
                bad(
                    p("scale"),
                    format!("{}; must be a finite, non-zero factor", c.scale),
                );
            }
            let rpm_ok = |v: f64| v.is_finite() && v > 0.0 && v <= 1.0e6;
            match c.speed {
                SpeedSource::Fixed { rpm } if !rpm_ok(rpm) => {
                    bad(
                        p("speed.rpm"),
                        format!("{rpm}; must be a positive speed in r/min"),
                    );
                }
                SpeedSource::Tachometer {
                    fallback_rpm: Some(v),
                } if !rpm_ok(v) => {
                    bad(
                        p("speed.fallback_rpm"),
                        format!("{v}; must be a positive speed in r/min"),
                    );
                }
                SpeedSource::Estimate {
                    nominal_rpm,
                    tolerance,
                } => {
                    if !rpm_ok(nominal_rpm) {
                        bad(
                            p("speed.nominal_rpm"),
                            format!("{nominal_rpm}; must be a positive speed in r/min"),
                        );
                    }
                    if !(tolerance > 0.0 && tolerance <= 0.3) {
                        bad(
                            p("speed.tolerance"),
                            format!("{tolerance}; must be in (0, 0.3]"),
                        );
                    }
                }
                _ => {}
            }
            if let Some(b) = c.band_hz {
                check_band(&mut bad, &p("band_hz"), b);
            }
        }
        for problem in self.signatures.validate("signatures.").into_vec() {
            bad(problem.path, problem.message);
        }
        for problem in self.history.validate() {
            bad(problem.path, problem.message);
        }
        let al = &self.alarms;
        if al.database.as_os_str().is_empty() {
            bad("alarms.database".into(), "must not be empty".into());
        }
        for (i, r) in al.rules.iter().enumerate() {
            for problem in r.validate(&format!("alarms.rules[{i}]")).into_vec() {
                bad(problem.path, problem.message);
            }
            if al.rules[..i].iter().any(|o| o.name == r.name) {
                bad(
                    format!("alarms.rules[{i}].name"),
                    format!("{:?} is used by an earlier rule", r.name),
                );
            }
            for (k, ch) in r.channels.iter().enumerate() {
                if !self.channels.iter().any(|c| &c.id == ch) {
                    bad(
                        format!("alarms.rules[{i}].channels[{k}]"),
                        format!("no channel {ch:?}"),
                    );
                }
            }
        }
        let url_ok = |u: &str| u.starts_with("http://") || u.starts_with("https://");
        for (i, w) in al.webhooks.iter().enumerate() {
            let p = |k: &str| format!("alarms.webhooks[{i}].{k}");
            if w.name.is_empty() || bad_name_char(&w.name).is_some() || w.name == "alertmanager" {
                bad(
                    p("name"),
                    format!(
                        "{:?}; use letters, digits, '_', '-' or '.' (not \"alertmanager\")",
                        w.name
                    ),
                );
            }
            if al.webhooks[..i].iter().any(|o| o.name == w.name) {
                bad(
                    p("name"),
                    format!("{:?} is used by an earlier webhook", w.name),
                );
            }
            if !url_ok(&w.url) {
                bad(
                    p("url"),
                    format!("{:?}; must be an http:// or https:// URL", w.url),
                );
            }
            if w.secret.is_none() == w.secret_env.is_none() {
                bad(
                    p("secret"),
                    "give exactly one of secret and secret_env".into(),
                );
            }
            in_range(
                &mut bad,
                p("timeout_ms"),
                w.timeout_ms,
                1,
                bounds::MAX_TIMEOUT_MS,
                "ms",
            );
            in_range(
                &mut bad,
                p("max_age_s"),
                w.max_age_s,
                1,
                bounds::MAX_AGE_S,
                "s",
            );
            in_range(
                &mut bad,
                p("max_refusals"),
                u64::from(w.max_refusals),
                1,
                u64::from(bounds::MAX_REFUSALS),
                "attempts",
            );
        }
        if let Some(am) = &al.alertmanager {
            if !url_ok(&am.url) {
                bad(
                    "alarms.alertmanager.url".into(),
                    format!("{:?}; must be an http:// or https:// URL", am.url),
                );
            }
            let p = |k: &str| format!("alarms.alertmanager.{k}");
            in_range(
                &mut bad,
                p("resend_s"),
                am.resend_s,
                1,
                bounds::MAX_RESEND_S,
                "s",
            );
            in_range(
                &mut bad,
                p("timeout_ms"),
                am.timeout_ms,
                1,
                bounds::MAX_TIMEOUT_MS,
                "ms",
            );
            in_range(
                &mut bad,
                p("max_age_s"),
                am.max_age_s,
                1,
                bounds::MAX_AGE_S,
                "s",
            );
            in_range(
                &mut bad,
                p("max_refusals"),
                u64::from(am.max_refusals),
                1,
                u64::from(bounds::MAX_REFUSALS),
                "attempts",
            );
        }
        in_range(
            &mut bad,
            "alarms.retain_days".into(),
            al.retain_days,
            1,
            bounds::MAX_RETAIN_DAYS,
            "days",
        );
        in_range(
            &mut bad,
            "alarms.retain_transitions".into(),
            al.retain_transitions,
            1,
            bounds::MAX_RETAIN_ROWS,
            "rows",
        );
        in_range(
            &mut bad,
            "alarms.retain_notifications".into(),
            al.retain_notifications,
            1,
            bounds::MAX_RETAIN_ROWS,
            "rows",
        );
        for (i, t) in al.tokens.iter().enumerate() {
            let p = |k: &str| format!("alarms.tokens[{i}].{k}");
            if t.name.is_empty() {
                bad(p("name"), "must not be empty".into());
            }
            if t.token.is_none() == t.token_env.is_none() {
                bad(p("token"), "give exactly one of token and token_env".into());
            }
            if let Some(tok) = &t.token
                && tok.chars().count() < MIN_TOKEN_LEN
            {
                bad(
                    p("token"),
                    format!("shorter than {MIN_TOKEN_LEN} characters: too easy to guess"),
                );
            }
            for r in &t.rights {
                if !matches!(r.as_str(), "ack" | "baseline" | "read") {
                    bad(p("rights"), format!("{r:?}; use ack, baseline or read"));
                }
            }
        }
        out.into_vec()
    }
}

/// An API token ready to use: (who, token, rights).
pub type ResolvedToken = (String, String, Vec<String>);

/// The shortest token accepted, from any source.
pub const MIN_TOKEN_LEN: usize = 16;

/// The environment variable of a token with every right.
pub const API_TOKEN_ENV: &str = "ROTORWATCH_API_TOKEN";

impl ServeConfig {
    /// The API tokens with those named by environment variables read through `env`
    /// (and [`API_TOKEN_ENV`]'s), each held to [`MIN_TOKEN_LEN`]. With `require_set`, a
    /// variable that is not set is a problem too (the daemon needs it; a check run in
    /// another environment may not see it).
    ///
    /// # Errors
    /// Every token that is missing or too short, with its key path.
    pub fn resolve_tokens(
        &self,
        env: &dyn Fn(&str) -> Option<String>,
        require_set: bool,
    ) -> Result<Vec<ResolvedToken>, Vec<Problem>> {
        let mut out = Vec::new();
        let mut problems = Vec::new();
        let short = |path: String, source: &str| Problem {
            path,
            message: format!(
                "{source} is shorter than {MIN_TOKEN_LEN} characters: too easy to guess"
            ),
        };
        for (i, t) in self.alarms.tokens.iter().enumerate() {
            let token = match (&t.token, &t.token_env) {
                (Some(v), _) => v.clone(),
                (None, Some(var)) => match env(var) {
                    Some(v) => v,
                    None => {
                        if require_set {
                            problems.push(Problem {
                                path: format!("alarms.tokens[{i}].token_env"),
                                message: format!("the environment variable {var} is not set"),
                            });
                        }
                        continue;
                    }
                },
                (None, None) => continue,
            };
            if token.chars().count() < MIN_TOKEN_LEN {
                let source = match &t.token_env {
                    Some(var) if t.token.is_none() => format!("the token in {var}"),
                    _ => "the token".into(),
                };
                problems.push(short(format!("alarms.tokens[{i}].token"), &source));
                continue;
            }
            out.push((t.name.clone(), token, t.rights.clone()));
        }
        if let Some(t) = env(API_TOKEN_ENV).filter(|t| !t.is_empty()) {
            if t.chars().count() < MIN_TOKEN_LEN {
                problems.push(short(
                    API_TOKEN_ENV.into(),
                    &format!("the token in {API_TOKEN_ENV}"),
                ));
            } else {
                out.push((
                    API_TOKEN_ENV.into(),
                    t,
                    vec!["ack".into(), "baseline".into()],
                ));
            }
        }
        if problems.is_empty() {
            Ok(out)
        } else {
            Err(problems)
        }
    }
}

fn in_range(
    bad: &mut impl FnMut(String, String),
    path: String,
    v: u64,
    lo: u64,
    hi: u64,
    unit: &str,
) {
    if !(lo..=hi).contains(&v) {
        bad(path, format!("{v} {unit}; must be {lo} to {hi} {unit}"));
    }
}

fn check_band(bad: &mut impl FnMut(String, String), path: &str, b: [f64; 2]) {
    if !(b[0].is_finite() && b[1].is_finite() && b[0] >= 0.0 && b[1] > b[0]) {
        bad(
            path.into(),
            format!(
                "[{}, {}]; must be [lo, hi] in Hz with 0 <= lo < hi",
                b[0], b[1]
            ),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
data_dir = "/var/lib/rotorwatch"
[http]
bind = "0.0.0.0:9000"
[analysis]
window = 32768
hop = 8192
[[streams]]
name = "rig1"
channels = 2
sample_rate_hz = 12000
[[channels]]
id = "rig1-de"
stream = "rig1"
index = 0
machine = "pump-1"
bearing = "cwru-6205"
unit = "g"
speed = { source = "fixed", rpm = 1797 }
[[channels]]
id = "rig1-fe"
stream = "rig1"
index = 1
bearing = "cwru-6203"
speed = { source = "estimate", nominal_rpm = 1800 }
"#;

    #[test]
    fn a_good_file_parses_with_its_defaults() {
        let c = ServeConfig::from_toml(GOOD, &Catalogue::builtin()).unwrap();
        assert_eq!(c.analysis.hop(), 8192);
        assert_eq!(c.analysis.kurtogram_every, 4);
        assert_eq!(c.channels[0].scale_to_mps2(), 9.80665);
        assert_eq!(c.channels[1].unit, Unit::MetresPerSecondSquared);
        assert_eq!(
            c.channels[1].speed,
            SpeedSource::Estimate {
                nominal_rpm: 1800.0,
                tolerance: 0.05
            }
        );
        assert_eq!(c.streams[0].stale_after_ms, 2000);
    }

    #[test]
    fn every_problem_is_reported_with_its_path() {
        let text = GOOD
            .replace("window = 32768", "window = 30000")
            .replace("bind = \"0.0.0.0:9000\"", "bind = \"localhost\"")
            .replace("bearing = \"cwru-6203\"", "bearing = \"6203\"")
            .replace("index = 1", "index = 0")
            .replace("rpm = 1797", "rpm = -5");
        let Err(ConfigError::Invalid(p)) = ServeConfig::from_toml(&text, &Catalogue::builtin())
        else {
            panic!("accepted");
        };
        let paths: Vec<&str> = p.iter().map(|p| p.path.as_str()).collect();
        assert_eq!(
            paths,
            [
                "http.bind",
                "analysis.window",
                "channels[0].speed.rpm",
                "channels[1].index",
                "channels[1].bearing"
            ],
            "{p:?}"
        );
        assert!(p[4].message.contains("cwru-6205"), "lists the known names");
    }

    #[test]
    fn unknown_keys_and_wrong_types_are_parse_errors_that_name_the_key() {
        let e = ServeConfig::from_toml(
            &GOOD.replace("hop = 8192", "hopp = 8192"),
            &Catalogue::builtin(),
        )
        .unwrap_err();
        assert!(matches!(e, ConfigError::Parse(_)));
        assert!(e.to_string().contains("hopp"), "{e}");
        let e = ServeConfig::from_toml(
            &GOOD.replace("channels = 2", "channels = \"two\""),
            &Catalogue::builtin(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("channels"), "{e}");
        let e = ServeConfig::from_toml(
            &GOOD.replace("source = \"fixed\"", "source = \"guess\""),
            &Catalogue::builtin(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("guess"), "{e}");
    }

    #[test]
    fn streams_without_channels_and_channels_without_streams_are_named() {
        let text = GOOD.replace(
            "stream = \"rig1\"\nindex = 1",
            "stream = \"rig2\"\nindex = 1",
        );
        let Err(ConfigError::Invalid(p)) = ServeConfig::from_toml(&text, &Catalogue::builtin())
        else {
            panic!("accepted");
        };
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!(p[0].path, "channels[1].stream");
        let Err(ConfigError::Invalid(p)) =
            ServeConfig::from_toml("[http]\nbind = \"127.0.0.1:1\"\n", &Catalogue::builtin())
        else {
            panic!("accepted");
        };
        assert_eq!(p.len(), 2);
    }
}
