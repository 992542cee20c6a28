"""The held stage's cheaper holds: shared pair fits, the fingers' angle rule, the back-off."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handgrasp import hand_grasps, objects, planning
from handgrasp.ik.pinocchio_backend import (
    GraspTargets,
    PinocchioHandModel,
    solve_pinocchio,
    warm_starts,
)
from handgrasp.ik.tolerances import IKTolerances
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import initial_contacts
from tests.ik_fixtures import hand

MU = 0.36


def _poly(name: str, scale: float) -> Polyhedron:
    base = objects.get(name)
    return Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)


def _request(poly: Polyhedron) -> planning.PlanRequest:
    return planning.validate_request(
        poly, hand(), MU, None, top=32, backend="pinocchio", workers=1, initial_tries=3,
        max_assignments=2, max_starts=4, hand_first=True, hold_initial=True,
        time_budget=None, progress=None, stage_progress=None,
    )  # fmt: skip


def _pair_targets(poly: Polyhedron, triple) -> list[GraspTargets]:
    snapped = initial_contacts(poly, triple)
    order = hand_grasps._thumb_first(snapped.normals)
    pts, nrm = snapped.points[order], snapped.normals[order]
    return [
        GraspTargets.build(hand(), pts, nrm, MU, {"thumb": 0, a: 1, b: 2})
        for a, b in hand_grasps.TRIPLE_FINGER_PAIRS
    ]


@pytest.mark.parametrize(("name", "scale"), [("pentakis60", 2.0), ("frame", 1.5), ("box", 1.5)])
def test_rigid_fit_residuals_are_the_warm_starts_residuals(name, scale):
    # Reference: the IK's own warm_starts, one call per finger pair; its first start's
    # residual is the smallest over the postures. Same values up to rounding, and the
    # same order of the pairs (what hold_initial_grasp sorts by).
    poly = _poly(name, scale)
    pm = PinocchioHandModel.for_hand(hand())
    triples = planning.initial_triples(_request(poly), np.random.default_rng(4))
    assert triples
    for t in triples[:6]:
        targets = _pair_targets(poly, t)
        want = np.array(
            [warm_starts(pm, x, np.random.default_rng(0), len(hand().postures))[0][0]
             for x in targets]
        )  # fmt: skip
        got = hand_grasps.rigid_fit_residuals(pm, targets)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
        assert np.argsort(got, kind="stable").tolist() == np.argsort(want, kind="stable").tolist()
    assert hand_grasps.rigid_fit_residuals(pm, []).shape == (0,)


def test_shared_fits_hold_what_one_warm_start_call_per_pair_holds(monkeypatch):
    # SHARED_FITS off is main's ranking; the holds must be the same, field for field.
    poly = _poly("box", 1.5)
    triples = planning.initial_triples(_request(poly), np.random.default_rng(0))[:2]
    runs = {}
    for flag in (False, True):
        monkeypatch.setattr(hand_grasps, "SHARED_FITS", flag)
        runs[flag] = [
            hand_grasps.hold_initial_grasp(poly, MU, hand(), t, np.random.default_rng(1))
            for t in triples
        ]
    assert sum(len(h) for h in runs[False]) >= 1
    for a, b in zip(runs[False], runs[True], strict=True):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert x.roles == y.roles
            for f in ("contacts", "normals", "fourth", "q"):
                assert np.array_equal(getattr(x, f), getattr(y, f))
            assert (x.faces, x.fourth_face, x.margin) == (y.faces, y.fourth_face, y.margin)


def test_finger_cosines_against_a_loop_over_thumbs():
    # Oracle: per triple, the thumb is the contact whose largest cosine to the other two
    # normals is smallest (first on ties); the answer is the cosine of the other two.
    rng = np.random.default_rng(7)
    nrm = rng.normal(size=(300, 3, 3))
    nrm /= np.linalg.norm(nrm, axis=2, keepdims=True)
    got = hand_grasps.finger_cosines(nrm)
    for k in range(len(nrm)):
        worst = [max(float(nrm[k, i] @ nrm[k, j]) for j in range(3) if j != i) for i in range(3)]
        thumb = int(np.argmin(worst))
        i, j = (x for x in range(3) if x != thumb)
        assert got[k] == pytest.approx(float(nrm[k, i] @ nrm[k, j]), abs=1e-12)
    # A thumb against two parallel fingers, and against fingers 90 deg apart.
    z = np.array([0.0, 0.0, 1.0])
    x = np.array([1.0, 0.0, 0.0])
    two = np.array([[-z, z, z], [-(x + z) / math.sqrt(2), x, z]])
    assert hand_grasps.finger_cosines(two) == pytest.approx([1.0, 0.0], abs=1e-12)


def _wide(poly: Polyhedron, seed: int) -> tuple[planning.PlanRequest, planning.SearchState, list]:
    req = _request(poly)
    state = planning.SearchState()
    planning._triples(req, state, np.random.default_rng(seed))
    narrow = planning.pool_fingers(state.triples).tolist()
    return req, state, narrow


def test_pool_fingers_is_the_angle_of_each_triple():
    poly = _poly("pentakis60", 2.0)
    _req, state, narrow = _wide(poly, 0)
    limit = math.radians(planning.FINGER_ANGLE_DEG)
    for t, ok in zip(state.triples, narrow, strict=True):
        snapped = initial_contacts(poly, t)
        order = hand_grasps._thumb_first(snapped.normals)
        n = snapped.normals[order]
        angle = math.acos(max(-1.0, min(1.0, float(n[1] @ n[2]))))
        assert ok == (angle <= limit)
    assert True in narrow and False in narrow
    assert planning.pool_fingers([]).shape == (0,)


@pytest.mark.parametrize("flag", [True, False])
def test_triples_with_wide_fingers_are_not_held(monkeypatch, flag):
    # pentakis60 x2.0: with FINGER_ANGLE_TEST the held stage asks only for the triples
    # whose finger normals lie within FINGER_ANGLE_DEG (and have room); the others are
    # counted and named in the note. Off: every triple with room is asked (main).
    poly = _poly("pentakis60", 2.0)
    req, state, narrow = _wide(poly, 0)
    roomy = planning.pool_room(req, state.triples).tolist()
    asked: list = []

    def no_hold(_req, triple, _gen, faces=None):
        asked.append(triple)
        return None

    monkeypatch.setattr(planning, "FINGER_ANGLE_TEST", flag)
    monkeypatch.setattr(planning, "held_grasp", no_hold)
    planning._held_auto(req, state, np.random.default_rng(1))
    first = [i for i, t in enumerate(state.triples) if any(t is a for a in asked)]
    want = [i for i, (r, n) in enumerate(zip(roomy, narrow, strict=True)) if r and (n or not flag)]
    assert first == want
    assert state.hold_tried == len(asked) + state.no_room + state.wide_fingers
    named = [n for n in state.notes if "FINGER_ANGLE_TEST" in n]
    if flag:
        assert state.wide_fingers >= sum(r and not n for r, n in zip(roomy, narrow, strict=True))
        assert state.wide_fingers > 0
        assert any(f"{state.wide_fingers} of the {state.hold_tried}" in n for n in named)
    else:
        assert state.wide_fingers == 0 and not named


def test_wide_finger_triples_skipped_are_not_held_by_any_finger_pair():
    # What the rule relies on, on pentakis60 x2.0: the first triples it skips are held
    # by no finger pair of TRIPLE_FINGER_PAIRS (3 IK starts each, not only the two
    # best-fitting pairs that hold_initial_grasp probes).
    poly = _poly("pentakis60", 2.0)
    _req, state, narrow = _wide(poly, 0)
    skipped = [t for t, ok in zip(state.triples, narrow, strict=True) if not ok]
    assert skipped
    gen = np.random.default_rng(2)
    for t in skipped[:2]:
        for targets in _pair_targets(poly, t):
            res = solve_pinocchio(
                hand(), targets, obstacle=poly.mesh, tolerances=IKTolerances(), rng=gen,
                max_starts=3,
            )  # fmt: skip
            assert not res.feasible


def test_back_off_centres_first_gives_the_offsets_of_testing_every_point(monkeypatch):
    # The pipelined centres-first back-off against testing every point at each step
    # (main's loop, BACKOFF_CENTRES_FIRST off) and against a per-placement loop, on a
    # non-convex mesh (the frame x1.5): placements starting inside it, across it and
    # outside it, some never getting out within BACKOFF_STEPS.
    poly = _poly("frame", 1.5)
    rng = np.random.default_rng(3)
    n = 90
    body = rng.normal(scale=0.02, size=(n, 20, 3))
    rot = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    lo, hi = poly.mesh.bounds
    trans = rng.uniform(lo, hi, size=(n, 3))
    trans[:15] = poly.mesh.centroid
    trans[-15:] = hi + 0.2  # outside from the start
    approach = rot[:, :, 0] * rng.choice([0.0, 1.0], p=[0.1, 0.9], size=(n, 1))
    got = {}
    for flag in (True, False):
        monkeypatch.setattr(hand_grasps, "BACKOFF_CENTRES_FIRST", flag)
        got[flag] = hand_grasps._back_off(poly.mesh, rot, trans, body, approach, 4)
    assert np.array_equal(got[True], got[False])
    steps = np.zeros(n, dtype=int)
    for i in range(n):
        for _ in range(hand_grasps.BACKOFF_STEPS):
            off = steps[i] * hand_grasps.BACKOFF_STEP_M
            pts = body[i] @ rot[i].T + trans[i] - off * approach[i]
            if not poly.mesh.contains(pts).any():
                break
            steps[i] += 1
    np.testing.assert_allclose(got[True], steps * hand_grasps.BACKOFF_STEP_M, atol=1e-12)
    assert steps.min() == 0 and 0 < steps.max()
    assert (steps == hand_grasps.BACKOFF_STEPS).any()


def test_backoff_centres_first_finds_what_testing_every_point_finds(monkeypatch):
    poly = _poly("pentakis60", 2.5)
    runs = {}
    for flag in (False, True):
        monkeypatch.setattr(hand_grasps, "BACKOFF_CENTRES_FIRST", flag)
        tally: dict[str, int] = {}
        found = hand_grasps.sample_hand_grasps(
            poly, MU, hand(), np.random.default_rng(0), count=2, refine=12, tally=tally
        )
        runs[flag] = (found, tally)
    assert runs[False][1] == runs[True][1]
    assert len(runs[False][0]) == len(runs[True][0])
    for a, b in zip(runs[False][0], runs[True][0], strict=True):
        assert a.roles == b.roles and a.faces == b.faces
        assert np.array_equal(a.q, b.q) and np.array_equal(a.contacts, b.contacts)
