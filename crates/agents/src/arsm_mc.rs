//! ARSM-MC and ARS-MC: the ARSM policy gradient with Monte-Carlo pseudo-action
//! rollouts, Algorithm 4 of the dissertation (Prop 4, eqs. 2.10–2.12).
//!
//! Per update (one episode):
//! 1. run the true trajectory, a_t = argmin_i ln ϖ_ti − φ_ti with ϖ_t ~ Dir(1_C);
//! 2. visit the time steps in random order and add t to the rollout set H while the
//!    unique pseudo actions S_t (those ≠ a_t) still fit in S_max (lines 62–75);
//! 3. for every t ∈ H and ã ∈ S_t, Q̂(s_t, ã) by one rollout from the snapshot of s_t
//!    following the current policy with fresh noise — all rollouts in parallel, each
//!    with its own RNG stream, so the result does not depend on the thread count;
//! 4. g_t from eq. 2.12 (ARSM) or eq. 2.11 (ARS, one random reference category), with
//!    Q̂(s_t, a_t) the true trajectory's return-to-go;
//! 5. ascend ∇_θ Σ_{t∈H} Σ_c g_tc φ_tc (line 85), plus the entropy bonus if set.

use rayon::prelude::*;

use probrl_estimators::swap::DirichletNoise;
use probrl_estimators::{ArsSample, ArsmSample, Rng};

use crate::algo_config;
use crate::checkpoint::{Checkpointable, State};
use crate::episode::{Stream, discrete_actions, rng_for, rollout_return};
use crate::episodic::{self, EnvShape, Init, Optimizer};
use crate::error::TrainError;
use crate::grid_policy::{ActionGrid, GridPolicy};
use crate::metrics::Scalars;
use crate::networks::{HiddenActivation, Learner, NetSpec, entropy_and_gradient};
use crate::onpolicy::{OnPolicyAgent, Rollout, UpdateContext, UpdateReport};
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;
use probrl_estimators::categorical::log_softmax_into;

crate::episodic_config! {
    /// ARSM-MC's and ARS-MC's hyperparameters. Defaults: the dissertation's \[D\]
    /// (§2.4.4) or the authors' code \[C\] (github.com/ARM-gradient/ARSM, rl/RL_ARSM.py).
    pub struct ArsmMcConfig {
        /// Discount factor γ of the rollouts' returns. \[D\] 0.99
        pub gamma: f64 = 0.99,
        /// Hidden layer widths of the policy. \[D\] 2×10
        pub hidden: Vec<usize> = vec![10, 10],
        /// Hidden activation: "relu" or "tanh". \[D\] relu
        pub activation: HiddenActivation = HiddenActivation::Relu,
        /// Initialisation: "pytorch" (uniform ±1/√fan_in) or "authors" (N(0, 0.3²), biases 0.1). \[C\] authors
        pub init: Init = Init::Authors,
        /// Optimiser: "adam" or "rmsprop". \[D\] grid {Adam, RMSProp}; \[C\] Adam
        pub optimizer: Optimizer = Optimizer::Adam,
        /// Policy learning rate. \[D\] grid {1, 3, 10, 30}e-3; \[C\] 0.03
        pub learning_rate: f64 = 0.03,
        /// Entropy bonus coefficient (0 disables). \[C\] 0
        pub entropy_coef: f64 = 0.0,
        /// Global gradient-norm clipping (0 = none). \[P\] 0
        pub max_grad_norm: f64 = 0.0,
        /// Maximum state–pseudo-action rollouts per update, S_max. \[D\] 16 / 64 / 1024 for CartPole / Acrobot / LunarLander
        pub max_rollouts: usize = 16,
        /// Re-draw the policy while an update's gradient is exactly zero during the first this many episodes (a bad initialisation learns nothing). \[C\] 25
        pub reinit_zero_gradient_episodes: u64 = 25,
    }

    batch(batch_steps: 0, n_steps: 0)

    check(self) {
        episodic::check_common(
            self.gamma,
            &self.hidden,
            &[("learning_rate", self.learning_rate)],
            &[("entropy_coef", self.entropy_coef), ("max_grad_norm", self.max_grad_norm)],
        )?;
        algo_config::at_least_one(&[("max_rollouts", self.max_rollouts as u64)])?;
        Ok(())
    }
}

impl ArsmMcConfig {
    fn net_spec(&self) -> NetSpec {
        episodic::net_spec(
            &self.hidden,
            self.activation,
            self.init,
            self.optimizer,
            self.max_grad_norm,
        )
    }
}

/// Per-environment config files, `configs/arsm-mc/<env>.toml` (ARS-MC reads the same).
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("arsm-mc":
    "CartPole-v1", "CartPole-v0", "Acrobot-v1", "LunarLander-v3");

/// Which swap estimator turns the rollouts into a gradient.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// All C(C−1)/2 swaps merged (eq. 2.12).
    Arsm,
    /// One random reference category per step (eq. 2.11).
    Ars,
}

/// The swaps of one time step in the rollout set.
enum StepSample {
    Arsm(ArsmSample),
    Ars(ArsSample),
}

