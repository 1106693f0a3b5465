//! TRPO (Schulman et al. 2015; §3.2.1, eq. 3.4) for diagonal-Gaussian and for K × C
//! categorical policies, and CARSM-TRPO (§3.4.5): TRPO with its policy gradient
//! replaced by CARSM's (Theorem 5, Alg. 6).
//!
//! One update on T on-policy steps:
//!
//! 1. the policy gradient g at θ_old — A2C's (normalised GAE advantages from a learned
//!    V(s), the surrogate L(θ) = mean_t π_θ(a_t|s_t)/π_old(a_t|s_t)·Â_t + λ·mean H) or
//!    CARSM's (a critic Q(s, a), the surrogate L(θ) = (1/TKC) Σ g_tkc φ_tkc(θ) + λ/(TK)
//!    Σ H_tk, whose gradient at θ_old is the CARSM estimate);
//! 2. d = H⁻¹g by conjugate gradient with **exact** Fisher-vector products
//!    H v = (1/T) Σ_t J_tᵀ M_t J_t v + damping·v (J_t v by forward mode through the
//!    policy network, [`probrl_nn::DenseMlp::param_jvp`]; M_t the Fisher of the output
//!    distribution: diag(p) − ppᵀ per categorical dimension, 1/σ² for a Gaussian mean
//!    and 2 for log σ);
//! 3. the step θ = θ_old + sqrt(2δ / dᵀHd)·d (eq. 3.4), halved until the mean
//!    KL(π_old ‖ π_θ) ≤ δ and the surrogate improves (else no step);
//! 4. the value function (A2C) or the critic and target networks (CARSM) train.

use probrl_envs::Space;
use probrl_estimators::Rng;
use probrl_estimators::categorical::log_softmax_into;

use crate::advantages::{critic_step, normalised_gae};
use crate::algo_config;
use crate::carsm_critic::{CriticArsm, CriticSettings, TargetUpdate, TrueActionValue, policy_loss};
use crate::checkpoint::{Checkpointable, State};
use crate::distributions::HALF_LN_2PI;
use crate::episode::{Stream, rng_for};
use crate::episodic::{self, EnvShape, Init, Optimizer};
use crate::error::TrainError;
pub use crate::grid_policy::PolicyKind;
use crate::grid_policy::{ActionGrid, GridPolicy};
use crate::metrics::Scalars;
use crate::networks::{
    Actor, HiddenActivation, Learner, NetSpec, entropy_and_gradient, gaussian_act,
};
use crate::onpolicy::{OnPolicyAgent, Rollout, UpdateContext, UpdateReport};
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;

/// Which policy-gradient estimate TRPO's step is built on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GradientKind {
    /// A2C's score-function gradient with normalised GAE (TRPO's default).
    A2c,
    /// CARSM's (CARSM-TRPO, §3.4.5; categorical policies only).
    Carsm,
}

