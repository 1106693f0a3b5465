//! Gradient quality at fixed parameters — Ch. 3's central claim measured directly:
//! for the same states and the same action noise, how close does each estimator's
//! policy gradient come to the true one?
//!
//! At a fixed policy π_θ (and, for the estimators that use one, a fixed critic Q_ω):
//!
//! 1. **States**: N on-policy states s_i, every `spacing` steps of π's own episodes,
//!    each with an exact snapshot of the environment.
//! 2. **The true gradient**: Q^π(s_i, c) for every action c by `reference_rollouts`
//!    Monte Carlo rollouts from the snapshot (take c, then follow π; discounted
//!    returns to the episode's end or `horizon` steps), and the policy-gradient
//!    theorem in logit space, ∂/∂φ_ic E_{a~π}[Q^π(s_i, a)] = π_ic (Q^π(s_i, c) − V^π(s_i)).
//! 3. **Estimates**: `estimates` independent replicates; each draws Dirichlet noise ϖ_i
//!    per state (the true action a_i = argmin ln ϖ_i − φ_i, a draw from π), one return
//!    Ĝ_i of a_i by a rollout, and gives every estimator the same (ϖ_i, Ĝ_i):
//!    * REINFORCE: (e_a − π) Ĝ;
//!    * A2C: (e_a − π)(Ĝ − V_ω(s)), V_ω(s) = Σ_c π_c Q_ω(s, c) — the advantage with the
//!      critic's baseline;
//!    * CARSM (Alg. 6): the sparse ARSM gradient from the same ϖ, the true action
//!      scored by Ĝ and its pseudo actions by Q_ω;
//!    * CARSM (F = Q): every action scored by Q_ω;
//!    * ARSM-MC (Alg. 4): the true action by Ĝ, each unique pseudo action by one rollout
//!      of its own.
//! 4. **Errors** against the truth, in logit space (the N × C stacked vector) and in
//!    parameter space (mapped through ∂φ/∂θ): the mean cosine similarity, the relative
//!    mean squared error E‖ĝ − g‖²/‖g‖², split into the relative variance and the
//!    relative squared bias — for averages of m = 1, 2, 4, … replicates, against the
//!    environment steps such an average costs in training (one step per state for the
//!    estimators whose return comes with the trajectory; ARSM-MC adds its pseudo-action
//!    rollouts).
//!
//! Snapshots hold an environment's random generator too, so Q^π is that of the exact
//! state, generator included — the same state the estimators' rollouts start from (for
//! CartPole and Acrobot the dynamics have no noise at all).
//!
//! The reference's own Monte Carlo error is reported beside it (its relative squared
//! error, estimated from the rollouts' spread), so a reader sees what resolution the
//! comparison has.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use probrl_envs::{Env, Snapshot};
use probrl_estimators::Rng;
use probrl_estimators::arsm::ArsmSample;
use probrl_estimators::softmax;
use probrl_estimators::swap::DirichletNoise;

use crate::{ExperimentError, write_atomic};

/// A fixed categorical policy with one action dimension (K = 1), its critic and how
/// its actions reach the environment.
pub trait FixedPolicy {
    /// Categories C.
    fn categories(&self) -> usize;
    /// The discount γ the policy was trained with.
    fn gamma(&self) -> f64;
    /// The policy's logits φ(obs) (C values).
    fn logits(&mut self, obs: &[f64]) -> Result<Vec<f64>, ExperimentError>;
    /// The critic's Q_ω(obs, c) for each action c of `actions`.
    fn critic(&mut self, obs: &[f64], actions: &[usize]) -> Result<Vec<f64>, ExperimentError>;
    /// Steps `env` with action `a`: (reward, episode over).
    fn step(&self, env: &mut dyn Env, a: usize) -> Result<(f64, bool), ExperimentError>;
    /// Σ_i (∂φ_i/∂θ)ᵀ d_i for logit-space vectors `d` (`n × C`) at `n` observations.
    fn to_parameters(
        &mut self,
        obs: &[f64],
        n: usize,
        d: &[f64],
    ) -> Result<Vec<f64>, ExperimentError>;
}

/// The study's settings.
#[derive(Clone, Debug)]
pub struct StudyConfig {
    /// States N.
    pub states: usize,
    /// Policy steps between two recorded states.
    pub spacing: usize,
    /// Rollouts per (state, action) for the true Q^π.
    pub reference_rollouts: usize,
    /// Independent replicates of every estimator.
    pub estimates: usize,
    /// Discount γ (`None`: the run's).
    pub gamma: Option<f64>,
    /// The longest rollout (steps).
    pub horizon: usize,
    /// Seed of the states, the reference and the replicates.
    pub seed: u64,
}

impl Default for StudyConfig {
    fn default() -> Self {
        Self {
            states: 16,
            spacing: 7,
            reference_rollouts: 128,
            estimates: 64,
            gamma: None,
            horizon: 1000,
            seed: 0,
        }
    }
}

impl StudyConfig {
    fn check(&self) -> Result<(), ExperimentError> {
        let bad = |m: &str| Err(ExperimentError::Config(m.into()));
        if self.states == 0 || self.spacing == 0 || self.horizon == 0 {
            return bad("states, spacing and horizon must be at least 1");
        }
        if self.reference_rollouts < 2 || self.estimates < 2 {
            return bad("reference_rollouts and estimates must be at least 2");
        }
        if self.gamma.is_some_and(|g| !(g > 0.0 && g <= 1.0)) {
            return bad("gamma must be in (0, 1]");
        }
        Ok(())
    }
}

/// The estimators compared, in the report's order.
pub const ESTIMATORS: &[&str] = &["REINFORCE", "A2C", "CARSM", "CARSM (F = Q)", "ARSM-MC"];

/// One recorded state.
struct State {
    obs: Vec<f64>,
    snapshot: Snapshot,
    probs: Vec<f64>,
    logits: Vec<f64>,
}

/// Random streams of the study (counter-derived: every draw is fixed by its purpose
/// and indices, whatever the order of the work).
#[derive(Clone, Copy)]
enum Purpose {
    States = 1,
    Reference = 2,
    Noise = 3,
    TrueReturn = 4,
    PseudoReturn = 5,
}

fn rng(seed: u64, purpose: Purpose, a: u64, b: u64, c: u64) -> Rng {
    let mut h = seed ^ 0x5EED_0F9A_D1E7;
    for v in [purpose as u64, a, b, c] {
        h = (h ^ v).wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(29);
    }
    Rng::new(h)
}

fn sample(probs: &[f64], rng: &mut Rng) -> usize {
    probrl_estimators::categorical::sample_from_probs(probs, rng.uniform())
}

