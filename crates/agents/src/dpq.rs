//! DPQ — Q-learning for continuous actions over a diverse proposal policy (the
//! dissertation's §5.2.1). The proposal is π(a|s) = f_θ(s) ⊙ ε, ε ~ p_φ(ε|s): a
//! deterministic policy times a contextual mask (Fan et al. 2021), one mask entry per
//! action dimension. Per gradient step, on a minibatch (s, a, r, s′, d):
//!
//! 1. targets: N candidates at s′ — f̄(s′) itself and N − 1 masked copies
//!    clip(f̄(s′) ⊙ ε_j, −1, 1), ε_j ~ p_φ(·|s′) — and
//!    y = r + γ(1 − d) max_j min_k Q̄_k(s′, a′_j) (DQN's max over the candidate set,
//!    TD3's clipped double Q on each candidate);
//! 2. critics: J(Q) = Σ_k mean (Q_k(s, a) − y)²;
//! 3. every `policy_delay` steps: θ by the deterministic policy gradient (DDPG):
//!    J(θ) = −mean Q_1(s, f_θ(s)); φ by ascending §5.2.1's
//!    J(φ) = E_ε[Q_1(s, f_θ(s) ⊙ ε)] − λ·KL(p_φ(ε|s) ‖ p(ε)); soft target updates.
//!
//! Mask families (`mask`): Gaussian ε = 1 + σ_φ(s)·ξ, ξ ~ N(0, I), prior N(1, σ₀²),
//! reparameterised; Bernoulli ε ~ Bern(σ(ℓ_φ(s))), prior Bern(p₀), its gradient by ARM
//! (the binary case of Ch. 2's ARSM: the same evaluations, so ARSM at C = 2 is not a
//! separate estimator here) or RLOO. Acting takes the argmax of Q_1 over N candidates
//! at s; training adds TD3's N(0, σ²) exploration noise to it. f̄ is a target copy of
//! f_θ; the masks at s′ come from the online φ (a choice of this implementation: the
//! text names no target mask network).

use probrl_estimators::Rng;
use probrl_estimators::bernoulli::{ArmSample, bernoulli_rloo};
use probrl_nn::{Net, NetBackend, NetCache};

use crate::algo_config;
use crate::candidates::{best_of_each, mean_pairwise_distance, state_candidate_rows};
use crate::checkpoint::{Checkpointable, State};
use crate::ensemble;
use crate::episode::{Stream, rng_for};
use crate::error::TrainError;
use crate::metrics::Scalars;
use crate::networks::{
    Learner, NetSpec, concat_rows, deterministic_policy_gradient, polyak_update,
};
use crate::offpolicy::{OffPolicyAgent, load_request, run_request};
use crate::replay::Minibatch;
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;

/// The family of the proposal's masks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MaskFamily {
    /// Multiplicative Gaussian masks ε = 1 + σ_φ(s)·ξ (reparameterised gradient).
    Gaussian,
    /// Binary masks ε ~ Bern(σ(ℓ_φ(s))) (ARM or RLOO gradient).
    Bernoulli,
}

/// The gradient estimator of Bernoulli masks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MaskEstimator {
    /// ARM's antithetic pair (Yin & Zhou 2019), as Contextual Dropout trains its masks.
    Arm,
    /// REINFORCE with a leave-one-out baseline over two masks (the baseline estimator).
    Rloo,
}

