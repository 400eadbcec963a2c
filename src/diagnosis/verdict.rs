//! The verdict: which fault class the evidence supports, how strongly, and which lines
//! carry it — or an honest "unclassified" when the signal is abnormal but no defect
//! family explains it.

use super::analyzer::SesPeak;
use super::lines::{LineCheck, LineKind};
use crate::bearing::Family;
use crate::dsp::stats::NoSignal;

/// Fault classes, plus the two outcomes that are not a bearing class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultClass {
    /// No evidence of a bearing defect and nothing abnormal.
    #[default]
    Normal,
    /// Outer-race defect (BPFO family).
    OuterRace,
    /// Inner-race defect (BPFI family with 1x sidebands).
    InnerRace,
    /// Rolling-element defect (2xBSF / BSF family with FTF sidebands).
    Ball,
    /// Cage defect (FTF family).
    Cage,
    /// Abnormal (impulsive, or lines of several classes) but no defect family is
    /// supported well enough to name.
    Unclassified,
    /// The block carries no signal (flat, stopped machine, dead sensor).
    NoSignal,
}

impl FaultClass {
    /// The bearing classes that lines can support.
    pub const DEFECTS: [FaultClass; 4] = [
        FaultClass::OuterRace,
        FaultClass::InnerRace,
        FaultClass::Ball,
        FaultClass::Cage,
    ];

    /// A name for people.
    pub fn label(self) -> &'static str {
        match self {
            FaultClass::Normal => "normal",
            FaultClass::OuterRace => "outer race",
            FaultClass::InnerRace => "inner race",
            FaultClass::Ball => "ball",
            FaultClass::Cage => "cage",
            FaultClass::Unclassified => "abnormal, no defect family",
            FaultClass::NoSignal => "no signal",
        }
    }

    /// A stable identifier for programs and metrics.
    pub fn id(self) -> &'static str {
        match self {
            FaultClass::Normal => "normal",
            FaultClass::OuterRace => "outer_race",
            FaultClass::InnerRace => "inner_race",
            FaultClass::Ball => "ball",
            FaultClass::Cage => "cage",
            FaultClass::Unclassified => "unclassified",
            FaultClass::NoSignal => "no_signal",
        }
    }
}

impl std::fmt::Display for FaultClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// The evidence for one class in one envelope spectrum.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ClassEvidence {
    /// The class.
    pub class: FaultClass,
    /// Combined evidence of its unique lines (−log10 probability, corrected for the
    /// lines and bands tried); 0 when none is significant.
    pub score: f64,
    /// Unique lines of the class that are significant on their own.
    pub significant_lines: usize,
    /// Labels of the lines that carry the score, strongest first.
    pub carried_by: Vec<String>,
}

/// Strength of a verdict, ordered from weak to strong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Strength {
    /// Evidence just above the threshold.
    Weak,
    /// Clear evidence.
    Clear,
    /// Overwhelming evidence.
    Strong,
}

impl Strength {
    /// Every strength, weakest first.
    pub const ALL: [Strength; 3] = [Strength::Weak, Strength::Clear, Strength::Strong];

    /// The name in configurations and JSON: `weak`, `clear`, `strong`.
    pub fn name(self) -> &'static str {
        match self {
            Strength::Weak => "weak",
            Strength::Clear => "clear",
            Strength::Strong => "strong",
        }
    }

    /// The strength of that name.
    pub fn from_name(name: &str) -> Option<Strength> {
        Strength::ALL.into_iter().find(|s| s.name() == name)
    }

    /// 1 (weak) to 3 (strong), as the alarm observations carry it.
    pub fn rank(self) -> u8 {
        self as u8 + 1
    }
}

/// The conclusion for a block.
#[derive(Debug, Clone)]
pub struct Verdict {
    /// The class.
    pub class: FaultClass,
    /// How strongly the evidence supports it (absent for normal and no signal).
    pub strength: Option<Strength>,
    /// The winning score (evidence units), 0 when none.
    pub score: f64,
    /// Which rule decided, with the figures it decided on; [`Verdict::summary`] renders
    /// it for a person.
    pub reason: Reason,
    /// The lines and facts that carry the verdict.
    pub evidence: Vec<String>,
}

