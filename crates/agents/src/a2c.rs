//! A2C (Mnih et al. 2016) as the dissertation's baseline (App. B.2.2): a policy and a
//! state-value critic, normalised GAE advantages, the joint loss
//! L = L_policy + c·L_value − α·H, and `update_iterations` (v_iter = 10) gradient steps
//! on each batch — whole episodes (Fig 2.3) or `n_steps` from a persistent
//! environment (Ch. 3's T = 2,048).
//!
//! Two policy families: a categorical policy over K × C actions ([`A2c`]; a Discrete
//! space, or a Box discretised into bins), and for Box action spaces a diagonal
//! Gaussian ([`A2cGaussian`], `policy = "gaussian"`) — the continuous baseline CARSM
//! is compared with (§3.4.1). The Gaussian's network gives the mean μ(s); log σ is a
//! state-independent learned vector (initialised to 0, as Stable-Baselines3 does).
//! Actions a ~ N(μ, σ²) are clipped to the box for the environment, while the
//! log-likelihood uses the unclipped a. Both share the loss, GAE and critic.

use probrl_envs::Space;
use probrl_estimators::Rng;
use probrl_nn::{FlatOptimizer, FlatOptimizerKind};

use crate::advantages::{critic_step, normalised_gae};
use crate::algo_config;
use crate::checkpoint::{Checkpointable, State};
use crate::episode::{Stream, rng_for};
use crate::episodic::{self, EnvShape, Init, Optimizer};
use crate::error::TrainError;
use crate::grid_policy::{ActionGrid, GridPolicy, PolicyKind};
use crate::metrics::Scalars;
use crate::networks::{
    Actor, HiddenActivation, Learner, NetSpec, gaussian_act, policy_gradient_loss,
};
use crate::onpolicy::{OnPolicyAgent, Rollout, UpdateContext, UpdateReport};
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;

crate::episodic_config! {
    /// A2C's hyperparameters (categorical or diagonal-Gaussian policy). Defaults: the
    /// dissertation's \[D\] (§2.4.4, App. B.2.2) or probrl's \[P\].
    pub struct A2cConfig {
        /// Discount factor γ. \[D\] 0.99
        pub gamma: f64 = 0.99,
        /// Hidden layer widths of the policy and of the critic. \[D\] 2×10 (Ch. 2)
        pub hidden: Vec<usize> = vec![10, 10],
        /// Hidden activation: "relu" or "tanh". \[D\] relu
        pub activation: HiddenActivation = HiddenActivation::Relu,
        /// Initialisation: "pytorch" (uniform ±1/√fan_in) or "authors" (N(0, 0.3²), biases 0.1). \[P\] pytorch
        pub init: Init = Init::Pytorch,
        /// Optimiser: "adam" or "rmsprop". \[D\] grid {Adam, RMSProp}
        pub optimizer: Optimizer = Optimizer::Adam,
        /// Policy learning rate. \[D\] grid {1, 3, 10, 30}e-3
        pub learning_rate: f64 = 0.01,
        /// Critic learning rate. \[D\] one optimiser for L = L_policy + 0.5 L_value
        pub critic_learning_rate: f64 = 0.01,
        /// Entropy bonus coefficient α (0 disables). \[P\] 0; Fig 2.3's files: \[D\] 0.01
        pub entropy_coef: f64 = 0.0,
        /// Value-loss weight c in L = L_policy + c·L_value. \[D\] App. B.2.2: 0.5
        pub value_coef: f64 = 0.5,
        /// GAE λ. \[P\] 0.95 (App. B.2.2 uses normalised GAE without stating λ)
        pub gae_lambda: f64 = 0.95,
        /// Gradient steps per batch, v_iter. \[P\] 1 as Fig 2.3's A2C; App. B.2.2 (Ch. 3) uses 10
        pub update_iterations: usize = 1,
        /// Minimum steps per batch of whole episodes (0: one episode per update). \[P\] 0
        pub batch_steps: usize = 0,
        /// Steps per batch from a persistent environment instead of whole episodes (0: whole episodes). \[D\] Ch. 3: T = 2048
        pub n_steps: usize = 0,
        /// Global gradient-norm clipping (0 = none). \[P\] 0
        pub max_grad_norm: f64 = 0.0,
        /// Policy on a Box action space: "gaussian" or "discrete" (Ch. 3's discrete A2C). \[P\] gaussian
        pub policy: PolicyKind = PolicyKind::Gaussian,
        /// Bins per dimension C of a discretised Box space (policy = "discrete"). \[D\] 11
        pub categories: usize = 11,
    }

    modes {
        categories: policy in ["discrete"],
    }

    batch(batch_steps: self.batch_steps, n_steps: self.n_steps)

    check(self) {
        episodic::check_common(
            self.gamma,
            &self.hidden,
            &[("learning_rate", self.learning_rate), ("critic_learning_rate", self.critic_learning_rate)],
            &[("entropy_coef", self.entropy_coef), ("value_coef", self.value_coef), ("max_grad_norm", self.max_grad_norm)],
        )?;
        if !(0.0..=1.0).contains(&self.gae_lambda) {
            return Err(TrainError::Config(format!("gae_lambda = {} is not in [0, 1]", self.gae_lambda)));
        }
        algo_config::at_least_one(&[("update_iterations", self.update_iterations as u64)])?;
        algo_config::bins(self.categories)?;
        Ok(())
    }
}

