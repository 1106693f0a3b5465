#!/usr/bin/env python3
"""Generate MuJoCo conformance fixtures for probrl's native MuJoCo tasks.

Usage (after ./setup.sh, which installs gymnasium 1.4.0 and mujoco 3.17.0 in .venv):

    .venv/bin/python scripts/gen_mujoco_fixtures.py

For every task and version it records episodes of up to 100 steps under random actions
(drawn from 1.2x the action box, so MuJoCo's control clamping is exercised): the
qpos and qvel, observation and info after `reset(seed=s)` (probrl checks that its own
seeded reset gives them, then sets the state with `set_state`, as `probrl env replay`
does), the actions, and Gymnasium's observation, reward, terminated flag and info
(scalars and arrays) per step. Writes crates/envs/tests/fixtures/mujoco/<ID>.json (committed).
"""

import json
import pathlib
import sys

import gymnasium as gym
import mujoco
import numpy as np

OUT = pathlib.Path(__file__).resolve().parent.parent / "crates" / "envs" / "tests" / "fixtures" / "mujoco"
IDS = [f"{task}-v{v}" for task in ["HalfCheetah", "Hopper", "Walker2d", "Swimmer", "Reacher", "Ant", "Humanoid"] for v in (4, 5)]
EPISODES = 5
MAX_STEPS = 100


def scalars(info):
    return {k: float(v) for k, v in info.items() if np.ndim(v) == 0}


def arrays(info):
    """The array-valued keys (Humanoid-v5's tendon lengths and velocities)."""
    return {k: [float(x) for x in np.ravel(v)] for k, v in info.items() if np.ndim(v) > 0}


def main():
    if gym.__version__ != "1.4.0" or mujoco.__version__ != "3.17.0":
        sys.exit(f"gymnasium 1.4.0 and mujoco 3.17.0 are required, found {gym.__version__}, {mujoco.__version__}")
    OUT.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2027)
    for env_id in IDS:
        env = gym.make(env_id).unwrapped
        episodes = []
        for e in range(EPISODES):
            seed = 500 + e
            _, reset_info = env.reset(seed=seed)
            state = [float(x) for x in np.concatenate([env.data.qpos, env.data.qvel])]
            reset_obs = [float(o) for o in env._get_obs()]
            steps = []
            for _ in range(MAX_STEPS):
                low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
                action = rng.uniform(1.2 * low, 1.2 * high).astype(np.float32)
                obs, reward, terminated, truncated, info = env.step(action)
                steps.append({
                    "action": [float(a) for a in action],
                    "obs": [float(o) for o in obs],
                    "reward": float(reward),
                    "terminated": bool(terminated),
                    "info": scalars(info),
                    "info_arrays": arrays(info),
                })
                if terminated:
                    break
            episodes.append({"seed": seed, "state": state, "reset_obs": reset_obs,
                             "reset_info": scalars(reset_info), "reset_info_arrays": arrays(reset_info),
                             "steps": steps})
        fixture = {"env": env_id, "gymnasium": gym.__version__, "mujoco": mujoco.__version__, "episodes": episodes}
        (OUT / f"{env_id}.json").write_text(json.dumps(fixture, separators=(",", ":")) + "\n")
        print(f"{env_id}: {sum(len(e['steps']) for e in episodes)} transitions")


if __name__ == "__main__":
    main()
