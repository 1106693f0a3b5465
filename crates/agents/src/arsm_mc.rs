//! ARSM-MC and ARS-MC: the ARSM policy gradient with Monte-Carlo pseudo-action
//! rollouts, Algorithm 4 of the dissertation (Prop 4, eqs. 2.10–2.12).
//!
//! Per update (one episode):
//! 1. run the true trajectory, a_t = argmin_i ln ϖ_ti − φ_ti with ϖ_t ~ Dir(1_C);
//! 2. visit the time steps in random order and add t to the rollout set H while the
//!    unique pseudo actions S_t (those ≠ a_t) still fit in S_max (lines 62–75);
//! 3. for every t ∈ H and ã ∈ S_t, Q̂(s_t, ã) by one rollout from the snapshot of s_t
//!    following the current policy with fresh noise — all rollouts in parallel, each
//!    with its own RNG stream, so the result does not depend on the thread count;
//! 4. g_t from eq. 2.12 (ARSM) or eq. 2.11 (ARS, one random reference category), with
//!    Q̂(s_t, a_t) the true trajectory's return-to-go;
//! 5. ascend ∇_θ Σ_{t∈H} Σ_c g_tc φ_tc (line 85), plus the entropy bonus if set.

use rayon::prelude::*;

use probrl_estimators::{ArsSample, ArsmSample};
use probrl_nn::DenseMlp;

use crate::agent::{Agent, UpdateContext, UpdateReport};
use crate::config::Config;
use crate::episode::{
    EnvMaker, Stream, discrete_actions, env_seed, rng_for, rollout_return, run_episode,
};
use crate::error::TrainError;
use crate::networks::{Learner, entropy_and_gradient};
use crate::registry::{AlgorithmEntry, Kind};
use probrl_estimators::categorical::log_softmax_into;
use probrl_run::Checkpoint;

/// Which swap estimator turns the rollouts into a gradient.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// All C(C−1)/2 swaps merged (eq. 2.12).
    Arsm,
    /// One random reference category per step (eq. 2.11).
    Ars,
}

/// The swaps of one time step in the rollout set.
enum StepSample {
    Arsm(ArsmSample),
    Ars(ArsSample),
}

impl StepSample {
    fn pseudo_actions(&self) -> Vec<usize> {
        let set = match self {
            Self::Arsm(s) => s.actions(),
            Self::Ars(s) => s.actions(),
        };
        set.pseudo_actions().map(|a| a[0]).collect()
    }

    fn gradient(&self, true_q: f64, pseudo_q: &[f64]) -> Vec<f64> {
        match self {
            Self::Arsm(s) => s.gradient(true_q, pseudo_q),
            Self::Ars(s) => s.gradient(true_q, pseudo_q),
        }
        .expect("one Q per unique pseudo action")
    }
}

/// The ARSM-MC / ARS-MC agent: a policy network and nothing else (no baseline, no
/// critic: "try-and-see self-critic").
pub struct ArsmMc {
    variant: Variant,
    policy: Learner,
    gamma: f64,
    entropy_coef: f64,
    max_rollouts: usize,
    actions: usize,
    inputs: usize,
    config: Config,
}

impl ArsmMc {
    /// The agent for the environment `envs` makes with a policy initialised from the run seed.
    pub fn new(
        variant: Variant,
        envs: &EnvMaker,
        config: &Config,
        seed: u64,
    ) -> Result<Self, TrainError> {
        let env = envs()?;
        let name = match variant {
            Variant::Arsm => "arsm-mc",
            Variant::Ars => "ars-mc",
        };
        let actions = discrete_actions(env.action_space(), name)?;
        let inputs = env.observation_space().flat_dim();
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        Ok(Self {
            variant,
            policy: Learner::new(inputs, actions, config.learning_rate, config, &mut rng)?,
            gamma: config.gamma,
            entropy_coef: config.entropy_coef,
            max_rollouts: config.max_rollouts,
            actions,
            inputs,
            config: config.clone(),
        })
    }
}

/// The registry's entry for `probrl train arsm-mc`.
pub const ENTRY_ARSM: AlgorithmEntry = AlgorithmEntry {
    name: "arsm-mc",
    about: "ARSM policy gradient with Monte-Carlo pseudo-action rollouts (Algorithm 4; Discrete actions)",
    kind: Kind::Episodic(|envs, config, seed| {
        Ok(Box::new(ArsmMc::new(Variant::Arsm, envs, config, seed)?))
    }),
};

/// The registry's entry for `probrl train ars-mc`.
pub const ENTRY_ARS: AlgorithmEntry = AlgorithmEntry {
    name: "ars-mc",
    about: "ARS-MC: one random reference category per step (eq. 2.11; Discrete actions)",
    kind: Kind::Episodic(|envs, config, seed| {
        Ok(Box::new(ArsmMc::new(Variant::Ars, envs, config, seed)?))
    }),
};

/// Scalars ARSM-MC reports per update, in CSV order.
const SCALARS: &[&str] = &[
    "arsm/rollout_set_size",
    "arsm/unique_pseudo_actions",
    "arsm/rollout_steps",
    "arsm/pseudo_action_proportion",
];

impl Agent for ArsmMc {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<UpdateReport, TrainError> {
        let episode_index = ctx.episodes_so_far;
        let mut env = (ctx.envs)()?;
        // Line 60: the true trajectory, with a snapshot of every state.
        let mut rng = rng_for(ctx.seed, Stream::Train, episode_index, 0, 0);
        let reset_seed = env_seed(ctx.seed, Stream::Train, episode_index);
        let episode = run_episode(
            env.as_mut(),
            self.policy.dense(),
            reset_seed,
            &mut rng,
            true,
        )?;
        let horizon = episode.len();
        let c = self.actions;
        let returns = episode.returns_to_go(self.gamma);

