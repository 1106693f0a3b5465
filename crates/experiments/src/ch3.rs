//! Chapter 3's learning-curve comparisons as commands (§3.4.2–3.4.5, App. B.2):
//!
//! * **Fig 3.2 top / B.2** — CARSM, ARSM-MC (rollout caps 16 / 64 / 1,024), A2C and
//!   RELAX on CartPole-v1, Acrobot-v1 and LunarLander-v3, per episode (Fig 3.2) and
//!   per environment step, rollouts included (Fig B.2), from the same runs;
//! * **Fig 3.2 bottom** — CARSM against discrete A2C on CartPoleContinuous-v0 with
//!   C ∈ {101, 501, 1001} actions;
//! * **Fig 3.3** — A2C (Gaussian), A2C (discrete), CARSM on HalfCheetah, Hopper,
//!   Reacher, Swimmer, Walker2d and LunarLanderContinuous with C = 11;
//! * **Fig 3.4** — TRPO (Gaussian), TRPO (discrete), CARSM-TRPO on the same tasks;
//! * **`carsm-ablation`** — the settings where the authors' code differs from the
//!   text, one at a time on top of CARSM's defaults and then together, on Fig 3.2's
//!   tasks (continuous CartPole at C = 101) and two of Fig 3.3's, with the critic's
//!   diagnostics over training (Q against the returns, target against online).
//!
//! Every run is an ordinary `probrl train` run directory. Curves are what the
//! dissertation plots: the mean return of the last 100 training episodes, mean ± one
//! standard deviation over seeds (interpolated onto a common axis, since seeds finish
//! episodes at different steps).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::fig23::{Budget, RunMetrics};
use crate::grid::{Job, Schedule, run_grid};
use crate::plot::{self, Panel, Series};
use crate::{ExperimentError, mean_std, write_atomic};

/// Which of Chapter 3's figures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Figure {
    /// Fig 3.2 (top and bottom) and Fig B.2.
    Fig32,
    /// Fig 3.3.
    Fig33,
    /// Fig 3.4.
    Fig34,
    /// The ablation of the authors' settings.
    CarsmAblation,
}

impl Figure {
    /// The target's name (`probrl reproduce NAME`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Fig32 => "fig3.2",
            Self::Fig33 => "fig3.3",
            Self::Fig34 => "fig3.4",
            Self::CarsmAblation => "carsm-ablation",
        }
    }
}

/// One curve of a panel: a label, an algorithm and its overrides.
#[derive(Clone, Debug)]
struct Arm {
    label: String,
    algo: &'static str,
    overrides: Vec<String>,
}

fn arm(label: &str, algo: &'static str, overrides: Vec<String>) -> Arm {
    Arm {
        label: label.into(),
        algo,
        overrides,
    }
}

/// RELAX on Fig 3.3's tasks: per-episode updates, 2×64 tanh networks, App. B.2.2's
/// learning-rate grid {3, 30}·10⁻⁵ (3·10⁻⁴), normalised advantages, α = 0.01, C = 11.
const RELAX_CH3: &[&str] = &[
    "hidden=[64, 64]",
    "activation=\"tanh\"",
    "learning_rate=3e-4",
    "critic_learning_rate=3e-4",
    "entropy_coef=0.01",
    "categories=11",
    "episodes=0",
];

/// `base` then `extra` as owned overrides.
pub(crate) fn with(base: &[&str], extra: &[&str]) -> Vec<String> {
    overrides(&[base, extra])
}

/// The `key=value` overrides of `parts`, in order.
pub(crate) fn overrides(parts: &[&[&str]]) -> Vec<String> {
    parts
        .iter()
        .flat_map(|p| p.iter().map(|s| s.to_string()))
        .collect()
}

/// One panel: an environment, its arms and budget.
#[derive(Clone, Debug)]
struct PanelPlan {
    title: String,
    env: &'static str,
    arms: Vec<Arm>,
    steps: u64,
    episodes: Option<u64>,
}

/// Settings every Ch. 3 run shares: a metrics row (and one deterministic evaluation)
/// per 2,048 steps, no episode limit of the config's own.
pub(crate) const COMMON: &[&str] = &[
    "eval_every=2048",
    "eval_episodes=1",
    "checkpoint_every=1000000000",
];

/// App. B.2.2's A2C: T = 2,048-step rollouts, v_iter = 10 gradient steps, learning
/// rate 3·10⁻⁴ (the grid {3, 30}·10⁻⁵), normalised GAE, 2×64 tanh networks, α = 0.01.
pub(crate) const A2C_CH3: &[&str] = &[
    "n_steps=2048",
    "update_iterations=10",
    "learning_rate=3e-4",
    "critic_learning_rate=3e-4",
    "hidden=[64, 64]",
    "activation=\"tanh\"",
    "entropy_coef=0.01",
    "episodes=0",
    "total_steps=0",
];

/// CARSM's own settings are its config's defaults (Table B.1's, with the authors'
/// target update that `carsm-ablation` chose); its runs only lift the episode and step
/// limits.
pub(crate) const CARSM_CH3: &[&str] = &["episodes=0", "total_steps=0"];

/// The text's target update (ω′ ← τω + (1 − τ)ω′), CARSM's default before the
/// ablation: the reports keep it beside the chosen one.
const TEXT_TARGET: &[&str] = &["target_update=\"dissertation\""];

/// The MuJoCo and Box2D tasks of Fig 3.3 and 3.4.
const CONTROL_TASKS: &[&str] = &[
    "HalfCheetah-v5",
    "Hopper-v5",
    "Reacher-v5",
    "Swimmer-v5",
    "Walker2d-v5",
    "LunarLanderContinuous-v3",
];

