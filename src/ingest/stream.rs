//! The ingest thread of one stream: it sleeps in an iceoryx2 WaitSet on the stream's
//! `ready` event (with a tick for the stale check and the shutdown signal), validates every
//! frame, follows the sequence numbers (gaps, publisher restarts), de-interleaves the good
//! frames into per-channel ring buffers, and counts everything in plain atomics that the
//! caller reads ([`IngestStats`]). No metrics crate here: the caller exports what it reads.

use super::frame::{
    ChannelRing, FrameHeader, Ownership, Reject, SeqEvent, SeqTracker, StreamSpec, deinterleave,
    validate,
};
use super::shm::{FrameSubscriber, ShmError};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the ingest of one stream needs.
#[derive(Debug, Clone)]
pub struct IngestConfig {
    /// Stream name (service `rotorwatch/<stream>`).
    pub stream: String,
    /// What a frame must look like.
    pub spec: StreamSpec,
    /// Per channel, the factor from the published unit to m/s² (1 for m/s², 9.80665 for g).
    pub scale_to_mps2: Vec<f32>,
    /// Samples kept per channel.
    pub ring_capacity: usize,
    /// A stream with no good frame for this long is stale.
    pub stale_after: Duration,
    /// True: iceoryx2 catches SIGINT/SIGTERM and the thread ends on them (a command-line
    /// tool); false: the caller handles signals and calls [`Ingest::stop`] (the daemon).
    pub own_signals: bool,
    /// A burst stream: a frame without burst flags outside a burst is a burst by itself
    /// (the flags are followed on every stream; see the frame module).
    pub burst: bool,
}

/// Counters of one stream, updated by the ingest thread, read by anyone.
#[derive(Debug, Default)]
pub struct IngestStats {
    /// Frames accepted.
    pub frames: AtomicU64,
    /// Samples per channel accepted.
    pub samples_per_channel: AtomicU64,
    /// Frames rejected, by [`Reject::index`].
    pub rejected: [AtomicU64; Reject::ALL.len()],
    /// Frames that never arrived (from the `seq` gaps).
    pub missed_frames: AtomicU64,
    /// Gaps seen (each of one or more frames).
    pub gaps: AtomicU64,
    /// Publisher restarts seen.
    pub restarts: AtomicU64,
    /// True while the stream is stale.
    pub stale: AtomicBool,
    /// Times the stream went stale.
    pub stale_events: AtomicU64,
    /// Times it came back.
    pub recoveries: AtomicU64,
    /// `seq` of the last good frame (`u64::MAX` before the first).
    pub last_seq: AtomicU64,
    /// Sample rate of the stream, f64 bits: the configured one, else the first good frame's (0 before).
    pub sample_rate_bits: AtomicU64,
    /// Tachometer speed of the last frame that carried one, f64 bits (0: none).
    pub shaft_speed_bits: AtomicU64,
    /// Transport errors while receiving.
    pub receive_errors: AtomicU64,
    /// When the last good frame arrived, nanoseconds of [`monotonic_ns`] (0: none yet).
    pub last_frame_at_ns: AtomicU64,
    /// Bursts completed (stored before `burst_end` and `burst_len` are read: load it
    /// with `Acquire`).
    pub bursts: AtomicU64,
    /// Stream sample index just past the last completed burst.
    pub burst_end: AtomicU64,
    /// Samples per channel of the last completed burst.
    pub burst_len: AtomicU64,
    /// Burst id of the last completed burst.
    pub burst_id: AtomicU64,
}

/// Nanoseconds since the first call in this process, on the monotonic clock: the time
/// base of [`IngestStats::last_frame_at_ns`] and of the daemon's latency figures.
pub fn monotonic_ns() -> u64 {
    static EPOCH: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    let e = *EPOCH.get_or_init(Instant::now);
    // At least 1, so that 0 keeps meaning "never".
    (e.elapsed().as_nanos() as u64).max(1)
}

