//! GFLOP/s of `nn::gemm::matmul` on the shapes of a 2×256 MLP at batch 256.
use probrl_nn::gemm::{MatRef, matmul};
use std::time::Instant;

fn main() {
    let (b, n) = (256usize, 256usize);
    let x: Vec<f32> = (0..b * n).map(|i| (i % 7) as f32 * 0.1).collect();
    let w: Vec<f32> = (0..n * n).map(|i| (i % 5) as f32 * 0.01).collect();
    let mut out = vec![0.0f32; b * n];
    for (name, f) in [
        ("forward  X·W", 0),
        ("weights  Xᵀ·D", 1),
        ("delta    D·Wᵀ", 2),
    ] {
        let reps = 400;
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
                    &mut out,
                    true,
                    MatRef::row_major(&x, b, n).t(),
                    MatRef::row_major(&w, n, n),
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
}