crate::episodic_config! {
    /// TRPO's and CARSM-TRPO's hyperparameters. Defaults: the dissertation's \[D\]
    /// (§3.2.1, App. B.2.2), OpenAI Baselines' TRPO \[B\], or probrl's \[P\].
    pub struct TrpoConfig {
        /// Policy-gradient estimate: "a2c" (TRPO) or "carsm" (CARSM-TRPO). \[D\] a2c
        pub gradient: GradientKind = GradientKind::A2c,
        /// Policy on a Box action space: "gaussian" or "discrete". \[D\] both in Fig 3.4; \[P\] gaussian
        pub policy: PolicyKind = PolicyKind::Gaussian,
        /// Bins per dimension C of a discretised Box space. \[D\] 11
        pub categories: usize = 11,
        /// Discount factor γ. \[D\] 0.99
        pub gamma: f64 = 0.99,
        /// GAE λ (gradient = a2c). \[B\] 0.98
        pub gae_lambda: f64 = 0.98,
        /// Hidden layer widths of every network. \[D\] 2×64
        pub hidden: Vec<usize> = vec![64, 64],
        /// Hidden activation: "relu" or "tanh". \[D\] tanh
        pub activation: HiddenActivation = HiddenActivation::Tanh,
        /// Initialisation: "pytorch" or "authors". \[P\] pytorch
        pub init: Init = Init::Pytorch,
        /// Optimiser of the value function and the critic: "adam" or "rmsprop". \[B\] adam
        pub optimizer: Optimizer = Optimizer::Adam,
        /// Maximum mean KL(π_old ‖ π_new) per step, δ. \[D\] 0.01
        pub max_kl: f64 = 0.01,
        /// Conjugate-gradient iterations. \[B\] 10
        pub cg_iterations: usize = 10,
        /// Damping added to the Fisher matrix. \[B\] 0.01
        pub cg_damping: f64 = 0.01,
        /// Halvings of the step the line search tries. \[B\] 10
        pub line_search_steps: usize = 10,
        /// Initial entropy coefficient λ (decayed by entropy_decay per update). \[D\] 0.01
        pub entropy_coef: f64 = 0.01,
        /// λ's factor per update. \[P\] 0.99
        pub entropy_decay: f64 = 0.99,
        /// Initial log σ of the Gaussian policy. \[B\] 0
        pub log_std_init: f64 = 0.0,
        /// Value-function learning rate (gradient = a2c). \[B\] 3e-4 → \[P\] 1e-3
        pub value_learning_rate: f64 = 1e-3,
        /// Full-batch value-function steps per update (gradient = a2c). \[D\] v_iter = 10
        pub value_steps: usize = 10,
        /// Steps per update T. \[D\] 2048
        pub n_steps: usize = 2048,
        /// Critic learning rate (gradient = carsm). \[D\] grid {1, 3}e-2
        pub critic_learning_rate: f64 = 0.01,
        /// Critic steps per update (gradient = carsm). \[D\] grid {50, 150}
        pub critic_steps: usize = 50,
        /// Soft target-update coefficient τ (gradient = carsm). \[D\] 0.01
        pub tau: f64 = 0.01,
        /// Target-update convention, as CARSM's (gradient = carsm): "authors" or "dissertation". \[C\] authors, as CARSM's default (the authors' `carsm_trpo.py` updates its targets so)
        pub target_update: TargetUpdate = TargetUpdate::Authors,
        /// Off-policy critic rows per update, L (0: L = T; gradient = carsm). \[D\] L = T
        pub off_policy_samples: usize = 0,
        /// Replay buffer capacity (gradient = carsm). \[C\] 1e5
        pub replay_size: usize = 100_000,
        /// Draws of ã ~ π′ for E Q′ (gradient = carsm). \[C\] 100
        pub target_samples: usize = 100,
        /// Value of the swaps that keep the true action: "return" (y_t, Alg. 6) or "critic" (gradient = carsm). \[D\] return
        pub true_action_value: TrueActionValue = TrueActionValue::Return,
    }

    modes {
        gae_lambda: gradient in ["a2c"],
        value_learning_rate: gradient in ["a2c"],
        value_steps: gradient in ["a2c"],
        critic_learning_rate: gradient in ["carsm"],
        critic_steps: gradient in ["carsm"],
        tau: gradient in ["carsm"],
        target_update: gradient in ["carsm"],
        off_policy_samples: gradient in ["carsm"],
        replay_size: gradient in ["carsm"],
        target_samples: gradient in ["carsm"],
        true_action_value: gradient in ["carsm"],
        categories: policy in ["discrete"],
        log_std_init: policy in ["gaussian"],
    }

    batch(batch_steps: 0, n_steps: self.n_steps)

    check(self) {
        episodic::check_common(
            self.gamma,
            &self.hidden,
            &[
                ("max_kl", self.max_kl),
                ("value_learning_rate", self.value_learning_rate),
                ("critic_learning_rate", self.critic_learning_rate),
            ],
            &[("entropy_coef", self.entropy_coef), ("cg_damping", self.cg_damping)],
        )?;
        algo_config::in_unit_interval("gae_lambda", self.gae_lambda)?;
        algo_config::in_unit_interval("tau", self.tau)?;
        algo_config::in_unit_interval("entropy_decay", self.entropy_decay)?;
        algo_config::at_least_one(&[
            ("cg_iterations", self.cg_iterations as u64),
            ("line_search_steps", self.line_search_steps as u64),
            ("n_steps", self.n_steps as u64),
            ("critic_steps", self.critic_steps as u64),
            ("replay_size", self.replay_size as u64),
            ("target_samples", self.target_samples as u64),
        ])?;
        algo_config::bins(self.categories)?;
        if self.gradient == GradientKind::Carsm && self.policy == PolicyKind::Gaussian {
            return Err(TrainError::Config(
                "gradient = \"carsm\" needs a categorical policy: set policy = \"discrete\"".into(),
            ));
        }
        Ok(())
    }
}

impl TrpoConfig {
    fn net_spec(&self) -> NetSpec {
        episodic::net_spec(
            &self.hidden,
            self.activation,
            self.init,
            self.optimizer,
            0.0,
        )
    }

    fn critic_settings(&self) -> CriticSettings {
        CriticSettings {
            gamma: self.gamma,
            spec: self.net_spec(),
            learning_rate: self.critic_learning_rate,
            steps: self.critic_steps,
            tau: self.tau,
            target_update: self.target_update,
            off_policy_samples: self.off_policy_samples,
            replay_size: self.replay_size,
            target_samples: self.target_samples,
        }
    }
}

/// Per-task config files of `probrl train trpo`.
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("trpo":
    "HalfCheetah", "Hopper", "Reacher", "Swimmer", "Walker2d", "LunarLanderContinuous-v3");

