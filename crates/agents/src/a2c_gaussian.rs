//! A2C with a diagonal Gaussian policy for Box action spaces — the continuous baseline
//! CARSM is compared with (§3.4.1, App. B.2.2). `probrl train a2c` picks it when the
//! environment's action space is a Box.
//!
//! The policy network gives the mean μ(s); log σ is a state-independent learned vector
//! (initialised to 0, as Stable-Baselines3 does). Actions a ~ N(μ, σ²) are clipped to
//! the box for the environment, while the log-likelihood uses the unclipped a. Loss,
//! GAE and critic are those of [`crate::a2c`].

use probrl_estimators::Rng;
use probrl_nn::{FlatOptimizer, FlatOptimizerKind};

use crate::a2c::{A2cConfig, critic_step, normalised_gae};
use crate::episode::{Stream, rng_for};
use crate::error::TrainError;
use crate::networks::{Actor, Learner, gaussian_act};
use crate::offpolicy::ScalarMeans;
use crate::onpolicy::{OnPolicyAgent, Rollout, UpdateContext, UpdateReport};
use crate::step_run::Trainable;
use probrl_run::Checkpoint;

/// The Gaussian-policy A2C agent.
pub struct A2cGaussian {
    policy: Learner,
    log_std: Vec<f32>,
    log_std_optimizer: FlatOptimizer,
    critic: Learner,
    config: A2cConfig,
    dims: usize,
    actor: Actor,
    scalars: ScalarMeans,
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
            scalars: ScalarMeans::default(),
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

const SCALARS: &[&str] = &[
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
        self.scalars.add(&[policy_loss, value_loss, mean_std]);
        Ok(UpdateReport {
            extra_env_steps: 0,
            policy_gradient: first_gradient.expect("at least one iteration"),
            entropy,
        })
    }
}

impl Trainable for A2cGaussian {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take(SCALARS.len())
    }

    fn save(&self, ckpt: &mut Checkpoint) {
        self.policy.save("policy", ckpt);
        self.critic.save("critic", ckpt);
        ckpt.put_tensor("log_std", &self.log_std);
        let (step, first, second) = self.log_std_optimizer.state();
        ckpt.put_u64("log_std.optimizer.step", step);
        ckpt.put_tensor("log_std.optimizer.first", first);
        ckpt.put_tensor("log_std.optimizer.second", second);
        self.scalars.save("a2c.scalars", ckpt);
    }

    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.policy.load("policy", ckpt)?;
        self.critic.load("critic", ckpt)?;
        self.scalars.load("a2c.scalars", ckpt)?;
        let log_std = ckpt.tensor("log_std")?;
        if log_std.len() != self.log_std.len() {
            return Err(TrainError::Config(
                "checkpoint log_std has the wrong length".into(),
            ));
        }
        self.log_std.copy_from_slice(log_std);
        self.log_std_optimizer
            .set_state(
                ckpt.u64("log_std.optimizer.step")?,
                ckpt.tensor("log_std.optimizer.first")?,
                ckpt.tensor("log_std.optimizer.second")?,
            )
            .map_err(TrainError::Config)
    }
}
