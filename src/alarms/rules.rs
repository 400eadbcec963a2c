//! Alarm rules and their state machine (pure): what level a window's report asks for, and
//! how the alarm's level follows — hysteresis on the value, on-delay and off-delay counted
//! in windows, optional latching until acknowledged.
//!
//! Levels: ok < alert < danger, and sensor fault (no data, flat line, clipping, bad
//! frames), which outranks the others: a reading from a broken sensor says nothing about
//! the machine.
//!
//! A rule's raw level for one window is computed with hysteresis: once at alert, the value
//! must fall below `alert · (1 − hysteresis)` to read lower. The alarm then moves up to a
//! level only after `on_delay` consecutive windows at or above it, and down only after
//! `off_delay` consecutive windows below its current level (and, when latched, only once
//! acknowledged). A window whose raw level equals the current one resets both counts.
//!
//! A rule is read in two steps: serde reads it as written ([`RawRuleSpec`], names as
//! strings), and [`RawRuleSpec::typed`] checks every value, records each problem at its
//! key path, and gives a [`RuleSpec`] whose indicators, supports, classes and strengths
//! are values of their types. Everything past the configuration sees typed rules only.

use crate::diagnosis::verdict::{FaultClass, Strength};
use crate::problems::Problems;
use serde::{Deserialize, Serialize};

/// Alarm levels, in order of severity.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, Default,
)]
#[serde(rename_all = "snake_case")]
pub enum Level {
    /// Nothing to act on.
    #[default]
    Ok,
    /// Plan an inspection.
    Alert,
    /// Act now.
    Danger,
    /// The sensor or its stream is faulty; the machine's state is unknown.
    SensorFault,
}

impl Level {
    /// The metric value: 0, 1, 2, 3.
    pub fn value(self) -> i64 {
        self as i64
    }

    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            Level::Ok => "ok",
            Level::Alert => "alert",
            Level::Danger => "danger",
            Level::SensorFault => "sensor_fault",
        }
    }

    /// The `severity` label of an alert at this level, in the vocabulary of the
    /// Prometheus rules (`deploy/prometheus/rules`): alert is `warning` (plan an
    /// inspection), danger is `critical` (act now), and a sensor fault is `warning` (the
    /// machine is not watched, as with a stale stream, but nothing is known to be wrong
    /// with it). The daemon's own level travels beside it as the label `level`.
    pub fn severity(self) -> &'static str {
        match self {
            Level::Ok => "none",
            Level::Alert | Level::SensorFault => "warning",
            Level::Danger => "critical",
        }
    }

    /// Parses a name.
    pub fn parse(s: &str) -> Option<Level> {
        [Level::Ok, Level::Alert, Level::Danger, Level::SensorFault]
            .into_iter()
            .find(|l| l.name() == s)
    }
}

/// Timing of a rule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Consecutive windows at or above a level before the alarm rises to it.
    pub on_delay: u32,
    /// Consecutive windows below the level before the alarm falls.
    pub off_delay: u32,
    /// Stay at the reached level until acknowledged (then fall as usual).
    pub latch: bool,
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            on_delay: 3,
            off_delay: 5,
            latch: false,
        }
    }
}

/// Limits on a value that rises with trouble.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Alert at or above this.
    pub alert: f64,
    /// Danger at or above this.
    pub danger: f64,
    /// Relative dead band below a limit before the level falls (0.1 = 10 %).
    pub hysteresis: f64,
}

impl Limits {
    /// The raw level of `value` for an alarm now at `current` (hysteresis applied).
    pub fn level(&self, value: f64, current: Level) -> Level {
        if !value.is_finite() {
            return Level::Ok;
        }
        let keep = 1.0 - self.hysteresis.clamp(0.0, 0.99);
        if value >= self.danger || (current >= Level::Danger && value >= self.danger * keep) {
            Level::Danger
        } else if value >= self.alert || (current >= Level::Alert && value >= self.alert * keep) {
            Level::Alert
        } else {
            Level::Ok
        }
    }
}

/// ISO 20816-3 (formerly ISO 10816-3) zone boundaries of the velocity RMS, mm/s, for
/// machines above 15 kW measured on the bearing housings: `[A/B, B/C, C/D]`. Group 1:
/// large machines (300 kW to 50 MW); group 2: medium machines (15 to 300 kW). Zone C
/// (above B/C) is "not suitable for long-term operation" — alert; zone D (above C/D)
/// "may cause damage" — danger.
pub fn iso20816_zones(group: u8, flexible: bool) -> Option<[f64; 3]> {
    match (group, flexible) {
        (1, false) => Some([2.3, 4.5, 7.1]),
        (1, true) => Some([3.5, 7.1, 11.0]),
        (2, false) => Some([1.4, 2.8, 4.5]),
        (2, true) => Some([2.3, 4.5, 7.1]),
        _ => None,
    }
}

/// A baseline learned over the first `windows` windows: mean and variance by Welford's
/// method; limits at mean + k·σ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Baseline {
    /// Windows learned.
    pub n: u32,
    /// Running mean.
    pub mean: f64,
    /// Sum of squared deviations.
    pub m2: f64,
}

impl Baseline {
    /// Adds one value.
    pub fn learn(&mut self, x: f64) {
        if !x.is_finite() {
            return;
        }
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / f64::from(self.n);
        self.m2 += d * (x - self.mean);
    }

    /// Standard deviation (0 before two values).
    pub fn sigma(&self) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            (self.m2 / f64::from(self.n - 1)).sqrt()
        }
    }

    /// The limits at mean + k·σ, with σ never below `floor` (relative to the mean), so
    /// that a perfectly steady baseline does not alarm on the last digit.
    pub fn limits(&self, k_alert: f64, k_danger: f64, hysteresis: f64) -> Limits {
        let sigma = self
            .sigma()
            .max(0.05 * self.mean.abs())
            .max(f64::MIN_POSITIVE);
        Limits {
            alert: self.mean + k_alert * sigma,
            danger: self.mean + k_danger * sigma,
            hysteresis,
        }
    }
}

/// The state of one alarm (one rule on one channel).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct AlarmState {
    /// Current level.
    pub level: Level,
    /// Consecutive windows with a raw level above `level`.
    pub up_count: u32,
    /// The lowest raw level among them.
    pub up_min: Level,
    /// Consecutive windows with a raw level below `level`.
    pub down_count: u32,
    /// The highest raw level among them.
    pub down_max: Level,
    /// Acknowledged since it last rose.
    pub acked: bool,
}

/// A change of level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Transition {
    /// Level before.
    pub from: Level,
    /// Level after.
    pub to: Level,
}

impl AlarmState {
    /// An alarm restored at `level` (after a restart).
    pub fn at(level: Level, acked: bool) -> AlarmState {
        AlarmState {
            level,
            acked,
            ..AlarmState::default()
        }
    }

    /// Feeds one window's raw level; returns the transition it causes, if any.
    pub fn step(&mut self, raw: Level, t: &Timing) -> Option<Transition> {
        let from = self.level;
        if raw > self.level {
            self.down_count = 0;
            self.up_min = if self.up_count == 0 {
                raw
            } else {
                self.up_min.min(raw)
            };
            self.up_count += 1;
            if self.up_count >= t.on_delay.max(1) {
                self.level = self.up_min;
                self.up_count = 0;
                self.acked = false;
            }
        } else if raw < self.level {
            self.up_count = 0;
            self.down_max = if self.down_count == 0 {
                raw
            } else {
                self.down_max.max(raw)
            };
            self.down_count += 1;
            let may_fall = !t.latch || self.acked;
            if self.down_count >= t.off_delay.max(1) && may_fall {
                self.level = self.down_max;
                self.down_count = 0;
            }
        } else {
            self.up_count = 0;
            self.down_count = 0;
        }
        if self.level == Level::Ok {
            self.acked = false;
        }
        (self.level != from).then_some(Transition {
            from,
            to: self.level,
        })
    }

    /// Acknowledges the alarm: a latched alarm may fall from now on.
    pub fn acknowledge(&mut self) {
        if self.level != Level::Ok {
            self.acked = true;
        }
    }
}

/// What one window (or one tick of a silent stream) shows, for the rules: plain values,
/// so that this module needs nothing from the daemon.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Observation {
    /// Velocity RMS over 10–1000 Hz, mm/s.
    pub velocity_rms_mm_s: f64,
    /// RMS acceleration, m/s².
    pub rms_mps2: f64,
    /// Peak acceleration, m/s².
    pub peak_mps2: f64,
    /// Crest factor.
    pub crest_factor: f64,
    /// Kurtosis.
    pub kurtosis: f64,
    /// SNR of each family's fundamental, dB: ftf, bsf, 2xbsf, bpfo, bpfi.
    pub line_snr_db: [f64; 5],
    /// The verdict's class.
    pub verdict_class: FaultClass,
    /// Its strength: 0 none, 1 weak, 2 clear, 3 strong.
    pub verdict_strength: u8,
    /// The signature match's best class, when a match was made.
    pub match_class: Option<FaultClass>,
    /// Its similarity in [0, 1] (0 without a match).
    pub match_similarity: f64,
    /// The window had no signal (flat line, dead sensor).
    pub no_signal: bool,
    /// Samples at the ADC's ceiling.
    pub clipped_samples: usize,
    /// Malformed frames of the stream since the previous observation.
    pub bad_frames: u64,
    /// The stream is stale (no window behind this observation).
    pub stale: bool,
    /// The window's time, ms since the epoch (the recording's clock in a replay); 0
    /// when unknown. Persistence windows and slopes run on it, never on a window count,
    /// since records need not be evenly spaced.
    pub time_ms: i64,
    /// Samples in the window (sets the sampling spread of its kurtosis).
    pub samples: usize,
    /// Spectral kurtosis of the envelope of the chosen demodulation band (0 for
    /// Gaussian noise; it grows with repetitive impacts in that band).
    pub band_kurtosis: f64,
    /// The verdict's evidence score, −log10 of the probability that the defect lines
    /// are noise (0 when no line is significant).
    pub evidence: f64,
}

