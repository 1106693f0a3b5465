//! # probrl-envs
//!
//! Environments that behave like Gymnasium 1.x's — same dynamics, rewards,
//! termination, truncation, spaces and IDs — natively in Rust, with exact snapshots of
//! their full state (for ARSM-MC's pseudo-action rollouts) and parallel vectorised
//! stepping.
//!
//! ```
//! use probrl_envs::{Action, make};
//! let mut env = make("CartPole-v1").unwrap();
//! env.reset(Some(0)).unwrap();
//! let mut total = 0.0;
//! loop {
//!     let t = env.step(Action::Discrete(1)).unwrap();
//!     total += t.reward;
//!     if t.terminated || t.truncated {
//!         break;
//!     }
//! }
//! assert!(total >= 1.0);
//! ```
//!
//! Observations are `f64` slices holding exactly the values Gymnasium returns: where
//! Gymnasium returns `float32` arrays (all classic control tasks) the values are
//! rounded to `f32`. The physics runs in `f64` as Gymnasium's does.

#[cfg(feature = "box2d")]
pub mod box2d;
pub mod classic;
pub mod env;
#[cfg(feature = "gymnasium")]
pub mod gym_bridge;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod registry;
pub mod render;
pub mod rollout;
pub mod space;
pub mod vector;
pub mod wrappers;

pub use env::{Env, EnvError, Info, Snapshot, Transition};

/// Whether the physics engines' warnings are silenced (`--quiet`).
static QUIET: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Silences (or restores) the physics engines' warnings — MuJoCo's, each distinct one
/// printed once to stderr otherwise — for `--quiet` runs. Errors are always printed.
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, std::sync::atomic::Ordering::Relaxed);
}

/// Whether [`set_quiet`] silenced the warnings.
pub fn quiet() -> bool {
    QUIET.load(std::sync::atomic::Ordering::Relaxed)
}
pub use registry::{EnvSpec, make, make_unwrapped, registry};
pub use space::{Action, Dtype, Space};
pub use vector::{VecEnv, available_threads};
pub use wrappers::{DiscretizeActions, TimeLimit, bin_values};