/// The discounted return of taking `first` at `snapshot` and following π after it,
/// and the environment steps it took.
fn rollout_return(
    env: &mut dyn Env,
    policy: &mut dyn FixedPolicy,
    snapshot: &Snapshot,
    first: usize,
    config: &StudyConfig,
    rng: &mut Rng,
) -> Result<(f64, usize), ExperimentError> {
    env.restore(snapshot)?;
    let (mut ret, mut discount, mut action) = (0.0, 1.0, first);
    for step in 1..=config.horizon {
        let (reward, over) = policy.step(env, action)?;
        ret += discount * reward;
        discount *= config.gamma.unwrap_or_else(|| policy.gamma());
        if over || step == config.horizon {
            return Ok((ret, step));
        }
        let logits = policy.logits(env.observation())?;
        action = sample(&softmax(&logits), rng);
    }
    unreachable!("the loop returns at the horizon")
}

/// N states of π's own episodes, `spacing` steps apart.
fn collect_states(
    env: &mut dyn Env,
    policy: &mut dyn FixedPolicy,
    config: &StudyConfig,
) -> Result<Vec<State>, ExperimentError> {
    let mut rng = rng(config.seed, Purpose::States, 0, 0, 0);
    let mut episode = 0u64;
    env.reset(Some(config.seed.wrapping_add(episode)))?;
    let mut states = Vec::with_capacity(config.states);
    let mut since = 0;
    while states.len() < config.states {
        let obs = env.observation().to_vec();
        let logits = policy.logits(&obs)?;
        let probs = softmax(&logits);
        since += 1;
        if since == config.spacing {
            since = 0;
            states.push(State {
                snapshot: env.snapshot(),
                obs,
                probs: probs.clone(),
                logits,
            });
        }
        let (_, over) = policy.step(env, sample(&probs, &mut rng))?;
        if over {
            episode += 1;
            env.reset(Some(config.seed.wrapping_add(episode)))?;
        }
    }
    Ok(states)
}

/// Per state, one value per action.
type PerState = Vec<Vec<f64>>;

/// Per estimator, its replicates (each an N × C logit gradient).
pub type Replicates = Vec<Vec<Vec<f64>>>;

/// Q^π(s_i, c) by Monte Carlo for every state and action: (means, standard errors).
/// Adds the rollouts' environment steps to `steps`.
fn reference_values(
    env: &mut dyn Env,
    policy: &mut dyn FixedPolicy,
    states: &[State],
    config: &StudyConfig,
    steps: &mut u64,
) -> Result<(PerState, PerState), ExperimentError> {
    let c = policy.categories();
    let (mut means, mut errors) = (Vec::new(), Vec::new());
    for (i, s) in states.iter().enumerate() {
        let (mut m, mut e) = (vec![0.0; c], vec![0.0; c]);
        for a in 0..c {
            let returns: Vec<f64> = (0..config.reference_rollouts)
                .map(|r| {
                    let mut rng = rng(
                        config.seed,
                        Purpose::Reference,
                        i as u64,
                        a as u64,
                        r as u64,
                    );
                    let (ret, used) =
                        rollout_return(env, policy, &s.snapshot, a, config, &mut rng)?;
                    *steps += used as u64;
                    Ok::<f64, ExperimentError>(ret)
                })
                .collect::<Result<_, _>>()?;
            let (mean, sd) = crate::mean_std(&returns);
            m[a] = mean;
            e[a] = sd / (returns.len() as f64).sqrt();
        }
        means.push(m);
        errors.push(e);
    }
    Ok((means, errors))
}

/// The logit-space policy gradient of E_{a~π}[Q(s, a)]: π_c (Q_c − Σ π Q).
pub fn true_logit_gradient(probs: &[f64], q: &[f64]) -> Vec<f64> {
    let v: f64 = probs.iter().zip(q).map(|(p, q)| p * q).sum();
    probs.iter().zip(q).map(|(p, q)| p * (q - v)).collect()
}

/// ∇_φ log π(a) · weight = (e_a − π) · weight.
fn score_gradient(probs: &[f64], a: usize, weight: f64) -> Vec<f64> {
    probs
        .iter()
        .enumerate()
        .map(|(c, &p)| (f64::from(u8::from(c == a)) - p) * weight)
        .collect()
}

/// How far a set of estimates lies from the truth.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ErrorStats {
    /// Mean cosine similarity of an estimate and the truth.
    pub cosine: f64,
    /// E‖ĝ − g‖² / ‖g‖².
    pub relative_mse: f64,
    /// E‖ĝ − E ĝ‖² / ‖g‖² (the sample mean standing in for E ĝ).
    pub relative_variance: f64,
    /// ‖E ĝ − g‖² / ‖g‖², less the part the estimates' own spread explains (the
    /// variance of their mean), so an unbiased estimator reads ≈ 0.
    pub relative_bias2: f64,
}

impl ErrorStats {
    /// The error statistics of `estimates` (each as long as `truth`).
    pub fn of(estimates: &[Vec<f64>], truth: &[f64]) -> Self {
        let n = estimates.len() as f64;
        let norm2: f64 = truth
            .iter()
            .map(|g| g * g)
            .sum::<f64>()
            .max(f64::MIN_POSITIVE);
        let dim = truth.len();
        let mut mean = vec![0.0; dim];
        for e in estimates {
            for (m, v) in mean.iter_mut().zip(e) {
                *m += v / n;
            }
        }
        let sq = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>();
        let mse = estimates.iter().map(|e| sq(e, truth)).sum::<f64>() / n;
        let spread = estimates.iter().map(|e| sq(e, &mean)).sum::<f64>() / (n - 1.0).max(1.0);
        let cosine = estimates
            .iter()
            .map(|e| {
                let dot: f64 = e.iter().zip(truth).map(|(a, b)| a * b).sum();
                let en: f64 = e.iter().map(|a| a * a).sum::<f64>().sqrt();
                if en > 0.0 {
                    dot / (en * norm2.sqrt())
                } else {
                    0.0
                }
            })
            .sum::<f64>()
            / n;
        Self {
            cosine,
            relative_mse: mse / norm2,
            relative_variance: spread / norm2,
            relative_bias2: (sq(&mean, truth) - spread / n) / norm2,
        }
    }
}

/// One estimator's errors for averages of `m` replicates.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Point {
    /// Estimator.
    pub estimator: String,
    /// Replicates averaged per estimate.
    pub averaged: usize,
    /// Environment steps one such estimate costs in training (all N states).
    pub env_steps: f64,
    /// Errors in logit space (N × C).
    pub logits: ErrorStats,
    /// Errors in parameter space.
    pub parameters: ErrorStats,
}

/// What a study found.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Study {
    /// States N.
    pub states: usize,
    /// Categories C.
    pub categories: usize,
    /// The reference's own relative squared error in logit space (its Monte Carlo
    /// error): the floor below which no estimator's error can be read.
    pub reference_noise: f64,
    /// ‖true logit gradient‖.
    pub true_norm: f64,
    /// The mean over the states of the policy's largest action probability (near 1:
    /// a saturated policy, whose true gradient vanishes).
    pub mean_max_prob: f64,
    /// Every estimator at every averaging level.
    pub points: Vec<Point>,
    /// Environment steps the study itself took.
    pub study_env_steps: u64,
}

