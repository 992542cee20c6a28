"""Finger gaiting: sequences of one-finger moves with the palm held still.

The object is held fixed relative to the palm for the whole gait (one palm
pose). A **state** is a set of touching fingers (three or four) whose
contacts are force closure, with a hand configuration that puts each
touching fingertip on its contact (the IK's own feasibility test:
sphere centre at ``P + r n``, pad inside the friction cone, joints in limits,
no hand-object penetration, no finger-finger collision). A **move** changes
exactly one finger:

``place``
    from a three-finger state, the free finger goes to a new contact P4
    inside a region of the three-finger grasp (:func:`~handgrasp.regions.contact_regions`),
    so that the four-finger state contains the force-closure triples the
    region promises;
``lift``
    from a four-finger state, a finger whose removal leaves a force-closure
    triple (exactly tested) leaves its contact.

A moving finger's path has three parts: a *retreat* along its contact
normal to :data:`APPROACH_HEIGHT_M` (by single-finger IK at every
:data:`APPROACH_STEP_M` of height), a *free* joint-space path (straight, or
through one via point) to the configuration above the next contact, and an
*approach* along that contact's normal (the retreat of the new contact,
reversed). Every straight joint segment between two waypoints is checked
every :data:`~handgrasp.ik.finger.PATH_STEP_RAD` of joint motion with the
collision model of the IK: no link of the moving finger deeper in the
object than the IK's penetration tolerance, no other finger closer than the
finger clearance, and the fingertip clear of the object on the free part.

The search (:func:`plan_gait`) is an A* over states: cost = number of moves,
an admissible estimate of the moves the goal still needs, ties broken by
the larger worst force-closure margin along the way. Per expanded
three-finger state: its regions, the free finger's reach screen with the
palm fixed (:meth:`~handgrasp.ik.finger_table.FingerTable.screen`), the
exact lift set of each screened P4, then single-finger IK and the path of
the best :data:`PLACE_BRANCHES` of them. Per four-finger state: one lift per
finger its lift set allows.

Goals (:class:`Goal`): ``cycle`` (``cycle:K``, K = 3 by default): the free
finger of the start is placed, then K fingers are each lifted and placed
again, at least ``min(K, 3)`` different ones; ``free-face:F``: a state with
no contact on face F; ``relocate:FINGER:F``: FINGER touches face F.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from handgrasp.closure import force_closure, force_closure_triples
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.hand_grasps import HandInitial, finger_spacing
from handgrasp.hands import Hand
from handgrasp.ik.tolerances import IKTolerances
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import RegionSet, contact_regions

__all__ = [
    "APPROACH_HEIGHT_M",
    "APPROACH_STEP_M",
    "DEFAULT_MAX_STEPS",
    "Gait",
    "GaitMove",
    "GaitState",
    "Goal",
    "Touch",
    "plan_gait",
]

#: Height [m] of the fingertip sphere above a contact, along its normal, where
#: the free part of a move starts and ends.
APPROACH_HEIGHT_M = 0.015
#: Height step [m] of the retreat and approach waypoints.
APPROACH_STEP_M = 0.003
#: The smallest retreat height [m] a finger must reach for a move to count
#: (a finger held back by its joint limits may stop lower than APPROACH_HEIGHT_M).
MIN_RETREAT_M = 0.006
#: Smallest distance [m] between the contact a finger is lifted from and the one it is
#: placed on again, for a relocation to count in a cycle.
MIN_RELOCATION_M = 0.006
#: Successor four-finger states made per expanded three-finger state.
PLACE_BRANCHES = 3
#: Screened P4 points whose single-finger IK and path are tried per expansion.
PLACE_TRIES = 12
#: P4 points drawn per region for the screen.
PLACE_SAMPLES = 96
#: Largest miss [m] of the nearest sampled fingertip position for a screened P4 point
#: (the palm cannot move to make up for it, unlike in plan()'s screen).
SCREEN_RADIUS_M = 0.008
#: Resolution [rad] of the triple margins that order the screened P4 points.
SCORE_RESOLUTION = 1e-3
#: Default largest number of moves.
DEFAULT_MAX_STEPS = 12
#: Default wall-clock budget of one search [s].
DEFAULT_TIME_BUDGET_S = 30.0
#: Starts taken from plan()'s reached grasps once the held starts are used up.
PLAN_STARTS = 3
#: States expanded from one held start before the next start is tried.
MAX_EXPANSIONS_PER_START = 60
#: Held starts tried (different initial grasps or finger pairs) before giving up.
START_TRIES = 6
#: Held configurations (finger pairs) taken per initial grasp.
HOLDS_PER_GRASP = 1
#: Two states are the same when the same fingers touch within this distance [m].
SAME_CONTACT_M = 1e-3


# --------------------------------------------------------------------------- #
# Values.
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class Touch:
    """A finger on a contact: the point [m], outward unit normal and face."""

    finger: str
    point: np.ndarray
    normal: np.ndarray
    face: int

    def to_json(self) -> dict[str, Any]:
        return {
            "finger": self.finger,
            "point": [float(v) for v in self.point],
            "normal": [float(v) for v in self.normal],
            "face": int(self.face),
        }


@dataclass(frozen=True, eq=False)
class GaitState:
    """Touching fingers (hand order), the configuration, margin and lift set."""

    index: int
    touches: tuple[Touch, ...]
    #: Pinocchio configuration (free-flyer palm x, y, z, quaternion x, y, z, w; joints).
    q: np.ndarray
    #: Friction-angle margin [rad] of the touching contacts (positive: force closure).
    margin: float
    #: Fingers each of which may be lifted (the others stay force closure).
    lift: tuple[str, ...]
    #: The fourth-finger regions of a three-finger state (None on four-finger states).
    regions: RegionSet | None = None
    #: Torque-limited load capacity [kg] of the touching fingers in this configuration,
    #: worst of the six gravity directions (:func:`~handgrasp.capacity.held_capacity`).
    capacity_kg: float = math.nan

    @property
    def fingers(self) -> tuple[str, ...]:
        return tuple(t.finger for t in self.touches)

    def touch(self, finger: str) -> Touch | None:
        return next((t for t in self.touches if t.finger == finger), None)


@dataclass(frozen=True, eq=False)
class GaitMove:
    """One finger's move between two consecutive states."""

    start: int
    end: int
    action: str
    finger: str
    #: The moving finger's joint values [rad] (palm to tip), shape (m, n_joints).
    waypoints: np.ndarray
    #: Smallest clearance [m] of the moving finger along the path.
    min_distance: float


