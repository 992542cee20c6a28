"""Precision-grasp IK with Pinocchio: damped least squares on frame Jacobians.

Unknowns: the palm pose (free flyer, 6 DoF) and the finger joints. Per
iteration one Levenberg-Marquardt step solves

    min_dq  sum_i |J_p,i dq - (t_i - p_i)|^2                  fingertip sphere centres
          + w_pad^2 sum_i (u_i^T J_w,i dq - (theta_i - theta*))^2   pad axes, when theta_i > theta*
          + sum_c (n_c^T J_c dq - (d_safe - d_c))^2              active collision pairs
          + w_post^2 |dq_f - (q0_f - q_f)|^2                    posture (decays to 0)
          + lambda^2 |dq|^2

with t_i = P_i + r n_i the sphere-centre target, theta_i the angle between the
pad axis a_i and the inward normal -n_i, u_i = a_i x (-n_i) / |...| the axis
that turns a_i towards -n_i, and theta* half the friction-cone half-angle.
Joint limits are hard: the step is projected (columns of joints pushing into a
limit are frozen) and the configuration clipped. Several starts (postures and
palm rolls) are tried; the loop stops at the first feasible one.

This module also holds :class:`PinocchioHandModel` (the kinematic model loaded
once per hand) and :func:`evaluate`, the feasibility test shared by every
backend, so that both are judged by the same numbers.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any

import numpy as np
import pinocchio as pin
import trimesh
from scipy.linalg.lapack import dposv as _dposv

from handgrasp._fc3 import compiled
from handgrasp.hands import Hand
from handgrasp.ik._placements import placement_rows
from handgrasp.ik.collision import CollisionChecker
from handgrasp.ik.result import IKResult
from handgrasp.ik.tolerances import IKTolerances

__all__ = [
    "GraspTargets",
    "PinocchioHandModel",
    "evaluate",
    "solve_pinocchio",
    "warm_starts",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Index permutations for row-wise cross products (np.cross is slow on small arrays;
#: ``take(perm, axis=1)`` is cheaper than fancy indexing).
_YZX = np.array([1, 2, 0])
_ZXY = np.array([2, 0, 1])


class PinocchioHandModel:
    """Kinematic model of a hand with a free-flyer palm (built once per hand).

    Attributes
    ----------
    model : pinocchio.Model
        nq = 7 + n joints (free-flyer quaternion x, y, z, w), nv = 6 + n.
    tip_frames : list of int
        Frame ids of the tip frames, in the order of ``hand.fingers``.
    pad_axes : np.ndarray, shape (4, 3)
        Pad axes in the tip frames.
    radii : np.ndarray, shape (4,)
        Fingertip sphere radii [m].
    joint_names : list of str
        URDF joint name of ``q[7 + k]``.
    lower, upper : np.ndarray, shape (n,)
        Limits of ``q[7:]`` [rad].
    """

    def __init__(self, hand: Hand) -> None:
        self.hand = hand
        self.model = pin.buildModelFromUrdf(str(hand.urdf), pin.JointModelFreeFlyer())
        model = self.model
        self.tip_frames = [model.getFrameId(f.tip_frame) for f in hand.fingers]
        self.pad_axes = np.array([f.pad_axis for f in hand.fingers])
        self.radii = np.array([f.tip_radius for f in hand.fingers])
        self.roles = [f.role for f in hand.fingers]
        names: list[str] = [""] * (model.nq - 7)
        for jid in range(2, model.njoints):
            names[model.joints[jid].idx_q - 7] = model.names[jid]
        self.joint_names = names
        #: Scratch ``pinocchio.Data`` reused by the solvers (one process, one solve at a time).
        self.data = model.createData()
        #: ``[R | t]`` of every frame of ``data`` (nframes, 3, 4), a read-only view of
        #: ``data.oMf`` (:func:`~handgrasp.ik._placements.placement_rows`), or None.
        self.frame_rows = placement_rows(self.data.oMf, model.nframes, self.data)
        self.tip_index = np.array(self.tip_frames, dtype=np.int64)
        self.lower = np.array(model.lowerPositionLimit[7:])
        self.upper = np.array(model.upperPositionLimit[7:])
        # Columns of the Jacobian that move each finger (for per-finger work).
        self.finger_v = []
        for f in hand.fingers:
            self.finger_v.append([6 + names.index(j) for j in f.joints])
        # Per joint id, 1.0 in the velocity columns of the joints that move it (its
        # support), 0.0 elsewhere; row 0 (the universe) is all zeros. A world
        # point p on joint j has the linear-velocity Jacobian
        # support[j] * (J_lin - [p]x J_ang), J = data.J in the WORLD frame.
        self.support = np.zeros((model.njoints, model.nv))
        for jid in range(1, model.njoints):
            for k in model.supports[jid]:
                if k > 0:
                    start = model.joints[k].idx_v
                    self.support[jid, start : start + model.joints[k].nv] = 1.0
        self.row_layouts: dict[tuple[bool, ...], Any] = {}
        self._posture_points: dict[float, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._fit_sources: dict[tuple[float, tuple[bool, ...]], list[Any]] = {}
        self.tip_joints = np.array([model.frames[f].parentJoint for f in self.tip_frames])

    def posture_points(self, reach: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per named posture (the hand's order), its q with the palm at the origin and the
        points the warm starts fit: sphere centres, then points ``reach`` along the pad
        axes, (8, 3). Computed once per ``reach`` (the model's data is used for it)."""
        cached = self._posture_points.get(reach)
        if cached is None:
            cached = []
            identity = pin.SE3.Identity()
            for name in self.hand.postures:
                q = self.q_from_joints(identity, self.hand.posture(name))
                pos, axes = self.tip_poses(self.data, q)
                q.flags.writeable = False
                src = np.vstack([pos, pos + reach * axes])
                src.flags.writeable = False
                cached.append((q, src))
            self._posture_points[reach] = cached
        return cached

    def fit_sources(
        self, reach: float, active: tuple[bool, ...]
    ) -> list[tuple[np.ndarray, _FitSource]]:
        """:meth:`posture_points` with the rigid fit's weights for the fingers ``active``
        (1 on their sphere centres, 0.5 on their pad points) and the terms of the fit
        that do not depend on the targets, computed once per ``reach`` and ``active``."""
        key = (reach, active)
        cached = self._fit_sources.get(key)
        if cached is None:
            on = np.asarray(active, dtype=float)
            weights = np.r_[on, 0.5 * on]
            cached = [(q, _FitSource(src, weights)) for q, src in self.posture_points(reach)]
            self._fit_sources[key] = cached
        return cached

    @staticmethod
    def for_hand(hand: Hand) -> PinocchioHandModel:
        """The cached model of ``hand``."""
        return hand.cached("pinocchio", lambda: PinocchioHandModel(hand))

    def q_from_joints(self, palm: pin.SE3, joints: dict[str, float]) -> np.ndarray:
        """Configuration vector from a palm pose and joint angles by URDF name."""
        q = np.zeros(self.model.nq)
        q[:7] = pin.SE3ToXYZQUAT(palm)
        q[7:] = [joints[n] for n in self.joint_names]
        return q

    def joints_from_q(self, q: np.ndarray) -> dict[str, float]:
        """Joint angles by URDF name, in the hand's finger order."""
        by_name = dict(zip(self.joint_names, (float(v) for v in q[7:]), strict=True))
        return {n: by_name[n] for n in self.hand.joint_names}

    def tip_poses(self, data: Any, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sphere centres (4, 3) [m] and pad axes (4, 3) in the world frame."""
        pin.framesForwardKinematics(self.model, data, q)
        return self.tip_reads(data)

    def tip_reads(self, data: Any) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`tip_poses` of the kinematics ``data`` already holds (no kinematics call)."""
        rows = self.frame_rows if data is self.data else None
        if rows is None:
            pos = np.array([data.oMf[f].translation for f in self.tip_frames])
            rotations = [data.oMf[f].rotation for f in self.tip_frames]
        else:  # the same numbers and memory layouts, without reading the vector per frame
            pos = rows[self.tip_index, :, 3]
            rotations = [rows[f, :, :3] for f in self.tip_frames]
        axes = np.array([r @ a for r, a in zip(rotations, self.pad_axes, strict=True)])
        return pos, axes


@dataclass(frozen=True)
class GraspTargets:
    """IK targets in the hand's finger order (thumb, index, middle, ring).

    Attributes
    ----------
    contacts : np.ndarray, shape (4, 3)
        Contact points P [m], object frame.
    centres : np.ndarray, shape (4, 3)
        Sphere-centre targets P + r n [m].
    inward : np.ndarray, shape (4, 3)
        Inward unit normals -n (the friction-cone axes).
    alpha : float
        Friction-cone half-angle atan(mu) [rad].
    assignment : Mapping[str, int]
        Finger role -> contact index.
    active : tuple of bool
        Per finger, whether it has a target. An inactive finger (a role the
        assignment leaves out) has no tip or pad rows and no tip or pad test;
        it is still kept out of the object and of the other fingers. Its rows
        of ``contacts``, ``centres`` and ``inward`` are zero.
    """

    contacts: np.ndarray
    centres: np.ndarray
    inward: np.ndarray
    alpha: float
    assignment: Any
    active: tuple[bool, ...] = (True, True, True, True)

    @staticmethod
    def build(
        hand: Hand,
        contacts: np.ndarray,
        normals: np.ndarray,
        mu: float,
        assignment: dict[str, int],
    ) -> GraspTargets:
        """Targets for a finger assignment ``role -> contact index``.

        Roles missing from ``assignment`` are inactive fingers (see ``active``).
        """
        active = tuple(f.role in assignment for f in hand.fingers)
        radii = np.array([f.tip_radius for f in hand.fingers])
        pts = np.asarray(contacts, dtype=float)
        nrm = np.asarray(normals, dtype=float)
        p = np.zeros((len(hand.fingers), 3))
        n = np.zeros((len(hand.fingers), 3))
        for i, f in enumerate(hand.fingers):
            if active[i]:
                p[i], n[i] = pts[assignment[f.role]], nrm[assignment[f.role]]
        return GraspTargets(
            p,
            p + radii[:, None] * n,
            -n,
            math.atan(mu),
            MappingProxyType(dict(assignment)),
            active,
        )


def evaluate(
    pm: PinocchioHandModel,
    q: np.ndarray,
    targets: GraspTargets,
    checker: CollisionChecker | None,
    tolerances: IKTolerances,
    *,
    backend: str,
    iterations: int,
    time_ms: float,
    starts: int = 1,
    gdata: Any = None,
) -> IKResult:
    """Judge a configuration against the targets (shared by every backend).

    Parameters
    ----------
    pm : PinocchioHandModel
    q : np.ndarray, shape (nq,)
        Pinocchio configuration (free-flyer quaternion x, y, z, w).
    targets : GraspTargets
    checker : CollisionChecker or None
        With an object, hand-object distances are measured; finger-finger
        collisions are always checked when a checker is given.
    tolerances : IKTolerances
    gdata : pinocchio.GeometryData, optional
        Geometry data of ``checker`` to reuse (default: a fresh one).

    Returns
    -------
    IKResult
    """
    return _evaluate(
        pm,
        q,
        targets,
        checker,
        tolerances,
        backend=backend,
        iterations=iterations,
        time_ms=time_ms,
        starts=starts,
        gdata=gdata,
        placed=False,
    )


def _evaluate(
    pm: PinocchioHandModel,
    q: np.ndarray,
    targets: GraspTargets,
    checker: CollisionChecker | None,
    tolerances: IKTolerances,
    *,
    backend: str,
    iterations: int,
    time_ms: float,
    starts: int,
    gdata: Any,
    placed: bool,
    kinematic: tuple[np.ndarray, np.ndarray, list[str], float] | None = None,
) -> IKResult:
    """:func:`evaluate`; with ``placed``, the caller guarantees that ``pm.data`` holds the
    kinematics of ``q`` and ``gdata`` (not None) the checker's last update at them (as
    :func:`_solve_from` leaves them when it converges): neither is computed again, and
    the distances measured since that update are reused (a distance depends on the
    placements only, see :meth:`CollisionChecker.create_data`). ``kinematic``: what
    :func:`_kinematic_reasons` returned for ``q`` just before (``pm.data`` then holds the
    kinematics of ``q``), not computed again; its list of reasons is extended."""
    model = pm.model
    data = pm.data
    roles = pm.roles
    if kinematic is None:
        kinematic = _kinematic_reasons(pm, q, targets, tolerances, placed=placed)
    err, angle, reasons, margin = kinematic
    min_distance = math.nan
    if checker is not None:
        if gdata is None:
            gdata = checker.create_data()
        if not placed:
            checker.update(model, data, gdata)
        if checker.object is not None:
            # The least distance of hand_object(gdata, 0.05) (0.05 without any) and its
            # entries deeper than the tolerance, measuring only the pairs they depend on.
            # (name, distance) entries only: the witness points are not needed here.
            min_distance, deep = checker.hand_object_least_named(
                gdata, 0.05, -tolerances.penetration_m
            )
            for name, distance in sorted(deep, key=lambda p: p[1]):
                reasons.append(f"penetration: {name} {-distance * 1e3:.1f} mm")
        seen: set[str] = set()
        clearance = tolerances.finger_clearance_m
        for name, distance in checker.finger_finger_named(gdata, clearance):
            if distance < clearance and name not in seen:
                seen.add(name)
                reasons.append(f"finger_collision: {name}")
    xyzw = q[3:7] / np.linalg.norm(q[3:7])
    return IKResult(
        feasible=not reasons,
        reasons=tuple(reasons),
        tip_error_mm=MappingProxyType({r: float(e * 1e3) for r, e in zip(roles, err, strict=True)}),
        pad_angle_deg=MappingProxyType(
            {r: math.degrees(a) for r, a in zip(roles, angle, strict=True)}
        ),
        min_distance_mm=float(min_distance * 1e3),
        joint_margin_rad=margin,
        palm_position=np.array(q[:3], dtype=float),
        palm_quaternion_wxyz=np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]]),
        joints=MappingProxyType(pm.joints_from_q(q)),
        iterations=int(iterations),
        time_ms=float(time_ms),
        backend=backend,
        assignment=MappingProxyType(dict(targets.assignment)),
        starts=starts,
    )


