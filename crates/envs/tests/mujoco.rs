//! The MuJoCo tasks against Gymnasium 1.4.0 on the same engine (MuJoCo 3.17.0), from
//! `scripts/gen_mujoco_fixtures.py`: each episode starts from the state Gymnasium had
//! after `reset(seed)` (set with `set_state`) and replays its random actions; every
//! transition's observation, reward, termination and info (scalars and arrays) must be
//! Gymnasium's bit for bit, as must the seeded reset's state, observation and info.
//! Run with `cargo test -p probrl-envs --features mujoco --test mujoco -- --nocapture`.
#![cfg(feature = "mujoco")]

use probrl_envs::{Action, Info, make_unwrapped};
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

/// Checks an `info` against Gymnasium's, keys and values, scalars and arrays, exactly.
fn assert_info_eq(ours: &Info, scalars: &Value, arrays: &Value, what: &str) {
    let scalars = scalars.as_object().unwrap();
    let arrays = arrays.as_object().unwrap();
    let mut our_keys: Vec<&str> = ours.entries.iter().map(|(k, _)| *k).collect();
    let mut keys: Vec<&str> = scalars.keys().map(String::as_str).collect();
    our_keys.sort_unstable();
    keys.sort_unstable();
    assert_eq!(our_keys, keys, "{what}: info keys");
    for (key, value) in scalars {
        assert_eq!(ours.get(key), value.as_f64(), "{what}: info[{key}]");
    }
    assert_eq!(ours.arrays.len(), arrays.len(), "{what}: info arrays");
    for (key, values) in arrays {
        assert_eq!(
            ours.get_array(key),
            Some(floats(values).as_slice()),
            "{what}: info[{key}]"
        );
    }
}

#[test]
fn transitions_match_gymnasium_bit_for_bit_on_the_same_engine() {
    for id in IDS {
        let path = format!(
            "{}/tests/fixtures/mujoco/{id}.json",
            env!("CARGO_MANIFEST_DIR")
        );
        let fx: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let mut env = make_unwrapped(id).unwrap();
        let mut transitions = 0;
        for episode in fx["episodes"].as_array().unwrap() {
            let seed = episode["seed"].as_u64().unwrap();
            // Reset noise (uniform, and the ziggurat normal of HalfCheetah and Ant) is
            // drawn as Gymnasium draws it: the same state for the same seed.
            let (obs, info) = env.reset(Some(seed)).unwrap();
            let what = format!("{id}: reset(seed={seed})");
            assert_eq!(obs, floats(&episode["reset_obs"]).as_slice(), "{what}");
            assert_info_eq(
                info,
                &episode["reset_info"],
                &episode["reset_info_arrays"],
                &what,
            );
            assert_eq!(env.state(), floats(&episode["state"]), "{what}");
            env.set_state(&floats(&episode["state"])).unwrap();
            for (i, s) in episode["steps"].as_array().unwrap().iter().enumerate() {
                let t = env.step(Action::Continuous(&floats(&s["action"]))).unwrap();
                let what = format!("{id}: seed {seed}, step {i}");
                assert_eq!(t.obs, floats(&s["obs"]).as_slice(), "{what}: obs");
                assert_eq!(Some(t.reward), s["reward"].as_f64(), "{what}: reward");
                assert_eq!(
                    Some(t.terminated),
                    s["terminated"].as_bool(),
                    "{what}: terminated"
                );
                assert_info_eq(t.info, &s["info"], &s["info_arrays"], &what);
                transitions += 1;
            }
        }
        println!("{id}: {transitions} transitions bit-identical");
    }
}
