//! Fig 3.5 (§3.4.4): a discrete (CARSM) and a Gaussian (A2C) policy's action
//! distribution at one Reacher state over training.
//!
//! Each run trains in segments — to 1/8, 2/8, …, 8/8 of the budget, each resumed from
//! the last checkpoint, which equals one uninterrupted run — and after every segment
//! the policy in the checkpoint is evaluated at the fixed state (the environment's
//! reset with seed 0): the discrete policy's probability of every joint action of the
//! K = 2 dimensions (C × C bins, the product of the per-dimension probabilities), the
//! Gaussian's probability of the same C × C cells of [−1, 1]² (its mass over each cell;
//! the clipped tails go to the border cells, as the environment clips).

use std::path::{Path, PathBuf};

use probrl_agents::Progress;
use probrl_agents::a2c::A2cConfig;
use probrl_agents::a2c::A2cGaussian;
use probrl_agents::algo_config;
use probrl_agents::carsm::{Carsm, CarsmConfig};
use probrl_agents::episodic::EnvShape;
use probrl_agents::registry::{RunRequest, run};
use probrl_envs::make;
use probrl_run::Checkpoint;
use probrl_run::run_dir::{CHECKPOINT, CONFIG};

use crate::ch3::{A2C_CH3, CARSM_CH3, COMMON, overrides};
use crate::fig23::Budget;
use crate::plot::{self, Heatmap};
use crate::{ExperimentError, remove_run_dir, write_atomic};

/// Snapshots per run.
pub const SNAPSHOTS: u64 = 8;

/// A policy's probabilities of the C × C cells at each snapshot.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Evolution {
    /// "discrete (CARSM)" or "Gaussian (A2C)".
    pub label: String,
    /// Environment steps at each snapshot.
    pub steps: Vec<u64>,
    /// Per snapshot, C × C probabilities (row: dimension 1's bin, column: dimension 0's).
    pub cells: Vec<Vec<f64>>,
    /// Per snapshot, the most likely cell's probability.
    pub peak: Vec<f64>,
}

fn normal_cdf(x: f64) -> f64 {
    0.5 * crate::fig31::erfc(-x / std::f64::consts::SQRT_2)
}

/// The Gaussian N(μ, σ²)'s mass nearest each of the `c` bin values of [−1, 1]
/// (DiscretizeActions' {−1, …, 1}): the cell between the midpoints to its neighbours,
/// the tails in the border cells (the environment clips).
fn cell_masses(mu: f64, sigma: f64, c: usize) -> Vec<f64> {
    let cdf = |x: f64| normal_cdf((x - mu) / sigma);
    // Midpoint between bins i and i + 1.
    let edge = |i: usize| -1.0 + 2.0 * (i as f64 + 0.5) / (c - 1) as f64;
    (0..c)
        .map(|i| {
            let lo = if i == 0 { 0.0 } else { cdf(edge(i - 1)) };
            let hi = if i + 1 == c { 1.0 } else { cdf(edge(i)) };
            hi - lo
        })
        .collect()
}