/// Family order of [`Observation::line_snr_db`].
pub const FAMILIES: [&str; 5] = ["ftf", "bsf", "2xbsf", "bpfo", "bpfi"];

/// An indicator a limit or baseline rule watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Indicator {
    /// Velocity RMS, mm/s.
    VelocityRms,
    /// RMS acceleration, m/s².
    Rms,
    /// Peak acceleration, m/s².
    Peak,
    /// Crest factor.
    Crest,
    /// Kurtosis.
    Kurtosis,
    /// SNR of a family's fundamental, dB (index into [`FAMILIES`]).
    LineSnr(usize),
    /// Spectral kurtosis of the chosen band's envelope.
    BandKurtosis,
    /// The verdict's evidence score, decades of probability.
    Evidence,
}

impl Indicator {
    /// Names accepted in a config.
    pub const NAMES: &'static str = "velocity_rms_mm_s, rms_mps2, peak_mps2, crest_factor, kurtosis, band_kurtosis, evidence, line_snr_db:<ftf|bsf|2xbsf|bpfo|bpfi>";

    /// Parses a config name.
    pub fn parse(s: &str) -> Option<Indicator> {
        Some(match s {
            "velocity_rms_mm_s" => Indicator::VelocityRms,
            "rms_mps2" => Indicator::Rms,
            "peak_mps2" => Indicator::Peak,
            "crest_factor" => Indicator::Crest,
            "kurtosis" => Indicator::Kurtosis,
            "band_kurtosis" => Indicator::BandKurtosis,
            "evidence" => Indicator::Evidence,
            _ => Indicator::LineSnr(
                FAMILIES
                    .iter()
                    .position(|f| Some(*f) == s.strip_prefix("line_snr_db:"))?,
            ),
        })
    }

    /// The name it is parsed from ([`Indicator::parse`]).
    pub fn name(self) -> String {
        match self {
            Indicator::VelocityRms => "velocity_rms_mm_s".into(),
            Indicator::Rms => "rms_mps2".into(),
            Indicator::Peak => "peak_mps2".into(),
            Indicator::Crest => "crest_factor".into(),
            Indicator::Kurtosis => "kurtosis".into(),
            Indicator::BandKurtosis => "band_kurtosis".into(),
            Indicator::Evidence => "evidence".into(),
            Indicator::LineSnr(i) => format!("line_snr_db:{}", FAMILIES[i.min(FAMILIES.len() - 1)]),
        }
    }

    /// Its value in `o`.
    pub fn of(self, o: &Observation) -> f64 {
        match self {
            Indicator::VelocityRms => o.velocity_rms_mm_s,
            Indicator::Rms => o.rms_mps2,
            Indicator::Peak => o.peak_mps2,
            Indicator::Crest => o.crest_factor,
            Indicator::Kurtosis => o.kurtosis,
            Indicator::LineSnr(i) => o.line_snr_db[i],
            Indicator::BandKurtosis => o.band_kurtosis,
            Indicator::Evidence => o.evidence,
        }
    }

    /// The smallest spread a healthy baseline of this indicator is credited with, in the
    /// indicator's unit, whatever its robust spread: a baseline of a few records can be
    /// steadier than the quantity is, and a spread of zero would alarm on the last digit.
    ///
    /// - Levels (RMS, peak, velocity): 5 % of the median, about the repeatability of a
    ///   mounted accelerometer's sensitivity over temperature.
    /// - Kurtosis of `n` samples: √(24/n), its sampling standard deviation for Gaussian
    ///   samples (Kendall and Stuart, *The Advanced Theory of Statistics*, vol. 1).
    /// - Crest factor: 5 % of the median, as a level.
    /// - Spectral kurtosis of a band's envelope: 0.1, several times the sampling spread
    ///   2/√M of the estimate over the M samples of a band of a block (Antoni 2006, MSSP
    ///   20:282), since the band changes between windows.
    /// - Evidence: one decade of probability.
    /// - Line SNR: 1 dB.
    pub fn spread_floor(self, median: f64, samples: usize) -> f64 {
        let level = 0.05 * median.abs();
        match self {
            Indicator::VelocityRms | Indicator::Rms | Indicator::Peak | Indicator::Crest => level,
            Indicator::Kurtosis => (24.0 / samples.max(1) as f64).sqrt(),
            Indicator::BandKurtosis => 0.1,
            Indicator::Evidence => 1.0,
            Indicator::LineSnr(_) => 1.0,
        }
        .max(f64::MIN_POSITIVE)
    }
}

/// What a rule watches, as the configuration writes it: names are strings here, and
/// [`RawRuleSpec::typed`] checks them and turns them into [`RuleKind`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum RawRuleKind {
    /// Static limits on an indicator.
    Limit {
        /// See [`Indicator::NAMES`].
        indicator: String,
        /// Alert limit.
        alert: f64,
        /// Danger limit.
        danger: f64,
    },
    /// The ISO 20816-3 velocity zones: alert in zone C, danger in zone D.
    Iso20816 {
        /// Machine group, 1 (large) or 2 (medium).
        group: u8,
        /// `rigid` or `flexible` support.
        support: String,
    },
    /// mean + k·σ of an indicator, learned over the first `windows` windows (and again
    /// after a reset).
    Baseline {
        /// See [`Indicator::NAMES`].
        indicator: String,
        /// Windows to learn from (default 20).
        #[serde(default = "default_baseline_windows")]
        windows: u32,
        /// k of the alert limit (default 3).
        #[serde(default = "default_k_alert")]
        k_alert: f64,
        /// k of the danger limit (default 6).
        #[serde(default = "default_k_danger")]
        k_danger: f64,
    },
    /// The evidence-based verdict: a defect class at `alert_at` strength or more raises an
    /// alert, at `danger_at` a danger.
    Verdict {
        /// Classes that alarm (default every bearing defect).
        #[serde(default = "default_classes")]
        classes: Vec<String>,
        /// weak, clear or strong (default clear).
        #[serde(default = "default_alert_at")]
        alert_at: String,
        /// weak, clear or strong (default strong).
        #[serde(default = "default_danger_at")]
        danger_at: String,
        /// When set, the verdict must be confirmed by the signature match: the match's
        /// best class is the verdict's class with at least this similarity, else the rule
        /// reads ok. Without a match (no library, a speed outside its grid) the verdict
        /// alone decides, and the alarm's message says so.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        min_similarity: Option<f64>,
    },
    /// Sensor faults: stale stream, flat line, clipping, malformed frames.
    Sensor,
    /// Early warning of a degradation against a robust baseline of several indicators;
    /// see [`EarlyWarning`] for the reasoning behind the defaults.
    Early {
        /// Indicators watched (default rms_mps2, kurtosis, band_kurtosis, evidence).
        #[serde(default = "default_early_indicators")]
        indicators: Vec<String>,
        /// Records the baseline is learnt from (default 30).
        #[serde(default = "default_early_baseline")]
        baseline: u32,
        /// Robust z at which a record exceeds (default 5.5).
        #[serde(default = "default_z_alert")]
        z_alert: f64,
        /// Ratio of the level indicator (the first of `indicators` that is a level) to
        /// its baseline median at which a record reads danger (default 2, +6 dB).
        #[serde(default = "default_danger_ratio")]
        danger_ratio: f64,
        /// Records of the last `n` that must exceed (default 3).
        #[serde(default = "default_m")]
        m: u32,
        /// The persistence window, records (default 5).
        #[serde(default = "default_n")]
        n: u32,
        /// An exceedance older than this no longer counts, seconds (default 3600).
        #[serde(default = "default_max_age_s")]
        max_age_s: f64,
    },
    /// A rising trend of an indicator: the least-squares slope of its logarithm against
    /// the records' own times over the last `window_s`; see [`TrendState`].
    Trend {
        /// The indicator (default rms_mps2); it must be positive.
        #[serde(default = "default_trend_indicator")]
        indicator: String,
        /// The fit's time span, seconds (default 3600).
        #[serde(default = "default_trend_window_s")]
        window_s: f64,
        /// Relative rise across the window that alerts (default 0.25).
        #[serde(default = "default_trend_rise")]
        rise: f64,
        /// Relative rise across the window that reads danger (default 1.0, a doubling).
        #[serde(default = "default_trend_danger_rise")]
        danger_rise: f64,
        /// Least t statistic of the slope (default 4).
        #[serde(default = "default_trend_t")]
        t_min: f64,
        /// Least records in the window (default 6).
        #[serde(default = "default_trend_records")]
        min_records: u32,
    },
}

/// How a machine stands on its foundation, which sets its ISO 20816-3 zones.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Support {
    /// The machine's lowest natural frequency lies above its main excitation.
    Rigid,
    /// Below it.
    Flexible,
}

impl Support {
    /// The configuration's name: `rigid` or `flexible`.
    pub fn name(self) -> &'static str {
        match self {
            Support::Rigid => "rigid",
            Support::Flexible => "flexible",
        }
    }

    /// The support of that name.
    pub fn parse(s: &str) -> Option<Support> {
        [Support::Rigid, Support::Flexible]
            .into_iter()
            .find(|k| k.name() == s)
    }
}

