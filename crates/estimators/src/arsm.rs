//! AR (eq. 2.5 / A.11), ARS (eq. 2.8 / A.12) and ARSM (eq. 2.9 / A.13) for a `K × C`
//! matrix of categorical variables (K = 1 is the univariate case).
//!
//! The estimators never call the reward function: a *sample* holds the true action
//! vector and the **unique** pseudo action vectors that differ from it (with the swaps
//! that map to each); the caller evaluates them in one batch, in parallel or with a
//! critic, and [`ArsmSample::gradient`] / [`ArsSample::gradient`] assemble the gradient
//! with respect to the logits. Back-propagate it with the surrogate Σ g_kc φ_kc.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::error::{EstimatorError, check_finite, check_logits};
use crate::rng::Rng;
use crate::swap::{DirichletNoise, SwapContext, SwapScratch, for_each_changing_swap};

/// A swap of categories `c < j` (in every dimension at once) whose pseudo action vector
/// differs from the true one; `pseudo` indexes the sample's unique pseudo actions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Swap {
    /// The smaller swapped category.
    pub c: u32,
    /// The larger swapped category.
    pub j: u32,
    /// Index of the pseudo action vector z^{c⇌j}.
    pub pseudo: u32,
}

fn check_noise(
    noise: &DirichletNoise,
    dims: usize,
    categories: usize,
) -> Result<(), EstimatorError> {
    if noise.dims() != dims || noise.categories() != categories {
        return Err(EstimatorError::Shape(format!(
            "noise is {}×{} but logits are {dims}×{categories}",
            noise.dims(),
            noise.categories()
        )));
    }
    Ok(())
}

fn check_rewards(
    true_reward: f64,
    pseudo_rewards: &[f64],
    expected: usize,
) -> Result<(), EstimatorError> {
    if pseudo_rewards.len() != expected {
        return Err(EstimatorError::Shape(format!(
            "{} pseudo-action rewards for {expected} unique pseudo actions",
            pseudo_rewards.len()
        )));
    }
    check_finite("true reward", &[true_reward])?;
    check_finite("pseudo-action rewards", pseudo_rewards)
}

/// A fast non-cryptographic hasher (the Fx hash of rustc) for deduplicating pseudo
/// actions: their keys are short integer lists, not attacker-controlled.
#[derive(Default)]
struct FxHasher(u64);

impl FxHasher {
    #[inline]
    fn add(&mut self, word: u64) {
        self.0 = (self.0.rotate_left(5) ^ word).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
}

impl Hasher for FxHasher {
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.add(u64::from_le_bytes(word));
        }
    }
    fn write_u32(&mut self, i: u32) {
        self.add(u64::from(i));
    }
    fn write_u64(&mut self, i: u64) {
        self.add(i);
    }
    fn write_usize(&mut self, i: usize) {
        self.add(i as u64);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

/// The actions an estimator needs rewards for: the true action vector z and the
/// unique pseudo action vectors that differ from it, in a fixed order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ActionSet {
    dims: usize,
    true_action: Vec<usize>,
    pseudo: Vec<usize>,
}

impl ActionSet {
    /// The number of categorical variables K.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// The true action vector z (length K).
    pub fn true_action(&self) -> &[usize] {
        &self.true_action
    }

    /// How many unique pseudo action vectors differ from z.
    pub fn len(&self) -> usize {
        self.pseudo.len() / self.dims
    }

    /// Whether every swap leaves z unchanged (then the gradient is zero).
    pub fn is_empty(&self) -> bool {
        self.pseudo.is_empty()
    }

    /// The `i`-th unique pseudo action vector.
    pub fn pseudo_action(&self, i: usize) -> &[usize] {
        &self.pseudo[i * self.dims..(i + 1) * self.dims]
    }

    /// Iterator over the unique pseudo action vectors.
    pub fn pseudo_actions(&self) -> impl ExactSizeIterator<Item = &[usize]> {
        self.pseudo.chunks_exact(self.dims)
    }

    /// All unique pseudo action vectors, flattened (`len × K`).
    pub fn pseudo_actions_flat(&self) -> &[usize] {
        &self.pseudo
    }

