//! `probrl`: ARSM-family gradient estimators and the dissertation's experiments from the
//! command line. Every command checks its input and exits non-zero with a message on
//! bad input; `--json` makes the last stdout line one JSON object.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Args, CommandFactory, FromArgMatches, Parser, Subcommand};
use probrl_estimators::{EstimatorKind, EstimatorOptions};
use probrl_experiments::{bench, grad, toy};
use serde_json::json;

mod docs_cmd;
mod env_cmd;
mod eval_cmd;
mod pg_cmd;
mod train_cmd;
mod vae_cmd;

#[derive(Parser)]
#[command(
    name = "probrl",
    version,
    about = "Deep probabilistic models for deep RL: ARSM gradients and the dissertation's experiments"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// The memory a run may use (512M, 4G, …; default: what the machine has
    /// available): a config whose networks, batches or buffers would need more is
    /// refused before anything is allocated.
    #[arg(long, global = true, value_name = "SIZE", value_parser = probrl_run::memory::parse_size)]
    max_memory: Option<u64>,
}

#[derive(Subcommand)]
enum Command {
    /// Monte Carlo mean and variance of one estimator of ∇ E[f(z)], z ~ Cat(softmax(logits)).
    Grad(GradArgs),
    /// The toy problem of Fig 2.1: maximise E[0.5 + z/(C·R)] by gradient ascent.
    Toy(ToyArgs),
    /// Seconds per ARSM toy iteration, fast swap step against the naive O(C²) one.
    Bench(BenchArgs),
    /// Seconds per CARSM update (Ch. 3) on synthetic data of a task's shapes.
    BenchCarsm(BenchCarsmArgs),
    /// Environments: list, replay, rollout, bench.
    #[command(subcommand)]
    Env(env_cmd::EnvCommand),
    /// Train an agent on an environment (`probrl train --help` lists the algorithms).
    Train(train_cmd::TrainArgs),
    /// Load a trained agent from its run directory and play evaluation episodes.
    Eval(eval_cmd::EvalArgs),
    /// Learning and variance curves (Fig 2.3 style) from run directories.
    Plot(train_cmd::PlotArgs),
    /// Train a categorical VAE on binarised MNIST with one estimator (Table 2.1).
    Vae(vae_cmd::VaeArgs),
    /// Train the stochastic categorical network x_u → x_l on MNIST (Table 2.2).
    Scn(vae_cmd::ScnArgs),
    /// Every estimator's encoder-gradient variance and signal at a VAE checkpoint's
    /// fixed parameters (a companion to Fig A.3).
    VaeVariance(vae_cmd::VaeVarianceArgs),
    /// Every estimator's policy gradient against the true one at a CARSM run's fixed
    /// policy and critic (Ch. 3): cosine, relative MSE, variance, bias.
    PgGradient(pg_cmd::PgGradientArgs),
    /// Datasets: download and verify MNIST.
    #[command(subcommand)]
    Data(vae_cmd::DataCommand),
    /// Run a dissertation result end to end (`probrl reproduce --help` lists the targets).
    Reproduce(train_cmd::ReproduceArgs),
    /// The book's generated pages (the algorithms' parameter tables).
    #[command(subcommand)]
    Docs(docs_cmd::DocsCommand),
}

/// Estimator settings shared by `grad` and `toy`.
#[derive(Args)]
struct EstimatorSettings {
    /// Gumbel-Softmax temperature (the authors used 0.2 on the toy).
    #[arg(long, default_value_t = 0.2, allow_hyphen_values = true)]
    temperature: f64,
    /// Samples per RLOO estimate (at least 2).
    #[arg(long, default_value_t = 2)]
    rloo_samples: usize,
}

impl EstimatorSettings {
    fn options(&self) -> Result<EstimatorOptions> {
        if !(self.temperature.is_finite() && self.temperature > 0.0) {
            bail!(
                "--temperature must be a positive number, got {}",
                self.temperature
            );
        }
        if self.rloo_samples < 2 {
            bail!("--rloo-samples must be at least 2");
        }
        Ok(EstimatorOptions {
            temperature: self.temperature,
            rloo_samples: self.rloo_samples,
        })
    }
}

