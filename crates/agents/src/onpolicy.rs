//! The on-policy loop — Stable-Baselines3's `OnPolicyAlgorithm.learn` — that PPO and
//! the Ch. 2 agents (ARSM-MC, ARS-MC, A2C, REINFORCE, RELAX) share:
//!
//! 1. collect a [`Rollout`] with the current stochastic policy, by one of two
//!    [`Collection`]s: `n_steps` steps from each of `n_envs` persistent environment
//!    copies (SB3), or whole episodes, each reset with a seed derived from its index,
//!    until they hold `min_steps` steps (the dissertation's Ch. 2 protocol);
//! 2. the agent trains on it ([`OnPolicyAgent::train`]) — its own advantages (GAE,
//!    returns-to-go, pseudo-action rollouts), epochs or a single step;
//! 3. evaluate by one of two [`Evaluation`]s — deterministic episodes on a separate
//!    copy every `every` steps, or (Ch. 2) one episode with sampled actions after every
//!    update with the mean of the last 100 and Gymnasium's solved criterion — and
//!    write a row of `metrics.csv`;
//! 4. checkpoint (networks, optimisers, normalisation statistics, environment replay
//!    state, counters, trackers) so that a resumed run equals an uninterrupted one.
//!
//! Observation and reward normalisation (`VecNormalize`) are options of the loop.

use crate::checkpoint::{Checkpointable, State, join};
use probrl_envs::registry::spec;
use probrl_envs::{Env, Snapshot};
use probrl_estimators::Rng;
use probrl_nn::parallel::on_pool;

use crate::actions::ActionBounds;
use crate::env_slots::EnvSlots;
use crate::episode::{
    EnvMaker, EpisodeEvent, Stream, env_seed, play_episode, registry_maker, rng_for,
};
use crate::error::TrainError;
use crate::metrics::Trackers;
use crate::normalize::Normalizer;
use crate::run_types::StepRun;
use crate::run_types::{Acting, Summary};
use crate::step_run::{Counters, RunLoop, Trainable, columns, evaluate_policy};

/// How the loop collects a rollout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Collection {
    /// `n_steps` steps of each of `n_envs` persistent copies, time-major; a copy whose
    /// episode ends is reset at once (copy i's episode j from a seed of (run, i, j)).
    Steps {
        /// Environment copies stepped together.
        n_envs: usize,
        /// Steps of each copy per rollout.
        n_steps: usize,
    },
    /// Whole episodes on one copy until they hold at least `min_steps` steps (at least
    /// one episode); episode k is reset with `env_seed(run, Train, k)` and draws its
    /// actions from `rng_for(run, Train, k)` — the Ch. 2 protocol.
    Episodes {
        /// Minimum steps per rollout (0: one episode).
        min_steps: usize,
    },
}

/// How and when the loop evaluates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Evaluation {
    /// `episodes` deterministic episodes on a separate copy at the first rollout
    /// boundary after every `every` environment steps; one metrics row each.
    Periodic {
        /// Environment steps between evaluations.
        every: u64,
        /// Episodes per evaluation.
        episodes: u64,
    },
    /// After every update, one episode of the updated policy with sampled actions on a
    /// fresh reset (the dissertation's Fig 2.3 protocol); one metrics row per update
    /// with the mean of the last 100 such returns, the policy's entropy and the
    /// policy-gradient variance; solved when that mean reaches Gymnasium's threshold.
    EveryUpdate,
}

/// The loop's settings, part of every on-policy algorithm's config.
#[derive(Clone, Debug, PartialEq)]
pub struct OnPolicySettings {
    /// Environment steps of the run (all copies together, pseudo-action rollouts
    /// included).
    pub total_steps: u64,
    /// Training episodes of the run (`u64::MAX`: no limit).
    pub max_episodes: u64,
    /// How rollouts are collected.
    pub collection: Collection,
    /// Discount γ of the reward normalisation's running return.
    pub gamma: f64,
    /// Normalise observations by running statistics.
    pub normalize_obs: bool,
    /// Normalise rewards by the running standard deviation of the discounted return.
    pub normalize_reward: bool,
    /// How the loop evaluates.
    pub evaluation: Evaluation,
    /// Checkpoint every this many environment steps (at an evaluation), or — under
    /// [`Evaluation::EveryUpdate`] — every this many updates; and at the end.
    pub checkpoint_every: u64,
    /// Stop once solved (under [`Evaluation::EveryUpdate`]).
    pub stop_when_solved: bool,
}

