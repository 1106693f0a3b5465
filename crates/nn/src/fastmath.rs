//! A branch-free `f32` tanh that the compiler vectorises: the dense layers' tanh was a
//! scalar libm call per element and took three quarters of a CARSM update (C = 11,
//! K = 6) on 2×64 tanh networks.
//!
//! The algorithm is Cephes' `tanhf` (Moshier): an odd polynomial for |x| < 0.625,
//! 1 − 2/(e^{2|x|} + 1) above, with e^y from Cephes' `expf` (Cody–Waite range
//! reduction, a degree-6 polynomial, the power of two set in the exponent bits). Only
//! IEEE adds, multiplies and divides, no fused multiply-add: the SSE2 and the AVX2
//! builds of the same loop give the same bits. Accurate to a few ulp (test).

/// tanh(x) in `f32`; NaN stays NaN, ±∞ give ±1.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let a = x.abs();
    // Small |x|: x + x³·P(x²).
    let z = a * a;
    let p = ((((-5.704_988_7e-3 * z + 2.063_909e-2) * z - 5.373_971_6e-2) * z + 1.333_144_2e-1)
        * z
        - 3.333_328e-1)
        * z;
    let small = a + a * p;
    // Large |x|: 1 − 2/(e^{2|x|} + 1); from 10 on the result rounds to 1.
    let e = exp_small(2.0 * a.min(10.0));
    let large = 1.0 - 2.0 / (e + 1.0);
    let magnitude = if a < 0.625 { small } else { large };
    let y = magnitude.copysign(x);
    if x.is_nan() { x } else { y }
}

