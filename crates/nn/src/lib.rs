//! # probrl-nn
//!
//! The thin deep-learning layer of probrl over [Burn](https://burn.dev) 0.22: devices,
//! MLPs with chosen activations (and exact forward-mode tangents), Adam/RMSProp, the
//! surrogate loss that turns an estimator's logit gradient into parameter gradients,
//! atomic checkpoints, and the RELAX estimator with its learned control variate.
//!
//! The default backend is Burn's pure-Rust `flex` CPU backend with autodiff; the `cuda`
//! and `wgpu` cargo features add GPU devices (see [`device`]).

pub mod burn_dense;
pub mod checkpoint;
pub mod dense;
pub mod device;
pub mod error;
pub mod gemm;
pub mod mlp;
pub mod net;
pub mod optim;
pub mod relax;
pub mod surrogate;
pub mod tensor;

pub use burn::tensor::{Device, Tensor};
pub use dense::{DenseActivation, DenseCache, DenseMlp, FlatOptimizer, FlatOptimizerKind};
pub use error::NnError;
pub use mlp::{Activation, Mlp, MlpConfig};
pub use net::{Net, NetBackend, NetCache};
pub use optim::{Optimizer, OptimizerConfig, OptimizerKind};
pub use relax::{Relax, RelaxConfig};
pub use surrogate::surrogate_loss;
