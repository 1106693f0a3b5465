//! TD3: its hand-written gradients against finite differences of its losses, identical
//! metrics on 1 and 2 threads with resume equal to an uninterrupted run, and — behind
//! `--ignored` (release build) — the learning target on Pendulum-v1.

use std::path::Path;

use probrl_agents::registry::{RunRequest, run};
use probrl_agents::td3::{Td3, Td3Config, Td3Params};
use probrl_estimators::Rng;
use probrl_nn::NetBackend;
use probrl_nn::gradcheck::{assert_agrees, central_difference};

mod common;
use common::{assert_gradients_close, in_pool, metrics, random_batch, step_request};

#[test]
fn gradients_match_finite_differences_of_the_losses() {
    let config = Td3Config {
        hidden: vec![16, 16],
        ..Td3Config::default()
    };
    let (d, a, b) = (3, 2, 6);
    let mut td3 = Td3::new(&config, d, a, 4, &NetBackend::Dense);
    let mut rng = Rng::new(9);
    let batch = random_batch(&mut rng, b, d, a);
    let eps: Vec<f32> = (0..b * a).map(|_| rng.normal() as f32).collect();
    let grads = td3.gradients(&batch, &eps).unwrap();
    let h = 2e-3f32;
    for (which, loss_index, analytic) in [
        (Td3Params::Critic1, 0, &grads[0]),
        (Td3Params::Critic2, 0, &grads[1]),
        (Td3Params::Actor, 1, &grads[2]),
    ] {
        let n = td3.params_mut(which).len();
        let mut pick = Rng::new(23);
        for _ in 0..25 {
            let k = pick.below(n);
            let mut loss_at = |delta: f32| {
                let original = td3.params_mut(which)[k];
                td3.params_mut(which)[k] = original + delta;
                let l = td3.losses(&batch, &eps);
                td3.params_mut(which)[k] = original;
                [l.0, l.1][loss_index]
            };
            let fd = central_difference(|delta| loss_at(delta as f32), f64::from(h));
            let g = f64::from(analytic[k]);
            assert_agrees(&format!("{which:?}[{k}]"), fd, g, 2e-2, 2e-4);
        }
    }
}

/// The short run the determinism and resume tests share.
const OVERRIDES: &[&str] = &[
    "hidden=[32, 32]",
    "learning_starts=100",
    "batch_size=32",
    "eval_every=150",
    "eval_episodes=1",
    "checkpoint_every=150",
];

fn request(out: &Path, total_steps: u64, resume: bool) -> RunRequest {
    step_request("td3", "Pendulum-v1", OVERRIDES, 5, out, total_steps, resume)
}

#[test]
fn same_metrics_on_one_and_two_threads_and_resume_equals_uninterrupted() {
    let tmp = tempfile::tempdir().unwrap();
    let (one, two, parts) = (
        tmp.path().join("one"),
        tmp.path().join("two"),
        tmp.path().join("parts"),
    );
    let a = in_pool(1, || run(&request(&one, 450, false)).unwrap());
    in_pool(2, || run(&request(&two, 450, false)).unwrap());
    assert_eq!(metrics(&one), metrics(&two));
    run(&request(&parts, 300, false)).unwrap();
    let resumed = run(&request(&parts, 450, true)).unwrap();
    assert_eq!(metrics(&parts), metrics(&one));
    assert_eq!(resumed.final_eval_return, a.final_eval_return);
}

/// The learning target: a mean evaluation return ≥ −200 within 20,000 steps (at
/// some evaluation, every 1,000 steps over 5 deterministic episodes) for seeds 0, 1, 2 (the built-in Pendulum config).
#[test]
#[ignore = "minutes in release mode; run with --release -- --ignored"]
fn solves_pendulum_within_20k_steps() {
    let tmp = tempfile::tempdir().unwrap();
    for seed in 0..3 {
        let mut r = request(&tmp.path().join(seed.to_string()), 20_000, false);
        r.overrides.clear();
        r.seed = seed;
        let s = run(&r).unwrap();
        eprintln!(
            "seed {seed}: best {:.1}, final {:.1}, {:.0} steps/s",
            s.best_eval_return, s.final_eval_return, s.steps_per_second
        );
        assert!(
            s.best_eval_return >= -200.0,
            "seed {seed}: {}",
            s.best_eval_return
        );
    }
}

/// TD3's gradients on the Burn backend equal the dense ones to f32 rounding.
#[test]
fn the_burn_backend_gives_the_dense_gradients() {
    let config = Td3Config {
        hidden: vec![64, 64],
        ..Td3Config::default()
    };
    let (d, a, b) = (5, 3, 64);
    let burn = NetBackend::from_name("burn-cpu").unwrap();
    let mut dense = Td3::new(&config, d, a, 4, &NetBackend::Dense);
    let mut on_burn = Td3::new(&config, d, a, 4, &burn);
    let mut rng = Rng::new(9);
    let batch = random_batch(&mut rng, b, d, a);
    let eps: Vec<f32> = (0..b * a).map(|_| rng.normal() as f32).collect();
    let want = dense.gradients(&batch, &eps).unwrap();
    let got = on_burn.gradients(&batch, &eps).unwrap();
    assert_gradients_close(&want, &got);
}