/// The text's settings (§3.3, App. B.2.2) for the keys where the authors' code differs:
/// the ablation's base, written out so that its runs do not follow the config defaults
/// (which the ablation chose: `target_update = "authors"`).
pub const TEXT_SETTINGS: &[&str] = &[
    "target_update=\"dissertation\"",
    "linear_lr_decay=false",
    "reset_optimizers=false",
    "entropy_schedule=\"exponential\"",
    "true_action_value=\"return\"",
];

/// The settings of the authors' CARSM code (yuguangyue/CARSM, `carsm.py` and
/// `carsm_util.py`) that differ from the text, as overrides: each alone on top of
/// [`TEXT_SETTINGS`] ("defaults": the text's), then together, then together but with
/// the text's target update.
pub const ABLATION: &[(&str, &[&str])] = &[
    ("defaults", &[]),
    ("target_update=authors", &["target_update=\"authors\""]),
    ("linear_lr_decay", &["linear_lr_decay=true"]),
    ("reset_optimizers", &["reset_optimizers=true"]),
    (
        "entropy_schedule=authors",
        &["entropy_schedule=\"authors\""],
    ),
    (
        "true_action_value=critic",
        &["true_action_value=\"critic\""],
    ),
    (
        "authors' set",
        &[
            "target_update=\"authors\"",
            "linear_lr_decay=true",
            "reset_optimizers=true",
            "entropy_schedule=\"authors\"",
        ],
    ),
    (
        "authors' set, text's target update",
        &[
            "linear_lr_decay=true",
            "reset_optimizers=true",
            "entropy_schedule=\"authors\"",
        ],
    ),
];

/// The ablation's tasks: (environment, extra overrides, quick steps, paper steps).
const ABLATION_TASKS: &[(&str, &[&str], u64, u64)] = &[
    ("CartPole-v1", &[], 300_000, 2_000_000),
    ("Acrobot-v1", &[], 300_000, 2_000_000),
    ("LunarLander-v3", &[], 300_000, 2_000_000),
    (
        "CartPoleContinuous-v0",
        &["categories=101"],
        200_000,
        1_000_000,
    ),
    ("Hopper-v5", &[], 200_000, 1_000_000),
    ("LunarLanderContinuous-v3", &[], 200_000, 1_000_000),
];

fn plan(figure: Figure, budget: Budget) -> (Vec<PanelPlan>, String) {
    let quick = budget == Budget::Quick;
    match figure {
        Figure::CarsmAblation => {
            let panels = ABLATION_TASKS
                .iter()
                .map(|&(env, extra, quick_steps, paper_steps)| {
                    let steps = if quick { quick_steps } else { paper_steps };
                    // The schedules decay over total_steps: the config says it.
                    let budget = [format!("total_steps={steps}"), "episodes=0".to_string()];
                    let arms = ABLATION
                        .iter()
                        .map(|&(label, settings)| {
                            let key = |kv: &str| kv.split('=').next().unwrap_or("").to_string();
                            let set: Vec<String> = settings.iter().map(|kv| key(kv)).collect();
                            let base: Vec<&str> = TEXT_SETTINGS
                                .iter()
                                .copied()
                                .filter(|kv| !set.contains(&key(kv)))
                                .collect();
                            let mut o = overrides(&[extra, &base, settings]);
                            o.extend(budget.iter().cloned());
                            arm(label, "carsm", o)
                        })
                        .collect();
                    let title = if extra.is_empty() {
                        env.to_string()
                    } else {
                        format!("{env}, C = 101")
                    };
                    PanelPlan {
                        title,
                        env,
                        arms,
                        steps,
                        episodes: None,
                    }
                })
                .collect();
            let text = if quick {
                "quick: 300,000 environment steps on CartPole-v1, Acrobot-v1 and LunarLander-v3, \
                 200,000 on CartPoleContinuous-v0 (C = 101), Hopper-v5 and \
                 LunarLanderContinuous-v3 (C = 11)"
            } else {
                "paper: 2·10⁶ environment steps on CartPole-v1, Acrobot-v1 and LunarLander-v3, \
                 10⁶ on the others"
            };
            (panels, text.into())
        }
        Figure::Fig32 => {
            let mut panels = Vec::new();
            for (env, rollouts) in [
                ("CartPole-v1", 16),
                ("Acrobot-v1", 64),
                ("LunarLander-v3", 1024),
            ] {
                let cap = format!("max_rollouts={rollouts}");
                panels.push(PanelPlan {
                    title: format!("{env} (Fig 3.2 top)"),
                    env,
                    arms: vec![
                        arm("CARSM", "carsm", with(CARSM_CH3, &[])),
                        arm(
                            "CARSM (text's target update)",
                            "carsm",
                            with(CARSM_CH3, TEXT_TARGET),
                        ),
                        arm("ARSM-MC", "arsm-mc", with(&[&cap], &["episodes=0"])),
                        arm("A2C", "a2c", with(A2C_CH3, &[])),
                        arm("RELAX", "relax", with(&["episodes=0"], &[])),
                    ],
                    steps: if quick { 300_000 } else { 2_000_000 },
                    episodes: None,
                });
            }
            for c in [101, 501, 1001] {
                let categories = format!("categories={c}");
                panels.push(PanelPlan {
                    title: format!("CartPoleContinuous-v0, C = {c} (Fig 3.2 bottom)"),
                    env: "CartPoleContinuous-v0",
                    arms: vec![
                        arm("CARSM", "carsm", with(&[&categories], CARSM_CH3)),
                        arm(
                            "CARSM (text's target update)",
                            "carsm",
                            overrides(&[&[&categories], CARSM_CH3, TEXT_TARGET]),
                        ),
                        arm(
                            "A2C",
                            "a2c",
                            with(A2C_CH3, &[&categories, "policy=\"discrete\""]),
                        ),
                    ],
                    steps: if quick { 200_000 } else { 1_000_000 },
                    episodes: None,
                });
            }
            let budget_text = if quick {
                "quick: 300,000 environment steps per run on CartPole-v1, Acrobot-v1 and \
                 LunarLander-v3 (ARSM-MC's rollouts included; Fig 3.2 top plots these runs per \
                 episode, Fig B.2 per step), 200,000 on CartPoleContinuous-v0"
            } else {
                "paper: 2·10⁶ environment steps per run on CartPole-v1, Acrobot-v1 and \
                 LunarLander-v3 (rollouts included), 10⁶ on CartPoleContinuous-v0"
            };
            (panels, budget_text.into())
        }
        Figure::Fig33 | Figure::Fig34 => {
            let arms = if figure == Figure::Fig33 {
                vec![
                    arm("A2C (Gaussian)", "a2c", with(A2C_CH3, &[])),
                    arm(
                        "A2C (discrete)",
                        "a2c",
                        with(A2C_CH3, &["policy=\"discrete\"", "categories=11"]),
                    ),
                    arm("RELAX", "relax", with(RELAX_CH3, &[])),
                    arm("CARSM", "carsm", with(CARSM_CH3, &[])),
                    arm(
                        "CARSM (text's target update)",
                        "carsm",
                        with(CARSM_CH3, TEXT_TARGET),
                    ),
                    // Alg. 6 scores the true action by the return y_t and the pseudo
                    // actions by the critic; this arm scores all of them by the critic.
                    arm(
                        "CARSM (F = Q)",
                        "carsm",
                        with(CARSM_CH3, &["true_action_value=\"critic\""]),
                    ),
                ]
            } else {
                vec![
                    arm(
                        "TRPO (Gaussian)",
                        "trpo",
                        with(&["policy=\"gaussian\""], &[]),
                    ),
                    arm(
                        "TRPO (discrete)",
                        "trpo",
                        with(&["policy=\"discrete\""], &[]),
                    ),
                    arm("CARSM-TRPO", "carsm-trpo", Vec::new()),
                    arm(
                        "CARSM-TRPO (text's target update)",
                        "carsm-trpo",
                        with(TEXT_TARGET, &[]),
                    ),
                ]
            };
            let steps = if quick { 200_000 } else { 1_000_000 };
            let panels = CONTROL_TASKS
                .iter()
                .map(|&env| PanelPlan {
                    title: env.into(),
                    env,
                    arms: arms.clone(),
                    steps,
                    episodes: None,
                })
                .collect();
            let text = if quick {
                "quick: 2·10⁵ steps per run"
            } else {
                "paper: 10⁶ steps per run"
            };
            (panels, text.into())
        }
    }
}

