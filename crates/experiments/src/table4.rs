//! Chapter 4's comparisons as commands: Table 4.1 with Fig 4.1 (IDAC against SAC, TD3
//! and PPO) and Table 4.2 with Fig 4.3 (the ablations: the policy family, generator or
//! scalar critics, one or two critics, J actions for SAC). Every run is an ordinary
//! `probrl train` run directory; the report gives each algorithm's average maximal
//! evaluation return ± one standard deviation over seeds, as Table 4.1 does, beside the
//! dissertation's numbers, and the learning curves.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::fig23::{Budget, RunMetrics, plot_labelled};
use crate::grid::{Job, Schedule, finished, run_grid};
use crate::{ExperimentError, mean_std, write_atomic};

/// Which of Chapter 4's results.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// Table 4.1 and Fig 4.1.
    Table41,
    /// Table 4.2 and Fig 4.3.
    Table42,
}

impl Target {
    fn name(self) -> &'static str {
        match self {
            Self::Table41 => "table4.1",
            Self::Table42 => "table4.2",
        }
    }
}

/// Table 4.1 of the dissertation: average maximal return ± std over 4 seeds at 10⁶
/// steps on the -v2 tasks (PPO, TD3, SAC, IDAC), keyed by the task this crate runs
/// in their place.
const TABLE_41: &[(&str, [(f64, f64); 4])] = &[
    (
        "BipedalWalker-v3",
        [
            (241.79, 36.7),
            (182.80, 135.76),
            (312.48, 2.81),
            (328.44, 1.23),
        ],
    ),
    (
        "Walker2d-v5",
        [
            (1679.39, 942.49),
            (3689.48, 434.03),
            (4328.95, 249.27),
            (5107.07, 351.37),
        ],
    ),
    (
        "Hopper-v5",
        [
            (1380.68, 899.70),
            (1799.78, 1242.63),
            (3138.93, 299.62),
            (3497.86, 93.30),
        ],
    ),
    (
        "HalfCheetah-v5",
        [
            (1350.37, 128.79),
            (10209.65, 548.14),
            (10626.34, 73.78),
            (12222.80, 157.15),
        ],
    ),
    (
        "Ant-v5",
        [
            (141.79, 451.10),
            (4905.74, 203.09),
            (3732.23, 602.83),
            (4930.73, 242.78),
        ],
    ),
    (
        "Humanoid-v5",
        [
            (498.88, 20.10),
            (105.76, 53.65),
            (5055.64, 62.96),
            (5233.43, 85.87),
        ],
    ),
];

/// (label, algorithm, extra overrides) of each row.
type Row = (&'static str, &'static str, &'static [&'static str]);

const TABLE_41_ROWS: &[Row] = &[
    ("PPO", "ppo", &[]),
    ("TD3", "td3", &[]),
    ("SAC", "sac", &[]),
    ("IDAC", "idac", &[]),
];

const TABLE_42_ROWS: &[Row] = &[
    ("IDAC", "idac", &[]),
    ("SAC", "sac", &[]),
    ("SAC-J", "idac", &["variant=sac-j"]),
    ("SDPG", "idac", &["variant=sdpg"]),
    ("SDPG-twin", "idac", &["variant=sdpg-twin"]),
    ("IDAC-Gaussian", "idac", &["variant=idac-gaussian"]),
    ("IDAC-Implicit", "idac", &["variant=idac-implicit"]),
    ("IDAC-single", "idac", &["variant=idac-single"]),
];

/// The plan of a target at a budget: environments, steps, seeds, overrides.
struct Plan {
    envs: Vec<&'static str>,
    steps: u64,
    seeds: u64,
    /// Overrides by algorithm name, before each row's own.
    common: fn(&str) -> Vec<String>,
    smooth: usize,
    description: String,
}

