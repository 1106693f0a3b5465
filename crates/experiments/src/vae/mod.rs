//! Categorical variational auto-encoders on binarised MNIST (§2.4.2, eqs. 2.14–2.15,
//! Table 2.1, Table A.1) trained with every categorical gradient estimator.
//!
//! **Model (Table A.1, as the ARSM authors' code builds it).** K = 20 categorical
//! variables of C = 10 categories. Encoder 784 → \[512\] → \[256\] → K(C−1) with
//! LeakyReLU(0.2); each variable's first logit is pinned at 0, so the 200 logits of
//! Table A.1 have 180 free ones (softmax is shift-invariant: the same model class).
//! Decoder one-hot(z) (200) → \[256\] → \[512\] → 784 Bernoulli logits; uniform prior.
//! The two-layer model adds z₂ with q(z₂ | z₁) and p(z₁ | z₂) both linear (200 → 180
//! free logits) and a uniform p(z₂). Weights start Glorot-uniform, biases at zero
//! (TensorFlow's defaults, which the authors used).
//!
//! **Objective.** f(z) = −ln p(x | z) − ln p(z) + ln q(z | x), the single-sample
//! negative ELBO; its mean over a split is what every table reports (nats).
//!
//! **The KL part.** The authors' ARSM code puts ln q − ln p inside f and feeds the
//! whole f to the estimator, holding q's logits fixed inside f (the dropped term
//! E_q[∇ ln q] is zero, so this stays unbiased). Their REINFORCE code uses
//! f = −ln p(x|z) + KL(q‖p) instead, and Jang et al.'s Gumbel-Softmax code differentiates
//! the reconstruction through the relaxation and adds the analytic KL. probrl follows
//! each: the score-function estimators (REINFORCE, RLOO, RELAX, AR, ARS, ARSM) use the
//! sampled form by default (`kl = "sampled"`), or the reconstruction alone plus the
//! exact ∇KL with `kl = "analytic"`; the Gumbel-Softmax estimators always use the
//! analytic KL. Whatever the training objective, evaluation is the same sampled
//! single-sample −ELBO for every estimator.

pub(crate) mod gradient;
#[cfg(test)]
mod tests;
mod train;
pub mod variance;

use probrl_estimators::Rng;
use probrl_nn::{DenseActivation, DenseCache, DenseMlp, fastmath};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::ExperimentError;
use crate::mnist::PIXELS;

pub use train::{
    EpochExperiment, EpochRecord, RunOptions, RunResult, Stored, VaeOptions, VaeSummary,
    finished_epochs, resumable, resume_or_replace, stored, train_epochs, train_vae,
};

/// A gradient estimator for the encoder of a categorical VAE.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VaeEstimator {
    /// Score function f(z)∇ln q(z), no baseline (eq. 2.4).
    Reinforce,
    /// REINFORCE with a leave-one-out baseline over `rloo_samples` draws.
    Rloo,
    /// RELAX (Grathwohl et al. 2018) with a learned control variate r_ρ(z, x).
    Relax,
    /// Straight-through Gumbel-Softmax: hard sample forward, relaxed backward.
    StGumbelSoftmax,
    /// Gumbel-Softmax: the decoder sees the relaxed sample.
    GumbelSoftmax,
    /// Augment-REINFORCE (eq. 2.5).
    Ar,
    /// Augment-REINFORCE-swap (eq. 2.8).
    Ars,
    /// Augment-REINFORCE-swap-merge (eq. 2.9, Prop 7; Prop 8 / Algorithm 3 for two
    /// layers).
    Arsm,
    /// ReinMax (Liu et al. 2023): hard sample forward, the second-order
    /// straight-through backward of their Algorithm 1 (τ from the Gumbel-Softmax
    /// schedule).
    Reinmax,
    /// Gumbel-Rao (Paulus et al. 2021): straight-through Gumbel-Softmax with its
    /// relaxation Rao-Blackwellised over `rao_samples` Gumbel draws conditional on the
    /// hard sample.
    GumbelRao,
}

