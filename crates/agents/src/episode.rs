//! Episodes under a categorical policy, the seeds that make them reproducible, and
//! Monte-Carlo rollouts from environment snapshots.
//!
//! Every random stream is derived from the run's seed and a counter (the episode, the
//! update, the rollout), never from a shared generator: a run resumed from a checkpoint
//! or executed on any number of threads draws exactly the same numbers.

use std::sync::Arc;

use probrl_envs::{Action, Env, EnvError, Snapshot, Space, make};
use probrl_estimators::Rng;
use probrl_estimators::swap::DirichletNoise;
use probrl_nn::DenseMlp;

use crate::error::TrainError;
use crate::networks::{Actor, dirichlet_action};

/// Makes fresh copies of the environment a run trains on (the registry's, or any
/// other [`Env`] — tests use tiny MDPs).
pub type EnvMaker = Arc<dyn Fn() -> Result<Box<dyn Env>, EnvError> + Send + Sync>;

/// The maker of the registered environment `id` (with its time limit).
pub fn registry_maker(id: &str) -> Result<EnvMaker, EnvError> {
    make(id)?;
    let id = id.to_string();
    Ok(Arc::new(move || make(&id)))
}

/// What a derived stream is for (keeps streams of different purposes apart).
#[derive(Clone, Copy, Debug)]
#[repr(u64)]
pub enum Stream {
    /// A training episode (reset seed and action noise).
    Train = 1,
    /// The evaluation episode after an update.
    Eval = 2,
    /// A pseudo-action rollout.
    Rollout = 3,
    /// The algorithm's own randomness in an update (permutations, references).
    Update = 4,
    /// Network initialisation.
    Init = 5,
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A 64-bit value derived from the run seed, a purpose and up to three counters.
pub fn derive(seed: u64, stream: Stream, a: u64, b: u64, c: u64) -> u64 {
    let mut h = splitmix(seed ^ (stream as u64).wrapping_mul(0xA24B_AED4_963E_E407));
    for x in [a, b, c] {
        h = splitmix(h ^ x);
    }
    h
}

/// The RNG of a derived stream.
pub fn rng_for(seed: u64, stream: Stream, a: u64, b: u64, c: u64) -> Rng {
    Rng::new(derive(seed, stream, a, b, c))
}

/// The reset seed of a derived stream (31 bits, a seed Gymnasium would also accept).
pub fn env_seed(seed: u64, stream: Stream, a: u64) -> u64 {
    derive(seed, stream, a, u64::MAX, 0) >> 33
}

/// The number of discrete actions of a space, or an error naming the space.
pub fn discrete_actions(space: &Space, algo: &str) -> Result<usize, TrainError> {
    match space {
        Space::Discrete { n } => Ok(*n),
        other => Err(TrainError::Unsupported(format!(
            "{algo} needs a Discrete action space, the environment has {other}; \
             wrap a Box space with DiscretizeActions or use a Gaussian-policy algorithm"
        ))),
    }
}

/// One episode under the policy.
#[derive(Clone, Default)]
pub struct Episode {
    /// Observation dimension.
    pub obs_dim: usize,
    /// Observations s_0 … s_{T−1}, `T × obs_dim`.
    pub obs: Vec<f64>,
    /// Logits φ_t, `T × C`.
    pub logits: Vec<f64>,
    /// Actions a_t.
    pub actions: Vec<usize>,
    /// The Dirichlet noise that drew each action ([`Sampler::Dirichlet`]).
    pub noise: Vec<DirichletNoise>,
    /// The relaxed samples z_t = ln π_t + Gumbel noise whose argmax is a_t, `T × C`
    /// ([`Sampler::Gumbel`]).
    pub relaxed: Vec<f64>,
    /// Continuous actions, `T × K` (Gaussian policies; empty for categorical ones).
    pub continuous_actions: Vec<f64>,
    /// Rewards r_t.
    pub rewards: Vec<f64>,
    /// The environment's snapshot before each step (only when asked for).
    pub snapshots: Vec<Snapshot>,
    /// The episode ended in a terminal state (not a time limit).
    pub terminated: bool,
    /// The observation after the last step (for bootstrapping a truncated episode).
    pub final_obs: Vec<f64>,
}

impl Episode {
    /// Number of steps T.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether the episode has no step.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The undiscounted return.
    pub fn total_reward(&self) -> f64 {
        self.rewards.iter().sum()
    }

