"""One finger moving, the palm and the other fingers held still.

The gait planner (:mod:`handgrasp.gait`) moves one finger at a time with the
palm fixed. :class:`FingerMover` holds what that needs for one hand and one
object:

- :meth:`FingerMover.reach`: damped least squares on the moving finger's
  joints only (four on the Allegro), the fingertip sphere centre to a
  target, the pad axis inside the friction cone about a direction, the
  finger's links pushed out of the object and away from the other fingers
  (the same rows and collision model as the full IK,
  :mod:`handgrasp.ik.pinocchio_backend`);
- :meth:`FingerMover.clearance`: the moving finger's signed distances to the
  object and to the other fingers at a configuration (one
  ``pinocchio.computeDistances`` call);
- :meth:`FingerMover.segment`: a straight joint-space segment checked at
  :data:`PATH_STEP_RAD`;
- :meth:`FingerMover.connect`: a joint-space path between two free
  configurations: the straight segment, else through one via point (the
  hand's named postures, then random samples within the joint limits).

Every distance is a signed distance in metres (negative: penetration) from
coal through Pinocchio's ``GeometryModel``, the model the IK's feasibility
test uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
import trimesh

from handgrasp.hands import Hand
from handgrasp.ik.collision import CollisionChecker
from handgrasp.ik.pinocchio_backend import PinocchioHandModel
from handgrasp.ik.tolerances import IKTolerances

__all__ = ["PATH_STEP_RAD", "Clearance", "FingerMover"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: Largest change of any joint of the moving finger between two checked
#: configurations of a path [rad]. On the Allegro (palm-to-tip chains of at
#: most 0.17 m) it moves a point of the finger by at most 1.7 mm between checks.
PATH_STEP_RAD = 0.01
#: Clearances are measured exactly up to this distance [m]; farther pairs report a
#: lower bound of at least it (the collision checker's broad phase).
CLEARANCE_WITHIN_M = 0.05
#: Random via points tried by :meth:`FingerMover.connect` after the postures.
VIA_SAMPLES = 40


@dataclass(frozen=True)
class Clearance:
    """Signed distances [m] of the moving finger at one configuration.

    ``body`` is the nearest of the finger's links other than the fingertip
    sphere to the object, ``tip`` that of the fingertip sphere, ``fingers``
    the nearest primitive of another finger (inf when there is none); exact
    up to :data:`CLEARANCE_WITHIN_M`, a lower bound beyond.
    """

    body: float
    tip: float
    fingers: float


class FingerMover:
    """Single-finger kinematics and collision queries for one hand and object."""

    def __init__(self, hand: Hand, obstacle: trimesh.Trimesh, tolerances: IKTolerances) -> None:
        self.hand = hand
        self.tolerances = tolerances
        self.pm = PinocchioHandModel.for_hand(hand)
        model = self.pm.model
        self.model = model
        self.data = model.createData()
        self.checker = CollisionChecker.for_hand(hand, model, obstacle)
        self.gdata = self.checker.create_data()
        ck = self.checker
        self._cols: dict[str, np.ndarray] = {}
        self._body_pairs: dict[str, np.ndarray] = {}
        self._tip_pairs: dict[str, np.ndarray] = {}
        self._finger_pairs: dict[str, np.ndarray] = {}
        self._mesh_tips: dict[str, list[int]] = {}
        self._piece_tip_pairs: dict[str, np.ndarray] = {}
        for i, role in enumerate(self.pm.roles):
            self._cols[role] = np.asarray(self.pm.finger_v[i], dtype=int)
            geoms = [g for g in range(ck.n_hand) if ck.hand_finger[g] == role]
            tips = ck.tips_of([role])
            body = [g for g in geoms if g not in tips]
            self._body_pairs[role] = ck.object_pairs[body].reshape(-1)
            self._tip_pairs[role] = ck.object_pairs[sorted(tips)].reshape(-1)
            # The clearance of a tip measured against the mesh itself (a non-convex
            # object) is that distance, as in the IK's test; the others' their pairs
            # with the pieces. (reach() pushes every tip off the pieces: conservative.)
            self._mesh_tips[role] = [g for g in sorted(tips) if g in ck.mesh_tips]
            piece_tips = [g for g in sorted(tips) if g not in ck.mesh_tips]
            self._piece_tip_pairs[role] = ck.object_pairs[piece_tips].reshape(-1)
            fp = ck.finger_pairs
            mine = np.isin(fp[:, 0], geoms) | np.isin(fp[:, 1], geoms)
            self._finger_pairs[role] = fp[mine, 2]
        self._lower = np.asarray(model.lowerPositionLimit)
        self._upper = np.asarray(model.upperPositionLimit)

    # ------------------------------------------------------------------ #
    # Queries.
    # ------------------------------------------------------------------ #

    def q_index(self, role: str) -> np.ndarray:
        """Indices into the configuration ``q`` of the finger's joints (palm to tip)."""
        return self._cols[role] + 1  # revolute joints after a free flyer: idx_q = idx_v + 1

    def joints(self, q: np.ndarray, role: str) -> np.ndarray:
        """The finger's joint values (palm to tip) in ``q`` [rad]."""
        return np.asarray(q)[self.q_index(role)].copy()

    def with_joints(self, q: np.ndarray, role: str, values: np.ndarray) -> np.ndarray:
        """A copy of ``q`` with the finger's joints set to ``values``."""
        out = np.array(q, dtype=float)
        out[self.q_index(role)] = values
        return out

    def tip(self, q: np.ndarray, role: str) -> tuple[np.ndarray, np.ndarray]:
        """Sphere centre (3,) [m] and pad axis (3,) of the finger at ``q``."""
        i = self.pm.roles.index(role)
        pin.framesForwardKinematics(self.model, self.data, q)
        placement = self.data.oMf[self.pm.tip_frames[i]]
        return (
            np.array(placement.translation),
            np.asarray(placement.rotation) @ self.pm.pad_axes[i],
        )

    def clearance(self, q: np.ndarray, role: str) -> Clearance:
        """The finger's signed distances to the object and the other fingers at ``q``."""
        pin.forwardKinematics(self.model, self.data, q)
        self.checker.update(self.model, self.data, self.gdata)
        dist = self.checker.distances(self.gdata, CLEARANCE_WITHIN_M)
        body, tip, fingers = (
            self._body_pairs[role],
            self._piece_tip_pairs[role],
            self._finger_pairs[role],
        )
        tip_d = float(dist[tip].min()) if len(tip) else math.inf
        if self._mesh_tips[role]:
            on_mesh = self.checker.mesh_tip_distances(self.gdata, self._mesh_tips[role])
            tip_d = min(tip_d, *(on_mesh[g] for g in self._mesh_tips[role]))
        return Clearance(
            float(dist[body].min()) if len(body) else math.inf,
            tip_d,
            float(dist[fingers].min()) if len(fingers) else math.inf,
        )

    def free(self, c: Clearance, *, tip_touches: bool) -> bool:
        """Whether a configuration's clearance is allowed on a path.

        The finger's links may not be deeper in the object than the IK's
        penetration tolerance; the fingertip neither, and it must be clear of
        the object (distance >= 0) unless ``tip_touches`` (the retreat and
        approach along a contact normal); other fingers no closer than the
        IK's finger clearance.
        """
        tol = self.tolerances
        tip_floor = -tol.penetration_m if tip_touches else 0.0
        return (
            c.body >= -tol.penetration_m
            and c.tip >= tip_floor
            and c.fingers >= tol.finger_clearance_m
        )

    # ------------------------------------------------------------------ #
    # Paths.
    # ------------------------------------------------------------------ #

    def segment(
        self, q: np.ndarray, role: str, a: np.ndarray, b: np.ndarray, *, tip_touches: bool
    ) -> float | None:
        """Check the straight joint segment ``a -> b`` of the finger (others as in ``q``).

        Configurations are checked every :data:`PATH_STEP_RAD` of the largest
        joint change, both ends included. Returns the smallest clearance [m]
        met (the body, the fingers, and the tip unless ``tip_touches``), or
        None when a configuration is not :meth:`free`.
        """
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        steps = max(1, math.ceil(float(np.abs(b - a).max(initial=0.0)) / PATH_STEP_RAD))
        low = math.inf
        for t in np.linspace(0.0, 1.0, steps + 1):
            c = self.clearance(self.with_joints(q, role, a + t * (b - a)), role)
            if not self.free(c, tip_touches=tip_touches):
                return None
            low = min(low, c.body, c.fingers, math.inf if tip_touches else c.tip)
        return low

    def connect(
        self,
        q: np.ndarray,
        role: str,
        a: np.ndarray,
        b: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[list[np.ndarray], float] | None:
        """A collision-free joint path of the finger from ``a`` to ``b``, or None.

        The straight segment first; else one via point ``v`` with both
        segments ``a -> v -> b`` free: the finger's joints of each named
        posture of the hand, then :data:`VIA_SAMPLES` uniform samples of its
        joint limits (from ``rng``), nearest to the midpoint first. Returns
        the joint waypoints (the ends included) and the smallest clearance [m].
        """
        low = self.segment(q, role, a, b, tip_touches=False)
        if low is not None:
            return [np.asarray(a, float), np.asarray(b, float)], low
        idx = self.q_index(role)
        lo, hi = self._lower[idx], self._upper[idx]
        vias = [
            np.array([self.hand.posture(p)[self.pm.joint_names[k - 7]] for k in idx])
            for p in sorted(self.hand.postures)
        ]
        samples = rng.uniform(lo, hi, size=(VIA_SAMPLES, len(idx)))
        mid = 0.5 * (np.asarray(a) + np.asarray(b))
        order = np.argsort(np.abs(samples - mid).max(axis=1))
        vias += list(samples[order])
        for v in vias:
            if not self.free(self.clearance(self.with_joints(q, role, v), role), tip_touches=False):
                continue
            first = self.segment(q, role, a, v, tip_touches=False)
            if first is None:
                continue
            second = self.segment(q, role, v, b, tip_touches=False)
            if second is not None:
                return [np.asarray(a, float), v, np.asarray(b, float)], min(first, second)
        return None

    # ------------------------------------------------------------------ #
    # Inverse kinematics of one finger.
    # ------------------------------------------------------------------ #

    def reach(
        self,
        q: np.ndarray,
        role: str,
        centre: np.ndarray,
        inward: np.ndarray,
        alpha: float,
        *,
        touching: bool,
        max_iterations: int = 60,
        pad_weight: float = 0.05,
        damping: float = 1e-6,
        max_step: float = 0.3,
    ) -> tuple[np.ndarray, bool]:
        """Move the finger's joints so that its sphere centre reaches ``centre``.

        The pad axis is driven to within half of ``alpha`` of ``inward`` (it
        must end within ``alpha`` less half a degree). Once the tip and the
        pad have converged, the finger's links are pushed out of the object
        and away from the other fingers (rows as in the full IK); the fingertip
        sphere's own object distance is left out when ``touching`` (it rests
        on the contact). Joint limits are hard (clipped, pushing columns frozen).

        Returns the configuration reached (palm and other fingers as in
        ``q``) and whether it converged: tip within a quarter of the IK's tip
        tolerance, pad inside, no link deeper than half the penetration
        tolerance, other fingers no closer than the finger clearance.
        """
        model, data = self.model, self.data
        i = self.pm.roles.index(role)
        frame = self.pm.tip_frames[i]
        pad_axis = self.pm.pad_axes[i]
        cols = self._cols[role]
        qi = cols + 1
        lo, hi = self._lower[qi], self._upper[qi]
        inward = np.asarray(inward, dtype=float)
        inward = inward / np.linalg.norm(inward)
        tol = self.tolerances
        theta_goal = 0.5 * alpha
        theta_ok = alpha - math.radians(0.5)
        tip_ok = 0.25 * tol.tip_m
        q = np.array(q, dtype=float)
        ck = self.checker
        pairs = np.r_[self._body_pairs[role], self._finger_pairs[role]]
        if not touching:
            pairs = np.r_[pairs, self._tip_pairs[role]]
        collision_mode = False
        best_q, best_merit = q.copy(), math.inf
        eye = np.eye(len(cols))
        for _ in range(max_iterations):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            jac = pin.getFrameJacobian(model, data, frame, _LWA)[:, cols]
            placement = data.oMf[frame]
            e = np.asarray(centre) - np.asarray(placement.translation)
            pad = np.asarray(placement.rotation) @ pad_axis
            theta = math.acos(max(-1.0, min(1.0, float(pad @ inward))))
            rows = [jac[:3]]
            rhs = [e]
            if theta > theta_goal:
                c = np.cross(pad, inward)
                cn = float(np.linalg.norm(c))
                if cn > 1e-9:
                    rows.append((pad_weight / cn) * (c @ jac[3:])[None])
                    rhs.append(np.array([pad_weight * (theta - theta_goal)]))
            err = float(np.linalg.norm(e))
            converged = err < tip_ok and theta < theta_ok
            violation = 0.0
            clear = True
            if collision_mode or converged:
                ck.update(model, data, self.gdata)
                dist = ck.distances(self.gdata, 2e-3)
                for pair in pairs[dist[pairs] < 2e-3]:
                    d, p1, p2, direction = ck._pair(self.gdata, int(pair))
                    a_geom, b_geom = ck._pairs[int(pair)].first, ck._pairs[int(pair)].second
                    ja = self._point_jacobian(int(ck.hand_joint[a_geom]), p1)
                    if b_geom < ck.n_hand:  # another finger: only this finger's columns move
                        jb = self._point_jacobian(int(ck.hand_joint[b_geom]), p2)
                        jp = ja - jb
                        bad = d < tol.finger_clearance_m + 1e-4
                    else:
                        jp = ja
                        bad = d < -0.5 * tol.penetration_m
                    clear = clear and not bad
                    violation += max(0.0, -d)
                    rows.append((direction @ jp[:, cols])[None])
                    rhs.append(np.array([1e-3 - d]))
                if not clear:
                    collision_mode = True
            merit = err**2 + (pad_weight * max(0.0, theta - theta_ok)) ** 2 + violation**2
            if merit < best_merit - 1e-14:
                best_merit, best_q = merit, q.copy()
            if converged and clear:
                return q, True
            jr = np.vstack(rows)
            er = np.concatenate(rhs)
            jtj = jr.T @ jr + (damping + 0.05 * float(er @ er)) * eye
            dq = np.linalg.solve(jtj, jr.T @ er)
            qj = q[qi]
            blocked = ((qj <= lo + 1e-9) & (dq < 0)) | ((qj >= hi - 1e-9) & (dq > 0))
            if blocked.any():
                keep = ~blocked
                dq = np.zeros_like(dq)
                sub = jtj[np.ix_(keep, keep)]
                dq[keep] = np.linalg.solve(sub, (jr.T @ er)[keep])
            big = float(np.abs(dq).max(initial=0.0))
            if big > max_step:
                dq *= max_step / big
            q[qi] = np.clip(qj + dq, lo, hi)
        return best_q, False

    def _point_jacobian(self, joint: int, point: np.ndarray) -> Any:
        """Linear Jacobian (3, nv) of a world point fixed to ``joint`` (Jacobians computed)."""
        jac = pin.getJointJacobian(self.model, self.data, joint, _LWA)
        r = np.asarray(point) - np.asarray(self.data.oMi[joint].translation)
        skew = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
        return jac[:3] - skew @ jac[3:]
