//! CartPole-v0/v1 (Barto, Sutton & Anderson 1983) as in Gymnasium's `cartpole.py`, and
//! the continuous variant of dissertation §3.4.3.

use probrl_rng::NumpyRng;

use super::{Dynamics, f32r};
use crate::render::{Canvas, Frame, rotate};
use crate::space::{Action, Dtype, Space};

const GRAVITY: f64 = 9.8;
const MASS_CART: f64 = 1.0;
const MASS_POLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASS_POLE + MASS_CART;
const LENGTH: f64 = 0.5; // half the pole's length
const POLE_MASS_LENGTH: f64 = MASS_POLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
const TAU: f64 = 0.02;
const X_THRESHOLD: f64 = 2.4;

fn theta_threshold() -> f64 {
    12.0 * 2.0 * std::f64::consts::PI / 360.0
}

/// Cart-pole dynamics. With `continuous`, the action is a float32 box [−1, 1] and the
/// force is 10·clip(a, −1, 1) (`CartPoleContinuous-v0`); otherwise Discrete(2) pushes
/// with ±10.
#[derive(Clone, Debug, Default)]
pub struct CartPole {
    /// [x, x_dot, theta, theta_dot].
    pub state: [f64; 4],
    /// Steps taken after termination (Gymnasium's `steps_beyond_terminated`).
    steps_beyond_terminated: Option<u32>,
    continuous: bool,
}

impl CartPole {
    /// Discrete CartPole (v0 and v1 differ only in their time limit).
    pub fn discrete() -> Self {
        Self::default()
    }

    /// The continuous-force CartPole of §3.4.3.
    pub fn continuous() -> Self {
        Self {
            continuous: true,
            ..Self::default()
        }
    }
}

impl Dynamics for CartPole {
    const RENDER_FPS: f64 = 50.0;
    const STATE_DIM: usize = 4;

    fn observation_space(&self) -> Space {
        let t = theta_threshold();
        let high = [X_THRESHOLD * 2.0, f64::INFINITY, t * 2.0, f64::INFINITY].map(f32r);
        Space::Box {
            low: high.iter().map(|h| -h).collect(),
            high: high.to_vec(),
            dtype: Dtype::F32,
        }
    }

    fn action_space(&self) -> Space {
        if self.continuous {
            Space::uniform_box(-1.0, 1.0, 1)
        } else {
            Space::Discrete { n: 2 }
        }
    }

    fn reset(&mut self, rng: &mut NumpyRng) {
        for s in &mut self.state {
            *s = rng.uniform(-0.05, 0.05);
        }
        self.steps_beyond_terminated = None;
    }

    fn step(&mut self, action: Action<'_>, _rng: &mut NumpyRng) -> (f64, bool) {
        let [x, x_dot, theta, theta_dot] = self.state;
        let force = match action {
            Action::Continuous(a) => FORCE_MAG * f32r(a[0]).clamp(-1.0, 1.0),
            Action::Discrete(1) => FORCE_MAG,
            _ => -FORCE_MAG,
        };
        let costheta = theta.cos();
        let sintheta = theta.sin();
        let temp = (force + POLE_MASS_LENGTH * (theta_dot * theta_dot) * sintheta) / TOTAL_MASS;
        let thetaacc = (GRAVITY * sintheta - costheta * temp)
            / (LENGTH * (4.0 / 3.0 - MASS_POLE * (costheta * costheta) / TOTAL_MASS));
        let xacc = temp - POLE_MASS_LENGTH * thetaacc * costheta / TOTAL_MASS;
        // Explicit Euler, Gymnasium's default integrator.
        let x = x + TAU * x_dot;
        let x_dot = x_dot + TAU * xacc;
        let theta = theta + TAU * theta_dot;
        let theta_dot = theta_dot + TAU * thetaacc;
        self.state = [x, x_dot, theta, theta_dot];
        let t = theta_threshold();
        let terminated = !(-X_THRESHOLD..=X_THRESHOLD).contains(&x) || !(-t..=t).contains(&theta);
        let reward = if !terminated {
            1.0
        } else if self.steps_beyond_terminated.is_none() {
            self.steps_beyond_terminated = Some(0);
            1.0
        } else {
            // Stepping a terminated episode is undefined in Gymnasium; it returns 0.
            self.steps_beyond_terminated = self.steps_beyond_terminated.map(|s| s + 1);
            0.0
        };
        (reward, terminated)
    }

    fn observe(&self, obs: &mut [f64]) {
        for (o, s) in obs.iter_mut().zip(self.state) {
            *o = f32r(s);
        }
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64]) {
        self.state.copy_from_slice(state);
        self.steps_beyond_terminated = None;
    }

    /// Gymnasium's `CartPoleEnv.render`: 600×400, the cart (black) on the track line,
    /// the pole (brown) on its axle (blue).
    fn render(&self) -> Frame {
        let (width, height) = (600.0, 400.0);
        let scale = width / (X_THRESHOLD * 2.0);
        let (pole_width, pole_len) = (10.0, scale * (2.0 * LENGTH));
        let (cart_width, cart_height) = (50.0, 30.0);
        let mut canvas = Canvas::new(600, 400, (255, 255, 255));
        let (l, r, t, b) = (
            -cart_width / 2.0,
            cart_width / 2.0,
            cart_height / 2.0,
            -cart_height / 2.0,
        );
        let axle_offset = cart_height / 4.0;
        let cart_x = self.state[0] * scale + width / 2.0;
        let cart_y = 100.0;
        let cart: Vec<(f64, f64)> = [(l, b), (l, t), (r, t), (r, b)]
            .iter()
            .map(|&(x, y)| (x + cart_x, y + cart_y))
            .collect();
        canvas.aapolygon(&cart, (0, 0, 0));
        canvas.filled_polygon(&cart, (0, 0, 0));
        let (l, r, t, b) = (
            -pole_width / 2.0,
            pole_width / 2.0,
            pole_len - pole_width / 2.0,
            -pole_width / 2.0,
        );
        let pole: Vec<(f64, f64)> = [(l, b), (l, t), (r, t), (r, b)]
            .iter()
            .map(|&p| {
                let (x, y) = rotate(p, -self.state[2]);
                (x + cart_x, y + cart_y + axle_offset)
            })
            .collect();
        canvas.aapolygon(&pole, (202, 152, 101));
        canvas.filled_polygon(&pole, (202, 152, 101));
        let (ax, ay, ar) = (
            cart_x as i32,
            (cart_y + axle_offset) as i32,
            (pole_width / 2.0) as i32,
        );
        canvas.aacircle(ax, ay, ar, (129, 132, 203));
        canvas.filled_circle(ax, ay, ar, (129, 132, 203));
        canvas.hline(0, width as i32, cart_y as i32, (0, 0, 0));
        let _ = height;
        canvas.into_flipped()
    }
}
