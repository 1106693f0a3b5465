//! SAC: its hand-written gradients against finite differences of its losses, identical
//! metrics on 1 and 2 threads, a resumed run equal to an uninterrupted one (replay
//! buffer and environments included), clear errors for what it cannot drive, and —
//! behind `--ignored` (release build: `cargo test --release -p probrl-agents --test
//! sac -- --ignored`) — the learning target on Pendulum-v1.

use std::path::Path;

use probrl_agents::registry::{RunRequest, run};
use probrl_agents::sac::{Sac, SacConfig, SacParams};
use probrl_estimators::Rng;
use probrl_nn::NetBackend;

mod common;
use common::{
    assert_gradients_close, check_sampled_gradient, in_pool, metrics, random_batch, step_request,
};

#[test]
fn gradients_match_finite_differences_of_the_losses() {
    let config = SacConfig {
        hidden: vec![16, 16],
        alpha: 0.3,
        ..SacConfig::default()
    };
    let (d, a, b) = (3, 2, 6);
    let mut sac = Sac::new(&config, d, a, 4, &NetBackend::Dense);
    let mut rng = Rng::new(9);
    let batch = random_batch(&mut rng, b, d, a);
    let eps_pi: Vec<f32> = (0..b * a).map(|_| rng.normal() as f32).collect();
    let eps_next: Vec<f32> = (0..b * a).map(|_| rng.normal() as f32).collect();
    let grads = sac.gradients(&batch, &eps_pi, &eps_next).unwrap();
    // (parameters, which loss: 0 critic, 1 actor, 2 α, the analytic gradient).
    let cases = [
        (SacParams::Critic1, 0, &grads[0]),
        (SacParams::Critic2, 0, &grads[1]),
        (SacParams::Actor, 1, &grads[2]),
        (SacParams::LogAlpha, 2, &grads[3]),
    ];
    let h = 2e-3f32;
    let mut checked = 0;
    for (which, loss_index, analytic) in cases {
        let what = format!("{which:?}");
        checked += check_sampled_gradient(&what, analytic, h, (2e-2, 2e-4), |k, delta| {
            let original = sac.params_mut(which)[k];
            sac.params_mut(which)[k] = original + delta;
            let l = sac.losses(&batch, &eps_pi, &eps_next);
            sac.params_mut(which)[k] = original;
            [l.0, l.1, l.2][loss_index]
        });
    }
    assert!(checked >= 76);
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
    step_request("sac", "Pendulum-v1", OVERRIDES, 3, out, total_steps, resume)
}

#[test]
fn same_metrics_on_one_and_two_threads_and_resume_equals_uninterrupted() {
    let tmp = tempfile::tempdir().unwrap();
    let (one, two) = (tmp.path().join("one"), tmp.path().join("two"));
    let a = in_pool(1, || run(&request(&one, 450, false)).unwrap());
    let b = in_pool(2, || run(&request(&two, 450, false)).unwrap());
    assert_eq!(metrics(&one), metrics(&two));
    assert_eq!(a.final_eval_return, b.final_eval_return);
    assert_eq!(metrics(&one).lines().count(), 4);
    assert_eq!(a.env_steps, 450);
    assert_eq!(a.updates, 350);
    // Stopped at 300 steps (mid-episode: Pendulum's episodes are 200 steps), resumed.
    let parts = tmp.path().join("parts");
    run(&request(&parts, 300, false)).unwrap();
    assert!(
        run(&request(&parts, 450, false)).is_err(),
        "a second start is refused"
    );
    let resumed = run(&request(&parts, 450, true)).unwrap();
    assert_eq!(metrics(&parts), metrics(&one));
    assert_eq!(resumed.final_eval_return, a.final_eval_return);
    assert_eq!(resumed.best_eval_return, a.best_eval_return);
}

#[test]
fn discrete_actions_and_bad_settings_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let mut r = request(&tmp.path().join("a"), 100, false);
    r.env_id = "CartPole-v1".into();
    let e = run(&r).unwrap_err().to_string();
    assert!(
        e.contains("continuous (Box) action space") && e.contains("Discrete"),
        "{e}"
    );
    let mut r = request(&tmp.path().join("b"), 100, false);
    r.overrides.push("tua=0.1".into());
    let e = run(&r).unwrap_err().to_string();
    assert!(e.contains("did you mean `tau`"), "{e}");
    let mut r = request(&tmp.path().join("c"), 100, false);
    r.overrides.push("tau=0".into());
    assert!(run(&r).unwrap_err().to_string().contains("tau"));
    let mut r = request(&tmp.path().join("d"), 100, false);
    r.episodes = Some(3);
    assert!(run(&r).unwrap_err().to_string().contains("--total-steps"));
}

/// The learning target: a mean evaluation return ≥ −200 within 20,000 steps (at
/// some evaluation, every 1,000 steps over 5 deterministic episodes) for seeds 0, 1, 2 (the built-in Pendulum config: rl-zoo's settings).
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

/// The same agent code on the Burn backend (its flex CPU backend here; cuda takes the
/// same path): identical initial parameters, the same gradients to f32 rounding.
#[test]
fn the_burn_backend_gives_the_dense_gradients() {
    let config = SacConfig {
        hidden: vec![64, 64],
        alpha: 0.3,
        ..SacConfig::default()
    };
    let (d, a, b) = (5, 3, 64);
    let burn = NetBackend::from_name("burn-cpu").unwrap();
    let mut dense = Sac::new(&config, d, a, 4, &NetBackend::Dense);
    let mut on_burn = Sac::new(&config, d, a, 4, &burn);
    let mut rng = Rng::new(9);
    let batch = random_batch(&mut rng, b, d, a);
    let eps_pi: Vec<f32> = (0..b * a).map(|_| rng.normal() as f32).collect();
    let eps_next: Vec<f32> = (0..b * a).map(|_| rng.normal() as f32).collect();
    let want = dense.gradients(&batch, &eps_pi, &eps_next).unwrap();
    let got = on_burn.gradients(&batch, &eps_pi, &eps_next).unwrap();
    assert_gradients_close(&want, &got);
}

#[test]
fn a_run_on_the_burn_backend_trains_and_records_its_device() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("burn");
    let mut request = request(&out, 300, false);
    request.device = "burn-cpu".into();
    let summary = run(&request).unwrap();
    assert_eq!(summary.env_steps, 300);
    assert!(summary.final_eval_return.is_finite());
    let run_json = std::fs::read_to_string(out.join("run.json")).unwrap();
    assert!(run_json.contains("\"device\":\"burn-cpu\""), "{run_json}");
    // Resuming it on the dense backend is refused (the numbers would differ).
    let mut resumed = request.clone();
    (resumed.device, resumed.resume, resumed.total_steps) = ("cpu".into(), true, Some(450));
    assert!(run(&resumed).is_err());
    let mut bad = request.clone();
    bad.device = "tpu".into();
    bad.out = tmp.path().join("bad");
    let e = run(&bad).unwrap_err().to_string();
    assert!(e.contains("tpu") && e.contains("burn-cpu"), "{e}");
}
