//! Solving the model: the static equilibrium under gravity (Newton on the nonlinear static
//! problem), the linearised natural frequencies at that point, and the fixed-step RK4
//! integrator that advances the state without allocating or calling a trigonometric
//! function per step (the shaft and cage phasors advance by precomputed rotations and are
//! re-synchronised from the exact angle every [`RESYNC_STEPS`] steps).

use super::model::{Model, N_DOF, Phase};
use super::params::{BEARING_NODES, Params, RK4_STABILITY_LIMIT, RK4_STABILITY_MARGIN, Slip};
use std::borrow::Borrow;
use std::f64::consts::PI;

/// Steps between exact recomputations of the phasors (the rotation recurrence drifts by
/// rounding only, ~1e-16 per step).
pub const RESYNC_STEPS: u64 = 4096;

/// Why the solver could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// Newton did not converge on the static problem.
    #[error(
        "static equilibrium not found: residual {residual_n:.3e} N after {iterations} Newton iterations"
    )]
    StaticDiverged {
        /// Largest force residual left, N.
        residual_n: f64,
        /// Iterations done.
        iterations: usize,
    },
    /// The tangent stiffness is singular (the rotor is not held, e.g. no ball in contact).
    #[error("static equilibrium: singular stiffness (is the rotor supported?)")]
    Singular,
}

/// The static equilibrium under gravity at t = 0.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StaticSolution {
    /// Displacements, m (y at 2i, z at 2i+1, chain order).
    pub q: [f64; N_DOF],
    /// Force of each bearing on the shaft (y, z), N.
    pub bearing_loads_n: [[f64; 2]; 3],
    /// Coupling force on r2 (y, z), N.
    pub coupling_force_n: [f64; 2],
    /// Largest force residual, N.
    pub residual_n: f64,
    /// Newton iterations used.
    pub iterations: usize,
}

/// Solves the static problem F(q) = 0 (gravity, contacts, coupling, shaft springs; no
/// unbalance, no velocity) by Newton's method with backtracking.
///
/// # Errors
/// [`SolveError`] when Newton fails or the stiffness is singular.
pub fn static_equilibrium(model: &Model, params: &Params) -> Result<StaticSolution, SolveError> {
    let ph = model.phase_at(0.0);
    let zero = [0.0; N_DOF];
    // Start below the clearance by a Stribeck estimate of the ball deflection so that the
    // bottom balls touch and the stiffness is regular: Q_max ≈ 5 W/Z per bearing.
    let w_bearing = params.weight_n() / 3.0;
    let z = f64::from(params.geometry.n_elements);
    let q_max = 5.0 * w_bearing / z;
    let defl = (q_max.max(1e-3) / params.k_hertz).powf(1.0 / params.exponent);
    let mut q = [0.0; N_DOF];
    for i in 0..9 {
        q[2 * i] = -(params.clearance_m + 2.0 * defl);
    }
    let scale = params.weight_n().max(1.0);
    let norm = |f: &[f64; N_DOF]| f.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut f = [0.0; N_DOF];
    model.forces(&ph, &q, &zero, false, &mut f);
    let mut res = norm(&f);
    let max_iter = 200;
    let mut it = 0;
    while res > 1e-10 * scale && it < max_iter {
        it += 1;
        let k = model.stiffness(&ph, &q);
        // K dq = F  (F = −K·(q* − q) to first order).
        let dq = solve_linear(k, f).ok_or(SolveError::Singular)?;
        let mut step = 1.0;
        loop {
            let mut qn = q;
            for i in 0..N_DOF {
                qn[i] += step * dq[i];
            }
            let mut fnew = [0.0; N_DOF];
            model.forces(&ph, &qn, &zero, false, &mut fnew);
            let rn = norm(&fnew);
            if rn < res || step < 1e-6 {
                q = qn;
                f = fnew;
                res = rn;
                break;
            }
            step *= 0.5;
        }
    }
    if res > 1e-8 * scale {
        return Err(SolveError::StaticDiverged {
            residual_n: res,
            iterations: it,
        });
    }
    let mut bearing_loads_n = [[0.0; 2]; 3];
    for (b, node) in BEARING_NODES.iter().enumerate() {
        let i = 2 * node.index();
        let (fy, fz) = model.bearing_force(b, &ph, q[i], q[i + 1]);
        bearing_loads_n[b] = [fy, fz];
    }
    let (gy, gz) = model.coupling_force(&ph, &q);
    Ok(StaticSolution {
        q,
        bearing_loads_n,
        coupling_force_n: [gy, gz],
        residual_n: res,
        iterations: it,
    })
}

