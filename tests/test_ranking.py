"""plan(): ranking, lift promises, IK re-checks, worker independence."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from handgrasp import objects
from handgrasp.closure import force_closure
from handgrasp.exceptions import InvalidArgumentError, NotForceClosureError
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import DEFAULT_TOP, QUALITY_WEIGHTS, duplicate_of, plan
from tests.ik_fixtures import check_independently, hand

MU = 0.36
TOP = 5


@pytest.fixture(scope="module")
def box15() -> Polyhedron:
    base = objects.get("box")
    return Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)


@pytest.fixture(scope="module")
def plans(box15):
    one = plan(box15, hand(), MU, top=TOP, rng=np.random.default_rng(0), workers=1)
    two = plan(box15, hand(), MU, top=TOP, rng=np.random.default_rng(0), workers=2)
    return one, two


def test_feasible_first_and_some_reached(plans):
    p = plans[0]
    flags = [g.feasible for g in p.grasps]
    assert flags == sorted(flags, reverse=True)
    assert sum(flags) >= 2, [g.ik.reasons for g in p.grasps]
    assert [g.rank for g in p.grasps] == list(range(1, len(p.grasps) + 1))
    # Within a group (P4 face, assignment, lift set) of distinct grasps the spread
    # order keeps the quality order; no grasp duplicates an earlier one unless
    # only duplicates follow in its tier.
    faces = [p.candidates[g.candidate].face for g in p.grasps]
    for tier in {(g.feasible, g.gaiting) for g in p.grasps}:
        rows = [
            (g, f) for g, f in zip(p.grasps, faces, strict=True) if (g.feasible, g.gaiting) == tier
        ]
        dup = [
            duplicate_of(g, [h for h, _ in rows[:i]]) is not None for i, (g, _) in enumerate(rows)
        ]
        assert dup == sorted(dup)
        groups: dict = {}
        for (g, f), d in zip(rows, dup, strict=True):
            if not d:
                groups.setdefault((f, tuple(sorted(g.ik.assignment.items())), g.lift), []).append(g)
        for members in groups.values():
            assert all(
                (a.ik.badness(), -a.quality["quality"]) <= (b.ik.badness(), -b.quality["quality"])
                for a, b in itertools.pairwise(members)
            )


def test_feasible_grasps_pass_independent_fk(plans, box15):
    for g in plans[0].feasible:
        chk = check_independently(hand(), g.ik, g.contacts, g.normals, box15.mesh)
        assert max(chk.tip_error_m.values()) < 1.5e-3, chk
        assert max(chk.pad_angle_rad.values()) < math.atan(MU) + 1e-3, chk
        assert chk.joint_violation_rad < 1e-5
        assert chk.max_depth_m < 2e-3, chk


def test_lift_promises_are_exact_force_closure(plans):
    for g in plans[0].grasps:
        for k in range(4):
            rest = [j for j in range(4) if j != k]
            fc = force_closure(g.contacts[rest], g.normals[rest], MU).is_force_closure
            assert fc == (k in g.lift), (k, g.lift)


def test_independent_of_workers(plans):
    one, two = plans
    a, b = one.to_json(), two.to_json()
    for doc in (a, b):
        doc.pop("timings_s")
        for e in doc["ranking"]:
            e["ik"].pop("time_ms")
    assert a == b


def test_json_contract(plans):
    doc = plans[0].to_json()
    assert doc["schema"] == "handgrasp.plan/1" and next(iter(doc)) == "schema"
    for key in ("object", "mu", "contacts", "regions", "candidates", "hand", "ranking"):
        assert key in doc
    assert set(doc["hand"]) == {"name", "urdf", "tip_radius"}
    e = doc["ranking"][0]
    assert set(e) >= {"rank", "candidate", "contacts", "normals", "assignment", "lift"}
    assert set(e) >= {"feasible", "reasons", "ik", "quality"}
    assert set(e["ik"]) >= {"backend", "palm_pose", "joints", "tip_error_mm", "pad_angle_deg"}
    assert 0 <= e["candidate"] < len(doc["candidates"])
    assert math.isclose(sum(QUALITY_WEIGHTS.values()), 1.0)


def test_non_fc_contacts_raise(box15):
    with pytest.raises(NotForceClosureError):
        pts = [[0.06, 0.0, 0.0], [0.0, 0.045, 0.0], [0.0, 0.0, 0.0375]]
        plan(box15, hand(), MU, pts, top=1, workers=1)


def test_unreachable_object_is_a_normal_result():
    # At scale 1 the 8 cm box's P4 candidates crowd the initial contacts or are
    # out of the hand's reach: the plan says so instead of failing.
    tiny = Polyhedron.from_trimesh(objects.get("box").mesh, scale=0.3, source="tiny")
    p = plan(tiny, hand(), MU, top=2, workers=1)
    assert not p.feasible and p.note
    assert p.to_json()["ranking"] == [g.to_json() for g in p.grasps]


def test_bad_arguments(box15):
    with pytest.raises(InvalidArgumentError):
        plan(box15, hand(), MU, top=0)
    with pytest.raises(InvalidArgumentError):
        plan(box15, hand(), MU, backend="nope")
    assert DEFAULT_TOP >= 32


def test_cli_default_top_matches():
    from handgrasp import plan_command

    assert plan_command.DEFAULT_TOP == DEFAULT_TOP


def _check_grasps(p, mesh):
    for g in p.feasible:
        chk = check_independently(hand(), g.ik, g.contacts, g.normals, mesh)
        assert max(chk.tip_error_m.values()) < 1.5e-3, chk
        assert max(chk.pad_angle_rad.values()) < math.atan(MU) + 1e-3, chk
        assert chk.joint_violation_rad < 1e-5
        assert chk.max_depth_m < 2e-3, chk
        for k in range(4):
            rest = [j for j in range(4) if j != k]
            fc = force_closure(g.contacts[rest], g.normals[rest], MU).is_force_closure
            assert fc == (k in g.lift), (k, g.lift)


def _recheck_configuration(x, poly):
    """yourdfpy re-check of a HandInitial's configuration on its four contacts
    (the triple and ``fourth``), through the IK's result type."""
    from handgrasp.ik.collision import CollisionChecker
    from handgrasp.ik.pinocchio_backend import GraspTargets, PinocchioHandModel, evaluate
    from handgrasp.ik.tolerances import IKTolerances

    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    checker = CollisionChecker.for_hand(h, pm.model, poly.mesh)
    pts4 = np.vstack([x.contacts, x.fourth])
    nrm4 = np.vstack([x.normals, poly.normals[x.fourth_face]])
    targets = GraspTargets.build(h, pts4, nrm4, MU, x.assignment)
    res = evaluate(
        pm, x.q, targets, checker, IKTolerances(), backend="pinocchio", iterations=0, time_ms=0
    )
    return check_independently(h, res, pts4, nrm4, poly.mesh)


