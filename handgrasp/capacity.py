"""Torque-limited load capacity of a grasp held by a hand.

Force closure says that *some* squeeze resists *any* wrench, with unlimited finger
force. A real fingertip pushes a few newtons: what matters for a user is how heavy an
object the hand holds with its joint torque limits, and whether it still holds it when
one finger lifts. This module answers that with one linear programme per gravity
direction.

The linear programme
--------------------
Contacts ``i`` at points ``p_i`` [m] of the object frame, inward unit normals ``n_i``,
friction coefficient ``mu``. Each contact force is a non-negative combination of the
``m`` edges of the pyramid **inscribed** in the Coulomb cone,
``f_i = sum_k lam_ik e_ik``, ``e_ik = n_i + mu (cos t_k u_i + sin t_k v_i)``,
``t_k = 2 pi k / m``, ``lam >= 0`` (``m = 8`` by default). The finger touching contact
``i`` has the linear-velocity Jacobian ``J_i`` (3 x 4) of the contact point (a point of
its distal link) with respect to its four joints; the joint torques holding the
force are ``tau_i = J_i^T f_i`` and must satisfy ``|tau_i| <= tau_max`` joint by joint.
For a gravity direction ``d`` (unit, object frame) and the centre of mass ``c``, the
largest weight ``W = m g`` [N] the grasp resists is::

    maximise W  subject to   sum_i f_i = -W d,   sum_i p_i x f_i = -W c x d,
                             f_i in the inscribed pyramid,  |J_i^T f_i| <= tau_max.

An inscribed pyramid is a subset of the cone, so every force it admits is admissible:
the LP value is a **lower bound** on the capacity with circular cones. It is at least
the exact capacity for the friction coefficient ``mu cos(pi / m)`` (0.924 mu for
``m = 8``), because that narrower circular cone fits inside the pyramid.
``capacity_kg`` is the smallest ``W / g`` over the six directions ``+-x, +-y, +-z`` of
the object frame. The weight of the fingers themselves is taken as compensated by the
hand's controller (it is not counted against the torque limits); each force is capped
at :data:`FORCE_CAP_N` so that a finger at a singular configuration (a joint torque
that does not bound a force component) does not make the LP unbounded.

Torque limits come from the hand model: the optional ``[effort_limits]`` table of
``hand.toml`` (``default = N m`` and ``"joint name" = N m``), else the URDF's
``<limit effort>``. The bundled Allegro files set 0.7 N m, the torque an Allegro
joint sustains; the example-robot-data URDF says 15 N m, which no Allegro motor gives.
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog

from handgrasp._validate import as_mu, as_points, as_unit_vectors
from handgrasp.exceptions import HandModelError, InvalidArgumentError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python 3.10
    import tomli as tomllib

if TYPE_CHECKING:
    from handgrasp.hands import Hand
    from handgrasp.polyhedron import Polyhedron
    from handgrasp.ranking import Plan, RankedGrasp

__all__ = [
    "DEFAULT_DENSITY",
    "DEFAULT_EDGES",
    "FORCE_CAP_N",
    "GRAVITY",
    "GRAVITY_DIRECTIONS",
    "Capacity",
    "GraspCapacity",
    "annotate_capacity",
    "capacity_note",
    "contact_jacobians",
    "default_mass",
    "grasp_capacity",
    "held_capacity",
    "load_capacity",
    "plan_contact_forces",
    "torque_limits",
]

#: Standard gravity [m/s^2].
GRAVITY = 9.81
#: Edges of the inscribed friction pyramid (it contains the cone of 0.924 mu).
DEFAULT_EDGES = 8
#: Density [kg/m^3] giving the default object mass (mesh volume x density): a light
#: plastic or wooden part. 500 kg/m^3 makes the 12 x 9 x 7.5 cm box 0.41 kg.
DEFAULT_DENSITY = 500.0
#: Largest force [N] one contact may carry in the LP (keeps singular fingers bounded).
FORCE_CAP_N = 200.0
#: The six gravity directions of the object frame, in the order +x, -x, +y, -y, +z, -z.
GRAVITY_DIRECTIONS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float
)
GRAVITY_DIRECTIONS.flags.writeable = False
#: Names of the six directions, in the order of :data:`GRAVITY_DIRECTIONS`.
DIRECTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass(frozen=True)
class Capacity:
    """Load capacity of one set of contacts, per gravity direction.

    Attributes
    ----------
    directions : np.ndarray, shape (k, 3)
        Gravity directions (unit, object frame).
    weight_n : np.ndarray, shape (k,)
        Largest weight m g [N] resisted in each direction (0 when none is).
    forces : np.ndarray, shape (k, n, 3)
        Contact forces on the object [N] achieving ``weight_n`` (a certificate).
    edges : int
        Edges of the inscribed friction pyramid used.
    joint_load : np.ndarray, shape (k, sum of j_i)
        ``|tau| / tau_max`` of every joint (contact by contact) at those forces: the
        joints at 1 are the ones that limit the capacity.
    """

    directions: np.ndarray
    weight_n: np.ndarray
    forces: np.ndarray
    edges: int
    joint_load: np.ndarray

    @property
    def kg(self) -> np.ndarray:
        """Capacity per direction [kg], shape (k,)."""
        return self.weight_n / GRAVITY

    @property
    def capacity_kg(self) -> float:
        """The worst direction's capacity [kg]."""
        return float(self.weight_n.min() / GRAVITY) if len(self.weight_n) else 0.0

    @property
    def worst_direction(self) -> int:
        """Index of the worst direction."""
        return int(np.argmin(self.weight_n))


