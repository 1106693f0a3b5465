//! Chapter 4's comparisons as commands: Table 4.1 with Fig 4.1 (IDAC against SAC, TD3
//! and PPO) and Table 4.2 with Fig 4.3 (the ablations: the policy family, generator or
//! scalar critics, one or two critics, J actions for SAC). Every run is an ordinary
//! `probrl train` run directory; the report gives each algorithm's average maximal
//! evaluation return ± one standard deviation over seeds, as Table 4.1 does, beside the
//! dissertation's numbers, and the learning curves.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::comparison;
use crate::fig23::{Budget, plot_labelled};
use crate::grid::{Job, Schedule, finished, run_grid};
use crate::{ExperimentError, write_atomic};

/// Which of Chapter 4's results.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// Table 4.1 and Fig 4.1.
    Table41,
    /// Table 4.2 and Fig 4.3.
    Table42,
    /// What IDAC's sample counts J, K, L cost and change (the budget setting's study).
    Samples,
}

impl Target {
    fn name(self) -> &'static str {
        match self {
            Self::Table41 => "table4.1",
            Self::Table42 => "table4.2",
            Self::Samples => "idac-samples",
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

/// rl-baselines3-zoo's TQC results (v3 benchmark, 10⁶ steps on the -v3 MuJoCo tasks,
/// 5·10⁵ on BipedalWalker; the mean evaluation return of the final model), keyed as
/// [`TABLE_41`]: the numbers a user of sb3-contrib's TQC compares with.
const TQC_PUBLISHED: &[(&str, f64)] = &[
    ("BipedalWalker-v3", 329.8),
    ("Walker2d-v5", 4381.0),
    ("Hopper-v5", 3754.0),
    ("HalfCheetah-v5", 12090.0),
    ("Ant-v5", 3339.0),
];

/// (label, algorithm, extra overrides) of each row.
type Row = (&'static str, &'static str, &'static [&'static str]);

const TABLE_41_ROWS: &[Row] = &[
    ("PPO", "ppo", &[]),
    ("TD3", "td3", &[]),
    ("SAC", "sac", &[]),
    ("TQC", "tqc", &[]),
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

/// The rows of the J, K, L study: SAC (one action, scalar critics) for reference, then
/// IDAC from the cheapest setting up. Table C.1's 51, 51, 21 and the authors' runner's
/// 51, 1, 21 are not trained here: one run of 4·10⁴ updates would take 4–8 hours of a
/// core (their cost per update is in `docs/results/bench-idac`).
const SAMPLES_ROWS: &[Row] = &[
    ("SAC", "sac", &[]),
    (
        "J, K, L = 8, 1, 4",
        "idac",
        &["policy_actions=8", "critic_samples=1", "entropy_samples=4"],
    ),
    (
        "J, K, L = 8, 8, 4 (medium)",
        "idac",
        &["policy_actions=8", "critic_samples=8", "entropy_samples=4"],
    ),
    (
        "J, K, L = 16, 1, 8",
        "idac",
        &["policy_actions=16", "critic_samples=1", "entropy_samples=8"],
    ),
    (
        "J, K, L = 16, 16, 8",
        "idac",
        &[
            "policy_actions=16",
            "critic_samples=16",
            "entropy_samples=8",
        ],
    ),
];

/// The rows of `target`.
fn rows_of(target: Target) -> &'static [Row] {
    match target {
        Target::Table41 => TABLE_41_ROWS,
        Target::Table42 => TABLE_42_ROWS,
        Target::Samples => SAMPLES_ROWS,
    }
}

/// The study's steps: Pendulum-v1 at its files' 2·10⁴ (SAC and IDAC reach the task's
/// ceiling by 10⁴: more steps would only add cost), HalfCheetah-v5 at 5·10⁴.
fn samples_steps(env: &str) -> u64 {
    if env == "Pendulum-v1" { 20_000 } else { 50_000 }
}

/// The study's overrides: evaluation every 1,000 steps over 5 episodes, each
/// algorithm's per-environment file otherwise.
fn samples_overrides(_algo: &str) -> Vec<String> {
    vec!["eval_every=1000".into(), "eval_episodes=5".into()]
}

/// The medium budget's J, K, L for IDAC and its variants (Table C.1: 51, 51, 21), chosen
/// by cost: one update at Table C.1's setting costs about 80 SAC updates on one core
/// here, at this one about 8 (`scripts/bench_idac.py --settings`,
/// `docs/results/bench-idac`), so that a 10⁵-step run takes about three hours; the
/// `idac-samples` study measures what the choice changes in learning.
pub const MEDIUM_SAMPLES: [&str; 3] = ["policy_actions=8", "critic_samples=8", "entropy_samples=4"];

/// The plan of a target at a budget: environments, steps, seeds, overrides.
struct Plan {
    budget: Budget,
    envs: Vec<&'static str>,
    /// Environment steps of each run, by algorithm (the study: by environment).
    steps: fn(&str) -> u64,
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

/// The medium budget: the paper's evaluation, IDAC at [`MEDIUM_SAMPLES`], checkpoints
/// every 10,000 steps (a campaign interrupted at its time limit loses little).
fn medium_overrides(algo: &str) -> Vec<String> {
    let mut o = paper_overrides(algo);
    o.push("checkpoint_every=10000".into());
    if algo == "idac" {
        o.extend(MEDIUM_SAMPLES.iter().map(|s| s.to_string()));
    }
    o
}

/// Table 4.1's medium steps: 2·10⁵ (the committed SAC and TD3 MuJoCo runs' budget),
/// PPO 10⁶ (its updates are cheap and it needs the samples), IDAC 10⁵ (a run at
/// [`MEDIUM_SAMPLES`] then takes about three hours on one core).
fn medium_steps_41(algo: &str) -> u64 {
    match algo {
        "ppo" => 1_000_000,
        "idac" => 100_000,
        _ => 200_000,
    }
}

/// Table 4.2's medium steps: every row 10⁵, so that the ablations compare at equal steps.
fn medium_steps_42(_algo: &str) -> u64 {
    100_000
}

fn plan(target: Target, budget: Budget, seeds: Option<u64>) -> Plan {
    match (target, budget) {
        (Target::Samples, _) => Plan {
            budget,
            envs: match budget {
                Budget::Quick => vec!["Pendulum-v1"],
                Budget::Medium | Budget::Paper => vec!["Pendulum-v1", "HalfCheetah-v5"],
            },
            steps: samples_steps,
            seeds: seeds.unwrap_or(2),
            common: samples_overrides,
            smooth: 3,
            description: "IDAC's J (actions per state in the policy loss), K (generator samples \
                          per state-action pair) and L (extra ξ in the entropy bound) from \
                          8, 1, 4 to 16, 16, 8, beside SAC; Pendulum-v1 at 2·10⁴ steps (quick: \
                          this task only), HalfCheetah-v5 at 5·10⁴; each algorithm's \
                          per-environment file; evaluation every 1,000 steps over 5 episodes"
                .into(),
        },
        (_, Budget::Quick) => Plan {
            budget,
            envs: vec!["Pendulum-v1"],
            steps: |_| 20_000,
            seeds: seeds.unwrap_or(if target == Target::Table41 { 3 } else { 2 }),
            common: quick_overrides,
            smooth: 1,
            description: "quick: Pendulum-v1, 20,000 steps; every network 2×64; IDAC and its \
                          variants with J = K = 16, L = 8 and SAC's Pendulum learning rate \
                          (10⁻³) and learning_starts (100); SAC, TD3, TQC and PPO with their \
                          rl-zoo Pendulum files; evaluation every 1,000 steps (PPO: every \
                          4,096-step rollout) over 5 episodes"
                .into(),
        },
        (Target::Table41, Budget::Medium) => Plan {
            budget,
            envs: vec!["HalfCheetah-v5", "Hopper-v5", "Walker2d-v5"],
            steps: medium_steps_41,
            seeds: seeds.unwrap_or(2),
            common: medium_overrides,
            smooth: 5,
            description: "medium: HalfCheetah-v5, Hopper-v5 and Walker2d-v5; SAC, TD3 and TQC \
                          2·10⁵ steps, PPO 10⁶, IDAC 10⁵ with J = K = 8, L = 4 (Table C.1's \
                          51, 51, 21 cost about 80 SAC updates each); each algorithm's \
                          per-environment file (Table C.1 for IDAC, rl-zoo for the others); \
                          evaluation every 2,000 steps over 5 episodes"
                .into(),
        },
        (Target::Table42, Budget::Medium) => Plan {
            budget,
            envs: vec!["HalfCheetah-v5", "Walker2d-v5"],
            steps: medium_steps_42,
            seeds: seeds.unwrap_or(2),
            common: medium_overrides,
            smooth: 5,
            description: "medium: HalfCheetah-v5 and Walker2d-v5, 10⁵ steps every row; IDAC \
                          and its variants with J = K = 8, L = 4 (Table C.1: 51, 51, 21), \
                          otherwise Table C.1; evaluation every 2,000 steps over 5 episodes"
                .into(),
        },
        (Target::Table41, Budget::Paper) => Plan {
            budget,
            envs: TABLE_41.iter().map(|(e, _)| *e).collect(),
            steps: |_| 1_000_000,
            seeds: seeds.unwrap_or(4),
            common: paper_overrides,
            smooth: 100,
            description: "paper: the six tasks of Table 4.1 (-v5 MuJoCo and BipedalWalker-v3 for \
                          the dissertation's -v2), 10⁶ steps, Table C.1 for IDAC, each baseline's \
                          per-environment file; evaluation every 2,000 steps over 5 episodes"
                .into(),
        },
        (Target::Table42, Budget::Paper) => Plan {
            budget,
            envs: vec!["HalfCheetah-v5", "Walker2d-v5"],
            steps: |_| 1_000_000,
            seeds: seeds.unwrap_or(4),
            common: paper_overrides,
            smooth: 100,
            description: "paper: HalfCheetah-v5 and Walker2d-v5, 10⁶ steps, Table C.1; \
                          evaluation every 2,000 steps over 5 episodes"
                .into(),
        },
    }
}

pub use crate::comparison::Outcome;

/// `target`'s jobs at `budget` (every environment × row × seed).
pub fn jobs(target: Target, budget: Budget, seeds: Option<u64>) -> Vec<Job> {
    let plan = plan(target, budget, seeds);
    let rows = rows_of(target);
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
                    total_steps: Some(run_steps(target, &plan, env, algo)),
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
    let rows = rows_of(target);
    // A campaign reports what has finished: rows with fewer seeds say so.
    let done = finished(&planned, run_grid(&planned, out, quiet, schedule)?);
    let finished: Vec<(Job, f64)> = done
        .iter()
        .map(|(_, j, s)| (j.clone(), s.wall_secs))
        .collect();
    let total: f64 = finished.iter().map(|(_, w)| w).sum();
    let labels: Vec<&str> = rows.iter().map(|r| r.0).collect();
    let steps = |j: &Job| run_steps(target, &plan, &j.env, &j.algo);
    let arms = comparison::arms(&finished, &plan.envs, &labels, &steps, out);
    let outcomes = comparison::outcomes(&arms)?;
    let curves: Vec<(String, String, Vec<PathBuf>)> = arms
        .iter()
        .map(|a| (a.env.clone(), a.label.clone(), a.dirs.clone()))
        .collect();
    let figure = match target {
        Target::Table41 => "fig4.1",
        Target::Table42 => "fig4.3",
        Target::Samples => "idac-samples",
    };
    plot_labelled(&curves, out, figure, plan.smooth)?;
    let mut report = report(target, &plan, &outcomes, figure, total);
    comparison::mark_campaign(&mut report, &planned, out);
    comparison::mark_in_progress(&mut report, finished.len(), planned.len());
    let path = out.join("report.md");
    write_atomic(&path, report.as_bytes())?;
    Ok((path, outcomes))
}

/// The environment steps of one run of `target`'s `algo` on `env`.
fn run_steps(target: Target, plan: &Plan, env: &str, algo: &str) -> u64 {
    match target {
        Target::Samples => (plan.steps)(env),
        _ => (plan.steps)(algo),
    }
}

fn report(target: Target, plan: &Plan, outcomes: &[Outcome], figure: &str, total: f64) -> String {
    let mut s = String::new();
    let title = match target {
        Target::Table41 => "Table 4.1 / Fig 4.1: IDAC against SAC, TD3, TQC and PPO",
        Target::Table42 => "Table 4.2 / Fig 4.3: the ablations of IDAC",
        Target::Samples => "IDAC's sample counts J, K, L: what they cost and what they change",
    };
    let _ = writeln!(s, "# {title}\n");
    let _ = writeln!(
        s,
        "Produced by `probrl reproduce {} --budget {}`; {} runs, {:.0} s of run time in all. \
         Budget — {}.\n",
        target.name(),
        plan.budget.name(),
        outcomes.iter().map(|o| o.seeds).sum::<usize>(),
        total,
        plan.description
    );
    let _ = writeln!(
        s,
        "Average maximal return: each seed's best evaluation return (mean over its \
         evaluation episodes), averaged over seeds, ± their standard deviation — Table 4.1's \
         statistic. Curves: `{figure}.png` / `.svg` (mean ± 1 std over seeds, smoothing \
         window {}; where a task's rows end far apart, a second row cuts them at the \
         shorter rows' end).\n",
        plan.smooth
    );
    let _ = writeln!(
        s,
        "Equal steps: the best evaluation within the fewest steps any row of the task runs; \
         equal wall time: the best evaluation within the shortest row's wall time (its \
         slowest seed), from `timing.csv` — runs that shared the machine measure slower.{}\n",
        if target == Target::Table41 {
            " Published: the dissertation's Table 4.1 (10⁶ steps, -v2 tasks, 4 seeds) and, \
             for TQC, rl-baselines3-zoo's benchmark (10⁶ steps, -v3 tasks, the final model's \
             mean evaluation return: not the same statistic)."
        } else {
            ""
        }
    );
    let _ = writeln!(
        s,
        "| env | algorithm | seeds | steps | average maximal return | final return (mean) | at equal steps | at equal wall time | published | wall s (slowest seed) | steps/s |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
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
            .map(|(m, sd)| format!("{m:.2} ± {sd:.2}"))
            .or_else(|| {
                TQC_PUBLISHED
                    .iter()
                    .find(|(e, _)| *e == o.env && o.label == "TQC")
                    .map(|(_, v)| format!("{v:.1} (rl-zoo)"))
            })
            .unwrap_or_else(|| "–".to_string());
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} ± {:.1} | {:.1} | {:.1} | {} | {} | {:.0} | {:.1} |",
            o.env,
            o.label,
            crate::campaign::seeds_cell(o.seeds, plan.seeds),
            o.steps,
            o.average_maximal_return,
            o.std,
            o.final_return,
            o.at_equal_steps,
            if o.at_equal_wall.is_finite() {
                format!("{:.1}", o.at_equal_wall)
            } else {
                "–".to_string()
            },
            published,
            o.wall_secs,
            o.steps as f64 / o.wall_secs
        );
    }
    s.push_str(&comparison::orderings(outcomes));
    let _ = writeln!(s, "\n![{figure}]({figure}.png)");
    s.push_str(&reading(target, outcomes));
    s
}

