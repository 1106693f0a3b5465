#!/usr/bin/env python3
"""Gymnasium's rgb_array frames of the classic control tasks at fixed states, as PNG
fixtures for crates/envs/tests/render.rs (the Rust renderers must draw them).

    .venv/bin/python scripts/gen_render_fixtures.py   # gymnasium 1.4.0, pygame 2.5

Writes crates/envs/tests/fixtures/render/{ENV}-{i}.png and states.json.
"""

import json
import pathlib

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


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for env_id, states in STATES.items():
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=0)
        for i, state in enumerate(states):
            env.unwrapped.state = np.array(state, dtype=np.float64)
            frame = env.render()
            surface = pygame.surfarray.make_surface(np.transpose(frame, (1, 0, 2)))
            pygame.image.save(surface, str(OUT / f"{env_id}-{i}.png"))
        env.close()
    (OUT / "states.json").write_text(json.dumps(STATES, indent=1) + "\n")


if __name__ == "__main__":
    main()
