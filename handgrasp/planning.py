"""The planning pipeline behind :func:`plan`: explicit stages, the fallback order as data.

Stages, each a function from typed values to typed values::

    request     validate_request   every argument checked once (the boundary)
    initial     initial_triples    geometric three-contact FCGs for the hand
    holds       held_grasp         the hand holding a triple with thumb and two fingers
    regions     regions_of         the fourth-finger regions of an initial grasp
    screen      candidates_of      P4 candidates, screened by the free finger's reach
    IK          solve_candidates   the precision-grasp IK of each candidate
    rank        order_grasps       exact lift sets, quality, order (:mod:`handgrasp.ranking`);
                with_epsilons      the epsilons, once, for the plan returned

:func:`plan_initials` composes regions -> screen -> IK -> rank for a stream
of initial grasps. :func:`plan` runs the strategies of :data:`AUTO_STRATEGIES`
(no contacts given) or :data:`GIVEN_STRATEGIES` in order, and returns the
first plan with a grasp the hand reaches. The order, in one place:

given contacts
    ``held``: the hand holds the user's grasp (thumb and two fingers) and
    its configurations screen and start the candidates; then ``given``: the
    user's grasp without a hand configuration.
no contacts
    ``held``: geometric triples (:func:`initial_triples`) the hand holds, at
    the default span and, when fewer than ``top / 2`` grasps and fewer than
    :data:`ENOUGH_DISTINCT` distinct ones are reached, at the wide span (a
    new sample of triples; on objects within the default span that is the
    only difference, and it finds grasps there, e.g. on a
    capsule, but it is skipped when the first pass tried its whole pool:
    see :func:`_held_auto`); then
    ``geometric``: the triples without a hand configuration, and
    ``hand-first``: initial grasps taken from four-finger configurations
    the hand reaches. Both fallbacks exist for objects
    whose triples the hand cannot form, so they run **only when the hand
    holds none of the triples**: when it holds some and still reaches no
    fourth-finger candidate, the note says so at once (its free finger
    touches no region point from any palm pose tried) instead of running
    the slower searches to exhaustion. When no candidate passes the
    free-finger screen (or there is no hand configuration to screen with:
    the geometric and given strategies), the IK probes the first
    :data:`PROBE_CANDIDATES` and verifies the rest only if one is reached.
    The hand-first search gives up after :data:`HAND_FIRST_GIVE_UP`
    palm placements without an initial grasp, and stops
    :data:`HAND_FIRST_MORE` placements after its last one; it slides only the
    placements whose fingertips' first contacts hold a triple in force closure
    with 1.5 x the friction (:data:`~handgrasp.hand_grasps.SLIDE_SCREEN`).
    Within a pass, the held grasp
    with the most screened candidates is verified first; while fewer than
    ``top / 2`` (and fewer than :data:`ENOUGH_DISTINCT` distinct) grasps are
    reached, the next ones that have screened candidates (at most
    :data:`NEXT_HELD`) are verified too, and the best plan is kept.
    :data:`HELD_MORE`: a pass whose held grasps screen no candidate holds up
    to that many more, and one that still reaches few after the IK verifies
    its next held grasps that screen candidates, in turn (the better plan
    kept, :func:`_pass_key`); those extra held grasps get regions only when
    their free finger touches a surface sample (:data:`HELD_MORE_TEST`,
    :func:`free_finger_touches`).

Fail fast. Before any search, :func:`reach_test` compares the object's size
with the hand (a necessary test: four fingertips need contacts at least
the finger spacing apart, and the thumb must span the object's narrowest
width within the hand's span); a plan that fails it has an empty ranking
and a note. The held stage does not hold a triple one of whose contacts
leaves a fingertip no room (:data:`TIP_ROOM`, :func:`tip_room`: the sphere
would enter the object deeper than the IK accepts), nor one whose two finger
contacts' normals lie more than :data:`FINGER_ANGLE_DEG` apart
(:data:`FINGER_ANGLE_TEST`, an observed limit of the hand's side-by-side
fingers). ``time_budget`` [s]
bounds the whole search: stages and
strategies are not started once it is spent, the hand-first search and the
IK stop dispatching work, and the note says what ran. The IK runs in
chunks of :data:`IK_CHUNK` candidates and starts no chunk once ``top``
grasps are reached (the ranking keeps ``top``); the near-duplicate
candidates come after the distinct ones, and only those near a reached
candidate are verified (:data:`SKIP_NEAR_FAILED`, :func:`solve_candidates`);
when no screened candidate is reached, the fill-ins are probed first
(:data:`PROBE_FILL_INS`), and after a reached one they are given up once
:data:`FILL_IN_GIVE_UP` in a row are not reached. No fill-ins are drawn for
a grasp whose regions all lie near one contact (:data:`NEAR_CONTACTS_TEST`).

Parallelism. The IK of the candidates runs in a process pool of ``workers``
processes (``workers=1`` runs in-process). Each candidate has its own seed,
derived from the caller's generator once, before any work is dispatched, and
the final sort is total, so the result does not depend on ``workers``
(unless the time budget cuts the IK short).
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import time
import weakref
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
import trimesh

from handgrasp import hand_grasps as _hand_grasps
from handgrasp._validate import as_mu, as_positive
from handgrasp.closure import force_closure, proposition1_batch
from handgrasp.exceptions import InvalidArgumentError, NotForceClosureError
from handgrasp.hand_grasps import (
    DEFAULT_SPAN_M,
    TRIPLE_POOL,
    WIDE_SPAN_M,
    HandInitial,
    find_hand_initial_grasps,
    finger_spacing,
    hold_initial_grasp,
    sample_hand_grasps,
)
from handgrasp.hands import Hand, load_hand
from handgrasp.ik.result import IKResult
from handgrasp.polyhedron import Polyhedron
from handgrasp.ranking import (
    DEFAULT_TOP,
    DUPLICATE_DISTANCE_M,
    Plan,
    RankedGrasp,
    default_workers,
    distinct_reached,
    order_grasps,
    torque_length,
    with_epsilons,
)
from handgrasp.regions import RegionSet, contact_regions, initial_contacts
from handgrasp.screening import FreeFingerScreen, far_from, screened_candidates
from handgrasp.selection import Candidate, select_candidates

__all__ = [
    "AUTO_STRATEGIES",
    "GIVEN_STRATEGIES",
    "Budget",
    "CandidateSet",
    "InitialGrasp",
    "PlanRequest",
    "ScreenedSet",
    "Strategy",
    "candidates_of",
    "default_workers",
    "fill_candidates",
    "free_finger_touches",
    "held_grasp",
    "initial_triples",
    "near_contacts_only",
    "object_diameter",
    "plan",
    "plan_initials",
    "pool_fingers",
    "pool_room",
    "reach_test",
    "regions_of",
    "screen_candidates",
    "solve_candidates",
    "tip_room",
    "validate_request",
]

#: Screened candidates drawn per ranking place: more than ``top`` so that, with the
#: near-duplicates moved last (:func:`_spread`), the first ``top`` can be distinct.
SCREENED_PER_TOP = 2
#: Fill-in candidates verified first when none passed the free-finger screen.
PROBE_CANDIDATES = 4
#: Distinct reached grasps (no two duplicates, :func:`~handgrasp.ranking.duplicate_of`)
#: after which the held stage samples no new triples (no wide-span pass).
ENOUGH_DISTINCT = 3
#: Hand-first search: placements tried (best fit first, of 150; slid, or screened out
#: by :data:`~handgrasp.hand_grasps.SLIDE_SCREEN`) after which it gives up when none
#: gave an initial grasp.
HAND_FIRST_GIVE_UP = 50
#: Hand-first search: placements tried after its last find after which it stops (the
#: finds are sorted by margin and planned only once the search ends, so the
#: placements that fit worse and give nothing only delay them; on ``pieces`` over
#: the seeds of ``benchmarks/bench_plan_seeds.py`` no second find came, the first at
#: the 13th and 37th placement of 150). None: the search runs to ``initial_tries``
#: finds or its 150 placements.
HAND_FIRST_MORE: int | None = 50
#: IK jobs dispatched together; no chunk starts once ``top`` grasps are reached.
IK_CHUNK = 8
#: IK starts of a fill-in candidate (not screened) started from a hand configuration.
FILL_IN_STARTS = 1
#: Held grasps of one pass, after the one kept, whose candidates are verified in turn
#: while the grasps reached so far are few (fewer than ``top / 2`` and fewer than
#: :data:`ENOUGH_DISTINCT` distinct): they are held and screened already; only those
#: with candidates the free finger screened (the failure paths cost no more).
NEXT_HELD = 2
#: Held grasps a pass may hold beyond ``initial_tries`` (0 turns the rule off). The
#: usual failure of a seed is a pass whose held grasps' free finger screens no region
#: point (their candidates are fill-ins, which the IK rarely reaches), or one whose
#: verified grasps are near-copies. So while no held grasp of the pass screened a
#: candidate, the pass holds more; and after the IK, while fewer than ``top / 2`` and fewer than
#: :data:`ENOUGH_DISTINCT` distinct grasps are reached, its next held grasps that screen
#: candidates are verified in turn (the better plan kept, as the passes are compared:
#: :func:`_pass_key`). Of the held grasps past ``initial_tries``, only those whose free
#: finger passes :func:`free_finger_touches` get regions (:data:`HELD_MORE_TEST`).
HELD_MORE = 2
#: The held grasps past ``initial_tries`` (:data:`HELD_MORE`) get regions only when
#: their free finger touches a point of a surface sample (:func:`free_finger_touches`):
#: a screen of a few milliseconds instead of the regions and their screen (tens of
#: milliseconds); on pentakis60 x2.0 it turns down nearly all of them. False: all get
#: regions.
HELD_MORE_TEST = True

#: Fill-ins verified after screened candidates were reached: no chunk of them starts once
#: this many in a row (the last ones verified, in their order) were all not reached. The
#: IK rarely reaches a fill-in the free finger did not screen (on the benchmark meshes at
#: seed 0: 1 of 170, the 13th of its list); each failure costs a full descent.
FILL_IN_GIVE_UP = 16
#: Near-duplicate candidates are verified only when a distinct candidate within the
#: duplicate distance of them was reached (:func:`solve_candidates`).
SKIP_NEAR_FAILED = True
#: When none of a held grasp's screened candidates is reached, its fill-ins are probed
#: (the first :data:`PROBE_CANDIDATES`, the rest only when one is reached).
PROBE_FILL_INS = True

#: Held stage (no contacts given): a triple is not held when one of its contacts leaves
#: a fingertip no room (:func:`tip_room`): the surface is closer than
#: ``r - tip_m - penetration_m`` (the IK's default tolerances) to the fingertip sphere's
#: target centre ``P + r n``, or that centre is inside the object. The IK accepts a
#: sphere centre only within ``tip_m`` of that target, so the sphere would enter the
#: object deeper than ``penetration_m`` with any hand configuration (up to the convex
#: decomposition's error on non-convex meshes): such a hold is bound to fail.
TIP_ROOM = True
#: Held stage (no contacts given): a triple whose two finger contacts (the two that face
#: the thumb, :func:`~handgrasp.hand_grasps.hold_initial_grasp`'s order) have normals
#: more than :data:`FINGER_ANGLE_DEG` apart is not held (:func:`pool_fingers`). The
#: triples sampled allow 60 deg (:func:`~handgrasp.hand_grasps.find_hand_initial_grasps`);
#: the hand's side-by-side fingers hold few of those above about 40 deg, and each such
#: hold costs two failed three-finger IK solves. Not a proof: an observation, which
#: ``benchmarks/probe_finger_angles.py`` measures (every hold of ten objects' plans at
#: seeds 0-7 with the rule off; README gives its figures). A skipped triple that would
#: fail changes nothing (holds draw no random numbers), so those plans are the same,
#: cheaper. False: every triple with room is held.
FINGER_ANGLE_TEST = True
FINGER_ANGLE_DEG = 45.0

#: Fill-in candidates are not drawn for an initial grasp whose every region lies within
#: the finger spacing of one initial contact (:func:`near_contacts_only`): every point
#: of such a region is that close to the contact, so :func:`fill_candidates` would drop
#: every candidate it drew (the plan is the same; on the torus the held grasps kept
#: are such, and the fill-in draw of 4 ``top`` candidates was most of their selection
#: time). False: drawn as before.
NEAR_CONTACTS_TEST = True

#: Stage progress callback: ``stage_progress(stage, done, total)``.
StageProgress = Callable[[str, int, int], None]


# --------------------------------------------------------------------------- #
# Values passed between the stages.
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class Budget:
    """Wall-clock budget of one :func:`plan` call (``limit`` None: unbounded)."""

    #: ``time.perf_counter()`` at the start [s].
    start: float
    #: Seconds allowed, or None.
    limit: float | None = None

    @property
    def deadline(self) -> float:
        """``perf_counter`` value after which no new work starts (inf when unbounded)."""
        return math.inf if self.limit is None else self.start + self.limit

    def spent(self) -> bool:
        """True once the budget is used up."""
        return time.perf_counter() >= self.deadline


@dataclass(frozen=True)
class PlanRequest:
    """The validated arguments of :func:`plan`; inner stages trust them."""

    polyhedron: Polyhedron
    hand: Hand
    mu: float
    #: The user's initial grasp, snapped and force closure, shape (3, 3); None: search.
    contacts: np.ndarray | None
    top: int
    backend: str
    workers: int
    initial_tries: int
    max_assignments: int | None
    max_starts: int
    hand_first: bool
    hold_initial: bool
    #: Smallest distance [m] between two contacts of different fingers.
    spacing: float
    budget: Budget
    progress: Callable[[int, int], None] | None = None
    stage_progress: StageProgress | None = None
    #: The faces the user's contacts were snapped to (None without contacts).
    contact_faces: tuple[int, ...] | None = None

    def report(self, stage: str, done: int, total: int) -> None:
        """Forward stage progress to the caller (no-op without a callback)."""
        if self.stage_progress is not None:
            self.stage_progress(stage, done, total)


#: Hands loaded by name or path for plan() and plan_gait(), with their files' stamps.
_NAMED_HANDS: dict[tuple[str, str], tuple[Hand, tuple[int, int]]] = {}


def _stamp(hand: Hand) -> tuple[int, int]:
    return hand.source.stat().st_mtime_ns, hand.urdf.stat().st_mtime_ns


def named_hand(spec: str | Path) -> Hand:
    """:func:`~handgrasp.hands.load_hand`, kept per process while its files are unchanged.

    A hand loaded anew builds its kinematic model, fingertip tables and
    collision model again on first use (about a second); ``plan(poly,
    "allegro_right", ...)`` called in a loop would pay that on every call.
    The same hand object is returned while its ``hand.toml`` and URDF keep
    their modification times (a relative path is taken in the current folder).
    """
    key = (str(spec), os.getcwd())
    hit = _NAMED_HANDS.get(key)
    if hit is not None:
        with contextlib.suppress(OSError):
            if _stamp(hit[0]) == hit[1]:
                return hit[0]
    hand = load_hand(spec)
    try:
        _NAMED_HANDS[key] = (hand, _stamp(hand))
    except OSError:
        _NAMED_HANDS.pop(key, None)
    return hand


def validate_request(
    polyhedron: Polyhedron,
    hand: Hand | str,
    mu: float,
    contacts: npt.ArrayLike | None,
    *,
    top: int,
    backend: str,
    workers: int | None,
    initial_tries: int,
    max_assignments: int | None,
    max_starts: int,
    hand_first: bool,
    hold_initial: bool,
    time_budget: float | None,
    progress: Callable[[int, int], None] | None,
    stage_progress: StageProgress | None,
) -> PlanRequest:
    """Check every argument of :func:`plan` once; see there for the meaning and errors."""
    from handgrasp.ik.solve import BACKENDS

    start = time.perf_counter()
    mu = as_mu(mu)
    _positive_int("top", top)
    _positive_int("initial_tries", initial_tries)
    _positive_int("max_starts", max_starts)
    if max_assignments is not None:
        _positive_int("max_assignments", max_assignments)
    n_workers = default_workers() if workers is None else workers
    _positive_int("workers", n_workers)
    if backend not in BACKENDS:
        raise InvalidArgumentError("backend", backend, f"choose one of {list(BACKENDS)}")
    limit = None if time_budget is None else as_positive("time_budget", time_budget)
    hand_model = hand if isinstance(hand, Hand) else named_hand(hand)
    snapped = None
    snapped_faces = None
    if contacts is not None:
        contacts_in = initial_contacts(polyhedron, contacts)
        fc = force_closure(contacts_in.points, contacts_in.normals, mu)
        if not fc.is_force_closure:
            raise NotForceClosureError(fc.margin, mu, fc.min_mu)
        snapped = contacts_in.points
        snapped_faces = tuple(int(f) for f in contacts_in.faces)
    return PlanRequest(
        polyhedron=polyhedron,
        hand=hand_model,
        mu=mu,
        contacts=snapped,
        top=int(top),
        backend=backend,
        workers=int(n_workers),
        initial_tries=int(initial_tries),
        max_assignments=None if max_assignments is None else int(max_assignments),
        max_starts=int(max_starts),
        hand_first=bool(hand_first),
        hold_initial=bool(hold_initial),
        spacing=finger_spacing(hand_model),
        budget=Budget(start, limit),
        progress=progress,
        stage_progress=stage_progress,
        contact_faces=snapped_faces,
    )


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise InvalidArgumentError(name, value, "a positive integer")


@dataclass(frozen=True)
class InitialGrasp:
    """An initial three-contact FCG and the hand configurations that hold it.

    ``hints`` empty: a geometric or given grasp without a hand configuration.
    ``held`` True: the configurations are the hand holding it with thumb and
    two fingers (:func:`held_grasp`); several held grasps are then compared
    by their screened candidates. Otherwise one hint is a hand-first
    configuration (:func:`~handgrasp.hand_grasps.sample_hand_grasps`).
    """

    contacts: np.ndarray
    hints: tuple[HandInitial, ...] = ()
    held: bool = False
    #: The face of each contact where it is known (held, hand-first and given
    #: grasps); None: bare points, snapped to the nearest faces.
    faces: tuple[int, ...] | None = None


@dataclass(frozen=True)
class CandidateSet:
    """The P4 candidates chosen for one initial grasp, with what their IK needs."""

    regions: RegionSet
    chosen: tuple[Candidate, ...]
    #: The configuration the candidates' IK starts from (None: warm starts only).
    hint: HandInitial | None
    free_finger: FreeFingerScreen | None
    #: ``id(candidate)`` -> the screen that passed it and its grid joints.
    free_of: Mapping[int, tuple[FreeFingerScreen, np.ndarray | None]]
    #: Candidates among the first ``top`` that passed the free-finger screen.
    screened: int


# --------------------------------------------------------------------------- #
# Stages.
# --------------------------------------------------------------------------- #


def reach_test(req: PlanRequest) -> str:
    """A necessary test that the hand can grasp the object at all; "" when it may.

    Four contacts pairwise at least the finger spacing apart need an object
    whose diameter is at least the spacing, and a thumb opposing the other
    fingers spans at least the object's minimum width, so that width must not
    exceed the wide span :data:`~handgrasp.hand_grasps.WIDE_SPAN_M`. Both are
    judged from bounds that hold for the exact widths
    (:func:`~handgrasp._widths.width_bounds` of the convex hull's vertices), so
    the test never refuses an object the hand could grasp by these two rules.
    """
    from handgrasp._widths import width_bounds

    mesh = req.polyhedron.mesh
    widths = width_bounds(np.asarray(mesh.convex_hull.vertices))
    if widths.diameter_max < req.spacing:
        return (
            f"the object is at most {widths.diameter_max * 1e3:.0f} mm long, less than the "
            f"{req.spacing * 1e3:.0f} mm two fingertips need between their contacts: "
            "the hand cannot place four fingertips on it (try --scale)"
        )
    if widths.min_width_min > WIDE_SPAN_M:
        return (
            f"the object's narrowest width is at least {widths.min_width_min * 1e3:.0f} mm, more "
            f"than the hand's {WIDE_SPAN_M * 1e3:.0f} mm span from thumb to fingers: the hand "
            "cannot oppose its thumb to the other fingers across it (try --scale)"
        )
    return ""


def tip_room(req: PlanRequest, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Per contact (points and unit outward normals, (n, 3)), whether a fingertip fits.

    True when, for some finger of the hand (radius ``r``), the fingertip
    sphere's target centre ``P + r n`` lies outside the object and at least
    ``r - tip_m - penetration_m`` from its surface (default
    :class:`~handgrasp.ik.tolerances.IKTolerances`); see :data:`TIP_ROOM`.
    """
    from handgrasp.ik.tolerances import IKTolerances

    tol = IKTolerances()
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=float).reshape(-1, 3)
    fits = np.zeros(len(pts), dtype=bool)
    for r in sorted({float(f.tip_radius) for f in req.hand.fingers}):
        centres = pts + r * nrm
        _closest, _faces, gap = req.polyhedron.locate(centres)
        room = np.asarray(gap) >= r - tol.tip_m - tol.penetration_m
        if room.any():
            room[room] &= ~np.asarray(req.polyhedron.mesh.contains(centres[room]), dtype=bool)
        fits |= room
    return fits


