"""Diameter and minimum-width bounds, against exact widths of known solids."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.distance import pdist

import handgrasp._widths as width_mod
from handgrasp import objects
from handgrasp._widths import _directions, width_bounds
from handgrasp.hand_grasps import WIDE_SPAN_M
from handgrasp.planning import plan
from handgrasp.polyhedron import Polyhedron
from tests.helpers import random_rotation
from tests.ik_fixtures import hand

SUBDIVISIONS = 3


def _rotation(seed: int) -> np.ndarray:
    return random_rotation(np.random.default_rng(seed))


def _tetrahedron(edge: float) -> np.ndarray:
    return np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * (
        edge / (2 * math.sqrt(2))
    )


def _slack(points: np.ndarray) -> tuple[float, float]:
    """The largest gaps the bounds may leave: (diameter factor, width slack)."""
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    radius = np.linalg.norm(points - centre, axis=1).max()
    delta = _directions(SUBDIVISIONS)[1]
    return 1.0 / math.cos(delta), 2.0 * radius * delta


def test_direction_set_covers_the_sphere_within_its_radius():
    dirs, delta = _directions(SUBDIVISIONS)
    probe = np.random.default_rng(3).normal(size=(20000, 3))
    probe /= np.linalg.norm(probe, axis=1, keepdims=True)
    nearest = np.arccos(np.clip((probe @ dirs.T).max(axis=1), -1.0, 1.0))
    assert nearest.max() <= delta
    assert nearest.max() > 0.8 * delta  # the radius is the covering radius, not a loose one


@pytest.mark.parametrize("seed", range(6))
def test_bounds_hold_for_rotated_boxes_and_tetrahedra(seed):
    rot = _rotation(seed)
    rng = np.random.default_rng(100 + seed)
    sides = np.sort(rng.uniform(0.005, 0.3, size=3))
    box = trimesh.creation.box(extents=sides).vertices @ rot.T
    tet = _tetrahedron(float(rng.uniform(0.02, 0.3))) @ rot.T
    # Exact: a box's minimum width is its shortest side, its diameter the diagonal;
    # a regular tetrahedron of edge a has diameter a and minimum width a / sqrt(2).
    a = np.linalg.norm(tet[0] - tet[1])
    for points, diameter, thinnest in (
        (box, float(np.linalg.norm(sides)), float(sides[0])),
        (tet, a, a / math.sqrt(2)),
    ):
        got = width_bounds(points)
        factor, slack = _slack(points)
        assert diameter - 1e-12 <= got.diameter_max <= diameter * factor + 1e-12
        assert max(0.0, thinnest - slack) - 1e-12 <= got.min_width_min <= thinnest + 1e-12


@pytest.mark.parametrize("seed", range(6))
def test_bounds_hold_for_random_point_clouds(seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(300, 3)) * rng.uniform(0.01, 0.2, size=3)
    points = points @ _rotation(seed).T
    hull = points[ConvexHull(points).vertices]
    diameter = float(pdist(hull).max())
    # The minimum width of a polytope is at most its width along any direction:
    # 200 000 random directions give an upper estimate the bound must stay under.
    dirs = rng.normal(size=(200_000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    proj = hull @ dirs.T
    sampled_min = float((proj.max(axis=0) - proj.min(axis=0)).min())
    got = width_bounds(points)
    factor, slack = _slack(points)
    assert diameter - 1e-12 <= got.diameter_max <= diameter * factor + 1e-12
    assert got.min_width_min <= sampled_min + 1e-12
    assert got.min_width_min >= sampled_min - slack - 1e-3 * sampled_min


def test_chunks_give_the_same_bounds_as_one_pass():
    # Enough points that the projections come in more than one block (_widths._PAIR_BLOCK).
    points = np.random.default_rng(7).normal(size=(10_000, 3))
    dirs = _directions(SUBDIVISIONS)[0]
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    proj = (points - centre) @ dirs.T
    widths = proj.max(axis=0) - proj.min(axis=0)
    got = width_bounds(points)
    delta = _directions(SUBDIVISIONS)[1]
    radius = np.linalg.norm(points - centre, axis=1).max()
    assert got.diameter_max == pytest.approx(widths.max() / math.cos(delta), rel=1e-12)
    assert got.min_width_min == pytest.approx(widths.min() - 2 * radius * delta, rel=1e-12)


def test_a_tetrahedron_thinner_than_the_span_is_not_refused():
    # Edge 21 cm: minimum width 148 mm, within the 160 mm wide span. The extents
    # along its principal axes are 175-190 mm once rotated (its vertex spread is
    # isotropic, so the axes are arbitrary), which refused it before.
    tet = _tetrahedron(0.21) @ _rotation(0).T
    mesh = trimesh.Trimesh(tet, ConvexHull(tet).simplices)
    mesh.fix_normals()
    poly = Polyhedron.from_trimesh(mesh)
    assert width_bounds(tet).min_width_min < 0.21 / math.sqrt(2) < WIDE_SPAN_M
    p = plan(poly, hand(), 0.36, workers=1, time_budget=0.5)
    assert "narrowest width" not in p.note


def test_a_box_wider_than_the_span_is_refused_with_its_bound():
    base = objects.get("box")
    p = plan(Polyhedron.from_trimesh(base.mesh, scale=5.0), hand(), 0.36, workers=1)
    assert "narrowest width is at least" in p.note


def _diameter_clouds(seed: int) -> list[np.ndarray]:
    """Point sets above the all-pairs size: round, flat, needle-like, clustered, repeated points."""
    rng = np.random.default_rng(seed)
    rot = _rotation(seed)
    n = width_mod._ALL_PAIRS + 500
    ball = rng.normal(size=(n, 3))
    ball /= np.linalg.norm(ball, axis=1, keepdims=True)
    ends = rng.normal(size=(n, 3)) * 0.01
    ends[: n // 2, 0] += 1.0
    return [
        ball * 0.06,
        (rng.normal(size=(n, 3)) * [0.1, 0.04, 0.002]) @ rot.T,
        (rng.uniform(-1, 1, size=(n, 3)) * [0.2, 0.003, 0.003]) @ rot.T,
        ends @ rot.T + rng.normal(size=3),
        np.vstack([np.asarray(trimesh.creation.icosphere(subdivisions=4).vertices)] * 2) @ rot.T,
    ]


@pytest.mark.parametrize("seed", range(3))
def test_diameter_equals_the_largest_pair_distance(seed):
    # Reference: scipy's every-pair distances; the banded search must find the same pair.
    for points in _diameter_clouds(seed):
        assert len(points) > width_mod._ALL_PAIRS
        assert width_mod.diameter(points) == pytest.approx(pdist(points).max(), rel=1e-12, abs=0)


def test_diameter_bands_on_small_sets_and_in_small_blocks(monkeypatch):
    # The banded path on small sets, with blocks of a few pairs (the memory bound at work).
    monkeypatch.setattr(width_mod, "_ALL_PAIRS", 1)
    monkeypatch.setattr(width_mod, "_PAIR_BLOCK", 7)
    rng = np.random.default_rng(5)
    for points in (rng.normal(size=(40, 3)), _tetrahedron(0.1), rng.normal(size=(2, 3))):
        assert width_mod.diameter(points) == pytest.approx(pdist(points).max(), rel=1e-12, abs=0)
    assert width_mod.diameter(np.zeros((50, 3))) == 0.0
    assert width_mod.diameter(np.ones((1, 3))) == 0.0
