"""How much a plan depends on its seed: reached grasps per seed, compiled and NumPy paths.

    python benchmarks/bench_plan_seeds.py [--objects capsule,scan] [--seeds 8]
                                          [--paths both|compiled|numpy]

For each object (a generated mesh of bench_plan.py, or a built-in ``name:scale``),
``plan(..., top=32, workers=1)`` runs with ``numpy.random.default_rng(seed)``
for seeds 0..N-1, with the compiled kernels and with ``HANDGRASP_JIT=0`` (the
command line's default; ``--paths`` picks one), in this process, after one
untimed plan per path (numba compilation, cached hand models). Prints the
grasps the hand reaches, the distinct reached grasps among the first 8 and the
CPU seconds of the process (``time.process_time``, steadier than wall time on
a shared machine) per seed, then a summary: the seeds with at least 3 distinct
reached grasps and the median CPU time. The two paths agree to rounding; where
the counts differ, the rounding sent the random stream of the holds another way.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan import MESHES  # the generated and found meshes of bench_plan.py

from handgrasp import load_hand, objects
from handgrasp._fc3 import JIT_ENV
from handgrasp.planning import plan
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import distinct_reached

MU = 0.36


def _object(spec: str) -> Polyhedron:
    if spec in MESHES:
        return Polyhedron.from_trimesh(MESHES[spec](), source=spec)
    name, _, scale = spec.partition(":")
    base = objects.get(name)
    return Polyhedron.from_trimesh(base.mesh, scale=float(scale or 1.0), source=base.source)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--objects", default="capsule,scan")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--paths", choices=("both", "compiled", "numpy"), default="both")
    args = ap.parse_args()
    hand = load_hand("allegro_right")
    paths = [("compiled", None), ("NumPy", "0")]
    if args.paths != "both":
        paths = [paths[0] if args.paths == "compiled" else paths[1]]
    for spec in args.objects.split(","):
        poly = _object(spec)
        for label, value in paths:
            if value is None:
                os.environ.pop(JIT_ENV, None)
            else:
                os.environ[JIT_ENV] = value
            plan(poly, hand, MU, rng=np.random.default_rng(0), workers=1)  # untimed
            reached, distinct, cpu = [], [], []
            for seed in range(args.seeds):
                c0 = time.process_time()
                p = plan(poly, hand, MU, rng=np.random.default_rng(seed), workers=1)
                cpu.append(time.process_time() - c0)
                reached.append(len(p.feasible))
                distinct.append(distinct_reached(p.grasps[:8]))
            enough = sum(d >= 3 for d in distinct)
            print(
                f"{spec:<10} {label:<9} reached {reached}  distinct of 8 {distinct}  "
                f"cpu [s] {[round(c, 2) for c in cpu]}  "
                f">=3 distinct on {enough}/{len(distinct)} seeds, median cpu "
                f"{statistics.median(cpu):.2f} s",
                flush=True,
            )
    os.environ.pop(JIT_ENV, None)


if __name__ == "__main__":
    main()
