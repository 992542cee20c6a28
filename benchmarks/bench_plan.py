"""``plan`` per stage on built-in and generated meshes, this code against a baseline commit.

Objects: built-ins at hand-sized scales, and five generated meshes of about
12 cm (the sizes a new user tries; generated the same way in both processes):

- ``scan``: a smooth "scanned" pebble, an icosphere (3 subdivisions, 1 280
  triangles) deformed by low-frequency radial waves;
- ``pieces``: a multi-piece decomposition, 12 overlapping convex pieces along
  a bent bar, merged into one solid (manifold3d through trimesh);
- ``torus``: a ring, 10 cm across, 3.2 cm thick;
- ``capsule``: 11 cm long, 5.6 cm across;
- ``mug``: a cup (outer 8 cm, wall 6 mm, 9 cm tall) with a box handle, non-convex.

and two CAD meshes found, not made, in example-robot-data (a dependency), in
their own units (metres):

- ``elbow``: the Unitree G1's right elbow link (``right_elbow_link.STL``,
  1 774 triangles, 13 x 6.6 x 7.5 cm, non-convex);
- ``hip``: the Laikago's hip (``hip.obj``, 800 triangles that share no
  vertices in the file, one closed non-convex solid once they are merged,
  9.8 x 8 x 8.2 cm).

For each object, ``plan`` of this checkout (in-process) and of the baseline
revision (``--baseline``, default the commit before issue 11; a server
process, benchmarks/_baseline.py) run alternately ``--runs`` times after one
untimed run each. Prints per object and code the median time of each stage
(initial grasp, regions, selection, IK, ranking), the median total, the grasps
the hand reaches out of the ranking's length, the distinct reached grasps among
the first 8 (same finger assignment and every contact within 5 mm counts as
the same grasp, tested here for both codes alike), how many (P4 face,
assignment, lift set) groups those 8 span and the median CPU time of the
process (``time.process_time``: the whole plan only with ``--workers 1``),
then the ratio of the totals.

``--failure`` measures the failure path instead: ``pentakis60`` x1.5 (the
hand reaches nothing) against ``box`` x1.5, alternately, in-process (``plan``,
the default top) and through the CLI (``handgrasp plan MESH --scale S --auto
--quiet``, a fresh process each time, as a user runs it), for this code and the
baseline, and prints the medians and the ratio failure / box.

``--holds`` probes whether the hand can hold an object at all (why a plan finds
few or no held grasps there): many more triples and every finger pair, and the
hand-first search's configurations (:func:`holds_probe`).

Usage: python benchmarks/bench_plan.py [--runs 3] [--top 32] [--workers 2]
       [--objects box:1.5,pentakis60:1.5,scan,torus] [--baseline REV | --no-baseline]
       python benchmarks/bench_plan.py --failure [--runs 5]
       python benchmarks/bench_plan.py --holds pieces,scan [--seed 0]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

_SERVING = "--serve" in sys.argv
if not _SERVING:  # the baseline server imports handgrasp from its own tree (PYTHONPATH)
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

if TYPE_CHECKING:
    from _baseline import Baseline

STAGES = ("initial", "regions", "selection", "ik", "ranking")
BUILTINS = (
    "box:1.5,box:2.0,prism:2.0,frustum14:1.5,frustum14:2.0,pentakis60:1.5,"
    "pentakis60:2.0,pentakis60:2.5,l_block:2.0,frame:1.5"
)
GENERATED = "scan,pieces,torus,capsule,mug"
#: Meshes found, not made: CAD parts of example-robot-data's robots.
FOUND = "elbow,hip"
#: Same grasp for the "distinct" count: same assignment, every contact within this [m].
SAME_M = 0.005


def _scan() -> Any:
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v = np.asarray(m.vertices)
    th, ph = np.arccos(np.clip(v[:, 2], -1, 1)), np.arctan2(v[:, 1], v[:, 0])
    r = 1.0 + 0.12 * np.sin(2 * th) * np.cos(3 * ph) + 0.08 * np.cos(3 * th + 0.5)
    v = v * r[:, None] * np.array([0.06, 0.045, 0.04])
    return trimesh.Trimesh(v, m.faces, process=True)


def _pieces() -> Any:
    import trimesh

    rng = np.random.default_rng(11)
    parts = []
    for k in range(12):
        t = k / 11.0
        centre = np.array([0.11 * (t - 0.5), 0.03 * np.sin(3.0 * t), 0.0])
        pts = centre + rng.normal(size=(40, 3)) * np.array([0.012, 0.014, 0.016])
        parts.append(trimesh.convex.convex_hull(pts))
    return trimesh.boolean.union(parts)


def _torus() -> Any:
    import trimesh

    return trimesh.creation.torus(0.034, 0.016, major_sections=48, minor_sections=16)


def _capsule() -> Any:
    import trimesh

    return trimesh.creation.capsule(height=0.054, radius=0.028, count=[24, 24])


def _mug() -> Any:
    import trimesh

    outer = trimesh.creation.cylinder(radius=0.04, height=0.09, sections=48)
    inner = trimesh.creation.cylinder(radius=0.034, height=0.09, sections=48)
    inner.apply_translation([0, 0, 0.006])
    cup = trimesh.boolean.difference([outer, inner])
    handle = trimesh.creation.box([0.035, 0.012, 0.06])
    hole = trimesh.creation.box([0.02, 0.03, 0.04])
    handle.apply_translation([0.052, 0, 0])
    hole.apply_translation([0.055, 0, 0])
    return trimesh.boolean.difference([trimesh.boolean.union([cup, handle]), hole])


def _found(relative: str) -> Any:
    """A mesh of example-robot-data (a dependency), found from the interpreter's
    site-packages so that the baseline's process finds the same file."""
    import sysconfig

    import trimesh

    root = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots"
    return trimesh.load(root / relative, force="mesh")


