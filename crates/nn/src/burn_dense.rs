//! [`BurnMlp`]: the network of [`DenseMlp`](crate::DenseMlp) — the same flat parameter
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
    sizes: Vec<usize>,
    activation: DenseActivation,
    params: Vec<f32>,
    device: Device,
}

/// What one forward pass of a [`BurnMlp`] keeps for its backward passes.
#[derive(Debug, Default)]
pub struct BurnCache {
    batch: usize,
    input: Vec<f32>,
    output: Vec<f32>,
    graph: Option<Graph>,
    /// ∂L/∂X of the last backward and the ∂L/∂Y it came from.
    input_grad: Option<(Vec<f32>, Vec<f32>)>,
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
            input_grad: self.input_grad.clone(),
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
            sizes: net.sizes().to_vec(),
            activation: net.activation(),
            params: net.params().to_vec(),
            device: device.clone(),
        }
    }

    /// Layer widths, input first.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// The hidden activation.
    pub fn activation(&self) -> DenseActivation {
        self.activation
    }

    /// The flat parameters (host copy, the source of truth).
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The flat parameters, mutable; the next forward pass uploads them.
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Replaces the parameters; errors if the length differs.
    pub fn set_params(&mut self, params: &[f32]) -> Result<(), String> {
        if params.len() != self.params.len() {
            return Err(format!(
                "{} parameters for a network of {:?} that has {}",
                params.len(),
                self.sizes,
                self.params.len()
            ));
        }
        self.params.copy_from_slice(params);
        Ok(())
    }

    /// The device the passes run on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    fn activate(&self, x: Tensor<2>) -> Tensor<2> {
        match self.activation {
            DenseActivation::Relu => relu(x),
            DenseActivation::Tanh => x.tanh(),
            DenseActivation::LeakyRelu(alpha) => leaky_relu(x, f64::from(alpha)),
        }
    }

    /// Records a pass over `input` (`batch × inputs`).
    fn record(&self, input: &[f32], batch: usize) -> Graph {
        let n_in = self.sizes[0];
        let theta = Tensor::<1>::from_data(
            TensorData::new(self.params.clone(), [self.params.len()]),
            &self.device,
        )
        .require_grad();
        let x =
            Tensor::<2>::from_data(TensorData::new(input.to_vec(), [batch, n_in]), &self.device)
                .require_grad();
        let mut h = x.clone();
        let mut offset = 0;
        let layers = self.sizes.len() - 1;
        for (l, w) in self.sizes.windows(2).enumerate() {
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
        assert_eq!(
            x.len(),
            batch * self.sizes[0],
            "input is not batch × {}",
            self.sizes[0]
        );
        let graph = self.record(x, batch);
        cache.batch = batch;
        cache.input.clear();
        cache.input.extend_from_slice(x);
        cache.output = host(graph.y.clone());
        cache.graph = Some(graph);
        cache.input_grad = None;
    }

    /// One backward sweep from `d_output`: returns (∂L/∂θ, ∂L/∂X).
    fn sweep(&self, cache: &mut BurnCache, d_output: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let outputs = *self.sizes.last().expect("at least two sizes");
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
            .map_or_else(|| zero(self.params.len()), host);
        let d_x = graph
            .x
            .grad(&grads)
            .map_or_else(|| zero(cache.input.len()), host);
        cache.input_grad = Some((d_output.to_vec(), d_x.clone()));
        (d_theta, d_x)
    }

    /// Back-propagates `d_output` (∂loss/∂output, `batch × outputs`) through the last
    /// forward pass and **adds** ∂loss/∂params to `grad`.
    ///
    /// # Panics
    /// If the shapes do not match the last forward pass.
    pub fn backward(&self, cache: &mut BurnCache, d_output: &[f32], grad: &mut [f32]) {
        assert_eq!(grad.len(), self.params.len(), "gradient length");
        let (d_theta, _) = self.sweep(cache, d_output);
        for (g, d) in grad.iter_mut().zip(d_theta) {
            *g += d;
        }
    }

    /// ∂(Σ d_output ⊙ y)/∂x of the last forward pass (`batch × inputs`).
    pub fn input_gradient(&self, cache: &mut BurnCache, d_output: &[f32]) -> Vec<f32> {
        if let Some((seen, d_x)) = &cache.input_grad
            && seen == d_output
        {
            return d_x.clone();
        }
        self.sweep(cache, d_output).1
    }
}
