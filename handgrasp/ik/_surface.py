"""Exact signed distances of points to a closed triangle mesh (the fingertip spheres' test).

The IK's collision model of a non-convex object is a set of convex pieces
(:mod:`handgrasp.ik.collision`), which may lie millimetres outside the
surface; a fingertip sphere resting on a true contact point is then "inside" a
piece. The fingertip spheres are measured against the mesh itself instead: a
sphere of radius ``r`` centred at ``p`` enters the solid exactly when the
signed distance ``s(p)`` of its centre to the surface (positive outside) is
below ``r``, and ``s(p) - r`` is its signed distance (negative: penetration).

Distance. The closest surface point is that of the nearest triangle. Each
triangle lies in a ball (its vertices' centroid, the largest vertex distance
from it); the exact distance to the triangle whose centre is nearest ``p``
bounds the answer from above, and only the triangles whose ball comes within
that bound (plus a rounding slack) are measured (closest point on a triangle by
its Voronoi regions: vertex, edge or face; Ericson, *Real-Time Collision
Detection*, 5.1.5). The nearest of those is the answer, the lowest triangle
index among equal distances.

Sign. For a closed, consistently oriented mesh, ``p`` is outside exactly when
``(p - q) . N > 0``, ``q`` its closest surface point and ``N`` the
pseudo-normal of the feature ``q`` lies on: the face normal inside a face,
the sum of the two face normals on an edge, the angle-weighted sum of the
incident face normals at a vertex (Baerentzen and Aanaes, IEEE TVCG 11(3),
2005). Where that product is within :data:`AMBIGUOUS` of zero relative to
``|p - q|`` (rounding at a feature boundary, a degenerate triangle), the
generalised winding number (the solid angles of all triangles seen from
``p``, over 4 pi) decides: inside above one half.

:func:`signed_distances` is the NumPy reference; :mod:`handgrasp.ik._surface_jit`
compiles the same arithmetic per point with numba (same candidates, same
formulas, the same answer up to rounding).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import trimesh

from handgrasp._fc3 import compiled

__all__ = ["AMBIGUOUS", "Surface", "signed_distances", "sphere_distances", "surface_of"]

#: The sign test ``(p - q) . N`` counts as undecided below this times ``|p - q| |N|``;
#: the winding number then decides.
AMBIGUOUS = 1e-6
#: Points whose candidate pairs are measured at once (NumPy path; memory).
_POINT_BLOCK = 256

# Region codes of a closest point on a triangle (a, b, c): its vertices, its
# edges ab, bc, ca, its face.
VERTEX_A, VERTEX_B, VERTEX_C, EDGE_AB, EDGE_BC, EDGE_CA, FACE = range(7)


class Surface(NamedTuple):
    """A closed mesh's triangles with their bounding balls and pseudo-normals (read-only).

    Attributes
    ----------
    triangles : np.ndarray, shape (m, 3, 3)
        Corners a, b, c of each triangle, outward winding [m].
    centres : np.ndarray, shape (m, 3)
        Centroid of each triangle's corners [m].
    radii : np.ndarray, shape (m,)
        Largest corner distance from the centroid [m].
    face_normals : np.ndarray, shape (m, 3)
        Outward unit normals (zero for a triangle of zero area).
    edge_normals : np.ndarray, shape (m, 3, 3)
        Pseudo-normals of the edges ab, bc, ca: the sum of the unit normals of
        the two triangles sharing the edge.
    corner_normals : np.ndarray, shape (m, 3, 3)
        Pseudo-normals of the corners a, b, c: the angle-weighted sum of the
        unit normals of the triangles at that vertex.
    slack : float
        Rounding slack [m] of the candidate test (relative to the mesh's size).
    """

    triangles: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    face_normals: np.ndarray
    edge_normals: np.ndarray
    corner_normals: np.ndarray
    slack: float


def surface_of(mesh: trimesh.Trimesh) -> Surface | None:
    """The :class:`Surface` of a watertight mesh, or None when its winding is inconsistent.

    The triangles are wound outward (flipped when the mesh's volume is
    negative). A mesh with an edge not shared by exactly two triangles, or
    an inconsistent winding, has no pseudo-normals: None.
    """
    faces = np.asarray(mesh.faces, dtype=np.int64)
    verts = np.asarray(mesh.vertices, dtype=float)
    if len(faces) == 0 or not mesh.is_winding_consistent:
        return None
    tris = verts[faces]
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    if float(np.einsum("ij,ij->", cross, tris[:, 0])) < 0.0:  # six times the signed volume
        faces = faces[:, ::-1].copy()
        tris = verts[faces]
        cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    unit = np.zeros_like(cross)
    solid = norm > 0.0
    unit[solid] = cross[solid] / norm[solid, None]
    # Edge pseudo-normals: the two triangles on each (undirected) edge.
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = np.sort(directed, axis=1)
    _u, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    if not np.all(counts == 2):
        return None
    inverse = inverse.reshape(-1)
    edge_sum = np.zeros((len(counts), 3))
    np.add.at(edge_sum, inverse, np.repeat(unit, 3, axis=0))
    edge_normals = edge_sum[inverse].reshape(-1, 3, 3)
    # Vertex pseudo-normals: each triangle's unit normal weighted by its angle there.
    vertex_sum = np.zeros((len(verts), 3))
    for k in range(3):
        u = tris[:, (k + 1) % 3] - tris[:, k]
        v = tris[:, (k + 2) % 3] - tris[:, k]
        lu, lv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
        ok = (lu > 0.0) & (lv > 0.0)
        cos = np.ones(len(tris))
        cos[ok] = np.einsum("ij,ij->i", u[ok], v[ok]) / (lu[ok] * lv[ok])
        angle = np.arccos(np.clip(cos, -1.0, 1.0))
        np.add.at(vertex_sum, faces[:, k], angle[:, None] * unit)
    corner_normals = vertex_sum[faces]
    centres = tris.mean(axis=1)
    radii = np.linalg.norm(tris - centres[:, None], axis=2).max(axis=1)
    size = float(np.abs(verts).max()) + float(np.ptp(verts, axis=0).max())
    t, c, r, f, e, v = (
        np.ascontiguousarray(a, dtype=float)
        for a in (tris, centres, radii, unit, edge_normals, corner_normals)
    )
    for a in (t, c, r, f, e, v):
        a.flags.writeable = False
    return Surface(t, c, r, f, e, v, 1e-12 * (1.0 + size))


def signed_distances(
    surface: Surface, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distances of ``points`` (n, 3) to the surface [m], positive outside.

    Returns (distance (n,), closest surface point (n, 3), unit direction
    (n, 3)): the direction along which moving the point increases its signed
    distance (``(p - q) / |p - q|`` outside, its opposite inside; the
    feature's unit pseudo-normal when ``p`` is on the surface). Compiled with
    numba where available (:func:`handgrasp._fc3.compiled`).
    """
    pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
    n = len(pts)
    dist, closest, direction = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
    kernels = compiled("ik._surface_jit")
    if kernels is not None:
        kernels.signed_distances(
            pts,
            *(surface.triangles, surface.centres, surface.radii, surface.face_normals),
            *(surface.edge_normals, surface.corner_normals, surface.slack, AMBIGUOUS),
            *(dist, closest, direction),
        )
        return dist, closest, direction
    for start in range(0, n, _POINT_BLOCK):
        sl = slice(start, start + _POINT_BLOCK)
        dist[sl], closest[sl], direction[sl] = _signed_block(surface, pts[sl])
    return dist, closest, direction


def sphere_distances(
    surface: Surface, centres: np.ndarray, radius: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Signed distances [m] of spheres to the solid: ``s(centre) - radius``.

    Returns (distance (n,), witness point on each sphere ``centre - radius
    u`` (n, 3), closest surface point (n, 3), unit direction ``u`` (n, 3)
    along which moving the sphere increases the distance). A sphere is
    inside the solid by ``-distance`` when negative; it shares no interior
    point with it exactly when ``distance >= 0``.
    """
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radius, dtype=float), (len(c),))
    dist, closest, direction = signed_distances(surface, c)
    return dist - r, c - r[:, None] * direction, closest, direction


def _closest_on_triangles(tris: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points on triangles ``tris`` (k, 3, 3) to ``pts`` (k, 3) and their regions (k,)."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    ab, ac = b - a, c - a
    ap, bp, cp = pts - a, pts - b, pts - c
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    conditions = [
        (d1 <= 0.0) & (d2 <= 0.0),
        (d3 >= 0.0) & (d4 <= d3),
        (vc <= 0.0) & (d1 >= 0.0) & (d3 <= 0.0),
        (d6 >= 0.0) & (d5 <= d6),
        (vb <= 0.0) & (d2 >= 0.0) & (d6 <= 0.0),
        (va <= 0.0) & (d4 - d3 >= 0.0) & (d5 - d6 >= 0.0),
    ]
    codes = [VERTEX_A, VERTEX_B, EDGE_AB, VERTEX_C, EDGE_CA, EDGE_BC]
    region = np.select(conditions, codes, default=FACE)
    total = va + vb + vc
    # A face region of no area (a degenerate triangle, rounding): its nearest corner,
    # the first among equal ones (a surface point; the nearest lies on its neighbours).
    flat = np.flatnonzero((region == FACE) & ~(total > 0.0))
    if len(flat):
        ap2, bp2, cp2 = _dot(ap[flat], ap[flat]), _dot(bp[flat], bp[flat]), _dot(cp[flat], cp[flat])
        region[flat] = np.where(
            (ap2 <= bp2) & (ap2 <= cp2), VERTEX_A, np.where(bp2 <= cp2, VERTEX_B, VERTEX_C)
        )
    q = np.empty_like(pts)
    for code, corner in ((VERTEX_A, a), (VERTEX_B, b), (VERTEX_C, c)):
        m = region == code
        q[m] = corner[m]
    m = region == EDGE_AB
    t = _ratio(d1[m], d1[m] - d3[m])
    q[m] = a[m] + t[:, None] * ab[m]
    m = region == EDGE_CA
    t = _ratio(d2[m], d2[m] - d6[m])
    q[m] = a[m] + t[:, None] * ac[m]
    m = region == EDGE_BC
    t = _ratio(d4[m] - d3[m], (d4[m] - d3[m]) + (d5[m] - d6[m]))
    q[m] = b[m] + t[:, None] * (c[m] - b[m])
    m = region == FACE
    denom = 1.0 / total[m]
    v, w = vb[m] * denom, vc[m] * denom
    q[m] = (a[m] + ab[m] * v[:, None]) + ac[m] * w[:, None]
    return q, region


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``num / den`` where ``den > 0``, else 0 (an edge of no length: its first end)."""
    out: np.ndarray = np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), 0.0)
    return out


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise dot products, coordinate by coordinate (the compiled path's arithmetic)."""
    out: np.ndarray = u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1] + u[:, 2] * v[:, 2]
    return out


