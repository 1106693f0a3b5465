//! Action distributions with their log-probabilities and hand-written derivatives
//! (checked against finite differences in the tests below).
//!
//! [`SquashedGaussian`]: a = tanh(u), u = μ + σ·ε, ε ~ N(0, I), the policy of SAC
//! (Haarnoja et al. 2018, App. C) and of IDAC's actor. With a per-dimension
//! log σ clamped to [`LOG_STD_MIN`, `LOG_STD_MAX`] as Stable-Baselines3 does,
//!
//! log π(a|s) = Σ_i [−ε_i²/2 − log σ_i − ln(2π)/2 − log(1 − tanh² u_i)],
//!
//! and log(1 − tanh² u) = 2(ln 2 − u − softplus(−2u)) is evaluated in that stable form.
//! Under the reparameterisation (ε fixed) ∂ log π/∂u_i = 2a_i and ∂ log π/∂log σ_i
//! = −1 + 2a_i σ_i ε_i.

use rayon::prelude::*;

/// Lower clamp of log σ (Stable-Baselines3's `LOG_STD_MIN`).
pub const LOG_STD_MIN: f32 = -20.0;
/// Upper clamp of log σ (Stable-Baselines3's `LOG_STD_MAX`).
pub const LOG_STD_MAX: f32 = 2.0;

/// ln(2π)/2, the Gaussian log-density's constant.
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

fn softplus(x: f64) -> f64 {
    if x > 0.0 {
        x + (-x).exp().ln_1p()
    } else {
        x.exp().ln_1p()
    }
}

/// log(1 − tanh² u) in the stable form 2(ln 2 − u − softplus(−2u)): the change of
/// variables of a tanh-squashed action.
pub fn log_one_minus_tanh2(u: f64) -> f64 {
    2.0 * (std::f64::consts::LN_2 - u - softplus(-2.0 * u))
}

/// How log π(a|s) accounts for the squashing a = tanh(u).
/// SAC takes `Sb3` by default; IDAC keeps `Exact` (the enum's default).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SquashCorrection {
    /// −Σ log(1 − tanh² u), exactly (Haarnoja et al. 2018, App. C), in the stable form
    /// of [`log_one_minus_tanh2`]: the penalty grows with |u| without bound.
    #[default]
    Exact,
    /// −Σ log(1 − a² + 10⁻⁶), as Stable-Baselines3 and CleanRL compute it: capped at
    /// ln 10⁶ ≈ 13.8 per dimension, so a saturated action costs no more entropy.
    Sb3,
}

/// The ε of [`SquashCorrection::Sb3`].
const SB3_EPSILON: f64 = 1e-6;

/// `n` standard normals as `f32` into `out`.
pub fn standard_normals(rng: &mut probrl_estimators::Rng, n: usize, out: &mut Vec<f32>) {
    out.clear();
    if n < PARALLEL_NORMALS {
        out.extend((0..n).map(|_| rng.normal() as f32));
        return;
    }
    // The words in draw order, then the transform (logarithm and cosine) in parallel.
    let words: Vec<u64> = (0..2 * n).map(|_| rng.next_u64()).collect();
    out.par_extend(
        words
            .par_chunks_exact(2)
            .map(|w| probrl_rng::normal_from_bits(w[0], w[1]) as f32),
    );
}

/// Batches from this many rows are processed on the rayon pool; row by row, so the
/// results do not depend on it.
const PARALLEL_ROWS: usize = 4096;

/// [`standard_normals`] transforms this many values or more on the rayon pool (SAC's
/// and TD3's 256 × 6 noise per step; a normal costs a logarithm and a cosine).
const PARALLEL_NORMALS: usize = 1024;

/// Reparameterised samples of a batch of tanh-squashed diagonal Gaussians, kept for
/// the backward pass.
#[derive(Clone, Debug, Default)]
pub struct SquashedGaussian {
    dims: usize,
    /// Actions a = tanh(u), `batch × dims`, in [−1, 1].
    pub actions: Vec<f32>,
    /// log π(a|s) per row.
    pub log_probs: Vec<f32>,
    /// σ·ε per element (∂u/∂log σ).
    sigma_eps: Vec<f32>,
    /// Whether log σ was inside the clamp (its derivative passes).
    inside: Vec<bool>,
    /// The squashing term of log π.
    correction: SquashCorrection,
}

