"""Torque-limited load capacity: hand-computed cases, an exact-cone reference, Jacobians."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

import handgrasp as hg
from handgrasp.capacity import (
    GRAVITY,
    GRAVITY_DIRECTIONS,
    annotate_capacity,
    contact_jacobians,
    default_mass,
    load_capacity,
    plan_contact_forces,
    torque_limits,
)
from handgrasp.exceptions import InvalidArgumentError

MU = 0.5


def _antipodal(tau: float, lever: float = 1.0) -> hg.capacity.Capacity:
    """Two fingertips squeezing a box along x; each finger's Jacobian is lever * I."""
    points = np.array([[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0]])
    normals = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    jac = [lever * np.eye(3), lever * np.eye(3)]
    lims = [np.full(3, tau), np.full(3, tau)]
    return load_capacity(points, normals, MU, jac, lims, np.zeros(3))


def test_antipodal_pair_by_hand() -> None:
    # tau = J^T f = f: every force component is at most tau = 2 N.
    # Along the squeeze axis (+-x) one finger pushes alone: W = tau.
    # Across it (+-y, +-z) both fingers carry friction mu f_n <= mu tau each: W = 2 mu tau,
    # of which the inscribed 8-edge pyramid keeps at least cos(pi / 8).
    tau = 2.0
    cap = _antipodal(tau)
    np.testing.assert_allclose(cap.weight_n[:2], [tau, tau], rtol=1e-6)
    across = cap.weight_n[2:]
    exact = 2 * MU * tau
    assert np.all(across <= exact * (1 + 1e-6))
    assert np.all(across >= exact * math.cos(math.pi / 8) * (1 - 1e-6))
    assert cap.capacity_kg == pytest.approx(cap.weight_n.min() / GRAVITY)


def test_capacity_scales_with_lever_and_torque() -> None:
    base = _antipodal(1.0)
    # A 10x shorter lever (J = 0.1 I) lets the same torque push 10x harder.
    np.testing.assert_allclose(_antipodal(1.0, lever=0.1).weight_n, 10 * base.weight_n, rtol=1e-6)
    np.testing.assert_allclose(_antipodal(3.0).weight_n, 3 * base.weight_n, rtol=1e-6)


def test_more_edges_approach_exact() -> None:
    points = np.array([[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0]])
    normals = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    jac = [np.eye(3), np.eye(3)]
    lims = [np.ones(3), np.ones(3)]
    cap = load_capacity(points, normals, MU, jac, lims, np.zeros(3), edges=128)
    assert np.all(cap.weight_n[2:] >= 2 * MU * math.cos(math.pi / 128) * (1 - 1e-6))


def _certificate_ok(points, normals, mu, jac, lims, com, cap) -> None:
    """The LP's forces balance the weight, lie in the circular cones, respect the torques."""
    for d, w, f in zip(cap.directions, cap.weight_n, cap.forces, strict=True):
        np.testing.assert_allclose(f.sum(axis=0), -w * d, atol=1e-7)
        torque = np.cross(points, f).sum(axis=0)
        np.testing.assert_allclose(torque, -w * np.cross(com, d), atol=1e-7)
        n_in = -normals
        fn = np.einsum("ij,ij->i", f, n_in)
        ft = np.linalg.norm(f - fn[:, None] * n_in, axis=1)
        assert np.all(ft <= mu * fn + 1e-7)
        for i in range(len(points)):
            assert np.all(np.abs(jac[i].T @ f[i]) <= lims[i] + 1e-7)


