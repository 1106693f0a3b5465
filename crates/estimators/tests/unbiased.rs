//! Statistical proofs of unbiasedness: the Monte Carlo mean of each unbiased estimator
//! must match the analytic gradient within `Z` standard errors, where the standard
//! error comes from the sample variance of the same draws. Seeds are fixed, so each
//! test is deterministic; `Z = 5` makes a false alarm in any of the few hundred
//! components checked here a < 1e-4 event, while a wrong estimator (see the
//! Gumbel-Softmax test, and the "power" test) fails by tens of standard errors.

use probrl_estimators::arsm::{ArSample, ArsSample, ArsmSample};
use probrl_estimators::categorical::{softmax_rows, true_gradient_multivariate};
use probrl_estimators::hierarchical::{StochasticNetwork, hierarchical_arsm};
use probrl_estimators::reinforce::{reinforce_gradient, rloo_gradient, sample_actions};
use probrl_estimators::{
    DirichletNoise, EstimatorKind, EstimatorOptions, Rng, estimate_univariate, true_gradient,
};

const Z: f64 = 5.0;

/// Running mean and variance per component (Welford).
struct Moments {
    n: f64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl Moments {
    fn new(len: usize) -> Self {
        Self {
            n: 0.0,
            mean: vec![0.0; len],
            m2: vec![0.0; len],
        }
    }
    fn push(&mut self, x: &[f64]) {
        self.n += 1.0;
        for ((m, s), &v) in self.mean.iter_mut().zip(&mut self.m2).zip(x) {
            let d = v - *m;
            *m += d / self.n;
            *s += d * (v - *m);
        }
    }
    fn standard_error(&self, i: usize) -> f64 {
        (self.m2[i] / (self.n - 1.0) / self.n).sqrt()
    }
    /// The largest |mean − truth| in standard errors (exact agreement counts 0).
    fn max_z(&self, truth: &[f64]) -> f64 {
        truth
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                let err = (self.mean[i] - t).abs();
                let se = self.standard_error(i);
                if err <= 1e-12 * (1.0 + t.abs()) {
                    0.0
                } else if se == 0.0 {
                    f64::INFINITY
                } else {
                    err / se
                }
            })
            .fold(0.0, f64::max)
    }
}

fn random_problem(c: usize, rng: &mut Rng) -> (Vec<f64>, Vec<f64>) {
    let logits = (0..c).map(|_| rng.normal()).collect();
    let rewards = (0..c).map(|_| rng.normal() + 1.0).collect();
    (logits, rewards)
}

fn univariate_z(
    kind: EstimatorKind,
    logits: &[f64],
    rewards: &[f64],
    samples: usize,
    rng: &mut Rng,
) -> f64 {
    let options = EstimatorOptions {
        rloo_samples: 3,
        ..EstimatorOptions::default()
    };
    let mut moments = Moments::new(logits.len());
    for _ in 0..samples {
        let e = estimate_univariate(kind, logits, rewards, &options, rng).unwrap();
        moments.push(&e.gradient);
    }
    moments.max_z(&true_gradient(logits, rewards).unwrap())
}

#[test]
fn univariate_estimators_are_unbiased() {
    let mut rng = Rng::new(2026);
    for c in [2, 3, 5, 10, 100] {
        let (logits, rewards) = random_problem(c, &mut rng);
        for kind in [
            EstimatorKind::Reinforce,
            EstimatorKind::Rloo,
            EstimatorKind::Ar,
            EstimatorKind::Ars,
            EstimatorKind::Arsm,
        ] {
            let samples = if c == 100 { 40_000 } else { 60_000 };
            let z = univariate_z(kind, &logits, &rewards, samples, &mut rng);
            assert!(
                z < Z,
                "{kind} C={c}: mean is {z:.2} standard errors from the true gradient"
            );
        }
    }
}

