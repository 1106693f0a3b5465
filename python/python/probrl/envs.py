"""probrl's native environments as Gymnasium environments.

Importing :mod:`probrl` registers every environment of this build under the
``probrl/`` namespace, with Gymnasium's own time limits and reward thresholds::

    import gymnasium, probrl
    env = gymnasium.make("probrl/CartPole-v1")
    envs = gymnasium.make_vec("probrl/HalfCheetah-v5", num_envs=8,
                              vectorization_mode="vector_entry_point")

Seeded episodes equal Gymnasium's transition by transition (same dynamics, rewards,
termination, NumPy-exact reset noise); observations have the space's dtype.
:class:`VectorEnv` steps the copies in parallel in Rust threads, with the GIL released,
and resets finished episodes in the same step (``autoreset_mode`` SAME_STEP: the last
observation of a finished episode is in ``infos["final_obs"]``). ``render_mode=
"rgb_array"`` draws frames as Gymnasium does on the tasks that render (classic control);
the vector env does not render.
"""

from __future__ import annotations

import os
from typing import Any, Dict, Optional, Tuple

import numpy as np

from . import _native

try:
    import gymnasium as gym
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode
    from gymnasium.vector.utils import batch_space
except ImportError as e:  # pragma: no cover - exercised only without gymnasium
    raise ImportError("probrl.envs needs gymnasium: pip install 'gymnasium>=1.0'") from e

__all__ = ["ProbrlEnv", "VectorEnv", "env_ids", "register_envs"]

NAMESPACE = "probrl"


def _mujoco_assets() -> None:
    # The MuJoCo tasks read Gymnasium's model files; point them there unless told.
    if "PROBRL_MUJOCO_ASSETS" not in os.environ:
        assets = os.path.join(os.path.dirname(gym.__file__), "envs", "mujoco", "assets")
        if os.path.isdir(assets):
            os.environ["PROBRL_MUJOCO_ASSETS"] = assets


def _space(description: tuple) -> spaces.Space:
    kind = description[0]
    if kind == "discrete":
        return spaces.Discrete(int(description[1]))
    if kind == "box":
        _, low, high, dtype = description
        return spaces.Box(low=np.asarray(low, dtype=dtype), high=np.asarray(high, dtype=dtype), dtype=dtype)
    if kind == "multi_discrete":
        return spaces.MultiDiscrete(np.asarray(description[1], dtype=np.int64))
    raise ValueError(f"unknown space {kind}")  # pragma: no cover


def _native_action(space: spaces.Space, action: Any):
    if isinstance(space, spaces.Discrete):
        a = np.asarray(action)
        if a.shape != () or a.dtype.kind not in "iu":
            raise TypeError(f"a Discrete action must be an integer, got {action!r}")
        return int(a)
    if isinstance(space, spaces.Box):
        a = np.asarray(action)
        if a.dtype.kind not in "fiu":
            raise TypeError(f"a Box action must be real numbers, got dtype {a.dtype}")
        return np.ascontiguousarray(a, dtype=np.float64).reshape(-1)
    return [int(v) for v in np.asarray(action).reshape(-1)]


def _info(native: Dict[str, Any]) -> Dict[str, Any]:
    return {k: (float(v) if isinstance(v, float) else v) for k, v in native.items()}


