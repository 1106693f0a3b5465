//! RELAX's unbiasedness while its control variate learns, and its errors.

use probrl_estimators::{Rng, true_gradient};
use probrl_nn::{Relax, RelaxConfig};

#[test]
fn relax_is_unbiased_while_its_control_variate_learns() {
    // Each estimate is unbiased given the current control variate, so the running mean
    // of the (martingale-difference) errors is centred; 5 standard errors as elsewhere.
    let mut rng = Rng::new(12);
    let logits = [0.5, -0.3, 1.0, 0.0];
    let rewards = [1.0, 2.5, -0.5, 0.75];
    let mut relax = Relax::new(1, 4, &RelaxConfig::default(), &mut rng);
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

#[test]
fn relax_rejects_logits_of_another_shape_and_non_finite_rewards() {
    let mut rng = Rng::new(1);
    let mut relax = Relax::new(2, 3, &RelaxConfig::default(), &mut rng);
    let e = relax.estimate(&[0.0; 4], |_| 0.0, &mut rng).unwrap_err();
    assert!(e.to_string().contains("3 categories"), "{e}");
    let e = relax.estimate(&[0.0; 9], |_| 0.0, &mut rng).unwrap_err();
    assert!(e.to_string().contains("2×3"), "{e}");
    assert!(relax.estimate(&[0.0; 6], |_| f64::NAN, &mut rng).is_err());
    let ok = relax
        .estimate(&[0.0; 6], |b| b.len() as f64, &mut rng)
        .unwrap();
    assert_eq!(ok.action.len(), 2);
}
