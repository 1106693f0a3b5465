//! Behaviour of the API: snapshots, time limits, discretisation, vectorised stepping and
//! bad input.

use probrl_envs::rollout::RandomPolicy;
use probrl_envs::{
    Action, DiscretizeActions, Env, EnvError, Space, VecEnv, make, make_unwrapped, registry,
};
use probrl_rng::Rng;

/// Runs `steps` random actions and records every observation and reward.
fn random_rollout(env: &mut dyn Env, rng: &mut Rng, steps: usize) -> Vec<f64> {
    let mut policy = RandomPolicy::new(env.action_space());
    let mut trace = Vec::new();
    for _ in 0..steps {
        let t = policy.step(env, rng).unwrap();
        trace.extend_from_slice(t.obs);
        trace.push(t.reward);
        trace.push(f64::from(u8::from(t.terminated)) + 2.0 * f64::from(u8::from(t.truncated)));
        if t.terminated || t.truncated {
            env.reset(None).unwrap();
        }
    }
    trace
}

#[test]
fn restoring_a_snapshot_replays_bit_for_bit() {
    for spec in registry() {
        let mut env = make(spec.id).unwrap();
        env.reset(Some(3)).unwrap();
        let mut rng = Rng::new(1);
        random_rollout(env.as_mut(), &mut rng, 37);
        let snapshot = env.snapshot();
        let policy_state = rng.clone();
        let first = random_rollout(env.as_mut(), &mut rng, 600);
        env.restore(&snapshot).unwrap();
        let second = random_rollout(env.as_mut(), &mut policy_state.clone(), 600);
        assert_eq!(first.len(), second.len());
        assert!(
            first
                .iter()
                .zip(&second)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{}: replay after restore differs",
            spec.id
        );
        // A snapshot of another kind of environment is rejected, not misread.
        let other = make_unwrapped(if spec.id == "Pendulum-v1" {
            "CartPole-v1"
        } else {
            "Pendulum-v1"
        })
        .unwrap();
        assert!(matches!(
            env.restore(&other.snapshot()),
            Err(EnvError::WrongSnapshot(_))
        ));
    }
}

#[test]
fn same_seed_same_episodes() {
    for spec in registry() {
        let run = |seed| {
            let mut env = make(spec.id).unwrap();
            let mut trace = env.reset(Some(seed)).unwrap().0.to_vec();
            trace.extend(random_rollout(env.as_mut(), &mut Rng::new(5), 300));
            trace
        };
        assert_eq!(run(11), run(11), "{}", spec.id);
        assert_ne!(run(11), run(12), "{}", spec.id);
    }
}

#[test]
fn time_limits_truncate_at_the_registered_step() {
    let mut env = make("Pendulum-v1").unwrap(); // never terminates
    env.reset(Some(0)).unwrap();
    for step in 1..=200 {
        let t = env.step(Action::Continuous(&[0.0])).unwrap();
        assert!(!t.terminated);
        assert_eq!(t.truncated, step == 200, "step {step}");
    }
    let limits: Vec<(&str, Option<usize>)> = registry()
        .iter()
        .map(|s| (s.id, s.max_episode_steps))
        .collect();
    assert!(limits.contains(&("CartPole-v0", Some(200))));
    assert!(limits.contains(&("CartPole-v1", Some(500))));
    assert!(limits.contains(&("MountainCarContinuous-v0", Some(999))));
    #[cfg(feature = "box2d")]
    assert!(limits.contains(&("BipedalWalker-v3", Some(1600))));
    #[cfg(feature = "box2d")]
    assert!(limits.contains(&("BipedalWalkerHardcore-v3", Some(2000))));
}

