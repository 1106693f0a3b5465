//! PPO — proximal policy optimisation with the clipped surrogate (Schulman et al.
//! 2017, eq. 7 and Algorithm 1), for Box actions with a diagonal Gaussian policy of
//! state-independent log σ, as Stable-Baselines3 implements it. Per rollout (from
//! [`crate::onpolicy`]), for `n_epochs` epochs over shuffled minibatches:
//!
//! r = π(a|s)/π_old(a|s), Â the minibatch-normalised GAE advantage,
//! L = −mean min(r·Â, clip(r, 1 − ε, 1 + ε)·Â) + c_v·mean (V(s) − R)² − c_H·H\[π\],
//!
//! one Adam step on the policy mean network, log σ and the value network together,
//! their joint gradient clipped to `max_grad_norm`. Networks: separate 2×64 tanh MLPs
//! with orthogonal initialisation (gains √2, 0.01 for the mean, 1 for the value).

use probrl_estimators::Rng;
use probrl_nn::{
    DenseActivation, DenseMlp, FlatOptimizer, FlatOptimizerKind, Net, NetBackend, NetCache,
};

use crate::advantages::gae;
use crate::algo_config;
use crate::checkpoint::{Checkpointable, State};
use crate::distributions::HALF_LN_2PI;
use crate::episode::{Stream, registry_maker, rng_for};
use crate::error::TrainError;
use crate::metrics::Scalars;
use crate::networks::HiddenActivation;
use crate::onpolicy::{
    Collection, Evaluation, OnPolicyAgent, OnPolicySettings, Rollout, UpdateContext, UpdateReport,
    load_agent, train_on_policy,
};
use crate::run_types::{Acting, AlgorithmEntry, RunRequest, Summary};
use crate::step_run::Trainable;

crate::step_config! {
    /// PPO's hyperparameters: Stable-Baselines3's defaults [P: SB3] (the original
    /// paper's MuJoCo settings but for the minibatch size).
    pub struct PpoConfig {
        /// Discount factor γ. [P: SB3] 0.99
        pub gamma: f64 = 0.99,
        /// GAE λ. [P: SB3] 0.95
        pub gae_lambda: f64 = 0.95,
        /// Adam learning rate. [P: SB3] 3e-4
        pub learning_rate: f64 = 3e-4,
        /// Steps per environment copy per rollout. [P: SB3] 2048
        pub n_steps: usize = 2048,
        /// Minibatch size. [P: SB3] 64
        pub batch_size: usize = 64,
        /// Epochs over each rollout. [P: SB3] 10
        pub n_epochs: usize = 10,
        /// Clip range ε of the ratio. [P: SB3] 0.2
        pub clip_range: f64 = 0.2,
        /// Entropy coefficient c_H. [P: SB3] 0
        pub entropy_coef: f64 = 0.0,
        /// Value-loss coefficient c_v. [P: SB3] 0.5
        pub value_coef: f64 = 0.5,
        /// Global gradient-norm clip. [P: SB3] 0.5
        pub max_grad_norm: f64 = 0.5,
        /// Hidden widths of the policy and of the value network. [P: SB3] 2×64
        pub hidden: Vec<usize> = vec![64, 64],
        /// Hidden activation of both networks: "tanh" or "relu". [P: SB3] tanh
        pub activation: HiddenActivation = HiddenActivation::Tanh,
        /// Orthogonal initialisation (gains √2, 0.01 policy, 1 value); else PyTorch's uniform ±1/√fan_in. [P: SB3] true
        pub ortho_init: bool = true,
        /// Initial log σ. [P: SB3] 0
        pub log_std_init: f64 = 0.0,
        /// Normalise advantages per minibatch. [P: SB3] true
        pub normalize_advantage: bool = true,
        /// Normalise observations by running statistics (VecNormalize). [P: rl-zoo] false by default
        pub normalize_obs: bool = false,
        /// Normalise rewards by the running return's standard deviation. [P: rl-zoo] false by default
        pub normalize_reward: bool = false,
    }
    budget(
        eval_every: 10_000 => "Evaluate at the first rollout boundary after every this many steps. \\[P\\]",
        eval_episodes: 10 => "Deterministic episodes per evaluation. \\[P\\] 10",
    )

    check(self) {
        algo_config::in_unit_interval("gamma", self.gamma)?;
        if !(0.0..=1.0).contains(&self.gae_lambda) {
            return Err(TrainError::Config(format!("gae_lambda = {} is not in [0, 1]", self.gae_lambda)));
        }
        algo_config::positive("learning_rate", self.learning_rate)?;
        algo_config::positive("clip_range", self.clip_range)?;
        algo_config::non_negative("entropy_coef", self.entropy_coef)?;
        algo_config::non_negative("value_coef", self.value_coef)?;
        algo_config::non_negative("max_grad_norm", self.max_grad_norm)?;
        algo_config::at_least_one(&[
            ("n_steps", self.n_steps as u64),
            ("batch_size", self.batch_size as u64),
            ("n_epochs", self.n_epochs as u64),
        ])?;
        algo_config::hidden_widths(&self.hidden)?;
        Ok(())
    }
}

