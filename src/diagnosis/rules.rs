//! The verdict as an ordered list of named rules. Each rule reads the evidence of the
//! report (the bands, their lines and class scores, the block's statistics) and either
//! decides — a class, the band that carries it, and a typed [`Reason`] — or passes to
//! the next. The first rule that decides wins; the last always decides.
//!
//! Scores are in evidence units: the sum, over a class's significant lines, of the
//! evidence (−log10 of the chance that noise makes the line) above the threshold one line
//! needs, so a score of 6 says the lines together are a million times less likely under
//! noise than a line that is just significant.

use super::analyzer::{Report, SesPeak, near, on_shaft_harmonic};
use super::lines::{LineCheck, LineKind};
use super::verdict::{ClassEvidence, FaultClass, Reason, Strength, Verdict, comb_of, score_class};
use crate::bearing::Family;

/// Above this score a verdict is `Strong`: lines that no noise floor makes, 10^30 times
/// less likely than a line at the threshold. A choice of this project, set on the CWRU
/// and MFPT recordings, where the seeded faults score from tens to hundreds.
pub const STRONG_SCORE: f64 = 30.0;

/// Above this score (and up to [`STRONG_SCORE`]) a verdict is `Clear`, below it `Weak`:
/// a millionfold margin over one line at the threshold. A choice of this project.
pub const CLEAR_SCORE: f64 = 6.0;

/// A runner-up class that scores more than this fraction of the winner's score, on the
/// lines the winner does not explain, leaves the block unclassified: two families of
/// comparable strength are two sources (or a wrong bearing or speed), not one defect.
/// A choice of this project.
pub const RUNNER_UP_FRACTION: f64 = 0.25;

/// Kurtosis above which a block without significant lines is impulsive, hence abnormal:
/// twice the kurtosis of a Gaussian signal (3), which a healthy machine's vibration
/// approaches. A choice of this project, not a standard's limit.
pub const IMPULSIVE_KURTOSIS: f64 = 6.0;

/// A verdict and the index of the band that carries it.
#[derive(Debug, Clone)]
pub struct Decision {
    /// Index into [`Report::bands`].
    pub chosen: usize,
    /// The verdict.
    pub verdict: Verdict,
}

/// What the rules read: the report, the evidence a stray SES peak needs, and the class
/// that scored highest in any band.
pub struct Facts<'a> {
    /// The report, bands and lines complete, verdict not yet given.
    pub report: &'a Report,
    /// Evidence an SES peak needs to count (corrected for the bands examined).
    pub peak_threshold: f64,
    /// The best-scoring class over every band and the band's index, when one scores
    /// above zero.
    pub top: Option<(usize, &'a ClassEvidence)>,
}

impl<'a> Facts<'a> {
    /// The facts of `report`.
    pub fn new(report: &'a Report, peak_threshold: f64) -> Self {
        let mut best: Option<(usize, &ClassEvidence)> = None;
        for (i, b) in report.bands.iter().enumerate() {
            for c in &b.classes {
                if best.is_none_or(|(_, e)| c.score > e.score) {
                    best = Some((i, c));
                }
            }
        }
        Facts {
            report,
            peak_threshold,
            top: best.filter(|(_, e)| e.score > 0.0),
        }
    }
}

