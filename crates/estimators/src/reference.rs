//! Reference implementations that follow the dissertation's text literally, kept to
//! prove the fast paths equal and to benchmark against.

use crate::swap::{DirichletNoise, SwapContext};

/// The univariate ARSM gradient (eq. 2.9) as App. A.2 computes it: the swap rule over
/// all C(C−1)/2 pairs, F_cj = f(z^{c⇌j}) for every pair, then
/// g_c = Σ_j (F_cj − F̄_·j)(1/C − π_j). O(C²) time and reward calls, O(C) memory.
pub fn arsm_gradient_dense(
    logits: &[f64],
    noise: &DirichletNoise,
    mut f: impl FnMut(usize) -> f64,
) -> Vec<f64> {
    let categories = logits.len();
    let ctx = SwapContext::new(noise.log_noise(0), logits);
    let inv = 1.0 / categories as f64;
    let weights: Vec<f64> = noise.probs(0).iter().map(|p| inv - p).collect();
    let mut row = vec![0.0; categories];
    let mut column = vec![0.0; categories];
    let f_true = f(ctx.true_action());
    for m in 0..categories {
        row[m] += f_true * weights[m];
        column[m] += f_true;
        for j in 0..m {
            let value = f(ctx.pseudo_action(m, j));
            row[m] += value * weights[j];
            row[j] += value * weights[m];
            column[m] += value;
            column[j] += value;
        }
    }
    let baseline: f64 = inv * column.iter().zip(&weights).map(|(c, w)| c * w).sum::<f64>();
    row.iter().map(|r| r - baseline).collect()
}
