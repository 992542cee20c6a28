"""Plan Allegro grasps on an object read from a mesh file.

A built-in box is written as an STL in millimetres to a temporary folder, read
back with a scale of 0.0015 (mm to m, and 1.5 times larger: 12 x 9 x 7.5 cm, a
size the Allegro hand grasps), and planned on with the right Allegro hand.

Run: .venv/bin/python examples/plan_mesh_file.py
"""

import tempfile
from pathlib import Path

import numpy as np

from handgrasp import objects
from handgrasp.hands import load_hand
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import plan

if __name__ == "__main__":
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "box_mm.stl"
        objects.get("box").mesh.copy().apply_scale(1000.0).export(path)
        poly = Polyhedron.from_file(path, scale=0.0015)
    hand = load_hand("allegro_right")
    result = plan(poly, hand, 0.36, top=4, rng=np.random.default_rng(0), workers=1)
    print(f"{len(result.feasible)}/{len(result.grasps)} grasps reachable on {path.name}")
    for g in result.grasps:
        verdict = "reachable" if g.feasible else f"not reachable ({g.ik.reasons[0]})"
        lift = ",".join(f"P{k + 1}" for k in g.lift)
        print(f"  rank {g.rank}: lift {lift}, quality {g.quality['quality']:.3f}, {verdict}")
    if result.note:
        print("note:", result.note)
