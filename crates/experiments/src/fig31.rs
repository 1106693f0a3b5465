//! Fig 3.1 / B.1 (§3.4.1, App. B.2.1): a Gaussian against a discrete policy on a
//! bimodal one-step bandit over a ∈ [−1, 1].
//!
//! r(a) = −c₁(a − 1)(a − m) + ε₁ on (m, 1) and −c₂(a + 1)(a − m) + ε₂ on (−1, m)
//! (0 elsewhere), ε₁ ~ N(0, 2²), ε₂ ~ N(0, 1); the left peak a*_left = (m − 1)/2 is the
//! global one (c₂(1 + m)²/4 against c₁(1 − m)²/4). Each iteration draws 100 actions and
//! takes one step of size 0.01 until N actions are drawn, with the entropy bonus
//! weighted by λ = (1 − n/N)² (n actions so far):
//!
//! * the Gaussian policy N(μ, σ²), from μ = m, σ = 1, by the reparameterisation
//!   gradient of the noise-free reward (the dissertation: "we know the derivative of
//!   the reward function") plus λ·∂H/∂σ = λ/σ;
//! * the discrete policy softmax(φ) on 21 evenly spaced actions, from φ = 0, by the
//!   mean of 100 ARSM estimates (each pseudo action's reward a fresh noisy draw) plus
//!   λ∇_φH.
//!
//! A trial reaches the global optimum when its final policy's mode (μ, or the most
//! likely action) is within [`CONVERGED`] of a*_left (and the Gaussian's σ below it);
//! the report also counts the trials that converged to the other peak. The two policies' counts are
//! compared by the two-sample test of proportions with Yates' continuity correction
//! (R's `prop.test`, which gives the dissertation's p = 0.001056 for 88/100 against
//! 100/100). The constants and the noise's standard deviations (2 and 1) are those of
//! App. B.2.1 and the authors' `toy.py`; their discrete update there is REINFORCE
//! without a baseline ([`DiscreteEstimator::Reinforce`]), the text's is ARSM.

use std::path::{Path, PathBuf};
use std::time::Instant;

use probrl_agents::episode::{Stream, rng_for};
use probrl_estimators::categorical::{argmax, log_softmax_into, sample_from_probs};
use probrl_estimators::{ArsmSample, Rng};
use rayon::prelude::*;
use serde::Serialize;

use crate::ExperimentError;
use crate::plot::{self, Heatmap, Panel, Series};

/// One bandit of App. B.2.1.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Bandit {
    /// The point m where the two quadratics meet.
    pub m: f64,
    /// Curvature of the right quadratic.
    pub c1: f64,
    /// Curvature of the left quadratic.
    pub c2: f64,
    /// Actions drawn per trial, N.
    pub total_samples: usize,
}

/// App. B.2.1's two settings, both with peaks 10.25 (left) and 10 (right):
/// c₁ = 40/(1 − m)², c₂ = 41/(1 + m)²; m = −0.8 (N = 10⁶) and m = 0 (N = 5·10⁵).
///
/// For m = 0 the text writes c₁ = 40/0.5², c₂ = 41/0.5², which would make the peaks
/// 40 and 41 although it says the setting "maintains the same peak values"; the
/// authors' `toy.py` computes c₁ = 10/((1 − m)²/4) and c₂ = 10.25/((1 + m)²/4), 40 and
/// 41 at m = 0. With the text's values the Gaussian's σ step overshoots and diverges.
pub const BANDITS: [Bandit; 2] = [
    Bandit {
        m: -0.8,
        c1: 40.0 / (1.8 * 1.8),
        c2: 41.0 / (0.2 * 0.2),
        total_samples: 1_000_000,
    },
    Bandit {
        m: 0.0,
        c1: 40.0,
        c2: 41.0,
        total_samples: 500_000,
    },
];

/// A final mode this close to a peak (and, for the Gaussian, σ below it) counts as
/// converged there.
pub const CONVERGED: f64 = 0.05;

/// The dissertation's counts of trials reaching the global optimum (of 100), Gaussian
/// then discrete, per bandit.
pub const DISSERTATION_GLOBAL: [(u32, u32); 2] = [(0, 100), (88, 100)];

impl Bandit {
    /// The left (global) and right local optima.
    pub fn optima(&self) -> (f64, f64) {
        ((self.m - 1.0) / 2.0, (self.m + 1.0) / 2.0)
    }