def _exact_capacity(points, normals, mu, jac, lims, com, d, start) -> float:
    """Independent reference: the same problem with circular cones, solved by SLSQP.

    ``start`` (forces (n, 3), weight) is where SLSQP starts (the problem is convex).
    """
    n = len(points)
    n_in = -normals

    def unpack(x):
        return x[:-1].reshape(n, 3), x[-1]

    def eq(x):
        f, w = unpack(x)
        return np.concatenate(
            [f.sum(axis=0) + w * d, np.cross(points, f).sum(axis=0) + w * np.cross(com, d)]
        )

    def ineq(x):
        f, _ = unpack(x)
        fn = np.einsum("ij,ij->i", f, n_in)
        ft2 = np.sum((f - fn[:, None] * n_in) ** 2, axis=1)
        cone = mu**2 * fn**2 - ft2  # with fn >= 0 below: |f_t| <= mu f_n
        tq = np.concatenate([lims[i] - s * (jac[i].T @ f[i]) for i in range(n) for s in (1, -1)])
        return np.concatenate([fn, cone, tq])

    best = 0.0
    for scale in (0.5, 0.1):
        x0 = np.concatenate([scale * start[0].ravel(), [scale * start[1]]])
        res = minimize(
            lambda x: -x[-1],
            x0,
            jac=lambda x: np.concatenate([np.zeros(len(x) - 1), [-1.0]]),
            constraints=[{"type": "eq", "fun": eq}, {"type": "ineq", "fun": ineq}],
            method="SLSQP",
            options={"maxiter": 500, "ftol": 1e-10},
        )
        if np.all(ineq(res.x) >= -1e-6) and np.all(np.abs(eq(res.x)) < 1e-6):
            best = max(best, float(res.x[-1]))
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lp_against_exact_cones(seed: int) -> None:
    # Three or four contacts on the faces of a 6 x 5 x 4 cm box, random Jacobians.
    rng = np.random.default_rng(seed)
    half = np.array([0.03, 0.025, 0.02])
    axes = [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0), (2, -1.0)]
    chosen = rng.choice(6, size=3 + seed % 2, replace=False)
    chosen[:2] = [0, 1]
    points, normals = [], []
    for c in chosen:
        axis, sign = axes[c]
        p = rng.uniform(-0.6, 0.6, 3) * half
        p[axis] = sign * half[axis]
        nrm = np.zeros(3)
        nrm[axis] = sign
        points.append(p)
        normals.append(nrm)
    points, normals = np.array(points), np.array(normals)
    jac = [rng.normal(scale=0.05, size=(3, 4)) for _ in points]
    lims = [np.full(4, 0.7) for _ in points]
    com = rng.uniform(-0.005, 0.005, 3)
    cap = load_capacity(points, normals, 0.36, jac, lims, com)
    _certificate_ok(points, normals, 0.36, jac, lims, com, cap)
    for d, w, f in zip(GRAVITY_DIRECTIONS, cap.weight_n, cap.forces, strict=True):
        exact = _exact_capacity(points, normals, 0.36, jac, lims, com, d, (f, w))
        assert w <= exact * (1 + 1e-4) + 1e-6  # inscribed pyramid: a lower bound
        # ... and at least the exact capacity with the cone the pyramid contains.
        inner = _exact_capacity(
            points, normals, 0.36 * math.cos(math.pi / 8), jac, lims, com, d, (f, w)
        )
        assert w >= inner * (1 - 1e-4) - 1e-5


def test_planned_forces_balance_within_limits() -> None:
    points = np.array([[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0]])
    normals = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    jac = [np.eye(3), np.eye(3)]
    lims = [np.ones(3), np.ones(3)]
    wrench = np.array([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])  # 0.5 N downwards
    f, ok = plan_contact_forces(points, normals, MU, jac, lims, wrench)
    assert ok
    np.testing.assert_allclose(f.sum(axis=0), -wrench[:3], atol=1e-8)
    assert np.all(np.abs(f) <= 0.8 + 1e-9)  # the default 80 % torque share
    assert np.all(f[:, 0] * np.array([-1, 1]) > 0.1)  # a real squeeze, inward
    # More than the capacity (W = 2 mu tau = 1 N): best effort, flagged.
    _f, ok = plan_contact_forces(points, normals, MU, jac, lims, 3 * wrench)
    assert not ok


def test_bad_inputs() -> None:
    p = np.zeros((2, 3))
    nrm = np.array([[1.0, 0, 0], [-1.0, 0, 0]])
    with pytest.raises(InvalidArgumentError, match="jacobians"):
        load_capacity(p, nrm, MU, [np.eye(3)], [np.ones(3)], np.zeros(3))
    with pytest.raises(InvalidArgumentError, match="edges"):
        load_capacity(p, nrm, MU, [np.eye(3)] * 2, [np.ones(3)] * 2, np.zeros(3), edges=2)
    with pytest.raises(InvalidArgumentError, match="torque_limits"):
        load_capacity(p, nrm, MU, [np.eye(3)] * 2, [-np.ones(3)] * 2, np.zeros(3))


# --------------------------------------------------------------------------- #
# The Allegro hand.
# --------------------------------------------------------------------------- #


@pytest.fixture(scope="module")
def hand() -> hg.Hand:
    return hg.load_hand("allegro_right")


def test_torque_limits_from_hand_toml(hand: hg.Hand) -> None:
    lims = torque_limits(hand)
    assert set(lims) == set(hand.joint_names)
    assert all(v == pytest.approx(0.7) for v in lims.values())


def test_contact_jacobians_finite_differences(hand: hg.Hand) -> None:
    import pinocchio as pin

    from handgrasp.ik.pinocchio_backend import PinocchioHandModel

    pm = PinocchioHandModel.for_hand(hand)
    rng = np.random.default_rng(3)
    joints = {
        j: float(rng.uniform(lo + 0.1, hi - 0.1)) for j, (lo, hi) in hand.joint_limits.items()
    }
    pos = np.array([0.01, -0.02, 0.03])
    quat = np.array([0.9, 0.1, -0.3, 0.2])
    quat /= np.linalg.norm(quat)

    def tip_point(jv: dict[str, float], role: str, local: np.ndarray) -> np.ndarray:
        q = np.zeros(pm.model.nq)
        q[:3] = pos
        q[3:7] = [quat[1], quat[2], quat[3], quat[0]]
        q[7:] = [jv[n] for n in pm.joint_names]
        data = pm.model.createData()
        pin.framesForwardKinematics(pm.model, data, q)
        return data.oMf[pm.tip_frames[hand.roles.index(role)]].act(local)

    for role in hand.roles:
        local = np.array([0.005, -0.004, 0.006])  # a point near the tip, on the distal link
        point = tip_point(joints, role, local)
        (jac,) = contact_jacobians(hand, pos, quat, joints, [point], [role])
        h = 1e-6
        fd = np.zeros((3, 4))
        for k, name in enumerate(hand.finger(role).joints):
            plus = dict(joints, **{name: joints[name] + h})
            minus = dict(joints, **{name: joints[name] - h})
            fd[:, k] = (tip_point(plus, role, local) - tip_point(minus, role, local)) / (2 * h)
        np.testing.assert_allclose(jac, fd, atol=1e-7)


