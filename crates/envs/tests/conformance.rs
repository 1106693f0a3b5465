//! Conformance with Gymnasium 1.4.0, from the fixtures that
//! `scripts/gen_gym_fixtures.py` writes (regenerate with
//! `.venv/bin/python scripts/gen_gym_fixtures.py`).
//!
//! Tolerance: |ours − Gymnasium's| ≤ 1e-5 · max(1, |Gymnasium's|) for observations,
//! states and rewards of single transitions (the bound), and ≤ 1e-10 along
//! whole trajectories stepped from our own states; termination flags must agree
//! exactly. Measured on the machine that made the fixtures: every transition,
//! trajectory, seeded reset and seeded episode is bit-identical (error 0), except the
//! single transitions of MountainCarContinuous (6e-8: its Gymnasium state is float32
//! after a step, while a state set from outside is float64). The bounds leave room for
//! another platform's libm. The tests print the largest error they met.

use probrl_envs::rollout::{RandomPolicy, RolloutStats};
use probrl_envs::{Action, Env, make, make_unwrapped};
use probrl_rng::Rng;
use serde_json::Value;

const IDS: [&str; 5] = [
    "CartPole-v1",
    "Acrobot-v1",
    "MountainCar-v0",
    "MountainCarContinuous-v0",
    "Pendulum-v1",
];
const TRANSITION_TOLERANCE: f64 = 1e-5;
const TRAJECTORY_TOLERANCE: f64 = 1e-10;

