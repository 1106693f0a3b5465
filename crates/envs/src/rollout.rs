//! Random-policy rollouts and step-rate measurements (`probrl env rollout`, `env bench`).

use std::time::Instant;

use probrl_rng::Rng;

use crate::env::{Env, EnvError, Transition};
use crate::registry::make;
use crate::space::{Action, Space};
use crate::vector::VecEnv;

/// Draws uniformly random actions from a space into reusable buffers.
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    space: Space,
    continuous: Vec<f64>,
    discrete: Vec<usize>,
}

impl RandomPolicy {
    /// A policy for `space`; infinite box bounds are sampled as a standard normal.
    pub fn new(space: &Space) -> Self {
        Self {
            space: space.clone(),
            continuous: vec![0.0; space.flat_dim()],
            discrete: vec![0; space.flat_dim()],
        }
    }

    /// Steps `env` with a fresh random action.
    pub fn step<'e>(
        &mut self,
        env: &'e mut dyn Env,
        rng: &mut Rng,
    ) -> Result<Transition<'e>, EnvError> {
        match &self.space {
            Space::Discrete { n } => env.step(Action::Discrete(rng.below(*n))),
            Space::Box { low, high, .. } => {
                for ((v, &l), &h) in self.continuous.iter_mut().zip(low).zip(high) {
                    *v = if l.is_finite() && h.is_finite() {
                        l + (h - l) * rng.uniform()
                    } else {
                        rng.normal()
                    };
                }
                env.step(Action::Continuous(&self.continuous))
            }
            Space::MultiDiscrete { nvec } => {
                for (v, &n) in self.discrete.iter_mut().zip(nvec) {
                    *v = rng.below(n);
                }
                env.step(Action::MultiDiscrete(&self.discrete))
            }
        }
    }
}

/// Summary of random-policy episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutStats {
    /// Episode returns.
    pub returns: Vec<f64>,
    /// Episode lengths.
    pub lengths: Vec<usize>,
    /// Wall time, seconds.
    pub wall_secs: f64,
}

fn mean_std(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = values.clone().count() as f64;
    let mean = values.clone().sum::<f64>() / n;
    let var = if n > 1.0 {
        values.map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

impl RolloutStats {
    /// Mean and sample standard deviation of the returns.
    pub fn return_mean_std(&self) -> (f64, f64) {
        mean_std(self.returns.iter().copied())
    }

    /// Mean and sample standard deviation of the lengths.
    pub fn length_mean_std(&self) -> (f64, f64) {
        mean_std(self.lengths.iter().map(|&l| l as f64))
    }
}

/// Runs `episodes ≥ 1` episodes of `id` (with its time limit) under a uniformly random
/// policy. The environment is seeded once with `seed` (later episodes continue its
/// stream, as in Gymnasium); the policy uses stream 1 of `seed`.
pub fn random_rollouts(id: &str, episodes: usize, seed: u64) -> Result<RolloutStats, EnvError> {
    let mut env = make(id)?;
    let mut policy = RandomPolicy::new(env.action_space());
    let mut rng = Rng::stream(seed, 1);
    let start = Instant::now();
    let (mut returns, mut lengths) = (Vec::with_capacity(episodes), Vec::with_capacity(episodes));
    for e in 0..episodes {
        env.reset(if e == 0 { Some(seed) } else { None })?;
        let (mut total, mut length) = (0.0, 0usize);
        loop {
            let t = policy.step(env.as_mut(), &mut rng)?;
            total += t.reward;
            length += 1;
            if t.terminated || t.truncated {
                break;
            }
        }
        returns.push(total);
        lengths.push(length);
    }
    Ok(RolloutStats {
        returns,
        lengths,
        wall_secs: start.elapsed().as_secs_f64(),
    })
}

/// Steps per second of one environment under random actions, for about `secs`.
pub fn single_env_rate(id: &str, secs: f64) -> Result<f64, EnvError> {
    let mut env = make(id)?;
    let mut policy = RandomPolicy::new(env.action_space());
    let mut rng = Rng::new(0);
    env.reset(Some(0))?;
    let start = Instant::now();
    let mut steps = 0u64;
    loop {
        for _ in 0..4096 {
            let done = {
                let t = policy.step(env.as_mut(), &mut rng)?;
                t.terminated || t.truncated
            };
            if done {
                env.reset(None)?;
            }
        }
        steps += 4096;
        let elapsed = start.elapsed().as_secs_f64();
        if elapsed >= secs {
            return Ok(steps as f64 / elapsed);
        }
    }
}

/// Steps per second (environment steps, all copies) of a [`VecEnv`] with `copies`
/// environments stepped by `threads` threads under fresh random actions every step
/// (as [`single_env_rate`]), for about `secs`.
pub fn vector_env_rate(
    id: &str,
    copies: usize,
    threads: usize,
    secs: f64,
) -> Result<f64, EnvError> {
    let mut envs = VecEnv::with_threads(id, copies, threads)?;
    envs.reset(Some(0))?;
    let mut rng = Rng::new(0);
    let space = envs.action_space().clone();
    let dim = space.flat_dim();
    let mut discrete = vec![0usize; copies];
    let mut continuous = vec![0.0f64; copies * dim];
    let start = Instant::now();
    let mut steps = 0u64;
    loop {
        for _ in 0..16 {
            let actions: Vec<Action<'_>> = match &space {
                Space::Discrete { n } => {
                    discrete.iter_mut().for_each(|a| *a = rng.below(*n));
                    discrete.iter().map(|&a| Action::Discrete(a)).collect()
                }
                Space::Box { low, high, .. } => {
                    for chunk in continuous.chunks_mut(dim) {
                        for ((v, l), h) in chunk.iter_mut().zip(low).zip(high) {
                            *v = l + (h - l) * rng.uniform();
                        }
                    }
                    continuous.chunks(dim).map(Action::Continuous).collect()
                }
                Space::MultiDiscrete { nvec } => {
                    return Err(EnvError::InvalidAction(format!(
                        "no vector benchmark for MultiDiscrete({nvec:?})"
                    )));
                }
            };
            envs.step(&actions)?;
        }
        steps += 16 * copies as u64;
        let elapsed = start.elapsed().as_secs_f64();
        if elapsed >= secs {
            return Ok(steps as f64 / elapsed);
        }
    }
}
