//! `rotorwatch publish`: the reference publisher of the frame ABI v1. It replays a recording
//! (`.mat`, `.wav`, `.csv`) or the rotor simulator into the shared-memory stream
//! `rotorwatch/<stream>`, in frames of N samples per channel, in real time or as fast as
//! the subscribers take them, looping if asked. It never blocks on a slow or dead
//! subscriber for more than `--max-block-ms` per frame.
//!
//! `rotorwatch ingest-check` is the other end: it subscribes like the daemon does, validates
//! and counts, and prints what it got — the diagnostic for a DAQ integrator.

use super::UsageError;
use crate::bearing::Catalogue;
use crate::ingest::file::read_recording;
use crate::ingest::frame::{FLAG_SHAFT_SPEED_VALID, FRAME_ABI_VERSION, FrameHeader, StreamSpec};
use crate::ingest::shm::{FramePublisher, PublisherOptions, check_stream_name};
use crate::ingest::stream::{Ingest, IngestConfig};
use crate::sim::params::ParamsError;
use crate::sim::stream::Stream;
use crate::sim::{self, Params, SimError};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Pace of `publish`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Pace {
    /// One frame when its last sample would have been measured.
    Realtime,
    /// As fast as the subscribers take the frames.
    Max,
}

/// Arguments of `rotorwatch publish`.
#[derive(Debug, clap::Args)]
#[command(
    group(clap::ArgGroup::new("source").required(true).args(["file", "simulate"])),
    after_help = "Examples:\n  rotorwatch publish --stream fan1 --file ../shared/data/cwru/105.mat --fs 12000 --loop\n  rotorwatch publish --stream sim --simulate --rpm 600 --fault ball\n  rotorwatch publish --stream t --file rec.wav --rate max --wait-for-subscriber 10 --json\n\nThe frames go to the iceoryx2 service rotorwatch/<stream> (payload [f32], user header\nFrameHeader v1, planar channels) with the event service rotorwatch/<stream>/ready."
)]
pub struct PublishArgs {
    /// Stream name: the service is `rotorwatch/<stream>`.
    #[arg(long)]
    pub stream: String,
    /// Recording to replay (.mat, .wav, .csv).
    #[arg(long, value_name = "REC")]
    pub file: Option<PathBuf>,
    /// Channels of the recording to publish, in this order (repeat the flag). Default: all.
    #[arg(long = "channel", value_name = "NAME")]
    pub channels: Vec<String>,
    /// Sample rate of the recording when the file does not carry it (CWRU .mat), Hz.
    #[arg(long, value_name = "HZ")]
    pub fs: Option<f64>,
    /// Shaft speed to put in the headers when the file does not carry it, r/min.
    #[arg(long = "file-rpm", value_name = "RPM")]
    pub file_rpm: Option<f64>,
    /// Publish the rotor simulator (the paper rig) instead of a recording.
    #[arg(long)]
    pub simulate: bool,
    /// Simulator shaft speed, r/min.
    #[arg(long, requires = "simulate")]
    pub rpm: Option<f64>,
    /// Simulator defect: none, ball, inner or outer.
    #[arg(long, requires = "simulate")]
    pub fault: Option<String>,
    /// Simulator transient to discard, shaft periods (the paper: 500).
    #[arg(long = "transient-periods", value_name = "N", requires = "simulate")]
    pub transient_periods: Option<f64>,
    /// Samples per channel in each frame.
    #[arg(long = "frame-samples", default_value_t = 1024, value_name = "N")]
    pub frame_samples: u32,
    /// realtime or max.
    #[arg(long, value_enum, default_value_t = Pace::Realtime)]
    pub rate: Pace,
    /// Start the recording over at its end (the stream's seq and sample index go on).
    #[arg(long = "loop")]
    pub looping: bool,
    /// Stop after this many frames.
    #[arg(long, value_name = "N")]
    pub frames: Option<u64>,
    /// Before the first frame, wait up to SECS for a subscriber (frames sent before one
    /// connects are lost). Default: do not wait.
    #[arg(long = "wait-for-subscriber", value_name = "SECS")]
    pub wait_for_subscriber: Option<f64>,
    /// Longest wait for a subscriber with a full buffer before the frame is dropped for it.
    #[arg(long = "max-block-ms", default_value_t = 100, value_name = "MS")]
    pub max_block_ms: u64,
    /// Publish in bursts of N samples per channel (a burst sensor): each burst's frames
    /// carry the burst flags and id of the frame ABI.
    #[arg(long = "burst-samples", value_name = "N")]
    pub burst_samples: Option<u32>,
    /// With --burst-samples: a burst starts every S seconds (its frames go out at once, as
    /// a sensor uploads its record); with --rate max the bursts follow each other at once.
    #[arg(long = "burst-period", value_name = "S", requires = "burst_samples")]
    pub burst_period: Option<f64>,
    /// Print a summary as JSON on stdout at the end.
    #[arg(long)]
    pub json: bool,
    /// No progress lines on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Where the samples come from.
enum Source {
    File {
        channels: Vec<Vec<f32>>,
        pos: usize,
        looping: bool,
    },
    Sim {
        stream: Box<Stream>,
        buf: Vec<f64>,
    },
}

impl Source {
    fn channel_count(&self) -> usize {
        match self {
            Source::File { channels, .. } => channels.len(),
            Source::Sim { .. } => 1,
        }
    }

