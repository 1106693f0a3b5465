//! Table 2.2: the stochastic categorical network x_u → x_l on MNIST, test
//! −ln p(x_l | x_u) by eq. 2.16 (1,000 samples) for each estimator, beside the
//! dissertation's numbers.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::fig23::{Budget, RunMetrics};
use crate::plot::{Panel, Series, draw_grid};
use crate::scn::{ScnConfig, ScnEstimator, ScnSummary, train_scn};
use crate::table21::{Selection, total_wall_secs};
use crate::vae::{Stored, resume_or_replace, stored};
use crate::{ExperimentError, write_atomic};

/// Table 2.2's columns: label, estimator, the dissertation's test NLL (None: not in
/// the table) — every estimator the SCN offers ([`ScnEstimator::ALL`]; a test keeps
/// the two lists together).
pub const ENTRIES: [(&str, ScnEstimator, Option<f64>); 7] = [
    ("ARSM", ScnEstimator::Arsm, Some(58.3)),
    ("ST", ScnEstimator::St, Some(61.8)),
    ("Gumbel-S.", ScnEstimator::GumbelSoftmax, Some(59.7)),
    ("MuProp", ScnEstimator::Muprop, Some(63.0)),
    ("ST Gumbel-S.", ScnEstimator::StGumbelSoftmax, None),
    ("ReinMax", ScnEstimator::Reinmax, None),
    ("Gumbel-Rao", ScnEstimator::GumbelRao, None),
];

/// The runs of one estimator: summaries, run directories and whether each finished.
type Runs = Vec<(ScnSummary, PathBuf, bool)>;

/// Epochs and seeds of a budget.
pub fn grid(budget: Budget) -> (usize, u64) {
    match budget {
        Budget::Quick => (10, 1),
        // ARSM's epoch takes 35 s on 2 cores, the others' 12 s (MuProp's 2 passes ~20 s).
        Budget::Medium => (100, 2),
        Budget::Paper => (2000, 5),
    }
}

/// An unfinished run's numbers from its last finished epoch (the curves' cheaper
/// eq. 2.16 with `curve_samples` draws).
fn partial_summary(config: &ScnConfig, dir: &Path) -> Result<ScnSummary, ExperimentError> {
    let metrics = RunMetrics::load(dir)?;
    let last = |name: &str| metrics.last(name);
    Ok(ScnSummary {
        estimator: config.estimator.name().to_string(),
        epochs: last("epoch") as u64,
        learning_rate: config.learning_rate,
        seed: config.seed,
        test_nll: last("test_nll"),
        valid_nll: last("valid_nll"),
        train_nll: f64::NAN,
        eval_samples: config.curve_samples,
        wall_secs: f64::NAN,
        train_secs: f64::NAN,
        run_dir: dir.display().to_string(),
    })
}

