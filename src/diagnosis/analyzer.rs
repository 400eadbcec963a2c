//! The analysis of one block, end to end: statistics, whitening, kurtogram, envelope
//! spectra of the candidate bands, line checks, class evidence and the verdict. An
//! [`Analyzer`] keeps its FFT plans and buffers, so one per thread analyses window after
//! window without planning again.

use super::evidence::{FloorEstimate, evidence_over_floor, mean_from_median};
use super::lines::{LineCheck, LineKind, SearchSettings, check_lines};
use super::speed::estimate_shaft_hz;
use super::verdict::{ClassEvidence, FaultClass, Reason, Verdict, score_class};
use crate::bearing::{BearingGeometry, DefectFrequencies};
use crate::dsp::envelope::{SesScratch, ses, whiten_in_place, whiten_reusing};
use crate::dsp::kurtogram::{Kurtogram, kurtogram_with, levels};
use crate::dsp::peaks::{local_maxima, median, median_in_place};
use crate::dsp::{Band, EnvelopeSpectrum, FftEngine, TimeStats};

/// How blocks are analysed.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Relative slip tolerance of defect lines (default 0.02).
    pub slip: f64,
    /// Harmonics tested per family (default 3).
    pub harmonics: u32,
    /// Deepest kurtogram level (default 6; bands narrower than the widest defect family
    /// with its sidebands are never used, whatever this says).
    pub kurtogram_max_level: u32,
    /// Samples of the block (from its middle) that the kurtogram reads (default 65536).
    pub kurtogram_samples: usize,
    /// A fixed demodulation band, Hz, for every window instead of the kurtogram's choice
    /// (the command line's `--band`); a window's own band ([`Window::band`]) comes first.
    pub fixed_band_hz: Option<(f64, f64)>,
    /// Family-wise false-alarm probability for calling a line significant, before the
    /// correction for the number of lines and bands tried (default 0.001: a monitor that
    /// cries wolf once in a thousand healthy windows).
    pub false_alarm: f64,
    /// Velocity band of ISO 20816, Hz.
    pub velocity_band_hz: (f64, f64),
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            slip: 0.02,
            harmonics: 3,
            kurtogram_max_level: 6,
            kurtogram_samples: 65_536,
            fixed_band_hz: None,
            false_alarm: 0.001,
            velocity_band_hz: (10.0, 1000.0),
        }
    }
}

/// The envelope analysis of one candidate band.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BandResult {
    /// Why this band was tried: `full band`, `kurtogram best`, `kurtogram best elsewhere`,
    /// `fixed`.
    pub role: &'static str,
    /// Its squared envelope spectrum.
    #[serde(skip)]
    pub ses: EnvelopeSpectrum,
    /// Every line tested in it.
    pub lines: Vec<LineCheck>,
    /// The strongest peaks of its SES up to the widest family, whatever explains them.
    pub top_peaks: Vec<SesPeak>,
    /// The evidence per defect class.
    pub classes: Vec<ClassEvidence>,
}

/// Everything the analysis of one block found.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    /// Sample rate, Hz.
    pub fs_hz: f64,
    /// Shaft speed, Hz.
    pub shaft_hz: f64,
    /// How the speed was estimated, when it was (empty for a known speed).
    #[serde(skip_serializing_if = "String::is_empty")]
    pub speed_note: String,
    /// The speed was to be estimated, no shaft comb stood out, and the nominal speed was
    /// used (said in `speed_note`).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub nominal_speed_used: bool,
    /// The bearing's defect frequencies at that speed.
    pub frequencies: DefectFrequencies,
    /// Time statistics of the block (in its unit).
    pub stats: TimeStats,
    /// Velocity RMS over the ISO band, in the block's unit times seconds (m/s for a block
    /// in m/s²).
    pub velocity_rms_unit_s: f64,
    /// The kurtogram (absent when a fixed band was used or the block had no signal).
    pub kurtogram: Option<Kurtogram>,
    /// The candidate bands, each with its lines and class evidence.
    pub bands: Vec<BandResult>,
    /// Index into `bands` of the band that carries the verdict.
    pub chosen: Option<usize>,
    /// Evidence a single line needed to count (−log10 p, after correction).
    pub line_threshold: f64,
    /// Evidence of a line at FTF in the raw (not envelope) spectrum: a cage defect
    /// shakes the machine at FTF itself, a ball defect only modulates the impacts at FTF.
    pub raw_ftf_evidence: f64,
    /// The conclusion.
    pub verdict: Verdict,
    /// The separated view, when the analyzer forms it ([`Analyzer::with_separated_view`]);
    /// it does not enter the verdict.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub separated: Option<SeparatedView>,
}

/// The block's random part (its discrete lines removed, [`crate::dsp::drs`]) analysed as
/// the block is: the kurtogram of the residual itself (Smith & Randall's method 3, MSSP
/// 2015), the envelope spectra of its candidate bands, the same line checks, class
/// evidence and rules. Shown beside the report; the verdict does not read it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SeparatedView {
    /// What the separation removed.
    pub separation: crate::dsp::drs::Separation,
    /// The residual's kurtogram's best band from the lowest demodulation band up.
    pub kurtogram_best: Option<Band>,
    /// Evidence a single line needed to count here: corrected for every line tried in
    /// both views, so a line seen only here passes a stricter test than one seen there.
    pub line_threshold: f64,
    /// The candidate bands of the residual (roles prefixed `separated`).
    pub bands: Vec<BandResult>,
    /// The demodulation band of each entry of `bands`, with its spectral kurtosis (a
    /// band result's own SES is not serialised).
    pub bands_hz: Vec<Band>,
    /// Index into `bands` of the band that carries `verdict`.
    pub chosen: Option<usize>,
    /// What the rules conclude from these bands alone.
    pub verdict: Verdict,
}

impl Report {
    /// The band that carries the verdict.
    pub fn chosen_band(&self) -> Option<&BandResult> {
        self.chosen.and_then(|i| self.bands.get(i))
    }

