//! The condition history of every channel: each report's indicators (a trend row), a
//! spectrum snapshot every few minutes and at each alarm transition, and the transitions
//! themselves, in a SQLite file of their own (`history.sqlite` in the data directory).
//!
//! Writes never wait on the disk: the callers ([`HistoryWriter`], cloned into the analysis
//! threads and the alarm hook) put rows on a bounded queue, and one writer thread commits
//! what has come in once a second, in one transaction (WAL, `synchronous = FULL`). A crash
//! therefore loses at most the rows of the last second; a full queue drops rows and counts
//! them ([`HistoryStats::dropped`]), it never blocks an analysis thread.
//!
//! Time is the caller's: every row carries the time given with it (the report's time
//! live, the recording's time in a replay), and the retention reads its clock from the
//! newest report or snapshot written, not from the wall, so a replayed history of an old recording is
//! kept as long as a live one, even when it is served and its stream goes stale.
//!
//! Retention, all configurable (`[history]`): trend rows are kept at full resolution for
//! `full_resolution_h`, then folded into min/mean/max per `aggregate_s`, after
//! `coarse_after_days` folded again per `coarse_aggregate_s`, up to `trend_days`; every
//! periodic snapshot for `snapshot_dense_h`, then one per `snapshot_sparse_every_h`
//! (those taken at alarm transitions all), up to `snapshot_days`; and when the file's live
//! pages exceed `max_mb`, the oldest data of every kind goes first until it fits. The
//! defaults keep 1000 channels reporting 1.56 times a second for 90 days within 10 GB
//! (`cargo bench --bench history`).

pub mod live;
pub mod store;

use crate::config::HistoryConfig;
use crate::dsp::FftEngine;
use crate::monitor::report::{ChannelReport, SpectrumView, peak_hold};
use serde::Serialize;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use store::{
    HistoryError, HistoryReader, SnapshotData, SnapshotInfo, TransitionRow, Trend, TrendPoint,
    TrendQuery,
};

/// The indicators of a trend row, in storage order: the names the trend API takes.
pub const INDICATORS: [&str; 19] = [
    "rms_mps2",
    "peak_mps2",
    "crest_factor",
    "kurtosis",
    "velocity_rms_mm_s",
    "shaft_hz",
    "verdict_class",
    "verdict_score",
    "match_similarity",
    "ftf_snr_db",
    "bsf_snr_db",
    "2xbsf_snr_db",
    "bpfo_snr_db",
    "bpfi_snr_db",
    "ftf_evidence",
    "bsf_evidence",
    "2xbsf_evidence",
    "bpfo_evidence",
    "bpfi_evidence",
];

/// The unit of each of [`INDICATORS`].
pub const UNITS: [&str; 19] = [
    "m/s^2",
    "m/s^2",
    "1",
    "1",
    "mm/s",
    "Hz",
    "class code (0 normal, 1 outer race, 2 inner race, 3 ball, 4 cage, 5 unclassified, 6 no signal)",
    "evidence",
    "1",
    "dB",
    "dB",
    "dB",
    "dB",
    "dB",
    "-log10 p",
    "-log10 p",
    "-log10 p",
    "-log10 p",
    "-log10 p",
];

/// Number of indicators of a trend row.
pub const N_INDICATORS: usize = INDICATORS.len();

/// The position of indicator `name` in [`INDICATORS`].
pub fn indicator_index(name: &str) -> Option<usize> {
    INDICATORS.iter().position(|n| *n == name)
}

/// The code of a verdict class in the `verdict_class` indicator.
pub fn class_code(c: crate::diagnosis::FaultClass) -> f32 {
    use crate::diagnosis::FaultClass::*;
    match c {
        Normal => 0.0,
        OuterRace => 1.0,
        InnerRace => 2.0,
        Ball => 3.0,
        Cage => 4.0,
        Unclassified => 5.0,
        NoSignal => 6.0,
    }
}

