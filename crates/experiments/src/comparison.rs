//! What the algorithm comparisons' reports share (Table 4.1 / 4.2, the J, K, L study,
//! §5.2.1): the finished runs of a grid grouped into arms (one environment × one row),
//! each arm's average maximal return ± std over seeds, its best evaluation at equal
//! steps and at equal wall time, and the orderings that end every report.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::fig23::RunMetrics;
use crate::grid::Job;
use crate::{ExperimentError, mean_std};

/// One arm of a comparison: an environment and a row, with its finished runs.
#[derive(Clone, Debug)]
pub struct Arm {
    /// Environment.
    pub env: String,
    /// The row's label.
    pub label: String,
    /// Environment steps of each run.
    pub steps: u64,
    /// The finished runs' directories.
    pub dirs: Vec<PathBuf>,
    /// Their wall seconds.
    pub walls: Vec<f64>,
}

/// The finished `jobs` (with their wall seconds) grouped into arms, in the order of
/// `envs` and then `labels`; `steps(job)` is a run's planned environment steps.
pub fn arms(
    jobs: &[(Job, f64)],
    envs: &[&str],
    labels: &[&str],
    steps: &dyn Fn(&Job) -> u64,
    out: &Path,
) -> Vec<Arm> {
    let mut groups: BTreeMap<(usize, usize), Arm> = BTreeMap::new();
    for (j, wall) in jobs {
        let e = envs.iter().position(|x| *x == j.env).expect("planned env");
        let r = labels
            .iter()
            .position(|x| *x == j.label)
            .expect("planned row");
        let arm = groups.entry((e, r)).or_insert_with(|| Arm {
            env: j.env.clone(),
            label: j.label.clone(),
            steps: steps(j),
            dirs: Vec::new(),
            walls: Vec::new(),
        });
        arm.dirs.push(j.dir(out));
        arm.walls.push(*wall);
    }
    groups.into_values().collect()
}

/// One row of a comparison's table.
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
    /// Environment steps of each run.
    pub steps: u64,
    /// Mean over seeds of the best evaluation return within the environment's equal-step
    /// budget (the fewest steps any row of the environment runs).
    pub at_equal_steps: f64,
    /// Mean over seeds of the best evaluation return within the environment's equal wall
    /// time (the shortest row's slowest seed); NaN where a run has no timing.
    pub at_equal_wall: f64,
    /// Seeds.
    pub seeds: usize,
    /// Wall seconds of the slowest seed.
    pub wall_secs: f64,
}

/// Each arm's outcome (in the arms' order).
pub fn outcomes(arms: &[Arm]) -> Result<Vec<Outcome>, ExperimentError> {
    // Per environment: the fewest steps of an arm, and the shortest arm's wall time.
    let mut equal: BTreeMap<&str, (u64, f64)> = BTreeMap::new();
    for arm in arms {
        let wall = arm.walls.iter().copied().fold(0.0, f64::max);
        let entry = equal
            .entry(arm.env.as_str())
            .or_insert((u64::MAX, f64::INFINITY));
        entry.0 = entry.0.min(arm.steps);
        entry.1 = entry.1.min(wall);
    }
    arms.iter()
        .map(|arm| {
            let runs = arm
                .dirs
                .iter()
                .map(|d| evaluations(d))
                .collect::<Result<Vec<_>, _>>()?;
            let (equal_steps, equal_wall) = equal[arm.env.as_str()];
            let best_of = |keep: &dyn Fn(&Evaluation) -> bool| -> Vec<f64> {
                runs.iter()
                    .map(|run| {
                        run.iter()
                            .filter(|v| keep(v))
                            .map(|v| v.value)
                            .fold(f64::NEG_INFINITY, f64::max)
                    })
                    .collect()
            };
            let (average, std) = mean_std(&best_of(&|_| true));
            let last: Vec<f64> = runs
                .iter()
                .map(|run| run.last().map_or(f64::NAN, |v| v.value))
                .collect();
            Ok(Outcome {
                env: arm.env.clone(),
                label: arm.label.clone(),
                average_maximal_return: average,
                std,
                final_return: mean_std(&last).0,
                steps: arm.steps,
                at_equal_steps: mean_std(&best_of(&|v| v.steps <= equal_steps as f64)).0,
                at_equal_wall: mean_std(&best_of(&|v| v.wall <= equal_wall)).0,
                seeds: arm.dirs.len(),
                wall_secs: arm.walls.iter().copied().fold(0.0, f64::max),
            })
        })
        .collect()
}

/// Marks `report` as a campaign's partial report when `finished` < `planned` runs: a
/// line after its title paragraph.
pub fn mark_in_progress(report: &mut String, finished: usize, planned: usize) {
    if finished < planned {
        insert_after_title(
            report,
            &format!(
                "**A campaign in progress: {finished} of {planned} runs have finished**; a row \
                 with fewer seeds than planned says \"k of n\", and rows with none are not \
                 shown."
            ),
        );
    }
}

