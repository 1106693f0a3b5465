//! The RELAX policy gradient for discrete actions (Grathwohl et al. 2018, §3.3), the
//! third method of Fig 2.3.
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

use probrl_estimators::relax::{self, RelaxRows};
use probrl_nn::{DenseCache, DenseMlp};

use crate::agent::{Agent, UpdateContext, UpdateReport};
use crate::collect::normalise;
use crate::config::Config;
use crate::episode::{
    EnvMaker, Sampler, Stream, discrete_actions, env_seed, rng_for, run_episode_with,
};
use crate::error::TrainError;
use crate::networks::{Learner, entropy_and_gradient};
use crate::registry::{AlgorithmEntry, Kind};
use probrl_estimators::categorical::log_softmax_into;
use probrl_run::Checkpoint;

/// The registry's entry for `probrl train relax`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "relax",
    about: "RELAX policy gradient with a learned control variate (Discrete actions)",
    kind: Kind::Episodic(|envs, config, seed| Ok(Box::new(RelaxPg::new(envs, config, seed)?))),
};

/// The RELAX agent: a policy and a control variate c_ψ(s, z).
pub struct RelaxPg {
    policy: Learner,
    control: Learner,
    config: Config,
    actions: usize,
    obs_dim: usize,
}

impl RelaxPg {
    /// The agent for the environment `envs` makes, networks initialised from the seed.
    pub fn new(envs: &EnvMaker, config: &Config, seed: u64) -> Result<Self, TrainError> {
        let env = envs()?;
        let actions = discrete_actions(env.action_space(), "relax")?;
        let obs_dim = env.observation_space().flat_dim();
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        Ok(Self {
            policy: Learner::new(obs_dim, actions, config.learning_rate, config, &mut rng)?,
            control: Learner::new(
                obs_dim + actions,
                1,
                config.critic_learning_rate,
                config,
                &mut rng,
            )?,
            config: config.clone(),
            actions,
            obs_dim,
        })
    }

    /// Rows [s_t, z_t] for the control variate.
    fn inputs(&self, obs: &[f64], z: &[f64], horizon: usize) -> Vec<f32> {
        let (d, c) = (self.obs_dim, self.actions);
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
        let (d, c) = (self.obs_dim, self.actions);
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

impl Agent for RelaxPg {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<UpdateReport, TrainError> {
        let index = ctx.episodes_so_far;
        let mut env = (ctx.envs)()?;
        let mut rng = rng_for(ctx.seed, Stream::Train, index, 0, 0);
        let episode = run_episode_with(
            env.as_mut(),
            self.policy.dense(),
            env_seed(ctx.seed, Stream::Train, index),
            &mut rng,
            false,
            Sampler::Gumbel,
        )?;
        let (horizon, c, d) = (episode.len(), self.actions, self.obs_dim);
        let mut advantages = episode.returns_to_go(self.config.gamma);
        if self.config.normalise_advantage && horizon > 1 {
            normalise(&mut advantages);
        }

        // p_t, the conditional sample z̃_t and κ_t = ∂z̃_ti/∂ln p_ti (0 at the action).
        let mut update_rng = rng_for(ctx.seed, Stream::Update, index, 0, 0);
        let mut probs = vec![0.0; horizon * c];
        let mut log_probs = vec![0.0; horizon * c];
        let mut z_tilde = vec![0.0; horizon * c];
        let mut kappa = vec![0.0; horizon * c];
        let (mut p, mut log_p) = (Vec::new(), Vec::new());
        for t in 0..horizon {
            let row = t * c..(t + 1) * c;
            log_softmax_into(&episode.logits[row.clone()], &mut p, &mut log_p);
            probs[row.clone()].copy_from_slice(&p);
            log_probs[row.clone()].copy_from_slice(&log_p);
            let e: Vec<f64> = (0..c).map(|_| update_rng.exponential()).collect();
            let (zt, k) = (&mut z_tilde[row.clone()], &mut kappa[row]);
            relax::conditional_sample(&p, episode.actions[t], &e, zt, k);
        }
        let x = self.inputs(&episode.obs, &episode.relaxed, horizon);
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
                actions: &[episode.actions[t]],
                kappa: &kappa[row.clone()],
                categories: c,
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
        for t in 0..horizon {
            let row = t * c..(t + 1) * c;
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

        Ok(UpdateReport {
            episodes: 1,
            env_steps: horizon as u64,
            train_return: episode.total_reward(),
            policy_gradient: gradient,
            entropy: entropy * inv_t,
            scalars: vec![
                c_tilde.iter().sum::<f64>() * inv_t,
                g.iter().map(|v| v * v).sum::<f64>() * inv_t,
            ],
        })
    }

    fn policy(&self) -> &DenseMlp {
        self.policy.dense()
    }

    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn save(&self, ckpt: &mut Checkpoint) {
        self.policy.save("policy", ckpt);
        self.control.save("control_variate", ckpt);
    }

    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.policy.load("policy", ckpt)?;
        self.control.load("control_variate", ckpt)
    }
}
