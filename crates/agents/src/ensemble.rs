//! Critic ensembles: N networks on the same inputs, evaluated and trained side by side,
//! and the reductions the algorithms take over them with their backward passes — the
//! minimum (TD3's and SAC's clipped double Q, N = 2; REDQ-style ensembles for larger
//! N), the mean, and for distributional critics the sorted minimum of their sample
//! sets (IDAC's eq. 4.10). A twin critic is the ensemble of two.

use probrl_nn::{Net, NetCache};
use rayon::prelude::*;

use crate::error::TrainError;
use crate::networks::Learner;

/// How an ensemble's N values of a row become one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reduction {
    /// min_k Q_k (ties: the first critic).
    Min,
    /// (1/N) Σ_k Q_k.
    Mean,
}

/// Evaluates every net of `nets` on `x` (`batch × inputs`) into its cache, in
/// parallel. `caches` keep their buffers from one call to the next (a fresh cache
/// zeroes every layer).
///
/// # Panics
/// If `caches` has another length than `nets`.
pub fn forward_all(nets: &[&Net], x: &[f32], batch: usize, caches: &mut [NetCache]) {
    assert_eq!(nets.len(), caches.len(), "one cache per network");
    nets.par_iter()
        .zip(caches.par_iter_mut())
        .for_each(|(net, cache)| net.forward(x, batch, cache));
}

/// The reduction of one-output critics' values per row: `values[k][r]` is critic k's
/// value of row r.
///
/// # Panics
/// If `values` is empty or its rows differ in length.
pub fn reduce(values: &[&[f32]], reduction: Reduction) -> Vec<f32> {
    let (first, rest) = values.split_first().expect("an ensemble of at least one");
    assert!(
        rest.iter().all(|v| v.len() == first.len()),
        "critics' rows differ"
    );
    match reduction {
        Reduction::Min => {
            let mut out = first.to_vec();
            for v in rest {
                for (o, q) in out.iter_mut().zip(*v) {
                    *o = o.min(*q);
                }
            }
            out
        }
        Reduction::Mean => {
            let mut out = first.to_vec();
            for v in rest {
                for (o, q) in out.iter_mut().zip(*v) {
                    *o += q;
                }
            }
            let inv = 1.0 / values.len() as f32;
            out.iter_mut().for_each(|o| *o *= inv);
            out
        }
    }
}

/// The backward pass of [`reduce`]: given ∂L/∂(reduced value) per row, ∂L/∂Q_k per
/// critic and row — the minimum routes each row's derivative to its smallest critic
/// (the first on ties), the mean spreads it as 1/N.
pub fn reduce_backward(
    values: &[&[f32]],
    reduction: Reduction,
    d_reduced: &[f32],
) -> Vec<Vec<f32>> {
    let n = values.len();
    let mut d = vec![vec![0.0f32; d_reduced.len()]; n];
    match reduction {
        Reduction::Min => {
            for (r, &g) in d_reduced.iter().enumerate() {
                let mut best = 0;
                for k in 1..n {
                    if values[k][r] < values[best][r] {
                        best = k;
                    }
                }
                d[best][r] = g;
            }
        }
        Reduction::Mean => {
            let inv = 1.0 / n as f32;
            for dk in &mut d {
                for (o, &g) in dk.iter_mut().zip(d_reduced) {
                    *o = g * inv;
                }
            }
        }
    }
    d
}

/// min_k Q_k(x) per row over target (or online) networks: the clipped double Q of
/// TD3 and SAC for N = 2.
pub fn min_of(nets: &[&Net], x: &[f32], batch: usize, caches: &mut [NetCache]) -> Vec<f32> {
    forward_all(nets, x, batch, caches);
    let values: Vec<&[f32]> = caches.iter().map(|c| c.output()).collect();
    reduce(&values, Reduction::Min)
}

/// The gradients of an ensemble's regression step and what it measured.
#[derive(Clone, Debug)]
pub struct CriticStep {
    /// ∂J/∂θ_k of each critic.
    pub gradients: Vec<Vec<f32>>,
    /// mean (Q_k(x) − y)² of each critic.
    pub mse: Vec<f64>,
    /// mean Q_1(x).
    pub q1_mean: f64,
}

