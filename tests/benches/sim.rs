//! Speed of the simulator: one RK4 step of the 18-DOF model (4 evaluations of eq. 9 with
//! 3 bearings × 17 balls and 30 coupling teeth), healthy and with a ball defect active,
//! and the wall time of the paper's full protocol at 600 r/min (500 shaft periods of
//! transient, then 4 s recorded and resampled to 25.6 kHz), timed once after criterion.
//!
//! Target: at most 1 µs per step, single thread.

use criterion::{Criterion, Throughput, criterion_group};
use rotorwatch::bearing::Catalogue;
use rotorwatch::sim::{self, ChannelSpec, Integrator, Params};
use std::hint::black_box;
use std::time::Instant;

fn params(kind: &str, periods: f64) -> Params {
    let mut raw = Params::paper_rig_raw();
    raw.defect.kind = kind.into();
    raw.sim.transient_periods = periods;
    Params::from_raw(&raw, &Catalogue::builtin()).expect("valid")
}

fn rk4_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("rk4_step");
    g.throughput(Throughput::Elements(1));
    for kind in ["ball", "inner", "none"] {
        let prepared = sim::prepare(&params(kind, 500.0)).expect("static point");
        let mut it = Integrator::new(
            &prepared.model,
            prepared.params.dt,
            prepared.static_solution.q,
            [0.0; sim::N_DOF],
        );
        g.bench_function(kind, |b| {
            b.iter(|| {
                it.step();
                black_box(&it.q);
            })
        });
    }
    g.finish();
}

fn full_protocol() {
    let p = params("ball", 500.0);
    let t = Instant::now();
    let run = sim::run(&p, &[ChannelSpec::BEARING1_ACCEL], &mut |_, _| {}).expect("runs");
    let wall = t.elapsed().as_secs_f64();
    println!(
        "full protocol, ball defect, 600 r/min: {} steps ({:.1} s simulated, 500 shaft periods + {} s), \
         {} samples at {} Hz: wall time {wall:.2} s ({:.3} us/step)",
        run.steps,
        run.steps as f64 * p.dt,
        p.record_seconds,
        run.signals[0].samples.len(),
        p.output_rate_hz,
        wall / run.steps as f64 * 1e6
    );
}

criterion_group!(benches, rk4_step);

fn main() {
    benches();
    criterion::Criterion::default()
        .configure_from_args()
        .final_summary();
    if std::env::args().all(|a| a != "--skip-full") {
        full_protocol();
    }
}
