//! The Box2D tasks against Gymnasium 1.4.0 (pybox2d 2.3.10), from the seeded episodes
//! and random-policy statistics of `scripts/gen_gym_fixtures.py`.
//!
//! What holds, measured (12 seeded episodes per task, up to 400 steps):
//! * LunarLander (both): `reset(seed)` is bit-identical, and every episode stays
//!   bit-identical until its last 1–20 steps, when the lander touches down or crashes;
//!   the first difference there is ≤ 5e-6 in the observation.
//! * BipedalWalker (both): reset observations within 4e-7, the first 10 steps within
//!   3e-5 in 22 of 24 episodes (2e-4 and 4e-3 in the other two), terminations equal
//!   for at least the first 50 steps.
//!
//! wrapped2d bundles Box2D 2.3.1; pybox2d its own copy of the 2.3 sources. They differ
//! in `b2Sweep::Advance` (rounding, used by continuous collision), the polygon–polygon
//! separation search, polygon welding and linear damping (unused here: zero damping).
//! The walker's hips start 0.53 apart and snap together in the first step, with
//! continuous collision against the ground, which is where its ulp-level differences
//! start; we have not isolated which source difference causes them. Both tasks are
//! chaotic, so trajectories drift apart after the first difference. The port is
//! checked by the exact prefixes, these bounds and the random-policy statistics.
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

const IDS: [&str; 4] = [
    "LunarLander-v3",
    "LunarLanderContinuous-v3",
    "BipedalWalker-v3",
    "BipedalWalkerHardcore-v3",
];

/// How one seeded episode compares with Gymnasium's.
struct Comparison {
    len: usize,
    reset_error: f64,
    /// First step whose observation or reward differs, with the observation error.
    first_difference: Option<(usize, f64)>,
    /// Largest observation or reward error over the first 10 steps.
    error_10: f64,
    /// First step whose `terminated` differs.
    termination_mismatch: Option<usize>,
}

fn compare(id: &str, episode: &Value) -> Comparison {
    let mut env = make_unwrapped(id).unwrap();
    let seed = episode["seed"].as_u64().unwrap();
    let obs = env.reset(Some(seed)).unwrap().0.to_vec();
    let max_error = |a: &[f64], b: Vec<f64>| {
        assert_eq!(a.len(), b.len(), "{id}: observation length");
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    let reset_error = max_error(&obs, floats(&episode["reset_obs"]));
    let steps = episode["steps"].as_array().unwrap();
    let (mut first_difference, mut error_10, mut termination_mismatch) = (None, 0.0f64, None);
    for (t, s) in steps.iter().enumerate() {
        let action = &s["action"];
        let tr = match action.as_u64() {
            Some(a) => env.step(Action::Discrete(a as usize)).unwrap(),
            None => env.step(Action::Continuous(&floats(action))).unwrap(),
        };
        let e = max_error(tr.obs, floats(&s["obs"]));
        let er = (tr.reward - s["reward"].as_f64().unwrap()).abs();
        if (e > 0.0 || er > 0.0) && first_difference.is_none() {
            first_difference = Some((t, e));
        }
        if t < 10 {
            error_10 = error_10.max(e).max(er);
        }
        if tr.terminated != s["terminated"].as_bool().unwrap() && termination_mismatch.is_none() {
            termination_mismatch = Some(t);
        }
        if tr.terminated {
            break;
        }
    }
    Comparison {
        len: steps.len(),
        reset_error,
        first_difference,
        error_10,
        termination_mismatch,
    }
}

#[test]
fn lunar_lander_is_bit_identical_until_touchdown() {
    for id in &IDS[..2] {
        let mut report = Vec::new();
        for episode in fixture(id)["seeded_episodes"].as_array().unwrap() {
            let c = compare(id, episode);
            let seed = episode["seed"].as_u64().unwrap();
            assert_eq!(c.reset_error, 0.0, "{id}: reset(seed={seed}) observation");
            if let Some((t, e)) = c.first_difference {
                // A port error (wrong constant, order or sign) shows long before the end.
                assert!(
                    t + 20 >= c.len && e <= 1e-5,
                    "{id} seed {seed}: differs at step {t} of {} by {e:.2e}",
                    c.len
                );
            }
            assert_eq!(c.termination_mismatch, None, "{id} seed {seed}");
            report.push((c.first_difference.map_or(c.len, |d| d.0), c.len));
        }
        println!("{id}: (identical steps, episode length) per seeded episode: {report:?}");
    }
}

#[test]
fn bipedal_walker_tracks_gymnasium_within_the_measured_tolerance() {
    for id in &IDS[2..] {
        let (mut close, mut report) = (0, Vec::new());
        for episode in fixture(id)["seeded_episodes"].as_array().unwrap() {
            let c = compare(id, episode);
            let seed = episode["seed"].as_u64().unwrap();
            assert!(
                c.reset_error <= 1e-6,
                "{id}: reset(seed={seed}) observation off by {:.2e}",
                c.reset_error
            );
            assert!(
                c.error_10 <= 1e-2,
                "{id} seed {seed}: first 10 steps off by {:.2e}",
                c.error_10
            );
            if let Some(t) = c.termination_mismatch {
                assert!(t >= 50, "{id} seed {seed}: termination differs at step {t}");
            }
            close += usize::from(c.error_10 <= 1e-4);
            report.push(format!("{:.0e}/{:.0e}", c.reset_error, c.error_10));
        }
        println!("{id}: reset / first-10-steps error per seeded episode: {report:?}");
        assert!(
            close >= 10,
            "{id}: only {close} of 12 episodes within 1e-4 for 10 steps"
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
