//! The lines each fault class predicts in the squared envelope spectrum, and their test
//! against the local floor.
//!
//! - outer race: BPFO and its harmonics (the defect is fixed in the load zone, so no
//!   modulation);
//! - inner race: BPFI and its harmonics, each with sidebands at ±1x shaft speed (the
//!   defect turns with the shaft through the load zone);
//! - ball: 2xBSF and its harmonics (a spinning defect strikes both races), BSF, and
//!   sidebands at ±FTF (the ball is carried through the load zone by the cage);
//! - cage: FTF and its harmonics.
//!
//! The shaft harmonics are tested too: they belong to no bearing class, but a line that
//! coincides with one proves nothing about the bearing.

use super::evidence::{evidence, mean_from_median};
use super::verdict::FaultClass;
use crate::bearing::{DefectFrequencies, Family};
use crate::dsp::EnvelopeSpectrum;
use crate::dsp::peaks::{max_in_range, median};

/// What a tested line is.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LineKind {
    /// Harmonic `h` of a defect family.
    Harmonic {
        /// The family.
        family: Family,
        /// Harmonic number, from 1.
        h: u32,
    },
    /// A sideband of harmonic `h` of `family`, `side` (±1, ±2) modulation periods away.
    Sideband {
        /// The carrier's family.
        family: Family,
        /// The carrier's harmonic number.
        h: u32,
        /// Which side and how far, in units of the modulation frequency.
        side: i32,
        /// The modulating frequency: shaft (`None`) or a family (FTF).
        modulation: Option<Family>,
    },
    /// Harmonic `h` of the shaft speed.
    Shaft {
        /// Harmonic number, from 1.
        h: u32,
    },
}

impl LineKind {
    /// A label as an analyst writes it: `BPFI`, `2xBPFO`, `BPFI-1x`, `2xBSF+FTF`, `3x`.
    pub fn label(&self) -> String {
        let carrier = |family: Family, h: u32| {
            if h == 1 {
                family.label().to_string()
            } else if family == Family::TwoBsf {
                format!("{}x2xBSF", h)
            } else {
                format!("{h}x{}", family.label())
            }
        };
        match *self {
            LineKind::Harmonic { family, h } => carrier(family, h),
            LineKind::Sideband {
                family,
                h,
                side,
                modulation,
            } => {
                let m = match modulation {
                    None => "1x".to_string(),
                    Some(f) => f.label().to_string(),
                };
                let sign = if side < 0 { '-' } else { '+' };
                let k = side.unsigned_abs();
                if k == 1 {
                    format!("{}{sign}{m}", carrier(family, h))
                } else {
                    format!("{}{sign}{k}{m}", carrier(family, h))
                }
            }
            LineKind::Shaft { h } => format!("{h}x"),
        }
    }
}

/// One line tested in an envelope spectrum.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LineCheck {
    /// What the line is.
    pub kind: LineKind,
    /// Label, e.g. `BPFI+1x`.
    pub label: String,
    /// The class whose fault predicts it (`Normal` for shaft harmonics).
    pub class: FaultClass,
    /// Where the kinematics put it, Hz.
    pub expected_hz: f64,
    /// Half-width of the search window, Hz.
    pub tolerance_hz: f64,
    /// The largest peak in the window, Hz (interpolated).
    pub found_hz: f64,
    /// Peak over the local floor, dB.
    pub snr_db: f64,
    /// −log10 of the probability that the floor alone makes such a peak in the window.
    pub evidence: f64,
    /// True when no line of another class (or a shaft harmonic) falls within the combined
    /// tolerances, so the line speaks for its class alone.
    pub unique: bool,
    /// False when the line lies outside what the spectrum can resolve (too close to 0 Hz
    /// or beyond the band's envelope range); such a line carries no evidence.
    pub testable: bool,
}

/// How lines are searched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchSettings {
    /// Relative slip tolerance of a carrier line (rolling elements slip: 1–2 %).
    pub slip: f64,
    /// Harmonics tested per family.
    pub harmonics: u32,
}

/// A line to test: what, for which class, where, how wide.
#[derive(Debug, Clone, Copy)]
struct Planned {
    kind: LineKind,
    class: FaultClass,
    expected_hz: f64,
    tolerance_hz: f64,
}

fn plan_lines(f: &DefectFrequencies, s: &SearchSettings, df: f64) -> Vec<Planned> {
    let mut out = Vec::new();
    let fr = f.shaft_hz;
    let carrier_tol = |hz: f64| (s.slip * hz).max(1.5 * df);
    let side_tol = |hz: f64| (s.slip * hz).max(1.5 * df);
    let carrier = |out: &mut Vec<Planned>, family: Family, class: FaultClass, h: u32| {
        let hz = f.of(family) * f64::from(h);
        out.push(Planned {
            kind: LineKind::Harmonic { family, h },
            class,
            expected_hz: hz,
            tolerance_hz: carrier_tol(hz),
        });
    };
    for h in 1..=s.harmonics + 1 {
        carrier(&mut out, Family::Bpfo, FaultClass::OuterRace, h);
    }
    for h in 1..=s.harmonics {
        carrier(&mut out, Family::Bpfi, FaultClass::InnerRace, h);
        for side in [-1, 1] {
            let hz = f.bpfi_hz * f64::from(h) + f64::from(side) * fr;
            out.push(Planned {
                kind: LineKind::Sideband {
                    family: Family::Bpfi,
                    h,
                    side,
                    modulation: None,
                },
                class: FaultClass::InnerRace,
                expected_hz: hz,
                tolerance_hz: side_tol(f.bpfi_hz * f64::from(h)),
            });
        }
    }
    carrier(&mut out, Family::Bsf, FaultClass::Ball, 1);
    for h in 1..=s.harmonics {
        carrier(&mut out, Family::TwoBsf, FaultClass::Ball, h);
        for side in [-1, 1] {
            let hz = f.of(Family::TwoBsf) * f64::from(h) + f64::from(side) * f.ftf_hz;
            out.push(Planned {
                kind: LineKind::Sideband {
                    family: Family::TwoBsf,
                    h,
                    side,
                    modulation: Some(Family::Ftf),
                },
                class: FaultClass::Ball,
                expected_hz: hz,
                tolerance_hz: side_tol(f.of(Family::TwoBsf) * f64::from(h)),
            });
        }
    }
    for h in 1..=s.harmonics {
        carrier(&mut out, Family::Ftf, FaultClass::Cage, h);
    }
    for h in 1..=2 * s.harmonics + 4 {
        let hz = fr * f64::from(h);
        out.push(Planned {
            kind: LineKind::Shaft { h },
            class: FaultClass::Normal,
            expected_hz: hz,
            tolerance_hz: (0.005 * hz).max(1.5 * df),
        });
    }
    out
}