    /// z followed by every pseudo action, flattened (`(1 + len) × K`): one batch to
    /// evaluate, whose first reward is f(z).
    pub fn batch(&self) -> Vec<usize> {
        let mut batch = self.true_action.clone();
        batch.extend_from_slice(&self.pseudo);
        batch
    }
}

/// Builds an [`ActionSet`], deduplicating pseudo action vectors.
#[derive(Debug)]
struct ActionSetBuilder {
    set: ActionSet,
    index: HashMap<Vec<usize>, u32, BuildHasherDefault<FxHasher>>,
}

impl ActionSetBuilder {
    fn new(true_action: Vec<usize>) -> Self {
        Self {
            set: ActionSet {
                dims: true_action.len(),
                true_action,
                pseudo: Vec::new(),
            },
            index: HashMap::default(),
        }
    }

    /// The index of `action` among the unique pseudo actions (added if new; only a new
    /// action is copied).
    fn insert(&mut self, action: &[usize]) -> u32 {
        if let Some(&i) = self.index.get(action) {
            return i;
        }
        let next = self.index.len() as u32;
        self.set.pseudo.extend_from_slice(action);
        self.index.insert(action.to_vec(), next);
        next
    }
}

/// Orders (swap, k, value) changes by swap and, within a swap, by dimension k. They
/// arrive grouped by k in increasing order, so a stable sort by swap suffices: a
/// counting sort over the C² swap indices when that is small beside the changes, else
/// a comparison sort.
fn sort_by_swap(changes: &mut Vec<(u64, u32, u32)>, categories: usize) {
    let swaps = categories * categories;
    if swaps > 8 * changes.len().max(64) {
        changes.sort_unstable_by_key(|&(swap, k, _)| (swap, k));
        return;
    }
    let mut start = vec![0u32; swaps + 1];
    for &(swap, _, _) in changes.iter() {
        start[swap as usize + 1] += 1;
    }
    for i in 1..=swaps {
        start[i] += start[i - 1];
    }
    let mut sorted = vec![(0, 0, 0); changes.len()];
    for &change in changes.iter() {
        let slot = &mut start[change.0 as usize];
        sorted[*slot as usize] = change;
        *slot += 1;
    }
    *changes = sorted;
}

/// One ARSM draw: Dirichlet noise, the true action vector and its unique pseudo actions.
#[derive(Clone, Debug)]
pub struct ArsmSample {
    categories: usize,
    actions: ActionSet,
    swaps: Vec<Swap>,
    /// w_kj = 1/C − π_kj.
    weights: Vec<f64>,
    distinct_per_dim: Vec<u32>,
}

impl ArsmSample {
    /// Draws Π ~ Π_k Dir(1_C) and builds the sample for a `K × C` logit matrix.
    pub fn draw(logits: &[f64], categories: usize, rng: &mut Rng) -> Result<Self, EstimatorError> {
        let dims = check_logits(logits, categories)?;
        let noise = DirichletNoise::draw(dims, categories, rng);
        Self::from_noise(logits, categories, &noise)
    }

