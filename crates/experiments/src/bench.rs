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
    /// Toy iterations from φ = 0 timed with both paths.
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
        let f: Vec<f64> = s
            .actions()
            .pseudo_actions()
            .map(|a| rewards[a[0]])
            .collect();
        (
            s.gradient(rewards[s.actions().true_action()[0]], &f)?,
            f.len(),
        )
    };
    for (l, g) in logits.iter_mut().zip(&gradient) {
        *l += g;
    }
    Ok(pseudo)
}

/// Runs toy iterations from φ = 0: a fixed count when `iters` is given, else as many as
/// fit in `secs` (at least 3). Returns (iterations, seconds per iteration, mean unique
/// pseudo actions per iteration).
fn time_toy(
    c: usize,
    naive: bool,
    iters: Option<usize>,
    secs: f64,
    seed: u64,
) -> Result<(usize, f64, f64), ExperimentError> {
    let rewards = crate::toy::ToyConfig {
        categories: c,
        r: c as f64,
        ..crate::toy::ToyConfig::default()
    }
    .rewards();
    let mut logits = vec![0.0; c];
    let mut rng = Rng::new(seed);
    let start = Instant::now();
    let (mut done, mut pseudo) = (0usize, 0usize);
    loop {
        let more = match iters {
            Some(n) => done < n,
            None => done < 3 || (start.elapsed().as_secs_f64() < secs && done < 1_000_000),
        };
        if !more {
            break;
        }
        pseudo += toy_step(&mut logits, &rewards, naive, &mut rng)?;
        done += 1;
    }
    Ok((
        done,
        start.elapsed().as_secs_f64() / done as f64,
        pseudo as f64 / done as f64,
    ))
}

/// Times the fast path over exactly `iters` iterations from φ = 0 (the same trajectory
/// prefix as the naive path), repeated until `secs` have passed; the best repeat counts.
fn time_fast(c: usize, iters: usize, secs: f64, seed: u64) -> Result<(f64, f64), ExperimentError> {
    let start = Instant::now();
    let mut best = f64::INFINITY;
    let mut pseudo = 0.0;
    while best.is_infinite() || start.elapsed().as_secs_f64() < secs {
        let (_, per_iter, p) = time_toy(c, false, Some(iters), secs, seed)?;
        best = best.min(per_iter);
        pseudo = p;
    }
    Ok((best, pseudo))
}

/// Runs the benchmark: for each C the naive path runs as many toy iterations as fit in
/// the budget, then the fast path is timed over the same iterations.
pub fn run(config: &BenchConfig) -> Result<Vec<BenchRow>, ExperimentError> {
    if config.categories.iter().any(|&c| c < 2) {
        return Err(ExperimentError::Config("every C must be at least 2".into()));
    }
    config
        .categories
        .iter()
        .map(|&c| {
            let naive = if c <= config.naive_max_categories {
                Some(time_toy(c, true, None, config.secs, config.seed)?)
            } else {
                None
            };
            let iters = match naive {
                Some((n, _, _)) => n,
                None => time_toy(c, false, None, config.secs, config.seed)?.0,
            };
            let (fast, pseudo) = time_fast(c, iters, config.secs, config.seed)?;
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
        "| C | toy iterations timed | ARSM (fast) s/iter | naive O(C²) s/iter | speedup | unique pseudo actions/iter |\n|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {:.3e} | {} | {} | {:.1} |\n",
            r.categories,
            r.iters,
            r.arsm_secs_per_iter,
            r.naive_secs_per_iter
                .map_or("skipped".into(), |v| format!("{v:.3e}")),
            r.speedup.map_or("–".into(), |v| format!("{v:.1}×")),
            r.mean_pseudo_actions
        ));
    }
    s
}
