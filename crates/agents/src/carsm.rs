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
//!    ([`ArsmSample::sparse_gradient`]), and one step on
//!    −(1/TKC) Σ g_tkc φ_tkc − λ (1/TK) Σ H(π_tk) (the entropy bonus of §3.3).
//! 4. **Targets**: ω′ ← τω + (1 − τ)ω′ and θ′ ← τθ + (1 − τ)θ′; λ anneals.
//!
//! Box action spaces are discretised into C bins per dimension with the values of
//! [`probrl_envs::DiscretizeActions`] (§3.4); the critic sees those values, a native
//! `Discrete` action as its one-hot code.

use probrl_envs::{Space, bin_values};
use probrl_estimators::Rng;
use probrl_estimators::arsm::ArsmSample;
use probrl_estimators::categorical::{
    argmax, cumulative_into, log_softmax_into, sample_from_cumulative,
};
use probrl_estimators::swap::DirichletNoise;
use probrl_nn::{DenseMlp, Net, NetCache};
use probrl_run::Checkpoint;
use rayon::prelude::*;

use crate::algo_config;
use crate::episode::{Stream, rng_for};
use crate::episodic::{self, EnvShape, Init, Optimizer};
use crate::error::TrainError;
use crate::networks::{
    Actor, HiddenActivation, Learner, NetSpec, chunked_gradient, chunked_outputs,
    chunked_outputs_with, entropy_and_gradient, polyak_update,
};
use crate::offpolicy::ScalarMeans;
use crate::onpolicy::{OnPolicyAgent, Rollout, UpdateContext, UpdateReport};
use crate::registry::{AlgorithmEntry, RunRequest, Summary};
use crate::replay::{Minibatch, ReplayBuffer};
use crate::step_run::Trainable;

/// Which convention the soft target update follows (once per update, after the
/// policy step). With τ = 0.01 the text's targets are an average over the last ~100
/// updates (about 2·10⁵ environment steps at T = 2,048): most of a short run, so the
/// off-policy targets and the bootstrap values come from a critic and policy far behind
/// the online ones. The authors' code keeps 99% of the online weights — in effect no
/// target lag — and `reproduce carsm-ablation` measured that as the setting that
/// decides CARSM's learning on Fig 3.2's tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetUpdate {
    /// ω′ ← τω + (1 − τ)ω′ (§3.3, Lillicrap et al.).
    Dissertation,
    /// ω′ ← (1 − τ)ω + τω′, as the authors' code updates them (with τ = 0.01 the
    /// targets are almost the online networks).
    Authors,
}

