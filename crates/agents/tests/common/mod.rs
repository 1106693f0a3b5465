//! Helpers the agents' integration tests share.
#![allow(dead_code)]

use std::path::Path;

use std::sync::Arc;

use probrl_agents::episode::EnvMaker;
use probrl_agents::onpolicy::{OnPolicyAgent, UpdateContext, episode_rollout};
use probrl_agents::registry::RunRequest;
use probrl_agents::replay::Minibatch;
use probrl_envs::{Action, Env, EnvError, Info, Snapshot, Space, Transition};
use probrl_estimators::Rng;

/// Checks the analytic gradient `analytic` at 25 pseudo-randomly picked parameters
/// (the same picks for every caller) against central differences of `loss_at(k, δ)`,
/// the loss with parameter k moved by δ; returns how many it checked.
pub fn check_sampled_gradient(
    what: &str,
    analytic: &[f32],
    h: f32,
    (relative, absolute): (f64, f64),
    mut loss_at: impl FnMut(usize, f32) -> f64,
) -> usize {
    let n = analytic.len();
    let mut pick = Rng::new(17);
    let indices: Vec<usize> = (0..25.min(n)).map(|_| pick.below(n)).collect();
    for &k in &indices {
        let fd = probrl_nn::gradcheck::central_difference(
            |delta| loss_at(k, delta as f32),
            f64::from(h),
        );
        probrl_nn::gradcheck::assert_agrees(
            &format!("{what}[{k}]"),
            fd,
            f64::from(analytic[k]),
            relative,
            absolute,
        );
    }
    indices.len()
}

/// A quiet step-budget run of `algo` on `env` with these overrides.
pub fn step_request(
    algo: &str,
    env: &str,
    overrides: &[&str],
    seed: u64,
    out: &Path,
    total_steps: u64,
    resume: bool,
) -> RunRequest {
    RunRequest {
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
        seed,
        total_steps: Some(total_steps),
        resume,
        ..RunRequest::new(algo, env, out)
    }
}

/// A run directory's `metrics.csv`.
pub fn metrics(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv")).unwrap()
}

/// Runs `f` on a rayon pool of `threads` threads.
pub fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

/// A minibatch of `b` random transitions (`d`-dimensional observations, `a` actions in
/// (−1, 1), every third terminal) for the gradient tests.
pub fn random_batch(rng: &mut Rng, b: usize, d: usize, a: usize) -> Minibatch {
    let mut v = |n: usize, s: f64| {
        (0..n)
            .map(|_| (s * rng.normal()) as f32)
            .collect::<Vec<f32>>()
    };
    Minibatch {
        len: b,
        obs: v(b * d, 1.0),
        actions: v(b * a, 0.5).iter().map(|x| x.tanh()).collect(),
        rewards: v(b, 1.0),
        next_obs: v(b * d, 1.0),
        terminated: (0..b).map(|r| f32::from(u8::from(r % 3 == 0))).collect(),
        extras: Vec::new(),
    }
}

/// Each gradient of `got` equals the one of `want` to f32 rounding (a thousandth of its
/// largest entry): a backend against the dense one.
pub fn assert_gradients_close(want: &[Vec<f32>], got: &[Vec<f32>]) {
    assert_eq!(want.len(), got.len());
    for (k, (w, g)) in want.iter().zip(got).enumerate() {
        let scale = w.iter().fold(1e-3f32, |m, v| m.max(v.abs()));
        for (i, (x, y)) in w.iter().zip(g).enumerate() {
            assert!(
                (x - y).abs() <= 1e-3 * scale,
                "gradient {k}[{i}]: dense {x}, other backend {y}"
            );
        }
    }
}

/// A one-step bandit on [−1, 1]^dims with one constant observation: reward
/// −Σ_k (a_k − 0.5)², best at a = (0.5, …, 0.5).
#[derive(Clone)]
pub struct ContinuousBandit {
    obs: Vec<f64>,
    info: Info,
    obs_space: Space,
    action_space: Space,
}

impl ContinuousBandit {
    /// The bandit with `dims` action dimensions; the observation is [1].
    pub fn new(dims: usize) -> Self {
        Self {
            obs: vec![1.0],
            info: Info::default(),
            obs_space: Space::uniform_box(0.0, 2.0, 1),
            action_space: Space::uniform_box(-1.0, 1.0, dims),
        }
    }
}

impl Env for ContinuousBandit {
    fn observation_space(&self) -> &Space {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.action_space
    }
    fn reset(&mut self, _seed: Option<u64>) -> Result<(&[f64], &Info), EnvError> {
        Ok((&self.obs, &self.info))
    }
    fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError> {
        let Action::Continuous(a) = action else {
            return Err(EnvError::InvalidAction("continuous only".into()));
        };
        Ok(Transition {
            obs: &self.obs,
            reward: -a.iter().map(|x| (x - 0.5).powi(2)).sum::<f64>(),
            terminated: true,
            truncated: false,
            info: &self.info,
        })
    }
    fn observation(&self) -> &[f64] {
        &self.obs
    }
    fn snapshot(&self) -> Snapshot {
        Snapshot::new(())
    }
    fn restore(&mut self, _snapshot: &Snapshot) -> Result<(), EnvError> {
        Ok(())
    }
    fn state(&self) -> Vec<f64> {
        Vec::new()
    }
    fn set_state(&mut self, _state: &[f64]) -> Result<(), EnvError> {
        Ok(())
    }
}

/// `updates` on-policy updates of `agent` on whole episodes of `env` (at least
/// `steps` steps each; episode k reset and drawn from seed 5's streams).
pub fn train_on_episodes(
    agent: &mut dyn OnPolicyAgent,
    env: &mut dyn Env,
    updates: u64,
    steps: usize,
) {
    let envs: EnvMaker = Arc::new(|| Err(EnvError::InvalidAction("unused".into())));
    let per_update = steps.max(1) as u64;
    for update in 0..updates {
        let rollout = episode_rollout(env, agent, 5, update * per_update, steps).unwrap();
        let ctx = UpdateContext {
            envs: &envs,
            seed: 5,
            update,
            first_episode: update * per_update,
        };
        agent.train(&rollout, &ctx).unwrap();
    }
}

/// The agent's deterministic action at `obs`, `dims` values.
pub fn greedy_action(agent: &mut dyn OnPolicyAgent, obs: &[f64], dims: usize) -> Vec<f64> {
    let (mut action, mut record) = (vec![0.0; dims], vec![0.0; agent.record_width()]);
    agent
        .act(obs, true, &mut Rng::new(0), &mut action, &mut record)
        .unwrap();
    action
}

/// Trains `agent` on `env` (as [`train_on_episodes`]) and asserts that its greedy
/// action at `obs` moved from elsewhere to `want`.
pub fn assert_learns_greedy_action(
    agent: &mut dyn OnPolicyAgent,
    env: &mut dyn Env,
    updates: u64,
    steps: usize,
    obs: &[f64],
    want: &[f64],
) {
    let before = greedy_action(agent, obs, want.len());
    train_on_episodes(agent, env, updates, steps);
    let after = greedy_action(agent, obs, want.len());
    assert_eq!(after, want, "greedy action {before:?} → {after:?}");
    assert_ne!(
        before, after,
        "the test needs a start away from the optimum"
    );
}
