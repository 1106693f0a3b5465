//! `probrl vae`: one categorical-VAE run on binarised MNIST (§2.4.2).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use probrl_experiments::vae::{KlMode, RunOptions, VaeConfig, VaeEstimator, train_vae};

/// What `probrl vae` and `probrl scn` share: the epoch loop's run settings.
#[derive(Args)]
pub struct RunArgs {
    /// Training epochs (the paper: 1,000 for the VAEs, 2,000 for the network).
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Seed of initialisation, shuffling and every sample.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Directory with the four MNIST idx(.gz) files (default: $PROBRL_DATA_DIR).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Run directory (default: runs/vae-ESTIMATOR-lLAYERS-seedSEED or
    /// runs/scn-ESTIMATOR-seedSEED).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in --out from its checkpoint (--epochs may be raised).
    #[arg(long)]
    resume: bool,
    /// Only the first N images of every split (smoke runs).
    #[arg(long)]
    subset: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl RunArgs {
    /// The loop's options for `config`, with `default_out` when --out is absent.
    fn options<C>(self, config: C, default_out: String) -> RunOptions<C> {
        RunOptions {
            config,
            data_dir: self.data_dir,
            out: self.out.unwrap_or_else(|| PathBuf::from(default_out)),
            resume: self.resume,
            quiet: self.quiet,
            subset: self.subset,
        }
    }
}

/// Arguments of `probrl vae`.
#[derive(Args)]
pub struct VaeArgs {
    /// Encoder gradient estimator: reinforce, rloo, relax, st-gumbel-softmax,
    /// gumbel-softmax, ar, ars, arsm, reinmax, gumbel-rao (two layers: arsm,
    /// st-gumbel-softmax).
    #[arg(long)]
    estimator: String,
    /// Stochastic layers: 1 or 2.
    #[arg(long, default_value_t = 1)]
    layers: usize,
    /// Adam's learning rate (the paper picks from 5e-4, 1e-4, 5e-5 on validation).
    #[arg(long, default_value_t = 5e-4)]
    lr: f64,
    /// KL term of the score-function estimators: sampled (the authors' ARSM code) or
    /// analytic.
    #[arg(long, default_value = "sampled")]
    kl: String,
    /// Mini-batch size.
    #[arg(long, default_value_t = 200)]
    batch_size: usize,
    /// Draws per data point for RLOO.
    #[arg(long, default_value_t = 2)]
    rloo_samples: usize,
    /// Relaxed samples per data point for gumbel-softmax, st-gumbel-softmax, reinmax and
    /// gumbel-rao (their gradients averaged; §2.4.2's GS-25 is 25).
    #[arg(long, default_value_t = 1)]
    gumbel_samples: usize,
    /// Conditional Gumbel draws per hard sample for gumbel-rao.
    #[arg(long, default_value_t = 10)]
    rao_samples: usize,
    #[command(flatten)]
    run: RunArgs,
}

/// Runs `probrl vae`; the last stdout line is the summary as one JSON object.
pub fn run(args: VaeArgs) -> Result<()> {
    let estimator = VaeEstimator::from_name(&args.estimator)?;
    let mut config = VaeConfig::paper(estimator, args.layers);
    config.epochs = args.run.epochs;
    config.seed = args.run.seed;
    config.learning_rate = args.lr;
    config.batch_size = args.batch_size;
    config.rloo_samples = args.rloo_samples;
    config.gumbel_samples = args.gumbel_samples;
    config.rao_samples = args.rao_samples;
    config.kl = match args.kl.as_str() {
        "sampled" => KlMode::Sampled,
        "analytic" => KlMode::Analytic,
        other => anyhow::bail!("unknown --kl `{other}`; known: sampled, analytic"),
    };
    config.check()?;
    let default_out = format!(
        "runs/vae-{}-l{}-seed{}",
        estimator.name(),
        args.layers,
        config.seed
    );
    let summary = train_vae(&args.run.options(config, default_out))?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// `probrl data …`: datasets.
#[derive(clap::Subcommand)]
pub enum DataCommand {
    /// Download the four MNIST idx files from the standard mirrors into --dir and
    /// verify their MD5 (files already there and verified are kept).
    Mnist {
        /// Target directory (then use it as --data-dir or PROBRL_DATA_DIR).
        #[arg(long)]
        dir: PathBuf,
    },
}

/// Runs `probrl data`; prints one JSON object per file.
pub fn data(command: DataCommand) -> Result<()> {
    match command {
        DataCommand::Mnist { dir } => {
            for status in probrl_experiments::mnist_download::download(&dir)? {
                println!("{}", serde_json::to_string(&status)?);
            }
            probrl_experiments::mnist::load(&dir)?;
            Ok(())
        }
    }
}

/// Arguments of `probrl scn`.
#[derive(Args)]
pub struct ScnArgs {
    /// Gradient estimator: arsm, st, st-gumbel-softmax, gumbel-softmax, reinmax,
    /// gumbel-rao, muprop.
    #[arg(long)]
    estimator: String,
    /// Adam's learning rate (the paper: 1e-4).
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    /// Samples of eq. 2.16 for the final validation and test NLL.
    #[arg(long, default_value_t = 1000)]
    eval_samples: usize,
    /// Conditional Gumbel draws per hard sample for gumbel-rao.
    #[arg(long, default_value_t = 10)]
    rao_samples: usize,
    #[command(flatten)]
    run: RunArgs,
}

/// Runs `probrl scn`; the last stdout line is the summary as one JSON object.
pub fn scn(args: ScnArgs) -> Result<()> {
    use probrl_experiments::scn::{ScnConfig, ScnEstimator, train_scn};
    let estimator = ScnEstimator::from_name(&args.estimator)?;
    let mut config = ScnConfig::paper(estimator);
    config.epochs = args.run.epochs;
    config.seed = args.run.seed;
    config.learning_rate = args.lr;
    config.eval_samples = args.eval_samples;
    config.rao_samples = args.rao_samples;
    config.check()?;
    let default_out = format!("runs/scn-{}-seed{}", estimator.name(), config.seed);
    let summary = train_scn(&args.run.options(config, default_out))?;
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

/// Arguments of `probrl vae-variance`.
#[derive(Args)]
pub struct VaeVarianceArgs {
    /// A `probrl vae` run directory (its config.toml and checkpoint).
    run_dir: PathBuf,
    /// Gradient draws per estimator at the checkpoint's parameters.
    #[arg(long, default_value_t = 100)]
    draws: usize,
    /// Comma-separated estimators (default: every one the run's layers allow, RELAX
    /// aside).
    #[arg(long)]
    estimators: Option<String>,
    /// Draws per data point for RLOO (default: the run's).
    #[arg(long)]
    rloo_samples: Option<usize>,
    /// Relaxed samples per data point for the Gumbel-Softmax estimators (default: 1).
    #[arg(long)]
    gumbel_samples: Option<usize>,
    /// Seed of the draws.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The snapshot kept after this epoch (snapshots/epoch-NNNNN.safetensors: epochs
    /// 1, 2, 5, 10, 20, 50, …) instead of the latest checkpoint.
    #[arg(long)]
    epoch: Option<u64>,
    /// Directory with the MNIST files (default: $PROBRL_DATA_DIR).
    #[arg(long)]
    data_dir: Option<PathBuf>,
}

/// Runs `probrl vae-variance`: a table, then the rows as one JSON object.
pub fn variance(args: VaeVarianceArgs) -> Result<()> {
    use probrl_experiments::vae::variance::fixed_parameter_variance;
    let estimators = args
        .estimators
        .as_deref()
        .map(|list| {
            list.split(',')
                .map(|s| VaeEstimator::from_name(s.trim()))
                .collect::<Result<Vec<_>, _>>()
        })
        .transpose()?;
    let snapshot = args
        .epoch
        .map(|e| probrl_run::run_dir::snapshot_path(&args.run_dir, e));
    if let Some(path) = &snapshot
        && !path.exists()
    {
        let kept: Vec<String> = probrl_run::run_dir::snapshots(&args.run_dir)
            .into_iter()
            .map(|(e, _)| e.to_string())
            .collect();
        anyhow::bail!(
            "{} has no snapshot after epoch {}; kept: {}",
            args.run_dir.display(),
            args.epoch.unwrap_or_default(),
            if kept.is_empty() {
                "none".to_string()
            } else {
                kept.join(", ")
            }
        );
    }
    let (config, rows) = fixed_parameter_variance(
        &args.run_dir,
        snapshot.as_deref(),
        estimators.as_deref(),
        args.draws,
        args.seed,
        args.data_dir.as_deref(),
        |c| {
            if let Some(n) = args.rloo_samples {
                c.rloo_samples = n;
            }
            if let Some(n) = args.gumbel_samples
                && c.layers == 1
                && matches!(
                    c.estimator,
                    VaeEstimator::GumbelSoftmax | VaeEstimator::StGumbelSoftmax
                )
            {
                c.gumbel_samples = n;
            }
        },
    )?;
    println!(
        "{} draws at the {} of {} (trained with {}, {} layer(s)), one batch of {}:",
        args.draws,
        args.epoch
            .map_or("latest checkpoint".to_string(), |e| format!(
                "epoch-{e} snapshot"
            )),
        args.run_dir.display(),
        config.estimator.name(),
        config.layers,
        config.batch_size
    );
    println!(
        "{:<20} {:>14} {:>12} {:>16}",
        "estimator", "ln variance", "ln signal", "decoder rows/pt"
    );
    for r in &rows {
        println!(
            "{:<20} {:>14.3} {:>12.3} {:>16.1}",
            r.estimator, r.log_variance, r.log_signal, r.decoder_rows_per_point
        );
    }
    println!(
        "{}",
        serde_json::json!({ "run": args.run_dir.display().to_string(), "draws": args.draws, "rows": rows })
    );
    Ok(())
}