/// A rule: a decision, or `None` to let the next rule speak.
pub type Rule = fn(&Facts<'_>) -> Option<Decision>;

/// The rules in the order they are asked. The four that need no scoring class come
/// first; [`no_significant_line`] decides whenever no class scored, [`defect`] whenever
/// one did.
pub const RULES: [(&str, Rule); 8] = [
    ("unexplained_lines", unexplained_lines),
    ("cage_in_raw_spectrum", cage_in_raw_spectrum),
    ("impulsive_without_lines", impulsive_without_lines),
    ("no_significant_line", no_significant_line),
    ("stronger_unexplained_line", stronger_unexplained_line),
    ("two_families", two_families),
    ("ball_without_impact_series", ball_without_impact_series),
    ("defect", defect),
];

/// Gives `report` its verdict and chosen band: the first rule of [`RULES`] that decides.
pub fn decide(report: &mut Report, peak_threshold: f64) {
    let decision = {
        let facts = Facts::new(report, peak_threshold);
        RULES
            .iter()
            .find_map(|(_, rule)| rule(&facts))
            .unwrap_or_else(|| normal(&facts))
    };
    report.chosen = Some(decision.chosen);
    report.verdict = decision.verdict;
}

/// The strength of a score.
pub fn strength_of(score: f64) -> Strength {
    if score > STRONG_SCORE {
        Strength::Strong
    } else if score > CLEAR_SCORE {
        Strength::Clear
    } else {
        Strength::Weak
    }
}

/// No class scored, but significant envelope lines stand that are neither a shaft
/// harmonic nor a line of any class: the envelope is modulated by something, and the
/// bearing's kinematics at this speed do not say what (a wrong bearing or speed, or
/// another source such as a gear or a neighbouring bearing).
pub fn unexplained_lines(f: &Facts<'_>) -> Option<Decision> {
    if f.top.is_some() {
        return None;
    }
    let report = f.report;
    let fr = report.shaft_hz;
    let (i, peaks) = (0..report.bands.len())
        .map(|i| (i, unexplained(report, i, &[], f.peak_threshold)))
        .filter(|(_, v)| !v.is_empty())
        .max_by(|a, b| a.1[0].evidence.total_cmp(&b.1[0].evidence))?;
    Some(Decision {
        chosen: i,
        verdict: Verdict {
            class: FaultClass::Unclassified,
            strength: None,
            score: 0.0,
            reason: Reason::UnexplainedLines {
                peaks: peaks.iter().take(3).copied().collect(),
                shaft_hz: fr,
            },
            evidence: peaks.iter().map(|p| p.describe(fr)).collect(),
        },
    })
}

/// No impacts in the envelope, but a line at FTF in the raw spectrum: a broken or
/// worn cage shakes the machine once per cage revolution without the impact series of
/// a race or ball defect, so it shows at FTF itself rather than as a modulation.
pub fn cage_in_raw_spectrum(f: &Facts<'_>) -> Option<Decision> {
    let report = f.report;
    if f.top.is_some() || report.raw_ftf_evidence < report.line_threshold {
        return None;
    }
    Some(Decision {
        chosen: 0,
        verdict: Verdict {
            class: FaultClass::Cage,
            strength: Some(Strength::Weak),
            score: report.raw_ftf_evidence - report.line_threshold,
            reason: Reason::CageInRawSpectrum {
                ftf_hz: report.frequencies.ftf_hz,
                evidence: report.raw_ftf_evidence,
            },
            evidence: vec![
                "the cage shakes the machine once per revolution of the cage, without the impact series of a race or ball defect".into(),
            ],
        },
    })
}

/// No line is significant, but the block is impulsive (kurtosis above
/// [`IMPULSIVE_KURTOSIS`]): impacts without a periodic series are abnormal — a rub, a
/// loose part, an early defect whose series is not yet above the floor — but name no
/// family.
pub fn impulsive_without_lines(f: &Facts<'_>) -> Option<Decision> {
    let report = f.report;
    let stats = report.stats;
    if f.top.is_some() || stats.kurtosis <= IMPULSIVE_KURTOSIS {
        return None;
    }
    let sk = report
        .kurtogram
        .as_ref()
        .and_then(|k| k.best())
        .map_or(0.0, |c| c.band.kurtosis);
    Some(Decision {
        chosen: 0,
        verdict: Verdict {
            class: FaultClass::Unclassified,
            strength: None,
            score: 0.0,
            reason: Reason::ImpulsiveWithoutLines {
                kurtosis: stats.kurtosis,
                crest: stats.crest,
            },
            evidence: vec![
                format!(
                    "kurtosis {:.1} (3 for a healthy, Gaussian-like signal)",
                    stats.kurtosis
                ),
                format!("largest spectral kurtosis {sk:.2}"),
            ],
        },
    })
}

/// No class scored and nothing above was abnormal: normal.
pub fn no_significant_line(f: &Facts<'_>) -> Option<Decision> {
    f.top.is_none().then(|| normal(f))
}

/// The normal verdict.
fn normal(f: &Facts<'_>) -> Decision {
    let report = f.report;
    let stats = report.stats;
    Decision {
        chosen: 0,
        verdict: Verdict {
            class: FaultClass::Normal,
            strength: None,
            score: 0.0,
            reason: Reason::NoSignificantLine,
            evidence: vec![format!(
                "kurtosis {:.1}, crest {:.1}; no line above evidence {:.1}",
                stats.kurtosis, stats.crest, report.line_threshold
            )],
        },
    }
}

/// A class scored, but an envelope line stronger than its best line matches no defect
/// frequency (in any band examined): the strongest modulation of the envelope comes from
/// another source, and the class's lines may be its by-products. A line that no family
/// explains is evidence of another source wherever it shows, not only in the band that
/// carries the class, which is one of several and changes with the sample rate and the
/// kurtogram's tree.
pub fn stronger_unexplained_line(f: &Facts<'_>) -> Option<Decision> {
    let (band_index, top) = f.top?;
    let report = f.report;
    let b = &report.bands[band_index];
    let fr = report.frequencies.shaft_hz;
    let comb = winner_comb(report, band_index, top.class);
    let mut strays: Vec<SesPeak> = Vec::new();
    for (i, other) in report.bands.iter().enumerate() {
        if i == band_index {
            strays.extend(unexplained(report, i, &comb, f.peak_threshold));
        } else {
            let mut c = comb_of(
                top.class,
                &other.lines,
                report.frequencies.shaft_hz,
                report.frequencies.ftf_hz,
            );
            c.extend_from_slice(&comb);
            strays.extend(unexplained(report, i, &c, f.peak_threshold));
        }
    }
    strays.sort_by(|a, b| b.evidence.total_cmp(&a.evidence));
    let best_line = b
        .lines
        .iter()
        .filter(|l| l.class == top.class && l.testable && l.carrier_found)
        .map(|l| l.evidence)
        .fold(0.0, f64::max);
    let p = strays.first().filter(|p| p.evidence > best_line)?;
    Some(Decision {
        chosen: band_index,
        verdict: Verdict {
            class: FaultClass::Unclassified,
            strength: None,
            score: top.score,
            reason: Reason::StrongerUnexplainedLine {
                class: top.class,
                score: top.score,
                hz: p.hz,
                shaft_hz: fr,
            },
            evidence: top
                .carried_by
                .iter()
                .cloned()
                .chain(strays.iter().map(|p| p.describe(fr)))
                .collect(),
        },
    })
}

/// Two classes scored in the winner's band, the runner-up above [`RUNNER_UP_FRACTION`]
/// of the winner on the lines the winner's fault does not explain (its carriers with
/// their modulation sidebands): two families of comparable strength are not one defect.
pub fn two_families(f: &Facts<'_>) -> Option<Decision> {
    let (band_index, top) = f.top?;
    let report = f.report;
    let b = &report.bands[band_index];
    let df = b.ses.df_hz;
    let comb = winner_comb(report, band_index, top.class);
    let explained = |l: &LineCheck| {
        on_shaft_harmonic(l, &b.lines, report.line_threshold, df)
            || comb
                .iter()
                .any(|&hz| (l.found_hz - hz).abs() <= near(df, hz))
    };
    let runner = FaultClass::DEFECTS
        .iter()
        .filter(|&&c| c != top.class)
        .map(|&c| score_class(c, &b.lines, report.line_threshold, &explained))
        .max_by(|a, b| a.score.total_cmp(&b.score))
        .filter(|r| r.score > RUNNER_UP_FRACTION * top.score)?;
    Some(Decision {
        chosen: band_index,
        verdict: Verdict {
            class: FaultClass::Unclassified,
            strength: None,
            score: top.score,
            reason: Reason::TwoFamilies {
                first: top.class,
                first_score: top.score,
                second: runner.class,
                second_score: runner.score,
            },
            evidence: top
                .carried_by
                .iter()
                .chain(runner.carried_by.iter())
                .cloned()
                .collect(),
        },
    })
}

/// Ball lines without the impact series of a ball: a ball defect strikes both races
/// once per spin revolution each, a series at 2xBSF (its fundamental, two of its
/// carriers, or a carrier with the cage's FTF sideband); or, carried through the load
/// zone by the cage, it is gated once per cage revolution, a pulse-shaped modulation
/// with more than one FTF harmonic (a gate open for a third of the revolution puts
/// 2xFTF at half the fundamental). One FTF line alone is a sinusoidal wobble at the
/// cage rate, a line at BSF alone falls at low orders on other families' shaft
/// sidebands (for the 6205, BSF at 2.357x beside BPFI − 3x at 2.415x): neither is
/// that series.
pub fn ball_without_impact_series(f: &Facts<'_>) -> Option<Decision> {
    let (band_index, top) = f.top?;
    if top.class != FaultClass::Ball {
        return None;
    }
    let report = f.report;
    let series = ball_series(report, band_index);
    if series.spin || series.cage_harmonics >= 2 {
        return None;
    }
    let b = &report.bands[band_index];
    let significant = |l: &&LineCheck| significant_ball_line(report, l);
    let only_cage = b
        .lines
        .iter()
        .filter(significant)
        .all(|l| family_of(l) == Some(Family::Ftf));
    let spin_line = b
        .lines
        .iter()
        .filter(significant)
        .find(|l| family_of(l) == Some(Family::Bsf));
    let reason = match spin_line {
        _ if only_cage => Reason::LoneCageLine {
            line: top.carried_by.first().cloned().unwrap_or_default(),
        },
        Some(l) => Reason::LoneSpinLine {
            hz: l.found_hz,
            evidence: l.evidence,
        },
        None => Reason::BallLinesWithoutSeries {
            lines: top.carried_by.clone(),
        },
    };
    Some(Decision {
        chosen: band_index,
        verdict: Verdict {
            class: FaultClass::Unclassified,
            strength: None,
            score: top.score,
            reason,
            evidence: class_evidence(report, band_index, top),
        },
    })
}

/// The winning class, its strength by [`STRONG_SCORE`] and [`CLEAR_SCORE`], carried by
/// its lines and the band. A ball verdict carried by the FTF family alone (no 2xBSF
/// series) says so: the impacts are modulated once per cage revolution, as a ball
/// defect carried through the load zone makes them, and a striking cage would look
/// alike.
pub fn defect(f: &Facts<'_>) -> Option<Decision> {
    let (band_index, top) = f.top?;
    let report = f.report;
    let strength = strength_of(top.score);
    let mut evidence = class_evidence(report, band_index, top);
    if top.class == FaultClass::Ball && !ball_series(report, band_index).spin {
        evidence.push(
            "FTF family without a 2xBSF series: the impacts are modulated once per cage revolution, as a ball defect carried through the load zone makes them (a cage defect that strikes would look alike)"
                .into(),
        );
    }
    Some(Decision {
        chosen: band_index,
        verdict: Verdict {
            class: top.class,
            strength: Some(strength),
            score: top.score,
            reason: Reason::Defect {
                line: top.carried_by.first().cloned().unwrap_or_default(),
            },
            evidence,
        },
    })
}

/// The lines that carry `top`, and the band they stand in.
fn class_evidence(report: &Report, band_index: usize, top: &ClassEvidence) -> Vec<String> {
    let b = &report.bands[band_index];
    let band = b.ses.band;
    let mut evidence = top.carried_by.clone();
    evidence.push(format!(
        "band {:.0}-{:.0} Hz ({}), SK {:.2}",
        band.lo_hz, band.hi_hz, b.role, band.kurtosis
    ));
    evidence
}

/// The frequencies the winner's fault explains in band `band_index`: its carriers with
/// their modulation sidebands.
fn winner_comb(report: &Report, band_index: usize, class: FaultClass) -> Vec<f64> {
    let f = &report.frequencies;
    comb_of(class, &report.bands[band_index].lines, f.shaft_hz, f.ftf_hz)
}

/// What a ball's impact series shows in a band.
struct BallSeries {
    /// The spin series: 2xBSF's fundamental, two of its carriers, or one of its
    /// sidebands.
    spin: bool,
    /// Significant FTF harmonics.
    cage_harmonics: usize,
}

fn significant_ball_line(report: &Report, l: &LineCheck) -> bool {
    l.class == FaultClass::Ball
        && l.testable
        && l.carrier_found
        && l.evidence >= report.line_threshold
}

fn family_of(l: &LineCheck) -> Option<Family> {
    match l.kind {
        LineKind::Harmonic { family, .. } | LineKind::Sideband { family, .. } => Some(family),
        LineKind::Shaft { .. } => None,
    }
}

fn ball_series(report: &Report, band_index: usize) -> BallSeries {
    let (mut spin_carriers, mut spin_fundamental, mut spin_sideband) = (0, false, false);
    let mut cage_harmonics = 0;
    for l in report.bands[band_index]
        .lines
        .iter()
        .filter(|l| significant_ball_line(report, l))
    {
        match l.kind {
            LineKind::Harmonic {
                family: Family::TwoBsf,
                h,
            } => {
                spin_carriers += 1;
                spin_fundamental |= h == 1;
            }
            LineKind::Sideband {
                family: Family::TwoBsf,
                ..
            } => spin_sideband = true,
            LineKind::Harmonic {
                family: Family::Ftf,
                ..
            } => cage_harmonics += 1,
            _ => {}
        }
    }
    BallSeries {
        spin: spin_fundamental || spin_carriers >= 2 || spin_sideband,
        cage_harmonics,
    }
}

/// The significant SES peaks of band `bi` that nothing accounts for: not a shaft
/// harmonic, not a significant line of any class, not in `comb`.
fn unexplained(report: &Report, bi: usize, comb: &[f64], peak_threshold: f64) -> Vec<SesPeak> {
    let b = &report.bands[bi];
    let df = b.ses.df_hz;
    let fr = report.shaft_hz;
    b.top_peaks
        .iter()
        .filter(|p| p.evidence >= peak_threshold)
        .filter(|p| {
            let k = (p.hz / fr).round().max(1.0);
            let on_shaft = (p.hz - k * fr).abs() <= near(df, p.hz);
            let on_line = b.lines.iter().any(|l| {
                l.testable
                    && l.carrier_found
                    && l.evidence >= report.line_threshold
                    && (l.found_hz - p.hz).abs() <= near(df, p.hz)
            });
            let on_comb = comb.iter().any(|&hz| (hz - p.hz).abs() <= near(df, p.hz));
            !(on_shaft || on_line || on_comb)
        })
        .copied()
        .collect()
}