/// The value F of the swaps that leave the true action unchanged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrueActionValue {
    /// The on-policy target y_t (Alg. 6 initialises F^t with y_t).
    Return,
    /// The critic's Q_ω(s_t, a_t), like every pseudo action.
    Critic,
}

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
    /// CARSM's hyperparameters. Defaults: the dissertation's [D] (§3.3, App. B.2.2),
    /// the authors' code [C], or probrl's [P].
    pub struct CarsmConfig {
        /// Discount factor γ. [D] 0.99
        pub gamma: f64 = 0.99,
        /// Hidden layer widths of the policy and of the critic. [D] 2×64
        pub hidden: Vec<usize> = vec![64, 64],
        /// Hidden activation: "relu" or "tanh". [D] tanh
        pub activation: HiddenActivation = HiddenActivation::Tanh,
        /// Initialisation: "pytorch" (uniform ±1/√fan_in) or "authors" (N(0, 0.3²), biases 0.1). [P] pytorch
        pub init: Init = Init::Pytorch,
        /// Optimiser: "adam" or "rmsprop". [C] adam
        pub optimizer: Optimizer = Optimizer::Adam,
        /// Policy learning rate β_policy. [D] grid {1, 3}e-2
        pub learning_rate: f64 = 0.01,
        /// Critic learning rate β_critic. [D] grid {1, 3}e-2
        pub critic_learning_rate: f64 = 0.01,
        /// Decay both learning rates linearly to 0 over total_steps. [C] true; [P] false
        pub linear_lr_decay: bool = false,
        /// Re-create both optimisers (Adam state to zero) every update. [C] true; [P] false
        pub reset_optimizers: bool = false,
        /// Critic steps per policy step, n_critic (full batch of L + T rows). [D] grid {50, 150}
        pub critic_steps: usize = 50,
        /// Initial entropy coefficient λ_0. [D] 0.01
        pub entropy_coef: f64 = 0.01,
        /// How λ anneals: "exponential" or "authors". [D] exponential
        pub entropy_schedule: EntropySchedule = EntropySchedule::Exponential,
        /// λ's factor per update under the exponential schedule. [P] 0.99 (the rate is not stated)
        pub entropy_decay: f64 = 0.99,
        /// Soft target-update coefficient τ. [D] 0.01
        pub tau: f64 = 0.01,
        /// Target-update convention: "authors" ((1 − τ)·online + τ·target) or "dissertation" (τ·online + (1 − τ)·target). [C] authors, chosen by `reproduce carsm-ablation` (the text's lags ~100 updates behind)
        pub target_update: TargetUpdate = TargetUpdate::Authors,
        /// Steps per update T (from one persistent environment). [D] 2048
        pub n_steps: usize = 2048,
        /// Off-policy targets per update L (0: L = T). [D] L = T
        pub off_policy_samples: usize = 0,
        /// Replay buffer capacity. [C] 1e5
        pub replay_size: usize = 100_000,
        /// Samples of ã ~ π′ for E Q′(s′, ã) (exact enumeration when C^K is not larger). [C] 100
        pub target_samples: usize = 100,
        /// Value of the swaps that keep the true action: "return" (y_t, Alg. 6) or "critic". [D] return
        pub true_action_value: TrueActionValue = TrueActionValue::Return,
        /// Bins per dimension C of a Box action space (§3.4; ignored for Discrete). [D] 11
        pub categories: usize = 11,
        /// Global gradient-norm clipping of both networks (0 = none). [C] 0
        pub max_grad_norm: f64 = 0.0,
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

/// How [`CriticArsm`] trains its critic and targets (from CARSM's or CARSM-TRPO's
/// config).
#[derive(Clone, Debug)]
pub struct CriticSettings {
    /// Discount γ.
    pub gamma: f64,
    /// The critic's network settings.
    pub spec: NetSpec,
    /// Critic learning rate.
    pub learning_rate: f64,
    /// Critic steps per update.
    pub steps: usize,
    /// Soft target-update coefficient τ.
    pub tau: f64,
    /// Target-update convention.
    pub target_update: TargetUpdate,
    /// Off-policy rows L per update (0: L = T).
    pub off_policy_samples: usize,
    /// Replay buffer capacity.
    pub replay_size: usize,
    /// Draws of ã ~ π′ for V′ (exact enumeration when C^K is not larger).
    pub target_samples: usize,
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
    built_in: BUILT_IN,
    validate: algo_config::validate::<CarsmConfig>,
    run,
};

fn run(request: &RunRequest) -> Result<Summary, TrainError> {
    episodic::run_request(request, |config: &CarsmConfig, env: &EnvShape, seed| {
        Ok(Box::new(Carsm::new(config, env, seed)?))
    })
}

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

/// The critic, its target, the target policy and the replay buffer: everything that
/// turns a rollout into CARSM's logit gradient g (T × K × C). CARSM-TRPO uses it
/// with TRPO's step instead of Adam's.
pub struct CriticArsm {
    /// Q_ω(s, a) on s ⊕ a.
    pub critic: Learner,
    target_critic: Net,
    target_policy: Net,
    replay: ReplayBuffer,
    grid: ActionGrid,
    obs_dim: usize,
    cache: NetCache,
    minibatch: Minibatch,
}

/// What [`CriticArsm::estimate`] gives an update.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// g_tkc, `T × K × C`.
    pub g: Vec<f64>,
    /// Pseudo-action counts and shut-down share.
    pub stats: GradientStats,
    /// The critic loss before its first step of the update.
    pub critic_loss_before: f64,
    /// The critic loss after its last step.
    pub critic_loss: f64,
    /// How the critic and its target stood on the rollout before the critic's steps.
    pub diagnostics: CriticDiagnostics,
}

