//! CARSM — critic-ARSM policy gradient for a K-dimensional C-way categorical action
//! (Ch. 3, Theorem 5, Algorithms 5–6, App. B.2.2).
//!
//! Each update, on T on-policy steps of one persistent environment:
//!
//! 1. **Collect** (Alg. 5): φ_t = T_θ(s_t) (K × C logits), ϖ_tk ~ Dir(1_C) per
//!    dimension, a_tk = argmin_i ln ϖ_tki − φ_tki; every transition also goes to the
//!    replay buffer.
//! 2. **Critic** (§3.3): on-policy targets y_t = Σ_{t′≥t} γ^{t′−t} r_{t′} (bootstrapped
//!    with V′ where the rollout cuts an episode), L = T off-policy targets
//!    y_ℓ = r_ℓ + γ(1 − d_ℓ)·E_{ã~π′(·|s′_ℓ)} Q′(s′_ℓ, ã) (eq. 3.5 with the target
//!    networks; the expectation exact when C^K is small, else Monte Carlo), then
//!    `critic_steps` full-batch steps on the squared Bellman error.
//! 3. **Policy** (Alg. 6, Theorem 5): the sparse multidimensional ARSM gradient
//!    g_tkc from the critic's values of the unique pseudo actions
//!    ([`probrl_estimators::arsm::ArsmSample::sparse_gradient`]), and one step on
//!    −(1/TKC) Σ g_tkc φ_tkc − λ (1/TK) Σ H(π_tk) (the entropy bonus of §3.3).
//! 4. **Targets**: ω′ ← τω + (1 − τ)ω′ and θ′ ← τθ + (1 − τ)θ′; λ anneals.
//!
//! Box action spaces are discretised into C bins per dimension with the values of
//! [`probrl_envs::DiscretizeActions`] (§3.4); the critic sees those values, a native
//! `Discrete` action as its one-hot code.

use probrl_estimators::Rng;

use crate::algo_config;
use crate::carsm_critic::{CriticArsm, CriticSettings, policy_loss};
pub use crate::carsm_critic::{TargetUpdate, TrueActionValue};
use crate::checkpoint::{Checkpointable, State};
use crate::episode::{Stream, rng_for};
use crate::episodic::{self, EnvShape, Init, Optimizer};
use crate::error::TrainError;
use crate::grid_policy::{ActionGrid, GridPolicy};
use crate::metrics::Scalars;
use crate::networks::{HiddenActivation, Learner, NetSpec, chunked_outputs};
use crate::onpolicy::{OnPolicyAgent, Rollout, UpdateContext, UpdateReport};
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;

/// How the entropy coefficient λ anneals.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EntropySchedule {
    /// λ_u = λ_0 · entropy_decay^u after u updates ("decrease α exponentially").
    Exponential,
    /// The authors' code: λ ← λ·(1 − 0.5·t/N) every update (t steps so far of N), a
    /// compounding decay.
    Authors,
}

