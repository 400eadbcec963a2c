//! The live analysis of every channel: one ingest thread per stream fills per-channel
//! rings; a scheduler thread notices when a channel has gathered a hop of new samples and
//! queues a window; a pool of analysis threads (plain OS threads, never the async runtime)
//! cuts the newest window from the ring, analyses it and publishes the report.
//!
//! A channel has at most one window queued or in work. When the pool falls behind, the
//! windows it cannot take are skipped and counted; the hot path never blocks on anybody.
//! Reports go to the latest-state store that the HTTP side reads (an `Arc` swapped under a
//! short lock) and to the [`ReportSink`]s (metrics, alarms).
//!
//! The raw spectrum is not formed per window: nobody reads a thousand channels' spectra
//! every hop, so [`ReadModel::raw_spectrum`] forms it when asked, from the newest window in
//! the channel's ring.

pub mod report;

use crate::bearing::{BearingGeometry, Catalogue};
use crate::config::{ServeConfig, SpeedSource};
use crate::diagnosis::{Analyzer, Settings, Speed, Window};
use crate::dsp::spectrum::amplitude_spectrum;
use crate::dsp::{FftEngine, Kurtogram};
use crate::ingest::frame::{ChannelRing, StreamSpec};
use crate::ingest::stream::{Ingest, IngestConfig, IngestError, IngestStats, monotonic_ns};
use crate::signatures::Library;
use report::{BandView, ChannelReport, SpectrumView, StatsView, VerdictView};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How often the scheduler looks at the rings.
pub const SCHEDULER_TICK: Duration = Duration::from_millis(2);

/// How long a continuous stream must be quiet before the samples that arrived after its
/// last window get a window of their own: a stream that ends between hops would
/// otherwise leave its last samples unanalysed. Longer than any live frame cadence, so a
/// running stream never gets an extra window.
pub const TAIL_IDLE: Duration = Duration::from_secs(2);

/// The report and envelope spectrum of a channel's latest window.
#[derive(Debug)]
pub struct Latest {
    /// The report.
    pub report: ChannelReport,
    /// Squared envelope spectrum of the verdict's band (absent without signal).
    pub envelope: Option<SpectrumView>,
}

/// A window that has waited longer than this since its last frame arrived (20 ms: beyond
/// the p90 latency of a daemon that keeps up, and under half the 50 ms budget of the
/// throughput target) is late: it reuses its channel's demodulation band even when a
/// refresh is due.
pub const LATE_NS: u64 = 20_000_000;

/// A kurtogram refresh is put off for at most this many refresh cycles
/// (`analysis.kurtogram_every` windows each); then it is made whatever the queue.
pub const MAX_DEFER: u32 = 4;

/// The ring of a stream: a window and a frame, or for a burst stream its longest burst
/// and a frame if that is more.
fn burst_ring(window: usize, s: &crate::config::StreamConfig) -> usize {
    let keep = match s.mode {
        crate::config::StreamMode::Burst => window.max(s.max_burst_samples as usize),
        crate::config::StreamMode::Continuous => window,
    };
    keep + s.max_frame_samples as usize
}

/// Why a due window was not analysed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Skip {
    /// The channel's previous window was still queued or in work.
    Busy,
    /// No shaft speed: a tachometer channel without fallback whose frames carry none.
    NoSpeed,
    /// No sample rate known yet.
    NoRate,
    /// A burst shorter than [`MIN_BURST`] samples.
    ShortBurst,
}

/// The shortest burst analysed, samples.
pub const MIN_BURST: usize = 256;

impl Skip {
    /// Every reason, in metric-label order.
    pub const ALL: [Skip; 4] = [Skip::Busy, Skip::NoSpeed, Skip::NoRate, Skip::ShortBurst];

    /// The metric label.
    pub fn name(self) -> &'static str {
        match self {
            Skip::Busy => "busy",
            Skip::NoSpeed => "no_speed",
            Skip::NoRate => "no_rate",
            Skip::ShortBurst => "short_burst",
        }
    }
}

/// One channel: its configuration, its latest report and its counters.
#[derive(Debug)]
pub struct Channel {
    /// Channel id.
    pub id: String,
    /// Machine.
    pub machine: String,
    /// Site, measurement point and direction (each may be empty).
    pub place: [String; 3],
    /// The published unit.
    pub unit: crate::config::Unit,
    /// Bearing name.
    pub bearing_name: String,
    /// Stream name.
    pub stream: String,
    /// Index of the stream in [`Monitor::streams`].
    pub stream_index: usize,
    /// Index of the channel in its stream's frames.
    pub index: usize,
    /// The bearing.
    pub bearing: BearingGeometry,
    /// Speed source.
    pub speed: SpeedSource,
    /// Fixed band, if any.
    pub band_hz: Option<[f64; 2]>,
    /// The latest window's results.
    latest: Mutex<Option<Arc<Latest>>>,
    /// Windows analysed.
    pub windows: AtomicU64,
    /// Windows skipped, by [`Skip::ALL`] position.
    pub skipped: [AtomicU64; Skip::ALL.len()],
    /// Stream sample count at which the next window is due.
    next_due: AtomicU64,
    /// Stream sample count at the end of the last window analysed (0 before the first).
    analysed_end: AtomicU64,
    /// A window is queued or in work.
    pending: AtomicBool,
    /// The kurtogram kept between windows.
    kept: Mutex<KeptKurtogram>,
    /// Where in the kurtogram's refresh cycle this channel starts: the channels refresh
    /// in different hops, so that no hop carries every channel's kurtogram at once.
    kurtogram_phase: u32,
    /// Kurtogram refreshes put off because the window was late (see [`LATE_NS`]).
    pub kurtogram_deferred: AtomicU64,
    /// The channel's stream is a burst stream: each burst is one block.
    pub burst: bool,
    /// Bursts of the stream this channel has taken (or skipped).
    bursts_seen: AtomicU64,
    /// Longest block of a burst, samples.
    max_burst: usize,
}

