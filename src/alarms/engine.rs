//! The alarm engine thread: takes each window's report from the analysis threads (through
//! a bounded queue: when it is full the report is dropped and counted, the analysis never
//! waits), runs every rule of the channel, commits the transitions with their evidence and
//! outbox rows to SQLite, wakes the notifier, and keeps the current alarm states for the
//! API and the metrics. It also ticks once a second so that a stale stream raises its
//! sensor fault though no window comes.
//!
//! At start it restores every alarm's level and acknowledgement from the database.

use super::notify::{ALERTMANAGER, AlertRule, ChannelLabels, am_alert, now_ms};
use super::rules::{AlarmState, FAMILIES, Level, Observation, Rule, RuleKind, RuleSpec};
use super::store::{NewTransition, Retention, Store, StoreError};
use crate::ingest::stream::IngestStats;
use crate::monitor::report::SPECTRUM_POINTS;
use crate::monitor::{Channel, Latest, ReportSink};
use serde::Serialize;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tracing::{info, warn};

/// Reports waiting for the engine before new ones are dropped.
pub const QUEUE: usize = 4096;

/// The engine's rest between two batches of requests: reports queue meanwhile (at 1000
/// channels about 30 of them), and an acknowledgement waits at most this much longer.
const BATCH_PAUSE: Duration = Duration::from_millis(20);

/// One alarm as the API shows it.
#[derive(Debug, Clone, Serialize)]
pub struct AlarmView {
    /// Alarm id (for `POST /api/v1/alarms/{id}/ack`).
    pub id: i64,
    /// Channel.
    pub channel: String,
    /// Machine.
    pub machine: String,
    /// Bearing.
    pub bearing: String,
    /// Rule.
    pub rule: String,
    /// Level.
    pub level: Level,
    /// Acknowledged since it rose.
    pub acked: bool,
    /// Latched rule.
    pub latch: bool,
    /// Since, ms since the epoch.
    pub since_ms: i64,
    /// The last transition's message.
    pub message: String,
    /// The limits the rule applies now (rules with a numeric limit).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limits: Option<super::rules::LimitLines>,
}

/// What the engine shares with the HTTP side and the metrics.
#[derive(Debug, Default)]
pub struct AlarmShared {
    /// Every alarm.
    pub alarms: Mutex<Vec<AlarmView>>,
    /// Reports dropped because the queue was full.
    pub dropped: AtomicU64,
    /// Transitions committed.
    pub transitions: AtomicU64,
    /// Commits that failed (the transitions are retried with the next report).
    pub store_errors: AtomicU64,
}

/// A request to the engine.
#[derive(Debug)]
pub enum Request {
    /// A window's report.
    Report(usize, Arc<Latest>),
    /// Acknowledge alarm `id` as `who`; the reply is the alarm, or `None` if unknown.
    Ack(
        i64,
        String,
        tokio::sync::oneshot::Sender<Result<Option<AlarmView>, String>>,
    ),
    /// Restart the baselines of a channel (by index) as `who`.
    ResetBaseline(
        usize,
        String,
        tokio::sync::oneshot::Sender<Result<usize, String>>,
    ),
}

/// Called with an alarm's view when it is restored (`false`) and on each transition
/// (`true`).
pub type TransitionHook = Arc<dyn Fn(&AlarmView, bool) + Send + Sync>;

/// The running engine.
pub struct AlarmEngine {
    tx: SyncSender<Request>,
    /// Shared state.
    pub shared: Arc<AlarmShared>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for AlarmEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AlarmEngine").finish_non_exhaustive()
    }
}

/// How long a stream that has never delivered a frame may take before its channels'
/// sensor rules call it stale.
const NEVER_DELIVERED_GRACE: Duration = Duration::from_secs(60);

/// Where the engine's transitions are delivered: the outbox rows it writes and the
/// notifier it wakes.
#[derive(Debug, Clone)]
pub struct Outlets {
    /// The webhook sinks by name: one outbox row per sink and transition.
    pub sinks: Vec<String>,
    /// With an Alertmanager sink, how long a sent alert lasts before it must be re-sent.
    pub alertmanager_lease: Option<Duration>,
    /// Notified after each commit, so that the notifier delivers at once.
    pub wake: Arc<tokio::sync::Notify>,
    /// How much history the database keeps.
    pub retention: Retention,
}

