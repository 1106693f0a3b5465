"""Shared fixtures: the repository root and the `probrl` binary to compare against."""

import os
import shutil
from pathlib import Path

import pytest

# Import PyTorch (and Triton) before any test renders MuJoCo: Mesa's software OpenGL
# driver (llvmpipe) brings its own LLVM into the process, and Triton's native module
# loaded after it segfaults (Gymnasium's own MuJoCo rendering does the same); loaded
# first, both work.
try:
    import torch  # noqa: F401
    import triton.runtime  # noqa: F401
except ImportError:  # pragma: no cover - the torch tests skip then
    pass

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def probrl_bin() -> str:
    """The CLI binary: $PROBRL_BIN, else one built in the workspace, else on PATH.
    CI sets PROBRL_BIN, so these comparisons always run there."""
    candidates = [os.environ.get("PROBRL_BIN")]
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    candidates += [str(target / "debug" / "probrl"), str(target / "release" / "probrl"), shutil.which("probrl")]
    for c in candidates:
        if c and os.access(c, os.X_OK):
            return c
    pytest.fail("no probrl binary: build it (cargo build -p probrl-cli) or set PROBRL_BIN")
