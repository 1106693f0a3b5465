//! A batch of whole episodes for the actor-critic and score-function agents.

use crate::agent::UpdateContext;
use crate::episode::{Episode, Stream, env_seed, rng_for, run_episode};
use crate::error::TrainError;
use probrl_envs::Env;
use probrl_estimators::Rng;
use probrl_nn::DenseMlp;

/// Runs episodes `ctx.episodes_so_far, …` with `run(env, reset_seed, rng)` — each
/// with its own seeded reset and RNG stream — until they hold at least `min_steps`
/// steps (at least one episode).
pub fn collect_episodes(
    ctx: &UpdateContext<'_>,
    min_steps: usize,
    mut run: impl FnMut(&mut dyn Env, u64, &mut Rng) -> Result<Episode, TrainError>,
) -> Result<Vec<Episode>, TrainError> {
    let mut env = (ctx.envs)()?;
    let mut episodes = Vec::new();
    let mut steps = 0;
    while episodes.is_empty() || steps < min_steps {
        let index = ctx.episodes_so_far + episodes.len() as u64;
        let mut rng = rng_for(ctx.seed, Stream::Train, index, 0, 0);
        let episode = run(
            env.as_mut(),
            env_seed(ctx.seed, Stream::Train, index),
            &mut rng,
        )?;
        steps += episode.len();
        episodes.push(episode);
    }
    Ok(episodes)
}

/// Whole episodes collected until at least `min_steps` steps (at least one episode).
pub struct Batch {
    /// The episodes, in order.
    pub episodes: Vec<Episode>,
    /// Observations of all steps, `N × obs_dim`.
    pub obs: Vec<f64>,
    /// Logits of all steps, `N × C`.
    pub logits: Vec<f64>,
    /// Actions of all steps.
    pub actions: Vec<usize>,
}

impl Batch {
    /// Collects episodes `ctx.episodes_so_far, …` under the policy.
    pub fn collect(
        ctx: &UpdateContext<'_>,
        policy: &DenseMlp,
        min_steps: usize,
    ) -> Result<Self, TrainError> {
        let episodes = collect_episodes(ctx, min_steps, |env, reset_seed, rng| {
            run_episode(env, policy, reset_seed, rng, false)
        })?;
        let obs = episodes
            .iter()
            .flat_map(|e| e.obs.iter().copied())
            .collect();
        let logits = episodes
            .iter()
            .flat_map(|e| e.logits.iter().copied())
            .collect();
        let actions = episodes
            .iter()
            .flat_map(|e| e.actions.iter().copied())
            .collect();
        Ok(Self {
            episodes,
            obs,
            logits,
            actions,
        })
    }

    /// Total steps.
    pub fn steps(&self) -> usize {
        self.actions.len()
    }

    /// Mean undiscounted return of the episodes.
    pub fn mean_return(&self) -> f64 {
        self.episodes.iter().map(Episode::total_reward).sum::<f64>() / self.episodes.len() as f64
    }
}

/// Scales `values` to mean 0 and standard deviation 1 (unchanged if constant).
pub fn normalise(values: &mut [f64]) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let sd = var.sqrt();
    for v in values.iter_mut() {
        *v = (*v - mean) / (sd + 1e-8);
    }
}
