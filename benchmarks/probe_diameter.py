"""Cost of ``planning.object_diameter`` (exact, from pairs in sampled directions' bands) by size.

    python benchmarks/probe_diameter.py [--sizes 3,4,5,6]

For icospheres of radius 6 cm (subdivisions given; 6 is 81 920 faces, 40 962
hull vertices), each in a fresh child process: the wall time of one
``object_diameter`` call and the child's peak resident memory. Every
``plan()`` calls it once (the wide-span decision and its note), so this is a
per-plan cost on large meshes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CHILD = """
import json, resource, time, trimesh
from handgrasp.planning import object_diameter
from handgrasp.polyhedron import Polyhedron
poly = Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions={k}, radius=0.06))
t0 = time.perf_counter()
d = object_diameter(poly)
print(json.dumps({{"faces": poly.mesh.faces.shape[0], "hull": len(poly.mesh.convex_hull.vertices),
    "seconds": time.perf_counter() - t0, "diameter": d,
    "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="3,4,5,6", help="icosphere subdivisions")
    args = parser.parse_args()
    print(f"{'faces':>7} {'hull':>7} {'object_diameter':>16} {'peak memory':>12}")
    for k in (int(x) for x in args.sizes.split(",")):
        out = subprocess.run(
            [sys.executable, "-c", CHILD.format(k=k)], capture_output=True, text=True, check=True
        )
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(
            f"{r['faces']:>7} {r['hull']:>7} {r['seconds']:>14.2f} s {r['peak_mib']:>8.0f} MiB",
            flush=True,
        )


if __name__ == "__main__":
    main()
