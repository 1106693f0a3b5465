"""probrl.train / probrl.reproduce: in-process runs equal the CLI's, results come back
as records, and bad requests raise clear errors."""

import json
import math
import subprocess
from pathlib import Path

import pytest

import probrl


def test_train_equals_the_cli_bit_for_bit(probrl_bin, tmp_path):
    ours = probrl.train("a2c", "CartPole-v1", seed=3, episodes=30, out=tmp_path / "py",
                        overrides={"learning_rate": 0.01})
    subprocess.run([probrl_bin, "train", "a2c", "--env", "CartPole-v1", "--seed", "3", "--episodes", "30",
                    "--set", "learning_rate=0.01", "--out", str(tmp_path / "cli"), "--quiet"],
                   check=True, capture_output=True)
    assert (tmp_path / "py" / "metrics.csv").read_bytes() == (tmp_path / "cli" / "metrics.csv").read_bytes()
    assert ours.summary["episodes"] == 30 and ours.run_dir == tmp_path / "py"
    records = ours.metrics()
    assert len(records) == ours.summary["updates"]
    assert all(isinstance(v, float) for v in records[0].values())
    assert "charts/episode_return" in records[0] or any(k.startswith("charts/") for k in records[0])


def test_overrides_as_a_list_and_config_files(tmp_path):
    a = probrl.train("a2c", "CartPole-v1", episodes=5, out=tmp_path / "a", overrides=["learning_rate=0.01"])
    # The run directory's resolved config reproduces the run.
    b = probrl.train("a2c", "CartPole-v1", episodes=5, out=tmp_path / "b", config=a.run_dir / "config.toml")
    assert "learning_rate = 0.01" in (a.run_dir / "config.toml").read_text()
    assert (a.run_dir / "metrics.csv").read_bytes() == (b.run_dir / "metrics.csv").read_bytes()


def test_registries_are_listed():
    assert {"arsm-mc", "a2c", "carsm", "sac", "idac", "ppo"} <= set(probrl.algorithms())
    assert {"fig2.3", "table2.1", "fig3.1", "table4.1"} <= set(probrl.reproduce_targets())
    assert "learning_rate" in probrl._run.describe_config("a2c")


def test_reproduce_writes_the_report_and_returns_its_runs(tmp_path):
    result = probrl.reproduce("fig3.1", "quick", out=tmp_path / "fig31", trials=3)
    assert result.report == tmp_path / "fig31" / "report.md" and result.report.exists()
    assert result.headline


def test_bad_requests_raise_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown algorithm"):
        probrl.train("a2cc", "CartPole-v1", out=tmp_path / "x")
    with pytest.raises(KeyError, match="CartPole"):
        probrl.train("a2c", "CartPol-v1", out=tmp_path / "x")
    with pytest.raises(ValueError, match="learning_rat"):
        probrl.train("a2c", "CartPole-v1", out=tmp_path / "x", overrides={"learning_rat": 1})
    with pytest.raises(ValueError, match="unknown result"):
        probrl.reproduce("fig9.9")
    with pytest.raises(ValueError, match="quick"):
        probrl.reproduce("fig2.3", "fast")
    with pytest.raises(ValueError, match="fig2.3 has no environment"):
        probrl.reproduce("fig2.3", envs=["Pong-v5"], out=tmp_path / "f")
    with pytest.raises(TypeError, match="one string"):
        probrl.train("a2c", "CartPole-v1", overrides="learning_rate=1")
    with pytest.raises(ValueError, match="medium budget is for table2.1"):
        probrl.reproduce("fig3.1", "medium", out=tmp_path / "m")
    with pytest.raises(ValueError, match="report-only is for fig2.3, table2.1, table2.2"):
        probrl.reproduce("fig3.1", report_only=True, out=tmp_path / "m")
    with pytest.raises(ValueError, match="no column `arsn`"):
        probrl.reproduce("table2.1", "medium", columns=["arsn"], out=tmp_path / "t")
    with pytest.raises(ValueError, match="no runs of table2.1"):
        probrl.reproduce("table2.1", "medium", report_only=True, out=tmp_path / "t")


def test_read_metrics_turns_empty_cells_into_nan(tmp_path):
    (tmp_path / "metrics.csv").write_text("a,b\n1,\n2.5,3\n")
    rows = probrl._run.read_metrics(tmp_path)
    assert rows[1] == {"a": 2.5, "b": 3.0} and math.isnan(rows[0]["b"])


def test_ctrl_c_stops_training_gracefully_and_the_run_resumes_exactly(probrl_bin, tmp_path):
    import signal
    import sys
    import time

    sets = {"hidden": [32, 32], "learning_starts": 100, "batch_size": 32, "eval_every": 150,
            "eval_episodes": 1, "checkpoint_every": 300}
    whole = tmp_path / "whole"
    cli = [probrl_bin, "train", "sac", "--env", "Pendulum-v1", "--seed", "2", "--total-steps", "3000",
           "--out", str(whole), "--quiet"]
    for k, v in sets.items():
        cli += ["--set", f"{k}={v}"]
    subprocess.run(cli, check=True, capture_output=True)
    out = tmp_path / "stopped"
    script = (
        "import probrl\n"
        f"probrl.train('sac', 'Pendulum-v1', seed=2, total_steps=3000, out={str(out)!r}, overrides={sets!r})\n"
    )
    child = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "checkpoint.safetensors").exists() and time.time() < deadline and child.poll() is None:
        time.sleep(0.01)
    time.sleep(0.2)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=120)
    if child.returncode == 0:
        pytest.skip("the run finished before Ctrl-C reached it")
    assert "KeyboardInterrupt" in err and "stopped at step" in err and "resume=True" in err, err
    probrl.train("sac", "Pendulum-v1", seed=2, total_steps=3000, out=out, overrides=sets, resume=True)
    assert (out / "metrics.csv").read_bytes() == (whole / "metrics.csv").read_bytes()


def test_evaluation_videos_reach_tensorboard(tmp_path):
    # TensorBoard's own reader finds the scalars and the filmed evaluations (animated
    # GIFs as images, as Stable-Baselines3's video logging stores them).
    event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    run = probrl.train("sac", "Pendulum-v1", seed=0, total_steps=1000, out=tmp_path / "run",
                       overrides={"learning_starts": 200, "eval_every": 500}, video_every=500)
    acc = event_accumulator.EventAccumulator(str(run.run_dir), size_guidance={"images": 0})
    acc.Reload()
    assert "charts/eval_return" in acc.Tags()["scalars"]
    images = acc.Images("videos/eval")
    assert len(images) == 2, images
    gif = (run.run_dir / "videos" / "step-500.gif").read_bytes()
    assert images[0].encoded_image_string == gif
    assert (images[0].width, images[0].height) == (500, 500)
    returns = [e.value for e in acc.Scalars("charts/eval_return")]
    assert len(returns) == 2 and all(math.isfinite(r) for r in returns)
