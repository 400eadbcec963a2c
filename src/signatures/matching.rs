//! Matching a report against the library, in the order domain.
//!
//! The observed indicator vector `x` (see [`super::vector`]) is compared with each class's
//! signature `s` at the observed speed, interpolated linearly between the two grid speeds
//! around it. The similarity is a weighted Jaccard (Ruzicka) index with a floor `c`:
//!
//! ```text
//! similarity(x, s) = (Σ min(x_i, s_i) + c) / (Σ max(x_i, s_i) + c),  c = 1
//! ```
//!
//! It is 1 for identical vectors, falls with every line one shows and the other does not,
//! and needs no normalisation of levels because strengths saturate. The floor `c` keeps
//! two near-empty vectors (a healthy machine against the healthy signature) similar
//! instead of dividing noise by noise. A class's similarity is its best over the defect
//! sizes in the library.

use super::library::{BearingIndex, Library, SignatureClass};
use super::vector::{SLOTS, Vector, family_slots, of_report};
use crate::bearing::Family;
use crate::diagnosis::{FaultClass, Report};
use serde::Serialize;

/// The floor of the similarity (see the module documentation).
const FLOOR: f32 = 1.0;

/// A line counts as shown (by a signature or by the observation) from this strength: a
/// line at its significance threshold scores about 0.55.
const SHOWN: f32 = 0.5;

/// Relative difference of defect orders beyond which a report is of another bearing.
const ORDER_TOLERANCE: f64 = 1e-6;

/// Why no match was made. Small and `Copy`: the daemon's hot path counts these.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum MatchUnavailable {
    /// The library has no signatures of this bearing.
    #[error("the library has no signatures of this bearing")]
    BearingNotInLibrary,
    /// The report's defect orders are not those of the library's bearing of that name.
    #[error("the report's bearing geometry differs from the library's bearing of that name")]
    OtherGeometry,
    /// The speed lies outside the library's grid.
    #[error("speed {speed_rpm:.1} r/min is outside the library's grid ({from_rpm}–{to_rpm} r/min)")]
    SpeedOutsideGrid {
        /// The report's speed.
        speed_rpm: f64,
        /// Lowest grid speed.
        from_rpm: f64,
        /// Highest grid speed.
        to_rpm: f64,
    },
    /// The block carried no signal, so there is nothing to match.
    #[error("the block carries no signal")]
    NoSignal,
    /// The library lacks a class's signature at a grid speed around the report's.
    #[error("the library lacks signatures at the grid speeds around this one")]
    Incomplete,
}

/// The similarity of one class.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClassSimilarity {
    /// The class.
    pub class: FaultClass,
    /// Similarity in [0, 1].
    pub similarity: f64,
    /// The defect width whose signature fits best, m (absent for normal).
    pub size_m: Option<f64>,
}

/// How well a report fits the physics: per class a similarity, the best class, and the
/// lines that agree or disagree with its signature.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Match {
    /// The report's speed, r/min.
    pub speed_rpm: f64,
    /// The grid speeds interpolated between, r/min.
    pub between_rpm: (f64, f64),
    /// Every class, best first.
    pub classes: Vec<ClassSimilarity>,
    /// The best-fitting class.
    pub best: FaultClass,
    /// Its similarity.
    pub similarity: f64,
    /// Its lead over the runner-up.
    pub margin: f64,
    /// What agrees with the best class's signature, e.g. `2xBSF with ±FTF sidebands as
    /// the ball signature predicts`, `no BPFI family`.
    pub agreeing: Vec<String>,
    /// What disagrees, e.g. `no BPFO family, which the outer race signature predicts`.
    pub disagreeing: Vec<String>,
    /// One sentence for a person.
    pub summary: String,
}

/// Weighted Jaccard similarity with a floor (module documentation).
pub fn similarity(x: &Vector, s: &Vector) -> f64 {
    let (mut lo, mut hi) = (FLOOR, FLOOR);
    for i in 0..SLOTS {
        lo += x[i].min(s[i]);
        hi += x[i].max(s[i]);
    }
    f64::from(lo / hi)
}

fn interpolate(a: &Vector, b: &Vector, w: f32) -> Vector {
    let mut out = [0f32; SLOTS];
    for i in 0..SLOTS {
        out[i] = a[i] + w * (b[i] - a[i]);
    }
    out
}

