"""The one-time notice that the numba kernels are being compiled."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from handgrasp._fc3 import compiled

pytestmark = pytest.mark.skipif(
    compiled("_overlay_jit") is None, reason="numba is not installed: nothing compiles"
)

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = (
    "import numpy as np\n"
    "from handgrasp import _overlay_jit\n"
    "_overlay_jit._argsort(np.array([2.0, 1.0]))\n"
    "_overlay_jit._argsort(np.array([2.0, 1.0, 0.0]))\n"
)


def _run(cache: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    env.pop("HANDGRASP_JIT", None)
    return subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True
    )


def test_a_compile_warns_once_and_a_cached_load_does_not(tmp_path):
    first = _run(tmp_path)
    assert first.stderr.count("KernelCompileWarning") == 1, first.stderr
    assert "HANDGRASP_JIT=0" in first.stderr
    # It points at the caller's line, not into numba.
    assert "<string>:3" in first.stderr, first.stderr
    again = _run(tmp_path)
    assert "KernelCompileWarning" not in again.stderr, again.stderr


def test_without_a_writable_cache_the_notice_says_every_process_compiles(tmp_path):
    """Where no cache folder could be written (kernels built uncached), the notice says
    that each process compiles them, and how to give numba a folder."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path), PYTHONPATH=str(ROOT))
    env.pop("HANDGRASP_JIT", None)
    script = "import handgrasp._fc3_jit as j\nj._UNCACHED.append('a kernel')\n" + SCRIPT
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    assert "in every process" in out.stderr and "NUMBA_CACHE_DIR" in out.stderr, out.stderr