    /// E r at each optimum: c₂(1 + m)²/4 and c₁(1 − m)²/4.
    pub fn peak_values(&self) -> (f64, f64) {
        (
            self.c2 * (1.0 + self.m).powi(2) / 4.0,
            self.c1 * (1.0 - self.m).powi(2) / 4.0,
        )
    }

    /// E r(a) (0 outside (−1, 1) and at m).
    pub fn mean_reward(&self, a: f64) -> f64 {
        if a > self.m && a < 1.0 {
            -self.c1 * (a - 1.0) * (a - self.m)
        } else if a > -1.0 && a < self.m {
            -self.c2 * (a + 1.0) * (a - self.m)
        } else {
            0.0
        }
    }

    /// dE r/da.
    pub fn reward_slope(&self, a: f64) -> f64 {
        if a > self.m && a < 1.0 {
            -self.c1 * (2.0 * a - 1.0 - self.m)
        } else if a > -1.0 && a < self.m {
            -self.c2 * (2.0 * a + 1.0 - self.m)
        } else {
            0.0
        }
    }

    /// One noisy reward: the mean plus N(0, 2²) on the right piece, N(0, 1) on the left.
    pub fn reward(&self, a: f64, rng: &mut Rng) -> f64 {
        let noise = if a > self.m && a < 1.0 {
            2.0 * rng.normal()
        } else if a > -1.0 && a < self.m {
            rng.normal()
        } else {
            0.0
        };
        self.mean_reward(a) + noise
    }
}

/// How the discrete policy estimates ∇_φ E r.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum DiscreteEstimator {
    /// ARSM (§3.2.2), as the dissertation states.
    Arsm,
    /// r(a)·∇ log π(a) without a baseline, as the authors' `toy.py` does.
    Reinforce,
}

/// Settings of the experiment.
#[derive(Clone, Debug)]
pub struct Fig31Config {
    /// Trials per policy and bandit.
    pub trials: usize,
    /// Actions per iteration. \[D\] 100
    pub batch: usize,
    /// Step size. \[C\] 0.01
    pub learning_rate: f64,
    /// λ at the start, decayed as (1 − n/N)². \[C\] 1
    pub entropy_start: f64,
    /// Actions of the discrete policy. \[D\] 21
    pub categories: usize,
    /// The discrete policy's estimator. \[D\] ARSM
    pub estimator: DiscreteEstimator,
    /// Columns of the heatmaps (iterations are averaged in blocks).
    pub heat_columns: usize,
    /// Seed.
    pub seed: u64,
}

impl Default for Fig31Config {
    fn default() -> Self {
        Self {
            trials: 100,
            batch: 100,
            learning_rate: 0.01,
            entropy_start: 1.0,
            categories: 21,
            estimator: DiscreteEstimator::Arsm,
            heat_columns: 200,
            seed: 0,
        }
    }
}

/// The points at which the Gaussian's density is drawn.
const GAUSSIAN_GRID: usize = 101;

/// What one trial ends with, and its policy over the iterations.
struct Trial {
    /// μ, or the most likely action.
    mode: f64,
    /// σ (0 for the discrete policy).
    spread: f64,
    /// The policy's probability of each grid cell (Gaussian: 101 cells of width
    /// 0.02; discrete: its actions), averaged over blocks of iterations (`columns ×
    /// grid`).
    heat: Vec<f64>,
    /// Whether the mode was nearer the global optimum, per heat column.
    global_over_time: Vec<bool>,
}

fn block_of(iteration: usize, iterations: usize, columns: usize) -> usize {
    (iteration * columns / iterations).min(columns - 1)
}

