//! A grid of ordinary `probrl train` runs — the reproduce targets' shared runner: every
//! job gets its own run directory under `<out>/runs`, the jobs run in parallel on the
//! rayon pool (each run's results do not depend on the thread count), and a failed
//! job names itself in the error.
//!
//! A grid continues where it stopped: a finished job leaves `job.json` and
//! `summary.json` in its directory and is not run again; an interrupted one resumes
//! from its checkpoint (which gives the uninterrupted run's results); a directory
//! from another job, or without a checkpoint, is started afresh. [`run_job`] runs one
//! job the same way, for schedulers that hand jobs out one by one (`probrl.sweep`).

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use probrl_agents::Progress;
use probrl_agents::registry::{RunRequest, Summary, run};
use probrl_run::run_dir::CHECKPOINT;

use crate::{ExperimentError, remove_run_dir, write_atomic};

/// The job a finished run directory holds.
pub const JOB: &str = "job.json";
/// The summary of a finished run.
pub const SUMMARY: &str = "summary.json";

/// One run of a grid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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

/// Runs every job that has not finished yet (see the module docs); returns every
/// job's summary in the jobs' order.
pub fn run_jobs(jobs: &[Job], out: &Path, quiet: bool) -> Result<Vec<Summary>, ExperimentError> {
    check_jobs(jobs)?;
    jobs.par_iter().map(|j| run_job(j, out, quiet)).collect()
}

/// Checks every job's config (its algorithm's built-in file for its environment, the
/// preset, its overrides) before anything runs: a plan with a key its algorithm does
/// not know or its mode does not read fails here, not hours into a campaign.
pub fn check_jobs(jobs: &[Job]) -> Result<(), ExperimentError> {
    for job in jobs {
        probrl_agents::registry::find(&job.algo)
            .and_then(|entry| entry.check(&job.env, &job.overrides))
            .map_err(|e| {
                ExperimentError::Config(format!("{} {} ({}): {e}", job.label, job.env, job.algo))
            })?;
    }
    Ok(())
}

/// Which jobs of a grid run now.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Schedule {
    /// Every job that has not finished (the default).
    #[default]
    All,
    /// A campaign ([`crate::campaign`]): the jobs that fit `time_budget` seconds
    /// (all without one), of the environments `envs` (all without it), taken one at a
    /// time by each thread in [`crate::campaign::run_order`]; finished jobs keep only
    /// their small files.
    Campaign {
        /// Wall-time budget of this session, seconds.
        time_budget: Option<f64>,
        /// Only these environments' jobs run now (the report still covers every
        /// finished job): a campaign completes one task's rows before the next.
        envs: Option<Vec<String>>,
    },
    /// Nothing runs: the jobs that have finished (`--report-only`, to write a report
    /// while a campaign runs elsewhere).
    ReportOnly,
}

/// Runs the jobs `schedule` picks (see the module docs) and returns, per job, its
/// summary if it has finished (now or before), in the jobs' order.
pub fn run_grid(
    jobs: &[Job],
    out: &Path,
    quiet: bool,
    schedule: Schedule,
) -> Result<Vec<Option<Summary>>, ExperimentError> {
    let (time_budget, envs) = match schedule {
        Schedule::All => return Ok(run_jobs(jobs, out, quiet)?.into_iter().map(Some).collect()),
        Schedule::Campaign { time_budget, envs } => (Some(time_budget), envs),
        Schedule::ReportOnly => (None, None),
    };
    check_jobs(jobs)?;
    if let Some(envs) = &envs {
        check_envs(jobs, envs)?;
    }
    if time_budget.is_some() {
        let copied = crate::campaign::adopt_identical(jobs, out)?;
        if copied > 0 && !quiet {
            eprintln!("{copied} finished jobs copied from identical ones of another campaign");
        }
    }
    let statuses = crate::campaign::status(jobs, out);
    let threads = rayon::current_num_threads();
    let chosen: Vec<usize> = match time_budget {
        Some(budget) => crate::campaign::select(&statuses, budget, threads),
        None => Vec::new(),
    }
    .into_iter()
    .filter(|&i| envs.as_ref().is_none_or(|e| e.contains(&jobs[i].env)))
    .collect();
    let order = crate::campaign::run_order(&statuses, &chosen);
    let ran = run_in_order(jobs, &order, out, quiet, threads)?;
    let mut summaries: Vec<Option<Summary>> = statuses
        .into_iter()
        .map(|s| match s.state {
            crate::campaign::State::Done(summary) => Some(*summary),
            _ => None,
        })
        .collect();
    for (i, summary) in ran {
        summaries[i] = Some(summary);
    }
    if summaries.iter().all(Option::is_none) {
        return Err(ExperimentError::Config(format!(
            "no job of this grid has finished in {} yet, so there is no report to write \
             (`--status` lists what is left)",
            out.display()
        )));
    }
    Ok(summaries)
}