/// The parameters of an early-warning rule ([`RuleKind::Early`], [`EarlyWarning`]).
#[derive(Debug, Clone, PartialEq)]
pub struct EarlyParams {
    /// Indicators watched; the first level among them decides danger.
    pub indicators: Vec<Indicator>,
    /// Records the baseline is learnt from.
    pub baseline: u32,
    /// Robust z at which a record exceeds.
    pub z_alert: f64,
    /// Level ratio to the baseline median at which a record reads danger.
    pub danger_ratio: f64,
    /// Records of the last `n` that must exceed.
    pub m: u32,
    /// The persistence window, records.
    pub n: u32,
    /// Age beyond which an exceedance no longer counts, seconds.
    pub max_age_s: f64,
}

/// The parameters of a trend rule ([`RuleKind::Trend`], [`TrendState`]).
#[derive(Debug, Clone, PartialEq)]
pub struct TrendParams {
    /// The indicator fitted (positive values only).
    pub indicator: Indicator,
    /// The fit's time span, seconds.
    pub window_s: f64,
    /// Relative rise across the window that alerts.
    pub rise: f64,
    /// Relative rise across the window that reads danger.
    pub danger_rise: f64,
    /// Least t statistic of the slope.
    pub t_min: f64,
    /// Least records in the window.
    pub min_records: u32,
}

/// What a rule watches, checked: every name is a value of its type.
#[derive(Debug, Clone, PartialEq)]
pub enum RuleKind {
    /// Static limits on an indicator.
    Limit {
        /// The indicator.
        indicator: Indicator,
        /// Alert limit, below `danger`.
        alert: f64,
        /// Danger limit.
        danger: f64,
    },
    /// The ISO 20816-3 velocity zones: alert in zone C, danger in zone D.
    Iso20816 {
        /// Machine group, 1 or 2.
        group: u8,
        /// The support.
        support: Support,
        /// Its zone boundaries A/B, B/C, C/D, mm/s ([`iso20816_zones`]).
        zones: [f64; 3],
    },
    /// mean + k·σ of an indicator, learned over the first `windows` windows.
    Baseline {
        /// The indicator.
        indicator: Indicator,
        /// Windows to learn from.
        windows: u32,
        /// k of the alert limit.
        k_alert: f64,
        /// k of the danger limit, above `k_alert`.
        k_danger: f64,
    },
    /// The evidence-based verdict.
    Verdict {
        /// Classes that alarm (among [`VERDICT_CLASSES`]).
        classes: Vec<FaultClass>,
        /// Least strength that alerts.
        alert_at: Strength,
        /// Least strength that reads danger, not below `alert_at`.
        danger_at: Strength,
        /// Least similarity of a confirming signature match, in [0, 1].
        min_similarity: Option<f64>,
    },
    /// Sensor faults.
    Sensor,
    /// Early warning against a robust baseline.
    Early(EarlyParams),
    /// A rising trend.
    Trend(TrendParams),
}

/// The classes a verdict rule may name: the bearing defects and the abnormal signal
/// that no defect family explains.
pub const VERDICT_CLASSES: [FaultClass; 5] = [
    FaultClass::OuterRace,
    FaultClass::InnerRace,
    FaultClass::Ball,
    FaultClass::Cage,
    FaultClass::Unclassified,
];

impl RuleKind {
    /// The `kind` name of the configuration it was typed from (`limit`, `iso20816`,
    /// `baseline`, `verdict`, `sensor`, `early`, `trend`); an alert's label, so that
    /// Alertmanager can tell a defect from a limit.
    pub fn name(&self) -> &'static str {
        match self {
            RuleKind::Limit { .. } => "limit",
            RuleKind::Iso20816 { .. } => "iso20816",
            RuleKind::Baseline { .. } => "baseline",
            RuleKind::Verdict { .. } => "verdict",
            RuleKind::Sensor => "sensor",
            RuleKind::Early(_) => "early",
            RuleKind::Trend(_) => "trend",
        }
    }
}

fn default_early_indicators() -> Vec<String> {
    ["rms_mps2", "kurtosis", "band_kurtosis", "evidence"]
        .map(String::from)
        .to_vec()
}
fn default_early_baseline() -> u32 {
    EarlyWarning::BASELINE
}
fn default_z_alert() -> f64 {
    EarlyWarning::Z_ALERT
}
fn default_danger_ratio() -> f64 {
    EarlyWarning::DANGER_RATIO
}
fn default_m() -> u32 {
    EarlyWarning::M
}
fn default_n() -> u32 {
    EarlyWarning::N
}
fn default_max_age_s() -> f64 {
    EarlyWarning::MAX_AGE_S
}
fn default_trend_indicator() -> String {
    "rms_mps2".into()
}
fn default_trend_window_s() -> f64 {
    TrendState::WINDOW_S
}
fn default_trend_rise() -> f64 {
    TrendState::RISE
}
fn default_trend_danger_rise() -> f64 {
    TrendState::DANGER_RISE
}
fn default_trend_t() -> f64 {
    TrendState::T_MIN
}
fn default_trend_records() -> u32 {
    TrendState::MIN_RECORDS
}
fn default_baseline_windows() -> u32 {
    20
}
fn default_k_alert() -> f64 {
    3.0
}
fn default_k_danger() -> f64 {
    6.0
}
fn default_classes() -> Vec<String> {
    ["outer_race", "inner_race", "ball", "cage"]
        .map(String::from)
        .to_vec()
}
fn default_alert_at() -> String {
    "clear".into()
}
fn default_danger_at() -> String {
    "strong".into()
}
fn default_hysteresis() -> f64 {
    0.1
}
fn default_on_delay() -> u32 {
    3
}
fn default_off_delay() -> u32 {
    5
}

/// One rule as the configuration writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawRuleSpec {
    /// Rule name: a metric label and part of the alarm's identity.
    pub name: String,
    /// What it watches.
    #[serde(flatten)]
    pub kind: RawRuleKind,
    /// Channel ids it applies to (empty: every channel).
    #[serde(default)]
    pub channels: Vec<String>,
    /// Relative dead band below a limit (default 0.1).
    #[serde(default = "default_hysteresis")]
    pub hysteresis: f64,
    /// Windows at or above a level before the alarm rises (default 3).
    #[serde(default = "default_on_delay")]
    pub on_delay: u32,
    /// Windows below before it falls (default 5).
    #[serde(default = "default_off_delay")]
    pub off_delay: u32,
    /// Stay until acknowledged (default false).
    #[serde(default)]
    pub latch: bool,
}

/// One rule, checked: what the engine, the metrics and the notifier work with.
#[derive(Debug, Clone, PartialEq)]
pub struct RuleSpec {
    /// Rule name (letters, digits, `_`, `-`, `.`).
    pub name: String,
    /// What it watches.
    pub kind: RuleKind,
    /// Channel ids it applies to (empty: every channel).
    pub channels: Vec<String>,
    /// Relative dead band below a limit, in [0, 0.9).
    pub hysteresis: f64,
    /// Windows at or above a level before the alarm rises, 1 to 1000.
    pub on_delay: u32,
    /// Windows below before it falls, 1 to 1000.
    pub off_delay: u32,
    /// Stay until acknowledged.
    pub latch: bool,
}

impl RawRuleSpec {
    /// The rules used when a config names none: the verdict (alert when clear, danger
    /// when strong), the ISO 20816-3 zones of a medium machine on rigid supports, sensor
    /// faults, the early warning against a robust baseline ([`EarlyWarning`]) and the
    /// RMS trend ([`TrendState`]).
    pub fn defaults() -> Vec<RawRuleSpec> {
        let base = |name: &str, kind: RawRuleKind, on: u32, off: u32| RawRuleSpec {
            name: name.into(),
            kind,
            channels: Vec::new(),
            hysteresis: 0.1,
            on_delay: on,
            off_delay: off,
            latch: false,
        };
        vec![
            base(
                "bearing-verdict",
                RawRuleKind::Verdict {
                    classes: default_classes(),
                    alert_at: default_alert_at(),
                    danger_at: default_danger_at(),
                    min_similarity: None,
                },
                3,
                5,
            ),
            base(
                "iso20816-velocity",
                RawRuleKind::Iso20816 {
                    group: 2,
                    support: "rigid".into(),
                },
                3,
                5,
            ),
            base("sensor", RawRuleKind::Sensor, 1, 2),
            // Persistence is the rule's own (m of n by the records' clock): it rises on
            // the record that completes it.
            base(
                "early-warning",
                RawRuleKind::Early {
                    indicators: default_early_indicators(),
                    baseline: EarlyWarning::BASELINE,
                    z_alert: EarlyWarning::Z_ALERT,
                    danger_ratio: EarlyWarning::DANGER_RATIO,
                    m: EarlyWarning::M,
                    n: EarlyWarning::N,
                    max_age_s: EarlyWarning::MAX_AGE_S,
                },
                1,
                EarlyWarning::N,
            ),
            base(
                "rms-trend",
                RawRuleKind::Trend {
                    indicator: default_trend_indicator(),
                    window_s: TrendState::WINDOW_S,
                    rise: TrendState::RISE,
                    danger_rise: TrendState::DANGER_RISE,
                    t_min: TrendState::T_MIN,
                    min_records: TrendState::MIN_RECORDS,
                },
                3,
                5,
            ),
        ]
    }