crate::offpolicy_config! {
    /// DPQ's hyperparameters. §5.2.1 fixes none: the critic side is TD3's
    /// (Stable-Baselines3's values) [P: TD3], the proposal's are probrl's \[P\].
    pub struct DpqConfig {
        /// Discount factor γ. [P: TD3] 0.99
        pub gamma: f64 = 0.99,
        /// Soft target update rate τ. [P: TD3] 0.005
        pub tau: f64 = 0.005,
        /// Adam learning rate of f_θ, the mask network and the critics. [P: TD3] 1e-3
        pub learning_rate: f64 = 1e-3,
        /// Hidden layer widths (ReLU) of f_θ, the mask network and each critic. [P: TD3] 2×256
        pub hidden: Vec<usize> = vec![256, 256],
        /// Update θ, φ and the targets every this many gradient steps. [P: TD3] 2
        pub policy_delay: u64 = 2,
        /// Standard deviation σ of the exploration noise added to the chosen action. [P: TD3] 0.1
        pub exploration_noise: f64 = 0.1,
        /// N: candidate actions per state, f_θ(s) itself among them. \[P\] 10
        pub candidates: usize = 10,
        /// The masks' family: "gaussian" or "bernoulli". \[P\] gaussian
        pub mask: MaskFamily = MaskFamily::Gaussian,
        /// The prior p(ε): σ₀ of N(1, σ₀²) (Gaussian), the keep probability p₀ of Bern(p₀) (Bernoulli). \[P\] 0.3
        pub mask_prior: f64 = 0.3,
        /// λ: the weight of KL(p_φ(ε|s) ‖ p(ε)) in J(φ). \[P\] 0.1
        pub kl_weight: f64 = 0.1,
        /// The Bernoulli masks' gradient: "arm" or "rloo". \[P\] arm
        pub mask_estimator: MaskEstimator = MaskEstimator::Arm,
    }

    modes {
        mask_estimator: mask in ["bernoulli"],
    }

    loop(
        learning_starts: 10_000 => "Uniformly random actions and no training for this many steps. [P: rl-zoo] 10,000 as TD3",
        eval_every: 5_000 => "Evaluate every this many environment steps. \\[P\\] 5,000",
        eval_episodes: 10 => "Episodes per evaluation (argmax over fresh candidates, no exploration noise). \\[P\\] 10",
    )

    check(self) {
        algo_config::in_unit_interval("gamma", self.gamma)?;
        algo_config::in_unit_interval("tau", self.tau)?;
        algo_config::positive("learning_rate", self.learning_rate)?;
        algo_config::non_negative("exploration_noise", self.exploration_noise)?;
        algo_config::non_negative("kl_weight", self.kl_weight)?;
        algo_config::positive("mask_prior", self.mask_prior)?;
        if self.mask == MaskFamily::Bernoulli && self.mask_prior >= 1.0 {
            return Err(TrainError::Config(format!(
                "mask_prior: a Bernoulli prior's keep probability is below 1, not {}",
                self.mask_prior
            )));
        }
        algo_config::at_least_one(&[("policy_delay", self.policy_delay)])?;
        if self.candidates < 2 {
            return Err(TrainError::Config(format!(
                "candidates: at least 2 (f_θ(s) and one masked copy), not {}",
                self.candidates
            )));
        }
        algo_config::hidden_widths(&self.hidden)?;
        Ok::<(), TrainError>(())
    }
}

/// Per-environment config files, `configs/dpq/<env>.toml`.
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("dpq": continuous_control);

/// The registry's entry for `probrl train dpq`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "dpq",
    about: "Q-learning over a diverse proposal policy f(s)·ε with contextual masks (§5.2.1; Box actions)",
    describe: algo_config::describe::<DpqConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<DpqConfig>,
    run: |request| run_request(request, DpqConfig::loop_settings, make),
    load: |request| load_request(request, make),
};

/// The agent of a run, for training and for loading alike.
fn make(
    config: &DpqConfig,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
    backend: &NetBackend,
) -> Box<dyn OffPolicyAgent> {
    Box::new(Dpq::new(config, obs_dim, act_dim, seed, backend))
}

const SCALARS: &[&str] = &[
    "losses/qf1_loss",
    "losses/qf2_loss",
    "losses/actor_loss",
    "losses/mask_objective",
    "losses/mask_kl",
    "losses/qf1_values",
    "proposal/candidate_spread",
    "proposal/argmax_is_deterministic",
];

