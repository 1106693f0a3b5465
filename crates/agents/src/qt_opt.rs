//! QT-Opt's Q-learning (Kalashnikov et al. 2018, §4): continuous-action Q-learning with
//! no actor — the action of a state is argmax_a Q(s, a), found by the cross-entropy
//! method (CEM) over the critic itself. With `maximizer = "uniform"` the argmax is
//! taken over uniform random candidates instead: the proposal-free ablation of DPQ
//! (§5.2.1), on the same loop, critics and targets. Per gradient step, on a minibatch
//! (s, a, r, s′, d):
//!
//! 1. targets: a′ = argmax over the maximiser's candidates at s′ of min_k Q̄_k(s′, ·) and
//!    y = r + γ(1 − d)·min_k Q̄_k(s′, a′) (clipped double Q on each candidate, as DPQ);
//! 2. critics: J(Q) = Σ_k mean (Q_k(s, a) − y)²;
//! 3. every `target_delay` steps: soft target updates with τ.
//!
//! CEM as QT-Opt states it: `iterations` rounds of `samples` actions per state, the next
//! round drawn from the Gaussian fitted to the best `elites` of the last (2, 64, 6). The
//! paper leaves the first round's distribution open; here it is uniform on [−1, 1]^K,
//! so the uniform maximiser is CEM's first round alone, and later rounds are
//! clip(μ + σ·ξ, −1, 1). The result is the best action of all rounds. Acting maximises
//! Q_1 the same way; training adds TD3's N(0, σ²) exploration noise.

use probrl_estimators::Rng;
use probrl_nn::{Net, NetBackend, NetCache};

use crate::algo_config;
use crate::candidates::{best_of_each, mean_pairwise_distance, state_candidate_rows};
use crate::checkpoint::{Checkpointable, State};
use crate::ensemble;
use crate::episode::{Stream, rng_for};
use crate::error::TrainError;
use crate::metrics::Scalars;
use crate::networks::{Learner, NetSpec, concat_rows, polyak_update};
use crate::offpolicy::{OffPolicyAgent, load_request, run_request};
use crate::replay::Minibatch;
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;

/// How the argmax over actions is searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Maximizer {
    /// The cross-entropy method (QT-Opt).
    Cem,
    /// The best of `samples` uniform random actions (no proposal).
    Uniform,
}

crate::offpolicy_config! {
    /// QT-Opt's hyperparameters. The maximiser's are the paper's [P: QT-Opt]; the
    /// critic side is TD3's (Stable-Baselines3's values) [P: TD3], as DPQ's, so that the
    /// two differ only in where their candidate actions come from.
    pub struct QtOptConfig {
        /// Discount factor γ. [P: TD3] 0.99
        pub gamma: f64 = 0.99,
        /// Soft target update rate τ. [P: TD3] 0.005
        pub tau: f64 = 0.005,
        /// Adam learning rate of the critics. [P: TD3] 1e-3
        pub learning_rate: f64 = 1e-3,
        /// Hidden layer widths (ReLU) of each critic. [P: TD3] 2×256
        pub hidden: Vec<usize> = vec![256, 256],
        /// Update the targets every this many gradient steps (TD3's and DPQ's policy delay). [P: TD3] 2
        pub target_delay: u64 = 2,
        /// Standard deviation σ of the exploration noise added to the chosen action. [P: TD3] 0.1
        pub exploration_noise: f64 = 0.1,
        /// The argmax's search: "cem" or "uniform". [P: QT-Opt] cem
        pub maximizer: Maximizer = Maximizer::Cem,
        /// Candidate actions per state and round. [P: QT-Opt] 64
        pub samples: usize = 64,
        /// CEM: the best this many of a round fit the next round's Gaussian. [P: QT-Opt] 6
        pub elites: usize = 6,
        /// CEM: rounds of sampling. [P: QT-Opt] 2
        pub iterations: usize = 2,
    }

    modes {
        elites: maximizer in ["cem"],
        iterations: maximizer in ["cem"],
    }

    loop(
        learning_starts: 10_000 => "Uniformly random actions and no training for this many steps. [P: rl-zoo] 10,000 as TD3",
        eval_every: 5_000 => "Evaluate every this many environment steps. \\[P\\] 5,000",
        eval_episodes: 10 => "Episodes per evaluation (the maximiser's action, no exploration noise). \\[P\\] 10",
    )

    check(self) {
        algo_config::in_unit_interval("gamma", self.gamma)?;
        algo_config::in_unit_interval("tau", self.tau)?;
        algo_config::positive("learning_rate", self.learning_rate)?;
        algo_config::non_negative("exploration_noise", self.exploration_noise)?;
        algo_config::at_least_one(&[
            ("target_delay", self.target_delay),
            ("samples", self.samples as u64),
            ("iterations", self.iterations as u64),
            ("elites", self.elites as u64),
        ])?;
        if self.maximizer == Maximizer::Cem && self.elites > self.samples {
            return Err(TrainError::Config(format!(
                "elites: at most samples ({}), not {}",
                self.samples, self.elites
            )));
        }
        algo_config::hidden_widths(&self.hidden)?;
        Ok::<(), TrainError>(())
    }
}