def pool_room(req: PlanRequest, triples: Sequence[Any]) -> np.ndarray:
    """Per triple (``points`` and ``normals`` (3, 3) each), whether every contact has
    room for a fingertip: :func:`tip_room` of all their contacts in one call.

    The held stage asks it once per pool instead of once per triple tried (one
    closest-point query and one containment test for the pool); the answer
    for each triple is :func:`tip_room`'s for its own three contacts (a
    per-point test), shape (len(triples),).
    """
    if not len(triples):
        return np.zeros(0, dtype=bool)
    pts = np.concatenate([np.asarray(t.points, dtype=float).reshape(-1, 3) for t in triples])
    nrm = np.concatenate([np.asarray(t.normals, dtype=float).reshape(-1, 3) for t in triples])
    return np.asarray(tip_room(req, pts, nrm).reshape(len(triples), 3).all(axis=1))


def pool_fingers(triples: Sequence[Any]) -> np.ndarray:
    """Per triple (``normals`` (3, 3) each), whether its two finger contacts' normals lie
    within :data:`FINGER_ANGLE_DEG` of each other (the thumb is the contact whose normal
    opposes the other two most, as :func:`~handgrasp.hand_grasps.hold_initial_grasp`
    places it); see :data:`FINGER_ANGLE_TEST`. Shape (len(triples),)."""
    if not len(triples):
        return np.zeros(0, dtype=bool)
    nrm = np.array([np.asarray(t.normals, dtype=float).reshape(3, 3) for t in triples])
    cos = _hand_grasps.finger_cosines(nrm)
    return np.asarray(cos >= math.cos(math.radians(FINGER_ANGLE_DEG)))


