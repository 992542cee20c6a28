"""Ranking four-finger gaiting grasps by what a hand can reach.

The pipeline of :func:`plan` is

1. the initial three-contact FCG: given, or found with the hand in mind
   (:func:`find_hand_initial_grasps`: pairwise contact distances between the
   hand's finger spacing and its span, a thumb opposing two side-by-side
   fingers, then the largest friction-angle margin);
2. the hand holds it with the thumb and two fingers
   (:func:`hold_initial_grasp`: a three-finger IK, the fourth finger free),
   one configuration per finger pair that does; geometric grasps no pair
   holds are skipped (when none is held, the grasp is planned without a
   hand configuration, and when the hand then reaches nothing, initial
   grasps are taken hand-first from four-finger configurations,
   :func:`sample_hand_grasps`);
3. the fourth-finger regions (:func:`~handgrasp.regions.contact_regions`);
4. P4 candidates (:func:`~handgrasp.selection.select_candidates`): region
   points that the free finger touches with the palm where a holding
   configuration put it (the sampled finger workspace of
   :class:`~handgrasp.ik.finger_table.FingerTable`, pad inside the friction
   cone, links clear of the other fingers and of the object), more
   palm poses coming from settling the free finger on region points
   (four-finger IK); then, to fill the list, the other candidates nearest to
   the free finger. All are at least the finger spacing from the initial
   contacts;
5. per candidate, the precision-grasp IK with the holding configuration's
   finger assignment, started from it with the free finger on its best
   workspace sample (:func:`~handgrasp.ik.solve_grasp_ik`), with hand-object
   collision against the object mesh;
6. per candidate, the exact lift set of the four contacts
   (:func:`~handgrasp.closure.proposition1_batch`): contact ``l`` (0..3) may
   be lifted iff the other three are force closure.

Candidates that did not pass the screen miss more often, so for each of them
among the first ``top`` one more candidate is verified; the ranking keeps
the best ``top``.

Order. Grasps the hand reaches come first; then gaiting grasps (at least three
liftable contacts) before the others; then by decreasing ``quality`` (below),
then by candidate index (a stable, worker-independent tie break). Infeasible
grasps are ordered by :meth:`~handgrasp.ik.IKResult.badness` after that. The
quality, in [0, 1], is a weighted mean of normalised margins::

    quality = 0.35 fc + 0.25 score + 0.2 pad + 0.1 clearance + 0.1 joints
    fc        = clip(worst FC margin over the lift subsets / alpha, 0, 1)
    score     = the paper's §II-C selection score (in (0, 1])
    pad       = clip((alpha - largest pad angle) / alpha, 0, 1)
    clearance = clip(1 + hand-object distance / 1 mm, 0, 1)   (1 without a mesh)
    joints    = clip(joint-limit margin / 0.2 rad, 0, 1)

with ``alpha = atan(mu)``. The force-closure margin gets the largest weight
because it is what finger gaiting relies on; the IK terms separate grasps
that are equally good on the object.

Parallelism. The IK of the candidates runs in a process pool of ``workers``
processes (``workers=1`` runs in-process). Each candidate has its own seed,
derived from the caller's generator once, before any work is dispatched, and
the final sort is total, so the result does not depend on ``workers``.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, fields, replace
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
import trimesh

from handgrasp._validate import as_mu
from handgrasp.closure import proposition1_batch
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.hand_grasps import (
    DEFAULT_SPAN_M,
    TRIPLE_POOL,
    WIDE_SPAN_M,
    HandInitial,
    find_hand_initial_grasps,
    finger_spacing,
    hold_initial_grasp,
    reach_initial_grasp,
    sample_hand_grasps,
)
from handgrasp.hands import Hand, load_hand
from handgrasp.ik.result import IKResult
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import RegionSet, contact_regions
from handgrasp.screening import FreeFingerScreen, far_from, screened_candidates
from handgrasp.selection import Candidate, select_candidates

__all__ = [
    "DEFAULT_TOP",
    "HandInitial",
    "Plan",
    "RankedGrasp",
    "find_hand_initial_grasps",
    "grasp_quality",
    "hold_initial_grasp",
    "plan",
    "reach_initial_grasp",
    "sample_hand_grasps",
]

#: Default number of P4 candidates verified by IK.
DEFAULT_TOP = 32
#: Weights of the quality terms (fc, score, pad, clearance, joints); they sum to 1.
QUALITY_WEIGHTS = {"fc": 0.35, "score": 0.25, "pad": 0.2, "clearance": 0.1, "joints": 0.1}
#: Penetration depth [mm] at which the clearance term reaches 0 (the IK's default
#: feasibility limit); the fingertips touch the object, so the hand-object
#: distance is at most about 0 and the term measures how far from that limit it is.
PENETRATION_MM = 1.0
#: Joint-limit margin [rad] counted as fully comfortable.
JOINT_MARGIN_FULL_RAD = 0.2


def default_workers() -> int:
    """``min(2, os.cpu_count())``: the default size of the process pool."""
    return max(1, min(2, os.cpu_count() or 1))


# --------------------------------------------------------------------------- #
# Results.
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class RankedGrasp:
    """One four-contact grasp with its IK verdict and quality."""

    #: 1-based rank.
    rank: int
    #: Index of the P4 candidate in :attr:`Plan.candidates`.
    candidate: int
    #: The four contacts [m], shape (4, 3); 0..2 initial, 3 is P4.
    contacts: np.ndarray
    #: Outward unit normals, shape (4, 3).
    normals: np.ndarray
    #: Contacts (0..3) that may each be lifted keeping force closure (exact test).
    lift: tuple[int, ...]
    #: Friction-angle margin [rad] of each three-contact subset without contact l
    #: (negative: not force closure), indexed by l.
    subset_margins: tuple[float, float, float, float]
    #: The best IK result over the finger assignments tried.
    ik: IKResult
    #: Quality terms and the combined ``quality`` (see the module docstring).
    quality: dict[str, float]

    @property
    def feasible(self) -> bool:
        """True when the hand reaches the grasp."""
        return bool(self.ik.feasible)

    @property
    def gaiting(self) -> bool:
        """At least three contacts may each be lifted (the paper's target grasp)."""
        return len(self.lift) >= 3

    @property
    def worst_lift_margin(self) -> float:
        """Smallest FC margin [rad] over the subsets of the lift set (-inf if empty)."""
        return min((self.subset_margins[k] for k in self.lift), default=-math.inf)

    def to_json(self) -> dict[str, Any]:
        """The ``ranking`` entry of the plan JSON (DESIGN.md)."""
        ik = self.ik.to_json()
        return {
            "rank": self.rank,
            "candidate": self.candidate,
            "contacts": self.contacts.tolist(),
            "normals": self.normals.tolist(),
            "assignment": ik["assignment"],
            "lift": list(self.lift),
            "feasible": ik["feasible"],
            "reasons": ik["reasons"],
            "ik": ik["ik"],
            "quality": {k: _finite(v) for k, v in self.quality.items()},
        }


@dataclass(frozen=True)
class Plan:
    """The result of :func:`plan`: regions, candidates and ranked grasps."""

    polyhedron: Polyhedron
    hand: Hand
    mu: float
    #: The fourth-finger regions; None when no initial grasp was found.
    regions: RegionSet | None
    #: The P4 candidates verified (``RankedGrasp.candidate`` indexes this).
    candidates: tuple[Candidate, ...]
    #: Ranked grasps, best first.
    grasps: tuple[RankedGrasp, ...]
    #: IK backend used.
    backend: str
    #: Why the ranking is empty or has no feasible grasp ("" otherwise).
    note: str = ""
    #: Wall time per stage [s]: initial, regions, selection, ik, ranking.
    timings: dict[str, float] = field(default_factory=dict, compare=False)
    #: Where the initial grasp came from: "held" (a geometric or given grasp the
    #: hand holds with thumb and two fingers), "geometric" (found, not held),
    #: "given" (the caller's, not held) or "hand-first" (:func:`sample_hand_grasps`).
    initial_source: str = ""

    @property
    def feasible(self) -> tuple[RankedGrasp, ...]:
        """The grasps the hand reaches, best first."""
        return tuple(g for g in self.grasps if g.feasible)

    def to_json(self) -> dict[str, Any]:
        """The ``handgrasp.plan/1`` document of DESIGN.md."""
        if self.regions is not None:
            doc = self.regions.to_json(self.candidates)
        else:
            doc = {
                "object": self.polyhedron.describe(),
                "mu": self.mu,
                "contacts": [],
                "regions": [],
                "candidates": [],
            }
        doc["schema"] = "handgrasp.plan/1"
        doc = {"schema": doc.pop("schema"), **doc}
        doc["hand"] = {
            "name": self.hand.name,
            "urdf": str(self.hand.urdf),
            "tip_radius": float(self.hand.tip_radius),
        }
        doc["ranking"] = [g.to_json() for g in self.grasps]
        doc["note"] = self.note
        doc["initial_source"] = self.initial_source
        doc["timings_s"] = {k: float(v) for k, v in self.timings.items()}
        return doc


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


# --------------------------------------------------------------------------- #
# Quality.
# --------------------------------------------------------------------------- #


def grasp_quality(
    ik: IKResult, worst_lift_margin: float, score: float, mu: float
) -> dict[str, float]:
    """The normalised quality terms and their weighted sum ``quality`` in [0, 1].

    Parameters
    ----------
    ik : IKResult
        The IK verdict of the grasp.
    worst_lift_margin : float
        Smallest friction-angle margin [rad] over the promised three-contact subgrasps.
    score : float
        The §II-C selection score of P4, in (0, 1].
    mu : float
        Friction coefficient; alpha = atan(mu).
    """
    alpha = math.atan(mu)
    pads = [v for v in ik.pad_angle_deg.values() if math.isfinite(v)]
    worst_pad = math.radians(max(pads)) if pads else math.inf
    clearance = ik.min_distance_mm
    terms = {
        "fc": _clip(worst_lift_margin / alpha),
        "score": _clip(score),
        "pad": _clip((alpha - worst_pad) / alpha),
        "clearance": 1.0 if math.isnan(clearance) else _clip(1.0 + clearance / PENETRATION_MM),
        "joints": _clip(ik.joint_margin_rad / JOINT_MARGIN_FULL_RAD),
    }
    quality = sum(QUALITY_WEIGHTS[k] * v for k, v in terms.items())
    out = {"quality": float(quality), **terms}
    out["fc_margin_rad"] = float(worst_lift_margin)
    return out


def _clip(x: float) -> float:
    if not math.isfinite(x):
        return 0.0 if x < 0 or math.isnan(x) else 1.0
    return float(min(max(x, 0.0), 1.0))


def _sort_key(g: RankedGrasp) -> tuple[Any, ...]:
    return (not g.feasible, not g.gaiting, g.ik.badness(), -g.quality["quality"], g.candidate)


# --------------------------------------------------------------------------- #
# IK jobs (in-process or in pool workers).
# --------------------------------------------------------------------------- #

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
    jobs: list[tuple[Any, ...]],
    hand: Hand,
    mesh: trimesh.Trimesh,
    workers: int,
    progress: Callable[[int, int], None] | None,
) -> dict[int, IKResult]:
    results: dict[int, IKResult] = {}
    total = len(jobs)
    if workers <= 1 or total <= 1:
        _WORKER.update(hand=hand, mesh=mesh)
        try:
            for job in jobs:
                k, res = _solve_job(job)
                results[k] = _unpack(res)
                if progress is not None:
                    progress(len(results), total)
        finally:
            _WORKER.clear()
        return results
    methods = multiprocessing.get_all_start_methods()
    # Forking shares the already built hand models; elsewhere workers reload the hand.
    ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    hand_arg: Hand | str = hand if ctx.get_start_method() == "fork" else str(hand.source)
    with ProcessPoolExecutor(
        max_workers=min(workers, total),
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(hand_arg, np.asarray(mesh.vertices), np.asarray(mesh.faces)),
    ) as pool:
        futures = [pool.submit(_solve_job, job) for job in jobs]
        for fut in as_completed(futures):
            k, res = fut.result()
            results[k] = _unpack(res)
            if progress is not None:
                progress(len(results), total)
    return results


