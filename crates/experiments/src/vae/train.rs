//! The VAE training loop on the shared run infrastructure: one metrics row per epoch
//! (Fig 2.2, A.3, A.4b, A.5), TensorBoard scalars, an atomic checkpoint per epoch and
//! `--resume`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use probrl_estimators::Rng;
use probrl_nn::{FlatOptimizer, FlatOptimizerKind};
use probrl_run::Checkpoint;
use probrl_run::metrics::GradientVariance;
use probrl_run::progress::{Progress, Reporter};
use probrl_run::run_dir::{self, RunDir};
use serde::Serialize;

use super::gradient::StepGradients;
use super::{CategoricalVae, VaeConfig};
use crate::ExperimentError;
use crate::mnist::{self, PIXELS, Split};
use probrl_nn::DenseMlp;

/// A model trained epoch by epoch on MNIST images by [`train_epochs`]: the VAEs and the
/// stochastic categorical network share one loop, run directory and checkpoint format.
pub trait EpochExperiment:
    Clone + PartialEq + Serialize + serde::de::DeserializeOwned + Send + Sync
{
    /// The networks being trained.
    type Model: Send + Sync;
    /// Names of the three per-split metrics (train, validation, test) in metrics.csv.
    const METRICS: [&'static str; 3];
    /// Rejects settings that cannot train.
    fn check(&self) -> Result<(), ExperimentError>;
    /// Estimator name.
    fn estimator_name(&self) -> &'static str;
    /// Model description for run.json and the progress bar.
    fn model_name(&self) -> String;
    /// Epochs, batch size, seed, learning rate, gradient-variance decay.
    fn schedule(&self) -> (usize, usize, u64, f64, f64);
    /// Raises the epoch count (resume).
    fn set_epochs(&mut self, epochs: usize);
    /// Gumbel-Softmax temperature at a step (NaN where unused).
    fn temperature_at(&self, step: u64) -> f64;
    /// The initial model.
    fn build(&self, rng: &mut Rng) -> Self::Model;
    /// Its networks in a fixed order; the first is the one whose gradient variance is
    /// tracked.
    fn networks<'a>(&self, model: &'a Self::Model) -> Vec<(&'static str, &'a DenseMlp)>;
    /// Mutable networks, same order.
    fn networks_mut<'a>(&self, model: &'a mut Self::Model) -> Vec<&'a mut DenseMlp>;
    /// One step's gradients on a batch of images.
    fn gradients(
        &self,
        model: &Self::Model,
        images: &[f32],
        step: u64,
        step_seed: u64,
    ) -> Result<StepGradients, ExperimentError>;
    /// Mean evaluation metric of split `split` (0 train, 1 validation, 2 test); `last`:
    /// the run's final evaluation.
    fn evaluate(
        &self,
        model: &Self::Model,
        images: &[f32],
        seed: u64,
        split: u64,
        last: bool,
    ) -> f64;
}

impl EpochExperiment for VaeConfig {
    type Model = CategoricalVae;
    const METRICS: [&'static str; 3] = ["train_neg_elbo", "valid_neg_elbo", "test_neg_elbo"];
    fn check(&self) -> Result<(), ExperimentError> {
        VaeConfig::check(self)
    }
    fn estimator_name(&self) -> &'static str {
        self.estimator.name()
    }
    fn model_name(&self) -> String {
        format!("binarized-MNIST VAE, {} layer(s)", self.layers)
    }
    fn schedule(&self) -> (usize, usize, u64, f64, f64) {
        (
            self.epochs,
            self.batch_size,
            self.seed,
            self.learning_rate,
            self.variance_decay,
        )
    }
    fn set_epochs(&mut self, epochs: usize) {
        self.epochs = epochs;
    }
    fn temperature_at(&self, step: u64) -> f64 {
        VaeConfig::temperature_at(self, step)
    }
    fn build(&self, rng: &mut Rng) -> CategoricalVae {
        CategoricalVae::new(self, rng)
    }
    fn networks<'a>(&self, model: &'a CategoricalVae) -> Vec<(&'static str, &'a DenseMlp)> {
        model.networks()
    }
    fn networks_mut<'a>(&self, model: &'a mut CategoricalVae) -> Vec<&'a mut DenseMlp> {
        model.networks_mut()
    }
    fn gradients(
        &self,
        model: &CategoricalVae,
        images: &[f32],
        step: u64,
        step_seed: u64,
    ) -> Result<StepGradients, ExperimentError> {
        model.gradients(self, images, step, step_seed)
    }
    fn evaluate(
        &self,
        model: &CategoricalVae,
        images: &[f32],
        seed: u64,
        _split: u64,
        _last: bool,
    ) -> f64 {
        let values = model.neg_elbo(images, seed);
        values.iter().sum::<f64>() / values.len().max(1) as f64
    }
}

