//! Persistent training environments for the step-based loops (off-policy, and the
//! on-policy rollouts of PPO): copy i's episode j is reset with a seed derived from
//! (run seed, i, j), and each copy remembers the actions of its current episode, so
//! that a checkpoint taken at any step restores the environments exactly by replaying
//! them — the environments are deterministic given their reset seed.

use probrl_envs::{Action, Env, Space};
use probrl_run::CheckpointError;

use crate::checkpoint::{Checkpointable, State, join};
use crate::episode::{EnvMaker, Stream, derive};
use crate::error::TrainError;

/// The reset seed of copy `slot`'s episode `episode` (31 bits, as Gymnasium accepts).
pub fn episode_seed(seed: u64, stream: Stream, slot: u64, episode: u64) -> u64 {
    derive(seed, stream, slot, episode, u64::MAX) >> 33
}

/// What one copy's step produced.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SlotStep {
    /// The reward.
    pub reward: f64,
    /// The episode reached a terminal state.
    pub terminated: bool,
    /// The episode hit its time limit.
    pub truncated: bool,
    /// s′: the observation after the step (the episode's last one when it ended; the
    /// copy itself has then been reset to a new episode).
    pub next_obs: Vec<f64>,
    /// The undiscounted return and length of the episode that ended here.
    pub finished: Option<(f64, u64)>,
}

/// `n` copies of one environment with their current observations.
pub struct EnvSlots {
    envs: Vec<Box<dyn Env>>,
    seed: u64,
    obs_dim: usize,
    action_dim: usize,
    discrete: bool,
    /// Current observations, `n × obs_dim`.
    obs: Vec<f64>,
    /// Index of each copy's current episode.
    episodes: Vec<u64>,
    /// Each copy's actions since its reset, flattened.
    actions: Vec<Vec<f64>>,
    returns: Vec<f64>,
    lengths: Vec<u64>,
}

impl EnvSlots {
    /// `n ≥ 1` copies made by `maker`, each reset for its episode 0.
    pub fn new(maker: &EnvMaker, n: usize, seed: u64) -> Result<Self, TrainError> {
        if n == 0 {
            return Err(TrainError::Config("n_envs must be at least 1".into()));
        }
        let envs = (0..n).map(|_| maker()).collect::<Result<Vec<_>, _>>()?;
        let obs_dim = envs[0].observation_space().flat_dim();
        let (action_dim, discrete) = match envs[0].action_space() {
            Space::Discrete { .. } => (1, true),
            Space::Box { low, .. } => (low.len(), false),
            other => {
                return Err(TrainError::Unsupported(format!(
                    "action space {other} is not supported by the step-based loops"
                )));
            }
        };
        let mut slots = Self {
            envs,
            seed,
            obs_dim,
            action_dim,
            discrete,
            obs: vec![0.0; n * obs_dim],
            episodes: vec![0; n],
            actions: vec![Vec::new(); n],
            returns: vec![0.0; n],
            lengths: vec![0; n],
        };
        for i in 0..n {
            slots.reset_slot(i)?;
        }
        Ok(slots)
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there is no copy (never: [`EnvSlots::new`] needs one).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Copy `i`'s current observation.
    pub fn obs(&self, i: usize) -> &[f64] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// The action space.
    pub fn action_space(&self) -> &Space {
        self.envs[0].action_space()
    }

    fn reset_slot(&mut self, i: usize) -> Result<(), TrainError> {
        let seed = episode_seed(self.seed, Stream::Train, i as u64, self.episodes[i]);
        let (obs, _) = self.envs[i].reset(Some(seed))?;
        self.obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(obs);
        self.actions[i].clear();
        self.returns[i] = 0.0;
        self.lengths[i] = 0;
        Ok(())
    }

    fn step_env(
        env: &mut dyn Env,
        discrete: bool,
        action: &[f64],
    ) -> Result<(f64, bool, bool, Vec<f64>), TrainError> {
        let t = if discrete {
            env.step(Action::Discrete(action[0] as usize))?
        } else {
            env.step(Action::Continuous(action))?
        };
        if !t.reward.is_finite() {
            return Err(TrainError::NonFinite(format!("reward {}", t.reward)));
        }
        Ok((t.reward, t.terminated, t.truncated, t.obs.to_vec()))
    }

    /// Steps copy `i` with `action` (the environment's own units; a discrete action as
    /// its index), resetting it when the episode ends.
    pub fn step(&mut self, i: usize, action: &[f64]) -> Result<SlotStep, TrainError> {
        if action.len() != self.action_dim {
            return Err(TrainError::Config(format!(
                "action of length {} for an action space of dimension {}",
                action.len(),
                self.action_dim
            )));
        }
        let (reward, terminated, truncated, next_obs) =
            Self::step_env(self.envs[i].as_mut(), self.discrete, action)?;
        self.actions[i].extend_from_slice(action);
        self.returns[i] += reward;
        self.lengths[i] += 1;
        let mut out = SlotStep {
            reward,
            terminated,
            truncated,
            next_obs,
            finished: None,
        };
        if terminated || truncated {
            out.finished = Some((self.returns[i], self.lengths[i]));
            self.episodes[i] += 1;
            self.reset_slot(i)?;
        } else {
            self.obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(&out.next_obs);
        }
        Ok(out)
    }
}

/// Each copy's episode index (`key.I.episode`), its actions so far (`key.I.actions`)
/// and their return (`key.I.return`). Loading resets each copy for its episode and
/// replays its actions: an error if the replayed return differs (an environment that
/// is not deterministic given its seed). The loops keep them under `envs`.
impl Checkpointable for EnvSlots {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        for i in 0..self.len() {
            let entry = |part: &str| join(key, &format!("{i}.{part}"));
            let mut actions = self.actions[i].clone();
            let mut saved_return = self.returns[i];
            s.u64(&entry("episode"), &mut self.episodes[i])?;
            s.f64s(&entry("actions"), &mut actions)?;
            s.f64(&entry("return"), &mut saved_return)?;
            if s.is_loading() {
                self.replay(i, actions, saved_return, &entry("actions"))?;
            }
        }
        Ok(())
    }
}

impl EnvSlots {
    /// Resets copy `i` for its episode and replays `actions`, which must give
    /// `saved_return` bit for bit (`key` names the entry in errors).
    fn replay(
        &mut self,
        i: usize,
        actions: Vec<f64>,
        saved_return: f64,
        key: &str,
    ) -> Result<(), TrainError> {
        let bad = |reason: String| CheckpointError::Invalid {
            key: key.into(),
            reason,
        };
        self.reset_slot(i)?;
        for action in actions.chunks_exact(self.action_dim) {
            let (reward, terminated, truncated, obs) =
                Self::step_env(self.envs[i].as_mut(), self.discrete, action)?;
            if terminated || truncated {
                return Err(
                    bad(format!("replaying environment {i} ended its episode early")).into(),
                );
            }
            self.returns[i] += reward;
            self.lengths[i] += 1;
            self.obs[i * self.obs_dim..(i + 1) * self.obs_dim].copy_from_slice(&obs);
        }
        self.actions[i] = actions;
        if self.returns[i].to_bits() != saved_return.to_bits() {
            return Err(bad(format!(
                "replaying environment {i} gave return {} instead of {saved_return}",
                self.returns[i]
            ))
            .into());
        }
        Ok(())
    }
}
