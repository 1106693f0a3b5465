//! Campaigns: a reproduce target's grid accumulated over many short sessions on
//! different machines.
//!
//! A campaign folder (`docs/results/<target>-<budget>/` by default, committed) holds
//! each finished job's small files under `runs/` — `job.json`, `config.toml`,
//! `run.json`, `metrics.csv`, `timing.csv`, `summary.json`; checkpoints and event
//! files are deleted once a job has finished — so a fresh clone on another machine
//! sees what is done and runs what is left. A job is the unit: one that does not
//! finish within a session keeps its checkpoint only on that machine (a checkpoint
//! holds the replay buffer and is not committed), so budgets are sized for a job to
//! fit in about two hours of one core and `--time-budget` starts only the jobs whose
//! measured estimate fits. The report is written from the finished jobs, each cell
//! marked "k of n seeds" until it is complete. A job another campaign beside it has
//! finished as the same job is copied, not rerun ([`adopt_identical`]). Each thread is
//! a lane that takes the next job of [`run_order`] when it is free (started jobs, then
//! unmeasured cells, then longest first); `--envs` keeps a session to some tasks, so
//! that a table's rows complete one task at a time.

use std::collections::BTreeMap;
use std::path::Path;

use probrl_agents::registry::Summary;

use crate::ExperimentError;
use crate::grid::{JOB, Job, SUMMARY, holds, summary_in};
use crate::plot::count_phrase;

/// The files of a finished job that a campaign keeps.
pub const KEPT: [&str; 8] = [
    JOB,
    SUMMARY,
    "config.toml",
    "run.json",
    "metrics.csv",
    "timing.csv",
    probrl_run::run_dir::HOSTS,
    COPIED_FROM,
];

/// A campaign folder's notes on its runs, in its own words: what the runs' files cannot
/// say (a run resumed on an unoptimised build, say), quoted in the report after its
/// title. Written by hand and committed with the runs.
pub const NOTES: &str = "notes.md";

/// Whether this build of probrl is unoptimised (built with debug assertions).
pub const DEBUG_BUILD: bool = cfg!(debug_assertions);

/// Refuses to run campaign jobs in an unoptimised build: a campaign commits each job's
/// wall time beside its results, and a debug build's would overstate every method's
/// cost (IDAC on HalfCheetah-v5 ran 4.3 steps/s a lane in one against 13 in a release
/// build on the same host), so its equal-time readings would be wrong. `how_to_build`
/// names the command that builds an optimised one for the caller (CLI or wheel).
pub fn refuse_debug_build(how_to_build: &str) -> Result<(), ExperimentError> {
    refuse_unoptimised(DEBUG_BUILD, how_to_build)
}

fn refuse_unoptimised(debug: bool, how_to_build: &str) -> Result<(), ExperimentError> {
    if !debug {
        return Ok(());
    }
    Err(ExperimentError::Config(format!(
        "this probrl is an unoptimised (debug) build, and a campaign commits each job's \
         wall time beside its results: IDAC on HalfCheetah-v5 runs 4.3 steps/s a lane in \
         one against 13 in a release build, so its equal-time readings would be wrong; \
         {how_to_build} (a campaign's --status and its report work in any build)"
    )))
}

/// The text of `out`'s [`NOTES`], its lines joined into one paragraph; `None` where
/// there is none or it is blank.
pub fn notes(out: &Path) -> Option<String> {
    let text = std::fs::read_to_string(out.join(NOTES)).ok()?;
    let joined = text.split_whitespace().collect::<Vec<_>>().join(" ");
    (!joined.is_empty()).then_some(joined)
}

/// In a job copied from another campaign ([`adopt_identical`]): that campaign's folder
/// name.
pub const COPIED_FROM: &str = "copied_from.txt";

/// Where a job of a campaign stands.
#[derive(Clone, Debug)]
pub enum State {
    /// Finished: its summary.
    Done(Box<Summary>),
    /// Started on this machine: a checkpoint exists.
    Started,
    /// Not started here.
    Left,
}

/// One job's state and the estimate of its wall time.
#[derive(Clone, Debug)]
pub struct JobStatus {
    /// The job.
    pub job: Job,
    /// Its state.
    pub state: State,
    /// Seconds it takes (measured for a finished job; estimated from the finished
    /// ones for the rest, `None` without a measurement to go by).
    pub seconds: Option<f64>,
    /// Not started here, but finished as the same job in a campaign beside this one:
    /// the campaign copies it ([`adopt_identical`]) instead of running it.
    pub copyable: bool,
}

/// A job without its seed: the jobs of one cell cost about the same.
fn cell(job: &Job) -> String {
    format!(
        "{}|{}|{}|{:?}|{:?}|{:?}",
        job.label, job.algo, job.env, job.overrides, job.total_steps, job.episodes
    )
}