    /// The rule checked and typed. Every problem is recorded in `problems` with its key
    /// path under `prefix`, all of them, not just the first; the rule is returned only
    /// when it has none.
    pub fn typed(&self, prefix: &str, problems: &mut Problems) -> Option<RuleSpec> {
        let before = problems.len();
        let mut bad = |k: &str, m: String| problems.push(format!("{prefix}.{k}"), m);
        if self.name.is_empty()
            || self
                .name
                .chars()
                .any(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')))
        {
            bad(
                "name",
                format!("{:?}; use letters, digits, '_', '-' or '.'", self.name),
            );
        }
        if !(0.0..0.9).contains(&self.hysteresis) {
            bad(
                "hysteresis",
                format!("{}; must be in [0, 0.9)", self.hysteresis),
            );
        }
        if self.on_delay == 0 || self.on_delay > 1000 {
            bad(
                "on_delay",
                format!("{}; must be 1 to 1000 windows", self.on_delay),
            );
        }
        if self.off_delay == 0 || self.off_delay > 1000 {
            bad(
                "off_delay",
                format!("{}; must be 1 to 1000 windows", self.off_delay),
            );
        }
        fn indicator(
            key: &str,
            name: &str,
            bad: &mut dyn FnMut(&str, String),
        ) -> Option<Indicator> {
            let i = Indicator::parse(name);
            if i.is_none() {
                bad(key, format!("{name:?}; use one of {}", Indicator::NAMES));
            }
            i
        }
        let kind = match &self.kind {
            RawRuleKind::Limit {
                indicator: name,
                alert,
                danger,
            } => {
                let i = indicator("indicator", name, &mut bad);
                if !(alert.is_finite() && danger.is_finite() && alert < danger) {
                    bad(
                        "danger",
                        format!(
                            "alert {alert} and danger {danger}: need finite limits with alert < danger"
                        ),
                    );
                }
                i.map(|indicator| RuleKind::Limit {
                    indicator,
                    alert: *alert,
                    danger: *danger,
                })
            }
            RawRuleKind::Iso20816 { group, support } => {
                let typed = Support::parse(support).and_then(|s| {
                    iso20816_zones(*group, s == Support::Flexible).map(|zones| RuleKind::Iso20816 {
                        group: *group,
                        support: s,
                        zones,
                    })
                });
                if typed.is_none() {
                    bad(
                        "group",
                        format!(
                            "group {group}, support {support:?}: use group 1 or 2 and support rigid or flexible"
                        ),
                    );
                }
                typed
            }
            RawRuleKind::Baseline {
                indicator: name,
                windows,
                k_alert,
                k_danger,
            } => {
                let i = indicator("indicator", name, &mut bad);
                if *windows < 2 {
                    bad(
                        "windows",
                        format!("{windows}; a baseline needs at least 2 windows"),
                    );
                }
                if !(*k_alert > 0.0 && k_danger > k_alert && k_danger.is_finite()) {
                    bad(
                        "k_danger",
                        format!(
                            "k_alert {k_alert}, k_danger {k_danger}: need 0 < k_alert < k_danger"
                        ),
                    );
                }
                i.map(|indicator| RuleKind::Baseline {
                    indicator,
                    windows: *windows,
                    k_alert: *k_alert,
                    k_danger: *k_danger,
                })
            }
            RawRuleKind::Verdict {
                classes,
                alert_at,
                danger_at,
                min_similarity,
            } => {
                if let Some(m) = min_similarity
                    && !(m.is_finite() && (0.0..=1.0).contains(m))
                {
                    bad(
                        "min_similarity",
                        format!("{m}: a similarity lies in [0, 1]"),
                    );
                }
                let mut typed_classes = Vec::with_capacity(classes.len());
                for c in classes {
                    match VERDICT_CLASSES.into_iter().find(|v| v.id() == c) {
                        Some(v) => typed_classes.push(v),
                        None => {
                            bad(
                                "classes",
                                format!(
                                    "{c:?}; use outer_race, inner_race, ball, cage or unclassified"
                                ),
                            );
                        }
                    }
                }
                let strengths = match (
                    Strength::from_name(alert_at),
                    Strength::from_name(danger_at),
                ) {
                    (Some(a), Some(d)) if a <= d => Some((a, d)),
                    _ => {
                        bad(
                            "alert_at",
                            format!(
                                "alert_at {alert_at:?}, danger_at {danger_at:?}: use weak, clear or strong, alert_at not above danger_at"
                            ),
                        );
                        None
                    }
                };
                strengths.map(|(alert_at, danger_at)| RuleKind::Verdict {
                    classes: typed_classes,
                    alert_at,
                    danger_at,
                    min_similarity: *min_similarity,
                })
            }
            RawRuleKind::Early {
                indicators,
                baseline,
                z_alert,
                danger_ratio,
                m,
                n,
                max_age_s,
            } => {
                if indicators.is_empty() {
                    bad("indicators", "empty; name at least one indicator".into());
                }
                let mut typed_indicators = Vec::with_capacity(indicators.len());
                for i in indicators {
                    match Indicator::parse(i) {
                        Some(v) => typed_indicators.push(v),
                        None => {
                            bad(
                                "indicators",
                                format!("{i:?}; use any of {}", Indicator::NAMES),
                            );
                        }
                    }
                }
                if !(2..=10_000).contains(baseline) {
                    bad(
                        "baseline",
                        format!("{baseline}; learn from 2 to 10000 records"),
                    );
                }
                if !(z_alert.is_finite() && *z_alert > 0.0) {
                    bad("z_alert", format!("{z_alert}; must be positive"));
                }
                if !(danger_ratio.is_finite() && *danger_ratio > 1.0) {
                    bad("danger_ratio", format!("{danger_ratio}; must exceed 1"));
                }
                if *m == 0 || m > n || *n > 1000 {
                    bad("m", format!("m {m} of n {n}: need 1 <= m <= n <= 1000"));
                }
                if !(max_age_s.is_finite() && *max_age_s > 0.0) {
                    bad("max_age_s", format!("{max_age_s}; must be positive"));
                }
                Some(RuleKind::Early(EarlyParams {
                    indicators: typed_indicators,
                    baseline: *baseline,
                    z_alert: *z_alert,
                    danger_ratio: *danger_ratio,
                    m: *m,
                    n: *n,
                    max_age_s: *max_age_s,
                }))
            }
            RawRuleKind::Trend {
                indicator: name,
                window_s,
                rise,
                danger_rise,
                t_min,
                min_records,
            } => {
                let i = indicator("indicator", name, &mut bad);
                if !(window_s.is_finite() && *window_s > 0.0) {
                    bad("window_s", format!("{window_s}; must be positive"));
                }
                if !(rise.is_finite() && *rise > 0.0 && danger_rise > rise) {
                    bad(
                        "danger_rise",
                        format!(
                            "rise {rise}, danger_rise {danger_rise}: need 0 < rise < danger_rise"
                        ),
                    );
                }
                if !(t_min.is_finite() && *t_min >= 0.0) {
                    bad("t_min", format!("{t_min}; must be 0 or more"));
                }
                if *min_records < 3 {
                    bad(
                        "min_records",
                        format!("{min_records}; a fit needs 3 records or more"),
                    );
                }
                i.map(|indicator| {
                    RuleKind::Trend(TrendParams {
                        indicator,
                        window_s: *window_s,
                        rise: *rise,
                        danger_rise: *danger_rise,
                        t_min: *t_min,
                        min_records: *min_records,
                    })
                })
            }
            RawRuleKind::Sensor => Some(RuleKind::Sensor),
        };
        // Each arm records its problems and types what did parse: any problem at all, there
        // or in the timing above, leaves the rule untyped.
        if problems.len() > before {
            return None;
        }
        Some(RuleSpec {
            name: self.name.clone(),
            kind: kind?,
            channels: self.channels.clone(),
            hysteresis: self.hysteresis,
            on_delay: self.on_delay,
            off_delay: self.off_delay,
            latch: self.latch,
        })
    }

    /// Every problem of the rule, each with its key path under `prefix`.
    pub fn validate(&self, prefix: &str) -> Problems {
        let mut p = Problems::new();
        let _ = self.typed(prefix, &mut p);
        p
    }
}

impl RuleSpec {
    /// The timing.
    pub fn timing(&self) -> Timing {
        Timing {
            on_delay: self.on_delay,
            off_delay: self.off_delay,
            latch: self.latch,
        }
    }

