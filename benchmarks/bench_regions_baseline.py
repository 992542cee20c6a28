"""Regions against the previous construction (before the closed forms), same grasps.

    python benchmarks/bench_regions_baseline.py [--baseline REV] [--samples N]

The previous ``handgrasp/regions.py`` is read from git (default ``33c9ae0``, the
commit before this round's work) and imported as a module beside the current
package (it uses only the polyhedron, cone and closure functions, which kept
their names). For two initial grasps per built-in object and a 2 048-face torus,
both constructions run on the same grasp; reported: the time of one call, and
on N common uniform surface samples the valid fourth contacts (>= 2 liftable
initial contacts, exact test) and how many of them each construction covers.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from handgrasp import objects
from handgrasp.closure import fourth_contact_lifts
from handgrasp.initial import find_initial_grasps
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import contact_regions

MU = 0.36
ROOT = Path(__file__).resolve().parent.parent


def load_baseline(rev: str, folder: Path):
    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:handgrasp/regions.py"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    path = folder / "baseline_regions.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("baseline_regions", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["baseline_regions"] = module
    spec.loader.exec_module(module)
    return module


def cases():
    for name in objects.names():
        poly = objects.get(name)
        for k, g in enumerate(
            find_initial_grasps(poly, MU, np.random.default_rng(1), count=2, check_regions=False)
        ):
            yield f"{name}#{k}", poly, g
    torus = Polyhedron.from_trimesh(
        trimesh.creation.torus(
            major_radius=0.05, minor_radius=0.02, major_sections=64, minor_sections=32
        )
    )
    g = find_initial_grasps(torus, MU, np.random.default_rng(0), count=1, check_regions=False)[0]
    yield "torus2048#0", torus, g


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--baseline", default="33c9ae0")
    parser.add_argument("--samples", type=int, default=20000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        old = load_baseline(args.baseline, Path(tmp))
        print(
            f"regions, this code against {args.baseline} on the same grasps; "
            f"{args.samples} common samples per grasp"
        )
        print(f"{'grasp':<14} {'this':>9} {'baseline':>9} {'valid':>6} {'this':>6} {'base':>6}")
        for label, poly, g in cases():
            t0 = time.perf_counter()
            new_rs = contact_regions(poly, g, MU)
            t_new = time.perf_counter() - t0
            t0 = time.perf_counter()
            old_rs = old.contact_regions(poly, g.points, MU)
            t_old = time.perf_counter() - t0
            pts, tri = trimesh.sample.sample_surface(poly.mesh, args.samples, seed=2)
            faces = poly.triangle_faces[tri]
            c = new_rs.contacts
            exact = fourth_contact_lifts(c.points, c.normals, pts, poly.normals[faces], MU)
            valid = exact.sum(axis=1) >= 2
            covered = [
                int(np.sum(valid & np.array([len(lift) >= 2 for lift in rs.lift_at(pts, faces)])))
                for rs in (new_rs, old_rs)
            ]
            print(
                f"{label:<14} {t_new * 1e3:7.1f}ms {t_old * 1e3:7.1f}ms {int(valid.sum()):>6} "
                f"{covered[0]:>6} {covered[1]:>6}"
            )


if __name__ == "__main__":
    main()
