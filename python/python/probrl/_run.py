"""``probrl train`` and ``probrl reproduce`` in process, with results as records."""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Union

from . import _native

PathLike = Union[str, "os.PathLike[str]"]

__all__ = [
    "TrainResult",
    "ReproduceResult",
    "algorithms",
    "describe_config",
    "read_metrics",
    "reproduce",
    "reproduce_targets",
    "train",
]


def algorithms() -> Dict[str, str]:
    """Every algorithm ``train`` knows: name → one-line description."""
    return dict(_native.algorithms())


def describe_config(algo: str) -> str:
    """Every config key of ``algo`` with its default and documentation."""
    return _native.describe_config(algo)


def reproduce_targets() -> Dict[str, str]:
    """Every target ``reproduce`` knows: name → one-line description."""
    return dict(_native.reproduce_targets())


def _number(text: str) -> float:
    if text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        return math.nan


def read_metrics(run_dir: PathLike) -> List[Dict[str, float]]:
    """A run directory's ``metrics.csv`` as records (one dict per update; empty cells
    are NaN): ``pandas.DataFrame(read_metrics(d))`` is the table."""
    path = Path(run_dir) / "metrics.csv"
    with open(path, newline="") as f:
        return [{k: _number(v) for k, v in row.items()} for row in csv.DictReader(f)]


@dataclass
class TrainResult:
    """One finished run."""

    run_dir: Path
    """The run directory (config, metrics.csv, TensorBoard events, checkpoint)."""
    summary: Dict[str, object]
    """The JSON line ``probrl train`` prints (returns, steps, wall time)."""

    def metrics(self) -> List[Dict[str, float]]:
        """The run's metrics as records (see :func:`read_metrics`)."""
        return read_metrics(self.run_dir)


def _overrides(overrides: Union[None, Mapping[str, object], Sequence[str]]) -> List[str]:
    if overrides is None:
        return []
    if isinstance(overrides, Mapping):
        out = []
        for k, v in overrides.items():
            if isinstance(v, bool):
                v = "true" if v else "false"
            elif isinstance(v, str):
                v = json.dumps(v)
            out.append(f"{k}={v}")
        return out
    if isinstance(overrides, str):
        raise TypeError("overrides must be a mapping or a list of 'key=value' strings, not one string")
    return [str(o) for o in overrides]


def train(
    algo: str,
    env: str,
    *,
    seed: int = 0,
    config: Optional[PathLike] = None,
    overrides: Union[None, Mapping[str, object], Sequence[str]] = None,
    out: Optional[PathLike] = None,
    total_steps: Optional[int] = None,
    episodes: Optional[int] = None,
    max_wall_secs: Optional[float] = None,
    stop_when_solved: bool = False,
    resume: bool = False,
    device: str = "cpu",
    progress: bool = False,
    video_every: Optional[int] = None,
) -> TrainResult:
    """One training run, exactly ``probrl train ALGO --env ENV``: the same seed and
    config give the same ``metrics.csv`` bit for bit. ``overrides`` are config keys
    (``{"learning_rate": 3e-4}`` or ``["learning_rate=3e-4"]``); ``config`` a TOML file.
    ``video_every`` films the first episode of the periodic evaluation at every that
    many steps into ``run_dir/videos/step-N.gif`` (CleanRL's ``--capture-video``).
    The GIL is released while training."""
    config_text = Path(config).read_text() if config is not None else None
    if out is None:
        out = Path("runs") / f"{algo}-{env}-seed{seed}"
    summary = json.loads(
        _native.train(
            algo,
            env,
            config_text,
            _overrides(overrides),
            int(seed),
            os.fspath(out),
            max_wall_secs,
            total_steps,
            episodes,
            bool(stop_when_solved),
            bool(resume),
            device,
            bool(progress),
            video_every,
        )
    )
    return TrainResult(run_dir=Path(summary["out"]), summary=summary)


@dataclass
class ReproduceResult:
    """A reproduced result."""

    report: Path
    """Its ``report.md`` (tables, plots beside it)."""
    headline: Dict[str, object]
    """The JSON object ``probrl reproduce`` prints last."""
    runs: List[Dict[str, object]] = field(default_factory=list)
    """For a grid target, the summary of every training run (records)."""


def _grid_summaries(target: str, budget: str, seeds: Optional[int], out: Optional[str],
                    envs: Optional[List[str]]) -> List[Dict[str, object]]:
    """The summaries of this grid's jobs (none for a one-process target) — only its own:
    the output directory may hold runs of other budgets or environments too."""
    out_dir, jobs = _native.plan(target, budget, seeds, out, envs)
    # The jobs have finished: run_job reads their summaries back.
    return [json.loads(_native.run_job(job, out_dir)) for job in jobs or []]


def reproduce(
    target: str,
    budget: str = "quick",
    *,
    seeds: Optional[int] = None,
    out: Optional[PathLike] = None,
    epochs: Optional[int] = None,
    data_dir: Optional[PathLike] = None,
    trials: int = 100,
    envs: Optional[Sequence[str]] = None,
    fresh: bool = False,
    progress: bool = False,
    columns: Optional[Sequence[str]] = None,
    report_only: bool = False,
) -> ReproduceResult:
    """``probrl reproduce TARGET --budget BUDGET``: runs what has not run yet in ``out``
    (default ``runs/<target>``; ``fresh=True`` reruns everything) and writes the
    report. For ``table2.1``/``table2.2``, ``columns`` runs only those columns (labels or
    run-name slugs) and ``report_only=True`` trains nothing and reports the runs in
    ``out`` (unfinished ones at the epochs they have)."""
    out = os.fspath(out) if out is not None else None
    envs = list(envs) if envs is not None else None
    report, headline = _native.reproduce(
        target,
        budget,
        seeds,
        out,
        not progress,
        epochs,
        os.fspath(data_dir) if data_dir is not None else None,
        int(trials),
        envs,
        bool(fresh),
        list(columns) if columns is not None else None,
        bool(report_only),
    )
    return ReproduceResult(report=Path(report), headline=json.loads(headline),
                           runs=_grid_summaries(target, budget, seeds, out, envs))
