//! §5.2.1 as a command: Q-learning for continuous actions over a diverse proposal
//! policy (DPQ, with Gaussian and Bernoulli contextual masks) against QT-Opt's
//! cross-entropy method, uniform candidates (the proposal-free ablation), TD3 and SAC,
//! all on the same off-policy loop, critics and networks; a small sweep of the KL
//! weight λ; how diverse the candidate sets stay; and what an update costs beside
//! TD3's. Every run is an ordinary `probrl train` run directory.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::comparison::{self, Arm, Outcome};
use crate::fig23::{Budget, RunMetrics, plot_labelled, plot_labelled_column};
use crate::grid::{Job, Schedule, finished, run_grid};
use crate::{ExperimentError, mean_std, write_atomic};

/// (label, algorithm, overrides) of a row.
type Row = (&'static str, &'static str, &'static [&'static str]);

/// The comparison's rows, on every environment.
const ROWS: &[Row] = &[
    ("DPQ (Gaussian masks)", "dpq", &["mask=\"gaussian\""]),
    (
        "DPQ (Bernoulli masks, ARM)",
        "dpq",
        &["mask=\"bernoulli\"", "mask_estimator=\"arm\""],
    ),
    (
        "DPQ (Bernoulli masks, RLOO)",
        "dpq",
        &["mask=\"bernoulli\"", "mask_estimator=\"rloo\""],
    ),
    (
        "uniform candidates (N = 10)",
        "qt-opt",
        &["maximizer=\"uniform\"", "samples=10"],
    ),
    (
        "QT-Opt (CEM, 2 × 64, top 6)",
        "qt-opt",
        &["maximizer=\"cem\""],
    ),
    ("TD3", "td3", &[]),
    ("SAC", "sac", &[]),
];

/// The λ sweep (Gaussian masks; DPQ's default λ = 0.1 is the first row), on Pendulum.
const LAMBDA_ROWS: &[Row] = &[
    (
        "DPQ (Gaussian), λ = 0",
        "dpq",
        &["mask=\"gaussian\"", "kl_weight=0"],
    ),
    (
        "DPQ (Gaussian), λ = 1",
        "dpq",
        &["mask=\"gaussian\"", "kl_weight=1"],
    ),
];

/// The task of the λ sweep.
const SWEEP_ENV: &str = "Pendulum-v1";

/// The rows run on `env`.
fn rows_on(env: &str) -> Vec<Row> {
    let mut rows = ROWS.to_vec();
    if env == SWEEP_ENV {
        rows.extend_from_slice(LAMBDA_ROWS);
    }
    rows
}

/// Every label, in the report's order.
fn labels() -> Vec<&'static str> {
    ROWS.iter().chain(LAMBDA_ROWS).map(|r| r.0).collect()
}

/// A budget's plan.
struct Plan {
    envs: &'static [&'static str],
    seeds: fn(&str) -> u64,
    steps: fn(&str) -> u64,
    common: fn(&str) -> Vec<String>,
    smooth: usize,
    description: &'static str,
}

/// Pendulum-v1's 2·10⁴ steps with its files' warm-up for every row (SAC's file has 100).
fn pendulum_or(env: &str, other: u64) -> u64 {
    if env == SWEEP_ENV { 20_000 } else { other }
}

fn plan(budget: Budget) -> Plan {
    match budget {
        Budget::Quick | Budget::Medium => Plan {
            envs: &["Pendulum-v1", "HalfCheetah-v5", "Hopper-v5"],
            seeds: |env| if env == SWEEP_ENV { 3 } else { 2 },
            steps: |env| pendulum_or(env, 100_000),
            common: quick_overrides,
            smooth: 3,
            description: "quick: Pendulum-v1 at 2·10⁴ steps (3 seeds, with the λ sweep), \
                          HalfCheetah-v5 and Hopper-v5 at 10⁵ (2 seeds); every network 2×64; \
                          each algorithm's per-environment file (TD3's rl-zoo values for DPQ \
                          and QT-Opt), warm-up 1,000 steps on Pendulum for every row; \
                          evaluation every 1,000 steps (MuJoCo: 5,000) over 5 episodes",
        },
        Budget::Paper => Plan {
            envs: &["Pendulum-v1", "HalfCheetah-v5", "Hopper-v5"],
            seeds: |env| if env == SWEEP_ENV { 3 } else { 4 },
            steps: |env| pendulum_or(env, 1_000_000),
            common: paper_overrides,
            smooth: 10,
            description: "paper: Pendulum-v1 at 2·10⁴ steps (3 seeds, with the λ sweep), \
                          HalfCheetah-v5 and Hopper-v5 at 10⁶ (4 seeds); 2×256 networks; each \
                          algorithm's per-environment file; evaluation every 1,000 steps \
                          (MuJoCo: 5,000) over 5 episodes",
        },
    }
}

