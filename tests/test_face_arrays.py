"""``Polyhedron.face_arrays`` against the per-face objects it flattens, and loading order."""

from __future__ import annotations

import numpy as np
import shapely
import trimesh

from handgrasp import Polyhedron, objects
from handgrasp.polyhedron import _unique_pairs


def _polyhedra() -> list[Polyhedron]:
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    return [
        Polyhedron.from_trimesh(sphere, source="icosphere2"),
        *(objects.get(name) for name in objects.names()),
    ]


def test_ring_points_are_each_faces_outer_rings_in_order():
    holed = 0
    for poly in _polyhedra():
        fa = poly.face_arrays
        for f in poly.faces:
            rings = [np.asarray(p.exterior.coords)[:-1] for p in shapely.get_parts(f.polygon)]
            holed += sum(len(p.interiors) for p in shapely.get_parts(f.polygon))
            want = f.from_plane(np.concatenate(rings))
            got = fa.ring_points[fa.ring_start[f.index] : fa.ring_start[f.index + 1]]
            np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-15)
    assert holed > 0  # the frame's faces have holes: the other branch is covered too


def test_unique_pairs_is_numpys_row_unique():
    rng = np.random.default_rng(0)
    for n in (1, 7, 1000):
        pairs = rng.integers(0, n, size=(500, 2))
        got = _unique_pairs(pairs, n)
        want = np.unique(pairs, axis=0, return_counts=True)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


def test_faces_are_ordered_by_area_then_first_triangle():
    for poly in _polyhedra():
        key = [(-f.area, int(np.min(f.triangles))) for f in poly.faces]
        assert key == sorted(key)
        for f in poly.faces:
            assert np.all(poly.triangle_faces[f.triangles] == f.index)
