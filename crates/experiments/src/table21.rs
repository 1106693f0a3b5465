//! Table 2.1 (and Fig 2.2, A.3, A.4b, A.5): categorical VAEs on binarised MNIST, every
//! estimator at equal epochs, our numbers beside the dissertation's.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::fig23::{Budget, RunMetrics};
use crate::plot::{Panel, Series, draw_grid};
use crate::vae::{VaeConfig, VaeEstimator, VaeOptions, VaeSummary, train_vae};
use crate::{ExperimentError, write_atomic};

/// One column of Table 2.1: label, estimator, layers, the dissertation's train and
/// test −ELBO (None where the table has no entry).
pub type Entry = (&'static str, VaeEstimator, usize, Option<(f64, f64)>);

/// The columns run, in the table's order (RLOO and plain Gumbel-Softmax added).
pub const ENTRIES: [Entry; 10] = [
    (
        "REINFORCE",
        VaeEstimator::Reinforce,
        1,
        Some((127.0, 127.6)),
    ),
    ("RLOO", VaeEstimator::Rloo, 1, None),
    ("RELAX", VaeEstimator::Relax, 1, Some((117.4, 118.7))),
    (
        "ST Gumbel-S.",
        VaeEstimator::StGumbelSoftmax,
        1,
        Some((94.1, 96.4)),
    ),
    ("Gumbel-S.", VaeEstimator::GumbelSoftmax, 1, None),
    ("AR", VaeEstimator::Ar, 1, Some((133.6, 135.0))),
    ("ARS", VaeEstimator::Ars, 1, Some((97.4, 101.4))),
    ("ARSM", VaeEstimator::Arsm, 1, Some((82.0, 86.7))),
    (
        "Gumbel-S.-2layer",
        VaeEstimator::StGumbelSoftmax,
        2,
        Some((91.3, 98.3)),
    ),
    ("ARSM-2layer", VaeEstimator::Arsm, 2, Some((78.3, 89.5))),
];

/// Epochs, learning rates and seeds of a budget.
pub fn grid(budget: Budget) -> (usize, Vec<f64>, u64) {
    match budget {
        // One epoch of all nine columns takes 3.5 minutes on 2 cores (ARSM's share
        // shrinks as its posterior sharpens).
        Budget::Quick => (12, vec![5e-4], 1),
        Budget::Paper => (1000, vec![5e-4, 1e-4, 5e-5], 1),
    }
}

fn slug(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect::<String>()
        .replace("--", "-")
        .trim_matches('-')
        .to_string()
}

/// A finished column: its label, the selected learning rate's runs, and the paper's row.
struct Column {
    label: &'static str,
    paper: Option<(f64, f64)>,
    runs: Vec<(VaeSummary, PathBuf)>,
}

impl Column {
    fn mean(&self, f: impl Fn(&VaeSummary) -> f64) -> f64 {
        self.runs.iter().map(|(s, _)| f(s)).sum::<f64>() / self.runs.len() as f64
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
    let (default_epochs, rates, default_seeds) = grid(budget);
    let epochs = epochs.unwrap_or(default_epochs);
    let seeds = seeds.unwrap_or(default_seeds);
    let mut columns = Vec::new();
    for (label, estimator, layers, paper) in ENTRIES {
        let mut by_rate = Vec::new();
        for &lr in &rates {
            let mut runs = Vec::new();
            for seed in 0..seeds {
                let dir = out
                    .join("runs")
                    .join(format!("{}-lr{lr:e}-seed{seed}", slug(label)));
                let mut config = VaeConfig::paper(estimator, layers);
                config.epochs = epochs;
                config.learning_rate = lr;
                config.seed = seed;
                // A finished or interrupted run of the same settings is continued (or
                // only re-evaluated); anything else in its place is replaced.
                let resume = same_settings(&dir, &config);
                if !resume {
                    crate::remove_run_dir(&dir)?;
                }
                let summary = train_vae(&VaeOptions {
                    config,
                    data_dir: data_dir.map(Path::to_path_buf),
                    out: dir.clone(),
                    resume,
                    quiet: true,
                    subset: None,
                })?;
                if !quiet {
                    eprintln!(
                        "{label} lr {lr:e} seed {seed}: train {:.2} test {:.2} nats, {:.0} s",
                        summary.train_neg_elbo, summary.test_neg_elbo, summary.wall_secs
                    );
                }
                runs.push((summary, dir));
            }
            by_rate.push(runs);
        }
        // The learning rate with the best mean validation −ELBO (the paper's selection).
        let best = by_rate
            .into_iter()
            .min_by(|a, b| {
                let valid = |runs: &Vec<(VaeSummary, PathBuf)>| {
                    runs.iter().map(|(s, _)| s.valid_neg_elbo).sum::<f64>()
                };
                valid(a).total_cmp(&valid(b))
            })
            .expect("at least one learning rate");
        columns.push(Column {
            label,
            paper,
            runs: best,
        });
    }
    // The runs' own training time (a continued run's earlier sessions included).
    let total = columns
        .iter()
        .flat_map(|c| c.runs.iter().map(|(_, d)| total_wall_secs(d)))
        .sum::<f64>();
    plot(&columns, out)?;
    let report = report(&columns, budget, epochs, &rates, seeds, total);
    let path = out.join("report.md");
    write_atomic(&path, report.as_bytes())?;
    Ok(path)
}

/// Whether `dir` holds a checkpointed run whose settings equal `config` but for the
/// number of epochs (which a resumed run may raise).
fn same_settings(dir: &Path, config: &VaeConfig) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join("config.toml")) else {
        return false;
    };
    let Ok(mut saved) = toml::from_str::<VaeConfig>(&text) else {
        return false;
    };
    saved.epochs = config.epochs;
    saved == *config && dir.join("checkpoint.safetensors").exists()
}

