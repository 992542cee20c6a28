"""IK solves per second, this code against a baseline commit in the same run (one core each).

Sets:
  reachable  contacts from random in-limit hand configurations (fingertip-sphere
             FK, normals along the pads), finger assignment given, finger-finger
             collisions checked, no object;
  box2x      candidate grasps on a 12 x 10 x 8 cm box, hand-object collision on,
             one given assignment (the first human-like one), cold starts;
  held       the P4 candidates plan() screens on the 60-face ovoid x2.5, each
             started from the configuration holding the initial grasp with the
             free finger on its workspace sample (how plan() solves them),
             hand-object collision on;
  held-cold  the same problems and assignments from the usual warm starts
             (cold starts on the plan's candidates, collision on);
  hip        the IK problems plan() solves on example-robot-data's laikago hip
             mesh (a CAD export: non-convex, 800 faces, decomposed into convex
             pieces), recorded from plan(rng 0) with its options (screened
             starts, assignments), hand-object collision on;
  hip-cold   the same problems without the given starts.

Each set is solved by this checkout in-process and by the baseline revision
(``--baseline``, default the commit before issue 11) in a server process
(benchmarks/_baseline.py), alternately, ``--repeat`` times; the problems are
built by each side's own code from the same seeds. Prints per set and code the
median wall time per solve [ms], median solves/s (1000 / median ms), mean
solves/s, the median CPU time of a solve (``time.process_time``: less sensitive
to other processes on a shared machine) and its solves/s, the feasible share,
and the speed-up of the medians.

This checkout runs the compiled descent (numba, the default of Python callers
and batch workers) and, in a row of its own, the NumPy path that the command
line runs (``HANDGRASP_JIT=0``; ``--no-numpy`` skips it). Last, the numba
first-solve cost in fresh processes (import, hand model, one solve with
collisions): with an empty cache folder, with it filled, and on the NumPy path
(``--no-compile`` skips it).

Usage: python benchmarks/bench_ik.py [--count N] [--backends pinocchio,mink]
       [--baseline REV | --no-baseline] [--repeat 1] [--no-numpy] [--no-compile]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

_SERVING = "--serve" in sys.argv
if not _SERVING:  # the baseline server imports handgrasp from its own tree (PYTHONPATH)
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def _ovoid():
    from handgrasp import objects
    from handgrasp.polyhedron import Polyhedron

    base = objects.get("pentakis60")
    return Polyhedron.from_trimesh(base.mesh, scale=2.5, source=base.source)


def _hip():
    """example-robot-data's laikago hip: a found CAD mesh, decomposed for collisions."""
    from handgrasp.hands import example_robot_data_share
    from handgrasp.polyhedron import Polyhedron

    share = example_robot_data_share()
    return Polyhedron.from_file(share / "robots/laikago_description/meshes/hip.obj")


def _plan_problems(hand, poly):
    """The IK problems plan() solves on ``poly`` (its jobs, recorded): warm and cold sets.

    plan(poly, hand, 0.36, rng 0, one worker), its solves recorded as they are
    dispatched, with their options (the screened start, the assignment, the
    starts); the cold set drops the given start.
    """
    from handgrasp import planning
    from handgrasp.ranking import plan

    jobs = []
    real = planning._solve_job

    def record(job):
        jobs.append(job)
        return real(job)

    planning._solve_job = record
    try:
        plan(poly, hand, 0.36, rng=np.random.default_rng(0), workers=1)
    finally:
        planning._solve_job = real
    warm, cold = [], []
    for _index, points, normals, lp, _seed, _mu, _backend, options in jobs:
        extra = {**options, "lp": lp}
        warm.append((points, normals, extra))
        cold.append((points, normals, {k: v for k, v in extra.items() if k != "start"}))
    return poly.mesh, warm, cold


def _held_problems(hand):
    """plan()'s screened P4 problems on the ovoid x2.5: (contacts, normals, options)."""
    from handgrasp.hand_grasps import find_hand_initial_grasps, finger_spacing, hold_initial_grasp
    from handgrasp.regions import contact_regions
    from handgrasp.screening import screened_candidates

    poly = _ovoid()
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


_CACHE: dict = {}