def initial_triples(
    req: PlanRequest, gen: np.random.Generator, span: float = DEFAULT_SPAN_M
) -> list[Any]:
    """Geometric three-contact FCGs for the hand (:func:`find_hand_initial_grasps`),
    each carrying the faces its contacts were sampled on."""
    return find_hand_initial_grasps(
        req.polyhedron,
        req.mu,
        req.hand,
        gen,
        count=max(TRIPLE_POOL, req.initial_tries),
        span=span,
        with_faces=True,
    )


def held_grasp(
    req: PlanRequest,
    triple: Any,
    gen: np.random.Generator,
    faces: tuple[int, ...] | None = None,
) -> InitialGrasp | None:
    """The hand holding ``triple`` with thumb and two fingers, one hint per finger pair."""
    held = hold_initial_grasp(req.polyhedron, req.mu, req.hand, triple, gen, faces=faces)
    if not held:
        return None
    return InitialGrasp(held[0].contacts, tuple(held), held=True, faces=held[0].faces)


def regions_of(req: PlanRequest, initial: InitialGrasp) -> RegionSet:
    """The fourth-finger regions of an initial grasp."""
    return contact_regions(req.polyhedron, initial.contacts, req.mu, faces=initial.faces)


#: Surface points of :func:`free_finger_touches` (area-weighted, drawn once per object
#: with seed 0, so the planner's random stream is not used).
TOUCH_SAMPLES = 512
#: The surface sample of each object: (points, normals), kept while the object lives.
_TOUCH: weakref.WeakKeyDictionary[Polyhedron, tuple[np.ndarray, np.ndarray]] = (
    weakref.WeakKeyDictionary()
)


def free_finger_touches(req: PlanRequest, initial: InitialGrasp) -> bool:
    """Whether a held grasp's free finger touches a point of a surface sample.

    The static screens of the hint and its alternates
    (:class:`~handgrasp.screening.FreeFingerScreen`, no settling) on
    :data:`TOUCH_SAMPLES` area-weighted surface points at least the finger
    spacing from the contacts. A heuristic, not a necessary test (a region
    point between the samples, or one reached only after settling, is
    missed); it decides only whether a held grasp beyond ``initial_tries``
    gets regions (:data:`HELD_MORE_TEST`).
    """
    from handgrasp.screening import FreeFingerScreen, body_planes

    poly = req.polyhedron
    got = _TOUCH.get(poly)
    if got is None:
        pts, tri = trimesh.sample.sample_surface(poly.mesh, TOUCH_SAMPLES, seed=0)
        nrm = np.asarray(poly.mesh.face_normals, dtype=float)[tri]
        got = _TOUCH[poly] = (np.asarray(pts, dtype=float), nrm)
    pts, nrm = got
    planes = body_planes(poly)
    far = far_from(pts, initial.contacts, req.spacing)
    if not far.any():
        return False
    for hint in initial.hints:
        ok, _joints = FreeFingerScreen(req.hand, hint, req.mu, req.spacing, planes).screen(
            pts[far], nrm[far], np.ones(int(far.sum()), dtype=bool)
        )
        if ok.any():
            return True
    return False


def _hint_candidate(regions: RegionSet, hint: HandInitial) -> Candidate | None:
    """The hand's fourth contact as a P4 candidate, when a region holds it."""
    from handgrasp.selection import selection_score

    poly = regions.polyhedron
    face = poly.faces[hint.fourth_face]
    uv = face.to_plane(np.asarray(hint.fourth, dtype=float)[None])
    # The lift set promised there (RegionSet.lift_at's union over the regions of the
    # face holding the point, the same tests) and the first of those regions, in
    # one pass over the regions.
    promised: set[int] = set()
    index = -1
    for k, r in enumerate(regions.regions):
        if r.face == hint.fourth_face and shapely.contains_xy(r.polygon, uv[:, 0], uv[:, 1])[0]:
            promised.update(r.lift)
            index = k if index < 0 else index
    lift = tuple(sorted(promised))
    if not lift:
        return None
    normal = np.asarray(face.normal, dtype=float)[None]
    scores, lp = selection_score(
        regions.contacts.points, regions.contacts.normals, hint.fourth[None], normal, poly.size
    )
    point = face.from_plane(uv)[0]
    return Candidate(
        point, hint.fourth_face, lift, float(scores[0]), index, (int(lp[0][0]), int(lp[0][1]))
    )


@dataclass(frozen=True)
class ScreenedSet:
    """The screened part of :func:`candidates_of`, before the fill-in candidates.

    Held initial grasps are compared by it (:func:`plan_initials`); only the
    one kept is filled (:func:`fill_candidates`), so the others cost no
    fill-in selection.
    """

    regions: RegionSet
    hint: HandInitial | None
    free_finger: FreeFingerScreen | None
    free_of: Mapping[int, tuple[FreeFingerScreen, np.ndarray | None]]
    #: Screened candidates (``SCREENED_PER_TOP * top`` at most), best first.
    near: tuple[Candidate, ...]
    #: The hand's own fourth contact as a candidate, when a region holds it.
    first: Candidate | None
    #: The hint was settled (its fourth contact is then a verified P4).
    settled: bool
    #: Seed of the fill-in selection (drawn before the screen, as it always was).
    seed: int
    #: Screened candidates among the first ``top`` before any fill-in: an upper
    #: bound of :attr:`CandidateSet.screened` after filling, equal to it when
    #: :attr:`exact`.
    screened: int
    #: The fill-ins cannot change :attr:`screened`: the distinct candidates
    #: before them fill the first ``top``, or no screened one is a near-duplicate
    #: (fill-ins only pass those).
    exact: bool = True


def screen_candidates(
    req: PlanRequest, regions: RegionSet, initial: InitialGrasp, gen: np.random.Generator
) -> ScreenedSet:
    """The screened P4 candidates of one initial grasp (see :func:`candidates_of`)."""
    top = req.top
    hint = initial.hints[0] if initial.hints else None
    if not regions.regions:
        return ScreenedSet(regions, hint, None, {}, (), None, False, 0, 0)
    seed = int(gen.integers(2**63))
    near: list[Candidate] = []
    free_finger: FreeFingerScreen | None = None
    free_of: dict[int, tuple[FreeFingerScreen, np.ndarray | None]] = {}
    settled = False
    if hint is not None:
        given = hint
        free_finger, screened = screened_candidates(
            req.polyhedron, req.hand, req.mu, regions, hint, initial.hints[1:], top,
            req.spacing, gen, count=SCREENED_PER_TOP * top,
        )  # fmt: skip
        hint = free_finger.hint
        settled = hint is not given  # its fourth contact is then a verified P4
        near = [c for c, _f in screened]
        free_of = {id(c): f for c, f in screened}
    first = _hint_candidate(regions, hint) if hint is not None else None
    part = ScreenedSet(regions, hint, free_finger, free_of, tuple(near), first, settled, seed, 0)
    chosen, screened_ids, n_kept = _chosen(req, part, [])
    moved = any(id(c) in screened_ids for c in chosen[n_kept:])
    return replace(
        part,
        screened=sum(1 for c in chosen[:top] if id(c) in screened_ids),
        exact=n_kept >= top or not moved,
    )


