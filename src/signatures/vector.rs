//! The indicator vector of a report in the order domain: one slot per bearing line that
//! the analysis tests (harmonic `h` of a family, or one of its sidebands), named by what
//! it is rather than by its frequency, so that one vector describes the machine at every
//! speed. A slot holds the line's strength, a saturating function of its evidence
//! against noise relative to the strongest line, in [0, 1).

use crate::bearing::Family;
use crate::diagnosis::{LineKind, Report};

/// Slots: BPFO 1..4, BPFI 1..3 each with −1x and +1x, 2xBSF 1..3 each with −FTF and +FTF,
/// BSF, FTF 1..3. This is the layout the analysis tests with its default settings (three
/// harmonics, four for BPFO).
pub const SLOTS: usize = 26;

/// A report's indicator vector.
pub type Vector = [f32; SLOTS];

const BPFO_AT: usize = 0;
const BPFI_AT: usize = 4;
const TWO_BSF_AT: usize = 13;
const BSF_AT: usize = 22;
const FTF_AT: usize = 23;

/// The slot of a line, if it has one: shaft harmonics and harmonics beyond the layout
/// have none.
pub fn slot(kind: &LineKind) -> Option<usize> {
    match *kind {
        LineKind::Harmonic { family, h } => {
            let h = h as usize;
            match family {
                Family::Bpfo if (1..=4).contains(&h) => Some(BPFO_AT + h - 1),
                Family::Bpfi if (1..=3).contains(&h) => Some(BPFI_AT + 3 * (h - 1)),
                Family::TwoBsf if (1..=3).contains(&h) => Some(TWO_BSF_AT + 3 * (h - 1)),
                Family::Bsf if h == 1 => Some(BSF_AT),
                Family::Ftf if (1..=3).contains(&h) => Some(FTF_AT + h - 1),
                _ => None,
            }
        }
        LineKind::Sideband {
            family, h, side, ..
        } => {
            let h = h as usize;
            let off = match side {
                -1 => 1,
                1 => 2,
                _ => return None,
            };
            match family {
                Family::Bpfi if (1..=3).contains(&h) => Some(BPFI_AT + 3 * (h - 1) + off),
                Family::TwoBsf if (1..=3).contains(&h) => Some(TWO_BSF_AT + 3 * (h - 1) + off),
                _ => None,
            }
        }
        LineKind::Shaft { .. } => None,
    }
}

/// The line each slot stands for.
pub fn slot_kinds() -> [LineKind; SLOTS] {
    let mut out = [LineKind::Shaft { h: 0 }; SLOTS];
    let mut put = |k: LineKind| {
        if let Some(i) = slot(&k) {
            out[i] = k;
        }
    };
    for h in 1..=4 {
        put(LineKind::Harmonic {
            family: Family::Bpfo,
            h,
        });
    }
    for (family, modulation) in [(Family::Bpfi, None), (Family::TwoBsf, Some(Family::Ftf))] {
        for h in 1..=3 {
            put(LineKind::Harmonic { family, h });
            for side in [-1, 1] {
                put(LineKind::Sideband {
                    family,
                    h,
                    side,
                    modulation,
                });
            }
        }
    }
    put(LineKind::Harmonic {
        family: Family::Bsf,
        h: 1,
    });
    for h in 1..=3 {
        put(LineKind::Harmonic {
            family: Family::Ftf,
            h,
        });
    }
    out
}

/// The labels of the slots (`BPFO`, `2xBPFO`, …, `BPFI-1x`, …, `3xFTF`).
pub fn slot_labels() -> Vec<String> {
    slot_kinds().iter().map(LineKind::label).collect()
}

/// A family's slots: (carriers, sidebands).
pub fn family_slots(family: Family) -> (&'static [usize], &'static [usize]) {
    match family {
        Family::Bpfo => (&[0, 1, 2, 3], &[]),
        Family::Bpfi => (&[4, 7, 10], &[5, 6, 8, 9, 11, 12]),
        Family::TwoBsf => (&[13, 16, 19], &[14, 15, 17, 18, 20, 21]),
        Family::Bsf => (&[22], &[]),
        Family::Ftf => (&[23, 24, 25], &[]),
    }
}

/// Evidence a line has from noise alone, roughly (−log10 of a uniform p has mean 0.43;
/// the largest of a window's bins a little more), subtracted before saturation.
const NOISE_EVIDENCE: f64 = 1.0;