/// σ(x), stable at both ends.
fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// softplus(x) = ln(1 + eˣ), stable.
fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// The DPQ agent.
pub struct Dpq {
    config: DpqConfig,
    obs_dim: usize,
    act_dim: usize,
    actor: Learner,
    actor_target: Net,
    masks: Learner,
    critics: [Learner; 2],
    targets: [Net; 2],
    gradient_steps: u64,
    scalars: Scalars,
    actor_loss: f64,
    mask_objective: f64,
    mask_kl: f64,
    x: Vec<f32>,
}

/// The parameter vectors of a [`Dpq`] agent, for tests and inspection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DpqParams {
    /// f_θ.
    Actor,
    /// The mask network φ.
    Masks,
    /// Critic 1.
    Critic1,
}

/// One draw of the proposal's noise for a batch: Gaussian ξ or uniforms u, `B × K`.
#[derive(Clone, Debug)]
pub struct MaskNoise {
    /// Per (row, dimension): ξ ~ N(0, 1) (Gaussian) or u ~ U(0, 1) (Bernoulli).
    pub values: Vec<f32>,
}

impl Dpq {
    /// A DPQ agent, networks initialised from the run seed (f_θ, the mask network,
    /// critic 1, critic 2; the targets start as copies), on `backend`.
    pub fn new(
        config: &DpqConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        backend: &NetBackend,
    ) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = NetSpec::relu_adam(&config.hidden, backend);
        let lr = config.learning_rate;
        let actor = Learner::build(obs_dim, act_dim, lr, &spec, &mut rng);
        let masks = Learner::build(obs_dim, act_dim, lr, &spec, &mut rng);
        let critics = [
            Learner::build(obs_dim + act_dim, 1, lr, &spec, &mut rng),
            Learner::build(obs_dim + act_dim, 1, lr, &spec, &mut rng),
        ];
        Self {
            config: config.clone(),
            obs_dim,
            act_dim,
            actor_target: actor.net.clone(),
            targets: [critics[0].net.clone(), critics[1].net.clone()],
            actor,
            masks,
            critics,
            gradient_steps: 0,
            scalars: Scalars::new(SCALARS),
            actor_loss: f64::NAN,
            mask_objective: f64::NAN,
            mask_kl: f64::NAN,
            x: Vec::new(),
        }
    }

    /// The parameters `which`, mutable.
    pub fn params_mut(&mut self, which: DpqParams) -> &mut [f32] {
        match which {
            DpqParams::Actor => self.actor.net.params_mut(),
            DpqParams::Masks => self.masks.net.params_mut(),
            DpqParams::Critic1 => self.critics[0].net.params_mut(),
        }
    }

    /// f_θ's actions tanh(f_θ(s)) at `b` states (`obs`, `b × d`), its pass kept for
    /// the deterministic policy gradient.
    fn deterministic_actions(&mut self, obs: &[f32], b: usize) -> Vec<f32> {
        self.actor
            .forward_f32(obs, b)
            .iter()
            .map(|o| o.tanh())
            .collect()
    }

    /// The mask of `noise` value `n` under mask-network output `o`: Gaussian
    /// 1 + softplus(o)·ξ, Bernoulli 1[u < σ(o)].
    fn mask_value(&self, o: f32, n: f32) -> f32 {
        match self.config.mask {
            MaskFamily::Gaussian => 1.0 + softplus(o) * n,
            MaskFamily::Bernoulli => f32::from(u8::from(n < sigmoid(o))),
        }
    }

    /// A candidate: clip(a₀ ⊙ ε, −1, 1).
    fn masked(a0: f32, eps: f32) -> f32 {
        (a0 * eps).clamp(-1.0, 1.0)
    }

    /// Draws `rows × K` noise values for the masks with `rng`.
    fn draw_noise(&self, rows: usize, rng: &mut Rng) -> Vec<f32> {
        (0..rows * self.act_dim)
            .map(|_| match self.config.mask {
                MaskFamily::Gaussian => rng.normal() as f32,
                MaskFamily::Bernoulli => rng.uniform() as f32,
            })
            .collect()
    }

    /// The `N` candidates at each of `b` states from deterministic actions `a0`
    /// (`b × K`) and mask outputs `o` (`b × K`), candidate 0 being a₀ itself; `noise`
    /// holds (N − 1)·b·K values. Rows: state-major (`b·N × K`).
    fn candidates(&self, a0: &[f32], o: &[f32], noise: &[f32], b: usize) -> Vec<f32> {
        let (n, k) = (self.config.candidates, self.act_dim);
        let mut out = Vec::with_capacity(b * n * k);
        for r in 0..b {
            out.extend_from_slice(&a0[r * k..(r + 1) * k]);
            for j in 1..n {
                for i in 0..k {
                    let e = noise[((j - 1) * b + r) * k + i];
                    let eps = self.mask_value(o[r * k + i], e);
                    out.push(Self::masked(a0[r * k + i], eps));
                }
            }
        }
        out
    }

    /// Step 1: y = r + γ(1 − d)·max_j min_k Q̄_k(s′, a′_j), with `noise` for the
    /// masks at s′. Also returns the candidates' mean pairwise distance and how often
    /// the maximum is candidate 0 (f̄(s′) itself).
    pub fn targets_y(&mut self, batch: &Minibatch, noise: &[f32]) -> (Vec<f32>, f64, f64) {
        let (b, d, k, n) = (
            batch.len,
            self.obs_dim,
            self.act_dim,
            self.config.candidates,
        );
        let mut cache = NetCache::default();
        self.actor_target.forward(&batch.next_obs, b, &mut cache);
        let a0: Vec<f32> = cache.output().iter().map(|o| o.tanh()).collect();
        let o = self.masks.forward_f32(&batch.next_obs, b).to_vec();
        let cands = self.candidates(&a0, &o, noise, b);
        let mut x = Vec::new();
        state_candidate_rows(&batch.next_obs, d, &cands, k, n, &mut x);
        let mut caches: [NetCache; 2] = Default::default();
        let q = ensemble::min_of(
            &[&self.targets[0], &self.targets[1]],
            &x,
            b * n,
            &mut caches,
        );
        let gamma = self.config.gamma as f32;
        let best = best_of_each(&q, n);
        let deterministic = best.iter().filter(|(j, _)| *j == 0).count();
        let y = (0..b)
            .map(|r| batch.rewards[r] + gamma * (1.0 - batch.terminated[r]) * best[r].1)
            .collect();
        let spread = mean_pairwise_distance(&cands, n, k);
        (y, spread, deterministic as f64 / b as f64)
    }

    /// J(φ) at the current parameters on the batch's states for one noise draw
    /// (`B × K`; Gaussian ξ or Bernoulli u): the mean over states of Q_1(s, a(ε)) −
    /// λ·KL, and the mean KL. For the finite-difference tests (Gaussian).
    pub fn mask_objective(&mut self, batch: &Minibatch, noise: &MaskNoise) -> (f64, f64) {
        let (b, d, k) = (batch.len, self.obs_dim, self.act_dim);
        let a0 = self.deterministic_actions(&batch.obs, b);
        let o = self.masks.forward_f32(&batch.obs, b).to_vec();
        let a: Vec<f32> = (0..b * k)
            .map(|t| Self::masked(a0[t], self.mask_value(o[t], noise.values[t])))
            .collect();
        concat_rows(&batch.obs, d, &a, k, &mut self.x);
        let q = self.critics[0].forward_f32(&self.x, b);
        let q_mean = q.iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
        let kl = o.iter().map(|&oi| f64::from(self.kl(oi))).sum::<f64>() / b as f64;
        (q_mean - self.config.kl_weight * kl, kl)
    }

    /// KL(p_φ(ε_i|s) ‖ p(ε_i)) of one mask entry with network output `o`.
    fn kl(&self, o: f32) -> f32 {
        let prior = self.config.mask_prior as f32;
        match self.config.mask {
            // KL(N(1, σ²) ‖ N(1, σ₀²)) = ln(σ₀/σ) + σ²/(2σ₀²) − ½.
            MaskFamily::Gaussian => {
                let s = softplus(o).max(1e-12);
                (prior / s).ln() + s * s / (2.0 * prior * prior) - 0.5
            }
            // KL(Bern(π) ‖ Bern(p₀)).
            MaskFamily::Bernoulli => {
                let p = sigmoid(o).clamp(1e-7, 1.0 - 1e-7);
                p * (p / prior).ln() + (1.0 - p) * ((1.0 - p) / (1.0 - prior)).ln()
            }
        }
    }

    /// ∂KL/∂o of one mask entry.
    fn kl_derivative(&self, o: f32) -> f32 {
        let prior = self.config.mask_prior as f32;
        match self.config.mask {
            // (−1/σ + σ/σ₀²)·σ′(o), σ′ = sigmoid.
            MaskFamily::Gaussian => {
                let s = softplus(o).max(1e-12);
                (-1.0 / s + s / (prior * prior)) * sigmoid(o)
            }
            // π(1 − π)(o − logit p₀).
            MaskFamily::Bernoulli => {
                let p = sigmoid(o);
                p * (1.0 - p) * (o - (prior / (1.0 - prior)).ln())
            }
        }
    }

    /// The gradient of −J(φ) for the mask network's outputs (`B × K`, already divided
    /// by B) and J(φ)'s value and mean KL; `noise` as in [`Dpq::mask_objective`] (the
    /// Bernoulli estimators draw their own with `rng`). Needs f_θ's pass over the
    /// batch's states in `a0`.
    fn mask_output_gradient(
        &mut self,
        batch: &Minibatch,
        a0: &[f32],
        noise: &[f32],
        rng: &mut Rng,
    ) -> Result<(Vec<f32>, f64, f64), TrainError> {
        let (b, d, k) = (batch.len, self.obs_dim, self.act_dim);
        let o = self.masks.forward_f32(&batch.obs, b).to_vec();
        let lambda = self.config.kl_weight as f32;
        let kl = o.iter().map(|&oi| f64::from(self.kl(oi))).sum::<f64>() / b as f64;
        let mut d_o = vec![0.0f32; b * k];
        let q_value;
        match self.config.mask {
            MaskFamily::Gaussian => {
                // ∂Q/∂a through the reparameterised a = clip(a₀(1 + σξ)).
                let a: Vec<f32> = (0..b * k)
                    .map(|t| Self::masked(a0[t], self.mask_value(o[t], noise[t])))
                    .collect();
                concat_rows(&batch.obs, d, &a, k, &mut self.x);
                let q = self.critics[0].forward_f32(&self.x, b).to_vec();
                q_value = q.iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
                let g = self.critics[0].input_gradient(&vec![1.0; b]);
                for r in 0..b {
                    for i in 0..k {
                        let t = r * k + i;
                        let raw = a0[t] * (1.0 + softplus(o[t]) * noise[t]);
                        let inside = (-1.0..=1.0).contains(&raw);
                        let dq_do = if inside {
                            g[r * (d + k) + d + i] * a0[t] * noise[t] * sigmoid(o[t])
                        } else {
                            0.0
                        };
                        d_o[t] = -(dq_do - lambda * self.kl_derivative(o[t])) / b as f32;
                    }
                }
            }
            MaskFamily::Bernoulli => {
                // Two masks per state: ARM's antithetic pair or two RLOO samples.
                let logits: Vec<f64> = o.iter().map(|&v| f64::from(v)).collect();
                let mut pairs = Vec::with_capacity(b);
                let mut a = Vec::with_capacity(2 * b * k);
                for r in 0..b {
                    let row = &logits[r * k..(r + 1) * k];
                    let (z1, z2, sample) = match self.config.mask_estimator {
                        MaskEstimator::Arm => {
                            let s = ArmSample::draw(row, rng).map_err(TrainError::from)?;
                            (s.first().to_vec(), s.second().to_vec(), Some(s))
                        }
                        MaskEstimator::Rloo => {
                            let z = |rng: &mut Rng| -> Vec<bool> {
                                row.iter()
                                    .map(|&l| rng.uniform() < f64::from(sigmoid(l as f32)))
                                    .collect()
                            };
                            (z(rng), z(rng), None)
                        }
                    };
                    for z in [&z1, &z2] {
                        a.extend((0..k).map(|i| a0[r * k + i] * f32::from(u8::from(z[i]))));
                    }
                    pairs.push((z1, z2, sample));
                }
                let mut x = Vec::new();
                state_candidate_rows(&batch.obs, d, &a, k, 2, &mut x);
                let mut cache = NetCache::default();
                self.critics[0].net.forward(&x, 2 * b, &mut cache);
                let q = cache.output();
                q_value = q.iter().map(|&v| f64::from(v)).sum::<f64>() / (2 * b) as f64;
                for (r, (z1, z2, sample)) in pairs.iter().enumerate() {
                    let (f1, f2) = (f64::from(q[2 * r]), f64::from(q[2 * r + 1]));
                    let g = match sample {
                        Some(s) => s.gradient(f1, f2),
                        None => {
                            let masks: Vec<bool> = z1.iter().chain(z2).copied().collect();
                            bernoulli_rloo(&logits[r * k..(r + 1) * k], &masks, &[f1, f2])
                        }
                    }
                    .map_err(TrainError::from)?;
                    for (i, gi) in g.iter().enumerate() {
                        let t = r * k + i;
                        d_o[t] = -(*gi as f32 - lambda * self.kl_derivative(o[t])) / b as f32;
                    }
                }
            }
        }
        Ok((d_o, q_value - self.config.kl_weight * kl, kl))
    }

    /// The gradient of −J(φ) for the mask network's parameters at the current
    /// parameters, with `noise` (Gaussian ξ, `B × K`), not applied. For the tests.
    pub fn mask_gradient(
        &mut self,
        batch: &Minibatch,
        noise: &MaskNoise,
    ) -> Result<Vec<f32>, TrainError> {
        let a0 = self.deterministic_actions(&batch.obs, batch.len);
        let mut rng = Rng::new(0);
        let (d_o, _, _) = self.mask_output_gradient(batch, &a0, &noise.values, &mut rng)?;
        self.masks.forward_f32(&batch.obs, batch.len);
        self.masks.gradient(&d_o)
    }

    /// The action at one state: the argmax of Q_1 over N candidates drawn with `rng`.
    fn greedy(&mut self, obs: &[f32], rng: &mut Rng, action: &mut [f32]) -> Result<(), TrainError> {
        let (d, k, n) = (self.obs_dim, self.act_dim, self.config.candidates);
        let a0 = self.deterministic_actions(obs, 1);
        if let Some(i) = a0.iter().position(|v| !v.is_finite()) {
            return Err(TrainError::NonFinite(format!(
                "actor output [{i}] = {}",
                a0[i]
            )));
        }
        let o = self.masks.forward_f32(obs, 1).to_vec();
        let noise = self.draw_noise(n - 1, rng);
        let cands = self.candidates(&a0, &o, &noise, 1);
        let mut x = Vec::new();
        state_candidate_rows(obs, d, &cands, k, n, &mut x);
        let mut cache = NetCache::default();
        self.critics[0].net.forward(&x, n, &mut cache);
        let (best, _) = best_of_each(cache.output(), n)[0];
        action.copy_from_slice(&cands[best * k..(best + 1) * k]);
        Ok(())
    }
}