impl Library {
    /// Matches `report` of a channel watching `bearing` against the library. Cheap (a
    /// few microseconds): the report's vector, one interpolation and one similarity per
    /// class and size, and the short texts of the best class.
    ///
    /// # Errors
    /// [`MatchUnavailable`] saying why no match was made.
    pub fn match_report(&self, bearing: &str, report: &Report) -> Result<Match, MatchUnavailable> {
        let b = self
            .index
            .iter()
            .find(|b| b.name == bearing)
            .ok_or(MatchUnavailable::BearingNotInLibrary)?;
        if report.verdict.class == FaultClass::NoSignal || report.bands.is_empty() {
            return Err(MatchUnavailable::NoSignal);
        }
        let fr = report.shaft_hz;
        let f = &report.frequencies;
        let observed = [f.ftf_hz / fr, f.bsf_hz / fr, f.bpfo_hz / fr, f.bpfi_hz / fr];
        if observed
            .iter()
            .zip(b.orders)
            .any(|(o, l)| o.is_nan() || (o - l).abs() > ORDER_TOLERANCE * l)
        {
            return Err(MatchUnavailable::OtherGeometry);
        }
        let rpm = fr * 60.0;
        let (lo, hi, w) = bracket(b, rpm)?;
        let x = of_report(report);
        // Best (similarity, size, vector) per class.
        let mut best: [Option<(f64, Option<f64>, Vector)>; 4] = [None; 4];
        for (class, size, track) in &b.tracks {
            let (Some(a), Some(c)) = (&track[lo], &track[hi]) else {
                return Err(MatchUnavailable::Incomplete);
            };
            let s = interpolate(a, c, w as f32);
            let sim = similarity(&x, &s);
            let slot = &mut best[*class as usize];
            if slot.is_none_or(|(v, _, _)| sim > v) {
                *slot = Some((sim, *size, s));
            }
        }
        let mut classes: Vec<(SignatureClass, f64, Option<f64>, Vector)> = SignatureClass::ALL
            .iter()
            .filter_map(|&c| best[c as usize].map(|(v, size, s)| (c, v, size, s)))
            .collect();
        if classes.is_empty() {
            return Err(MatchUnavailable::Incomplete);
        }
        // Stable: on a tie the earlier class (healthy first) stays ahead.
        classes.sort_by(|a, b| b.1.total_cmp(&a.1));
        let (top, top_sim, _, top_sig) = classes[0];
        let margin = top_sim - classes.get(1).map_or(0.0, |c| c.1);
        let (agreeing, disagreeing) = explain(self, top, &top_sig, &x);
        let best_class = top.fault_class();
        let runner = classes.get(1).map_or(String::new(), |c| {
            format!(", next {} {:.2}", c.0.fault_class(), c.1)
        });
        let mut summary = format!(
            "fits the {} signature best (similarity {:.2}{runner})",
            best_class, top_sim
        );
        if !agreeing.is_empty() {
            summary.push_str(": ");
            summary.push_str(&agreeing.join("; "));
        }
        if !disagreeing.is_empty() {
            summary.push_str("; but ");
            summary.push_str(&disagreeing.join("; "));
        }
        Ok(Match {
            speed_rpm: rpm,
            between_rpm: (b.speeds[lo], b.speeds[hi]),
            classes: classes
                .iter()
                .map(|&(c, v, size, _)| ClassSimilarity {
                    class: c.fault_class(),
                    similarity: v,
                    size_m: size,
                })
                .collect(),
            best: best_class,
            similarity: top_sim,
            margin,
            agreeing,
            disagreeing,
            summary,
        })
    }
}

/// The grid speeds around `rpm` and the weight of the upper one.
fn bracket(b: &BearingIndex, rpm: f64) -> Result<(usize, usize, f64), MatchUnavailable> {
    let outside = MatchUnavailable::SpeedOutsideGrid {
        speed_rpm: rpm,
        from_rpm: b.speeds.first().copied().unwrap_or(0.0),
        to_rpm: b.speeds.last().copied().unwrap_or(0.0),
    };
    let (Some(&first), Some(&last)) = (b.speeds.first(), b.speeds.last()) else {
        return Err(outside);
    };
    let eps = 1e-9 * last;
    if !(rpm >= first - eps && rpm <= last + eps) {
        return Err(outside);
    }
    if b.speeds.len() == 1 {
        return Ok((0, 0, 0.0));
    }
    let hi = b
        .speeds
        .partition_point(|&r| r < rpm)
        .clamp(1, b.speeds.len() - 1);
    let lo = hi - 1;
    let w = ((rpm - b.speeds[lo]) / (b.speeds[hi] - b.speeds[lo])).clamp(0.0, 1.0);
    Ok((lo, hi, w))
}

