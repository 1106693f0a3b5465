//! Table 2.1 (and Fig 2.2, A.3, A.4b, A.5): categorical VAEs on binarised MNIST, every
//! estimator at equal epochs, our numbers beside the dissertation's.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::fig23::{Budget, RunMetrics};
use crate::plot::{Panel, Series, draw_grid};
use crate::vae::variance::{VarianceRow, fixed_parameter_variance};
use crate::vae::{
    Stored, VaeConfig, VaeEstimator, VaeSummary, resume_or_replace, stored, train_vae,
};
use crate::{ExperimentError, write_atomic};
use probrl_run::run_dir;

/// The samples per data point a column's estimator is given (its cost per step).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Samples {
    /// The estimator's own: one relaxed sample, RLOO's two draws, ARSM's pseudo actions.
    Own,
    /// A fixed number of RLOO draws or Gumbel-Softmax samples (§2.4.2's 25).
    Fixed(usize),
    /// ARSM's mean decoder evaluations per data point over its run with the same
    /// learning rate, seed and epochs, rounded: equal decoder evaluations per step.
    MatchArsm,
}

/// One column of Table 2.1.
#[derive(Clone, Copy, Debug)]
pub struct Entry {
    /// Column label (its slug names the run directories).
    pub label: &'static str,
    /// The encoder gradient estimator.
    pub estimator: VaeEstimator,
    /// Stochastic layers.
    pub layers: usize,
    /// Samples per data point.
    pub samples: Samples,
    /// The dissertation's train and test −ELBO (None where the table has no entry).
    pub paper: Option<(f64, f64)>,
}

const fn entry(
    label: &'static str,
    estimator: VaeEstimator,
    layers: usize,
    paper: Option<(f64, f64)>,
) -> Entry {
    Entry {
        label,
        estimator,
        layers,
        samples: Samples::Own,
        paper,
    }
}

/// Every column: the table's, RLOO and plain Gumbel-Softmax, the equal-cost ones
/// (RLOO and ST Gumbel-Softmax with ARSM's decoder evaluations per point, §2.4.2's
/// Gumbel-Softmax with 25 samples — straight-through, the table's Gumbel-Softmax), and
/// the later estimators ReinMax and Gumbel-Rao.
pub const ENTRIES: [Entry; 15] = [
    entry(
        "REINFORCE",
        VaeEstimator::Reinforce,
        1,
        Some((127.0, 127.6)),
    ),
    entry("RLOO", VaeEstimator::Rloo, 1, None),
    entry("RELAX", VaeEstimator::Relax, 1, Some((117.4, 118.7))),
    entry(
        "ST Gumbel-S.",
        VaeEstimator::StGumbelSoftmax,
        1,
        Some((94.1, 96.4)),
    ),
    entry("Gumbel-S.", VaeEstimator::GumbelSoftmax, 1, None),
    entry("AR", VaeEstimator::Ar, 1, Some((133.6, 135.0))),
    entry("ARS", VaeEstimator::Ars, 1, Some((97.4, 101.4))),
    entry("ARSM", VaeEstimator::Arsm, 1, Some((82.0, 86.7))),
    entry(
        "Gumbel-S.-2layer",
        VaeEstimator::StGumbelSoftmax,
        2,
        Some((91.3, 98.3)),
    ),
    entry("ARSM-2layer", VaeEstimator::Arsm, 2, Some((78.3, 89.5))),
    Entry {
        samples: Samples::MatchArsm,
        ..entry("RLOO ×n", VaeEstimator::Rloo, 1, None)
    },
    Entry {
        samples: Samples::MatchArsm,
        ..entry("ST Gumbel-S. ×n", VaeEstimator::StGumbelSoftmax, 1, None)
    },
    Entry {
        samples: Samples::Fixed(25),
        ..entry("ST Gumbel-S. ×25", VaeEstimator::StGumbelSoftmax, 1, None)
    },
    entry("ReinMax", VaeEstimator::Reinmax, 1, None),
    entry("Gumbel-Rao", VaeEstimator::GumbelRao, 1, None),
];

/// What a budget runs.
#[derive(Clone, Debug)]
pub struct Protocol {
    /// Epochs per run.
    pub epochs: usize,
    /// Learning rates; each column's is selected by its mean validation −ELBO.
    pub rates: Vec<f64>,
    /// Seeds per learning rate.
    pub seeds: u64,
    /// Seeds at the selected learning rate for the columns in `spread`.
    pub spread_seeds: u64,
    /// Columns given `spread_seeds` seeds (seed-to-seed spread).
    pub spread: &'static [&'static str],
    /// The columns run, by label (None: every one); they run in [`ENTRIES`]' order.
    pub columns: Option<&'static [&'static str]>,
}

/// The budget's protocol. Quick is every column for 12 epochs at one rate and seed (a
/// first look that ranks nothing slow); medium is the decisive estimators of the issue
/// "Chapter 2 at equal cost", 100 epochs, two learning rates, two seeds for ARSM and ST
/// Gumbel-Softmax; paper is every column at the paper's 1,000 epochs and three
/// learning rates.
pub fn protocol(budget: Budget) -> Protocol {
    match budget {
        // One epoch of the dissertation's ten columns takes 3.5 minutes on 2 cores
        // (ARSM's share shrinks as its posterior sharpens); the five others add about
        // as much again (the two equal-cost ones cost what ARSM does).
        Budget::Quick => Protocol {
            epochs: 12,
            rates: vec![5e-4],
            seeds: 1,
            spread_seeds: 1,
            spread: &[],
            columns: None,
        },
        Budget::Medium => Protocol {
            epochs: 100,
            rates: vec![5e-4, 1e-4],
            seeds: 1,
            spread_seeds: 2,
            spread: &["ARSM", "ST Gumbel-S."],
            columns: Some(&[
                "ST Gumbel-S.",
                "ARSM",
                "Gumbel-S.-2layer",
                "ARSM-2layer",
                "RLOO ×n",
                "ST Gumbel-S. ×n",
            ]),
        },
        Budget::Paper => Protocol {
            epochs: 1000,
            rates: vec![5e-4, 1e-4, 5e-5],
            seeds: 1,
            spread_seeds: 1,
            spread: &[],
            columns: None,
        },
    }
}

