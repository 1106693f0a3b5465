//! A trained agent loaded from its run directory, for acting and evaluating outside
//! training: what `probrl eval` and the Python package's `probrl.load` use. It sits
//! above the [`crate::registry`] (it finds the run's algorithm there) as a front end.
//!
//! The policy acts as the training loop's evaluation does — the same observation
//! normalisation, action rescaling and clipping ([`Acting`]) — so that
//! [`Policy::evaluate`] at a run's seed and last evaluation index gives the returns
//! that evaluation logged.

use std::path::{Path, PathBuf};

use probrl_envs::Env;
use probrl_estimators::Rng;
use probrl_run::run_dir;

use crate::actions::ActionBounds;
use crate::error::TrainError;
use crate::run_types::{Acting, RunRequest};
use crate::step_run::evaluation_returns;

/// A trained agent's policy: its run's algorithm, environment and seed, and the
/// agent restored from the run's checkpoint.
pub struct Policy {
    dir: PathBuf,
    algo: String,
    env_id: String,
    seed: u64,
    obs_dim: usize,
    last_evaluation: u64,
    acting: Box<dyn Acting>,
}

impl std::fmt::Debug for Policy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Policy")
            .field("dir", &self.dir)
            .field("algo", &self.algo)
            .field("env_id", &self.env_id)
            .field("seed", &self.seed)
            .finish_non_exhaustive()
    }
}

impl Policy {
    /// The agent of the run in `dir` (its `run.json`, `config.toml` and checkpoint), on
    /// the run's environment.
    pub fn load(dir: &Path) -> Result<Self, TrainError> {
        Self::load_on(dir, None)
    }

    /// [`Policy::load`] for acting on `env_id` instead of the run's environment (one
    /// with the same observation and action shapes: another version of the task,
    /// say); a checkpoint that does not fit it is an error naming the entry.
    pub fn load_on(dir: &Path, env_id: Option<&str>) -> Result<Self, TrainError> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read_to_string(&path).map_err(|e| {
                TrainError::Config(format!(
                    "{} is not a run directory: cannot read {name} ({e})",
                    dir.display()
                ))
            })
        };
        let run: serde_json::Value = serde_json::from_str(&read(run_dir::RUN)?)
            .map_err(|e| TrainError::Config(format!("{}: {}: {e}", dir.display(), run_dir::RUN)))?;
        let field = |key: &str| {
            run.get(key).cloned().ok_or_else(|| {
                TrainError::Config(format!(
                    "{}: {} has no `{key}`",
                    dir.display(),
                    run_dir::RUN
                ))
            })
        };
        let algo = field("algo")?.as_str().unwrap_or_default().to_string();
        let trained_on = field("env")?.as_str().unwrap_or_default().to_string();
        let seed = field("seed")?.as_u64().unwrap_or_default();
        let device = run
            .get("device")
            .and_then(|d| d.as_str())
            .unwrap_or("cpu")
            .to_string();
        let entry = crate::registry::find(&algo)?;
        let env_id = env_id.unwrap_or(&trained_on).to_string();
        let obs_dim = probrl_envs::registry::make(&env_id)?
            .observation_space()
            .flat_dim();
        let request = RunRequest {
            algo: algo.clone(),
            env_id: env_id.clone(),
            config_text: Some(read(run_dir::CONFIG)?),
            overrides: Vec::new(),
            seed,
            out: dir.to_path_buf(),
            max_wall_secs: None,
            total_steps: None,
            episodes: None,
            stop_when_solved: false,
            resume: false,
            progress: probrl_run::progress::Progress::Quiet,
            device,
            video_every: None,
        };
        let acting = (entry.load)(&request).map_err(|e| {
            TrainError::Config(format!(
                "{} ({algo} trained on {trained_on}) does not load for {env_id}: {e}",
                dir.display()
            ))
        })?;
        let rows = acting.checkpoint_rows();
        Ok(Self {
            dir: dir.to_path_buf(),
            algo,
            env_id,
            seed,
            obs_dim,
            last_evaluation: rows.saturating_sub(1),
            acting,
        })
    }

    /// The algorithm's name.
    pub fn algo(&self) -> &str {
        &self.algo
    }

    /// The environment it acts on.
    pub fn env_id(&self) -> &str {
        &self.env_id
    }

    /// The run's seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The length of the observations it takes.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The index of the run's last metrics row: with the run's seed, the evaluation
    /// [`Policy::evaluate`] repeats (for a run that evaluates periodically, the last
    /// evaluation it logged).
    pub fn last_evaluation(&self) -> u64 {
        self.last_evaluation
    }

    /// The action at `obs` as the environment takes it (a discrete action as its
    /// index): the policy's mode when `deterministic`, else a sample drawn with `rng`.
    pub fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
    ) -> Result<Vec<f64>, TrainError> {
        if obs.len() != self.obs_dim {
            return Err(TrainError::Config(format!(
                "an observation of {} values; the {} policy of {} takes {}",
                obs.len(),
                self.algo,
                self.env_id,
                self.obs_dim
            )));
        }
        if let Some(bad) = obs.iter().find(|v| !v.is_finite()) {
            return Err(TrainError::Config(format!(
                "the observation holds {bad}: every value must be finite"
            )));
        }
        let mut action = Vec::new();
        self.acting.act(obs, deterministic, rng, &mut action)?;
        Ok(action)
    }

    /// The seeds [`Policy::evaluate`] resets its `episodes` episodes with (Gymnasium's
    /// `env.reset(seed=…)` starts the same episode of the same task).
    pub fn reset_seeds(&self, (seed, index): (u64, u64), episodes: u64) -> Vec<u64> {
        (0..episodes)
            .map(|e| crate::env_slots::episode_seed(seed, crate::episode::Stream::Eval, index, e))
            .collect()
    }

    /// The returns of `episodes` episodes on `env`, as the training loop's evaluation
    /// `index` plays them with `seed` (reset seeds and noise streams derive from both;
    /// the run's seed and [`Policy::last_evaluation`] repeat its last evaluation), the
    /// policy's mode when `deterministic`. `on_step` sees the environment before every
    /// step (to record frames).
    pub fn evaluate(
        &mut self,
        env: &mut dyn Env,
        (seed, index): (u64, u64),
        episodes: u64,
        deterministic: bool,
        mut on_step: impl FnMut(&mut dyn Env) -> Result<(), TrainError>,
    ) -> Result<Vec<f64>, TrainError> {
        let bounds = ActionBounds::of(env.action_space())?;
        let acting = &mut self.acting;
        evaluation_returns(
            env,
            &bounds,
            (seed, index),
            episodes,
            |obs, rng, env_action| acting.act(obs, deterministic, rng, env_action),
            |_, env| on_step(env),
        )
    }
}