/// The quick budget's settings: every network 2×64 (PPO's default), IDAC's sample
/// counts J = K = 16, L = 8, evaluation every 1,000 steps over 5 episodes.
fn quick_overrides(algo: &str) -> Vec<String> {
    let mut o: Vec<String> = ["hidden=[64, 64]", "eval_episodes=5"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    match algo {
        // PPO evaluates at rollout boundaries (4 copies × 1,024 steps).
        "ppo" => o.push("eval_every=4096".into()),
        "idac" => o.extend(
            [
                "eval_every=1000",
                "critic_samples=16",
                "policy_actions=16",
                "entropy_samples=8",
                // SAC's Pendulum values (rl-zoo), so that the two differ only in the update.
                "learning_rate=1e-3",
                "learning_starts=100",
            ]
            .iter()
            .map(|s| s.to_string()),
        ),
        _ => o.push("eval_every=1000".into()),
    }
    o
}

/// The paper budget: §4.3.1's evaluation (every 2,000 steps, 5 episodes) for all.
fn paper_overrides(_algo: &str) -> Vec<String> {
    vec!["eval_every=2000".into(), "eval_episodes=5".into()]
}

fn plan(target: Target, budget: Budget, seeds: Option<u64>) -> Plan {
    match (target, budget) {
        (_, Budget::Quick) => Plan {
            envs: vec!["Pendulum-v1"],
            steps: 20_000,
            seeds: seeds.unwrap_or(match target {
                Target::Table41 => 3,
                Target::Table42 => 2,
            }),
            common: quick_overrides,
            smooth: 1,
            description: "quick: Pendulum-v1, 20,000 steps; every network 2×64; IDAC and its \
                          variants with J = K = 16, L = 8 and SAC's Pendulum learning rate \
                          (10⁻³) and learning_starts (100); SAC, TD3 and PPO with their \
                          rl-zoo Pendulum files; evaluation every 1,000 steps (PPO: every \
                          4,096-step rollout) over 5 episodes"
                .into(),
        },
        (Target::Table41, Budget::Medium | Budget::Paper) => Plan {
            envs: TABLE_41.iter().map(|(e, _)| *e).collect(),
            steps: 1_000_000,
            seeds: seeds.unwrap_or(4),
            common: paper_overrides,
            smooth: 100,
            description: "paper: the six tasks of Table 4.1 (-v5 MuJoCo and BipedalWalker-v3 for \
                          the dissertation's -v2), 10⁶ steps, Table C.1 for IDAC, each baseline's \
                          per-environment file; evaluation every 2,000 steps over 5 episodes"
                .into(),
        },
        (Target::Table42, Budget::Medium | Budget::Paper) => Plan {
            envs: vec!["HalfCheetah-v5", "Walker2d-v5"],
            steps: 1_000_000,
            seeds: seeds.unwrap_or(4),
            common: paper_overrides,
            smooth: 100,
            description: "paper: HalfCheetah-v5 and Walker2d-v5, 10⁶ steps, Table C.1; \
                          evaluation every 2,000 steps over 5 episodes"
                .into(),
        },
    }
}

/// One row of the report.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Outcome {
    /// Environment.
    pub env: String,
    /// Algorithm or variant.
    pub label: String,
    /// Mean over seeds of each seed's best evaluation return.
    pub average_maximal_return: f64,
    /// Their standard deviation (population, as numpy's default).
    pub std: f64,
    /// Mean over seeds of the last evaluation return.
    pub final_return: f64,
    /// Seeds.
    pub seeds: usize,
    /// Wall seconds of the slowest seed.
    pub wall_secs: f64,
}

/// `target`'s jobs at `budget` (every environment × row × seed).
pub fn jobs(target: Target, budget: Budget, seeds: Option<u64>) -> Vec<Job> {
    let plan = plan(target, budget, seeds);
    let rows = match target {
        Target::Table41 => TABLE_41_ROWS,
        Target::Table42 => TABLE_42_ROWS,
    };
    let mut jobs = Vec::new();
    for &env in &plan.envs {
        for &(label, algo, extra) in rows {
            for seed in 0..plan.seeds {
                let mut overrides = (plan.common)(algo);
                overrides.extend(extra.iter().map(|s| s.to_string()));
                jobs.push(Job {
                    label: label.into(),
                    algo: algo.into(),
                    env: env.into(),
                    seed,
                    overrides,
                    total_steps: Some(plan.steps),
                    episodes: None,
                });
            }
        }
    }
    jobs
}