    /// Discounted returns-to-go G_t = Σ_{t' ≥ t} γ^{t'−t} r_{t'}.
    pub fn returns_to_go(&self, gamma: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.len()];
        let mut g = 0.0;
        for t in (0..self.len()).rev() {
            g = self.rewards[t] + gamma * g;
            out[t] = g;
        }
        out
    }
}

/// How an episode draws its actions from Cat(softmax(φ)) — the same distribution,
/// different noise kept for the estimator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sampler {
    /// a = argmin ln ϖ − φ, ϖ ~ Dir(1) (ARSM's augmentation).
    Dirichlet,
    /// a = argmax z, z = ln softmax(φ) + Gumbel (RELAX's relaxation).
    Gumbel,
}

/// Runs one episode of `env` (reset with `reset_seed`) under the policy `net`, drawing
/// each action as argmin ln ϖ − φ with ϖ ~ Dir(1) from `rng`; keeps a snapshot before
/// every step when `snapshots` is set. Returns an error on non-finite logits or
/// rewards.
pub fn run_episode(
    env: &mut dyn Env,
    net: &DenseMlp,
    reset_seed: u64,
    rng: &mut Rng,
    snapshots: bool,
) -> Result<Episode, TrainError> {
    run_episode_with(env, net, reset_seed, rng, snapshots, Sampler::Dirichlet)
}

/// [`run_episode`] with a choice of [`Sampler`].
pub fn run_episode_with(
    env: &mut dyn Env,
    net: &DenseMlp,
    reset_seed: u64,
    rng: &mut Rng,
    snapshots: bool,
    sampler: Sampler,
) -> Result<Episode, TrainError> {
    let mut actor = Actor::default();
    let (obs, _) = env.reset(Some(reset_seed))?;
    let mut obs = obs.to_vec();
    let mut episode = Episode {
        obs_dim: obs.len(),
        ..Default::default()
    };
    loop {
        let logits = actor.logits(net, &obs)?;
        let action = match sampler {
            Sampler::Dirichlet => {
                let (action, noise) = dirichlet_action(logits, rng);
                episode.noise.push(noise);
                action
            }
            Sampler::Gumbel => {
                let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let log_z = max + logits.iter().map(|l| (l - max).exp()).sum::<f64>().ln();
                let start = episode.relaxed.len();
                episode
                    .relaxed
                    .extend(logits.iter().map(|l| l - log_z + rng.gumbel()));
                probrl_estimators::categorical::argmax(&episode.relaxed[start..])
            }
        };
        episode.obs.extend_from_slice(&obs);
        episode.logits.extend_from_slice(logits);
        episode.actions.push(action);
        if snapshots {
            episode.snapshots.push(env.snapshot());
        }
        let t = env.step(Action::Discrete(action))?;
        if !t.reward.is_finite() {
            return Err(TrainError::NonFinite(format!(
                "reward {} at step {}",
                t.reward,
                episode.len()
            )));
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

/// The undiscounted return of one episode of the policy on a fresh environment reset with
/// `reset_seed` (the dissertation's evaluation: the updated policy on a new random
/// environment, actions sampled from it).
pub fn evaluate(
    envs: &EnvMaker,
    net: &DenseMlp,
    reset_seed: u64,
    rng: &mut Rng,
) -> Result<f64, TrainError> {
    let mut env = envs()?;
    Ok(run_episode(env.as_mut(), net, reset_seed, rng, false)?.total_reward())
}

/// Q̂(s, a): restores `snapshot` into a fresh environment, takes `action`, then follows the
/// policy until the episode ends; returns the discounted return and the steps taken.
pub fn rollout_return(
    envs: &EnvMaker,
    snapshot: &Snapshot,
    action: usize,
    net: &DenseMlp,
    gamma: f64,
    rng: &mut Rng,
) -> Result<(f64, u64), TrainError> {
    let mut env = envs()?;
    env.restore(snapshot)?;
    let mut actor = Actor::default();
    let (mut total, mut discount, mut steps) = (0.0, 1.0, 0u64);
    let mut action = action;
    loop {
        let t = env.step(Action::Discrete(action))?;
        steps += 1;
        if !t.reward.is_finite() {
            return Err(TrainError::NonFinite(format!(
                "rollout reward {}",
                t.reward
            )));
        }
        total += discount * t.reward;
        discount *= gamma;
        if t.terminated || t.truncated {
            return Ok((total, steps));
        }
        let obs = t.obs.to_vec();
        let logits = actor.logits(net, &obs)?;
        action = dirichlet_action(logits, rng).0;
    }
}