/// Says in `report`, after its title paragraph, which of `jobs`' runs in `out` were
/// copied from another campaign ([`crate::campaign::copies_note`]), and quotes the
/// campaign folder's own notes on its runs ([`crate::campaign::NOTES`]), if any.
pub fn mark_campaign(report: &mut String, jobs: &[Job], out: &Path) {
    if let Some(notes) = crate::campaign::notes(out) {
        insert_after_title(
            report,
            &format!(
                "Notes kept with these runs (`{}`): {notes}",
                crate::campaign::NOTES
            ),
        );
    }
    if let Some(note) = crate::campaign::copies_note(jobs, out) {
        insert_after_title(report, &note);
    }
    if let Some(note) = crate::campaign::machines_note(jobs, out) {
        insert_after_title(report, &note);
    }
}

/// Inserts the paragraph `text` after `report`'s first paragraph (its title).
fn insert_after_title(report: &mut String, text: &str) {
    report.insert_str(
        report.find("\n\n").map_or(0, |i| i + 2),
        &format!("{text}\n\n"),
    );
}

/// How one ordering reads an outcome.
pub type Reading = fn(&Outcome) -> f64;

/// The three readings every comparison orders its rows by, with their names.
pub const READINGS: [(&str, Reading); 3] = [
    ("average maximal return", |o| o.average_maximal_return),
    ("best evaluation at equal steps", |o| o.at_equal_steps),
    ("best evaluation at equal wall time", |o| o.at_equal_wall),
];

/// The report's closing orderings: per environment, the rows by average maximal
/// return, by best evaluation at equal steps and at equal wall time.
pub fn orderings(outcomes: &[Outcome]) -> String {
    let mut s = String::new();
    let mut envs: Vec<&str> = outcomes.iter().map(|o| o.env.as_str()).collect();
    envs.dedup();
    for (reading, value) in READINGS {
        let _ = writeln!(s, "\nOrdering by {reading}:\n");
        for env in &envs {
            let mut rows: Vec<&Outcome> = outcomes
                .iter()
                .filter(|o| o.env == *env && value(o).is_finite())
                .collect();
            rows.sort_by(|a, b| value(b).total_cmp(&value(a)));
            let order: Vec<String> = rows
                .iter()
                .map(|o| format!("{} ({:.1})", o.label, value(o)))
                .collect();
            let _ = writeln!(s, "- {env}: {}", order.join(" ≻ "));
        }
    }
    s
}

/// The leaders of one environment's rows: "at equal steps R leads (v; average maximal
/// return m ± s over n seeds); at equal wall time R′ (v′)" — empty without rows.
pub fn leaders(rows: &[&Outcome]) -> String {
    let lead = |value: Reading| {
        rows.iter()
            .filter(|o| value(o).is_finite())
            .max_by(|a, b| value(a).total_cmp(&value(b)))
            .copied()
    };
    let mut s = String::new();
    if let Some(o) = lead(|o| o.at_equal_steps) {
        let _ = write!(
            s,
            "at equal steps {} leads ({:.1}; average maximal return {:.1} ± {:.1} over {})",
            o.label,
            o.at_equal_steps,
            o.average_maximal_return,
            o.std,
            crate::plot::seeds_phrase(o.seeds)
        );
    }
    if let Some(o) = lead(|o| o.at_equal_wall) {
        let _ = write!(
            s,
            "; at equal wall time {} ({:.1})",
            o.label, o.at_equal_wall
        );
    }
    s
}

/// How each of `others` stands against `focus`: its average maximal return minus the
/// focus row's, and whether that is within the two rows' seed spread (the sum of their
/// standard deviations), beyond it, or not yet readable (a row of one seed); `None`
/// without others (a campaign whose other rows have no finished run yet).
pub fn against(focus: &Outcome, others: &[&Outcome]) -> Option<String> {
    if others.is_empty() {
        return None;
    }
    let list = others
        .iter()
        .map(|o| {
            let gap = o.average_maximal_return - focus.average_maximal_return;
            let spread = if o.seeds < 2 || focus.seeds < 2 {
                " (one seed: no spread yet)"
            } else if gap.abs() <= o.std + focus.std {
                " (within the seed spread)"
            } else {
                " (beyond the seed spread)"
            };
            format!("{} {gap:+.1}{spread}", o.label)
        })
        .collect::<Vec<_>>()
        .join(", ");
    Some(list)
}

/// Where `focus` ranks among `rows` (1 = first) by `value`, and how many rows have one.
pub fn rank(focus: &Outcome, rows: &[&Outcome], value: Reading) -> Option<(usize, usize)> {
    if !value(focus).is_finite() {
        return None;
    }
    let ranked: Vec<&&Outcome> = rows.iter().filter(|o| value(o).is_finite()).collect();
    let ahead = ranked.iter().filter(|o| value(o) > value(focus)).count();
    Some((ahead + 1, ranked.len()))
}

/// One evaluation of a run: its return, and the environment steps and wall seconds at
/// which it was taken.
pub struct Evaluation {
    /// Environment steps.
    pub steps: f64,
    /// Wall seconds since the run started (over every session of a resumed run).
    pub wall: f64,
    /// The evaluation return.
    pub value: f64,
}

