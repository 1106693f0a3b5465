//! The `Env` trait, mirroring Gymnasium 1.x's `reset` / `step`.

use std::any::Any;
use std::sync::Arc;

use crate::space::{Action, Space};

/// What went wrong with an environment call.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// An environment ID that is not registered.
    #[error("unknown environment `{id}`{}", suggestion(.close))]
    UnknownId {
        /// The ID asked for.
        id: String,
        /// Registered IDs that are close to it.
        close: Vec<String>,
    },
    /// An action outside the action space (wrong type, length, range, or not finite).
    #[error("invalid action: {0}")]
    InvalidAction(String),
    /// `step` before `reset`.
    #[error("call reset() before step()")]
    NotReset,
    /// A state vector of the wrong length or with non-finite values.
    #[error("invalid state: {0}")]
    InvalidState(String),
    /// A snapshot taken from a different kind of environment.
    #[error("snapshot does not belong to this environment ({0})")]
    WrongSnapshot(String),
    /// The environment produced a NaN or infinite value.
    #[error("environment produced a non-finite value: {0}")]
    NonFinite(String),
    /// A known environment this build does not include (a cargo feature is off).
    #[error("{0}")]
    Unavailable(String),
    /// A library the environment loads at run time is missing or of another version
    /// (MuJoCo, for the Python package); the message says what to install.
    #[error("{0}")]
    MissingLibrary(String),
    /// The Gymnasium bridge failed (Python error, missing package or feature).
    #[error("gymnasium bridge: {0}")]
    Bridge(String),
}

fn suggestion(close: &[String]) -> String {
    if close.is_empty() {
        "; run `probrl env list` for the registered IDs".into()
    } else {
        format!("; did you mean {}?", close.join(", "))
    }
}

/// Gymnasium's `info` dict: named numbers (reward terms and the like) and named arrays
/// (Humanoid-v5's tendon lengths and velocities). Empty for the classic control tasks.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Info {
    /// (key, value) pairs in insertion order.
    pub entries: Vec<(&'static str, f64)>,
    /// (key, values) pairs for the array-valued keys, in insertion order.
    pub arrays: Vec<(&'static str, Vec<f64>)>,
}

impl Info {
    /// The value under `key`.
    pub fn get(&self, key: &str) -> Option<f64> {
        self.entries
            .iter()
            .find(|(k, _)| *k == key)
            .map(|&(_, v)| v)
    }

    /// The array under `key`.
    pub fn get_array(&self, key: &str) -> Option<&[f64]> {
        self.arrays
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, v)| v.as_slice())
    }

    /// Removes every entry and array.
    pub fn clear(&mut self) {
        self.entries.clear();
        self.arrays.clear();
    }
}

/// The result of one `step`: observation, reward, termination and truncation flags.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// The new observation.
    pub obs: &'a [f64],
    /// The reward of the step.
    pub reward: f64,
    /// The episode reached a terminal state of the MDP.
    pub terminated: bool,
    /// The episode was cut short (time limit).
    pub truncated: bool,
    /// Extra information.
    pub info: &'a Info,
}

impl<'a> Transition<'a> {
    /// A non-truncated transition, or [`EnvError::NonFinite`] if the observation or the
    /// reward holds a NaN or an infinity (a physics engine that blew up).
    pub fn checked(
        obs: &'a [f64],
        reward: f64,
        terminated: bool,
        info: &'a Info,
    ) -> Result<Self, EnvError> {
        if let Some(i) = obs.iter().position(|x| !x.is_finite()) {
            return Err(EnvError::NonFinite(format!(
                "observation[{i}] = {}",
                obs[i]
            )));
        }
        if !reward.is_finite() {
            return Err(EnvError::NonFinite(format!("reward = {reward}")));
        }
        Ok(Self {
            obs,
            reward,
            terminated,
            truncated: false,
            info,
        })
    }
}

/// An opaque, cheap-to-clone copy of an environment's complete state, including its RNG.
#[derive(Clone)]
pub struct Snapshot(Arc<dyn Any + Send + Sync>);

impl Snapshot {
    /// Wraps a state.
    pub fn new<T: Any + Send + Sync>(state: T) -> Self {
        Snapshot(Arc::new(state))
    }

