//! What the daemon keeps and serves per channel: the report of the latest window (in SI
//! units and analyst's terms) and its two spectra reduced to a plottable size.

use crate::bearing::{DefectFrequencies, Family};
use crate::diagnosis::{FaultClass, LineKind, Report};
use crate::dsp::EnvelopeSpectrum;
use crate::signatures::{Library, Match};
use serde::Serialize;

/// Points a served spectrum is reduced to (peak-hold, so no line is lost).
pub const SPECTRUM_POINTS: usize = 4096;

/// The metric label of a defect family ([`Family::id`]).
pub fn family_id(f: Family) -> &'static str {
    f.id()
}

/// Time-domain statistics of a window, in m/s² (velocity in m/s).
#[derive(Debug, Clone, Serialize)]
pub struct StatsView {
    /// RMS acceleration about the mean, m/s².
    pub rms_mps2: f64,
    /// Largest |x − mean|, m/s².
    pub peak_mps2: f64,
    /// Peak / RMS.
    pub crest_factor: f64,
    /// Fourth standardised moment (3 for Gaussian noise).
    pub kurtosis: f64,
    /// Velocity RMS over 10–1000 Hz (ISO 20816), m/s.
    pub velocity_rms_mps: f64,
    /// The same, mm/s, as the ISO zone tables give it.
    pub velocity_rms_mm_s: f64,
    /// Samples at the ADC's ceiling (0 unless at least three sit there).
    pub clipped_samples: usize,
}

/// The demodulation band of the verdict.
#[derive(Debug, Clone, Serialize)]
pub struct BandView {
    /// Why it was tried: `full band`, `kurtogram best`, `kurtogram best elsewhere`, `fixed`.
    pub role: &'static str,
    /// Lower edge, Hz.
    pub lo_hz: f64,
    /// Upper edge, Hz.
    pub hi_hz: f64,
    /// Kurtogram level.
    pub level: f64,
    /// Spectral kurtosis of the band's envelope.
    pub spectral_kurtosis: f64,
    /// True when the kurtogram of an earlier window was reused.
    pub kurtogram_reused: bool,
}

/// One defect line tested in the chosen band.
#[derive(Debug, Clone, Serialize)]
pub struct LineView {
    /// Label as an analyst writes it: `BPFI`, `2xBPFO`, `BPFI-1x`, `2xBSF+FTF`.
    pub label: std::borrow::Cow<'static, str>,
    /// `harmonic`, `sideband` or `shaft`.
    pub kind: &'static str,
    /// The family (absent for shaft harmonics).
    pub family: Option<&'static str>,
    /// The class whose fault predicts it.
    pub class: FaultClass,
    /// Where the kinematics put it, Hz.
    pub expected_hz: f64,
    /// The peak found within the tolerance, Hz.
    pub found_hz: f64,
    /// Peak over the local floor, dB.
    pub snr_db: f64,
    /// −log10 p of the peak under noise.
    pub evidence: f64,
    /// Evidence above the corrected threshold.
    pub significant: bool,
}

/// The verdict.
#[derive(Debug, Clone, Serialize)]
pub struct VerdictView {
    /// normal, outer_race, inner_race, ball, cage, unclassified or no_signal.
    pub class: FaultClass,
    /// weak, clear or strong (absent for normal and no signal).
    pub strength: Option<crate::diagnosis::verdict::Strength>,
    /// Winning score, evidence units.
    pub score: f64,
    /// One sentence.
    pub summary: String,
    /// Which rule decided, with its figures (the sentence's typed form).
    pub reason: crate::diagnosis::Reason,
    /// The lines and facts that carry it.
    pub evidence: Vec<String>,
}

/// The report of one window of one channel.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelReport {
    /// Channel id.
    pub channel: String,
    /// Machine.
    pub machine: String,
    /// Bearing (catalogue name).
    pub bearing: String,
    /// Stream.
    pub stream: String,
    /// Windows analysed on this channel, this one included.
    pub window_number: u64,
    /// When the window was analysed, ms since the Unix epoch.
    pub time_unix_ms: u64,
    /// Index of the window's first sample in the stream (accepted samples).
    pub first_sample_index: u64,
    /// Window length, samples.
    pub window_samples: usize,
    /// Sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Shaft speed used, Hz.
    pub shaft_hz: f64,
    /// The same, r/min.
    pub shaft_rpm: f64,
    /// Where it came from: fixed, tachometer, tachometer_fallback, estimated, nominal.
    pub speed_source: &'static str,
    /// How an estimate was made, when one was.
    #[serde(skip_serializing_if = "String::is_empty")]
    pub speed_note: String,
    /// The bearing's defect frequencies at that speed, Hz.
    pub defect_frequencies_hz: DefectFrequencies,
    /// Statistics.
    pub stats: StatsView,
    /// The band of the verdict (absent without signal).
    pub band: Option<BandView>,
    /// Evidence a line needed to count.
    pub line_threshold: f64,
    /// The defect lines of the chosen band.
    pub lines: Vec<LineView>,
    /// The verdict.
    pub verdict: VerdictView,
    /// The match against the simulated fault signatures: beside the verdict, never
    /// inside it.
    pub signature_match: MatchView,
    /// Time to analyse the window, ms.
    pub processing_ms: f64,
    /// From the arrival of the frame that completed the window to this report, ms.
    pub latency_ms: f64,
}

/// The signature match of one report, or why there is none (no library, another
/// parameter set, a bearing or speed the library does not cover, no signal).
#[derive(Debug, Clone, Serialize)]
pub struct MatchView {
    /// Whether a match was made.
    pub available: bool,
    /// Why not, when it was not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unavailable: Option<String>,
    /// The match: `classes` (similarity and best defect size of each), `best`,
    /// `similarity`, `margin`, `agreeing`, `disagreeing`, `summary`.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub result: Option<Match>,
}

