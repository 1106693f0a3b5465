//! TQC — truncated quantile critics (Kuznetsov et al. 2020, "Controlling Overestimation
//! Bias with Truncated Mixture of Continuous Distributional Quantile Critics",
//! Algorithm 1), as sb3-contrib implements it: SAC's squashed-Gaussian actor and learned
//! temperature with N critics Z_n(s, a) of M quantile outputs each. Per gradient step,
//! on a minibatch (s, a, r, s′, d):
//!
//! 1. ã ~ π(·|s) by reparameterisation (kept for steps 2 and 5);
//! 2. temperature, as SAC: J(α) = −E[log α · (log π(ã|s) + H̄)];
//! 3. targets: ã′ ~ π(·|s′); the N·M atoms of the target critics Z̄_n(s′, ã′) pooled
//!    and sorted, the top d·N dropped (eq. 10), each kept atom z_(k) giving
//!    y_k = r + γ(1 − d)(z_(k) − α log π(ã′|s′)) (eq. 11);
//! 4. critics: J(Z) = mean over the batch, the critics, their M quantiles and the kept
//!    atoms of ρ^1_{τ_m}(y_k − Z_n(s, a)_m), τ_m = (m + 0.5)/M by position (eq. 12; the
//!    mean over quantiles as sb3-contrib, `sum_over_quantiles = False`);
//! 5. actor: J(π) = mean(α log π(ã|s) − (1/NM) Σ_{n,m} Z_n(s, ã)_m) with the updated
//!    critics (eq. 13);
//! 6. Z̄_n ← (1 − τ)Z̄_n + τZ_n every `target_update_interval` steps.
//!
//! Every derivative is written out here (the quantile loss's in
//! [`crate::distributional::quantile_huber_loss_at`]) and tested against finite
//! differences of these losses.

use probrl_estimators::Rng;
use probrl_nn::{Net, NetBackend, NetCache};
use rayon::prelude::*;

use crate::algo_config;
use crate::checkpoint::{Checkpointable, State};
use crate::distributional::{midpoint_tau, quantile_huber_loss_at};
use crate::distributions::{SquashCorrection, SquashedActing, SquashedGaussian, standard_normals};
use crate::episode::{Stream, rng_for};
use crate::error::TrainError;
use crate::metrics::Scalars;
use crate::networks::{Learner, NetSpec, Temperature, concat_rows, polyak_update};
use crate::offpolicy::{OffPolicyAgent, load_request, run_request};
use crate::replay::Minibatch;
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;

crate::offpolicy_config! {
    /// TQC's hyperparameters: sb3-contrib's defaults [P: sb3-contrib] (the paper's), with
    /// rl-baselines3-zoo's MuJoCo values [P: rl-zoo] where they differ.
    pub struct TqcConfig {
        /// Discount factor γ. [P: sb3-contrib] 0.99
        pub gamma: f64 = 0.99,
        /// Soft target update rate τ. [P: sb3-contrib] 0.005
        pub tau: f64 = 0.005,
        /// Adam learning rate of the actor, the critics and α. [P: sb3-contrib] 3e-4
        pub learning_rate: f64 = 3e-4,
        /// Hidden layer widths (ReLU) of the actor and of each critic. [P: sb3-contrib] 2×256 (the paper's critics: 3×512)
        pub hidden: Vec<usize> = vec![256, 256],
        /// Critics N. [P: sb3-contrib] 2 (the paper: 5)
        pub n_critics: usize = 2,
        /// Quantile outputs M of each critic. [P: sb3-contrib] 25
        pub n_quantiles: usize = 25,
        /// Atoms d dropped per critic from the top of the pooled target. [P: sb3-contrib] 2 (rl-zoo: 5 on Hopper)
        pub top_quantiles_to_drop_per_net: usize = 2,
        /// Update the target critics every this many gradient steps. [P: sb3-contrib] 1
        pub target_update_interval: u64 = 1,
        /// Initial entropy coefficient α. [P: sb3-contrib] "auto" starts at 1
        pub alpha: f64 = 1.0,
        /// Learn α (else keep it fixed). [P: sb3-contrib] true
        pub learn_alpha: bool = true,
        /// Target entropy H̄ = −scale·dim(A). [P: sb3-contrib] scale 1
        pub target_entropy_scale: f64 = 1.0,
        /// log π's tanh term: "sb3" (−log(1 − a² + 1e-6)) or "exact". [P: sb3-contrib] sb3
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
        algo_config::at_least_one(&[
            ("target_update_interval", self.target_update_interval),
            ("n_critics", self.n_critics as u64),
            ("n_quantiles", self.n_quantiles as u64),
        ])?;
        if self.top_quantiles_to_drop_per_net >= self.n_quantiles {
            return Err(TrainError::Config(format!(
                "top_quantiles_to_drop_per_net = {} leaves no target atoms of n_quantiles = {}",
                self.top_quantiles_to_drop_per_net, self.n_quantiles
            )));
        }
        Ok::<(), TrainError>(())
    }
}

