//! The VAE's gradients against finite differences of the exact ELBO (K = 2, C = 3:
//! nine latent configurations, enumerated), and run determinism across thread counts.

use super::*;
use crate::vae::gradient::StepGradients;

fn tiny(estimator: VaeEstimator, kl: KlMode) -> VaeConfig {
    VaeConfig {
        latent_dims: 2,
        categories: 3,
        hidden: vec![5],
        kl,
        rloo_samples: 3,
        gumbel_samples: 1,
        ..VaeConfig::paper(estimator, 1)
    }
}

/// Two fixed binary "images".
fn images() -> Vec<f32> {
    (0..2 * PIXELS)
        .map(|i| f32::from((i * 7919 + i / 13) % 5 < 2))
        .collect()
}

/// Exact mean −ELBO of the images, Σ_z q(z|x) f(z) over all C^K vectors z.
fn exact_neg_elbo(model: &CategoricalVae, images: &[f32]) -> f64 {
    let (k, c) = (model.latent_dims, model.categories);
    let n = images.len() / PIXELS;
    let mut cache = DenseCache::default();
    let logits = model.encode(images, n, &mut cache);
    let configs: Vec<Vec<u8>> = (0..c * c)
        .map(|v| vec![(v % c) as u8, (v / c) as u8])
        .collect();
    let log_uniform = -(k as f64) * (c as f64).ln();
    let mut total = 0.0;
    for i in 0..n {
        let phi = &logits[i * k * c..(i + 1) * k * c];
        for z in &configs {
            let recon = model.reconstruct_all(z, images, &[i])[0];
            let log_q = log_probs(phi, z, c, k)[0];
            total += log_q.exp() * (recon + log_q - log_uniform);
        }
    }
    total / n as f64
}

/// Central differences of the exact −ELBO in the given parameters of network `net`.
fn finite_differences(model: &CategoricalVae, net: usize, params: &[usize]) -> Vec<f64> {
    let h = 1e-2f32;
    params
        .iter()
        .map(|&p| {
            let mut plus = model.clone();
            plus.networks_mut()[net].params_mut()[p] += h;
            let mut minus = model.clone();
            minus.networks_mut()[net].params_mut()[p] -= h;
            (exact_neg_elbo(&plus, &images()) - exact_neg_elbo(&minus, &images()))
                / (2.0 * h as f64)
        })
        .collect()
}

/// Mean and standard error over `draws` steps of the gradient coordinates `params`.
fn gradient_stats(
    model: &CategoricalVae,
    config: &VaeConfig,
    net: usize,
    params: &[usize],
    draws: u64,
) -> Vec<(f64, f64)> {
    let x = images();
    let mut sums = vec![(0.0, 0.0); params.len()];
    for d in 0..draws {
        let StepGradients { grads, .. } = model.gradients(config, &x, 0, d).unwrap();
        for (s, &p) in sums.iter_mut().zip(params) {
            let g = grads[net][p] as f64;
            s.0 += g;
            s.1 += g * g;
        }
    }
    let n = draws as f64;
    sums.iter()
        .map(|&(s, s2)| {
            let mean = s / n;
            let var = (s2 / n - mean * mean).max(0.0);
            (mean, (var / n).sqrt())
        })
        .collect()
}

/// The encoder's output biases and a few first-layer weights; every decoder bias.
fn checked_params(model: &CategoricalVae) -> (Vec<usize>, Vec<usize>) {
    let enc = model.encoder.params().len();
    let encoder: Vec<usize> = (enc - 4..enc).chain([3, 100, 2000]).collect();
    let dec = model.decoder.params().len();
    (encoder, (dec - 6..dec).collect())
}

