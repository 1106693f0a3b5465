//! TRPO and CARSM-TRPO: the Fisher-vector products equal the explicit Fisher matrix
//! times v (and the KL's curvature), every accepted step keeps the mean KL within
//! δ, and runs give identical metrics on 1 and 2 threads and after a resume.

mod common;

use probrl_agents::episodic::EnvShape;
use probrl_agents::registry::{RunRequest, run};
use probrl_agents::trpo::{PolicyKind, Trpo, TrpoConfig};
use probrl_envs::Space;
use probrl_estimators::Rng;

fn small_policy(space: Space, policy: PolicyKind) -> (Trpo, Vec<f64>, usize) {
    let config = TrpoConfig {
        hidden: vec![5],
        categories: 3,
        policy,
        log_std_init: -0.3,
        ..TrpoConfig::default()
    };
    let env = EnvShape {
        obs_dim: 3,
        action_space: space,
    };
    let agent = Trpo::new(&config, &env, 4).unwrap();
    let n = 7;
    let mut rng = Rng::new(1);
    let obs: Vec<f64> = (0..n * 3).map(|_| rng.normal()).collect();
    (agent, obs, n)
}

#[test]
fn fisher_vector_products_equal_the_explicit_fisher_matrix() {
    for (space, policy) in [
        (Space::uniform_box(-1.0, 1.0, 2), PolicyKind::Discrete),
        (Space::Discrete { n: 4 }, PolicyKind::Discrete),
        (Space::uniform_box(-1.0, 1.0, 2), PolicyKind::Gaussian),
    ] {
        let (mut agent, obs, n) = small_policy(space, policy);
        let p = agent.params().len();
        let f = agent.fisher_matrix(&obs, n).unwrap();
        let mut rng = Rng::new(9);
        for _ in 0..3 {
            let v: Vec<f32> = (0..p).map(|_| rng.normal() as f32).collect();
            let fv = agent.fisher_product(&obs, n, &v).unwrap();
            for i in 0..p {
                let explicit: f64 = (0..p).map(|j| f[i * p + j] * v[j] as f64).sum();
                let tol = 1e-4 * (1.0 + explicit.abs());
                assert!(
                    (explicit - fv[i] as f64).abs() < tol,
                    "{policy:?} [{i}]: explicit {explicit} vs product {}",
                    fv[i]
                );
            }
            // The Fisher is the KL's Hessian: KL(θ ‖ θ + h v) ≈ ½ h² vᵀ (H) v.
            let damping = TrpoConfig::default().cg_damping;
            let vhv: f64 = v
                .iter()
                .zip(&fv)
                .map(|(&a, &b)| a as f64 * b as f64)
                .sum::<f64>()
                - damping * v.iter().map(|&a| (a as f64).powi(2)).sum::<f64>();
            let h = 1e-2;
            let theta: Vec<f32> = agent
                .params()
                .iter()
                .zip(&v)
                .map(|(&t, &d)| t + h as f32 * d)
                .collect();
            let kl = agent.mean_kl_to(&obs, n, &theta);
            let predicted = 0.5 * h * h * vhv;
            assert!(
                (kl - predicted).abs() < 0.05 * predicted.abs() + 1e-7,
                "{policy:?}: KL {kl} vs ½h²vᵀHv {predicted}"
            );
        }
    }
}

/// A small run of `algo` on `env` with 256-step updates.
fn request(algo: &str, env: &str, out: &std::path::Path, steps: u64) -> RunRequest {
    let mut overrides = vec![
        "n_steps=256",
        "eval_every=256",
        "checkpoint_every=512",
        "hidden=[16, 16]",
    ];
    if algo == "carsm-trpo" {
        // A key of CARSM's gradient only (TRPO's refuses it).
        overrides.push("critic_steps=5");
    }
    common::step_request(algo, env, &overrides, 6, out, steps, false)
}

fn column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("no {name}"));
    lines
        .map(|l| l.split(',').nth(i).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn every_step_keeps_the_kl_bound_and_runs_are_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    for (algo, env) in [
        ("trpo", "Pendulum-v1"),
        ("trpo", "CartPole-v1"),
        ("carsm-trpo", "CartPole-v1"),
    ] {
        let mut outputs = Vec::new();
        for threads in [1, 2] {
            let out = dir.path().join(format!("{algo}-{env}-{threads}"));
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| run(&request(algo, env, &out, 1024)).unwrap());
            outputs.push(common::metrics(&out));
        }
        assert_eq!(outputs[0], outputs[1], "{algo} {env}: 1 vs 2 threads");
        let kl = column(&outputs[0], "charts/kl");
        let fraction = column(&outputs[0], "charts/step_fraction");
        assert_eq!(kl.len(), 4, "{algo} {env}: one row per update");
        assert!(
            kl.iter().all(|&k| (0.0..=0.01).contains(&k)),
            "{algo} {env}: KL {kl:?}"
        );
        assert!(
            fraction.iter().any(|&f| f > 0.0),
            "{algo} {env}: no step accepted"
        );
        // Interrupted after two updates, then resumed.
        let part = dir.path().join(format!("{algo}-{env}-part"));
        run(&request(algo, env, &part, 512)).unwrap();
        let mut resumed = request(algo, env, &part, 1024);
        resumed.resume = true;
        run(&resumed).unwrap();
        assert_eq!(
            common::metrics(&part),
            outputs[0],
            "{algo} {env}: resumed run differs"
        );
    }
}

#[test]
fn carsm_trpo_refuses_a2c_gradients_and_gaussian_policies() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = request("carsm-trpo", "CartPole-v1", &dir.path().join("x"), 256);
    r.overrides.retain(|o| !o.starts_with("critic_steps"));
    r.overrides.push("gradient=\"a2c\"".into());
    let e = run(&r).unwrap_err().to_string();
    assert!(e.contains("probrl train trpo"), "{e}");
    let mut r = request("trpo", "Pendulum-v1", &dir.path().join("y"), 256);
    r.overrides.push("gradient=\"carsm\"".into());
    let e = run(&r).unwrap_err().to_string();
    assert!(e.contains("policy = \"discrete\""), "{e}");
}