fn gaussian_trial(bandit: &Bandit, config: &Fig31Config, rng: &mut Rng) -> Trial {
    let iterations = bandit.total_samples / config.batch;
    let columns = config.heat_columns.min(iterations);
    let grid: Vec<f64> = (0..GAUSSIAN_GRID)
        .map(|i| -1.0 + 2.0 * i as f64 / (GAUSSIAN_GRID - 1) as f64)
        .collect();
    let mut heat = vec![0.0; columns * GAUSSIAN_GRID];
    let mut counts = vec![0usize; columns];
    let mut global = vec![false; columns];
    let (left, _) = bandit.optima();
    let (mut mu, mut sigma) = (bandit.m, 1.0f64);
    for it in 0..iterations {
        let col = block_of(it, iterations, columns);
        // The probability of each grid cell [a − Δ/2, a + Δ/2] (a density sampled at
        // the grid points misses a policy narrower than the cells).
        let half = 1.0 / (GAUSSIAN_GRID - 1) as f64;
        let cdf = |x: f64| 0.5 * erfc(-(x - mu) / (sigma * std::f64::consts::SQRT_2));
        for (h, &a) in heat[col * GAUSSIAN_GRID..].iter_mut().zip(&grid) {
            *h += cdf(a + half) - cdf(a - half);
        }
        counts[col] += 1;
        global[col] = (mu - left).abs() < CONVERGED && sigma < CONVERGED;
        let drawn = it * config.batch;
        let lambda =
            config.entropy_start * (1.0 - drawn as f64 / bandit.total_samples as f64).powi(2);
        let (mut d_mu, mut d_sigma) = (0.0, 0.0);
        for _ in 0..config.batch {
            let eps = rng.normal();
            let slope = bandit.reward_slope(mu + sigma * eps);
            d_mu += slope;
            d_sigma += slope * eps;
        }
        let inv = 1.0 / config.batch as f64;
        mu += config.learning_rate * d_mu * inv;
        sigma += config.learning_rate * (d_sigma * inv + lambda / sigma);
        sigma = sigma.max(1e-8);
    }
    normalise_blocks(&mut heat, &counts, GAUSSIAN_GRID);
    Trial {
        mode: mu,
        spread: sigma,
        heat,
        global_over_time: global,
    }
}

fn discrete_trial(
    bandit: &Bandit,
    config: &Fig31Config,
    rng: &mut Rng,
) -> Result<Trial, ExperimentError> {
    let c = config.categories;
    let actions: Vec<f64> = (0..c)
        .map(|i| -1.0 + 2.0 * i as f64 / (c - 1) as f64)
        .collect();
    let iterations = bandit.total_samples / config.batch;
    let columns = config.heat_columns.min(iterations);
    let mut heat = vec![0.0; columns * c];
    let mut counts = vec![0usize; columns];
    let mut global = vec![false; columns];
    let (left, _) = bandit.optima();
    let mut phi = vec![0.0; c];
    let (mut probs, mut log_probs) = (Vec::new(), Vec::new());
    let mut grad = vec![0.0; c];
    let mut pseudo_rewards = Vec::new();
    for it in 0..iterations {
        log_softmax_into(&phi, &mut probs, &mut log_probs);
        let col = block_of(it, iterations, columns);
        for (h, p) in heat[col * c..(col + 1) * c].iter_mut().zip(&probs) {
            *h += p;
        }
        counts[col] += 1;
        let mode = actions[argmax(&phi)];
        global[col] = (mode - left).abs() < CONVERGED;
        let drawn = it * config.batch;
        let lambda =
            config.entropy_start * (1.0 - drawn as f64 / bandit.total_samples as f64).powi(2);
        grad.fill(0.0);
        let inv = 1.0 / config.batch as f64;
        for _ in 0..config.batch {
            match config.estimator {
                DiscreteEstimator::Arsm => {
                    let sample = ArsmSample::draw(&phi, c, rng)?;
                    let set = sample.actions();
                    let true_reward = bandit.reward(actions[set.true_action()[0]], rng);
                    pseudo_rewards.clear();
                    for a in set.pseudo_actions() {
                        pseudo_rewards.push(bandit.reward(actions[a[0]], rng));
                    }
                    let g = sample.gradient(true_reward, &pseudo_rewards)?;
                    grad.iter_mut().zip(&g).for_each(|(s, g)| *s += g * inv);
                }
                DiscreteEstimator::Reinforce => {
                    let a = sample_from_probs(&probs, rng.uniform());
                    let r = bandit.reward(actions[a], rng);
                    for (i, (s, p)) in grad.iter_mut().zip(&probs).enumerate() {
                        *s += inv * r * (f64::from(u8::from(i == a)) - p);
                    }
                }
            }
        }
        // λ ∂H/∂φ_c = −λ p_c (log p_c + H).
        let entropy: f64 = -probs
            .iter()
            .zip(&log_probs)
            .map(|(p, l)| p * l)
            .sum::<f64>();
        for ((phi, g), (p, l)) in phi.iter_mut().zip(&grad).zip(probs.iter().zip(&log_probs)) {
            *phi += config.learning_rate * (g - lambda * p * (l + entropy));
        }
    }
    normalise_blocks(&mut heat, &counts, c);
    Ok(Trial {
        mode: actions[argmax(&phi)],
        spread: 0.0,
        heat,
        global_over_time: global,
    })
}

