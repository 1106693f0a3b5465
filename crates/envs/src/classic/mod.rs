//! Gymnasium's classic control tasks, ported line by line (same `f64` expression order,
//! the same `float32` roundings, NumPy's own random generator so that `reset(seed)`
//! draws Gymnasium's start state), behind one generic [`Classic`] environment that
//! owns seeding, action checks, observations and snapshots.

mod acrobot;
mod cartpole;
mod mountain_car;
mod pendulum;

pub use acrobot::Acrobot;
pub use cartpole::CartPole;
pub use mountain_car::{MountainCar, MountainCarContinuous};
pub use pendulum::Pendulum;

use probrl_rng::NumpyRng;

use crate::env::{Env, EnvError, Info, Snapshot, Transition, check_state, reseed};
use crate::render::Frame;
use crate::space::{Action, Space};

/// Rounds to `float32`, as `np.array(..., dtype=np.float32)` does.
#[inline]
pub(crate) fn f32r(x: f64) -> f64 {
    x as f32 as f64
}

/// The physics of one classic control task.
pub trait Dynamics: Clone + Send + Sync + 'static {
    /// Length of Gymnasium's `env.unwrapped.state`.
    const STATE_DIM: usize;
    /// The observation space.
    fn observation_space(&self) -> Space;
    /// The action space.
    fn action_space(&self) -> Space;
    /// Draws the start state.
    fn reset(&mut self, rng: &mut NumpyRng);
    /// One step with an action already checked against the action space; returns
    /// (reward, terminated).
    fn step(&mut self, action: Action<'_>, rng: &mut NumpyRng) -> (f64, bool);
    /// Writes the observation of the current state.
    fn observe(&self, obs: &mut [f64]);
    /// Gymnasium's `env.unwrapped.state`.
    fn state(&self) -> Vec<f64>;
    /// Sets the state from a checked vector of [`Dynamics::STATE_DIM`] finite values.
    fn set_state(&mut self, state: &[f64]);
    /// The current frame as Gymnasium's renderer draws it.
    fn render(&self) -> Frame;
    /// Gymnasium's `metadata["render_fps"]`.
    const RENDER_FPS: f64;
}

/// A classic control task as an [`Env`].
#[derive(Clone, Debug)]
pub struct Classic<D: Dynamics> {
    dynamics: D,
    /// NumPy's PCG64, seeded as Gymnasium seeds it: same seed, same start states.
    rng: NumpyRng,
    seeded: bool,
    ready: bool,
    obs: Vec<f64>,
    info: Info,
    observation_space: Space,
    action_space: Space,
}

impl<D: Dynamics> Classic<D> {
    /// Wraps `dynamics`; call `reset` before stepping.
    pub fn new(dynamics: D) -> Self {
        let observation_space = dynamics.observation_space();
        let action_space = dynamics.action_space();
        Self {
            obs: vec![0.0; observation_space.flat_dim()],
            dynamics,
            rng: NumpyRng::new(0),
            seeded: false,
            ready: false,
            info: Info::default(),
            observation_space,
            action_space,
        }
    }

    /// The task's dynamics.
    pub fn dynamics(&self) -> &D {
        &self.dynamics
    }
}

impl<D: Dynamics> Env for Classic<D> {
    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(&[f64], &Info), EnvError> {
        reseed(&mut self.rng, &mut self.seeded, seed);
        self.dynamics.reset(&mut self.rng);
        self.dynamics.observe(&mut self.obs);
        self.ready = true;
        Ok((&self.obs, &self.info))
    }

    fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError> {
        if !self.ready {
            return Err(EnvError::NotReset);
        }
        self.action_space.check_action(&action)?;
        let (reward, terminated) = self.dynamics.step(action, &mut self.rng);
        self.dynamics.observe(&mut self.obs);
        Ok(Transition {
            obs: &self.obs,
            reward,
            terminated,
            truncated: false,
            info: &self.info,
        })
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn snapshot(&self) -> Snapshot {
        Snapshot::new((
            self.dynamics.clone(),
            self.rng.clone(),
            self.seeded,
            self.ready,
        ))
    }

    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError> {
        let (dynamics, rng, seeded, ready) = snapshot.downcast::<(D, NumpyRng, bool, bool)>()?;
        self.dynamics = dynamics.clone();
        self.rng = rng.clone();
        self.seeded = *seeded;
        self.ready = *ready;
        self.dynamics.observe(&mut self.obs);
        Ok(())
    }

    fn state(&self) -> Vec<f64> {
        self.dynamics.state()
    }

    fn render(&mut self) -> Result<Frame, EnvError> {
        if !self.ready {
            return Err(EnvError::NotReset);
        }
        Ok(self.dynamics.render())
    }

    fn render_fps(&self) -> Option<f64> {
        Some(D::RENDER_FPS)
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        check_state(state, D::STATE_DIM)?;
        self.dynamics.set_state(state);
        self.dynamics.observe(&mut self.obs);
        self.ready = true;
        Ok(())
    }
}