#[test]
fn unbiased_estimators_match_finite_differences_of_the_exact_elbo() {
    let mut rng = Rng::new(7);
    let base = tiny(VaeEstimator::Arsm, KlMode::Sampled);
    let mut model = CategoricalVae::new(&base, &mut rng);
    // Larger output weights give the posterior some shape to differentiate.
    for p in model.encoder.params_mut() {
        *p *= 3.0;
    }
    let (enc_params, dec_params) = checked_params(&model);
    let enc_fd = finite_differences(&model, 0, &enc_params);
    let dec_fd = finite_differences(&model, 1, &dec_params);
    assert!(enc_fd.iter().any(|g| g.abs() > 0.1), "{enc_fd:?}");
    let cases = [
        (VaeEstimator::Reinforce, KlMode::Sampled, 20_000),
        (VaeEstimator::Rloo, KlMode::Analytic, 6_000),
        (VaeEstimator::Relax, KlMode::Sampled, 8_000),
        (VaeEstimator::Relax, KlMode::Analytic, 8_000),
        (VaeEstimator::Ar, KlMode::Sampled, 20_000),
        (VaeEstimator::Ars, KlMode::Sampled, 6_000),
        (VaeEstimator::Arsm, KlMode::Sampled, 3_000),
        (VaeEstimator::Arsm, KlMode::Analytic, 3_000),
    ];
    let mut relax_model = model.clone();
    relax_model.control_variate = Some(probrl_nn::DenseMlp::new_glorot(
        &[2 * 3 + PIXELS, 8, 1],
        probrl_nn::DenseActivation::LeakyRelu(0.2),
        &mut rng,
    ));
    for (estimator, kl, draws) in cases {
        let config = tiny(estimator, kl);
        let model = if estimator == VaeEstimator::Relax {
            &relax_model
        } else {
            &model
        };
        for (net, params, fd) in [(0, &enc_params, &enc_fd), (1, &dec_params, &dec_fd)] {
            let stats = gradient_stats(model, &config, net, params, draws);
            for ((mean, se), want) in stats.iter().zip(fd.iter()) {
                // 4.5 standard errors, plus the finite differences' own f32 error.
                let tolerance = 4.5 * se + 2e-3 * (1.0 + want.abs());
                assert!(
                    (mean - want).abs() <= tolerance,
                    "{} ({kl:?}) network {net}: mean {mean} ± {se}, exact {want}",
                    estimator.name()
                );
            }
        }
    }
}

#[test]
fn the_arsm_gradient_has_lower_variance_than_reinforce_here() {
    let mut rng = Rng::new(7);
    let model = CategoricalVae::new(&tiny(VaeEstimator::Arsm, KlMode::Sampled), &mut rng);
    let (enc_params, _) = checked_params(&model);
    let se = |e| {
        gradient_stats(&model, &tiny(e, KlMode::Sampled), 0, &enc_params, 2000)
            .iter()
            .map(|s| s.1)
            .sum::<f64>()
    };
    let (arsm, reinforce) = (se(VaeEstimator::Arsm), se(VaeEstimator::Reinforce));
    assert!(
        arsm < reinforce / 3.0,
        "ARSM {arsm} vs REINFORCE {reinforce}"
    );
}

#[test]
fn fast_bernoulli_log_likelihood_matches_the_direct_sum() {
    let logits: Vec<f32> = (0..PIXELS)
        .map(|i| ((i * 37) % 200) as f32 / 10.0 - 10.0)
        .collect();
    let x = images();
    let direct: f64 = logits
        .iter()
        .zip(&x)
        .map(|(&l, &xv)| {
            let t = if xv > 0.5 { -l as f64 } else { l as f64 };
            t.max(0.0) + (-t.abs()).exp().ln_1p()
        })
        .sum();
    let fast = neg_bernoulli_log_lik(&logits, &x[..PIXELS]);
    assert!((fast - direct).abs() < 1e-4, "{fast} vs {direct}");
}

#[test]
fn bernoulli_log_likelihood_side_by_side_gives_the_bits_of_one_block_at_a_time() {
    // Every length the models use (784 pixels, the network's 392 halves) and the edges.
    let one_at_a_time = |logits: &[f32], x: &[f32]| {
        (logits.chunks(32).zip(x.chunks(32)))
            .fold(0.0f64, |total, (l, xs)| total + block_neg_log_lik(l, xs))
    };
    let mut rng = Rng::new(7);
    for n in [0, 1, 31, 32, 255, 256, 257, 392, 512, 784] {
        let logits: Vec<f32> = (0..n).map(|_| (rng.normal() * 6.0) as f32).collect();
        let x: Vec<f32> = (0..n).map(|_| f32::from(rng.uniform() < 0.3)).collect();
        let (ours, reference) = (
            neg_bernoulli_log_lik(&logits, &x),
            one_at_a_time(&logits, &x),
        );
        assert_eq!(ours.to_bits(), reference.to_bits(), "n = {n}");
    }
}

