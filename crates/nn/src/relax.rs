//! RELAX (Grathwohl et al. 2018) for `K × C` categorical variables, with a learned
//! neural control variate c_ρ.
//!
//! With p = σ(φ) per row, u, v ~ U(0,1): z = ln p + Gumbel(u), b = argmax z (so
//! b ~ Cat(p)), and z̃ ~ p(z | b) by the conditional Gumbel construction
//! z̃_b = −ln(−ln v_b), z̃_i = −ln(−ln v_i / p_i − ln v_b). The estimate
//!
//! ĝ = [f(b) − c_ρ(z̃)] ∇_φ ln p(b) + ∇_φ c_ρ(z) − ∇_φ c_ρ(z̃)
//!
//! is unbiased for any ρ; ρ is trained online to minimise ‖ĝ‖² (the variance, since
//! the mean does not depend on ρ). That needs ∂ĝ/∂ρ, i.e. derivatives of ∇c; Burn has
//! no double backward, so the loss uses exact forward-mode tangents of the MLP:
//! ∂/∂ρ (vᵀĝ) = ∂/∂ρ [−c_ρ(z̃)(vᵀs) + ⟨∇c_ρ(z), J_z v⟩ − ⟨∇c_ρ(z̃), J_z̃ v⟩] at v = ĝ.

use burn::tensor::{Device, Tensor};
use probrl_estimators::Rng;
use probrl_estimators::categorical::{argmax, softmax_rows};
use probrl_estimators::error::{check_finite, check_logits};

use crate::error::NnError;
use crate::mlp::{Activation, Mlp, MlpConfig};
use crate::optim::{Optimizer, OptimizerConfig};
use crate::tensor::{matrix, to_f64};

/// Settings of [`Relax`].
#[derive(Clone, Debug, PartialEq)]
pub struct RelaxConfig {
    /// Hidden widths of the control-variate network (tanh activations).
    pub hidden: Vec<usize>,
    /// Optimiser of the control variate.
    pub optimizer: OptimizerConfig,
}

impl Default for RelaxConfig {
    fn default() -> Self {
        Self {
            hidden: vec![32],
            optimizer: OptimizerConfig::adam(1e-2),
        }
    }
}

/// The RELAX estimator and its control-variate network.
pub struct Relax {
    dims: usize,
    categories: usize,
    control: Option<Mlp>,
    optimizer: Optimizer,
    device: Device,
    learning: bool,
}

/// One RELAX draw: the hard sample and the gradient estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct RelaxEstimate {
    /// The sampled categories b (length K).
    pub action: Vec<usize>,
    /// f(b).
    pub reward: f64,
    /// ĝ ≈ ∇_φ E[f], `K × C`.
    pub gradient: Vec<f64>,
}

impl Relax {
    /// A RELAX estimator for `dims × categories` logits.
    pub fn new(
        dims: usize,
        categories: usize,
        config: &RelaxConfig,
        rng: &mut Rng,
        device: &Device,
    ) -> Self {
        let control = MlpConfig::new(dims * categories, &config.hidden, 1)
            .with_activation(Activation::Tanh)
            .init(rng, device);
        Self {
            dims,
            categories,
            control: Some(control),
            optimizer: config.optimizer.init(),
            device: device.clone(),
            learning: true,
        }
    }

    /// The control-variate network.
    pub fn control_variate(&self) -> &Mlp {
        self.control
            .as_ref()
            .expect("control variate present between calls")
    }

    /// Whether [`Relax::estimate`] trains the control variate (on by default); turn it
    /// off for diagnostics that must not change the estimator.
    pub fn set_learning(&mut self, learning: bool) {
        self.learning = learning;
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
        // Relaxed sample z, hard sample b, conditional relaxed sample z̃ and the
        // diagonal κ of ∂z̃/∂(ln p) (κ_b = 0: z̃_b does not depend on φ).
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
            let log_v: Vec<f64> = (0..c).map(|_| rng.uniform_open().ln()).collect();
            for i in 0..c {
                let idx = k * c + i;
                if i == b {
                    z_tilde[idx] = -(-log_v[b]).ln();
                } else {
                    let a = -log_v[i] / p[idx] - log_v[b];
                    z_tilde[idx] = -a.ln();
                    kappa[idx] = -log_v[i] / (p[idx] * a);
                }
            }
        }
        let reward = f(&action);
        check_finite("reward", &[reward])?;

