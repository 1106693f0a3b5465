#!/usr/bin/env python3
"""Generate Gymnasium conformance fixtures for probrl's native environments.

Usage (after ./setup.sh has made the pinned virtual environment):

    .venv/bin/python scripts/gen_gym_fixtures.py

Needs gymnasium==1.4.0 (and numpy 2). Writes one JSON file per environment to
crates/envs/tests/fixtures/, with:

* "episodes": trajectories (at least 800 transitions) from random start states (set explicitly as float64 arrays,
  as `probrl env replay` does) under random actions -- continuous actions are drawn
  from 1.5x the action box, so out-of-bound actions are exercised -- recording for
  every step the state before it, the action, and Gymnasium's observation, reward,
  terminated flag and state after it;
* "resets": the observation and state of `reset(seed=s)` for s = 0..49, and one
  seeded episode from `reset(seed=123)` with its random actions -- probrl seeds
  NumPy's PCG64 exactly as Gymnasium does, so these must match bit for bit;
* for the Box2D tasks, "seeded_episodes": episodes from reset(seed) under random
  actions (a Box2D world has no state vector to set);
* "random_policy": mean and standard deviation of episode length and return of a
  uniformly random policy from Gymnasium's own reset distribution, with its time
  limit, over many seeded episodes.

The fixtures are committed; rerun this script only to regenerate them.
"""

import json
import math
import pathlib
import sys

import gymnasium as gym
import numpy as np

OUT = pathlib.Path(__file__).resolve().parent.parent / "crates" / "envs" / "tests" / "fixtures"
MIN_TRANSITIONS = 800
MAX_EPISODES = 100
MAX_STEPS = 150
RANDOM_POLICY_EPISODES = 1000
PI = math.pi

# Start-state samplers: the environment's own reset box and wider boxes that reach
# the termination and clipping boundaries.
START_BOXES = {
    "CartPole-v1": [([-0.05] * 4, [0.05] * 4), ([-2.0, -2.0, -0.2, -2.0], [2.0, 2.0, 0.2, 2.0])],
    "CartPoleContinuous-v0": None,  # probrl-only task: no Gymnasium counterpart
    "Acrobot-v1": [([-0.1] * 4, [0.1] * 4), ([-PI, -PI, -4 * PI, -9 * PI], [PI, PI, 4 * PI, 9 * PI])],
    "MountainCar-v0": [([-0.6, 0.0], [-0.4, 0.0]), ([-1.2, -0.07], [0.6, 0.07])],
    "MountainCarContinuous-v0": [([-0.6, 0.0], [-0.4, 0.0]), ([-1.2, -0.07], [0.6, 0.07])],
    "Pendulum-v1": [([-PI, -1.0], [PI, 1.0]), ([-10.0, -8.0], [10.0, 8.0])],
}


def sample_action(space, rng):
    if isinstance(space, gym.spaces.Discrete):
        return int(rng.integers(space.n))
    low = space.low.astype(np.float64)
    high = space.high.astype(np.float64)
    return rng.uniform(1.5 * low, 1.5 * high).astype(np.float32)


def encode_action(action):
    return action if isinstance(action, int) else [float(a) for a in action]


def episodes_for(env_id, rng):
    env = gym.make(env_id).unwrapped
    episodes = []
    e = 0
    while e < MAX_EPISODES and sum(len(ep["steps"]) for ep in episodes) < MIN_TRANSITIONS:
        env.reset(seed=int(rng.integers(2**31)))
        low, high = START_BOXES[env_id][e % len(START_BOXES[env_id])]
        start = rng.uniform(low, high)
        env.state = np.array(start, dtype=np.float64)
        steps = []
        for _ in range(MAX_STEPS):
            before = [float(s) for s in env.state]
            action = sample_action(env.action_space, rng)
            obs, reward, terminated, truncated, _ = env.step(action)
            steps.append(
                {
                    "state": before,
                    "action": encode_action(action),
                    "obs": [float(o) for o in obs],
                    "reward": float(reward),
                    "terminated": bool(terminated),
                    "next_state": [float(s) for s in env.state],
                }
            )
            if terminated:
                break
        episodes.append({"start": [float(s) for s in start], "steps": steps})
        e += 1
    return episodes