    /// Builds the sample from given noise (e.g. the noise that drew an RL action).
    pub fn from_noise(
        logits: &[f64],
        categories: usize,
        noise: &DirichletNoise,
    ) -> Result<Self, EstimatorError> {
        let dims = check_logits(logits, categories)?;
        check_noise(noise, dims, categories)?;
        let mut scratch = SwapScratch::default();
        let mut distinct_per_dim = Vec::with_capacity(dims);
        let mut seen = vec![u32::MAX; categories];
        let mut swaps = Vec::new();
        let actions = if dims == 1 {
            // Univariate: pseudo actions are categories; deduplicate with a dense map.
            let mut pseudo = Vec::new();
            let ctx = SwapContext::new(noise.log_noise(0), logits);
            for_each_changing_swap(&ctx, &mut scratch, |c, j, p| {
                if seen[p] == u32::MAX {
                    seen[p] = pseudo.len() as u32;
                    pseudo.push(p);
                }
                swaps.push(Swap {
                    c: c as u32,
                    j: j as u32,
                    pseudo: seen[p],
                });
            });
            distinct_per_dim.push(pseudo.len() as u32);
            ActionSet {
                dims,
                true_action: vec![ctx.true_action()],
                pseudo,
            }
        } else {
            let mut true_action = Vec::with_capacity(dims);
            // Multivariate (Prop 7): the swap (c, j) acts on all K dimensions at once.
            // Each changing (swap, dimension) as (swap index c·C + j, k, new value),
            // sorted so that a swap's changes are contiguous and ordered by dimension.
            let mut changes: Vec<(u64, u32, u32)> = Vec::new();
            for k in 0..dims {
                let row = &logits[k * categories..(k + 1) * categories];
                let ctx = SwapContext::new(noise.log_noise(k), row);
                true_action.push(ctx.true_action());
                let mut distinct = 0;
                for_each_changing_swap(&ctx, &mut scratch, |c, j, p| {
                    if seen[p] != k as u32 {
                        seen[p] = k as u32;
                        distinct += 1;
                    }
                    changes.push(((c * categories + j) as u64, k as u32, p as u32));
                });
                distinct_per_dim.push(distinct);
            }
            sort_by_swap(&mut changes, categories);
            // A pseudo action is the true one with its swap's (dimension, value) changes
            // applied, and every change alters its dimension: two swaps give the same
            // action exactly when their change lists are equal, so those lists are the
            // keys (a few pairs, not K values).
            let diffs: Vec<(u32, u32)> = changes.iter().map(|&(_, k, p)| (k, p)).collect();
            let mut index: HashMap<&[(u32, u32)], u32, BuildHasherDefault<FxHasher>> =
                HashMap::with_capacity_and_hasher(
                    changes.len().min(categories * categories / 2),
                    Default::default(),
                );
            let mut pseudo = Vec::new();
            let mut start = 0;
            for group in changes.chunk_by(|a, b| a.0 == b.0) {
                let diff = &diffs[start..start + group.len()];
                start += group.len();
                let next = index.len() as u32;
                let i = *index.entry(diff).or_insert_with(|| {
                    let first = pseudo.len();
                    pseudo.extend_from_slice(&true_action);
                    for &(k, p) in diff {
                        pseudo[first + k as usize] = p as usize;
                    }
                    next
                });
                let swap = group[0].0;
                swaps.push(Swap {
                    c: (swap / categories as u64) as u32,
                    j: (swap % categories as u64) as u32,
                    pseudo: i,
                });
            }
            ActionSet {
                dims,
                true_action,
                pseudo,
            }
        };
        let inv_c = 1.0 / categories as f64;
        let weights = (0..dims)
            .flat_map(|k| noise.probs(k).iter().map(move |p| inv_c - p))
            .collect();
        Ok(Self {
            categories,
            actions,
            swaps,
            weights,
            distinct_per_dim,
        })
    }

    /// Number of categories C.
    pub fn categories(&self) -> usize {
        self.categories
    }

    /// Number of categorical variables K.
    pub fn dims(&self) -> usize {
        self.actions.dims
    }

    /// The true action and the unique pseudo actions (0 ..= C(C−1)/2 of them) to
    /// evaluate.
    pub fn actions(&self) -> &ActionSet {
        &self.actions
    }

    /// The swaps that change the action, and which pseudo action each produces.
    pub fn swaps(&self) -> &[Swap] {
        &self.swaps
    }

    /// Fig A.4's pseudo-action proportion: per dimension the number of distinct values
    /// z_k^{c⇌j} ≠ z_k over C − 1, averaged over dimensions.
    pub fn pseudo_action_proportion(&self) -> f64 {
        let total: u32 = self.distinct_per_dim.iter().sum();
        total as f64 / (self.dims() * (self.categories - 1)) as f64
    }

