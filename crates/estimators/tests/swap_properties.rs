//! Property tests: the sub-quadratic swap step and sparse ARSM gradient equal the naive
//! O(C²) App. A.2 computation and the literal swap-then-argmin definition.

use probrl_estimators::categorical::argmin;
use probrl_estimators::reference::arsm_gradient_dense;
use probrl_estimators::swap::{SwapScratch, for_each_changing_swap};
use probrl_estimators::{ArsmSample, DirichletNoise, Rng, SwapContext};
use proptest::prelude::*;

fn literal_pseudo(log_noise: &[f64], logits: &[f64], m: usize, j: usize) -> usize {
    let mut noise = log_noise.to_vec();
    noise.swap(m, j);
    let scores: Vec<f64> = noise.iter().zip(logits).map(|(a, b)| a - b).collect();
    argmin(&scores)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn fast_swaps_equal_naive_and_literal(c in 2usize..40, scale in 0.01f64..20.0, seed in any::<u64>(), peaked in any::<bool>()) {
        let mut rng = Rng::new(seed);
        let mut logits: Vec<f64> = (0..c).map(|_| scale * rng.normal()).collect();
        if peaked {
            let top = rng.below(c);
            logits[top] += 5.0 * scale;
        }
        let noise = DirichletNoise::draw(1, c, &mut rng);
        let ctx = SwapContext::new(noise.log_noise(0), &logits);
        let z = ctx.true_action();
        let mut expected = Vec::new();
        for m in 0..c {
            for j in (m + 1)..c {
                let p = literal_pseudo(noise.log_noise(0), &logits, m, j);
                prop_assert_eq!(ctx.pseudo_action(m, j), p);
                prop_assert_eq!(ctx.pseudo_action(j, m), p);
                if p != z {
                    expected.push((m, j, p));
                }
            }
        }
        let mut visited = Vec::new();
        for_each_changing_swap(&ctx, &mut SwapScratch::default(), |m, j, p| visited.push((m, j, p)));
        visited.sort();
        prop_assert_eq!(visited, expected);

        let rewards: Vec<f64> = (0..c).map(|_| rng.normal()).collect();
        let sample = ArsmSample::from_noise(&logits, c, &noise).unwrap();
        let fp: Vec<f64> = sample.actions().pseudo_actions().map(|a| rewards[a[0]]).collect();
        let fast = sample.gradient(rewards[z], &fp).unwrap();
        let naive = arsm_gradient_dense(&logits, &noise, |a| rewards[a]);
        for (a, b) in fast.iter().zip(&naive) {
            prop_assert!((a - b).abs() <= 1e-10 * (1.0 + b.abs()), "fast {} vs naive {}", a, b);
        }
    }
}
