//! The fast kurtogram (Antoni, "Fast computation of the kurtogram for the detection of
//! transient faults", MSSP 21 (2007) 108–124): the spectral kurtosis of the envelope in
//! every band of the 1/3-binary tree — levels 0, 1, 1.6, 2, 2.6, … with 2^k and 3·2^(k−1)
//! bands — and the band where it is largest.
//!
//! Antoni computes the tree with a cascade of quasi-analytic filters. Here each band is
//! taken from the whitened spectrum of [`super::envelope::whiten`] (the same spectrum the
//! SES uses, so the block is transformed once): the band's bins, inverse-transformed, are
//! its complex envelope z, and SK = ⟨|z|⁴⟩/⟨|z|²⟩² − 2, taken as the median over eight
//! sub-blocks so that one isolated spike cannot win the kurtogram.
//! SK is 0 for Gaussian noise and grows with impulsiveness. The caller bounds the tree by
//! the narrowest band that can still show a defect family with its sidebands.

use super::envelope::{Band, FastLen, SesScratch, Whitened, band_envelope};
use super::fft::FftEngine;
use rustfft::num_complex::Complex32;

/// One cell of the kurtogram.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct KurtogramCell {
    /// The band, with its level and spectral kurtosis.
    pub band: Band,
    /// Index of the band within its level, from 0 at DC.
    pub index: usize,
}

/// Every cell computed, level by level.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Kurtogram {
    /// The cells, in order of level then frequency.
    pub cells: Vec<KurtogramCell>,
}

impl Kurtogram {
    /// The cell of largest spectral kurtosis (the full band when nothing was computed).
    pub fn best(&self) -> Option<&KurtogramCell> {
        self.best_where(|_| true)
    }

    /// The cell of largest spectral kurtosis among those whose band starts at `min_lo_hz`
    /// or above: a demodulation band must lie above the lines its envelope is to show.
    pub fn best_from(&self, min_lo_hz: f64) -> Option<&KurtogramCell> {
        self.best_where(|b| b.lo_hz >= min_lo_hz)
    }

    /// The best cell starting at `min_lo_hz` or above whose band does not overlap
    /// `other`: a second opinion in another part of the spectrum.
    pub fn best_elsewhere(&self, other: &Band, min_lo_hz: f64) -> Option<&KurtogramCell> {
        self.best_where(|b| {
            let overlap = b.hi_hz.min(other.hi_hz) - b.lo_hz.max(other.lo_hz);
            overlap <= 0.0 && b.lo_hz >= min_lo_hz
        })
    }

    fn best_where(&self, keep: impl Fn(&Band) -> bool) -> Option<&KurtogramCell> {
        self.cells
            .iter()
            .filter(|c| keep(&c.band))
            .max_by(|a, b| a.band.kurtosis.total_cmp(&b.band.kurtosis))
    }
}