    /// The ARSM gradient (eq. 2.9 / A.13) with respect to the `K × C` logits, given
    /// f(z) and f of each unique pseudo action:
    /// g_kc = Σ_j (F_cj − F̄_·j)(1/C − π_kj), with F_cj = f(z^{c⇌j}).
    ///
    /// Only swaps that change the action contribute (F_cj − f(z) = 0 otherwise), so this
    /// costs O(K·(C + #swaps)), not O(K·C²).
    pub fn gradient(
        &self,
        true_reward: f64,
        pseudo_rewards: &[f64],
    ) -> Result<Vec<f64>, EstimatorError> {
        check_rewards(true_reward, pseudo_rewards, self.actions.len())?;
        let c_count = self.categories;
        let dims = self.dims();
        let mut grad = vec![0.0; dims * c_count];
        let mut column = vec![0.0; c_count];
        for s in &self.swaps {
            let (c, j) = (s.c as usize, s.j as usize);
            let delta = pseudo_rewards[s.pseudo as usize] - true_reward;
            column[c] += delta;
            column[j] += delta;
            for k in 0..dims {
                let w = &self.weights[k * c_count..(k + 1) * c_count];
                let g = &mut grad[k * c_count..(k + 1) * c_count];
                g[c] += delta * w[j];
                g[j] += delta * w[c];
            }
        }
        let inv_c = 1.0 / c_count as f64;
        for k in 0..dims {
            let w = &self.weights[k * c_count..(k + 1) * c_count];
            let baseline: f64 = inv_c * column.iter().zip(w).map(|(s, w)| s * w).sum::<f64>();
            grad[k * c_count..(k + 1) * c_count]
                .iter_mut()
                .for_each(|g| *g -= baseline);
        }
        Ok(grad)
    }
}

impl ArsmSample {
    /// Whether dimension `k` is shut down: no swap (c, j) changes its value, so
    /// Theorem 5 (Ch. 3, CARSM's sparse ARSM) sets its gradient to zero.
    pub fn is_shut_down(&self, k: usize) -> bool {
        self.distinct_per_dim[k] == 0
    }

    /// The sparse ARSM gradient of Theorem 5 (Ch. 3): [`ArsmSample::gradient`] with
    /// g_kc = 0 for every c of a dimension k that no swap changes
    /// ([`ArsmSample::is_shut_down`]) — still unbiased, with that dimension's noise
    /// removed (and its ∂φ_k/∂θ never needed).
    pub fn sparse_gradient(
        &self,
        true_reward: f64,
        pseudo_rewards: &[f64],
    ) -> Result<Vec<f64>, EstimatorError> {
        let mut grad = self.gradient(true_reward, pseudo_rewards)?;
        let c = self.categories;
        for k in 0..self.dims() {
            if self.is_shut_down(k) {
                grad[k * c..(k + 1) * c].fill(0.0);
            }
        }
        Ok(grad)
    }
}

/// One ARS draw (eq. 2.8 / A.12): one random reference category j_k per dimension.
#[derive(Clone, Debug)]
pub struct ArsSample {
    categories: usize,
    actions: ActionSet,
    reference: Vec<usize>,
    /// For each c: index of z^{c⇐j} among the unique pseudo actions, or `u32::MAX` if
    /// it equals z.
    pseudo_of_category: Vec<u32>,
    /// 1 − C π_{k j_k}.
    reference_weights: Vec<f64>,
}

impl ArsSample {
    /// Draws Π and the reference vector j, and builds the sample.
    pub fn draw(logits: &[f64], categories: usize, rng: &mut Rng) -> Result<Self, EstimatorError> {
        let dims = check_logits(logits, categories)?;
        let noise = DirichletNoise::draw(dims, categories, rng);
        let reference: Vec<usize> = (0..dims).map(|_| rng.below(categories)).collect();
        Self::from_noise(logits, categories, &noise, reference)
    }

    /// Builds the sample from given noise and reference categories.
    pub fn from_noise(
        logits: &[f64],
        categories: usize,
        noise: &DirichletNoise,
        reference: Vec<usize>,
    ) -> Result<Self, EstimatorError> {
        let dims = check_logits(logits, categories)?;
        check_noise(noise, dims, categories)?;
        if reference.len() != dims || reference.iter().any(|&j| j >= categories) {
            return Err(EstimatorError::Shape(format!(
                "reference categories must be {dims} values below {categories}"
            )));
        }
        let contexts: Vec<SwapContext<'_>> = (0..dims)
            .map(|k| {
                SwapContext::new(
                    noise.log_noise(k),
                    &logits[k * categories..(k + 1) * categories],
                )
            })
            .collect();
        let true_action: Vec<usize> = contexts.iter().map(|c| c.true_action()).collect();
        let mut unique = ActionSetBuilder::new(true_action);
        let mut pseudo_of_category = Vec::with_capacity(categories);
        let mut action = vec![0usize; dims];
        for c in 0..categories {
            for ((a, ctx), &j) in action.iter_mut().zip(&contexts).zip(&reference) {
                *a = ctx.pseudo_action(c, j);
            }
            if action == unique.set.true_action {
                pseudo_of_category.push(u32::MAX);
            } else {
                pseudo_of_category.push(unique.insert(&action));
            }
        }
        let reference_weights = reference
            .iter()
            .enumerate()
            .map(|(k, &j)| 1.0 - categories as f64 * noise.probs(k)[j])
            .collect();
        Ok(Self {
            categories,
            actions: unique.set,
            reference,
            pseudo_of_category,
            reference_weights,
        })
    }