/// The estimators' logit gradients for one replicate `r` (one vector of N·C per
/// estimator, in [`ESTIMATORS`]' order) and each one's training cost in steps.
fn replicate(
    env: &mut dyn Env,
    policy: &mut dyn FixedPolicy,
    states: &[State],
    critic: &[Vec<f64>],
    config: &StudyConfig,
    r: u64,
    steps: &mut u64,
) -> Result<(Vec<Vec<f64>>, Vec<f64>), ExperimentError> {
    let c = policy.categories();
    let mut out = vec![Vec::with_capacity(states.len() * c); ESTIMATORS.len()];
    let mut cost = vec![0.0; ESTIMATORS.len()];
    for (i, s) in states.iter().enumerate() {
        let mut noise_rng = rng(config.seed, Purpose::Noise, i as u64, r, 0);
        let exps: Vec<f64> = (0..c).map(|_| noise_rng.exponential()).collect();
        let noise = DirichletNoise::from_exponentials(&exps, c);
        let arsm = ArsmSample::from_noise(&s.logits, c, &noise)?;
        let a = arsm.actions().true_action()[0];
        let mut ret_rng = rng(config.seed, Purpose::TrueReturn, i as u64, r, 0);
        let (ret, used) = rollout_return(env, policy, &s.snapshot, a, config, &mut ret_rng)?;
        *steps += used as u64;
        let q = &critic[i];
        let v: f64 = s.probs.iter().zip(q).map(|(p, q)| p * q).sum();
        let pseudo: Vec<usize> = arsm.actions().pseudo_actions().map(|p| p[0]).collect();
        let critic_pseudo: Vec<f64> = pseudo.iter().map(|&p| q[p]).collect();
        let mut mc_pseudo = Vec::with_capacity(pseudo.len());
        let mut mc_steps = 0usize;
        for (j, &p) in pseudo.iter().enumerate() {
            let mut prng = rng(config.seed, Purpose::PseudoReturn, i as u64, r, j as u64);
            let (g, used) = rollout_return(env, policy, &s.snapshot, p, config, &mut prng)?;
            mc_pseudo.push(g);
            mc_steps += used;
        }
        *steps += mc_steps as u64;
        out[0].extend(score_gradient(&s.probs, a, ret));
        out[1].extend(score_gradient(&s.probs, a, ret - v));
        out[2].extend(arsm.sparse_gradient(ret, &critic_pseudo)?);
        out[3].extend(arsm.sparse_gradient(q[a], &critic_pseudo)?);
        out[4].extend(arsm.sparse_gradient(ret, &mc_pseudo)?);
        for c in &mut cost[..4] {
            *c += 1.0;
        }
        cost[4] += 1.0 + mc_steps as f64;
    }
    Ok((out, cost))
}

/// The true gradient at a fixed policy: its states, Q^π there and the logit gradient.
pub struct Reference {
    states: Vec<State>,
    /// Q^π(s_i, c) by Monte Carlo, per state.
    pub q: Vec<Vec<f64>>,
    /// Their standard errors.
    pub q_se: Vec<Vec<f64>>,
    /// π(·|s_i), per state.
    pub probs: Vec<Vec<f64>>,
    /// The observations s_i.
    pub obs: Vec<Vec<f64>>,
    /// The true logit gradient, N × C.
    pub truth: Vec<f64>,
    /// Environment steps taken.
    pub env_steps: u64,
}

/// The states and the true gradient at them (steps 1 and 2 of the module docs).
pub fn reference(
    env: &mut dyn Env,
    policy: &mut dyn FixedPolicy,
    config: &StudyConfig,
) -> Result<Reference, ExperimentError> {
    config.check()?;
    let states = collect_states(env, policy, config)?;
    let mut env_steps = (states.len() * config.spacing) as u64;
    let (q, q_se) = reference_values(env, policy, &states, config, &mut env_steps)?;
    let truth: Vec<f64> = states
        .iter()
        .zip(&q)
        .flat_map(|(s, q)| true_logit_gradient(&s.probs, q))
        .collect();
    Ok(Reference {
        probs: states.iter().map(|s| s.probs.clone()).collect(),
        obs: states.iter().map(|s| s.obs.clone()).collect(),
        states,
        q,
        q_se,
        truth,
        env_steps,
    })
}

/// Every estimator's `config.estimates` replicates at the reference's states (in
/// [`ESTIMATORS`]' order), each one's mean training cost in steps, and the steps the
/// replicates' rollouts took.
pub fn replicates(
    env: &mut dyn Env,
    policy: &mut dyn FixedPolicy,
    reference: &Reference,
    config: &StudyConfig,
) -> Result<(Replicates, Vec<f64>, u64), ExperimentError> {
    let c = policy.categories();
    let critic: Vec<Vec<f64>> = reference
        .states
        .iter()
        .map(|s| policy.critic(&s.obs, &(0..c).collect::<Vec<_>>()))
        .collect::<Result<_, _>>()?;
    let mut per_estimator: Vec<Vec<Vec<f64>>> = vec![Vec::new(); ESTIMATORS.len()];
    let mut costs = vec![0.0; ESTIMATORS.len()];
    let mut steps = 0u64;
    for r in 0..config.estimates as u64 {
        let (estimates, cost) = replicate(
            env,
            policy,
            &reference.states,
            &critic,
            config,
            r,
            &mut steps,
        )?;
        for (k, e) in estimates.into_iter().enumerate() {
            per_estimator[k].push(e);
            costs[k] += cost[k] / config.estimates as f64;
        }
    }
    Ok((per_estimator, costs, steps))
}