impl PpoConfig {
    /// The loop's share of the config.
    pub fn settings(&self) -> OnPolicySettings {
        OnPolicySettings {
            total_steps: self.total_steps,
            max_episodes: u64::MAX,
            collection: Collection::Steps {
                n_envs: self.n_envs,
                n_steps: self.n_steps,
            },
            gamma: self.gamma,
            normalize_obs: self.normalize_obs,
            normalize_reward: self.normalize_reward,
            evaluation: Evaluation::Periodic {
                every: self.eval_every,
                episodes: self.eval_episodes,
            },
            checkpoint_every: self.checkpoint_every,
            stop_when_solved: false,
        }
    }
}

/// Per-environment config files, `configs/ppo/<env>.toml` (a file named after a task
/// without version serves every version, see [`crate::run_types::built_in_text`]).
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("ppo": continuous_control);

/// The registry's entry for `probrl train ppo`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "ppo",
    about: "proximal policy optimisation, clipped surrogate, GAE, minibatch epochs (Box actions)",
    describe: algo_config::describe::<PpoConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<PpoConfig>,
    run,
    load,
};

fn run(request: &RunRequest) -> Result<Summary, TrainError> {
    let (config, agent) = make(request)?;
    let run = request.step_run(algo_config::to_toml(&config));
    train_on_policy(&run, &config.settings(), Box::new(agent))
}

fn load(request: &RunRequest) -> Result<Box<dyn Acting>, TrainError> {
    let (config, agent) = make(request)?;
    load_agent(
        &request.out,
        &request.env_id,
        &config.settings(),
        Box::new(agent),
    )
}

/// The config and agent of a PPO run, for training and for loading alike.
fn make(request: &RunRequest) -> Result<(PpoConfig, Ppo), TrainError> {
    let config: PpoConfig = request.resolve_config()?;
    let env = registry_maker(&request.env_id)?()?;
    let obs_dim = env.observation_space().flat_dim();
    let act_dim = match env.action_space() {
        probrl_envs::Space::Box { low, .. } => low.len(),
        other => {
            return Err(TrainError::Unsupported(format!(
                "ppo here needs a continuous (Box) action space, the environment has {other}"
            )));
        }
    };
    let agent = Ppo::new(&config, obs_dim, act_dim, request.seed, &request.backend()?);
    Ok((config, agent))
}

/// Scalars PPO logs (Stable-Baselines3's names).
const SCALARS: &[&str] = &[
    "losses/policy_gradient_loss",
    "losses/value_loss",
    "losses/entropy_loss",
    "losses/approx_kl",
    "losses/clip_fraction",
    "losses/explained_variance",
    "losses/std",
];

/// A rollout as PPO trains on it: `f32` inputs with log π(a|s), V(s), GAE advantages
/// and returns, time-major.
#[derive(Clone, Debug, Default)]
pub struct PpoBatch {
    /// Transitions.
    pub len: usize,
    /// (Normalised) observations, `len × obs_dim`.
    pub obs: Vec<f32>,
    /// The actions drawn (before clipping to the bounds), `len × act_dim`.
    pub actions: Vec<f32>,
    /// log π(a|s) when drawn.
    pub log_probs: Vec<f32>,
    /// V(s) when drawn.
    pub values: Vec<f32>,
    /// GAE advantages.
    pub advantages: Vec<f32>,
    /// Value targets A + V.
    pub returns: Vec<f32>,
}

