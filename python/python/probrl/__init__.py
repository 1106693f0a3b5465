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


def _report_mujoco() -> None:
    """Tells a MuJoCo-enabled native module where the ``mujoco`` package is, without
    importing it: MuJoCo loads on the first MuJoCo task, so ``import probrl`` works in
    an environment without MuJoCo, or with another version of it."""
    if not hasattr(_native, "set_mujoco_package"):
        return
    import importlib.metadata
    import importlib.util
    import os

    try:
        version = importlib.metadata.version("mujoco")
    except importlib.metadata.PackageNotFoundError:
        version = None
    spec = importlib.util.find_spec("mujoco")
    directory = os.path.dirname(spec.origin) if spec is not None and spec.origin else None
    _native.set_mujoco_package(version, directory)


_report_mujoco()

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
