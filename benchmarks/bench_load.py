"""Loading real meshes: ``Polyhedron.from_file`` on CAD parts found and on generated meshes.

    python benchmarks/bench_load.py [--runs 3] [--baseline REV | --no-baseline]

CAD exports tessellate their cylinders, fillets and flat patches into quads
and fans, so many planar faces have several triangles; some are made of
several overlapping bodies, which load as their union. The meshes:

- found, not made, in example-robot-data (a dependency; in its own units,
  the wheel in millimetres, hence scale 0.001): Unitree Z1's ``z1_Link01``
  (56 264 triangles), the SO-101 arm's ``wrist_roll_pitch`` (53 994), the
  Centauro wheel ``mesh_wheel23`` (63 888, several bodies), the G1 elbow and
  the Laikago hip of the plan benchmark;
- generated: a torus of 40 000 triangles (20 000 planar quads) and an
  icosphere of 20 480 triangles (every face one triangle), both written as STL.

For each mesh, this checkout (in-process) and the baseline revision (a server
process, benchmarks/_baseline.py; default the commit this session started
from) load it alternately ``--runs`` times after one untimed load each (which
pays imports and first-use caches); the medians of wall and CPU time
(``time.process_time``) and the ratio baseline / this are printed, with the
face count of each code (they must agree).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_SERVING = "--serve" in sys.argv
if not _SERVING:  # the baseline server imports handgrasp from its own tree (PYTHONPATH)
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _baseline import Baseline, BaselineError  # noqa: E402

#: The commit this session started from.
DEFAULT_REV = "e1aab1d"

#: name -> (path under example-robot-data's robots/, scale to metres)
FOUND = {
    "z1_link01": ("z1_description/meshes/collision/z1_Link01.STL", 1.0),
    "so101_wrist": ("so_arm_description/meshes/so101/wrist_roll_pitch_so101_v2.stl", 1.0),
    "wheel": ("centauro_description/meshes/v2/mesh_wheel23.stl", 0.001),
    "elbow": ("g1_description/meshes/right_elbow_link.STL", 1.0),
    "hip": ("laikago_description/meshes/hip.obj", 1.0),
}
GENERATED = ("torus40k", "icosphere5")


def _robots() -> Path:
    import sysconfig

    return Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"


def write_generated(folder: str) -> dict[str, str]:
    """The generated meshes as STL files in ``folder``: name -> path."""
    import trimesh

    meshes = {
        "torus40k": trimesh.creation.torus(0.045, 0.018, major_sections=200, minor_sections=100),
        "icosphere5": trimesh.creation.icosphere(subdivisions=5, radius=0.06),
    }
    paths = {}
    for name, mesh in meshes.items():
        paths[name] = str(Path(folder) / f"{name}.stl")
        mesh.export(paths[name])
    return paths


def measure(path: str, scale: float, runs: int) -> dict[str, Any]:
    """``runs`` timed loads of ``path`` after an untimed one: wall and CPU times, faces."""
    import warnings

    from handgrasp.polyhedron import Polyhedron

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the size warning of a mesh in other units
        poly = Polyhedron.from_file(path, scale=scale)
        walls, cpus = [], []
        for _ in range(runs):
            t0, c0 = time.perf_counter(), time.process_time()
            poly = Polyhedron.from_file(path, scale=scale)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
    return {"wall": walls, "cpu": cpus, "faces": poly.n_faces, "triangles": len(poly.mesh.faces)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--objects", default=",".join([*FOUND, *GENERATED]))
    parser.add_argument("--baseline", default=DEFAULT_REV)
    parser.add_argument("--no-baseline", action="store_true")
    args = parser.parse_args()
    base = None if args.no_baseline else Baseline(__file__, args.baseline)
    print(f"Polyhedron.from_file, median of {args.runs} after one untimed load [s]")
    print(
        f"{'mesh':<13} {'triangles':>9} {'faces':>7} {'code':<9} {'wall':>7} {'cpu':>7}"
        f" {'x wall':>7} {'x cpu':>7}"
    )
    with tempfile.TemporaryDirectory(prefix="handgrasp-bench-load-") as tmp:
        generated = write_generated(tmp)
        try:
            for name in args.objects.split(","):
                if name in FOUND:
                    relative, scale = FOUND[name]
                    path = str(_robots() / relative)
                else:
                    path, scale = generated[name], 1.0
                now = measure(path, scale, args.runs)
                wall, cpu = statistics.median(now["wall"]), statistics.median(now["cpu"])
                print(
                    f"{name:<13} {now['triangles']:>9} {now['faces']:>7} {'this':<9}"
                    f" {wall:>7.2f} {cpu:>7.2f}",
                    flush=True,
                )
                if base is None:
                    continue
                try:
                    old = base.call("measure", path=path, scale=scale, runs=args.runs)
                except BaselineError as exc:
                    print(f"{'':<31}{args.baseline}: not measured ({exc})")
                    continue
                w0, c0 = statistics.median(old["wall"]), statistics.median(old["cpu"])
                print(
                    f"{'':<13} {old['triangles']:>9} {old['faces']:>7} {args.baseline:<9}"
                    f" {w0:>7.2f} {c0:>7.2f} {w0 / wall:>7.2f} {c0 / cpu:>7.2f}",
                    flush=True,
                )
        finally:
            if base is not None:
                base.close()


if __name__ == "__main__":
    if _SERVING:
        from _baseline import serve

        serve({"measure": measure})
    else:
        main()