@pytest.fixture(scope="module")
def ovoid() -> Polyhedron:
    # The 60-face ovoid at x2.5: 14 x 11.7 x 9.8 cm, a size the Allegro hand
    # grasps with its fingertips.
    base = objects.get("pentakis60")
    return Polyhedron.from_trimesh(base.mesh, scale=2.5, source=base.source)


def test_plan_reaches_the_ovoid(ovoid):
    # The geometric initial grasp is held with thumb and two fingers first and
    # the P4 candidates are screened by the free finger's reach: every one of
    # them is a grasp the hand reaches.
    p = plan(ovoid, hand(), MU, top=8, rng=np.random.default_rng(0), workers=1)
    assert len(p.feasible) == len(p.grasps) == 8, [g.ik.reasons for g in p.grasps]
    assert all(g.gaiting for g in p.feasible)
    _check_grasps(p, ovoid.mesh)


def test_baseline_pipeline_misses_the_ovoid(ovoid):
    # Without the three-finger stage (P4 in score order around the geometric
    # grasp) the same object gives fewer grasps the hand reaches.
    held = plan(ovoid, hand(), MU, top=8, rng=np.random.default_rng(0), workers=1)
    plain = plan(
        ovoid,
        hand(),
        MU,
        top=8,
        rng=np.random.default_rng(0),
        workers=1,
        hold_initial=False,
        hand_first=False,
    )
    assert len(plain.feasible) < len(held.feasible)
    _check_grasps(plain, ovoid.mesh)


def test_hold_initial_grasp_is_reached(box15):
    from handgrasp.hand_grasps import find_hand_initial_grasps, hold_initial_grasp

    h = hand()
    triples = find_hand_initial_grasps(box15, MU, h, np.random.default_rng(0), count=6)
    held = [x for t in triples for x in hold_initial_grasp(box15, MU, h, t)]
    assert held
    for x in held:
        assert x.roles[0] == "thumb" and sorted(x.roles) == sorted(h.roles)
        assert force_closure(x.contacts, x.normals, MU).is_force_closure
        assert abs(x.margin - force_closure(x.contacts, x.normals, MU).margin) < 1e-9
        # The free finger's nearest surface point counts as a fourth "contact" here
        # only to run the shared independent check; its tip is not judged.
        chk = _recheck_configuration(x, box15)
        held_roles = x.roles[:3]
        assert max(chk.tip_error_m[r] for r in held_roles) < 1.5e-3, chk
        assert max(chk.pad_angle_rad[r] for r in held_roles) < math.atan(MU) + 1e-3, chk
        assert chk.joint_violation_rad < 1e-5
        assert chk.max_depth_m < 2e-3, chk


def test_user_contacts_are_held_when_the_hand_can(box15):
    from handgrasp.hand_grasps import find_hand_initial_grasps, reach_initial_grasp

    triple = find_hand_initial_grasps(box15, MU, hand(), np.random.default_rng(1), count=8)
    held = next(t for t in triple if reach_initial_grasp(box15, MU, hand(), t) is not None)
    p = plan(box15, hand(), MU, held, top=6, rng=np.random.default_rng(0), workers=1)
    assert p.feasible, p.note
    # The regions are those of the user's contacts (reordered thumb first).
    got = {tuple(np.round(c, 9)) for c in p.regions.contacts.points}
    want = {tuple(np.round(c, 9)) for c in box15.snap(held).points}
    assert got == want
    _check_grasps(p, box15.mesh)


def test_hand_first_grasps_are_reached(ovoid):
    # The hand-first fallback (initial grasps taken from four-finger
    # configurations the IK verified): each configuration it returns touches
    # all four contacts, checked independently with yourdfpy.
    from handgrasp.hand_grasps import sample_hand_grasps

    found = sample_hand_grasps(ovoid, MU, hand(), np.random.default_rng(0), count=1)
    assert found
    for x in found:
        assert force_closure(x.contacts, x.normals, MU).is_force_closure
        chk = _recheck_configuration(x, ovoid)
        assert max(chk.tip_error_m.values()) < 1.5e-3, chk
        assert max(chk.pad_angle_rad.values()) < math.atan(MU) + 1e-3, chk
        assert chk.max_depth_m < 2e-3, chk