/// A plain copy of [`IngestStats`], for printing.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StatsSnapshot {
    /// Stream name.
    pub stream: String,
    /// Frames accepted.
    pub frames: u64,
    /// Samples per channel accepted.
    pub samples_per_channel: u64,
    /// Frames rejected, by reason name.
    pub rejected: std::collections::BTreeMap<&'static str, u64>,
    /// Sum of `rejected`.
    pub rejected_total: u64,
    /// Frames that never arrived.
    pub missed_frames: u64,
    /// Gaps seen.
    pub gaps: u64,
    /// Publisher restarts.
    pub restarts: u64,
    /// Stale now.
    pub stale: bool,
    /// Times it went stale.
    pub stale_events: u64,
    /// Times it recovered.
    pub recoveries: u64,
    /// `seq` of the last good frame.
    pub last_seq: Option<u64>,
    /// Sample rate, Hz.
    pub sample_rate_hz: Option<f64>,
    /// Last tachometer speed, Hz.
    pub shaft_speed_hz: Option<f64>,
    /// Transport errors.
    pub receive_errors: u64,
}

impl IngestStats {
    /// Counters at zero, before the first frame.
    pub fn new() -> Self {
        let s = IngestStats::default();
        s.last_seq.store(u64::MAX, Ordering::Relaxed);
        s
    }

    /// Frames rejected for `r`.
    pub fn rejected(&self, r: Reject) -> u64 {
        self.rejected[r.index()].load(Ordering::Relaxed)
    }

    /// A copy of every counter.
    pub fn snapshot(&self, stream: &str) -> StatsSnapshot {
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let f = |a: &AtomicU64| {
            let b = get(a);
            (b != 0).then(|| f64::from_bits(b))
        };
        let rejected: std::collections::BTreeMap<_, _> = Reject::ALL
            .iter()
            .map(|r| (r.name(), self.rejected(*r)))
            .collect();
        StatsSnapshot {
            stream: stream.to_string(),
            frames: get(&self.frames),
            samples_per_channel: get(&self.samples_per_channel),
            rejected_total: rejected.values().sum(),
            rejected,
            missed_frames: get(&self.missed_frames),
            gaps: get(&self.gaps),
            restarts: get(&self.restarts),
            stale: self.stale.load(Ordering::Relaxed),
            stale_events: get(&self.stale_events),
            recoveries: get(&self.recoveries),
            last_seq: Some(get(&self.last_seq)).filter(|s| *s != u64::MAX),
            sample_rate_hz: f(&self.sample_rate_bits),
            shaft_speed_hz: f(&self.shaft_speed_bits),
            receive_errors: get(&self.receive_errors),
        }
    }
}

/// Why the ingest could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    /// The config cannot work.
    #[error("stream {stream}: {message}")]
    Config {
        /// Stream name.
        stream: String,
        /// What is wrong.
        message: String,
    },
    /// The transport failed.
    #[error("stream {stream}: {source}")]
    Shm {
        /// Stream name.
        stream: String,
        /// The failure.
        source: ShmError,
    },
    /// The thread panicked.
    #[error("stream {0}: the ingest thread panicked")]
    Panicked(String),
}

/// A running ingest thread. Dropping it stops and joins the thread too, discarding its
/// result; [`Ingest::stop`] returns it.
#[derive(Debug)]
pub struct Ingest {
    stream: String,
    stats: Arc<IngestStats>,
    rings: Arc<Mutex<Vec<ChannelRing>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), IngestError>>>,
}

/// Frames handled per wake-up before the shutdown flag and staleness are looked at again.
const DRAIN_BATCH: usize = 1024;

