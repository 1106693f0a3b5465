//! Hyperparameters: one TOML table per run, `--set key=value` overrides, unknown keys
//! rejected with suggestions.

use crate::algo_config::{self, AlgoConfig};
use crate::error::TrainError;

crate::algo_config! {
/// Every hyperparameter of a training run. Algorithms ignore the fields that do not
/// apply to them (each field's doc says which use it), and [`Config::check`] rejects
/// settings that make no sense for the chosen algorithm.
pub struct Config {
    /// Discount factor γ.
    pub gamma: f64 = 0.99,
    /// Hidden layer widths of the policy (and critic) networks.
    pub hidden: Vec<usize> = vec![10, 10],
    /// Hidden activation: `relu` or `tanh`.
    pub activation: String = "relu".into(),
    /// Network initialisation: `pytorch` (uniform ±1/√fan_in) or `authors` (weights
    /// N(0, 0.3²), biases 0.1, as the ARSM authors' TensorFlow code).
    pub init: String = "pytorch".into(),
    /// Optimiser: `adam` or `rmsprop`.
    pub optimizer: String = "adam".into(),
    /// Policy learning rate.
    pub learning_rate: f64 = 0.01,
    /// Critic learning rate (A2C, REINFORCE with baseline).
    pub critic_learning_rate: f64 = 0.01,
    /// Entropy bonus coefficient α (all algorithms; 0 disables).
    pub entropy_coef: f64 = 0.0,
    /// Value-loss weight c in L = L_policy + c·L_value (A2C).
    pub value_coef: f64 = 0.5,
    /// GAE λ (A2C).
    pub gae_lambda: f64 = 0.95,
    /// Gradient updates per batch, v_iter of App. B.2.2 (A2C).
    pub update_iterations: usize = 1,
    /// Minimum environment steps per batch; whole episodes are collected until it is
    /// reached (A2C, REINFORCE; 0 = one episode per update).
    pub batch_steps: usize = 0,
    /// Global gradient-norm clipping (0 = none).
    pub max_grad_norm: f64 = 0.0,
    /// Maximum number of state–pseudo-action rollouts per update, S_max (ARSM-MC).
    pub max_rollouts: usize = 16,
    /// Re-draw the policy network when an update's gradient is exactly zero during the
    /// first this many episodes (ARSM-MC; the authors' code uses 25: with a bad
    /// initialisation no pseudo action changes the return and nothing is learned).
    pub reinit_zero_gradient_episodes: u64 = 0,
    /// Learned state-value baseline (REINFORCE).
    pub baseline: bool = true,
    /// Standardise the returns-to-go of each episode before use (RELAX, App. B.2.2's
    /// "normalised advantage"; off makes the estimator exactly unbiased).
    pub normalise_advantage: bool = true,
    /// Training episodes (the run's length unless the command line says otherwise).
    pub episodes: u64 = 1000,
    /// Write a checkpoint every this many updates (and at the end).
    pub checkpoint_every: u64 = 100,
    /// Stop as soon as the environment's solved criterion is met.
    pub stop_when_solved: bool = false,
}

    check(self) {
        let bad = |what: String| Err(TrainError::Config(what));
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return bad(format!("gamma = {} is not in (0, 1]", self.gamma));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(format!(
                "hidden = {:?}: need at least one layer, all widths positive",
                self.hidden
            ));
        }
        self.activation
            .parse::<probrl_nn::DenseActivation>()
            .map_err(TrainError::Config)?;
        if !matches!(self.init.as_str(), "pytorch" | "authors") {
            return bad(format!("init = `{}`; known: pytorch, authors", self.init));
        }
        probrl_nn::FlatOptimizerKind::from_name(&self.optimizer).map_err(TrainError::Config)?;
        for (name, lr) in [
            ("learning_rate", self.learning_rate),
            ("critic_learning_rate", self.critic_learning_rate),
        ] {
            if !(lr.is_finite() && lr > 0.0) {
                return bad(format!("{name} = {lr} must be positive"));
            }
        }
        for (name, v) in [
            ("entropy_coef", self.entropy_coef),
            ("value_coef", self.value_coef),
            ("max_grad_norm", self.max_grad_norm),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} = {v} must be ≥ 0"));
            }
        }
        if !(0.0..=1.0).contains(&self.gae_lambda) {
            return bad(format!("gae_lambda = {} is not in [0, 1]", self.gae_lambda));
        }
        if self.update_iterations == 0 || self.max_rollouts == 0 || self.checkpoint_every == 0 {
            return bad(
                "update_iterations, max_rollouts and checkpoint_every must be at least 1".into(),
            );
        }
        Ok(())
    }
}

