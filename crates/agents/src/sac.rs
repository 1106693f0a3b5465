//! SAC — soft actor-critic with a tanh-squashed Gaussian policy, twin Q critics and a
//! learned temperature (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and
//! Applications", Algorithm 1), as Stable-Baselines3 implements it. Per gradient
//! step, on a minibatch (s, a, r, s′, d):
//!
//! 1. ã ~ π(·|s) by reparameterisation (kept for steps 2 and 5);
//! 2. temperature: J(α) = −E[log α · (log π(ã|s) + H̄)], H̄ = −dim(A) (eq. 18);
//! 3. target y = r + γ(1 − d)(min_k Q̄_k(s′, ã′) − α log π(ã′|s′)), ã′ ~ π(·|s′),
//!    with the target critics Q̄_k (eqs. 2–3 with the clipped double-Q of §5);
//! 4. critics: J(Q) = ½ Σ_k mean (Q_k(s, a) − y)² (eq. 5);
//! 5. actor: J(π) = mean(α log π(ã|s) − min_k Q_k(s, ã)) with the updated critics
//!    (eq. 7), its gradient through ã by the reparameterisation (eq. 13);
//! 6. Q̄_k ← (1 − τ)Q̄_k + τQ_k every `target_update_interval` steps.
//!
//! Every derivative is written out here and in [`crate::distributions`], and tested
//! against finite differences of these losses.

use probrl_estimators::Rng;
use probrl_nn::{Net, NetBackend, NetCache};
use rayon::prelude::*;

use crate::algo_config;
use crate::checkpoint::{Checkpointable, State};
use crate::distributions::{SquashCorrection, SquashedActing, SquashedGaussian, standard_normals};
use crate::ensemble::{self, CriticStep, Reduction};
use crate::episode::{Stream, rng_for};
use crate::error::TrainError;
use crate::metrics::Scalars;
use crate::networks::{Learner, NetSpec, Temperature, concat_rows, polyak_update};
use crate::offpolicy::{OffPolicyAgent, load_request, run_request};
use crate::replay::Minibatch;
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;

crate::offpolicy_config! {
    /// SAC's hyperparameters. Defaults: Table C.1 of the dissertation \[D\] where it
    /// fixes them, else Stable-Baselines3 / rl-zoo's [P: SB3] choices for MuJoCo.
    pub struct SacConfig {
        /// Discount factor γ. \[D\] Table C.1
        pub gamma: f64 = 0.99,
        /// Soft target update rate τ. \[D\] Table C.1
        pub tau: f64 = 0.005,
        /// Adam learning rate of the actor, the critics and α. \[D\] Table C.1
        pub learning_rate: f64 = 3e-4,
        /// Hidden layer widths (ReLU) of the actor and of each critic. \[D\] 2×256
        pub hidden: Vec<usize> = vec![256, 256],
        /// Update the target critics every this many gradient steps. [P: SB3] 1
        pub target_update_interval: u64 = 1,
        /// Initial entropy coefficient α. [P: SB3] "auto" starts at 1
        pub alpha: f64 = 1.0,
        /// Learn α by eq. 18 (else keep it fixed). \[D\]
        pub learn_alpha: bool = true,
        /// Target entropy H̄ = −scale·dim(A). \[D\] scale 1
        pub target_entropy_scale: f64 = 1.0,
        /// log π's tanh term: "sb3" (−log(1 − a² + 1e-6)) or "exact" (−log(1 − tanh² u)). [P: SB3] sb3
        pub squash_correction: SquashCorrection = SquashCorrection::Sb3,
    }

    modes {
        target_entropy_scale: learn_alpha in ["true"],
    }

    loop(
        learning_starts: 10_000 => "Uniformly random actions and no training for this many steps. [P: rl-zoo] 10,000",
        eval_every: 5_000 => "Evaluate every this many environment steps. \\[P\\] 5,000",
        eval_episodes: 10 => "Deterministic episodes per evaluation. \\[P\\] 10",
    )

    check(self) {
        algo_config::in_unit_interval("gamma", self.gamma)?;
        algo_config::in_unit_interval("tau", self.tau)?;
        algo_config::positive("learning_rate", self.learning_rate)?;
        algo_config::positive("alpha", self.alpha)?;
        if !self.target_entropy_scale.is_finite() {
            return Err(TrainError::Config("target_entropy_scale must be finite".into()));
        }
        algo_config::hidden_widths(&self.hidden)?;
        algo_config::at_least_one(&[("target_update_interval", self.target_update_interval)])?;
        Ok::<(), TrainError>(())
    }
}

/// Per-environment config files, `configs/sac/<env>.toml` (a file named after a task
/// without version serves every version, see [`crate::run_types::built_in_text`]).
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("sac": continuous_control);