/// The study at a fixed `policy` on `env` (see the module docs).
pub fn study(
    env: &mut dyn Env,
    policy: &mut dyn FixedPolicy,
    config: &StudyConfig,
) -> Result<Study, ExperimentError> {
    let c = policy.categories();
    let found = reference(env, policy, config)?;
    let (states, q_se, truth) = (&found.states, &found.q_se, &found.truth);
    let mut study_env_steps = found.env_steps;
    // Var(π_c (Q̂_c − Σ π Q̂)) per component from the standard errors (the Q̂ independent).
    let truth_norm2: f64 = truth
        .iter()
        .map(|g| g * g)
        .sum::<f64>()
        .max(f64::MIN_POSITIVE);
    let reference_noise = states
        .iter()
        .zip(q_se)
        .map(|(s, se)| {
            (0..c)
                .map(|k| {
                    (0..c)
                        .map(|j| {
                            let w = s.probs[k] * (f64::from(u8::from(j == k)) - s.probs[j]);
                            (w * se[j]).powi(2)
                        })
                        .sum::<f64>()
                })
                .sum::<f64>()
        })
        .sum::<f64>()
        / truth_norm2;
    let (per_estimator, costs, rollout_steps) = replicates(env, policy, &found, config)?;
    study_env_steps += rollout_steps;
    let obs: Vec<f64> = states.iter().flat_map(|s| s.obs.iter().copied()).collect();
    let n = states.len();
    let truth_params = policy.to_parameters(&obs, n, truth)?;
    let mut points = Vec::new();
    for (k, name) in ESTIMATORS.iter().enumerate() {
        let mut m = 1;
        while m <= config.estimates / 2 || m == 1 {
            let averaged: Vec<Vec<f64>> = per_estimator[k]
                .chunks_exact(m)
                .map(|group| {
                    let mut mean = vec![0.0; truth.len()];
                    for e in group {
                        for (a, v) in mean.iter_mut().zip(e) {
                            *a += v / m as f64;
                        }
                    }
                    mean
                })
                .collect();
            let params: Vec<Vec<f64>> = averaged
                .iter()
                .map(|e| policy.to_parameters(&obs, n, e))
                .collect::<Result<_, _>>()?;
            points.push(Point {
                estimator: (*name).into(),
                averaged: m,
                env_steps: costs[k] * m as f64,
                logits: ErrorStats::of(&averaged, truth),
                parameters: ErrorStats::of(&params, &truth_params),
            });
            m *= 2;
        }
    }
    Ok(Study {
        states: n,
        categories: c,
        reference_noise,
        true_norm: truth_norm2.sqrt(),
        mean_max_prob: found
            .probs
            .iter()
            .map(|p| p.iter().copied().fold(0.0, f64::max))
            .sum::<f64>()
            / n as f64,
        points,
        study_env_steps,
    })
}

/// A CARSM agent as a [`FixedPolicy`] (one action dimension).
pub struct CarsmPolicy {
    agent: probrl_agents::carsm::Carsm,
    action: Vec<f64>,
    gamma: f64,
}

impl CarsmPolicy {
    /// The policy and critic of the CARSM run in `dir` (its latest good checkpoint).
    pub fn load(dir: &Path) -> Result<(Self, String), ExperimentError> {
        use probrl_agents::algo_config;
        use probrl_agents::carsm::{Carsm, CarsmConfig};
        use probrl_agents::episodic::EnvShape;
        use probrl_run::run_dir::CONFIG;
        let read = |name: &str| {
            std::fs::read_to_string(dir.join(name)).map_err(|source| ExperimentError::Io {
                path: dir.join(name).display().to_string(),
                source,
            })
        };
        let run: serde_json::Value = serde_json::from_str(&read("run.json")?)
            .map_err(|e| ExperimentError::Config(format!("{}: run.json: {e}", dir.display())))?;
        let algo = run["algo"].as_str().unwrap_or_default();
        if algo != "carsm" {
            return Err(ExperimentError::Config(format!(
                "{}: pg-gradient studies CARSM runs (policy and critic), not `{algo}`",
                dir.display()
            )));
        }
        let env_id = run["env"]
            .as_str()
            .ok_or_else(|| {
                ExperimentError::Config(format!("{}: run.json names no env", dir.display()))
            })?
            .to_string();
        let config: CarsmConfig = algo_config::parse(&read(CONFIG)?, &[])?;
        let env = probrl_envs::registry::make(&env_id)?;
        let shape = EnvShape {
            obs_dim: env.observation_space().flat_dim(),
            action_space: env.action_space().clone(),
        };
        let mut agent = Carsm::new(&config, &shape, 0)?;
        let (ckpt, _) =
            probrl_run::Checkpoint::load_latest(&dir.join(probrl_run::run_dir::CHECKPOINT))?;
        probrl_agents::checkpoint::load(&mut agent, "", &ckpt)?;
        if agent.grid().dims != 1 {
            return Err(ExperimentError::Config(format!(
                "{}: the true gradient enumerates every action: one action dimension (K = 1) \
                 only, this run has K = {}",
                dir.display(),
                agent.grid().dims
            )));
        }
        Ok((
            Self {
                agent,
                action: vec![0.0],
                gamma: config.gamma,
            },
            env_id,
        ))
    }
}

impl FixedPolicy for CarsmPolicy {
    fn categories(&self) -> usize {
        self.agent.grid().categories
    }

    fn gamma(&self) -> f64 {
        self.gamma
    }

    fn logits(&mut self, obs: &[f64]) -> Result<Vec<f64>, ExperimentError> {
        Ok(self.agent.logits(obs)?)
    }

    fn critic(&mut self, obs: &[f64], actions: &[usize]) -> Result<Vec<f64>, ExperimentError> {
        let bins: Vec<Vec<usize>> = actions.iter().map(|&a| vec![a]).collect();
        Ok(self.agent.critic_values(obs, &bins))
    }

    fn step(&self, env: &mut dyn Env, a: usize) -> Result<(f64, bool), ExperimentError> {
        let grid = self.agent.grid();
        let t = if grid.values.is_some() {
            let mut action = self.action.clone();
            grid.to_env(&[a], &mut action);
            env.step(probrl_envs::Action::Continuous(&action))?
        } else {
            env.step(probrl_envs::Action::Discrete(a))?
        };
        Ok((t.reward, t.terminated || t.truncated))
    }

    fn to_parameters(
        &mut self,
        obs: &[f64],
        n: usize,
        d: &[f64],
    ) -> Result<Vec<f64>, ExperimentError> {
        Ok(self.agent.logit_to_parameter_gradient(obs, n, d)?)
    }
}

/// `probrl pg-gradient RUN_DIR`: the study at the run's latest checkpoint, its
/// `pg-gradient.json` and `pg-gradient.md` in `out`; returns the markdown's path.
pub fn study_run(
    dir: &Path,
    config: &StudyConfig,
    out: &Path,
) -> Result<(PathBuf, Study), ExperimentError> {
    let (mut policy, env_id) = CarsmPolicy::load(dir)?;
    let mut env = probrl_envs::registry::make(&env_id)?;
    let found = study(env.as_mut(), &mut policy, config)?;
    std::fs::create_dir_all(out).map_err(|source| ExperimentError::Io {
        path: out.display().to_string(),
        source,
    })?;
    let json = serde_json::to_string_pretty(&found).expect("serialisable");
    write_atomic(&out.join("pg-gradient.json"), json.as_bytes())?;
    let mut md = format!(
        "# Policy-gradient quality at a fixed policy: {env_id}\n\nRun `{}`, its latest \
         checkpoint. {}\n\n",
        dir.display(),
        settings_text(config)
    );
    md.push_str(&table(&found));
    let path = out.join("pg-gradient.md");
    write_atomic(&path, md.as_bytes())?;
    Ok((path, found))
}

