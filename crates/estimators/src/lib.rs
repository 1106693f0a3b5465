//! # probrl-estimators
//!
//! Unbiased, low-variance gradients through categorical variables — the ARSM family of
//! Yin et al. (2019) (dissertation Ch. 2, App. A) — beside the estimators they are
//! compared with, as pure functions over `f64` slices with their own seeded [`Rng`].
//!
//! Logits are row-major `K × C` matrices (`logits[k * C + c]` is φ_kc). Estimators that
//! need reward evaluations never call the reward function themselves: they return the
//! actions to evaluate and assemble the gradient from the rewards in a second call.
//!
//! ```
//! use probrl_estimators::{ArsmSample, Rng, true_gradient};
//! let logits = [0.0, 0.5, -0.5];
//! let f = [1.0, 2.0, 4.0];
//! let mut rng = Rng::new(0);
//! let sample = ArsmSample::draw(&logits, 3, &mut rng).unwrap();
//! // Evaluate the true action and the unique pseudo actions (here: a table lookup).
//! let f_true = f[sample.actions().true_action()[0]];
//! let f_pseudo: Vec<f64> = sample.actions().pseudo_actions().map(|a| f[a[0]]).collect();
//! let g = sample.gradient(f_true, &f_pseudo).unwrap();
//! assert_eq!(g.len(), 3);
//! assert_eq!(true_gradient(&logits, &f).unwrap().len(), 3);
//! ```

pub mod arsm;
pub mod bernoulli;
pub mod categorical;
pub mod error;
pub mod gumbel;
pub mod hierarchical;
pub mod reference;
pub mod reinforce;
pub mod relax;
pub mod swap;

/// The shared seedable generator (re-exported from `probrl-rng`).
pub mod rng {
    pub use probrl_rng::*;
}
pub mod univariate;

pub use arsm::{ActionSet, ArSample, ArsSample, ArsmSample, Swap, arsm_estimate};
pub use bernoulli::ArmSample;
pub use categorical::{expected_reward, softmax, true_gradient, true_gradient_multivariate};
pub use error::EstimatorError;
pub use hierarchical::{HierarchicalGradient, StochasticNetwork, hierarchical_arsm};
pub use rng::Rng;
pub use swap::{DirichletNoise, SwapContext};
pub use univariate::{
    Estimate, EstimatorKind, EstimatorOptions, UnknownEstimator, estimate_univariate,
};
