//! Every reproduce target by name — `probrl reproduce`, the Python package's
//! `probrl.reproduce` and `probrl.sweep` read this one list — and, for the targets that
//! are grids of training runs, their jobs ([`plan`]), so that a scheduler can run them
//! one by one and [`reproduce`] then only writes the report.

use std::path::{Path, PathBuf};

use crate::ExperimentError;
use crate::fig23::Budget;
use crate::grid::{Job, Schedule};

/// One reproduce target: its name and line for `--help`, which options it takes, its
/// jobs when it is a grid of training runs (the grids run one job at a time and
/// accumulate as campaigns), and how it runs and writes its report. The CLI, the
/// Python package (`probrl.reproduce`, `probrl.sweep`) and campaigns all read
/// [`TARGETS`]; adding a target is one row here.
#[derive(Clone, Copy, Debug)]
pub struct Target {
    /// The name (`probrl reproduce NAME`).
    pub name: &'static str,
    /// One line for `--help`.
    pub about: &'static str,
    /// The target whose runs this one shows (Fig 4.1 is Table 4.1's curves, Fig B.2 is
    /// Fig 3.2's runs per step): they share its output folder and campaign.
    pub runs_of: Option<&'static str>,
    /// The jobs of a grid target at the options' budget and seeds; `None` for a target
    /// that is one process (the MNIST tables, fig3.1, fig3.5, fig4.2, pg-gradient).
    pub plan: Option<fn(&ReproduceOptions) -> Vec<Job>>,
    /// The options beyond budget, seeds and output that it takes.
    pub takes: Takes,
    /// Runs it into the output folder and writes its report.
    pub reproduce: fn(&ReproduceOptions, &Path) -> Result<Outcome, ExperimentError>,
}

/// The target-specific options a [`Target`] accepts (any other is an error).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Takes {
    /// `--envs` (a subset of its environments).
    pub envs: bool,
    /// `--columns`, `--epochs`, `--data-dir` (the MNIST tables).
    pub columns: bool,
    /// `--report-only` (the MNIST tables and pg-gradient: from their saved state; a grid:
    /// from its finished runs).
    pub report_only: bool,
    /// The medium budget (hours: the MNIST tables and Chapter 4's MuJoCo grids).
    pub medium: bool,
}

impl Takes {
    /// Nothing beyond budget, seeds and output.
    pub const NONE: Self = Self {
        envs: false,
        columns: false,
        report_only: false,
        medium: false,
    };
    /// The MNIST tables': columns (with epochs and data), report-only and the medium
    /// budget.
    pub const MNIST: Self = Self {
        envs: false,
        columns: true,
        report_only: true,
        medium: true,
    };
    /// A grid target's: `--report-only` (the report of the finished runs, nothing run).
    pub const GRID: Self = Self {
        report_only: true,
        ..Self::NONE
    };
    /// Chapter 4's MuJoCo grids: report-only and the medium budget.
    pub const MEDIUM: Self = Self {
        medium: true,
        ..Self::GRID
    };
    /// Chapter 4's one-process Fig 4.2: the medium budget.
    pub const MEDIUM_ONLY: Self = Self {
        medium: true,
        ..Self::NONE
    };
}

/// The `fig3.2` row, which figures of its runs derive from.
const FIG32: Target = Target {
    name: "fig3.2",
    about: "CARSM vs ARSM-MC, A2C, RELAX (per episode; Fig B.2 per step); continuous CartPole, C up to 1,001 (§3.4.2-3.4.3)",
    runs_of: None,
    plan: Some(plan_fig32),
    takes: Takes::GRID,
    reproduce: run_fig32,
};

/// The `table4.1` row, which figures of its runs derive from.
const TABLE41: Target = Target {
    name: "table4.1",
    about: "IDAC against SAC, TD3, TQC and PPO, with Fig 4.1's curves (§4.3.1)",
    runs_of: None,
    plan: Some(plan_table41),
    takes: Takes::MEDIUM,
    reproduce: run_table41,
};

/// The `table4.2` row, which figures of its runs derive from.
const TABLE42: Target = Target {
    name: "table4.2",
    about: "IDAC's ablations (Table 4.2), with Fig 4.3's curves (§4.3.2)",
    runs_of: None,
    plan: Some(plan_table42),
    takes: Takes::MEDIUM,
    reproduce: run_table42,
};