def _problems(count: int):
    """All sets: name -> (problems, extra solve options). Built once per process."""
    if "sets" in _CACHE:
        return _CACHE["sets"]
    from handgrasp.hands import load_hand
    from handgrasp.ik import enumerate_assignments, solve_grasp_ik
    from tests.ik_fixtures import IDENTITY, box_mesh, reachable_grasps
    from tests.test_ik import _candidate_grasps

    hand = load_hand("allegro_right")
    reach = [
        (g.contacts, g.normals, {"assignment": IDENTITY})
        for g in reachable_grasps(hand, count, seed=123)
    ]
    mesh = box_mesh().apply_scale(2.0)
    cands = _candidate_grasps(mesh, max(20, count // 4), seed=99)
    one = [(p, n, {"assignment": enumerate_assignments(p, n)[0]}) for p, n in cands]
    ovoid, held_warm, held_cold = _held_problems(hand)
    sets = {
        "reachable": (reach, {}),
        "box2x": (one, {"obstacle": mesh}),
        "held": (held_warm, {"obstacle": ovoid, "max_starts": 4}),
        "held-cold": (held_cold, {"obstacle": ovoid, "max_starts": 4}),
    }
    try:  # the hip sets record plan(): a baseline from before planning.py has none
        hip, hip_warm, hip_cold = _plan_problems(hand, _hip())
        sets |= {"hip": (hip_warm, {"obstacle": hip}), "hip-cold": (hip_cold, {"obstacle": hip})}
    except ImportError:
        hip = None
    # Warm the per-hand caches (model loading is not part of a solve).
    for m in (mesh, ovoid, hip):
        if m is not None:
            solve_grasp_ik(hand, *reach[0][:2], 0.36, "pinocchio", assignment=IDENTITY, obstacle=m)
    _CACHE["sets"] = sets
    _CACHE["hand"] = hand
    return sets


def measure(name: str, backend: str, count: int) -> dict:
    """Solve one set; per-solve times [ms] and the feasible count."""
    from handgrasp.ik import solve_grasp_ik

    sets = _problems(count)
    if name not in sets:
        raise LookupError(f"the set {name!r} records plan(), which this revision lacks")
    problems, kwargs = sets[name]
    hand = _CACHE["hand"]
    if backend != "pinocchio":
        problems = [(p, n, {k: v for k, v in e.items() if k != "start"}) for p, n, e in problems]
    times, cpu, feasible = [], [], 0
    for i, (p, n, extra) in enumerate(problems):
        t0, c0 = time.perf_counter(), time.process_time()
        res = solve_grasp_ik(
            hand, p, n, 0.36, backend, rng=np.random.default_rng(i), **extra, **kwargs
        )
        cpu.append((time.process_time() - c0) * 1e3)
        times.append((time.perf_counter() - t0) * 1e3)
        feasible += bool(res.feasible)
    return {"times": times, "cpu": cpu, "feasible": feasible}


def _row(name: str, backend: str, code: str, out: dict) -> tuple[float, float]:
    t = np.array(out["times"])
    med = float(np.median(t))
    cpu = float(np.median(out["cpu"]))
    print(
        f"{backend:<10} {name:<10} {code:<9} {len(t):>5} {med:>10.2f} {1000 / med:>10.0f}"
        f" {1000 / t.mean():>10.0f} {cpu:>8.2f} {1000 / cpu:>8.0f}"
        f" {out['feasible'] / len(t):>9.0%}",
        flush=True,
    )
    return med, cpu


FIRST_SOLVE = """
import time
t0 = time.perf_counter()
import numpy as np
from handgrasp.hands import load_hand
from handgrasp.ik import solve_grasp_ik
from tests.ik_fixtures import IDENTITY, box_mesh, reachable_grasps
hand = load_hand("allegro_right")
g = reachable_grasps(hand, 1, seed=123)[0]
solve_grasp_ik(hand, g.contacts, g.normals, 0.36, "pinocchio", assignment=IDENTITY,
               obstacle=box_mesh())
print(time.perf_counter() - t0)
"""


def _numpy_row(name: str, backend: str, count: int) -> None:
    from handgrasp._fc3 import JIT_ENV

    before = os.environ.get(JIT_ENV)
    os.environ[JIT_ENV] = "0"
    try:
        _row(name, backend, "numpy", measure(name, backend, count))
    finally:
        if before is None:
            del os.environ[JIT_ENV]
        else:
            os.environ[JIT_ENV] = before


def main() -> None:
    from _baseline import DEFAULT_REV, Baseline, BaselineError

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--backends", default="pinocchio")
    parser.add_argument("--sets", default="reachable,box2x,held,held-cold,hip,hip-cold")
    parser.add_argument("--baseline", default=DEFAULT_REV)
    parser.add_argument("--no-baseline", action="store_true")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--no-numpy", action="store_true", help="skip the NumPy-path rows")
    parser.add_argument("--no-compile", action="store_true", help="skip the first-solve timings")
    args = parser.parse_args()
    base = None if args.no_baseline else Baseline(__file__, args.baseline)
    print(
        f"{'backend':<10} {'set':<10} {'code':<9} {'n':>5} {'median ms':>10} {'solves/s':>10}"
        f" {'mean /s':>10} {'cpu ms':>8} {'cpu /s':>8} {'feasible':>9}"
    )
    _problems(args.count)
    try:
        for backend in args.backends.split(","):
            for name in args.sets.split(","):
                if name.startswith(("held", "hip")) and backend != "pinocchio":
                    continue
                for _ in range(args.repeat):
                    now = _row(name, backend, "this", measure(name, backend, args.count))
                    if not args.no_numpy and backend == "pinocchio":
                        _numpy_row(name, backend, args.count)
                    if base is not None:
                        try:
                            out = base.call("measure", name=name, backend=backend, count=args.count)
                        except BaselineError as exc:
                            print(f"{backend:<10} {name:<10} baseline  not measured: {exc}")
                            continue
                        old = _row(name, backend, "baseline", out)
                        print(
                            f"{'':<21} speed-up of the median: wall {old[0] / now[0]:.2f}x,"
                            f" CPU {old[1] / now[1]:.2f}x",
                            flush=True,
                        )
    finally:
        if base is not None:
            base.close()
    if not args.no_compile:
        from _first_call import first_call_costs

        root = str(Path(__file__).resolve().parent.parent)  # the script imports tests/
        cold, warm, numpy_only = first_call_costs(FIRST_SOLVE, root=root)
        print(
            f"first solve in a fresh process (imports, hand model, one solve with collisions):"
            f" {cold:.2f} s compiling into an empty numba cache, {warm:.2f} s loading it,"
            f" {numpy_only:.2f} s on the NumPy path (HANDGRASP_JIT=0)"
        )


if __name__ == "__main__":
    if _SERVING:
        from _baseline import serve

        serve({"measure": measure})
    else:
        main()