impl Verdict {
    /// One sentence for a person: the class, and why.
    pub fn summary(&self) -> String {
        match &self.reason {
            Reason::NoSignal { cause } => format!("no signal: {cause}"),
            Reason::BlockTooShort => "no signal: block too short".into(),
            Reason::UnexplainedLines { peaks, shaft_hz } => format!(
                "abnormal, no defect family: envelope lines at {} match no defect frequency of the bearing nor the shaft speed (check the bearing, the speed, or another source)",
                describe_peaks(peaks, *shaft_hz)
            ),
            Reason::CageInRawSpectrum { ftf_hz, evidence } => format!(
                "cage defect (Weak): a line at FTF {ftf_hz:.2} Hz in the raw spectrum (evidence {evidence:.1}) and no impacts in the envelope"
            ),
            Reason::ImpulsiveWithoutLines { kurtosis, crest } => format!(
                "abnormal, no defect family: impulsive signal (kurtosis {kurtosis:.1}, crest {crest:.1}) but no defect line is significant"
            ),
            Reason::NoSignificantLine => "normal: no defect line is significant".into(),
            Reason::StrongerUnexplainedLine {
                class,
                score,
                hz,
                shaft_hz,
            } => format!(
                "abnormal, no defect family: {class} lines are present (score {score:.1}), but a stronger envelope line at {hz:.1} Hz ({:.2}x shaft) matches no defect frequency",
                hz / shaft_hz
            ),
            Reason::TwoFamilies {
                first,
                first_score,
                second,
                second_score,
            } => format!(
                "abnormal, no defect family: lines of both {first} (score {first_score:.1}) and {second} (score {second_score:.1})"
            ),
            Reason::LoneCageLine { line } => format!(
                "abnormal, no defect family: one line at the cage frequency ({line}) and no impact series; a ball carried through the load zone would show FTF harmonics or 2xBSF"
            ),
            Reason::LoneSpinLine { hz, evidence } => format!(
                "abnormal, no defect family: a line at the ball spin frequency (BSF at {hz:.2} Hz, evidence {evidence:.1}) and no 2xBSF series or cage modulation; impacts once per spin revolution would show its harmonic 2xBSF"
            ),
            Reason::BallLinesWithoutSeries { lines } => format!(
                "abnormal, no defect family: ball lines ({}) without a 2xBSF series or cage modulation; a ball defect's impacts show 2xBSF or two of its harmonics",
                lines.join("; ")
            ),
            Reason::Defect { line } => {
                let strength = self.strength.map_or_else(String::new, |s| format!("{s:?}"));
                format!(
                    "{} defect ({strength}, score {:.1}): {line}",
                    self.class, self.score
                )
            }
        }
    }
}

/// The JSON of a verdict carries the typed reason and its sentence.
impl serde::Serialize for Verdict {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut v = s.serialize_struct("Verdict", 6)?;
        v.serialize_field("class", &self.class)?;
        v.serialize_field("strength", &self.strength)?;
        v.serialize_field("score", &self.score)?;
        v.serialize_field("summary", &self.summary())?;
        v.serialize_field("reason", &self.reason)?;
        v.serialize_field("evidence", &self.evidence)?;
        v.end()
    }
}