/// The row every other is read against: IDAC, or in the J, K, L study the setting the
/// medium budget runs.
fn focus_label(target: Target) -> &'static str {
    match target {
        Target::Samples => "J, K, L = 8, 8, 4 (medium)",
        Target::Table41 | Target::Table42 => "IDAC",
    }
}

/// The report's closing reading, generated from the numbers: per environment the
/// leaders at equal steps and at equal wall time; the focus row against each other row,
/// within or beyond the seed spread, and its rank by each reading; a warning where the
/// rows ran different step budgets; and for Table 4.1 the dissertation's ordering and
/// TQC's published return beside it.
fn reading(target: Target, outcomes: &[Outcome]) -> String {
    let mut s = String::from("\n## Reading\n\n");
    let mut envs: Vec<&str> = outcomes.iter().map(|o| o.env.as_str()).collect();
    envs.dedup();
    for env in envs {
        let rows: Vec<&Outcome> = outcomes.iter().filter(|o| o.env == env).collect();
        let _ = write!(s, "- **{env}**: {}", comparison::leaders(&rows));
        if let Some(focus) = rows.iter().find(|o| o.label == focus_label(target)) {
            let others: Vec<&Outcome> = rows
                .iter()
                .filter(|o| o.label != focus.label)
                .copied()
                .collect();
            let _ = write!(
                s,
                ". {} ({:.1} ± {:.1}, {} steps) ",
                focus.label, focus.average_maximal_return, focus.std, focus.steps,
            );
            match comparison::against(focus, &others) {
                Some(list) => {
                    let _ = write!(
                        s,
                        "against the others (their average maximal return minus its): {list}"
                    );
                    let ranks: Vec<String> = comparison::READINGS
                        .into_iter()
                        .filter_map(|(name, value)| {
                            comparison::rank(focus, &rows, value)
                                .map(|(r, n)| format!("{r} of {n} by {name}"))
                        })
                        .collect();
                    if !ranks.is_empty() {
                        let _ = write!(s, "; it ranks {}", ranks.join(", "));
                    }
                }
                None => {
                    let _ = write!(
                        s,
                        "has no other row with a finished run to stand against yet"
                    );
                }
            }
        }
        let (fewest, most) = rows.iter().fold((u64::MAX, 0), |(lo, hi), o| {
            (lo.min(o.steps), hi.max(o.steps))
        });
        if fewest < most {
            let _ = write!(
                s,
                ". The rows ran {fewest} to {most} steps, so the average maximal return \
                 favours the longer runs; the equal-steps and equal-wall-time columns \
                 compare like with like"
            );
        }
        if target == Target::Table41
            && let Some((_, published)) = TABLE_41.iter().find(|(e, _)| *e == env)
        {
            let mut order: Vec<(&str, f64)> = ["PPO", "TD3", "SAC", "IDAC"]
                .into_iter()
                .zip(published.iter().map(|(m, _)| *m))
                .collect();
            order.sort_by(|a, b| b.1.total_cmp(&a.1));
            let order: Vec<String> = order.iter().map(|(l, m)| format!("{l} {m:.1}")).collect();
            let _ = write!(
                s,
                ". The dissertation's Table 4.1 (10⁶ steps, the -v2 task): {}",
                order.join(" ≻ ")
            );
            if let Some((_, tqc)) = TQC_PUBLISHED.iter().find(|(e, _)| *e == env) {
                let _ = write!(s, "; rl-baselines3-zoo's TQC: {tqc:.1}");
            }
        }
        let _ = writeln!(s, ".");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(label: &str, average: f64, std: f64, steps: u64, seeds: usize) -> Outcome {
        Outcome {
            env: "HalfCheetah-v5".into(),
            label: label.into(),
            average_maximal_return: average,
            std,
            final_return: average,
            steps,
            at_equal_steps: average - 100.0,
            at_equal_wall: average - 200.0,
            seeds,
            wall_secs: 1.0,
        }
    }

    #[test]
    fn the_reading_sets_idac_against_each_row_and_beside_the_dissertation() {
        let outcomes = [
            outcome("TD3", 7415.1, 373.4, 200_000, 2),
            outcome("SAC", 7120.9, 348.6, 200_000, 2),
            outcome("PPO", 5502.6, 684.2, 1_000_000, 2),
            outcome("IDAC", 5047.6, 100.0, 100_000, 2),
            outcome("TQC", 5200.0, 0.0, 200_000, 1),
        ];
        let text = reading(Target::Table41, &outcomes);
        assert!(text.contains("at equal steps TD3 leads (7315.1"), "{text}");
        // 2,367.5 apart against 373.4 + 100.0: beyond; PPO's 455.0 within 684.2 + 100.0.
        assert!(
            text.contains("TD3 +2367.5 (beyond the seed spread)"),
            "{text}"
        );
        assert!(
            text.contains("PPO +455.0 (within the seed spread)"),
            "{text}"
        );
        assert!(
            text.contains("TQC +152.4 (one seed: no spread yet)"),
            "{text}"
        );
        assert!(
            text.contains("it ranks 5 of 5 by average maximal return"),
            "{text}"
        );
        assert!(text.contains("ran 100000 to 1000000 steps"), "{text}");
        assert!(
            text.contains("IDAC 12222.8 ≻ SAC 10626.3 ≻ TD3 10209.6 ≻ PPO 1350.4")
                && text.contains("rl-baselines3-zoo's TQC: 12090.0"),
            "{text}"
        );
        // The report shows its figure above the reading.
        let plan = plan(Target::Table41, Budget::Medium, None);
        let full = report(Target::Table41, &plan, &outcomes, "fig4.1", 1.0);
        let figure = full
            .find("![fig4.1](fig4.1.png)")
            .expect("the figure is embedded");
        assert!(figure < full.find("## Reading").unwrap());
        // The ablations have no published row; the study reads against its medium setting.
        assert!(!reading(Target::Table42, &outcomes).contains("dissertation's Table 4.1"));
        let study = [
            outcome("J, K, L = 8, 8, 4 (medium)", -60.0, 5.0, 20_000, 2),
            outcome("J, K, L = 16, 16, 8", -58.0, 5.0, 20_000, 2),
        ];
        let text = reading(Target::Samples, &study);
        assert!(
            text.contains("J, K, L = 16, 16, 8 +2.0 (within the seed spread)"),
            "{text}"
        );
        assert!(!text.contains("favours the longer runs"), "{text}");
        // A task where only IDAC has finished: no empty list, no "1 of 1" ranks.
        let alone = reading(Target::Table41, &[outcome("IDAC", 3092.6, 0.0, 100_000, 1)]);
        assert!(
            alone.contains("over 1 seed)")
                && alone.contains("has no other row with a finished run to stand against yet")
                && !alone.contains("against the others")
                && !alone.contains("1 of 1"),
            "{alone}"
        );
    }

    #[test]
    fn plans_name_registered_algorithms_and_environments() {
        for target in [Target::Table41, Target::Table42, Target::Samples] {
            for budget in [Budget::Quick, Budget::Medium, Budget::Paper] {
                let p = plan(target, budget, None);
                assert!(p.seeds >= 2 && (p.steps)("idac") > 0);
                for env in &p.envs {
                    let known = matches!(
                        probrl_envs::registry::spec(env),
                        Ok(_) | Err(probrl_envs::EnvError::Unavailable(_))
                    );
                    assert!(known, "{env}");
                }
            }
        }
        for (_, algo, _) in TABLE_41_ROWS
            .iter()
            .chain(TABLE_42_ROWS)
            .chain(SAMPLES_ROWS)
        {
            assert!(probrl_agents::registry::find(algo).is_ok(), "{algo}");
        }
    }

    #[test]
    fn every_budget_override_is_a_valid_config() {
        for common in [
            quick_overrides,
            medium_overrides,
            paper_overrides,
            samples_overrides,
        ] {
            for (_, algo, extra) in TABLE_41_ROWS
                .iter()
                .chain(TABLE_42_ROWS)
                .chain(SAMPLES_ROWS)
            {
                let entry = probrl_agents::registry::find(algo).unwrap();
                let mut lines: Vec<String> = common(algo);
                lines.extend(extra.iter().map(|s| s.to_string()));
                entry
                    .check("Hopper-v5", &lines)
                    .unwrap_or_else(|e| panic!("{algo} {extra:?}: {e}"));
            }
        }
    }

    #[test]
    fn medium_runs_the_three_mujoco_tasks_with_idac_at_the_budget_setting() {
        let jobs41 = jobs(Target::Table41, Budget::Medium, None);
        // 3 tasks × 5 rows × 2 seeds.
        assert_eq!(jobs41.len(), 30);
        for j in &jobs41 {
            let expected = match j.algo.as_str() {
                "ppo" => 1_000_000,
                "idac" => 100_000,
                _ => 200_000,
            };
            assert_eq!(j.total_steps, Some(expected), "{}", j.label);
            let has_samples = MEDIUM_SAMPLES
                .iter()
                .all(|o| j.overrides.iter().any(|x| x == o));
            assert_eq!(has_samples, j.algo == "idac", "{}", j.label);
        }
        let jobs42 = jobs(Target::Table42, Budget::Medium, None);
        assert!(jobs42.iter().all(|j| j.total_steps == Some(100_000)));
        // Table 4.2's IDAC row is Table 4.1's job for job, so a campaign copies those
        // four runs instead of rerunning them (`campaign::adopt_identical`).
        let shared: Vec<&Job> = jobs42.iter().filter(|j| jobs41.contains(j)).collect();
        assert_eq!(shared.len(), 4, "{shared:?}");
        assert!(shared.iter().all(|j| j.label == "IDAC"));
    }
}
