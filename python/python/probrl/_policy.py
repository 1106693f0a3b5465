"""Trained agents: :func:`load` a run directory's agent and act with it as
Stable-Baselines3's ``model.predict`` does; :func:`evaluate_policy` as SB3's."""

from __future__ import annotations

import os
from typing import Any, List, Optional, Tuple, Union

import numpy as np

from . import _native

PathLike = Union[str, "os.PathLike[str]"]


class Policy:
    """A trained agent loaded from its run directory (``probrl train … --out DIR``),
    acting on raw observations exactly as the training loop's evaluation did (its own
    observation normalisation, action rescaling and clipping inside).

    Attributes: ``algo``, ``env_id``, ``seed`` (the run's), ``obs_dim``, ``act_dim``,
    ``discrete``.
    """

    def __init__(self, native: "_native.Policy") -> None:
        self._native = native
        self.algo: str = native.algo
        self.env_id: str = native.env_id
        self.seed: int = native.seed
        self.obs_dim: int = native.obs_dim
        self.act_dim: int = native.act_dim
        self.discrete: bool = native.discrete

    def __repr__(self) -> str:
        return f"Policy(algo={self.algo!r}, env_id={self.env_id!r}, seed={self.seed})"

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> Tuple[np.ndarray, Any]:
        """The action at ``observation`` and the (unchanged) recurrent ``state``, as
        Stable-Baselines3's ``predict``: one observation of shape ``(obs_dim,)`` gives
        one action, a batch ``(n, obs_dim)`` gives ``n``. Box actions are ``float32``
        within the bounds; discrete ones ``int64`` indices. ``deterministic`` takes
        the policy's mode (SB3's default, False, samples from the policy's own stream,
        seeded from the run's seed)."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim == 1 and obs.shape[0] == self.obs_dim:
            rows, single = 1, True
        elif obs.ndim == 2 and obs.shape[1] == self.obs_dim:
            rows, single = obs.shape[0], False
        else:
            raise ValueError(
                f"an observation of shape {obs.shape}; the {self.algo} policy of {self.env_id} "
                f"takes ({self.obs_dim},) or (n, {self.obs_dim})"
            )
        flat = self._native.act(np.ascontiguousarray(obs).ravel().tolist(), rows, deterministic)
        if self.discrete:
            actions = np.asarray(flat, dtype=np.int64).reshape(rows)
        else:
            actions = np.asarray(flat, dtype=np.float32).reshape(rows, self.act_dim)
        return (actions[0] if single else actions), state

    def evaluate(
        self, episodes: int = 5, seed: Optional[int] = None, deterministic: bool = True
    ) -> List[float]:
        """The returns of ``episodes`` episodes on the native environment, as ``probrl
        eval`` plays them: with the run's seed (the default) the first ones repeat the
        run's last evaluation."""
        if episodes < 1:
            raise ValueError("episodes must be at least 1")
        seed = self.seed if seed is None else seed
        return self._native.evaluate(seed, self._native.last_evaluation, episodes, deterministic)


def load(run_dir: PathLike, env: Optional[str] = None) -> Policy:
    """The trained agent of the run in ``run_dir`` (it needs its checkpoint), to act on
    ``env`` (default: the run's environment; another must have the same shapes)."""
    return Policy(_native.Policy(os.fspath(run_dir), env))


def evaluate_policy(
    model: Any,
    env: Any,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    return_episode_rewards: bool = False,
    seed: Optional[int] = None,
) -> Union[Tuple[float, float], Tuple[List[float], List[int]]]:
    """Stable-Baselines3's ``evaluate_policy`` on one Gymnasium env (``gymnasium.make``
    of a ``probrl/…`` task or of Gymnasium's own): ``(mean, std)`` of the episodes'
    returns, or with ``return_episode_rewards`` their returns and lengths. ``model``
    is anything with SB3's ``predict``; ``seed`` resets episode ``i`` with ``seed + i``
    (default: unseeded, as SB3)."""
    if n_eval_episodes < 1:
        raise ValueError("n_eval_episodes must be at least 1")
    returns: List[float] = []
    lengths: List[int] = []
    for i in range(n_eval_episodes):
        obs, _ = env.reset(seed=None if seed is None else seed + i)
        total, steps, done = 0.0, 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            steps += 1
            done = bool(terminated or truncated)
        returns.append(total)
        lengths.append(steps)
    if return_episode_rewards:
        return returns, lengths
    return float(np.mean(returns)), float(np.std(returns))
