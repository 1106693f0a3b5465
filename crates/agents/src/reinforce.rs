//! REINFORCE (Williams 1992) with or without a learned state-value baseline:
//! ∇J ≈ mean_t ∇ log π(a_t|s_t)·(G_t − b(s_t)), G_t the discounted return-to-go.

use probrl_nn::DenseMlp;

use crate::a2c::critic_step;
use crate::agent::{Agent, UpdateContext, UpdateReport};
use crate::collect::Batch;
use crate::config::Config;
use crate::episode::{EnvMaker, Stream, discrete_actions, rng_for};
use crate::error::TrainError;
use crate::networks::{Learner, policy_gradient_loss};
use crate::registry::{AlgorithmEntry, Kind};
use probrl_run::Checkpoint;

/// The registry's entry for `probrl train reinforce`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "reinforce",
    about: "REINFORCE with an optional learned baseline (Discrete actions)",
    kind: Kind::Episodic(|envs, config, seed| Ok(Box::new(Reinforce::new(envs, config, seed)?))),
};

/// The REINFORCE agent.
pub struct Reinforce {
    policy: Learner,
    baseline: Option<Learner>,
    config: Config,
    actions: usize,
}

impl Reinforce {
    /// The agent for the environment `envs` makes; `config.baseline` adds the critic.
    pub fn new(envs: &EnvMaker, config: &Config, seed: u64) -> Result<Self, TrainError> {
        let env = envs()?;
        let actions = discrete_actions(env.action_space(), "reinforce")?;
        let inputs = env.observation_space().flat_dim();
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let policy = Learner::new(inputs, actions, config.learning_rate, config, &mut rng)?;
        let baseline = if config.baseline {
            Some(Learner::new(
                inputs,
                1,
                config.critic_learning_rate,
                config,
                &mut rng,
            )?)
        } else {
            None
        };
        Ok(Self {
            policy,
            baseline,
            config: config.clone(),
            actions,
        })
    }
}

const SCALARS: &[&str] = &["losses/policy_loss", "losses/value_loss"];

impl Agent for Reinforce {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<UpdateReport, TrainError> {
        let batch = Batch::collect(ctx, self.policy.dense(), self.config.batch_steps)?;
        let n = batch.steps();
        let returns: Vec<f64> = batch
            .episodes
            .iter()
            .flat_map(|e| e.returns_to_go(self.config.gamma))
            .collect();
        let (advantages, value_loss) = match &mut self.baseline {
            None => (returns.clone(), f64::NAN),
            Some(critic) => {
                let v: Vec<f64> = critic
                    .forward(&batch.obs, n)
                    .iter()
                    .map(|&x| x as f64)
                    .collect();
                let mse = critic_step(critic, &batch.obs, &returns, 1.0)?;
                (returns.iter().zip(&v).map(|(g, v)| g - v).collect(), mse)
            }
        };
        let (d_logits, loss, entropy) = policy_gradient_loss(
            &batch.logits,
            &batch.actions,
            &advantages,
            self.config.entropy_coef,
            self.actions,
        );
        self.policy.forward(&batch.obs, n);
        let gradient = self.policy.gradient(&d_logits)?;
        self.policy.apply(gradient.clone());
        Ok(UpdateReport {
            episodes: batch.episodes.len() as u64,
            env_steps: n as u64,
            train_return: batch.mean_return(),
            policy_gradient: gradient,
            entropy,
            scalars: vec![loss, value_loss],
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
        if let Some(b) = &self.baseline {
            b.save("baseline", ckpt);
        }
    }

    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.policy.load("policy", ckpt)?;
        if let Some(b) = &mut self.baseline {
            b.load("baseline", ckpt)?;
        }
        Ok(())
    }
}
