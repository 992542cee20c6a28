"""Triples tested per second: the batched exact test against a per-grasp LP.

Both are measured in this run on the same random triples (contacts sampled on
the 60-face built-in object, seeded). The LP baseline is the usual linearised
test: primitive wrenches of 8-sided pyramids, feasibility of a strictly
positive combination summing to zero (scipy linprog, HiGHS), one grasp per call.
The exact test runs compiled (numba) and, for comparison, on its NumPy path.
Also measured: the margin of ONE triple through ``force_closure`` (median per
call), and the numba first-call cost in fresh processes: with an empty cache
folder (compile and write the cache) and again with it filled (load it).

    python benchmarks/bench_closure.py [--triples N] [--repeats R] [--no-compile]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import trimesh
from _first_call import first_call_costs
from scipy.optimize import linprog

from handgrasp import force_closure, force_closure_triples, objects
from handgrasp.closure import MARGIN_RESOLUTION, _triples

MU = 0.36


def lp_force_closure(points: np.ndarray, normals: np.ndarray, mu: float, m: int = 8) -> bool:
    centre = points.mean(axis=0)
    length = float(np.max(np.linalg.norm(points - centre, axis=1)))
    cols = []
    for p, n in zip(points, normals, strict=True):
        u = -n
        a = np.array([1.0, 0, 0]) if abs(u[0]) < 0.6 else np.array([0, 1.0, 0])
        t1 = np.cross(u, a)
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(u, t1)
        r = (p - centre) / length
        for k in range(m):
            th = 2 * math.pi * k / m
            f = u + mu * (math.cos(th) * t1 + math.sin(th) * t2)
            cols.append(np.concatenate([f, np.cross(r, f)]))
    w = np.array(cols).T
    res = linprog(np.zeros(w.shape[1]), A_eq=w, b_eq=np.zeros(6), bounds=[(1.0, None)] * w.shape[1])
    return res.status == 0


def sample_triples(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    poly = objects.get("pentakis60")
    pts, tri = trimesh.sample.sample_surface(poly.mesh, 3 * n, seed=seed)
    nrm = poly.normals[poly.triangle_faces[tri]]
    return np.asarray(pts).reshape(n, 3, 3), nrm.reshape(n, 3, 3)


def median_rate(fn, count: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return count / statistics.median(times)


def single_call_us(points: np.ndarray, normals: np.ndarray, calls: int = 2000) -> float:
    """Median time [us] of ``force_closure`` (verdict + margin) on one three-contact grasp."""
    force_closure(points[0], normals[0], MU)  # compile or load the kernel first
    times = []
    for i in range(calls):
        p, n = points[i % len(points)], normals[i % len(normals)]
        t0 = time.perf_counter()
        force_closure(p, n, MU)
        times.append(time.perf_counter() - t0)
    return 1e6 * statistics.median(times)


_FIRST_CALL = (
    "import time; t0 = time.perf_counter(); "
    "from handgrasp import force_closure; "
    "force_closure([[0.04, 0, 0], [-0.04, 0, 0], [0, 0.03, 0]], "
    "[[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]], 0.36); "
    "print(time.perf_counter() - t0)"
)


def run(
    n_triples: int = 20000, n_lp: int = 300, repeats: int = 5, compile_cost: bool = True
) -> list[tuple[str, float, float]]:
    pts, nrm = sample_triples(n_triples)
    alpha = math.atan(MU)
    lp_rate = median_rate(
        lambda: [lp_force_closure(pts[i], nrm[i], MU) for i in range(n_lp)],
        n_lp,
        max(3, repeats // 2),
    )
    verdict_rate = median_rate(
        lambda: force_closure_triples(pts, nrm, MU, margin=False), n_triples, repeats
    )
    margin_rate = median_rate(lambda: force_closure_triples(pts, nrm, MU), n_triples, repeats)
    n_np = min(n_triples, 5000)
    numpy_rate = median_rate(
        lambda: _triples(pts[:n_np], nrm[:n_np], alpha, True, MARGIN_RESOLUTION, jit=False),
        n_np,
        max(3, repeats // 2),
    )
    fc_share = float(np.mean(force_closure_triples(pts, nrm, MU, margin=False).is_force_closure))
    rows = [
        ("per-grasp LP (scipy linprog, 8-sided pyramids)", lp_rate, 1.0),
        ("batched exact, verdict only (compiled)", verdict_rate, verdict_rate / lp_rate),
        ("batched exact, verdict + margin (compiled)", margin_rate, margin_rate / lp_rate),
        ("batched exact, verdict + margin (NumPy path)", numpy_rate, numpy_rate / lp_rate),
    ]
    print(
        f"force closure of {n_triples} random triples on pentakis60 "
        f"(FC share {fc_share:.1%}), mu={MU}"
    )
    print(f"{'method':<50} {'triples/s':>12} {'x LP':>8}")
    for name, rate, ratio in rows:
        print(f"{name:<50} {rate:>12,.0f} {ratio:>8.1f}")
    single = single_call_us(pts[:200], nrm[:200])
    print(
        f"one triple, force_closure with margin: median {single:.1f} us per call "
        f"(the LP baseline: {1e6 / lp_rate:.0f} us)"
    )
    if compile_cost:
        cold, warm, numpy_only = first_call_costs(_FIRST_CALL)
        print(
            f"first call in a fresh process (import + one force_closure): "
            f"{cold:.2f} s compiling into an empty numba cache, {warm:.2f} s loading it, "
            f"{numpy_only:.2f} s on the NumPy path"
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--triples", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--no-compile", action="store_true", help="skip the fresh-process first-call timings"
    )
    args = parser.parse_args()
    run(args.triples, repeats=args.repeats, compile_cost=not args.no_compile)


if __name__ == "__main__":
    main()