/// One curve's outcome.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Curve {
    /// The panel.
    pub panel: String,
    /// Environment.
    pub env: String,
    /// The arm.
    pub label: String,
    /// Seeds.
    pub seeds: usize,
    /// Mean over seeds of the final mean return of the last 100 training episodes.
    pub final_return: f64,
    /// Its standard deviation over seeds.
    pub final_std: f64,
    /// Mean over seeds of the best such moving average during training.
    pub best_return: f64,
    /// Mean training episodes and environment steps per run.
    pub episodes: f64,
    /// Mean environment steps per run (rollouts included).
    pub env_steps: f64,
    /// Wall seconds of the slowest seed.
    pub wall_secs: f64,
    /// The means over the second half of training of [`DIAGNOSTICS`] (NaN where the
    /// runs do not log one), averaged over seeds.
    pub diagnostics: Vec<f64>,
    /// Per seed, (wall seconds, mean return of the last 100 episodes) after each update.
    #[serde(skip)]
    pub by_wall: Vec<Vec<(f64, f64)>>,
}

impl Curve {
    /// The mean over seeds of the final wall time.
    fn wall(&self) -> f64 {
        let ends: Vec<f64> = self
            .by_wall
            .iter()
            .filter_map(|c| c.last().map(|p| p.0))
            .collect();
        mean_std(&ends).0
    }

    /// The mean over seeds of the return reached within `secs` of wall time (each
    /// seed's last value at or before it; NaN for a seed with none).
    fn return_at_wall(&self, secs: f64) -> f64 {
        let values: Vec<f64> = self
            .by_wall
            .iter()
            .map(|c| {
                c.iter()
                    .take_while(|p| p.0 <= secs)
                    .last()
                    .map_or(f64::NAN, |p| p.1)
            })
            .collect();
        mean_std(&values).0
    }
}

/// A run's (wall seconds, return of the last 100 episodes) per metrics row, its
/// `timing.csv` joined on the update count; empty where the run has no timing.
fn wall_curve(dir: &Path, run: &RunMetrics) -> Result<Vec<(f64, f64)>, ExperimentError> {
    let wall: std::collections::BTreeMap<u64, f64> = probrl_run::run_dir::read_timing(dir)
        .into_iter()
        .filter_map(|row| Some((row.update?, row.wall_secs)).filter(|(_, s)| s.is_finite()))
        .collect();
    let (Some(updates), Some(returns)) = (run.column("updates"), run.column(RETURN_100)) else {
        return Ok(Vec::new());
    };
    // Every metrics row must find its update's time (episodic agents' rows and timing
    // rows count different things): else the run has no wall-time curve.
    if updates
        .iter()
        .any(|&u| u.is_finite() && !wall.contains_key(&(u as u64)))
    {
        return Ok(Vec::new());
    }
    Ok(updates
        .iter()
        .zip(returns)
        .filter_map(|(&update, ret)| {
            let secs = *wall.get(&(update as u64))?;
            ret.is_finite().then_some((secs, ret))
        })
        .collect())
}

