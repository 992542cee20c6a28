"""Friction-cone predicates against brute-force sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handgrasp import InvalidFrictionError, half_angle
from handgrasp.cones import (
    angle_to_axis,
    direction_in_cone,
    line_meets_cone,
    plane_meets_cone,
    point_in_cone,
    tangent_basis,
)


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_half_angle():
    assert half_angle(0.36) == pytest.approx(math.radians(19.799), abs=1e-4)
    with pytest.raises(InvalidFrictionError):
        half_angle(0.0)


def test_point_in_cone_matches_angle():
    rng = np.random.default_rng(0)
    apex, axis = rng.normal(size=3), _unit(rng, 1)[0]
    pts = rng.normal(size=(5000, 3))
    alpha = 0.4
    ang = angle_to_axis(pts - apex, axis)
    np.testing.assert_array_equal(point_in_cone(pts, apex, axis, alpha), ang < alpha)
    assert direction_in_cone(axis, axis, 1e-6)
    assert not direction_in_cone(-axis, axis, 1.5)


def test_line_meets_cone_matches_dense_sampling():
    rng = np.random.default_rng(1)
    n = 3000
    p0 = rng.normal(size=(n, 3))
    d = _unit(rng, n)
    axis = _unit(rng, n)
    alpha = rng.uniform(0.1, 1.2, size=n)
    t = np.linspace(-60.0, 60.0, 24001)
    agree = 0
    for i in range(n):
        pts = p0[i] + t[:, None] * d[i]
        sampled = bool(point_in_cone(pts, np.zeros(3), axis[i], alpha[i]).any())
        exact = bool(line_meets_cone(p0[i], d[i], np.zeros(3), axis[i], alpha[i]))
        if sampled:
            assert exact, i  # sampling can only miss, never invent, an intersection
        agree += sampled == exact
    # The far or thin intersections that sampling misses are rare.
    assert agree / n > 0.98


def test_line_through_apex_and_parallel_lines():
    axis = np.array([0.0, 0.0, 1.0])
    # A line through the apex along the axis meets the cone; across it does not.
    assert line_meets_cone([0, 0, 0], [0, 0, 1], [0, 0, 0], axis, 0.3)
    assert not line_meets_cone([0, 0, 0], [1, 0, 0], [0, 0, 0], axis, 0.3)
    # A line below the apex, parallel to the cone surface direction, misses.
    assert not line_meets_cone([0, 0, -1], [1, 0, 0], [0, 0, 0], axis, 0.3)
    assert line_meets_cone([0, 0, 1], [1, 0, 0], [0, 0, 0], axis, 0.3)


def test_plane_meets_cone_matches_sampling():
    rng = np.random.default_rng(2)
    nus, axes = _unit(rng, 500), _unit(rng, 500)
    theta = np.linspace(0, 2 * math.pi, 20000, endpoint=False)
    for nu, ax in zip(nus, axes, strict=True):
        t1, t2 = tangent_basis(nu)
        dirs = np.cos(theta)[:, None] * t1[0] + np.sin(theta)[:, None] * t2[0]
        sampled = bool(direction_in_cone(dirs, ax, 0.35).any())
        assert bool(plane_meets_cone(nu, ax, 0.35)) == sampled


def test_tangent_basis_is_orthonormal():
    axes = _unit(np.random.default_rng(3), 100)
    t1, t2 = tangent_basis(axes)
    for a, b in [(axes, t1), (axes, t2), (t1, t2)]:
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", np.cross(t1, t2), axes), 1.0)