    /// The evidence for `class` in the chosen band.
    pub fn class_evidence(&self, class: FaultClass) -> Option<&ClassEvidence> {
        self.chosen_band()
            .and_then(|b| b.classes.iter().find(|c| c.class == class))
    }
}

/// Analyses blocks; keeps plans and buffers between calls.
#[derive(Debug, Default)]
pub struct Analyzer {
    fft: FftEngine,
    ses_scratch: SesScratch,
    median_scratch: Vec<f32>,
    /// The transforms' input, and the vectors of earlier whitened blocks, reused.
    white_buf: Vec<f32>,
    spare_white: Option<crate::dsp::Whitened>,
    spare_sub_white: Option<crate::dsp::Whitened>,
    spare_residual: Option<crate::dsp::Whitened>,
    /// Whether the separated view is formed (off by default: it nearly doubles the
    /// transforms of a window).
    separated_view: bool,
    /// The settings in force.
    pub settings: Settings,
}

impl Analyzer {
    /// An analyzer with `settings`.
    pub fn new(settings: Settings) -> Self {
        Analyzer {
            settings,
            ..Default::default()
        }
    }

    /// With the separated view ([`Report::separated`]) formed for every block.
    pub fn with_separated_view(mut self) -> Self {
        self.separated_view = true;
        self
    }

    /// FFTs performed so far.
    pub fn transforms(&self) -> u64 {
        self.fft.transforms()
    }

    /// The FFT engine, e.g. to log the transforms of one analysis.
    pub fn fft_mut(&mut self) -> &mut FftEngine {
        &mut self.fft
    }

    /// The narrowest band that can show every family with its sidebands: three
    /// harmonics of BPFI with the upper 1x sideband, and so on, plus 10 % margin.
    pub fn min_band_hz(&self, f: &DefectFrequencies) -> f64 {
        let h = f64::from(self.settings.harmonics);
        let need = [
            h * f.bpfi_hz + f.shaft_hz,
            (h + 1.0) * f.bpfo_hz,
            h * 2.0 * f.bsf_hz + f.ftf_hz,
        ];
        1.1 * need.iter().cloned().fold(0.0, f64::max) / 0.9
    }

    /// Analyses one window: its statistics, whitening, the kurtogram (or the one the
    /// window reuses), the envelope spectra of the candidate bands, the line checks, the
    /// class evidence and the verdict.
    ///
    /// A window whose samples were handed over ([`Window::consuming`]) lends its buffer
    /// to the transform and is left holding scratch, which saves copying the block (a
    /// quarter of a megabyte a window in the daemon); a window longer than
    /// `kurtogram_samples` is read again by the kurtogram, so it is copied and left as it
    /// was. The report is the same either way.
    pub fn analyze(&mut self, window: Window<'_>) -> Report {
        let Window {
            samples,
            fs_hz,
            speed,
            bearing,
            reuse,
            fixed_band_hz,
        } = window;
        let block = match samples {
            Block::Consumed(x) if x.len() > self.settings.kurtogram_samples => Block::Shared(x),
            b => b,
        };
        let band = fixed_band_hz.or(self.settings.fixed_band_hz);
        self.analyze_block(block, fs_hz, speed, bearing, reuse, band)
    }

