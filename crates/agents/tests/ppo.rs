//! PPO: the gradient of its minibatch loss against finite differences, identical
//! metrics on 1 and 2 threads with resume equal to an uninterrupted run (observation
//! and reward normalisation on), and — behind `--ignored` — learning Pendulum-v1.

use std::path::Path;

use probrl_agents::ppo::PpoBatch;
use probrl_agents::ppo::{Ppo, PpoConfig, PpoParams};
use probrl_agents::registry::{RunRequest, run};
use probrl_estimators::Rng;
use probrl_nn::NetBackend;
use probrl_nn::gradcheck::{assert_agrees, central_difference};

mod common;
use common::{in_pool, metrics, step_request};

#[test]
fn minibatch_gradient_matches_finite_differences() {
    let config = PpoConfig {
        hidden: vec![8, 8],
        entropy_coef: 0.01,
        clip_range: 0.1,
        ..PpoConfig::default()
    };
    let (d, a, n) = (3, 2, 12);
    let mut ppo = Ppo::new(&config, d, a, 2, &NetBackend::Dense);
    // Move the policy away from its near-zero initial output so that some ratios clip.
    for p in ppo.params_mut(PpoParams::Policy) {
        *p *= 30.0;
    }
    let mut rng = Rng::new(5);
    let mut v = |k: usize, s: f64| {
        (0..k)
            .map(|_| (s * rng.normal()) as f32)
            .collect::<Vec<f32>>()
    };
    let rollout = PpoBatch {
        len: n,
        obs: v(n * d, 1.0),
        actions: v(n * a, 1.0),
        log_probs: v(n, 0.3).iter().map(|x| x - 2.5).collect(),
        values: v(n, 1.0),
        advantages: v(n, 1.0),
        returns: v(n, 1.0),
    };
    let idx: Vec<usize> = (0..n).rev().collect();
    let (_, g) = ppo.loss_and_gradient(&rollout, &idx).unwrap();
    let (np, nv) = (
        ppo.params_mut(PpoParams::Policy).len(),
        ppo.params_mut(PpoParams::Value).len(),
    );
    let h = 1e-3f32;
    let mut pick = Rng::new(8);
    for (which, offset, len) in [
        (PpoParams::Policy, 0, np),
        (PpoParams::LogStd, np, a),
        (PpoParams::Value, np + a, nv),
    ] {
        for _ in 0..20.min(len * 2) {
            let k = pick.below(len);
            let mut loss_at = |delta: f32| {
                let original = ppo.params_mut(which)[k];
                ppo.params_mut(which)[k] = original + delta;
                let l = ppo.loss_and_gradient(&rollout, &idx).unwrap().0;
                ppo.params_mut(which)[k] = original;
                l
            };
            let fd = central_difference(|delta| loss_at(delta as f32), f64::from(h));
            let analytic = f64::from(g[offset + k]);
            assert_agrees(&format!("{which:?}[{k}]"), fd, analytic, 2e-2, 5e-4);
        }
    }
}

/// The short run the determinism and resume tests share.
const OVERRIDES: &[&str] = &[
    "n_envs=2",
    "n_steps=64",
    "batch_size=32",
    "n_epochs=2",
    "eval_every=256",
    "eval_episodes=1",
    "checkpoint_every=256",
    "normalize_obs=true",
    "normalize_reward=true",
];

fn request(out: &Path, total_steps: u64, resume: bool) -> RunRequest {
    step_request("ppo", "Pendulum-v1", OVERRIDES, 6, out, total_steps, resume)
}

#[test]
fn same_metrics_on_one_and_two_threads_and_resume_equals_uninterrupted() {
    let tmp = tempfile::tempdir().unwrap();
    let (one, two, parts) = (
        tmp.path().join("one"),
        tmp.path().join("two"),
        tmp.path().join("parts"),
    );
    let a = in_pool(1, || run(&request(&one, 1024, false)).unwrap());
    in_pool(2, || run(&request(&two, 1024, false)).unwrap());
    assert_eq!(metrics(&one), metrics(&two));
    assert_eq!(metrics(&one).lines().count(), 5);
    run(&request(&parts, 512, false)).unwrap();
    let resumed = run(&request(&parts, 1024, true)).unwrap();
    assert_eq!(metrics(&parts), metrics(&one));
    assert_eq!(resumed.final_eval_return, a.final_eval_return);
}

/// PPO learns Pendulum-v1 with the built-in (rl-zoo) config: mean evaluation return
/// ≥ −400 after 100,000 steps for seed 0.
#[test]
#[ignore = "minutes in release mode; run with --release -- --ignored"]
fn learns_pendulum() {
    let tmp = tempfile::tempdir().unwrap();
    let mut r = request(&tmp.path().join("run"), 100_000, false);
    r.overrides.clear();
    let s = run(&r).unwrap();
    eprintln!(
        "best {:.1}, final {:.1}, {:.0} steps/s",
        s.best_eval_return, s.final_eval_return, s.steps_per_second
    );
    assert!(s.final_eval_return >= -400.0, "{}", s.final_eval_return);
}