        // c(z), c(z̃) and their input gradients in one backward pass.
        let control = self
            .control
            .take()
            .expect("control variate present between calls");
        let z_leaf = matrix(&z, 1, n, &self.device).require_grad();
        let zt_leaf = matrix(&z_tilde, 1, n, &self.device).require_grad();
        let c_z = control.forward(z_leaf.clone());
        let c_zt = control.forward(zt_leaf.clone());
        let c_zt_value = to_f64(c_zt.clone(), "control variate c(z~)");
        let grads = c_z.add(c_zt).sum().backward();
        let grad_z = z_leaf.grad(&grads).map(|g| to_f64(g, "dc/dz"));
        let grad_zt = zt_leaf.grad(&grads).map(|g| to_f64(g, "dc/dz~"));
        let (c_zt_value, grad_z, grad_zt) = match (c_zt_value, grad_z, grad_zt) {
            (Ok(v), Some(Ok(gz)), Some(Ok(gzt))) => (v[0], gz, gzt),
            (Err(e), _, _) | (_, Some(Err(e)), _) | (_, _, Some(Err(e))) => {
                self.control = Some(control);
                return Err(e);
            }
            _ => {
                self.control = Some(control);
                return Err(NnError::NonFinite(
                    "no input gradient of the control variate".into(),
                ));
            }
        };

        // ĝ row by row: ∂z/∂φ_c = e_c − p_c·1 and ∂z̃_i/∂φ_c = κ_i (δ_ic − p_c).
        let mut gradient = vec![0.0; n];
        let mut score_dot = 0.0; // vᵀs, needed below with v = ĝ
        for (k, &b) in action.iter().enumerate() {
            let row = k * c..(k + 1) * c;
            let sum_gz: f64 = grad_z[row.clone()].iter().sum();
            let sum_kgzt: f64 = row.clone().map(|i| kappa[i] * grad_zt[i]).sum();
            for i in row {
                let score = if i - k * c == b { 1.0 } else { 0.0 } - p[i];
                let dcz = grad_z[i] - p[i] * sum_gz;
                let dczt = kappa[i] * grad_zt[i] - p[i] * sum_kgzt;
                gradient[i] = (reward - c_zt_value) * score + dcz - dczt;
                score_dot += gradient[i] * score;
            }
        }
        if let Err(e) = check_finite("RELAX gradient", &gradient) {
            self.control = Some(control);
            return Err(e.into());
        }

        if !self.learning {
            self.control = Some(control);
            return Ok(RelaxEstimate {
                action,
                reward,
                gradient,
            });
        }
        // Variance step: directions J_z v and J_z̃ v with v = ĝ (held fixed).
        let mut dir_z = vec![0.0; n];
        let mut dir_zt = vec![0.0; n];
        for k in 0..k_dims {
            let row = k * c..(k + 1) * c;
            let pv: f64 = row.clone().map(|i| p[i] * gradient[i]).sum();
            for i in row {
                dir_z[i] = gradient[i] - pv;
                dir_zt[i] = kappa[i] * (gradient[i] - pv);
            }
        }
        let (_, jvp_z) = control.forward_with_tangent(
            matrix(&z, 1, n, &self.device),
            matrix(&dir_z, 1, n, &self.device),
        );
        let (c_zt, jvp_zt) = control.forward_with_tangent(
            matrix(&z_tilde, 1, n, &self.device),
            matrix(&dir_zt, 1, n, &self.device),
        );
        let loss: Tensor<1> = c_zt.mul_scalar(-score_dot).add(jvp_z).sub(jvp_zt).sum();
        self.control = Some(self.optimizer.minimize(control, loss));
        Ok(RelaxEstimate {
            action,
            reward,
            gradient,
        })
    }
}
