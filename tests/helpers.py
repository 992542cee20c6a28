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
    """Exact FC of the triples without initial contact c, for each candidate P4.

    Returns a boolean array (m, 3): column c is True iff (the two initial
    contacts other than c, P4) is force closure, i.e. c may be lifted.
    """
    from handgrasp import force_closure_triples

    m = len(points)
    cols = []
    for c in range(3):
        a, b = (x for x in range(3) if x != c)
        pts = np.stack(
            [np.broadcast_to(contacts[a], (m, 3)), np.broadcast_to(contacts[b], (m, 3)), points], 1
        )
        nrm = np.stack(
            [
                np.broadcast_to(normals[a], (m, 3)),
                np.broadcast_to(normals[b], (m, 3)),
                point_normals,
            ],
            1,
        )
        cols.append(force_closure_triples(pts, nrm, mu, margin=False).is_force_closure)
    return np.column_stack(cols)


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