/// Evaluation and checkpoints by task; Pendulum's warm-up the same for every row.
fn paper_overrides(env: &str) -> Vec<String> {
    let mut o = vec!["eval_episodes=5".to_string()];
    if env == SWEEP_ENV {
        o.extend(["eval_every=1000".into(), "learning_starts=1000".into()]);
    } else {
        o.extend(["eval_every=5000".into(), "checkpoint_every=10000".into()]);
    }
    o
}

/// [`paper_overrides`] with 2×64 networks.
fn quick_overrides(env: &str) -> Vec<String> {
    let mut o = paper_overrides(env);
    o.push("hidden=[64, 64]".into());
    o
}

/// The jobs at `budget`: every environment × row × seed, Pendulum first.
pub fn jobs(budget: Budget, seeds: Option<u64>) -> Vec<Job> {
    let plan = plan(budget);
    let mut jobs = Vec::new();
    for &env in plan.envs {
        for (label, algo, extra) in rows_on(env) {
            for seed in 0..seeds.unwrap_or((plan.seeds)(env)) {
                let mut overrides = (plan.common)(env);
                overrides.extend(extra.iter().map(|s| s.to_string()));
                jobs.push(Job {
                    label: label.into(),
                    algo: algo.into(),
                    env: env.into(),
                    seed,
                    overrides,
                    total_steps: Some((plan.steps)(env)),
                    episodes: None,
                });
            }
        }
    }
    jobs
}

/// One arm's candidate diversity and cost, beside its [`Outcome`].
#[derive(Clone, Debug, serde::Serialize)]
pub struct Diversity {
    /// Environment.
    pub env: String,
    /// Row.
    pub label: String,
    /// Mean pairwise distance of the candidates at 10 %, 50 % and 100 % of the steps —
    /// the last value logged by then, or the first one after if none was (on MuJoCo,
    /// 10 % is where learning starts) — mean over seeds; NaN for rows without candidates.
    pub spread: [f64; 3],
    /// How often the argmax is f_θ(s) itself, at the same points (DPQ only).
    pub deterministic_share: [f64; 3],
    /// Wall milliseconds per environment step after the first 20 % of the steps
    /// (one update per step; evaluations included), mean over seeds.
    pub ms_per_step: f64,
}

/// Runs the grid at `budget` into `out/runs`, then writes the curves and `report.md`.
pub fn reproduce(
    budget: Budget,
    seeds: Option<u64>,
    out: &Path,
    quiet: bool,
    schedule: Schedule,
) -> Result<(PathBuf, Vec<Outcome>, Vec<Diversity>), ExperimentError> {
    let plan = plan(budget);
    let planned = jobs(budget, seeds);
    let done = finished(&planned, run_grid(&planned, out, quiet, schedule)?);
    let runs: Vec<(Job, f64)> = done
        .iter()
        .map(|(_, j, s)| (j.clone(), s.wall_secs))
        .collect();
    let total: f64 = runs.iter().map(|(_, w)| w).sum();
    let steps = |j: &Job| (plan.steps)(&j.env);
    let arms = comparison::arms(&runs, plan.envs, &labels(), &steps, out);
    let outcomes = comparison::outcomes(&arms)?;
    let diversity = arms
        .iter()
        .map(diversity_of)
        .collect::<Result<Vec<_>, _>>()?;
    let curves: Vec<(String, String, Vec<PathBuf>)> = arms
        .iter()
        .map(|a| (a.env.clone(), a.label.clone(), a.dirs.clone()))
        .collect();
    plot_labelled(&curves, out, "ch5.2.1", plan.smooth)?;
    plot_labelled_column(
        &curves,
        out,
        "ch5.2.1-spread",
        1,
        (
            "proposal/candidate_spread",
            "mean pairwise distance of the candidates",
        ),
    )?;
    let planned_seeds = |env: &str| seeds.unwrap_or((plan.seeds)(env));
    let mut text = report(budget, &plan, &outcomes, &diversity, total, &planned_seeds);
    comparison::mark_campaign(&mut text, &planned, out);
    comparison::mark_in_progress(&mut text, runs.len(), planned.len());
    let path = out.join("report.md");
    write_atomic(&path, text.as_bytes())?;
    Ok((path, outcomes, diversity))
}

