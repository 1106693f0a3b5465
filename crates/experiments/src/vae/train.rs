//! The VAE training loop on the shared run infrastructure: one metrics row per epoch
//! (Fig 2.2, A.3, A.4b, A.5), TensorBoard scalars, an atomic checkpoint per epoch and
//! `--resume`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use probrl_agents::checkpoint::Checkpoint;
use probrl_agents::metrics::GradientVariance;
use probrl_agents::run_dir::{self, RunDir};
use probrl_estimators::Rng;
use probrl_nn::{FlatOptimizer, FlatOptimizerKind};
use serde::Serialize;

use super::{CategoricalVae, VaeConfig};
use crate::ExperimentError;
use crate::mnist::{self, PIXELS, Split};

/// How to run [`train_vae`].
#[derive(Clone, Debug)]
pub struct VaeOptions {
    /// The model, estimator and optimisation settings.
    pub config: VaeConfig,
    /// MNIST directory (else `PROBRL_DATA_DIR`).
    pub data_dir: Option<PathBuf>,
    /// The run directory.
    pub out: PathBuf,
    /// Continue the run in `out` from its checkpoint (`config.epochs` may be raised).
    pub resume: bool,
    /// No progress output on stderr.
    pub quiet: bool,
    /// Use only the first `n` images of every split (tests and smoke runs).
    pub subset: Option<usize>,
}

/// One epoch's row of `metrics.csv`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpochRecord {
    /// Epochs completed.
    pub epoch: u64,
    /// Optimisation steps completed.
    pub step: u64,
    /// Mean −ELBO of the epoch's training batches, as they were trained on.
    pub train_neg_elbo: f64,
    /// Single-sample −ELBO averaged over the validation split.
    pub valid_neg_elbo: f64,
    /// Single-sample −ELBO averaged over the test split.
    pub test_neg_elbo: f64,
    /// Fig A.3: mean log variance of the encoder gradient at the epoch's end.
    pub encoder_grad_log_variance: f64,
    /// Fig A.4b: mean entropy of q per categorical variable.
    pub entropy: f64,
    /// Fig A.4b: ARSM's pseudo-action proportion (NaN for other estimators).
    pub pseudo_action_proportion: f64,
    /// Decoder rows per batch (true samples + unique pseudo vectors).
    pub decoded_rows_per_batch: f64,
    /// Pseudo vectors per batch before deduplication (ARSM).
    pub pseudo_before_dedup_per_batch: f64,
    /// Gumbel-Softmax temperature at the epoch's end.
    pub temperature: f64,
}

impl EpochRecord {
    const COLUMNS: [&'static str; 11] = [
        "epoch",
        "step",
        "train_neg_elbo",
        "valid_neg_elbo",
        "test_neg_elbo",
        "encoder_grad_log_variance",
        "entropy",
        "pseudo_action_proportion",
        "decoded_rows_per_batch",
        "pseudo_before_dedup_per_batch",
        "temperature",
    ];
    const TAGS: [&'static str; 11] = [
        "charts/epoch",
        "charts/step",
        "losses/train_neg_elbo",
        "losses/valid_neg_elbo",
        "losses/test_neg_elbo",
        "charts/encoder_grad_log_variance",
        "charts/entropy",
        "charts/pseudo_action_proportion",
        "charts/decoded_rows_per_batch",
        "charts/pseudo_before_dedup_per_batch",
        "charts/temperature",
    ];

    fn values(&self) -> Vec<f64> {
        vec![
            self.epoch as f64,
            self.step as f64,
            self.train_neg_elbo,
            self.valid_neg_elbo,
            self.test_neg_elbo,
            self.encoder_grad_log_variance,
            self.entropy,
            self.pseudo_action_proportion,
            self.decoded_rows_per_batch,
            self.pseudo_before_dedup_per_batch,
            self.temperature,
        ]
    }
}

