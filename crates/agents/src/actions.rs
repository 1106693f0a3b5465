//! How actions reach an environment: a policy's actions clipped to a Box or sent as a
//! discrete index ([`ActionBounds`], the on-policy agents and every evaluation), and
//! [−1, 1]^dim rescaled onto a bounded Box ([`ActionScale`], the off-policy agents).

use probrl_envs::{Action, Space};

use crate::error::TrainError;

/// An environment's action space as the loop sends actions to it.
#[derive(Clone, Debug)]
pub enum ActionBounds {
    /// `Discrete(n)`: the action is its index.
    Discrete(usize),
    /// `Box`: actions are clipped to the bounds.
    Box {
        /// Lower bounds.
        low: Vec<f64>,
        /// Upper bounds.
        high: Vec<f64>,
    },
}

impl ActionBounds {
    /// The bounds of `space`, or an error naming it.
    pub fn of(space: &Space) -> Result<Self, TrainError> {
        match space {
            Space::Discrete { n } => Ok(Self::Discrete(*n)),
            Space::Box { low, high, .. } => Ok(Self::Box {
                low: low.clone(),
                high: high.clone(),
            }),
            other => Err(TrainError::Unsupported(format!(
                "action space {other} is not supported by the on-policy loop"
            ))),
        }
    }

    /// Values per action (1 for a discrete one).
    pub fn dim(&self) -> usize {
        match self {
            Self::Discrete(_) => 1,
            Self::Box { low, .. } => low.len(),
        }
    }

    /// `action` in the environment's units (clipped to a box) into `out`.
    pub fn to_env(&self, action: &[f64], out: &mut Vec<f64>) {
        out.clear();
        match self {
            Self::Discrete(_) => out.push(action[0]),
            Self::Box { low, high } => out.extend(
                action
                    .iter()
                    .zip(low)
                    .zip(high)
                    .map(|((&x, &lo), &hi)| x.clamp(lo, hi)),
            ),
        }
    }

    /// The [`Action`] of an action in the environment's units.
    pub fn action<'a>(&self, env_action: &'a [f64]) -> Action<'a> {
        match self {
            Self::Discrete(_) => Action::Discrete(env_action[0] as usize),
            Self::Box { .. } => Action::Continuous(env_action),
        }
    }
}

/// Maps [−1, 1]^dim onto a bounded Box space.
#[derive(Clone, Debug)]
pub struct ActionScale {
    low: Vec<f64>,
    high: Vec<f64>,
}

impl ActionScale {
    /// The scale of `space`, or an error naming the algorithm if it is not a bounded
    /// Box.
    pub fn of(space: &Space, algo: &str) -> Result<Self, TrainError> {
        match space {
            Space::Box { low, high, .. } if low.iter().chain(high).all(|v| v.is_finite()) => {
                Ok(Self {
                    low: low.clone(),
                    high: high.clone(),
                })
            }
            Space::Box { .. } => Err(TrainError::Unsupported(format!(
                "{algo} needs a bounded Box action space, the environment's is unbounded"
            ))),
            other => Err(TrainError::Unsupported(format!(
                "{algo} needs a continuous (Box) action space, the environment has {other}; \
                 use a discrete-action algorithm (a2c, arsm-mc, …)"
            ))),
        }
    }

    /// Action dimension.
    pub fn dims(&self) -> usize {
        self.low.len()
    }

    /// low + (a + 1)/2 · (high − low), a clipped to [−1, 1].
    pub fn to_env(&self, action: &[f32], out: &mut Vec<f64>) {
        out.clear();
        out.extend(
            action
                .iter()
                .zip(&self.low)
                .zip(&self.high)
                .map(|((&a, &lo), &hi)| {
                    let a = f64::from(a).clamp(-1.0, 1.0);
                    lo + 0.5 * (a + 1.0) * (hi - lo)
                }),
        );
    }
}
