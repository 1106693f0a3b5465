//! End-to-end tests of `probrl env …`, including a replay checked against Gymnasium's
//! own fixture data.

use std::io::Write;
use std::process::{Command, Output, Stdio};

use serde_json::{Value, json};

fn probrl(args: &[&str], stdin: Option<&str>) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run probrl");
    if let Some(text) = stdin {
        child
            .stdin
            .take()
            .unwrap()
            .write_all(text.as_bytes())
            .unwrap();
    }
    child.wait_with_output().unwrap()
}

fn last_json(out: &Output) -> Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().expect("output")).expect("last line is JSON")
}

#[test]
fn list_names_every_env_with_spaces_and_limits() {
    let out = probrl(&["env", "list", "--json"], None);
    assert!(out.status.success());
    let envs = last_json(&out)["envs"].as_array().unwrap().clone();
    let cartpole = envs.iter().find(|e| e["id"] == "CartPole-v1").unwrap();
    assert_eq!(cartpole["max_episode_steps"], 500);
    assert_eq!(cartpole["action_space"], "Discrete(2)");
    assert!(envs.iter().any(|e| e["id"] == "CartPoleContinuous-v0"));
}

#[test]
fn replay_reproduces_a_gymnasium_trajectory() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../envs/tests/fixtures/Acrobot-v1.json"
    );
    let fixture: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let episode = &fixture["episodes"][1];
    let steps = episode["steps"].as_array().unwrap();
    let actions: Vec<Value> = steps.iter().map(|s| s["action"].clone()).collect();
    let request = json!({ "env": "Acrobot-v1", "state": episode["start"], "actions": actions });
    let out = probrl(&["env", "replay"], Some(&request.to_string()));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ours = last_json(&out)["steps"].as_array().unwrap().clone();
    assert_eq!(ours.len(), steps.len());
    for (a, b) in ours.iter().zip(steps) {
        assert_eq!(a["terminated"], b["terminated"]);
        assert_eq!(a["reward"], b["reward"]);
        for (x, y) in a["obs"]
            .as_array()
            .unwrap()
            .iter()
            .zip(b["obs"].as_array().unwrap())
        {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() <= 1e-5 * y.abs().max(1.0), "{x} vs {y}");
        }
    }
}

#[test]
fn replay_stops_after_the_first_terminated_step() {
    // The pole starts beyond the 12° threshold: the first step terminates.
    let request = r#"{"env":"CartPole-v1","state":[0,0,0.3,0],"actions":[1,1,1]}"#;
    let out = probrl(&["env", "replay"], Some(request));
    let steps = last_json(&out)["steps"].as_array().unwrap().clone();
    assert_eq!(steps.len(), 1);
    assert_eq!(steps[0]["terminated"], true);
}

#[test]
fn rollout_reports_episode_statistics() {
    let out = probrl(
        &[
            "env",
            "rollout",
            "CartPole-v1",
            "--policy",
            "random",
            "--episodes",
            "200",
            "--seed",
            "3",
            "--json",
        ],
        None,
    );
    assert!(out.status.success());
    let j = last_json(&out);
    assert_eq!(j["episodes"], 200);
    for key in ["mean_return", "std_return", "mean_length", "std_length"] {
        assert!(j[key].as_f64().is_some(), "{key}");
    }
    // A random CartPole policy lasts about 22 steps (Gymnasium: 22.2 ± 11.3).
    let mean = j["mean_length"].as_f64().unwrap();
    assert!((mean - 22.2).abs() < 4.0 * 11.3 / 200f64.sqrt(), "{mean}");
    let again = last_json(&probrl(
        &[
            "env",
            "rollout",
            "CartPole-v1",
            "--episodes",
            "200",
            "--seed",
            "3",
            "--json",
        ],
        None,
    ));
    assert_eq!(j["mean_return"], again["mean_return"]);
}

#[test]
fn bench_runs_without_python() {
    let out = probrl(
        &[
            "env",
            "bench",
            "CartPole-v1",
            "--secs",
            "0.05",
            "--copies",
            "8",
            "--python",
            "none",
            "--json",
        ],
        None,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = last_json(&out)["rows"].as_array().unwrap().clone();
    assert!(rows[0]["single_steps_per_sec"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_env_input_is_a_clear_error() {
    let cases: [(&[&str], Option<&str>, &str); 7] = [
        (
            &["env", "rollout", "CartPol-v1"],
            None,
            "did you mean CartPole-v1",
        ),
        (
            &["env", "rollout", "CartPole-v1", "--policy", "greedy"],
            None,
            "unknown policy",
        ),
        (
            &["env", "rollout", "CartPole-v1", "--episodes", "0"],
            None,
            "at least 1",
        ),
        (&["env", "replay"], Some("not json"), "not one JSON object"),
        (
            &["env", "replay"],
            Some(r#"{"env":"CartPole-v1","state":[0,0,0],"actions":[]}"#),
            "expected 4 values",
        ),
        (
            &["env", "replay"],
            Some(r#"{"env":"CartPole-v1","state":[0,0,0,0],"actions":[5]}"#),
            "not in 0..2",
        ),
        (
            &["env", "replay"],
            Some(r#"{"env":"Pendulum-v1","state":[0,0],"actions":[[0.5,1]]}"#),
            "has 2 values",
        ),
    ];
    for (args, stdin, message) in cases {
        let out = probrl(args, stdin);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(
            stderr.contains(message),
            "{args:?}: expected `{message}` in {stderr}"
        );
    }
}

#[cfg(feature = "mujoco")]
#[test]
fn replay_of_a_mujoco_state_matches_gymnasium() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../envs/tests/fixtures/mujoco/Hopper-v5.json"
    );
    let fx: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let episode = &fx["episodes"][0];
    let steps = episode["steps"].as_array().unwrap();
    let actions: Vec<Value> = steps.iter().take(20).map(|s| s["action"].clone()).collect();
    let request = json!({ "env": "Hopper-v5", "state": episode["state"], "actions": actions });
    let out = probrl(&["env", "replay"], Some(&request.to_string()));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ours = last_json(&out)["steps"].as_array().unwrap().clone();
    assert_eq!(ours.len(), actions.len().min(steps.len()));
    for (o, s) in ours.iter().zip(steps) {
        assert_eq!(o["obs"], s["obs"]);
        assert_eq!(o["reward"], s["reward"]);
        assert_eq!(o["terminated"], s["terminated"]);
    }
}

#[cfg(feature = "mujoco")]
#[test]
fn mujoco_warnings_print_once_are_silent_under_quiet_and_leave_no_log_file() {
    // HalfCheetah-v5's model carries the deprecated `settotalmass`, which MuJoCo 3.17's
    // own handler printed at every model load and appended to ./MUJOCO_LOG.TXT.
    let dir = tempfile::tempdir().unwrap();
    let train = |out: &str, quiet: bool| {
        let mut args = vec![
            "train",
            "td3",
            "--env",
            "HalfCheetah-v5",
            "--total-steps",
            "200",
            "--set",
            "learning_starts=100",
            "--set",
            "eval_every=200",
            "--set",
            "eval_episodes=1",
            "--out",
            out,
        ];
        if quiet {
            args.push("--quiet");
        }
        let out = Command::new(env!("CARGO_BIN_EXE_probrl"))
            .args(&args)
            .current_dir(dir.path())
            .output()
            .expect("run probrl");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stderr)
            .matches("settotalmass")
            .count()
    };
    assert_eq!(train("loud", false), 1, "the warning, once");
    assert_eq!(train("quiet", true), 0, "nothing under --quiet");
    assert!(!dir.path().join("MUJOCO_LOG.TXT").exists());
}