def _chosen(
    req: PlanRequest, part: ScreenedSet, fill: list[Candidate]
) -> tuple[list[Candidate], set[int], int]:
    """The hint's candidate, the screened ones, then ``fill``; far from the contacts, spread.

    Also returns the ids of the screened candidates and how many of the list
    are distinct (the rest are near-duplicates moved last, :func:`_spread`).
    """
    pool = [*part.near, *fill]
    if part.first is not None:
        pool = [part.first, *pool]
    keep = far_from(
        np.array([c.point for c in pool]).reshape(-1, 3),
        part.regions.contacts.points,
        req.spacing,
    )
    screened_ids = {id(c) for c in part.near}
    if part.first is not None and part.settled:
        screened_ids.add(id(part.first))
    kept, later = _spread_parts([c for c, ok in zip(pool, keep, strict=True) if ok])
    return kept + later, screened_ids, len(kept)


def near_contacts_only(regions: RegionSet, spacing: float) -> bool:
    """Whether every region lies closer than ``spacing`` to one of the initial contacts.

    A region (a planar polygon, possibly with holes) is inside the convex hull of
    its boundary's vertices, so it lies inside an open ball when all those
    vertices do (1e-9 m of slack for the rounding of the points drawn in it):
    each region is tested against each contact's ball of radius ``spacing``.
    Then no point of the regions is ``spacing`` from every contact, and
    :func:`~handgrasp.screening.far_from` keeps none of them
    (:data:`NEAR_CONTACTS_TEST`). False when there are no regions.
    """
    if not regions.regions:
        return False
    contacts = np.asarray(regions.contacts.points, dtype=float).reshape(-1, 3)
    faces = regions.polyhedron.faces
    for region in regions.regions:
        uv = shapely.get_coordinates(region.polygon)
        if not len(uv):
            continue
        pts = faces[region.face].from_plane(uv)
        gap = np.linalg.norm(pts[:, None, :] - contacts[None], axis=2)  # (vertices, contacts)
        if not (gap < spacing - 1e-9).all(axis=0).any():
            return False
    return True


def fill_candidates(req: PlanRequest, part: ScreenedSet) -> CandidateSet:
    """The screened candidates filled up with the others (see :func:`candidates_of`)."""
    top = req.top
    regions, hint = part.regions, part.hint
    if not regions.regions:
        return CandidateSet(regions, (), hint, None, {}, 0)
    if NEAR_CONTACTS_TEST and near_contacts_only(regions, req.spacing):
        # Every candidate, screened or drawn, would be dropped as too near a contact.
        return CandidateSet(regions, (), hint, part.free_finger, part.free_of, 0)
    # The unscreened candidates are only needed to fill the list.
    filled = len(part.near) + (part.first is not None and part.settled) >= top
    pool = (
        [] if filled else select_candidates(regions, 4 * top, rng=np.random.default_rng(part.seed))
    )
    if hint is not None:
        # Nearest to the hand's fourth finger first (stable: ties keep score order).
        gap = [float(np.linalg.norm(c.point - hint.fourth)) for c in pool]
        pool = [pool[i] for i in np.argsort(gap, kind="stable")]
    chosen, screened_ids, _n = _chosen(req, part, pool)
    extra = sum(1 for c in chosen[:top] if id(c) not in screened_ids) if hint is not None else 0
    n_screened = sum(1 for c in chosen[:top] if id(c) in screened_ids)
    return CandidateSet(
        regions, tuple(chosen[: top + extra]), hint, part.free_finger, part.free_of, n_screened
    )


def candidates_of(
    req: PlanRequest, regions: RegionSet, initial: InitialGrasp, gen: np.random.Generator
) -> CandidateSet:
    """P4 candidates: screened by the free finger's reach first, then fill-ins.

    With a hand configuration, the region points its free finger touches
    (:func:`~handgrasp.screening.screened_candidates`, ``SCREENED_PER_TOP * top``
    of them) come first, the hand's
    own fourth contact before them when a region holds it; the list is
    filled with the other candidates nearest to the free finger. All are at
    least the finger spacing from the initial contacts; those within the
    duplicate distance of a better one come after the others
    (:func:`_spread`). Unscreened candidates
    miss more often: one extra is verified per unscreened candidate among
    the first ``top`` (the ranking keeps ``top``). The two steps are
    :func:`screen_candidates` and :func:`fill_candidates`.
    """
    return fill_candidates(req, screen_candidates(req, regions, initial, gen))


def _spread(pool: list[Candidate]) -> list[Candidate]:
    """The candidates, those closer than the duplicate distance to an earlier one moved last.

    All candidates share the initial contacts, so two of them closer than
    :data:`~handgrasp.ranking.DUPLICATE_DISTANCE_M` would be duplicate grasps
    (with the same assignment): the distinct ones are verified first, the
    others (in their order) only fill the list.
    """
    kept, later = _spread_parts(pool)
    return kept + later


def _spread_parts(pool: list[Candidate]) -> tuple[list[Candidate], list[Candidate]]:
    """:func:`_spread` as its two parts: the distinct candidates, the near-duplicates
    (as :func:`duplicate_anchors` tells them apart)."""
    anchors = duplicate_anchors([c.point for c in pool])
    kept = [c for c, near in zip(pool, anchors, strict=True) if near is None]
    later = [c for c, near in zip(pool, anchors, strict=True) if near is not None]
    return kept, later


_WORKER: dict[str, Any] = {}


