//! The daemon's Prometheus metrics: one registry, names `rotorwatch_<name>_<base unit>`
//! (`_total` for counters), SI base units, and bounded labels only — channel, machine,
//! bearing, stream, defect, class, reason, rule. Spectra are never labels; the API serves
//! them.
//!
//! Dimensionless quantities carry no unit suffix (`rotorwatch_kurtosis`,
//! `rotorwatch_crest_factor`): `_ratio` is Prometheus' suffix for a fraction in [0, 1],
//! which neither is. One exception to the base units is kept on purpose:
//! `rotorwatch_defect_line_snr_decibels`. A line's SNR is a logarithmic quantity in every
//! text on envelope analysis and in the analysis itself (its significance thresholds,
//! the alarm rules' `line_snr_db` limits); as a linear power ratio it would span five
//! decades, and every panel and rule would have to take its logarithm back.
//!
//! Every series a channel, stream, rule or sink has from its start is created at zero
//! when the daemon starts ([`Metrics::register_monitor`], [`Metrics::register_alarms`],
//! [`Metrics::register_sinks`]), so that `increase()` sees the first event.
//!
//! Window indicators are set by the analysis threads through [`Metrics`] as a
//! [`ReportSink`]; transport counters live in the ingest threads' atomics and are copied
//! into the registry when it is scraped ([`Metrics::refresh`]).

use crate::bearing::Family;
use crate::diagnosis::FaultClass;
use crate::ingest::frame::Reject;
use crate::monitor::report::family_id;
use crate::monitor::{Channel, Latest, ReadModel, ReportSink, Skip};
use prometheus::{
    Encoder, GaugeVec, Histogram, HistogramOpts, IntCounter, IntCounterVec, IntGaugeVec, Opts,
    Registry, TextEncoder,
};
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// Classes exported by `rotorwatch_verdict_class`.
pub const CLASSES: [FaultClass; 7] = [
    FaultClass::Normal,
    FaultClass::OuterRace,
    FaultClass::InnerRace,
    FaultClass::Ball,
    FaultClass::Cage,
    FaultClass::Unclassified,
    FaultClass::NoSignal,
];

/// Classes a signature library holds (`rotorwatch_match_similarity`).
const MATCH_CLASSES: [FaultClass; 4] = [
    FaultClass::Normal,
    FaultClass::OuterRace,
    FaultClass::InnerRace,
    FaultClass::Ball,
];

const CH: [&str; 3] = ["channel", "machine", "bearing"];

/// Every metric of the daemon.
#[derive(Debug, Clone)]
pub struct Metrics {
    /// The registry `/metrics` encodes.
    pub registry: Registry,
    line_snr: GaugeVec,
    line_evidence: GaugeVec,
    accel_rms: GaugeVec,
    accel_peak: GaugeVec,
    crest: GaugeVec,
    kurtosis: GaugeVec,
    velocity_rms_mps: GaugeVec,
    shaft_speed: GaugeVec,
    verdict: IntGaugeVec,
    verdict_score: GaugeVec,
    match_similarity: GaugeVec,
    match_available: IntGaugeVec,
    last_report: GaugeVec,
    windows: IntCounterVec,
    skipped: IntCounterVec,
    kurtogram_deferred: IntCounterVec,
    processing: Histogram,
    latency: Histogram,
    frames: IntCounterVec,
    samples: IntCounterVec,
    gaps: IntCounterVec,
    missed: IntCounterVec,
    rejected: IntCounterVec,
    restarts: IntCounterVec,
    stale: IntGaugeVec,
    stale_events: IntCounterVec,
    receive_errors: IntCounterVec,
    queued: prometheus::IntGauge,
    alarm_level: IntGaugeVec,
    alarm_transitions: IntCounterVec,
    deliveries: IntCounterVec,
    outbox_pending: prometheus::IntGauge,
    outbox_dead: prometheus::IntGauge,
    outbox_oldest: prometheus::Gauge,
    sink_paused: IntGaugeVec,
    sinks_paused: prometheus::IntGauge,
    database_bytes: prometheus::IntGauge,
    alarm_dropped: IntCounter,
    alarm_limit: GaugeVec,
    signature_built: IntCounter,
    signature_pending: prometheus::IntGauge,
    /// Each channel's series of the per-report metrics, looked up once: a report then
    /// sets them without hashing its labels two dozen times.
    per_channel: Arc<std::sync::Mutex<HashMap<String, Arc<ChannelSeries>>>>,
}

