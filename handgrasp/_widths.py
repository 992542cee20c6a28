"""Bounds on a point set's diameter and minimum width, for necessary size tests.

The width of a point set along a unit direction ``d`` is
``max(x . d) - min(x . d)``. Its largest value over all directions is the
diameter, its smallest the minimum width (the thinnest slab that holds the
set). Both are found here over a fixed set of directions, the vertices of a
subdivided icosahedron, and then widened into bounds that hold for every
direction:

- the support function ``h(d) = max (x - c) . d`` about a centre ``c`` changes
  by at most ``R |d - d'|`` between two unit directions, with ``R`` the largest
  distance of a point from ``c``; every direction is within the angle
  ``delta`` (the covering radius of the direction set, measured on its
  triangles) of a sampled one, and ``|d - d'| <= delta``, so the minimum width
  is at least the smallest sampled width minus ``2 R delta``;
- the diameter's direction is within ``delta`` of a sampled direction, along
  which the two end points are at least ``D cos(delta)`` apart, so the diameter
  is at most the largest sampled width over ``cos(delta)``.

A test that declares an object hopeless only from these bounds never refuses
an object that the exact widths would admit.

The same directions also give the exact diameter (:func:`diameter`) without
measuring every pair of points: a pair of points at distance at least a known
lower bound ``L`` has its direction within ``delta`` of a sampled direction
``d``, along which the two points are at least ``L cos(delta)`` apart, so one
of them lies in the band ``x . d >= min(x . d) + L cos(delta)`` and the other
in ``x . d <= max(x . d) - L cos(delta)``. Only pairs drawn from the two bands
of some direction are measured; on round objects the bands are small caps.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from functools import lru_cache
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

__all__ = ["WidthBounds", "diameter", "width_bounds"]

#: Subdivisions of the icosahedron whose vertices are the sampled directions
#: (3: 642 directions, covering radius about 4.8 degrees).
SUBDIVISIONS = 3
#: Point sets at most this large get their diameter from every pair at once (67 MB).
_ALL_PAIRS = 4096
#: Pairs measured, or projections computed, at once (memory: 8 bytes each).
_PAIR_BLOCK = 1 << 22


class WidthBounds(NamedTuple):
    """Bounds on the widths of a point set [same unit as the points]."""

    #: At least the diameter (the largest width over all directions).
    diameter_max: float
    #: At most the minimum width over all directions (never negative).
    min_width_min: float


@lru_cache(maxsize=4)
def _directions(subdivisions: int) -> tuple[np.ndarray, float]:
    """Unit directions (n, 3) and their covering radius [rad]."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    dirs = np.asarray(sphere.vertices, dtype=float)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    tri = dirs[np.asarray(sphere.faces)]
    # The point of a spherical triangle farthest from its corners is the
    # direction normal to the corners' plane (its spherical circumcentre); the
    # triangles of a subdivided icosahedron are acute, so it lies inside.
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    normal *= np.sign(np.einsum("ij,ij->i", normal, tri[:, 0]))[:, None]
    cos = np.einsum("ij,ij->i", normal, tri[:, 0]).min()
    dirs.flags.writeable = False
    return dirs, float(math.acos(min(1.0, float(cos))))


def width_bounds(points: npt.ArrayLike) -> WidthBounds:
    """Bounds on the diameter and the minimum width of ``points``.

    Parameters
    ----------
    points : array-like, shape (n, 3)
        The points (e.g. a mesh's vertices, or its convex hull's).

    Returns
    -------
    WidthBounds
        ``diameter_max >= diameter`` and ``min_width_min <= minimum width``.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    dirs, delta = _directions(SUBDIVISIONS)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    local = pts - centre
    radius = float(np.linalg.norm(local, axis=1).max())
    high, low = _extents(local, dirs)
    widths = high - low
    return WidthBounds(
        float(widths.max() / math.cos(delta)),
        max(0.0, float(widths.min()) - 2.0 * radius * delta),
    )


def _projections(local: np.ndarray, dirs: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """The points' projections on blocks of directions: (first direction, (block, n))."""
    step = max(1, _PAIR_BLOCK // max(len(local), 1))
    for start in range(0, len(dirs), step):  # memory: one block of directions x points
        yield start, dirs[start : start + step] @ local.T


def _extents(local: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The largest and the smallest projection of the points on each direction."""
    high = np.empty(len(dirs))
    low = np.empty(len(dirs))
    for start, proj in _projections(local, dirs):
        proj.max(axis=1, out=high[start : start + len(proj)])
        proj.min(axis=1, out=low[start : start + len(proj)])
    return high, low


def _farthest(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance between a point of ``a`` and a point of ``b``."""
    import scipy.spatial

    best = 0.0
    step = max(1, _PAIR_BLOCK // max(len(b), 1))
    for start in range(0, len(a), step):
        best = max(best, float(scipy.spatial.distance.cdist(a[start : start + step], b).max()))
    return best


def diameter(points: npt.ArrayLike) -> float:
    """The exact largest distance between two of ``points`` (0 for fewer than two).

    Equal to the maximum of ``scipy.spatial.distance.pdist(points)``, but
    measures only the pairs that the sampled directions cannot exclude (see the
    module's note), in blocks of bounded size: on a sphere of 40 962 vertices
    a few per cent of the pairs instead of 839 million at once.
    """
    import scipy.spatial

    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) < 2:
        return 0.0
    if len(pts) <= _ALL_PAIRS:
        return float(scipy.spatial.distance.pdist(pts).max())
    dirs, delta = _directions(SUBDIVISIONS)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    local = pts - centre
    high, low = _extents(local, dirs)
    # A lower bound that is a real pair's distance: the extreme points of the widest direction.
    proj = local @ dirs[int(np.argmax(high - low))]
    best = float(np.linalg.norm(pts[np.argmax(proj)] - pts[np.argmin(proj)]))
    if best == 0.0:  # no width along the widest direction: every point is the same
        return 0.0
    # Slack for rounding in the projections (relative to the object's size).
    scale = float(np.abs(local).max())
    apart = best * math.cos(delta) - 1e-9 * scale
    wide = high - low >= apart
    for start, proj in _projections(local, dirs):
        for row in np.flatnonzero(wide[start : start + len(proj)]):
            a = pts[proj[row] >= low[start + row] + apart]
            b = pts[proj[row] <= high[start + row] - apart]
            best = max(best, _farthest(a, b))
    return best
