//! Rolling-bearing kinematics: the defect frequencies (FTF, BSF, 2xBSF, BPFO, BPFI) that a
//! geometry and a shaft speed produce, and the bearing catalogue of `config/bearings.toml`.
//!
//! Core module: pure and synchronous; depends on serde and toml only.

use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt;

/// The catalogue shipped with rotorwatch (`config/bearings.toml`), compiled in so that a
/// binary works without its source tree.
pub const BUILTIN_CATALOGUE: &str = include_str!("../../config/bearings.toml");

/// Geometry of a rolling-element bearing, in metres and radians.
///
/// Only the ratio of ball to pitch diameter, the element count and the contact angle enter
/// the kinematics; the absolute sizes serve the simulator.
#[derive(Debug, Clone, PartialEq)]
pub struct BearingGeometry {
    /// Catalogue name, e.g. `cwru-6205`.
    pub name: String,
    /// Designation as the maker writes it, e.g. `SKF 6205-2RS JEM`.
    pub designation: String,
    /// Rolling-element (ball or roller) diameter d, metres.
    pub ball_diameter_m: f64,
    /// Pitch (mean) diameter D, metres.
    pub pitch_diameter_m: f64,
    /// Rolling elements per row, Z.
    pub n_elements: u32,
    /// Rows of rolling elements (2 for a double-row bearing; frequencies are per row).
    pub rows: u32,
    /// Contact angle alpha, radians.
    pub contact_angle_rad: f64,
}

/// A defect family: one characteristic frequency of a bearing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Family {
    /// Fundamental train (cage) frequency.
    Ftf,
    /// Ball (rolling element) spin frequency.
    Bsf,
    /// Twice the ball spin frequency: a ball defect strikes both races once per spin.
    #[serde(rename = "2xbsf")]
    TwoBsf,
    /// Ball pass frequency, outer race.
    Bpfo,
    /// Ball pass frequency, inner race.
    Bpfi,
}

impl Family {
    /// Every family, in ascending frequency order for a typical bearing.
    pub const ALL: [Family; 5] = [
        Family::Ftf,
        Family::Bsf,
        Family::TwoBsf,
        Family::Bpfo,
        Family::Bpfi,
    ];

    /// Short label as analysts write it.
    pub fn label(self) -> &'static str {
        match self {
            Family::Ftf => "FTF",
            Family::Bsf => "BSF",
            Family::TwoBsf => "2xBSF",
            Family::Bpfo => "BPFO",
            Family::Bpfi => "BPFI",
        }
    }

    /// The one stable identifier of the family in JSON, metrics, the API and alarm
    /// rules: `ftf`, `bsf`, `2xbsf`, `bpfo`, `bpfi`.
    pub fn id(self) -> &'static str {
        match self {
            Family::Ftf => "ftf",
            Family::Bsf => "bsf",
            Family::TwoBsf => "2xbsf",
            Family::Bpfo => "bpfo",
            Family::Bpfi => "bpfi",
        }
    }
}

impl fmt::Display for Family {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.label())
    }
}

/// Defect frequencies as multiples of the shaft rotation frequency (orders).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DefectOrders {
    /// Fundamental train (cage) frequency / shaft frequency.
    pub ftf: f64,
    /// Ball spin frequency / shaft frequency.
    pub bsf: f64,
    /// Outer-race ball pass frequency / shaft frequency.
    pub bpfo: f64,
    /// Inner-race ball pass frequency / shaft frequency.
    pub bpfi: f64,
}

impl DefectOrders {
    /// The order of one family.
    pub fn of(&self, family: Family) -> f64 {
        match family {
            Family::Ftf => self.ftf,
            Family::Bsf => self.bsf,
            Family::TwoBsf => 2.0 * self.bsf,
            Family::Bpfo => self.bpfo,
            Family::Bpfi => self.bpfi,
        }
    }

    /// The frequencies in hertz at a shaft speed in hertz.
    pub fn at(&self, shaft_hz: f64) -> DefectFrequencies {
        DefectFrequencies {
            shaft_hz,
            ftf_hz: self.ftf * shaft_hz,
            bsf_hz: self.bsf * shaft_hz,
            bpfo_hz: self.bpfo * shaft_hz,
            bpfi_hz: self.bpfi * shaft_hz,
        }
    }
}