#[test]
fn gumbel_softmax_is_visibly_biased_at_high_temperature() {
    let mut rng = Rng::new(7);
    let (logits, rewards) = random_problem(5, &mut rng);
    let truth = true_gradient(&logits, &rewards).unwrap();
    let mut moments = Moments::new(5);
    let options = EstimatorOptions {
        temperature: 5.0,
        ..EstimatorOptions::default()
    };
    for _ in 0..50_000 {
        let e = estimate_univariate(
            EstimatorKind::GumbelSoftmax,
            &logits,
            &rewards,
            &options,
            &mut rng,
        )
        .unwrap();
        moments.push(&e.gradient);
    }
    // The relaxation shrinks gradients by roughly 1/τ: far more than 5 standard errors.
    assert!(
        moments.max_z(&truth) > 20.0,
        "bias only {:.1} standard errors",
        moments.max_z(&truth)
    );
}

#[test]
fn the_test_has_power_against_a_wrong_estimator() {
    // ARSM with the swap weights (1/C − π_j) doubled is a plausible bug; it must fail.
    let mut rng = Rng::new(8);
    let (logits, rewards) = random_problem(5, &mut rng);
    let mut moments = Moments::new(5);
    for _ in 0..60_000 {
        let s = ArsmSample::draw(&logits, 5, &mut rng).unwrap();
        let f: Vec<f64> = s
            .actions()
            .pseudo_actions()
            .map(|a| rewards[a[0]])
            .collect();
        let g: Vec<f64> = s
            .gradient(rewards[s.actions().true_action()[0]], &f)
            .unwrap()
            .iter()
            .map(|x| 2.0 * x)
            .collect();
        moments.push(&g);
    }
    assert!(moments.max_z(&true_gradient(&logits, &rewards).unwrap()) > 10.0);
}

/// A fixed non-linear reward table over {0..C}^K.
fn table_reward(z: &[usize], categories: usize, table: &[f64]) -> f64 {
    let index = z.iter().rev().fold(0, |acc, &v| acc * categories + v);
    table[index]
}

#[test]
fn multivariate_estimators_are_unbiased_against_enumeration() {
    let (dims, c) = (3usize, 4usize);
    let mut rng = Rng::new(31);
    let logits: Vec<f64> = (0..dims * c).map(|_| rng.normal()).collect();
    let table: Vec<f64> = (0..c.pow(dims as u32))
        .map(|_| rng.normal() * 2.0)
        .collect();
    let f = |z: &[usize]| table_reward(z, c, &table);
    let truth = true_gradient_multivariate(&logits, c, f).unwrap();
    let n = 60_000;
    let mut by_name: Vec<(&str, Moments)> = ["reinforce", "rloo", "ar", "ars", "arsm"]
        .iter()
        .map(|&s| (s, Moments::new(dims * c)))
        .collect();
    for _ in 0..n {
        let a = sample_actions(&logits, c, &mut rng);
        by_name[0]
            .1
            .push(&reinforce_gradient(&logits, c, &a, f(&a)).unwrap());
        let actions: Vec<usize> = (0..4)
            .flat_map(|_| sample_actions(&logits, c, &mut rng))
            .collect();
        let rewards: Vec<f64> = actions.chunks(dims).map(f).collect();
        by_name[1]
            .1
            .push(&rloo_gradient(&logits, c, &actions, &rewards).unwrap());
        let ar = ArSample::draw(&logits, c, &mut rng).unwrap();
        by_name[2]
            .1
            .push(&ar.gradient(f(ar.true_action())).unwrap());
        let ars = ArsSample::draw(&logits, c, &mut rng).unwrap();
        let fp: Vec<f64> = ars.actions().pseudo_actions().map(f).collect();
        by_name[3]
            .1
            .push(&ars.gradient(f(ars.actions().true_action()), &fp).unwrap());
        let arsm = ArsmSample::draw(&logits, c, &mut rng).unwrap();
        let fp: Vec<f64> = arsm.actions().pseudo_actions().map(f).collect();
        by_name[4]
            .1
            .push(&arsm.gradient(f(arsm.actions().true_action()), &fp).unwrap());
    }
    for (name, m) in &by_name {
        let z = m.max_z(&truth);
        assert!(z < Z, "multivariate {name}: {z:.2} standard errors off");
    }
}