/// The state of every job of `jobs` under `out`, with estimates: a cell's finished
/// seeds give its mean wall time; else measured seconds per environment step times the
/// job's steps — of the same row (label) on the same environment, then on any, then of
/// the same algorithm on the same environment, then on any. The row comes first because
/// one algorithm's rows can differ in cost by an order of magnitude (QT-Opt's CEM
/// scores 128 candidates a state, its uniform row 10). Where this campaign has measured
/// neither the row on the job's environment, the same configuration (algorithm,
/// environment, overrides) finished in a campaign beside it comes next; where nothing
/// of this campaign gives a rate, the same algorithm on the same environment beside it
/// (other overrides: Table 4.2's IDAC variants priced by Table 4.1's IDAC). A job finished
/// as the same job beside it costs nothing (it is copied). A started job's estimate is
/// what is left of it: the steps its `metrics.csv` has not reached yet, at the rate its
/// own last rows ran (this machine's, under its load; a job of one cell beside another
/// can run at half the speed its finished seed did), else at the estimate's rate.
pub fn status(jobs: &[Job], out: &Path) -> Vec<JobStatus> {
    let states: Vec<State> = jobs
        .iter()
        .map(|job| {
            let dir = job.dir(out);
            if !holds(&dir, job) {
                return State::Left;
            }
            match summary_in(&dir) {
                Some(summary) => State::Done(Box::new(summary)),
                None if probrl_run::Checkpoint::exists(
                    &dir.join(probrl_run::run_dir::CHECKPOINT),
                ) =>
                {
                    State::Started
                }
                None => State::Left,
            }
        })
        .collect();
    let mut by_cell: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    // Seconds per step by (row or algorithm, environment or any): the fallbacks, in order.
    let keys = |job: &Job| {
        [
            (format!("row {}", job.label), Some(job.env.clone())),
            (format!("row {}", job.label), None),
            (format!("algo {}", job.algo), Some(job.env.clone())),
            (format!("algo {}", job.algo), None),
        ]
    };
    let mut per_step: BTreeMap<(String, Option<String>), Vec<f64>> = BTreeMap::new();
    for (job, state) in jobs.iter().zip(&states) {
        if let State::Done(s) = state {
            by_cell.entry(cell(job)).or_default().push(s.wall_secs);
            if s.env_steps > 0 {
                let rate = s.wall_secs / s.env_steps as f64;
                for key in keys(job) {
                    per_step.entry(key).or_default().push(rate);
                }
            }
        }
    }
    let nearby = finished_beside(out);
    let same_config = |job: &Job, other: &Job| {
        other.algo == job.algo && other.env == job.env && other.overrides == job.overrides
    };
    let mean = |v: &Vec<f64>| v.iter().sum::<f64>() / v.len() as f64;
    jobs.iter()
        .zip(states)
        .map(|(job, state)| {
            let copyable = matches!(state, State::Left) && nearby.iter().any(|(_, j, _)| j == job);
            let beside_rate = |alike: &dyn Fn(&Job) -> bool| {
                let rates: Vec<f64> = nearby
                    .iter()
                    .filter(|(_, j, s)| alike(j) && s.env_steps > 0)
                    .map(|(_, _, s)| s.wall_secs / s.env_steps as f64)
                    .collect();
                (!rates.is_empty()).then(|| mean(&rates))
            };
            let whole = by_cell.get(&cell(job)).map(mean).or_else(|| {
                let steps = job.total_steps? as f64;
                let [row_here, rest @ ..] = keys(job);
                per_step
                    .get(&row_here)
                    .map(mean)
                    .or_else(|| beside_rate(&|other| same_config(job, other)))
                    .or_else(|| rest.iter().find_map(|key| per_step.get(key)).map(mean))
                    .or_else(|| {
                        beside_rate(&|other| other.algo == job.algo && other.env == job.env)
                    })
                    .map(|rate| rate * steps)
            });
            let seconds = match &state {
                State::Done(s) => Some(s.wall_secs),
                State::Started => {
                    let dir = job.dir(out);
                    let left = 1.0 - done_share(&dir, job);
                    job.total_steps
                        .zip(recent_steps_per_sec(&dir))
                        .map(|(steps, rate)| left * steps as f64 / rate)
                        .or_else(|| whole.map(|w| w * left))
                }
                State::Left if copyable => Some(0.0),
                State::Left => whole,
            };
            JobStatus {
                job: job.clone(),
                state,
                seconds,
                copyable,
            }
        })
        .collect()
}