/// An arm's diversity at 10 / 50 / 100 % of its steps and its cost per step.
fn diversity_of(arm: &Arm) -> Result<Diversity, ExperimentError> {
    let mut spread = vec![Vec::new(); 3];
    let mut share = vec![Vec::new(); 3];
    let mut cost = Vec::new();
    for dir in &arm.dirs {
        let m = RunMetrics::load(dir)?;
        let steps = m.column("env_steps").unwrap_or_default();
        let at = |column: &str, fraction: f64| -> f64 {
            let Some(values) = m.column(column) else {
                return f64::NAN;
            };
            // The last logged value at or before the fraction of the steps, else the
            // first one after it (no update has logged one yet at that point).
            let limit = fraction * arm.steps as f64;
            let logged = || steps.iter().zip(&values).filter(|(_, v)| v.is_finite());
            logged()
                .filter(|(s, _)| **s <= limit)
                .map(|(_, v)| *v)
                .next_back()
                .or_else(|| logged().map(|(_, v)| *v).next())
                .unwrap_or(f64::NAN)
        };
        for (i, f) in [0.1, 0.5, 1.0].into_iter().enumerate() {
            spread[i].push(at("proposal/candidate_spread", f));
            share[i].push(at("proposal/argmax_is_deterministic", f));
        }
        let wall = comparison::wall_clock(dir);
        let from = 0.2 * arm.steps as f64;
        let first = steps.iter().position(|&s| s >= from);
        if let (Some(i0), true) = (first, wall.len() == steps.len() && !steps.is_empty()) {
            let i1 = steps.len() - 1;
            if i1 > i0 {
                cost.push(1e3 * (wall[i1] - wall[i0]) / (steps[i1] - steps[i0]));
            }
        }
    }
    let mean3 = |v: &[Vec<f64>]| -> [f64; 3] {
        [0, 1, 2].map(|i| {
            if v[i].iter().all(|x| x.is_finite()) {
                mean_std(&v[i]).0
            } else {
                f64::NAN
            }
        })
    };
    Ok(Diversity {
        env: arm.env.clone(),
        label: arm.label.clone(),
        spread: mean3(&spread),
        deterministic_share: mean3(&share),
        ms_per_step: if cost.is_empty() {
            f64::NAN
        } else {
            mean_std(&cost).0
        },
    })
}

fn cell(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".into()
    }
}

