//! Times one training pass — forward, backward from ∂L/∂Y to ∂L/∂θ and ∂L/∂X — of a
//! 2×256 ReLU critic on each [`NetBackend`] compiled in, for SAC's minibatch (256 rows)
//! and for IDAC's J·K-sized batch (256 × 51 rows).
//!
//! `cargo run --release -p probrl-nn --example net_backends [-- cuda]` (the `cuda` /
//! `wgpu` backends need `--features cuda` / `--features wgpu`).

use std::time::Instant;

use probrl_estimators::Rng;
use probrl_nn::{DenseActivation, DenseMlp, Net, NetBackend, NetCache};

fn main() {
    let mut names = vec!["cpu".to_string(), "burn-cpu".to_string()];
    names.extend(std::env::args().skip(1));
    let (inputs, outputs) = (17 + 6, 1);
    println!("| backend | rows | forward+backward (ms) | rows/s |\n|---|---:|---:|---:|");
    for name in &names {
        let backend = match NetBackend::from_name(name) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("{name}: {e}");
                continue;
            }
        };
        for rows in [256usize, 256 * 51] {
            let mut rng = Rng::new(1);
            let dense = DenseMlp::new(
                &[inputs, 256, 256, outputs],
                DenseActivation::Relu,
                &mut rng,
            );
            let net = Net::on(dense, &backend);
            let x: Vec<f32> = (0..rows * inputs).map(|_| rng.normal() as f32).collect();
            let d: Vec<f32> = (0..rows * outputs).map(|_| rng.normal() as f32).collect();
            let mut grad = vec![0.0; net.params().len()];
            let mut cache = NetCache::default();
            let mut pass = || {
                net.forward(&x, rows, &mut cache);
                net.backward(&mut cache, &d, &mut grad);
                std::hint::black_box(net.input_gradient(&mut cache, &d));
            };
            pass();
            let reps = if rows > 256 { 5 } else { 50 };
            let start = Instant::now();
            for _ in 0..reps {
                pass();
            }
            let ms = start.elapsed().as_secs_f64() * 1e3 / reps as f64;
            println!(
                "| {name} | {rows} | {ms:.2} | {:.0} |",
                rows as f64 / (ms / 1e3)
            );
        }
    }
}