/// Tests every line of every class in `ses`.
pub fn check_lines(
    ses: &EnvelopeSpectrum,
    freqs: &DefectFrequencies,
    settings: &SearchSettings,
    scratch: &mut Vec<f32>,
) -> Vec<LineCheck> {
    let df = ses.df_hz;
    let planned = plan_lines(freqs, settings, df);
    let max_hz = ses.max_hz().min(ses.band.width_hz());
    let mut out: Vec<LineCheck> = Vec::with_capacity(planned.len());
    for (i, p) in planned.iter().enumerate() {
        let unique = p.class == FaultClass::Normal
            || planned.iter().enumerate().all(|(j, q)| {
                j == i
                    || q.class == p.class
                    || (p.expected_hz - q.expected_hz).abs() > p.tolerance_hz + q.tolerance_hz
            });
        let lo_hz = p.expected_hz - p.tolerance_hz;
        let hi_hz = p.expected_hz + p.tolerance_hz;
        let testable = lo_hz > 3.0 * df && hi_hz < 0.9 * max_hz;
        let mut check = LineCheck {
            kind: p.kind,
            label: p.kind.label(),
            class: p.class,
            expected_hz: p.expected_hz,
            tolerance_hz: p.tolerance_hz,
            found_hz: p.expected_hz,
            snr_db: 0.0,
            evidence: 0.0,
            unique,
            testable,
        };
        if testable {
            let lo = (lo_hz / df).floor() as usize;
            let hi = (hi_hz / df).ceil() as usize;
            if let Some(peak) = max_in_range(&ses.power, lo, hi) {
                let floor = local_floor(ses, lo, hi, p.expected_hz, scratch);
                if floor > 0.0 {
                    let ratio = peak.height.max(0.0) / floor;
                    check.found_hz = peak.position * df;
                    check.snr_db = 10.0 * ratio.max(1e-12).log10();
                    check.evidence = evidence(ratio, ses.dof, hi + 1 - lo);
                }
            }
        }
        out.push(check);
    }
    out
}

/// The mean of the floor around a search window, from the median of the bins on both
/// sides (the window itself and a guard of two bins excluded).
fn local_floor(
    ses: &EnvelopeSpectrum,
    lo: usize,
    hi: usize,
    centre_hz: f64,
    scratch: &mut Vec<f32>,
) -> f64 {
    let df = ses.df_hz;
    let n = ses.power.len();
    let span = ((0.25 * centre_hz / df) as usize).clamp(20, 200);
    let guard = 2;
    let left_lo = lo.saturating_sub(guard + span).max(2);
    let left_hi = lo.saturating_sub(guard);
    let right_lo = (hi + guard + 1).min(n);
    let right_hi = (hi + guard + 1 + span).min(n);
    let mut vals: Vec<f32> = Vec::with_capacity(2 * span);
    if left_hi > left_lo {
        vals.extend_from_slice(&ses.power[left_lo..left_hi]);
    }
    if right_hi > right_lo {
        vals.extend_from_slice(&ses.power[right_lo..right_hi]);
    }
    if vals.len() < 8 {
        return 0.0;
    }
    let m = f64::from(median(&vals, scratch));
    mean_from_median(m, ses.dof)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bearing::Catalogue;

    #[test]
    fn overlapping_families_of_the_6205_are_not_unique() {
        let b = Catalogue::builtin();
        let f = b.get("cwru-6205").unwrap().frequencies_at_rpm(1797.0);
        let s = SearchSettings {
            slip: 0.02,
            harmonics: 3,
        };
        let p = plan_lines(&f, &s, 0.7);
        let find = |label: &str| p.iter().find(|l| l.kind.label() == label).unwrap();
        // 3xBPFO (10.75x) and 2xBPFI (10.83x) lie within each other's slip windows.
        let a = find("3xBPFO");
        let b2 = find("2xBPFI");
        assert!((a.expected_hz - b2.expected_hz).abs() < a.tolerance_hz + b2.tolerance_hz);
        assert_eq!(
            LineKind::Sideband {
                family: Family::Bpfi,
                h: 1,
                side: -1,
                modulation: None
            }
            .label(),
            "BPFI-1x"
        );
        assert_eq!(
            LineKind::Sideband {
                family: Family::TwoBsf,
                h: 1,
                side: 1,
                modulation: Some(Family::Ftf)
            }
            .label(),
            "2xBSF+FTF"
        );
    }
}