@dataclass(frozen=True)
class GraspCapacity:
    """Capacity of a four-finger grasp and of the three fingers left by each lift.

    Attributes
    ----------
    full : Capacity
        All four contacts.
    lifts : tuple of Capacity
        ``lifts[l]``: the three contacts other than ``l`` (l = 0..3); empty unless
        there are four contacts.
    torque_limits : np.ndarray, shape (n, 4)
        Limit [N m] of each joint of the finger at each contact.
    """

    full: Capacity
    lifts: tuple[Capacity, ...]
    torque_limits: np.ndarray
    #: Finger role at each contact (0..3).
    roles: tuple[str, ...] = ()
    #: Joint names of each contact's finger.
    joint_names: tuple[tuple[str, ...], ...] = ()

    def explain(self, lifted: int | None) -> str:
        """Why the capacity is what it is: worst direction and the joints at their limit.

        ``lifted``: the lifted contact (None: all four fingers).
        """
        cap = self.full if lifted is None else self.lifts[lifted]
        keep = [k for k in range(4) if k != lifted]
        names = [f"{self.roles[k]} {j}" for k in keep for j in self.joint_names[k]]
        w = cap.worst_direction
        if cap.weight_n[w] <= 0.0:
            # The pyramids lie inside the cones: a triple that is force closure by less
            # than the friction angle they cut off has no certificate here either.
            return (
                f"gravity along {DIRECTION_NAMES[w]} is resisted by no forces inside the "
                f"{cap.edges}-edge pyramids inscribed in the friction cones (a lower bound: "
                "those contacts are not force closure, or are by less than the friction "
                "angle the pyramids cut off)"
            )
        at_limit = [n for n, r in zip(names, cap.joint_load[w], strict=True) if r > 0.999]
        limit = ", ".join(at_limit) if at_limit else "none (the friction cones limit it)"
        return (
            f"worst with gravity along {DIRECTION_NAMES[w]} of the object frame "
            f"({cap.capacity_kg:.3f} kg); joints at their torque limit: {limit}"
        )

    def quality_terms(self) -> dict[str, float]:
        """The keys added to a ranking entry's ``quality``."""
        out = {"capacity_kg": self.full.capacity_kg}
        for k, c in enumerate(self.lifts):
            out[f"capacity_lift{k}_kg"] = c.capacity_kg
        return out


