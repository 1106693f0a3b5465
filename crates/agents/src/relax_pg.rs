//! The RELAX policy gradient for discrete actions (Grathwohl et al. 2018, §3.3), the
//! third method of Fig 2.3, and for K × C categorical actions (a discretised Box, as
//! Fig 3.3 runs it): each dimension is its own categorical, z_t ∈ R^{K×C} and the
//! control variate c_ψ(s, z) sees all K of them.
//!
//! Per step, with p_t = π(·|s_t): z_t = ln p_t + Gumbel noise, a_t = argmax z_t, and
//! z̃_t ~ p(z | a_t) by the conditional Gumbel construction (z̃_b = −ln(−ln v_b),
//! z̃_i = −ln(−ln v_i / p_i − ln v_b)). With Â_t the (normalised) return-to-go and a
//! learned control variate c_ψ(s, z),
//!
//! ĝ_t = [Â_t − c_ψ(s_t, z̃_t)] ∇ ln π(a_t|s_t) + ∇ c_ψ(s_t, z_t) − ∇ c_ψ(s_t, z̃_t)
//!
//! (gradients through φ_t = T_θ(s_t)) is unbiased for any ψ. The policy ascends the
//! mean over t; ψ descends Σ_t ‖ĝ_t‖², the per-step variance in logit space (the
//! parameter-space variance would need one more level of differentiation through the
//! policy network), using the exact forward-over-reverse derivatives of
//! [`DenseMlp::tangent_gradient`](probrl_nn::DenseMlp::tangent_gradient).

use probrl_estimators::Rng;
use probrl_estimators::categorical::{argmax, log_softmax_into};
use probrl_estimators::relax::{self, RelaxRows};
use probrl_nn::{DenseCache, DenseMlp};

use crate::advantages::normalise;
use crate::algo_config;
use crate::checkpoint::{Checkpointable, State};
use crate::episode::{Stream, rng_for};
use crate::episodic::{self, EnvShape, Init, Optimizer};
use crate::error::TrainError;
use crate::grid_policy::ActionGrid;
use crate::metrics::Scalars;
use crate::networks::{Actor, HiddenActivation, Learner, entropy_and_gradient};
use crate::onpolicy::{OnPolicyAgent, Rollout, UpdateContext, UpdateReport};
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;

crate::episodic_config! {
    /// RELAX's hyperparameters: the dissertation's A2C baseline's \[D\] (§2.4.4, App.
    /// B.2.2) where they apply, probrl's \[P\] otherwise.
    pub struct RelaxPgConfig {
        /// Discount factor γ. \[D\] 0.99
        pub gamma: f64 = 0.99,
        /// Hidden layer widths of the policy and of the control variate. \[D\] 2×10
        pub hidden: Vec<usize> = vec![10, 10],
        /// Hidden activation: "relu" or "tanh". \[D\] relu
        pub activation: HiddenActivation = HiddenActivation::Relu,
        /// Initialisation: "pytorch" (uniform ±1/√fan_in) or "authors" (N(0, 0.3²), biases 0.1). \[P\] pytorch
        pub init: Init = Init::Pytorch,
        /// Optimiser: "adam" or "rmsprop". \[D\] grid {Adam, RMSProp}
        pub optimizer: Optimizer = Optimizer::Adam,
        /// Policy learning rate. \[D\] grid {1, 3, 10, 30}e-3
        pub learning_rate: f64 = 0.01,
        /// Control-variate learning rate. \[P\] 0.01
        pub critic_learning_rate: f64 = 0.01,
        /// Entropy bonus coefficient α (0 disables). \[P\] 0; Fig 2.3's files: \[D\] 0.01
        pub entropy_coef: f64 = 0.0,
        /// Standardise each episode's returns-to-go (off: exactly unbiased). \[D\] App. B.2.2's "normalised advantage"
        pub normalize_advantage: bool = true,
        /// Global gradient-norm clipping (0 = none). \[P\] 0
        pub max_grad_norm: f64 = 0.0,
        /// Bins per dimension C of a discretised Box action space. \[D\] 11
        pub categories: usize = 11,
    }

    batch(batch_steps: 0, n_steps: 0)

    check(self) {
        episodic::check_common(
            self.gamma,
            &self.hidden,
            &[("learning_rate", self.learning_rate), ("critic_learning_rate", self.critic_learning_rate)],
            &[("entropy_coef", self.entropy_coef), ("max_grad_norm", self.max_grad_norm)],
        )?;
        algo_config::bins(self.categories)?;
        Ok(())
    }
}