/// A figure of `runs_of`'s runs: its own name and help line, everything else (plan,
/// options, how it runs) the shown target's.
const fn figure_of(runs_of: Target, name: &'static str, about: &'static str) -> Target {
    Target {
        name,
        about,
        runs_of: Some(runs_of.name),
        ..runs_of
    }
}

/// Every reproduce target, in the order `probrl reproduce --help` lists them.
pub const TARGETS: &[Target] = &[
    Target {
        name: "fig2.3",
        about: "ARSM-MC vs A2C vs RELAX on CartPole, Acrobot, LunarLander (§2.4.4)",
        runs_of: None,
        plan: Some(plan_fig23),
        takes: Takes {
            envs: true,
            ..Takes::GRID
        },
        reproduce: run_fig23,
    },
    Target {
        name: "table2.1",
        about: "categorical VAEs on binarised MNIST, every estimator (§2.4.2)",
        runs_of: None,
        plan: None,
        takes: Takes::MNIST,
        reproduce: run_table21,
    },
    Target {
        name: "table2.2",
        about: "the stochastic categorical network on MNIST (§2.4.3)",
        runs_of: None,
        plan: None,
        takes: Takes::MNIST,
        reproduce: run_table22,
    },
    Target {
        name: "fig3.1",
        about: "Gaussian vs discrete policy on App. B.2.1's bimodal bandit, 100 trials (§3.4.1)",
        runs_of: None,
        plan: None,
        takes: Takes::NONE,
        reproduce: run_fig31,
    },
    FIG32,
    figure_of(
        FIG32,
        "figB.2",
        "the runs of fig3.2 per environment step, rollouts included (App. B.2.3)",
    ),
    Target {
        name: "fig3.3",
        about: "CARSM vs A2C (Gaussian and discrete) on six discretised control tasks, C = 11 (§3.4.4)",
        runs_of: None,
        plan: Some(plan_fig33),
        takes: Takes::GRID,
        reproduce: run_fig33,
    },
    Target {
        name: "fig3.4",
        about: "CARSM-TRPO vs TRPO (Gaussian and discrete) on the same tasks (§3.4.5)",
        runs_of: None,
        plan: Some(plan_fig34),
        takes: Takes::GRID,
        reproduce: run_fig34,
    },
    Target {
        name: "carsm-ablation",
        about: "CARSM with the authors' code's settings one at a time, with critic diagnostics (Ch. 3)",
        runs_of: None,
        plan: Some(plan_ablation),
        takes: Takes::GRID,
        reproduce: run_ablation,
    },
    Target {
        name: "pg-gradient",
        about: "CARSM's, A2C's, REINFORCE's and ARSM-MC's policy gradients against the true one at fixed policies along training (Ch. 3)",
        runs_of: None,
        plan: None,
        takes: Takes {
            report_only: true,
            ..Takes::NONE
        },
        reproduce: run_pg_gradient,
    },
    Target {
        name: "fig3.5",
        about: "a discrete (CARSM) and a Gaussian (A2C) policy at one Reacher state over training (§3.4.4)",
        runs_of: None,
        plan: None,
        takes: Takes::NONE,
        reproduce: run_fig35,
    },
    TABLE41,
    TABLE42,
    figure_of(
        TABLE41,
        "fig4.1",
        "the learning curves of Table 4.1 (runs table4.1)",
    ),
    Target {
        name: "fig4.2",
        about: "semi-implicit vs Gaussian actions and generator matching (§4.3.1)",
        runs_of: None,
        plan: None,
        takes: Takes {
            report_only: true,
            ..Takes::MEDIUM_ONLY
        },
        reproduce: run_fig42,
    },
    figure_of(
        TABLE42,
        "fig4.3",
        "the learning curves of Table 4.2 (runs table4.2)",
    ),
    Target {
        name: "idac-samples",
        about: "what IDAC's sample counts J, K, L cost per update and change in learning, beside SAC (Ch. 4, Table C.1)",
        runs_of: None,
        plan: Some(plan_samples),
        takes: Takes::MEDIUM,
        reproduce: run_samples,
    },
    Target {
        name: "ch5.2.1",
        about: "Q-learning over a diverse proposal policy (DPQ) vs QT-Opt's CEM, uniform candidates, TD3, SAC; a λ sweep, candidate diversity, cost per update (§5.2.1)",
        runs_of: None,
        plan: Some(plan_ch521),
        takes: Takes::GRID,
        reproduce: run_ch521,
    },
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
             {} (table2.1/2.2 accumulate with --columns and --report-only)",
            grid_names()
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

/// The target called `name`, or an error that lists them.
pub fn find(name: &str) -> Result<&'static Target, ExperimentError> {
    if let Some(target) = TARGETS.iter().find(|t| t.name == name) {
        return Ok(target);
    }
    let names: Vec<&str> = TARGETS.iter().map(|t| t.name).collect();
    let closest = probrl_run::names::closest(name, names.iter().copied(), 0.5)
        .map_or(String::new(), |c| format!(" (did you mean `{c}`?)"));
    Err(ExperimentError::Config(format!(
        "unknown result `{name}`{closest}; known: {}",
        names.join(", ")
    )))
}