/// The families a person reads, with the sidebands they carry.
const FAMILIES: [(Family, &str, &str); 5] = [
    (Family::Bpfo, "BPFO", ""),
    (Family::Bpfi, "BPFI", "±1x"),
    (Family::TwoBsf, "2xBSF", "±FTF"),
    (Family::Bsf, "BSF", ""),
    (Family::Ftf, "FTF", ""),
];

/// The agreeing and disagreeing lines of the observation `x` against the signature `s`
/// of `class`, family by family.
fn explain(
    lib: &Library,
    class: SignatureClass,
    s: &Vector,
    x: &Vector,
) -> (Vec<String>, Vec<String>) {
    let name = class.fault_class().label();
    let labels = &lib.labels;
    let list = |idx: &[usize]| {
        idx.iter()
            .map(|&i| labels[i].as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut agree = Vec::new();
    let mut disagree = Vec::new();
    for (family, fname, sb_name) in FAMILIES {
        let (carriers, sidebands) = family_slots(family);
        let pick = |v: &Vector, idx: &[usize]| -> Vec<usize> {
            idx.iter().copied().filter(|&i| v[i] >= SHOWN).collect()
        };
        let (pc, oc) = (pick(s, carriers), pick(x, carriers));
        let (ps, os) = (pick(s, sidebands), pick(x, sidebands));
        let both: Vec<usize> = oc.iter().copied().filter(|i| pc.contains(i)).collect();
        let sb_both = os.iter().any(|i| ps.contains(i));
        match (pc.is_empty(), oc.is_empty()) {
            (false, false) => {
                if both.is_empty() {
                    disagree.push(format!(
                        "{} where the {name} signature has {}",
                        list(&oc),
                        list(&pc)
                    ));
                } else {
                    let sb = if sb_both {
                        format!(" with {sb_name} sidebands")
                    } else {
                        String::new()
                    };
                    agree.push(format!(
                        "{}{sb} as the {name} signature predicts",
                        list(&both)
                    ));
                    let missing: Vec<usize> =
                        pc.iter().copied().filter(|i| !oc.contains(i)).collect();
                    if !missing.is_empty() {
                        disagree.push(format!("no {}", list(&missing)));
                    }
                    let extra: Vec<usize> =
                        oc.iter().copied().filter(|i| !pc.contains(i)).collect();
                    if !extra.is_empty() {
                        disagree.push(format!(
                            "{} present, which the {name} signature does not show",
                            list(&extra)
                        ));
                    }
                    if !ps.is_empty() && os.is_empty() {
                        disagree.push(format!(
                            "no {sb_name} sidebands of {fname}, which the {name} signature shows"
                        ));
                    }
                }
            }
            (false, true) => disagree.push(format!(
                "no {fname} family, which the {name} signature predicts"
            )),
            (true, false) => disagree.push(format!(
                "{}{} present, which the {name} signature does not show",
                list(&oc),
                if os.is_empty() {
                    String::new()
                } else {
                    format!(" with {sb_name} sidebands")
                }
            )),
            (true, true) => {
                if matches!(family, Family::Bpfo | Family::Bpfi | Family::TwoBsf) {
                    agree.push(format!("no {fname} family"));
                }
            }
        }
    }
    (agree, disagree)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn similarity_is_one_for_equal_vectors_and_falls_with_each_differing_line() {
        let mut a = [0f32; SLOTS];
        a[0] = 1.0;
        a[1] = 0.9;
        assert!((similarity(&a, &a) - 1.0).abs() < 1e-6);
        let mut b = a;
        b[4] = 1.0;
        let one = similarity(&a, &b);
        b[7] = 1.0;
        let two = similarity(&a, &b);
        assert!(one < 1.0 && two < one, "{one} {two}");
        let empty = [0f32; SLOTS];
        assert_eq!(similarity(&empty, &empty), 1.0);
        assert!(similarity(&empty, &a) < 0.4);
    }

    #[test]
    fn interpolation_is_linear_between_grid_speeds() {
        let a = [0f32; SLOTS];
        let b = [1f32; SLOTS];
        let m = interpolate(&a, &b, 0.25);
        assert!(m.iter().all(|&v| (v - 0.25).abs() < 1e-6));
    }
}
