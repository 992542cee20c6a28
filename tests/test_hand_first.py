"""The hand-first search's shortcuts against the full computation, and its touchability map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handgrasp import hand_grasps, objects
from handgrasp.ik import pinocchio_backend
from handgrasp.polyhedron import Polyhedron
from tests import mesh_oracle
from tests.ik_fixtures import hand
from tests.test_ranking import _recheck_configuration

MU = 0.36


def _poly(name: str, scale: float) -> Polyhedron:
    base = objects.get(name)
    return Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)


def _fields(h: hand_grasps.HandInitial) -> tuple:
    return (h.contacts, h.normals, h.faces, h.fourth, h.fourth_face, h.roles, h.q, h.margin)


def test_slide_precheck_finds_what_judging_after_the_descent_finds(monkeypatch):
    # SLIDE_PRECHECK judges a slide's contacts before its final (collision) descent
    # and skips the descent when they would be discarded; the reference descends
    # every slide and judges afterwards. The grasps found must be the same, field
    # for field and in order, and the shortcut must have run fewer final descents.
    # (The ovoid x2.5: the 43rd placement slid gives a grasp.)
    poly = _poly("pentakis60", 2.5)
    real = pinocchio_backend._solve_from
    runs: dict[bool, tuple[list, int]] = {}
    for flag in (False, True):
        finals: list[int] = []

        def counted(pm, q, targets, checker, *rest, _finals=finals):
            if checker is not None:
                _finals.append(1)
            return real(pm, q, targets, checker, *rest)

        monkeypatch.setattr(hand_grasps, "SLIDE_PRECHECK", flag)
        monkeypatch.setattr(pinocchio_backend, "_solve_from", counted)
        found = hand_grasps.sample_hand_grasps(
            poly, MU, hand(), np.random.default_rng(0), count=50, refine=45
        )
        runs[flag] = (found, len(finals))
    full, short = runs[False][0], runs[True][0]
    assert len(full) >= 1
    assert len(full) == len(short)
    for a, b in zip(full, short, strict=True):
        for x, y in zip(_fields(a), _fields(b), strict=True):
            assert np.array_equal(np.asarray(x), np.asarray(y))
    assert runs[False][1] == 45
    assert runs[True][1] < runs[False][1]
    for x in short:  # the configurations found touch their four contacts (yourdfpy)
        chk = _recheck_configuration(x, poly)
        assert max(chk.tip_error_m.values()) < 1.5e-3, chk
        assert max(chk.pad_angle_rad.values()) < math.atan(MU) + 1e-3, chk
        assert chk.max_depth_m < 2e-3, chk


def _touchable_oracle(poly: Polyhedron, radius: float, tolerance: float) -> np.ndarray:
    """Every sample centre's brute-force signed distance to the mesh (tests.mesh_oracle)."""
    tris = np.asarray(poly.mesh.triangles)
    normals = poly.normals[poly.triangle_faces]
    bary = hand_grasps._TOUCH_SAMPLES
    centres = np.einsum("sc,mcd->msd", bary, tris) + radius * normals[:, None]
    sd = mesh_oracle.signed_distances(poly.mesh, centres.reshape(-1, 3))
    return np.asarray((sd - radius > -tolerance).reshape(len(tris), -1).any(axis=1))


@pytest.mark.parametrize(
    ("name", "scale", "mixed"), [("frame", 1.0, True), ("l_block", 2.0, False)]
)
def test_touchable_triangles_against_the_mesh_measured_by_brute_force(name, scale, mixed):
    # Non-convex objects: a fingertip is measured against the mesh itself (as the
    # IK's test does), the answer that of the brute-force signed distance of every
    # sample centre. On the frame x1 the hole is narrower than a 12 mm fingertip.
    poly = _poly(name, scale)
    radius, tolerance = hand().tip_radius, 1e-3
    got = hand_grasps.touchable_triangles(poly, radius, tolerance)
    want = _touchable_oracle(poly, radius, tolerance)
    assert got.shape == (len(poly.mesh.faces),)
    np.testing.assert_array_equal(got, want)
    assert got.any()
    assert got.all() != mixed
    # A larger tolerance never makes a triangle untouchable.
    looser = hand_grasps.touchable_triangles(poly, radius, 5e-3)
    assert np.all(looser[got])


def test_touchable_triangles_convex_object_is_touchable_everywhere():
    poly = _poly("box", 1.5)
    assert hand_grasps.touchable_triangles(poly, hand().tip_radius, 1e-3).all()
