//! Fig 2.3 (and Fig A.4c): discrete-action policy optimisation on CartPole, Acrobot
//! and LunarLander — learning curves (median and 10th–90th percentiles over seeds of
//! the moving-average evaluation return) and log gradient variance, from run
//! directories written by `probrl train`, and the whole grid as one command.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use probrl_agents::Summary;

use crate::grid::{Job, Schedule, finished, run_grid};
use crate::plot::{Panel, Series, draw_grid, seed_count_label};
use crate::{ExperimentError, write_atomic};

/// One run directory's metrics.
#[derive(Clone, Debug, Default)]
pub struct RunMetrics {
    /// Algorithm.
    pub algo: String,
    /// Environment.
    pub env: String,
    /// Seed.
    pub seed: u64,
    /// Column names of metrics.csv.
    pub columns: Vec<String>,
    /// Rows (NaN for empty cells).
    pub rows: Vec<Vec<f64>>,
}

impl RunMetrics {
    /// Reads `dir/run.json` and `dir/metrics.csv`.
    pub fn load(dir: &Path) -> Result<Self, ExperimentError> {
        let read = |name: &str| {
            std::fs::read_to_string(dir.join(name)).map_err(|source| ExperimentError::Io {
                path: dir.join(name).display().to_string(),
                source,
            })
        };
        let bad = |m: String| ExperimentError::Config(format!("{}: {m}", dir.display()));
        let run: serde_json::Value =
            serde_json::from_str(&read("run.json")?).map_err(|e| bad(format!("run.json: {e}")))?;
        let text = read("metrics.csv")?;
        let mut lines = text.lines();
        let columns: Vec<String> = lines
            .next()
            .ok_or_else(|| bad("metrics.csv is empty".into()))?
            .split(',')
            .map(str::to_string)
            .collect();
        let mut rows = Vec::new();
        for (i, line) in lines.enumerate() {
            let row: Vec<f64> = line
                .split(',')
                .map(|c| {
                    if c.is_empty() {
                        Ok(f64::NAN)
                    } else {
                        c.parse::<f64>()
                    }
                })
                .collect::<Result<_, _>>()
                .map_err(|e| bad(format!("metrics.csv row {}: {e}", i + 1)))?;
            if row.len() != columns.len() {
                return Err(bad(format!(
                    "metrics.csv row {} has {} cells",
                    i + 1,
                    row.len()
                )));
            }
            rows.push(row);
        }
        let field = |k: &str| {
            run[k]
                .as_str()
                .map(str::to_string)
                .ok_or_else(|| bad(format!("run.json has no `{k}`")))
        };
        Ok(Self {
            algo: field("algo")?,
            env: field("env")?,
            seed: run["seed"]
                .as_u64()
                .ok_or_else(|| bad("run.json has no seed".into()))?,
            columns,
            rows,
        })
    }

    /// The values of one column.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }

    /// The last row's value of a column (NaN if there is no such column or row).
    pub fn last(&self, name: &str) -> f64 {
        self.column(name)
            .and_then(|v| v.last().copied())
            .unwrap_or(f64::NAN)
    }
}

/// The q-quantile of sorted finite values (linear interpolation).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Median and 10th/90th percentile across runs of `column`, per update index (as far
/// as every run goes), thinned to at most `points` points.
fn band(runs: &[&RunMetrics], column: &str, points: usize) -> Series {
    let values: Vec<Vec<f64>> = runs.iter().filter_map(|r| r.column(column)).collect();
    let len = values.iter().map(Vec::len).min().unwrap_or(0);
    let step = len.div_ceil(points.max(1)).max(1);
    let mut series = Series::default();
    for u in (0..len).step_by(step) {
        let mut at: Vec<f64> = values
            .iter()
            .map(|v| v[u])
            .filter(|x| x.is_finite())
            .collect();
        if at.is_empty() {
            continue;
        }
        at.sort_by(f64::total_cmp);
        let x = (u + 1) as f64;
        series.points.push((x, quantile(&at, 0.5)));
        series
            .band
            .push((x, quantile(&at, 0.1), quantile(&at, 0.9)));
    }
    series
}

