//! IDAC — implicit distributional actor-critic (Ch. 4, Algorithms 1 and 7): twin deep
//! generator critics G_ω(s, a, ε) trained by the quantile-regression Huber loss, a
//! semi-implicit actor, and a learned temperature. Per gradient step, on a minibatch
//! (s, a, r, s′, d) of M transitions:
//!
//! 1. a′ ~ π(·|s′, ξ′) with ξ′ ~ N(0, I) (Alg. 7);
//! 2. targets y_{z,k} = r + γ(1 − d)·G_{ω̃_z}(s′, a′, ε′_{z,k}), k = 1…K, for each delayed
//!    generator z, sorted and combined by the element-wise minimum (eq. 4.10);
//! 3. generators: J(ω_z) = mean_i L_QR(G_{ω_z}(s_i, a_i, ε_{z,i,1:K}), ỹ_i) (eqs. 4.5,
//!    4.6, 4.9, 4.10; τ_k = (k − 0.5)/K on the sorted samples, κ = 1);
//! 4. actor: J actions per state a_ij = tanh(μ + σ⊙e) from the actor's output at
//!    (s_i, ξ_ij), each with its own critic noise ε_ij, and the entropy bound of Lemma 6
//!    with L further ξ per state (eq. 4.12):
//!    J(θ) = mean_ij[−½Σ_z G_{ω_z}(s_i, a_ij, ε_ij) + α·log((1/(L+1)) Σ_ℓ π(a_ij|s_i, ξ^(ℓ)))],
//!    its gradient through a_ij only — the stop-gradient on (μ, σ) of the mixture's
//!    components (eq. 4.16);
//! 5. temperature: J(η) = mean_ij[η(−log π̂(a_ij|s_i) − H̄)], α = e^η, H̄ = −dim(A) (eq. 4.17);
//! 6. ω̃_z ← (1 − τ)ω̃_z + τω_z.
//!
//! Actions are tanh-squashed as in SAC (both of the authors' codebases squash), so
//! every density is the Gaussian's divided by Π(1 − a²). The ablations of Table 4.2 are
//! [`Variant`]s of this one update. Every derivative is written out here and tested
//! against finite differences.

use probrl_estimators::Rng;
use probrl_nn::{Net, NetBackend, NetCache};
use probrl_run::Checkpoint;

use crate::algo_config;
use crate::checkpoint::{Checkpointable, State};
use crate::distributional::{quantile_huber_loss, sorted_twin_min};
use crate::distributions::{
    HALF_LN_2PI, LOG_STD_MAX, LOG_STD_MIN, SquashedGaussian, log_one_minus_tanh2, standard_normals,
};
use crate::episode::{Stream, rng_for};
use crate::error::TrainError;
use crate::metrics::Scalars;
use crate::networks::{Learner, NetSpec, Temperature, polyak_update, scratch_outputs};
use crate::offpolicy::{OffPolicyAgent, load_request, run_request};
use crate::replay::Minibatch;
use crate::run_types::{Acting, AlgorithmEntry, RunRequest, Summary};
use crate::step_run::Trainable;

/// Which ablation of Table 4.2 the update runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// Semi-implicit actor, twin generator critics: IDAC itself.
    Idac,
    /// A diagonal (squashed) Gaussian actor with the twin generator critics.
    IdacGaussian,
    /// The semi-implicit actor with one generator critic (no twin minimum).
    IdacSingle,
    /// SAC with J actions per state in its policy loss: Gaussian actor, twin scalar Q
    /// critics (MSE, clipped double Q, soft targets).
    SacJ,
    /// A deterministic actor a = tanh(μ(s)) (Gaussian exploration noise) with one
    /// generator critic: SDPG (Singh et al. 2020) in this framework.
    Sdpg,
    /// SDPG with twin generator critics.
    SdpgTwin,
    /// An implicit actor a = tanh(T(s, ξ)): stochastic, but without a density, so
    /// without an entropy term.
    IdacImplicit,
}

/// The policy family of a [`Variant`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Policy {
    SemiImplicit,
    Gaussian,
    Deterministic,
    Implicit,
}

impl Policy {
    /// The actor outputs (μ, log σ) of a Gaussian (else one value per action).
    fn gaussian(self) -> bool {
        matches!(self, Self::SemiImplicit | Self::Gaussian)
    }

    /// The actor takes ξ beside s.
    fn takes_xi(self) -> bool {
        matches!(self, Self::SemiImplicit | Self::Implicit)
    }
}

impl Variant {
    fn policy(self) -> Policy {
        match self {
            Self::Idac | Self::IdacSingle => Policy::SemiImplicit,
            Self::IdacGaussian | Self::SacJ => Policy::Gaussian,
            Self::Sdpg | Self::SdpgTwin => Policy::Deterministic,
            Self::IdacImplicit => Policy::Implicit,
        }
    }

    /// The actor takes ξ beside s (semi-implicit or implicit).
    fn semi_implicit(self) -> bool {
        self.policy().takes_xi()
    }

    /// The critics are generators G(s, a, ε) (else scalar Q(s, a)).
    fn generator(self) -> bool {
        !matches!(self, Self::SacJ)
    }

    /// Two critics.
    fn twin(self) -> bool {
        !matches!(self, Self::IdacSingle | Self::Sdpg)
    }
}

