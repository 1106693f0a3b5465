//! Adam and RMSProp, configured by name and learning rate.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, RmsPropConfig};
use burn::tensor::Tensor;

/// Which optimiser.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OptimizerKind {
    /// Adam (Kingma & Ba 2014).
    #[default]
    Adam,
    /// RMSProp (Tieleman & Hinton 2012).
    RmsProp,
}

impl std::str::FromStr for OptimizerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "adam" => Ok(Self::Adam),
            "rmsprop" => Ok(Self::RmsProp),
            other => Err(format!("unknown optimizer `{other}`; known: adam, rmsprop")),
        }
    }
}

/// An optimiser and its learning rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OptimizerConfig {
    /// Adam or RMSProp.
    pub kind: OptimizerKind,
    /// Step size.
    pub learning_rate: f64,
}

impl OptimizerConfig {
    /// Adam with learning rate `lr`.
    pub fn adam(learning_rate: f64) -> Self {
        Self {
            kind: OptimizerKind::Adam,
            learning_rate,
        }
    }

    /// Builds the optimiser.
    pub fn init(&self) -> Optimizer {
        let inner = match self.kind {
            // ε = 1e-8 as in TensorFlow/PyTorch rather than Burn's 1e-5.
            OptimizerKind::Adam => AdamConfig::new().with_epsilon(1e-8).init(),
            OptimizerKind::RmsProp => RmsPropConfig::new().init(),
        };
        Optimizer {
            inner,
            learning_rate: self.learning_rate,
        }
    }
}

/// A stateful optimiser for one module.
pub struct Optimizer {
    inner: burn::optim::ModuleOptimizer,
    learning_rate: f64,
}

impl Optimizer {
    /// Back-propagates `loss` and takes one descent step on `module`.
    pub fn minimize<M: Module>(&mut self, module: M, loss: Tensor<1>) -> M {
        let grads = loss.backward();
        let grads = GradientsParams::from_grads(grads, &module);
        self.inner.step(self.learning_rate, module, grads)
    }

    /// The learning rate.
    pub fn learning_rate(&self) -> f64 {
        self.learning_rate
    }
}