impl Channel {
    /// The latest window's results.
    pub fn latest(&self) -> Option<Arc<Latest>> {
        self.latest
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    fn skip(&self, why: Skip) {
        let i = Skip::ALL.iter().position(|s| *s == why).unwrap_or(0);
        self.skipped[i].fetch_add(1, Ordering::Relaxed);
    }

    /// Windows skipped for `why`.
    pub fn skipped(&self, why: Skip) -> u64 {
        let i = Skip::ALL.iter().position(|s| *s == why).unwrap_or(0);
        self.skipped[i].load(Ordering::Relaxed)
    }
}

/// A stream with its ingest.
#[derive(Debug)]
pub struct StreamHandle {
    /// Name.
    pub name: String,
    /// Channels in its frames.
    pub channel_count: u32,
    /// Its counters.
    pub stats: Arc<IngestStats>,
    /// Its per-channel rings (the ingest thread's, or a detached model's own).
    rings: Arc<Mutex<Vec<ChannelRing>>>,
    /// The ingest thread; none in a detached model.
    ingest: Option<Arc<Ingest>>,
}

impl StreamHandle {
    /// Copies the `out.len()` samples (m/s²) of `channel` that end just before stream index
    /// `end`; `None` when the ring no longer holds them all.
    pub fn copy_ending_at(&self, channel: usize, end: u64, out: &mut [f32]) -> Option<u64> {
        let rings = self.rings.lock().unwrap_or_else(|p| p.into_inner());
        rings.get(channel)?.copy_ending_at(end, out)
    }

    /// Copies the newest `out.len()` samples of `channel` (m/s²) into `out`; returns the
    /// stream sample index of `out[0]`, or `None` while the ring holds fewer (see
    /// [`ChannelRing::copy_latest`]).
    pub fn copy_latest(&self, channel: usize, out: &mut [f32]) -> Option<u64> {
        let rings = self.rings.lock().unwrap_or_else(|p| p.into_inner());
        rings.get(channel)?.copy_latest(out)
    }
}

/// Where reports go besides the latest-state store.
pub trait ReportSink: Send + Sync {
    /// Called on an analysis thread after each window; must not block.
    fn report(&self, channel: &Channel, latest: &Arc<Latest>);
}

/// No sink.
#[derive(Debug)]
pub struct NoSink;

impl ReportSink for NoSink {
    fn report(&self, _: &Channel, _: &Arc<Latest>) {}
}

#[derive(Debug, Clone, Copy)]
struct Job {
    channel: usize,
    /// When the frame that made the window due arrived ([`monotonic_ns`]).
    arrived_ns: u64,
    /// A burst's block: the stream index just past it and its length.
    burst: Option<(u64, usize)>,
}

#[derive(Debug, Default)]
struct Queue {
    jobs: Mutex<VecDeque<Job>>,
    ready: Condvar,
}

/// The running monitor.
pub struct Monitor {
    /// Channels, in config order.
    pub channels: Arc<Vec<Arc<Channel>>>,
    /// Streams, in config order.
    pub streams: Arc<Vec<StreamHandle>>,
    /// Window length, samples.
    pub window: usize,
    /// Hop, samples.
    pub hop: usize,
    stop_scheduler: Arc<AtomicBool>,
    stop_workers: Arc<AtomicBool>,
    queue: Arc<Queue>,
    scheduler: Option<JoinHandle<()>>,
    workers: Vec<JoinHandle<()>>,
    /// The signature library every report is matched against, or why there is none.
    pub library: LibrarySlot,
}

/// The signature library in force, replaceable while the daemon runs (the demo builds
/// its own after starting): each window takes the current one.
#[derive(Debug, Clone)]
pub struct LibrarySlot(Arc<std::sync::RwLock<Arc<Result<Library, String>>>>);

impl LibrarySlot {
    /// A slot holding `library`.
    pub fn new(library: Result<Library, String>) -> LibrarySlot {
        LibrarySlot(Arc::new(std::sync::RwLock::new(Arc::new(library))))
    }

