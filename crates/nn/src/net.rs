//! [`Net`]: the network interface the agents program against — forward a batch, then
//! back-propagate a loss's derivative with respect to the outputs into parameter
//! gradients and input gradients — with two implementations of one architecture:
//!
//! - [`NetBackend::Dense`]: [`DenseMlp`], hand-written f32 passes with `gemm`, the
//!   fastest on CPU for every network size of the dissertation (see README);
//! - [`NetBackend::Burn`]: [`BurnMlp`], the same parameters evaluated by Burn on a
//!   device — `burn-cpu` (the `flex` backend, for testing the path without a GPU),
//!   `cuda` or `wgpu` (cargo features of those names) for the large batches of IDAC.
//!
//! Losses stay on the host and hand their output-gradient to [`Net::backward`], so an
//! algorithm has one implementation whatever the backend; both backends start from the
//! same initial parameters (the dense initialisers), so runs differ across backends only
//! by floating-point summation order.

use burn::tensor::Device;

use crate::burn_dense::{BurnCache, BurnMlp};
use crate::dense::{DenseActivation, DenseCache, DenseMlp};
use crate::error::NnError;

/// Where a [`Net`] runs.
#[derive(Clone, Debug, Default)]
pub enum NetBackend {
    /// `nn::dense` on the CPU threads (the default).
    #[default]
    Dense,
    /// Burn on this device.
    Burn(Device),
}

impl NetBackend {
    /// The backend named `cpu` (dense), `burn-cpu`, `cuda` or `wgpu`.
    pub fn from_name(name: &str) -> Result<Self, NnError> {
        match name {
            "cpu" => Ok(Self::Dense),
            "burn-cpu" => Ok(Self::Burn(crate::device::default_device())),
            "cuda" | "wgpu" => crate::device::device_from_name(name).map(Self::Burn),
            other => Err(NnError::Device(
                other.to_string(),
                "known devices: cpu (nn::dense), burn-cpu (Burn's flex backend), cuda, wgpu".into(),
            )),
        }
    }

    /// The names [`NetBackend::from_name`] accepts.
    pub const NAMES: &'static [&'static str] = &["cpu", "burn-cpu", "cuda", "wgpu"];
}

/// A multi-layer perceptron on one of the [`NetBackend`]s.
#[derive(Clone, Debug)]
pub enum Net {
    /// On the CPU, hand-written passes.
    Dense(DenseMlp),
    /// On a Burn device.
    Burn(BurnMlp),
}

/// What a forward pass keeps for the backward passes; starts empty and takes the kind
/// of the network that first writes it.
#[derive(Clone, Debug, Default)]
pub enum NetCache {
    /// Nothing yet.
    #[default]
    Empty,
    /// A [`DenseMlp`] pass.
    Dense(DenseCache),
    /// A [`BurnMlp`] pass (boxed: it holds the recorded graph).
    Burn(Box<BurnCache>),
}

impl NetCache {
    /// The network's output of the last forward pass, `batch × outputs` (empty before
    /// the first).
    pub fn output(&self) -> &[f32] {
        match self {
            Self::Empty => &[],
            Self::Dense(c) => c.output(),
            Self::Burn(c) => c.output(),
        }
    }

    fn dense(&mut self) -> &mut DenseCache {
        if !matches!(self, Self::Dense(_)) {
            *self = Self::Dense(DenseCache::default());
        }
        match self {
            Self::Dense(c) => c,
            _ => unreachable!("just set"),
        }
    }

    fn burn(&mut self) -> &mut BurnCache {
        if !matches!(self, Self::Burn(_)) {
            *self = Self::Burn(Box::default());
        }
        match self {
            Self::Burn(c) => c,
            _ => unreachable!("just set"),
        }
    }
}

impl From<DenseMlp> for Net {
    fn from(net: DenseMlp) -> Self {
        Self::Dense(net)
    }
}

impl Net {
    /// `net` (architecture and parameters) on `backend`.
    pub fn on(net: DenseMlp, backend: &NetBackend) -> Self {
        match backend {
            NetBackend::Dense => Self::Dense(net),
            NetBackend::Burn(device) => Self::Burn(BurnMlp::from_dense(&net, device)),
        }
    }

