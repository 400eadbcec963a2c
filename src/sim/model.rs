//! The equations of motion of the paper's eq. 9 with the resolutions listed in
//! [`crate::sim`]: forces on the 18 degrees of freedom, the accelerations that RK4
//! integrates, and the tangent stiffness that the static solve and the linearisation use.
//!
//! Degrees of freedom: node i of the chain d1, r1 … r6, d2, r7 has y at `2i` and z at
//! `2i + 1`. Every constant is computed once in [`Model::new`]; [`Model::accel`] allocates
//! nothing and calls no trigonometric function: the caller passes the shaft and cage
//! phasors ([`Phase`]), and the balls and teeth are handled in the rotating frame.

use super::params::{BEARING_NODES, DefectKind, MAX_BALLS, MAX_TEETH, Node, Params};
use std::f64::consts::PI;

/// Degrees of freedom.
pub const N_DOF: usize = 18;

/// The time-dependent angles at which the forces are evaluated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phase {
    /// Time, s.
    pub t: f64,
    /// (cos ωt, sin ωt) of the shaft angle.
    pub shaft: (f64, f64),
    /// (cos θ_c, sin θ_c) of the cage angle θ_c = θ_0 + ω_c t (+ slip).
    pub cage: (f64, f64),
    /// The cage angle θ_c itself, rad (where ball 1 is).
    pub cage_angle: f64,
    /// Spin angle of the balls since t = 0, rad (ω_bs t, + slip).
    pub spin_angle: f64,
}

/// How the defect window is found at a given time.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Window {
    None,
    /// Ball `ball` meets a race through its groove while its spin angle (from `spin0`),
    /// taken modulo 2π, lies within the half-width of 0 (inner race) or π (outer race):
    /// eq. 2 with resolution 2.
    Ball {
        ball: usize,
        spin0: f64,
    },
    /// A race groove centred at the angle `angle0 + rate·t` (rad; rate 0 for the outer
    /// race, ω for the inner race): the ball whose angle is within the half-width of it
    /// sits in the groove.
    Race {
        angle0: f64,
        rate: f64,
    },
}

/// The rotor model: every constant of the equations of motion, precomputed.
#[derive(Debug, Clone)]
pub struct Model {
    mass: [f64; 9],
    inv_mass: [f64; N_DOF],
    k_r: f64,
    damping: [f64; N_DOF],
    gravity: [f64; N_DOF],
    /// Unbalance force amplitude m·e·ω² of d1 and d2, N.
    unbalance: [f64; 2],
    /// (cos, sin) of the d2 unbalance phase.
    phase2: (f64, f64),
    omega: f64,
    omega_cage: f64,
    omega_spin: f64,
    cage0: f64,
    // Bearings (all alike). Ball arrays are padded with zeros to a multiple of 4.
    z: usize,
    z_pad: usize,
    ball_c: [f64; MAX_BALLS],
    ball_s: [f64; MAX_BALLS],
    k_hertz: f64,
    exponent: f64,
    three_halves: bool,
    clearance: f64,
    // Coupling.
    n_teeth: usize,
    tooth_c: [f64; MAX_TEETH],
    tooth_s: [f64; MAX_TEETH],
    k_g: f64,
    /// φ_g·l_g, m: the torque term of eq. 7.
    preload: f64,
    /// k_g·n/2, N/m: the exact coupling stiffness while every tooth is in contact.
    k_all_teeth: f64,
    e_g0: f64,
    relative: bool,
    // Defect.
    window: Window,
    defect_bearing: usize,
    defect_depth: f64,
    defect_half: f64,
    inv_pitch: f64,
}