def _init_worker(hand: Hand | str, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Pool initializer: the hand (inherited when forked) and the object mesh."""
    _WORKER["hand"] = hand if isinstance(hand, Hand) else load_hand(hand)
    _WORKER["mesh"] = trimesh.Trimesh(vertices, faces, process=False)


def _pack(result: IKResult) -> dict[str, Any]:
    """Picklable fields of an IK result (its mappings are read-only proxies)."""
    out = {}
    for f in fields(result):
        value = getattr(result, f.name)
        out[f.name] = dict(value) if isinstance(value, Mapping) else value
    return out


def _unpack(packed: dict[str, Any]) -> IKResult:
    values: dict[str, Any] = {
        k: MappingProxyType(v) if isinstance(v, dict) else v for k, v in packed.items()
    }
    return IKResult(**values)


def _solve_job(job: tuple[Any, ...]) -> tuple[int, dict[str, Any]]:
    from handgrasp.ik.solve import solve_grasp_ik

    index, points, normals, lp, seed, mu, backend, ik_options = job
    result = solve_grasp_ik(
        _WORKER["hand"],
        points,
        normals,
        mu,
        backend,
        obstacle=_WORKER["mesh"],
        lp=lp,
        rng=np.random.default_rng(seed),
        **ik_options,
    )
    return index, _pack(result)


def _run_jobs(
    req: PlanRequest,
    jobs: list[tuple[Any, ...]],
    deadline: float,
    enough: int | None = None,
    give_up: int | None = None,
) -> dict[int, IKResult]:
    """Solve the jobs in-process or in a pool; no job starts after ``deadline``.

    ``enough`` (optional): the jobs are dispatched in chunks of :data:`IK_CHUNK`
    in their order, and no chunk starts once the finished ones reached
    ``enough`` grasps. ``give_up`` (optional, with ``enough``): nor once the
    last ``give_up`` jobs (in their order, every chunk so far finished) were
    all not reached. The chunks do not depend on ``workers``, so neither
    does the result.
    """
    results: dict[int, IKResult] = {}
    total = len(jobs)
    mesh = req.polyhedron.mesh
    size = total if enough is None else IK_CHUNK
    chunks = [jobs[i : i + size] for i in range(0, total, max(size, 1))]

    def done(k: int, packed: dict[str, Any]) -> None:
        results[k] = _unpack(packed)
        if req.progress is not None:
            req.progress(len(results), total)
        req.report("IK", len(results), total)

    def satisfied() -> bool:
        if enough is None:
            return False
        if sum(r.feasible for r in results.values()) >= enough:
            return True
        if give_up is None or len(results) < give_up:
            return False
        finished = [job[0] for job in jobs if job[0] in results]
        return not any(results[k].feasible for k in finished[-give_up:])

    # A handful of jobs (the fail-fast probe) costs less in-process than a pool's start.
    if req.workers <= 1 or total <= PROBE_CANDIDATES:
        _WORKER.update(hand=req.hand, mesh=mesh)
        try:
            for chunk in chunks:
                if satisfied():
                    break
                for job in chunk:
                    if time.perf_counter() >= deadline:
                        return results
                    done(*_solve_job(job))
        finally:
            _WORKER.clear()
        return results
    _warm(req.hand, mesh)
    methods = multiprocessing.get_all_start_methods()
    # Forking shares the already built hand models; elsewhere workers reload the hand.
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    hand_arg: Hand | str = req.hand if ctx.get_start_method() == "fork" else str(req.hand.source)
    with ProcessPoolExecutor(
        max_workers=min(req.workers, total),
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(hand_arg, np.asarray(mesh.vertices), np.asarray(mesh.faces)),
    ) as pool:
        for chunk in chunks:
            if satisfied() or time.perf_counter() >= deadline:
                break
            futures = [pool.submit(_solve_job, job) for job in chunk]
            for fut in as_completed(futures):
                if fut.cancelled():
                    continue
                done(*fut.result())
                if time.perf_counter() >= deadline:
                    for other in futures:
                        other.cancel()
    return results


def _warm(hand: Hand, mesh: trimesh.Trimesh) -> None:
    """Build the per-hand models once before forking, so workers inherit them."""
    from handgrasp.ik.collision import CollisionChecker
    from handgrasp.ik.pinocchio_backend import PinocchioHandModel

    pm = PinocchioHandModel.for_hand(hand)
    CollisionChecker.for_hand(hand, pm.model, mesh)


def solve_candidates(
    req: PlanRequest, cands: CandidateSet, gen: np.random.Generator
) -> tuple[list[tuple[np.ndarray, np.ndarray]], dict[int, IKResult]]:
    """The IK of every candidate: its four contacts and normals, and the results by index.

    With a hand configuration, each candidate's IK uses its finger
    assignment and starts from it with the free finger on the candidate's
    best workspace sample (fill-ins the free finger did not screen, except
    the first candidate, get :data:`FILL_IN_STARTS` starts instead of
    ``max_starts``: most of them fail, and a failure costs every start);
    otherwise the IK searches assignments from its warm starts. Results may
    miss candidates when the time budget ran out, and the candidates after
    the :data:`IK_CHUNK` chunk in which ``top`` grasps were reached are not
    verified (the ranking keeps ``top``).

    Fail fast: when a hand configuration's free finger touches none of the
    candidates (all are fill-ins), or there is no hand configuration (the
    geometric and given strategies), the first :data:`PROBE_CANDIDATES`
    (nearest the free finger; best §II-C score without one) are verified
    first, and the others only when one of those is reached.

    Fill-ins (:data:`PROBE_FILL_INS`): with screened candidates, those are
    verified first; when none of them is reached, the fill-ins (which the
    free finger did not screen, and which the IK reaches rarely) are probed
    the same way, the first :data:`PROBE_CANDIDATES` and the others only when
    one of those is reached.

    Giving up on fill-ins (:data:`FILL_IN_GIVE_UP`): after screened
    candidates, the fill-ins are verified in chunks until that many in a row
    were not reached.

    Near-duplicates (:data:`SKIP_NEAR_FAILED`): the candidates closer than
    :data:`~handgrasp.ranking.DUPLICATE_DISTANCE_M` to a distinct one (moved
    last by :func:`_spread`) are verified after all the distinct ones, and
    only those near a distinct candidate the hand reached: near a reached
    one they fill the ranking with its near-copies (cheap, most are reached);
    near candidates the hand does not reach, their IK mostly fails as theirs
    did, each failure costing every start. The price: a near-duplicate of an
    unreached candidate that the IK would have reached is not found.
    """
    regions = cands.regions
    seeds = gen.integers(2**63, size=len(cands.chosen))
    ik_options = {"max_assignments": req.max_assignments, "max_starts": req.max_starts}
    jobs = []
    fours = []
    for k, cand in enumerate(cands.chosen):
        pts4 = np.vstack([regions.contacts.points, cand.point])
        nrm4 = np.vstack([regions.contacts.normals, req.polyhedron.normals[cand.face]])
        fours.append((pts4, nrm4))
        options: dict[str, Any] = dict(ik_options)
        if cands.hint is not None and cands.free_finger is not None:
            screen, joints = cands.free_of.get(id(cand), (cands.free_finger, None))
            options["assignment"] = screen.hint.assignment
            if id(cand) not in cands.free_of and k > 0:
                # A fill-in the free finger did not screen: most fail, each failure
                # costing every start; one start (from the hand's configuration).
                options["max_starts"] = min(req.max_starts, FILL_IN_STARTS)
            if req.backend == "pinocchio":
                options["start"] = screen.start(pts4[3], nrm4[3], joints)
        lp = tuple(int(v) for v in cand.lp)
        jobs.append((k, pts4, nrm4, lp, int(seeds[k]), req.mu, req.backend, options))
    deadline = req.budget.deadline
    anchors = duplicate_anchors([c.point for c in cands.chosen])
    distinct = [job for job, near in zip(jobs, anchors, strict=True) if near is None]
    if cands.screened > 0 and PROBE_FILL_INS:
        # The screened candidates first; the fill-ins after them, probed first when
        # none of the screened ones was reached.
        def screened(job: tuple[Any, ...]) -> bool:
            return job[0] == 0 or id(cands.chosen[job[0]]) in cands.free_of

        fill = [job for job in distinct if not screened(job)]
        results = _run_jobs(req, [job for job in distinct if screened(job)], deadline, req.top)
        if fill and not any(r.feasible for r in results.values()):
            results.update(_run_jobs(req, fill[:PROBE_CANDIDATES], deadline))
            fill = fill[PROBE_CANDIDATES:] if any(r.feasible for r in results.values()) else []
        found = sum(r.feasible for r in results.values())
        if fill and found < req.top:
            # Some candidate was reached (screened, or a probed fill-in): the other
            # fill-ins until FILL_IN_GIVE_UP of them in a row are not reached.
            results.update(_run_jobs(req, fill, deadline, req.top - found, FILL_IN_GIVE_UP))
    elif cands.screened > 0 or len(jobs) <= PROBE_CANDIDATES:
        results = _run_jobs(req, distinct, deadline, req.top)
    else:
        # No candidate passed a free-finger screen (or there was no hand configuration
        # to screen with): probe the first candidates and verify the rest only when
        # the probe reaches one.
        results = _run_jobs(req, distinct[:PROBE_CANDIDATES], deadline)
        if any(r.feasible for r in results.values()):
            found = sum(r.feasible for r in results.values())
            rest = distinct[PROBE_CANDIDATES:]
            results.update(_run_jobs(req, rest, deadline, req.top - found))
    # Near-duplicates (moved last, :func:`_spread`): only those near a reached candidate
    # (SKIP_NEAR_FAILED).
    found = sum(r.feasible for r in results.values())
    near_reached = [
        job
        for job, near in zip(jobs, anchors, strict=True)
        if near is not None
        and (not SKIP_NEAR_FAILED or any(results[a].feasible for a in near if a in results))
    ]
    if near_reached and found < req.top:
        results.update(_run_jobs(req, near_reached, deadline, req.top - found))
    return fours, results


def duplicate_anchors(points: Sequence[np.ndarray]) -> list[tuple[int, ...] | None]:
    """Per candidate point, None when it is distinct, else the distinct ones it is near.

    Walks the points in order as :func:`_spread` does: a point closer than
    :data:`~handgrasp.ranking.DUPLICATE_DISTANCE_M` to an earlier distinct point
    is a near-duplicate, and its entry lists (the indices of) every distinct point
    that near it, earlier or later in the list.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    kept: list[int] = []
    for k in range(len(pts)):
        if not kept or float(np.linalg.norm(pts[kept] - pts[k], axis=1).min()) >= (
            DUPLICATE_DISTANCE_M
        ):
            kept.append(k)
    out: list[tuple[int, ...] | None] = [None] * len(pts)
    if not kept:
        return out
    ref = pts[kept]
    distinct = set(kept)
    for k in range(len(pts)):
        if k in distinct:
            continue
        gap = np.linalg.norm(ref - pts[k], axis=1)
        out[k] = tuple(kept[i] for i in np.flatnonzero(gap < DUPLICATE_DISTANCE_M))
    return out


def _grasps_of(
    req: PlanRequest,
    cands: CandidateSet,
    fours: list[tuple[np.ndarray, np.ndarray]],
    results: dict[int, IKResult],
) -> tuple[RankedGrasp, ...]:
    """Exact lift sets of the solved candidates, then :func:`~handgrasp.ranking.order_grasps`
    (the epsilons are added to the plan returned: :func:`_with_epsilons`)."""
    solved = sorted(results)
    if not solved:
        return ()
    props = proposition1_batch(
        np.array([fours[k][0] for k in solved]), np.array([fours[k][1] for k in solved]), req.mu
    )
    grasps = []
    for k, prop in zip(solved, props, strict=True):
        pts4, nrm4 = fours[k]
        margins = tuple(float(r.margin) for r in prop.subset_results)
        grasps.append(
            RankedGrasp.unranked(
                k, pts4, nrm4, prop.liftable, margins, results[k], cands.chosen[k].score, req.mu
            )
        )
    return order_grasps(grasps, req.top, faces=[c.face for c in cands.chosen])


def _with_epsilons(req: PlanRequest, plan_: Plan, timings: dict[str, float]) -> Plan:
    """``plan_`` with its grasps' epsilons (computed once, for the plan returned)."""
    if all("epsilon" in g.quality for g in plan_.grasps):
        return plan_
    t0 = time.perf_counter()
    centre = np.asarray(req.polyhedron.mesh.center_mass, dtype=float)
    length = torque_length(req.polyhedron.mesh.vertices, centre)
    grasps = with_epsilons(plan_.grasps, req.mu, centre, length)
    timings["ranking"] = timings.get("ranking", 0.0) + time.perf_counter() - t0
    return replace(plan_, grasps=grasps, timings=dict(timings))


# --------------------------------------------------------------------------- #
# Composition for a stream of initial grasps.
# --------------------------------------------------------------------------- #


def plan_initials(
    req: PlanRequest,
    initials: Iterable[InitialGrasp],
    gen: np.random.Generator,
    stats: dict[str, int] | None = None,
) -> Plan:
    """Regions -> screen -> IK -> rank for the first initial grasp with candidates.

    Held initial grasps are compared by their screened candidates instead:
    the one with the most is kept, and the search stops at one with at least
    a quarter of ``top`` screened. Only the kept one gets the fill-in
    candidates (:func:`fill_candidates`), and the others only when the
    fill-ins could change their count (:attr:`ScreenedSet.exact`), so the
    choice is the same as with every grasp filled. Stops early when the time
    budget is spent.
    ``stats`` (optional) receives ``screened``: the candidates of the chosen
    grasp that passed the free-finger screen, and ``verified``: those solved.

    The epsilons are computed for the grasps returned only.
    """
    got = _plan_initials(req, initials, gen, stats)
    return _with_epsilons(req, got, dict(got.timings))


def _screened(
    req: PlanRequest,
    initial: InitialGrasp,
    gen: np.random.Generator,
    timings: dict[str, float],
    n: int | None = None,
) -> ScreenedSet:
    """The regions of an initial grasp and their free-finger screen, timed into
    ``timings`` (``regions``, ``selection``); ``n`` numbers the progress reports."""
    t1 = time.perf_counter()
    if n is not None:
        req.report("regions", n, 0)
    found = regions_of(req, initial)
    t2 = time.perf_counter()
    timings["regions"] += t2 - t1
    if n is not None:
        req.report("screen", n, 0)
    part = screen_candidates(req, found, initial, gen)
    timings["selection"] += time.perf_counter() - t2
    return part


def _plan_initials(
    req: PlanRequest,
    initials: Iterable[InitialGrasp],
    gen: np.random.Generator,
    stats: dict[str, int] | None = None,
    extra: int = 0,
) -> Plan:
    """:func:`plan_initials` without the epsilons (left for the plan returned)."""
    timings: dict[str, float] = {"regions": 0.0, "selection": 0.0}
    picked: CandidateSet | None = None
    last: CandidateSet | None = None
    # Held initial grasps: screened, and filled when that was needed to compare them.
    held: list[tuple[ScreenedSet, CandidateSet | None]] = []

    def screened_of(i: int) -> int:
        part, filled = held[i]
        return part.screened if filled is None else filled.screened

    skipped = 0  # held grasps past initial_tries not screened (HELD_MORE_TEST)
    spent = False
    stream = iter(initials)
    for n, initial in enumerate(stream, start=1):
        t1 = time.perf_counter()
        if (
            extra
            and initial.held
            and HELD_MORE_TEST
            and len(held) + skipped >= req.initial_tries
            and not free_finger_touches(req, initial)
        ):
            # HELD_MORE_TEST: a held grasp past ``initial_tries`` whose free finger
            # touches no point of a surface sample gets no regions.
            skipped += 1
            timings["selection"] += time.perf_counter() - t1
            continue
        part = _screened(req, initial, gen, timings, n)
        t2 = time.perf_counter()
        if not initial.held:
            last = fill_candidates(req, part)
            timings["selection"] += time.perf_counter() - t2
            if last.chosen:
                picked = last
                break
            continue
        # The fill-in is needed now only when it may change the screened count.
        filled = None if part.exact or not part.regions.regions else fill_candidates(req, part)
        timings["selection"] += time.perf_counter() - t2
        held.append((part, filled))
        if part.regions.regions and screened_of(len(held) - 1) >= max(1, req.top // 4):
            break
        if req.budget.spent():
            spent = True
            break
        if len(held) + skipped >= req.initial_tries and (
            extra == 0 or any(screened_of(i) > 0 for i in range(len(held)))
        ):
            # HELD_MORE: past ``initial_tries`` only while no held grasp screened one
            # (the pass's generator stops at ``initial_tries + extra`` held grasps).
            break
    later: list[int] = []  # held grasps to verify after the kept one, best first
    if held and picked is None:
        # Fill only the held grasp kept: most screened first (the first of equals);
        # the next one only when every candidate of the first is too near a contact.
        t2 = time.perf_counter()
        order = sorted(range(len(held)), key=lambda i: (-screened_of(i), i))
        usable = [i for i in order if held[i][0].regions.regions] or [len(held) - 1]
        for k, i in enumerate(usable):
            part, filled = held[i]
            last = filled if filled is not None else fill_candidates(req, part)
            if last.chosen:
                picked = last
                later = [j for j in usable[k + 1 :] if screened_of(j) > 0][:NEXT_HELD]
                break
        timings["selection"] += time.perf_counter() - t2
    state = picked if picked is not None else last
    poly, hand, mu, backend = req.polyhedron, req.hand, req.mu, req.backend
    if state is None:
        note = (
            "no three-contact force-closure grasp with contacts between "
            f"{req.spacing * 1e3:.0f} mm and {DEFAULT_SPAN_M * 1e3:.0f} mm apart was found on "
            "the object; the hand cannot grasp it with fingertips (try --scale)"
        )
        return Plan(poly, hand, mu, None, (), (), backend, note, timings)
    if not state.chosen:
        why = (
            "the initial grasp has no fourth-finger region (no face admits a P4 with a "
            "lift promise)"
            if not state.regions.regions
            else f"every fourth-finger candidate lies within {req.spacing * 1e3:.0f} mm of an "
            "initial contact, closer than two fingertips can touch"
        )
        return Plan(poly, hand, mu, state.regions, (), (), backend, why, timings)
    if spent and picked is None:
        return Plan(poly, hand, mu, state.regions, (), (), backend, "", timings)
    best = _verified(req, state, gen, timings, stats)
    for i in later:
        # The kept grasp reached few: the next held grasps of this pass, already held
        # and screened, may reach more (their IK is the only new cost).
        if _enough(req, best.feasible) or req.budget.spent():
            break
        part, filled = held[i]
        t2 = time.perf_counter()
        other = filled if filled is not None else fill_candidates(req, part)
        timings["selection"] += time.perf_counter() - t2
        if not other.chosen:
            continue
        more: dict[str, int] = {}
        tried = _verified(req, other, gen, timings, more)
        if (len(tried.feasible), distinct_reached(tried.feasible)) > (
            len(best.feasible),
            distinct_reached(best.feasible),
        ):
            best = tried
            if stats is not None:
                stats.update(more)
    if extra and held and not _enough(req, best.feasible):
        # HELD_MORE: still few reached; the pass's next held grasps (its generator stops
        # at ``initial_tries + extra``) are verified when their free finger screens some.
        for initial in stream:
            if req.budget.spent():
                break
            if HELD_MORE_TEST and not free_finger_touches(req, initial):
                skipped += 1
                continue
            part = _screened(req, initial, gen, timings)
            t2 = time.perf_counter()
            extended = fill_candidates(req, part) if part.screened else None
            timings["selection"] += time.perf_counter() - t2
            if extended is None or not extended.screened or not extended.chosen:
                continue
            more = {}
            tried = _verified(req, extended, gen, timings, more)
            if _pass_key(req, tried) > _pass_key(req, best):
                best = tried
                if stats is not None:
                    stats.update(more)
            if _enough(req, best.feasible):
                break
    if stats is not None and skipped:
        stats["touch_skipped"] = skipped
    return best


def _enough(req: PlanRequest, reached: Sequence[RankedGrasp]) -> bool:
    """Whether ``reached`` is enough to stop looking: half of ``top``, or enough distinct."""
    return 2 * len(reached) >= req.top or distinct_reached(reached) >= min(ENOUGH_DISTINCT, req.top)


def _verified(
    req: PlanRequest,
    state: CandidateSet,
    gen: np.random.Generator,
    timings: dict[str, float],
    stats: dict[str, int] | None,
) -> Plan:
    """IK -> rank for the candidates of one initial grasp (``timings`` summed in place)."""
    poly, hand, mu, backend = req.polyhedron, req.hand, req.mu, req.backend
    t3 = time.perf_counter()
    fours, results = solve_candidates(req, state, gen)
    if stats is not None:
        stats["screened"] = state.screened
        stats["verified"] = len(results)
        stats["candidates"] = len(state.chosen)
    timings["ik"] = timings.get("ik", 0.0) + time.perf_counter() - t3
    t4 = time.perf_counter()
    ranked = _grasps_of(req, state, fours, results)
    timings["ranking"] = timings.get("ranking", 0.0) + time.perf_counter() - t4
    note = ""
    if not any(g.feasible for g in ranked):
        reasons = sorted({r.split(":")[0] for g in ranked for r in g.ik.reasons})
        unverified = len(state.chosen) - len(results)
        anchors = duplicate_anchors([c.point for c in state.chosen])
        near = sum(1 for k, a in enumerate(anchors) if a is not None and k not in results)
        why = f"none of the first {len(results)} was reached"
        if near:
            why += (
                f"; {near} of them lie within {DUPLICATE_DISTANCE_M * 1e3:g} mm of a candidate "
                "the hand does not reach, and such near-duplicates are verified only near "
                "reached ones"
            )
        rest = (
            f", the other {unverified} were not verified ({why})"
            if unverified > 0 and not req.budget.spent()
            else ""
        )
        note = (
            f"the hand reaches none of the {len(ranked)} candidates "
            f"(IK failures: {', '.join(reasons) or 'unknown'}){rest}; the object may be too "
            "small or too large for the hand (try --scale)"
        )
    return Plan(poly, hand, mu, state.regions, state.chosen, ranked, backend, note, timings)


# --------------------------------------------------------------------------- #
# Strategies: the fallback order as data.
# --------------------------------------------------------------------------- #


@dataclass
class SearchState:
    """What the strategies of one :func:`plan` call share (mutable, per call)."""

    #: Geometric initial grasps (``handgrasp.initial.InitialGrasp``: points and faces).
    triples: list[Any] = field(default_factory=list)
    #: Initial grasps the hand held with thumb and two fingers.
    held: int = 0
    #: Summed wall time per stage [s].
    timings: dict[str, float] = field(default_factory=dict)
    #: Per strategy that ran without reaching a grasp, why (in order).
    notes: list[str] = field(default_factory=list)
    #: The held stage skipped its wide-span pass (the object is no wider than the
    #: default span and the first pass tried its whole pool).
    span_skipped: bool = False
    #: Triples of the held stage not held: a contact leaves a fingertip no room
    #: (:data:`TIP_ROOM`).
    no_room: int = 0
    #: Triples of the held stage not held: their finger contacts' normals lie more than
    #: :data:`FINGER_ANGLE_DEG` apart (:data:`FINGER_ANGLE_TEST`).
    wide_fingers: int = 0
    #: Triples the held stage tried (held, failed to hold, or not held for want of room
    #: or for their fingers' normals).
    hold_tried: int = 0
    #: Held grasps past ``initial_tries`` given no regions: their free finger touches
    #: no point of the surface sample (:data:`HELD_MORE_TEST`).
    touch_skipped: int = 0
    #: Grasps held past ``initial_tries`` in a pass (:data:`HELD_MORE`).
    held_more: int = 0

    def add(self, timings: Mapping[str, float]) -> None:
        for k, v in timings.items():
            self.timings[k] = self.timings.get(k, 0.0) + v


@dataclass(frozen=True)
class Strategy:
    """One way of choosing initial grasps, tried in the order of its tuple.

    ``run`` returns a plan (or None when it had nothing to plan from);
    ``enabled`` says whether it runs at all, given the request and what
    the earlier strategies found; ``result`` marks the plan returned when no
    strategy reaches a grasp (the first such plan); ``triples``: it needs the
    geometric initial triples (found once, before the first that does).
    """

    name: str
    run: Callable[[PlanRequest, SearchState, np.random.Generator], Plan | None]
    enabled: Callable[[PlanRequest, SearchState], bool]
    result: bool = True
    triples: bool = False


def _attempt(
    req: PlanRequest,
    state: SearchState,
    gen: np.random.Generator,
    initials: Iterable[InitialGrasp],
    t_initial: float,
    stats: dict[str, int] | None = None,
    extra: int = 0,
) -> Plan:
    plan_ = _plan_initials(req, initials, gen, stats, extra)
    state.add({"initial": t_initial, **plan_.timings})
    return plan_


def _held_given(req: PlanRequest, state: SearchState, gen: np.random.Generator) -> Plan | None:
    assert req.contacts is not None  # enabled only with contacts
    t0 = time.perf_counter()
    req.report("holds", 0, 1)
    held = held_grasp(req, req.contacts, gen, faces=req.contact_faces)
    if held is None:
        state.add({"initial": time.perf_counter() - t0})
        return None
    state.held += 1
    return _attempt(req, state, gen, [held], time.perf_counter() - t0)


def _given(req: PlanRequest, state: SearchState, gen: np.random.Generator) -> Plan | None:
    assert req.contacts is not None
    return _attempt(req, state, gen, [InitialGrasp(req.contacts, faces=req.contact_faces)], 0.0)


def _triples(req: PlanRequest, state: SearchState, gen: np.random.Generator) -> None:
    if not state.triples:
        t0 = time.perf_counter()
        req.report("initial", 0, 1)
        state.triples = initial_triples(req, gen)
        state.add({"initial": time.perf_counter() - t0})


def object_diameter(polyhedron: Polyhedron) -> float:
    """Largest distance [m] between two points of the object (its hull's vertices).

    Exact (:func:`handgrasp._widths.diameter`), with memory bounded on meshes
    of tens of thousands of hull vertices.
    """
    from handgrasp._widths import diameter

    return diameter(polyhedron.mesh.convex_hull.vertices)


def _held_auto(req: PlanRequest, state: SearchState, gen: np.random.Generator) -> Plan | None:
    """Triples the hand holds, at the default span, then the wide one when few are reached.

    Fail fast: the wide span admits more triples only on an object whose
    diameter (:func:`object_diameter`) exceeds the default span. On a smaller
    object both spans keep the same triples, so the second pass is only a new
    sample of the same distribution; it is skipped when the first pass tried
    every triple of its pool (the hand held at most ``initial_tries`` of its
    ``TRIPLE_POOL``: it holds few triples of that distribution, and a second
    sample would cost as much to end the same way, e.g. on pentakis60 x1.5).
    "Few reached" means fewer than ``top / 2`` reached grasps *and* fewer than
    :data:`ENOUGH_DISTINCT` distinct ones: a first pass with that many distinct
    reached grasps is kept as it is (the wide pass would cost as much again for
    more near-copies, e.g. on the scan-like mesh). Of the two passes, the plan
    kept is the one with more distinct reached grasps, counted up to
    :data:`ENOUGH_DISTINCT`, then more reached grasps (:func:`_pass_key`).
    """
    best: Plan | None = None
    stats: dict[str, int] = {}
    hold_time = 0.0

    def held_grasps(pool: list[Any], start: list[int]) -> Iterator[InitialGrasp]:
        # Lazily: a first held grasp whose candidates fill the list costs no more holds.
        # ``start[0]``: the next untried triple of ``pool`` (advanced as triples are tried).
        nonlocal hold_time
        count = 0
        first = start[0]
        room: np.ndarray | None = None  # TIP_ROOM of pool[first:], on first use
        fingers: np.ndarray | None = None  # FINGER_ANGLE_TEST of pool[first:], on first use
        while start[0] < len(pool):
            if req.budget.spent():
                return
            triple = pool[start[0]]
            start[0] += 1
            req.report("holds", start[0], len(pool))
            t = time.perf_counter()
            state.hold_tried += 1
            if TIP_ROOM:
                if room is None:
                    room = pool_room(req, pool[first:])
                if not room[start[0] - 1 - first]:
                    state.no_room += 1
                    hold_time += time.perf_counter() - t
                    continue
            if FINGER_ANGLE_TEST:
                if fingers is None:
                    fingers = pool_fingers(pool[first:])
                if not fingers[start[0] - 1 - first]:
                    state.wide_fingers += 1
                    hold_time += time.perf_counter() - t
                    continue
            held = held_grasp(req, triple, gen)
            hold_time += time.perf_counter() - t
            if held is not None:
                state.held += 1
                count += 1
                state.held_more += count > req.initial_tries
                yield held
                if count >= req.initial_tries + HELD_MORE:
                    return

    diameter = object_diameter(req.polyhedron)
    same_triples = diameter <= DEFAULT_SPAN_M
    cursor = [0]
    for span in (DEFAULT_SPAN_M, WIDE_SPAN_M):
        if req.budget.spent():
            break
        t0 = time.perf_counter()
        if span == DEFAULT_SPAN_M:
            pool = state.triples
        elif same_triples and cursor[0] >= len(state.triples):
            state.span_skipped = True
            break
        else:
            pool, cursor = initial_triples(req, gen, span), [0]
        hold_time = 0.0
        got: dict[str, int] = {}
        held_plan = _attempt(
            req, state, gen, held_grasps(pool, cursor), time.perf_counter() - t0, got, HELD_MORE
        )
        state.touch_skipped += got.get("touch_skipped", 0)
        state.add({"initial": hold_time})
        if held_plan.regions is not None and (
            best is None or _pass_key(req, held_plan) > _pass_key(req, best)
        ):
            best, stats = held_plan, got
        if best is not None and _enough(req, best.feasible):
            break
    if best is not None and not best.feasible:
        note = _held_note(state.held, best, stats)
        if state.held_more:
            note += (
                f"; {state.held_more} of them were held past the {req.initial_tries} of a pass "
                f"(up to {HELD_MORE} more while none screened a candidate or few were "
                "reached: HELD_MORE)"
            )
            if state.touch_skipped:
                note += (
                    f", {state.touch_skipped} of them not screened: their free finger touches "
                    f"none of {TOUCH_SAMPLES} surface points (HELD_MORE_TEST)"
                )
        if state.span_skipped:
            note += (
                f"; no wide-span search: the object is {diameter * 1e3:.0f} mm across, within "
                f"the default {DEFAULT_SPAN_M * 1e3:.0f} mm span, so a wider span admits no "
                f"other triples, and the hand held only {state.held} of the "
                f"{len(state.triples)} sampled"
            )
        state.notes.append(note)
    if state.no_room and (best is None or not best.feasible):
        state.notes.append(_no_room_note(req, state))
    if state.wide_fingers and (best is None or not best.feasible):
        state.notes.append(
            f"{state.wide_fingers} of the {state.hold_tried} initial grasps tried were not "
            "held: the normals at their two finger contacts lie more than "
            f"{FINGER_ANGLE_DEG:g} deg apart, which the side-by-side fingers rarely hold "
            "(FINGER_ANGLE_TEST)"
        )
    return best


def _no_room_note(req: PlanRequest, state: SearchState) -> str:
    """Why some triples of the held stage were not held (:data:`TIP_ROOM`)."""
    r = min(f.tip_radius for f in req.hand.fingers)
    head = (
        f"the hand holds none of the {state.hold_tried} initial grasps tried with thumb and "
        "two fingers; "
        if state.held == 0
        else ""
    )
    return head + (
        f"{state.no_room} of the {state.hold_tried} initial grasps tried were not held: one of "
        f"their contacts leaves a {r * 1e3:g} mm fingertip no room (the sphere would enter "
        "the object deeper than the IK accepts, e.g. in a crease between convex parts; "
        "TIP_ROOM)"
    )


def _pass_key(req: PlanRequest, plan_: Plan) -> tuple[int, int]:
    """How the held passes are compared: distinct reached grasps up to
    :data:`ENOUGH_DISTINCT` first (alternatives are the aim), then reached grasps."""
    reached = plan_.feasible
    return min(distinct_reached(reached), ENOUGH_DISTINCT, req.top), len(reached)


def _held_note(held: int, best: Plan, stats: Mapping[str, int]) -> str:
    """Why the held grasps gave no reached grasp."""
    reasons = sorted({r.split(":")[0] for g in best.grasps for r in g.ik.reasons})
    failures = f" (IK failures: {', '.join(reasons)})" if reasons else ""
    head = f"the hand holds {held} of the initial grasps with thumb and two fingers, but "
    if best.regions is None or not best.candidates:
        return head + (best.note or "they give no fourth-finger candidate")
    screened, verified = stats.get("screened", 0), stats.get("verified", 0)
    total = stats.get("candidates", len(best.candidates))
    if screened == 0:
        rest = f"; the other {total - verified} were not verified" if verified < total else ""
        return head + (
            "its free finger touches none of their fourth-finger region points from any "
            "palm pose tried (settling it on a region point stops when it does not settle "
            f"on the first spot: SETTLE_GIVE_UP), and the IK reaches none of the {verified} "
            f"candidates nearest to it{failures}{rest}"
        )
    rest = (
        f"; the other {total - verified} were not verified (fill-ins are probed when no "
        f"screened candidate is reached: the first {PROBE_CANDIDATES}, the rest only when one "
        "is reached; near-duplicates only near reached candidates)"
        if verified < total
        else ""
    )
    return head + (
        f"the IK reaches none of the {verified} candidates ({screened} of them within the "
        f"free finger's sampled reach){failures}{rest}"
    )


def _geometric(req: PlanRequest, state: SearchState, gen: np.random.Generator) -> Plan | None:
    plain = _attempt(
        req,
        state,
        gen,
        [
            InitialGrasp(t.points, faces=tuple(int(f) for f in t.faces))
            for t in state.triples[: req.initial_tries]
        ],
        0.0,
    )
    if not plain.feasible:
        state.notes.append(plain.note)
    return plain


def _hand_first(req: PlanRequest, state: SearchState, gen: np.random.Generator) -> Plan | None:
    t0 = time.perf_counter()
    tally: dict[str, int] = {}
    found = sample_hand_grasps(
        req.polyhedron,
        req.mu,
        req.hand,
        gen,
        count=req.initial_tries,
        deadline=req.budget.deadline,
        progress=(lambda done, total: req.report("hand-first", done, total)),
        give_up=HAND_FIRST_GIVE_UP,
        more=HAND_FIRST_MORE,
        tally=tally,
    )
    t_initial = time.perf_counter() - t0
    for hand_initial in found:
        if req.budget.spent():
            break
        alt = _attempt(
            req,
            state,
            gen,
            [InitialGrasp(hand_initial.contacts, (hand_initial,), faces=hand_initial.faces)],
            t_initial,
        )
        t_initial = 0.0
        if alt.feasible:
            return alt
    state.add({"initial": t_initial})
    state.notes.append(
        f"the hand-first search tried {len(found)} initial grasps from configurations the "
        "hand reaches"
        + (
            f" (it stops when the {HAND_FIRST_MORE} placements after its last find give no "
            "other: HAND_FIRST_MORE)"
            if HAND_FIRST_MORE is not None and len(found) < req.initial_tries
            else ""
        )
        + ", and the hand reaches no candidate of those either"
        if found
        else "the hand-first search found no four-finger configuration touching the object "
        f"(it gives up when the {HAND_FIRST_GIVE_UP} best-fitting palm placements give none)"
    )
    if tally.get("screened") and len(found) < req.initial_tries:
        state.notes[-1] += (
            f"; {tally['screened']} of the {tally['tried']} palm placements it tried were not "
            "slid onto the surface: the fingertips' first contacts held no triple in force "
            f"closure even with {_hand_grasps.SLIDE_SCREEN_MU:g} x the friction (SLIDE_SCREEN)"
        )
    return None


def _none_held(req: PlanRequest, state: SearchState) -> bool:
    return state.held == 0


#: Strategies when the caller gives the initial grasp, in order.
GIVEN_STRATEGIES: tuple[Strategy, ...] = (
    Strategy("held", _held_given, lambda req, _s: req.hold_initial, result=False),
    Strategy("given", _given, lambda _r, _s: True),
)
#: Strategies when the initial grasp is searched, in order (see the module docstring).
AUTO_STRATEGIES: tuple[Strategy, ...] = (
    Strategy("held", _held_auto, lambda req, _s: req.hold_initial, triples=True),
    Strategy("geometric", _geometric, _none_held, triples=True),
    Strategy("hand-first", _hand_first, lambda req, s: req.hand_first and _none_held(req, s),
             result=False),
)  # fmt: skip


def run_strategies(
    req: PlanRequest, strategies: tuple[Strategy, ...], gen: np.random.Generator
) -> Plan:
    """Run ``strategies`` in order; the first plan with a reached grasp wins.

    When none reaches one, the first plan of a ``result`` strategy is
    returned (an empty plan when there is none) with a note joining why each
    strategy failed, and why later ones did not run.
    """
    state = SearchState()
    fallback: Plan | None = None
    skipped: list[str] = []
    stopped = ""
    for strategy in strategies:
        if req.budget.spent():
            stopped = strategy.name
            break
        if strategy.triples:
            _triples(req, state, gen)
        if not strategy.enabled(req, state):
            skipped.append(strategy.name)
            continue
        got = strategy.run(req, state, gen)
        if got is None:
            continue
        if got.feasible:
            got = _with_epsilons(req, got, state.timings)
            return replace(got, timings=dict(state.timings), initial_source=strategy.name)
        if strategy.result and fallback is None:
            fallback = replace(got, initial_source=strategy.name)
    notes = [n for n in state.notes if n]
    if state.held and any(s in skipped for s in ("geometric", "hand-first")):
        notes.append(
            "the geometric and hand-first searches, meant for objects whose initial grasps "
            "the hand cannot hold, were not run; the object is likely too small or too large "
            "for the hand's fingertips (try --scale)"
        )
    if stopped or req.budget.spent():
        notes.append(
            f"the time budget of {req.budget.limit:g} s ran out"
            + (f" before the {stopped} search" if stopped else "")
        )
    if fallback is None:
        fallback = Plan(
            req.polyhedron, req.hand, req.mu, None, (), (), req.backend, "", {}, "",
        )  # fmt: skip
        if not notes:
            notes.append(
                "no three-contact force-closure grasp with contacts between "
                f"{req.spacing * 1e3:.0f} mm and {DEFAULT_SPAN_M * 1e3:.0f} mm apart was found "
                "on the object; the hand cannot grasp it with fingertips (try --scale)"
            )
    note = "; ".join(dict.fromkeys(notes)) or fallback.note
    fallback = _with_epsilons(req, fallback, state.timings)
    return replace(fallback, timings=dict(state.timings), note=note)


# --------------------------------------------------------------------------- #
# plan().
# --------------------------------------------------------------------------- #


def plan(
    polyhedron: Polyhedron,
    hand: Hand | str,
    mu: float,
    contacts: npt.ArrayLike | None = None,
    *,
    top: int = DEFAULT_TOP,
    rng: np.random.Generator | None = None,
    backend: str = "pinocchio",
    workers: int | None = None,
    initial_tries: int = 3,
    max_assignments: int | None = 2,
    max_starts: int = 4,
    progress: Callable[[int, int], None] | None = None,
    hand_first: bool = True,
    hold_initial: bool = True,
    time_budget: float | None = None,
    stage_progress: StageProgress | None = None,
) -> Plan:
    """Ranked four-finger gaiting grasps of ``polyhedron`` that ``hand`` reaches.

    Parameters
    ----------
    polyhedron : Polyhedron
        The object [m].
    hand : Hand or str
        A hand model, or a name / ``hand.toml`` path for :func:`load_hand`.
    mu : float
        Coulomb friction coefficient (cone half-angle atan(mu)).
    contacts : array-like, shape (3, 3), optional
        The initial three-contact FCG [m]; held by the hand first when it can
        (its configuration then screens and starts the candidates). Default:
        found by :func:`find_hand_initial_grasps`; of its first
        ``TRIPLE_POOL`` grasps, up to ``initial_tries`` that the hand holds are
        planned until one gives a grasp the hand reaches.
    top : int
        Length of the ranking (the number of P4 candidates verified by IK, plus one
        per unscreened candidate among them); shorter when candidates are left
        unverified (:data:`PROBE_CANDIDATES`, :data:`SKIP_NEAR_FAILED`).
    rng : numpy.random.Generator, optional
        Randomness (initial grasp search, P4 sampling, per-candidate IK seeds);
        default ``np.random.default_rng(0)``.
    backend : {"pinocchio", "mink"}
        IK backend.
    workers : int, optional
        Processes for the IK (default :func:`default_workers`; 1 runs in-process).
        The result does not depend on it.
    initial_tries : int
        Held initial grasps planned (and geometric ones without a hold) when
        ``contacts`` is None.
    max_assignments, max_starts : int
        Finger assignments tried per candidate and IK starts per assignment.
    progress : callable, optional
        ``progress(done, total)`` after each candidate's IK.
    hand_first : bool
        Allow the hand-first search (:func:`sample_hand_grasps`) when the
        hand holds none of the geometric initial grasps and reaches none of
        the grasps built on them without a hold.
    hold_initial : bool
        Hold the initial grasps with thumb and two fingers first (False: the
        baseline pipeline, geometric initial grasps used as they are).
    time_budget : float, optional
        Seconds for the whole search; no new stage, strategy or IK job starts
        once they are spent, and the note says so. Default: unbounded.
    stage_progress : callable, optional
        ``stage_progress(stage, done, total)`` as stages advance (``total``
        0 when unknown); stages: initial, holds, regions, screen, IK, hand-first.

    Returns
    -------
    Plan
        Feasible grasps first (see :mod:`handgrasp.ranking` for the order).
        An empty ranking, or one without feasible grasps, is a normal result;
        :attr:`Plan.note` says why.

    Raises
    ------
    NotForceClosureError
        The given initial grasp is not force closure.
    UnknownHandError, HandFileError
        ``hand`` names no loadable hand.
    InvalidArgumentError, InvalidFrictionError, ShapeError, ContactOffSurfaceError
        Bad input.
    """
    req = validate_request(
        polyhedron,
        hand,
        mu,
        contacts,
        top=top,
        backend=backend,
        workers=workers,
        initial_tries=initial_tries,
        max_assignments=max_assignments,
        max_starts=max_starts,
        hand_first=hand_first,
        hold_initial=hold_initial,
        time_budget=time_budget,
        progress=progress,
        stage_progress=stage_progress,
    )
    gen = np.random.default_rng(0) if rng is None else rng
    hopeless = reach_test(req)
    if hopeless:
        return Plan(
            req.polyhedron, req.hand, req.mu, None, (), (), req.backend, hopeless,
            {"initial": time.perf_counter() - req.budget.start},
        )  # fmt: skip
    strategies = GIVEN_STRATEGIES if req.contacts is not None else AUTO_STRATEGIES
    return run_strategies(req, strategies, gen)
