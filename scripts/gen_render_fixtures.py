#!/usr/bin/env python3
"""Gymnasium's rgb_array frames as PNG fixtures for crates/envs/tests/render.rs (the
Rust renderers must draw them): the classic control tasks at fixed states, and the
Box2D tasks along fixed action sequences from a seed (a frame drawn after every step,
as a video recorder does; the saved ones are listed).

    .venv/bin/python scripts/gen_render_fixtures.py   # gymnasium 1.4.0, pygame-ce 2.5.8

The MuJoCo tasks render through MuJoCo's EGL backend (MUJOCO_GL=egl; Mesa's software
driver where there is no GPU: apt-get install libegl1 libgl1-mesa-dri).

Writes crates/envs/tests/fixtures/render/{ENV}-{i}.png, states.json and
trajectories.json (Box2D) and mujoco-trajectories.json.
"""

import json
import math
import os
import pathlib

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np
import pygame

OUT = pathlib.Path(__file__).resolve().parent.parent / "crates" / "envs" / "tests" / "fixtures" / "render"

STATES = {
    "CartPole-v1": [[0.0, 0.0, 0.0, 0.0], [1.2, 0.0, 0.2, 0.0], [-1.7, 0.0, -0.19, 0.0]],
    "Pendulum-v1": [[0.0, 0.0], [2.0, 0.0], [-1.1, 0.0]],
    "Acrobot-v1": [[0.0, 0.0, 0.0, 0.0], [1.0, -0.5, 0.0, 0.0], [-2.5, 1.9, 0.0, 0.0]],
    "MountainCar-v0": [[-0.5, 0.0], [0.3, 0.0], [-1.1, 0.0]],
    "MountainCarContinuous-v0": [[-0.9, 0.0], [0.4, 0.0]],
}

# Engines in turn, so that the exhaust of every engine shows.
LANDER_ACTIONS = ([0] * 5 + [2] * 2 + [1] * 3 + [0] * 3 + [2] * 2 + [3] * 3) * 5
# A rough gait: hips and knees in antiphase.
WALKER_ACTIONS = [
    [round(0.9 * math.sin(t / 4), 3), round(-0.8 * math.cos(t / 4), 3), round(-0.9 * math.sin(t / 4), 3), round(0.8 * math.cos(t / 4), 3)]
    for t in range(80)
]
TRAJECTORIES = {
    "LunarLander-v3": {"seed": 3, "actions": LANDER_ACTIONS, "frames": [12, 45, 70, 88]},
    "LunarLanderContinuous-v3": {
        "seed": 7,
        "actions": [[0.8, -0.7], [0.2, 0.9], [-1.0, 0.0], [1.0, 0.6]] * 10,
        "frames": [20, 40],
    },
    "BipedalWalker-v3": {"seed": 1, "actions": WALKER_ACTIONS, "frames": [3, 15, 80]},
    "BipedalWalkerHardcore-v3": {"seed": 2, "actions": WALKER_ACTIONS[:40], "frames": [8, 40]},
}
MUJOCO_TRAJECTORIES = {
    "HalfCheetah-v5": {"seed": 0, "actions": [[0.5, -0.5, 0.3, -0.3, 0.8, -0.8]] * 20, "frames": [20]},
    "Hopper-v5": {"seed": 1, "actions": [[0.3, -0.6, 0.9]] * 12, "frames": [12]},
    "Walker2d-v5": {"seed": 2, "actions": [[0.4, -0.4, 0.2, -0.2, 0.6, -0.6]] * 3, "frames": [3]},
}


def save(frame, path):
    surface = pygame.surfarray.make_surface(np.transpose(frame, (1, 0, 2)))
    pygame.image.save(surface, str(path))


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for env_id, states in STATES.items():
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=0)
        for i, state in enumerate(states):
            env.unwrapped.state = np.array(state, dtype=np.float64)
            save(env.render(), OUT / f"{env_id}-{i}.png")
        env.close()
    (OUT / "states.json").write_text(json.dumps(STATES, indent=1) + "\n")
    for name, runs in [("trajectories.json", TRAJECTORIES), ("mujoco-trajectories.json", MUJOCO_TRAJECTORIES)]:
        for env_id, run in runs.items():
            env = gym.make(env_id, render_mode="rgb_array")
            env.reset(seed=run["seed"])
            for step, action in enumerate(run["actions"], start=1):
                env.step(np.array(action, dtype=np.float32) if isinstance(action, list) else action)
                frame = env.render()
                if step in run["frames"]:
                    save(frame, OUT / f"{env_id}-step{step}.png")
            env.close()
        (OUT / name).write_text(json.dumps(runs) + "\n")


if __name__ == "__main__":
    main()
