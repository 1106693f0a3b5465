//! Multi-layer perceptrons with a chosen activation, seeded from probrl's own RNG so
//! initialisation is reproducible, and with an exact forward-mode tangent (JVP) whose
//! result is itself differentiable in the weights (what RELAX's variance loss needs,
//! since Burn has no double backward).

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::{leaky_relu, relu};
use burn::tensor::{Device, Tensor, TensorData};
use probrl_estimators::Rng;

/// Element-wise non-linearity between layers.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Activation {
    /// max(0, x).
    #[default]
    Relu,
    /// tanh(x).
    Tanh,
    /// max(αx, x), α = 0.2 in the dissertation's VAEs.
    LeakyRelu(f64),
    /// x.
    Identity,
}

impl Activation {
    /// Applies the activation.
    pub fn forward<const D: usize>(self, x: Tensor<D>) -> Tensor<D> {
        match self {
            Activation::Relu => relu(x),
            Activation::Tanh => x.tanh(),
            Activation::LeakyRelu(slope) => leaky_relu(x, slope),
            Activation::Identity => x,
        }
    }

    /// Applies the activation to pre-activation `x` and pushes the tangent `dx` through
    /// it: returns (act(x), act'(x) ⊙ dx).
    pub fn forward_with_tangent<const D: usize>(
        self,
        x: Tensor<D>,
        dx: Tensor<D>,
    ) -> (Tensor<D>, Tensor<D>) {
        match self {
            Activation::Relu => {
                let mask = x.clone().greater_elem(0.0).float();
                (relu(x), dx.mul(mask))
            }
            Activation::Tanh => {
                let y = x.tanh();
                let slope = y.clone().powf_scalar(2.0).neg().add_scalar(1.0);
                (y, dx.mul(slope))
            }
            Activation::LeakyRelu(alpha) => {
                let positive = x.clone().greater_elem(0.0).float();
                // slope = α + (1 − α)·1[x > 0]
                let slope = positive.mul_scalar(1.0 - alpha).add_scalar(alpha);
                (leaky_relu(x, alpha), dx.mul(slope))
            }
            Activation::Identity => (x, dx),
        }
    }
}

/// Shape and activations of an [`Mlp`].
#[derive(Clone, Debug, PartialEq)]
pub struct MlpConfig {
    /// Input width.
    pub input: usize,
    /// Hidden layer widths (e.g. `[10, 10]` for the policies of §2.4.4).
    pub hidden: Vec<usize>,
    /// Output width.
    pub output: usize,
    /// Activation after each hidden layer.
    pub activation: Activation,
}

impl MlpConfig {
    /// A config with ReLU hidden layers.
    pub fn new(input: usize, hidden: &[usize], output: usize) -> Self {
        Self {
            input,
            hidden: hidden.to_vec(),
            output,
            activation: Activation::Relu,
        }
    }

    /// The same config with another hidden activation.
    pub fn with_activation(mut self, activation: Activation) -> Self {
        self.activation = activation;
        self
    }

    /// Builds the network. Weights and biases are U(−1/√fan_in, 1/√fan_in) (PyTorch's
    /// `nn.Linear` default) drawn from `rng`, so the same seed gives the same network.
    pub fn init(&self, rng: &mut Rng, device: &Device) -> Mlp {
        let widths: Vec<usize> = std::iter::once(self.input)
            .chain(self.hidden.iter().copied())
            .chain(std::iter::once(self.output))
            .collect();
        let layers = widths
            .windows(2)
            .map(|w| {
                let (fan_in, fan_out) = (w[0], w[1]);
                let bound = 1.0 / (fan_in as f64).sqrt();
                let mut draw = |n: usize| -> Vec<f32> {
                    (0..n)
                        .map(|_| ((2.0 * rng.uniform() - 1.0) * bound) as f32)
                        .collect()
                };
                let weight = Tensor::<2>::from_data(
                    TensorData::new(draw(fan_in * fan_out), [fan_in, fan_out]),
                    device,
                );
                let bias =
                    Tensor::<1>::from_data(TensorData::new(draw(fan_out), [fan_out]), device);
                Linear {
                    weight: Param::from_tensor(weight),
                    bias: Some(Param::from_tensor(bias)),
                }
            })
            .collect();
        Mlp {
            layers,
            activation: self.activation,
        }
    }
}

/// A fully connected network: Linear → activation → … → Linear (no output activation).
#[derive(Module, Debug)]
pub struct Mlp {
    /// The affine layers, input first.
    pub layers: Vec<Linear>,
    /// The hidden activation.
    #[module(skip)]
    pub activation: Activation,
}

impl Mlp {
    /// Forward pass on `[batch, input]`.
    pub fn forward(&self, input: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        let mut x = input;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = self.activation.forward(x);
            }
        }
        x
    }

    /// Forward pass with a tangent: returns (f(x), J_f(x)·dx) for `x`, `dx` of shape
    /// `[batch, input]`. Both outputs are differentiable in the weights.
    pub fn forward_with_tangent(
        &self,
        input: Tensor<2>,
        tangent: Tensor<2>,
    ) -> (Tensor<2>, Tensor<2>) {
        let last = self.layers.len() - 1;
        let (mut x, mut dx) = (input, tangent);
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            dx = dx.matmul(layer.weight.val());
            if i < last {
                (x, dx) = self.activation.forward_with_tangent(x, dx);
            }
        }
        (x, dx)
    }

    /// Number of scalar parameters.
    pub fn num_parameters(&self) -> usize {
        self.num_params()
    }
}