impl A2cConfig {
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
}

/// Per-environment config files, `configs/a2c/<env>.toml`.
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("a2c":
    "CartPole-v1", "CartPole-v0", "Acrobot-v1", "LunarLander-v3");

/// The registry's entry for `probrl train a2c` (categorical policy for Discrete
/// actions, diagonal Gaussian for Box actions).
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "a2c",
    about: "advantage actor-critic, the dissertation's baseline (Discrete; Box: Gaussian or discretised)",
    describe: algo_config::describe::<A2cConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<A2cConfig>,
    run: |request| episodic::run_request(request, make),
    load: |request| episodic::load_request(request, make),
};

/// The agent of a run, for training and for loading alike.
fn make(
    config: &A2cConfig,
    env: &EnvShape,
    seed: u64,
) -> Result<Box<dyn OnPolicyAgent>, TrainError> {
    Ok(match &env.action_space {
        Space::Box { low, high, .. } if config.policy == PolicyKind::Gaussian => Box::new(
            A2cGaussian::new(config, env.obs_dim, (low.clone(), high.clone()), seed),
        ),
        space => Box::new(A2c::new(
            config,
            env.obs_dim,
            ActionGrid::of(space, config.categories)?,
            seed,
        )),
    })
}

/// The A2C agent with a categorical policy over K × C actions (K = 1 for a Discrete
/// space; the bins of a discretised Box otherwise).
pub struct A2c {
    policy: Learner,
    critic: Learner,
    config: A2cConfig,
    acting: GridPolicy,
    scalars: Scalars,
}

impl A2c {
    /// The agent for `inputs`-dimensional observations and the actions of `grid`,
    /// networks initialised from the run seed (policy, then critic).
    pub fn new(config: &A2cConfig, inputs: usize, grid: ActionGrid, seed: u64) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = config.net_spec();
        let outputs = grid.dims * grid.categories;
        Self {
            policy: Learner::build(inputs, outputs, config.learning_rate, &spec, &mut rng),
            critic: Learner::build(inputs, 1, config.critic_learning_rate, &spec, &mut rng),
            config: config.clone(),
            acting: GridPolicy::new(grid),
            scalars: Scalars::new(SCALARS),
        }
    }
}

/// Scalars the categorical A2C logs per update.
const SCALARS: &[&str] = &["losses/policy_loss", "losses/value_loss"];

