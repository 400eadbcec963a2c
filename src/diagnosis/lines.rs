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

use super::evidence::{FloorEstimate, FloorEvidence, mean_from_median};
use super::verdict::FaultClass;
use crate::bearing::{DefectFrequencies, Family};
use crate::dsp::EnvelopeSpectrum;
use crate::dsp::peaks::{interpolate, median_in_place};
use std::borrow::Cow;

/// What a tested line is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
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
        use std::fmt::Write;
        // Written into one string: a window labels some hundred lines, and formatting the
        // parts apart cost three allocations a label.
        let mut s = String::with_capacity(16);
        let carrier = |s: &mut String, family: Family, h: u32| {
            if h == 1 {
                s.push_str(family.label());
            } else if family == Family::TwoBsf {
                let _ = write!(s, "{h}x2xBSF");
            } else {
                let _ = write!(s, "{h}x{}", family.label());
            }
        };
        match *self {
            LineKind::Harmonic { family, h } => carrier(&mut s, family, h),
            LineKind::Sideband {
                family,
                h,
                side,
                modulation,
            } => {
                carrier(&mut s, family, h);
                s.push(if side < 0 { '-' } else { '+' });
                let k = side.unsigned_abs();
                if k != 1 {
                    let _ = write!(s, "{k}");
                }
                s.push_str(modulation.map_or("1x", |f| f.label()));
            }
            LineKind::Shaft { h } => {
                let _ = write!(s, "{h}x");
            }
        }
        s
    }
}

/// Harmonics (and their sidebands) and shaft orders whose labels [`LABELS`] holds.
const LABELLED_HARMONICS: u32 = 16;
const LABELLED_SHAFT_ORDERS: u32 = 128;
/// Sideband offsets labelled (−2, −1, +1, +2), per modulation (shaft, FTF).
const LABELLED_SIDES: usize = 4;
/// Slots per harmonic of a family: the carrier, then its sidebands.
const SLOTS_PER_HARMONIC: usize = 1 + 2 * LABELLED_SIDES;

/// The labels of the lines an analysis tests, formed once, at the places
/// [`LineKind::label_slot`] gives: a window tests some hundred and fifty lines, and
/// formatting each label anew cost 2–3 % of the window.
static LABELS: std::sync::LazyLock<Vec<String>> = std::sync::LazyLock::new(|| {
    let mut kinds = Vec::new();
    for family in Family::ALL {
        for h in 1..=LABELLED_HARMONICS {
            kinds.push(LineKind::Harmonic { family, h });
            for modulation in [None, Some(Family::Ftf)] {
                for side in [-2, -1, 1, 2] {
                    kinds.push(LineKind::Sideband {
                        family,
                        h,
                        side,
                        modulation,
                    });
                }
            }
        }
    }
    kinds.extend((1..=LABELLED_SHAFT_ORDERS).map(|h| LineKind::Shaft { h }));
    let mut table = vec![String::new(); kinds.len()];
    for k in kinds {
        let slot = k.label_slot().expect("every kind listed has a slot");
        table[slot] = k.label();
    }
    table
});

impl LineKind {
    /// Where [`LABELS`] keeps this kind's label, if it does.
    fn label_slot(&self) -> Option<usize> {
        let family_at = |f: Family| Family::ALL.iter().position(|&g| g == f);
        let per_family = LABELLED_HARMONICS as usize * SLOTS_PER_HARMONIC;
        match *self {
            LineKind::Harmonic { family, h } if (1..=LABELLED_HARMONICS).contains(&h) => {
                Some(family_at(family)? * per_family + (h as usize - 1) * SLOTS_PER_HARMONIC)
            }
            LineKind::Sideband {
                family,
                h,
                side,
                modulation,
            } if (1..=LABELLED_HARMONICS).contains(&h) => {
                let m = match modulation {
                    None => 0,
                    Some(Family::Ftf) => 1,
                    Some(_) => return None,
                };
                let s = match side {
                    -2 => 0,
                    -1 => 1,
                    1 => 2,
                    2 => 3,
                    _ => return None,
                };
                Some(
                    family_at(family)? * per_family
                        + (h as usize - 1) * SLOTS_PER_HARMONIC
                        + 1
                        + m * LABELLED_SIDES
                        + s,
                )
            }
            LineKind::Shaft { h } if (1..=LABELLED_SHAFT_ORDERS).contains(&h) => {
                Some(Family::ALL.len() * per_family + h as usize - 1)
            }
            _ => None,
        }
    }