/// Gaussian elimination with partial pivoting; `None` for a singular matrix.
fn solve_linear(mut a: [[f64; N_DOF]; N_DOF], mut b: [f64; N_DOF]) -> Option<[f64; N_DOF]> {
    let amax = a
        .iter()
        .flat_map(|r| r.iter())
        .fold(0.0f64, |m, x| m.max(x.abs()));
    for col in 0..N_DOF {
        let p = (col..N_DOF).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[p][col].abs() <= 1e-13 * amax {
            return None;
        }
        a.swap(col, p);
        b.swap(col, p);
        let pivot_row = a[col];
        for r in col + 1..N_DOF {
            let m = a[r][col] / pivot_row[col];
            if m != 0.0 {
                for (x, pv) in a[r][col..].iter_mut().zip(&pivot_row[col..]) {
                    *x -= m * pv;
                }
                b[r] -= m * b[col];
            }
        }
    }
    let mut x = [0.0; N_DOF];
    for r in (0..N_DOF).rev() {
        let mut s = b[r];
        for c in r + 1..N_DOF {
            s -= a[r][c] * x[c];
        }
        x[r] = s / a[r][r];
    }
    Some(x)
}

/// Undamped natural frequencies (Hz, ascending) of the model linearised at `q`: the
/// eigenvalues of M^-1/2 K M^-1/2 by cyclic Jacobi rotations.
pub fn natural_frequencies_hz(model: &Model, q: &[f64; N_DOF]) -> Vec<f64> {
    let k = model.stiffness(&model.phase_at(0.0), q);
    let m = model.masses();
    let mut a = [[0.0; N_DOF]; N_DOF];
    for i in 0..N_DOF {
        for j in 0..N_DOF {
            a[i][j] = k[i][j] / (m[i / 2] * m[j / 2]).sqrt();
        }
    }
    let mut lambda = symmetric_eigenvalues(a);
    lambda.sort_by(f64::total_cmp);
    lambda
        .into_iter()
        .map(|l| l.max(0.0).sqrt() / (2.0 * PI))
        .collect()
}

fn symmetric_eigenvalues(mut a: [[f64; N_DOF]; N_DOF]) -> Vec<f64> {
    let n = N_DOF;
    for _sweep in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let diag: f64 = (0..n).map(|i| a[i][i] * a[i][i]).sum();
        if off <= 1e-30 * diag {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                if a[p][q].abs() <= 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // A ← Jᵀ A J with the rotation J in the (p, q) plane: columns, then rows.
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (rp, rq) = (a[p], a[q]);
                for (k, (apk, aqk)) in rp.iter().zip(&rq).enumerate() {
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
            }
        }
    }
    (0..n).map(|i| a[i][i]).collect()
}

/// The RK4 stability check of the parameters at the linearised top frequency: `Err` with
/// the message when ω_max·dt exceeds the limit with margin.
///
/// # Errors
/// A message for `sim.dt` naming the top frequency and the largest acceptable step.
pub fn check_step(natural_hz: &[f64], dt: f64) -> Result<(), String> {
    let w = natural_hz.iter().fold(0.0f64, |m, f| m.max(*f)) * 2.0 * PI;
    let limit = RK4_STABILITY_LIMIT * RK4_STABILITY_MARGIN;
    if w * dt > limit {
        return Err(format!(
            "too large for RK4: the linearised top mode is {:.0} Hz, omega*dt = {:.2} > {limit:.2}; \
             use dt <= {:.2e} s",
            w / (2.0 * PI),
            w * dt,
            limit / w
        ));
    }
    Ok(())
}