/// Runs `jobs[i]` for each `i` of `order` on `threads` lanes, each lane taking the next
/// job of `order` when it is free (so the order is kept, unlike a parallel iterator's
/// halving, which would start the second half of the list at once); a failed or
/// stopped job lets the running ones end and starts no more, and its error is returned.
/// Each finished job is pruned to its small files. Returns (index, summary) of each.
fn run_in_order(
    jobs: &[Job],
    order: &[usize],
    out: &Path,
    quiet: bool,
    threads: usize,
) -> Result<Vec<(usize, Summary)>, ExperimentError> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let done = Mutex::new(Vec::new());
    let first_error = Mutex::new(None);
    rayon::scope(|scope| {
        for _ in 0..threads.clamp(1, order.len().max(1)) {
            scope.spawn(|_| {
                while !failed.load(Ordering::SeqCst) {
                    let Some(&i) = order.get(next.fetch_add(1, Ordering::SeqCst)) else {
                        break;
                    };
                    let ran = run_job(&jobs[i], out, quiet).and_then(|summary| {
                        crate::campaign::prune(&jobs[i].dir(out))?;
                        Ok(summary)
                    });
                    match ran {
                        Ok(summary) => done.lock().expect("no lane panics").push((i, summary)),
                        Err(e) => {
                            failed.store(true, Ordering::SeqCst);
                            first_error.lock().expect("no lane panics").get_or_insert(e);
                        }
                    }
                }
            });
        }
    });
    match first_error.into_inner().expect("no lane panics") {
        Some(e) => Err(e),
        None => Ok(done.into_inner().expect("no lane panics")),
    }
}

/// Rejects an environment a campaign is told to run that none of its jobs uses.
fn check_envs(jobs: &[Job], envs: &[String]) -> Result<(), ExperimentError> {
    let mut known: Vec<&str> = Vec::new();
    for job in jobs {
        if !known.contains(&job.env.as_str()) {
            known.push(&job.env);
        }
    }
    match envs.iter().find(|e| !known.contains(&e.as_str())) {
        Some(unknown) => Err(ExperimentError::Config(format!(
            "--envs: no job of this grid runs on `{unknown}` (its environments: {}){}",
            known.join(", "),
            probrl_run::names::did_you_mean(unknown, known.iter().copied(), 0.8)
        ))),
        None => Ok(()),
    }
}

/// The finished jobs of a [`run_grid`] result with their summaries (and each one's
/// index among `jobs`).
pub fn finished(jobs: &[Job], results: Vec<Option<Summary>>) -> Vec<(usize, Job, Summary)> {
    jobs.iter()
        .cloned()
        .zip(results)
        .enumerate()
        .filter_map(|(i, (job, summary))| summary.map(|s| (i, job, s)))
        .collect()
}

/// Whether `dir` holds a run of `job` (its `job.json` says so).
pub(crate) fn holds(dir: &Path, job: &Job) -> bool {
    std::fs::read(dir.join(JOB))
        .ok()
        .and_then(|b| serde_json::from_slice::<Job>(&b).ok())
        .is_some_and(|stored| &stored == job)
}