impl Ingest {
    /// Starts the thread and returns once its subscriber exists, so that a publisher
    /// started afterwards finds it.
    ///
    /// # Errors
    /// [`IngestError::Config`] for an impossible config; [`IngestError::Shm`] when the
    /// subscriber cannot be created.
    pub fn start(cfg: IngestConfig) -> Result<Ingest, IngestError> {
        let bad = |message: String| IngestError::Config {
            stream: cfg.stream.clone(),
            message,
        };
        if cfg.spec.channel_count == 0 {
            return Err(bad("a stream needs at least one channel".into()));
        }
        if cfg.scale_to_mps2.len() != cfg.spec.channel_count as usize {
            return Err(bad(format!(
                "{} scale factors for {} channels",
                cfg.scale_to_mps2.len(),
                cfg.spec.channel_count
            )));
        }
        if cfg.ring_capacity == 0 || cfg.spec.max_samples_per_channel == 0 {
            return Err(bad("ring capacity and frame size must be positive".into()));
        }
        if let Some(r) = cfg.spec.sample_rate_hz
            && !(r.is_finite() && r > 0.0)
        {
            return Err(bad(format!("sample rate {r} Hz")));
        }
        let stats = Arc::new(IngestStats::new());
        if let Some(r) = cfg.spec.sample_rate_hz {
            stats.sample_rate_bits.store(r.to_bits(), Ordering::Relaxed);
        }
        let rings = Arc::new(Mutex::new(
            (0..cfg.spec.channel_count)
                .map(|_| ChannelRing::new(cfg.ring_capacity))
                .collect(),
        ));
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel();
        let stream = cfg.stream.clone();
        let thread = {
            let (stats, rings, stop) = (stats.clone(), rings.clone(), stop.clone());
            std::thread::Builder::new()
                .name(format!("ingest-{}", cfg.stream))
                .spawn(move || run(cfg, &stats, &rings, &stop, tx))
                .map_err(|e| IngestError::Config {
                    stream: stream.clone(),
                    message: format!("cannot spawn the ingest thread: {e}"),
                })?
        };
        match rx.recv() {
            Ok(Ok(())) => Ok(Ingest {
                stream,
                stats,
                rings,
                stop,
                thread: Some(thread),
            }),
            Ok(Err(source)) => {
                let _ = thread.join();
                Err(IngestError::Shm { stream, source })
            }
            Err(_) => Err(match thread.join() {
                Ok(Err(e)) => e,
                _ => IngestError::Panicked(stream),
            }),
        }
    }

    /// The stream name.
    pub fn stream(&self) -> &str {
        &self.stream
    }

    /// The live counters.
    pub fn stats(&self) -> &IngestStats {
        &self.stats
    }

    /// The live counters, shared.
    pub fn stats_arc(&self) -> Arc<IngestStats> {
        self.stats.clone()
    }

    /// The per-channel rings, shared.
    pub fn rings_arc(&self) -> Arc<Mutex<Vec<ChannelRing>>> {
        self.rings.clone()
    }

    /// A copy of the counters.
    pub fn snapshot(&self) -> StatsSnapshot {
        self.stats.snapshot(&self.stream)
    }

    /// Copies the `out.len()` samples (m/s²) of `channel` that end just before stream index
    /// `end`; `None` when the ring no longer holds them all.
    pub fn copy_ending_at(&self, channel: usize, end: u64, out: &mut [f32]) -> Option<u64> {
        let rings = self.rings.lock().unwrap_or_else(|p| p.into_inner());
        rings.get(channel)?.copy_ending_at(end, out)
    }

    /// Copies the newest `out.len()` samples (m/s²) of `channel`; returns the stream sample
    /// index of `out[0]` counted over accepted frames, or `None` when the ring does not hold
    /// that many or there is no such channel.
    pub fn copy_latest(&self, channel: usize, out: &mut [f32]) -> Option<u64> {
        let rings = self.rings.lock().unwrap_or_else(|p| p.into_inner());
        rings.get(channel)?.copy_latest(out)
    }

    /// True when the thread has ended (a termination signal, or an error).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Signals the thread to stop, joins it and returns the final counters.
    ///
    /// # Errors
    /// The error that ended the thread, if any.
    pub fn stop(mut self) -> Result<StatsSnapshot, IngestError> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            match t.join() {
                Ok(r) => r?,
                Err(_) => return Err(IngestError::Panicked(self.stream.clone())),
            }
        }
        Ok(self.snapshot())
    }
}

impl Drop for Ingest {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The per-stream state of the thread.
struct State<'a> {
    cfg: &'a IngestConfig,
    stats: &'a IngestStats,
    rings: &'a Mutex<Vec<ChannelRing>>,
    seq: SeqTracker,
    owner: Ownership,
    rate_hz: Option<f64>,
    last_good: Instant,
    /// The burst being received: its first stream sample index and id.
    open_burst: Option<(u64, u32)>,
}

/// Shortest silence of a stream's publisher before another may take the stream over.
const TAKEOVER_FLOOR: Duration = Duration::from_millis(50);

