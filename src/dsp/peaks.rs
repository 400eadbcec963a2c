//! Peak search in spectra: the largest bin of a range with parabolic interpolation of its
//! frequency and height, local maxima, and medians for noise floors.

/// A spectral peak: interpolated position in bins and its height.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Peak {
    /// Bin index of the local maximum.
    pub bin: usize,
    /// Interpolated position, in bins (fractional).
    pub position: f64,
    /// Interpolated height, in the spectrum's unit.
    pub height: f64,
}

/// Parabolic interpolation through bins k−1, k, k+1 (exact for a parabola; for a
/// Hann-windowed sinusoid the position error is below 0.1 bin).
pub fn interpolate(y: &[f32], k: usize) -> Peak {
    if k == 0 || k + 1 >= y.len() {
        return Peak {
            bin: k,
            position: k as f64,
            height: f64::from(y.get(k).copied().unwrap_or(0.0)),
        };
    }
    let (a, b, c) = (f64::from(y[k - 1]), f64::from(y[k]), f64::from(y[k + 1]));
    let denom = a - 2.0 * b + c;
    let p = if denom.abs() > f64::EPSILON {
        (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Peak {
        bin: k,
        position: k as f64 + p,
        height: b - 0.25 * (a - c) * p,
    }
}

/// The largest value in `y[lo..=hi]` (clamped to the slice), interpolated.
pub fn max_in_range(y: &[f32], lo: usize, hi: usize) -> Option<Peak> {
    if y.is_empty() {
        return None;
    }
    let hi = hi.min(y.len() - 1);
    if lo > hi {
        return None;
    }
    let mut best = lo;
    for k in lo..=hi {
        if y[k] > y[best] {
            best = k;
        }
    }
    Some(interpolate(y, best))
}

/// Local maxima of `y` (strictly above both neighbours) that are at least `min_ratio`
/// times the median of `y` within ±`floor_bins`, largest first, at most `max_count`.
/// The medians are taken for the highest maxima first, so that a long spectrum costs
/// only a few of them.
pub fn local_maxima(y: &[f32], min_ratio: f64, floor_bins: usize, max_count: usize) -> Vec<Peak> {
    let mut scratch = Vec::new();
    let mut candidates: Vec<usize> = (1..y.len().saturating_sub(1))
        .filter(|&k| y[k] > y[k - 1] && y[k] >= y[k + 1])
        .collect();
    // Highest first, equal heights in order of frequency (what a stable sort of the
    // maxima by height gives); only the few that can be used are sorted.
    let order = |a: &usize, b: &usize| y[*b].total_cmp(&y[*a]).then(a.cmp(b));
    let take = 8 * max_count.max(1);
    if candidates.len() > take {
        candidates.select_nth_unstable_by(take - 1, order);
        candidates.truncate(take);
    }
    candidates.sort_unstable_by(order);
    let mut out: Vec<Peak> = Vec::with_capacity(max_count);
    for &k in &candidates {
        let lo = k.saturating_sub(floor_bins);
        let hi = (k + floor_bins).min(y.len() - 1);
        if clears_median(&y[lo..=hi], y[k], min_ratio, &mut scratch) {
            out.push(interpolate(y, k));
            if out.len() == max_count {
                break;
            }
        }
    }
    out.sort_by(|a, b| b.height.total_cmp(&a.height));
    out
}

/// Whether `peak >= ratio · median(window)` (the upper median, as [`median`]), without
/// forming the median: the median clears the bar exactly when more than half of the
/// window does, because "ratio · v ≤ peak" holds for every value below one that it holds
/// for. One counting pass instead of a selection; the selection remains for what the
/// count cannot order (NaN, a ratio that is not positive).
fn clears_median(window: &[f32], peak: f32, ratio: f64, scratch: &mut Vec<f32>) -> bool {
    if window.is_empty() {
        return f64::from(peak) >= 0.0;
    }
    if ratio.is_nan() || ratio <= 0.0 || window.iter().any(|v| v.is_nan()) {
        return f64::from(peak) >= ratio * f64::from(median(window, scratch));
    }
    let bar = f64::from(peak);
    let below = window
        .iter()
        .filter(|&&v| ratio * f64::from(v) <= bar)
        .count();
    below > window.len() / 2
}

/// Median of `y` (upper median for an even count), using `scratch` to avoid allocating
/// on every call. 0 for an empty slice.
pub fn median(y: &[f32], scratch: &mut Vec<f32>) -> f32 {
    scratch.clear();
    scratch.extend_from_slice(y);
    median_in_place(scratch)
}

/// Median of `v` (upper median for an even count, in the order of `f32::total_cmp`) by
/// selection, leaving `v` scrambled: for a caller that has gathered the values into a
/// buffer of its own already. 0 for an empty slice.
pub fn median_in_place(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    // Selected as integers: the bits of an f32 with the sign bit flipped (all bits, for
    // a negative value) order as `f32::total_cmp` does, and integer comparisons spare
    // the selection that mapping at every comparison.
    let keys: &mut [u32] = bytemuck::cast_slice_mut(v);
    for k in keys.iter_mut() {
        *k ^= (((*k as i32) >> 31) as u32) | 0x8000_0000;
    }
    let (_, &mut m, _) = keys.select_nth_unstable(mid);
    f32::from_bits(if m & 0x8000_0000 != 0 {
        m ^ 0x8000_0000
    } else {
        !m
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dsp::fft::FftEngine;
    use crate::dsp::spectrum::amplitude_spectrum;

    #[test]
    fn interpolation_recovers_an_off_bin_sine() {
        let mut fft = FftEngine::new();
        let (n, fs) = (2048usize, 2048.0);
        for f0 in [100.25, 100.5, 333.8] {
            let x: Vec<f32> = (0..n)
                .map(|i| (std::f64::consts::TAU * f0 * i as f64 / fs).sin() as f32)
                .collect();
            let a = amplitude_spectrum(&mut fft, &x);
            let p = max_in_range(&a, 10, 1000).unwrap();
            assert!((p.position - f0).abs() < 0.1, "{f0}: {}", p.position);
            // Hann scalloping is at most 1.42 dB; interpolation recovers most of it.
            assert!(p.height > 0.88 && p.height < 1.02, "{}", p.height);
        }
    }

    #[test]
    fn the_median_bar_is_cleared_exactly_when_the_median_is() {
        let mut rng = crate::rng::Rng::new(17);
        let mut s = Vec::new();
        for trial in 0..2000 {
            let n = 1 + trial % 90;
            // Coarse values, so that ties with the bar and with each other happen.
            let w: Vec<f32> = (0..n)
                .map(|_| (rng.uniform() * 8.0).floor() as f32)
                .collect();
            let peak = (rng.uniform() * 30.0).floor() as f32;
            for ratio in [3.0, 1.0, 0.5, 0.0, -1.0] {
                let direct = f64::from(peak) >= ratio * f64::from(median(&w, &mut s));
                assert_eq!(
                    clears_median(&w, peak, ratio, &mut s),
                    direct,
                    "{w:?} peak {peak} ratio {ratio}"
                );
            }
        }
    }

    #[test]
    fn the_median_by_integer_keys_is_the_sorted_one() {
        let mut rng = crate::rng::Rng::new(29);
        let special = [
            0.0f32,
            -0.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1e-40,
            -1e-40,
        ];
        for trial in 0..500 {
            let n = 1 + trial % 70;
            let mut v: Vec<f32> = (0..n)
                .map(|i| {
                    if i % 7 == 3 {
                        special[(trial + i) % special.len()]
                    } else {
                        ((rng.uniform() - 0.4) * 1e3) as f32
                    }
                })
                .collect();
            let mut sorted = v.clone();
            sorted.sort_by(f32::total_cmp);
            let want = sorted[n / 2];
            assert_eq!(
                median_in_place(&mut v).to_bits(),
                want.to_bits(),
                "{sorted:?}"
            );
        }
    }

    #[test]
    fn median_and_maxima() {
        let mut s = Vec::new();
        assert_eq!(median(&[5.0, 1.0, 3.0], &mut s), 3.0);
        let mut y = vec![1.0f32; 100];
        y[40] = 10.0;
        y[70] = 5.0;
        let m = local_maxima(&y, 3.0, 10, 5);
        assert_eq!(m.len(), 2);
        assert_eq!(m[0].bin, 40);
        assert_eq!(m[1].bin, 70);
    }
}
