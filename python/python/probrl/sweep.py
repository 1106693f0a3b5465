"""Reproduce grids and your own grids as Ray Tune trials, on one machine or a cluster.

    python -m probrl.sweep fig2.3 --budget quick              # local Ray
    python -m probrl.sweep table4.1 --budget paper --address ray://head:10001 \\
        --out /shared/probrl/table4.1

Every training run of a grid target (fig2.3, fig3.2–3.4, table4.1/4.2) is one trial
that writes the usual run directory under ``OUT/runs`` (on a cluster ``OUT`` must be a
path every node sees, e.g. NFS); then the driver writes the same ``report.md`` that
``probrl reproduce`` writes, from the same runs — the numbers are identical, since a
run's results depend only on its seed and config. A sweep interrupted and started
again continues: finished runs are kept, interrupted ones resume from their
checkpoints. Targets that are one process (the MNIST tables, fig3.1, fig3.5, fig4.2)
run as one trial.

:func:`grid` runs algorithms × environments × seeds × config overrides and can select,
per algorithm and environment, the overrides with the best mean of a summary metric
(the dissertation picks learning rates on held-out performance this way).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

from . import _native
from ._run import ReproduceResult, _grid_summaries, _overrides

__all__ = ["sweep", "grid", "main"]


def _ray():
    try:
        import ray
        from ray import tune
    except ImportError as e:  # pragma: no cover - exercised only without ray
        raise ImportError("probrl.sweep needs Ray Tune: pip install 'ray[tune]'") from e
    return ray, tune


def _init(address: Optional[str], num_cpus: Optional[int]) -> None:
    ray, _ = _ray()
    if ray.is_initialized():
        return
    if address is not None:
        ray.init(address=address)
    else:
        ray.init(num_cpus=num_cpus)


def _run_trial(config: Dict[str, Any]) -> None:
    """One Tune trial: a job of a grid, or a whole one-process target."""
    from ray import tune

    # A trial gets its CPUs; the run's results do not depend on the thread count.
    os.environ.setdefault("RAYON_NUM_THREADS", str(config["threads"]))
    if "job" in config:
        summary = json.loads(_native.run_job(config["job"], config["out"], config.get("campaign", False)))
    else:
        report, headline = _native.reproduce(
            config["target"], config["budget"], config["seeds"], config["out"], True, None, None, 100, None
        )
        summary = {"report": report, "headline": headline}
    tune.report({k: v for k, v in summary.items() if isinstance(v, (int, float, str, bool))})


def _trial(config: Dict[str, Any], trials: List[Dict[str, Any]]) -> None:
    _run_trial(trials[config["index"]])


def _tune(trials: List[Dict[str, Any]], name: str, storage: Path, cpus_per_trial: int) -> None:
    """Runs every trial (config dicts for :func:`_run_trial`) with Tune's grid search."""
    _, tune = _ray()
    if not trials:
        return
    trainable = tune.with_resources(tune.with_parameters(_trial, trials=trials), {"cpu": cpus_per_trial})
    tuner = tune.Tuner(
        trainable,
        param_space={"index": tune.grid_search(list(range(len(trials))))},
        run_config=tune.RunConfig(name=name, storage_path=str(storage.resolve()), verbose=0),
    )
    results = tuner.fit()
    errors = [r.error for r in results if r.error is not None]
    if errors:
        raise RuntimeError(f"{len(errors)} of {len(trials)} trials failed; the first: {errors[0]}")


def sweep(
    target: str,
    budget: str = "quick",
    *,
    seeds: Optional[int] = None,
    out: Optional[os.PathLike] = None,
    envs: Optional[Sequence[str]] = None,
    address: Optional[str] = None,
    num_cpus: Optional[int] = None,
    cpus_per_trial: int = 1,
    campaign: bool = False,
) -> ReproduceResult:
    """Runs reproduce target ``target`` as Ray Tune trials (local Ray with ``num_cpus``
    CPUs unless ``address`` names a cluster), then writes its report; returns what
    :func:`probrl.reproduce` returns. With ``campaign``, ``out`` defaults to the
    campaign folder ``docs/results/<target>-<budget>`` that ``probrl reproduce
    --campaign`` uses, and finished jobs keep only their small files there; an
    unoptimised (debug) build of the module refuses ``campaign`` with ``ValueError``, as
    the command-line tool does, since the jobs' committed wall times would be wrong."""
    envs = list(envs) if envs is not None else None
    if campaign:
        _native.check_campaign_build()  # before Ray starts: a debug build's wall times are wrong
    if campaign and out is None:
        out = Path("docs/results") / f"{target}-{budget}"
    out_dir, jobs = _native.plan(target, budget, seeds, os.fspath(out) if out is not None else None, envs)
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    _init(address, num_cpus)
    common = {"out": str(out_dir), "threads": cpus_per_trial, "campaign": bool(campaign)}
    if jobs is None:
        trials = [{"target": target, "budget": budget, "seeds": seeds, **common}]
    else:
        trials = [{"job": job, **common} for job in jobs]
    _tune(trials, f"probrl-{target}-{budget}", out_dir / "tune", cpus_per_trial)
    report, headline = _native.reproduce(target, budget, seeds, str(out_dir), True, None, None, 100, envs)
    return ReproduceResult(report=Path(report), headline=json.loads(headline),
                           runs=_grid_summaries(target, budget, seeds, str(out_dir), envs))