/// One rollout, time-major (`step · n_envs + copy`), as the agent saw it.
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// Transitions.
    pub len: usize,
    /// Environment copies interleaved (1 for [`Collection::Episodes`]).
    pub n_envs: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension (1 for a discrete action, its index).
    pub act_dim: usize,
    /// Values per step in `records`.
    pub record_width: usize,
    /// (Normalised) observations, `len × obs_dim`.
    pub obs: Vec<f64>,
    /// The actions drawn (before clipping to the bounds), `len × act_dim`.
    pub actions: Vec<f64>,
    /// What [`OnPolicyAgent::act`] recorded per step, `len × record_width`.
    pub records: Vec<f64>,
    /// (Normalised) rewards.
    pub rewards: Vec<f64>,
    /// The episode reached a terminal state at this step.
    pub terminated: Vec<bool>,
    /// The episode hit its time limit at this step.
    pub truncated: Vec<bool>,
    /// For every step at which an episode ended: (step, s_T as the agent sees it).
    pub final_obs: Vec<(usize, Vec<f64>)>,
    /// Each copy's observation after the rollout, `n_envs × obs_dim`.
    pub last_obs: Vec<f64>,
    /// The environment's snapshot before each step (when the agent asks for them).
    pub snapshots: Vec<Snapshot>,
    /// Undiscounted returns of the episodes that ended in the rollout.
    pub episode_returns: Vec<f64>,
}

/// A stretch of one copy's steps in a single-copy rollout: an episode, or the
/// unfinished one at its end.
#[derive(Clone, Copy, Debug)]
pub struct Segment<'a> {
    /// First step.
    pub start: usize,
    /// Steps.
    pub len: usize,
    /// It ended in a terminal state (no bootstrap).
    pub terminated: bool,
    /// The observation after its last step.
    pub final_obs: &'a [f64],
}

impl Rollout {
    /// Whether an episode ended at step `k`.
    pub fn done(&self, k: usize) -> bool {
        self.terminated[k] || self.truncated[k]
    }

    /// The episodes of a single-copy rollout, in order (the last one unfinished when
    /// the rollout stopped inside it).
    pub fn segments(&self) -> Vec<Segment<'_>> {
        assert_eq!(self.n_envs, 1, "segments of a single-copy rollout");
        let mut out = Vec::new();
        let mut start = 0;
        for (k, obs) in &self.final_obs {
            out.push(Segment {
                start,
                len: k + 1 - start,
                terminated: self.terminated[*k],
                final_obs: obs,
            });
            start = k + 1;
        }
        if start < self.len {
            out.push(Segment {
                start,
                len: self.len - start,
                terminated: false,
                final_obs: &self.last_obs,
            });
        }
        out
    }

    /// Discounted returns-to-go G_t = Σ_{t' ≥ t} γ^{t'−t} r_{t'} within each episode of
    /// a single-copy rollout (an unfinished episode's end counts as 0).
    pub fn returns_to_go(&self, gamma: f64) -> Vec<f64> {
        self.discounted_returns(gamma, &vec![0.0; self.segments().len()])
    }

    /// Discounted returns within each episode of a single-copy rollout, each segment
    /// that did not terminate bootstrapped from its value in `bootstrap` (one per
    /// [`Rollout::segments`]).
    pub fn discounted_returns(&self, gamma: f64, bootstrap: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.len];
        for (s, &v) in self.segments().iter().zip(bootstrap) {
            let mut g = if s.terminated { 0.0 } else { v };
            for t in (s.start..s.start + s.len).rev() {
                g = self.rewards[t] + gamma * g;
                out[t] = g;
            }
        }
        out
    }
}

/// What an agent may need beyond the rollout for one update.
pub struct UpdateContext<'a> {
    /// Makes copies of the environment (ARSM-MC's pseudo-action rollouts).
    pub envs: &'a EnvMaker,
    /// The run's seed.
    pub seed: u64,
    /// Index of this update (0-based).
    pub update: u64,
    /// Training episodes begun before this rollout (the index of its first episode
    /// under [`Collection::Episodes`]).
    pub first_episode: u64,
}