/// Per-task config files of `probrl train carsm-trpo`.
const BUILT_IN_CARSM: &[(&str, &str)] = crate::built_in_configs!("carsm-trpo":
    "HalfCheetah", "Hopper", "Reacher", "Swimmer", "Walker2d", "LunarLanderContinuous-v3");

/// The registry's entry for `probrl train trpo`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "trpo",
    about: "TRPO with exact Fisher-vector products, Gaussian or K×C categorical policy (§3.2.1)",
    describe: algo_config::describe::<TrpoConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<TrpoConfig>,
    run: |request| episodic::run_request(request, make),
    load: |request| episodic::load_request(request, make),
};

/// The registry's entry for `probrl train carsm-trpo`.
pub const ENTRY_CARSM: AlgorithmEntry = AlgorithmEntry {
    name: "carsm-trpo",
    about: "TRPO with CARSM's policy gradient (§3.4.5; discrete actions)",
    describe: algo_config::describe::<TrpoConfig>,
    preset: &["gradient=\"carsm\"", "policy=\"discrete\""],
    built_in: BUILT_IN_CARSM,
    validate: algo_config::validate::<TrpoConfig>,
    run: |request| episodic::run_request(request, make_carsm),
    load: |request| episodic::load_request(request, make_carsm),
};

/// The agent of a TRPO run, for training and for loading alike.
fn make(
    config: &TrpoConfig,
    env: &EnvShape,
    seed: u64,
) -> Result<Box<dyn OnPolicyAgent>, TrainError> {
    Ok(Box::new(Trpo::new(config, env, seed)?))
}

/// The agent of a CARSM-TRPO run: TRPO with gradient = carsm on a categorical policy
/// (the entry's preset); the user's own settings come after it.
fn make_carsm(
    config: &TrpoConfig,
    env: &EnvShape,
    seed: u64,
) -> Result<Box<dyn OnPolicyAgent>, TrainError> {
    if config.gradient != GradientKind::Carsm {
        return Err(TrainError::Config(
            "carsm-trpo uses gradient = \"carsm\"; for A2C's gradient run `probrl train trpo`"
                .into(),
        ));
    }
    make(config, env, seed)
}

/// The policy and the distribution it outputs.
enum Policy {
    /// Logits of K × C categories.
    Categorical { net: Learner, acting: GridPolicy },
    /// Means μ(s) and a state-independent log σ.
    Gaussian {
        net: Learner,
        log_std: Vec<f32>,
        actor: Actor,
    },
}

/// The output distribution over a batch at one θ: per row (t, k) the log
/// probabilities of the C categories, or the means with the log σ.
#[derive(Clone, Debug)]
enum Outputs {
    Categorical { log_probs: Vec<f64> },
    Gaussian { means: Vec<f64>, log_std: Vec<f64> },
}

impl Policy {
    fn net(&self) -> &Learner {
        match self {
            Self::Categorical { net, .. } | Self::Gaussian { net, .. } => net,
        }
    }

    fn net_mut(&mut self) -> &mut Learner {
        match self {
            Self::Categorical { net, .. } | Self::Gaussian { net, .. } => net,
        }
    }

    /// θ: the network's parameters, then log σ for a Gaussian.
    fn params(&self) -> Vec<f32> {
        let mut theta = self.net().net.params().to_vec();
        if let Self::Gaussian { log_std, .. } = self {
            theta.extend_from_slice(log_std);
        }
        theta
    }

    fn set_params(&mut self, theta: &[f32]) {
        let n = self.net().net.params().len();
        self.net_mut().net.params_mut().copy_from_slice(&theta[..n]);
        if let Self::Gaussian { log_std, .. } = self {
            log_std.copy_from_slice(&theta[n..]);
        }
    }

    /// The outputs at `obs` (keeping the forward pass for gradients and JVPs).
    fn outputs(&mut self, obs: &[f64], n: usize) -> Outputs {
        match self {
            Self::Categorical { net, acting } => {
                let c = acting.grid.categories;
                let logits: Vec<f64> = net.forward(obs, n).iter().map(|&v| v as f64).collect();
                let (mut probs, mut lp) = (Vec::new(), Vec::new());
                let mut log_probs = Vec::with_capacity(logits.len());
                for row in logits.chunks_exact(c) {
                    log_softmax_into(row, &mut probs, &mut lp);
                    log_probs.extend_from_slice(&lp);
                }
                Outputs::Categorical { log_probs }
            }
            Self::Gaussian { net, log_std, .. } => Outputs::Gaussian {
                means: net.forward(obs, n).iter().map(|&v| v as f64).collect(),
                log_std: log_std.iter().map(|&l| l as f64).collect(),
            },
        }
    }
}