#[test]
fn discretised_actions_are_evenly_spaced_and_drive_the_env() {
    let env = DiscretizeActions::new(make("MountainCarContinuous-v0").unwrap(), 5).unwrap();
    let values: Vec<f64> = (0..5).map(|i| env.value(0, i)).collect();
    assert_eq!(values, vec![-1.0, -0.5, 0.0, 0.5, 1.0]); // (−C+1)/(C−1), …, 1
    assert_eq!(env.action_space(), &Space::MultiDiscrete { nvec: vec![5] });
    // Bin i must act exactly like the continuous action it stands for.
    let mut discrete = DiscretizeActions::new(make("Pendulum-v1").unwrap(), 11).unwrap();
    let mut continuous = make("Pendulum-v1").unwrap();
    discrete.reset(Some(4)).unwrap();
    continuous.reset(Some(4)).unwrap();
    for i in [0usize, 3, 10, 5] {
        let a = discrete
            .step(Action::MultiDiscrete(&[i]))
            .unwrap()
            .obs
            .to_vec();
        let b = continuous
            .step(Action::Continuous(&[-2.0 + 0.4 * i as f64]))
            .unwrap()
            .obs
            .to_vec();
        assert_eq!(a, b);
    }
    assert!(DiscretizeActions::new(make("CartPole-v1").unwrap(), 5).is_err()); // not a Box
    assert!(discrete.step(Action::MultiDiscrete(&[11])).is_err());
}

#[test]
fn vector_env_is_identical_for_any_thread_count() {
    // `parallel_above` zero hands every step to the helper threads; the default lets
    // cheap CartPole steps run on the calling thread.
    let run = |threads: usize, always_parallel: bool| {
        let mut envs = VecEnv::with_threads("CartPole-v1", 16, threads).unwrap();
        if always_parallel {
            envs.set_parallel_above(std::time::Duration::ZERO);
        }
        assert_eq!(envs.threads(), threads);
        envs.reset(Some(7)).unwrap();
        let mut rng = Rng::new(3);
        let mut trace = Vec::new();
        for _ in 0..400 {
            let actions: Vec<Action<'_>> =
                (0..16).map(|_| Action::Discrete(rng.below(2))).collect();
            envs.step(&actions).unwrap();
            trace.extend_from_slice(envs.observations());
            trace.extend_from_slice(envs.rewards());
            for i in 0..16 {
                if let Some(last) = envs.final_observation(i) {
                    trace.extend_from_slice(last);
                }
            }
        }
        trace
    };
    let one = run(1, false);
    for threads in [2, 3, 4] {
        assert_eq!(one, run(threads, true), "{threads} threads, parallel");
        assert_eq!(one, run(threads, false), "{threads} threads, adaptive");
    }
}

/// An environment that panics on its third step.
struct Fragile {
    space: Space,
    obs: Vec<f64>,
    info: probrl_envs::Info,
    steps: usize,
}

