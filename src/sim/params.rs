//! The simulator's parameters: the TOML schema of `config/paper_rig.toml` ([`RawParams`],
//! serde, unknown keys rejected) and the validated [`Params`] that the model is built from.
//!
//! Validation collects every problem with its key path (`rotor.M_r[2]: mass must be
//! positive, got -3`) and reports them all at once, before anything runs.

use crate::bearing::{BearingGeometry, Catalogue};
use serde::Deserialize;
use std::f64::consts::PI;
use std::fmt;

/// The parameter set shipped with rotorwatch (`config/paper_rig.toml`), compiled in.
pub const PAPER_RIG: &str = include_str!("../../config/paper_rig.toml");

/// RK4 is stable for purely imaginary eigenvalues while `omega * dt < 2*sqrt(2) = 2.83`;
/// the usual quoted bound for the combined region is 2.78. Contact stiffness grows with
/// load during impacts, so `dt` is accepted only up to half of it.
pub const RK4_STABILITY_LIMIT: f64 = 2.78;
/// Safety factor applied to [`RK4_STABILITY_LIMIT`].
pub const RK4_STABILITY_MARGIN: f64 = 0.5;

/// Fewest RK4 steps a ball may spend in the defect window.
pub const MIN_STEPS_PER_DEFECT: f64 = 5.0;

/// Most rolling elements a bearing of the model may have (fixed-size arrays in the hot loop).
pub const MAX_BALLS: usize = 40;
/// Most teeth a gear coupling of the model may have.
pub const MAX_TEETH: usize = 128;

pub use crate::problems::{Problem, Problems};

/// Why parameters could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// The text is not TOML of the expected shape.
    #[error("simulator parameters: {0}")]
    Parse(#[from] toml::de::Error),
    /// The values parse but describe no runnable model; every problem is listed.
    #[error("invalid simulator parameters ({} problems):\n{}", .0.0.len(), .0)]
    Invalid(Problems),
}

// ---------------------------------------------------------------------------------------
// Raw schema
// ---------------------------------------------------------------------------------------

/// The TOML file as written (SI units). See `config/paper_rig.toml` for every key with
/// its unit and reason.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawParams {
    /// `[rotor]`.
    pub rotor: RawRotor,
    /// `[bearing]`.
    pub bearing: RawBearing,
    /// `[defect]`.
    #[serde(default)]
    pub defect: RawDefect,
    /// `[coupling]`.
    pub coupling: RawCoupling,
    /// `[sim]`.
    pub sim: RawSim,
    /// `[output]`.
    #[serde(default)]
    pub output: RawOutput,
    /// `[sensor]`.
    #[serde(default)]
    pub sensor: RawSensor,
}

/// `[rotor]`: masses (kg), stiffness (N/m), damping (N s/m), eccentricities (m).
#[allow(non_snake_case, missing_docs)]
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRotor {
    pub M_d1: f64,
    pub M_d2: f64,
    pub M_r: Vec<f64>,
    pub K_r: f64,
    pub C_d: f64,
    pub C_b: f64,
    #[serde(default = "yes")]
    pub C_b_on_bearing3: bool,
    pub e_d1: f64,
    pub e_d2: f64,
    #[serde(default)]
    pub unbalance_phase2: f64,
    pub g: f64,
}

/// `[bearing]`: geometry (explicit or by catalogue `name`) and contact law.
#[allow(non_snake_case, missing_docs)]
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBearing {
    /// Catalogue entry (`config/bearings.toml`); when set, the geometry keys must be absent.
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub Z: Option<u32>,
    #[serde(default)]
    pub d_ball: Option<f64>,
    #[serde(default)]
    pub D_pitch: Option<f64>,
    #[serde(default)]
    pub alpha: Option<f64>,
    pub K_hertz: f64,
    #[serde(default = "three_halves")]
    pub exponent: f64,
    pub clearance: f64,
    #[serde(default)]
    pub cage_phase0: f64,
    /// RMS of the random cage-speed fluctuation (slip), fraction of the cage speed.
    #[serde(default)]
    pub slip_rms: f64,
    /// Correlation time of the slip fluctuation, s.
    #[serde(default = "default_slip_time")]
    pub slip_correlation_s: f64,
    /// Seed of the slip process.
    #[serde(default = "one_u64")]
    pub slip_seed: u64,
}

/// `[defect]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDefect {
    /// `none`, `ball`, `inner` or `outer`.
    #[serde(default = "none_kind")]
    pub kind: String,
    /// The original parameter set's schema: `enabled = true` with no `kind`
    /// means the paper's ball defect.
    #[serde(default)]
    pub enabled: Option<bool>,
    /// Bearing 1, 2 or 3 (at r1, r2, r7).
    #[serde(default = "one")]
    pub bearing: u32,
    /// Defective ball, 1-based (ball defect only).
    #[serde(default = "one")]
    pub ball: u32,
    /// Defect (groove) width b, m.
    #[serde(default = "default_width")]
    pub width: f64,
    /// Spin angle of the defective ball at t = 0, rad (ball defect).
    #[serde(default)]
    pub spin_phase0: f64,
    /// Outer race: angle of the defect centre from the load-zone centre (−y), rad.
    #[serde(default)]
    pub angle_from_load_zone: f64,
    /// Inner race: angle of the defect centre at t = 0 from the load-zone centre, rad.
    #[serde(default)]
    pub inner_phase0: f64,
}