crate::episodic_config! {
    /// CARSM's hyperparameters. Defaults: the dissertation's \[D\] (§3.3, App. B.2.2),
    /// the authors' code \[C\], or probrl's \[P\].
    pub struct CarsmConfig {
        /// Discount factor γ. \[D\] 0.99
        pub gamma: f64 = 0.99,
        /// Hidden layer widths of the policy and of the critic. \[D\] 2×64
        pub hidden: Vec<usize> = vec![64, 64],
        /// Hidden activation: "relu" or "tanh". \[D\] tanh
        pub activation: HiddenActivation = HiddenActivation::Tanh,
        /// Initialisation: "pytorch" (uniform ±1/√fan_in) or "authors" (N(0, 0.3²), biases 0.1). \[P\] pytorch
        pub init: Init = Init::Pytorch,
        /// Optimiser: "adam" or "rmsprop". \[C\] adam
        pub optimizer: Optimizer = Optimizer::Adam,
        /// Policy learning rate β_policy. \[D\] grid {1, 3}e-2
        pub learning_rate: f64 = 0.01,
        /// Critic learning rate β_critic. \[D\] grid {1, 3}e-2
        pub critic_learning_rate: f64 = 0.01,
        /// Decay both learning rates linearly to 0 over total_steps. \[C\] true; \[P\] false
        pub linear_lr_decay: bool = false,
        /// Re-create both optimisers (Adam state to zero) every update. \[C\] true; \[P\] false
        pub reset_optimizers: bool = false,
        /// Critic steps per policy step, n_critic (full batch of L + T rows). \[D\] grid {50, 150}
        pub critic_steps: usize = 50,
        /// Initial entropy coefficient λ_0. \[D\] 0.01
        pub entropy_coef: f64 = 0.01,
        /// How λ anneals: "exponential" or "authors". \[D\] exponential
        pub entropy_schedule: EntropySchedule = EntropySchedule::Exponential,
        /// λ's factor per update under the exponential schedule. \[P\] 0.99 (the rate is not stated)
        pub entropy_decay: f64 = 0.99,
        /// Soft target-update coefficient τ. \[D\] 0.01
        pub tau: f64 = 0.01,
        /// Target-update convention: "authors" ((1 − τ)·online + τ·target) or "dissertation" (τ·online + (1 − τ)·target). \[C\] authors, chosen by `reproduce carsm-ablation` (the text's lags ~100 updates behind)
        pub target_update: TargetUpdate = TargetUpdate::Authors,
        /// Steps per update T (from one persistent environment). \[D\] 2048
        pub n_steps: usize = 2048,
        /// Off-policy targets per update L (0: L = T). \[D\] L = T
        pub off_policy_samples: usize = 0,
        /// Replay buffer capacity. \[C\] 1e5
        pub replay_size: usize = 100_000,
        /// Samples of ã ~ π′ for E Q′(s′, ã) (exact enumeration when C^K is not larger). \[C\] 100
        pub target_samples: usize = 100,
        /// Value of the swaps that keep the true action: "return" (y_t, Alg. 6) or "critic". \[D\] return
        pub true_action_value: TrueActionValue = TrueActionValue::Return,
        /// Bins per dimension C of a Box action space (§3.4; ignored for Discrete). \[D\] 11
        pub categories: usize = 11,
        /// Global gradient-norm clipping of both networks (0 = none). \[C\] 0
        pub max_grad_norm: f64 = 0.0,
    }

    modes {
        entropy_decay: entropy_schedule in ["exponential"],
    }

    batch(batch_steps: 0, n_steps: self.n_steps)

    check(self) {
        episodic::check_common(
            self.gamma,
            &self.hidden,
            &[("learning_rate", self.learning_rate), ("critic_learning_rate", self.critic_learning_rate)],
            &[("entropy_coef", self.entropy_coef), ("max_grad_norm", self.max_grad_norm)],
        )?;
        algo_config::in_unit_interval("tau", self.tau)?;
        algo_config::in_unit_interval("entropy_decay", self.entropy_decay)?;
        algo_config::at_least_one(&[
            ("critic_steps", self.critic_steps as u64),
            ("n_steps", self.n_steps as u64),
            ("replay_size", self.replay_size as u64),
            ("target_samples", self.target_samples as u64),
        ])?;
        algo_config::bins(self.categories)?;
        let schedules = self.linear_lr_decay || self.entropy_schedule == EntropySchedule::Authors;
        if schedules && self.total_steps == 0 {
            return Err(TrainError::Config(
                "linear_lr_decay and entropy_schedule = \"authors\" decay over total_steps: set total_steps".into(),
            ));
        }
        Ok(())
    }
}

impl CarsmConfig {
    /// The policy's and the critic's network settings.
    pub fn net_spec(&self) -> NetSpec {
        episodic::net_spec(
            &self.hidden,
            self.activation,
            self.init,
            self.optimizer,
            self.max_grad_norm,
        )
    }

    /// The critic's settings.
    pub fn critic_settings(&self) -> CriticSettings {
        CriticSettings {
            gamma: self.gamma,
            spec: self.net_spec(),
            learning_rate: self.critic_learning_rate,
            steps: self.critic_steps,
            tau: self.tau,
            target_update: self.target_update,
            off_policy_samples: self.off_policy_samples,
            replay_size: self.replay_size,
            target_samples: self.target_samples,
        }
    }
}

/// Per-environment config files, `configs/carsm/<env>.toml`.
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("carsm":
    "CartPole-v1", "Acrobot-v1", "LunarLander-v3", "CartPoleContinuous-v0",
    "HalfCheetah", "Hopper", "Reacher", "Swimmer", "Walker2d", "LunarLanderContinuous-v3");

