//! The native environments and the vectorised stepper, for `probrl.envs`' Gymnasium
//! classes. Observations come back as `float64` arrays holding exactly Gymnasium's
//! values (the Python side casts them to the space's dtype); actions arrive as Python
//! ints or NumPy arrays.

use std::sync::Mutex;

use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyImportError, PyKeyError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use probrl_envs::{Action, Dtype, EnvError, Info, Space};

use crate::estimators::value_error;

/// An environment error as a Python exception: unknown IDs are `KeyError`s, bad
/// actions `ValueError`s, a missing MuJoCo an `ImportError`, everything else
/// `RuntimeError`s.
fn env_error(e: EnvError) -> PyErr {
    match e {
        EnvError::UnknownId { .. } | EnvError::Unavailable(_) => PyKeyError::new_err(e.to_string()),
        EnvError::InvalidAction(_) => value_error(e),
        EnvError::MissingLibrary(_) => PyImportError::new_err(e.to_string()),
        other => PyRuntimeError::new_err(other.to_string()),
    }
}

/// A space as a tuple Python can rebuild: ("discrete", n), ("box", low, high, dtype)
/// or ("multi_discrete", nvec).
fn describe_space<'py>(py: Python<'py>, space: &Space) -> PyResult<Bound<'py, PyTuple>> {
    match space {
        Space::Discrete { n } => ("discrete", *n).into_pyobject(py),
        Space::Box { low, high, dtype } => (
            "box",
            PyArray1::from_slice(py, low),
            PyArray1::from_slice(py, high),
            match dtype {
                Dtype::F32 => "float32",
                Dtype::F64 => "float64",
            },
        )
            .into_pyobject(py),
        Space::MultiDiscrete { nvec } => ("multi_discrete", nvec.clone()).into_pyobject(py),
    }
}

fn info_dict<'py>(py: Python<'py>, info: &Info) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in &info.entries {
        d.set_item(*k, *v)?;
    }
    for (k, v) in &info.arrays {
        d.set_item(*k, PyArray1::from_slice(py, v))?;
    }
    Ok(d)
}

/// One action, owned, converted from Python for `space`.
enum OwnedAction {
    Discrete(usize),
    Continuous(Vec<f64>),
    MultiDiscrete(Vec<usize>),
}

impl OwnedAction {
    fn from_py(space: &Space, action: &Bound<'_, PyAny>) -> PyResult<Self> {
        match space {
            Space::Discrete { n } => {
                let a: i64 = action.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "a Discrete({n}) action must be an integer, got {}",
                        action
                            .get_type()
                            .name()
                            .map_or("?".to_string(), |s| s.to_string())
                    ))
                })?;
                if a < 0 || a as usize >= *n {
                    return Err(value_error(format!("action {a} is outside Discrete({n})")));
                }
                Ok(Self::Discrete(a as usize))
            }
            Space::Box { low, .. } => {
                let a: PyReadonlyArray1<'_, f64> = action.extract().map_err(|_| {
                    PyTypeError::new_err("a Box action must be a one-dimensional float64 array")
                })?;
                let s = a
                    .as_slice()
                    .map_err(|_| value_error("the action must be contiguous"))?;
                if s.len() != low.len() {
                    return Err(value_error(format!(
                        "action of {} values for a Box of {}",
                        s.len(),
                        low.len()
                    )));
                }
                Ok(Self::Continuous(s.to_vec()))
            }
            Space::MultiDiscrete { nvec } => {
                let a: Vec<i64> = action.extract().map_err(|_| {
                    PyTypeError::new_err("a MultiDiscrete action must be a sequence of integers")
                })?;
                if a.len() != nvec.len()
                    || a.iter().zip(nvec).any(|(&v, &n)| v < 0 || v as usize >= n)
                {
                    return Err(value_error(format!(
                        "action {a:?} is outside MultiDiscrete({nvec:?})"
                    )));
                }
                Ok(Self::MultiDiscrete(
                    a.into_iter().map(|v| v as usize).collect(),
                ))
            }
        }
    }

    fn as_action(&self) -> Action<'_> {
        match self {
            Self::Discrete(a) => Action::Discrete(*a),
            Self::Continuous(v) => Action::Continuous(v),
            Self::MultiDiscrete(v) => Action::MultiDiscrete(v),
        }
    }
}

/// One native environment (without a time limit unless `time_limit`).
#[pyclass(module = "probrl._native")]
pub struct NativeEnv {
    env: Mutex<Box<dyn probrl_envs::Env>>,
    action_space: Space,
}

