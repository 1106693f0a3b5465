//! RELAX (Grathwohl et al. 2018) for `K × C` categorical variables, with a learned
//! neural control variate c_ρ on the relaxed sample — the estimator of the toy (§2.4.1)
//! and of Fig 2.2's variance comparison.
//!
//! With p = σ(φ) per row: z = ln p + Gumbel noise, b = argmax z (so b ~ Cat(p)), and
//! z̃ ~ p(z | b) by the conditional construction of
//! [`probrl_estimators::relax`], which also assembles
//!
//! ĝ = [f(b) − c_ρ(z̃)] ∇_φ ln p(b) + ∇_φ c_ρ(z) − ∇_φ c_ρ(z̃),
//!
//! unbiased for any ρ. ρ is trained online to minimise ‖ĝ‖² (the variance, since the
//! mean does not depend on ρ): ∂/∂ρ (vᵀĝ) at v = ĝ is the gradient of
//! −c_ρ(z̃)(vᵀs) + ⟨∇c_ρ(z), J_z v⟩ − ⟨∇c_ρ(z̃), J_z̃ v⟩, which the dense network's exact
//! forward-over-reverse pass ([`DenseMlp::tangent_gradient`]) gives.

use probrl_estimators::Rng;
use probrl_estimators::categorical::{argmax, softmax_rows};
use probrl_estimators::error::{check_finite, check_logits};
use probrl_estimators::relax::{RelaxRows, conditional_sample};

use crate::dense::{DenseActivation, DenseCache, DenseMlp, FlatOptimizer, FlatOptimizerKind};
use crate::error::NnError;

/// Settings of [`Relax`].
#[derive(Clone, Debug, PartialEq)]
pub struct RelaxConfig {
    /// Hidden widths of the control-variate network (tanh activations).
    pub hidden: Vec<usize>,
    /// Adam learning rate of the control variate.
    pub learning_rate: f64,
}

impl Default for RelaxConfig {
    fn default() -> Self {
        Self {
            hidden: vec![32],
            learning_rate: 1e-2,
        }
    }
}

/// The RELAX estimator and its control-variate network.
#[derive(Clone, Debug)]
pub struct Relax {
    dims: usize,
    categories: usize,
    control: DenseMlp,
    optimizer: FlatOptimizer,
    learning: bool,
}

/// One RELAX draw: the hard sample and the gradient estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct RelaxEstimate {
    /// The sampled categories b (length K).
    pub action: Vec<usize>,
    /// f(b).
    pub reward: f64,
    /// ĝ ≈ ∇_φ E\[f\], `K × C`.
    pub gradient: Vec<f64>,
}

impl Relax {
    /// A RELAX estimator for `dims × categories` logits; `rng` initialises the control
    /// variate (PyTorch's uniform ±1/√fan_in).
    pub fn new(dims: usize, categories: usize, config: &RelaxConfig, rng: &mut Rng) -> Self {
        let mut sizes = vec![dims * categories];
        sizes.extend(&config.hidden);
        sizes.push(1);
        let control = DenseMlp::new(&sizes, DenseActivation::Tanh, rng);
        let optimizer = FlatOptimizer::new(
            FlatOptimizerKind::ADAM,
            config.learning_rate as f32,
            None,
            control.params().len(),
        );
        Self {
            dims,
            categories,
            control,
            optimizer,
            learning: true,
        }
    }

    /// The control-variate network.
    pub fn control_variate(&self) -> &DenseMlp {
        &self.control
    }

    /// Whether [`Relax::estimate`] trains the control variate (on by default); turn it
    /// off for diagnostics that must not change the estimator.
    pub fn set_learning(&mut self, learning: bool) {
        self.learning = learning;
    }

    /// c(x) and ∇_x c(x) of one input row.
    fn value_and_gradient(&self, x: &[f32]) -> (f64, Vec<f64>) {
        let mut cache = DenseCache::default();
        self.control.forward(x, 1, &mut cache);
        let value = f64::from(cache.output()[0]);
        let gradient = self.control.input_gradient(&cache, &[1.0]);
        (value, gradient.into_iter().map(f64::from).collect())
    }

    /// Draws b, evaluates `f(b)` once, returns ĝ, and takes one variance-reducing step
    /// on the control variate.
    pub fn estimate(
        &mut self,
        logits: &[f64],
        f: impl FnOnce(&[usize]) -> f64,
        rng: &mut Rng,
    ) -> Result<RelaxEstimate, NnError> {
        let (k_dims, c) = (self.dims, self.categories);
        if check_logits(logits, c)? != k_dims {
            return Err(probrl_estimators::EstimatorError::Shape(format!(
                "RELAX was built for {k_dims}×{c} logits, got {}",
                logits.len()
            ))
            .into());
        }
        let n = k_dims * c;
        let p = softmax_rows(logits, c);
        // Relaxed sample z, hard sample b, conditional relaxed sample z̃ and κ.
        let mut z = vec![0.0; n];
        let mut z_tilde = vec![0.0; n];
        let mut kappa = vec![0.0; n];
        let mut action = Vec::with_capacity(k_dims);
        for k in 0..k_dims {
            let row = k * c..(k + 1) * c;
            for i in row.clone() {
                z[i] = p[i].ln() + rng.gumbel();
            }
            let b = argmax(&z[row.clone()]);
            action.push(b);
            let e: Vec<f64> = (0..c).map(|_| rng.exponential()).collect();
            conditional_sample(
                &p[row.clone()],
                b,
                &e,
                &mut z_tilde[row.clone()],
                &mut kappa[row],
            );
        }
        let reward = f(&action);
        check_finite("reward", &[reward])?;

        let z32: Vec<f32> = z.iter().map(|&v| v as f32).collect();
        let zt32: Vec<f32> = z_tilde.iter().map(|&v| v as f32).collect();
        let (_, grad_z) = self.value_and_gradient(&z32);
        let (c_zt, grad_zt) = self.value_and_gradient(&zt32);
        let rows = RelaxRows {
            probs: &p,
            actions: &action,
            kappa: &kappa,
            categories: c,
        };
        let mut gradient = vec![0.0; n];
        rows.assemble(reward - c_zt, &grad_z, &grad_zt, &mut gradient);
        check_finite("RELAX gradient", &gradient)?;

        if self.learning {
            let dot = rows.score_dot(&gradient);
            let (mut dir_z, mut dir_zt) = (vec![0.0f32; n], vec![0.0f32; n]);
            rows.directions(&gradient, &mut dir_z, &mut dir_zt);
            let mut grad = vec![0.0f32; self.control.params().len()];
            self.control
                .tangent_gradient(&z32, &dir_z, 1, &[0.0], &[1.0], &mut grad);
            self.control
                .tangent_gradient(&zt32, &dir_zt, 1, &[-dot as f32], &[-1.0], &mut grad);
            if grad.iter().all(|g| g.is_finite()) {
                self.optimizer.step(self.control.params_mut(), &mut grad);
            } else {
                return Err(NnError::NonFinite("RELAX control-variate gradient".into()));
            }
        }
        Ok(RelaxEstimate {
            action,
            reward,
            gradient,
        })
    }
}
