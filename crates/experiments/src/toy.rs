//! The toy problem of §2.4.1 (Fig 2.1, A.1, A.2): maximise E[f(z)], z ~ Cat(σ(φ)),
//! f(z) = 0.5 + z/(C·R) for z ∈ {1..C}, by gradient ascent from φ = 0 with one Monte
//! Carlo sample per step. The optimum σ(φ) = (0, …, 0, 1) gives 0.5 + 1/R.

use std::path::{Path, PathBuf};
use std::time::Instant;

use probrl_estimators::categorical::softmax;
use probrl_estimators::{EstimatorKind, EstimatorOptions, Rng};
use serde::Serialize;

use crate::estimator::UnivariateEstimator;
use crate::plot::{Panel, Series, draw_grid};
use crate::{ExperimentError, write_atomic};

/// Settings of a toy run.
#[derive(Clone, Debug)]
pub struct ToyConfig {
    /// Estimators to compare (one column of the figure each).
    pub estimators: Vec<EstimatorKind>,
    /// Number of categories C.
    pub categories: usize,
    /// Difficulty R of f(z) = 0.5 + z/(C·R).
    pub r: f64,
    /// Gradient steps.
    pub iters: usize,
    /// Seed; estimator i of [`EstimatorKind::ALL`] uses stream i of it.
    pub seed: u64,
    /// Gradient-ascent step size (the dissertation fixes 1).
    pub learning_rate: f64,
    /// Temperature and RLOO sample count.
    pub options: EstimatorOptions,
    /// Gradient variance is measured every this many iterations (0: never).
    pub variance_every: usize,
    /// Fresh samples per variance measurement.
    pub variance_samples: usize,
}

impl Default for ToyConfig {
    fn default() -> Self {
        Self {
            estimators: vec![EstimatorKind::Arsm],
            categories: 30,
            r: 30.0,
            iters: 5000,
            seed: 0,
            learning_rate: 1.0,
            options: EstimatorOptions::default(),
            variance_every: 100,
            variance_samples: 100,
        }
    }
}

impl ToyConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let bad = |m: &str| Err(ExperimentError::Config(m.to_string()));
        if self.categories < 2 {
            return bad("--categories must be at least 2");
        }
        if !(self.r.is_finite() && self.r > 0.0) {
            return bad("--r must be a positive number");
        }
        if self.iters == 0 {
            return bad("--iters must be at least 1");
        }
        if !self.learning_rate.is_finite() {
            return bad("--lr must be finite");
        }
        if self.estimators.is_empty() {
            return bad("no estimator given");
        }
        if self.variance_every > 0 && self.variance_samples < 2 {
            return bad("--variance-samples must be at least 2");
        }
        Ok(())
    }

    /// f(c) for the 0-based category c (z = c + 1).
    pub fn rewards(&self) -> Vec<f64> {
        let scale = self.categories as f64 * self.r;
        (1..=self.categories)
            .map(|z| 0.5 + z as f64 / scale)
            .collect()
    }
}

/// The trace of one estimator.
#[derive(Clone, Debug, Serialize)]
pub struct ToyRun {
    /// Estimator name.
    pub estimator: String,
    /// E[f(z)] after each step.
    pub expected_reward: Vec<f64>,
    /// The gradient estimate for φ_1 at each step.
    pub grad_first: Vec<f64>,
    /// The gradient estimate for φ_C at each step.
    pub grad_last: Vec<f64>,
    /// σ(φ)_1 after each step.
    pub prob_first: Vec<f64>,
    /// σ(φ)_C after each step.
    pub prob_last: Vec<f64>,
    /// Reward evaluations of each step (1 + unique pseudo actions for AR/ARS/ARSM).
    pub reward_calls: Vec<usize>,
    /// (iteration, gradient variance averaged over categories).
    pub variance: Vec<(usize, f64)>,
    /// Mean wall time of one gradient step (sample, estimate, update), seconds.
    pub secs_per_iter: f64,
    /// Mean reward evaluations per step.
    pub mean_evaluations: f64,
}

impl ToyRun {
    /// E[f(z)] after the last step.
    pub fn final_expected_reward(&self) -> f64 {
        *self.expected_reward.last().unwrap_or(&f64::NAN)
    }
}