    /// [`LineKind::label`], borrowed from a table formed once for the lines an analysis
    /// tests (formatted only for a kind beyond it).
    pub fn shared_label(&self) -> Cow<'static, str> {
        match self.label_slot() {
            Some(i) => Cow::Borrowed(LABELS[i].as_str()),
            None => Cow::Owned(self.label()),
        }
    }
}

/// One line tested in an envelope spectrum.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LineCheck {
    /// What the line is.
    pub kind: LineKind,
    /// Label, e.g. `BPFI+1x`.
    pub label: Cow<'static, str>,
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
    /// For a sideband: whether its carrier was found, and at a strength that can carry
    /// it (a modulation sideband is not far stronger than its carrier). A sideband
    /// without such a carrier proves nothing by itself and does not count.
    pub carrier_found: bool,
}

/// How lines are searched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchSettings {
    /// Relative slip tolerance of a carrier line (rolling elements slip: 1–2 %).
    pub slip: f64,
    /// Harmonics tested per family.
    pub harmonics: u32,
}

/// How far (dB) a sideband may stand above its carrier and still be taken as its
/// modulation sideband. The envelope of a defect modulated by the load zone or the cage
/// is the impulse series times a non-negative modulation m(t) ≥ 0, so the line at
/// carrier ± j·modulation has the carrier's amplitude times the j-th Fourier coefficient
/// of m, which is never larger than its mean (the carrier's factor). The allowance
/// covers noise and the two local floors differing; a sideband 10 dB over its carrier
/// is another source's line that happens to sit there (another bearing's defect line,
/// for one).
const SIDEBAND_EXCESS_DB: f64 = 6.0;

/// Evidence at which a fundamental is taken as found, so that its harmonics and
/// sidebands are looked for where it actually is rather than where the kinematics put it.
const ANCHOR_EVIDENCE: f64 = 3.0;

/// A family to search: which, for which class, how many harmonics, and the modulation
/// whose sidebands it carries (`None` inside: the shaft), with its frequency in Hz.
type FamilyPlan = (Family, FaultClass, u32, Option<(Option<Family>, f64)>);

/// Where a tested line was found and how strongly, for the lines that depend on it.
#[derive(Clone, Copy)]
struct Found {
    found_hz: f64,
    snr_db: f64,
    evidence: f64,
}

/// The outcome of one search window.
struct Window {
    found_hz: f64,
    snr_db: f64,
    evidence: f64,
    testable: bool,
}

/// Tests the window `centre ± tol` (Hz). The window's maximum counts only if it is a
/// peak of the window: when it sits on an edge with a higher bin just outside, the line
/// is outside the window (its skirt leaks in) and the best interior peak is taken instead.
fn test_window(
    ses: &EnvelopeSpectrum,
    floor_evidence: &FloorEvidence,
    centre: f64,
    tol: f64,
    max_hz: f64,
    scratch: &mut Vec<f32>,
) -> Window {
    let df = ses.df_hz;
    let lo_hz = centre - tol;
    let hi_hz = centre + tol;
    let mut w = Window {
        found_hz: centre,
        snr_db: 0.0,
        evidence: 0.0,
        testable: lo_hz > 3.0 * df && hi_hz < 0.9 * max_hz,
    };
    if !w.testable {
        return w;
    }
    let p = &ses.power;
    let lo = ((lo_hz / df).floor() as usize).max(1);
    let hi = ((hi_hz / df).ceil() as usize).min(p.len() - 2);
    if hi < lo {
        return w;
    }
    let is_peak = |k: usize| p[k] >= p[k - 1] && p[k] >= p[k + 1];
    let mut best: Option<usize> = None;
    for k in lo..=hi {
        if is_peak(k) && best.is_none_or(|b| p[k] > p[b]) {
            best = Some(k);
        }
    }
    let Some(k) = best else {
        return w;
    };
    let peak = interpolate(p, k);
    // An edge peak whose interpolated top lies outside the window belongs outside.
    let pos_hz = peak.position * df;
    if pos_hz < lo_hz - 0.25 * df || pos_hz > hi_hz + 0.25 * df {
        return w;
    }
    let (floor, floor_bins) = local_floor(ses, lo, hi, centre, scratch);
    if floor > 0.0 {
        let ratio = peak.height.max(0.0) / floor;
        w.found_hz = peak.position * df;
        w.snr_db = 10.0 * ratio.max(1e-12).log10();
        let estimate = FloorEstimate {
            bins: floor_bins,
            hann: true,
        };
        w.evidence = floor_evidence.evidence(ratio, hi + 1 - lo, estimate);
    }
    w
}

