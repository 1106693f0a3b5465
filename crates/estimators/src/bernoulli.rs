//! Gradients through K independent Bernoulli variables z_k ~ Bern(σ(φ_k)) — binary
//! masks such as contextual dropout's (Fan et al. 2021, which trains its masks with
//! ARM), the proposal masks of the dissertation's §5.2.1.
//!
//! - **ARM** (Yin & Zhou 2019; ARSM's binary case, Ch. 2): one u ~ U(0, 1)^K, the
//!   antithetic pair z¹ = 1[u > σ(−φ)] and z² = 1[u < σ(φ)], and
//!   g_k = (f(z¹) − f(z²))(u_k − ½), unbiased for ∇_φ E[f(z)]; two evaluations, and
//!   none at all (g = 0) where the pair coincides.
//! - **REINFORCE** and **RLOO** with the Bernoulli score ∇_φ ln q(z) = z − σ(φ).
//! - The **exact** gradient by enumerating the 2^K masks (K ≤ 20), for tests.
//!
//! As everywhere in this crate, nothing here calls the reward: a draw hands out the
//! masks to evaluate, and the gradient is assembled from their rewards.

use crate::error::{EstimatorError, check_finite};
use crate::rng::Rng;

/// σ(x) = 1 / (1 + e^(−x)), stable at both ends.
fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// Checks Bernoulli logits: at least one, all finite.
fn check_bernoulli_logits(logits: &[f64]) -> Result<usize, EstimatorError> {
    if logits.is_empty() {
        return Err(EstimatorError::Shape("no Bernoulli logits".into()));
    }
    check_finite("logits", logits)?;
    Ok(logits.len())
}

/// One ARM draw: the uniforms and the antithetic pair of masks they give.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmSample {
    uniforms: Vec<f64>,
    first: Vec<bool>,
    second: Vec<bool>,
}

impl ArmSample {
    /// Draws u ~ U(0, 1)^K with `rng` for logits φ (K of them).
    pub fn draw(logits: &[f64], rng: &mut Rng) -> Result<Self, EstimatorError> {
        let k = check_bernoulli_logits(logits)?;
        let u: Vec<f64> = (0..k).map(|_| rng.uniform()).collect();
        Self::from_uniforms(logits, &u)
    }

    /// The draw for given uniforms u ∈ [0, 1)^K.
    pub fn from_uniforms(logits: &[f64], uniforms: &[f64]) -> Result<Self, EstimatorError> {
        let k = check_bernoulli_logits(logits)?;
        if uniforms.len() != k {
            return Err(EstimatorError::Shape(format!(
                "{} uniforms for {k} logits",
                uniforms.len()
            )));
        }
        if let Some(i) = uniforms.iter().position(|u| !(0.0..1.0).contains(u)) {
            return Err(EstimatorError::Invalid(format!(
                "uniform [{i}] = {} is outside [0, 1)",
                uniforms[i]
            )));
        }
        let first = logits
            .iter()
            .zip(uniforms)
            .map(|(&phi, &u)| u > sigmoid(-phi))
            .collect();
        let second = logits
            .iter()
            .zip(uniforms)
            .map(|(&phi, &u)| u < sigmoid(phi))
            .collect();
        Ok(Self {
            uniforms: uniforms.to_vec(),
            first,
            second,
        })
    }

    /// z¹ = 1[u > σ(−φ)] (the mask of the antithetic uniforms 1 − u).
    pub fn first(&self) -> &[bool] {
        &self.first
    }

    /// z² = 1[u < σ(φ)] (a sample of the masks' distribution).
    pub fn second(&self) -> &[bool] {
        &self.second
    }

    /// Whether the pair coincides: then the gradient is zero and neither needs its
    /// reward (pass any finite numbers).
    pub fn is_degenerate(&self) -> bool {
        self.first == self.second
    }

    /// ARM's g_k = (f(z¹) − f(z²))(u_k − ½).
    pub fn gradient(&self, f_first: f64, f_second: f64) -> Result<Vec<f64>, EstimatorError> {
        check_finite("rewards", &[f_first, f_second])?;
        let diff = f_first - f_second;
        Ok(self.uniforms.iter().map(|&u| diff * (u - 0.5)).collect())
    }
}

/// The Bernoulli score ∇_φ ln q(z) = z − σ(φ).
pub fn bernoulli_score(logits: &[f64], mask: &[bool]) -> Result<Vec<f64>, EstimatorError> {
    let k = check_bernoulli_logits(logits)?;
    if mask.len() != k {
        return Err(EstimatorError::Shape(format!(
            "a mask of {} for {k} logits",
            mask.len()
        )));
    }
    Ok(logits
        .iter()
        .zip(mask)
        .map(|(&phi, &z)| f64::from(u8::from(z)) - sigmoid(phi))
        .collect())
}

/// Draws a mask z ~ Bern(σ(φ)) with `rng` (one uniform per entry).
pub fn sample_mask(logits: &[f64], rng: &mut Rng) -> Result<Vec<bool>, EstimatorError> {
    check_bernoulli_logits(logits)?;
    Ok(logits
        .iter()
        .map(|&phi| rng.uniform() < sigmoid(phi))
        .collect())
}

/// REINFORCE: g = f(z)(z − σ(φ)).
pub fn bernoulli_reinforce(
    logits: &[f64],
    mask: &[bool],
    reward: f64,
) -> Result<Vec<f64>, EstimatorError> {
    check_finite("reward", &[reward])?;
    let mut g = bernoulli_score(logits, mask)?;
    g.iter_mut().for_each(|x| *x *= reward);
    Ok(g)
}

