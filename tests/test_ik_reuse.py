"""What the IK reads in place or computes once, against fresh computations.

In-place views of Pinocchio's placement vectors against the bindings' per-element
reads; the judge of a converged descent (kinematics and distances reused) against
a fresh judge; the rigid palm fit with its target-free terms computed once against
the formula computed in full and against scipy's weighted alignment. Fixed seeds.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from handgrasp.ik._placements import placement_rows
from handgrasp.ik.collision import CollisionChecker
from handgrasp.ik.pinocchio_backend import PinocchioHandModel
from tests.ik_fixtures import box_mesh, hand, random_q


def test_frame_rows_follow_every_update() -> None:
    pm = PinocchioHandModel.for_hand(hand())
    rows = pm.frame_rows
    assert rows is not None
    assert rows.shape == (pm.model.nframes, 3, 4)
    assert not rows.flags.writeable
    rng = np.random.default_rng(5)
    for _ in range(10):
        pin.framesForwardKinematics(pm.model, pm.data, random_q(pm, rng))
        ref = np.array([pm.data.oMf[k].homogeneous[:3] for k in range(pm.model.nframes)])
        assert np.array_equal(rows, ref)


def test_geometry_rows_follow_every_update() -> None:
    pm = PinocchioHandModel.for_hand(hand())
    checker = CollisionChecker.for_hand(hand(), pm.model, box_mesh())
    gdata = checker.create_data()
    rng = np.random.default_rng(6)
    for _ in range(10):
        pin.framesForwardKinematics(pm.model, pm.data, random_q(pm, rng))
        checker.update(pm.model, pm.data, gdata)
        ref = np.array([gdata.oMg[k].homogeneous for k in range(checker.n_hand)])
        frames = checker.hand_frames(gdata)
        assert np.array_equal(frames, ref)
        assert frames.flags.c_contiguous and not frames.flags.writeable


def test_tip_poses_equal_per_frame_reads() -> None:
    pm = PinocchioHandModel.for_hand(hand())
    rng = np.random.default_rng(7)
    other = pm.model.createData()  # a data of its own is read frame by frame
    for _ in range(10):
        q = random_q(pm, rng)
        pos, axes = pm.tip_poses(pm.data, q)
        pos_other, axes_other = pm.tip_poses(other, q)
        pin.framesForwardKinematics(pm.model, pm.data, q)
        ref_pos = np.array([pm.data.oMf[f].translation for f in pm.tip_frames])
        ref_axes = np.array(
            [pm.data.oMf[f].rotation @ a for f, a in zip(pm.tip_frames, pm.pad_axes, strict=True)]
        )
        assert np.array_equal(pos, ref_pos) and np.array_equal(axes, ref_axes)
        assert np.array_equal(pos_other, ref_pos) and np.array_equal(axes_other, ref_axes)


def test_elements_off_one_stride_give_none() -> None:
    pm = PinocchioHandModel.for_hand(hand())
    oMf = pm.data.oMf
    assert placement_rows([oMf[0], oMf[0], oMf[0]], 3, pm.data) is None  # one element thrice
    assert placement_rows([oMf[3], oMf[2], oMf[1]], 3, pm.data) is None  # descending
    assert placement_rows([oMf[0], oMf[1], oMf[3]], 3, pm.data) is None  # a gap
    assert placement_rows(oMf, 0, pm.data) is None
    rows = placement_rows([oMf[2], oMf[3], oMf[4]], 3, pm.data)  # a run of the vector
    assert rows is not None and np.array_equal(rows, pm.frame_rows[2:5])


def test_jacobian_kinematics_place_frames_as_forward_kinematics() -> None:
    # The judge after a converged descent reads the frames and joints that
    # computeJointJacobians + updateFramePlacements left: they must be those of
    # framesForwardKinematics, bit for bit.
    pm = PinocchioHandModel.for_hand(hand())
    model = pm.model
    ref, jac = model.createData(), model.createData()
    rng = np.random.default_rng(9)
    for _ in range(50):
        q = random_q(pm, rng)
        q[3:7] *= 1.0 + rng.normal(scale=1e-9)  # a quaternion a little off unit, as in the loop
        pin.framesForwardKinematics(model, ref, q)
        pin.computeJointJacobians(model, jac, q)
        pin.updateFramePlacements(model, jac)
        for k in range(model.nframes):
            assert np.array_equal(ref.oMf[k].homogeneous, jac.oMf[k].homogeneous)
        for k in range(model.njoints):
            assert np.array_equal(ref.oMi[k].homogeneous, jac.oMi[k].homogeneous)


def _fields(res):
    return (
        res.feasible,
        res.reasons,
        dict(res.tip_error_mm),
        dict(res.pad_angle_deg),
        repr(res.min_distance_mm),  # nan without an object
        res.joint_margin_rad,
        res.palm_position.tolist(),
        res.palm_quaternion_wxyz.tolist(),
        dict(res.joints),
    )


def test_placed_judge_equals_a_fresh_judge() -> None:
    """After a converged descent the judge reuses the kinematics and distances: the same verdict
    as judging that q afresh (box x2 with collisions, and reachable targets; fixed seeds)."""
    from handgrasp.hand_grasps import configuration_of
    from handgrasp.ik import solve_grasp_ik
    from handgrasp.ik.pinocchio_backend import (
        GraspTargets,
        _evaluate,
        _Settings,
        _solve_from,
        _Workspace,
        evaluate,
        warm_starts,
    )
    from handgrasp.ik.tolerances import IKTolerances
    from tests.ik_fixtures import IDENTITY, reachable_grasps
    from tests.test_ik import _candidate_grasps

    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    mesh = box_mesh().apply_scale(2.0)
    tol = IKTolerances()
    problems = []
    for p, n in _candidate_grasps(mesh, 8, seed=11):
        found = solve_grasp_ik(h, p, n, 0.36, obstacle=mesh)
        if found.feasible:  # a start at the solution converges in contact with the box
            problems.append((mesh, p, n, dict(found.assignment), [configuration_of(pm, found)]))
    problems += [(None, g.contacts, g.normals, IDENTITY, []) for g in reachable_grasps(h, 6, 3)]
    placed = {True: 0, False: 0}
    for i, (obstacle, p, n, assignment, given) in enumerate(problems):
        checker = CollisionChecker.for_hand(h, pm.model, obstacle)
        targets = GraspTargets.build(h, p, n, 0.36, assignment)
        work = _Workspace(pm, checker)
        starts = given + [q0 for _, q0 in warm_starts(pm, targets, np.random.default_rng(i), 3)]
        for q0 in starts:
            q, _its = _solve_from(pm, q0, targets, checker, tol, _Settings(60), work)
            if work.placed is not q:
                continue
            kw = {"backend": "pinocchio", "iterations": 0, "time_ms": 0.0}
            got = _evaluate(
                pm, q, targets, checker, tol, **kw, starts=1, gdata=work.gdata, placed=True
            )
            pin.framesForwardKinematics(pm.model, pm.data, pin.neutral(pm.model))  # elsewhere
            fresh = evaluate(pm, q, targets, checker, tol, **kw)
            assert _fields(got) == _fields(fresh)
            placed[obstacle is not None] += 1
    assert placed[True] >= 2 and placed[False] >= 3


def test_rigid_fit_equals_the_full_formula_and_scipy() -> None:
    from scipy.spatial.transform import Rotation

    from handgrasp.ik.pinocchio_backend import _FitSource, _kabsch_fit

    rng = np.random.default_rng(10)
    for trial in range(40):
        src = rng.normal(scale=0.05, size=(8, 3))
        w = rng.uniform(0.1, 1.0, size=8)
        if trial % 4 == 0:
            w[[1, 5]] = 0.0  # an inactive finger
        true = Rotation.random(random_state=trial).as_matrix()
        dst = src @ true.T + rng.normal(scale=0.02, size=3) + rng.normal(scale=1e-3, size=(8, 3))
        if trial % 5 == 0:
            dst = -dst  # a reflection fits best: the determinant correction
        rot, trans = _kabsch_fit(_FitSource(src, w), dst)
        # The formula computed in full from src, dst and w.
        wn = w / w.sum()
        cs, cd = wn @ src, wn @ dst
        h = (src - cs).T @ ((dst - cd) * wn[:, None])
        u, _, vt = np.linalg.svd(h)
        d = np.sign(np.linalg.det(vt.T @ u.T))
        ref = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        assert np.array_equal(rot, ref) and np.array_equal(trans, cd - ref @ cs)
        # An independent weighted alignment (about the weighted centroids).
        other, _ = Rotation.align_vectors(dst - cd, src - cs, weights=wn)
        np.testing.assert_allclose(rot, other.as_matrix(), atol=1e-9)
        assert np.linalg.det(rot) > 0.0