impl MatchView {
    /// No match, for `reason`.
    pub fn unavailable(reason: impl Into<String>) -> MatchView {
        MatchView {
            available: false,
            unavailable: Some(reason.into()),
            result: None,
        }
    }

    /// The match of `report` (of a channel watching `bearing`) against `library`, or why
    /// there is none.
    pub fn matched(library: &Library, bearing: &str, report: &Report) -> MatchView {
        match library.match_report(bearing, report) {
            Ok(m) => MatchView {
                available: true,
                unavailable: None,
                result: Some(m),
            },
            Err(e) => MatchView::unavailable(format!("{bearing}: {e}")),
        }
    }

    /// As [`MatchView::matched`], with a library that may have failed to load.
    pub fn of(library: &Result<Library, String>, bearing: &str, report: &Report) -> MatchView {
        match library {
            Err(reason) => MatchView::unavailable(reason.clone()),
            Ok(lib) => MatchView::matched(lib, bearing, report),
        }
    }
}

/// A spectrum reduced to at most [`SPECTRUM_POINTS`] points by peak hold.
#[derive(Debug, Clone, Serialize)]
pub struct SpectrumView {
    /// `raw` or `envelope`.
    pub kind: &'static str,
    /// Unit of `values`.
    pub unit: &'static str,
    /// Frequency of each point (the bin that held the peak), Hz.
    pub frequency_hz: Vec<f32>,
    /// The values.
    pub values: Vec<f32>,
    /// Spacing of the underlying bins, Hz.
    pub resolution_hz: f64,
    /// For the envelope spectrum: its demodulation band, Hz.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub band_hz: Option<[f64; 2]>,
}

/// Reduces `values` (bin k at k·df) to at most `points` points: each point keeps the
/// largest value of its group of bins and that bin's frequency.
pub fn peak_hold(values: &[f32], df_hz: f64, points: usize) -> (Vec<f32>, Vec<f32>) {
    let group = values.len().div_ceil(points.max(1)).max(1);
    let mut f = Vec::with_capacity(values.len() / group + 1);
    let mut v = Vec::with_capacity(values.len() / group + 1);
    for (g, chunk) in values.chunks(group).enumerate() {
        let (i, m) =
            chunk.iter().enumerate().fold(
                (0, f32::NEG_INFINITY),
                |b, (i, &x)| if x > b.1 { (i, x) } else { b },
            );
        f.push(((g * group + i) as f64 * df_hz) as f32);
        v.push(m);
    }
    (f, v)
}

/// The raw spectrum view of a one-sided Hann amplitude spectrum with bins `df_hz` apart.
pub fn raw_view(amplitude: &[f32], df_hz: f64) -> SpectrumView {
    let (frequency_hz, values) = peak_hold(amplitude, df_hz, SPECTRUM_POINTS);
    SpectrumView {
        kind: "raw",
        unit: "m/s^2 (amplitude, Hann)",
        frequency_hz,
        values,
        resolution_hz: df_hz,
        band_hz: None,
    }
}

/// The envelope spectrum view, up to where the SES is exact.
pub fn envelope_view(ses: &EnvelopeSpectrum) -> SpectrumView {
    let bins = ((ses.valid_hz / ses.df_hz).floor() as usize + 1).min(ses.power.len());
    let (frequency_hz, values) = peak_hold(&ses.power[..bins], ses.df_hz, SPECTRUM_POINTS);
    SpectrumView {
        kind: "envelope",
        unit: "relative power (squared envelope of the whitened band)",
        frequency_hz,
        values,
        resolution_hz: ses.df_hz,
        band_hz: Some([ses.band.lo_hz, ses.band.hi_hz]),
    }
}

/// The report's lines of its chosen band, as served.
pub fn lines_view(r: &Report) -> Vec<LineView> {
    let Some(b) = r.chosen_band() else {
        return Vec::new();
    };
    b.lines
        .iter()
        .filter(|l| l.testable)
        .map(|l| {
            let (kind, family) = match l.kind {
                LineKind::Harmonic { family, .. } => ("harmonic", Some(family_id(family))),
                LineKind::Sideband { family, .. } => ("sideband", Some(family_id(family))),
                LineKind::Shaft { .. } => ("shaft", None),
            };
            LineView {
                label: l.label.clone(),
                kind,
                family,
                class: l.class,
                expected_hz: l.expected_hz,
                found_hz: l.found_hz,
                snr_db: l.snr_db,
                evidence: l.evidence,
                significant: l.evidence >= r.line_threshold,
            }
        })
        .collect()
}

/// The largest SNR, dB, of the first harmonic of `family` in the chosen band (the value a
/// trend of the line follows); `None` when the line was not testable.
pub fn fundamental_snr_db(r: &Report, family: Family) -> Option<(f64, f64)> {
    let b = r.chosen_band()?;
    b.lines
        .iter()
        .find(|l| {
            l.testable && matches!(l.kind, LineKind::Harmonic { family: f, h: 1 } if f == family)
        })
        .map(|l| (l.snr_db, l.evidence))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_hold_keeps_every_line_and_its_frequency() {
        let mut v = vec![0.0f32; 10_000];
        v[1234] = 5.0;
        v[9999] = 2.0;
        let (f, y) = peak_hold(&v, 0.5, 100);
        assert!(y.len() <= 100);
        let i = y.iter().position(|&x| x == 5.0).unwrap();
        assert_eq!(f[i], 617.0);
        assert_eq!(*y.last().unwrap(), 2.0);
        let (f, y) = peak_hold(&v[..50], 1.0, 100);
        assert_eq!((f.len(), y.len()), (50, 50), "short spectra stay whole");
    }
}
