//! Checks of the nn layer: tangents against finite differences, the surrogate loss,
//! checkpoints, determinism, and RELAX's unbiasedness.

use probrl_estimators::{Rng, true_gradient};
use probrl_nn::device::default_device;
use probrl_nn::mlp::{Activation, MlpConfig};
use probrl_nn::tensor::{matrix, to_f64};
use probrl_nn::{Relax, RelaxConfig, checkpoint, surrogate_loss};

#[test]
fn tangent_matches_finite_differences() {
    let device = default_device();
    for activation in [
        Activation::Tanh,
        Activation::Relu,
        Activation::LeakyRelu(0.2),
        Activation::Identity,
    ] {
        let mut rng = Rng::new(1);
        let net = MlpConfig::new(5, &[8, 6], 2)
            .with_activation(activation)
            .init(&mut rng, &device);
        let x: Vec<f64> = (0..5).map(|_| rng.normal()).collect();
        let d: Vec<f64> = (0..5).map(|_| rng.normal()).collect();
        let (_, jvp) =
            net.forward_with_tangent(matrix(&x, 1, 5, &device), matrix(&d, 1, 5, &device));
        let jvp = to_f64(jvp, "jvp").unwrap();
        let eps = 1e-2;
        let shifted = |s: f64| {
            let xs: Vec<f64> = x.iter().zip(&d).map(|(a, b)| a + s * b).collect();
            to_f64(net.forward(matrix(&xs, 1, 5, &device)), "y").unwrap()
        };
        let (up, down) = (shifted(eps), shifted(-eps));
        for i in 0..2 {
            let fd = (up[i] - down[i]) / (2.0 * eps);
            // f32 arithmetic and O(eps²) truncation (ReLU kinks are a.s. not crossed).
            assert!(
                (fd - jvp[i]).abs() < 2e-3 * (1.0 + fd.abs()),
                "{activation:?}: fd {fd} vs jvp {}",
                jvp[i]
            );
        }
    }
}

#[test]
fn surrogate_gradient_is_minus_the_estimate() {
    let device = default_device();
    let logits = matrix(&[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], 2, 3, &device).require_grad();
    let g = [1.0, -2.0, 0.5, 0.0, 3.0, -1.0];
    let grads = surrogate_loss(logits.clone(), &g, &device).backward();
    let got = to_f64(logits.grad(&grads).unwrap(), "grad").unwrap();
    for (a, b) in got.iter().zip(&g) {
        assert!((a + b).abs() < 1e-6);
    }
}

#[test]
fn same_seed_same_network_and_checkpoint_round_trip() {
    let device = default_device();
    let config = MlpConfig::new(4, &[10, 10], 3);
    let a = config.init(&mut Rng::new(5), &device);
    let b = config.init(&mut Rng::new(5), &device);
    let c = config.init(&mut Rng::new(6), &device);
    let x = matrix(&[0.5, -1.0, 2.0, 0.0], 1, 4, &device);
    let ya = to_f64(a.forward(x.clone()), "a").unwrap();
    assert_eq!(ya, to_f64(b.forward(x.clone()), "b").unwrap());
    assert_ne!(ya, to_f64(c.forward(x.clone()), "c").unwrap());
    let dir = std::env::temp_dir().join(format!("probrl-nn-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("mlp.bpk");
    checkpoint::save_atomic(a.clone(), &path).unwrap();
    let restored = checkpoint::load(c, &path).unwrap();
    assert_eq!(ya, to_f64(restored.forward(x), "restored").unwrap());
    assert!(checkpoint::load(b, &dir.join("missing.bpk")).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn relax_is_unbiased_while_its_control_variate_learns() {
    // Each estimate is unbiased given the current control variate, so the running mean
    // of the (martingale-difference) errors is centred; 5 standard errors as elsewhere.
    let device = default_device();
    let mut rng = Rng::new(12);
    let logits = [0.5, -0.3, 1.0, 0.0];
    let rewards = [1.0, 2.5, -0.5, 0.75];
    let mut relax = Relax::new(1, 4, &RelaxConfig::default(), &mut rng, &device);
    let n = 6_000;
    let mut sum = [0.0; 4];
    let mut sum_sq = [0.0; 4];
    for _ in 0..n {
        let e = relax
            .estimate(&logits, |b| rewards[b[0]], &mut rng)
            .unwrap();
        for c in 0..4 {
            sum[c] += e.gradient[c];
            sum_sq[c] += e.gradient[c] * e.gradient[c];
        }
    }
    let truth = true_gradient(&logits, &rewards).unwrap();
    for c in 0..4 {
        let mean = sum[c] / n as f64;
        let var = sum_sq[c] / n as f64 - mean * mean;
        let se = (var / n as f64).sqrt();
        assert!(
            (mean - truth[c]).abs() < 5.0 * se,
            "c={c}: mean {mean} truth {} se {se}",
            truth[c]
        );
    }
}