impl OffPolicyAgent for Dpq {
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f32],
        _extras: &mut [f32],
    ) -> Result<(), TrainError> {
        let obs32: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        self.greedy(&obs32, rng, action)?;
        if !deterministic {
            let sigma = self.config.exploration_noise as f32;
            for a in action.iter_mut() {
                *a = (*a + sigma * rng.normal() as f32).clamp(-1.0, 1.0);
            }
        }
        Ok(())
    }

    fn train_step(&mut self, batch: &Minibatch, rng: &mut Rng) -> Result<(), TrainError> {
        let (b, k, n) = (batch.len, self.act_dim, self.config.candidates);
        self.gradient_steps += 1;
        let policy_step = self.gradient_steps.is_multiple_of(self.config.policy_delay);
        // 1–2: targets over the candidates at s′, then the critics.
        let target_noise = self.draw_noise((n - 1) * b, rng);
        let (y, spread, deterministic) = self.targets_y(batch, &target_noise);
        concat_rows(&batch.obs, self.obs_dim, &batch.actions, k, &mut self.x);
        let critic = ensemble::regression_gradients(&mut self.critics, &self.x, &y, 1.0)?;
        let ((mse1, mse2), q_mean) = ((critic.mse[0], critic.mse[1]), critic.q1_mean);
        ensemble::apply_all(&mut self.critics, critic.gradients);
        if policy_step {
            // 3: φ on the updated critic at f_θ's current actions, then θ, then targets.
            let mask_noise = self.draw_noise(b, rng);
            let a0 = self.deterministic_actions(&batch.obs, b);
            let (d_o, objective, kl) = self.mask_output_gradient(batch, &a0, &mask_noise, rng)?;
            self.masks.forward_f32(&batch.obs, b);
            let g = self.masks.gradient(&d_o)?;
            self.masks.apply(g);
            (self.mask_objective, self.mask_kl) = (objective, kl);
            // f_θ's pass over the states is still the one `a0` came from.
            let dims = (self.obs_dim, k);
            let (net, cache) = self.critics[0].parts();
            let (g, loss) = deterministic_policy_gradient(
                &mut self.actor,
                (net, cache),
                dims,
                batch,
                &mut self.x,
            )?;
            self.actor.apply(g);
            self.actor_loss = loss;
            let tau = self.config.tau as f32;
            for (t, c) in self.targets.iter_mut().zip(&self.critics) {
                polyak_update(t.params_mut(), c.net.params(), tau);
            }
            polyak_update(self.actor_target.params_mut(), self.actor.net.params(), tau);
        }
        self.scalars.add(&[
            ("losses/qf1_loss", mse1),
            ("losses/qf2_loss", mse2),
            ("losses/actor_loss", self.actor_loss),
            ("losses/mask_objective", self.mask_objective),
            ("losses/mask_kl", self.mask_kl),
            ("losses/qf1_values", q_mean),
            ("proposal/candidate_spread", spread),
            ("proposal/argmax_is_deterministic", deterministic),
        ]);
        Ok(())
    }
}

impl Trainable for Dpq {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

impl Checkpointable for Dpq {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("actor", &mut self.actor)?;
        s.part("masks", &mut self.masks)?;
        s.numbered("critic", &mut self.critics)?;
        s.part("actor_target", &mut self.actor_target)?;
        s.numbered("target", &mut self.targets)?;
        s.u64("dpq.gradient_steps", &mut self.gradient_steps)?;
        s.f64("dpq.actor_loss", &mut self.actor_loss)?;
        s.f64("dpq.mask_objective", &mut self.mask_objective)?;
        s.f64("dpq.mask_kl", &mut self.mask_kl)?;
        s.part("dpq.scalars", &mut self.scalars)
    }
}