impl Model {
    /// Builds the model of validated parameters.
    pub fn new(p: &Params) -> Model {
        let omega = p.omega();
        let gamma = p.geometry.gamma();
        let d = p.geometry.ball_diameter_m;
        let pd = p.geometry.pitch_diameter_m;
        // Cage and ball-spin rates with the outer race fixed (resolutions 2 and 3).
        let omega_cage = 0.5 * omega * (1.0 - gamma);
        let omega_spin = omega * pd / (2.0 * d) * (1.0 - gamma * gamma);

        let mut inv_mass = [0.0; N_DOF];
        let mut gravity = [0.0; N_DOF];
        for (i, m) in p.mass_kg.iter().enumerate() {
            inv_mass[2 * i] = 1.0 / m;
            inv_mass[2 * i + 1] = 1.0 / m;
            gravity[2 * i] = -m * p.g;
        }
        let mut damping = [0.0; N_DOF];
        let mut set_damping = |node: Node, c: f64| {
            damping[2 * node.index()] = c;
            damping[2 * node.index() + 1] = c;
        };
        set_damping(Node::D1, p.c_d);
        set_damping(Node::D2, p.c_d);
        set_damping(Node::R1, p.c_b);
        set_damping(Node::R2, p.c_b);
        if p.c_b_on_bearing3 {
            set_damping(Node::R7, p.c_b);
        }

        let z = p.geometry.n_elements as usize;
        let mut ball_c = [0.0; MAX_BALLS];
        let mut ball_s = [0.0; MAX_BALLS];
        for j in 0..z {
            let a = 2.0 * PI * j as f64 / z as f64;
            ball_c[j] = a.cos();
            ball_s[j] = a.sin();
        }
        let n = p.n_teeth;
        let mut tooth_c = [0.0; MAX_TEETH];
        let mut tooth_s = [0.0; MAX_TEETH];
        for i in 0..n {
            let a = 2.0 * PI * i as f64 / n as f64;
            tooth_c[i] = a.cos();
            tooth_s[i] = a.sin();
        }

        let pitch = 2.0 * PI / z as f64;
        let window = match p.defect.kind {
            DefectKind::None => Window::None,
            DefectKind::Ball { ball, spin_phase0 } => Window::Ball {
                ball,
                spin0: spin_phase0,
            },
            // The load-zone centre is at θ = π (−y, under gravity).
            DefectKind::Outer {
                angle_from_load_zone,
            } => Window::Race {
                angle0: PI + angle_from_load_zone,
                rate: 0.0,
            },
            DefectKind::Inner { phase0 } => Window::Race {
                angle0: PI + phase0,
                rate: omega,
            },
        };
        let half = p.defect_half_angle_rad();
        Model {
            mass: p.mass_kg,
            inv_mass,
            k_r: p.k_r,
            damping,
            gravity,
            unbalance: [
                p.mass_kg[Node::D1.index()] * p.eccentricity_m[0] * omega * omega,
                p.mass_kg[Node::D2.index()] * p.eccentricity_m[1] * omega * omega,
            ],
            phase2: (p.unbalance_phase2_rad.cos(), p.unbalance_phase2_rad.sin()),
            omega,
            omega_cage,
            omega_spin,
            cage0: p.cage_phase0_rad,
            z,
            z_pad: z.div_ceil(4) * 4,
            ball_c,
            ball_s,
            k_hertz: p.k_hertz,
            exponent: p.exponent,
            three_halves: (p.exponent - 1.5).abs() < 1e-15,
            clearance: p.clearance_m,
            n_teeth: n,
            tooth_c,
            tooth_s,
            k_g: p.k_g,
            preload: p.phi_g * p.l_g,
            k_all_teeth: 0.5 * p.k_g * n as f64,
            e_g0: p.e_g0,
            relative: p.coupling_relative_motion,
            window,
            defect_bearing: p.defect.bearing,
            defect_depth: p.defect_depth_m(),
            // For race windows the half-width is measured in ball pitches.
            defect_half: match window {
                Window::Race { .. } => half / pitch,
                _ => half,
            },
            inv_pitch: 1.0 / pitch,
        }
    }

    /// Shaft speed, rad/s.
    pub fn omega(&self) -> f64 {
        self.omega
    }

    /// Cage speed, rad/s.
    pub fn omega_cage(&self) -> f64 {
        self.omega_cage
    }

