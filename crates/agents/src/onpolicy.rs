//! The on-policy loop of PPO — Stable-Baselines3's `OnPolicyAlgorithm.learn`:
//!
//! 1. collect `n_steps` steps from each of `n_envs` persistent environment copies
//!    with the current stochastic policy, keeping log π(a|s) and V(s); a time-limit
//!    truncation adds γ·V(s_T) to the last reward (the episode did not really end);
//! 2. GAE(γ, λ) advantages and returns A_t + V(s_t) (Schulman et al. 2016, eq. 16);
//! 3. the agent trains on the rollout (epochs of minibatches);
//! 4. at the first rollout boundary after every `eval_every` steps, deterministic
//!    evaluation episodes on a separate copy give one row of `metrics.csv`, then a
//!    checkpoint every `checkpoint_every` steps (networks, optimisers, normalisation
//!    statistics, environment replay state, counters) and at the end.
//!
//! Observation and reward normalisation (`VecNormalize`) are options of the loop.

use std::time::Instant;

use probrl_envs::Space;
use probrl_envs::registry::spec;
use probrl_estimators::Rng;
use probrl_run::Checkpoint;
use probrl_run::progress::Reporter;
use probrl_run::run_dir::{self, RunDir};

use crate::env_slots::EnvSlots;
use crate::episode::{EnvMaker, Stream, registry_maker, rng_for};
use crate::error::TrainError;
use crate::normalize::Normalizer;
use crate::registry::Summary;
use crate::step_run::{Counters, StepRun, Trainable, columns, evaluate_policy, open_run_dir};

/// The loop's settings, part of every on-policy algorithm's config.
#[derive(Clone, Debug, PartialEq)]
pub struct OnPolicySettings {
    /// Environment steps of the run (all copies together).
    pub total_steps: u64,
    /// Environment copies stepped together.
    pub n_envs: usize,
    /// Steps of each copy per rollout.
    pub n_steps: usize,
    /// Discount γ.
    pub gamma: f64,
    /// GAE λ.
    pub gae_lambda: f64,
    /// Normalise observations by running statistics.
    pub normalize_obs: bool,
    /// Normalise rewards by the running standard deviation of the discounted return.
    pub normalize_reward: bool,
    /// Evaluate every this many environment steps (at a rollout boundary).
    pub eval_every: u64,
    /// Deterministic episodes per evaluation.
    pub eval_episodes: u64,
    /// Checkpoint at the first evaluation this many steps after the last one.
    pub checkpoint_every: u64,
}

/// One rollout, time-major (`step · n_envs + copy`), ready for training.
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// Transitions.
    pub len: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// (Normalised) observations, `len × obs_dim`.
    pub obs: Vec<f32>,
    /// The actions drawn (before clipping to the bounds), `len × act_dim`.
    pub actions: Vec<f32>,
    /// log π(a|s) when drawn.
    pub log_probs: Vec<f32>,
    /// V(s) when drawn.
    pub values: Vec<f32>,
    /// GAE advantages.
    pub advantages: Vec<f32>,
    /// Value targets A + V.
    pub returns: Vec<f32>,
}

/// What an on-policy algorithm supplies to [`train_on_policy`].
pub trait OnPolicyAgent: Trainable {
    /// Draws an action at `obs` in the environment's units (the mode when
    /// `deterministic`) into `action`; returns (log π(a|s), V(s)).
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f32],
    ) -> Result<(f32, f32), TrainError>;
    /// V(obs).
    fn value(&mut self, obs: &[f64]) -> Result<f32, TrainError>;
    /// Trains on one rollout, with `rng` for minibatch order.
    fn train(&mut self, rollout: &Rollout, rng: &mut Rng) -> Result<(), TrainError>;
}