def _elbow() -> Any:
    return _found("g1_description/meshes/right_elbow_link.STL")


def _hip() -> Any:
    return _found("laikago_description/meshes/hip.obj")


MESHES = {
    "scan": _scan,
    "pieces": _pieces,
    "torus": _torus,
    "capsule": _capsule,
    "mug": _mug,
    "elbow": _elbow,
    "hip": _hip,
}
_POLY: dict[str, Any] = {}


def _object(spec: str) -> Any:
    from handgrasp import objects
    from handgrasp.polyhedron import Polyhedron

    if spec not in _POLY:
        if spec in MESHES:
            _POLY[spec] = Polyhedron.from_trimesh(MESHES[spec](), source=spec)
        else:
            name, scale = spec.split(":")
            base = objects.get(name)
            _POLY[spec] = Polyhedron.from_trimesh(base.mesh, scale=float(scale), source=name)
    return _POLY[spec]


def _distinct(grasps: list[Any], faces: list[int]) -> tuple[int, int]:
    """Distinct reached grasps among the first 8, and their (face, assignment, lift) groups."""
    kept: list[Any] = []
    groups = set()
    for g, face in list(zip(grasps, faces, strict=True))[:8]:
        if not g.feasible:
            continue
        same = any(
            dict(g.ik.assignment) == dict(h.ik.assignment)
            and float(np.linalg.norm(g.contacts - h.contacts, axis=1).max()) <= SAME_M
            for h in kept
        )
        if not same:
            kept.append(g)
            groups.add((face, tuple(sorted(g.ik.assignment.items())), tuple(g.lift)))
    return len(kept), len(groups)


def measure(spec: str, top: int, workers: int) -> dict[str, Any]:
    """One timed ``plan`` on an object: stage times, total, reached, distinct, note."""
    from handgrasp.hands import load_hand
    from handgrasp.ranking import plan

    hand = _POLY.setdefault("_hand", load_hand("allegro_right"))
    poly = _object(spec)
    t0, c0 = time.perf_counter(), time.process_time()
    result = plan(poly, hand, 0.36, top=top, rng=np.random.default_rng(0), workers=workers)
    total, cpu = time.perf_counter() - t0, time.process_time() - c0
    faces = [result.candidates[g.candidate].face for g in result.grasps]
    distinct, groups = _distinct(list(result.grasps), faces)
    return {
        "timings": {k: float(v) for k, v in result.timings.items()},
        "total": total,
        "cpu": cpu,
        "reached": len(result.feasible),
        "ranked": len(result.grasps),
        "distinct": distinct,
        "groups": groups,
        "faces": poly.n_faces,
        "note": result.note,
        "source": result.initial_source,
    }


