//! The Gymnasium bridge (`--features gymnasium`, needs `.venv` from ./setup.sh):
//! `gym:CartPole-v1` and the native `CartPole-v1` must give the same episode for the
//! same seed and actions, bit for bit.
#![cfg(feature = "gymnasium")]

use probrl_envs::{Action, Space, make};

#[test]
fn bridged_and_native_cartpole_agree_bit_for_bit() {
    let mut native = make("CartPole-v1").unwrap();
    let mut bridged = make("gym:CartPole-v1").unwrap();
    assert_eq!(bridged.action_space(), &Space::Discrete { n: 2 });
    assert_eq!(native.observation_space(), bridged.observation_space());
    for seed in [0u64, 7, 123] {
        assert_eq!(
            native.reset(Some(seed)).unwrap().0,
            bridged.reset(Some(seed)).unwrap().0
        );
        for t in 0..500 {
            let a = Action::Discrete((t * 7 + seed as usize) % 3 % 2);
            let n = native.step(a).unwrap();
            let (n_obs, n_r, n_term, n_trunc) =
                (n.obs.to_vec(), n.reward, n.terminated, n.truncated);
            let b = bridged.step(a).unwrap();
            assert_eq!(
                (n_obs.as_slice(), n_r, n_term, n_trunc),
                (b.obs, b.reward, b.terminated, b.truncated),
                "seed {seed} step {t}"
            );
            if n_term || n_trunc {
                break;
            }
        }
    }
}

#[test]
fn any_gymnasium_env_runs_and_snapshots_restore() {
    let mut taxi = make("gym:Taxi-v4").unwrap();
    assert_eq!(taxi.action_space(), &Space::Discrete { n: 6 });
    taxi.reset(Some(1)).unwrap();
    let snapshot = taxi.snapshot();
    let first: Vec<Vec<f64>> = (0..20)
        .map(|i| taxi.step(Action::Discrete(i % 6)).unwrap().obs.to_vec())
        .collect();
    taxi.restore(&snapshot).unwrap();
    let second: Vec<Vec<f64>> = (0..20)
        .map(|i| taxi.step(Action::Discrete(i % 6)).unwrap().obs.to_vec())
        .collect();
    assert_eq!(first, second);
    assert!(matches!(
        taxi.step(Action::Discrete(6)),
        Err(probrl_envs::EnvError::InvalidAction(_))
    ));
    assert!(make("gym:NoSuchEnv-v0").is_err());
}

#[test]
fn unseeded_resets_continue_the_same_stream_as_gymnasium() {
    let stats = |id: &str| {
        probrl_envs::rollout::random_rollouts(id, 100, 1)
            .unwrap()
            .lengths
    };
    assert_eq!(stats("CartPole-v1"), stats("gym:CartPole-v1"));
}

/// With MuJoCo too: the native and bridged Humanoid-v5 agree on whole seeded episodes,
/// `info` (scalars and the tendon arrays) included.
#[cfg(feature = "mujoco")]
#[test]
fn bridged_and_native_humanoid_agree_including_info_arrays() {
    let mut native = make("Humanoid-v5").unwrap();
    let mut bridged = make("gym:Humanoid-v5").unwrap();
    let (obs, info) = native.reset(Some(3)).unwrap();
    let (obs, info) = (obs.to_vec(), info.clone());
    let (b_obs, b_info) = bridged.reset(Some(3)).unwrap();
    assert_eq!((obs.as_slice(), &info), (b_obs, b_info));
    assert_eq!(info.get_array("tendon_length").map(<[f64]>::len), Some(2));
    let dim = native.action_space().flat_dim();
    for t in 0..50 {
        let action: Vec<f64> = (0..dim)
            .map(|i| ((t * 31 + i * 7) % 9) as f64 / 10.0 - 0.4)
            .collect();
        let n = native.step(Action::Continuous(&action)).unwrap();
        let (n_obs, n_r, n_term, n_info) = (n.obs.to_vec(), n.reward, n.terminated, n.info.clone());
        let b = bridged.step(Action::Continuous(&action)).unwrap();
        assert_eq!(
            (n_obs.as_slice(), n_r, n_term),
            (b.obs, b.reward, b.terminated),
            "step {t}"
        );
        assert_eq!(&n_info, b.info, "step {t}");
        if n_term {
            break;
        }
    }
}