/// Between two pruning passes of the history.
const PRUNE_EVERY: Duration = Duration::from_secs(600);

/// The engine's clock for what no window dates (start, acknowledgements, ticks of a
/// stale stream), ms since the epoch. A transition caused by a window carries the
/// window's own time, so that a replay dates it by the recording.
pub type Clock = Arc<dyn Fn() -> i64 + Send + Sync>;

/// Restores the alarms from `store` into an engine that has not started.
fn build(
    store: Store,
    specs: Vec<RuleSpec>,
    channels: Arc<Vec<Arc<Channel>>>,
    streams: Vec<Arc<IngestStats>>,
    outlets: Outlets,
    hook: TransitionHook,
    clock: Clock,
) -> Result<Engine, StoreError> {
    let Outlets {
        sinks,
        alertmanager_lease,
        wake,
        retention,
    } = outlets;
    let now = clock();
    let stored = store.alarms()?;
    let mut slots = Vec::new();
    for (ci, c) in channels.iter().enumerate() {
        for spec in specs.iter().filter(|s| s.applies_to(&c.id)) {
            let id = store.ensure_alarm(&c.id, &spec.name, now)?;
            let prior = stored.iter().find(|a| a.id == id);
            let level = prior
                .and_then(|a| Level::parse(&a.level))
                .unwrap_or_default();
            let acked = prior.is_some_and(|a| a.acked);
            slots.push(Slot {
                channel: ci,
                rule: Rule::new(spec.clone()),
                state: AlarmState::at(level, acked),
                view: AlarmView {
                    id,
                    channel: c.id.clone(),
                    machine: c.machine.clone(),
                    bearing: c.bearing_name.clone(),
                    rule: spec.name.clone(),
                    level,
                    acked,
                    latch: spec.latch,
                    since_ms: prior.map_or(now, |a| a.since_ms),
                    message: if level == Level::Ok {
                        String::new()
                    } else {
                        "restored from the alarm database".into()
                    },
                    limits: None,
                },
            });
        }
    }
    let restored = slots.iter().filter(|s| s.state.level != Level::Ok).count();
    info!(alarms = slots.len(), active = restored, "alarms restored");
    let shared = Arc::new(AlarmShared::default());
    *shared.alarms.lock().unwrap_or_else(|p| p.into_inner()) =
        slots.iter().map(Slot::published).collect();
    for s in &slots {
        hook(&s.view, false);
    }
    let mut engine = Engine {
        store,
        slots,
        rejected_seen: vec![0; channels.len()],
        channels,
        streams,
        sinks,
        lease: alertmanager_lease,
        wake,
        hook,
        shared,
        pending: Vec::new(),
        index: HashMap::new(),
        by_channel: Vec::new(),
        started: Instant::now(),
        retention,
        prune_at: Instant::now(),
        clock,
    };
    engine.index = engine
        .channels
        .iter()
        .enumerate()
        .map(|(i, c)| (c.id.clone(), i))
        .collect();
    engine.by_channel = (0..engine.channels.len())
        .map(|ci| {
            let mine = |s: &Slot| s.channel == ci;
            let start = engine.slots.iter().position(mine).unwrap_or(0);
            let len = engine.slots[start..].iter().take_while(|s| mine(s)).count();
            start..start + len
        })
        .collect();
    Ok(engine)
}

impl AlarmEngine {
    /// Restores the alarms from `store` and starts the thread.
    ///
    /// # Errors
    /// A database failure while restoring.
    pub fn start(
        store: Store,
        specs: Vec<RuleSpec>,
        channels: Arc<Vec<Arc<Channel>>>,
        streams: Vec<Arc<IngestStats>>,
        outlets: Outlets,
        hook: TransitionHook,
    ) -> Result<AlarmEngine, StoreError> {
        let mut engine = build(
            store,
            specs,
            channels,
            streams,
            outlets,
            hook,
            Arc::new(now_ms),
        )?;
        let shared = engine.shared.clone();
        let (tx, rx) = std::sync::mpsc::sync_channel(QUEUE);
        let thread = std::thread::Builder::new()
            .name("alarms".into())
            .spawn(move || engine.run(&rx))
            .map_err(|e| StoreError::Io {
                path: "the alarm engine thread".into(),
                source: e,
            })?;
        Ok(AlarmEngine {
            tx,
            shared,
            thread: Some(thread),
        })
    }

