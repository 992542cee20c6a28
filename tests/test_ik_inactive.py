"""Three-finger IK: an assignment that leaves a finger out.

The inactive finger has no tip or pad target but is still kept out of the
object and of the other fingers. Solutions are re-checked with yourdfpy
forward kinematics and trimesh signed distances (no Pinocchio, no coal).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pinocchio as pin
import pytest
import trimesh
import yourdfpy

from handgrasp.ik.collision import CollisionChecker
from handgrasp.ik.pinocchio_backend import (
    GraspTargets,
    PinocchioHandModel,
    evaluate,
    solve_pinocchio,
)
from handgrasp.ik.result import IKResult
from handgrasp.ik.tolerances import IKTolerances
from tests.ik_fixtures import IDENTITY, hand, reachable_grasps

MU = 0.36
ALPHA = math.atan(MU)
ROLES = ("thumb", "index", "middle", "ring")
N_GRASPS = 20


@functools.lru_cache(maxsize=1)
def _urdf() -> yourdfpy.URDF:
    return yourdfpy.URDF.load(
        str(hand().urdf),
        load_meshes=False,
        build_collision_scene_graph=False,
        load_collision_meshes=False,
    )


def _without(role: str) -> dict[str, int]:
    return {r: k for r, k in IDENTITY.items() if r != role}


def _q(res: IKResult) -> np.ndarray:
    pm = PinocchioHandModel.for_hand(hand())
    w, x, y, z = res.palm_quaternion_wxyz
    palm = pin.XYZQUATToSE3(np.r_[res.palm_position, x, y, z, w])
    return pm.q_from_joints(palm, dict(res.joints))


def _finger_links(role: str) -> list[str]:
    """The finger's links (children of its joints, tip link included), from the URDF."""
    robot = _urdf()
    f = hand().finger(role)
    children = {j.parent: [] for j in robot.joint_map.values()}
    for j in robot.joint_map.values():
        children[j.parent].append(j.child)
    first = robot.joint_map[f.joints[0]].child
    out, todo = [], [first]
    while todo:
        link = todo.pop()
        out.append(link)
        todo += children.get(link, [])
    assert f.tip_frame in out
    return out


def _independent_tips(res: IKResult, roles, contacts, normals):
    """Tip errors [m] and pad angles [rad] of ``roles`` by yourdfpy FK."""
    h = hand()
    robot = _urdf()
    robot.update_cfg({name: float(v) for name, v in res.joints.items()})
    palm = res.palm_transform()
    err, pad = {}, {}
    for role in roles:
        f = h.finger(role)
        T = palm @ robot.get_transform(frame_to=f.tip_frame, frame_from=robot.base_link)
        k = res.assignment[role]
        err[role] = float(np.linalg.norm(T[:3, 3] - (contacts[k] + f.tip_radius * normals[k])))
        pad[role] = float(np.arccos(np.clip((T[:3, :3] @ f.pad_axis) @ -normals[k], -1, 1)))
    return err, pad


def _box_points(size: np.ndarray) -> np.ndarray:
    g = np.array([-0.5, 0.0, 0.5])
    return np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T * size


def _depth(res: IKResult, links, obstacle: trimesh.Trimesh) -> float:
    """Largest penetration [m] of the links' collision primitives in the obstacle
    (trimesh signed distance, positive inside; box corners, edge and face midpoints,
    centre; sphere radius + centre distance)."""
    robot = _urdf()
    robot.update_cfg({name: float(v) for name, v in res.joints.items()})
    palm = res.palm_transform()
    depth = -math.inf
    for name in links:
        T_link = palm @ robot.get_transform(frame_to=name, frame_from=robot.base_link)
        for c in robot.link_map[name].collisions:
            T = T_link @ (c.origin if c.origin is not None else np.eye(4))
            if c.geometry.box is not None:
                pts = _box_points(np.asarray(c.geometry.box.size)) @ T[:3, :3].T + T[:3, 3]
                d = float(np.max(trimesh.proximity.signed_distance(obstacle, pts)))
            elif c.geometry.sphere is not None:
                sd = trimesh.proximity.signed_distance(obstacle, T[None, :3, 3])[0]
                d = float(c.geometry.sphere.radius + sd)
            else:
                continue
            depth = max(depth, d)
    return depth