/// Total training wall time of a run from `timing.csv`, summed over sessions (each
/// session's clock restarts at zero).
fn total_wall_secs(dir: &Path) -> f64 {
    let times = wall_times(dir);
    let mut total = 0.0;
    let mut last = 0.0;
    for t in times {
        total += if t >= last { t - last } else { t };
        last = t;
    }
    total
}

/// Cumulative wall seconds per epoch from `timing.csv`.
fn wall_times(dir: &Path) -> Vec<f64> {
    std::fs::read_to_string(dir.join("timing.csv"))
        .map(|text| {
            text.lines()
                .skip(1)
                .filter_map(|l| l.split(',').nth(1)?.parse().ok())
                .collect()
        })
        .unwrap_or_default()
}

fn plot(columns: &[Column], out: &Path) -> Result<(), ExperimentError> {
    let titles = [
        (
            "Fig 2.2: training −ELBO",
            "−ELBO (nats)",
            "epoch",
            "train_neg_elbo",
            false,
        ),
        (
            "Fig 2.2: test −ELBO",
            "−ELBO (nats)",
            "epoch",
            "test_neg_elbo",
            false,
        ),
        (
            "Fig A.5: test −ELBO vs time",
            "−ELBO (nats)",
            "wall seconds",
            "test_neg_elbo",
            false,
        ),
        (
            "Fig A.3: encoder gradient variance",
            "mean ln variance",
            "epoch",
            "encoder_grad_log_variance",
            false,
        ),
        (
            "Fig A.4b: entropy of q",
            "nats per variable",
            "epoch",
            "entropy",
            false,
        ),
        (
            "Fig A.4b: ARSM pseudo-action proportion",
            "proportion",
            "epoch",
            "pseudo_action_proportion",
            false,
        ),
    ];
    let mut panels = Vec::new();
    for (title, y_label, x_label, column, log_y) in titles {
        let mut series = Vec::new();
        for col in columns {
            let (_, dir) = &col.runs[0];
            let metrics = RunMetrics::load(dir)?;
            let (Some(epochs), Some(values)) = (metrics.column("epoch"), metrics.column(column))
            else {
                continue;
            };
            let xs = if x_label == "wall seconds" {
                wall_times(dir)
            } else {
                epochs
            };
            let points: Vec<(f64, f64)> = xs
                .into_iter()
                .zip(values)
                .filter(|(_, y)| y.is_finite())
                .collect();
            if !points.is_empty() {
                series.push(Series {
                    label: col.label.to_string(),
                    points,
                    band: Vec::new(),
                });
            }
        }
        panels.push(Panel {
            title: title.to_string(),
            y_label: y_label.to_string(),
            x_label: x_label.to_string(),
            log_y,
            reference: None,
            series,
            scatter: false,
        });
    }
    draw_grid(&out.join("curves.png"), 2, 3, &panels)?;
    draw_grid(&out.join("curves.svg"), 2, 3, &panels)
}