impl VaeEstimator {
    /// Every estimator, in Table 2.1's order, then those the dissertation did not run.
    pub const ALL: [Self; 10] = [
        Self::Reinforce,
        Self::Rloo,
        Self::Relax,
        Self::StGumbelSoftmax,
        Self::GumbelSoftmax,
        Self::Ar,
        Self::Ars,
        Self::Arsm,
        Self::Reinmax,
        Self::GumbelRao,
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Reinforce => "reinforce",
            Self::Rloo => "rloo",
            Self::Relax => "relax",
            Self::StGumbelSoftmax => "st-gumbel-softmax",
            Self::GumbelSoftmax => "gumbel-softmax",
            Self::Ar => "ar",
            Self::Ars => "ars",
            Self::Arsm => "arsm",
            Self::Reinmax => "reinmax",
            Self::GumbelRao => "gumbel-rao",
        }
    }

    /// Parses a command-line name; unknown names get the closest known one.
    pub fn from_name(name: &str) -> Result<Self, ExperimentError> {
        crate::parse_name("estimator", name, &Self::ALL, Self::name)
    }

    /// Whether the estimator trains the two-layer VAE (Table 2.1 has ARSM-2layer and
    /// Gumbel-S.-2layer, the latter straight-through in the authors' code).
    pub fn supports_two_layers(self) -> bool {
        matches!(self, Self::Arsm | Self::StGumbelSoftmax)
    }
}

/// How the KL part of the ELBO enters the score-function estimators (module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum KlMode {
    /// f = −ln p(x|z) − ln p(z) + ln q(z|x) goes to the estimator (the ARSM code).
    #[default]
    Sampled,
    /// f = −ln p(x|z) goes to the estimator; ∇KL(q‖p) is added exactly.
    Analytic,
}

/// Everything that defines a VAE run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VaeConfig {
    /// The encoder gradient estimator.
    pub estimator: VaeEstimator,
    /// Stochastic layers: 1 (eq. 2.14) or 2 (eq. 2.15).
    pub layers: usize,
    /// Categorical variables per layer, K.
    pub latent_dims: usize,
    /// Categories per variable, C.
    pub categories: usize,
    /// Hidden widths of the encoder (the decoder mirrors them).
    pub hidden: Vec<usize>,
    /// Mini-batch size (200 in the dissertation).
    pub batch_size: usize,
    /// Adam's learning rate (chosen from {5, 1, 0.5}·10⁻⁴ on validation in the paper).
    pub learning_rate: f64,
    /// Training epochs (1,000 in the paper).
    pub epochs: usize,
    /// Seed of initialisation, shuffling and every sample.
    pub seed: u64,
    /// How the KL term enters the score-function estimators.
    pub kl: KlMode,
    /// Draws per data point for RLOO (≥ 2).
    pub rloo_samples: usize,
    /// Relaxed samples per data point for Gumbel-Softmax and ST Gumbel-Softmax, their
    /// gradients averaged (≥ 1; §2.4.2 ran 25 "to run as fast as ARSM").
    #[serde(default = "default_gumbel_samples")]
    pub gumbel_samples: usize,
    /// Conditional Gumbel draws per hard sample for Gumbel-Rao (≥ 1; Paulus et al.
    /// report gains up to 10 and beyond).
    #[serde(default = "default_rao_samples")]
    pub rao_samples: usize,
    /// Initial Gumbel-Softmax temperature τ₀ (Jang et al.: 1.0).
    pub temperature: f64,
    /// Lowest temperature of the annealing schedule (0.5).
    pub min_temperature: f64,
    /// τ = max(τ_min, τ₀·exp(−rate·step)), updated every 1,000 steps (rate 1e-5).
    pub anneal_rate: f64,
    /// Decay of the moving moments behind the gradient variance of Fig A.3 (0.999).
    pub variance_decay: f64,
    /// Hidden width of RELAX's control-variate network r_ρ(z, x).
    #[serde(default = "default_relax_hidden")]
    pub relax_hidden: usize,
}

fn default_relax_hidden() -> usize {
    200
}

fn default_gumbel_samples() -> usize {
    1
}

fn default_rao_samples() -> usize {
    10
}

impl VaeConfig {
    /// The dissertation's settings for `estimator` with `layers` stochastic layers.
    pub fn paper(estimator: VaeEstimator, layers: usize) -> Self {
        Self {
            estimator,
            layers,
            latent_dims: 20,
            categories: 10,
            hidden: vec![512, 256],
            batch_size: 200,
            learning_rate: 5e-4,
            epochs: 1000,
            seed: 0,
            kl: KlMode::Sampled,
            rloo_samples: 2,
            gumbel_samples: 1,
            rao_samples: 10,
            temperature: 1.0,
            min_temperature: 0.5,
            anneal_rate: 1e-5,
            variance_decay: 0.999,
            relax_hidden: 200,
        }
    }