/// The critic against the rollout's returns, and the target against the critic, on the
/// T fresh (s_t, a_t) rows before the update's critic steps: what the ablation of
/// the target-update convention reads (a lagging target shows as a large gap).
#[derive(Clone, Debug, Default)]
pub struct CriticDiagnostics {
    /// √mean (Q_ω(s_t, a_t) − y_t)², y_t the rollout's discounted returns (bootstrapped
    /// with V′ where the rollout cuts an episode).
    pub q_rmse_returns: f64,
    /// mean (Q_ω(s_t, a_t) − y_t): the critic's bias against those returns.
    pub q_bias_returns: f64,
    /// √mean (Q_ω′(s_t, a_t) − Q_ω(s_t, a_t))²: the target critic's distance.
    pub target_gap: f64,
}

/// What [`CriticArsm::logit_gradient`] measured.
#[derive(Clone, Debug, Default)]
pub struct GradientStats {
    /// Mean unique pseudo actions per state that differ from the true one.
    pub unique_pseudo_actions: f64,
    /// Share of (state, dimension) pairs shut down (g_tk· = 0, Theorem 5).
    pub shut_down_share: f64,
}

impl CriticArsm {
    /// The critic and targets for `obs_dim` observations and `grid` actions; the
    /// critic from `rng`, the target policy a copy of `policy`.
    pub fn new(
        settings: &CriticSettings,
        obs_dim: usize,
        grid: ActionGrid,
        policy: &Net,
        rng: &mut Rng,
    ) -> Self {
        let critic = Learner::build(
            obs_dim + grid.critic_width(),
            1,
            settings.learning_rate,
            &settings.spec,
            rng,
        );
        Self {
            target_critic: critic.net.clone(),
            critic,
            target_policy: policy.clone(),
            replay: ReplayBuffer::new(settings.replay_size, obs_dim, grid.critic_width(), &[]),
            grid,
            obs_dim,
            cache: NetCache::default(),
            minibatch: Minibatch::default(),
        }
    }

    /// The action grid.
    pub fn grid(&self) -> &ActionGrid {
        &self.grid
    }

