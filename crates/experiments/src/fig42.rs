//! Fig 4.2: what the semi-implicit actor and the generator critics look like — (a, b)
//! 1,000 actions sampled at one state from the Gaussian (IDAC-Gaussian) and the
//! semi-implicit (IDAC) actor after 10⁴ steps, action dimensions 1 and 4; (c) 10,000
//! samples of the delayed generator G_ω̃(s, a, ε) against the Bellman targets
//! r + γG_ω̃(s′, a′, ε′) early (2,000 steps) and late (10⁴ steps). The report puts
//! numbers on the pictures: each actor's marginal skewness and the correlation of the
//! two dimensions, and the 1-Wasserstein distance between the generator's samples and
//! its targets early and late.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use probrl_agents::idac::{Idac, IdacConfig};
use probrl_agents::offpolicy::OffPolicyAgent;
use probrl_agents::registry::{RunRequest, run};
use probrl_agents::replay::{Minibatch, ReplayBuffer};
use probrl_estimators::Rng;

use crate::fig23::Budget;
use crate::plot::{Panel, Series, draw_grid};
use crate::{ExperimentError, remove_run_dir, write_atomic};

/// Steps of the "late" runs (the dissertation's 10⁴) and of the "early" one.
const LATE: u64 = 10_000;
const EARLY: u64 = 2_000;

fn overrides(budget: Budget, variant: &str) -> Vec<String> {
    let mut o = vec![
        format!("variant={variant}"),
        // Train from step 1,000 so that 10⁴ steps hold 9,000 updates.
        "learning_starts=1000".into(),
        "eval_every=1000".into(),
        "eval_episodes=1".into(),
    ];
    if budget == Budget::Quick {
        o.extend(
            [
                "hidden=[64, 64]",
                "critic_samples=16",
                "policy_actions=16",
                "entropy_samples=8",
            ]
            .iter()
            .map(|s| s.to_string()),
        );
    }
    if budget == Budget::Medium {
        // HalfCheetah at Table 4.1 medium's J, K, L: about 8.5 SAC updates each, not 80.
        o.extend(crate::table4::MEDIUM_SAMPLES.iter().map(|s| s.to_string()));
    }
    o
}

/// Mean, standard deviation and skewness of `x`.
fn moments(x: &[f64]) -> (f64, f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let sd = var.sqrt();
    let skew = x.iter().map(|v| ((v - mean) / sd).powi(3)).sum::<f64>() / n;
    (mean, sd, skew)
}

fn correlation(x: &[f64], y: &[f64]) -> f64 {
    let (mx, sx, _) = moments(x);
    let (my, sy, _) = moments(y);
    x.iter()
        .zip(y)
        .map(|(a, b)| (a - mx) * (b - my))
        .sum::<f64>()
        / (x.len() as f64 * sx * sy)
}

/// The 1-Wasserstein distance between two equal-sized empirical distributions.
fn wasserstein(a: &[f64], b: &[f64]) -> f64 {
    let sorted = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v
    };
    let (a, b) = (sorted(a), sorted(b));
    a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum::<f64>() / a.len() as f64
}

/// A density histogram of `x` over `bins` bins as a line series.
fn histogram(label: &str, x: &[f64], lo: f64, hi: f64, bins: usize) -> Series {
    let width = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for &v in x {
        let b = (((v - lo) / width).floor().max(0.0) as usize).min(bins - 1);
        counts[b] += 1;
    }
    let n = x.len() as f64;
    Series {
        label: label.into(),
        points: counts
            .iter()
            .enumerate()
            .map(|(b, &c)| (lo + (b as f64 + 0.5) * width, c as f64 / (n * width)))
            .collect(),
        band: Vec::new(),
    }
}

/// One stored transition (s, a, r, s′, terminated).
struct Transition {
    obs: Vec<f64>,
    action: Vec<f32>,
    reward: f64,
    next_obs: Vec<f64>,
    terminated: bool,
}

/// A transition drawn with a fixed seed from the replay buffer saved in the run
/// directory `dir` — a state of the kind the critics trained on.
fn replay_transition(dir: &Path, agent: &Idac) -> Result<Transition, ExperimentError> {
    let text =
        std::fs::read_to_string(dir.join(probrl_run::run_dir::CONFIG)).map_err(|source| {
            ExperimentError::Io {
                path: dir.display().to_string(),
                source,
            }
        })?;
    let config: IdacConfig = probrl_agents::algo_config::parse(&text, &[])?;
    let ckpt = probrl_run::Checkpoint::load(&dir.join(probrl_run::run_dir::CHECKPOINT))?;
    let (obs_dim, act_dim) = agent.dims();
    let mut buffer = ReplayBuffer::new(config.buffer_size, obs_dim, act_dim, &agent.extra_dims());
    probrl_agents::checkpoint::load(&mut buffer, "replay", &ckpt)?;
    let mut batch = Minibatch::default();
    buffer.sample_into(1, &mut Rng::new(3), &mut batch);
    let wide = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
    Ok(Transition {
        obs: wide(&batch.obs),
        action: batch.actions.clone(),
        reward: f64::from(batch.rewards[0]),
        next_obs: wide(&batch.next_obs),
        terminated: batch.terminated[0] > 0.5,
    })
}

