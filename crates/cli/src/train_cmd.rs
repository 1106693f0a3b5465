//! `probrl train`: one training run on the shared infrastructure.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use probrl_agents::registry::{self, RunRequest};
use probrl_agents::{ALGORITHMS, Progress};

/// Arguments of `probrl train`.
#[derive(Args)]
pub struct TrainArgs {
    /// Algorithm (listed below).
    algo: String,
    /// Environment ID (`probrl env list`).
    #[arg(long, required_unless_present = "show_config")]
    env: Option<String>,
    /// Print every config key of the algorithm with its default and documentation,
    /// then exit.
    #[arg(long)]
    show_config: bool,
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
    /// Where the networks run: cpu (hand-written dense passes, the fastest on CPU),
    /// burn-cpu (Burn's flex backend), cuda or wgpu (builds with `--features cuda` /
    /// `wgpu`). Step-based algorithms only.
    #[arg(long, default_value = "cpu")]
    device: String,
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

/// The algorithms for `probrl train --help`, from the registry.
pub fn algorithms_help() -> String {
    let mut text = String::from("Algorithms:\n");
    for a in ALGORITHMS {
        text.push_str(&format!("  {:<10} {}\n", a.name, a.about));
    }
    text.push_str("\n`probrl train ALGO --show-config` lists an algorithm's config keys.");
    text
}

/// Runs `probrl train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let entry = registry::find(&args.algo)?;
    if args.show_config {
        print!("{}", entry.describe_config());
        return Ok(());
    }
    let env = args.env.expect("clap requires --env without --show-config");
    probrl_envs::registry::spec(&env)?;
    let config_text = match &args.config {
        Some(path) => Some(
            std::fs::read_to_string(path)
                .with_context(|| format!("reading config {}", path.display()))?,
        ),
        None => None,
    };
    if let Some(t) = args.max_wall_secs
        && !(t.is_finite() && t > 0.0)
    {
        anyhow::bail!("--max-wall-secs must be positive");
    }
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from(format!("runs/{}-{}-seed{}", args.algo, env, args.seed)));
    let summary = entry.run(&RunRequest {
        algo: args.algo,
        env_id: env,
        config_text,
        overrides: args.set,
        seed: args.seed,
        out,
        max_wall_secs: args.max_wall_secs,
        total_steps: args.total_steps,
        episodes: args.episodes,
        stop_when_solved: args.stop_when_solved,
        resume: args.resume,
        progress: if args.quiet {
            Progress::Quiet
        } else {
            Progress::Auto
        },
        device: args.device,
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
    /// Which result (listed below).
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
    /// fig3.1: trials per policy and setting (both budgets run the dissertation's N).
    #[arg(long, default_value_t = 100)]
    trials: usize,
}

/// The reproduce targets, for `probrl reproduce --help`.
const TARGETS: &[(&str, &str)] = &[
    (
        "fig2.3",
        "ARSM-MC vs A2C vs RELAX on CartPole, Acrobot, LunarLander (§2.4.4)",
    ),
    (
        "table2.1",
        "categorical VAEs on binarised MNIST, every estimator (§2.4.2)",
    ),
    (
        "table2.2",
        "the stochastic categorical network on MNIST (§2.4.3)",
    ),
    (
        "fig3.1",
        "Gaussian vs discrete policy on App. B.2.1's bimodal bandit, 100 trials (§3.4.1)",
    ),
    (
        "fig3.2",
        "CARSM vs ARSM-MC, A2C, RELAX (per episode; Fig B.2 per step); continuous CartPole, C up to 1,001 (§3.4.2-3.4.3)",
    ),
    (
        "figB.2",
        "the runs of fig3.2 per environment step, rollouts included (App. B.2.3)",
    ),
    (
        "fig3.3",
        "CARSM vs A2C (Gaussian and discrete) on six discretised control tasks, C = 11 (§3.4.4)",
    ),
    (
        "fig3.4",
        "CARSM-TRPO vs TRPO (Gaussian and discrete) on the same tasks (§3.4.5)",
    ),
    (
        "fig3.5",
        "a discrete (CARSM) and a Gaussian (A2C) policy at one Reacher state over training (§3.4.4)",
    ),
    (
        "table4.1",
        "IDAC against SAC, TD3 and PPO, with Fig 4.1's curves (§4.3.1)",
    ),
    (
        "table4.2",
        "IDAC's ablations (Table 4.2), with Fig 4.3's curves (§4.3.2)",
    ),
    ("fig4.1", "the learning curves of Table 4.1 (runs table4.1)"),
    (
        "fig4.2",
        "semi-implicit vs Gaussian actions and generator matching (§4.3.1)",
    ),
    ("fig4.3", "the learning curves of Table 4.2 (runs table4.2)"),
];

/// The targets for `probrl reproduce --help`.
pub fn targets_help() -> String {
    let mut text = String::from("Targets:\n");
    for (name, about) in TARGETS {
        text.push_str(&format!("  {name:<10} {about}\n"));
    }
    text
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
        "fig3.1" => {
            let out = args.out.unwrap_or_else(|| PathBuf::from("runs/fig3.1"));
            let config = probrl_experiments::fig31::Fig31Config {
                trials: args.trials,
                ..Default::default()
            };
            let (results, report) =
                probrl_experiments::fig31::reproduce(&config, &out, args.quiet)?;
            eprintln!("wrote {}", report.display());
            println!("{}", probrl_experiments::fig31::headline(&results));
            Ok(())
        }
        name @ ("fig3.2" | "figB.2" | "fig3.3" | "fig3.4") => {
            use probrl_experiments::ch3::{self, Figure};
            let figure = match name {
                "fig3.3" => Figure::Fig33,
                "fig3.4" => Figure::Fig34,
                _ => Figure::Fig32,
            };
            let out = args
                .out
                .unwrap_or_else(|| PathBuf::from(format!("runs/{}", figure.name())));
            let (report, curves) = ch3::reproduce(figure, budget, args.seeds, &out, args.quiet)?;
            eprintln!("wrote {}", report.display());
            println!("{}", ch3::headline(figure, &curves));
            Ok(())
        }
        "fig3.5" => {
            let out = args.out.unwrap_or_else(|| PathBuf::from("runs/fig3.5"));
            let (report, evolutions) =
                probrl_experiments::fig35::reproduce(budget, "Reacher-v5", &out, args.quiet)?;
            eprintln!("wrote {}", report.display());
            let peaks: Vec<_> = evolutions
                .iter()
                .map(|e| serde_json::json!({ "policy": e.label, "steps": e.steps, "peak": e.peak }))
                .collect();
            println!(
                "{}",
                serde_json::json!({ "target": "fig3.5", "results": peaks })
            );
            Ok(())
        }
        "fig4.2" => {
            let out = args.out.unwrap_or_else(|| PathBuf::from("runs/fig4.2"));
            let (_, headline) = probrl_experiments::fig42::reproduce(budget, &out, args.quiet)?;
            println!("{headline}");
            Ok(())
        }
        name @ ("table4.1" | "table4.2" | "fig4.1" | "fig4.3") => {
            let table = match name {
                "fig4.1" => "table4.1",
                "fig4.3" => "table4.2",
                other => other,
            };
            let out = args
                .out
                .unwrap_or_else(|| PathBuf::from(format!("runs/{table}")));
            let target = if table == "table4.1" {
                probrl_experiments::table4::Target::Table41
            } else {
                probrl_experiments::table4::Target::Table42
            };
            let (report, rows) = probrl_experiments::table4::reproduce(
                target, budget, args.seeds, &out, args.quiet,
            )?;
            println!(
                "{}",
                serde_json::json!({ "report": report.display().to_string(), "results": rows })
            );
            Ok(())
        }
        other => anyhow::bail!(
            "unknown result `{other}`; known: {}",
            TARGETS.iter().map(|t| t.0).collect::<Vec<_>>().join(", ")
        ),
    }
}