/// Why a verdict is what it is: one variant per rule of the verdict (see
/// `diagnosis::rules`), with the figures the rule read.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "code", rename_all = "snake_case")]
pub enum Reason {
    /// The block carries no signal.
    NoSignal {
        /// What is wrong with it.
        cause: NoSignal,
    },
    /// The block is too short to whiten.
    BlockTooShort,
    /// No class scored, but significant envelope lines stand that neither the bearing
    /// nor the shaft explains.
    UnexplainedLines {
        /// The strongest of them (at most three).
        peaks: Vec<SesPeak>,
        /// Shaft speed, Hz.
        shaft_hz: f64,
    },
    /// No class scored in the envelope, but FTF stands in the raw spectrum.
    CageInRawSpectrum {
        /// FTF, Hz.
        ftf_hz: f64,
        /// Evidence of the raw FTF line.
        evidence: f64,
    },
    /// No line is significant, but the signal is impulsive.
    ImpulsiveWithoutLines {
        /// Kurtosis of the block.
        kurtosis: f64,
        /// Crest factor of the block.
        crest: f64,
    },
    /// No line is significant and nothing is abnormal.
    NoSignificantLine,
    /// A class scored, but a stronger envelope line matches no defect frequency.
    StrongerUnexplainedLine {
        /// The class whose lines are present.
        class: FaultClass,
        /// Its score.
        score: f64,
        /// Frequency of the unexplained line, Hz.
        hz: f64,
        /// Shaft speed, Hz.
        shaft_hz: f64,
    },
    /// Two classes scored, the second too close to the first to name one.
    TwoFamilies {
        /// The winning class.
        first: FaultClass,
        /// Its score.
        first_score: f64,
        /// The runner-up.
        second: FaultClass,
        /// Its score, counting only lines the winner does not explain.
        second_score: f64,
    },
    /// Ball lines, but only one line at the cage frequency and no impact series.
    LoneCageLine {
        /// The line, as labelled in the evidence.
        line: String,
    },
    /// Ball lines, but only a line at BSF and no 2xBSF series or cage modulation.
    LoneSpinLine {
        /// Frequency of the BSF line, Hz.
        hz: f64,
        /// Its evidence.
        evidence: f64,
    },
    /// Ball lines without a 2xBSF series or cage modulation.
    BallLinesWithoutSeries {
        /// The lines, as labelled in the evidence.
        lines: Vec<String>,
    },
    /// A defect class stands on its lines.
    Defect {
        /// Its strongest line, as labelled in the evidence.
        line: String,
    },
}

