"""The IK verdict's cheaper reads give what the full queries give.

- ``hand_object_least_named`` / ``finger_finger_named`` (what
  :func:`~handgrasp.ik.pinocchio_backend._evaluate` reads) against
  ``hand_object_least`` / ``finger_finger`` (the :class:`Proximity` queries,
  themselves checked against measuring every pair in test_collision_pieces),
  on a decomposed object with mesh tips and on a convex one, both JIT paths;
- a verdict given the kinematic reasons already computed for its q is the
  verdict that computes them;
- the compiled-kernel switch is read once per placement update.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from handgrasp import objects
from handgrasp._fc3 import JIT_ENV, compiled
from handgrasp.ik.collision import CollisionChecker
from handgrasp.ik.pinocchio_backend import (
    GraspTargets,
    PinocchioHandModel,
    _evaluate,
    _kinematic_reasons,
)
from handgrasp.ik.tolerances import IKTolerances
from handgrasp.polyhedron import Polyhedron
from tests.ik_fixtures import IDENTITY, box_mesh, hand, random_configurations


def _cases():
    """(centre, checker) on the frame x1.5 (pieces, mesh tips) and a 12 x 10 x 8 cm box."""
    base = objects.get("frame")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    pm = PinocchioHandModel.for_hand(hand())
    box = box_mesh().apply_scale(2.0)
    return pm, [
        (poly.mesh.centroid, CollisionChecker.for_hand(hand(), pm.model, poly.mesh)),
        (box.centroid, CollisionChecker.for_hand(hand(), pm.model, box)),
    ]


@pytest.mark.parametrize("jit", ["1", "0"])
def test_named_reads_are_the_names_and_distances_of_the_full_queries(jit, monkeypatch):
    monkeypatch.setenv(JIT_ENV, jit)
    pm, cases = _cases()
    data = pm.model.createData()
    deep_seen = tips_seen = ff_seen = 0
    for centre, checker in cases:
        gdata = checker.create_data()
        tip_names = {checker.hand_names[g] for g in checker.mesh_tips}
        for q in random_configurations(pm, centre, 3, 16):
            pin.forwardKinematics(pm.model, data, q)
            for margin, below in ((0.05, -1e-3), (0.05, 0.0), (2e-3, -5e-4), (0.01, 0.05)):
                checker.update(pm.model, data, gdata)
                least, deep = checker.hand_object_least(gdata, margin, below)
                checker.update(pm.model, data, gdata)  # afresh: nothing measured yet
                got_least, named = checker.hand_object_least_named(gdata, margin, below)
                assert got_least == least
                assert named == [(p.name, p.distance) for p in deep]
                deep_seen += len(named)
                tips_seen += sum(name in tip_names for name, _d in named)
            for margin in (-1e-3, 0.0, 2e-3):
                checker.update(pm.model, data, gdata)
                want = [(p.name, p.distance) for p in checker.finger_finger(gdata, margin)]
                checker.update(pm.model, data, gdata)
                assert checker.finger_finger_named(gdata, margin) == want
                ff_seen += len(want)
    assert deep_seen > 0 and tips_seen > 0 and ff_seen > 0  # every kind of entry was compared


@pytest.mark.parametrize("jit", ["1", "0"])
def test_a_verdict_given_its_kinematic_reasons_is_the_verdict(jit, monkeypatch):
    monkeypatch.setenv(JIT_ENV, jit)
    pm, cases = _cases()
    tol = IKTolerances()
    rng = np.random.default_rng(8)
    for centre, checker in cases:
        gdata = checker.create_data()
        for q in random_configurations(pm, centre, 4, 8):
            contacts = np.asarray(centre) + rng.uniform(-0.04, 0.04, (4, 3))
            normals = rng.normal(size=(4, 3))
            normals /= np.linalg.norm(normals, axis=1)[:, None]
            targets = GraspTargets.build(hand(), contacts, normals, 0.5, IDENTITY)
            common = {"backend": "pinocchio", "iterations": 3, "time_ms": 0.0, "starts": 1}
            want = _evaluate(
                pm, q, targets, checker, tol, gdata=gdata, placed=False, **common
            ).to_json()
            kin = _kinematic_reasons(pm, q, targets, tol)  # leaves q's kinematics in pm.data
            got = _evaluate(
                pm, q, targets, checker, tol, gdata=gdata, placed=False, kinematic=kin, **common
            ).to_json()
            assert got == want


def test_the_kernel_switch_is_read_once_per_update(monkeypatch):
    pm, cases = _cases()
    checker = cases[0][1]
    data = pm.model.createData()
    pin.forwardKinematics(pm.model, data, pin.neutral(pm.model))
    gdata = checker.create_data()
    monkeypatch.setenv(JIT_ENV, "0")
    checker.update(pm.model, data, gdata)
    assert checker._collide(gdata) is None
    monkeypatch.setenv(JIT_ENV, "1")
    assert checker._collide(gdata) is None  # the same placements: as read at their update
    checker.update(pm.model, data, gdata)
    assert checker._collide(gdata) is compiled("ik._collide_jit")
