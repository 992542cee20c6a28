"""Can the hand hold an object with four fingers at all: a long hand-first search.

    python benchmarks/probe_hand_first.py [--objects torus] [--seeds 3] [--placements 600]

For each object (a generated mesh of bench_plan.py, or a built-in ``name:scale``)
and seed, ``hand_grasps.sample_hand_grasps`` with ``SLIDE_SCREEN`` off and
``--placements`` palm placements (the planner gives up after
``HAND_FIRST_GIVE_UP``), every one slid onto the surface: the four-finger
configurations it finds that touch the object with a triple in force closure.
None over many placements and seeds is evidence (not a proof) that the hand
holds the object in no precision grasp, as for the torus, whose plans reach
nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan_seeds import MU, _object

from handgrasp import hand_grasps, load_hand


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--objects", default="torus")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--placements", type=int, default=600)
    args = ap.parse_args()
    hand = load_hand("allegro_right")
    n = args.placements
    hand_grasps.SLIDE_SCREEN = False
    print(f"SLIDE_SCREEN off; {n} palm placements per seed")
    print(f"{'object':<16} {'seed':>4} {'tried':>6} {'slid':>6} {'found':>6} {'time [s]':>9}")
    for spec in args.objects.split(","):
        poly = _object(spec)
        for seed in range(args.seeds):
            tally: dict[str, int] = {}
            t0 = time.perf_counter()
            found = hand_grasps.sample_hand_grasps(
                poly, MU, hand, np.random.default_rng(seed), count=3,
                samples=5 * n, refine=n, give_up=n, more=n, tally=tally,
            )  # fmt: skip
            dt = time.perf_counter() - t0
            print(
                f"{spec:<16} {seed:>4} {tally.get('tried', 0):>6} {tally.get('slid', 0):>6} "
                f"{len(found):>6} {dt:>9.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