/// The report's closing section: per panel the leader at equal environment steps (with
/// whether the runner-up is within the seed spread) and at equal wall time: the return
/// each arm had reached at the median of the arms' run times (an arm whose runs ended
/// earlier counts with its final return, and says so).
fn fair_reading(curves: &[Curve]) -> String {
    let mut s = String::from("## Fair reading\n\n");
    let mut panels: Vec<&str> = curves.iter().map(|c| c.panel.as_str()).collect();
    panels.dedup();
    for panel in panels {
        let mut rows: Vec<&Curve> = curves.iter().filter(|c| c.panel == panel).collect();
        rows.sort_by(|a, b| b.final_return.total_cmp(&a.final_return));
        let Some(first) = rows.first() else { continue };
        let steps = match rows.get(1) {
            Some(second) => {
                let apart =
                    first.final_return - second.final_return > first.final_std + second.final_std;
                format!(
                    "{} leads ({:.1} ± {:.1}) {} {} ({:.1} ± {:.1})",
                    first.label,
                    first.final_return,
                    first.final_std,
                    // One seed has no spread: a standard deviation of 0 would read as a
                    // certain lead.
                    if first.seeds < 2 || second.seeds < 2 {
                        "ahead (one seed: no spread yet) of"
                    } else if apart {
                        "beyond the seed spread of"
                    } else {
                        "within the seed spread of"
                    },
                    second.label,
                    second.final_return,
                    second.final_std
                )
            }
            None => format!("{} alone ({:.1})", first.label, first.final_return),
        };
        let timed: Vec<&&Curve> = rows
            .iter()
            .filter(|c| !c.by_wall.is_empty() && c.by_wall.iter().all(|w| !w.is_empty()))
            .collect();
        let mut walls: Vec<f64> = timed.iter().map(|c| c.wall()).collect();
        walls.sort_by(f64::total_cmp);
        let wall = if timed.len() > 1 {
            let median = walls[walls.len() / 2];
            let mut at: Vec<(String, f64, f64)> = timed
                .iter()
                .map(|c| (c.label.clone(), c.return_at_wall(median), c.wall()))
                .collect();
            at.sort_by(|a, b| b.1.total_cmp(&a.1));
            let order: Vec<String> = at
                .iter()
                .map(|(label, v, ended)| {
                    if !v.is_finite() {
                        format!("{label} (no episode yet)")
                    } else if *ended < median {
                        format!("{label} {v:.1} (final; its runs took {ended:.1} s)")
                    } else {
                        format!("{label} {v:.1}")
                    }
                })
                .collect();
            format!(
                "; at equal wall time ({median:.1} s, the median arm's run time): {}",
                order.join(", ")
            )
        } else {
            String::new()
        };
        let _ = writeln!(s, "- {panel}: at equal steps {steps}{wall}.");
    }
    let _ = writeln!(
        s,
        "\nWall times are this host's, each run on one thread of the grid; arms with \
         rollouts (ARSM-MC) count their rollout steps as environment steps. Arms whose \
         metrics rows do not map onto timed updates (the per-episode learners) are left out \
         of the equal-wall-time reading."
    );
    s
}

/// The critic's diagnostics CARSM logs per update, as the ablation reads them.
pub const DIAGNOSTICS: &[(&str, &str)] = &[
    ("critic/q_rmse_returns", "RMSE of Q vs returns"),
    ("critic/q_bias_returns", "bias of Q vs returns"),
    ("critic/target_gap", "target–online gap"),
    ("charts/unique_pseudo_actions", "unique pseudo actions"),
    ("charts/shut_down_share", "shut-down share"),
];

/// The mean of `column`'s finite values over the second half of a run's rows.
fn late_mean(run: &RunMetrics, column: &str) -> f64 {
    let Some(values) = run.column(column) else {
        return f64::NAN;
    };
    let late: Vec<f64> = values[values.len() / 2..]
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    if late.is_empty() {
        f64::NAN
    } else {
        late.iter().sum::<f64>() / late.len() as f64
    }
}

/// The mean ± std over runs of `y` interpolated (linearly, held flat past a run's
/// end) at `points` values of `x` from 0 to the smallest final x.
fn interpolated_band(runs: &[RunMetrics], x: &str, y: &str, points: usize) -> Series {
    let curves: Vec<(Vec<f64>, Vec<f64>)> = runs
        .iter()
        .filter_map(|r| {
            let (xs, ys) = (r.column(x)?, r.column(y)?);
            let pairs: Vec<(f64, f64)> = xs
                .into_iter()
                .zip(ys)
                .filter(|(a, b)| a.is_finite() && b.is_finite())
                .collect();
            (!pairs.is_empty()).then(|| pairs.into_iter().unzip())
        })
        .collect();
    let mut series = Series::default();
    let Some(end) = curves
        .iter()
        .map(|(xs, _)| *xs.last().expect("non-empty"))
        .reduce(f64::min)
    else {
        return series;
    };
    let start = curves
        .iter()
        .map(|(xs, _)| xs[0])
        .fold(f64::NEG_INFINITY, f64::max);
    for i in 0..points {
        let at = start + (end - start) * i as f64 / (points - 1).max(1) as f64;
        let values: Vec<f64> = curves
            .iter()
            .map(|(xs, ys)| {
                let j = xs.partition_point(|&v| v < at);
                if j == 0 {
                    ys[0]
                } else if j >= xs.len() {
                    ys[ys.len() - 1]
                } else {
                    let w = (at - xs[j - 1]) / (xs[j] - xs[j - 1]).max(1e-12);
                    ys[j - 1] + w * (ys[j] - ys[j - 1])
                }
            })
            .collect();
        let (mean, sd) = mean_std(&values);
        series.points.push((at, mean));
        series.band.push((at, mean - sd, mean + sd));
    }
    series
}

