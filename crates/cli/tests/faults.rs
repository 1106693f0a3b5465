//! Fault injection on `probrl train`: repeated `kill -9` then `--resume`, flipped and
//! truncated checkpoints, SIGTERM and SIGINT, a disk that fills up, and kernels capped
//! to lower instruction-set levels. Each ends in the uninterrupted run's `metrics.csv`
//! or in a clear error — never a silent resume from damaged state, never a panic.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// A small SAC run on Pendulum-v1 that checkpoints every 300 steps: the checkpoint
/// holds networks, optimisers, the replay buffer and the environment's episode.
const SAC: &[&str] = &[
    "train",
    "sac",
    "--env",
    "Pendulum-v1",
    "--seed",
    "2",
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
    "--quiet",
];

const STEPS: &str = "3000";

fn sac_args(out: &Path, steps: &str, resume: bool) -> Vec<String> {
    let mut args: Vec<String> = SAC.iter().map(|s| s.to_string()).collect();
    args.extend(["--total-steps".into(), steps.into()]);
    args.extend(["--out".into(), out.display().to_string()]);
    if resume {
        args.push("--resume".into());
    }
    args
}

fn probrl(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(args)
        .output()
        .expect("run probrl")
}

fn spawn(args: &[String]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start probrl")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

fn metrics(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv")).expect("metrics.csv")
}

/// The uninterrupted run's metrics.csv (run once for all tests of this file).
fn uninterrupted() -> &'static str {
    static WHOLE: OnceLock<String> = OnceLock::new();
    WHOLE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = probrl(&sac_args(&dir.path().join("whole"), STEPS, false));
        assert!(out.status.success(), "{}", stderr(&out));
        metrics(&dir.path().join("whole"))
    })
}

fn wait_for(path: &Path) {
    let start = Instant::now();
    while !path.exists() && start.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(path.exists(), "{} never appeared", path.display());
}

fn checkpoint(dir: &Path) -> PathBuf {
    dir.join("checkpoint.safetensors")
}