    /// The true action and the unique pseudo actions (0 ..= C − 1 of them) to evaluate.
    pub fn actions(&self) -> &ActionSet {
        &self.actions
    }

    /// The reference categories j_k.
    pub fn reference(&self) -> &[usize] {
        &self.reference
    }

    /// The ARS gradient g_kc = (f(z^{c⇐j}) − (1/C) Σ_m f(z^{m⇐j}))(1 − C π_{k j_k}).
    pub fn gradient(
        &self,
        true_reward: f64,
        pseudo_rewards: &[f64],
    ) -> Result<Vec<f64>, EstimatorError> {
        check_rewards(true_reward, pseudo_rewards, self.actions.len())?;
        let reward_of = |c: usize| match self.pseudo_of_category[c] {
            u32::MAX => true_reward,
            i => pseudo_rewards[i as usize],
        };
        let mean = (0..self.categories).map(reward_of).sum::<f64>() / self.categories as f64;
        let dims = self.actions.dims;
        let mut grad = Vec::with_capacity(dims * self.categories);
        for k in 0..dims {
            let w = self.reference_weights[k];
            grad.extend((0..self.categories).map(|c| (reward_of(c) - mean) * w));
        }
        Ok(grad)
    }
}

/// One AR draw (eq. 2.5 / A.11): g_kc = f(z)(1 − C π_kc).
#[derive(Clone, Debug)]
pub struct ArSample {
    categories: usize,
    true_action: Vec<usize>,
    probs: Vec<f64>,
}

impl ArSample {
    /// Draws Π and the true action vector.
    pub fn draw(logits: &[f64], categories: usize, rng: &mut Rng) -> Result<Self, EstimatorError> {
        let dims = check_logits(logits, categories)?;
        let noise = DirichletNoise::draw(dims, categories, rng);
        let true_action = noise.actions(logits);
        let probs = (0..dims).flat_map(|k| noise.probs(k).to_vec()).collect();
        Ok(Self {
            categories,
            true_action,
            probs,
        })
    }

    /// The true action vector z.
    pub fn true_action(&self) -> &[usize] {
        &self.true_action
    }

    /// The AR gradient for reward f(z).
    pub fn gradient(&self, reward: f64) -> Result<Vec<f64>, EstimatorError> {
        check_finite("reward", &[reward])?;
        let c = self.categories as f64;
        Ok(self.probs.iter().map(|p| reward * (1.0 - c * p)).collect())
    }
}

