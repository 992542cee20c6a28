"""The angle between the finger contacts' normals of the triples the held stage tries.

    python benchmarks/probe_finger_angles.py [--objects capsule,scan,...] [--seeds 8]

The evidence behind ``planning.FINGER_ANGLE_TEST``: with the rule off, every
hold of ``plan(..., top=32, workers=1)`` at seeds 0..N-1 (compiled path) is
recorded with the angle between the normals of its two finger contacts (the
contacts other than the thumb, as ``hand_grasps.finger_cosines`` picks it) and
whether the hand held the triple. Prints per object the holds, the largest
angle of a held triple, and the failed holds above ``FINGER_ANGLE_DEG``
(those the rule skips); then the totals. A triple held above the limit would
be a grasp the rule loses.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan_seeds import MU, _object

from handgrasp import load_hand
from handgrasp import planning as P
from handgrasp.hand_grasps import finger_cosines

DEFAULT = "capsule,scan,mug,pentakis60:2.0,elbow,pieces,torus,hip,box:1.5,pentakis60:1.5"


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--objects", default=DEFAULT)
    ap.add_argument("--seeds", type=int, default=8)
    args = ap.parse_args()
    hand = load_hand("allegro_right")
    limit = P.FINGER_ANGLE_DEG
    seen: list[tuple[float, bool]] = []
    original = P.held_grasp

    def recording(req: Any, triple: Any, gen: Any, faces: Any = None) -> Any:
        held = original(req, triple, gen, faces)
        nrm = np.asarray(triple.normals, dtype=float).reshape(1, 3, 3)
        cos = float(np.clip(finger_cosines(nrm)[0], -1.0, 1.0))
        seen.append((math.degrees(math.acos(cos)), held is not None))
        return held

    P.held_grasp = recording
    P.FINGER_ANGLE_TEST = False
    total: list[tuple[float, bool]] = []
    print(f"rule off; limit {limit:g} deg; seeds 0-{args.seeds - 1}")
    print(f"{'object':<16} {'holds':>6} {'held':>6} {'max held [deg]':>15} {'failed > limit':>15}")
    try:
        for spec in args.objects.split(","):
            poly = _object(spec)
            seen.clear()
            for seed in range(args.seeds):
                P.plan(poly, hand, MU, rng=np.random.default_rng(seed), workers=1)
            _row(spec, seen, limit)
            total.extend(seen)
        _row("all", total, limit)
    finally:
        P.held_grasp = original
        P.FINGER_ANGLE_TEST = True


def _row(name: str, rows: list[tuple[float, bool]], limit: float) -> None:
    held = [a for a, ok in rows if ok]
    failed = [a for a, ok in rows if not ok]
    top = f"{max(held):.1f}" if held else "-"
    above = f"{sum(a > limit for a in failed)} of {len(failed)}"
    print(f"{name:<16} {len(rows):>6} {len(held):>6} {top:>15} {above:>15}", flush=True)


if __name__ == "__main__":
    main()