crate::offpolicy_config! {
    /// IDAC's hyperparameters. Defaults: Table C.1 and §4.3 of the dissertation \[D\];
    /// where the authors' TensorFlow code (zhougroup/IDAC) differs, its value is said
    /// as \[C\].
    pub struct IdacConfig {
        /// Which update (Table 4.2): "idac", "idac-gaussian", "idac-single", "idac-implicit", "sac-j", "sdpg" or "sdpg-twin". \[D\] idac
        pub variant: Variant = Variant::Idac,
        /// Discount factor γ. \[D\] Table C.1
        pub gamma: f64 = 0.99,
        /// Soft target update rate τ. \[D\] Table C.1
        pub tau: f64 = 0.005,
        /// Adam learning rate of the actor, the critics and η. \[D\] Table C.1
        pub learning_rate: f64 = 3e-4,
        /// Hidden layer widths (ReLU) of the actor and of each critic. \[D\] 2×256
        pub hidden: Vec<usize> = vec![256, 256],
        /// Dimension of the actor's ξ and of the critics' ε, both N(0, I). \[D\] 5
        pub noise_dim: usize = 5,
        /// K: generator samples per (s, a), the quantiles of the loss. \[D\] 51; \[C\] 1 (the runner never passes noise_num)
        pub critic_samples: usize = 51,
        /// J: actions per state in the policy loss. \[D\] 51
        pub policy_actions: usize = 51,
        /// L: extra ξ per state in the entropy bound of Lemma 6. \[D\] 21
        pub entropy_samples: usize = 21,
        /// Huber threshold κ of the quantile loss. \[D\] 1
        pub kappa: f64 = 1.0,
        /// Standard deviation of the Gaussian exploration noise of the deterministic actor (sdpg variants). [P: TD3] 0.1
        pub exploration_noise: f64 = 0.1,
        /// Initial temperature α = e^η. \[P\] 1 as SAC
        pub alpha: f64 = 1.0,
        /// Learn η by eq. 4.17 (else keep α fixed). \[D\]
        pub learn_alpha: bool = true,
        /// Target entropy H̄ = −scale·dim(A). \[D\] scale 1
        pub target_entropy_scale: f64 = 1.0,
    }

    modes {
        exploration_noise: variant in ["sdpg", "sdpg-twin"],
        target_entropy_scale: learn_alpha in ["true"],
    }

    loop(
        learning_starts: 10_000 => "Uniformly random actions and no training for this many steps. \\[P\\] 10,000 as SAC",
        eval_every: 2_000 => "Evaluate every this many environment steps. \\[D\\] §4.3.1: 2,000",
        eval_episodes: 5 => "Episodes per evaluation, action tanh(μ(s, ξ)) with a fresh ξ. \\[D\\] 5; \\[C\\] 6",
    )

    check(self) {
        algo_config::in_unit_interval("gamma", self.gamma)?;
        algo_config::in_unit_interval("tau", self.tau)?;
        algo_config::positive("learning_rate", self.learning_rate)?;
        algo_config::positive("alpha", self.alpha)?;
        algo_config::positive("kappa", self.kappa)?;
        algo_config::non_negative("exploration_noise", self.exploration_noise)?;
        if !self.target_entropy_scale.is_finite() {
            return Err(TrainError::Config("target_entropy_scale must be finite".into()));
        }
        algo_config::hidden_widths(&self.hidden)?;
        algo_config::at_least_one(&[
            ("critic_samples", self.critic_samples as u64),
            ("policy_actions", self.policy_actions as u64),
        ])?;
        if self.variant.semi_implicit() && self.noise_dim == 0 {
            return Err(TrainError::Config(format!(
                "variant {:?} needs noise_dim ≥ 1 (the actor's ξ)",
                self.variant
            )));
        }
        Ok::<(), TrainError>(())
    }
}

/// Per-environment config files, `configs/idac/<env>.toml`, read by IDAC and SDPG alike
/// (Table C.1 holds for the MuJoCo tasks, so only Pendulum-v1 has one).
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("idac": continuous_control);

/// The registry's entry for `probrl train idac`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "idac",
    about: "implicit distributional actor-critic: twin generator critics, semi-implicit actor (Box actions)",
    describe: algo_config::describe::<IdacConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<IdacConfig>,
    run,
    load,
};

/// The registry's entry for `probrl train sdpg`: IDAC's update with `variant = "sdpg"`
/// (a later `--set variant=sdpg-twin` wins).
pub const ENTRY_SDPG: AlgorithmEntry = AlgorithmEntry {
    name: "sdpg",
    about: "sample-based distributional policy gradient: deterministic actor, generator critic (IDAC's sdpg variant)",
    describe: algo_config::describe::<IdacConfig>,
    preset: &["variant=sdpg"],
    built_in: BUILT_IN,
    validate: algo_config::validate::<IdacConfig>,
    run,
    load,
};

fn run(request: &RunRequest) -> Result<Summary, TrainError> {
    run_request(request, IdacConfig::loop_settings, make)
}

fn load(request: &RunRequest) -> Result<Box<dyn Acting>, TrainError> {
    load_request(request, make)
}

/// The agent of a run, for training and for loading alike.
fn make(
    config: &IdacConfig,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
    backend: &NetBackend,
) -> Box<dyn OffPolicyAgent> {
    Box::new(Idac::new(config, obs_dim, act_dim, seed, backend))
}

