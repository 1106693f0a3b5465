//! Monte Carlo study of one estimator on E[f(z)], z ~ Cat(σ(φ)) (`probrl grad`).

use probrl_estimators::error::{check_finite, check_logits};
use probrl_estimators::{EstimatorKind, EstimatorOptions, Rng, true_gradient};
use serde::Serialize;

use crate::ExperimentError;
use crate::estimator::UnivariateEstimator;

/// Mean and per-component variance of an estimator against the analytic gradient.
#[derive(Clone, Debug, Serialize)]
pub struct GradReport {
    /// Estimator name.
    pub estimator: String,
    /// Number of Monte Carlo samples.
    pub samples: usize,
    /// Seed used.
    pub seed: u64,
    /// Monte Carlo mean of the estimates (length C).
    pub mean: Vec<f64>,
    /// Sample variance of each component (length C).
    pub variance: Vec<f64>,
    /// Standard error of each mean component.
    pub standard_error: Vec<f64>,
    /// The analytic gradient, eq. (2.3).
    pub r#true: Vec<f64>,
    /// Largest |mean − true| in standard errors (0 where both agree exactly).
    pub max_abs_z: f64,
    /// Mean reward evaluations per estimate.
    pub mean_evaluations: f64,
}

/// Draws `samples` estimates of ∇_φ E\[f\] with `kind` and summarises them.
pub fn monte_carlo(
    kind: EstimatorKind,
    logits: &[f64],
    rewards: &[f64],
    samples: usize,
    seed: u64,
    options: EstimatorOptions,
) -> Result<GradReport, ExperimentError> {
    check_logits(logits, logits.len())?;
    check_finite("rewards", rewards)?;
    if samples == 0 {
        return Err(ExperimentError::Config(
            "--samples must be at least 1".into(),
        ));
    }
    let truth = true_gradient(logits, rewards)?;
    let c = logits.len();
    let mut rng = Rng::new(seed);
    let mut estimator = UnivariateEstimator::new(kind, c, options, &mut rng);
    let (mut mean, mut m2) = (vec![0.0; c], vec![0.0; c]);
    let mut evaluations = 0usize;
    for n in 1..=samples {
        let e = estimator.estimate(logits, rewards, true, &mut rng)?;
        evaluations += e.evaluations;
        for i in 0..c {
            let d = e.gradient[i] - mean[i];
            mean[i] += d / n as f64;
            m2[i] += d * (e.gradient[i] - mean[i]);
        }
    }
    let variance: Vec<f64> = m2
        .iter()
        .map(|s| {
            if samples > 1 {
                s / (samples - 1) as f64
            } else {
                0.0
            }
        })
        .collect();
    let standard_error: Vec<f64> = variance
        .iter()
        .map(|v| (v / samples as f64).sqrt())
        .collect();
    let max_abs_z = (0..c)
        .map(|i| {
            let err = (mean[i] - truth[i]).abs();
            if err <= 1e-12 * (1.0 + truth[i].abs()) {
                0.0
            } else if standard_error[i] == 0.0 {
                f64::INFINITY
            } else {
                err / standard_error[i]
            }
        })
        .fold(0.0, f64::max);
    Ok(GradReport {
        estimator: kind.name().to_string(),
        samples,
        seed,
        mean,
        variance,
        standard_error,
        r#true: truth,
        max_abs_z,
        mean_evaluations: evaluations as f64 / samples as f64,
    })
}