    /// Rejects settings that cannot train, with a message naming the field.
    pub fn check(&self) -> Result<(), ExperimentError> {
        let bad = |m: String| Err(ExperimentError::Config(m));
        if !(1..=2).contains(&self.layers) {
            return bad(format!("layers must be 1 or 2, got {}", self.layers));
        }
        if self.layers == 2 && !self.estimator.supports_two_layers() {
            return bad(format!(
                "the two-layer VAE is trained with arsm or st-gumbel-softmax (Table 2.1), not {}",
                self.estimator.name()
            ));
        }
        if self.latent_dims == 0 || self.categories < 2 || self.categories > 256 {
            return bad(format!(
                "need latent_dims ≥ 1 and 2 ≤ categories ≤ 256, got {} and {}",
                self.latent_dims, self.categories
            ));
        }
        if self.hidden.contains(&0) {
            return bad("hidden widths must be positive".into());
        }
        if self.batch_size == 0 {
            return bad("batch_size must be positive".into());
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad(format!(
                "learning_rate must be positive, got {}",
                self.learning_rate
            ));
        }
        if self.rloo_samples < 2 {
            return bad(format!(
                "rloo_samples must be ≥ 2, got {}",
                self.rloo_samples
            ));
        }
        if self.gumbel_samples == 0 || self.rao_samples == 0 {
            return bad("gumbel_samples and rao_samples must be ≥ 1".into());
        }
        if self.gumbel_samples > 1
            && !(self.layers == 1
                && matches!(
                    self.estimator,
                    VaeEstimator::GumbelSoftmax
                        | VaeEstimator::StGumbelSoftmax
                        | VaeEstimator::Reinmax
                        | VaeEstimator::GumbelRao
                ))
        {
            return bad(format!(
                "gumbel_samples = {} is for the one-layer Gumbel-Softmax estimators and ReinMax, not {} with {} layer(s)",
                self.gumbel_samples,
                self.estimator.name(),
                self.layers
            ));
        }
        if !(self.temperature > 0.0 && self.min_temperature > 0.0) {
            return bad("temperatures must be positive".into());
        }
        if !(0.0..1.0).contains(&self.variance_decay) {
            return bad(format!(
                "variance_decay must be in [0, 1), got {}",
                self.variance_decay
            ));
        }
        Ok(())
    }

    /// Gumbel-Softmax temperature at optimisation step `step`.
    pub fn temperature_at(&self, step: u64) -> f64 {
        let stepped = (step / 1000 * 1000) as f64;
        (self.temperature * (-self.anneal_rate * stepped).exp()).max(self.min_temperature)
    }
}

/// A linear categorical layer between two sets of K one-hot variables
/// (q(z₂ | z₁) and p(z₁ | z₂) of the two-layer model).
#[derive(Clone, Debug, PartialEq)]
pub struct LinearCategorical {
    /// K·C one-hot inputs → K(C−1) free logits.
    pub net: DenseMlp,
}

/// The networks of a categorical VAE.
#[derive(Clone, Debug, PartialEq)]
pub struct CategoricalVae {
    /// K categorical variables per layer.
    pub latent_dims: usize,
    /// C categories each.
    pub categories: usize,
    /// x → free logits of q(z₁ | x).
    pub encoder: DenseMlp,
    /// one-hot z₁ → Bernoulli logits of p(x | z₁).
    pub decoder: DenseMlp,
    /// The two-layer model's q(z₂ | z₁) and p(z₁ | z₂).
    pub upper: Option<(LinearCategorical, LinearCategorical)>,
    /// RELAX's control variate r_ρ([z, x]) → ℝ (RELAX only).
    pub control_variate: Option<DenseMlp>,
}

/// Rows per parallel task when decoding pseudo vectors.
const DECODE_CHUNK: usize = 256;