    /// True when the rule watches `channel`.
    pub fn applies_to(&self, channel: &str) -> bool {
        self.channels.is_empty() || self.channels.iter().any(|c| c == channel)
    }
}

/// The median of `v` (NaN when empty); reorders `v`.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The factor that makes the median absolute deviation a consistent estimate of σ for
/// Gaussian data, 1/Φ⁻¹(3/4).
pub const MAD_TO_SIGMA: f64 = 1.4826;

/// Median and robust σ (the median absolute deviation times [`MAD_TO_SIGMA`]) of `v`.
pub fn robust_spread(v: &[f64]) -> (f64, f64) {
    let mut x: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    let med = median(&mut x);
    let mut dev: Vec<f64> = x.iter().map(|a| (a - med).abs()).collect();
    (med, MAD_TO_SIGMA * median(&mut dev))
}

/// The state of an early-warning rule ([`RuleKind::Early`]): a robust baseline of each
/// indicator learnt over the first records, and the last records' exceedances.
///
/// **What it does.** Over the first [`BASELINE`](Self::BASELINE) records it learns, per
/// indicator, the median and the robust σ (median absolute deviation × 1.4826, never
/// below [`Indicator::spread_floor`]). Afterwards a record *exceeds* when any indicator
/// stands at least `z_alert` robust σ above its median (one-sided: a degradation raises
/// RMS, kurtosis, envelope impulsiveness and line evidence; a fall is not a fault), and
/// reads *danger* when the level indicator has reached `danger_ratio` times its median.
/// The rule reads alert (danger) when at least `m` of the last `n` records exceeded
/// (read danger), counting only records younger than `max_age_s` by the records' own
/// clock: records may come every 10 s or every few minutes, and an old exceedance is no
/// evidence of a present one.
///
/// **Why these defaults** (from the statistics of the baseline, not from any run):
///
/// - *Median and MAD*, not mean and standard deviation: the first records of a machine
///   hold run-in transients and the odd impact; one outlier among 30 moves the mean by
///   3 % of its size and inflates the standard deviation without bound, while the median
///   and the MAD ignore up to half the sample (breakdown point 50 %).
/// - *30 records*: the robust σ from n records has a relative standard error of about
///   √(1.36/n) (the MAD is 37 % efficient against the standard deviation, whose relative
///   error is √(1/2n)), 21 % at n = 30; the median's error is 1.2533 σ/√n = 0.23 σ.
///   Thirty records are five minutes of a sensor that sends every 10 s, short enough to
///   be learnt on a machine known to be healthy.
/// - *z_alert = 5.5*: the per-record, per-indicator false-alarm probability should stay
///   below 10⁻³ (z ≥ 3.09 in true σ) even with an unlucky baseline, one whose median and
///   σ both err by 1.645 standard errors towards alarming (the 95 % one-sided case): the
///   limit then lies (1 − 1.645·0.21)·z − 1.645·0.23 = 0.65 z − 0.38 true σ above the true
///   median, and 0.65 z − 0.38 ≥ 3.09 gives z ≥ 5.3. With a well-learnt baseline
///   z = 5.5 is 5.5 σ, a probability of 2·10⁻⁸ under a Gaussian law.
/// - *3 of 5*: with four indicators, a record exceeds falsely with probability p ≤ 4·10⁻³
///   (their union, unlucky baseline). Three of five then happen with probability
///   C(5,3) p³ ≈ 6·10⁻⁷ per record, 6·10⁻³ over a run of 10⁴ records (28 h at one record
///   per 10 s): under one false alert in a hundred such runs, in 95 % of baselines. One
///   record alone (p ≈ 4·10⁻³) would alarm in almost every run; a real degradation
///   persists, an impact or a bump does not.
/// - *Danger at twice the baseline level (+6 dB)*: the statistics say a record is
///   unusual, not that the machine must stop. Bearing wear runs through stages (see
///   N. Sawalhi and R. B. Randall, MSSP 2008, and the usual four-stage account): impulsive
///   and envelope indicators first, the overall level last, when the damage has spread.
///   An overall level doubled is a change four times the 25 % that ISO 20816-1 calls
///   significant (its criterion II), and the late, broadband stage.
/// - *One hour*: within the hour three exceedances are evidence of one condition; an
///   hour is also far longer than the five records of a 10 s sensor.
///
/// Real indicators are not Gaussian nor independent from record to record (heavy tails
/// of the kurtosis, slow drifts of load and temperature), so these figures are design
/// bounds, not promises; the persistence and the one-sided test are what make them hold
/// in practice.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EarlyWarning {
    /// Values learnt so far, per indicator (emptied once the baseline is set).
    learnt: Vec<Vec<f64>>,
    /// Records learnt.
    pub learnt_records: u32,
    /// Per indicator, its learnt baseline.
    pub reference: Vec<RobustBaseline>,
    /// The last records.
    recent: std::collections::VecDeque<RecentRecord>,
}

/// The baseline of one indicator, learnt by an early-warning rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustBaseline {
    /// The median of the values learnt.
    pub median: f64,
    /// Their robust σ, at least the indicator's spread floor.
    pub sigma: f64,
}

/// One record as an early-warning rule remembers it for its persistence test.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RecentRecord {
    time_ms: i64,
    exceeded: bool,
    danger: bool,
}

impl EarlyWarning {
    /// Records the baseline is learnt from.
    pub const BASELINE: u32 = 30;
    /// Robust z at which a record exceeds.
    pub const Z_ALERT: f64 = 5.5;
    /// Level ratio to the baseline median at which a record reads danger.
    pub const DANGER_RATIO: f64 = 2.0;
    /// Records of the last [`N`](Self::N) that must exceed.
    pub const M: u32 = 3;
    /// The persistence window, records.
    pub const N: u32 = 5;
    /// The age beyond which an exceedance no longer counts, seconds.
    pub const MAX_AGE_S: f64 = 3600.0;

    /// True once the baseline is learnt.
    pub fn learnt(&self) -> bool {
        !self.reference.is_empty()
    }

    /// Feeds one record: the raw level and the largest robust z among the indicators
    /// (NaN while learning).
    pub fn observe(&mut self, params: &EarlyParams, o: &Observation) -> (Level, f64) {
        let EarlyParams {
            indicators,
            baseline,
            z_alert,
            danger_ratio,
            m,
            n,
            max_age_s,
        } = params;
        let (baseline, z_alert, danger_ratio, m, n, max_age_s) =
            (*baseline, *z_alert, *danger_ratio, *m, *n, *max_age_s);
        if !self.learnt() {
            if self.learnt.len() != indicators.len() {
                self.learnt = vec![Vec::new(); indicators.len()];
            }
            for (v, i) in self.learnt.iter_mut().zip(indicators) {
                let x = i.of(o);
                if x.is_finite() {
                    v.push(x);
                }
            }
            self.learnt_records += 1;
            if self.learnt_records >= baseline.max(2) {
                self.reference = self
                    .learnt
                    .iter()
                    .zip(indicators)
                    .map(|(v, i)| {
                        let (median, sigma) = robust_spread(v);
                        RobustBaseline {
                            median,
                            sigma: sigma.max(i.spread_floor(median, o.samples)),
                        }
                    })
                    .collect();
                self.learnt = Vec::new();
            }
            return (Level::Ok, f64::NAN);
        }
        let mut z_max = f64::NEG_INFINITY;
        let mut danger = false;
        let mut level_seen = false;
        for (i, &RobustBaseline { median: med, sigma }) in indicators.iter().zip(&self.reference) {
            let x = i.of(o);
            if !x.is_finite() || !med.is_finite() {
                continue;
            }
            z_max = z_max.max((x - med) / sigma);
            if !level_seen && matches!(i, Indicator::Rms | Indicator::VelocityRms | Indicator::Peak)
            {
                level_seen = true;
                danger = med > 0.0 && x >= danger_ratio * med;
            }
        }
        let exceeded = z_max >= z_alert;
        let n = n.max(1) as usize;
        self.recent.push_back(RecentRecord {
            time_ms: o.time_ms,
            exceeded,
            danger: danger && exceeded,
        });
        while self.recent.len() > n {
            self.recent.pop_front();
        }
        let oldest = o.time_ms - (max_age_s * 1e3) as i64;
        let live = self.recent.iter().filter(|r| r.time_ms >= oldest);
        let (mut alerts, mut dangers) = (0u32, 0u32);
        for r in live {
            alerts += u32::from(r.exceeded);
            dangers += u32::from(r.danger);
        }
        let level = if dangers >= m.max(1) {
            Level::Danger
        } else if alerts >= m.max(1) {
            Level::Alert
        } else {
            Level::Ok
        };
        (level, z_max)
    }
}

/// The state of a trend rule ([`RuleKind::Trend`]): the recent points.
///
/// **What it does.** It fits a straight line to the logarithm of the indicator against
/// the records' own times over the last `window_s` seconds (least squares), and reads
/// alert when the fitted rise across the window, e^(b·window) − 1, reaches `rise`, danger
/// when it reaches `danger_rise`, provided the slope is significant (t = b/SE(b) ≥
/// `t_min`), the window holds at least `min_records` records and they span at least
/// half of it (no extrapolation from a few minutes). A trend sees what a baseline cannot:
/// a level that climbs steadily from below the early baseline (after a run-in, say), and
/// it does not care at what level the machine runs.
///
/// **Why these defaults:**
/// - *25 % within an hour*: ISO 20816-1 (criterion II) calls a change of vibration
///   magnitude of 25 % significant, whatever the zone; danger at a doubling within the
///   hour (+6 dB), a pace that leaves hours, not days.
/// - *t ≥ 4*: under no trend and independent Gaussian scatter, the one-sided probability
///   of t ≥ 4 is 8·10⁻³ with the fewest points allowed (6, four degrees of freedom) and
///   3·10⁻⁵ with many; the 25 % magnitude comes on top, so scatter alone never alarms.
/// - *One hour, six records*: long enough that the scatter of single records (a few per
///   cent in RMS) averages out, short enough that a degradation over hours is seen
///   within one of them.
///
/// At most [`MAX_POINTS`](Self::MAX_POINTS) points are kept: a point closer than
/// `window_s / MAX_POINTS` to the last one kept is left out (a daemon that analyses a
/// window every half second would otherwise keep thousands per channel).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrendState {
    points: std::collections::VecDeque<TrendPoint>,
}

/// One point of a trend fit.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TrendPoint {
    /// The record's time, seconds.
    t_s: f64,
    /// The logarithm of the indicator's value.
    ln_value: f64,
}

