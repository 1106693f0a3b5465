//! Golden runs of every agent: a few seeded updates each, whose `metrics.csv` must
//! equal the committed `tests/golden/<case>.csv` bit for bit (see `probrl_run::golden`
//! for how to regenerate them deliberately).
//!
//! One test function: the cases run one after another, each on rayon's global pool.

use std::path::Path;

use probrl_agents::{Config, Progress, TrainOptions, train};
use probrl_run::golden::Golden;

/// (algorithm, environment, training episodes, config overrides).
const CASES: &[(&str, &str, u64, &[&str])] = &[
    ("arsm-mc", "CartPole-v1", 6, &[]),
    ("ars-mc", "CartPole-v1", 6, &[]),
    ("arsm-mc", "LunarLander-v3", 2, &["max_rollouts=64"]),
    ("a2c", "CartPole-v1", 8, &[]),
    // Acrobot's 500-step episodes take the 2×10 networks across the gemm threshold.
    ("a2c", "Acrobot-v1", 3, &[]),
    ("a2c", "Pendulum-v1", 3, &[]),
    ("reinforce", "CartPole-v1", 8, &[]),
    ("relax", "CartPole-v1", 8, &[]),
    ("relax", "Acrobot-v1", 2, &[]),
];

fn run(algo: &str, env: &str, episodes: u64, overrides: &[&str], out: &Path) -> String {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let config = Config::built_in(algo, env)
        .unwrap()
        .with_overrides(&overrides)
        .unwrap();
    train(&TrainOptions {
        algo: algo.into(),
        env_id: env.into(),
        config,
        seed: 7,
        out: out.to_path_buf(),
        max_wall_secs: None,
        total_steps: None,
        episodes: Some(episodes),
        resume: false,
        progress: Progress::Quiet,
    })
    .unwrap_or_else(|e| panic!("{algo} on {env}: {e}"));
    std::fs::read_to_string(out.join("metrics.csv")).unwrap()
}

#[test]
fn golden_runs_of_every_agent() {
    let golden = Golden::new(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden"));
    let tmp = tempfile::tempdir().unwrap();
    let cases: Vec<(String, String)> = CASES
        .iter()
        .enumerate()
        .map(|(i, &(algo, env, episodes, overrides))| {
            let name = format!("{algo}-{env}.csv");
            let out = tmp.path().join(i.to_string());
            (name, run(algo, env, episodes, overrides, &out))
        })
        .collect();
    golden.assert_all(&cases);
}