fn report(
    columns: &[Column],
    budget: Budget,
    epochs: usize,
    rates: &[f64],
    seeds: u64,
    total_secs: f64,
) -> String {
    let mut r = String::new();
    let _ = writeln!(r, "# Table 2.1: categorical VAEs on binarised MNIST\n");
    let _ = writeln!(
        r,
        "Budget `{}`: {epochs} epochs, learning rate from {:?} chosen on validation, {seeds} seed(s); \
         K = 20 variables × C = 10 categories, batch 200, Adam. The dissertation trained 1,000 epochs. \
         Every −ELBO is the single-sample estimate averaged over the split (nats); train and test \
         after the last epoch. The runs took {:.1} min in all on this machine (2 cores, one \
         run at a time; each run's time from its timing.csv).\n",
        if budget == Budget::Quick {
            "quick"
        } else {
            "paper"
        },
        rates,
        total_secs / 60.0
    );
    let _ = writeln!(
        r,
        "| estimator | train (ours) | test (ours) | train (dissertation) | test (dissertation) | lr | wall s | decoder rows / batch, first → last epoch |"
    );
    let _ = writeln!(r, "|---|---|---|---|---|---|---|---|");
    for col in columns {
        let (paper_train, paper_test) = col
            .paper
            .map_or(("—".to_string(), "—".to_string()), |(a, b)| {
                (format!("{a:.1}"), format!("{b:.1}"))
            });
        // Decoder rows per batch (and ARSM's pseudo vectors before deduplication) in the
        // first and last epoch, from the run's metrics.csv.
        let metrics = RunMetrics::load(&col.runs[0].1).ok();
        let ends = |name: &str| -> (f64, f64) {
            metrics
                .as_ref()
                .and_then(|m| m.column(name))
                .and_then(|v| Some((*v.first()?, *v.last()?)))
                .unwrap_or((f64::NAN, f64::NAN))
        };
        let rows = ends("decoded_rows_per_batch");
        let before = ends("pseudo_before_dedup_per_batch");
        let dedup = if before.0 > 0.0 {
            // Decoded rows are the batch's true samples plus the unique pseudo vectors.
            let batch = col.runs[0].0.batch_size as f64;
            format!(
                " ({:.0} → {:.0} without dedup)",
                before.0 + batch,
                before.1 + batch
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            r,
            "| {} | {:.1} | {:.1} | {paper_train} | {paper_test} | {:e} | {:.0} | {:.0} → {:.0}{dedup} |",
            col.label,
            col.mean(|s| s.train_neg_elbo),
            col.mean(|s| s.test_neg_elbo),
            col.runs[0].0.learning_rate,
            col.runs
                .iter()
                .map(|(_, d)| total_wall_secs(d))
                .sum::<f64>()
                / col.runs.len() as f64,
            rows.0,
            rows.1,
        );
    }
    // Does our ranking by test −ELBO agree with the dissertation's?
    let ranked: Vec<(&str, f64, f64)> = columns
        .iter()
        .filter_map(|c| {
            c.paper
                .map(|(_, t)| (c.label, c.mean(|s| s.test_neg_elbo), t))
        })
        .collect();
    let mut swapped = Vec::new();
    for (i, a) in ranked.iter().enumerate() {
        for b in &ranked[i + 1..] {
            if (a.1 - b.1).signum() != (a.2 - b.2).signum() {
                swapped.push(format!("{} vs {}", a.0, b.0));
            }
        }
    }
    let _ = writeln!(r, "\n## Ordering\n");
    if swapped.is_empty() {
        let _ = writeln!(
            r,
            "Ordered by test −ELBO, every pair of estimators is in the dissertation's order."
        );
    } else {
        let _ = writeln!(
            r,
            "Pairs ordered differently from the dissertation by test −ELBO: {}. \
             With far fewer epochs than the paper's 1,000, slowly converging estimators (and \
             those whose ranking in the paper comes from late training) can still be behind; \
             see the curves.",
            swapped.join("; ")
        );
    }
    let _ = writeln!(
        r,
        "\n## Curves\n\n![curves](curves.png)\n\nTraining −ELBO is the mean over the epoch's \
         batches as trained; test −ELBO is evaluated after each epoch. The gradient variance is \
         the mean over encoder parameters of the variance from moving first and second moments \
         (decay 0.999), read at each epoch's end. Decoder rows per batch count the true samples \
         plus ARSM's unique pseudo vectors: without deduplication ARSM would decode the \
         pseudo vector of every changing swap.\n\nRun directories (metrics.csv, timing.csv, \
         TensorBoard events, checkpoints) are under `runs/`."
    );
    r
}
