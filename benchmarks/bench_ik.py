"""IK solves per second per backend, on fixed candidate sets (one process = one core).

Sets:
  reachable  contacts from random in-limit hand configurations (fingertip-sphere
             FK, normals along the pads), finger assignment given, finger-finger
             collisions checked, no object;
  box2x      candidate grasps on a 12 x 10 x 8 cm box, hand-object collision on,
             one given assignment (the first human-like one), i.e. one IK problem;
  box2x-all  the same grasps through solve_grasp_ik with the assignment search
             (up to 4 assignments x 6 starts, stops at the first feasible one);
  held       the P4 candidates plan() screens on the 60-face ovoid x2.5, each
             started from the configuration holding the initial grasp with the
             free finger on its workspace sample (how plan() solves them),
             hand-object collision on; pinocchio only;
  held-cold  the same problems and assignments from the usual warm starts
             (the baseline for held, in the same process).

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

from handgrasp import objects
from handgrasp.hand_grasps import find_hand_initial_grasps, finger_spacing, hold_initial_grasp
from handgrasp.hands import load_hand
from handgrasp.ik import enumerate_assignments, solve_grasp_ik
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import contact_regions
from handgrasp.screening import screened_candidates
from tests.ik_fixtures import IDENTITY, box_mesh, reachable_grasps
from tests.test_ik import _candidate_grasps


def _held_problems(hand):
    """plan()'s screened P4 problems on the ovoid x2.5: (contacts, normals, options)."""
    base = objects.get("pentakis60")
    poly = Polyhedron.from_trimesh(base.mesh, scale=2.5, source=base.source)
    gen = np.random.default_rng(0)
    held = []
    for triple in find_hand_initial_grasps(poly, 0.36, hand, gen, count=16):
        held = hold_initial_grasp(poly, 0.36, hand, triple, gen)
        if held:
            break
    regions = contact_regions(poly, held[0].contacts, 0.36)
    _screen, pairs = screened_candidates(
        poly, hand, 0.36, regions, held[0], tuple(held[1:]), 64, finger_spacing(hand), gen
    )
    warm, cold = [], []
    for cand, (screen, joints) in pairs:
        p = np.vstack([regions.contacts.points, cand.point])
        n = np.vstack([regions.contacts.normals, poly.normals[cand.face]])
        a = dict(screen.hint.assignment)
        warm.append((p, n, {"assignment": a, "start": screen.start(p[3], n[3], joints)}))
        cold.append((p, n, {"assignment": a}))
    return poly.mesh, warm, cold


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
    ovoid, held_warm, held_cold = _held_problems(HAND)
    for backend in args.backends.split(","):
        _run("reachable", backend, reach)
        _run("box2x", backend, one, obstacle=mesh)
        _run("box2x-all", backend, full, obstacle=mesh)
        if backend == "pinocchio":
            _run("held", backend, held_warm, obstacle=ovoid, max_starts=4)
            _run("held-cold", backend, held_cold, obstacle=ovoid, max_starts=4)
