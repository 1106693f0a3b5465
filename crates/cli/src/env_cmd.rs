//! `probrl env …`: list, replay, rollout and bench the environments.

use std::io::Read;
use std::path::PathBuf;
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use probrl_envs::rollout::{random_rollouts, single_env_rate, vector_env_rate};
use probrl_envs::{Action, Space, make_unwrapped, registry};
use serde_json::{Value, json};

/// Environment commands.
#[derive(Subcommand)]
pub enum EnvCommand {
    /// List the registered IDs with their spaces and time limits.
    List {
        /// Print one JSON object as the last line.
        #[arg(long)]
        json: bool,
    },
    /// Read {"env", "state", "actions"} as JSON on stdin, set the state, apply the
    /// actions (no time limit, stopping after the first terminated step) and print
    /// {"steps": [{"obs", "reward", "terminated", "truncated"}, …]}.
    Replay,
    /// Run episodes with a policy and the env's time limit.
    Rollout(RolloutArgs),
    /// Steps per second, single env and vectorised, beside Gymnasium in the same run.
    Bench(BenchArgs),
}

#[derive(Args)]
pub struct RolloutArgs {
    /// Environment ID.
    id: String,
    /// Policy: `random` (uniform over the action space).
    #[arg(long, default_value = "random")]
    policy: String,
    /// Number of episodes.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Seed of the first reset and of the policy.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct BenchArgs {
    /// Environment IDs (default: all registered).
    ids: Vec<String>,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 1.0)]
    secs: f64,
    /// Copies in the vectorised measurement.
    #[arg(long, default_value_t = 1024)]
    copies: usize,
    /// Rounds of all measurements, interleaved; the table shows each column's median
    /// (this machine's noise is ±10% between runs).
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// Python with gymnasium for the baseline (default: .venv/bin/python if present;
    /// `none` skips it).
    #[arg(long)]
    python: Option<String>,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

/// Runs an env subcommand.
pub fn run(command: EnvCommand) -> Result<()> {
    match command {
        EnvCommand::List { json } => list(json),
        EnvCommand::Replay => replay(),
        EnvCommand::Rollout(args) => rollout(args),
        EnvCommand::Bench(args) => bench(args),
    }
}

fn list(as_json: bool) -> Result<()> {
    let mut rows = Vec::new();
    for spec in registry() {
        let env = (spec.build)()?;
        let limit = spec
            .max_episode_steps
            .map_or("none".to_string(), |l| l.to_string());
        if !as_json {
            println!(
                "{:<26} obs {:<48} act {:<28} limit {limit}",
                spec.id,
                env.observation_space().to_string(),
                env.action_space().to_string()
            );
        }
        rows.push(json!({
            "id": spec.id,
            "observation_space": env.observation_space().to_string(),
            "action_space": env.action_space().to_string(),
            "max_episode_steps": spec.max_episode_steps,
            "reward_threshold": spec.reward_threshold,
            "description": spec.description,
        }));
    }
    if as_json {
        println!("{}", json!({ "envs": rows }));
    }
    Ok(())
}

fn replay() -> Result<()> {
    let mut input = String::new();
    std::io::stdin()
        .read_to_string(&mut input)
        .context("reading stdin")?;
    let request: Value = serde_json::from_str(&input).context("stdin is not one JSON object")?;
    let id = request["env"]
        .as_str()
        .context("`env` must be a string ID")?;
    let state: Vec<f64> = request["state"]
        .as_array()
        .context("`state` must be an array of numbers")?
        .iter()
        .map(|v| v.as_f64().context("`state` must hold numbers"))
        .collect::<Result<_>>()?;
    let actions = request["actions"]
        .as_array()
        .context("`actions` must be an array")?;
    let mut env = make_unwrapped(id)?;
    env.reset(Some(0))?;
    env.set_state(&state)?;
    let discrete = matches!(env.action_space(), Space::Discrete { .. });
    let mut steps = Vec::with_capacity(actions.len());
    for (i, action) in actions.iter().enumerate() {
        let t = if discrete {
            let a = action
                .as_u64()
                .with_context(|| format!("action {i} must be a non-negative integer"))?;
            env.step(Action::Discrete(a as usize))?
        } else {
            let values: Vec<f64> = action
                .as_array()
                .with_context(|| format!("action {i} must be an array of numbers"))?
                .iter()
                .map(|v| {
                    v.as_f64()
                        .with_context(|| format!("action {i} must hold numbers"))
                })
                .collect::<Result<_>>()?;
            env.step(Action::Continuous(&values))?
        };
        let terminated = t.terminated;
        steps.push(json!({ "obs": t.obs, "reward": t.reward, "terminated": t.terminated, "truncated": t.truncated }));
        if terminated {
            break;
        }
    }
    println!("{}", json!({ "steps": steps }));
    Ok(())
}