const SCALARS: &[&str] = &[
    "losses/critic1_loss",
    "losses/critic2_loss",
    "losses/actor_loss",
    "losses/alpha",
    "losses/alpha_loss",
    "losses/critic1_values",
    "charts/entropy",
];

/// Every random number one gradient step uses, drawn in this order (so a step is a
/// function of its minibatch and these).
#[derive(Clone, Debug, Default)]
pub struct StepNoise {
    /// ξ′ for a′ (M × noise_dim; empty without ξ).
    pub xi_next: Vec<f32>,
    /// e′ for a′ (M × A).
    pub e_next: Vec<f32>,
    /// ε′ of each delayed critic (M·K × noise_dim each).
    pub eps_next: [Vec<f32>; 2],
    /// ε of each online critic (M·K × noise_dim each).
    pub eps: [Vec<f32>; 2],
    /// ξ of each of the J actions (M·J × noise_dim).
    pub xi_actions: Vec<f32>,
    /// The L further ξ per state of the entropy bound (M·L × noise_dim).
    pub xi_entropy: Vec<f32>,
    /// e of each of the J actions (M·J × A).
    pub e_actions: Vec<f32>,
    /// The critic noise paired with each of the J actions (M·J × noise_dim).
    pub eps_actions: Vec<f32>,
}

/// The IDAC agent (any [`Variant`]).
pub struct Idac {
    config: IdacConfig,
    obs_dim: usize,
    act_dim: usize,
    /// Actor input noise width (0 for a Gaussian actor).
    xi_dim: usize,
    /// Critic input noise width (0 for scalar critics).
    eps_dim: usize,
    /// K (1 for scalar critics).
    samples: usize,
    /// L (0 for a Gaussian actor).
    entropy_samples: usize,
    actor: Learner,
    critics: Vec<Learner>,
    targets: Vec<Net>,
    temperature: Temperature,
    scalars: Scalars,
    scratch: [Vec<f32>; 2],
    obs32: Vec<f32>,
    actor_out: Vec<f32>,
}

/// What one step's losses were (for logging and the finite-difference tests).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepLosses {
    /// Each critic's loss (quantile Huber, or ½·MSE for scalar critics).
    pub critics: Vec<f64>,
    /// The actor's loss.
    pub actor: f64,
    /// η's loss.
    pub alpha: f64,
    /// −mean log π̂ (the entropy estimate).
    pub entropy: f64,
    /// Mean of critic 1's samples at (s, a).
    pub critic1_mean: f64,
}

/// The gradients of one step ([`Idac::gradients`]).
#[derive(Clone, Debug)]
pub struct StepGradients {
    /// ∂J(ω_z)/∂ω_z of each critic.
    pub critics: Vec<Vec<f32>>,
    /// ∂J(θ)/∂θ (eq. 4.16).
    pub actor: Vec<f32>,
    /// ∂J(η)/∂η.
    pub log_alpha: f32,
}

/// The parameter vectors of an [`Idac`] agent, for tests and inspection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IdacParams {
    /// The actor.
    Actor,
    /// Critic `z`.
    Critic(usize),
    /// η = log α.
    LogAlpha,
}

/// `rows × (da + db + dc)` rows [a_r | b_r | c_r] where row r takes a's row r / ra, b's
/// row r / rb and c's row r (the repeat factors broadcast states and actions over
/// their samples).
fn rows3(
    a: (&[f32], usize, usize),
    b: (&[f32], usize, usize),
    c: (&[f32], usize),
    n: usize,
) -> Vec<f32> {
    let ((a, da, ra), (b, db, rb), (c, dc)) = (a, b, c);
    let mut out = Vec::with_capacity(n * (da + db + dc));
    for r in 0..n {
        out.extend_from_slice(&a[(r / ra) * da..(r / ra + 1) * da]);
        out.extend_from_slice(&b[(r / rb) * db..(r / rb + 1) * db]);
        out.extend_from_slice(&c[r * dc..(r + 1) * dc]);
    }
    out
}

/// The semi-implicit log-density estimate of Lemma 6 for one action u (pre-tanh, a =
/// tanh u) against the mixture components (μ_c, log σ_c), c = 0…L (rows of `params`,
/// each μ then raw log σ): log((1/(L+1)) Σ_c N(u; μ_c, σ_c)) − Σ log(1 − a²). Returns it
/// and ∂/∂u with the components held fixed (eq. 4.16's stop-gradient).
pub fn mixture_log_density(u: &[f64], params: &[&[f32]]) -> (f64, Vec<f64>) {
    let dims = u.len();
    let logs: Vec<f64> = params
        .iter()
        .map(|p| {
            (0..dims)
                .map(|k| {
                    let log_std = f64::from(p[dims + k].clamp(LOG_STD_MIN, LOG_STD_MAX));
                    let z = (u[k] - f64::from(p[k])) / log_std.exp();
                    -0.5 * z * z - log_std - HALF_LN_2PI
                })
                .sum()
        })
        .collect();
    let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let weights: Vec<f64> = logs.iter().map(|l| (l - max).exp()).collect();
    let total: f64 = weights.iter().sum();
    let mut value = max + (total / params.len() as f64).ln();
    let mut grad = vec![0.0; dims];
    for (p, w) in params.iter().zip(&weights) {
        for k in 0..dims {
            let log_std = f64::from(p[dims + k].clamp(LOG_STD_MIN, LOG_STD_MAX));
            let var = (2.0 * log_std).exp();
            grad[k] -= w / total * (u[k] - f64::from(p[k])) / var;
        }
    }
    for k in 0..dims {
        value -= log_one_minus_tanh2(u[k]);
        grad[k] += 2.0 * u[k].tanh();
    }
    (value, grad)
}

