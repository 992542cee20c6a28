"""Convex pieces of non-convex obstacles: flat decomposition pieces are dropped."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from handgrasp import objects
from handgrasp.ik.collision import _solid_hull_points, object_geometry
from handgrasp.polyhedron import Polyhedron


def test_flat_points_have_no_solid_hull():
    rng = np.random.default_rng(0)
    flat = np.c_[rng.uniform(-1, 1, (12, 2)), np.zeros(12)]
    assert _solid_hull_points(flat) is None
    assert _solid_hull_points(flat[:3]) is None  # fewer than four points
    # a sliver 1e-4 of its size thick still counts as flat (volume <= 1e-9 size^3)
    sliver = flat.copy()
    sliver[0, 2] = 1e-10
    assert _solid_hull_points(sliver) is None


def test_solid_hull_keeps_the_hull_vertices_only():
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    inner = np.array([[0.5, 0.5, 0.5], [0.2, 0.3, 0.4]])
    got = _solid_hull_points(np.vstack([cube, inner]))
    assert got is not None
    assert sorted(map(tuple, got)) == sorted(map(tuple, cube))


@pytest.mark.parametrize("scale", [1.0, 1.5])
def test_frame_decomposition_pieces_are_solid(scale):
    # V-HACD returns zero-thickness pieces for the frame; coal's hull builder
    # used to crash (segmentation fault) on them at scale 1.5.
    base = objects.get("frame")
    poly = Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)
    geo = object_geometry(poly.mesh)
    assert not geo.convex and len(geo.pieces) == len(geo.vertices) > 1
    size = float(np.ptp(poly.mesh.vertices, axis=0).max())
    for part in geo.vertices:
        assert ConvexHull(part).volume > 1e-9 * size**3
    # the pieces still cover the object: its volume within the sum of theirs
    total = sum(ConvexHull(p).volume for p in geo.vertices)
    assert total >= 0.95 * poly.mesh.volume