/// Copies into `out` every job of `jobs` that has not started there but has finished,
/// as the same job, in another campaign folder beside it (a folder of `out`'s parent):
/// the same row, algorithm, environment, seed, overrides and budget give the same run
/// bit for bit, so Table 4.2's IDAC row need not rerun Table 4.1's. The copy keeps the
/// small files ([`KEPT`]), its summary's `out` is rewritten, and [`COPIED_FROM`] names
/// the folder it came from (the first one's, for a copy of a copy). Returns how many
/// jobs were copied.
pub fn adopt_identical(jobs: &[Job], out: &Path) -> Result<usize, ExperimentError> {
    let io = |path: &Path, source| ExperimentError::Io {
        path: path.display().to_string(),
        source,
    };
    let nearby = finished_beside(out);
    let mut copied = 0;
    for job in jobs {
        let dir = job.dir(out);
        if dir.exists() {
            continue; // finished or started here, or another job's: left as it is
        }
        let Some((source, _, summary)) = nearby.iter().find(|(_, j, _)| j == job) else {
            continue;
        };
        let mut summary = summary.clone();
        let origin = match std::fs::read_to_string(source.join(COPIED_FROM)) {
            Ok(text) => text.trim().to_string(),
            Err(_) => source
                .parent()
                .and_then(Path::parent)
                .and_then(Path::file_name)
                .map_or_else(String::new, |n| n.to_string_lossy().to_string()),
        };
        // Into a temporary folder first: a copy cut short is never a finished job.
        let mut staging = dir.clone().into_os_string();
        staging.push(".copying");
        let staging = std::path::PathBuf::from(staging);
        crate::remove_run_dir(&staging)?;
        std::fs::create_dir_all(&staging).map_err(|e| io(&staging, e))?;
        for name in KEPT.iter().filter(|n| **n != SUMMARY && **n != COPIED_FROM) {
            let from = source.join(name);
            if from.exists() {
                std::fs::copy(&from, staging.join(name)).map_err(|e| io(&from, e))?;
            }
        }
        summary.out = dir.display().to_string();
        let text = serde_json::to_vec_pretty(&summary)
            .map_err(|e| ExperimentError::Config(format!("{}: {e}", dir.display())))?;
        crate::write_atomic(&staging.join(SUMMARY), &text)?;
        crate::write_atomic(&staging.join(COPIED_FROM), format!("{origin}\n").as_bytes())?;
        std::fs::rename(&staging, &dir).map_err(|e| io(&dir, e))?;
        copied += 1;
    }
    Ok(copied)
}

/// The campaign folders beside `out` (the folders of its parent that have a `runs/`
/// folder, `out` itself left out), sorted.
fn beside(out: &Path) -> Vec<std::path::PathBuf> {
    let Some(Ok(entries)) = out.parent().map(std::fs::read_dir) else {
        return Vec::new();
    };
    let own = std::fs::canonicalize(out).ok();
    let mut siblings: Vec<std::path::PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("runs").is_dir() && std::fs::canonicalize(p).ok() != own)
        .collect();
    siblings.sort();
    siblings
}

/// The finished jobs of the campaign folders beside `out`: each one's run directory,
/// job and summary, in the folders' order.
fn finished_beside(out: &Path) -> Vec<(std::path::PathBuf, Job, Summary)> {
    let mut found = Vec::new();
    for sibling in beside(out) {
        let Ok(runs) = std::fs::read_dir(sibling.join("runs")) else {
            continue;
        };
        let mut dirs: Vec<std::path::PathBuf> =
            runs.filter_map(|e| e.ok().map(|e| e.path())).collect();
        dirs.sort();
        for dir in dirs {
            let job = std::fs::read(dir.join(JOB))
                .ok()
                .and_then(|b| serde_json::from_slice::<Job>(&b).ok());
            if let (Some(job), Some(summary)) = (job, summary_in(&dir)) {
                found.push((dir, job, summary));
            }
        }
    }
    found
}

/// A report's line on the finished jobs of `jobs` in `out` that were copied from
/// another campaign ([`adopt_identical`]), or `None` when none were.
pub fn copies_note(jobs: &[Job], out: &Path) -> Option<String> {
    let mut from: BTreeMap<String, usize> = BTreeMap::new();
    for job in jobs {
        let dir = job.dir(out);
        if let (Ok(origin), Some(_)) = (
            std::fs::read_to_string(dir.join(COPIED_FROM)),
            summary_in(&dir),
        ) {
            *from.entry(origin.trim().to_string()).or_default() += 1;
        }
    }
    if from.is_empty() {
        return None;
    }
    let list: Vec<String> = from
        .iter()
        .map(|(origin, n)| format!("{n} from `{origin}`"))
        .collect();
    Some(format!(
        "Runs copied, not rerun: {} — the same job there (row, algorithm, environment, \
         seed, overrides and steps), which gives the same run bit for bit; its wall times \
         are the machine's that ran it.",
        list.join(", ")
    ))
}