    /// The library now in force.
    pub fn current(&self) -> Arc<Result<Library, String>> {
        self.0.read().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Puts `library` in force for the windows that follow.
    pub fn replace(&self, library: Result<Library, String>) {
        *self.0.write().unwrap_or_else(|p| p.into_inner()) = Arc::new(library);
    }
}

/// The library file of a configuration.
pub fn library_path(cfg: &ServeConfig) -> std::path::PathBuf {
    cfg.data_dir.join("signatures.json")
}

/// The signature library of `cfg` ([`library_path`]), checked against its
/// `[signatures]` table, or the reason it cannot be used (the verdict then stands on the
/// evidence alone).
///
/// The reason names files relative to `<data_dir>`, and the model by its key: it is shown
/// in every channel report, which anyone who can reach the API reads.
pub fn load_library(cfg: &ServeConfig) -> Result<Library, String> {
    let path = library_path(cfg);
    let dir = cfg.data_dir.display().to_string();
    let hide = |e: String| {
        if dir.is_empty() {
            e
        } else {
            e.replace(&dir, "<data_dir>")
        }
    };
    let lib = Library::load(&path).map_err(|e| hide(e.to_string()))?;
    let model = library_model(cfg).map_err(hide)?;
    lib.check_parameters(&cfg.signatures, &model).map_err(|e| {
        hide(format!(
            "{e}; rebuild it with `rotorwatch signatures build --config <this config>`"
        ))
    })?;
    Ok(lib)
}

/// The rotor model text of `cfg`'s `[signatures]` table: its `model` file, else the
/// shipped paper rig.
///
/// # Errors
/// The model file cannot be read.
pub fn library_model(cfg: &ServeConfig) -> Result<String, String> {
    match &cfg.signatures.model {
        None => Ok(crate::sim::params::PAPER_RIG.to_string()),
        Some(m) => std::fs::read_to_string(m)
            .map_err(|e| format!("reading signatures.model {}: {e}", m.display())),
    }
}

/// The monitor's latest state as its readers (the HTTP API, the metrics) see it: the
/// channels with their latest reports and counters, the streams' counters and rings, the
/// analysis queue. Clones share one state; nothing here starts or stops a thread.
#[derive(Debug, Clone)]
pub struct ReadModel {
    /// Channels, in config order.
    pub channels: Arc<Vec<Arc<Channel>>>,
    /// Streams, in config order.
    pub streams: Arc<Vec<StreamHandle>>,
    /// Window length, samples.
    pub window: usize,
    queue: Arc<Queue>,
    /// The analyser of a detached model, which analyses what it is fed on the caller's
    /// thread.
    detached: Option<Arc<Mutex<Detached>>>,
}

/// What a detached model analyses with.
struct Detached {
    analysis: WindowAnalysis,
}

impl std::fmt::Debug for Detached {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detached").finish_non_exhaustive()
    }
}

impl ReadModel {
    /// A model of `cfg`'s channels and streams with no transport and no threads: the
    /// samples come from [`ReadModel::feed`]. For the HTTP API's tests and for tools that
    /// serve recorded data.
    ///
    /// # Errors
    /// [`MonitorError::Config`] when a channel names a stream or bearing that does not
    /// exist.
    pub fn detached(cfg: &ServeConfig, catalogue: &Catalogue) -> Result<ReadModel, MonitorError> {
        let window = cfg.analysis.window;
        let streams: Vec<StreamHandle> = cfg
            .streams
            .iter()
            .map(|s| {
                let stats = IngestStats::new();
                if let Some(r) = s.sample_rate_hz {
                    stats.sample_rate_bits.store(r.to_bits(), Ordering::Relaxed);
                }
                StreamHandle {
                    name: s.name.clone(),
                    channel_count: s.channels,
                    stats: Arc::new(stats),
                    rings: Arc::new(Mutex::new(
                        (0..s.channels)
                            .map(|_| ChannelRing::new(window + s.max_frame_samples as usize))
                            .collect(),
                    )),
                    ingest: None,
                }
            })
            .collect();
        let channels = channels_of(cfg, catalogue)?;
        Ok(ReadModel {
            channels: Arc::new(channels),
            streams: Arc::new(streams),
            window,
            queue: Arc::new(Queue::default()),
            detached: Some(Arc::new(Mutex::new(Detached {
                analysis: WindowAnalysis::new(cfg, LibrarySlot::new(load_library(cfg))),
            }))),
        })
    }

    /// Feeds `samples` (m/s²) of channel `id` at `sample_rate_hz` into a detached model,
    /// counted as one frame of its stream, and analyses the newest window once the ring
    /// holds one, as an analysis thread would: returns the channel's new latest results.
    /// `None` for an unknown channel, a model that is not detached, or too few samples.
    pub fn feed(&self, id: &str, samples: &[f32], sample_rate_hz: f64) -> Option<Arc<Latest>> {
        let detached = self.detached.as_ref()?;
        let c = self.channel(id)?;
        let s = self.streams.get(c.stream_index)?;
        s.rings
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get_mut(c.index)?
            .push_scaled(samples, 1.0);
        let st = &s.stats;
        if st.sample_rate_bits.load(Ordering::Relaxed) == 0 {
            st.sample_rate_bits
                .store(sample_rate_hz.to_bits(), Ordering::Relaxed);
        }
        st.frames.fetch_add(1, Ordering::Relaxed);
        st.samples_per_channel
            .fetch_add(samples.len() as u64, Ordering::Relaxed);
        let arrived_ns = monotonic_ns();
        st.last_frame_at_ns.store(arrived_ns, Ordering::Release);
        let mut buf = vec![0f32; self.window];
        let first = s.copy_latest(c.index, &mut buf)?;
        let mut d = detached.lock().unwrap_or_else(|p| p.into_inner());
        let d = &mut *d;
        analyse_window(&mut d.analysis, s, c, &mut buf, first, arrived_ns)
    }

    /// The channel with id `id`.
    pub fn channel(&self, id: &str) -> Option<&Arc<Channel>> {
        self.channels.iter().find(|c| c.id == id)
    }

    /// True once every stream has delivered a good frame.
    pub fn ready(&self) -> bool {
        self.streams
            .iter()
            .all(|s| s.stats.frames.load(Ordering::Relaxed) > 0)
    }

    /// The raw spectrum (Hann, amplitude, peak-held as [`report::raw_view`] holds it) of
    /// the newest window of `c` in its ring, with the stream sample index of the window's
    /// first sample: formed on request, on the caller's thread (a window of 65,536
    /// samples takes about a millisecond). `None` until the ring holds a window and the
    /// stream's sample rate is known.
    pub fn raw_spectrum(&self, c: &Channel, fft: &mut FftEngine) -> Option<(SpectrumView, u64)> {
        let (amplitude, df, first) = self.raw_amplitude(c, fft)?;
        Some((report::raw_view(&amplitude, df), first))
    }

