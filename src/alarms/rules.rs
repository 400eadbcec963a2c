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
    /// The verdict's class id (`ball`, `inner_race`, ...).
    pub verdict_class: String,
    /// Its strength: 0 none, 1 weak, 2 clear, 3 strong.
    pub verdict_strength: u8,
    /// The signature match's best class id, when a match was made.
    pub match_class: Option<String>,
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
}

impl Indicator {
    /// Names accepted in a config.
    pub const NAMES: &'static str = "velocity_rms_mm_s, rms_mps2, peak_mps2, crest_factor, kurtosis, line_snr_db:<ftf|bsf|2xbsf|bpfo|bpfi>";

    /// Parses a config name.
    pub fn parse(s: &str) -> Option<Indicator> {
        Some(match s {
            "velocity_rms_mm_s" => Indicator::VelocityRms,
            "rms_mps2" => Indicator::Rms,
            "peak_mps2" => Indicator::Peak,
            "crest_factor" => Indicator::Crest,
            "kurtosis" => Indicator::Kurtosis,
            _ => Indicator::LineSnr(
                FAMILIES
                    .iter()
                    .position(|f| Some(*f) == s.strip_prefix("line_snr_db:"))?,
            ),
        })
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
        }
    }
}

/// What a rule watches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum RuleKind {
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

/// One rule as configured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RuleSpec {
    /// Rule name: a metric label and part of the alarm's identity.
    pub name: String,
    /// What it watches.
    #[serde(flatten)]
    pub kind: RuleKind,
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

fn strength_rank(s: &str) -> Option<u8> {
    match s {
        "weak" => Some(1),
        "clear" => Some(2),
        "strong" => Some(3),
        _ => None,
    }
}

impl RuleSpec {
    /// The rules used when a config names none: the verdict (alert when clear, danger
    /// when strong), the ISO 20816-3 zones of a medium machine on rigid supports, and
    /// sensor faults.
    pub fn defaults() -> Vec<RuleSpec> {
        let base = |name: &str, kind: RuleKind, on: u32, off: u32| RuleSpec {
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
                RuleKind::Verdict {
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
                RuleKind::Iso20816 {
                    group: 2,
                    support: "rigid".into(),
                },
                3,
                5,
            ),
            base("sensor", RuleKind::Sensor, 1, 2),
        ]
    }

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

    /// Every problem, each with its key path under `prefix`.
    pub fn validate(&self, prefix: &str) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut bad = |k: &str, m: String| out.push((format!("{prefix}.{k}"), m));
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
        match &self.kind {
            RuleKind::Limit {
                indicator,
                alert,
                danger,
            } => {
                if Indicator::parse(indicator).is_none() {
                    bad(
                        "indicator",
                        format!("{indicator:?}; use one of {}", Indicator::NAMES),
                    );
                }
                if !(alert.is_finite() && danger.is_finite() && alert < danger) {
                    bad(
                        "danger",
                        format!(
                            "alert {alert} and danger {danger}: need finite limits with alert < danger"
                        ),
                    );
                }
            }
            RuleKind::Iso20816 { group, support } => {
                if iso20816_zones(*group, support == "flexible").is_none()
                    || !matches!(support.as_str(), "rigid" | "flexible")
                {
                    bad(
                        "group",
                        format!(
                            "group {group}, support {support:?}: use group 1 or 2 and support rigid or flexible"
                        ),
                    );
                }
            }
            RuleKind::Baseline {
                indicator,
                windows,
                k_alert,
                k_danger,
            } => {
                if Indicator::parse(indicator).is_none() {
                    bad(
                        "indicator",
                        format!("{indicator:?}; use one of {}", Indicator::NAMES),
                    );
                }
                if *windows < 2 {
                    bad(
                        "windows",
                        format!("{windows}; a baseline needs at least 2 windows"),
                    );
                }
                if !(*k_alert > 0.0 && k_danger > k_alert) {
                    bad(
                        "k_danger",
                        format!(
                            "k_alert {k_alert}, k_danger {k_danger}: need 0 < k_alert < k_danger"
                        ),
                    );
                }
            }
            RuleKind::Verdict {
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
                for c in classes {
                    if !["outer_race", "inner_race", "ball", "cage", "unclassified"]
                        .contains(&c.as_str())
                    {
                        bad(
                            "classes",
                            format!(
                                "{c:?}; use outer_race, inner_race, ball, cage or unclassified"
                            ),
                        );
                    }
                }
                match (strength_rank(alert_at), strength_rank(danger_at)) {
                    (Some(a), Some(d)) if a <= d => {}
                    _ => bad(
                        "alert_at",
                        format!(
                            "alert_at {alert_at:?}, danger_at {danger_at:?}: use weak, clear or strong, alert_at not above danger_at"
                        ),
                    ),
                }
            }
            RuleKind::Sensor => {}
        }
        out
    }
}