/// The registry's entry for `probrl train carsm`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "carsm",
    about: "critic-ARSM policy gradient for K-dimensional C-way discrete actions (Ch. 3)",
    describe: algo_config::describe::<CarsmConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<CarsmConfig>,
    run: |request| episodic::run_request(request, make),
    load: |request| episodic::load_request(request, make),
};

/// The agent of a run, for training and for loading alike.
fn make(
    config: &CarsmConfig,
    env: &EnvShape,
    seed: u64,
) -> Result<Box<dyn OnPolicyAgent>, TrainError> {
    Ok(Box::new(Carsm::new(config, env, seed)?))
}

/// Scalars CARSM logs per update.
const SCALARS: &[&str] = &[
    "losses/policy_loss",
    "losses/critic_loss_before",
    "losses/critic_loss",
    "charts/entropy_coef",
    "charts/unique_pseudo_actions",
    "charts/shut_down_share",
    "critic/q_rmse_returns",
    "critic/q_bias_returns",
    "critic/target_gap",
];

/// The CARSM agent.
pub struct Carsm {
    policy: Learner,
    core: CriticArsm,
    config: CarsmConfig,
    acting: GridPolicy,
    scalars: Scalars,
    /// The entropy coefficient λ of the next update.
    entropy_coef: f64,
}

impl Carsm {
    /// The agent for `env`, networks initialised from the run seed (policy, then
    /// critic).
    pub fn new(config: &CarsmConfig, env: &EnvShape, seed: u64) -> Result<Self, TrainError> {
        let grid = ActionGrid::of(&env.action_space, config.categories)?;
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = config.net_spec();
        let kc = grid.dims * grid.categories;
        let policy = Learner::build(env.obs_dim, kc, config.learning_rate, &spec, &mut rng);
        let core = CriticArsm::new(
            &config.critic_settings(),
            env.obs_dim,
            grid.clone(),
            &policy.net,
            &mut rng,
        );
        Ok(Self {
            policy,
            core,
            config: config.clone(),
            acting: GridPolicy::new(grid),
            scalars: Scalars::new(SCALARS),
            entropy_coef: config.entropy_coef,
        })
    }

    /// π(·|obs): K rows of C action probabilities (Fig 3.5 draws them over training).
    pub fn action_probabilities(&mut self, obs: &[f64]) -> Result<Vec<f64>, TrainError> {
        let c = self.acting.grid.categories;
        let logits = self.acting.logits(self.policy.dense(), obs)?.to_vec();
        Ok(logits
            .chunks_exact(c)
            .flat_map(probrl_estimators::softmax)
            .collect())
    }

    /// The policy's logits φ = T_θ(obs) (K·C values).
    pub fn logits(&mut self, obs: &[f64]) -> Result<Vec<f64>, TrainError> {
        Ok(self.acting.logits(self.policy.dense(), obs)?.to_vec())
    }

    /// The action grid (bins, their values, the critic's encoding).
    pub fn grid(&self) -> &ActionGrid {
        &self.acting.grid
    }

    /// The critic's Q_ω(obs, a) for each action `bins` (K bins each).
    pub fn critic_values(&self, obs: &[f64], actions: &[Vec<usize>]) -> Vec<f64> {
        let grid = self.core.grid();
        let mut inputs = Vec::with_capacity(actions.len() * (obs.len() + grid.critic_width()));
        for bins in actions {
            inputs.extend(obs.iter().map(|&v| v as f32));
            grid.encode(bins, &mut inputs);
        }
        chunked_outputs(&self.core.critic.net, &inputs, actions.len())
            .into_iter()
            .map(f64::from)
            .collect()
    }

    /// The policy's parameter gradient Σ_t (∂φ_t/∂θ)ᵀ d_t of logit-space vectors `d`
    /// (`n × K × C`) at `n` observations: how a logit gradient moves θ.
    pub fn logit_to_parameter_gradient(
        &mut self,
        obs: &[f64],
        n: usize,
        d: &[f64],
    ) -> Result<Vec<f64>, TrainError> {
        self.policy.forward(obs, n);
        let d: Vec<f32> = d.iter().map(|&v| v as f32).collect();
        Ok(self
            .policy
            .gradient(&d)?
            .into_iter()
            .map(f64::from)
            .collect())
    }
}

impl OnPolicyAgent for Carsm {
    fn record_width(&self) -> usize {
        self.acting.record_width()
    }

