//! [`BurnMlp`]: the network of [`DenseMlp`] — the same flat parameter
//! layout, the same activations — evaluated by Burn on any of its devices (the `flex`
//! CPU backend always; `cuda` and `wgpu` with the cargo features of those names).
//!
//! The host keeps the parameters (so optimisers, Polyak updates, checkpoints and
//! finite-difference tests work on a plain `&mut [f32]`, whatever the device); each
//! forward pass uploads them as one tensor θ with the batch X, both recording autodiff,
//! and the layers read their weights as views of θ. A backward pass from ∂L/∂Y gives
//! ∂L/∂θ and ∂L/∂X in one sweep; Burn consumes a graph in its backward, so a second
//! backward from the same forward re-runs the forward from the kept inputs.

use burn::tensor::activation::{leaky_relu, relu};
use burn::tensor::{Device, Tensor, TensorData};

use crate::dense::{DenseActivation, DenseMlp};

/// An MLP with [`DenseMlp`]'s parameters, evaluated by Burn on `device`.
#[derive(Clone, Debug)]
pub struct BurnMlp {
    host: DenseMlp,
    device: Device,
}

/// What one forward pass of a [`BurnMlp`] keeps for its backward passes.
#[derive(Debug, Default)]
pub struct BurnCache {
    batch: usize,
    input: Vec<f32>,
    output: Vec<f32>,
    graph: Option<Graph>,
}

/// The recorded pass: leaves X and θ, output Y.
#[derive(Debug)]
struct Graph {
    x: Tensor<2>,
    theta: Tensor<1>,
    y: Tensor<2>,
}

impl Clone for BurnCache {
    /// The host side only: a clone's backward re-runs its forward.
    fn clone(&self) -> Self {
        Self {
            batch: self.batch,
            input: self.input.clone(),
            output: self.output.clone(),
            graph: None,
        }
    }
}

impl BurnCache {
    /// The network's output of the last forward pass, `batch × outputs`.
    pub fn output(&self) -> &[f32] {
        &self.output
    }
}

fn host<const D: usize>(values: Tensor<D>) -> Vec<f32> {
    values
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("an f32 tensor converts to f32 values")
}

impl BurnMlp {
    /// `net`'s architecture and parameters on `device` (which must record autodiff, as
    /// every device of [`crate::device`] does).
    pub fn from_dense(net: &DenseMlp, device: &Device) -> Self {
        Self {
            host: net.clone(),
            device: device.clone(),
        }
    }

    /// The host copy — architecture and parameters, the source of truth that every
    /// forward pass uploads.
    pub fn host(&self) -> &DenseMlp {
        &self.host
    }

    /// The host copy, mutable (parameter edits reach the device at the next pass).
    pub fn host_mut(&mut self) -> &mut DenseMlp {
        &mut self.host
    }

    /// The device the passes run on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    fn activate(&self, x: Tensor<2>) -> Tensor<2> {
        match self.host.activation() {
            DenseActivation::Relu => relu(x),
            DenseActivation::Tanh => x.tanh(),
            DenseActivation::LeakyRelu(alpha) => leaky_relu(x, f64::from(alpha)),
        }
    }

    /// Records a pass over `input` (`batch × inputs`).
    fn record(&self, input: &[f32], batch: usize) -> Graph {
        let (sizes, params) = (self.host.sizes(), self.host.params());
        let n_in = sizes[0];
        let theta = Tensor::<1>::from_data(
            TensorData::new(params.to_vec(), [params.len()]),
            &self.device,
        )
        .require_grad();
        let x =
            Tensor::<2>::from_data(TensorData::new(input.to_vec(), [batch, n_in]), &self.device)
                .require_grad();
        let mut h = x.clone();
        let mut offset = 0;
        let layers = sizes.len() - 1;
        for (l, w) in sizes.windows(2).enumerate() {
            let (i, o) = (w[0], w[1]);
            let weight = theta.clone().narrow(0, offset, i * o).reshape([i, o]);
            let bias = theta.clone().narrow(0, offset + i * o, o).reshape([1, o]);
            h = h.matmul(weight).add(bias);
            if l + 1 < layers {
                h = self.activate(h);
            }
            offset += i * o + o;
        }
        Graph { x, theta, y: h }
    }

    /// Forward pass of a batch (`x` is `batch × inputs`, row-major); the output is
    /// `cache.output()`.
    ///
    /// # Panics
    /// If `x` is not `batch × inputs`.
    pub fn forward(&self, x: &[f32], batch: usize, cache: &mut BurnCache) {
        let inputs = self.host.inputs();
        assert_eq!(x.len(), batch * inputs, "input is not batch × {inputs}");
        let graph = self.record(x, batch);
        cache.batch = batch;
        cache.input.clear();
        cache.input.extend_from_slice(x);
        cache.output = host(graph.y.clone());
        cache.graph = Some(graph);
    }

    /// One backward sweep from `d_output`: returns (∂L/∂θ, ∂L/∂X).
    fn sweep(&self, cache: &mut BurnCache, d_output: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let outputs = self.host.outputs();
        assert_eq!(d_output.len(), cache.batch * outputs, "d_output shape");
        let graph = match cache.graph.take() {
            Some(graph) => graph,
            None => self.record(&cache.input, cache.batch),
        };
        let d = Tensor::<2>::from_data(
            TensorData::new(d_output.to_vec(), [cache.batch, outputs]),
            &self.device,
        );
        let grads = graph.y.mul(d).sum().backward();
        let zero = |n: usize| vec![0.0; n];
        let d_theta = graph
            .theta
            .grad(&grads)
            .map_or_else(|| zero(self.host.params().len()), host);
        let d_x = graph
            .x
            .grad(&grads)
            .map_or_else(|| zero(cache.input.len()), host);
        (d_theta, d_x)
    }

    /// Back-propagates `d_output` (∂loss/∂output, `batch × outputs`) through the last
    /// forward pass and **adds** ∂loss/∂params to `grad`.
    ///
    /// # Panics
    /// If the shapes do not match the last forward pass.
    pub fn backward(&self, cache: &mut BurnCache, d_output: &[f32], grad: &mut [f32]) {
        assert_eq!(grad.len(), self.host.params().len(), "gradient length");
        let (d_theta, _) = self.sweep(cache, d_output);
        for (g, d) in grad.iter_mut().zip(d_theta) {
            *g += d;
        }
    }

    /// ∂(Σ d_output ⊙ y)/∂x of the last forward pass (`batch × inputs`).
    pub fn input_gradient(&self, cache: &mut BurnCache, d_output: &[f32]) -> Vec<f32> {
        self.sweep(cache, d_output).1
    }
}