    /// Fills `out` (planar) with up to `n` samples per channel; returns how many (0: done).
    fn next_frame(&mut self, n: usize, out: &mut Vec<f32>) -> usize {
        out.clear();
        match self {
            Source::File {
                channels,
                pos,
                looping,
            } => {
                let len = channels[0].len();
                if *pos >= len && *looping {
                    *pos = 0;
                }
                let k = n.min(len - *pos);
                for c in channels.iter() {
                    out.extend_from_slice(&c[*pos..*pos + k]);
                }
                *pos += k;
                k
            }
            Source::Sim { stream, buf } => {
                buf.resize(n, 0.0);
                stream.fill(buf);
                out.extend(buf.iter().map(|v| *v as f32));
                n
            }
        }
    }
}

/// The source with its rate, speed and a description for the log.
struct Opened {
    source: Source,
    rate_hz: f64,
    shaft_hz: Option<f64>,
    describe: String,
}

fn usage(message: impl Into<String>) -> anyhow::Error {
    UsageError {
        message: message.into(),
    }
    .into()
}

fn open_file(a: &PublishArgs, path: &std::path::Path) -> Result<Opened> {
    let rec = read_recording(path)?;
    let picked: Vec<_> = if a.channels.is_empty() {
        rec.channels.iter().collect()
    } else {
        a.channels
            .iter()
            .map(|n| {
                rec.channel(n).ok_or_else(|| {
                    usage(format!(
                        "{}: no channel {n:?}; it has {}",
                        path.display(),
                        rec.channel_names().join(", ")
                    ))
                })
            })
            .collect::<Result<_>>()?
    };
    if rec.is_empty() {
        return Err(usage(format!("{}: no samples", path.display())));
    }
    let rate_hz =
        a.fs.or(rec.sample_rate_hz.as_ref().map(|s| s.value))
            .ok_or_else(|| {
                usage(format!(
                    "{}: the sample rate is not in the file; pass --fs HZ",
                    path.display()
                ))
            })?;
    let rpm = a.file_rpm.or(rec.shaft_speed_rpm.as_ref().map(|s| s.value));
    let names: Vec<&str> = picked.iter().map(|c| c.name.as_str()).collect();
    let describe = format!(
        "{} ({} channel(s) {}, {} samples at {rate_hz} Hz, {:.2} s{})",
        path.display(),
        picked.len(),
        names.join(","),
        rec.len(),
        rec.len() as f64 / rate_hz,
        rpm.map_or(String::new(), |r| format!(", shaft {r} r/min"))
    );
    Ok(Opened {
        source: Source::File {
            channels: picked.into_iter().map(|c| c.samples.clone()).collect(),
            pos: 0,
            looping: a.looping,
        },
        rate_hz,
        shaft_hz: rpm.map(|r| r / 60.0),
        describe,
    })
}

fn open_sim(a: &PublishArgs) -> Result<Opened> {
    let mut raw = Params::paper_rig_raw();
    if let Some(v) = a.rpm {
        raw.sim.rpm = v;
    }
    if let Some(v) = &a.fault {
        raw.defect.kind = v.to_ascii_lowercase();
        raw.defect.enabled = None;
    }
    if let Some(v) = a.transient_periods {
        raw.sim.transient_periods = v;
    }
    let params = match Params::from_raw(&raw, &Catalogue::builtin()) {
        Ok(p) => p,
        Err(ParamsError::Invalid(list)) => {
            return Err(usage(format!("invalid simulator parameters:\n  {list}")));
        }
        Err(e) => return Err(e.into()),
    };
    let prepared = match sim::prepare(&params) {
        Ok(p) => p,
        Err(SimError::Params(ParamsError::Invalid(list))) => {
            return Err(usage(format!("invalid simulator parameters:\n  {list}")));
        }
        Err(e) => return Err(e).context("preparing the simulation"),
    };
    let spec = params.output;
    let describe = format!(
        "simulator at {} r/min, defect {}, channel {} ({}), {} Hz",
        params.rpm,
        params.defect.kind.name(),
        spec.name(),
        spec.quantity.unit(),
        params.output_rate_hz
    );
    if !a.quiet {
        eprintln!("running the simulator's transient…");
    }
    let stream = Stream::new(prepared, spec, &mut |_, _| {});
    Ok(Opened {
        rate_hz: stream.rate_hz(),
        shaft_hz: Some(params.shaft_hz()),
        source: Source::Sim {
            stream: Box::new(stream),
            buf: Vec::new(),
        },
        describe,
    })
}

/// How long `publish` stays after its last frame.
const LINGER: Duration = Duration::from_millis(200);

/// What a run of `publish` did.
#[derive(Debug, serde::Serialize)]
struct PublishSummary {
    stream: String,
    channels: usize,
    sample_rate_hz: f64,
    frames: u64,
    samples_per_channel: u64,
    dropped_deliveries: u64,
    subscribers: usize,
    seconds: f64,
    interrupted: bool,
}

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Runs `rotorwatch publish`.
///
/// # Errors
/// A [`UsageError`] for a bad stream name, frame size, source or simulator parameter;
/// otherwise a failure to read the recording or of the transport, with its context.
pub fn run(a: &PublishArgs) -> Result<ExitCode> {
    check_stream_name(&a.stream).map_err(usage)?;
    if a.frame_samples == 0 {
        return Err(usage("--frame-samples must be at least 1"));
    }
    if let Some(w) = a.wait_for_subscriber
        && !(w.is_finite() && w >= 0.0)
    {
        return Err(usage(
            "--wait-for-subscriber must be a number of seconds ≥ 0",
        ));
    }
    if a.fs.is_some_and(|f| !(f.is_finite() && f > 0.0)) {
        return Err(usage("--fs must be a positive rate in Hz"));
    }
    if a.burst_samples == Some(0) {
        return Err(usage("--burst-samples must be at least 1"));
    }
    if a.burst_period.is_some_and(|p| !(p.is_finite() && p > 0.0)) {
        return Err(usage("--burst-period must be a positive number of seconds"));
    }
    let mut opened = match &a.file {
        Some(path) => open_file(a, path)?,
        None => open_sim(a)?,
    };
    let n = a.frame_samples as usize;
    let nch = opened.source.channel_count();
    let mut publisher = FramePublisher::new(
        &a.stream,
        PublisherOptions {
            max_block: Duration::from_millis(a.max_block_ms),
            max_frame_len: n * nch,
            own_signals: true,
        },
    )
    .context("opening the stream")?;
    if !a.quiet {
        eprintln!(
            "publishing {} to rotorwatch/{} in frames of {n} samples, {}",
            opened.describe,
            a.stream,
            match a.rate {
                Pace::Realtime => "real time",
                Pace::Max => "as fast as possible",
            }
        );
    }
    if let Some(w) = a.wait_for_subscriber
        && !publisher.wait_for_subscribers(1, Duration::from_secs_f64(w))
        && !a.quiet
    {
        eprintln!("no subscriber after {w} s; publishing anyway");
    }

    let rate = opened.rate_hz;
    let t0 = Instant::now();
    let unix0 = unix_ns();
    let mut frame = Vec::with_capacity(n * nch);
    let mut header = FrameHeader {
        version: FRAME_ABI_VERSION,
        channel_count: nch as u32,
        sample_rate_hz: rate,
        flags: if opened.shaft_hz.is_some() {
            FLAG_SHAFT_SPEED_VALID
        } else {
            0
        },
        shaft_speed_hz: opened.shaft_hz.unwrap_or(0.0),
        ..FrameHeader::default()
    };
    let mut samples: u64 = 0;
    let mut last_progress = Instant::now();
    let mut interrupted = false;
    let speed_flag = header.flags;
    // The burst being sent: its number and the samples of it sent so far.
    let (mut burst, mut in_burst) = (0u64, 0u64);
    let period = a.burst_period.unwrap_or(0.0);
    while a.frames.is_none_or(|max| header.seq < max) {
        let want = match a.burst_samples {
            Some(b) => n.min((u64::from(b) - in_burst) as usize),
            None => n,
        };
        let k = opened.source.next_frame(want, &mut frame);
        if k == 0 {
            break;
        }
        if let Some(b) = a.burst_samples {
            let start = in_burst == 0;
            in_burst += k as u64;
            let end = in_burst >= u64::from(b);
            header.flags = FrameHeader::burst_flags(speed_flag, start, end, burst as u32);
            if start && a.rate == Pace::Realtime {
                let due = Duration::from_secs_f64(burst as f64 * period);
                if let Some(wait) = due.checked_sub(t0.elapsed())
                    && !publisher.sleep(wait)
                {
                    interrupted = true;
                    break;
                }
            }
            header.timestamp_ns = unix0
                + (burst as f64 * period * 1e9) as u64
                + ((in_burst - k as u64) as f64 * 1e9 / rate) as u64;
            if end {
                burst += 1;
                in_burst = 0;
            }
        }
        match a.rate {
            Pace::Realtime if a.burst_samples.is_some() => {}
            Pace::Realtime => {
                let due = Duration::from_secs_f64((samples + k as u64) as f64 / rate);
                if let Some(wait) = due.checked_sub(t0.elapsed())
                    && !publisher.sleep(wait)
                {
                    interrupted = true;
                    break;
                }
            }
            Pace::Max => {
                if header.seq.is_multiple_of(64) && publisher.termination_requested() {
                    interrupted = true;
                    break;
                }
            }
        }
        header.samples_per_channel = k as u32;
        header.first_sample_index = samples;
        if a.burst_samples.is_none() {
            header.timestamp_ns = unix0 + (samples as f64 * 1e9 / rate) as u64;
        }
        publisher.send(&header, &frame)?;
        header.seq += 1;
        samples += k as u64;
        if !a.quiet && last_progress.elapsed() >= Duration::from_secs(2) {
            last_progress = Instant::now();
            eprintln!(
                "{} frames, {:.1} s of signal, {} subscriber(s), {} dropped deliveries",
                header.seq,
                samples as f64 / rate,
                publisher.subscribers(),
                publisher.dropped()
            );
        }
    }
    if header.seq > 0 && !interrupted {
        // A subscriber maps the publisher's segment when it reads; give it a moment to take
        // the last frames before the segment goes away with this process.
        publisher.sleep(LINGER);
    }
    let summary = PublishSummary {
        stream: a.stream.clone(),
        channels: nch,
        sample_rate_hz: rate,
        frames: header.seq,
        samples_per_channel: samples,
        dropped_deliveries: publisher.dropped(),
        subscribers: publisher.subscribers(),
        seconds: t0.elapsed().as_secs_f64(),
        interrupted,
    };
    if !a.quiet {
        eprintln!(
            "published {} frames ({} samples per channel) in {:.2} s{}; {} dropped deliveries",
            summary.frames,
            summary.samples_per_channel,
            summary.seconds,
            if interrupted { ", interrupted" } else { "" },
            summary.dropped_deliveries
        );
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(ExitCode::SUCCESS)
}

/// Arguments of `rotorwatch ingest-check`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Subscribes to a stream the way the daemon does, validates every frame against the \
given layout and prints what arrived: frames and samples accepted, rejects by reason \
(version, channel_count, length, sample_rate_invalid, sample_rate_changed, non_finite, \
seq_backwards, second_publisher), frames missed from the seq gaps, publisher restarts and stale periods. Use \
it to check a DAQ publisher before pointing the daemon at it.\n\nExample:\n  rotorwatch ingest-check --stream fan1 --channels 2 --rate 25600 --seconds 10 --json"
)]
pub struct IngestCheckArgs {
    /// Stream name: the service is `rotorwatch/<stream>`.
    #[arg(long)]
    pub stream: String,
    /// Channels every frame must carry.
    #[arg(long)]
    pub channels: u32,
    /// Sample rate every frame must carry, Hz. Default: the first good frame's.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// Largest samples per channel accepted in one frame.
    #[arg(long = "max-frame-samples", default_value_t = 65_536, value_name = "N")]
    pub max_frame_samples: u32,
    /// Stop after this many good frames (exit 1 if --seconds passes first).
    #[arg(long, value_name = "K")]
    pub frames: Option<u64>,
    /// Stop after this many seconds. Default: run until Ctrl-C (or --frames).
    #[arg(long, value_name = "S")]
    pub seconds: Option<f64>,
    /// A stream with no good frame for this long is reported stale.
    #[arg(long = "stale-after-ms", default_value_t = 1000, value_name = "MS")]
    pub stale_after_ms: u64,
    /// Print the counters as JSON on stdout at the end.
    #[arg(long)]
    pub json: bool,
}

