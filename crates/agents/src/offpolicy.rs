//! The off-policy loop that SAC, TD3 (and IDAC, CARSM) share — Stable-Baselines3's
//! `OffPolicyAlgorithm.learn` with probrl's seeding and checkpoints:
//!
//! 1. every step, each training copy acts (uniformly random until `learning_starts`
//!    steps, then the agent's stochastic policy), and (s, a, r, s′, terminated, extras)
//!    goes into the replay buffer — a time-limit truncation is stored as not terminal,
//!    so the critic bootstraps through it;
//! 2. every `train_freq` steps after `learning_starts`, `gradient_steps` minibatches of
//!    `batch_size` transitions are drawn uniformly and the agent trains on each;
//! 3. every `eval_every` steps, `eval_episodes` episodes on a separate evaluation copy
//!    with deterministic actions (`act(obs, deterministic = true)`) give one row of
//!    `metrics.csv`; a checkpoint (networks, optimisers, replay buffer, environment
//!    replay state, counters) follows every `checkpoint_every` steps and at the end.
//!
//! Every random number comes from a stream derived from the run seed and a counter
//! (the env step, the gradient step, the evaluation), so results do not depend on the
//! thread count and a resumed run continues exactly as an uninterrupted one.

use std::time::Instant;

use probrl_envs::Space;
use probrl_envs::registry::spec;
use probrl_estimators::Rng;
use probrl_run::Checkpoint;
use probrl_run::progress::{Progress, Reporter};
use probrl_run::run_dir::{self, RunDir};

use crate::env_slots::{EnvSlots, episode_seed};
use crate::episode::{EnvMaker, Stream, registry_maker, rng_for};
use crate::error::TrainError;
use crate::registry::Summary;
use crate::replay::{Minibatch, ReplayBuffer};

/// The loop's settings, part of every off-policy algorithm's config.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopSettings {
    /// Environment steps of the run (all copies together).
    pub total_steps: u64,
    /// Random actions and no training before this many steps.
    pub learning_starts: u64,
    /// Train every this many steps of each copy.
    pub train_freq: u64,
    /// Gradient steps each time it trains.
    pub gradient_steps: u64,
    /// Transitions per minibatch.
    pub batch_size: usize,
    /// Replay buffer capacity.
    pub buffer_size: usize,
    /// Training copies of the environment, stepped together.
    pub n_envs: usize,
    /// Evaluate every this many environment steps.
    pub eval_every: u64,
    /// Episodes per evaluation.
    pub eval_episodes: u64,
    /// Checkpoint at the first evaluation after this many steps since the last one.
    pub checkpoint_every: u64,
}

/// Rejects loop settings that cannot run.
pub fn check_loop(s: &LoopSettings) -> Result<(), TrainError> {
    let bad = |m: &str| Err(TrainError::Config(m.to_string()));
    if s.batch_size == 0 || s.buffer_size == 0 || s.n_envs == 0 {
        return bad("batch_size, buffer_size and n_envs must be at least 1");
    }
    if s.train_freq == 0 || s.eval_every == 0 || s.eval_episodes == 0 || s.checkpoint_every == 0 {
        return bad(
            "train_freq, eval_every, eval_episodes and checkpoint_every must be at least 1",
        );
    }
    if s.total_steps == 0 {
        return bad("total_steps must be at least 1");
    }
    Ok(())
}

/// What an off-policy algorithm supplies to [`train_off_policy`]: its policy and its
/// update; the loop owns the environments, the buffer, evaluation and checkpoints.
pub trait OffPolicyAgent: Send {
    /// Widths of extra per-transition columns to store (IDAC's behaviour noise ξ).
    fn extra_dims(&self) -> Vec<usize> {
        Vec::new()
    }
    /// The action at `obs` in [−1, 1]^dim (the loop rescales it to the Box bounds),
    /// the policy's mode when `deterministic`; fills `extras` (their total width).
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f32],
        extras: &mut [f32],
    ) -> Result<(), TrainError>;
    /// One gradient step on a minibatch, with `rng` for the algorithm's own noise.
    fn train_step(&mut self, batch: &Minibatch, rng: &mut Rng) -> Result<(), TrainError>;
    /// Names of the scalars [`OffPolicyAgent::take_scalars`] returns (`losses/…`).
    fn scalar_names(&self) -> &'static [&'static str];
    /// Means of the scalars over the gradient steps since the last call (NaN before
    /// the first).
    fn take_scalars(&mut self) -> Vec<f64>;
    /// Adds networks and optimiser states to a checkpoint.
    fn save(&self, ckpt: &mut Checkpoint);
    /// Restores them.
    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError>;
}