def _kinematic_reasons(
    pm: PinocchioHandModel,
    q: np.ndarray,
    targets: GraspTargets,
    tolerances: IKTolerances,
    *,
    placed: bool = False,
) -> tuple[np.ndarray, np.ndarray, list[str], float]:
    """The collision-free part of :func:`evaluate`: tip errors [m], pad angles [rad],
    the tip, pad and joint-limit reasons, and the joint margin [rad]. With ``placed``,
    ``pm.data`` already holds the kinematics of ``q``."""
    pos, axes = pm.tip_reads(pm.data) if placed else pm.tip_poses(pm.data, q)
    roles = pm.roles
    active = np.asarray(targets.active, dtype=bool)
    gap = pos - targets.centres
    # np.linalg.norm(gap, axis=1) and np.clip's values, without their Python wrappers
    err = np.where(active, np.sqrt(np.add.reduce(gap * gap, 1)), 0.0)
    cosang = np.minimum(np.maximum(np.einsum("ij,ij->i", axes, targets.inward), -1.0), 1.0)
    angle = np.where(active, np.arccos(cosang), 0.0)
    reasons: list[str] = []
    for role, e in zip(roles, err, strict=True):
        if e > tolerances.tip_m:
            reasons.append(f"tip_error: {role} {e * 1e3:.1f} mm > {tolerances.tip_m * 1e3:g} mm")
    limit = targets.alpha - tolerances.pad_margin_rad
    for role, a in zip(roles, angle, strict=True):
        if a >= limit:
            reasons.append(
                f"pad_outside_cone: {role} {math.degrees(a):.1f} deg"
                f" > {math.degrees(limit):.1f} deg"
            )
    qj = q[7:]
    margin = float(np.minimum.reduce(np.minimum(qj - pm.lower, pm.upper - qj)))
    if margin < -tolerances.joint_limit_rad:
        bad = [
            n
            for n, v, lo, hi in zip(pm.joint_names, qj, pm.lower, pm.upper, strict=True)
            if v < lo - tolerances.joint_limit_rad or v > hi + tolerances.joint_limit_rad
        ]
        reasons.append("joint_limit: " + ", ".join(bad))
    return err, angle, reasons, margin