/// The study's settings in words.
pub fn settings_text(config: &StudyConfig) -> String {
    format!(
        "N = {} states ({} policy steps apart), the true gradient from {} rollouts per \
         (state, action), {} replicates per estimator, γ = {}, rollouts of at most {} steps, \
         seed {}.",
        config.states,
        config.spacing,
        config.reference_rollouts,
        config.estimates,
        config
            .gamma
            .map_or("the run's".to_string(), |g| g.to_string()),
        config.horizon,
        config.seed
    )
}

/// The study's table (single replicates and the largest average).
pub fn table(found: &Study) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "True logit gradient ‖g‖ = {:.3e}; the policy's largest action probability, mean \
         over the states, {:.4}; the reference's own relative squared error {:.4} (errors \
         below it cannot be told apart).\n",
        found.true_norm, found.mean_max_prob, found.reference_noise
    );
    if found.true_norm <= 1e-8 {
        let _ = writeln!(
            s,
            "The true gradient vanishes at these states (Q^π is the same for every action: \
             every rollout reaches the time limit), so no estimator's error relative to it is \
             defined.\n"
        );
        return s;
    }
    let _ = writeln!(
        s,
        "| estimator | averaged | env steps per estimate | cosine (logits) | rel. MSE (logits) | rel. variance | rel. bias² | cosine (θ) | rel. MSE (θ) |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for p in &found.points {
        let _ = writeln!(
            s,
            "| {} | {} | {:.0} | {:.3} | {:.3} | {:.3} | {:+.3} | {:.3} | {:.3} |",
            p.estimator,
            p.averaged,
            p.env_steps,
            p.logits.cosine,
            p.logits.relative_mse,
            p.logits.relative_variance,
            p.logits.relative_bias2,
            p.parameters.cosine,
            p.parameters.relative_mse
        );
    }
    s
}

/// The reproduce target's tasks: (title, environment, overrides).
const TASKS: &[(&str, &str, &[&str])] = &[
    ("CartPole-v1", "CartPole-v1", &[]),
    ("Acrobot-v1", "Acrobot-v1", &[]),
    (
        "CartPoleContinuous-v0, C = 101",
        "CartPoleContinuous-v0",
        &["categories=101"],
    ),
];

/// The CARSM updates (of T = 2,048 steps) after which the policy is studied: the part
/// of training where it still learns — with the authors' target update CARSM solves
/// CartPole in ~25 updates, and a saturated policy's true gradient vanishes
/// (π_c(1 − π_c) → 0), which leaves every relative error without meaning.
const CHECKPOINT_UPDATES: [u64; 5] = [2, 4, 8, 16, 32];

/// The checkpoint whose cost curve the report draws (8 updates).
const COST_CHECKPOINT: usize = 2;

/// One task's study at one checkpoint.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct CheckpointStudy {
    /// The task.
    pub task: String,
    /// Environment steps trained.
    pub trained_steps: u64,
    /// The run's mean return of its last 100 training episodes there.
    pub train_return_100: f64,
    /// The study.
    pub study: Study,
}

/// What `pg-gradient.json` holds: every checkpoint's study and the seconds they took.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Results {
    /// Wall seconds of the training runs and studies together.
    pub seconds: f64,
    /// The studies, task by task, checkpoint by checkpoint.
    pub studies: Vec<CheckpointStudy>,
}

/// The results file of `probrl reproduce pg-gradient`.
pub const RESULTS: &str = "pg-gradient.json";

/// `probrl reproduce pg-gradient`: CARSM trained on each task (seed 0, its config's
/// settings), the study at checkpoints along training; writes `report.md`, the
/// figures and [`RESULTS`] to `out`. With `report_only`, the report and figures are
/// written again from an existing [`RESULTS`] file, nothing is run.
pub fn reproduce(
    budget: crate::fig23::Budget,
    config: &StudyConfig,
    out: &Path,
    quiet: bool,
    report_only: bool,
) -> Result<(PathBuf, Vec<CheckpointStudy>), ExperimentError> {
    let results = if report_only {
        let path = out.join(RESULTS);
        let text = std::fs::read_to_string(&path).map_err(|source| ExperimentError::Io {
            path: path.display().to_string(),
            source,
        })?;
        serde_json::from_str(&text)
            .map_err(|e| ExperimentError::Config(format!("{}: {e}", path.display())))?
    } else {
        run_studies(budget, config, out, quiet)?
    };
    let path = write_report(budget, config, &results, out)?;
    Ok((path, results.studies))
}

/// Trains and studies every task (see [`reproduce`]), writing [`RESULTS`].
fn run_studies(
    budget: crate::fig23::Budget,
    config: &StudyConfig,
    out: &Path,
    quiet: bool,
) -> Result<Results, ExperimentError> {
    use probrl_agents::Progress;
    use probrl_agents::registry::{RunRequest, run};
    // The paper budget: more states, rollouts and replicates at the same checkpoints.
    let config = &if budget == crate::fig23::Budget::Quick {
        config.clone()
    } else {
        StudyConfig {
            states: 64,
            reference_rollouts: 512,
            estimates: 256,
            ..config.clone()
        }
    };
    let started = std::time::Instant::now();
    let mut found = Vec::new();
    for &(title, env, extra) in TASKS {
        let steps = CHECKPOINT_UPDATES[CHECKPOINT_UPDATES.len() - 1] * 2048;
        let dir = out
            .join("runs")
            .join(format!("carsm-{}", title.replace([',', ' ', '='], "")));
        crate::remove_run_dir(&dir)?;
        let mut overrides: Vec<String> = crate::ch3::COMMON.iter().map(|s| s.to_string()).collect();
        overrides.extend(extra.iter().map(|s| s.to_string()));
        overrides.push("episodes=0".into());
        overrides.push(format!("total_steps={steps}"));
        for (k, &updates) in CHECKPOINT_UPDATES.iter().enumerate() {
            let until = updates * 2048;
            run(&RunRequest {
                algo: "carsm".into(),
                env_id: env.into(),
                config_text: None,
                overrides: overrides.clone(),
                seed: 0,
                out: dir.clone(),
                max_wall_secs: None,
                total_steps: Some(until),
                episodes: None,
                stop_when_solved: false,
                resume: k > 0,
                progress: if quiet {
                    Progress::Quiet
                } else {
                    Progress::Auto
                },
                device: "cpu".into(),
                video_every: None,
            })
            .map_err(|e| ExperimentError::Config(format!("CARSM on {title}: {e}")))?;
            let metrics = crate::fig23::RunMetrics::load(&dir)?;
            let train_return_100 = metrics
                .column("charts/train_return_100")
                .and_then(|c| c.last().copied())
                .unwrap_or(f64::NAN);
            let (mut policy, _) = CarsmPolicy::load(&dir)?;
            let mut environment = probrl_envs::registry::make(env)?;
            let study = study(environment.as_mut(), &mut policy, config)?;
            if !quiet {
                eprintln!("pg-gradient: {title} after {until} steps studied");
            }
            found.push(CheckpointStudy {
                task: title.into(),
                trained_steps: until,
                train_return_100,
                study,
            });
        }
    }
    // The training runs' checkpoints and buffers are not results: only the studies stay.
    crate::remove_run_dir(&out.join("runs"))?;
    std::fs::create_dir_all(out).map_err(|source| ExperimentError::Io {
        path: out.display().to_string(),
        source,
    })?;
    let results = Results {
        seconds: started.elapsed().as_secs_f64(),
        studies: found,
    };
    let json = serde_json::to_string_pretty(&results).expect("serialisable");
    write_atomic(&out.join(RESULTS), json.as_bytes())?;
    Ok(results)
}

