//! Acrobot-v1 (Sutton 1996; Gymnasium's `acrobot.py`, "book" dynamics, RK4 over dt =
//! 0.2 with the torque held constant).

use std::f64::consts::PI;

use probrl_rng::NumpyRng;

use super::{Dynamics, f32r};
use crate::render::{Canvas, Frame, rotate};
use crate::space::{Action, Dtype, Space};

const DT: f64 = 0.2;
const LINK_LENGTH_1: f64 = 1.0;
/// The second link's length (only the renderer reads it: the dynamics use the centre of mass).
const LINK_LENGTH_2: f64 = 1.0;
const LINK_MASS_1: f64 = 1.0;
const LINK_MASS_2: f64 = 1.0;
const LINK_COM_POS_1: f64 = 0.5;
const LINK_COM_POS_2: f64 = 0.5;
const LINK_MOI: f64 = 1.0;
const MAX_VEL_1: f64 = 4.0 * PI;
const MAX_VEL_2: f64 = 9.0 * PI;
const AVAIL_TORQUE: [f64; 3] = [-1.0, 0.0, 1.0];

/// Two-link pendulum swing-up.
#[derive(Clone, Debug, Default)]
pub struct Acrobot {
    /// [theta1, theta2, dtheta1, dtheta2].
    pub state: [f64; 4],
}

/// The time derivative of [theta1, theta2, dtheta1, dtheta2, torque].
fn dsdt(s: [f64; 5]) -> [f64; 5] {
    let (m1, m2, l1, lc1, lc2, i1, i2, g) = (
        LINK_MASS_1,
        LINK_MASS_2,
        LINK_LENGTH_1,
        LINK_COM_POS_1,
        LINK_COM_POS_2,
        LINK_MOI,
        LINK_MOI,
        9.8,
    );
    let [theta1, theta2, dtheta1, dtheta2, a] = s;
    let d1 =
        m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + 2.0 * l1 * lc2 * theta2.cos()) + i1 + i2;
    let d2 = m2 * (lc2 * lc2 + l1 * lc2 * theta2.cos()) + i2;
    let phi2 = m2 * lc2 * g * (theta1 + theta2 - PI / 2.0).cos();
    let phi1 = -m2 * l1 * lc2 * (dtheta2 * dtheta2) * theta2.sin()
        - 2.0 * m2 * l1 * lc2 * dtheta2 * dtheta1 * theta2.sin()
        + (m1 * lc1 + m2 * l1) * g * (theta1 - PI / 2.0).cos()
        + phi2;
    let ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * (dtheta1 * dtheta1) * theta2.sin() - phi2)
        / (m2 * (lc2 * lc2) + i2 - (d2 * d2) / d1);
    let ddtheta1 = -(d2 * ddtheta2 + phi1) / d1;
    [dtheta1, dtheta2, ddtheta1, ddtheta2, 0.0]
}