/// The registry's entry for `probrl train sac`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "sac",
    about: "soft actor-critic: squashed Gaussian, twin Q, learned α (Box actions)",
    describe: algo_config::describe::<SacConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<SacConfig>,
    run: |request| run_request(request, SacConfig::loop_settings, make),
    load: |request| load_request(request, make),
};

/// The agent of a run, for training and for loading alike.
fn make(
    config: &SacConfig,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
    backend: &NetBackend,
) -> Box<dyn OffPolicyAgent> {
    Box::new(Sac::new(config, obs_dim, act_dim, seed, backend))
}

const SCALARS: &[&str] = &[
    "losses/qf1_loss",
    "losses/qf2_loss",
    "losses/actor_loss",
    "losses/alpha",
    "losses/alpha_loss",
    "losses/qf1_values",
    "charts/entropy",
];

/// The SAC agent.
pub struct Sac {
    config: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    actor: Learner,
    critics: [Learner; 2],
    targets: [Net; 2],
    temperature: Temperature,
    gradient_steps: u64,
    scalars: Scalars,
    // Scratch kept between steps (no allocation in the hot loop beyond gradients).
    acting: SquashedActing,
    cache: NetCache,
    target_caches: [NetCache; 2],
    x: Vec<f32>,
}

impl Sac {
    /// A SAC agent for `obs_dim`-dimensional observations and `act_dim` actions,
    /// networks initialised from the run seed (actor, then critic 1, critic 2; the
    /// target critics start as copies), on `backend`.
    pub fn new(
        config: &SacConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        backend: &NetBackend,
    ) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = NetSpec::relu_adam(&config.hidden, backend);
        let lr = config.learning_rate;
        let actor = Learner::build(obs_dim, 2 * act_dim, lr, &spec, &mut rng);
        let critics = [
            Learner::build(obs_dim + act_dim, 1, lr, &spec, &mut rng),
            Learner::build(obs_dim + act_dim, 1, lr, &spec, &mut rng),
        ];
        let targets = [critics[0].net.clone(), critics[1].net.clone()];
        Self {
            config: config.clone(),
            obs_dim,
            act_dim,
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
            gradient_steps: 0,
            scalars: Scalars::new(SCALARS),
            acting: SquashedActing::default(),
            cache: NetCache::default(),
            target_caches: Default::default(),
            x: Vec::new(),
        }
    }

    /// The losses of one gradient step at the current parameters, without updating:
    /// (critic loss ½Σ_k mse_k, actor loss, α loss) — what [`Sac::train_step`]
    /// descends, for the finite-difference tests.
    pub fn losses(&self, batch: &Minibatch, eps_pi: &[f32], eps_next: &[f32]) -> (f64, f64, f64) {
        let (b, d, a) = (batch.len, self.obs_dim, self.act_dim);
        let alpha = self.temperature.alpha();
        let correction = self.config.squash_correction;
        let mut cache = NetCache::default();
        let pi = {
            self.actor.net.forward(&batch.obs, b, &mut cache);
            SquashedGaussian::sample_with(cache.output(), eps_pi, a, correction)
        };
        let next = {
            self.actor.net.forward(&batch.next_obs, b, &mut cache);
            SquashedGaussian::sample_with(cache.output(), eps_next, a, correction)
        };
        let mut x = Vec::new();
        concat_rows(&batch.next_obs, d, &next.actions, a, &mut x);
        let mut caches: [NetCache; 2] = Default::default();
        let targets: Vec<&Net> = self.targets.iter().collect();
        let target_min = ensemble::min_of(&targets, &x, b, &mut caches);
        let gamma = self.config.gamma as f32;
        let y = soft_targets(batch, &target_min, &next.log_probs, alpha, gamma);
        concat_rows(&batch.obs, d, &batch.actions, a, &mut x);
        let mut critic_loss = 0.0;
        for net in [&self.critics[0].net, &self.critics[1].net] {
            net.forward(&x, b, &mut cache);
            critic_loss += 0.5
                * cache
                    .output()
                    .iter()
                    .zip(&y)
                    .map(|(q, y)| f64::from(q - y).powi(2))
                    .sum::<f64>()
                / b as f64;
        }
        concat_rows(&batch.obs, d, &pi.actions, a, &mut x);
        let critics: Vec<&Net> = self.critics.iter().map(|c| &c.net).collect();
        let q_min = ensemble::min_of(&critics, &x, b, &mut caches);
        let actor_loss = (0..b)
            .map(|r| f64::from(alpha * pi.log_probs[r] - q_min[r]))
            .sum::<f64>()
            / b as f64;
        let alpha_loss = -f64::from(self.temperature.log_alpha())
            * pi.log_probs
                .iter()
                .map(|l| f64::from(l + self.temperature.target_entropy()))
                .sum::<f64>()
            / b as f64;
        (critic_loss, actor_loss, alpha_loss)
    }

    /// The gradients one step would apply, without applying them: (critic 1, critic
    /// 2, actor, log α) — for the finite-difference tests; [`OffPolicyAgent::train_step`]
    /// applies the same formulas in SB3's order (α, critics, then the actor against
    /// the updated critics).
    pub fn gradients(
        &mut self,
        batch: &Minibatch,
        eps_pi: &[f32],
        eps_next: &[f32],
    ) -> Result<[Vec<f32>; 4], TrainError> {
        let (alpha_grad, y, pi) = self.alpha_and_targets(batch, eps_pi, eps_next);
        let mut critics = self.critic_gradients(batch, &y)?.gradients.into_iter();
        let (c1, c2) = (critics.next().unwrap(), critics.next().unwrap());
        let alpha = self.temperature.alpha();
        let (actor, _) = self.actor_gradient(batch, &pi, alpha)?;
        Ok([c1, c2, actor, vec![alpha_grad]])
    }

    /// Steps 1–3: ã ~ π(·|s) (the actor's cache keeps this pass), ∂J(α)/∂log α, and
    /// the critic targets y.
    fn alpha_and_targets(
        &mut self,
        batch: &Minibatch,
        eps_pi: &[f32],
        eps_next: &[f32],
    ) -> (f32, Vec<f32>, SquashedGaussian) {
        let (b, d, a) = (batch.len, self.obs_dim, self.act_dim);
        // ã ~ π(·|s) (the pass cached for the actor's backward pass) and ã′ ~ π(·|s′),
        // side by side.
        let correction = self.config.squash_correction;
        let mut next_cache = std::mem::take(&mut self.cache);
        let (net, cache) = self.actor.parts();
        let (pi, next) = rayon::join(
            || {
                net.forward(&batch.obs, b, cache);
                SquashedGaussian::sample_with(cache.output(), eps_pi, a, correction)
            },
            || {
                net.forward(&batch.next_obs, b, &mut next_cache);
                SquashedGaussian::sample_with(next_cache.output(), eps_next, a, correction)
            },
        );
        self.cache = next_cache;
        let alpha_grad = -pi
            .log_probs
            .iter()
            .map(|l| f64::from(l + self.temperature.target_entropy()))
            .sum::<f64>() as f32
            / b as f32;
        let alpha = self.temperature.alpha();
        concat_rows(&batch.next_obs, d, &next.actions, a, &mut self.x);
        let targets: Vec<&Net> = self.targets.iter().collect();
        let target_min = ensemble::min_of(&targets, &self.x, b, &mut self.target_caches);
        let gamma = self.config.gamma as f32;
        let y = soft_targets(batch, &target_min, &next.log_probs, alpha, gamma);
        (alpha_grad, y, pi)
    }

    /// Step 5's gradient through ã = tanh(μ + σε): ∂J/∂ã = −∂min_k Q_k/∂a / B and
    /// ∂J/∂log π = α/B, back through the squashed Gaussian and the actor.
    fn actor_gradient(
        &mut self,
        batch: &Minibatch,
        pi: &SquashedGaussian,
        alpha: f32,
    ) -> Result<(Vec<f32>, f64), TrainError> {
        let (b, d, a) = (batch.len, self.obs_dim, self.act_dim);
        concat_rows(&batch.obs, d, &pi.actions, a, &mut self.x);
        let inv_b = 1.0 / b as f32;
        // ∂(−min_k Q_k)/∂a: each row's gradient flows through the smaller critic.
        let x = &self.x;
        let q: Vec<Vec<f32>> = self
            .critics
            .par_iter_mut()
            .map(|c| c.forward_f32(x, b).to_vec())
            .collect();
        let values: Vec<&[f32]> = q.iter().map(|v| &v[..]).collect();
        let q_min = ensemble::reduce(&values, Reduction::Min);
        let d_q = ensemble::reduce_backward(&values, Reduction::Min, &vec![-inv_b; b]);
        let g: Vec<Vec<f32>> = self
            .critics
            .par_iter_mut()
            .zip(&d_q)
            .map(|(c, d)| c.input_gradient(d))
            .collect();
        let width = d + a;
        let mut d_actions = vec![0.0f32; b * a];
        for r in 0..b {
            for i in 0..a {
                let at = r * width + d + i;
                d_actions[r * a + i] = g[1..].iter().fold(g[0][at], |s, gk| s + gk[at]);
            }
        }
        let d_log_probs = vec![alpha * inv_b; b];
        let loss = (0..b)
            .map(|r| f64::from(alpha * pi.log_probs[r] - q_min[r]))
            .sum::<f64>()
            / b as f64;
        let d_params = pi.backward(&d_actions, &d_log_probs);
        Ok((self.actor.gradient(&d_params)?, loss))
    }
}

