#!/usr/bin/env python3
"""Steps per second of a Gymnasium environment under random actions.

Usage: python scripts/gym_bench.py ENV_ID [SECONDS]
Prints one JSON object: {"env": ..., "steps_per_sec": ..., "gymnasium": ...,
"physics_share": ...} (the last for MuJoCo tasks only, else null).
`probrl env bench` runs this with the project's virtual environment, beside its own
measurement, so both numbers come from the same run.
"""

import json
import sys
import time

import gymnasium as gym


def rate(env, actions, seconds, on_step=None):
    """Steps per second under the given actions, resetting finished episodes."""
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
            return steps, elapsed


def physics_share(env, actions, seconds):
    """For MuJoCo tasks: the share of `env.step` spent inside MuJoCo's `mj_step` and
    `mj_rnePostConstraint` calls, measured in a second pass so that the timing does not
    slow the first. 1 / share is what a wrapper with no overhead of its own around the
    same engine could reach."""
    if not hasattr(env.unwrapped, "do_simulation"):
        return None
    import mujoco

    spent = [0.0]
    originals = {name: getattr(mujoco, name) for name in ("mj_step", "mj_rnePostConstraint")}

    def timed(function):
        def call(*args, **kwargs):
            t = time.perf_counter()
            function(*args, **kwargs)
            spent[0] += time.perf_counter() - t
        return call

    for name, function in originals.items():
        setattr(mujoco, name, timed(function))
    try:
        _, elapsed = rate(env, actions, seconds)
    finally:
        for name, function in originals.items():
            setattr(mujoco, name, function)
    return spent[0] / elapsed


def main():
    env_id = sys.argv[1]
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
    env = gym.make(env_id)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(4096)]
    steps, elapsed = rate(env, actions, seconds)
    print(json.dumps({"env": env_id, "steps_per_sec": steps / elapsed, "gymnasium": gym.__version__,
                      "physics_share": physics_share(env, actions, seconds)}))


if __name__ == "__main__":
    main()
