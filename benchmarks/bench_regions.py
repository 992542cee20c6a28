"""Fourth-finger regions: construction time against brute force, and coverage.

    python benchmarks/bench_regions.py [--rounds R] [--runs N] [--grid MM] [--cpu]
                                       [--no-coverage] [--first-call]

Timing: all regions for the 60-face built-in object (and the box and the
frame) and a fixed initial FCG (found with seed 1), with and without the
completion, against one per-grasp LP force-closure test (8-edge inscribed
pyramids, scipy HiGHS) timed in the same rounds. Each of R rounds (default 9)
times 40 LP tests, then N calls (default 5) of each construction; the times
printed are the medians of all R x N calls (all LP tests), the ratio ``x LP``
the median over the rounds of each round's median over its LP median. A round
takes a fraction of a second, so its two sides see the machine in one state;
on a shared machine whose speed moves by tens of percent within minutes, the
ratio is then steadier than one of two blocks timed apart. A brute-force
map, run in the same process, lays a square grid of the given spacing on every
face and runs the exact batched force-closure test on the three triples of
every grid point; its time is reported as measured, and scaled by
(spacing / tolerance)^2 to the resolution of the regions' boundary bound (0.1 %
of the object size), where the two maps resolve region edges equally well.
With ``--cpu`` every time (the LP baseline too) is the process's CPU time
instead of wall time, which other processes on a shared machine disturb less.

With ``--first-call`` it also reports the numba first-call cost of the regions in
fresh processes (import, pentakis60, one initial grasp and all its regions): with
an empty kernel cache (the kernels compile and are written), with the cache
filled, and on the NumPy path.

Coverage: for two initial grasps per built-in object, the share of valid P4
(points where at least two of the three triples with P4 are FC), sampled
uniformly over the faces and checked exactly, that lie inside a region,
excluding the band of width 2 x tolerance along region boundaries.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import shapely
import trimesh

from handgrasp import objects
from handgrasp.closure import fourth_contact_lifts
from handgrasp.initial import find_initial_grasps
from handgrasp.regions import contact_regions

MU = 0.36
#: A fresh process's first regions: import, object, initial grasp, one construction.
_FIRST_CALL = (
    "import time; t0 = time.perf_counter(); import numpy as np; "
    "from handgrasp import objects; from handgrasp.initial import find_initial_grasps; "
    "from handgrasp.regions import contact_regions; poly = objects.get('pentakis60'); "
    "g = find_initial_grasps(poly, 0.36, np.random.default_rng(1), count=1, "
    "check_regions=False)[0]; contact_regions(poly, g, 0.36); "
    "print(time.perf_counter() - t0)"
)
#: The clock of every timing (``--cpu`` switches it to process time).
CLOCK = time.perf_counter


def exact_lifts(contacts, normals, points, point_normals):
    return fourth_contact_lifts(contacts, normals, points, point_normals, MU)


def face_grid(poly, spacing):
    pts, nrm = [], []
    for face in poly.faces:
        minx, miny, maxx, maxy = face.polygon.bounds
        u = np.arange(minx + spacing / 2, maxx, spacing)
        v = np.arange(miny + spacing / 2, maxy, spacing)
        uu, vv = np.meshgrid(u, v)
        uv = np.column_stack([uu.ravel(), vv.ravel()])
        uv = uv[shapely.contains_xy(face.polygon, uv[:, 0], uv[:, 1])]
        pts.append(face.from_plane(uv))
        nrm.append(np.broadcast_to(face.normal, (len(uv), 3)))
    return np.vstack(pts), np.vstack(nrm)


#: LP force-closure tests timed per round of :func:`timing`.
LP_PER_ROUND = 40


def lp_times(poly, grasp, repeats: int = LP_PER_ROUND) -> list[float]:
    """Times [s] of ``repeats`` per-grasp LP force-closure tests (8-edge pyramids)."""
    from bench_closure import lp_force_closure

    times = []
    for _ in range(repeats):
        t0 = CLOCK()
        lp_force_closure(grasp.points, grasp.normals, MU)
        times.append(CLOCK() - t0)
    return times


def timing(runs: int, grid_mm: float, rounds: int = 9) -> None:
    clock = "CPU time" if CLOCK is time.process_time else "wall time"
    print(
        f"regions, mu={MU}, median of {rounds} rounds x {runs} calls ({clock}); baseline: one "
        f"LP force-closure test ({LP_PER_ROUND} per round); x LP: median of the rounds' ratios"
    )
    print(
        f"{'object':<12} {'faces':>5} {'construction':<20} {'regions':>7} {'time':>9} "
        f"{'LP test':>9} {'x LP':>6}"
    )
    for name in ("pentakis60", "box", "frame"):
        poly = objects.get(name)
        grasp = find_initial_grasps(
            poly, MU, np.random.default_rng(1), count=1, check_regions=False
        )[0]
        contact_regions(poly, grasp, MU)  # warm caches (face arrays)
        lp_times(poly, grasp, 20)  # and the LP's
        lps: list[float] = []
        times: dict[bool, list[float]] = {True: [], False: []}
        ratios: dict[bool, list[float]] = {True: [], False: []}
        found: dict[bool, int] = {}
        for _ in range(rounds):
            lp_round = lp_times(poly, grasp)
            lps += lp_round
            for completion in (True, False):
                round_times = []
                for _ in range(runs):
                    t0 = CLOCK()
                    rs = contact_regions(poly, grasp, MU, completion=completion)
                    round_times.append(CLOCK() - t0)
                found[completion] = len(rs.regions)
                times[completion] += round_times
                ratios[completion].append(
                    statistics.median(round_times) / statistics.median(lp_round)
                )
        lp = statistics.median(lps)
        for completion in (True, False):
            t = statistics.median(times[completion])
            kind = "paper + completion" if completion else "paper only"
            print(
                f"{name:<12} {poly.n_faces:>5} {kind:<20} {found[completion]:>7} "
                f"{t * 1e3:7.2f} ms {lp * 1e3:6.2f} ms {statistics.median(ratios[completion]):6.2f}"
            )
    poly = objects.get("pentakis60")
    grasp = find_initial_grasps(poly, MU, np.random.default_rng(1), count=1, check_regions=False)[0]
    rs = contact_regions(poly, grasp, MU)
    tol = rs.tolerance
    spacing = grid_mm * 1e-3
    pts, nrm = face_grid(poly, spacing)
    t0 = CLOCK()
    exact_lifts(rs.contacts.points, rs.contacts.normals, pts, nrm)
    brute = CLOCK() - t0
    brute_equal = brute * (spacing / tol) ** 2
    print(
        f"\nbrute force on pentakis60: exact lift test on a {grid_mm:g} mm grid "
        f"({len(pts)} points) {brute * 1e3:.1f} ms; scaled to the tolerance grid "
        f"({tol * 1e3:.3f} mm) {brute_equal:.1f} s"
    )


def coverage(samples: int) -> None:
    print(f"\ncoverage of valid P4 ({samples} uniform surface samples per grasp, band excluded)")
    print(f"{'object':<12} {'grasp':>5} {'valid':>6} {'paper':>8} {'+completion':>12} {'time':>9}")
    for name in objects.names():
        poly = objects.get(name)
        for k, g in enumerate(
            find_initial_grasps(poly, MU, np.random.default_rng(1), count=2, check_regions=False)
        ):
            full = contact_regions(poly, g.points, MU)
            paper = contact_regions(poly, g.points, MU, completion=False)
            pts, tri = trimesh.sample.sample_surface(poly.mesh, samples, seed=2)
            faces = poly.triangle_faces[tri]
            nrm = poly.normals[faces]
            valid = (
                exact_lifts(full.contacts.points, full.contacts.normals, pts, nrm).sum(axis=1) >= 2
            )
            shares = []
            for rs in (paper, full):
                covered = np.array([len(lift) >= 2 for lift in rs.lift_at(pts, faces)])
                band = np.zeros(len(pts), dtype=bool)
                for i in np.flatnonzero(valid & ~covered):
                    uv = poly.faces[faces[i]].to_plane(pts[i])[0]
                    band[i] = any(
                        r.face == faces[i]
                        and r.polygon.distance(shapely.Point(uv)) <= 2 * rs.tolerance
                        for r in rs.regions
                    )
                counted = valid & ~band
                shares.append((covered & counted).sum() / max(counted.sum(), 1))
            print(
                f"{name:<12} {k:>5} {int(valid.sum()):>6} {shares[0]:>8.1%} {shares[1]:>12.1%} "
                f"{full.seconds * 1e3:>7.0f} ms"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[1])
    parser.add_argument("--rounds", type=int, default=9, help="rounds of LP tests and calls")
    parser.add_argument("--runs", type=int, default=5, help="calls of each construction per round")
    parser.add_argument("--grid", type=float, default=0.5, help="brute-force grid spacing [mm]")
    parser.add_argument("--samples", type=int, default=10000)
    parser.add_argument("--no-coverage", action="store_true")
    parser.add_argument("--cpu", action="store_true", help="time CPU instead of wall time")
    parser.add_argument(
        "--first-call", action="store_true", help="also time the first call in fresh processes"
    )
    args = parser.parse_args()
    if args.cpu:
        global CLOCK
        CLOCK = time.process_time
    if args.rounds < 1 or args.runs < 1:
        parser.error("--rounds and --runs must be at least 1")
    timing(args.runs, args.grid, args.rounds)
    if args.first_call:
        from _first_call import first_call_costs

        cold, warm, numpy_only = first_call_costs(_FIRST_CALL)
        print(
            f"\nfirst regions in a fresh process (import, pentakis60, its initial grasp, all "
            f"regions): {cold:.2f} s compiling into an empty numba cache, {warm:.2f} s "
            f"loading it, {numpy_only:.2f} s on the NumPy path"
        )
    if not args.no_coverage:
        coverage(args.samples)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