/// The built-in per-environment defaults: `configs/<algo>/<env>.toml`, embedded.
const BUILT_IN: &[(&str, &str, &str)] = &[
    (
        "arsm-mc",
        "CartPole-v1",
        include_str!("../../../configs/arsm-mc/CartPole-v1.toml"),
    ),
    (
        "arsm-mc",
        "CartPole-v0",
        include_str!("../../../configs/arsm-mc/CartPole-v0.toml"),
    ),
    (
        "arsm-mc",
        "Acrobot-v1",
        include_str!("../../../configs/arsm-mc/Acrobot-v1.toml"),
    ),
    (
        "arsm-mc",
        "LunarLander-v3",
        include_str!("../../../configs/arsm-mc/LunarLander-v3.toml"),
    ),
    (
        "a2c",
        "CartPole-v1",
        include_str!("../../../configs/a2c/CartPole-v1.toml"),
    ),
    (
        "a2c",
        "CartPole-v0",
        include_str!("../../../configs/a2c/CartPole-v0.toml"),
    ),
    (
        "a2c",
        "Acrobot-v1",
        include_str!("../../../configs/a2c/Acrobot-v1.toml"),
    ),
    (
        "a2c",
        "LunarLander-v3",
        include_str!("../../../configs/a2c/LunarLander-v3.toml"),
    ),
];

impl Config {
    /// The built-in defaults for `algo` on `env` (ARS-MC shares ARSM-MC's; REINFORCE
    /// and RELAX A2C's), or the generic defaults.
    pub fn built_in(algo: &str, env: &str) -> Result<Self, TrainError> {
        let family = match algo {
            "ars-mc" => "arsm-mc",
            "reinforce" | "relax" => "a2c",
            other => other,
        };
        match BUILT_IN.iter().find(|(a, e, _)| *a == family && *e == env) {
            Some((_, _, text)) => Self::from_toml(text, &[]),
            None => Ok(Self::default()),
        }
    }

    /// Parses a TOML document over the defaults and applies `key=value` overrides
    /// (values in TOML syntax; bare words are strings).
    pub fn from_toml(text: &str, overrides: &[String]) -> Result<Self, TrainError> {
        algo_config::parse(text, overrides)
    }

    /// This config with `key=value` overrides applied.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Self, TrainError> {
        algo_config::with_overrides(self, overrides)
    }

    /// Rejects values outside their domain.
    pub fn check(&self) -> Result<(), TrainError> {
        AlgoConfig::check(self)
    }

    /// The resolved config as TOML (what the run directory keeps).
    pub fn to_toml(&self) -> String {
        algo_config::to_toml(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_and_unknown_keys() {
        let c = Config::default()
            .with_overrides(&["learning_rate=3e-3".into(), "optimizer=rmsprop".into()])
            .unwrap();
        assert_eq!(c.learning_rate, 3e-3);
        assert_eq!(c.optimizer, "rmsprop");
        let e = Config::default()
            .with_overrides(&["learning_rat=1".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("did you mean `learning_rate`"), "{e}");
        let e = Config::from_toml("gamma = 2.0", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("gamma"), "{e}");
        let e = Config::from_toml("gamma = \"x\"", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("gamma") || e.contains("invalid type"), "{e}");
        // The resolved TOML reads back to the same config.
        let c = Config::built_in("arsm-mc", "CartPole-v1").unwrap();
        assert_eq!(Config::from_toml(&c.to_toml(), &[]).unwrap(), c);
    }
}
