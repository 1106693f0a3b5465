//! The trackers a training run keeps between updates (saved in every checkpoint).

use probrl_run::Checkpoint;
use probrl_run::metrics::{GradientVariance, MovingAverage};

use crate::error::TrainError;

/// The trackers a training run keeps between updates.
#[derive(Clone, Debug, PartialEq)]
pub struct Trackers {
    /// Evaluation returns, last 100.
    pub eval_returns: MovingAverage,
    /// Policy-gradient variance.
    pub variance: GradientVariance,
}

impl Default for Trackers {
    fn default() -> Self {
        Self {
            eval_returns: MovingAverage::new(100),
            variance: GradientVariance::new(0.99),
        }
    }
}

impl Trackers {
    /// Adds the trackers to a checkpoint.
    pub fn save(&self, ckpt: &mut Checkpoint) {
        self.eval_returns.save("trackers.eval_returns", ckpt);
        self.variance.save("trackers.variance", ckpt);
    }

    /// Restores the trackers from a checkpoint.
    pub fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.eval_returns.load("trackers.eval_returns", ckpt)?;
        Ok(self.variance.load("trackers.variance", ckpt)?)
    }
}