# --------------------------------------------------------------------------- #
# The LP on arrays.
# --------------------------------------------------------------------------- #


def _tangents(n_in: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents (u, v) per inward normal, shape (n, 3) each."""
    helper = np.where(np.abs(n_in[:, [0]]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(n_in, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(n_in, u)
    return u, v


def pyramid_edges(normals: np.ndarray, mu: float, edges: int) -> np.ndarray:
    """Edges of the inscribed pyramids, shape (n, edges, 3), for outward ``normals``."""
    n_in = -normals
    u, v = _tangents(n_in)
    t = 2.0 * np.pi * np.arange(edges) / edges
    return (
        n_in[:, None, :]
        + mu * np.cos(t)[None, :, None] * u[:, None, :]
        + mu * np.sin(t)[None, :, None] * v[:, None, :]
    )


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class _Problem:
    """The matrices shared by the capacity and force-planning LPs."""

    def __init__(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        mu: float,
        jacobians: Sequence[npt.ArrayLike],
        limits: Sequence[npt.ArrayLike],
        edges: int,
    ) -> None:
        n = len(points)
        self.n, self.m = n, edges
        e = pyramid_edges(normals, mu, edges)  # (n, m, 3)
        self.e = e
        # Wrench of each edge on the object: (6, n m).
        flat = e.reshape(n * edges, 3)
        moments = np.cross(np.repeat(points, edges, axis=0), flat)
        self.wrench = np.vstack([flat.T, moments.T])
        # Joint torques: tau = J_i^T f_i, rows per joint, columns per edge.
        rows, bounds = [], []
        for i in range(n):
            jt = np.asarray(jacobians[i], dtype=float).T @ e[i].T  # (joints_i, m)
            block = np.zeros((jt.shape[0], n * edges))
            block[:, i * edges : (i + 1) * edges] = jt
            rows.append(block)
            bounds.append(np.asarray(limits[i], dtype=float))
        self.torque = np.vstack(rows) if rows else np.zeros((0, n * edges))
        self.tau_max = np.concatenate(bounds) if bounds else np.zeros(0)
        # Force cap: the normal component sum_k lam_ik <= FORCE_CAP_N.
        cap = np.zeros((n, n * edges))
        for i in range(n):
            cap[i, i * edges : (i + 1) * edges] = 1.0
        self.cap = cap

    def forces(self, lam: np.ndarray) -> np.ndarray:
        lam = lam.reshape(self.n, self.m)
        return np.einsum("ik,ikj->ij", lam, self.e)


def _checked(
    points: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    jacobians: Sequence[npt.ArrayLike],
    torque_limits: Sequence[npt.ArrayLike],
    center_of_mass: npt.ArrayLike,
    edges: int,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """:func:`load_capacity`'s inputs checked: points, normals, mu, centre of mass."""
    pts = as_points("points", points)
    nrm = as_unit_vectors("normals", normals, len(pts))
    mu = as_mu(mu)
    com = as_points("center_of_mass", np.reshape(center_of_mass, (1, 3)), 1)[0]
    if len(jacobians) != len(pts) or len(torque_limits) != len(pts):
        raise InvalidArgumentError(
            "jacobians",
            len(jacobians),
            f"one Jacobian and one limit vector per contact ({len(pts)})",
        )
    if edges < 3:
        raise InvalidArgumentError("edges", edges, "at least 3 pyramid edges")
    for i, lim in enumerate(torque_limits):
        if np.any(np.asarray(lim, dtype=float) < 0):
            raise InvalidArgumentError(f"torque_limits[{i}]", lim, "non-negative [N m]")
    return pts, nrm, mu, com


def load_capacity(
    points: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    jacobians: Sequence[npt.ArrayLike],
    torque_limits: Sequence[npt.ArrayLike],
    center_of_mass: npt.ArrayLike,
    *,
    edges: int = DEFAULT_EDGES,
    directions: npt.ArrayLike | None = None,
) -> Capacity:
    """Largest weight resisted per gravity direction (the LP of the module docstring).

    Parameters
    ----------
    points : array-like, shape (n, 3)
        Contact points [m], object frame.
    normals : array-like, shape (n, 3)
        Outward unit normals of the object at the contacts.
    mu : float
        Coulomb friction coefficient.
    jacobians : sequence of array-like, shape (3, j_i)
        Linear-velocity Jacobian of each contact point [m/rad], object frame.
    torque_limits : sequence of array-like, shape (j_i,)
        Joint torque limits [N m] of each contact's finger.
    center_of_mass : array-like, shape (3,)
        Centre of mass of the object [m].
    edges : int
        Pyramid edges (>= 3).
    directions : array-like, shape (k, 3), optional
        Gravity directions; default :data:`GRAVITY_DIRECTIONS`.

    Returns
    -------
    Capacity

    Raises
    ------
    InvalidArgumentError
        Mismatched lengths, ``edges < 3``, negative torque limits.
    """
    pts, nrm, mu, com = _checked(
        points, normals, mu, jacobians, torque_limits, center_of_mass, edges
    )
    dirs = GRAVITY_DIRECTIONS if directions is None else as_unit_vectors("directions", directions)
    prob = _Problem(pts, nrm, mu, jacobians, torque_limits, edges)
    d = np.array(dirs, dtype=float)
    return _capacity(prob, _solve_directions([prob], com, d)[0], d)


def _capacity(prob: _Problem, solutions: list[np.ndarray | None], dirs: np.ndarray) -> Capacity:
    """The :class:`Capacity` of ``prob`` from its LP solutions, one per direction."""
    weights, forces, loads = [], [], []
    for res_x in solutions:
        if res_x is None:  # pragma: no cover - W = 0, lam = 0 is always feasible
            weights.append(0.0)
            forces.append(np.zeros((prob.n, 3)))
            loads.append(np.zeros(len(prob.tau_max)))
            continue
        weights.append(float(res_x[-1]) if res_x[-1] > 0 else 0.0)
        forces.append(prob.forces(res_x[:-1]))
        tau = prob.torque @ res_x[:-1]
        loads.append(np.abs(tau) / np.maximum(prob.tau_max, 1e-12))
    w = np.array(weights)
    f = np.array(forces)
    w.flags.writeable = False
    f.flags.writeable = False
    d = np.array(dirs)
    d.flags.writeable = False
    jl = np.array(loads)
    jl.flags.writeable = False
    return Capacity(d, w, f, prob.m, jl)


def _solve_directions(
    probs: Sequence[_Problem], com: np.ndarray, dirs: np.ndarray
) -> list[list[np.ndarray | None]]:
    """The capacity LP of every problem and gravity direction, solved as one LP.

    The LPs share no variable, so maximising the sum of their weights
    maximises each (the feasible set is their product): one HiGHS call for
    all of them instead of one per problem and direction, whose set-up
    dominated the solves. The block-diagonal constraint matrices are built as
    coordinate lists directly. Returns, per problem and direction, its
    variables (pyramid tensions, then W), or None.
    """
    from scipy import sparse

    k = len(dirs)
    moments = np.cross(com, dirs)  # (k, 3)
    eq_r, eq_c, eq_v, ub_r, ub_c, ub_v, b_ub, cost = [], [], [], [], [], [], [], []
    row_eq = row_ub = col = 0
    sizes = []
    for prob in probs:
        nvar = prob.n * prob.m
        a_ub = np.vstack([prob.torque, -prob.torque, prob.cap])
        ub_nz = np.nonzero(a_ub)
        ub_vals = a_ub[ub_nz]
        w_nz = np.nonzero(prob.wrench)
        w_vals = prob.wrench[w_nz]
        bound = np.concatenate([prob.tau_max, prob.tau_max, np.full(prob.n, FORCE_CAP_N)])
        for j in range(k):
            eq_r += [w_nz[0] + row_eq, np.arange(6) + row_eq]
            eq_c += [w_nz[1] + col, np.full(6, col + nvar)]
            eq_v += [w_vals, np.concatenate([dirs[j], moments[j]])]
            ub_r.append(ub_nz[0] + row_ub)
            ub_c.append(ub_nz[1] + col)
            ub_v.append(ub_vals)
            b_ub.append(bound)
            cost.append(np.r_[np.zeros(nvar), -1.0])
            row_eq += 6
            row_ub += len(a_ub)
            col += nvar + 1
        sizes.append(nvar + 1)
    a_eq = sparse.csr_array(
        (np.concatenate(eq_v), (np.concatenate(eq_r), np.concatenate(eq_c))), shape=(row_eq, col)
    )
    a_ub_all = sparse.csr_array(
        (np.concatenate(ub_v), (np.concatenate(ub_r), np.concatenate(ub_c))), shape=(row_ub, col)
    )
    res = linprog(
        np.concatenate(cost),
        A_ub=a_ub_all,
        b_ub=np.concatenate(b_ub),
        A_eq=a_eq,
        b_eq=np.zeros(row_eq),
        bounds=(0, None),
        method="highs",
    )
    if res.status != 0:  # pragma: no cover - all zeros is always feasible
        return [[None] * k for _ in probs]
    x = np.asarray(res.x)
    out: list[list[np.ndarray | None]] = []
    start = 0
    for size in sizes:
        out.append([x[start + j * size : start + (j + 1) * size] for j in range(k)])
        start += k * size
    return out


def plan_contact_forces(
    points: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    jacobians: Sequence[npt.ArrayLike],
    torque_limits: Sequence[npt.ArrayLike],
    external_wrench: npt.ArrayLike,
    *,
    torque_share: float = 0.8,
    edges: int = DEFAULT_EDGES,
) -> tuple[np.ndarray, bool]:
    """Contact forces balancing a wrench, as far inside the cones as the torques allow.

    Solves ``maximise t`` subject to ``sum_i f_i = -F``, ``sum_i p_i x f_i = -M``
    (``external_wrench = (F, M)`` [N, N m] acting on the object), ``lam_ik >= t`` (every
    pyramid edge carries at least ``t``: forces strictly inside the cones), and
    ``|J_i^T f_i| <= torque_share tau_max``. This is the squeeze a controller commands:
    the load plus the largest internal force the torques leave room for. When no forces
    balance the wrench within the limits, the forces minimising the L1 residual of the
    balance within the full limits are returned instead.

    Returns
    -------
    forces : np.ndarray, shape (n, 3)
        Forces on the object [N].
    balanced : bool
        True when the forces balance ``external_wrench`` within the limits.
    """
    pts = as_points("points", points)
    nrm = as_unit_vectors("normals", normals, len(pts))
    mu = as_mu(mu)
    w_ext = np.asarray(external_wrench, dtype=float).reshape(6)
    prob = _Problem(pts, nrm, mu, jacobians, torque_limits, edges)
    nvar = prob.n * prob.m
    for share in (torque_share, 1.0):
        a_ub = np.vstack([prob.torque, -prob.torque, prob.cap])
        b_ub = np.concatenate(
            [share * prob.tau_max, share * prob.tau_max, np.full(prob.n, FORCE_CAP_N)]
        )
        # variables: lam (nvar), t; constraint t - lam_ik <= 0.
        a_t = np.hstack([-np.eye(nvar), np.ones((nvar, 1))])
        a_ub_full = np.vstack([np.hstack([a_ub, np.zeros((len(a_ub), 1))]), a_t])
        b_ub_full = np.concatenate([b_ub, np.zeros(nvar)])
        cost = np.zeros(nvar + 1)
        cost[-1] = -1.0
        a_eq = np.hstack([prob.wrench, np.zeros((6, 1))])
        res = linprog(
            cost,
            A_ub=a_ub_full,
            b_ub=b_ub_full,
            A_eq=a_eq,
            b_eq=-w_ext,
            bounds=[(0, None)] * nvar + [(0, FORCE_CAP_N)],
            method="highs",
        )
        if res.status == 0:
            return prob.forces(res.x[:-1]), True
    # Best effort: minimise |residual|_1 = sum(s+ + s-) within the full limits.
    a_ub = np.vstack([prob.torque, -prob.torque, prob.cap])
    b_ub = np.concatenate([prob.tau_max, prob.tau_max, np.full(prob.n, FORCE_CAP_N)])
    a_ub = np.hstack([a_ub, np.zeros((len(a_ub), 12))])
    a_eq = np.hstack([prob.wrench, np.eye(6), -np.eye(6)])
    cost = np.concatenate([np.zeros(nvar), np.ones(12)])
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=-w_ext, method="highs")
    lam = res.x[:nvar] if res.status == 0 else np.zeros(nvar)
    return prob.forces(lam), False