/// The gradients of J = weight · Σ_k mean_r (Q_k(x_r) − y_r)² for every critic on the
/// same inputs `x` (`batch × inputs`): ∂J/∂Q_k(x_r) = 2·weight·(Q_k − y_r)/B, the
/// critics in parallel. SAC weighs ½ (Stable-Baselines3's `0.5 · Σ mse`), TD3 1.
pub fn regression_gradients(
    critics: &mut [Learner],
    x: &[f32],
    y: &[f32],
    weight: f32,
) -> Result<CriticStep, TrainError> {
    let b = y.len();
    let scale = 2.0 * weight / b as f32;
    let step = |critic: &mut Learner| -> Result<(Vec<f32>, f64, f64), TrainError> {
        let q = critic.forward_f32(x, b);
        let mean = q.iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
        let mse = q
            .iter()
            .zip(y)
            .map(|(q, y)| f64::from(q - y).powi(2))
            .sum::<f64>()
            / b as f64;
        let d_q: Vec<f32> = q.iter().zip(y).map(|(q, y)| scale * (q - y)).collect();
        Ok((critic.gradient(&d_q)?, mse, mean))
    };
    let results: Vec<_> = critics.par_iter_mut().map(step).collect();
    let mut out = CriticStep {
        gradients: Vec::with_capacity(results.len()),
        mse: Vec::with_capacity(results.len()),
        q1_mean: f64::NAN,
    };
    for (k, result) in results.into_iter().enumerate() {
        let (gradient, mse, mean) = result?;
        if k == 0 {
            out.q1_mean = mean;
        }
        out.gradients.push(gradient);
        out.mse.push(mse);
    }
    Ok(out)
}

/// Applies each critic's gradient (the optimiser steps in parallel).
///
/// # Panics
/// If there is not one gradient per critic.
pub fn apply_all(critics: &mut [Learner], gradients: Vec<Vec<f32>>) {
    assert_eq!(critics.len(), gradients.len(), "one gradient per critic");
    critics
        .par_iter_mut()
        .zip(gradients)
        .for_each(|(critic, gradient)| critic.apply(gradient));
}

#[cfg(test)]
mod tests {
    use super::*;
    use probrl_nn::gradcheck::{assert_agrees, central_difference};

    #[test]
    fn min_and_mean_and_their_backward_passes() {
        let q = [[1.0f32, 5.0, 2.0], [3.0, 4.0, 2.0], [0.5, 6.0, 7.0]];
        let values: Vec<&[f32]> = q.iter().map(|v| &v[..]).collect();
        assert_eq!(reduce(&values, Reduction::Min), vec![0.5, 4.0, 2.0]);
        assert_eq!(reduce(&values[..2], Reduction::Min), vec![1.0, 4.0, 2.0]);
        let mean = reduce(&values, Reduction::Mean);
        for (m, want) in mean.iter().zip([4.5f32 / 3.0, 5.0, 11.0 / 3.0]) {
            assert!((m - want).abs() < 1e-6);
        }
        // The minimum's derivative goes to the smallest critic, ties to the first.
        let d = reduce_backward(&values, Reduction::Min, &[1.0, 2.0, 3.0]);
        assert_eq!(
            d,
            vec![
                vec![0.0, 0.0, 3.0],
                vec![0.0, 2.0, 0.0],
                vec![1.0, 0.0, 0.0]
            ]
        );
        let d = reduce_backward(&values, Reduction::Mean, &[3.0, 3.0, 3.0]);
        assert!(d.iter().flatten().all(|&g| (g - 1.0).abs() < 1e-6));
    }

    #[test]
    fn the_backward_passes_match_finite_differences() {
        let q = [[0.3f32, -1.2], [0.9, -0.4], [0.1, 0.2]];
        for reduction in [Reduction::Min, Reduction::Mean] {
            let values: Vec<&[f32]> = q.iter().map(|v| &v[..]).collect();
            let d = reduce_backward(&values, reduction, &[1.0, 1.0]);
            for k in 0..3 {
                for r in 0..2 {
                    let total = |delta: f64| {
                        let mut shifted = q;
                        shifted[k][r] += delta as f32;
                        let values: Vec<&[f32]> = shifted.iter().map(|v| &v[..]).collect();
                        f64::from(reduce(&values, reduction).iter().sum::<f32>())
                    };
                    let fd = central_difference(total, 1e-3);
                    let what = format!("{reduction:?} Q_{k}[{r}]");
                    assert_agrees(&what, fd, f64::from(d[k][r]), 0.0, 1e-2);
                }
            }
        }
    }
}