impl NativeEnv {
    fn env(&self) -> std::sync::MutexGuard<'_, Box<dyn probrl_envs::Env>> {
        self.env.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[pymethods]
impl NativeEnv {
    /// Builds environment `id`; `time_limit` applies its registered step limit.
    #[new]
    #[pyo3(signature = (id, time_limit = false))]
    fn new(id: &str, time_limit: bool) -> PyResult<Self> {
        let env = if time_limit {
            probrl_envs::make(id)
        } else {
            probrl_envs::make_unwrapped(id)
        }
        .map_err(env_error)?;
        Ok(Self {
            action_space: env.action_space().clone(),
            env: Mutex::new(env),
        })
    }

    /// Resets (seeding the environment's NumPy-exact generator when `seed` is given);
    /// returns (observation, info).
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyDict>)> {
        let mut env = self.env();
        let (obs, info) = env.reset(seed).map_err(env_error)?;
        Ok((PyArray1::from_slice(py, obs), info_dict(py, info)?))
    }

    /// One step; returns (observation, reward, terminated, truncated, info).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        f64,
        bool,
        bool,
        Bound<'py, PyDict>,
    )> {
        let action = OwnedAction::from_py(&self.action_space, action)?;
        let mut env = self.env();
        let t = env.step(action.as_action()).map_err(env_error)?;
        Ok((
            PyArray1::from_slice(py, t.obs),
            t.reward,
            t.terminated,
            t.truncated,
            info_dict(py, t.info)?,
        ))
    }

    /// The current frame as Gymnasium's `rgb_array` (height × width × 3 `uint8`).
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        let frame = self.env().render().map_err(env_error)?;
        let flat = PyArray1::from_vec(py, frame.rgb);
        flat.reshape([frame.height, frame.width, 3])
    }

    /// Turns on what Gymnasium makes only when a `render_mode` is set (LunarLander's
    /// exhaust); observations and rewards stay the same.
    fn set_rendering(&self, rendering: bool) {
        self.env().set_rendering(rendering);
    }

    /// Renders from the model's camera `name` (Gymnasium's `camera_name`).
    fn set_camera(&self, name: &str) -> PyResult<()> {
        self.env()
            .set_camera(name)
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Frames per second of its videos, where it renders.
    fn render_fps(&self) -> Option<f64> {
        self.env().render_fps()
    }
}

/// n copies of one environment stepped in parallel by the Rust VecEnv (with the time
/// limit; finished episodes reset in the same step).
#[pyclass(module = "probrl._native")]
pub struct NativeVecEnv {
    envs: Mutex<probrl_envs::VecEnv>,
    observation_space: Space,
    action_space: Space,
    n: usize,
}

#[pymethods]
impl NativeVecEnv {
    /// `n` copies of `id` on `threads` threads (default: one per core, at most n),
    /// with `max_episode_steps` (default: the registered time limit).
    #[new]
    #[pyo3(signature = (id, n, threads = None, max_episode_steps = None))]
    fn new(
        id: &str,
        n: usize,
        threads: Option<usize>,
        max_episode_steps: Option<usize>,
    ) -> PyResult<Self> {
        if n == 0 {
            return Err(value_error("num_envs must be at least 1"));
        }
        let threads = threads.unwrap_or_else(probrl_envs::available_threads);
        if threads == 0 {
            return Err(value_error("threads must be at least 1"));
        }
        let envs = match max_episode_steps {
            None => probrl_envs::VecEnv::with_threads(id, n, threads),
            Some(0) => return Err(value_error("max_episode_steps must be at least 1")),
            Some(steps) => (0..n)
                .map(|_| {
                    probrl_envs::make_unwrapped(id).map(|env| {
                        Box::new(probrl_envs::TimeLimit::new(env, steps))
                            as Box<dyn probrl_envs::Env>
                    })
                })
                .collect::<Result<Vec<_>, _>>()
                .and_then(|envs| probrl_envs::VecEnv::from_envs_with_threads(envs, threads)),
        }
        .map_err(env_error)?;
        Ok(Self {
            observation_space: envs.observation_space().clone(),
            action_space: envs.action_space().clone(),
            envs: Mutex::new(envs),
            n,
        })
    }

