//! Categorical policies over action grids, shared by every discrete-action agent:
//! the K × C grid of a Discrete or Box action space ([`ActionGrid`]), acting by
//! Dirichlet noise as Alg. 5 does ([`GridPolicy`]), and the choice of policy family
//! on a Box space ([`PolicyKind`]).

use probrl_envs::{Space, bin_values};
use probrl_estimators::Rng;
use probrl_estimators::categorical::argmax;
use probrl_estimators::swap::DirichletNoise;
use probrl_nn::DenseMlp;

use crate::error::TrainError;
use crate::networks::Actor;
use crate::onpolicy::Rollout;

/// The policy family of an agent that can act on a Box action space either way
/// (A2C, TRPO).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyKind {
    /// A diagonal Gaussian with a state-independent log σ.
    Gaussian,
    /// `categories` bins per dimension (a Discrete space is always categorical).
    Discrete,
}

/// A K × C categorical action and how it reaches the environment and the critic.
#[derive(Clone, Debug)]
pub struct ActionGrid {
    /// Dimensions K.
    pub dims: usize,
    /// Categories per dimension C.
    pub categories: usize,
    /// Each dimension's bin values for a Box space; `None` for a native `Discrete`
    /// action (sent as its index, seen by the critic as one-hot).
    pub values: Option<Vec<Vec<f64>>>,
}

impl ActionGrid {
    /// One categorical of `n` actions (K = 1), sent as its index.
    pub fn discrete(n: usize) -> Self {
        Self {
            dims: 1,
            categories: n,
            values: None,
        }
    }

    /// The grid of `space`: `Discrete(n)` as K = 1, C = n; a bounded Box as K bins of
    /// `categories` each.
    pub fn of(space: &Space, categories: usize) -> Result<Self, TrainError> {
        match space {
            Space::Discrete { n } => Ok(Self::discrete(*n)),
            Space::Box { low, high, .. } => {
                if low.iter().chain(high).any(|v| !v.is_finite()) {
                    return Err(TrainError::Unsupported(
                        "a discrete policy needs finite Box action bounds".into(),
                    ));
                }
                Ok(Self {
                    dims: low.len(),
                    categories,
                    values: Some(
                        low.iter()
                            .zip(high)
                            .map(|(&l, &h)| bin_values(l, h, categories))
                            .collect(),
                    ),
                })
            }
            other => Err(TrainError::Unsupported(format!(
                "a categorical policy needs a Discrete or Box action space, not {other}"
            ))),
        }
    }

    /// Values per action in the critic's input.
    pub fn critic_width(&self) -> usize {
        match self.values {
            Some(_) => self.dims,
            None => self.categories,
        }
    }

    /// Appends the critic's encoding of the action `bins` to `out`.
    pub fn encode(&self, bins: &[usize], out: &mut Vec<f32>) {
        match &self.values {
            Some(values) => out.extend(bins.iter().zip(values).map(|(&i, v)| v[i] as f32)),
            None => out.extend((0..self.categories).map(|c| f32::from(u8::from(c == bins[0])))),
        }
    }

    /// The action `bins` in the environment's units into `action`.
    pub fn to_env(&self, bins: &[usize], action: &mut [f64]) {
        match &self.values {
            Some(values) => {
                for ((a, &i), v) in action.iter_mut().zip(bins).zip(values) {
                    *a = v[i];
                }
            }
            None => action[0] = bins[0] as f64,
        }
    }

    /// The number of joint actions C^K (saturating).
    pub fn joint_actions(&self) -> usize {
        (0..self.dims).fold(1usize, |n, _| n.saturating_mul(self.categories))
    }
}

/// A K × C categorical policy's acting (Alg. 5) and what it records per step: the
/// logits φ (K·C), the Exp(1) draws behind ϖ (K·C), the bins (K). CARSM and TRPO's
/// discrete policies act through it.
#[derive(Clone, Debug)]
pub struct GridPolicy {
    /// The action grid.
    pub grid: ActionGrid,
    actor: Actor,
    bins: Vec<usize>,
}

impl GridPolicy {
    /// Acting on `grid`.
    pub fn new(grid: ActionGrid) -> Self {
        Self {
            bins: vec![0; grid.dims],
            grid,
            actor: Actor::default(),
        }
    }

    fn kc(&self) -> usize {
        self.grid.dims * self.grid.categories
    }

    /// The policy's logits at `obs` (K·C values).
    pub fn logits(&mut self, net: &DenseMlp, obs: &[f64]) -> Result<&[f64], TrainError> {
        self.actor.logits(net, obs)
    }

    /// Values recorded per step.
    pub fn record_width(&self) -> usize {
        2 * self.kc() + self.grid.dims
    }

    /// φ = net(obs); ϖ_k ~ Dir(1_C), a_k = argmin ln ϖ_k − φ_k (the most likely bins
    /// when `deterministic`); the action in the environment's units into `action`.
    pub fn act(
        &mut self,
        net: &DenseMlp,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f64],
        record: &mut [f64],
    ) -> Result<(), TrainError> {
        let (kc, c) = (self.kc(), self.grid.categories);
        let logits = self.actor.logits(net, obs)?;
        let (recorded, rest) = record.split_at_mut(kc);
        let (exps, bins_out) = rest.split_at_mut(kc);
        recorded.copy_from_slice(logits);
        if deterministic {
            exps.fill(0.0);
            for (k, b) in self.bins.iter_mut().enumerate() {
                *b = argmax(&logits[k * c..(k + 1) * c]);
            }
        } else {
            exps.iter_mut().for_each(|e| *e = rng.exponential());
            let actions = DirichletNoise::from_exponentials(exps, c).actions(logits);
            self.bins.copy_from_slice(&actions);
        }
        for (out, &b) in bins_out.iter_mut().zip(&self.bins) {
            *out = b as f64;
        }
        self.grid.to_env(&self.bins, action);
        Ok(())
    }

    /// (logits, exponentials, bins) of a rollout, each flattened over its steps.
    pub fn split(&self, rollout: &Rollout) -> (Vec<f64>, Vec<f64>, Vec<usize>) {
        let (w, kc, dims) = (self.record_width(), self.kc(), self.grid.dims);
        let mut logits = Vec::with_capacity(rollout.len * kc);
        let mut exps = Vec::with_capacity(rollout.len * kc);
        let mut bins = Vec::with_capacity(rollout.len * dims);
        for r in rollout.records.chunks_exact(w) {
            logits.extend_from_slice(&r[..kc]);
            exps.extend_from_slice(&r[kc..2 * kc]);
            bins.extend(r[2 * kc..].iter().map(|&b| b as usize));
        }
        (logits, exps, bins)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_encodes_box_values_and_discrete_one_hot() {
        let grid = ActionGrid::of(&Space::uniform_box(-1.0, 1.0, 2), 3).unwrap();
        assert_eq!(grid.joint_actions(), 9);
        let mut out = Vec::new();
        grid.encode(&[0, 2], &mut out);
        assert_eq!(out, vec![-1.0, 1.0]);
        let discrete = ActionGrid::of(&Space::Discrete { n: 4 }, 11).unwrap();
        out.clear();
        discrete.encode(&[2], &mut out);
        assert_eq!(out, vec![0.0, 0.0, 1.0, 0.0]);
    }
}