    fn analyze_block(
        &mut self,
        mut block: Block<'_>,
        fs_hz: f64,
        speed: Speed,
        bearing: &BearingGeometry,
        reuse: Option<&Kurtogram>,
        fixed_band_hz: Option<(f64, f64)>,
    ) -> Report {
        let nominal = match speed {
            Speed::Known(v) => v,
            Speed::Estimate { nominal_hz, .. } => nominal_hz,
        };
        let stats = TimeStats::of(block.samples());
        let block_len = block.samples().len();
        let mut report = Report {
            fs_hz,
            shaft_hz: nominal,
            speed_note: String::new(),
            nominal_speed_used: false,
            frequencies: bearing.orders().at(nominal),
            stats,
            velocity_rms_unit_s: 0.0,
            kurtogram: None,
            bands: Vec::new(),
            chosen: None,
            line_threshold: 0.0,
            raw_ftf_evidence: 0.0,
            verdict: Verdict {
                class: FaultClass::NoSignal,
                strength: None,
                score: 0.0,
                reason: Reason::BlockTooShort,
                evidence: Vec::new(),
            },
            separated: None,
        };
        if let Some(cause) = stats.no_signal_reason() {
            report.verdict.reason = Reason::NoSignal { cause };
            report.verdict.evidence.push(cause.to_string());
            return report;
        }
        let spare = self.spare_white.take();
        let white = match &mut block {
            Block::Shared(x) => whiten_reusing(&mut self.fft, fs_hz, x, &mut self.white_buf, spare),
            Block::Consumed(x) => whiten_in_place(&mut self.fft, fs_hz, x, spare),
        };
        let Some(white) = white else {
            report.verdict.reason = Reason::BlockTooShort;
            return report;
        };
        if let Speed::Estimate {
            nominal_hz,
            tolerance,
        } = speed
        {
            match estimate_shaft_hz(
                &white.raw_power,
                white.df_hz(),
                nominal_hz,
                tolerance,
                &mut self.median_scratch,
            ) {
                Some(e) => {
                    report.shaft_hz = e.shaft_hz;
                    report.speed_note = format!(
                        "estimated from {} shaft harmonics, comb {:.1} dB over the floor",
                        e.harmonics_seen, e.comb_snr_db
                    );
                }
                None => {
                    report.nominal_speed_used = true;
                    report.speed_note = format!(
                        "no shaft-harmonic comb within {:.0} % of the nominal speed; nominal used",
                        tolerance * 100.0
                    );
                }
            }
            report.frequencies = bearing.orders().at(report.shaft_hz);
        }
        let frequencies = report.frequencies;
        report.velocity_rms_unit_s = white.velocity_rms(self.settings.velocity_band_hz);
        report.raw_ftf_evidence = raw_line_evidence(
            &white.raw_power,
            white.df_hz(),
            frequencies.ftf_hz,
            self.settings.slip,
            &mut self.median_scratch,
        );
        let nyq = fs_hz / 2.0;
        let min_band = self.min_band_hz(&frequencies).min(nyq);
        let full = Band {
            lo_hz: 0.0,
            hi_hz: nyq,
            level: 0.0,
            kurtosis: 0.0,
        };
        let mut candidates: Vec<(&'static str, Band)> = Vec::new();
        // Level 0 is the full band, whose SES (and spectral kurtosis) is formed anyway.
        let lv: Vec<(f64, usize)> = levels(fs_hz, min_band, self.settings.kurtogram_max_level)
            .into_iter()
            .filter(|&(level, _)| level > 0.0)
            .collect();
        if let Some((lo, hi)) = fixed_band_hz {
            candidates.push((
                "fixed",
                Band {
                    lo_hz: lo,
                    hi_hz: hi,
                    level: f64::NAN,
                    kurtosis: 0.0,
                },
            ));
        } else {
            // The kurtogram reads at most `kurtogram_samples` from the block's middle: the
            // spectral kurtosis of a repetitive fault is as plain in a second as in ten,
            // and the tree is most of the cost of a block.
            let kn = self.settings.kurtogram_samples.min(block_len);
            let same_rate = |k: &&Kurtogram| {
                let top = k.cells.iter().map(|c| c.band.hi_hz).fold(0.0, f64::max);
                (top - nyq).abs() <= 1e-9 * nyq
            };
            let k = if let Some(k) = reuse.filter(same_rate) {
                k.clone()
            } else if kn < block_len
                && let Block::Shared(x) = &block
            {
                let start = (x.len() - kn) / 2;
                match whiten_reusing(
                    &mut self.fft,
                    fs_hz,
                    &x[start..start + kn],
                    &mut self.white_buf,
                    self.spare_sub_white.take(),
                ) {
                    Some(sub) => {
                        let k = kurtogram_with(&mut self.fft, &sub, &lv, &mut self.ses_scratch);
                        self.spare_sub_white = Some(sub);
                        k
                    }
                    None => kurtogram_with(&mut self.fft, &white, &lv, &mut self.ses_scratch),
                }
            } else {
                kurtogram_with(&mut self.fft, &white, &lv, &mut self.ses_scratch)
            };
            candidates.push(("full band", full));
            // A demodulation band lies above the lines its envelope is to show: a narrow
            // band that holds the defect frequencies and the shaft harmonics themselves
            // demodulates their beats (two lines f1, f2 in the band put a line at
            // |f1 − f2| in its envelope), whatever its kurtosis. The full band, whitened,
            // stays a candidate; a narrower one starts above the reach of the SES.
            if let Some(best) = k.best_from(min_band).map(|c| c.band)
                && best.level > 0.0
            {
                candidates.push(("kurtogram best", best));
                if let Some(other) = k.best_elsewhere(&best, min_band).map(|c| c.band)
                    && other.level > 0.0
                {
                    candidates.push(("kurtogram best elsewhere", other));
                }
            }
            report.kurtogram = Some(k);
        }
        // SES resolution: fine enough to separate FTF sidebands (FTF/8), never finer
        // than needed (0.1 Hz).
        let df_target = (frequencies.ftf_hz / 8.0).max(0.1);
        let (mut bands, tested) =
            self.band_results(&white, &candidates, &frequencies, df_target, min_band);
        // A line counts when its probability under noise, times every line tried in every
        // band, stays below the family-wise false-alarm probability.
        let threshold = -(self.settings.false_alarm / tested.max(1) as f64).log10();
        score_bands(&mut bands, threshold);
        report.line_threshold = threshold;
        report.bands = bands;
        let peak_threshold =
            -(self.settings.false_alarm / report.bands.len().max(1) as f64).log10();
        super::rules::decide(&mut report, peak_threshold);
        if self.separated_view {
            let view = self.separated(
                &white,
                &report,
                &lv,
                fixed_band_hz,
                tested,
                df_target,
                min_band,
            );
            report.separated = Some(view);
        }
        self.spare_white = Some(white);
        report
    }

    /// The SES, line checks and strongest peaks of each candidate band of `w`, and the
    /// count of lines tested.
    fn band_results(
        &mut self,
        w: &crate::dsp::Whitened,
        candidates: &[(&'static str, Band)],
        frequencies: &DefectFrequencies,
        df_target: f64,
        min_band: f64,
    ) -> (Vec<BandResult>, usize) {
        let search = SearchSettings {
            slip: self.settings.slip,
            harmonics: self.settings.harmonics,
        };
        let mut bands = Vec::with_capacity(candidates.len());
        let mut tested = 0usize;
        for &(role, band) in candidates {
            let mut spectrum = ses(
                &mut self.fft,
                w,
                band,
                df_target,
                min_band,
                &mut self.ses_scratch,
            );
            if role.ends_with("full band") {
                spectrum.band.kurtosis = spectrum.kurtosis;
            }
            let lines = check_lines(&spectrum, frequencies, &search, &mut self.median_scratch);
            tested += lines.iter().filter(|l| l.testable).count();
            let top_peaks = strongest_peaks(&spectrum, min_band / 1.1, &mut self.median_scratch);
            bands.push(BandResult {
                role,
                ses: spectrum,
                lines,
                top_peaks,
                classes: Vec::new(),
            });
        }
        (bands, tested)
    }

    /// The separated view of the block whose whitened spectrum is `white` (see
    /// [`SeparatedView`]); `tested` lines were tried in the whitened view.
    #[allow(clippy::too_many_arguments)]
    fn separated(
        &mut self,
        white: &crate::dsp::Whitened,
        report: &Report,
        lv: &[(f64, usize)],
        fixed_band_hz: Option<(f64, f64)>,
        tested: usize,
        df_target: f64,
        min_band: f64,
    ) -> SeparatedView {
        let (residual, separation) = crate::dsp::drs::separate(
            white,
            self.settings.false_alarm,
            self.spare_residual.take(),
            &mut self.median_scratch,
        );
        let nyq = report.fs_hz / 2.0;
        let mut candidates: Vec<(&'static str, Band)> = Vec::new();
        let mut kurtogram_best = None;
        if let Some((lo, hi)) = fixed_band_hz {
            candidates.push((
                "separated fixed",
                Band {
                    lo_hz: lo,
                    hi_hz: hi,
                    level: f64::NAN,
                    kurtosis: 0.0,
                },
            ));
        } else {
            let full = Band {
                lo_hz: 0.0,
                hi_hz: nyq,
                level: 0.0,
                kurtosis: 0.0,
            };
            candidates.push(("separated full band", full));
            // The residual's own kurtogram: not whitened, its resonances keep their
            // height, and the band it picks may differ from the whitened view's.
            let k = kurtogram_with(&mut self.fft, &residual, lv, &mut self.ses_scratch);
            if let Some(best) = k.best_from(min_band).map(|c| c.band)
                && best.level > 0.0
            {
                kurtogram_best = Some(best);
                candidates.push(("separated kurtogram best", best));
                if let Some(other) = k.best_elsewhere(&best, min_band).map(|c| c.band)
                    && other.level > 0.0
                {
                    candidates.push(("separated kurtogram best elsewhere", other));
                }
            }
        }
        let frequencies = report.frequencies;
        let (mut bands, sep_tested) =
            self.band_results(&residual, &candidates, &frequencies, df_target, min_band);
        self.spare_residual = Some(residual);
        let threshold = -(self.settings.false_alarm / (tested + sep_tested).max(1) as f64).log10();
        score_bands(&mut bands, threshold);
        let peak_threshold =
            -(self.settings.false_alarm / (report.bands.len() + bands.len()).max(1) as f64).log10();
        // The same rules on these bands alone, through a report that holds them.
        let mut alone = Report {
            bands,
            chosen: None,
            line_threshold: threshold,
            kurtogram: None,
            separated: None,
            verdict: report.verdict.clone(),
            speed_note: String::new(),
            ..*report
        };
        super::rules::decide(&mut alone, peak_threshold);
        SeparatedView {
            separation,
            kurtogram_best,
            line_threshold: threshold,
            bands_hz: alone.bands.iter().map(|b| b.ses.band).collect(),
            bands: alone.bands,
            chosen: alone.chosen,
            verdict: alone.verdict,
        }
    }
}

/// The class evidence of every band, against `threshold`.
fn score_bands(bands: &mut [BandResult], threshold: f64) {
    for b in bands {
        let df = b.ses.df_hz;
        // A bearing line that sits on a significant shaft harmonic proves nothing
        // about the bearing.
        let on_shaft = |l: &LineCheck| on_shaft_harmonic(l, &b.lines, threshold, df);
        b.classes = FaultClass::DEFECTS
            .iter()
            .map(|&c| score_class(c, &b.lines, threshold, &on_shaft))
            .collect();
    }
}

/// One window to analyse: its samples, sample rate, shaft speed and bearing, and what
/// the caller keeps between windows (a kurtogram to reuse) or fixes per channel (a
/// demodulation band).
pub struct Window<'a> {
    samples: Block<'a>,
    fs_hz: f64,
    speed: Speed,
    bearing: &'a BearingGeometry,
    reuse: Option<&'a Kurtogram>,
    fixed_band_hz: Option<(f64, f64)>,
}

impl<'a> Window<'a> {
    /// The samples `x`, sampled at `fs_hz`, of a machine turning at `shaft_hz`, watched
    /// on `bearing`.
    pub fn new(x: &'a [f32], fs_hz: f64, shaft_hz: f64, bearing: &'a BearingGeometry) -> Self {
        Window::with_speed(x, fs_hz, Speed::Known(shaft_hz), bearing)
    }

    /// As [`Window::new`], with the shaft speed either known or estimated from the
    /// block's own spectrum (the shaft-harmonic comb near a nominal speed; the nominal
    /// speed when no comb stands out, said in [`Report::speed_note`]).
    pub fn with_speed(
        x: &'a [f32],
        fs_hz: f64,
        speed: Speed,
        bearing: &'a BearingGeometry,
    ) -> Self {
        Window {
            samples: Block::Shared(x),
            fs_hz,
            speed,
            bearing,
            reuse: None,
            fixed_band_hz: None,
        }
    }

    /// As [`Window::with_speed`], for samples the caller has no further use for (see
    /// [`Analyzer::analyze`]).
    pub fn consuming(
        x: &'a mut [f32],
        fs_hz: f64,
        speed: Speed,
        bearing: &'a BearingGeometry,
    ) -> Self {
        Window {
            samples: Block::Consumed(x),
            ..Window::with_speed(&[], fs_hz, speed, bearing)
        }
    }

    /// With the kurtogram of an earlier window of the same channel instead of a new one
    /// (when it is given): the demodulation band is refreshed every few windows, not
    /// every window (the band moves slowly with the machine). A kurtogram computed for
    /// another sample rate is not reused.
    pub fn reusing(mut self, kurtogram: Option<&'a Kurtogram>) -> Self {
        self.reuse = kurtogram;
        self
    }

    /// With a fixed demodulation band, Hz, instead of the kurtogram's choice (when it is
    /// given).
    pub fn band(mut self, band_hz: Option<(f64, f64)>) -> Self {
        self.fixed_band_hz = band_hz;
        self
    }
}

/// The samples an analysis reads: borrowed, or handed over to serve as the buffer of
/// the transform (see [`Analyzer::analyze`]).
enum Block<'a> {
    Shared(&'a [f32]),
    Consumed(&'a mut [f32]),
}

impl Block<'_> {
    fn samples(&self) -> &[f32] {
        match self {
            Block::Shared(x) => x,
            Block::Consumed(x) => x,
        }
    }
}

/// The shaft speed of a block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Known (a fixed speed or a tachometer), Hz.
    Known(f64),
    /// To be estimated within `nominal_hz · (1 ± tolerance)`.
    Estimate {
        /// Nominal speed, Hz.
        nominal_hz: f64,
        /// Relative search range.
        tolerance: f64,
    },
}

/// A peak of an envelope spectrum, tested against its local floor as if it were the
/// only line looked for in the whole range (so its evidence is corrected for every bin).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SesPeak {
    /// Frequency, Hz.
    pub hz: f64,
    /// Power over the local floor, dB.
    pub snr_db: f64,
    /// −log10 of the probability that the floor makes such a peak anywhere in the range.
    pub evidence: f64,
}

impl SesPeak {
    /// The peak as an unexplained line, for a verdict's evidence.
    pub(super) fn describe(&self, shaft_hz: f64) -> String {
        format!(
            "unexplained line {:.2} Hz ({:.3}x), {:+.1} dB, evidence {:.1}",
            self.hz,
            self.hz / shaft_hz,
            self.snr_db,
            self.evidence
        )
    }
}

/// The ten strongest local maxima of `ses` below `max_hz`, with their evidence.
fn strongest_peaks(ses: &EnvelopeSpectrum, max_hz: f64, scratch: &mut Vec<f32>) -> Vec<SesPeak> {
    let limit = ((max_hz.min(ses.valid_hz) / ses.df_hz) as usize).min(ses.power.len());
    let upto = &ses.power[..limit];
    let first = 4usize; // below this the mean removal shapes the SES
    local_maxima(upto, 3.0, 40, 10)
        .iter()
        .filter(|p| p.bin >= first)
        .filter_map(|p| {
            let lo = p.bin.saturating_sub(40).max(first);
            let hi = (p.bin + 41).min(upto.len());
            let m = f64::from(median(&upto[lo..hi], scratch));
            if m <= 0.0 {
                return None;
            }
            let ratio = p.height / mean_from_median(m, ses.dof);
            let floor = FloorEstimate {
                bins: hi - lo,
                hann: true,
            };
            Some(SesPeak {
                hz: p.position * ses.df_hz,
                snr_db: 10.0 * ratio.max(1e-12).log10(),
                evidence: evidence_over_floor(
                    ratio,
                    ses.dof,
                    limit.saturating_sub(first).max(1),
                    floor,
                ),
            })
        })
        .collect()
}

/// Evidence of a line at `hz` (± slip) in a raw periodogram (2 degrees of freedom per
/// bin), against the median of the bins within ±25 % around it. The window holds the
/// bins whose centres lie within the tolerance: rounding it outwards would let in a bin
/// more than two bins from the line (at 0.5 Hz bins and FTF 8.87 Hz, the one at 10.0 Hz),
/// and a chance peak there would read as the line.
fn raw_line_evidence(power: &[f32], df: f64, hz: f64, slip: f64, scratch: &mut Vec<f32>) -> f64 {
    let tol = (slip * hz).max(1.5 * df);
    let lo = ((hz - tol) / df).ceil().max(1.0) as usize;
    let hi = ((hz + tol) / df).floor() as usize;
    let span = ((0.25 * hz / df) as usize).max(10);
    if hi + span >= power.len() || lo <= span / 2 {
        return 0.0;
    }
    let peak = power[lo..=hi].iter().cloned().fold(0.0f32, f32::max);
    scratch.clear();
    scratch.extend_from_slice(&power[lo.saturating_sub(span).max(1)..lo]);
    scratch.extend_from_slice(&power[hi + 1..hi + 1 + span]);
    let floor = FloorEstimate {
        bins: scratch.len(),
        hann: false,
    };
    let m = f64::from(median_in_place(scratch));
    if m <= 0.0 {
        return 0.0;
    }
    let ratio = f64::from(peak) / mean_from_median(m, 2.0);
    evidence_over_floor(ratio, 2.0, hi + 1 - lo, floor)
}

/// Whether a bearing line sits on a significant shaft harmonic, which then proves nothing
/// about the bearing. The peak counts as the shaft's when it lies nearer the harmonic
/// than the bearing frequency: some bearings have defect orders close to whole numbers
/// (the 6203: BPFO 3.05x, BPFI 4.95x), and their lines must not be lost to the shaft
/// window that also reaches them. It counts as the shaft's too when the kinematics put
/// the bearing line within a bin of the harmonic (the 6203: BSF 1.994x, 2xBSF 3.988x):
/// no spectrum of this resolution tells the two apart, and which expectation the peak
/// happens to lie nearer is then noise — unless the line carries its own modulation
/// sidebands on both sides (2xBSF ± FTF), which a shaft harmonic does not have.
pub(super) fn on_shaft_harmonic(
    l: &LineCheck,
    lines: &[LineCheck],
    threshold: f64,
    df: f64,
) -> bool {
    // Both sidebands: one alone may be another source's line that happens to sit there
    // (on the fan-end 6203, 2xBSF − FTF falls on the drive-end 6205's BPFO).
    let modulated = || match l.kind {
        LineKind::Harmonic { family, h } => [-1, 1].iter().all(|&side| {
            lines.iter().any(|sb| {
                matches!(sb.kind, LineKind::Sideband { family: f, h: k, side: s, .. }
                    if f == family && k == h && s == side)
                    && sb.testable
                    && sb.carrier_found
                    && sb.evidence >= threshold
            })
        }),
        _ => false,
    };
    lines.iter().any(|s| {
        s.class == FaultClass::Normal
            && s.evidence >= threshold
            && (l.found_hz - s.found_hz).abs() <= near(df, s.found_hz)
            && if (s.expected_hz - l.expected_hz).abs() < df {
                !modulated()
            } else {
                (s.found_hz - s.expected_hz).abs() <= (s.found_hz - l.expected_hz).abs()
            }
    })
}

/// How close two lines must be to be the same line: two bins, or 0.3 % of the frequency.
pub(super) fn near(df: f64, hz: f64) -> f64 {
    (2.0 * df).max(0.003 * hz)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bearing::{Catalogue, Family};
    use crate::dsp::test_util::impulse_train;
    use crate::rng::Rng;

    const FS: f64 = 12_000.0;
    const SHAFT_HZ: f64 = 29.95;

    /// Impulses at `rep_hz` ringing at 3 kHz, their amplitude modulated by
    /// 1 + depth·cos(2π·mod_hz·t), in Gaussian noise.
    fn fault(rep_hz: f64, mod_hz: f64, depth: f64, seed: u64) -> Vec<f32> {
        let x = impulse_train(FS, 120_000, rep_hz, 3_000.0, 0.05, 0.0, seed);
        let mut rng = Rng::new(seed + 100);
        x.iter()
            .enumerate()
            .map(|(i, &v)| {
                let t = i as f64 / FS;
                let m = 1.0 + depth * (std::f64::consts::TAU * mod_hz * t).cos();
                (f64::from(v) * m + 0.08 * rng.normal()) as f32
            })
            .collect()
    }

    fn verdict(x: &[f32], bearing: &str) -> Report {
        let cat = Catalogue::builtin();
        Analyzer::new(Settings::default()).analyze(Window::new(
            x,
            FS,
            SHAFT_HZ,
            cat.get(bearing).unwrap(),
        ))
    }

    #[test]
    fn noise_alone_reads_normal() {
        let mut rng = Rng::new(5);
        let x: Vec<f32> = (0..120_000).map(|_| rng.normal() as f32).collect();
        let r = verdict(&x, "cwru-6205");
        assert_eq!(
            r.verdict.class,
            FaultClass::Normal,
            "{}",
            r.verdict.summary()
        );
    }

    /// White noise whose level wobbles sinusoidally (±30 %) at `hz`: one envelope line
    /// at `hz` and no harmonics of it.
    fn wobbling_noise(hz: f64, seed: u64) -> Vec<f32> {
        let mut rng = Rng::new(seed);
        (0..120_000)
            .map(|i| {
                let t = i as f64 / FS;
                let m = 1.0 + 0.3 * (std::f64::consts::TAU * hz * t).cos();
                (m * rng.normal()) as f32
            })
            .collect()
    }

    /// Windows of pure Gaussian noise, as the daemon sees them (2.56 s at 25.6 kHz, the
    /// paper's bearing at 600 and 1000 r/min) and as a CWRU record is (10 s at 12 kHz):
    /// the analysis is built to cry wolf about once in a thousand healthy windows (the
    /// family-wise false-alarm probability of its lines, and as much again for its
    /// unexplained peaks), so at most 4 of 1,200 may read anything but normal.
    /// Measured: 1 of 1,200 ("abnormal" on an unexplained line, the paper bearing at
    /// 1000 r/min). Against a floor taken as known rather than estimated, the same
    /// windows read otherwise 7 times.
    #[test]
    fn pure_noise_reads_normal_at_the_designed_false_alarm_rate() {
        let cat = Catalogue::builtin();
        let mut rng = Rng::new(7);
        let mut misses = Vec::new();
        let mut analyzer = Analyzer::new(Settings::default());
        for (name, fs, rpm, len) in [
            ("paper", 25_600.0, 600.0, 65_536usize),
            ("paper", 25_600.0, 1000.0, 65_536),
            ("cwru-6205", 12_000.0, 1797.0, 121_000),
        ] {
            let bearing = cat.get(name).unwrap();
            for _ in 0..400 {
                let x: Vec<f32> = (0..len).map(|_| rng.normal() as f32).collect();
                let r = analyzer.analyze(Window::new(&x, fs, rpm / 60.0, bearing));
                if r.verdict.class != FaultClass::Normal {
                    misses.push(format!("{name} {rpm} r/min: {}", r.verdict.summary()));
                }
            }
        }
        println!("{} of 1200 not normal: {misses:#?}", misses.len());
        assert!(misses.len() <= 4, "{misses:#?}");
    }

    #[test]
    fn a_raw_line_counts_only_within_its_tolerance() {
        // A periodogram of 0.5 Hz bins with an exponential-looking floor, and FTF at
        // 8.87 Hz: the tolerance (1.5 bins) covers 8.12–9.62 Hz, so the bins at 8.5, 9.0
        // and 9.5 Hz.
        let mut rng = Rng::new(5);
        let floor: Vec<f32> = (0..200)
            .map(|_| (-(rng.uniform().max(1e-9)).ln()) as f32)
            .collect();
        let mut scratch = Vec::new();
        let with_spike = |bin: usize| {
            let mut p = floor.clone();
            p[bin] = 300.0;
            p
        };
        let inside = raw_line_evidence(&with_spike(18), 0.5, 8.87, 0.02, &mut scratch);
        let outside = raw_line_evidence(&with_spike(20), 0.5, 8.87, 0.02, &mut scratch);
        let none = raw_line_evidence(&floor, 0.5, 8.87, 0.02, &mut scratch);
        assert!(inside > 8.0, "a line at 9.0 Hz: evidence {inside}");
        assert!(
            outside < 3.0,
            "a peak at 10.0 Hz, 2.3 bins off: evidence {outside}"
        );
        assert!(none < 3.0, "the floor alone: evidence {none}");
    }

    #[test]
    fn a_lone_cage_line_is_no_ball_defect_but_a_gated_series_is() {
        let f = Catalogue::builtin()
            .get("cwru-6205")
            .unwrap()
            .orders()
            .at(SHAFT_HZ);
        // Noise whose level wobbles sinusoidally once per cage revolution: one envelope
        // line at FTF and no harmonics.
        let r = verdict(&wobbling_noise(f.ftf_hz, 11), "cwru-6205");
        assert_eq!(
            r.verdict.class,
            FaultClass::Unclassified,
            "{}",
            r.verdict.summary()
        );
        // Impacts gated on for a third of each cage revolution, as a load zone does: FTF
        // and its harmonics.
        let x = impulse_train(FS, 120_000, 2.0 * f.bsf_hz, 3_000.0, 0.05, 0.0, 12);
        let mut rng = Rng::new(13);
        let gated: Vec<f32> = x
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let phase = (i as f64 / FS * f.ftf_hz).fract();
                let g = if phase < 1.0 / 3.0 { 1.0 } else { 0.05 };
                (f64::from(v) * g + 0.02 * rng.normal()) as f32
            })
            .collect();
        let r = verdict(&gated, "cwru-6205");
        assert_eq!(r.verdict.class, FaultClass::Ball, "{}", r.verdict.summary());
    }

    #[test]
    fn a_lone_spin_line_is_no_ball_defect_but_impacts_at_the_spin_rate_are() {
        let f = Catalogue::builtin()
            .get("cwru-6205")
            .unwrap()
            .orders()
            .at(SHAFT_HZ);
        // Noise whose level wobbles sinusoidally at BSF: one envelope line at BSF and no
        // harmonic at 2xBSF.
        let r = verdict(&wobbling_noise(f.bsf_hz, 17), "cwru-6205");
        assert_eq!(
            r.verdict.class,
            FaultClass::Unclassified,
            "{}",
            r.verdict.summary()
        );
        assert!(
            matches!(r.verdict.reason, Reason::LoneSpinLine { .. }),
            "{:?}",
            r.verdict.reason
        );
        // Impacts once per spin revolution: BSF and its harmonics, 2xBSF among them.
        let x = impulse_train(FS, 120_000, f.bsf_hz, 3_000.0, 0.05, 0.0, 19);
        let mut rng = Rng::new(23);
        let impacts: Vec<f32> = x
            .iter()
            .map(|&v| (f64::from(v) + 0.02 * rng.normal()) as f32)
            .collect();
        let r = verdict(&impacts, "cwru-6205");
        assert_eq!(r.verdict.class, FaultClass::Ball, "{}", r.verdict.summary());
    }

    #[test]
    fn a_flat_block_is_no_signal() {
        let r = verdict(&[0.25; 20_000], "cwru-6205");
        assert_eq!(r.verdict.class, FaultClass::NoSignal);
    }

    #[test]
    fn synthetic_faults_read_as_their_class() {
        let b = Catalogue::builtin();
        let f = b.get("cwru-6205").unwrap().orders().at(SHAFT_HZ);
        // Outer race: fixed in the load zone, no modulation.
        let r = verdict(&fault(f.bpfo_hz, 0.0, 0.0, 1), "cwru-6205");
        assert_eq!(
            r.verdict.class,
            FaultClass::OuterRace,
            "{}",
            r.verdict.summary()
        );
        // Inner race: turns with the shaft through the load zone.
        let r = verdict(&fault(f.bpfi_hz, SHAFT_HZ, 0.8, 2), "cwru-6205");
        assert_eq!(
            r.verdict.class,
            FaultClass::InnerRace,
            "{}",
            r.verdict.summary()
        );
        // Ball: strikes at 2xBSF, carried through the load zone by the cage.
        let r = verdict(&fault(2.0 * f.bsf_hz, f.ftf_hz, 0.8, 3), "cwru-6205");
        assert_eq!(r.verdict.class, FaultClass::Ball, "{}", r.verdict.summary());
    }

    #[test]
    fn a_consumed_block_gives_the_report_of_a_borrowed_one() {
        let cat = Catalogue::builtin();
        let b = cat.get("cwru-6205").unwrap();
        let f = b.orders().at(SHAFT_HZ);
        let x = fault(f.bpfo_hz, 0.0, 0.0, 4);
        let json = |r: &Report| serde_json::to_string(r).unwrap();
        let mut a = Analyzer::new(Settings::default());
        // Within kurtogram_samples (the daemon's case) the block is overwritten; beyond it
        // the kurtogram reads the block again, so it is copied and left whole.
        for len in [65_536usize, 120_000] {
            let want = a.analyze(Window::new(&x[..len], FS, SHAFT_HZ, b));
            let mut block = x[..len].to_vec();
            let got = a.analyze(Window::consuming(&mut block, FS, Speed::Known(SHAFT_HZ), b));
            assert_eq!(json(&got), json(&want), "block of {len}");
            assert_eq!(
                block == x[..len],
                len > Settings::default().kurtogram_samples
            );
        }
    }

    /// The separated view is shown beside the report and changes nothing in it; its
    /// cost is its own kurtogram and SES, printed for the daemon-sized window.
    #[test]
    fn the_separated_view_leaves_the_report_as_it_was() {
        let cat = Catalogue::builtin();
        let b = cat.get("cwru-6205").unwrap();
        let f = b.orders().at(SHAFT_HZ);
        let x = fault(f.bpfo_hz, 0.0, 0.0, 6);
        let mut plain = Analyzer::new(Settings::default());
        let mut shown = Analyzer::new(Settings::default()).with_separated_view();
        for len in [65_536usize, 120_000] {
            let (t0, s0) = (plain.transforms(), shown.transforms());
            let want = plain.analyze(Window::new(&x[..len], FS, SHAFT_HZ, b));
            let mut got = shown.analyze(Window::new(&x[..len], FS, SHAFT_HZ, b));
            println!(
                "{len} samples: {} transforms, {} with the separated view",
                plain.transforms() - t0,
                shown.transforms() - s0
            );
            let view = got.separated.take().expect("the separated view");
            assert!(want.separated.is_none());
            assert_eq!(
                serde_json::to_string(&got).unwrap(),
                serde_json::to_string(&want).unwrap()
            );
            // The impacts are random, not discrete: the residual still shows them.
            assert_eq!(view.verdict.class, FaultClass::OuterRace, "{len}");
        }
    }

    #[test]
    fn a_reused_kurtogram_gives_the_same_report_and_one_of_another_rate_is_not_reused() {
        let cat = Catalogue::builtin();
        let b = cat.get("cwru-6205").unwrap();
        let f = b.orders().at(SHAFT_HZ);
        let x = fault(f.bpfi_hz, SHAFT_HZ, 0.8, 2);
        let mut a = Analyzer::new(Settings::default());
        let fresh = a.analyze(Window::new(&x, FS, SHAFT_HZ, b));
        let k = fresh.kurtogram.clone().unwrap();
        let before = a.transforms();
        let reused = a.analyze(Window::new(&x, FS, SHAFT_HZ, b).reusing(Some(&k)));
        let cheap = a.transforms() - before;
        assert_eq!(reused.verdict.class, fresh.verdict.class);
        assert_eq!(reused.verdict.score, fresh.verdict.score);
        let before = a.transforms();
        a.analyze(Window::new(&x, FS, SHAFT_HZ, b));
        let full = a.transforms() - before;
        assert!(cheap < full, "reuse {cheap} transforms, fresh {full}");
        // At half the rate the old tree's bands reach past Nyquist: computed anew.
        let r = a.analyze(Window::new(&x[..60_000], FS / 2.0, SHAFT_HZ / 2.0, b).reusing(Some(&k)));
        let top = |k: &Kurtogram| k.cells.iter().map(|c| c.band.hi_hz).fold(0.0, f64::max);
        assert_eq!(top(&k), FS / 2.0);
        assert_eq!(top(r.kurtogram.as_ref().unwrap()), FS / 4.0);
    }

    #[test]
    fn faults_of_a_bearing_with_near_whole_orders_are_found() {
        let b = Catalogue::builtin();
        let f = b.get("cwru-6203").unwrap().orders().at(SHAFT_HZ);
        let r = verdict(&fault(f.bpfo_hz, 0.0, 0.0, 4), "cwru-6203");
        assert_eq!(
            r.verdict.class,
            FaultClass::OuterRace,
            "{}",
            r.verdict.summary()
        );
        let r = verdict(&fault(f.bpfi_hz, SHAFT_HZ, 0.8, 5), "cwru-6203");
        assert_eq!(
            r.verdict.class,
            FaultClass::InnerRace,
            "{}",
            r.verdict.summary()
        );
    }

    #[test]
    fn a_shaft_window_does_not_claim_a_nearer_bearing_line() {
        // 6203 BPFO at 3.053x: the 3x window (±2 bins) reaches the BPFO peak.
        let line = |kind: LineKind, class, expected_hz: f64, found_hz: f64| LineCheck {
            kind,
            label: kind.shared_label(),
            class,
            expected_hz,
            tolerance_hz: 2.0,
            found_hz,
            snr_db: 10.0,
            evidence: 50.0,
            unique: true,
            testable: true,
            carrier_found: true,
        };
        let bpfo = line(
            LineKind::Harmonic {
                family: Family::Bpfo,
                h: 1,
            },
            FaultClass::OuterRace,
            91.44,
            91.30,
        );
        let three_x = line(LineKind::Shaft { h: 3 }, FaultClass::Normal, 89.85, 91.30);
        assert!(!on_shaft_harmonic(
            &bpfo,
            &[bpfo.clone(), three_x.clone()],
            5.0,
            1.4
        ));
        // A peak that sits on the harmonic itself is the shaft's.
        let on = line(LineKind::Shaft { h: 3 }, FaultClass::Normal, 89.85, 89.90);
        let near_bpfo = LineCheck {
            found_hz: 89.95,
            ..bpfo.clone()
        };
        assert!(on_shaft_harmonic(
            &near_bpfo,
            &[near_bpfo.clone(), on],
            5.0,
            1.4
        ));
        // 6203 BSF at 1.994x: 0.18 Hz from 2x at 29.95 Hz, under a bin of 0.8 Hz. The
        // peak may lie nearer BSF's expectation by chance; it is still the shaft's.
        let bsf = line(
            LineKind::Harmonic {
                family: Family::Bsf,
                h: 1,
            },
            FaultClass::Ball,
            59.72,
            59.70,
        );
        let two_x = line(LineKind::Shaft { h: 2 }, FaultClass::Normal, 59.90, 59.70);
        assert!(on_shaft_harmonic(
            &bsf,
            &[bsf.clone(), two_x.clone()],
            5.0,
            0.8
        ));
        // Not when the shaft line is not significant.
        let weak_two_x = LineCheck {
            evidence: 2.0,
            ..two_x
        };
        assert!(!on_shaft_harmonic(
            &bsf,
            &[bsf.clone(), weak_two_x],
            5.0,
            0.8
        ));
        // 6203 2xBSF at 3.988x on the 4x line: the shaft's, unless both ±FTF sidebands stand.
        let two_bsf = line(
            LineKind::Harmonic {
                family: Family::TwoBsf,
                h: 1,
            },
            FaultClass::Ball,
            119.45,
            119.70,
        );
        let four_x = line(LineKind::Shaft { h: 4 }, FaultClass::Normal, 119.80, 119.70);
        let ftf_sideband = |side: i32, hz: f64| {
            line(
                LineKind::Sideband {
                    family: Family::TwoBsf,
                    h: 1,
                    side,
                    modulation: Some(Family::Ftf),
                },
                FaultClass::Ball,
                hz,
                hz,
            )
        };
        let (minus, plus) = (ftf_sideband(-1, 108.03), ftf_sideband(1, 130.87));
        assert!(on_shaft_harmonic(
            &two_bsf,
            &[two_bsf.clone(), four_x.clone()],
            5.0,
            0.8
        ));
        // One sideband alone may be another line that sits there: still the shaft's.
        assert!(on_shaft_harmonic(
            &two_bsf,
            &[two_bsf.clone(), four_x.clone(), minus.clone()],
            5.0,
            0.8
        ));
        assert!(!on_shaft_harmonic(
            &two_bsf,
            &[two_bsf.clone(), four_x, minus, plus],
            5.0,
            0.8
        ));
    }
}
