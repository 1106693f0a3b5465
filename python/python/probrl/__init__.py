"""probrl: ARSM-family gradient estimators, Gymnasium-exact environments in Rust, and
the dissertation's experiments (Yue, *Boosting Deep Reinforcement Learning Algorithms
with Deep Probabilistic Models*).

- :mod:`probrl.estimators` — every estimator on NumPy batches (B, K, C), draw then
  assemble;
- :mod:`probrl.torch` — ARSM / ARS / RLOO gradients inside a PyTorch graph;
- :mod:`probrl.envs` — the native environments as Gymnasium envs
  (``gymnasium.make("probrl/CartPole-v1")``) and a vector env over the Rust VecEnv;
- :func:`train` / :func:`reproduce` — ``probrl train`` and ``probrl reproduce`` in
  process; :mod:`probrl.sweep` — reproduce grids as Ray Tune trials;
- :func:`load` — a trained agent from its run directory, with Stable-Baselines3's
  ``predict``; :func:`evaluate_policy` — SB3's, on any Gymnasium env.
"""

try:
    from . import _native
except ImportError as _error:  # pragma: no cover - MuJoCo builds only
    # A build with the MuJoCo tasks links libmujoco.so.3.17.0, which the `mujoco`
    # package ships: loading that package first puts the library in the process.
    if "libmujoco" not in str(_error):
        raise
    import mujoco as _mujoco  # noqa: F401

    from . import _native

from . import estimators
from ._policy import Policy, evaluate_policy, load
from ._run import algorithms, describe_config, read_metrics, reproduce, reproduce_targets, train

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
    "describe_config",
    "read_metrics",
    "train",
    "reproduce",
    "reproduce_targets",
    "load",
    "Policy",
    "evaluate_policy",
]
