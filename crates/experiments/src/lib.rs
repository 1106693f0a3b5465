//! # probrl-experiments
//!
//! The dissertation's experiments, each a function that writes its CSV files and plots:
//! the toy problem of Fig 2.1 / A.1 / A.2 ([`toy`]), the Monte Carlo study of a single
//! gradient ([`grad`]), the swap-step benchmark ([`bench`](mod@bench)), Fig 2.3 ([`fig23`]), the
//! MNIST tables 2.1 and 2.2 ([`table21`], [`table22`]), and Chapter 4's Tables 4.1 / 4.2
//! with Fig 4.1 / 4.3 ([`table4`]) and Fig 4.2 ([`fig42`]). [`plot`] is the shared
//! figure code.
//!
//! ```
//! use probrl_estimators::EstimatorKind;
//! use probrl_experiments::toy::{ToyConfig, run_one};
//!
//! // Fig 2.1's toy problem, C = R = 30, for 200 steps of ARSM.
//! let config = ToyConfig { iters: 200, ..ToyConfig::default() };
//! let run = run_one(&config, EstimatorKind::Arsm)?;
//! assert_eq!(run.expected_reward.len(), 200);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod bench;
pub mod bench_carsm;
pub mod campaign;
pub mod ch3;
pub mod ch521;
pub mod comparison;
pub mod estimator;
pub mod fig23;
pub mod fig31;
pub mod fig35;
pub mod fig42;
pub mod grad;
pub mod grid;
pub mod mnist;
pub mod mnist_download;
pub mod pg_gradient;
pub mod plot;
pub mod reproduce;
pub mod scn;
pub mod table21;
pub mod table22;
pub mod table4;
pub mod toy;
pub mod vae;

/// Errors of the experiments.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// Bad estimator input.
    #[error(transparent)]
    Estimator(#[from] probrl_estimators::EstimatorError),
    /// A failure in the nn layer.
    #[error(transparent)]
    Nn(#[from] probrl_nn::NnError),
    /// A training failure (Fig 2.3's agents).
    #[error(transparent)]
    Train(#[from] probrl_agents::TrainError),
    /// A run-directory or checkpoint failure.
    #[error(transparent)]
    Run(#[from] probrl_run::RunError),
    /// An environment failure.
    #[error(transparent)]
    Env(#[from] probrl_envs::EnvError),
    /// NaN or infinity in a loss or gradient.
    #[error("non-finite value: {0} (the last good checkpoint is kept)")]
    NonFinite(String),
    /// Bad experiment settings.
    #[error("{0}")]
    Config(String),
    /// Writing results failed.
    #[error("{path}: {source}")]
    Io {
        /// The file involved.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Drawing a plot failed.
    #[error("plot {path}: {message}")]
    Plot {
        /// The file involved.
        path: String,
        /// What failed.
        message: String,
    },
}

impl From<probrl_run::CheckpointError> for ExperimentError {
    fn from(e: probrl_run::CheckpointError) -> Self {
        Self::Run(e.into())
    }
}

/// Finds `name` (case-insensitive) among the names of `known`; an unknown name is an
/// error that suggests the closest known one and lists them all.
pub fn parse_name<T: Copy>(
    what: &str,
    name: &str,
    known: &[T],
    name_of: impl Fn(T) -> &'static str,
) -> Result<T, ExperimentError> {
    let lower = name.to_ascii_lowercase();
    if let Some(&found) = known.iter().find(|&&k| name_of(k) == lower) {
        return Ok(found);
    }
    let names: Vec<&str> = known.iter().map(|&k| name_of(k)).collect();
    let closest = probrl_run::names::closest(&lower, names.iter().copied(), 0.0)
        .map_or(String::new(), |c| format!(" (did you mean `{c}`?)"));
    Err(ExperimentError::Config(format!(
        "unknown {what} `{name}`{closest}; known: {}",
        names.join(", ")
    )))
}

/// Removes a run directory left by an earlier invocation, if there is one.
pub fn remove_run_dir(dir: &std::path::Path) -> Result<(), ExperimentError> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|source| ExperimentError::Io {
            path: dir.display().to_string(),
            source,
        })?;
    }
    Ok(())
}

/// The mean and the (population) standard deviation of `values`, as numpy's defaults.
pub(crate) fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    (mean, sd)
}

/// Writes `contents` to `path` atomically (temporary file, fsync, rename).
pub fn write_atomic(path: &std::path::Path, contents: &[u8]) -> Result<(), ExperimentError> {
    Ok(probrl_run::atomic::write_atomic(path, contents)?)
}