/// What one update reports to the loop.
#[derive(Clone, Debug, Default)]
pub struct UpdateReport {
    /// Environment steps the update itself took (pseudo-action rollouts).
    pub extra_env_steps: u64,
    /// The policy-gradient estimate it applied (∂loss/∂θ), for the variance tracker.
    pub policy_gradient: Vec<f32>,
    /// Mean policy entropy over the rollout's states.
    pub entropy: f64,
}

/// What an on-policy algorithm supplies to [`train_on_policy`].
pub trait OnPolicyAgent: Trainable {
    /// Values per step that [`OnPolicyAgent::act`] records (logits, noise, log π, V…).
    fn record_width(&self) -> usize;
    /// Whether training needs the environment's snapshot before every step.
    fn needs_snapshots(&self) -> bool {
        false
    }
    /// Draws an action at `obs` (the mode when `deterministic`) into `action` — in the
    /// environment's units before clipping, a discrete action as its index — and fills
    /// `record`.
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f64],
        record: &mut [f64],
    ) -> Result<(), TrainError>;
    /// Trains on one rollout.
    fn train(
        &mut self,
        rollout: &Rollout,
        ctx: &UpdateContext<'_>,
    ) -> Result<UpdateReport, TrainError>;
}

/// Where rollouts come from: persistent copies, or one copy for whole episodes.
enum Source {
    Slots(EnvSlots),
    Episodes(Box<dyn Env>),
}

/// What an on-policy checkpoint holds beyond the counters (saved and loaded by the
/// same walk).
fn parts<'a>(
    agent: &'a mut dyn OnPolicyAgent,
    source: &'a mut Source,
    norm: &'a mut Normalizer,
    (trackers, solved_at): (&'a mut Trackers, &'a mut Option<(u64, f64)>),
) -> impl FnOnce(&mut State<'_>) -> Result<(), TrainError> + 'a {
    move |s| {
        s.part("", agent)?;
        if let Source::Slots(slots) = source {
            s.part("envs", slots)?;
        }
        s.part("normalize", norm)?;
        s.part("trackers", trackers)?;
        s.part("run", &mut SolvedAt(solved_at))
    }
}

/// When the run met its solved criterion (updates, wall seconds): `key.solved_updates`
/// and `key.solved_wall_secs`, written only once it has.
struct SolvedAt<'a>(&'a mut Option<(u64, f64)>);

impl Checkpointable for SolvedAt<'_> {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        let (updates_key, wall_key) = (join(key, "solved_updates"), join(key, "solved_wall_secs"));
        let solved = match s {
            State::Save(_) => self.0.is_some(),
            State::Load(c) => c.u64(&updates_key).is_ok(),
        };
        if solved {
            let (mut updates, mut wall) = self.0.unwrap_or_default();
            s.u64(&updates_key, &mut updates)?;
            s.f64(&wall_key, &mut wall)?;
            *self.0 = Some((updates, wall));
        }
        Ok(())
    }
}

/// Loads the checkpoint of the run in `dir` on `env_id` into `agent` (built as the run
/// built it) and its observation statistics, for acting as the loop's evaluation does.
pub fn load_agent(
    dir: &std::path::Path,
    env_id: &str,
    settings: &OnPolicySettings,
    mut agent: Box<dyn OnPolicyAgent>,
) -> Result<Box<dyn Acting>, TrainError> {
    let env = registry_maker(env_id)?()?;
    let bounds = ActionBounds::of(env.action_space())?;
    let n = match settings.collection {
        Collection::Steps { n_envs, .. } => n_envs,
        Collection::Episodes { .. } => 1,
    };
    let mut norm = Normalizer::new(
        settings.normalize_obs,
        settings.normalize_reward,
        env.observation_space().flat_dim(),
        n,
        settings.gamma,
    );
    let ckpt = crate::step_run::read_checkpoint(dir)?;
    let mut load = State::Load(&ckpt);
    load.part("", agent.as_mut())?;
    load.part("normalize", &mut norm)?;
    Ok(Box::new(OnPolicyActing {
        rows: ckpt.u64("run.rows")?,
        action: vec![0.0; bounds.dim()],
        record: vec![0.0; agent.record_width()],
        agent,
        norm,
        bounds,
    }))
}

