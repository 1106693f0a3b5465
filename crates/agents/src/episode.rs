//! The seeds that make runs reproducible, environment makers, and Monte-Carlo
//! rollouts from environment snapshots under a categorical policy.
//!
//! Every random stream is derived from the run's seed and a counter (the episode, the
//! update, the rollout), never from a shared generator: a run resumed from a checkpoint
//! or executed on any number of threads draws exactly the same numbers.

use std::sync::Arc;

use probrl_envs::{Action, Env, EnvError, Snapshot, Space, make};
use probrl_estimators::Rng;
use probrl_estimators::swap::DirichletNoise;
use probrl_nn::DenseMlp;

use crate::actions::ActionBounds;
use crate::error::TrainError;
use crate::networks::Actor;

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
        action = DirichletNoise::draw(1, logits.len(), rng).actions(logits)[0];
    }
}

/// What [`play_episode`] asks of its caller.
pub enum EpisodeEvent<'a> {
    /// Choose the action at `obs` into `env_action`, in the environment's units.
    Act {
        /// The observation.
        obs: &'a [f64],
        /// The episode's random stream.
        rng: &'a mut Rng,
        /// Where the action goes.
        env_action: &'a mut Vec<f64>,
    },
    /// The environment just before the step (for snapshots, and frames: drawing may
    /// advance what only pictures show).
    BeforeStep(&'a mut dyn Env),
    /// What the step gave.
    Stepped {
        /// The reward.
        reward: f64,
        /// A terminal state was reached.
        terminated: bool,
        /// The time limit was hit.
        truncated: bool,
        /// s′.
        next_obs: &'a [f64],
    },
}

/// Plays one episode on `env` reset with `reset_seed`, asking `on` for every action
/// and telling it every step; returns the undiscounted return. Every episode of the
/// loops — collection, evaluation — runs here.
pub fn play_episode(
    env: &mut dyn Env,
    bounds: &ActionBounds,
    reset_seed: u64,
    rng: &mut Rng,
    mut on: impl FnMut(EpisodeEvent<'_>) -> Result<(), TrainError>,
) -> Result<f64, TrainError> {
    let (obs, _) = env.reset(Some(reset_seed))?;
    let mut obs = obs.to_vec();
    let mut env_action = Vec::new();
    let mut total = 0.0;
    loop {
        on(EpisodeEvent::Act {
            obs: &obs,
            rng,
            env_action: &mut env_action,
        })?;
        on(EpisodeEvent::BeforeStep(&mut *env))?;
        let t = env.step(bounds.action(&env_action))?;
        if !t.reward.is_finite() {
            return Err(TrainError::NonFinite(format!("reward {}", t.reward)));
        }
        total += t.reward;
        let (terminated, truncated) = (t.terminated, t.truncated);
        on(EpisodeEvent::Stepped {
            reward: t.reward,
            terminated,
            truncated,
            next_obs: t.obs,
        })?;
        if terminated || truncated {
            return Ok(total);
        }
        obs.clear();
        obs.extend_from_slice(t.obs);
    }
}
