//! The run loop's core that the two protocols ([`crate::offpolicy`]: act, store,
//! train every step; [`crate::onpolicy`]: collect a rollout, train on it) drive:
//! `RunLoop` owns the run directory with its resume checks, the counters saved in
//! every checkpoint, wall time, evaluation rows, checkpoints, progress output and the
//! end of a run (finished, out of time, or stopped by a signal); deterministic
//! evaluation on a separate copy ([`evaluate_policy`]) and the summary.

use probrl_estimators::Rng;
use probrl_run::Checkpoint;
use probrl_run::run_dir::{self, RunDir};

/// What every step-based algorithm reports and checkpoints, whichever loop drives it:
/// its state ([`Checkpointable`], under the empty key) is what a checkpoint holds of it.
pub trait Trainable: Send + Checkpointable {
    /// Names of the scalars [`Trainable::take_scalars`] returns (`losses/…`).
    fn scalar_names(&self) -> &'static [&'static str];
    /// Means of the scalars over the updates since the last call (NaN before the
    /// first).
    fn take_scalars(&mut self) -> Vec<f64>;
}

/// Declares a step-based algorithm's config with [`algo_config!`](macro@crate::algo_config)
/// (PPO's directly, every off-policy one through
/// [`offpolicy_config!`](crate::offpolicy_config)): its own fields, then the budget
/// block every step-based run shares — `total_steps`, `n_envs`, `eval_every`,
/// `eval_episodes`, `checkpoint_every`, the two evaluation keys with their default and
/// doc line given — each at least 1 (0 would be no budget or no evaluation, which a
/// step-based run cannot have); `check` runs first.
#[macro_export]
macro_rules! step_config {
    (
        $(#[$meta:meta])*
        pub struct $name:ident { $($fields:tt)* }
        $(modes { $($modes:tt)* })?
        budget(
            eval_every: $every:expr => $every_doc:literal,
            eval_episodes: $episodes:expr => $episodes_doc:literal $(,)?
        )
        check($self_:ident) $check:block
    ) => {
        $crate::algo_config! {
            $(#[$meta])*
            pub struct $name {
                $($fields)*
                /// Environment steps of the run (all copies together). \[D\] 10⁶ for MuJoCo
                pub total_steps: u64 = 1_000_000,
                /// Training copies of the environment, stepped together. [P: SB3] 1
                pub n_envs: usize = 1,
                #[doc = $every_doc]
                pub eval_every: u64 = $every,
                #[doc = $episodes_doc]
                pub eval_episodes: u64 = $episodes,
                /// Checkpoint at the first evaluation this many steps after the last one. \[P\]
                pub checkpoint_every: u64 = 50_000,
            }
            modes { $($($modes)*)? }

            check($self_) {
                let own: Result<(), $crate::error::TrainError> = $check;
                own?;
                $crate::algo_config::at_least_one(&[
                    ("total_steps", $self_.total_steps),
                    ("n_envs", $self_.n_envs as u64),
                    ("eval_every", $self_.eval_every),
                    ("eval_episodes", $self_.eval_episodes),
                    ("checkpoint_every", $self_.checkpoint_every),
                ])
            }
        }
    };
}

use crate::actions::ActionBounds;
use crate::checkpoint::{Checkpointable, State};
use crate::env_slots::episode_seed;
use crate::episode::{EpisodeEvent, Stream, play_episode, rng_for};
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
    /// The counters' entries (`run.…`); the wall time saved is `wall_secs` (the run's
    /// so far), the one loaded becomes `wall_secs_before`.
    fn state(&mut self, wall_secs: &mut f64, s: &mut State<'_>) -> Result<(), TrainError> {
        s.u64("run.env_steps", &mut self.env_steps)?;
        s.u64("run.episodes", &mut self.episodes)?;
        s.u64("run.gradient_steps", &mut self.gradient_steps)?;
        s.u64("run.rows", &mut self.rows)?;
        s.u64("run.last_checkpoint", &mut self.last_checkpoint)?;
        s.f64("run.wall_secs", wall_secs)?;
        let mut evals = [self.final_eval, self.best_eval];
        s.f64s_exact("run.evals", &mut evals)?;
        [self.final_eval, self.best_eval] = evals;
        s.f64s("run.recent_returns", &mut self.recent)?;
        let mut since_row = [self.train_sum, self.train_count as f64];
        s.f64s_exact("run.train_since_row", &mut since_row)?;
        (self.train_sum, self.train_count) = (since_row[0], since_row[1] as u64);
        Ok(())
    }

    pub(crate) fn save(&self, ckpt: &mut Checkpoint, wall_secs: f64) -> Result<(), TrainError> {
        let mut wall = wall_secs;
        self.clone().state(&mut wall, &mut State::Save(ckpt))
    }

    pub(crate) fn load(ckpt: &Checkpoint) -> Result<Self, TrainError> {
        let mut counters = Self::default();
        let mut wall_secs = 0.0;
        counters.state(&mut wall_secs, &mut State::Load(ckpt))?;
        counters.wall_secs_before = wall_secs;
        Ok(counters)
    }
}

/// The latest checkpoint of the run in `dir` (a warning printed when it fell back to
/// the previous one), or an error saying there is none.
pub fn read_checkpoint(dir: &std::path::Path) -> Result<Checkpoint, TrainError> {
    let path = dir.join(run_dir::CHECKPOINT);
    if !Checkpoint::exists(&path) {
        return Err(TrainError::Config(format!(
            "{} holds no checkpoint ({}): only a run that trained with checkpoints can be \
             loaded (a campaign keeps none of its finished runs')",
            dir.display(),
            run_dir::CHECKPOINT
        )));
    }
    let (ckpt, warning) = Checkpoint::load_latest(&path)?;
    if let Some(warning) = warning {
        eprintln!("warning: {warning}");
    }
    Ok(ckpt)
}

/// This machine as the session starting at update `from_update` runs it: the CPU, the
/// level probrl's kernels run at, the thread pool's size and the build.
pub fn this_host(from_update: u64) -> probrl_run::run_dir::HostRow {
    probrl_run::run_dir::HostRow::here(
        from_update,
        probrl_nn::simd::level().name(),
        rayon::current_num_threads(),
    )
}

/// Opens the run directory: a new one, or (with `resume`) the existing one checked
/// against this run, reopened at its checkpoint, which is returned. Either way the
/// session's machine is recorded ([`this_host`]).
pub fn open_run_dir(
    run: &StepRun,
    columns: &[String],
) -> Result<(RunDir, Option<Checkpoint>), TrainError> {
    let (dir, ckpt, rows) = reopen_run_dir(run, columns)?;
    dir.record_host(&this_host(rows))?;
    Ok((dir, ckpt))
}

/// [`open_run_dir`] before the machine is recorded, with the rows the session starts from.
fn reopen_run_dir(
    run: &StepRun,
    columns: &[String],
) -> Result<(RunDir, Option<Checkpoint>, u64), TrainError> {
    if !run.resume {
        let dir = RunDir::create(&run.out, &run.run_json(), &run.config_toml, columns)?;
        return Ok((dir, None, 0));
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
    if !Checkpoint::exists(&run.out.join(run_dir::CHECKPOINT)) {
        return Ok((RunDir::resume(&run.out, 0)?, None, 0));
    }
    let ckpt = read_checkpoint(&run.out)?;
    let rows = ckpt.u64("run.rows")?;
    Ok((RunDir::resume(&run.out, rows)?, Some(ckpt), rows))
}

/// The part of a training run that does not depend on how it collects and trains:
/// the run directory, the counters, wall time, metrics rows, checkpoints and progress.
/// A protocol opens it ([`RunLoop::open`]), restores its own state from the returned
/// checkpoint, starts the clock ([`RunLoop::start`]), then alternates its collect and
/// train phases with [`RunLoop::evaluation_row`] (or its own rows through
/// [`RunLoop::write_row`]) while [`RunLoop::running`], and ends with
/// [`RunLoop::finish`].
pub(crate) struct RunLoop<'r> {
    run: &'r StepRun,
    dir: RunDir,
    columns: Vec<String>,
    /// The counters (restored from the checkpoint on resume).
    pub(crate) c: Counters,
    start: std::time::Instant,
    reporter: Option<probrl_run::progress::Reporter>,
    last_row: (u64, std::time::Instant),
}

impl<'r> RunLoop<'r> {
    /// Opens `run`'s directory with `columns` (a new one, or the one to resume, whose
    /// counters are restored); returns the checkpoint to restore the rest from.
    pub(crate) fn open(
        run: &'r StepRun,
        columns: Vec<String>,
    ) -> Result<(Self, Option<Checkpoint>), TrainError> {
        let (dir, ckpt) = open_run_dir(run, &columns)?;
        let c = match &ckpt {
            Some(ckpt) => Counters::load(ckpt)?,
            None => Counters {
                final_eval: f64::NAN,
                best_eval: f64::NEG_INFINITY,
                ..Counters::default()
            },
        };
        let now = std::time::Instant::now();
        let last_row = (c.env_steps, now);
        let lp = Self {
            run,
            dir,
            columns,
            c,
            start: now,
            reporter: None,
            last_row,
        };
        Ok((lp, ckpt))
    }

    /// Starts the clock and the progress output, counting `unit` up to `total` from
    /// `at`.
    pub(crate) fn start(&mut self, unit: &'static str, total: u64, at: u64) {
        let run = self.run;
        let title = format!("{} {} seed {}", run.algo, run.env_id, run.seed);
        self.reporter = Some(probrl_run::progress::Reporter::new(
            run.progress,
            title,
            unit,
            total,
            at,
        ));
        self.start = std::time::Instant::now();
        self.last_row = (self.c.env_steps, std::time::Instant::now());
    }

    /// Wall time over all sessions of the run.
    pub(crate) fn wall(&self) -> f64 {
        self.c.wall_secs_before + self.start.elapsed().as_secs_f64()
    }

    /// Whether the run's wall-time limit is reached.
    pub(crate) fn out_of_time(&self) -> bool {
        self.run.max_wall_secs.is_some_and(|t| self.wall() >= t)
    }

    /// Whether training goes on: `finished` is false, the wall-time limit is not
    /// reached and no stop was requested (SIGTERM, SIGINT).
    pub(crate) fn running(&self, finished: bool) -> bool {
        !finished && !self.out_of_time() && probrl_run::stop::requested().is_none()
    }

    /// Writes a checkpoint: what `parts` adds (networks, optimisers, buffers, the
    /// protocol's state), then the counters at this wall time.
    pub(crate) fn save(
        &mut self,
        parts: impl FnOnce(&mut State<'_>) -> Result<(), TrainError>,
    ) -> Result<(), TrainError> {
        self.dir.flush()?;
        let mut ckpt = Checkpoint::default();
        parts(&mut State::Save(&mut ckpt))?;
        self.c.save(&mut ckpt, self.wall())?;
        Ok(ckpt.save_atomic(&self.dir.path().join(run_dir::CHECKPOINT))?)
    }

    /// Writes the next metrics row (the protocol's own columns).
    pub(crate) fn write_row(&mut self, values: &[f64]) -> Result<f64, TrainError> {
        let wall = self.wall();
        self.c.write_row(
            &mut self.dir,
            &self.columns,
            values,
            wall,
            &mut self.last_row,
        )
    }

    /// Writes the row of a periodic evaluation (mean, std) with the algorithm's
    /// `scalars`, checkpoints with `parts` when `checkpoint_every` steps have passed
    /// (or the run reached `total`), and reports progress. Returns whether it
    /// checkpointed.
    pub(crate) fn evaluation_row(
        &mut self,
        (mean, std): (f64, f64),
        scalars: Vec<f64>,
        (checkpoint_every, total): (u64, u64),
        parts: impl FnOnce(&mut State<'_>) -> Result<(), TrainError>,
    ) -> Result<bool, TrainError> {
        let wall = self.wall();
        let sps = self.c.log_evaluation(
            &mut self.dir,
            &self.columns,
            (mean, std),
            scalars,
            wall,
            &mut self.last_row,
        )?;
        let saved = self.c.checkpoint_due(checkpoint_every, total);
        if saved {
            self.save(parts)?;
        }
        let steps = self.c.env_steps;
        self.progress(steps, || {
            format!("eval return {mean:.1} ± {std:.1}, {sps:.0} steps/s")
        });
        Ok(saved)
    }

    /// Where this evaluation's first episode is filmed when [`StepRun::video_every`] is
    /// due — the steps since the last row crossed one of its multiples, or this is the
    /// run's first row: `videos/step-N.gif`.
    pub(crate) fn evaluation_video(&self) -> Option<std::path::PathBuf> {
        let every = self.run.video_every.filter(|&k| k > 0)?;
        let steps = self.c.env_steps;
        if self.c.rows > 0 && steps / every <= self.last_row.0 / every {
            return None;
        }
        Some(
            self.dir
                .path()
                .join("videos")
                .join(format!("step-{steps}.gif")),
        )
    }

    /// Adds this evaluation's video (where [`Self::evaluation_video`] filmed one) to the
    /// TensorBoard events, at the step of the row the evaluation writes.
    pub(crate) fn log_video(&mut self, video: Option<&std::path::Path>) -> Result<(), TrainError> {
        if let Some(path) = video {
            self.dir.log_video(self.c.rows, path)?;
        }
        Ok(())
    }

    /// Reports progress at `position` (of the unit [`RunLoop::start`] counts).
    pub(crate) fn progress(&mut self, position: u64, message: impl FnOnce() -> String) {
        if let Some(reporter) = &mut self.reporter {
            reporter.update(position, message);
        }
    }

    /// Ends the run: closes the progress output; a run that is not `finished` because a
    /// stop was requested is an error saying where it stopped (`at`), to be continued
    /// with `--resume` (its checkpoint is written by then).
    pub(crate) fn finish(
        &mut self,
        finished: bool,
        at: impl FnOnce() -> String,
    ) -> Result<(), TrainError> {
        if let Some(reporter) = self.reporter.take() {
            reporter.finish();
        }
        if !finished && probrl_run::stop::requested().is_some() {
            return Err(TrainError::Stopped { at: at() });
        }
        Ok(())
    }
}

/// Refuses [`StepRun::video_every`] on an environment that cannot render (a `gym:`
/// bridge environment), before the run starts.
pub(crate) fn check_video(run: &StepRun, env: &dyn probrl_envs::Env) -> Result<(), TrainError> {
    if run.video_every.is_some_and(|k| k > 0) && env.render_fps().is_none() {
        return Err(TrainError::Config(format!(
            "--video-every: {} cannot render (the native classic control, Box2D and MuJoCo \
             tasks can)",
            run.env_id
        )));
    }
    Ok(())
}

/// Mean and standard deviation of the undiscounted returns of `episodes` evaluation
/// episodes on `env`, evaluation `index` (reset seeds and noise streams derive from
/// it); `act(obs, rng, env_action)` gives the policy's deterministic action in the
/// environment's units. With a `video`, the first episode's frames go into it.
pub fn evaluate_policy(
    env: &mut dyn probrl_envs::Env,
    bounds: &ActionBounds,
    (seed, index): (u64, u64),
    episodes: u64,
    act: impl FnMut(&[f64], &mut Rng, &mut Vec<f64>) -> Result<(), TrainError>,
    video: Option<std::path::PathBuf>,
) -> Result<(f64, f64), TrainError> {
    let mut gif: Option<probrl_run::video::GifWriter> = None;
    // What only pictures show (LunarLander's exhaust) is made for the filmed episode.
    env.set_rendering(video.is_some());
    let returns = evaluation_returns(env, bounds, (seed, index), episodes, act, |episode, env| {
        let Some(path) = video.as_ref().filter(|_| episode == 0) else {
            return Ok(());
        };
        let frame = env.render()?;
        if gif.is_none() {
            let fps = env.render_fps().unwrap_or(30.0);
            gif = Some(probrl_run::video::GifWriter::create(
                path,
                frame.width,
                frame.height,
                fps,
            )?);
        }
        match &mut gif {
            Some(g) => Ok(g.push(&frame.rgb)?),
            None => Ok(()),
        }
    });
    env.set_rendering(false);
    let returns = returns?;
    if let Some(g) = gif {
        g.finish()?;
    }
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Ok((mean, var.sqrt()))
}

/// The returns of the `episodes` episodes of evaluation `index` of a run with `seed`
/// (what [`evaluate_policy`] averages); `on_step(episode, env)` sees the environment
/// before every step (to record frames).
pub fn evaluation_returns(
    env: &mut dyn probrl_envs::Env,
    bounds: &ActionBounds,
    (seed, index): (u64, u64),
    episodes: u64,
    mut act: impl FnMut(&[f64], &mut Rng, &mut Vec<f64>) -> Result<(), TrainError>,
    mut on_step: impl FnMut(u64, &mut dyn probrl_envs::Env) -> Result<(), TrainError>,
) -> Result<Vec<f64>, TrainError> {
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
                EpisodeEvent::BeforeStep(env) => on_step(e, env),
                _ => Ok(()),
            },
        )?);
    }
    Ok(returns)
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
