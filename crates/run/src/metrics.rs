//! Running statistics a training loop reports: the moving average of evaluation
//! returns (Fig 2.3) and the gradient variance by exponential moving averages (Fig A.3,
//! A.4).

use std::collections::VecDeque;

use crate::checkpoint::Checkpoint;
use crate::error::CheckpointError;

/// The mean of the last `window` values.
#[derive(Clone, Debug, PartialEq)]
pub struct MovingAverage {
    window: usize,
    values: VecDeque<f64>,
}

impl MovingAverage {
    /// An empty window of `window` values.
    pub fn new(window: usize) -> Self {
        Self {
            window,
            values: VecDeque::with_capacity(window),
        }
    }

    /// Adds a value, dropping the oldest beyond the window.
    pub fn push(&mut self, value: f64) {
        if self.values.len() == self.window {
            self.values.pop_front();
        }
        self.values.push_back(value);
    }

    /// The mean of the values held (NaN when empty).
    pub fn mean(&self) -> f64 {
        self.values.iter().sum::<f64>() / self.values.len() as f64
    }

    /// Whether the window is full.
    pub fn is_full(&self) -> bool {
        self.values.len() == self.window
    }

    /// Stores the window under `name`.
    pub fn save(&self, name: &str, ckpt: &mut Checkpoint) {
        ckpt.put_f64s(name, &self.values.iter().copied().collect::<Vec<_>>());
    }

    /// Restores what [`MovingAverage::save`] stored.
    pub fn load(&mut self, name: &str, ckpt: &Checkpoint) -> Result<(), CheckpointError> {
        self.values = ckpt.f64s(name)?.iter().copied().collect();
        Ok(())
    }
}

/// The dissertation's gradient variance: exponential moving averages (decay 0.99) of
/// each parameter's gradient and squared gradient; variance = m₂ − m₁², averaged over
/// all parameters. Also the authors' code's variant, the mean of log(variance + 1e-20).
#[derive(Clone, Debug, PartialEq)]
pub struct GradientVariance {
    decay: f64,
    first: Vec<f64>,
    second: Vec<f64>,
}

impl GradientVariance {
    /// A tracker with moving-average decay `decay` (0.99 for Fig 2.3, 0.999 for A.3).
    pub fn new(decay: f64) -> Self {
        Self {
            decay,
            first: Vec::new(),
            second: Vec::new(),
        }
    }

    /// Folds in one gradient without summarising (for large models, where the
    /// per-parameter logarithms of [`GradientVariance::update`] would cost more than
    /// the moments; call [`GradientVariance::summary`] when a value is wanted).
    pub fn accumulate(&mut self, gradient: &[f32]) {
        if self.first.len() != gradient.len() {
            self.first = vec![0.0; gradient.len()];
            self.second = vec![0.0; gradient.len()];
        }
        let (d, w) = (self.decay, 1.0 - self.decay);
        for ((m1, m2), &g) in self.first.iter_mut().zip(&mut self.second).zip(gradient) {
            let g = g as f64;
            *m1 = d * *m1 + w * g;
            *m2 = d * *m2 + w * g * g;
        }
    }

    /// (mean variance, mean log variance) of the moments so far.
    pub fn summary(&self) -> (f64, f64) {
        let (mut sum, mut sum_log) = (0.0, 0.0);
        for (m1, m2) in self.first.iter().zip(&self.second) {
            let var = (*m2 - *m1 * *m1).max(0.0);
            sum += var;
            sum_log += (var + 1e-20).ln();
        }
        let n = self.first.len().max(1) as f64;
        (sum / n, sum_log / n)
    }

    /// Folds in one gradient; returns (mean variance, mean log variance).
    pub fn update(&mut self, gradient: &[f32]) -> (f64, f64) {
        if self.first.len() != gradient.len() {
            self.first = vec![0.0; gradient.len()];
            self.second = vec![0.0; gradient.len()];
        }
        let (d, w) = (self.decay, 1.0 - self.decay);
        let (mut sum, mut sum_log) = (0.0, 0.0);
        for ((m1, m2), &g) in self.first.iter_mut().zip(&mut self.second).zip(gradient) {
            let g = g as f64;
            *m1 = d * *m1 + w * g;
            *m2 = d * *m2 + w * g * g;
            let var = (*m2 - *m1 * *m1).max(0.0);
            sum += var;
            sum_log += (var + 1e-20).ln();
        }
        let n = gradient.len().max(1) as f64;
        (sum / n, sum_log / n)
    }

    /// Stores the moments under `name.first` / `name.second`.
    pub fn save(&self, name: &str, ckpt: &mut Checkpoint) {
        ckpt.put_f64s(&format!("{name}.first"), &self.first);
        ckpt.put_f64s(&format!("{name}.second"), &self.second);
    }

    /// Restores what [`GradientVariance::save`] stored.
    pub fn load(&mut self, name: &str, ckpt: &Checkpoint) -> Result<(), CheckpointError> {
        self.first = ckpt.f64s(&format!("{name}.first"))?.to_vec();
        self.second = ckpt.f64s(&format!("{name}.second"))?.to_vec();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variance_of_a_constant_gradient_vanishes_and_of_noise_approaches_its_variance() {
        let mut v = GradientVariance::new(0.99);
        for _ in 0..5000 {
            v.update(&[1.5, -2.0]);
        }
        assert!(v.update(&[1.5, -2.0]).0 < 1e-12);
        let mut v = GradientVariance::new(0.99);
        let mut rng = probrl_rng::Rng::new(1);
        let mut last = 0.0;
        for _ in 0..5000 {
            last = v.update(&[(2.0 * rng.normal()) as f32]).0;
        }
        // EMA variance of N(0, 4) noise: 4·(1 − w) ± sampling noise.
        assert!((last - 4.0).abs() < 1.5, "{last}");
        let mut m = MovingAverage::new(3);
        for x in [1.0, 2.0, 3.0, 4.0] {
            m.push(x);
        }
        assert_eq!(m.mean(), 3.0);
    }
}