#[test]
fn sparse_arsm_of_theorem_5_is_unbiased_and_shuts_dimensions_down() {
    // CARSM's estimator: K = 3, C = 4 (peaked logits so that dimensions often have no
    // changing swap), against enumeration of all 64 action vectors.
    let (dims, c) = (3usize, 4usize);
    let mut rng = Rng::new(37);
    let logits: Vec<f64> = (0..dims * c).map(|_| 1.5 * rng.normal()).collect();
    let table: Vec<f64> = (0..c.pow(dims as u32))
        .map(|_| rng.normal() * 2.0)
        .collect();
    let f = |z: &[usize]| table_reward(z, c, &table);
    let truth = true_gradient_multivariate(&logits, c, f).unwrap();
    let n = 60_000;
    let (mut sparse, mut dense) = (Moments::new(dims * c), Moments::new(dims * c));
    let mut shut = 0usize;
    for _ in 0..n {
        let arsm = ArsmSample::draw(&logits, c, &mut rng).unwrap();
        let fp: Vec<f64> = arsm.actions().pseudo_actions().map(f).collect();
        let f0 = f(arsm.actions().true_action());
        let g = arsm.sparse_gradient(f0, &fp).unwrap();
        for k in 0..dims {
            if arsm.is_shut_down(k) {
                shut += 1;
                assert!(g[k * c..(k + 1) * c].iter().all(|&v| v == 0.0));
            }
        }
        sparse.push(&g);
        dense.push(&arsm.gradient(f0, &fp).unwrap());
    }
    assert!(
        shut > n / 20,
        "dimension shutdown must be exercised: {shut} of {}",
        n * dims
    );
    let z = sparse.max_z(&truth);
    assert!(z < Z, "sparse ARSM: {z:.2} standard errors off");
    // The shutdown removes noise: no component's variance grows.
    for i in 0..dims * c {
        assert!(
            sparse.standard_error(i) <= dense.standard_error(i) * 1.001,
            "component {i}: sparse se {} > dense {}",
            sparse.standard_error(i),
            dense.standard_error(i)
        );
    }
}

/// Two stacked layers: z1 ~ Π_k Cat(σ(θ1_k)) (K=2, C=3); z2 ~ Π_k Cat(σ(W onehot(z1) + b)_k)
/// (K=2, C=3); reward from a random table over (z1, z2).
struct TwoLayer {
    theta1: Vec<f64>,
    w: Vec<f64>, // 6 × 6, row = (k, c) of layer 2, column = (k', c') of layer 1
    b: Vec<f64>,
    table: Vec<f64>,
}

const C: usize = 3;
const K: usize = 2;

impl TwoLayer {
    fn layer2_logits(&self, z1: &[usize]) -> Vec<f64> {
        (0..K * C)
            .map(|row| {
                self.b[row]
                    + z1.iter()
                        .enumerate()
                        .map(|(k, &c)| self.w[row * K * C + k * C + c])
                        .sum::<f64>()
            })
            .collect()
    }
    fn reward(&self, z1: &[usize], z2: &[usize]) -> f64 {
        let all: Vec<usize> = z1.iter().chain(z2).copied().collect();
        table_reward(&all, C, &self.table)
    }
}