def resets_for(env_id, rng):
    env = gym.make(env_id)
    resets = []
    for seed in range(50):
        obs, _ = env.reset(seed=seed)
        resets.append({"seed": seed, "obs": [float(o) for o in obs], "state": [float(s) for s in env.unwrapped.state]})
    obs, _ = env.reset(seed=123)
    steps = []
    for _ in range(MAX_STEPS):
        action = sample_action(env.action_space, rng)
        obs, reward, terminated, truncated, _ = env.step(action)
        steps.append({"action": encode_action(action), "obs": [float(o) for o in obs], "reward": float(reward),
                      "terminated": bool(terminated), "truncated": bool(truncated)})
        if terminated or truncated:
            break
    return {"resets": resets, "seeded_episode": {"seed": 123, "steps": steps}}


def random_policy_stats(env_id, episodes=RANDOM_POLICY_EPISODES):
    env = gym.make(env_id)
    env.action_space.seed(0)
    lengths, returns = [], []
    for e in range(episodes):
        env.reset(seed=e)
        length, total = 0, 0.0
        while True:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            length += 1
            total += float(reward)
            if terminated or truncated:
                break
        lengths.append(length)
        returns.append(total)
    return {
        "episodes": episodes,
        "mean_length": float(np.mean(lengths)),
        "std_length": float(np.std(lengths, ddof=1)),
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns, ddof=1)),
    }


BOX2D_ENVS = ["LunarLander-v3", "LunarLanderContinuous-v3", "BipedalWalker-v3", "BipedalWalkerHardcore-v3"]
BOX2D_EPISODES = 12
BOX2D_MAX_STEPS = 400


def box2d_episodes(env_id, rng):
    """Seeded episodes: a Box2D world has no settable state vector, so probrl must
    reproduce them from the same seed (it uses NumPy's generator, as Gymnasium does).
    Each episode runs in a fresh env: BipedalWalker keeps one b2World across resets,
    so its later episodes would depend on the earlier ones (probrl starts every
    episode from a fresh world)."""
    episodes = []
    for e in range(BOX2D_EPISODES):
        env = gym.make(env_id).unwrapped
        seed = 1000 + e
        reset_obs, _ = env.reset(seed=seed)
        steps = []
        for _ in range(BOX2D_MAX_STEPS):
            action = sample_action(env.action_space, rng)
            if e % 3 == 0 and not isinstance(action, int):
                action = np.clip(action, -1, 1)  # some episodes inside the box only
            obs, reward, terminated, truncated, _ = env.step(action)
            steps.append({"action": encode_action(action), "obs": [float(o) for o in obs],
                          "reward": float(reward), "terminated": bool(terminated)})
            if terminated:
                break
        episodes.append({"seed": seed, "reset_obs": [float(o) for o in reset_obs], "steps": steps})
    return episodes


def main():
    if gym.__version__ != "1.4.0":
        sys.exit(f"gymnasium 1.4.0 is required, found {gym.__version__}")
    OUT.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2026)
    for env_id, boxes in START_BOXES.items():
        if boxes is None:
            continue
        fixture = {
            "env": env_id,
            "gymnasium": gym.__version__,
            "numpy": np.__version__,
            "episodes": episodes_for(env_id, rng),
            **resets_for(env_id, rng),
            "random_policy": random_policy_stats(env_id),
        }
        path = OUT / f"{env_id}.json"
        path.write_text(json.dumps(fixture, separators=(",", ":")) + "\n")
        steps = sum(len(e["steps"]) for e in fixture["episodes"])
        print(f"{path.name}: {steps} transitions, random policy {fixture['random_policy']}")
    for env_id in BOX2D_ENVS:
        fixture = {
            "env": env_id,
            "gymnasium": gym.__version__,
            "numpy": np.__version__,
            "box2d": __import__("Box2D").__version__,
            "seeded_episodes": box2d_episodes(env_id, rng),
            "random_policy": random_policy_stats(env_id, episodes=300),
        }
        path = OUT / f"{env_id}.json"
        path.write_text(json.dumps(fixture, separators=(",", ":")) + "\n")
        steps = sum(len(e["steps"]) for e in fixture["seeded_episodes"])
        print(f"{path.name}: {steps} transitions, random policy {fixture['random_policy']}")


if __name__ == "__main__":
    main()