/// The series one report sets (the match similarities excepted: those are removed while
/// no library serves the channel, so they are looked up each time).
#[derive(Debug)]
struct ChannelSeries {
    accel_rms: prometheus::Gauge,
    accel_peak: prometheus::Gauge,
    crest: prometheus::Gauge,
    kurtosis: prometheus::Gauge,
    velocity_rms_mps: prometheus::Gauge,
    shaft_speed: prometheus::Gauge,
    verdict_score: prometheus::Gauge,
    last_report: prometheus::Gauge,
    match_available: prometheus::IntGauge,
    windows: IntCounter,
    verdict: Vec<(FaultClass, prometheus::IntGauge)>,
    lines: Vec<(Family, prometheus::Gauge, prometheus::Gauge)>,
}

fn gauge(r: &Registry, name: &str, help: &str, labels: &[&str]) -> GaugeVec {
    let g = GaugeVec::new(Opts::new(name, help), labels).expect("a valid metric definition");
    r.register(Box::new(g.clone()))
        .expect("a unique metric name");
    g
}

fn int_gauge(r: &Registry, name: &str, help: &str, labels: &[&str]) -> IntGaugeVec {
    let g = IntGaugeVec::new(Opts::new(name, help), labels).expect("a valid metric definition");
    r.register(Box::new(g.clone()))
        .expect("a unique metric name");
    g
}

fn counter(r: &Registry, name: &str, help: &str, labels: &[&str]) -> IntCounterVec {
    let c = IntCounterVec::new(Opts::new(name, help), labels).expect("a valid metric definition");
    r.register(Box::new(c.clone()))
        .expect("a unique metric name");
    c
}

fn histogram(r: &Registry, name: &str, help: &str, buckets: Vec<f64>) -> Histogram {
    let h = Histogram::with_opts(HistogramOpts::new(name, help).buckets(buckets))
        .expect("a valid metric definition");
    r.register(Box::new(h.clone()))
        .expect("a unique metric name");
    h
}

/// Brings a counter up to `value` (the atomics only grow).
fn sync(c: &IntCounter, value: u64) {
    let now = c.get();
    if value > now {
        c.inc_by(value - now);
    }
}

