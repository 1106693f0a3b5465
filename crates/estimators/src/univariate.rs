//! One entry point for every framework-free estimator on the univariate objective
//! E[f(z)], z ~ Cat(σ(φ)), with f given per category (the setting of `probrl grad` and
//! the toy problem of Fig 2.1).

use std::fmt;
use std::str::FromStr;

use crate::arsm::{ArSample, ArsSample, ArsmSample};
use crate::categorical::true_gradient;
use crate::error::{EstimatorError, check_finite, check_logits};
use crate::gumbel::{relaxed_backward, relaxed_sample};
use crate::reinforce::{reinforce_gradient, rloo_gradient, sample_actions};
use crate::rng::Rng;

/// The gradient estimators probrl knows, by their command-line names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EstimatorKind {
    /// The analytic gradient, eq. (2.3).
    True,
    /// REINFORCE, eq. (2.4).
    Reinforce,
    /// REINFORCE with a leave-one-out baseline over n samples.
    Rloo,
    /// Augment-REINFORCE, eq. (2.5).
    Ar,
    /// AR-swap with a random reference category, eq. (2.8).
    Ars,
    /// AR-swap-merge, eq. (2.9).
    Arsm,
    /// Gumbel-Softmax (biased).
    GumbelSoftmax,
    /// Straight-through Gumbel-Softmax (biased).
    StGumbelSoftmax,
    /// RELAX with a learned control variate (needs the nn layer).
    Relax,
}

impl EstimatorKind {
    /// Every estimator, in the order of Fig 2.1's columns.
    pub const ALL: [EstimatorKind; 9] = [
        EstimatorKind::True,
        EstimatorKind::Reinforce,
        EstimatorKind::Rloo,
        EstimatorKind::Ar,
        EstimatorKind::Ars,
        EstimatorKind::Arsm,
        EstimatorKind::GumbelSoftmax,
        EstimatorKind::StGumbelSoftmax,
        EstimatorKind::Relax,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            EstimatorKind::True => "true",
            EstimatorKind::Reinforce => "reinforce",
            EstimatorKind::Rloo => "rloo",
            EstimatorKind::Ar => "ar",
            EstimatorKind::Ars => "ars",
            EstimatorKind::Arsm => "arsm",
            EstimatorKind::GumbelSoftmax => "gumbel-softmax",
            EstimatorKind::StGumbelSoftmax => "st-gumbel-softmax",
            EstimatorKind::Relax => "relax",
        }
    }

    /// Whether E\[estimate\] equals the true gradient.
    pub fn is_unbiased(self) -> bool {
        !matches!(
            self,
            EstimatorKind::GumbelSoftmax | EstimatorKind::StGumbelSoftmax
        )
    }
}

impl fmt::Display for EstimatorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An estimator name that probrl does not know.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "unknown estimator `{0}`; known: true, reinforce, rloo, ar, ars, arsm, gumbel-softmax, st-gumbel-softmax, relax"
)]
pub struct UnknownEstimator(pub String);

impl FromStr for EstimatorKind {
    type Err = UnknownEstimator;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        EstimatorKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownEstimator(s.to_string()))
    }
}

/// Settings of the estimators that have any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorOptions {
    /// Gumbel-Softmax temperature τ (the authors used 0.2 on the toy).
    pub temperature: f64,
    /// Number of samples n of RLOO (≥ 2).
    pub rloo_samples: usize,
}

impl Default for EstimatorOptions {
    fn default() -> Self {
        Self {
            temperature: 0.2,
            rloo_samples: 2,
        }
    }
}

/// What one estimate cost and saw.
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    /// The gradient with respect to the C logits.
    pub gradient: Vec<f64>,
    /// Reward evaluations spent (the true action plus unique pseudo actions for the
    /// swap estimators, n for RLOO, 0 for the analytic gradient).
    pub evaluations: usize,
}

/// One single-sample estimate of ∇_φ E[f(z)] for `rewards[c] = f(c)`.
///
/// Gumbel-Softmax relaxes f linearly, f̃(y) = Σ_c y_c f(c), so its straight-through
/// variant has the same gradient here (they differ for non-linear f̃).
/// [`EstimatorKind::Relax`] is stateful and lives in `probrl-nn`; asking for it here is
/// an error.
pub fn estimate_univariate(
    kind: EstimatorKind,
    logits: &[f64],
    rewards: &[f64],
    options: &EstimatorOptions,
    rng: &mut Rng,
) -> Result<Estimate, EstimatorError> {
    let c = logits.len();
    check_logits(logits, c)?;
    if rewards.len() != c {
        return Err(EstimatorError::Shape(format!(
            "{} rewards for {c} logits",
            rewards.len()
        )));
    }
    check_finite("rewards", rewards)?;
    let reward_of = |a: &[usize]| rewards[a[0]];
    let estimate = match kind {
        EstimatorKind::True => Estimate {
            gradient: true_gradient(logits, rewards)?,
            evaluations: 0,
        },
        EstimatorKind::Reinforce => {
            let a = sample_actions(logits, c, rng);
            Estimate {
                gradient: reinforce_gradient(logits, c, &a, reward_of(&a))?,
                evaluations: 1,
            }
        }
        EstimatorKind::Rloo => {
            let n = options.rloo_samples;
            if n < 2 {
                return Err(EstimatorError::Invalid(
                    "RLOO needs at least 2 samples".into(),
                ));
            }
            let actions: Vec<usize> = (0..n)
                .flat_map(|_| sample_actions(logits, c, rng))
                .collect();
            let f: Vec<f64> = actions.iter().map(|&a| rewards[a]).collect();
            Estimate {
                gradient: rloo_gradient(logits, c, &actions, &f)?,
                evaluations: n,
            }
        }
        EstimatorKind::Ar => {
            let s = ArSample::draw(logits, c, rng)?;
            Estimate {
                gradient: s.gradient(reward_of(s.true_action()))?,
                evaluations: 1,
            }
        }
        EstimatorKind::Ars => {
            let s = ArsSample::draw(logits, c, rng)?;
            let f: Vec<f64> = s.actions().pseudo_actions().map(reward_of).collect();
            Estimate {
                gradient: s.gradient(reward_of(s.actions().true_action()), &f)?,
                evaluations: 1 + f.len(),
            }
        }
        EstimatorKind::Arsm => {
            let s = ArsmSample::draw(logits, c, rng)?;
            let f: Vec<f64> = s.actions().pseudo_actions().map(reward_of).collect();
            Estimate {
                gradient: s.gradient(reward_of(s.actions().true_action()), &f)?,
                evaluations: 1 + f.len(),
            }
        }
        EstimatorKind::GumbelSoftmax | EstimatorKind::StGumbelSoftmax => {
            let s = relaxed_sample(logits, c, options.temperature, rng)?;
            Estimate {
                gradient: relaxed_backward(&s, c, rewards)?,
                evaluations: 1,
            }
        }
        EstimatorKind::Relax => {
            return Err(EstimatorError::Invalid(
                "RELAX learns a control-variate network: use probrl_nn::relax".into(),
            ));
        }
    };
    Ok(estimate)
}