def _line(label: str, code: str, runs: list[dict[str, Any]]) -> float:
    med = [statistics.median(r["timings"].get(s, 0.0) for r in runs) for s in STAGES]
    total = statistics.median(r["total"] for r in runs)
    # CPU of this process: the whole plan with --workers 1 (less sensitive to other
    # jobs on a shared machine than wall time); "-" from a baseline without it.
    cpus = [r["cpu"] for r in runs if "cpu" in r]
    cpu = f"{statistics.median(cpus):>8.2f}" if len(cpus) == len(runs) else f"{'-':>8}"
    last = runs[-1]
    reached = f"{last['reached']}/{last['ranked']}"
    distinct = f"{last['distinct']} ({last['groups']})"
    print(
        f"{label:<16}{code:<10}"
        + "".join(f"{m:>10.2f}" for m in med)
        + f"{total:>9.2f}{reached:>9}{distinct:>12}{cpu}",
        flush=True,
    )
    return total


def _cli_seconds(spec: str, pythonpath: str | None) -> float:
    """Wall time of ``handgrasp plan`` on a built-in object in a fresh process."""
    import os
    import subprocess

    name, scale = spec.split(":")
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    code = "import sys; from handgrasp.cli import main; sys.exit(main())"
    argv = [sys.executable, "-c", code, "plan", name, "--scale", scale, "--auto", "--quiet"]
    t0 = time.perf_counter()
    subprocess.run(argv, env=env, check=True, capture_output=True, cwd=pythonpath)
    return time.perf_counter() - t0


def failure_path(runs: int, top: int, workers: int, base: Baseline | None) -> None:
    """The failure path (pentakis60 x1.5) against the box x1.5, in-process and by CLI."""
    specs = ("box:1.5", "pentakis60:1.5")
    codes = ["this"] + (["baseline"] if base is not None else [])
    inproc: dict[tuple[str, str], list[float]] = {(c, s): [] for c in codes for s in specs}
    cli: dict[tuple[str, str], list[float]] = {(c, s): [] for c in codes for s in specs}
    notes: dict[str, str] = {}
    for spec in specs:  # untimed: caches
        measure(spec, top, workers)
        if base is not None:
            base.call("measure", spec=spec, top=top, workers=workers)
    for _ in range(runs):
        for spec in specs:
            out = measure(spec, top, workers)
            inproc[("this", spec)].append(out["total"])
            notes[spec] = out["note"]
            cli[("this", spec)].append(_cli_seconds(spec, None))
            if base is not None:
                inproc[("baseline", spec)].append(
                    base.call("measure", spec=spec, top=top, workers=workers)["total"]
                )
                cli[("baseline", spec)].append(_cli_seconds(spec, base.path))
    print(f"failure path, median of {runs} [s]: box x1.5, pentakis60 x1.5, ratio")
    for code in codes:
        for what, table in (("in-process", inproc), ("CLI", cli)):
            box = statistics.median(table[(code, specs[0])])
            bad = statistics.median(table[(code, specs[1])])
            print(f"{code:<10}{what:<12}{box:>8.2f}{bad:>8.2f}{bad / box:>8.2f}x", flush=True)
    print(f"note (this code): {notes[specs[1]]}")


#: ``--holds``: surface triples sampled (10x what the planner samples) and the most tried.
HOLD_SAMPLES = 40000
HOLD_TRIPLES = 48
#: ``--holds``: IK starts per finger pair (the planner uses 2, and stops a triple early).
HOLD_STARTS = 6


#: ``--holds``: points sampled on each convex piece of the collision model.
PIECE_SAMPLES = 400


def _touch_line(poly: Any, radius: float) -> None:
    """Where a fingertip can rest on the surface (the IK measures fingertips against the
    mesh), and how far the decomposition (what the IK measures the other links against)
    bulges out of the surface."""
    import trimesh

    from handgrasp.hand_grasps import touchable_triangles
    from handgrasp.ik.collision import object_geometry
    from handgrasp.ik.tolerances import IKTolerances

    depth = IKTolerances().penetration_m
    touch = touchable_triangles(poly, radius, depth)
    area = np.asarray(poly.mesh.area_faces)
    share = float(area[touch].sum() / area.sum())
    geo = object_geometry(poly.mesh)
    out = []
    for k, points in enumerate(geo.vertices):
        hull = trimesh.convex.convex_hull(points)
        pts, _ = trimesh.sample.sample_surface(hull, PIECE_SAMPLES, seed=k)
        out.append(-float(np.min(trimesh.proximity.signed_distance(poly.mesh, pts))))
    bulge = np.maximum(np.array(out), 0.0) * 1e3
    print(f"  touchable by a {radius * 1e3:.0f} mm fingertip (no deeper than {depth * 1e3:g} mm "
          f"into the mesh, as the IK measures tips): {int(touch.sum())} of {len(touch)} triangles, "
          f"{100 * share:.0f} % of the area; {len(geo.pieces)} pieces, lying up to "
          f"{bulge.max():.1f} mm (median piece {np.median(bulge):.1f} mm) outside the "
          "surface")  # fmt: skip


