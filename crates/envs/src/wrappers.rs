//! Wrappers: Gymnasium's `TimeLimit`, and the action discretisation of §3.4.

use crate::env::{Env, EnvError, Info, Snapshot, Transition};
use crate::space::{Action, Space};

/// Truncates episodes after `max_episode_steps` steps (Gymnasium's `TimeLimit`).
pub struct TimeLimit {
    inner: Box<dyn Env>,
    max_episode_steps: usize,
    elapsed: usize,
}

impl TimeLimit {
    /// Wraps `inner`.
    pub fn new(inner: Box<dyn Env>, max_episode_steps: usize) -> Self {
        Self {
            inner,
            max_episode_steps,
            elapsed: 0,
        }
    }

    /// Steps taken in the current episode.
    pub fn elapsed_steps(&self) -> usize {
        self.elapsed
    }
}

impl Env for TimeLimit {
    fn observation_space(&self) -> &Space {
        self.inner.observation_space()
    }

    fn action_space(&self) -> &Space {
        self.inner.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(&[f64], &Info), EnvError> {
        self.elapsed = 0;
        self.inner.reset(seed)
    }

    fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError> {
        let mut t = self.inner.step(action)?;
        self.elapsed += 1;
        if self.elapsed >= self.max_episode_steps {
            t.truncated = true;
        }
        Ok(t)
    }

    fn observation(&self) -> &[f64] {
        self.inner.observation()
    }

    fn snapshot(&self) -> Snapshot {
        Snapshot::new((self.inner.snapshot(), self.elapsed))
    }

    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError> {
        let (inner, elapsed) = snapshot.downcast::<(Snapshot, usize)>()?;
        self.inner.restore(inner)?;
        self.elapsed = *elapsed;
        Ok(())
    }

    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.elapsed = 0;
        self.inner.set_state(state)
    }

    fn render(&mut self) -> Result<crate::render::Frame, EnvError> {
        self.inner.render()
    }

    fn set_rendering(&mut self, rendering: bool) {
        self.inner.set_rendering(rendering)
    }

    fn set_camera(&mut self, name: &str) -> Result<(), EnvError> {
        self.inner.set_camera(name)
    }

    fn render_fps(&self) -> Option<f64> {
        self.inner.render_fps()
    }
}

/// The `categories` values of [`DiscretizeActions`]'s bins on [low, high]: bin i is
/// low + (high − low)·(u_i + 1)/2 with u_i = (2i − C + 1)/(C − 1) on [−1, 1] (§3.4).
/// Agents that act on a Box space with a discrete policy send these values.
pub fn bin_values(low: f64, high: f64, categories: usize) -> Vec<f64> {
    (0..categories)
        .map(|i| {
            let unit = (2.0 * i as f64 - categories as f64 + 1.0) / (categories as f64 - 1.0);
            low + (high - low) * (unit + 1.0) / 2.0
        })
        .collect()
}

/// Turns a bounded `Box` action space with K dimensions into `MultiDiscrete([C; K])`:
/// category i of a dimension with bounds [l, h] is l + (h − l)·i/(C − 1), which for
/// [−1, 1] is the set {(−C+1)/(C−1), (−C+3)/(C−1), …, 1} of §3.4. With K = 1 a
/// `Discrete` action is accepted too.
pub struct DiscretizeActions {
    inner: Box<dyn Env>,
    categories: usize,
    grid: Vec<Vec<f64>>,
    action_space: Space,
    buffer: Vec<f64>,
}

impl DiscretizeActions {
    /// Wraps `inner` with `categories ≥ 2` bins per dimension.
    pub fn new(inner: Box<dyn Env>, categories: usize) -> Result<Self, EnvError> {
        let (low, high) = match inner.action_space() {
            Space::Box { low, high, .. } => (low.clone(), high.clone()),
            other => {
                return Err(EnvError::InvalidAction(format!(
                    "DiscretizeActions needs a Box action space, not {other}"
                )));
            }
        };
        if categories < 2 {
            return Err(EnvError::InvalidAction(format!(
                "need at least 2 bins per dimension, got {categories}"
            )));
        }
        if low.iter().chain(&high).any(|v| !v.is_finite()) {
            return Err(EnvError::InvalidAction(
                "DiscretizeActions needs finite action bounds".into(),
            ));
        }
        let grid: Vec<Vec<f64>> = low
            .iter()
            .zip(&high)
            .map(|(&l, &h)| bin_values(l, h, categories))
            .collect();
        let dims = low.len();
        Ok(Self {
            inner,
            categories,
            grid,
            action_space: Space::MultiDiscrete {
                nvec: vec![categories; dims],
            },
            buffer: vec![0.0; dims],
        })
    }

    /// The continuous value of bin `i` in dimension `k`.
    pub fn value(&self, k: usize, i: usize) -> f64 {
        self.grid[k][i]
    }

    /// Bins per dimension C.
    pub fn categories(&self) -> usize {
        self.categories
    }
}

impl Env for DiscretizeActions {
    fn observation_space(&self) -> &Space {
        self.inner.observation_space()
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(&[f64], &Info), EnvError> {
        self.inner.reset(seed)
    }

    fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError> {
        let single;
        let bins: &[usize] = match action {
            Action::Discrete(a) if self.grid.len() == 1 => {
                single = [a];
                &single
            }
            Action::MultiDiscrete(bins) => bins,
            other => {
                return Err(EnvError::InvalidAction(format!(
                    "{other:?} does not fit {}",
                    self.action_space
                )));
            }
        };
        self.action_space
            .check_action(&Action::MultiDiscrete(bins))?;
        for (k, &i) in bins.iter().enumerate() {
            self.buffer[k] = self.grid[k][i];
        }
        self.inner.step(Action::Continuous(&self.buffer))
    }

    fn observation(&self) -> &[f64] {
        self.inner.observation()
    }

    fn snapshot(&self) -> Snapshot {
        self.inner.snapshot()
    }

    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError> {
        self.inner.restore(snapshot)
    }

    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.inner.set_state(state)
    }

    fn render(&mut self) -> Result<crate::render::Frame, EnvError> {
        self.inner.render()
    }

    fn set_rendering(&mut self, rendering: bool) {
        self.inner.set_rendering(rendering)
    }

    fn set_camera(&mut self, name: &str) -> Result<(), EnvError> {
        self.inner.set_camera(name)
    }

    fn render_fps(&self) -> Option<f64> {
        self.inner.render_fps()
    }
}
