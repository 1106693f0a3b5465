//! TQC: its hand-written gradients against finite differences of its losses (critics
//! with their quantile loss by position, the actor on the mean of the atoms, α),
//! identical metrics on 1 and 2 threads, a resumed run equal to an uninterrupted one,
//! clear errors for settings it cannot train with, and — behind `--ignored` (release
//! build: `cargo test --release -p probrl-agents --test tqc -- --ignored`) — learning
//! on Pendulum-v1.

use std::path::Path;

use probrl_agents::registry::{RunRequest, run};
use probrl_agents::tqc::{Tqc, TqcConfig, TqcParams};
use probrl_estimators::Rng;
use probrl_nn::NetBackend;
use probrl_nn::gradcheck::central_difference;

mod common;
use common::{check_sampled_gradient, in_pool, metrics, random_batch, step_request};

#[test]
fn gradients_match_finite_differences_of_the_losses() {
    let config = TqcConfig {
        hidden: vec![16, 16],
        alpha: 0.3,
        n_critics: 3,
        n_quantiles: 5,
        top_quantiles_to_drop_per_net: 1,
        ..TqcConfig::default()
    };
    let (d, a, b) = (3, 2, 6);
    let mut tqc = Tqc::new(&config, d, a, 4, &NetBackend::Dense);
    let mut rng = Rng::new(9);
    let batch = random_batch(&mut rng, b, d, a);
    let eps_pi: Vec<f32> = (0..b * a).map(|_| rng.normal() as f32).collect();
    let eps_next: Vec<f32> = (0..b * a).map(|_| rng.normal() as f32).collect();
    let grads = tqc.gradients(&batch, &eps_pi, &eps_next).unwrap();
    assert_eq!(grads.len(), 5, "three critics, the actor, log α");
    // (parameters, which loss: 0 critic, 1 actor, 2 α, the analytic gradient).
    let cases = [
        (TqcParams::Critic(0), 0, &grads[0]),
        (TqcParams::Critic(1), 0, &grads[1]),
        (TqcParams::Critic(2), 0, &grads[2]),
        (TqcParams::Actor, 1, &grads[3]),
        (TqcParams::LogAlpha, 2, &grads[4]),
    ];
    let h = 1e-3f32;
    let mut checked = 0;
    for (which, loss_index, analytic) in cases {
        let what = format!("{which:?}");
        checked += check_sampled_gradient(&what, analytic, h, (3e-2, 3e-4), |k, delta| {
            let original = tqc.params_mut(which)[k];
            tqc.params_mut(which)[k] = original + delta;
            let l = tqc.losses(&batch, &eps_pi, &eps_next);
            tqc.params_mut(which)[k] = original;
            [l.0, l.1, l.2][loss_index]
        });
    }
    assert!(checked >= 101, "{checked}");
}

#[test]
fn a_wrong_critic_gradient_is_caught() {
    // The comparison above can fail: a critic gradient 10% off disagrees with the finite
    // differences on most parameters.
    let config = TqcConfig {
        hidden: vec![8],
        n_quantiles: 4,
        top_quantiles_to_drop_per_net: 1,
        ..TqcConfig::default()
    };
    let (d, a, b) = (2, 1, 4);
    let mut tqc = Tqc::new(&config, d, a, 1, &NetBackend::Dense);
    let mut rng = Rng::new(3);
    let batch = random_batch(&mut rng, b, d, a);
    let eps: Vec<f32> = (0..b * a).map(|_| rng.normal() as f32).collect();
    let grads = tqc.gradients(&batch, &eps, &eps).unwrap();
    let n = tqc.params_mut(TqcParams::Critic(0)).len();
    let mut mismatched = 0;
    for (k, &analytic) in grads[0].iter().enumerate() {
        let original = tqc.params_mut(TqcParams::Critic(0))[k];
        let mut at = |delta: f64| {
            tqc.params_mut(TqcParams::Critic(0))[k] = original + delta as f32;
            let l = tqc.losses(&batch, &eps, &eps).0;
            tqc.params_mut(TqcParams::Critic(0))[k] = original;
            l
        };
        let fd = central_difference(&mut at, 1e-3);
        let wrong = 1.1 * f64::from(analytic);
        if !probrl_nn::gradcheck::agrees(fd, wrong, 3e-2, 3e-4) {
            mismatched += 1;
        }
    }
    assert!(
        mismatched > n / 4,
        "a 10% error went unseen: {mismatched} of {n}"
    );
}

/// The short run the determinism and resume tests share.
const OVERRIDES: &[&str] = &[
    "hidden=[32, 32]",
    "learning_starts=100",
    "batch_size=32",
    "n_quantiles=5",
    "eval_every=150",
    "eval_episodes=1",
    "checkpoint_every=150",
];

fn request(out: &Path, total_steps: u64, resume: bool) -> RunRequest {
    step_request("tqc", "Pendulum-v1", OVERRIDES, 3, out, total_steps, resume)
}

#[test]
fn same_metrics_on_one_and_two_threads_and_resume_equals_uninterrupted() {
    let tmp = tempfile::tempdir().unwrap();
    let (one, two) = (tmp.path().join("one"), tmp.path().join("two"));
    let a = in_pool(1, || run(&request(&one, 450, false)).unwrap());
    let b = in_pool(2, || run(&request(&two, 450, false)).unwrap());
    assert_eq!(metrics(&one), metrics(&two));
    assert_eq!(a.final_eval_return, b.final_eval_return);
    assert_eq!(a.updates, 350);
    let parts = tmp.path().join("parts");
    run(&request(&parts, 300, false)).unwrap();
    let resumed = run(&request(&parts, 450, true)).unwrap();
    assert_eq!(metrics(&parts), metrics(&one));
    assert_eq!(resumed.final_eval_return, a.final_eval_return);
}

#[test]
fn settings_it_cannot_train_with_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let mut r = request(&tmp.path().join("a"), 100, false);
    r.overrides.push("top_quantiles_to_drop_per_net=5".into());
    let e = run(&r).unwrap_err().to_string();
    assert!(e.contains("leaves no target atoms"), "{e}");
    let mut r = request(&tmp.path().join("b"), 100, false);
    r.overrides.push("n_critics=0".into());
    assert!(run(&r).unwrap_err().to_string().contains("n_critics"));
    let mut r = request(&tmp.path().join("c"), 100, false);
    r.env_id = "CartPole-v1".into();
    assert!(run(&r).unwrap_err().to_string().contains("Box"));
}

#[test]
#[ignore = "learning check: a few minutes in a release build"]
fn learns_pendulum() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("tqc");
    // The built-in Pendulum-v1 file's settings.
    let summary = run(&step_request(
        "tqc",
        "Pendulum-v1",
        &[],
        0,
        &out,
        10_000,
        false,
    ))
    .unwrap();
    assert!(
        summary.best_eval_return > -400.0,
        "best evaluation {}",
        summary.best_eval_return
    );
}
