//! TD3 — twin delayed deep deterministic policy gradient (Fujimoto et al. 2018,
//! Algorithm 1), as Stable-Baselines3 implements it. Per gradient step n, on a
//! minibatch (s, a, r, s′, d):
//!
//! 1. target policy smoothing: ã′ = clip(μ̄(s′) + clip(ε, −c, c), −1, 1),
//!    ε ~ N(0, σ̃²) (eq. 14);
//! 2. clipped double Q: y = r + γ(1 − d) min_k Q̄_k(s′, ã′) (eq. 10);
//! 3. critics: J(Q) = Σ_k mean (Q_k(s, a) − y)²;
//! 4. every `policy_delay` steps: actor J(μ) = −mean Q_1(s, μ(s)) (eq. 6 / Alg. 1's
//!    deterministic policy gradient), then soft updates of Q̄_k and μ̄ with τ.
//!
//! Exploration adds N(0, σ²) to μ(s) and clips to [−1, 1]. The actor's output layer
//! is tanh; its derivative (1 − a²) is applied here, the rest by the dense networks.

use probrl_estimators::Rng;
use probrl_nn::{Net, NetBackend, NetCache};

use crate::algo_config;
use crate::checkpoint::{Checkpointable, State};
use crate::distributions::standard_normals;
use crate::ensemble::{self, CriticStep};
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

crate::offpolicy_config! {
    /// TD3's hyperparameters. Defaults: the dissertation's Table C.1 \[D\] where it
    /// fixes them, else Fujimoto et al.'s / Stable-Baselines3's [P: SB3].
    pub struct Td3Config {
        /// Discount factor γ. \[D\] Table C.1
        pub gamma: f64 = 0.99,
        /// Soft target update rate τ. \[D\] Table C.1
        pub tau: f64 = 0.005,
        /// Adam learning rate of the actor and the critics. [P: SB3] 1e-3
        pub learning_rate: f64 = 1e-3,
        /// Hidden layer widths (ReLU) of the actor and of each critic. \[D\] 2×256
        pub hidden: Vec<usize> = vec![256, 256],
        /// Update the actor and the targets every this many gradient steps. [P: SB3] 2
        pub policy_delay: u64 = 2,
        /// Standard deviation σ of the exploration noise (in [−1, 1] action units). [P: rl-zoo] 0.1
        pub exploration_noise: f64 = 0.1,
        /// Standard deviation σ̃ of the target policy smoothing noise. [P: SB3] 0.2
        pub target_policy_noise: f64 = 0.2,
        /// Clip c of the target policy smoothing noise. [P: SB3] 0.5
        pub target_noise_clip: f64 = 0.5,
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
        algo_config::non_negative("exploration_noise", self.exploration_noise)?;
        algo_config::non_negative("target_policy_noise", self.target_policy_noise)?;
        algo_config::non_negative("target_noise_clip", self.target_noise_clip)?;
        algo_config::at_least_one(&[("policy_delay", self.policy_delay)])?;
        algo_config::hidden_widths(&self.hidden)?;
        Ok::<(), TrainError>(())
    }
}

/// Per-environment config files, `configs/td3/<env>.toml` (a file named after a task
/// without version serves every version, see [`crate::run_types::built_in_text`]).
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("td3": continuous_control);

/// The registry's entry for `probrl train td3`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "td3",
    about: "twin delayed DDPG: deterministic actor, clipped double Q, target smoothing (Box actions)",
    describe: algo_config::describe::<Td3Config>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<Td3Config>,
    run: |request| run_request(request, Td3Config::loop_settings, make),
    load: |request| load_request(request, make),
};

/// The agent of a run, for training and for loading alike.
fn make(
    config: &Td3Config,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
    backend: &NetBackend,
) -> Box<dyn OffPolicyAgent> {
    Box::new(Td3::new(config, obs_dim, act_dim, seed, backend))
}

const SCALARS: &[&str] = &[
    "losses/qf1_loss",
    "losses/qf2_loss",
    "losses/actor_loss",
    "losses/qf1_values",
];

/// The TD3 agent.
pub struct Td3 {
    config: Td3Config,
    obs_dim: usize,
    act_dim: usize,
    actor: Learner,
    actor_target: Net,
    critics: [Learner; 2],
    targets: [Net; 2],
    gradient_steps: u64,
    scalars: Scalars,
    actor_loss: f64,
    scratch: [Vec<f32>; 2],
    obs32: Vec<f32>,
    x: Vec<f32>,
    // The target networks' passes, kept between steps.
    target_caches: [NetCache; 2],
    target_x: Vec<f32>,
}

/// The parameter vectors of a [`Td3`] agent, for tests and inspection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Td3Params {
    /// The actor.
    Actor,
    /// Critic 1.
    Critic1,
    /// Critic 2.
    Critic2,
}

