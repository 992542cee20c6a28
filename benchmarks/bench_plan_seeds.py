"""How much a plan depends on its seed: reached grasps per seed, compiled and NumPy paths.

    python benchmarks/bench_plan_seeds.py [--objects capsule,scan] [--seeds 8]

For each object (a generated mesh of bench_plan.py, or a built-in ``name:scale``),
``plan(..., top=32, workers=1)`` runs with ``numpy.random.default_rng(seed)``
for seeds 0..N-1, once with the compiled kernels and once with
``HANDGRASP_JIT=0`` (the command line's default), in this process. Prints the
grasps the hand reaches and the distinct reached grasps among the first 8 per
seed. The two paths agree to rounding; where the counts differ, the rounding
sent the random stream of the holds another way.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan import MESHES  # the generated meshes: scan, pieces, torus, capsule, mug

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
    args = ap.parse_args()
    hand = load_hand("allegro_right")
    for spec in args.objects.split(","):
        poly = _object(spec)
        for label, value in (("compiled", None), ("NumPy", "0")):
            if value is None:
                os.environ.pop(JIT_ENV, None)
            else:
                os.environ[JIT_ENV] = value
            reached, distinct = [], []
            for seed in range(args.seeds):
                p = plan(poly, hand, MU, rng=np.random.default_rng(seed), workers=1)
                reached.append(len(p.feasible))
                distinct.append(distinct_reached(p.grasps[:8]))
            print(f"{spec:<10} {label:<9} reached {reached}  distinct of 8 {distinct}", flush=True)
    os.environ.pop(JIT_ENV, None)


if __name__ == "__main__":
    main()