/// Mean ± one standard deviation across runs of `column` against the `env_steps`
/// column, per row index as far as every run goes (step-based runs evaluate at the
/// same steps for the same config).
fn step_band(runs: &[&RunMetrics], column: &str) -> Series {
    let values: Vec<Vec<f64>> = runs.iter().filter_map(|r| r.column(column)).collect();
    let steps = runs[0].column("env_steps").unwrap_or_default();
    let len = values
        .iter()
        .map(Vec::len)
        .min()
        .unwrap_or(0)
        .min(steps.len());
    let mut series = Series::default();
    for (u, &x) in steps.iter().enumerate().take(len) {
        let at: Vec<f64> = values
            .iter()
            .map(|v| v[u])
            .filter(|x| x.is_finite())
            .collect();
        if at.is_empty() {
            continue;
        }
        let (mean, sd) = crate::mean_std(&at);
        series.points.push((x, mean));
        series.band.push((x, mean - sd, mean + sd));
    }
    series
}

/// The runs grouped by environment, then algorithm.
fn by_env_and_algo<'a>(
    runs: &[&'a RunMetrics],
) -> BTreeMap<&'a str, BTreeMap<&'a str, Vec<&'a RunMetrics>>> {
    let mut by_env: BTreeMap<&str, BTreeMap<&str, Vec<&RunMetrics>>> = BTreeMap::new();
    for r in runs {
        by_env
            .entry(&r.env)
            .or_default()
            .entry(&r.algo)
            .or_default()
            .push(r);
    }
    by_env
}

/// Writes `panels` as a `rows × cols` grid to `<out>/<name>.png` and `.svg`.
fn write_figure(
    out: &Path,
    name: &str,
    rows: usize,
    cols: usize,
    panels: &[Panel],
) -> Result<Vec<PathBuf>, ExperimentError> {
    std::fs::create_dir_all(out).map_err(|source| ExperimentError::Io {
        path: out.display().to_string(),
        source,
    })?;
    let mut written = Vec::new();
    for ext in ["png", "svg"] {
        let path = out.join(format!("{name}.{ext}"));
        draw_grid(&path, rows, cols, panels)?;
        written.push(path);
    }
    Ok(written)
}

/// Learning curves of step-based runs (SAC, TD3, PPO, …): one panel per environment,
/// evaluation return against environment steps, one line per algorithm (mean over
/// seeds, ± one standard deviation band). Writes `<out>/learning_curves.png` and
/// `.svg`.
fn plot_step_runs(runs: &[&RunMetrics], out: &Path) -> Result<Vec<PathBuf>, ExperimentError> {
    let by_env = by_env_and_algo(runs);
    let algos: BTreeSet<&str> = by_env.values().flat_map(|a| a.keys().copied()).collect();
    let algos: Vec<&str> = algos.into_iter().collect();
    let panels: Vec<Panel> = by_env
        .iter()
        .map(|(env, runs_of)| Panel {
            title: env.to_string(),
            y_label: "evaluation return".into(),
            x_label: "environment steps".into(),
            reference: probrl_envs::registry::spec(env)
                .ok()
                .and_then(|s| s.reward_threshold),
            series: in_label_slots(
                &algos,
                runs_of.iter().map(|(a, rs)| {
                    let series = Series {
                        label: seed_count_label(&a.to_uppercase(), rs.len()),
                        ..step_band(rs, "charts/eval_return")
                    };
                    (*a, series)
                }),
            ),
            ..Default::default()
        })
        .collect();
    write_figure(out, "learning_curves", 1, panels.len(), &panels)
}

