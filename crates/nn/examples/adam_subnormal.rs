//! Time of one Adam step over SAC's ~216k parameters (two 23→256→256→1 critics and an
//! actor) when the moments are ordinary and when they are subnormal, as a dead ReLU
//! unit's become: `cargo run --release -p probrl-nn --example adam_subnormal`.
use probrl_nn::{FlatOptimizer, FlatOptimizerKind};
use std::time::Instant;

fn main() {
    let n = 216_000;
    for (name, first, second, grad) in [
        ("ordinary moments", 1e-3f32, 1e-6f32, 1e-3f32),
        ("subnormal first moment, zero gradient", 1e-39, 1e-6, 0.0),
        ("subnormal second moment, zero gradient", 1e-3, 1e-40, 0.0),
        (
            "gradient 1e-21 (its square is subnormal)",
            1e-3,
            1e-6,
            1e-21,
        ),
    ] {
        let mut best = f64::INFINITY;
        for _ in 0..20 {
            let mut opt = FlatOptimizer::new(FlatOptimizerKind::ADAM, 3e-4, None, n);
            opt.set_state(1000, &vec![first; n], &vec![second; n])
                .expect("state of n parameters");
            let mut params = vec![0.01f32; n];
            let mut g = vec![grad; n];
            let start = Instant::now();
            opt.step(&mut params, &mut g);
            best = best.min(start.elapsed().as_secs_f64());
            std::hint::black_box(&params);
        }
        println!("{name}: {:.3} ms per step", best * 1e3);
    }
}