# --------------------------------------------------------------------------- #
# The hand: torque limits and contact Jacobians.
# --------------------------------------------------------------------------- #


def _urdf_efforts(urdf: Any) -> dict[str, float]:
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise HandModelError(f"cannot read the effort limits of {urdf} ({exc})") from exc
    out: dict[str, float] = {}
    for el in root.iter("joint"):
        lim = el.find("limit")
        if lim is not None and lim.get("effort") is not None:
            out[el.get("name", "")] = float(lim.get("effort", "0"))
    return out


def torque_limits(hand: Hand) -> Mapping[str, float]:
    """Joint torque limit [N m] of every finger joint of ``hand``.

    From ``[effort_limits]`` in the hand's ``hand.toml`` (``default`` and per-joint
    entries), falling back to the URDF's ``<limit effort>``.

    Raises
    ------
    HandModelError
        A limit that is missing, not a number or not positive.
    """

    def build() -> Mapping[str, float]:
        urdf = _urdf_efforts(hand.urdf)
        try:
            raw = tomllib.loads(hand.source.read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError):
            raw = {}
        table = raw.get("effort_limits", {})
        if not isinstance(table, dict):
            raise HandModelError(f"{hand.source}: [effort_limits] must be a table of N m values")
        out: dict[str, float] = {}
        for joint in hand.joint_names:
            value = table.get(joint, table.get("default", urdf.get(joint)))
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise HandModelError(
                    f"{hand.source}: no torque limit for joint {joint!r} (give "
                    "[effort_limits] default = N m, or an effort in the URDF)"
                )
            if not (math.isfinite(value) and value > 0):
                raise HandModelError(
                    f"{hand.source}: torque limit of {joint!r} must be > 0 N m, got {value!r}"
                )
            out[joint] = float(value)
        return MappingProxyType(out)

    result: Mapping[str, float] = hand.cached("torque_limits", build)
    return result