/// Per-environment config files, `configs/tqc/<env>.toml` (a file named after a task
/// without version serves every version, see [`crate::run_types::built_in_text`]).
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("tqc": continuous_control);

/// The registry's entry for `probrl train tqc`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "tqc",
    about: "truncated quantile critics: SAC's actor, N quantile critics, top atoms dropped (Box actions)",
    describe: algo_config::describe::<TqcConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<TqcConfig>,
    run: |request| run_request(request, TqcConfig::loop_settings, make),
    load: |request| load_request(request, make),
};

/// The agent of a run, for training and for loading alike.
fn make(
    config: &TqcConfig,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
    backend: &NetBackend,
) -> Box<dyn OffPolicyAgent> {
    Box::new(Tqc::new(config, obs_dim, act_dim, seed, backend))
}

const SCALARS: &[&str] = &[
    "losses/critic_loss",
    "losses/actor_loss",
    "losses/alpha",
    "losses/alpha_loss",
    "losses/z_mean",
    "charts/entropy",
];

/// The TQC agent.
pub struct Tqc {
    config: TqcConfig,
    obs_dim: usize,
    act_dim: usize,
    actor: Learner,
    critics: Vec<Learner>,
    targets: Vec<Net>,
    temperature: Temperature,
    gradient_steps: u64,
    scalars: Scalars,
    acting: SquashedActing,
    // The target pass's buffers, kept between steps (the hot loop allocates only gradients).
    next_cache: NetCache,
    target_caches: Vec<NetCache>,
    x: Vec<f32>,
}

/// The parameter vectors of a [`Tqc`] agent, for tests and inspection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TqcParams {
    /// The actor.
    Actor,
    /// Critic n (0-based).
    Critic(usize),
    /// log α.
    LogAlpha,
}

/// What a critic step computes: its loss and each critic's gradient.
struct CriticStep {
    loss: f64,
    gradients: Vec<Vec<f32>>,
}

