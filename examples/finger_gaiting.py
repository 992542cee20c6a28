"""Finger gaiting walk-through: lift each liftable finger of the top grasp in turn.

Plans on a 12 cm box with the Allegro hand, takes the best reachable grasp and,
for every contact that may be lifted, prints the finger that lifts and the
force-closure margin of the three contacts that stay.

Run: .venv/bin/python examples/finger_gaiting.py
"""

import math

import numpy as np

from handgrasp import force_closure, objects
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import plan

MU = 0.36

if __name__ == "__main__":
    base = objects.get("box")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    result = plan(poly, "allegro_right", MU, top=4, rng=np.random.default_rng(0), workers=1)
    if not result.feasible:
        raise SystemExit(f"no reachable grasp: {result.note}")
    top = result.feasible[0]
    finger_of = {k: role for role, k in top.ik.assignment.items()}
    print(f"top grasp (rank {top.rank}), cone half-angle {math.degrees(math.atan(MU)):.1f} deg")
    for k in range(4):
        print(f"  P{k + 1} {finger_of[k]:<6} at {np.round(top.contacts[k], 4)}")
    for k in top.lift:
        rest = [j for j in range(4) if j != k]
        fc = force_closure(top.contacts[rest], top.normals[rest], MU)
        held = ", ".join(f"P{j + 1}" for j in rest)
        print(
            f"lift P{k + 1} ({finger_of[k]}): {held} hold the object, force closure "
            f"{fc.is_force_closure}, margin {math.degrees(fc.margin):.1f} deg"
        )
