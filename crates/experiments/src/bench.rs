//! The swap-step benchmark of issue 2: seconds per exact ARSM toy iteration, the
//! sub-quadratic path against the naive O(C²) App. A.2 computation, in the same run.

use std::time::Instant;

use probrl_estimators::reference::arsm_gradient_dense;
use probrl_estimators::{ArsmSample, DirichletNoise, Rng};
use serde::Serialize;

use crate::ExperimentError;

/// One row of the benchmark table.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    /// Categories C.
    pub categories: usize,
    /// Toy iterations timed with the fast path.
    pub iters: usize,
    /// Seconds per iteration, fast path.
    pub arsm_secs_per_iter: f64,
    /// Toy iterations timed with the naive path (0 if skipped).
    pub naive_iters: usize,
    /// Seconds per iteration, naive O(C²) path (`None` if skipped).
    pub naive_secs_per_iter: Option<f64>,
    /// naive / fast.
    pub speedup: Option<f64>,
    /// Mean unique pseudo actions per iteration (fast path).
    pub mean_pseudo_actions: f64,
}

/// Benchmark settings.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// The C values to time.
    pub categories: Vec<usize>,
    /// Wall-time budget per measurement, seconds (at least 3 iterations run).
    pub secs: f64,
    /// The naive path is skipped above this C.
    pub naive_max_categories: usize,
    /// Seed.
    pub seed: u64,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            categories: vec![30, 1_000, 10_000, 100_000],
            secs: 1.0,
            naive_max_categories: 100_000,
            seed: 0,
        }
    }
}

/// One toy step (R = C, learning rate 1): sample, gradient, update. Returns the
/// number of unique pseudo actions.
fn toy_step(
    logits: &mut [f64],
    rewards: &[f64],
    naive: bool,
    rng: &mut Rng,
) -> Result<usize, ExperimentError> {
    let c = logits.len();
    let (gradient, pseudo) = if naive {
        let noise = DirichletNoise::draw(1, c, rng);
        (arsm_gradient_dense(logits, &noise, |a| rewards[a]), 0)
    } else {
        let s = ArsmSample::draw(logits, c, rng)?;
        let f: Vec<f64> = s.pseudo_actions().map(|a| rewards[a[0]]).collect();
        (s.gradient(rewards[s.true_action()[0]], &f)?, f.len())
    };
    for (l, g) in logits.iter_mut().zip(&gradient) {
        *l += g;
    }
    Ok(pseudo)
}

fn time_toy(
    c: usize,
    naive: bool,
    secs: f64,
    seed: u64,
) -> Result<(usize, f64, f64), ExperimentError> {
    let rewards: Vec<f64> = (1..=c).map(|z| 0.5 + z as f64 / (c * c) as f64).collect();
    let mut logits = vec![0.0; c];
    let mut rng = Rng::new(seed);
    let start = Instant::now();
    let (mut iters, mut pseudo) = (0usize, 0usize);
    while iters < 3 || (start.elapsed().as_secs_f64() < secs && iters < 1_000_000) {
        pseudo += toy_step(&mut logits, &rewards, naive, &mut rng)?;
        iters += 1;
    }
    Ok((
        iters,
        start.elapsed().as_secs_f64() / iters as f64,
        pseudo as f64 / iters as f64,
    ))
}

/// Runs the benchmark.
pub fn run(config: &BenchConfig) -> Result<Vec<BenchRow>, ExperimentError> {
    if config.categories.iter().any(|&c| c < 2) {
        return Err(ExperimentError::Config("every C must be at least 2".into()));
    }
    config
        .categories
        .iter()
        .map(|&c| {
            let (iters, fast, pseudo) = time_toy(c, false, config.secs, config.seed)?;
            let naive = if c <= config.naive_max_categories {
                // The naive path at C = 100,000 takes seconds per iteration: 3 iterations.
                Some(time_toy(c, true, config.secs, config.seed)?)
            } else {
                None
            };
            Ok(BenchRow {
                categories: c,
                iters,
                arsm_secs_per_iter: fast,
                naive_iters: naive.map_or(0, |n| n.0),
                naive_secs_per_iter: naive.map(|n| n.1),
                speedup: naive.map(|n| n.1 / fast),
                mean_pseudo_actions: pseudo,
            })
        })
        .collect()
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[BenchRow]) -> String {
    let mut s = String::from(
        "| C | ARSM (fast) s/iter | naive O(C²) s/iter | speedup | unique pseudo actions/iter |\n|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {:.3e} ({} iters) | {} | {} | {:.1} |\n",
            r.categories,
            r.arsm_secs_per_iter,
            r.iters,
            r.naive_secs_per_iter.map_or("skipped".into(), |v| format!(
                "{v:.3e} ({} iters)",
                r.naive_iters
            )),
            r.speedup.map_or("–".into(), |v| format!("{v:.0}×")),
            r.mean_pseudo_actions
        ));
    }
    s
}
