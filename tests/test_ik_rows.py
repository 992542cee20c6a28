"""The DLS loop's rows from the one WORLD-frame Jacobian, and the lazy judging of starts.

References: central finite differences of points carried by the joints
(through ``pinocchio.integrate``), an eager "judge every start in full" loop,
and fresh placement reads. Fixed seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from handgrasp.ik.collision import CollisionChecker, Proximity
from handgrasp.ik.pinocchio_backend import (
    GraspTargets,
    PinocchioHandModel,
    _collision_rows,
    _least_bad,
    _Settings,
    _solve_from,
    _Workspace,
    evaluate,
    solve_pinocchio,
    warm_starts,
)
from handgrasp.ik.tolerances import IKTolerances
from tests.ik_fixtures import box_mesh, hand, random_q


def _carried(pm: PinocchioHandModel, q: np.ndarray, joint: int, local: np.ndarray) -> np.ndarray:
    """World position of the point ``local`` fixed in joint ``joint``'s frame (0: the world)."""
    data = pm.model.createData()
    pin.forwardKinematics(pm.model, data, q)
    return np.asarray(data.oMi[joint].act(local))


def _fd_jacobian(pm: PinocchioHandModel, q: np.ndarray, joint: int, local: np.ndarray):
    """Central differences (3, nv) of a carried point along each velocity direction."""
    h = 1e-6
    cols = []
    for k in range(pm.model.nv):
        dq = np.zeros(pm.model.nv)
        dq[k] = h
        plus = _carried(pm, pin.integrate(pm.model, q, dq), joint, local)
        minus = _carried(pm, pin.integrate(pm.model, q, -dq), joint, local)
        cols.append((plus - minus) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("active", [(True, True, True, True), (True, False, True, True)])
def test_tip_and_pad_rows_match_finite_differences(active):
    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    work = _Workspace(pm, None)
    layout = work.rows(active)
    rng = np.random.default_rng(5)
    for _ in range(3):
        q = random_q(pm, rng)
        data = pm.data
        pin.computeJointJacobians(pm.model, data, q)
        pin.updateFramePlacements(pm.model, data)
        pos = np.array([data.oMf[f].translation for f in layout.frames])
        layout.coef.reshape(-1).put(layout.skew_flat, pos.take(layout.skew_src) * layout.skew_sign)
        n = layout.n_pos
        rows = (layout.coef[:n] @ data.J) * layout.mask[:n]
        for i, f in enumerate(layout.frames):
            joint = pm.model.frames[f].parentJoint
            local = np.asarray(pm.model.frames[f].placement.translation)
            ref = _fd_jacobian(pm, q, joint, local)
            np.testing.assert_allclose(rows[3 * i : 3 * i + 3], ref, atol=1e-6)
        # Pad rows: the angular rows of each tip's joint, masked by its support.
        for i, f in enumerate(layout.frames):
            joint = pm.model.frames[f].parentJoint
            ang = pin.getJointJacobian(pm.model, data, joint, pin.ReferenceFrame.WORLD)[3:]
            np.testing.assert_allclose(data.J[3:] * layout.tip_mask[i], ang, atol=1e-12)


def test_collision_rows_match_finite_differences():
    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    rng = np.random.default_rng(11)
    q = random_q(pm, rng)
    data = pm.data
    pin.computeJointJacobians(pm.model, data, q)
    pairs = [(5, 0), (9, 13), (17, 1), (3, 8)]  # (joint, other joint); 0: a fixed world point
    near, refs = [], []
    for joint, other in pairs:
        la, lb = rng.normal(scale=0.02, size=3), rng.normal(scale=0.02, size=3)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        pa = _carried(pm, q, joint, la)
        pb = _carried(pm, q, other, lb)
        near.append(Proximity("pair", 1e-3, pa, pb, d, joint, other))
        ref = d @ _fd_jacobian(pm, q, joint, la)
        if other != 0:
            ref = ref - d @ _fd_jacobian(pm, q, other, lb)
        refs.append(ref)
    rows = _collision_rows(
        pm,
        data.J,
        np.array([p.point for p in near]),
        np.array([p.other_point for p in near]),
        np.array([p.direction for p in near]),
        np.array([p.joint for p in near]),
        np.array([p.other_joint for p in near]),
    )
    np.testing.assert_allclose(rows, np.array(refs), atol=1e-6)


class _Judged:
    def __init__(self, badness: float) -> None:
        self.value = badness

    def badness(self) -> float:
        return self.value


def test_least_bad_matches_judging_every_start_in_full():
    rng = np.random.default_rng(3)
    saved = 0
    for _ in range(400):
        n = int(rng.integers(1, 7))
        full = [float(rng.integers(0, 4)) + float(rng.choice([0.0, 0.5])) for _ in range(n)]
        extra = [float(rng.integers(0, 3)) for _ in range(n)]  # collision reasons
        exact = [bool(rng.random() < 0.3) for _ in range(n)]
        judged = []
        for k in range(n):
            shown = full[k] if exact[k] else full[k] - extra[k]
            res = _Judged(full[k]) if exact[k] else None
            judged.append((shown, k + 1, np.zeros(1), res))
        calls = []

        def judge(q, k, full=full, calls=calls):
            calls.append(k)
            return _Judged(full[k - 1])

        got = _least_bad(judged, judge)
        # Eager reference: the first start of least full badness.
        ref = min(range(n), key=lambda k: (full[k], k))
        assert got.badness() == full[ref]
        if not exact[ref]:
            assert ref + 1 in calls  # the chosen start was judged in full
        assert len(calls) == len(set(calls)) <= n - sum(exact)
        saved += n - sum(exact) - len(calls)
    assert saved > 0  # some starts are never judged in full


def test_least_bad_keeps_the_first_of_equal_badness():
    judged = [
        (2.0, 1, np.zeros(1), _Judged(2.0)),
        (1.0, 2, np.zeros(1), None),
        (2.0, 3, np.zeros(1), _Judged(2.0)),
    ]
    # start 2 judged in full is as bad as start 1: start 1 (the first) wins
    assert _least_bad(judged, lambda q, k: _Judged(2.0)) is judged[0][3]
    inf = [(math.inf, 1, np.zeros(1), _Judged(math.inf))] * 2
    assert _least_bad(inf, lambda q, k: _Judged(0.0)) is inf[0][3]
    nan = [(math.nan, 1, np.zeros(1), None), (1.0, 2, np.zeros(1), _Judged(1.0))]
    assert _least_bad(nan, lambda q, k: _Judged(3.0)).badness() == 1.0


def test_solve_equals_judging_every_start_in_full():
    """solve_pinocchio's lazy judging returns what judging every start would."""
    from tests.test_ik import _candidate_grasps

    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    mesh = box_mesh().apply_scale(2.0)
    tol = IKTolerances()
    checker = CollisionChecker.for_hand(h, pm.model, mesh)
    compared = 0
    for i, (p, n) in enumerate(_candidate_grasps(mesh, 4, seed=99)):
        targets = GraspTargets.build(h, p, n, 0.36, {r: k for k, r in enumerate(h.roles)})
        got = solve_pinocchio(
            h,
            targets,
            obstacle=mesh,
            tolerances=tol,
            rng=np.random.default_rng(i),
            max_starts=3,
            max_iterations=30,
        )
        work = _Workspace(pm, checker)
        best = None
        for _, q0 in warm_starts(pm, targets, np.random.default_rng(i), 3):
            q, _its = _solve_from(pm, q0, targets, checker, tol, _Settings(30), work)
            res = evaluate(
                pm, q, targets, checker, tol, backend="pinocchio", iterations=0, time_ms=0.0
            )
            if best is None or res.badness() < best.badness():
                best = res
            if res.feasible:
                break
        assert best is not None
        assert got.feasible == best.feasible
        assert got.reasons == best.reasons
        np.testing.assert_array_equal(got.palm_position, best.palm_position)
        assert dict(got.joints) == dict(best.joints)
        compared += 1
    assert compared == 4


def test_hand_centres_follow_each_update():
    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    checker = CollisionChecker.for_hand(h, pm.model, None)
    gdata = checker.create_data()
    rng = np.random.default_rng(2)
    for _ in range(3):
        q = random_q(pm, rng)
        pin.framesForwardKinematics(pm.model, pm.data, q)
        checker.update(pm.model, pm.data, gdata)
        ref = np.array([gdata.oMg[i].translation for i in range(checker.n_hand)])
        first = checker.hand_centres(gdata)
        np.testing.assert_array_equal(first, ref)
        assert checker.hand_centres(gdata) is first  # read once per update


def test_near_arrays_are_the_proximity_lists():
    """near_arrays gives, row for row, hand_object + finger_finger's fields (box, random q)."""
    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    mesh = box_mesh().apply_scale(2.0)
    checker = CollisionChecker.for_hand(h, pm.model, mesh)
    gdata = checker.create_data()
    rng = np.random.default_rng(8)
    skip = checker.tips_of(["thumb", "index"])
    seen = 0
    for _ in range(40):
        q = random_q(pm, rng)
        q[:3] = rng.normal(scale=0.05, size=3)  # the palm about the box: many near pairs
        pin.framesForwardKinematics(pm.model, pm.data, q)
        for margin in (2e-3, 0.05):
            checker.update(pm.model, pm.data, gdata)
            got = checker.near_arrays(gdata, margin, skip=skip)
            checker.update(pm.model, pm.data, gdata)
            ref = checker.hand_object(gdata, margin, skip=skip)
            ref += checker.finger_finger(gdata, margin)
            if not ref:
                assert got is None
                continue
            assert got is not None
            dist, point, other, direction, joint, other_joint = got
            np.testing.assert_array_equal(dist, [p.distance for p in ref])
            np.testing.assert_array_equal(point, [p.point for p in ref])
            np.testing.assert_array_equal(other, [p.other_point for p in ref])
            np.testing.assert_array_equal(direction, [p.direction for p in ref])
            np.testing.assert_array_equal(joint, [p.joint for p in ref])
            np.testing.assert_array_equal(other_joint, [p.other_joint for p in ref])
            seen += len(ref)
    assert seen > 20