def contact_jacobians(
    hand: Hand,
    palm_position: npt.ArrayLike,
    palm_quaternion_wxyz: npt.ArrayLike,
    joints: Mapping[str, float],
    points: npt.ArrayLike,
    roles: Sequence[str],
) -> list[np.ndarray]:
    """Linear-velocity Jacobians of contact points on the fingers, object frame.

    ``points[i]`` is taken as a point of the distal link of finger ``roles[i]``; the
    Jacobian (3, 4) maps that finger's joint velocities (in ``Finger.joints`` order)
    to the point's velocity [m/rad].
    """
    import pinocchio as pin

    from handgrasp.ik.pinocchio_backend import PinocchioHandModel

    pm = PinocchioHandModel.for_hand(hand)
    pos = np.asarray(palm_position, dtype=float)
    w, x, y, z = np.asarray(palm_quaternion_wxyz, dtype=float)
    q = np.zeros(pm.model.nq)
    q[:3] = pos
    q[3:7] = np.array([x, y, z, w]) / math.sqrt(w * w + x * x + y * y + z * z)
    q[7:] = [joints[n] for n in pm.joint_names]
    data = pm.model.createData()
    pin.computeJointJacobians(pm.model, data, q)
    pin.framesForwardKinematics(pm.model, data, q)
    pts = np.asarray(points, dtype=float)
    out = []
    for p, role in zip(pts, roles, strict=True):
        k = hand.roles.index(role)
        frame = pm.model.frames[pm.tip_frames[k]]
        joint = frame.parentJoint
        jac = pin.getJointJacobian(pm.model, data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        r = p - data.oMi[joint].translation
        lin = jac[:3] - _skew(r) @ jac[3:]
        out.append(np.array(lin[:, pm.finger_v[k]]))
    return out


def _roles_by_contact(assignment: Mapping[str, int]) -> list[str]:
    roles = [""] * 4
    for role, idx in assignment.items():
        roles[int(idx)] = role
    return roles


def grasp_capacity(
    hand: Hand,
    grasp: RankedGrasp,
    mu: float,
    center_of_mass: npt.ArrayLike,
    *,
    edges: int = DEFAULT_EDGES,
) -> GraspCapacity:
    """Capacity of a ranked grasp in its IK configuration, and of each lift's three fingers."""
    return held_capacity(
        hand,
        grasp.contacts,
        grasp.normals,
        _roles_by_contact(grasp.ik.assignment),
        grasp.ik.palm_position,
        grasp.ik.palm_quaternion_wxyz,
        grasp.ik.joints,
        mu,
        center_of_mass,
        edges=edges,
    )


def held_capacity(
    hand: Hand,
    contacts: npt.ArrayLike,
    normals: npt.ArrayLike,
    roles: Sequence[str],
    palm_position: npt.ArrayLike,
    palm_quaternion_wxyz: npt.ArrayLike,
    joints: Mapping[str, float],
    mu: float,
    center_of_mass: npt.ArrayLike,
    *,
    edges: int = DEFAULT_EDGES,
) -> GraspCapacity:
    """Capacity of contacts held by the fingers ``roles`` in a hand configuration.

    ``contacts`` (n, 3) [m] and outward ``normals`` (n, 3) in the object frame,
    ``roles[i]`` the finger at contact ``i``; the palm pose of the root link and the
    joint angles [rad] by URDF name. With four contacts, ``lifts`` holds the capacity
    of the three left by each lift; otherwise it is empty. The four-finger and the
    lifts' LPs (:func:`load_capacity` each) are solved as one.
    """
    pts = np.asarray(contacts, dtype=float)
    roles = list(roles)
    jac = contact_jacobians(hand, palm_position, palm_quaternion_wxyz, joints, pts, roles)
    limits_by_joint = torque_limits(hand)
    lims = [np.array([limits_by_joint[j] for j in hand.finger(r).joints]) for r in roles]
    pts, nrm, mu, com = _checked(pts, normals, mu, jac, lims, center_of_mass, edges)
    n = len(pts)
    subsets = [list(range(n))]
    subsets += [[k for k in range(n) if k != lifted] for lifted in range(n if n == 4 else 0)]
    probs = [
        _Problem(pts[keep], nrm[keep], mu, [jac[k] for k in keep], [lims[k] for k in keep], edges)
        for keep in subsets
    ]
    dirs = np.array(GRAVITY_DIRECTIONS, dtype=float)
    solved = _solve_directions(probs, com, dirs)
    full, *lifts = (_capacity(p, x, dirs) for p, x in zip(probs, solved, strict=True))
    return GraspCapacity(
        full,
        tuple(lifts),
        np.array(lims),
        tuple(roles),
        tuple(hand.finger(r).joints for r in roles),
    )


def capacity_note(plan: Plan, mass: float) -> str:
    """One line saying which reached grasps carry ``mass``, or why none does.

    Needs a plan annotated by :func:`annotate_capacity`.
    """
    reached = [g for g in plan.grasps if g.feasible]
    if not reached:
        return "no reached grasp, so no load capacity"
    carry = [g for g in reached if g.quality["capacity_kg"] >= mass]
    gait = [g for g in carry if g.quality["gait_capacity_kg"] >= mass]
    head = (
        f"{len(carry)}/{len(reached)} reached grasps carry {mass:.3f} kg with four fingers, "
        f"{len(gait)} also with every promised finger lifted"
    )
    if gait:
        return head + f" (best: rank {gait[0].rank})"
    best = max(reached, key=lambda g: (g.quality["gait_capacity_kg"], -g.rank))
    com = np.asarray(plan.polyhedron.mesh.center_mass, dtype=float)
    gc = grasp_capacity(plan.hand, best, plan.mu, com)
    lifted = min(best.lift, key=lambda k: gc.lifts[k].capacity_kg) if best.lift else None
    what = "four fingers" if lifted is None else f"P{lifted + 1} ({gc.roles[lifted]}) lifted"
    return (
        f"{head}; the best, rank {best.rank}, carries "
        f"{best.quality['gait_capacity_kg']:.3f} kg with {what}: {gc.explain(lifted)}"
    )


def default_mass(polyhedron: Polyhedron, density: float = DEFAULT_DENSITY) -> float:
    """Object mass [kg]: mesh volume x ``density`` [kg/m^3]."""
    return float(abs(polyhedron.mesh.volume) * density)


def annotate_capacity(
    plan: Plan, mass: float | None = None, *, rank_by_capacity: bool = False
) -> Plan:
    """Add the torque-limited capacity to every grasp of a plan (a new :class:`Plan`).

    Each reached grasp's ``quality`` gains ``capacity_kg`` (all four fingers),
    ``capacity_lift{l}_kg`` (the three fingers left when contact ``l`` lifts),
    ``gait_capacity_kg`` (the worst promised lift's, the four fingers' when none is
    promised), ``mass_kg`` and ``carries`` (1.0 when the four fingers carry ``mass``, else 0.0)
    and ``lifts_carrying`` (how many promised lifts carry it). Grasps the hand does
    not reach get capacity 0. With ``rank_by_capacity`` the reached grasps are
    re-ordered by decreasing ``gait_capacity_kg``, then by the plan's order, and
    re-numbered.

    Parameters
    ----------
    plan : Plan
    mass : float, optional
        Object mass [kg]; default :func:`default_mass`.
    rank_by_capacity : bool
    """
    if mass is None:
        mass = default_mass(plan.polyhedron)
    if isinstance(mass, bool) or not (isinstance(mass, int | float) and math.isfinite(mass)):
        raise InvalidArgumentError("mass", mass, "a positive number of kilograms")
    if mass <= 0:
        raise InvalidArgumentError("mass", mass, "a positive number of kilograms")
    com = np.asarray(plan.polyhedron.mesh.center_mass, dtype=float)
    grasps = []
    for g in plan.grasps:
        quality = dict(g.quality)
        if g.feasible:
            terms = grasp_capacity(plan.hand, g, plan.mu, com).quality_terms()
        else:
            terms = {"capacity_kg": 0.0, **{f"capacity_lift{k}_kg": 0.0 for k in range(4)}}
        quality.update(terms)
        quality["gait_capacity_kg"] = min(
            (terms[f"capacity_lift{k}_kg"] for k in g.lift), default=terms["capacity_kg"]
        )
        quality["mass_kg"] = float(mass)
        quality["carries"] = 1.0 if terms["capacity_kg"] >= mass else 0.0
        quality["lifts_carrying"] = float(
            sum(terms[f"capacity_lift{k}_kg"] >= mass for k in g.lift)
        )
        grasps.append(replace(g, quality=quality))
    if rank_by_capacity:
        order = sorted(
            range(len(grasps)),
            key=lambda i: (not grasps[i].feasible, -grasps[i].quality["gait_capacity_kg"], i),
        )
        grasps = [replace(grasps[i], rank=r + 1) for r, i in enumerate(order)]
    return replace(plan, grasps=tuple(grasps))
