"""Triples tested per second: the batched exact test against a per-grasp LP.

Both are measured in this run on the same random triples (contacts sampled on
the 60-face built-in object, seeded). The LP baseline is the usual linearised
test: primitive wrenches of 8-sided pyramids, feasibility of a strictly
positive combination summing to zero (scipy linprog, HiGHS), one grasp per call.

    python benchmarks/bench_closure.py [--triples N] [--repeats R]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import trimesh
from scipy.optimize import linprog

from handgrasp import force_closure_triples, objects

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


def run(
    n_triples: int = 20000, n_lp: int = 300, repeats: int = 5
) -> list[tuple[str, float, float]]:
    pts, nrm = sample_triples(n_triples)
    lp_rate = median_rate(
        lambda: [lp_force_closure(pts[i], nrm[i], MU) for i in range(n_lp)],
        n_lp,
        max(3, repeats // 2),
    )
    verdict_rate = median_rate(
        lambda: force_closure_triples(pts, nrm, MU, margin=False), n_triples, repeats
    )
    margin_rate = median_rate(lambda: force_closure_triples(pts, nrm, MU), n_triples, repeats)
    fc_share = float(np.mean(force_closure_triples(pts, nrm, MU, margin=False).is_force_closure))
    rows = [
        ("per-grasp LP (scipy linprog, 8-sided pyramids)", lp_rate, 1.0),
        ("batched exact, verdict only", verdict_rate, verdict_rate / lp_rate),
        ("batched exact, verdict + margin", margin_rate, margin_rate / lp_rate),
    ]
    print(
        f"force closure of {n_triples} random triples on pentakis60 "
        f"(FC share {fc_share:.1%}), mu={MU}"
    )
    print(f"{'method':<50} {'triples/s':>12} {'x LP':>8}")
    for name, rate, ratio in rows:
        print(f"{name:<50} {rate:>12,.0f} {ratio:>8.1f}")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--triples", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    run(args.triples, repeats=args.repeats)


if __name__ == "__main__":
    main()
