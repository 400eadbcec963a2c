//! The demo publisher of `serve --demo`: the simulator's compressor rotor (the paper's
//! rig at 600 r/min, with 1 % random cage slip and a 0.05 m/s² sensor floor) sent in real
//! time through real iceoryx2 shared memory, two channels in one stream: channel 0 stays
//! healthy; channel 1 is the same machine whose bearing develops a ball defect after
//! `fault_after`.

use crate::bearing::Catalogue;
use crate::config::{
    AlarmsConfig, AnalysisConfig, ChannelConfig, HistoryConfig, HttpConfig, ServeConfig,
    SpeedSource, StreamConfig, StreamMode, Unit, default_data_dir, default_max_burst,
    default_stale_ms,
};
use crate::ingest::frame::{FLAG_SHAFT_SPEED_VALID, FRAME_ABI_VERSION, FrameHeader};
use crate::ingest::shm::{FramePublisher, PublisherOptions};
use crate::sim::params::RawParams;
use crate::sim::stream::Stream;
use crate::sim::{self, Params};
use anyhow::{Context, Result};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tracing::{info, warn};

/// The demo's configuration: one stream `stream` of two channels of the paper's
/// compressor rotor at 600 r/min, sampled at 25.6 kHz, with the tachometer in the header.
/// Channel 0 stays healthy; channel 1's bearing develops a ball defect.
pub fn config(stream: &str) -> ServeConfig {
    let channel = |id: &str, index: u32| ChannelConfig {
        id: id.into(),
        stream: stream.into(),
        index,
        machine: "demo-compressor".into(),
        bearing: "paper".into(),
        unit: Unit::MetresPerSecondSquared,
        scale: 1.0,
        speed: SpeedSource::Tachometer {
            fallback_rpm: Some(600.0),
        },
        band_hz: None,
        site: "demo-site".into(),
        point: if index == 0 {
            "DE bearing"
        } else {
            "NDE bearing"
        }
        .into(),
        direction: "radial".into(),
    };
    ServeConfig {
        data_dir: default_data_dir(),
        http: HttpConfig::default(),
        analysis: AnalysisConfig::default(),
        streams: vec![StreamConfig {
            name: stream.into(),
            channels: 2,
            sample_rate_hz: Some(25_600.0),
            max_frame_samples: 4096,
            stale_after_ms: default_stale_ms(),
            mode: StreamMode::Continuous,
            burst_period_s: None,
            max_burst_samples: default_max_burst(),
        }],
        channels: vec![channel("demo-healthy", 0), channel("demo-ball", 1)],
        alarms: AlarmsConfig::default(),
        // The demo rotor turns at 600 r/min: a grid around it is built in seconds.
        signatures: crate::signatures::LibrarySpec {
            rpm_from: 540.0,
            rpm_to: 660.0,
            rpm_step: 60.0,
            ..crate::signatures::LibrarySpec::default()
        },
        history: HistoryConfig::default(),
    }
}

/// Samples per channel in a demo frame.
pub const FRAME_SAMPLES: usize = 1024;

/// What the demo publishes.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Stream name.
    pub stream: String,
    /// Shaft speed, r/min.
    pub rpm: f64,
    /// When channel 1's ball defect appears.
    pub fault_after: Duration,
}

