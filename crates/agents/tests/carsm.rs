//! CARSM (Ch. 3) as a whole agent: it finds the best joint action of a
//! two-dimensional discretised bandit, gives identical metrics for any thread count,
//! and a resumed run equals an uninterrupted one.

use std::sync::Arc;

use probrl_agents::carsm::{Carsm, CarsmConfig};
use probrl_agents::episode::EnvMaker;
use probrl_agents::episodic::EnvShape;
use probrl_agents::onpolicy::{OnPolicyAgent, UpdateContext, episode_rollout};
use probrl_agents::registry::{RunRequest, run};
use probrl_agents::{Progress, TrainError};
use probrl_envs::{Action, Env, EnvError, Info, Snapshot, Space, Transition};
use probrl_estimators::Rng;

/// A one-step bandit on [−1, 1]²: reward −Σ_k (a_k − 0.5)² + noise-free.
#[derive(Clone)]
struct Bandit2d {
    obs: Vec<f64>,
    info: Info,
    obs_space: Space,
    action_space: Space,
}

impl Env for Bandit2d {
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

#[test]
fn carsm_finds_the_best_joint_action_of_a_discretised_bandit() {
    let mut env = Bandit2d {
        obs: vec![1.0],
        info: Info::default(),
        obs_space: Space::uniform_box(0.0, 2.0, 1),
        action_space: Space::uniform_box(-1.0, 1.0, 2),
    };
    let envs: EnvMaker = Arc::new(|| Err(EnvError::InvalidAction("unused".into())));
    // Bins {−1, −0.5, 0, 0.5, 1}; the best joint action is (0.5, 0.5).
    let config = CarsmConfig {
        categories: 5,
        hidden: vec![16, 16],
        critic_steps: 20,
        n_steps: 64,
        target_samples: 100,
        ..CarsmConfig::default()
    };
    let shape = EnvShape {
        obs_dim: 1,
        action_space: env.action_space.clone(),
    };
    let mut agent = Carsm::new(&config, &shape, 11).unwrap();
    let greedy = |agent: &mut Carsm| {
        let (mut action, mut record) = (vec![0.0; 2], vec![0.0; agent.record_width()]);
        let mut rng = Rng::new(0);
        agent
            .act(&[1.0], true, &mut rng, &mut action, &mut record)
            .unwrap();
        action
    };
    let before = greedy(&mut agent);
    for update in 0..60 {
        let rollout = episode_rollout(&mut env, &mut agent, 5, update * 64, 64).unwrap();
        let ctx = UpdateContext {
            envs: &envs,
            seed: 5,
            update,
            first_episode: update * 64,
        };
        agent.train(&rollout, &ctx).unwrap();
    }
    let after = greedy(&mut agent);
    assert_eq!(
        after,
        vec![0.5, 0.5],
        "greedy action {before:?} → {after:?}"
    );
    assert_ne!(
        before, after,
        "the test needs a start away from the optimum"
    );
}

fn request(out: &std::path::Path, steps: u64) -> RunRequest {
    RunRequest {
        algo: "carsm".into(),
        env_id: "CartPole-v1".into(),
        config_text: None,
        overrides: [
            "n_steps=128",
            "critic_steps=3",
            "eval_every=256",
            "checkpoint_every=256",
            "hidden=[16, 16]",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        seed: 2,
        out: out.to_path_buf(),
        max_wall_secs: None,
        total_steps: Some(steps),
        episodes: None,
        stop_when_solved: false,
        resume: false,
        progress: Progress::Quiet,
        device: "cpu".into(),
    }
}

fn metrics(dir: &std::path::Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv")).unwrap()
}

#[test]
fn carsm_metrics_are_identical_with_one_and_two_threads_and_after_a_resume() {
    let dir = tempfile::tempdir().unwrap();
    let mut outputs = Vec::new();
    for threads in [1, 2] {
        let out = dir.path().join(format!("t{threads}"));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| run(&request(&out, 1024)).unwrap());
        outputs.push(metrics(&out));
    }
    assert_eq!(outputs[0].lines().count(), 5, "{}", outputs[0]);
    assert_eq!(
        outputs[0], outputs[1],
        "metrics differ between 1 and 2 threads"
    );
    // Interrupted at 512 steps (the replay buffer, targets and λ are in the
    // checkpoint), then resumed.
    let part = dir.path().join("part");
    run(&request(&part, 512)).unwrap();
    let mut resumed = request(&part, 1024);
    resumed.resume = true;
    run(&resumed).unwrap();
    assert_eq!(metrics(&part), outputs[0], "resumed run differs");
}

#[test]
fn carsm_rejects_bad_settings_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let with = |set: &str| -> TrainError {
        let mut r = request(&dir.path().join("x"), 256);
        r.overrides.push(set.into());
        run(&r).unwrap_err()
    };
    assert!(with("categories=1").to_string().contains("categories"));
    assert!(with("tau=1.5").to_string().contains("tau"));
    let e = with("linear_lr_decay=true").to_string();
    assert!(e.contains("total_steps"), "{e}");
}