impl Default for RawDefect {
    fn default() -> Self {
        RawDefect {
            kind: none_kind(),
            enabled: None,
            bearing: 1,
            ball: 1,
            width: default_width(),
            spin_phase0: 0.0,
            angle_from_load_zone: 0.0,
            inner_phase0: 0.0,
        }
    }
}

/// `[coupling]`: gear coupling between r2 and r3 (eqs. 5–8).
#[allow(missing_docs)]
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCoupling {
    pub n_teeth: u32,
    pub k_g: f64,
    pub l_g: f64,
    pub phi_g: f64,
    pub e_g0: f64,
    #[serde(default = "yes")]
    pub include_relative_motion: bool,
}

/// `[sim]`: speed and integration protocol.
#[allow(missing_docs)]
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSim {
    pub rpm: f64,
    pub dt: f64,
    pub transient_periods: f64,
    pub record_seconds: f64,
}

/// `[output]`: which signal, at which rate.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOutput {
    /// `d1`, `r1` … `r7`, `d2`.
    #[serde(default = "default_node")]
    pub node: String,
    /// `y` (vertical) or `z` (horizontal).
    #[serde(default = "default_direction")]
    pub direction: String,
    /// `displacement`, `velocity` or `acceleration`.
    #[serde(default = "default_quantity")]
    pub quantity: String,
    /// Output sample rate, Hz.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
}

impl Default for RawOutput {
    fn default() -> Self {
        RawOutput {
            node: default_node(),
            direction: default_direction(),
            quantity: default_quantity(),
            rate_hz: default_rate(),
        }
    }
}

/// `[sensor]`: optional accelerometer model.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSensor {
    /// Apply the sensor model at all.
    #[serde(default)]
    pub enabled: bool,
    /// Mounted resonance, Hz (0 = none).
    #[serde(default)]
    pub resonance_hz: f64,
    /// Damping ratio of the resonance.
    #[serde(default = "default_sensor_damping")]
    pub resonance_damping: f64,
    /// Signal-to-noise ratio of additive white noise, dB (absent = no noise).
    #[serde(default)]
    pub snr_db: Option<f64>,
    /// Absolute white-noise floor, RMS in the output unit (m/s² for acceleration): the
    /// background of a real machine, independent of the signal.
    #[serde(default)]
    pub noise_rms: f64,
    /// Seed of the noise generator.
    #[serde(default)]
    pub seed: u64,
}

impl Default for RawSensor {
    fn default() -> Self {
        RawSensor {
            enabled: false,
            resonance_hz: 0.0,
            resonance_damping: default_sensor_damping(),
            snr_db: None,
            noise_rms: 0.0,
            seed: 0,
        }
    }
}

fn yes() -> bool {
    true
}
fn one() -> u32 {
    1
}
fn one_u64() -> u64 {
    1
}
fn default_slip_time() -> f64 {
    0.01
}
fn three_halves() -> f64 {
    1.5
}
fn none_kind() -> String {
    "none".into()
}
fn default_width() -> f64 {
    0.5e-3
}
fn default_node() -> String {
    "r1".into()
}
fn default_direction() -> String {
    "y".into()
}
fn default_quantity() -> String {
    "acceleration".into()
}
fn default_rate() -> f64 {
    25_600.0
}
fn default_sensor_damping() -> f64 {
    0.05
}

// ---------------------------------------------------------------------------------------
// Validated types
// ---------------------------------------------------------------------------------------

/// The nodes of the chain d1–r1–r2–r3–r4–r5–r6–d2–r7 (eq. 9), in state order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Node {
    /// Disk 1 (left shaft, overhung).
    D1,
    /// Rotor point 1, bearing 1.
    R1,
    /// Rotor point 2, bearing 2 and the left coupling hub.
    R2,
    /// Rotor point 3, the right coupling hub.
    R3,
    /// Rotor point 4.
    R4,
    /// Rotor point 5.
    R5,
    /// Rotor point 6.
    R6,
    /// Disk 2 (right shaft).
    D2,
    /// Rotor point 7, bearing 3.
    R7,
}

impl Node {
    /// Every node in chain (state) order.
    pub const ALL: [Node; 9] = [
        Node::D1,
        Node::R1,
        Node::R2,
        Node::R3,
        Node::R4,
        Node::R5,
        Node::R6,
        Node::D2,
        Node::R7,
    ];

