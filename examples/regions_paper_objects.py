"""Fourth-finger regions on the paper-like 14- and 60-face objects.

For each object an initial three-finger force-closure grasp is found, then the
regions where a fourth finger keeps the lift promise are computed and listed
(face, lift set, source, area), with the best P4 candidates.

Run: .venv/bin/python examples/regions_paper_objects.py
"""

import numpy as np

from handgrasp import objects
from handgrasp.initial import find_initial_grasps
from handgrasp.regions import contact_regions
from handgrasp.selection import select_candidates

MU = 0.36

if __name__ == "__main__":
    for name in ("frustum14", "pentakis60"):
        poly = objects.get(name)
        rng = np.random.default_rng(0)
        grasp = find_initial_grasps(poly, MU, rng, count=1, check_regions=False)[0]
        regions = contact_regions(poly, grasp.points, MU)
        print(f"{name}: {poly.n_faces} faces, initial margin {np.degrees(grasp.margin):.1f} deg,")
        print(f"  {len(regions.regions)} regions in {regions.seconds:.2f} s")
        for r in regions.regions[:8]:
            lift = ",".join(f"P{k + 1}" for k in r.lift)
            print(f"  face {r.face:2d}  lift {lift:<9} {r.source:<10} {r.area * 1e4:7.3f} cm^2")
        for c in select_candidates(regions, 3, rng=rng):
            print(
                f"  candidate on face {c.face}: score {c.score:.3f}, point {np.round(c.point, 4)}"
            )
