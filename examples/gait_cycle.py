"""Finger gaiting: plan a cycle of finger relocations on a box, palm held still.

The Allegro hand holds a 12 cm box with the thumb and two fingers; the free
finger is placed in a fourth-finger region, then three fingers are each
lifted and placed again, one at a time (7 moves), every state force closure
and every finger path clear of the object. Prints the sequence and writes
the gait JSON (``gait_cycle.json``) that ``handgrasp simulate`` and the gait
report read.

Run: .venv/bin/python examples/gait_cycle.py
"""

import json
import math
import tempfile
from pathlib import Path

import numpy as np

from handgrasp import objects, plan_gait
from handgrasp.polyhedron import Polyhedron

MU = 0.36

if __name__ == "__main__":
    base = objects.get("box")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    gait = plan_gait(poly, "allegro_right", MU, goal="cycle", rng=np.random.default_rng(0))
    print(f"goal {gait.goal.text()}: {gait.note}")
    start = gait.states[0]
    held = ", ".join(f"{t.finger} on face {t.face}" for t in start.touches)
    print(f"start: {held} (margin {math.degrees(start.margin):.1f} deg)")
    for move in gait.moves:
        state = gait.states[move.end]
        touch = state.touch(move.finger)
        where = f" on face {touch.face} at {np.round(touch.point, 4)}" if touch else ""
        lifts = ", ".join(state.lift) or "none"
        print(
            f"{move.end}. {move.action} {move.finger}{where}: {len(move.waypoints)} waypoints, "
            f"clearance {move.min_distance * 1e3:.1f} mm; margin "
            f"{math.degrees(state.margin):.1f} deg, may lift: {lifts}"
        )
    print(f"{gait.counts['regions']} region computations, {gait.counts['ik']} finger IK solves")
    out = Path(tempfile.gettempdir()) / "gait_cycle.json"
    out.write_text(json.dumps(gait.to_json(), indent=2))
    print(f"wrote {out}")
