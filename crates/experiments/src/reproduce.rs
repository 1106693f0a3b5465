//! Every reproduce target by name — `probrl reproduce`, the Python package's
//! `probrl.reproduce` and `probrl.sweep` read this one list — and, for the targets that
//! are grids of training runs, their jobs ([`plan`]), so that a scheduler can run them
//! one by one and [`reproduce`] then only writes the report.

use std::path::{Path, PathBuf};

use crate::ExperimentError;
use crate::fig23::Budget;
use crate::grid::{Job, Schedule};

/// The reproduce targets: (name, one line for `--help`).
pub const TARGETS: &[(&str, &str)] = &[
    (
        "fig2.3",
        "ARSM-MC vs A2C vs RELAX on CartPole, Acrobot, LunarLander (§2.4.4)",
    ),
    (
        "table2.1",
        "categorical VAEs on binarised MNIST, every estimator (§2.4.2)",
    ),
    (
        "table2.2",
        "the stochastic categorical network on MNIST (§2.4.3)",
    ),
    (
        "fig3.1",
        "Gaussian vs discrete policy on App. B.2.1's bimodal bandit, 100 trials (§3.4.1)",
    ),
    (
        "fig3.2",
        "CARSM vs ARSM-MC, A2C, RELAX (per episode; Fig B.2 per step); continuous CartPole, C up to 1,001 (§3.4.2-3.4.3)",
    ),
    (
        "figB.2",
        "the runs of fig3.2 per environment step, rollouts included (App. B.2.3)",
    ),
    (
        "fig3.3",
        "CARSM vs A2C (Gaussian and discrete) on six discretised control tasks, C = 11 (§3.4.4)",
    ),
    (
        "fig3.4",
        "CARSM-TRPO vs TRPO (Gaussian and discrete) on the same tasks (§3.4.5)",
    ),
    (
        "carsm-ablation",
        "CARSM with the authors' code's settings one at a time, with critic diagnostics (Ch. 3)",
    ),
    (
        "pg-gradient",
        "CARSM's, A2C's, REINFORCE's and ARSM-MC's policy gradients against the true one at fixed policies along training (Ch. 3)",
    ),
    (
        "fig3.5",
        "a discrete (CARSM) and a Gaussian (A2C) policy at one Reacher state over training (§3.4.4)",
    ),
    (
        "table4.1",
        "IDAC against SAC, TD3 and PPO, with Fig 4.1's curves (§4.3.1)",
    ),
    (
        "table4.2",
        "IDAC's ablations (Table 4.2), with Fig 4.3's curves (§4.3.2)",
    ),
    ("fig4.1", "the learning curves of Table 4.1 (runs table4.1)"),
    (
        "fig4.2",
        "semi-implicit vs Gaussian actions and generator matching (§4.3.1)",
    ),
    ("fig4.3", "the learning curves of Table 4.2 (runs table4.2)"),
];

/// How to reproduce a target (the options of `probrl reproduce`).
#[derive(Clone, Debug)]
pub struct ReproduceOptions {
    /// quick (minutes) or paper.
    pub budget: Budget,
    /// Seeds per arm (default: the target's for the budget).
    pub seeds: Option<u64>,
    /// Output directory (default: `runs/<target>`).
    pub out: Option<PathBuf>,
    /// No per-run lines.
    pub quiet: bool,
    /// table2.1/2.2: epochs per run instead of the budget's.
    pub epochs: Option<usize>,
    /// table2.1/2.2: the MNIST directory.
    pub data_dir: Option<PathBuf>,
    /// fig3.1: trials per policy and setting.
    pub trials: usize,
    /// fig2.3: only these environments.
    pub envs: Option<Vec<String>>,
    /// Start every run afresh instead of keeping the finished ones in `out/runs`
    /// (after changing the code, say).
    pub fresh: bool,
    /// table2.1/2.2: only these columns (labels, or the slugs that name their runs).
    pub columns: Option<Vec<String>>,
    /// table2.1/2.2: train nothing, write the report from the runs in `out/runs`
    /// (unfinished ones at the epochs they have).
    pub report_only: bool,
    /// Grid targets: every job, or a campaign's ([`crate::campaign`]).
    pub schedule: Schedule,
}

impl ReproduceOptions {
    /// The defaults of `probrl reproduce` at `budget`.
    pub fn new(budget: Budget) -> Self {
        Self {
            budget,
            seeds: None,
            out: None,
            quiet: false,
            epochs: None,
            data_dir: None,
            trials: 100,
            envs: None,
            fresh: false,
            columns: None,
            report_only: false,
            schedule: Schedule::All,
        }
    }
}