/// A run's evaluations, `metrics.csv` joined row by row with `timing.csv` (one timing
/// row per metrics row; a resumed session's clock restarts, so its times continue from
/// the last session's). Wall seconds are NaN where the run has no timing.
pub fn evaluations(dir: &Path) -> Result<Vec<Evaluation>, ExperimentError> {
    let m = RunMetrics::load(dir)?;
    let returns = m.column("charts/eval_return").unwrap_or_default();
    let steps = m.column("env_steps").unwrap_or_default();
    let mut walls = wall_clock(dir);
    if walls.len() != returns.len() {
        walls = vec![f64::NAN; returns.len()];
    }
    Ok(returns
        .iter()
        .zip(&walls)
        .enumerate()
        .filter(|(_, (v, _))| v.is_finite())
        .map(|(i, (&value, &wall))| Evaluation {
            steps: steps.get(i).copied().unwrap_or(f64::NAN),
            wall,
            value,
        })
        .collect())
}

/// The wall seconds of each row of a run's `timing.csv`, continued across resumed
/// sessions (empty where the run has none; see [`probrl_run::run_dir::read_timing`]).
pub fn wall_clock(dir: &Path) -> Vec<f64> {
    probrl_run::run_dir::read_timing(dir)
        .iter()
        .map(|row| row.wall_secs)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_campaign_report_quotes_the_folders_notes_after_its_title() {
        let tmp = tempfile::tempdir().unwrap();
        let mut report = String::from("# Table\n\nBody.\n");
        mark_campaign(&mut report, &[], tmp.path());
        assert_eq!(report, "# Table\n\nBody.\n", "no notes, nothing added");
        std::fs::write(
            tmp.path().join(crate::campaign::NOTES),
            "Seed 1 ran its first\n10,000 steps\nin a debug build.\n",
        )
        .unwrap();
        mark_campaign(&mut report, &[], tmp.path());
        assert_eq!(
            report,
            "# Table\n\nNotes kept with these runs (`notes.md`): Seed 1 ran its first 10,000 \
             steps in a debug build.\n\nBody.\n"
        );
    }

    #[test]
    fn evaluations_join_timing_and_continue_the_clock_after_a_resume() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        std::fs::write(
            dir.join("run.json"),
            r#"{"algo":"sac","env":"Hopper-v5","seed":0}"#,
        )
        .unwrap();
        std::fs::write(
            dir.join("metrics.csv"),
            "env_steps,charts/eval_return\n1000,1\n2000,\n3000,5\n",
        )
        .unwrap();
        // The second session's clock starts again at 0.
        std::fs::write(
            dir.join("timing.csv"),
            "update,wall_secs,steps_per_sec\n1,10,0\n2,20,0\n3,4,0\n",
        )
        .unwrap();
        let got: Vec<(f64, f64, f64)> = evaluations(dir)
            .unwrap()
            .iter()
            .map(|e| (e.steps, e.wall, e.value))
            .collect();
        assert_eq!(got, vec![(1000.0, 10.0, 1.0), (3000.0, 24.0, 5.0)]);
    }

    #[test]
    fn equal_steps_and_wall_time_are_the_shortest_arms() {
        let tmp = tempfile::tempdir().unwrap();
        let run = |name: &str, rows: &[(u64, f64, f64)]| {
            let dir = tmp.path().join(name);
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join("run.json"), r#"{"algo":"sac","env":"E","seed":0}"#).unwrap();
            let mut m = String::from("env_steps,charts/eval_return\n");
            let mut t = String::from("update,wall_secs,steps_per_sec\n");
            for (i, (steps, wall, value)) in rows.iter().enumerate() {
                let _ = writeln!(m, "{steps},{value}");
                let _ = writeln!(t, "{i},{wall},0");
            }
            std::fs::write(dir.join("metrics.csv"), m).unwrap();
            std::fs::write(dir.join("timing.csv"), t).unwrap();
            dir
        };
        // A: 2 evaluations, 100 steps in 10 s; B: slow but better late.
        let a = run("a", &[(50, 5.0, 1.0), (100, 10.0, 2.0)]);
        let b = run("b", &[(50, 20.0, 0.5), (100, 40.0, 1.5), (200, 80.0, 9.0)]);
        let arm = |label: &str, steps, dir: PathBuf, wall| Arm {
            env: "E".into(),
            label: label.into(),
            steps,
            dirs: vec![dir],
            walls: vec![wall],
        };
        let got = outcomes(&[arm("A", 100, a, 10.0), arm("B", 200, b, 80.0)]).unwrap();
        assert_eq!(got[1].average_maximal_return, 9.0);
        // Equal steps: 100 (A's); equal wall: 10 s (A's) — B had nothing by then.
        assert_eq!(got[1].at_equal_steps, 1.5);
        assert_eq!(got[1].at_equal_wall, f64::NEG_INFINITY);
        assert_eq!((got[0].at_equal_steps, got[0].at_equal_wall), (2.0, 2.0));
        let text = orderings(&got);
        assert!(text.contains("- E: B (9.0) ≻ A (2.0)"), "{text}");
        assert!(text.contains("- E: A (2.0) ≻ B (1.5)"), "{text}");
    }
}