/// e^y for 0 ≤ y ≤ 20 (tanh's range after clamping).
#[inline(always)]
fn exp_small(y: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Round to nearest by adding 1.5·2²³ (exact for |v| < 2²²).
    const SHIFTER: f32 = 12_582_912.0;
    let shifted = y * LOG2E + SHIFTER;
    let n = shifted - SHIFTER;
    let r = (y - n * LN2_HI) - n * LN2_LO;
    let p = (((((1.987_569_2e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2)
        * r
        + 1.666_666_5e-1)
        * r
        + 0.5)
        * r
        * r
        + r
        + 1.0;
    // n as an integer from the shifted value's low mantissa bits (no float-to-int
    // conversion, which would not vectorise): 2^n has exponent bits n + 127.
    let n_bits = shifted.to_bits().wrapping_sub(SHIFTER.to_bits());
    let scale = f32::from_bits(n_bits.wrapping_add(127) << 23);
    p * scale
}

crate::simd_levels! {
    /// [`tanh`] of every element, in place: a loop the compiler vectorises, built for
    /// AVX-512 and AVX2 besides the baseline and run at [`crate::simd::level`] (same
    /// bits: element by element, and [`tanh`] has no fused multiply-adds).
    pub fn tanh_in_place(values: &mut [f32]) {
        values.iter_mut().for_each(|v| *v = tanh(*v));
    }
}

crate::simd_levels! {
    /// [`tanh`]`(v + b)` for every row `v` of `values` and the bias `b` (one value per
    /// column, `bias.len()` a divisor of `values.len()`): a dense layer's bias and
    /// activation in one pass; same build and bits as [`tanh_in_place`].
    pub fn tanh_rows_with_bias(values: &mut [f32], bias: &[f32]) {
        for row in values.chunks_exact_mut(bias.len().max(1)) {
            row.iter_mut()
                .zip(bias)
                .for_each(|(v, &b)| *v = tanh(*v + b));
        }
    }
}

/// `2^(i/32)` for i = 0..32: the `f64` nearest each (checked against 60-digit decimal
/// arithmetic), less `i << 47` in its bits, so that adding `k << 47` to entry `k mod 32`
/// gives the bits of `2^(k/32)` for any integer k.
const EXP2_32NDS: [u64; 32] = [
    0x3ff0000000000000,
    0x3fefd9b0d3158574,
    0x3fefb5586cf9890f,
    0x3fef9301d0125b51,
    0x3fef72b83c7d517b,
    0x3fef54873168b9aa,
    0x3fef387a6e756238,
    0x3fef1e9df51fdee1,
    0x3fef06fe0a31b715,
    0x3feef1a7373aa9cb,
    0x3feedea64c123422,
    0x3feece086061892d,
    0x3feebfdad5362a27,
    0x3feeb42b569d4f82,
    0x3feeab07dd485429,
    0x3feea47eb03a5585,
    0x3feea09e667f3bcd,
    0x3fee9f75e8ec5f74,
    0x3feea11473eb0187,
    0x3feea589994cce13,
    0x3feeace5422aa0db,
    0x3feeb737b0cdc5e5,
    0x3feec49182a3f090,
    0x3feed503b23e255d,
    0x3feee89f995ad3ad,
    0x3feeff76f2fb5e47,
    0x3fef199bdd85529c,
    0x3fef3720dcef9069,
    0x3fef5818dcfba487,
    0x3fef7c97337b9b5f,
    0x3fefa4afa2a490da,
    0x3fefd0765b6e4540,
];

/// e^x in `f32` by the algorithm of glibc's `expf` (2.27 and later, as its FMA build
/// runs it): in `f64`, x·32/ln 2 = k + r with |r| ≤ 1/2, e^x = 2^(k/32)·2^(r/32) with
/// 2^(k/32) from `EXP2_32NDS` and 2^(r/32) from a cubic, rounded once to `f32`.
/// Within 1 ulp of e^x (test; glibc documents 0.502). The same bits as `f32::exp` on
/// x86-64 Linux with FMA (test), and the same bits on every machine: the fused
/// multiply-adds are `mul_add` (hardware where the caller is built for it, else the
/// exact software `fma`), where the system `expf` differs between its FMA and SSE2
/// builds. Unlike a libm call, a loop of it vectorises. No `errno`.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const INV_LN2_32: f64 = f64::from_bits(0x40471547652b82fe); // 32/ln 2
    // Adding 1.5·2⁵² rounds to an integer held in the low mantissa bits.
    const SHIFT: f64 = f64::from_bits(0x4338000000000000);
    // 2^(r/32) ≈ ((C0·r + C1)·r² + (C2·r + 1)), a minimax cubic.
    const C0: f64 = f64::from_bits(0x3ebc6af84b912394);
    const C1: f64 = f64::from_bits(0x3f2ebfce50fac4f3);
    const C2: f64 = f64::from_bits(0x3f962e42ff0c52d6);
    const OVERFLOW: f32 = f32::from_bits(0x42b17217); // above: e^x rounds to +∞
    const UNDERFLOW: f32 = f32::from_bits(0xc2cff1b4); // below: e^x rounds to 0
    const TINY: f32 = f32::from_bits(0xc2ce8ecf); // below: the least subnormal
    let xd = x.clamp(TINY, OVERFLOW) as f64;
    let kd = INV_LN2_32.mul_add(xd, SHIFT);
    let ki = kd.to_bits();
    let kd = kd - SHIFT;
    let r = INV_LN2_32.mul_add(xd, -kd);
    let s = f64::from_bits(EXP2_32NDS[(ki & 31) as usize].wrapping_add(ki << 47));
    let z = C0.mul_add(r, C1);
    let r2 = r * r;
    let y = C2.mul_add(r, 1.0);
    let y = (z.mul_add(r2, y) * s) as f32;
    if x > OVERFLOW {
        f32::INFINITY
    } else if x < UNDERFLOW {
        0.0
    } else if x < TINY {
        f32::from_bits(1)
    } else {
        // NaN stays NaN through the clamp.
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The system `expf` is glibc's FMA build (the one [`exp`] follows).
    fn glibc_fma_expf() -> bool {
        cfg!(all(
            target_os = "linux",
            target_env = "gnu",
            target_arch = "x86_64"
        )) && std::is_x86_feature_detected!("fma")
    }

    /// [`exp`] against `f32::exp` for every `step`-th bit pattern (both signs).
    fn exp_matches_the_system_expf(step: usize) {
        let mut checked = 0u64;
        for bits in (0..=u32::MAX).step_by(step) {
            let x = f32::from_bits(bits);
            let (ours, system) = (exp(x), x.exp());
            if x.is_nan() {
                assert!(ours.is_nan(), "exp(NaN {bits:#x}) = {ours}");
            } else {
                assert_eq!(
                    ours.to_bits(),
                    system.to_bits(),
                    "exp({x:e}) bits {bits:#x}"
                );
            }
            checked += 1;
        }
        assert!(checked > 0);
    }

    #[test]
    fn exp_gives_the_bits_of_glibcs_expf_on_a_sample_of_all_floats() {
        if glibc_fma_expf() {
            exp_matches_the_system_expf(1009);
        }
    }

    /// Every one of the 2³² inputs (4 minutes in a debug build): `cargo test
    /// -p probrl-nn -- --ignored every_float`.
    #[test]
    #[ignore]
    fn exp_gives_the_bits_of_glibcs_expf_for_every_float() {
        assert!(glibc_fma_expf(), "needs x86-64 Linux glibc with FMA");
        exp_matches_the_system_expf(1);
    }

    #[test]
    fn exp_is_within_one_ulp_of_the_correctly_rounded_value() {
        let (lo, hi) = ((-104.0f32).to_bits(), 89.0f32.to_bits());
        // Negative patterns run from -0 (0x8000_0000) up to -104; positive from 0 to 89.
        let negative = (0x8000_0000u32..=lo).step_by(13);
        let inputs = negative.chain((0..=hi).step_by(13)).map(f32::from_bits);
        let worst = worst_ulps(inputs, exp, f64::exp);
        assert!(worst.0 <= 1, "{} ulp at {}", worst.0, worst.1);
    }

    #[test]
    fn exp_edge_cases() {
        assert!(exp(f32::NAN).is_nan());
        assert_eq!(exp(f32::INFINITY), f32::INFINITY);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert_eq!(exp(89.0), f32::INFINITY);
        assert_eq!(exp(-104.0), 0.0);
        assert_eq!(exp(-103.5), f32::from_bits(1));
        assert_eq!(exp(1.0), std::f32::consts::E);
    }

    fn ulps(a: f32, b: f32) -> u32 {
        let key = |v: f32| {
            let i = v.to_bits() as i32;
            if i < 0 { i32::MIN - i } else { i }
        };
        key(a).abs_diff(key(b))
    }

    /// The largest distance in ulp of `f` from `exact` (in f64, rounded) over `inputs`,
    /// and where.
    fn worst_ulps(
        inputs: impl Iterator<Item = f32>,
        f: fn(f32) -> f32,
        exact: fn(f64) -> f64,
    ) -> (u32, f32) {
        let mut worst = (0, 0.0f32);
        for x in inputs {
            let u = ulps(f(x), exact(x as f64) as f32);
            if u > worst.0 {
                worst = (u, x);
            }
        }
        worst
    }

    #[test]
    fn tanh_is_within_a_few_ulp_of_the_correctly_rounded_value() {
        // Every 17th f32 bit pattern in [0, 12] and its negation.
        let (lo, hi) = (0u32, 12.0f32.to_bits());
        let inputs = (lo..hi)
            .step_by(17)
            .flat_map(|bits| [f32::from_bits(bits), -f32::from_bits(bits)]);
        let worst = worst_ulps(inputs, tanh, f64::tanh);
        assert!(worst.0 <= 4, "{} ulp at {}", worst.0, worst.1);
    }

    #[test]
    fn tanh_edge_cases() {
        assert!(tanh(f32::NAN).is_nan());
        assert_eq!(tanh(f32::INFINITY), 1.0);
        assert_eq!(tanh(f32::NEG_INFINITY), -1.0);
        assert_eq!(tanh(0.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(tanh(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(tanh(30.0), 1.0);
    }

    #[test]
    fn the_fused_bias_loop_equals_an_add_then_one_call_per_element() {
        let bias: Vec<f32> = (0..37).map(|i| (i as f32 - 18.0) * 0.11).collect();
        let values: Vec<f32> = (0..37 * 50).map(|i| (i as f32 - 900.0) * 2.9e-3).collect();
        let mut fused = values.clone();
        tanh_rows_with_bias(&mut fused, &bias);
        let expected: Vec<f32> = values
            .iter()
            .enumerate()
            .map(|(i, &v)| tanh(v + bias[i % 37]))
            .collect();
        assert_eq!(fused, expected);
    }

    #[test]
    fn the_vectorised_loop_equals_one_call_per_element() {
        let values: Vec<f32> = (0..10_000).map(|i| (i as f32 - 5000.0) * 1.37e-3).collect();
        let mut wide = values.clone();
        tanh_in_place(&mut wide);
        let one_by_one: Vec<f32> = values.iter().map(|&v| tanh(v)).collect();
        assert_eq!(wide, one_by_one);
    }
}