/// The search half-width of a family's fundamental at `hz`: the slip, and at least
/// one and a half bins so that a line between two bins is found; but never more than
/// the slip plus half a bin, which is all the uncertainty of an interpolated peak. At
/// low frequency the bin is a large part of the line (FTF near 12 Hz in a 1.35 Hz bin):
/// a window of 1.5 bins there, ±17 %, would take a line of another order for the FTF.
fn fundamental_tolerance(hz: f64, slip: f64, df: f64) -> f64 {
    (slip * hz).max(1.5 * df).min(slip * hz + 0.5 * df)
}

/// Tests every line of every class in `ses`. A family's fundamental is searched within
/// the slip tolerance; once found, its harmonics are searched at multiples of where it was
/// found and its sidebands at the found carriers ± the modulation, in narrow windows
/// (slip moves a whole family together, it does not scatter its lines).
pub fn check_lines(
    ses: &EnvelopeSpectrum,
    f: &DefectFrequencies,
    settings: &SearchSettings,
    scratch: &mut Vec<f32>,
) -> Vec<LineCheck> {
    let df = ses.df_hz;
    let max_hz = ses.max_hz().min(ses.valid_hz);
    let narrow = |hz: f64| (1.5 * df).max(0.003 * hz);
    let mut out: Vec<LineCheck> = Vec::with_capacity(64);
    // Every line of the spectrum shares its degrees of freedom.
    let floor_evidence = FloorEvidence::new(ses.dof);
    let push = |out: &mut Vec<LineCheck>,
                kind: LineKind,
                class: FaultClass,
                expected: f64,
                centre: f64,
                tol: f64,
                carrier_found: bool,
                scratch: &mut Vec<f32>|
     -> Found {
        let w = test_window(ses, &floor_evidence, centre, tol, max_hz, scratch);
        out.push(LineCheck {
            kind,
            label: kind.shared_label(),
            class,
            expected_hz: expected,
            tolerance_hz: tol,
            found_hz: w.found_hz,
            snr_db: w.snr_db,
            evidence: w.evidence,
            unique: true,
            testable: w.testable,
            carrier_found,
        });
        Found {
            found_hz: w.found_hz,
            snr_db: w.snr_db,
            evidence: w.evidence,
        }
    };
    // (family, class, harmonics, sideband modulation)
    let h = settings.harmonics;
    let families: [FamilyPlan; 5] = [
        (Family::Bpfo, FaultClass::OuterRace, h + 1, None),
        (
            Family::Bpfi,
            FaultClass::InnerRace,
            h,
            Some((None, f.shaft_hz)),
        ),
        (
            Family::TwoBsf,
            FaultClass::Ball,
            h,
            Some((Some(Family::Ftf), f.ftf_hz)),
        ),
        (Family::Bsf, FaultClass::Ball, 1, None),
        (Family::Ftf, FaultClass::Ball, h, None),
    ];
    for (family, class, harmonics, modulation) in families {
        let base = f.of(family);
        let mut anchor: Option<f64> = None;
        for k in 1..=harmonics {
            let expected = base * f64::from(k);
            let (centre, tol) = match anchor {
                Some(f1) => (f1 * f64::from(k), narrow(f1 * f64::from(k))),
                None => (expected, fundamental_tolerance(expected, settings.slip, df)),
            };
            let carrier = push(
                &mut out,
                LineKind::Harmonic { family, h: k },
                class,
                expected,
                centre,
                tol,
                true,
                scratch,
            );
            if k == 1 && carrier.evidence >= ANCHOR_EVIDENCE {
                anchor = Some(carrier.found_hz);
            }
            if let Some((mod_family, mod_hz)) = modulation {
                let carrier_found = carrier.evidence >= ANCHOR_EVIDENCE;
                for side in [-1i32, 1] {
                    let exp_sb = expected + f64::from(side) * mod_hz;
                    let (c, t) = if carrier_found {
                        (
                            carrier.found_hz + f64::from(side) * mod_hz,
                            narrow(carrier.found_hz),
                        )
                    } else {
                        (centre + f64::from(side) * mod_hz, tol)
                    };
                    let sb = push(
                        &mut out,
                        LineKind::Sideband {
                            family,
                            h: k,
                            side,
                            modulation: mod_family,
                        },
                        class,
                        exp_sb,
                        c,
                        t,
                        carrier_found,
                        scratch,
                    );
                    // A modulation sideband is no stronger than its carrier: a line far
                    // above the carrier is another source that happens to sit there.
                    if sb.snr_db > carrier.snr_db + SIDEBAND_EXCESS_DB
                        && let Some(l) = out.last_mut()
                    {
                        l.carrier_found = false;
                    }
                }
            }
        }
    }
    // Shaft harmonics over the whole range the families reach: looseness makes many.
    let reach = [
        f64::from(h + 1) * f.bpfo_hz,
        f64::from(h) * f.bpfi_hz + f.shaft_hz,
        f64::from(h) * f.of(Family::TwoBsf) + f.ftf_hz,
    ]
    .iter()
    .cloned()
    .fold(0.0, f64::max);
    let top = (reach / f.shaft_hz).ceil() as u32 + 1;
    for k in 1..=top {
        let hz = f.shaft_hz * f64::from(k);
        push(
            &mut out,
            LineKind::Shaft { h: k },
            FaultClass::Normal,
            hz,
            hz,
            narrow(hz),
            true,
            scratch,
        );
    }
    // Mark the lines whose windows overlap a window of another class.
    let windows: Vec<(FaultClass, f64, f64)> = out
        .iter()
        .map(|l| (l.class, l.expected_hz, l.tolerance_hz))
        .collect();
    for l in out.iter_mut() {
        if l.class == FaultClass::Normal {
            continue;
        }
        l.unique = windows.iter().all(|&(c, hz, tol)| {
            c == l.class
                || c == FaultClass::Normal
                || (l.expected_hz - hz).abs() > l.tolerance_hz + tol
        });
    }
    out
}