/// Per-environment config files, `configs/relax/<env>.toml`.
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("relax":
    "CartPole-v1", "CartPole-v0", "Acrobot-v1", "LunarLander-v3");

/// The registry's entry for `probrl train relax`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "relax",
    about: "RELAX policy gradient with a learned control variate (Discrete or discretised Box actions)",
    describe: algo_config::describe::<RelaxPgConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<RelaxPgConfig>,
    run: |request| episodic::run_request(request, make),
    load: |request| episodic::load_request(request, make),
};

/// The agent of a run, for training and for loading alike.
fn make(
    config: &RelaxPgConfig,
    env: &EnvShape,
    seed: u64,
) -> Result<Box<dyn OnPolicyAgent>, TrainError> {
    let grid = ActionGrid::of(&env.action_space, config.categories)?;
    Ok(Box::new(RelaxPg::new(config, env.obs_dim, grid, seed)))
}

/// The RELAX agent: a policy and a control variate c_ψ(s, z).
pub struct RelaxPg {
    policy: Learner,
    control: Learner,
    config: RelaxPgConfig,
    grid: ActionGrid,
    /// K·C, the logits (and relaxed z) per step.
    width: usize,
    obs_dim: usize,
    actor: Actor,
    bins: Vec<usize>,
    scalars: Scalars,
}

impl RelaxPg {
    /// The agent for `obs_dim`-dimensional observations and the actions of `grid`,
    /// networks initialised from the seed (policy, then control variate).
    pub fn new(config: &RelaxPgConfig, obs_dim: usize, grid: ActionGrid, seed: u64) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = episodic::net_spec(
            &config.hidden,
            config.activation,
            config.init,
            config.optimizer,
            config.max_grad_norm,
        );
        let lr = config.critic_learning_rate;
        let width = grid.dims * grid.categories;
        Self {
            policy: Learner::build(obs_dim, width, config.learning_rate, &spec, &mut rng),
            control: Learner::build(obs_dim + width, 1, lr, &spec, &mut rng),
            config: config.clone(),
            bins: vec![0; grid.dims],
            grid,
            width,
            obs_dim,
            actor: Actor::default(),
            scalars: Scalars::new(SCALARS),
        }
    }

    /// The policy's logits at `obs`.
    pub fn logits(&mut self, obs: &[f64]) -> Result<Vec<f64>, TrainError> {
        Ok(self.actor.logits(self.policy.dense(), obs)?.to_vec())
    }

    /// Rows [s_t, z_t] for the control variate.
    fn inputs(&self, obs: &[f64], z: &[f64], horizon: usize) -> Vec<f32> {
        let (d, c) = (self.obs_dim, self.width);
        let mut x = Vec::with_capacity(horizon * (d + c));
        for t in 0..horizon {
            x.extend(obs[t * d..(t + 1) * d].iter().map(|&v| v as f32));
            x.extend(z[t * c..(t + 1) * c].iter().map(|&v| v as f32));
        }
        x
    }

    /// c(x) per row and ∂c/∂z per row (`horizon × C`).
    fn control_and_gradient(&self, x: &[f32], horizon: usize) -> (Vec<f64>, Vec<f64>) {
        let net: &DenseMlp = self.control.dense();
        let mut cache = DenseCache::default();
        net.forward(x, horizon, &mut cache);
        let values = cache.output().iter().map(|&v| v as f64).collect();
        let gx = net.input_gradient(&cache, &vec![1.0; horizon]);
        let (d, c) = (self.obs_dim, self.width);
        let gz = (0..horizon)
            .flat_map(|t| {
                gx[t * (d + c) + d..(t + 1) * (d + c)]
                    .iter()
                    .map(|&g| g as f64)
            })
            .collect();
        (values, gz)
    }
}