impl OnPolicyAgent for A2c {
    fn record_width(&self) -> usize {
        self.acting.record_width()
    }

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
        batch: &Rollout,
        _ctx: &UpdateContext<'_>,
    ) -> Result<UpdateReport, TrainError> {
        let n = batch.len;
        let (advantages, targets) = normalised_gae(
            &mut self.critic,
            batch,
            self.config.gamma,
            self.config.gae_lambda,
        );
        // Every dimension's row of C logits is one categorical; a step's advantage
        // applies to each of its K dimensions (the loss averages over them).
        let (_, _, bins) = self.acting.split(batch);
        let dims = self.acting.grid.dims;
        let row_advantages: Vec<f64> = advantages
            .iter()
            .flat_map(|&a| std::iter::repeat_n(a, dims))
            .collect();
        let (mut first_gradient, mut policy_loss, mut value_loss, mut entropy) =
            (None, 0.0, 0.0, 0.0);
        for iteration in 0..self.config.update_iterations {
            let logits: Vec<f64> = self
                .policy
                .forward(&batch.obs, n)
                .iter()
                .map(|&v| v as f64)
                .collect();
            let (d_logits, loss, h) = policy_gradient_loss(
                &logits,
                &bins,
                &row_advantages,
                self.config.entropy_coef,
                self.acting.grid.categories,
            );
            let gradient = self.policy.gradient(&d_logits)?;
            if iteration == 0 {
                first_gradient = Some(gradient.clone());
            }
            self.policy.apply(gradient);
            let c = self.config.value_coef;
            let mse = critic_step(&mut self.critic, &batch.obs, &targets, c)?;
            if iteration == 0 {
                (policy_loss, value_loss, entropy) = (loss, c * mse, h * dims as f64);
            }
        }
        self.scalars.add(&[
            ("losses/policy_loss", policy_loss),
            ("losses/value_loss", value_loss),
        ]);
        Ok(UpdateReport {
            extra_env_steps: 0,
            policy_gradient: first_gradient.expect("at least one iteration"),
            entropy,
        })
    }
}

impl Trainable for A2c {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for A2c {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("policy", &mut self.policy)?;
        s.part("critic", &mut self.critic)?;
        s.part("a2c.scalars", &mut self.scalars)
    }
}

/// The Gaussian-policy A2C agent.
pub struct A2cGaussian {
    policy: Learner,
    log_std: Vec<f32>,
    log_std_optimizer: FlatOptimizer,
    critic: Learner,
    config: A2cConfig,
    dims: usize,
    actor: Actor,
    scalars: Scalars,
}

const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;

impl A2cGaussian {
    /// The agent for `inputs`-dimensional observations and a Box action space of
    /// `bounds` (low, high), networks initialised from the run seed.
    pub fn new(config: &A2cConfig, inputs: usize, bounds: (Vec<f64>, Vec<f64>), seed: u64) -> Self {
        let dims = bounds.0.len();
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = config.net_spec();
        let kind = FlatOptimizerKind::from(config.optimizer);
        Self {
            policy: Learner::build(inputs, dims, config.learning_rate, &spec, &mut rng),
            log_std: vec![0.0; dims],
            log_std_optimizer: FlatOptimizer::new(kind, config.learning_rate as f32, None, dims),
            critic: Learner::build(inputs, 1, config.critic_learning_rate, &spec, &mut rng),
            config: config.clone(),
            dims,
            actor: Actor::default(),
            scalars: Scalars::new(GAUSSIAN_SCALARS),
        }
    }

    /// The policy mean μ(obs).
    pub fn mean(&mut self, obs: &[f64]) -> Result<Vec<f64>, TrainError> {
        Ok(self.actor.logits(self.policy.dense(), obs)?.to_vec())
    }

    /// The state-independent log σ.
    pub fn log_std(&self) -> &[f32] {
        &self.log_std
    }
}

/// Scalars the Gaussian A2C logs per update.
const GAUSSIAN_SCALARS: &[&str] = &[
    "losses/policy_loss",
    "losses/value_loss",
    "charts/action_std",
];

impl OnPolicyAgent for A2cGaussian {
    fn record_width(&self) -> usize {
        0
    }