    /// V′(s) = E_{ã~π′(·|s)} Q′(s, ã) at `n` observations (f32 rows): by enumeration
    /// when C^K ≤ `samples`, else the mean over `samples` draws of ã ~ π′ from `rng`.
    ///
    /// The draws are taken from `rng` first, in the order state, draw, dimension; the
    /// critic's input rows are then built inside its parallel chunks.
    pub fn target_values(
        &mut self,
        obs: &[f32],
        n: usize,
        samples: usize,
        rng: &mut Rng,
    ) -> Vec<f64> {
        let (k_dims, c, d) = (self.grid.dims, self.grid.categories, self.obs_dim);
        let joint = self.grid.joint_actions();
        let exact = joint <= samples;
        let per_state = if exact { joint } else { samples };
        let (policy, cache) = (&self.target_policy, &mut self.cache);
        // The draws need the generator alone: one thread takes them while the others
        // compute π′.
        let (probs, uniforms) = rayon::join(
            || {
                policy.forward(obs, n, cache);
                let logits = cache.output();
                // π′(·|s) per state and dimension, `n × K × C`: the probabilities to
                // weight the enumerated actions, the cumulative sums to draw from.
                let mut probs = vec![0.0; n * k_dims * c];
                probs
                    .par_chunks_mut(c.max(1))
                    .zip(logits.par_chunks(c.max(1)))
                    .for_each_init(
                        || (Vec::new(), Vec::new(), Vec::new()),
                        |(row, p, log_p), (out, logit_row)| {
                            row.clear();
                            row.extend(logit_row.iter().map(|&v| v as f64));
                            log_softmax_into(row, p, log_p);
                            if exact {
                                out.copy_from_slice(p);
                            } else {
                                cumulative_into(p, out);
                            }
                        },
                    );
                probs
            },
            || {
                let mut u = Vec::new();
                if !exact {
                    u.resize(n * samples * k_dims, 0.0);
                    rng.fill_uniform(&mut u);
                }
                u
            },
        );
        let grid = &self.grid;
        // Row r scores joint action r mod per_state (enumerated in base C, dimension 0
        // first) or draw r mod per_state of state r / per_state.
        let bins_of = |r: usize, bins: &mut [usize]| {
            let p = &probs[(r / per_state) * k_dims * c..];
            let mut rest = r % per_state;
            for (k, b) in bins.iter_mut().enumerate() {
                *b = if exact {
                    let b = rest % c;
                    rest /= c;
                    b
                } else {
                    sample_from_cumulative(&p[k * c..(k + 1) * c], uniforms[r * k_dims + k])
                };
            }
        };
        let q = chunked_outputs_with(&self.target_critic, n * per_state, |rows, out| {
            let mut bins = vec![0usize; k_dims];
            for r in rows {
                let i = r / per_state;
                out.extend_from_slice(&obs[i * d..(i + 1) * d]);
                bins_of(r, &mut bins);
                grid.encode(&bins, out);
            }
        });
        let mut bins = vec![0usize; k_dims];
        q.chunks(per_state)
            .enumerate()
            .map(|(i, q)| {
                q.iter()
                    .enumerate()
                    .map(|(m, &q)| {
                        let weight = if exact {
                            bins_of(i * per_state + m, &mut bins);
                            let p = &probs[i * k_dims * c..];
                            bins.iter()
                                .enumerate()
                                .fold(1.0, |w, (k, &b)| w * p[k * c + b])
                        } else {
                            1.0 / samples as f64
                        };
                        q as f64 * weight
                    })
                    .sum()
            })
            .collect()
    }

    /// Stores the rollout's transitions (Alg. 5) and returns the on-policy targets
    /// y_t: discounted returns within each episode, bootstrapped with V′ where the
    /// rollout or a time limit cut one.
    pub fn store_and_targets(
        &mut self,
        rollout: &Rollout,
        bins: &[usize],
        settings: &CriticSettings,
        rng: &mut Rng,
    ) -> Vec<f64> {
        let (k_dims, d) = (self.grid.dims, self.obs_dim);
        let segments = rollout.segments();
        let mut action = Vec::with_capacity(self.grid.critic_width());
        for s in &segments {
            for t in s.start..s.start + s.len {
                let next = if t + 1 < s.start + s.len {
                    &rollout.obs[(t + 1) * d..(t + 2) * d]
                } else {
                    s.final_obs
                };
                action.clear();
                self.grid
                    .encode(&bins[t * k_dims..(t + 1) * k_dims], &mut action);
                let terminal = t + 1 == s.start + s.len && s.terminated;
                self.replay.push(
                    &rollout.obs[t * d..(t + 1) * d],
                    &action,
                    rollout.rewards[t],
                    next,
                    terminal,
                    &[],
                );
            }
        }
        let cut: Vec<f32> = segments
            .iter()
            .flat_map(|s| s.final_obs.iter().map(|&v| v as f32))
            .collect();
        let bootstrap = self.target_values(&cut, segments.len(), settings.target_samples, rng);
        rollout.discounted_returns(settings.gamma, &bootstrap)
    }