/// A panel's series placed at their labels' positions in `labels` (the labels of every
/// panel of a figure), with empty series where the panel has none: a method keeps one
/// colour across the panels even where a panel lacks another method (a campaign's
/// unfinished cells).
fn in_label_slots<'a>(
    labels: &[&str],
    series: impl IntoIterator<Item = (&'a str, Series)>,
) -> Vec<Series> {
    let mut slots = vec![Series::default(); labels.len()];
    for (label, s) in series {
        if let Some(i) = labels.iter().position(|l| *l == label) {
            slots[i] = s;
        }
    }
    while slots.last().is_some_and(|s| s.points.is_empty()) {
        slots.pop();
    }
    slots
}

/// Learning curves of labelled groups of step-based runs (Fig 4.1, Fig 4.3): one panel
/// per environment, one line per label — the mean over its runs of the evaluation
/// return, smoothed by a trailing moving average of `smooth` evaluations, ± one
/// standard deviation. `groups` holds (environment, label, run directories). Writes
/// `<out>/<name>.png` and `.svg`.
pub fn plot_labelled(
    groups: &[(String, String, Vec<PathBuf>)],
    out: &Path,
    name: &str,
    smooth: usize,
) -> Result<Vec<PathBuf>, ExperimentError> {
    plot_labelled_column(
        groups,
        out,
        name,
        smooth,
        ("charts/eval_return", "evaluation return"),
    )
}

/// [`plot_labelled`] for any metrics column (`column`, with its axis label): groups
/// whose runs do not log it are left out.
pub fn plot_labelled_column(
    groups: &[(String, String, Vec<PathBuf>)],
    out: &Path,
    name: &str,
    smooth: usize,
    (column, y_label): (&str, &str),
) -> Result<Vec<PathBuf>, ExperimentError> {
    let panels = labelled_panels(groups, smooth, (column, y_label))?;
    // Rows whose runs end at very different steps (PPO's 10⁶ beside 2·10⁵) squeeze the
    // shorter curves into a corner: a second row shows the panels up to the shorter ends.
    let zooms: Vec<Panel> = panels
        .iter()
        .filter_map(zoomed_to_the_shorter_runs)
        .collect();
    if !panels.is_empty() && zooms.len() == panels.len() {
        let cols = panels.len();
        let both: Vec<Panel> = panels.into_iter().chain(zooms).collect();
        return write_figure(out, name, 2, cols, &both);
    }
    write_figure(out, name, 1, panels.len(), &panels)
}

/// The panels of [`plot_labelled_column`]: one per environment, a label's series in
/// the same slot (colour) in every panel.
fn labelled_panels(
    groups: &[(String, String, Vec<PathBuf>)],
    smooth: usize,
    (column, y_label): (&str, &str),
) -> Result<Vec<Panel>, ExperimentError> {
    let mut labels: Vec<&str> = Vec::new();
    for (_, label, _) in groups {
        if !labels.contains(&label.as_str()) {
            labels.push(label);
        }
    }
    let mut by_env: BTreeMap<&str, Vec<(&str, Series)>> = BTreeMap::new();
    for (env, label, dirs) in groups {
        let mut runs: Vec<RunMetrics> = dirs
            .iter()
            .map(|d| RunMetrics::load(d))
            .collect::<Result<_, _>>()?;
        runs.retain(|r| r.columns.iter().any(|c| c == column));
        if runs.is_empty() {
            continue;
        }
        for r in &mut runs {
            let Some(i) = r.columns.iter().position(|c| c == column) else {
                continue;
            };
            let raw: Vec<f64> = r.rows.iter().map(|row| row[i]).collect();
            for (t, row) in r.rows.iter_mut().enumerate() {
                let from = (t + 1).saturating_sub(smooth.max(1));
                row[i] = raw[from..=t].iter().sum::<f64>() / (t + 1 - from) as f64;
            }
        }
        let refs: Vec<&RunMetrics> = runs.iter().collect();
        let series = Series {
            label: seed_count_label(label, runs.len()),
            ..step_band(&refs, column)
        };
        by_env.entry(env).or_default().push((label, series));
    }
    Ok(by_env
        .into_iter()
        .map(|(env, series)| Panel {
            title: env.to_string(),
            y_label: y_label.into(),
            x_label: "environment steps".into(),
            series: in_label_slots(&labels, series),
            ..Default::default()
        })
        .collect())
}

