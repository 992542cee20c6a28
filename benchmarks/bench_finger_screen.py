"""The free-finger screen (``FingerTable.screen``) replayed on calls recorded from plans.

``--record FILE`` runs ``plan`` (seed 0, top 32, one worker, as
benchmarks/bench_plan.py does) on each object of ``--objects`` with every call of
:meth:`~handgrasp.ik.finger_table.FingerTable.screen` recorded (its arguments and
its answers) into FILE (a pickle). ``--replay FILE`` calls ``screen`` again on
every recorded input, the compiled path and the NumPy path (``HANDGRASP_JIT=0``:
the k-d tree query) alternately, ``--runs`` times after one untimed pass each,
checks that every answer (ok, miss, joints) is bit-identical to the recorded one,
and prints per object the calls, contacts, the median CPU seconds
(``time.process_time``) of each path and their ratio. ``--root DIR`` imports
handgrasp from another checkout instead (e.g. the main branch, whose screen has
the k-d tree path only: both columns then time it).

Usage: python benchmarks/bench_finger_screen.py --record /tmp/screens.pkl
           [--objects hip,mug,elbow,capsule,scan]
       python benchmarks/bench_finger_screen.py --replay /tmp/screens.pkl [--runs 5]
           [--root /path/to/other/checkout]
"""

from __future__ import annotations

import argparse
import os
import pickle
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

if "--root" in sys.argv:  # before handgrasp is imported
    sys.path.insert(0, sys.argv[sys.argv.index("--root") + 1])
else:
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

OBJECTS = "hip,mug,elbow,capsule,scan"


def record(path: str, objects: list[str]) -> None:
    import bench_plan

    from handgrasp.ik.finger_table import FingerTable

    calls: list[dict[str, Any]] = []
    original = FingerTable.screen
    current = {"object": ""}

    def recording(self: FingerTable, *args: Any, **kwargs: Any) -> Any:
        out = original(self, *args, **kwargs)
        calls.append(
            {
                "object": current["object"],
                "args": [np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in args],
                "kwargs": dict(kwargs),
                "out": tuple(np.array(o, copy=True) for o in out),
            }
        )
        return out

    FingerTable.screen = recording  # type: ignore[method-assign]
    try:
        for spec in objects:
            current["object"] = spec
            r = bench_plan.measure(spec, 32, 1)
            n = sum(1 for c in calls if c["object"] == spec)
            print(f"{spec:<10} {n:>5} screens  reached {r['reached']}/{r['ranked']}", flush=True)
    finally:
        FingerTable.screen = original  # type: ignore[method-assign]
    with open(path, "wb") as fh:
        pickle.dump(calls, fh)  # one dump: the plane lists keep their identity
    print(f"{len(calls)} screens recorded in {path}")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _pass(table: Any, calls: list[dict[str, Any]], jit: str) -> tuple[float, int]:
    """CPU seconds of one pass over ``calls`` with ``HANDGRASP_JIT=jit``; mismatches."""
    os.environ["HANDGRASP_JIT"] = jit
    bad = 0
    c0 = time.process_time()
    outs = [table.screen(*c["args"], **c["kwargs"]) for c in calls]
    cpu = time.process_time() - c0
    for c, out in zip(calls, outs, strict=True):
        if not all(_same(np.asarray(o), e) for o, e in zip(out, c["out"], strict=True)):
            bad += 1
    return cpu, bad


def replay(path: str, runs: int) -> int:
    from handgrasp.hands import load_hand
    from handgrasp.ik.finger_table import FingerTable

    with open(path, "rb") as fh:
        calls: list[dict[str, Any]] = pickle.load(fh)
    table = FingerTable.for_hand(load_hand("allegro_right"))
    objects = list(dict.fromkeys(c["object"] for c in calls))
    print(
        f"{'object':<10}{'screens':>8}{'contacts':>10}{'compiled s':>12}{'numpy s':>10}{'ratio':>8}"
    )
    failed = 0
    totals = {"1": 0.0, "0": 0.0}
    for spec in objects:
        mine = [c for c in calls if c["object"] == spec]
        cpu: dict[str, list[float]] = {"1": [], "0": []}
        for jit in ("1", "0"):  # untimed: fills the lazy per-finger tables of both paths
            failed += _pass(table, mine, jit)[1]
        for _ in range(runs):
            for jit in ("1", "0"):
                t, bad = _pass(table, mine, jit)
                cpu[jit].append(t)
                failed += bad
        med = {j: statistics.median(v) for j, v in cpu.items()}
        totals["1"] += med["1"]
        totals["0"] += med["0"]
        contacts = sum(len(c["args"][3]) for c in mine)
        print(
            f"{spec:<10}{len(mine):>8}{contacts:>10}{med['1']:>12.4f}{med['0']:>10.4f}"
            f"{med['0'] / med['1']:>8.2f}",
            flush=True,
        )
    print(
        f"{'all':<10}{len(calls):>8}{'':>10}{totals['1']:>12.4f}{totals['0']:>10.4f}"
        f"{totals['0'] / totals['1']:>8.2f}"
    )
    print("answers bit-identical to the recorded ones" if not failed else f"{failed} MISMATCHES")
    return 1 if failed else 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--record", metavar="FILE")
    g.add_argument("--replay", metavar="FILE")
    p.add_argument("--objects", default=OBJECTS)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--root", metavar="DIR", help="import handgrasp from this checkout")
    a = p.parse_args()
    import handgrasp

    print(f"handgrasp from {Path(handgrasp.__file__).parent}")
    if a.record:
        record(a.record, [s for s in a.objects.split(",") if s])
        return 0
    return replay(a.replay, a.runs)


if __name__ == "__main__":
    sys.exit(main())