def _warm(hand: Hand, mesh: trimesh.Trimesh, backend: str) -> None:
    """Build the per-hand models once before forking, so workers inherit them."""
    from handgrasp.ik.collision import CollisionChecker
    from handgrasp.ik.pinocchio_backend import PinocchioHandModel

    pm = PinocchioHandModel.for_hand(hand)
    CollisionChecker.for_hand(hand, pm.model, mesh)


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
        per unscreened candidate among them; see the module docstring).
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
        When ``contacts`` is None and the hand reaches none of the grasps
        built on the geometric initial grasps, plan again from
        :func:`sample_hand_grasps` (initial grasps taken from four-finger
        configurations the hand reaches), one hand-first initial grasp at a
        time, and return the first such plan with a feasible grasp. The
        timings then add all attempts.

    Returns
    -------
    Plan
        Feasible grasps first (see the module docstring for the order). An
        empty ranking, or one without feasible grasps, is a normal result;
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
    mu = as_mu(mu)
    if isinstance(top, bool) or not isinstance(top, int | np.integer) or top < 1:
        raise InvalidArgumentError("top", top, "a positive integer")
    n_workers = default_workers() if workers is None else int(workers)
    if n_workers < 1:
        raise InvalidArgumentError("workers", workers, "a positive integer")
    from handgrasp.ik.solve import BACKENDS

    if backend not in BACKENDS:
        raise InvalidArgumentError("backend", backend, f"choose one of {list(BACKENDS)}")
    hand_model = hand if isinstance(hand, Hand) else load_hand(hand)
    gen = np.random.default_rng(0) if rng is None else rng

    args = (polyhedron, hand_model, mu, top, gen, backend, n_workers)
    ik_args = (max_assignments, max_starts, progress)
    total: dict[str, float] = {}

    def attempt(initials: Iterable[Any], t_initial: float) -> Plan:
        alt = _plan_from(initials, {}, *args, *ik_args)
        total["initial"] = total.get("initial", 0.0) + t_initial
        for k, v in alt.timings.items():
            total[k] = total.get(k, 0.0) + v
        return replace(alt, timings=dict(total))

    t0 = time.perf_counter()
    if contacts is not None:
        # The user's grasp: held by the hand when it can (its configuration then
        # starts every candidate's IK), else planned without a hint.
        from handgrasp.closure import force_closure

        snapped = polyhedron.snap(contacts)
        if (
            hold_initial
            and len(snapped.points) == 3
            and force_closure(snapped.points, snapped.normals, mu)
        ):
            held = hold_initial_grasp(polyhedron, mu, hand_model, snapped.points, gen)
            if held:
                held_plan = attempt([HeldGrasp(tuple(held))], time.perf_counter() - t0)
                if held_plan.feasible:
                    return replace(held_plan, initial_source="held")
                t0 = time.perf_counter()
        return replace(attempt([contacts], time.perf_counter() - t0), initial_source="given")

    triples = find_hand_initial_grasps(
        polyhedron, mu, hand_model, gen, count=max(TRIPLE_POOL, int(initial_tries))
    )
    # Stage 1: geometric triples the hand holds with thumb and two fingers; when
    # they give fewer than ``top / 2`` grasps the hand reaches, triples up to
    # the wider span too, and the plan with more reached grasps wins.
    held_tried = 0
    hold_time = 0.0

    def held_grasps(pool: list[np.ndarray]) -> Iterator[HeldGrasp]:
        # Lazily, so that a first held grasp whose candidates fill the list
        # costs no further holds.
        nonlocal held_tried, hold_time
        count = 0
        for triple in pool:
            t = time.perf_counter()
            held = hold_initial_grasp(polyhedron, mu, hand_model, triple, gen)
            hold_time += time.perf_counter() - t
            if held:
                held_tried += 1
                count += 1
                yield HeldGrasp(tuple(held))
                if count >= int(initial_tries):
                    return

    best_held: Plan | None = None
    if hold_initial:
        for pool_span in (DEFAULT_SPAN_M, WIDE_SPAN_M):
            pool = (
                triples
                if pool_span == DEFAULT_SPAN_M
                else find_hand_initial_grasps(
                    polyhedron,
                    mu,
                    hand_model,
                    gen,
                    count=max(TRIPLE_POOL, int(initial_tries)),
                    span=pool_span,
                )
            )
            hold_time = 0.0
            held_plan = attempt(held_grasps(pool), time.perf_counter() - t0)
            total["initial"] += hold_time
            if best_held is None or len(held_plan.feasible) > len(best_held.feasible):
                best_held = held_plan
            t0 = time.perf_counter()
            if 2 * len(best_held.feasible) >= int(top):
                break
        if best_held is not None and best_held.feasible:
            return replace(best_held, timings=dict(total), initial_source="held")
    # Stage 2: the geometric triples without a hand configuration.
    plain = replace(
        attempt(triples[: max(1, int(initial_tries))], time.perf_counter() - t0),
        initial_source="geometric",
    )
    if plain.feasible or not hand_first:
        return plain
    # Stage 3: initial grasps taken from four-finger configurations the hand reaches.
    t0 = time.perf_counter()
    hand_initials = sample_hand_grasps(
        polyhedron, mu, hand_model, gen, count=max(1, int(initial_tries))
    )
    t_initial = time.perf_counter() - t0
    for hand_initial in hand_initials:
        alt = attempt([hand_initial], t_initial)
        t_initial = 0.0
        if alt.feasible:
            return replace(alt, initial_source="hand-first")
    total["initial"] += t_initial
    held_note = (
        f"the hand holds {held_tried} of the initial grasps with thumb and two fingers, "
        "but reaches no fourth-finger candidate of them; "
        if held_tried
        else ""
    )
    tried = (
        f"; the hand-first search tried {len(hand_initials)} initial grasps from "
        "configurations the hand reaches, and the hand reaches no candidate of those either"
        if hand_initials
        else "; the hand-first search found no four-finger configuration touching the object"
    )
    note = held_note + plain.note + (tried if plain.note else "")
    return replace(plain, timings=dict(total), note=note)