impl Tqc {
    /// A TQC agent for `obs_dim`-dimensional observations and `act_dim` actions,
    /// networks initialised from the run seed (actor, then the critics in order; the
    /// target critics start as copies), on `backend`.
    pub fn new(
        config: &TqcConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        backend: &NetBackend,
    ) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = NetSpec::relu_adam(&config.hidden, backend);
        let lr = config.learning_rate;
        let actor = Learner::build(obs_dim, 2 * act_dim, lr, &spec, &mut rng);
        let m = config.n_quantiles;
        let critics: Vec<Learner> = (0..config.n_critics)
            .map(|_| Learner::build(obs_dim + act_dim, m, lr, &spec, &mut rng))
            .collect();
        let targets = critics.iter().map(|c| c.net.clone()).collect();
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
            next_cache: NetCache::default(),
            target_caches: (0..config.n_critics).map(|_| NetCache::default()).collect(),
            x: Vec::new(),
        }
    }

    /// The parameters `which`, mutable.
    pub fn params_mut(&mut self, which: TqcParams) -> &mut [f32] {
        match which {
            TqcParams::Actor => self.actor.net.params_mut(),
            TqcParams::Critic(n) => self.critics[n].net.params_mut(),
            TqcParams::LogAlpha => self.temperature.log_alpha_mut(),
        }
    }

    /// Atoms kept per target row: N·M − d·N.
    fn kept_atoms(&self) -> usize {
        let c = &self.config;
        c.n_critics * (c.n_quantiles - c.top_quantiles_to_drop_per_net)
    }

    /// ã ~ π(·|obs) for the noise `eps` (the actor's cache keeps this pass).
    fn sample(&mut self, obs: &[f32], b: usize, eps: &[f32]) -> SquashedGaussian {
        let out = self.actor.forward_f32(obs, b);
        SquashedGaussian::sample_with(out, eps, self.act_dim, self.config.squash_correction)
    }

    /// Step 3: per row, the kept atoms' targets y (rows of [`Tqc::kept_atoms`]).
    fn quantile_targets(&mut self, batch: &Minibatch, eps_next: &[f32], alpha: f32) -> Vec<f32> {
        let (b, d, a) = (batch.len, self.obs_dim, self.act_dim);
        let (m, kept) = (self.config.n_quantiles, self.kept_atoms());
        self.actor
            .net
            .forward(&batch.next_obs, b, &mut self.next_cache);
        let correction = self.config.squash_correction;
        let next = SquashedGaussian::sample_with(self.next_cache.output(), eps_next, a, correction);
        concat_rows(&batch.next_obs, d, &next.actions, a, &mut self.x);
        let x = &self.x;
        let atoms: Vec<&[f32]> = self
            .targets
            .par_iter()
            .zip(self.target_caches.par_iter_mut())
            .map(|(net, cache)| {
                net.forward(x, b, cache);
                cache.output()
            })
            .collect();
        let gamma = self.config.gamma as f32;
        let mut y = Vec::with_capacity(b * kept);
        let mut pooled = Vec::with_capacity(atoms.len() * m);
        for r in 0..b {
            pooled.clear();
            for z in &atoms {
                pooled.extend_from_slice(&z[r * m..(r + 1) * m]);
            }
            pooled.sort_by(f32::total_cmp);
            let discount = gamma * (1.0 - batch.terminated[r]);
            let entropy = alpha * next.log_probs[r];
            y.extend(
                pooled[..kept]
                    .iter()
                    .map(|&z| batch.rewards[r] + discount * (z - entropy)),
            );
        }
        y
    }

    /// Step 4's loss and gradients of the critics on the minibatch's (s, a) towards
    /// the targets `y`.
    fn critic_step(&mut self, batch: &Minibatch, y: &[f32]) -> Result<CriticStep, TrainError> {
        let (b, m, kept) = (batch.len, self.config.n_quantiles, self.kept_atoms());
        let mut x = Vec::new();
        concat_rows(
            &batch.obs,
            self.obs_dim,
            &batch.actions,
            self.act_dim,
            &mut x,
        );
        let taus: Vec<f32> = (0..m).map(|i| midpoint_tau(i, m)).collect();
        let scale = 1.0 / (b * self.critics.len()) as f32;
        let per_critic: Vec<Result<(f64, Vec<f32>), TrainError>> = self
            .critics
            .par_iter_mut()
            .map(|critic| {
                let z = critic.forward_f32(&x, b).to_vec();
                let mut d_z = vec![0.0f32; b * m];
                let mut loss = 0.0f64;
                for r in 0..b {
                    let rows = r * m..(r + 1) * m;
                    let targets = &y[r * kept..(r + 1) * kept];
                    loss += quantile_huber_loss_at(
                        &z[rows.clone()],
                        &taus,
                        targets,
                        1.0,
                        &mut d_z[rows],
                    );
                }
                d_z.iter_mut().for_each(|g| *g *= scale);
                Ok((loss, critic.gradient(&d_z)?))
            })
            .collect();
        let mut step = CriticStep {
            loss: 0.0,
            gradients: Vec::with_capacity(per_critic.len()),
        };
        for result in per_critic {
            let (loss, gradient) = result?;
            step.loss += loss * f64::from(scale);
            step.gradients.push(gradient);
        }
        Ok(step)
    }

    /// Step 5's gradient through ã = tanh(μ + σε): ∂J/∂Z_n(s, ã)_m = −1/(B·N·M) and
    /// ∂J/∂log π = α/B, back through the critics' inputs, the squashed Gaussian and the
    /// actor. Returns the gradient, the loss and the mean of Z(s, ã).
    fn actor_gradient(
        &mut self,
        batch: &Minibatch,
        pi: &SquashedGaussian,
        alpha: f32,
    ) -> Result<(Vec<f32>, f64, f64), TrainError> {
        let (b, d, a) = (batch.len, self.obs_dim, self.act_dim);
        let m = self.config.n_quantiles;
        let mut x = Vec::new();
        concat_rows(&batch.obs, d, &pi.actions, a, &mut x);
        let atoms_per_row = (self.critics.len() * m) as f32;
        let d_z = vec![-1.0 / (b as f32 * atoms_per_row); b * m];
        let passes: Vec<(Vec<f64>, Vec<f32>)> = self
            .critics
            .par_iter_mut()
            .map(|c| {
                let row_sums = c
                    .forward_f32(&x, b)
                    .chunks_exact(m)
                    .map(|row| row.iter().map(|&z| f64::from(z)).sum::<f64>())
                    .collect();
                (row_sums, c.input_gradient(&d_z))
            })
            .collect();
        let z_mean: Vec<f64> = (0..b)
            .map(|r| passes.iter().map(|(sums, _)| sums[r]).sum::<f64>() / f64::from(atoms_per_row))
            .collect();
        let width = d + a;
        let mut d_actions = vec![0.0f32; b * a];
        for r in 0..b {
            for i in 0..a {
                let at = r * width + d + i;
                d_actions[r * a + i] = passes[1..]
                    .iter()
                    .fold(passes[0].1[at], |s, (_, g)| s + g[at]);
            }
        }
        let loss = (0..b)
            .map(|r| f64::from(alpha * pi.log_probs[r]) - z_mean[r])
            .sum::<f64>()
            / b as f64;
        let d_log_probs = vec![alpha / b as f32; b];
        let d_params = pi.backward(&d_actions, &d_log_probs);
        let mean = z_mean.iter().sum::<f64>() / b as f64;
        Ok((self.actor.gradient(&d_params)?, loss, mean))
    }

    /// ∂J(α)/∂log α for the log-probabilities of ã ~ π(·|s).
    fn alpha_gradient(&self, log_probs: &[f32]) -> f32 {
        let target = self.temperature.target_entropy();
        -(log_probs
            .iter()
            .map(|&l| f64::from(l + target))
            .sum::<f64>()
            / log_probs.len() as f64) as f32
    }

    /// The losses of one gradient step at the current parameters, without updating:
    /// (critic loss, actor loss, α loss) — what [`OffPolicyAgent::train_step`] descends,
    /// for the finite-difference tests.
    pub fn losses(
        &mut self,
        batch: &Minibatch,
        eps_pi: &[f32],
        eps_next: &[f32],
    ) -> (f64, f64, f64) {
        let alpha = self.temperature.alpha();
        let y = self.quantile_targets(batch, eps_next, alpha);
        let critic = self
            .critic_step(batch, &y)
            .expect("finite test losses")
            .loss;
        let pi = self.sample(&batch.obs, batch.len, eps_pi);
        let (_, actor, _) = self.actor_gradient(batch, &pi, alpha).expect("finite");
        let alpha_loss =
            f64::from(self.temperature.log_alpha()) * f64::from(self.alpha_gradient(&pi.log_probs));
        (critic, actor, alpha_loss)
    }

    /// The gradients one step would apply, without applying them: the critics' in
    /// order, then the actor's and log α's — for the finite-difference tests.
    pub fn gradients(
        &mut self,
        batch: &Minibatch,
        eps_pi: &[f32],
        eps_next: &[f32],
    ) -> Result<Vec<Vec<f32>>, TrainError> {
        let alpha = self.temperature.alpha();
        let y = self.quantile_targets(batch, eps_next, alpha);
        let mut out = self.critic_step(batch, &y)?.gradients;
        let pi = self.sample(&batch.obs, batch.len, eps_pi);
        let alpha_grad = self.alpha_gradient(&pi.log_probs);
        let (actor, _, _) = self.actor_gradient(batch, &pi, alpha)?;
        out.push(actor);
        out.push(vec![alpha_grad]);
        Ok(out)
    }
}