/// The summary a finished run left in `dir`.
pub(crate) fn summary_in(dir: &Path) -> Option<Summary> {
    serde_json::from_slice(&std::fs::read(dir.join(SUMMARY)).ok()?).ok()
}

/// Runs one job into its directory under `out` — nothing if it finished before, from
/// its checkpoint if it was interrupted — and returns its summary.
pub fn run_job(job: &Job, out: &Path, quiet: bool) -> Result<Summary, ExperimentError> {
    let dir = job.dir(out);
    let same_job = holds(&dir, job);
    if same_job && let Some(summary) = summary_in(&dir) {
        return Ok(summary);
    }
    let io = |source| ExperimentError::Io {
        path: dir.display().to_string(),
        source,
    };
    let resume = same_job && probrl_run::Checkpoint::exists(&dir.join(CHECKPOINT));
    if !resume {
        remove_run_dir(&dir)?;
        std::fs::create_dir_all(&dir).map_err(io)?;
        let text = serde_json::to_vec_pretty(job).expect("a job serialises");
        write_atomic(&dir.join(JOB), &text)?;
    }
    let summary = run(&RunRequest {
        algo: job.algo.clone(),
        env_id: job.env.clone(),
        config_text: None,
        overrides: job.overrides.clone(),
        seed: job.seed,
        out: dir.clone(),
        max_wall_secs: None,
        total_steps: job.total_steps,
        episodes: job.episodes,
        stop_when_solved: false,
        resume,
        progress: Progress::Quiet,
        device: "cpu".into(),
        video_every: None,
    })
    .map_err(|e| {
        ExperimentError::Config(format!("{} {} seed {}: {e}", job.label, job.env, job.seed))
    })?;
    let text = serde_json::to_vec_pretty(&summary).expect("a summary serialises");
    write_atomic(&dir.join(SUMMARY), &text)?;
    if !quiet {
        eprintln!(
            "{} {} seed {}: {:.1} s, {} episodes, {} steps, best eval {:.1}, last 100 \
             training episodes {:.1}",
            job.label,
            job.env,
            job.seed,
            summary.wall_secs,
            summary.episodes,
            summary.env_steps,
            summary.best_eval_return,
            summary.final_mean_return_100
        );
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reinforce(env: &str, seed: u64) -> Job {
        Job {
            label: "REINFORCE".into(),
            algo: "reinforce".into(),
            env: env.into(),
            seed,
            overrides: vec![],
            total_steps: None,
            episodes: Some(2),
        }
    }

    #[test]
    fn a_campaign_told_its_environments_runs_only_their_jobs() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path();
        let jobs = [
            reinforce("CartPole-v1", 0),
            reinforce("Acrobot-v1", 0),
            reinforce("CartPole-v1", 1),
        ];
        let only = |envs: &[&str]| Schedule::Campaign {
            time_budget: None,
            envs: Some(envs.iter().map(|e| e.to_string()).collect()),
        };
        let err = run_grid(&jobs, out, true, Schedule::ReportOnly)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no job of this grid has finished"), "{err}");
        let ran = run_grid(&jobs, out, true, only(&["CartPole-v1"])).unwrap();
        let done: Vec<bool> = ran.iter().map(Option::is_some).collect();
        assert_eq!(done, [true, false, true]);
        assert!(!jobs[1].dir(out).exists(), "Acrobot's job is not started");
        assert!(
            !jobs[0].dir(out).join(CHECKPOINT).exists(),
            "a finished campaign job keeps only its small files"
        );
        let err = run_grid(&jobs, out, true, only(&["CartPol-v1"]))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("no job of this grid runs on `CartPol-v1`")
                && err.contains("did you mean `CartPole-v1`?"),
            "{err}"
        );
        // Without a filter the rest runs, and the finished ones are kept, not rerun.
        let all = Schedule::Campaign {
            time_budget: None,
            envs: None,
        };
        let ran = run_grid(&jobs, out, true, all).unwrap();
        assert!(ran.iter().all(Option::is_some));
    }
}