/// `panel` cut at the last step of its longest series that ends before half of the
/// longest one's (titled "…, first N steps"); `None` when every series ends past half.
fn zoomed_to_the_shorter_runs(panel: &Panel) -> Option<Panel> {
    let ends: Vec<f64> = panel
        .series
        .iter()
        .filter_map(|s| s.points.last().map(|&(x, _)| x))
        .collect();
    let longest = ends.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let shorter = ends
        .iter()
        .copied()
        .filter(|&end| end < longest / 2.0)
        .fold(f64::NEG_INFINITY, f64::max);
    shorter.is_finite().then(|| Panel {
        title: format!("{}, first {shorter:.0} steps", panel.title),
        x_max: Some(shorter),
        ..panel.clone()
    })
}

/// Draws the runs' curves: episodic runs (the Ch. 2 agents) as Fig 2.3
/// (`fig2.3.png/.svg`), step-based runs as learning curves over environment steps
/// (`learning_curves.png/.svg`); returns the files written.
pub fn plot_runs(dirs: &[PathBuf], out: &Path) -> Result<Vec<PathBuf>, ExperimentError> {
    if dirs.is_empty() {
        return Err(ExperimentError::Config("no run directories given".into()));
    }
    let runs: Vec<RunMetrics> = dirs
        .iter()
        .map(|d| RunMetrics::load(d))
        .collect::<Result<_, _>>()?;
    let (episodic, steps): (Vec<&RunMetrics>, Vec<&RunMetrics>) = runs
        .iter()
        .partition(|r| r.column("charts/eval_return_mean_100").is_some());
    let mut written = Vec::new();
    if !steps.is_empty() {
        written.extend(plot_step_runs(&steps, out)?);
    }
    if !episodic.is_empty() {
        written.extend(plot_episodic_runs(&episodic, out)?);
    }
    Ok(written)
}

/// Draws Fig 2.3 from run directories: one column per environment, rows for the
/// moving-average evaluation return and the gradient variance (log scale); one line
/// per algorithm (median over seeds, 10th–90th percentile band). Writes
/// `<out>/fig2.3.png` and `.svg`; returns their paths.
fn plot_episodic_runs(runs: &[&RunMetrics], out: &Path) -> Result<Vec<PathBuf>, ExperimentError> {
    let by_env = by_env_and_algo(runs);
    let envs: Vec<&str> = by_env.keys().copied().collect();
    let mut returns = Vec::new();
    let mut variances = Vec::new();
    for env in &envs {
        let algos = &by_env[env];
        let threshold = probrl_envs::registry::spec(env)
            .ok()
            .and_then(|s| s.reward_threshold);
        let label = |algo: &str, n: usize| seed_count_label(&algo.to_uppercase(), n);
        returns.push(Panel {
            title: env.to_string(),
            y_label: "return, mean of last 100".into(),
            x_label: "episode".into(),
            reference: threshold,
            series: algos
                .iter()
                .map(|(a, rs)| Series {
                    label: label(a, rs.len()),
                    ..band(rs, "charts/eval_return_mean_100", 300)
                })
                .collect(),
            ..Default::default()
        });
        variances.push(Panel {
            title: format!("{env}: gradient variance"),
            y_label: "variance".into(),
            x_label: "episode".into(),
            log_y: true,
            series: algos
                .iter()
                .map(|(a, rs)| Series {
                    label: label(a, rs.len()),
                    ..band(rs, "charts/grad_variance", 300)
                })
                .collect(),
            ..Default::default()
        });
    }
    returns.extend(variances);
    write_figure(out, "fig2.3", 2, envs.len(), &returns)
}

/// How much of Fig 2.3 to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Budget {
    /// Minutes: fewer episodes and seeds (README says how many).
    Quick,
    /// Hours, for the MNIST tables only: the decisive estimators long enough to decide
    /// (Table 2.1: 100 epochs, two learning rates).
    Medium,
    /// The dissertation's episode counts and 10 seeds.
    Paper,
}