impl State<'_> {
    /// Ends the open burst just before stream index `end`.
    fn close_burst(&mut self, end: u64) {
        let s = self.stats;
        if let Some((start, id)) = self.open_burst.take()
            && end > start
        {
            s.burst_end.store(end, Ordering::Relaxed);
            s.burst_len.store(end - start, Ordering::Relaxed);
            s.burst_id.store(u64::from(id), Ordering::Relaxed);
            s.bursts.fetch_add(1, Ordering::Release);
        }
    }

    /// Follows the burst flags of an accepted frame of `n` samples that starts at stream
    /// index `before`.
    fn track_burst(&mut self, h: &FrameHeader, before: u64, n: u64) {
        use super::frame::{FLAG_BURST_END, FLAG_BURST_START};
        let (start, end) = (
            h.flags & FLAG_BURST_START != 0,
            h.flags & FLAG_BURST_END != 0,
        );
        let mut lone = false;
        if start {
            self.close_burst(before);
            self.open_burst = Some((before, h.burst_id()));
        } else if self.open_burst.is_none() && (end || self.cfg.burst) {
            // An end without its start (the start frame was lost or rejected), or a frame of
            // a burst stream whose publisher sets no flags: a burst from here.
            self.open_burst = Some((before, h.burst_id()));
            lone = !end;
        }
        if end || lone {
            self.close_burst(before + n);
        }
    }

    fn reject(&self, r: Reject) {
        self.stats.rejected[r.index()].fetch_add(1, Ordering::Relaxed);
    }

    fn on_frame(&mut self, h: &FrameHeader, payload: &[f32], origin: u128) {
        let s = self.stats;
        if h.version != super::frame::FRAME_ABI_VERSION {
            // Nothing else in the header can be trusted, not even `seq`.
            return self.reject(Reject::Version);
        }
        // A second publisher's frames are refused before its sequence can pass for a
        // restart of the first.
        let ceiling = self.cfg.stale_after.max(TAKEOVER_FLOOR);
        if let Err(r) = self.owner.admit(
            origin,
            monotonic_ns(),
            TAKEOVER_FLOOR.as_nanos() as u64,
            ceiling.as_nanos() as u64,
        ) {
            return self.reject(r);
        }
        // The sequence counts every frame that arrived, good or bad, so that a gap means
        // frames lost in transport only.
        match self.seq.observe(origin, h.seq) {
            Err(r) => return self.reject(r),
            Ok(SeqEvent::Gap { missed }) => {
                s.missed_frames.fetch_add(missed, Ordering::Relaxed);
                s.gaps.fetch_add(1, Ordering::Relaxed);
            }
            Ok(SeqEvent::Restart) => {
                s.restarts.fetch_add(1, Ordering::Relaxed);
            }
            Ok(SeqEvent::First | SeqEvent::Next) => {}
        }
        if let Err(r) = validate(h, payload, &self.cfg.spec, self.rate_hz) {
            return self.reject(r);
        }
        if self.rate_hz.is_none() {
            self.rate_hz = Some(h.sample_rate_hz);
            s.sample_rate_bits
                .store(h.sample_rate_hz.to_bits(), Ordering::Relaxed);
        }
        {
            let mut rings = self.rings.lock().unwrap_or_else(|p| p.into_inner());
            deinterleave(
                payload,
                h.samples_per_channel as usize,
                &mut rings,
                &self.cfg.scale_to_mps2,
            );
        }
        if let Some(v) = h.shaft_speed_hz() {
            s.shaft_speed_bits.store(v.to_bits(), Ordering::Relaxed);
        }
        s.last_seq.store(h.seq, Ordering::Relaxed);
        let before = s
            .samples_per_channel
            .fetch_add(u64::from(h.samples_per_channel), Ordering::Relaxed);
        self.track_burst(h, before, u64::from(h.samples_per_channel));
        s.frames.fetch_add(1, Ordering::Relaxed);
        s.last_frame_at_ns.store(monotonic_ns(), Ordering::Release);
        self.last_good = Instant::now();
        if s.stale.swap(false, Ordering::Relaxed) {
            s.recoveries.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Marks the stream stale when no good frame came for `stale_after`; returns true on
    /// the transition.
    fn check_stale(&self) -> bool {
        let s = self.stats;
        if self.last_good.elapsed() >= self.cfg.stale_after && !s.stale.load(Ordering::Relaxed) {
            s.stale.store(true, Ordering::Relaxed);
            s.stale_events.fetch_add(1, Ordering::Relaxed);
            return true;
        }
        false
    }
}

fn run(
    cfg: IngestConfig,
    stats: &IngestStats,
    rings: &Mutex<Vec<ChannelRing>>,
    stop: &AtomicBool,
    ready: mpsc::Sender<Result<(), ShmError>>,
) -> Result<(), IngestError> {
    let shm = |source| IngestError::Shm {
        stream: cfg.stream.clone(),
        source,
    };
    let setup = || -> Result<_, ShmError> {
        let sub = FrameSubscriber::new(&cfg.stream, cfg.own_signals)?;
        let ws = WaitSetBuilder::new()
            .signal_handling_mode(super::shm::signal_mode(cfg.own_signals))
            .create::<ipc::Service>()
            .map_err(|e| ShmError {
                context: "creating the WaitSet".into(),
                message: format!("{e:?}"),
            })?;
        Ok((sub, ws))
    };
    let (sub, ws) = match setup() {
        Ok(v) => v,
        Err(e) => {
            let _ = ready.send(Err(e));
            return Ok(());
        }
    };
    let attach = |e| ShmError {
        context: "attaching to the WaitSet".into(),
        message: format!("{e:?}"),
    };
    // The tick bounds how late a stop or a stale stream is noticed.
    let tick = (cfg.stale_after / 4).clamp(Duration::from_millis(5), Duration::from_millis(100));
    let guards = ws
        .attach_notification(sub.listener())
        .and_then(|g| ws.attach_interval(tick).map(|t| (g, t)));
    let _guards = match guards {
        Ok(g) => g,
        Err(e) => {
            let _ = ready.send(Err(attach(e)));
            return Ok(());
        }
    };
    let _ = ready.send(Ok(()));
    let mut st = State {
        cfg: &cfg,
        stats,
        rings,
        seq: SeqTracker::new(),
        owner: Ownership::new(),
        rate_hz: cfg.spec.sample_rate_hz,
        last_good: Instant::now(),
        open_burst: None,
    };
    while !stop.load(Ordering::Relaxed) {
        let r = ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, tick);
        sub.clear_notifications();
        // Drain whatever woke us, and on every tick too: a lost notification only delays.
        loop {
            match sub.drain(DRAIN_BATCH, |h, p, o| st.on_frame(h, p, o)) {
                Ok(n) if n == DRAIN_BATCH && !stop.load(Ordering::Relaxed) => continue,
                Ok(_) => break,
                Err(_) => {
                    stats.receive_errors.fetch_add(1, Ordering::Relaxed);
                    break;
                }
            }
        }
        if st.open_burst.is_some()
            && st.last_good.elapsed() >= Duration::from_millis(super::frame::BURST_IDLE_MS)
        {
            st.close_burst(stats.samples_per_channel.load(Ordering::Relaxed));
        }
        if st.check_stale() {
            // A publisher killed with -9 leaves its resources behind; free them so that
            // its successor finds room.
            sub.cleanup_dead_nodes();
        }
        match r {
            Ok(WaitSetRunResult::TerminationRequest) => break,
            Ok(_) => {}
            Err(e) => {
                return Err(shm(ShmError {
                    context: "waiting in the WaitSet".into(),
                    message: format!("{e:?}"),
                }));
            }
        }
    }
    // Leave no resources of publishers that died behind us.
    sub.cleanup_dead_nodes();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> IngestConfig {
        IngestConfig {
            stream: format!("unit-cfg-{}", std::process::id()),
            spec: StreamSpec {
                channel_count: 2,
                sample_rate_hz: None,
                max_samples_per_channel: 1024,
            },
            scale_to_mps2: vec![1.0, 1.0],
            ring_capacity: 4096,
            stale_after: Duration::from_secs(1),
            own_signals: true,
            burst: false,
        }
    }

    #[test]
    fn an_impossible_config_is_refused_before_any_transport() {
        let mut c = cfg();
        c.scale_to_mps2.pop();
        assert!(matches!(Ingest::start(c), Err(IngestError::Config { .. })));
        let mut c = cfg();
        c.spec.sample_rate_hz = Some(0.0);
        assert!(matches!(Ingest::start(c), Err(IngestError::Config { .. })));
        let mut c = cfg();
        c.ring_capacity = 0;
        assert!(matches!(Ingest::start(c), Err(IngestError::Config { .. })));
        let mut c = cfg();
        c.stream = "no spaces".into();
        assert!(matches!(Ingest::start(c), Err(IngestError::Shm { .. })));
    }

    #[test]
    fn a_fresh_snapshot_has_every_reason_at_zero() {
        let s = IngestStats::new().snapshot("x");
        assert_eq!(s.rejected.len(), Reject::ALL.len());
        assert_eq!(s.rejected_total, 0);
        assert_eq!(s.last_seq, None);
        assert_eq!(s.sample_rate_hz, None);
    }
}