/// A report's line on the machines that ran the finished jobs of `jobs` in `out`
/// (their [`probrl_run::run_dir::HOSTS`]): each machine with the number of jobs it ran
/// a session of, and how many jobs ran before machines were recorded — so that a
/// reader weighs the wall times by who measured them. `None` when no finished job
/// recorded one.
pub fn machines_note(jobs: &[Job], out: &Path) -> Option<String> {
    let mut by_machine: BTreeMap<String, usize> = BTreeMap::new();
    let mut unrecorded = 0;
    for job in jobs {
        let dir = job.dir(out);
        if summary_in(&dir).is_none() {
            continue;
        }
        let mut machines: Vec<String> = probrl_run::run_dir::read_hosts(&dir)
            .iter()
            .map(|host| host.machine())
            .collect();
        machines.sort();
        machines.dedup();
        if machines.is_empty() {
            unrecorded += 1;
        }
        for machine in machines {
            *by_machine.entry(machine).or_default() += 1;
        }
    }
    if by_machine.is_empty() {
        return None;
    }
    let list: Vec<String> = by_machine
        .iter()
        .map(|(machine, n)| format!("{machine} ({})", count_phrase(*n, "job")))
        .collect();
    let before = match unrecorded {
        0 => String::new(),
        n => format!(
            "; {} ran before machines were recorded",
            count_phrase(n, "job")
        ),
    };
    Some(format!(
        "Machines that ran these jobs (`{}`; CPU, the kernels' instruction-set level, \
         threads of the pool, build): {}{before}. Wall times, and readings at equal wall \
         time, are those machines'; the metrics are the same on each.",
        probrl_run::run_dir::HOSTS,
        list.join("; ")
    ))
}

/// The share of a started job's environment steps its run directory has logged (the
/// last `env_steps` of `metrics.csv` over the job's steps; 0 where either is unknown).
/// The checkpoint may lag the last row by one checkpoint interval, so this is an
/// estimate, as the time it scales is.
fn done_share(dir: &Path, job: &Job) -> f64 {
    let Some(total) = job.total_steps.filter(|&t| t > 0) else {
        return 0.0;
    };
    let Ok(run) = crate::fig23::RunMetrics::load(dir) else {
        return 0.0;
    };
    run.column("env_steps")
        .and_then(|steps| steps.into_iter().rfind(|s| s.is_finite()))
        .map_or(0.0, |steps| (steps / total as f64).clamp(0.0, 1.0))
}

/// How many environment steps per second a run made lately: the mean `steps_per_sec`
/// of the last three rows of its `timing.csv` (each row's rate over its own stretch);
/// `None` where it has logged no positive rate.
fn recent_steps_per_sec(dir: &Path) -> Option<f64> {
    const ROWS: usize = 3;
    let rates: Vec<f64> = probrl_run::run_dir::read_timing(dir)
        .into_iter()
        .map(|row| row.steps_per_sec)
        .filter(|r| r.is_finite() && *r > 0.0)
        .collect();
    let recent = &rates[rates.len().saturating_sub(ROWS)..];
    (!recent.is_empty()).then(|| recent.iter().sum::<f64>() / recent.len() as f64)
}

