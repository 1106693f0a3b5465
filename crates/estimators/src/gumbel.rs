//! Gumbel-Softmax (Jang et al. 2017; Maddison et al. 2017) and its straight-through
//! variant: biased, reparameterised gradients through a continuous relaxation.
//!
//! y_k = softmax((φ_k + G_k)/τ). The caller differentiates its relaxed objective f̃ with
//! respect to y (`grad_soft`), and [`relaxed_backward`] chains it to the logits. The
//! straight-through estimator evaluates f at the hard sample onehot(argmax y) in the
//! forward pass and uses the same backward pass.

use crate::categorical::{argmax, softmax_into};
use crate::error::{EstimatorError, check_finite, check_logits};
use crate::rng::Rng;

/// A relaxed sample: the soft simplex points and the hard argmax per dimension.
#[derive(Clone, Debug, PartialEq)]
pub struct RelaxedSample {
    /// Temperature τ used.
    pub temperature: f64,
    /// y, `K × C`.
    pub soft: Vec<f64>,
    /// argmax_c y_kc per dimension, distributed exactly as Cat(σ(φ_k)).
    pub hard: Vec<usize>,
}

/// Draws a Gumbel-Softmax sample at temperature τ > 0.
pub fn relaxed_sample(
    logits: &[f64],
    categories: usize,
    temperature: f64,
    rng: &mut Rng,
) -> Result<RelaxedSample, EstimatorError> {
    check_logits(logits, categories)?;
    if !(temperature > 0.0 && temperature.is_finite()) {
        return Err(EstimatorError::Invalid(format!(
            "temperature must be positive, got {temperature}"
        )));
    }
    let mut perturbed = vec![0.0; categories];
    let mut soft = vec![0.0; logits.len()];
    let mut hard = Vec::with_capacity(logits.len() / categories);
    for (row, out) in logits
        .chunks_exact(categories)
        .zip(soft.chunks_exact_mut(categories))
    {
        for (p, &l) in perturbed.iter_mut().zip(row) {
            *p = (l + rng.gumbel()) / temperature;
        }
        hard.push(argmax(&perturbed));
        softmax_into(&perturbed, out);
    }
    Ok(RelaxedSample {
        temperature,
        soft,
        hard,
    })
}

/// Chains ∂f̃/∂y to the logits: ∂f̃/∂φ_kc = (1/τ) y_kc (∂f̃/∂y_kc − Σ_i y_ki ∂f̃/∂y_ki).
pub fn relaxed_backward(
    sample: &RelaxedSample,
    categories: usize,
    grad_soft: &[f64],
) -> Result<Vec<f64>, EstimatorError> {
    if grad_soft.len() != sample.soft.len() {
        return Err(EstimatorError::Shape(format!(
            "{} soft gradients for {} soft values",
            grad_soft.len(),
            sample.soft.len()
        )));
    }
    check_finite("soft gradient", grad_soft)?;
    let inv_t = 1.0 / sample.temperature;
    let mut g = vec![0.0; grad_soft.len()];
    for ((y, dy), out) in sample
        .soft
        .chunks_exact(categories)
        .zip(grad_soft.chunks_exact(categories))
        .zip(g.chunks_exact_mut(categories))
    {
        let dot: f64 = y.iter().zip(dy).map(|(a, b)| a * b).sum();
        for ((o, &yc), &dyc) in out.iter_mut().zip(y).zip(dy) {
            *o = inv_t * yc * (dyc - dot);
        }
    }
    Ok(g)
}