    /// Position of the node in the chain and in the state vector (y at 2i, z at 2i+1).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The node's name as in the paper: `d1`, `r1` … `r7`, `d2`.
    pub fn name(self) -> &'static str {
        match self {
            Node::D1 => "d1",
            Node::R1 => "r1",
            Node::R2 => "r2",
            Node::R3 => "r3",
            Node::R4 => "r4",
            Node::R5 => "r5",
            Node::R6 => "r6",
            Node::D2 => "d2",
            Node::R7 => "r7",
        }
    }

    /// Parses a node name (also `bearing1`/`b1` … for the bearing nodes).
    pub fn parse(s: &str) -> Option<Node> {
        let s = s.to_ascii_lowercase();
        match s.as_str() {
            "b1" | "bearing1" => return Some(Node::R1),
            "b2" | "bearing2" => return Some(Node::R2),
            "b3" | "bearing3" => return Some(Node::R7),
            _ => {}
        }
        Node::ALL.into_iter().find(|n| n.name() == s)
    }
}

impl fmt::Display for Node {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The bearing nodes: bearing 1 at r1 (the faulty one in the paper), 2 at r2, 3 at r7.
pub const BEARING_NODES: [Node; 3] = [Node::R1, Node::R2, Node::R7];

/// Direction of a degree of freedom.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Vertical, gravity along −y.
    Y,
    /// Horizontal.
    Z,
}

impl Direction {
    /// `y` or `z`.
    pub fn name(self) -> &'static str {
        match self {
            Direction::Y => "y",
            Direction::Z => "z",
        }
    }
}

/// Which kinematic quantity a channel records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Quantity {
    /// Displacement, m.
    Displacement,
    /// Velocity, m/s.
    Velocity,
    /// Acceleration from the equations of motion, m/s².
    Acceleration,
}

impl Quantity {
    /// Parses `displacement`/`disp`/`d`, `velocity`/`vel`/`v`, `acceleration`/`acc`/`a`.
    pub fn parse(s: &str) -> Option<Quantity> {
        match s.to_ascii_lowercase().as_str() {
            "displacement" | "disp" | "d" => Some(Quantity::Displacement),
            "velocity" | "vel" | "v" => Some(Quantity::Velocity),
            "acceleration" | "acc" | "a" => Some(Quantity::Acceleration),
            _ => None,
        }
    }

    /// Full name.
    pub fn name(self) -> &'static str {
        match self {
            Quantity::Displacement => "displacement",
            Quantity::Velocity => "velocity",
            Quantity::Acceleration => "acceleration",
        }
    }

    /// SI unit.
    pub fn unit(self) -> &'static str {
        match self {
            Quantity::Displacement => "m",
            Quantity::Velocity => "m/s",
            Quantity::Acceleration => "m/s^2",
        }
    }
}

/// One output signal: a quantity of one node in one direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct ChannelSpec {
    /// The node.
    pub node: Node,
    /// The direction.
    pub direction: Direction,
    /// The quantity.
    pub quantity: Quantity,
}

impl ChannelSpec {
    /// Vertical acceleration at bearing 1, as its accelerometer would see it.
    pub const BEARING1_ACCEL: ChannelSpec = ChannelSpec {
        node: Node::R1,
        direction: Direction::Y,
        quantity: Quantity::Acceleration,
    };
    /// Vertical displacement at bearing 1.
    pub const BEARING1_DISP: ChannelSpec = ChannelSpec {
        node: Node::R1,
        direction: Direction::Y,
        quantity: Quantity::Displacement,
    };

    /// Index of the degree of freedom in the 18-vector.
    pub fn dof(self) -> usize {
        2 * self.node.index()
            + match self.direction {
                Direction::Y => 0,
                Direction::Z => 1,
            }
    }

    /// Name like `r1_y_acceleration`.
    pub fn name(self) -> String {
        format!(
            "{}_{}_{}",
            self.node.name(),
            self.direction.name(),
            self.quantity.name()
        )
    }
}

/// Where a defect sits.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum DefectKind {
    /// Healthy bearing.
    None,
    /// A groove on one ball (the paper's eqs. 1–2).
    Ball {
        /// 0-based ball index.
        ball: usize,
        /// Spin angle at t = 0, rad.
        spin_phase0: f64,
    },
    /// A groove on the inner race, turning with the shaft.
    Inner {
        /// Angle of the defect from the load-zone centre at t = 0, rad.
        phase0: f64,
    },
    /// A groove on the outer race, fixed in space.
    Outer {
        /// Angle of the defect from the load-zone centre, rad.
        angle_from_load_zone: f64,
    },
}

impl DefectKind {
    /// `none`, `ball`, `inner`, `outer`.
    pub fn name(&self) -> &'static str {
        match self {
            DefectKind::None => "none",
            DefectKind::Ball { .. } => "ball",
            DefectKind::Inner { .. } => "inner",
            DefectKind::Outer { .. } => "outer",
        }
    }
}

/// A localised defect.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Defect {
    /// Where.
    pub kind: DefectKind,
    /// Bearing 0, 1 or 2 (bearings 1–3 of the paper).
    pub bearing: usize,
    /// Groove width b, m.
    pub width_m: f64,
}

/// Random slip of the cage and balls (Antoni & Randall 2002 quote 1–2 % for real
/// bearings): the cage speed is ω_c·(1 + ε(t)), ε an Ornstein–Uhlenbeck process.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Slip {
    /// RMS of ε.
    pub rms: f64,
    /// Correlation time of ε, s.
    pub correlation_s: f64,
    /// Seed.
    pub seed: u64,
}