impl StepSample {
    fn pseudo_actions(&self) -> Vec<usize> {
        let set = match self {
            Self::Arsm(s) => s.actions(),
            Self::Ars(s) => s.actions(),
        };
        set.pseudo_actions().map(|a| a[0]).collect()
    }

    fn gradient(&self, true_q: f64, pseudo_q: &[f64]) -> Vec<f64> {
        match self {
            Self::Arsm(s) => s.gradient(true_q, pseudo_q),
            Self::Ars(s) => s.gradient(true_q, pseudo_q),
        }
        .expect("one Q per unique pseudo action")
    }
}

/// The ARSM-MC / ARS-MC agent: a policy network and nothing else (no baseline, no
/// critic: "try-and-see self-critic").
pub struct ArsmMc {
    variant: Variant,
    policy: Learner,
    config: ArsmMcConfig,
    inputs: usize,
    acting: GridPolicy,
    scalars: Scalars,
}

impl ArsmMc {
    /// The agent for `inputs`-dimensional observations and `actions` categories, its
    /// policy initialised from the run seed.
    pub fn new(
        variant: Variant,
        config: &ArsmMcConfig,
        inputs: usize,
        actions: usize,
        seed: u64,
    ) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        Self {
            variant,
            policy: Learner::build(
                inputs,
                actions,
                config.learning_rate,
                &config.net_spec(),
                &mut rng,
            ),
            config: config.clone(),
            inputs,
            acting: GridPolicy::new(ActionGrid::discrete(actions)),
            scalars: Scalars::new(SCALARS),
        }
    }

    /// The policy's logits at `obs`.
    pub fn logits(&mut self, obs: &[f64]) -> Result<Vec<f64>, TrainError> {
        Ok(self.acting.logits(self.policy.dense(), obs)?.to_vec())
    }
}

/// The agent of an ARSM-MC (or ARS-MC) run, for training and for loading alike.
fn make(
    variant: Variant,
    name: &str,
) -> impl Fn(&ArsmMcConfig, &EnvShape, u64) -> Result<Box<dyn OnPolicyAgent>, TrainError> + '_ {
    move |config, env, seed| {
        let actions = discrete_actions(&env.action_space, name)?;
        Ok(Box::new(ArsmMc::new(
            variant,
            config,
            env.obs_dim,
            actions,
            seed,
        )))
    }
}

/// The registry's entry for `probrl train arsm-mc`.
pub const ENTRY_ARSM: AlgorithmEntry = AlgorithmEntry {
    name: "arsm-mc",
    about: "ARSM policy gradient with Monte-Carlo pseudo-action rollouts (Algorithm 4; Discrete actions)",
    describe: algo_config::describe::<ArsmMcConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<ArsmMcConfig>,
    run: |request| episodic::run_request(request, make(Variant::Arsm, "arsm-mc")),
    load: |request| episodic::load_request(request, make(Variant::Arsm, "arsm-mc")),
};

/// The registry's entry for `probrl train ars-mc`.
pub const ENTRY_ARS: AlgorithmEntry = AlgorithmEntry {
    name: "ars-mc",
    about: "ARS-MC: one random reference category per step (eq. 2.11; Discrete actions)",
    describe: algo_config::describe::<ArsmMcConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<ArsmMcConfig>,
    run: |request| episodic::run_request(request, make(Variant::Ars, "ars-mc")),
    load: |request| episodic::load_request(request, make(Variant::Ars, "ars-mc")),
};

/// Scalars ARSM-MC reports per update, in CSV order.
const SCALARS: &[&str] = &[
    "arsm/rollout_set_size",
    "arsm/unique_pseudo_actions",
    "arsm/rollout_steps",
    "arsm/pseudo_action_proportion",
];

impl OnPolicyAgent for ArsmMc {
    fn record_width(&self) -> usize {
        self.acting.record_width()
    }

    fn needs_snapshots(&self) -> bool {
        true
    }