def _kabsch(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R and translation t minimising sum w |R src + t - dst|^2."""
    return _kabsch_fit(_FitSource(src, w), dst)


class _FitSource:
    """The ``dst``-free terms of :func:`_kabsch` for one source and weights (computed once)."""

    def __init__(self, src: np.ndarray, w: np.ndarray) -> None:
        self.src = src
        self.w = w / w.sum()
        self.w_col = self.w[:, None]
        self.cs = self.w @ src
        self.centred_t = (src - self.cs).T


#: ``np.diag([1, 1, d])`` for the signs d of a rotation's determinant.
_FLIP = {1.0: np.diag([1.0, 1.0, 1.0]), -1.0: np.diag([1.0, 1.0, -1.0])}


def _kabsch_fit(fs: _FitSource, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_kabsch` of ``fs``' source and weights onto ``dst``, the same operations."""
    cd = fs.w @ dst
    h = fs.centred_t @ ((dst - cd) * fs.w_col)
    u, _, vt = np.linalg.svd(h)
    v = vt.T
    d = np.sign(np.linalg.det(v @ u.T))
    flip = _FLIP.get(float(d))
    rot = v @ (np.diag([1.0, 1.0, d]) if flip is None else flip) @ u.T
    return rot, cd - rot @ fs.cs


#: The distance [m] along the pad axes and inward normals of the extra points the
#: warm starts' rigid fit places (:func:`warm_starts`; the held stage's batched fits,
#: :func:`~handgrasp.hand_grasps.rigid_fit_residuals`, use the same).
WARM_START_REACH_M = 0.03


def warm_starts(
    pm: PinocchioHandModel,
    targets: GraspTargets,
    rng: np.random.Generator,
    count: int,
) -> list[tuple[float, np.ndarray]]:
    """Start configurations, most promising first, with their rigid-fit residual.

    For each named posture the palm is placed by a weighted rigid fit (Kabsch)
    of the posture's sphere centres and points 3 cm along the pad axes onto the
    targets and points 3 cm along the inward normals. Further starts roll the
    palm about the thumb-to-fingers axis and perturb the posture (seeded).

    Returns
    -------
    list of (residual [m], q)
        ``count`` starts sorted by rigid-fit RMS residual.
    """
    reach = WARM_START_REACH_M
    dst = np.vstack([targets.centres, targets.centres + reach * targets.inward])
    add_reduce = np.add.reduce
    starts: list[tuple[float, np.ndarray]] = []
    for q_posture, fs in pm.fit_sources(reach, tuple(targets.active)):
        rot, trans = _kabsch_fit(fs, dst)
        gap = fs.src @ rot.T + trans - dst
        # np.sqrt(np.mean(np.sum(gap ** 2, axis=1)))'s value, without the wrappers
        res = math.sqrt(float(add_reduce(add_reduce(gap * gap, 1))) / len(gap))
        q = q_posture.copy()
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3(rot, trans))
        starts.append((res, q))
    starts.sort(key=lambda s: s[0])
    if len(starts) >= count:
        return starts[:count]
    base = list(starts)
    active = np.asarray(targets.active, dtype=bool)
    axis = targets.centres[1:][active[1:]].mean(axis=0) - targets.centres[0]
    if np.linalg.norm(axis) < 1e-9:
        axis = np.array([0.0, 0.0, 1.0])
    unit = axis / np.linalg.norm(axis)
    centre = targets.centres.mean(axis=0)
    lower, upper = pm.lower, pm.upper
    k = 0
    while len(starts) < count:
        res, q0 = base[k % len(base)]
        roll = (0.35 + 0.25 * (k // (2 * len(base)))) * (1 if k % 2 == 0 else -1)
        k += 1
        palm = pin.XYZQUATToSE3(q0[:7])
        rot = np.asarray(pin.AngleAxis(roll, unit).matrix())
        new_palm = pin.SE3(rot @ palm.rotation, rot @ (palm.translation - centre) + centre)
        q = q0.copy()
        q[:7] = pin.SE3ToXYZQUAT(new_palm)
        # np.clip's values, without its wrapper
        q[7:] = np.minimum(np.maximum(q[7:] + rng.normal(0.0, 0.1, q.size - 7), lower), upper)
        starts.append((res + 1.0, q))
    return starts


@dataclass(frozen=True)
class _Settings:
    max_iterations: int = 60
    pad_weight: float = 0.05  # [m/rad]: 1 rad of pad excess weighs like 5 cm of tip error
    posture_weight: float = 0.02  # [m/rad], decays by posture_decay per iteration
    posture_decay: float = 0.8
    damping: float = 1e-6  # lambda^2 [m^2]
    damping_error: float = 0.05  # adds this * |e|^2 to lambda^2
    stall_iterations: int = 10  # stop a start after this many iterations without progress
    # Slow-progress stop: from iteration ``slow_from`` on, a start whose best merit has
    # not halved over the last ``slow_window`` iterations while a tip is still more than
    # ``slow_tip`` from its target is abandoned. On 693 recorded starts (150 reachable
    # targets, 25 box2x candidates) no start that converged would have been stopped, and
    # the failing ones lost 47 % of their iterations.
    slow_from: int = 10
    slow_window: int = 8
    slow_ratio: float = 0.5
    slow_tip: float = 4e-3  # [m]
    collision_active: float = 2e-3  # [m] pairs closer than this get a row
    collision_safe: float = 1e-3  # [m] the distance those rows push to
    max_joint_step: float = 0.3  # [rad]
    max_palm_step: float = 0.02  # [m]


class _Rows:
    """The tip and pad rows of one set of active fingers, as coefficients on ``data.J``.

    Each iteration's rows are one product ``coef @ data.J`` (the WORLD-frame
    joint Jacobian, (6, nv)) masked by the rows' supports (see
    :class:`PinocchioHandModel` ``support``): 3 position rows ``[I, -[p]x]``
    per active tip (p its sphere centre, filled in each iteration at
    ``skew_*``), then up to one pad row ``[0, w u]`` per active finger. The
    buffers are scratch space, shared by the solves of a process (one at a
    time, like the model's data).
    """

    def __init__(self, pm: PinocchioHandModel, active: tuple[bool, ...]) -> None:
        nv = pm.model.nv
        act = np.asarray(active, dtype=bool)
        self.frames = [f for f, on in zip(pm.tip_frames, act, strict=True) if on]
        self.frame_index = np.array(self.frames, dtype=np.int64)
        m = len(self.frames)
        self.n_pos = 3 * m
        self.tip_mask = pm.support[pm.tip_joints[act]]  # (m, nv)
        self.coef = np.zeros((4 * m, 6))
        self.mask = np.zeros((4 * m, nv))
        self.mask[: 3 * m] = np.repeat(self.tip_mask, 3, axis=0)
        for i in range(m):
            self.coef[3 * i : 3 * i + 3, :3] = np.eye(3)
        # -[p]x = [[0, p2, -p1], [-p2, 0, p0], [p1, -p0, 0]]: row 3i + a, column 3 + b
        # holds sign * p[i, c] (p flattened from (m, 3)).
        entries = [(0, 1, 2, 1.0), (0, 2, 1, -1.0), (1, 0, 2, -1.0)]
        entries += [(1, 2, 0, 1.0), (2, 0, 1, 1.0), (2, 1, 0, -1.0)]
        skew_rows = np.array([3 * i + a for i in range(m) for a, _b, _c, _s in entries])
        skew_cols = np.array([3 + b for _i in range(m) for _a, b, _c, _s in entries])
        self.skew_flat = skew_rows * 6 + skew_cols  # into coef.reshape(-1)
        self.skew_src = np.array([3 * i + c for i in range(m) for _a, _b, c, _s in entries])
        self.skew_sign = np.array([sg for _i in range(m) for _a, _b, _c, sg in entries])
        self.rows = np.zeros((4 * m, nv))
        self.rhs = np.zeros(4 * m)


class _Workspace:
    """Pinocchio and coal data plus scratch arrays, reused by every start of a solve.

    The Pinocchio data is the model's and the geometry data the checker's (one
    solve at a time per process); :meth:`rows` gives the row layout of a set
    of active fingers (built once per model and set).
    """

    def __init__(self, pm: PinocchioHandModel, checker: CollisionChecker | None) -> None:
        self.pm = pm
        self.data = pm.data
        self.gdata = checker.create_data() if checker is not None else None
        #: The q :func:`_solve_from` last returned converged, while ``data`` holds its
        #: kinematics and ``gdata`` (if any) the checker's update at them; else None.
        self.placed: np.ndarray | None = None

    def rows(self, active: tuple[bool, ...]) -> _Rows:
        """The row layout and buffers of the active fingers ``active``."""
        layouts = self.pm.row_layouts
        layout = layouts.get(active)
        if layout is None:
            layout = layouts[active] = _Rows(self.pm, active)
        return layout


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _spd_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``a x = b`` for a symmetric positive definite ``a`` (damped normal equations).

    LAPACK's Cholesky solver directly: ``numpy.linalg.solve`` spends more time in
    its Python checks than in the 22 x 22 factorisation.
    """
    _c, x, info = _dposv(a, b, lower=False, overwrite_a=False, overwrite_b=False)
    if info != 0:  # not positive definite (never with the damping): the general solver
        return np.linalg.solve(a, b)
    return np.asarray(x)


def _collision_rows(
    pm: PinocchioHandModel,
    jac: np.ndarray,
    pts: np.ndarray,
    other: np.ndarray,
    dirs: np.ndarray,
    joint: np.ndarray,
    other_joint: np.ndarray,
) -> np.ndarray:
    """Rows ``dirs . (J(pts) - J(other))`` (k, nv) of near pairs (points on joints ``joint``,
    ``other_joint``; see :meth:`CollisionChecker.near_arrays`).

    ``jac`` is the WORLD-frame joint Jacobian ``data.J``; a point p on joint j
    moves with ``support[j] * (J_lin - [p]x J_ang)``, so the row of direction d
    is ``support[j] * ([d, p x d] . J)``; the other point's term is zero for
    the object (joint 0, an all-zero support).
    """
    u = np.empty((len(pts), 6))
    u[:, :3] = dirs
    d_yzx, d_zxy = dirs.take(_YZX, axis=1), dirs.take(_ZXY, axis=1)
    u[:, 3:] = pts.take(_YZX, axis=1) * d_zxy - pts.take(_ZXY, axis=1) * d_yzx
    w = np.empty((len(pts), 6))
    w[:, :3] = dirs
    w[:, 3:] = other.take(_YZX, axis=1) * d_zxy - other.take(_ZXY, axis=1) * d_yzx
    support = pm.support
    first = support.take(joint, axis=0)
    second = support.take(other_joint, axis=0)
    return (u @ jac) * first - (w @ jac) * second


def _step_numpy(
    layout: _Rows,
    jac: np.ndarray,
    pos: np.ndarray,
    pads: np.ndarray,
    e: np.ndarray,
    theta: np.ndarray,
    inward_act: np.ndarray,
    near: tuple[np.ndarray, ...] | None,
    pm: PinocchioHandModel,
    q: np.ndarray,
    q0_fingers: np.ndarray,
    w_post: float,
    s: _Settings,
    limits: tuple[float, np.ndarray, np.ndarray],
) -> np.ndarray:
    """The step ``dq`` of one iteration with NumPy (what ``_step_jit.lm_step`` computes).

    ``limits`` is (theta_goal, lower_in, upper_in). The rows are ``layout``'s
    coefficients times ``data.J`` (its buffers are overwritten), then the
    collision rows of ``near``.
    """
    theta_goal, lower_in, upper_in = limits
    nv = jac.shape[1]
    coef, rhs, mask = layout.coef, layout.rhs, layout.mask
    n_pos = layout.n_pos
    pad_weight = s.pad_weight
    add_reduce, max_reduce = np.add.reduce, np.maximum.reduce
    coef.reshape(-1).put(layout.skew_flat, pos.take(layout.skew_src) * layout.skew_sign)
    rhs[:n_pos] = e.reshape(-1)
    n_rows = n_pos
    turn = (theta > theta_goal).nonzero()[0]
    if len(turn):
        pa, pb = pads.take(turn, axis=0), inward_act.take(turn, axis=0)
        c = pa.take(_YZX, axis=1) * pb.take(_ZXY, axis=1)  # rows of pa x pb
        c -= pa.take(_ZXY, axis=1) * pb.take(_YZX, axis=1)
        cn = np.sqrt(add_reduce(c * c, 1))
        for j in (cn < 1e-9).nonzero()[0]:  # pad exactly opposite: any orthogonal axis
            a = pads[turn[j]]
            c[j] = _cross(a, np.array([1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0]))
            cn[j] = math.sqrt(float(c[j] @ c[j]))
        n_rows = n_pos + len(turn)
        coef[n_pos:n_rows, 3:] = (pad_weight / cn)[:, None] * c
        layout.tip_mask.take(turn, axis=0, out=mask[n_pos:n_rows])
        rhs[n_pos:n_rows] = pad_weight * (theta.take(turn) - theta_goal)
    jac_all = layout.rows[:n_rows]
    np.matmul(coef[:n_rows], jac, out=jac_all)
    jac_all *= mask[:n_rows]
    e_all = rhs[:n_rows]
    if near is not None:
        jac_all = np.vstack([jac_all, _collision_rows(pm, jac, *near[1:])])
        e_all = np.concatenate([e_all, s.collision_safe - near[0]])
    e_sq = float(e_all @ e_all)
    jtj = jac_all.T @ jac_all
    jte = jac_all.T @ e_all
    diagonal = jtj.reshape(-1)[:: nv + 1]  # a view: adding to it adds lam * I
    if w_post > 1e-5:
        w2 = w_post * w_post
        e_post = q0_fingers - q[7:]
        diagonal[6:] += w2
        jte[6:] += w2 * e_post
        e_sq += w2 * float(e_post @ e_post)
    lam = s.damping + s.damping_error * e_sq
    diagonal += lam
    dq = _spd_solve(jtj, jte)
    # Freeze joints that would be pushed through a limit, and re-solve.
    qj = q[7:]
    dqj = dq[6:]
    blocked = ((qj <= lower_in) & (dqj < 0)) | ((qj >= upper_in) & (dqj > 0))
    if blocked.any():
        idx = blocked.nonzero()[0] + 6
        jtj[idx, :] = 0.0
        jtj[:, idx] = 0.0
        jtj[idx, idx] = 1.0
        jte[idx] = 0.0
        dq = _spd_solve(jtj, jte)
    scale = max(
        1.0,
        float(max_reduce(np.abs(dq[6:]))) / s.max_joint_step,
        math.sqrt(float(dq[:3] @ dq[:3])) / s.max_palm_step,
        math.sqrt(float(dq[3:6] @ dq[3:6])) / s.max_joint_step,
    )
    if scale > 1.0:
        dq /= scale
    return dq


def _solve_from(
    pm: PinocchioHandModel,
    q: np.ndarray,
    targets: GraspTargets,
    checker: CollisionChecker | None,
    tolerances: IKTolerances,
    s: _Settings,
    work: _Workspace,
) -> tuple[np.ndarray, int]:
    """One damped-least-squares descent from ``q``; returns the best q and iterations.

    Collisions are only queried once the tips and pads have converged (most
    grasps never need a collision row); from the first violation on, the
    near pairs are re-queried every iteration and each gets a row.

    Every row comes from the one WORLD-frame joint Jacobian ``data.J`` of the
    iteration (tip and pad rows by one product with the coefficients in
    ``work``). The step solves the normal equations of the stacked rows
    directly; the posture term (a diagonal block) is added to them instead of
    being stacked. ``work`` holds the data and buffers reused by every start.
    """
    model = pm.model
    data = work.data
    gdata = work.gdata
    work.placed = None
    q0_fingers = q[7:].copy()
    theta_goal = 0.5 * targets.alpha
    theta_ok = targets.alpha - tolerances.pad_margin_rad - math.radians(0.5)
    tip_ok = 0.25 * tolerances.tip_m
    best_q, best_merit = q.copy(), math.inf
    stall = 0
    it = 0
    history: list[float] = []  # best merit after each iteration
    w_post = s.posture_weight
    collision_mode = False
    nv = model.nv
    lower, upper = pm.lower, pm.upper
    lower_in, upper_in = lower + 1e-9, upper - 1e-9
    active = targets.active
    layout = work.rows(tuple(active))
    tip_mask = layout.tip_mask
    frames = layout.frames
    o_m_f = data.oMf  # the placements vector, updated in place by Pinocchio
    # [R | t] of every frame, read in place (None: read the tip frames one by one).
    frame_rows = pm.frame_rows if data is pm.data else None
    frame_index = layout.frame_index
    act = np.asarray(active, dtype=bool)
    centres_act = targets.centres[act]
    inward_act = targets.inward[act]
    pad_act3 = pm.pad_axes[act][:, :, None]  # (m, 3, 1): pad axes for a batched product
    add_reduce, max_reduce = np.add.reduce, np.maximum.reduce
    pad_weight = s.pad_weight
    penetration_ok = -0.5 * tolerances.penetration_m
    clearance_ok = tolerances.finger_clearance_m + 1e-4
    # Tips of active fingers touch the object by design: no collision rows for them.
    skip_tips = (
        checker.tips_of([r for r, on in zip(pm.roles, active, strict=True) if on])
        if checker is not None
        else frozenset()
    )
    kernels = compiled("ik._step_jit")
    if kernels is not None:
        m = len(frames)
        pos, pads, e, theta = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty(m)
        pad_axes_act = np.ascontiguousarray(pad_act3[:, :, 0])
        params = np.array(
            [
                *(theta_goal, pad_weight, s.collision_safe, w_post),
                *(s.damping, s.damping_error, s.max_joint_step, s.max_palm_step),
            ]
        )
        dq = np.empty(nv)
        empty, empty3, no_joint = np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        no_near: tuple[np.ndarray, ...] = (empty, empty3, empty3, empty3, no_joint, no_joint)
    for it in range(1, s.max_iterations + 1):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        jac = data.J  # (6, nv), WORLD frame: a view, valid until the next kinematics call
        if frame_rows is not None:
            placements = frame_rows[frame_index]  # (m, 3, 4): [R | t], a copy
        else:
            placements = np.array([o_m_f[f].homogeneous for f in frames])  # (m, 4, 4)
        if kernels is not None:
            sq_err, max_err, pad_excess = kernels.tip_terms(
                placements, centres_act, inward_act, pad_axes_act, theta_ok, pos, pads, e, theta
            )
        else:
            pos = placements[:, :3, 3]
            # Ufuncs and their reductions directly: their Python wrappers (einsum, clip,
            # sum, max, flatnonzero) cost more than the work on these few numbers.
            pads = np.matmul(placements[:, :3, :3], pad_act3)[:, :, 0]
            e = centres_act - pos
            e2 = add_reduce(e * e, 1)
            sq_err = float(add_reduce(e2))
            max_err = math.sqrt(float(max_reduce(e2)))
            cos = np.minimum(np.maximum(add_reduce(pads * inward_act, 1), -1.0), 1.0)
            theta = np.arccos(cos)
            pad_excess = float(add_reduce(np.maximum(theta - theta_ok, 0.0)))
        pad_ok = pad_excess == 0.0
        violation = 0.0
        collision_ok = True
        near = None
        if (
            gdata is not None
            and checker is not None
            and (collision_mode or (max_err < tip_ok and pad_ok))
        ):
            checker.update(model, data, gdata)
            near = checker.near_arrays(gdata, s.collision_active, skip=skip_tips)
            if near is not None:
                dist, other_joint = near[0], near[5]
                on_object = other_joint == 0
                collision_ok = not bool(
                    (np.where(on_object, penetration_ok, clearance_ok) > dist).any()
                )
                for d in dist.tolist():
                    violation += max(0.0, -d)
            if not collision_ok:
                collision_mode = True
        merit = sq_err + (pad_weight * pad_excess) ** 2 + violation**2
        if merit < best_merit - 1e-12:
            best_merit, best_q, stall = merit, q.copy(), 0
        else:
            stall += 1
        if max_err < tip_ok and pad_ok and collision_ok:
            # data holds q's kinematics, and gdata (with a checker) its update at them.
            if data is pm.data and (checker is None or gdata is not None):
                work.placed = q
            return q, it
        history.append(best_merit)
        if stall >= s.stall_iterations:
            break
        if (
            it > s.slow_from
            and max_err > s.slow_tip
            and best_merit > s.slow_ratio * history[it - 1 - s.slow_window]
        ):
            break
        if kernels is not None:
            params[3] = w_post
            rows_near = no_near if near is None else near
            kernels.lm_step(
                *(jac, pos, pads, e, theta, inward_act, tip_mask, *rows_near),
                *(pm.support, q, q0_fingers, lower_in, upper_in, params, dq),
            )
        else:
            dq = _step_numpy(
                layout,
                jac,
                pos,
                pads,
                e,
                theta,
                inward_act,
                near,
                pm,
                q,
                q0_fingers,
                w_post,
                s,
                (theta_goal, lower_in, upper_in),
            )
        if w_post > 1e-5:
            w_post *= s.posture_decay
        q = pin.integrate(model, q, dq)
        qj = q[7:]
        np.minimum(np.maximum(qj, lower, out=qj), upper, out=qj)  # np.clip, without its overhead
    return best_q, it


def _least_bad(
    judged: list[tuple[float, int, np.ndarray, IKResult | None]],
    judge: Any,
) -> IKResult:
    """The result of least badness, the first start among equals, judging in full lazily.

    ``judged`` holds (badness, or a lower bound of it when the result is None;
    start number; q; the result judged in full, or None). Starts are taken by
    increasing bound; one whose bound exceeds the best badness found (or equals
    it with a later start number) cannot be chosen and is not judged in full
    (``judge(q, k)``).
    """
    if any(math.isnan(j[0]) for j in judged):  # no order to prune by: judge all, in turn
        first: IKResult | None = None
        for _bound, k, q, res in judged:
            full = res if res is not None else judge(q, k)
            if first is None or full.badness() < first.badness():
                first = full
        if first is None:
            raise ValueError("no start to choose from")
        return first
    order = sorted(judged, key=lambda j: (j[0], j[1]))
    _bound, k, q, res = order[0]
    best = res if res is not None else judge(q, k)
    best_key = (best.badness(), k)
    for bound, k, q, res in order[1:]:
        if (bound, k) > best_key:
            break
        full = res if res is not None else judge(q, k)
        key = (full.badness(), k)
        if key < best_key:
            best, best_key = full, key
    return best


def solve_pinocchio(
    hand: Hand,
    targets: GraspTargets,
    *,
    obstacle: trimesh.Trimesh | None,
    tolerances: IKTolerances,
    rng: np.random.Generator,
    max_starts: int = 6,
    max_iterations: int = 60,
    check_finger_collisions: bool = True,
    start: np.ndarray | None = None,
) -> IKResult:
    """Solve one finger assignment with the Pinocchio backend.

    Parameters
    ----------
    hand : Hand
    targets : GraspTargets
    obstacle : trimesh.Trimesh or None
        Object mesh in the object frame; None skips hand-object checks.
    tolerances : IKTolerances
    rng : numpy.random.Generator
        Source of the perturbed starts.
    max_starts : int
        Starts tried before giving up (stops at the first feasible one).
    max_iterations : int
        Iterations per start.
    start : np.ndarray, shape (nq,), optional
        A configuration tried first (counted in ``max_starts``), e.g. a known
        solution of nearby targets; judged like any other start.

    Returns
    -------
    IKResult
        The first feasible solution, else the least bad one.
    """
    t0 = time.perf_counter()
    pm = PinocchioHandModel.for_hand(hand)
    checker = (
        CollisionChecker.for_hand(hand, pm.model, obstacle)
        if (obstacle is not None or check_finger_collisions)
        else None
    )
    settings = _Settings(max_iterations=max_iterations)
    work = _Workspace(pm, checker)
    best: IKResult | None = None
    total_it = 0
    if start is None:
        starts = warm_starts(pm, targets, rng, max_starts)
    else:
        given = np.asarray(start, dtype=float).copy()
        if given.shape != (pm.model.nq,):
            raise ValueError(f"start must have shape ({pm.model.nq},), got {given.shape}")
        starts = [(0.0, given)]
        if max_starts > 1:
            starts += warm_starts(pm, targets, rng, max_starts - 1)
    tried = 0

    def judge(
        q: np.ndarray,
        k: int,
        placed: bool = False,
        kinematic: tuple[np.ndarray, np.ndarray, list[str], float] | None = None,
    ) -> IKResult:
        return _evaluate(
            pm,
            q,
            targets,
            checker,
            tolerances,
            backend="pinocchio",
            iterations=total_it,
            time_ms=(time.perf_counter() - t0) * 1e3,
            starts=k,
            gdata=work.gdata,
            placed=placed,
            kinematic=kinematic,
        )

    # Per start: (badness or a lower bound of it, start number, q, result or None).
    # With several starts and collisions, a start is first judged without them
    # (:func:`_kinematic_reasons`): if that finds a reason it cannot be feasible,
    # and its distances (the costly part of :func:`evaluate`) are measured only
    # if it may be the least bad result (collision reasons only add to the
    # badness). The answer is the one judging every start in full would give.
    lazy = checker is not None and len(starts) > 1
    judged: list[tuple[float, int, np.ndarray, IKResult | None]] = []
    for k, (_, q_start) in enumerate(starts, start=1):
        tried = k
        q, its = _solve_from(pm, q_start, targets, checker, tolerances, settings, work)
        total_it += its
        # Converged: the kinematics and collision placements of q are current.
        placed = work.placed is q
        kinematic = None
        if lazy:
            kinematic = _kinematic_reasons(pm, q, targets, tolerances, placed=placed)
            err, _angle, reasons, _margin = kinematic
            if reasons:
                bound = float(len(reasons)) + max(float(e * 1e3) for e in err)
                judged.append((bound, k, q, None))
                continue
        # pm.data holds the kinematics of q (placed, or just computed for ``kinematic``).
        res = judge(q, k, placed, kinematic)
        judged.append((res.badness(), k, q, res))
        if res.feasible:
            best = res
            break
    if not judged:
        raise ValueError("max_starts must be >= 1")
    if best is None:
        best = _least_bad(judged, judge)
    return replace(
        best, iterations=total_it, time_ms=(time.perf_counter() - t0) * 1e3, starts=tried
    )