impl Outputs {
    /// log π(a_t | s_t) per step, the actions given as bins (categorical) or values.
    fn log_likelihoods(&self, actions: &Actions, n: usize) -> Vec<f64> {
        match (self, actions) {
            (Self::Categorical { log_probs }, Actions::Bins { bins, categories }) => {
                let dims = bins.len() / n;
                (0..n)
                    .map(|t| {
                        (0..dims)
                            .map(|k| log_probs[(t * dims + k) * categories + bins[t * dims + k]])
                            .sum()
                    })
                    .collect()
            }
            (Self::Gaussian { means, log_std }, Actions::Values(values)) => {
                let dims = log_std.len();
                (0..n)
                    .map(|t| {
                        (0..dims)
                            .map(|k| {
                                let u =
                                    (values[t * dims + k] - means[t * dims + k]) / log_std[k].exp();
                                -0.5 * u * u - log_std[k] - HALF_LN_2PI
                            })
                            .sum()
                    })
                    .collect()
            }
            _ => unreachable!("actions follow the policy family"),
        }
    }

    /// Mean over states of the entropy Σ_k H(π_k(·|s)).
    fn mean_entropy(&self, n: usize) -> f64 {
        match self {
            Self::Categorical { log_probs } => {
                -log_probs.iter().map(|&l| l.exp() * l).sum::<f64>() / n as f64
            }
            Self::Gaussian { log_std, .. } => log_std.iter().map(|l| l + HALF_LN_2PI + 0.5).sum(),
        }
    }

    /// Mean over states of KL(self ‖ other).
    fn mean_kl(&self, other: &Outputs, n: usize) -> f64 {
        match (self, other) {
            (Self::Categorical { log_probs: old }, Self::Categorical { log_probs: new }) => {
                old.iter()
                    .zip(new)
                    .map(|(&lo, &ln)| lo.exp() * (lo - ln))
                    .sum::<f64>()
                    / n as f64
            }
            (
                Self::Gaussian {
                    means: mo,
                    log_std: so,
                },
                Self::Gaussian {
                    means: mn,
                    log_std: sn,
                },
            ) => {
                let dims = so.len();
                let mut kl = 0.0;
                for t in 0..n {
                    for k in 0..dims {
                        let (vo, vn) = ((2.0 * so[k]).exp(), (2.0 * sn[k]).exp());
                        let d = mo[t * dims + k] - mn[t * dims + k];
                        kl += sn[k] - so[k] + (vo + d * d) / (2.0 * vn) - 0.5;
                    }
                }
                kl / n as f64
            }
            _ => unreachable!("one policy family"),
        }
    }
}

/// The rollout's actions as the likelihoods need them.
enum Actions {
    Bins { bins: Vec<usize>, categories: usize },
    Values(Vec<f64>),
}

/// The TRPO and CARSM-TRPO agent.
pub struct Trpo {
    config: TrpoConfig,
    policy: Policy,
    /// V(s) for GAE (gradient = a2c).
    value: Option<Learner>,
    /// The critic, its targets and the replay buffer (gradient = carsm).
    carsm: Option<CriticArsm>,
    entropy_coef: f64,
    scalars: Scalars,
}

impl Trpo {
    /// The agent for `env`, networks initialised from the run seed (policy, then the
    /// value function or the critic).
    pub fn new(config: &TrpoConfig, env: &EnvShape, seed: u64) -> Result<Self, TrainError> {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = config.net_spec();
        let box_gaussian =
            matches!(env.action_space, Space::Box { .. }) && config.policy == PolicyKind::Gaussian;
        // The policy network's own optimiser is unused: TRPO sets θ itself.
        let policy = if box_gaussian {
            let dims = env.action_space.flat_dim();
            Policy::Gaussian {
                net: Learner::build(env.obs_dim, dims, 1.0, &spec, &mut rng),
                log_std: vec![config.log_std_init as f32; dims],
                actor: Actor::default(),
            }
        } else {
            let grid = ActionGrid::of(&env.action_space, config.categories)?;
            let outputs = grid.dims * grid.categories;
            Policy::Categorical {
                net: Learner::build(env.obs_dim, outputs, 1.0, &spec, &mut rng),
                acting: GridPolicy::new(grid),
            }
        };
        let (value, carsm) = match (config.gradient, &policy) {
            (GradientKind::A2c, _) => (
                Some(Learner::build(
                    env.obs_dim,
                    1,
                    config.value_learning_rate,
                    &spec,
                    &mut rng,
                )),
                None,
            ),
            (GradientKind::Carsm, Policy::Categorical { net, acting }) => (
                None,
                Some(CriticArsm::new(
                    &config.critic_settings(),
                    env.obs_dim,
                    acting.grid.clone(),
                    &net.net,
                    &mut rng,
                )),
            ),
            (GradientKind::Carsm, Policy::Gaussian { .. }) => {
                return Err(TrainError::Config(
                    "gradient = \"carsm\" needs a categorical policy".into(),
                ));
            }
        };
        Ok(Self {
            config: config.clone(),
            policy,
            value,
            carsm,
            entropy_coef: config.entropy_coef,
            scalars: Scalars::new(match config.gradient {
                GradientKind::A2c => SCALARS_A2C,
                GradientKind::Carsm => SCALARS_CARSM,
            }),
        })
    }