/// Defect frequencies in hertz at one shaft speed.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DefectFrequencies {
    /// Shaft rotation frequency, Hz.
    pub shaft_hz: f64,
    /// Fundamental train (cage) frequency, Hz.
    pub ftf_hz: f64,
    /// Ball spin frequency, Hz.
    pub bsf_hz: f64,
    /// Outer-race ball pass frequency, Hz.
    pub bpfo_hz: f64,
    /// Inner-race ball pass frequency, Hz.
    pub bpfi_hz: f64,
}

impl DefectFrequencies {
    /// The frequency of one family, Hz.
    pub fn of(&self, family: Family) -> f64 {
        match family {
            Family::Ftf => self.ftf_hz,
            Family::Bsf => self.bsf_hz,
            Family::TwoBsf => 2.0 * self.bsf_hz,
            Family::Bpfo => self.bpfo_hz,
            Family::Bpfi => self.bpfi_hz,
        }
    }
}

/// Why a geometry is not a bearing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// A diameter is zero, negative or not a number.
    #[error("{0} must be a positive length")]
    NotPositive(&'static str),
    /// The balls would not fit: d cos(alpha) must be below D.
    #[error("ball diameter ({ball_m} m) must be smaller than the pitch diameter ({pitch_m} m)")]
    BallTooLarge {
        /// Ball diameter, m.
        ball_m: f64,
        /// Pitch diameter, m.
        pitch_m: f64,
    },
    /// Fewer than three rolling elements.
    #[error("a bearing needs at least 3 rolling elements, got {0}")]
    TooFewElements(u32),
    /// Contact angle outside [0, 90) degrees.
    #[error("contact angle must be in [0, 90) degrees, got {0} degrees")]
    ContactAngle(f64),
}

impl BearingGeometry {
    /// Checks that the geometry describes a bearing.
    ///
    /// # Errors
    /// [`GeometryError`] naming the first offending dimension.
    pub fn validate(&self) -> Result<(), GeometryError> {
        if !(self.ball_diameter_m > 0.0 && self.ball_diameter_m.is_finite()) {
            return Err(GeometryError::NotPositive("ball diameter"));
        }
        if !(self.pitch_diameter_m > 0.0 && self.pitch_diameter_m.is_finite()) {
            return Err(GeometryError::NotPositive("pitch diameter"));
        }
        if self.ball_diameter_m >= self.pitch_diameter_m {
            return Err(GeometryError::BallTooLarge {
                ball_m: self.ball_diameter_m,
                pitch_m: self.pitch_diameter_m,
            });
        }
        if self.n_elements < 3 {
            return Err(GeometryError::TooFewElements(self.n_elements));
        }
        let deg = self.contact_angle_rad.to_degrees();
        if !(0.0..90.0).contains(&deg) {
            return Err(GeometryError::ContactAngle(deg));
        }
        Ok(())
    }

    /// d cos(alpha) / D, the ratio that every kinematic formula turns on.
    pub fn gamma(&self) -> f64 {
        self.ball_diameter_m / self.pitch_diameter_m * self.contact_angle_rad.cos()
    }

    /// Defect frequencies as orders of the shaft speed, for a stationary outer race and no
    /// slip (Harris & Kotzalas, *Rolling Bearing Analysis*, ch. 8):
    /// FTF = (1 − γ)/2, BSF = D/(2d)·(1 − γ²), BPFO = Z(1 − γ)/2, BPFI = Z(1 + γ)/2.
    pub fn orders(&self) -> DefectOrders {
        let g = self.gamma();
        let z = f64::from(self.n_elements);
        DefectOrders {
            ftf: 0.5 * (1.0 - g),
            bsf: self.pitch_diameter_m / (2.0 * self.ball_diameter_m) * (1.0 - g * g),
            bpfo: 0.5 * z * (1.0 - g),
            bpfi: 0.5 * z * (1.0 + g),
        }
    }

    /// Defect frequencies in hertz at a shaft speed in r/min.
    pub fn frequencies_at_rpm(&self, speed_rpm: f64) -> DefectFrequencies {
        self.orders().at(speed_rpm / 60.0)
    }
}

