"""Surface samples of ``find_initial_grasps``: the closed-form edge clearance against shapely."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh
from helpers import random_nonconvex_polyhedron

from handgrasp import Polyhedron, objects
from handgrasp.initial import _clear_of_triangle_edges, _sample_points


def _shapely_samples(poly: Polyhedron, seed: int, n: int, clearance: float):
    """The samples kept by measuring every distance to the boundary with shapely."""
    rng = np.random.default_rng(seed)
    pts, tri = trimesh.sample.sample_surface(poly.mesh, 2 * n, seed=int(rng.integers(2**31)))
    faces = poly.triangle_faces[np.asarray(tri)]
    fa = poly.face_arrays
    normals = fa.normals[faces]
    pts = pts - (np.einsum("ij,ij->i", pts, normals) - fa.offsets[faces])[:, None] * normals
    uv = fa.to_plane(faces, pts)
    edge = shapely.distance(shapely.boundary(fa.polygons[faces]), shapely.points(uv))
    keep = edge >= clearance * np.sqrt(fa.areas[faces])
    return pts[keep][:n], faces[keep][:n]


def _meshes() -> list[Polyhedron]:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    return [
        Polyhedron.from_trimesh(sphere, source="icosphere2"),  # every face one triangle
        objects.get("l_block"),  # merged, non-convex faces
        objects.get("pentakis60"),
        random_nonconvex_polyhedron(np.random.default_rng(3)),
    ]


@pytest.mark.parametrize("clearance", [0.0, 0.1, 0.3])
def test_samples_are_those_shapely_keeps(clearance):
    for poly in _meshes():
        for seed in (0, 1):
            got = _sample_points(poly, np.random.default_rng(seed), 900, clearance)
            want = _shapely_samples(poly, seed, 900, clearance)
            np.testing.assert_array_equal(got[1], want[1])
            np.testing.assert_array_equal(got[0], want[0])


def test_closed_form_decides_most_points_on_triangle_faces_as_shapely_does():
    poly = _meshes()[0]
    fa = poly.face_arrays
    rng = np.random.default_rng(5)
    faces = rng.integers(0, poly.n_faces, size=400)
    tri = np.asarray(poly.mesh.triangles)[[poly.faces[f].triangles[0] for f in faces]]
    # Random points inside each triangle (barycentric); the first 20 on an edge.
    w = rng.dirichlet(np.ones(3), size=len(faces))
    w[:20, 0] = 0.0
    w[:20] /= w[:20].sum(axis=1, keepdims=True)
    uv = fa.to_plane(faces, np.einsum("nk,nkj->nj", w, tri))
    edge = shapely.distance(shapely.boundary(fa.polygons[faces]), shapely.points(uv))
    for clearance in (0.02, 0.1, 0.2):
        need = clearance * np.sqrt(fa.areas[faces])
        keep, unsure = _clear_of_triangle_edges(poly, faces, uv, need)
        assert unsure[:20].all()  # on the boundary: left to shapely
        assert unsure[20:].mean() < 0.02
        np.testing.assert_array_equal(keep[~unsure], (edge >= need)[~unsure])
        assert keep[~unsure].any() and not keep[~unsure].all()
