//! A grid of ordinary `probrl train` runs — the reproduce targets' shared runner: every
//! job gets its own run directory under `<out>/runs`, the jobs run in parallel on the
//! rayon pool (each run's results do not depend on the thread count), and a failed
//! job names itself in the error.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use probrl_agents::Progress;
use probrl_agents::registry::{RunRequest, Summary, run};

use crate::{ExperimentError, remove_run_dir};

/// One run of a grid.
#[derive(Clone, Debug)]
pub struct Job {
    /// The row or curve it belongs to ("CARSM", "A2C (discrete)").
    pub label: String,
    /// Algorithm name in the registry.
    pub algo: String,
    /// Environment ID.
    pub env: String,
    /// Seed.
    pub seed: u64,
    /// `key=value` config overrides.
    pub overrides: Vec<String>,
    /// Environment-step budget.
    pub total_steps: Option<u64>,
    /// Training-episode budget.
    pub episodes: Option<u64>,
}

impl Job {
    /// Its run directory under `out`.
    pub fn dir(&self, out: &Path) -> PathBuf {
        let label: String = self
            .label
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        out.join("runs")
            .join(format!("{label}-{}-seed{}", self.env, self.seed))
    }
}

/// Runs every job from scratch (an existing directory is replaced); returns their
/// summaries in the jobs' order.
pub fn run_jobs(jobs: &[Job], out: &Path, quiet: bool) -> Result<Vec<Summary>, ExperimentError> {
    jobs.par_iter()
        .map(|j| {
            let dir = j.dir(out);
            remove_run_dir(&dir)?;
            let summary = run(&RunRequest {
                algo: j.algo.clone(),
                env_id: j.env.clone(),
                config_text: None,
                overrides: j.overrides.clone(),
                seed: j.seed,
                out: dir,
                max_wall_secs: None,
                total_steps: j.total_steps,
                episodes: j.episodes,
                stop_when_solved: false,
                resume: false,
                progress: Progress::Quiet,
                device: "cpu".into(),
            })
            .map_err(|e| {
                ExperimentError::Config(format!("{} {} seed {}: {e}", j.label, j.env, j.seed))
            })?;
            if !quiet {
                eprintln!(
                    "{} {} seed {}: {:.0} s, {} episodes, {} steps, best eval {:.1}, last 100 \
                     training episodes {:.1}",
                    j.label,
                    j.env,
                    j.seed,
                    summary.wall_secs,
                    summary.episodes,
                    summary.env_steps,
                    summary.best_eval_return,
                    summary.final_mean_return_100
                );
            }
            Ok(summary)
        })
        .collect()
}
