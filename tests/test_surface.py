"""Exact signed distances to a closed mesh (the fingertip spheres' test) against brute force.

Oracle: :mod:`tests.mesh_oracle` (the nearest of every triangle, the sign by
ray parity). Both paths (NumPy, ``HANDGRASP_JIT=0``; numba) on non-convex
meshes with sharp creases (the frame and L-block) and a curved one (a torus),
at random points (fixed seeds) in and around them and at points near their
vertices and edges, where the sign is decided by pseudo-normals.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import trimesh

from handgrasp import objects
from handgrasp._fc3 import JIT_ENV, compiled
from handgrasp.ik import _surface
from handgrasp.polyhedron import Polyhedron
from tests import mesh_oracle


@functools.cache
def _mesh(name: str) -> trimesh.Trimesh:
    if name == "torus":
        return trimesh.creation.torus(0.034, 0.016, major_sections=24, minor_sections=10)
    base = objects.get(name)
    return Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source).mesh


def _points(mesh: trimesh.Trimesh, seed: int) -> np.ndarray:
    """Random points in and around the mesh, and points near its vertices and edges."""
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    box = rng.uniform(lo - 0.01, hi + 0.01, (150, 3))
    v = np.asarray(mesh.vertices)
    near_vertex = v[rng.integers(len(v), size=60)] + rng.normal(scale=2e-3, size=(60, 3))
    e = np.asarray(mesh.edges_unique)[rng.integers(len(mesh.edges_unique), size=60)]
    t = rng.uniform(0, 1, (60, 1))
    on_edge = (1 - t) * v[e[:, 0]] + t * v[e[:, 1]]
    near_edge = on_edge + rng.normal(scale=2e-3, size=(60, 3))
    return np.vstack([box, near_vertex, near_edge])


@pytest.mark.parametrize("jit", ["0", "1"])
@pytest.mark.parametrize("name", ["frame", "l_block", "torus"])
def test_signed_distances_are_those_of_every_triangle_and_ray_parity(name, jit, monkeypatch):
    monkeypatch.setenv(JIT_ENV, jit)
    mesh = _mesh(name)
    surface = _surface.surface_of(mesh)
    assert surface is not None
    pts = _points(mesh, 1)
    got, closest, direction = _surface.signed_distances(surface, pts)
    want_abs, _near = mesh_oracle.unsigned_distances(mesh, pts)
    np.testing.assert_allclose(np.abs(got), want_abs, rtol=0, atol=1e-12)
    # The closest point is on the surface, at that distance from the point.
    np.testing.assert_allclose(np.linalg.norm(pts - closest, axis=1), want_abs, atol=1e-12)
    assert mesh_oracle.unsigned_distances(mesh, closest)[0].max() < 1e-12
    np.testing.assert_allclose(np.linalg.norm(direction, axis=1), 1.0, atol=1e-12)
    # Sign: ray parity, where the point is not on the surface.
    off = want_abs > 1e-7
    inside = np.asarray(mesh.contains(pts[off]), dtype=bool)
    assert (got[off] < 0).tolist() == inside.tolist()
    assert 0 < int(inside.sum()) < int(off.sum())  # both kinds occur


@pytest.mark.parametrize("name", ["frame", "torus"])
def test_moving_towards_the_closest_point_lowers_the_distance_by_as_much(name):
    # On the segment from a point to its closest surface point that point stays the
    # closest: moving a point by h < |s(p)| towards it changes s(p) by h towards 0,
    # outside (against u, the direction of increasing s) and inside (along u).
    # Checks distance, sign and direction together.
    mesh = _mesh(name)
    surface = _surface.surface_of(mesh)
    assert surface is not None
    pts = _points(mesh, 2)
    s, _q, u = _surface.signed_distances(surface, pts)
    far = np.abs(s) > 1e-4
    step = 0.5 * s[far]  # towards the closest point: against u outside, along it inside
    moved, _q2, _u2 = _surface.signed_distances(surface, pts[far] - step[:, None] * u[far])
    np.testing.assert_allclose(moved, s[far] - step, atol=1e-12)
    assert (s[far] < 0).any() and (s[far] > 0).any()


def test_compiled_and_numpy_paths_give_the_same_answers(monkeypatch):
    assert compiled("ik._surface_jit") is not None  # numba is a dependency
    for name in ("frame", "torus"):
        surface = _surface.surface_of(_mesh(name))
        assert surface is not None
        pts = _points(_mesh(name), 3)
        monkeypatch.setenv(JIT_ENV, "0")
        ref = _surface.signed_distances(surface, pts)
        monkeypatch.setenv(JIT_ENV, "1")
        got = _surface.signed_distances(surface, pts)
        for a, b in zip(got, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)


@pytest.mark.parametrize("jit", ["0", "1"])
def test_the_winding_number_fallback_decides_as_the_pseudo_normals(jit, monkeypatch):
    # With every sign test counted as undecided, the winding number decides each
    # point: the same signs as the pseudo-normals give off the surface.
    monkeypatch.setenv(JIT_ENV, jit)
    mesh = _mesh("l_block")
    surface = _surface.surface_of(mesh)
    assert surface is not None
    pts = _points(mesh, 4)
    want = _surface.signed_distances(surface, pts)[0]
    monkeypatch.setattr(_surface, "AMBIGUOUS", 10.0)
    got = _surface.signed_distances(surface, pts)[0]
    off = np.abs(want) > 1e-9
    np.testing.assert_array_equal(got[off], want[off])


def test_inverted_winding_is_turned_outward_and_inconsistent_winding_gives_none():
    mesh = _mesh("frame")
    pts = _points(mesh, 5)
    surface = _surface.surface_of(mesh)
    flipped = trimesh.Trimesh(mesh.vertices, mesh.faces[:, ::-1], process=False)
    inverted = _surface.surface_of(flipped)
    assert surface is not None and inverted is not None
    np.testing.assert_allclose(
        _surface.signed_distances(inverted, pts)[0],
        _surface.signed_distances(surface, pts)[0],
        atol=1e-15,
    )
    faces = np.array(mesh.faces)
    faces[0] = faces[0, ::-1]  # one triangle turned: the winding is inconsistent
    broken = trimesh.Trimesh(mesh.vertices, faces, process=False)
    assert _surface.surface_of(broken) is None


def test_sphere_distances_are_the_centre_distance_less_the_radius():
    mesh = _mesh("torus")
    surface = _surface.surface_of(mesh)
    assert surface is not None
    centres = _points(mesh, 6)
    radius = 0.012
    d, on_sphere, closest, u = _surface.sphere_distances(surface, centres, radius)
    s = mesh_oracle.signed_distances(mesh, centres)
    off = np.abs(s) > 1e-7
    np.testing.assert_allclose(d[off], s[off] - radius, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(on_sphere - centres, axis=1), radius, atol=1e-12)
    # The witness point on the sphere is the one nearest the surface (or deepest inside).
    np.testing.assert_allclose(on_sphere, centres - radius * u, atol=0)
    assert np.all(np.linalg.norm(closest - centres, axis=1) <= np.abs(s) + 1e-12)