/// The report and figures of `results` in `out`; returns the report's path.
fn write_report(
    budget: crate::fig23::Budget,
    config: &StudyConfig,
    results: &Results,
    out: &Path,
) -> Result<PathBuf, ExperimentError> {
    use crate::plot::{self, Panel, Series};
    let found = &results.studies;
    // Figure 1: single-replicate relative MSE along training; figure 2: at one
    // checkpoint, relative MSE against the environment steps an averaged estimate costs.
    let mut along = Vec::new();
    let mut cost = Vec::new();
    for &(title, ..) in TASKS {
        let rows: Vec<&CheckpointStudy> = found.iter().filter(|f| f.task == title).collect();
        let series_of = |name: &str, pick: &dyn Fn(&CheckpointStudy) -> Vec<(f64, f64)>| Series {
            label: name.to_string(),
            points: rows.iter().flat_map(|r| pick(r)).collect(),
            band: Vec::new(),
        };
        along.push(Panel {
            title: title.into(),
            y_label: "relative MSE of one estimate (logits)".into(),
            x_label: "training steps of the policy".into(),
            log_y: true,
            series: ESTIMATORS
                .iter()
                .map(|&name| {
                    series_of(name, &|r: &CheckpointStudy| {
                        r.study
                            .points
                            .iter()
                            .filter(|p| p.estimator == name && p.averaged == 1)
                            .map(|p| (r.trained_steps as f64, p.logits.relative_mse))
                            .collect()
                    })
                })
                .collect(),
            ..Panel::default()
        });
        let last = rows[COST_CHECKPOINT.min(rows.len() - 1)];
        cost.push(Panel {
            title: format!("{title}, after {} steps", last.trained_steps),
            y_label: "relative MSE (logits)".into(),
            x_label: "environment steps per estimate (training cost)".into(),
            log_y: true,
            log_x: true,
            series: ESTIMATORS
                .iter()
                .map(|&name| Series {
                    label: name.to_string(),
                    points: last
                        .study
                        .points
                        .iter()
                        .filter(|p| p.estimator == name)
                        .map(|p| (p.env_steps, p.logits.relative_mse))
                        .collect(),
                    band: Vec::new(),
                })
                .collect(),
            ..Panel::default()
        });
    }
    plot::draw_grid(&out.join("along-training.png"), 1, TASKS.len(), &along)?;
    plot::draw_grid(&out.join("cost.png"), 1, TASKS.len(), &cost)?;
    let report = report(budget, config, found, results.seconds);
    let path = out.join("report.md");
    write_atomic(&path, report.as_bytes())?;
    Ok(path)
}

fn report(
    budget: crate::fig23::Budget,
    config: &StudyConfig,
    found: &[CheckpointStudy],
    total: f64,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Policy-gradient quality at fixed parameters (Ch. 3)\n");
    let _ = writeln!(
        s,
        "Produced by `probrl reproduce pg-gradient --budget {}` in {total:.0} s. CARSM is \
         trained (seed 0, its configs' settings) on each task; after 2, 4, 8, 16 and 32 \
         updates (4,096 to 65,536 steps: where the policy still learns; a saturated policy's \
         true gradient vanishes), every estimator's logit gradient is compared with the true \
         policy gradient at the same states for the same action noise and returns (see \
         `crates/experiments/src/pg_gradient.rs`). {}\n",
        budget.name(),
        settings_text(config)
    );
    let _ = writeln!(
        s,
        "Estimators: REINFORCE (e_a − π)Ĝ; A2C (e_a − π)(Ĝ − V_ω), V_ω from CARSM's critic; \
         CARSM (Alg. 6: the true action scored by Ĝ, pseudo actions by Q_ω); CARSM (F = Q); \
         ARSM-MC (pseudo actions scored by one rollout each). RELAX needs its own trained \
         control variate and is not in this study. \"env steps per estimate\" counts what the \
         estimate costs in training: one step per state for the estimators whose return comes \
         with the trajectory, plus the pseudo-action rollouts for ARSM-MC.\n"
    );
    let _ = writeln!(s, "![along-training.png](along-training.png)\n");
    let _ = writeln!(s, "![cost.png](cost.png)\n");
    for f in found {
        let _ = writeln!(
            s,
            "## {} after {} steps (train return, last 100 episodes: {:.1})\n",
            f.task, f.trained_steps, f.train_return_100
        );
        s.push_str(&table(&f.study));
        let _ = writeln!(s);
    }
    let _ = writeln!(s, "## Summary: relative MSE of one estimate (logits)\n");
    let _ = writeln!(
        s,
        "A zero vector scores 1.0; \"–\" where the true gradient vanishes at the states \
         (every rollout reaches the time limit whichever action is taken, so Q^π is equal \
         across actions and relative errors are undefined).\n"
    );
    let _ = writeln!(
        s,
        "| task | updates | ‖g‖ | reference noise | {} |",
        ESTIMATORS.join(" | ")
    );
    let _ = writeln!(
        s,
        "|---|---:|---:|---:|{}",
        "---:|".repeat(ESTIMATORS.len())
    );
    for f in found {
        let cells: Vec<String> = ESTIMATORS
            .iter()
            .map(|&name| match single(f, name) {
                Some(v) if resolved(f) => format!("{v:.3}"),
                _ => "–".into(),
            })
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {:.2e} | {:.3} | {} |",
            f.task,
            f.trained_steps / 2048,
            f.study.true_norm,
            f.study.reference_noise,
            cells.join(" | ")
        );
    }
    let _ = writeln!(s, "\n## Fair reading\n");
    let pairs = [
        ("CARSM", "A2C"),
        ("CARSM", "REINFORCE"),
        ("A2C", "REINFORCE"),
        ("ARSM-MC", "CARSM"),
    ];
    for &(title, ..) in TASKS {
        let rows: Vec<&CheckpointStudy> = found
            .iter()
            .filter(|f| f.task == title && resolved(f))
            .collect();
        let total = found.iter().filter(|f| f.task == title).count();
        let comparisons: Vec<String> = pairs
            .iter()
            .map(|&(a, b)| {
                let lower = rows
                    .iter()
                    .filter(|f| matches!((single(f, a), single(f, b)), (Some(x), Some(y)) if x < y))
                    .count();
                format!("{a} below {b} at {lower}")
            })
            .collect();
        let _ = writeln!(
            s,
            "- {title} ({} of {total} checkpoints with a non-vanishing true gradient): at equal \
             samples {}.",
            rows.len(),
            comparisons.join(", ")
        );
    }
    let ratios: Vec<f64> = found
        .iter()
        .filter(|f| resolved(f))
        .filter_map(|f| {
            let cost = |name: &str| {
                f.study
                    .points
                    .iter()
                    .find(|p| p.estimator == name && p.averaged == 1)
                    .map(|p| p.env_steps)
            };
            Some(cost("ARSM-MC")? / cost("CARSM")?)
        })
        .collect();
    let (low, high) = ratios.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &r| {
        (lo.min(r), hi.max(r))
    });
    let _ = writeln!(
        s,
        "\nCARSM (F = Q) often has the smallest error but mostly as bias: its estimates shrink \
         towards zero where the critic is flat across actions (relative bias² near its MSE, \
         MSE near the zero vector's 1.0). At equal environment steps ARSM-MC's single \
         estimate costs {low:.0}–{high:.0}× CARSM's here (its pseudo-action rollouts; the cost \
         figure), so it would be compared with averages of that many of theirs. The study's \
         resolution is the reference's own error (its column); one seed per task, so the \
         checkpoints along one run stand in for a seed spread."
    );
    s
}