impl Td3 {
    /// A TD3 agent, networks initialised from the run seed (actor, critic 1, critic
    /// 2; the targets start as copies), on `backend`.
    pub fn new(
        config: &Td3Config,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        backend: &NetBackend,
    ) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = NetSpec::relu_adam(&config.hidden, backend);
        let lr = config.learning_rate;
        let actor = Learner::build(obs_dim, act_dim, lr, &spec, &mut rng);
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
            critics,
            gradient_steps: 0,
            scalars: Scalars::new(SCALARS),
            actor_loss: f64::NAN,
            scratch: [Vec::new(), Vec::new()],
            obs32: Vec::new(),
            x: Vec::new(),
            target_caches: Default::default(),
            target_x: Vec::new(),
        }
    }

    /// The parameters `which`, mutable.
    pub fn params_mut(&mut self, which: Td3Params) -> &mut [f32] {
        match which {
            Td3Params::Actor => self.actor.net.params_mut(),
            Td3Params::Critic1 => self.critics[0].net.params_mut(),
            Td3Params::Critic2 => self.critics[1].net.params_mut(),
        }
    }

    /// Steps 1–2: the critic targets y, with standard normals `eps` for the
    /// smoothing noise.
    fn targets_y(&self, batch: &Minibatch, eps: &[f32]) -> Vec<f32> {
        critic_targets(
            &self.config,
            (&self.actor_target, &self.targets),
            (self.obs_dim, self.act_dim),
            batch,
            eps,
            (&mut Default::default(), &mut Vec::new()),
        )
    }

    /// (critic loss Σ_k mse_k, actor loss −mean Q_1(s, μ(s))) at the current
    /// parameters, for the finite-difference tests.
    pub fn losses(&self, batch: &Minibatch, eps: &[f32]) -> (f64, f64) {
        let (b, d, a) = (batch.len, self.obs_dim, self.act_dim);
        let y = self.targets_y(batch, eps);
        let mut x = Vec::new();
        concat_rows(&batch.obs, d, &batch.actions, a, &mut x);
        let mut cache = NetCache::default();
        let mut critic = 0.0;
        for q in &self.critics {
            q.net.forward(&x, b, &mut cache);
            critic += cache
                .output()
                .iter()
                .zip(&y)
                .map(|(q, y)| f64::from(q - y).powi(2))
                .sum::<f64>()
                / b as f64;
        }
        self.actor.net.forward(&batch.obs, b, &mut cache);
        let mu: Vec<f32> = cache.output().iter().map(|o| o.tanh()).collect();
        concat_rows(&batch.obs, d, &mu, a, &mut x);
        self.critics[0].net.forward(&x, b, &mut cache);
        let actor = -cache.output().iter().map(|&q| f64::from(q)).sum::<f64>() / b as f64;
        (critic, actor)
    }

    /// The gradients of [`Td3::losses`] (critic 1, critic 2, actor), not applied.
    pub fn gradients(
        &mut self,
        batch: &Minibatch,
        eps: &[f32],
    ) -> Result<[Vec<f32>; 3], TrainError> {
        let y = self.targets_y(batch, eps);
        let mut critics = self.critic_gradients(batch, &y)?.gradients.into_iter();
        let (c1, c2) = (critics.next().unwrap(), critics.next().unwrap());
        let (actor, _) = self.actor_gradient(batch)?;
        Ok([c1, c2, actor])
    }

    /// Step 4's actor gradient: ∂J/∂a = −∂Q_1/∂a / B, times (1 − a²) through tanh.
    fn actor_gradient(&mut self, batch: &Minibatch) -> Result<(Vec<f32>, f64), TrainError> {
        self.actor.forward_f32(&batch.obs, batch.len);
        let (net, cache) = self.critics[0].parts();
        let dims = (self.obs_dim, self.act_dim);
        deterministic_policy_gradient(&mut self.actor, (net, cache), dims, batch, &mut self.x)
    }
}

/// Steps 1–2 of TD3: y = r + γ(1 − d)·min_k Q′_k(s′, clip(μ′(s′) + clip(σ̃ε, −c, c), −1, 1)).
fn critic_targets(
    config: &Td3Config,
    (actor_target, targets): (&Net, &[Net; 2]),
    (d, a): (usize, usize),
    batch: &Minibatch,
    eps: &[f32],
    (caches, x): (&mut [NetCache; 2], &mut Vec<f32>),
) -> Vec<f32> {
    let b = batch.len;
    let c = config.target_noise_clip as f32;
    let sigma = config.target_policy_noise as f32;
    actor_target.forward(&batch.next_obs, b, &mut caches[0]);
    let next: Vec<f32> = caches[0]
        .output()
        .iter()
        .zip(eps)
        .map(|(&o, &e)| (o.tanh() + (sigma * e).clamp(-c, c)).clamp(-1.0, 1.0))
        .collect();
    concat_rows(&batch.next_obs, d, &next, a, x);
    let q = ensemble::min_of(&[&targets[0], &targets[1]], x, b, caches);
    let gamma = config.gamma as f32;
    (0..b)
        .map(|r| batch.rewards[r] + gamma * (1.0 - batch.terminated[r]) * q[r])
        .collect()
}