def holds_probe(spec: str, seed: int) -> None:
    """Whether the hand can hold ``spec`` at all: every finger pair on many triples.

    The planner's three-finger hold tries the ``TRIPLE_POOL`` best triples of
    4 000 sampled ones, at most 4 finger pairs each with 2 IK starts, and drops
    a triple whose 2 best-fitting pairs fail. This probe samples 10x as many
    triples and solves the first ``HOLD_TRIPLES`` of them with every finger
    pair of ``TRIPLE_FINGER_PAIRS`` and ``HOLD_STARTS`` starts, with the IK's
    default tolerances and collisions. It prints per triple whether each
    contact leaves room for a fingertip sphere (the surface's distance from
    the sphere centre ``P + r n``, negative when the centre is inside; less than
    ``r`` means the sphere on that contact enters the object), the pairs that hold
    it, and the deepest hand-object penetration of the pairs that fail. Before
    them, the share of the surface a fingertip can rest on as the IK measures
    it (:func:`~handgrasp.hand_grasps.touchable_triangles`: tips against the
    mesh) and how far the convex pieces the other links are measured against
    lie outside the mesh. Then
    the hand-first search with its defaults: palm placements slid, four-finger
    configurations the IK accepts, initial grasps found.
    """
    from collections import Counter

    from handgrasp import hand_grasps as hg
    from handgrasp.hands import load_hand
    from handgrasp.ik.pinocchio_backend import GraspTargets, solve_pinocchio
    from handgrasp.ik.tolerances import IKTolerances
    from handgrasp.regions import initial_contacts

    hand = load_hand("allegro_right")
    poly = _object(spec)
    gen = np.random.default_rng(seed)
    r = hand.tip_radius
    triples = hg.find_hand_initial_grasps(
        poly, 0.36, hand, gen, count=10 * HOLD_TRIPLES, samples=HOLD_SAMPLES, with_faces=True
    )
    ext = np.ptp(poly.mesh.vertices, axis=0) * 1e3
    print(f"{spec}: {poly.n_faces} faces, {ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f} mm; "
          f"{len(triples)} triples of {HOLD_SAMPLES} samples, the first {HOLD_TRIPLES} solved "
          f"with {len(hg.TRIPLE_FINGER_PAIRS)} finger pairs x {HOLD_STARTS} starts")  # fmt: skip
    _touch_line(poly, r)
    held = clear = 0
    links: Counter[str] = Counter()
    for t in triples[:HOLD_TRIPLES]:
        snapped = initial_contacts(poly, t)
        order = hg._thumb_first(snapped.normals)
        pts, nrm = snapped.points[order], snapped.normals[order]
        centres = pts + r * nrm  # negative room: the sphere's centre is inside the object
        inside = np.where(poly.mesh.contains(centres), -1.0, 1.0)
        room = inside * np.asarray(poly.locate(centres)[2]) * 1e3
        clear += bool(room.min() >= r * 1e3 - 1e-6)
        ok, deepest = [], 0.0
        for a, b in hg.TRIPLE_FINGER_PAIRS:
            targets = GraspTargets.build(hand, pts, nrm, 0.36, {"thumb": 0, a: 1, b: 2})
            res = solve_pinocchio(
                hand, targets, obstacle=poly.mesh, tolerances=IKTolerances(), rng=gen,
                max_starts=HOLD_STARTS,
            )  # fmt: skip
            if res.feasible:
                ok.append(f"{a}/{b}")
                continue
            depth = -float(res.min_distance_mm) if np.isfinite(res.min_distance_mm) else 0.0
            deepest = max(deepest, depth)
            pen = [x.split()[1] for x in res.reasons if x.startswith("penetration:")]
            links.update({"tip" if p.endswith("_tip") else "palm" if "palm" in p else "link"
                          for p in pen})  # fmt: skip
        held += bool(ok)
        print(
            f"  margin {t.margin:.3f}  room for the tips [mm] {np.round(room, 1)}  "
            f"held by {ok or 'no pair'}" + ("" if ok else f", deepest {deepest:.1f} mm")
        )
    print(f"  held {held} of {min(len(triples), HOLD_TRIPLES)}; every tip clear on {clear}; "
          f"failed pairs penetrating with (tip sphere / finger link / palm): "
          f"{links['tip']} / {links['link']} / {links['palm']}")  # fmt: skip
    slid: list[bool] = []
    real = hg._slide_to_surface

    def counted(*args: Any, **kw: Any) -> Any:
        out = real(*args, **kw)
        slid.append(out is not None)
        return out

    hg._slide_to_surface = counted  # type: ignore[assignment]
    precheck, screen = hg.SLIDE_PRECHECK, hg.SLIDE_SCREEN
    # Every placement slid and every slide descends: count the configurations the IK accepts.
    hg.SLIDE_PRECHECK = hg.SLIDE_SCREEN = False
    try:
        found = hg.sample_hand_grasps(poly, 0.36, hand, np.random.default_rng(seed), count=3)
    finally:
        hg._slide_to_surface = real  # type: ignore[assignment]
        hg.SLIDE_PRECHECK, hg.SLIDE_SCREEN = precheck, screen
    print(
        f"  hand-first: {len(slid)} placements slid, {sum(slid)} configurations accepted "
        f"(at {[i for i, x in enumerate(slid) if x]}), {len(found)} initial grasps"
    )