const RETURN_100: &str = "charts/train_return_100";

/// Seeds per arm: `seeds`, else 2 for the quick budget (3 for the ablation) and 5
/// for the paper's.
fn seed_count(figure: Figure, budget: Budget, seeds: Option<u64>) -> u64 {
    seeds.unwrap_or(match (figure, budget) {
        (_, Budget::Paper | Budget::Medium) => 5,
        (Figure::CarsmAblation, Budget::Quick) => 3,
        (_, Budget::Quick) => 2,
    })
}

/// `figure`'s jobs at `budget` (every panel × arm × seed).
pub fn jobs(figure: Figure, budget: Budget, seeds: Option<u64>) -> Vec<Job> {
    grid_jobs(figure, budget, seeds).0
}

/// The jobs and the (panel, arm) each belongs to.
fn grid_jobs(
    figure: Figure,
    budget: Budget,
    seeds: Option<u64>,
) -> (Vec<Job>, Vec<(usize, usize)>) {
    let (panels, _) = plan(figure, budget);
    let seeds = seed_count(figure, budget, seeds);
    let mut jobs = Vec::new();
    let mut owners = Vec::new();
    for (p, panel) in panels.iter().enumerate() {
        for (a, arm) in panel.arms.iter().enumerate() {
            for seed in 0..seeds {
                let mut overrides: Vec<String> = COMMON.iter().map(|s| s.to_string()).collect();
                overrides.extend(arm.overrides.iter().cloned());
                jobs.push(Job {
                    // Fig 3.2's CartPoleContinuous panels differ by C: keep them apart.
                    label: format!("{}-p{p}", arm.label),
                    algo: arm.algo.into(),
                    env: panel.env.into(),
                    seed,
                    overrides,
                    total_steps: Some(panel.steps),
                    episodes: panel.episodes,
                });
                owners.push((p, a));
            }
        }
    }
    (jobs, owners)
}