impl Metrics {
    /// Registers every metric in a new registry.
    pub fn new() -> Metrics {
        let r = Registry::new();
        let defect = ["channel", "machine", "bearing", "defect"];
        let m = Metrics {
            line_snr: gauge(
                &r,
                "rotorwatch_defect_line_snr_decibels",
                "SNR of the defect family's fundamental in the squared envelope spectrum over its local floor, dB (kept in decibels, not a base unit: the analysis and the alarm limits work in dB).",
                &defect,
            ),
            line_evidence: gauge(
                &r,
                "rotorwatch_defect_line_evidence",
                "Evidence of the defect family's fundamental against noise: -log10 of the probability that the floor alone makes such a peak.",
                &defect,
            ),
            accel_rms: gauge(
                &r,
                "rotorwatch_acceleration_rms_meters_per_second_squared",
                "RMS acceleration of the latest window.",
                &CH,
            ),
            accel_peak: gauge(
                &r,
                "rotorwatch_acceleration_peak_meters_per_second_squared",
                "Peak acceleration (from the mean) of the latest window.",
                &CH,
            ),
            crest: gauge(
                &r,
                "rotorwatch_crest_factor",
                "Crest factor (peak / RMS) of the latest window.",
                &CH,
            ),
            kurtosis: gauge(
                &r,
                "rotorwatch_kurtosis",
                "Kurtosis of the latest window (3 for Gaussian noise).",
                &CH,
            ),
            velocity_rms_mps: gauge(
                &r,
                "rotorwatch_velocity_rms_meters_per_second",
                "Velocity RMS over 10-1000 Hz (ISO 20816 band) of the latest window.",
                &CH,
            ),
            shaft_speed: gauge(
                &r,
                "rotorwatch_shaft_speed_hertz",
                "Shaft speed used for the latest window.",
                &CH,
            ),
            verdict: int_gauge(
                &r,
                "rotorwatch_verdict_class",
                "1 for the class of the latest verdict, 0 for the others.",
                &["channel", "machine", "bearing", "class"],
            ),
            verdict_score: gauge(
                &r,
                "rotorwatch_verdict_score",
                "Evidence score of the latest verdict (0 for normal).",
                &CH,
            ),
            match_similarity: gauge(
                &r,
                "rotorwatch_match_similarity",
                "Similarity in [0, 1] of the latest report to each class's simulated signature (absent while no match is available).",
                &["channel", "machine", "bearing", "class"],
            ),
            match_available: int_gauge(
                &r,
                "rotorwatch_match_available",
                "1 when the latest report was matched against the signature library, 0 when no match was available (see the report's signature_match.unavailable).",
                &CH,
            ),
            last_report: gauge(
                &r,
                "rotorwatch_last_report_timestamp_seconds",
                "Unix time of the latest report.",
                &CH,
            ),
            windows: counter(
                &r,
                "rotorwatch_windows_analyzed_total",
                "Windows analysed.",
                &CH,
            ),
            skipped: counter(
                &r,
                "rotorwatch_windows_skipped_total",
                "Windows due but not analysed, by reason (busy: the pool was behind).",
                &["channel", "machine", "bearing", "reason"],
            ),
            kurtogram_deferred: counter(
                &r,
                "rotorwatch_kurtogram_deferred_total",
                "Kurtogram refreshes put off because the window was late (over 20 ms after its last frame); the band of an earlier window was used.",
                &CH,
            ),
            processing: histogram(
                &r,
                "rotorwatch_window_processing_seconds",
                "Time to analyse one window.",
                vec![
                    0.00025, 0.0005, 0.00075, 0.001, 0.0015, 0.002, 0.003, 0.005, 0.0075, 0.01,
                    0.02, 0.05, 0.1, 0.25, 1.0,
                ],
            ),
            latency: histogram(
                &r,
                "rotorwatch_ingest_to_report_latency_seconds",
                "From the arrival of the frame that completed a window to its report.",
                vec![
                    0.001, 0.002, 0.003, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.05, 0.075, 0.1,
                    0.25, 0.5, 1.0, 2.5, 5.0,
                ],
            ),
            frames: counter(
                &r,
                "rotorwatch_frames_received_total",
                "Good frames received.",
                &["stream"],
            ),
            samples: counter(
                &r,
                "rotorwatch_samples_received_total",
                "Samples per channel received in good frames.",
                &["stream"],
            ),
            gaps: counter(
                &r,
                "rotorwatch_sequence_gaps_total",
                "Gaps in the frame sequence numbers.",
                &["stream"],
            ),
            missed: counter(
                &r,
                "rotorwatch_frames_missed_total",
                "Frames lost in transport, from the sequence gaps.",
                &["stream"],
            ),
            rejected: counter(
                &r,
                "rotorwatch_frames_rejected_total",
                "Malformed frames rejected, by reason.",
                &["stream", "reason"],
            ),
            restarts: counter(
                &r,
                "rotorwatch_publisher_restarts_total",
                "Publisher restarts seen.",
                &["stream"],
            ),
            stale: int_gauge(
                &r,
                "rotorwatch_stream_stale",
                "1 while the stream has sent no good frame for its stale time.",
                &["stream"],
            ),
            stale_events: counter(
                &r,
                "rotorwatch_stream_stale_events_total",
                "Times the stream went stale.",
                &["stream"],
            ),
            receive_errors: counter(
                &r,
                "rotorwatch_receive_errors_total",
                "Transport errors while receiving.",
                &["stream"],
            ),
            queued: {
                let g = prometheus::IntGauge::new(
                    "rotorwatch_windows_queued",
                    "Windows waiting for an analysis thread.",
                )
                .expect("a valid metric definition");
                r.register(Box::new(g.clone()))
                    .expect("a unique metric name");
                g
            },
            alarm_level: int_gauge(
                &r,
                "rotorwatch_alarm_level",
                "Alarm level per channel and rule: 0 ok, 1 alert, 2 danger, 3 sensor fault.",
                &["channel", "machine", "bearing", "rule"],
            ),
            alarm_transitions: counter(
                &r,
                "rotorwatch_alarm_transitions_total",
                "Alarm transitions, by the level reached.",
                &["channel", "machine", "bearing", "rule", "to"],
            ),
            deliveries: counter(
                &r,
                "rotorwatch_notification_deliveries_total",
                "Notification attempts by sink and outcome (delivered, retry, refused, dead_letter, gone, resent, resend_failed).",
                &["sink", "outcome"],
            ),
            outbox_pending: {
                let g = prometheus::IntGauge::new(
                    "rotorwatch_outbox_pending",
                    "Notifications not yet delivered.",
                )
                .expect("a valid metric definition");
                r.register(Box::new(g.clone()))
                    .expect("a unique metric name");
                g
            },
            outbox_dead: {
                let g = prometheus::IntGauge::new(
                    "rotorwatch_outbox_dead_letters",
                    "Notifications given up (dead letters).",
                )
                .expect("a valid metric definition");
                r.register(Box::new(g.clone()))
                    .expect("a unique metric name");
                g
            },
            outbox_oldest: {
                let g = prometheus::Gauge::new(
                    "rotorwatch_outbox_oldest_undelivered_age_seconds",
                    "Age of the oldest undelivered notification (0 when none).",
                )
                .expect("a valid metric definition");
                r.register(Box::new(g.clone()))
                    .expect("a unique metric name");
                g
            },
            sink_paused: int_gauge(
                &r,
                "rotorwatch_notification_sink_paused",
                "1 while a sink is paused (its receiver answered 410 Gone) and nothing is sent to it until it is resumed.",
                &["sink"],
            ),
            sinks_paused: {
                let g = prometheus::IntGauge::new(
                    "rotorwatch_notification_sinks_paused",
                    "Sinks paused (their receiver answered 410 Gone); present with no sink configured, for alerting.",
                )
                .expect("a valid metric definition");
                r.register(Box::new(g.clone()))
                    .expect("a unique metric name");
                g
            },
            database_bytes: {
                let g = prometheus::IntGauge::new(
                    "rotorwatch_alarm_database_bytes",
                    "Size of the alarm database on disk, with its write-ahead log.",
                )
                .expect("a valid metric definition");
                r.register(Box::new(g.clone()))
                    .expect("a unique metric name");
                g
            },
            alarm_dropped: {
                let c = IntCounter::new(
                    "rotorwatch_alarm_reports_dropped_total",
                    "Reports the alarm engine could not take (its queue was full).",
                )
                .expect("a valid metric definition");
                r.register(Box::new(c.clone()))
                    .expect("a unique metric name");
                c
            },
            alarm_limit: gauge(
                &r,
                "rotorwatch_alarm_limit",
                "A configured alarm limit of a channel's rule, in the unit of the metric it applies to (label metric; defect for a line SNR): level alert and danger, and for ISO 20816 rules zone_b, the A/B zone boundary. Learned baselines are not exported.",
                &[
                    "channel", "machine", "bearing", "rule", "kind", "metric", "defect", "level",
                ],
            ),
            signature_built: {
                let c = IntCounter::new(
                    "rotorwatch_signature_build_entries_total",
                    "Signature library entries the daemon simulated in the background since it started (the entries its library lacked).",
                )
                .expect("a valid metric definition");
                r.register(Box::new(c.clone()))
                    .expect("a unique metric name");
                c
            },
            signature_pending: {
                let g = prometheus::IntGauge::new(
                    "rotorwatch_signature_build_pending_entries",
                    "Signature library entries still to simulate before the match is available (0 once the library serves every channel).",
                )
                .expect("a valid metric definition");
                r.register(Box::new(g.clone()))
                    .expect("a unique metric name");
                g
            },
            registry: r,
            per_channel: Default::default(),
        };
        let info = IntGaugeVec::new(
            Opts::new("rotorwatch_build_info", "Version of the running daemon."),
            &["version"],
        )
        .expect("a valid metric definition");
        m.registry
            .register(Box::new(info.clone()))
            .expect("a unique metric name");
        info.with_label_values(&[env!("CARGO_PKG_VERSION")]).set(1);
        m
    }