impl SquashedGaussian {
    /// Samples from network outputs `params` (`batch × 2·dims`: μ then raw log σ per
    /// row) with standard-normal `noise` (`batch × dims`), log π exact.
    pub fn sample(params: &[f32], noise: &[f32], dims: usize) -> Self {
        Self::sample_with(params, noise, dims, SquashCorrection::Exact)
    }

    /// [`SquashedGaussian::sample`] with the squashing term of log π per `correction`.
    pub fn sample_with(
        params: &[f32],
        noise: &[f32],
        dims: usize,
        correction: SquashCorrection,
    ) -> Self {
        let batch = noise.len() / dims;
        assert_eq!(
            params.len(),
            batch * 2 * dims,
            "params are not batch × 2·dims"
        );
        let mut out = Self {
            dims,
            actions: vec![0.0; batch * dims],
            log_probs: vec![0.0; batch],
            sigma_eps: vec![0.0; batch * dims],
            inside: vec![false; batch * dims],
            correction,
        };
        // Row by row (split over the rayon pool for large batches): the same values.
        let Self {
            actions,
            log_probs,
            sigma_eps,
            inside,
            ..
        } = &mut out;
        params
            .par_chunks_exact(2 * dims)
            .zip(noise.par_chunks_exact(dims))
            .zip(actions.par_chunks_exact_mut(dims))
            .zip(sigma_eps.par_chunks_exact_mut(dims))
            .zip(inside.par_chunks_exact_mut(dims))
            .zip(log_probs.par_iter_mut())
            // Pieces below this run on the calling thread, unsplit (SAC's batches).
            .with_min_len(PARALLEL_ROWS / 2)
            .for_each(|(((((row, eps), a), se), ins), lp)| {
                *lp = Self::sample_row(row, eps, a, se, ins, correction)
            });
        out
    }

    /// One row of [`SquashedGaussian::sample`]: writes its actions, σ·ε and clamp flags
    /// and returns log π(a|s).
    fn sample_row(
        row: &[f32],
        eps: &[f32],
        actions: &mut [f32],
        sigma_eps: &mut [f32],
        inside: &mut [bool],
        correction: SquashCorrection,
    ) -> f32 {
        let (mu, raw) = row.split_at(eps.len());
        let mut log_prob = 0.0f64;
        for i in 0..eps.len() {
            let log_std = raw[i].clamp(LOG_STD_MIN, LOG_STD_MAX);
            inside[i] = (LOG_STD_MIN..=LOG_STD_MAX).contains(&raw[i]);
            let std = f64::from(log_std).exp();
            let e = f64::from(eps[i]);
            let u = f64::from(mu[i]) + std * e;
            let a = u.tanh();
            let log_one_minus_a2 = match correction {
                SquashCorrection::Exact => log_one_minus_tanh2(u),
                SquashCorrection::Sb3 => (1.0 - a * a + SB3_EPSILON).ln(),
            };
            log_prob += -0.5 * e * e - f64::from(log_std) - HALF_LN_2PI - log_one_minus_a2;
            actions[i] = a as f32;
            sigma_eps[i] = (std * e) as f32;
        }
        log_prob as f32
    }

    /// a = tanh(u) for raw outputs `u` without a Gaussian around them (deterministic and
    /// implicit actors): no log-densities, and [`SquashedGaussian::backward`] does not
    /// apply.
    pub fn tanh_of(u: &[f32]) -> Self {
        Self {
            actions: u.iter().map(|u| u.tanh()).collect(),
            ..Self::default()
        }
    }

    /// The deterministic action tanh(μ) of each row of `params`.
    pub fn mode(params: &[f32], dims: usize) -> Vec<f32> {
        params
            .chunks_exact(2 * dims)
            .flat_map(|row| row[..dims].iter().map(|m| m.tanh()))
            .collect()
    }