/// A rule with what it has learned.
#[derive(Debug, Clone, PartialEq)]
pub struct Rule {
    /// The spec.
    pub spec: RuleSpec,
    /// The learned baseline (baseline rules).
    pub baseline: Baseline,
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
        }
    }

    /// The limits this rule applies now; `None` for rules without a numeric limit
    /// (verdict, sensor).
    pub fn limit_lines(&self) -> Option<LimitLines> {
        let line = |indicator: &str, source, alert, danger| LimitLines {
            indicator: indicator.to_string(),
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
            } => Some(line(indicator, "limit", Some(*alert), Some(*danger))),
            RuleKind::Iso20816 { group, support } => {
                let zones = iso20816_zones(*group, support == "flexible")?;
                Some(LimitLines {
                    zones: Some(zones),
                    ..line(
                        "velocity_rms_mm_s",
                        "iso20816",
                        Some(zones[1]),
                        Some(zones[2]),
                    )
                })
            }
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
                        ..line(indicator, "baseline", None, None)
                    });
                }
                let l = b.limits(*k_alert, *k_danger, self.spec.hysteresis);
                Some(LimitLines {
                    baseline: Some([b.mean, b.sigma()]),
                    learnt,
                    ..line(indicator, "baseline", Some(l.alert), Some(l.danger))
                })
            }
            RuleKind::Verdict { .. } | RuleKind::Sensor => None,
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
                let v = Indicator::parse(indicator).map_or(f64::NAN, |i| i.of(o));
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
            RuleKind::Iso20816 { group, support } => {
                let v = o.velocity_rms_mm_s;
                match iso20816_zones(*group, support == "flexible") {
                    Some([_, bc, cd]) => (
                        Limits {
                            alert: bc,
                            danger: cd,
                            hysteresis: h,
                        }
                        .level(v, current),
                        v,
                    ),
                    None => (Level::Ok, v),
                }
            }
            RuleKind::Baseline {
                indicator,
                windows,
                k_alert,
                k_danger,
            } => {
                let v = Indicator::parse(indicator).map_or(f64::NAN, |i| i.of(o));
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
                let confirmed = match (min_similarity, &o.match_class) {
                    (Some(min), Some(class)) => {
                        *class == o.verdict_class && o.match_similarity >= *min
                    }
                    _ => true,
                };
                let hit = classes.contains(&o.verdict_class) && confirmed;
                let s = if o.verdict_class == "unclassified" {
                    2
                } else {
                    o.verdict_strength
                };
                let level = if !hit {
                    Level::Ok
                } else if s >= strength_rank(danger_at).unwrap_or(3) {
                    Level::Danger
                } else if s >= strength_rank(alert_at).unwrap_or(2) {
                    Level::Alert
                } else {
                    Level::Ok
                };
                (level, f64::from(s))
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
                classes: default_classes(),
                alert_at: default_alert_at(),
                danger_at: default_danger_at(),
                min_similarity: min,
            },
            ..RuleSpec::defaults()[0].clone()
        };
        let seen = |class: Option<&str>, sim: f64| Observation {
            verdict_class: "ball".into(),
            verdict_strength: 3,
            match_class: class.map(str::to_string),
            match_similarity: sim,
            ..Observation::default()
        };
        let mut plain = Rule::new(spec(None));
        let mut confirmed = Rule::new(spec(Some(0.5)));
        // The verdict alone: danger whatever the match says.
        assert_eq!(
            plain.raw_level(&seen(Some("inner_race"), 0.9), Level::Ok).0,
            Level::Danger
        );
        // Confirmation asked for: another best class, or too weak a fit, reads ok.
        assert_eq!(
            confirmed
                .raw_level(&seen(Some("inner_race"), 0.9), Level::Ok)
                .0,
            Level::Ok
        );
        assert_eq!(
            confirmed.raw_level(&seen(Some("ball"), 0.4), Level::Ok).0,
            Level::Ok
        );
        assert_eq!(
            confirmed.raw_level(&seen(Some("ball"), 0.6), Level::Ok).0,
            Level::Danger
        );
        // No match at all (no library): the verdict alone decides.
        assert_eq!(
            confirmed.raw_level(&seen(None, 0.0), Level::Ok).0,
            Level::Danger
        );
        assert!(
            spec(Some(1.5))
                .validate("alarms.rules[0]")
                .iter()
                .any(|(k, _)| k.ends_with("min_similarity"))
        );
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
