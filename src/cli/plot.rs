//! `--plot`: the amplitude spectrum and the squared envelope spectrum of a block, with the
//! defect frequencies and their harmonics marked and labelled, as SVG or PNG (plotters),
//! in the viewer's palette ([`crate::http::palette`]).

use super::analyze::Prepared;
use crate::bearing::Family;
use crate::diagnosis::Report;
use crate::dsp::FftEngine;
use crate::dsp::spectrum::amplitude_spectrum;
use crate::http::palette;
use crate::monitor::report::family_id;
use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// Where TrueType fonts are looked for (Debian's fonts-dejavu-core first).
const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a TrueType font for the labels (once per process).
pub(crate) fn ensure_font() -> Result<()> {
    static LOADED: OnceLock<Result<(), String>> = OnceLock::new();
    LOADED
        .get_or_init(|| {
            let env = std::env::var("ROTORWATCH_FONT").ok();
            let paths = env.iter().map(String::as_str).chain(FONT_PATHS);
            for p in paths {
                if let Ok(bytes) = std::fs::read(p) {
                    // plotters keeps fonts for the life of the process.
                    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                    if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                        return Ok(());
                    }
                }
            }
            Err("no TrueType font found for the plot labels: install fonts-dejavu-core or set ROTORWATCH_FONT to a .ttf file".into())
        })
        .clone()
        .map_err(|e| anyhow!(e))
}

fn colour(hex: &str) -> RGBColor {
    let (r, g, b) = palette::rgb(hex);
    RGBColor(r, g, b)
}

fn family_colour(f: Family) -> RGBColor {
    colour(palette::family(family_id(f)))
}

/// A tick label without float noise: three significant digits ("0.0001", never
/// "9.999999999e-5"), an exponent only for very small or large values.
pub fn tick(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return "0".into();
    }
    let a = v.abs();
    let digits = |x: f64| {
        let d = (2 - x.abs().log10().floor() as i32).max(0) as usize;
        let t = format!("{x:.d$}");
        if t.contains('.') {
            t.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            t
        }
    };
    if !(1e-4..1e6).contains(&a) {
        let e = (a.log10() / 3.0).floor() as i32 * 3;
        format!("{}e{e}", digits(v / 10f64.powi(e)))
    } else {
        digits(v)
    }
}

/// Draws the plot of one block to `target` (.svg or .png).
///
/// # Errors
/// An unknown extension, no font for the labels, or a write failure.
pub fn draw(target: &Path, p: &Prepared, x: &[f32], report: &Report) -> Result<()> {
    ensure_font()?;
    let ext = target
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let size = (1200u32, 900u32);
    match ext.as_str() {
        "svg" => {
            let root = SVGBackend::new(target, size).into_drawing_area();
            draw_on(root, p, x, report)
        }
        "png" => {
            let root = BitMapBackend::new(target, size).into_drawing_area();
            draw_on(root, p, x, report)
        }
        other => Err(anyhow!("plot file must end in .svg or .png, not {other:?}")),
    }
}