    /// The full-resolution Hann amplitude spectrum of the newest window of `c` in its
    /// ring: (bins, bin spacing in Hz, stream sample index of the window's first sample).
    pub fn raw_amplitude(&self, c: &Channel, fft: &mut FftEngine) -> Option<(Vec<f32>, f64, u64)> {
        let (x, fs, first) = self.latest_waveform(c)?;
        let amplitude = amplitude_spectrum(fft, &x);
        Some((amplitude, fs / x.len() as f64, first))
    }

    /// The newest window of `c` in its ring, in m/s²: (samples, sample rate in Hz,
    /// stream sample index of the first sample).
    pub fn latest_waveform(&self, c: &Channel) -> Option<(Vec<f32>, f64, u64)> {
        let s = self.streams.get(c.stream_index)?;
        let fs = s.stats.snapshot_rate()?;
        let mut x = vec![0f32; self.window];
        let first = s.copy_latest(c.index, &mut x)?;
        Some((x, fs, first))
    }

    /// Windows waiting for an analysis thread.
    pub fn queued(&self) -> usize {
        self.queue.jobs.lock().map_or(0, |q| q.len())
    }
}

/// The analysis settings of `cfg`.
fn settings(cfg: &ServeConfig) -> Settings {
    Settings {
        slip: cfg.analysis.slip,
        harmonics: cfg.analysis.harmonics,
        false_alarm: cfg.analysis.false_alarm,
        ..Settings::default()
    }
}

impl std::fmt::Debug for Monitor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Monitor")
            .field("channels", &self.channels.len())
            .field("streams", &self.streams.len())
            .field("workers", &self.workers.len())
            .finish_non_exhaustive()
    }
}

/// Why the monitor could not start.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    /// A stream's ingest could not start.
    #[error(transparent)]
    Ingest(#[from] IngestError),
    /// A thread could not be spawned.
    #[error("cannot spawn the {0} thread: {1}")]
    Spawn(String, std::io::Error),
    /// The configuration names something that does not exist (validation catches this).
    #[error("{0}")]
    Config(String),
}

/// What [`Monitor::shutdown`] did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ShutdownSummary {
    /// Windows analysed over the run.
    pub windows: u64,
    /// Windows still queued when the deadline passed (not analysed).
    pub abandoned: usize,
    /// Threads that did not end by the deadline.
    pub threads_left: usize,
    /// Errors of ingest threads.
    pub ingest_errors: Vec<String>,
}

/// The channels of `cfg`, in config order, each with its bearing from `catalogue` and its
/// stream's index in `cfg.streams`.
///
/// # Errors
/// [`MonitorError::Config`] when a channel names a stream or bearing that does not exist
/// (validation catches this first).
pub fn channels_of(
    cfg: &ServeConfig,
    catalogue: &Catalogue,
) -> Result<Vec<Arc<Channel>>, MonitorError> {
    let window = cfg.analysis.window;
    let hop = cfg.analysis.hop();
    let mut channels = Vec::with_capacity(cfg.channels.len());
    let mut ordinal: std::collections::HashMap<&str, u64> = Default::default();
    for c in &cfg.channels {
        // The channels of a stream take their windows at staggered phases of the hop,
        // so that a frame makes a few of them due, not all at once: the pool sees an
        // even load and a window waits for the ones before it only briefly.
        let in_stream = cfg.channels.iter().filter(|o| o.stream == c.stream).count() as u64;
        let k = ordinal.entry(c.stream.as_str()).or_insert(0);
        let phase = *k * hop as u64 / in_stream.max(1);
        *k += 1;
        let stream_index = cfg
            .streams
            .iter()
            .position(|s| s.name == c.stream)
            .ok_or_else(|| MonitorError::Config(format!("no stream {:?}", c.stream)))?;
        let bearing = catalogue
            .get(&c.bearing)
            .ok_or_else(|| MonitorError::Config(format!("no bearing {:?}", c.bearing)))?
            .clone();
        channels.push(Arc::new(Channel {
            id: c.id.clone(),
            machine: c.machine.clone(),
            place: [c.site.clone(), c.point.clone(), c.direction.clone()],
            unit: c.unit,
            bearing_name: c.bearing.clone(),
            stream: c.stream.clone(),
            stream_index,
            index: c.index as usize,
            bearing,
            speed: c.speed,
            band_hz: c.band_hz.or(cfg.analysis.band_hz),
            latest: Mutex::new(None),
            windows: AtomicU64::new(0),
            skipped: Default::default(),
            next_due: AtomicU64::new(window as u64 + phase),
            analysed_end: AtomicU64::new(0),
            pending: AtomicBool::new(false),
            kept: Mutex::new(KeptKurtogram::default()),
            kurtogram_phase: channels.len() as u32,
            kurtogram_deferred: AtomicU64::new(0),
            burst: cfg
                .stream(&c.stream)
                .is_some_and(|st| st.mode == crate::config::StreamMode::Burst),
            bursts_seen: AtomicU64::new(0),
            max_burst: cfg
                .stream(&c.stream)
                .map_or(window, |st| st.max_burst_samples as usize),
        }));
    }
    Ok(channels)
}