/// Runs the grid (or `selection`'s columns, by estimator name), writes `runs/…`,
/// `curves.png`/`.svg` and `report.md` into `out`. Finished runs of the same settings
/// are kept and interrupted ones continued.
pub fn reproduce(
    budget: Budget,
    seeds: Option<u64>,
    epochs: Option<usize>,
    data_dir: Option<&Path>,
    out: &Path,
    quiet: bool,
    selection: Selection,
) -> Result<PathBuf, ExperimentError> {
    let (default_epochs, default_seeds) = grid(budget);
    let (epochs, seeds) = (
        epochs.unwrap_or(default_epochs),
        seeds.unwrap_or(default_seeds),
    );
    if let Some(names) = selection.columns
        && let Some(bad) = names
            .iter()
            .find(|n| !ENTRIES.iter().any(|(l, e, _)| *n == e.name() || n == l))
    {
        let known: Vec<&str> = ENTRIES.iter().map(|(_, e, _)| e.name()).collect();
        return Err(ExperimentError::Config(format!(
            "no column `{bad}` in table2.2; its columns: {}",
            known.join(", ")
        )));
    }
    let mut results: Vec<(&str, Option<f64>, Runs)> = Vec::new();
    for (label, estimator, paper) in ENTRIES {
        if selection
            .columns
            .is_some_and(|names| !names.iter().any(|n| n == estimator.name() || n == label))
        {
            continue;
        }
        let mut runs = Vec::new();
        for seed in 0..seeds {
            let dir = out
                .join("runs")
                .join(format!("{}-seed{seed}", estimator.name()));
            let mut config = ScnConfig::paper(estimator);
            config.epochs = epochs;
            config.seed = seed;
            if selection.report_only {
                match stored(&dir, &config) {
                    Stored::Nothing => continue,
                    Stored::Unfinished => {
                        runs.push((partial_summary(&config, &dir)?, dir, false));
                        continue;
                    }
                    Stored::Finished => {}
                }
            }
            let summary = train_scn(&resume_or_replace(config, &dir, data_dir)?)?;
            if !quiet {
                eprintln!(
                    "{label} seed {seed}: test −ln p(x_l|x_u) {:.2} nats, {:.0} s",
                    summary.test_nll, summary.wall_secs
                );
            }
            runs.push((summary, dir, true));
        }
        if !runs.is_empty() {
            results.push((label, paper, runs));
        }
    }
    if results.is_empty() {
        return Err(ExperimentError::Config(format!(
            "no runs of table2.2 in {}",
            out.join("runs").display()
        )));
    }
    let total = results
        .iter()
        .flat_map(|(_, _, runs)| runs.iter().map(|(_, d, _)| total_wall_secs(d)))
        .sum::<f64>();

    let mut panels = Vec::new();
    for (title, column) in [
        ("training bound −ln p(x_l | b₁)", "train_bound"),
        ("test −ln p(x_l | x_u), 100 samples", "test_nll"),
    ] {
        let mut series = Vec::new();
        for (label, _, runs) in &results {
            let metrics = RunMetrics::load(&runs[0].1)?;
            if let (Some(x), Some(y)) = (metrics.column("epoch"), metrics.column(column)) {
                series.push(Series {
                    label: label.to_string(),
                    points: x.into_iter().zip(y).filter(|p| p.1.is_finite()).collect(),
                    band: Vec::new(),
                });
            }
        }
        panels.push(Panel {
            title: title.to_string(),
            y_label: "nats".into(),
            x_label: "epoch".into(),
            series,
            ..Default::default()
        });
    }
    draw_grid(&out.join("curves.png"), 1, 2, &panels)?;
    draw_grid(&out.join("curves.svg"), 1, 2, &panels)?;

    let mut r = String::new();
    let _ = writeln!(r, "# Table 2.2: stochastic categorical network on MNIST\n");
    let _ = writeln!(
        r,
        "Budget `{}`: {epochs} epochs, {seeds} seed(s), batch 100, Adam 1e-4 (the dissertation: \
         2,000 epochs). Test −ln p(x_l | x_u) by eq. 2.16 with 1,000 samples per image, \
         averaged over the 10,000 test images. Total wall time {:.1} min.\n",
        budget.name(),
        total / 60.0
    );
    let _ = writeln!(
        r,
        "| estimator | test NLL (ours) | ± s.d. over seeds | dissertation | epochs | wall s |"
    );
    let _ = writeln!(r, "|---|---|---|---|---|---|");
    let mut unfinished = false;
    for (label, paper, runs) in &results {
        let values: Vec<f64> = runs.iter().map(|(s, _, _)| s.test_nll).collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>()
            / (values.len().max(2) - 1) as f64)
            .sqrt();
        let wall = runs.iter().map(|(_, d, _)| total_wall_secs(d)).sum::<f64>() / runs.len() as f64;
        let done: Vec<String> = runs
            .iter()
            .map(|(s, _, finished)| {
                if *finished {
                    s.epochs.to_string()
                } else {
                    unfinished = true;
                    format!("{}*", s.epochs)
                }
            })
            .collect();
        let _ = writeln!(
            r,
            "| {label} | {mean:.1} | {} | {} | {} | {wall:.0} |",
            if runs.len() > 1 {
                format!("{sd:.2}")
            } else {
                "—".into()
            },
            paper.map_or("—".into(), |p| format!("{p:.1}")),
            done.join(", "),
        );
    }
    if unfinished {
        let _ = writeln!(
            r,
            "\n\\* unfinished (`--report-only`): the test NLL of its last finished epoch with the \
             curves' 100 samples of eq. 2.16."
        );
    }
    let _ = writeln!(
        r,
        "\nMuProp (Gu et al. 2016): the likelihood ratio per stochastic layer with the \
         first-order Taylor expansion of the mean-field network below it as control variate, \
         a learned linear baseline b_ψ(x_u) per layer, and the control variate's mean added \
         back through the mean-field pass (unbiased; tested against the exact gradient of a \
         tiny network).\n\n![curves](curves.png)\n\nPer-epoch test curves use 100 samples of \
         eq. 2.16 (cheaper); the table uses 1,000."
    );
    let path = out.join("report.md");
    write_atomic(&path, r.as_bytes())?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_estimator_of_the_scn_is_a_column() {
        for estimator in ScnEstimator::ALL {
            assert!(
                ENTRIES.iter().any(|(_, e, _)| *e == estimator),
                "{estimator:?} has no column"
            );
        }
        assert_eq!(ENTRIES.len(), ScnEstimator::ALL.len());
    }
}