/// The parameter vectors of a [`Sac`] agent, for tests and inspection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SacParams {
    /// The actor.
    Actor,
    /// Critic 1.
    Critic1,
    /// Critic 2.
    Critic2,
    /// log α.
    LogAlpha,
}

impl Sac {
    /// The parameters `which`, mutable.
    pub fn params_mut(&mut self, which: SacParams) -> &mut [f32] {
        match which {
            SacParams::Actor => self.actor.net.params_mut(),
            SacParams::Critic1 => self.critics[0].net.params_mut(),
            SacParams::Critic2 => self.critics[1].net.params_mut(),
            SacParams::LogAlpha => self.temperature.log_alpha_mut(),
        }
    }
}

impl Sac {
    /// The critic step's gradients on the minibatch's (s, a) towards y.
    fn critic_gradients(&mut self, batch: &Minibatch, y: &[f32]) -> Result<CriticStep, TrainError> {
        concat_rows(
            &batch.obs,
            self.obs_dim,
            &batch.actions,
            self.act_dim,
            &mut self.x,
        );
        ensemble::regression_gradients(&mut self.critics, &self.x, y, 0.5)
    }
}

/// The soft Bellman targets of step 3, y = r + γ(1 − d)(min_k Q′_k(s′, ã′) − α log π(ã′|s′)),
/// from the target critics' minimum and the log-probabilities of ã′ ~ π(·|s′). The one
/// place both the training step and [`Sac::losses`] compute them.
fn soft_targets(
    batch: &Minibatch,
    target_min: &[f32],
    next_log_probs: &[f32],
    alpha: f32,
    gamma: f32,
) -> Vec<f32> {
    (0..batch.len)
        .map(|r| {
            batch.rewards[r]
                + gamma * (1.0 - batch.terminated[r]) * (target_min[r] - alpha * next_log_probs[r])
        })
        .collect()
}