fn signal(child: &Child, name: &str) {
    let status = Command::new("kill")
        .args(["-s", name, &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(status.success());
}

#[test]
fn repeated_kill_9_at_random_moments_then_resume_gives_the_uninterrupted_run() {
    let want = uninterrupted();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed");
    // Pseudo-random moments (fixed, so a failure can be rerun): some land inside a
    // checkpoint write.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut delays = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        Duration::from_millis(20 + state % 400)
    };
    let mut child = spawn(&sac_args(&out, STEPS, false));
    wait_for(&checkpoint(&out));
    for _ in 0..8 {
        std::thread::sleep(delays());
        child.kill().unwrap();
        child.wait().unwrap();
        child = spawn(&sac_args(&out, STEPS, true));
    }
    // The last resumed run goes to the end; resuming the finished run changes nothing.
    let status = child.wait().unwrap();
    assert!(status.success(), "the last resumed run failed: {status}");
    let out_final = probrl(&sac_args(&out, STEPS, true));
    assert!(out_final.status.success(), "{}", stderr(&out_final));
    assert_eq!(metrics(&out), want);
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    // A kill during a write may leave that process's temporary; the next write of the
    // same process id is not guaranteed, so only finished runs are held to none.
    assert!(leftovers.len() <= 8, "{leftovers:?}");
}

/// A run stopped at `steps` (checkpoints at its end and 300 steps before).
fn partial_run(dir: &Path, steps: &str) -> PathBuf {
    let out = dir.join("partial");
    let done = probrl(&sac_args(&out, steps, false));
    assert!(done.status.success(), "{}", stderr(&done));
    assert!(checkpoint(&out).exists() && out.join("checkpoint.prev.safetensors").exists());
    out
}

#[test]
fn flipped_bytes_or_truncation_fall_back_to_the_previous_checkpoint() {
    let want = uninterrupted();
    for damage in ["flip", "truncate"] {
        let dir = tempfile::tempdir().unwrap();
        let out = partial_run(dir.path(), "1500");
        let bytes = std::fs::read(checkpoint(&out)).unwrap();
        let damaged = if damage == "flip" {
            // 64 bytes inside the tensor data (past the header).
            let header = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize + 8;
            let mut b = bytes.clone();
            for x in &mut b[header + 1000..header + 1064] {
                *x = !*x;
            }
            b
        } else {
            bytes[..bytes.len() * 2 / 3].to_vec()
        };
        std::fs::write(checkpoint(&out), damaged).unwrap();
        let resumed = probrl(&sac_args(&out, STEPS, true));
        let err = stderr(&resumed);
        assert!(resumed.status.success(), "{damage}: {err}");
        assert!(
            err.contains("warning: skipped the newest checkpoint")
                && err.contains("checkpoint.prev.safetensors"),
            "{damage}: {err}"
        );
        assert_eq!(metrics(&out), want, "{damage}");
        // config.toml records the budget the run ran to.
        let config = std::fs::read_to_string(out.join("config.toml")).unwrap();
        assert!(config.contains("total_steps = 3000\n"), "{config}");
    }
}

#[test]
fn both_checkpoints_damaged_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = partial_run(dir.path(), "900");
    for file in ["checkpoint.safetensors", "checkpoint.prev.safetensors"] {
        let path = out.join(file);
        let mut bytes = std::fs::read(&path).unwrap();
        let n = bytes.len();
        bytes[n - 10] ^= 0xff;
        std::fs::write(&path, bytes).unwrap();
    }
    let resumed = probrl(&sac_args(&out, STEPS, true));
    let err = stderr(&resumed);
    assert_eq!(resumed.status.code(), Some(1), "{err}");
    assert!(
        err.contains("corrupt checkpoint") && err.contains("previous one"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn sigterm_and_sigint_checkpoint_and_the_resumed_run_matches() {
    let want = uninterrupted();
    for (name, code) in [("TERM", 143), ("INT", 130)] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join(name);
        let child = spawn(&sac_args(&out, STEPS, false));
        wait_for(&checkpoint(&out));
        std::thread::sleep(Duration::from_millis(150));
        signal(&child, name);
        let stopped = child.wait_with_output().unwrap();
        let err = stderr(&stopped);
        if stopped.status.success() {
            // It finished before the signal: nothing to test this time.
            assert_eq!(metrics(&out), want);
            continue;
        }
        assert_eq!(stopped.status.code(), Some(code), "SIG{name}: {err}");
        assert!(
            err.contains("stopped at step") && err.contains("continue with --resume"),
            "SIG{name}: {err}"
        );
        let resumed = probrl(&sac_args(&out, STEPS, true));
        assert!(resumed.status.success(), "{}", stderr(&resumed));
        assert_eq!(metrics(&out), want, "SIG{name}");
    }
}

/// A small tmpfs, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(dir: &Path, size: &str) -> Option<Self> {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Self(dir.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_is_a_clear_error_and_the_last_checkpoint_survives() {
    let want = uninterrupted();
    let dir = tempfile::tempdir().unwrap();
    // The replay buffer grows with the run: later checkpoints no longer fit.
    let Some(disk) = Tmpfs::mount(&dir.path().join("disk"), "256k") else {
        eprintln!(
            "cannot mount a tmpfs here (not root?): the injected-writer unit test covers ENOSPC"
        );
        return;
    };
    let out = disk.0.join("run");
    let full = probrl(&sac_args(&out, STEPS, false));
    let err = stderr(&full);
    assert_eq!(full.status.code(), Some(1), "{err}");
    assert!(err.contains("No space left on device"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(!names.iter().any(|n| n.ends_with(".tmp")), "{names:?}");
    assert!(
        names.iter().any(|n| n == "checkpoint.safetensors"),
        "{names:?}"
    );
    // Moved to a disk with room, the run continues from its last checkpoint to the
    // uninterrupted result.
    let moved = dir.path().join("moved");
    std::fs::create_dir_all(&moved).unwrap();
    for name in &names {
        std::fs::copy(out.join(name), moved.join(name)).unwrap();
    }
    drop(disk);
    let resumed = probrl(&sac_args(&moved, STEPS, true));
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    assert_eq!(metrics(&moved), want);
}

/// Short runs whose products take every route, with Adam and tanh: CARSM's 64→1
/// critic over a 512-step batch (the dot products), SAC's 128→1 heads at batch 256
/// (the blocked dot products), IDAC's sample rows. Small, because the baseline level
/// computes the products gemm would run by their scalar reference (14 s for this SAC
/// run in a debug build).
const LEVEL_RUNS: &[&[&str]] = &[
    &[
        "train",
        "carsm",
        "--env",
        "CartPole-v1",
        "--total-steps",
        "1024",
        "--set",
        "n_steps=512",
        "--set",
        "critic_steps=3",
        "--set",
        "eval_every=512",
    ],
    &[
        "train",
        "sac",
        "--env",
        "Pendulum-v1",
        "--total-steps",
        "160",
        "--set",
        "hidden=[128, 128]",
        "--set",
        "batch_size=256",
        "--set",
        "learning_starts=100",
        "--set",
        "eval_every=80",
        "--set",
        "eval_episodes=1",
    ],
    &[
        "train",
        "idac",
        "--env",
        "Pendulum-v1",
        "--total-steps",
        "160",
        "--set",
        "hidden=[64, 64]",
        "--set",
        "learning_starts=100",
        "--set",
        "batch_size=64",
        "--set",
        "eval_every=80",
        "--set",
        "eval_episodes=1",
        "--set",
        "critic_samples=8",
        "--set",
        "policy_actions=4",
        "--set",
        "entropy_samples=3",
    ],
];

/// The levels below this CPU's, as `PROBRL_SIMD` names them.
fn lower_levels() -> Vec<&'static str> {
    let mut levels = vec!["baseline"];
    #[cfg(target_arch = "x86_64")]
    {
        let v3 = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma");
        if !v3 {
            return vec![];
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            levels.push("avx2");
        }
    }
    levels
}

#[test]
fn kernels_capped_to_lower_levels_give_the_same_runs() {
    // On an AVX-512 machine: the AVX2 and baseline builds against AVX-512; on an AVX2
    // machine: the baseline build against AVX2.
    for args in LEVEL_RUNS {
        let dir = tempfile::tempdir().unwrap();
        let run = |name: &str, level: Option<&str>| {
            let out = dir.path().join(name);
            let mut command = Command::new(env!("CARGO_BIN_EXE_probrl"));
            command.args(*args).args(["--quiet", "--out"]).arg(&out);
            match level {
                Some(level) => command.env("PROBRL_SIMD", level),
                None => command.env_remove("PROBRL_SIMD"),
            };
            let done = command.output().unwrap();
            assert!(
                done.status.success(),
                "{args:?} at {level:?}: {}",
                stderr(&done)
            );
            metrics(&out)
        };
        let native = run("native", None);
        for level in lower_levels() {
            assert_eq!(run(level, Some(level)), native, "{} at {level}", args[1]);
        }
    }
}

#[test]
fn a_bad_simd_cap_is_refused() {
    let out = Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args(["env", "list"])
        .env("PROBRL_SIMD", "avx3")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(err.contains("PROBRL_SIMD") && err.contains("avx2"), "{err}");
}

#[test]
fn oversized_settings_are_clear_errors_not_aborts() {
    for (set, key) in [
        ("hidden=[100000000, 100000000]", "hidden"),
        ("batch_size=100000000", "batch_size"),
        ("buffer_size=100000000000", "buffer_size"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_probrl"))
            .args([
                "train",
                "sac",
                "--env",
                "Pendulum-v1",
                "--quiet",
                "--set",
                set,
                "--out",
            ])
            .arg(dir.path().join("run"))
            .output()
            .unwrap();
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{set}: {err}");
        assert!(
            err.contains("needs about") && err.contains(key) && err.contains("available"),
            "{set}: {err}"
        );
    }
    // An explicit limit: the default SAC run needs more than 1 MiB.
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_probrl"))
        .args([
            "train",
            "sac",
            "--env",
            "Pendulum-v1",
            "--quiet",
            "--max-memory",
            "1M",
            "--out",
        ])
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--max-memory") && err.contains("buffer_size"),
        "{err}"
    );
}