fn report(
    budget: Budget,
    plan: &Plan,
    outcomes: &[Outcome],
    diversity: &[Diversity],
    total: f64,
    planned_seeds: &dyn Fn(&str) -> u64,
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# §5.2.1: Q-learning over a diverse proposal policy (DPQ) against QT-Opt's CEM, \
         uniform candidates, TD3 and SAC\n"
    );
    let _ = writeln!(
        s,
        "Produced by `probrl reproduce ch5.2.1 --budget {}`; {} runs, {:.0} s of run time in \
         all. Budget — {}.\n",
        budget.name(),
        outcomes.iter().map(|o| o.seeds).sum::<usize>(),
        total,
        plan.description
    );
    let _ = writeln!(
        s,
        "DPQ (`probrl train dpq`) acts by the argmax of Q over N = 10 candidates f_θ(s) ⊙ ε, \
         ε from a contextual mask network trained on J(φ) = E[Q(s, f_θ(s) ⊙ ε)] − λ·KL \
         (Gaussian masks reparameterised; Bernoulli masks by ARM or RLOO), and takes the \
         same max in its targets; \"uniform candidates\" replaces the proposal by 10 uniform \
         actions (`probrl train qt-opt --set maximizer=\"uniform\" --set samples=10`), \
         QT-Opt by two CEM rounds of 64 (`probrl train qt-opt`); no actor in either. The \
         critics, targets, exploration noise and networks are TD3's for all three.\n"
    );
    let _ = writeln!(
        s,
        "Average maximal return: each seed's best evaluation return (mean over its \
         evaluation episodes), averaged over seeds, ± their standard deviation. Equal steps: \
         the best evaluation within the fewest steps any row of the task runs; equal wall \
         time: within the fastest row's wall time (its slowest seed), from `timing.csv`. \
         ms / step: wall time per environment step after the first 20 % of the steps (one \
         update per step, evaluations included) — runs that shared a machine measure \
         slower. Curves: `ch5.2.1.png` / `.svg` (evaluation return, smoothing window {}), \
         `ch5.2.1-spread.png` / `.svg` (the candidates' mean pairwise distance).\n",
        plan.smooth
    );
    let _ = writeln!(
        s,
        "| env | algorithm | seeds | steps | average maximal return | final return (mean) | at equal steps | at equal wall time | wall s (slowest seed) | ms / step | × TD3's |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (o, d) in outcomes.iter().zip(diversity) {
        let td3 = diversity
            .iter()
            .find(|x| x.env == o.env && x.label == "TD3")
            .map_or(f64::NAN, |x| x.ms_per_step);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} ± {:.1} | {:.1} | {:.1} | {} | {:.0} | {} | {} |",
            o.env,
            o.label,
            crate::campaign::seeds_cell(o.seeds, planned_seeds(&o.env)),
            o.steps,
            o.average_maximal_return,
            o.std,
            o.final_return,
            o.at_equal_steps,
            cell(o.at_equal_wall, 1),
            o.wall_secs,
            cell(d.ms_per_step, 2),
            cell(d.ms_per_step / td3, 1),
        );
    }
    let _ = writeln!(
        s,
        "\nCandidate diversity: the candidates' mean pairwise distance in [−1, 1] action \
         units (the target's candidate sets, averaged over the minibatch and the logging \
         interval) and, for DPQ, how often the argmax is f_θ(s) itself, at 10 %, 50 % and \
         100 % of the steps (the last value logged by then, or the first one after where \
         learning starts later; mean over seeds).\n"
    );
    let _ = writeln!(
        s,
        "| env | algorithm | spread 10 % | spread 50 % | spread 100 % | argmax = f_θ(s) 10 % | 50 % | 100 % |"
    );
    let _ = writeln!(s, "|---|---|---:|---:|---:|---:|---:|---:|");
    for d in diversity.iter().filter(|d| d.spread[2].is_finite()) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            d.env,
            d.label,
            cell(d.spread[0], 3),
            cell(d.spread[1], 3),
            cell(d.spread[2], 3),
            cell(d.deterministic_share[0], 2),
            cell(d.deterministic_share[1], 2),
            cell(d.deterministic_share[2], 2),
        );
    }
    s.push_str(&comparison::orderings(outcomes));
    s.push_str("\n![ch5.2.1](ch5.2.1.png)\n\n![ch5.2.1-spread](ch5.2.1-spread.png)\n");
    s.push_str(&reading(outcomes, diversity));
    s
}