/// Trains `algo` on `env` in [`SNAPSHOTS`] resumed segments of `steps / SNAPSHOTS`
/// and returns the policy's cell probabilities at `state` after each.
#[allow(clippy::too_many_arguments)]
fn evolve(
    label: &str,
    algo: &str,
    overrides: &[String],
    env: &str,
    state: &[f64],
    steps: u64,
    categories: usize,
    dir: &Path,
    quiet: bool,
) -> Result<Evolution, ExperimentError> {
    remove_run_dir(dir)?;
    let shape = {
        let e = make(env).map_err(probrl_agents::TrainError::from)?;
        EnvShape {
            obs_dim: e.observation_space().flat_dim(),
            action_space: e.action_space().clone(),
        }
    };
    if shape.action_space.flat_dim() != 2 {
        return Err(ExperimentError::Config(format!(
            "fig3.5 draws two action dimensions; {env} has {}",
            shape.action_space.flat_dim()
        )));
    }
    let mut evolution = Evolution {
        label: label.into(),
        steps: Vec::new(),
        cells: Vec::new(),
        peak: Vec::new(),
    };
    for k in 1..=SNAPSHOTS {
        let total = steps * k / SNAPSHOTS;
        run(&RunRequest {
            algo: algo.into(),
            env_id: env.into(),
            config_text: None,
            overrides: overrides.to_vec(),
            seed: 0,
            out: dir.to_path_buf(),
            max_wall_secs: None,
            total_steps: Some(total),
            episodes: None,
            stop_when_solved: false,
            resume: k > 1,
            progress: Progress::Quiet,
            device: "cpu".into(),
            video_every: None,
        })
        .map_err(|e| ExperimentError::Config(format!("{label} on {env}: {e}")))?;
        let ckpt = Checkpoint::load(&dir.join(CHECKPOINT))?;
        let config_text =
            std::fs::read_to_string(dir.join(CONFIG)).map_err(|source| ExperimentError::Io {
                path: dir.join(CONFIG).display().to_string(),
                source,
            })?;
        let cells = if algo == "carsm" {
            let config: CarsmConfig = algo_config::parse(&config_text, &[])?;
            let mut agent = Carsm::new(&config, &shape, 0)?;
            probrl_agents::checkpoint::load(&mut agent, "", &ckpt)?;
            let p = agent.action_probabilities(state)?;
            let c = config.categories;
            (0..c * c)
                .map(|i| p[i % c] * p[c + i / c])
                .collect::<Vec<f64>>()
        } else {
            let config: A2cConfig = algo_config::parse(&config_text, &[])?;
            let Some((low, high)) = (match &shape.action_space {
                probrl_envs::Space::Box { low, high, .. } => Some((low.clone(), high.clone())),
                _ => None,
            }) else {
                return Err(ExperimentError::Config(format!("{env} has no Box actions")));
            };
            let mut agent = A2cGaussian::new(&config, shape.obs_dim, (low, high), 0);
            probrl_agents::checkpoint::load(&mut agent, "", &ckpt)?;
            let mean = agent.mean(state)?;
            let sd: Vec<f64> = agent.log_std().iter().map(|&l| (l as f64).exp()).collect();
            let (m0, m1) = (
                cell_masses(mean[0], sd[0], categories),
                cell_masses(mean[1], sd[1], categories),
            );
            (0..categories * categories)
                .map(|i| m0[i % categories] * m1[i / categories])
                .collect()
        };
        if !quiet {
            eprintln!("fig3.5 {label}: {total} steps");
        }
        evolution
            .peak
            .push(cells.iter().copied().fold(0.0, f64::max));
        evolution.cells.push(cells);
        evolution.steps.push(total);
    }
    Ok(evolution)
}

