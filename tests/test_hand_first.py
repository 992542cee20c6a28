"""The hand-first search's shortcuts against the full computation, and its touchability map."""

from __future__ import annotations

import math

import coal
import numpy as np
import pytest

from handgrasp import hand_grasps, objects
from handgrasp.ik import pinocchio_backend
from handgrasp.ik.collision import object_geometry
from handgrasp.polyhedron import Polyhedron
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
    """Every sample centre against every piece with coal, no bounds."""
    geo = object_geometry(poly.mesh)
    tris = np.asarray(poly.mesh.triangles)
    normals = poly.normals[poly.triangle_faces]
    bary = hand_grasps._TOUCH_SAMPLES
    sphere = coal.Sphere(radius)
    out = np.zeros(len(tris), dtype=bool)
    for t, (tri, n) in enumerate(zip(tris, normals, strict=True)):
        for w in bary:
            centre = w @ tri + radius * n
            place = coal.Transform3s(np.eye(3), centre)
            least = min(
                coal.distance(
                    sphere,
                    place,
                    piece,
                    coal.Transform3s(),
                    coal.DistanceRequest(),
                    coal.DistanceResult(),
                )
                for piece in geo.pieces
            )
            if least > -tolerance:
                out[t] = True
                break
    return out


@pytest.mark.parametrize(
    ("name", "scale", "mixed"), [("frame", 1.0, True), ("l_block", 2.0, False)]
)
def test_touchable_triangles_against_every_piece_measured(name, scale, mixed):
    # Non-convex objects (decomposed): the bounds only skip pieces, the answer is
    # that of measuring every sample centre against every piece. On the frame x1
    # the inner corners are creases a 12 mm fingertip does not fit in.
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
