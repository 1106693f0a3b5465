//! DPQ (§5.2.1): the mask network's hand-written gradient of −J(φ) (Gaussian masks,
//! reparameterised, with the KL term) against finite differences of J(φ) at fixed
//! noise; identical metrics on 1 and 2 threads with resume equal to an uninterrupted
//! run, for both mask families. (The Bernoulli masks' ARM and RLOO gradients are
//! checked unbiased in `probrl-estimators`' tests.)

use std::path::Path;

use probrl_agents::dpq::{Dpq, DpqConfig, DpqParams, MaskNoise};
use probrl_agents::registry::{RunRequest, run};
use probrl_estimators::Rng;
use probrl_nn::NetBackend;
use probrl_nn::gradcheck::{assert_agrees, central_difference};

mod common;
use common::{in_pool, metrics, random_batch, step_request};

#[test]
fn the_gaussian_mask_gradient_matches_finite_differences() {
    let config = DpqConfig {
        hidden: vec![16, 16],
        kl_weight: 0.5,
        ..DpqConfig::default()
    };
    let (d, a, b) = (3, 2, 6);
    let mut dpq = Dpq::new(&config, d, a, 4, &NetBackend::Dense);
    let mut rng = Rng::new(9);
    let batch = random_batch(&mut rng, b, d, a);
    // Small ξ keeps the masked actions inside [−1, 1], away from the clip's kinks.
    let noise = MaskNoise {
        values: (0..b * a).map(|_| 0.3 * rng.normal() as f32).collect(),
    };
    let analytic = dpq.mask_gradient(&batch, &noise).unwrap();
    let n = dpq.params_mut(DpqParams::Masks).len();
    let mut pick = Rng::new(23);
    for _ in 0..30 {
        let k = pick.below(n);
        let mut loss_at = |delta: f32| {
            let original = dpq.params_mut(DpqParams::Masks)[k];
            dpq.params_mut(DpqParams::Masks)[k] = original + delta;
            let (objective, _) = dpq.mask_objective(&batch, &noise);
            dpq.params_mut(DpqParams::Masks)[k] = original;
            -objective
        };
        let fd = central_difference(|delta| loss_at(delta as f32), 2e-3);
        assert_agrees(
            &format!("Masks[{k}]"),
            fd,
            f64::from(analytic[k]),
            2e-2,
            2e-4,
        );
    }
}

/// The short run the determinism and resume tests share.
const OVERRIDES: &[&str] = &[
    "hidden=[32, 32]",
    "learning_starts=100",
    "batch_size=32",
    "candidates=4",
    "eval_every=150",
    "eval_episodes=1",
    "checkpoint_every=150",
];

fn request(out: &Path, total_steps: u64, resume: bool, mask: &str) -> RunRequest {
    let mut r = step_request("dpq", "Pendulum-v1", OVERRIDES, 5, out, total_steps, resume);
    r.overrides.push(format!("mask=\"{mask}\""));
    r
}

#[test]
fn same_metrics_on_one_and_two_threads_and_resume_equals_uninterrupted() {
    for mask in ["gaussian", "bernoulli"] {
        let tmp = tempfile::tempdir().unwrap();
        let (one, two, parts) = (
            tmp.path().join("one"),
            tmp.path().join("two"),
            tmp.path().join("parts"),
        );
        let a = in_pool(1, || run(&request(&one, 450, false, mask)).unwrap());
        in_pool(2, || run(&request(&two, 450, false, mask)).unwrap());
        assert_eq!(metrics(&one), metrics(&two), "{mask}");
        run(&request(&parts, 300, false, mask)).unwrap();
        let resumed = run(&request(&parts, 450, true, mask)).unwrap();
        assert_eq!(metrics(&parts), metrics(&one), "{mask}");
        assert_eq!(resumed.final_eval_return, a.final_eval_return, "{mask}");
        assert!(a.final_eval_return.is_finite(), "{mask}");
    }
}
