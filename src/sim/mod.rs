//! The rotor simulator: the two-rotor / ball-bearing / gear-coupling model of Lu Xin,
//! Zhang Junhong, Dai Huwei, Ma Liang and Wang Jun, "Simulation and Experiment study of
//! ball defects of a two rotors-ball bearing-gear coupling system" (the paper's eq. 9,
//! with the resolutions below), fault injection (ball, inner race, outer race), a static
//! solve, fixed-step RK4 and the sensor output.
//!
//! # The model
//!
//! An 18-DOF lumped model: nodes in a chain d1–r1–r2–r3–r4–r5–r6–d2–r7 (y vertical with
//! gravity, z horizontal), every span of stiffness K_r, disks with unbalance, ball
//! bearings at r1 (bearing 1, the faulty one), r2 and r7, and a gear coupling between r2
//! and r3. Fixed-step RK4 (dt = 1e-5 s by default) from the static equilibrium; the
//! transient (the paper: 500 shaft periods) is discarded. The paper gives no number but
//! its Table 1 (the bearing geometry); `config/paper_rig.toml` holds every other
//! parameter with its justification.
//!
//! # Resolutions of the paper's equations
//!
//! The equations as printed leave these choices open; each is settled so:
//!
//! 1. Eq. 1: D_w there is the *ball* diameter d and b_r the defect width b, so the depth
//!    is μ_b = (d − √(d² − b²))/2 and the half-angle β = asin(b/d). Taken with the pitch
//!    diameter, the depth would be 0.46 mm.
//! 2. Eq. 2: θ_b is the spin angle of the defective ball, at the rate
//!    ω_bs = ω·D/(2d)·(1 − (d/D·cos α)²). It meets the inner race when
//!    wrap(θ_b) ∈ [−β, β] and the outer race when wrap(θ_b − π) ∈ [−β, β], with wrap to
//!    (−π, π]. One ball is defective.
//! 3. Eq. 3: ball j sits at the cage angle θ_j = θ_0 + 2π(j−1)/Z + ω_c·t with
//!    ω_c = ω(1 − d/D·cos α)/2 (outer race fixed), and
//!    δ_j = y·cos θ_j + z·sin θ_j − μ − μ_b·[defect in contact]. Without the cage motion
//!    there is no varying-compliance (VC) line, which the paper shows.
//! 4. Eq. 4: F = −Σ_j k·max(δ_j, 0)^{3/2}·(cos θ_j, sin θ_j): only compressed balls push.
//! 5. Eqs. 5–8: the misalignment seen by tooth i follows the shafts,
//!    e = (e_g0 + y_r3 − y_r2, z_r3 − z_r2); the tooth angle is φ_i = ωt + 2π(i−1)/n, the
//!    tooth force k_g·max(φ_g·l_g + e·(sin φ_i, cos φ_i), 0); +F_g acts on r2 and −F_g on
//!    r3; θ in eq. 8 is φ_i.
//! 6. Eq. 9: bearing 3 (r7) gets the damping C_b too (a flag), M_r7 is a rotor point mass
//!    like the others, ω in r/min is converted to rad/s, and "500 periods" are shaft
//!    periods.
//! 7. The paper's model is a ball defect. Outer- and inner-race defects are added in the
//!    same way, as an angular window fixed in space or turning with the shaft that
//!    deepens δ_j, so that the signature library has every class.
//!
//! For the paper's bearing (d = 12 mm, D = 78 mm, Z = 17, α = 0), VC − 2xBSF = 2·FTF
//! exactly (Z = 2D/d + 4), so the ball-defect family 2xBSF ± k·FTF lands on FTF-spaced
//! sidebands around VC and its multiples: the paper's observation, which
//! `tests/sim_paper.rs` reproduces with the paper's other findings.
//!
//! Core module: pure and synchronous. It depends on serde, toml (it parses the text it is
//! given; the caller reads files), thiserror and realfft/rustfft, and does no I/O.
//!
//! - [`params`]: the TOML schema and validation that reports every problem at once.
//! - [`model`]: forces and accelerations of the 18 degrees of freedom.
//! - [`solver`]: static equilibrium, natural frequencies, the RK4 integrator.
//! - [`output`]: anti-alias resampling and the sensor model.
//! - [`spectrum`]: small spectral helpers for summaries and tests.
//! - [`summary`]: the figures a run reports (static loads, frequencies, named lines).
//! - [`stream`]: the model as an endless, block-by-block sample source.
//!
//! [`run`] chains them: validate, solve the static problem, check the step against the
//! linearised top mode, integrate the transient, record, resample.

pub mod model;
pub mod output;
pub mod params;
pub mod solver;
pub mod spectrum;
pub mod stream;
pub mod summary;

pub use model::{Model, N_DOF};
pub use params::{ChannelSpec, DefectKind, Direction, Node, Params, ParamsError, Quantity};
pub use solver::{Integrator, SolveError, StaticSolution};

