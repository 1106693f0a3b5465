"""Gradient estimators for categorical variables on NumPy arrays (dissertation Ch. 2).

Logits have shape ``(B, K, C)``: B independent rows (data points, states), each a
vector of K categorical variables with C categories. Every estimator works in the two
phases of the Rust API, so that your own batched model scores every action in one call:

1. *draw*: ``d = arsm(logits, rng)`` samples the true actions ``d.true_actions`` (B, K)
   and the unique pseudo actions ``d.pseudo_actions`` (N, K) that differ from them
   (row b's are ``d.pseudo_actions[d.offsets[b]:d.offsets[b + 1]]``; ``d.pseudo_rows``
   says which row each belongs to);
2. *assemble*: ``g = d.gradient(f_true, f_pseudo)`` gives the estimate of
   ``∇_logits E[f(z)]`` for every row, shape (B, K, C).

``d.estimate(f)`` does both with one call of ``f(rows, actions) -> rewards``.

Rows draw from one :class:`Generator` in order, so a batch of B rows gives the same
numbers as B single-row draws, and a seed gives the numbers of ``probrl grad`` (see
:func:`monte_carlo`) bit for bit.

Sequential and hierarchical models (Algorithm 3): draw layer by layer with the same
generator, each layer's rewards computed with the downstream layers re-sampled.
RELAX is not here: it trains a control-variate network, which belongs in your model
(``probrl train relax`` and ``probrl vae --estimator relax`` run probrl's).
"""

from __future__ import annotations

import json
from typing import Callable

import numpy as np

from . import _native

Generator = _native.Generator

__all__ = [
    "Generator",
    "ArsmDraw",
    "ArsDraw",
    "ArDraw",
    "ScoreDraw",
    "RelaxedDraw",
    "arsm",
    "arsm_from_noise",
    "ars",
    "ar",
    "reinforce",
    "rloo",
    "gumbel_softmax",
    "true_gradient",
    "monte_carlo",
]

RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _real(x, name: str) -> np.ndarray:
    a = np.asarray(x)
    if a.dtype.kind not in "fiu":
        raise TypeError(f"{name} must be an array of real numbers, got dtype {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.float64)


def _logits(x) -> np.ndarray:
    a = _real(x, "logits")
    if a.ndim != 3:
        raise ValueError(f"logits must have shape (B, K, C), got shape {a.shape}")
    return a


def _vector(x, name: str) -> np.ndarray:
    a = _real(x, name)
    if a.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {a.shape}")
    return a


def _generator(rng) -> "Generator":
    if isinstance(rng, Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return Generator(int(rng))
    raise TypeError(f"rng must be a probrl.estimators.Generator or a seed, got {type(rng).__name__}")


class _SwapDraw:
    """The shared face of ARSM and ARS draws."""

    def __init__(self, native):
        self._native = native
        self.true_actions: np.ndarray = native.true_actions
        """The sampled actions z, (B, K)."""
        self.pseudo_actions: np.ndarray = native.pseudo_actions
        """Every row's unique pseudo actions that differ from z, concatenated, (N, K)."""
        self.offsets: np.ndarray = native.offsets
        """Row b's pseudo actions are ``pseudo_actions[offsets[b]:offsets[b + 1]]``."""

    @property
    def pseudo_rows(self) -> np.ndarray:
        """The row of each pseudo action, (N,)."""
        return np.repeat(np.arange(len(self.offsets) - 1), np.diff(self.offsets))

    @property
    def evaluations(self) -> np.ndarray:
        """Reward evaluations per row: the true action plus its pseudo actions, (B,)."""
        return 1 + np.diff(self.offsets)

    def _rewards(self, f_true, f_pseudo):
        return _vector(f_true, "true_rewards"), _vector(f_pseudo, "pseudo_rewards")

    def _evaluate(self, f: RewardFn):
        b = self.true_actions.shape[0]
        rows = np.concatenate([np.arange(b), self.pseudo_rows])
        actions = np.concatenate([self.true_actions, self.pseudo_actions])
        rewards = _vector(f(rows, actions), "rewards returned by f")
        if rewards.shape[0] != rows.shape[0]:
            raise ValueError(f"f returned {rewards.shape[0]} rewards for {rows.shape[0]} actions")
        return rewards[:b], rewards[b:]


class ArsmDraw(_SwapDraw):
    """ARSM draws (eq. 2.9 / A.13): at most C(C−1)/2 pseudo actions per row."""

    @property
    def pseudo_action_proportion(self) -> np.ndarray:
        """Fig A.4's pseudo-action proportion of each row, (B,)."""
        return self._native.pseudo_action_proportion

    @property
    def shut_down(self) -> np.ndarray:
        """(B, K) flags: dimensions that no swap changes (Theorem 5 zeroes them)."""
        return self._native.shut_down

    def gradient(self, true_rewards, pseudo_rewards, sparse: bool = False) -> np.ndarray:
        """The ARSM estimate of ∇_logits E[f], (B, K, C), from f(z) (B,) and f of every
        pseudo action (N,); ``sparse=True`` is Theorem 5's sparse ARSM (CARSM)."""
        t, p = self._rewards(true_rewards, pseudo_rewards)
        return self._native.gradient(t, p, sparse)

    def estimate(self, f: RewardFn, sparse: bool = False) -> np.ndarray:
        """Calls ``f(rows, actions)`` once on every true and pseudo action (rows (M,),
        actions (M, K), the true actions first) and returns the gradient."""
        return self.gradient(*self._evaluate(f), sparse=sparse)


class ArsDraw(_SwapDraw):
    """ARS draws (eq. 2.8 / A.12): a random reference category per dimension."""

    @property
    def reference(self) -> np.ndarray:
        """The reference categories j, (B, K)."""
        return self._native.reference

    def gradient(self, true_rewards, pseudo_rewards) -> np.ndarray:
        """The ARS estimate, (B, K, C)."""
        return self._native.gradient(*self._rewards(true_rewards, pseudo_rewards))

    def estimate(self, f: RewardFn) -> np.ndarray:
        """:meth:`ArsmDraw.estimate` for ARS."""
        return self.gradient(*self._evaluate(f))


class ArDraw:
    """AR draws (eq. 2.5 / A.11): one evaluation per row."""

    def __init__(self, native):
        self._native = native
        self.true_actions: np.ndarray = native.true_actions
        """The sampled actions z, (B, K)."""

    def gradient(self, rewards) -> np.ndarray:
        """The AR estimate, (B, K, C), from f(z) per row (B,)."""
        return self._native.gradient(_vector(rewards, "rewards"))

    def estimate(self, f: RewardFn) -> np.ndarray:
        """Calls ``f(rows, actions)`` on the true actions and returns the gradient."""
        b = self.true_actions.shape[0]
        return self.gradient(f(np.arange(b), self.true_actions))


class ScoreDraw:
    """n samples per row for REINFORCE (n = 1, eq. 2.4) or RLOO (n ≥ 2)."""

    def __init__(self, native):
        self._native = native
        self.actions: np.ndarray = native.actions
        """The sampled action vectors, (B, n, K)."""

    def gradient(self, rewards) -> np.ndarray:
        """The estimate, (B, K, C), from the rewards of the samples, (B, n)."""
        r = _real(rewards, "rewards")
        if r.ndim == 1 and self.actions.shape[1] == 1:
            r = r[:, None]
        if r.ndim != 2:
            raise ValueError(f"rewards must have shape (B, n), got shape {r.shape}")
        return self._native.gradient(np.ascontiguousarray(r))

    def estimate(self, f: RewardFn) -> np.ndarray:
        """Calls ``f(rows, actions)`` once on all B·n samples and returns the gradient."""
        b, n, k = self.actions.shape
        rows = np.repeat(np.arange(b), n)
        rewards = _vector(f(rows, self.actions.reshape(b * n, k)), "rewards returned by f")
        return self.gradient(rewards.reshape(b, n))


class RelaxedDraw:
    """Gumbel-Softmax draws y = softmax((φ + G)/τ) (biased, reparameterised)."""

    def __init__(self, native):
        self._native = native
        self.soft: np.ndarray = native.soft
        """The relaxed samples y, (B, K, C)."""
        self.hard: np.ndarray = native.hard
        """argmax_c y_kc, distributed exactly as Cat(σ(φ_k)), (B, K)."""

    def backward(self, grad_soft) -> np.ndarray:
        """Chains ∂f̃/∂y (B, K, C) to the logits. Straight-through Gumbel-Softmax
        evaluates f at ``hard`` and uses this same backward pass."""
        g = _real(grad_soft, "grad_soft")
        if g.ndim != 3:
            raise ValueError(f"grad_soft must have shape (B, K, C), got shape {g.shape}")
        return self._native.backward(g)


def arsm(logits, rng) -> ArsmDraw:
    """ARSM draws for logits (B, K, C) from ``rng`` (a :class:`Generator` or a seed)."""
    return ArsmDraw(_native.SwapDraw.arsm(_logits(logits), _generator(rng)))


def arsm_from_noise(logits, exponentials) -> ArsmDraw:
    """ARSM draws for given noise: Exp(1) values e (B, K, C), π = e / Σe per dimension —
    what :func:`arsm` draws itself — e.g. the noise that chose an RL action (CARSM)."""
    return ArsmDraw(_native.SwapDraw.arsm_from_exponentials(_logits(logits), _real(exponentials, "exponentials")))


def ars(logits, rng) -> ArsDraw:
    """ARS draws for logits (B, K, C)."""
    return ArsDraw(_native.SwapDraw.ars(_logits(logits), _generator(rng)))


def ar(logits, rng) -> ArDraw:
    """AR draws for logits (B, K, C)."""
    return ArDraw(_native.ArDraw(_logits(logits), _generator(rng)))


def reinforce(logits, rng) -> ScoreDraw:
    """One sample per row for REINFORCE."""
    return ScoreDraw(_native.ScoreDraw(_logits(logits), 1, _generator(rng)))


def rloo(logits, rng, samples: int = 2) -> ScoreDraw:
    """``samples`` ≥ 2 samples per row for RLOO (Kool et al. 2019)."""
    if samples < 2:
        raise ValueError(f"RLOO needs at least 2 samples, got {samples}")
    return ScoreDraw(_native.ScoreDraw(_logits(logits), int(samples), _generator(rng)))


def gumbel_softmax(logits, rng, temperature: float = 0.2) -> RelaxedDraw:
    """Gumbel-Softmax draws at temperature τ > 0 (0.2: the authors' toy setting)."""
    return RelaxedDraw(_native.RelaxedDraw(_logits(logits), float(temperature), _generator(rng)))


def true_gradient(logits, rewards) -> np.ndarray:
    """The exact ∇_logits E[f(z)] by enumeration, (B, K, C). ``rewards`` is (B, C**K):
    f of every action vector in odometer order, the first dimension fastest (for
    K = 1, simply f(c) per category)."""
    r = _real(rewards, "rewards")
    if r.ndim != 2:
        raise ValueError(f"rewards must have shape (B, C**K), got shape {r.shape}")
    return _native.true_gradient(_logits(logits), np.ascontiguousarray(r))


def monte_carlo(
    estimator: str,
    logits,
    rewards,
    samples: int = 10_000,
    seed: int = 0,
    temperature: float = 0.2,
    rloo_samples: int = 2,
) -> dict:
    """``probrl grad``'s Monte Carlo study of one estimator on E[f(z)], z ~ Cat(σ(φ)),
    for one logit vector (C,) and f per category (C,): the same JSON object as
    ``probrl grad --json`` for the same arguments (mean, variance, standard error, the
    true gradient, the largest |mean − true| in standard errors)."""
    logits = _vector(logits, "logits")
    rewards = _vector(rewards, "rewards")
    if samples < 1:
        raise ValueError("samples must be at least 1")
    return json.loads(
        _native.monte_carlo(
            str(estimator),
            logits.tolist(),
            rewards.tolist(),
            int(samples),
            int(seed),
            float(temperature),
            int(rloo_samples),
        )
    )