/// Strength of a line with `evidence` on a `scale` (the single-line threshold, see
/// [`profile`]): 1 − exp(−(evidence − 1)/scale), so a line at the scale scores about 0.55
/// and a strong one nears 1 whatever its exact evidence.
pub fn strength(evidence: f64, threshold: f64) -> f32 {
    let t = threshold.max(1.0);
    let e = (evidence - NOISE_EVIDENCE).max(0.0);
    (1.0 - (-e / t).exp()) as f32
}

/// Evidence per slot as a library stores it, and the report's single-line threshold.
pub type Evidence = [f32; SLOTS];

/// The evidence of each slot's line in `report` (−log10 p), the strongest over every
/// candidate band (so that it does not depend on which band carried the verdict), with
/// the report's single-line threshold. Untestable lines and sidebands without their
/// carrier count zero, as in the verdict.
pub fn evidence_of(report: &Report) -> (Evidence, f64) {
    let mut e = [0f32; SLOTS];
    for band in &report.bands {
        for l in &band.lines {
            if !(l.testable && l.carrier_found) {
                continue;
            }
            if let Some(i) = slot(&l.kind) {
                e[i] = e[i].max(l.evidence as f32);
            }
        }
    }
    (e, report.line_threshold)
}

/// Fraction of the strongest line's evidence that a line needs to score as strongly as
/// a line just over the significance threshold does (see [`profile`]).
pub const RELATIVE_SCALE: f64 = 0.25;

/// The indicator vector of an evidence set: each line's [`strength`] on a scale that is
/// the significance threshold, or a quarter of the strongest line's evidence when that is
/// larger. So the vector describes the *pattern* of the envelope spectrum — which lines
/// stand out, relative to the strongest — rather than its level: a real machine shows
/// more lines than the model (looseness, other sources), most of them far weaker than the
/// defect's own family, and the simulator's levels are not a real machine's.
pub fn profile(e: &Evidence, threshold: f64) -> Vector {
    let strongest = e.iter().copied().fold(0f32, f32::max);
    let scale = threshold.max(RELATIVE_SCALE * f64::from(strongest));
    let mut v = [0f32; SLOTS];
    for (o, &x) in v.iter_mut().zip(e) {
        *o = strength(f64::from(x), scale);
    }
    v
}

/// The indicator vector of `report`.
pub fn of_report(report: &Report) -> Vector {
    let (e, t) = evidence_of(report);
    profile(&e, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_slot_has_one_line_and_the_labels_read_as_an_analyst_writes_them() {
        let kinds = slot_kinds();
        for (i, k) in kinds.iter().enumerate() {
            assert_eq!(slot(k), Some(i), "{k:?}");
        }
        let labels = slot_labels();
        assert_eq!(labels[0], "BPFO");
        assert_eq!(labels[3], "4xBPFO");
        assert_eq!(labels[5], "BPFI-1x");
        assert_eq!(labels[14], "2xBSF-FTF");
        assert_eq!(labels[22], "BSF");
        assert_eq!(labels[25], "3xFTF");
        for f in Family::ALL {
            let (c, s) = family_slots(f);
            for &i in c {
                assert!(matches!(kinds[i], LineKind::Harmonic { family, .. } if family == f));
            }
            for &i in s {
                assert!(matches!(kinds[i], LineKind::Sideband { family, .. } if family == f));
            }
        }
    }

    #[test]
    fn strength_saturates_and_noise_scores_near_zero() {
        assert_eq!(strength(0.5, 5.0), 0.0);
        let just = strength(5.0, 5.0);
        assert!((0.5..0.6).contains(&just), "{just}");
        assert!(strength(300.0, 5.0) > 0.999);
        assert!(strength(10.0, 5.0) < strength(20.0, 5.0));
    }

    #[test]
    fn the_profile_is_relative_to_the_strongest_line_once_it_is_strong() {
        let mut weak = [0f32; SLOTS];
        weak[0] = 8.0;
        weak[1] = 6.0;
        let mut strong = weak;
        strong[0] = 300.0;
        let (w, s) = (profile(&weak, 5.0), profile(&strong, 5.0));
        // Below four times the threshold the scale is the threshold.
        assert!(w[1] > 0.6, "{}", w[1]);
        // Beside a line of evidence 300, a line of 6 is a detail.
        assert!(s[1] < 0.1 && s[0] > 0.95, "{} {}", s[1], s[0]);
    }
}
