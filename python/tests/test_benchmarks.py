"""The NumPy baseline of bench_python.py computes the same ARSM gradient as probrl for
the same noise, so the benchmark compares equal work; and the benchmark runs."""

import subprocess
import sys
from pathlib import Path

import numpy as np

from probrl import estimators as E

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))
from numpy_arsm import arsm_numpy  # noqa: E402


def test_numpy_arsm_equals_probrl_for_the_same_noise():
    rng = np.random.default_rng(1)
    logits = rng.normal(size=(30, 4, 6))
    noise = rng.exponential(size=(30, 4, 6))
    weights = rng.normal(size=(4, 6))
    reward = lambda rows, a: np.tanh(weights[np.arange(4), a].sum(-1)) + rows
    ours = E.arsm_from_noise(logits, noise)
    theirs, z = arsm_numpy(logits, noise, reward)
    assert np.array_equal(ours.true_actions, z)
    assert np.allclose(ours.estimate(reward), theirs, rtol=0, atol=1e-12)


def test_arsm_from_noise_rejects_bad_noise():
    import pytest

    with pytest.raises(ValueError, match="positive and finite"):
        E.arsm_from_noise(np.zeros((1, 1, 3)), np.array([[[1.0, 0.0, 1.0]]]))
    with pytest.raises(ValueError, match="like the logits"):
        E.arsm_from_noise(np.zeros((1, 1, 3)), np.ones((1, 1, 4)))


def test_the_benchmark_runs(tmp_path):
    out = subprocess.run([sys.executable, str(BENCH / "bench_python.py"), "--quick", "--out", str(tmp_path)],
                         check=True, capture_output=True, text=True)
    assert "ARSM gradient" in out.stdout and (tmp_path / "results.json").exists()