fn stream_of(kind: EstimatorKind) -> u64 {
    EstimatorKind::ALL
        .iter()
        .position(|&k| k == kind)
        .unwrap_or(0) as u64
}

/// Mean over categories of the per-category sample variance of `n` fresh estimates.
fn gradient_variance(
    estimator: &mut UnivariateEstimator,
    logits: &[f64],
    rewards: &[f64],
    n: usize,
    rng: &mut Rng,
) -> Result<f64, ExperimentError> {
    let c = logits.len();
    let (mut mean, mut m2) = (vec![0.0; c], vec![0.0; c]);
    for i in 1..=n {
        let g = estimator.estimate(logits, rewards, false, rng)?.gradient;
        for k in 0..c {
            let d = g[k] - mean[k];
            mean[k] += d / i as f64;
            m2[k] += d * (g[k] - mean[k]);
        }
    }
    Ok(m2.iter().sum::<f64>() / ((n - 1) * c) as f64)
}

/// Runs gradient ascent with one estimator.
pub fn run_one(config: &ToyConfig, kind: EstimatorKind) -> Result<ToyRun, ExperimentError> {
    config.validate()?;
    let c = config.categories;
    let rewards = config.rewards();
    let mut rng = Rng::stream(config.seed, stream_of(kind));
    let mut diagnostics_rng = Rng::stream(config.seed, 1000 + stream_of(kind));
    let mut estimator = UnivariateEstimator::new(kind, c, config.options, &mut rng);
    let mut logits = vec![0.0; c];
    let mut run = ToyRun {
        estimator: kind.name().to_string(),
        expected_reward: Vec::with_capacity(config.iters),
        grad_first: Vec::with_capacity(config.iters),
        grad_last: Vec::with_capacity(config.iters),
        prob_first: Vec::with_capacity(config.iters),
        prob_last: Vec::with_capacity(config.iters),
        reward_calls: Vec::with_capacity(config.iters),
        variance: Vec::new(),
        secs_per_iter: 0.0,
        mean_evaluations: 0.0,
    };
    let mut step_secs = 0.0;
    let mut evaluations = 0usize;
    for iter in 1..=config.iters {
        let start = Instant::now();
        let estimate = estimator.estimate(&logits, &rewards, true, &mut rng)?;
        for (l, g) in logits.iter_mut().zip(&estimate.gradient) {
            *l += config.learning_rate * g;
        }
        step_secs += start.elapsed().as_secs_f64();
        evaluations += estimate.evaluations;
        if let Some(i) = logits.iter().position(|l| !l.is_finite()) {
            return Err(ExperimentError::Config(format!(
                "{kind}: logit {i} became {} at iteration {iter}; lower --lr",
                logits[i]
            )));
        }
        let p = softmax(&logits);
        run.expected_reward
            .push(p.iter().zip(&rewards).map(|(p, f)| p * f).sum());
        run.grad_first.push(estimate.gradient[0]);
        run.grad_last.push(estimate.gradient[c - 1]);
        run.prob_first.push(p[0]);
        run.prob_last.push(p[c - 1]);
        run.reward_calls.push(estimate.evaluations);
        if config.variance_every > 0 && iter % config.variance_every == 0 {
            let v = gradient_variance(
                &mut estimator,
                &logits,
                &rewards,
                config.variance_samples,
                &mut diagnostics_rng,
            )?;
            run.variance.push((iter, v));
        }
    }
    run.secs_per_iter = step_secs / config.iters as f64;
    run.mean_evaluations = evaluations as f64 / config.iters as f64;
    Ok(run)
}

/// Runs every configured estimator, one after another (so timings do not compete).
pub fn run(config: &ToyConfig) -> Result<Vec<ToyRun>, ExperimentError> {
    config
        .estimators
        .iter()
        .map(|&k| run_one(config, k))
        .collect()
}

/// Files written by [`write_outputs`].
#[derive(Clone, Debug, Serialize)]
pub struct ToyOutputs {
    /// Per-iteration trace, all estimators.
    pub trace_csv: PathBuf,
    /// Gradient variance every `variance_every` iterations.
    pub variance_csv: PathBuf,
    /// The Fig 2.1-style grid.
    pub plot_png: PathBuf,
    /// The same figure as SVG.
    pub plot_svg: PathBuf,
}