impl Idac {
    /// An agent for `obs_dim`-dimensional observations and `act_dim` actions, networks
    /// initialised from the run seed (actor, then each critic; the delayed critics start
    /// as copies), on `backend`.
    pub fn new(
        config: &IdacConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        backend: &NetBackend,
    ) -> Self {
        let v = config.variant;
        let xi_dim = if v.semi_implicit() {
            config.noise_dim
        } else {
            0
        };
        let eps_dim = if v.generator() { config.noise_dim } else { 0 };
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = NetSpec::relu_adam(&config.hidden, backend);
        let lr = config.learning_rate;
        let outputs = if v.policy().gaussian() {
            2 * act_dim
        } else {
            act_dim
        };
        let actor = Learner::build(obs_dim + xi_dim, outputs, lr, &spec, &mut rng);
        let twins = if v.twin() { 2 } else { 1 };
        let critics: Vec<Learner> = (0..twins)
            .map(|_| Learner::build(obs_dim + act_dim + eps_dim, 1, lr, &spec, &mut rng))
            .collect();
        let targets = critics.iter().map(|c| c.net.clone()).collect();
        Self {
            config: config.clone(),
            obs_dim,
            act_dim,
            xi_dim,
            eps_dim,
            samples: if v.generator() {
                config.critic_samples
            } else {
                1
            },
            entropy_samples: if v.policy() == Policy::SemiImplicit {
                config.entropy_samples
            } else {
                0
            },
            actor,
            critics,
            targets,
            temperature: Temperature::new(
                config.alpha,
                lr,
                config.target_entropy_scale,
                act_dim,
                config.learn_alpha,
            ),
            scalars: Scalars::new(SCALARS),
            scratch: [Vec::new(), Vec::new()],
            obs32: Vec::new(),
            actor_out: Vec::new(),
        }
    }

    /// The parameters `which`, mutable.
    pub fn params_mut(&mut self, which: IdacParams) -> &mut [f32] {
        match which {
            IdacParams::Actor => self.actor.net.params_mut(),
            IdacParams::Critic(z) => self.critics[z].net.params_mut(),
            IdacParams::LogAlpha => self.temperature.log_alpha_mut(),
        }
    }

    /// Actions from actor outputs: squashed-Gaussian samples with noise `e` (and their
    /// log-densities), or a = tanh(output) for the deterministic and implicit actors
    /// (log-densities empty).
    fn squash(&self, out: &[f32], e: &[f32]) -> SquashedGaussian {
        if self.config.variant.policy().gaussian() {
            SquashedGaussian::sample(out, e, self.act_dim)
        } else {
            SquashedGaussian::tanh_of(out)
        }
    }

    /// Draws a step's noise for a minibatch of `m` rows.
    pub fn draw_noise(&self, m: usize, rng: &mut Rng) -> StepNoise {
        let (k, j, l, a) = (
            self.samples,
            self.config.policy_actions,
            self.entropy_samples,
            self.act_dim,
        );
        let mut draw = |n: usize| {
            let mut v = Vec::new();
            standard_normals(rng, n, &mut v);
            v
        };
        let xi_next = draw(m * self.xi_dim);
        let e_next = draw(m * a);
        let eps_next = [draw(m * k * self.eps_dim), draw(m * k * self.eps_dim)];
        let eps = [draw(m * k * self.eps_dim), draw(m * k * self.eps_dim)];
        StepNoise {
            xi_next,
            e_next,
            eps_next,
            eps,
            xi_actions: draw(m * j * self.xi_dim),
            xi_entropy: draw(m * l * self.xi_dim),
            e_actions: draw(m * j * a),
            eps_actions: draw(m * j * self.eps_dim),
        }
    }

    /// Steps 1–2: the (sorted, twin-minimum) targets ỹ_i, `M × K`.
    pub fn targets(&self, batch: &Minibatch, noise: &StepNoise) -> Vec<f32> {
        let (m, d, a, k) = (batch.len, self.obs_dim, self.act_dim, self.samples);
        let x = rows3(
            (&batch.next_obs, d, 1),
            (&[], 0, 1),
            (&noise.xi_next, self.xi_dim),
            m,
        );
        let next = self.squash(&scratch_outputs(&self.actor.net, &x, m), &noise.e_next);
        let alpha = self.temperature.alpha();
        let gamma = self.config.gamma as f32;
        let soft = !self.config.variant.generator();
        let eval = |z: usize| {
            let x = rows3(
                (&batch.next_obs, d, k),
                (&next.actions, a, k),
                (&noise.eps_next[z], self.eps_dim),
                m * k,
            );
            scratch_outputs(&self.targets[z], &x, m * k)
        };
        // The two delayed generators side by side.
        let values: Vec<Vec<f32>> = if self.targets.len() == 2 {
            let (first, second) = rayon::join(|| eval(0), || eval(1));
            vec![first, second]
        } else {
            vec![eval(0)]
        };
        let mut out = Vec::with_capacity(m * k);
        for i in 0..m {
            let live = gamma * (1.0 - batch.terminated[i]);
            let entropy = if soft { alpha * next.log_probs[i] } else { 0.0 };
            let set = |z: usize| -> Vec<f32> {
                values[z][i * k..(i + 1) * k]
                    .iter()
                    .map(|&g| batch.rewards[i] + live * (g - entropy))
                    .collect()
            };
            let y = if values.len() == 2 {
                sorted_twin_min(&set(0), &set(1))
            } else {
                let mut y = set(0);
                y.sort_by(f32::total_cmp);
                y
            };
            out.extend(y);
        }
        out
    }