/// Runs `figure`'s grid at `budget` into `out/runs`, then writes the curves and
/// `report.md`; returns the report's path and the curves' outcomes.
pub fn reproduce(
    figure: Figure,
    budget: Budget,
    seeds: Option<u64>,
    out: &Path,
    quiet: bool,
    schedule: Schedule,
) -> Result<(PathBuf, Vec<Curve>), ExperimentError> {
    let (panels, budget_text) = plan(figure, budget);
    let (jobs, owners) = grid_jobs(figure, budget, seeds);
    let seeds = seed_count(figure, budget, seeds);
    // A campaign reports what has finished: arms with fewer seeds say so.
    let summaries = run_grid(&jobs, out, quiet, schedule)?;
    // The runs' own wall times, summed: the same whether the report is written by the
    // session that ran them or by a later one.
    let total: f64 = summaries.iter().flatten().map(|s| s.wall_secs).sum();
    let mut curves = Vec::new();
    let mut by_episode = Vec::new();
    let mut by_step = Vec::new();
    let mut gaps = Vec::new();
    for (p, panel) in panels.iter().enumerate() {
        let (mut episode_series, mut step_series) = (Vec::new(), Vec::new());
        let mut gap_series = Vec::new();
        for (a, arm) in panel.arms.iter().enumerate() {
            let members: Vec<usize> = (0..jobs.len())
                .filter(|&i| owners[i] == (p, a) && summaries[i].is_some())
                .collect();
            if members.is_empty() {
                // An arm with no finished run keeps its slot, so that it has one colour
                // in every panel (`Panel::series`).
                for series in [&mut episode_series, &mut step_series, &mut gap_series] {
                    series.push(Series::default());
                }
                continue;
            }
            let runs: Vec<RunMetrics> = members
                .iter()
                .map(|&i| RunMetrics::load(&jobs[i].dir(out)))
                .collect::<Result<_, _>>()?;
            let by_wall: Vec<Vec<(f64, f64)>> = members
                .iter()
                .zip(&runs)
                .map(|(&i, r)| wall_curve(&jobs[i].dir(out), r))
                .collect::<Result<_, _>>()?;
            let finals: Vec<f64> = runs
                .iter()
                .map(|r| {
                    r.column(RETURN_100)
                        .and_then(|c| c.last().copied())
                        .unwrap_or(f64::NAN)
                })
                .collect();
            let bests: Vec<f64> = runs
                .iter()
                .map(|r| {
                    r.column(RETURN_100)
                        .unwrap_or_default()
                        .into_iter()
                        .filter(|v| v.is_finite())
                        .fold(f64::NEG_INFINITY, f64::max)
                })
                .collect();
            let mean = |v: &[f64]| mean_std(v).0;
            let (m, sd) = mean_std(&finals);
            let member_summaries: Vec<_> = members
                .iter()
                .filter_map(|&i| summaries[i].as_ref())
                .collect();
            curves.push(Curve {
                panel: panel.title.clone(),
                env: panel.env.into(),
                label: arm.label.clone(),
                seeds: runs.len(),
                final_return: m,
                final_std: sd,
                best_return: mean(&bests),
                episodes: mean(
                    &member_summaries
                        .iter()
                        .map(|s| s.episodes as f64)
                        .collect::<Vec<_>>(),
                ),
                env_steps: mean(
                    &member_summaries
                        .iter()
                        .map(|s| s.env_steps as f64)
                        .collect::<Vec<_>>(),
                ),
                wall_secs: member_summaries
                    .iter()
                    .map(|s| s.wall_secs)
                    .fold(0.0, f64::max),
                by_wall,
                diagnostics: DIAGNOSTICS
                    .iter()
                    .map(|(column, _)| {
                        mean(
                            &runs
                                .iter()
                                .map(|r| late_mean(r, column))
                                .collect::<Vec<_>>(),
                        )
                    })
                    .collect(),
            });
            let label = plot::seed_count_label(&arm.label, runs.len());
            episode_series.push(Series {
                label: label.clone(),
                ..interpolated_band(&runs, "episodes", RETURN_100, 100)
            });
            step_series.push(Series {
                label: label.clone(),
                ..interpolated_band(&runs, "env_steps", RETURN_100, 100)
            });
            gap_series.push(Series {
                label,
                ..interpolated_band(&runs, "env_steps", "critic/target_gap", 100)
            });
        }
        let y_label = "mean return, last 100 training episodes".to_string();
        by_episode.push(Panel {
            title: panel.title.clone(),
            y_label: y_label.clone(),
            x_label: "training episodes".into(),
            series: episode_series,
            ..Panel::default()
        });
        by_step.push(Panel {
            title: panel.title.clone(),
            y_label,
            x_label: "environment steps".into(),
            series: step_series,
            ..Panel::default()
        });
        gaps.push(Panel {
            title: panel.title.clone(),
            y_label: "RMS of Q′(s, a) − Q(s, a) on the rollout".into(),
            x_label: "environment steps".into(),
            series: gap_series,
            ..Panel::default()
        });
    }
    let cols = 3;
    let rows = by_step.len().div_ceil(cols);
    let name = figure.name();
    let mut figures: Vec<String> = Vec::new();
    if figure == Figure::Fig32 {
        // Fig 3.2 top per episode; Fig B.2 the same runs per step; Fig 3.2 bottom.
        plot::draw_grid(&out.join("fig3.2-top.png"), 1, 3, &by_episode[..3])?;
        plot::draw_grid(&out.join("figB.2.png"), 1, 3, &by_step[..3])?;
        plot::draw_grid(&out.join("fig3.2-bottom.png"), 1, 3, &by_step[3..])?;
        figures.extend(["fig3.2-top.png", "figB.2.png", "fig3.2-bottom.png"].map(String::from));
    } else if figure == Figure::CarsmAblation {
        plot::draw_grid(&out.join("returns.png"), rows, cols, &by_step)?;
        plot::draw_grid(&out.join("target-gap.png"), rows, cols, &gaps)?;
        figures.extend(["returns.png", "target-gap.png"].map(String::from));
    } else {
        plot::draw_grid(&out.join(format!("{name}.png")), rows, cols, &by_step)?;
        plot::draw_grid(&out.join(format!("{name}.svg")), rows, cols, &by_step)?;
        figures.push(format!("{name}.png"));
    }
    let mut report = if figure == Figure::CarsmAblation {
        ablation_report(budget, &budget_text, seeds, &curves, &figures, total)
    } else {
        report(
            figure,
            budget,
            &budget_text,
            seeds,
            &curves,
            &figures,
            total,
        )
    };
    crate::comparison::mark_campaign(&mut report, &jobs, out);
    let path = out.join("report.md");
    write_atomic(&path, report.as_bytes())?;
    Ok((path, curves))
}

/// What the dissertation says each figure shows.
fn claims(figure: Figure) -> &'static str {
    match figure {
        Figure::Fig32 => {
            "Dissertation (§3.4.2–3.4.3): per episode, ARSM-MC does better than CARSM on \
             CartPole and LunarLander and CARSM does best on Acrobot, both ahead of A2C and \
             RELAX (Fig 3.2 top); per step, rollouts counted, CARSM beats ARSM-MC by a large \
             margin on Acrobot and LunarLander (Fig B.2); on continuous CartPole CARSM \
             outperforms A2C by a large margin for C = 101, 501 and 1,001, with larger \
             variation as C grows (Fig 3.2 bottom)."
        }
        Figure::Fig33 => {
            "Dissertation (§3.4.4): CARSM outperforms A2C (Gaussian and discrete) and RELAX \
             by a large margin on every task except HalfCheetah; discrete and Gaussian \
             policies behave differently on Reacher. \"CARSM (F = Q)\" is CARSM with \
             `true_action_value = \"critic\"`: Alg. 6 fills the swaps that keep the true \
             action with the return y_t and the others with the critic's Q, so a biased \
             critic adds its bias to every pseudo action's difference; scoring all of them by \
             Q cancels it."
        }
        Figure::CarsmAblation => {
            "Dissertation (§3.3, App. B.2.2): ω′ ← τω + (1 − τ)ω′ with τ = 0.01, λ \
             decreased exponentially, fixed learning rates. The authors' code assigns \
             ω′ ← (1 − τ)ω + τω′ (targets 99% online), decays both learning rates \
             linearly to 0, re-creates both Adam optimisers every update and multiplies λ \
             by (1 − 0.5·t/N) every update."
        }
        Figure::Fig34 => {
            "Dissertation (§3.4.5): Gaussian TRPO fails to find a good solution on \
             HalfCheetah and Reacher and is similar to discrete TRPO elsewhere; CARSM-TRPO \
             improves on discrete TRPO on three tasks and matches it on the others."
        }
    }
}