    /// Ball spin speed, rad/s.
    pub fn omega_spin(&self) -> f64 {
        self.omega_spin
    }

    /// Node masses, kg, chain order.
    pub fn masses(&self) -> &[f64; 9] {
        &self.mass
    }

    /// Cage angle at time `t`, rad.
    pub fn cage_angle(&self, t: f64) -> f64 {
        self.cage0 + self.omega_cage * t
    }

    /// The phase at time `t`, computed directly (the integrator advances it by rotations).
    pub fn phase_at(&self, t: f64) -> Phase {
        let (s, c) = (self.omega * t).sin_cos();
        let (sc, cc) = self.cage_angle(t).sin_cos();
        Phase {
            t,
            shaft: (c, s),
            cage: (cc, sc),
            cage_angle: self.cage_angle(t),
            spin_angle: self.omega_spin * t,
        }
    }

    /// Which ball of the defective bearing meets the defect at this phase, if any.
    #[inline(always)]
    fn defect_ball(&self, ph: &Phase) -> Option<usize> {
        match self.window {
            Window::None => None,
            Window::Ball { ball, spin0 } => {
                let psi = (spin0 + ph.spin_angle).rem_euclid(PI);
                (psi <= self.defect_half || psi >= PI - self.defect_half).then_some(ball)
            }
            Window::Race { angle0, rate } => {
                // Position of the defect in ball pitches from ball 1.
                let x = (angle0 + rate * ph.t - ph.cage_angle) * self.inv_pitch;
                let k = x.round();
                ((x - k).abs() <= self.defect_half)
                    .then(|| (k as i64).rem_euclid(self.z as i64) as usize)
            }
        }
    }

    #[inline(always)]
    fn contact(&self, delta: f64) -> f64 {
        if delta <= 0.0 {
            0.0
        } else if self.three_halves {
            self.k_hertz * delta * delta.sqrt()
        } else {
            self.k_hertz * delta.powf(self.exponent)
        }
    }

    /// Force of bearing `b` (0..3) on its shaft node at displacement (y, z), N (eqs. 1–4).
    #[inline(always)]
    pub fn bearing_force(&self, b: usize, ph: &Phase, y: f64, z: f64) -> (f64, f64) {
        let (cc, sc) = ph.cage;
        // Displacement in the cage frame: ball j sits at ψ_j = 2πj/Z there.
        let yp = y * cc + z * sc;
        let zp = -y * sc + z * cc;
        let mu = self.clearance;
        let (mut a, mut bb) = ([0.0f64; 4], [0.0f64; 4]);
        let cb = &self.ball_c[..self.z_pad];
        let sb = &self.ball_s[..self.z_pad];
        if self.three_halves {
            // Padded balls have cos = sin = 0, so δ = −μ ≤ 0 and no force.
            for (c4, s4) in cb.chunks_exact(4).zip(sb.chunks_exact(4)) {
                for l in 0..4 {
                    let d = (yp * c4[l] + zp * s4[l] - mu).max(0.0);
                    let f = d * d.sqrt();
                    a[l] += f * c4[l];
                    bb[l] += f * s4[l];
                }
            }
        } else {
            for (c4, s4) in cb.chunks_exact(4).zip(sb.chunks_exact(4)) {
                for l in 0..4 {
                    let d = (yp * c4[l] + zp * s4[l] - mu).max(0.0);
                    let f = if d > 0.0 { d.powf(self.exponent) } else { 0.0 };
                    a[l] += f * c4[l];
                    bb[l] += f * s4[l];
                }
            }
        }
        let mut sa = self.k_hertz * ((a[0] + a[1]) + (a[2] + a[3]));
        let mut sbv = self.k_hertz * ((bb[0] + bb[1]) + (bb[2] + bb[3]));
        if b == self.defect_bearing
            && let Some(k) = self.defect_ball(ph)
        {
            // The groove adds clearance to ball k (eq. 3): swap its healthy contact force
            // for the deepened one.
            let d = yp * self.ball_c[k] + zp * self.ball_s[k] - mu;
            let df = self.contact(d - self.defect_depth) - self.contact(d);
            sa += df * self.ball_c[k];
            sbv += df * self.ball_s[k];
        }
        // Back to the fixed frame; balls push the shaft away from them (eq. 4).
        (-(cc * sa - sc * sbv), -(sc * sa + cc * sbv))
    }

