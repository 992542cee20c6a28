"""The object as convex pieces for the free-finger screen (screening.body_planes)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from handgrasp import objects
from handgrasp.polyhedron import Polyhedron
from handgrasp.screening import body_planes


def _height(pieces, x):
    return np.min([(x @ n.T - d).max(axis=1) for n, d in pieces], axis=0)


@pytest.mark.parametrize(("name", "scale"), [("box", 1.0), ("pentakis60", 2.0), ("l_block", 1.5)])
def test_body_planes_height_is_a_signed_distance_bound(name, scale):
    base = objects.get(name)
    poly = Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)
    pieces = body_planes(poly)
    assert len(pieces) == 1 if poly.mesh.is_convex else len(pieces) > 1
    for n, _d in pieces:
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    rng = np.random.default_rng(3)
    lo, hi = poly.mesh.bounds
    pad = 0.3 * (hi - lo)
    x = rng.uniform(lo - pad, hi + pad, (4000, 3))
    h = _height(pieces, x)
    inside = poly.mesh.contains(x)
    # Outside points: the height never exceeds the true distance to the surface (the
    # screen may only be stricter than needed, never more lenient).
    dist = np.abs(trimesh.proximity.signed_distance(poly.mesh, x))
    tol = 2e-3 * float(np.linalg.norm(hi - lo))  # decomposition pieces bulge a little
    assert np.all(h[~inside] <= dist[~inside] + 1e-9)
    # Inside points are inside some piece (up to the decomposition's slack).
    assert np.all(h[inside] <= tol)
    # Points well outside are seen as outside.
    far = dist > 3 * tol
    assert np.all(h[~inside & far] > 0)


def test_body_planes_of_a_decomposition_are_computed_once_and_read_only():
    from scipy.spatial import ConvexHull

    from handgrasp.ik.collision import object_geometry

    base = objects.get("l_block")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    again = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    pieces = body_planes(poly)
    assert body_planes(again) is pieces  # the same mesh: kept, not recomputed
    for (n, d), points in zip(pieces, object_geometry(poly.mesh).vertices, strict=True):
        eq = ConvexHull(points).equations
        np.testing.assert_array_equal(n, eq[:, :3])
        np.testing.assert_array_equal(d, -eq[:, 3])
        assert not n.flags.writeable and not d.flags.writeable