    /// Step 3 for critic `z`: its loss and gradient against the targets `y` (`M × K`).
    fn critic_gradient(
        critic: &mut Learner,
        x: &[f32],
        y: &[f32],
        (m, k, kappa, generator): (usize, usize, f32, bool),
    ) -> Result<(f64, f64, Vec<f32>), TrainError> {
        let out = critic.forward_f32(x, m * k).to_vec();
        let mean = out.iter().map(|&v| f64::from(v)).sum::<f64>() / (m * k) as f64;
        let mut d = vec![0.0f32; m * k];
        let mut loss = 0.0;
        for i in 0..m {
            let rows = i * k..(i + 1) * k;
            if generator {
                loss +=
                    quantile_huber_loss(&out[rows.clone()], &y[rows.clone()], kappa, &mut d[rows]);
            } else {
                let u = out[i] - y[i];
                loss += 0.5 * f64::from(u * u);
                d[i] = u;
            }
        }
        let inv_m = 1.0 / m as f32;
        d.iter_mut().for_each(|g| *g *= inv_m);
        Ok((loss / m as f64, mean, critic.gradient(&d)?))
    }

    /// The critics' losses, means and gradients at the current parameters.
    fn critic_gradients(
        &mut self,
        batch: &Minibatch,
        noise: &StepNoise,
        y: &[f32],
    ) -> Result<Vec<(f64, f64, Vec<f32>)>, TrainError> {
        let (m, d, a, k) = (batch.len, self.obs_dim, self.act_dim, self.samples);
        let shape = (
            m,
            k,
            self.config.kappa as f32,
            self.config.variant.generator(),
        );
        let inputs: Vec<Vec<f32>> = (0..self.critics.len())
            .map(|z| {
                rows3(
                    (&batch.obs, d, k),
                    (&batch.actions, a, k),
                    (&noise.eps[z], self.eps_dim),
                    m * k,
                )
            })
            .collect();
        match self.critics.as_mut_slice() {
            [c1, c2] => {
                let (r1, r2) = rayon::join(
                    || Self::critic_gradient(c1, &inputs[0], y, shape),
                    || Self::critic_gradient(c2, &inputs[1], y, shape),
                );
                Ok(vec![r1?, r2?])
            }
            [c1] => Ok(vec![Self::critic_gradient(c1, &inputs[0], y, shape)?]),
            _ => unreachable!("one or two critics"),
        }
    }

