//! `probrl train ALGO --show-config` prints what a run of ALGO really uses: for every
//! registered algorithm, the defaults its entry describes equal the `config.toml` that
//! a run without a config file writes.

use probrl_agents::registry::ALGORITHMS;
use probrl_agents::{RunRequest, TrainError};

/// `key = value` lines of a `--show-config` text (documentation lines are indented).
fn described_values(text: &str) -> toml::Table {
    let lines: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with(' ') && !l.contains("(none)"))
        .collect();
    lines.join("\n").parse().expect("--show-config is TOML")
}

/// The `config.toml` a run of `algo` on `env` with the defaults writes (the run stops
/// before its first step).
fn run_config(algo: &str, env: &str) -> Result<toml::Table, TrainError> {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let request = RunRequest {
        config_text: Some(String::new()),
        max_wall_secs: Some(0.0),
        ..RunRequest::new(algo, env, out.clone())
    };
    probrl_agents::registry::run(&request)?;
    let text = std::fs::read_to_string(out.join("config.toml")).unwrap();
    Ok(text.parse().expect("config.toml is TOML"))
}

#[test]
fn every_algorithm_describes_the_defaults_its_runs_use() {
    for entry in ALGORITHMS {
        let described = described_values(&entry.describe_config());
        // A discrete task, else a continuous one (neither has a built-in file here, and
        // the empty config text keeps built-in files out anyway).
        let ran = run_config(entry.name, "CartPole-v1")
            .or_else(|_| run_config(entry.name, "Pendulum-v1"))
            .unwrap_or_else(|e| panic!("{}: {e}", entry.name));
        assert_eq!(
            described.keys().collect::<Vec<_>>(),
            ran.keys()
                .filter(|k| described.contains_key(*k))
                .collect::<Vec<_>>(),
            "{}: keys",
            entry.name
        );
        for (key, value) in &described {
            assert_eq!(
                Some(value),
                ran.get(key),
                "{} --show-config says {key} = {value}, a run uses {:?}",
                entry.name,
                ran.get(key)
            );
        }
        for key in ran.keys() {
            assert!(
                described.contains_key(key)
                    || entry.describe_config().contains(&format!("{key} = (none)")),
                "{}: config.toml has {key}, --show-config does not",
                entry.name
            );
        }
    }
}

#[test]
fn sdpg_presets_its_variant() {
    let sdpg = probrl_agents::registry::find("sdpg").unwrap();
    assert!(sdpg.describe_config().contains("variant = \"sdpg\""));
    let idac = probrl_agents::registry::find("idac").unwrap();
    assert!(idac.describe_config().contains("variant = \"idac\""));
}