def main() -> None:
    from _baseline import DEFAULT_REV, Baseline

    from handgrasp.ranking import DEFAULT_TOP, default_workers

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--top", type=int, default=DEFAULT_TOP)
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument("--objects", default=f"{BUILTINS},{GENERATED},{FOUND}")
    parser.add_argument("--baseline", default=DEFAULT_REV)
    parser.add_argument("--no-baseline", action="store_true")
    parser.add_argument("--notes", action="store_true", help="print this code's plan notes")
    parser.add_argument("--failure", action="store_true", help="the failure path only")
    parser.add_argument("--holds", help="objects: can the hand hold them at all (a probe)")
    parser.add_argument("--seed", type=int, default=0, help="--holds: the probe's seed")
    args = parser.parse_args()
    if args.holds:
        for spec in args.holds.split(","):
            holds_probe(spec, args.seed)
        return
    base = None if args.no_baseline else Baseline(__file__, args.baseline)
    if args.failure:
        try:
            failure_path(args.runs, args.top, args.workers, base)
        finally:
            if base is not None:
                base.close()
        return
    print(f"top {args.top}, workers {args.workers}, runs {args.runs} (median times [s])")
    print(
        f"{'object':<16}{'code':<10}"
        + "".join(f"{s:>10}" for s in STAGES)
        + f"{'total':>9}{'reached':>9}{'distinct8':>12}{'cpu':>8}"
    )
    try:
        for spec in args.objects.split(","):
            label = f"{spec} ({_object(spec).n_faces}f)"
            kw = {"spec": spec, "top": args.top, "workers": args.workers}
            # One untimed run each: builds the cached hand models, tables, decompositions.
            measure(**kw)
            if base is not None:
                base.call("measure", **kw)
            mine: list[dict[str, Any]] = []
            theirs: list[dict[str, Any]] = []
            for _ in range(args.runs):
                mine.append(measure(**kw))
                if base is not None:
                    theirs.append(base.call("measure", **kw))
            now = _line(label, "this", mine)
            if base is not None:
                old = _line("", "baseline", theirs)
                print(f"{'':<16}{'ratio':<10}total baseline/this {old / now:.2f}x", flush=True)
            if args.notes:
                other = theirs[-1]["source"] if theirs else "-"
                print(f"{'':<16}initial grasp: this {mine[-1]['source']}, baseline {other}")
            if args.notes and mine[-1]["note"]:
                print(f"{'':<16}note: {mine[-1]['note']}", flush=True)
    finally:
        if base is not None:
            base.close()


if __name__ == "__main__":
    if _SERVING:
        from _baseline import serve

        serve({"measure": measure})
    else:
        main()