    /// Step 4: the actor's loss, its gradient (through the actions only for the
    /// semi-implicit actor), and each action's log π̂ — at the current critics. With
    /// `components`, the mixture's (μ, σ) come from those actor parameters instead (the
    /// finite-difference test holds them fixed that way).
    pub fn actor_loss_and_gradient(
        &mut self,
        batch: &Minibatch,
        noise: &StepNoise,
        components: Option<&[f32]>,
    ) -> Result<(f64, Vec<f32>, Vec<f64>), TrainError> {
        let (m, d, a) = (batch.len, self.obs_dim, self.act_dim);
        let (j, l) = (self.config.policy_actions, self.entropy_samples);
        let (n, alpha) = (m * j, f64::from(self.temperature.alpha()));
        // The actor at (s_i, ξ_ij) for the J actions (kept for the backward pass).
        let x = rows3(
            (&batch.obs, d, j),
            (&[], 0, 1),
            (&noise.xi_actions, self.xi_dim),
            n,
        );
        let own = self.actor.forward_f32(&x, n).to_vec();
        let semi = self.config.variant.policy() == Policy::SemiImplicit;
        // The mixture components: the J own ones and the L shared ones per state, from
        // the held parameters when given.
        let held = components.map(|p| {
            let mut net = self.actor.net.clone();
            net.params_mut().copy_from_slice(p);
            net
        });
        let component_net = held.as_ref().unwrap_or(&self.actor.net);
        let forward = |x: &[f32], rows: usize| scratch_outputs(component_net, x, rows);
        let (held_own, shared) = if semi {
            let xs = rows3(
                (&batch.obs, d, l.max(1)),
                (&[], 0, 1),
                (&noise.xi_entropy, self.xi_dim),
                m * l,
            );
            (held.is_some().then(|| forward(&x, n)), forward(&xs, m * l))
        } else {
            (None, Vec::new())
        };
        let own_components: &[f32] = held_own.as_deref().unwrap_or(&own);
        let pi = self.squash(&own, &noise.e_actions);
        // Q term: mean over the twins (generators) or their minimum (scalar critics).
        let xc = rows3(
            (&batch.obs, d, j),
            (&pi.actions, a, 1),
            (&noise.eps_actions, self.eps_dim),
            n,
        );
        let values: Vec<Vec<f32>> = match self.critics.as_mut_slice() {
            [c1, c2] => {
                let (v1, v2) = rayon::join(
                    || c1.forward_f32(&xc, n).to_vec(),
                    || c2.forward_f32(&xc, n).to_vec(),
                );
                vec![v1, v2]
            }
            critics => critics
                .iter_mut()
                .map(|c| c.forward_f32(&xc, n).to_vec())
                .collect(),
        };
        let twins = values.len();
        let inv_n = 1.0 / n as f64;
        let mut d_values: Vec<Vec<f32>> = vec![vec![0.0; n]; twins];
        let mut q_term = vec![0.0f64; n];
        for r in 0..n {
            if self.config.variant.generator() {
                for z in 0..twins {
                    q_term[r] += f64::from(values[z][r]) / twins as f64;
                    d_values[z][r] = (-inv_n / twins as f64) as f32;
                }
            } else {
                let z = usize::from(twins == 2 && values[1][r] < values[0][r]);
                q_term[r] = f64::from(values[z][r]);
                d_values[z][r] = -inv_n as f32;
            }
        }
        let width = d + a + self.eps_dim;
        // Each critic's cache still holds its pass at xc; both backward side by side.
        let grads: Vec<Vec<f32>> = match self.critics.as_mut_slice() {
            [c1, c2] => {
                let (g1, g2) = rayon::join(
                    || c1.input_gradient(&d_values[0]),
                    || c2.input_gradient(&d_values[1]),
                );
                vec![g1, g2]
            }
            critics => vec![critics[0].input_gradient(&d_values[0])],
        };
        let mut d_actions = vec![0.0f32; n * a];
        for g in &grads {
            for r in 0..n {
                for i in 0..a {
                    d_actions[r * a + i] += g[r * width + d + i];
                }
            }
        }
        // Entropy term and the gradient into the actor's outputs.
        let policy = self.config.variant.policy();
        let mut log_pi = vec![0.0f64; if policy.gaussian() { n } else { 0 }];
        let d_out = if !policy.gaussian() {
            // a = tanh(output): no density, no entropy term.
            (0..n * a)
                .map(|k| d_actions[k] * (1.0 - pi.actions[k] * pi.actions[k]))
                .collect()
        } else if policy == Policy::SemiImplicit {
            use rayon::prelude::*;
            // Row by row (independent, so the thread count changes nothing).
            let mut d_out = vec![0.0f32; n * 2 * a];
            d_out
                .par_chunks_mut(2 * a)
                .zip(log_pi.par_iter_mut())
                .enumerate()
                .for_each(|(r, (d_row, log_pi_r))| {
                    let i = r / j;
                    let row = &own[r * 2 * a..(r + 1) * 2 * a];
                    let mut u = vec![0.0f64; a];
                    let mut sigma_e = vec![0.0f64; a];
                    for k in 0..a {
                        let log_std = f64::from(row[a + k].clamp(LOG_STD_MIN, LOG_STD_MAX));
                        sigma_e[k] = log_std.exp() * f64::from(noise.e_actions[r * a + k]);
                        u[k] = f64::from(row[k]) + sigma_e[k];
                    }
                    let mut parts: Vec<&[f32]> = vec![&own_components[r * 2 * a..(r + 1) * 2 * a]];
                    parts.extend(
                        (0..l).map(|c| &shared[(i * l + c) * 2 * a..(i * l + c + 1) * 2 * a]),
                    );
                    let (lp, grad_u) = mixture_log_density(&u, &parts);
                    *log_pi_r = lp;
                    for k in 0..a {
                        let t = u[k].tanh();
                        // ∂L/∂u = ∂L/∂a·(1 − a²) + α/n · ∂ log π̂/∂u.
                        let g = f64::from(d_actions[r * a + k]) * (1.0 - t * t)
                            + alpha * inv_n * grad_u[k];
                        d_row[k] = g as f32;
                        let inside = (LOG_STD_MIN..=LOG_STD_MAX).contains(&row[a + k]);
                        d_row[a + k] = if inside { (g * sigma_e[k]) as f32 } else { 0.0 };
                    }
                });
            d_out
        } else {
            log_pi
                .iter_mut()
                .zip(&pi.log_probs)
                .for_each(|(l, &p)| *l = f64::from(p));
            let d_log = vec![(alpha * inv_n) as f32; n];
            pi.backward(&d_actions, &d_log)
        };
        let entropy_term = |r: usize| log_pi.get(r).map_or(0.0, |l| alpha * l);
        let loss = (0..n).map(|r| -q_term[r] + entropy_term(r)).sum::<f64>() * inv_n;
        Ok((loss, self.actor.gradient(&d_out)?, log_pi))
    }

    /// The gradients one step would apply at the current parameters, without applying
    /// them — for the
    /// finite-difference tests. [`OffPolicyAgent::train_step`] applies them in Alg. 7's
    /// order: critics, then the actor against the updated critics, then η.
    pub fn gradients(
        &mut self,
        batch: &Minibatch,
        noise: &StepNoise,
    ) -> Result<StepGradients, TrainError> {
        let y = self.targets(batch, noise);
        let critics = self.critic_gradients(batch, noise, &y)?;
        let (_, actor, log_pi) = self.actor_loss_and_gradient(batch, noise, None)?;
        Ok(StepGradients {
            critics: critics.into_iter().map(|c| c.2).collect(),
            actor,
            log_alpha: self.alpha_gradient(&log_pi),
        })
    }

