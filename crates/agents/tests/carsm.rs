//! CARSM (Ch. 3) as a whole agent: it finds the best joint action of a
//! two-dimensional discretised bandit, gives identical metrics for any thread count,
//! and a resumed run equals an uninterrupted one.

mod common;

use probrl_agents::TrainError;
use probrl_agents::carsm::{Carsm, CarsmConfig};
use probrl_agents::episodic::EnvShape;
use probrl_agents::registry::{RunRequest, run};
use probrl_envs::Env;

#[test]
fn carsm_finds_the_best_joint_action_of_a_discretised_bandit() {
    let mut env = common::ContinuousBandit::new(2);
    // Bins {−1, −0.5, 0, 0.5, 1}; the best joint action is (0.5, 0.5).
    let config = CarsmConfig {
        categories: 5,
        hidden: vec![16, 16],
        critic_steps: 20,
        n_steps: 64,
        target_samples: 100,
        ..CarsmConfig::default()
    };
    let shape = EnvShape {
        obs_dim: 1,
        action_space: env.action_space().clone(),
    };
    let mut agent = Carsm::new(&config, &shape, 11).unwrap();
    common::assert_learns_greedy_action(&mut agent, &mut env, 60, 64, &[1.0], &[0.5, 0.5]);
}

/// The small CARSM run of these tests on CartPole-v1.
fn request(out: &std::path::Path, steps: u64) -> RunRequest {
    common::step_request(
        "carsm",
        "CartPole-v1",
        &[
            "n_steps=128",
            "critic_steps=3",
            "eval_every=256",
            "checkpoint_every=256",
            "hidden=[16, 16]",
        ],
        2,
        out,
        steps,
        false,
    )
}

#[test]
fn carsm_metrics_are_identical_with_one_and_two_threads_and_after_a_resume() {
    let dir = tempfile::tempdir().unwrap();
    let mut outputs = Vec::new();
    for threads in [1, 2] {
        let out = dir.path().join(format!("t{threads}"));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| run(&request(&out, 1024)).unwrap());
        outputs.push(common::metrics(&out));
    }
    assert_eq!(outputs[0].lines().count(), 5, "{}", outputs[0]);
    assert_eq!(
        outputs[0], outputs[1],
        "metrics differ between 1 and 2 threads"
    );
    // Interrupted at 512 steps (the replay buffer, targets and λ are in the
    // checkpoint), then resumed.
    let part = dir.path().join("part");
    run(&request(&part, 512)).unwrap();
    let mut resumed = request(&part, 1024);
    resumed.resume = true;
    run(&resumed).unwrap();
    assert_eq!(common::metrics(&part), outputs[0], "resumed run differs");
}

#[test]
fn carsm_rejects_bad_settings_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let with = |set: &str| -> TrainError {
        let mut r = request(&dir.path().join("x"), 256);
        r.overrides.push(set.into());
        run(&r).unwrap_err()
    };
    assert!(with("categories=1").to_string().contains("categories"));
    assert!(with("tau=1.5").to_string().contains("tau"));
    let e = with("linear_lr_decay=true").to_string();
    assert!(e.contains("total_steps"), "{e}");
}