/// The indicators of a report, in [`INDICATORS`] order; NaN where the report has none
/// (no match, a line that was not testable).
pub fn indicators(r: &ChannelReport) -> [f32; N_INDICATORS] {
    let mut v = [f32::NAN; N_INDICATORS];
    v[0] = r.stats.rms_mps2 as f32;
    v[1] = r.stats.peak_mps2 as f32;
    v[2] = r.stats.crest_factor as f32;
    v[3] = r.stats.kurtosis as f32;
    v[4] = r.stats.velocity_rms_mm_s as f32;
    v[5] = r.shaft_hz as f32;
    v[6] = class_code(r.verdict.class);
    v[7] = r.verdict.score as f32;
    if let Some(m) = &r.signature_match.result {
        v[8] = m.similarity as f32;
    }
    use crate::bearing::Family;
    let families = [
        Family::Ftf,
        Family::Bsf,
        Family::TwoBsf,
        Family::Bpfo,
        Family::Bpfi,
    ];
    for (k, f) in families.into_iter().enumerate() {
        if let Some((snr, ev)) = fundamental_of_view(r, f) {
            v[9 + k] = snr as f32;
            v[14 + k] = ev as f32;
        }
    }
    v
}

/// The first harmonic of `family` among the served lines of a report.
fn fundamental_of_view(r: &ChannelReport, family: crate::bearing::Family) -> Option<(f64, f64)> {
    let id = crate::monitor::report::family_id(family);
    let label = family.label();
    r.lines
        .iter()
        .find(|l| l.kind == "harmonic" && l.family == Some(id) && l.label == label)
        .map(|l| (l.snr_db, l.evidence))
}

/// Why a snapshot was taken.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SnapshotReason {
    /// The periodic snapshot (`[history] snapshot_every_min`).
    Periodic,
    /// An alarm transition of `rule` to `level`.
    Transition {
        /// The rule.
        rule: String,
        /// The level reached.
        level: String,
    },
}

/// A spectrum snapshot of one window of one channel, bounded in size.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Snapshot {
    /// Channel id.
    pub channel: String,
    /// Time of the window, ms since the epoch (the caller's clock).
    pub time_ms: i64,
    /// Why it was taken.
    pub reason: SnapshotReason,
    /// Sample rate of the waveform, Hz.
    pub sample_rate_hz: f64,
    /// Stream sample index of the first waveform sample.
    pub first_sample_index: u64,
    /// Shaft speed of the window, Hz.
    pub shaft_hz: f64,
    /// The verdict class id of the window.
    pub verdict: String,
    /// The raw amplitude spectrum, peak-held to at most `snapshot_points` points.
    pub raw: Option<Spectrum>,
    /// The squared envelope spectrum, peak-held to at most `snapshot_points` points.
    pub envelope: Option<Spectrum>,
    /// The newest `waveform_samples` samples of the window, m/s².
    pub waveform: Vec<f32>,
}

/// A stored spectrum: point frequencies and values.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spectrum {
    /// Unit of `values`.
    pub unit: String,
    /// Spacing of the underlying bins, Hz.
    pub resolution_hz: f64,
    /// The demodulation band of an envelope spectrum, Hz.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub band_hz: Option<[f64; 2]>,
    /// Frequency of each point, Hz.
    pub frequency_hz: Vec<f32>,
    /// The values.
    pub values: Vec<f32>,
}

impl Spectrum {
    /// `view` reduced to at most `points` points by peak hold (its points are already peaks
    /// of bins; holding them again keeps every line).
    pub fn of_view(view: &SpectrumView, points: usize) -> Spectrum {
        let group = view.values.len().div_ceil(points.max(1)).max(1);
        let mut f = Vec::with_capacity(view.values.len() / group + 1);
        let mut v = Vec::with_capacity(view.values.len() / group + 1);
        for (fs, vs) in view
            .frequency_hz
            .chunks(group)
            .zip(view.values.chunks(group))
        {
            let (i, m) = vs
                .iter()
                .enumerate()
                .fold(
                    (0, f32::NEG_INFINITY),
                    |b, (i, &x)| {
                        if x > b.1 { (i, x) } else { b }
                    },
                );
            f.push(fs[i]);
            v.push(m);
        }
        Spectrum {
            unit: view.unit.to_string(),
            resolution_hz: view.resolution_hz,
            band_hz: view.band_hz,
            frequency_hz: f,
            values: v,
        }
    }
}

