//! Any Gymnasium environment as an [`Env`], through an embedded Python (`gym:ID`).
//!
//! The interpreter is the one pyo3 was built against; Gymnasium comes from the
//! project's virtual environment (`.venv` in the working directory or the repository,
//! or the directory named by `PROBRL_VENV`). Observations are flattened to `f64`;
//! `Discrete` spaces with a non-zero `start` are shifted to start at 0. Snapshots are
//! `copy.deepcopy` of the environment (which includes its NumPy generator); envs that
//! cannot be deep-copied report that on `restore`.

use std::collections::HashSet;
use std::ffi::CStr;
use std::sync::{Mutex, OnceLock};

use pyo3::prelude::*;
use pyo3::types::PyModule;

use crate::env::{Env, EnvError, Info, Snapshot, Transition};
use crate::space::{Action, Dtype, Space};

const HELPER: &CStr = cr#"
import copy, glob, os, site

def add_venv(candidates):
    for venv in candidates:
        paths = glob.glob(os.path.join(venv, "lib", "python*", "site-packages"))
        for p in paths:
            site.addsitedir(p)
        if paths:
            return venv
    return None

def describe(space):
    import numpy as np, gymnasium as gym
    if isinstance(space, gym.spaces.Discrete):
        return ("discrete", [int(space.n)], [int(space.start)], "int64")
    if isinstance(space, gym.spaces.Box):
        low = np.asarray(space.low, dtype=np.float64).ravel().tolist()
        high = np.asarray(space.high, dtype=np.float64).ravel().tolist()
        return ("box", low, high, str(space.dtype))
    if isinstance(space, gym.spaces.MultiDiscrete):
        return ("multidiscrete", np.asarray(space.nvec).ravel().tolist(), np.asarray(space.start).ravel().tolist(), "int64")
    raise TypeError(f"unsupported space {space!r}")

def make(env_id):
    import gymnasium as gym
    env = gym.make(env_id)
    return env, describe(env.observation_space), describe(env.action_space)

def flat(obs):
    import numpy as np
    return np.asarray(obs, dtype=np.float64).ravel().tolist()

def numeric(info):
    import numpy as np
    scalars, arrays = [], []
    for k, v in info.items():
        try:
            if np.ndim(v) == 0:
                scalars.append((str(k), float(v)))
            else:
                arrays.append((str(k), np.asarray(v, dtype=np.float64).ravel().tolist()))
        except (TypeError, ValueError):
            pass
    return scalars, arrays

def reset(env, seed):
    obs, info = env.reset(seed=seed)
    return flat(obs), numeric(info)

def step(env, action):
    import numpy as np, gymnasium as gym
    space = env.action_space
    if isinstance(space, gym.spaces.Discrete):
        action = int(action) + int(space.start)
    elif isinstance(space, gym.spaces.MultiDiscrete):
        action = np.asarray(action, dtype=space.dtype).reshape(space.shape) + space.start
    else:
        action = np.asarray(action, dtype=space.dtype).reshape(space.shape)
    obs, reward, terminated, truncated, info = env.step(action)
    return flat(obs), float(reward), bool(terminated), bool(truncated), numeric(info)

def snapshot(env):
    return copy.deepcopy(env)

def state(env):
    s = getattr(env.unwrapped, "state", None)
    return None if s is None else [float(x) for x in s]

def set_state(env, values):
    import numpy as np
    env.unwrapped.state = np.array(values, dtype=np.float64)
    return flat(env.unwrapped._get_obs()) if hasattr(env.unwrapped, "_get_obs") else None
"#;

fn bridge_error(e: PyErr) -> EnvError {
    EnvError::Bridge(e.to_string())
}

/// The helper module, created once per process.
fn helper(py: Python<'_>) -> PyResult<Bound<'_, PyModule>> {
    static MODULE: OnceLock<Py<PyModule>> = OnceLock::new();
    if let Some(m) = MODULE.get() {
        return Ok(m.bind(py).clone());
    }
    let module = PyModule::from_code(py, HELPER, c"probrl_gym_bridge.py", c"probrl_gym_bridge")?;
    let mut candidates = Vec::new();
    if let Ok(v) = std::env::var("PROBRL_VENV") {
        candidates.push(v);
    }
    candidates.push(".venv".into());
    candidates.push(concat!(env!("CARGO_MANIFEST_DIR"), "/../../.venv").into());
    module.getattr("add_venv")?.call1((candidates,))?;
    let _ = MODULE.set(module.clone().unbind());
    Ok(module)
}

/// Info keys live as long as the process: interned once each.
fn intern(key: String) -> &'static str {
    static KEYS: OnceLock<Mutex<HashSet<&'static str>>> = OnceLock::new();
    let mut keys = KEYS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(k) = keys.get(key.as_str()) {
        return k;
    }
    let leaked: &'static str = Box::leak(key.into_boxed_str());
    keys.insert(leaked);
    leaked
}