use params::{Problem, Problems};

/// Why a simulation did not run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The parameters are invalid (every problem listed).
    #[error(transparent)]
    Params(#[from] ParamsError),
    /// The static problem has no solution the solver could find.
    #[error(transparent)]
    Solve(#[from] SolveError),
}

/// The model at its static point, ready to integrate: everything known before the run.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The parameters.
    pub params: Params,
    /// The model built from them.
    pub model: Model,
    /// Static equilibrium under gravity.
    pub static_solution: StaticSolution,
    /// Undamped natural frequencies of the model linearised at the static point, Hz.
    pub natural_hz: Vec<f64>,
}

/// Builds the model, solves the static problem and checks the step against the top
/// linearised mode.
///
/// # Errors
/// [`SimError::Solve`] if Newton fails; [`SimError::Params`] naming `sim.dt` if the step is
/// too large for RK4 at the linearised top frequency.
pub fn prepare(params: &Params) -> Result<Prepared, SimError> {
    let model = Model::new(params);
    let static_solution = solver::static_equilibrium(&model, params)?;
    let natural_hz = solver::natural_frequencies_hz(&model, &static_solution.q);
    if let Err(message) = solver::check_step(&natural_hz, params.dt) {
        return Err(ParamsError::Invalid(Problems(vec![Problem {
            path: "sim.dt".into(),
            message,
        }]))
        .into());
    }
    Ok(Prepared {
        params: params.clone(),
        model,
        static_solution,
        natural_hz,
    })
}