impl OffPolicyAgent for Sac {
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f32],
        _extras: &mut [f32],
    ) -> Result<(), TrainError> {
        let actor = &self.actor.net;
        self.acting
            .act(actor, self.act_dim, obs, deterministic, rng, action)
    }

    fn train_step(&mut self, batch: &Minibatch, rng: &mut Rng) -> Result<(), TrainError> {
        let n = batch.len * self.act_dim;
        let (mut eps_pi, mut eps_next) = (Vec::new(), Vec::new());
        standard_normals(rng, n, &mut eps_pi);
        standard_normals(rng, n, &mut eps_next);
        let alpha = self.temperature.alpha();
        // Steps 1–3 (α's step uses log π of step 1; y uses the α before it).
        let (alpha_grad, y, pi) = self.alpha_and_targets(batch, &eps_pi, &eps_next);
        // J(α) = log α · ∂J/∂log α (the derivative does not depend on α).
        let alpha_loss = f64::from(self.temperature.log_alpha()) * f64::from(alpha_grad);
        self.temperature.step(alpha_grad);
        // Step 4.
        let critic = self.critic_gradients(batch, &y)?;
        let ((mse1, mse2), q_mean) = ((critic.mse[0], critic.mse[1]), critic.q1_mean);
        ensemble::apply_all(&mut self.critics, critic.gradients);
        // Step 5, against the updated critics, with the α of steps 1–3.
        let (g_actor, actor_loss) = self.actor_gradient(batch, &pi, alpha)?;
        // Step 6 (the target critics follow the critics alone) beside the actor's step.
        self.gradient_steps += 1;
        let follow = self
            .gradient_steps
            .is_multiple_of(self.config.target_update_interval);
        let tau = self.config.tau as f32;
        let (actor, critics, targets) = (&mut self.actor, &self.critics, &mut self.targets);
        rayon::join(
            || actor.apply(g_actor),
            || {
                if follow {
                    for (target, critic) in targets.iter_mut().zip(critics) {
                        polyak_update(target.params_mut(), critic.net.params(), tau);
                    }
                }
            },
        );
        let entropy = -pi.log_probs.iter().map(|&l| f64::from(l)).sum::<f64>() / batch.len as f64;
        self.scalars.add(&[
            ("losses/qf1_loss", mse1),
            ("losses/qf2_loss", mse2),
            ("losses/actor_loss", actor_loss),
            ("losses/alpha", f64::from(alpha)),
            ("losses/alpha_loss", alpha_loss),
            ("losses/qf1_values", q_mean),
            ("charts/entropy", entropy),
        ]);
        Ok(())
    }
}

impl Trainable for Sac {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for Sac {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("actor", &mut self.actor)?;
        s.numbered("critic", &mut self.critics)?;
        s.numbered("target", &mut self.targets)?;
        s.part("log_alpha", &mut self.temperature)?;
        s.u64("sac.gradient_steps", &mut self.gradient_steps)?;
        s.part("sac.scalars", &mut self.scalars)
    }
}