impl Snapshot {
    /// The snapshot of a window: `samples` (m/s², the window as analysed, or the newest
    /// window of the channel's ring), its report and envelope spectrum. The raw spectrum
    /// is formed here with `fft` (about a millisecond for 65,536 samples).
    #[allow(clippy::too_many_arguments)] // each is one plain fact of the window
    pub fn of_window(
        report: &ChannelReport,
        envelope: Option<&SpectrumView>,
        samples: &[f32],
        first_sample_index: u64,
        time_ms: i64,
        reason: SnapshotReason,
        limits: &SnapshotLimits,
        fft: &mut FftEngine,
    ) -> Snapshot {
        let fs = report.sample_rate_hz;
        let raw = (samples.len() >= 16 && fs > 0.0).then(|| {
            let amplitude = crate::dsp::spectrum::amplitude_spectrum(fft, samples);
            let df = fs / samples.len() as f64;
            let (frequency_hz, values) = peak_hold(&amplitude, df, limits.points);
            Spectrum {
                unit: "m/s^2 (amplitude, Hann)".into(),
                resolution_hz: df,
                band_hz: None,
                frequency_hz,
                values,
            }
        });
        let keep = samples.len().min(limits.waveform_samples);
        let start = samples.len() - keep;
        Snapshot {
            channel: report.channel.clone(),
            time_ms,
            reason,
            sample_rate_hz: fs,
            first_sample_index: first_sample_index + start as u64,
            shaft_hz: report.shaft_hz,
            verdict: report.verdict.class.id().to_string(),
            raw,
            envelope: envelope.map(|e| Spectrum::of_view(e, limits.points)),
            waveform: samples[start..].to_vec(),
        }
    }
}

/// How large a snapshot may be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SnapshotLimits {
    /// Points of each spectrum.
    pub points: usize,
    /// Samples of the waveform.
    pub waveform_samples: usize,
}

/// A trend row: a report's indicators at a time.
#[derive(Debug, Clone, PartialEq)]
pub struct TrendRow {
    /// Channel id.
    pub channel: String,
    /// ms since the epoch.
    pub time_ms: i64,
    /// [`INDICATORS`] in order.
    pub values: [f32; N_INDICATORS],
}

/// What the writer thread is asked to store.
#[derive(Debug)]
enum Msg {
    Trend(TrendRow),
    Snapshot(Box<Snapshot>),
    Transition(TransitionRow),
    /// Commit now and reply (tests, replay's end).
    Flush(std::sync::mpsc::SyncSender<()>),
    /// Commit and end, whoever still holds a writer.
    Stop,
    /// Commit, run a retention pass and reply.
    Retain(std::sync::mpsc::SyncSender<()>),
}

/// Counters of the history, read by the metrics.
#[derive(Debug, Default)]
pub struct HistoryStats {
    /// Trend rows committed.
    pub trend_rows: AtomicU64,
    /// Snapshots committed.
    pub snapshots: AtomicU64,
    /// Transitions committed.
    pub transitions: AtomicU64,
    /// Bytes of rows committed (payload, not SQLite's overhead).
    pub bytes_written: AtomicU64,
    /// Rows dropped because the queue was full.
    pub dropped: AtomicU64,
    /// Commits or retention passes that failed.
    pub write_errors: AtomicU64,
    /// Live bytes of the database file at the last retention pass.
    pub database_bytes: AtomicU64,
    /// Rows deleted or folded by retention.
    pub retention_deleted: AtomicU64,
}

/// Rows waiting for the writer before new ones are dropped.
pub const QUEUE: usize = 65_536;

/// The writer's commit interval: a crash loses at most this much.
pub const COMMIT_EVERY: Duration = Duration::from_secs(1);