/// How to run [`train_epochs`] ([`train_vae`], [`crate::scn::train_scn`]).
#[derive(Clone, Debug)]
pub struct RunOptions<C> {
    /// The model, estimator and optimisation settings.
    pub config: C,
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

/// [`RunOptions`] of a VAE.
pub type VaeOptions = RunOptions<VaeConfig>;

/// One epoch's row of `metrics.csv` (for the stochastic network the three split
/// metrics are its training bound and validation/test NLL, named by
/// [`EpochExperiment::METRICS`]).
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
        "",
        "",
        "",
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
        "",
        "",
        "",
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
    /// Mini-batch size.
    pub batch_size: usize,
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

/// A split's metric from the evaluation stream of `epoch`.
fn evaluate<C: EpochExperiment>(
    config: &C,
    model: &C::Model,
    images: &[f32],
    epoch: u64,
    split: u64,
    last: bool,
) -> f64 {
    let seed = config.schedule().2;
    let rng_seed = Rng::stream(seed, stream_id(&[2, epoch, split])).next_u64();
    config.evaluate(model, images, rng_seed, split, last)
}

/// The training state that a checkpoint holds.
struct State<C: EpochExperiment> {
    model: C::Model,
    optimizers: Vec<FlatOptimizer>,
    variance: GradientVariance,
    epoch: u64,
    step: u64,
}

impl<C: EpochExperiment> State<C> {
    fn new(config: &C) -> Self {
        let (_, _, seed, learning_rate, decay) = config.schedule();
        let mut rng = Rng::stream(seed, stream_id(&[0]));
        let model = config.build(&mut rng);
        let optimizers = config
            .networks(&model)
            .iter()
            .map(|(_, net)| {
                FlatOptimizer::new(
                    FlatOptimizerKind::ADAM,
                    learning_rate as f32,
                    None,
                    net.params().len(),
                )
            })
            .collect();
        Self {
            model,
            optimizers,
            variance: GradientVariance::new(decay),
            epoch: 0,
            step: 0,
        }
    }

