//! The daemon's side of the history: a [`ReportSink`] that queues each report's trend row
//! and, when a snapshot is due, forms it from the newest window of the channel's ring; and
//! the alarm hook that records each transition with a snapshot of that moment.
//!
//! A snapshot costs a copy of the window and one transform (about a millisecond for
//! 65,536 samples), on the analysis thread that made the report, once every few minutes
//! per channel; a transition's snapshot is made on the alarm engine's thread.

use super::{HistoryWriter, Snapshot, SnapshotReason};
use crate::alarms::engine::AlarmView;
use crate::dsp::FftEngine;
use crate::monitor::{Channel, Latest, ReportSink, StreamHandle};
use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock, Weak};

thread_local! {
    static FFT: RefCell<FftEngine> = RefCell::new(FftEngine::new());
}

/// Feeds the history from the live monitor and the alarm engine.
pub struct HistorySink {
    writer: HistoryWriter,
    /// The monitor's streams, once it runs (weak: the monitor stops them alone).
    streams: OnceLock<Weak<Vec<StreamHandle>>>,
    /// The monitor's channels, once it runs.
    channels: OnceLock<Weak<Vec<Arc<Channel>>>>,
    /// Each alarm's level, by alarm id, to record where a transition came from.
    levels: Mutex<HashMap<i64, &'static str>>,
}

impl std::fmt::Debug for HistorySink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HistorySink").finish_non_exhaustive()
    }
}

impl HistorySink {
    /// A sink writing through `writer`.
    pub fn new(writer: HistoryWriter) -> HistorySink {
        HistorySink {
            writer,
            streams: OnceLock::new(),
            channels: OnceLock::new(),
            levels: Mutex::new(HashMap::new()),
        }
    }

    /// Gives the sink the monitor's streams and channels, from which it takes the
    /// snapshots' windows (until then reports are kept without snapshots).
    pub fn attach(&self, streams: &Arc<Vec<StreamHandle>>, channels: &Arc<Vec<Arc<Channel>>>) {
        let _ = self.streams.set(Arc::downgrade(streams));
        let _ = self.channels.set(Arc::downgrade(channels));
    }

    /// Takes the snapshot of channel `c` now, from the newest window of its ring.
    fn capture(&self, c: &Channel, latest: &Latest, reason: SnapshotReason, time_ms: i64) {
        let Some(streams) = self.streams.get().and_then(Weak::upgrade) else {
            return;
        };
        let Some(s) = streams.get(c.stream_index) else {
            return;
        };
        let mut x = vec![0f32; latest.report.window_samples.max(1)];
        let Some(first) = s.copy_latest(c.index, &mut x) else {
            return;
        };
        drop(streams);
        let limits = self.writer.limits();
        let snap = FFT.with(|f| {
            Snapshot::of_window(
                &latest.report,
                latest.envelope.as_ref(),
                &x,
                first,
                time_ms,
                reason,
                &limits,
                &mut f.borrow_mut(),
            )
        });
        self.writer.snapshot(snap);
    }

    /// The alarm engine's hook: records a transition (`transition` true) with a snapshot
    /// of the channel at that moment; a restored alarm (`false`) only sets its level.
    pub fn on_alarm(&self, v: &AlarmView, transition: bool) {
        let to = v.level.name();
        let from = self
            .levels
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(v.id, to)
            .unwrap_or("ok");
        if !transition {
            return;
        }
        self.writer
            .transition(&v.channel, &v.rule, from, to, v.since_ms);
        let Some(channels) = self.channels.get().and_then(Weak::upgrade) else {
            return;
        };
        let Some(c) = channels.iter().find(|c| c.id == v.channel) else {
            return;
        };
        if let Some(latest) = c.latest() {
            self.capture(
                c,
                &latest,
                SnapshotReason::Transition {
                    rule: v.rule.clone(),
                    level: to.to_string(),
                },
                v.since_ms,
            );
        }
    }
}

impl ReportSink for HistorySink {
    fn report(&self, c: &Channel, latest: &Arc<Latest>) {
        let t = latest.report.time_unix_ms as i64;
        if let Some(reason) = self.writer.report(&latest.report, t) {
            self.capture(c, latest, reason, t);
        }
    }
}

