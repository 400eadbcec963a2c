//! The simulator as an endless sample source: one channel at the output rate, produced
//! block by block with bounded memory — for a publisher that replays the model in real
//! time, or for records too long to hold at the integration rate.
//!
//! The samples are the ones [`super::run`] gives for the same parameters (same transient,
//! same resampler); the sensor model, when configured, runs as a stateful filter whose
//! SNR-based noise level is set from the RMS of the first block.

use super::model::N_DOF;
use super::output::{Resampler, SensorFilter, noise_sigma};
use super::params::Sensor;
use super::solver::Integrator;
use super::{ChannelSpec, Model, PROGRESS_EVERY, Prepared, Quantity};

/// A block-by-block source of one simulated channel.
#[derive(Debug, Clone)]
pub struct Stream {
    it: Integrator<Model>,
    spec: ChannelSpec,
    resampler: Resampler,
    /// Integration-rate samples; `buf[0]` is sample `base` of the recorded stream.
    buf: Vec<f64>,
    base: u64,
    /// Position of output sample 0, in integration steps.
    start: f64,
    produced: u64,
    rate_hz: f64,
    sensor: Option<(Sensor, Option<SensorFilter>)>,
}

impl Stream {
    /// Builds the stream of `spec` from a prepared model and runs its transient
    /// (`params.transient_periods`), calling `progress(done, total)` every
    /// [`PROGRESS_EVERY`] steps. The sensor model of the parameters applies if set.
    pub fn new(
        prepared: Prepared,
        spec: ChannelSpec,
        progress: &mut dyn FnMut(u64, u64),
    ) -> Stream {
        let p = prepared.params;
        let resampler = Resampler::new(1.0 / p.dt, p.output_rate_hz);
        let start = p.transient_seconds() / p.dt;
        let first = (start.round() as u64).saturating_sub(resampler.half_len() as u64 + 2);
        let mut it = Integrator::with_slip(
            prepared.model,
            p.dt,
            prepared.static_solution.q,
            [0.0; N_DOF],
            p.slip,
        );
        while it.steps() < first {
            it.step();
            if it.steps().is_multiple_of(PROGRESS_EVERY) {
                progress(it.steps(), first);
            }
        }
        progress(first, first);
        Stream {
            it,
            spec,
            resampler,
            buf: Vec::new(),
            base: first,
            start,
            produced: 0,
            rate_hz: p.output_rate_hz,
            sensor: p.sensor.map(|s| (s, None)),
        }
    }

    /// Output sample rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The channel.
    pub fn spec(&self) -> ChannelSpec {
        self.spec
    }

    /// Output samples produced so far.
    pub fn produced(&self) -> u64 {
        self.produced
    }

    /// Records one more integration-rate sample.
    fn advance(&mut self) {
        let dof = self.spec.dof();
        match self.spec.quantity {
            Quantity::Displacement => {
                self.buf.push(self.it.q[dof]);
                self.it.step();
            }
            Quantity::Velocity => {
                self.buf.push(self.it.v[dof]);
                self.it.step();
            }
            Quantity::Acceleration => {
                self.it.step();
                self.buf.push(self.it.a[dof]);
            }
        }
    }

    /// Fills `out` with the next samples (SI units), without a sensor model.
    fn fill_clean(&mut self, out: &mut [f64]) {
        let l = self.resampler.half_len() as u64;
        let ratio = self.resampler.ratio();
        for y in out.iter_mut() {
            let c = self.start + self.produced as f64 * ratio;
            let need = c.floor() as u64 + l;
            while self.base + (self.buf.len() as u64) <= need {
                self.advance();
            }
            *y = self.resampler.sample_at(&self.buf, c - self.base as f64);
            self.produced += 1;
            // Drop what no later output reaches, in large bites to keep the copying rare.
            let keep_from = (c.floor() as u64).saturating_sub(l + 2);
            if keep_from > self.base + 65_536 {
                let n = (keep_from - self.base) as usize;
                self.buf.drain(..n);
                self.base = keep_from;
            }
        }
    }

    /// Fills `out` with the next samples (SI units), through the sensor model if the
    /// parameters have one.
    pub fn fill(&mut self, out: &mut [f64]) {
        self.fill_clean(out);
        let rate = self.rate_hz;
        if let Some((sensor, filter)) = &mut self.sensor {
            let f = filter.get_or_insert_with(|| SensorFilter::new(sensor, rate, 0.0));
            f.resonate(out);
            if self.produced == out.len() as u64 {
                // First block: the SNR refers to its RMS.
                f.set_noise_sigma(noise_sigma(sensor, super::spectrum::rms(out)));
            }
            f.add_noise(out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bearing::Catalogue;
    use crate::sim::{Params, prepare, run};

    #[test]
    fn stream_reproduces_the_batch_run_in_odd_blocks() {
        let mut raw = Params::paper_rig_raw();
        raw.defect.kind = "ball".into();
        raw.bearing.slip_rms = 0.01;
        raw.sim.transient_periods = 2.0;
        raw.sim.record_seconds = 3.0; // long enough to drain the buffer several times
        let p = Params::from_raw(&raw, &Catalogue::builtin()).unwrap();
        let batch = run(&p, &[ChannelSpec::BEARING1_ACCEL], &mut |_, _| {}).unwrap();
        let x = &batch.signals[0].samples;
        let mut s = Stream::new(
            prepare(&p).unwrap(),
            ChannelSpec::BEARING1_ACCEL,
            &mut |_, _| {},
        );
        let mut got = Vec::new();
        let mut block = vec![0.0; 777];
        while got.len() < x.len() {
            s.fill(&mut block);
            got.extend_from_slice(&block);
        }
        let scale = crate::sim::spectrum::rms(x);
        let worst = x
            .iter()
            .zip(&got)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        // Same integration, same kernel; the fractional positions round differently
        // (absolute vs. buffer-relative), which the kernel slope turns into ~1e-11.
        assert!(worst <= 1e-9 * scale, "worst {worst:e} vs rms {scale:e}");
        assert!(s.buf.len() < 200_000, "buffer grew to {}", s.buf.len());
    }
}