/// The closing reading, from the numbers: who leads each task at equal steps and at
/// equal wall time (with the seed spread), where DPQ stands, whether its candidates
/// stay diverse, and λ's effect.
fn reading(outcomes: &[Outcome], diversity: &[Diversity]) -> String {
    let mut s = String::from("\n## Reading\n\n");
    let mut envs: Vec<&str> = outcomes.iter().map(|o| o.env.as_str()).collect();
    envs.dedup();
    for env in envs {
        let rows: Vec<&Outcome> = outcomes.iter().filter(|o| o.env == env).collect();
        let best_dpq = rows
            .iter()
            .filter(|o| o.label.starts_with("DPQ") && !o.label.contains('λ'))
            .max_by(|a, b| {
                a.average_maximal_return
                    .total_cmp(&b.average_maximal_return)
            });
        let _ = write!(s, "- **{env}**: {}", comparison::leaders(&rows));
        if let Some(d) = best_dpq {
            let others: Vec<&Outcome> = rows
                .iter()
                .filter(|o| !o.label.starts_with("DPQ"))
                .copied()
                .collect();
            let _ = write!(
                s,
                ". The best DPQ row, {} ({:.1} ± {:.1}), ",
                d.label, d.average_maximal_return, d.std,
            );
            let _ = match comparison::against(d, &others) {
                Some(list) => write!(
                    s,
                    "against the others (their average maximal return minus DPQ's): {list}"
                ),
                None => write!(
                    s,
                    "has no other row with a finished run to stand against yet"
                ),
            };
        }
        let spreads: Vec<String> = diversity
            .iter()
            .filter(|d| d.env == env && d.label.starts_with("DPQ") && d.spread[2].is_finite())
            .map(|d| format!("{} {:.3} → {:.3}", d.label, d.spread[0], d.spread[2]))
            .collect();
        if !spreads.is_empty() {
            let _ = write!(
                s,
                ". DPQ's candidate spread from 10 % of training (or its first update) to the \
                 end: {}",
                spreads.join(", ")
            );
        }
        let _ = writeln!(s, ".");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_is_a_valid_config_of_a_registered_algorithm() {
        for budget in [Budget::Quick, Budget::Paper] {
            let jobs = jobs(budget, None);
            crate::grid::check_jobs(&jobs).unwrap();
            // Pendulum: 9 rows × 3 seeds; the MuJoCo tasks: 7 rows × 2 or 4 seeds.
            let mujoco = if budget == Budget::Quick { 2 } else { 4 };
            assert_eq!(jobs.len(), 27 + 2 * 7 * mujoco);
            assert_eq!(jobs[0].env, "Pendulum-v1");
            for j in &jobs {
                let hidden = j.overrides.iter().any(|o| o == "hidden=[64, 64]");
                assert_eq!(hidden, budget == Budget::Quick, "{}", j.label);
            }
        }
    }

    fn outcome(label: &str, average: f64, std: f64, wall: f64) -> Outcome {
        Outcome {
            env: "Pendulum-v1".into(),
            label: label.into(),
            average_maximal_return: average,
            std,
            final_return: average,
            steps: 20_000,
            at_equal_steps: average,
            at_equal_wall: wall,
            seeds: 3,
            wall_secs: 1.0,
        }
    }

    #[test]
    fn the_reading_names_the_leaders_and_whether_dpq_is_within_the_seed_spread() {
        let outcomes = [
            outcome("DPQ (Gaussian masks)", -67.6, 10.5, -500.0),
            outcome("uniform candidates (N = 10)", -83.3, 1.0, -460.0),
            outcome("TD3", -67.0, 8.4, -67.0),
            outcome("QT-Opt (CEM, 2 × 64, top 6)", -66.2, 10.5, -1371.8),
            Outcome {
                seeds: 1,
                ..outcome("SAC", -68.0, 0.0, -70.0)
            },
        ];
        let diversity = [Diversity {
            env: "Pendulum-v1".into(),
            label: "DPQ (Gaussian masks)".into(),
            spread: [0.1, 0.09, 0.098],
            deterministic_share: [0.02, 0.38, 0.26],
            ms_per_step: 4.8,
        }];
        let text = reading(&outcomes, &diversity);
        assert!(
            text.contains("at equal steps QT-Opt (CEM, 2 × 64, top 6) leads (-66.2"),
            "{text}"
        );
        assert!(text.contains("at equal wall time TD3 (-67.0)"), "{text}");
        // 15.7 apart against spreads of 10.5 + 1.0: beyond; TD3 within; a row of one seed
        // has no spread to be within.
        assert!(
            text.contains("uniform candidates (N = 10) -15.7 (beyond the seed spread),"),
            "{text}"
        );
        assert!(text.contains("TD3 +0.6 (within the seed spread)"), "{text}");
        assert!(
            text.contains("SAC -0.4 (one seed: no spread yet)"),
            "{text}"
        );
        assert!(
            text.contains("DPQ (Gaussian masks) 0.100 → 0.098"),
            "{text}"
        );
    }

    #[test]
    fn diversity_reads_the_logged_spread_at_fractions_of_the_steps() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("run.json"), r#"{"algo":"dpq","env":"E","seed":0}"#).unwrap();
        std::fs::write(
            dir.join("metrics.csv"),
            "env_steps,charts/eval_return,proposal/candidate_spread,proposal/argmax_is_deterministic\n\
             100,1,,\n200,2,0.5,0.2\n500,3,0.4,0.3\n1000,4,0.1,0.9\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("timing.csv"),
            "update,wall_secs,steps_per_sec\n1,1,0\n2,2,0\n3,5,0\n4,10,0\n",
        )
        .unwrap();
        let arm = Arm {
            env: "E".into(),
            label: "DPQ".into(),
            steps: 1000,
            dirs: vec![dir],
            walls: vec![10.0],
        };
        let d = diversity_of(&arm).unwrap();
        // 10 % = step 100: nothing logged yet, so the first value after it (step 200);
        // 50 %: the row at 500; 100 %: the last.
        assert_eq!(d.spread[0], 0.5);
        assert_eq!((d.spread[1], d.spread[2]), (0.4, 0.1));
        assert_eq!(d.deterministic_share[2], 0.9);
        // From the first row at ≥ 20 % (step 200, 2 s) to the last (1000, 10 s).
        assert!((d.ms_per_step - 1e3 * 8.0 / 800.0).abs() < 1e-9);
    }
}
