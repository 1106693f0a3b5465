//! IDAC: its hand-written gradients against finite differences (the critics' quantile
//! Huber loss, the actor's loss with eq. 4.16's stop-gradient, η's loss) for every
//! variant of Table 4.2, the entropy bound of Lemma 6, identical metrics on 1 and 2 threads, and a
//! resumed run equal to an uninterrupted one.

use std::path::Path;

use probrl_agents::idac::{Idac, IdacConfig, IdacParams, Variant, mixture_log_density};
use probrl_agents::registry::{RunRequest, run};
use probrl_estimators::Rng;
use probrl_nn::NetBackend;
use probrl_nn::gradcheck::{assert_agrees, central_difference};

mod common;
use common::{assert_gradients_close, in_pool, metrics, random_batch, step_request};

fn small(variant: Variant) -> IdacConfig {
    IdacConfig {
        variant,
        hidden: vec![12, 12],
        noise_dim: 2,
        critic_samples: 5,
        policy_actions: 4,
        entropy_samples: 3,
        alpha: 0.4,
        ..IdacConfig::default()
    }
}

/// (L(θ + hv) − L(θ − hv))/2h against g·v along random unit directions v (short steps:
/// the quantile loss has kinks where two samples swap ranks).
fn check_directional(
    name: &str,
    analytic: &[f32],
    mut loss_at: impl FnMut(&[f32]) -> f64,
    params: &[f32],
) {
    let mut rng = Rng::new(31);
    let h = 2e-3f32;
    let norm = analytic
        .iter()
        .map(|g| f64::from(g * g))
        .sum::<f64>()
        .sqrt();
    for trial in 0..6 {
        let v: Vec<f32> = (0..params.len()).map(|_| rng.normal() as f32).collect();
        let len = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        let v: Vec<f32> = v.iter().map(|x| x / len).collect();
        let shifted =
            |s: f32| -> Vec<f32> { params.iter().zip(&v).map(|(p, d)| p + s * d).collect() };
        let fd = central_difference(|delta| loss_at(&shifted(delta as f32)), f64::from(h));
        let g: f64 = analytic.iter().zip(&v).map(|(a, d)| f64::from(a * d)).sum();
        let what = format!("{name}, direction {trial}");
        assert_agrees(&what, fd, g, 2e-2, 2e-3 * norm + 1e-6);
    }
}

#[test]
fn gradients_match_finite_differences_for_every_variant() {
    let (d, a, m) = (3, 2, 5);
    for variant in [
        Variant::Idac,
        Variant::IdacGaussian,
        Variant::IdacSingle,
        Variant::SacJ,
    ] {
        let config = small(variant);
        let mut idac = Idac::new(&config, d, a, 4, &NetBackend::Dense);
        let mut rng = Rng::new(9);
        let batch = random_batch(&mut rng, m, d, a);
        let noise = idac.draw_noise(m, &mut rng);
        let grads = idac.gradients(&batch, &noise).unwrap();
        let (critic_grads, actor_grad, alpha_grad) = (grads.critics, grads.actor, grads.log_alpha);
        // Critics: their loss against the fixed targets.
        let y = idac.targets(&batch, &noise);
        for (z, g) in critic_grads.iter().enumerate() {
            let theta = idac.params_mut(IdacParams::Critic(z)).to_vec();
            check_directional(
                &format!("{variant:?} critic {z}"),
                g,
                |p| {
                    idac.params_mut(IdacParams::Critic(z)).copy_from_slice(p);
                    let l = idac.critic_losses(&batch, &noise, &y).unwrap()[z];
                    idac.params_mut(IdacParams::Critic(z))
                        .copy_from_slice(&theta);
                    l
                },
                &theta,
            );
        }
        // Actor: the semi-implicit one through its actions only (components held at θ).
        let theta = idac.params_mut(IdacParams::Actor).to_vec();
        let held = theta.clone();
        check_directional(
            &format!("{variant:?} actor"),
            &actor_grad,
            |p| {
                idac.params_mut(IdacParams::Actor).copy_from_slice(p);
                let l = idac
                    .actor_loss_and_gradient(&batch, &noise, Some(&held))
                    .unwrap()
                    .0;
                idac.params_mut(IdacParams::Actor).copy_from_slice(&theta);
                l
            },
            &theta,
        );
        // η: J(η) = η·mean(−log π̂ − H̄) is linear in η.
        let (_, _, log_pi) = idac.actor_loss_and_gradient(&batch, &noise, None).unwrap();
        if log_pi.is_empty() {
            // No density (deterministic, implicit): no entropy term, no η step.
            assert_eq!(alpha_grad, 0.0, "{variant:?}");
            continue;
        }
        let want = log_pi.iter().map(|l| -l + a as f64).sum::<f64>() / log_pi.len() as f64;
        assert!((f64::from(alpha_grad) - want).abs() < 1e-5 * (1.0 + want.abs()));
    }
}