    /// θ: the policy network's parameters, then log σ for a Gaussian policy.
    pub fn params(&self) -> Vec<f32> {
        self.policy.params()
    }

    /// H v + damping·v at the current θ over the states `obs` (`n × obs_dim`): the
    /// product the conjugate gradient uses.
    pub fn fisher_product(
        &mut self,
        obs: &[f64],
        n: usize,
        v: &[f32],
    ) -> Result<Vec<f32>, TrainError> {
        let old = self.policy.outputs(obs, n);
        self.fisher_vector_product(&old, v, n)
    }

    /// The explicit Fisher matrix H + damping·I (row-major, P × P) at the current θ:
    /// (1/n) Σ_t J_tᵀ M_t J_t from every column J e_i — for checking the products on
    /// small policies.
    pub fn fisher_matrix(&mut self, obs: &[f64], n: usize) -> Result<Vec<f64>, TrainError> {
        let old = self.policy.outputs(obs, n);
        let p = self.policy.params().len();
        let net_len = self.policy.net().net.params().len();
        let columns: Vec<Vec<f32>> = (0..net_len)
            .map(|i| {
                let mut e = vec![0.0f32; net_len];
                e[i] = 1.0;
                let (network, cache) = self.policy.net_mut().parts();
                network.param_jvp(cache, &e)
            })
            .collect();
        let mut f = vec![0.0f64; p * p];
        for i in 0..net_len {
            for j in 0..net_len {
                f[i * p + j] =
                    fisher_form(&old, &columns[i], &columns[j], self.categories()) / n as f64;
            }
        }
        for i in net_len..p {
            f[i * p + i] = 2.0;
        }
        for i in 0..p {
            f[i * p + i] += self.config.cg_damping;
        }
        Ok(f)
    }

    /// Mean KL(π_θ ‖ π_theta) over `obs` from the current θ to `theta` (θ unchanged).
    pub fn mean_kl_to(&mut self, obs: &[f64], n: usize, theta: &[f32]) -> f64 {
        let current = self.policy.params();
        let old = self.policy.outputs(obs, n);
        self.policy.set_params(theta);
        let new = self.policy.outputs(obs, n);
        self.policy.set_params(&current);
        old.mean_kl(&new, n)
    }

    fn categories(&self) -> usize {
        match &self.policy {
            Policy::Categorical { acting, .. } => acting.grid.categories,
            Policy::Gaussian { .. } => 0,
        }
    }

    /// The Fisher-vector product H v + damping·v at the outputs `old` of the last
    /// forward pass (which the policy network keeps), for `n` states.
    fn fisher_vector_product(
        &mut self,
        old: &Outputs,
        v: &[f32],
        n: usize,
    ) -> Result<Vec<f32>, TrainError> {
        let damping = self.config.cg_damping as f32;
        let inv_n = 1.0 / n as f64;
        let net_len = self.policy.net().net.params().len();
        let net = self.policy.net_mut();
        let (network, cache) = net.parts();
        let jv = network.param_jvp(cache, &v[..net_len]);
        let m_jv: Vec<f32> = match old {
            Outputs::Categorical { log_probs } => {
                let c = match &self.policy {
                    Policy::Categorical { acting, .. } => acting.grid.categories,
                    Policy::Gaussian { .. } => unreachable!("categorical outputs"),
                };
                let mut out = vec![0.0f32; jv.len()];
                for (r, row) in jv.chunks_exact(c).enumerate() {
                    let lp = &log_probs[r * c..(r + 1) * c];
                    let mean: f64 = row.iter().zip(lp).map(|(&u, &l)| u as f64 * l.exp()).sum();
                    for ((o, &u), &l) in out[r * c..(r + 1) * c].iter_mut().zip(row).zip(lp) {
                        *o = (inv_n * l.exp() * (u as f64 - mean)) as f32;
                    }
                }
                out
            }
            Outputs::Gaussian { log_std, .. } => {
                let dims = log_std.len();
                jv.iter()
                    .enumerate()
                    .map(|(i, &u)| (inv_n * u as f64 / (2.0 * log_std[i % dims]).exp()) as f32)
                    .collect()
            }
        };
        let mut out = self.policy.net_mut().gradient(&m_jv)?;
        // The Fisher of log σ is 2 per dimension (no cross terms with the mean).
        out.extend(v[net_len..].iter().map(|&x| 2.0 * x));
        for (o, &x) in out.iter_mut().zip(v) {
            *o += damping * x;
        }
        Ok(out)
    }
}