#[derive(Debug, Clone, Copy)]
struct Rot {
    c: f64,
    s: f64,
}

impl Rot {
    fn of(angle: f64) -> Rot {
        let (s, c) = angle.sin_cos();
        Rot { c, s }
    }
    /// Rotation by a small angle (|a| < 1e-2) without trigonometric calls: Taylor series
    /// to a⁶ and a⁷, exact in double precision there.
    #[inline(always)]
    fn small(a: f64) -> Rot {
        let a2 = a * a;
        Rot {
            c: 1.0 - a2 / 2.0 * (1.0 - a2 / 12.0 * (1.0 - a2 / 30.0)),
            s: a * (1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0))),
        }
    }
    #[inline(always)]
    fn then(self, r: Rot) -> Rot {
        Rot {
            c: self.c * r.c - self.s * r.s,
            s: self.s * r.c + self.c * r.s,
        }
    }
}

/// Fixed-step RK4 on eq. 9. Time is `step · dt` exactly (an integer step count, no
/// accumulated rounding). `M` is how the model is held: `&Model` to borrow it, `Model` to
/// own it (a long-lived sample stream).
#[derive(Debug, Clone)]
pub struct Integrator<M: Borrow<Model> = Model> {
    model: M,
    dt: f64,
    step: u64,
    /// Displacements, m.
    pub q: [f64; N_DOF],
    /// Velocities, m/s.
    pub v: [f64; N_DOF],
    /// Accelerations of the state *before* the last step (RK4's first stage), m/s².
    pub a: [f64; N_DOF],
    shaft: Rot,
    cage: Rot,
    half_shaft: Rot,
    half_cage: Rot,
    /// Extra cage angle accumulated by slip, rad.
    slip_angle: f64,
    slip: Option<SlipState>,
}

/// The Ornstein–Uhlenbeck slip process ε, advanced once per step.
#[derive(Debug, Clone)]
struct SlipState {
    eps: f64,
    /// exp(−dt/τ).
    decay: f64,
    /// σ·√(1 − decay²): keeps the stationary RMS at σ.
    kick: f64,
    rng: u64,
}

impl SlipState {
    #[inline]
    fn advance(&mut self) {
        // Irwin–Hall: the sum of 4 uniforms, centred and scaled, is near-Gaussian with unit
        // variance, and costs no logarithm.
        let mut rng = crate::rng::Rng::new(self.rng);
        let s = rng.uniform() + rng.uniform() + rng.uniform() + rng.uniform();
        self.rng = rng.state();
        self.eps = self.decay * self.eps + self.kick * (s - 2.0) * 3.0f64.sqrt();
    }
}

impl<M: Borrow<Model>> Integrator<M> {
    /// An integrator at t = 0 from displacement `q` and velocity `v`, with the random
    /// slip of `slip` if given.
    pub fn with_slip(
        model: M,
        dt: f64,
        q: [f64; N_DOF],
        v: [f64; N_DOF],
        slip: Option<Slip>,
    ) -> Self {
        let mut it = Integrator::new(model, dt, q, v);
        it.slip = slip.map(|s| {
            let decay = (-dt / s.correlation_s).exp();
            SlipState {
                eps: 0.0,
                decay,
                kick: s.rms * (1.0 - decay * decay).sqrt(),
                rng: s.seed ^ 0x5851_f42d_4c95_7f2d,
            }
        });
        it
    }

    /// An integrator at t = 0 from displacement `q` and velocity `v`.
    pub fn new(model: M, dt: f64, q: [f64; N_DOF], v: [f64; N_DOF]) -> Self {
        let mr: &Model = model.borrow();
        let (cage, half_shaft, half_cage) = (
            Rot::of(mr.cage_angle(0.0)),
            Rot::of(mr.omega() * 0.5 * dt),
            Rot::of(mr.omega_cage() * 0.5 * dt),
        );
        let mut it = Integrator {
            model,
            dt,
            step: 0,
            q,
            v,
            a: [0.0; N_DOF],
            shaft: Rot::of(0.0),
            cage,
            half_shaft,
            half_cage,
            slip_angle: 0.0,
            slip: None,
        };
        it.resync();
        it
    }

