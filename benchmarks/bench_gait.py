"""Finger gaits: time to a cycle, with the regions and IK calls it took.

    python benchmarks/bench_gait.py [--seeds N] [--objects box:1.5,pentakis60:2.5]

For each object (built-in name and scale), ``plan_gait(..., goal="cycle")``
(the start's free finger placed, then three lift-and-place pairs: 7 moves)
runs once per seed 0..N-1, in one process with the hand loaded once. The
first call also pays the per-process set-up (the hand's collision model and
sampled finger workspaces); it is reported apart as ``cold``, and the
median, minimum and maximum are over the later calls (warm). Each run
reports whether the cycle was reached, the moves, the region computations,
single-finger IK solves and states expanded. As a baseline in the same run:
one ``plan()`` on the same object (the ranked four-finger grasps, seed 0,
warm), so that a gait's cost reads as a number of plans.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from handgrasp import load_hand, objects
from handgrasp.gait import plan_gait
from handgrasp.planning import plan
from handgrasp.polyhedron import Polyhedron

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan import MESHES  # the generated and found meshes of bench_plan.py

MU = 0.36


def _object(spec: str) -> tuple[str, Polyhedron]:
    """A built-in object ``name:scale``, or a generated mesh of bench_plan.py by name."""
    name, _, scale = spec.partition(":")
    if name in MESHES:
        return name, Polyhedron.from_trimesh(MESHES[name](), source=name)
    base = objects.get(name)
    poly = Polyhedron.from_trimesh(base.mesh, scale=float(scale or 1.0), source=base.source)
    return f"{name} x{float(scale or 1.0):g}", poly


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8, help="seeds per object (>= 2)")
    ap.add_argument(
        "--objects",
        default="box:1.5,pentakis60:2.5",
        help="built-in name:scale, or a generated mesh of bench_plan.py (scan, pieces, torus, "
        "capsule, mug)",
    )
    args = ap.parse_args()
    hand = load_hand("allegro_right")
    rows = []
    for spec in args.objects.split(","):
        label, poly = _object(spec)
        runs = []
        for seed in range(max(2, args.seeds) + 1):
            t0 = time.perf_counter()
            g = plan_gait(poly, hand, MU, goal="cycle", rng=np.random.default_rng(seed))
            runs.append((time.perf_counter() - t0, g))
        t0 = time.perf_counter()
        plan(poly, hand, MU, rng=np.random.default_rng(0), workers=1)
        t0 = time.perf_counter()
        plan(poly, hand, MU, rng=np.random.default_rng(0), workers=1)
        t_plan = time.perf_counter() - t0
        cold, warm = runs[0], runs[1:]
        times = [t for t, _g in warm]
        reached = [g for _t, g in warm if g.reached]
        rows.append((label, cold, warm, times, reached, t_plan))
        print(f"{label}: cold {cold[0]:.2f} s (reached {cold[1].reached})", flush=True)
        for seed, (t, g) in enumerate(warm, start=1):
            c = g.counts
            print(
                f"  seed {seed}: {t:.2f} s, reached {g.reached}, {len(g.moves)} moves, "
                f"{c['regions']} regions, {c['ik']} IK, {c['expanded']} expanded, "
                f"{c['starts']} starts" + ("" if g.reached else f"; {g.note[:100]}"),
                flush=True,
            )
    print()
    print(
        "| object | cycles reached | median time to a cycle | min - max | moves | regions | "
        "finger IK | expanded | one plan() | ratio |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, _cold, warm, times, reached, t_plan in rows:
        ok_times = [t for t, g in warm if g.reached] or times
        med = statistics.median(ok_times)

        def med_count(key: str, reached: list = reached) -> str:
            if not reached:
                return "-"
            return f"{statistics.median(g.counts[key] for g in reached):g}"

        moves = f"{statistics.median(len(g.moves) for g in reached):g}" if reached else "-"
        print(
            f"| {label} | {len(reached)}/{len(warm)} | {med:.2f} s | "
            f"{min(ok_times):.2f} - {max(ok_times):.2f} s | {moves} | {med_count('regions')} | "
            f"{med_count('ik')} | {med_count('expanded')} | {t_plan:.2f} s | "
            f"{med / t_plan:.2f}x |"
        )
    print()
    for label, cold, _warm, _times, _reached, _t in rows:
        print(f"cold first call ({label}, includes the per-process set-up): {cold[0]:.2f} s")


if __name__ == "__main__":
    main()