    /// Alg. 5: ϖ_tk ~ Dir(1_C), a_tk = argmin ln ϖ − φ.
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f64],
        record: &mut [f64],
    ) -> Result<(), TrainError> {
        self.acting
            .act(self.policy.dense(), obs, deterministic, rng, action, record)
    }

    fn train(
        &mut self,
        rollout: &Rollout,
        ctx: &UpdateContext<'_>,
    ) -> Result<UpdateReport, TrainError> {
        let config = &self.config;
        let (logits, exps, bins) = self.acting.split(rollout);
        let mut rng = rng_for(ctx.seed, Stream::Update, ctx.update, 0, 0);
        // Schedules of the authors' code (options).
        let done_steps = ctx.update * config.n_steps as u64;
        if config.linear_lr_decay {
            let frac = 1.0 - done_steps as f64 / config.total_steps as f64;
            self.policy
                .set_learning_rate(config.learning_rate * frac.max(0.0));
            self.core
                .critic
                .set_learning_rate(config.critic_learning_rate * frac.max(0.0));
        }
        if config.reset_optimizers {
            self.policy.reset_optimizer();
            self.core.critic.reset_optimizer();
        }
        // 2. The critic on on- and off-policy targets; 3. the CARSM gradient (Alg. 6)
        // and one policy step.
        let settings = config.critic_settings();
        let estimate = self.core.estimate(
            rollout,
            &logits,
            &exps,
            &bins,
            &settings,
            config.true_action_value,
            &mut rng,
        )?;
        let current: Vec<f64> = self
            .policy
            .forward(&rollout.obs, rollout.len)
            .iter()
            .map(|&v| v as f64)
            .collect();
        let grid = self.core.grid();
        let (d_logits, policy_loss, entropy) = policy_loss(
            &current,
            &estimate.g,
            grid.dims,
            grid.categories,
            self.entropy_coef,
        );
        let gradient = self.policy.gradient(&d_logits)?;
        self.policy.apply(gradient.clone());
        // 4. Targets and λ.
        self.core.update_targets(&self.policy.net, &settings);
        self.scalars.add(&[
            ("losses/policy_loss", policy_loss),
            ("losses/critic_loss_before", estimate.critic_loss_before),
            ("losses/critic_loss", estimate.critic_loss),
            ("charts/entropy_coef", self.entropy_coef),
            (
                "charts/unique_pseudo_actions",
                estimate.stats.unique_pseudo_actions,
            ),
            ("charts/shut_down_share", estimate.stats.shut_down_share),
            ("critic/q_rmse_returns", estimate.diagnostics.q_rmse_returns),
            ("critic/q_bias_returns", estimate.diagnostics.q_bias_returns),
            ("critic/target_gap", estimate.diagnostics.target_gap),
        ]);
        self.entropy_coef *= match config.entropy_schedule {
            EntropySchedule::Exponential => config.entropy_decay,
            EntropySchedule::Authors => {
                1.0 - 0.5 * (done_steps as f64 / config.total_steps as f64).min(1.0)
            }
        };
        Ok(UpdateReport {
            extra_env_steps: 0,
            policy_gradient: gradient,
            entropy,
        })
    }
}

impl Trainable for Carsm {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for Carsm {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("policy", &mut self.policy)?;
        s.part("", &mut self.core)?;
        s.f64("carsm.entropy_coef", &mut self.entropy_coef)?;
        s.part("carsm.scalars", &mut self.scalars)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_loss_matches_finite_differences() {
        let logits = [
            0.3, -0.2, 1.0, 0.5, 0.1, -1.0, 0.7, 0.0, -0.4, 0.2, 0.9, -0.3,
        ];
        let g = [
            0.5, -1.0, 0.5, 0.0, 0.0, 0.0, 1.2, -0.4, -0.8, 0.3, 0.3, -0.6,
        ];
        // T = 2 states, K = 2 dimensions, C = 3.
        let (d, loss, _) = policy_loss(&logits, &g, 2, 3, 0.05);
        let h = 1e-6;
        for i in 0..logits.len() {
            let mut plus = logits;
            plus[i] += h;
            let fd = (policy_loss(&plus, &g, 2, 3, 0.05).1 - loss) / h;
            assert!((fd - d[i] as f64).abs() < 1e-5, "{i}: {fd} vs {}", d[i]);
        }
    }
}