/// The running demo publisher.
#[derive(Debug)]
pub struct Demo {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Demo {
    /// Stops the publisher and joins its thread.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Demo {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn raw(rpm: f64, fault: &str, seed: u64) -> RawParams {
    let mut raw = Params::paper_rig_raw();
    raw.sim.rpm = rpm;
    // 100 shaft periods settle the rotor (the paper discards 500; the response is periodic
    // well before) and keep the demo's start-up under a second.
    raw.sim.transient_periods = 100.0;
    raw.defect.kind = fault.into();
    raw.defect.enabled = None;
    raw.bearing.slip_rms = 0.01;
    raw.bearing.slip_seed = seed;
    raw.sensor.enabled = true;
    raw.sensor.noise_rms = 0.05;
    raw.sensor.seed = seed;
    raw
}

fn source(rpm: f64, fault: &str, seed: u64) -> Result<(Stream, f64, f64)> {
    let params = Params::from_raw(&raw(rpm, fault, seed), &Catalogue::builtin())
        .map_err(|e| anyhow::anyhow!("the demo's simulator parameters: {e}"))?;
    let prepared = sim::prepare(&params).context("preparing the demo simulation")?;
    let stream = Stream::new(prepared, params.output, &mut |_, _| {});
    Ok((stream, stream_rate(&params), params.shaft_hz()))
}

fn stream_rate(p: &Params) -> f64 {
    p.output_rate_hz
}

/// Starts the publisher thread; returns once the simulators have settled.
///
/// # Errors
/// When the simulator cannot be prepared or the stream cannot be opened.
pub fn start(opts: DemoOptions) -> Result<Demo> {
    let t0 = Instant::now();
    let (healthy, rate, shaft_hz) = source(opts.rpm, "none", 1)?;
    let (twin, _, _) = source(opts.rpm, "none", 2)?;
    let (ball, _, _) = source(opts.rpm, "ball", 2)?;
    let stop = Arc::new(AtomicBool::new(false));
    // The publisher's ports are not Send: it is made on its own thread, which says when it
    // is ready (or why it cannot be).
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let thread = {
        let stop = stop.clone();
        let name = opts.stream.clone();
        std::thread::Builder::new()
            .name("demo-publisher".into())
            .spawn(move || {
                let publisher = match FramePublisher::new(
                    &name,
                    PublisherOptions {
                        max_block: Duration::from_millis(1),
                        max_frame_len: 2 * FRAME_SAMPLES,
                        own_signals: false,
                    },
                ) {
                    // Two demos on one stream would interleave their frames.
                    Ok(p) if p.live_publishers() > 1 => {
                        let _ = ready_tx.send(Err(format!(
                            "another publisher already sends on the stream {name:?} (another demo?); give this one --demo-stream NAME"
                        )));
                        return;
                    }
                    Ok(p) => {
                        let _ = ready_tx.send(Ok(()));
                        p
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e.to_string()));
                        return;
                    }
                };
                run(
                    publisher,
                    [healthy, twin, ball],
                    rate,
                    shaft_hz,
                    opts.fault_after,
                    &stop,
                )
            })
            .context("spawning the demo publisher")?
    };
    match ready_rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(anyhow::anyhow!(e).context("opening the demo stream")),
        Err(_) => anyhow::bail!("the demo publisher thread ended before it was ready"),
    }
    info!(
        stream = %opts.stream,
        rpm = opts.rpm,
        sample_rate_hz = rate,
        fault_after_s = opts.fault_after.as_secs_f64(),
        settle_ms = t0.elapsed().as_millis() as u64,
        "demo publisher: channel 0 healthy, channel 1 develops a ball defect"
    );
    Ok(Demo {
        stop,
        thread: Some(thread),
    })
}

fn run(
    mut publisher: FramePublisher,
    [mut healthy, mut twin, mut ball]: [Stream; 3],
    rate: f64,
    shaft_hz: f64,
    fault_after: Duration,
    stop: &AtomicBool,
) {
    let n = FRAME_SAMPLES;
    let mut a = vec![0.0f64; n];
    let mut b = vec![0.0f64; n];
    let mut frame = vec![0.0f32; 2 * n];
    let mut header = FrameHeader {
        version: FRAME_ABI_VERSION,
        channel_count: 2,
        samples_per_channel: n as u32,
        flags: FLAG_SHAFT_SPEED_VALID,
        sample_rate_hz: rate,
        shaft_speed_hz: shaft_hz,
        ..FrameHeader::default()
    };
    let fault_at = (fault_after.as_secs_f64() * rate) as u64;
    let mut announced = false;
    let t0 = Instant::now();
    let unix0 = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mut samples: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        healthy.fill(&mut a);
        if samples >= fault_at {
            if !announced {
                info!("demo: the bearing of channel 1 now has a ball defect");
                announced = true;
            }
            ball.fill(&mut b);
        } else {
            twin.fill(&mut b);
        }
        for (d, s) in frame[..n].iter_mut().zip(&a) {
            *d = *s as f32;
        }
        for (d, s) in frame[n..].iter_mut().zip(&b) {
            *d = *s as f32;
        }
        header.first_sample_index = samples;
        header.timestamp_ns = unix0 + (samples as f64 * 1e9 / rate) as u64;
        if let Err(e) = publisher.send(&header, &frame) {
            warn!("demo publisher: {e}");
        }
        header.seq += 1;
        samples += n as u64;
        let due = Duration::from_secs_f64(samples as f64 / rate);
        if let Some(wait) = due.checked_sub(t0.elapsed()) {
            std::thread::sleep(wait);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demo_configuration_is_valid() {
        let cfg = config("demo-1");
        assert_eq!(cfg.validate(&Catalogue::builtin()), vec![]);
        assert_eq!(cfg.streams[0].name, "demo-1");
        assert_eq!(cfg.channels.len(), 2);
    }
}