/// Runs `target`'s grid at `budget` into `out/runs`, then writes the curves and
/// `report.md`; returns the report's path and its rows.
pub fn reproduce(
    target: Target,
    budget: Budget,
    seeds: Option<u64>,
    out: &Path,
    quiet: bool,
    schedule: Schedule,
) -> Result<(PathBuf, Vec<Outcome>), ExperimentError> {
    let plan = plan(target, budget, seeds);
    let planned = jobs(target, budget, seeds);
    let rows = match target {
        Target::Table41 => TABLE_41_ROWS,
        Target::Table42 => TABLE_42_ROWS,
    };
    let started = std::time::Instant::now();
    // A campaign reports what has finished: rows with fewer seeds say so.
    let done = finished(&planned, run_grid(&planned, out, quiet, schedule)?);
    let jobs: Vec<Job> = done.iter().map(|(_, j, _)| j.clone()).collect();
    let walls: Vec<f64> = done.iter().map(|(_, _, s)| s.wall_secs).collect();
    let total = started.elapsed().as_secs_f64();
    // Group the runs by (environment, label), in the table's order.
    let mut groups: BTreeMap<(usize, usize), (Vec<PathBuf>, Vec<f64>)> = BTreeMap::new();
    for (j, wall) in jobs.iter().zip(&walls) {
        let e = plan
            .envs
            .iter()
            .position(|x| *x == j.env)
            .expect("planned env");
        let r = rows
            .iter()
            .position(|x| x.0 == j.label)
            .expect("planned row");
        let g = groups.entry((e, r)).or_default();
        g.0.push(j.dir(out));
        g.1.push(*wall);
    }
    let mut outcomes = Vec::new();
    let mut curves = Vec::new();
    for (&(e, r), (dirs, walls)) in &groups {
        let (mut best, mut last) = (Vec::new(), Vec::new());
        for d in dirs {
            let m = RunMetrics::load(d)?;
            let returns = m.column("charts/eval_return").unwrap_or_default();
            best.push(returns.iter().copied().fold(f64::NEG_INFINITY, f64::max));
            last.push(returns.last().copied().unwrap_or(f64::NAN));
        }
        let (average, std) = mean_std(&best);
        outcomes.push(Outcome {
            env: plan.envs[e].into(),
            label: rows[r].0.into(),
            average_maximal_return: average,
            std,
            final_return: mean_std(&last).0,
            seeds: dirs.len(),
            wall_secs: walls.iter().copied().fold(0.0, f64::max),
        });
        curves.push((
            plan.envs[e].to_string(),
            rows[r].0.to_string(),
            dirs.clone(),
        ));
    }
    let figure = match target {
        Target::Table41 => "fig4.1",
        Target::Table42 => "fig4.3",
    };
    plot_labelled(&curves, out, figure, plan.smooth)?;
    let mut report = report(target, &plan, &outcomes, figure, total);
    if jobs.len() < planned.len() {
        report.insert_str(
            report.find("\n\n").map_or(0, |i| i + 2),
            &format!(
                "**A campaign in progress: {} of {} runs have finished**; a row with fewer \
                 seeds than planned says \"k of n\", and rows with none are not shown.\n\n",
                jobs.len(),
                planned.len()
            ),
        );
    }
    let path = out.join("report.md");
    write_atomic(&path, report.as_bytes())?;
    Ok((path, outcomes))
}