impl Monitor {
    /// Starts one ingest thread per stream, the scheduler and the analysis pool.
    ///
    /// # Errors
    /// [`MonitorError`] when a subscriber or a thread cannot be created.
    pub fn start(
        cfg: &ServeConfig,
        catalogue: &Catalogue,
        sink: Arc<dyn ReportSink>,
    ) -> Result<Monitor, MonitorError> {
        let window = cfg.analysis.window;
        let hop = cfg.analysis.hop();
        let mut streams = Vec::with_capacity(cfg.streams.len());
        for s in &cfg.streams {
            let mut scale = vec![1.0f32; s.channels as usize];
            for c in cfg.channels.iter().filter(|c| c.stream == s.name) {
                if let Some(v) = scale.get_mut(c.index as usize) {
                    *v = c.scale_to_mps2() as f32;
                }
            }
            let ingest = Ingest::start(IngestConfig {
                stream: s.name.clone(),
                spec: StreamSpec {
                    channel_count: s.channels,
                    sample_rate_hz: s.sample_rate_hz,
                    max_samples_per_channel: s.max_frame_samples,
                },
                scale_to_mps2: scale,
                ring_capacity: burst_ring(window, s),
                stale_after: Duration::from_millis(s.stale_after_ms()),
                own_signals: false,
                burst: s.mode == crate::config::StreamMode::Burst,
            })?;
            streams.push(StreamHandle {
                name: s.name.clone(),
                channel_count: s.channels,
                stats: ingest.stats_arc(),
                rings: ingest.rings_arc(),
                ingest: Some(Arc::new(ingest)),
            });
        }
        let channels = Arc::new(channels_of(cfg, catalogue)?);
        let streams = Arc::new(streams);
        let queue = Arc::new(Queue::default());
        let stop_scheduler = Arc::new(AtomicBool::new(false));
        let stop_workers = Arc::new(AtomicBool::new(false));
        let threads = if cfg.analysis.threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            cfg.analysis.threads
        };
        let library = LibrarySlot::new(load_library(cfg));
        let mut workers = Vec::with_capacity(threads);
        for i in 0..threads {
            let w = Worker {
                channels: channels.clone(),
                streams: streams.clone(),
                queue: queue.clone(),
                stop: stop_workers.clone(),
                sink: sink.clone(),
                analysis: WindowAnalysis::new(cfg, library.clone()),
                buf: vec![0.0; window],
                burst_buf: Vec::new(),
            };
            workers.push(
                std::thread::Builder::new()
                    .name(format!("analysis-{i}"))
                    .spawn(move || w.run())
                    .map_err(|e| MonitorError::Spawn("analysis".into(), e))?,
            );
        }
        let scheduler = {
            let (channels, streams, queue, stop) = (
                channels.clone(),
                streams.clone(),
                queue.clone(),
                stop_scheduler.clone(),
            );
            std::thread::Builder::new()
                .name("scheduler".into())
                .spawn(move || schedule(&channels, &streams, &queue, &stop, hop as u64))
                .map_err(|e| MonitorError::Spawn("scheduler".into(), e))?
        };
        Ok(Monitor {
            channels,
            streams,
            window,
            hop,
            stop_scheduler,
            stop_workers,
            queue,
            scheduler: Some(scheduler),
            workers,
            library,
        })
    }

    /// What readers see of the monitor: the channels, the streams and the queue, shared.
    pub fn read_model(&self) -> ReadModel {
        ReadModel {
            channels: self.channels.clone(),
            streams: self.streams.clone(),
            window: self.window,
            queue: self.queue.clone(),
            detached: None,
        }
    }

    /// The channel with id `id`.
    pub fn channel(&self, id: &str) -> Option<&Arc<Channel>> {
        self.channels.iter().find(|c| c.id == id)
    }

    /// Windows waiting for an analysis thread.
    pub fn queued(&self) -> usize {
        self.queue.jobs.lock().map_or(0, |q| q.len())
    }

    /// Stops in order: no new windows, the ingest threads, then the analysis threads once
    /// they have finished the windows already cut or queued; gives up on what is left
    /// at `deadline`.
    pub fn shutdown(mut self, deadline: Duration) -> ShutdownSummary {
        let until = Instant::now() + deadline;
        self.stop_scheduler.store(true, Ordering::Relaxed);
        if let Some(t) = self.scheduler.take() {
            let _ = t.join();
        }
        // Let the pool drain the queue, then stop it.
        while self.queued() > 0 && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        self.stop_workers.store(true, Ordering::Relaxed);
        self.queue.ready.notify_all();
        let abandoned = self.queued();
        let mut threads_left = 0;
        for t in self.workers.drain(..) {
            while !t.is_finished() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(2));
            }
            if t.is_finished() {
                let _ = t.join();
            } else {
                threads_left += 1;
            }
        }
        let mut ingest_errors = Vec::new();
        if let Some(streams) =
            Arc::into_inner(std::mem::replace(&mut self.streams, Arc::new(Vec::new())))
        {
            for s in streams {
                match s.ingest.map(Arc::into_inner) {
                    None => {}
                    Some(Some(ingest)) => {
                        if let Err(e) = ingest.stop() {
                            ingest_errors.push(e.to_string());
                        }
                    }
                    Some(None) => threads_left += 1,
                }
            }
        } else {
            threads_left += 1;
        }
        ShutdownSummary {
            windows: self
                .channels
                .iter()
                .map(|c| c.windows.load(Ordering::Relaxed))
                .sum(),
            abandoned,
            threads_left,
            ingest_errors,
        }
    }
}

impl Drop for Monitor {
    fn drop(&mut self) {
        self.stop_scheduler.store(true, Ordering::Relaxed);
        self.stop_workers.store(true, Ordering::Relaxed);
        self.queue.ready.notify_all();
    }
}