    /// Creates every series of the configured channels and streams at zero, so that
    /// dashboards and rate() see them from the first scrape.
    pub fn register_monitor(&self, mon: &ReadModel) {
        for c in mon.channels.iter() {
            let l = [c.id.as_str(), c.machine.as_str(), c.bearing_name.as_str()];
            self.windows.with_label_values(&l);
            self.kurtogram_deferred.with_label_values(&l);
            for s in Skip::ALL {
                self.skipped
                    .with_label_values(&[l[0], l[1], l[2], s.name()]);
            }
        }
        for s in mon.streams.iter() {
            let n = [s.name.as_str()];
            self.frames.with_label_values(&n);
            self.samples.with_label_values(&n);
            self.gaps.with_label_values(&n);
            self.missed.with_label_values(&n);
            self.restarts.with_label_values(&n);
            self.stale.with_label_values(&n);
            self.stale_events.with_label_values(&n);
            self.receive_errors.with_label_values(&n);
            for r in Reject::ALL {
                self.rejected.with_label_values(&[n[0], r.name()]);
            }
        }
    }

    /// Copies the transport counters of every stream into the registry.
    pub fn refresh(&self, mon: &ReadModel) {
        for s in mon.streams.iter() {
            let st = &s.stats;
            let n = [s.name.as_str()];
            let get = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
            sync(&self.frames.with_label_values(&n), get(&st.frames));
            sync(
                &self.samples.with_label_values(&n),
                get(&st.samples_per_channel),
            );
            sync(&self.gaps.with_label_values(&n), get(&st.gaps));
            sync(&self.missed.with_label_values(&n), get(&st.missed_frames));
            sync(&self.restarts.with_label_values(&n), get(&st.restarts));
            sync(
                &self.stale_events.with_label_values(&n),
                get(&st.stale_events),
            );
            sync(
                &self.receive_errors.with_label_values(&n),
                get(&st.receive_errors),
            );
            self.stale
                .with_label_values(&n)
                .set(i64::from(st.stale.load(Ordering::Relaxed)));
            for r in Reject::ALL {
                sync(
                    &self.rejected.with_label_values(&[n[0], r.name()]),
                    st.rejected(r),
                );
            }
        }
        for c in mon.channels.iter() {
            let l = [c.id.as_str(), c.machine.as_str(), c.bearing_name.as_str()];
            sync(
                &self.kurtogram_deferred.with_label_values(&l),
                c.kurtogram_deferred
                    .load(std::sync::atomic::Ordering::Relaxed),
            );
            for s in Skip::ALL {
                sync(
                    &self
                        .skipped
                        .with_label_values(&[l[0], l[1], l[2], s.name()]),
                    c.skipped(s),
                );
            }
        }
        self.queued.set(mon.queued() as i64);
    }

