"""ARSM, ARS, AR, RLOO and REINFORCE gradients inside a PyTorch graph.

:func:`estimate` samples categorical actions from logits (B, K, C) and returns the
rewards of the sampled actions as a tensor whose gradient with respect to the logits is
the estimator's — so ``estimate(...).sum().backward()`` puts an unbiased estimate of
``∇ Σ_b E[f_b(z_b)]`` into every parameter upstream of the logits::

    import probrl.torch as pt
    est = pt.CategoricalEstimator("arsm", seed=0)
    f, z = est(logits, reward)      # reward(rows, actions) -> (M,) tensor
    f.mean().backward()

``reward(rows, actions)`` is called once per estimate, under ``torch.no_grad()``, on
every action the estimator needs (the sampled ones first, then the pseudo actions):
``rows`` (M,) says which batch row each action vector ``actions`` (M, K) belongs to.
The reward is held fixed in the estimate; gradients of the reward's own parameters (a
decoder) come from differentiating it at the sampled actions ``z`` yourself.

The estimates are the NumPy estimators' (:mod:`probrl.estimators`) and draw from the
module's :class:`~probrl.estimators.Generator`: a seed reproduces them bit for bit.
"""

from __future__ import annotations

from typing import Callable, Tuple, Union

import numpy as np
import torch

from . import estimators as _est

__all__ = ["ESTIMATORS", "CategoricalEstimator", "estimate"]

ESTIMATORS = ("arsm", "ars", "ar", "rloo", "reinforce")
"""The estimators :func:`estimate` offers."""

RewardFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def _rewards(reward: RewardFn, rows: np.ndarray, actions: np.ndarray, like: torch.Tensor) -> np.ndarray:
    with torch.no_grad():
        out = reward(
            torch.from_numpy(rows).to(like.device),
            torch.from_numpy(actions).to(like.device),
        )
    out = torch.as_tensor(out)
    if out.shape != (rows.shape[0],):
        raise ValueError(f"reward returned shape {tuple(out.shape)} for {rows.shape[0]} actions")
    values = out.detach().to("cpu", torch.float64).numpy()
    if not np.isfinite(values).all():
        raise ValueError("reward returned a NaN or infinite value")
    return values


class _Estimate(torch.autograd.Function):
    """f(z) per row forward; the estimator's ∇_logits E[f] backward."""

    @staticmethod
    def forward(ctx, logits, reward, rng, estimator, samples, sparse):
        phi = logits.detach().to("cpu", torch.float64).numpy()
        b = phi.shape[0]
        if estimator in ("arsm", "ars"):
            draw = _est.arsm(phi, rng) if estimator == "arsm" else _est.ars(phi, rng)
            rows = np.concatenate([np.arange(b), draw.pseudo_rows])
            actions = np.concatenate([draw.true_actions, draw.pseudo_actions])
            f = _rewards(reward, rows, actions, logits)
            if estimator == "arsm":
                grad = draw.gradient(f[:b], f[b:], sparse=sparse)
            else:
                grad = draw.gradient(f[:b], f[b:])
            value, z = f[:b], draw.true_actions
        elif estimator == "ar":
            draw = _est.ar(phi, rng)
            value = _rewards(reward, np.arange(b), draw.true_actions, logits)
            grad, z = draw.gradient(value), draw.true_actions
        else:
            draw = _est.rloo(phi, rng, samples) if estimator == "rloo" else _est.reinforce(phi, rng)
            _, n, k = draw.actions.shape
            f = _rewards(reward, np.repeat(np.arange(b), n), draw.actions.reshape(b * n, k), logits)
            grad = draw.gradient(f.reshape(b, n))
            value, z = f.reshape(b, n).mean(axis=1), draw.actions
            if estimator == "reinforce":
                z = z[:, 0]
        ctx.save_for_backward(torch.from_numpy(grad).to(logits.device, logits.dtype))
        z = torch.from_numpy(np.ascontiguousarray(z)).to(logits.device)
        ctx.mark_non_differentiable(z)
        return torch.from_numpy(value).to(logits.device, logits.dtype), z

    @staticmethod
    def backward(ctx, grad_value, _grad_z):
        (grad,) = ctx.saved_tensors
        return grad_value[:, None, None] * grad, None, None, None, None, None


def estimate(
    logits: torch.Tensor,
    reward: RewardFn,
    rng: Union[_est.Generator, int],
    estimator: str = "arsm",
    samples: int = 2,
    sparse: bool = False,
) -> Tuple[torch.Tensor, torch.Tensor]:
    """Samples z ~ Π_k Cat(softmax(logits[b, k])) per row and returns ``(f, z)``:
    ``f`` (B,) the rewards of the samples (for RLOO the mean of the ``samples`` draws),
    differentiable with the estimator's gradient; ``z`` the sampled actions (B, K) (for
    RLOO (B, samples, K)). ``sparse`` is Theorem 5's sparse ARSM (CARSM)."""
    if estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator {estimator!r}; known: {', '.join(ESTIMATORS)}")
    if not isinstance(logits, torch.Tensor):
        raise TypeError(f"logits must be a torch.Tensor, got {type(logits).__name__}")
    if not logits.is_floating_point():
        raise TypeError(f"logits must be floating point, got {logits.dtype}")
    if logits.dim() != 3:
        raise ValueError(f"logits must have shape (B, K, C), got {tuple(logits.shape)}")
    if estimator == "rloo" and samples < 2:
        raise ValueError(f"RLOO needs at least 2 samples, got {samples}")
    rng = _est._generator(rng)
    return _Estimate.apply(logits, reward, rng, estimator, int(samples), bool(sparse))


class CategoricalEstimator(torch.nn.Module):
    """:func:`estimate` with its own seeded generator (no parameters of its own)."""

    def __init__(self, estimator: str = "arsm", seed: int = 0, samples: int = 2, sparse: bool = False):
        super().__init__()
        if estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {estimator!r}; known: {', '.join(ESTIMATORS)}")
        self.estimator = estimator
        self.samples = samples
        self.sparse = sparse
        self.rng = _est.Generator(seed)

    def forward(self, logits: torch.Tensor, reward: RewardFn) -> Tuple[torch.Tensor, torch.Tensor]:
        """``(f, z)`` as :func:`estimate`."""
        return estimate(logits, reward, self.rng, self.estimator, self.samples, self.sparse)

    def extra_repr(self) -> str:
        return f"estimator={self.estimator!r}, samples={self.samples}, sparse={self.sparse}"