/// An on-policy agent acting as the loop's evaluation does: on the normalised
/// observation, its action clipped to the bounds.
struct OnPolicyActing {
    agent: Box<dyn OnPolicyAgent>,
    norm: Normalizer,
    bounds: ActionBounds,
    action: Vec<f64>,
    record: Vec<f64>,
    rows: u64,
}

impl Acting for OnPolicyActing {
    fn checkpoint_rows(&self) -> u64 {
        self.rows
    }

    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut Vec<f64>,
    ) -> Result<(), TrainError> {
        let obs = self.norm.obs(obs);
        self.agent
            .act(&obs, deterministic, rng, &mut self.action, &mut self.record)?;
        self.bounds.to_env(&self.action, action);
        Ok(())
    }
}

/// Trains `agent` with `settings` on the registered environment `run.env_id`.
pub fn train_on_policy(
    run: &StepRun,
    settings: &OnPolicySettings,
    agent: Box<dyn OnPolicyAgent>,
) -> Result<Summary, TrainError> {
    let maker = registry_maker(&run.env_id)?;
    let threshold = spec(&run.env_id)?.reward_threshold;
    train_on_policy_with(run, settings, agent, &maker, threshold)
}

/// [`train_on_policy`] on the environments `maker` makes, solved at `threshold`.
pub fn train_on_policy_with(
    run: &StepRun,
    settings: &OnPolicySettings,
    mut agent: Box<dyn OnPolicyAgent>,
    maker: &EnvMaker,
    threshold: Option<f64>,
) -> Result<Summary, TrainError> {
    let mut source = match settings.collection {
        Collection::Steps { n_envs, .. } => Source::Slots(EnvSlots::new(maker, n_envs, run.seed)?),
        Collection::Episodes { .. } => Source::Episodes(maker()?),
    };
    let n = match settings.collection {
        Collection::Steps { n_envs, .. } => n_envs,
        Collection::Episodes { .. } => 1,
    };
    let mut eval_env = maker()?;
    let bounds = ActionBounds::of(eval_env.action_space())?;
    let d = eval_env.observation_space().flat_dim();
    let a = bounds.dim();
    let mut norm = Normalizer::new(
        settings.normalize_obs,
        settings.normalize_reward,
        d,
        n,
        settings.gamma,
    );
    let per_update = settings.evaluation == Evaluation::EveryUpdate;
    crate::step_run::check_video(run, eval_env.as_ref())?;
    if per_update && run.video_every.is_some_and(|k| k > 0) {
        return Err(TrainError::Config(
            "--video-every films the periodic evaluation; this run evaluates after every \
             update with sampled actions (set eval_every to evaluate periodically)"
                .into(),
        ));
    }
    let columns = if per_update {
        update_columns(agent.scalar_names())
    } else {
        columns("updates", agent.scalar_names())
    };
    let (mut lp, ckpt) = RunLoop::open(run, columns)?;
    let mut trackers = Trackers::default();
    let mut solved_at: Option<(u64, f64)> = None;
    match &ckpt {
        Some(ckpt) => {
            let state = (&mut trackers, &mut solved_at);
            parts(agent.as_mut(), &mut source, &mut norm, state)(&mut State::Load(ckpt))?;
        }
        None => {
            if let Source::Slots(slots) = &source {
                observe_all(slots, &mut norm);
            }
        }
    }
    let total = run.total_steps.unwrap_or(settings.total_steps);
    let max_episodes = run.episodes.unwrap_or(settings.max_episodes);
    if max_episodes < u64::MAX {
        lp.start("episodes", max_episodes, lp.c.episodes);
    } else {
        lp.start("steps", total, lp.c.env_steps);
    }
    let mut saved_at = None;
    // The evaluations' action buffers.
    let (mut action, mut record) = (vec![0.0; a], vec![0.0; agent.record_width()]);
    let finished = |c: &Counters, solved: bool| {
        c.env_steps >= total || c.episodes >= max_episodes || (settings.stop_when_solved && solved)
    };
    while lp.running(finished(&lp.c, solved_at.is_some())) {
        // 1. One rollout.
        let first_episode = lp.c.episodes;
        let mut rollout = Rollout {
            n_envs: n,
            obs_dim: d,
            act_dim: a,
            record_width: agent.record_width(),
            ..Rollout::default()
        };
        match (&mut source, settings.collection) {
            (Source::Slots(slots), Collection::Steps { n_steps, .. }) => collect_steps(
                slots,
                &bounds,
                agent.as_mut(),
                &mut norm,
                run.seed,
                n_steps,
                &mut lp.c,
                &mut rollout,
            )?,
            (Source::Episodes(env), Collection::Episodes { min_steps }) => collect_episodes(
                env.as_mut(),
                &bounds,
                agent.as_mut(),
                &mut norm,
                run.seed,
                min_steps,
                &mut lp.c,
                &mut rollout,
            )?,
            _ => unreachable!("the source follows the collection"),
        }
        // 2. Train.
        let ctx = UpdateContext {
            envs: maker,
            seed: run.seed,
            update: lp.c.gradient_steps,
            first_episode,
        };
        let report = on_pool(|| agent.train(&rollout, &ctx))?;
        lp.c.gradient_steps += 1;
        lp.c.env_steps += report.extra_env_steps;
        // 3. Evaluate and log; 4. checkpoint.
        if per_update {
            let update = lp.c.gradient_steps - 1;
            let mut rng = rng_for(run.seed, Stream::Eval, update, 0, 0);
            let eval_return = play_episode(
                eval_env.as_mut(),
                &bounds,
                env_seed(run.seed, Stream::Eval, update),
                &mut rng,
                |event| {
                    if let EpisodeEvent::Act {
                        obs,
                        rng,
                        env_action,
                    } = event
                    {
                        agent.act(&norm.obs(obs), false, rng, &mut action, &mut record)?;
                        bounds.to_env(&action, env_action);
                    }
                    Ok(())
                },
            )?;
            trackers.eval_returns.push(eval_return);
            lp.c.record_evaluation(eval_return);
            let mean_100 = trackers.eval_returns.mean();
            let (variance, log_variance) = trackers.variance.update(&report.policy_gradient);
            if solved_at.is_none()
                && threshold.is_some_and(|t| trackers.eval_returns.is_full() && mean_100 >= t)
            {
                solved_at = Some((lp.c.gradient_steps, lp.wall()));
            }
            let mut values = vec![
                lp.c.gradient_steps as f64,
                lp.c.episodes as f64,
                lp.c.env_steps as f64,
                lp.c.take_train_return(),
                eval_return,
                mean_100,
                report.entropy,
                variance,
                log_variance,
            ];
            values.extend(agent.take_scalars());
            lp.write_row(&values)?;
            if lp
                .c
                .gradient_steps
                .is_multiple_of(settings.checkpoint_every)
            {
                lp.c.last_checkpoint = lp.c.env_steps;
                let state = (&mut trackers, &mut solved_at);
                lp.save(parts(agent.as_mut(), &mut source, &mut norm, state))?;
                saved_at = Some(lp.c.gradient_steps);
            }
            let (episodes, steps, wall) = (lp.c.episodes, lp.c.env_steps, lp.wall());
            lp.progress(episodes, || {
                format!("mean return (100) {mean_100:.1}, steps {steps}, {wall:.0} s")
            });
        } else if let Evaluation::Periodic { every, episodes } = settings.evaluation {
            let since = lp.c.env_steps % every;
            if since < rollout.len as u64 + report.extra_env_steps || lp.c.env_steps >= total {
                let video = lp.evaluation_video();
                let evaluation = evaluate_policy(
                    eval_env.as_mut(),
                    &bounds,
                    (run.seed, lp.c.rows),
                    episodes,
                    |obs, rng, env_action| {
                        agent.act(&norm.obs(obs), true, rng, &mut action, &mut record)?;
                        bounds.to_env(&action, env_action);
                        Ok(())
                    },
                    video.clone(),
                )?;
                lp.log_video(video.as_deref())?;
                let scalars = agent.take_scalars();
                let state = (&mut trackers, &mut solved_at);
                let every = (settings.checkpoint_every, total);
                let checkpoint = parts(agent.as_mut(), &mut source, &mut norm, state);
                if lp.evaluation_row(evaluation, scalars, every, checkpoint)? {
                    saved_at = Some(lp.c.gradient_steps);
                }
            }
        }
    }
    if saved_at != Some(lp.c.gradient_steps) {
        lp.c.last_checkpoint = lp.c.env_steps;
        let state = (&mut trackers, &mut solved_at);
        lp.save(parts(agent.as_mut(), &mut source, &mut norm, state))?;
    }
    let (steps, updates) = (lp.c.env_steps, lp.c.gradient_steps);
    lp.finish(finished(&lp.c, solved_at.is_some()), || {
        format!("step {steps} (update {updates})")
    })?;
    let mut summary = lp.c.summary(run, threshold, lp.wall());
    if per_update {
        summary.solved = solved_at.is_some();
        summary.solved_updates = solved_at.map(|s| s.0);
        summary.solved_wall_secs = solved_at.map(|s| s.1);
        summary.final_mean_return_100 = trackers.eval_returns.mean();
    }
    Ok(summary)
}

