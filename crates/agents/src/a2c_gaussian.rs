//! A2C with a diagonal Gaussian policy for Box action spaces — the continuous baseline
//! CARSM is compared with (§3.4.1, App. B.2.2). `probrl train a2c` picks it when the
//! environment's action space is a Box.
//!
//! The policy network gives the mean μ(s); log σ is a state-independent learned vector
//! (initialised to 0, as Stable-Baselines3 does). Actions a ~ N(μ, σ²) are clipped to
//! the box for the environment, while the log-likelihood uses the unclipped a. Loss,
//! GAE and critic are those of [`crate::a2c`].

use probrl_envs::{Action, Env, Space};
use probrl_estimators::Rng;
use probrl_nn::{DenseMlp, FlatOptimizer, FlatOptimizerKind};

use crate::a2c::{critic_step, normalised_gae};
use crate::agent::{Agent, UpdateContext, UpdateReport};
use crate::collect::collect_episodes;
use crate::config::Config;
use crate::episode::{EnvMaker, Episode, Stream, rng_for};
use crate::error::TrainError;
use crate::networks::{Actor, Learner};
use probrl_run::Checkpoint;

/// The Gaussian-policy A2C agent.
pub struct A2cGaussian {
    policy: Learner,
    log_std: Vec<f32>,
    log_std_optimizer: FlatOptimizer,
    critic: Learner,
    config: Config,
    low: Vec<f64>,
    high: Vec<f64>,
}

const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;

impl A2cGaussian {
    /// The agent for the environment `envs` makes (a Box action space).
    pub fn new(envs: &EnvMaker, config: &Config, seed: u64) -> Result<Self, TrainError> {
        let env = envs()?;
        let Space::Box { low, high, .. } = env.action_space().clone() else {
            return Err(TrainError::Unsupported(format!(
                "the Gaussian A2C needs a Box action space, the environment has {}",
                env.action_space()
            )));
        };
        let dims = low.len();
        let inputs = env.observation_space().flat_dim();
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let kind = FlatOptimizerKind::from_name(&config.optimizer).map_err(TrainError::Config)?;
        Ok(Self {
            policy: Learner::new(inputs, dims, config.learning_rate, config, &mut rng)?,
            log_std: vec![0.0; dims],
            log_std_optimizer: FlatOptimizer::new(kind, config.learning_rate as f32, None, dims),
            critic: Learner::new(inputs, 1, config.critic_learning_rate, config, &mut rng)?,
            config: config.clone(),
            low,
            high,
        })
    }

    /// One episode: a = μ(s) + σ·ε, the clipped a sent to the environment; the episode's
    /// `logits` hold μ and `continuous_actions` the unclipped a.
    fn run_episode(
        &self,
        env: &mut dyn Env,
        reset_seed: u64,
        rng: &mut Rng,
    ) -> Result<Episode, TrainError> {
        let dims = self.low.len();
        let mut actor = Actor::default();
        let (obs, _) = env.reset(Some(reset_seed))?;
        let mut obs = obs.to_vec();
        let mut episode = Episode {
            obs_dim: obs.len(),
            ..Default::default()
        };
        let mut clipped = vec![0.0; dims];
        loop {
            let mean = actor.logits(self.policy.dense(), &obs)?;
            episode.obs.extend_from_slice(&obs);
            episode.logits.extend_from_slice(mean);
            for k in 0..dims {
                let a = mean[k] + (self.log_std[k] as f64).exp() * rng.normal();
                episode.continuous_actions.push(a);
                clipped[k] = a.clamp(self.low[k], self.high[k]);
            }
            let t = env.step(Action::Continuous(&clipped))?;
            if !t.reward.is_finite() {
                return Err(TrainError::NonFinite(format!("reward {}", t.reward)));
            }
            episode.rewards.push(t.reward);
            obs.clear();
            obs.extend_from_slice(t.obs);
            if t.terminated || t.truncated {
                episode.terminated = t.terminated;
                episode.final_obs = obs;
                return Ok(episode);
            }
        }
    }
}

const SCALARS: &[&str] = &[
    "losses/policy_loss",
    "losses/value_loss",
    "charts/action_std",
];

impl Agent for A2cGaussian {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<UpdateReport, TrainError> {
        let episodes = collect_episodes(ctx, self.config.batch_steps, |env, reset_seed, rng| {
            self.run_episode(env, reset_seed, rng)
        })?;
        let n: usize = episodes.iter().map(Episode::len).sum();
        let dims = self.low.len();
        let obs: Vec<f64> = episodes
            .iter()
            .flat_map(|e| e.obs.iter().copied())
            .collect();
        let actions: Vec<f64> = episodes
            .iter()
            .flat_map(|e| e.continuous_actions.iter().copied())
            .collect();
        let (advantages, targets) = normalised_gae(
            &mut self.critic,
            &episodes,
            &obs,
            self.config.gamma,
            self.config.gae_lambda,
        );
        let inv_n = 1.0 / n as f64;
        let (mut first_gradient, mut policy_loss, mut value_loss) = (None, 0.0, 0.0);
        for iteration in 0..self.config.update_iterations {
            let means: Vec<f64> = self
                .policy
                .forward(&obs, n)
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
            let mse = critic_step(&mut self.critic, &obs, &targets, c)?;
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
        Ok(UpdateReport {
            episodes: episodes.len() as u64,
            env_steps: n as u64,
            train_return: episodes.iter().map(Episode::total_reward).sum::<f64>()
                / episodes.len() as f64,
            policy_gradient: first_gradient.expect("at least one iteration"),
            entropy,
            scalars: vec![policy_loss, value_loss, mean_std],
        })
    }

    fn policy(&self) -> &DenseMlp {
        self.policy.dense()
    }

    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn evaluate(&self, envs: &EnvMaker, reset_seed: u64, rng: &mut Rng) -> Result<f64, TrainError> {
        let mut env = envs()?;
        Ok(self
            .run_episode(env.as_mut(), reset_seed, rng)?
            .total_reward())
    }

    fn save(&self, ckpt: &mut Checkpoint) {
        self.policy.save("policy", ckpt);
        self.critic.save("critic", ckpt);
        ckpt.put_tensor("log_std", &self.log_std);
        let (step, first, second) = self.log_std_optimizer.state();
        ckpt.put_u64("log_std.optimizer.step", step);
        ckpt.put_tensor("log_std.optimizer.first", first);
        ckpt.put_tensor("log_std.optimizer.second", second);
    }

    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.policy.load("policy", ckpt)?;
        self.critic.load("critic", ckpt)?;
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