impl StochasticNetwork for TwoLayer {
    fn num_layers(&self) -> usize {
        2
    }
    fn categories(&self, _layer: usize) -> usize {
        C
    }
    fn logits(&mut self, layer: usize, upstream: &[Vec<usize>]) -> Vec<f64> {
        if layer == 0 {
            self.theta1.clone()
        } else {
            self.layer2_logits(&upstream[0])
        }
    }
    fn rewards(
        &mut self,
        layer: usize,
        upstream: &[Vec<usize>],
        candidates: &[usize],
        rng: &mut Rng,
    ) -> Vec<f64> {
        candidates
            .chunks(K)
            .map(|z| {
                if layer == 0 {
                    let z2 = sample_actions(&self.layer2_logits(z), C, rng);
                    self.reward(z, &z2)
                } else {
                    self.reward(&upstream[0], z)
                }
            })
            .collect()
    }
}

#[test]
fn hierarchical_arsm_is_unbiased_for_two_layers() {
    let mut rng = Rng::new(77);
    let mut net = TwoLayer {
        theta1: (0..K * C).map(|_| rng.normal()).collect(),
        w: (0..K * C * K * C).map(|_| rng.normal()).collect(),
        b: (0..K * C).map(|_| 0.5 * rng.normal()).collect(),
        table: (0..C.pow(4)).map(|_| rng.normal() * 2.0).collect(),
    };
    // Analytic gradients by enumeration.
    let layer2_mean = |net: &TwoLayer, z1: &[usize]| {
        let l2 = net.layer2_logits(z1);
        let p = softmax_rows(&l2, C);
        let mut total = 0.0;
        for a in 0..C {
            for b in 0..C {
                total += p[a] * p[C + b] * net.reward(z1, &[a, b]);
            }
        }
        total
    };
    let true_theta1 =
        true_gradient_multivariate(&net.theta1, C, |z1| layer2_mean(&net, z1)).unwrap();
    let p1 = softmax_rows(&net.theta1, C);
    let mut true_w = vec![0.0; net.w.len()];
    for a in 0..C {
        for b in 0..C {
            let z1 = [a, b];
            let q1 = p1[a] * p1[C + b];
            let g2 =
                true_gradient_multivariate(&net.layer2_logits(&z1), C, |z2| net.reward(&z1, z2))
                    .unwrap();
            for row in 0..K * C {
                for (k, &c) in z1.iter().enumerate() {
                    true_w[row * K * C + k * C + c] += q1 * g2[row];
                }
            }
        }
    }
    let mut m_theta = Moments::new(K * C);
    let mut m_w = Moments::new(net.w.len());
    for _ in 0..80_000 {
        let h = hierarchical_arsm(&mut net, &mut rng).unwrap();
        m_theta.push(&h.gradients[0]);
        let mut gw = vec![0.0; net.w.len()];
        for row in 0..K * C {
            for (k, &c) in h.actions[0].iter().enumerate() {
                gw[row * K * C + k * C + c] = h.gradients[1][row];
            }
        }
        m_w.push(&gw);
    }
    assert!(
        m_theta.max_z(&true_theta1) < Z,
        "layer 1: {:.2} se",
        m_theta.max_z(&true_theta1)
    );
    assert!(
        m_w.max_z(&true_w) < Z,
        "layer 2 weights: {:.2} se",
        m_w.max_z(&true_w)
    );
}

