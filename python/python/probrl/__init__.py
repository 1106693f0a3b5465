"""probrl: ARSM-family gradient estimators, Gymnasium-exact environments in Rust, and
the dissertation's experiments (Yue, *Boosting Deep Reinforcement Learning Algorithms
with Deep Probabilistic Models*).

- :mod:`probrl.estimators` — every estimator on NumPy batches (B, K, C), draw then
  assemble;
- :mod:`probrl.torch` — ARSM / ARS / RLOO gradients inside a PyTorch graph;
- :mod:`probrl.envs` — the native environments as Gymnasium envs
  (``gymnasium.make("probrl/CartPole-v1")``) and a vector env over the Rust VecEnv;
- :func:`train` / :func:`reproduce` — ``probrl train`` and ``probrl reproduce`` in
  process; :mod:`probrl.sweep` — reproduce grids as Ray Tune trials.
"""

from . import _native, estimators
from ._run import algorithms, reproduce, reproduce_targets, train

__version__: str = _native.__version__

try:  # Register the environments with Gymnasium when it is installed.
    import gymnasium as _gymnasium  # noqa: F401
except ImportError:  # pragma: no cover
    pass
else:
    from . import envs  # noqa: F401

__all__ = [
    "__version__",
    "estimators",
    "algorithms",
    "train",
    "reproduce",
    "reproduce_targets",
]