        // Lines 61–75: the rollout set H within the budget S_max.
        let mut update_rng = rng_for(ctx.seed, Stream::Update, episode_index, 0, 0);
        let mut order: Vec<usize> = (0..horizon).collect();
        update_rng.shuffle(&mut order);
        let mut rollout_set: Vec<(usize, StepSample, Vec<usize>)> = Vec::new();
        let mut budget_used = 0usize;
        let (mut proportion_sum, mut visited) = (0.0, 0usize);
        for &t in &order {
            visited += 1;
            let logits = &episode.logits[t * c..(t + 1) * c];
            let noise = &episode.noise[t];
            let sample = match self.variant {
                Variant::Arsm => {
                    let s = ArsmSample::from_noise(logits, c, noise)
                        .map_err(|e| TrainError::NonFinite(e.to_string()))?;
                    proportion_sum += s.pseudo_action_proportion();
                    StepSample::Arsm(s)
                }
                Variant::Ars => {
                    let reference = vec![update_rng.below(c)];
                    StepSample::Ars(
                        ArsSample::from_noise(logits, c, noise, reference)
                            .map_err(|e| TrainError::NonFinite(e.to_string()))?,
                    )
                }
            };
            let pseudo = sample.pseudo_actions();
            if budget_used + pseudo.len() > self.max_rollouts {
                break;
            }
            budget_used += pseudo.len();
            if !pseudo.is_empty() {
                rollout_set.push((t, sample, pseudo));
            }
        }

        // Lines 76–82: one rollout per (t, unique pseudo action), in parallel.
        let jobs: Vec<(usize, usize, usize)> = rollout_set
            .iter()
            .enumerate()
            .flat_map(|(h, (t, _, pseudo))| pseudo.iter().map(move |&a| (h, *t, a)))
            .collect();
        let net = self.policy.dense();
        let results: Vec<Result<(f64, u64), TrainError>> = jobs
            .par_iter()
            .map(|&(_, t, a)| {
                let mut rng = rng_for(ctx.seed, Stream::Rollout, episode_index, t as u64, a as u64);
                rollout_return(
                    ctx.envs,
                    &episode.snapshots[t],
                    a,
                    net,
                    self.gamma,
                    &mut rng,
                )
            })
            .collect();
        let mut pseudo_q: Vec<Vec<f64>> = rollout_set
            .iter()
            .map(|(_, _, p)| Vec::with_capacity(p.len()))
            .collect();
        let mut rollout_steps = 0u64;
        for (&(h, _, _), result) in jobs.iter().zip(results) {
            let (q, steps) = result?;
            pseudo_q[h].push(q);
            rollout_steps += steps;
        }

        // Line 85: d(−Σ g·φ)/dφ = −g on the rollout set, plus the entropy bonus.
        let mut d_logits = vec![0.0f64; horizon * c];
        for ((t, sample, _), q) in rollout_set.iter().zip(&pseudo_q) {
            let g = sample.gradient(returns[*t], q);
            for (d, gi) in d_logits[t * c..(t + 1) * c].iter_mut().zip(g) {
                *d = -gi;
            }
        }
        let (mut probs, mut log_probs) = (Vec::new(), Vec::new());
        let mut entropy_sum = 0.0;
        for t in 0..horizon {
            log_softmax_into(
                &episode.logits[t * c..(t + 1) * c],
                &mut probs,
                &mut log_probs,
            );
            // Loss −α·H: its derivative is −α·∂H/∂φ.
            entropy_sum += entropy_and_gradient(
                &probs,
                &log_probs,
                -self.entropy_coef,
                &mut d_logits[t * c..(t + 1) * c],
            );
        }
        self.policy.forward(&episode.obs, horizon);
        let d32: Vec<f32> = d_logits.iter().map(|&d| d as f32).collect();
        let gradient = self.policy.gradient(&d32)?;
        // The ARSM part of the logit gradient, before the entropy term: zero up to the
        // rounding of Q̂ sums when no pseudo action changes the return.
        let mut arsm_signal = 0.0f64;
        for ((t, _, _), q) in rollout_set.iter().zip(&pseudo_q) {
            for v in q {
                arsm_signal = arsm_signal.max((v - returns[*t]).abs());
            }
        }
        if episode_index < self.config.reinit_zero_gradient_episodes
            && arsm_signal <= 1e-9 * (1.0 + returns[0].abs())
        {
            // The authors' remedy for an initialisation that learns nothing: a new one.
            let mut rng = rng_for(ctx.seed, Stream::Init, episode_index + 1, 0, 0);
            self.policy = Learner::new(
                self.inputs,
                c,
                self.config.learning_rate,
                &self.config,
                &mut rng,
            )?;
        } else {
            self.policy.apply(gradient.clone());
        }

        let unique = jobs.len();
        Ok(UpdateReport {
            episodes: 1,
            env_steps: horizon as u64 + rollout_steps,
            train_return: episode.total_reward(),
            policy_gradient: gradient,
            entropy: entropy_sum / horizon as f64,
            scalars: vec![
                rollout_set.len() as f64,
                unique as f64,
                rollout_steps as f64,
                if self.variant == Variant::Arsm {
                    proportion_sum / visited.max(1) as f64
                } else {
                    f64::NAN
                },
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
    }

    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError> {
        self.policy.load("policy", ckpt)
    }
}