    /// A sender of requests (for the HTTP side).
    pub fn sender(&self) -> SyncSender<Request> {
        self.tx.clone()
    }

    /// The report sink that feeds the engine.
    pub fn sink(&self) -> EngineSink {
        EngineSink {
            tx: self.tx.clone(),
            shared: self.shared.clone(),
        }
    }

    /// Stops the thread after it has handled what is queued.
    pub fn stop(mut self) {
        let (tx, thread) = (self.tx.clone(), self.thread.take());
        drop(tx);
        drop(self);
        if let Some(t) = thread {
            let _ = t.join();
        }
    }
}

/// Feeds reports to the engine without ever blocking.
#[derive(Clone)]
pub struct EngineSink {
    tx: SyncSender<Request>,
    shared: Arc<AlarmShared>,
}

impl ReportSink for EngineSink {
    fn report(&self, c: &Channel, latest: &Arc<Latest>) {
        let _ = c;
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = self
            .tx
            .try_send(Request::Report(usize::MAX, latest.clone()))
        {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
}

struct Slot {
    channel: usize,
    rule: Rule,
    state: AlarmState,
    view: AlarmView,
}

impl Slot {
    /// Its view with the limits the rule applies now.
    fn published(&self) -> AlarmView {
        AlarmView {
            limits: self.rule.limit_lines(),
            ..self.view.clone()
        }
    }
}

struct Engine {
    store: Store,
    slots: Vec<Slot>,
    channels: Arc<Vec<Arc<Channel>>>,
    /// Each stream's counters (not the streams: the monitor stops those alone).
    streams: Vec<Arc<IngestStats>>,
    sinks: Vec<String>,
    lease: Option<Duration>,
    wake: Arc<tokio::sync::Notify>,
    hook: TransitionHook,
    shared: Arc<AlarmShared>,
    /// Per channel, the stream's rejected-frame total at its last observation.
    rejected_seen: Vec<u64>,
    /// Transitions not yet committed (a failed commit is retried).
    pending: Vec<NewTransition>,
    /// Channel id to index.
    index: HashMap<String, usize>,
    /// The slots of each channel (they are created channel by channel, so contiguous).
    by_channel: Vec<std::ops::Range<usize>>,
    /// When the engine started.
    started: Instant,
    retention: Retention,
    /// When the next pruning step is due.
    prune_at: Instant,
    /// The time of what no window dates.
    clock: Clock,
}

/// The report's evidence kept with a transition: verdict, statistics, band, the
/// significant lines and the fundamentals, and an excerpt of the envelope spectrum up to
/// four times the highest defect frequency.
pub fn evidence(latest: &Latest) -> Value {
    let r = &latest.report;
    let lines: Vec<&crate::monitor::report::LineView> = r
        .lines
        .iter()
        .filter(|l| l.significant || (l.kind == "harmonic" && !l.label.contains('x')))
        .collect();
    let excerpt = latest.envelope.as_ref().map(|e| {
        let top = 4.0 * r.defect_frequencies_hz.bpfi_hz.max(r.defect_frequencies_hz.bpfo_hz);
        let n = e
            .frequency_hz
            .iter()
            .take_while(|f| f64::from(**f) <= top)
            .count()
            .min(SPECTRUM_POINTS / 8);
        json!({"frequency_hz": &e.frequency_hz[..n], "values": &e.values[..n], "band_hz": e.band_hz, "unit": e.unit})
    });
    json!({
        "window_number": r.window_number,
        "time_unix_ms": r.time_unix_ms,
        "shaft_rpm": r.shaft_rpm,
        "verdict": r.verdict,
        "stats": r.stats,
        "band": r.band,
        "lines": lines,
        "envelope_excerpt": excerpt,
    })
}

impl Engine {
    fn run(&mut self, rx: &Receiver<Request>) {
        let mut last_tick = Instant::now();
        'run: loop {
            // Wait for one request, then take whatever else has queued, then rest a
            // moment: the analysis threads hand their reports over without waking this
            // thread for each one (a wake-up per report cost them more than the rules).
            let mut next = match rx.recv_timeout(Duration::from_millis(250)) {
                Ok(r) => Some(r),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => break 'run,
            };
            while let Some(request) = next.take() {
                match request {
                    Request::Report(_, latest) => self.on_report(&latest),
                    Request::Ack(id, who, reply) => {
                        let _ = reply.send(self.ack(id, &who));
                    }
                    Request::ResetBaseline(ci, who, reply) => {
                        let _ = reply.send(self.reset(ci, &who));
                    }
                }
                next = match rx.try_recv() {
                    Ok(r) => Some(r),
                    Err(TryRecvError::Empty) => None,
                    Err(TryRecvError::Disconnected) => break 'run,
                };
            }
            if last_tick.elapsed() >= Duration::from_secs(1) {
                last_tick = Instant::now();
                self.tick();
                self.prune();
            }
            self.flush();
            std::thread::sleep(BATCH_PAUSE);
        }
        self.flush();
    }

    fn observation(&mut self, ci: usize, latest: &Latest) -> Observation {
        let r = &latest.report;
        let c = &self.channels[ci];
        let st = &self.streams[c.stream_index];
        let rejected: u64 = st.rejected.iter().map(|a| a.load(Ordering::Relaxed)).sum();
        let bad = rejected.saturating_sub(self.rejected_seen[ci]);
        self.rejected_seen[ci] = rejected;
        let mut snr = [0.0; 5];
        for (i, f) in FAMILIES.iter().enumerate() {
            snr[i] = r
                .lines
                .iter()
                .find(|l| l.kind == "harmonic" && l.family == Some(f) && !l.label.contains('x'))
                .map_or(0.0, |l| l.snr_db);
        }
        Observation {
            velocity_rms_mm_s: r.stats.velocity_rms_mm_s,
            rms_mps2: r.stats.rms_mps2,
            peak_mps2: r.stats.peak_mps2,
            crest_factor: r.stats.crest_factor,
            kurtosis: r.stats.kurtosis,
            line_snr_db: snr,
            verdict_class: r.verdict.class,
            verdict_strength: r.verdict.strength.map_or(0, |s| s.rank()),
            match_class: r.signature_match.result.as_ref().map(|m| m.best),
            match_similarity: r
                .signature_match
                .result
                .as_ref()
                .map_or(0.0, |m| m.similarity),
            no_signal: r.verdict.class == crate::diagnosis::FaultClass::NoSignal,
            clipped_samples: r.stats.clipped_samples,
            bad_frames: bad,
            stale: false,
            time_ms: r.time_unix_ms as i64,
            samples: r.window_samples,
            band_kurtosis: r.band.as_ref().map_or(f64::NAN, |b| b.spectral_kurtosis),
            evidence: r.verdict.score,
        }
    }

    fn on_report(&mut self, latest: &Latest) {
        let Some(&ci) = self.index.get(&latest.report.channel) else {
            return;
        };
        let o = self.observation(ci, latest);
        for si in self.by_channel[ci].clone() {
            self.step(si, &o, Some(latest));
        }
    }

    /// A step of retention when one is due: a full step leaves more to do at the next
    /// tick, a short one ends the pass.
    fn prune(&mut self) {
        if Instant::now() < self.prune_at {
            return;
        }
        match self.store.prune(now_ms(), &self.retention) {
            Ok(n) if n > 0 => {
                info!(rows = n, "old alarm history deleted (retention)");
                if n < super::store::PRUNE_BATCH {
                    self.prune_at = Instant::now() + PRUNE_EVERY;
                }
            }
            Ok(_) => self.prune_at = Instant::now() + PRUNE_EVERY,
            Err(e) => {
                warn!("retention: {e}");
                self.prune_at = Instant::now() + PRUNE_EVERY;
            }
        }
    }

    /// Stale streams: the sensor rules of their channels see a stale observation.
    fn tick(&mut self) {
        for si in 0..self.slots.len() {
            let ci = self.slots[si].channel;
            let c = &self.channels[ci];
            let st = &self.streams[c.stream_index];
            // A stream that has not delivered yet is starting (a DAQ, a simulator's
            // transient): /readyz says so. It is a sensor fault once it has delivered and
            // stopped, or if it never delivers within the grace period.
            let stale = st.stale.load(Ordering::Relaxed)
                && (st.frames.load(Ordering::Relaxed) > 0
                    || self.started.elapsed() >= NEVER_DELIVERED_GRACE);
            let sensor = matches!(self.slots[si].rule.spec.kind, RuleKind::Sensor);
            if sensor && (stale || self.slots[si].state.level == Level::SensorFault) {
                // A live stream's reports clear the fault; a stale one keeps it up.
                if stale {
                    let o = Observation {
                        stale: true,
                        ..Observation::default()
                    };
                    self.step(si, &o, None);
                }
            }
        }
    }

    /// One observation for one alarm; `latest` is the report behind it (none for a
    /// stale stream), whose evidence is stored with a transition.
    fn step(&mut self, si: usize, o: &Observation, latest: Option<&Latest>) {
        let slot = &mut self.slots[si];
        let (raw, value) = slot.rule.raw_level(o, slot.state.level);
        let Some(tr) = slot.state.step(raw, &slot.rule.spec.timing()) else {
            return;
        };
        // Formed only for a transition: most reports change nothing.
        let ev = latest.map(evidence);
        let now = latest.map_or_else(|| (self.clock)(), |l| l.report.time_unix_ms as i64);
        let message = match &slot.rule.spec.kind {
            RuleKind::Sensor if tr.to == Level::SensorFault => {
                format!(
                    "sensor fault on {}: {}",
                    slot.view.channel,
                    Rule::sensor_reason(o)
                )
            }
            RuleKind::Verdict { min_similarity, .. } => format!(
                "{} on {}: verdict {} (strength {}){}",
                tr.to.name(),
                slot.view.channel,
                o.verdict_class.id(),
                ["none", "weak", "clear", "strong"][usize::from(o.verdict_strength.min(3))],
                match (&o.match_class, min_similarity) {
                    (Some(c), _) => {
                        format!("; signature match {} {:.2}", c.id(), o.match_similarity)
                    }
                    (None, Some(_)) => "; no signature match, so the verdict alone".into(),
                    (None, None) => String::new(),
                }
            ),
            _ if value.is_finite() => format!(
                "{} on {}: {} reads {value:.3}",
                tr.to.name(),
                slot.view.channel,
                slot.rule.spec.name
            ),
            _ => format!("{} on {}", tr.to.name(), slot.view.channel),
        };
        slot.view.level = tr.to;
        slot.view.acked = slot.state.acked;
        slot.view.since_ms = now;
        slot.view.message = message.clone();
        let labels = ChannelLabels {
            machine: slot.view.machine.clone(),
            bearing: slot.view.bearing.clone(),
        };
        let body = json!({
            "type": "alarm.transition",
            "timestamp": super::notify::rfc3339(now),
            "data": {
                "alarm_id": slot.view.id,
                "channel": slot.view.channel,
                "machine": slot.view.machine,
                "bearing": slot.view.bearing,
                "rule": slot.view.rule,
                "from": tr.from,
                "to": tr.to,
                "value": value.is_finite().then_some(value),
                "message": message,
                "time_ms": now,
                "evidence": ev,
            }
        });
        let mut outbox: Vec<(String, Value)> = self
            .sinks
            .iter()
            .map(|s| (s.clone(), body.clone()))
            .collect();
        if let Some(lease) = self.lease {
            let mut alerts = Vec::new();
            if tr.from != Level::Ok {
                alerts.push(am_alert(
                    &slot.view.channel,
                    AlertRule {
                        name: &slot.view.rule,
                        kind: slot.rule.spec.kind.name(),
                    },
                    tr.from.name(),
                    &labels,
                    &message,
                    now,
                    now,
                ));
            }
            if tr.to != Level::Ok {
                alerts.push(am_alert(
                    &slot.view.channel,
                    AlertRule {
                        name: &slot.view.rule,
                        kind: slot.rule.spec.kind.name(),
                    },
                    tr.to.name(),
                    &labels,
                    &message,
                    now,
                    now.saturating_add(super::notify::millis(lease)),
                ));
            }
            outbox.push((ALERTMANAGER.into(), Value::Array(alerts)));
        }
        info!(channel = %slot.view.channel, rule = %slot.view.rule, from = tr.from.name(), to = tr.to.name(), "{message}");
        self.pending.push(NewTransition {
            channel: slot.view.channel.clone(),
            rule: slot.view.rule.clone(),
            from: tr.from.name().into(),
            to: tr.to.name().into(),
            acked: slot.state.acked,
            value: value.is_finite().then_some(value),
            message,
            evidence: ev.unwrap_or(Value::Null),
            time_ms: now,
            outbox,
        });
        (self.hook)(&slot.view, true);
    }

    fn flush(&mut self) {
        if self.pending.is_empty() {
            return;
        }
        match self.store.commit(&self.pending) {
            Ok(ids) => {
                self.shared
                    .transitions
                    .fetch_add(ids.len() as u64, Ordering::Relaxed);
                self.pending.clear();
                self.wake.notify_one();
            }
            Err(e) => {
                self.shared.store_errors.fetch_add(1, Ordering::Relaxed);
                warn!("alarm transitions not yet stored (retrying): {e}");
            }
        }
        self.publish();
    }

    fn publish(&self) {
        *self.shared.alarms.lock().unwrap_or_else(|p| p.into_inner()) =
            self.slots.iter().map(Slot::published).collect();
    }

    fn ack(&mut self, id: i64, who: &str) -> Result<Option<AlarmView>, String> {
        let Some(slot) = self.slots.iter_mut().find(|s| s.view.id == id) else {
            return Ok(None);
        };
        self.store
            .acknowledge(id, who, (self.clock)())
            .map_err(|e| e.to_string())?;
        slot.state.acknowledge();
        slot.view.acked = slot.state.acked;
        let v = slot.view.clone();
        info!(alarm = id, channel = %v.channel, rule = %v.rule, who, "acknowledged");
        self.publish();
        Ok(Some(v))
    }

    fn reset(&mut self, ci: usize, who: &str) -> Result<usize, String> {
        let c = self.channels.get(ci).ok_or("no such channel")?.clone();
        self.store
            .record_baseline_reset(&c.id, who, (self.clock)())
            .map_err(|e| e.to_string())?;
        let mut n = 0;
        for s in self.slots.iter_mut().filter(|s| s.channel == ci) {
            if matches!(
                s.rule.spec.kind,
                RuleKind::Baseline { .. } | RuleKind::Early(_) | RuleKind::Trend(_)
            ) {
                s.rule.baseline = Default::default();
                s.rule.early = Default::default();
                s.rule.trend = Default::default();
                n += 1;
            }
        }
        info!(channel = %c.id, who, rules = n, "baselines reset");
        Ok(n)
    }
}

/// The alarm engine driven on the caller's thread, one report at a time and none
/// dropped: the engine of the daemon (the same rules, state machine, evidence, store
/// and outbox rows) without its queue and its thread, for `rotorwatch replay`.
pub struct InlineEngine {
    engine: Engine,
}

impl std::fmt::Debug for InlineEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InlineEngine").finish_non_exhaustive()
    }
}