impl Budget {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Quick => "quick",
            Self::Medium => "medium",
            Self::Paper => "paper",
        }
    }
}

impl std::str::FromStr for Budget {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "quick" => Ok(Self::Quick),
            "medium" => Ok(Self::Medium),
            "paper" => Ok(Self::Paper),
            other => Err(format!(
                "unknown budget `{other}`; known: quick, medium, paper"
            )),
        }
    }
}

/// The dissertation's wall times (§2.4.4) in seconds: (algo, env, seconds).
const REPORTED_SECONDS: &[(&str, &str, f64)] = &[
    ("arsm-mc", "CartPole", 677.0),
    ("arsm-mc", "Acrobot", 425.0),
    ("arsm-mc", "LunarLander", 19050.0),
    ("relax", "CartPole", 139.0),
    ("relax", "Acrobot", 172.0),
    ("relax", "LunarLander", 3493.0),
    ("a2c", "CartPole", 92.0),
    ("a2c", "Acrobot", 120.0),
    ("a2c", "LunarLander", 2708.0),
];

/// The grid of Fig 2.3 for a budget: (env, episodes, seeds).
pub fn grid(budget: Budget, seeds: Option<u64>) -> Vec<(&'static str, u64, u64)> {
    let (episodes, default_seeds): (&[(&str, u64)], u64) = match budget {
        Budget::Quick => (
            &[
                ("CartPole-v1", 500),
                ("Acrobot-v1", 500),
                ("LunarLander-v3", 150),
            ],
            3,
        ),
        Budget::Medium | Budget::Paper => (
            &[
                ("CartPole-v1", 2000),
                ("Acrobot-v1", 2000),
                ("LunarLander-v3", 5000),
            ],
            10,
        ),
    };
    episodes
        .iter()
        .map(|&(env, n)| (env, n, seeds.unwrap_or(default_seeds)))
        .collect()
}

/// The algorithms of Fig 2.3.
pub const ALGORITHMS: &[&str] = &["arsm-mc", "a2c", "relax"];

/// Fig 2.3's jobs for a budget (every algorithm × environment × seed), optionally
/// only those of the environments in `envs`.
pub fn jobs(budget: Budget, seeds: Option<u64>, envs: Option<&[String]>) -> Vec<Job> {
    let mut jobs = Vec::new();
    for (env, episodes, n_seeds) in grid(budget, seeds) {
        if envs.is_some_and(|keep| !keep.iter().any(|e| e == env)) {
            continue;
        }
        for algo in ALGORITHMS {
            for seed in 0..n_seeds {
                jobs.push(Job {
                    label: algo.to_string(),
                    algo: algo.to_string(),
                    env: env.to_string(),
                    seed,
                    overrides: Vec::new(),
                    total_steps: None,
                    episodes: Some(episodes),
                });
            }
        }
    }
    jobs
}