    /// `steps` full-batch critic steps on Σ_ℓ (y_ℓ^off − Q(s_ℓ, a_ℓ))² + Σ_t
    /// (y_t^on − Q(s_t, a_t))² (as a mean), with L off-policy rows from the replay
    /// buffer; returns the loss before the first step and after the last, and the
    /// critic's diagnostics before its steps.
    pub fn train_critic(
        &mut self,
        rollout: &Rollout,
        bins: &[usize],
        on_targets: &[f64],
        settings: &CriticSettings,
        rng: &mut Rng,
    ) -> Result<(f64, f64, CriticDiagnostics), TrainError> {
        let (k_dims, d) = (self.grid.dims, self.obs_dim);
        let mut mb = std::mem::take(&mut self.minibatch);
        let off_samples = if settings.off_policy_samples == 0 {
            rollout.len
        } else {
            settings.off_policy_samples
        };
        self.replay.sample_into(off_samples, rng, &mut mb);
        let next_values = self.target_values(&mb.next_obs, mb.len, settings.target_samples, rng);
        let width = d + self.grid.critic_width();
        let rows = mb.len + rollout.len;
        let mut inputs = Vec::with_capacity(rows * width);
        let mut targets = Vec::with_capacity(rows);
        let a = self.grid.critic_width();
        for (i, next_value) in next_values.iter().enumerate() {
            inputs.extend_from_slice(&mb.obs[i * d..(i + 1) * d]);
            inputs.extend_from_slice(&mb.actions[i * a..(i + 1) * a]);
            let done = f64::from(mb.terminated[i]);
            targets.push(mb.rewards[i] as f64 + settings.gamma * (1.0 - done) * next_value);
        }
        let off_rows = mb.len;
        self.minibatch = mb;
        for t in 0..rollout.len {
            inputs.extend(rollout.obs[t * d..(t + 1) * d].iter().map(|&v| v as f32));
            self.grid
                .encode(&bins[t * k_dims..(t + 1) * k_dims], &mut inputs);
            targets.push(on_targets[t]);
        }
        let diagnostics = self.diagnose(&inputs[off_rows * width..], on_targets);
        let (mut first, mut last) = (f64::NAN, f64::NAN);
        let scale = 2.0 / rows as f64;
        for step in 0..settings.steps {
            let (gradient, loss) =
                chunked_gradient(&self.critic.net, &inputs, rows, |start, q: &[f32]| {
                    let mut loss = 0.0;
                    let d_q = q
                        .iter()
                        .zip(&targets[start..])
                        .map(|(&q, &y)| {
                            let e = q as f64 - y;
                            loss += e * e;
                            (scale * e) as f32
                        })
                        .collect();
                    (d_q, loss)
                })?;
            let loss = loss / rows as f64;
            if step == 0 {
                first = loss;
            }
            last = loss;
            self.critic.apply(gradient);
        }
        Ok((first, last, diagnostics))
    }

    /// [`CriticDiagnostics`] on the critic input rows `inputs` of the fresh steps and
    /// their returns `returns`.
    fn diagnose(&self, inputs: &[f32], returns: &[f64]) -> CriticDiagnostics {
        let n = returns.len();
        if n == 0 {
            return CriticDiagnostics::default();
        }
        let online = chunked_outputs(&self.critic.net, inputs, n);
        let target = chunked_outputs(&self.target_critic, inputs, n);
        let (mut squared, mut bias, mut gap) = (0.0, 0.0, 0.0);
        for ((&q, &q_target), &y) in online.iter().zip(&target).zip(returns) {
            let e = f64::from(q) - y;
            squared += e * e;
            bias += e;
            gap += (f64::from(q_target) - f64::from(q)).powi(2);
        }
        let n = n as f64;
        CriticDiagnostics {
            q_rmse_returns: (squared / n).sqrt(),
            q_bias_returns: bias / n,
            target_gap: (gap / n).sqrt(),
        }
    }

    /// One update's critic work and CARSM's logit gradient, as CARSM and CARSM-TRPO
    /// run it: store the rollout and its on-policy targets, train the critic on them
    /// and on L replayed rows, then [`CriticArsm::logit_gradient`] on the rollout's
    /// recorded logits and noise, F of the unchanged swaps per `true_action_value`.
    #[allow(clippy::too_many_arguments)]
    pub fn estimate(
        &mut self,
        rollout: &Rollout,
        logits: &[f64],
        exponentials: &[f64],
        bins: &[usize],
        settings: &CriticSettings,
        true_action_value: TrueActionValue,
        rng: &mut Rng,
    ) -> Result<Estimate, TrainError> {
        let on_targets = self.store_and_targets(rollout, bins, settings, rng);
        let (critic_loss_before, critic_loss, diagnostics) =
            self.train_critic(rollout, bins, &on_targets, settings, rng)?;
        let true_values = match true_action_value {
            TrueActionValue::Return => Some(on_targets.as_slice()),
            TrueActionValue::Critic => None,
        };
        let (g, stats) = self.logit_gradient(&rollout.obs, logits, exponentials, true_values)?;
        Ok(Estimate {
            g,
            stats,
            critic_loss_before,
            critic_loss,
            diagnostics,
        })
    }