def _label(algo: str, overrides: Mapping[str, Any]) -> str:
    parts = [algo] + [f"{k}={v}" for k, v in sorted(overrides.items())]
    return "-".join(parts)


def grid(
    algos: Sequence[str],
    envs: Sequence[str],
    seeds: Sequence[int] = (0,),
    search: Optional[Mapping[str, Sequence[Any]]] = None,
    *,
    out: os.PathLike = "runs/sweep",
    total_steps: Optional[int] = None,
    episodes: Optional[int] = None,
    select: Optional[str] = None,
    mode: str = "max",
    address: Optional[str] = None,
    num_cpus: Optional[int] = None,
    cpus_per_trial: int = 1,
) -> Dict[str, Any]:
    """Every algorithm × environment × seed × combination of the ``search`` values
    (config keys → candidate values) as one trial each; returns ``{"runs": [...]}``, the
    summaries with their overrides as records, and with ``select`` (a summary metric
    such as ``"best_eval_return"``) ``{"selected": [...]}``: per algorithm and
    environment the overrides whose mean over seeds is best (``mode`` max or min)."""
    if mode not in ("max", "min"):
        raise ValueError(f"mode must be 'max' or 'min', got {mode!r}")
    search = dict(search or {})
    keys = sorted(search)
    combos = [dict(zip(keys, values)) for values in itertools.product(*(search[k] for k in keys))]
    out_dir = Path(out).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    trials, meta = [], []
    for algo, env, combo, seed in itertools.product(algos, envs, combos, seeds):
        job = {
            "label": _label(algo, combo),
            "algo": algo,
            "env": env,
            "seed": int(seed),
            "overrides": _overrides(combo),
            "total_steps": total_steps,
            "episodes": episodes,
        }
        trials.append({"job": json.dumps(job), "out": str(out_dir), "threads": cpus_per_trial})
        meta.append({"algo": algo, "env": env, "seed": int(seed), **{f"config/{k}": v for k, v in combo.items()}})
    _init(address, num_cpus)
    _tune(trials, "probrl-grid", out_dir / "tune", cpus_per_trial)
    runs = []
    for trial, m in zip(trials, meta):
        summary = json.loads(_native.run_job(trial["job"], trial["out"]))  # finished: read back
        runs.append({**m, **summary})
    result: Dict[str, Any] = {"runs": runs}
    if select is not None:
        if runs and select not in runs[0]:
            raise KeyError(f"no summary metric {select!r}; known: {', '.join(sorted(runs[0]))}")
        chosen = []
        for algo, env in itertools.product(algos, envs):
            best = None
            for combo in combos:
                values = [
                    r[select]
                    for r in runs
                    if r["algo"] == algo and r["env"] == env and all(r[f"config/{k}"] == v for k, v in combo.items())
                ]
                score = sum(values) / len(values)
                if best is None or (score > best[0] if mode == "max" else score < best[0]):
                    best = (score, combo)
            chosen.append({"algo": algo, "env": env, select: best[0], **{f"config/{k}": v for k, v in best[1].items()}})
        result["selected"] = chosen
    return result


def main(argv: Optional[Sequence[str]] = None) -> None:
    """``python -m probrl.sweep TARGET``: prints the headline JSON last, as
    ``probrl reproduce`` does."""
    parser = argparse.ArgumentParser(prog="python -m probrl.sweep", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("target", help="a reproduce target: " + ", ".join(dict(_native.reproduce_targets())))
    parser.add_argument("--budget", default="quick", choices=["quick", "paper"])
    parser.add_argument("--seeds", type=int, default=None, help="seeds per arm (default: the target's)")
    parser.add_argument("--out", default=None, help="output directory (default runs/<target>; shared on a cluster)")
    parser.add_argument("--envs", default=None, help="fig2.3: only these environments (comma-separated)")
    parser.add_argument("--address", default=None, help="a Ray cluster's address (default: start Ray locally)")
    parser.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray (default: all)")
    parser.add_argument("--cpus-per-trial", type=int, default=1)
    parser.add_argument("--campaign", action="store_true",
                        help="accumulate in docs/results/<target>-<budget> (or --out): finished jobs keep only their small files")
    args = parser.parse_args(argv)
    result = sweep(
        args.target,
        args.budget,
        seeds=args.seeds,
        out=args.out,
        envs=args.envs.split(",") if args.envs else None,
        address=args.address,
        num_cpus=args.num_cpus,
        cpus_per_trial=args.cpus_per_trial,
        campaign=args.campaign,
    )
    print(f"wrote {result.report}", flush=True)
    print(json.dumps(result.headline))


if __name__ == "__main__":
    main()