fn normalise_blocks(heat: &mut [f64], counts: &[usize], width: usize) {
    for (block, &n) in heat.chunks_mut(width).zip(counts) {
        block.iter_mut().for_each(|h| *h /= n.max(1) as f64);
    }
}

/// One bandit's outcome.
#[derive(Clone, Debug, Serialize)]
pub struct BanditResult {
    /// The bandit.
    pub bandit: Bandit,
    /// Trials of each policy.
    pub trials: usize,
    /// Gaussian trials that reached the global optimum.
    pub gaussian_global: usize,
    /// Discrete trials that reached the global optimum.
    pub discrete_global: usize,
    /// Gaussian trials that converged to the other (local) peak.
    pub gaussian_local: usize,
    /// Discrete trials that converged to the other (local) peak.
    pub discrete_local: usize,
    /// The test of proportions' two-sided p-value (Yates-corrected).
    pub p_value: f64,
    /// Mean final mode of each policy.
    pub gaussian_mean_mode: f64,
    /// Mean final mode of the discrete policy.
    pub discrete_mean_mode: f64,
    /// Wall seconds for both policies' trials.
    pub wall_secs: f64,
}

/// The two-sided p-value of the test that two proportions x₁/n and x₂/n are equal:
/// Pearson's χ² with Yates' continuity correction (R's `prop.test`); 1 when the pooled
/// proportion is 0 or 1.
pub fn proportion_test(x1: usize, x2: usize, n: usize) -> f64 {
    let n = n as f64;
    let (p1, p2) = (x1 as f64 / n, x2 as f64 / n);
    let pooled = (x1 + x2) as f64 / (2.0 * n);
    if pooled <= 0.0 || pooled >= 1.0 {
        return 1.0;
    }
    let se = (pooled * (1.0 - pooled) * 2.0 / n).sqrt();
    let diff = ((p1 - p2).abs() - 1.0 / n).max(0.0);
    let z = diff / se;
    erfc(z / std::f64::consts::SQRT_2)
}