/// The PPO agent.
pub struct Ppo {
    config: PpoConfig,
    obs_dim: usize,
    act_dim: usize,
    policy: Net,
    value: Net,
    log_std: Vec<f32>,
    /// One Adam over [policy, log σ, value] (per-parameter, so the order is moot).
    optimizer: FlatOptimizer,
    scalars: Scalars,
    scratch: [Vec<f32>; 2],
    obs32: Vec<f32>,
    out: Vec<f32>,
}

/// The parameter vectors of a [`Ppo`] agent, for tests and inspection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PpoParams {
    /// The policy mean network.
    Policy,
    /// log σ.
    LogStd,
    /// The value network.
    Value,
}

/// What one minibatch step computed.
struct MinibatchStep {
    /// ∂L/∂[policy, log σ, value], concatenated.
    gradient: Vec<f32>,
    /// policy loss, value loss, entropy loss, approx KL, clip fraction.
    stats: [f64; 5],
}

impl Ppo {
    /// A PPO agent, networks initialised from the run seed (policy, then value).
    pub fn new(
        config: &PpoConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        backend: &NetBackend,
    ) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let sizes = |out: usize| {
            let mut s = vec![obs_dim];
            s.extend(&config.hidden);
            s.push(out);
            s
        };
        let gains = |last: f64| {
            let mut g = vec![std::f64::consts::SQRT_2; config.hidden.len()];
            g.push(last);
            g
        };
        let activation = DenseActivation::from(config.activation);
        let (policy, value) = if config.ortho_init {
            let policy =
                DenseMlp::new_orthogonal(&sizes(act_dim), activation, &gains(0.01), &mut rng);
            let value = DenseMlp::new_orthogonal(&sizes(1), activation, &gains(1.0), &mut rng);
            (policy, value)
        } else {
            let policy = DenseMlp::new(&sizes(act_dim), activation, &mut rng);
            (policy, DenseMlp::new(&sizes(1), activation, &mut rng))
        };
        let (policy, value) = (Net::on(policy, backend), Net::on(value, backend));
        let total = policy.params().len() + act_dim + value.params().len();
        let adam = FlatOptimizerKind::Adam {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
        };
        Self {
            config: config.clone(),
            obs_dim,
            act_dim,
            policy,
            value,
            log_std: vec![config.log_std_init as f32; act_dim],
            optimizer: FlatOptimizer::new(adam, config.learning_rate as f32, None, total),
            scalars: Scalars::new(SCALARS),
            scratch: [Vec::new(), Vec::new()],
            obs32: Vec::new(),
            out: Vec::new(),
        }
    }

    /// The parameters `which`, mutable.
    pub fn params_mut(&mut self, which: PpoParams) -> &mut [f32] {
        match which {
            PpoParams::Policy => self.policy.params_mut(),
            PpoParams::LogStd => &mut self.log_std,
            PpoParams::Value => self.value.params_mut(),
        }
    }

    /// log N(a; μ, σ) summed over dimensions, and its gradients with respect to μ and
    /// log σ: (a − μ)/σ² and ((a − μ)/σ)² − 1.
    fn log_prob(
        &self,
        mu: &[f32],
        action: &[f32],
        d_mu: Option<&mut [f32]>,
        d_log_std: Option<&mut [f32]>,
    ) -> f64 {
        let mut lp = 0.0;
        let (mut dm, mut ds) = (d_mu, d_log_std);
        for i in 0..self.act_dim {
            let ls = f64::from(self.log_std[i]);
            let z = (f64::from(action[i]) - f64::from(mu[i])) / ls.exp();
            lp += -0.5 * z * z - ls - HALF_LN_2PI;
            if let Some(dm) = dm.as_deref_mut() {
                dm[i] = (z / ls.exp()) as f32;
            }
            if let Some(ds) = ds.as_deref_mut() {
                ds[i] = (z * z - 1.0) as f32;
            }
        }
        lp
    }

    /// The loss of one minibatch (rows `idx` of the rollout) at the current
    /// parameters and its gradient — for training and for the finite-difference tests.
    fn minibatch(
        &self,
        rollout: &PpoBatch,
        idx: &[usize],
    ) -> Result<(f64, MinibatchStep), TrainError> {
        let (d, a, m) = (self.obs_dim, self.act_dim, idx.len());
        let obs: Vec<f32> = idx
            .iter()
            .flat_map(|&k| rollout.obs[k * d..(k + 1) * d].iter().copied())
            .collect();
        let mut adv: Vec<f64> = idx
            .iter()
            .map(|&k| f64::from(rollout.advantages[k]))
            .collect();
        if self.config.normalize_advantage && m > 1 {
            let mean = adv.iter().sum::<f64>() / m as f64;
            let sd = (adv.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (m - 1) as f64).sqrt();
            adv.iter_mut().for_each(|x| *x = (*x - mean) / (sd + 1e-8));
        }
        let (mut pc, mut vc) = (NetCache::default(), NetCache::default());
        self.policy.forward(&obs, m, &mut pc);
        self.value.forward(&obs, m, &mut vc);
        let eps = self.config.clip_range;
        let inv_m = 1.0 / m as f64;
        let (mut d_mu, mut d_log_std) = (vec![0.0f32; m * a], vec![0.0f64; a]);
        let (mut dm_row, mut ds_row) = (vec![0.0f32; a], vec![0.0f32; a]);
        let (mut policy_loss, mut kl, mut clipped) = (0.0, 0.0, 0.0);
        for (r, &k) in idx.iter().enumerate() {
            let mu = &pc.output()[r * a..(r + 1) * a];
            let act = &rollout.actions[k * a..(k + 1) * a];
            let log_ratio = self.log_prob(mu, act, Some(&mut dm_row), Some(&mut ds_row))
                - f64::from(rollout.log_probs[k]);
            let ratio = log_ratio.exp();
            let clip_ratio = ratio.clamp(1.0 - eps, 1.0 + eps);
            let (plain, cut) = (ratio * adv[r], clip_ratio * adv[r]);
            policy_loss -= inv_m * plain.min(cut);
            // ∂ min(rÂ, clip(r)Â)/∂ log π = rÂ where the unclipped term is the one taken
            // or r lies inside the clip range; 0 where the clipped constant is taken.
            let live = plain <= cut || (1.0 - eps..=1.0 + eps).contains(&ratio);
            let d_log_prob = if live { -inv_m * ratio * adv[r] } else { 0.0 };
            for i in 0..a {
                d_mu[r * a + i] = (d_log_prob * f64::from(dm_row[i])) as f32;
                d_log_std[i] += d_log_prob * f64::from(ds_row[i]);
            }
            kl += inv_m * ((ratio - 1.0) - log_ratio);
            clipped += inv_m * f64::from(u8::from((ratio - 1.0).abs() > eps));
        }
        // Entropy of the Gaussian: Σ_i log σ_i + ½ ln(2πe) per row; ∂H/∂ log σ_i = 1.
        let entropy: f64 = self
            .log_std
            .iter()
            .map(|&l| f64::from(l) + HALF_LN_2PI + 0.5)
            .sum();
        let entropy_loss = -entropy;
        for g in d_log_std.iter_mut() {
            *g -= self.config.entropy_coef;
        }
        let values = vc.output();
        let value_loss = idx
            .iter()
            .enumerate()
            .map(|(r, &k)| (f64::from(values[r]) - f64::from(rollout.returns[k])).powi(2))
            .sum::<f64>()
            * inv_m;
        let d_value: Vec<f32> = idx
            .iter()
            .enumerate()
            .map(|(r, &k)| {
                (self.config.value_coef
                    * 2.0
                    * inv_m
                    * (f64::from(values[r]) - f64::from(rollout.returns[k]))) as f32
            })
            .collect();
        let mut gradient = vec![0.0f32; self.policy.params().len()];
        self.policy.backward(&mut pc, &d_mu, &mut gradient);
        gradient.extend(d_log_std.iter().map(|&g| g as f32));
        let mut g_value = vec![0.0f32; self.value.params().len()];
        self.value.backward(&mut vc, &d_value, &mut g_value);
        gradient.extend(g_value);
        if let Some(i) = gradient.iter().position(|g| !g.is_finite()) {
            return Err(TrainError::NonFinite(format!(
                "PPO gradient [{i}] = {}",
                gradient[i]
            )));
        }
        let loss = policy_loss
            + self.config.value_coef * value_loss
            + self.config.entropy_coef * entropy_loss;
        Ok((
            loss,
            MinibatchStep {
                gradient,
                stats: [policy_loss, value_loss, entropy_loss, kl, clipped],
            },
        ))
    }

    /// The loss and gradient of one minibatch, for the finite-difference tests:
    /// ∂L/∂[policy, log σ, value].
    pub fn loss_and_gradient(
        &self,
        rollout: &PpoBatch,
        idx: &[usize],
    ) -> Result<(f64, Vec<f32>), TrainError> {
        let (loss, step) = self.minibatch(rollout, idx)?;
        Ok((loss, step.gradient))
    }

    fn apply(&mut self, mut gradient: Vec<f32>) {
        let norm = gradient
            .iter()
            .map(|g| f64::from(*g).powi(2))
            .sum::<f64>()
            .sqrt();
        let max = self.config.max_grad_norm;
        if max > 0.0 && norm > max {
            let scale = (max / (norm + 1e-6)) as f32;
            gradient.iter_mut().for_each(|g| *g *= scale);
        }
        let (np, nv) = (self.policy.params().len(), self.value.params().len());
        let mut params = Vec::with_capacity(np + self.act_dim + nv);
        params.extend_from_slice(self.policy.params());
        params.extend_from_slice(&self.log_std);
        params.extend_from_slice(self.value.params());
        self.optimizer.step(&mut params, &mut gradient);
        self.policy.params_mut().copy_from_slice(&params[..np]);
        self.log_std.copy_from_slice(&params[np..np + self.act_dim]);
        self.value
            .params_mut()
            .copy_from_slice(&params[np + self.act_dim..]);
    }
}

