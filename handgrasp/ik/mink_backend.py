"""Precision-grasp IK with mink on a MuJoCo model built from the same URDF.

The MuJoCo model is compiled from the hand's URDF with
``balanceinertia="true"`` and ``fusestatic="false"`` (the fingertip links stay
bodies), a free joint on the root link, one site per fingertip frame and the
object's convex pieces as mesh geoms of a *mocap* body (so that mink's
collision limit keeps their pairs with the palm; see PAPER_NOTES.md).

Each iteration solves mink's differential-IK QP (daqp) with
- a position-only ``FrameTask`` per tip site (target: P + r n),
- an ``AxisAlignTask`` per tip (pad axis towards -n), active only while the
  pad is outside half the friction cone,
- a small ``PostureTask``,
- ``ConfigurationLimit`` (hard joint limits) and ``CollisionAvoidanceLimit``
  for hand-object (fingertip spheres excluded: they must touch) and
  finger-finger pairs.

Results are judged by the same :func:`~handgrasp.ik.pinocchio_backend.evaluate`
as the Pinocchio backend, after mapping joints by URDF name (MuJoCo keeps the
URDF file order, Pinocchio does not).
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import replace
from typing import Any

import mink
import mujoco
import numpy as np
import trimesh

from handgrasp.hands import Hand
from handgrasp.ik.collision import CollisionChecker, ObjectGeometry, object_geometry
from handgrasp.ik.pinocchio_backend import (
    GraspTargets,
    PinocchioHandModel,
    evaluate,
    warm_starts,
)
from handgrasp.ik.result import IKResult
from handgrasp.ik.tolerances import IKTolerances

__all__ = ["MinkHandModel", "solve_mink"]


class MinkHandModel:
    """MuJoCo model of a hand (free root) plus an optional object, for mink.

    Attributes
    ----------
    model : mujoco.MjModel
    sites : list of str
        Tip site names in the order of ``hand.fingers``.
    qpos_of_joint : dict of str to int
        qpos address of every URDF joint.
    hand_geoms, tip_geoms, object_geoms : list of str
        Geom names by kind.
    finger_geoms : dict of str to list of str
        Geom names per finger role.
    """

    def __init__(self, hand: Hand, obstacle: ObjectGeometry | None) -> None:
        text = hand.urdf.read_text(encoding="utf-8")
        meshdir = hand.urdf.parent.parent / "meshes"
        inject = (
            '<mujoco><compiler balanceinertia="true" fusestatic="false" strippath="true" '
            f'discardvisual="true" meshdir="{meshdir}"/></mujoco>'
        )
        text = re.sub(r"(<robot[^>]*>)", lambda m: m.group(1) + inject, text, count=1)
        spec = mujoco.MjSpec.from_string(text)
        spec.body(hand.root_link).add_freejoint()
        self.sites = []
        for f in hand.fingers:
            name = f"tip_{f.role}"
            spec.body(f.tip_frame).add_site(name=name)
            self.sites.append(name)
        finger_of_body: dict[str, str] = {}
        joint_child: dict[str, str] = {}
        for joint in spec.joints:
            joint_child[joint.name] = joint.parent.name
        for f in hand.fingers:
            for j in f.joints:
                finger_of_body[joint_child[j]] = f.role
            finger_of_body[f.tip_frame] = f.role
        tip_bodies = {f.tip_frame: f.role for f in hand.fingers}
        self.hand_geoms: list[str] = []
        self.tip_geoms: list[str] = []
        self.finger_geoms: dict[str, list[str]] = {f.role: [] for f in hand.fingers}
        for k, geom in enumerate(spec.geoms):
            body = geom.parent.name
            geom.name = f"{body}_{k}"
            if body in tip_bodies:
                self.tip_geoms.append(geom.name)
            else:
                self.hand_geoms.append(geom.name)
            if body in finger_of_body:
                self.finger_geoms[finger_of_body[body]].append(geom.name)
        self.object_geoms: list[str] = []
        if obstacle is not None:
            body = spec.worldbody.add_body(name="object", mocap=True)
            for k, verts in enumerate(obstacle.vertices):
                spec.add_mesh(name=f"piece_{k}", uservert=verts.ravel().tolist())
                name = f"object_{k}"
                body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"piece_{k}")
                self.object_geoms.append(name)
        self.model = spec.compile()
        self.qpos_of_joint = {
            self.model.joint(i).name: int(self.model.jnt_qposadr[i])
            for i in range(self.model.njnt)
            if self.model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE
        }
        self.site_ids = [self.model.site(s).id for s in self.sites]

    @staticmethod
    def for_hand(hand: Hand, obstacle: trimesh.Trimesh | None) -> MinkHandModel:
        """The cached model for a hand and an optional obstacle."""
        geo = None if obstacle is None else object_geometry(obstacle)
        key = "mink:" + ("none" if geo is None else geo.digest)
        return hand.cached(key, lambda: MinkHandModel(hand, geo))

    def qpos_from_pinocchio(self, pm: PinocchioHandModel, q: np.ndarray) -> np.ndarray:
        """MuJoCo qpos (free joint w, x, y, z) from a Pinocchio q (x, y, z, w)."""
        out = np.array(self.model.qpos0, dtype=float)
        out[:3] = q[:3]
        out[3:7] = [q[6], q[3], q[4], q[5]]
        for name, value in zip(pm.joint_names, q[7:], strict=True):
            out[self.qpos_of_joint[name]] = value
        return out

    def pinocchio_from_qpos(self, pm: PinocchioHandModel, qpos: np.ndarray) -> np.ndarray:
        """Pinocchio q from a MuJoCo qpos, joints mapped by URDF name."""
        q = np.zeros(pm.model.nq)
        q[:3] = qpos[:3]
        quat = qpos[3:7] / np.linalg.norm(qpos[3:7])
        q[3:7] = [quat[1], quat[2], quat[3], quat[0]]
        q[7:] = [qpos[self.qpos_of_joint[n]] for n in pm.joint_names]
        return q


def _collision_pairs(mm: MinkHandModel) -> list[tuple[list[str], list[str]]]:
    pairs: list[tuple[list[str], list[str]]] = []
    if mm.object_geoms:
        pairs.append((list(mm.hand_geoms), list(mm.object_geoms)))
    roles = list(mm.finger_geoms)
    for i, a in enumerate(roles):
        for b in roles[i + 1 :]:
            pairs.append((mm.finger_geoms[a], mm.finger_geoms[b]))
    return pairs


def solve_mink(
    hand: Hand,
    targets: GraspTargets,
    *,
    obstacle: trimesh.Trimesh | None,
    tolerances: IKTolerances,
    rng: np.random.Generator,
    max_starts: int = 6,
    max_iterations: int = 60,
    pad_cost: float = 0.05,
    posture_cost: float = 1e-3,
    damping: float = 1e-4,
) -> IKResult:
    """Solve one finger assignment with the mink backend.

    Parameters are those of
    :func:`~handgrasp.ik.pinocchio_backend.solve_pinocchio`, plus the task
    costs: ``pad_cost`` [m/rad] weighs the pad alignment against the tip
    positions, ``posture_cost`` the pull to the start posture, ``damping`` is
    mink's Levenberg-Marquardt damping.

    Returns
    -------
    IKResult
        The first feasible solution, else the least bad one (backend ``"mink"``).
    """
    t0 = time.perf_counter()
    pm = PinocchioHandModel.for_hand(hand)
    mm = MinkHandModel.for_hand(hand, obstacle)
    checker = CollisionChecker.for_hand(hand, pm.model, obstacle)
    model = mm.model
    config = mink.Configuration(model)
    pos_tasks = [
        mink.FrameTask(s, "site", position_cost=1.0, orientation_cost=0.0) for s in mm.sites
    ]
    pad_tasks = [
        mink.AxisAlignTask(s, "site", axis=tuple(a), cost=pad_cost)
        for s, a in zip(mm.sites, pm.pad_axes, strict=True)
    ]
    for task, centre in zip(pos_tasks, targets.centres, strict=True):
        task.set_target(mink.SE3.from_translation(centre))
    for pad_task, d in zip(pad_tasks, targets.inward, strict=True):
        pad_task.set_target(d)
    posture = mink.PostureTask(model, cost=posture_cost)
    limits: list[Any] = [mink.ConfigurationLimit(model)]
    pairs = _collision_pairs(mm)
    if pairs:
        limits.append(
            mink.CollisionAvoidanceLimit(
                model,
                pairs,
                minimum_distance_from_collisions=0.0,
                collision_detection_distance=0.004,
            )
        )
    theta_goal = 0.5 * targets.alpha
    theta_ok = targets.alpha - tolerances.pad_margin_rad - math.radians(0.5)
    tip_ok = 0.25 * tolerances.tip_m
    best: IKResult | None = None
    total_it = 0
    tried = 0
    for k, (_, q_start) in enumerate(warm_starts(pm, targets, rng, max_starts), start=1):
        tried = k
        config.update(mm.qpos_from_pinocchio(pm, q_start))
        posture.set_target_from_configuration(config)
        best_q, best_merit, stall = config.q.copy(), math.inf, 0
        for _ in range(max_iterations):
            total_it += 1
            data = config.data
            err = np.linalg.norm(data.site_xpos[mm.site_ids] - targets.centres, axis=1)
            active: list[Any] = []
            pads_ok = True
            excess = 0.0
            for i, sid in enumerate(mm.site_ids):
                axis = data.site_xmat[sid].reshape(3, 3) @ pm.pad_axes[i]
                theta = math.acos(max(-1.0, min(1.0, float(axis @ targets.inward[i]))))
                if theta > theta_ok:
                    pads_ok = False
                    excess += theta - theta_ok
                if theta > theta_goal:
                    active.append(pad_tasks[i])
            merit = float(err @ err) + (pad_cost * excess) ** 2
            if merit < best_merit - 1e-12:
                best_q, best_merit, stall = config.q.copy(), merit, 0
            else:
                stall += 1
            if err.max() < tip_ok and pads_ok:
                best_q = config.q.copy()
                break
            if stall >= 10:
                break
            vel = mink.solve_ik(
                config, [*pos_tasks, *active, posture], 1.0, "daqp", damping=damping, limits=limits
            )
            config.integrate_inplace(vel, 1.0)
        q = mm.pinocchio_from_qpos(pm, best_q)
        res = evaluate(
            pm,
            q,
            targets,
            checker,
            tolerances,
            backend="mink",
            iterations=total_it,
            time_ms=(time.perf_counter() - t0) * 1e3,
            starts=k,
        )
        if best is None or res.badness() < best.badness():
            best = res
        if res.feasible:
            break
    if best is None:
        raise ValueError("max_starts must be >= 1")
    return replace(
        best, iterations=total_it, time_ms=(time.perf_counter() - t0) * 1e3, starts=tried
    )