class ProbrlEnv(gym.Env):
    """One native environment (registered as ``probrl/<ID>``; Gymnasium's ``make``
    adds the time limit)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, env_id: str, render_mode: Optional[str] = None, camera_name: Optional[str] = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"probrl environments render as rgb_array only (render_mode={render_mode!r})")
        _mujoco_assets()
        self._env = _native.NativeEnv(env_id, False)
        if render_mode is not None:
            fps = self._env.render_fps()
            if fps is None:
                raise ValueError(f"{env_id} cannot render (classic control and Box2D tasks can)")
            self.metadata = {**self.metadata, "render_fps": fps}
            self._env.set_rendering(True)
            if camera_name is not None:
                self._env.set_camera(camera_name)
        self.env_id = env_id
        observation, action = _native.spaces(env_id)
        self.observation_space = _space(observation)
        self.action_space = _space(action)
        self._obs_dtype = self.observation_space.dtype
        self.render_mode = render_mode

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        obs, info = self._env.reset(seed)
        return obs.astype(self._obs_dtype, copy=False), _info(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self._env.step(_native_action(self.action_space, action))
        return obs.astype(self._obs_dtype, copy=False), float(reward), terminated, truncated, _info(info)

    def render(self):
        """The current frame (``render_mode="rgb_array"``: height × width × 3 uint8, as
        Gymnasium's), or None without a render mode."""
        if self.render_mode is None:
            return None
        return self._env.render()


class VectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of one environment stepped in parallel by the Rust VecEnv
    on ``threads`` threads (default: one per core), with the registered time limit or
    ``max_episode_steps``; copy i is reset with ``seed + i``, as Gymnasium's vector
    envs do."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        env_id: str,
        num_envs: int,
        threads: Optional[int] = None,
        max_episode_steps: Optional[int] = None,
        render_mode: Optional[str] = None,
    ):
        if render_mode is not None:
            raise ValueError(f"probrl environments do not render (render_mode={render_mode!r})")
        _mujoco_assets()
        self._envs = _native.NativeVecEnv(env_id, int(num_envs), threads, max_episode_steps)
        self.env_id = env_id
        self.num_envs = int(num_envs)
        observation, action = _native.spaces(env_id)
        self.single_observation_space = _space(observation)
        self.single_action_space = _space(action)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._obs_dtype = self.single_observation_space.dtype
        self.render_mode = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise TypeError("VectorEnv.reset takes one integer seed (copy i gets seed + i)")
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(int(seed))
        obs = self._envs.reset(None if seed is None else int(seed))
        return obs.astype(self._obs_dtype, copy=False), {}

    def step(self, actions) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Dict[str, Any]]:
        space = self.single_action_space
        native = np.asarray(actions)
        if native.ndim == 0 or native.shape[0] != self.num_envs:
            raise ValueError(f"{native.shape[0] if native.ndim else 1} actions for {self.num_envs} environments")
        if isinstance(space, spaces.Box):
            if native.dtype.kind not in "fiu":
                raise TypeError(f"Box actions must be real numbers, got dtype {native.dtype}")
            native = np.ascontiguousarray(native, dtype=np.float64).reshape(self.num_envs, -1)
        else:
            if native.dtype.kind not in "iu":
                raise TypeError(f"discrete actions must be integers, got dtype {native.dtype}")
            native = native.reshape(self.num_envs, -1).tolist()
            if isinstance(space, spaces.Discrete):
                native = [a[0] for a in native]
        obs, rewards, terminated, truncated, finals = self._envs.step(native)
        infos: Dict[str, Any] = {}
        done = np.array([f is not None for f in finals])
        if done.any():
            final_obs = np.empty(self.num_envs, dtype=object)
            for i, f in enumerate(finals):
                if f is not None:
                    final_obs[i] = f.astype(self._obs_dtype, copy=False)
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done
            infos["final_info"] = {}
            infos["_final_info"] = done
        return obs.astype(self._obs_dtype, copy=False), rewards, terminated, truncated, infos


def env_ids() -> Dict[str, Dict[str, Any]]:
    """Every environment this build offers: ID → its time limit, reward threshold and
    description."""
    return {
        env_id: {"max_episode_steps": steps, "reward_threshold": threshold, "description": about}
        for env_id, steps, threshold, about in _native.env_specs()
    }


def register_envs() -> None:
    """Registers every environment as ``probrl/<ID>`` (done on ``import probrl``)."""
    for env_id, spec in env_ids().items():
        full = f"{NAMESPACE}/{env_id}"
        if full in gym.registry:
            continue
        gym.register(
            id=full,
            entry_point="probrl.envs:ProbrlEnv",
            vector_entry_point="probrl.envs:VectorEnv",
            max_episode_steps=spec["max_episode_steps"],
            reward_threshold=spec["reward_threshold"],
            kwargs={"env_id": env_id},
        )


register_envs()