    fn resync(&mut self) {
        let t = self.time();
        let m: &Model = self.model.borrow();
        self.shaft = Rot::of(m.omega() * t);
        self.cage = Rot::of(m.cage_angle(t) + self.slip_angle);
    }

    /// Current time, s.
    pub fn time(&self) -> f64 {
        self.step as f64 * self.dt
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// Advances one step of `dt`; afterwards [`Integrator::a`] holds the acceleration of
    /// the state before the step.
    #[inline]
    pub fn step(&mut self) {
        let h = self.dt;
        let t = self.time();
        let m: &Model = self.model.borrow();
        // Slip: the cage (and the balls' spin with it) runs at (1 + ε) times its speed
        // during this step.
        let (half_cage, eps) = match &mut self.slip {
            None => (self.half_cage, 0.0),
            Some(sl) => {
                sl.advance();
                (
                    Rot::small(0.5 * h * m.omega_cage() * (1.0 + sl.eps)),
                    sl.eps,
                )
            }
        };
        let shaft_mid = self.shaft.then(self.half_shaft);
        let cage_mid = self.cage.then(half_cage);
        let shaft_end = shaft_mid.then(self.half_shaft);
        let cage_end = cage_mid.then(half_cage);
        let extra = m.omega_cage() * eps * h;
        let spin_ratio = m.omega_spin() / m.omega_cage();
        let cage_angle = m.cage_angle(t) + self.slip_angle;
        let spin_angle = m.omega_spin() * t + self.slip_angle * spin_ratio;
        let p0 = Phase {
            t,
            shaft: (self.shaft.c, self.shaft.s),
            cage: (self.cage.c, self.cage.s),
            cage_angle,
            spin_angle,
        };
        let pm = Phase {
            t: t + 0.5 * h,
            shaft: (shaft_mid.c, shaft_mid.s),
            cage: (cage_mid.c, cage_mid.s),
            cage_angle: cage_angle + 0.5 * (m.omega_cage() * h + extra),
            spin_angle: spin_angle + 0.5 * (m.omega_spin() * h + extra * spin_ratio),
        };
        let pe = Phase {
            t: t + h,
            shaft: (shaft_end.c, shaft_end.s),
            cage: (cage_end.c, cage_end.s),
            cage_angle: cage_angle + m.omega_cage() * h + extra,
            spin_angle: spin_angle + m.omega_spin() * h + extra * spin_ratio,
        };
        self.slip_angle += extra;
        let (q, v) = (self.q, self.v);
        let (q, v) = (&q, &v);
        let mut k1 = [0.0; N_DOF];
        m.accel(&p0, q, v, &mut k1);
        let mut q2 = [0.0; N_DOF];
        let mut v2 = [0.0; N_DOF];
        for i in 0..N_DOF {
            q2[i] = q[i] + 0.5 * h * v[i];
            v2[i] = v[i] + 0.5 * h * k1[i];
        }
        let mut k2 = [0.0; N_DOF];
        m.accel(&pm, &q2, &v2, &mut k2);
        let mut q3 = [0.0; N_DOF];
        let mut v3 = [0.0; N_DOF];
        for i in 0..N_DOF {
            q3[i] = q[i] + 0.5 * h * v2[i];
            v3[i] = v[i] + 0.5 * h * k2[i];
        }
        let mut k3 = [0.0; N_DOF];
        m.accel(&pm, &q3, &v3, &mut k3);
        let mut q4 = [0.0; N_DOF];
        let mut v4 = [0.0; N_DOF];
        for i in 0..N_DOF {
            q4[i] = q[i] + h * v3[i];
            v4[i] = v[i] + h * k3[i];
        }
        let mut k4 = [0.0; N_DOF];
        m.accel(&pe, &q4, &v4, &mut k4);
        let h6 = h / 6.0;
        for i in 0..N_DOF {
            self.q[i] += h6 * (v[i] + 2.0 * (v2[i] + v3[i]) + v4[i]);
            self.v[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
        self.a = k1;
        self.step += 1;
        if self.step.is_multiple_of(RESYNC_STEPS) {
            self.resync();
        } else {
            self.shaft = shaft_end;
            self.cage = cage_end;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_loads_carry_the_weight() {
        let p = Params::paper_rig();
        let m = Model::new(&p);
        let s = static_equilibrium(&m, &p).unwrap();
        let total: f64 = s.bearing_loads_n.iter().map(|l| l[0]).sum();
        assert!(
            (total - p.weight_n()).abs() < 1e-6 * p.weight_n(),
            "{total} vs {}",
            p.weight_n()
        );
        assert!(
            s.q[2] < -p.clearance_m,
            "bearing 1 sinks through its clearance"
        );
    }

    #[test]
    fn slip_process_has_the_requested_rms_and_correlation_time() {
        let p = Params::paper_rig();
        let m = Model::new(&p);
        let slip = Slip {
            rms: 0.01,
            correlation_s: 0.01,
            seed: 3,
        };
        let mut it = Integrator::with_slip(&m, 1e-5, [0.0; N_DOF], [0.0; N_DOF], Some(slip));
        let sl = it.slip.as_mut().unwrap();
        let n = 2_000_000; // 20 s = 2000 correlation times
        let lag = 1000; // one correlation time
        let mut xs = Vec::with_capacity(n);
        for _ in 0..n {
            sl.advance();
            xs.push(sl.eps);
        }
        let var = xs.iter().map(|x| x * x).sum::<f64>() / n as f64;
        let cov = xs.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (n - lag) as f64;
        // 2000 independent stretches: the RMS within 5 %, the lag-τ correlation near 1/e.
        assert!((var.sqrt() / 0.01 - 1.0).abs() < 0.05, "rms {}", var.sqrt());
        assert!(
            (cov / var - (-1.0f64).exp()).abs() < 0.06,
            "corr {}",
            cov / var
        );
    }

    #[test]
    fn jacobi_eigenvalues_of_a_spring_chain() {
        // Free-fixed chain of equal masses: closed-form eigenvalues 4 sin²((2k-1)π/(2(2n+1))).
        let mut a = [[0.0; N_DOF]; N_DOF];
        for i in 0..N_DOF {
            a[i][i] = 2.0;
            if i + 1 < N_DOF {
                a[i][i + 1] = -1.0;
                a[i + 1][i] = -1.0;
            }
        }
        a[N_DOF - 1][N_DOF - 1] = 1.0;
        let mut l = symmetric_eigenvalues(a);
        l.sort_by(f64::total_cmp);
        let n = N_DOF as f64;
        for (k, lk) in l.iter().enumerate() {
            let e = 4.0
                * ((2.0 * k as f64 + 1.0) * PI / (2.0 * (2.0 * n + 1.0)))
                    .sin()
                    .powi(2);
            assert!((lk - e).abs() < 1e-10, "{lk} vs {e}");
        }
    }

    #[test]
    fn rk4_is_fourth_order_on_the_healthy_model() {
        let p = Params::paper_rig();
        let m = Model::new(&p);
        let s = static_equilibrium(&m, &p).unwrap();
        let run = |dt: f64| {
            let mut it = Integrator::new(&m, dt, s.q, [0.0; N_DOF]);
            let n = (0.02 / dt).round() as usize;
            for _ in 0..n {
                it.step();
            }
            it.q[2]
        };
        let (a, b, c) = (run(4e-5), run(2e-5), run(1e-5));
        let ratio = (a - b) / (b - c);
        // Error ratio 2^4 = 16 for a fourth-order method (smooth contacts at this amplitude).
        assert!((10.0..24.0).contains(&ratio), "error ratio {ratio}");
    }
}
