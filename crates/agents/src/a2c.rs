//! A2C for discrete actions (Mnih et al. 2016) as the dissertation's baseline (Box
//! action spaces get [`crate::a2c_gaussian`])
//! (App. B.2.2): a policy and a state-value critic, normalised GAE advantages, the
//! joint loss L = L_policy + c·L_value − α·H, and `update_iterations` (v_iter = 10)
//! gradient steps on each batch.

use probrl_nn::DenseMlp;

use crate::agent::{Agent, UpdateContext, UpdateReport};
use crate::collect::{Batch, normalise};
use crate::config::Config;
use crate::episode::{EnvMaker, Episode, Stream, discrete_actions, rng_for};
use crate::error::TrainError;
use crate::networks::{Learner, policy_gradient_loss};
use crate::registry::{AlgorithmEntry, Kind};
use probrl_run::Checkpoint;

/// The A2C agent.
pub struct A2c {
    policy: Learner,
    critic: Learner,
    config: Config,
    actions: usize,
}

impl A2c {
    /// The agent for the environment `envs` makes, networks initialised from the run seed.
    pub fn new(envs: &EnvMaker, config: &Config, seed: u64) -> Result<Self, TrainError> {
        let env = envs()?;
        let actions = discrete_actions(env.action_space(), "a2c")?;
        let inputs = env.observation_space().flat_dim();
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        Ok(Self {
            policy: Learner::new(inputs, actions, config.learning_rate, config, &mut rng)?,
            critic: Learner::new(inputs, 1, config.critic_learning_rate, config, &mut rng)?,
            config: config.clone(),
            actions,
        })
    }
}

/// The registry's entry for `probrl train a2c` (categorical policy for Discrete
/// actions, diagonal Gaussian for Box actions).
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "a2c",
    about: "advantage actor-critic, the dissertation's baseline (Discrete or Box actions)",
    kind: Kind::Episodic(|envs, config, seed| {
        Ok(match envs()?.action_space() {
            probrl_envs::Space::Box { .. } => {
                Box::new(crate::a2c_gaussian::A2cGaussian::new(envs, config, seed)?)
            }
            _ => Box::new(A2c::new(envs, config, seed)?),
        })
    }),
};

/// GAE(γ, λ) advantages and the value targets A_t + V(s_t) of one batch, from the
/// critic's values (`values[t]`) and bootstrap values for truncated episodes.
pub fn gae(
    episodes: &[Episode],
    values: &[f64],
    bootstrap: &[f64],
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let mut advantages = vec![0.0; episodes.iter().map(Episode::len).sum()];
    let mut start = 0;
    for (e, episode) in episodes.iter().enumerate() {
        let len = episode.len();
        let mut next_value = if episode.terminated {
            0.0
        } else {
            bootstrap[e]
        };
        let mut running = 0.0;
        for t in (0..len).rev() {
            let i = start + t;
            let delta = episode.rewards[t] + gamma * next_value - values[i];
            running = delta + gamma * lambda * running;
            advantages[i] = running;
            next_value = values[i];
        }
        start += len;
    }
    let targets = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, targets)
}

/// Normalised GAE advantages and the value targets of whole episodes (`obs` holds
/// their observations in order), from the critic's current values, bootstrapping
/// truncated episodes from their final observations.
pub fn normalised_gae(
    critic: &mut Learner,
    episodes: &[Episode],
    obs: &[f64],
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n: usize = episodes.iter().map(Episode::len).sum();
    let obs_dim = obs.len() / n;
    let values: Vec<f64> = critic.forward(obs, n).iter().map(|&v| v as f64).collect();
    let finals: Vec<f64> = episodes
        .iter()
        .flat_map(|e| e.final_obs.iter().copied())
        .collect();
    let bootstrap: Vec<f64> = critic
        .forward(&finals, finals.len() / obs_dim)
        .iter()
        .map(|&v| v as f64)
        .collect();
    let (mut advantages, targets) = gae(episodes, &values, &bootstrap, gamma, lambda);
    normalise(&mut advantages);
    (advantages, targets)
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

impl Agent for A2c {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<UpdateReport, TrainError> {
        let batch = Batch::collect(ctx, self.policy.dense(), self.config.batch_steps)?;
        let n = batch.steps();
        let (advantages, targets) = normalised_gae(
            &mut self.critic,
            &batch.episodes,
            &batch.obs,
            self.config.gamma,
            self.config.gae_lambda,
        );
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
                &batch.actions,
                &advantages,
                self.config.entropy_coef,
                self.actions,
            );
            let gradient = self.policy.gradient(&d_logits)?;
            if iteration == 0 {
                first_gradient = Some(gradient.clone());
            }
            self.policy.apply(gradient);
            let c = self.config.value_coef;
            let mse = critic_step(&mut self.critic, &batch.obs, &targets, c)?;
            if iteration == 0 {
                (policy_loss, value_loss, entropy) = (loss, c * mse, h);
            }
        }
        Ok(UpdateReport {
            episodes: batch.episodes.len() as u64,
            env_steps: n as u64,
            train_return: batch.mean_return(),
            policy_gradient: first_gradient.expect("at least one iteration"),
            entropy,
            scalars: vec![policy_loss, value_loss],
        })
    }

    fn policy(&self) -> &DenseMlp {
        self.policy.dense()
    }

    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn save(&self, ckpt: &mut Checkpoint) {
        self.policy.save("policy", ckpt);
        self.critic.save("critic", ckpt);
    }

    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.policy.load("policy", ckpt)?;
        self.critic.load("critic", ckpt)
    }
}
