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


def exact_lifts(
    contacts: np.ndarray,
    normals: np.ndarray,
    points: np.ndarray,
    point_normals: np.ndarray,
    mu: float,
) -> np.ndarray:
    """Exact lift sets of candidate P4s, (m, 3) booleans (see fourth_contact_lifts)."""
    from handgrasp.closure import fourth_contact_lifts

    return fourth_contact_lifts(contacts, normals, points, point_normals, mu)


def sliver_cube() -> tuple[list[list[float]], list[list[int]]]:
    """A unit cube whose bottom face is fanned from a point on one of its edges,
    leaving one triangle of zero area (three collinear vertices)."""
    v = [
        [0, 0, 0],
        [1, 0, 0],
        [1, 1, 0],
        [0, 1, 0],
        [0, 0, 1],
        [1, 0, 1],
        [1, 1, 1],
        [0, 1, 1],
        [0.5, 0, 0],
        [0.25, 0, 0],
    ]
    f = [
        [0, 2, 9],
        [9, 2, 8],
        [8, 2, 1],
        [0, 3, 2],
        [0, 8, 9],
        [4, 5, 6],
        [4, 6, 7],
        [0, 9, 4],
        [9, 8, 4],
        [8, 1, 5],
        [8, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ]
    return v, f


def sample_in_regions(regions, rng: np.random.Generator, per_region: int):
    """Points strictly inside each region: (points, faces, normals, promised lift sets)."""
    from handgrasp.selection import _sample_polygon

    pts, faces, lifts = [], [], []
    for region in regions.regions:
        uv = _sample_polygon(region.polygon, per_region, rng)
        face = regions.polyhedron.faces[region.face]
        pts.append(face.from_plane(uv))
        faces += [region.face] * len(uv)
        lifts += [region.lift] * len(uv)
    if not pts:
        return np.zeros((0, 3)), np.zeros(0, int), np.zeros((0, 3)), []
    p = np.vstack(pts)
    f = np.array(faces, dtype=int)
    return p, f, regions.polyhedron.normals[f], lifts