/// uᵀ M v summed over rows for output tangents u, v of one pass: M = diag(p) − ppᵀ
/// per categorical row of `categories`, diag(1/σ²) for Gaussian means.
fn fisher_form(old: &Outputs, u: &[f32], v: &[f32], categories: usize) -> f64 {
    match old {
        Outputs::Categorical { log_probs } => {
            let mut total = 0.0;
            for (r, (ur, vr)) in u
                .chunks_exact(categories)
                .zip(v.chunks_exact(categories))
                .enumerate()
            {
                let p = &log_probs[r * categories..(r + 1) * categories];
                let (mut pu, mut pv, mut puv) = (0.0, 0.0, 0.0);
                for ((&a, &b), &l) in ur.iter().zip(vr).zip(p) {
                    let pc = l.exp();
                    pu += pc * a as f64;
                    pv += pc * b as f64;
                    puv += pc * a as f64 * b as f64;
                }
                total += puv - pu * pv;
            }
            total
        }
        Outputs::Gaussian { log_std, .. } => {
            let dims = log_std.len();
            u.iter()
                .zip(v)
                .enumerate()
                .map(|(i, (&a, &b))| a as f64 * b as f64 / (2.0 * log_std[i % dims]).exp())
                .sum()
        }
    }
}

/// Solves A x = b by `iterations` of conjugate gradient (A symmetric positive
/// definite, given as a product).
pub fn conjugate_gradient(
    mut product: impl FnMut(&[f32]) -> Result<Vec<f32>, TrainError>,
    b: &[f32],
    iterations: usize,
) -> Result<Vec<f32>, TrainError> {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut x = vec![0.0f64; b.len()];
    let mut r: Vec<f64> = b.iter().map(|&v| v as f64).collect();
    let mut p = r.clone();
    let mut rr = dot(&r, &r);
    for _ in 0..iterations {
        if rr < 1e-20 {
            break;
        }
        let p32: Vec<f32> = p.iter().map(|&v| v as f32).collect();
        let ap: Vec<f64> = product(&p32)?.iter().map(|&v| v as f64).collect();
        let alpha = rr / dot(&p, &ap);
        for i in 0..x.len() {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        let next = dot(&r, &r);
        let beta = next / rr;
        for (pi, ri) in p.iter_mut().zip(&r) {
            *pi = ri + beta * *pi;
        }
        rr = next;
    }
    Ok(x.iter().map(|&v| v as f32).collect())
}

/// The scalars of TRPO with A2C's gradient.
const SCALARS_A2C: &[&str] = &[
    "losses/surrogate_improvement",
    "charts/kl",
    "charts/step_fraction",
    "losses/value_loss",
    "charts/entropy_coef",
];

/// The scalars of CARSM-TRPO.
const SCALARS_CARSM: &[&str] = &[
    "losses/surrogate_improvement",
    "charts/kl",
    "charts/step_fraction",
    "losses/critic_loss",
    "charts/entropy_coef",
    "charts/unique_pseudo_actions",
    "charts/shut_down_share",
    "critic/q_rmse_returns",
    "critic/q_bias_returns",
    "critic/target_gap",
];

impl OnPolicyAgent for Trpo {
    fn record_width(&self) -> usize {
        match &self.policy {
            Policy::Categorical { acting, .. } => acting.record_width(),
            Policy::Gaussian { .. } => 0,
        }
    }

    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f64],
        record: &mut [f64],
    ) -> Result<(), TrainError> {
        match &mut self.policy {
            Policy::Categorical { net, acting } => {
                acting.act(net.dense(), obs, deterministic, rng, action, record)
            }
            Policy::Gaussian {
                net,
                log_std,
                actor,
            } => gaussian_act(actor, net.dense(), log_std, obs, deterministic, rng, action),
        }
    }

    fn train(
        &mut self,
        rollout: &Rollout,
        ctx: &UpdateContext<'_>,
    ) -> Result<UpdateReport, TrainError> {
        let n = rollout.len;
        let lambda = self.entropy_coef;
        let mut rng = rng_for(ctx.seed, Stream::Update, ctx.update, 0, 0);
        let (actions, recorded) = match &self.policy {
            Policy::Categorical { acting, .. } => {
                let (logits, exps, bins) = acting.split(rollout);
                let categories = acting.grid.categories;
                (Actions::Bins { bins, categories }, Some((logits, exps)))
            }
            Policy::Gaussian { .. } => (Actions::Values(rollout.actions.clone()), None),
        };
        // θ_old's forward pass stays in the policy network's cache for the gradient
        // and the Fisher-vector products.
        let old = self.policy.outputs(&rollout.obs, n);
        // 1. The surrogate and its gradient with respect to the outputs (and log σ).
        let (surrogate, d_outputs, d_log_std, critic_loss, stats) = match self.config.gradient {
            GradientKind::A2c => {
                let value = self
                    .value
                    .as_mut()
                    .expect("A2C's gradient has a value function");
                let (advantages, targets) =
                    normalised_gae(value, rollout, self.config.gamma, self.config.gae_lambda);
                let (d_out, d_log_std) = a2c_gradient(&old, &actions, &advantages, lambda, n);
                // 4. (A2C) the value function on this rollout's targets.
                let mut loss = f64::NAN;
                for _ in 0..self.config.value_steps {
                    loss = critic_step(value, &rollout.obs, &targets, 1.0)?;
                }
                let surrogate = Surrogate::A2c {
                    old_log_likelihoods: old.log_likelihoods(&actions, n),
                    advantages,
                };
                (surrogate, d_out, d_log_std, loss, None)
            }
            GradientKind::Carsm => {
                let core = self.carsm.as_mut().expect("CARSM's gradient has a critic");
                let (logits, exps) = recorded.as_ref().expect("a categorical policy");
                let Actions::Bins { bins, .. } = &actions else {
                    unreachable!("a categorical policy")
                };
                let estimate = core.estimate(
                    rollout,
                    logits,
                    exps,
                    bins,
                    &self.config.critic_settings(),
                    self.config.true_action_value,
                    &mut rng,
                )?;
                let (g, loss) = (estimate.g, estimate.critic_loss);
                let stats = (estimate.stats, estimate.diagnostics);
                let (dims, c) = (core.grid().dims, core.grid().categories);
                let Outputs::Categorical { log_probs } = &old else {
                    unreachable!("a categorical policy")
                };
                // −∂loss/∂φ of CARSM's policy loss; it is the same function of the
                // log-probabilities as of the logits (Σ_c g_tkc = 0 per row).
                let (d_loss, _, _) = policy_loss(log_probs, &g, dims, c, lambda);
                let d_out = d_loss.iter().map(|&d| -d).collect();
                (
                    Surrogate::Carsm {
                        g,
                        dims,
                        categories: c,
                    },
                    d_out,
                    Vec::new(),
                    loss,
                    Some(stats),
                )
            }
        };
        let mut gradient = self.policy.net_mut().gradient(&d_outputs)?;
        gradient.extend(d_log_std);
        // 2. d = H⁻¹ g by conjugate gradient.
        let iterations = self.config.cg_iterations;
        let direction = conjugate_gradient(
            |v| self.fisher_vector_product(&old, v, n),
            &gradient,
            iterations,
        )?;
        let hd = self.fisher_vector_product(&old, &direction, n)?;
        let dhd: f64 = direction
            .iter()
            .zip(&hd)
            .map(|(&a, &b)| a as f64 * b as f64)
            .sum();
        // 3. The step of eq. 3.4, halved until the KL bound holds and L improves.
        let theta_old = self.policy.params();
        let base = surrogate.value(&old, &actions, lambda, n);
        let scale = if dhd > 0.0 && dhd.is_finite() {
            (2.0 * self.config.max_kl / dhd).sqrt()
        } else {
            0.0
        };
        let (mut improvement, mut kl, mut fraction) = (0.0, 0.0, 0.0);
        let mut step = 1.0;
        for _ in 0..self.config.line_search_steps {
            let theta: Vec<f32> = theta_old
                .iter()
                .zip(&direction)
                .map(|(&t, &d)| t + (step * scale) as f32 * d)
                .collect();
            self.policy.set_params(&theta);
            let new = self.policy.outputs(&rollout.obs, n);
            let gain = surrogate.value(&new, &actions, lambda, n) - base;
            let divergence = old.mean_kl(&new, n);
            if divergence.is_finite() && divergence <= self.config.max_kl && gain > 0.0 {
                (improvement, kl, fraction) = (gain, divergence, step);
                break;
            }
            step *= 0.5;
        }
        if fraction == 0.0 {
            self.policy.set_params(&theta_old);
        }
        // 4. (CARSM) the target networks follow.
        if let (Some(core), Policy::Categorical { net, .. }) = (self.carsm.as_mut(), &self.policy) {
            core.update_targets(&net.net, &self.config.critic_settings());
        }
        let critic_loss_name = match self.config.gradient {
            GradientKind::A2c => "losses/value_loss",
            GradientKind::Carsm => "losses/critic_loss",
        };
        let mut values = vec![
            ("losses/surrogate_improvement", improvement),
            ("charts/kl", kl),
            ("charts/step_fraction", fraction),
            (critic_loss_name, critic_loss),
            ("charts/entropy_coef", lambda),
        ];
        if let Some((s, diagnostics)) = stats {
            values.extend([
                ("charts/unique_pseudo_actions", s.unique_pseudo_actions),
                ("charts/shut_down_share", s.shut_down_share),
                ("critic/q_rmse_returns", diagnostics.q_rmse_returns),
                ("critic/q_bias_returns", diagnostics.q_bias_returns),
                ("critic/target_gap", diagnostics.target_gap),
            ]);
        }
        self.scalars.add(&values);
        self.entropy_coef *= self.config.entropy_decay;
        Ok(UpdateReport {
            extra_env_steps: 0,
            policy_gradient: gradient,
            entropy: old.mean_entropy(n),
        })
    }
}

