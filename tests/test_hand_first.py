"""The hand-first search's shortcuts against the full computation, and its touchability map."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from handgrasp import hand_grasps, objects
from handgrasp.closure import force_closure_triples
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
        monkeypatch.setattr(hand_grasps, "SLIDE_SCREEN", False)  # every placement slid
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


def _closing(hand_, pts: np.ndarray, nrm: np.ndarray) -> bool:
    """Reference: some thumb triple of the four contacts is spaced and force closure
    with SLIDE_SCREEN_MU times the friction."""
    roles = hand_.roles
    thumb = roles.index("thumb")
    spacing = 2.5 * hand_.tip_radius
    for a, b in itertools.combinations([k for k in range(4) if k != thumb], 2):
        tri = [thumb, a, b]
        p = pts[tri]
        if min(np.linalg.norm(p[i] - p[j]) for i, j in ((0, 1), (0, 2), (1, 2))) < spacing:
            continue
        mu = hand_grasps.SLIDE_SCREEN_MU * MU
        if force_closure_triples(p[None], nrm[tri][None], mu, margin=False).is_force_closure[0]:
            return True
    return False


def test_slide_screen_slides_only_closing_first_contacts_and_finds_a_subset(monkeypatch):
    # SLIDE_SCREEN: a placement is slid only when its first pad-fit contacts hold a
    # spaced triple, force closure with SLIDE_SCREEN_MU x mu (reference: _closing, each
    # triple tested on its own).
    # Off (main's behaviour) every placement tried is slid; on, exactly the placements
    # the reference accepts are, the tally counts them, and every grasp found is one
    # found with the screen off, field for field (the ovoid x2.5's 43rd placement
    # gives one). The first fits are the same computation either way.
    poly = _poly("pentakis60", 2.5)
    h = hand()
    real_slide, real_fit = hand_grasps._slide_to_surface, hand_grasps._pad_fit_points
    real_solve = pinocchio_backend._solve_from
    runs: dict[bool, tuple[list, list, list, dict]] = {}
    for flag in (False, True):
        firsts: list = []
        slid: list[bool] = []
        state = {"fits": 0, "solves": 0}

        def slide(*args, _slid=slid, _state=state, **kw):
            _state.update(fits=0, solves=0)
            out = real_slide(*args, **kw)
            _slid.append(_state["solves"] > 0)
            return out

        def fit(polyhedron, centres, axes, _firsts=firsts, _state=state):
            got = real_fit(polyhedron, centres, axes)
            if _state["fits"] == 0:
                _firsts.append(got)
            _state["fits"] += 1
            return got

        def solve(*args, _state=state):
            _state["solves"] += 1
            return real_solve(*args)

        monkeypatch.setattr(hand_grasps, "SLIDE_SCREEN", flag)
        monkeypatch.setattr(hand_grasps, "_slide_to_surface", slide)
        monkeypatch.setattr(hand_grasps, "_pad_fit_points", fit)
        monkeypatch.setattr(pinocchio_backend, "_solve_from", solve)
        tally: dict = {}
        found = hand_grasps.sample_hand_grasps(
            poly, MU, h, np.random.default_rng(0), count=50, refine=45, tally=tally
        )
        runs[flag] = (found, firsts, slid, tally)
    (full, firsts_off, slid_off, tally_off), (short, firsts_on, slid_on, tally_on) = (
        runs[False],
        runs[True],
    )
    assert len(firsts_off) == len(firsts_on) == 45
    for (p0, f0), (p1, f1) in zip(firsts_off, firsts_on, strict=True):
        assert np.array_equal(p0, p1) and np.array_equal(f0, f1)
    assert all(slid_off) and tally_off == {"tried": 45, "slid": 45, "screened": 0}
    want = [_closing(h, p, poly.normals[f]) for p, f in firsts_on]
    assert slid_on == want
    assert 0 < sum(want) < 45
    assert tally_on == {"tried": 45, "slid": sum(want), "screened": 45 - sum(want)}
    assert len(short) >= 1
    for a in short:
        assert any(
            all(np.array_equal(np.asarray(x), np.asarray(y))
                for x, y in zip(_fields(a), _fields(b), strict=True))
            for b in full
        )  # fmt: skip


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
