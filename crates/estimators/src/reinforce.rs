//! Score-function estimators: REINFORCE (eq. 2.4) and REINFORCE with a leave-one-out
//! baseline (RLOO, Kool et al. 2019), for `K × C` categorical variables.

use crate::categorical::{argmax, score_function, softmax_rows};
use crate::error::{EstimatorError, check_finite, check_logits};
use crate::rng::Rng;

/// Samples z_k ~ Cat(σ(φ_k)) for each row by the Gumbel-max trick.
pub fn sample_actions(logits: &[f64], categories: usize, rng: &mut Rng) -> Vec<usize> {
    let mut perturbed = vec![0.0; categories];
    logits
        .chunks_exact(categories)
        .map(|row| {
            for (p, &l) in perturbed.iter_mut().zip(row) {
                *p = l + rng.gumbel();
            }
            argmax(&perturbed)
        })
        .collect()
}

/// REINFORCE: g_kc = f(z)(1[z_k = c] − σ(φ_k)_c).
pub fn reinforce_gradient(
    logits: &[f64],
    categories: usize,
    action: &[usize],
    reward: f64,
) -> Result<Vec<f64>, EstimatorError> {
    let dims = check_logits(logits, categories)?;
    if action.len() != dims {
        return Err(EstimatorError::Shape(format!(
            "action of length {} for {dims} dims",
            action.len()
        )));
    }
    check_finite("reward", &[reward])?;
    let probs = softmax_rows(logits, categories);
    let mut g = score_function(&probs, categories, action);
    g.iter_mut().for_each(|x| *x *= reward);
    Ok(g)
}

/// RLOO with n ≥ 2 samples: g = 1/(n−1) Σ_i (f(z_i) − f̄) ∇ ln q(z_i).
/// `actions` is flattened `n × K`.
pub fn rloo_gradient(
    logits: &[f64],
    categories: usize,
    actions: &[usize],
    rewards: &[f64],
) -> Result<Vec<f64>, EstimatorError> {
    let dims = check_logits(logits, categories)?;
    let n = rewards.len();
    if n < 2 {
        return Err(EstimatorError::Invalid(
            "RLOO needs at least 2 samples".into(),
        ));
    }
    if actions.len() != n * dims {
        return Err(EstimatorError::Shape(format!(
            "{} actions for {n} samples of {dims} dims",
            actions.len()
        )));
    }
    check_finite("rewards", rewards)?;
    let probs = softmax_rows(logits, categories);
    let mean = rewards.iter().sum::<f64>() / n as f64;
    let mut g = vec![0.0; logits.len()];
    let scale = 1.0 / (n - 1) as f64;
    for (action, &f) in actions.chunks_exact(dims).zip(rewards) {
        let centred = (f - mean) * scale;
        // (f − f̄) Σ_i ∇ln q(z_i) with ∇ln q = onehot − σ: the −σ parts cancel in total
        // because Σ_i (f_i − f̄) = 0, but keep them for exactness.
        for (k, &a) in action.iter().enumerate() {
            let row = &mut g[k * categories..(k + 1) * categories];
            row[a] += centred;
            for (x, p) in row
                .iter_mut()
                .zip(&probs[k * categories..(k + 1) * categories])
            {
                *x -= centred * p;
            }
        }
    }
    Ok(g)
}