    /// The critics' losses at the current parameters against fixed targets `y`.
    pub fn critic_losses(
        &mut self,
        batch: &Minibatch,
        noise: &StepNoise,
        y: &[f32],
    ) -> Result<Vec<f64>, TrainError> {
        let critics = self.critic_gradients(batch, noise, y)?;
        Ok(critics.into_iter().map(|c| c.0).collect())
    }

    /// ∂J(η)/∂η = mean(−log π̂ − H̄) (0 for an actor without a density).
    fn alpha_gradient(&self, log_pi: &[f64]) -> f32 {
        if log_pi.is_empty() {
            return 0.0;
        }
        let h = f64::from(self.temperature.target_entropy());
        (log_pi.iter().map(|l| -l - h).sum::<f64>() / log_pi.len() as f64) as f32
    }

    /// One step on fixed noise (what [`OffPolicyAgent::train_step`] runs).
    pub fn step(&mut self, batch: &Minibatch, noise: &StepNoise) -> Result<StepLosses, TrainError> {
        let y = self.targets(batch, noise);
        let critics = self.critic_gradients(batch, noise, &y)?;
        let mut losses = StepLosses {
            critic1_mean: critics[0].1,
            ..StepLosses::default()
        };
        for (critic, (loss, _, g)) in self.critics.iter_mut().zip(critics) {
            losses.critics.push(loss);
            critic.apply(g);
        }
        let (actor_loss, g, log_pi) = self.actor_loss_and_gradient(batch, noise, None)?;
        self.actor.apply(g);
        let alpha_grad = self.alpha_gradient(&log_pi);
        losses.actor = actor_loss;
        losses.alpha = f64::from(self.temperature.log_alpha()) * f64::from(alpha_grad);
        losses.entropy = -log_pi.iter().sum::<f64>() / log_pi.len() as f64;
        // An actor without a density has no entropy term: η stays.
        if !log_pi.is_empty() {
            self.temperature.step(alpha_grad);
        }
        let tau = self.config.tau as f32;
        for (target, critic) in self.targets.iter_mut().zip(&self.critics) {
            polyak_update(target.params_mut(), critic.net.params(), tau);
        }
        Ok(losses)
    }
}

impl Idac {
    /// `n` actions of the policy at `obs` (`n × A`, in [−1, 1]), each with its own ξ
    /// and Gaussian noise (the deterministic actor's n copies of tanh μ(s)) — the
    /// samples of Fig 4.2's density plots.
    pub fn sample_actions(&self, obs: &[f64], n: usize, rng: &mut Rng) -> Vec<f32> {
        let obs32: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        let mut xi = Vec::new();
        standard_normals(rng, n * self.xi_dim, &mut xi);
        let mut e = Vec::new();
        standard_normals(rng, n * self.act_dim, &mut e);
        let x = rows3((&obs32, obs32.len(), n), (&[], 0, 1), (&xi, self.xi_dim), n);
        let mut cache = NetCache::default();
        self.actor.net.forward(&x, n, &mut cache);
        self.squash(cache.output(), &e).actions
    }

    /// `n` samples G(s, a, ε) of critic `z` — of its delayed copy when `delayed` — at
    /// one (s, a), ε ~ N(0, I) (Fig 4.2c).
    pub fn generator_samples(
        &self,
        obs: &[f64],
        action: &[f32],
        n: usize,
        (z, delayed): (usize, bool),
        rng: &mut Rng,
    ) -> Vec<f32> {
        let obs32: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        let mut eps = Vec::new();
        standard_normals(rng, n * self.eps_dim, &mut eps);
        let x = rows3(
            (&obs32, obs32.len(), n),
            (action, action.len(), n),
            (&eps, self.eps_dim),
            n,
        );
        let net = if delayed {
            &self.targets[z]
        } else {
            &self.critics[z].net
        };
        let mut cache = NetCache::default();
        net.forward(&x, n, &mut cache);
        cache.output().to_vec()
    }

    /// (observation, action) dimensions.
    pub fn dims(&self) -> (usize, usize) {
        (self.obs_dim, self.act_dim)
    }

    /// The agent saved in the run directory `dir` by `probrl train idac|sdpg`: its
    /// config (`config.toml`), the environment's dimensions (`run.json`) and the last
    /// checkpoint. Returns the agent and the environment id.
    pub fn load_run(dir: &std::path::Path) -> Result<(Self, String), TrainError> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read_to_string(&path).map_err(|e| TrainError::io(&path, e))
        };
        let config: IdacConfig = algo_config::parse(&read(probrl_run::run_dir::CONFIG)?, &[])?;
        let run: serde_json::Value = serde_json::from_str(&read(probrl_run::run_dir::RUN)?)
            .map_err(|e| TrainError::Config(format!("{}: run.json: {e}", dir.display())))?;
        let env_id = run["env"]
            .as_str()
            .ok_or_else(|| TrainError::Config(format!("{}: run.json has no env", dir.display())))?
            .to_string();
        let env = probrl_envs::make(&env_id)?;
        let act_dim = match env.action_space() {
            probrl_envs::Space::Box { low, .. } => low.len(),
            other => return Err(TrainError::Unsupported(format!("idac on {other}"))),
        };
        let seed = run["seed"].as_u64().unwrap_or(0);
        let obs_dim = env.observation_space().flat_dim();
        let mut agent = Self::new(&config, obs_dim, act_dim, seed, &NetBackend::Dense);
        let ckpt = Checkpoint::load(&dir.join(probrl_run::run_dir::CHECKPOINT))?;
        agent.state("", &mut State::Load(&ckpt))?;
        Ok((agent, env_id))
    }
}

