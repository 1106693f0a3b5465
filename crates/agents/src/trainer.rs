//! The training loop every agent shares: updates, the evaluation protocol, metrics,
//! checkpoints, resuming, stopping rules and progress output.

use std::path::PathBuf;
use std::time::Instant;

use probrl_envs::registry::spec;

use crate::agent::Agent;
use crate::agent::UpdateContext;
use crate::config::Config;
use crate::episode::{Stream, env_seed, registry_maker, rng_for};
use crate::error::TrainError;
use crate::metrics::Trackers;
use crate::registry::{self, Kind, Summary};
use probrl_run::Checkpoint;
use probrl_run::progress::{Progress, Reporter};
use probrl_run::run_dir::{self, RunDir};

/// Everything [`train`] needs.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Algorithm name (an episodic entry of [`registry::ALGORITHMS`]).
    pub algo: String,
    /// Environment ID.
    pub env_id: String,
    /// Resolved hyperparameters.
    pub config: Config,
    /// The seed: networks, episodes, rollouts and evaluations all derive from it.
    pub seed: u64,
    /// Run directory.
    pub out: PathBuf,
    /// Stop after this much wall time (this session's and earlier ones').
    pub max_wall_secs: Option<f64>,
    /// Stop after this many environment steps.
    pub total_steps: Option<u64>,
    /// Stop after this many training episodes (default: `config.episodes`).
    pub episodes: Option<u64>,
    /// Continue the run in `out` from its last checkpoint.
    pub resume: bool,
    /// Output while training.
    pub progress: Progress,
}

/// Counters of a run, saved in every checkpoint.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Progression {
    updates: u64,
    episodes: u64,
    env_steps: u64,
    wall_secs_before: f64,
    solved_at: Option<(u64, f64)>,
    /// The last and the best evaluation return.
    evals: [f64; 2],
}