    /// ∂L/∂params (`batch × 2·dims`) from ∂L/∂a (`batch × dims`) and ∂L/∂log π
    /// (`batch`), through the samples drawn by [`SquashedGaussian::sample`].
    pub fn backward(&self, d_actions: &[f32], d_log_probs: &[f32]) -> Vec<f32> {
        let dims = self.dims;
        let mut d = vec![0.0f32; self.log_probs.len() * 2 * dims];
        for (r, (d_row, &g_log_prob)) in d.chunks_exact_mut(2 * dims).zip(d_log_probs).enumerate() {
            for i in 0..dims {
                let k = r * dims + i;
                let a = self.actions[k];
                // ∂L/∂u = ∂L/∂a · (1 − a²) + ∂L/∂log π · ∂log π/∂u, where ∂log π/∂u
                // = 2a (exact) or 2a(1 − a²)/(1 − a² + ε) (SB3's capped term).
                let slope = 1.0 - a * a;
                let d_log_prob_du = match self.correction {
                    SquashCorrection::Exact => 2.0 * a,
                    SquashCorrection::Sb3 => 2.0 * a * slope / (slope + SB3_EPSILON as f32),
                };
                let d_u = d_actions[k] * slope + g_log_prob * d_log_prob_du;
                d_row[i] = d_u;
                d_row[dims + i] = if self.inside[k] {
                    d_u * self.sigma_eps[k] - g_log_prob
                } else {
                    0.0
                };
            }
        }
        d
    }
}

/// The buffers one action of a squashed-Gaussian actor needs (SAC's and TQC's), kept
/// between steps so that acting allocates nothing.
#[derive(Clone, Debug, Default)]
pub struct SquashedActing {
    obs32: Vec<f32>,
    out: Vec<f32>,
    scratch: [Vec<f32>; 2],
    noise: Vec<f32>,
}

