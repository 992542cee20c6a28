"""The hand-first search's closest-point queries, compiled with numba.

:func:`pad_fit` is :func:`handgrasp.hand_grasps._pad_fit_points` for one set of
fingertips and :func:`nearest` is :meth:`handgrasp.polyhedron.Polyhedron.locate`'s
point and triangle, as scalar loops over the triangles: a triangle's bounding
box bounds its distance from below, and only the triangles whose bound (plus
the pad term) does not exceed the best value so far, plus a slack for rounding,
are measured. The closest point on a triangle is
``trimesh.triangles.closest_point``'s arithmetic step for step (the same
region tests in the same order, the same sums left to right, no fused
multiply-adds: numba does not contract without ``fastmath``), so the points,
distances and chosen triangles are those of the NumPy path bit for bit
(tested against it); the first triangle in mesh order wins among equal values.

Importing this module imports numba (an ImportError means: use the NumPy path).
Compiled code is cached as :mod:`handgrasp._fc3_jit` caches it. Division by
zero follows NumPy (an infinity or NaN, no exception), as the NumPy path does.
"""

from __future__ import annotations

import math

import numpy as np

from handgrasp._fc3_jit import jit_with

_jit = jit_with(error_model="numpy")


@_jit
def _closest(
    tris: np.ndarray, j: int, px: float, py: float, pz: float
) -> tuple[float, float, float]:
    """The point of triangle ``tris[j]`` closest to (px, py, pz), as trimesh computes it."""
    ax, ay, az = tris[j, 0, 0], tris[j, 0, 1], tris[j, 0, 2]
    bx, by, bz = tris[j, 1, 0], tris[j, 1, 1], tris[j, 1, 2]
    cx, cy, cz = tris[j, 2, 0], tris[j, 2, 1], tris[j, 2, 2]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    # trimesh: a collapsed edge AB (A == B) overrides the vertex-A region.
    if abx == 0.0 and aby == 0.0 and abz == 0.0:
        length2 = acx * acx + acy * acy + acz * acz
        factor = 0.0
        if length2 > 0.0:
            factor = (apx * acx + apy * acy + apz * acz) / length2
        factor = min(max(factor, 0.0), 1.0)
        return ax + factor * acx, ay + factor * acy, az + factor * acz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = (d1 * d4) - (d3 * d2)
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = (d5 * d2) - (d1 * d6)
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = (d3 * d6) - (d5 * d4)
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        d43 = d4 - d3
        w = d43 / (d43 + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@_jit
def _box_distance(
    low: np.ndarray, high: np.ndarray, j: int, px: float, py: float, pz: float
) -> float:
    """Distance from the point to triangle ``j``'s bounding box (rows ``low``, ``high`` (3, m))."""
    gx = max(max(low[0, j] - px, px - high[0, j]), 0.0)
    gy = max(max(low[1, j] - py, py - high[1, j]), 0.0)
    gz = max(max(low[2, j] - pz, pz - high[2, j]), 0.0)
    return math.sqrt(gx * gx + gy * gy + gz * gz)


@_jit
def _fit(
    tris: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    centres: np.ndarray,
    terms: np.ndarray,
    slack: float,
    closest: np.ndarray,
    picked: np.ndarray,
) -> None:
    """Per centre ``i``: the triangle of least distance plus ``terms[i, j]`` (``terms``
    of shape (1, 1): none), its closest point into ``closest[i]``, its index into
    ``picked[i]``.

    The triangle of least bound is measured first; then, in mesh order, every
    triangle whose bound is within ``slack`` of the best value so far.
    """
    m = tris.shape[0]
    with_terms = terms.shape[1] == m
    lower = np.empty(m)
    for i in range(centres.shape[0]):
        px, py, pz = centres[i, 0], centres[i, 1], centres[i, 2]
        first = 0
        for j in range(m):
            lower[j] = _box_distance(low, high, j, px, py, pz) + (
                terms[i, j] if with_terms else 0.0
            )
            if lower[j] < lower[first]:
                first = j
        qx, qy, qz = _closest(tris, first, px, py, pz)
        dx, dy, dz = qx - px, qy - py, qz - pz
        best = math.sqrt(dx * dx + dy * dy + dz * dz) + (terms[i, first] if with_terms else 0.0)
        pick, bx, by, bz = first, qx, qy, qz
        for j in range(m):
            if j == first or lower[j] > best + slack:
                continue
            qx, qy, qz = _closest(tris, j, px, py, pz)
            dx, dy, dz = qx - px, qy - py, qz - pz
            value = math.sqrt(dx * dx + dy * dy + dz * dz) + (terms[i, j] if with_terms else 0.0)
            # The first least value in mesh order (a NaN only while no number is known).
            if value < best or (value == best and j < pick) or (best != best and value == value):
                best, pick, bx, by, bz = value, j, qx, qy, qz
        closest[i, 0], closest[i, 1], closest[i, 2] = bx, by, bz
        picked[i] = pick


def pad_fit(
    tris: np.ndarray,
    boxes: tuple[np.ndarray, np.ndarray],
    centres: np.ndarray,
    terms: np.ndarray | None,
    slack: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per centre, the closest point and index of the triangle of least distance plus term.

    ``tris`` (m, 3, 3), ``boxes`` the triangles' lowest and highest coordinates
    as rows (3, m) each, ``centres`` (k, 3), ``terms`` (k, m) or None (the
    distance alone), ``slack`` the rounding allowed in the box bound [m].
    """
    k = len(centres)
    closest = np.empty((k, 3))
    picked = np.empty(k, dtype=np.intp)
    t = np.zeros((1, 1)) if terms is None else np.ascontiguousarray(terms, dtype=float)
    low, high = boxes
    _fit(
        np.ascontiguousarray(tris, dtype=float),
        np.ascontiguousarray(low, dtype=float),
        np.ascontiguousarray(high, dtype=float),
        np.ascontiguousarray(centres, dtype=float),
        t,
        float(slack),
        closest,
        picked,
    )
    return closest, picked