/// A label as a directory name: lower-case ASCII letters and digits, runs of anything
/// else as one `-`.
fn slug(label: &str) -> String {
    let mut out = String::new();
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('-') {
            out.push('-');
        }
    }
    out.trim_matches('-').to_string()
}

/// The run directory of a column at one learning rate and seed.
fn run_path(out: &Path, label: &str, lr: f64, seed: u64) -> PathBuf {
    out.join("runs")
        .join(format!("{}-lr{lr:e}-seed{seed}", slug(label)))
}

/// One run of a column: its result (a partial run's: the last finished epoch's
/// −ELBOs), directory and the epochs it has finished.
struct Run {
    summary: VaeSummary,
    dir: PathBuf,
    finished: bool,
}

/// A column's runs at the selected learning rate, with the paper's row.
struct Column {
    entry: Entry,
    /// Samples per point it ran with (RLOO's draws or Gumbel-Softmax's samples; 1 for
    /// the others).
    samples: usize,
    runs: Vec<Run>,
    /// Every learning rate with runs (in the protocol's order) and their mean validation
    /// −ELBO: the selection's evidence.
    validation: Vec<(f64, f64)>,
}

impl Column {
    fn mean(&self, f: impl Fn(&VaeSummary) -> f64) -> f64 {
        self.runs.iter().map(|r| f(&r.summary)).sum::<f64>() / self.runs.len() as f64
    }
}

/// How [`reproduce`] runs: which columns, and whether to train at all.
#[derive(Clone, Copy, Debug, Default)]
pub struct Selection<'a> {
    /// Only these columns (labels or their slugs, as in the run directories' names).
    pub columns: Option<&'a [String]>,
    /// Train nothing: report the runs found in `out/runs` (an unfinished run with the
    /// epochs it has, marked in the table).
    pub report_only: bool,
}

/// The ARSM run's mean decoder evaluations per data point (1 + unique pseudo vectors),
/// rounded: the samples a [`Samples::MatchArsm`] column gets at `lr` and `seed`.
fn matched_samples(
    out: &Path,
    epochs: usize,
    lr: f64,
    seed: u64,
) -> Result<usize, ExperimentError> {
    let dir = run_path(out, "ARSM", lr, seed);
    let missing = || {
        ExperimentError::Config(format!(
            "the equal-cost columns take ARSM's decoder evaluations per point from its \
             finished {epochs}-epoch run at lr {lr:e}, seed {seed} ({}): run the ARSM column first",
            dir.display()
        ))
    };
    let metrics = RunMetrics::load(&dir).map_err(|_| missing())?;
    let rows = metrics
        .column("decoded_rows_per_batch")
        .filter(|rows| rows.len() == epochs)
        .ok_or_else(missing)?;
    // Rows per batch over the ARSM run's own batch size.
    let batch = std::fs::read_to_string(dir.join(run_dir::CONFIG))
        .ok()
        .and_then(|text| toml::from_str::<VaeConfig>(&text).ok())
        .ok_or_else(missing)?
        .batch_size as f64;
    let per_point = rows.iter().sum::<f64>() / rows.len() as f64 / batch;
    Ok((per_point.round() as usize).max(2))
}

/// The config of `entry` at one learning rate and seed, with `samples` per point.
fn column_config(entry: &Entry, epochs: usize, lr: f64, seed: u64, samples: usize) -> VaeConfig {
    let mut config = VaeConfig::paper(entry.estimator, entry.layers);
    config.epochs = epochs;
    config.learning_rate = lr;
    config.seed = seed;
    if entry.samples != Samples::Own {
        if entry.estimator == VaeEstimator::Rloo {
            config.rloo_samples = samples;
        } else {
            config.gumbel_samples = samples;
        }
    }
    config
}

/// Trains (or continues, or only re-evaluates) one run; in report-only mode reads what
/// is there instead (None: nothing is).
fn run_one(
    config: VaeConfig,
    dir: PathBuf,
    data_dir: Option<&Path>,
    selection: Selection,
) -> Result<Option<Run>, ExperimentError> {
    if selection.report_only {
        match stored(&dir, &config) {
            Stored::Nothing => return Ok(None),
            Stored::Unfinished => {
                let summary = partial_summary(&config, &dir)?;
                return Ok(Some(Run {
                    summary,
                    dir,
                    finished: false,
                }));
            }
            Stored::Finished => {}
        }
    }
    let summary = train_vae(&resume_or_replace(config, &dir, data_dir)?)?;
    Ok(Some(Run {
        summary,
        dir,
        finished: true,
    }))
}

/// An unfinished run's result from its last finished epoch in `metrics.csv`.
fn partial_summary(config: &VaeConfig, dir: &Path) -> Result<VaeSummary, ExperimentError> {
    let metrics = RunMetrics::load(dir)?;
    let last = |name: &str| metrics.last(name);
    let rows = metrics
        .column("decoded_rows_per_batch")
        .map_or([f64::NAN; 2], |v| [v[0], v[v.len() - 1]]);
    Ok(VaeSummary {
        estimator: config.estimator.name().to_string(),
        layers: config.layers,
        epochs: last("epoch") as u64,
        learning_rate: config.learning_rate,
        batch_size: config.batch_size,
        seed: config.seed,
        train_neg_elbo: last("train_neg_elbo"),
        valid_neg_elbo: last("valid_neg_elbo"),
        test_neg_elbo: last("test_neg_elbo"),
        decoded_rows_per_batch: rows,
        wall_secs: total_wall_secs(dir),
        train_secs: f64::NAN,
        run_dir: dir.display().to_string(),
    })
}