    /// An alarm's level (and, on a transition, its count).
    pub fn on_alarm(&self, v: &crate::alarms::engine::AlarmView, transition: bool) {
        let l = [
            v.channel.as_str(),
            v.machine.as_str(),
            v.bearing.as_str(),
            v.rule.as_str(),
        ];
        self.alarm_level.with_label_values(&l).set(v.level.value());
        if transition {
            self.alarm_transitions
                .with_label_values(&[l[0], l[1], l[2], l[3], v.level.name()])
                .inc();
        }
    }

    /// Creates each channel's alarm series at zero — the level of every rule that
    /// applies to it and its transitions to every level — and sets the configured limits
    /// (`rotorwatch_alarm_limit`).
    pub fn register_alarms(
        &self,
        channels: &[Arc<Channel>],
        rules: &[crate::alarms::rules::RuleSpec],
    ) {
        use crate::alarms::rules::Level;
        for c in channels {
            for r in rules.iter().filter(|r| r.applies_to(&c.id)) {
                let l = [
                    c.id.as_str(),
                    c.machine.as_str(),
                    c.bearing_name.as_str(),
                    r.name.as_str(),
                ];
                self.alarm_level.with_label_values(&l);
                for to in [Level::Ok, Level::Alert, Level::Danger, Level::SensorFault] {
                    self.alarm_transitions
                        .with_label_values(&[l[0], l[1], l[2], l[3], to.name()]);
                }
                for limit in alarm_limits(&r.kind) {
                    self.alarm_limit
                        .with_label_values(&[
                            l[0],
                            l[1],
                            l[2],
                            l[3],
                            r.kind.name(),
                            limit.metric,
                            limit.defect,
                            limit.level,
                        ])
                        .set(limit.value);
                }
            }
        }
    }

