//! `probrl train` and `probrl reproduce` in process, and the jobs of a reproduce grid
//! one by one (for `probrl.sweep`). Results cross as JSON text, which the Python side
//! parses into dicts.

use std::path::PathBuf;

use pyo3::prelude::*;

use probrl_agents::Progress;
use probrl_agents::registry::{self, RunRequest};
use probrl_experiments::fig23::Budget;
use probrl_experiments::grid::{self, Job};
use probrl_experiments::reproduce::{self as targets, ReproduceOptions, TARGETS};

use crate::estimators::value_error;

fn json<T: serde::Serialize>(value: &T) -> PyResult<String> {
    serde_json::to_string(value).map_err(value_error)
}

/// Every algorithm: (name, one-line description).
#[pyfunction]
fn algorithms() -> Vec<(&'static str, &'static str)> {
    registry::ALGORITHMS
        .iter()
        .map(|a| (a.name, a.about))
        .collect()
}

/// Every config key of `algo` with its default and documentation.
#[pyfunction]
fn describe_config(algo: &str) -> PyResult<String> {
    Ok(registry::find(algo).map_err(value_error)?.describe_config())
}

/// One training run, as `probrl train`; returns its summary as JSON.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
#[pyo3(signature = (algo, env, config_text, overrides, seed, out, max_wall_secs, total_steps, episodes, stop_when_solved, resume, device, progress, video_every = None))]
fn train(
    py: Python<'_>,
    algo: String,
    env: String,
    config_text: Option<String>,
    overrides: Vec<String>,
    seed: u64,
    out: PathBuf,
    max_wall_secs: Option<f64>,
    total_steps: Option<u64>,
    episodes: Option<u64>,
    stop_when_solved: bool,
    resume: bool,
    device: String,
    progress: bool,
    video_every: Option<u64>,
) -> PyResult<String> {
    let entry = registry::find(&algo).map_err(value_error)?;
    probrl_envs::registry::spec(&env)
        .map_err(|e| pyo3::exceptions::PyKeyError::new_err(e.to_string()))?;
    if let Some(t) = max_wall_secs
        && !(t.is_finite() && t > 0.0)
    {
        return Err(value_error("max_wall_secs must be positive"));
    }
    if video_every == Some(0) {
        return Err(value_error("video_every must be at least 1"));
    }
    let request = RunRequest {
        algo,
        env_id: env,
        config_text,
        overrides,
        seed,
        out,
        max_wall_secs,
        total_steps,
        episodes,
        stop_when_solved,
        resume,
        progress: if progress {
            Progress::Auto
        } else {
            Progress::Quiet
        },
        device,
        video_every,
    };
    // Ctrl-C (KeyboardInterrupt) stops the run gracefully: the loop checks Python's
    // signals between steps, writes its checkpoint and returns.
    probrl_run::stop::clear();
    probrl_run::stop::set_poll(Some(Box::new(|| {
        Python::attach(|py| py.check_signals().is_err())
    })));
    let result = py.detach(|| entry.run(&request));
    probrl_run::stop::set_poll(None);
    probrl_run::stop::clear();
    match result {
        Ok(summary) => json(&summary),
        Err(e @ probrl_agents::TrainError::Stopped { .. }) => {
            Err(pyo3::exceptions::PyKeyboardInterrupt::new_err(
                e.to_string().replace("--resume", "resume=True"),
            ))
        }
        Err(e) => Err(value_error(e)),
    }
}

/// The reproduce targets: (name, one-line description).
#[pyfunction]
fn reproduce_targets() -> Vec<(&'static str, &'static str)> {
    TARGETS.iter().map(|t| (t.name, t.about)).collect()
}

#[allow(clippy::too_many_arguments)]
fn options(
    budget: &str,
    seeds: Option<u64>,
    out: Option<PathBuf>,
    quiet: bool,
    epochs: Option<usize>,
    data_dir: Option<PathBuf>,
    trials: usize,
    envs: Option<Vec<String>>,
    fresh: bool,
) -> PyResult<ReproduceOptions> {
    let budget: Budget = budget.parse().map_err(value_error)?;
    Ok(ReproduceOptions {
        seeds,
        out,
        quiet,
        epochs,
        data_dir,
        trials,
        envs,
        fresh,
        ..ReproduceOptions::new(budget)
    })
}

