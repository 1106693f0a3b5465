#!/usr/bin/env python3
"""A Stable-Baselines3 reference learning curve to read probrl's beside: SB3 2.9's SAC
or TD3 with rl-baselines3-zoo's MuJoCo settings (the values configs/{sac,td3}/*.toml
take from it: learning_starts 10,000, everything else SB3's defaults, which are Table
C.1's shared values), evaluated like `probrl train` does (every `--eval-every` steps,
`--eval-episodes` deterministic episodes on a separate environment).

Writes `<out>/metrics.csv` with probrl's column names (`env_steps`,
`charts/eval_return`, `charts/eval_return_std`), so `probrl plot` draws it, and
`<out>/config.json`. One torch thread.

Set-up as in scripts/bench_mujoco.py (the `.venv-sb3` virtual environment):

    .venv-sb3/bin/python scripts/sb3_learning_reference.py --algo sac --env Hopper-v5 \
        --seed 0 --total-steps 200000 --out runs/sb3-sac-hopper/seed0

Prints, as its last line, one JSON object: the final and best evaluation returns.
"""

import argparse
import csv
import json
import pathlib
import time


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", choices=["sac", "td3"], default="sac")
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--total-steps", type=int, default=200_000)
    parser.add_argument("--learning-starts", type=int, default=10_000)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()

    import gymnasium as gym
    import numpy as np
    import torch
    import stable_baselines3
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    env = gym.make(args.env)
    eval_env = Monitor(gym.make(args.env))
    eval_env.reset(seed=args.seed + 1_000_000)
    kwargs = dict(learning_starts=args.learning_starts, seed=args.seed, verbose=0)
    if args.algo == "sac":
        model = SAC("MlpPolicy", env, **kwargs)
    else:
        # rl-zoo's TD3 MuJoCo settings: Gaussian exploration noise of std 0.1.
        dim = env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(dim), 0.1 * np.ones(dim))
        model = TD3("MlpPolicy", env, action_noise=noise, **kwargs)

    rows = []
    started = time.perf_counter()

    class Evaluate(BaseCallback):
        def _on_step(self):
            if self.num_timesteps % args.eval_every == 0:
                mean, std = evaluate_policy(
                    self.model,
                    eval_env,
                    n_eval_episodes=args.eval_episodes,
                    deterministic=True,
                )
                rows.append((self.num_timesteps, float(mean), float(std)))
                with open(out / "metrics.csv", "w", newline="") as f:
                    w = csv.writer(f)
                    w.writerow(["env_steps", "charts/eval_return", "charts/eval_return_std"])
                    w.writerows(rows)
                print(
                    f"{self.num_timesteps} steps: eval {mean:.1f} ± {std:.1f} "
                    f"({time.perf_counter() - started:.0f} s)",
                    flush=True,
                )
            return True

    config = {
        "algo": args.algo,
        "env": args.env,
        "seed": args.seed,
        "total_steps": args.total_steps,
        "learning_starts": args.learning_starts,
        "eval_every": args.eval_every,
        "eval_episodes": args.eval_episodes,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
    }
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    model.learn(total_timesteps=args.total_steps, callback=Evaluate())
    returns = [r[1] for r in rows]
    print(
        json.dumps(
            {
                "final_eval_return": returns[-1] if returns else None,
                "best_eval_return": max(returns) if returns else None,
                "env_steps": args.total_steps,
                "wall_s": round(time.perf_counter() - started, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