fn fixture(id: &str) -> Value {
    let path = format!("{}/tests/fixtures/{id}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Largest scaled error between two vectors.
fn error(ours: &[f64], theirs: &[f64]) -> f64 {
    assert_eq!(ours.len(), theirs.len());
    ours.iter()
        .zip(theirs)
        .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
        .fold(0.0, f64::max)
}

fn step_with(env: &mut dyn Env, action: &Value) -> (Vec<f64>, f64, bool) {
    let t = if let Some(a) = action.as_u64() {
        env.step(Action::Discrete(a as usize)).unwrap()
    } else {
        let values = floats(action);
        env.step(Action::Continuous(&values)).unwrap()
    };
    (t.obs.to_vec(), t.reward, t.terminated)
}

/// Compares one step; returns the largest error.
fn compare(id: &str, where_: &str, env: &mut dyn Env, step: &Value, tolerance: f64) -> f64 {
    let (obs, reward, terminated) = step_with(env, &step["action"]);
    let e_obs = error(&obs, &floats(&step["obs"]));
    let e_state = error(&env.state(), &floats(&step["next_state"]));
    let e_reward = error(&[reward], &[step["reward"].as_f64().unwrap()]);
    let worst = e_obs.max(e_state).max(e_reward);
    assert!(
        worst <= tolerance,
        "{id} {where_}: error {worst:.3e} (obs {e_obs:.1e}, state {e_state:.1e}, reward {e_reward:.1e})"
    );
    assert_eq!(
        terminated,
        step["terminated"].as_bool().unwrap(),
        "{id} {where_}: terminated differs"
    );
    worst
}

#[test]
fn every_transition_matches_gymnasium() {
    for id in IDS {
        let fx = fixture(id);
        let mut env = make_unwrapped(id).unwrap();
        let mut worst = 0.0f64;
        let mut count = 0;
        for (e, episode) in fx["episodes"].as_array().unwrap().iter().enumerate() {
            for (t, step) in episode["steps"].as_array().unwrap().iter().enumerate() {
                env.set_state(&floats(&step["state"])).unwrap();
                worst = worst.max(compare(
                    id,
                    &format!("episode {e} step {t}"),
                    env.as_mut(),
                    step,
                    TRANSITION_TOLERANCE,
                ));
                count += 1;
            }
        }
        println!("{id}: {count} transitions, largest scaled error {worst:.2e}");
    }
}

#[test]
fn whole_trajectories_match_gymnasium() {
    // Stepping on from our own states (not Gymnasium's) checks that errors do not grow.
    for id in IDS {
        let fx = fixture(id);
        let mut env = make_unwrapped(id).unwrap();
        let mut worst = 0.0f64;
        for (e, episode) in fx["episodes"].as_array().unwrap().iter().enumerate() {
            env.set_state(&floats(&episode["start"])).unwrap();
            for (t, step) in episode["steps"].as_array().unwrap().iter().enumerate() {
                worst = worst.max(compare(
                    id,
                    &format!("trajectory {e} step {t}"),
                    env.as_mut(),
                    step,
                    TRAJECTORY_TOLERANCE,
                ));
            }
        }
        println!("{id}: trajectories, largest scaled error {worst:.2e}");
    }
}

#[test]
fn random_policy_statistics_match_gymnasium_reset_distribution() {
    for id in IDS {
        let stats = &fixture(id)["random_policy"];
        let n = stats["episodes"].as_f64().unwrap();
        let mut env = make(id).unwrap();
        let mut policy = RandomPolicy::new(env.action_space());
        let mut rng = Rng::new(99);
        let mut stats_ours = RolloutStats {
            returns: Vec::new(),
            lengths: Vec::new(),
            wall_secs: 0.0,
        };
        // Gymnasium's statistics reset every episode with its own seed; so do we.
        for e in 0..n as u64 {
            env.reset(Some(e)).unwrap();
            let (mut length, mut total) = (0usize, 0.0);
            loop {
                let t = policy.step(env.as_mut(), &mut rng).unwrap();
                length += 1;
                total += t.reward;
                if t.terminated || t.truncated {
                    break;
                }
            }
            stats_ours.lengths.push(length);
            stats_ours.returns.push(total);
        }
        for (what, (mean, sd)) in [
            ("length", stats_ours.length_mean_std()),
            ("return", stats_ours.return_mean_std()),
        ] {
            let their_mean = stats[format!("mean_{what}")].as_f64().unwrap();
            let their_sd = stats[format!("std_{what}")].as_f64().unwrap();
            let se = ((sd * sd + their_sd * their_sd) / n).sqrt();
            let z = if se == 0.0 {
                if mean == their_mean {
                    0.0
                } else {
                    f64::INFINITY
                }
            } else {
                (mean - their_mean).abs() / se
            };
            println!(
                "{id} {what}: ours {mean:.3} ± {sd:.3}, Gymnasium {their_mean:.3} ± {their_sd:.3}, z = {z:.2}"
            );
            assert!(
                z < 4.0,
                "{id}: mean episode {what} {mean} vs Gymnasium's {their_mean} ({z:.1} standard errors)"
            );
        }
    }
}

#[test]
fn seeded_resets_and_episodes_equal_gymnasium_bit_for_bit() {
    // Same seed, same NumPy PCG64 stream, same start state: the whole episode must be
    // identical (to the last bit for the start, within the trajectory tolerance after).
    for id in IDS {
        let fx = fixture(id);
        let mut env = make(id).unwrap();
        for reset in fx["resets"].as_array().unwrap() {
            let seed = reset["seed"].as_u64().unwrap();
            let obs = env.reset(Some(seed)).unwrap().0.to_vec();
            assert_eq!(
                obs,
                floats(&reset["obs"]),
                "{id} reset(seed={seed}) observation"
            );
            assert_eq!(
                env.state(),
                floats(&reset["state"]),
                "{id} reset(seed={seed}) state"
            );
        }
        let episode = &fx["seeded_episode"];
        env.reset(Some(episode["seed"].as_u64().unwrap())).unwrap();
        let mut worst = 0.0f64;
        for (t, step) in episode["steps"].as_array().unwrap().iter().enumerate() {
            let (obs, reward, terminated) = step_with(env.as_mut(), &step["action"]);
            let e = error(&obs, &floats(&step["obs"]))
                .max(error(&[reward], &[step["reward"].as_f64().unwrap()]));
            assert!(
                e <= TRAJECTORY_TOLERANCE,
                "{id} seeded episode step {t}: error {e:.2e}"
            );
            assert_eq!(
                terminated,
                step["terminated"].as_bool().unwrap(),
                "{id} seeded step {t}"
            );
            worst = worst.max(e);
        }
        println!("{id}: 50 seeded resets identical, seeded episode largest error {worst:.2e}");
    }
}
