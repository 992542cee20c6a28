"""End-to-end time of ``plan`` per stage, median over runs.

Objects: the 60-face pentakis (scaled x2.0 and x2.5, with the hand-aware
initial grasp search and its hand-first fallback) and the 12 x 9 x 7.5 cm box
of the demo. Prints per object the median
wall time of each stage (initial grasp, regions, selection, IK, ranking), the
total, and the number of IK-verified (feasible) grasps out of ``--top``.

Usage: python benchmarks/bench_plan.py [--runs 3] [--top 32] [--workers 2]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from handgrasp import objects
from handgrasp.hands import load_hand
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import DEFAULT_TOP, default_workers, plan

STAGES = ("initial", "regions", "selection", "ik", "ranking")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--top", type=int, default=DEFAULT_TOP)
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument("--objects", default="pentakis60:2.0,pentakis60:2.5,box:1.5")
    args = parser.parse_args()
    hand = load_hand("allegro_right")
    print(f"top {args.top}, workers {args.workers}, runs {args.runs} (median times [s])")
    print(
        f"{'object':<16}" + "".join(f"{s:>10}" for s in STAGES) + f"{'total':>10}{'feasible':>10}"
    )
    for spec in args.objects.split(","):
        name, scale = spec.split(":")
        base = objects.get(name)
        poly = Polyhedron.from_trimesh(base.mesh, scale=float(scale), source=base.source)
        rows, totals, feasible = [], [], []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            result = plan(
                poly, hand, 0.36, top=args.top, rng=np.random.default_rng(0), workers=args.workers
            )
            totals.append(time.perf_counter() - t0)
            rows.append(result.timings)
            feasible.append(len(result.feasible))
        med = [statistics.median(r.get(s, 0.0) for r in rows) for s in STAGES]
        print(
            f"{name + ' x' + scale:<16}"
            + "".join(f"{m:>10.2f}" for m in med)
            + f"{statistics.median(totals):>10.2f}"
            + f"{f'{feasible[0]}/{len(result.grasps)}':>10}"
        )


if __name__ == "__main__":
    main()
