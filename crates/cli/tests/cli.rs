//! End-to-end tests of the `probrl` binary: outputs, JSON contracts, bad input.

use std::process::{Command, Output};

fn probrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(args)
        .output()
        .expect("run probrl")
}

fn last_json(out: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().expect("some output");
    serde_json::from_str(line).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {line}"))
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("probrl-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn toy_arsm_reaches_the_optimum_region_and_writes_its_files() {
    // The acceptance run of issue 2: expected reward >= 0.530 (maximum 0.5333).
    let dir = temp_dir("toy");
    let out = probrl(&[
        "toy",
        "--estimator",
        "arsm",
        "--categories",
        "30",
        "--r",
        "30",
        "--iters",
        "5000",
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json = last_json(&out);
    let reward = json["final_expected_reward"].as_f64().unwrap();
    assert!(reward >= 0.530, "final expected reward {reward}");
    assert_eq!(json["iters"], 5000);
    assert_eq!(json["categories"], 30);
    assert!(json["secs_per_iter"].as_f64().unwrap() > 0.0);
    let csv = std::fs::read_to_string(dir.join("toy.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5001);
    assert!(
        csv.starts_with("estimator,iter,expected_reward,grad_first,grad_last,prob_first,prob_last")
    );
    let variance = std::fs::read_to_string(dir.join("variance.csv")).unwrap();
    assert_eq!(variance.lines().count(), 51); // every 100 iterations
    let png = std::fs::read(dir.join("toy.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        std::fs::read_to_string(dir.join("toy.svg"))
            .unwrap()
            .contains("<svg")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn toy_is_bit_reproducible_from_its_seed() {
    let (a, b) = (temp_dir("repro-a"), temp_dir("repro-b"));
    for dir in [&a, &b] {
        let out = probrl(&[
            "toy",
            "--estimator",
            "ars,arsm,relax",
            "--iters",
            "300",
            "--seed",
            "9",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let read = |d: &std::path::Path| std::fs::read(d.join("toy.csv")).unwrap();
    assert_eq!(read(&a), read(&b));
    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
}

#[test]
fn grad_json_reports_mean_variance_and_truth() {
    let out = probrl(&[
        "grad",
        "--estimator",
        "arsm",
        "--logits",
        "0,-1,0.5",
        "--rewards",
        "1,2,3",
        "--samples",
        "20000",
        "--seed",
        "3",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json = last_json(&out);
    assert_eq!(json["estimator"], "arsm");
    assert_eq!(json["samples"], 20000);
    for key in ["mean", "variance", "true"] {
        assert_eq!(json[key].as_array().unwrap().len(), 3, "{key}");
    }
    assert!(json["max_abs_z"].as_f64().unwrap() < 5.0);
}

#[test]
fn every_estimator_name_runs() {
    for name in [
        "true",
        "reinforce",
        "rloo",
        "ar",
        "ars",
        "arsm",
        "gumbel-softmax",
        "st-gumbel-softmax",
        "relax",
    ] {
        let out = probrl(&[
            "grad",
            "--estimator",
            name,
            "--logits",
            "0,1",
            "--rewards",
            "1,2",
            "--samples",
            "50",
            "--json",
        ]);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(last_json(&out)["estimator"], name);
    }
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    let cases = [
        (
            "grad --estimator nope --logits 1,2 --rewards 1,2",
            "unknown estimator",
        ),
        ("grad --estimator arsm --logits 1 --rewards 1", "at least 2"),
        (
            "grad --estimator arsm --logits 1,2,3 --rewards 1,2",
            "--rewards has 2",
        ),
        (
            "grad --estimator arsm --logits 1,NaN --rewards 1,2",
            "finite",
        ),
        (
            "grad --estimator arsm --logits 1,2 --rewards 1,inf",
            "finite",
        ),
        (
            "grad --estimator arsm --logits 1,2 --rewards 1,2 --samples 0",
            "at least 1",
        ),
        (
            "grad --estimator gumbel-softmax --logits 1,2 --rewards 1,2 --temperature 0",
            "temperature",
        ),
        ("toy --categories 1", "at least 2"),
        ("toy --estimator arsm,bogus --iters 10", "unknown estimator"),
        ("toy --iters 0", "at least 1"),
        ("toy --r -3", "positive"),
        ("bench --categories 1", "at least 2"),
    ];
    for (command, message) in cases {
        let args: Vec<&str> = command.split_whitespace().collect();
        let out = probrl(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(
            stderr.contains(message),
            "{args:?}: expected `{message}` in: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    }
}

#[test]
#[ignore = "long run (Fig A.1 setting): cargo test -p probrl-cli -- --ignored"]
fn arsm_tracks_the_true_gradient_at_a_thousand_categories() {
    // Measured: after 50,000 steps E[f] is 0.52148 with the true gradient and 0.52150
    // with ARSM (seed 0), while REINFORCE jumps between vertices.
    let dir = temp_dir("toy1000");
    let out = probrl(&[
        "toy",
        "--estimator",
        "true,arsm",
        "--categories",
        "1000",
        "--r",
        "30",
        "--iters",
        "50000",
        "--variance-every",
        "0",
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let runs = last_json(&out)["runs"].as_array().unwrap().clone();
    let reward = |i: usize| runs[i]["final_expected_reward"].as_f64().unwrap();
    assert!(
        (reward(0) - reward(1)).abs() < 1e-3,
        "true {} vs arsm {}",
        reward(0),
        reward(1)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_campaign_runs_only_in_an_optimised_build_and_its_envs_are_checked() {
    let dir = temp_dir("campaign");
    let out = dir.to_str().unwrap();
    let args = [
        "reproduce",
        "fig2.3",
        "--campaign",
        "--out",
        out,
        "--seeds",
        "1",
    ];
    let campaign = probrl(&args);
    let stderr = String::from_utf8_lossy(&campaign.stderr);
    if cfg!(debug_assertions) {
        // The tests' binary is the debug one: a campaign's wall times would be wrong.
        assert!(!campaign.status.success());
        assert!(stderr.contains("unoptimised (debug) build"), "{stderr}");
        assert!(!dir.join("runs").exists(), "nothing ran");
    }
    // What a campaign stands at works in any build.
    let status = probrl(&[&args[..], &["--status"][..]].concat());
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    assert!(String::from_utf8_lossy(&status.stdout).contains("left"));
    // Choosing tasks is for fig2.3 and for campaigns.
    let plain = probrl(&["reproduce", "table4.1", "--envs", "Hopper-v5", "--out", out]);
    let stderr = String::from_utf8_lossy(&plain.stderr);
    assert!(!plain.status.success());
    assert!(
        stderr.contains("for the campaigns of grid targets"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