    /// Resets every copy (copy i with `seed + i`); returns the observations, (n, d).
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let mut guard = self.envs.lock().unwrap_or_else(|p| p.into_inner());
        let envs: &mut probrl_envs::VecEnv = &mut guard;
        let obs = py
            .detach(|| envs.reset(seed).map(<[f64]>::to_vec))
            .map_err(env_error)?;
        let d = self.observation_space.flat_dim();
        Ok(PyArray2::from_owned_array(
            py,
            Array2::from_shape_vec((self.n, d), obs).expect("n × d observations"),
        ))
    }

    /// Steps every copy with its action (an (n,) int array for Discrete, (n, d) float64
    /// for Box, (n, k) int for MultiDiscrete); returns (observations, rewards,
    /// terminated, truncated, final observations (a list with None where the episode
    /// goes on)).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Vec<Option<Bound<'py, PyArray1<f64>>>>,
    )> {
        let owned = self.actions(actions)?;
        let mut guard = self.envs.lock().unwrap_or_else(|p| p.into_inner());
        let envs: &mut probrl_envs::VecEnv = &mut guard;
        py.detach(|| {
            let actions: Vec<Action<'_>> = owned.iter().map(OwnedAction::as_action).collect();
            envs.step(&actions)
        })
        .map_err(env_error)?;
        let d = self.observation_space.flat_dim();
        let obs = PyArray2::from_owned_array(
            py,
            Array2::from_shape_vec((self.n, d), envs.observations().to_vec())
                .expect("n × d observations"),
        );
        let finals = (0..self.n)
            .map(|i| {
                envs.final_observation(i)
                    .map(|o| PyArray1::from_slice(py, o))
            })
            .collect();
        Ok((
            obs,
            PyArray1::from_slice(py, envs.rewards()),
            PyArray1::from_slice(py, envs.terminated()),
            PyArray1::from_slice(py, envs.truncated()),
            finals,
        ))
    }
}

impl NativeVecEnv {
    fn actions(&self, actions: &Bound<'_, PyAny>) -> PyResult<Vec<OwnedAction>> {
        let n = self.n;
        match &self.action_space {
            Space::Discrete { .. } | Space::MultiDiscrete { .. } => {
                let list: Vec<Bound<'_, PyAny>> = actions.try_iter()?.collect::<PyResult<_>>()?;
                if list.len() != n {
                    return Err(value_error(format!(
                        "{} actions for {n} environments",
                        list.len()
                    )));
                }
                list.iter()
                    .map(|a| OwnedAction::from_py(&self.action_space, a))
                    .collect()
            }
            Space::Box { low, .. } => {
                let a: numpy::PyReadonlyArray2<'_, f64> = actions.extract().map_err(|_| {
                    PyTypeError::new_err("Box actions must be a two-dimensional float64 array")
                })?;
                if a.shape() != [n, low.len()] {
                    return Err(value_error(format!(
                        "actions of shape {:?}, expected ({n}, {})",
                        a.shape(),
                        low.len()
                    )));
                }
                let s = a
                    .as_slice()
                    .map_err(|_| value_error("actions must be C-contiguous"))?;
                Ok(s.chunks_exact(low.len())
                    .map(|row| OwnedAction::Continuous(row.to_vec()))
                    .collect())
            }
        }
    }
}

/// The (observation, action) spaces of environment `id` as tuples: ("discrete", n),
/// ("box", low, high, dtype) or ("multi_discrete", nvec).
#[pyfunction]
pub fn spaces<'py>(
    py: Python<'py>,
    id: &str,
) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyTuple>)> {
    let env = probrl_envs::make_unwrapped(id).map_err(env_error)?;
    Ok((
        describe_space(py, env.observation_space())?,
        describe_space(py, env.action_space())?,
    ))
}

/// Every registered environment this build can make: (id, max_episode_steps,
/// reward_threshold, description).
#[pyfunction]
pub fn env_specs() -> Vec<(String, Option<usize>, Option<f64>, String)> {
    probrl_envs::registry()
        .iter()
        .filter(|s| probrl_envs::registry::spec(s.id).is_ok())
        .map(|s| {
            (
                s.id.to_string(),
                s.max_episode_steps,
                s.reward_threshold,
                s.description.to_string(),
            )
        })
        .collect()
}

/// Registers the environment classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NativeEnv>()?;
    m.add_class::<NativeVecEnv>()?;
    m.add_function(wrap_pyfunction!(env_specs, m)?)?;
    m.add_function(wrap_pyfunction!(spaces, m)?)?;
    Ok(())
}
