//! Which vector instructions probrl's own kernels use, and a way to cap them.
//!
//! Every kernel of probrl that is built for several instruction-set levels fixes its
//! order of operations in the code — vectors run across independent outputs, and where
//! a sum is split into partial sums the split is a constant of the code, never the CPU's
//! vector width — so each level gives the same bits (the tests of [`crate::gemm`],
//! [`crate::fastmath`] and the optimiser check it against scalar references). The level
//! only decides speed. [`level`] is what the CPU offers, capped by the environment
//! variable [`ENV`] (`avx512`, `avx2` or `baseline`): a run on an AVX-512 machine with
//! `PROBRL_SIMD=avx2` executes the AVX2 code paths (and, for the products that the
//! `gemm` crate would run with its own AVX-512 kernels, the reference implementation
//! of their order), so one machine can check that the levels agree.

use std::sync::OnceLock;

/// The environment variable that caps [`level`].
pub const ENV: &str = "PROBRL_SIMD";

/// An instruction-set level of probrl's kernels, in increasing order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum SimdLevel {
    /// x86-64's baseline (SSE2), or any other architecture: plain code.
    Baseline,
    /// AVX2 with fused multiply-add (x86-64-v3).
    Avx2Fma,
    /// AVX-512F besides AVX2 and FMA (x86-64-v4).
    Avx512,
}

impl SimdLevel {
    /// The names [`SimdLevel::from_name`] accepts, lowest first.
    pub const NAMES: &'static [&'static str] = &["baseline", "avx2", "avx512"];

    /// The level named `baseline`, `avx2` or `avx512` (also `x86-64`, `x86-64-v3`,
    /// `x86-64-v4`).
    pub fn from_name(name: &str) -> Result<Self, String> {
        match name.trim().to_ascii_lowercase().as_str() {
            "baseline" | "x86-64" | "sse2" => Ok(Self::Baseline),
            "avx2" | "x86-64-v3" => Ok(Self::Avx2Fma),
            "avx512" | "avx-512" | "x86-64-v4" => Ok(Self::Avx512),
            other => Err(format!(
                "{ENV}={other:?} is not a level: use one of {}",
                Self::NAMES.join(", ")
            )),
        }
    }

    /// The level's name as [`SimdLevel::from_name`] reads it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Baseline => "baseline",
            Self::Avx2Fma => "avx2",
            Self::Avx512 => "avx512",
        }
    }
}

/// The highest level this CPU supports.
pub fn detected() -> SimdLevel {
    static DETECTED: OnceLock<SimdLevel> = OnceLock::new();
    *DETECTED.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let v3 = std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma");
            if v3 && std::arch::is_x86_feature_detected!("avx512f") {
                return SimdLevel::Avx512;
            }
            if v3 {
                return SimdLevel::Avx2Fma;
            }
        }
        SimdLevel::Baseline
    })
}

/// The cap [`ENV`] sets, if any: `Err` with a message when its value is not a level.
pub fn cap_from_env() -> Result<Option<SimdLevel>, String> {
    match std::env::var(ENV) {
        Ok(value) if !value.trim().is_empty() => SimdLevel::from_name(&value).map(Some),
        _ => Ok(None),
    }
}

/// The level the kernels use: [`detected`], lowered to the cap of [`ENV`] when it
/// names a lower one (a value that is not a level is ignored here; the command-line
/// tool refuses it with [`cap_from_env`]'s message before any work).
pub fn level() -> SimdLevel {
    static LEVEL: OnceLock<SimdLevel> = OnceLock::new();
    *LEVEL.get_or_init(|| match cap_from_env() {
        Ok(Some(cap)) => cap.min(detected()),
        _ => detected(),
    })
}

