"""Multi-body meshes, as convex decompositions and CAD assemblies export them.

    python benchmarks/bench_multibody.py [--out DIR] [--skip-plan] [--top 8]

Builds hand-sized objects made of 2 to 20 closed bodies that touch or
overlap, writes each as one OBJ file (the bodies are separate objects of the
file, as an exporter writes them), and runs the command line on each exactly
as a user would: ``handgrasp regions FILE --auto`` and ``handgrasp plan FILE
--auto``. Prints per object the bodies, the faces of the merged solid, the
exit codes, the number of regions, the reachable grasps and the wall time.
Every object must succeed (exit 0 and regions found); the script exits 1
otherwise. When the optional ``vhacdx`` package is installed, two real V-HACD
convex decompositions (the built-in frame and a torus, 12 hulls each) are run too.

The builders are also used by ``tests/test_multibody.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh


def _box(extents, centre=(0.0, 0.0, 0.0), angle_z: float = 0.0) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=extents)
    if angle_z:
        m.apply_transform(trimesh.transformations.rotation_matrix(angle_z, [0, 0, 1]))
    m.apply_translation(centre)
    return m


def three_boxes() -> list[trimesh.Trimesh]:
    """The case of the issue, scaled 1.5: a box, a wider box overlapping it, a cube touching it."""
    s = 1.5
    return [
        _box(np.array([0.08, 0.06, 0.05]) * s),
        _box(np.array([0.06, 0.08, 0.04]) * s, np.array([0.03, 0, 0]) * s),
        _box(np.array([0.04, 0.04, 0.04]) * s, np.array([-0.06, 0, 0]) * s),
    ]


def stacked() -> list[trimesh.Trimesh]:
    """Two boxes of the same cross-section stacked: the shared wall's vertices coincide."""
    return [
        _box([0.12, 0.08, 0.045], [0, 0, -0.0225]),
        _box([0.12, 0.08, 0.045], [0, 0, 0.0225]),
    ]


def cross() -> list[trimesh.Trimesh]:
    """Two bars crossing (a plus sign), overlapping in the middle."""
    return [_box([0.16, 0.05, 0.05]), _box([0.05, 0.14, 0.05])]


def hexagon() -> list[trimesh.Trimesh]:
    """Three equal bars rotated by 60 degrees: a six-pointed star prism."""
    return [_box([0.14, 0.06, 0.07], angle_z=k * math.pi / 3) for k in range(3)]


def stepped() -> list[trimesh.Trimesh]:
    """Five slabs of decreasing size stacked with overlaps: a stepped pyramid."""
    return [
        _box([0.14 - 0.02 * k, 0.10 - 0.015 * k, 0.024], [0, 0, 0.018 * k - 0.036])
        for k in range(5)
    ]


def blob() -> list[trimesh.Trimesh]:
    """Twenty overlapping boxes (a seeded random convex-decomposition-like cluster)."""
    rng = np.random.default_rng(7)
    bodies = [_box([0.12, 0.08, 0.06])]
    while len(bodies) < 20:
        ext = rng.uniform(0.03, 0.06, size=3)
        centre = rng.uniform(-1.0, 1.0, size=3) * (np.array([0.06, 0.04, 0.03]) - ext / 3)
        bodies.append(_box(ext, centre, angle_z=float(rng.uniform(0.0, math.pi / 2))))
    return bodies


def _vhacd(mesh: trimesh.Trimesh, hulls: int) -> list[trimesh.Trimesh]:
    parts = trimesh.decomposition.convex_decomposition(mesh, maxConvexHulls=hulls)
    parts = parts if isinstance(parts, list) else [parts]
    return [trimesh.Trimesh(**p) if isinstance(p, dict) else p for p in parts]


def frame_vhacd() -> list[trimesh.Trimesh]:
    """A V-HACD convex decomposition (12 hulls) of the built-in frame x1.5 (needs vhacdx)."""
    from handgrasp import objects

    return _vhacd(objects.get("frame").mesh.copy().apply_scale(1.5), 12)