/// Runs the budget's grid (or `selection`'s part of it), writes `runs/…`,
/// `curves.png`/`.svg` and `report.md` into `out`.
pub fn reproduce(
    budget: Budget,
    seeds: Option<u64>,
    epochs: Option<usize>,
    data_dir: Option<&Path>,
    out: &Path,
    quiet: bool,
    selection: Selection,
) -> Result<PathBuf, ExperimentError> {
    let mut protocol = protocol(budget);
    if let Some(epochs) = epochs {
        protocol.epochs = epochs;
    }
    if let Some(seeds) = seeds {
        protocol.seeds = seeds;
        protocol.spread_seeds = protocol.spread_seeds.max(seeds);
    }
    let in_budget: Vec<&Entry> = ENTRIES
        .iter()
        .filter(|e| {
            protocol
                .columns
                .is_none_or(|labels| labels.contains(&e.label))
        })
        .collect();
    let named = |e: &Entry, n: &String| *n == e.label || *n == slug(e.label);
    if let Some(names) = selection.columns
        && let Some(bad) = names
            .iter()
            .find(|n| !in_budget.iter().any(|e| named(e, n)))
    {
        let known: Vec<String> = in_budget.iter().map(|e| slug(e.label)).collect();
        return Err(ExperimentError::Config(format!(
            "no column `{bad}` in table2.1's {} budget; its columns: {}",
            budget.name(),
            known.join(", ")
        )));
    }
    let chosen = |e: &&&Entry| {
        selection
            .columns
            .is_none_or(|names| names.iter().any(|n| named(e, n)))
    };
    let epochs = protocol.epochs;
    let mut columns = Vec::new();
    for entry in in_budget.iter().filter(chosen) {
        let samples_at = |lr: f64, seed: u64| -> Result<usize, ExperimentError> {
            Ok(match entry.samples {
                Samples::Own => 1,
                Samples::Fixed(n) => n,
                Samples::MatchArsm => matched_samples(out, epochs, lr, seed)?,
            })
        };
        let run_at = |lr: f64, seed: u64| -> Result<Option<(Run, usize)>, ExperimentError> {
            let samples = match samples_at(lr, seed) {
                Ok(n) => n,
                // Report-only: a matched column without ARSM's finished run is absent.
                Err(_) if selection.report_only => return Ok(None),
                Err(e) => return Err(e),
            };
            let config = column_config(entry, epochs, lr, seed, samples);
            let run = run_one(
                config,
                run_path(out, entry.label, lr, seed),
                data_dir,
                selection,
            )?;
            if let (Some(run), false) = (&run, quiet) {
                eprintln!(
                    "{} lr {lr:e} seed {seed}: train {:.2} test {:.2} nats{}",
                    entry.label,
                    run.summary.train_neg_elbo,
                    run.summary.test_neg_elbo,
                    if run.finished {
                        String::new()
                    } else {
                        format!(" (epoch {} of {epochs})", run.summary.epochs)
                    }
                );
            }
            Ok(run.map(|r| (r, samples)))
        };
        let mut by_rate: Vec<(f64, Vec<(Run, usize)>)> = Vec::new();
        for &lr in &protocol.rates {
            let mut runs = Vec::new();
            for seed in 0..protocol.seeds {
                runs.extend(run_at(lr, seed)?);
            }
            if !runs.is_empty() {
                by_rate.push((lr, runs));
            }
        }
        // The learning rate with the best mean validation −ELBO (the paper's selection).
        let mean_valid = |runs: &[(Run, usize)]| {
            runs.iter()
                .map(|(r, _)| r.summary.valid_neg_elbo)
                .sum::<f64>()
                / runs.len() as f64
        };
        let validation: Vec<(f64, f64)> = by_rate
            .iter()
            .map(|(lr, runs)| (*lr, mean_valid(runs)))
            .collect();
        let Some((lr, mut runs)) = by_rate
            .into_iter()
            .zip(&validation)
            .min_by(|a, b| a.1.1.total_cmp(&b.1.1))
            .map(|(rate, _)| rate)
        else {
            continue;
        };
        if protocol.spread.contains(&entry.label) {
            for seed in protocol.seeds..protocol.spread_seeds {
                runs.extend(run_at(lr, seed)?);
            }
        }
        columns.push(Column {
            entry: **entry,
            samples: runs[0].1,
            runs: runs.into_iter().map(|(r, _)| r).collect(),
            validation,
        });
    }
    if columns.is_empty() {
        return Err(ExperimentError::Config(format!(
            "no runs of table2.1 in {}",
            out.join("runs").display()
        )));
    }
    // The runs' own training time (a continued run's earlier sessions included).
    let total = columns
        .iter()
        .flat_map(|c| c.runs.iter().map(|r| total_wall_secs(&r.dir)))
        .sum::<f64>();
    let mut along = Vec::new();
    for (col, run) in probed_runs(&columns) {
        along.push((col.entry.label.to_string(), variance_along(run, data_dir)?));
    }
    along.retain(|(_, rows)| !rows.is_empty());
    plot(&columns, &along, out)?;
    let report = report(&columns, &along, budget, &protocol, total)?;
    let path = out.join("report.md");
    write_atomic(&path, report.as_bytes())?;
    Ok(path)
}

/// Total training wall time of a run from `timing.csv`, summed over sessions (each
/// session's clock restarts at zero).
pub(crate) fn total_wall_secs(dir: &Path) -> f64 {
    wall_times(dir).last().copied().unwrap_or(0.0)
}

/// Cumulative wall seconds at each epoch's end from `timing.csv`, summed over sessions
/// (each session's clock restarts at zero).
fn wall_times(dir: &Path) -> Vec<f64> {
    crate::comparison::wall_clock(dir)
        .into_iter()
        .filter(|t| t.is_finite())
        .collect()
}

/// A run's test −ELBO after each epoch against three measures of what it has spent.
struct Curve {
    epochs: Vec<f64>,
    /// Decoder evaluations per training image so far (1 + unique pseudo vectors for
    /// ARSM, the samples for RLOO and Gumbel-Softmax, per pass over the data).
    decoder_evals: Vec<f64>,
    wall_secs: Vec<f64>,
    test: Vec<f64>,
}