/// Why the catalogue could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CatalogueError {
    /// The TOML does not parse or does not have the catalogue's shape.
    #[error("bearing catalogue: {0}")]
    Parse(#[from] toml::de::Error),
    /// An entry parses but is not a bearing.
    #[error("bearing catalogue: bearings.{name}: {source}")]
    Invalid {
        /// Entry name.
        name: String,
        /// What is wrong.
        source: GeometryError,
    },
    /// A unit other than `mm`, `m` or `in`.
    #[error(
        "bearing catalogue: bearings.{name}.unit: unknown unit {unit:?} (use \"mm\", \"m\" or \"in\")"
    )]
    Unit {
        /// Entry name.
        name: String,
        /// The unit given.
        unit: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCatalogue {
    bearings: BTreeMap<String, RawBearing>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBearing {
    designation: String,
    unit: String,
    ball_diameter: f64,
    pitch_diameter: f64,
    n_elements: u32,
    #[serde(default = "one")]
    rows: u32,
    #[serde(default)]
    contact_angle_deg: f64,
    #[serde(default)]
    #[allow(dead_code)] // documentation for the reader of the catalogue
    source: Option<String>,
}

fn one() -> u32 {
    1
}

/// A set of named bearings.
#[derive(Debug, Clone, Default)]
pub struct Catalogue {
    bearings: BTreeMap<String, BearingGeometry>,
}

impl Catalogue {
    /// The catalogue compiled into the binary.
    ///
    /// # Panics
    /// Never in a released build: the built-in catalogue is parsed by a unit test.
    pub fn builtin() -> Catalogue {
        Catalogue::from_toml(BUILTIN_CATALOGUE).expect("built-in bearing catalogue is valid")
    }

    /// Parses a catalogue in the format of `config/bearings.toml`.
    ///
    /// # Errors
    /// [`CatalogueError`] for a parse error, an unknown unit or an impossible geometry.
    pub fn from_toml(text: &str) -> Result<Catalogue, CatalogueError> {
        let raw: RawCatalogue = toml::from_str(text)?;
        let mut bearings = BTreeMap::new();
        for (name, b) in raw.bearings {
            let scale = match b.unit.as_str() {
                "mm" => 1e-3,
                "m" => 1.0,
                "in" => 0.0254,
                _ => {
                    return Err(CatalogueError::Unit { name, unit: b.unit });
                }
            };
            let g = BearingGeometry {
                name: name.clone(),
                designation: b.designation,
                ball_diameter_m: b.ball_diameter * scale,
                pitch_diameter_m: b.pitch_diameter * scale,
                n_elements: b.n_elements,
                rows: b.rows,
                contact_angle_rad: b.contact_angle_deg.to_radians(),
            };
            if let Err(source) = g.validate() {
                return Err(CatalogueError::Invalid { name, source });
            }
            bearings.insert(name, g);
        }
        Ok(Catalogue { bearings })
    }

    /// The bearing of that name.
    pub fn get(&self, name: &str) -> Option<&BearingGeometry> {
        self.bearings.get(name)
    }

    /// Every bearing, by name.
    pub fn iter(&self) -> impl Iterator<Item = &BearingGeometry> {
        self.bearings.values()
    }

    /// The names, for error messages.
    pub fn names(&self) -> Vec<&str> {
        self.bearings.keys().map(String::as_str).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_family_is_spelt_the_same_in_json_as_in_metrics() {
        for f in Family::ALL {
            let json = serde_json::to_string(&f).unwrap();
            assert_eq!(json, format!("\"{}\"", f.id()), "{f:?}");
        }
        assert_eq!(Family::TwoBsf.id(), "2xbsf");
    }

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn cwru_drive_end_matches_published_multiples() {
        let cat = Catalogue::builtin();
        let o = cat.get("cwru-6205").unwrap().orders();
        // CWRU Bearing Data Center, "Apparatus & Procedures": drive-end 6205-2RS JEM SKF.
        assert!(rel(o.bpfi, 5.4152) < 1e-3, "BPFI {}", o.bpfi);
        assert!(rel(o.bpfo, 3.5848) < 1e-3, "BPFO {}", o.bpfo);
        assert!(rel(o.ftf, 0.39828) < 1e-3, "FTF {}", o.ftf);
        assert!(rel(2.0 * o.bsf, 4.7135) < 1e-3, "2xBSF {}", 2.0 * o.bsf);
    }

    #[test]
    fn cwru_fan_end_matches_published_multiples() {
        let o = Catalogue::builtin().get("cwru-6203").unwrap().orders();
        assert!(rel(o.bpfi, 4.9469) < 1e-3);
        assert!(rel(o.bpfo, 3.0530) < 1e-3);
        assert!(rel(o.ftf, 0.3817) < 1e-3);
        assert!(rel(2.0 * o.bsf, 3.9874) < 1e-3);
    }

    #[test]
    fn paper_bearing_table_of_design_section_6() {
        let b = Catalogue::builtin();
        let b = b.get("paper").unwrap();
        // The paper's bearing (d 12 mm, D 78 mm, Z 17): r/min, f_r, FTF, BSF, 2xBSF, BPFO, BPFI.
        let table = [
            (600.0, 10.000, 4.231, 31.731, 63.462, 71.923, 98.077),
            (1000.0, 16.667, 7.051, 52.885, 105.769, 119.872, 163.462),
        ];
        for (rpm, fr, ftf, bsf, bsf2, bpfo, bpfi) in table {
            let f = b.frequencies_at_rpm(rpm);
            assert!((f.shaft_hz - fr).abs() < 1e-3);
            assert!((f.ftf_hz - ftf).abs() < 1e-3, "FTF {}", f.ftf_hz);
            assert!((f.bsf_hz - bsf).abs() < 1e-3, "BSF {}", f.bsf_hz);
            assert!((f.of(Family::TwoBsf) - bsf2).abs() < 1e-3);
            assert!((f.bpfo_hz - bpfo).abs() < 1e-3, "BPFO {}", f.bpfo_hz);
            assert!((f.bpfi_hz - bpfi).abs() < 1e-3, "BPFI {}", f.bpfi_hz);
            // Z = 2D/d + 4 for this bearing, so VC - 2xBSF = 2 FTF exactly.
            assert!((f.bpfo_hz - f.of(Family::TwoBsf) - 2.0 * f.ftf_hz).abs() < 1e-9);
        }
    }

    #[test]
    fn other_catalogue_entries_match_their_sources() {
        let cat = Catalogue::builtin();
        // MFPT: ../shared/data/mfpt/bearing.toml (multiples from the published geometry).
        let m = cat.get("mfpt").unwrap().orders();
        assert!(rel(m.bpfo, 3.2450) < 1e-3 && rel(m.bpfi, 4.7550) < 1e-3);
        assert!(rel(m.ftf, 0.40562) < 1e-3 && rel(m.bsf, 2.5546) < 1e-3);
        // FEMTO PRONOSTIA: PHM 2012 challenge PDF, appendix A.1.
        let f = cat.get("femto").unwrap().orders();
        assert!(rel(f.bpfo, 5.6113) < 1e-3 && rel(f.bpfi, 7.3887) < 1e-3);
        // IMS ZA-2115 at 2000 r/min: Qiu et al. 2006, BPFO 236.4 Hz, BPFI 296.9 Hz.
        let i = cat.get("ims-za2115").unwrap().frequencies_at_rpm(2000.0);
        assert!(rel(i.bpfo_hz, 236.40) < 1e-3 && rel(i.bpfi_hz, 296.93) < 1e-3);
        assert!(rel(i.ftf_hz, 14.78) < 1e-3 && rel(i.bsf_hz, 139.92) < 1e-3);
    }

    #[test]
    fn frequencies_scale_with_speed() {
        let cat = Catalogue::builtin();
        for b in cat.iter() {
            let a = b.frequencies_at_rpm(600.0);
            let c = b.frequencies_at_rpm(1800.0);
            for fam in Family::ALL {
                assert!((c.of(fam) - 3.0 * a.of(fam)).abs() < 1e-9 * c.of(fam).max(1.0));
            }
            // BPFO + BPFI = Z, whatever the geometry.
            let o = b.orders();
            assert!((o.bpfo + o.bpfi - f64::from(b.n_elements)).abs() < 1e-12);
        }
    }

    #[test]
    fn impossible_geometry_is_rejected() {
        let bad = "[bearings.x]\ndesignation='x'\nunit='mm'\nball_diameter=30\npitch_diameter=20\nn_elements=9\n";
        let err = Catalogue::from_toml(bad).unwrap_err().to_string();
        assert!(err.contains("bearings.x"), "{err}");
        let bad_unit = "[bearings.x]\ndesignation='x'\nunit='ft'\nball_diameter=3\npitch_diameter=20\nn_elements=9\n";
        assert!(
            Catalogue::from_toml(bad_unit)
                .unwrap_err()
                .to_string()
                .contains("unknown unit")
        );
    }
}