@dataclass(frozen=True)
class Goal:
    """What the gait must reach (see the module docs)."""

    kind: str
    count: int = 3
    face: int | None = None
    finger: str | None = None

    @staticmethod
    def parse(text: str | Goal, roles: Sequence[str], n_faces: int) -> Goal:
        """``cycle``, ``cycle:K``, ``free-face:F`` or ``relocate:FINGER:F``.

        Raises:
            InvalidArgumentError: an unknown kind, a bad count, face or finger.
        """
        if isinstance(text, Goal):
            return text
        valid = "cycle, cycle:K, free-face:F or relocate:FINGER:F"
        parts = str(text).strip().split(":")
        kind = parts[0]

        def face_of(value: str) -> int:
            try:
                face = int(value)
            except ValueError:
                face = -1
            if not 0 <= face < n_faces:
                raise InvalidArgumentError(
                    "goal", text, f"face {value!r} must be an integer in 0..{n_faces - 1}"
                )
            return face

        if kind == "cycle" and len(parts) in (1, 2):
            count = 3
            if len(parts) == 2:
                try:
                    count = int(parts[1])
                except ValueError:
                    count = 0
                if not 1 <= count <= 24:
                    raise InvalidArgumentError("goal", text, "cycle:K needs K in 1..24")
            return Goal("cycle", count=count)
        if kind == "free-face" and len(parts) == 2:
            return Goal("free-face", face=face_of(parts[1]))
        if kind == "relocate" and len(parts) == 3:
            if parts[1] not in roles:
                raise InvalidArgumentError("goal", text, f"finger must be one of {list(roles)}")
            return Goal("relocate", face=face_of(parts[2]), finger=parts[1])
        raise InvalidArgumentError("goal", text, valid)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind}
        if self.kind == "cycle":
            out["count"] = self.count
        if self.face is not None:
            out["face"] = self.face
        if self.finger is not None:
            out["finger"] = self.finger
        return out

    def text(self) -> str:
        if self.kind == "cycle":
            return f"cycle:{self.count}"
        if self.kind == "free-face":
            return f"free-face:{self.face}"
        return f"relocate:{self.finger}:{self.face}"


@dataclass(frozen=True, eq=False)
class Gait:
    """A planned gait: states, moves, whether the goal was reached and why not."""

    polyhedron: Polyhedron
    hand: Hand
    mu: float
    goal: Goal
    reached: bool
    note: str
    states: tuple[GaitState, ...]
    moves: tuple[GaitMove, ...]
    timings: dict[str, float] = field(default_factory=dict)
    #: Work done: ``regions`` (region computations), ``ik`` (single-finger IK
    #: solves), ``expanded`` (states expanded), ``starts`` (held starts tried).
    counts: dict[str, int] = field(default_factory=dict)
    #: The mass [kg] every state had to carry (None: not asked).
    mass: float | None = None

    @property
    def palm_q(self) -> np.ndarray | None:
        return self.states[0].q[:7] if self.states else None

    def to_json(self) -> dict[str, Any]:
        """The ``handgrasp.gait/1`` document (DESIGN.md)."""
        from handgrasp.ik.pinocchio_backend import PinocchioHandModel

        pm = PinocchioHandModel.for_hand(self.hand)
        palm: dict[str, Any] | None = None
        if self.states:
            x, y, z, qx, qy, qz, qw = (float(v) for v in self.states[0].q[:7])
            norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
            palm = {
                "position": [x, y, z],
                "quaternion_wxyz": [qw / norm, qx / norm, qy / norm, qz / norm],
            }
        states = []
        for s in self.states:
            entry: dict[str, Any] = {
                "index": s.index,
                "contacts": [t.to_json() for t in s.touches],
                "joints": pm.joints_from_q(s.q),
                "margin_rad": float(s.margin),
                "lift": list(s.lift),
                "capacity_kg": None if math.isnan(s.capacity_kg) else float(s.capacity_kg),
            }
            if s.regions is not None:
                doc = s.regions.to_json()
                entry["regions"] = [
                    {
                        "face": r["face"],
                        "lift": [s.touches[i].finger for i in r["lift"]],
                        "source": r["source"],
                        "polygons": r["polygons"],
                        "area": r["area"],
                    }
                    for r in doc["regions"]
                ]
            states.append(entry)
        moves = []
        for m in self.moves:
            names = self.hand.finger(m.finger).joints
            moves.append(
                {
                    "from": m.start,
                    "to": m.end,
                    "action": m.action,
                    "finger": m.finger,
                    "waypoints": [
                        {n: float(v) for n, v in zip(names, w, strict=True)} for w in m.waypoints
                    ],
                    "min_distance_mm": float(m.min_distance * 1e3),
                }
            )
        return {
            "schema": "handgrasp.gait/1",
            "object": self.polyhedron.describe(),
            "mu": self.mu,
            "hand": {
                "name": self.hand.name,
                "urdf": str(self.hand.urdf),
                "tip_radius": self.hand.tip_radius,
            },
            "palm_pose": palm,
            "goal": self.goal.to_json(),
            "reached": self.reached,
            "note": self.note,
            "states": states,
            "moves": moves,
            "timings_s": dict(self.timings),
            "counts": dict(self.counts),
            "mass_kg": self.mass,
            "min_capacity_kg": min(
                (float(s.capacity_kg) for s in self.states if not math.isnan(s.capacity_kg)),
                default=None,
            ),
            "path_step_rad": _path_step(),
        }


def _path_step() -> float:
    from handgrasp.ik.finger import PATH_STEP_RAD

    return PATH_STEP_RAD


# --------------------------------------------------------------------------- #
# The search.
# --------------------------------------------------------------------------- #


