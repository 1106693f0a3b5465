//! Seconds per CARSM update (Ch. 3, Alg. 6 with its critic training) on synthetic
//! data of a task's shapes — T on-policy steps, K action dimensions of C categories,
//! the default 2×64 tanh networks, n_critic = 50, L = T replay rows — the Rust side
//! of `scripts/bench_carsm.py`, which times a PyTorch implementation of the same
//! update in the same run.
//!
//! The rollout's observations and rewards are standard normals, its actions drawn by
//! the policy itself (so the pseudo-action counts are those of the initial policy);
//! episodes are cut every `episode_len` steps by a time limit. The replay buffer is
//! filled by one untimed update first.

use std::sync::Arc;
use std::time::Instant;

use probrl_agents::carsm::{Carsm, CarsmConfig};
use probrl_agents::episode::EnvMaker;
use probrl_agents::episodic::EnvShape;
use probrl_agents::onpolicy::{OnPolicyAgent, Rollout, UpdateContext};
use probrl_agents::step_run::Trainable;
use probrl_envs::{EnvError, Space};
use probrl_estimators::Rng;
use serde::Serialize;

use crate::ExperimentError;

/// The benchmark's shapes.
#[derive(Clone, Debug)]
pub struct CarsmBenchConfig {
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimensions K (a Box space, discretised).
    pub dims: usize,
    /// Categories per dimension C.
    pub categories: usize,
    /// Steps per update T.
    pub steps: usize,
    /// Episode length (a time limit cuts episodes).
    pub episode_len: usize,
    /// Timed updates.
    pub updates: usize,
    /// Seed.
    pub seed: u64,
}

/// What the benchmark measured.
#[derive(Clone, Debug, Serialize)]
pub struct CarsmBenchResult {
    /// Observation dimension.
    pub obs_dim: usize,
    /// K.
    pub dims: usize,
    /// C.
    pub categories: usize,
    /// T.
    pub steps: usize,
    /// Rayon threads.
    pub threads: usize,
    /// Mean seconds per update.
    pub secs_per_update: f64,
    /// Mean unique pseudo actions per state over the timed updates.
    pub unique_pseudo_actions: f64,
}

/// Times `config.updates` CARSM updates after one untimed one.
pub fn run(config: &CarsmBenchConfig) -> Result<CarsmBenchResult, ExperimentError> {
    let shape = EnvShape {
        obs_dim: config.obs_dim,
        action_space: Space::uniform_box(-1.0, 1.0, config.dims),
    };
    let agent_config = CarsmConfig {
        categories: config.categories,
        n_steps: config.steps,
        ..CarsmConfig::default()
    };
    let mut agent = Carsm::new(&agent_config, &shape, config.seed)?;
    let envs: EnvMaker = Arc::new(|| Err(EnvError::InvalidAction("unused".into())));
    let mut rng = Rng::new(config.seed);
    let mut elapsed = 0.0;
    let mut pseudo = 0.0;
    for update in 0..=config.updates {
        let rollout = synthetic_rollout(&mut agent, config, &mut rng)?;
        let ctx = UpdateContext {
            envs: &envs,
            seed: config.seed,
            update: update as u64,
            first_episode: 0,
        };
        let start = Instant::now();
        // As the training loop runs it.
        probrl_nn::parallel::on_pool(|| agent.train(&rollout, &ctx))?;
        let secs = start.elapsed().as_secs_f64();
        let scalars = agent.take_scalars();
        if update > 0 {
            elapsed += secs;
            pseudo += scalars[4];
        }
    }
    Ok(CarsmBenchResult {
        obs_dim: config.obs_dim,
        dims: config.dims,
        categories: config.categories,
        steps: config.steps,
        threads: rayon::current_num_threads(),
        secs_per_update: elapsed / config.updates as f64,
        unique_pseudo_actions: pseudo / config.updates as f64,
    })
}

/// T steps of standard-normal observations and rewards with the policy's own actions.
fn synthetic_rollout(
    agent: &mut Carsm,
    config: &CarsmBenchConfig,
    rng: &mut Rng,
) -> Result<Rollout, ExperimentError> {
    let (d, t_len) = (config.obs_dim, config.steps);
    let width = agent.record_width();
    let mut r = Rollout {
        len: t_len,
        n_envs: 1,
        obs_dim: d,
        act_dim: config.dims,
        record_width: width,
        ..Rollout::default()
    };
    let normals = |n: usize, rng: &mut Rng| -> Vec<f64> { (0..n).map(|_| rng.normal()).collect() };
    r.obs = normals(t_len * d, rng);
    r.rewards = normals(t_len, rng);
    r.actions = vec![0.0; t_len * config.dims];
    r.records = vec![0.0; t_len * width];
    for t in 0..t_len {
        agent.act(
            &r.obs[t * d..(t + 1) * d],
            false,
            rng,
            &mut r.actions[t * config.dims..(t + 1) * config.dims],
            &mut r.records[t * width..(t + 1) * width],
        )?;
        let cut = (t + 1) % config.episode_len == 0;
        r.terminated.push(false);
        r.truncated.push(cut);
        if cut {
            r.final_obs.push((t, normals(d, rng)));
        }
    }
    r.last_obs = normals(d, rng);
    Ok(r)
}
