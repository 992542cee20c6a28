"""The signed distances of :mod:`handgrasp.ik._surface`, compiled per point with numba.

Same candidates (the triangle whose centre is nearest gives the upper bound;
the triangles whose balls come within it are measured), same closest-point
regions and formulas, same pseudo-normal sign and winding-number fallback as
the NumPy reference, written as scalar loops: a fingertip centre against a
mesh of a thousand triangles costs microseconds instead of a few NumPy calls
on (points, triangles) arrays. Importing this module imports numba; the cache
is that of :mod:`handgrasp._fc3_jit`.
"""

from __future__ import annotations

import math

import numpy as np

from handgrasp._fc3_jit import _jit

# Region codes, as in handgrasp.ik._surface.
_VERTEX_A, _VERTEX_B, _VERTEX_C, _EDGE_AB, _EDGE_BC, _EDGE_CA, _FACE = range(7)


@_jit
def _ratio(num: float, den: float) -> float:
    return num / den if den > 0.0 else 0.0


@_jit
def _closest_point(tris: np.ndarray, t: int, px: float, py: float, pz: float, q: np.ndarray) -> int:
    """Closest point of triangle ``t`` to ``p`` into ``q`` (3,); returns its region."""
    ax, ay, az = tris[t, 0, 0], tris[t, 0, 1], tris[t, 0, 2]
    bx, by, bz = tris[t, 1, 0], tris[t, 1, 1], tris[t, 1, 2]
    cx, cy, cz = tris[t, 2, 0], tris[t, 2, 1], tris[t, 2, 2]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        q[0], q[1], q[2] = ax, ay, az
        return _VERTEX_A
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        q[0], q[1], q[2] = bx, by, bz
        return _VERTEX_B
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t_ = _ratio(d1, d1 - d3)
        q[0], q[1], q[2] = ax + t_ * abx, ay + t_ * aby, az + t_ * abz
        return _EDGE_AB
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        q[0], q[1], q[2] = cx, cy, cz
        return _VERTEX_C
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t_ = _ratio(d2, d2 - d6)
        q[0], q[1], q[2] = ax + t_ * acx, ay + t_ * acy, az + t_ * acz
        return _EDGE_CA
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        t_ = _ratio(d4 - d3, (d4 - d3) + (d5 - d6))
        q[0] = bx + t_ * (cx - bx)
        q[1] = by + t_ * (cy - by)
        q[2] = bz + t_ * (cz - bz)
        return _EDGE_BC
    total = va + vb + vc
    if not total > 0.0:  # no area: the nearest corner, the first among equal ones
        ap2 = apx * apx + apy * apy + apz * apz
        bp2 = bpx * bpx + bpy * bpy + bpz * bpz
        cp2 = cpx * cpx + cpy * cpy + cpz * cpz
        if ap2 <= bp2 and ap2 <= cp2:
            q[0], q[1], q[2] = ax, ay, az
            return _VERTEX_A
        if bp2 <= cp2:
            q[0], q[1], q[2] = bx, by, bz
            return _VERTEX_B
        q[0], q[1], q[2] = cx, cy, cz
        return _VERTEX_C
    denom = 1.0 / total
    v = vb * denom
    w = vc * denom
    q[0] = (ax + abx * v) + acx * w
    q[1] = (ay + aby * v) + acy * w
    q[2] = (az + abz * v) + acz * w
    return _FACE


@_jit
def _winding(tris: np.ndarray, px: float, py: float, pz: float) -> float:
    total = 0.0
    for t in range(tris.shape[0]):
        ax, ay, az = tris[t, 0, 0] - px, tris[t, 0, 1] - py, tris[t, 0, 2] - pz
        bx, by, bz = tris[t, 1, 0] - px, tris[t, 1, 1] - py, tris[t, 1, 2] - pz
        cx, cy, cz = tris[t, 2, 0] - px, tris[t, 2, 1] - py, tris[t, 2, 2] - pz
        la = math.sqrt(ax * ax + ay * ay + az * az)
        lb = math.sqrt(bx * bx + by * by + bz * bz)
        lc = math.sqrt(cx * cx + cy * cy + cz * cz)
        det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        den = (
            la * lb * lc
            + (ax * bx + ay * by + az * bz) * lc
            + (bx * cx + by * cy + bz * cz) * la
            + (cx * ax + cy * ay + cz * az) * lb
        )
        total += math.atan2(det, den)
    return total / (2.0 * math.pi)


@_jit
def signed_distances(
    pts: np.ndarray,
    tris: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    face_normals: np.ndarray,
    edge_normals: np.ndarray,
    corner_normals: np.ndarray,
    slack: float,
    ambiguous: float,
    dist: np.ndarray,
    closest: np.ndarray,
    direction: np.ndarray,
) -> None:
    """Fill ``dist`` (n,), ``closest`` (n, 3), ``direction`` (n, 3) for ``pts`` (n, 3)."""
    m = tris.shape[0]
    q = np.empty(3)
    for i in range(pts.shape[0]):
        px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
        nearest = math.inf
        first = 0
        for t in range(m):
            gx, gy, gz = px - centres[t, 0], py - centres[t, 1], pz - centres[t, 2]
            g2 = gx * gx + gy * gy + gz * gz
            if g2 < nearest:
                nearest, first = g2, t
        _closest_point(tris, first, px, py, pz, q)
        ex, ey, ez = px - q[0], py - q[1], pz - q[2]
        upper = math.sqrt(ex * ex + ey * ey + ez * ez)
        best = math.inf
        tri, region = 0, _FACE
        qx = qy = qz = 0.0
        for t in range(m):
            gx, gy, gz = px - centres[t, 0], py - centres[t, 1], pz - centres[t, 2]
            g2 = gx * gx + gy * gy + gz * gz
            reach = upper + radii[t] + slack
            if g2 <= reach * reach:
                code = _closest_point(tris, t, px, py, pz, q)
                ex, ey, ez = px - q[0], py - q[1], pz - q[2]
                d = math.sqrt(ex * ex + ey * ey + ez * ez)
                if d < best:
                    best, tri, region = d, t, code
                    qx, qy, qz = q[0], q[1], q[2]
        if region <= _VERTEX_C:
            nx = corner_normals[tri, region, 0]
            ny = corner_normals[tri, region, 1]
            nz = corner_normals[tri, region, 2]
        elif region <= _EDGE_CA:
            nx = edge_normals[tri, region - _EDGE_AB, 0]
            ny = edge_normals[tri, region - _EDGE_AB, 1]
            nz = edge_normals[tri, region - _EDGE_AB, 2]
        else:
            nx, ny, nz = face_normals[tri, 0], face_normals[tri, 1], face_normals[tri, 2]
        ex, ey, ez = px - qx, py - qy, pz - qz
        s = ex * nx + ey * ny + ez * nz
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        sign = 1.0 if s > 0.0 else -1.0
        if not abs(s) > ambiguous * (nn * best) and best > 0.0:
            sign = -1.0 if _winding(tris, px, py, pz) > 0.5 else 1.0
        closest[i, 0], closest[i, 1], closest[i, 2] = qx, qy, qz
        if best > 0.0:
            dist[i] = sign * best
            f = sign / best
            direction[i, 0], direction[i, 1], direction[i, 2] = f * ex, f * ey, f * ez
        else:
            dist[i] = 0.0
            div = nn if nn > 0.0 else 1.0
            direction[i, 0], direction[i, 1], direction[i, 2] = nx / div, ny / div, nz / div
