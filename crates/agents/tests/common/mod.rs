//! Helpers the agents' integration tests share.
#![allow(dead_code)]

use std::path::Path;

use probrl_agents::Progress;
use probrl_agents::registry::RunRequest;

/// A quiet step-budget run of `algo` on `env` with these overrides.
pub fn step_request(
    algo: &str,
    env: &str,
    overrides: &[&str],
    seed: u64,
    out: &Path,
    total_steps: u64,
    resume: bool,
) -> RunRequest {
    RunRequest {
        algo: algo.into(),
        env_id: env.into(),
        config_text: None,
        overrides: overrides.iter().map(|s| s.to_string()).collect(),
        seed,
        out: out.to_path_buf(),
        max_wall_secs: None,
        total_steps: Some(total_steps),
        episodes: None,
        stop_when_solved: false,
        resume,
        progress: Progress::Quiet,
        device: "cpu".into(),
    }
}

/// A run directory's `metrics.csv`.
pub fn metrics(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv")).unwrap()
}

/// Runs `f` on a rayon pool of `threads` threads.
pub fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}
