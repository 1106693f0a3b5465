#!/usr/bin/env python3
"""Steps per second of a Gymnasium environment under random actions.

Usage: python scripts/gym_bench.py ENV_ID [SECONDS]
Prints one JSON object: {"env": ..., "steps_per_sec": ..., "gymnasium": ...}.
`probrl env bench` runs this with the project's virtual environment, beside its own
measurement, so both numbers come from the same run.
"""

import json
import sys
import time

import gymnasium as gym


def main():
    env_id = sys.argv[1]
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
    env = gym.make(env_id)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(4096)]
    env.reset(seed=0)
    steps = 0
    start = time.perf_counter()
    while True:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        steps += len(actions)
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            break
    print(json.dumps({"env": env_id, "steps_per_sec": steps / elapsed, "gymnasium": gym.__version__}))


if __name__ == "__main__":
    main()