#[test]
fn two_layer_gradients_are_finite_and_shaped() {
    for estimator in [VaeEstimator::Arsm, VaeEstimator::StGumbelSoftmax] {
        let config = VaeConfig {
            layers: 2,
            ..tiny(estimator, KlMode::Sampled)
        };
        let model = CategoricalVae::new(&config, &mut Rng::new(1));
        let step = model.gradients(&config, &images(), 0, 3).unwrap();
        assert_eq!(step.grads.len(), 4);
        for (g, (_, net)) in step.grads.iter().zip(model.networks()) {
            assert_eq!(g.len(), net.params().len());
            assert!(g.iter().all(|v| v.is_finite()));
            assert!(g.iter().any(|&v| v != 0.0), "{}", estimator.name());
        }
        assert!(step.stats.neg_elbo.is_finite() && step.stats.neg_elbo > 0.0);
    }
}

#[test]
fn unknown_estimators_and_bad_settings_are_refused_clearly() {
    let e = VaeEstimator::from_name("arsmm").unwrap_err().to_string();
    assert!(e.contains("did you mean `arsm`"), "{e}");
    let e = VaeConfig::paper(VaeEstimator::Reinforce, 2)
        .check()
        .unwrap_err()
        .to_string();
    assert!(e.contains("two-layer"), "{e}");
    let mut config = VaeConfig::paper(VaeEstimator::Arsm, 1);
    config.learning_rate = f64::NAN;
    assert!(config.check().is_err());
}

/// Exact −ELBO of the two-layer model, Σ_{z₁,z₂} q(z₁|x) q(z₂|z₁) f(z₁, z₂).
fn exact_neg_elbo_two_layers(model: &CategoricalVae, images: &[f32]) -> f64 {
    let (k, c) = (model.latent_dims, model.categories);
    let (q2, p1) = model.upper.as_ref().unwrap();
    let n = images.len() / PIXELS;
    let mut cache = DenseCache::default();
    let logits = model.encode(images, n, &mut cache);
    let configs: Vec<Vec<u8>> = (0..c * c)
        .map(|v| vec![(v % c) as u8, (v / c) as u8])
        .collect();
    let log_uniform = -(k as f64) * (c as f64).ln();
    let mut total = 0.0;
    for i in 0..n {
        let phi = &logits[i * k * c..(i + 1) * k * c];
        for z1 in &configs {
            let recon = model.reconstruct_all(z1, images, &[i])[0];
            let log_q1 = log_probs(phi, z1, c, k)[0];
            let logits2 = model.linear_logits(q2, z1, 1);
            for z2 in &configs {
                let log_q2 = log_probs(&logits2, z2, c, k)[0];
                let log_p1 = log_probs(&model.linear_logits(p1, z2, 1), z1, c, k)[0];
                total += (log_q1 + log_q2).exp() * (recon + log_q1 + log_q2 - log_p1 - log_uniform);
            }
        }
    }
    total / n as f64
}

#[test]
fn two_layer_arsm_matches_finite_differences_of_the_exact_elbo() {
    let config = VaeConfig {
        layers: 2,
        ..tiny(VaeEstimator::Arsm, KlMode::Sampled)
    };
    let mut model = CategoricalVae::new(&config, &mut Rng::new(21));
    for net in model.networks_mut() {
        for p in net.params_mut() {
            *p *= 3.0;
        }
    }
    let x = images();
    // Encoder output biases (network 0) and q(z₂|z₁) biases (network 2); p(z₁|z₂)
    // biases (network 3) have exact gradients too.
    for (net, draws) in [(0usize, 4000u64), (2, 4000), (3, 1000)] {
        let len = model.networks()[net].1.params().len();
        let params: Vec<usize> = (len - 4..len).collect();
        let h = 1e-2f32;
        let fd: Vec<f64> = params
            .iter()
            .map(|&p| {
                let mut plus = model.clone();
                plus.networks_mut()[net].params_mut()[p] += h;
                let mut minus = model.clone();
                minus.networks_mut()[net].params_mut()[p] -= h;
                (exact_neg_elbo_two_layers(&plus, &x) - exact_neg_elbo_two_layers(&minus, &x))
                    / (2.0 * h as f64)
            })
            .collect();
        let stats = gradient_stats(&model, &config, net, &params, draws);
        for ((mean, se), want) in stats.iter().zip(&fd) {
            let tolerance = 4.5 * se + 2e-3 * (1.0 + want.abs());
            assert!(
                (mean - want).abs() <= tolerance,
                "network {net}: mean {mean} ± {se}, exact {want}"
            );
        }
    }
}

