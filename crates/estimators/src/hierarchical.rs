//! ARSM for T stacked categorical layers (Prop 8, Algorithm 3).
//!
//! q(z_{1:T} | x) = Π_t q(z_t | Φ_t), Φ_t = T_{w_t}(z_{t−1}). For layer t the estimator
//! keeps the sampled z_{1:t−1}, draws Π_t, and needs f_t at the true z_t and at each
//! unique pseudo vector z_t^{c⇌j}, where f_t re-samples the downstream layers
//! z_{t+1:T} ~ q(· | z_t^{c⇌j}). The network (the caller) supplies the logits and those
//! rewards; this module owns the noise and the bookkeeping.

use crate::arsm::ArsmSample;
use crate::error::EstimatorError;
use crate::rng::Rng;

/// A stack of categorical layers as seen by the hierarchical estimator.
pub trait StochasticNetwork {
    /// Number of stochastic layers T.
    fn num_layers(&self) -> usize;
    /// Categories C of layer `layer` (0-based).
    fn categories(&self, layer: usize) -> usize;
    /// The `K_t × C` logits Φ_t of `layer` given the sampled upstream layers z_{1:t−1}.
    fn logits(&mut self, layer: usize, upstream: &[Vec<usize>]) -> Vec<f64>;
    /// For each candidate z_t (flattened `n × K_t`): f(z_{1:t−1}, z_t, z_{t+1:T}) with the
    /// downstream layers sampled given z_t, drawing from `rng`.
    fn rewards(
        &mut self,
        layer: usize,
        upstream: &[Vec<usize>],
        candidates: &[usize],
        rng: &mut Rng,
    ) -> Vec<f64>;
}

/// The result of one hierarchical ARSM draw.
#[derive(Clone, Debug)]
pub struct HierarchicalGradient {
    /// The true sample z_t of every layer.
    pub actions: Vec<Vec<usize>>,
    /// The logits Φ_t each layer was sampled with.
    pub logits: Vec<Vec<f64>>,
    /// ∇_{Φ_t} E\[f\] estimates (eq. A.16), `K_t × C` per layer. Back-propagate
    /// Σ_t Σ_kc g_tkc φ_tkc through the networks that produced the logits.
    pub gradients: Vec<Vec<f64>>,
    /// Number of unique pseudo action vectors per layer (reward evaluations spent).
    pub pseudo_action_counts: Vec<usize>,
}

/// Runs Algorithm 3 once over all layers.
pub fn hierarchical_arsm(
    net: &mut impl StochasticNetwork,
    rng: &mut Rng,
) -> Result<HierarchicalGradient, EstimatorError> {
    let layers = net.num_layers();
    let mut out = HierarchicalGradient {
        actions: Vec::with_capacity(layers),
        logits: Vec::with_capacity(layers),
        gradients: Vec::with_capacity(layers),
        pseudo_action_counts: Vec::with_capacity(layers),
    };
    for t in 0..layers {
        let categories = net.categories(t);
        let logits = net.logits(t, &out.actions);
        let sample = ArsmSample::draw(&logits, categories, rng)?;
        let candidates = sample.actions();
        let rewards = net.rewards(t, &out.actions, &candidates.batch(), rng);
        if rewards.len() != 1 + candidates.len() {
            return Err(EstimatorError::Shape(format!(
                "layer {t}: {} rewards for {} candidates",
                rewards.len(),
                1 + candidates.len()
            )));
        }
        out.gradients
            .push(sample.gradient(rewards[0], &rewards[1..])?);
        out.pseudo_action_counts.push(candidates.len());
        out.actions.push(candidates.true_action().to_vec());
        out.logits.push(logits);
    }
    Ok(out)
}
