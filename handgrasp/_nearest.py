"""Exact closest points on a triangle mesh, measuring only the triangles that can be nearest.

Each triangle lies in a ball (its vertices' centroid, the largest vertex
distance from it), so its distance to a point ``p`` is at least
``|p - centre| - radius``. For each query point the smallest exact distance to
the few triangles whose centres are nearest (a k-d tree over the centres)
bounds the answer from above; only the triangles whose lower bound does not
exceed it are measured, and the nearest of those is the answer. The result is
the minimum over all triangles, the first in mesh order among equal distances
(which triangles are measured changes the work, never the answer: the nearest
ones always pass the bound).

The distance to a triangle's bounding box is a second lower bound, often much
the tighter (large triangles, points off the surface). On a mesh of at most
``_DENSE_TRIANGLES`` triangles and a call of many points it is taken for every
(point, triangle) pair in one array operation; otherwise the tree first
gathers the triangles whose centres lie within the upper bound plus the
largest radius, and the two bounds then sort out those.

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
#: Triangles whose centres are nearest a point, measured for its upper bound.
_UPPER_NEIGHBOURS = 1
#: Meshes of at most this many triangles bound every (point, triangle) pair at once
#: (no tree query, whose candidate lists are Python lists) for calls of at least
#: ``_DENSE_POINTS`` points; smaller calls and larger meshes use the tree.
_DENSE_TRIANGLES = 4096
_DENSE_POINTS = 32
#: Dense bounds: (point, triangle) pairs bounded at once (memory: 24 bytes each and temporaries).
_DENSE_PAIRS = 1 << 16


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
    m = len(index.centres)
    # Every pair's box bound at once (small meshes), or the tree's candidates.
    dense = m <= _DENSE_TRIANGLES and len(pts) >= _DENSE_POINTS
    boxes = _boxes(index.triangles) if dense else None
    # Memory: a block's candidate pairs (dense: every pair of the block is bounded).
    block = max(1, _DENSE_PAIRS // m) if boxes is not None else _POINT_BLOCK
    for start in range(0, len(pts), block):
        sl = slice(start, start + block)
        closest[sl], tri[sl], dist[sl] = _closest_block(index, pts[sl], slack, boxes)
    return closest, tri, dist


def _boxes(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest coordinates of each triangle, as rows (3, m) each."""
    # Corner by corner (elementwise): cheaper than a reduction over the middle axis.
    t = triangles.transpose(1, 2, 0)  # (corner, coordinate, triangle)
    return np.minimum(np.minimum(t[0], t[1]), t[2]), np.maximum(np.maximum(t[0], t[1]), t[2])


def _closest_block(
    index: TriangleIndex,
    pts: np.ndarray,
    slack: float,
    boxes: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n, m = len(pts), len(index.centres)
    k = min(_UPPER_NEIGHBOURS, m)
    _d, first = index.tree.query(pts, k=k)
    first = np.asarray(first, dtype=np.intp).reshape(n, k)
    _c, measured = measure_pairs(index.triangles, pts, np.repeat(np.arange(n), k), first.ravel())
    upper = measured.reshape(n, k).min(axis=1)
    if boxes is not None:
        low, high = boxes
        bound = _box_distances(low, high, pts.T[:, :, None])
        rows, cols = np.nonzero(bound <= (upper + slack)[:, None])
    else:
        near = index.tree.query_ball_point(pts, upper + float(index.radii.max()) + slack)
        sizes = np.fromiter((len(c) for c in near), dtype=np.intp, count=n)
        rows = np.repeat(np.arange(n), sizes)
        cols = np.fromiter((j for c in near for j in c), dtype=np.intp, count=int(sizes.sum()))
        lower = np.linalg.norm(index.centres[cols] - pts[rows], axis=1) - index.radii[cols]
        keep = lower <= upper[rows] + slack
        rows, cols = rows[keep], cols[keep]
        low, high = _boxes(index.triangles[cols])
        keep = _box_distances(low, high, pts[rows].T) <= upper[rows] + slack
        rows, cols = rows[keep], cols[keep]
    # The triangles that gave ``upper`` pass the bound: every row keeps a candidate.
    closest, dist = measure_pairs(index.triangles, pts, rows, cols)
    pick = first_minimum(rows, cols, dist, n)
    return closest[pick], cols[pick], dist[pick]


def _box_distances(low: np.ndarray, high: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distances from points to boxes: a lower bound of their distances to the triangles.

    ``low[a]``, ``high[a]`` and ``points[a]`` (a = 0, 1, 2: the coordinates)
    broadcast together: rows (3, m) against columns (3, n, 1) give every
    (point, triangle) pair, shape (n, m); three (3, k) arrays give k pairs.
    Coordinate by coordinate on 2-D arrays (cheaper than a norm over a last
    axis of three), in place.
    """
    total = None
    for a in range(3):
        gap = low[a] - points[a]
        np.maximum(gap, points[a] - high[a], out=gap)
        np.maximum(gap, 0.0, out=gap)
        gap *= gap
        if total is None:
            total = gap
        else:
            total += gap
    assert total is not None
    return np.sqrt(total, out=total)
