//! Categorical distributions over logits, and the analytic gradients used as ground truth.
//!
//! Logit matrices are row-major `dims × categories` slices: `logits[k * C + c]` is φ_kc.

use crate::error::{EstimatorError, check_finite, check_logits};

/// Numerically stable softmax σ(φ) of one row.
pub fn softmax(logits: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; logits.len()];
    softmax_into(logits, &mut out);
    out
}

/// Softmax of `logits` written into `out` (same length).
pub fn softmax_into(logits: &[f64], out: &mut [f64]) {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut sum = 0.0;
    for (o, &l) in out.iter_mut().zip(logits) {
        *o = (l - max).exp();
        sum += *o;
    }
    let inv = 1.0 / sum;
    out.iter_mut().for_each(|o| *o *= inv);
}

/// log σ(φ) into `log_probs` and σ(φ) = exp(log σ(φ)) into `probs` (both resized to
/// the row): what a policy's log-probabilities, entropy and their gradients need, with
/// p and log p consistent to the last bit.
pub fn log_softmax_into(logits: &[f64], probs: &mut Vec<f64>, log_probs: &mut Vec<f64>) {
    let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let log_z = max + logits.iter().map(|&l| (l - max).exp()).sum::<f64>().ln();
    log_probs.clear();
    log_probs.extend(logits.iter().map(|&l| l - log_z));
    probs.clear();
    probs.extend(log_probs.iter().map(|&l| l.exp()));
}

/// The category of `probs` whose cumulative probability first exceeds `u` ∈ [0, 1)
/// (inverse-CDF sampling; the last category if rounding leaves the sum below `u`).
pub fn sample_from_probs(probs: &[f64], u: f64) -> usize {
    let mut cumulative = 0.0;
    for (i, p) in probs.iter().enumerate() {
        cumulative += p;
        if u < cumulative {
            return i;
        }
    }
    probs.len() - 1
}

/// The running sums of `probs` (the cumulative distribution), as [`sample_from_probs`]
/// forms them, for drawing many samples from one distribution with
/// [`sample_from_cumulative`].
pub fn cumulative_into(probs: &[f64], out: &mut [f64]) {
    let mut cumulative = 0.0;
    for (o, p) in out.iter_mut().zip(probs) {
        cumulative += p;
        *o = cumulative;
    }
}

/// [`sample_from_probs`] from the distribution's [`cumulative_into`] sums: the same
/// category for every `u` (NaN sums included), without re-adding the probabilities.
///
/// The first sum above `u` is found 64 sums at a time from a bit mask of `u < sum`
/// (branch-free within a block: a draw's position is random, so a scan that stops
/// there mispredicts about once per draw).
pub fn sample_from_cumulative(cumulative: &[f64], u: f64) -> usize {
    let last = cumulative.len().saturating_sub(1);
    let mut passed = 0;
    for block in cumulative.chunks(64) {
        let above = block
            .iter()
            .enumerate()
            .fold(0u64, |mask, (i, &c)| mask | (u64::from(u < c) << i));
        if above != 0 {
            return (passed + above.trailing_zeros() as usize).min(last);
        }
        passed += block.len();
    }
    passed.min(last)
}

/// Row-wise softmax of a `dims × categories` matrix.
pub fn softmax_rows(logits: &[f64], categories: usize) -> Vec<f64> {
    let mut out = vec![0.0; logits.len()];
    for (row, out_row) in logits
        .chunks_exact(categories)
        .zip(out.chunks_exact_mut(categories))
    {
        softmax_into(row, out_row);
    }
    out
}

/// Entropy (nats) of Cat(σ(φ)).
pub fn entropy(logits: &[f64]) -> f64 {
    softmax(logits)
        .iter()
        .filter(|&&p| p > 0.0)
        .map(|&p| -p * p.ln())
        .sum()
}

/// Expected reward Σ_c σ(φ)_c f(c) of a univariate categorical.
pub fn expected_reward(logits: &[f64], rewards: &[f64]) -> f64 {
    softmax(logits)
        .iter()
        .zip(rewards)
        .map(|(p, f)| p * f)
        .sum()
}

/// Score function ∇_φ ln q(z) = onehot(z) − σ(φ) for each row, given the action per row.
pub fn score_function(probs: &[f64], categories: usize, actions: &[usize]) -> Vec<f64> {
    let mut g: Vec<f64> = probs.iter().map(|p| -p).collect();
    for (k, &a) in actions.iter().enumerate() {
        g[k * categories + a] += 1.0;
    }
    g
}

/// The exact gradient of E[f(z)], z ~ Cat(σ(φ)), by eq. (2.3):
/// ∇_{φ_c} = σ(φ)_c (f(c) − E\[f\]).
pub fn true_gradient(logits: &[f64], rewards: &[f64]) -> Result<Vec<f64>, EstimatorError> {
    check_logits(logits, logits.len())?;
    if rewards.len() != logits.len() {
        return Err(EstimatorError::Shape(format!(
            "{} rewards for {} categories",
            rewards.len(),
            logits.len()
        )));
    }
    check_finite("rewards", rewards)?;
    let p = softmax(logits);
    let mean: f64 = p.iter().zip(rewards).map(|(p, f)| p * f).sum();
    Ok(p.iter().zip(rewards).map(|(p, f)| p * (f - mean)).collect())
}

/// Largest number of configurations [`true_gradient_multivariate`] will enumerate.
pub const MAX_ENUMERATION: usize = 1 << 22;