/// The single-replicate relative MSE (logits) of `name` at `f`.
fn single(f: &CheckpointStudy, name: &str) -> Option<f64> {
    f.study
        .points
        .iter()
        .find(|p| p.estimator == name && p.averaged == 1)
        .map(|p| p.logits.relative_mse)
}

/// Whether the true gradient at `f`'s states is non-vanishing (relative errors defined).
fn resolved(f: &CheckpointStudy) -> bool {
    f.study.true_norm > 1e-8
}

#[cfg(test)]
mod tests {
    use super::*;
    use probrl_envs::{Action, EnvError, Info, Space, Transition};

    /// Two states, three actions: reward R[s][a]; the episode ends with probability
    /// END[s][a], else it moves to state (s + a) mod 2. Its generator is not part of a
    /// snapshot, so rollouts from one snapshot see fresh dynamics noise and Q^π is the
    /// textbook one that enumeration gives. (probrl's environments snapshot their
    /// generator: Q^π is then that of the exact state, generator included — the same
    /// for the reference and for the estimators.)
    struct Chain {
        state: usize,
        obs: Vec<f64>,
        rng: Rng,
        info: Info,
        obs_space: Space,
        action_space: Space,
    }

    const R: [[f64; 3]; 2] = [[1.0, 0.0, 2.0], [-1.0, 3.0, 0.5]];
    const END: [[f64; 3]; 2] = [[0.3, 0.2, 0.5], [0.4, 0.25, 0.35]];
    const GAMMA: f64 = 0.9;

    impl Chain {
        fn new() -> Self {
            Self {
                state: 0,
                obs: vec![1.0, 0.0],
                rng: Rng::new(1),
                info: Info::default(),
                obs_space: Space::uniform_box(0.0, 1.0, 2),
                action_space: Space::Discrete { n: 3 },
            }
        }
        fn set(&mut self, s: usize) {
            self.state = s;
            self.obs = vec![f64::from(u8::from(s == 0)), f64::from(u8::from(s == 1))];
        }
    }