@dataclass(eq=False)
class _Node:
    state: GaitState
    parent: _Node | None
    move: GaitMove | None
    steps: int
    worst: float
    #: The start's free finger has been placed.
    placed_first: bool
    #: Fingers lifted and placed again, in order.
    relocated: tuple[str, ...]
    #: The finger lifted last and not yet placed again (None on four-finger states).
    pending: str | None
    #: Where that finger was lifted from [m] (None on four-finger states).
    lifted_from: np.ndarray | None = None
    #: Load capacity [kg] of the three fingers left by each lift (four-finger states,
    #: when a mass is asked).
    lift_kg: dict[str, float] | None = None

    @staticmethod
    def root(state: GaitState) -> _Node:
        """The node of a held start: no move made yet."""
        return _Node(state, None, None, 0, state.margin, False, (), None)

    def child(self, state: GaitState, move: GaitMove, **changes: Any) -> _Node:
        """The node one move further (``changes``: the fields that change besides these)."""
        fields = {
            "placed_first": self.placed_first,
            "relocated": self.relocated,
            "pending": None,
            "lifted_from": None,
            "lift_kg": None,
            **changes,
        }
        return _Node(state, self, move, self.steps + 1, min(self.worst, state.margin), **fields)


class _Planner:
    """One gait search from one held start (palm fixed by the start's configuration)."""

    def __init__(
        self,
        polyhedron: Polyhedron,
        hand: Hand,
        mu: float,
        goal: Goal,
        max_steps: int,
        rng: np.random.Generator,
        deadline: float,
        counts: Counter[str],
        blocked: Counter[str],
        mass: float | None = None,
    ) -> None:
        import pinocchio as pin

        from handgrasp.ik.finger import FingerMover
        from handgrasp.ik.finger_table import FingerTable
        from handgrasp.screening import body_planes

        self.poly, self.hand, self.mu, self.goal = polyhedron, hand, mu, goal
        self.alpha = math.atan(mu)
        self.max_steps = max_steps
        self.rng = rng
        self.deadline = deadline
        self.counts = counts
        self.blocked = blocked
        self.tolerances = IKTolerances()
        self.mover = FingerMover(hand, polyhedron.mesh, self.tolerances)
        self.table = FingerTable.for_hand(hand)
        self.planes = body_planes(polyhedron)
        self.spacing = finger_spacing(hand)
        self.radius = {f.role: f.tip_radius for f in hand.fingers}
        self._pin = pin
        self.mass = mass
        self.centre_of_mass = np.asarray(polyhedron.mesh.center_mass, dtype=float)

        #: States expanded by this search.
        self.expanded = 0
        #: Faces each finger may reach, per palm pose (:meth:`reach_faces`).
        self._reach: dict[tuple[Any, ...], np.ndarray] = {}
        #: Regions of the three-finger states made, by their exact contacts.
        self._regions: dict[tuple[Any, ...], RegionSet] = {}

    # -- goal ---------------------------------------------------------------- #

    def done(self, node: _Node) -> bool:
        g, s = self.goal, node.state
        if g.kind == "cycle":
            return (
                len(node.relocated) >= g.count
                and len(set(node.relocated)) >= min(g.count, 3)
                and len(s.touches) == 4
            )
        if g.kind == "free-face":
            return all(t.face != g.face for t in s.touches)
        t = s.touch(str(g.finger))
        return t is not None and t.face == g.face

    def estimate(self, node: _Node) -> int:
        """Moves the goal still needs at least (admissible)."""
        g, s = self.goal, node.state
        if g.kind == "cycle":
            if not node.placed_first:
                return 1 + 2 * g.count
            left = g.count - len(node.relocated)
            return max(0, 2 * left - (1 if node.pending is not None else 0))
        if g.kind == "free-face":
            return sum(1 for t in s.touches if t.face == g.face)
        if self.done(node):
            return 0
        return 1 if s.touch(str(g.finger)) is None else 2

    # -- states -------------------------------------------------------------- #

    def _margin_lift(
        self, touches: Sequence[Touch], *, exact: bool = False
    ) -> tuple[float, tuple[str, ...]]:
        """Margin [rad] and lift set of touching contacts.

        Three contacts: their exact margin. Four: the largest margin of the
        triples that stay when one finger lifts (a lower bound of the
        four-contact margin, cheap enough for the search), or with ``exact``
        the four-contact margin itself (the pyramid LP of
        :func:`~handgrasp.closure.force_closure`).
        """
        pts = np.array([t.point for t in touches])
        nrm = np.array([t.normal for t in touches])
        if len(touches) < 4:
            return float(force_closure(pts, nrm, self.mu).margin), ()
        rest = np.array([[j for j in range(4) if j != k] for k in range(4)])
        fc = force_closure_triples(pts[rest], nrm[rest], self.mu)
        lift = tuple(t.finger for t, ok in zip(touches, fc.is_force_closure, strict=True) if ok)
        if exact:
            return float(force_closure(pts, nrm, self.mu).margin), lift
        return float(fc.margin.max()), lift

    def reach_faces(self, q: np.ndarray, finger: str) -> np.ndarray:
        """Faces that ``finger`` may touch with the palm where ``q`` puts it.

        A necessary test: a face is kept when one of its triangles' bounding
        spheres meets the ball that holds every sampled fingertip centre of the
        finger (in the palm frame, :class:`~handgrasp.ik.finger_table.FingerTable`),
        grown by the tip radius and the screen's miss.
        """
        rot, pos = self._palm_frame(q)
        key = (finger, pos.tobytes(), rot.tobytes())
        if key not in self._reach:
            f = self.table._finger(finger)
            centre = rot @ f.ball_centre + pos
            radius = f.ball_radius + self.radius[finger] + SCREEN_RADIUS_M
            tri = np.asarray(self.poly.mesh.triangles)  # (t, 3, 3)
            mid = tri.mean(axis=1)
            spread = np.linalg.norm(tri - mid[:, None], axis=2).max(axis=1)
            near = np.linalg.norm(mid - centre, axis=1) <= radius + spread
            self._reach[key] = np.unique(self.poly.triangle_faces[near])
        return self._reach[key]

    def regions_of(self, state: GaitState) -> RegionSet:
        """The fourth-finger regions of a three-finger state, on the faces its free
        finger may reach (:meth:`reach_faces`)."""
        if state.regions is not None:
            return state.regions
        key: tuple[Any, ...] = (
            *((t.finger, t.face, t.point.tobytes()) for t in state.touches),
            state.q[:7].tobytes(),
        )
        if key not in self._regions:
            self.counts["regions"] += 1
            free = next(f for f in self.hand.roles if f not in state.fingers)
            self._regions[key] = contact_regions(
                self.poly,
                np.array([t.point for t in state.touches]),
                self.mu,
                faces=[t.face for t in state.touches],
                only=self.reach_faces(state.q, free),
            )
        return self._regions[key]

    def _ordered(self, touches: Sequence[Touch]) -> tuple[Touch, ...]:
        roles = self.hand.roles
        return tuple(sorted(touches, key=lambda t: roles.index(t.finger)))

    # -- moves --------------------------------------------------------------- #

    def retreat(
        self, q: np.ndarray, finger: str, touch: Touch
    ) -> tuple[list[np.ndarray], float] | None:
        """Joint waypoints from the contact up its normal, and their clearance."""
        mover = self.mover
        r = self.radius[finger]
        inward = -touch.normal
        path = [mover.joints(q, finger)]
        low = math.inf
        current = q
        height = 0.0
        steps = round(APPROACH_HEIGHT_M / APPROACH_STEP_M)
        for k in range(1, steps + 1):
            h = k * APPROACH_STEP_M
            centre = touch.point + (r + h) * touch.normal
            self.counts["ik"] += 1
            nxt, ok = mover.reach(
                current, finger, centre, inward, self.alpha, touching=False, max_iterations=30
            )
            if not ok:
                break
            gap = mover.segment(q, finger, path[-1], mover.joints(nxt, finger), tip_touches=True)
            if gap is None:
                break
            low = min(low, gap)
            path.append(mover.joints(nxt, finger))
            current, height = nxt, h
        if height < MIN_RETREAT_M - 1e-9:
            return None
        return path, low

    def capacity(
        self, touches: Sequence[Touch], q: np.ndarray, *, lifts: bool = True
    ) -> tuple[float, dict[str, float]]:
        """Load capacity [kg] of the touching fingers at ``q``, and (four fingers,
        ``lifts``) of the three left by each finger's lift."""
        from handgrasp.capacity import (
            contact_jacobians,
            held_capacity,
            load_capacity,
            torque_limits,
        )

        x, y, z, qx, qy, qz, qw = (float(v) for v in q[:7])
        if not lifts:
            pts = np.array([t.point for t in touches])
            roles = [t.finger for t in touches]
            jac = contact_jacobians(
                self.hand, [x, y, z], [qw, qx, qy, qz], self.mover.pm.joints_from_q(q), pts, roles
            )
            by_joint = torque_limits(self.hand)
            lims = [np.array([by_joint[j] for j in self.hand.finger(r).joints]) for r in roles]
            normals = np.array([t.normal for t in touches])
            full = load_capacity(pts, normals, self.mu, jac, lims, self.centre_of_mass)
            return full.capacity_kg, {}
        cap = held_capacity(
            self.hand,
            np.array([t.point for t in touches]),
            np.array([t.normal for t in touches]),
            [t.finger for t in touches],
            [x, y, z],
            [qw, qx, qy, qz],
            self.mover.pm.joints_from_q(q),
            self.mu,
            self.centre_of_mass,
        )
        by_lift = {t.finger: c.capacity_kg for t, c in zip(touches, cap.lifts, strict=False)}
        return cap.full.capacity_kg, by_lift

    def plan_start(self, planned: Any, grasp: Any) -> GaitState | None:
        """A start from a grasp :func:`plan` reached: its configuration, P4's finger lifted.

        The three initial contacts stay held as the IK put them; the finger on P4
        retreats along P4's normal (None when it cannot), so the first move can put
        it back on a point the hand is known to reach.
        """
        from handgrasp.hand_grasps import configuration_of

        q = configuration_of(self.mover.pm, grasp.ik)
        finger_at = {k: role for role, k in grasp.ik.assignment.items()}
        faces = [int(f) for f in planned.regions.contacts.faces]
        face4 = int(planned.candidates[grasp.candidate].face)
        free = finger_at[3]
        touch = Touch(free, grasp.contacts[3].copy(), grasp.normals[3].copy(), face4)
        out = self.retreat(q, free, touch)
        if out is None:
            return None
        q = self.mover.with_joints(q, free, out[0][-1])
        touches = self._ordered(
            [
                Touch(finger_at[k], grasp.contacts[k].copy(), grasp.normals[k].copy(), faces[k])
                for k in range(3)
            ]
        )
        margin, lift = self._margin_lift(touches)
        return GaitState(0, touches, q, margin, lift)

    def settled_start(self, hint: HandInitial, start: GaitState) -> GaitState | None:
        """The start's grasp held with the free finger settled on a region point, retreated.

        :func:`~handgrasp.screening.settle_free_finger` moves the palm and the
        fingers (a four-finger IK, from the hint's configuration) until the
        free finger touches one of the region points drawn near it; the free
        finger then retreats along that point's normal. None when that fails.
        """
        from handgrasp.screening import far_from, settle_free_finger
        from handgrasp.selection import select_candidates

        regions = self.regions_of(start)
        if not regions.regions:
            return None
        contacts = np.array([t.point for t in start.touches])
        picked = select_candidates(
            regions,
            48,
            rng=np.random.default_rng(self.rng.integers(2**63)),
            min_spacing=0.01 * self.poly.size,
            accept=lambda p, _n: far_from(p, contacts, self.spacing),
        )
        if not picked:
            return None
        points = np.array([c.point for c in picked])
        normals = np.array([self.poly.normals[c.face] for c in picked], dtype=float)
        self.counts["ik"] += 1
        settled, _tried = settle_free_finger(
            self.poly, self.hand, self.mu, hint, points, normals, self.rng
        )
        if settled is None:
            return None
        free = settled.roles[3]
        face = int(settled.fourth_face)
        touch = Touch(free, settled.fourth, np.asarray(self.poly.normals[face], float), face)
        out = self.retreat(settled.q, free, touch)
        if out is None:
            return None
        q = self.mover.with_joints(settled.q, free, out[0][-1])
        return GaitState(0, start.touches, q, start.margin, start.lift)

    def lift(self, node: _Node, finger: str) -> _Node | None:
        s = node.state
        touch = s.touch(finger)
        assert touch is not None
        if self.mass is not None and (node.lift_kg or {}).get(finger, 0.0) < self.mass:
            self.blocked["weak"] += 1
            return None
        out = self.retreat(s.q, finger, touch)
        if out is None:
            self.blocked["retreat"] += 1
            return None
        path, low = out
        q = self.mover.with_joints(s.q, finger, path[-1])
        rest = self._ordered([t for t in s.touches if t.finger != finger])
        margin, lift = self._margin_lift(rest)
        state = GaitState(-1, rest, q, margin, lift)
        move = GaitMove(-1, -1, "lift", finger, np.array(path), low)
        return node.child(state, move, pending=finger, lifted_from=touch.point)

    def _palm_frame(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (3, 3) and position (3,) of the palm in configuration ``q``."""
        palm = self._pin.XYZQUATToSE3(q[:7])
        return np.asarray(palm.rotation), np.asarray(palm.translation)

    def _screened(
        self, state: GaitState, free: str, regions: RegionSet
    ) -> list[tuple[np.ndarray, int, np.ndarray, np.ndarray, tuple[str, ...], float]]:
        """Screened P4 points with grid joints, exact four-finger lift set and worst lift margin."""
        from handgrasp.screening import far_from
        from handgrasp.selection import select_candidates

        rot, pos = self._palm_frame(state.q)
        avoid = np.vstack(
            [
                self.table.skeleton(t.finger, state.q[7 + self.table.q_index(t.finger)])
                for t in state.touches
            ]
        )
        contacts = np.array([t.point for t in state.touches])
        memo: dict[bytes, np.ndarray] = {}

        def accept(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
            ok = far_from(points, contacts, self.spacing)
            if self.goal.kind == "free-face":
                ok &= self.poly.locate(points)[1] != self.goal.face
            if ok.any():
                idx = np.flatnonzero(ok)
                got, _miss, joints = self.table.screen(
                    free, rot, pos, points[idx], normals[idx], self.alpha,
                    radius=SCREEN_RADIUS_M, avoid=avoid, planes=self.planes,
                )  # fmt: skip
                ok[idx] = got
                for k in idx[got]:
                    memo[points[k].tobytes()] = joints[np.searchsorted(idx, k)]
            return ok

        picked = select_candidates(
            regions,
            4 * PLACE_TRIES,
            rng=np.random.default_rng(self.rng.integers(2**63)),
            samples_per_region=PLACE_SAMPLES,
            min_spacing=0.01 * self.poly.size,
            accept=accept,
        )
        if not picked:
            return []
        pts = np.array([c.point for c in picked])
        nrm = np.array([self.poly.normals[c.face] for c in picked], dtype=float)
        touches = list(state.touches)
        fours = [
            self._ordered([*touches, Touch(free, pts[k], nrm[k], int(c.face))])
            for k, c in enumerate(picked)
        ]
        p4 = np.array([[t.point for t in four] for four in fours])  # (m, 4, 3)
        n4 = np.array([[t.normal for t in four] for four in fours])
        rest = np.array([[j for j in range(4) if j != i] for i in range(4)])  # (4, 3)
        m = len(fours)
        # Every candidate's four triples in one batch: first the verdicts, then the
        # margins of the force-closure ones only.
        tri_p, tri_n = p4[:, rest].reshape(-1, 3, 3), n4[:, rest].reshape(-1, 3, 3)
        ok = force_closure_triples(tri_p, tri_n, self.mu, margin=False).is_force_closure
        margins = np.full(len(ok), -np.inf)
        if ok.any():
            margins[ok] = force_closure_triples(
                tri_p[ok], tri_n[ok], self.mu, resolution=SCORE_RESOLUTION
            ).margin
        ok4, margins4 = ok.reshape(m, 4), margins.reshape(m, 4)
        out = []
        for k, c in enumerate(picked):
            lift = tuple(t.finger for t, yes in zip(fours[k], ok4[k], strict=True) if yes)
            worst = float(margins4[k][ok4[k]].min()) if lift else -math.inf
            out.append((pts[k], int(c.face), nrm[k], memo[pts[k].tobytes()], lift, worst))
        return out

    def _useful(self, node: _Node, free: str, lift: tuple[str, ...]) -> int:
        """How many of a four-finger state's lifts lead on towards the goal."""
        g = self.goal
        if g.kind == "cycle":
            todo = [f for f in self.hand.roles if f not in node.relocated and f != free]
            return sum(1 for f in lift if f in todo) + (1 if free not in node.relocated else 0)
        if g.kind == "free-face":
            return sum(1 for f in lift if (t := node.state.touch(f)) and t.face == g.face)
        return 1 if g.finger in lift else 0

    def place(self, node: _Node) -> Iterator[_Node]:
        """Four-finger successors, best-ordered P4 first, made one at a time."""
        s = node.state
        free = next(f for f in self.hand.roles if f not in s.fingers)
        regions = self.regions_of(s)
        if not regions.regions:
            self.blocked["no_region"] += 1
            return
        cands = self._screened(s, free, regions)
        if node.lifted_from is not None and self.goal.kind == "cycle":
            # A relocation goes somewhere new.
            cands = [
                c for c in cands if np.linalg.norm(c[0] - node.lifted_from) >= MIN_RELOCATION_M
            ]
        if not cands:
            self.blocked["unreachable"] += 1
            return
        to_face = self.goal.kind == "relocate" and free == self.goal.finger
        goal_face = self.goal.face
        cands.sort(
            key=lambda c: (to_face and c[1] != goal_face, -self._useful(node, free, c[4]), -c[5])
        )
        made = 0
        for point, face, normal, grid, _lift, _worst in cands[:PLACE_TRIES]:
            if made >= PLACE_BRANCHES or time.perf_counter() > self.deadline:
                return
            child = self._place_at(node, free, Touch(free, point, normal, face), grid)
            if child is not None:
                made += 1
                yield child

    def _place_at(self, node: _Node, free: str, touch: Touch, grid: np.ndarray) -> _Node | None:
        from handgrasp.ik.pinocchio_backend import GraspTargets, evaluate

        s = node.state
        mover = self.mover
        r = self.radius[free]
        q_grid = s.q.copy()
        q_grid[7 + self.table.q_index(free)] = grid
        centre = touch.point + r * touch.normal
        four = self._ordered([*s.touches, touch])
        assignment = {t.finger: k for k, t in enumerate(four)}
        targets = GraspTargets.build(
            self.hand,
            np.array([t.point for t in four]),
            np.array([t.normal for t in four]),
            self.mu,
            assignment,
        )
        reached = None
        for start in (q_grid, s.q):
            self.counts["ik"] += 1
            q, _converged = mover.reach(
                start, free, centre, -touch.normal, self.alpha, touching=True
            )
            # The IK's own feasibility test decides (tip within its tolerance, pad in
            # the cone, no penetration, no finger collision), as for the full IK.
            verdict = evaluate(
                mover.pm, q, targets, mover.checker, self.tolerances,
                backend="pinocchio", iterations=0, time_ms=0.0, gdata=mover.gdata,
            )  # fmt: skip
            if verdict.feasible:
                reached = q
                break
        if reached is None:
            self.blocked["ik"] += 1
            return None
        approach = self.retreat(reached, free, touch)
        if approach is None:
            self.blocked["approach"] += 1
            return None
        up, low_up = approach
        free_part = mover.connect(s.q, free, mover.joints(s.q, free), up[-1], self.rng)
        if free_part is None:
            self.blocked["path"] += 1
            return None
        joints_path, low_free = free_part
        waypoints = np.array([*joints_path[:-1], *up[::-1]])
        margin, lift = self._margin_lift(four)
        lifts: dict[str, float] = {}
        if self.mass is not None:
            full, lifts = self.capacity(four, reached)
            if full < self.mass:
                self.blocked["weak"] += 1
                return None
        relocated = node.relocated
        if node.pending == free:
            relocated = (*relocated, free)
        state = GaitState(-1, four, reached, margin, lift)
        move = GaitMove(-1, -1, "place", free, waypoints, min(low_up, low_free))
        return node.child(
            state,
            move,
            placed_first=True,
            relocated=relocated,
            lift_kg=lifts if self.mass is not None else None,
        )

    def expand(self, node: _Node) -> Iterator[_Node]:
        """The successors of a state, made lazily (the search asks for one at a time)."""
        self.counts["expanded"] += 1
        s = node.state
        if len(s.touches) == 3:
            yield from self.place(node)
            return
        if not s.lift:
            self.blocked["no_lift"] += 1
        just_placed = node.move.finger if node.move is not None else None
        # Fingers not relocated yet first, the one just placed last.
        order = sorted(s.lift, key=lambda f: (f in node.relocated, f == just_placed))
        for finger in order:
            if self.goal.kind == "cycle":
                left = self.goal.count - len(node.relocated)
                need = min(self.goal.count, 3) - len(set(node.relocated))
                if left <= 0:
                    continue
                if finger in node.relocated and need >= left:
                    continue  # the distinct fingers the cycle needs would not fit
            child = self.lift(node, finger)
            if child is not None:
                yield child

    def key(self, node: _Node) -> tuple[Any, ...]:
        """States with the same fingers on the same contacts (and, for a cycle, the
        same relocations so far) are one state of the search."""
        cells = tuple(
            (t.finger, *np.round(t.point / SAME_CONTACT_M).astype(int).tolist())
            for t in node.state.touches
        )
        if self.goal.kind != "cycle":
            return cells
        return (cells, node.placed_first, tuple(sorted(node.relocated)), node.pending)

    def face_reachable(self, q: np.ndarray, finger: str, face: int) -> bool:
        """Whether ``finger`` can touch face ``face`` at all with the palm fixed.

        A necessary test: points spread over the face, screened by the
        finger's sampled workspace (pad in the cone, links out of the
        object), other fingers ignored.
        """
        fa = self.poly.face_arrays
        tri = np.flatnonzero(self.poly.triangle_faces == face)
        mesh = self.poly.mesh
        corners = np.asarray(mesh.vertices)[np.asarray(mesh.faces)[tri]]  # (t, 3, 3)
        w = self.rng.dirichlet(np.ones(3), size=(len(tri), 64))
        pts = np.einsum("tkc,tcd->tkd", w, corners).reshape(-1, 3)
        nrm = np.broadcast_to(fa.normals[face], pts.shape)
        rot, pos = self._palm_frame(q)
        ok, _miss, _joints = self.table.screen(
            finger, rot, pos, pts, nrm, self.alpha, planes=self.planes
        )
        return bool(ok.any())

    def search(self, start: GaitState) -> tuple[_Node, bool]:
        """A* from the start; the goal node, or the node that came closest.

        The priority is (moves + estimate, -moves, -worst margin): shortest
        gaits first, and among equal estimates the deeper state, then the one
        whose worst margin so far is larger. Successors are made lazily: a
        popped state makes its next successor and goes back on the heap, so
        that a state's later (worse-ordered) P4 points are only tried when the
        first ones lead nowhere.
        """
        root = _Node.root(start)
        tie = itertools.count()

        def priority(n: _Node) -> tuple[int, int, float]:
            return (n.steps + self.estimate(n), -n.steps, -n.worst)

        heap: list[tuple[Any, ...]] = [(*priority(root), next(tie), root, None)]
        seen = {self.key(root)}
        best = root
        while heap:
            entry = heapq.heappop(heap)
            node, successors = entry[-2], entry[-1]
            if successors is None:
                if self.done(node):
                    return node, True
                if (self.estimate(node), -node.steps) < (self.estimate(best), -best.steps):
                    best = node
                if node.steps >= self.max_steps:
                    continue
                if self.expanded >= MAX_EXPANSIONS_PER_START:
                    self.blocked["expansions"] += 1
                    break
                self.expanded += 1
                successors = self.expand(node)
            if time.perf_counter() > self.deadline:
                break
            child = next(successors, None)
            if child is None:
                continue
            heapq.heappush(heap, (*entry[:-3], next(tie), node, successors))
            k = self.key(child)
            if k in seen or child.steps + self.estimate(child) > self.max_steps:
                continue
            seen.add(k)
            heapq.heappush(heap, (*priority(child), next(tie), child, None))
        return best, False


def _chain(node: _Node) -> list[_Node]:
    out = []
    cur: _Node | None = node
    while cur is not None:
        out.append(cur)
        cur = cur.parent
    return out[::-1]


def _numbered(nodes: list[_Node], planner: _Planner) -> tuple[list[GaitState], list[GaitMove]]:
    states: list[GaitState] = []
    moves: list[GaitMove] = []
    for k, n in enumerate(nodes):
        s = n.state
        regions = planner.regions_of(s) if len(s.touches) == 3 else None
        margin = planner._margin_lift(s.touches, exact=True)[0] if len(s.touches) == 4 else s.margin
        capacity = planner.capacity(s.touches, s.q, lifts=False)[0]
        states.append(GaitState(k, s.touches, s.q, margin, s.lift, regions, capacity))
        if n.move is not None:
            m = n.move
            moves.append(GaitMove(k - 1, k, m.action, m.finger, m.waypoints, m.min_distance))
    return states, moves


# --------------------------------------------------------------------------- #
# The public entry point.
# --------------------------------------------------------------------------- #


def _start_state(hint: HandInitial, planner: _Planner) -> GaitState:
    """The held start of a three-finger hold: its contacts, configuration and margin."""
    touches = planner._ordered(
        [
            Touch(hint.roles[k], hint.contacts[k].copy(), hint.normals[k].copy(), hint.faces[k])
            for k in range(3)
        ]
    )
    margin, lift = planner._margin_lift(touches)
    return GaitState(0, touches, hint.q.copy(), margin, lift)


def _blocked_note(goal: Goal, blocked: dict[str, int], best: _Node, starts: int) -> str:
    why = {
        "no_region": "a three-finger grasp with no fourth-finger region",
        "unreachable": "no region point the free finger reaches with the palm fixed"
        + (f" off face {goal.face}" if goal.kind == "free-face" else ""),
        "ik": "the free finger's IK failing on the screened points",
        "approach": "no straight approach along the contact normal",
        "path": "no collision-free path for the moving finger",
        "retreat": "a finger that cannot retreat along its contact normal",
        "no_lift": "a four-finger state that lets no finger lift",
        "expansions": f"the {MAX_EXPANSIONS_PER_START} states a start may expand",
        "weak": "states that cannot carry the mass with the joints' torque limits",
        "weak_start": "held starts that cannot carry the mass",
        "face_out_of_reach": f"{goal.finger} reaching no point of face {goal.face} with the "
        "palm where the start holds it",
    }
    parts = [f"{why[k]} ({v}x)" for k, v in sorted(blocked.items(), key=lambda kv: -kv[1])]
    got = f"the closest state reached is {best.steps} moves in"
    if goal.kind == "cycle":
        got += f", with {len(best.relocated)} of {goal.count} relocations"
    return (
        f"goal {goal.text()} not reached from {starts} held start(s) with the palm fixed; "
        f"{got}; blocked by: {', '.join(parts) or 'the step or time budget'}"
    )


def plan_gait(
    polyhedron: Polyhedron,
    hand: Hand | str,
    mu: float,
    contacts: npt.ArrayLike | None = None,
    *,
    goal: str | Goal = "cycle",
    max_steps: int = DEFAULT_MAX_STEPS,
    rng: np.random.Generator | None = None,
    time_budget: float | None = DEFAULT_TIME_BUDGET_S,
    faces: npt.ArrayLike | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    mass: float | None = None,
) -> Gait:
    """Plan a finger gait with the palm fixed (see the module docs).

    Parameters
    ----------
    polyhedron : Polyhedron
    hand : Hand or str
        A hand model or a bundled hand's name.
    mu : float
        Friction coefficient.
    contacts : array-like, shape (3, 3), optional
        The initial three-contact grasp (force closure); it may carry its
        faces (``faces=``, an ``InitialGrasp``). Default: geometric triples
        the hand holds are searched for (as :func:`~handgrasp.plan` does).
    goal : str or Goal
        ``cycle``, ``cycle:K``, ``free-face:F`` or ``relocate:FINGER:F``.
    max_steps : int
        Largest number of moves.
    rng : numpy.random.Generator, optional
        Source of every random choice (default seed 0).
    time_budget : float or None
        Wall-clock seconds for the whole search (None: unbounded).
    progress : callable, optional
        ``progress(stage, done, total)`` as the planner goes.
    mass : float, optional
        Object mass [kg] every state must carry: a state counts only when the
        torque-limited load capacity of its touching fingers
        (:func:`~handgrasp.capacity.held_capacity`, worst of six gravity
        directions) is at least ``mass``, a lift only when the three fingers
        left carry it. Default: not asked (every state's capacity is still
        reported).

    Returns
    -------
    Gait
        ``reached`` False with a ``note`` when the goal was not reached (a
        normal result); the states and moves then lead to the state that
        came closest.

    Raises:
        InvalidArgumentError: a bad goal, ``max_steps`` or ``time_budget``.
        NotForceClosureError: given contacts that are not force closure.
        ContactOffSurfaceError: given contacts off the surface.
    """
    from handgrasp.planning import held_grasp, initial_triples, plan, reach_test, validate_request

    t0 = time.perf_counter()
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer):
        raise InvalidArgumentError("max_steps", max_steps, "a positive integer")
    if max_steps < 1:
        raise InvalidArgumentError("max_steps", max_steps, "a positive integer")
    from handgrasp._validate import as_positive

    mass_kg = None if mass is None else as_positive("mass", mass)
    req = validate_request(
        polyhedron, hand, mu, contacts if faces is None else _with_faces(contacts, faces),
        top=1, backend="pinocchio", workers=1, initial_tries=START_TRIES,
        max_assignments=None, max_starts=6, hand_first=False, hold_initial=True,
        time_budget=time_budget, progress=None, stage_progress=None,
    )  # fmt: skip
    the_goal = Goal.parse(goal, req.hand.roles, polyhedron.n_faces)
    gen = np.random.default_rng(0) if rng is None else rng
    deadline = req.budget.deadline
    timings: dict[str, float] = {}
    counts: Counter[str] = Counter(regions=0, ik=0, expanded=0, starts=0)
    blocked: Counter[str] = Counter()

    def report(stage: str, done: int, total: int) -> None:
        if progress is not None:
            progress(stage, done, total)

    hopeless = reach_test(req)  # the object's size against the hand's (a necessary test)
    if hopeless:
        timings["total"] = time.perf_counter() - t0
        return Gait(
            polyhedron, req.hand, req.mu, the_goal, False, hopeless, (), (), timings, counts,
            mass_kg,
        )  # fmt: skip

    def held_starts() -> Iterator[HandInitial | tuple[Any, Any]]:
        """Held configurations to start from, made only as the search asks for them.

        First the hand holding initial grasps with the thumb and two fingers (the
        given grasp, or geometric triples); then the grasps :func:`plan` ranks as
        reached, each as the start (plan, grasp) with its fourth finger lifted.
        """
        if req.contacts is not None:
            held = held_grasp(req, req.contacts, gen, faces=req.contact_faces)
            yield from held.hints[:START_TRIES] if held is not None else ()
        else:
            made = 0
            for triple in initial_triples(req, gen):
                if time.perf_counter() > deadline or made >= START_TRIES:
                    break
                held = held_grasp(req, triple, gen, faces=getattr(triple, "faces", None))
                if held is not None:
                    made += 1
                    yield from held.hints[:HOLDS_PER_GRASP]
        left = deadline - time.perf_counter()
        if left <= 0:
            return
        report("plan", 0, PLAN_STARTS)
        planned = plan(
            polyhedron, req.hand, req.mu, req.contacts, top=2 * PLAN_STARTS,
            rng=np.random.default_rng(gen.integers(2**63)), workers=1,
            time_budget=None if math.isinf(left) else left,
        )  # fmt: skip
        for grasp in planned.feasible[:PLAN_STARTS]:
            yield (planned, grasp)

    where = "the given grasp" if req.contacts is not None else "the object's three-contact grasps"
    best_chain: list[_Node] | None = None
    best_planner: _Planner | None = None
    best_score: tuple[int, int] | None = None
    reached = False
    t_search = 0.0
    t_held = time.perf_counter()
    k = 0
    best_start_kg = 0.0  # the largest load capacity of a held start (with a mass)
    for hint in held_starts():
        if k >= START_TRIES + PLAN_STARTS or reached or time.perf_counter() > deadline:
            break
        planner = _Planner(
            polyhedron, req.hand, req.mu, the_goal, int(max_steps), gen, deadline, counts,
            blocked, mass_kg,
        )  # fmt: skip
        start: GaitState | None
        if isinstance(hint, tuple):
            start, settled = planner.plan_start(*hint), True
        else:
            start, settled = _start_state(hint, planner), False
        while start is not None and k < START_TRIES + PLAN_STARTS:
            if mass_kg is not None:
                carried = planner.capacity(start.touches, start.q, lifts=False)[0]
                best_start_kg = max(best_start_kg, carried)
                if carried < mass_kg:
                    blocked["weak_start"] += 1
                    break
            k += 1
            t1 = time.perf_counter()
            report("search", k, START_TRIES)
            counts["starts"] = k
            if (
                the_goal.kind == "relocate"
                and not planner.done(_Node.root(start))
                and not planner.face_reachable(
                    start.q, str(the_goal.finger), int(the_goal.face or 0)
                )
            ):
                blocked["face_out_of_reach"] += 1
                node, ok = _Node.root(start), False
            else:
                node, ok = planner.search(start)
            score = (planner.estimate(node), -node.steps)
            if ok or best_score is None or score < best_score:
                best_chain, best_planner, best_score = _chain(node), planner, score
            if not ok and node.steps == 0 and not settled and time.perf_counter() < deadline:
                # The free finger reached nothing from this palm pose: hold the same
                # grasp with the palm moved so that it touches a region point (then
                # retreated), and search again from there.
                assert not isinstance(hint, tuple)
                start, settled = planner.settled_start(hint, start), True
            else:
                start = None
            t_search += time.perf_counter() - t1
            if ok:
                reached = True
                break
    timings["starts"] = time.perf_counter() - t_held - t_search
    timings["search"] = t_search
    if best_chain is None or best_planner is None:
        note = (
            f"the hand holds none of {where} with the thumb and two fingers, so no gait "
            "can start (try --scale, or other --contacts)"
        )
        if blocked.get("weak_start"):
            note = (
                f"none of the {blocked['weak_start']} held starts carries {mass_kg:g} kg with "
                f"the joints' torque limits (the strongest carries {best_start_kg:.3f} kg), "
                "so no gait can start with that mass"
            )
        timings["total"] = time.perf_counter() - t0
        return Gait(
            polyhedron, req.hand, req.mu, the_goal, False, note, (), (), timings, counts, mass_kg
        )
    states, moves = _numbered(best_chain, best_planner)
    if reached:
        note = f"goal {the_goal.text()} reached in {len(moves)} moves"
    else:
        note = _blocked_note(the_goal, blocked, best_chain[-1], counts["starts"])
    timings["total"] = time.perf_counter() - t0
    return Gait(
        polyhedron,
        req.hand,
        req.mu,
        the_goal,
        reached,
        note,
        tuple(states),
        tuple(moves),
        timings,
        counts,
        mass_kg,
    )


@dataclass(frozen=True)
class _Located:
    """Contact points with the faces the caller gave (kept, not re-snapped)."""

    points: Any
    faces: Any


def _with_faces(contacts: npt.ArrayLike | None, faces: npt.ArrayLike) -> Any:
    if contacts is None:
        raise InvalidArgumentError("faces", faces, "faces need contacts to go with")
    return _Located(contacts, faces)
