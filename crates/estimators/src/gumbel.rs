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

/// ReinMax (Liu et al. 2023, Algorithm 1): a second-order straight-through gradient.
/// The forward pass uses the hard sample D ~ Cat(σ(φ_k)) (`hard`); with
/// π₀ = softmax(φ_k), π₁ = (D + softmax(φ_k/τ))/2 and π₂ = 2π₁ − π₀/2, where π₁ enters
/// as softmax(stop_grad(ln π₁ − φ) + φ), the gradient is ∂π₂/∂φ applied to ∂f/∂D:
/// 2(π₁ ⊙ g − π₁ (π₁·g)) − ½(π₀ ⊙ g − π₀ (π₀·g)) per dimension, g = ∂f/∂D_k.
pub fn reinmax_backward(
    logits: &[f64],
    categories: usize,
    hard: &[usize],
    temperature: f64,
    grad_hard: &[f64],
) -> Result<Vec<f64>, EstimatorError> {
    let dims = check_logits(logits, categories)?;
    if hard.len() != dims || hard.iter().any(|&d| d >= categories) {
        return Err(EstimatorError::Shape(format!(
            "hard samples must be {dims} categories below {categories}"
        )));
    }
    if grad_hard.len() != logits.len() {
        return Err(EstimatorError::Shape(format!(
            "{} gradients for {} logits",
            grad_hard.len(),
            logits.len()
        )));
    }
    if !(temperature > 0.0 && temperature.is_finite()) {
        return Err(EstimatorError::Invalid(format!(
            "temperature must be positive, got {temperature}"
        )));
    }
    check_finite("gradient", grad_hard)?;
    let mut out = vec![0.0; logits.len()];
    let (mut p0, mut p1, mut scaled) = (
        vec![0.0; categories],
        vec![0.0; categories],
        vec![0.0; categories],
    );
    for k in 0..dims {
        let row = &logits[k * categories..(k + 1) * categories];
        let g = &grad_hard[k * categories..(k + 1) * categories];
        softmax_into(row, &mut p0);
        for (s, &l) in scaled.iter_mut().zip(row) {
            *s = l / temperature;
        }
        softmax_into(&scaled, &mut p1);
        for (c, p) in p1.iter_mut().enumerate() {
            *p = 0.5 * (*p + if c == hard[k] { 1.0 } else { 0.0 });
        }
        let dot1: f64 = p1.iter().zip(g).map(|(p, g)| p * g).sum();
        let dot0: f64 = p0.iter().zip(g).map(|(p, g)| p * g).sum();
        for c in 0..categories {
            out[k * categories + c] = 2.0 * p1[c] * (g[c] - dot1) - 0.5 * p0[c] * (g[c] - dot0);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ReinMax's surrogate S(φ) = Σ_c π₂_c(φ)·g_c with ln π₁ − φ held at the base point,
    /// as Algorithm 1 builds it for autodiff.
    fn surrogate(phi: &[f64], base: &[f64], hard: usize, tau: f64, g: &[f64]) -> f64 {
        let c = phi.len();
        let soft = |x: &[f64]| {
            let mut out = vec![0.0; x.len()];
            softmax_into(x, &mut out);
            out
        };
        let scaled: Vec<f64> = base.iter().map(|l| l / tau).collect();
        let p1_base: Vec<f64> = soft(&scaled)
            .iter()
            .enumerate()
            .map(|(i, p)| 0.5 * (p + if i == hard { 1.0 } else { 0.0 }))
            .collect();
        let shift: Vec<f64> = (0..c).map(|i| p1_base[i].ln() - base[i]).collect();
        let moved: Vec<f64> = (0..c).map(|i| shift[i] + phi[i]).collect();
        let p1 = soft(&moved);
        let p0 = soft(phi);
        (0..c).map(|i| (2.0 * p1[i] - 0.5 * p0[i]) * g[i]).sum()
    }

    #[test]
    fn reinmax_backward_is_the_gradient_of_algorithm_1s_surrogate() {
        let mut rng = crate::Rng::new(3);
        for trial in 0..50 {
            let c = 2 + trial % 6;
            let phi: Vec<f64> = (0..c).map(|_| 1.5 * rng.normal()).collect();
            let g: Vec<f64> = (0..c).map(|_| rng.normal()).collect();
            let hard = rng.below(c);
            let tau = 0.5 + rng.uniform();
            let ours = reinmax_backward(&phi, c, &[hard], tau, &g).unwrap();
            for i in 0..c {
                let h = 1e-6;
                let (mut up, mut down) = (phi.clone(), phi.clone());
                up[i] += h;
                down[i] -= h;
                let fd = (surrogate(&up, &phi, hard, tau, &g)
                    - surrogate(&down, &phi, hard, tau, &g))
                    / (2.0 * h);
                assert!(
                    (ours[i] - fd).abs() < 1e-7,
                    "trial {trial}, {i}: {} vs {fd}",
                    ours[i]
                );
            }
        }
    }

    #[test]
    fn reinmax_rejects_bad_input() {
        assert!(reinmax_backward(&[0.0, 1.0], 2, &[2], 1.0, &[0.0, 0.0]).is_err());
        assert!(reinmax_backward(&[0.0, 1.0], 2, &[0], 0.0, &[0.0, 0.0]).is_err());
        assert!(reinmax_backward(&[0.0, 1.0], 2, &[0], 1.0, &[0.0]).is_err());
    }
}