/// GAE(γ, λ) over a time-major rollout of `n_envs` copies: `dones[k]` marks a step
/// after which its copy's episode ended; `last_values` bootstrap each copy's last
/// step. Returns (advantages, returns).
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    n_envs: usize,
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let len = rewards.len();
    let steps = len / n_envs;
    let mut advantages = vec![0.0f32; len];
    let mut running = vec![0.0f32; n_envs];
    for t in (0..steps).rev() {
        for e in 0..n_envs {
            let k = t * n_envs + e;
            let next_value = if t + 1 == steps {
                last_values[e]
            } else {
                values[k + n_envs]
            };
            let live = if dones[k] { 0.0 } else { 1.0 };
            let delta = rewards[k] + gamma * next_value * live - values[k];
            running[e] = delta + gamma * lambda * live * running[e];
            advantages[k] = running[e];
        }
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

fn box_bounds(space: &Space, algo: &str) -> Result<(Vec<f64>, Vec<f64>), TrainError> {
    match space {
        Space::Box { low, high, .. } => Ok((low.clone(), high.clone())),
        other => Err(TrainError::Unsupported(format!(
            "{algo} here needs a continuous (Box) action space, the environment has {other}"
        ))),
    }
}

/// Trains `agent` with `settings` on the registered environment `run.env_id`.
pub fn train_on_policy(
    run: &StepRun,
    settings: &OnPolicySettings,
    mut agent: Box<dyn OnPolicyAgent>,
) -> Result<Summary, TrainError> {
    let maker: EnvMaker = registry_maker(&run.env_id)?;
    let threshold = spec(&run.env_id)?.reward_threshold;
    let mut slots = EnvSlots::new(&maker, settings.n_envs, run.seed)?;
    let (low, high) = box_bounds(slots.action_space(), &run.algo)?;
    let (d, a, n) = (slots.obs_dim(), low.len(), settings.n_envs);
    let mut eval_env = maker()?;
    let mut norm = Normalizer::new(
        settings.normalize_obs,
        settings.normalize_reward,
        d,
        n,
        settings.gamma,
    );
    let columns = columns("updates", agent.scalar_names());
    let (mut dir, ckpt) = open_run_dir(run, &columns)?;
    let mut c = Counters {
        final_eval: f64::NAN,
        best_eval: f64::NEG_INFINITY,
        ..Counters::default()
    };
    let observe_all = |slots: &EnvSlots, norm: &mut Normalizer| {
        let rows: Vec<f64> = (0..slots.len())
            .flat_map(|i| slots.obs(i).to_vec())
            .collect();
        norm.observe(&rows);
    };
    match &ckpt {
        Some(ckpt) => {
            agent.load(ckpt)?;
            slots.load(ckpt)?;
            norm.load(ckpt)?;
            c = Counters::load(ckpt)?;
        }
        None => observe_all(&slots, &mut norm),
    }
    let total = run.total_steps.unwrap_or(settings.total_steps);
    let start = Instant::now();
    let wall = |c: &Counters| c.wall_secs_before + start.elapsed().as_secs_f64();
    let mut reporter = Reporter::new(
        run.progress,
        format!("{} {} seed {}", run.algo, run.env_id, run.seed),
        "steps",
        total,
        c.env_steps,
    );
    let clip = |action: &[f32], out: &mut Vec<f64>| {
        out.clear();
        out.extend(
            action
                .iter()
                .zip(&low)
                .zip(&high)
                .map(|((&x, &lo), &hi)| f64::from(x).clamp(lo, hi)),
        );
    };
    let (mut action, mut env_action) = (vec![0.0f32; a], Vec::new());
    let mut last_row = (c.env_steps, Instant::now());
    let save = |dir: &mut RunDir,
                agent: &dyn OnPolicyAgent,
                slots: &EnvSlots,
                norm: &Normalizer,
                c: &Counters,
                wall: f64|
     -> Result<(), TrainError> {
        dir.flush()?;
        let mut ckpt = Checkpoint::default();
        agent.save(&mut ckpt);
        slots.save(&mut ckpt);
        norm.save(&mut ckpt);
        c.save(&mut ckpt, wall);
        Ok(ckpt.save_atomic(&dir.path().join(run_dir::CHECKPOINT))?)
    };
    let len = settings.n_steps * n;
    let gamma = settings.gamma as f32;
    while c.env_steps < total && !run.max_wall_secs.is_some_and(|t| wall(&c) >= t) {
        // 1. One rollout.
        let mut rollout = Rollout {
            len,
            obs_dim: d,
            act_dim: a,
            ..Rollout::default()
        };
        let (mut rewards, mut dones) = (Vec::with_capacity(len), Vec::with_capacity(len));
        for _ in 0..settings.n_steps {
            for i in 0..n {
                let obs = norm.obs(slots.obs(i));
                let mut rng = rng_for(run.seed, Stream::Train, c.env_steps, i as u64, 0);
                let (log_prob, value) = agent.act(&obs, false, &mut rng, &mut action)?;
                clip(&action, &mut env_action);
                let step = slots.step(i, &env_action)?;
                let done = step.terminated || step.truncated;
                let mut reward = norm.reward(i, step.reward, done) as f32;
                if step.truncated && !step.terminated {
                    reward += gamma * agent.value(&norm.obs(&step.next_obs))?;
                }
                rollout.obs.extend(obs.iter().map(|&v| v as f32));
                rollout.actions.extend_from_slice(&action);
                rollout.log_probs.push(log_prob);
                rollout.values.push(value);
                rewards.push(reward);
                dones.push(done);
                if let Some((ret, _)) = step.finished {
                    c.episode_done(ret);
                }
            }
            observe_all(&slots, &mut norm);
            c.env_steps += n as u64;
        }
        // 2. GAE.
        let last_values = (0..n)
            .map(|i| agent.value(&norm.obs(slots.obs(i))))
            .collect::<Result<Vec<f32>, TrainError>>()?;
        (rollout.advantages, rollout.returns) = gae(
            &rewards,
            &rollout.values,
            &dones,
            &last_values,
            n,
            gamma,
            settings.gae_lambda as f32,
        );
        // 3. Train.
        let mut rng = rng_for(run.seed, Stream::Update, c.gradient_steps, 0, 0);
        agent.train(&rollout, &mut rng)?;
        c.gradient_steps += 1;
        // 4. Evaluate, log, checkpoint.
        let since = c.env_steps % settings.eval_every;
        if since < len as u64 || c.env_steps >= total {
            let (mean, std) = evaluate_policy(
                eval_env.as_mut(),
                run.seed,
                c.rows,
                settings.eval_episodes,
                |obs, rng, env_action| {
                    agent.act(&norm.obs(obs), true, rng, &mut action)?;
                    clip(&action, env_action);
                    Ok(())
                },
            )?;
            let scalars = agent.take_scalars();
            let sps = c.log_evaluation(
                &mut dir,
                &columns,
                (mean, std),
                scalars,
                wall(&c),
                &mut last_row,
            )?;
            if c.checkpoint_due(settings.checkpoint_every, total) {
                save(&mut dir, agent.as_ref(), &slots, &norm, &c, wall(&c))?;
            }
            reporter.update(c.env_steps, || {
                format!("eval return {mean:.1} ± {std:.1}, {sps:.0} steps/s")
            });
        }
    }
    if c.last_checkpoint != c.env_steps {
        c.last_checkpoint = c.env_steps;
        save(&mut dir, agent.as_ref(), &slots, &norm, &c, wall(&c))?;
    }
    reporter.finish();
    Ok(c.summary(run, threshold, wall(&c)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_matches_the_recursion_with_episode_ends() {
        // Two copies, three steps; copy 0's episode ends after step 1.
        let rewards = [1.0, 0.5, 2.0, -1.0, 0.0, 1.0];
        let values = [0.2, 0.1, 0.4, 0.3, -0.1, 0.5];
        let dones = [false, false, true, false, false, false];
        let last = [0.7, -0.2];
        let (g, l) = (0.9f32, 0.8f32);
        let (adv, ret) = gae(&rewards, &values, &dones, &last, 2, g, l);
        // Copy 0: steps k = 0, 2, 4.
        let a4 = 0.0 + g * 0.7 - (-0.1);
        let a2 = 2.0 - 0.4; // ended: no bootstrap, no carry
        let a0 = 1.0 + g * 0.4 - 0.2 + g * l * a2;
        // Copy 1: steps k = 1, 3, 5.
        let a5 = 1.0 + g * -0.2 - 0.5;
        let a3 = -1.0 + g * 0.5 - 0.3 + g * l * a5;
        let a1 = 0.5 + g * 0.3 - 0.1 + g * l * a3;
        for (k, want) in [a0, a1, a2, a3, a4, a5].iter().enumerate() {
            assert!((adv[k] - want).abs() < 1e-6, "{k}: {} vs {want}", adv[k]);
            assert!((ret[k] - (want + values[k])).abs() < 1e-6);
        }
    }
}
