"""The compiled IK iteration (``handgrasp.ik._step_jit``) against the NumPy path.

The reference is the NumPy code of :mod:`handgrasp.ik.pinocchio_backend`
(``_step_numpy`` and the tip terms of ``_solve_from`` with ``HANDGRASP_JIT=0``),
itself checked against finite differences in ``tests/test_ik_rows.py``.
Random configurations, targets and near pairs with fixed seeds; whole solves
with both paths must give the same outcomes.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from handgrasp._fc3 import JIT_ENV
from handgrasp.ik import _step_jit as kernels
from handgrasp.ik.pinocchio_backend import (
    GraspTargets,
    PinocchioHandModel,
    _Settings,
    _step_numpy,
    _Workspace,
    solve_pinocchio,
)
from handgrasp.ik.tolerances import IKTolerances
from tests.ik_fixtures import box_mesh, hand


def _state(pm: PinocchioHandModel, rng: np.random.Generator, active: tuple[bool, ...]):
    """A random configuration, its kinematics, and targets near the tips."""
    q = pin.neutral(pm.model)
    q[:3] = rng.normal(scale=0.05, size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(pm.lower, pm.upper)
    # Some joints exactly at a limit, so that the projection of the step is exercised.
    at = rng.choice(len(pm.lower), size=4, replace=False)
    q[7 + at[:2]] = pm.lower[at[:2]]
    q[7 + at[2:]] = pm.upper[at[2:]]
    data = pm.data
    pin.computeJointJacobians(pm.model, data, q)
    pin.updateFramePlacements(pm.model, data)
    layout = _Workspace(pm, None).rows(active)
    placements = np.array([data.oMf[f].homogeneous for f in layout.frames])
    m = len(layout.frames)
    centres = placements[:, :3, 3] + rng.normal(scale=0.01, size=(m, 3))
    inward = rng.normal(size=(m, 3))
    inward /= np.linalg.norm(inward, axis=1)[:, None]
    act = np.asarray(active)
    pad_axes = pm.pad_axes[act]
    # One pad exactly opposite its inward normal (the degenerate turn axis).
    world_pad = placements[0, :3, :3] @ pad_axes[0]
    inward[0] = -world_pad
    return q, data, layout, placements, centres, inward, pad_axes


def _numpy_terms(placements, centres, inward, pad_axes, theta_ok):
    pos = placements[:, :3, 3]
    pads = np.einsum("mij,mj->mi", placements[:, :3, :3], pad_axes)
    e = centres - pos
    e2 = (e * e).sum(axis=1)
    theta = np.arccos(np.clip((pads * inward).sum(axis=1), -1.0, 1.0))
    excess = float(np.maximum(theta - theta_ok, 0.0).sum())
    return pos, pads, e, theta, float(e2.sum()), math.sqrt(float(e2.max())), excess


def _near(pm: PinocchioHandModel, rng: np.random.Generator, count: int):
    joints = rng.integers(2, pm.model.njoints, size=count)
    others = np.where(rng.random(count) < 0.5, 0, rng.integers(2, pm.model.njoints, size=count))
    dirs = rng.normal(size=(count, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    return (
        rng.normal(scale=1e-3, size=count),
        rng.normal(scale=0.05, size=(count, 3)),
        rng.normal(scale=0.05, size=(count, 3)),
        dirs,
        joints.astype(np.int64),
        others.astype(np.int64),
    )


@pytest.mark.parametrize("active", [(True, True, True, True), (True, False, True, True)])
def test_compiled_step_equals_the_numpy_step(active):
    pm = PinocchioHandModel.for_hand(hand())
    s = _Settings()
    rng = np.random.default_rng(17)
    lower_in, upper_in = pm.lower + 1e-9, pm.upper - 1e-9
    checked = frozen = 0
    for trial in range(12):
        q, data, layout, placements, centres, inward, pad_axes = _state(pm, rng, active)
        alpha = rng.uniform(0.2, 0.5)
        theta_goal, theta_ok = 0.5 * alpha, alpha - 0.02
        m = len(placements)
        pos, pads, e, theta = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty(m)
        out = (pos, pads, e, theta)
        got = kernels.tip_terms(placements, centres, inward, pad_axes, theta_ok, *out)
        ref = _numpy_terms(placements, centres, inward, pad_axes, theta_ok)
        for a, b in zip((pos, pads, e, theta), ref[:4], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(got, ref[4:], rtol=1e-12, atol=1e-15)
        near = _near(pm, rng, trial % 4) if trial % 3 else None
        w_post = 0.02 if trial % 2 else 0.0
        q0_fingers = rng.uniform(pm.lower, pm.upper)
        want = _step_numpy(
            layout,
            data.J,
            pos,
            pads,
            e,
            theta,
            inward,
            near,
            pm,
            q,
            q0_fingers,
            w_post,
            s,
            (theta_goal, lower_in, upper_in),
        )
        params = np.array(
            [
                *(theta_goal, s.pad_weight, s.collision_safe, w_post),
                *(s.damping, s.damping_error, s.max_joint_step, s.max_palm_step),
            ]
        )
        no_near = (np.zeros(0), *[np.zeros((0, 3))] * 3, *[np.zeros(0, dtype=np.int64)] * 2)
        dq = np.empty(pm.model.nv)
        kernels.lm_step(
            data.J,
            pos,
            pads,
            e,
            theta,
            inward,
            layout.tip_mask,
            *(no_near if near is None else near),
            pm.support,
            q,
            q0_fingers,
            lower_in,
            upper_in,
            params,
            dq,
        )
        np.testing.assert_allclose(dq, want, rtol=1e-8, atol=1e-12)
        at_limit = (q[7:] <= lower_in) | (q[7:] >= upper_in)
        frozen += bool((at_limit & (want[6:] == 0.0)).any())  # exactly 0 only when frozen
        checked += 1
    assert checked == 12
    assert frozen > 0  # the projection at the limits was exercised
    assert (theta > theta_goal).any()


def test_solves_agree_on_both_paths(monkeypatch):
    """Whole solves with collisions: the same outcome, reasons and iterations on both paths."""
    from tests.test_ik import _candidate_grasps

    h = hand()
    mesh = box_mesh().apply_scale(2.0)
    tol = IKTolerances()
    outcomes = []
    for i, (p, n) in enumerate(_candidate_grasps(mesh, 6, seed=99)):
        targets = GraspTargets.build(h, p, n, 0.36, {r: k for k, r in enumerate(h.roles)})
        results = []
        for flag in ("1", "0"):
            monkeypatch.setenv(JIT_ENV, flag)
            results.append(
                solve_pinocchio(
                    h,
                    targets,
                    obstacle=mesh,
                    tolerances=tol,
                    rng=np.random.default_rng(i),
                    max_starts=3,
                    max_iterations=40,
                )
            )
        jit, ref = results
        assert jit.feasible == ref.feasible
        assert jit.reasons == ref.reasons
        assert jit.iterations == ref.iterations
        np.testing.assert_allclose(jit.palm_position, ref.palm_position, atol=1e-6)
        for name, value in ref.joints.items():
            assert abs(jit.joints[name] - value) < 1e-5
        outcomes.append(ref.feasible)
    assert len(outcomes) == 6