/// The first three peaks, for a sentence.
fn describe_peaks(peaks: &[SesPeak], fr: f64) -> String {
    peaks
        .iter()
        .take(3)
        .map(|p| {
            format!(
                "{:.1} Hz ({:.2}x shaft, {:+.1} dB)",
                p.hz,
                p.hz / fr,
                p.snr_db
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Scores one class: the sum, over its significant lines that `explained` does not
/// attribute to something else, of the evidence above `line_threshold` (the evidence a
/// single line needs, already corrected for the number of lines tested). Sidebands count
/// only beside a carrier that was found, and a class scores only when it shows a family:
/// a fundamental (the first harmonic of one of its families) or its two modulation
/// sidebands, or two carriers.
pub fn score_class(
    class: FaultClass,
    lines: &[LineCheck],
    line_threshold: f64,
    explained: &dyn Fn(&LineCheck) -> bool,
) -> ClassEvidence {
    let mut own: Vec<&LineCheck> = lines
        .iter()
        .filter(|l| {
            l.class == class
                && l.testable
                && l.carrier_found
                && l.evidence >= line_threshold
                && !explained(l)
        })
        .collect();
    own.sort_by(|a, b| b.evidence.total_cmp(&a.evidence));
    let carriers = own
        .iter()
        .filter(|l| matches!(l.kind, LineKind::Harmonic { .. }))
        .count();
    let fundamental = own
        .iter()
        .any(|l| matches!(l.kind, LineKind::Harmonic { h: 1, .. }));
    // The fundamental modulated on both sides: both its sidebands significant beside a
    // fundamental that was found and can carry them. Under noise alone the three lines at
    // their predicted places are independent, so the triplet shows the family even when
    // the carrier itself stays under the threshold, which a strong modulation makes
    // common (an inner race defect wholly in and out of the load zone puts about as much
    // into BPFI ± 1x as into BPFI). Only the fundamental: a higher harmonic's window can
    // catch one tooth of another source's comb of shaft-spaced lines (another bearing's
    // BPFI ± k·1x), and then both sidebands, found beside it, are teeth too.
    let fundamental_sideband = |f: Family, s: i32| {
        own.iter().any(|l| {
            matches!(l.kind, LineKind::Sideband { family, h: 1, side, .. }
                if family == f && side == s)
        })
    };
    let modulated = own.iter().any(|l| match l.kind {
        LineKind::Sideband { family, h: 1, .. } => {
            fundamental_sideband(family, -1) && fundamental_sideband(family, 1)
        }
        _ => false,
    });
    if !(fundamental || carriers >= 2 || modulated) {
        own.clear();
    }
    // + 0.0: a float sum of nothing is −0.0, which would print as "-0.0".
    let score = own.iter().map(|l| l.evidence - line_threshold).sum::<f64>() + 0.0;
    ClassEvidence {
        class,
        score,
        significant_lines: own.len(),
        carried_by: own
            .iter()
            .take(6)
            .map(|l| {
                format!(
                    "{} at {:.2} Hz ({:+.1} dB, evidence {:.1})",
                    l.label, l.found_hz, l.snr_db, l.evidence
                )
            })
            .collect(),
    }
}

/// The frequencies a class's fault explains in an envelope spectrum: its carriers where
/// they were found (or expected), each with modulation sidebands at ±1…±4 times the shaft
/// speed (an impulsive modulation, such as looseness adds, makes many) and ±1, ±2 times
/// FTF, and its sidebands where they were found beside a carrier that carries them.
pub fn comb_of(class: FaultClass, lines: &[LineCheck], shaft_hz: f64, ftf_hz: f64) -> Vec<f64> {
    let mut out = Vec::new();
    for l in lines
        .iter()
        .filter(|l| l.class == class && l.testable && l.carrier_found)
    {
        out.push(l.found_hz);
        if let LineKind::Harmonic { .. } = l.kind {
            for k in 1..=4 {
                let k = f64::from(k);
                out.push(l.found_hz + k * shaft_hz);
                out.push((l.found_hz - k * shaft_hz).abs());
                if k <= 2.0 {
                    out.push(l.found_hz + k * ftf_hz);
                    out.push((l.found_hz - k * ftf_hz).abs());
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(kind: LineKind, evidence: f64) -> LineCheck {
        LineCheck {
            kind,
            label: kind.shared_label(),
            class: FaultClass::InnerRace,
            expected_hz: 100.0,
            tolerance_hz: 2.0,
            found_hz: 100.0,
            snr_db: 10.0,
            evidence,
            unique: true,
            testable: true,
            carrier_found: true,
        }
    }

    fn bpfi(h: u32, evidence: f64) -> LineCheck {
        check(
            LineKind::Harmonic {
                family: Family::Bpfi,
                h,
            },
            evidence,
        )
    }

    fn sideband(h: u32, side: i32, evidence: f64) -> LineCheck {
        check(
            LineKind::Sideband {
                family: Family::Bpfi,
                h,
                side,
                modulation: None,
            },
            evidence,
        )
    }

    #[test]
    fn a_weak_fundamental_with_both_sidebands_is_a_family_but_one_sideband_or_a_harmonic_is_not() {
        let none = |_: &LineCheck| false;
        let score =
            |lines: &[LineCheck]| score_class(FaultClass::InnerRace, lines, 5.0, &none).score;
        // BPFI under the threshold, BPFI ± 1x over it: the triplet is the family.
        let triplet = [bpfi(1, 3.3), sideband(1, -1, 6.8), sideband(1, 1, 9.4)];
        assert!((score(&triplet) - (1.8 + 4.4)).abs() < 1e-9);
        // One sideband beside a weak carrier proves nothing.
        assert_eq!(score(&triplet[..2]), 0.0);
        // Nor do a harmonic's sidebands beside one significant carrier: they may be teeth
        // of another source's shaft-spaced comb.
        let second = [bpfi(2, 22.5), sideband(2, -1, 17.8), sideband(2, 1, 115.8)];
        assert_eq!(score(&second), 0.0);
        // Sidebands whose carrier cannot carry them do not count.
        let mut orphan = triplet.clone();
        orphan[2].carrier_found = false;
        assert_eq!(score(&orphan), 0.0);
        // A significant fundamental alone still is a family.
        assert!(score(&[bpfi(1, 8.0)]) > 0.0);
    }
}