    /// The misalignment vector e = (e_g0 + y_r3 − y_r2, z_r3 − z_r2) of resolution 5, m.
    #[inline(always)]
    fn misalignment(&self, q: &[f64; N_DOF]) -> (f64, f64) {
        if self.relative {
            (self.e_g0 + q[6] - q[4], q[7] - q[5])
        } else {
            (self.e_g0, 0.0)
        }
    }

    /// Gear-coupling force on r2 (its opposite acts on r3), N (eqs. 5–8).
    #[inline(always)]
    pub fn coupling_force(&self, ph: &Phase, q: &[f64; N_DOF]) -> (f64, f64) {
        let (ey, ez) = self.misalignment(q);
        // While |e| ≤ φ_g·l_g every tooth stays loaded and the sum over equally spaced teeth
        // is exactly linear: Σ sin φ_i = 0, Σ sin² φ_i = n/2, Σ sin φ_i cos φ_i = 0 (n ≥ 3).
        if ey * ey + ez * ez <= self.preload * self.preload {
            return (self.k_all_teeth * ey, self.k_all_teeth * ez);
        }
        let (c, s) = ph.shaft;
        // e·(sin φ_i, cos φ_i) with φ_i = ωt + ψ_i is a·sin ψ_i + b·cos ψ_i.
        let a = ey * c - ez * s;
        let b = ey * s + ez * c;
        let (mut ss, mut sc) = (0.0, 0.0);
        for i in 0..self.n_teeth {
            let (ci, si) = (self.tooth_c[i], self.tooth_s[i]);
            let f = (self.preload + a * si + b * ci).max(0.0);
            ss += f * si;
            sc += f * ci;
        }
        let (ss, sc) = (self.k_g * ss, self.k_g * sc);
        // F_y = Σ F_i sin φ_i, F_z = Σ F_i cos φ_i (eq. 8 with θ = φ_i).
        (ss * c + sc * s, sc * c - ss * s)
    }

    /// Sum of the forces on every degree of freedom, N. `unbalance = false` gives the
    /// static problem (gravity, contacts, coupling, shaft springs).
    #[inline(always)]
    pub fn forces(
        &self,
        ph: &Phase,
        q: &[f64; N_DOF],
        v: &[f64; N_DOF],
        unbalance: bool,
        f: &mut [f64; N_DOF],
    ) {
        *f = self.gravity;
        if unbalance {
            let (c, s) = ph.shaft;
            f[0] += self.unbalance[0] * s;
            f[1] += self.unbalance[0] * c;
            let (c2, s2) = self.phase2;
            let (cs, ss) = (c * c2 - s * s2, s * c2 + c * s2);
            f[14] += self.unbalance[1] * ss;
            f[15] += self.unbalance[1] * cs;
        }
        for a in 0..N_DOF - 2 {
            let fs = self.k_r * (q[a + 2] - q[a]);
            f[a] += fs;
            f[a + 2] -= fs;
        }
        for i in 0..N_DOF {
            f[i] -= self.damping[i] * v[i];
        }
        for (b, node) in BEARING_NODES.iter().enumerate() {
            let i = 2 * node.index();
            let (fy, fz) = self.bearing_force(b, ph, q[i], q[i + 1]);
            f[i] += fy;
            f[i + 1] += fz;
        }
        let (gy, gz) = self.coupling_force(ph, q);
        f[4] += gy;
        f[5] += gz;
        f[6] -= gy;
        f[7] -= gz;
    }