/// The history's Prometheus series, read from its counters at scrape time:
/// `rotorwatch_history_rows_total{kind}`, `rotorwatch_history_bytes_total`,
/// `rotorwatch_history_write_errors_total`, `rotorwatch_history_dropped_total`,
/// `rotorwatch_history_retention_deleted_total` and `rotorwatch_history_database_bytes`.
pub struct HistoryMetrics {
    stats: Arc<super::HistoryStats>,
    rows: prometheus::IntCounterVec,
    bytes: prometheus::IntCounter,
    errors: prometheus::IntCounter,
    dropped: prometheus::IntCounter,
    deleted: prometheus::IntCounter,
    database: prometheus::IntGauge,
}

impl std::fmt::Debug for HistoryMetrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HistoryMetrics").finish_non_exhaustive()
    }
}

impl HistoryMetrics {
    /// The series of `stats`; register them with `registry.register(Box::new(..))`.
    pub fn new(stats: Arc<super::HistoryStats>) -> HistoryMetrics {
        use prometheus::{IntCounter, IntCounterVec, IntGauge, Opts};
        let c = |n: &str, h: &str| IntCounter::new(n, h).expect("a valid metric definition");
        HistoryMetrics {
            stats,
            rows: IntCounterVec::new(
                Opts::new(
                    "rotorwatch_history_rows_total",
                    "History rows committed, by kind (trend, snapshot, transition)",
                ),
                &["kind"],
            )
            .expect("a valid metric definition"),
            bytes: c(
                "rotorwatch_history_bytes_total",
                "Payload bytes of the history rows committed",
            ),
            errors: c(
                "rotorwatch_history_write_errors_total",
                "History commits and retention passes that failed",
            ),
            dropped: c(
                "rotorwatch_history_dropped_total",
                "History rows dropped because the writer's queue was full",
            ),
            deleted: c(
                "rotorwatch_history_retention_deleted_total",
                "History rows deleted or folded into buckets by retention",
            ),
            database: IntGauge::new(
                "rotorwatch_history_database_bytes",
                "Live bytes of the history database at the last retention pass",
            )
            .expect("a valid metric definition"),
        }
    }
}

fn sync(c: &prometheus::IntCounter, v: u64) {
    let now = c.get();
    if v > now {
        c.inc_by(v - now);
    }
}

impl prometheus::core::Collector for HistoryMetrics {
    fn desc(&self) -> Vec<&prometheus::core::Desc> {
        let mut d = self.rows.desc();
        for m in [&self.bytes, &self.errors, &self.dropped, &self.deleted] {
            d.extend(m.desc());
        }
        d.extend(self.database.desc());
        d
    }

    fn collect(&self) -> Vec<prometheus::proto::MetricFamily> {
        use std::sync::atomic::Ordering::Relaxed;
        let s = &self.stats;
        for (kind, v) in [
            ("trend", &s.trend_rows),
            ("snapshot", &s.snapshots),
            ("transition", &s.transitions),
        ] {
            sync(&self.rows.with_label_values(&[kind]), v.load(Relaxed));
        }
        sync(&self.bytes, s.bytes_written.load(Relaxed));
        sync(&self.errors, s.write_errors.load(Relaxed));
        sync(&self.dropped, s.dropped.load(Relaxed));
        sync(&self.deleted, s.retention_deleted.load(Relaxed));
        self.database
            .set(i64::try_from(s.database_bytes.load(Relaxed)).unwrap_or(i64::MAX));
        let mut out = self.rows.collect();
        for m in [&self.bytes, &self.errors, &self.dropped, &self.deleted] {
            out.extend(m.collect());
        }
        out.extend(self.database.collect());
        out
    }
}

/// Both the daemon's own sink and the history's.
pub struct Tee(pub Arc<dyn ReportSink>, pub Option<Arc<HistorySink>>);

impl ReportSink for Tee {
    fn report(&self, c: &Channel, latest: &Arc<Latest>) {
        self.0.report(c, latest);
        if let Some(h) = &self.1 {
            h.report(c, latest);
        }
    }
}
