"""The numba first-call cost of a script in fresh processes, for the benchmarks.

``script`` is Python source that prints, as its last output, the seconds it took
(from its first import to the end of the first compiled call). It runs with
``NUMBA_CACHE_DIR`` set to a temporary folder: once into the empty folder (the
kernels compile and are written), then with the folder filled (loaded), then on
the NumPy path (``HANDGRASP_JIT=0``).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile

from handgrasp._fc3 import JIT_ENV


def first_call_s(script: str, cache_dir: str, jit: bool = True, root: str | None = None) -> float:
    """Seconds ``script`` reports in one fresh process (``root``: put on PYTHONPATH, the cwd)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, **{JIT_ENV: "1" if jit else "0"})
    if root is not None:
        env["PYTHONPATH"] = root
    out = subprocess.run(
        [sys.executable, "-c", script],
        env=env,
        cwd=root,
        check=True,
        capture_output=True,
        text=True,
    )
    return float(out.stdout.split()[-1])


def first_call_costs(
    script: str, root: str | None = None, runs: int = 3
) -> tuple[float, float, float]:
    """(empty cache, median filled cache, median NumPy path) seconds of ``script``."""
    with tempfile.TemporaryDirectory() as cache:
        cold = first_call_s(script, cache, root=root)
        warm = statistics.median(first_call_s(script, cache, root=root) for _ in range(runs))
        numpy_only = statistics.median(
            first_call_s(script, cache, jit=False, root=root) for _ in range(runs)
        )
    return cold, warm, numpy_only