@pytest.fixture(scope="module")
def box_plan(hand: hg.Hand) -> hg.Plan:
    box = hg.Polyhedron.from_trimesh(hg.objects.get("box").mesh, scale=1.5)
    return hg.plan(box, hand, 0.36, top=4, rng=np.random.default_rng(0), workers=1)


def test_annotate_capacity(box_plan: hg.Plan) -> None:
    assert default_mass(box_plan.polyhedron) == pytest.approx(0.12 * 0.09 * 0.075 * 500)
    out = annotate_capacity(box_plan, 0.05, rank_by_capacity=True)
    assert [g.rank for g in out.grasps] == list(range(1, len(out.grasps) + 1))
    gait = [
        min(g.quality[f"capacity_lift{k}_kg"] for k in g.lift) for g in out.grasps if g.feasible
    ]
    assert gait == sorted(gait, reverse=True)
    for g in out.grasps:
        q = g.quality
        # Three fingers never carry more than four (the LP of a subset is a restriction).
        assert all(q[f"capacity_lift{k}_kg"] <= q["capacity_kg"] + 1e-9 for k in range(4))
        assert q["carries"] == float(q["capacity_kg"] >= 0.05)
        assert q["gait_capacity_kg"] == pytest.approx(
            min((q[f"capacity_lift{k}_kg"] for k in g.lift), default=q["capacity_kg"])
        )
    doc = out.to_json()
    assert "capacity_kg" in doc["ranking"][0]["quality"]
    with pytest.raises(InvalidArgumentError, match="mass"):
        annotate_capacity(box_plan, -1.0)


def test_held_capacity_equals_each_lp_alone(box_plan: hg.Plan, hand: hg.Hand) -> None:
    """held_capacity solves the four-finger LP and the lifts' as one: each as if alone.

    Reference: load_capacity per contact subset and per gravity direction (one
    HiGHS problem each), on the plan's reached grasps.
    """
    from handgrasp.capacity import _roles_by_contact, grasp_capacity

    com = np.asarray(box_plan.polyhedron.mesh.center_mass, dtype=float)
    lims_by_joint = torque_limits(hand)
    checked = 0
    for g in box_plan.grasps:
        if not g.feasible:
            continue
        got = grasp_capacity(hand, g, 0.36, com)
        roles = _roles_by_contact(g.ik.assignment)
        jac = contact_jacobians(
            hand, g.ik.palm_position, g.ik.palm_quaternion_wxyz, g.ik.joints, g.contacts, roles
        )
        lims = [np.array([lims_by_joint[j] for j in hand.finger(r).joints]) for r in roles]
        subsets = [list(range(4))] + [[k for k in range(4) if k != lifted] for lifted in range(4)]
        for keep, cap in zip(subsets, (got.full, *got.lifts), strict=True):
            for d, weight in zip(GRAVITY_DIRECTIONS, cap.weight_n, strict=True):
                alone = load_capacity(
                    g.contacts[keep],
                    g.normals[keep],
                    0.36,
                    [jac[k] for k in keep],
                    [lims[k] for k in keep],
                    com,
                    directions=[d],
                )
                assert weight == pytest.approx(alone.weight_n[0], rel=1e-7, abs=1e-9)
        checked += 1
    assert checked >= 2


def test_zero_capacity_is_explained_as_the_pyramids_lower_bound() -> None:
    # Four contacts on one face cannot squeeze: no direction is resisted. The
    # explanation names the inscribed pyramids (a lower bound of the cones), since a
    # triple that is force closure by less than the angle they cut off gets 0 too.
    points = np.array([[0.01, 0, 0.03], [-0.01, 0, 0.03], [0, 0.01, 0.03], [0, -0.01, 0.03]])
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    cap = load_capacity(points, normals, MU, [np.eye(3)] * 4, [np.ones(3)] * 4, np.zeros(3))
    assert cap.capacity_kg == 0.0
    grasp = hg.capacity.GraspCapacity(
        full=cap, lifts=(), torque_limits=np.ones((4, 3)),
        roles=("thumb", "index", "middle", "ring"), joint_names=(("j",),) * 4,
    )  # fmt: skip
    text = grasp.explain(None)
    assert "8-edge pyramids inscribed in the friction cones" in text and "lower bound" in text
    assert "resisted by no forces" in text