/// The columns of a per-update (Ch. 2) `metrics.csv`.
fn update_columns(scalars: &[&str]) -> Vec<String> {
    [
        "update",
        "episodes",
        "env_steps",
        "charts/train_return",
        "charts/eval_return",
        "charts/eval_return_mean_100",
        "charts/entropy",
        "charts/grad_variance",
        "charts/grad_log_variance",
    ]
    .iter()
    .chain(scalars)
    .map(|s| s.to_string())
    .collect()
}

fn observe_all(slots: &EnvSlots, norm: &mut Normalizer) {
    let rows: Vec<f64> = (0..slots.len())
        .flat_map(|i| slots.obs(i).to_vec())
        .collect();
    norm.observe(&rows);
}

/// Appends one step to the rollout.
fn push_step(
    rollout: &mut Rollout,
    obs: &[f64],
    action: &[f64],
    record: &[f64],
    (reward, terminated, truncated): (f64, bool, bool),
) {
    rollout.obs.extend_from_slice(obs);
    rollout.actions.extend_from_slice(action);
    rollout.records.extend_from_slice(record);
    rollout.rewards.push(reward);
    rollout.terminated.push(terminated);
    rollout.truncated.push(truncated);
    rollout.len += 1;
}

/// [`Collection::Steps`]: `n_steps` steps of every copy; step k of copy i draws from
/// `rng_for(run, Train, env steps before it, i)`.
#[allow(clippy::too_many_arguments)]
fn collect_steps(
    slots: &mut EnvSlots,
    bounds: &ActionBounds,
    agent: &mut dyn OnPolicyAgent,
    norm: &mut Normalizer,
    seed: u64,
    n_steps: usize,
    c: &mut Counters,
    rollout: &mut Rollout,
) -> Result<(), TrainError> {
    let n = slots.len();
    let (mut action, mut record) = (vec![0.0; bounds.dim()], vec![0.0; agent.record_width()]);
    let mut env_action = Vec::new();
    for _ in 0..n_steps {
        for i in 0..n {
            let obs = norm.obs(slots.obs(i));
            let mut rng = rng_for(seed, Stream::Train, c.env_steps, i as u64, 0);
            agent.act(&obs, false, &mut rng, &mut action, &mut record)?;
            bounds.to_env(&action, &mut env_action);
            let step = slots.step(i, &env_action)?;
            let done = step.terminated || step.truncated;
            let reward = norm.reward(i, step.reward, done);
            if done {
                rollout
                    .final_obs
                    .push((rollout.len, norm.obs(&step.next_obs)));
            }
            let flags = (reward, step.terminated, step.truncated);
            push_step(rollout, &obs, &action, &record, flags);
            if let Some((ret, _)) = step.finished {
                c.episode_done(ret);
                rollout.episode_returns.push(ret);
            }
        }
        observe_all(slots, norm);
        c.env_steps += n as u64;
    }
    rollout.last_obs = (0..n).flat_map(|i| norm.obs(slots.obs(i))).collect();
    Ok(())
}