    /// Creates the delivery counters of every sink and outcome at zero.
    pub fn register_sinks(&self, sinks: &[String]) {
        for sink in sinks {
            for outcome in DELIVERY_OUTCOMES {
                self.deliveries.with_label_values(&[sink, outcome]);
            }
        }
    }

    /// Progress of the background signature build: entries still to simulate, and
    /// entries simulated since the last call.
    pub fn on_signature_build(&self, pending: usize, simulated: usize) {
        self.signature_pending.set(pending as i64);
        self.signature_built.inc_by(simulated as u64);
    }

    /// One notification outcome.
    pub fn on_delivery(&self, sink: &str, outcome: &str) {
        self.deliveries.with_label_values(&[sink, outcome]).inc();
    }

    /// The outbox figures and the engine's drop count, read at scrape time.
    pub fn set_outbox(&self, pending: i64, dead: i64, oldest_age_s: f64, dropped: u64) {
        self.outbox_pending.set(pending);
        self.outbox_dead.set(dead);
        self.outbox_oldest.set(oldest_age_s);
        sync(&self.alarm_dropped, dropped);
    }

    /// Which sinks are paused, read at scrape time: (sink, paused).
    pub fn set_sinks_paused(&self, sinks: &[(&str, bool)]) {
        for (sink, paused) in sinks {
            self.sink_paused
                .with_label_values(&[sink])
                .set(i64::from(*paused));
        }
        self.sinks_paused
            .set(sinks.iter().filter(|(_, p)| *p).count() as i64);
    }

    /// The alarm database's size, read at scrape time.
    pub fn set_database_bytes(&self, bytes: u64) {
        self.database_bytes
            .set(i64::try_from(bytes).unwrap_or(i64::MAX));
    }

    /// The registry in the Prometheus text format.
    pub fn encode(&self) -> String {
        let mut buf = Vec::new();
        // Encoding metrics we built ourselves cannot produce invalid text.
        let _ = TextEncoder::new().encode(&self.registry.gather(), &mut buf);
        String::from_utf8(buf).unwrap_or_default()
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics::new()
    }
}

impl Metrics {
    fn series_of(&self, c: &Channel) -> Arc<ChannelSeries> {
        let mut map = self.per_channel.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(s) = map.get(&c.id) {
            return s.clone();
        }
        let l = [c.id.as_str(), c.machine.as_str(), c.bearing_name.as_str()];
        let s = Arc::new(ChannelSeries {
            accel_rms: self.accel_rms.with_label_values(&l),
            accel_peak: self.accel_peak.with_label_values(&l),
            crest: self.crest.with_label_values(&l),
            kurtosis: self.kurtosis.with_label_values(&l),
            velocity_rms_mps: self.velocity_rms_mps.with_label_values(&l),
            shaft_speed: self.shaft_speed.with_label_values(&l),
            verdict_score: self.verdict_score.with_label_values(&l),
            last_report: self.last_report.with_label_values(&l),
            match_available: self.match_available.with_label_values(&l),
            windows: self.windows.with_label_values(&l),
            verdict: CLASSES
                .iter()
                .map(|&class| {
                    let g = self
                        .verdict
                        .with_label_values(&[l[0], l[1], l[2], class.id()]);
                    (class, g)
                })
                .collect(),
            lines: Family::ALL
                .iter()
                .map(|&f| {
                    let d = [l[0], l[1], l[2], family_id(f)];
                    (
                        f,
                        self.line_snr.with_label_values(&d),
                        self.line_evidence.with_label_values(&d),
                    )
                })
                .collect(),
        });
        map.insert(c.id.clone(), s.clone());
        s
    }
}