def _evaluate(q, targets, obstacle=None):
    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    checker = CollisionChecker.for_hand(h, pm.model, obstacle)
    return evaluate(
        pm, q, targets, checker, IKTolerances(), backend="test", iterations=0, time_ms=0
    )


@functools.lru_cache(maxsize=1)
def _solved():
    """Three-finger solves of reachable targets, the left-out finger cycling."""
    h = hand()
    out = []
    for k, g in enumerate(reachable_grasps(h, N_GRASPS, seed=31)):
        role = ROLES[k % 4]
        targets = GraspTargets.build(h, g.contacts, g.normals, MU, _without(role))
        res = solve_pinocchio(
            h, targets, obstacle=None, tolerances=IKTolerances(), rng=np.random.default_rng(k)
        )
        out.append((g, role, targets, res))
    return out


def test_targets_of_an_inactive_finger():
    h = hand()
    g = reachable_grasps(h, 1, seed=3)[0]
    for i, role in enumerate(ROLES):
        t = GraspTargets.build(h, g.contacts, g.normals, MU, _without(role))
        assert t.active == tuple(r != role for r in ROLES)
        assert role not in t.assignment
        assert np.all(t.contacts[i] == 0) and np.all(t.centres[i] == 0)
        assert np.all(t.inward[i] == 0)
        for j, other in enumerate(ROLES):
            if other != role:
                np.testing.assert_array_equal(t.contacts[j], g.contacts[j])
                np.testing.assert_allclose(t.centres[j], g.contacts[j] + 0.012 * g.normals[j])
                np.testing.assert_array_equal(t.inward[j], -g.normals[j])
    full = GraspTargets.build(h, g.contacts, g.normals, MU, IDENTITY)
    assert full.active == (True, True, True, True)


def test_three_finger_ik_reaches_reachable_targets():
    solved = _solved()
    feasible = [(g, role, res) for g, role, _, res in solved if res.feasible]
    failures = [(role, res.reasons) for _, role, _, res in solved if not res.feasible]
    print(f"three-finger IK: {len(feasible)}/{len(solved)} feasible; failures: {failures}")
    assert len(feasible) >= math.ceil(0.9 * len(solved)), failures
    assert {role for _, role, _ in feasible} == set(ROLES)
    h = hand()
    for g, role, res in feasible:
        active = [r for r in ROLES if r != role]
        assert set(res.assignment) == set(active)
        err, pad = _independent_tips(res, active, g.contacts, g.normals)
        for r in active:
            assert err[r] <= 1e-3 + 1e-9, (r, err[r])
            assert pad[r] < ALPHA, (r, math.degrees(pad[r]))
            assert res.tip_error_mm[r] == pytest.approx(err[r] * 1e3, abs=1e-6)
        for name, (lo, hi) in h.joint_limits.items():
            assert lo - 1e-6 <= res.joints[name] <= hi + 1e-6, name
        # The left-out finger is not judged on its tip or pad.
        assert res.tip_error_mm[role] == 0.0
        assert res.pad_angle_deg[role] == 0.0


def test_evaluate_ignores_the_inactive_tip():
    h = hand()
    for k, g in enumerate(reachable_grasps(h, 8, seed=17)):
        role = ROLES[k % 4]
        i = ROLES.index(role)
        far = g.contacts.copy()
        far[i] += 0.5  # half a metre from where the finger is
        flipped = g.normals.copy()
        flipped[i] = -flipped[i]
        three = GraspTargets.build(h, far, flipped, MU, _without(role))
        res = _evaluate(g.q, three)
        assert res.feasible, res.reasons
        assert res.tip_error_mm[role] == 0.0 and res.pad_angle_deg[role] == 0.0
        assert max(res.tip_error_mm.values()) < 1e-9
        # The same configuration with the finger active fails on exactly that finger.
        four = _evaluate(g.q, GraspTargets.build(h, far, flipped, MU, IDENTITY))
        assert not four.feasible
        assert any(r.startswith(f"tip_error: {role} ") for r in four.reasons), four.reasons
        assert any(r.startswith(f"pad_outside_cone: {role} ") for r in four.reasons)
        centre = g.contacts[i] + 0.012 * g.normals[i]  # where the tip is
        miss = np.linalg.norm(far[i] + 0.012 * flipped[i] - centre)
        assert four.tip_error_mm[role] == pytest.approx(miss * 1e3, rel=1e-9)