/// Writes `toy.csv`, `variance.csv`, `toy.png` and `toy.svg` into `dir`.
pub fn write_outputs(
    config: &ToyConfig,
    runs: &[ToyRun],
    dir: &Path,
) -> Result<ToyOutputs, ExperimentError> {
    std::fs::create_dir_all(dir).map_err(|source| ExperimentError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let mut trace = String::from(
        "estimator,iter,expected_reward,grad_first,grad_last,prob_first,prob_last,reward_calls\n",
    );
    let mut variance = String::from("estimator,iter,gradient_variance\n");
    for run in runs {
        for i in 0..run.expected_reward.len() {
            trace.push_str(&format!(
                "{},{},{},{},{},{},{},{}\n",
                run.estimator,
                i + 1,
                run.expected_reward[i],
                run.grad_first[i],
                run.grad_last[i],
                run.prob_first[i],
                run.prob_last[i],
                run.reward_calls[i]
            ));
        }
        for (iter, v) in &run.variance {
            variance.push_str(&format!("{},{iter},{v}\n", run.estimator));
        }
    }
    let outputs = ToyOutputs {
        trace_csv: dir.join("toy.csv"),
        variance_csv: dir.join("variance.csv"),
        plot_png: dir.join("toy.png"),
        plot_svg: dir.join("toy.svg"),
    };
    write_atomic(&outputs.trace_csv, trace.as_bytes())?;
    write_atomic(&outputs.variance_csv, variance.as_bytes())?;
    let panels = figure_panels(config, runs);
    draw_grid(&outputs.plot_png, 4, runs.len(), &panels)?;
    draw_grid(&outputs.plot_svg, 4, runs.len(), &panels)?;
    Ok(outputs)
}

/// Thins a trace to at most ~1000 points per line for plotting.
fn thinned(values: &[f64]) -> Vec<(f64, f64)> {
    let step = values.len().div_ceil(1000).max(1);
    values
        .iter()
        .enumerate()
        .filter(|(i, _)| i % step == 0 || *i + 1 == values.len())
        .map(|(i, &v)| ((i + 1) as f64, v))
        .collect()
}

/// The four rows of Fig 2.1 (reward, gradients, probabilities, variance), column-major
/// by estimator, laid out row-major for [`draw_grid`].
fn figure_panels(config: &ToyConfig, runs: &[ToyRun]) -> Vec<Panel> {
    let c = config.categories;
    let optimum = 0.5 + 1.0 / config.r;
    let mut rows: [Vec<Panel>; 4] = Default::default();
    for run in runs {
        rows[0].push(Panel {
            title: format!("{} (C={c}, R={})", run.estimator, config.r),
            y_label: "E[f(z)]".into(),
            x_label: "iteration".into(),
            reference: Some(optimum),
            series: vec![Series {
                label: "reward".into(),
                points: thinned(&run.expected_reward),
                ..Default::default()
            }],
            ..Panel::default()
        });
        rows[1].push(Panel {
            title: "gradient".into(),
            y_label: "gradient".into(),
            x_label: "iteration".into(),
            series: vec![
                Series {
                    label: "phi_1".into(),
                    points: thinned(&run.grad_first),
                    ..Default::default()
                },
                Series {
                    label: format!("phi_{c}"),
                    points: thinned(&run.grad_last),
                    ..Default::default()
                },
            ],
            ..Panel::default()
        });
        rows[2].push(Panel {
            title: "probability".into(),
            y_label: "sigma(phi)".into(),
            x_label: "iteration".into(),
            series: vec![
                Series {
                    label: "sigma_1".into(),
                    points: thinned(&run.prob_first),
                    ..Default::default()
                },
                Series {
                    label: format!("sigma_{c}"),
                    points: thinned(&run.prob_last),
                    ..Default::default()
                },
            ],
            ..Panel::default()
        });
        let exact = run.variance.iter().all(|&(_, v)| v == 0.0);
        rows[3].push(Panel {
            title: if exact {
                "gradient variance (zero: exact)".into()
            } else {
                "gradient variance".into()
            },
            y_label: "variance".into(),
            x_label: "iteration".into(),
            log_y: true,
            series: vec![Series {
                label: "variance".into(),
                points: run.variance.iter().map(|&(i, v)| (i as f64, v)).collect(),
                ..Default::default()
            }],
            ..Panel::default()
        });
    }
    rows.into_iter().flatten().collect()
}