/// Per-environment config files, `configs/qt-opt/<env>.toml`.
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("qt-opt": continuous_control);

/// The registry's entry for `probrl train qt-opt`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "qt-opt",
    about: "QT-Opt: Q-learning with the argmax over actions by the cross-entropy method, or over uniform candidates (Box actions)",
    describe: algo_config::describe::<QtOptConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<QtOptConfig>,
    run: |request| run_request(request, QtOptConfig::loop_settings, make),
    load: |request| load_request(request, make),
};

/// The agent of a run, for training and for loading alike.
fn make(
    config: &QtOptConfig,
    obs_dim: usize,
    act_dim: usize,
    seed: u64,
    backend: &NetBackend,
) -> Box<dyn OffPolicyAgent> {
    Box::new(QtOpt::new(config, obs_dim, act_dim, seed, backend))
}

const SCALARS: &[&str] = &[
    "losses/qf1_loss",
    "losses/qf2_loss",
    "losses/qf1_values",
    "proposal/candidate_spread",
];

/// The maximiser's result at `b` states: each state's best action (`b × K`) and value,
/// and the last round's candidates (`b·samples × K`, state-major).
pub struct Maximum {
    /// The best action of each state over every round.
    pub actions: Vec<f32>,
    /// Its score.
    pub values: Vec<f32>,
    /// The last round's candidates.
    pub last_round: Vec<f32>,
}

/// The argmax over actions of `score` at `b` states (`obs`, `b × d`) by `config`'s
/// maximiser, with `rng` for the samples. `score(x, rows)` returns one value per row of
/// `x` (`state ⊕ action` rows, see [`state_candidate_rows`]).
pub fn maximize(
    config: &QtOptConfig,
    (obs, d, k): (&[f32], usize, usize),
    rng: &mut Rng,
    score: &mut dyn FnMut(&[f32], usize) -> Vec<f32>,
) -> Maximum {
    let b = obs.len() / d;
    let n = config.samples;
    let rounds = match config.maximizer {
        Maximizer::Cem => config.iterations,
        Maximizer::Uniform => 1,
    };
    let mut best = Maximum {
        actions: vec![0.0; b * k],
        values: vec![f32::NEG_INFINITY; b],
        last_round: Vec::new(),
    };
    // Round 1 draws uniformly; (mean, std) per state and dimension after it.
    let mut fitted: Option<(Vec<f32>, Vec<f32>)> = None;
    let mut x = Vec::new();
    for round in 0..rounds {
        let mut cands = Vec::with_capacity(b * n * k);
        for r in 0..b {
            for _ in 0..n {
                for i in 0..k {
                    cands.push(match &fitted {
                        None => (2.0 * rng.uniform() - 1.0) as f32,
                        Some((mu, sd)) => {
                            let t = r * k + i;
                            (mu[t] + sd[t] * rng.normal() as f32).clamp(-1.0, 1.0)
                        }
                    });
                }
            }
        }
        state_candidate_rows(obs, d, &cands, k, n, &mut x);
        let values = score(&x, b * n);
        for (r, (j, v)) in best_of_each(&values, n).into_iter().enumerate() {
            if v > best.values[r] {
                best.values[r] = v;
                best.actions[r * k..(r + 1) * k]
                    .copy_from_slice(&cands[(r * n + j) * k..(r * n + j + 1) * k]);
            }
        }
        if round + 1 < rounds {
            fitted = Some(fit_elites(&cands, &values, (b, n, k), config.elites));
        }
        best.last_round = cands;
    }
    best
}

