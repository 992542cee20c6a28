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


def test_copied_geometry_data_measures_like_a_new_one():
    # create_data copies a pristine GeometryData: the same distances as one built
    # afresh, and measuring with a copy leaves the next copy unchanged.
    import pinocchio as pin

    from handgrasp.ik.collision import CollisionChecker
    from handgrasp.ik.pinocchio_backend import PinocchioHandModel
    from tests.ik_fixtures import hand

    base = objects.get("frame")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    pm = PinocchioHandModel.for_hand(hand())
    checker = CollisionChecker.for_hand(hand(), pm.model, poly.mesh)
    data = pm.model.createData()
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = pin.neutral(pm.model)
        q[:3] = rng.uniform(-0.03, 0.03, 3)
        q[7:] = rng.uniform(pm.lower, pm.upper)
        pin.forwardKinematics(pm.model, data, q)
        fresh = checker.geometry_model.createData()
        checker.update(pm.model, data, fresh)
        want = checker.distances(fresh).copy()
        for _copy in range(2):
            gdata = checker.create_data()
            assert gdata is not fresh
            checker.update(pm.model, data, gdata)
            np.testing.assert_array_equal(checker.distances(gdata), want)
