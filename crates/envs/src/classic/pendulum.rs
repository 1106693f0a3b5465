//! Pendulum-v1 as Gymnasium's `pendulum.py` (g = 10): swing up and balance.

use std::f64::consts::PI;

use probrl_rng::NumpyRng;

use super::{Dynamics, f32r};
use crate::render::{Canvas, Frame, rotate};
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

impl Pendulum {
    /// Gymnasium's `PendulumEnv.render` without its torque arrow (the `clockwise.png`
    /// image it scales to the last action): 500×500, the rod (red) from the pivot.
    fn draw(&self) -> Frame {
        let dim = 500.0;
        let scale = dim / (2.2 * 2.0);
        let offset = 250.0;
        let (rod_length, rod_width) = (scale, 0.2 * scale);
        let (l, r, t, b) = (0.0, rod_length, rod_width / 2.0, -rod_width / 2.0);
        let angle = self.state[0] + std::f64::consts::FRAC_PI_2;
        let rod: Vec<(f64, f64)> = [(l, b), (l, t), (r, t), (r, b)]
            .iter()
            .map(|&p| {
                let (x, y) = rotate(p, angle);
                (x + offset, y + offset)
            })
            .collect();
        let red = (204, 77, 77);
        let mut canvas = Canvas::new(500, 500, (255, 255, 255));
        canvas.aapolygon(&rod, red);
        canvas.filled_polygon(&rod, red);
        let o = offset as i32;
        let half = (rod_width / 2.0) as i32;
        canvas.aacircle(o, o, half, red);
        canvas.filled_circle(o, o, half, red);
        let (ex, ey) = rotate((rod_length, 0.0), angle);
        let (ex, ey) = ((ex + offset) as i32, (ey + offset) as i32);
        canvas.aacircle(ex, ey, half, red);
        canvas.filled_circle(ex, ey, half, red);
        let pivot = (0.05 * scale) as i32;
        canvas.aacircle(o, o, pivot, (0, 0, 0));
        canvas.filled_circle(o, o, pivot, (0, 0, 0));
        canvas.into_flipped()
    }
}

impl Dynamics for Pendulum {
    const RENDER_FPS: f64 = 30.0;
    const STATE_DIM: usize = 2;

    fn render(&self) -> Frame {
        self.draw()
    }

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