impl TrendState {
    /// Fit span, seconds.
    pub const WINDOW_S: f64 = 3600.0;
    /// Relative rise across the window that alerts.
    pub const RISE: f64 = 0.25;
    /// Relative rise across the window that reads danger.
    pub const DANGER_RISE: f64 = 1.0;
    /// Least t statistic of the slope.
    pub const T_MIN: f64 = 4.0;
    /// Least records in the window.
    pub const MIN_RECORDS: u32 = 6;
    /// Most points kept.
    pub const MAX_POINTS: usize = 512;

    /// Feeds one record's value at `time_ms`: the raw level and the fitted rise across
    /// the window (NaN without a fit).
    pub fn observe(&mut self, time_ms: i64, value: f64, params: &TrendParams) -> (Level, f64) {
        let TrendParams {
            window_s,
            rise,
            danger_rise,
            t_min,
            min_records,
            ..
        } = *params;
        let t = time_ms as f64 / 1e3;
        if value.is_finite() && value > 0.0 {
            let spacing = window_s / Self::MAX_POINTS as f64;
            if self.points.back().is_none_or(|p| t - p.t_s >= spacing) {
                self.points.push_back(TrendPoint {
                    t_s: t,
                    ln_value: value.ln(),
                });
            }
        }
        while self.points.front().is_some_and(|p| p.t_s < t - window_s) {
            self.points.pop_front();
        }
        while self.points.len() > Self::MAX_POINTS {
            self.points.pop_front();
        }
        let n = self.points.len();
        let span = match (self.points.front(), self.points.back()) {
            (Some(a), Some(b)) => b.t_s - a.t_s,
            _ => 0.0,
        };
        if n < (min_records.max(3) as usize) || span < 0.5 * window_s {
            return (Level::Ok, f64::NAN);
        }
        let nf = n as f64;
        let t0 = self.points.back().map_or(0.0, |p| p.t_s);
        let (mt, my) = self.points.iter().fold((0.0, 0.0), |(a, b), p| {
            (a + (p.t_s - t0) / nf, b + p.ln_value / nf)
        });
        let (mut sxx, mut sxy) = (0.0, 0.0);
        for p in &self.points {
            let dt = p.t_s - t0 - mt;
            sxx += dt * dt;
            sxy += dt * (p.ln_value - my);
        }
        if sxx <= 0.0 {
            return (Level::Ok, f64::NAN);
        }
        let b = sxy / sxx;
        let ss: f64 = self
            .points
            .iter()
            .map(|p| {
                let r = p.ln_value - my - b * (p.t_s - t0 - mt);
                r * r
            })
            .sum();
        let se = (ss / (nf - 2.0) / sxx).sqrt();
        let tstat = if se > 0.0 { b / se } else { f64::INFINITY };
        let up = (b * window_s).exp() - 1.0;
        let level = if b <= 0.0 || tstat < t_min {
            Level::Ok
        } else if up >= danger_rise {
            Level::Danger
        } else if up >= rise {
            Level::Alert
        } else {
            Level::Ok
        };
        (level, up)
    }
}

/// A rule with what it has learned.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule {
    /// The spec.
    pub spec: RuleSpec,
    /// The learned baseline (baseline rules).
    pub baseline: Baseline,
    /// The robust baselines and recent exceedances (early-warning rules).
    pub early: EarlyWarning,
    /// The recent points (trend rules).
    pub trend: TrendState,
}

/// The limits a rule currently applies to its indicator, for drawing on a trend.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LimitLines {
    /// The indicator (see [`Indicator::NAMES`]).
    pub indicator: String,
    /// `limit`, `iso20816` or `baseline`.
    pub source: &'static str,
    /// Alert limit (absent while a baseline learns).
    pub alert: Option<f64>,
    /// Danger limit (absent while a baseline learns).
    pub danger: Option<f64>,
    /// ISO 20816-3 zone boundaries A/B, B/C, C/D, mm/s (ISO rules).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub zones: Option<[f64; 3]>,
    /// The learnt mean and standard deviation (baseline rules once learnt).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baseline: Option<[f64; 2]>,
    /// Windows learnt of those needed (baseline rules).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learnt: Option<[u32; 2]>,
}

impl Rule {
    /// A rule from a validated spec.
    pub fn new(spec: RuleSpec) -> Rule {
        Rule {
            spec,
            baseline: Baseline::default(),
            early: EarlyWarning::default(),
            trend: TrendState::default(),
        }
    }

    /// The limits this rule applies now; `None` for rules without a numeric limit
    /// (verdict, sensor).
    pub fn limit_lines(&self) -> Option<LimitLines> {
        let line = |indicator: Indicator, source, alert, danger| LimitLines {
            indicator: indicator.name(),
            source,
            alert,
            danger,
            zones: None,
            baseline: None,
            learnt: None,
        };
        match &self.spec.kind {
            RuleKind::Limit {
                indicator,
                alert,
                danger,
            } => Some(line(*indicator, "limit", Some(*alert), Some(*danger))),
            RuleKind::Iso20816 { zones, .. } => Some(LimitLines {
                zones: Some(*zones),
                ..line(
                    Indicator::VelocityRms,
                    "iso20816",
                    Some(zones[1]),
                    Some(zones[2]),
                )
            }),
            RuleKind::Baseline {
                indicator,
                windows,
                k_alert,
                k_danger,
            } => {
                let b = &self.baseline;
                let learnt = Some([b.n.min(*windows), *windows]);
                if b.n < *windows {
                    return Some(LimitLines {
                        learnt,
                        ..line(*indicator, "baseline", None, None)
                    });
                }
                let l = b.limits(*k_alert, *k_danger, self.spec.hysteresis);
                Some(LimitLines {
                    baseline: Some([b.mean, b.sigma()]),
                    learnt,
                    ..line(*indicator, "baseline", Some(l.alert), Some(l.danger))
                })
            }
            RuleKind::Verdict { .. }
            | RuleKind::Sensor
            | RuleKind::Early(_)
            | RuleKind::Trend(_) => None,
        }
    }

    /// The raw level `o` asks for, with the alarm now at `current`, and the value it
    /// read (NaN for rules without one). A baseline rule learns while it is young and
    /// reads ok meanwhile. Sensor faults come from the sensor rule only; other rules
    /// read ok on a window without signal or a stale stream (no evidence either way).
    pub fn raw_level(&mut self, o: &Observation, current: Level) -> (Level, f64) {
        if !matches!(self.spec.kind, RuleKind::Sensor) && (o.no_signal || o.stale) {
            return (current.min(Level::Danger), f64::NAN);
        }
        let h = self.spec.hysteresis;
        match &self.spec.kind {
            RuleKind::Limit {
                indicator,
                alert,
                danger,
            } => {
                let v = indicator.of(o);
                (
                    Limits {
                        alert: *alert,
                        danger: *danger,
                        hysteresis: h,
                    }
                    .level(v, current),
                    v,
                )
            }
            RuleKind::Iso20816 {
                zones: [_, bc, cd], ..
            } => {
                let v = o.velocity_rms_mm_s;
                (
                    Limits {
                        alert: *bc,
                        danger: *cd,
                        hysteresis: h,
                    }
                    .level(v, current),
                    v,
                )
            }
            RuleKind::Baseline {
                indicator,
                windows,
                k_alert,
                k_danger,
            } => {
                let v = indicator.of(o);
                if self.baseline.n < *windows {
                    self.baseline.learn(v);
                    return (Level::Ok, v);
                }
                (
                    self.baseline
                        .limits(*k_alert, *k_danger, h)
                        .level(v, current),
                    v,
                )
            }
            RuleKind::Verdict {
                classes,
                alert_at,
                danger_at,
                min_similarity,
            } => {
                let confirmed = match (min_similarity, o.match_class) {
                    (Some(min), Some(class)) => {
                        class == o.verdict_class && o.match_similarity >= *min
                    }
                    _ => true,
                };
                let hit = classes.contains(&o.verdict_class) && confirmed;
                // An unclassified abnormality carries no strength of its own: it reads as
                // a clear one.
                let s = if o.verdict_class == FaultClass::Unclassified {
                    Strength::Clear.rank()
                } else {
                    o.verdict_strength
                };
                let level = if !hit {
                    Level::Ok
                } else if s >= danger_at.rank() {
                    Level::Danger
                } else if s >= alert_at.rank() {
                    Level::Alert
                } else {
                    Level::Ok
                };
                (level, f64::from(s))
            }
            RuleKind::Early(params) => self.early.observe(params, o),
            RuleKind::Trend(params) => {
                self.trend
                    .observe(o.time_ms, params.indicator.of(o), params)
            }
            RuleKind::Sensor => {
                let fault = o.stale || o.no_signal || o.clipped_samples > 0 || o.bad_frames > 0;
                (if fault { Level::SensorFault } else { Level::Ok }, f64::NAN)
            }
        }
    }