/// One recorded, resampled signal.
#[derive(Debug, Clone, PartialEq)]
pub struct Signal {
    /// What it is.
    pub spec: ChannelSpec,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Samples in SI units (m, m/s, m/s²).
    pub samples: Vec<f64>,
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct Run {
    /// Parameters, model, static point, natural frequencies.
    pub prepared: Prepared,
    /// One signal per requested channel, at the output rate, clean (no sensor model).
    pub signals: Vec<Signal>,
    /// RK4 steps taken.
    pub steps: u64,
    /// Time of the first output sample (the discarded transient), s.
    pub record_start_s: f64,
}

/// Steps between progress reports.
pub const PROGRESS_EVERY: u64 = 1 << 14;

/// Runs the protocol: static point, RK4 through the transient (`params.transient_periods`
/// shaft periods), then `params.record_seconds` recorded for each of `channels` and
/// resampled to `params.output_rate_hz`. `progress(done, total)` is called every
/// [`PROGRESS_EVERY`] steps.
///
/// # Errors
/// As [`prepare`].
pub fn run(
    params: &Params,
    channels: &[ChannelSpec],
    progress: &mut dyn FnMut(u64, u64),
) -> Result<Run, SimError> {
    let prepared = prepare(params)?;
    Ok(integrate(prepared, channels, progress))
}

/// Integrates a prepared model (see [`run`]).
pub fn integrate(
    prepared: Prepared,
    channels: &[ChannelSpec],
    progress: &mut dyn FnMut(u64, u64),
) -> Run {
    let p = &prepared.params;
    let dt = p.dt;
    let resampler = output::Resampler::new(1.0 / dt, p.output_rate_hz);
    let pad = resampler.half_len() as u64 + 2;
    let t0 = p.transient_seconds();
    let n_out = (p.record_seconds * p.output_rate_hz).round() as usize;
    let first_step = ((t0 / dt).round() as u64).saturating_sub(pad);
    let last_step = ((t0 + p.record_seconds) / dt).ceil() as u64 + pad;
    let total = last_step + 1;

    let mut it = Integrator::with_slip(
        &prepared.model,
        dt,
        prepared.static_solution.q,
        [0.0; N_DOF],
        p.slip,
    );
    while it.steps() < first_step {
        it.step();
        if it.steps().is_multiple_of(PROGRESS_EVERY) {
            progress(it.steps(), total);
        }
    }
    let n_rec = (total - first_step) as usize;
    let mut full: Vec<Vec<f64>> = channels.iter().map(|_| Vec::with_capacity(n_rec)).collect();
    while it.steps() < total {
        for (c, buf) in channels.iter().zip(full.iter_mut()) {
            match c.quantity {
                Quantity::Displacement => buf.push(it.q[c.dof()]),
                Quantity::Velocity => buf.push(it.v[c.dof()]),
                Quantity::Acceleration => {}
            }
        }
        it.step();
        for (c, buf) in channels.iter().zip(full.iter_mut()) {
            if c.quantity == Quantity::Acceleration {
                buf.push(it.a[c.dof()]);
            }
        }
        if it.steps().is_multiple_of(PROGRESS_EVERY) {
            progress(it.steps(), total);
        }
    }
    progress(total, total);
    let start = t0 / dt - first_step as f64;
    let signals = channels
        .iter()
        .zip(full)
        .map(|(spec, x)| Signal {
            spec: *spec,
            rate_hz: p.output_rate_hz,
            samples: resampler.process(&x, start, n_out),
        })
        .collect();
    let steps = it.steps();
    Run {
        prepared,
        signals,
        steps,
        record_start_s: t0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bearing::Catalogue;

    #[test]
    fn recorded_acceleration_is_the_derivative_of_the_recorded_velocity() {
        // At the integration rate the resampler is the identity, so the samples are the
        // states themselves: acceleration must match the central difference of velocity
        // at the same instant.
        let mut raw = Params::paper_rig_raw();
        raw.defect.kind = "none".into(); // smooth: no groove edges
        raw.sim.transient_periods = 1.0;
        raw.sim.record_seconds = 0.05;
        raw.output.rate_hz = 1e5;
        let p = Params::from_raw(&raw, &Catalogue::builtin()).unwrap();
        let v = ChannelSpec {
            quantity: Quantity::Velocity,
            ..ChannelSpec::BEARING1_ACCEL
        };
        let r = run(&p, &[v, ChannelSpec::BEARING1_ACCEL], &mut |_, _| {}).unwrap();
        let (vel, acc) = (&r.signals[0].samples, &r.signals[1].samples);
        let scale = spectrum::rms(acc);
        let shifted = (1..vel.len() - 2)
            .map(|n| ((vel[n + 2] - vel[n]) / (2.0 * p.dt) - acc[n]).powi(2))
            .sum::<f64>()
            .sqrt()
            / ((vel.len() - 3) as f64).sqrt();
        let aligned = (1..vel.len() - 1)
            .map(|n| ((vel[n + 1] - vel[n - 1]) / (2.0 * p.dt) - acc[n]).powi(2))
            .sum::<f64>()
            .sqrt()
            / ((vel.len() - 2) as f64).sqrt();
        // The central difference errs by ~(ω dt)²/6 ≈ 0.1 % near the top mode; a one-step
        // shift errs by ~ω·dt ≈ 8 %. RMS over the record: aligned under 1 % of the signal
        // and a tenth of the shifted comparison.
        assert!(
            aligned < 0.01 * scale,
            "aligned {aligned:.3e} vs rms {scale:.3e}"
        );
        assert!(
            aligned < 0.1 * shifted,
            "aligned {aligned:.3e}, shifted {shifted:.3e}"
        );
    }

    #[test]
    fn step_is_checked_against_the_linearised_top_mode() {
        // dt = 2e-4 s passes the shaft-only bound (ω ≥ 6191 rad/s gives 2.2e-4 s) but not
        // the linearised top mode with the contacts (1334 Hz gives 1.66e-4 s).
        let mut raw = Params::paper_rig_raw();
        raw.sim.dt = 2e-4;
        raw.output.rate_hz = 5000.0;
        let p = Params::from_raw(&raw, &Catalogue::builtin()).unwrap();
        let err = prepare(&p).unwrap_err().to_string();
        assert!(
            err.contains("sim.dt: too large for RK4: the linearised top mode"),
            "{err}"
        );
        raw.sim.dt = 1.5e-4;
        let p = Params::from_raw(&raw, &Catalogue::builtin()).unwrap();
        assert!(prepare(&p).is_ok());
    }

    #[test]
    fn outer_race_window_catches_the_ball_at_the_defect() {
        let mut raw = Params::paper_rig_raw();
        raw.defect.kind = "outer".into();
        raw.bearing.cage_phase0 = std::f64::consts::PI; // ball 1 at the load-zone centre
        let p = Params::from_raw(&raw, &Catalogue::builtin()).unwrap();
        let m = Model::new(&p);
        let (y, z) = (-14e-6, 0.0);
        let healthy = {
            let mut raw = raw.clone();
            raw.defect.kind = "none".into();
            Model::new(&Params::from_raw(&raw, &Catalogue::builtin()).unwrap())
        };
        // At t = 0 ball 1 sits in the groove: less support than the healthy bearing.
        let ph = m.phase_at(0.0);
        assert!(m.bearing_force(0, &ph, y, z).0 < healthy.bearing_force(0, &ph, y, z).0);
        // Half a ball pitch later no ball is in the groove.
        let t = std::f64::consts::PI / 17.0 / m.omega_cage();
        let ph = m.phase_at(t);
        let (a, b) = (
            m.bearing_force(0, &ph, y, z),
            healthy.bearing_force(0, &ph, y, z),
        );
        assert_eq!(a, b);
        // Bearing 2 never sees bearing 1's defect.
        let ph = m.phase_at(0.0);
        assert_eq!(
            m.bearing_force(1, &ph, y, z),
            healthy.bearing_force(1, &ph, y, z)
        );
    }
}