/// (G samples at (s, a), targets r + γG(s′, a′, ε′)) of critic 1's delayed copy at a
/// transition of the run's replay buffer, a′ a sample of the policy at s′.
fn matching(agent: &Idac, t: &Transition, n: usize) -> (Vec<f64>, Vec<f64>) {
    let Transition {
        obs: s,
        action: a,
        reward: r,
        next_obs: s2,
        terminated: done,
    } = t;
    let mut rng = Rng::new(11);
    let a2 = agent.sample_actions(s2, 1, &mut rng);
    let x: Vec<f64> = agent
        .generator_samples(s, a, n, (0, true), &mut rng)
        .iter()
        .map(|&v| f64::from(v))
        .collect();
    let live = if *done { 0.0 } else { 0.99 };
    let y: Vec<f64> = agent
        .generator_samples(s2, &a2, n, (0, true), &mut rng)
        .iter()
        .map(|&v| r + live * f64::from(v))
        .collect();
    (x, y)
}

/// How far the semi-implicit actor's |corr(a₁, a₄)| must exceed the Gaussian's for the
/// report to call the dimensions correlated.
const CORRELATED_BY: f64 = 0.1;

/// The report's reading of the dissertation's two observations: the semi-implicit
/// actor's dimensions correlate where the Gaussian's cannot, and the generator's
/// samples approach their Bellman targets as training goes on (in units of the targets'
/// standard deviation, since the returns' scale grows with the policy).
fn reading(corr_gaussian: f64, corr_semi_implicit: f64, relative_w1: (f64, f64)) -> String {
    let correlated = corr_semi_implicit.abs() > corr_gaussian.abs() + CORRELATED_BY;
    let approaches = relative_w1.1 < relative_w1.0;
    format!(
        "\n## Reading\n\n\
         - Actions (panels a, b): the semi-implicit actor's |corr(a₁, a₄)| is {:.3} against \
         the Gaussian's {:.3} — {}.\n\
         - Generator (panel c): its distance to the Bellman targets {} from {:.2} to {:.2} \
         target standard deviations between {EARLY} and {LATE} steps — {}.\n",
        corr_semi_implicit.abs(),
        corr_gaussian.abs(),
        if correlated {
            "correlated, as the dissertation's panel (b) shows and a diagonal Gaussian cannot be"
                .to_string()
        } else {
            format!(
                "no more correlated than the Gaussian's (by the report's margin of \
                 {CORRELATED_BY}), so the dissertation's observation does not show at this \
                 budget"
            )
        },
        if approaches { "falls" } else { "grows" },
        relative_w1.0,
        relative_w1.1,
        if approaches {
            "the generator approaches its targets, as panel (c) of the dissertation shows"
        } else {
            "it does not approach them at this budget"
        }
    )
}

/// A run of `report_only`'s: its directory, if it holds a run of `steps` environment
/// steps with its checkpoint.
fn finished_run(dir: PathBuf, steps: u64) -> Result<PathBuf, ExperimentError> {
    let reached = crate::fig23::RunMetrics::load(&dir)
        .ok()
        .and_then(|m| m.column("env_steps"))
        .and_then(|s| s.last().copied());
    let checkpoint = dir.join(probrl_run::run_dir::CHECKPOINT);
    if reached == Some(steps as f64) && probrl_run::Checkpoint::exists(&checkpoint) {
        Ok(dir)
    } else {
        Err(ExperimentError::Config(format!(
            "fig4.2 --report-only: {} holds no finished {steps}-step run with its \
             checkpoint; run fig4.2 without --report-only first",
            dir.display()
        )))
    }
}