#[derive(Args)]
struct GradArgs {
    /// Estimator: true, reinforce, rloo, ar, ars, arsm, gumbel-softmax, st-gumbel-softmax, relax.
    #[arg(long)]
    estimator: String,
    /// Comma-separated logits φ (C ≥ 2 values).
    #[arg(long, allow_hyphen_values = true)]
    logits: String,
    /// Comma-separated rewards f(1), …, f(C).
    #[arg(long, allow_hyphen_values = true)]
    rewards: String,
    /// Monte Carlo samples.
    #[arg(long, default_value_t = 10_000)]
    samples: usize,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    settings: EstimatorSettings,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct ToyArgs {
    /// Estimator name, a comma-separated list, or `all`.
    #[arg(long, default_value = "arsm")]
    estimator: String,
    /// Number of categories C.
    #[arg(long, default_value_t = 30)]
    categories: usize,
    /// Difficulty R in f(z) = 0.5 + z/(C·R).
    #[arg(long, default_value_t = 30.0, allow_hyphen_values = true)]
    r: f64,
    /// Gradient steps.
    #[arg(long, default_value_t = 5000)]
    iters: usize,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Step size of gradient ascent.
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    lr: f64,
    /// Directory for toy.csv, variance.csv, toy.png and toy.svg.
    #[arg(long, default_value = "runs/toy")]
    out: PathBuf,
    /// Measure gradient variance every this many iterations (0: never).
    #[arg(long, default_value_t = 100)]
    variance_every: usize,
    /// Fresh samples per variance measurement.
    #[arg(long, default_value_t = 100)]
    variance_samples: usize,
    #[command(flatten)]
    settings: EstimatorSettings,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct BenchArgs {
    /// Comma-separated category counts.
    #[arg(long, default_value = "30,1000,10000,100000")]
    categories: String,
    /// Wall-time budget per measurement, seconds.
    #[arg(long, default_value_t = 1.0)]
    secs: f64,
    /// Skip the naive O(C²) path above this C.
    #[arg(long, default_value_t = 100_000)]
    naive_max_categories: usize,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct BenchCarsmArgs {
    /// Observation dimension (HalfCheetah: 17, CartPole: 4).
    #[arg(long, default_value_t = 17)]
    obs_dim: usize,
    /// Action dimensions K (HalfCheetah: 6, CartPole: 1).
    #[arg(long, default_value_t = 6)]
    dims: usize,
    /// Categories per dimension C.
    #[arg(long, default_value_t = 11)]
    categories: usize,
    /// Steps per update T.
    #[arg(long, default_value_t = 2048)]
    steps: usize,
    /// Episode length (a time limit cuts episodes).
    #[arg(long, default_value_t = 1000)]
    episode_len: usize,
    /// Timed updates (after one untimed).
    #[arg(long, default_value_t = 3)]
    updates: usize,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn bench_carsm_command(args: BenchCarsmArgs) -> Result<()> {
    if args.dims == 0
        || args.categories < 2
        || args.steps == 0
        || args.updates == 0
        || args.episode_len == 0
    {
        bail!(
            "--dims, --steps, --updates and --episode-len must be positive and --categories at least 2"
        );
    }
    let result =
        probrl_experiments::bench_carsm::run(&probrl_experiments::bench_carsm::CarsmBenchConfig {
            obs_dim: args.obs_dim,
            dims: args.dims,
            categories: args.categories,
            steps: args.steps,
            episode_len: args.episode_len,
            updates: args.updates,
            seed: args.seed,
        })?;
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}

fn parse_list<T: std::str::FromStr>(what: &str, text: &str) -> Result<Vec<T>>
where
    T::Err: std::fmt::Display,
{
    text.split(',')
        .map(|s| s.trim())
        .filter(|s| !s.is_empty())
        .enumerate()
        .map(|(i, s)| {
            s.parse::<T>()
                .map_err(|e| anyhow::anyhow!("{what}: item {} `{s}`: {e}", i + 1))
        })
        .collect()
}

fn parse_finite(what: &str, text: &str) -> Result<Vec<f64>> {
    let values: Vec<f64> = parse_list(what, text)?;
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        bail!(
            "{what}: item {} is {}, values must be finite",
            i + 1,
            values[i]
        );
    }
    Ok(values)
}

fn parse_estimators(text: &str) -> Result<Vec<EstimatorKind>> {
    if text == "all" {
        return Ok(EstimatorKind::ALL.to_vec());
    }
    let kinds: Vec<EstimatorKind> = parse_list("--estimator", text)?;
    if kinds.is_empty() {
        bail!("--estimator is empty");
    }
    Ok(kinds)
}

fn grad_command(args: GradArgs) -> Result<()> {
    let kind: EstimatorKind = args.estimator.parse()?;
    let logits = parse_finite("--logits", &args.logits)?;
    let rewards = parse_finite("--rewards", &args.rewards)?;
    if logits.len() < 2 {
        bail!("--logits needs at least 2 categories, got {}", logits.len());
    }
    if logits.len() != rewards.len() {
        bail!(
            "--logits has {} values but --rewards has {}",
            logits.len(),
            rewards.len()
        );
    }
    if args.samples == 0 {
        bail!("--samples must be at least 1");
    }
    let report = grad::monte_carlo(
        kind,
        &logits,
        &rewards,
        args.samples,
        args.seed,
        args.settings.options()?,
    )?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "estimator {} with {} samples (seed {})",
            report.estimator, report.samples, report.seed
        );
        println!(
            "{:>4} {:>14} {:>14} {:>14} {:>12}",
            "c", "mean", "true", "variance", "std.err"
        );
        for c in 0..logits.len() {
            println!(
                "{:>4} {:>14.6e} {:>14.6e} {:>14.6e} {:>12.3e}",
                c + 1,
                report.mean[c],
                report.r#true[c],
                report.variance[c],
                report.standard_error[c]
            );
        }
        println!(
            "largest |mean - true| = {:.2} standard errors",
            report.max_abs_z
        );
    }
    Ok(())
}

fn toy_command(args: ToyArgs) -> Result<()> {
    let config = toy::ToyConfig {
        estimators: parse_estimators(&args.estimator)?,
        categories: args.categories,
        r: args.r,
        iters: args.iters,
        seed: args.seed,
        learning_rate: args.lr,
        options: args.settings.options()?,
        variance_every: args.variance_every,
        variance_samples: args.variance_samples,
    };
    config.validate()?;
    let runs = toy::run(&config)?;
    let outputs = toy::write_outputs(&config, &runs, &args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let optimum = 0.5 + 1.0 / config.r;
    if !args.json {
        println!(
            "toy C={} R={} iters={} seed={} (optimum {optimum:.4})",
            config.categories, config.r, config.iters, config.seed
        );
        for run in &runs {
            println!(
                "  {:<18} final E[f] {:.5}  {:.3e} s/iter  {:.1} reward calls/iter",
                run.estimator,
                run.final_expected_reward(),
                run.secs_per_iter,
                run.mean_evaluations
            );
        }
        println!(
            "wrote {}, {}, {}",
            outputs.trace_csv.display(),
            outputs.variance_csv.display(),
            outputs.plot_png.display()
        );
    } else {
        let per: Vec<_> = runs
            .iter()
            .map(|r| {
                json!({
                    "estimator": r.estimator,
                    "final_expected_reward": r.final_expected_reward(),
                    "secs_per_iter": r.secs_per_iter,
                    "mean_evaluations": r.mean_evaluations,
                    "final_prob_last": r.prob_last.last(),
                })
            })
            .collect();
        let first = &runs[0];
        let summary = json!({
            "estimator": if runs.len() == 1 { first.estimator.clone() } else { args.estimator.clone() },
            "final_expected_reward": first.final_expected_reward(),
            "secs_per_iter": first.secs_per_iter,
            "iters": config.iters,
            "categories": config.categories,
            "r": config.r,
            "seed": config.seed,
            "optimum": optimum,
            "runs": per,
            "outputs": outputs,
        });
        println!("{summary}");
    }
    Ok(())
}

fn bench_command(args: BenchArgs) -> Result<()> {
    if !(args.secs.is_finite() && args.secs > 0.0) {
        bail!("--secs must be positive");
    }
    let config = bench::BenchConfig {
        categories: parse_list("--categories", &args.categories)?,
        secs: args.secs,
        naive_max_categories: args.naive_max_categories,
        seed: args.seed,
    };
    if config.categories.is_empty() {
        bail!("--categories is empty");
    }
    let rows = bench::run(&config)?;
    print!("{}", bench::markdown(&rows));
    if args.json {
        println!("{}", json!({ "rows": rows }));
    }
    Ok(())
}

/// `e` and its causes, `: `-joined, each cause left out where the message before it
/// already ends with it (an error that displays its source as well as holding it).
fn error_message(e: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if message.is_empty() {
            message = text;
        } else if !message.ends_with(&text) {
            message = format!("{message}: {text}");
        }
    }
    message
}

fn main() -> ExitCode {
    // The lists in `train --help` and `reproduce --help` come from the registries.
    let command = Cli::command()
        .mut_subcommand("train", |c| c.after_help(train_cmd::algorithms_help()))
        .mut_subcommand("reproduce", |c| c.after_help(train_cmd::targets_help()));
    let cli = match Cli::from_arg_matches(&command.get_matches()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    // A bad PROBRL_SIMD is refused before any work (the kernels would ignore it).
    if let Err(e) = probrl_nn::simd::cap_from_env() {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    if let Some(bytes) = cli.max_memory {
        probrl_run::memory::set_limit(bytes);
    }
    // SIGINT / SIGTERM: finish the step, checkpoint, exit 130 / 143 (a second: at once).
    if let Err(e) = probrl_run::stop::install() {
        eprintln!("warning: {e}; a signal will end runs without a checkpoint");
    }
    let result = match cli.command {
        Command::Grad(args) => grad_command(args),
        Command::Toy(args) => toy_command(args),
        Command::Bench(args) => bench_command(args),
        Command::BenchCarsm(args) => bench_carsm_command(args),
        Command::Env(command) => env_cmd::run(command),
        Command::Train(args) => train_cmd::run(args),
        Command::Vae(args) => vae_cmd::run(args),
        Command::Data(command) => vae_cmd::data(command),
        Command::Scn(args) => vae_cmd::scn(args),
        Command::VaeVariance(args) => vae_cmd::variance(args),
        Command::PgGradient(args) => pg_cmd::run(args),
        Command::Eval(args) => eval_cmd::run(args),
        Command::Plot(args) => train_cmd::plot(args),
        Command::Reproduce(args) => train_cmd::reproduce(args),
        Command::Docs(command) => docs_cmd::run(command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => match probrl_run::stop::requested() {
            // The run stopped at a signal with its checkpoint written.
            Some(signal) => {
                eprintln!("{}", error_message(&e));
                ExitCode::from(probrl_run::stop::exit_status(signal) as u8)
            }
            None => {
                eprintln!("error: {}", error_message(&e));
                ExitCode::FAILURE
            }
        },
    }
}
