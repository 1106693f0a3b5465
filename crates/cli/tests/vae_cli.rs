//! End-to-end tests of `probrl vae` and `probrl scn` on the shared MNIST files: the
//! summary line's keys, the run directory, `--resume`, and bad input.

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

/// `PROBRL_DATA_DIR`, else the workplace's `shared/data/mnist` beside the project.
fn mnist_dir() -> String {
    std::env::var("PROBRL_DATA_DIR").unwrap_or_else(|_| {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/data/mnist")
            .display()
            .to_string()
    })
}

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

#[test]
fn vae_prints_its_summary_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let data = mnist_dir();
    let base = [
        "vae",
        "--estimator",
        "arsm",
        "--subset",
        "400",
        "--batch-size",
        "100",
        "--quiet",
        "--data-dir",
        &data,
        "--out",
        run.to_str().unwrap(),
    ];
    let out = probrl(&[&base[..], &["--epochs", "1"]].concat());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = last_json(&out);
    for key in [
        "estimator",
        "layers",
        "epochs",
        "train_neg_elbo",
        "valid_neg_elbo",
        "test_neg_elbo",
        "wall_secs",
    ] {
        assert!(!summary[key].is_null(), "missing {key}: {summary}");
    }
    assert_eq!(summary["estimator"], "arsm");
    for file in [
        "config.toml",
        "run.json",
        "metrics.csv",
        "timing.csv",
        "hosts.csv",
        "checkpoint.safetensors",
    ] {
        assert!(run.join(file).exists(), "{file}");
    }
    let out = probrl(&[&base[..], &["--epochs", "2", "--resume"]].concat());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(last_json(&out)["epochs"], 2);
    // One machine row per session: from epoch 0, then from the resume at epoch 1.
    let hosts = std::fs::read_to_string(run.join("hosts.csv")).unwrap();
    let from: Vec<&str> = hosts
        .lines()
        .skip(1)
        .map(|l| &l[..l.find(',').unwrap()])
        .collect();
    assert_eq!(from, ["0", "1"], "{hosts}");
}

#[test]
fn scn_prints_its_test_nll() {
    let dir = tempfile::tempdir().unwrap();
    let data = mnist_dir();
    let run = dir.path().join("scn");
    let out = probrl(&[
        "scn",
        "--estimator",
        "st-gumbel-softmax",
        "--epochs",
        "1",
        "--subset",
        "300",
        "--eval-samples",
        "20",
        "--quiet",
        "--data-dir",
        &data,
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = last_json(&out);
    for key in ["estimator", "epochs", "test_nll", "wall_secs"] {
        assert!(!summary[key].is_null(), "missing {key}: {summary}");
    }
    assert!(summary["test_nll"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_vae_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let data = mnist_dir();
    let cases: [(&[&str], &str); 4] = [
        (&["vae", "--estimator", "arsmm"], "did you mean `arsm`"),
        (&["vae", "--estimator", "ar", "--layers", "2"], "two-layer"),
        (
            &["vae", "--estimator", "arsm", "--kl", "exact"],
            "unknown --kl",
        ),
        (&["scn", "--estimator", "muprp"], "did you mean `muprop`"),
    ];
    for (args, want) in cases {
        let run = dir.path().join("never");
        let out = probrl(&[args, &["--data-dir", &data, "--out", run.to_str().unwrap()]].concat());
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
    }
    let out = probrl(&[
        "vae",
        "--estimator",
        "arsm",
        "--data-dir",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing"));
}
