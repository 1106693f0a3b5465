//! GFLOP/s of `nn::gemm::matmul` on the shapes of a 2×256 MLP's hidden layer, at the
//! batch given as the first argument (default 256; IDAC's critic at M = 256, J = 51 sees
//! 13,056 rows). `RAYON_NUM_THREADS` sets the threads.
use probrl_nn::gemm::{MatRef, matmul};
use std::time::Instant;

fn main() {
    let b: usize = std::env::args()
        .nth(1)
        .map_or(256, |a| a.parse().expect("batch: a positive integer"));
    let n = 256usize;
    let x: Vec<f32> = (0..b * n).map(|i| (i % 7) as f32 * 0.1).collect();
    let w: Vec<f32> = (0..n * n).map(|i| (i % 5) as f32 * 0.01).collect();
    let mut out = vec![0.0f32; b * n];
    let mut grad = vec![0.0f32; n * n];
    for (name, f) in [
        ("forward  X·W", 0),
        ("weights  Xᵀ·D", 1),
        ("delta    D·Wᵀ", 2),
    ] {
        let reps = (400 * 256 / b).max(5);
        let t = Instant::now();
        for _ in 0..reps {
            match f {
                0 => matmul(
                    &mut out,
                    false,
                    MatRef::row_major(&x, b, n),
                    MatRef::row_major(&w, n, n),
                ),
                1 => matmul(
                    &mut grad,
                    true,
                    MatRef::row_major(&x, b, n).t(),
                    MatRef::row_major(&out, b, n),
                ),
                _ => matmul(
                    &mut out,
                    false,
                    MatRef::row_major(&x, b, n),
                    MatRef::row_major(&w, n, n).t(),
                ),
            }
        }
        let secs = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "{name}: {:.1} µs, {:.1} GFLOP/s",
            secs * 1e6,
            2.0 * (b * n * n) as f64 / secs / 1e9
        );
    }
    let peak = fma_peak();
    println!("FMA peak (one core, 12 independent 8-lane chains): {peak:.1} GFLOP/s");
}

/// GFLOP/s of this core's fused multiply-adds when nothing waits on memory: twelve
/// independent 8-lane FMA chains (enough to hide the latency of two FMA units).
fn fma_peak() -> f64 {
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        // SAFETY: the features the function needs were detected just above.
        #[allow(unsafe_code)]
        return unsafe { fma_chains() };
    }
    f64::NAN
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fma_chains() -> f64 {
    use std::arch::x86_64::*;
    const CHAINS: usize = 12;
    let iters = 20_000_000usize;
    let a = _mm256_set1_ps(0.999_999);
    let b = _mm256_set1_ps(1e-7);
    let mut acc = [_mm256_set1_ps(1.0); CHAINS];
    let t = Instant::now();
    for _ in 0..iters {
        for c in acc.iter_mut() {
            *c = _mm256_fmadd_ps(*c, a, b);
        }
    }
    let secs = t.elapsed().as_secs_f64();
    let mut sink = [0f32; 8];
    for c in acc {
        let mut lanes = [0f32; 8];
        // SAFETY: `lanes` holds the 8 floats the unaligned store writes.
        #[allow(unsafe_code)]
        unsafe {
            _mm256_storeu_ps(lanes.as_mut_ptr(), c)
        };
        for (s, l) in sink.iter_mut().zip(lanes) {
            *s += l;
        }
    }
    std::hint::black_box(sink);
    (iters * CHAINS * 8 * 2) as f64 / secs / 1e9
}