impl Env for Fragile {
    fn observation_space(&self) -> &Space {
        &self.space
    }
    fn action_space(&self) -> &Space {
        &self.space
    }
    fn reset(&mut self, _seed: Option<u64>) -> Result<(&[f64], &probrl_envs::Info), EnvError> {
        self.steps = 0;
        Ok((&self.obs, &self.info))
    }
    fn step(&mut self, _action: Action<'_>) -> Result<probrl_envs::Transition<'_>, EnvError> {
        self.steps += 1;
        assert!(self.steps < 3, "fragile environment broke");
        probrl_envs::Transition::checked(&self.obs, 0.0, false, &self.info)
    }
    fn observation(&self) -> &[f64] {
        &self.obs
    }
    fn snapshot(&self) -> probrl_envs::Snapshot {
        probrl_envs::Snapshot::new(self.steps)
    }
    fn restore(&mut self, snapshot: &probrl_envs::Snapshot) -> Result<(), EnvError> {
        self.steps = *snapshot.downcast::<usize>()?;
        Ok(())
    }
    fn state(&self) -> Vec<f64> {
        self.obs.clone()
    }
    fn set_state(&mut self, _state: &[f64]) -> Result<(), EnvError> {
        Ok(())
    }
}

#[test]
fn vector_env_reports_errors_and_panics_of_helper_copies() {
    let mut envs = VecEnv::with_threads("CartPole-v1", 4, 2).unwrap();
    envs.set_parallel_above(std::time::Duration::ZERO);
    envs.reset(Some(0)).unwrap();
    let mut actions = vec![Action::Discrete(0); 4];
    actions[3] = Action::Discrete(5); // copy 3 is stepped by the helper
    let err = envs.step(&actions).unwrap_err();
    assert!(matches!(err, EnvError::InvalidAction(_)), "{err}");
    assert!(envs.step(&[Action::Discrete(0); 4]).is_ok());

    let space = Space::Box {
        low: vec![-1.0],
        high: vec![1.0],
        dtype: probrl_envs::Dtype::F64,
    };
    let fragile = |_| -> Box<dyn Env> {
        Box::new(Fragile {
            space: space.clone(),
            obs: vec![0.0],
            info: Default::default(),
            steps: 0,
        })
    };
    let mut envs = VecEnv::from_envs_with_threads((0..4).map(fragile).collect(), 2).unwrap();
    envs.set_parallel_above(std::time::Duration::ZERO);
    envs.reset(None).unwrap();
    let action = [0.5];
    let actions = vec![Action::Continuous(&action); 4];
    envs.step(&actions).unwrap();
    envs.step(&actions).unwrap();
    let err = envs.step(&actions).unwrap_err();
    assert!(err.to_string().contains("panicked"), "{err}");
    assert!(VecEnv::from_envs(Vec::new()).is_err());
}

#[test]
fn vector_env_resets_finished_episodes_and_keeps_their_last_observation() {
    let mut envs = VecEnv::new("CartPole-v1", 2).unwrap();
    envs.reset(Some(0)).unwrap();
    let mut finished = 0;
    for _ in 0..200 {
        envs.step(&[Action::Discrete(1), Action::Discrete(1)])
            .unwrap(); // always push right: falls fast
        for i in 0..2 {
            if envs.terminated()[i] {
                finished += 1;
                let last = envs.final_observation(i).unwrap();
                assert!(
                    last[0].abs() > 2.4 || last[2].abs() > 0.2094,
                    "terminal obs {last:?}"
                );
                // The observation returned is the new episode's first (|x| ≤ 0.05).
                assert!(envs.observations()[i * 4].abs() <= 0.05);
            }
        }
    }
    assert!(finished > 10);
    assert!(envs.step(&[Action::Discrete(1)]).is_err());
}

#[test]
fn bad_input_is_an_error_not_a_clip_or_a_panic() {
    let mut env = make("CartPole-v1").unwrap();
    assert_eq!(
        env.step(Action::Discrete(0)).unwrap_err(),
        EnvError::NotReset
    );
    env.reset(Some(0)).unwrap();
    assert!(matches!(
        env.step(Action::Discrete(2)),
        Err(EnvError::InvalidAction(_))
    ));
    assert!(matches!(
        env.step(Action::Continuous(&[1.0])),
        Err(EnvError::InvalidAction(_))
    ));
    let mut pendulum = make("Pendulum-v1").unwrap();
    pendulum.reset(Some(0)).unwrap();
    assert!(matches!(
        pendulum.step(Action::Continuous(&[f64::NAN])),
        Err(EnvError::InvalidAction(_))
    ));
    assert!(matches!(
        pendulum.step(Action::Continuous(&[0.0, 1.0])),
        Err(EnvError::InvalidAction(_))
    ));
    // Out-of-box continuous actions are clipped, as Gymnasium's Pendulum clips them.
    let mut a = make("Pendulum-v1").unwrap();
    let mut b = make("Pendulum-v1").unwrap();
    a.reset(Some(1)).unwrap();
    b.reset(Some(1)).unwrap();
    assert_eq!(
        a.step(Action::Continuous(&[7.5])).unwrap().obs,
        b.step(Action::Continuous(&[2.0])).unwrap().obs
    );
    assert!(matches!(
        env.set_state(&[0.0, 0.0]),
        Err(EnvError::InvalidState(_))
    ));
    assert!(matches!(
        env.set_state(&[0.0, f64::INFINITY, 0.0, 0.0]),
        Err(EnvError::InvalidState(_))
    ));
    match make("CartPole-v2") {
        Err(EnvError::UnknownId { close, .. }) => {
            assert!(close.contains(&"CartPole-v1".to_string()), "{close:?}")
        }
        other => panic!("expected UnknownId, got {:?}", other.map(|_| ())),
    }
    let message = make("cartpol").err().unwrap().to_string();
    assert!(message.contains("did you mean"), "{message}");
}

#[cfg(not(feature = "mujoco"))]
#[test]
fn mujoco_ids_without_the_feature_say_how_to_install_it() {
    let e = make("HalfCheetah-v5").err().unwrap().to_string();
    assert!(
        e.contains("setup.sh") && e.contains("--features mujoco"),
        "{e}"
    );
}
