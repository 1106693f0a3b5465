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
    /// Run directory (default: runs/ALGO-ENV-seedSEED).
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
    /// Film the first episode of the periodic evaluation at every this many steps into
    /// DIR/videos/step-N.gif (environments that render; changes no result).
    #[arg(long, value_name = "STEPS")]
    video_every: Option<u64>,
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
    if args.video_every == Some(0) {
        anyhow::bail!("--video-every must be at least 1");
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
            probrl_envs::set_quiet(true);
            Progress::Quiet
        } else {
            Progress::Auto
        },
        device: args.device,
        video_every: args.video_every,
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
    /// quick (minutes), medium (hours; table2.1, table2.2 and Chapter 4's table4.1,
    /// table4.2, fig4.2 on MuJoCo) or paper (the dissertation's budgets).
    #[arg(long, default_value = "quick")]
    budget: String,
    /// Seeds per algorithm and environment (default: 3 quick, 10 paper).
    #[arg(long)]
    seeds: Option<u64>,
    /// Output directory (runs, plots, report.md). Runs of a grid target that finished
    /// there before are kept, an interrupted one continues from its checkpoint.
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
    /// fig2.3: only these environments (comma-separated IDs); with --campaign, any grid
    /// target: run only these environments' jobs now (the report covers every finished
    /// job), so that one task's rows complete before the next's begin.
    #[arg(long)]
    envs: Option<String>,
    /// Rerun every run of a grid target instead of keeping the finished ones in --out
    /// (for instance after changing the code).
    #[arg(long)]
    fresh: bool,
    /// table2.1/2.2: only these columns (comma-separated labels or run-name slugs, e.g.
    /// arsm,st-gumbel-s); several processes may run different columns into one --out.
    #[arg(long)]
    columns: Option<String>,
    /// Train nothing; write the report from what --out holds. table2.1/2.2: its runs
    /// (unfinished ones with the epochs they have, marked); pg-gradient: its
    /// pg-gradient.json; fig4.2: its three runs and their checkpoints; grid targets (with --campaign, the campaign folder): the
    /// finished runs, while a campaign may still run elsewhere.
    #[arg(long)]
    report_only: bool,
    /// Grid targets: accumulate the grid as a campaign in --out (default
    /// docs/results/TARGET-BUDGET): finished jobs keep only their small files, to be
    /// committed; a job a campaign folder beside it has finished as the same job is
    /// copied from there, not rerun; the report shows what has finished ("k of n seeds").
    #[arg(long)]
    campaign: bool,
    /// With --campaign: start only the jobs whose estimated wall time fits this budget
    /// (90m, 2h; estimates from the finished jobs), longest first.
    #[arg(long, value_name = "DURATION", value_parser = probrl_experiments::campaign::parse_duration, requires = "campaign")]
    time_budget: Option<f64>,
    /// Print where the grid in --out (with --campaign: the campaign) stands — done,
    /// started, left, hours left — and run nothing.
    #[arg(long)]
    status: bool,
}

/// The targets for `probrl reproduce --help`.
pub fn targets_help() -> String {
    let mut text = String::from("Targets:\n");
    for target in probrl_experiments::reproduce::TARGETS {
        let (name, about) = (target.name, target.about);
        text.push_str(&format!("  {name:<10} {about}\n"));
    }
    text
}

/// Runs `probrl reproduce`.
pub fn reproduce(args: ReproduceArgs) -> Result<()> {
    use probrl_experiments::grid::Schedule;
    use probrl_experiments::reproduce::{ReproduceOptions, reproduce};
    let budget = args.budget.parse().map_err(anyhow::Error::msg)?;
    let out = match (&args.out, args.campaign) {
        (None, true) => Some(probrl_experiments::reproduce::campaign_dir(
            &args.what, budget,
        )),
        _ => args.out.clone(),
    };
    probrl_envs::set_quiet(args.quiet);
    let envs: Option<Vec<String>> = args
        .envs
        .map(|e| e.split(',').map(|s| s.trim().to_string()).collect());
    let options = ReproduceOptions {
        seeds: args.seeds,
        out,
        quiet: args.quiet,
        epochs: args.epochs,
        data_dir: args.data_dir,
        trials: args.trials,
        envs: envs.clone(),
        columns: args
            .columns
            .map(|e| e.split(',').map(|s| s.trim().to_string()).collect()),
        report_only: args.report_only,
        schedule: if args.campaign {
            Schedule::Campaign {
                time_budget: args.time_budget,
                envs,
            }
        } else {
            Schedule::All
        },
        ..ReproduceOptions::new(budget)
    };
    if args.status {
        println!(
            "{}",
            probrl_experiments::reproduce::status(&args.what, &options)?
        );
        return Ok(());
    }
    if args.campaign && !args.report_only {
        probrl_experiments::campaign::refuse_debug_build(
            "build with `cargo build --release -p probrl-cli` and run target/release/probrl",
        )?;
    }
    let outcome = reproduce(&args.what, &options)?;
    eprintln!("wrote {}", outcome.report.display());
    println!("{}", outcome.headline);
    Ok(())
}