    /// CARSM's gradient of E[Q] with respect to the `T × K × C` logits φ (Alg. 6):
    /// per state the sparse ARSM draw from the recorded noise, the critic's values of
    /// its unique pseudo actions (one batch over all states), and g_tkc (zero for a
    /// shut-down dimension); F of the unchanged swaps is `true_values[t]`, or the
    /// critic's Q(s_t, a_t) when `true_values` is `None`.
    pub fn logit_gradient(
        &mut self,
        obs: &[f64],
        logits: &[f64],
        exponentials: &[f64],
        true_values: Option<&[f64]>,
    ) -> Result<(Vec<f64>, GradientStats), TrainError> {
        let (k_dims, c, d) = (self.grid.dims, self.grid.categories, self.obs_dim);
        let kc = k_dims * c;
        let n = logits.len() / kc;
        let samples: Vec<ArsmSample> = (0..n)
            .into_par_iter()
            .map(|t| {
                let noise =
                    DirichletNoise::from_exponentials(&exponentials[t * kc..(t + 1) * kc], c);
                ArsmSample::from_noise(&logits[t * kc..(t + 1) * kc], c, &noise)
            })
            .collect::<Result<_, _>>()?;
        let with_true = usize::from(true_values.is_none());
        // One critic batch; state t's rows start at starts[t]: its true action (when
        // the critic scores it), then its unique pseudo actions.
        let mut starts = Vec::with_capacity(n + 1);
        starts.push(0);
        for s in &samples {
            starts.push(starts[starts.len() - 1] + with_true + s.actions().len());
        }
        let rows = starts[n];
        let grid = &self.grid;
        let q: Vec<f64> = chunked_outputs_with(&self.critic.net, rows, |range, out| {
            let mut t = starts.partition_point(|&s| s <= range.start) - 1;
            for r in range {
                while starts[t + 1] <= r {
                    t += 1;
                }
                let actions = samples[t].actions();
                let i = r - starts[t];
                let action = if i < with_true {
                    actions.true_action()
                } else {
                    actions.pseudo_action(i - with_true)
                };
                out.extend(obs[t * d..(t + 1) * d].iter().map(|&v| v as f32));
                grid.encode(action, out);
            }
        })
        .into_iter()
        .map(f64::from)
        .collect();
        let mut gradient = Vec::with_capacity(n * kc);
        let (mut offset, mut pseudo_total, mut shut) = (0, 0usize, 0usize);
        for (t, s) in samples.iter().enumerate() {
            let m = s.actions().len();
            let true_value = match true_values {
                Some(v) => v[t],
                None => {
                    offset += 1;
                    q[offset - 1]
                }
            };
            gradient.extend(s.sparse_gradient(true_value, &q[offset..offset + m])?);
            offset += m;
            pseudo_total += m;
            shut += (0..k_dims).filter(|&k| s.is_shut_down(k)).count();
        }
        let stats = GradientStats {
            unique_pseudo_actions: pseudo_total as f64 / n.max(1) as f64,
            shut_down_share: shut as f64 / (n * k_dims).max(1) as f64,
        };
        Ok((gradient, stats))
    }

    /// The soft target updates of the critic and the target policy.
    pub fn update_targets(&mut self, policy: &Net, settings: &CriticSettings) {
        let tau = match settings.target_update {
            TargetUpdate::Dissertation => settings.tau,
            TargetUpdate::Authors => 1.0 - settings.tau,
        } as f32;
        polyak_update(
            self.target_critic.params_mut(),
            self.critic.net.params(),
            tau,
        );
        polyak_update(self.target_policy.params_mut(), policy.params(), tau);
    }