/// `probrl reproduce TARGET`; returns (report path, headline JSON).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
#[pyo3(signature = (target, budget, seeds, out, quiet, epochs, data_dir, trials, envs, fresh = false, columns = None, report_only = false))]
fn reproduce(
    py: Python<'_>,
    target: &str,
    budget: &str,
    seeds: Option<u64>,
    out: Option<PathBuf>,
    quiet: bool,
    epochs: Option<usize>,
    data_dir: Option<PathBuf>,
    trials: usize,
    envs: Option<Vec<String>>,
    fresh: bool,
    columns: Option<Vec<String>>,
    report_only: bool,
) -> PyResult<(PathBuf, String)> {
    let mut options = options(
        budget, seeds, out, quiet, epochs, data_dir, trials, envs, fresh,
    )?;
    options.columns = columns;
    options.report_only = report_only;
    let outcome = py
        .detach(|| targets::reproduce(target, &options))
        .map_err(value_error)?;
    Ok((outcome.report, outcome.headline.to_string()))
}

/// The jobs of a grid target as JSON texts, with its output directory; None for a
/// target that is one process.
#[pyfunction]
#[pyo3(signature = (target, budget, seeds, out, envs))]
fn plan(
    target: &str,
    budget: &str,
    seeds: Option<u64>,
    out: Option<PathBuf>,
    envs: Option<Vec<String>>,
) -> PyResult<(PathBuf, Option<Vec<String>>)> {
    let options = options(budget, seeds, out, true, None, None, 100, envs, false)?;
    let jobs = targets::plan(target, &options).map_err(value_error)?;
    let jobs = jobs
        .map(|jobs| jobs.iter().map(json).collect::<PyResult<Vec<_>>>())
        .transpose()?;
    Ok((targets::out_dir(target, &options), jobs))
}

/// Refuses campaign jobs in an unoptimised build of this module
/// ([`probrl_experiments::campaign::refuse_debug_build`]): `ValueError`.
#[pyfunction]
fn check_campaign_build() -> PyResult<()> {
    probrl_experiments::campaign::refuse_debug_build(
        "install a wheel built with `maturin build --release` (as ./setup.sh does)",
    )
    .map_err(value_error)
}

/// Whether this module is an unoptimised (debug) build.
#[pyfunction]
fn debug_build() -> bool {
    probrl_experiments::campaign::DEBUG_BUILD
}

/// Runs one job of [`plan`] into `out` (nothing if it finished before); returns its
/// summary as JSON. In a `campaign` folder the finished job keeps only its small files
/// (`probrl_experiments::campaign`).
#[pyfunction]
#[pyo3(signature = (job, out, campaign = false))]
fn run_job(py: Python<'_>, job: &str, out: PathBuf, campaign: bool) -> PyResult<String> {
    let job: Job = serde_json::from_str(job).map_err(|e| value_error(format!("not a job: {e}")))?;
    if campaign {
        check_campaign_build()?;
    }
    let summary = py
        .detach(|| {
            let summary = grid::run_job(&job, &out, true)?;
            if campaign {
                probrl_experiments::campaign::prune(&job.dir(&out))?;
            }
            Ok::<_, probrl_experiments::ExperimentError>(summary)
        })
        .map_err(value_error)?;
    json(&summary)
}

/// Registers the run functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(algorithms, m)?)?;
    m.add_function(wrap_pyfunction!(describe_config, m)?)?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(reproduce_targets, m)?)?;
    m.add_function(wrap_pyfunction!(reproduce, m)?)?;
    m.add_function(wrap_pyfunction!(plan, m)?)?;
    m.add_function(wrap_pyfunction!(run_job, m)?)?;
    m.add_function(wrap_pyfunction!(check_campaign_build, m)?)?;
    m.add_function(wrap_pyfunction!(debug_build, m)?)?;
    Ok(())
}