fn report(target: Target, plan: &Plan, outcomes: &[Outcome], figure: &str, total: f64) -> String {
    let mut s = String::new();
    let title = match target {
        Target::Table41 => "Table 4.1 / Fig 4.1: IDAC against SAC, TD3 and PPO",
        Target::Table42 => "Table 4.2 / Fig 4.3: the ablations of IDAC",
    };
    let _ = writeln!(s, "# {title}\n");
    let _ = writeln!(
        s,
        "Produced by `probrl reproduce {} --budget {}`; {} runs in {:.0} s of wall time on \
         this machine's threads. Budget — {}.\n",
        target.name(),
        if plan.steps < 1_000_000 {
            "quick"
        } else {
            "paper"
        },
        outcomes.iter().map(|o| o.seeds).sum::<usize>(),
        total,
        plan.description
    );
    let _ = writeln!(
        s,
        "Average maximal return: each seed's best evaluation return (mean over its \
         evaluation episodes), averaged over seeds, ± their standard deviation — Table 4.1's \
         statistic. Curves: `{figure}.png` / `.svg` (mean ± 1 std over seeds, smoothing \
         window {}).\n",
        plan.smooth
    );
    let _ = writeln!(
        s,
        "| env | algorithm | seeds | average maximal return | final return (mean) | dissertation (10⁶ steps, -v2) | wall s (slowest seed) |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|");
    for o in outcomes {
        let published = TABLE_41
            .iter()
            .find(|(e, _)| *e == o.env)
            .and_then(|(_, v)| {
                ["PPO", "TD3", "SAC", "IDAC"]
                    .iter()
                    .position(|l| *l == o.label)
                    .map(|i| v[i])
            })
            .filter(|_| target == Target::Table41)
            .map_or("–".to_string(), |(m, sd)| format!("{m:.2} ± {sd:.2}"));
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} ± {:.1} | {:.1} | {} | {:.0} |",
            o.env,
            o.label,
            crate::campaign::seeds_cell(o.seeds, plan.seeds),
            o.average_maximal_return,
            o.std,
            o.final_return,
            published,
            o.wall_secs
        );
    }
    let _ = writeln!(s, "\nOrdering by average maximal return:\n");
    let mut envs: Vec<&str> = outcomes.iter().map(|o| o.env.as_str()).collect();
    envs.dedup();
    for env in envs {
        let mut rows: Vec<&Outcome> = outcomes.iter().filter(|o| o.env == env).collect();
        rows.sort_by(|a, b| {
            b.average_maximal_return
                .total_cmp(&a.average_maximal_return)
        });
        let order: Vec<String> = rows
            .iter()
            .map(|o| format!("{} ({:.1})", o.label, o.average_maximal_return))
            .collect();
        let _ = writeln!(s, "- {env}: {}", order.join(" ≻ "));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_name_registered_algorithms_and_environments() {
        for target in [Target::Table41, Target::Table42] {
            for budget in [Budget::Quick, Budget::Paper] {
                let p = plan(target, budget, None);
                assert!(p.seeds >= 2 && p.steps > 0);
                for env in &p.envs {
                    let known = matches!(
                        probrl_envs::registry::spec(env),
                        Ok(_) | Err(probrl_envs::EnvError::Unavailable(_))
                    );
                    assert!(known, "{env}");
                }
            }
        }
        for (_, algo, _) in TABLE_41_ROWS.iter().chain(TABLE_42_ROWS) {
            assert!(probrl_agents::registry::find(algo).is_ok(), "{algo}");
        }
    }

    #[test]
    fn every_quick_override_is_a_valid_config() {
        for (_, algo, extra) in TABLE_41_ROWS.iter().chain(TABLE_42_ROWS) {
            let entry = probrl_agents::registry::find(algo).unwrap();
            let mut lines: Vec<String> = quick_overrides(algo);
            lines.extend(extra.iter().map(|s| s.to_string()));
            entry
                .check("Hopper-v5", &lines)
                .unwrap_or_else(|e| panic!("{algo} {extra:?}: {e}"));
        }
    }
}
