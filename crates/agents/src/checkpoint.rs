//! An agent's state in a checkpoint, described once for both directions.
//!
//! Each agent, and each part it holds (a network with its optimiser, a temperature, a
//! replay buffer, running statistics), lists its state in one
//! [`Checkpointable::state`]: every entry with its key and its kind (an integer, a
//! value, a vector of a fixed or a free length, a part under a key of its own). Saving
//! walks that list writing, loading walks the same list reading, so the keys and kinds
//! of the two directions cannot drift apart, and a checkpoint that does not fit — one
//! written for another config, architecture or version — is a typed
//! [`CheckpointError`] that names the entry.

use probrl_nn::{FlatOptimizer, Net, NnError};
use probrl_run::metrics::{GradientVariance, MovingAverage};
use probrl_run::{Checkpoint, CheckpointError};

use crate::error::TrainError;

/// A checkpoint being written or read by [`Checkpointable::state`].
pub enum State<'a> {
    /// Saving: every entry is written into this checkpoint.
    Save(&'a mut Checkpoint),
    /// Loading: every entry is read back from this checkpoint.
    Load(&'a Checkpoint),
}

/// State that goes into a checkpoint and comes back from one.
pub trait Checkpointable {
    /// Writes (saving) or reads back (loading) this state's entries, under `key`.
    /// Loading fails with [`TrainError::Checkpoint`] when an entry does not fit (or
    /// with the error of what restoring it runs, an environment's replay).
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError>;
}

/// `key.part`, or `part` alone under the empty key.
pub fn join(key: &str, part: &str) -> String {
    if key.is_empty() {
        part.to_string()
    } else {
        format!("{key}.{part}")
    }
}

/// An error of the network crate about the entry `key`.
fn invalid(key: &str, e: NnError) -> CheckpointError {
    CheckpointError::Invalid {
        key: key.into(),
        reason: e.to_string(),
    }
}

/// `found` values stored at `key` where `expected` are needed.
fn shape(key: &str, expected: usize, found: usize) -> Result<(), CheckpointError> {
    if expected == found {
        Ok(())
    } else {
        Err(CheckpointError::Shape {
            key: key.into(),
            expected,
            found,
        })
    }
}

impl State<'_> {
    /// Whether this walk reads a checkpoint (the parts that rebuild derived state after
    /// loading ask this).
    pub fn is_loading(&self) -> bool {
        matches!(self, Self::Load(_))
    }

    /// A part under `key` (its own entries are `key.…`).
    pub fn part<T: Checkpointable + ?Sized>(
        &mut self,
        key: &str,
        part: &mut T,
    ) -> Result<(), TrainError> {
        part.state(key, self)
    }

    /// Parts numbered from one: `critic1`, `critic2`, … for `key = "critic"`.
    pub fn numbered<T: Checkpointable>(
        &mut self,
        key: &str,
        parts: &mut [T],
    ) -> Result<(), TrainError> {
        for (i, part) in parts.iter_mut().enumerate() {
            part.state(&format!("{key}{}", i + 1), self)?;
        }
        Ok(())
    }

    /// An integer.
    pub fn u64(&mut self, key: &str, value: &mut u64) -> Result<(), TrainError> {
        match self {
            Self::Save(c) => c.put_u64(key, *value),
            Self::Load(c) => *value = c.u64(key)?,
        }
        Ok(())
    }

    /// A count kept as an integer.
    pub fn usize(&mut self, key: &str, value: &mut usize) -> Result<(), TrainError> {
        let mut v = *value as u64;
        self.u64(key, &mut v)?;
        *value = usize::try_from(v).map_err(|_| CheckpointError::WrongKind {
            key: key.into(),
            expected: "a count this machine can hold",
        })?;
        Ok(())
    }

    /// A text value.
    pub fn string(&mut self, key: &str, value: &mut String) -> Result<(), TrainError> {
        match self {
            Self::Save(c) => c.put_str(key, value),
            Self::Load(c) => *value = c.str(key)?.to_string(),
        }
        Ok(())
    }

    /// One `f64` (kept as a vector of length one).
    pub fn f64(&mut self, key: &str, value: &mut f64) -> Result<(), TrainError> {
        self.f64s_exact(key, std::slice::from_mut(value))
    }

    /// `f64` values of a length fixed by the state (a length error otherwise).
    pub fn f64s_exact(&mut self, key: &str, values: &mut [f64]) -> Result<(), TrainError> {
        match self {
            Self::Save(c) => c.put_f64s(key, values),
            Self::Load(c) => {
                let stored = c.f64s(key)?;
                shape(key, values.len(), stored.len())?;
                values.copy_from_slice(stored);
            }
        }
        Ok(())
    }

    /// `f64` values of any length (a history, running sums that start empty).
    pub fn f64s(&mut self, key: &str, values: &mut Vec<f64>) -> Result<(), TrainError> {
        match self {
            Self::Save(c) => c.put_f64s(key, values),
            Self::Load(c) => *values = c.f64s(key)?.to_vec(),
        }
        Ok(())
    }

    /// `f32` values of a length fixed by the state.
    pub fn tensor_exact(&mut self, key: &str, values: &mut [f32]) -> Result<(), TrainError> {
        match self {
            Self::Save(c) => c.put_tensor(key, values),
            Self::Load(c) => {
                let stored = c.tensor(key)?;
                shape(key, values.len(), stored.len())?;
                values.copy_from_slice(stored);
            }
        }
        Ok(())
    }

    /// The first `len` `f32` values of `values` (a buffer filled up to `len`); loading
    /// needs exactly `len` stored and room for them.
    pub fn tensor_prefix(
        &mut self,
        key: &str,
        values: &mut [f32],
        len: usize,
    ) -> Result<(), TrainError> {
        match self {
            Self::Save(c) => c.put_tensor(key, &values[..len]),
            Self::Load(c) => {
                let stored = c.tensor(key)?;
                shape(key, len, stored.len())?;
                if len > values.len() {
                    return Err(CheckpointError::Invalid {
                        key: key.into(),
                        reason: format!("{len} values do not fit in {}", values.len()),
                    }
                    .into());
                }
                values[..len].copy_from_slice(stored);
            }
        }
        Ok(())
    }
}