/// The levels of the 1/3-binary tree whose bands are at least `min_width_hz` wide, each
/// as (level, number of bands).
pub fn levels(fs_hz: f64, min_width_hz: f64, max_level: u32) -> Vec<(f64, usize)> {
    let nyq = fs_hz / 2.0;
    let mut out = vec![(0.0, 1usize)];
    for k in 1..=max_level {
        let nb = 1usize << k;
        if nyq / nb as f64 >= min_width_hz {
            out.push((f64::from(k), nb));
        } else {
            break;
        }
        let nb3 = 3 * (1usize << (k - 1));
        if nyq / nb3 as f64 >= min_width_hz {
            // Antoni's level k + log2(3) − 1 ≈ k.6
            out.push((f64::from(k) + 3f64.log2() - 1.0, nb3));
        }
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// Sub-blocks whose spectral kurtosis is medianed.
const SK_CHUNKS: usize = 8;

/// Spectral kurtosis of a band envelope, as the median over `SK_CHUNKS` consecutive
/// sub-blocks: a fault's impulses repeat through the block and raise SK in every
/// sub-block, whereas one isolated spike (a knock, electrical noise) raises it in one
/// only. Smith & Randall (MSSP 2015) found the plain SK drawn to such spikes on the CWRU
/// data.
pub fn robust_sk(z: &[Complex32], sks: &mut Vec<f64>) -> f64 {
    median_over_chunks(z, sk_of, sks)
}

/// [`robust_sk`] of an envelope given by its squared magnitude |z|² (which the SES forms
/// anyway): the same sub-blocks, the same sums, the same value.
pub fn robust_sk_of_power(e: &[f32], sks: &mut Vec<f64>) -> f64 {
    median_over_chunks(e, sk_of_power, sks)
}

/// The median of `sk` over [`SK_CHUNKS`] consecutive sub-blocks of `v`, or `sk` of the
/// whole when the sub-blocks would be under 16 samples.
fn median_over_chunks<T>(v: &[T], sk: fn(&[T]) -> f64, sks: &mut Vec<f64>) -> f64 {
    let chunk = v.len() / SK_CHUNKS;
    if chunk < 16 {
        return sk(v);
    }
    sks.clear();
    sks.extend(v.chunks_exact(chunk).map(sk));
    sks.sort_by(f64::total_cmp);
    let m = sks.len();
    0.5 * (sks[(m - 1) / 2] + sks[m / 2])
}

/// Samples whose powers are summed in `f32` lanes before the sums join the `f64` totals
/// (as the time statistics do): short enough that a lane's rounding stays near 1e-5
/// relative, long enough to vectorise.
const SK_BLOCK: usize = 256;

fn sk_of(z: &[Complex32]) -> f64 {
    let (mut s2, mut s4) = (0.0f64, 0.0f64);
    let mut p = [0.0f32; SK_BLOCK];
    for block in z.chunks(SK_BLOCK) {
        // The powers first, then their sums in lanes: one running f64 sum per moment was
        // a chain of dependent additions, a sixth of a record's analysis.
        let p = &mut p[..block.len()];
        for (q, c) in p.iter_mut().zip(block) {
            *q = c.re * c.re + c.im * c.im;
        }
        let (q1, q2) = super::stats::sum_and_sum_of_squares(p);
        s2 += q1;
        s4 += q2;
    }
    sk_from_sums(z.len(), s2, s4)
}

fn sk_of_power(e: &[f32]) -> f64 {
    let (mut s2, mut s4) = (0.0f64, 0.0f64);
    for block in e.chunks(SK_BLOCK) {
        let (q1, q2) = super::stats::sum_and_sum_of_squares(block);
        s2 += q1;
        s4 += q2;
    }
    sk_from_sums(e.len(), s2, s4)
}

fn sk_from_sums(n: usize, s2: f64, s4: f64) -> f64 {
    if s2 > 0.0 {
        n as f64 * s4 / (s2 * s2) - 2.0
    } else {
        0.0
    }
}

/// Computes the kurtogram of the whitened block `w` over the given levels.
pub fn kurtogram(fft: &mut FftEngine, w: &Whitened, levels: &[(f64, usize)]) -> Kurtogram {
    kurtogram_with(fft, w, levels, &mut SesScratch::default())
}

/// As [`kurtogram`], with the band envelopes formed in the buffers of `sc` (those of the
/// SES, which the analysis of a block uses next), so that nothing is allocated per band.
pub fn kurtogram_with(
    fft: &mut FftEngine,
    w: &Whitened,
    levels: &[(f64, usize)],
    sc: &mut SesScratch,
) -> Kurtogram {
    let nyq = w.fs_hz / 2.0;
    let cells_total: usize = levels.iter().map(|&(_, nb)| nb).sum();
    let mut cells = Vec::with_capacity(cells_total);
    for &(level, nb) in levels {
        let width = nyq / nb as f64;
        for index in 0..nb {
            let band = Band {
                lo_hz: index as f64 * width,
                hi_hz: (index + 1) as f64 * width,
                level,
                kurtosis: 0.0,
            };
            band_envelope(fft, w, &band, 1.0, FastLen::Radix23, &mut sc.z);
            let sk = robust_sk(&sc.z, &mut sc.sks);
            cells.push(KurtogramCell {
                band: Band {
                    kurtosis: sk,
                    ..band
                },
                index,
            });
        }
    }
    Kurtogram { cells }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::envelope::whiten;
    use crate::dsp::test_util::impulse_train;

    fn cell(lo: f64, hi: f64, sk: f64) -> KurtogramCell {
        KurtogramCell {
            band: Band {
                lo_hz: lo,
                hi_hz: hi,
                level: 3.0,
                kurtosis: sk,
            },
            index: 0,
        }
    }

    #[test]
    fn a_demodulation_band_is_chosen_above_the_lines_it_must_show() {
        let k = Kurtogram {
            cells: vec![
                cell(0.0, 750.0, 5.0),
                cell(750.0, 1500.0, 1.0),
                cell(3000.0, 3750.0, 2.0),
                cell(4500.0, 5250.0, 1.5),
            ],
        };
        assert_eq!(k.best().unwrap().band.lo_hz, 0.0);
        let best = k.best_from(630.0).unwrap().band;
        assert_eq!(best.lo_hz, 3000.0);
        let other = k.best_elsewhere(&best, 630.0).unwrap().band;
        assert_eq!(other.lo_hz, 4500.0);
        // With no lower limit the low band would be the second opinion.
        assert_eq!(k.best_elsewhere(&best, 0.0).unwrap().band.lo_hz, 0.0);
        assert!(k.best_from(6000.0).is_none());
    }

    #[test]
    fn the_spectral_kurtosis_of_the_power_is_that_of_the_envelope() {
        let mut rng = crate::rng::Rng::new(21);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for n in [10usize, 100, 255, 256, 257, 5000, 34_560] {
            let z: Vec<Complex32> = (0..n)
                .map(|i| {
                    let spike = if i % 97 == 0 { 6.0 } else { 0.0 };
                    Complex32::new((rng.normal() + spike) as f32, rng.normal() as f32)
                })
                .collect();
            let e: Vec<f32> = z.iter().map(|c| c.norm_sqr()).collect();
            let (k1, k2) = (robust_sk(&z, &mut a), robust_sk_of_power(&e, &mut b));
            assert_eq!(k1.to_bits(), k2.to_bits(), "n {n}: {k1} vs {k2}");
        }
    }

    #[test]
    fn levels_of_the_tree() {
        let l = levels(12_000.0, 500.0, 8);
        let names: Vec<String> = l.iter().map(|(k, n)| format!("{k:.1}:{n}")).collect();
        // 6000/12 = 500 Hz is the narrowest admitted.
        assert_eq!(
            names,
            [
                "0.0:1", "1.0:2", "1.6:3", "2.0:4", "2.6:6", "3.0:8", "3.6:12"
            ]
        );
    }

    #[test]
    fn kurtogram_finds_the_resonance_band() {
        let mut fft = FftEngine::new();
        let fs = 12_000.0;
        for (res, seed) in [(1_500.0, 1u64), (3_300.0, 2), (4_800.0, 3)] {
            let mut x = impulse_train(fs, 60_000, 61.0, res, 0.05, 0.15, seed);
            // A strong discrete component elsewhere, which whitening must neutralise.
            for (i, v) in x.iter_mut().enumerate() {
                *v += 3.0 * (std::f64::consts::TAU * 360.0 * i as f64 / fs).sin() as f32;
            }
            let w = whiten(&mut fft, fs, &x).unwrap();
            let k = kurtogram(&mut fft, &w, &levels(fs, 300.0, 6));
            let best = k.best().unwrap().band;
            assert!(
                best.lo_hz <= res && res <= best.hi_hz,
                "resonance {res} Hz, best band {:.0}-{:.0} Hz (SK {:.2})",
                best.lo_hz,
                best.hi_hz,
                best.kurtosis
            );
            let full = k.cells[0].band;
            assert_eq!(full.level, 0.0);
            assert!(
                best.kurtosis > 0.5 && best.kurtosis > 3.0 * full.kurtosis,
                "SK {} vs full band {}",
                best.kurtosis,
                full.kurtosis
            );
            assert!(best.level > 0.0, "a narrow band must beat the full band");
        }
    }

    #[test]
    fn blocked_spectral_kurtosis_equals_the_direct_sums() {
        let mut rng = crate::rng::Rng::new(4);
        for n in [1usize, 7, 8, 255, 256, 1000, 4099] {
            // Gaussian samples with a few large impulses, as a faulty band holds.
            let z: Vec<Complex32> = (0..n)
                .map(|i| {
                    let g = if i % 97 == 0 { 30.0 } else { 1.0 };
                    Complex32::new((g * rng.normal()) as f32, (g * rng.normal()) as f32)
                })
                .collect();
            let (mut s2, mut s4) = (0.0f64, 0.0f64);
            for c in &z {
                let p = f64::from(c.re).powi(2) + f64::from(c.im).powi(2);
                s2 += p;
                s4 += p * p;
            }
            let want = n as f64 * s4 / (s2 * s2) - 2.0;
            let got = sk_of(&z);
            assert!(
                (got - want).abs() <= 1e-5 * want.abs().max(1.0),
                "n={n}: {got} against {want}"
            );
        }
    }

    #[test]
    fn gaussian_noise_has_small_spectral_kurtosis() {
        let mut fft = FftEngine::new();
        let mut rng = crate::rng::Rng::new(9);
        let x: Vec<f32> = (0..65536).map(|_| rng.normal() as f32).collect();
        let w = whiten(&mut fft, 12_000.0, &x).unwrap();
        let k = kurtogram(&mut fft, &w, &levels(12_000.0, 300.0, 6));
        for c in &k.cells {
            assert!(c.band.kurtosis.abs() < 0.3, "{:?}", c);
        }
    }
}
