//! A2C for discrete actions (Mnih et al. 2016) as the dissertation's baseline (Box
//! action spaces get [`crate::a2c_gaussian`]) (App. B.2.2): a policy and a
//! state-value critic, normalised GAE advantages, the joint loss
//! L = L_policy + c·L_value − α·H, and `update_iterations` (v_iter = 10) gradient steps
//! on each batch — whole episodes (Fig 2.3) or `n_steps` from a persistent
//! environment (Ch. 3's T = 2,048).

use probrl_envs::Space;
use probrl_estimators::Rng;
use probrl_run::Checkpoint;

use crate::algo_config;
use crate::carsm::{ActionGrid, GridPolicy, PolicyKind};
use crate::episode::{Stream, rng_for};
use crate::episodic::{self, EnvShape, Init, Optimizer};
use crate::error::TrainError;
use crate::networks::{HiddenActivation, Learner, NetSpec, policy_gradient_loss};
use crate::offpolicy::ScalarMeans;
use crate::onpolicy::{OnPolicyAgent, Rollout, UpdateContext, UpdateReport};
use crate::registry::{AlgorithmEntry, RunRequest, Summary};
use crate::step_run::Trainable;

crate::episodic_config! {
    /// A2C's hyperparameters (categorical or diagonal-Gaussian policy). Defaults: the
    /// dissertation's [D] (§2.4.4, App. B.2.2) or probrl's [P].
    pub struct A2cConfig {
        /// Discount factor γ. [D] 0.99
        pub gamma: f64 = 0.99,
        /// Hidden layer widths of the policy and of the critic. [D] 2×10 (Ch. 2)
        pub hidden: Vec<usize> = vec![10, 10],
        /// Hidden activation: "relu" or "tanh". [D] relu
        pub activation: HiddenActivation = HiddenActivation::Relu,
        /// Initialisation: "pytorch" (uniform ±1/√fan_in) or "authors" (N(0, 0.3²), biases 0.1). [P] pytorch
        pub init: Init = Init::Pytorch,
        /// Optimiser: "adam" or "rmsprop". [D] grid {Adam, RMSProp}
        pub optimizer: Optimizer = Optimizer::Adam,
        /// Policy learning rate. [D] grid {1, 3, 10, 30}e-3
        pub learning_rate: f64 = 0.01,
        /// Critic learning rate. [D] one optimiser for L = L_policy + 0.5 L_value
        pub critic_learning_rate: f64 = 0.01,
        /// Entropy bonus coefficient α (0 disables). [P] 0; Fig 2.3's files: [D] 0.01
        pub entropy_coef: f64 = 0.0,
        /// Value-loss weight c in L = L_policy + c·L_value. [D] App. B.2.2: 0.5
        pub value_coef: f64 = 0.5,
        /// GAE λ. [P] 0.95 (App. B.2.2 uses normalised GAE without stating λ)
        pub gae_lambda: f64 = 0.95,
        /// Gradient steps per batch, v_iter. [P] 1 as Fig 2.3's A2C; App. B.2.2 (Ch. 3) uses 10
        pub update_iterations: usize = 1,
        /// Minimum steps per batch of whole episodes (0: one episode per update). [P] 0
        pub batch_steps: usize = 0,
        /// Steps per batch from a persistent environment instead of whole episodes (0: whole episodes). [D] Ch. 3: T = 2048
        pub n_steps: usize = 0,
        /// Global gradient-norm clipping (0 = none). [P] 0
        pub max_grad_norm: f64 = 0.0,
        /// Policy on a Box action space: "gaussian" or "discrete" (Ch. 3's discrete A2C). [P] gaussian
        pub policy: PolicyKind = PolicyKind::Gaussian,
        /// Bins per dimension C of a discretised Box space (policy = "discrete"). [D] 11
        pub categories: usize = 11,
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
    built_in: BUILT_IN,
    validate: algo_config::validate::<A2cConfig>,
    run,
};

fn run(request: &RunRequest) -> Result<Summary, TrainError> {
    episodic::run_request(request, |config: &A2cConfig, env: &EnvShape, seed| {
        Ok(match &env.action_space {
            Space::Box { low, high, .. } if config.policy == PolicyKind::Gaussian => {
                Box::new(crate::a2c_gaussian::A2cGaussian::new(
                    config,
                    env.obs_dim,
                    (low.clone(), high.clone()),
                    seed,
                ))
            }
            space => Box::new(A2c::new(
                config,
                env.obs_dim,
                ActionGrid::of(space, config.categories)?,
                seed,
            )),
        })
    })
}

/// The A2C agent with a categorical policy over K × C actions (K = 1 for a Discrete
/// space; the bins of a discretised Box otherwise).
pub struct A2c {
    policy: Learner,
    critic: Learner,
    config: A2cConfig,
    acting: GridPolicy,
    scalars: ScalarMeans,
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
            scalars: ScalarMeans::default(),
        }
    }
}

