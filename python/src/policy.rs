//! A trained agent loaded from its run directory (`probrl_agents::policy::Policy`), for
//! `probrl.load` and `probrl.evaluate_policy`.

use std::path::PathBuf;

use pyo3::prelude::*;

use probrl_agents::policy::Policy;
use probrl_estimators::Rng;

use crate::estimators::value_error;

/// A trained agent: acts on raw observations as the training loop's evaluation does.
#[pyclass(module = "probrl._native", name = "Policy")]
pub struct NativePolicy {
    /// The policy, and the stream of its sampled (non-deterministic) actions, seeded
    /// from the run's seed (behind a lock: a Python object may be shared by threads).
    state: std::sync::Mutex<(Policy, Rng)>,
    algo: String,
    env_id: String,
    seed: u64,
    obs_dim: usize,
    last_evaluation: u64,
    discrete: bool,
    act_dim: usize,
}

impl NativePolicy {
    fn state(&self) -> std::sync::MutexGuard<'_, (Policy, Rng)> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

#[pymethods]
impl NativePolicy {
    /// The agent of the run in `run_dir`, on `env` (default: the run's environment).
    #[new]
    #[pyo3(signature = (run_dir, env = None))]
    fn new(py: Python<'_>, run_dir: PathBuf, env: Option<String>) -> PyResult<Self> {
        let policy = py
            .detach(|| Policy::load_on(&run_dir, env.as_deref()))
            .map_err(value_error)?;
        let space = probrl_envs::registry::make(policy.env_id())
            .map_err(value_error)?
            .action_space()
            .clone();
        let policy_seed = policy.seed();
        let (discrete, act_dim) = match &space {
            probrl_envs::Space::Discrete { .. } => (true, 1),
            other => (false, other.flat_dim()),
        };
        Ok(Self {
            algo: policy.algo().to_string(),
            env_id: policy.env_id().to_string(),
            seed: policy.seed(),
            obs_dim: policy.obs_dim(),
            last_evaluation: policy.last_evaluation(),
            state: std::sync::Mutex::new((policy, Rng::new(policy_seed))),
            discrete,
            act_dim,
        })
    }

    /// The algorithm's name.
    #[getter]
    fn algo(&self) -> String {
        self.algo.clone()
    }

    /// The environment it acts on.
    #[getter]
    fn env_id(&self) -> String {
        self.env_id.clone()
    }

    /// The run's seed.
    #[getter]
    fn seed(&self) -> u64 {
        self.seed
    }

    /// Observation length.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action length (1 for a discrete action).
    #[getter]
    fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Whether actions are discrete indices.
    #[getter]
    fn discrete(&self) -> bool {
        self.discrete
    }

    /// The index of the run's last metrics row (with the run's seed, the evaluation
    /// `evaluate` repeats).
    #[getter]
    fn last_evaluation(&self) -> u64 {
        self.last_evaluation
    }

    /// The actions at `rows` observations given flat (`rows × obs_dim` values, row by
    /// row), flat: the mode when `deterministic`, else samples of the policy's own
    /// stream.
    fn act(&self, obs: Vec<f64>, rows: usize, deterministic: bool) -> PyResult<Vec<f64>> {
        let d = self.obs_dim;
        if obs.len() != rows * d {
            return Err(value_error(format!(
                "observations of {} values for {rows} rows; the policy takes {d} per row",
                obs.len()
            )));
        }
        let mut actions = Vec::with_capacity(rows * self.act_dim);
        let mut state = self.state();
        let (policy, rng) = &mut *state;
        for row in obs.chunks_exact(d.max(1)).take(rows) {
            actions.extend(policy.act(row, deterministic, rng).map_err(value_error)?);
        }
        Ok(actions)
    }

    /// The returns of `episodes` episodes on the native environment, as the training
    /// loop's evaluation `index` of a run with `seed` plays them (`probrl eval`).
    #[pyo3(signature = (seed, index, episodes, deterministic = true))]
    fn evaluate(
        &self,
        py: Python<'_>,
        seed: u64,
        index: u64,
        episodes: u64,
        deterministic: bool,
    ) -> PyResult<Vec<f64>> {
        py.detach(|| -> Result<Vec<f64>, String> {
            let mut state = self.state();
            let policy = &mut state.0;
            let mut env =
                probrl_envs::registry::make(policy.env_id()).map_err(|e| e.to_string())?;
            policy
                .evaluate(env.as_mut(), (seed, index), episodes, deterministic, |_| {
                    Ok(())
                })
                .map_err(|e| e.to_string())
        })
        .map_err(value_error)
    }
}

/// Registers the policy class.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NativePolicy>()?;
    Ok(())
}
