#!/usr/bin/env python3
"""Time to solve CartPole-v1: Stable-Baselines3's A2C (rl-zoo settings) beside
probrl's ARSM-MC and A2C, in the same run on the same machine.

Set-up (a separate virtual environment, so the project's pinned one stays small):

    python3 -m venv .venv-sb3
    .venv-sb3/bin/pip install stable-baselines3==2.9.2 gymnasium==1.4.0 numpy==2.4.6
    cargo build --release -p probrl-cli
    .venv-sb3/bin/python scripts/bench_sb3_cartpole.py [--seeds 0 1 2]

"Solved" is CartPole-v1's criterion, a mean return of at least 475 over the last 100
episodes: for SB3 the last 100 training episodes (its `rollout/ep_rew_mean`), for
probrl the last 100 evaluation episodes (one after every update, the dissertation's
protocol). SB3 runs with one torch thread; probrl with its default thread pool (the
machine's cores). Prints a markdown table and one JSON line.
"""

import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
PROBRL = ROOT / "target" / "release" / "probrl"
MAX_STEPS = 1_000_000


def sb3_a2c(seed):
    import torch
    from stable_baselines3 import A2C
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)

    class StopWhenSolved(BaseCallback):
        def __init__(self):
            super().__init__()
            self.solved_at = None

        def _on_step(self):
            buf = self.model.ep_info_buffer
            if len(buf) == 100 and statistics.mean(e["r"] for e in buf) >= 475:
                self.solved_at = (time.perf_counter(), self.num_timesteps)
                return False
            return True

    start = time.perf_counter()
    # rl-baselines3-zoo, hyperparams/a2c.yml, CartPole-v1: 8 envs, MlpPolicy, ent_coef 0.
    env = make_vec_env("CartPole-v1", n_envs=8, seed=seed)
    model = A2C("MlpPolicy", env, ent_coef=0.0, seed=seed, device="cpu", verbose=0)
    callback = StopWhenSolved()
    model.learn(total_timesteps=MAX_STEPS, callback=callback)
    end = time.perf_counter()
    if callback.solved_at is None:
        return {"solved": False, "wall_secs": end - start, "env_steps": model.num_timesteps}
    return {"solved": True, "wall_secs": callback.solved_at[0] - start, "env_steps": callback.solved_at[1]}


def probrl(algo, seed):
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        result = subprocess.run(
            [str(PROBRL), "train", algo, "--env", "CartPole-v1", "--seed", str(seed),
             "--out", f"{out}/run", "--episodes", "5000", "--stop-when-solved", "--quiet"],
            check=True, capture_output=True, text=True,
        )
        process_secs = time.perf_counter() - start
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    return {
        "solved": summary["solved"],
        "wall_secs": summary["solved_wall_secs"] if summary["solved"] else summary["wall_secs"],
        "process_secs": process_secs,
        "env_steps": summary["env_steps"],
        "episodes": summary["episodes"],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    if not PROBRL.exists():
        sys.exit(f"{PROBRL} not found: run `cargo build --release -p probrl-cli` first")
    rows = []
    for name, run in [("probrl arsm-mc", lambda s: probrl("arsm-mc", s)),
                      ("probrl a2c", lambda s: probrl("a2c", s)),
                      ("Stable-Baselines3 A2C", sb3_a2c)]:
        for seed in args.seeds:
            r = run(seed)
            r.update(method=name, seed=seed)
            rows.append(r)
            print(f"{name} seed {seed}: {r}", file=sys.stderr)
    print("| method | seed | solved | wall time to solve (s) | env steps |")
    print("|---|---:|---|---:|---:|")
    for r in rows:
        print(f"| {r['method']} | {r['seed']} | {r['solved']} | {r['wall_secs']:.2f} | {r['env_steps']} |")
    medians = {}
    for name in dict.fromkeys(r["method"] for r in rows):
        medians[name] = statistics.median(r["wall_secs"] for r in rows if r["method"] == name)
    print(json.dumps({"rows": rows, "median_wall_secs": medians}))


if __name__ == "__main__":
    main()
