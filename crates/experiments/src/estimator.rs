//! A univariate estimator of any kind, including the stateful RELAX, behind one type.

use probrl_estimators::{Estimate, EstimatorKind, EstimatorOptions, Rng, estimate_univariate};
use probrl_nn::{Relax, RelaxConfig};

use crate::ExperimentError;

/// Estimates ∇_φ E[f(z)] for a reward table f over C categories.
pub enum UnivariateEstimator {
    /// A framework-free estimator from `probrl-estimators`.
    Stateless(EstimatorKind, EstimatorOptions),
    /// RELAX with its control-variate network.
    Relax(Box<Relax>),
}

impl UnivariateEstimator {
    /// Builds estimator `kind` for `categories` categories; `rng` seeds RELAX's network.
    pub fn new(
        kind: EstimatorKind,
        categories: usize,
        options: EstimatorOptions,
        rng: &mut Rng,
    ) -> Self {
        match kind {
            EstimatorKind::Relax => Self::Relax(Box::new(Relax::new(
                1,
                categories,
                &RelaxConfig::default(),
                rng,
            ))),
            other => Self::Stateless(other, options),
        }
    }

    /// The estimator's kind.
    pub fn kind(&self) -> EstimatorKind {
        match self {
            Self::Stateless(kind, _) => *kind,
            Self::Relax(_) => EstimatorKind::Relax,
        }
    }

    /// One estimate. RELAX also trains its control variate unless `learn` is false.
    pub fn estimate(
        &mut self,
        logits: &[f64],
        rewards: &[f64],
        learn: bool,
        rng: &mut Rng,
    ) -> Result<Estimate, ExperimentError> {
        match self {
            Self::Stateless(kind, options) => {
                Ok(estimate_univariate(*kind, logits, rewards, options, rng)?)
            }
            Self::Relax(relax) => {
                if logits.len() != rewards.len() {
                    return Err(probrl_estimators::EstimatorError::Shape(format!(
                        "{} rewards for {} logits",
                        rewards.len(),
                        logits.len()
                    ))
                    .into());
                }
                relax.set_learning(learn);
                let e = relax.estimate(logits, |b| rewards[b[0]], rng)?;
                Ok(Estimate {
                    gradient: e.gradient,
                    evaluations: 1,
                })
            }
        }
    }
}