fn to_space(kind: &str, a: Vec<f64>, b: Vec<f64>, dtype: &str) -> Space {
    match kind {
        "discrete" => Space::Discrete { n: a[0] as usize },
        "multidiscrete" => Space::MultiDiscrete {
            nvec: a.iter().map(|&n| n as usize).collect(),
        },
        _ => Space::Box {
            low: a,
            high: b,
            dtype: if dtype == "float64" {
                Dtype::F64
            } else {
                Dtype::F32
            },
        },
    }
}

/// A Gymnasium environment run by Gymnasium.
pub struct GymEnv {
    env: Py<PyAny>,
    observation_space: Space,
    action_space: Space,
    obs: Vec<f64>,
    info: Info,
    ready: bool,
}

type SpaceDescription = (String, Vec<f64>, Vec<f64>, String);
/// An `info` dict's numeric scalars and arrays (other values are left out).
type InfoValues = (Vec<(String, f64)>, Vec<(String, Vec<f64>)>);

impl GymEnv {
    /// `gymnasium.make(id)` (with Gymnasium's own wrappers and time limit).
    pub fn new(id: &str) -> Result<Self, EnvError> {
        Python::attach(|py| {
            let made = helper(py)?.getattr("make")?.call1((id,))?;
            let (env, obs_space, act_space): (Py<PyAny>, SpaceDescription, SpaceDescription) =
                made.extract()?;
            let observation_space = to_space(&obs_space.0, obs_space.1, obs_space.2, &obs_space.3);
            Ok(Self {
                env,
                obs: vec![0.0; observation_space.flat_dim()],
                observation_space,
                action_space: to_space(&act_space.0, act_space.1, act_space.2, &act_space.3),
                info: Info::default(),
                ready: false,
            })
        })
        .map_err(bridge_error)
    }

    fn set_info(&mut self, (entries, arrays): InfoValues) {
        self.info.entries = entries.into_iter().map(|(k, v)| (intern(k), v)).collect();
        self.info.arrays = arrays.into_iter().map(|(k, v)| (intern(k), v)).collect();
    }
}

impl Env for GymEnv {
    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<(&[f64], &Info), EnvError> {
        let (obs, info): (Vec<f64>, InfoValues) = Python::attach(|py| {
            helper(py)?
                .getattr("reset")?
                .call1((self.env.bind(py), seed))?
                .extract()
        })
        .map_err(bridge_error)?;
        self.obs = obs;
        self.set_info(info);
        self.ready = true;
        Ok((&self.obs, &self.info))
    }

    fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError> {
        if !self.ready {
            return Err(EnvError::NotReset);
        }
        self.action_space.check_action(&action)?;
        let result: (Vec<f64>, f64, bool, bool, InfoValues) = Python::attach(|py| {
            let step = helper(py)?.getattr("step")?;
            match action {
                Action::Discrete(a) => step.call1((self.env.bind(py), a)),
                Action::Continuous(values) => step.call1((self.env.bind(py), values.to_vec())),
                Action::MultiDiscrete(values) => step.call1((self.env.bind(py), values.to_vec())),
            }?
            .extract()
        })
        .map_err(bridge_error)?;
        let (obs, reward, terminated, truncated, info) = result;
        self.obs = obs;
        self.set_info(info);
        Ok(Transition {
            obs: &self.obs,
            reward,
            terminated,
            truncated,
            info: &self.info,
        })
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn snapshot(&self) -> Snapshot {
        let copy: Result<Py<PyAny>, String> = Python::attach(|py| {
            helper(py)
                .and_then(|h| h.getattr("snapshot")?.call1((self.env.bind(py),)))
                .map(|c| c.unbind())
                .map_err(|e| e.to_string())
        });
        Snapshot::new(GymSnapshot {
            env: copy,
            obs: self.obs.clone(),
            ready: self.ready,
        })
    }

    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError> {
        let s = snapshot.downcast::<GymSnapshot>()?;
        let env = s
            .env
            .as_ref()
            .map_err(|e| EnvError::Bridge(format!("this environment cannot be copied: {e}")))?;
        // Deep-copy again, so the snapshot can be restored more than once.
        self.env = Python::attach(|py| {
            helper(py)?
                .getattr("snapshot")?
                .call1((env.bind(py),))
                .map(|c| c.unbind())
        })
        .map_err(bridge_error)?;
        self.obs = s.obs.clone();
        self.ready = s.ready;
        Ok(())
    }

    fn state(&self) -> Vec<f64> {
        Python::attach(|py| -> PyResult<Option<Vec<f64>>> {
            helper(py)?
                .getattr("state")?
                .call1((self.env.bind(py),))?
                .extract()
        })
        .ok()
        .flatten()
        .unwrap_or_default()
    }

    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        let obs: Option<Vec<f64>> = Python::attach(|py| {
            helper(py)?
                .getattr("set_state")?
                .call1((self.env.bind(py), state.to_vec()))?
                .extract()
        })
        .map_err(bridge_error)?;
        if let Some(obs) = obs {
            self.obs = obs;
        }
        self.ready = true;
        Ok(())
    }
}

struct GymSnapshot {
    env: Result<Py<PyAny>, String>,
    obs: Vec<f64>,
    ready: bool,
}
