//! NumPy's default generator — `np.random.Generator(np.random.PCG64(SeedSequence(seed)))`,
//! which Gymnasium's `seeding.np_random(seed)` returns — reimplemented so that an
//! environment reset with a seed draws exactly the numbers Gymnasium draws.
//!
//! SeedSequence hashes the seed's 32-bit words into a 4-word pool (O'Neill's
//! `seed_seq` design) and expands it to PCG64's 128-bit state and increment; PCG64 is
//! a 128-bit LCG with the XSL-RR output function; doubles are `(u64 >> 11) · 2⁻⁵³`.

const INIT_A: u32 = 0x43b0_d7e5;
const MULT_A: u32 = 0x931e_8875;
const INIT_B: u32 = 0x8b51_f9dd;
const MULT_B: u32 = 0x58f3_8ded;
const MIX_MULT_L: u32 = 0xca01_f9dd;
const MIX_MULT_R: u32 = 0x4973_f715;
const XSHIFT: u32 = 16;
const POOL_SIZE: usize = 4;

/// `hashmix` of numpy's SeedSequence; advances the running hash constant.
fn hashmix(value: u32, hash_const: &mut u32) -> u32 {
    let mut value = value ^ *hash_const;
    *hash_const = hash_const.wrapping_mul(MULT_A);
    value = value.wrapping_mul(*hash_const);
    value ^ (value >> XSHIFT)
}

fn mix(x: u32, y: u32) -> u32 {
    let result = MIX_MULT_L
        .wrapping_mul(x)
        .wrapping_sub(MIX_MULT_R.wrapping_mul(y));
    result ^ (result >> XSHIFT)
}

/// The entropy pool of `np.random.SeedSequence(seed)`.
pub fn seed_sequence_pool(seed: u128) -> [u32; POOL_SIZE] {
    // The seed as little-endian 32-bit words ([0] for zero).
    let mut entropy = Vec::new();
    let mut n = seed;
    if n == 0 {
        entropy.push(0);
    }
    while n > 0 {
        entropy.push(n as u32);
        n >>= 32;
    }
    let mut pool = [0u32; POOL_SIZE];
    let mut hash_const = INIT_A;
    for (i, slot) in pool.iter_mut().enumerate() {
        *slot = hashmix(entropy.get(i).copied().unwrap_or(0), &mut hash_const);
    }
    for i_src in 0..POOL_SIZE {
        for i_dst in 0..POOL_SIZE {
            if i_src != i_dst {
                pool[i_dst] = mix(pool[i_dst], hashmix(pool[i_src], &mut hash_const));
            }
        }
    }
    for &word in entropy.iter().skip(POOL_SIZE) {
        for slot in pool.iter_mut() {
            *slot = mix(*slot, hashmix(word, &mut hash_const));
        }
    }
    pool
}

/// `SeedSequence.generate_state(n, np.uint64)`.
pub fn generate_state_u64(pool: &[u32; POOL_SIZE], n: usize) -> Vec<u64> {
    let mut hash_const = INIT_B;
    let words: Vec<u32> = (0..2 * n)
        .map(|i| {
            let mut value = pool[i % POOL_SIZE] ^ hash_const;
            hash_const = hash_const.wrapping_mul(MULT_B);
            value = value.wrapping_mul(hash_const);
            value ^ (value >> XSHIFT)
        })
        .collect();
    words
        .chunks(2)
        .map(|w| w[0] as u64 | ((w[1] as u64) << 32))
        .collect()
}

const PCG_MULTIPLIER: u128 = (2_549_297_995_355_413_924u128 << 64) | 4_865_540_595_714_422_341u128;

/// NumPy's PCG64 bit generator with the Generator methods the environments use.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NumpyRng {
    state: u128,
    inc: u128,
    /// The upper half of the last 64-bit output, kept for the next 32-bit draw
    /// (NumPy's `has_uint32` / `uinteger`).
    buffered_u32: Option<u32>,
}

