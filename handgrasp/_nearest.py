"""Exact closest points on a triangle mesh, measuring only the triangles that can be nearest.

Each triangle lies in a ball (its vertices' centroid, the largest vertex
distance from it), so its distance to a point ``p`` is at least
``|p - centre| - radius``. For each query point the exact distance to the
triangle whose centre is nearest (a k-d tree over the centres) bounds the
answer from above; only the triangles whose lower bound does not exceed it are
measured, and the nearest of those is the answer. The result is the minimum
over all triangles, the first in mesh order among equal distances.

``trimesh.proximity.closest_point`` answers the same question, but its
candidate search misses the nearest triangle by a few micrometres at times on
fine meshes and slows down for points away from the surface.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import trimesh
from scipy.spatial import cKDTree

__all__ = ["TriangleIndex", "closest_points", "first_minimum", "measure_pairs"]

#: (point, triangle) pairs measured at once (memory: a few hundred bytes each).
_PAIR_BLOCK = 1 << 18
#: Query points whose candidate triangles are gathered at once.
_POINT_BLOCK = 64


class TriangleIndex(NamedTuple):
    """A mesh's triangles with a bounding ball each and a k-d tree of the balls' centres."""

    triangles: np.ndarray  # (m, 3, 3)
    centres: np.ndarray  # (m, 3)
    radii: np.ndarray  # (m,)
    tree: cKDTree

    @classmethod
    def build(cls, triangles: np.ndarray) -> TriangleIndex:
        tris = np.array(triangles, dtype=float).reshape(-1, 3, 3)
        mid = tris.mean(axis=1)
        radii = np.linalg.norm(tris - mid[:, None], axis=2).max(axis=1)
        for a in (tris, mid, radii):
            a.flags.writeable = False
        return cls(tris, mid, radii, cKDTree(mid))


def measure_pairs(
    triangles: np.ndarray, points: np.ndarray, rows: np.ndarray, cols: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closest points of triangles ``cols`` to points ``rows``, and their distances."""
    closest = np.empty((len(rows), 3))
    for start in range(0, len(rows), _PAIR_BLOCK):
        sl = slice(start, start + _PAIR_BLOCK)
        closest[sl] = trimesh.triangles.closest_point(triangles[cols[sl]], points[rows[sl]])
    return closest, np.linalg.norm(closest - points[rows], axis=1)


def first_minimum(rows: np.ndarray, cols: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Per row ``0..n-1`` (each present): the entry of least value, lowest ``cols`` on ties."""
    order = np.lexsort((cols, values, rows))
    return order[np.searchsorted(rows[order], np.arange(n))]


def closest_points(
    index: TriangleIndex, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest surface point, its triangle and the distance, for each of ``points`` (n, 3)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    closest = np.empty((len(pts), 3))
    tri = np.empty(len(pts), dtype=np.intp)
    dist = np.empty(len(pts))
    # Slack for rounding in the bounds (relative to the points' and mesh's size).
    size = float(np.abs(index.centres).max()) + (float(np.abs(pts).max()) if len(pts) else 0.0)
    slack = 1e-12 * (1.0 + size)
    for start in range(0, len(pts), _POINT_BLOCK):  # memory: a block's candidate pairs
        sl = slice(start, start + _POINT_BLOCK)
        closest[sl], tri[sl], dist[sl] = _closest_block(index, pts[sl], slack)
    return closest, tri, dist


def _closest_block(
    index: TriangleIndex, pts: np.ndarray, slack: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(pts)
    _d, first = index.tree.query(pts)
    first = np.asarray(first, dtype=np.intp)
    _c, upper = measure_pairs(index.triangles, pts, np.arange(n), first)
    near = index.tree.query_ball_point(pts, upper + float(index.radii.max()) + slack)
    sizes = np.fromiter((len(c) for c in near), dtype=np.intp, count=n)
    rows = np.repeat(np.arange(n), sizes)
    cols = np.fromiter((j for c in near for j in c), dtype=np.intp, count=int(sizes.sum()))
    lower = np.linalg.norm(index.centres[cols] - pts[rows], axis=1) - index.radii[cols]
    keep = lower <= upper[rows] + slack  # the nearest centre's triangle is always kept
    rows, cols = rows[keep], cols[keep]
    closest, dist = measure_pairs(index.triangles, pts, rows, cols)
    pick = first_minimum(rows, cols, dist, n)
    return closest[pick], cols[pick], dist[pick]