impl CategoricalVae {
    /// Builds the networks of `config`, initialised from `rng`.
    pub fn new(config: &VaeConfig, rng: &mut Rng) -> Self {
        let act = DenseActivation::LeakyRelu(0.2);
        let (k, c) = (config.latent_dims, config.categories);
        let mut enc_sizes = vec![PIXELS];
        enc_sizes.extend(&config.hidden);
        enc_sizes.push(k * (c - 1));
        let mut dec_sizes = vec![k * c];
        dec_sizes.extend(config.hidden.iter().rev());
        dec_sizes.push(PIXELS);
        let encoder = DenseMlp::new_glorot(&enc_sizes, act, rng);
        let decoder = DenseMlp::new_glorot(&dec_sizes, act, rng);
        let upper = (config.layers == 2).then(|| {
            let linear = |rng: &mut Rng| LinearCategorical {
                net: DenseMlp::new_glorot(&[k * c, k * (c - 1)], act, rng),
            };
            (linear(rng), linear(rng))
        });
        let control_variate = (config.estimator == VaeEstimator::Relax)
            .then(|| DenseMlp::new_glorot(&[k * c + PIXELS, config.relax_hidden, 1], act, rng));
        Self {
            latent_dims: k,
            categories: c,
            encoder,
            decoder,
            upper,
            control_variate,
        }
    }

    /// The networks in a fixed order (for optimisers and checkpoints).
    pub fn networks(&self) -> Vec<(&'static str, &DenseMlp)> {
        let mut nets = vec![("encoder", &self.encoder), ("decoder", &self.decoder)];
        if let Some((q2, p1)) = &self.upper {
            nets.push(("posterior2", &q2.net));
            nets.push(("prior1", &p1.net));
        }
        if let Some(cv) = &self.control_variate {
            nets.push(("control_variate", cv));
        }
        nets
    }

    /// Mutable [`CategoricalVae::networks`].
    pub fn networks_mut(&mut self) -> Vec<&mut DenseMlp> {
        let mut nets = vec![&mut self.encoder, &mut self.decoder];
        if let Some((q2, p1)) = &mut self.upper {
            nets.push(&mut q2.net);
            nets.push(&mut p1.net);
        }
        if let Some(cv) = &mut self.control_variate {
            nets.push(cv);
        }
        nets
    }

    /// Free logits (`n × K(C−1)`) → full logits (`n × K × C`, first category 0), f64.
    fn full_logits(&self, free: &[f32]) -> Vec<f64> {
        let (k, c) = (self.latent_dims, self.categories);
        let rows = free.len() / (c - 1);
        let mut full = vec![0.0; rows * c];
        for (out, row) in full.chunks_exact_mut(c).zip(free.chunks_exact(c - 1)) {
            for (o, &v) in out[1..].iter_mut().zip(row) {
                *o = v as f64;
            }
        }
        debug_assert_eq!(rows % k, 0);
        full
    }

    /// Full-logit gradients (`n × K × C`) → free-logit gradients scaled by `scale`.
    fn free_gradient(&self, full: &[f64], scale: f64) -> Vec<f32> {
        let c = self.categories;
        let mut free = Vec::with_capacity(full.len() / c * (c - 1));
        for row in full.chunks_exact(c) {
            free.extend(row[1..].iter().map(|&g| (g * scale) as f32));
        }
        free
    }

    /// One-hot rows (`n × K·C`) of flattened action vectors (`n × K`).
    fn one_hot(&self, actions: &[u8]) -> Vec<f32> {
        one_hot(actions, self.categories)
    }

    /// −ln p(x | z) for decoder logits `logits` (`n × 784`) against images `owner[r]`
    /// of `images`.
    fn reconstruction(logits: &[f32], images: &[f32], owner: &[usize]) -> Vec<f64> {
        logits
            .par_chunks(PIXELS)
            .zip(owner.par_iter())
            .map(|(l, &i)| neg_bernoulli_log_lik(l, &images[i * PIXELS..(i + 1) * PIXELS]))
            .collect()
    }

