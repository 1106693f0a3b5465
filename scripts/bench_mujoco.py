#!/usr/bin/env python3
"""Steps per second of training, in one run on this machine: Stable-Baselines3 2.9's
SAC, TD3 and PPO and sb3-contrib 2.9's TQC (one torch thread), a single-file
CleanRL-style PyTorch SAC (scripts/sac_pytorch.py, one thread), and probrl's `sac`,
`td3`, `tqc` and `ppo` on 1 and 2 threads. SAC, TD3 and TQC (2 critics of 25
quantiles): one gradient step of batch 256 per environment step after
`--learning-starts` random steps, 2×256 networks, timed over the `--timed-steps`
steps after that. PPO: SB3's defaults (2,048-step rollouts, 10 epochs of batch 64,
2×64 tanh networks), `--ppo-rollouts` rollouts timed whole.

Set-up (a separate virtual environment keeps the project's pinned one small):

    python3 -m venv .venv-sb3
    .venv-sb3/bin/pip install "stable-baselines3==2.9.*" "sb3-contrib==2.9.*" \
        "gymnasium[mujoco]==1.4.0" "mujoco==3.17.0" "numpy==2.4.6"
    ./setup.sh        # builds target/release/probrl with the MuJoCo tasks
    .venv-sb3/bin/python scripts/bench_mujoco.py [--envs HalfCheetah-v5 Hopper-v5] [--algos sac td3 tqc ppo]

`--rounds R` measures every row R times, the contenders taking turns within each
round (SB3, the script, probrl 1 thread, 2 threads, then again): the table shows each
contender's median and the median and range of the R same-round ratios, so that a
slow stretch of a shared machine falls on both sides of a ratio.

Prints a markdown table and, as its last line, one JSON object (every round's rates).
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
PROBRL = ROOT / "target" / "release" / "probrl"


def defaults_config(tmp):
    """An empty --config file: probrl's built-in defaults (SB3's for PPO), not the
    per-environment rl-zoo files that `probrl train` would otherwise pick."""
    path = pathlib.Path(tmp) / "defaults.toml"
    path.write_text("# the algorithm's defaults\n")
    return str(path)


def sb3_rate(algo, env_id, learning_starts, timed, seed):
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.start = None

        def _on_step(self):
            if self.num_timesteps == learning_starts:
                self.start = time.perf_counter()
            return True

    env = gym.make(env_id)
    common = dict(learning_starts=learning_starts, batch_size=256, buffer_size=learning_starts + timed,
                  train_freq=1, gradient_steps=1, seed=seed, device="cpu", verbose=0,
                  policy_kwargs=dict(net_arch=[256, 256]))
    if algo == "tqc":
        from sb3_contrib import TQC

        model = TQC("MlpPolicy", env, **common)
    else:
        model = (SAC if algo == "sac" else TD3)("MlpPolicy", env, **common)
    clock = Clock()
    model.learn(learning_starts + timed, callback=clock)
    return timed / (time.perf_counter() - clock.start)


def sb3_ppo_rate(env_id, steps, seed):
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", gym.make(env_id), seed=seed, device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - start)


def probrl_ppo_rate(env_id, steps, seed, threads):
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(PROBRL), "train", "ppo", "--env", env_id, "--seed", str(seed), "--out", str(pathlib.Path(tmp) / "run"),
               "--config", defaults_config(tmp),
               "--quiet", "--total-steps", str(steps), "--set", "eval_every=1000000000", "--set", "eval_episodes=1"]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True,
                             env={**os.environ, "RAYON_NUM_THREADS": str(threads)})
        return json.loads(out.stdout.strip().splitlines()[-1])["steps_per_second"]


def pytorch_rate(env_id, learning_starts, timed, seed):
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "sac_pytorch.py"), "--env", env_id,
         "--learning-starts", str(learning_starts), "--timed-steps", str(timed), "--seed", str(seed)],
        check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])["steps_per_second"]


def probrl_rate(algo, env_id, learning_starts, timed, seed, threads):
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "run"
        cmd = [str(PROBRL), "train", algo, "--env", env_id, "--seed", str(seed), "--out", str(out),
               "--config", defaults_config(tmp), "--quiet", "--total-steps", str(learning_starts + timed),
               "--set", f"learning_starts={learning_starts}", "--set", f"eval_every={learning_starts}",
               "--set", "eval_episodes=1", "--set", "checkpoint_every=1000000000",
               "--set", f"buffer_size={learning_starts + timed}"]
        subprocess.run(cmd, check=True, capture_output=True, env={**os.environ, "RAYON_NUM_THREADS": str(threads)})
        rows = [line.split(",") for line in (out / "timing.csv").read_text().splitlines()[1:]]
        walls = {int(r[0]): float(r[1]) for r in rows}
        # Row 1 is logged at step learning_starts, the last at learning_starts + timed.
        return timed / (walls[max(walls)] - walls[1])


def summarise(row, rounds):
    """Medians of each contender's rates and the median and range of the same-round
    ratios of probrl to SB3 and to the PyTorch script."""
    for key in ("sb3", "pytorch_script", "probrl_1_thread", "probrl_2_threads"):
        rates = [r[key] for r in rounds]
        row[key] = None if rates[0] is None else statistics.median(rates)
    row["ratios"] = {}
    for ours in ("probrl_1_thread", "probrl_2_threads"):
        for base in ("sb3", "pytorch_script"):
            if rounds[0][base] is None:
                continue
            values = [r[ours] / r[base] for r in rounds]
            row["ratios"][f"{ours}/{base}"] = {"median": statistics.median(values), "min": min(values), "max": max(values)}
    row["rounds"] = rounds
    return row


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--envs", nargs="+", default=["HalfCheetah-v5", "Hopper-v5"])
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--timed-steps", type=int, default=2000)
    p.add_argument("--ppo-rollouts", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--algos", nargs="+", default=["sac", "td3", "tqc", "ppo"])
    p.add_argument("--rounds", type=int, default=3, help="measurements of every row, interleaved (median reported)")
    args = p.parse_args()
    if not PROBRL.exists():
        sys.exit(f"{PROBRL} is missing: run ./setup.sh (or cargo build --release -p probrl-cli --features mujoco)")
    if args.timed_steps % args.learning_starts:
        sys.exit("--timed-steps must be a multiple of --learning-starts (probrl's rows fall on it)")
    if args.rounds < 1:
        sys.exit("--rounds must be at least 1")
    results = []
    L, N = args.learning_starts, args.timed_steps
    for env_id in args.envs:
        for algo in [a for a in ("sac", "td3", "tqc", "ppo") if a in args.algos]:
            rounds = []
            for _ in range(args.rounds):
                if algo == "ppo":
                    steps = 2048 * args.ppo_rollouts
                    rounds.append({"sb3": sb3_ppo_rate(env_id, steps, args.seed), "pytorch_script": None,
                                   "probrl_1_thread": probrl_ppo_rate(env_id, steps, args.seed, 1),
                                   "probrl_2_threads": probrl_ppo_rate(env_id, steps, args.seed, 2)})
                else:
                    rounds.append({"sb3": sb3_rate(algo, env_id, L, N, args.seed),
                                   "pytorch_script": pytorch_rate(env_id, L, N, args.seed) if algo == "sac" else None,
                                   "probrl_1_thread": probrl_rate(algo, env_id, L, N, args.seed, 1),
                                   "probrl_2_threads": probrl_rate(algo, env_id, L, N, args.seed, 2)})
                print(json.dumps({"env": env_id, "algo": algo, **rounds[-1]}), file=sys.stderr)
            row = summarise({"env": env_id, "algo": algo}, rounds)
            results.append(row)
    fmt = lambda v: "–" if v is None else f"{v:.1f}"

    def ratio(r, key):
        q = r["ratios"].get(key)
        if q is None:
            return "–"
        if len(r["rounds"]) == 1:
            return f"{q['median']:.2f}×"
        return f"{q['median']:.2f}× ({q['min']:.2f}–{q['max']:.2f})"

    print(f"Medians of {args.rounds} interleaved round(s); ratios: median (range) of the same-round ratios.\n")
    print("| env | algorithm | SB3 2.9 (1 thread) | PyTorch script (1 thread) | probrl 1 thread | probrl 2 threads | probrl 1 thread / SB3 | 2 threads / SB3 | 1 thread / PyTorch script | 2 threads / PyTorch script |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in results:
        print(f"| {r['env']} | {r['algo']} | {fmt(r['sb3'])} | {fmt(r['pytorch_script'])} | {fmt(r['probrl_1_thread'])} | "
              f"{fmt(r['probrl_2_threads'])} | {ratio(r, 'probrl_1_thread/sb3')} | {ratio(r, 'probrl_2_threads/sb3')} | "
              f"{ratio(r, 'probrl_1_thread/pytorch_script')} | {ratio(r, 'probrl_2_threads/pytorch_script')} |")
    print(json.dumps({"learning_starts": L, "timed_steps": N, "rounds": args.rounds, "results": results}))


if __name__ == "__main__":
    main()