/// The surrogate L(θ) whose gradient at θ_old the step follows.
enum Surrogate {
    /// mean_t π_θ(a_t|s_t)/π_old(a_t|s_t)·Â_t + λ·mean_t Σ_k H_tk.
    A2c {
        old_log_likelihoods: Vec<f64>,
        advantages: Vec<f64>,
    },
    /// (1/TKC) Σ g_tkc φ_tkc(θ) + λ/(TK) Σ H_tk (CARSM's loss, negated).
    Carsm {
        g: Vec<f64>,
        dims: usize,
        categories: usize,
    },
}

impl Surrogate {
    fn value(&self, out: &Outputs, actions: &Actions, lambda: f64, n: usize) -> f64 {
        match self {
            Self::A2c {
                old_log_likelihoods,
                advantages,
            } => {
                let ll = out.log_likelihoods(actions, n);
                let gain: f64 = ll
                    .iter()
                    .zip(old_log_likelihoods)
                    .zip(advantages)
                    .map(|((l, o), a)| (l - o).exp() * a)
                    .sum();
                gain / n as f64 + lambda * out.mean_entropy(n)
            }
            Self::Carsm {
                g,
                dims,
                categories,
            } => {
                let Outputs::Categorical { log_probs } = out else {
                    unreachable!("a categorical policy")
                };
                let linear: f64 = g.iter().zip(log_probs).map(|(g, l)| g * l).sum();
                linear / (n * dims * categories) as f64
                    + lambda * out.mean_entropy(n) / *dims as f64
            }
        }
    }
}