/// Per state, the mean and (population) standard deviation of each dimension over the
/// `m` best candidates (ties by index, so the same values always give the same fit).
fn fit_elites(
    cands: &[f32],
    values: &[f32],
    (b, n, k): (usize, usize, usize),
    m: usize,
) -> (Vec<f32>, Vec<f32>) {
    let (mut mu, mut sd) = (vec![0.0f32; b * k], vec![0.0f32; b * k]);
    let mut order: Vec<usize> = Vec::with_capacity(n);
    for r in 0..b {
        let row = &values[r * n..(r + 1) * n];
        order.clear();
        order.extend(0..n);
        order.sort_by(|&p, &q| row[q].total_cmp(&row[p]).then(p.cmp(&q)));
        for i in 0..k {
            let at = |j: usize| cands[(r * n + j) * k + i];
            let mean = order[..m].iter().map(|&j| at(j)).sum::<f32>() / m as f32;
            let var = order[..m]
                .iter()
                .map(|&j| (at(j) - mean).powi(2))
                .sum::<f32>()
                / m as f32;
            mu[r * k + i] = mean;
            sd[r * k + i] = var.sqrt();
        }
    }
    (mu, sd)
}

/// The QT-Opt agent.
pub struct QtOpt {
    config: QtOptConfig,
    obs_dim: usize,
    act_dim: usize,
    critics: [Learner; 2],
    targets: [Net; 2],
    gradient_steps: u64,
    scalars: Scalars,
    x: Vec<f32>,
}

impl QtOpt {
    /// A QT-Opt agent, critics initialised from the run seed (the targets start as
    /// copies), on `backend`.
    pub fn new(
        config: &QtOptConfig,
        obs_dim: usize,
        act_dim: usize,
        seed: u64,
        backend: &NetBackend,
    ) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = NetSpec::relu_adam(&config.hidden, backend);
        let lr = config.learning_rate;
        let critics = [
            Learner::build(obs_dim + act_dim, 1, lr, &spec, &mut rng),
            Learner::build(obs_dim + act_dim, 1, lr, &spec, &mut rng),
        ];
        Self {
            config: config.clone(),
            obs_dim,
            act_dim,
            targets: [critics[0].net.clone(), critics[1].net.clone()],
            critics,
            gradient_steps: 0,
            scalars: Scalars::new(SCALARS),
            x: Vec::new(),
        }
    }

    /// min_k Q̄_k of each of `rows` rows of `x` (`state ⊕ action`): the targets' score.
    pub fn target_min(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut caches: [NetCache; 2] = Default::default();
        ensemble::min_of(&[&self.targets[0], &self.targets[1]], x, rows, &mut caches)
    }

    /// Step 1: y = r + γ(1 − d)·max over the maximiser's candidates of min_k Q̄_k(s′, ·),
    /// and the last round's mean pairwise distance.
    pub fn targets_y(&self, batch: &Minibatch, rng: &mut Rng) -> (Vec<f32>, f64) {
        let (d, k) = (self.obs_dim, self.act_dim);
        let mut score = |x: &[f32], rows: usize| self.target_min(x, rows);
        let max = maximize(&self.config, (&batch.next_obs, d, k), rng, &mut score);
        let gamma = self.config.gamma as f32;
        let y = (0..batch.len)
            .map(|r| batch.rewards[r] + gamma * (1.0 - batch.terminated[r]) * max.values[r])
            .collect();
        let spread = mean_pairwise_distance(&max.last_round, self.config.samples, k);
        (y, spread)
    }
}