def _signed_block(surface: Surface, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tris, centres, radii = surface.triangles, surface.centres, surface.radii
    n = len(pts)
    # Squared centre distances, coordinate by coordinate: (n, m).
    gap2 = np.zeros((n, len(centres)))
    for a in range(3):
        g = pts[:, a, None] - centres[None, :, a]
        gap2 += g * g
    first = np.argmin(gap2, axis=1)  # the triangle whose centre is nearest
    q0, _r0 = _closest_on_triangles(tris[first], pts)
    e = pts - q0
    upper = np.sqrt(_dot(e, e))
    reach = upper[:, None] + radii[None, :] + surface.slack
    rows, cols = np.nonzero(gap2 <= reach * reach)
    q, region = _closest_on_triangles(tris[cols], pts[rows])
    e = pts[rows] - q
    d = np.sqrt(_dot(e, e))
    # Per point the least distance, the lowest triangle index on ties.
    order = np.lexsort((cols, d, rows))
    pick = order[np.searchsorted(rows[order], np.arange(n))]
    tri, q, region, d = cols[pick], q[pick], region[pick], d[pick]
    normal = _pseudo_normals(surface, tri, region)
    e = pts - q
    s = _dot(e, normal)
    size = np.sqrt(_dot(normal, normal)) * d
    sign = np.where(s > 0.0, 1.0, -1.0)
    unsure = np.flatnonzero(~(np.abs(s) > AMBIGUOUS * size) & (d > 0.0))
    if len(unsure):
        sign[unsure] = np.where(_winding(tris, pts[unsure]) > 0.5, -1.0, 1.0)
    direction = np.empty((n, 3))
    on = d > 0.0
    direction[on] = (sign[on] / d[on])[:, None] * e[on]
    nn = np.sqrt(_dot(normal, normal))
    off = ~on
    direction[off] = normal[off] / np.where(nn[off] > 0.0, nn[off], 1.0)[:, None]
    return np.where(on, sign * d, 0.0), q, direction


def _pseudo_normals(surface: Surface, tri: np.ndarray, region: np.ndarray) -> np.ndarray:
    out = np.empty((len(tri), 3))
    corner = region <= VERTEX_C
    out[corner] = surface.corner_normals[tri[corner], region[corner]]
    edge = (region >= EDGE_AB) & (region <= EDGE_CA)
    out[edge] = surface.edge_normals[tri[edge], region[edge] - EDGE_AB]
    face = region == FACE
    out[face] = surface.face_normals[tri[face]]
    return out


def _winding(tris: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Generalised winding numbers of ``pts`` (k, 3): about 1 inside, 0 outside."""
    out = np.empty(len(pts))
    for i, p in enumerate(pts):
        a, b, c = tris[:, 0] - p, tris[:, 1] - p, tris[:, 2] - p
        la, lb, lc = (np.sqrt(_dot(x, x)) for x in (a, b, c))
        bc = np.cross(b, c)
        det = _dot(a, bc)
        den = la * lb * lc + _dot(a, b) * lc + _dot(b, c) * la + _dot(c, a) * lb
        out[i] = float(np.sum(np.arctan2(det, den))) / (2.0 * math.pi)
    return out
