//! What can stop a training run.

use probrl_envs::EnvError;
use probrl_run::{CheckpointError, RunError};

/// A training failure, with enough context to act on it.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// An algorithm name that is not implemented.
    #[error("unknown algorithm `{name}`{hint}; known: {known}")]
    UnknownAlgorithm {
        /// The name asked for.
        name: String,
        /// "; did you mean …?" or empty.
        hint: String,
        /// The implemented names.
        known: String,
    },
    /// A malformed or out-of-range configuration.
    #[error("config: {0}")]
    Config(String),
    /// An environment the algorithm cannot drive (e.g. a Box action space for a
    /// discrete-only algorithm).
    #[error("{0}")]
    Unsupported(String),
    /// An environment error.
    #[error("environment: {0}")]
    Env(#[from] EnvError),
    /// NaN or infinity in logits, returns or gradients.
    #[error("non-finite value: {0} (the last good checkpoint is kept)")]
    NonFinite(String),
    /// An estimator rejected its input (non-finite logits or values, wrong shapes).
    #[error("estimator: {0}")]
    Estimator(#[from] probrl_estimators::EstimatorError),
    /// A checkpoint whose contents do not fit this run's networks, optimisers or
    /// statistics (written for another config, or damaged past its checksums).
    #[error("checkpoint: {0}")]
    Checkpoint(#[from] CheckpointError),
    /// A run directory or checkpoint problem.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A graceful stop ([`probrl_run::stop`]): the run wrote its checkpoint at `at`
    /// and continues with `--resume`.
    #[error("stopped at {at}; continue with --resume")]
    Stopped {
        /// Where the run stopped ("step 12000").
        at: String,
    },
}

impl TrainError {
    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path, message: impl ToString) -> Self {
        Self::Run(RunError::io(path, message))
    }
}
