//! Adam's element-wise update, bit for bit the plain `f32` expression, without
//! subnormal arithmetic on AVX-512 CPUs.
//!
//! Intel cores take a microcode assist (~100 cycles) for an `f32` operation on or into a
//! subnormal number, and Adam makes many: the moments of a parameter whose gradient is
//! (almost) always zero — a dead ReLU unit's weights — decay through the subnormal range
//! (the first moment for ~150 steps, the second for ~16,000), and a gradient below
//! 2⁻⁶³ squares into it. Measured on a Xeon (Skylake-SP), an update over moments in that
//! range ran 15–40× slower than over normal ones, and SAC on Pendulum-v1 spent a quarter
//! of its step in the optimiser. On CPUs with AVX-512, chunks of 32 parameters holding a
//! tiny value are computed in `f64`, where every `f32` subnormal is a normal number, and
//! rounded to `f32`'s grid (normal or subnormal, ties to even) after every operation.
//! An `f32` operation is correctly rounded, and the `f64` result of the same operation
//! on `f32` operands rounds to the same `f32` (products are exact; for sums, quotients
//! and square roots 53 ≥ 2·24 + 2 bits make the double rounding innocuous), so the
//! results are the plain loop's bits — tested on a million inputs that include
//! subnormals, signed zeros and infinities (NaN payloads may differ). Other CPUs (and runs capped below AVX-512, [`crate::simd`]), and
//! chunks without tiny values, run the plain expression.

/// One Adam step's constants, as the plain expression uses them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct AdamStep {
    /// β₁.
    pub beta1: f32,
    /// β₂.
    pub beta2: f32,
    /// ε.
    pub eps: f32,
    /// lr / (1 − β₁ᵗ).
    pub step_size: f32,
    /// √(1 − β₂ᵗ).
    pub root2: f32,
}

impl AdamStep {
    /// The plain update of one parameter: the reference every path reproduces.
    #[inline]
    fn plain(&self, p: &mut f32, g: f32, m: &mut f32, v: &mut f32) {
        *m = self.beta1 * *m + (1.0 - self.beta1) * g;
        *v = self.beta2 * *v + (1.0 - self.beta2) * g * g;
        *p -= self.step_size * *m / (v.sqrt() / self.root2 + self.eps);
    }
}

/// Adam's update of `params` from `grad` and the moments `first` / `second` (all of one
/// length), element by element.
pub(crate) fn update(
    step: &AdamStep,
    params: &mut [f32],
    grad: &[f32],
    first: &mut [f32],
    second: &mut [f32],
) {
    let n = params.len();
    assert!(
        grad.len() == n && first.len() == n && second.len() == n,
        "Adam's vectors differ in length"
    );
    #[cfg(target_arch = "x86_64")]
    if crate::simd::level() == crate::simd::SimdLevel::Avx512 {
        let whole = n - n % avx512::LANES;
        // SAFETY: the CPU has AVX-512F (`level` never exceeds what it supports).
        #[allow(unsafe_code)]
        unsafe {
            avx512::update(
                step,
                &mut params[..whole],
                &grad[..whole],
                &mut first[..whole],
                &mut second[..whole],
            );
        }
        plain(
            step,
            &mut params[whole..],
            &grad[whole..],
            &mut first[whole..],
            &mut second[whole..],
        );
        return;
    }
    plain(step, params, grad, first, second);
}

