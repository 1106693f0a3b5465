//! Running normalisation of observations and rewards, as Stable-Baselines3's
//! `VecNormalize`: observations by their running mean and variance (clipped to
//! ±`clip`), rewards by the running standard deviation of the discounted return.

use crate::checkpoint::{Checkpointable, State, join};
use crate::error::TrainError;

/// Running mean and variance (Chan et al.'s parallel update, as SB3's
/// `RunningMeanStd`, initial count 1e-4).
#[derive(Clone, Debug, PartialEq)]
pub struct RunningMeanStd {
    /// Per-dimension mean.
    pub mean: Vec<f64>,
    /// Per-dimension variance.
    pub var: Vec<f64>,
    /// Observations folded in (fractional: it starts at 1e-4).
    pub count: f64,
}

impl RunningMeanStd {
    /// Statistics of `dims`-dimensional values: mean 0, variance 1.
    pub fn new(dims: usize) -> Self {
        Self {
            mean: vec![0.0; dims],
            var: vec![1.0; dims],
            count: 1e-4,
        }
    }

    /// Folds in a batch of rows (`n × dims`).
    pub fn update(&mut self, rows: &[f64]) {
        let d = self.mean.len();
        let n = (rows.len() / d) as f64;
        if n == 0.0 {
            return;
        }
        let mut batch_mean = vec![0.0; d];
        for row in rows.chunks_exact(d) {
            for (m, x) in batch_mean.iter_mut().zip(row) {
                *m += x / n;
            }
        }
        let mut batch_var = vec![0.0; d];
        for row in rows.chunks_exact(d) {
            for ((v, x), m) in batch_var.iter_mut().zip(row).zip(&batch_mean) {
                *v += (x - m).powi(2) / n;
            }
        }
        let total = self.count + n;
        for i in 0..d {
            let delta = batch_mean[i] - self.mean[i];
            let m2 = self.var[i] * self.count
                + batch_var[i] * n
                + delta * delta * self.count * n / total;
            self.mean[i] += delta * n / total;
            self.var[i] = m2 / total;
        }
        self.count = total;
    }
}

/// The mean (`key.mean`), variance (`key.var`) and count (`key.count`), each of this
/// run's dimensions.
impl Checkpointable for RunningMeanStd {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.f64s_exact(&join(key, "mean"), &mut self.mean)?;
        s.f64s_exact(&join(key, "var"), &mut self.var)?;
        s.f64(&join(key, "count"), &mut self.count)
    }
}

/// `VecNormalize`'s two normalisers, each optional.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    /// Observation statistics, if observations are normalised.
    pub obs: Option<RunningMeanStd>,
    /// Discounted-return statistics, if rewards are normalised.
    pub ret: Option<RunningMeanStd>,
    /// Each training copy's running discounted return.
    pub returns: Vec<f64>,
    /// Discount of the running return.
    pub gamma: f64,
    /// Clip of normalised observations.
    pub clip_obs: f64,
    /// Clip of normalised rewards.
    pub clip_reward: f64,
}

const EPS: f64 = 1e-8;

impl Normalizer {
    /// A normaliser for `n_envs` copies with `obs_dim` observations.
    pub fn new(
        normalize_obs: bool,
        normalize_reward: bool,
        obs_dim: usize,
        n_envs: usize,
        gamma: f64,
    ) -> Self {
        Self {
            obs: normalize_obs.then(|| RunningMeanStd::new(obs_dim)),
            ret: normalize_reward.then(|| RunningMeanStd::new(1)),
            returns: vec![0.0; n_envs],
            gamma,
            clip_obs: 10.0,
            clip_reward: 10.0,
        }
    }

    /// The normalised observation (a copy when observations are not normalised).
    pub fn obs(&self, obs: &[f64]) -> Vec<f64> {
        match &self.obs {
            None => obs.to_vec(),
            Some(s) => obs
                .iter()
                .zip(&s.mean)
                .zip(&s.var)
                .map(|((x, m), v)| {
                    ((x - m) / (v + EPS).sqrt()).clamp(-self.clip_obs, self.clip_obs)
                })
                .collect(),
        }
    }

    /// Folds one step's raw observations of every copy into the statistics.
    pub fn observe(&mut self, rows: &[f64]) {
        if let Some(s) = &mut self.obs {
            s.update(rows);
        }
    }

    /// The normalised reward of copy `i` (updating the return statistics), and the
    /// running return reset when its episode ended.
    pub fn reward(&mut self, i: usize, reward: f64, done: bool) -> f64 {
        let Some(s) = &mut self.ret else {
            return reward;
        };
        self.returns[i] = self.returns[i] * self.gamma + reward;
        s.update(&[self.returns[i]]);
        if done {
            self.returns[i] = 0.0;
        }
        (reward / (s.var[0] + EPS).sqrt()).clamp(-self.clip_reward, self.clip_reward)
    }
}

/// The observation statistics (`key.obs.…`) and return statistics (`key.ret.…`) that
/// are kept, and each copy's running return (`key.returns`); the on-policy loop keeps
/// them under `normalize`.
impl Checkpointable for Normalizer {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part(&join(key, "obs"), &mut self.obs)?;
        s.part(&join(key, "ret"), &mut self.ret)?;
        s.f64s_exact(&join(key, "returns"), &mut self.returns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_statistics_equal_the_batch_statistics() {
        let rows: Vec<f64> = (0..40)
            .map(|i| (i as f64 * 0.37).sin() * 3.0 + 1.0)
            .collect();
        let mut s = RunningMeanStd::new(2);
        for chunk in rows.chunks(6) {
            s.update(chunk);
        }
        for d in 0..2 {
            let column: Vec<f64> = rows.iter().skip(d).step_by(2).copied().collect();
            let mean = column.iter().sum::<f64>() / 20.0;
            let var = column.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 20.0;
            // The 1e-4 prior count moves the statistics by about 1e-5.
            assert!((s.mean[d] - mean).abs() < 1e-4, "{} vs {mean}", s.mean[d]);
            assert!((s.var[d] - var).abs() < 1e-3, "{} vs {var}", s.var[d]);
        }
    }
}
