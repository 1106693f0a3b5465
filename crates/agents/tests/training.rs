//! The agents against closed-form answers, and the training infrastructure's promises:
//! identical results for any thread count, and kill-and-resume equal to an
//! uninterrupted run.

use std::sync::Arc;

mod common;

use probrl_agents::a2c::A2cConfig;
use probrl_agents::a2c::A2cGaussian;
use probrl_agents::arsm_mc::{ArsmMc, ArsmMcConfig, Variant};
use probrl_agents::episode::EnvMaker;
use probrl_agents::grid_policy::ActionGrid;
use probrl_agents::onpolicy::{OnPolicyAgent, UpdateContext, episode_rollout};
use probrl_agents::registry::{RunRequest, Summary, run};
use probrl_agents::relax_pg::{RelaxPg, RelaxPgConfig};
use probrl_agents::{Progress, TrainError};
use probrl_envs::{Action, Env, EnvError, Info, Snapshot, Space, Transition};
use probrl_estimators::true_gradient;

/// A one-state MDP: every episode lasts `HORIZON` steps, the observation never
/// changes, action a pays `REWARDS[a]`. With the policy π = softmax(φ) at that state,
/// Q(s_t, a) = r(a) + (terms that do not depend on a), so the policy gradient of the
/// undiscounted-visitation objective ARSM-MC estimates (Algorithm 4 sums over t
/// without γ^t) is, with respect to the logits, HORIZON · ∇_φ E_π[r].
#[derive(Clone)]
struct OneStateMdp {
    t: usize,
    obs: Vec<f64>,
    info: Info,
    obs_space: Space,
    action_space: Space,
}

const HORIZON: usize = 3;
const REWARDS: [f64; 4] = [1.0, 0.0, 2.5, -1.0];

impl OneStateMdp {
    fn new() -> Self {
        Self {
            t: 0,
            obs: vec![0.5, -1.0],
            info: Info::default(),
            obs_space: Space::uniform_box(-2.0, 2.0, 2),
            action_space: Space::Discrete { n: REWARDS.len() },
        }
    }
}

impl Env for OneStateMdp {
    fn observation_space(&self) -> &Space {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.action_space
    }
    fn reset(&mut self, _seed: Option<u64>) -> Result<(&[f64], &Info), EnvError> {
        self.t = 0;
        Ok((&self.obs, &self.info))
    }
    fn step(&mut self, action: Action<'_>) -> Result<Transition<'_>, EnvError> {
        let Action::Discrete(a) = action else {
            return Err(EnvError::InvalidAction("discrete only".into()));
        };
        self.t += 1;
        Ok(Transition {
            obs: &self.obs,
            reward: REWARDS[a],
            terminated: self.t >= HORIZON,
            truncated: false,
            info: &self.info,
        })
    }
    fn observation(&self) -> &[f64] {
        &self.obs
    }
    fn snapshot(&self) -> Snapshot {
        Snapshot::new(self.t)
    }
    fn restore(&mut self, snapshot: &Snapshot) -> Result<(), EnvError> {
        self.t = *snapshot.downcast::<usize>()?;
        Ok(())
    }
    fn state(&self) -> Vec<f64> {
        vec![self.t as f64]
    }
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        self.t = state[0] as usize;
        Ok(())
    }
}

/// The mean and standard error of the negated output-bias gradient over `trials`
/// updates of an agent whose policy does not move (learning rate 1e-30).
fn bias_gradient_stats(
    agent: &mut dyn OnPolicyAgent,
    envs: &EnvMaker,
    c: usize,
    trials: u64,
) -> (Vec<f64>, Vec<f64>) {
    let (mut sum, mut sum_sq) = (vec![0.0; c], vec![0.0; c]);
    let mut env = envs().unwrap();
    for trial in 0..trials {
        let seed = 1000 + trial;
        let rollout = episode_rollout(env.as_mut(), agent, seed, 0, 0).unwrap();
        let ctx = UpdateContext {
            envs,
            seed,
            update: 0,
            first_episode: 0,
        };
        let report = agent.train(&rollout, &ctx).unwrap();
        // The output layer's bias comes last; ∂loss/∂bias = −(the logit gradient summed over t).
        let bias = &report.policy_gradient[report.policy_gradient.len() - c..];
        for k in 0..c {
            let g = -(bias[k] as f64);
            sum[k] += g;
            sum_sq[k] += g * g;
        }
    }
    let n = trials as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let se = (0..c)
        .map(|k| ((sum_sq[k] / n - mean[k] * mean[k]) / n).sqrt())
        .collect();
    (mean, se)
}