fn rollout(args: RolloutArgs) -> Result<()> {
    if args.policy != "random" {
        bail!("unknown policy `{}`; known: random", args.policy);
    }
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let stats = random_rollouts(&args.id, args.episodes, args.seed)?;
    let (mean_return, std_return) = stats.return_mean_std();
    let (mean_length, std_length) = stats.length_mean_std();
    let steps: usize = stats.lengths.iter().sum();
    if !args.json {
        println!(
            "{} random policy, {} episodes (seed {}): return {mean_return:.3} ± {std_return:.3}, length {mean_length:.1} ± {std_length:.1}",
            args.id, args.episodes, args.seed
        );
    } else {
        println!(
            "{}",
            json!({
                "env": args.id,
                "policy": args.policy,
                "seed": args.seed,
                "episodes": args.episodes,
                "mean_return": mean_return,
                "std_return": std_return,
                "mean_length": mean_length,
                "std_length": std_length,
                "steps": steps,
                "wall_secs": stats.wall_secs,
            })
        );
    }
    Ok(())
}

/// Gymnasium's steps per second for `id`, via `scripts/gym_bench.py`, and for MuJoCo
/// tasks the share of its step spent in the physics engine.
fn gymnasium_rate(python: &str, id: &str, secs: f64) -> Result<(f64, Option<f64>)> {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scripts/gym_bench.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(id)
        .arg(secs.to_string())
        .output()
        .with_context(|| format!("running {python} {}", script.display()))?;
    if !out.status.success() {
        bail!(
            "{}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("gymnasium benchmark failed")
        );
    }
    let v: Value = serde_json::from_slice(&out.stdout).context("gym_bench.py output")?;
    let rate = v["steps_per_sec"]
        .as_f64()
        .context("gym_bench.py output has no steps_per_sec")?;
    Ok((rate, v["physics_share"].as_f64()))
}

fn bench(args: BenchArgs) -> Result<()> {
    if !(args.secs.is_finite() && args.secs > 0.0) {
        bail!("--secs must be positive");
    }
    if args.copies == 0 {
        bail!("--copies must be at least 1");
    }
    let ids: Vec<String> = if args.ids.is_empty() {
        registry().iter().map(|s| s.id.to_string()).collect()
    } else {
        args.ids.clone()
    };
    let python = match args.python.as_deref() {
        Some("none") => None,
        Some(p) => Some(p.to_string()),
        None => {
            let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv/bin/python");
            venv.exists().then(|| venv.display().to_string())
        }
    };
    let threads = probrl_envs::available_threads();
    println!(
        "| env | probrl 1 env (steps/s) | VecEnv {c} envs, 1 thread | VecEnv {c} envs, {threads} threads | scaling | Gymnasium (steps/s) | probrl / Gymnasium | 1 / Gymnasium's MuJoCo share |",
        c = args.copies
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    let mut rows = Vec::new();
    if args.rounds == 0 {
        bail!("--rounds must be at least 1");
    }
    for id in &ids {
        let (mut singles, mut vectors_1, mut vectors) = (vec![], vec![], vec![]);
        let (mut gyms, mut shares) = (vec![], vec![]);
        for _ in 0..args.rounds {
            singles.push(single_env_rate(id, args.secs)?);
            vectors_1.push(vector_env_rate(id, args.copies, 1, args.secs)?);
            vectors.push(vector_env_rate(id, args.copies, threads, args.secs)?);
            if let Some(p) = &python {
                match gymnasium_rate(p, id, args.secs) {
                    Ok((rate, share)) => {
                        gyms.push(rate);
                        shares.extend(share);
                    }
                    Err(e) => eprintln!("{id}: Gymnasium baseline skipped: {e:#}"),
                }
            }
        }
        let (single, vector_1, vector) = (median(singles), median(vectors_1), median(vectors));
        let gym = (!gyms.is_empty()).then(|| median(gyms));
        // The ratio a wrapper with no overhead of its own would reach if MuJoCo ran as
        // fast as it does inside Gymnasium.
        let zero_overhead_ratio = (!shares.is_empty()).then(|| 1.0 / median(shares));
        println!(
            "| {id} | {single:.3e} | {vector_1:.3e} | {vector:.3e} | {:.2}× | {} | {} | {} |",
            vector / vector_1,
            gym.map_or("–".into(), |g| format!("{g:.3e}")),
            gym.map_or("–".into(), |g| format!("{:.2}×", single / g)),
            zero_overhead_ratio.map_or("–".into(), |c| format!("{c:.2}×"))
        );
        rows.push(json!({ "env": id, "single_steps_per_sec": single,
            "vector_1_thread_steps_per_sec": vector_1, "vector_steps_per_sec": vector,
            "threads": threads, "copies": args.copies, "rounds": args.rounds,
            "gymnasium_steps_per_sec": gym, "inverse_mujoco_share": zero_overhead_ratio,
            "ratio": gym.map(|g| single / g) }));
    }
    if args.json {
        println!("{}", json!({ "rows": rows }));
    }
    Ok(())
}

/// The median (the mean of the middle two for an even count) of a non-empty list.
fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    let mid = values.len() / 2;
    if values.len() % 2 == 1 {
        values[mid]
    } else {
        (values[mid - 1] + values[mid]) / 2.0
    }
}