impl Ppo {
    /// The policy mean at `obs` (in `self.out`), checked finite.
    fn mean(&mut self, obs: &[f64]) -> Result<(), TrainError> {
        self.obs32.clear();
        self.obs32.extend(obs.iter().map(|&v| v as f32));
        self.out.resize(self.act_dim, 0.0);
        self.policy
            .forward_one(&self.obs32, &mut self.out, &mut self.scratch);
        match self.out.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(TrainError::NonFinite(format!(
                "policy mean [{i}] = {}",
                self.out[i]
            ))),
            None => Ok(()),
        }
    }

    /// V(obs).
    fn value(&mut self, obs: &[f64]) -> Result<f32, TrainError> {
        self.obs32.clear();
        self.obs32.extend(obs.iter().map(|&v| v as f32));
        let mut v = [0.0f32];
        self.value
            .forward_one(&self.obs32, &mut v, &mut self.scratch);
        if !v[0].is_finite() {
            return Err(TrainError::NonFinite(format!("value {}", v[0])));
        }
        Ok(v[0])
    }

    /// The rollout in `f32` with GAE advantages; a time-limit truncation adds γ·V(s_T)
    /// to the last reward (the episode did not really end).
    pub fn batch(&mut self, rollout: &Rollout) -> Result<PpoBatch, TrainError> {
        let gamma = self.config.gamma as f32;
        let mut rewards: Vec<f32> = rollout.rewards.iter().map(|&r| r as f32).collect();
        for (k, obs) in &rollout.final_obs {
            if rollout.truncated[*k] && !rollout.terminated[*k] {
                rewards[*k] += gamma * self.value(obs)?;
            }
        }
        let d = rollout.obs_dim;
        let last_values = rollout
            .last_obs
            .chunks_exact(d)
            .map(|obs| self.value(obs))
            .collect::<Result<Vec<f32>, TrainError>>()?;
        let dones: Vec<bool> = (0..rollout.len).map(|k| rollout.done(k)).collect();
        let record = |i: usize| -> Vec<f32> {
            rollout
                .records
                .chunks_exact(2)
                .map(|r| r[i] as f32)
                .collect()
        };
        let (log_probs, values) = (record(0), record(1));
        let (advantages, returns) = gae(
            &rewards,
            &values,
            &dones,
            &last_values,
            rollout.n_envs,
            gamma,
            self.config.gae_lambda as f32,
        );
        Ok(PpoBatch {
            len: rollout.len,
            obs: rollout.obs.iter().map(|&v| v as f32).collect(),
            actions: rollout.actions.iter().map(|&v| v as f32).collect(),
            log_probs,
            values,
            advantages,
            returns,
        })
    }
}