/// Averages of per-step scalars between two metrics rows.
#[derive(Clone, Debug, Default)]
pub struct ScalarMeans {
    sums: Vec<f64>,
    count: u64,
}

impl ScalarMeans {
    /// Adds one step's values.
    pub fn add(&mut self, values: &[f64]) {
        if self.sums.len() != values.len() {
            self.sums = vec![0.0; values.len()];
        }
        for (s, v) in self.sums.iter_mut().zip(values) {
            *s += v;
        }
        self.count += 1;
    }

    /// Adds the running sums under `name` to a checkpoint (a run stopped between two
    /// rows resumes with them).
    pub fn save(&self, name: &str, ckpt: &mut Checkpoint) {
        ckpt.put_f64s(&format!("{name}.sums"), &self.sums);
        ckpt.put_u64(&format!("{name}.count"), self.count);
    }

    /// Restores what [`ScalarMeans::save`] stored.
    pub fn load(&mut self, name: &str, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.sums = ckpt.f64s(&format!("{name}.sums"))?.to_vec();
        self.count = ckpt.u64(&format!("{name}.count"))?;
        Ok(())
    }

    /// The means since the last call (NaN for none), then starts again.
    pub fn take(&mut self, len: usize) -> Vec<f64> {
        let out = if self.count == 0 {
            vec![f64::NAN; len]
        } else {
            self.sums.iter().map(|s| s / self.count as f64).collect()
        };
        self.sums.clear();
        self.count = 0;
        out
    }
}

/// Maps [−1, 1]^dim onto a bounded Box space.
#[derive(Clone, Debug)]
pub struct ActionScale {
    low: Vec<f64>,
    high: Vec<f64>,
}

impl ActionScale {
    /// The scale of `space`, or an error naming the algorithm if it is not a bounded
    /// Box.
    pub fn of(space: &Space, algo: &str) -> Result<Self, TrainError> {
        match space {
            Space::Box { low, high, .. } if low.iter().chain(high).all(|v| v.is_finite()) => {
                Ok(Self {
                    low: low.clone(),
                    high: high.clone(),
                })
            }
            Space::Box { .. } => Err(TrainError::Unsupported(format!(
                "{algo} needs a bounded Box action space, the environment's is unbounded"
            ))),
            other => Err(TrainError::Unsupported(format!(
                "{algo} needs a continuous (Box) action space, the environment has {other}; \
                 use a discrete-action algorithm (a2c, arsm-mc, …)"
            ))),
        }
    }

    /// Action dimension.
    pub fn dims(&self) -> usize {
        self.low.len()
    }

    /// low + (a + 1)/2 · (high − low), a clipped to [−1, 1].
    pub fn to_env(&self, action: &[f32], out: &mut Vec<f64>) {
        out.clear();
        out.extend(
            action
                .iter()
                .zip(&self.low)
                .zip(&self.high)
                .map(|((&a, &lo), &hi)| {
                    let a = f64::from(a).clamp(-1.0, 1.0);
                    lo + 0.5 * (a + 1.0) * (hi - lo)
                }),
        );
    }
}

/// A step-based run: which algorithm on which environment, where, for how long.
#[derive(Clone, Debug)]
pub struct StepRun {
    /// Algorithm name.
    pub algo: String,
    /// Environment ID.
    pub env_id: String,
    /// The seed of everything random in the run.
    pub seed: u64,
    /// Run directory.
    pub out: std::path::PathBuf,
    /// The resolved config as TOML (kept in the run directory; a resumed run must
    /// match it).
    pub config_toml: String,
    /// Stop after this much wall time (all sessions).
    pub max_wall_secs: Option<f64>,
    /// Environment steps (instead of the config's).
    pub total_steps: Option<u64>,
    /// Continue the run in `out`.
    pub resume: bool,
    /// Output while training.
    pub progress: Progress,
}

impl StepRun {
    /// `run.json` of the run directory.
    pub fn run_json(&self) -> String {
        serde_json::json!({ "algo": self.algo, "env": self.env_id, "seed": self.seed }).to_string()
    }
}

/// Counters of a run, saved in every checkpoint.
#[derive(Clone, Debug, Default)]
struct Counters {
    env_steps: u64,
    episodes: u64,
    gradient_steps: u64,
    rows: u64,
    wall_secs_before: f64,
    last_checkpoint: u64,
    final_eval: f64,
    best_eval: f64,
    /// Last 100 training-episode returns.
    recent: Vec<f64>,
    /// Sum and count of the training returns since the last row.
    train_sum: f64,
    train_count: u64,
}