impl OffPolicyAgent for Idac {
    fn extra_dims(&self) -> Vec<usize> {
        if self.xi_dim > 0 {
            vec![self.xi_dim]
        } else {
            Vec::new()
        }
    }

    /// ξ ~ N(0, I), then a = tanh(μ(s, ξ) + σ(s, ξ)·e) (tanh(μ) when deterministic, the
    /// evaluation of §4.3.1); stores ξ.
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f32],
        extras: &mut [f32],
    ) -> Result<(), TrainError> {
        self.obs32.clear();
        self.obs32.extend(obs.iter().map(|&v| v as f32));
        let mut xi = Vec::new();
        standard_normals(rng, self.xi_dim, &mut xi);
        self.obs32.extend_from_slice(&xi);
        extras[..self.xi_dim].copy_from_slice(&xi);
        self.actor_out.resize(self.actor.net.outputs(), 0.0);
        self.actor
            .net
            .forward_one(&self.obs32, &mut self.actor_out, &mut self.scratch);
        if let Some(i) = self.actor_out.iter().position(|v| !v.is_finite()) {
            return Err(TrainError::NonFinite(format!(
                "actor output [{i}] = {}",
                self.actor_out[i]
            )));
        }
        let policy = self.config.variant.policy();
        if !policy.gaussian() {
            // tanh(T(s, ξ)) or tanh(μ(s)), the latter with exploration noise.
            for (a, u) in action.iter_mut().zip(&self.actor_out) {
                *a = u.tanh();
            }
            if policy == Policy::Deterministic && !deterministic {
                let sd = self.config.exploration_noise;
                for a in action.iter_mut() {
                    *a = (f64::from(*a) + sd * rng.normal()).clamp(-1.0, 1.0) as f32;
                }
            }
        } else if deterministic {
            action.copy_from_slice(&SquashedGaussian::mode(&self.actor_out, self.act_dim));
        } else {
            let mut e = Vec::new();
            standard_normals(rng, self.act_dim, &mut e);
            action.copy_from_slice(
                &SquashedGaussian::sample(&self.actor_out, &e, self.act_dim).actions,
            );
        }
        Ok(())
    }

    fn train_step(&mut self, batch: &Minibatch, rng: &mut Rng) -> Result<(), TrainError> {
        let noise = self.draw_noise(batch.len, rng);
        let alpha = f64::from(self.temperature.alpha());
        let l = self.step(batch, &noise)?;
        let second = l.critics.get(1).copied().unwrap_or(f64::NAN);
        self.scalars.add(&[
            ("losses/critic1_loss", l.critics[0]),
            ("losses/critic2_loss", second),
            ("losses/actor_loss", l.actor),
            ("losses/alpha", alpha),
            ("losses/alpha_loss", l.alpha),
            ("losses/critic1_values", l.critic1_mean),
            ("charts/entropy", l.entropy),
        ]);
        Ok(())
    }
}

impl Trainable for Idac {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for Idac {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("actor", &mut self.actor)?;
        s.numbered("critic", &mut self.critics)?;
        s.numbered("target", &mut self.targets)?;
        s.part("log_alpha", &mut self.temperature)?;
        s.part("idac.scalars", &mut self.scalars)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_component_is_the_squashed_gaussian_density() {
        let p = [0.3f32, -0.4, -0.2, 0.1];
        let e = [0.7f32, -1.2];
        let s = SquashedGaussian::sample(&p, &e, 2);
        let u: Vec<f64> = (0..2)
            .map(|k| f64::from(p[k]) + f64::from(p[2 + k]).exp() * f64::from(e[k]))
            .collect();
        let (lp, _) = mixture_log_density(&u, &[&p]);
        assert!(
            (lp - f64::from(s.log_probs[0])).abs() < 1e-5,
            "{lp} vs {}",
            s.log_probs[0]
        );
    }

    #[test]
    fn the_mixture_gradient_matches_finite_differences_in_u() {
        let comps: Vec<Vec<f32>> = vec![
            vec![0.1, -0.5, -0.3, 0.2],
            vec![-0.7, 0.4, 0.1, -0.6],
            vec![0.9, 0.0, -1.0, 0.4],
        ];
        let parts: Vec<&[f32]> = comps.iter().map(|c| c.as_slice()).collect();
        let u = [0.35f64, -0.8];
        let (_, g) = mixture_log_density(&u, &parts);
        for k in 0..2 {
            let h = 1e-6;
            let mut up = u;
            let mut down = u;
            up[k] += h;
            down[k] -= h;
            let fd = (mixture_log_density(&up, &parts).0 - mixture_log_density(&down, &parts).0)
                / (2.0 * h);
            assert!((fd - g[k]).abs() < 1e-6, "u[{k}]: {fd} vs {}", g[k]);
        }
    }
}