#[test]
fn the_entropy_bound_of_lemma_6_decreases_in_l_towards_the_negative_entropy() {
    // u | ξ ~ N(1.5ξ, 0.5²), ξ ~ N(0, 1): the marginal is N(0, 2.5); the tanh Jacobian is
    // common to both densities, so H_L − H = E[log π̂_L(u) − log N(u; 0, 2.5)].
    let mut rng = Rng::new(5);
    let log_std = 0.5f32.ln();
    let exact = |u: f64| -0.5 * u * u / 2.5 - 0.5 * (2.0 * std::f64::consts::PI * 2.5).ln();
    let jacobian = |u: f64| 2.0 * (std::f64::consts::LN_2 - u - (-2.0 * u).exp().ln_1p());
    let n = 20_000;
    let mut gaps = Vec::new();
    for l in [0usize, 1, 4, 20, 200] {
        let mut diffs = Vec::with_capacity(n);
        for _ in 0..n {
            let xi: Vec<f32> = (0..=l).map(|_| rng.normal() as f32).collect();
            let u = 1.5 * f64::from(xi[0]) + 0.5 * rng.normal();
            let comps: Vec<[f32; 2]> = xi.iter().map(|x| [1.5 * x, log_std]).collect();
            let parts: Vec<&[f32]> = comps.iter().map(|c| c.as_slice()).collect();
            let (lp, _) = mixture_log_density(&[u], &parts);
            diffs.push(lp + jacobian(u) - exact(u));
        }
        let mean = diffs.iter().sum::<f64>() / n as f64;
        let var = diffs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        gaps.push((l, mean, (var / n as f64).sqrt()));
    }
    for w in gaps.windows(2) {
        let ((l0, g0, s0), (l1, g1, s1)) = (w[0], w[1]);
        assert!(
            g0 > g1 - 3.0 * (s0 + s1),
            "H_{l0} − H = {g0} < H_{l1} − H = {g1}"
        );
    }
    assert!(
        gaps[0].1 > 0.5,
        "L = 0 is far from the entropy: {:?}",
        gaps[0]
    );
    let (_, last, se) = gaps[gaps.len() - 1];
    assert!(
        last > -3.0 * se && last < 0.02,
        "L = 200: gap {last} ± {se}"
    );
}

/// The short run the determinism and resume tests share.
const OVERRIDES: &[&str] = &[
    "hidden=[16, 16]",
    "critic_samples=4",
    "policy_actions=3",
    "entropy_samples=2",
    "learning_starts=100",
    "batch_size=16",
    "eval_every=150",
    "eval_episodes=1",
    "checkpoint_every=150",
];

fn request(out: &Path, total_steps: u64, resume: bool) -> RunRequest {
    step_request(
        "idac",
        "Pendulum-v1",
        OVERRIDES,
        3,
        out,
        total_steps,
        resume,
    )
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
    assert_eq!(a.updates, 350);
    let parts = tmp.path().join("parts");
    run(&request(&parts, 300, false)).unwrap();
    let resumed = run(&request(&parts, 450, true)).unwrap();
    assert_eq!(metrics(&parts), metrics(&one));
    assert_eq!(resumed.best_eval_return, a.best_eval_return);
}

#[test]
fn bad_settings_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let mut r = request(&tmp.path().join("x"), 10, false);
    r.overrides.push("variant=sdpgg".into());
    let e = run(&r).unwrap_err().to_string();
    assert!(e.contains("variant"), "{e}");
    let mut r = request(&tmp.path().join("y"), 10, false);
    r.overrides.push("noise_dim=0".into());
    let e = run(&r).unwrap_err().to_string();
    assert!(e.contains("noise_dim"), "{e}");
    let mut r = request(&tmp.path().join("z"), 10, false);
    r.env_id = "CartPole-v1".into();
    assert!(run(&r).is_err());
}

#[test]
fn the_burn_backend_gives_the_dense_gradients() {
    // The GPU path (--device cuda) runs this same update on Burn; its CPU backend must
    // agree with the dense networks to f32 rounding.
    let (d, a, m) = (3, 2, 6);
    let burn = NetBackend::from_name("burn-cpu").unwrap();
    for variant in [Variant::Idac, Variant::SdpgTwin] {
        let config = small(variant);
        let mut rng = Rng::new(2);
        let batch = random_batch(&mut rng, m, d, a);
        let mut dense = Idac::new(&config, d, a, 4, &NetBackend::Dense);
        let noise = dense.draw_noise(m, &mut rng);
        let mut on_burn = Idac::new(&config, d, a, 4, &burn);
        let want = dense.gradients(&batch, &noise).unwrap();
        let got = on_burn.gradients(&batch, &noise).unwrap();
        let all = |g: &probrl_agents::idac::StepGradients| {
            let mut v = g.critics.clone();
            v.push(g.actor.clone());
            v
        };
        assert_gradients_close(&all(&want), &all(&got));
    }
}
