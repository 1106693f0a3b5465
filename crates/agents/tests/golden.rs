//! Golden runs of every algorithm in the registry: a few seeded updates each, whose
//! `metrics.csv` must equal the committed `tests/golden/<case>.csv` bit for bit (see
//! `probrl_run::golden` for how to regenerate them deliberately).
//!
//! One test function: the cases run one after another, each on rayon's global pool.

use std::path::Path;

use probrl_agents::Progress;
use probrl_agents::registry::{ALGORITHMS, RunRequest, run};
use probrl_run::golden::Golden;

/// How long a golden run is.
#[derive(Clone, Copy)]
enum Budget {
    Episodes(u64),
    Steps(u64),
}

/// Off-policy runs: small networks and batches, training from step 100.
const SMALL_OFF_POLICY: &[&str] = &[
    "hidden=[32, 32]",
    "learning_starts=100",
    "batch_size=32",
    "eval_every=200",
    "eval_episodes=1",
];

/// IDAC's golden run: the small off-policy run with few samples per state.
const SMALL_IDAC: &[&str] = &[
    // The defaults' rate, not the Pendulum-v1 file's (the golden runs predate it).
    "learning_rate=3e-4",
    "hidden=[32, 32]",
    "learning_starts=100",
    "batch_size=32",
    "eval_every=200",
    "eval_episodes=1",
    "critic_samples=8",
    "policy_actions=4",
    "entropy_samples=3",
];

/// (algorithm, environment, budget, config overrides).
const CASES: &[(&str, &str, Budget, &[&str])] = &[
    ("arsm-mc", "CartPole-v1", Budget::Episodes(6), &[]),
    ("ars-mc", "CartPole-v1", Budget::Episodes(6), &[]),
    (
        "arsm-mc",
        "LunarLander-v3",
        Budget::Episodes(2),
        &["max_rollouts=64"],
    ),
    ("a2c", "CartPole-v1", Budget::Episodes(8), &[]),
    // Acrobot's 500-step episodes take the 2×10 networks across the gemm threshold.
    ("a2c", "Acrobot-v1", Budget::Episodes(3), &[]),
    ("a2c", "Pendulum-v1", Budget::Episodes(3), &[]),
    ("reinforce", "CartPole-v1", Budget::Episodes(8), &[]),
    ("relax", "CartPole-v1", Budget::Episodes(8), &[]),
    ("relax", "Acrobot-v1", Budget::Episodes(2), &[]),
    (
        "carsm",
        "CartPole-v1",
        Budget::Steps(768),
        &["n_steps=256", "critic_steps=5", "eval_every=256"],
    ),
    // Discretised Box actions, K = 2 (Monte Carlo expectation: 11² > 100).
    (
        "carsm",
        "LunarLanderContinuous-v3",
        Budget::Steps(512),
        &[
            "n_steps=256",
            "critic_steps=3",
            "eval_every=256",
            "hidden=[16, 16]",
        ],
    ),
    (
        "trpo",
        "Pendulum-v1",
        Budget::Steps(768),
        &["n_steps=256", "eval_every=256", "hidden=[16, 16]"],
    ),
    (
        "carsm-trpo",
        "CartPole-v1",
        Budget::Steps(768),
        &[
            "n_steps=256",
            "eval_every=256",
            "hidden=[16, 16]",
            "critic_steps=5",
        ],
    ),
    ("sac", "Pendulum-v1", Budget::Steps(600), SMALL_OFF_POLICY),
    ("td3", "Pendulum-v1", Budget::Steps(600), SMALL_OFF_POLICY),
    ("dpq", "Pendulum-v1", Budget::Steps(600), SMALL_OFF_POLICY),
    (
        "qt-opt",
        "Pendulum-v1",
        Budget::Steps(600),
        SMALL_OFF_POLICY,
    ),
    ("tqc", "Pendulum-v1", Budget::Steps(600), SMALL_OFF_POLICY),
    ("idac", "Pendulum-v1", Budget::Steps(600), SMALL_IDAC),
    ("sdpg", "Pendulum-v1", Budget::Steps(600), SMALL_IDAC),
    (
        "ppo",
        "Pendulum-v1",
        Budget::Steps(1024),
        &[
            "n_envs=2",
            "n_steps=128",
            "eval_every=256",
            "eval_episodes=1",
            "normalize_obs=true",
            "normalize_reward=true",
        ],
    ),
];

fn run_case(algo: &str, env: &str, budget: Budget, overrides: &[&str], out: &Path) -> String {
    let (episodes, total_steps) = match budget {
        Budget::Episodes(n) => (Some(n), None),
        Budget::Steps(n) => (None, Some(n)),
    };
    run(&RunRequest {
        algo: algo.into(),
        env_id: env.into(),
        config_text: None,
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
        seed: 7,
        out: out.to_path_buf(),
        max_wall_secs: None,
        total_steps,
        episodes,
        stop_when_solved: false,
        resume: false,
        progress: Progress::Quiet,
        device: "cpu".into(),
        video_every: None,
    })
    .unwrap_or_else(|e| panic!("{algo} on {env}: {e}"));
    std::fs::read_to_string(out.join("metrics.csv")).unwrap()
}

#[test]
fn golden_runs_of_every_algorithm() {
    for entry in ALGORITHMS {
        assert!(
            CASES.iter().any(|c| c.0 == entry.name),
            "{} has no golden run",
            entry.name
        );
    }
    let golden = Golden::new(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden"));
    let tmp = tempfile::tempdir().unwrap();
    let cases: Vec<(String, String)> = CASES
        .iter()
        .enumerate()
        .map(|(i, &(algo, env, budget, overrides))| {
            let out = tmp.path().join(i.to_string());
            (
                format!("{algo}-{env}.csv"),
                run_case(algo, env, budget, overrides, &out),
            )
        })
        .collect();
    golden.assert_all(&cases);
}