def torus_vhacd() -> list[trimesh.Trimesh]:
    """A V-HACD convex decomposition (12 hulls) of a 14 cm torus (needs vhacdx)."""
    return _vhacd(trimesh.creation.torus(0.05, 0.02, major_sections=16, minor_sections=8), 12)


#: name -> builder; each returns the closed bodies [m].
MESHES: dict[str, Callable[[], list[trimesh.Trimesh]]] = {
    "three_boxes": three_boxes,
    "stacked": stacked,
    "cross": cross,
    "hexagon": hexagon,
    "stepped": stepped,
    "blob20": blob,
}

#: Real convex decompositions, run when the optional vhacdx package is installed.
DECOMPOSITIONS: dict[str, Callable[[], list[trimesh.Trimesh]]] = {
    "frame_vhacd": frame_vhacd,
    "torus_vhacd": torus_vhacd,
}


def write_obj(bodies: list[trimesh.Trimesh], path: Path) -> Path:
    """Write the bodies as the separate objects of one OBJ file."""
    lines, base = [], 1
    for k, body in enumerate(bodies):
        lines.append(f"o body{k}\n")
        lines += [f"v {x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(body.vertices).tolist()]
        lines += [
            f"f {a + base} {b + base} {c + base}\n" for a, b, c in np.asarray(body.faces).tolist()
        ]
        base += len(body.vertices)
    path.write_text("".join(lines))
    return path


def run_cli(*argv: str) -> tuple[int, str, str, float]:
    """Run the command line in this process: exit code, stdout, stderr, seconds."""
    from handgrasp.cli import main

    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue(), time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="folder for the OBJ files and JSON (default: temporary)")
    parser.add_argument("--skip-plan", action="store_true", help="regions only (quick)")
    parser.add_argument("--top", default="8", help="plan --top (default 8)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.out or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        print(f"{'object':<12}{'bodies':>7}{'faces':>7}  {'regions':>14}  {'plan':>24}  merge note")
        failures = 0
        meshes = dict(MESHES)
        try:
            import vhacdx  # noqa: F401

            meshes.update(DECOMPOSITIONS)
        except ImportError:
            print("(vhacdx is not installed: the V-HACD decompositions are left out)")
        for name, build in meshes.items():
            bodies = build()
            path = write_obj(bodies, folder / f"{name}.obj")
            rj = folder / f"{name}.regions.json"
            code_r, _out, err_r, t_r = run_cli("regions", str(path), "--auto", "--json", str(rj))
            doc = json.loads(rj.read_text()) if code_r == 0 else {}
            n_regions = len(doc.get("regions", []))
            ok = code_r == 0 and n_regions > 0
            plan_txt = "skipped"
            if not args.skip_plan:
                pj = folder / f"{name}.plan.json"
                code_p, _o, err_p, t_p = run_cli(
                    "plan", str(path), "--auto", "--top", args.top, "--quiet", "--json", str(pj)
                )
                if code_p == 0:
                    ranking = json.loads(pj.read_text())["ranking"]
                    reached = sum(g["feasible"] for g in ranking)
                    plan_txt = f"exit 0, {reached}/{len(ranking)} reached, {t_p:.1f} s"
                else:
                    plan_txt = f"exit {code_p}: {err_p.strip()[:60]}"
                ok = ok and code_p == 0
            note = next((ln for ln in err_r.splitlines() if "merged" in ln), err_r.strip()[:60])
            faces = doc.get("object", {}).get("n_faces", "-")
            regions_txt = f"exit {code_r}, {n_regions} ({t_r:.1f} s)"
            print(
                f"{name:<12}{len(bodies):>7}{faces!s:>7}  {regions_txt:>14}  {plan_txt:>24}  {note}"
            )
            failures += not ok
    print("all succeeded" if not failures else f"{failures} object(s) failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