const SCALARS: &[&str] = &["relax/control_variate", "relax/logit_gradient_sq"];

impl OnPolicyAgent for RelaxPg {
    fn record_width(&self) -> usize {
        2 * self.width
    }

    /// Per dimension a_tk = argmax z_tk, z_tk = ln p_tk + Gumbel noise (the most
    /// likely bin when deterministic); records φ_t and z_t.
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f64],
        record: &mut [f64],
    ) -> Result<(), TrainError> {
        let c = self.grid.categories;
        let logits = self.actor.logits(self.policy.dense(), obs)?;
        let (recorded, relaxed) = record.split_at_mut(self.width);
        recorded.copy_from_slice(logits);
        for (k, bin) in self.bins.iter_mut().enumerate() {
            let (phi, z) = (
                &logits[k * c..(k + 1) * c],
                &mut relaxed[k * c..(k + 1) * c],
            );
            if deterministic {
                z.fill(0.0);
                *bin = argmax(phi);
            } else {
                let max = phi.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let log_z = max + phi.iter().map(|l| (l - max).exp()).sum::<f64>().ln();
                for (zi, l) in z.iter_mut().zip(phi) {
                    *zi = l - log_z + rng.gumbel();
                }
                *bin = argmax(z);
            }
        }
        self.grid.to_env(&self.bins, action);
        Ok(())
    }

    fn train(
        &mut self,
        episode: &Rollout,
        ctx: &UpdateContext<'_>,
    ) -> Result<UpdateReport, TrainError> {
        let index = ctx.first_episode;
        // Per step K rows of C categories; `c` is the step's width K·C.
        let (horizon, c, d) = (episode.len, self.width, self.obs_dim);
        let (dims, categories) = (self.grid.dims, self.grid.categories);
        let relaxed: Vec<f64> = episode
            .records
            .chunks_exact(2 * c)
            .flat_map(|r| r[c..].iter().copied())
            .collect();
        // a_tk = argmax z_tk, as drawn.
        let actions: Vec<usize> = relaxed.chunks_exact(categories).map(argmax).collect();
        let mut advantages = episode.returns_to_go(self.config.gamma);
        if self.config.normalize_advantage && horizon > 1 {
            normalise(&mut advantages);
        }

        // p_t, the conditional sample z̃_t and κ_t = ∂z̃_ti/∂ln p_ti (0 at the action).
        let mut update_rng = rng_for(ctx.seed, Stream::Update, index, 0, 0);
        let mut probs = vec![0.0; horizon * c];
        let mut log_probs = vec![0.0; horizon * c];
        let mut z_tilde = vec![0.0; horizon * c];
        let mut kappa = vec![0.0; horizon * c];
        let (mut p, mut log_p) = (Vec::new(), Vec::new());
        for (r, &action) in actions.iter().enumerate() {
            let (t, k) = (r / dims, r % dims);
            let row = r * categories..(r + 1) * categories;
            let logits = &episode.records[t * 2 * c + k * categories..][..categories];
            log_softmax_into(logits, &mut p, &mut log_p);
            probs[row.clone()].copy_from_slice(&p);
            log_probs[row.clone()].copy_from_slice(&log_p);
            let e: Vec<f64> = (0..categories).map(|_| update_rng.exponential()).collect();
            let (zt, kap) = (&mut z_tilde[row.clone()], &mut kappa[row]);
            relax::conditional_sample(&p, action, &e, zt, kap);
        }
        let x = self.inputs(&episode.obs, &relaxed, horizon);
        let x_tilde = self.inputs(&episode.obs, &z_tilde, horizon);
        let (_, grad_z) = self.control_and_gradient(&x, horizon);
        let (c_tilde, grad_zt) = self.control_and_gradient(&x_tilde, horizon);

        // ĝ_t with ∂z/∂φ_c = e_c − p_c·1 and ∂z̃_i/∂φ_c = κ_i (δ_ic − p_c), and the
        // control variate's input directions J_z ĝ_t, J_z̃ ĝ_t (in the z part of its input).
        let mut g = vec![0.0; horizon * c];
        let mut score_dot = vec![0.0; horizon];
        let mut dir_z = vec![0.0f32; horizon * (d + c)];
        let mut dir_zt = vec![0.0f32; horizon * (d + c)];
        for t in 0..horizon {
            let (row, z_part) = (t * c..(t + 1) * c, t * (d + c) + d..(t + 1) * (d + c));
            let rows = RelaxRows {
                probs: &probs[row.clone()],
                actions: &actions[t * dims..(t + 1) * dims],
                kappa: &kappa[row.clone()],
                categories,
            };
            let advantage = advantages[t] - c_tilde[t];
            let (gz, gzt) = (&grad_z[row.clone()], &grad_zt[row.clone()]);
            rows.assemble(advantage, gz, gzt, &mut g[row.clone()]);
            score_dot[t] = rows.score_dot(&g[row.clone()]);
            rows.directions(&g[row], &mut dir_z[z_part.clone()], &mut dir_zt[z_part]);
        }
        if let Some(k) = g.iter().position(|v| !v.is_finite()) {
            return Err(TrainError::NonFinite(format!(
                "RELAX gradient [{k}] = {}",
                g[k]
            )));
        }

        // Policy: ascend mean_t ĝ_t (loss derivative −ĝ_t / T), plus the entropy bonus.
        let inv_t = 1.0 / horizon as f64;
        let mut d_logits: Vec<f64> = g.iter().map(|v| -v * inv_t).collect();
        let mut entropy = 0.0;
        for r in 0..horizon * dims {
            let row = r * categories..(r + 1) * categories;
            entropy += entropy_and_gradient(
                &probs[row.clone()],
                &log_probs[row.clone()],
                -self.config.entropy_coef * inv_t,
                &mut d_logits[row],
            );
        }
        self.policy.forward(&episode.obs, horizon);
        let d32: Vec<f32> = d_logits.iter().map(|&v| v as f32).collect();
        let gradient = self.policy.gradient(&d32)?;
        self.policy.apply(gradient.clone());

        // Control variate: descend Σ_t ‖ĝ_t‖²/2, i.e. the ψ-gradient of
        // Σ_t [−(ĝ_tᵀs_t) c(s_t, z̃_t) + ⟨∇_z c(s_t, z_t), J_z ĝ_t⟩ − ⟨∇_z c(s_t, z̃_t), J_z̃ ĝ_t⟩].
        let net = self.control.dense();
        let mut control_grad = vec![0.0f32; net.params().len()];
        net.tangent_gradient(
            &x,
            &dir_z,
            horizon,
            &vec![0.0; horizon],
            &vec![1.0; horizon],
            &mut control_grad,
        );
        let alpha: Vec<f32> = score_dot.iter().map(|&s| -s as f32).collect();
        net.tangent_gradient(
            &x_tilde,
            &dir_zt,
            horizon,
            &alpha,
            &vec![-1.0; horizon],
            &mut control_grad,
        );
        if let Some(k) = control_grad.iter().position(|v| !v.is_finite()) {
            return Err(TrainError::NonFinite(format!(
                "control-variate gradient [{k}]"
            )));
        }
        self.control.apply(control_grad);

        self.scalars.add(&[
            ("relax/control_variate", c_tilde.iter().sum::<f64>() * inv_t),
            (
                "relax/logit_gradient_sq",
                g.iter().map(|v| v * v).sum::<f64>() * inv_t,
            ),
        ]);
        Ok(UpdateReport {
            extra_env_steps: 0,
            policy_gradient: gradient,
            entropy: entropy * inv_t,
        })
    }
}

impl Trainable for RelaxPg {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for RelaxPg {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("policy", &mut self.policy)?;
        s.part("control_variate", &mut self.control)?;
        s.part("relax.scalars", &mut self.scalars)
    }
}