impl InlineEngine {
    /// Restores the alarms from `store`; `clock` dates what no window dates.
    ///
    /// # Errors
    /// A database failure while restoring.
    pub fn new(
        store: Store,
        specs: Vec<RuleSpec>,
        channels: Arc<Vec<Arc<Channel>>>,
        streams: Vec<Arc<IngestStats>>,
        outlets: Outlets,
        hook: TransitionHook,
        clock: Clock,
    ) -> Result<InlineEngine, StoreError> {
        Ok(InlineEngine {
            engine: build(store, specs, channels, streams, outlets, hook, clock)?,
        })
    }

    /// Runs every rule of the report's channel on it.
    pub fn report(&mut self, latest: &Latest) {
        self.engine.on_report(latest);
    }

    /// Commits the transitions so far (a failed commit is kept and retried by the next).
    pub fn flush(&mut self) {
        self.engine.flush();
    }

    /// Transitions not yet committed.
    pub fn pending(&self) -> usize {
        self.engine.pending.len()
    }

    /// Every alarm as the API would show it now.
    pub fn alarms(&self) -> Vec<AlarmView> {
        self.engine.slots.iter().map(|s| s.view.clone()).collect()
    }

    /// The shared counters (transitions committed, store errors).
    pub fn shared(&self) -> &Arc<AlarmShared> {
        &self.engine.shared
    }
}

/// The channel labels of every channel, for Alertmanager.
pub fn labels(channels: &[Arc<Channel>]) -> HashMap<String, ChannelLabels> {
    channels
        .iter()
        .map(|c| {
            (
                c.id.clone(),
                ChannelLabels {
                    machine: c.machine.clone(),
                    bearing: c.bearing_name.clone(),
                },
            )
        })
        .collect()
}