#[test]
fn relax_policy_gradient_is_unbiased_on_a_one_state_mdp() {
    let envs: EnvMaker = Arc::new(|| Ok(Box::new(OneStateMdp::new()) as Box<dyn Env>));
    let config = RelaxPgConfig {
        learning_rate: 1e-30,
        critic_learning_rate: 0.01,
        normalize_advantage: false,
        gamma: 0.9,
        ..RelaxPgConfig::default()
    };
    let grid = ActionGrid::of(&Space::Discrete { n: REWARDS.len() }, 2).unwrap();
    let mut agent = RelaxPg::new(&config, 2, grid, 7);
    let logits = agent.logits(&[0.5, -1.0]).unwrap();
    // RELAX averages over the steps: E = (1/T) Σ_t ∇_φ E[Q_t] = ∇_φ E_π[r].
    let expected = true_gradient(&logits, &REWARDS).unwrap();
    // The control variate keeps learning between trials: unbiased for every ψ.
    let (mean, se) = bias_gradient_stats(&mut agent, &envs, REWARDS.len(), 4000);
    for k in 0..REWARDS.len() {
        assert!(
            (mean[k] - expected[k]).abs() <= 5.0 * se[k] + 1e-9,
            "RELAX logit {k}: mean {:.5} vs analytic {:.5} (se {:.5})",
            mean[k],
            expected[k],
            se[k]
        );
    }
}

#[test]
fn arsm_and_ars_mc_policy_gradients_are_unbiased_on_a_one_state_mdp() {
    let envs: EnvMaker = Arc::new(|| Ok(Box::new(OneStateMdp::new()) as Box<dyn Env>));
    // A learning rate far below f32 resolution: the policy stays put across trials.
    let config = ArsmMcConfig {
        learning_rate: 1e-30,
        max_rollouts: 1000,
        gamma: 0.9,
        reinit_zero_gradient_episodes: 0,
        ..ArsmMcConfig::default()
    };
    for variant in [Variant::Arsm, Variant::Ars] {
        let mut agent = ArsmMc::new(variant, &config, 2, REWARDS.len(), 7);
        let logits = agent.logits(&[0.5, -1.0]).unwrap();
        let c = logits.len();
        let expected: Vec<f64> = true_gradient(&logits, &REWARDS)
            .unwrap()
            .iter()
            .map(|g| HORIZON as f64 * g)
            .collect();
        let (mean, se) = bias_gradient_stats(&mut agent, &envs, c, 4000);
        for k in 0..c {
            assert!(
                (mean[k] - expected[k]).abs() <= 5.0 * se[k] + 1e-9,
                "{variant:?} logit {k}: mean {:.5} vs analytic {:.5} (se {:.5})",
                mean[k],
                expected[k],
                se[k]
            );
        }
        // And the estimate is not trivially zero.
        assert!(expected.iter().any(|g| g.abs() > 0.05), "{expected:?}");
    }
}

fn request(algo: &str, out: &std::path::Path, episodes: u64) -> RunRequest {
    RunRequest {
        algo: algo.into(),
        env_id: "CartPole-v1".into(),
        config_text: None,
        overrides: vec!["checkpoint_every=7".into()],
        seed: 3,
        out: out.to_path_buf(),
        max_wall_secs: None,
        total_steps: None,
        episodes: Some(episodes),
        stop_when_solved: false,
        resume: false,
        progress: Progress::Quiet,
        device: "cpu".into(),
        video_every: None,
    }
}

fn train(request: &RunRequest) -> Result<Summary, TrainError> {
    run(request)
}

fn metrics(dir: &std::path::Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv")).unwrap()
}

#[test]
fn metrics_are_identical_with_one_and_two_threads() {
    for algo in ["arsm-mc", "a2c"] {
        let dir = tempfile::tempdir().unwrap();
        let mut outputs = Vec::new();
        for threads in [1, 2] {
            let out = dir.path().join(format!("t{threads}"));
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| train(&request(algo, &out, 40)).unwrap());
            outputs.push(metrics(&out));
        }
        assert_eq!(
            outputs[0].lines().count(),
            41,
            "{algo}: header + 40 updates"
        );
        assert_eq!(
            outputs[0], outputs[1],
            "{algo}: metrics differ between 1 and 2 threads"
        );
    }
}