    /// Line 60: a_t = argmin_i ln ϖ_ti − φ_ti, ϖ_t ~ Dir(1_C); records φ_t and the noise.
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
        episode: &Rollout,
        ctx: &UpdateContext<'_>,
    ) -> Result<UpdateReport, TrainError> {
        let episode_index = ctx.first_episode;
        let horizon = episode.len;
        let c = self.acting.grid.categories;
        let returns = episode.returns_to_go(self.config.gamma);
        let (all_logits, exponentials, _) = self.acting.split(episode);
        let logits_of = |t: usize| &all_logits[t * c..(t + 1) * c];
        // Lines 61–75: the rollout set H within the budget S_max.
        let mut update_rng = rng_for(ctx.seed, Stream::Update, episode_index, 0, 0);
        let mut order: Vec<usize> = (0..horizon).collect();
        update_rng.shuffle(&mut order);
        let mut rollout_set: Vec<(usize, StepSample, Vec<usize>)> = Vec::new();
        let mut budget_used = 0usize;
        let (mut proportion_sum, mut visited) = (0.0, 0usize);
        for &t in &order {
            visited += 1;
            let logits = logits_of(t);
            let noise = &DirichletNoise::from_exponentials(&exponentials[t * c..(t + 1) * c], c);
            let sample = match self.variant {
                Variant::Arsm => {
                    let s = ArsmSample::from_noise(logits, c, noise)
                        .map_err(|e| TrainError::NonFinite(e.to_string()))?;
                    proportion_sum += s.pseudo_action_proportion();
                    StepSample::Arsm(s)
                }
                Variant::Ars => {
                    let reference = vec![update_rng.below(c)];
                    StepSample::Ars(
                        ArsSample::from_noise(logits, c, noise, reference)
                            .map_err(|e| TrainError::NonFinite(e.to_string()))?,
                    )
                }
            };
            let pseudo = sample.pseudo_actions();
            if budget_used + pseudo.len() > self.config.max_rollouts {
                break;
            }
            budget_used += pseudo.len();
            if !pseudo.is_empty() {
                rollout_set.push((t, sample, pseudo));
            }
        }

        // Lines 76–82: one rollout per (t, unique pseudo action), in parallel.
        let jobs: Vec<(usize, usize, usize)> = rollout_set
            .iter()
            .enumerate()
            .flat_map(|(h, (t, _, pseudo))| pseudo.iter().map(move |&a| (h, *t, a)))
            .collect();
        let net = self.policy.dense();
        let results: Vec<Result<(f64, u64), TrainError>> = jobs
            .par_iter()
            .map(|&(_, t, a)| {
                let mut rng = rng_for(ctx.seed, Stream::Rollout, episode_index, t as u64, a as u64);
                rollout_return(
                    ctx.envs,
                    &episode.snapshots[t],
                    a,
                    net,
                    self.config.gamma,
                    &mut rng,
                )
            })
            .collect();
        let mut pseudo_q: Vec<Vec<f64>> = rollout_set
            .iter()
            .map(|(_, _, p)| Vec::with_capacity(p.len()))
            .collect();
        let mut rollout_steps = 0u64;
        for (&(h, _, _), result) in jobs.iter().zip(results) {
            let (q, steps) = result?;
            pseudo_q[h].push(q);
            rollout_steps += steps;
        }

        // Line 85: d(−Σ g·φ)/dφ = −g on the rollout set, plus the entropy bonus.
        let mut d_logits = vec![0.0f64; horizon * c];
        for ((t, sample, _), q) in rollout_set.iter().zip(&pseudo_q) {
            let g = sample.gradient(returns[*t], q);
            for (d, gi) in d_logits[t * c..(t + 1) * c].iter_mut().zip(g) {
                *d = -gi;
            }
        }
        let (mut probs, mut log_probs) = (Vec::new(), Vec::new());
        let mut entropy_sum = 0.0;
        for t in 0..horizon {
            log_softmax_into(logits_of(t), &mut probs, &mut log_probs);
            // Loss −α·H: its derivative is −α·∂H/∂φ.
            entropy_sum += entropy_and_gradient(
                &probs,
                &log_probs,
                -self.config.entropy_coef,
                &mut d_logits[t * c..(t + 1) * c],
            );
        }
        self.policy.forward(&episode.obs, horizon);
        let d32: Vec<f32> = d_logits.iter().map(|&d| d as f32).collect();
        let gradient = self.policy.gradient(&d32)?;
        // The ARSM part of the logit gradient, before the entropy term: zero up to the
        // rounding of Q̂ sums when no pseudo action changes the return.
        let mut arsm_signal = 0.0f64;
        for ((t, _, _), q) in rollout_set.iter().zip(&pseudo_q) {
            for v in q {
                arsm_signal = arsm_signal.max((v - returns[*t]).abs());
            }
        }
        if episode_index < self.config.reinit_zero_gradient_episodes
            && arsm_signal <= 1e-9 * (1.0 + returns[0].abs())
        {
            // The authors' remedy for an initialisation that learns nothing: a new one.
            let mut rng = rng_for(ctx.seed, Stream::Init, episode_index + 1, 0, 0);
            let spec = self.config.net_spec();
            self.policy =
                Learner::build(self.inputs, c, self.config.learning_rate, &spec, &mut rng);
        } else {
            self.policy.apply(gradient.clone());
        }

        let unique = jobs.len();
        self.scalars.add(&[
            ("arsm/rollout_set_size", rollout_set.len() as f64),
            ("arsm/unique_pseudo_actions", unique as f64),
            ("arsm/rollout_steps", rollout_steps as f64),
            (
                "arsm/pseudo_action_proportion",
                if self.variant == Variant::Arsm {
                    proportion_sum / visited.max(1) as f64
                } else {
                    f64::NAN
                },
            ),
        ]);
        Ok(UpdateReport {
            extra_env_steps: rollout_steps,
            policy_gradient: gradient,
            entropy: entropy_sum / horizon as f64,
        })
    }
}

impl Trainable for ArsmMc {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for ArsmMc {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("policy", &mut self.policy)?;
        s.part("arsm.scalars", &mut self.scalars)
    }
}