@dataclass(frozen=True)
class HeldGrasp:
    """Configurations holding one initial grasp with different finger pairs."""

    hints: tuple[HandInitial, ...]


def _hint_candidate(regions: RegionSet, hint: HandInitial) -> Candidate | None:
    """The hand's fourth contact as a P4 candidate, when a region holds it."""
    from handgrasp.selection import selection_score

    lift = regions.lift_at(hint.fourth[None], [hint.fourth_face])[0]
    if not lift:
        return None
    poly = regions.polyhedron
    face = poly.faces[hint.fourth_face]
    uv = face.to_plane(hint.fourth[None])
    index = next(
        k
        for k, r in enumerate(regions.regions)
        if r.face == hint.fourth_face and shapely.contains_xy(r.polygon, uv[:, 0], uv[:, 1])[0]
    )
    normal = np.asarray(face.normal, dtype=float)[None]
    scores, lp = selection_score(
        regions.contacts.points, regions.contacts.normals, hint.fourth[None], normal, poly.size
    )
    point = face.from_plane(uv)[0]
    return Candidate(
        point, hint.fourth_face, lift, float(scores[0]), index, (int(lp[0][0]), int(lp[0][1]))
    )


@dataclass
class _Candidates:
    """The P4 candidates chosen for one initial grasp, with what their IK needs."""

    regions: RegionSet
    chosen: list[Candidate]
    hint: HandInitial | None
    free_finger: FreeFingerScreen | None
    free_of: dict[int, tuple[FreeFingerScreen, np.ndarray | None]]
    #: Candidates that passed the free-finger screen (with the hint's own fourth
    #: contact when settling verified it).
    screened: int