    /// a = μ(s) + σ·ε (μ when deterministic); the loop clips it to the box.
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f64],
        _record: &mut [f64],
    ) -> Result<(), TrainError> {
        let net = self.policy.dense();
        gaussian_act(
            &mut self.actor,
            net,
            &self.log_std,
            obs,
            deterministic,
            rng,
            action,
        )
    }

    fn train(
        &mut self,
        batch: &Rollout,
        _ctx: &UpdateContext<'_>,
    ) -> Result<UpdateReport, TrainError> {
        let (n, dims) = (batch.len, self.dims);
        let (obs, actions) = (&batch.obs, &batch.actions);
        let (advantages, targets) = normalised_gae(
            &mut self.critic,
            batch,
            self.config.gamma,
            self.config.gae_lambda,
        );
        let inv_n = 1.0 / n as f64;
        let (mut first_gradient, mut policy_loss, mut value_loss) = (None, 0.0, 0.0);
        for iteration in 0..self.config.update_iterations {
            let means: Vec<f64> = self
                .policy
                .forward(obs, n)
                .iter()
                .map(|&v| v as f64)
                .collect();
            // L = −mean(log N(a; μ, σ²)·Â) − α·H, H = Σ_k (log σ_k + ½ log 2πe).
            let mut d_means = vec![0.0f32; n * dims];
            let mut d_log_std = vec![0.0f64; dims];
            let mut loss = 0.0;
            for t in 0..n {
                for k in 0..dims {
                    let sigma = (self.log_std[k] as f64).exp();
                    let u = (actions[t * dims + k] - means[t * dims + k]) / sigma;
                    let log_prob = -0.5 * u * u - self.log_std[k] as f64 - HALF_LOG_2PI;
                    loss -= inv_n * log_prob * advantages[t];
                    d_means[t * dims + k] = (-inv_n * advantages[t] * u / sigma) as f32;
                    d_log_std[k] -= inv_n * advantages[t] * (u * u - 1.0);
                }
            }
            for (k, d) in d_log_std.iter_mut().enumerate() {
                loss -= self.config.entropy_coef * (self.log_std[k] as f64 + HALF_LOG_2PI + 0.5);
                *d -= self.config.entropy_coef;
            }
            let gradient = self.policy.gradient(&d_means)?;
            let mut std_gradient: Vec<f32> = d_log_std.iter().map(|&d| d as f32).collect();
            if iteration == 0 {
                let mut full = gradient.clone();
                full.extend_from_slice(&std_gradient);
                first_gradient = Some(full);
            }
            self.policy.apply(gradient);
            self.log_std_optimizer
                .step(&mut self.log_std, &mut std_gradient);
            let c = self.config.value_coef;
            let mse = critic_step(&mut self.critic, obs, &targets, c)?;
            if iteration == 0 {
                (policy_loss, value_loss) = (loss, c * mse);
            }
        }
        let entropy = self
            .log_std
            .iter()
            .map(|&l| l as f64 + HALF_LOG_2PI + 0.5)
            .sum();
        let mean_std = self.log_std.iter().map(|&l| (l as f64).exp()).sum::<f64>() / dims as f64;
        self.scalars.add(&[
            ("losses/policy_loss", policy_loss),
            ("losses/value_loss", value_loss),
            ("charts/action_std", mean_std),
        ]);
        Ok(UpdateReport {
            extra_env_steps: 0,
            policy_gradient: first_gradient.expect("at least one iteration"),
            entropy,
        })
    }
}

impl Trainable for A2cGaussian {
    fn scalar_names(&self) -> &'static [&'static str] {
        GAUSSIAN_SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for A2cGaussian {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("policy", &mut self.policy)?;
        s.part("critic", &mut self.critic)?;
        s.tensor_exact("log_std", &mut self.log_std)?;
        s.part("log_std.optimizer", &mut self.log_std_optimizer)?;
        s.part("a2c.scalars", &mut self.scalars)
    }
}
