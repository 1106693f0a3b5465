//! What the step-based loops ([`crate::offpolicy`], [`crate::onpolicy`]) share: the
//! run directory with resume checks, the counters saved in every
//! checkpoint, deterministic evaluation on a separate copy, and the summary.

use probrl_estimators::Rng;
use probrl_run::Checkpoint;
use probrl_run::run_dir::{self, RunDir};

/// What every step-based algorithm reports and checkpoints, whichever loop drives it.
pub trait Trainable: Send {
    /// Names of the scalars [`Trainable::take_scalars`] returns (`losses/…`).
    fn scalar_names(&self) -> &'static [&'static str];
    /// Means of the scalars over the updates since the last call (NaN before the
    /// first).
    fn take_scalars(&mut self) -> Vec<f64>;
    /// Adds networks and optimiser states to a checkpoint.
    fn save(&self, ckpt: &mut Checkpoint);
    /// Restores them.
    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError>;
}

use crate::actions::ActionBounds;
use crate::env_slots::episode_seed;
use crate::episode::{EpisodeEvent, play_episode};
use crate::episode::{Stream, rng_for};
use crate::error::TrainError;
use crate::run_types::{StepRun, Summary, without_budget};

/// Counters of a step-based run, saved in every checkpoint (`gradient_steps` counts
/// the algorithm's updates).
#[derive(Clone, Debug, Default)]
pub(crate) struct Counters {
    pub(crate) env_steps: u64,
    pub(crate) episodes: u64,
    pub(crate) gradient_steps: u64,
    pub(crate) rows: u64,
    pub(crate) wall_secs_before: f64,
    pub(crate) last_checkpoint: u64,
    pub(crate) final_eval: f64,
    pub(crate) best_eval: f64,
    /// Last 100 training-episode returns.
    pub(crate) recent: Vec<f64>,
    /// Sum and count of the training returns since the last row.
    pub(crate) train_sum: f64,
    pub(crate) train_count: u64,
}

impl Counters {
    pub(crate) fn save(&self, ckpt: &mut Checkpoint, wall_secs: f64) {
        ckpt.put_u64("run.env_steps", self.env_steps);
        ckpt.put_u64("run.episodes", self.episodes);
        ckpt.put_u64("run.gradient_steps", self.gradient_steps);
        ckpt.put_u64("run.rows", self.rows);
        ckpt.put_u64("run.last_checkpoint", self.last_checkpoint);
        ckpt.put_f64s("run.wall_secs", &[wall_secs]);
        ckpt.put_f64s("run.evals", &[self.final_eval, self.best_eval]);
        ckpt.put_f64s("run.recent_returns", &self.recent);
        ckpt.put_f64s(
            "run.train_since_row",
            &[self.train_sum, self.train_count as f64],
        );
    }

    pub(crate) fn load(ckpt: &Checkpoint) -> Result<Self, TrainError> {
        let evals = ckpt.f64s("run.evals")?;
        Ok(Self {
            env_steps: ckpt.u64("run.env_steps")?,
            episodes: ckpt.u64("run.episodes")?,
            gradient_steps: ckpt.u64("run.gradient_steps")?,
            rows: ckpt.u64("run.rows")?,
            wall_secs_before: ckpt.f64s("run.wall_secs")?[0],
            last_checkpoint: ckpt.u64("run.last_checkpoint")?,
            final_eval: evals[0],
            best_eval: evals[1],
            recent: ckpt.f64s("run.recent_returns")?.to_vec(),
            train_sum: ckpt.f64s("run.train_since_row")?[0],
            train_count: ckpt.f64s("run.train_since_row")?[1] as u64,
        })
    }
}

/// Opens the run directory: a new one, or (with `resume`) the existing one checked
/// against this run, reopened at its checkpoint, which is returned.
pub fn open_run_dir(
    run: &StepRun,
    columns: &[String],
) -> Result<(RunDir, Option<Checkpoint>), TrainError> {
    if !run.resume {
        let dir = RunDir::create(&run.out, &run.run_json(), &run.config_toml, columns)?;
        return Ok((dir, None));
    }
    let read = |name: &str| {
        let path = run.out.join(name);
        std::fs::read_to_string(&path).map_err(|e| TrainError::io(&path, e))
    };
    let saved_run = read(run_dir::RUN)?;
    if saved_run != run.run_json() {
        return Err(TrainError::Config(format!(
            "--resume: {} was started as {saved_run}, not {}",
            run.out.display(),
            run.run_json()
        )));
    }
    // The budget may grow on resume (a run continued further); nothing else may change.
    let saved_config = read(run_dir::CONFIG)?;
    if without_budget(&saved_config) != without_budget(&run.config_toml) {
        return Err(TrainError::Config(format!(
            "--resume: the config differs from the one saved in {}",
            run.out.join(run_dir::CONFIG).display()
        )));
    }
    if saved_config != run.config_toml {
        probrl_run::atomic::write_atomic(
            &run.out.join(run_dir::CONFIG),
            run.config_toml.as_bytes(),
        )?;
    }
    let path = run.out.join(run_dir::CHECKPOINT);
    if !Checkpoint::exists(&path) {
        return Ok((RunDir::resume(&run.out, 0)?, None));
    }
    let (ckpt, warning) = Checkpoint::load_latest(&path)?;
    if let Some(warning) = warning {
        eprintln!("warning: {warning}");
    }
    let rows = ckpt.u64("run.rows")?;
    Ok((RunDir::resume(&run.out, rows)?, Some(ckpt)))
}