/// The sensor model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Sensor {
    /// Mounted resonance (Hz) and its damping ratio, if any.
    pub resonance: Option<(f64, f64)>,
    /// SNR of the additive white noise, dB, if any.
    pub snr_db: Option<f64>,
    /// Absolute noise floor, RMS in the output unit (0 = none); adds to the SNR noise.
    pub noise_rms: f64,
    /// Noise seed.
    pub seed: u64,
}

/// Validated parameters, SI units. Built by [`Params::from_toml`] or [`Params::from_raw`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Params {
    /// Node masses in chain order d1, r1 … r6, d2, r7, kg.
    pub mass_kg: [f64; 9],
    /// Span stiffness K_r, N/m.
    pub k_r: f64,
    /// Disk damping C_d, N s/m.
    pub c_d: f64,
    /// Bearing-node damping C_b, N s/m.
    pub c_b: f64,
    /// Whether bearing 3 (r7) gets C_b too (resolution 6).
    pub c_b_on_bearing3: bool,
    /// Disk eccentricities e_d1, e_d2, m.
    pub eccentricity_m: [f64; 2],
    /// Phase of the d2 unbalance relative to d1, rad.
    pub unbalance_phase2_rad: f64,
    /// Gravity, m/s².
    pub g: f64,
    /// Bearing geometry (all three bearings alike).
    #[serde(skip)]
    pub geometry: BearingGeometry,
    /// Hertz constant, N/m^exponent.
    pub k_hertz: f64,
    /// Load–deflection exponent (3/2 for balls).
    pub exponent: f64,
    /// Radial clearance μ per side, m.
    pub clearance_m: f64,
    /// Angle of ball 1 at t = 0 from +y towards +z, rad.
    pub cage_phase0_rad: f64,
    /// Random slip: RMS cage-speed fluctuation (fraction), correlation time (s), seed.
    /// `None` for the paper's exact kinematics.
    pub slip: Option<Slip>,
    /// The defect.
    pub defect: Defect,
    /// Coupling teeth n.
    pub n_teeth: usize,
    /// Tooth meshing stiffness k_g, N/m.
    pub k_g: f64,
    /// Equivalent meshing distance l_g, m.
    pub l_g: f64,
    /// Torque deformation angle φ_g, rad.
    pub phi_g: f64,
    /// Static parallel misalignment e_g0, m.
    pub e_g0: f64,
    /// Whether the misalignment follows r3 − r2 (resolution 5).
    pub coupling_relative_motion: bool,
    /// Shaft speed, r/min.
    pub rpm: f64,
    /// RK4 step, s.
    pub dt: f64,
    /// Transient discarded, shaft periods.
    pub transient_periods: f64,
    /// Recorded duration, s.
    pub record_seconds: f64,
    /// The main output channel.
    pub output: ChannelSpec,
    /// Output sample rate, Hz.
    pub output_rate_hz: f64,
    /// Sensor model, if enabled.
    pub sensor: Option<Sensor>,
}

impl Params {
    /// Shaft speed, rad/s.
    pub fn omega(&self) -> f64 {
        self.rpm * 2.0 * PI / 60.0
    }

    /// Shaft frequency, Hz.
    pub fn shaft_hz(&self) -> f64 {
        self.rpm / 60.0
    }

    /// Total weight of the rotor, N.
    pub fn weight_n(&self) -> f64 {
        self.mass_kg.iter().sum::<f64>() * self.g
    }

    /// Duration of the discarded transient, s.
    pub fn transient_seconds(&self) -> f64 {
        self.transient_periods / self.shaft_hz()
    }

    /// Defect depth from eq. 1 with the ball diameter (resolution 1):
    /// (d − √(d² − b²))/2, the drop of a ball centre over a groove of width b.
    pub fn defect_depth_m(&self) -> f64 {
        let d = self.geometry.ball_diameter_m;
        let b = self.defect.width_m;
        0.5 * (d - (d * d - b * b).max(0.0).sqrt())
    }

    /// Half-width of the defect window, rad: ball spin angle asin(b/d) for a ball defect
    /// (eq. 2), cage angle b/(D − d) on the inner race and b/(D + d) on the outer race
    /// (half the groove width over the race contact radius).
    pub fn defect_half_angle_rad(&self) -> f64 {
        let d = self.geometry.ball_diameter_m;
        let pd = self.geometry.pitch_diameter_m;
        let b = self.defect.width_m;
        match self.defect.kind {
            DefectKind::None => 0.0,
            DefectKind::Ball { .. } => (b / d).clamp(-1.0, 1.0).asin(),
            DefectKind::Inner { .. } => b / (pd - d),
            DefectKind::Outer { .. } => b / (pd + d),
        }
    }

    /// Parses and validates a TOML parameter text; bearing `name`s resolve in `catalogue`.
    ///
    /// # Errors
    /// [`ParamsError::Parse`] for TOML that does not fit the schema,
    /// [`ParamsError::Invalid`] with every problem found.
    pub fn from_toml(text: &str, catalogue: &Catalogue) -> Result<Params, ParamsError> {
        let raw: RawParams = toml::from_str(text)?;
        Params::from_raw(&raw, catalogue)
    }