impl Curve {
    fn load(run: &Run) -> Result<Self, ExperimentError> {
        let metrics = RunMetrics::load(&run.dir)?;
        let get = |name: &str| metrics.column(name).unwrap_or_default();
        let batch = run.summary.batch_size as f64;
        let mut spent = 0.0;
        let decoder_evals: Vec<f64> = get("decoded_rows_per_batch")
            .into_iter()
            .map(|rows| {
                spent += rows / batch;
                spent
            })
            .collect();
        // The epochs the run had when its summary was read (a run still training may
        // have gone on since), so that every part of the report reads the same state.
        let n = run.summary.epochs as usize;
        let upto = |mut v: Vec<f64>| {
            v.resize(n, f64::NAN);
            v
        };
        Ok(Self {
            epochs: upto(get("epoch")),
            decoder_evals: upto(decoder_evals),
            wall_secs: upto(wall_times(&run.dir)),
            test: upto(get("test_neg_elbo")),
        })
    }

    /// The measure named by `axis`.
    fn xs(&self, axis: Axis) -> &[f64] {
        match axis {
            Axis::Epochs => &self.epochs,
            Axis::DecoderEvals => &self.decoder_evals,
            Axis::WallSecs => &self.wall_secs,
        }
    }

    /// The test −ELBO after the last epoch that ended within `budget` (NaN if none did).
    fn test_within(&self, axis: Axis, budget: f64) -> f64 {
        self.xs(axis)
            .iter()
            .zip(&self.test)
            .take_while(|(x, _)| **x <= budget * (1.0 + 1e-9))
            .last()
            .map_or(f64::NAN, |(_, y)| *y)
    }
}

/// The measures of cost a pair of columns is compared at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Axis {
    Epochs,
    DecoderEvals,
    WallSecs,
}

impl Axis {
    const ALL: [Self; 3] = [Self::Epochs, Self::DecoderEvals, Self::WallSecs];

    fn name(self) -> &'static str {
        match self {
            Self::Epochs => "epochs",
            Self::DecoderEvals => "decoder evaluations per image",
            Self::WallSecs => "wall seconds",
        }
    }
}

/// The estimators probed at fixed parameters along training (RELAX needs its own
/// control variate; AR, ARS and REINFORCE trail far behind).
const PROBED: [VaeEstimator; 6] = [
    VaeEstimator::Arsm,
    VaeEstimator::StGumbelSoftmax,
    VaeEstimator::GumbelSoftmax,
    VaeEstimator::Rloo,
    VaeEstimator::Reinmax,
    VaeEstimator::GumbelRao,
];

/// Draws per estimator and snapshot for the variance along training.
const PROBE_DRAWS: usize = 50;

/// One run's fixed-parameter variance at each of its snapshots: (epoch, rows).
type VarianceAlong = Vec<(u64, Vec<VarianceRow>)>;

/// The fixed-parameter variance of [`PROBED`] at every snapshot of `run` (computed
/// once, then read from `variance_along.json` in the run directory).
fn variance_along(run: &Run, data_dir: Option<&Path>) -> Result<VarianceAlong, ExperimentError> {
    let cache = run.dir.join("variance_along.json");
    let mut snapshots = run_dir::snapshots(&run.dir);
    snapshots.retain(|(epoch, _)| *epoch <= run.summary.epochs);
    let mut known: VarianceAlong = std::fs::read_to_string(&cache)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let mut changed = false;
    for (epoch, path) in &snapshots {
        if known.iter().any(|(e, _)| e == epoch) {
            continue;
        }
        let (_, rows) = fixed_parameter_variance(
            &run.dir,
            Some(path),
            Some(&PROBED),
            PROBE_DRAWS,
            0,
            data_dir,
            |_| {},
        )?;
        known.push((*epoch, rows));
        changed = true;
    }
    known.retain(|(e, _)| snapshots.iter().any(|(s, _)| s == e));
    known.sort_by_key(|(e, _)| *e);
    if changed {
        let text = serde_json::to_string_pretty(&known)
            .map_err(|e| ExperimentError::Config(format!("variance_along.json: {e}")))?;
        write_atomic(&cache, text.as_bytes())?;
    }
    Ok(known)
}

/// The runs whose snapshots are probed: the first seed of ARSM and ST Gumbel-Softmax.
fn probed_runs(columns: &[Column]) -> impl Iterator<Item = (&Column, &Run)> {
    columns
        .iter()
        .filter(|c| c.entry.label == "ARSM" || c.entry.label == "ST Gumbel-S.")
        .map(|c| (c, &c.runs[0]))
}

