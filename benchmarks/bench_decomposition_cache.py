"""Convex decompositions kept on disk: a fresh process with and without the cache.

    python benchmarks/bench_decomposition_cache.py [--runs N]

For the plan benchmark's mug (110 faces, non-convex), each run starts two
fresh processes with ``HANDGRASP_CACHE_DIR`` pointing at a new empty folder:
the first decomposes the mesh (V-HACD) and writes the cache, the second reads
it. Both time ``object_geometry(mesh)`` only (not the interpreter start-up);
medians over N runs, and whether the two got the same pieces.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = """
import sys, time, hashlib
import numpy as np
sys.path.insert(0, {bench!r})
from bench_plan import MESHES
from handgrasp.ik.collision import object_geometry
mesh = MESHES["mug"]()
t0 = time.perf_counter()
geo = object_geometry(mesh)
dt = time.perf_counter() - t0
h = hashlib.sha1(b"".join(np.ascontiguousarray(v).tobytes() for v in geo.vertices))
print(dt, len(geo.pieces), h.hexdigest())
"""


def _child(cache: str) -> tuple[float, int, str]:
    env = {**os.environ, "HANDGRASP_CACHE_DIR": cache}
    code = CHILD.format(bench=str(Path(__file__).resolve().parent))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
    ).stdout.split()
    return float(out[0]), int(out[1]), out[2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    cold, warm, same = [], [], []
    for _ in range(args.runs):
        with tempfile.TemporaryDirectory() as cache:
            t1, n1, h1 = _child(cache)
            t2, n2, h2 = _child(cache)
        cold.append(t1)
        warm.append(t2)
        same.append(n1 == n2 and h1 == h2)
    print(f"mug, {n1} pieces, median of {args.runs} runs")
    print(f"  empty cache (decompose and write): {statistics.median(cold):.2f} s")
    print(f"  filled cache (read):               {statistics.median(warm):.3f} s")
    print(f"  same pieces in both processes: {all(same)}")


if __name__ == "__main__":
    main()
