//! The uniform replay buffer of the off-policy algorithms (SAC, TD3, IDAC, CARSM):
//! preallocated `f32` columns, a ring once full, any number of extra per-transition
//! columns (IDAC stores the noise ξ its behaviour policy drew), uniform minibatches
//! drawn from a caller's RNG stream, and the whole content in checkpoints so that a
//! resumed run samples exactly what an uninterrupted one would.

use probrl_estimators::Rng;
use probrl_run::CheckpointError;

use crate::checkpoint::{Checkpointable, State, join};
use crate::error::TrainError;

/// A preallocated ring of transitions (s, a, r, s′, terminated, extras).
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    action_dim: usize,
    extra_dims: Vec<usize>,
    /// Transitions stored so far (saturates at `capacity`).
    len: usize,
    /// Where the next transition goes.
    next: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    /// 1 for a terminal transition (not a time limit), else 0.
    terminated: Vec<f32>,
    extras: Vec<Vec<f32>>,
}

/// A sampled minibatch, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Minibatch {
    /// Rows.
    pub len: usize,
    /// s, `len × obs_dim`.
    pub obs: Vec<f32>,
    /// a, `len × action_dim`.
    pub actions: Vec<f32>,
    /// r.
    pub rewards: Vec<f32>,
    /// s′, `len × obs_dim`.
    pub next_obs: Vec<f32>,
    /// 1 where s′ is terminal.
    pub terminated: Vec<f32>,
    /// The extra columns, `len × extra_dims[i]` each.
    pub extras: Vec<Vec<f32>>,
}