/// The outcome of a run; the CLI prints it as its last stdout line.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VaeSummary {
    /// Estimator name.
    pub estimator: String,
    /// Stochastic layers.
    pub layers: usize,
    /// Epochs trained.
    pub epochs: u64,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// The run's seed.
    pub seed: u64,
    /// Single-sample −ELBO over the whole training split after training (nats).
    pub train_neg_elbo: f64,
    /// … over the validation split.
    pub valid_neg_elbo: f64,
    /// … over the test split.
    pub test_neg_elbo: f64,
    /// Decoder rows per batch in the first and the last epoch of this session.
    pub decoded_rows_per_batch: [f64; 2],
    /// Wall-clock seconds of this session's training.
    pub wall_secs: f64,
    /// Of which in optimisation steps (no evaluation, checkpoints or data loading).
    pub train_secs: f64,
    /// The run directory.
    pub run_dir: String,
}

/// The three splits as `f32` pixel rows.
struct Data {
    train: Vec<f32>,
    valid: Vec<f32>,
    test: Vec<f32>,
}

fn to_f32(split: &Split, limit: Option<usize>) -> Vec<f32> {
    let n = limit.map_or(split.len(), |l| l.min(split.len()));
    split.images[..n * PIXELS]
        .iter()
        .map(|&p| p as f32)
        .collect()
}

/// Mixes counters into one stream id.
fn stream_id(parts: &[u64]) -> u64 {
    parts.iter().fold(0x9E37_79B9_7F4A_7C15u64, |h, &p| {
        (h ^ p).wrapping_mul(0xBF58_476D_1CE4_E5B9).rotate_left(29)
    })
}