/// The exact gradient of E[f(z)] for z ~ Π_k Cat(σ(φ_k)) by enumerating all C^K vectors:
/// ∇_{φ_kc} = Σ_z q(z) f(z) (1[z_k = c] − σ(φ_k)_c). Only for small C^K.
pub fn true_gradient_multivariate(
    logits: &[f64],
    categories: usize,
    mut f: impl FnMut(&[usize]) -> f64,
) -> Result<Vec<f64>, EstimatorError> {
    let dims = check_logits(logits, categories)?;
    let total = (categories as f64).powi(dims as i32);
    if total > MAX_ENUMERATION as f64 {
        return Err(EstimatorError::Invalid(format!(
            "enumerating {categories}^{dims} configurations is too many"
        )));
    }
    let probs = softmax_rows(logits, categories);
    let mut grad = vec![0.0; logits.len()];
    let mut z = vec![0usize; dims];
    loop {
        let q: f64 = z
            .iter()
            .enumerate()
            .map(|(k, &c)| probs[k * categories + c])
            .product();
        let fz = f(&z);
        if !fz.is_finite() {
            return Err(EstimatorError::NonFinite {
                what: "reward",
                index: 0,
                value: fz,
            });
        }
        let w = q * fz;
        for k in 0..dims {
            for c in 0..categories {
                let indicator = if z[k] == c { 1.0 } else { 0.0 };
                grad[k * categories + c] += w * (indicator - probs[k * categories + c]);
            }
        }
        // Odometer increment over {0..C}^K.
        let mut k = 0;
        loop {
            if k == dims {
                return Ok(grad);
            }
            z[k] += 1;
            if z[k] < categories {
                break;
            }
            z[k] = 0;
            k += 1;
        }
    }
}

/// Index of the smallest value, the lowest index among ties.
#[inline]
pub fn argmin(values: &[f64]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate().skip(1) {
        if v < values[best] {
            best = i;
        }
    }
    best
}

/// Index of the largest value, the lowest index among ties.
#[inline]
pub fn argmax(values: &[f64]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate().skip(1) {
        if v > values[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_from_the_cumulative_sums_equals_sample_from_probs() {
        let mut rng = crate::Rng::new(11);
        let nan = [0.2, f64::NAN, 0.3];
        let zeros = [0.0, 0.5, 0.0, 0.5, 0.0];
        let short = [0.3, 0.3, 0.3];
        let random: Vec<f64> = {
            let w: Vec<f64> = (0..11).map(|_| rng.uniform()).collect();
            let total: f64 = w.iter().sum();
            w.iter().map(|v| v / total).collect()
        };
        // Not a distribution: sums that fall again (the first sum above u decides).
        let negative = [0.4, -0.3, 0.5, 0.2, -0.1, 0.3];
        // Longer than one 64-sum block, and C = 1,001 as in continuous CartPole.
        let long: Vec<Vec<f64>> = [150, 1001]
            .iter()
            .map(|&n| {
                let w: Vec<f64> = (0..n).map(|_| rng.uniform().powi(3)).collect();
                let total: f64 = w.iter().sum();
                w.iter().map(|v| v / total).collect()
            })
            .collect();
        for probs in [
            &nan[..],
            &zeros,
            &short,
            &random,
            &[1.0],
            &negative,
            &long[0],
            &long[1],
        ] {
            let mut cumulative = vec![0.0; probs.len()];
            cumulative_into(probs, &mut cumulative);
            let us = (0..2000).map(|_| rng.uniform());
            let edges = [0.0, 0.5, 0.9, 0.999_999_9, 1.0, 1.5, -0.5, f64::NAN];
            for u in us.chain(edges) {
                assert_eq!(
                    sample_from_cumulative(&cumulative, u),
                    sample_from_probs(probs, u),
                    "{probs:?} at {u}"
                );
            }
        }
    }

    #[test]
    fn true_gradient_matches_finite_differences() {
        let logits = [0.3, -1.2, 2.0, 0.0];
        let rewards = [1.0, -0.5, 0.25, 3.0];
        let g = true_gradient(&logits, &rewards).unwrap();
        let h = 1e-6;
        for c in 0..4 {
            let mut up = logits;
            up[c] += h;
            let mut down = logits;
            down[c] -= h;
            let fd =
                (expected_reward(&up, &rewards) - expected_reward(&down, &rewards)) / (2.0 * h);
            assert!((fd - g[c]).abs() < 1e-8, "c={c}: fd {fd} vs {}", g[c]);
        }
        assert!(g.iter().sum::<f64>().abs() < 1e-12); // Property V
    }

    #[test]
    fn multivariate_enumeration_agrees_with_univariate_for_one_dim() {
        let logits = [0.1, 0.7, -0.4];
        let rewards = [2.0, -1.0, 0.5];
        let a = true_gradient(&logits, &rewards).unwrap();
        let b = true_gradient_multivariate(&logits, 3, |z| rewards[z[0]]).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        assert_eq!(
            true_gradient(&[1.0], &[1.0]),
            Err(EstimatorError::TooFewCategories(1))
        );
        assert!(matches!(
            true_gradient(&[1.0, f64::NAN], &[1.0, 2.0]),
            Err(EstimatorError::NonFinite { .. })
        ));
        assert!(matches!(
            true_gradient(&[1.0, 2.0], &[1.0]),
            Err(EstimatorError::Shape(_))
        ));
    }
}