/// Runs Fig 2.3's grid (algorithms × environments × seeds, runs in parallel; finished
/// runs are kept, see [`crate::grid`]), then writes the plots and `report.md` into
/// `out`; returns the report's path. `envs` restricts it to some environments.
pub fn reproduce(
    budget: Budget,
    seeds: Option<u64>,
    envs: Option<&[String]>,
    out: &Path,
    quiet: bool,
    schedule: Schedule,
) -> Result<PathBuf, ExperimentError> {
    if let Some(keep) = envs {
        let known: Vec<&str> = grid(budget, seeds).iter().map(|g| g.0).collect();
        if let Some(unknown) = keep.iter().find(|e| !known.contains(&e.as_str())) {
            return Err(ExperimentError::Config(format!(
                "fig2.3 has no environment `{unknown}`; its environments: {}",
                known.join(", ")
            )));
        }
    }
    let jobs = jobs(budget, seeds, envs);
    let started = std::time::Instant::now();
    // A campaign reports what has finished (the seeds column counts them).
    let done = finished(&jobs, run_grid(&jobs, out, quiet, schedule)?);
    let total = started.elapsed().as_secs_f64();
    // The run directories here (a summary's `out` names the machine that ran it).
    let dirs: Vec<PathBuf> = done.iter().map(|(_, job, _)| job.dir(out)).collect();
    let summaries: Vec<Summary> = done.into_iter().map(|(_, _, s)| s).collect();
    plot_runs(&dirs, out)?;
    let planned = |env: &str, algo: &str| {
        jobs.iter()
            .filter(|j| j.env == env && j.algo == algo)
            .count() as u64
    };
    let mut report = report(&summaries, budget, total, &planned);
    if summaries.len() < jobs.len() {
        report.push_str(&format!(
            "\n**A campaign in progress: {} of {} runs have finished**; a cell with fewer \
             seeds than planned says \"k of n\".\n",
            summaries.len(),
            jobs.len()
        ));
    }
    crate::comparison::mark_campaign(&mut report, &jobs, out);
    let path = out.join("report.md");
    write_atomic(&path, report.as_bytes())?;
    Ok(path)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        quantile(&v, 0.5)
    }
}

