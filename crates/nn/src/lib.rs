//! # probrl-nn
//!
//! probrl's networks: `dense`, exact f32 MLPs with hand-written backpropagation,
//! forward-mode tangents and flat Adam/RMSProp (plain loops for the tiny RL networks,
//! blocked SIMD products from `gemm` for the large ones); `net`, the one network
//! interface the agents use, on the dense backend or on Burn 0.22 (`burn_dense`: the
//! same parameters on Burn's `flex` CPU backend, or on `cuda` / `wgpu` with the cargo
//! features of those names, see [`device`]); and the RELAX estimator with its learned
//! control variate.
//!
//! ```
//! use probrl_nn::{DenseActivation, DenseCache, DenseMlp};
//! use probrl_estimators::Rng;
//!
//! // A 3 → 16 → 16 → 1 ReLU network, initialised from a seed; two inputs at once.
//! let net = DenseMlp::new(&[3, 16, 16, 1], DenseActivation::Relu, &mut Rng::new(0));
//! let mut cache = DenseCache::default();
//! net.forward(&[0.1, 0.2, 0.3, -1.0, 0.0, 1.0], 2, &mut cache);
//! assert_eq!(cache.output().len(), 2);
//! ```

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