/// [`Collection::Episodes`]: whole episodes until `min_steps` (at least one).
#[allow(clippy::too_many_arguments)]
fn collect_episodes(
    env: &mut dyn Env,
    bounds: &ActionBounds,
    agent: &mut dyn OnPolicyAgent,
    norm: &mut Normalizer,
    seed: u64,
    min_steps: usize,
    c: &mut Counters,
    rollout: &mut Rollout,
) -> Result<(), TrainError> {
    let snapshots = agent.needs_snapshots();
    let (mut action, mut record) = (vec![0.0; bounds.dim()], vec![0.0; agent.record_width()]);
    let mut obs = Vec::new();
    while rollout.episode_returns.is_empty() || rollout.len < min_steps {
        let (index, before) = (c.episodes, rollout.len);
        let mut rng = rng_for(seed, Stream::Train, index, 0, 0);
        let ret = play_episode(
            env,
            bounds,
            env_seed(seed, Stream::Train, index),
            &mut rng,
            |event| {
                match event {
                    EpisodeEvent::Act {
                        obs: raw,
                        rng,
                        env_action,
                    } => {
                        norm.observe(raw);
                        obs = norm.obs(raw);
                        agent.act(&obs, false, rng, &mut action, &mut record)?;
                        bounds.to_env(&action, env_action);
                    }
                    EpisodeEvent::BeforeStep(env) => {
                        if snapshots {
                            rollout.snapshots.push(env.snapshot());
                        }
                    }
                    EpisodeEvent::Stepped {
                        reward,
                        terminated,
                        truncated,
                        next_obs,
                    } => {
                        let done = terminated || truncated;
                        let reward = norm.reward(0, reward, done);
                        if done {
                            rollout.final_obs.push((rollout.len, norm.obs(next_obs)));
                        }
                        let flags = (reward, terminated, truncated);
                        push_step(rollout, &obs, &action, &record, flags);
                    }
                }
                Ok(())
            },
        )?;
        c.env_steps += (rollout.len - before) as u64;
        c.episode_done(ret);
        rollout.episode_returns.push(ret);
    }
    rollout.last_obs = rollout
        .final_obs
        .last()
        .map(|f| f.1.clone())
        .unwrap_or_default();
    Ok(())
}