fn plot(
    columns: &[Column],
    along: &[(String, VarianceAlong)],
    out: &Path,
) -> Result<(), ExperimentError> {
    let titles = [
        (
            "Fig 2.2: training −ELBO",
            "−ELBO (nats)",
            "epoch",
            "train_neg_elbo",
        ),
        (
            "Fig 2.2: test −ELBO",
            "−ELBO (nats)",
            "epoch",
            "test_neg_elbo",
        ),
        (
            "Fig A.5: test −ELBO vs time",
            "−ELBO (nats)",
            "wall seconds",
            "test_neg_elbo",
        ),
        (
            "test −ELBO vs decoder evaluations",
            "−ELBO (nats)",
            "decoder evaluations per image",
            "test_neg_elbo",
        ),
        (
            "Fig A.3: encoder gradient variance",
            "mean ln variance (moving)",
            "epoch",
            "encoder_grad_log_variance",
        ),
        (
            "Fig A.4b: entropy of q",
            "nats per variable",
            "epoch",
            "entropy",
        ),
        (
            "Fig A.4b: ARSM pseudo-action proportion",
            "proportion",
            "epoch",
            "pseudo_action_proportion",
        ),
    ];
    let mut panels = Vec::new();
    for (title, y_label, x_label, column) in titles {
        let mut series = Vec::new();
        for col in columns {
            let run = &col.runs[0];
            let metrics = RunMetrics::load(&run.dir)?;
            let mut points = Vec::new();
            if let (Some(mut epochs), Some(mut values)) =
                (metrics.column("epoch"), metrics.column(column))
            {
                let curve = Curve::load(run)?;
                epochs.truncate(curve.epochs.len());
                values.truncate(curve.epochs.len());
                let xs = match x_label {
                    "wall seconds" => curve.wall_secs,
                    "decoder evaluations per image" => curve.decoder_evals,
                    _ => epochs,
                };
                points = xs
                    .into_iter()
                    .zip(values)
                    .filter(|(x, y)| x.is_finite() && y.is_finite())
                    .collect();
            }
            // Every column keeps its slot (an empty one draws nothing): one colour per
            // column in every panel.
            series.push(Series {
                label: col.entry.label.to_string(),
                points,
                band: Vec::new(),
            });
        }
        panels.push(Panel {
            title: title.to_string(),
            y_label: y_label.to_string(),
            x_label: x_label.to_string(),
            // ARSM decodes tens of rows per image where ST-GS decodes one.
            log_x: x_label == "decoder evaluations per image",
            series,
            ..Default::default()
        });
    }
    // The fixed-parameter variance at each probed run's snapshots, one panel per run.
    for (label, rows) in along {
        let series = PROBED
            .iter()
            .map(|estimator| Series {
                label: estimator.name().to_string(),
                points: rows
                    .iter()
                    .filter_map(|(epoch, rows)| {
                        let row = rows.iter().find(|r| r.estimator == estimator.name())?;
                        Some((*epoch as f64, row.log_variance))
                    })
                    .collect(),
                band: Vec::new(),
            })
            .collect();
        panels.push(Panel {
            title: format!("variance at fixed parameters ({label} run)"),
            y_label: "mean ln variance per draw".to_string(),
            x_label: "epoch of the checkpoint".to_string(),
            log_x: true,
            series,
            markers: true,
            ..Default::default()
        });
    }
    let cols = 3;
    let rows = panels.len().div_ceil(cols);
    draw_grid(&out.join("curves.png"), rows, cols, &panels)?;
    draw_grid(&out.join("curves.svg"), rows, cols, &panels)
}