    impl Env for Chain {
        fn observation_space(&self) -> &Space {
            &self.obs_space
        }
        fn action_space(&self) -> &Space {
            &self.action_space
        }
        fn reset(&mut self, seed: Option<u64>) -> Result<(&[f64], &Info), EnvError> {
            if let Some(seed) = seed {
                self.rng = Rng::new(seed);
            }
            let s = self.rng.below(2);
            self.set(s);
            Ok((&self.obs, &self.info))
        }
        fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError> {
            let Action::Discrete(a) = action else {
                return Err(EnvError::InvalidAction("discrete only".into()));
            };
            let s = self.state;
            let end = self.rng.uniform() < END[s][a];
            self.set((s + a) % 2);
            Ok(Transition {
                obs: &self.obs,
                reward: R[s][a],
                terminated: end,
                truncated: false,
                info: &self.info,
            })
        }
        fn observation(&self) -> &[f64] {
            &self.obs
        }
        fn snapshot(&self) -> Snapshot {
            Snapshot::new(self.state)
        }
        fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError> {
            self.set(*snapshot.downcast::<usize>()?);
            Ok(())
        }
        fn state(&self) -> Vec<f64> {
            vec![self.state as f64]
        }
        fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
            self.set(state[0] as usize);
            Ok(())
        }
    }

    /// A tabular softmax policy with a critic `bias` away from Q^π.
    struct Tabular {
        logits: [[f64; 3]; 2],
        q: [[f64; 3]; 2],
        bias: f64,
    }

    fn state_of(obs: &[f64]) -> usize {
        usize::from(obs[1] > 0.5)
    }

    impl FixedPolicy for Tabular {
        fn categories(&self) -> usize {
            3
        }
        fn gamma(&self) -> f64 {
            GAMMA
        }
        fn logits(&mut self, obs: &[f64]) -> Result<Vec<f64>, ExperimentError> {
            Ok(self.logits[state_of(obs)].to_vec())
        }
        fn critic(&mut self, obs: &[f64], actions: &[usize]) -> Result<Vec<f64>, ExperimentError> {
            Ok(actions
                .iter()
                .map(|&a| self.q[state_of(obs)][a] + self.bias * a as f64)
                .collect())
        }
        fn step(&self, env: &mut dyn Env, a: usize) -> Result<(f64, bool), ExperimentError> {
            let t = env.step(Action::Discrete(a))?;
            Ok((t.reward, t.terminated || t.truncated))
        }
        fn to_parameters(
            &mut self,
            obs: &[f64],
            n: usize,
            d: &[f64],
        ) -> Result<Vec<f64>, ExperimentError> {
            // θ = the logit table: each state's logit gradient adds to its own row.
            let mut g = vec![0.0; 6];
            for i in 0..n {
                let s = state_of(&obs[i * 2..(i + 1) * 2]);
                for c in 0..3 {
                    g[s * 3 + c] += d[i * 3 + c];
                }
            }
            Ok(g)
        }
    }

    const LOGITS: [[f64; 3]; 2] = [[0.2, -0.5, 0.4], [1.0, 0.1, -0.3]];

    /// Q^π of the chain by enumeration: V = Σ_a π_a (R + γ (1 − END) V(next)), a 2 × 2
    /// linear system, then Q(s, a) = R + γ (1 − END) V((s + a) mod 2).
    fn exact_q() -> [[f64; 3]; 2] {
        let pi: Vec<Vec<f64>> = LOGITS.iter().map(|l| softmax(l)).collect();
        // (I − M) V = r, M[s][s'] = Σ_a π γ (1 − END) [next = s'].
        let mut m = [[0.0; 2]; 2];
        let mut r = [0.0; 2];
        for s in 0..2 {
            for a in 0..3 {
                r[s] += pi[s][a] * R[s][a];
                m[s][(s + a) % 2] += pi[s][a] * GAMMA * (1.0 - END[s][a]);
            }
        }
        let (a, b, c, d) = (1.0 - m[0][0], -m[0][1], -m[1][0], 1.0 - m[1][1]);
        let det = a * d - b * c;
        let v = [(d * r[0] - b * r[1]) / det, (a * r[1] - c * r[0]) / det];
        let mut q = [[0.0; 3]; 2];
        for s in 0..2 {
            for k in 0..3 {
                q[s][k] = R[s][k] + GAMMA * (1.0 - END[s][k]) * v[(s + k) % 2];
            }
        }
        q
    }

    /// ∂/∂φ_c Σ_a softmax(φ)_a Q_a by central differences (independent of
    /// [`true_logit_gradient`]).
    fn finite_difference_gradient(logits: &[f64], q: &[f64]) -> Vec<f64> {
        let f = |l: &[f64]| softmax(l).iter().zip(q).map(|(p, q)| p * q).sum::<f64>();
        let h = 1e-6;
        (0..logits.len())
            .map(|c| {
                let (mut up, mut down) = (logits.to_vec(), logits.to_vec());
                up[c] += h;
                down[c] -= h;
                (f(&up) - f(&down)) / (2.0 * h)
            })
            .collect()
    }

    fn config() -> StudyConfig {
        StudyConfig {
            states: 6,
            spacing: 3,
            reference_rollouts: 4000,
            estimates: 4000,
            gamma: None,
            horizon: 200,
            seed: 3,
        }
    }

    #[test]
    fn the_true_gradient_matches_enumeration_on_a_small_mdp() {
        let q = exact_q();
        let mut policy = Tabular {
            logits: LOGITS,
            q,
            bias: 0.0,
        };
        let found = reference(&mut Chain::new(), &mut policy, &config()).unwrap();
        for (i, obs) in found.obs.iter().enumerate() {
            let s = state_of(obs);
            for (a, ((&mc, &se), &exact)) in
                found.q[i].iter().zip(&found.q_se[i]).zip(&q[s]).enumerate()
            {
                assert!(
                    (mc - exact).abs() < 4.5 * se,
                    "Q({s}, {a}): {mc} ± {se} vs {exact}"
                );
            }
            let exact = finite_difference_gradient(&LOGITS[s], &q[s]);
            for (c, (&g, &e)) in found.truth[i * 3..(i + 1) * 3]
                .iter()
                .zip(&exact)
                .enumerate()
            {
                assert!(
                    (g - e).abs() < 0.05 * (1.0 + e.abs()),
                    "state {s}, logit {c}: {g} vs {e}"
                );
            }
        }
    }

    #[test]
    fn unbiased_estimators_average_to_the_exact_gradient_and_a_biased_critic_does_not() {
        let q = exact_q();
        let config = StudyConfig {
            reference_rollouts: 2,
            ..config()
        };
        let mut env = Chain::new();
        // A critic whose error grows with the action index biases the critic-scored
        // estimators; REINFORCE, A2C, ARSM-MC and CARSM with the return stay unbiased
        // for the true action… but CARSM's pseudo actions use the critic too.
        let mut policy = Tabular {
            logits: LOGITS,
            q,
            bias: 2.0,
        };
        let found = reference(&mut env, &mut policy, &config).unwrap();
        let exact: Vec<f64> = found
            .obs
            .iter()
            .flat_map(|o| {
                let s = state_of(o);
                finite_difference_gradient(&LOGITS[s], &q[s])
            })
            .collect();
        let (per_estimator, _, _) = replicates(&mut env, &mut policy, &found, &config).unwrap();
        let bias = |k: usize| ErrorStats::of(&per_estimator[k], &exact).relative_bias2;
        for (k, name) in ESTIMATORS.iter().enumerate() {
            let b = bias(k);
            match *name {
                "REINFORCE" | "A2C" | "ARSM-MC" => assert!(b.abs() < 0.02, "{name}: bias² {b}"),
                _ => assert!(b > 0.05, "{name} with a biased critic: bias² {b}"),
            }
        }
    }

    #[test]
    fn error_statistics_detect_a_scaled_gradient() {
        let truth = vec![0.3, -0.1, 0.5, -0.7];
        let mut rng = Rng::new(9);
        let noisy = |scale: f64, rng: &mut Rng| -> Vec<Vec<f64>> {
            (0..20_000)
                .map(|_| {
                    truth
                        .iter()
                        .map(|g| scale * g + 0.5 * rng.normal())
                        .collect()
                })
                .collect()
        };
        let fair = ErrorStats::of(&noisy(1.0, &mut rng), &truth);
        let half = ErrorStats::of(&noisy(0.5, &mut rng), &truth);
        // ‖0.5 g − g‖² / ‖g‖² = 0.25: the bias is read, and the fair one is ≈ 0.
        assert!((half.relative_bias2 - 0.25).abs() < 0.02, "{half:?}");
        assert!(fair.relative_bias2.abs() < 0.02, "{fair:?}");
        // Same noise: the variances agree, the MSEs differ by the bias.
        assert!(
            (half.relative_variance - fair.relative_variance).abs() < 0.05 * fair.relative_variance
        );
        assert!((half.relative_mse - fair.relative_mse - 0.25).abs() < 0.05);
        // A noiseless exact estimate: cosine 1, no error.
        let exact = ErrorStats::of(&[truth.clone(), truth.clone()], &truth);
        assert!((exact.cosine - 1.0).abs() < 1e-12 && exact.relative_mse.abs() < 1e-12);
    }

    #[test]
    fn bad_settings_are_refused() {
        let mut policy = Tabular {
            logits: LOGITS,
            q: exact_q(),
            bias: 0.0,
        };
        for bad in [
            StudyConfig {
                states: 0,
                ..config()
            },
            StudyConfig {
                estimates: 1,
                ..config()
            },
            StudyConfig {
                gamma: Some(1.5),
                ..config()
            },
        ] {
            let e = study(&mut Chain::new(), &mut policy, &bad).expect_err("refused");
            assert!(matches!(e, ExperimentError::Config(_)), "{e}");
        }
    }
}
