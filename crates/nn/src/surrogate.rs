//! The surrogate trick: a loss whose parameter gradient is the estimator's gradient.
//!
//! An estimator gives g ≈ ∇_φ E[f] for logits φ = T_θ(x). Back-propagating
//! `−Σ stop_gradient(g) ⊙ φ` yields −Σ g ∂φ/∂θ, so minimising it ascends E[f]
//! (Algorithm 2, line 28).

use burn::tensor::{Device, Tensor};

use crate::tensor::matrix;

/// `−Σ_ij g_ij φ_ij` for logits `[rows, cols]` and a row-major gradient of the same size.
/// Minimise it to follow the gradient *ascent* direction g.
pub fn surrogate_loss(logits: Tensor<2>, gradient: &[f64], device: &Device) -> Tensor<1> {
    let [rows, cols] = logits.dims();
    let g = matrix(gradient, rows, cols, device);
    logits.mul(g).sum().neg()
}