#[test]
fn relax_control_variate_training_lowers_the_gradient_variance() {
    let config = tiny(VaeEstimator::Relax, KlMode::Sampled);
    let mut model = CategoricalVae::new(&config, &mut Rng::new(7));
    for p in model.encoder.params_mut() {
        *p *= 3.0;
    }
    let (enc_params, _) = checked_params(&model);
    let spread = |model: &CategoricalVae| {
        gradient_stats(model, &config, 0, &enc_params, 1500)
            .iter()
            .map(|s| s.1)
            .sum::<f64>()
    };
    let before = spread(&model);
    let cv_len = model.control_variate.as_ref().unwrap().params().len();
    let mut adam =
        probrl_nn::FlatOptimizer::new(probrl_nn::FlatOptimizerKind::ADAM, 1e-2, None, cv_len);
    let x = images();
    for step in 0..400u64 {
        let mut grads = model
            .gradients(&config, &x, 0, 1_000_000 + step)
            .unwrap()
            .grads;
        let cv = model.control_variate.as_mut().unwrap();
        adam.step(cv.params_mut(), &mut grads[2]);
    }
    let after = spread(&model);
    assert!(after < 0.8 * before, "standard errors {before} → {after}");
    eprintln!("RELAX standard errors {before} → {after}");
}

/// Per-parameter mean and sample variance of the encoder's gradient over `draws` step
/// seeds at fixed parameters, checking the decoder rows each step evaluates.
fn encoder_moments(
    model: &CategoricalVae,
    config: &VaeConfig,
    draws: u64,
    rows_per_step: usize,
) -> (Vec<f64>, Vec<f64>) {
    let x = images();
    let draws: Vec<Vec<f64>> = (0..draws)
        .map(|seed| {
            let step = model.gradients(config, &x, 0, seed).unwrap();
            assert_eq!(step.stats.decoded_rows, rows_per_step);
            step.grads[0].iter().map(|&g| g as f64).collect()
        })
        .collect();
    let (p, n) = (draws[0].len(), draws.len() as f64);
    let mean: Vec<f64> = (0..p)
        .map(|j| draws.iter().map(|d| d[j]).sum::<f64>() / n)
        .collect();
    let var: Vec<f64> = (0..p)
        .map(|j| draws.iter().map(|d| (d[j] - mean[j]).powi(2)).sum::<f64>() / (n - 1.0))
        .collect();
    (mean, var)
}

/// Checks two estimators' means agree within 5 standard errors per parameter (over
/// `draws` each); returns the mean ratio of their variances, second over first.
fn same_mean_variance_ratio(
    a: &(Vec<f64>, Vec<f64>),
    b: &(Vec<f64>, Vec<f64>),
    draws: f64,
    what: &str,
) -> f64 {
    let (mut ratio_sum, mut counted) = (0.0, 0);
    for j in 0..a.0.len() {
        if a.1[j] > 1e-12 {
            let se = ((a.1[j] + b.1[j]) / draws).sqrt();
            assert!(
                (a.0[j] - b.0[j]).abs() < 5.0 * se,
                "{what}: parameter {j}: means {} vs {}",
                a.0[j],
                b.0[j]
            );
            ratio_sum += b.1[j] / a.1[j];
            counted += 1;
        }
    }
    ratio_sum / counted as f64
}