/// Mean and sample standard deviation (NaN for one value).
fn mean_sd(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let sd = if values.len() > 1 {
        (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        f64::NAN
    };
    (mean, sd)
}

fn with_spread((mean, sd): (f64, f64)) -> String {
    if mean.is_nan() {
        // No epoch within the budget: nothing to read.
        "—".to_string()
    } else if sd.is_nan() {
        format!("{mean:.1}")
    } else {
        format!("{mean:.1} ± {sd:.1}")
    }
}

/// The pairs the fair reading compares: every column against ARSM, and the two-layer
/// models against each other.
fn pairs(columns: &[Column]) -> Vec<(&Column, &Column)> {
    let find = |label: &str| columns.iter().find(|c| c.entry.label == label);
    let mut pairs = Vec::new();
    if let Some(arsm) = find("ARSM") {
        for c in columns {
            if c.entry.layers == 1 && c.entry.label != "ARSM" {
                pairs.push((arsm, c));
            }
        }
    }
    if let (Some(a), Some(b)) = (find("ARSM-2layer"), find("Gumbel-S.-2layer")) {
        pairs.push((a, b));
    }
    pairs
}

/// The fair-reading table: for each pair and each measure of cost, both columns' test
/// −ELBO at the smaller of their two totals (each seed's run read after the last epoch
/// within it; mean ± s.d. over seeds) and who leads.
fn fair_reading(columns: &[Column]) -> Result<String, ExperimentError> {
    let mut r = String::new();
    let _ = writeln!(
        r,
        "| pair (a vs b) | at equal | budget | a: test −ELBO | b: test −ELBO | lead |"
    );
    let _ = writeln!(r, "|---|---|---|---|---|---|");
    for (a, b) in pairs(columns) {
        let curves = |c: &Column| {
            c.runs
                .iter()
                .map(Curve::load)
                .collect::<Result<Vec<_>, _>>()
        };
        let (ca, cb) = (curves(a)?, curves(b)?);
        for axis in Axis::ALL {
            let total = |cs: &[Curve]| {
                cs.iter()
                    .map(|c| c.xs(axis).last().copied().unwrap_or(f64::NAN))
                    .fold(f64::INFINITY, f64::min)
            };
            let budget = total(&ca).min(total(&cb));
            if !budget.is_finite() {
                continue;
            }
            let at = |cs: &[Curve]| {
                let values: Vec<f64> = cs.iter().map(|c| c.test_within(axis, budget)).collect();
                mean_sd(&values)
            };
            let (va, vb) = (at(&ca), at(&cb));
            let lead = if va.0.is_nan() || vb.0.is_nan() {
                format!(
                    "{} had not finished an epoch",
                    if va.0.is_nan() {
                        a.entry.label
                    } else {
                        b.entry.label
                    }
                )
            } else {
                let (winner, margin) = if va.0 < vb.0 {
                    (a.entry.label, vb.0 - va.0)
                } else {
                    (b.entry.label, va.0 - vb.0)
                };
                let spread = [va.1, vb.1]
                    .into_iter()
                    .filter(|s| !s.is_nan())
                    .sum::<f64>();
                let clear = if va.1.is_nan() && vb.1.is_nan() {
                    " (one seed each)"
                } else if margin > spread {
                    ", beyond the seeds' spread"
                } else {
                    ", within the seeds' spread"
                };
                format!("{winner} by {margin:.1}{clear}")
            };
            let budget_text = match axis {
                Axis::Epochs => format!("{budget:.0}"),
                Axis::DecoderEvals => format!("{budget:.0}"),
                Axis::WallSecs => format!("{budget:.0} s"),
            };
            let _ = writeln!(
                r,
                "| {} vs {} | {} | {budget_text} | {} | {} | {lead} |",
                a.entry.label,
                b.entry.label,
                axis.name(),
                with_spread(va),
                with_spread(vb),
            );
        }
    }
    Ok(r)
}

fn report(
    columns: &[Column],
    along: &[(String, VarianceAlong)],
    budget: Budget,
    protocol: &Protocol,
    total_secs: f64,
) -> Result<String, ExperimentError> {
    let epochs = protocol.epochs;
    let mut r = String::new();
    let _ = writeln!(r, "# Table 2.1: categorical VAEs on binarised MNIST\n");
    let _ = writeln!(
        r,
        "Budget `{}`: {epochs} epochs, learning rate from {:?} chosen on validation (mean over \
         {} seed(s)){}; K = 20 variables × C = 10 categories, batch 200, Adam. The dissertation \
         trained 1,000 epochs. Every −ELBO is the single-sample estimate averaged over the split \
         (nats); train and test after the last epoch. The runs took {:.1} min in all on this \
         machine (2 cores; each run's time from its timing.csv).\n",
        budget.name(),
        protocol.rates,
        protocol.seeds,
        if protocol.spread.is_empty() {
            String::new()
        } else {
            format!(
                ", then {} seeds at the selected rate for {}",
                protocol.spread_seeds,
                protocol.spread.join(" and ")
            )
        },
        total_secs / 60.0
    );
    let _ = writeln!(
        r,
        "| estimator | samples / point | train (ours) | test (ours) | seeds | train (dissertation) | test (dissertation) | lr | epochs | decoder evaluations per point | wall s | validation −ELBO by lr |"
    );
    let _ = writeln!(r, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut unfinished = false;
    for col in columns {
        let (paper_train, paper_test) = col
            .entry
            .paper
            .map_or(("—".to_string(), "—".to_string()), |(a, b)| {
                (format!("{a:.1}"), format!("{b:.1}"))
            });
        let values = |f: fn(&VaeSummary) -> f64| -> Vec<f64> {
            col.runs.iter().map(|r| f(&r.summary)).collect()
        };
        // Decoder evaluations per data point: mean over the runs' epochs.
        let evals: Vec<f64> = col
            .runs
            .iter()
            .filter_map(|run| {
                let curve = Curve::load(run).ok()?;
                Some(curve.decoder_evals.last()? / curve.epochs.len() as f64)
            })
            .collect();
        let done: Vec<String> = col
            .runs
            .iter()
            .map(|run| {
                if run.finished {
                    run.summary.epochs.to_string()
                } else {
                    unfinished = true;
                    format!("{}*", run.summary.epochs)
                }
            })
            .collect();
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {} | {paper_train} | {paper_test} | {:e} | {} | {:.1} | {:.0} | {} |",
            col.entry.label,
            if col.entry.samples == Samples::Own {
                "own".to_string()
            } else {
                col.samples.to_string()
            },
            with_spread(mean_sd(&values(|s| s.train_neg_elbo))),
            with_spread(mean_sd(&values(|s| s.test_neg_elbo))),
            col.runs.len(),
            col.runs[0].summary.learning_rate,
            done.join(", "),
            mean_sd(&evals).0,
            col.runs
                .iter()
                .map(|r| total_wall_secs(&r.dir))
                .sum::<f64>()
                / col.runs.len() as f64,
            col.validation
                .iter()
                .map(|(lr, v)| format!("{lr:e}: {v:.1}"))
                .collect::<Vec<_>>()
                .join("; "),
        );
    }
    if unfinished {
        let _ = writeln!(
            r,
            "\n\\* unfinished: the run's −ELBOs after the epochs it had finished when this report \
             was written (`--report-only`); `probrl reproduce table2.1` continues it from its \
             checkpoint."
        );
    }
    let untried: Vec<&str> = columns
        .iter()
        .filter(|c| c.validation.len() < protocol.rates.len())
        .map(|c| c.entry.label)
        .collect();
    if !untried.is_empty() {
        let _ = writeln!(
            r,
            "\nNot every learning rate has a run yet for {}: their rate is the best of those \
             run (the last column lists them), not yet the protocol's selection.",
            untried.join(", ")
        );
    }
    let _ = writeln!(
        r,
        "\nSamples per point: RLOO's draws or Gumbel-Softmax's relaxed samples (gradients \
         averaged); the ×n columns take n = ARSM's mean decoder evaluations per point over its \
         run at the same learning rate and seed (equal decoder evaluations per step; they still \
         cost more wall time, since every sample is also back-propagated through the decoder, \
         where ARSM back-propagates only the true sample). ×25 is §2.4.2's Gumbel-Softmax \"with \
         25 Monte Carlo samples, making it run as fast as the provided ARSM code\" (the \
         dissertation: ARSM 94.6 / 100.6 against it 102.5 / 103.6 at equal time)."
    );
    // Does our ranking by test −ELBO agree with the dissertation's?
    let ranked: Vec<(&str, f64, f64)> = columns
        .iter()
        .filter_map(|c| {
            c.entry
                .paper
                .map(|(_, t)| (c.entry.label, c.mean(|s| s.test_neg_elbo), t))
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
            "Ordered by test −ELBO, every pair of estimators with a dissertation entry is in the \
             dissertation's order."
        );
    } else {
        let _ = writeln!(
            r,
            "Pairs ordered differently from the dissertation by test −ELBO: {}. \
             With far fewer epochs than the paper's 1,000, slowly converging estimators (and \
             those whose ranking in the paper comes from late training) can still be behind; \
             see the curves and the fair reading below.",
            swapped.join("; ")
        );
    }
    let _ = writeln!(
        r,
        "\n## Fair reading\n\nEach pair at equal epochs, at equal decoder evaluations (per \
         training image, cumulative) and at equal wall time: the budget is the smaller of the \
         two columns' totals, each run read after its last epoch within it (mean ± s.d. over \
         seeds where a column has several). A lead is called beyond the spread when the \
         margin exceeds the sum of the two standard deviations. Wall time is each run's own \
         timing.csv: runs that shared the machine with other work measure slower, so read it \
         where the runs were timed alike.\n"
    );
    r.push_str(&fair_reading(columns)?);
    if !along.is_empty() {
        let _ = writeln!(
            r,
            "\n## Gradient variance at fixed parameters\n\nAt the checkpoints kept along \
             training (epochs 1, 2, 5, 10, 20, 50, 100, …), one fixed batch of 200 training \
             images, {PROBE_DRAWS} draws per estimator from independent streams: ln of the \
             per-draw encoder-gradient variance averaged over the parameters (`probrl \
             vae-variance RUN_DIR --epoch E` gives the same rows). Unlike Fig A.3's moving \
             average, this holds the parameters still.\n"
        );
        for (label, rows) in along {
            let names: Vec<&str> = PROBED.iter().map(|e| e.name()).collect();
            let _ = writeln!(r, "At {label}'s checkpoints:\n");
            let _ = writeln!(r, "| epoch | {} |", names.join(" | "));
            let _ = writeln!(r, "|---|{}", "---|".repeat(names.len()));
            for (epoch, rows) in rows {
                let cells: Vec<String> = names
                    .iter()
                    .map(|n| {
                        rows.iter()
                            .find(|r| r.estimator == *n)
                            .map_or("—".into(), |r| format!("{:.2}", r.log_variance))
                    })
                    .collect();
                let _ = writeln!(r, "| {epoch} | {} |", cells.join(" | "));
            }
            let _ = writeln!(r);
        }
        r.push_str(&orderings_agree(columns, along));
    }
    let _ = writeln!(
        r,
        "\n## Curves\n\n![curves](curves.png)\n\nTraining −ELBO is the mean over the epoch's \
         batches as trained; test −ELBO is evaluated after each epoch. The moving gradient \
         variance is the mean over encoder parameters of the variance from moving first and \
         second moments (decay 0.999), read at each epoch's end. Decoder evaluations count the \
         true samples plus ARSM's unique pseudo vectors (forward passes; RLOO and Gumbel-Softmax \
         with n samples decode n per point), on a log10 axis since they differ by tens; the \
         last panels give the fixed-parameter variance of the section above against the \
         checkpoint's epoch (log10), one panel per probed run.\n\nRun directories (metrics.csv, timing.csv, \
         TensorBoard events, the checkpoint and the snapshots along training) are under \
         `runs/`."
    );
    Ok(r)
}

/// Whether ARSM and ST Gumbel-Softmax are ordered alike by the moving-average variance
/// (each column's own run at its last epoch) and by the fixed-parameter variance (at the
/// probed runs' last snapshots).
fn orderings_agree(columns: &[Column], along: &[(String, VarianceAlong)]) -> String {
    let moving = |label: &str| -> Option<f64> {
        let run = &columns.iter().find(|c| c.entry.label == label)?.runs[0];
        let values = RunMetrics::load(&run.dir)
            .ok()?
            .column("encoder_grad_log_variance")?;
        values
            .get((run.summary.epochs as usize).checked_sub(1)?)
            .copied()
    };
    let (Some(m_arsm), Some(m_st)) = (moving("ARSM"), moving("ST Gumbel-S.")) else {
        return String::new();
    };
    let mut r = format!(
        "Moving-average variance at the last epoch (each estimator at its own parameters): \
         ARSM {m_arsm:.2}, ST Gumbel-S. {m_st:.2}. "
    );
    for (label, rows) in along {
        let Some((epoch, last)) = rows.last() else {
            continue;
        };
        let get = |e: VaeEstimator| last.iter().find(|r| r.estimator == e.name());
        if let (Some(a), Some(s)) = (get(VaeEstimator::Arsm), get(VaeEstimator::StGumbelSoftmax)) {
            let agree = (a.log_variance - s.log_variance).signum() == (m_arsm - m_st).signum();
            let _ = write!(
                r,
                "At {label}'s epoch-{epoch} checkpoint: ARSM {:.2}, ST Gumbel-S. {:.2} — {}. ",
                a.log_variance,
                s.log_variance,
                if agree {
                    "the same order"
                } else {
                    "the opposite order: the moving average measures each estimator along its \
                     own trajectory, where the parameters (and so the posterior's entropy, which \
                     sets ARSM's number of pseudo actions) differ; at equal parameters the \
                     fixed-parameter numbers are the comparison"
                }
            );
        }
    }
    r.push('\n');
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vae::VaeOptions;

    fn mnist_dir() -> PathBuf {
        std::env::var_os("PROBRL_DATA_DIR").map_or_else(
            || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/mnist"),
            PathBuf::from,
        )
    }

    /// A small, real run of `entry` (narrow networks, 300 images) in its grid place.
    fn tiny_run(
        out: &Path,
        entry: &Entry,
        lr: f64,
        seed: u64,
        epochs: usize,
        trained: usize,
    ) -> VaeConfig {
        let mut config = column_config(entry, epochs, lr, seed, 1);
        config.hidden = vec![32, 16];
        config.batch_size = 100;
        let mut partial = config.clone();
        partial.epochs = trained;
        train_vae(&VaeOptions {
            config: partial,
            data_dir: Some(mnist_dir()),
            out: run_path(out, entry.label, lr, seed),
            resume: false,
            quiet: true,
            subset: Some(300),
        })
        .unwrap();
        config
    }

    fn entry_of(label: &str) -> Entry {
        *ENTRIES.iter().find(|e| e.label == label).unwrap()
    }

    #[test]
    fn every_budget_names_known_columns_with_unique_run_names() {
        for budget in [Budget::Quick, Budget::Medium, Budget::Paper] {
            let p = protocol(budget);
            for label in p.columns.unwrap_or_default().iter().chain(p.spread) {
                assert!(ENTRIES.iter().any(|e| e.label == *label), "{label}");
            }
        }
        // Columns run in ENTRIES' order: those matched to ARSM come after it, so that its
        // run exists when they are configured.
        let arsm = ENTRIES.iter().position(|e| e.label == "ARSM").unwrap();
        for (i, entry) in ENTRIES.iter().enumerate() {
            if entry.samples == Samples::MatchArsm {
                assert!(i > arsm, "{} before ARSM", entry.label);
            }
        }
        let mut slugs: Vec<String> = ENTRIES.iter().map(|e| slug(e.label)).collect();
        assert_eq!(slug("ST Gumbel-S. ×25"), "st-gumbel-s-25");
        assert_eq!(slug("Gumbel-S.-2layer"), "gumbel-s-2layer");
        slugs.sort();
        slugs.dedup();
        assert_eq!(slugs.len(), ENTRIES.len());
        for entry in ENTRIES {
            column_config(&entry, 1, 5e-4, 0, 3).check().unwrap();
        }
    }

    #[test]
    fn matched_samples_read_arsm_runs_and_report_only_reads_partial_runs() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path();
        // Without ARSM's run the equal-cost columns cannot be configured.
        let err = matched_samples(out, 2, 5e-4, 0).unwrap_err().to_string();
        assert!(err.contains("run the ARSM column first"), "{err}");
        let arsm = tiny_run(out, &entry_of("ARSM"), 5e-4, 0, 2, 2);
        // Still unfinished for a 3-epoch protocol: refused.
        assert!(matched_samples(out, 3, 5e-4, 0).is_err());
        let n = matched_samples(out, 2, 5e-4, 0).unwrap();
        let rows = RunMetrics::load(&run_path(out, "ARSM", 5e-4, 0))
            .unwrap()
            .column("decoded_rows_per_batch")
            .unwrap();
        let per_point = rows.iter().sum::<f64>() / rows.len() as f64 / arsm.batch_size as f64;
        assert!(
            n > 2 && (n as f64 - per_point).abs() <= 0.5,
            "{n} vs {per_point}"
        );
        let st = entry_of("ST Gumbel-S. ×n");
        assert_eq!(column_config(&st, 2, 5e-4, 0, n).gumbel_samples, n);
        assert_eq!(
            column_config(&entry_of("RLOO ×n"), 2, 5e-4, 0, n).rloo_samples,
            n
        );

        // Report-only: a missing run is absent, an unfinished one reports its last epoch.
        let report_only = Selection {
            columns: None,
            report_only: true,
        };
        let data = mnist_dir();
        let gs = entry_of("ST Gumbel-S.");
        let missing = {
            let mut c = column_config(&gs, 2, 1e-4, 0, 1);
            c.hidden = vec![32, 16];
            c.batch_size = 100;
            c
        };
        let dir = run_path(out, gs.label, 1e-4, 0);
        assert!(
            run_one(missing, dir, Some(&data), report_only)
                .unwrap()
                .is_none()
        );
        let partial = tiny_run(out, &gs, 5e-4, 0, 2, 1);
        let run = run_one(
            partial,
            run_path(out, gs.label, 5e-4, 0),
            Some(&data),
            report_only,
        )
        .unwrap()
        .unwrap();
        assert!(!run.finished);
        assert_eq!(run.summary.epochs, 1);
        let last_test = RunMetrics::load(&run.dir)
            .unwrap()
            .column("test_neg_elbo")
            .unwrap()[0];
        assert_eq!(run.summary.test_neg_elbo, last_test);
    }

    #[test]
    fn the_fair_reading_compares_at_equal_epochs_evaluations_and_time() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path();
        let mut columns = Vec::new();
        for label in ["ARSM", "ST Gumbel-S."] {
            let entry = entry_of(label);
            let config = tiny_run(out, &entry, 5e-4, 0, 2, 2);
            let dir = run_path(out, label, 5e-4, 0);
            let summary = partial_summary(&config, &dir).unwrap();
            columns.push(Column {
                entry,
                samples: 1,
                runs: vec![Run {
                    summary,
                    dir,
                    finished: true,
                }],
                validation: Vec::new(),
            });
        }
        let curves: Vec<Curve> = columns
            .iter()
            .map(|c| Curve::load(&c.runs[0]).unwrap())
            .collect();
        // ARSM decodes many rows per image, ST-GS one per epoch.
        assert_eq!(curves[1].decoder_evals, [1.0, 2.0]);
        assert!(curves[0].decoder_evals[0] > 2.0);
        // At ST-GS's total of 2 evaluations per image ARSM has not finished an epoch.
        assert!(curves[0].test_within(Axis::DecoderEvals, 2.0).is_nan());
        assert_eq!(curves[1].test_within(Axis::Epochs, 1.0), curves[1].test[0]);
        let table = fair_reading(&columns).unwrap();
        assert!(
            table.contains("| ARSM vs ST Gumbel-S. | epochs | 2 |"),
            "{table}"
        );
        assert!(table.contains("ARSM had not finished an epoch"), "{table}");
        assert!(!table.contains("NaN"), "{table}");
        assert!(table.contains("wall seconds"), "{table}");

        // The variance along training at the runs' snapshots (epochs 1 and 2), cached.
        let along = variance_along(&columns[0].runs[0], Some(&mnist_dir())).unwrap();
        assert_eq!(along.iter().map(|(e, _)| *e).collect::<Vec<_>>(), [1, 2]);
        assert_eq!(along[0].1.len(), PROBED.len());
        assert!(columns[0].runs[0].dir.join("variance_along.json").exists());
        let again = variance_along(&columns[0].runs[0], None).unwrap();
        assert_eq!(
            format!("{along:?}"),
            format!("{again:?}"),
            "read from the cache"
        );
        let report = report(
            &columns,
            &[("ARSM".to_string(), along)],
            Budget::Medium,
            &protocol(Budget::Medium),
            1.0,
        )
        .unwrap();
        assert!(report.contains("## Fair reading"));
        assert!(report.contains("At ARSM's checkpoints"));
        assert!(report.contains("Moving-average variance at the last epoch"));
    }
}