/// ∂L/∂(outputs) and ∂L/∂(log σ) of A2C's surrogate at θ_old (ratio 1).
fn a2c_gradient(
    old: &Outputs,
    actions: &Actions,
    advantages: &[f64],
    lambda: f64,
    n: usize,
) -> (Vec<f32>, Vec<f32>) {
    let inv_n = 1.0 / n as f64;
    match (old, actions) {
        (Outputs::Categorical { log_probs }, Actions::Bins { bins, categories }) => {
            let c = *categories;
            let dims = bins.len() / n;
            let mut d = vec![0.0f64; log_probs.len()];
            let probs: Vec<f64> = log_probs.iter().map(|l| l.exp()).collect();
            for t in 0..n {
                for k in 0..dims {
                    let r = (t * dims + k) * c;
                    let (p, lp) = (&probs[r..r + c], &log_probs[r..r + c]);
                    let row = &mut d[r..r + c];
                    // ∂ log π(a)/∂φ_c = 1[c = a] − p_c.
                    let a = bins[t * dims + k];
                    for (i, (g, &pc)) in row.iter_mut().zip(p).enumerate() {
                        *g += inv_n * advantages[t] * (f64::from(u8::from(i == a)) - pc);
                    }
                    entropy_and_gradient(p, lp, lambda * inv_n, row);
                }
            }
            (d.iter().map(|&v| v as f32).collect(), Vec::new())
        }
        (Outputs::Gaussian { means, log_std }, Actions::Values(values)) => {
            let dims = log_std.len();
            let mut d_means = vec![0.0f32; means.len()];
            // ∂H/∂log σ_k = 1.
            let mut d_log_std = vec![lambda; dims];
            for t in 0..n {
                for k in 0..dims {
                    let sigma = log_std[k].exp();
                    let u = (values[t * dims + k] - means[t * dims + k]) / sigma;
                    d_means[t * dims + k] = (inv_n * advantages[t] * u / sigma) as f32;
                    d_log_std[k] += inv_n * advantages[t] * (u * u - 1.0);
                }
            }
            (d_means, d_log_std.iter().map(|&v| v as f32).collect())
        }
        _ => unreachable!("actions follow the policy family"),
    }
}

impl Trainable for Trpo {
    fn scalar_names(&self) -> &'static [&'static str] {
        self.scalars.names()
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for Trpo {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        let mut theta = self.policy.params();
        s.tensor_exact("policy.theta", &mut theta)?;
        if s.is_loading() {
            self.policy.set_params(&theta);
        }
        s.part("value", &mut self.value)?;
        s.part("", &mut self.carsm)?;
        s.f64("trpo.entropy_coef", &mut self.entropy_coef)?;
        s.part("trpo.scalars", &mut self.scalars)
    }
}
