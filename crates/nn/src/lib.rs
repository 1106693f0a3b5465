//! # probrl-nn
//!
//! probrl's networks: `dense`, exact f32 MLPs with hand-written backpropagation,
//! forward-mode tangents and flat Adam/RMSProp (plain loops for the tiny RL networks,
//! blocked SIMD products from `gemm` for the large ones); `net`, the one network
//! interface the agents use, on the dense backend or on Burn 0.22 (`burn_dense`: the
//! same parameters on Burn's `flex` CPU backend, or on `cuda` / `wgpu` with the cargo
//! features of those names, see [`device`]); and the RELAX estimator with its learned
//! control variate.

mod adam;
pub mod burn_dense;
pub mod dense;
pub mod device;
pub mod error;
pub mod fastmath;
pub mod gemm;
pub mod gradcheck;
pub mod net;
pub mod parallel;
pub mod relax;
pub mod simd;

pub use burn::tensor::Device;
pub use dense::{DenseActivation, DenseCache, DenseMlp, FlatOptimizer, FlatOptimizerKind};
pub use error::NnError;
pub use net::{Net, NetBackend, NetCache};
pub use relax::{Relax, RelaxConfig};
