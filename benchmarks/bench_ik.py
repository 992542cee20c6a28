"""IK solves per second per backend, on fixed candidate sets (one process = one core).

Sets:
  reachable  contacts from random in-limit hand configurations (fingertip-sphere
             FK, normals along the pads), finger assignment given, finger-finger
             collisions checked, no object;
  box2x      candidate grasps on a 12 x 10 x 8 cm box, hand-object collision on,
             one given assignment (the first human-like one), i.e. one IK problem;
  box2x-all  the same grasps through solve_grasp_ik with the assignment search
             (up to 4 assignments x 6 starts, stops at the first feasible one).

Prints, per backend and set: median time per solve [ms], median solves/s
(1000 / median ms), mean solves/s, and the feasible share.

Usage: python benchmarks/bench_ik.py [--count N] [--backends pinocchio,mink]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from handgrasp.hands import load_hand
from handgrasp.ik import enumerate_assignments, solve_grasp_ik
from tests.ik_fixtures import IDENTITY, box_mesh, reachable_grasps
from tests.test_ik import _candidate_grasps


def _run(label, backend, problems, **kwargs):
    times, feasible = [], 0
    for i, (p, n, extra) in enumerate(problems):
        t0 = time.perf_counter()
        res = solve_grasp_ik(
            HAND, p, n, 0.36, backend, rng=np.random.default_rng(i), **extra, **kwargs
        )
        times.append((time.perf_counter() - t0) * 1e3)
        feasible += res.feasible
    t = np.array(times)
    print(
        f"{backend:<10} {label:<10} {len(t):>5} {np.median(t):>10.2f} {1000 / np.median(t):>10.0f}"
        f" {1000 / t.mean():>10.0f} {feasible / len(t):>9.0%}"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--backends", default="pinocchio,mink")
    args = parser.parse_args()
    HAND = load_hand("allegro_right")
    reach = [
        (g.contacts, g.normals, {"assignment": IDENTITY})
        for g in reachable_grasps(HAND, args.count, seed=123)
    ]
    mesh = box_mesh().apply_scale(2.0)
    cands = _candidate_grasps(mesh, max(20, args.count // 4), seed=99)
    one = [(p, n, {"assignment": enumerate_assignments(p, n)[0]}) for p, n in cands]
    full = [(p, n, {}) for p, n in cands]
    # warm the per-hand caches (model loading is not part of a solve)
    for backend in args.backends.split(","):
        solve_grasp_ik(HAND, *reach[0][:2], 0.36, backend, assignment=IDENTITY, obstacle=mesh)
    print(
        f"{'backend':<10} {'set':<10} {'n':>5} {'median ms':>10} {'solves/s':>10}"
        f" {'mean /s':>10} {'feasible':>9}"
    )
    for backend in args.backends.split(","):
        _run("reachable", backend, reach)
        _run("box2x", backend, one, obstacle=mesh)
        _run("box2x-all", backend, full, obstacle=mesh)
