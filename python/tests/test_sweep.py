"""probrl.sweep on a local Ray cluster of two worker nodes: Fig 2.3's quick runs as
Tune trials give the numbers of the committed `probrl reproduce fig2.3 --budget quick`
report, and a sweep started again continues instead of rerunning."""

import json
import os
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
from ray.cluster_utils import Cluster  # noqa: E402

import probrl.sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ENVS = ["CartPole-v1", "Acrobot-v1"]
# Columns of Fig 2.3's table that depend on the seeds and configs only (the others are
# wall-clock times).
DETERMINISTIC = ["env", "algorithm", "seeds", "episodes", "final mean return (100), median [min, max]", "solved"]


def table(report: Path):
    lines = [l for l in report.read_text().splitlines() if l.startswith("| ")]
    header = [h.strip() for h in lines[0].strip("|").split("|")]
    rows = [[c.strip() for c in l.strip("|").split("|")] for l in lines[1:] if not l.startswith("|---")]
    return [{h: r[header.index(h)] for h in DETERMINISTIC} for r in rows]


@pytest.fixture(scope="module")
def cluster():
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    c.add_node(num_cpus=1)
    ray.init(address=c.address)
    yield c
    ray.shutdown()
    c.shutdown()


def test_fig23_sweep_gives_the_reproduce_numbers_and_continues(cluster, tmp_path):
    out = tmp_path / "fig2.3"
    result = probrl.sweep.sweep("fig2.3", "quick", envs=ENVS, out=out)
    committed = [r for r in table(ROOT / "docs/results/fig2.3-quick/report.md") if r["env"] in ENVS]
    assert len(committed) == 6
    assert table(result.report) == committed
    assert len(result.runs) == 18 and all(r["env"] in ENVS for r in result.runs)

    # Started again, nothing reruns; a run whose summary is gone runs again, the same.
    finished = sorted((out / "runs").glob("*/summary.json"))
    stamps = {p: p.stat().st_mtime_ns for p in finished}
    lost = finished[0]
    before = json.loads(lost.read_text())
    lost.unlink()
    again = probrl.sweep.sweep("fig2.3", "quick", envs=ENVS, out=out)
    assert table(again.report) == committed
    assert {p: p.stat().st_mtime_ns for p in finished if p != lost} == {p: s for p, s in stamps.items() if p != lost}
    after = json.loads(lost.read_text())
    assert after["final_mean_return_100"] == before["final_mean_return_100"]


@pytest.mark.skipif(os.environ.get("PROBRL_SLOW") != "1", reason="the whole quick budget: ~11 min on 2 cores (PROBRL_SLOW=1)")
def test_the_whole_fig23_quick_sweep_gives_the_committed_report(cluster, tmp_path):
    result = probrl.sweep.sweep("fig2.3", "quick", out=tmp_path / "fig2.3")
    assert table(result.report) == table(ROOT / "docs/results/fig2.3-quick/report.md")
    assert len(result.runs) == 27


def test_a_user_grid_selects_the_best_overrides(cluster, tmp_path):
    result = probrl.sweep.grid(["a2c"], ["CartPole-v1"], seeds=[0, 1], search={"learning_rate": [0.01, 0.001]},
                               episodes=20, out=tmp_path / "grid", select="final_mean_return_100")
    assert len(result["runs"]) == 4
    (chosen,) = result["selected"]
    means = {}
    for lr in (0.01, 0.001):
        vals = [r["final_mean_return_100"] for r in result["runs"] if r["config/learning_rate"] == lr]
        means[lr] = sum(vals) / 2
    assert chosen["config/learning_rate"] == max(means, key=means.get)
    # The same run as `probrl.train` gives.
    direct = probrl.train("a2c", "CartPole-v1", seed=1, episodes=20, overrides={"learning_rate": 0.01},
                          out=tmp_path / "direct")
    (run,) = [r for r in result["runs"] if r["seed"] == 1 and r["config/learning_rate"] == 0.01]
    assert (Path(run["out"]) / "metrics.csv").read_bytes() == (direct.run_dir / "metrics.csv").read_bytes()


def test_a_campaign_sweep_refuses_an_unoptimised_build(tmp_path):
    # A campaign commits its jobs' wall times: a debug build's would be wrong. The
    # check comes before Ray starts or any folder is made.
    if not probrl.sweep._native.debug_build():
        pytest.skip("an optimised build runs campaigns")
    with pytest.raises(ValueError, match="maturin build --release"):
        probrl.sweep.sweep("fig2.3", "quick", envs=ENVS, out=tmp_path / "campaign", campaign=True)
    assert not (tmp_path / "campaign").exists()
