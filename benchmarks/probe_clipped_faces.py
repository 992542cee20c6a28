"""How many of the compiled overlay's faces are one region, the face clipped by its sets.

    python benchmarks/probe_clipped_faces.py [--seeds 3]

The overlay (``handgrasp._overlay_jit.convex_face_regions``) clips a convex face by all
its set polygons where a point loses its label without any one of them, and traces the
arrangement of their edges on the other faces. This script records the overlay's inputs
in ``contact_regions`` calls (two initial grasps per seed of ``find_initial_grasps``, mu =
0.36, with the completion) on the built-ins and two icospheres, and replays the kernel's
own test on each face (its ``_label`` on the bit masks of the face's distinct polygons).
The counts depend on the code only, not on the machine.
"""

from __future__ import annotations

import argparse

import numpy as np
import trimesh

from handgrasp import objects, regions
from handgrasp._fc3 import compiled
from handgrasp.initial import find_initial_grasps
from handgrasp.polyhedron import Polyhedron

MU = 0.36


def _one_region(kernel, args, k: int) -> bool:
    """The kernel's test on face ``k`` of one recorded call."""
    _, _, _, set_xy, set_start, face_sets, cert_start, tri, first, cert_sets, completion = args[:11]
    lift_of_bits, paper_in = args[12], args[13]
    s0, s1, c0, c1 = face_sets[k], face_sets[k + 1], cert_start[k], cert_start[k + 1]
    rings = [set_xy[set_start[s] : set_start[s + 1]].tobytes() for s in range(s0, s1)]
    distinct = list(dict.fromkeys(rings))  # the kernel enters a repeated ring once
    need = np.zeros(len(tri), dtype=np.int64)
    for c in range(c0, c1):
        for s in cert_sets[c]:
            if s >= 0:
                need[c] |= 1 << distinct.index(rings[s - s0])
    every = (1 << len(distinct)) - 1

    def label(mask: int) -> int:
        return int(
            kernel._label(mask, need, c0, c1, tri, first, completion, lift_of_bits, paper_in)
        )

    if label(every) < 0:
        return True
    return all(label(every & ~(1 << p)) < 0 for p in range(len(distinct)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="initial-grasp seeds per object")
    opts = parser.parse_args()
    kernel = compiled("_overlay_jit")
    if kernel is None:
        raise SystemExit("the overlay is compiled only: install numba and unset HANDGRASP_JIT=0")
    cases = [(name, objects.get(name)) for name in objects.names()]
    for sub in (3, 5):
        mesh = trimesh.creation.icosphere(subdivisions=sub, radius=0.06)
        cases.append((f"icosphere {len(mesh.faces)}", Polyhedron.from_trimesh(mesh)))
    real = kernel.convex_face_regions
    print("object            overlay faces  clipped  share")
    for name, poly in cases:
        calls: list[tuple] = []

        def recorded(*args, calls=calls):
            calls.append(args)
            return real(*args)

        kernel.convex_face_regions = recorded
        try:
            for seed in range(opts.seeds):
                rng = np.random.default_rng(seed)
                for grasp in find_initial_grasps(poly, MU, rng, count=2, check_regions=False):
                    regions.contact_regions(poly, grasp, MU)
        finally:
            kernel.convex_face_regions = real
        faces = sum(len(args[2]) for args in calls)
        clipped = sum(_one_region(kernel, a, k) for a in calls for k in range(len(a[2])))
        share = 100.0 * clipped / max(faces, 1)
        print(f"{name:<17} {faces:>13} {clipped:>8} {share:>5.0f} %")


if __name__ == "__main__":
    main()
