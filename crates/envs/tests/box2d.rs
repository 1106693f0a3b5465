//! LunarLander against Gymnasium 1.4.0 (pybox2d 2.3.10), from the seeded episodes and
//! random-policy statistics of `scripts/gen_gym_fixtures.py`.
//!
//! What holds, measured: `reset(seed)` gives Gymnasium's observation bit for bit
//! (terrain, initial push and the first step all match), and episodes stay
//! bit-identical for their first steps. They then part: wrapped2d bundles Box2D 2.3.1,
//! pybox2d its own build of the 2.3 sources, and at some step (the earliest seen: 16)
//! a velocity differs by ~1e-3; the lander's flight is chaotic, so the trajectories
//! drift apart from there. The port itself is checked by the bit-identical prefix and
//! by the random-policy statistics, which must agree within 4 standard errors.
#![cfg(feature = "box2d")]

use probrl_envs::rollout::random_rollouts;
use probrl_envs::{Action, make_unwrapped};
use serde_json::Value;

fn fixture(id: &str) -> Value {
    let path = format!("{}/tests/fixtures/{id}.json", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

const IDS: [&str; 2] = ["LunarLander-v3", "LunarLanderContinuous-v3"];

#[test]
fn seeded_episodes_start_bit_identical_to_gymnasium() {
    for id in IDS {
        let fx = fixture(id);
        let mut env = make_unwrapped(id).unwrap();
        let mut first_divergence = Vec::new();
        for episode in fx["seeded_episodes"].as_array().unwrap() {
            let seed = episode["seed"].as_u64().unwrap();
            let obs = env.reset(Some(seed)).unwrap().0.to_vec();
            assert_eq!(
                obs,
                floats(&episode["reset_obs"]),
                "{id}: reset(seed={seed}) observation"
            );
            let steps = episode["steps"].as_array().unwrap();
            let mut diverged = None;
            for (t, s) in steps.iter().enumerate() {
                let action = &s["action"];
                let tr = match action.as_u64() {
                    Some(a) => env.step(Action::Discrete(a as usize)).unwrap(),
                    None => env.step(Action::Continuous(&floats(action))).unwrap(),
                };
                let e = tr
                    .obs
                    .iter()
                    .zip(floats(&s["obs"]))
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let er = (tr.reward - s["reward"].as_f64().unwrap()).abs();
                if e > 0.0 || er > 0.0 || tr.terminated != s["terminated"].as_bool().unwrap() {
                    diverged = Some((t, e));
                    break;
                }
            }
            let (t, e) = diverged.unwrap_or((steps.len(), 0.0));
            // A port error (wrong constant, order or sign) shows in the first steps.
            assert!(
                t >= 10,
                "{id} seed {seed}: differs from Gymnasium at step {t} by {e:.2e}"
            );
            first_divergence.push(t);
        }
        println!(
            "{id}: steps until the first difference from Gymnasium, per seeded episode: {first_divergence:?}"
        );
    }
}

#[test]
fn random_policy_statistics_match_gymnasium() {
    for id in IDS {
        let stats = &fixture(id)["random_policy"];
        let n = stats["episodes"].as_f64().unwrap();
        let ours = random_rollouts(id, n as usize, 7).unwrap();
        let (mean_len, sd_len) = ours.length_mean_std();
        let (mean_ret, sd_ret) = ours.return_mean_std();
        for (what, mean, sd) in [("length", mean_len, sd_len), ("return", mean_ret, sd_ret)] {
            let their_mean = stats[format!("mean_{what}")].as_f64().unwrap();
            let their_sd = stats[format!("std_{what}")].as_f64().unwrap();
            let z = (mean - their_mean).abs() / ((sd * sd + their_sd * their_sd) / n).sqrt();
            println!(
                "{id} {what}: ours {mean:.2} ± {sd:.2}, Gymnasium {their_mean:.2} ± {their_sd:.2}, z = {z:.2}"
            );
            assert!(
                z < 4.0,
                "{id}: mean episode {what} {mean:.2} vs Gymnasium's {their_mean:.2} ({z:.1} se)"
            );
        }
    }
}