fn report(
    figure: Figure,
    budget: Budget,
    budget_text: &str,
    seeds: u64,
    curves: &[Curve],
    figures: &[String],
    total: f64,
) -> String {
    let mut s = String::new();
    let title = match figure {
        Figure::Fig32 => "Fig 3.2 / B.2: CARSM against ARSM-MC, A2C and RELAX; large action spaces",
        Figure::Fig33 => "Fig 3.3: CARSM against A2C and RELAX on discretised continuous control",
        Figure::Fig34 => "Fig 3.4: CARSM-TRPO against TRPO",
        Figure::CarsmAblation => "CARSM: the authors' settings, one at a time",
    };
    let budget_name = budget.name();
    let _ = writeln!(s, "# {title}\n");
    let _ = writeln!(
        s,
        "Produced by `probrl reproduce {} --budget {budget_name}`; {} runs, {total:.0} s of run \
         time in all. Budget — {budget_text}; {seeds} seeds. Statistic: the mean return of the last 100 \
         training episodes at the end of the run, mean ± std over seeds; curves show it over \
         training (mean ± 1 std over seeds).\n",
        figure.name(),
        curves.iter().map(|c| c.seeds).sum::<usize>(),
    );
    let finished: usize = curves.iter().map(|c| c.seeds).sum();
    let arms: usize = plan(figure, budget).0.iter().map(|p| p.arms.len()).sum();
    if finished < arms * seeds as usize {
        let _ = writeln!(
            s,
            "**A campaign in progress: {finished} of {} runs have finished**; a cell with \
             fewer seeds than planned says \"k of n\", and arms with none are not shown.\n",
            arms * seeds as usize
        );
    }
    let _ = writeln!(
        s,
        "| panel | algorithm | seeds | final mean return (100 episodes) | best moving average | episodes | env steps | wall s (slowest) |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|");
    for c in curves {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} ± {:.1} | {:.1} | {:.0} | {:.0} | {:.0} |",
            c.panel,
            c.label,
            crate::campaign::seeds_cell(c.seeds, seeds),
            c.final_return,
            c.final_std,
            c.best_return,
            c.episodes,
            c.env_steps,
            c.wall_secs
        );
    }
    let _ = writeln!(s, "\nOrdering by final mean return, per panel:\n");
    let mut panels: Vec<&str> = curves.iter().map(|c| c.panel.as_str()).collect();
    panels.dedup();
    for panel in panels {
        let mut rows: Vec<&Curve> = curves.iter().filter(|c| c.panel == panel).collect();
        rows.sort_by(|a, b| b.final_return.total_cmp(&a.final_return));
        let order: Vec<String> = rows
            .iter()
            .map(|c| format!("{} ({:.1})", c.label, c.final_return))
            .collect();
        let _ = writeln!(s, "- {panel}: {}", order.join(" ≻ "));
    }
    let _ = writeln!(s, "\n{}\n", claims(figure));
    for f in figures {
        let _ = writeln!(s, "![{f}]({f})\n");
    }
    s.push_str(&fair_reading(curves));
    s
}