impl ReportSink for Metrics {
    fn report(&self, c: &Channel, latest: &std::sync::Arc<Latest>) {
        let r = &latest.report;
        let s = self.series_of(c);
        s.accel_rms.set(r.stats.rms_mps2);
        s.accel_peak.set(r.stats.peak_mps2);
        s.crest.set(r.stats.crest_factor);
        s.kurtosis.set(r.stats.kurtosis);
        s.velocity_rms_mps.set(r.stats.velocity_rms_mps);
        s.shaft_speed.set(r.shaft_hz);
        s.verdict_score.set(r.verdict.score);
        s.last_report.set(r.time_unix_ms as f64 / 1e3);
        for (class, g) in &s.verdict {
            g.set(i64::from(*class == r.verdict.class));
        }
        let m = &r.signature_match;
        s.match_available.set(i64::from(m.available));
        let l = [c.id.as_str(), c.machine.as_str(), c.bearing_name.as_str()];
        match &m.result {
            Some(found) => {
                for cs in &found.classes {
                    self.match_similarity
                        .with_label_values(&[l[0], l[1], l[2], cs.class.id()])
                        .set(cs.similarity);
                }
            }
            None => {
                for class in MATCH_CLASSES {
                    let _ =
                        self.match_similarity
                            .remove_label_values(&[l[0], l[1], l[2], class.id()]);
                }
            }
        }
        for (f, snr_g, ev_g) in &s.lines {
            let (snr, ev) = fundamental_line(latest, *f);
            snr_g.set(snr);
            ev_g.set(ev);
        }
        s.windows.inc();
        self.processing.observe(r.processing_ms / 1e3);
        self.latency.observe(r.latency_ms / 1e3);
    }
}

/// The outcomes of `rotorwatch_notification_deliveries_total`.
pub const DELIVERY_OUTCOMES: [&str; 6] = [
    "delivered",
    "retry",
    "dead_letter",
    "gone",
    "resent",
    "resend_failed",
];

/// One configured limit of a rule, as `rotorwatch_alarm_limit` exports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlarmLimit {
    /// The metric the limit applies to.
    pub metric: &'static str,
    /// The defect family of a line-SNR limit, else empty.
    pub defect: &'static str,
    /// `alert`, `danger`, or `zone_b` (the ISO 20816 A/B boundary).
    pub level: &'static str,
    /// The limit in the metric's unit.
    pub value: f64,
}

/// The static limits of a rule in the units of the metrics they apply to (velocity in
/// m/s, where the configuration says mm/s). Baseline, verdict and sensor rules have none.
pub fn alarm_limits(kind: &crate::alarms::rules::RuleKind) -> Vec<AlarmLimit> {
    use crate::alarms::rules::{FAMILIES, Indicator, RuleKind};
    const VELOCITY: &str = "rotorwatch_velocity_rms_meters_per_second";
    let limit = |metric, defect, level, value| AlarmLimit {
        metric,
        defect,
        level,
        value,
    };
    match kind {
        RuleKind::Iso20816 {
            zones: [ab, bc, cd],
            ..
        } => vec![
            limit(VELOCITY, "", "zone_b", ab * 1e-3),
            limit(VELOCITY, "", "alert", bc * 1e-3),
            limit(VELOCITY, "", "danger", cd * 1e-3),
        ],
        RuleKind::Limit {
            indicator,
            alert,
            danger,
        } => {
            let (metric, defect, scale) = match *indicator {
                Indicator::VelocityRms => (VELOCITY, "", 1e-3),
                Indicator::Rms => (
                    "rotorwatch_acceleration_rms_meters_per_second_squared",
                    "",
                    1.0,
                ),
                Indicator::Peak => (
                    "rotorwatch_acceleration_peak_meters_per_second_squared",
                    "",
                    1.0,
                ),
                Indicator::Crest => ("rotorwatch_crest_factor", "", 1.0),
                Indicator::Kurtosis => ("rotorwatch_kurtosis", "", 1.0),
                Indicator::LineSnr(i) => (
                    "rotorwatch_defect_line_snr_decibels",
                    FAMILIES.get(i).copied().unwrap_or(""),
                    1.0,
                ),
                Indicator::BandKurtosis | Indicator::Evidence => return Vec::new(),
            };
            vec![
                limit(metric, defect, "alert", alert * scale),
                limit(metric, defect, "danger", danger * scale),
            ]
        }
        _ => Vec::new(),
    }
}

/// SNR and evidence of a family's fundamental in the latest report (0 when it was not
/// testable or the window had no signal).
fn fundamental_line(latest: &Latest, f: Family) -> (f64, f64) {
    latest
        .report
        .lines
        .iter()
        .find(|l| {
            l.kind == "harmonic" && l.family == Some(family_id(f)) && is_fundamental(&l.label, f)
        })
        .map_or((0.0, 0.0), |l| (l.snr_db, l.evidence))
}

fn is_fundamental(label: &str, f: Family) -> bool {
    label == f.label()
}