/// RLOO with n ≥ 2 masks (`masks` flattened n × K): g = 1/(n−1) Σ_i (f(z_i) − f̄)(z_i − σ(φ)).
pub fn bernoulli_rloo(
    logits: &[f64],
    masks: &[bool],
    rewards: &[f64],
) -> Result<Vec<f64>, EstimatorError> {
    let k = check_bernoulli_logits(logits)?;
    let n = rewards.len();
    if n < 2 {
        return Err(EstimatorError::Invalid(
            "RLOO needs at least 2 samples".into(),
        ));
    }
    if masks.len() != n * k {
        return Err(EstimatorError::Shape(format!(
            "{} mask entries for {n} samples of {k}",
            masks.len()
        )));
    }
    check_finite("rewards", rewards)?;
    let mean = rewards.iter().sum::<f64>() / n as f64;
    let mut g = vec![0.0; k];
    for (mask, &f) in masks.chunks_exact(k).zip(rewards) {
        for (gk, s) in g.iter_mut().zip(bernoulli_score(logits, mask)?) {
            *gk += (f - mean) * s / (n - 1) as f64;
        }
    }
    Ok(g)
}

/// The exact ∇_φ E[f(z)] by enumeration, `rewards[m]` being f of the mask whose entry
/// k is bit k of m (2^K rewards, K ≤ 20).
pub fn bernoulli_true_gradient(
    logits: &[f64],
    rewards: &[f64],
) -> Result<Vec<f64>, EstimatorError> {
    let k = check_bernoulli_logits(logits)?;
    if k > 20 {
        return Err(EstimatorError::Invalid(format!(
            "enumerating 2^{k} masks: at most 20 logits"
        )));
    }
    if rewards.len() != 1 << k {
        return Err(EstimatorError::Shape(format!(
            "{} rewards for the 2^{k} masks",
            rewards.len()
        )));
    }
    check_finite("rewards", rewards)?;
    let p: Vec<f64> = logits.iter().map(|&phi| sigmoid(phi)).collect();
    let mut g = vec![0.0; k];
    for (m, &f) in rewards.iter().enumerate() {
        let mask: Vec<bool> = (0..k).map(|i| m >> i & 1 == 1).collect();
        let q: f64 = mask
            .iter()
            .zip(&p)
            .map(|(&z, &pk)| if z { pk } else { 1.0 - pk })
            .product();
        // ∂q/∂φ_k = q (z_k − p_k).
        for (i, gk) in g.iter_mut().enumerate() {
            *gk += f * q * (f64::from(u8::from(mask[i])) - p[i]);
        }
    }
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pair_follows_the_uniforms_and_its_gradient_is_arms() {
        let logits = [0.0, 2.0, -1.0];
        let s = ArmSample::from_uniforms(&logits, &[0.3, 0.5, 0.9]).unwrap();
        // σ(0) = 0.5, σ(2) = 0.881, σ(−1) = 0.269.
        assert_eq!(s.first(), &[false, true, true]);
        assert_eq!(s.second(), &[true, true, false]);
        assert!(!s.is_degenerate());
        let g = s.gradient(3.0, 1.0).unwrap();
        let expected = [2.0 * (0.3 - 0.5), 0.0, 2.0 * (0.9 - 0.5)];
        for (a, b) in g.iter().zip(expected) {
            assert!((a - b).abs() < 1e-15, "{a} {b}");
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(ArmSample::from_uniforms(&[], &[]).is_err());
        assert!(ArmSample::from_uniforms(&[f64::NAN], &[0.5]).is_err());
        assert!(ArmSample::from_uniforms(&[0.0], &[1.0]).is_err());
        assert!(ArmSample::from_uniforms(&[0.0, 1.0], &[0.5]).is_err());
        let s = ArmSample::from_uniforms(&[0.0], &[0.2]).unwrap();
        assert!(s.gradient(f64::INFINITY, 0.0).is_err());
        assert!(bernoulli_rloo(&[0.0], &[true], &[1.0]).is_err());
        assert!(bernoulli_rloo(&[0.0], &[true], &[1.0, 2.0]).is_err());
        assert!(bernoulli_true_gradient(&[0.0; 2], &[1.0; 3]).is_err());
        assert!(bernoulli_true_gradient(&[0.0; 21], &[]).is_err());
    }

    #[test]
    fn the_exact_gradient_matches_finite_differences() {
        let logits = [0.4, -1.3, 2.2];
        let rewards: Vec<f64> = (0..8)
            .map(|m| (m as f64 * 1.7).sin() * 3.0 + m as f64)
            .collect();
        let value = |l: &[f64]| -> f64 {
            let p: Vec<f64> = l.iter().map(|&x| sigmoid(x)).collect();
            (0..8)
                .map(|m| {
                    let q: f64 = (0..3)
                        .map(|i| if m >> i & 1 == 1 { p[i] } else { 1.0 - p[i] })
                        .product();
                    q * rewards[m]
                })
                .sum()
        };
        let g = bernoulli_true_gradient(&logits, &rewards).unwrap();
        for i in 0..3 {
            let h = 1e-6;
            let (mut up, mut down) = (logits, logits);
            up[i] += h;
            down[i] -= h;
            let fd = (value(&up) - value(&down)) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-8, "{i}: {fd} vs {}", g[i]);
        }
    }
}