/// A network's parameters: `key.params`.
impl Checkpointable for Net {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        let key = join(key, "params");
        match s {
            State::Save(c) => c.put_tensor(&key, self.params()),
            State::Load(c) => self
                .set_params(c.tensor(&key)?)
                .map_err(|e| invalid(&key, e))?,
        }
        Ok(())
    }
}

/// An optimiser's step count and moments: `key.step`, `key.first`, `key.second`.
impl Checkpointable for FlatOptimizer {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        let (step, first, second) = (join(key, "step"), join(key, "first"), join(key, "second"));
        match s {
            State::Save(c) => {
                let (n, m1, m2) = FlatOptimizer::state(self);
                c.put_u64(&step, n);
                c.put_tensor(&first, m1);
                c.put_tensor(&second, m2);
            }
            State::Load(c) => self
                .set_state(c.u64(&step)?, c.tensor(&first)?, c.tensor(&second)?)
                .map_err(|e| invalid(&first, e))?,
        }
        Ok(())
    }
}

/// The run crate's trackers, which save and load themselves under a key: the window of
/// evaluation returns ([`MovingAverage`], `key`) and the gradient variance
/// ([`GradientVariance`], `key.first`, `key.second`).
macro_rules! saved_by_the_run_crate {
    ($($ty:ty),+) => {$(
        impl Checkpointable for $ty {
            fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
                match s {
                    State::Save(c) => self.save(key, c),
                    State::Load(c) => self.load(key, c)?,
                }
                Ok(())
            }
        }
    )+};
}

saved_by_the_run_crate!(MovingAverage, GradientVariance);

/// A part that may be absent (a config without a baseline): its entries when present.
impl<T: Checkpointable> Checkpointable for Option<T> {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        match self {
            Some(part) => part.state(key, s),
            None => Ok(()),
        }
    }
}

/// Saves `part` into a new checkpoint entry set.
pub fn save<T: Checkpointable + ?Sized>(
    part: &mut T,
    key: &str,
    ckpt: &mut Checkpoint,
) -> Result<(), TrainError> {
    part.state(key, &mut State::Save(ckpt))
}

/// Loads `part` back from a checkpoint.
pub fn load<T: Checkpointable + ?Sized>(
    part: &mut T,
    key: &str,
    ckpt: &Checkpoint,
) -> Result<(), TrainError> {
    part.state(key, &mut State::Load(ckpt))
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Toy {
        steps: u64,
        mean: f64,
        weights: Vec<f32>,
        history: Vec<f64>,
    }

    impl Checkpointable for Toy {
        fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
            s.u64(&join(key, "steps"), &mut self.steps)?;
            s.f64(&join(key, "mean"), &mut self.mean)?;
            s.tensor_exact(&join(key, "weights"), &mut self.weights)?;
            s.f64s(&join(key, "history"), &mut self.history)
        }
    }

    fn toy(seed: u64) -> Toy {
        Toy {
            steps: seed,
            mean: seed as f64 * 0.5,
            weights: vec![seed as f32; 3],
            history: (0..seed).map(|i| i as f64).collect(),
        }
    }

    #[test]
    fn the_same_walk_saves_and_loads() {
        let mut ckpt = Checkpoint::default();
        let mut parts = [toy(3), toy(5)];
        State::Save(&mut ckpt).numbered("toy", &mut parts).unwrap();
        assert_eq!(ckpt.u64("toy2.steps").unwrap(), 5);
        let mut back = [toy(0), toy(0)];
        State::Load(&ckpt).numbered("toy", &mut back).unwrap();
        for (a, b) in parts.iter().zip(&back) {
            assert_eq!((a.steps, a.mean), (b.steps, b.mean));
            assert_eq!((&a.weights, &a.history), (&b.weights, &b.history));
        }
    }

    #[test]
    fn entries_that_do_not_fit_name_themselves() {
        let mut ckpt = Checkpoint::default();
        save(&mut toy(2), "toy", &mut ckpt).unwrap();
        let mut wider = toy(2);
        wider.weights = vec![0.0; 4];
        let error = |part: &mut Toy, key: &str, ckpt: &Checkpoint| match load(part, key, ckpt) {
            Err(TrainError::Checkpoint(e)) => e,
            other => panic!("expected a checkpoint error, got {other:?}"),
        };
        assert_eq!(
            error(&mut wider, "toy", &ckpt),
            CheckpointError::Shape {
                key: "toy.weights".into(),
                expected: 4,
                found: 3
            }
        );
        assert_eq!(
            error(&mut toy(2), "other", &ckpt),
            CheckpointError::Missing {
                key: "other.steps".into()
            }
        );
        ckpt.put_str("toy.steps", "many");
        assert!(matches!(
            error(&mut toy(2), "toy", &ckpt),
            CheckpointError::WrongKind { .. }
        ));
    }
}
