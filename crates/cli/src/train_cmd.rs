//! `probrl train`: one training run on the shared infrastructure.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use probrl_agents::trainer::unknown_algorithm;
use probrl_agents::{ALGORITHMS, Config, Progress, TrainOptions, train};

/// Arguments of `probrl train`.
#[derive(Args)]
pub struct TrainArgs {
    /// Algorithm: arsm-mc, ars-mc, a2c, reinforce, relax.
    algo: String,
    /// Environment ID (`probrl env list`).
    #[arg(long)]
    env: String,
    /// TOML file with hyperparameters (default: the built-in file for this
    /// algorithm and environment, `configs/<algo>/<env>.toml`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override one hyperparameter, `key=value` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Seed of everything random in the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Run directory (default: runs/<algo>-<env>-seed<seed>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Stop after this many seconds of wall time.
    #[arg(long)]
    max_wall_secs: Option<f64>,
    /// Stop after this many environment steps (rollouts included).
    #[arg(long, conflicts_with = "episodes")]
    total_steps: Option<u64>,
    /// Stop after this many training episodes (default: the config's `episodes`).
    #[arg(long)]
    episodes: Option<u64>,
    /// Stop as soon as the environment's solved criterion is met.
    #[arg(long)]
    stop_when_solved: bool,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Print nothing but the final JSON line.
    #[arg(long)]
    quiet: bool,
}

/// Runs `probrl train`.
pub fn run(args: TrainArgs) -> Result<()> {
    if !ALGORITHMS.contains(&args.algo.as_str()) {
        return Err(unknown_algorithm(&args.algo).into());
    }
    probrl_envs::registry::spec(&args.env)?;
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading config {}", path.display()))?;
            Config::from_toml(&text, &args.set)?
        }
        None => Config::built_in(&args.algo, &args.env)?.with_overrides(&args.set)?,
    };
    if args.stop_when_solved {
        config.stop_when_solved = true;
    }
    if let Some(t) = args.max_wall_secs
        && !(t.is_finite() && t > 0.0)
    {
        anyhow::bail!("--max-wall-secs must be positive");
    }
    let out = args.out.unwrap_or_else(|| {
        PathBuf::from(format!("runs/{}-{}-seed{}", args.algo, args.env, args.seed))
    });
    let summary = train(&TrainOptions {
        algo: args.algo,
        env_id: args.env,
        config,
        seed: args.seed,
        out,
        max_wall_secs: args.max_wall_secs,
        total_steps: args.total_steps,
        episodes: args.episodes,
        resume: args.resume,
        progress: if args.quiet {
            Progress::Quiet
        } else {
            Progress::Auto
        },
    })?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// Arguments of `probrl plot`.
#[derive(Args)]
pub struct PlotArgs {
    /// Run directories written by `probrl train`.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Where to write fig2.3.png and fig2.3.svg.
    #[arg(long, default_value = "runs/plots")]
    out: PathBuf,
}

/// Runs `probrl plot`.
pub fn plot(args: PlotArgs) -> Result<()> {
    for path in probrl_experiments::fig23::plot_runs(&args.runs, &args.out)? {
        println!("{}", path.display());
    }
    Ok(())
}

/// Arguments of `probrl reproduce`.
#[derive(Args)]
pub struct ReproduceArgs {
    /// Which result: fig2.3, table2.1, table2.2.
    what: String,
    /// quick (minutes) or paper (the dissertation's episode counts, 10 seeds).
    #[arg(long, default_value = "quick")]
    budget: String,
    /// Seeds per algorithm and environment (default: 3 quick, 10 paper).
    #[arg(long)]
    seeds: Option<u64>,
    /// Output directory (runs, plots, report.md).
    #[arg(long)]
    out: Option<PathBuf>,
    /// No per-run lines.
    #[arg(long)]
    quiet: bool,
    /// table2.1/2.2: epochs per run instead of the budget's (quick 12/10, paper
    /// 1,000/2,000).
    #[arg(long)]
    epochs: Option<usize>,
    /// MNIST directory for table2.1/2.2 (default: $PROBRL_DATA_DIR).
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

/// Runs `probrl reproduce`.
pub fn reproduce(args: ReproduceArgs) -> Result<()> {
    let budget: probrl_experiments::fig23::Budget =
        args.budget.parse().map_err(anyhow::Error::msg)?;
    match args.what.as_str() {
        "fig2.3" => {
            let out = args.out.unwrap_or_else(|| PathBuf::from("runs/fig2.3"));
            let report =
                probrl_experiments::fig23::reproduce(budget, args.seeds, &out, args.quiet)?;
            println!(
                "{}",
                serde_json::json!({ "report": report.display().to_string() })
            );
            Ok(())
        }
        table @ ("table2.1" | "table2.2") => {
            let out = args
                .out
                .unwrap_or_else(|| PathBuf::from(format!("runs/{table}")));
            let run = if table == "table2.1" {
                probrl_experiments::table21::reproduce
            } else {
                probrl_experiments::table22::reproduce
            };
            let report = run(
                budget,
                args.seeds,
                args.epochs,
                args.data_dir.as_deref(),
                &out,
                args.quiet,
            )?;
            println!(
                "{}",
                serde_json::json!({ "report": report.display().to_string() })
            );
            Ok(())
        }
        other => anyhow::bail!("unknown result `{other}`; known: fig2.3, table2.1, table2.2"),
    }
}