/// The options of a history store, from `[history]`.
#[derive(Debug, Clone, PartialEq)]
pub struct HistoryOptions {
    /// Periodic snapshot interval, ms.
    pub snapshot_every_ms: i64,
    /// Full-resolution trend kept for, ms.
    pub full_resolution_ms: i64,
    /// Width of a downsampled trend bucket, ms.
    pub aggregate_ms: i64,
    /// Buckets older than this are folded into wider ones, ms.
    pub coarse_after_ms: i64,
    /// Width of the wider buckets, ms (a multiple of `aggregate_ms`).
    pub coarse_aggregate_ms: i64,
    /// Every periodic snapshot kept for, ms.
    pub snapshot_dense_ms: i64,
    /// One periodic snapshot per this span kept beyond `snapshot_dense_ms`, ms.
    pub snapshot_sparse_every_ms: i64,
    /// Trend (downsampled) kept for, ms.
    pub trend_ms: i64,
    /// Snapshots kept for, ms.
    pub snapshot_ms: i64,
    /// Largest live size of the file, bytes.
    pub max_bytes: u64,
    /// Snapshot size limits.
    pub limits: SnapshotLimits,
    /// Retention pass interval (wall time of the writer).
    pub retention_every: Duration,
}

impl HistoryOptions {
    /// The options of a `[history]` table.
    pub fn from_config(c: &HistoryConfig) -> HistoryOptions {
        let ms = |h: f64| (h * 3_600_000.0).round() as i64;
        HistoryOptions {
            snapshot_every_ms: (c.snapshot_every_min * 60_000.0).round() as i64,
            full_resolution_ms: ms(c.full_resolution_h),
            aggregate_ms: (c.aggregate_s * 1000.0).round() as i64,
            coarse_after_ms: ms(c.coarse_after_days * 24.0),
            // A whole number of fine buckets, so that a fine bucket lies in one wide one.
            coarse_aggregate_ms: {
                let fine = (c.aggregate_s * 1000.0).round().max(1.0);
                ((c.coarse_aggregate_s * 1000.0 / fine).round().max(1.0) * fine) as i64
            },
            snapshot_dense_ms: ms(c.snapshot_dense_h),
            snapshot_sparse_every_ms: ms(c.snapshot_sparse_every_h).max(1),
            trend_ms: ms(c.trend_days * 24.0),
            snapshot_ms: ms(c.snapshot_days * 24.0),
            max_bytes: c.max_mb.saturating_mul(1024 * 1024),
            limits: SnapshotLimits {
                points: c.snapshot_points,
                waveform_samples: c.waveform_samples,
            },
            retention_every: Duration::from_secs_f64(c.retention_every_s.max(0.1)),
        }
    }
}

impl Default for HistoryOptions {
    fn default() -> Self {
        HistoryOptions::from_config(&HistoryConfig::default())
    }
}

/// The database file of a configuration's history.
pub fn history_path(cfg: &crate::config::ServeConfig) -> PathBuf {
    if cfg.history.database.is_absolute() {
        cfg.history.database.clone()
    } else {
        cfg.data_dir.join(&cfg.history.database)
    }
}

/// The open history: its writer thread and what it shares.
pub struct History {
    tx: Option<SyncSender<Msg>>,
    shared: Arc<WriterShared>,
    thread: Option<JoinHandle<()>>,
    path: PathBuf,
}

