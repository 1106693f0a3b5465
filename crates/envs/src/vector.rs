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

/// Parallel copies of one environment.
pub struct VecEnv {
    envs: Vec<Box<dyn Env>>,
    obs_dim: usize,
    obs: Vec<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    final_obs: Vec<Option<Vec<f64>>>,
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

    /// Wraps existing environments (all with the same spaces).
    pub fn from_envs(envs: Vec<Box<dyn Env>>) -> Self {
        let n = envs.len();
        let obs_dim = envs[0].observation_space().flat_dim();
        Self {
            envs,
            obs_dim,
            obs: vec![0.0; n * obs_dim],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            final_obs: vec![None; n],
        }
    }

    /// Number of copies.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false: a vector environment has at least one copy.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The action space of one copy.
    pub fn action_space(&self) -> &Space {
        self.envs[0].action_space()
    }

    /// The observation space of one copy.
    pub fn observation_space(&self) -> &Space {
        self.envs[0].observation_space()
    }

    /// Resets every copy (copy i with `seed + i`); returns the observations, `n × d`.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<&[f64], EnvError> {
        let d = self.obs_dim;
        self.envs
            .par_iter_mut()
            .zip(self.obs.par_chunks_mut(d))
            .enumerate()
            .try_for_each(|(i, (env, out))| {
                let (obs, _) = env.reset(seed.map(|s| s.wrapping_add(i as u64)))?;
                out.copy_from_slice(obs);
                Ok(())
            })?;
        Ok(&self.obs)
    }

    /// Steps copy i with `actions[i]`, in parallel, resetting finished episodes.
    pub fn step(&mut self, actions: &[Action<'_>]) -> Result<(), EnvError> {
        if actions.len() != self.envs.len() {
            return Err(EnvError::InvalidAction(format!(
                "{} actions for {} environments",
                actions.len(),
                self.envs.len()
            )));
        }
        let d = self.obs_dim;
        self.envs
            .par_iter_mut()
            .zip(self.obs.par_chunks_mut(d))
            .zip(self.rewards.par_iter_mut())
            .zip(self.terminated.par_iter_mut())
            .zip(self.truncated.par_iter_mut())
            .zip(self.final_obs.par_iter_mut())
            .zip(actions.par_iter())
            .try_for_each(|((((((env, out), reward), term), trunc), last), action)| {
                let t = env.step(*action)?;
                *reward = t.reward;
                *term = t.terminated;
                *trunc = t.truncated;
                if t.terminated || t.truncated {
                    *last = Some(t.obs.to_vec());
                    let (obs, _) = env.reset(None)?;
                    out.copy_from_slice(obs);
                } else {
                    *last = None;
                    out.copy_from_slice(t.obs);
                }
                Ok(())
            })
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
        self.final_obs[i].as_deref()
    }

    /// Copy `i`.
    pub fn env_mut(&mut self, i: usize) -> &mut dyn Env {
        self.envs[i].as_mut()
    }
}