/// The complementary error function (Numerical Recipes' `erfcc`, |ε| < 1.2·10⁻⁷).
pub(crate) fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// Runs both policies on both bandits; returns the results and writes `report.md`,
/// `fig3.1.png` / `.svg` (heatmaps) and `global.png` (share of trials at the global
/// optimum over training) under `out`.
pub fn reproduce(
    config: &Fig31Config,
    out: &Path,
    quiet: bool,
) -> Result<(Vec<BanditResult>, PathBuf), ExperimentError> {
    if config.trials == 0 || config.batch == 0 || config.categories < 2 || config.heat_columns == 0
    {
        return Err(ExperimentError::Config(
            "fig3.1 needs trials, batch and heat columns ≥ 1 and at least 2 categories".into(),
        ));
    }
    std::fs::create_dir_all(out).map_err(|source| io_error(out, source))?;
    let mut results = Vec::new();
    let mut maps = Vec::new();
    let mut panels = Vec::new();
    for (b, bandit) in BANDITS.iter().enumerate() {
        let start = Instant::now();
        let run = |policy: u64| -> Result<Vec<Trial>, ExperimentError> {
            (0..config.trials)
                .into_par_iter()
                .map(|trial| {
                    let mut rng =
                        rng_for(config.seed, Stream::Update, b as u64, policy, trial as u64);
                    if policy == 0 {
                        Ok(gaussian_trial(bandit, config, &mut rng))
                    } else {
                        discrete_trial(bandit, config, &mut rng)
                    }
                })
                .collect()
        };
        let gaussian = run(0)?;
        let discrete = run(1)?;
        let (left, right) = bandit.optima();
        let at = |trials: &[Trial], peak: f64| {
            trials
                .iter()
                .filter(|t| (t.mode - peak).abs() < CONVERGED && t.spread < CONVERGED)
                .count()
        };
        let reached = |trials: &[Trial]| at(trials, left);
        let mean_mode =
            |trials: &[Trial]| trials.iter().map(|t| t.mode).sum::<f64>() / trials.len() as f64;
        let (g, d) = (reached(&gaussian), reached(&discrete));
        let result = BanditResult {
            bandit: *bandit,
            trials: config.trials,
            gaussian_global: g,
            discrete_global: d,
            gaussian_local: at(&gaussian, right),
            discrete_local: at(&discrete, right),
            p_value: proportion_test(g, d, config.trials),
            gaussian_mean_mode: mean_mode(&gaussian),
            discrete_mean_mode: mean_mode(&discrete),
            wall_secs: start.elapsed().as_secs_f64(),
        };
        if !quiet {
            eprintln!(
                "fig3.1 m = {}: Gaussian {g}/{n}, discrete {d}/{n} at the global optimum ({:.0} s)",
                bandit.m,
                result.wall_secs,
                n = config.trials
            );
        }
        let iterations = (bandit.total_samples / config.batch) as f64;
        for (name, trials, grid) in [
            ("Gaussian", &gaussian, GAUSSIAN_GRID),
            ("discrete", &discrete, config.categories),
        ] {
            let columns = trials[0].heat.len() / grid;
            let mut values = vec![vec![0.0; columns]; grid];
            for t in trials.iter() {
                for col in 0..columns {
                    for (row, v) in values.iter_mut().enumerate() {
                        v[col] += t.heat[col * grid + row] / trials.len() as f64;
                    }
                }
            }
            maps.push(Heatmap {
                title: format!("{name} policy, m = {}", bandit.m),
                x_label: "iteration".into(),
                y_label: "action".into(),
                x_range: (0.0, iterations),
                y_range: (-1.0, 1.0),
                values,
            });
        }
        let share = |trials: &[Trial], label: &str| Series {
            label: label.into(),
            points: (0..trials[0].global_over_time.len())
                .map(|col| {
                    let x =
                        (col as f64 + 0.5) * iterations / trials[0].global_over_time.len() as f64;
                    let y = trials.iter().filter(|t| t.global_over_time[col]).count() as f64
                        / trials.len() as f64;
                    (x, y)
                })
                .collect(),
            band: Vec::new(),
        };
        panels.push(Panel {
            title: format!("m = {}: trials whose mode is at the global peak", bandit.m),
            y_label: "share of trials".into(),
            x_label: "iteration".into(),
            series: vec![share(&gaussian, "Gaussian"), share(&discrete, "discrete")],
            ..Panel::default()
        });
        results.push(result);
    }
    plot::draw_heatmaps(&out.join("fig3.1.png"), 2, 2, &maps)?;
    plot::draw_heatmaps(&out.join("fig3.1.svg"), 2, 2, &maps)?;
    plot::draw_grid(&out.join("global.png"), 1, 2, &panels)?;
    let report = out.join("report.md");
    std::fs::write(&report, markdown(config, &results))
        .map_err(|source| io_error(&report, source))?;
    Ok((results, report))
}