    /// The shipped parameter set (`config/paper_rig.toml`).
    ///
    /// # Panics
    /// Never in a released build: a unit test parses the shipped file.
    pub fn paper_rig() -> Params {
        Params::from_toml(PAPER_RIG, &Catalogue::builtin()).expect("shipped parameters are valid")
    }

    /// The shipped raw parameter set, to modify before validation.
    ///
    /// # Panics
    /// Never in a released build: a unit test parses the shipped file.
    pub fn paper_rig_raw() -> RawParams {
        toml::from_str(PAPER_RIG).expect("shipped parameters parse")
    }

    /// Validates raw parameters, collecting every problem.
    ///
    /// # Errors
    /// [`ParamsError::Invalid`] with every problem found.
    ///
    /// # Panics
    /// Never: the values unwrapped at the end are the ones checked above.
    pub fn from_raw(raw: &RawParams, catalogue: &Catalogue) -> Result<Params, ParamsError> {
        let mut v = Problems::new();
        let r = &raw.rotor;
        v.positive("rotor.M_d1", r.M_d1, "mass");
        v.positive("rotor.M_d2", r.M_d2, "mass");
        if r.M_r.len() != 7 {
            v.push(
                "rotor.M_r",
                format!("needs 7 masses (r1..r7), got {}", r.M_r.len()),
            );
        }
        for (i, m) in r.M_r.iter().enumerate() {
            v.positive(&format!("rotor.M_r[{i}]"), *m, "mass");
        }
        v.positive("rotor.K_r", r.K_r, "stiffness");
        v.non_negative("rotor.C_d", r.C_d, "damping");
        v.non_negative("rotor.C_b", r.C_b, "damping");
        v.non_negative("rotor.e_d1", r.e_d1, "eccentricity");
        v.non_negative("rotor.e_d2", r.e_d2, "eccentricity");
        v.finite("rotor.unbalance_phase2", r.unbalance_phase2);
        v.non_negative("rotor.g", r.g, "gravity");

        let b = &raw.bearing;
        let geometry = bearing_geometry(b, catalogue, &mut v);
        v.positive("bearing.K_hertz", b.K_hertz, "Hertz constant");
        if !(b.exponent.is_finite() && (1.0..=2.0).contains(&b.exponent)) {
            v.push(
                "bearing.exponent",
                format!(
                    "must be in [1, 2] (3/2 ball, 10/9 roller), got {}",
                    b.exponent
                ),
            );
        }
        v.non_negative("bearing.clearance", b.clearance, "clearance");
        v.finite("bearing.cage_phase0", b.cage_phase0);
        if !(b.slip_rms.is_finite() && (0.0..0.2).contains(&b.slip_rms)) {
            v.push(
                "bearing.slip_rms",
                format!(
                    "must be in [0, 0.2) (a fraction of the cage speed), got {}",
                    b.slip_rms
                ),
            );
        }
        v.positive(
            "bearing.slip_correlation_s",
            b.slip_correlation_s,
            "correlation time",
        );

        let dr = &raw.defect;
        let z = geometry.as_ref().map(|g| g.n_elements as usize);
        let kind_name = match (dr.enabled, dr.kind.as_str()) {
            (Some(true), "none") => "ball",
            (Some(false), _) => "none",
            (_, k) => k,
        };
        let kind = match kind_name {
            "none" | "healthy" => Some(DefectKind::None),
            "ball" => {
                if dr.ball == 0 || z.is_some_and(|z| dr.ball as usize > z) {
                    v.push(
                        "defect.ball",
                        format!(
                            "ball must be in 1..={}, got {}",
                            z.unwrap_or(MAX_BALLS),
                            dr.ball
                        ),
                    );
                }
                v.finite("defect.spin_phase0", dr.spin_phase0);
                Some(DefectKind::Ball {
                    ball: dr.ball.saturating_sub(1) as usize,
                    spin_phase0: dr.spin_phase0,
                })
            }
            "inner" => {
                v.finite("defect.inner_phase0", dr.inner_phase0);
                Some(DefectKind::Inner {
                    phase0: dr.inner_phase0,
                })
            }
            "outer" => {
                v.finite("defect.angle_from_load_zone", dr.angle_from_load_zone);
                Some(DefectKind::Outer {
                    angle_from_load_zone: dr.angle_from_load_zone,
                })
            }
            other => {
                v.push(
                    "defect.kind",
                    format!("unknown defect {other:?} (use none, ball, inner or outer)"),
                );
                None
            }
        };
        if !(1..=3).contains(&dr.bearing) {
            v.push(
                "defect.bearing",
                format!("bearing must be 1, 2 or 3, got {}", dr.bearing),
            );
        }
        if kind.is_some_and(|k| k != DefectKind::None) {
            v.positive("defect.width", dr.width, "defect width");
            if let Some(g) = &geometry
                && dr.width >= g.ball_diameter_m
            {
                v.push(
                    "defect.width",
                    format!(
                        "must be smaller than the ball diameter {} m, got {}",
                        g.ball_diameter_m, dr.width
                    ),
                );
            }
        }

        let c = &raw.coupling;
        if !(3..=MAX_TEETH as u32).contains(&c.n_teeth) {
            v.push(
                "coupling.n_teeth",
                format!("must be in 3..={MAX_TEETH}, got {}", c.n_teeth),
            );
        }
        v.non_negative("coupling.k_g", c.k_g, "tooth stiffness");
        v.non_negative("coupling.l_g", c.l_g, "meshing distance");
        v.non_negative("coupling.phi_g", c.phi_g, "deformation angle");
        v.finite("coupling.e_g0", c.e_g0);

        let s = &raw.sim;
        v.positive("sim.rpm", s.rpm, "speed");
        v.positive("sim.dt", s.dt, "time step");
        v.non_negative("sim.transient_periods", s.transient_periods, "period count");
        v.positive("sim.record_seconds", s.record_seconds, "duration");

        let o = &raw.output;
        let node = Node::parse(&o.node);
        if node.is_none() {
            v.push(
                "output.node",
                format!("unknown node {:?} (use d1, r1..r7, d2)", o.node),
            );
        }
        let direction = match o.direction.to_ascii_lowercase().as_str() {
            "y" | "vertical" => Some(Direction::Y),
            "z" | "horizontal" => Some(Direction::Z),
            _ => {
                v.push(
                    "output.direction",
                    format!("unknown direction {:?} (use y or z)", o.direction),
                );
                None
            }
        };
        let quantity = Quantity::parse(&o.quantity);
        if quantity.is_none() {
            v.push(
                "output.quantity",
                format!(
                    "unknown quantity {:?} (use displacement, velocity or acceleration)",
                    o.quantity
                ),
            );
        }
        v.positive("output.rate_hz", o.rate_hz, "sample rate");
        if s.dt > 0.0 && o.rate_hz > 1.0 / s.dt * (1.0 + 1e-12) {
            v.push(
                "output.rate_hz",
                format!(
                    "must not exceed the integration rate 1/dt = {} Hz, got {}",
                    1.0 / s.dt,
                    o.rate_hz
                ),
            );
        }

        let se = &raw.sensor;
        let sensor = if se.enabled {
            v.non_negative("sensor.resonance_hz", se.resonance_hz, "frequency");
            if se.resonance_hz > 0.0 && se.resonance_hz >= 0.45 * o.rate_hz {
                v.push(
                    "sensor.resonance_hz",
                    format!(
                        "must be below 0.45 x output.rate_hz = {} Hz to be represented, got {}",
                        0.45 * o.rate_hz,
                        se.resonance_hz
                    ),
                );
            }
            v.positive(
                "sensor.resonance_damping",
                se.resonance_damping,
                "damping ratio",
            );
            if let Some(snr) = se.snr_db {
                v.finite("sensor.snr_db", snr);
            }
            v.non_negative("sensor.noise_rms", se.noise_rms, "noise RMS");
            Some(Sensor {
                resonance: (se.resonance_hz > 0.0)
                    .then_some((se.resonance_hz, se.resonance_damping)),
                snr_db: se.snr_db,
                noise_rms: se.noise_rms,
                seed: se.seed,
            })
        } else {
            None
        };

        // A check that needs no static solution: the Rayleigh quotient of a unit vector
        // on one degree of freedom, K_ii/m_i, is a lower bound of the top eigenvalue of
        // M^-1 K. The contacts only add stiffness; the full check follows the static solve.
        let mut mass = [0.0; 9];
        mass[0] = r.M_d1;
        for (i, m) in r.M_r.iter().take(6).enumerate() {
            mass[1 + i] = *m;
        }
        mass[7] = r.M_d2;
        mass[8] = r.M_r.get(6).copied().unwrap_or(f64::NAN);
        if mass.iter().all(|m| *m > 0.0) && r.K_r > 0.0 && s.dt > 0.0 {
            let kc = 0.5 * c.k_g * f64::from(c.n_teeth.max(3));
            let mut w2 = 0.0f64;
            for (i, m) in mass.iter().enumerate() {
                let springs = if i == 0 || i == 8 { 1.0 } else { 2.0 } * r.K_r;
                let extra = if i == 2 || i == 3 { kc } else { 0.0 };
                w2 = w2.max((springs + extra) / m);
            }
            let w = w2.sqrt();
            let limit = RK4_STABILITY_LIMIT * RK4_STABILITY_MARGIN;
            if w * s.dt > limit {
                v.push(
                    "sim.dt",
                    format!(
                        "too large for RK4: the shaft alone reaches omega >= {w:.0} rad/s, \
                         omega*dt = {:.2} > {limit:.2}; use dt <= {:.2e} s",
                        w * s.dt,
                        limit / w
                    ),
                );
            }
        }

        if let (Some(z), DefectKind::Inner { .. } | DefectKind::Outer { .. }) =
            (z, kind.unwrap_or(DefectKind::None))
            && let Some(g) = &geometry
        {
            let half = if matches!(kind, Some(DefectKind::Inner { .. })) {
                dr.width / (g.pitch_diameter_m - g.ball_diameter_m)
            } else {
                dr.width / (g.pitch_diameter_m + g.ball_diameter_m)
            };
            if half >= PI / z as f64 {
                v.push(
                    "defect.width",
                    "a race defect wider than the ball spacing is not modelled".to_string(),
                );
            }
        }

        // The groove must be resolved in time: a window shorter than a few steps is
        // stepped over or caught at random.
        if let (Some(g), Some(kind)) = (&geometry, kind)
            && s.rpm > 0.0
            && s.dt > 0.0
            && dr.width > 0.0
            && dr.width < g.ball_diameter_m
        {
            let w = s.rpm * 2.0 * PI / 60.0;
            let gamma = g.gamma();
            let (d, pd) = (g.ball_diameter_m, g.pitch_diameter_m);
            let (half, rate) = match kind {
                DefectKind::None => (0.0, 1.0),
                DefectKind::Ball { .. } => (
                    (dr.width / d).asin(),
                    w * pd / (2.0 * d) * (1.0 - gamma * gamma),
                ),
                DefectKind::Inner { .. } => (dr.width / (pd - d), w * (1.0 + gamma) / 2.0),
                DefectKind::Outer { .. } => (dr.width / (pd + d), w * (1.0 - gamma) / 2.0),
            };
            let duration = 2.0 * half / rate;
            if half > 0.0 && duration < MIN_STEPS_PER_DEFECT * s.dt {
                v.push(
                    "sim.dt",
                    format!(
                        "the defect contact lasts {duration:.2e} s, under {MIN_STEPS_PER_DEFECT} \
                         steps; use dt <= {:.2e} s (or a wider defect)",
                        duration / MIN_STEPS_PER_DEFECT
                    ),
                );
            }
        }

        if !v.is_empty() {
            return Err(ParamsError::Invalid(v));
        }
        // Everything below is checked above.
        let geometry = geometry.expect("checked");
        Ok(Params {
            mass_kg: mass,
            k_r: r.K_r,
            c_d: r.C_d,
            c_b: r.C_b,
            c_b_on_bearing3: r.C_b_on_bearing3,
            eccentricity_m: [r.e_d1, r.e_d2],
            unbalance_phase2_rad: r.unbalance_phase2,
            g: r.g,
            geometry,
            k_hertz: b.K_hertz,
            exponent: b.exponent,
            clearance_m: b.clearance,
            cage_phase0_rad: b.cage_phase0,
            slip: (b.slip_rms > 0.0).then_some(Slip {
                rms: b.slip_rms,
                correlation_s: b.slip_correlation_s,
                seed: b.slip_seed,
            }),
            defect: Defect {
                kind: kind.expect("checked"),
                bearing: dr.bearing as usize - 1,
                width_m: dr.width,
            },
            n_teeth: c.n_teeth as usize,
            k_g: c.k_g,
            l_g: c.l_g,
            phi_g: c.phi_g,
            e_g0: c.e_g0,
            coupling_relative_motion: c.include_relative_motion,
            rpm: s.rpm,
            dt: s.dt,
            transient_periods: s.transient_periods,
            record_seconds: s.record_seconds,
            output: ChannelSpec {
                node: node.expect("checked"),
                direction: direction.expect("checked"),
                quantity: quantity.expect("checked"),
            },
            output_rate_hz: o.rate_hz,
            sensor,
        })
    }
}

