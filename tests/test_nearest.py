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
from handgrasp._fc3 import JIT_ENV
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


@pytest.mark.parametrize("path", ["compiled", "numpy"])
@pytest.mark.parametrize("seed", range(3))
def test_pad_fit_is_the_best_term_over_all_triangles(seed, path, monkeypatch):
    # The pad-fit term: distance plus PAD_FIT_M_PER_RAD x the pad axis's angle to the inward normal.
    # Both paths: the compiled loop over every triangle's box bound, the NumPy ball bounds.
    monkeypatch.setenv(JIT_ENV, "1" if path == "compiled" else "0")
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


def _tied_queries(poly: Polyhedron, rng: np.random.Generator) -> np.ndarray:
    """Vertices, points off them along the corner diagonals, and points straight above
    face centroids (equally near every triangle of a face that contains the foot)."""
    verts = np.asarray(poly.mesh.vertices)
    centre = verts.mean(axis=0)
    above = np.array([f.centroid() for f in poly.faces]) + rng.uniform(0.0, 0.02) * poly.normals
    return np.vstack([verts, verts + 0.5 * (verts - centre), above])


@pytest.mark.parametrize("seed", range(3))
def test_compiled_pad_fit_and_nearest_are_the_numpy_answers_bit_for_bit(seed, monkeypatch):
    # The hand-first search's queries (hand_grasps._Surface.nearest, _pad_fit_points) with
    # the compiled kernels against HANDGRASP_JIT=0 (Polyhedron.locate and the NumPy pad
    # fit): the same points, bit for bit, and the same faces, on random queries and on
    # ties (the first triangle in mesh order must win in both).
    rng = np.random.default_rng(20 + seed)
    for poly in [*_meshes(seed), objects.get("box"), objects.get("frame")]:
        pts = np.vstack([_queries(poly, rng, 60), _tied_queries(poly, rng)])
        axes = rng.normal(size=(len(pts), 3))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        got = {}
        for flag in ("1", "0"):
            monkeypatch.setenv(JIT_ENV, flag)
            surface = hand_grasps._Surface.of(poly)
            fits = [hand_grasps._pad_fit_points(poly, pts[i : i + 4], axes[i : i + 4])
                    for i in range(0, len(pts), 4)]  # fmt: skip
            got[flag] = (surface.nearest(pts), fits)
        (near1, fits1), (near0, fits0) = got["1"], got["0"]
        want = poly.locate(pts)
        for a, b, c in zip(near1, near0, want[:2], strict=True):
            assert np.array_equal(a, b) and np.array_equal(a, c)
        for (p1, f1), (p0, f0) in zip(fits1, fits0, strict=True):
            assert np.array_equal(p1, p0) and np.array_equal(f1, f0)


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


def test_compiled_closest_point_is_trimesh_closest_point_bit_for_bit():
    # The compiled closest point on a triangle (_pad_fit_jit._closest) repeats
    # trimesh.triangles.closest_point's arithmetic: every region (vertices, edges,
    # face) and the degenerate triangles trimesh treats apart (A == B first), with
    # points near and far, must give the same coordinates bit for bit.
    from handgrasp import _pad_fit_jit

    rng = np.random.default_rng(7)
    m = 4000
    tris = rng.normal(size=(m, 3, 3))
    tris[:200, 1] = tris[:200, 0]  # A == B: the segment AC
    tris[200:400, 2] = tris[200:400, 0]  # A == C
    tris[400:600, 2] = tris[400:600, 1]  # B == C
    tris[600:700] = tris[600:700, :1]  # a point
    tris[700:900, 2] = 0.5 * (tris[700:900, 0] + tris[700:900, 1])  # collinear
    pts = rng.normal(size=(m, 3)) * rng.uniform(0.01, 3.0, size=(m, 1))
    pts[900:1200] = tris[900:1200, 0]  # on a vertex
    want = trimesh.triangles.closest_point(tris, pts)
    got = np.array([_pad_fit_jit._closest(tris, j, *pts[j]) for j in range(m)])
    assert np.array_equal(got, want)
    # Each region of the face-region test is exercised (far points reach the vertices).
    bary = trimesh.triangles.points_to_barycentric(tris[900:], got[900:])
    inside = np.all(bary > 1e-9, axis=1)
    assert inside.any() and (~inside).any()
