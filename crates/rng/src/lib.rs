//! # probrl-rng
//!
//! A small, seedable, portable random number generator shared by every probrl crate.
//!
//! probrl owns its randomness so that a seed reproduces a run bit for bit on
//! every platform and thread count. The generator is xoshiro256++ (Blackman & Vigna),
//! seeded through SplitMix64; [`Rng::stream`] derives independent streams from one
//! seed, e.g. one per parallel rollout.
//!
//! ```
//! use probrl_rng::Rng;
//!
//! let (mut a, mut b) = (Rng::new(7), Rng::new(7));
//! assert_eq!(a.uniform(), b.uniform()); // a seed fixes every draw
//! // Stream 3 of seed 7 is the same wherever and whenever it is made: a parallel job
//! // draws the same numbers on any thread.
//! assert_eq!(Rng::stream(7, 3).normal(), Rng::stream(7, 3).normal());
//! assert_ne!(Rng::stream(7, 3).uniform(), Rng::stream(7, 4).uniform());
//! ```

pub mod numpy;
mod ziggurat_tables;

pub use numpy::NumpyRng;

/// Seedable xoshiro256++ generator with the draws the estimators need.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rng {
    state: [u64; 4],
}

/// One SplitMix64 step: a strong 64-bit mixer used for seeding.
fn splitmix64(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// [`Rng::uniform`] of the 64-bit word it draws: its top 53 bits as a fraction.
#[inline]
fn unit_from_bits(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// [`Rng::uniform_open`] of the 64-bit word it draws: the midpoint of its 2⁻⁵³ cell.
#[inline]
fn open_unit_from_bits(bits: u64) -> f64 {
    ((bits >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// [`Rng::normal`] from the two 64-bit words it draws, in order: for drawing the words
/// of many normals first and transforming them in parallel, with the same values.
#[inline]
pub fn normal_from_bits(first: u64, second: u64) -> f64 {
    let (u1, u2) = (open_unit_from_bits(first), unit_from_bits(second));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl Rng {
    /// A generator determined by `seed`.
    pub fn new(seed: u64) -> Self {
        let mut sm = seed;
        let state = [
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
        ];
        Self { state }
    }

    /// An independent stream `stream` of `seed`: same `(seed, stream)`, same numbers.
    pub fn stream(seed: u64, stream: u64) -> Self {
        let mut sm = stream ^ 0xD1B5_4A32_D192_ED03;
        let mixed = splitmix64(&mut sm);
        let mut sm2 = seed;
        Self::new(splitmix64(&mut sm2) ^ mixed.rotate_left(17))
    }

    /// A new generator seeded from this one (advances `self`).
    pub fn fork(&mut self) -> Self {
        Self::new(self.next_u64())
    }

    /// The full internal state, for checkpoints.
    pub fn state(&self) -> [u64; 4] {
        self.state
    }

    /// Restores a generator from [`Rng::state`]. An all-zero state is invalid for
    /// xoshiro and is replaced by the state of `Rng::new(0)`.
    pub fn from_state(state: [u64; 4]) -> Self {
        if state == [0; 4] {
            Self::new(0)
        } else {
            Self { state }
        }
    }

    /// The next 64 uniformly random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.state;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform on the open interval (0, 1): never exactly 0 or 1, so logs are finite.
    #[inline]
    pub fn uniform_open(&mut self) -> f64 {
        open_unit_from_bits(self.next_u64())
    }

    /// Uniform on [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        unit_from_bits(self.next_u64())
    }

    /// Fills `out` with [`Rng::uniform`] draws, in order (the same values as calling it
    /// `out.len()` times), with the state held in registers for the whole loop.
    pub fn fill_uniform(&mut self, out: &mut [f64]) {
        let mut rng = Self { state: self.state };
        out.iter_mut().for_each(|u| *u = rng.uniform());
        self.state = rng.state;
    }

    /// Exp(1): `-ln U`.
    #[inline]
    pub fn exponential(&mut self) -> f64 {
        -self.uniform_open().ln()
    }

    /// Standard Gumbel: `-ln(-ln U)`.
    #[inline]
    pub fn gumbel(&mut self) -> f64 {
        -(-self.uniform_open().ln()).ln()
    }

    /// Standard normal by the Box–Muller transform (one value per call).
    pub fn normal(&mut self) -> f64 {
        let first = self.next_u64();
        normal_from_bits(first, self.next_u64())
    }

    /// Uniform integer in `0..n` (unbiased, Lemire's method). `n` must be positive.
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        assert!(n > 0, "Rng::below(0)");
        let n = n as u64;
        loop {
            let m = (self.next_u64() as u128) * (n as u128);
            let low = m as u64;
            if low >= n.wrapping_neg() % n {
                return (m >> 64) as usize;
            }
        }
    }

    /// Shuffles `items` in place (Fisher–Yates).
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i + 1);
            items.swap(i, j);
        }
    }
}

/// A seed from the operating system's entropy, for callers that were given none
/// (as Gymnasium seeds an environment that is reset without a seed).
pub fn entropy_seed() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut hasher = std::collections::hash_map::RandomState::new().build_hasher();
    hasher.write_u128(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0),
    );
    hasher.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_uniform_gives_the_draws_of_uniform_in_order() {
        let (mut a, mut b) = (Rng::new(5), Rng::new(5));
        let mut filled = vec![0.0; 1000];
        a.fill_uniform(&mut filled);
        let drawn: Vec<f64> = (0..1000).map(|_| b.uniform()).collect();
        assert_eq!(filled, drawn);
        assert_eq!(a.next_u64(), b.next_u64(), "the state after the fill");
    }

    #[test]
    fn same_seed_same_numbers_and_streams_differ() {
        let a: Vec<u64> = (0..8).map(|_| Rng::new(7).next_u64()).collect();
        assert!(a.iter().all(|&x| x == a[0]));
        let mut s0 = Rng::stream(7, 0);
        let mut s1 = Rng::stream(7, 1);
        assert_ne!(s0.next_u64(), s1.next_u64());
        let mut r = Rng::new(3);
        let st = r.state();
        let x = r.next_u64();
        assert_eq!(Rng::from_state(st).next_u64(), x);
    }

    #[test]
    fn uniform_moments_and_below_range() {
        let mut r = Rng::new(11);
        let n = 200_000;
        let mean: f64 = (0..n).map(|_| r.uniform_open()).sum::<f64>() / n as f64;
        // sd of the mean is sqrt(1/12/n) ~ 6.5e-4; allow 5 sd.
        assert!((mean - 0.5).abs() < 5.0 * (1.0 / 12.0 / n as f64).sqrt());
        let mut counts = [0usize; 3];
        for _ in 0..30_000 {
            counts[r.below(3)] += 1;
        }
        for c in counts {
            // binomial sd = sqrt(30000 * 1/3 * 2/3) ~ 81.6
            assert!((c as f64 - 10_000.0).abs() < 5.0 * 81.65);
        }
    }

    #[test]
    fn exponential_and_gumbel_means() {
        let mut r = Rng::new(5);
        let n = 200_000;
        let e: f64 = (0..n).map(|_| r.exponential()).sum::<f64>() / n as f64;
        assert!((e - 1.0).abs() < 5.0 / (n as f64).sqrt()); // var 1
        let g: f64 = (0..n).map(|_| r.gumbel()).sum::<f64>() / n as f64;
        let euler = 0.577_215_664_901_532_9;
        let sd = std::f64::consts::PI / 6f64.sqrt();
        assert!((g - euler).abs() < 5.0 * sd / (n as f64).sqrt());
    }
}