/// The jobs to start within `budget` seconds of wall time on `threads` threads (all
/// that are not finished, without a budget): the unfinished jobs whose estimate is at
/// most `budget`, longest first, while their estimates add up to at most `budget` ×
/// `threads` (the grid runs jobs side by side); and of each cell with no estimate at
/// all, its first unfinished job, to measure it. Indices into `statuses`.
pub fn select(statuses: &[JobStatus], budget: Option<f64>, threads: usize) -> Vec<usize> {
    let open: Vec<usize> = (0..statuses.len())
        .filter(|&i| !matches!(statuses[i].state, State::Done(_)))
        .collect();
    let Some(budget) = budget else {
        return open;
    };
    let mut known: Vec<usize> = open
        .iter()
        .copied()
        .filter(|&i| statuses[i].seconds.is_some_and(|s| s <= budget))
        .collect();
    known.sort_by(|&a, &b| {
        statuses[b]
            .seconds
            .partial_cmp(&statuses[a].seconds)
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut chosen = Vec::new();
    let mut total = 0.0;
    for i in known {
        let s = statuses[i].seconds.unwrap_or(0.0);
        if total + s <= budget * threads.max(1) as f64 {
            total += s;
            chosen.push(i);
        }
    }
    let mut probed = std::collections::BTreeSet::new();
    for &i in &open {
        if statuses[i].seconds.is_none() && probed.insert(cell(&statuses[i].job)) {
            chosen.push(i);
        }
    }
    chosen.sort_unstable();
    chosen
}

/// The order in which a campaign's lanes take the `chosen` jobs: the started ones first
/// (they hold checkpoints and are nearest their end), then the ones no estimate prices
/// (the first run of a cell measures it), then the rest longest first — a free lane
/// takes the longest job left, which keeps the lanes' last jobs short and the session's
/// end near the sum of the estimates over the lanes. Ties keep the grid's order.
pub fn run_order(statuses: &[JobStatus], chosen: &[usize]) -> Vec<usize> {
    let mut order = chosen.to_vec();
    let rank = |i: usize| {
        let s = &statuses[i];
        let started = matches!(s.state, State::Started);
        // Sorting ascending: started (0) before the rest (1), unpriced (−∞) first.
        (
            !started as u8,
            s.seconds.map_or(f64::NEG_INFINITY, |secs| -secs),
        )
    };
    order.sort_by(|&a, &b| {
        let (ra, rb) = (rank(a), rank(b));
        ra.0.cmp(&rb.0).then(ra.1.total_cmp(&rb.1))
    });
    order
}

/// Deletes what a campaign does not keep from a finished job's directory
/// (checkpoints, snapshots, event files).
pub fn prune(dir: &Path) -> Result<(), ExperimentError> {
    let io = |source| ExperimentError::Io {
        path: dir.display().to_string(),
        source,
    };
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let name = entry.file_name().to_string_lossy().to_string();
        if KEPT.contains(&name.as_str()) {
            continue;
        }
        let path = entry.path();
        if path.is_dir() {
            std::fs::remove_dir_all(&path).map_err(io)?;
        } else {
            std::fs::remove_file(&path).map_err(io)?;
        }
    }
    Ok(())
}

/// A report's seeds cell: `n`, or `k of n` while a campaign has finished only `k`.
pub fn seeds_cell(finished: usize, planned: u64) -> String {
    if finished as u64 >= planned {
        finished.to_string()
    } else {
        format!("{finished} of {planned}")
    }
}

/// A duration for people: `40 s`, `12.5 min`, `3.2 h`; `?` without an estimate.
fn hours(seconds: Option<f64>) -> String {
    match seconds {
        None => "?".into(),
        Some(s) if s < 60.0 => format!("{s:.0} s"),
        Some(s) if s < 3600.0 => format!("{:.1} min", s / 60.0),
        Some(s) => format!("{:.1} h", s / 3600.0),
    }
}

/// The status table `probrl reproduce … --status` prints: per cell, finished / started
/// / left seeds and the hours left; then the totals, and a JSON object last.
pub fn status_text(target: &str, statuses: &[JobStatus]) -> String {
    let mut cells: Vec<(String, [usize; 3], f64, bool)> = Vec::new();
    for st in statuses {
        let name = format!(
            "{} · {}{}",
            st.job.label,
            st.job.env,
            st.job
                .total_steps
                .map_or_else(String::new, |s| format!(" · {s} steps"))
        );
        let at = match cells.iter().position(|c| c.0 == name) {
            Some(at) => at,
            None => {
                cells.push((name, [0; 3], 0.0, false));
                cells.len() - 1
            }
        };
        let c = &mut cells[at];
        match st.state {
            State::Done(_) => c.1[0] += 1,
            State::Started => c.1[1] += 1,
            State::Left => c.1[2] += 1,
        }
        if !matches!(st.state, State::Done(_)) {
            match st.seconds {
                Some(s) => c.2 += s,
                None => c.3 = true,
            }
        }
    }
    let mut s = format!("campaign {target}: {} jobs\n", statuses.len());
    s.push_str("| cell | done | started here | left | time left |\n|---|---|---|---|---|\n");
    for (name, [done, started, left], secs, unknown) in &cells {
        let left_hours = if *unknown {
            "? (no run measured yet)".to_string()
        } else {
            hours(Some(*secs))
        };
        s.push_str(&format!(
            "| {name} | {done} | {started} | {left} | {left_hours} |\n"
        ));
    }
    let done = statuses
        .iter()
        .filter(|s| matches!(s.state, State::Done(_)))
        .count();
    let left_secs: f64 = statuses
        .iter()
        .filter(|s| !matches!(s.state, State::Done(_)))
        .filter_map(|s| s.seconds)
        .sum::<f64>()
        .max(0.0);
    let unknown = statuses
        .iter()
        .filter(|s| !matches!(s.state, State::Done(_)) && s.seconds.is_none())
        .count();
    let copyable = statuses.iter().filter(|s| s.copyable).count();
    s.push_str(&format!(
        "done {done} of {}, left {} (estimated {} of run time, the jobs' wall times summed: jobs side by side finish sooner{}; measured on the machines that ran the finished jobs, and for a started job its own latest rate){}\n",
        statuses.len(),
        statuses.len() - done,
        hours(Some(left_secs)),
        if unknown > 0 {
            format!(", plus {unknown} jobs without an estimate")
        } else {
            String::new()
        },
        if copyable > 0 {
            format!(
                "; {copyable} of them finished as the same job in a campaign beside this one and will be copied, not run"
            )
        } else {
            String::new()
        }
    ));
    s.push_str(
        &serde_json::json!({
            "target": target, "jobs": statuses.len(), "done": done,
            "left": statuses.len() - done, "left_hours": left_secs / 3600.0,
            "without_estimate": unknown, "copyable": copyable,
        })
        .to_string(),
    );
    s
}

/// A duration as `--time-budget` takes it: seconds, or a number with `s`, `m` or `h`
/// (`90m`, `2h`, `1.5h`).
pub fn parse_duration(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let (number, scale) = match t.chars().last() {
        Some('h') => (&t[..t.len() - 1], 3600.0),
        Some('m') => (&t[..t.len() - 1], 60.0),
        Some('s') => (&t[..t.len() - 1], 1.0),
        _ => (t, 1.0),
    };
    match number.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v * scale),
        _ => Err(format!("{text:?} is not a duration (e.g. 90m, 2h)")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unoptimised_build_refuses_campaign_jobs_and_says_how_to_build() {
        assert!(refuse_unoptimised(false, "build it").is_ok());
        let error = refuse_unoptimised(true, "run `cargo build --release`")
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("debug") && error.contains("`cargo build --release`"),
            "{error}"
        );
        assert_eq!(refuse_debug_build("x").is_err(), cfg!(debug_assertions));
    }

    fn job(label: &str, seed: u64, steps: u64) -> Job {
        Job {
            label: label.into(),
            algo: "carsm".into(),
            env: "CartPole-v1".into(),
            seed,
            overrides: vec![],
            total_steps: Some(steps),
            episodes: None,
        }
    }

    fn summary(wall: f64, steps: u64) -> Summary {
        serde_json::from_value(serde_json::json!({
            "algo": "carsm", "env": "CartPole-v1", "seed": 0, "episodes": 1, "updates": 1,
            "env_steps": steps, "wall_secs": wall, "solved": false, "solved_wall_secs": null,
            "solved_updates": null, "final_mean_return_100": 0.0, "out": "x",
            "final_eval_return": 0.0, "best_eval_return": 0.0, "steps_per_second": 1.0
        }))
        .unwrap()
    }

    /// Writes a finished job's `job.json` and `summary.json` under `out`.
    fn finish(out: &Path, job: &Job, wall: f64, steps: u64) {
        let d = job.dir(out);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join(JOB), serde_json::to_vec(job).unwrap()).unwrap();
        std::fs::write(
            d.join(SUMMARY),
            serde_json::to_vec(&summary(wall, steps)).unwrap(),
        )
        .unwrap();
    }

    #[test]
    fn the_machines_note_counts_the_finished_jobs_each_machine_ran() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path();
        let jobs = [
            job("A", 0, 10),
            job("A", 1, 10),
            job("B", 0, 10),
            job("B", 1, 10),
        ];
        for j in &jobs[..3] {
            finish(out, j, 5.0, 10);
        }
        assert!(
            machines_note(&jobs, out).is_none(),
            "no job recorded a machine"
        );
        let host = |from, simd: &str| probrl_run::run_dir::HostRow {
            cpu: "AMD EPYC".into(),
            threads: 2,
            build: "release".into(),
            ..probrl_run::run_dir::HostRow::here(from, simd, 2)
        };
        let record = |j: &Job, rows: &[probrl_run::run_dir::HostRow]| {
            probrl_run::run_dir::write_hosts(&j.dir(out), rows).unwrap();
        };
        // A: one session on AVX2, then a resume on AVX-512; B seed 0: one on AVX-512
        // over two sessions; B seed 1 is only started (not counted).
        record(&jobs[0], &[host(0, "avx2"), host(40, "avx512")]);
        record(&jobs[2], &[host(0, "avx512"), host(30, "avx512")]);
        std::fs::create_dir_all(jobs[3].dir(out)).unwrap();
        record(&jobs[3], &[host(0, "avx2")]);
        let note = machines_note(&jobs, out).unwrap();
        assert!(
            note.contains("AMD EPYC, avx2, 2 threads, release (1 job)")
                && note.contains("AMD EPYC, avx512, 2 threads, release (2 jobs)")
                && note.contains("1 job ran before machines were recorded"),
            "{note}"
        );
    }

    fn statuses() -> Vec<JobStatus> {
        let st = |job, state, seconds| JobStatus {
            job,
            state,
            seconds,
            copyable: false,
        };
        vec![
            st(
                job("A", 0, 1000),
                State::Done(Box::new(summary(3600.0, 1000))),
                Some(3600.0),
            ),
            st(job("A", 1, 1000), State::Left, Some(3600.0)),
            st(job("B", 0, 4000), State::Left, Some(14_400.0)),
            st(job("C", 0, 500), State::Started, Some(1800.0)),
            st(job("D", 0, 10), State::Left, None),
            st(job("D", 1, 10), State::Left, None),
        ]
    }

    #[test]
    fn a_time_budget_starts_what_fits_longest_first_and_probes_unmeasured_cells() {
        let s = statuses();
        // 2 h on 2 threads: A (1 h) and C (0.5 h) fit, B (4 h) never does; D is
        // measured by its first seed.
        assert_eq!(select(&s, Some(7200.0), 2), vec![1, 3, 4]);
        // 1 h on 1 thread: A alone (longest first), then D's probe.
        assert_eq!(select(&s, Some(3600.0), 1), vec![1, 4]);
        assert_eq!(select(&s, None, 2), vec![1, 2, 3, 4, 5]);
    }

    #[test]
    fn lanes_take_started_jobs_then_unpriced_then_the_longest() {
        let s = statuses();
        // C is started; D's two seeds have no estimate (grid order kept between them);
        // then B (4 h) before A (1 h).
        assert_eq!(run_order(&s, &[1, 2, 3, 4, 5]), vec![3, 4, 5, 2, 1]);
        assert_eq!(run_order(&s, &[1, 2]), vec![2, 1]);
        assert!(run_order(&s, &[]).is_empty());
    }

    #[test]
    fn estimates_come_from_finished_runs() {
        let dir = tempfile::tempdir().unwrap();
        let jobs = [
            job("A", 0, 1000),
            job("A", 1, 1000),
            job("B", 0, 4000),
            job("E", 0, 10),
        ];
        finish(dir.path(), &jobs[0], 100.0, 1000);
        let done = jobs[0].dir(dir.path());
        let st = status(&jobs, dir.path());
        assert!(matches!(st[0].state, State::Done(_)) && matches!(st[1].state, State::Left));
        assert_eq!(st[1].seconds, Some(100.0)); // the same cell
        assert_eq!(st[2].seconds, Some(400.0)); // 0.1 s per step, 4,000 steps
        let text = status_text("fig3.2", &st);
        assert!(
            text.contains("done 1 of 4, left 3") && text.contains("\"done\":1"),
            "{text}"
        );
        // Pruning keeps the small files only.
        std::fs::write(done.join("checkpoint.safetensors"), b"x").unwrap();
        std::fs::create_dir_all(done.join("snapshots")).unwrap();
        prune(&done).unwrap();
        let mut left: Vec<_> = std::fs::read_dir(&done)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect();
        left.sort();
        assert_eq!(left, vec![JOB, SUMMARY]);
    }

    #[test]
    fn an_estimate_follows_its_row_before_its_algorithm() {
        // Two rows of one algorithm that cost 10× apart: a row with no finished run on
        // this environment takes its own rate from another environment, not the cheap
        // row's from this one; a row never run anywhere takes the algorithm's.
        let at = |label: &str, env: &str, seed: u64| Job {
            label: label.into(),
            algo: "qt-opt".into(),
            env: env.into(),
            seed,
            overrides: vec![],
            total_steps: Some(1000),
            episodes: None,
        };
        let dir = tempfile::tempdir().unwrap();
        let finished = [
            (at("cem", "Pendulum-v1", 0), 50.0),
            (at("uniform", "Hopper-v5", 0), 5.0),
        ];
        for (j, wall) in &finished {
            finish(dir.path(), j, *wall, 1000);
        }
        let jobs = [
            finished[0].0.clone(),
            finished[1].0.clone(),
            at("cem", "Hopper-v5", 0),
            at("other", "Hopper-v5", 0),
        ];
        let st = status(&jobs, dir.path());
        assert_eq!(st[2].seconds, Some(50.0)); // CEM's own rate, from Pendulum
        assert_eq!(st[3].seconds, Some(5.0)); // the algorithm's on Hopper
    }

    #[test]
    fn an_identical_finished_job_of_another_campaign_is_copied_not_rerun() {
        let root = tempfile::tempdir().unwrap();
        let (first, second) = (
            root.path().join("table4.1-medium"),
            root.path().join("table4.2-medium"),
        );
        let same = job("IDAC", 0, 1000);
        let longer = job("IDAC", 1, 2000); // another budget: not the same run
        finish(&first, &same, 100.0, 1000);
        finish(&first, &job("IDAC", 1, 1000), 100.0, 1000);
        std::fs::write(same.dir(&first).join("metrics.csv"), "env_steps\n1000\n").unwrap();
        std::fs::write(same.dir(&first).join("checkpoint.safetensors"), b"x").unwrap();
        std::fs::create_dir_all(&second).unwrap();
        let mut variant = job("IDAC-single", 0, 3000);
        variant.overrides = vec!["critics=1".into()];
        let jobs = [same.clone(), longer.clone(), variant.clone()];
        // Before: the status says it will be copied, and costs nothing; the longer job
        // is estimated from the same configuration's rate beside it (0.1 s a step), and
        // a row of other overrides, unmeasured here, from the same algorithm's there.
        let before = status(&jobs, &second);
        assert!(before[0].copyable && !before[1].copyable && !before[2].copyable);
        assert_eq!(before[0].seconds, Some(0.0));
        assert_eq!(before[1].seconds, Some(200.0));
        assert_eq!(before[2].seconds, Some(300.0));
        let mut elsewhere = variant.clone();
        elsewhere.env = "Acrobot-v1".into();
        assert_eq!(
            status(&[elsewhere], &second)[0].seconds,
            None,
            "another task: no price"
        );
        assert!(
            status_text("table4.2", &before)
                .contains("1 of them finished as the same job in a campaign beside")
        );
        assert_eq!(adopt_identical(&jobs, &second).unwrap(), 1);
        let copy = same.dir(&second);
        let mut files: Vec<_> = std::fs::read_dir(&copy)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect();
        files.sort();
        // The small files only, and where they came from.
        assert_eq!(files, vec![COPIED_FROM, JOB, "metrics.csv", SUMMARY]);
        assert_eq!(summary_in(&copy).unwrap().out, copy.display().to_string());
        assert!(!longer.dir(&second).exists());
        let st = status(&jobs, &second);
        assert!(matches!(st[0].state, State::Done(_)) && matches!(st[1].state, State::Left));
        let note = copies_note(&jobs, &second).unwrap();
        assert!(note.contains("1 from `table4.1-medium`"), "{note}");
        // Nothing twice, and a copy of a copy names the first campaign.
        assert_eq!(adopt_identical(&jobs, &second).unwrap(), 0);
        let third = root.path().join("table4.3-medium");
        std::fs::create_dir_all(third.join("runs")).unwrap();
        std::fs::remove_dir_all(same.dir(&first)).unwrap();
        assert_eq!(adopt_identical(&jobs, &third).unwrap(), 1);
        assert_eq!(
            std::fs::read_to_string(same.dir(&third).join(COPIED_FROM)).unwrap(),
            "table4.1-medium\n"
        );
        // A job begun here is left to finish as it is.
        let fourth = root.path().join("fig0-medium");
        std::fs::create_dir_all(same.dir(&fourth)).unwrap();
        assert_eq!(adopt_identical(&jobs, &fourth).unwrap(), 0);
        assert!(copies_note(&jobs, &fourth).is_none());
    }

    #[test]
    fn a_started_job_is_estimated_by_what_is_left_of_it() {
        let dir = tempfile::tempdir().unwrap();
        let jobs = [job("A", 0, 1000), job("A", 1, 1000)];
        finish(dir.path(), &jobs[0], 100.0, 1000);
        let started = jobs[1].dir(dir.path());
        std::fs::create_dir_all(&started).unwrap();
        std::fs::write(started.join(JOB), serde_json::to_vec(&jobs[1]).unwrap()).unwrap();
        std::fs::write(
            started.join("run.json"),
            br#"{"algo":"carsm","env":"CartPole-v1","seed":1}"#,
        )
        .unwrap();
        std::fs::write(
            started.join("metrics.csv"),
            "env_steps,episodes\n250,3\n750,9\n",
        )
        .unwrap();
        std::fs::write(started.join(probrl_run::run_dir::CHECKPOINT), b"checkpoint").unwrap();
        let st = status(&jobs, dir.path());
        assert!(matches!(st[1].state, State::Started), "{:?}", st[1].state);
        // A quarter of the cell's 100 s is left.
        assert_eq!(st[1].seconds, Some(25.0));
        // Once it logs its own rate, that decides: 250 steps left at the last three
        // rows' 5 steps/s (the first, 100 steps/s, was before learning started).
        std::fs::write(
            started.join(probrl_run::run_dir::TIMING),
            "update,wall_secs,steps_per_sec\n1,2.5,100.0\n2,40.0,4.0\n3,90.0,5.0\n4,140.0,6.0\n",
        )
        .unwrap();
        let st = status(&jobs, dir.path());
        assert_eq!(st[1].seconds, Some(50.0));
    }

    #[test]
    fn durations_parse() {
        assert_eq!(parse_duration("2h").unwrap(), 7200.0);
        assert_eq!(parse_duration("90m").unwrap(), 5400.0);
        assert_eq!(parse_duration("30").unwrap(), 30.0);
        assert!(parse_duration("soon").is_err() && parse_duration("-1h").is_err());
    }
}
