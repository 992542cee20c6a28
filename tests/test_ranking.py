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
from handgrasp.ranking import DEFAULT_TOP, QUALITY_WEIGHTS, plan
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
    feasible = p.feasible
    assert all(
        a.quality["quality"] >= b.quality["quality"] - 1e-12
        for a, b in itertools.pairwise(feasible)
        if a.gaiting == b.gaiting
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


def test_hand_first_fallback_reaches_the_ovoid():
    # On the 60-face ovoid the geometric initial grasps give no grasp the
    # Allegro hand forms; the hand-first fallback (initial grasps taken from
    # four-finger configurations the IK verified) does. At x2.5 the ovoid is
    # 21 x 17.5 x 15 cm, sized for the Allegro hand's 5 cm finger spacing.
    base = objects.get("pentakis60")
    ovoid = Polyhedron.from_trimesh(base.mesh, scale=2.5, source=base.source)
    p = plan(ovoid, hand(), MU, top=8, rng=np.random.default_rng(0), workers=1)
    assert p.feasible, p.note
    for g in p.feasible:
        chk = check_independently(hand(), g.ik, g.contacts, g.normals, ovoid.mesh)
        assert max(chk.tip_error_m.values()) < 1.5e-3, chk
        assert max(chk.pad_angle_rad.values()) < math.atan(MU) + 1e-3, chk
        assert chk.joint_violation_rad < 1e-5
        assert chk.max_depth_m < 2e-3, chk
        for k in range(4):
            rest = [j for j in range(4) if j != k]
            fc = force_closure(g.contacts[rest], g.normals[rest], MU).is_force_closure
            assert fc == (k in g.lift), (k, g.lift)
