//! The off-policy loop that SAC, TD3 and IDAC (with SDPG) share — Stable-Baselines3's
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

use crate::checkpoint::State;
use probrl_envs::registry::spec;
use probrl_estimators::Rng;
use probrl_nn::NetBackend;
use probrl_nn::parallel::on_pool;

use crate::actions::{ActionBounds, ActionScale};
use crate::algo_config::AlgoConfig;
use crate::env_slots::EnvSlots;
use crate::episode::{EnvMaker, Stream, registry_maker, rng_for};
use crate::error::TrainError;
use crate::replay::{Minibatch, ReplayBuffer};
use crate::run_types::StepRun;
use crate::run_types::{Acting, RunRequest, Summary};
use crate::step_run::{RunLoop, Trainable, columns, evaluate_policy};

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

/// Declares an off-policy algorithm's config with [`step_config!`](crate::step_config):
/// its own fields, then the replay keys (`buffer_size`, `batch_size`,
/// `learning_starts` with its default and doc line given, `train_freq`,
/// `gradient_steps`), then the step-based budget block (`total_steps`, `n_envs`,
/// `eval_every`, `eval_episodes`, `checkpoint_every`), and `loop_settings()`; `check`
/// runs before the loop's checks.
#[macro_export]
macro_rules! offpolicy_config {
    (
        $(#[$meta:meta])*
        pub struct $name:ident { $($fields:tt)* }
        $(modes { $($modes:tt)* })?
        loop(
            learning_starts: $starts:expr => $starts_doc:literal,
            eval_every: $every:expr => $every_doc:literal,
            eval_episodes: $episodes:expr => $episodes_doc:literal $(,)?
        )
        check($self_:ident) $check:block
    ) => {
        $crate::step_config! {
            $(#[$meta])*
            pub struct $name {
                $($fields)*
                /// Replay buffer capacity. \[D\] 10⁶
                pub buffer_size: usize = 1_000_000,
                /// Minibatch size. \[D\] 256
                pub batch_size: usize = 256,
                #[doc = $starts_doc]
                pub learning_starts: u64 = $starts,
                /// Train every this many steps of each environment copy. \[D\] 1
                pub train_freq: u64 = 1,
                /// Gradient steps each time it trains. \[D\] 1
                pub gradient_steps: u64 = 1,
            }
            modes { $($($modes)*)? }
            budget(
                eval_every: $every => $every_doc,
                eval_episodes: $episodes => $episodes_doc,
            )

            check($self_) {
                let own: Result<(), $crate::error::TrainError> = $check;
                own?;
                $crate::offpolicy::check_loop(&$self_.loop_settings())
            }
        }

        impl $name {
            /// The loop's share of the config.
            pub fn loop_settings(&self) -> $crate::offpolicy::LoopSettings {
                $crate::offpolicy::LoopSettings {
                    total_steps: self.total_steps,
                    learning_starts: self.learning_starts,
                    train_freq: self.train_freq,
                    gradient_steps: self.gradient_steps,
                    batch_size: self.batch_size,
                    buffer_size: self.buffer_size,
                    n_envs: self.n_envs,
                    eval_every: self.eval_every,
                    eval_episodes: self.eval_episodes,
                    checkpoint_every: self.checkpoint_every,
                }
            }
        }
    };
}

/// Rejects replay settings that cannot run (the budget block checks its own keys).
pub fn check_loop(s: &LoopSettings) -> Result<(), TrainError> {
    crate::algo_config::at_least_one(&[
        ("batch_size", s.batch_size as u64),
        ("buffer_size", s.buffer_size as u64),
        ("train_freq", s.train_freq),
    ])
}

/// What an off-policy algorithm supplies to [`train_off_policy`]: its policy and its
/// update; the loop owns the environments, the buffer, evaluation and checkpoints.
pub trait OffPolicyAgent: Trainable {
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
}

/// Resolves an off-policy algorithm's config for `request` (its `--config`, else its
/// built-in file for the environment, else its defaults), builds the agent for the
/// environment's observation and Box action dimensions and trains it.
pub fn run_request<C: AlgoConfig>(
    request: &RunRequest,
    settings: impl Fn(&C) -> LoopSettings,
    make: impl Fn(&C, usize, usize, u64, &NetBackend) -> Box<dyn OffPolicyAgent>,
) -> Result<Summary, TrainError> {
    if request.episodes.is_some() {
        return Err(TrainError::Config(format!(
            "{} counts its budget in environment steps: use --total-steps, not --episodes",
            request.algo
        )));
    }
    let (config, agent, _) = build(request, make)?;
    let run = request.step_run(crate::algo_config::to_toml(&config));
    train_off_policy(&run, &settings(&config), agent)
}

/// Rebuilds the agent of the run in `request.out` (its config from `config_text`) with
/// `make`, as [`run_request`] builds it, and loads its checkpoint, for acting.
pub fn load_request<C: AlgoConfig>(
    request: &RunRequest,
    make: impl Fn(&C, usize, usize, u64, &NetBackend) -> Box<dyn OffPolicyAgent>,
) -> Result<Box<dyn Acting>, TrainError> {
    let (_, mut agent, scale) = build(request, make)?;
    let ckpt = crate::step_run::read_checkpoint(&request.out)?;
    State::Load(&ckpt).part("", agent.as_mut())?;
    let extras = agent.extra_dims().iter().sum();
    Ok(Box::new(OffPolicyActing {
        rows: ckpt.u64("run.rows")?,
        action: vec![0.0; scale.dims()],
        extras: vec![0.0; extras],
        agent,
        scale,
    }))
}

/// The config `request` resolves, the agent `make` builds for its environment's
/// observation and Box action dimensions, and how its actions reach the environment.
fn build<C: AlgoConfig>(
    request: &RunRequest,
    make: impl Fn(&C, usize, usize, u64, &NetBackend) -> Box<dyn OffPolicyAgent>,
) -> Result<(C, Box<dyn OffPolicyAgent>, ActionScale), TrainError> {
    let config: C = request.resolve_config()?;
    let backend = request.backend()?;
    let env = registry_maker(&request.env_id)?()?;
    let scale = ActionScale::of(env.action_space(), &request.algo)?;
    let agent = make(
        &config,
        env.observation_space().flat_dim(),
        scale.dims(),
        request.seed,
        &backend,
    );
    Ok((config, agent, scale))
}

/// An off-policy agent acting as the loop's evaluation does: its action in [−1, 1]
/// rescaled to the Box.
struct OffPolicyActing {
    agent: Box<dyn OffPolicyAgent>,
    scale: ActionScale,
    action: Vec<f32>,
    extras: Vec<f32>,
    rows: u64,
}

impl Acting for OffPolicyActing {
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
        self.agent
            .act(obs, deterministic, rng, &mut self.action, &mut self.extras)?;
        self.scale.to_env(&self.action, action);
        Ok(())
    }
}

/// What an off-policy checkpoint holds beyond the counters (saved and loaded by the
/// same walk).
fn parts<'a>(
    agent: &'a mut dyn OffPolicyAgent,
    buffer: &'a mut ReplayBuffer,
    slots: &'a mut EnvSlots,
) -> impl FnOnce(&mut State<'_>) -> Result<(), TrainError> + 'a {
    move |s| {
        s.part("", agent)?;
        s.part("replay", buffer)?;
        s.part("envs", slots)
    }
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
    let bounds = ActionBounds::of(slots.action_space())?;
    let mut eval_env = maker()?;
    crate::step_run::check_video(run, eval_env.as_ref())?;
    let extra_dims = agent.extra_dims();
    let extra_width: usize = extra_dims.iter().sum();
    let mut buffer = ReplayBuffer::new(
        settings.buffer_size,
        slots.obs_dim(),
        scale.dims(),
        &extra_dims,
    );
    let (mut lp, ckpt) = RunLoop::open(run, columns("gradient_steps", agent.scalar_names()))?;
    if let Some(ckpt) = &ckpt {
        parts(agent.as_mut(), &mut buffer, &mut slots)(&mut State::Load(ckpt))?;
    }
    let total = run.total_steps.unwrap_or(settings.total_steps);
    lp.start("steps", total, lp.c.env_steps);
    let n = settings.n_envs as u64;
    let (mut action, mut extras, mut env_action) = (
        vec![0.0f32; scale.dims()],
        vec![0.0f32; extra_width],
        Vec::new(),
    );
    let mut batch = Minibatch::default();
    while lp.running(lp.c.env_steps >= total) {
        // 1. Act and store.
        for i in 0..slots.len() {
            let mut rng = rng_for(run.seed, Stream::Train, lp.c.env_steps, i as u64, 0);
            if lp.c.env_steps < settings.learning_starts {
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
                lp.c.episode_done(ret);
            }
        }
        lp.c.env_steps += n;
        // 2. Train.
        if lp.c.env_steps > settings.learning_starts
            && (lp.c.env_steps / n).is_multiple_of(settings.train_freq)
        {
            for _ in 0..settings.gradient_steps {
                let mut rng = rng_for(run.seed, Stream::Update, lp.c.gradient_steps, 0, 0);
                buffer.sample_into(settings.batch_size, &mut rng, &mut batch);
                on_pool(|| agent.train_step(&batch, &mut rng))?;
                lp.c.gradient_steps += 1;
            }
        }
        // 3. Evaluate, log, checkpoint.
        let due = lp.c.env_steps % settings.eval_every < n || lp.c.env_steps >= total;
        if due {
            let video = lp.evaluation_video();
            let evaluation = evaluate_policy(
                eval_env.as_mut(),
                &bounds,
                (run.seed, lp.c.rows),
                settings.eval_episodes,
                |obs, rng, env_action| {
                    agent.act(obs, true, rng, &mut action, &mut extras)?;
                    scale.to_env(&action, env_action);
                    Ok(())
                },
                video.clone(),
            )?;
            lp.log_video(video.as_deref())?;
            let scalars = agent.take_scalars();
            let every = (settings.checkpoint_every, total);
            lp.evaluation_row(
                evaluation,
                scalars,
                every,
                parts(agent.as_mut(), &mut buffer, &mut slots),
            )?;
        }
    }
    if lp.c.last_checkpoint != lp.c.env_steps {
        // Stopped by the wall-time limit or a signal: keep everything up to this step.
        lp.c.last_checkpoint = lp.c.env_steps;
        lp.save(parts(agent.as_mut(), &mut buffer, &mut slots))?;
    }
    let steps = lp.c.env_steps;
    lp.finish(steps >= total, || format!("step {steps}"))?;
    Ok(lp.c.summary(run, threshold, lp.wall()))
}