#[test]
fn a_resumed_run_equals_an_uninterrupted_one() {
    for algo in ["arsm-mc", "reinforce", "a2c"] {
        let dir = tempfile::tempdir().unwrap();
        let whole = dir.path().join("whole");
        train(&request(algo, &whole, 30)).unwrap();
        // Interrupted: 14 episodes (checkpoints at 7 and at the end, 14), then
        // rows written after the checkpoint at 14 as if killed before the next one.
        let part = dir.path().join("part");
        train(&request(algo, &part, 14)).unwrap();
        let mut stale = metrics(&part);
        stale.push_str("15,15,999,1,1,1,1,1,1\n");
        std::fs::write(part.join("metrics.csv"), stale).unwrap();
        let mut resumed = request(algo, &part, 30);
        resumed.resume = true;
        let summary = train(&resumed).unwrap();
        assert_eq!(summary.episodes, 30);
        assert_eq!(
            metrics(&part),
            metrics(&whole),
            "{algo}: resumed run differs"
        );
        // Resuming with another config, or starting over an existing run, is refused.
        let mut other = request(algo, &part, 30);
        other.resume = true;
        other.overrides.push("learning_rate=0.5".into());
        assert!(
            train(&other)
                .unwrap_err()
                .to_string()
                .contains("config differs")
        );
        assert!(
            train(&request(algo, &part, 30))
                .unwrap_err()
                .to_string()
                .contains("--resume")
        );
    }
}

#[test]
fn a2c_on_persistent_rollouts_resumes_bit_for_bit() {
    // Ch. 3's setting: T-step rollouts from a persistent environment, periodic
    // deterministic evaluation; interrupted mid-episode and resumed.
    let dir = tempfile::tempdir().unwrap();
    let with = |out: &std::path::Path, steps: u64| RunRequest {
        overrides: vec![
            "n_steps=64".into(),
            "eval_every=256".into(),
            "eval_episodes=2".into(),
            "checkpoint_every=256".into(),
        ],
        episodes: None,
        total_steps: Some(steps),
        ..request("a2c", out, 0)
    };
    let whole = dir.path().join("whole");
    let summary = train(&with(&whole, 1024)).unwrap();
    assert_eq!(summary.env_steps, 1024);
    assert_eq!(summary.updates, 16);
    let part = dir.path().join("part");
    train(&with(&part, 512)).unwrap();
    let mut resumed = with(&part, 1024);
    resumed.resume = true;
    train(&resumed).unwrap();
    let m = metrics(&whole);
    assert_eq!(m.lines().count(), 5, "{m}");
    assert!(m.starts_with("env_steps,episodes,updates,charts/eval_return"));
    assert_eq!(metrics(&part), m, "resumed run differs");
}

#[test]
fn discrete_only_algorithms_refuse_box_action_spaces() {
    let dir = tempfile::tempdir().unwrap();
    let mut r = request("arsm-mc", &dir.path().join("x"), 5);
    r.env_id = "Pendulum-v1".into();
    let e = train(&r).unwrap_err().to_string();
    assert!(e.contains("Discrete action space"), "{e}");
}

#[test]
fn gaussian_a2c_moves_its_mean_to_the_best_action() {
    let mut env = common::ContinuousBandit::new(1);
    let config = A2cConfig {
        learning_rate: 0.01,
        critic_learning_rate: 0.01,
        update_iterations: 1,
        batch_steps: 32,
        entropy_coef: 0.0,
        ..A2cConfig::default()
    };
    let mut agent = A2cGaussian::new(&config, 1, (vec![-1.0], vec![1.0]), 3);
    let before = agent.mean(&[1.0]).unwrap()[0];
    common::train_on_episodes(&mut agent, &mut env, 400, 32);
    let after = agent.mean(&[1.0]).unwrap()[0];
    assert!(
        (after - 0.5).abs() < 0.1,
        "mean moved from {before:.3} to {after:.3}, not to 0.5"
    );
    assert!(
        (before - 0.5).abs() > 0.2,
        "the test needs a start away from 0.5: {before}"
    );
}

#[test]
fn relax_on_a_discretised_box_finds_the_best_joint_action() {
    // K = 2 dimensions of C = 5 bins {−1, −0.5, 0, 0.5, 1}; the best is (0.5, 0.5).
    let mut env = common::ContinuousBandit::new(2);
    let config = RelaxPgConfig {
        learning_rate: 0.05,
        normalize_advantage: false,
        ..RelaxPgConfig::default()
    };
    let grid = ActionGrid::of(env.action_space(), 5).unwrap();
    let mut agent = RelaxPg::new(&config, 1, grid, 3);
    common::assert_learns_greedy_action(&mut agent, &mut env, 1500, 1, &[1.0], &[0.5, 0.5]);
}