impl OnPolicyAgent for Ppo {
    fn record_width(&self) -> usize {
        2
    }

    /// Records (log π(a|s), V(s)).
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f64],
        record: &mut [f64],
    ) -> Result<(), TrainError> {
        self.mean(obs)?;
        let mut drawn = vec![0.0f32; self.act_dim];
        for ((a, &mu), &log_std) in drawn.iter_mut().zip(&self.out).zip(&self.log_std) {
            *a = if deterministic {
                mu
            } else {
                mu + (f64::from(log_std).exp() * rng.normal()) as f32
            };
        }
        let mu = self.out.clone();
        record[0] = f64::from(self.log_prob(&mu, &drawn, None, None) as f32);
        record[1] = f64::from(self.value(obs)?);
        for (a, &x) in action.iter_mut().zip(&drawn) {
            *a = f64::from(x);
        }
        Ok(())
    }

    fn train(
        &mut self,
        rollout: &Rollout,
        ctx: &UpdateContext<'_>,
    ) -> Result<UpdateReport, TrainError> {
        let batch = self.batch(rollout)?;
        let mut rng = rng_for(ctx.seed, Stream::Update, ctx.update, 0, 0);
        let mut order: Vec<usize> = (0..batch.len).collect();
        for _ in 0..self.config.n_epochs {
            rng.shuffle(&mut order);
            for idx in order.chunks(self.config.batch_size) {
                let (_, step) = self.minibatch(&batch, idx)?;
                self.apply(step.gradient);
                let std = self
                    .log_std
                    .iter()
                    .map(|&l| f64::from(l).exp())
                    .sum::<f64>()
                    / self.act_dim as f64;
                let [p, v, e, kl, cf] = step.stats;
                self.scalars.add(&[
                    ("losses/policy_gradient_loss", p),
                    ("losses/value_loss", v),
                    ("losses/entropy_loss", e),
                    ("losses/approx_kl", kl),
                    ("losses/clip_fraction", cf),
                    ("losses/explained_variance", explained_variance(&batch)),
                    ("losses/std", std),
                ]);
            }
        }
        Ok(UpdateReport::default())
    }
}