    /// Accelerations of every degree of freedom, m/s²: the right-hand side of eq. 9.
    #[inline(always)]
    pub fn accel(&self, ph: &Phase, q: &[f64; N_DOF], v: &[f64; N_DOF], out: &mut [f64; N_DOF]) {
        self.forces(ph, q, v, true, out);
        for (a, im) in out.iter_mut().zip(&self.inv_mass) {
            *a *= im;
        }
    }

    /// Tangent stiffness −∂F/∂q at displacement `q`, N/m (contacts and coupling
    /// linearised about their current state).
    pub fn stiffness(&self, ph: &Phase, q: &[f64; N_DOF]) -> [[f64; N_DOF]; N_DOF] {
        let mut k = [[0.0; N_DOF]; N_DOF];
        for a in 0..N_DOF - 2 {
            k[a][a] += self.k_r;
            k[a + 2][a + 2] += self.k_r;
            k[a][a + 2] -= self.k_r;
            k[a + 2][a] -= self.k_r;
        }
        for (b, node) in BEARING_NODES.iter().enumerate() {
            let i = 2 * node.index();
            let kb = self.bearing_stiffness(b, ph, q[i], q[i + 1]);
            for r in 0..2 {
                for c in 0..2 {
                    k[i + r][i + c] += kb[r][c];
                }
            }
        }
        let j = self.coupling_stiffness(ph, q);
        for r in 0..2 {
            for c in 0..2 {
                k[4 + r][4 + c] += j[r][c];
                k[6 + r][6 + c] += j[r][c];
                k[4 + r][6 + c] -= j[r][c];
                k[6 + r][4 + c] -= j[r][c];
            }
        }
        k
    }

    /// Contact stiffness of bearing `b`, N/m (2×2, y then z).
    pub fn bearing_stiffness(&self, b: usize, ph: &Phase, y: f64, z: f64) -> [[f64; 2]; 2] {
        let (cc, sc) = ph.cage;
        let defect = if b == self.defect_bearing {
            self.defect_ball(ph)
        } else {
            None
        };
        let mut k = [[0.0; 2]; 2];
        for j in 0..self.z {
            let (c, s) = (
                cc * self.ball_c[j] - sc * self.ball_s[j],
                sc * self.ball_c[j] + cc * self.ball_s[j],
            );
            let mut d = y * c + z * s - self.clearance;
            if defect == Some(j) {
                d -= self.defect_depth;
            }
            if d > 0.0 {
                let kn = self.k_hertz * self.exponent * d.powf(self.exponent - 1.0);
                k[0][0] += kn * c * c;
                k[0][1] += kn * c * s;
                k[1][0] += kn * c * s;
                k[1][1] += kn * s * s;
            }
        }
        k
    }