    /// −ln p(x | z₁) of each action vector (`n × K`, owner image `owner[r]`), keeping no
    /// activations: blocks of rows run in parallel, each through the whole decoder
    /// (one-hot first layer as a sum of weight rows), so results do not depend on the
    /// thread count.
    fn reconstruct_all(&self, actions: &[u8], images: &[f32], owner: &[usize]) -> Vec<f64> {
        let (k, c) = (self.latent_dims, self.categories);
        actions
            .par_chunks(DECODE_CHUNK * k)
            .zip(owner.par_chunks(DECODE_CHUNK))
            .flat_map_iter(|(rows, owners)| {
                let active: Vec<u32> = rows
                    .chunks_exact(k)
                    .flat_map(|z| {
                        z.iter()
                            .enumerate()
                            .map(move |(d, &a)| (d * c + a as usize) as u32)
                    })
                    .collect();
                let logits =
                    self.decoder
                        .predict_sparse_binary(&active, k, &mut Default::default());
                logits
                    .chunks_exact(PIXELS)
                    .zip(owners)
                    .map(|(l, &i)| neg_bernoulli_log_lik(l, &images[i * PIXELS..(i + 1) * PIXELS]))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// The encoder's full logits for `n` images.
    fn encode(&self, images: &[f32], n: usize, cache: &mut DenseCache) -> Vec<f64> {
        self.encoder.forward(images, n, cache);
        self.full_logits(cache.output())
    }

    /// Full logits of a linear categorical layer applied to one-hot action vectors.
    fn linear_logits(&self, layer: &LinearCategorical, actions: &[u8], n: usize) -> Vec<f64> {
        let mut cache = DenseCache::default();
        layer.net.forward(&self.one_hot(actions), n, &mut cache);
        self.full_logits(cache.output())
    }

    /// The single-sample −ELBO of each image with z drawn from q (and z₂ ~ q(z₂|z₁) in
    /// the two-layer model), from `rng_seed`'s streams.
    pub fn neg_elbo(&self, images: &[f32], rng_seed: u64) -> Vec<f64> {
        let n = images.len() / PIXELS;
        let (k, c) = (self.latent_dims, self.categories);
        let mut cache = DenseCache::default();
        let logits = self.encode(images, n, &mut cache);
        let z1: Vec<u8> = (0..n)
            .into_par_iter()
            .flat_map_iter(|i| {
                let mut rng = Rng::stream(rng_seed, i as u64);
                sample_rows(&logits[i * k * c..(i + 1) * k * c], c, &mut rng)
            })
            .collect();
        let owner: Vec<usize> = (0..n).collect();
        let recon = self.reconstruct_all(&z1, images, &owner);
        let log_q1 = log_probs(&logits, &z1, c, k);
        let log_uniform = -(k as f64) * (c as f64).ln();
        match &self.upper {
            None => (0..n).map(|i| recon[i] + log_q1[i] - log_uniform).collect(),
            Some((q2, p1)) => {
                let logits2 = self.linear_logits(q2, &z1, n);
                let z2: Vec<u8> = (0..n)
                    .into_par_iter()
                    .flat_map_iter(|i| {
                        let mut rng = Rng::stream(rng_seed ^ 0x5EC0_17D0, i as u64);
                        sample_rows(&logits2[i * k * c..(i + 1) * k * c], c, &mut rng)
                    })
                    .collect();
                let log_q2 = log_probs(&logits2, &z2, c, k);
                let prior_logits = self.linear_logits(p1, &z2, n);
                let log_p1 = log_probs(&prior_logits, &z1, c, k);
                (0..n)
                    .map(|i| recon[i] + log_q1[i] + log_q2[i] - log_p1[i] - log_uniform)
                    .collect()
            }
        }
    }
}

/// One-hot rows of category codes (`n × K` codes → `n × K·C`).
pub(crate) fn one_hot(codes: &[u8], categories: usize) -> Vec<f32> {
    let mut x = vec![0.0; codes.len() * categories];
    for (i, &a) in codes.iter().enumerate() {
        x[i * categories + a as usize] = 1.0;
    }
    x
}

probrl_nn::simd_levels! {
    /// −Σ_d ln Bernoulli(x_d; σ(l_d)) = Σ_d softplus(t_d) with t_d = (1 − 2x_d)·l_d.
    ///
    /// softplus(t) = max(t, 0) + ln(1 + e^{−|t|}); the logarithms are merged as the log of
    /// a product over blocks of 32 pixels (each factor lies in (1, 2], so a block's product
    /// stays below 2³² and is exact to ~1e-14 in f64): one logarithm per block instead of
    /// one per pixel, which was a third of an ARSM step. e^{−|t|} is
    /// [`fastmath::exp`] (the bits of glibc's `expf`) so that the loop vectorises; eight
    /// blocks are multiplied side by side, each in its own order.
    pub(crate) fn neg_bernoulli_log_lik(logits: &[f32], x: &[f32]) -> f64 {
        const BLOCK: usize = 32;
        const LANES: usize = 8;
        const GROUP: usize = BLOCK * LANES;
        let n = logits.len().min(x.len());
        let (mut total, mut start) = (0.0f64, 0);
        let (mut positive, mut factor) = ([0.0f32; GROUP], [0.0f64; GROUP]);
        while start + GROUP <= n {
            let (l, xs) = (&logits[start..start + GROUP], &x[start..start + GROUP]);
            for (i, (&lv, &xv)) in l.iter().zip(xs).enumerate() {
                let t = if xv > 0.5 { -lv } else { lv };
                positive[i] = t.max(0.0);
                factor[i] = 1.0 + fastmath::exp(-t.abs()) as f64;
            }
            let (mut linear, mut product) = ([0.0f32; LANES], [1.0f64; LANES]);
            for j in 0..BLOCK {
                for b in 0..LANES {
                    linear[b] += positive[b * BLOCK + j];
                    product[b] *= factor[b * BLOCK + j];
                }
            }
            for (linear, product) in linear.iter().zip(&product) {
                total += *linear as f64 + product.ln();
            }
            start += GROUP;
        }
        for (l, xs) in logits[start..n]
            .chunks(BLOCK)
            .zip(x[start..n].chunks(BLOCK))
        {
            total += block_neg_log_lik(l, xs);
        }
        total
    }
}

/// One block's Σ max(t, 0) + ln Π (1 + e^{−|t|}), pixel by pixel.
#[inline(always)]
fn block_neg_log_lik(logits: &[f32], x: &[f32]) -> f64 {
    let mut linear = 0.0f32;
    let mut product = 1.0f64;
    for (&lv, &xv) in logits.iter().zip(x) {
        let t = if xv > 0.5 { -lv } else { lv };
        linear += t.max(0.0);
        product *= 1.0 + fastmath::exp(-t.abs()) as f64;
    }
    linear as f64 + product.ln()
}

/// z_k ~ Cat(σ(φ_k)) per row by the Gumbel-max trick.
pub(crate) fn sample_rows(logits: &[f64], categories: usize, rng: &mut Rng) -> Vec<u8> {
    logits
        .chunks_exact(categories)
        .map(|row| {
            let mut best = (f64::NEG_INFINITY, 0u8);
            for (c, &l) in row.iter().enumerate() {
                let v = l + rng.gumbel();
                if v > best.0 {
                    best = (v, c as u8);
                }
            }
            best.1
        })
        .collect()
}

/// Σ_k ln σ(φ_k)_{z_k} per data point (`logits` is `n × K × C`, `actions` `n × K`).
pub(crate) fn log_probs(
    logits: &[f64],
    actions: &[u8],
    categories: usize,
    dims: usize,
) -> Vec<f64> {
    let table = log_softmax_rows(logits, categories);
    table
        .chunks_exact(dims * categories)
        .zip(actions.chunks_exact(dims))
        .map(|(point, z)| log_prob(point, z, categories))
        .collect()
}

/// ln σ(φ_k)_c for every row of a logit matrix (same shape): computed once, it turns
/// ln q(z) of each of the many vectors an estimator evaluates into K look-ups.
pub(crate) fn log_softmax_rows(logits: &[f64], categories: usize) -> Vec<f64> {
    logits
        .chunks_exact(categories)
        .flat_map(|row| {
            let lse = log_sum_exp(row);
            row.iter().map(move |&v| v - lse)
        })
        .collect()
}

/// Σ_k ln σ(φ_k)_{z_k} from one point's [`log_softmax_rows`] table (`K × C`).
pub(crate) fn log_prob(table: &[f64], z: &[u8], categories: usize) -> f64 {
    table
        .chunks_exact(categories)
        .zip(z)
        .map(|(row, &a)| row[a as usize])
        .sum()
}

/// ln Σ_c e^{φ_c}.
pub(crate) fn log_sum_exp(row: &[f64]) -> f64 {
    let max = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    max + row.iter().map(|&v| (v - max).exp()).sum::<f64>().ln()
}