impl Trainable for Ppo {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for Ppo {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("policy", &mut self.policy)?;
        s.tensor_exact("log_std", &mut self.log_std)?;
        s.part("value", &mut self.value)?;
        s.part("optimizer", &mut self.optimizer)?;
        s.part("ppo.scalars", &mut self.scalars)
    }
}

/// 1 − Var(R − V)/Var(R) over the rollout (SB3's `explained_variance`).
fn explained_variance(rollout: &PpoBatch) -> f64 {
    let n = rollout.len as f64;
    let mean = |xs: &mut dyn Iterator<Item = f64>| xs.sum::<f64>() / n;
    let r_mean = mean(&mut rollout.returns.iter().map(|&r| f64::from(r)));
    let var_r = mean(
        &mut rollout
            .returns
            .iter()
            .map(|&r| (f64::from(r) - r_mean).powi(2)),
    );
    let diff: Vec<f64> = rollout
        .returns
        .iter()
        .zip(&rollout.values)
        .map(|(r, v)| f64::from(r - v))
        .collect();
    let d_mean = diff.iter().sum::<f64>() / n;
    let var_d = diff.iter().map(|x| (x - d_mean).powi(2)).sum::<f64>() / n;
    if var_r == 0.0 {
        f64::NAN
    } else {
        1.0 - var_d / var_r
    }
}