/// The report; `planned(env, algo)` is the number of seeds the grid has for the cell.
fn report(
    summaries: &[Summary],
    budget: Budget,
    total_secs: f64,
    planned: &dyn Fn(&str, &str) -> u64,
) -> String {
    let mut groups: BTreeMap<(&str, &str), Vec<&Summary>> = BTreeMap::new();
    for s in summaries {
        groups.entry((&s.env, &s.algo)).or_default().push(s);
    }
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Fig 2.3 — discrete-action policy optimisation ({} budget)\n",
        budget.name()
    );
    let _ = writeln!(
        md,
        "Produced by `probrl reproduce fig2.3`; {} runs in {:.0} s of wall time on {} threads. \
         Every update is followed by one evaluation episode of the updated policy on a fresh \
         environment; curves are the median and 10th–90th percentiles over seeds of the mean \
         of the last 100 evaluation returns. Gradient variance: EMA (decay 0.99) of each \
         policy parameter's gradient moments, variance averaged over parameters.\n",
        summaries.len(),
        total_secs,
        rayon::current_num_threads()
    );
    let _ = writeln!(md, "![Fig 2.3](fig2.3.png)\n");
    let _ = writeln!(
        md,
        "| env | algorithm | seeds | episodes | final mean return (100), median [min, max] | solved | median time to solve (s) | median wall time (s) | dissertation's wall time (s) |"
    );
    let _ = writeln!(md, "|---|---|---:|---:|---|---:|---:|---:|---:|");
    for ((env, algo), runs) in &groups {
        let finals: Vec<f64> = runs.iter().map(|s| s.final_mean_return_100).collect();
        let (lo, hi) = finals
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let solved: Vec<f64> = runs.iter().filter_map(|s| s.solved_wall_secs).collect();
        let reported = REPORTED_SECONDS
            .iter()
            .find(|(a, e, _)| a == algo && env.starts_with(e))
            .map_or("–".to_string(), |r| format!("{:.0}", r.2));
        let _ = writeln!(
            md,
            "| {env} | {algo} | {} | {} | {:.1} [{lo:.1}, {hi:.1}] | {}/{} | {} | {:.2} | {reported} |",
            crate::campaign::seeds_cell(runs.len(), planned(env, algo)),
            runs[0].episodes,
            median(finals.clone()),
            solved.len(),
            runs.len(),
            if solved.is_empty() {
                "–".into()
            } else {
                format!("{:.2}", median(solved.clone()))
            },
            median(runs.iter().map(|s| s.wall_secs).collect()),
        );
    }
    let _ = writeln!(
        md,
        "\nThe dissertation's times are for finishing its runs (Fig 2.3's episode counts) with \
         the authors' TensorFlow code, rollouts one after another; ours are for this budget's \
         episode counts. The variance curves are of each method's own update direction and \
         differ in scale (ARSM-MC sums Q-valued terms over the rollout set; A2C and RELAX \
         average normalised advantages over the episode), so compare their trends rather \
         than their levels."
    );
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel_with_ends(ends: &[f64]) -> Panel {
        Panel {
            title: "HalfCheetah-v5".into(),
            series: ends
                .iter()
                .map(|&end| Series {
                    label: format!("ends at {end}"),
                    points: vec![(0.0, 0.0), (end, 1.0)],
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        }
    }

    /// A run directory with `run.json` and an evaluation curve of `evals` rows.
    fn write_run(dir: &Path, algo: &str, env: &str, evals: usize) {
        std::fs::create_dir_all(dir).unwrap();
        let run = format!(r#"{{"algo":"{algo}","env":"{env}","seed":0}}"#);
        std::fs::write(dir.join("run.json"), run).unwrap();
        let mut csv = String::from("env_steps,charts/eval_return\n");
        for i in 1..=evals {
            csv += &format!("{},{}\n", i * 1000, i);
        }
        std::fs::write(dir.join("metrics.csv"), csv).unwrap();
    }

    #[test]
    fn a_method_keeps_its_colour_in_a_panel_that_lacks_another() {
        let tmp = tempfile::tempdir().unwrap();
        let run = |name: &str, algo: &str, env: &str| {
            let dir = tmp.path().join(name);
            write_run(&dir, algo, env, 3);
            dir
        };
        // A campaign part-way: env B has no SAC run yet, and its TD3 group is empty.
        let groups = vec![
            (
                "A".to_string(),
                "SAC".to_string(),
                vec![run("sa", "sac", "A")],
            ),
            (
                "A".to_string(),
                "TD3".to_string(),
                vec![run("ta", "td3", "A")],
            ),
            (
                "A".to_string(),
                "IDAC".to_string(),
                vec![run("ia", "idac", "A")],
            ),
            ("B".to_string(), "TD3".to_string(), vec![]),
            (
                "B".to_string(),
                "IDAC".to_string(),
                vec![run("ib", "idac", "B")],
            ),
        ];
        let panels = labelled_panels(&groups, 1, ("charts/eval_return", "return")).unwrap();
        let labels =
            |p: &Panel| -> Vec<String> { p.series.iter().map(|s| s.label.clone()).collect() };
        assert_eq!(
            labels(&panels[0]),
            ["SAC (1 seed)", "TD3 (1 seed)", "IDAC (1 seed)"]
        );
        assert_eq!(
            labels(&panels[1]),
            ["", "", "IDAC (1 seed)"],
            "IDAC in its third slot"
        );
        assert!(panels[1].series[0].points.is_empty());
        // Trailing empty slots are dropped; a label no panel knows is ignored.
        let s = |l: &str| Series {
            label: l.into(),
            points: vec![(0.0, 0.0)],
            ..Default::default()
        };
        let slots = in_label_slots(&["x", "y", "z"], [("x", s("x")), ("w", s("w"))]);
        assert_eq!(slots.len(), 1);
        assert_eq!(slots[0].label, "x");
    }

    #[test]
    fn a_panel_whose_runs_end_far_apart_gets_a_companion_cut_at_the_shorter_ends() {
        // PPO at 10⁶ beside the off-policy rows at 2·10⁵ and IDAC at 10⁵.
        let zoom = zoomed_to_the_shorter_runs(&panel_with_ends(&[1e6, 2e5, 1e5])).unwrap();
        assert_eq!(zoom.x_max, Some(2e5));
        assert_eq!(zoom.title, "HalfCheetah-v5, first 200000 steps");
        assert_eq!(zoom.series.len(), 3);
        // Ends within a factor of two of each other need no companion.
        assert!(zoomed_to_the_shorter_runs(&panel_with_ends(&[1e5, 6e4])).is_none());
        assert!(zoomed_to_the_shorter_runs(&panel_with_ends(&[1e5])).is_none());
        assert!(zoomed_to_the_shorter_runs(&panel_with_ends(&[])).is_none());
    }
}