#[test]
fn ars_and_arsm_reduce_to_arm_for_two_categories() {
    // Corollary 3: with π = (u, 1 − u) and φ = φ_1 − φ_2, both equal the ARM estimator
    // (f(1[u > σ(−φ)]) − f(1[u < σ(φ)]))(u − 1/2) for category 1, and its negative for 2.
    let sigmoid = |x: f64| 1.0 / (1.0 + (-x).exp());
    let mut rng = Rng::new(3);
    for _ in 0..2_000 {
        let logits = [rng.normal() * 2.0, rng.normal() * 2.0];
        let f = [rng.normal(), rng.normal()];
        let u = rng.uniform_open();
        let phi = logits[0] - logits[1];
        // Category 0 is "success" b = 1.
        let reward = |b: bool| if b { f[0] } else { f[1] };
        let arm = (reward(u > sigmoid(-phi)) - reward(u < sigmoid(phi))) * (u - 0.5);
        let noise = DirichletNoise::from_probs(vec![u, 1.0 - u], 2);
        let arsm = ArsmSample::from_noise(&logits, 2, &noise).unwrap();
        let fp: Vec<f64> = arsm.actions().pseudo_actions().map(|a| f[a[0]]).collect();
        let g = arsm
            .gradient(f[arsm.actions().true_action()[0]], &fp)
            .unwrap();
        assert!(
            (g[0] - arm).abs() < 1e-12 && (g[1] + arm).abs() < 1e-12,
            "ARSM {g:?} vs ARM {arm}"
        );
        for j in 0..2 {
            let ars = ArsSample::from_noise(&logits, 2, &noise, vec![j]).unwrap();
            let fp: Vec<f64> = ars.actions().pseudo_actions().map(|a| f[a[0]]).collect();
            let g = ars
                .gradient(f[ars.actions().true_action()[0]], &fp)
                .unwrap();
            assert!(
                (g[0] - arm).abs() < 1e-12 && (g[1] + arm).abs() < 1e-12,
                "ARS(j={j}) {g:?} vs ARM {arm}"
            );
        }
    }
}

/// Bernoulli masks (§5.2.1's proposal masks; contextual dropout's): ARM, REINFORCE and
/// RLOO against the gradient by enumeration of the 2^K masks, K = 4; and ARM with a
/// wrong constant (its gradient × 1.2) is caught. (Moving ARM's ½ would not be: z¹ and
/// z² have the same marginal, so E[f(z¹) − f(z²)] = 0.)
#[test]
fn bernoulli_mask_gradients_are_unbiased() {
    use probrl_estimators::bernoulli::{
        ArmSample, bernoulli_reinforce, bernoulli_rloo, bernoulli_true_gradient, sample_mask,
    };
    let mut rng = Rng::new(41);
    let k = 4;
    let logits: Vec<f64> = (0..k).map(|_| 2.0 * rng.normal()).collect();
    let rewards: Vec<f64> = (0..1 << k).map(|_| 3.0 * rng.normal() + 1.0).collect();
    let f = |mask: &[bool]| {
        let m: usize = mask
            .iter()
            .enumerate()
            .map(|(i, &z)| usize::from(z) << i)
            .sum();
        rewards[m]
    };
    let truth = bernoulli_true_gradient(&logits, &rewards).unwrap();
    let n = 200_000;
    let (mut arm, mut wrong, mut reinforce, mut rloo) = (
        Moments::new(k),
        Moments::new(k),
        Moments::new(k),
        Moments::new(k),
    );
    for _ in 0..n {
        let s = ArmSample::draw(&logits, &mut rng).unwrap();
        let (f1, f2) = (f(s.first()), f(s.second()));
        let g = s.gradient(f1, f2).unwrap();
        arm.push(&g);
        let scaled: Vec<f64> = g.iter().map(|&x| 1.2 * x).collect();
        wrong.push(&scaled);
        let z = sample_mask(&logits, &mut rng).unwrap();
        reinforce.push(&bernoulli_reinforce(&logits, &z, f(&z)).unwrap());
        let (a, b) = (
            sample_mask(&logits, &mut rng).unwrap(),
            sample_mask(&logits, &mut rng).unwrap(),
        );
        let masks: Vec<bool> = a.iter().chain(&b).copied().collect();
        rloo.push(&bernoulli_rloo(&logits, &masks, &[f(&a), f(&b)]).unwrap());
    }
    for (name, m) in [("ARM", &arm), ("REINFORCE", &reinforce), ("RLOO", &rloo)] {
        let z = m.max_z(&truth);
        assert!(z < Z, "{name}: {z:.1} standard errors off");
    }
    let caught = wrong.max_z(&truth);
    assert!(caught > 2.0 * Z, "the wrong estimator passes ({caught:.1})");
}
