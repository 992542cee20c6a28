"""End-to-end time of ``plan`` per stage, median over runs, against a baseline.

For each object, ``plan`` with the default pipeline and the baseline
pipeline run alternately in the same process, ``--runs`` times each:

- default: the geometric initial grasps are held with the thumb and two
  fingers first (three-finger IK), and the P4 candidates are screened by
  what the free finger touches (``hold_initial=True``, the default);
- baseline: the geometric initial grasp used as is, P4 candidates in §II-C
  score order, no hand-first fallback (``hold_initial=False,
  hand_first=False``): the pipeline before the hand-aware stages.

Prints per object and pipeline the median wall time of each stage (initial
grasp, regions, selection, IK, ranking), the total, the number of
IK-verified (feasible) grasps out of the ranking's length, and the ratios
baseline / default of the total time and default / baseline of the feasible
count.

Usage: python benchmarks/bench_plan.py [--runs 5] [--top 32] [--workers 2]
       [--objects pentakis60:2.0,pentakis60:2.5,box:1.5]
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
PIPELINES = {
    "default": {},
    "baseline": {"hold_initial": False, "hand_first": False},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--top", type=int, default=DEFAULT_TOP)
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument("--objects", default="pentakis60:2.0,pentakis60:2.5,box:1.5")
    args = parser.parse_args()
    hand = load_hand("allegro_right")
    print(f"top {args.top}, workers {args.workers}, runs {args.runs} (median times [s])")
    print(
        f"{'object':<16}{'pipeline':<10}"
        + "".join(f"{s:>10}" for s in STAGES)
        + f"{'total':>10}{'feasible':>10}"
    )
    for spec in args.objects.split(","):
        name, scale = spec.split(":")
        base = objects.get(name)
        poly = Polyhedron.from_trimesh(base.mesh, scale=float(scale), source=base.source)
        # One untimed run per pipeline: builds the cached hand models and tables.
        for options in PIPELINES.values():
            plan(poly, hand, 0.36, top=args.top, workers=args.workers, **options)
        rows: dict[str, list[dict[str, float]]] = {k: [] for k in PIPELINES}
        totals: dict[str, list[float]] = {k: [] for k in PIPELINES}
        feasible: dict[str, tuple[int, int]] = {}
        for _ in range(args.runs):
            for key, options in PIPELINES.items():
                t0 = time.perf_counter()
                result = plan(
                    poly,
                    hand,
                    0.36,
                    top=args.top,
                    rng=np.random.default_rng(0),
                    workers=args.workers,
                    **options,
                )
                totals[key].append(time.perf_counter() - t0)
                rows[key].append(result.timings)
                feasible[key] = (len(result.feasible), len(result.grasps))
        label = f"{name} x{scale}"
        for key in PIPELINES:
            med = [statistics.median(r.get(s, 0.0) for r in rows[key]) for s in STAGES]
            n_ok, n_all = feasible[key]
            print(
                f"{label:<16}{key:<10}"
                + "".join(f"{m:>10.2f}" for m in med)
                + f"{statistics.median(totals[key]):>10.2f}"
                + f"{f'{n_ok}/{n_all}':>10}"
            )
        speed = statistics.median(totals["baseline"]) / statistics.median(totals["default"])
        ok_d, ok_b = feasible["default"][0], feasible["baseline"][0]
        gain = f"{ok_d / ok_b:.1f}x" if ok_b else f"{ok_d} vs 0"
        print(f"{'':<16}{'ratio':<10}time baseline/default {speed:.2f}x, feasible {gain}")


if __name__ == "__main__":
    main()