#[test]
fn gumbel_softmax_with_s_samples_keeps_the_mean_and_divides_the_variance() {
    // The S-sample relaxed gradient averages S single-sample ones: the same expectation,
    // 1/S of the variance (Monte Carlo over 400 step seeds, the encoder's parameters).
    for estimator in [VaeEstimator::GumbelSoftmax, VaeEstimator::StGumbelSoftmax] {
        let one = tiny(estimator, KlMode::Sampled);
        let four = VaeConfig {
            gumbel_samples: 4,
            ..one.clone()
        };
        four.check().unwrap();
        let model = CategoricalVae::new(&one, &mut Rng::new(5));
        let ratio = same_mean_variance_ratio(
            &encoder_moments(&model, &one, 400, 2),
            &encoder_moments(&model, &four, 400, 8),
            400.0,
            estimator.name(),
        );
        assert!(
            (0.15..0.4).contains(&ratio),
            "{}: variance ratio {ratio} (expected about 1/4)",
            estimator.name()
        );
    }
}

#[test]
fn gumbel_samples_are_refused_where_they_do_not_apply() {
    let bad = VaeConfig {
        gumbel_samples: 3,
        ..tiny(VaeEstimator::Arsm, KlMode::Sampled)
    };
    assert!(
        bad.check()
            .unwrap_err()
            .to_string()
            .contains("gumbel_samples")
    );
    let zero = VaeConfig {
        gumbel_samples: 0,
        ..tiny(VaeEstimator::GumbelSoftmax, KlMode::Sampled)
    };
    assert!(zero.check().is_err());
}

#[test]
fn reinmax_points_along_the_exact_gradient_and_closer_than_straight_through() {
    // ReinMax is biased but second-order accurate (Liu et al. 2023): on the tiny model
    // its mean encoder gradient is well aligned with the exact one, and at least as
    // close as ST Gumbel-Softmax's (both with τ = 1, the schedule's start).
    let mut rng = Rng::new(7);
    let base = tiny(VaeEstimator::Reinmax, KlMode::Sampled);
    let mut model = CategoricalVae::new(&base, &mut rng);
    for p in model.encoder.params_mut() {
        *p *= 3.0;
    }
    let (enc_params, _) = checked_params(&model);
    let exact = finite_differences(&model, 0, &enc_params);
    let cosine = |estimator| {
        let stats = gradient_stats(
            &model,
            &tiny(estimator, KlMode::Sampled),
            0,
            &enc_params,
            4_000,
        );
        let mean: Vec<f64> = stats.iter().map(|s| s.0).collect();
        let dot: f64 = mean.iter().zip(&exact).map(|(a, b)| a * b).sum();
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        dot / (norm(&mean) * norm(&exact))
    };
    let reinmax = cosine(VaeEstimator::Reinmax);
    let straight_through = cosine(VaeEstimator::StGumbelSoftmax);
    assert!(reinmax > 0.9, "ReinMax cosine {reinmax}");
    assert!(
        reinmax >= straight_through - 0.02,
        "ReinMax {reinmax} vs ST {straight_through}"
    );
}

#[test]
fn gumbel_rao_keeps_straight_throughs_mean_with_less_variance() {
    // Rao-Blackwellising the relaxation over Gumbel draws conditional on the hard
    // sample leaves ST-GS's expectation unchanged and cannot raise its variance
    // (Paulus et al. 2021, Thm 1): 400 step seeds, the encoder's parameters.
    let st = tiny(VaeEstimator::StGumbelSoftmax, KlMode::Sampled);
    let rao = VaeConfig {
        rao_samples: 8,
        ..tiny(VaeEstimator::GumbelRao, KlMode::Sampled)
    };
    rao.check().unwrap();
    let mut model = CategoricalVae::new(&st, &mut Rng::new(5));
    for p in model.encoder.params_mut() {
        *p *= 3.0;
    }
    let ratio = same_mean_variance_ratio(
        &encoder_moments(&model, &st, 400, 2),
        &encoder_moments(&model, &rao, 400, 2),
        400.0,
        "gumbel-rao",
    );
    assert!(ratio < 0.9, "variance ratio {ratio}");
}
