//! The MuJoCo tasks against Gymnasium 1.4.0 on the same engine (MuJoCo 3.17.0), from
//! `scripts/gen_mujoco_fixtures.py`: each episode starts from the state Gymnasium had
//! after `reset(seed)` (set with `set_state`) and replays its random actions; every
//! transition's observation, reward, termination and info values are compared.
//! Run with `cargo test -p probrl-envs --features mujoco --test mujoco -- --nocapture`.
#![cfg(feature = "mujoco")]

use probrl_envs::{Action, make_unwrapped};
use serde_json::Value;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

const IDS: [&str; 14] = [
    "HalfCheetah-v4",
    "HalfCheetah-v5",
    "Hopper-v4",
    "Hopper-v5",
    "Walker2d-v4",
    "Walker2d-v5",
    "Swimmer-v4",
    "Swimmer-v5",
    "Reacher-v4",
    "Reacher-v5",
    "Ant-v4",
    "Ant-v5",
    "Humanoid-v4",
    "Humanoid-v5",
];

#[test]
fn transitions_match_gymnasium_on_the_same_engine() {
    for id in IDS {
        let path = format!(
            "{}/tests/fixtures/mujoco/{id}.json",
            env!("CARGO_MANIFEST_DIR")
        );
        let fx: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let mut env = make_unwrapped(id).unwrap();
        let (mut worst_100, mut transitions) = (0.0f64, 0);
        for episode in fx["episodes"].as_array().unwrap() {
            let seed = episode["seed"].as_u64().unwrap();
            env.reset(Some(seed)).unwrap();
            // Reset noise (uniform, and the ziggurat normal of HalfCheetah and Ant) is
            // drawn as Gymnasium draws it: the same state for the same seed.
            assert_eq!(
                env.state(),
                floats(&episode["state"]),
                "{id}: reset(seed={seed})"
            );
            assert_eq!(
                env.observation(),
                floats(&episode["reset_obs"]).as_slice(),
                "{id}: reset obs"
            );
            env.set_state(&floats(&episode["state"])).unwrap();
            for s in episode["steps"].as_array().unwrap() {
                let t = env.step(Action::Continuous(&floats(&s["action"]))).unwrap();
                let rel = |a: f64, b: f64| (a - b).abs() / (1.0 + b.abs());
                let mut e = t
                    .obs
                    .iter()
                    .zip(floats(&s["obs"]))
                    .map(|(a, b)| rel(*a, b))
                    .fold(0.0, f64::max);
                e = e.max(rel(t.reward, s["reward"].as_f64().unwrap()));
                for (key, value) in s["info"].as_object().unwrap() {
                    let ours = t
                        .info
                        .get(key)
                        .unwrap_or_else(|| panic!("{id}: info lacks {key}"));
                    e = e.max(rel(ours, value.as_f64().unwrap()));
                }
                assert_eq!(
                    t.terminated,
                    s["terminated"].as_bool().unwrap(),
                    "{id}: terminated"
                );
                assert_eq!(
                    t.info.entries.len(),
                    s["info"].as_object().unwrap().len(),
                    "{id}: info keys {:?}",
                    t.info.entries
                );
                worst_100 = worst_100.max(e);
                transitions += 1;
            }
        }
        println!("{id}: {transitions} transitions, largest relative error {worst_100:.1e}");
        assert!(
            worst_100 <= 1e-6,
            "{id}: relative error {worst_100:.2e} > 1e-6"
        );
    }
}