/// Defines a function whose body is compiled for each [`SimdLevel`] and run at
/// [`level`]: the same source, so the same order of operations at every level — only
/// wider or fused instructions. The body must not depend on the vector width (no
/// `target_feature` tests, no intrinsics).
#[macro_export]
macro_rules! simd_levels {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        #[allow(unsafe_code)]
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                fn avx512($($arg: $ty),*) $(-> $ret)? { body($($arg),*) }
                #[target_feature(enable = "avx2,fma")]
                fn avx2($($arg: $ty),*) $(-> $ret)? { body($($arg),*) }
                match $crate::simd::level() {
                    // SAFETY: `level` never exceeds what the CPU supports.
                    $crate::simd::SimdLevel::Avx512 => return unsafe { avx512($($arg),*) },
                    // SAFETY: as above.
                    $crate::simd::SimdLevel::Avx2Fma => return unsafe { avx2($($arg),*) },
                    $crate::simd::SimdLevel::Baseline => {}
                }
            }
            body($($arg),*)
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_order() {
        for name in SimdLevel::NAMES {
            assert_eq!(SimdLevel::from_name(name).unwrap().name(), *name);
        }
        assert!(SimdLevel::Baseline < SimdLevel::Avx2Fma);
        assert!(SimdLevel::Avx2Fma < SimdLevel::Avx512);
        assert_eq!(
            SimdLevel::from_name("x86-64-v3").unwrap(),
            SimdLevel::Avx2Fma
        );
        let error = SimdLevel::from_name("avx3").unwrap_err();
        assert!(
            error.contains("PROBRL_SIMD") && error.contains("avx2"),
            "{error}"
        );
    }

    #[test]
    fn the_level_never_exceeds_the_cpu() {
        assert!(level() <= detected());
    }

    /// FNV-1a over the bits of `values`, into `hash`.
    fn feed(hash: &mut u64, values: &[f32]) {
        for v in values {
            for byte in v.to_bits().to_le_bytes() {
                *hash = (*hash ^ byte as u64).wrapping_mul(0x100_0000_01b3);
            }
        }
    }

    /// A digest of the bits of every kernel built for several levels, at [`level`]:
    /// the products of every route (one and two threads), dense tanh and ReLU passes
    /// forward and backward on the agents' shapes (a 64→1 critic head over a large
    /// batch, 256-wide layers at batch 256 and batch 1), tanh, and Adam steps over
    /// moments that pass through the subnormals.
    fn digest_of_kernels() -> u64 {
        use crate::dense::{DenseActivation, DenseCache, DenseMlp};
        use crate::gemm::tests::{cases, operands, rough_values, views};
        let mut hash = 0xcbf2_9ce4_8422_2325u64;
        for (i, c) in cases().iter().enumerate() {
            let (a, b) = operands(c, 200 + i as u64);
            let (lhs, rhs) = views(c, &a, &b);
            for accumulate in [false, true] {
                let mut dst = rough_values(c.m * c.n, 3);
                crate::gemm::matmul(&mut dst, accumulate, lhs, rhs);
                feed(&mut hash, &dst);
            }
        }
        let mut rng = probrl_estimators::Rng::new(17);
        for (sizes, batch, activation) in [
            (vec![30, 64, 64, 1], 600, DenseActivation::Tanh),
            (vec![30, 64, 64, 1], 200, DenseActivation::Tanh),
            (vec![17, 256, 256, 1], 256, DenseActivation::Relu),
            (vec![17, 256, 256, 6], 1, DenseActivation::Relu),
            (vec![2, 256, 256, 3], 300, DenseActivation::Tanh),
        ] {
            let net = DenseMlp::new(&sizes, activation, &mut rng);
            let x = rough_values(batch * sizes[0], batch as u64);
            let mut cache = DenseCache::default();
            net.forward(&x, batch, &mut cache);
            feed(&mut hash, cache.output());
            let d_out = rough_values(cache.output().len(), 5);
            let mut grad = vec![0.0f32; net.params().len()];
            net.backward(&mut cache, &d_out, &mut grad);
            feed(&mut hash, &grad);
            feed(&mut hash, &net.input_gradient(&cache, &d_out));
            let mut optimizer = crate::dense::FlatOptimizer::new(
                crate::dense::FlatOptimizerKind::ADAM,
                1e-3,
                None,
                grad.len(),
            );
            let mut params = net.params().to_vec();
            for step in 0..3 {
                // Gradients that shrink into the subnormals take Adam's f64 path.
                let mut g: Vec<f32> = grad.iter().map(|g| g * 1e-30f32.powi(step)).collect();
                optimizer.step(&mut params, &mut g);
            }
            feed(&mut hash, &params);
        }
        let mut t: Vec<f32> = (-4000..4000).map(|i| i as f32 * 0.003).collect();
        crate::fastmath::tanh_in_place(&mut t);
        feed(&mut hash, &t);
        hash
    }

    /// Prints [`digest_of_kernels`] for [`every_level_gives_the_same_bits`], which runs
    /// this test binary once per level.
    #[test]
    fn print_kernel_digest() {
        println!(
            "kernel digest {:016x} at {}",
            digest_of_kernels(),
            level().name()
        );
    }

    #[test]
    fn every_level_gives_the_same_bits() {
        // This process runs at the CPU's level; each lower level in a child process of
        // the same test binary, capped by PROBRL_SIMD. On an AVX-512 machine this
        // compares the AVX2 and baseline builds with the AVX-512 one; on an AVX2
        // machine, the baseline build with the AVX2 one.
        if std::env::var_os(ENV).is_some() {
            return; // a child: only print_kernel_digest is meant to run
        }
        let here = digest_of_kernels();
        let exe = std::env::current_exe().unwrap();
        for name in SimdLevel::NAMES {
            let capped = SimdLevel::from_name(name).unwrap();
            if capped >= detected() {
                continue;
            }
            let out = std::process::Command::new(&exe)
                .args([
                    "--exact",
                    "simd::tests::print_kernel_digest",
                    "--nocapture",
                    "--test-threads=1",
                ])
                .env(ENV, name)
                .output()
                .unwrap();
            let stdout = String::from_utf8_lossy(&out.stdout);
            let line = stdout
                .lines()
                .find_map(|l| l.find("kernel digest").map(|at| &l[at..]))
                .unwrap_or_else(|| panic!("no digest from the {name} run: {stdout}"));
            assert_eq!(
                line,
                format!("kernel digest {here:016x} at {name}"),
                "the {name} kernels differ from the {} ones",
                detected().name()
            );
        }
    }
}