/// Evaluates `f` on the true action and every unique pseudo action of an ARSM draw in
/// one batch call and returns the gradient. `f` receives the actions flattened
/// (`n × K`, the true action first) and returns `n` rewards.
pub fn arsm_estimate(
    logits: &[f64],
    categories: usize,
    rng: &mut Rng,
    f: impl FnOnce(&[usize]) -> Vec<f64>,
) -> Result<Vec<f64>, EstimatorError> {
    let sample = ArsmSample::draw(logits, categories, rng)?;
    let rewards = f(&sample.actions().batch());
    if rewards.is_empty() {
        return Err(EstimatorError::Shape("reward batch is empty".into()));
    }
    sample.gradient(rewards[0], &rewards[1..])
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::reference::arsm_gradient_dense;

    #[test]
    fn sparse_gradient_equals_dense_definition() {
        let mut rng = Rng::new(9);
        for trial in 0..200 {
            let c = 2 + trial % 20;
            let logits: Vec<f64> = (0..c).map(|_| 2.0 * rng.normal()).collect();
            let rewards: Vec<f64> = (0..c).map(|_| rng.normal()).collect();
            let noise = DirichletNoise::draw(1, c, &mut rng);
            let s = ArsmSample::from_noise(&logits, c, &noise).unwrap();
            let fz = rewards[s.actions().true_action()[0]];
            let fp: Vec<f64> = s
                .actions()
                .pseudo_actions()
                .map(|a| rewards[a[0]])
                .collect();
            let g = s.gradient(fz, &fp).unwrap();
            let d = arsm_gradient_dense(&logits, &noise, |a| rewards[a]);
            for (a, b) in g.iter().zip(&d) {
                assert!((a - b).abs() < 1e-12, "trial {trial}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn large_action_space_equals_dense_definition() {
        // CARSM's CartPole with C = 1,001 (K = 1): the swap enumeration against all
        // C(C−1)/2 pairs of the definition, for flat and for peaked logits.
        let c = 1001;
        let mut rng = Rng::new(21);
        for scale in [0.0, 0.5, 4.0] {
            let logits: Vec<f64> = (0..c).map(|_| scale * rng.normal()).collect();
            let rewards: Vec<f64> = (0..c).map(|_| rng.normal()).collect();
            let noise = DirichletNoise::draw(1, c, &mut rng);
            let s = ArsmSample::from_noise(&logits, c, &noise).unwrap();
            let fz = rewards[s.actions().true_action()[0]];
            let fp: Vec<f64> = s
                .actions()
                .pseudo_actions()
                .map(|a| rewards[a[0]])
                .collect();
            let g = s.sparse_gradient(fz, &fp).unwrap();
            let d = arsm_gradient_dense(&logits, &noise, |a| rewards[a]);
            for (a, b) in g.iter().zip(&d) {
                assert!((a - b).abs() < 1e-10, "scale {scale}: {a} vs {b}");
            }
            assert!(
                s.actions().len() < c,
                "at most C − 1 distinct pseudo actions"
            );
        }
    }

    #[test]
    fn multivariate_with_one_dim_equals_univariate_path() {
        let mut rng = Rng::new(4);
        let logits = [0.5, -0.2, 1.5, 0.0, -1.0];
        let rewards = [1.0, 2.0, -1.0, 0.5, 3.0];
        let noise = DirichletNoise::draw(2, 5, &mut rng);
        // Two identical rows with rewards depending on the first only: the first row's
        // gradient must equal the univariate one on the same noise row.
        let uni_noise = DirichletNoise::from_probs(noise.probs(0).to_vec(), 5);
        let uni = ArsmSample::from_noise(&logits, 5, &uni_noise).unwrap();
        let gu = uni
            .gradient(
                rewards[uni.actions().true_action()[0]],
                &uni.actions()
                    .pseudo_actions()
                    .map(|a| rewards[a[0]])
                    .collect::<Vec<_>>(),
            )
            .unwrap();
        let mut two = logits.to_vec();
        two.extend_from_slice(&logits);
        let noise2 = DirichletNoise::from_probs([noise.probs(0), noise.probs(0)].concat(), 5);
        let multi = ArsmSample::from_noise(&two, 5, &noise2).unwrap();
        let gm = multi
            .gradient(
                rewards[multi.actions().true_action()[0]],
                &multi
                    .actions()
                    .pseudo_actions()
                    .map(|a| rewards[a[0]])
                    .collect::<Vec<_>>(),
            )
            .unwrap();
        for c in 0..5 {
            assert!((gu[c] - gm[c]).abs() < 1e-12);
        }
    }

    #[test]
    fn zero_gradient_when_no_swap_changes_the_action() {
        // One overwhelmingly likely category: every swap keeps it.
        let logits = [50.0, 0.0, 0.0];
        let mut rng = Rng::new(2);
        let s = ArsmSample::draw(&logits, 3, &mut rng).unwrap();
        assert_eq!(s.actions().len(), 0);
        assert_eq!(s.gradient(1.0, &[]).unwrap(), vec![0.0; 3]);
    }

    #[test]
    fn wrong_reward_count_is_an_error() {
        let mut rng = Rng::new(2);
        let s = ArsmSample::draw(&[0.0, 0.0, 0.0], 3, &mut rng).unwrap();
        assert!(matches!(
            s.gradient(1.0, &vec![0.0; s.actions().len() + 1]),
            Err(EstimatorError::Shape(_))
        ));
    }
}