fn schedule(
    channels: &[Arc<Channel>],
    streams: &[StreamHandle],
    queue: &Queue,
    stop: &AtomicBool,
    hop: u64,
) {
    let mut by_stream: Vec<Vec<usize>> = vec![Vec::new(); streams.len()];
    for (i, c) in channels.iter().enumerate() {
        by_stream[c.stream_index].push(i);
    }
    while !stop.load(Ordering::Relaxed) {
        let mut new_jobs = Vec::new();
        // The clock is read at most once a tick, and only for a channel whose stream may
        // have gone quiet: nearly every channel is between hops on nearly every tick,
        // and thousands of clock reads every 2 ms would only say "not quiet" again.
        let mut now_ns = None;
        for (si, s) in streams.iter().enumerate() {
            // Arrival first: the samples it covers were counted before it was stored.
            let arrived_ns = s.stats.last_frame_at_ns.load(Ordering::Acquire);
            let written = s.stats.samples_per_channel.load(Ordering::Relaxed);
            for &ci in &by_stream[si] {
                let c = &channels[ci];
                if c.burst {
                    // A completed burst is due; one not yet taken when the next completes
                    // is skipped (the newest is analysed).
                    let done = s.stats.bursts.load(Ordering::Acquire);
                    let seen = c.bursts_seen.load(Ordering::Relaxed);
                    if done <= seen || c.pending.load(Ordering::Acquire) {
                        continue;
                    }
                    let end = s.stats.burst_end.load(Ordering::Relaxed);
                    let len = s.stats.burst_len.load(Ordering::Relaxed) as usize;
                    c.bursts_seen.store(done, Ordering::Relaxed);
                    for _ in seen + 1..done {
                        c.skip(Skip::Busy);
                    }
                    c.pending.store(true, Ordering::Release);
                    new_jobs.push(Job {
                        channel: ci,
                        arrived_ns,
                        burst: Some((end, len.min(c.max_burst))),
                    });
                    continue;
                }
                let due = c.next_due.load(Ordering::Relaxed);
                if c.pending.load(Ordering::Acquire) {
                    continue;
                }
                // A busy channel keeps its window due: the newest one is cut as soon as
                // the previous is done; a stream that went quiet between hops gets one
                // more window ending at its last sample.
                if written < due {
                    let end = c.analysed_end.load(Ordering::Relaxed);
                    if end == 0 || written <= end {
                        continue;
                    }
                    let now = *now_ns.get_or_insert_with(monotonic_ns);
                    if now.saturating_sub(arrived_ns) < TAIL_IDLE.as_nanos() as u64 {
                        continue;
                    }
                    c.pending.store(true, Ordering::Release);
                    // Due now, not when its last frame came: its latency is its own.
                    new_jobs.push(Job {
                        channel: ci,
                        arrived_ns: now,
                        burst: None,
                    });
                    continue;
                }
                // Every hop that passed is one window; all but the newest are skipped.
                let hops = (written - due) / hop + 1;
                c.next_due.store(due + hops * hop, Ordering::Relaxed);
                for _ in 1..hops {
                    c.skip(Skip::Busy);
                }
                c.pending.store(true, Ordering::Release);
                new_jobs.push(Job {
                    channel: ci,
                    arrived_ns,
                    burst: None,
                });
            }
        }
        if !new_jobs.is_empty() {
            let mut q = queue.jobs.lock().unwrap_or_else(|p| p.into_inner());
            q.extend(new_jobs);
            drop(q);
            queue.ready.notify_all();
        }
        std::thread::sleep(SCHEDULER_TICK);
    }
}

struct Worker {
    channels: Arc<Vec<Arc<Channel>>>,
    streams: Arc<Vec<StreamHandle>>,
    queue: Arc<Queue>,
    stop: Arc<AtomicBool>,
    sink: Arc<dyn ReportSink>,
    analysis: WindowAnalysis,
    buf: Vec<f32>,
    /// The block of a burst (its length varies).
    burst_buf: Vec<f32>,
}

impl Worker {
    fn run(mut self) {
        loop {
            let job = {
                let mut q = self.queue.jobs.lock().unwrap_or_else(|p| p.into_inner());
                loop {
                    if let Some(j) = q.pop_front() {
                        break Some(j);
                    }
                    if self.stop.load(Ordering::Relaxed) {
                        break None;
                    }
                    q = self
                        .queue
                        .ready
                        .wait_timeout(q, Duration::from_millis(50))
                        .unwrap_or_else(|p| p.into_inner())
                        .0;
                }
            };
            let Some(job) = job else { return };
            let c = self.channels[job.channel].clone();
            self.window(&c, job);
            c.pending.store(false, Ordering::Release);
        }
    }

    fn window(&mut self, c: &Channel, job: Job) {
        let s = &self.streams[c.stream_index];
        let Some((end, len)) = job.burst else {
            let Some(first) = s.copy_latest(c.index, &mut self.buf) else {
                return;
            };
            c.analysed_end
                .store(first + self.buf.len() as u64, Ordering::Relaxed);
            if let Some(latest) = analyse_window(
                &mut self.analysis,
                s,
                c,
                &mut self.buf,
                first,
                job.arrived_ns,
            ) {
                self.sink.report(c, &latest);
            }
            return;
        };
        if len < MIN_BURST {
            return c.skip(Skip::ShortBurst);
        }
        let mut buf = std::mem::take(&mut self.burst_buf);
        buf.resize(len, 0.0);
        match s.copy_ending_at(c.index, end, &mut buf) {
            Some(first) => {
                if let Some(latest) =
                    analyse_window(&mut self.analysis, s, c, &mut buf, first, job.arrived_ns)
                {
                    self.sink.report(c, &latest);
                }
            }
            // Overwritten before its turn came: the pool is far behind.
            None => c.skip(Skip::Busy),
        }
        self.burst_buf = buf;
    }
}

