"""Exact closest points on meshes (``Polyhedron.locate``) and the hand-first pad fit.

Reference: every triangle measured (``trimesh.triangles.closest_point`` on all
of them) and the smallest distance taken, first index among equals.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import handgrasp._nearest as nearest
from handgrasp import hand_grasps, objects
from handgrasp.polyhedron import Polyhedron
from tests.helpers import random_nonconvex_polyhedron


def _all_triangles(poly: Polyhedron, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tris = np.asarray(poly.mesh.triangles)
    closest = trimesh.triangles.closest_point(tris, np.broadcast_to(point, (len(tris), 3)))
    return closest, np.linalg.norm(closest - point, axis=1)


def _meshes(seed: int) -> list[Polyhedron]:
    rng = np.random.default_rng(seed)
    sphere = Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=3, radius=0.05))
    return [objects.get("frame"), sphere, random_nonconvex_polyhedron(rng)]


def _queries(poly: Polyhedron, rng: np.random.Generator, n: int) -> np.ndarray:
    """Points near the surface, inside, and far away (up to a few sizes off)."""
    centre = poly.mesh.bounds.mean(axis=0)
    near = poly.mesh.sample(n // 2, seed=int(rng.integers(1 << 30))) + rng.normal(
        scale=0.02 * poly.size, size=(n // 2, 3)
    )
    far = centre + rng.normal(size=(n - n // 2, 3)) * poly.size * rng.uniform(0.1, 3.0)
    return np.vstack([near, far])


def _assert_nearest_of_all(poly, pts):
    """``poly.locate(pts)`` is the first nearest of all triangles, for every point."""
    closest, faces, dist = poly.locate(pts)
    for i, p in enumerate(pts):
        ref_pts, ref_dist = _all_triangles(poly, p)
        j = int(np.argmin(ref_dist))
        assert dist[i] == ref_dist[j]
        assert np.array_equal(closest[i], ref_pts[j])
        assert faces[i] == poly.triangle_faces[j]


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("dense", [True, False], ids=["all-pairs-bounds", "tree-candidates"])
def test_locate_is_the_nearest_of_all_triangles(seed, dense, monkeypatch):
    # Both candidate searches: every pair bounded at once (small meshes) and the tree's.
    monkeypatch.setattr(nearest, "_DENSE_TRIANGLES", 1 << 30 if dense else 0)
    monkeypatch.setattr(nearest, "_DENSE_POINTS", 1)
    rng = np.random.default_rng(seed)
    for poly in _meshes(seed):
        pts = _queries(poly, rng, 120)
        _assert_nearest_of_all(poly, pts)


def test_locate_in_small_blocks_gives_the_same_answers(monkeypatch):
    poly = _meshes(4)[1]
    pts = _queries(poly, np.random.default_rng(4), 90)
    want = poly.locate(pts)
    monkeypatch.setattr(nearest, "_POINT_BLOCK", 7)
    monkeypatch.setattr(nearest, "_PAIR_BLOCK", 5)
    monkeypatch.setattr(nearest, "_DENSE_PAIRS", 3000)  # a few points per dense block
    got = poly.locate(pts)
    for a, b in zip(want, got, strict=True):
        assert np.array_equal(a, b)
    monkeypatch.setattr(nearest, "_DENSE_TRIANGLES", 0)  # the tree's candidates
    monkeypatch.setattr(nearest, "_UPPER_NEIGHBOURS", 3)  # a tighter first bound
    got = poly.locate(pts)
    for a, b in zip(want, got, strict=True):
        assert np.array_equal(a, b)
    assert poly.locate(np.empty((0, 3)))[0].shape == (0, 3)


@pytest.mark.parametrize("seed", range(3))
def test_pad_fit_is_the_best_term_over_all_triangles(seed):
    # The pad-fit term: distance plus PAD_FIT_M_PER_RAD x the pad axis's angle to the inward normal.
    rng = np.random.default_rng(10 + seed)
    for poly in [*_meshes(seed), objects.get("box")]:
        assert len(poly.mesh.faces) <= hand_grasps.PAD_FIT_MAX_TRIANGLES
        for _ in range(10):
            centres = _queries(poly, rng, 4)
            axes = rng.normal(size=(4, 3))
            axes /= np.linalg.norm(axes, axis=1, keepdims=True)
            points, faces = hand_grasps._pad_fit_points(poly, centres, axes)
            normals = poly.normals[poly.triangle_faces]
            for i, c in enumerate(centres):
                ref_pts, ref_dist = _all_triangles(poly, c)
                cos = np.clip(-(normals @ axes[i]), -1.0, 1.0)
                term = ref_dist + hand_grasps.PAD_FIT_M_PER_RAD * np.arccos(cos)
                j = int(np.argmin(term))
                assert np.array_equal(points[i], ref_pts[j])
                assert faces[i] == poly.triangle_faces[j]


@pytest.mark.parametrize("dense", [True, False], ids=["all-pairs-bounds", "tree-candidates"])
def test_locate_ties_go_to_the_first_triangle(dense, monkeypatch):
    # Points at vertices and off them along the corner diagonals are equally near
    # several triangles: the answer is the first of them in mesh order.
    monkeypatch.setattr(nearest, "_DENSE_TRIANGLES", 1 << 30 if dense else 0)
    monkeypatch.setattr(nearest, "_DENSE_POINTS", 1)
    for poly in (objects.get("box"), objects.get("frame")):
        verts = np.asarray(poly.mesh.vertices)
        centre = verts.mean(axis=0)
        pts = np.vstack([verts, verts + 0.5 * (verts - centre)])
        _assert_nearest_of_all(poly, pts)
