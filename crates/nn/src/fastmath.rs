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

/// [`tanh`] of every element, in place: a loop the compiler vectorises, built for
/// AVX-512 and AVX2 besides the baseline and chosen at run time (same bits: no
/// fused multiply-adds are enabled).
#[multiversion::multiversion(targets("x86_64+avx512f", "x86_64+avx2"))]
pub fn tanh_in_place(values: &mut [f32]) {
    values.iter_mut().for_each(|v| *v = tanh(*v));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f32, b: f32) -> u32 {
        let key = |v: f32| {
            let i = v.to_bits() as i32;
            if i < 0 { i32::MIN - i } else { i }
        };
        key(a).abs_diff(key(b))
    }

    #[test]
    fn tanh_is_within_a_few_ulp_of_the_correctly_rounded_value() {
        let mut worst = (0, 0.0f32);
        // Every 17th f32 bit pattern in [0, 12] and its negation.
        let (lo, hi) = (0u32, 12.0f32.to_bits());
        for bits in (lo..hi).step_by(17) {
            for x in [f32::from_bits(bits), -f32::from_bits(bits)] {
                let exact = (x as f64).tanh() as f32;
                let u = ulps(tanh(x), exact);
                if u > worst.0 {
                    worst = (u, x);
                }
            }
        }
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
    fn the_vectorised_loop_equals_one_call_per_element() {
        let values: Vec<f32> = (0..10_000).map(|i| (i as f32 - 5000.0) * 1.37e-3).collect();
        let mut wide = values.clone();
        tanh_in_place(&mut wide);
        let one_by_one: Vec<f32> = values.iter().map(|&v| tanh(v)).collect();
        assert_eq!(wide, one_by_one);
    }
}