    /// Why a sensor rule reads a fault (for the transition's message).
    pub fn sensor_reason(o: &Observation) -> String {
        let mut r = Vec::new();
        if o.stale {
            r.push("stream stale".to_string());
        }
        if o.no_signal {
            r.push("no signal (flat line)".to_string());
        }
        if o.clipped_samples > 0 {
            r.push(format!("{} clipped samples", o.clipped_samples));
        }
        if o.bad_frames > 0 {
            r.push(format!("{} malformed frames", o.bad_frames));
        }
        r.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const T: Timing = Timing {
        on_delay: 3,
        off_delay: 5,
        latch: false,
    };
    const L: Limits = Limits {
        alert: 10.0,
        danger: 20.0,
        hysteresis: 0.1,
    };

    fn run(values: &[f64], t: &Timing) -> (AlarmState, Vec<(usize, Transition)>) {
        let mut s = AlarmState::default();
        let mut out = Vec::new();
        for (i, &v) in values.iter().enumerate() {
            if let Some(tr) = s.step(L.level(v, s.level), t) {
                out.push((i, tr));
            }
        }
        (s, out)
    }

    #[test]
    fn it_rises_after_the_on_delay_and_falls_after_the_off_delay() {
        let mut v = vec![5.0; 3];
        v.extend([12.0; 3]);
        v.extend([5.0; 5]);
        let (_, tr) = run(&v, &T);
        assert_eq!(
            tr,
            vec![
                (
                    5,
                    Transition {
                        from: Level::Ok,
                        to: Level::Alert
                    }
                ),
                (
                    10,
                    Transition {
                        from: Level::Alert,
                        to: Level::Ok
                    }
                ),
            ]
        );
    }

    #[test]
    fn a_jump_to_danger_lands_on_the_lowest_level_held_through_the_delay() {
        let (s, tr) = run(&[25.0, 12.0, 25.0], &T);
        assert_eq!(s.level, Level::Alert);
        assert_eq!(tr.len(), 1);
        let (s, _) = run(&[25.0, 25.0, 25.0], &T);
        assert_eq!(s.level, Level::Danger);
    }

    #[test]
    fn a_latched_alarm_waits_for_its_acknowledgement() {
        let t = Timing { latch: true, ..T };
        let mut s = AlarmState::default();
        for _ in 0..3 {
            s.step(L.level(15.0, s.level), &t);
        }
        assert_eq!(s.level, Level::Alert);
        for _ in 0..20 {
            assert_eq!(s.step(L.level(1.0, s.level), &t), None);
        }
        s.acknowledge();
        let tr = (0..5).find_map(|_| s.step(L.level(1.0, s.level), &t));
        assert_eq!(
            tr,
            Some(Transition {
                from: Level::Alert,
                to: Level::Ok
            })
        );
        assert!(!s.acked, "acknowledgement is spent once the alarm clears");
    }

    #[test]
    fn a_verdict_rule_with_min_similarity_needs_the_match_to_agree() {
        let spec = |min| RuleSpec {
            kind: RuleKind::Verdict {
                classes: FaultClass::DEFECTS.to_vec(),
                alert_at: Strength::Clear,
                danger_at: Strength::Strong,
                min_similarity: min,
            },
            ..typed_defaults()[0].clone()
        };
        let seen = |class: Option<FaultClass>, sim: f64| Observation {
            verdict_class: FaultClass::Ball,
            verdict_strength: 3,
            match_class: class,
            match_similarity: sim,
            ..Observation::default()
        };
        let mut plain = Rule::new(spec(None));
        let mut confirmed = Rule::new(spec(Some(0.5)));
        // The verdict alone: danger whatever the match says.
        assert_eq!(
            plain
                .raw_level(&seen(Some(FaultClass::InnerRace), 0.9), Level::Ok)
                .0,
            Level::Danger
        );
        // Confirmation asked for: another best class, or too weak a fit, reads ok.
        assert_eq!(
            confirmed
                .raw_level(&seen(Some(FaultClass::InnerRace), 0.9), Level::Ok)
                .0,
            Level::Ok
        );
        assert_eq!(
            confirmed
                .raw_level(&seen(Some(FaultClass::Ball), 0.4), Level::Ok)
                .0,
            Level::Ok
        );
        assert_eq!(
            confirmed
                .raw_level(&seen(Some(FaultClass::Ball), 0.6), Level::Ok)
                .0,
            Level::Danger
        );
        // No match at all (no library): the verdict alone decides.
        assert_eq!(
            confirmed.raw_level(&seen(None, 0.0), Level::Ok).0,
            Level::Danger
        );
        let mut raw = RawRuleSpec::defaults()[0].clone();
        if let RawRuleKind::Verdict { min_similarity, .. } = &mut raw.kind {
            *min_similarity = Some(1.5);
        }
        let problems = raw.validate("alarms.rules[0]");
        assert_eq!(
            problems
                .0
                .iter()
                .map(|p| p.path.as_str())
                .collect::<Vec<_>>(),
            ["alarms.rules[0].min_similarity"]
        );
    }

    #[test]
    fn a_kind_name_is_its_configuration_tag_and_severities_are_warning_or_critical() {
        let mut kinds = vec![
            RawRuleKind::Limit {
                indicator: "kurtosis".into(),
                alert: 4.0,
                danger: 6.0,
            },
            RawRuleKind::Baseline {
                indicator: "kurtosis".into(),
                windows: 20,
                k_alert: 3.0,
                k_danger: 6.0,
            },
        ];
        kinds.extend(RawRuleSpec::defaults().into_iter().map(|r| r.kind));
        for k in kinds {
            let v = serde_json::to_value(&k).unwrap();
            let raw = RawRuleSpec {
                kind: k,
                ..RawRuleSpec::defaults()[0].clone()
            };
            let mut problems = Problems::new();
            let typed = raw.typed("r", &mut problems).expect("a valid rule");
            assert_eq!(v["kind"], typed.kind.name(), "{v}");
        }
        assert_eq!(Level::Alert.severity(), "warning");
        assert_eq!(Level::SensorFault.severity(), "warning");
        assert_eq!(Level::Danger.severity(), "critical");
    }

    /// The default rules, typed; each of them types without a problem.
    fn typed_defaults() -> Vec<RuleSpec> {
        let mut problems = Problems::new();
        let typed: Vec<RuleSpec> = RawRuleSpec::defaults()
            .iter()
            .filter_map(|r| r.typed("alarms.rules", &mut problems))
            .collect();
        assert!(problems.is_empty(), "{problems}");
        typed
    }

    fn raw(text: &str) -> RawRuleSpec {
        toml::from_str(text).expect("a rule")
    }

    #[test]
    fn typing_a_rule_gives_typed_values() {
        let mut p = Problems::new();
        let iso = raw("name = \"iso\"\nkind = \"iso20816\"\ngroup = 1\nsupport = \"flexible\"");
        let typed = iso.typed("alarms.rules[0]", &mut p).expect("valid");
        assert_eq!(
            typed.kind,
            RuleKind::Iso20816 {
                group: 1,
                support: Support::Flexible,
                zones: [3.5, 7.1, 11.0],
            }
        );
        let verdict = raw(
            "name = \"v\"\nkind = \"verdict\"\nclasses = [\"ball\", \"unclassified\"]\nalert_at = \"weak\"",
        );
        let typed = verdict.typed("alarms.rules[1]", &mut p).expect("valid");
        assert_eq!(
            typed.kind,
            RuleKind::Verdict {
                classes: vec![FaultClass::Ball, FaultClass::Unclassified],
                alert_at: Strength::Weak,
                danger_at: Strength::Strong,
                min_similarity: None,
            }
        );
        let early = raw(
            "name = \"e\"\nkind = \"early\"\nindicators = [\"line_snr_db:bpfo\", \"peak_mps2\"]",
        );
        let Some(RuleSpec {
            kind: RuleKind::Early(params),
            ..
        }) = early.typed("alarms.rules[2]", &mut p)
        else {
            panic!("an early rule");
        };
        assert_eq!(params.indicators, [Indicator::LineSnr(3), Indicator::Peak]);
        assert_eq!(params.baseline, EarlyWarning::BASELINE);
        assert!(p.is_empty(), "{p}");
    }

    #[test]
    fn every_problem_of_a_rule_is_listed_at_its_path_in_order() {
        let bad = raw(
            "name = \"bad name\"\nkind = \"limit\"\nindicator = \"rms\"\nalert = 5.0\ndanger = 2.0",
        );
        let mut p = Problems::new();
        assert!(bad.typed("alarms.rules[3]", &mut p).is_none());
        let paths: Vec<&str> = p.0.iter().map(|p| p.path.as_str()).collect();
        assert_eq!(
            paths,
            [
                "alarms.rules[3].name",
                "alarms.rules[3].indicator",
                "alarms.rules[3].danger"
            ]
        );
        assert!(p.0[1].message.contains("line_snr_db:<ftf"), "{}", p.0[1]);
        let strengths =
            raw("name = \"v\"\nkind = \"verdict\"\nalert_at = \"strong\"\ndanger_at = \"weak\"");
        let mut p = Problems::new();
        assert!(strengths.typed("r", &mut p).is_none());
        assert_eq!(p.0[0].path, "r.alert_at");
        let iso = raw("name = \"i\"\nkind = \"iso20816\"\ngroup = 3\nsupport = \"stiff\"");
        let mut p = Problems::new();
        assert!(iso.typed("r", &mut p).is_none());
        assert_eq!(p.len(), 1);
        assert_eq!(p.0[0].path, "r.group");
    }

    #[test]
    fn every_indicator_prints_the_name_it_is_parsed_from() {
        let mut all = vec![
            Indicator::VelocityRms,
            Indicator::Rms,
            Indicator::Peak,
            Indicator::Crest,
            Indicator::Kurtosis,
            Indicator::BandKurtosis,
            Indicator::Evidence,
        ];
        all.extend((0..FAMILIES.len()).map(Indicator::LineSnr));
        for i in all {
            assert_eq!(Indicator::parse(&i.name()), Some(i), "{}", i.name());
        }
        assert_eq!(Indicator::LineSnr(2).name(), "line_snr_db:2xbsf");
        for s in [Support::Rigid, Support::Flexible] {
            assert_eq!(Support::parse(s.name()), Some(s));
        }
        assert_eq!(Support::parse("stiff"), None);
    }

    #[test]
    fn iso_zones_are_the_standards_and_unknown_groups_are_none() {
        assert_eq!(iso20816_zones(2, false), Some([1.4, 2.8, 4.5]));
        assert_eq!(iso20816_zones(1, true), Some([3.5, 7.1, 11.0]));
        assert_eq!(iso20816_zones(3, false), None);
    }

    #[test]
    fn a_baseline_learns_mean_and_sigma() {
        let mut b = Baseline::default();
        for x in [1.0, 2.0, 3.0, 4.0, 5.0] {
            b.learn(x);
        }
        assert!((b.mean - 3.0).abs() < 1e-12);
        assert!((b.sigma() - 2.5f64.sqrt()).abs() < 1e-12);
        let l = b.limits(3.0, 6.0, 0.1);
        assert!((l.alert - (3.0 + 3.0 * 2.5f64.sqrt())).abs() < 1e-9);
        b.learn(f64::NAN);
        assert_eq!(b.n, 5, "non-finite values are not learned");
    }

    fn early_spec() -> RuleSpec {
        typed_defaults()
            .into_iter()
            .find(|r| matches!(r.kind, RuleKind::Early { .. }))
            .expect("an early-warning default")
    }

    fn obs(t_s: f64, rms: f64, kurtosis: f64) -> Observation {
        Observation {
            time_ms: (t_s * 1e3) as i64,
            rms_mps2: rms,
            kurtosis,
            samples: 2560,
            band_kurtosis: 0.5,
            ..Observation::default()
        }
    }

    #[test]
    fn the_robust_spread_ignores_an_outlier_of_the_baseline() {
        let mut v: Vec<f64> = (0..29).map(|i| 1.0 + 0.01 * f64::from(i % 5)).collect();
        v.push(50.0);
        let (med, sigma) = robust_spread(&v);
        assert!((med - 1.02).abs() < 1e-9, "{med}");
        assert!(sigma < 0.03, "{sigma}");
        assert!(median(&mut []).is_nan());
    }

    #[test]
    fn early_warning_needs_m_of_n_recent_exceedances_by_the_records_clock() {
        let spec = early_spec();
        let mut r = Rule::new(spec);
        let mut t = 0.0;
        for i in 0..30 {
            let (l, _) = r.raw_level(&obs(t, 1.0 + 0.01 * f64::from(i % 3), 3.0), Level::Ok);
            assert_eq!(l, Level::Ok);
            t += 10.0;
        }
        assert!(r.early.learnt());
        // One loud record, then two more an hour and a half later: never three within
        // the hour, so never an alert.
        let loud = obs(t, 1.5, 3.0);
        assert_eq!(r.raw_level(&loud, Level::Ok).0, Level::Ok);
        for k in 0..4 {
            t += 5400.0;
            let lvl = r
                .raw_level(&obs(t, if k % 2 == 0 { 1.5 } else { 1.0 }, 3.0), Level::Ok)
                .0;
            assert_eq!(lvl, Level::Ok, "record {k}");
        }
        // Three in a row, 200 s apart (a sparse recording): alert; a doubled level: danger.
        let mut last = Level::Ok;
        for _ in 0..3 {
            t += 200.0;
            last = r.raw_level(&obs(t, 1.5, 3.0), Level::Ok).0;
        }
        assert_eq!(last, Level::Alert);
        for _ in 0..3 {
            t += 200.0;
            last = r.raw_level(&obs(t, 2.5, 3.0), Level::Alert).0;
        }
        assert_eq!(last, Level::Danger);
    }

    #[test]
    fn early_warning_reads_kurtosis_against_its_sampling_spread() {
        let mut r = Rule::new(early_spec());
        for i in 0..30 {
            // A perfectly steady baseline: the floor √(24/n) stands in for its spread.
            r.raw_level(&obs(10.0 * f64::from(i), 1.0, 3.0), Level::Ok);
        }
        let floor = (24.0f64 / 2560.0).sqrt();
        let (_, z) = r.raw_level(&obs(400.0, 1.0, 3.0 + 6.0 * floor), Level::Ok);
        assert!((z - 6.0).abs() < 1e-6, "{z}");
        // A fall of the level is no fault.
        let (_, z) = r.raw_level(&obs(410.0, 0.5, 3.0), Level::Ok);
        assert!(z <= 0.0, "{z}");
    }

    #[test]
    fn a_trend_rule_sees_a_steady_rise_on_uneven_records_and_not_scatter() {
        let spec = typed_defaults()
            .into_iter()
            .find(|r| matches!(r.kind, RuleKind::Trend { .. }))
            .expect("a trend default");
        // Scatter of ±4 % around a flat level, records 10 s then 200 s apart.
        let mut flat = Rule::new(spec.clone());
        let mut t = 0.0;
        for i in 0..200 {
            let wiggle = [0.0, 0.04, -0.03, 0.02, -0.04][i % 5];
            let (l, _) = flat.raw_level(&obs(t, 1.0 + wiggle, 3.0), Level::Ok);
            assert_eq!(l, Level::Ok, "record {i}");
            t += if i < 30 { 10.0 } else { 200.0 };
        }
        // A rise of 40 % an hour on the same uneven clock: alert within the hour.
        let mut rising = Rule::new(spec);
        let mut t = 0.0;
        let mut first = None;
        for i in 0..100 {
            let v = (0.4f64.ln_1p() * t / 3600.0).exp() * (1.0 + [0.0, 0.02, -0.02][i % 3]);
            if rising.raw_level(&obs(t, v, 3.0), Level::Ok).0 == Level::Alert && first.is_none() {
                first = Some(t);
            }
            t += if i < 30 { 10.0 } else { 200.0 };
        }
        let first = first.expect("the rise is seen");
        assert!(first <= 2.0 * 3600.0, "seen at {first} s");
    }

    #[test]
    fn the_new_kinds_validate_their_parameters() {
        let mut bad = RawRuleSpec::defaults()[0].clone();
        bad.kind = RawRuleKind::Early {
            indicators: vec!["nonsense".into()],
            baseline: 1,
            z_alert: -1.0,
            danger_ratio: 0.5,
            m: 6,
            n: 5,
            max_age_s: 0.0,
        };
        let keys: Vec<String> = bad
            .validate("r")
            .into_vec()
            .into_iter()
            .map(|p| p.path)
            .collect();
        for k in [
            "indicators",
            "baseline",
            "z_alert",
            "danger_ratio",
            "m",
            "max_age_s",
        ] {
            assert!(keys.contains(&format!("r.{k}")), "{k} in {keys:?}");
        }
        assert!(bad.typed("r", &mut Problems::new()).is_none());
        for raw in RawRuleSpec::defaults() {
            assert!(raw.validate("r").is_empty(), "{}", raw.name);
        }
    }

    proptest! {
        /// A value hovering at a limit, within the hysteresis band, raises the alarm at
        /// most once and never lets it fall back and rise again.
        #[test]
        fn hovering_at_a_limit_never_chatters(
            wiggle in prop::collection::vec(-0.045f64..0.045, 10..400),
            on in 1u32..5, off in 1u32..8,
        ) {
            let t = Timing { on_delay: on, off_delay: off, latch: false };
            let v: Vec<f64> = wiggle.iter().map(|w| L.alert * (1.0 + w)).collect();
            let (_, tr) = run(&v, &t);
            prop_assert!(tr.len() <= 1, "{tr:?}");
            if let Some((_, t)) = tr.first() {
                prop_assert_eq!(t.to, Level::Alert);
            }
        }

        /// Every transition is justified by the raw levels before it: a rise to L by
        /// `on_delay` windows all at or above L, a fall to L by `off_delay` windows all at
        /// or below L (below the old level), and a latched alarm falls only after an
        /// acknowledgement.
        #[test]
        fn the_state_only_moves_as_the_rule_says(
            raws in prop::collection::vec(0u8..4, 1..300),
            acks in prop::collection::vec(any::<bool>(), 300),
            on in 1u32..5, off in 1u32..8, latch in any::<bool>(),
        ) {
            let t = Timing { on_delay: on, off_delay: off, latch };
            let lv = [Level::Ok, Level::Alert, Level::Danger, Level::SensorFault];
            let raws: Vec<Level> = raws.iter().map(|&r| lv[r as usize]).collect();
            let mut s = AlarmState::default();
            let mut acked_since_rise = false;
            for (i, &raw) in raws.iter().enumerate() {
                if acks[i] && s.level != Level::Ok {
                    s.acknowledge();
                    acked_since_rise = true;
                }
                let before = s.level;
                if let Some(tr) = s.step(raw, &t) {
                    prop_assert_eq!(tr.from, before);
                    let n = if tr.to > tr.from { on } else { off } as usize;
                    prop_assert!(i + 1 >= n);
                    let window = &raws[i + 1 - n..=i];
                    if tr.to > tr.from {
                        prop_assert!(window.iter().all(|&r| r >= tr.to && r > tr.from), "{window:?} {tr:?}");
                        prop_assert!(window.contains(&tr.to));
                        acked_since_rise = false;
                    } else {
                        prop_assert!(window.iter().all(|&r| r <= tr.to), "{window:?} {tr:?}");
                        prop_assert!(!latch || acked_since_rise, "a latched alarm fell unacknowledged");
                    }
                } else {
                    prop_assert_eq!(s.level, before);
                }
            }
        }
    }
}
