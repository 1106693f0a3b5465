//! N copies of an environment stepped in parallel (rayon).
//!
//! Each copy owns its RNG, so results are identical for any number of threads. Reset
//! seeds follow Gymnasium's vector convention (copy i gets seed + i). Finished episodes
//! reset in the same step (Stable-Baselines3's convention): the returned observation
//! is the new episode's first, and the last observation of the finished episode is
//! kept in [`VecEnv::final_observation`].

use rayon::prelude::*;

use crate::env::{Env, EnvError};
use crate::registry::make;
use crate::space::{Action, Space};

/// One copy and the results of its last step.
struct Slot {
    env: Box<dyn Env>,
    reward: f64,
    terminated: bool,
    truncated: bool,
    /// Last observation of the episode that ended in the last step (reused buffer).
    final_obs: Vec<f64>,
    finished: bool,
}

/// Parallel copies of one environment.
pub struct VecEnv {
    slots: Vec<Slot>,
    obs_dim: usize,
    obs: Vec<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
}

impl VecEnv {
    /// `n ≥ 1` copies of the registered environment `id`, with its time limit.
    pub fn new(id: &str, n: usize) -> Result<Self, EnvError> {
        if n == 0 {
            return Err(EnvError::InvalidState(
                "a vector environment needs at least one copy".into(),
            ));
        }
        let envs = (0..n).map(|_| make(id)).collect::<Result<Vec<_>, _>>()?;
        Ok(Self::from_envs(envs))
    }

    /// Wraps existing environments (all with the same spaces; at least one).
    pub fn from_envs(envs: Vec<Box<dyn Env>>) -> Self {
        let n = envs.len();
        let obs_dim = envs[0].observation_space().flat_dim();
        Self {
            slots: envs
                .into_iter()
                .map(|env| Slot {
                    env,
                    reward: 0.0,
                    terminated: false,
                    truncated: false,
                    final_obs: vec![0.0; obs_dim],
                    finished: false,
                })
                .collect(),
            obs_dim,
            obs: vec![0.0; n * obs_dim],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
        }
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Always false: a vector environment has at least one copy.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The action space of one copy.
    pub fn action_space(&self) -> &Space {
        self.slots[0].env.action_space()
    }

    /// The observation space of one copy.
    pub fn observation_space(&self) -> &Space {
        self.slots[0].env.observation_space()
    }

    /// Copies per parallel task: one contiguous block per thread, so the fork-join
    /// cost is paid once per step, not once per copy.
    fn block(&self) -> usize {
        self.slots
            .len()
            .div_ceil(rayon::current_num_threads())
            .max(1)
    }

    /// Resets every copy (copy i with `seed + i`); returns the observations, `n × d`.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<&[f64], EnvError> {
        let (d, block) = (self.obs_dim, self.block());
        self.slots
            .par_chunks_mut(block)
            .zip(self.obs.par_chunks_mut(block * d))
            .enumerate()
            .try_for_each(|(b, (slots, out))| {
                for (j, (slot, out)) in slots.iter_mut().zip(out.chunks_mut(d)).enumerate() {
                    let i = (b * block + j) as u64;
                    let (obs, _) = slot.env.reset(seed.map(|s| s.wrapping_add(i)))?;
                    out.copy_from_slice(obs);
                }
                Ok(())
            })?;
        Ok(&self.obs)
    }

    /// Steps copy i with `actions[i]`, in parallel, resetting finished episodes.
    pub fn step(&mut self, actions: &[Action<'_>]) -> Result<(), EnvError> {
        if actions.len() != self.slots.len() {
            return Err(EnvError::InvalidAction(format!(
                "{} actions for {} environments",
                actions.len(),
                self.slots.len()
            )));
        }
        let (d, block) = (self.obs_dim, self.block());
        self.slots
            .par_chunks_mut(block)
            .zip(self.obs.par_chunks_mut(block * d))
            .zip(actions.par_chunks(block))
            .try_for_each(|((slots, out), actions)| {
                for ((slot, out), action) in slots.iter_mut().zip(out.chunks_mut(d)).zip(actions) {
                    let t = slot.env.step(*action)?;
                    slot.reward = t.reward;
                    slot.terminated = t.terminated;
                    slot.truncated = t.truncated;
                    slot.finished = t.terminated || t.truncated;
                    if slot.finished {
                        slot.final_obs.copy_from_slice(t.obs);
                        let (obs, _) = slot.env.reset(None)?;
                        out.copy_from_slice(obs);
                    } else {
                        out.copy_from_slice(t.obs);
                    }
                }
                Ok::<(), EnvError>(())
            })?;
        for (i, slot) in self.slots.iter().enumerate() {
            self.rewards[i] = slot.reward;
            self.terminated[i] = slot.terminated;
            self.truncated[i] = slot.truncated;
        }
        Ok(())
    }

    /// Current observations, `n × d`.
    pub fn observations(&self) -> &[f64] {
        &self.obs
    }

    /// Rewards of the last step.
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }

    /// Termination flags of the last step.
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    /// Truncation flags of the last step.
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    /// The last observation of an episode that finished in the last step.
    pub fn final_observation(&self, i: usize) -> Option<&[f64]> {
        let slot = &self.slots[i];
        slot.finished.then_some(slot.final_obs.as_slice())
    }

    /// Copy `i`.
    pub fn env_mut(&mut self, i: usize) -> &mut dyn Env {
        self.slots[i].env.as_mut()
    }
}