    fn save(&self, config: &C, path: &Path) -> Result<(), ExperimentError> {
        let mut ckpt = Checkpoint::default();
        for ((name, net), opt) in config.networks(&self.model).iter().zip(&self.optimizers) {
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

    fn load(config: &C, path: &Path) -> Result<Self, ExperimentError> {
        let (ckpt, warning) = Checkpoint::load_latest(path)?;
        if let Some(warning) = warning {
            eprintln!("warning: {warning}");
        }
        let mut state = Self::new(config);
        let names: Vec<&str> = config
            .networks(&state.model)
            .iter()
            .map(|(n, _)| *n)
            .collect();
        for ((name, net), opt) in names
            .iter()
            .zip(config.networks_mut(&mut state.model))
            .zip(&mut state.optimizers)
        {
            let bad =
                |e: probrl_nn::NnError| ExperimentError::Config(format!("{}: {e}", path.display()));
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

/// What [`train_epochs`] ends with.
#[derive(Clone, Debug, PartialEq)]
pub struct RunResult {
    /// Epochs trained in all.
    pub epochs: u64,
    /// The final train / validation / test metrics.
    pub metrics: [f64; 3],
    /// Decoder rows per batch in the first and the last epoch of this session.
    pub decoded_rows_per_batch: [f64; 2],
    /// Wall-clock seconds of this session.
    pub wall_secs: f64,
    /// Of which in optimisation steps.
    pub train_secs: f64,
}

/// Trains a categorical VAE (see [`train_epochs`]).
pub fn train_vae(opts: &VaeOptions) -> Result<VaeSummary, ExperimentError> {
    let (config, result) = train_epochs(opts)?;
    Ok(VaeSummary {
        estimator: config.estimator.name().to_string(),
        layers: config.layers,
        epochs: result.epochs,
        learning_rate: config.learning_rate,
        batch_size: config.batch_size,
        seed: config.seed,
        train_neg_elbo: result.metrics[0],
        valid_neg_elbo: result.metrics[1],
        test_neg_elbo: result.metrics[2],
        decoded_rows_per_batch: result.decoded_rows_per_batch,
        wall_secs: result.wall_secs,
        train_secs: result.train_secs,
        run_dir: opts.out.display().to_string(),
    })
}

/// Whether `dir` holds a checkpointed run whose settings equal `config` but for the
/// number of epochs (which a continued run may raise): such a run is continued, or
/// only re-evaluated, instead of started again.
pub fn resumable<C: EpochExperiment>(dir: &Path, config: &C) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join(run_dir::CONFIG)) else {
        return false;
    };
    let Ok(mut saved) = toml::from_str::<C>(&text) else {
        return false;
    };
    saved.set_epochs(config.schedule().0);
    saved == *config && Checkpoint::exists(&dir.join(run_dir::CHECKPOINT))
}

/// Options for training `config` into `dir`: continuing the run there if it is
/// [`resumable`] (or only re-evaluating it, if it has every epoch), else replacing
/// whatever is there with a new run.
pub fn resume_or_replace<C: EpochExperiment>(
    config: C,
    dir: &Path,
    data_dir: Option<&Path>,
) -> Result<RunOptions<C>, ExperimentError> {
    let resume = resumable(dir, &config);
    if !resume {
        crate::remove_run_dir(dir)?;
    }
    Ok(RunOptions {
        config,
        data_dir: data_dir.map(Path::to_path_buf),
        out: dir.to_path_buf(),
        resume,
        quiet: true,
        subset: None,
    })
}

/// What a run directory holds for `config`, as a report that trains nothing reads it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stored {
    /// No run of these settings with a finished epoch.
    Nothing,
    /// A run of these settings with fewer epochs than `config` asks for.
    Unfinished,
    /// A run of these settings with every epoch.
    Finished,
}

/// Reads what `dir` holds for `config` (see [`Stored`]).
pub fn stored<C: EpochExperiment>(dir: &Path, config: &C) -> Stored {
    let done = finished_epochs(dir);
    if !resumable(dir, config) || done == 0 {
        Stored::Nothing
    } else if done < config.schedule().0 {
        Stored::Unfinished
    } else {
        Stored::Finished
    }
}

/// Epochs a run directory has finished: the rows of its `metrics.csv` (0 if none).
pub fn finished_epochs(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join(run_dir::METRICS)).map_or(0, |text| {
        text.lines().skip(1).filter(|l| !l.is_empty()).count()
    })
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::Config(format!("{}: {e}", path.display()))
}

/// Trains on MNIST epoch by epoch, writing `config.toml`, `run.json`, `metrics.csv`,
/// `timing.csv`, TensorBoard events and `checkpoint.safetensors` (atomically, after every
/// epoch) into `opts.out`; returns the settings used (a resumed run's own) and the result.
pub fn train_epochs<C: EpochExperiment>(
    opts: &RunOptions<C>,
) -> Result<(C, RunResult), ExperimentError> {
    let config = if opts.resume {
        let path = opts.out.join(run_dir::CONFIG);
        let text = std::fs::read_to_string(&path).map_err(|e| io_error(&path, e))?;
        let mut saved: C = toml::from_str(&text).map_err(|e| io_error(&path, e))?;
        let epochs = saved.schedule().0.max(opts.config.schedule().0);
        saved.set_epochs(epochs);
        saved
    } else {
        opts.config.clone()
    };
    config.check()?;
    let (epochs, batch_size, seed, _, _) = config.schedule();
    let dir = mnist::data_dir(opts.data_dir.as_deref())?;
    let mnist = mnist::load(&dir)?;
    let data = Data {
        train: to_f32(&mnist.train, opts.subset),
        valid: to_f32(&mnist.valid, opts.subset),
        test: to_f32(&mnist.test, opts.subset),
    };
    let n_train = data.train.len() / PIXELS;
    let batches = n_train / batch_size;
    if batches == 0 {
        return Err(ExperimentError::Config(format!(
            "{n_train} training images do not fill one batch of {batch_size}"
        )));
    }
    let mut columns: Vec<String> = EpochRecord::COLUMNS.iter().map(|s| s.to_string()).collect();
    let mut tags: Vec<String> = EpochRecord::TAGS.iter().map(|s| s.to_string()).collect();
    for (i, name) in C::METRICS.iter().enumerate() {
        columns[2 + i] = name.to_string();
        tags[2 + i] = format!("losses/{name}");
    }
    let checkpoint_path = opts.out.join(run_dir::CHECKPOINT);
    let (mut state, mut run) = if opts.resume {
        let state = State::<C>::load(&config, &checkpoint_path)?;
        let run = RunDir::resume(&opts.out, state.epoch)?;
        (state, run)
    } else {
        let run_json = serde_json::json!({
            "algo": config.estimator_name(),
            "env": config.model_name(),
            "seed": seed,
        });
        let config_toml = toml::to_string(&config)
            .map_err(|e| ExperimentError::Config(format!("config: {e}")))?;
        let run = RunDir::create(&opts.out, &run_json.to_string(), &config_toml, &columns)?;
        let state = State::<C>::new(&config);
        state.save(&config, &checkpoint_path)?;
        (state, run)
    };
    run.record_host(&probrl_agents::step_run::this_host(state.epoch))?;

    let mut reporter = Reporter::new(
        if opts.quiet {
            Progress::Quiet
        } else {
            Progress::Auto
        },
        format!("{} {}", config.estimator_name(), config.model_name()),
        "batches",
        epochs as u64 * batches as u64,
        state.epoch * batches as u64,
    );
    let mut last_message = String::new();
    let started = Instant::now();
    let mut rows_first_last = [f64::NAN; 2];
    let mut batch = vec![0.0f32; batch_size * PIXELS];
    let mut train_secs = 0.0;
    while state.epoch < epochs as u64 {
        let epoch_start = Instant::now();
        let mut order: Vec<usize> = (0..n_train).collect();
        Rng::stream(seed, stream_id(&[1, state.epoch])).shuffle(&mut order);
        let (mut elbo_sum, mut entropy_sum, mut proportion_sum) = (0.0, 0.0, 0.0);
        let (mut rows_sum, mut before_sum) = (0.0, 0.0);
        let steps_start = Instant::now();
        for b in 0..batches {
            for (slot, &i) in order[b * batch_size..(b + 1) * batch_size]
                .iter()
                .enumerate()
            {
                batch[slot * PIXELS..(slot + 1) * PIXELS]
                    .copy_from_slice(&data.train[i * PIXELS..(i + 1) * PIXELS]);
            }
            let step_seed = Rng::stream(seed, stream_id(&[3, state.step])).next_u64();
            let mut step = config.gradients(&state.model, &batch, state.step, step_seed)?;
            if let Some(bad) = step
                .grads
                .iter()
                .position(|g| g.iter().any(|v| !v.is_finite()))
            {
                return Err(ExperimentError::NonFinite(format!(
                    "gradient of {} at epoch {} step {}",
                    config.networks(&state.model)[bad].0,
                    state.epoch,
                    state.step
                )));
            }
            state.variance.accumulate(&step.grads[0]);
            for ((net, opt), grad) in config
                .networks_mut(&mut state.model)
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
            reporter.update(state.step, || last_message.clone());
        }
        train_secs += steps_start.elapsed().as_secs_f64();
        state.epoch += 1;
        let nb = batches as f64;
        let record = EpochRecord {
            epoch: state.epoch,
            step: state.step,
            train_neg_elbo: elbo_sum / nb,
            valid_neg_elbo: evaluate(&config, &state.model, &data.valid, state.epoch, 1, false),
            test_neg_elbo: evaluate(&config, &state.model, &data.test, state.epoch, 2, false),
            encoder_grad_log_variance: state.variance.summary().1,
            entropy: entropy_sum / nb,
            pseudo_action_proportion: proportion_sum / nb,
            decoded_rows_per_batch: rows_sum / nb,
            pseudo_before_dedup_per_batch: before_sum / nb,
            temperature: config.temperature_at(state.step),
        };
        if !record.train_neg_elbo.is_finite() || !record.valid_neg_elbo.is_finite() {
            return Err(ExperimentError::NonFinite(format!(
                "−ELBO at epoch {}",
                state.epoch
            )));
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
            (batches * batch_size) as f64 / secs,
        )?;
        run.flush()?;
        state.save(&config, &checkpoint_path)?;
        if run_dir::snapshot_epoch(state.epoch) {
            run_dir::keep_snapshot(&opts.out, state.epoch)?;
        }
        last_message = format!(
            "epoch {}/{epochs}: train {:.2} valid {:.2}",
            state.epoch, record.train_neg_elbo, record.valid_neg_elbo
        );
        // A graceful stop waits for the epoch's checkpoint (epochs take seconds).
        if state.epoch < epochs as u64 && probrl_run::stop::requested().is_some() {
            reporter.finish();
            return Err(probrl_agents::TrainError::Stopped {
                at: format!("epoch {epochs_done}", epochs_done = state.epoch),
            }
            .into());
        }
    }
    reporter.finish();
    let wall_secs = started.elapsed().as_secs_f64();
    let last = state.epoch;
    let metrics = [
        evaluate(&config, &state.model, &data.train, last, 0, true),
        evaluate(&config, &state.model, &data.valid, last, 1, true),
        evaluate(&config, &state.model, &data.test, last, 2, true),
    ];
    Ok((
        config,
        RunResult {
            epochs: last,
            metrics,
            decoded_rows_per_batch: rows_first_last,
            wall_secs,
            train_secs,
        },
    ))
}
