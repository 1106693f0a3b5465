//! MountainCar-v0 and MountainCarContinuous-v0 (Moore 1990), as Gymnasium's
//! `mountain_car.py` and `continuous_mountain_car.py`.
//!
//! The continuous task stores its state as `float32` after the first step and mixes
//! `float32` and `float64` arithmetic exactly as NumPy 2 (NEP 50) does for its code;
//! [`MountainCarContinuous`] reproduces those roundings.

use probrl_rng::NumpyRng;

use super::{Dynamics, f32r};
use crate::render::{Canvas, Frame, rotate};
use crate::space::{Action, Dtype, Space};

const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;

fn observation_box() -> Space {
    Space::Box {
        low: vec![f32r(MIN_POSITION), f32r(-MAX_SPEED)],
        high: vec![f32r(MAX_POSITION), f32r(MAX_SPEED)],
        dtype: Dtype::F32,
    }
}

/// Gymnasium's `MountainCarEnv.render` (and the continuous task's, with its own goal):
/// 600×400, the hill, the car (black) with its wheels (grey), the flag (yellow) at
/// `goal`.
fn draw(position: f64, goal: f64) -> Frame {
    let height = |x: f64| (3.0 * x).sin() * 0.45 + 0.55;
    let scale = 600.0 / (MAX_POSITION - MIN_POSITION);
    let (car_width, car_height) = (40.0, 20.0);
    let mut canvas = Canvas::new(600, 400, (255, 255, 255));
    // np.linspace(min, max, 100).
    let track: Vec<(f64, f64)> = (0..100)
        .map(|i| {
            let x = MIN_POSITION + (MAX_POSITION - MIN_POSITION) * i as f64 / 99.0;
            ((x - MIN_POSITION) * scale, height(x) * scale)
        })
        .collect();
    canvas.aalines(&track, (0, 0, 0));
    let clearance = 10.0;
    let (l, r, t, b) = (-car_width / 2.0, car_width / 2.0, car_height, 0.0);
    let tilt = (3.0 * position).cos();
    let place = |p: (f64, f64)| {
        let (x, y) = rotate(p, tilt);
        (
            x + (position - MIN_POSITION) * scale,
            y + clearance + height(position) * scale,
        )
    };
    let car: Vec<(f64, f64)> = [(l, b), (l, t), (r, t), (r, b)]
        .into_iter()
        .map(place)
        .collect();
    canvas.aapolygon(&car, (0, 0, 0));
    canvas.filled_polygon(&car, (0, 0, 0));
    for c in [(car_width / 4.0, 0.0), (-car_width / 4.0, 0.0)] {
        let (x, y) = place(c);
        let r = (car_height / 2.5) as i32;
        canvas.aacircle(x as i32, y as i32, r, (128, 128, 128));
        canvas.filled_circle(x as i32, y as i32, r, (128, 128, 128));
    }
    let flag_x = ((goal - MIN_POSITION) * scale) as i32;
    let flag_y1 = (height(goal) * scale) as i32;
    let flag_y2 = flag_y1 + 50;
    canvas.vline(flag_x, flag_y1, flag_y2, (0, 0, 0));
    let flag = [
        (f64::from(flag_x), f64::from(flag_y2)),
        (f64::from(flag_x), f64::from(flag_y2 - 10)),
        (f64::from(flag_x + 25), f64::from(flag_y2 - 5)),
    ];
    canvas.aapolygon(&flag, (204, 204, 0));
    canvas.filled_polygon(&flag, (204, 204, 0));
    canvas.into_flipped()
}

/// Discrete mountain car: push left, none, right.
#[derive(Clone, Debug, Default)]
pub struct MountainCar {
    /// [position, velocity].
    pub state: [f64; 2],
}

impl Dynamics for MountainCar {
    const RENDER_FPS: f64 = 30.0;
    const STATE_DIM: usize = 2;

    fn render(&self) -> Frame {
        draw(self.state[0], 0.5)
    }

    fn observation_space(&self) -> Space {
        observation_box()
    }

    fn action_space(&self) -> Space {
        Space::Discrete { n: 3 }
    }

    fn reset(&mut self, rng: &mut NumpyRng) {
        self.state = [rng.uniform(-0.6, -0.4), 0.0];
    }

    fn step(&mut self, action: Action<'_>, _rng: &mut NumpyRng) -> (f64, bool) {
        let Action::Discrete(a) = action else {
            unreachable!("checked against Discrete(3)")
        };
        let [mut position, mut velocity] = self.state;
        velocity += (a as f64 - 1.0) * 0.001 + (3.0 * position).cos() * -0.0025;
        velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
        position += velocity;
        position = position.clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        self.state = [position, velocity];
        (-1.0, position >= 0.5 && velocity >= 0.0)
    }

    fn observe(&self, obs: &mut [f64]) {
        obs[0] = f32r(self.state[0]);
        obs[1] = f32r(self.state[1]);
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64]) {
        self.state.copy_from_slice(state);
    }
}