/// One block of a channel, as the analysis takes it: the samples come separately.
#[derive(Debug, Clone, Copy)]
pub struct Block {
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Stream sample index of the block's first sample.
    pub first_sample_index: u64,
    /// The block's time, ms since the epoch: the wall clock live, the recording's clock
    /// in a replay. The report, its alarms and its history rows carry it.
    pub time_unix_ms: u64,
    /// The stream's shaft speed (tachometer), Hz, if it carries one.
    pub shaft_speed_hz: Option<f64>,
    /// When the frame that completed it arrived ([`monotonic_ns`]); `None` in a replay,
    /// where no window is ever late and the latency is zero.
    pub arrived_ns: Option<u64>,
    /// When its analysis began (for the report's processing time).
    pub started: Instant,
}

/// The kurtogram a channel keeps between windows (see [`kurtogram_plan`]).
#[derive(Debug, Default)]
struct KeptKurtogram {
    /// The last kurtogram computed, `None` before the first.
    kurtogram: Option<Kurtogram>,
    /// Windows analysed since it was computed.
    age_windows: u32,
}

/// The analysis of one window of one channel, as every analysis thread of the daemon
/// makes it and as `rotorwatch replay` makes it: the speed by the channel's source, the
/// kurtogram kept between windows, the verdict, the signature match, and the report
/// stored as the channel's latest.
pub struct WindowAnalysis {
    analyzer: Analyzer,
    library: LibrarySlot,
    kurtogram_every: u32,
}

impl std::fmt::Debug for WindowAnalysis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WindowAnalysis")
            .field("kurtogram_every", &self.kurtogram_every)
            .finish_non_exhaustive()
    }
}

impl WindowAnalysis {
    /// The analysis that `cfg` asks for, matching against `library`.
    pub fn new(cfg: &ServeConfig, library: LibrarySlot) -> WindowAnalysis {
        WindowAnalysis {
            analyzer: Analyzer::new(settings(cfg)),
            library,
            kurtogram_every: cfg.analysis.kurtogram_every.max(1),
        }
    }

    /// Analyses `buf` (the block's samples in m/s², used as scratch) as window of `c`;
    /// stores the report as the channel's latest and returns it.
    ///
    /// # Errors
    /// The [`Skip`] reason when the window cannot be analysed (no shaft speed).
    pub fn analyse(
        &mut self,
        c: &Channel,
        buf: &mut [f32],
        block: &Block,
    ) -> Result<Arc<Latest>, Skip> {
        let fs = block.sample_rate_hz;
        let (speed, source) = match c.speed {
            SpeedSource::Fixed { rpm } => (Speed::Known(rpm / 60.0), "fixed"),
            SpeedSource::Tachometer { fallback_rpm } => match block.shaft_speed_hz {
                Some(hz) => (Speed::Known(hz), "tachometer"),
                None => match fallback_rpm {
                    Some(rpm) => (Speed::Known(rpm / 60.0), "tachometer_fallback"),
                    None => return Err(Skip::NoSpeed),
                },
            },
            SpeedSource::Estimate {
                nominal_rpm,
                tolerance,
            } => (
                Speed::Estimate {
                    nominal_hz: nominal_rpm / 60.0,
                    tolerance,
                },
                "estimated",
            ),
        };
        let mut kept = c.kept.lock().unwrap_or_else(|p| p.into_inner());
        let late = block
            .arrived_ns
            .is_some_and(|a| monotonic_ns().saturating_sub(a) > LATE_NS);
        let plan = kurtogram_plan(kept.age_windows, self.kurtogram_every, late);
        let reuse = kept
            .kurtogram
            .as_ref()
            .filter(|_| plan != KurtogramPlan::Refresh);
        let reused = reuse.is_some();
        if reused && plan == KurtogramPlan::Defer {
            c.kurtogram_deferred.fetch_add(1, Ordering::Relaxed);
        }
        // The window's buffer is refilled before the next window: the analysis may use
        // it as its transform buffer rather than copy it.
        let window_samples = buf.len();
        let r = self.analyzer.analyze(
            Window::consuming(buf, fs, speed, &c.bearing)
                .reusing(reuse)
                .band(c.band_hz.map(|b| (b[0], b[1]))),
        );
        if reused {
            kept.age_windows += 1;
        } else {
            // The first kurtogram of a channel is kept for a share of the cycle that
            // depends on the channel, the later ones for the whole cycle: refreshes are
            // spread evenly over the hops (a kurtogram window costs about three others).
            let age = if kept.kurtogram.is_none() {
                1 + c.kurtogram_phase % self.kurtogram_every
            } else {
                1
            };
            *kept = KeptKurtogram {
                kurtogram: r.kurtogram.clone(),
                age_windows: age,
            };
        }
        drop(kept);
        let source = if r.nominal_speed_used {
            "nominal"
        } else {
            source
        };
        let envelope = r.chosen_band().map(|b| report::envelope_view(&b.ses));
        let band = r.chosen_band().map(|b| BandView {
            role: b.role,
            lo_hz: b.ses.band.lo_hz,
            hi_hz: b.ses.band.hi_hz,
            level: b.ses.band.level,
            spectral_kurtosis: b.ses.kurtosis,
            kurtogram_reused: reused,
        });
        let window_number = c.windows.fetch_add(1, Ordering::Relaxed) + 1;
        let processing = block.started.elapsed();
        let report = ChannelReport {
            channel: c.id.clone(),
            machine: c.machine.clone(),
            bearing: c.bearing_name.clone(),
            stream: c.stream.clone(),
            window_number,
            time_unix_ms: block.time_unix_ms,
            first_sample_index: block.first_sample_index,
            window_samples,
            sample_rate_hz: fs,
            shaft_hz: r.shaft_hz,
            shaft_rpm: r.shaft_hz * 60.0,
            speed_source: source,
            speed_note: r.speed_note.clone(),
            defect_frequencies_hz: r.frequencies,
            stats: StatsView {
                rms_mps2: r.stats.rms,
                peak_mps2: r.stats.peak,
                crest_factor: r.stats.crest,
                kurtosis: r.stats.kurtosis,
                velocity_rms_mps: r.velocity_rms_unit_s,
                velocity_rms_mm_s: r.velocity_rms_unit_s * 1e3,
                clipped_samples: r.stats.clipped,
            },
            band,
            line_threshold: r.line_threshold,
            lines: report::lines_view(&r),
            signature_match: report::MatchView::of(&self.library.current(), &c.bearing_name, &r),
            verdict: VerdictView {
                class: r.verdict.class,
                strength: r.verdict.strength,
                score: r.verdict.score,
                summary: r.verdict.summary(),
                reason: r.verdict.reason.clone(),
                evidence: r.verdict.evidence.clone(),
            },
            processing_ms: processing.as_secs_f64() * 1e3,
            latency_ms: block
                .arrived_ns
                .map_or(0.0, |a| monotonic_ns().saturating_sub(a) as f64 / 1e6),
        };
        let latest = Arc::new(Latest { report, envelope });
        *c.latest.lock().unwrap_or_else(|p| p.into_inner()) = Some(latest.clone());
        Ok(latest)
    }
}