/// Trains the three runs of Fig 4.2 into `out/runs` (with `report_only`, reads the
/// runs a previous call left there instead), draws `fig4.2.png/.svg` and writes
/// `report.md`; returns the report's path and its headline numbers.
pub fn reproduce(
    budget: Budget,
    out: &Path,
    quiet: bool,
    report_only: bool,
) -> Result<(PathBuf, serde_json::Value), ExperimentError> {
    let env = match budget {
        // BipedalWalker has the 4 action dimensions the figure needs and is cheap.
        Budget::Quick => "BipedalWalker-v3",
        Budget::Medium | Budget::Paper => "HalfCheetah-v5",
    };
    let jobs = [
        ("idac", LATE, "idac-late"),
        ("idac-gaussian", LATE, "gaussian-late"),
        ("idac", EARLY, "idac-early"),
    ];
    let results: Vec<Result<PathBuf, ExperimentError>> = jobs
        .par_iter()
        .map(|&(variant, steps, name)| {
            let dir = out.join("runs").join(name);
            if report_only {
                return finished_run(dir, steps);
            }
            remove_run_dir(&dir)?;
            run(&RunRequest {
                overrides: overrides(budget, variant),
                total_steps: Some(steps),
                ..RunRequest::new("idac", env, dir.clone())
            })?;
            if !quiet {
                eprintln!("fig4.2 {name}: {steps} steps on {env}");
            }
            Ok(dir)
        })
        .collect();
    let dirs: Vec<PathBuf> = results.into_iter().collect::<Result<_, _>>()?;
    // The runs' own wall time (the same with --report-only).
    let run_secs: f64 = dirs
        .iter()
        .map(|d| {
            crate::comparison::wall_clock(d)
                .last()
                .copied()
                .filter(|w| w.is_finite())
                .unwrap_or(0.0)
        })
        .sum();
    let load = |d: &Path| Idac::load_run(d).map(|(a, _)| a);
    let (sia, gaussian, early) = (load(&dirs[0])?, load(&dirs[1])?, load(&dirs[2])?);
    // The state of the action plots: the late IDAC run's replayed transition.
    let late = replay_transition(&dirs[0], &sia)?;
    let s = late.obs.clone();
    let mut rng = Rng::new(7);
    let dims = |actions: Vec<f32>, adim: usize| -> (Vec<f64>, Vec<f64>) {
        let pick = |k: usize| {
            actions
                .chunks_exact(adim)
                .map(|r| f64::from(r[k]))
                .collect()
        };
        (pick(0), pick(3))
    };
    let adim = sia.sample_actions(&s, 1, &mut rng).len();
    let (g1, g4) = dims(gaussian.sample_actions(&s, 1000, &mut rng), adim);
    let (s1, s4) = dims(sia.sample_actions(&s, 1000, &mut rng), adim);
    let (x_early, y_early) = matching(&early, &replay_transition(&dirs[2], &early)?, 10_000);
    let (x_late, y_late) = matching(&sia, &late, 10_000);
    let scatter = |title: &str, a: &[f64], b: &[f64]| Panel {
        title: title.into(),
        x_label: "action dimension 1".into(),
        y_label: "action dimension 4".into(),
        series: vec![Series {
            label: "1,000 actions".into(),
            points: a.iter().copied().zip(b.iter().copied()).collect(),
            band: Vec::new(),
        }],
        scatter: true,
        ..Default::default()
    };
    let hist_panel = |title: &str, x: &[f64], y: &[f64]| {
        let all = x.iter().chain(y);
        let lo = all.clone().copied().fold(f64::INFINITY, f64::min);
        let hi = all
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
            .max(lo + 1e-6);
        Panel {
            title: title.into(),
            x_label: "return sample".into(),
            y_label: "density".into(),
            series: vec![
                histogram("G(s, a, ε)", x, lo, hi, 60),
                histogram("r + γ G(s′, a′, ε′)", y, lo, hi, 60),
            ],
            ..Default::default()
        }
    };
    let panels = vec![
        scatter("(a) Gaussian actor", &g1, &g4),
        scatter("(b) semi-implicit actor", &s1, &s4),
        hist_panel(&format!("(c) generator, {EARLY} steps"), &x_early, &y_early),
        hist_panel(&format!("(c) generator, {LATE} steps"), &x_late, &y_late),
    ];
    std::fs::create_dir_all(out).map_err(|source| ExperimentError::Io {
        path: out.display().to_string(),
        source,
    })?;
    for ext in ["png", "svg"] {
        draw_grid(&out.join(format!("fig4.2.{ext}")), 2, 2, &panels)?;
    }
    let (w_early, w_late) = (
        wasserstein(&x_early, &y_early),
        wasserstein(&x_late, &y_late),
    );
    // Relative to the targets' spread: the returns' scale grows as the policy improves.
    let (r_early, r_late) = (w_early / moments(&y_early).1, w_late / moments(&y_late).1);
    let stats = |a: &[f64], b: &[f64]| {
        let (m1, sd1, k1) = moments(a);
        let (m4, sd4, k4) = moments(b);
        (m1, sd1, k1, m4, sd4, k4, correlation(a, b))
    };
    let mut r = String::new();
    let _ = writeln!(
        r,
        "# Fig 4.2: the semi-implicit actor and the generator critics\n"
    );
    let _ = writeln!(
        r,
        "Produced by `probrl reproduce fig4.2 --budget {}` ({:.0} s of run time): IDAC and \
         IDAC-Gaussian on {env}, seed 0, {LATE} steps (training from step 1,000; {}), and \
         IDAC stopped at {EARLY} steps; the state s (and the transition (s, a, r, s′) of \
         panel c) is drawn with a fixed seed from each run's saved replay buffer. Plot: \
         `fig4.2.png` / `.svg`.\n\n![Fig 4.2](fig4.2.png)\n",
        budget.name(),
        run_secs,
        match budget {
            Budget::Quick => "2×64 networks, J = K = 16, L = 8",
            Budget::Medium => "Table C.1's networks, J = K = 8, L = 4 as Table 4.1 medium",
            Budget::Paper => "Table C.1",
        }
    );
    let _ = writeln!(
        r,
        "| actor | mean a₁ | sd a₁ | skewness a₁ | mean a₄ | sd a₄ | skewness a₄ | corr(a₁, a₄) |"
    );
    let _ = writeln!(r, "|---|---:|---:|---:|---:|---:|---:|---:|");
    let (gaussian_stats, semi_implicit_stats) = (stats(&g1, &g4), stats(&s1, &s4));
    for (name, (m1, sd1, k1, m4, sd4, k4, c)) in [
        ("Gaussian (IDAC-Gaussian)", gaussian_stats),
        ("semi-implicit (IDAC)", semi_implicit_stats),
    ] {
        let _ = writeln!(
            r,
            "| {name} | {m1:.3} | {sd1:.3} | {k1:.2} | {m4:.3} | {sd4:.3} | {k4:.2} | {c:.3} |"
        );
    }
    let _ = writeln!(
        r,
        "\nA diagonal Gaussian squashed by tanh can skew each marginal but cannot correlate \
         two dimensions beyond what the squashing of independent coordinates gives; the \
         semi-implicit actor's mixture over ξ can.\n"
    );
    let _ = writeln!(
        r,
        "Distributional matching of critic 1's delayed generator (10,000 samples each): \
         W₁(G, r + γG′) = {w_early:.4} ({r_early:.2} target standard deviations) at {EARLY} \
         steps and {w_late:.4} ({r_late:.2}) at {LATE} steps."
    );
    r.push_str(&reading(
        gaussian_stats.6,
        semi_implicit_stats.6,
        (r_early, r_late),
    ));
    let path = out.join("report.md");
    write_atomic(&path, r.as_bytes())?;
    let headline = serde_json::json!({
        "report": path.display().to_string(),
        "wasserstein_early": w_early,
        "wasserstein_late": w_late,
        "relative_wasserstein_early": r_early,
        "relative_wasserstein_late": r_late,
        "corr_gaussian": gaussian_stats.6,
        "corr_semi_implicit": semi_implicit_stats.6,
    });
    Ok((path, headline))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reading_says_whether_each_observation_shows() {
        let shows = reading(0.01, -0.35, (3.5, 1.8));
        assert!(
            shows.contains("0.350 against the Gaussian's 0.010 — correlated"),
            "{shows}"
        );
        assert!(shows.contains("falls from 3.50 to 1.80"), "{shows}");
        assert!(shows.contains("approaches its targets"), "{shows}");
        let not = reading(0.016, -0.006, (1.6, 2.5));
        assert!(not.contains("does not show at this budget"), "{not}");
        assert!(not.contains("grows from 1.60 to 2.50"), "{not}");
    }

    #[test]
    fn report_only_refuses_a_folder_without_the_runs() {
        let tmp = tempfile::tempdir().unwrap();
        let err = reproduce(Budget::Quick, tmp.path(), true, true).unwrap_err();
        assert!(
            err.to_string()
                .contains("run fig4.2 without --report-only first"),
            "{err}"
        );
    }

    #[test]
    fn statistics_on_known_samples() {
        assert!((wasserstein(&[0.0, 1.0, 2.0], &[2.0, 1.0, 0.0])).abs() < 1e-12);
        assert!((wasserstein(&[0.0, 1.0], &[1.0, 2.0]) - 1.0).abs() < 1e-12);
        let x: Vec<f64> = (0..1000).map(|i| i as f64).collect();
        let y: Vec<f64> = x.iter().map(|v| -2.0 * v).collect();
        assert!((correlation(&x, &y) + 1.0).abs() < 1e-9);
        assert!(moments(&x).2.abs() < 1e-9);
        let h = histogram("h", &[0.1, 0.2, 0.9], 0.0, 1.0, 2);
        assert_eq!(h.points, vec![(0.25, 4.0 / 3.0), (0.75, 2.0 / 3.0)]);
    }
}