/// GAE(γ, λ) advantages and the value targets A_t + V(s_t) of a single-copy rollout,
/// from the critic's values (`values[t]`) and one bootstrap value per episode
/// ([`Rollout::segments`]; unused for one that terminated).
pub fn gae(
    rollout: &Rollout,
    values: &[f64],
    bootstrap: &[f64],
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let mut advantages = vec![0.0; rollout.len];
    for (segment, &last) in rollout.segments().iter().zip(bootstrap) {
        let mut next_value = if segment.terminated { 0.0 } else { last };
        let mut running = 0.0;
        for i in (segment.start..segment.start + segment.len).rev() {
            let delta = rollout.rewards[i] + gamma * next_value - values[i];
            running = delta + gamma * lambda * running;
            advantages[i] = running;
            next_value = values[i];
        }
    }
    let targets = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, targets)
}

/// Normalised GAE advantages and the value targets of a single-copy rollout, from the
/// critic's current values, bootstrapping each unfinished or truncated episode from
/// the observation after it.
pub fn normalised_gae(
    critic: &mut Learner,
    rollout: &Rollout,
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n = rollout.len;
    let values: Vec<f64> = critic
        .forward(&rollout.obs, n)
        .iter()
        .map(|&v| v as f64)
        .collect();
    let segments = rollout.segments();
    let finals: Vec<f64> = segments
        .iter()
        .flat_map(|s| s.final_obs.iter().copied())
        .collect();
    let bootstrap: Vec<f64> = critic
        .forward(&finals, segments.len())
        .iter()
        .map(|&v| v as f64)
        .collect();
    let (mut advantages, targets) = gae(rollout, &values, &bootstrap, gamma, lambda);
    normalise(&mut advantages);
    (advantages, targets)
}

/// Scales `values` to mean 0 and standard deviation 1 (unchanged if constant).
pub fn normalise(values: &mut [f64]) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let sd = var.sqrt();
    for v in values.iter_mut() {
        *v = (*v - mean) / (sd + 1e-8);
    }
}

/// One critic step on c·mean((V(s) − target)²); returns the mean squared error.
pub fn critic_step(
    critic: &mut Learner,
    obs: &[f64],
    targets: &[f64],
    coef: f64,
) -> Result<f64, TrainError> {
    let n = targets.len();
    let v = critic.forward(obs, n);
    let d_values: Vec<f32> = v
        .iter()
        .zip(targets)
        .map(|(&v, &r)| (coef * 2.0 * (v as f64 - r) / n as f64) as f32)
        .collect();
    let mse = v
        .iter()
        .zip(targets)
        .map(|(&v, &r)| (v as f64 - r).powi(2))
        .sum::<f64>()
        / n as f64;
    let gradient = critic.gradient(&d_values)?;
    critic.apply(gradient);
    Ok(mse)
}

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
        self.scalars.add(&[policy_loss, value_loss]);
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
        self.scalars.take(SCALARS.len())
    }

    fn save(&self, ckpt: &mut Checkpoint) {
        self.policy.save("policy", ckpt);
        self.critic.save("critic", ckpt);
        self.scalars.save("a2c.scalars", ckpt);
    }

    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.policy.load("policy", ckpt)?;
        self.critic.load("critic", ckpt)?;
        self.scalars.load("a2c.scalars", ckpt)
    }
}