/// Analyses the window in `buf` (cut from `s`'s ring, its first sample at stream index
/// `first`, completed by a frame that arrived at `arrived_ns`) of channel `c` on the wall
/// clock, and makes the report the channel's latest; `None` when the window is skipped
/// (counted).
fn analyse_window(
    analysis: &mut WindowAnalysis,
    s: &StreamHandle,
    c: &Channel,
    buf: &mut [f32],
    first: u64,
    arrived_ns: u64,
) -> Option<Arc<Latest>> {
    let started = Instant::now();
    let Some(fs) = s.stats.snapshot_rate() else {
        c.skip(Skip::NoRate);
        return None;
    };
    let block = Block {
        sample_rate_hz: fs,
        first_sample_index: first,
        time_unix_ms: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64),
        shaft_speed_hz: s.stats.shaft_speed(),
        arrived_ns: Some(arrived_ns),
        started,
    };
    match analysis.analyse(c, buf, &block) {
        Ok(latest) => Some(latest),
        Err(why) => {
            c.skip(why);
            None
        }
    }
}

/// What a window does with its channel's kurtogram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum KurtogramPlan {
    /// Reuse it: it is younger than `kurtogram_every` windows.
    Reuse,
    /// Reuse it although a refresh is due: the window is late. The band search is the
    /// one part of a window that can wait, and searching while the pool is behind only
    /// lengthens the queue.
    Defer,
    /// Search the band anew.
    Refresh,
}

/// The plan for a kurtogram `age` windows old, refreshed every `every` windows, on a
/// window that is `late` or not. A refresh falls due at ages `every`, `2·every`, …: a late
/// window puts it off to the next of those (so that the channels' refreshes stay at the
/// staggered phases they were given, instead of all coming due together once the queue
/// drains), and at `MAX_DEFER · every` it is made whatever the queue.
fn kurtogram_plan(age: u32, every: u32, late: bool) -> KurtogramPlan {
    let every = every.max(1);
    if age < every || !age.is_multiple_of(every) {
        KurtogramPlan::Reuse
    } else if late && age < every.saturating_mul(MAX_DEFER) {
        KurtogramPlan::Defer
    } else {
        KurtogramPlan::Refresh
    }
}

trait StatsExt {
    fn snapshot_rate(&self) -> Option<f64>;
    fn shaft_speed(&self) -> Option<f64>;
}

impl StatsExt for IngestStats {
    fn snapshot_rate(&self) -> Option<f64> {
        let b = self.sample_rate_bits.load(Ordering::Relaxed);
        (b != 0).then(|| f64::from_bits(b))
    }

    fn shaft_speed(&self) -> Option<f64> {
        let b = self.shaft_speed_bits.load(Ordering::Relaxed);
        (b != 0).then(|| f64::from_bits(b)).filter(|v| *v > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_late_window_puts_a_due_refresh_off_but_not_for_ever() {
        use KurtogramPlan::*;
        // On time: reuse while young, refresh when due.
        assert_eq!(kurtogram_plan(1, 4, false), Reuse);
        assert_eq!(kurtogram_plan(3, 4, false), Reuse);
        assert_eq!(kurtogram_plan(4, 4, false), Refresh);
        // Late: a young kurtogram is simply reused, a due one put off...
        assert_eq!(kurtogram_plan(3, 4, true), Reuse);
        assert_eq!(kurtogram_plan(4, 4, true), Defer);
        // ...to the next due age, whether or not the windows between are late...
        for age in 5..8 {
            assert_eq!(kurtogram_plan(age, 4, false), Reuse, "age {age}");
        }
        assert_eq!(kurtogram_plan(8, 4, false), Refresh);
        assert_eq!(kurtogram_plan(8, 4, true), Defer);
        // ...for MAX_DEFER cycles at most.
        assert_eq!(kurtogram_plan(4 * MAX_DEFER, 4, true), Refresh);
        // Refreshing every window leaves a late window a few windows of grace.
        assert_eq!(kurtogram_plan(1, 1, true), Defer);
        assert_eq!(kurtogram_plan(MAX_DEFER, 1, true), Refresh);
        assert_eq!(kurtogram_plan(1, 0, false), Refresh);
    }
}