impl ReplayBuffer {
    /// A buffer for `capacity` transitions with these dimensions and extra columns.
    pub fn new(capacity: usize, obs_dim: usize, action_dim: usize, extra_dims: &[usize]) -> Self {
        Self {
            capacity,
            obs_dim,
            action_dim,
            extra_dims: extra_dims.to_vec(),
            len: 0,
            next: 0,
            obs: vec![0.0; capacity * obs_dim],
            next_obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity * action_dim],
            rewards: vec![0.0; capacity],
            terminated: vec![0.0; capacity],
            extras: extra_dims
                .iter()
                .map(|&d| vec![0.0; capacity * d])
                .collect(),
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no transition is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum transitions held.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Stores one transition, overwriting the oldest once full.
    ///
    /// # Panics
    /// If a slice has the wrong length (a programming error of the algorithm).
    pub fn push(
        &mut self,
        obs: &[f64],
        action: &[f32],
        reward: f64,
        next_obs: &[f64],
        terminated: bool,
        extras: &[&[f32]],
    ) {
        let (i, d, a) = (self.next, self.obs_dim, self.action_dim);
        assert_eq!(obs.len(), d, "observation length");
        assert_eq!(next_obs.len(), d, "next observation length");
        assert_eq!(action.len(), a, "action length");
        assert_eq!(extras.len(), self.extra_dims.len(), "extra columns");
        for (dst, &src) in self.obs[i * d..(i + 1) * d].iter_mut().zip(obs) {
            *dst = src as f32;
        }
        for (dst, &src) in self.next_obs[i * d..(i + 1) * d].iter_mut().zip(next_obs) {
            *dst = src as f32;
        }
        self.actions[i * a..(i + 1) * a].copy_from_slice(action);
        self.rewards[i] = reward as f32;
        self.terminated[i] = f32::from(u8::from(terminated));
        for ((column, &dim), values) in self.extras.iter_mut().zip(&self.extra_dims).zip(extras) {
            assert_eq!(values.len(), dim, "extra column length");
            column[i * dim..(i + 1) * dim].copy_from_slice(values);
        }
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// `batch` transitions drawn uniformly with replacement (as Stable-Baselines3) into
    /// `out`, reusing its allocations.
    ///
    /// # Panics
    /// If the buffer is empty.
    pub fn sample_into(&self, batch: usize, rng: &mut Rng, out: &mut Minibatch) {
        assert!(self.len > 0, "sampling an empty replay buffer");
        let (d, a) = (self.obs_dim, self.action_dim);
        out.len = batch;
        out.obs.clear();
        out.next_obs.clear();
        out.actions.clear();
        out.rewards.clear();
        out.terminated.clear();
        out.extras.resize_with(self.extras.len(), Vec::new);
        for e in &mut out.extras {
            e.clear();
        }
        for _ in 0..batch {
            let i = rng.below(self.len);
            out.obs.extend_from_slice(&self.obs[i * d..(i + 1) * d]);
            out.next_obs
                .extend_from_slice(&self.next_obs[i * d..(i + 1) * d]);
            out.actions
                .extend_from_slice(&self.actions[i * a..(i + 1) * a]);
            out.rewards.push(self.rewards[i]);
            out.terminated.push(self.terminated[i]);
            for ((dst, src), &dim) in out
                .extras
                .iter_mut()
                .zip(&self.extras)
                .zip(&self.extra_dims)
            {
                dst.extend_from_slice(&src[i * dim..(i + 1) * dim]);
            }
        }
    }
}

/// The filled part of the buffer: its length and write position (`key.len`,
/// `key.next`) and each column's first `len` rows (`key.obs`, `key.next_obs`,
/// `key.actions`, `key.rewards`, `key.terminated`, `key.extra0`, …); loading needs a
/// buffer of the same shape with room for them.
impl Checkpointable for ReplayBuffer {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        let (mut n, mut next) = (self.len, self.next);
        s.usize(&join(key, "len"), &mut n)?;
        s.usize(&join(key, "next"), &mut next)?;
        if n > self.capacity || next >= self.capacity.max(1) {
            return Err(CheckpointError::Invalid {
                key: join(key, "len"),
                reason: format!(
                    "{n} transitions (next at {next}) for a buffer with room for {}",
                    self.capacity
                ),
            }
            .into());
        }
        let (d, a) = (self.obs_dim, self.action_dim);
        s.tensor_prefix(&join(key, "obs"), &mut self.obs, n * d)?;
        s.tensor_prefix(&join(key, "next_obs"), &mut self.next_obs, n * d)?;
        s.tensor_prefix(&join(key, "actions"), &mut self.actions, n * a)?;
        s.tensor_prefix(&join(key, "rewards"), &mut self.rewards, n)?;
        s.tensor_prefix(&join(key, "terminated"), &mut self.terminated, n)?;
        for (k, (column, &dim)) in self.extras.iter_mut().zip(&self.extra_dims).enumerate() {
            s.tensor_prefix(&join(key, &format!("extra{k}")), column, n * dim)?;
        }
        self.len = n;
        self.next = next;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_sampling_and_checkpoint_round_trip() {
        let mut buffer = ReplayBuffer::new(3, 2, 1, &[2]);
        for t in 0..5 {
            let x = t as f64;
            buffer.push(
                &[x, -x],
                &[x as f32],
                x * 10.0,
                &[x + 1.0, 0.0],
                t == 4,
                &[&[x as f32, 1.0]],
            );
        }
        assert_eq!(buffer.len(), 3);
        // Transitions 2, 3, 4 remain (slot 0 holds 3, slot 1 holds 4, slot 2 holds 2).
        let mut batch = Minibatch::default();
        buffer.sample_into(200, &mut Rng::new(3), &mut batch);
        let mut seen: Vec<f32> = batch.rewards.clone();
        seen.sort_by(f32::total_cmp);
        seen.dedup();
        assert_eq!(seen, vec![20.0, 30.0, 40.0]);
        for r in 0..batch.len {
            let t = batch.rewards[r] / 10.0;
            assert_eq!(batch.obs[2 * r..2 * r + 2], [t, -t]);
            assert_eq!(batch.actions[r], t);
            assert_eq!(batch.next_obs[2 * r], t + 1.0);
            assert_eq!(batch.terminated[r], f32::from(u8::from(t == 4.0)));
            assert_eq!(batch.extras[0][2 * r..2 * r + 2], [t, 1.0]);
        }
        let mut ckpt = probrl_run::Checkpoint::default();
        crate::checkpoint::save(&mut buffer, "replay", &mut ckpt).unwrap();
        let mut restored = ReplayBuffer::new(3, 2, 1, &[2]);
        crate::checkpoint::load(&mut restored, "replay", &ckpt).unwrap();
        assert_eq!(restored, buffer);
        let mut small = ReplayBuffer::new(2, 2, 1, &[2]);
        assert!(crate::checkpoint::load(&mut small, "replay", &ckpt).is_err());
    }
}
