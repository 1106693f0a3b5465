//! `probrl eval RUN_DIR`: a trained agent's episodes and their returns.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use probrl_agents::policy::Policy;
use serde_json::json;

/// Load a trained agent from its run directory and play evaluation episodes.
#[derive(Args)]
pub struct EvalArgs {
    /// The run directory (`probrl train … --out DIR`; it needs its checkpoint).
    run_dir: PathBuf,
    /// Episodes to play.
    #[arg(long, default_value_t = 5)]
    episodes: u64,
    /// Take the policy's mode (the default, as the training loop's evaluations do).
    #[arg(long, conflicts_with = "stochastic")]
    deterministic: bool,
    /// Sample each action from the policy instead of taking its mode.
    #[arg(long)]
    stochastic: bool,
    /// Seed of the episodes' resets and noise (default: the run's, which with the
    /// default episode count repeats the run's last evaluation).
    #[arg(long)]
    seed: Option<u64>,
    /// Act on this environment instead of the run's (one with the same observation and
    /// action shapes).
    #[arg(long)]
    env: Option<String>,
    /// Print only the JSON line.
    #[arg(long)]
    quiet: bool,
}

/// Runs `probrl eval`: one line per episode, the mean ± std, and a JSON line last.
pub fn run(args: EvalArgs) -> Result<()> {
    if args.episodes == 0 {
        anyhow::bail!("--episodes must be at least 1");
    }
    probrl_envs::set_quiet(args.quiet);
    let mut policy = Policy::load_on(&args.run_dir, args.env.as_deref())?;
    let mut env = probrl_envs::registry::make(policy.env_id())?;
    let seed = args.seed.unwrap_or(policy.seed());
    let index = policy.last_evaluation();
    let deterministic = !args.stochastic;
    let returns = policy.evaluate(
        env.as_mut(),
        (seed, index),
        args.episodes,
        deterministic,
        |_| Ok(()),
    )?;
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    if !args.quiet {
        for (i, r) in returns.iter().enumerate() {
            println!("episode {}: return {r:.2}", i + 1);
        }
        println!(
            "{} on {}: {mean:.2} ± {std:.2} over {} episodes ({})",
            policy.algo(),
            policy.env_id(),
            returns.len(),
            if deterministic {
                "deterministic"
            } else {
                "stochastic"
            }
        );
    }
    println!(
        "{}",
        json!({
            "run": args.run_dir.display().to_string(),
            "algo": policy.algo(),
            "env": policy.env_id(),
            "seed": seed,
            "evaluation_index": index,
            "deterministic": deterministic,
            "returns": returns,
            "reset_seeds": policy.reset_seeds((seed, index), args.episodes),
            "mean": mean,
            "std": std,
        })
    );
    Ok(())
}
