"""probrl through Python against the baselines a Python user has, in the same run:

- ``probrl/CartPole-v1`` and ``probrl/HalfCheetah-v5`` through Gymnasium's API, single
  (``gymnasium.make``) and vector (``gymnasium.make_vec``: probrl's VectorEnv against
  Gymnasium's SyncVectorEnv, both SAME_STEP autoreset), against Gymnasium's own envs;
- ARSM gradients per second for a (200, 20, 10) logit batch against the dense NumPy
  implementation of the same estimator (numpy_arsm.py).

    python python/benchmarks/bench_python.py [--quick] [--out docs/results/bench-python]

Build the package in release mode first (``maturin build --release --features mujoco``;
setup.sh does). Prints a markdown table and writes results.json / results.md to --out.
"""

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import probrl
from probrl import estimators as E

sys.path.insert(0, str(Path(__file__).parent))
from numpy_arsm import arsm_numpy  # noqa: E402


def best_of(repeats, fn):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def single_env_rate(env_id, steps, repeats):
    env = gym.make(env_id)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]

    def run():
        env.reset(seed=0)
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    return steps / best_of(repeats, run)


def vector_env_rate(make, steps, repeats):
    envs = make()
    envs.single_action_space.seed(0)
    actions = [np.stack([envs.single_action_space.sample() for _ in range(envs.num_envs)]) for _ in range(steps)]

    def run():
        envs.reset(seed=0)
        for a in actions:
            envs.step(a)

    return steps * envs.num_envs / best_of(repeats, run)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats (a smoke run)")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--num-envs", type=int, default=16)
    args = parser.parse_args()
    steps, repeats = (2_000, 2) if args.quick else (20_000, 5)
    rows = []
    tasks = [("CartPole-v1", 1.0)]
    if "HalfCheetah-v5" in probrl.envs.env_ids():
        tasks.append(("HalfCheetah-v5", 0.25))
    else:
        print("this build has no MuJoCo tasks: HalfCheetah-v5 skipped", file=sys.stderr)
    for task, scale in tasks:
        n = int(steps * scale)
        ours = single_env_rate(f"probrl/{task}", n, repeats)
        theirs = single_env_rate(task, n, repeats)
        rows.append({"what": f"{task}, gymnasium.make, steps/s", "probrl": ours, "baseline": theirs})
        kw = {"num_envs": args.num_envs}
        ours = vector_env_rate(lambda: gym.make_vec(f"probrl/{task}", vectorization_mode="vector_entry_point", **kw),
                               max(1, n // args.num_envs), repeats)
        theirs = vector_env_rate(
            lambda: gym.make_vec(task, vectorization_mode="sync",
                                 vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}, **kw),
            max(1, n // args.num_envs), repeats)
        rows.append({"what": f"{task}, gymnasium.make_vec × {args.num_envs}, steps/s", "probrl": ours, "baseline": theirs})

    b, k, c = 200, 20, 10
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(b, k, c))
    weights = rng.normal(size=(k, c))
    reward = lambda rows_, a: weights[np.arange(k), a].sum(-1)
    gen = E.Generator(0)
    batches = 20 if args.quick else 200
    ours = batches / best_of(repeats, lambda: [E.arsm(logits, gen).estimate(reward) for _ in range(batches)])
    theirs = batches / best_of(repeats, lambda: [arsm_numpy(logits, rng.exponential(size=(b, k, c)), reward)
                                                 for _ in range(batches)])
    rows.append({"what": f"ARSM gradient, ({b}, {k}, {c}) batch, batches/s", "probrl": ours, "baseline": theirs})

    for r in rows:
        r["ratio"] = r["probrl"] / r["baseline"]
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    lines = [
        f"Machine: {machine}; gymnasium {gym.__version__}, numpy {np.__version__}, probrl {probrl.__version__}.",
        "",
        "| measurement | probrl | baseline (Gymnasium / NumPy) | ratio |",
        "|---|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['what']} | {r['probrl']:,.0f} | {r['baseline']:,.0f} | {r['ratio']:.1f}× |")
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "results.json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=2))
        (args.out / "results.md").write_text(
            "# probrl from Python against Gymnasium and NumPy\n\n"
            "Produced by `python python/benchmarks/bench_python.py --out docs/results/bench-python` "
            "(release build of the package with MuJoCo); best of 5 repeats each.\n\n" + text + "\n")


if __name__ == "__main__":
    main()
