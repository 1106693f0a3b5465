//! Spaces (Gymnasium's `Discrete`, `Box`, `MultiDiscrete`) and actions.

use std::fmt;

use crate::env::EnvError;

/// Element type of a `Box` space, as Gymnasium declares it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    /// `np.float32`: values are rounded to `f32`.
    F32,
    /// `np.float64`.
    F64,
}

/// A Gymnasium space.
#[derive(Clone, Debug, PartialEq)]
pub enum Space {
    /// {0, …, n − 1}.
    Discrete {
        /// Number of actions.
        n: usize,
    },
    /// A box [low, high] in R^d (bounds may be infinite).
    Box {
        /// Lower bounds.
        low: Vec<f64>,
        /// Upper bounds.
        high: Vec<f64>,
        /// Element type.
        dtype: Dtype,
    },
    /// A vector of discrete choices, {0..nvec\[i\]} each.
    MultiDiscrete {
        /// Choices per dimension.
        nvec: Vec<usize>,
    },
}

impl Space {
    /// A float32 box with the same bounds in every one of `dims` dimensions.
    pub fn uniform_box(low: f64, high: f64, dims: usize) -> Self {
        Space::Box {
            low: vec![low; dims],
            high: vec![high; dims],
            dtype: Dtype::F32,
        }
    }

    /// The flat size of an element (1 for `Discrete`).
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Discrete { .. } => 1,
            Space::Box { low, .. } => low.len(),
            Space::MultiDiscrete { nvec } => nvec.len(),
        }
    }

    /// Checks that `action` belongs to this action space's type and shape, is finite and,
    /// for discrete parts, in range. Continuous values outside a box are allowed: each
    /// environment treats them exactly as Gymnasium does (usually by clipping).
    pub fn check_action(&self, action: &Action<'_>) -> Result<(), EnvError> {
        match (self, action) {
            (Space::Discrete { n }, Action::Discrete(a)) => {
                if a >= n {
                    return Err(EnvError::InvalidAction(format!(
                        "discrete action {a} is not in 0..{n}"
                    )));
                }
            }
            (Space::Box { low, .. }, Action::Continuous(values)) => {
                if values.len() != low.len() {
                    return Err(EnvError::InvalidAction(format!(
                        "continuous action has {} values, the action space has {}",
                        values.len(),
                        low.len()
                    )));
                }
                if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                    return Err(EnvError::InvalidAction(format!(
                        "continuous action [{i}] is {}, not a finite number",
                        values[i]
                    )));
                }
            }
            (Space::MultiDiscrete { nvec }, Action::MultiDiscrete(values)) => {
                if values.len() != nvec.len() {
                    return Err(EnvError::InvalidAction(format!(
                        "multi-discrete action has {} values, the space has {}",
                        values.len(),
                        nvec.len()
                    )));
                }
                if let Some(i) = values.iter().zip(nvec).position(|(a, n)| a >= n) {
                    return Err(EnvError::InvalidAction(format!(
                        "multi-discrete action [{i}] = {} is not in 0..{}",
                        values[i], nvec[i]
                    )));
                }
            }
            (space, action) => {
                return Err(EnvError::InvalidAction(format!(
                    "{action:?} does not fit the action space {space}"
                )));
            }
        }
        Ok(())
    }
}

fn fmt_bound(v: f64) -> String {
    if v == f64::INFINITY {
        "inf".into()
    } else if v == f64::NEG_INFINITY {
        "-inf".into()
    } else {
        format!("{}", (v * 1e4).round() / 1e4)
    }
}

impl fmt::Display for Space {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Space::Discrete { n } => write!(f, "Discrete({n})"),
            Space::Box { low, high, dtype } => {
                let dtype = match dtype {
                    Dtype::F32 => "float32",
                    Dtype::F64 => "float64",
                };
                let same =
                    low.windows(2).all(|w| w[0] == w[1]) && high.windows(2).all(|w| w[0] == w[1]);
                if same && !low.is_empty() {
                    write!(
                        f,
                        "Box({}, {}, ({},), {dtype})",
                        fmt_bound(low[0]),
                        fmt_bound(high[0]),
                        low.len()
                    )
                } else {
                    let l: Vec<String> = low.iter().map(|&v| fmt_bound(v)).collect();
                    let h: Vec<String> = high.iter().map(|&v| fmt_bound(v)).collect();
                    write!(
                        f,
                        "Box([{}], [{}], ({},), {dtype})",
                        l.join(", "),
                        h.join(", "),
                        low.len()
                    )
                }
            }
            Space::MultiDiscrete { nvec } => write!(f, "MultiDiscrete({nvec:?})"),
        }
    }
}

/// An action, borrowed so that stepping does not allocate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action<'a> {
    /// An element of a `Discrete` space.
    Discrete(usize),
    /// An element of a `Box` space.
    Continuous(&'a [f64]),
    /// An element of a `MultiDiscrete` space.
    MultiDiscrete(&'a [usize]),
}
