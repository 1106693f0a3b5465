//! `probrl docs`: the committed parameter tables and target pages match the code, and
//! the check fails on a table edited by hand, a missing page and a stray file.

use std::path::Path;
use std::process::{Command, Output};

fn probrl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .output()
        .expect("probrl runs")
}

fn check(what: &str, out: &Path) -> Output {
    probrl(&["docs", what, "--check", "--out", out.to_str().unwrap()])
}

#[test]
fn the_committed_pages_match_the_code() {
    for what in ["parameters", "targets"] {
        let out = probrl(&["docs", what, "--check"]);
        assert!(
            out.status.success(),
            "{what}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn the_check_fails_on_an_edited_table_a_missing_page_and_a_stray_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("parameters");
    let wrote = probrl(&["docs", "parameters", "--out", dir.to_str().unwrap()]);
    assert!(wrote.status.success());
    assert!(check("parameters", &dir).status.success());

    let sac = dir.join("sac.md");
    let text = std::fs::read_to_string(&sac).unwrap();
    std::fs::write(&sac, text.replace("Discount factor γ.", "Discount factor.")).unwrap();
    let out = check("parameters", &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("sac.md differs from the code"),
        "{err}"
    );

    std::fs::remove_file(&sac).unwrap();
    let err = String::from_utf8_lossy(&check("parameters", &dir).stderr).to_string();
    assert!(err.contains("sac.md is missing"), "{err}");

    std::fs::write(&sac, text).unwrap();
    std::fs::write(dir.join("old-algo.md"), "x").unwrap();
    let err = String::from_utf8_lossy(&check("parameters", &dir).stderr).to_string();
    assert!(err.contains("old-algo.md belongs to nothing"), "{err}");
}