fn io_error(path: &Path, source: std::io::Error) -> ExperimentError {
    ExperimentError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// The report.
pub fn markdown(config: &Fig31Config, results: &[BanditResult]) -> String {
    let estimator = match config.estimator {
        DiscreteEstimator::Arsm => "ARSM",
        DiscreteEstimator::Reinforce => "REINFORCE without a baseline",
    };
    let mut s =
        String::from("# Fig 3.1 / B.1 — Gaussian against discrete policy on a bimodal bandit\n\n");
    s.push_str(&format!(
        "Produced by `probrl reproduce fig3.1 --trials {trials}`. {trials} trials per policy and \
         setting; each iteration draws {batch} actions and takes one step of size {lr}; entropy \
         bonus λ = {lambda}·(1 − n/N)² after n of N actions. The Gaussian policy (from μ = m, σ = 1) \
         follows the reparameterisation gradient of the noise-free reward, the discrete one \
         ({categories} actions, from φ = 0) {estimator}. A trial reaches the global optimum when its \
         final mode (μ, or the most likely action) is within {CONVERGED} of a*_left = (m − 1)/2 \
         (and the Gaussian's σ below {CONVERGED}); \"local\" counts the trials that converged to \
         a*_right = (m + 1)/2 instead. p: two-sample test of proportions with Yates' correction.\n\n",
        trials = config.trials,
        batch = config.batch,
        lr = config.learning_rate,
        lambda = config.entropy_start,
        categories = config.categories,
    ));
    s.push_str(
        "| m | N | peaks E r (left, right) | Gaussian: global / local | discrete: global / local \
         | p-value | dissertation (global): Gaussian, discrete | wall s |\n\
         |---|---|---|---|---|---|---|---|\n",
    );
    for (r, (dg, dd)) in results.iter().zip(DISSERTATION_GLOBAL) {
        let (pl, pr) = r.bandit.peak_values();
        let dissertation_p = if r.bandit.m == 0.0 {
            ", p = 0.001056"
        } else {
            ""
        };
        s.push_str(&format!(
            "| {} | {} | {pl:.2}, {pr:.2} | {} / {} of {n} | {} / {} of {n} | {:.3e} | \
             {dg}/100, {dd}/100{dissertation_p} | {:.0} |\n",
            r.bandit.m,
            r.bandit.total_samples,
            r.gaussian_global,
            r.gaussian_local,
            r.discrete_global,
            r.discrete_local,
            r.p_value,
            r.wall_secs,
            n = r.trials,
        ));
    }
    s.push_str(
        "\n![heatmaps](fig3.1.png)\n\nThe heatmaps average each trial's policy over the trials: \
         the probability of each action (discrete) or of each of 101 cells of width 0.02 around \
         the grid points (Gaussian; the authors plot its density at the points, clipped at 3, \
         which loses a policy narrower than the cells), iterations averaged in blocks.\n\n\
         ![share of trials at the global peak](global.png)\n\nNote: for m = 0 App. B.2.1 writes \
         c₁ = 40/0.5², c₂ = 41/0.5², which would give peaks of 40 and 41 although it says the \
         setting keeps the peak values; we use c₁ = 40/(1 − m)², c₂ = 41/(1 + m)² (peaks 10 and \
         10.25 in both settings), as the authors' `toy.py` computes them. With the text's values \
         the Gaussian's σ diverges.\n",
    );
    s
}

/// The headline JSON object of `probrl reproduce fig3.1`.
pub fn headline(results: &[BanditResult]) -> serde_json::Value {
    serde_json::json!({
        "trials": results.first().map_or(0, |r| r.trials),
        "m": results.iter().map(|r| r.bandit.m).collect::<Vec<_>>(),
        "gaussian_global": results.iter().map(|r| r.gaussian_global).collect::<Vec<_>>(),
        "discrete_global": results.iter().map(|r| r.discrete_global).collect::<Vec<_>>(),
        "p_value": results.iter().map(|r| r.p_value).collect::<Vec<_>>(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_proportion_test_gives_the_dissertations_p_value() {
        // App. B.2.1: 88/100 against 100/100, p = 0.001056 (R's prop.test).
        let p = proportion_test(88, 100, 100);
        assert!((p - 0.001056).abs() < 2e-6, "{p}");
        assert_eq!(proportion_test(100, 100, 100), 1.0);
    }

    #[test]
    fn the_bandits_peaks_are_where_app_b21_puts_them() {
        let b = BANDITS[0];
        let (left, right) = b.optima();
        assert!((left + 0.9).abs() < 1e-12 && (right - 0.1).abs() < 1e-12);
        let (pl, pr) = b.peak_values();
        assert!((pl - 10.25).abs() < 1e-9 && (pr - 10.0).abs() < 1e-9);
        let (pl0, pr0) = BANDITS[1].peak_values();
        assert!((pl0 - 10.25).abs() < 1e-9 && (pr0 - 10.0).abs() < 1e-9);
        assert!((b.mean_reward(left) - pl).abs() < 1e-9);
        assert!(b.reward_slope(left).abs() < 1e-9 && b.reward_slope(right).abs() < 1e-9);
        // The slope is the derivative of the mean.
        let h = 1e-6;
        for a in [-0.95, -0.85, -0.3, 0.5, 0.9] {
            let fd = (b.mean_reward(a + h) - b.mean_reward(a - h)) / (2.0 * h);
            assert!((fd - b.reward_slope(a)).abs() < 1e-4, "{a}");
        }
    }

    #[test]
    fn a_short_run_is_reproducible_and_writes_its_report() {
        let config = Fig31Config {
            trials: 3,
            heat_columns: 10,
            ..Fig31Config::default()
        };
        let mut bandit = BANDITS[1];
        bandit.total_samples = 20_000;
        let mut a = rng_for(1, Stream::Update, 0, 1, 0);
        let mut b = rng_for(1, Stream::Update, 0, 1, 0);
        let t1 = discrete_trial(&bandit, &config, &mut a).unwrap();
        let t2 = discrete_trial(&bandit, &config, &mut b).unwrap();
        assert_eq!(t1.heat, t2.heat);
        assert_eq!(t1.heat.len(), 10 * 21);
        let g = gaussian_trial(&bandit, &config, &mut a);
        assert!(g.mode.is_finite());
    }
}
