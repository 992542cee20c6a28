"""Shared known-answer fixtures and random generators for the tests."""

from __future__ import annotations

import numpy as np
import trimesh

from handgrasp.polyhedron import Polyhedron


def random_convex_polyhedron(
    rng: np.random.Generator, n_points: int = 14, size: float = 0.06
) -> Polyhedron:
    """Convex hull of random points on a stretched sphere (seeded)."""
    pts = rng.normal(size=(n_points, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    pts *= rng.uniform(0.6, 1.0, size=3) * size / 2
    return Polyhedron.from_trimesh(trimesh.convex.convex_hull(pts), source="random-convex")


def random_nonconvex_polyhedron(rng: np.random.Generator, size: float = 0.06) -> Polyhedron:
    """A random box with a random box-shaped notch cut out of one corner (seeded)."""
    ext = rng.uniform(0.6, 1.0, size=3) * size
    outer = trimesh.creation.box(extents=ext)
    cut_ext = ext * rng.uniform(0.3, 0.6, size=3)
    corner = ext / 2 - cut_ext / 2 + 1e-3
    cut = trimesh.creation.box(extents=cut_ext + 2e-3)
    cut.apply_translation(corner)
    mesh = outer.difference(cut)
    return Polyhedron.from_trimesh(mesh, source="random-nonconvex")


def sample_on_faces(
    poly: Polyhedron, rng: np.random.Generator, count: int, faces: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Uniform random points on the surface: (points, face indices, outward normals)."""
    pts, tri = trimesh.sample.sample_surface(poly.mesh, count, seed=rng.integers(2**31))
    face_idx = poly.triangle_faces[tri]
    return np.asarray(pts), face_idx, poly.normals[face_idx]


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