fn bearing_geometry(
    b: &RawBearing,
    catalogue: &Catalogue,
    v: &mut Problems,
) -> Option<BearingGeometry> {
    if let Some(name) = &b.name {
        for (key, set) in [
            ("Z", b.Z.is_some()),
            ("d_ball", b.d_ball.is_some()),
            ("D_pitch", b.D_pitch.is_some()),
            ("alpha", b.alpha.is_some()),
        ] {
            if set {
                v.push(
                    format!("bearing.{key}"),
                    format!("given together with bearing.name = {name:?}; give one or the other"),
                );
            }
        }
        let Some(g) = catalogue.get(name) else {
            v.push(
                "bearing.name",
                format!(
                    "unknown bearing {name:?} (known: {})",
                    catalogue.names().join(", ")
                ),
            );
            return None;
        };
        if g.n_elements as usize > MAX_BALLS {
            v.push(
                "bearing.name",
                format!("{name} has more than {MAX_BALLS} rolling elements"),
            );
            return None;
        }
        return Some(g.clone());
    }
    let mut ok = true;
    let mut need = |key: &str, set: bool| {
        if !set {
            v.push(
                format!("bearing.{key}"),
                "missing (give it, or bearing.name from the catalogue)".into(),
            );
            ok = false;
        }
    };
    need("Z", b.Z.is_some());
    need("d_ball", b.d_ball.is_some());
    need("D_pitch", b.D_pitch.is_some());
    if !ok {
        return None;
    }
    let g = BearingGeometry {
        name: "custom".into(),
        designation: "from parameters".into(),
        ball_diameter_m: b.d_ball.unwrap_or(0.0),
        pitch_diameter_m: b.D_pitch.unwrap_or(0.0),
        n_elements: b.Z.unwrap_or(0),
        rows: 1,
        contact_angle_rad: b.alpha.unwrap_or(0.0),
    };
    if let Err(e) = g.validate() {
        v.push("bearing", e.to_string());
        return None;
    }
    if g.n_elements as usize > MAX_BALLS {
        v.push(
            "bearing.Z",
            format!("at most {MAX_BALLS} rolling elements, got {}", g.n_elements),
        );
        return None;
    }
    Some(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_parameters_are_valid_and_match_the_shared_set() {
        let p = Params::paper_rig();
        // The original parameter set: total mass 2*12 + 4+4+3+3.5*3+3 = 48.5 kg.
        assert!((p.mass_kg.iter().sum::<f64>() - 48.5).abs() < 1e-12);
        assert_eq!(p.geometry.n_elements, 17);
        assert_eq!(p.n_teeth, 30);
        assert!((p.dt - 1e-5).abs() < 1e-20);
        assert_eq!(p.output, ChannelSpec::BEARING1_ACCEL);
    }

    #[test]
    fn defect_depth_uses_the_ball_diameter() {
        let mut raw = Params::paper_rig_raw();
        raw.defect.kind = "ball".into();
        let p = Params::from_raw(&raw, &Catalogue::builtin()).unwrap();
        // The original parameter set: 5.21 um for b = 0.5 mm, d = 12 mm; beta = 2.39 deg.
        assert!((p.defect_depth_m() - 5.21e-6).abs() < 0.01e-6);
        assert!((p.defect_half_angle_rad().to_degrees() - 2.39).abs() < 0.01);
    }

    #[test]
    fn every_problem_is_reported_with_its_path() {
        let mut raw = Params::paper_rig_raw();
        raw.rotor.M_r[2] = -3.0;
        raw.sim.dt = 1e-2;
        raw.output.node = "r9".into();
        raw.defect.kind = "cage".into();
        let err = Params::from_raw(&raw, &Catalogue::builtin()).unwrap_err();
        let ParamsError::Invalid(Problems(list)) = err else {
            panic!("expected Invalid")
        };
        let text: Vec<String> = list.iter().map(ToString::to_string).collect();
        assert!(
            text.iter()
                .any(|t| t == "rotor.M_r[2]: mass must be positive, got -3"),
            "{text:?}"
        );
        assert!(
            text.iter()
                .any(|t| t.starts_with("output.node: unknown node")),
            "{text:?}"
        );
        assert!(
            text.iter().any(|t| t.starts_with("defect.kind")),
            "{text:?}"
        );
        assert!(
            text.iter()
                .any(|t| t.starts_with("output.rate_hz: must not exceed")),
            "{text:?}"
        );
        assert_eq!(list.len(), 4, "{text:?}");
        // With the masses valid, dt = 1e-2 s is caught by the chain bound.
        let mut raw = Params::paper_rig_raw();
        raw.sim.dt = 1e-2;
        let err = Params::from_raw(&raw, &Catalogue::builtin()).unwrap_err();
        assert!(err.to_string().contains("sim.dt: too large"), "{err}");
    }

    #[test]
    fn a_defect_shorter_than_a_few_steps_is_refused() {
        let mut raw = Params::paper_rig_raw();
        raw.defect.kind = "ball".into();
        // At 600 r/min the ball-defect contact lasts 2·asin(b/d)/ω_bs = 418 µs = 42 steps.
        assert!(Params::from_raw(&raw, &Catalogue::builtin()).is_ok());
        raw.sim.rpm = 12_000.0; // 21 µs = 2 steps
        let err = Params::from_raw(&raw, &Catalogue::builtin()).unwrap_err();
        assert!(
            err.to_string().contains("sim.dt: the defect contact lasts"),
            "{err}"
        );
    }

    #[test]
    fn the_shared_parameter_file_is_read_too() {
        // The original parameter set: `[defect] enabled = false`, no `kind`.
        let shared = PAPER_RIG.replace("kind = \"none\"", "enabled = true");
        let p = Params::from_toml(&shared, &Catalogue::builtin()).unwrap();
        assert_eq!(p.defect.kind.name(), "ball");
        let shared = PAPER_RIG.replace("kind = \"none\"", "enabled = false");
        let p = Params::from_toml(&shared, &Catalogue::builtin()).unwrap();
        assert_eq!(p.defect.kind.name(), "none");
    }

    #[test]
    fn bearing_by_name_from_the_catalogue() {
        let mut raw = Params::paper_rig_raw();
        raw.bearing.name = Some("cwru-6205".into());
        raw.bearing.Z = None;
        raw.bearing.d_ball = None;
        raw.bearing.D_pitch = None;
        raw.bearing.alpha = None;
        let p = Params::from_raw(&raw, &Catalogue::builtin()).unwrap();
        assert_eq!(p.geometry.n_elements, 9);
        raw.bearing.name = Some("nope".into());
        let err = Params::from_raw(&raw, &Catalogue::builtin()).unwrap_err();
        assert!(
            err.to_string().contains("bearing.name: unknown bearing"),
            "{err}"
        );
    }
}