def _candidates_for(
    polyhedron: Polyhedron,
    hand_model: Hand,
    mu: float,
    regions: RegionSet,
    hint: HandInitial | None,
    alternates: tuple[HandInitial, ...],
    top: int,
    spacing: float,
    gen: np.random.Generator,
) -> _Candidates:
    """Screened candidates first, then fill-ins (see the module docstring)."""
    if not regions.regions:
        return _Candidates(regions, [], hint, None, {}, 0)
    sel_rng = np.random.default_rng(gen.integers(2**63))
    init_pts = regions.contacts.points
    near: list[Candidate] = []
    free_finger: FreeFingerScreen | None = None
    free_of: dict[int, tuple[FreeFingerScreen, np.ndarray | None]] = {}
    settled = False
    if hint is not None:
        given = hint
        free_finger, screened = screened_candidates(
            polyhedron, hand_model, mu, regions, hint, alternates, top, spacing, gen
        )
        hint = free_finger.hint
        settled = hint is not given  # its fourth contact is then a verified P4
        near = [c for c, _f in screened]
        free_of = {id(c): f for c, f in screened}
    first = _hint_candidate(regions, hint) if hint is not None else None
    # The unscreened candidates are only needed to fill the list.
    filled = len(near) + (first is not None and settled) >= top
    pool = [] if filled else select_candidates(regions, 4 * top, rng=sel_rng)
    if hint is not None:
        # Then the others, nearest to the hand's fourth finger first (stable: ties
        # keep score order).
        gap = [float(np.linalg.norm(c.point - hint.fourth)) for c in pool]
        pool = [pool[i] for i in np.argsort(gap, kind="stable")]
    pool = [*near, *pool]
    if first is not None:
        pool = [first, *pool]
    keep = far_from(np.array([c.point for c in pool]).reshape(-1, 3), init_pts, spacing)
    chosen = [c for c, ok in zip(pool, keep, strict=True) if ok]
    # Unscreened candidates miss more often: verify one extra per unscreened
    # candidate in the first ``top`` (the ranking keeps ``top``).
    screened_ids = {id(c) for c in near}
    if first is not None and settled:
        screened_ids.add(id(first))
    extra = sum(1 for c in chosen[:top] if id(c) not in screened_ids) if hint is not None else 0
    n_screened = sum(1 for c in chosen[:top] if id(c) in screened_ids)
    return _Candidates(regions, chosen[: top + extra], hint, free_finger, free_of, n_screened)