/// The target whose runs `target` shows (itself unless it is a figure of another's
/// runs); unknown names stay as they are.
fn canonical(target: &str) -> &str {
    match TARGETS.iter().find(|t| t.name == target) {
        Some(Target {
            runs_of: Some(of), ..
        }) => of,
        _ => target,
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
/// (the MNIST tables, fig3.1, fig3.5, fig4.2, pg-gradient).
pub fn plan(target: &str, options: &ReproduceOptions) -> Result<Option<Vec<Job>>, ExperimentError> {
    let found = find(target)?;
    check_options(found, options)?;
    Ok(found.plan.map(|plan| plan(options)))
}

/// Rejects options that `target` does not take ([`Takes`]), and campaigns of a target
/// that is one process.
fn check_options(target: &Target, options: &ReproduceOptions) -> Result<(), ExperimentError> {
    let bad = |m: String| Err(ExperimentError::Config(m));
    let name = target.name;
    let takers = |takes: fn(&Takes) -> bool| {
        listing(TARGETS.iter().filter(|t| takes(&t.takes)).map(|t| t.name))
    };
    let campaign = matches!(options.schedule, Schedule::Campaign { .. });
    if options.envs.is_some() && !target.takes.envs && !(campaign && target.plan.is_some()) {
        return bad(format!(
            "choosing environments is for {} and for the campaigns of grid targets \
             (--campaign --envs: run only those environments' jobs now), not {name}",
            takers(|t| t.envs)
        ));
    }
    if options.columns.is_some() && !target.takes.columns {
        return bad(format!(
            "choosing columns is for {}, not {name}",
            takers(|t| t.columns)
        ));
    }
    if options.report_only && !target.takes.report_only {
        return bad(format!(
            "--report-only is for {}, not {name}",
            takers(|t| t.report_only)
        ));
    }
    if target.plan.is_none() && options.schedule != Schedule::All {
        return bad(format!(
            "campaigns are for the grid targets ({}), not {name}; table2.1/2.2 accumulate \
             with --columns and --report-only",
            grid_names()
        ));
    }
    if options.budget == Budget::Medium && !target.takes.medium {
        return bad(format!(
            "the medium budget is for {}; {name} has quick and paper",
            takers(|t| t.medium)
        ));
    }
    Ok(())
}

/// The grid targets that have their own runs, listed.
fn grid_names() -> String {
    listing(
        TARGETS
            .iter()
            .filter(|t| t.plan.is_some() && t.runs_of.is_none())
            .map(|t| t.name),
    )
}

/// `a, b and c`.
fn listing<'a>(names: impl Iterator<Item = &'a str>) -> String {
    let names: Vec<&str> = names.collect();
    match names.split_last() {
        Some((last, rest)) if !rest.is_empty() => format!("{} and {last}", rest.join(", ")),
        _ => names.join(""),
    }
}

/// Runs `target` (a grid's finished runs are kept: see [`crate::grid`]) and writes its
/// report.
pub fn reproduce(target: &str, options: &ReproduceOptions) -> Result<Outcome, ExperimentError> {
    let found = find(target)?;
    check_options(found, options)?;
    let out = out_dir(target, options);
    if options.fresh {
        crate::remove_run_dir(&out.join("runs"))?;
    }
    if found.plan.is_some() && options.report_only {
        let options = ReproduceOptions {
            schedule: Schedule::ReportOnly,
            ..options.clone()
        };
        return (found.reproduce)(&options, &out);
    }
    (found.reproduce)(options, &out)
}

/// The headline of a target whose report is its result.
fn report_headline(report: PathBuf) -> Outcome {
    let headline = serde_json::json!({ "report": report.display().to_string() });
    Outcome { report, headline }
}

fn plan_fig23(o: &ReproduceOptions) -> Vec<Job> {
    crate::fig23::jobs(o.budget, o.seeds, o.envs.as_deref())
}

fn run_fig23(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    let (budget, seeds, envs) = (o.budget, o.seeds, o.envs.as_deref());
    let report = crate::fig23::reproduce(budget, seeds, envs, out, o.quiet, o.schedule.clone())?;
    Ok(report_headline(report))
}

/// `table21::reproduce` or `table22::reproduce`.
type MnistTable = fn(
    Budget,
    Option<u64>,
    Option<usize>,
    Option<&Path>,
    &Path,
    bool,
    crate::table21::Selection,
) -> Result<PathBuf, ExperimentError>;

/// Table 2.1 or 2.2 with the options' columns, epochs and data.
fn run_mnist_table(
    run: MnistTable,
    o: &ReproduceOptions,
    out: &Path,
) -> Result<Outcome, ExperimentError> {
    let selection = crate::table21::Selection {
        columns: o.columns.as_deref(),
        report_only: o.report_only,
    };
    let data = o.data_dir.as_deref();
    let report = run(o.budget, o.seeds, o.epochs, data, out, o.quiet, selection)?;
    Ok(report_headline(report))
}

fn run_table21(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    run_mnist_table(crate::table21::reproduce, o, out)
}

fn run_table22(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    run_mnist_table(crate::table22::reproduce, o, out)
}

fn run_fig31(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    let config = crate::fig31::Fig31Config {
        trials: o.trials,
        ..Default::default()
    };
    let (results, report) = crate::fig31::reproduce(&config, out, o.quiet)?;
    Ok(Outcome {
        report,
        headline: crate::fig31::headline(&results),
    })
}

fn plan_fig32(o: &ReproduceOptions) -> Vec<Job> {
    crate::ch3::jobs(crate::ch3::Figure::Fig32, o.budget, o.seeds)
}

fn plan_fig33(o: &ReproduceOptions) -> Vec<Job> {
    crate::ch3::jobs(crate::ch3::Figure::Fig33, o.budget, o.seeds)
}

fn plan_fig34(o: &ReproduceOptions) -> Vec<Job> {
    crate::ch3::jobs(crate::ch3::Figure::Fig34, o.budget, o.seeds)
}

fn plan_ablation(o: &ReproduceOptions) -> Vec<Job> {
    crate::ch3::jobs(crate::ch3::Figure::CarsmAblation, o.budget, o.seeds)
}

/// A Ch. 3 figure's grid and report.
fn run_ch3(
    figure: crate::ch3::Figure,
    o: &ReproduceOptions,
    out: &Path,
) -> Result<Outcome, ExperimentError> {
    let (report, curves) =
        crate::ch3::reproduce(figure, o.budget, o.seeds, out, o.quiet, o.schedule.clone())?;
    Ok(Outcome {
        report,
        headline: crate::ch3::headline(figure, &curves),
    })
}

fn run_fig32(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    run_ch3(crate::ch3::Figure::Fig32, o, out)
}

fn run_fig33(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    run_ch3(crate::ch3::Figure::Fig33, o, out)
}

fn run_fig34(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    run_ch3(crate::ch3::Figure::Fig34, o, out)
}

fn run_ablation(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    run_ch3(crate::ch3::Figure::CarsmAblation, o, out)
}

fn run_pg_gradient(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    let config = crate::pg_gradient::StudyConfig::default();
    let (report, found) =
        crate::pg_gradient::reproduce(o.budget, &config, out, o.quiet, o.report_only)?;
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
    Ok(Outcome {
        report,
        headline: serde_json::json!({ "target": "pg-gradient", "results": results }),
    })
}

fn run_fig35(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    let (report, evolutions) = crate::fig35::reproduce(o.budget, "Reacher-v5", out, o.quiet)?;
    let peaks: Vec<_> = evolutions
        .iter()
        .map(|e| serde_json::json!({ "policy": e.label, "steps": e.steps, "peak": e.peak }))
        .collect();
    Ok(Outcome {
        report,
        headline: serde_json::json!({ "target": "fig3.5", "results": peaks }),
    })
}

fn run_fig42(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    let (report, headline) = crate::fig42::reproduce(o.budget, out, o.quiet, o.report_only)?;
    Ok(Outcome { report, headline })
}

fn plan_table41(o: &ReproduceOptions) -> Vec<Job> {
    crate::table4::jobs(crate::table4::Target::Table41, o.budget, o.seeds)
}

fn plan_table42(o: &ReproduceOptions) -> Vec<Job> {
    crate::table4::jobs(crate::table4::Target::Table42, o.budget, o.seeds)
}

/// Table 4.1 or 4.2's grid and report.
fn run_table4(
    which: crate::table4::Target,
    o: &ReproduceOptions,
    out: &Path,
) -> Result<Outcome, ExperimentError> {
    let (report, rows) =
        crate::table4::reproduce(which, o.budget, o.seeds, out, o.quiet, o.schedule.clone())?;
    let headline = serde_json::json!({ "report": report.display().to_string(), "results": rows });
    Ok(Outcome { report, headline })
}

fn plan_samples(o: &ReproduceOptions) -> Vec<Job> {
    crate::table4::jobs(crate::table4::Target::Samples, o.budget, o.seeds)
}

fn run_samples(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    run_table4(crate::table4::Target::Samples, o, out)
}

fn run_table41(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    run_table4(crate::table4::Target::Table41, o, out)
}

fn run_table42(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    run_table4(crate::table4::Target::Table42, o, out)
}

fn plan_ch521(o: &ReproduceOptions) -> Vec<Job> {
    crate::ch521::jobs(o.budget, o.seeds)
}

fn run_ch521(o: &ReproduceOptions, out: &Path) -> Result<Outcome, ExperimentError> {
    let (report, rows, diversity) =
        crate::ch521::reproduce(o.budget, o.seeds, out, o.quiet, o.schedule.clone())?;
    let headline = serde_json::json!({
        "report": report.display().to_string(),
        "results": rows,
        "diversity": diversity,
    });
    Ok(Outcome { report, headline })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_consistent() {
        for (i, target) in TARGETS.iter().enumerate() {
            assert!(
                TARGETS[..i].iter().all(|t| t.name != target.name),
                "{} twice",
                target.name
            );
            if let Some(of) = target.runs_of {
                let shown = find(of).unwrap();
                assert!(shown.runs_of.is_none(), "{} shows a figure", target.name);
                assert_eq!(
                    shown.plan.is_some(),
                    target.plan.is_some(),
                    "{}",
                    target.name
                );
                assert_eq!(shown.takes, target.takes, "{}", target.name);
            }
            let options = ReproduceOptions::new(Budget::Quick);
            match plan(target.name, &options).unwrap() {
                Some(jobs) => assert!(!jobs.is_empty(), "{} plans no jobs", target.name),
                None => assert!(target.plan.is_none()),
            }
        }
        assert_eq!(canonical("figB.2"), "fig3.2");
        assert_eq!(canonical("fig4.3"), "table4.2");
        assert_eq!(canonical("fig3.3"), "fig3.3");
    }

    #[test]
    fn every_planned_job_has_a_config_its_algorithm_accepts() {
        let mut jobs = 0;
        for budget in [Budget::Quick, Budget::Medium, Budget::Paper] {
            for target in TARGETS.iter().filter(|t| t.runs_of.is_none()) {
                if budget == Budget::Medium && !target.takes.medium {
                    continue;
                }
                if let Some(planned) = plan(target.name, &ReproduceOptions::new(budget)).unwrap() {
                    crate::grid::check_jobs(&planned)
                        .unwrap_or_else(|e| panic!("{} {budget:?}: {e}", target.name));
                    jobs += planned.len();
                }
            }
        }
        assert!(jobs > 500, "{jobs} jobs checked");
    }

    #[test]
    fn options_a_target_does_not_take_are_refused_by_name() {
        let mut options = ReproduceOptions::new(Budget::Quick);
        options.report_only = true;
        let err = plan("fig3.5", &options).unwrap_err().to_string();
        assert!(
            err.contains("--report-only is for fig2.3, table2.1, table2.2, fig3.2, figB.2, fig3.3"),
            "{err}"
        );
        assert!(
            err.contains("pg-gradient") && err.ends_with("not fig3.5"),
            "{err}"
        );
        let mut options = ReproduceOptions::new(Budget::Quick);
        options.schedule = Schedule::Campaign {
            time_budget: None,
            envs: None,
        };
        let err = plan("fig3.5", &options).unwrap_err().to_string();
        assert!(
            err.contains("fig2.3, fig3.2, fig3.3, fig3.4, carsm-ablation, table4.1, table4.2, idac-samples and ch5.2.1"),
            "{err}"
        );
        assert!(
            find("fig3.6")
                .unwrap_err()
                .to_string()
                .contains("did you mean")
        );
    }
}