/// The mean of the floor around a search window, from the median of the bins on both
/// sides (the window itself and a guard of two bins excluded), and the number of bins
/// the median read.
fn local_floor(
    ses: &EnvelopeSpectrum,
    lo: usize,
    hi: usize,
    centre_hz: f64,
    scratch: &mut Vec<f32>,
) -> (f64, usize) {
    let df = ses.df_hz;
    let n = ses.power.len();
    let span = ((0.25 * centre_hz / df) as usize).clamp(20, 200);
    let guard = 2;
    let left_lo = lo.saturating_sub(guard + span).max(2);
    let left_hi = lo.saturating_sub(guard);
    let right_lo = (hi + guard + 1).min(n);
    let right_hi = (hi + guard + 1 + span).min(n);
    scratch.clear();
    if left_hi > left_lo {
        scratch.extend_from_slice(&ses.power[left_lo..left_hi]);
    }
    if right_hi > right_lo {
        scratch.extend_from_slice(&ses.power[right_lo..right_hi]);
    }
    let bins = scratch.len();
    if bins < 8 {
        return (0.0, bins);
    }
    let m = f64::from(median_in_place(scratch));
    (mean_from_median(m, ses.dof), bins)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::Band;

    #[test]
    fn a_fundamental_window_is_the_slip_and_at_most_half_a_bin_more() {
        // BPFO near 107 Hz: the slip (2 %) is wider than 1.5 bins, and stands.
        assert!((fundamental_tolerance(107.0, 0.02, 0.8) - 2.14).abs() < 1e-9);
        // FTF near 12 Hz in a 1.35 Hz bin: 1.5 bins would be ±17 %; slip + half a bin.
        let t = fundamental_tolerance(11.6, 0.02, 1.35);
        assert!((t - (0.232 + 0.675)).abs() < 1e-9, "{t}");
        assert!(t / 11.6 < 0.08);
        // Never narrower than the slip.
        assert!(fundamental_tolerance(11.6, 0.02, 1e-3) >= 0.232 - 1e-12);
    }

    fn spectrum_with_lines(df: f64, n: usize, lines: &[(f64, f32)]) -> EnvelopeSpectrum {
        let mut power = vec![1.0f32; n];
        // A deterministic, noise-like floor.
        let mut rng = crate::rng::Rng::new(3);
        for p in power.iter_mut() {
            *p = (0.5 + rng.uniform()) as f32;
        }
        for &(hz, a) in lines {
            let k = (hz / df).round() as usize;
            power[k] += a;
            power[k - 1] += 0.3 * a;
            power[k + 1] += 0.3 * a;
        }
        EnvelopeSpectrum {
            band: Band {
                lo_hz: 0.0,
                hi_hz: n as f64 * df * 2.0,
                level: 0.0,
                kurtosis: 0.0,
            },
            df_hz: df,
            power,
            segments: 20,
            dof: 38.0,
            valid_hz: n as f64 * df,
            kurtosis: 0.0,
        }
    }

    #[test]
    fn labels_read_as_an_analyst_writes_them() {
        let h = |family, h| LineKind::Harmonic { family, h };
        let sb = |family, h, side, modulation| LineKind::Sideband {
            family,
            h,
            side,
            modulation,
        };
        let cases = [
            (h(Family::Bpfo, 1), "BPFO"),
            (h(Family::Bpfi, 3), "3xBPFI"),
            (h(Family::TwoBsf, 1), "2xBSF"),
            (h(Family::TwoBsf, 2), "2x2xBSF"),
            (sb(Family::Bpfi, 1, -1, None), "BPFI-1x"),
            (sb(Family::Bpfi, 2, 1, None), "2xBPFI+1x"),
            (sb(Family::TwoBsf, 2, -1, Some(Family::Ftf)), "2x2xBSF-FTF"),
            (LineKind::Shaft { h: 11 }, "11x"),
        ];
        for (kind, want) in cases {
            assert_eq!(kind.label(), want);
        }
    }

    #[test]
    fn an_inner_race_family_is_found_with_its_sidebands() {
        let b = crate::bearing::Catalogue::builtin();
        let f = b.get("cwru-6205").unwrap().frequencies_at_rpm(1797.0);
        // BPFI slipped by 1 %, with harmonics and 1x sidebands.
        let bpfi = f.bpfi_hz * 0.99;
        let lines: Vec<(f64, f32)> = (1..=3)
            .flat_map(|h| {
                let c = bpfi * h as f64;
                [(c, 20.0), (c - f.shaft_hz, 6.0), (c + f.shaft_hz, 6.0)]
            })
            .collect();
        let ses = spectrum_with_lines(0.73, 4000, &lines);
        let s = SearchSettings {
            slip: 0.02,
            harmonics: 3,
        };
        let checks = check_lines(&ses, &f, &s, &mut Vec::new());
        for label in [
            "BPFI",
            "2xBPFI",
            "3xBPFI",
            "BPFI-1x",
            "BPFI+1x",
            "3xBPFI+1x",
        ] {
            let l = checks.iter().find(|l| l.label == label).unwrap();
            assert!(l.evidence > 10.0, "{label}: {}", l.evidence);
        }
        let bpfo = checks.iter().find(|l| l.label == "BPFO").unwrap();
        assert!(bpfo.evidence < 3.0, "BPFO {}", bpfo.evidence);
    }

    #[test]
    fn a_sideband_far_stronger_than_its_carrier_is_not_its_sideband() {
        let b = crate::bearing::Catalogue::builtin();
        let f = b.get("cwru-6205").unwrap().frequencies_at_rpm(1797.0);
        let two_bsf = 2.0 * f.bsf_hz;
        // A weak 2xBSF with a line at 2xBSF − FTF forty times stronger (another source's
        // line that sits there), and a true modulation at 2x2xBSF: carrier 30, sidebands 12.
        let lines = [
            (two_bsf, 4.0),
            (two_bsf - f.ftf_hz, 160.0),
            (2.0 * two_bsf, 30.0),
            (2.0 * two_bsf - f.ftf_hz, 12.0),
            (2.0 * two_bsf + f.ftf_hz, 12.0),
        ];
        let ses = spectrum_with_lines(0.73, 4000, &lines);
        let s = SearchSettings {
            slip: 0.02,
            harmonics: 3,
        };
        let checks = check_lines(&ses, &f, &s, &mut Vec::new());
        let get = |label: &str| checks.iter().find(|l| l.label == label).unwrap();
        let carrier = get("2xBSF");
        assert!(carrier.evidence >= ANCHOR_EVIDENCE, "{}", carrier.evidence);
        let stray = get("2xBSF-FTF");
        assert!(
            stray.snr_db > carrier.snr_db + SIDEBAND_EXCESS_DB && stray.evidence > 50.0,
            "{} dB over {} dB",
            stray.snr_db,
            carrier.snr_db
        );
        assert!(!stray.carrier_found);
        for label in ["2x2xBSF-FTF", "2x2xBSF+FTF"] {
            let l = get(label);
            assert!(l.carrier_found && l.evidence > 10.0, "{label}: {l:?}");
        }
    }

    #[test]
    fn a_line_just_outside_the_window_does_not_count() {
        let b = crate::bearing::Catalogue::builtin();
        let f = b.get("cwru-6205").unwrap().frequencies_at_rpm(1797.0);
        // A strong line 3 % above BPFO: its skirt reaches the window, it is not BPFO.
        let ses = spectrum_with_lines(0.73, 4000, &[(f.bpfo_hz * 1.03, 200.0)]);
        let s = SearchSettings {
            slip: 0.02,
            harmonics: 3,
        };
        let checks = check_lines(&ses, &f, &s, &mut Vec::new());
        let bpfo = checks.iter().find(|l| l.label == "BPFO").unwrap();
        assert!(bpfo.evidence < 3.0, "BPFO {}", bpfo.evidence);
    }

    #[test]
    fn overlapping_families_of_the_6205_are_marked_shared() {
        let b = crate::bearing::Catalogue::builtin();
        let f = b.get("cwru-6205").unwrap().frequencies_at_rpm(1797.0);
        let ses = spectrum_with_lines(0.73, 4000, &[]);
        let s = SearchSettings {
            slip: 0.02,
            harmonics: 3,
        };
        let checks = check_lines(&ses, &f, &s, &mut Vec::new());
        // 3xBPFO (10.75x) and 2xBPFI (10.83x) lie within each other's slip windows.
        assert!(!checks.iter().find(|l| l.label == "3xBPFO").unwrap().unique);
        assert!(!checks.iter().find(|l| l.label == "2xBPFI").unwrap().unique);
        assert!(checks.iter().find(|l| l.label == "BPFI").unwrap().unique);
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

    #[test]
    fn the_shared_labels_are_the_formatted_ones() {
        let mut kinds = vec![
            LineKind::Shaft { h: 1 },
            LineKind::Shaft { h: 128 },
            LineKind::Shaft { h: 129 },
            LineKind::Harmonic {
                family: Family::Bpfi,
                h: 17,
            },
        ];
        for family in Family::ALL {
            for h in 1..=17 {
                kinds.push(LineKind::Harmonic { family, h });
                for modulation in [None, Some(Family::Ftf), Some(Family::Bsf)] {
                    for side in -3..=3 {
                        kinds.push(LineKind::Sideband {
                            family,
                            h,
                            side,
                            modulation,
                        });
                    }
                }
            }
        }
        let mut slots = std::collections::HashSet::new();
        for k in kinds {
            assert_eq!(k.shared_label(), k.label(), "{k:?}");
            if let Some(i) = k.label_slot() {
                assert!(slots.insert(i), "{k:?} shares slot {i}");
            }
        }
    }
}