/// Mean and standard deviation of the undiscounted returns of `episodes` evaluation
/// episodes on `env`, evaluation `index` (reset seeds and noise streams derive from
/// it); `act(obs, rng, env_action)` gives the policy's deterministic action in the
/// environment's units.
pub fn evaluate_policy(
    env: &mut dyn probrl_envs::Env,
    bounds: &ActionBounds,
    seed: u64,
    index: u64,
    episodes: u64,
    mut act: impl FnMut(&[f64], &mut Rng, &mut Vec<f64>) -> Result<(), TrainError>,
) -> Result<(f64, f64), TrainError> {
    let mut returns = Vec::with_capacity(episodes as usize);
    for e in 0..episodes {
        let mut rng = rng_for(seed, Stream::Eval, index, e, 0);
        let reset_seed = episode_seed(seed, Stream::Eval, index, e);
        returns.push(play_episode(
            env,
            bounds,
            reset_seed,
            &mut rng,
            |event| match event {
                EpisodeEvent::Act {
                    obs,
                    rng,
                    env_action,
                } => act(obs, rng, env_action),
                _ => Ok(()),
            },
        )?);
    }
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Ok((mean, var.sqrt()))
}

/// The columns of a step-based loop's `metrics.csv`: its counters (`updates` names
/// the algorithm's update count), the evaluation, then the algorithm's scalars.
pub(crate) fn columns(updates: &str, scalars: &[&str]) -> Vec<String> {
    [
        "env_steps",
        "episodes",
        updates,
        "charts/eval_return",
        "charts/eval_return_std",
        "charts/train_return",
        "charts/train_return_100",
    ]
    .iter()
    .chain(scalars)
    .map(|s| s.to_string())
    .collect()
}

impl Counters {
    /// Writes the metrics row of an evaluation (mean, std) with the algorithm's
    /// `scalars`; `clock` holds the steps and time of the previous row. Returns the
    /// steps per second since then.
    pub(crate) fn log_evaluation(
        &mut self,
        dir: &mut RunDir,
        columns: &[String],
        (mean, std): (f64, f64),
        scalars: Vec<f64>,
        wall_secs: f64,
        clock: &mut (u64, std::time::Instant),
    ) -> Result<f64, TrainError> {
        self.record_evaluation(mean);
        let mut values = vec![
            self.env_steps as f64,
            self.episodes as f64,
            self.gradient_steps as f64,
            mean,
            std,
            self.take_train_return(),
            self.recent_mean(),
        ];
        values.extend(scalars);
        let sps = self.write_row(dir, columns, &values, wall_secs, clock)?;
        // Rows are minutes apart: make each visible at once (`tail -f metrics.csv`).
        dir.flush()?;
        Ok(sps)
    }

    /// Counts an evaluation's mean return as the last and (if so) the best.
    pub(crate) fn record_evaluation(&mut self, mean: f64) {
        self.final_eval = mean;
        self.best_eval = self.best_eval.max(mean);
    }

    /// Writes the next metrics row; `clock` holds the steps and time of the previous
    /// row. Returns the steps per second since then.
    pub(crate) fn write_row(
        &mut self,
        dir: &mut RunDir,
        columns: &[String],
        values: &[f64],
        wall_secs: f64,
        clock: &mut (u64, std::time::Instant),
    ) -> Result<f64, TrainError> {
        self.rows += 1;
        let now = std::time::Instant::now();
        let sps =
            (self.env_steps - clock.0) as f64 / now.duration_since(clock.1).as_secs_f64().max(1e-9);
        *clock = (self.env_steps, now);
        dir.log(self.rows, values, columns, wall_secs, sps)?;
        Ok(sps)
    }

    /// Whether a checkpoint is due after this row (every `every` steps and at the
    /// end); marks it taken.
    pub(crate) fn checkpoint_due(&mut self, every: u64, total: u64) -> bool {
        let due = self.env_steps - self.last_checkpoint >= every || self.env_steps >= total;
        if due {
            self.last_checkpoint = self.env_steps;
        }
        due
    }

    /// Counts a finished training episode.
    pub(crate) fn episode_done(&mut self, ret: f64) {
        self.episodes += 1;
        self.train_sum += ret;
        self.train_count += 1;
        self.recent.push(ret);
        if self.recent.len() > 100 {
            self.recent.remove(0);
        }
    }

    /// The mean training return since the last row (NaN for none), then starts again.
    pub(crate) fn take_train_return(&mut self) -> f64 {
        let mean = if self.train_count > 0 {
            self.train_sum / self.train_count as f64
        } else {
            f64::NAN
        };
        (self.train_sum, self.train_count) = (0.0, 0);
        mean
    }

    /// The mean return of the last 100 training episodes (NaN before the first): the
    /// moving average the dissertation's Ch. 3 curves plot.
    pub(crate) fn recent_mean(&self) -> f64 {
        if self.recent.is_empty() {
            f64::NAN
        } else {
            self.recent.iter().sum::<f64>() / self.recent.len() as f64
        }
    }

    /// The summary of a run that ends with these counters.
    pub(crate) fn summary(&self, run: &StepRun, threshold: Option<f64>, wall_secs: f64) -> Summary {
        let recent_mean = self.recent_mean();
        Summary {
            algo: run.algo.clone(),
            env: run.env_id.clone(),
            seed: run.seed,
            episodes: self.episodes,
            updates: self.gradient_steps,
            env_steps: self.env_steps,
            wall_secs,
            solved: threshold.is_some_and(|t| self.final_eval >= t),
            solved_wall_secs: None,
            solved_updates: None,
            final_mean_return_100: recent_mean,
            out: run.out.display().to_string(),
            final_eval_return: self.final_eval,
            best_eval_return: self.best_eval,
            steps_per_second: self.env_steps as f64 / wall_secs.max(1e-9),
        }
    }
}