/// One classical Runge–Kutta step of size `dt`, element by element as numpy does.
fn rk4(y0: [f64; 5], dt: f64) -> [f64; 5] {
    let dt2 = dt / 2.0;
    let add =
        |y: [f64; 5], h: f64, k: [f64; 5]| std::array::from_fn::<f64, 5, _>(|i| y[i] + h * k[i]);
    let k1 = dsdt(y0);
    let k2 = dsdt(add(y0, dt2, k1));
    let k3 = dsdt(add(y0, dt2, k2));
    let k4 = dsdt(add(y0, dt, k3));
    std::array::from_fn(|i| y0[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

/// Gymnasium's `wrap`: shifts x into [m, M] by multiples of M − m.
fn wrap(mut x: f64, m: f64, big_m: f64) -> f64 {
    let diff = big_m - m;
    while x > big_m {
        x -= diff;
    }
    while x < m {
        x += diff;
    }
    x
}

impl Acrobot {
    /// Gymnasium's `AcrobotEnv.render`: 500×500, the target height line, two links
    /// (teal) with their joints (yellow).
    fn draw(&self) -> Frame {
        let s = self.state;
        let bound = LINK_LENGTH_1 + LINK_LENGTH_2 + 0.2;
        let scale = 500.0 / (bound * 2.0);
        let offset = 250.0;
        let mut canvas = Canvas::new(500, 500, (255, 255, 255));
        let p1 = (
            -LINK_LENGTH_1 * s[0].cos() * scale,
            LINK_LENGTH_1 * s[0].sin() * scale,
        );
        // Gymnasium reverses each point's coordinates: (x, y) = (p[1], p[0]).
        let joints = [(0.0, 0.0), (p1.1, p1.0)];
        let thetas = [s[0] - PI / 2.0, s[0] + s[1] - PI / 2.0];
        let lengths = [LINK_LENGTH_1 * scale, LINK_LENGTH_2 * scale];
        canvas.line(
            (-2.2 * scale + offset, scale + offset),
            (2.2 * scale + offset, scale + offset),
            (0, 0, 0),
        );
        for ((&(x, y), &th), &len) in joints.iter().zip(&thetas).zip(&lengths) {
            let (x, y) = (x + offset, y + offset);
            let (l, r, t, b) = (0.0, len, 0.1 * scale, -0.1 * scale);
            let link: Vec<(f64, f64)> = [(l, b), (l, t), (r, t), (r, b)]
                .iter()
                .map(|&p| {
                    let (px, py) = rotate(p, th);
                    (px + x, py + y)
                })
                .collect();
            canvas.aapolygon(&link, (0, 204, 204));
            canvas.filled_polygon(&link, (0, 204, 204));
            let r = (0.1 * scale) as i32;
            canvas.aacircle(x as i32, y as i32, r, (204, 204, 0));
            canvas.filled_circle(x as i32, y as i32, r, (204, 204, 0));
        }
        canvas.into_flipped()
    }
}

impl Dynamics for Acrobot {
    const RENDER_FPS: f64 = 15.0;
    const STATE_DIM: usize = 4;

    fn render(&self) -> Frame {
        self.draw()
    }

    fn observation_space(&self) -> Space {
        let high = [1.0, 1.0, 1.0, 1.0, MAX_VEL_1, MAX_VEL_2].map(f32r);
        Space::Box {
            low: high.iter().map(|h| -h).collect(),
            high: high.to_vec(),
            dtype: Dtype::F32,
        }
    }

    fn action_space(&self) -> Space {
        Space::Discrete { n: 3 }
    }

    fn reset(&mut self, rng: &mut NumpyRng) {
        // Gymnasium draws float64 and stores `.astype(np.float32)`.
        for s in &mut self.state {
            *s = f32r(rng.uniform(-0.1, 0.1));
        }
    }

    fn step(&mut self, action: Action<'_>, _rng: &mut NumpyRng) -> (f64, bool) {
        let Action::Discrete(a) = action else {
            unreachable!("checked against Discrete(3)")
        };
        let [t1, t2, d1, d2] = self.state;
        let ns = rk4([t1, t2, d1, d2, AVAIL_TORQUE[a]], DT);
        self.state = [
            wrap(ns[0], -PI, PI),
            wrap(ns[1], -PI, PI),
            ns[2].clamp(-MAX_VEL_1, MAX_VEL_1),
            ns[3].clamp(-MAX_VEL_2, MAX_VEL_2),
        ];
        let [s0, s1, ..] = self.state;
        let terminated = -s0.cos() - (s1 + s0).cos() > 1.0;
        (if terminated { 0.0 } else { -1.0 }, terminated)
    }

    fn observe(&self, obs: &mut [f64]) {
        let [s0, s1, s2, s3] = self.state;
        let values = [s0.cos(), s0.sin(), s1.cos(), s1.sin(), s2, s3];
        for (o, v) in obs.iter_mut().zip(values) {
            *o = f32r(v);
        }
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64]) {
        self.state.copy_from_slice(state);
    }
}