    /// The state, if it has type `T`.
    pub fn downcast<T: Any>(&self) -> Result<&T, EnvError> {
        self.0
            .downcast_ref::<T>()
            .ok_or_else(|| EnvError::WrongSnapshot(std::any::type_name::<T>().to_string()))
    }
}

impl std::fmt::Debug for Snapshot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Snapshot(..)")
    }
}

/// A Gymnasium-style environment.
pub trait Env: Send {
    /// The observation space.
    fn observation_space(&self) -> &Space;
    /// The action space.
    fn action_space(&self) -> &Space;
    /// Starts an episode. `Some(seed)` reseeds the environment's RNG (Gymnasium's
    /// `reset(seed=...)`); `None` continues its stream (a never-seeded environment
    /// seeds itself from OS entropy, as Gymnasium does).
    fn reset(&mut self, seed: Option<u64>) -> Result<(&[f64], &Info), EnvError>;
    /// Advances one step.
    fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError>;
    /// The current observation.
    fn observation(&self) -> &[f64];
    /// An exact copy of the full state (dynamics, RNG, wrapper counters).
    fn snapshot(&self) -> Snapshot;
    /// Restores a state taken by [`Env::snapshot`] on an environment of the same kind.
    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError>;
    /// The physical state vector Gymnasium keeps in `env.unwrapped.state`.
    fn state(&self) -> Vec<f64>;
    /// Sets the physical state (and the observation derived from it), marking the
    /// environment as reset.
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError>;
    /// The current frame as Gymnasium's `render_mode="rgb_array"` draws it; an error
    /// for an environment without a renderer, or before `reset`. Mutable because
    /// drawing can advance what only the pictures show (LunarLander's exhaust fades
    /// with every frame drawn, as in Gymnasium).
    fn render(&mut self) -> Result<crate::render::Frame, EnvError> {
        Err(EnvError::Unavailable(
            "this environment cannot render (classic control and Box2D tasks can)".into(),
        ))
    }
    /// Turns on what Gymnasium does only when a `render_mode` is set (LunarLander's
    /// exhaust particles, which never touch the lander); call it before `reset` on an
    /// environment whose frames you will draw. Observations, rewards and episodes stay
    /// the same bit for bit. A no-op where rendering keeps no such state.
    fn set_rendering(&mut self, _rendering: bool) {}
    /// Renders from the model's camera `name` (Gymnasium's `camera_name`, e.g. the
    /// MuJoCo tasks' `"track"`, which follows the body) instead of the default view; an
    /// error where the environment has no camera of that name.
    fn set_camera(&mut self, name: &str) -> Result<(), EnvError> {
        Err(EnvError::Unavailable(format!(
            "this environment has no camera `{name}` (the MuJoCo tasks name theirs)"
        )))
    }
    /// Frames per second of its videos (Gymnasium's `metadata["render_fps"]`), where it
    /// renders.
    fn render_fps(&self) -> Option<f64> {
        None
    }
}

/// Gymnasium's seeding rule for `reset(seed)`: `Some(seed)` restarts NumPy's generator
/// from `seed`; `None` continues it, except that a never-seeded environment first
/// seeds itself from OS entropy.
pub(crate) fn reseed(rng: &mut probrl_rng::NumpyRng, seeded: &mut bool, seed: Option<u64>) {
    match seed {
        Some(s) => *rng = probrl_rng::NumpyRng::new(s as u128),
        None if !*seeded => *rng = probrl_rng::NumpyRng::new(probrl_rng::entropy_seed() as u128),
        None => {}
    }
    *seeded = true;
}

/// Checks a state vector's length and finiteness.
pub fn check_state(state: &[f64], len: usize) -> Result<(), EnvError> {
    if state.len() != len {
        return Err(EnvError::InvalidState(format!(
            "expected {len} values, got {}",
            state.len()
        )));
    }
    if let Some(i) = state.iter().position(|v| !v.is_finite()) {
        return Err(EnvError::InvalidState(format!(
            "state[{i}] is {}",
            state[i]
        )));
    }
    Ok(())
}