    /// Adds the critic, the targets and the replay buffer to a checkpoint.
    pub fn save(&self, ckpt: &mut Checkpoint) {
        self.critic.save("critic", ckpt);
        ckpt.put_tensor("target_critic.params", self.target_critic.params());
        ckpt.put_tensor("target_policy.params", self.target_policy.params());
        self.replay.save("replay", ckpt);
    }

    /// Restores what [`CriticArsm::save`] wrote.
    pub fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        let bad = |m: String| TrainError::Config(format!("checkpoint: {m}"));
        self.critic.load("critic", ckpt)?;
        self.target_critic
            .set_params(ckpt.tensor("target_critic.params")?)
            .map_err(bad)?;
        self.target_policy
            .set_params(ckpt.tensor("target_policy.params")?)
            .map_err(bad)?;
        self.replay.load("replay", ckpt)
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
    scalars: ScalarMeans,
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
            scalars: ScalarMeans::default(),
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

    /// The policy's loss derivative with respect to its `T × K × C` logits, given g:
    /// ∂/∂φ of −(1/TKC) Σ g φ − λ (1/TK) Σ H(π_tk). Returns (derivative, loss, mean
    /// entropy per dimension).
    pub fn policy_loss(
        logits: &[f64],
        g: &[f64],
        dims: usize,
        categories: usize,
        entropy_coef: f64,
    ) -> (Vec<f32>, f64, f64) {
        let rows = logits.len() / categories;
        let n = rows / dims;
        let inv_tkc = 1.0 / (n * dims * categories) as f64;
        let inv_tk = 1.0 / rows as f64;
        let (mut probs, mut log_probs) = (Vec::new(), Vec::new());
        let mut d = vec![0.0f64; logits.len()];
        let (mut loss, mut entropy) = (0.0, 0.0);
        for r in 0..rows {
            let range = r * categories..(r + 1) * categories;
            let (phi, g, d) = (&logits[range.clone()], &g[range.clone()], &mut d[range]);
            for ((d, &g), &phi) in d.iter_mut().zip(g).zip(phi) {
                *d = -g * inv_tkc;
                loss -= g * phi * inv_tkc;
            }
            log_softmax_into(phi, &mut probs, &mut log_probs);
            let h = entropy_and_gradient(&probs, &log_probs, -entropy_coef * inv_tk, d);
            loss -= entropy_coef * inv_tk * h;
            entropy += h;
        }
        (
            d.iter().map(|&v| v as f32).collect(),
            loss,
            entropy * inv_tk,
        )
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
        let (d_logits, policy_loss, entropy) = Self::policy_loss(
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
            policy_loss,
            estimate.critic_loss_before,
            estimate.critic_loss,
            self.entropy_coef,
            estimate.stats.unique_pseudo_actions,
            estimate.stats.shut_down_share,
            estimate.diagnostics.q_rmse_returns,
            estimate.diagnostics.q_bias_returns,
            estimate.diagnostics.target_gap,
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
        self.scalars.take(SCALARS.len())
    }

    fn save(&self, ckpt: &mut Checkpoint) {
        self.policy.save("policy", ckpt);
        self.core.save(ckpt);
        ckpt.put_f64s("carsm.entropy_coef", &[self.entropy_coef]);
        self.scalars.save("carsm.scalars", ckpt);
    }

    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.policy.load("policy", ckpt)?;
        self.core.load(ckpt)?;
        self.entropy_coef = ckpt.f64s("carsm.entropy_coef")?[0];
        self.scalars.load("carsm.scalars", ckpt)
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
        let (d, loss, _) = Carsm::policy_loss(&logits, &g, 2, 3, 0.05);
        let h = 1e-6;
        for i in 0..logits.len() {
            let mut plus = logits;
            plus[i] += h;
            let fd = (Carsm::policy_loss(&plus, &g, 2, 3, 0.05).1 - loss) / h;
            assert!((fd - d[i] as f64).abs() < 1e-5, "{i}: {fd} vs {}", d[i]);
        }
    }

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
