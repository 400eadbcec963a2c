//! The crate's one seeded random generator: SplitMix64 (Steele, Lea & Flood, "Fast
//! splittable pseudorandom number generators", OOPSLA 2014), with uniform, integer and
//! Gaussian draws. Small, fast and fully determined by its seed, so that a simulated
//! record, a test signal or a retry jitter drawn from a seed is the same on every machine.
//!
//! Core module: pure and synchronous.

/// SplitMix64: a 64-bit state advanced by the golden-ratio increment, each output mixed
/// by two multiply–xorshift rounds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rng {
    state: u64,
}

/// The increment of the state, ⌊2⁶⁴/φ⌋ (odd).
const GOLDEN_GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

impl Rng {
    /// A generator whose state starts at `seed`.
    pub const fn new(seed: u64) -> Self {
        Rng { state: seed }
    }

    /// The state, to carry the generator in a plain integer and resume it with
    /// [`Rng::new`].
    pub const fn state(&self) -> u64 {
        self.state
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1]: never 0, so that its logarithm is finite.
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    /// Uniform in [0, `n`) (`n` > 0; 0 for `n` = 0). The modulo bias is below n/2⁶⁴.
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        (self.next_u64() % n as u64) as usize
    }

    /// Two independent standard normal numbers (Box–Muller).
    pub fn gauss_pair(&mut self) -> (f64, f64) {
        let r = (-2.0 * self.uniform().ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * self.uniform()).sin_cos();
        (r * c, r * s)
    }

    /// One standard normal number (the first of a Box–Muller pair; the second is
    /// dropped).
    pub fn normal(&mut self) -> f64 {
        self.gauss_pair().0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_sequence_and_another_seed_another() {
        let draw = |seed| {
            let mut g = Rng::new(seed);
            (0..4).map(|_| g.next_u64()).collect::<Vec<u64>>()
        };
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
        // The first outputs of the authors' C code seeded with 0.
        let mut g = Rng::new(0);
        assert_eq!(g.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(g.next_u64(), 0x6e78_9e6a_a1b9_65f4);
        // Resuming from the state continues the sequence.
        let mut r = Rng::new(g.state());
        assert_eq!(r.next_u64(), g.next_u64());
    }

    #[test]
    fn draws_have_the_moments_of_their_distributions() {
        let mut g = Rng::new(42);
        let n = 100_000;
        let u: Vec<f64> = (0..n).map(|_| g.uniform()).collect();
        assert!(u.iter().all(|&v| v > 0.0 && v <= 1.0));
        let mean = u.iter().sum::<f64>() / n as f64;
        assert!((mean - 0.5).abs() < 0.01, "uniform mean {mean}");
        let z: Vec<f64> = (0..n).map(|_| g.normal()).collect();
        let m = z.iter().sum::<f64>() / n as f64;
        let var = z.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n as f64;
        assert!(
            m.abs() < 0.02 && (var - 1.0).abs() < 0.02,
            "normal {m} {var}"
        );
        let mut hits = [0u32; 3];
        for _ in 0..3000 {
            hits[g.below(3)] += 1;
        }
        assert!(hits.iter().all(|&h| (900..1100).contains(&h)), "{hits:?}");
        assert_eq!(g.below(0), 0);
    }
}
