//! Table 2.2: the stochastic categorical network x_u → x_l on MNIST, test
//! −ln p(x_l | x_u) by eq. 2.16 (1,000 samples) for each estimator, beside the
//! dissertation's numbers.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::fig23::{Budget, RunMetrics};
use crate::plot::{Panel, Series, draw_grid};
use crate::scn::{ScnConfig, ScnEstimator, ScnOptions, ScnSummary, train_scn};
use crate::{ExperimentError, write_atomic};

/// Table 2.2's columns: label, estimator, the dissertation's test NLL (None: not in
/// the table; MuProp's 63.0 is not run).
pub const ENTRIES: [(&str, ScnEstimator, Option<f64>); 4] = [
    ("ARSM", ScnEstimator::Arsm, Some(58.3)),
    ("ST", ScnEstimator::St, Some(61.8)),
    ("Gumbel-S.", ScnEstimator::GumbelSoftmax, Some(59.7)),
    ("ST Gumbel-S.", ScnEstimator::StGumbelSoftmax, None),
];

/// The runs of one estimator: summaries and run directories.
type Runs = Vec<(ScnSummary, PathBuf)>;

/// Epochs and seeds of a budget.
pub fn grid(budget: Budget) -> (usize, u64) {
    match budget {
        Budget::Quick => (10, 1),
        Budget::Paper => (2000, 5),
    }
}

/// Runs the grid, writes `runs/…`, `curves.png`/`.svg` and `report.md` into `out`.
pub fn reproduce(
    budget: Budget,
    seeds: Option<u64>,
    epochs: Option<usize>,
    data_dir: Option<&Path>,
    out: &Path,
    quiet: bool,
) -> Result<PathBuf, ExperimentError> {
    let (default_epochs, default_seeds) = grid(budget);
    let (epochs, seeds) = (
        epochs.unwrap_or(default_epochs),
        seeds.unwrap_or(default_seeds),
    );
    let started = std::time::Instant::now();
    let mut results: Vec<(&str, Option<f64>, Runs)> = Vec::new();
    for (label, estimator, paper) in ENTRIES {
        let mut runs = Vec::new();
        for seed in 0..seeds {
            let dir = out
                .join("runs")
                .join(format!("{}-seed{seed}", estimator.name()));
            crate::remove_run_dir(&dir)?;
            let mut config = ScnConfig::paper(estimator);
            config.epochs = epochs;
            config.seed = seed;
            let summary = train_scn(&ScnOptions {
                config,
                data_dir: data_dir.map(Path::to_path_buf),
                out: dir.clone(),
                resume: false,
                quiet: true,
                subset: None,
            })?;
            if !quiet {
                eprintln!(
                    "{label} seed {seed}: test −ln p(x_l|x_u) {:.2} nats, {:.0} s",
                    summary.test_nll, summary.wall_secs
                );
            }
            runs.push((summary, dir));
        }
        results.push((label, paper, runs));
    }
    let total = started.elapsed().as_secs_f64();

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
            log_y: false,
            reference: None,
            series,
            scatter: false,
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
        if budget == Budget::Quick {
            "quick"
        } else {
            "paper"
        },
        total / 60.0
    );
    let _ = writeln!(
        r,
        "| estimator | test NLL (ours) | ± s.d. over seeds | dissertation | wall s |"
    );
    let _ = writeln!(r, "|---|---|---|---|---|");
    for (label, paper, runs) in &results {
        let values: Vec<f64> = runs.iter().map(|(s, _)| s.test_nll).collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>()
            / (values.len().max(2) - 1) as f64)
            .sqrt();
        let wall = runs.iter().map(|(s, _)| s.wall_secs).sum::<f64>() / runs.len() as f64;
        let _ = writeln!(
            r,
            "| {label} | {mean:.1} | {} | {} | {wall:.0} |",
            if runs.len() > 1 {
                format!("{sd:.2}")
            } else {
                "—".into()
            },
            paper.map_or("—".into(), |p| format!("{p:.1}")),
        );
    }
    let _ = writeln!(
        r,
        "| MuProp | not run | | 63.0 | |\n\n![curves](curves.png)\n\nPer-epoch test \
         curves use 100 samples of eq. 2.16 (cheaper); the table uses 1,000."
    );
    let path = out.join("report.md");
    write_atomic(&path, r.as_bytes())?;
    Ok(path)
}