/// A NumPy scalar or Python float, enough of NEP 50 for this environment: `Weak` is a
/// Python float, which takes the other operand's precision.
#[derive(Clone, Copy, Debug)]
enum Num {
    F32(f32),
    F64(f64),
    Weak(f64),
}

impl Num {
    fn value(self) -> f64 {
        match self {
            Num::F32(v) => v as f64,
            Num::F64(v) | Num::Weak(v) => v,
        }
    }

    fn add(self, other: Num) -> Num {
        match (self, other) {
            (Num::F32(a), Num::F32(b)) => Num::F32(a + b),
            (Num::F32(a), Num::Weak(b)) | (Num::Weak(b), Num::F32(a)) => Num::F32(a + b as f32),
            (Num::Weak(a), Num::Weak(b)) => Num::Weak(a + b),
            (a, b) => Num::F64(a.value() + b.value()),
        }
    }

    /// `self > c` for a Python float constant `c` (cast to `float32` against a float32).
    fn gt(self, c: f64) -> bool {
        match self {
            Num::F32(v) => v > c as f32,
            Num::F64(v) | Num::Weak(v) => v > c,
        }
    }

    fn lt(self, c: f64) -> bool {
        match self {
            Num::F32(v) => v < c as f32,
            Num::F64(v) | Num::Weak(v) => v < c,
        }
    }

    fn ge(self, c: f64) -> bool {
        !self.lt(c)
    }

    fn eq(self, c: f64) -> bool {
        match self {
            Num::F32(v) => v == c as f32,
            Num::F64(v) | Num::Weak(v) => v == c,
        }
    }
}

/// Continuous mountain car: force in [−1, 1] (float32), reward 100 at the goal minus
/// 0.1·a².
#[derive(Clone, Debug, Default)]
pub struct MountainCarContinuous {
    /// [position, velocity].
    pub state: [f64; 2],
    /// Whether the state is a `float32` array (true after any step).
    float32_state: bool,
}

impl Dynamics for MountainCarContinuous {
    const RENDER_FPS: f64 = 30.0;
    const STATE_DIM: usize = 2;

    fn render(&self) -> Frame {
        draw(self.state[0], 0.45)
    }

    fn observation_space(&self) -> Space {
        observation_box()
    }

    fn action_space(&self) -> Space {
        Space::uniform_box(-1.0, 1.0, 1)
    }

    fn reset(&mut self, rng: &mut NumpyRng) {
        self.state = [rng.uniform(-0.6, -0.4), 0.0];
        self.float32_state = false;
    }

    fn step(&mut self, action: Action<'_>, _rng: &mut NumpyRng) -> (f64, bool) {
        let Action::Continuous(values) = action else {
            unreachable!("checked against a Box")
        };
        let a = values[0] as f32; // Gymnasium actions are float32 arrays
        let scalar = |v: f64| {
            if self.float32_state {
                Num::F32(v as f32)
            } else {
                Num::F64(v)
            }
        };
        let mut position = scalar(self.state[0]);
        let mut velocity = scalar(self.state[1]);
        // force = min(max(action[0], -1.0), 1.0): Python's min/max keep the winner's type.
        let force = if a < -1.0 {
            Num::Weak(-1.0)
        } else if a > 1.0 {
            Num::Weak(1.0)
        } else {
            Num::F32(a)
        };
        let three_position = match position {
            Num::F32(p) => (3.0f32 * p) as f64,
            other => 3.0 * other.value(),
        };
        let gravity_term = 0.0025 * three_position.cos(); // a Python float
        let push = match force {
            Num::F32(f) => Num::F32(f * 0.0015f32 - gravity_term as f32),
            other => Num::Weak(other.value() * 0.0015 - gravity_term),
        };
        velocity = velocity.add(push);
        if velocity.gt(MAX_SPEED) {
            velocity = Num::Weak(MAX_SPEED);
        }
        if velocity.lt(-MAX_SPEED) {
            velocity = Num::Weak(-MAX_SPEED);
        }
        position = position.add(velocity);
        if position.gt(MAX_POSITION) {
            position = Num::Weak(MAX_POSITION);
        }
        if position.lt(MIN_POSITION) {
            position = Num::Weak(MIN_POSITION);
        }
        if position.eq(MIN_POSITION) && velocity.lt(0.0) {
            velocity = Num::Weak(0.0);
        }
        let terminated = position.ge(0.45) && velocity.ge(0.0);
        let mut reward = if terminated { 100.0 } else { 0.0 };
        reward -= (a as f64).powi(2) * 0.1;
        self.state = [f32r(position.value()), f32r(velocity.value())];
        self.float32_state = true;
        (reward, terminated)
    }

    fn observe(&self, obs: &mut [f64]) {
        obs[0] = f32r(self.state[0]);
        obs[1] = f32r(self.state[1]);
    }

    fn state(&self) -> Vec<f64> {
        self.state.to_vec()
    }

    fn set_state(&mut self, state: &[f64]) {
        // A state set from outside is a float64 array, as `np.array(state)` would be.
        self.state.copy_from_slice(state);
        self.float32_state = false;
    }
}
