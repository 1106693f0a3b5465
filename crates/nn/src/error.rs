//! Errors of the nn layer.

use probrl_estimators::EstimatorError;

/// What went wrong in the nn layer.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// Bad estimator input (shapes, non-finite values, ...).
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
    /// A network produced NaN or infinity.
    #[error("network output is not finite ({0})")]
    NonFinite(String),
    /// Parameters or optimiser state of the wrong size for the network (a checkpoint
    /// written for another architecture, or damaged).
    #[error("{0}")]
    Shape(String),
    /// A device name that is unknown or not compiled in.
    #[error("device `{0}` is not available: {1}")]
    Device(String, String),
}