    /// The architecture and the host parameters, whatever the backend.
    pub fn host(&self) -> &DenseMlp {
        match self {
            Self::Dense(n) => n,
            Self::Burn(n) => n.host(),
        }
    }

    fn host_mut(&mut self) -> &mut DenseMlp {
        match self {
            Self::Dense(n) => n,
            Self::Burn(n) => n.host_mut(),
        }
    }

    /// Layer widths, input first.
    pub fn sizes(&self) -> &[usize] {
        self.host().sizes()
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.host().inputs()
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.host().outputs()
    }

    /// The hidden activation.
    pub fn activation(&self) -> DenseActivation {
        self.host().activation()
    }

    /// The flat parameters (layer by layer: `W` row-major inputs × outputs, then `b`).
    pub fn params(&self) -> &[f32] {
        self.host().params()
    }

    /// The flat parameters, mutable.
    pub fn params_mut(&mut self) -> &mut [f32] {
        self.host_mut().params_mut()
    }

    /// Replaces the parameters; errors if the length differs.
    pub fn set_params(&mut self, params: &[f32]) -> Result<(), NnError> {
        self.host_mut().set_params(params)
    }

    /// Forward pass of a batch (`x` is `batch × inputs`); the output is
    /// `cache.output()`.
    pub fn forward(&self, x: &[f32], batch: usize, cache: &mut NetCache) {
        match self {
            Self::Dense(n) => n.forward(x, batch, cache.dense()),
            Self::Burn(n) => n.forward(x, batch, cache.burn()),
        }
    }

    /// One input `x` into `out` (no cache kept; `scratch` holds the dense pass's
    /// activations between calls).
    pub fn forward_one(&self, x: &[f32], out: &mut [f32], scratch: &mut [Vec<f32>; 2]) {
        match self {
            Self::Dense(n) => n.forward_one(x, out, scratch),
            Self::Burn(n) => {
                let mut cache = BurnCache::default();
                n.forward(x, 1, &mut cache);
                out.copy_from_slice(cache.output());
            }
        }
    }

    /// Back-propagates `d_output` (∂loss/∂output of the pass in `cache`) and **adds**
    /// ∂loss/∂params to `grad`.
    ///
    /// # Panics
    /// If `cache` holds no pass of this network's kind, or shapes differ.
    pub fn backward(&self, cache: &mut NetCache, d_output: &[f32], grad: &mut [f32]) {
        match (self, cache) {
            (Self::Dense(n), NetCache::Dense(c)) => n.backward(c, d_output, grad),
            (Self::Burn(n), NetCache::Burn(c)) => n.backward(c, d_output, grad),
            _ => panic!("backward without a forward pass of this network"),
        }
    }

    /// J·v, the derivative of the outputs of the pass in `cache` along the parameter
    /// direction `v` (`batch × outputs`; forward mode, exact).
    ///
    /// # Panics
    /// On the Burn backend, which has no forward mode (the agents that need it run on
    /// the dense one).
    pub fn param_jvp(&self, cache: &NetCache, v: &[f32]) -> Vec<f32> {
        match (self, cache) {
            (Self::Dense(n), NetCache::Dense(c)) => n.param_jvp(c, v),
            _ => panic!("param_jvp needs a dense network and its forward pass"),
        }
    }

    /// ∂(Σ d_output ⊙ y)/∂x of the pass in `cache` (`batch × inputs`).
    ///
    /// # Panics
    /// If `cache` holds no pass of this network's kind, or shapes differ.
    pub fn input_gradient(&self, cache: &mut NetCache, d_output: &[f32]) -> Vec<f32> {
        match (self, cache) {
            (Self::Dense(n), NetCache::Dense(c)) => n.input_gradient(c, d_output),
            (Self::Burn(n), NetCache::Burn(c)) => n.input_gradient(c, d_output),
            _ => panic!("input_gradient without a forward pass of this network"),
        }
    }
}