    /// ∂F_g/∂e of the coupling, N/m (2×2).
    fn coupling_stiffness(&self, ph: &Phase, q: &[f64; N_DOF]) -> [[f64; 2]; 2] {
        if !self.relative {
            return [[0.0; 2]; 2];
        }
        let (ey, ez) = self.misalignment(q);
        let (c, s) = ph.shaft;
        let mut k = [[0.0; 2]; 2];
        for i in 0..self.n_teeth {
            // sin φ_i, cos φ_i
            let sp = self.tooth_s[i] * c + self.tooth_c[i] * s;
            let cp = self.tooth_c[i] * c - self.tooth_s[i] * s;
            if self.preload + ey * sp + ez * cp > 0.0 {
                k[0][0] += self.k_g * sp * sp;
                k[0][1] += self.k_g * sp * cp;
                k[1][0] += self.k_g * sp * cp;
                k[1][1] += self.k_g * cp * cp;
            }
        }
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> Model {
        Model::new(&Params::paper_rig())
    }

    #[test]
    fn bearing_force_matches_a_direct_sum_over_balls() {
        let m = model();
        let t = 0.0123;
        let ph = m.phase_at(t);
        let (y, z) = (-13e-6, 2e-6);
        let (fy, fz) = m.bearing_force(0, &ph, y, z);
        // Direct eqs. 3–4 with every ball's angle computed by sin/cos.
        let (mut ry, mut rz) = (0.0, 0.0);
        for j in 0..17 {
            let th = m.cage_angle(t) + 2.0 * PI * j as f64 / 17.0;
            let d = y * th.cos() + z * th.sin() - 1e-5;
            if d > 0.0 {
                let f = 1.15e10 * d.powf(1.5);
                ry -= f * th.cos();
                rz -= f * th.sin();
            }
        }
        assert!((fy - ry).abs() < 1e-9 * ry.abs(), "{fy} vs {ry}");
        assert!((fz - rz).abs() < 1e-9 * ry.abs(), "{fz} vs {rz}");
        assert!(fy > 0.0, "a shaft below centre is pushed up");
    }

    #[test]
    fn coupling_closed_form_matches_the_tooth_sum() {
        let m = model();
        let ph = m.phase_at(0.037);
        // Direct eq. 7–8 at a misalignment below the preload (all teeth loaded).
        let (ey, ez) = (12e-6, -7e-6);
        let mut q = [0.0; N_DOF];
        q[6] = ey - 1e-5; // e_y = e_g0 + y_r3 - y_r2
        q[7] = ez;
        let (gy, gz) = m.coupling_force(&ph, &q);
        let (mut ry, mut rz) = (0.0, 0.0);
        for i in 0..30 {
            let phi = m.omega() * 0.037 + 2.0 * PI * i as f64 / 30.0;
            let f = 1e6 * (1.11e-3 * 0.03 + ey * phi.sin() + ez * phi.cos()).max(0.0);
            ry += f * phi.sin();
            rz += f * phi.cos();
        }
        assert!((gy - ry).abs() < 1e-9 * ry.abs(), "{gy} vs {ry}");
        assert!((gz - rz).abs() < 1e-9 * ry.abs(), "{gz} vs {rz}");
        // Beyond the preload some teeth unload and the loop is used; compare again.
        let (ey, ez) = (60e-6, 10e-6);
        q[6] = ey - 1e-5;
        q[7] = ez;
        let (gy, gz) = m.coupling_force(&ph, &q);
        let (mut ry, mut rz) = (0.0, 0.0);
        for i in 0..30 {
            let phi = m.omega() * 0.037 + 2.0 * PI * i as f64 / 30.0;
            let f = 1e6 * (1.11e-3 * 0.03 + ey * phi.sin() + ez * phi.cos()).max(0.0);
            ry += f * phi.sin();
            rz += f * phi.cos();
        }
        assert!((gy - ry).abs() < 1e-9 * ry.abs(), "{gy} vs {ry}");
        assert!((gz - rz).abs() < 1e-9 * ry.abs(), "{gz} vs {rz}");
    }

    #[test]
    fn stiffness_is_the_derivative_of_the_forces() {
        let m = model();
        let ph = m.phase_at(0.0);
        let mut q = [0.0; N_DOF];
        for i in 0..9 {
            q[2 * i] = -14e-6 - 1e-7 * i as f64;
            q[2 * i + 1] = 1e-7 * i as f64;
        }
        let k = m.stiffness(&ph, &q);
        let v = [0.0; N_DOF];
        let h = 1e-10;
        for j in 0..N_DOF {
            let (mut qp, mut qm) = (q, q);
            qp[j] += h;
            qm[j] -= h;
            let (mut fp, mut fm) = ([0.0; N_DOF], [0.0; N_DOF]);
            m.forces(&ph, &qp, &v, false, &mut fp);
            m.forces(&ph, &qm, &v, false, &mut fm);
            for i in 0..N_DOF {
                let num = -(fp[i] - fm[i]) / (2.0 * h);
                assert!(
                    (num - k[i][j]).abs() < 1e-4 * 5e7,
                    "K[{i}][{j}] = {} vs numeric {num}",
                    k[i][j]
                );
            }
        }
    }
}