/// Whole episodes `first_episode, …` of `env` under `agent` until they hold at least
/// `min_steps` steps, seeded exactly as [`Collection::Episodes`] seeds them (no
/// normalisation) — to drive an agent outside the loop (tests, custom loops).
pub fn episode_rollout(
    env: &mut dyn Env,
    agent: &mut dyn OnPolicyAgent,
    seed: u64,
    first_episode: u64,
    min_steps: usize,
) -> Result<Rollout, TrainError> {
    let bounds = ActionBounds::of(env.action_space())?;
    let mut rollout = Rollout {
        n_envs: 1,
        obs_dim: env.observation_space().flat_dim(),
        act_dim: bounds.dim(),
        record_width: agent.record_width(),
        ..Rollout::default()
    };
    let mut norm = Normalizer::new(false, false, rollout.obs_dim, 1, 1.0);
    let mut c = Counters {
        episodes: first_episode,
        ..Counters::default()
    };
    collect_episodes(
        env,
        &bounds,
        agent,
        &mut norm,
        seed,
        min_steps,
        &mut c,
        &mut rollout,
    )?;
    Ok(rollout)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_and_returns_to_go_follow_the_episode_ends() {
        let rollout = Rollout {
            len: 5,
            n_envs: 1,
            rewards: vec![1.0, 2.0, 3.0, 4.0, 5.0],
            terminated: vec![false, true, false, false, false],
            truncated: vec![false, false, false, false, false],
            final_obs: vec![(1, vec![9.0])],
            last_obs: vec![7.0],
            ..Rollout::default()
        };
        let s = rollout.segments();
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].start, s[0].len, s[0].terminated), (0, 2, true));
        assert_eq!((s[1].start, s[1].len, s[1].terminated), (2, 3, false));
        assert_eq!(s[1].final_obs, &[7.0]);
        let g = rollout.returns_to_go(0.5);
        assert_eq!(g, vec![2.0, 2.0, 3.0 + 0.5 * (4.0 + 2.5), 4.0 + 2.5, 5.0]);
    }
}