fn metric_columns(agent: &dyn Agent) -> Vec<String> {
    let mut columns: Vec<String> = [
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
    .map(|s| s.to_string())
    .collect();
    columns.extend(agent.scalar_names().iter().map(|s| s.to_string()));
    columns
}

fn save_checkpoint(
    dir: &mut RunDir,
    agent: &dyn Agent,
    trackers: &Trackers,
    p: &Progression,
    wall_secs: f64,
) -> Result<(), TrainError> {
    dir.flush()?;
    let mut ckpt = Checkpoint::default();
    agent.save(&mut ckpt);
    trackers.save(&mut ckpt);
    ckpt.put_u64("run.updates", p.updates);
    ckpt.put_u64("run.episodes", p.episodes);
    ckpt.put_u64("run.env_steps", p.env_steps);
    ckpt.put_f64s("run.wall_secs", &[wall_secs]);
    ckpt.put_f64s("run.evals", &p.evals);
    if let Some((u, w)) = p.solved_at {
        ckpt.put_u64("run.solved_updates", u);
        ckpt.put_f64s("run.solved_wall_secs", &[w]);
    }
    Ok(ckpt.save_atomic(&dir.path().join(run_dir::CHECKPOINT))?)
}

fn run_json(opts: &TrainOptions) -> String {
    serde_json::json!({ "algo": opts.algo, "env": opts.env_id, "seed": opts.seed }).to_string()
}

/// Trains `opts.algo` on `opts.env_id`, writing the run directory, and returns the
/// summary. Resuming continues bit for bit where the last checkpoint left off.
pub fn train(opts: &TrainOptions) -> Result<Summary, TrainError> {
    let env_spec = spec(&opts.env_id)?;
    let threshold = env_spec.reward_threshold;
    let envs = registry_maker(&opts.env_id)?;
    let Kind::Episodic(make_agent) = registry::find(&opts.algo)?.kind else {
        return Err(TrainError::Unsupported(format!(
            "{} has its own loop; run it through its registry entry",
            opts.algo
        )));
    };
    let mut agent = make_agent(&envs, &opts.config, opts.seed)?;
    let columns = metric_columns(agent.as_ref());
    let mut trackers = Trackers::default();
    let mut p = Progression {
        updates: 0,
        episodes: 0,
        env_steps: 0,
        wall_secs_before: 0.0,
        solved_at: None,
        evals: [f64::NAN, f64::NEG_INFINITY],
    };
    let mut dir = if opts.resume {
        let saved_run = std::fs::read_to_string(opts.out.join(run_dir::RUN))
            .map_err(|e| TrainError::io(&opts.out.join(run_dir::RUN), e))?;
        if saved_run != run_json(opts) {
            return Err(TrainError::Config(format!(
                "--resume: {} was started as {saved_run}, not {}",
                opts.out.display(),
                run_json(opts)
            )));
        }
        let saved_config = std::fs::read_to_string(opts.out.join(run_dir::CONFIG))
            .map_err(|e| TrainError::io(&opts.out.join(run_dir::CONFIG), e))?;
        if Config::from_toml(&saved_config, &[])? != opts.config {
            return Err(TrainError::Config(format!(
                "--resume: the config differs from the one saved in {}",
                opts.out.join(run_dir::CONFIG).display()
            )));
        }
        let ckpt_path = opts.out.join(run_dir::CHECKPOINT);
        if ckpt_path.exists() {
            let ckpt = Checkpoint::load(&ckpt_path)?;
            agent.load(&ckpt)?;
            trackers.load(&ckpt)?;
            p.updates = ckpt.u64("run.updates")?;
            p.episodes = ckpt.u64("run.episodes")?;
            p.env_steps = ckpt.u64("run.env_steps")?;
            p.wall_secs_before = ckpt.f64s("run.wall_secs")?[0];
            let evals = ckpt.f64s("run.evals")?;
            p.evals = [evals[0], evals[1]];
            if let Ok(u) = ckpt.u64("run.solved_updates") {
                p.solved_at = Some((u, ckpt.f64s("run.solved_wall_secs")?[0]));
            }
        }
        RunDir::resume(&opts.out, p.updates)?
    } else {
        RunDir::create(&opts.out, &run_json(opts), &opts.config.to_toml(), &columns)?
    };

    let max_episodes = opts.episodes.unwrap_or(opts.config.episodes);
    let start = Instant::now();
    let wall = |p: &Progression| p.wall_secs_before + start.elapsed().as_secs_f64();
    let mut reporter = Reporter::new(
        opts.progress,
        format!("{} {} seed {}", opts.algo, opts.env_id, opts.seed),
        "episodes",
        max_episodes,
        p.episodes,
    );
    let mut last_steps = (p.env_steps, Instant::now());
    let done = |p: &Progression| {
        p.episodes >= max_episodes
            || opts.total_steps.is_some_and(|n| p.env_steps >= n)
            || opts.max_wall_secs.is_some_and(|t| wall(p) >= t)
            || (opts.config.stop_when_solved && p.solved_at.is_some())
    };
    while !done(&p) {
        let ctx = UpdateContext {
            envs: &envs,
            seed: opts.seed,
            update: p.updates,
            episodes_so_far: p.episodes,
        };
        let report = agent.update(&ctx)?;
        p.updates += 1;
        p.episodes += report.episodes;
        p.env_steps += report.env_steps;
        let update = p.updates - 1;
        let mut eval_rng = rng_for(opts.seed, Stream::Eval, update, 0, 0);
        let eval_return = agent.evaluate(
            &envs,
            env_seed(opts.seed, Stream::Eval, update),
            &mut eval_rng,
        )?;
        trackers.eval_returns.push(eval_return);
        p.evals = [eval_return, p.evals[1].max(eval_return)];
        let mean_100 = trackers.eval_returns.mean();
        let (variance, log_variance) = trackers.variance.update(&report.policy_gradient);
        if p.solved_at.is_none()
            && threshold.is_some_and(|t| trackers.eval_returns.is_full() && mean_100 >= t)
        {
            p.solved_at = Some((p.updates, wall(&p)));
        }
        let mut values = vec![
            p.updates as f64,
            p.episodes as f64,
            p.env_steps as f64,
            report.train_return,
            eval_return,
            mean_100,
            report.entropy,
            variance,
            log_variance,
        ];
        values.extend(&report.scalars);
        let now = Instant::now();
        let sps = (p.env_steps - last_steps.0) as f64
            / now.duration_since(last_steps.1).as_secs_f64().max(1e-9);
        last_steps = (p.env_steps, now);
        dir.log(p.updates, &values, &columns, wall(&p), sps)?;
        if p.updates.is_multiple_of(opts.config.checkpoint_every) {
            save_checkpoint(&mut dir, agent.as_ref(), &trackers, &p, wall(&p))?;
        }
        reporter.update(p.episodes, || {
            format!(
                "mean return (100) {mean_100:.1}, steps {}, {:.0} s",
                p.env_steps,
                wall(&p)
            )
        });
    }
    save_checkpoint(&mut dir, agent.as_ref(), &trackers, &p, wall(&p))?;
    reporter.finish();
    Ok(Summary {
        algo: opts.algo.clone(),
        env: opts.env_id.clone(),
        seed: opts.seed,
        episodes: p.episodes,
        updates: p.updates,
        env_steps: p.env_steps,
        wall_secs: wall(&p),
        solved: p.solved_at.is_some(),
        solved_wall_secs: p.solved_at.map(|s| s.1),
        solved_updates: p.solved_at.map(|s| s.0),
        final_mean_return_100: trackers.eval_returns.mean(),
        out: opts.out.display().to_string(),
        final_eval_return: p.evals[0],
        best_eval_return: p.evals[1],
        steps_per_second: p.env_steps as f64 / wall(&p).max(1e-9),
    })
}
