"""The wheel in a user's own environment: `import probrl` needs no MuJoCo, and the
first MuJoCo task says which MuJoCo it needs (issue 34, item 5).

The fresh-environment test installs the wheel named by $PROBRL_WHEEL (CI sets it) into
a new virtual environment, first with no `mujoco`, then with the newest `mujoco` on the
package index, so it needs the index (as `pip install` does) and skips without
$PROBRL_WHEEL."""

import glob
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import probrl

MUJOCO_BUILD = hasattr(probrl._native, "set_mujoco_package")
needs_mujoco_build = pytest.mark.skipif(not MUJOCO_BUILD, reason="a wheel built without the MuJoCo tasks")

# Imports probrl, uses an estimator, then makes a MuJoCo task and prints the outcome.
PROBE = textwrap.dedent(
    """
    import numpy as np
    import probrl
    from probrl import estimators
    draw = estimators.arsm(np.zeros((1, 1, 3)), 0)
    assert draw.true_actions.shape == (1, 1)
    print("import ok", probrl.__version__)
    try:
        probrl._native.NativeEnv("HalfCheetah-v5", False)
    except ImportError as error:
        print("ImportError:", error)
    else:
        print("made")
    """
)


def _probe(python: str, **env: str) -> str:
    result = subprocess.run(
        [python, "-c", PROBE],
        capture_output=True,
        text=True,
        env={k: v for k, v in {**os.environ, **env}.items() if k != "LD_LIBRARY_PATH"},
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


@needs_mujoco_build
def test_a_library_of_another_version_is_refused_by_its_version(tmp_path: Path) -> None:
    # Any shared library that is not MuJoCo 3.17.0: the loader names the problem.
    out = _probe(sys.executable, PROBRL_MUJOCO_LIB=str(tmp_path / "libmujoco.so.0.0.0"))
    assert "import ok" in out
    assert "ImportError: cannot load" in out and 'pip install "probrl[mujoco]"' in out


@needs_mujoco_build
def test_the_wheel_declares_mujoco_as_an_extra() -> None:
    from importlib.metadata import requires

    extras = [r for r in requires("probrl") or [] if "extra ==" in r and "mujoco" in r.split(";")[1]]
    assert any(r.replace(" ", "").startswith("mujoco==3.17.0") for r in extras), extras


@pytest.mark.skipif("PROBRL_WHEEL" not in os.environ, reason="set PROBRL_WHEEL to a built wheel (CI does)")
def test_the_wheel_imports_in_a_fresh_environment_with_any_mujoco(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = str(venv / "bin" / "python")
    pip = [python, "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    subprocess.run([*pip, "numpy", os.environ["PROBRL_WHEEL"]], check=True)

    # No MuJoCo at all.
    out = _probe(python)
    assert "import ok" in out, out
    assert "ImportError: the MuJoCo tasks need mujoco==3.17.0, which is not installed" in out, out

    # The newest MuJoCo, as `pip install "gymnasium[mujoco]"` brings it.
    subprocess.run([*pip, "--upgrade", "mujoco"], check=True)
    version = subprocess.run(
        [python, "-c", "import importlib.metadata as m; print(m.version('mujoco'))"],
        capture_output=True, text=True, check=True,
    ).stdout.strip()
    out = _probe(python)
    assert "import ok" in out, out
    if version == "3.17.0":
        pytest.skip("the newest mujoco on the index is 3.17.0 itself")
    assert f"this environment has mujoco {version}" in out, out
    assert 'pip install "probrl[mujoco]"' in out, out

    # Pointed at that other version's library: loaded, then refused by its version.
    libraries = glob.glob(str(venv / "lib" / "python*" / "site-packages" / "mujoco" / "libmujoco.so.*"))
    assert libraries, "the mujoco package ships no libmujoco.so.*"
    out = _probe(python, PROBRL_MUJOCO_LIB=libraries[0])
    assert f"is MuJoCo {version}, and the MuJoCo tasks need 3.17.0" in out, out