impl Counters {
    fn save(&self, ckpt: &mut Checkpoint, wall_secs: f64) {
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

    fn load(ckpt: &Checkpoint) -> Result<Self, TrainError> {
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
    if read(run_dir::CONFIG)? != run.config_toml {
        return Err(TrainError::Config(format!(
            "--resume: the config differs from the one saved in {}",
            run.out.join(run_dir::CONFIG).display()
        )));
    }
    let path = run.out.join(run_dir::CHECKPOINT);
    if !path.exists() {
        return Ok((RunDir::resume(&run.out, 0)?, None));
    }
    let ckpt = Checkpoint::load(&path)?;
    let rows = ckpt.u64("run.rows")?;
    Ok((RunDir::resume(&run.out, rows)?, Some(ckpt)))
}

/// Mean and standard deviation of `episodes` evaluation episodes with deterministic
/// actions, evaluation `index` (its reset seeds and noise streams derive from it).
fn evaluate(
    agent: &mut dyn OffPolicyAgent,
    env: &mut dyn probrl_envs::Env,
    scale: &ActionScale,
    extra_width: usize,
    seed: u64,
    index: u64,
    episodes: u64,
) -> Result<(f64, f64), TrainError> {
    let mut returns = Vec::with_capacity(episodes as usize);
    let (mut action, mut extras, mut env_action) = (
        vec![0.0f32; scale.dims()],
        vec![0.0f32; extra_width],
        Vec::new(),
    );
    for e in 0..episodes {
        let mut rng = rng_for(seed, Stream::Eval, index, e, 0);
        let (obs, _) = env.reset(Some(episode_seed(seed, Stream::Eval, index, e)))?;
        let mut obs = obs.to_vec();
        let mut total = 0.0;
        loop {
            agent.act(&obs, true, &mut rng, &mut action, &mut extras)?;
            scale.to_env(&action, &mut env_action);
            let t = env.step(probrl_envs::Action::Continuous(&env_action))?;
            total += t.reward;
            if t.terminated || t.truncated {
                break;
            }
            obs.clear();
            obs.extend_from_slice(t.obs);
        }
        returns.push(total);
    }
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    Ok((mean, var.sqrt()))
}

/// The columns of `metrics.csv`: the loop's, then the agent's scalars.
fn columns(agent: &dyn OffPolicyAgent) -> Vec<String> {
    let mut columns: Vec<String> = [
        "env_steps",
        "episodes",
        "gradient_steps",
        "charts/eval_return",
        "charts/eval_return_std",
        "charts/train_return",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    columns.extend(agent.scalar_names().iter().map(|s| s.to_string()));
    columns
}

/// Trains `agent` with `settings` on the registered environment `run.env_id`.
pub fn train_off_policy(
    run: &StepRun,
    settings: &LoopSettings,
    mut agent: Box<dyn OffPolicyAgent>,
) -> Result<Summary, TrainError> {
    let maker: EnvMaker = registry_maker(&run.env_id)?;
    let threshold = spec(&run.env_id)?.reward_threshold;
    let mut slots = EnvSlots::new(&maker, settings.n_envs, run.seed)?;
    let scale = ActionScale::of(slots.action_space(), &run.algo)?;
    let mut eval_env = maker()?;
    let extra_dims = agent.extra_dims();
    let extra_width: usize = extra_dims.iter().sum();
    let mut buffer = ReplayBuffer::new(
        settings.buffer_size,
        slots.obs_dim(),
        scale.dims(),
        &extra_dims,
    );
    let columns = columns(agent.as_ref());
    let (mut dir, ckpt) = open_run_dir(run, &columns)?;
    let mut c = Counters {
        final_eval: f64::NAN,
        best_eval: f64::NEG_INFINITY,
        ..Counters::default()
    };
    if let Some(ckpt) = &ckpt {
        agent.load(ckpt)?;
        buffer.load("replay", ckpt)?;
        slots.load(ckpt)?;
        c = Counters::load(ckpt)?;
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
    let n = settings.n_envs as u64;
    let (mut action, mut extras, mut env_action) = (
        vec![0.0f32; scale.dims()],
        vec![0.0f32; extra_width],
        Vec::new(),
    );
    let mut batch = Minibatch::default();
    let mut last_row = (c.env_steps, Instant::now());
    let save = |dir: &mut RunDir,
                agent: &dyn OffPolicyAgent,
                buffer: &ReplayBuffer,
                slots: &EnvSlots,
                c: &Counters,
                wall: f64|
     -> Result<(), TrainError> {
        dir.flush()?;
        let mut ckpt = Checkpoint::default();
        agent.save(&mut ckpt);
        buffer.save("replay", &mut ckpt);
        slots.save(&mut ckpt);
        c.save(&mut ckpt, wall);
        Ok(ckpt.save_atomic(&dir.path().join(run_dir::CHECKPOINT))?)
    };
    while c.env_steps < total && !run.max_wall_secs.is_some_and(|t| wall(&c) >= t) {
        // 1. Act and store.
        for i in 0..slots.len() {
            let mut rng = rng_for(run.seed, Stream::Train, c.env_steps, i as u64, 0);
            if c.env_steps < settings.learning_starts {
                for a in action.iter_mut() {
                    *a = (2.0 * rng.uniform() - 1.0) as f32;
                }
                extras.fill(0.0);
            } else {
                agent.act(slots.obs(i), false, &mut rng, &mut action, &mut extras)?;
            }
            scale.to_env(&action, &mut env_action);
            let obs = slots.obs(i).to_vec();
            let step = slots.step(i, &env_action)?;
            let mut offsets = Vec::with_capacity(extra_dims.len());
            let mut at = 0;
            for &d in &extra_dims {
                offsets.push(&extras[at..at + d]);
                at += d;
            }
            buffer.push(
                &obs,
                &action,
                step.reward,
                &step.next_obs,
                step.terminated,
                &offsets,
            );
            if let Some((ret, _)) = step.finished {
                c.episodes += 1;
                c.train_sum += ret;
                c.train_count += 1;
                c.recent.push(ret);
                if c.recent.len() > 100 {
                    c.recent.remove(0);
                }
            }
        }
        c.env_steps += n;
        // 2. Train.
        if c.env_steps > settings.learning_starts
            && (c.env_steps / n).is_multiple_of(settings.train_freq)
        {
            for _ in 0..settings.gradient_steps {
                let mut rng = rng_for(run.seed, Stream::Update, c.gradient_steps, 0, 0);
                buffer.sample_into(settings.batch_size, &mut rng, &mut batch);
                agent.train_step(&batch, &mut rng)?;
                c.gradient_steps += 1;
            }
        }
        // 3. Evaluate, log, checkpoint.
        let due = c.env_steps % settings.eval_every < n || c.env_steps >= total;
        if due {
            let (mean, std) = evaluate(
                agent.as_mut(),
                eval_env.as_mut(),
                &scale,
                extra_width,
                run.seed,
                c.rows,
                settings.eval_episodes,
            )?;
            c.rows += 1;
            c.final_eval = mean;
            c.best_eval = c.best_eval.max(mean);
            let mut values = vec![
                c.env_steps as f64,
                c.episodes as f64,
                c.gradient_steps as f64,
                mean,
                std,
                if c.train_count > 0 {
                    c.train_sum / c.train_count as f64
                } else {
                    f64::NAN
                },
            ];
            (c.train_sum, c.train_count) = (0.0, 0);
            values.extend(agent.take_scalars());
            let now = Instant::now();
            let sps = (c.env_steps - last_row.0) as f64
                / now.duration_since(last_row.1).as_secs_f64().max(1e-9);
            last_row = (c.env_steps, now);
            dir.log(c.rows, &values, &columns, wall(&c), sps)?;
            if c.env_steps - c.last_checkpoint >= settings.checkpoint_every || c.env_steps >= total
            {
                c.last_checkpoint = c.env_steps;
                save(&mut dir, agent.as_ref(), &buffer, &slots, &c, wall(&c))?;
            }
            reporter.update(c.env_steps, || {
                format!("eval return {mean:.1} ± {std:.1}, {sps:.0} steps/s")
            });
        }
    }
    if c.last_checkpoint != c.env_steps {
        // Stopped by the wall-time limit: keep everything up to this step.
        c.last_checkpoint = c.env_steps;
        save(&mut dir, agent.as_ref(), &buffer, &slots, &c, wall(&c))?;
    }
    reporter.finish();
    let wall_secs = wall(&c);
    let recent_mean = if c.recent.is_empty() {
        f64::NAN
    } else {
        c.recent.iter().sum::<f64>() / c.recent.len() as f64
    };
    Ok(Summary {
        algo: run.algo.clone(),
        env: run.env_id.clone(),
        seed: run.seed,
        episodes: c.episodes,
        updates: c.gradient_steps,
        env_steps: c.env_steps,
        wall_secs,
        solved: threshold.is_some_and(|t| c.final_eval >= t),
        solved_wall_secs: None,
        solved_updates: None,
        final_mean_return_100: recent_mean,
        out: run.out.display().to_string(),
        final_eval_return: c.final_eval,
        best_eval_return: c.best_eval,
        steps_per_second: c.env_steps as f64 / wall_secs.max(1e-9),
    })
}