def _plan_from(
    initials: Iterable[Any],
    timings: dict[str, float],
    polyhedron: Polyhedron,
    hand_model: Hand,
    mu: float,
    top: int,
    gen: np.random.Generator,
    backend: str,
    n_workers: int,
    max_assignments: int | None,
    max_starts: int,
    progress: Callable[[int, int], None] | None,
) -> Plan:
    """Stages 3-6 of :func:`plan` for the first initial grasp that has candidates.

    Held initial grasps (``HeldGrasp``) are instead compared by their number of
    screened candidates: the best is kept, and the search stops at one with
    at least a quarter of ``top`` screened (the hand reaches little of the
    regions of a grasp with none). An initial grasp may be a
    :class:`HandInitial`: its fourth contact then
    becomes the first P4 candidate when a region holds it, the other
    candidates are taken nearest to it, and every candidate's IK uses the
    hand's finger assignment with its configuration as the first start (the
    IK's feasibility test decides, as for any start).
    """
    spacing = finger_spacing(hand_model)
    picked: _Candidates | None = None
    last: _Candidates | None = None
    t_regions = t_select = 0.0
    for initial in initials:
        t1 = time.perf_counter()
        alternates: tuple[HandInitial, ...] = ()
        this: Any = initial
        if isinstance(initial, HeldGrasp):
            this, alternates = initial.hints[0], initial.hints[1:]
        hint = this if isinstance(this, HandInitial) else None
        points = this.contacts if isinstance(this, HandInitial) else this
        found = contact_regions(polyhedron, points, mu)
        t2 = time.perf_counter()
        t_regions += t2 - t1
        last = _candidates_for(
            polyhedron, hand_model, mu, found, hint, alternates, int(top), spacing, gen
        )
        t_select += time.perf_counter() - t2
        if not last.chosen:
            continue
        if not isinstance(initial, HeldGrasp):
            picked = last
            break
        # Held grasps: the one with the most screened candidates; the search stops
        # at one that has a quarter of the list screened.
        if picked is None or last.screened > picked.screened:
            picked = last
        if last.screened >= max(1, int(top) // 4):
            break
    state = picked if picked is not None else last
    regions: RegionSet | None = state.regions if state is not None else None
    chosen = state.chosen if state is not None else []
    hint = state.hint if state is not None else None
    free_finger = state.free_finger if state is not None else None
    free_of = state.free_of if state is not None else {}
    timings["regions"] = t_regions
    timings["selection"] = t_select

    if regions is None:
        note = (
            "no three-contact force-closure grasp with contacts between "
            f"{spacing * 1e3:.0f} mm and {DEFAULT_SPAN_M * 1e3:.0f} mm apart was found on "
            "the object; the hand cannot grasp it with fingertips (try --scale)"
        )
        return Plan(polyhedron, hand_model, mu, None, (), (), backend, note, timings)
    if not chosen:
        why = (
            "the initial grasp has no fourth-finger region (no face admits a P4 with a "
            "lift promise)"
            if not regions.regions
            else f"every fourth-finger candidate lies within {spacing * 1e3:.0f} mm of an "
            "initial contact, closer than two fingertips can touch"
        )
        return Plan(polyhedron, hand_model, mu, regions, (), (), backend, why, timings)

    t3 = time.perf_counter()
    seeds = gen.integers(2**63, size=len(chosen))
    ik_options = {"max_assignments": max_assignments, "max_starts": int(max_starts)}
    jobs = []
    fours = []
    for k, cand in enumerate(chosen):
        pts4 = np.vstack([regions.contacts.points, cand.point])
        nrm4 = np.vstack([regions.contacts.normals, polyhedron.normals[cand.face]])
        fours.append((pts4, nrm4))
        lp = tuple(int(v) for v in cand.lp)
        options: dict[str, Any] = dict(ik_options)
        if hint is not None and free_finger is not None:
            screen, joints = free_of.get(id(cand), (free_finger, None))
            options["assignment"] = screen.hint.assignment
            if backend == "pinocchio":
                options["start"] = screen.start(pts4[3], nrm4[3], joints)
        jobs.append((k, pts4, nrm4, lp, int(seeds[k]), mu, backend, options))
    if n_workers > 1 and len(jobs) > 1:
        _warm(hand_model, polyhedron.mesh, backend)
    ik_results = _run_jobs(jobs, hand_model, polyhedron.mesh, n_workers, progress)
    timings["ik"] = time.perf_counter() - t3

    t4 = time.perf_counter()
    grasps = []
    props = proposition1_batch(np.array([f[0] for f in fours]), np.array([f[1] for f in fours]), mu)
    for k, cand in enumerate(chosen):
        pts4, nrm4 = fours[k]
        prop = props[k]
        margins = tuple(float(r.margin) for r in prop.subset_results)
        worst = min((margins[i] for i in prop.liftable), default=-math.inf)
        quality = grasp_quality(ik_results[k], worst, cand.score, mu)
        grasps.append(
            RankedGrasp(0, k, pts4, nrm4, prop.liftable, margins, ik_results[k], quality)  # type: ignore[arg-type]
        )
    grasps.sort(key=_sort_key)
    ranked = tuple(
        RankedGrasp(
            i + 1, g.candidate, g.contacts, g.normals, g.lift, g.subset_margins, g.ik, g.quality
        )
        for i, g in enumerate(grasps[: int(top)])
    )
    timings["ranking"] = time.perf_counter() - t4
    note = ""
    if not any(g.feasible for g in ranked):
        reasons = sorted({r.split(":")[0] for g in ranked for r in g.ik.reasons})
        note = (
            f"the hand reaches none of the {len(ranked)} candidates "
            f"(IK failures: {', '.join(reasons) or 'unknown'}); the object may be too small "
            "or too large for the hand (try --scale)"
        )
    return Plan(polyhedron, hand_model, mu, regions, tuple(chosen), ranked, backend, note, timings)
