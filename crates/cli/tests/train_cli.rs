//! End-to-end tests of `probrl train` and `probrl plot`: the summary line, the run
//! directory, bad input, and a run killed mid-way then resumed.

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn probrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(args)
        .output()
        .expect("run probrl")
}

fn last_json(out: &Output) -> Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().expect("output")).expect("last line is JSON")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

#[test]
fn train_writes_a_run_directory_and_a_summary_line() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("run");
    let out = probrl(&[
        "train",
        "arsm-mc",
        "--env",
        "CartPole-v1",
        "--seed",
        "1",
        "--episodes",
        "12",
        "--out",
        out_dir.to_str().unwrap(),
        "--set",
        "checkpoint_every=5",
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let summary = last_json(&out);
    for key in [
        "algo",
        "env",
        "seed",
        "episodes",
        "env_steps",
        "wall_secs",
        "solved",
        "solved_wall_secs",
        "final_mean_return_100",
    ] {
        assert!(summary.get(key).is_some(), "summary lacks {key}: {summary}");
    }
    assert_eq!(summary["episodes"], 12);
    assert_eq!(summary["solved"], false);
    assert!(summary["solved_wall_secs"].is_null());
    for file in [
        "config.toml",
        "run.json",
        "metrics.csv",
        "timing.csv",
        "hosts.csv",
        "checkpoint.safetensors",
    ] {
        assert!(out_dir.join(file).exists(), "{file} missing");
    }
    let config = std::fs::read_to_string(out_dir.join("config.toml")).unwrap();
    assert!(config.contains("checkpoint_every = 5") && config.contains("max_rollouts = 16"));
    let events = std::fs::read_dir(&out_dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("events.out.tfevents")
        })
        .count();
    assert_eq!(events, 1);
    assert_eq!(
        std::fs::read_to_string(out_dir.join("metrics.csv"))
            .unwrap()
            .lines()
            .count(),
        13
    );
    // Quiet means only the summary on stdout and nothing on stderr.
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 1);
    assert!(out.stderr.is_empty(), "{}", stderr(&out));

    let plots = dir.path().join("plots");
    let out = probrl(&[
        "plot",
        out_dir.to_str().unwrap(),
        "--out",
        plots.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(plots.join("fig2.3.png").exists() && plots.join("fig2.3.svg").exists());
}

#[test]
fn step_based_training_summary_and_learning_curves() {
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for (algo, seed) in [("sac", "0"), ("sac", "1"), ("td3", "0")] {
        let out_dir = dir.path().join(format!("{algo}{seed}"));
        let out = probrl(&[
            "train",
            algo,
            "--env",
            "Pendulum-v1",
            "--seed",
            seed,
            "--total-steps",
            "400",
            "--set",
            "hidden=[16, 16]",
            "--set",
            "learning_starts=100",
            "--set",
            "batch_size=16",
            "--set",
            "eval_every=200",
            "--set",
            "eval_episodes=1",
            "--quiet",
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let summary = last_json(&out);
        for key in [
            "final_eval_return",
            "best_eval_return",
            "env_steps",
            "steps_per_second",
            "final_mean_return_100",
        ] {
            assert!(summary.get(key).is_some(), "{key} missing from {summary}");
        }
        assert_eq!(summary["env_steps"], 400);
        runs.push(out_dir);
    }
    let plots = dir.path().join("plots");
    let mut args = vec!["plot".to_string()];
    args.extend(runs.iter().map(|r| r.display().to_string()));
    args.extend(["--out".to_string(), plots.display().to_string()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = probrl(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        plots.join("learning_curves.png").exists() && plots.join("learning_curves.svg").exists()
    );
    // --show-config documents every key; --episodes is refused for a step budget.
    let out = probrl(&["train", "sac", "--show-config"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success()
            && text.contains("tau = 0.005")
            && text.contains("Soft target update rate"),
        "{text}"
    );
    let out = probrl(&[
        "train",
        "td3",
        "--env",
        "Pendulum-v1",
        "--episodes",
        "3",
        "--quiet",
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert!(
        !out.status.success() && stderr(&out).contains("--total-steps"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("x");
    let out_dir = out_dir.to_str().unwrap();
    let cases: [(&[&str], &str); 5] = [
        (
            &["train", "arsm", "--env", "CartPole-v1", "--out", out_dir],
            "did you mean `arsm-mc`",
        ),
        (
            &["train", "a2c", "--env", "CartPole-v9", "--out", out_dir],
            "CartPole-v1",
        ),
        (
            &[
                "train",
                "a2c",
                "--env",
                "CartPole-v1",
                "--set",
                "learnig_rate=1",
                "--out",
                out_dir,
            ],
            "did you mean `learning_rate`",
        ),
        (
            &[
                "train",
                "a2c",
                "--env",
                "CartPole-v1",
                "--set",
                "gamma=1.5",
                "--out",
                out_dir,
            ],
            "gamma",
        ),
        (
            &["train", "arsm-mc", "--env", "Pendulum-v1", "--out", out_dir],
            "Discrete action space",
        ),
    ];
    for (args, expected) in cases {
        let out = probrl(args);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(
            stderr(&out).contains(expected),
            "{args:?}: {}",
            stderr(&out)
        );
        assert!(
            !stderr(&out).contains("panicked"),
            "{args:?}: {}",
            stderr(&out)
        );
    }
}

/// Runs `args` (with `--out DIR` appended) to the end, and again killed with SIGKILL
/// once its first checkpoint exists, then resumed: both `metrics.csv` must agree.
fn kill_and_resume(args: &[&str], done: (&str, u64)) {
    let dir = tempfile::tempdir().unwrap();
    let with_out = |out: &std::path::Path| -> Vec<String> {
        let mut v: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        v.extend(["--quiet".into(), "--out".into(), out.display().to_string()]);
        v
    };
    let whole = dir.path().join("whole");
    let out = Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(with_out(&whole))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));

    let killed = dir.path().join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(with_out(&killed))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once a checkpoint exists and before it finishes.
    let start = Instant::now();
    while !killed.join("checkpoint.safetensors").exists()
        && start.elapsed() < Duration::from_secs(60)
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let mut resume = with_out(&killed);
    resume.push("--resume".into());
    let out = Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(&resume)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(last_json(&out)[done.0], done.1);
    assert_eq!(
        std::fs::read_to_string(killed.join("metrics.csv")).unwrap(),
        std::fs::read_to_string(whole.join("metrics.csv")).unwrap()
    );
}

#[test]
fn a_killed_run_resumes_to_the_uninterrupted_result() {
    kill_and_resume(
        &[
            "train",
            "arsm-mc",
            "--env",
            "LunarLander-v3",
            "--seed",
            "4",
            "--episodes",
            "40",
            "--set",
            "max_rollouts=64",
            "--set",
            "checkpoint_every=3",
        ],
        ("episodes", 40),
    );
}

#[test]
fn a_killed_off_policy_run_resumes_to_the_uninterrupted_result() {
    // The checkpoint holds the replay buffer and each environment's episode so far.
    kill_and_resume(
        &[
            "train",
            "sac",
            "--env",
            "Pendulum-v1",
            "--seed",
            "2",
            "--total-steps",
            "3000",
            "--set",
            "hidden=[32, 32]",
            "--set",
            "learning_starts=100",
            "--set",
            "batch_size=32",
            "--set",
            "eval_every=150",
            "--set",
            "eval_episodes=1",
            "--set",
            "checkpoint_every=300",
        ],
        ("env_steps", 3000),
    );
}

#[test]
fn a_diverging_run_stops_with_a_clear_error_and_keeps_its_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("nan");
    // A learning rate of 1e12 blows the policy up within a few updates.
    let out = probrl(&[
        "train",
        "reinforce",
        "--env",
        "CartPole-v1",
        "--episodes",
        "50",
        "--quiet",
        "--set",
        "learning_rate=1e12",
        "--set",
        "checkpoint_every=1",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("non-finite") && err.contains("last good checkpoint"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let rows = std::fs::read_to_string(out_dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(
        rows >= 1,
        "the run failed before its first update; pick a smaller rate"
    );
    assert!(out_dir.join("checkpoint.safetensors").exists());
}

/// Runs `probrl args`, which must fail with `message` in its stderr (and no panic).
fn refused(args: &[&str], message: &str) {
    let out = probrl(args);
    assert!(!out.status.success(), "{args:?} succeeded");
    assert!(
        stderr(&out).contains(message),
        "{args:?}: expected `{message}` in {}",
        stderr(&out)
    );
    assert!(!stderr(&out).contains("panicked"), "{}", stderr(&out));
}

/// The `charts/eval_return` of the last row of a run's metrics.csv.
fn last_eval_return(dir: &std::path::Path) -> f64 {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = header
        .iter()
        .position(|c| *c == "charts/eval_return")
        .unwrap();
    lines
        .last()
        .unwrap()
        .split(',')
        .nth(column)
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn eval_repeats_the_last_evaluation_of_an_off_policy_and_an_on_policy_run() {
    let dir = tempfile::tempdir().unwrap();
    for (algo, steps, every) in [("td3", "1500", "500"), ("ppo", "2048", "1024")] {
        let run = dir.path().join(algo);
        let run_s = run.to_str().unwrap();
        let out = probrl(&[
            "train",
            algo,
            "--env",
            "Pendulum-v1",
            "--total-steps",
            steps,
            "--set",
            &format!("eval_every={every}"),
            "--out",
            run_s,
            "--quiet",
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let logged = last_eval_return(&run);
        // The default: the run's seed and last evaluation, 5 episodes as the run's.
        let out = probrl(&["eval", run_s, "--quiet"]);
        assert!(out.status.success(), "{}", stderr(&out));
        let report = last_json(&out);
        assert_eq!(report["mean"].as_f64().unwrap(), logged, "{algo}");
        assert_eq!(report["returns"].as_array().unwrap().len(), 5);
        // Another seed plays other episodes; sampled actions differ from the mode.
        let other = last_json(&probrl(&["eval", run_s, "--quiet", "--seed", "7"]));
        assert_ne!(other["mean"], report["mean"], "{algo}");
        let sampled = last_json(&probrl(&["eval", run_s, "--quiet", "--stochastic"]));
        assert_eq!(sampled["deterministic"], false);
        assert_ne!(sampled["mean"], report["mean"], "{algo}");
    }
}

#[test]
fn eval_loads_an_episodic_agent_and_refuses_what_it_cannot_load() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("a2c");
    let run_s = run.to_str().unwrap();
    let out = probrl(&[
        "train",
        "a2c",
        "--env",
        "CartPole-v1",
        "--episodes",
        "20",
        "--out",
        run_s,
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = probrl(&["eval", run_s, "--episodes", "2", "--quiet"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(last_json(&out)["mean"].as_f64().unwrap() >= 1.0);

    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    refused(&["eval", empty.to_str().unwrap()], "is not a run directory");
    // A run directory whose checkpoint is gone (a campaign's finished runs keep none).
    let bare = dir.path().join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    for f in ["run.json", "config.toml", "metrics.csv"] {
        std::fs::copy(run.join(f), bare.join(f)).unwrap();
    }
    refused(&["eval", bare.to_str().unwrap()], "holds no checkpoint");
    // Another environment whose observations do not fit the networks.
    refused(&["eval", run_s, "--env", "Acrobot-v1"], "Acrobot-v1");
    // The checkpoint of another algorithm: run.json names reinforce, the file is A2C's.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    for entry in std::fs::read_dir(&run).unwrap() {
        let entry = entry.unwrap();
        if entry.path().is_file() {
            std::fs::copy(entry.path(), other.join(entry.file_name())).unwrap();
        }
    }
    let json = std::fs::read_to_string(other.join("run.json")).unwrap();
    std::fs::write(other.join("run.json"), json.replace("\"a2c\"", "\"td3\"")).unwrap();
    refused(&["eval", other.to_str().unwrap()], "does not load");
    refused(&["eval", run_s, "--episodes", "0"], "at least 1");
}

#[test]
fn eval_writes_a_gif_of_its_episodes_and_refuses_what_it_cannot_film() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("reinforce");
    let run_s = run.to_str().unwrap();
    let out = probrl(&[
        "train",
        "reinforce",
        "--env",
        "CartPole-v1",
        "--episodes",
        "5",
        "--out",
        run_s,
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let gif = dir.path().join("clips").join("cartpole.gif");
    let out = probrl(&[
        "eval",
        run_s,
        "--episodes",
        "1",
        "--video",
        gif.to_str().unwrap(),
        "--video-skip",
        "2",
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let report = last_json(&out);
    let steps = report["returns"][0].as_f64().unwrap() as u64; // CartPole: 1 per step
    let frames = report["video_frames"].as_u64().unwrap();
    assert_eq!(frames, steps.div_ceil(2));
    let bytes = std::fs::read(&gif).unwrap();
    assert!(bytes.starts_with(b"GIF89a"), "a GIF file");
    // Its frames decode to 600×400 pictures.
    assert_eq!(u16::from_le_bytes([bytes[6], bytes[7]]), 600);
    assert_eq!(u16::from_le_bytes([bytes[8], bytes[9]]), 400);
    // MP4 through ffmpeg where it is installed; a clear error naming it where not.
    let mp4 = dir.path().join("x.mp4");
    let ffmpeg = std::process::Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if ffmpeg {
        let out = probrl(&[
            "eval",
            run_s,
            "--episodes",
            "1",
            "--video",
            mp4.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        assert_eq!(&std::fs::read(&mp4).unwrap()[4..8], b"ftyp", "an MP4 file");
    } else {
        eprintln!("no ffmpeg here: MP4 checked as refused");
        refused(
            &["eval", run_s, "--video", mp4.to_str().unwrap()],
            "needs ffmpeg",
        );
    }
    // Shrunk and capped: 300×200 frames, 3 of them.
    let small = dir.path().join("small.gif");
    let out = probrl(&[
        "eval",
        run_s,
        "--episodes",
        "1",
        "--video",
        small.to_str().unwrap(),
        "--video-scale",
        "2",
        "--video-frames",
        "3",
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(last_json(&out)["video_frames"].as_u64(), Some(3));
    let bytes = std::fs::read(&small).unwrap();
    assert_eq!(u16::from_le_bytes([bytes[6], bytes[7]]), 300);
    assert_eq!(u16::from_le_bytes([bytes[8], bytes[9]]), 200);
    // CartPole has no named cameras (the MuJoCo tasks do).
    refused(
        &[
            "eval",
            run_s,
            "--video",
            small.to_str().unwrap(),
            "--camera",
            "track",
        ],
        "no camera `track`",
    );
    let avi = dir.path().join("x.avi");
    refused(
        &["eval", run_s, "--video", avi.to_str().unwrap()],
        ".gif or .mp4",
    );
    refused(
        &[
            "eval",
            run_s,
            "--video",
            gif.to_str().unwrap(),
            "--video-skip",
            "0",
        ],
        "at least 1",
    );
}

#[test]
fn video_every_films_evaluations_without_changing_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let train = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "train",
            "td3",
            "--env",
            "Pendulum-v1",
            "--total-steps",
            "1500",
            "--set",
            "eval_every=500",
            "--set",
            "eval_episodes=2",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ];
        args.extend_from_slice(extra);
        let result = probrl(&args);
        assert!(result.status.success(), "{}", stderr(&result));
        out
    };
    let plain = train("plain", &[]);
    let filmed = train("filmed", &["--video-every", "1000"]);
    assert_eq!(
        std::fs::read(plain.join("metrics.csv")).unwrap(),
        std::fs::read(filmed.join("metrics.csv")).unwrap()
    );
    // Evaluations at 500 (the first), 1,000 (crossing 1,000); not 1,500.
    let mut videos: Vec<String> = std::fs::read_dir(filmed.join("videos"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    videos.sort();
    assert_eq!(videos, ["step-1000.gif", "step-500.gif"]);
    let gif = std::fs::read(filmed.join("videos").join("step-500.gif")).unwrap();
    assert!(gif.starts_with(b"GIF89a") && gif.len() > 1000);
    assert!(!plain.join("videos").exists());
}