impl std::fmt::Debug for History {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("History")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

#[derive(Debug)]
struct WriterShared {
    stats: Arc<HistoryStats>,
    /// Per channel, the time of its last snapshot and a transition awaiting one.
    due: Mutex<HashMap<String, i64>>,
    options: HistoryOptions,
}

/// A handle that queues rows for the writer thread; cheap to clone.
#[derive(Debug, Clone)]
pub struct HistoryWriter {
    tx: SyncSender<Msg>,
    shared: Arc<WriterShared>,
    /// Wait for room rather than drop (a replay, which must keep every row).
    blocking: bool,
}

impl History {
    /// Opens (creating it if need be) the database at `path` and starts the writer
    /// thread.
    ///
    /// # Errors
    /// [`HistoryError`] when the file cannot be opened or migrated, or the thread not
    /// spawned.
    pub fn open(path: &Path, options: HistoryOptions) -> Result<History, HistoryError> {
        let db = store::WriteDb::open(path)?;
        let stats = Arc::new(HistoryStats::default());
        let shared = Arc::new(WriterShared {
            stats: stats.clone(),
            due: Mutex::new(HashMap::new()),
            options: options.clone(),
        });
        let (tx, rx) = std::sync::mpsc::sync_channel(QUEUE);
        let thread = std::thread::Builder::new()
            .name("history".into())
            .spawn(move || writer_loop(db, &rx, &options, &stats))
            .map_err(|e| HistoryError::Io {
                path: "the history writer thread".into(),
                source: e,
            })?;
        Ok(History {
            tx: Some(tx),
            shared,
            thread: Some(thread),
            path: path.to_path_buf(),
        })
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A writer that drops rows (counted) when the queue is full: for the live daemon.
    pub fn writer(&self) -> Option<HistoryWriter> {
        self.tx.clone().map(|tx| HistoryWriter {
            tx,
            shared: self.shared.clone(),
            blocking: false,
        })
    }

    /// A writer that waits for room instead: for a replay, where no row may be lost.
    pub fn blocking_writer(&self) -> Option<HistoryWriter> {
        self.writer().map(|w| HistoryWriter {
            blocking: true,
            ..w
        })
    }

    /// The counters.
    pub fn stats(&self) -> Arc<HistoryStats> {
        self.shared.stats.clone()
    }

    /// A reader of the same file (its own connection).
    ///
    /// # Errors
    /// As [`HistoryReader::open`].
    pub fn reader(&self) -> Result<HistoryReader, HistoryError> {
        HistoryReader::open(&self.path)
    }

    /// Commits everything queued so far and waits for it (at most `timeout`).
    pub fn flush(&self, timeout: Duration) -> bool {
        let Some(tx) = &self.tx else { return false };
        let (rtx, rrx) = std::sync::mpsc::sync_channel(1);
        if tx.send(Msg::Flush(rtx)).is_err() {
            return false;
        }
        rrx.recv_timeout(timeout).is_ok()
    }

    /// Commits everything queued so far, runs a retention pass and waits for both (at most
    /// `timeout`).
    pub fn retain_now(&self, timeout: Duration) -> bool {
        let Some(tx) = &self.tx else { return false };
        let (rtx, rrx) = std::sync::mpsc::sync_channel(1);
        if tx.send(Msg::Retain(rtx)).is_err() {
            return false;
        }
        rrx.recv_timeout(timeout).is_ok()
    }

    /// Commits what is queued and stops the writer thread (rows queued later by writers
    /// still held elsewhere are dropped and counted).
    pub fn close(mut self) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Msg::Stop);
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for History {
    fn drop(&mut self) {
        self.tx.take();
    }
}

impl HistoryWriter {
    fn send(&self, m: Msg) {
        let ok = if self.blocking {
            self.tx.send(m).is_ok()
        } else {
            match self.tx.try_send(m) {
                Ok(()) => true,
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => false,
            }
        };
        if !ok {
            self.shared.stats.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// The snapshot limits in force.
    pub fn limits(&self) -> SnapshotLimits {
        self.shared.options.limits
    }

    /// Queues the trend row of `report` at `time_ms`. Returns the reason a snapshot is due
    /// for this channel at this time (the periodic interval has passed, or an alarm
    /// transition is waiting for one), if one is: the caller then builds it
    /// ([`Snapshot::of_window`]) and hands it to [`HistoryWriter::snapshot`].
    pub fn report(&self, report: &ChannelReport, time_ms: i64) -> Option<SnapshotReason> {
        self.send(Msg::Trend(TrendRow {
            channel: report.channel.clone(),
            time_ms,
            values: indicators(report),
        }));
        self.periodic_due(&report.channel, time_ms)
            .then_some(SnapshotReason::Periodic)
    }

    /// True (and the interval restarted) when the channel's periodic snapshot is due at
    /// `time_ms`: its first report, or `snapshot_every_min` after its last snapshot.
    fn periodic_due(&self, channel: &str, time_ms: i64) -> bool {
        let every = self.shared.options.snapshot_every_ms;
        if every <= 0 {
            return false;
        }
        let mut due = self.shared.due.lock().unwrap_or_else(|p| p.into_inner());
        match due.get_mut(channel) {
            Some(last) if time_ms >= *last && time_ms - *last < every => false,
            Some(last) => {
                *last = time_ms;
                true
            }
            None => {
                due.insert(channel.to_string(), time_ms);
                true
            }
        }
    }

    /// Queues a trend row as it is (a replay or a tool that has its own indicators).
    pub fn row(&self, row: TrendRow) {
        self.send(Msg::Trend(row));
    }

    /// Queues a snapshot.
    pub fn snapshot(&self, snapshot: Snapshot) {
        self.send(Msg::Snapshot(Box::new(snapshot)));
    }

    /// Queues an alarm transition of `rule` on `channel` from `from` to `to` at `time_ms`
    /// (the caller takes the snapshot of the transition with [`SnapshotReason::Transition`]).
    pub fn transition(&self, channel: &str, rule: &str, from: &str, to: &str, time_ms: i64) {
        self.send(Msg::Transition(TransitionRow {
            channel: channel.to_string(),
            time_ms,
            rule: rule.to_string(),
            from: from.to_string(),
            to: to.to_string(),
        }));
    }

    /// The counters.
    pub fn stats(&self) -> &HistoryStats {
        &self.shared.stats
    }
}

fn writer_loop(
    mut db: store::WriteDb,
    rx: &Receiver<Msg>,
    options: &HistoryOptions,
    stats: &HistoryStats,
) {
    let mut batch = store::Batch::default();
    let mut waiters: Vec<SyncSender<()>> = Vec::new();
    let mut retain_waiters: Vec<SyncSender<()>> = Vec::new();
    let mut next_commit = Instant::now() + COMMIT_EVERY;
    let mut next_retention = Instant::now() + options.retention_every.min(Duration::from_secs(5));
    let mut open = true;
    while open {
        let wait = next_commit.saturating_duration_since(Instant::now());
        match rx.recv_timeout(wait) {
            Ok(m) => match m {
                Msg::Trend(r) => batch.trend.push(r),
                Msg::Snapshot(s) => batch.snapshots.push(*s),
                Msg::Transition(t) => batch.transitions.push(t),
                Msg::Flush(w) => {
                    waiters.push(w);
                    next_commit = Instant::now();
                }
                Msg::Stop => open = false,
                Msg::Retain(w) => {
                    retain_waiters.push(w);
                    next_commit = Instant::now();
                    next_retention = Instant::now();
                }
            },
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => open = false,
        }
        // A large backlog is committed in pieces, so that one transaction stays short.
        if Instant::now() >= next_commit || !open || batch.len() >= 20_000 {
            if !batch.is_empty() {
                match db.commit(&batch) {
                    Ok(bytes) => {
                        stats
                            .trend_rows
                            .fetch_add(batch.trend.len() as u64, Ordering::Relaxed);
                        stats
                            .snapshots
                            .fetch_add(batch.snapshots.len() as u64, Ordering::Relaxed);
                        stats
                            .transitions
                            .fetch_add(batch.transitions.len() as u64, Ordering::Relaxed);
                        stats.bytes_written.fetch_add(bytes, Ordering::Relaxed);
                        batch = store::Batch::default();
                    }
                    Err(e) => {
                        stats.write_errors.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!("history commit failed (retried in a second): {e}");
                        // Bounded: a database that keeps failing loses the oldest rows.
                        if batch.len() > 4 * QUEUE {
                            stats
                                .dropped
                                .fetch_add(batch.len() as u64, Ordering::Relaxed);
                            batch = store::Batch::default();
                        }
                    }
                }
            }
            for w in waiters.drain(..) {
                let _ = w.try_send(());
            }
            next_commit = Instant::now() + COMMIT_EVERY;
        }
        if Instant::now() >= next_retention && open {
            match db.retention(options) {
                Ok(r) => {
                    stats
                        .retention_deleted
                        .fetch_add(r.deleted, Ordering::Relaxed);
                    stats.database_bytes.store(r.live_bytes, Ordering::Relaxed);
                }
                Err(e) => {
                    stats.write_errors.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!("history retention failed: {e}");
                }
            }
            next_retention = Instant::now() + options.retention_every;
            for w in retain_waiters.drain(..) {
                let _ = w.try_send(());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indicator_names_and_units_line_up() {
        assert_eq!(INDICATORS.len(), UNITS.len());
        assert_eq!(indicator_index("kurtosis"), Some(3));
        assert_eq!(indicator_index("bpfi_evidence"), Some(18));
        assert_eq!(indicator_index("nope"), None);
    }
}