fn draw_on<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    p: &Prepared,
    x: &[f32],
    report: &Report,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |err: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{err:?}");
    root.fill(&WHITE).map_err(e)?;
    let (top, bottom) = root.split_vertically(430);
    let fs = report.fs_hz;
    let name = p
        .file
        .file_name()
        .map_or(String::new(), |n| n.to_string_lossy().into_owned());
    let unit = if p.to_mps2 == 1.0 { "m/s²" } else { "g" };

    // Amplitude spectrum, Welch-averaged over Hann segments of up to 16384 samples.
    let seg = 16384
        .min(x.len().next_power_of_two() / 2)
        .max(256)
        .min(x.len());
    let mut fft = FftEngine::new();
    let mut avg: Vec<f64> = Vec::new();
    let mut count = 0usize;
    let mut start = 0;
    while start + seg <= x.len() {
        let a = amplitude_spectrum(&mut fft, &x[start..start + seg]);
        if avg.is_empty() {
            avg = vec![0.0; a.len()];
        }
        for (s, v) in avg.iter_mut().zip(&a) {
            *s += f64::from(*v);
        }
        count += 1;
        start += seg / 2;
    }
    let df = fs / seg as f64;
    let amp: Vec<(f64, f64)> = avg
        .iter()
        .enumerate()
        .skip(1)
        .map(|(k, v)| (k as f64 * df, (v / count.max(1) as f64).max(1e-9)))
        .collect();
    let ymax = amp.iter().map(|v| v.1).fold(1e-9, f64::max) * 2.0;
    let ymin = (ymax * 1e-6).max(1e-9);
    let mut chart = ChartBuilder::on(&top)
        .caption(
            format!(
                "{name} {} — spectrum ({:.0} r/min, {} Hz)",
                p.channel,
                report.shaft_hz * 60.0,
                fs
            ),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..fs / 2.0, (ymin..ymax).log_scale())
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("frequency (Hz)")
        .y_desc(format!("amplitude ({unit}, Hann; 0 Hz left out)"))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(e)?;
    chart
        .draw_series(LineSeries::new(amp.iter().copied(), colour(palette::TRACE)))
        .map_err(e)?;
    if let Some(b) = report.chosen_band() {
        let band = b.ses.band;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(band.lo_hz, ymin), (band.hi_hz, ymax)],
                RGBColor(255, 200, 0).mix(0.15).filled(),
            )))
            .map_err(e)?
            .label(format!(
                "demodulation band {:.0}–{:.0} Hz",
                band.lo_hz, band.hi_hz
            ))
            .legend(|(x, y)| {
                Rectangle::new(
                    [(x, y - 5), (x + 15, y + 5)],
                    RGBColor(255, 200, 0).mix(0.4).filled(),
                )
            });
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
    }

    // Squared envelope spectrum with the defect families marked.
    let f = report.frequencies;
    let Some(b) = report.chosen_band() else {
        root.present().map_err(e)?;
        return Ok(());
    };
    let ses = &b.ses;
    let fmax = (4.0 * f.bpfi_hz.max(f.bpfo_hz)).min(ses.max_hz());
    let pts: Vec<(f64, f64)> = ses
        .power
        .iter()
        .enumerate()
        .skip(1)
        .map(|(k, v)| (k as f64 * ses.df_hz, f64::from(*v)))
        .take_while(|(hz, _)| *hz <= fmax)
        .collect();
    // Headroom above the highest line for the three rows of cursor labels.
    let smax = pts.iter().map(|v| v.1).fold(1e-12, f64::max) * 1.3;
    let mut chart = ChartBuilder::on(&bottom)
        .caption(
            format!(
                "squared envelope spectrum, band {:.0}–{:.0} Hz — verdict: {}",
                ses.band.lo_hz, ses.band.hi_hz, report.verdict.class
            ),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..fmax, 0.0..smax)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("frequency (Hz)")
        .y_desc("SES (relative power)")
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(e)?;
    // Cursor labels with harmonic numbers on up to three rows; one that would overlap
    // every row is left out (its line stays). Fundamentals are placed first.
    let hz_per_px = fmax / 1100.0;
    let mut labels: Vec<(u32, f64, String, RGBColor)> = Vec::new();
    for family in Family::ALL {
        for h in 1..=6u32 {
            let hz = f.of(family) * f64::from(h);
            if hz < fmax {
                labels.push((
                    h,
                    hz,
                    format!("{h}×{}", family.label()),
                    family_colour(family),
                ));
            }
        }
    }
    labels.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let mut rows: [Vec<(f64, f64)>; 3] = Default::default();
    let mut placed = Vec::new();
    for (_, hz, text, c) in labels {
        let w = (text.chars().count() as f64 * 7.5 + 6.0) * hz_per_px;
        let x0 = if hz + w > fmax {
            hz - w
        } else {
            hz + 2.0 * hz_per_px
        };
        if x0 < 0.0 {
            continue;
        }
        if let Some(row) = rows
            .iter()
            .position(|r| r.iter().all(|&(a, b)| x0 + w < a || x0 > b))
        {
            rows[row].push((x0, x0 + w));
            placed.push((x0, smax * (0.985 - 0.06 * row as f64), text, c));
        }
    }
    for family in Family::ALL {
        let colour = family_colour(family);
        let base = f.of(family);
        let marks: Vec<f64> = (1..=6)
            .map(|h| base * f64::from(h))
            .filter(|&hz| hz < fmax)
            .collect();
        chart
            .draw_series(marks.iter().map(|&hz| {
                PathElement::new(vec![(hz, 0.0), (hz, smax)], colour.mix(0.7).stroke_width(1))
            }))
            .map_err(e)?
            .label(format!("{} {:.2} Hz ×1…6", family.label(), base))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 15, y)], colour.stroke_width(2))
            });
    }
    let shaft: Vec<f64> = (1..=12)
        .map(|h| f.shaft_hz * f64::from(h))
        .filter(|&hz| hz < fmax)
        .collect();
    chart
        .draw_series(shaft.iter().map(|&hz| {
            PathElement::new(
                vec![(hz, 0.0), (hz, 0.08 * smax)],
                colour(palette::family("shaft")).stroke_width(1),
            )
        }))
        .map_err(e)?
        .label(format!("shaft {:.2} Hz ×1…12", f.shaft_hz))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLACK.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(pts.iter().copied(), colour(palette::TRACE)))
        .map_err(e)?;
    chart
        .draw_series(placed.into_iter().map(|(x, y, text, c)| {
            Text::new(text, (x, y), ("sans-serif", 13).into_font().color(&c))
        }))
        .map_err(e)?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(e)?;
    root.present().map_err(e).context("writing the plot")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::tick;

    #[test]
    fn tick_labels_have_no_float_noise() {
        assert_eq!(tick(0.0001), "0.0001");
        assert_eq!(tick(9.999_999_999e-5), "100e-6");
        assert_eq!(tick(0.3), "0.3");
        assert_eq!(tick(2500.0), "2500");
        assert_eq!(tick(12_800.0), "12800");
        assert_eq!(tick(1e-6), "1e-6");
        assert_eq!(tick(3.5e7), "35e6");
        assert_eq!(tick(-0.25), "-0.25");
    }
}