fn plain(step: &AdamStep, params: &mut [f32], grad: &[f32], first: &mut [f32], second: &mut [f32]) {
    for (((p, &g), m), v) in params.iter_mut().zip(grad).zip(first).zip(second) {
        step.plain(p, g, m, v);
    }
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx512 {
    use super::AdamStep;
    use std::arch::x86_64::*;

    /// Parameters per chunk: two 512-bit vectors of `f32`, four of `f64`.
    pub(super) const LANES: usize = 32;
    /// `f64` vectors per chunk: the emulated update is a long chain of dependent
    /// operations, and four independent chains side by side keep the core busy.
    const GROUPS: usize = LANES / 8;

    /// Below these magnitudes (and above zero) a chunk takes the `f64` path: gradients
    /// under 2⁻⁵⁰ square (times 1 − β₂) towards the subnormals, parameters and moments
    /// under 2⁻⁹⁰ shrink into them. Only the speed depends on these bounds.
    const TINY_GRAD_BITS: i32 = (127 - 50) << 23;
    const TINY_STATE_BITS: i32 = (127 - 90) << 23;

    /// A chunk's values of one vector as `f64`, in [`GROUPS`] vectors.
    type Wide = [__m512d; GROUPS];

    /// [`super::update`] on AVX-512F, `params.len()` a multiple of [`LANES`].
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn update(
        step: &AdamStep,
        params: &mut [f32],
        grad: &[f32],
        first: &mut [f32],
        second: &mut [f32],
    ) {
        let n = params.len();
        debug_assert!(
            n.is_multiple_of(LANES) && grad.len() == n && first.len() == n && second.len() == n
        );
        for i in (0..n).step_by(LANES) {
            // SAFETY: i + LANES ≤ n for all four slices (their common length is a
            // multiple of LANES); the loads and stores are unaligned ones.
            unsafe {
                let ptrs = [
                    params.as_mut_ptr().add(i),
                    grad.as_ptr().add(i).cast_mut(),
                    first.as_mut_ptr().add(i),
                    second.as_mut_ptr().add(i),
                ];
                let halves = |h: usize| ptrs.map(|x| _mm512_loadu_ps(x.add(16 * h)));
                let chunk = [halves(0), halves(1)];
                let tiny = chunk.iter().fold(0, |tiny, [p, g, m, v]| {
                    tiny | tiny_lanes(*g, TINY_GRAD_BITS)
                        | tiny_lanes(*p, TINY_STATE_BITS)
                        | tiny_lanes(*m, TINY_STATE_BITS)
                        | tiny_lanes(*v, TINY_STATE_BITS)
                });
                let [p, _, m, v] = ptrs;
                if tiny == 0 {
                    for (h, [pv, gv, mv, vv]) in chunk.into_iter().enumerate() {
                        let (p2, m2, v2) = step.plain_16(pv, gv, mv, vv);
                        _mm512_storeu_ps(p.add(16 * h), p2);
                        _mm512_storeu_ps(m.add(16 * h), m2);
                        _mm512_storeu_ps(v.add(16 * h), v2);
                    }
                } else {
                    let [pw, gw, mw, vw] =
                        ptrs.map(|x| widen(std::array::from_fn(|k| _mm256_loadu_ps(x.add(8 * k)))));
                    let (p2, m2, v2) = step.emulated(pw, gw, mw, vw);
                    for (x, wide) in [(p, p2), (m, m2), (v, v2)] {
                        for (k, values) in narrow(wide).into_iter().enumerate() {
                            _mm256_storeu_ps(x.add(8 * k), values);
                        }
                    }
                }
            }
        }
    }

    /// Lanes with 0 < |x| < the bound whose bits are `bound_bits`.
    #[target_feature(enable = "avx512f")]
    fn tiny_lanes(x: __m512, bound_bits: i32) -> __mmask16 {
        let magnitude = _mm512_and_si512(_mm512_castps_si512(x), _mm512_set1_epi32(i32::MAX));
        _mm512_test_epi32_mask(magnitude, magnitude)
            & _mm512_cmplt_epi32_mask(magnitude, _mm512_set1_epi32(bound_bits))
    }

    /// The vector forms of [`AdamStep::plain`] (`1 − β` rounded in `f32`, as there).
    impl AdamStep {
        /// The plain expression on 16 lanes (the same IEEE operations in the same order).
        #[target_feature(enable = "avx512f")]
        fn plain_16(&self, p: __m512, g: __m512, m: __m512, v: __m512) -> (__m512, __m512, __m512) {
            let c = _mm512_set1_ps;
            let m = _mm512_add_ps(
                _mm512_mul_ps(c(self.beta1), m),
                _mm512_mul_ps(c(1.0 - self.beta1), g),
            );
            let v = _mm512_add_ps(
                _mm512_mul_ps(c(self.beta2), v),
                _mm512_mul_ps(_mm512_mul_ps(c(1.0 - self.beta2), g), g),
            );
            let denominator =
                _mm512_add_ps(_mm512_div_ps(_mm512_sqrt_ps(v), c(self.root2)), c(self.eps));
            let p = _mm512_sub_ps(
                p,
                _mm512_div_ps(_mm512_mul_ps(c(self.step_size), m), denominator),
            );
            (p, m, v)
        }

        /// The plain expression in `f64`, every result rounded to `f32`'s grid.
        #[target_feature(enable = "avx512f")]
        fn emulated(&self, p: Wide, g: Wide, m: Wide, v: Wide) -> (Wide, Wide, Wide) {
            let c = |x: f32| [_mm512_set1_pd(x as f64); GROUPS];
            let m = round(add(
                round(mul(c(self.beta1), m)),
                round(mul(c(1.0 - self.beta1), g)),
            ));
            let v = round(add(
                round(mul(c(self.beta2), v)),
                round(mul(round(mul(c(1.0 - self.beta2), g)), g)),
            ));
            let denominator = round(add(round(div(round(sqrt(v)), c(self.root2))), c(self.eps)));
            let p = round(sub(
                p,
                round(div(round(mul(c(self.step_size), m)), denominator)),
            ));
            (p, m, v)
        }
    }

    /// One operation on every vector of a chunk, in program order side by side.
    macro_rules! lanewise {
        ($($name:ident($($arg:ident),+) = $op:ident;)+) => {$(
            #[target_feature(enable = "avx512f")]
            fn $name($($arg: Wide),+) -> Wide {
                std::array::from_fn(|k| $op($($arg[k]),+))
            }
        )+};
    }
    lanewise! {
        add(a, b) = _mm512_add_pd;
        sub(a, b) = _mm512_sub_pd;
        mul(a, b) = _mm512_mul_pd;
        div(a, b) = _mm512_div_pd;
        sqrt(a) = _mm512_sqrt_pd;
        round(a) = round_to_f32;
    }

    /// Rounds `f64` lanes to the nearest `f32` (ties to even, subnormals included):
    /// AVX-512's conversions handle subnormals without an assist (measured: as fast as
    /// on normal numbers), unlike its arithmetic.
    #[target_feature(enable = "avx512f")]
    fn round_to_f32(x: __m512d) -> __m512d {
        _mm512_cvtps_pd(_mm512_cvtpd_ps(x))
    }

    /// `f32` values, 8 per vector, to `f64` (exactly).
    #[target_feature(enable = "avx512f")]
    fn widen(x: [__m256; GROUPS]) -> Wide {
        x.map(|x| _mm512_cvtps_pd(x))
    }

    /// `f64` lanes holding `f32` values to `f32` (exactly).
    #[target_feature(enable = "avx512f")]
    fn narrow(x: Wide) -> [__m256; GROUPS] {
        x.map(|x| _mm512_cvtpd_ps(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reproducible mix of f32 bit patterns: zeros, subnormals, tiny, ordinary and
    /// large magnitudes, infinities, both signs.
    fn patterns(count: usize, mut state: u64, ordinary_only: bool) -> Vec<f32> {
        (0..count)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let sign_mantissa = (state as u32) & 0x807f_ffff;
                let kind = if ordinary_only { 4 } else { (state >> 40) % 8 };
                let exponent = match kind {
                    0 => 0,                                 // zero or subnormal
                    1 => ((state >> 8) % 20) as u32 + 1,    // just above the subnormals
                    2 => ((state >> 16) % 80) as u32 + 40,  // tiny
                    3 => 0xff * ((state >> 50) % 2) as u32, // subnormal or infinity
                    _ => ((state >> 24) % 60) as u32 + 100, // ordinary
                };
                f32::from_bits(sign_mantissa | exponent << 23)
            })
            .collect()
    }

    fn same(a: f32, b: f32) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    #[test]
    fn every_path_gives_the_plain_expressions_bits() {
        // Not a multiple of the chunk, so that the scalar tail runs too.
        let n = (1 << 18) - 5;
        let steps = [
            AdamStep {
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
                step_size: 3e-4,
                root2: 0.5,
            },
            AdamStep {
                beta1: 0.5,
                beta2: 0.99,
                eps: 1e-5,
                step_size: 1e-2 / (1.0 - 0.5f32.powi(3)),
                root2: (1.0 - 0.99f32.powi(3)).sqrt(),
            },
        ];
        for (k, step) in steps.iter().enumerate() {
            let seed = 0x9e37_79b9_7f4a_7c15 + k as u64;
            // Mixed patterns everywhere (every chunk takes the f64 path), then ordinary
            // values in the first half (those chunks take the plain vector path).
            for ordinary_half in [false, true] {
                let values = |seed: u64| {
                    let mut v = patterns(n, seed, false);
                    if ordinary_half {
                        v[..n / 2].copy_from_slice(&patterns(n / 2, seed ^ 0xff, true));
                    }
                    v
                };
                let grad = values(seed);
                let params = values(seed ^ 1);
                let first = values(seed ^ 2);
                let second: Vec<f32> = values(seed ^ 3).iter().map(|v| v.abs()).collect();
                let (mut p1, mut m1, mut v1) = (params.clone(), first.clone(), second.clone());
                let (mut p2, mut m2, mut v2) = (params.clone(), first.clone(), second.clone());
                plain(step, &mut p1, &grad, &mut m1, &mut v1);
                update(step, &mut p2, &grad, &mut m2, &mut v2);
                for i in 0..n {
                    assert!(
                        same(p1[i], p2[i]) && same(m1[i], m2[i]) && same(v1[i], v2[i]),
                        "element {i}: p {:e} g {:e} m {:e} v {:e}: plain ({:e}, {:e}, {:e}), \
                         update ({:e}, {:e}, {:e})",
                        params[i],
                        grad[i],
                        first[i],
                        second[i],
                        p1[i],
                        m1[i],
                        v1[i],
                        p2[i],
                        m2[i],
                        v2[i]
                    );
                }
            }
        }
    }
}