impl Td3 {
    /// The critic step's gradients on the minibatch's (s, a) towards y.
    fn critic_gradients(&mut self, batch: &Minibatch, y: &[f32]) -> Result<CriticStep, TrainError> {
        concat_rows(
            &batch.obs,
            self.obs_dim,
            &batch.actions,
            self.act_dim,
            &mut self.x,
        );
        ensemble::regression_gradients(&mut self.critics, &self.x, y, 1.0)
    }
}

impl OffPolicyAgent for Td3 {
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f32],
        _extras: &mut [f32],
    ) -> Result<(), TrainError> {
        self.obs32.clear();
        self.obs32.extend(obs.iter().map(|&v| v as f32));
        self.actor
            .net
            .forward_one(&self.obs32, action, &mut self.scratch);
        if let Some(i) = action.iter().position(|v| !v.is_finite()) {
            return Err(TrainError::NonFinite(format!(
                "actor output [{i}] = {}",
                action[i]
            )));
        }
        let sigma = self.config.exploration_noise as f32;
        for a in action.iter_mut() {
            *a = a.tanh();
            if !deterministic {
                *a = (*a + sigma * rng.normal() as f32).clamp(-1.0, 1.0);
            }
        }
        Ok(())
    }

    fn train_step(&mut self, batch: &Minibatch, rng: &mut Rng) -> Result<(), TrainError> {
        // The draws of rng.normal() in order (standard_normals gives the same values).
        let mut eps = Vec::new();
        standard_normals(rng, batch.len * self.act_dim, &mut eps);
        self.gradient_steps += 1;
        let policy_step = self.gradient_steps.is_multiple_of(self.config.policy_delay);
        let dims = (self.obs_dim, self.act_dim);
        // Steps 1–2, and on a policy step the actor's pass μ(s) beside them: the critic
        // step does not change the actor, so it is the pass step 4 differentiates.
        let (actor, targets) = (&mut self.actor, &self.targets);
        let scratch = (&mut self.target_caches, &mut self.target_x);
        let (y, ()) = rayon::join(
            || {
                critic_targets(
                    &self.config,
                    (&self.actor_target, targets),
                    dims,
                    batch,
                    &eps,
                    scratch,
                )
            },
            || {
                if policy_step {
                    actor.forward_f32(&batch.obs, batch.len);
                }
            },
        );
        let critic = self.critic_gradients(batch, &y)?;
        let ((mse1, mse2), q_mean) = ((critic.mse[0], critic.mse[1]), critic.q1_mean);
        ensemble::apply_all(&mut self.critics, critic.gradients);
        if policy_step {
            // Step 4 beside the critics' Polyak updates (both read the updated critics).
            let tau = self.config.tau as f32;
            let (actor, [c1, c2]) = (&mut self.actor, &mut self.critics);
            let (net1, (net0, cache0)) = (&c2.net, c1.parts());
            let (targets, x) = (&mut self.targets, &mut self.x);
            let (step, ()) = rayon::join(
                || -> Result<f64, TrainError> {
                    let (g, loss) =
                        deterministic_policy_gradient(actor, (net0, cache0), dims, batch, x)?;
                    actor.apply(g);
                    Ok(loss)
                },
                || {
                    let [t0, t1] = targets;
                    polyak_update(t0.params_mut(), net0.params(), tau);
                    polyak_update(t1.params_mut(), net1.params(), tau);
                },
            );
            self.actor_loss = step?;
            polyak_update(self.actor_target.params_mut(), self.actor.net.params(), tau);
        }
        self.scalars.add(&[
            ("losses/qf1_loss", mse1),
            ("losses/qf2_loss", mse2),
            ("losses/actor_loss", self.actor_loss),
            ("losses/qf1_values", q_mean),
        ]);
        Ok(())
    }
}

impl Trainable for Td3 {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for Td3 {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("actor", &mut self.actor)?;
        s.numbered("critic", &mut self.critics)?;
        s.part("actor_target", &mut self.actor_target)?;
        s.numbered("target", &mut self.targets)?;
        s.u64("td3.gradient_steps", &mut self.gradient_steps)?;
        s.f64("td3.actor_loss", &mut self.actor_loss)?;
        s.part("td3.scalars", &mut self.scalars)
    }
}
