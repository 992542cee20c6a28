"""Brute-force signed distances to a mesh, written for the tests only.

The distance is the least over *every* triangle of trimesh's closest point
on a triangle (no bounds, no candidate search); the sign comes from trimesh's
ray-parity containment test (``Trimesh.contains``), not from normals. Unlike
the library's (:mod:`handgrasp.ik._surface`), which measures only candidate
triangles and signs by pseudo-normals.
"""

from __future__ import annotations

import numpy as np
import trimesh


def unsigned_distances(mesh: trimesh.Trimesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point to the nearest of all triangles, and that nearest point."""
    tris = np.asarray(mesh.triangles, dtype=float)
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    dist = np.empty(len(pts))
    near = np.empty((len(pts), 3))
    for i, p in enumerate(pts):
        q = trimesh.triangles.closest_point(tris, np.repeat(p[None], len(tris), axis=0))
        d = np.linalg.norm(q - p, axis=1)
        k = int(np.argmin(d))
        dist[i], near[i] = d[k], q[k]
    return dist, near


def signed_distances(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Signed distances [m], positive outside: brute-force distance, ray-parity sign."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    dist, _near = unsigned_distances(mesh, pts)
    inside = np.asarray(mesh.contains(pts), dtype=bool)
    return np.where(inside, -dist, dist)