impl NumpyRng {
    /// `np.random.default_rng(seed)`, i.e. Gymnasium's `seeding.np_random(seed)`.
    pub fn new(seed: u128) -> Self {
        let words = generate_state_u64(&seed_sequence_pool(seed), 4);
        let initstate = ((words[0] as u128) << 64) | words[1] as u128;
        let initseq = ((words[2] as u128) << 64) | words[3] as u128;
        let mut rng = Self {
            state: 0,
            inc: (initseq << 1) | 1,
            buffered_u32: None,
        };
        rng.step();
        rng.state = rng.state.wrapping_add(initstate);
        rng.step();
        rng
    }

    /// The 128-bit state and increment (`bit_generator.state["state"]`).
    pub fn state(&self) -> (u128, u128) {
        (self.state, self.inc)
    }

    #[inline]
    fn step(&mut self) {
        self.state = self
            .state
            .wrapping_mul(PCG_MULTIPLIER)
            .wrapping_add(self.inc);
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.step();
        let rot = (self.state >> 122) as u32;
        (((self.state >> 64) as u64) ^ (self.state as u64)).rotate_right(rot)
    }

    /// `Generator.random()`: uniform on [0, 1).
    #[inline]
    pub fn random(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// `Generator.uniform(low, high)`: low + (high − low)·random().
    #[inline]
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.random()
    }

    /// `Generator.standard_normal()`: NumPy's 256-layer ziggurat (`random_standard_normal`)
    /// with its own tables, so the draws are NumPy's bit for bit (tested against NumPy
    /// 2.4.6 on 1.2 million draws). One 64-bit draw gives the layer (low 8 bits), the sign
    /// (bit 8) and a 52-bit magnitude; 99.3% of draws return from the first test.
    pub fn standard_normal(&mut self) -> f64 {
        use crate::ziggurat_tables::{HEIGHT_BITS, THRESHOLDS, WIDTH_BITS};
        /// The base layer's right edge, where the tail starts.
        const TAIL_START: f64 = 3.654_152_885_361_009;
        /// 1 / TAIL_START.
        const INV_TAIL_START: f64 = 0.273_661_237_329_758_3;
        loop {
            let bits = self.next_u64();
            let layer = (bits & 0xff) as usize;
            let rest = bits >> 8;
            let magnitude = (rest >> 1) & 0x000f_ffff_ffff_ffff;
            let mut x = magnitude as f64 * f64::from_bits(WIDTH_BITS[layer]);
            if rest & 1 == 1 {
                x = -x;
            }
            if magnitude < THRESHOLDS[layer] {
                return x;
            }
            if layer == 0 {
                // The tail beyond TAIL_START by Marsaglia's exponential rejection.
                loop {
                    let xx = -INV_TAIL_START * (-self.random()).ln_1p();
                    let yy = -(-self.random()).ln_1p();
                    if yy + yy > xx * xx {
                        let tail = TAIL_START + xx;
                        return if (magnitude >> 8) & 1 == 1 {
                            -tail
                        } else {
                            tail
                        };
                    }
                }
            }
            let (upper, lower) = (
                f64::from_bits(HEIGHT_BITS[layer - 1]),
                f64::from_bits(HEIGHT_BITS[layer]),
            );
            if (upper - lower) * self.random() + lower < (-0.5 * x * x).exp() {
                return x;
            }
        }
    }