/// A campaign's folder for `target` at `budget` (relative to the checkout):
/// `docs/results/<target>-<budget>`.
pub fn campaign_dir(target: &str, budget: Budget) -> PathBuf {
    PathBuf::from(format!(
        "docs/results/{}-{}",
        canonical(target),
        budget.name()
    ))
}

/// `probrl reproduce … --status`: where the campaign (or grid) of `target` in
/// [`out_dir`] stands — done, started, left jobs and the hours left.
pub fn status(target: &str, options: &ReproduceOptions) -> Result<String, ExperimentError> {
    let Some(jobs) = plan(target, options)? else {
        return Err(ExperimentError::Config(format!(
            "{target} is one process, not a grid of jobs: --status and campaigns are for \
             fig2.3, fig3.2–3.4, carsm-ablation and table4.1/4.2 (table2.1/2.2 accumulate with --columns and \
             --report-only)"
        )));
    };
    let out = out_dir(target, options);
    Ok(crate::campaign::status_text(
        target,
        &crate::campaign::status(&jobs, &out),
    ))
}

/// What a reproduce target wrote.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// Its `report.md`.
    pub report: PathBuf,
    /// The headline numbers: the JSON object `probrl reproduce` prints last.
    pub headline: serde_json::Value,
}

/// The name of a known target, or an error that lists them.
fn check_target(target: &str) -> Result<(), ExperimentError> {
    if TARGETS.iter().any(|t| t.0 == target) {
        return Ok(());
    }
    let names: Vec<&str> = TARGETS.iter().map(|t| t.0).collect();
    let closest = probrl_run::names::closest(target, names.iter().copied(), 0.5)
        .map_or(String::new(), |c| format!(" (did you mean `{c}`?)"));
    Err(ExperimentError::Config(format!(
        "unknown result `{target}`{closest}; known: {}",
        names.join(", ")
    )))
}

/// The target whose runs a figure shows (Fig 4.1 is Table 4.1's curves, Fig B.2 is
/// Fig 3.2's runs per step).
fn canonical(target: &str) -> &str {
    match target {
        "fig4.1" => "table4.1",
        "fig4.3" => "table4.2",
        "figB.2" => "fig3.2",
        other => other,
    }
}

/// The output directory of `target`: `options.out`, else `runs/<target>`.
pub fn out_dir(target: &str, options: &ReproduceOptions) -> PathBuf {
    options
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/{}", canonical(target))))
}

/// The training runs of a grid target, or `None` for a target that is one process
/// (the MNIST tables, fig3.1, fig3.5, fig4.2).
pub fn plan(target: &str, options: &ReproduceOptions) -> Result<Option<Vec<Job>>, ExperimentError> {
    use crate::{ch3, fig23, table4};
    check_target(target)?;
    check_options(target, options)?;
    let (budget, seeds) = (options.budget, options.seeds);
    Ok(match canonical(target) {
        "fig2.3" => Some(fig23::jobs(budget, seeds, options.envs.as_deref())),
        "fig3.2" => Some(ch3::jobs(ch3::Figure::Fig32, budget, seeds)),
        "fig3.3" => Some(ch3::jobs(ch3::Figure::Fig33, budget, seeds)),
        "fig3.4" => Some(ch3::jobs(ch3::Figure::Fig34, budget, seeds)),
        "carsm-ablation" => Some(ch3::jobs(ch3::Figure::CarsmAblation, budget, seeds)),
        "table4.1" => Some(table4::jobs(table4::Target::Table41, budget, seeds)),
        "table4.2" => Some(table4::jobs(table4::Target::Table42, budget, seeds)),
        _ => None,
    })
}

/// Rejects options that `target` does not take: environments (fig2.3 only), columns
/// and report-only (the MNIST tables only), the medium budget (the MNIST tables only).
fn check_options(target: &str, options: &ReproduceOptions) -> Result<(), ExperimentError> {
    let bad = |m: String| Err(ExperimentError::Config(m));
    let mnist = matches!(target, "table2.1" | "table2.2");
    if options.envs.is_some() && target != "fig2.3" {
        return bad(format!(
            "choosing environments is for fig2.3 only, not {target}"
        ));
    }
    if !mnist && options.columns.is_some() {
        return bad(format!(
            "choosing columns is for table2.1 and table2.2, not {target}"
        ));
    }
    if !mnist && target != "pg-gradient" && options.report_only {
        return bad(format!(
            "--report-only is for table2.1, table2.2 and pg-gradient, not {target}"
        ));
    }
    let grid = matches!(
        canonical(target),
        "fig2.3" | "fig3.2" | "fig3.3" | "fig3.4" | "carsm-ablation" | "table4.1" | "table4.2"
    );
    if !grid && options.schedule != Schedule::All {
        return bad(format!(
            "campaigns are for the grid targets (fig2.3, fig3.2–3.4, carsm-ablation, \
             table4.1/4.2), not \
             {target}; table2.1/2.2 accumulate with --columns and --report-only"
        ));
    }
    if !mnist && options.budget == Budget::Medium {
        return bad(format!(
            "the medium budget is for table2.1 and table2.2; {target} has quick and paper"
        ));
    }
    Ok(())
}