/// The ablation's report: per task every setting's final return beside the
/// defaults' and the critic's diagnostics, then per setting on how many tasks it moved
/// the return beyond the seed spread.
fn ablation_report(
    budget: Budget,
    budget_text: &str,
    seeds: u64,
    curves: &[Curve],
    figures: &[String],
    total: f64,
) -> String {
    let figure = Figure::CarsmAblation;
    let mut s = String::new();
    let finished: usize = curves.iter().map(|c| c.seeds).sum();
    let planned = ABLATION.len() * ABLATION_TASKS.len() * seeds as usize;
    let _ = writeln!(s, "# CARSM: the authors' settings, one at a time\n");
    let _ = writeln!(
        s,
        "Produced by `probrl reproduce carsm-ablation --budget {}`; {finished} runs, {total:.0} s \
         of run time in all. Budget — {budget_text}; {seeds} seeds. Statistic: the mean return of the \
         last 100 training episodes at the end of the run, mean ± std over seeds; Δ is the \
         difference to the defaults' mean. Diagnostics are means over the second half of \
         training, on the T fresh steps of each update before the critic's steps: the RMSE and \
         bias of Q_ω(s_t, a_t) against the rollout's discounted returns y_t, the RMS distance \
         of the target critic Q_ω′ from Q_ω, the unique pseudo actions per state and the share \
         of shut-down dimensions.\n",
        budget.name()
    );
    if finished < planned {
        let _ = writeln!(
            s,
            "**A campaign in progress: {finished} of {planned} runs have finished**; a cell with \
             fewer seeds than planned says \"k of n\".\n"
        );
    }
    let _ = writeln!(s, "{}\n", claims(figure));
    let mut panels: Vec<&str> = curves.iter().map(|c| c.panel.as_str()).collect();
    panels.dedup();
    let header: Vec<&str> = DIAGNOSTICS.iter().map(|(_, name)| *name).collect();
    // Per setting: (better, worse, within the spread) over the tasks.
    let mut tally: Vec<(String, usize, usize, usize)> = Vec::new();
    for panel in &panels {
        let rows: Vec<&Curve> = curves.iter().filter(|c| c.panel == *panel).collect();
        let base = rows.iter().find(|c| c.label == ABLATION[0].0);
        let _ = writeln!(s, "## {panel}\n");
        let _ = writeln!(
            s,
            "| setting | seeds | final return | Δ vs defaults | best moving average | {} |",
            header.join(" | ")
        );
        let _ = writeln!(
            s,
            "|---|---:|---:|---:|---:|{}",
            "---:|".repeat(header.len())
        );
        for c in &rows {
            let delta = base.map_or(f64::NAN, |b| c.final_return - b.final_return);
            let diagnostics: Vec<String> = c
                .diagnostics
                .iter()
                .map(|v| {
                    if v.is_finite() {
                        format!("{v:.3}")
                    } else {
                        "–".into()
                    }
                })
                .collect();
            let _ = writeln!(
                s,
                "| {} | {} | {:.1} ± {:.1} | {:+.1} | {:.1} | {} |",
                c.label,
                crate::campaign::seeds_cell(c.seeds, seeds),
                c.final_return,
                c.final_std,
                delta,
                c.best_return,
                diagnostics.join(" | ")
            );
            if let Some(b) = base.filter(|b| b.label != c.label) {
                let spread = b.final_std + c.final_std;
                let entry = match tally.iter_mut().find(|t| t.0 == c.label) {
                    Some(e) => e,
                    None => {
                        tally.push((c.label.clone(), 0, 0, 0));
                        tally.last_mut().expect("just pushed")
                    }
                };
                if delta > spread {
                    entry.1 += 1;
                } else if delta < -spread {
                    entry.2 += 1;
                } else {
                    entry.3 += 1;
                }
            }
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(
        s,
        "## Which settings matter\n\nPer setting, the tasks where its final return is above \
         or below the defaults' by more than the two seed standard deviations together:\n"
    );
    let _ = writeln!(s, "| setting | better | worse | within the spread |");
    let _ = writeln!(s, "|---|---:|---:|---:|");
    for (label, better, worse, within) in &tally {
        let _ = writeln!(s, "| {label} | {better} | {worse} | {within} |");
    }
    let _ = writeln!(s);
    for f in figures {
        let _ = writeln!(s, "![{f}]({f})\n");
    }
    s.push_str(&fair_reading(curves));
    s
}

/// The headline JSON object of a Ch. 3 target.
pub fn headline(figure: Figure, curves: &[Curve]) -> serde_json::Value {
    serde_json::json!({
        "target": figure.name(),
        "results": curves.iter().map(|c| serde_json::json!({
            "panel": c.panel, "algorithm": c.label, "final_return": c.final_return,
            "final_std": c.final_std, "seeds": c.seeds,
        })).collect::<Vec<_>>(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use probrl_agents::registry::find;

    #[test]
    fn plans_name_registered_algorithms_environments_and_keys() {
        for figure in [
            Figure::Fig32,
            Figure::Fig33,
            Figure::Fig34,
            Figure::CarsmAblation,
        ] {
            for budget in [Budget::Quick, Budget::Paper] {
                let (panels, _) = plan(figure, budget);
                for p in &panels {
                    let known = matches!(
                        probrl_envs::registry::spec(p.env),
                        Ok(_) | Err(probrl_envs::EnvError::Unavailable(_))
                    );
                    assert!(known, "{}", p.env);
                    for a in &p.arms {
                        let entry = find(a.algo).unwrap();
                        // With the built-in file and the preset, the overrides parse and
                        // pass the config's checks.
                        let overrides: Vec<String> = COMMON
                            .iter()
                            .map(|s| s.to_string())
                            .chain(a.overrides.iter().cloned())
                            .collect();
                        entry
                            .check(p.env, &overrides)
                            .unwrap_or_else(|e| panic!("{} on {}: {e}", a.algo, p.env));
                    }
                }
            }
        }
    }

    #[test]
    fn interpolation_averages_runs_on_a_common_axis() {
        let run = |xs: &[f64], ys: &[f64]| RunMetrics {
            columns: vec!["episodes".into(), RETURN_100.into()],
            rows: xs.iter().zip(ys).map(|(&x, &y)| vec![x, y]).collect(),
            ..RunMetrics::default()
        };
        let runs = [
            run(&[0.0, 10.0], &[0.0, 10.0]),
            run(&[0.0, 5.0, 20.0], &[2.0, 2.0, 2.0]),
        ];
        let s = interpolated_band(&runs, "episodes", RETURN_100, 3);
        // Common axis 0..10; at 5: (5 + 2)/2.
        assert_eq!(s.points.len(), 3);
        assert!((s.points[1].0 - 5.0).abs() < 1e-12 && (s.points[1].1 - 3.5).abs() < 1e-12);
    }

    #[test]
    fn the_fair_reading_calls_a_spread_only_where_there_are_seeds() {
        let curve = |label: &str, seeds: usize, final_return: f64, final_std: f64| Curve {
            panel: "Hopper-v5".into(),
            env: "Hopper-v5".into(),
            label: label.into(),
            seeds,
            final_return,
            final_std,
            best_return: final_return,
            episodes: 1.0,
            env_steps: 1.0,
            wall_secs: 1.0,
            diagnostics: Vec::new(),
            by_wall: Vec::new(),
        };
        let one = fair_reading(&[
            curve("CARSM-TRPO", 1, 2052.8, 0.0),
            curve("TRPO", 1, 769.9, 0.0),
        ]);
        assert!(
            one.contains("CARSM-TRPO leads (2052.8 ± 0.0) ahead (one seed: no spread yet) of TRPO"),
            "{one}"
        );
        let apart = fair_reading(&[curve("A", 3, 10.0, 1.0), curve("B", 3, 5.0, 1.0)]);
        assert!(apart.contains("beyond the seed spread of B"), "{apart}");
        let close = fair_reading(&[curve("A", 3, 10.0, 3.0), curve("B", 3, 5.0, 3.0)]);
        assert!(close.contains("within the seed spread of B"), "{close}");
    }
}
