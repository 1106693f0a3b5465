//! `probrl pg-gradient`: every estimator's policy gradient against the true one at a
//! CARSM run's fixed policy and critic (Ch. 3's claim, measured directly).

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use probrl_experiments::pg_gradient::{StudyConfig, study_run};

/// Arguments of `probrl pg-gradient`.
#[derive(Args)]
pub struct PgGradientArgs {
    /// A `probrl train carsm` run directory with one action dimension (its config.toml
    /// and checkpoint).
    run_dir: PathBuf,
    /// On-policy states at which the gradient is compared.
    #[arg(long, default_value_t = 16)]
    states: usize,
    /// Policy steps between two recorded states.
    #[arg(long, default_value_t = 7)]
    spacing: usize,
    /// Monte Carlo rollouts per (state, action) for the true Q^π.
    #[arg(long, default_value_t = 128)]
    reference_rollouts: usize,
    /// Independent replicates of every estimator.
    #[arg(long, default_value_t = 64)]
    estimates: usize,
    /// Discount γ of the returns (default: the run's).
    #[arg(long)]
    gamma: Option<f64>,
    /// The longest rollout in steps.
    #[arg(long, default_value_t = 1000)]
    horizon: usize,
    /// Seed of the states, rollouts and noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where pg-gradient.md and pg-gradient.json go (default: RUN_DIR/pg-gradient).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `probrl pg-gradient`: prints the table, then the report's path.
pub fn run(args: PgGradientArgs) -> Result<()> {
    if !args.run_dir.join("run.json").exists() {
        bail!(
            "{} is not a run directory (no run.json)",
            args.run_dir.display()
        );
    }
    let config = StudyConfig {
        states: args.states,
        spacing: args.spacing,
        reference_rollouts: args.reference_rollouts,
        estimates: args.estimates,
        gamma: args.gamma,
        horizon: args.horizon,
        seed: args.seed,
    };
    let out = args.out.unwrap_or_else(|| args.run_dir.join("pg-gradient"));
    let (path, found) = study_run(&args.run_dir, &config, &out)?;
    print!("{}", probrl_experiments::pg_gradient::table(&found));
    println!("{}", path.display());
    Ok(())
}