/// Runs `target` (a grid's finished runs are kept: see [`crate::grid`]) and writes its
/// report.
pub fn reproduce(target: &str, options: &ReproduceOptions) -> Result<Outcome, ExperimentError> {
    use crate::{ch3, fig23, fig31, fig35, fig42, table4, table21, table22};
    check_target(target)?;
    check_options(target, options)?;
    let out = out_dir(target, options);
    if options.fresh {
        crate::remove_run_dir(&out.join("runs"))?;
    }
    let (budget, seeds, quiet) = (options.budget, options.seeds, options.quiet);
    let report_only = |report: &Path| serde_json::json!({ "report": report.display().to_string() });
    let outcome = match canonical(target) {
        "fig2.3" => {
            let report = fig23::reproduce(
                budget,
                seeds,
                options.envs.as_deref(),
                &out,
                quiet,
                options.schedule,
            )?;
            let headline = report_only(&report);
            Outcome { report, headline }
        }
        table @ ("table2.1" | "table2.2") => {
            let selection = table21::Selection {
                columns: options.columns.as_deref(),
                report_only: options.report_only,
            };
            let run = if table == "table2.1" {
                table21::reproduce
            } else {
                table22::reproduce
            };
            let report = run(
                budget,
                seeds,
                options.epochs,
                options.data_dir.as_deref(),
                &out,
                quiet,
                selection,
            )?;
            let headline = report_only(&report);
            Outcome { report, headline }
        }
        "fig3.1" => {
            let config = fig31::Fig31Config {
                trials: options.trials,
                ..Default::default()
            };
            let (results, report) = fig31::reproduce(&config, &out, quiet)?;
            Outcome {
                report,
                headline: fig31::headline(&results),
            }
        }
        name @ ("fig3.2" | "fig3.3" | "fig3.4" | "carsm-ablation") => {
            let figure = match name {
                "fig3.3" => ch3::Figure::Fig33,
                "fig3.4" => ch3::Figure::Fig34,
                "carsm-ablation" => ch3::Figure::CarsmAblation,
                _ => ch3::Figure::Fig32,
            };
            let (report, curves) =
                ch3::reproduce(figure, budget, seeds, &out, quiet, options.schedule)?;
            Outcome {
                report,
                headline: ch3::headline(figure, &curves),
            }
        }
        "pg-gradient" => {
            let config = crate::pg_gradient::StudyConfig::default();
            let (report, found) =
                crate::pg_gradient::reproduce(budget, &config, &out, quiet, options.report_only)?;
            let results: Vec<_> = found
                .iter()
                .flat_map(|f| {
                    f.study
                        .points
                        .iter()
                        .filter(|p| p.averaged == 1)
                        .map(move |p| {
                            serde_json::json!({
                                "task": f.task, "trained_steps": f.trained_steps,
                                "estimator": p.estimator, "relative_mse": p.logits.relative_mse,
                                "cosine": p.logits.cosine,
                            })
                        })
                })
                .collect();
            Outcome {
                report,
                headline: serde_json::json!({ "target": "pg-gradient", "results": results }),
            }
        }
        "fig3.5" => {
            let (report, evolutions) = fig35::reproduce(budget, "Reacher-v5", &out, quiet)?;
            let peaks: Vec<_> = evolutions
                .iter()
                .map(|e| serde_json::json!({ "policy": e.label, "steps": e.steps, "peak": e.peak }))
                .collect();
            Outcome {
                report,
                headline: serde_json::json!({ "target": "fig3.5", "results": peaks }),
            }
        }
        "fig4.2" => {
            let (report, headline) = fig42::reproduce(budget, &out, quiet)?;
            Outcome { report, headline }
        }
        table @ ("table4.1" | "table4.2") => {
            let which = if table == "table4.1" {
                table4::Target::Table41
            } else {
                table4::Target::Table42
            };
            let (report, rows) =
                table4::reproduce(which, budget, seeds, &out, quiet, options.schedule)?;
            let headline =
                serde_json::json!({ "report": report.display().to_string(), "results": rows });
            Outcome { report, headline }
        }
        other => unreachable!("check_target admitted `{other}`"),
    };
    Ok(outcome)
}