impl SquashedActing {
    /// The action of `actor` (outputs μ and log σ of `act_dim` dimensions) at `obs`:
    /// tanh(μ) when `deterministic`, else tanh(μ + σε) with ε drawn from `rng`.
    pub fn act(
        &mut self,
        actor: &probrl_nn::Net,
        act_dim: usize,
        obs: &[f64],
        deterministic: bool,
        rng: &mut probrl_estimators::Rng,
        action: &mut [f32],
    ) -> Result<(), crate::error::TrainError> {
        self.obs32.clear();
        self.obs32.extend(obs.iter().map(|&v| v as f32));
        self.out.resize(2 * act_dim, 0.0);
        actor.forward_one(&self.obs32, &mut self.out, &mut self.scratch);
        if let Some(i) = self.out.iter().position(|v| !v.is_finite()) {
            return Err(crate::error::TrainError::NonFinite(format!(
                "actor output [{i}] = {}",
                self.out[i]
            )));
        }
        if deterministic {
            action.copy_from_slice(&SquashedGaussian::mode(&self.out, act_dim));
        } else {
            standard_normals(rng, act_dim, &mut self.noise);
            action.copy_from_slice(
                &SquashedGaussian::sample(&self.out, &self.noise, act_dim).actions,
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// L = Σ w_a·a + Σ w_l·log π, differentiated by central differences in f64 terms.
    fn loss(
        params: &[f32],
        noise: &[f32],
        dims: usize,
        (wa, wl): (&[f32], &[f32]),
        correction: SquashCorrection,
    ) -> f64 {
        let s = SquashedGaussian::sample_with(params, noise, dims, correction);
        let a: f64 = s
            .actions
            .iter()
            .zip(wa)
            .map(|(a, w)| f64::from(a * w))
            .sum();
        let l: f64 = s
            .log_probs
            .iter()
            .zip(wl)
            .map(|(l, w)| f64::from(l * w))
            .sum();
        a + l
    }

    #[test]
    fn backward_matches_finite_differences() {
        let dims = 3;
        let params = [
            0.3f32, -1.2, 0.05, -0.5, 0.4, -1.0, 1.5, 0.0, -0.7, 0.2, -25.0, 1.0,
        ];
        let noise = [0.7f32, -1.1, 0.3, -0.2, 1.9, -0.8];
        let wa = [0.5f32, -1.0, 2.0, 0.3, -0.4, 1.1];
        let wl = [0.8f32, -0.6];
        for correction in [SquashCorrection::Exact, SquashCorrection::Sb3] {
            let s = SquashedGaussian::sample_with(&params, &noise, dims, correction);
            let d = s.backward(&wa, &wl);
            let h = 1e-3f32;
            for k in 0..params.len() {
                let (mut plus, mut minus) = (params, params);
                plus[k] += h;
                minus[k] -= h;
                let fd = (loss(&plus, &noise, dims, (&wa, &wl), correction)
                    - loss(&minus, &noise, dims, (&wa, &wl), correction))
                    / (2.0 * f64::from(h));
                assert!(
                    (fd - f64::from(d[k])).abs() < 2e-3 * (1.0 + fd.abs()),
                    "{correction:?}, param {k}: finite difference {fd}, analytic {}",
                    d[k]
                );
            }
            // The clamped log σ (−25) passes no gradient.
            assert_eq!(d[2 * dims + dims + 1], 0.0);
        }
    }

    #[test]
    fn sb3_correction_caps_the_cost_of_a_saturated_action() {
        let log_prob = |mu: f32, correction| {
            SquashedGaussian::sample_with(&[mu, -1.0], &[0.5], 1, correction).log_probs[0]
        };
        // Exact: −log(1 − tanh² u) ≈ 2|u| − 2 ln 2 keeps growing; SB3's stops at ln 10⁶.
        let exact =
            log_prob(30.0, SquashCorrection::Exact) - log_prob(20.0, SquashCorrection::Exact);
        assert!((exact - 20.0).abs() < 1e-2, "{exact}");
        let sb3 = log_prob(30.0, SquashCorrection::Sb3) - log_prob(20.0, SquashCorrection::Sb3);
        assert!(sb3.abs() < 1e-4, "{sb3}");
        let cap = log_prob(20.0, SquashCorrection::Sb3) - log_prob(20.0, SquashCorrection::Exact);
        assert!(cap < -10.0, "the capped term is smaller: {cap}");
        // Away from saturation the two agree to ~ε/(1 − a²).
        let (e, c) = (
            log_prob(0.3, SquashCorrection::Exact),
            log_prob(0.3, SquashCorrection::Sb3),
        );
        assert!((e - c).abs() < 1e-5, "{e} vs {c}");
    }

    #[test]
    fn standard_normals_are_the_generators_normals_in_order() {
        // Below and above the parallel threshold, and the generator's state after.
        for n in [
            5,
            PARALLEL_NORMALS - 1,
            PARALLEL_NORMALS,
            3 * PARALLEL_NORMALS + 7,
        ] {
            let mut rng = probrl_estimators::Rng::new(17);
            let mut reference = rng.clone();
            let mut out = vec![1.0; 3];
            standard_normals(&mut rng, n, &mut out);
            let expected: Vec<f32> = (0..n).map(|_| reference.normal() as f32).collect();
            assert_eq!(out, expected, "n = {n}");
            assert_eq!(rng.next_u64(), reference.next_u64());
        }
    }

    #[test]
    fn log_prob_is_the_change_of_variables_density() {
        // One dimension: π(a) = N(u; μ, σ) / (1 − a²) with u = atanh(a).
        let (mu, log_std, eps) = (0.4f32, -0.3f32, 0.9f32);
        let s = SquashedGaussian::sample(&[mu, log_std], &[eps], 1);
        let std = f64::from(log_std).exp();
        let u = f64::from(mu) + std * f64::from(eps);
        let a = u.tanh();
        let density = (-0.5 * f64::from(eps).powi(2)).exp()
            / (std * (2.0 * std::f64::consts::PI).sqrt())
            / (1.0 - a * a);
        assert!((f64::from(s.log_probs[0]) - density.ln()).abs() < 1e-5);
        assert_eq!(SquashedGaussian::mode(&[mu, log_std], 1), vec![mu.tanh()]);
    }
}