def test_inactive_fingertip_inside_the_object_is_penetration():
    """Evaluate a three-finger solution after putting an obstacle around the free tip."""
    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    checked = 0
    for _g, role, targets, res in _solved()[:8]:
        if not res.feasible:
            continue
        q = _q(res)
        pos, _ = pm.tip_poses(pm.model.createData(), q)
        tip = pos[ROLES.index(role)]
        blob = trimesh.creation.box((0.03, 0.03, 0.03))
        blob.apply_translation(tip)
        bad = _evaluate(q, targets, blob)
        assert not bad.feasible
        tip_link = h.finger(role).tip_frame
        assert any(r.startswith(f"penetration: {tip_link} ") for r in bad.reasons), bad.reasons
        assert bad.min_distance_mm < -1.0
        # Independently: the free fingertip sphere is deep inside the box.
        assert _depth(res, [tip_link], blob) > 0.02
        # The same box far away: feasible again.
        away = blob.copy().apply_translation([0.5, 0.0, 0.0])
        assert _evaluate(q, targets, away).feasible
        checked += 1
    assert checked >= 6


def test_solver_keeps_the_inactive_finger_out_of_the_object():
    """Started inside the obstacle, a feasible three-finger solution has the free
    finger out of it (re-checked with trimesh); an infeasible one says penetration."""
    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    moved_out = 0
    for k, (g, role, targets, res) in enumerate(_solved()[:8]):
        if not res.feasible:
            continue
        q = _q(res)
        pos, _ = pm.tip_poses(pm.model.createData(), q)
        blob = trimesh.creation.box((0.02, 0.02, 0.02))
        blob.apply_translation(pos[ROLES.index(role)])
        again = solve_pinocchio(
            h,
            targets,
            obstacle=blob,
            tolerances=IKTolerances(),
            rng=np.random.default_rng(k),
            start=q,
            max_starts=2,
        )
        if again.feasible:
            assert _depth(again, _finger_links(role), blob) <= 1e-3 + 1e-6
            err, pad = _independent_tips(
                again, [r for r in ROLES if r != role], g.contacts, g.normals
            )
            assert max(err.values()) <= 1e-3 + 1e-9 and max(pad.values()) < ALPHA
            moved_out += 1
        else:
            assert any(r.startswith("penetration:") for r in again.reasons), again.reasons
    assert moved_out >= 4


def test_inactive_finger_still_checked_against_other_fingers():
    """Random configurations where only one finger touches another: with that finger
    inactive (and the other tips on target) the collision is still reported."""
    h = hand()
    pm = PinocchioHandModel.for_hand(h)
    checker = CollisionChecker.for_hand(h, pm.model, None)
    data = pm.model.createData()
    gdata = checker.create_data()
    rng = np.random.default_rng(12)
    found = 0
    for _ in range(3000):
        qj = rng.uniform(pm.lower, pm.upper)
        q = np.r_[pin.SE3ToXYZQUAT(pin.SE3(pin.exp3(rng.normal(size=3)), np.zeros(3))), qj]
        pin.framesForwardKinematics(pm.model, data, q)
        checker.update(pm.model, data, gdata)
        hits = checker.finger_finger(gdata, -1e-3)
        if not hits:
            continue
        pairs = {tuple(p.name.split("/")) for p in hits}
        common = set.intersection(*(set(p) for p in pairs))
        if not common:
            continue
        role = sorted(common)[0]
        pos, axes = pm.tip_poses(data, q)
        normals = -axes
        contacts = pos - pm.radii[:, None] * normals
        res = _evaluate(q, GraspTargets.build(h, contacts, normals, MU, _without(role)))
        assert not res.feasible
        assert all(r.startswith("finger_collision: ") for r in res.reasons), res.reasons
        assert any(role in r for r in res.reasons), (role, res.reasons)
        found += 1
        if found >= 5:
            break
    assert found >= 5
