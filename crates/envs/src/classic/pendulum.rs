//! Pendulum-v1 as Gymnasium's `pendulum.py` (g = 10): swing up and balance.

use std::f64::consts::PI;

use probrl_rng::NumpyRng;

use super::{Dynamics, f32r};
use crate::space::{Action, Dtype, Space};

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;

/// (x + π) mod 2π − π with Python's floor modulo.
fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

/// Inverted pendulum with torque in [−2, 2].
#[derive(Clone, Debug, Default)]
pub struct Pendulum {
    /// [theta, theta_dot].
    pub state: [f64; 2],
}

impl Dynamics for Pendulum {
    const STATE_DIM: usize = 2;

    fn observation_space(&self) -> Space {
        let high = [1.0, 1.0, MAX_SPEED];
        Space::Box {
            low: high.iter().map(|h| -h).collect(),
            high: high.to_vec(),
            dtype: Dtype::F32,
        }
    }

    fn action_space(&self) -> Space {
        Space::uniform_box(-MAX_TORQUE, MAX_TORQUE, 1)
    }

    fn reset(&mut self, rng: &mut NumpyRng) {
        self.state = [rng.uniform(-PI, PI), rng.uniform(-1.0, 1.0)];
    }

    fn step(&mut self, action: Action<'_>, _rng: &mut NumpyRng) -> (f64, bool) {
        let Action::Continuous(values) = action else {
            unreachable!("checked against a Box")
        };
        let [th, thdot] = self.state;
        // np.clip on the float32 action array keeps float32; NumPy 2 keeps float32 for
        // float32 × Python float.
        let u = (values[0] as f32).clamp(-MAX_TORQUE as f32, MAX_TORQUE as f32);
        // NumPy evaluates float32 `u ** 2` with powf, which is not always u·u.
        // (black_box keeps LLVM from folding powf(u, 2) into u·u.)
        let u_cost = 0.001f32 * u.powf(std::hint::black_box(2.0));
        let costs = angle_normalize(th).powi(2) + 0.1 * (thdot * thdot) + u_cost as f64;
        // 3.0 / (m * l ** 2) * u: a Python float times a float32 stays float32.
        let torque = (3.0 / (M * L * L)) as f32 * u;
        let newthdot = thdot + (3.0 * G / (2.0 * L) * th.sin() + torque as f64) * DT;
        let newthdot = newthdot.clamp(-MAX_SPEED, MAX_SPEED);
        let newth = th + newthdot * DT;
        self.state = [newth, newthdot];
        (-costs, false)
    }

    fn observe(&self, obs: &mut [f64]) {
        let [theta, thetadot] = self.state;
        obs[0] = f32r(theta.cos());
        obs[1] = f32r(theta.sin());
        obs[2] = f32r(thetadot);
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64]) {
        self.state.copy_from_slice(state);
    }
}