/// Runs Fig 3.5 on `env` (Reacher-v5 in the dissertation); writes `fig3.5.png` and
/// `report.md` under `out`.
pub fn reproduce(
    budget: Budget,
    env: &str,
    out: &Path,
    quiet: bool,
) -> Result<(PathBuf, Vec<Evolution>), ExperimentError> {
    let steps = match budget {
        Budget::Quick => 100_000,
        Budget::Medium | Budget::Paper => 1_000_000,
    };
    let categories = 11;
    let state = {
        let mut e = make(env).map_err(probrl_agents::TrainError::from)?;
        e.reset(Some(0))
            .map_err(probrl_agents::TrainError::from)?
            .0
            .to_vec()
    };
    // Ch. 3's settings, as Fig 3.3's arms use them.
    let a2c = overrides(&[COMMON, A2C_CH3]);
    let carsm = overrides(&[COMMON, CARSM_CH3, &["categories=11"]]);
    let runs = out.join("runs");
    let evolutions = vec![
        evolve(
            "discrete (CARSM)",
            "carsm",
            &carsm,
            env,
            &state,
            steps,
            categories,
            &runs.join("carsm"),
            quiet,
        )?,
        evolve(
            "Gaussian (A2C)",
            "a2c",
            &a2c,
            env,
            &state,
            steps,
            categories,
            &runs.join("a2c"),
            quiet,
        )?,
    ];
    let mut maps = Vec::new();
    for e in &evolutions {
        for (cells, step) in e.cells.iter().zip(&e.steps) {
            maps.push(Heatmap {
                title: format!("{}, {} steps", e.label, step),
                x_label: "action 0".into(),
                y_label: "action 1".into(),
                x_range: (-1.0, 1.0),
                y_range: (-1.0, 1.0),
                values: cells.chunks(categories).map(<[f64]>::to_vec).collect(),
            });
        }
    }
    plot::draw_heatmaps(&out.join("fig3.5.png"), 2, SNAPSHOTS as usize, &maps)?;
    let mut s = format!(
        "# Fig 3.5 — policy at one {env} state over training, discrete against Gaussian\n\n\
         Produced by `probrl reproduce fig3.5 --budget {}`: CARSM (C = 11 per dimension) and \
         A2C with a Gaussian policy (Ch. 3's settings), seed 0, {steps} steps each, evaluated after \
         every eighth of the budget at the state of `reset(seed = 0)`. Each map shows the \
         probability of the 11 × 11 cells of [−1, 1]² (the Gaussian's mass per cell, tails in \
         the border cells).\n\n![fig3.5](fig3.5.png)\n\n| policy | steps | most likely cell's probability |\n|---|---|---|\n",
        budget.name()
    );
    for e in &evolutions {
        for (step, peak) in e.steps.iter().zip(&e.peak) {
            s.push_str(&format!("| {} | {step} | {peak:.3} |\n", e.label));
        }
    }
    s.push_str(
        "\nDissertation (§3.4.4): the discrete policy first spreads over several modes, then \
         concentrates on a few and finally on one; the Gaussian moves one mode with a large \
         radius.\n",
    );
    let path = out.join("report.md");
    write_atomic(&path, s.as_bytes())?;
    Ok((path, evolutions))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_resume_and_give_distributions_over_the_cells() {
        // LunarLanderContinuous has two action dimensions, like Reacher.
        let env = "LunarLanderContinuous-v3";
        let state = make(env).unwrap().reset(Some(0)).unwrap().0.to_vec();
        let small = |extra: &[&str]| -> Vec<String> {
            [
                "n_steps=128",
                "eval_every=128",
                "hidden=[8, 8]",
                "episodes=0",
            ]
            .iter()
            .chain(extra)
            .map(|s| s.to_string())
            .collect()
        };
        let tmp = tempfile::tempdir().unwrap();
        for (algo, extra) in [
            ("carsm", vec!["categories=11", "critic_steps=2"]),
            ("a2c", vec![]),
        ] {
            let e = evolve(
                algo,
                algo,
                &small(&extra),
                env,
                &state,
                1024,
                11,
                &tmp.path().join(algo),
                true,
            )
            .unwrap();
            assert_eq!(e.steps, (1..=8).map(|k| 128 * k).collect::<Vec<u64>>());
            for cells in &e.cells {
                assert_eq!(cells.len(), 121);
                assert!((cells.iter().sum::<f64>() - 1.0).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn gaussian_cells_hold_all_the_mass() {
        let m = cell_masses(0.25, 0.4, 11);
        assert!((m.iter().sum::<f64>() - 1.0).abs() < 1e-6);
        let peak = m
            .iter()
            .copied()
            .enumerate()
            .fold((0, 0.0), |a, (i, v)| if v > a.1 { (i, v) } else { a });
        assert_eq!(peak.0, 6, "the cell around the bin 0.2");
    }
}