    /// The next 32 random bits: the low half of a fresh 64-bit output, whose high half
    /// is kept for the following call (PCG64's `next_uint32`).
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        if let Some(high) = self.buffered_u32.take() {
            return high;
        }
        let bits = self.next_u64();
        self.buffered_u32 = Some((bits >> 32) as u32);
        bits as u32
    }

    /// `Generator.integers(low, high)` for int64: uniform on `low..high` by Lemire's
    /// method (32-bit draws when the range fits, as NumPy does; an empty draw when
    /// the range has one value).
    ///
    /// # Panics
    /// If `high <= low` (NumPy raises `ValueError`).
    pub fn integers(&mut self, low: i64, high: i64) -> i64 {
        assert!(high > low, "integers: low >= high");
        // Inclusive range width, as NumPy's `rng`.
        let range = (high as i128 - 1 - low as i128) as u64;
        let offset = if range == 0 {
            0
        } else if range < u32::MAX as u64 {
            let excl = range + 1;
            let mut m = self.next_u32() as u64 * excl;
            let mut leftover = m as u32 as u64;
            if leftover < excl {
                let threshold = (u32::MAX as u64 - range) % excl;
                while leftover < threshold {
                    m = self.next_u32() as u64 * excl;
                    leftover = m as u32 as u64;
                }
            }
            m >> 32
        } else if range == u32::MAX as u64 {
            self.next_u32() as u64
        } else if range == u64::MAX {
            self.next_u64()
        } else {
            let excl = range + 1;
            let mut m = self.next_u64() as u128 * excl as u128;
            let mut leftover = m as u64;
            if leftover < excl {
                let threshold = (u64::MAX - range) % excl;
                while leftover < threshold {
                    m = self.next_u64() as u128 * excl as u128;
                    leftover = m as u64;
                }
            }
            (m >> 64) as u64
        };
        (low as i128 + offset as i128) as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values printed by NumPy 2.4.6 for `SeedSequence(s).pool`, the PCG64 state and
    /// `Generator.random(3)`, then `uniform(-0.05, 0.05)`.
    /// (seed, pool, state, increment, three `random()` draws, one `uniform(-0.05, 0.05)`).
    type Case = (u128, [u32; 4], u128, u128, [f64; 3], f64);

    #[test]
    fn matches_numpy() {
        let cases: [Case; 3] = [
            (
                0,
                [0xfe40eb07, 0x4f363a36, 0x4eb2009d, 0xc89a7aa7],
                0x1aa1b5345996452d09585eb7a69561e3,
                0x418ddadb3af71a82588133bc447873a9,
                [0.6369616873214543, 0.2697867137638703, 0.04097352393619469],
                -0.04834723644714709,
            ),
            (
                42,
                [0x631d3606, 0x7ae90ae, 0x6fc4be28, 0x2ced5c75],
                0xcea44f6798798f2aacbc7c9d68860ac8,
                0xfa505436c9a8416e66caf2e28d25abff,
                [0.7739560485559633, 0.4388784397520523, 0.8585979199113825],
                0.019736802905936393,
            ),
            (
                9_223_372_036_854_788_153,
                [0x77f57711, 0x336d4b64, 0x3fe2a8c7, 0xae3d5001],
                0x495253518ddacc02d82bb01ef0440f7f,
                0xdb8e76ed550857315cb70b97ba27fd83,
                [0.4941863433683745, 0.5760172653236889, 0.04269575705039841],
                0.03639690438686173,
            ),
        ];
        for (seed, pool, state, inc, randoms, uniform) in cases {
            assert_eq!(seed_sequence_pool(seed), pool, "pool of {seed}");
            let mut rng = NumpyRng::new(seed);
            assert_eq!(rng.state(), (state, inc), "state of {seed}");
            for r in randoms {
                assert_eq!(rng.random(), r);
            }
            assert_eq!(rng.uniform(-0.05, 0.05), uniform);
        }
        // Integers interleaved with doubles (the 32-bit buffer survives `random()`), as
        // `r = default_rng(7)`: integers(5,10), random(), integers(1,5), integers(4,5),
        // integers(3,5) twice, uniform(-1,1), integers(1,3), integers(0, 2**31) thrice.
        let mut rng = NumpyRng::new(7);
        assert_eq!(rng.integers(5, 10), 9);
        assert_eq!(rng.random(), 0.8972138009695755);
        assert_eq!(rng.integers(1, 5), 3);
        assert_eq!(rng.integers(4, 5), 4);
        assert_eq!(rng.integers(3, 5), 4);
        assert_eq!(rng.integers(3, 5), 4);
        assert_eq!(rng.uniform(-1.0, 1.0), -0.5495856200188163);
        assert_eq!(rng.integers(1, 3), 1);
        for expected in [644602188, 612176794, 1875941739] {
            assert_eq!(rng.integers(0, 1 << 31), expected);
        }
        // More than four entropy words.
        assert_eq!(
            seed_sequence_pool(4_294_967_301),
            [0x73d34ef0, 0xda919992, 0x5c469880, 0x2789f14b]
        );
    }
}