impl OffPolicyAgent for QtOpt {
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f32],
        _extras: &mut [f32],
    ) -> Result<(), TrainError> {
        let obs32: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        let mut cache = NetCache::default();
        let critic = &self.critics[0].net;
        let mut score = |x: &[f32], rows: usize| {
            critic.forward(x, rows, &mut cache);
            cache.output().to_vec()
        };
        let max = maximize(
            &self.config,
            (&obs32, self.obs_dim, self.act_dim),
            rng,
            &mut score,
        );
        if !max.values[0].is_finite() {
            return Err(TrainError::NonFinite(format!(
                "critic value of the best action = {}",
                max.values[0]
            )));
        }
        action.copy_from_slice(&max.actions);
        if !deterministic {
            let sigma = self.config.exploration_noise as f32;
            for a in action.iter_mut() {
                *a = (*a + sigma * rng.normal() as f32).clamp(-1.0, 1.0);
            }
        }
        Ok(())
    }

    fn train_step(&mut self, batch: &Minibatch, rng: &mut Rng) -> Result<(), TrainError> {
        self.gradient_steps += 1;
        let (y, spread) = self.targets_y(batch, rng);
        concat_rows(
            &batch.obs,
            self.obs_dim,
            &batch.actions,
            self.act_dim,
            &mut self.x,
        );
        let critic = ensemble::regression_gradients(&mut self.critics, &self.x, &y, 1.0)?;
        ensemble::apply_all(&mut self.critics, critic.gradients);
        if self.gradient_steps.is_multiple_of(self.config.target_delay) {
            let tau = self.config.tau as f32;
            for (t, c) in self.targets.iter_mut().zip(&self.critics) {
                polyak_update(t.params_mut(), c.net.params(), tau);
            }
        }
        self.scalars.add(&[
            ("losses/qf1_loss", critic.mse[0]),
            ("losses/qf2_loss", critic.mse[1]),
            ("losses/qf1_values", critic.q1_mean),
            ("proposal/candidate_spread", spread),
        ]);
        Ok(())
    }
}

impl Trainable for QtOpt {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

impl Checkpointable for QtOpt {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.numbered("critic", &mut self.critics)?;
        s.numbered("target", &mut self.targets)?;
        s.u64("qt_opt.gradient_steps", &mut self.gradient_steps)?;
        s.part("qt_opt.scalars", &mut self.scalars)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(maximizer: Maximizer, samples: usize) -> QtOptConfig {
        QtOptConfig {
            maximizer,
            samples,
            ..QtOptConfig::default()
        }
    }

    /// −(a − 0.3)² per row of `x` (one state dimension, one action dimension).
    fn peak(x: &[f32], rows: usize) -> Vec<f32> {
        (0..rows).map(|r| -(x[2 * r + 1] - 0.3).powi(2)).collect()
    }

    #[test]
    fn cem_finds_a_peak_closer_than_uniform_sampling_with_the_same_first_round() {
        let obs = vec![0.0f32; 50];
        let (mut a, mut b) = (Rng::new(3), Rng::new(3));
        let cem = maximize(&config(Maximizer::Cem, 64), (&obs, 1, 1), &mut a, &mut peak);
        let uni = maximize(
            &config(Maximizer::Uniform, 64),
            (&obs, 1, 1),
            &mut b,
            &mut peak,
        );
        let err = |m: &Maximum| m.actions.iter().map(|v| (v - 0.3).abs()).sum::<f32>() / 50.0;
        // Each state's best is never worse after a second round, and better on average.
        for (c, u) in cem.values.iter().zip(&uni.values) {
            assert!(c >= u);
        }
        assert!(
            err(&cem) < 0.5 * err(&uni),
            "{} vs {}",
            err(&cem),
            err(&uni)
        );
        // The second round concentrates around the elites: less spread than uniform.
        assert!(
            mean_pairwise_distance(&cem.last_round, 64, 1)
                < 0.2 * mean_pairwise_distance(&uni.last_round, 64, 1)
        );
    }

    #[test]
    fn elites_fit_the_best_candidates_mean_and_spread() {
        // One state, four 1-D candidates; the best two are 0.5 and 0.7.
        let (mu, sd) = fit_elites(&[0.5, -0.9, 0.7, 0.0], &[2.0, -1.0, 3.0, 1.0], (1, 4, 1), 2);
        assert!((mu[0] - 0.6).abs() < 1e-6 && (sd[0] - 0.1).abs() < 1e-6);
    }

    #[test]
    fn too_many_elites_is_refused() {
        let c = QtOptConfig {
            elites: 65,
            ..QtOptConfig::default()
        };
        assert!(algo_config::AlgoConfig::check(&c).is_err());
    }
}