/// Runs `rotorwatch ingest-check`.
///
/// # Errors
/// A [`UsageError`] for a bad name or layout; a transport failure with its context.
pub fn check(a: &IngestCheckArgs) -> Result<ExitCode> {
    check_stream_name(&a.stream).map_err(usage)?;
    if a.channels == 0 || a.max_frame_samples == 0 {
        return Err(usage(
            "--channels and --max-frame-samples must be at least 1",
        ));
    }
    if a.seconds.is_some_and(|s| !(s.is_finite() && s > 0.0)) {
        return Err(usage("--seconds must be positive"));
    }
    let ingest = Ingest::start(IngestConfig {
        stream: a.stream.clone(),
        spec: StreamSpec {
            channel_count: a.channels,
            sample_rate_hz: a.rate,
            max_samples_per_channel: a.max_frame_samples,
        },
        scale_to_mps2: vec![1.0; a.channels as usize],
        ring_capacity: 1 << 16,
        stale_after: Duration::from_millis(a.stale_after_ms.max(1)),
        own_signals: true,
        burst: false,
    })
    .map_err(|e| match e {
        crate::ingest::stream::IngestError::Config { .. } => usage(e.to_string()),
        e => anyhow::Error::new(e),
    })?;
    eprintln!("subscribed to rotorwatch/{}", a.stream);
    let t0 = Instant::now();
    let mut was_stale = false;
    let mut reached = a.frames.is_none();
    loop {
        let s = ingest.snapshot();
        if s.stale != was_stale {
            was_stale = s.stale;
            if s.stale {
                eprintln!(
                    "stream {} stale: no good frame for {} ms",
                    a.stream, a.stale_after_ms
                );
            } else {
                eprintln!("stream {} recovered", a.stream);
            }
        }
        if a.frames.is_some_and(|k| s.frames >= k) {
            reached = true;
            break;
        }
        if a.seconds.is_some_and(|t| t0.elapsed().as_secs_f64() >= t) || ingest.is_finished() {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let s = ingest.stop()?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "stream {}: {} frames, {} samples per channel, {} rejected {:?}, {} missed in {} gaps, {} restarts, {} stale periods",
            s.stream,
            s.frames,
            s.samples_per_channel,
            s.rejected_total,
            s.rejected,
            s.missed_frames,
            s.gaps,
            s.restarts,
            s.stale_events
        );
    }
    if !reached {
        eprintln!(
            "rotorwatch: only {} of {} frames arrived",
            s.frames,
            a.frames.unwrap_or(0)
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