impl OffPolicyAgent for Tqc {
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
        // Steps 1–2 (sb3-contrib's order: α first, the targets with the α before it).
        let pi = self.sample(&batch.obs, batch.len, &eps_pi);
        let alpha_grad = self.alpha_gradient(&pi.log_probs);
        let alpha_loss = f64::from(self.temperature.log_alpha()) * f64::from(alpha_grad);
        self.temperature.step(alpha_grad);
        // Steps 3–4.
        let y = self.quantile_targets(batch, &eps_next, alpha);
        let critic = self.critic_step(batch, &y)?;
        for (c, g) in self.critics.iter_mut().zip(critic.gradients) {
            c.apply(g);
        }
        // Step 5, against the updated critics (the actor's cache still holds step 1's
        // pass: the targets use a cache of their own).
        let (g_actor, actor_loss, z_mean) = self.actor_gradient(batch, &pi, alpha)?;
        self.actor.apply(g_actor);
        // Step 6.
        self.gradient_steps += 1;
        if self
            .gradient_steps
            .is_multiple_of(self.config.target_update_interval)
        {
            let tau = self.config.tau as f32;
            for (target, critic) in self.targets.iter_mut().zip(&self.critics) {
                polyak_update(target.params_mut(), critic.net.params(), tau);
            }
        }
        let entropy = -pi.log_probs.iter().map(|&l| f64::from(l)).sum::<f64>() / batch.len as f64;
        self.scalars.add(&[
            ("losses/critic_loss", critic.loss),
            ("losses/actor_loss", actor_loss),
            ("losses/alpha", f64::from(alpha)),
            ("losses/alpha_loss", alpha_loss),
            ("losses/z_mean", z_mean),
            ("charts/entropy", entropy),
        ]);
        Ok(())
    }
}

impl Trainable for Tqc {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint.
impl Checkpointable for Tqc {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("actor", &mut self.actor)?;
        s.numbered("critic", &mut self.critics)?;
        s.numbered("target", &mut self.targets)?;
        s.part("log_alpha", &mut self.temperature)?;
        s.u64("tqc.gradient_steps", &mut self.gradient_steps)?;
        s.part("tqc.scalars", &mut self.scalars)
    }
}