/// Mean single-sample −ELBO of a split, from the evaluation stream of `epoch`.
fn evaluate(model: &CategoricalVae, images: &[f32], seed: u64, epoch: u64, split: u64) -> f64 {
    let rng_seed = Rng::stream(seed, stream_id(&[2, epoch, split])).next_u64();
    let values = model.neg_elbo(images, rng_seed);
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

/// The training state that a checkpoint holds.
struct State {
    model: CategoricalVae,
    optimizers: Vec<FlatOptimizer>,
    variance: GradientVariance,
    epoch: u64,
    step: u64,
}

impl State {
    fn new(config: &VaeConfig) -> Self {
        let mut rng = Rng::stream(config.seed, stream_id(&[0]));
        let model = CategoricalVae::new(config, &mut rng);
        let optimizers = model
            .networks()
            .iter()
            .map(|(_, net)| {
                FlatOptimizer::new(
                    FlatOptimizerKind::ADAM,
                    config.learning_rate as f32,
                    None,
                    net.params().len(),
                )
            })
            .collect();
        Self {
            model,
            optimizers,
            variance: GradientVariance::new(config.variance_decay),
            epoch: 0,
            step: 0,
        }
    }

    fn save(&self, path: &Path) -> Result<(), ExperimentError> {
        let mut ckpt = Checkpoint::default();
        for ((name, net), opt) in self.model.networks().iter().zip(&self.optimizers) {
            ckpt.put_tensor(&format!("{name}.params"), net.params());
            let (steps, first, second) = opt.state();
            ckpt.put_tensor(&format!("{name}.adam.first"), first);
            ckpt.put_tensor(&format!("{name}.adam.second"), second);
            ckpt.put_u64(&format!("{name}.adam.steps"), steps);
        }
        self.variance.save("encoder_variance", &mut ckpt);
        ckpt.put_u64("epoch", self.epoch);
        ckpt.put_u64("step", self.step);
        Ok(ckpt.save_atomic(path)?)
    }

    fn load(config: &VaeConfig, path: &Path) -> Result<Self, ExperimentError> {
        let ckpt = Checkpoint::load(path)?;
        let mut state = Self::new(config);
        let names: Vec<&str> = state.model.networks().iter().map(|(n, _)| *n).collect();
        for ((name, net), opt) in names
            .iter()
            .zip(state.model.networks_mut())
            .zip(&mut state.optimizers)
        {
            let bad = |m: String| ExperimentError::Config(format!("{}: {m}", path.display()));
            net.set_params(ckpt.tensor(&format!("{name}.params"))?)
                .map_err(bad)?;
            opt.set_state(
                ckpt.u64(&format!("{name}.adam.steps"))?,
                ckpt.tensor(&format!("{name}.adam.first"))?,
                ckpt.tensor(&format!("{name}.adam.second"))?,
            )
            .map_err(bad)?;
        }
        state.variance.load("encoder_variance", &ckpt)?;
        state.epoch = ckpt.u64("epoch")?;
        state.step = ckpt.u64("step")?;
        Ok(state)
    }
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::Config(format!("{}: {e}", path.display()))
}

/// Trains a categorical VAE, writing `config.toml`, `run.json`, `metrics.csv`,
/// `timing.csv`, TensorBoard events and `checkpoint.safetensors` into `opts.out`.
pub fn train_vae(opts: &VaeOptions) -> Result<VaeSummary, ExperimentError> {
    let config = if opts.resume {
        let path = opts.out.join(run_dir::CONFIG);
        let text = std::fs::read_to_string(&path).map_err(|e| io_error(&path, e))?;
        let mut saved: VaeConfig = toml::from_str(&text).map_err(|e| io_error(&path, e))?;
        saved.epochs = saved.epochs.max(opts.config.epochs);
        saved
    } else {
        opts.config.clone()
    };
    config.check()?;
    let dir = mnist::data_dir(opts.data_dir.as_deref())?;
    let mnist = mnist::load(&dir)?;
    let data = Data {
        train: to_f32(&mnist.train, opts.subset),
        valid: to_f32(&mnist.valid, opts.subset),
        test: to_f32(&mnist.test, opts.subset),
    };
    let n_train = data.train.len() / PIXELS;
    let batches = n_train / config.batch_size;
    if batches == 0 {
        return Err(ExperimentError::Config(format!(
            "{n_train} training images do not fill one batch of {}",
            config.batch_size
        )));
    }
    let columns: Vec<String> = EpochRecord::COLUMNS.iter().map(|s| s.to_string()).collect();
    let tags: Vec<String> = EpochRecord::TAGS.iter().map(|s| s.to_string()).collect();
    let checkpoint_path = opts.out.join(run_dir::CHECKPOINT);
    let (mut state, mut run) = if opts.resume {
        let state = State::load(&config, &checkpoint_path)?;
        let run = RunDir::resume(&opts.out, state.epoch)?;
        (state, run)
    } else {
        let run_json = serde_json::json!({
            "kind": "vae",
            "algo": config.estimator.name(),
            "env": format!("binarized-MNIST, {} layer(s)", config.layers),
            "estimator": config.estimator.name(),
            "layers": config.layers,
            "seed": config.seed,
        });
        let config_toml = toml::to_string(&config)
            .map_err(|e| ExperimentError::Config(format!("config: {e}")))?;
        let run = RunDir::create(&opts.out, &run_json.to_string(), &config_toml, &columns)?;
        let state = State::new(&config);
        state.save(&checkpoint_path)?;
        (state, run)
    };

    let bar = if opts.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let total = (config.epochs as u64).saturating_sub(state.epoch) * batches as u64;
        indicatif::ProgressBar::new(total).with_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{elapsed_precise}] {wide_bar} epoch {msg} ({eta} left)",
            )
            .expect("valid template"),
        )
    };
    bar.set_prefix(format!(
        "vae {} ×{}",
        config.estimator.name(),
        config.layers
    ));
    let started = Instant::now();
    let mut rows_first_last = [f64::NAN; 2];
    let mut batch = vec![0.0f32; config.batch_size * PIXELS];
    let mut train_secs = 0.0;
    while state.epoch < config.epochs as u64 {
        let epoch_start = Instant::now();
        let mut order: Vec<usize> = (0..n_train).collect();
        Rng::stream(config.seed, stream_id(&[1, state.epoch])).shuffle(&mut order);
        let (mut elbo_sum, mut entropy_sum, mut proportion_sum) = (0.0, 0.0, 0.0);
        let (mut rows_sum, mut before_sum) = (0.0, 0.0);
        let steps_start = Instant::now();
        for b in 0..batches {
            for (slot, &i) in order[b * config.batch_size..(b + 1) * config.batch_size]
                .iter()
                .enumerate()
            {
                batch[slot * PIXELS..(slot + 1) * PIXELS]
                    .copy_from_slice(&data.train[i * PIXELS..(i + 1) * PIXELS]);
            }
            let step_seed = Rng::stream(config.seed, stream_id(&[3, state.step])).next_u64();
            let mut step = state
                .model
                .gradients(&config, &batch, state.step, step_seed)?;
            if let Some(bad) = step
                .grads
                .iter()
                .position(|g| g.iter().any(|v| !v.is_finite()))
            {
                return Err(probrl_agents::TrainError::NonFinite(format!(
                    "gradient of {} at epoch {} step {}",
                    state.model.networks()[bad].0,
                    state.epoch,
                    state.step
                ))
                .into());
            }
            state.variance.accumulate(&step.grads[0]);
            for ((net, opt), grad) in state
                .model
                .networks_mut()
                .into_iter()
                .zip(&mut state.optimizers)
                .zip(&mut step.grads)
            {
                opt.step(net.params_mut(), grad);
            }
            state.step += 1;
            elbo_sum += step.stats.neg_elbo;
            entropy_sum += step.stats.entropy;
            proportion_sum += step.stats.pseudo_action_proportion;
            rows_sum += step.stats.decoded_rows as f64;
            before_sum += step.stats.pseudo_before_dedup as f64;
            bar.inc(1);
        }
        train_secs += steps_start.elapsed().as_secs_f64();
        state.epoch += 1;
        let nb = batches as f64;
        let record = EpochRecord {
            epoch: state.epoch,
            step: state.step,
            train_neg_elbo: elbo_sum / nb,
            valid_neg_elbo: evaluate(&state.model, &data.valid, config.seed, state.epoch, 1),
            test_neg_elbo: evaluate(&state.model, &data.test, config.seed, state.epoch, 2),
            encoder_grad_log_variance: state.variance.summary().1,
            entropy: entropy_sum / nb,
            pseudo_action_proportion: proportion_sum / nb,
            decoded_rows_per_batch: rows_sum / nb,
            pseudo_before_dedup_per_batch: before_sum / nb,
            temperature: config.temperature_at(state.step),
        };
        if !record.train_neg_elbo.is_finite() || !record.valid_neg_elbo.is_finite() {
            return Err(probrl_agents::TrainError::NonFinite(format!(
                "−ELBO at epoch {}",
                state.epoch
            ))
            .into());
        }
        if rows_first_last[0].is_nan() {
            rows_first_last[0] = record.decoded_rows_per_batch;
        }
        rows_first_last[1] = record.decoded_rows_per_batch;
        let secs = epoch_start.elapsed().as_secs_f64();
        run.log(
            state.epoch,
            &record.values(),
            &tags,
            started.elapsed().as_secs_f64(),
            (batches * config.batch_size) as f64 / secs,
        )?;
        run.flush()?;
        state.save(&checkpoint_path)?;
        bar.set_message(format!(
            "{}/{}: train {:.2} valid {:.2}",
            state.epoch, config.epochs, record.train_neg_elbo, record.valid_neg_elbo
        ));
    }
    bar.finish_and_clear();
    let wall_secs = started.elapsed().as_secs_f64();
    let last = state.epoch;
    Ok(VaeSummary {
        estimator: config.estimator.name().to_string(),
        layers: config.layers,
        epochs: last,
        learning_rate: config.learning_rate,
        seed: config.seed,
        train_neg_elbo: evaluate(&state.model, &data.train, config.seed, last, 0),
        valid_neg_elbo: evaluate(&state.model, &data.valid, config.seed, last, 1),
        test_neg_elbo: evaluate(&state.model, &data.test, config.seed, last, 2),
        decoded_rows_per_batch: rows_first_last,
        wall_secs,
        train_secs,
        run_dir: opts.out.display().to_string(),
    })
}
