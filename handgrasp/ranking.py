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
   cone, links clear of the other fingers and of a convex object), more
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
from handgrasp.closure import force_closure_triples, proposition1, proposition1_batch
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.hands import Hand, load_hand
from handgrasp.ik.result import IKResult
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import RegionSet, contact_regions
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
#: Largest pairwise distance [m] of the initial contacts chosen for a hand
#: (thumb to the farthest finger); Allegro-sized.
DEFAULT_SPAN_M = 0.12
#: The span of a second search when no grasp from the first is reached (large objects).
WIDE_SPAN_M = 0.16
#: Distance [m] between the contacts of two adjacent Allegro-like fingers.
ADJACENT_M = 0.03
#: Hand-first search: weight [m/rad] of a pad's angle to the inward normal against
#: the sphere-centre distance, when ranking placements and choosing sliding contacts.
PAD_FIT_M_PER_RAD = 0.04
#: Hand-first search: largest mesh for the pad-aware contact choice.
PAD_FIT_MAX_TRIANGLES = 2000
#: Hand-first search: DLS iterations per sliding round, and of the final round.
SLIDE_ITERATIONS = 8
SLIDE_FINAL_ITERATIONS = 120
#: Hand-first search: back-off step [m] and largest number of steps.
BACKOFF_STEP_M = 0.005
BACKOFF_STEPS = 40
#: Hand-first search: distance [m] a contact is moved into its face's interior.
CONTACT_INSET_M = 2e-4
#: Hand-first search: initial contacts the four-contact grasp must let lift.
MIN_INITIAL_LIFTS = 0


def default_workers() -> int:
    """``min(2, os.cpu_count())``: the default size of the process pool."""
    return max(1, min(2, os.cpu_count() or 1))


def finger_spacing(hand: Hand) -> float:
    """Smallest distance [m] between two contacts of different fingers: 2.5 tip radii.

    Two fingertip spheres touching a flat face cannot be closer than 2 radii;
    the links behind them are wider (on the Allegro, distal links of adjacent
    fingers collide at 28 mm between their axes), hence the extra half radius.
    The IK's finger-finger collision test has the last word either way.
    """
    return 2.5 * hand.tip_radius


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
# Initial grasps for a hand.
# --------------------------------------------------------------------------- #


def find_hand_initial_grasps(
    polyhedron: Polyhedron,
    mu: float,
    hand: Hand,
    rng: np.random.Generator | None = None,
    count: int = 3,
    *,
    samples: int = 4000,
    span: float = DEFAULT_SPAN_M,
) -> list[np.ndarray]:
    """Three-contact FCGs whose contacts a hand can touch together, best first.

    Uniform surface triples (seeded) are kept when every pairwise distance
    lies in ``[finger_spacing(hand), span]``, one contact (the thumb)
    opposes the other two (its normal at least 120 deg from both) and those two
    lie side by side (normals within 60 deg, at most ``3 * ADJACENT_M`` apart),
    tested with the exact batched
    force-closure test, and ordered by friction-angle margin, one per set of
    faces.

    Returns
    -------
    list of np.ndarray, shape (3, 3)
        Up to ``count`` contact triples [m] (empty when none qualifies).

    Raises:
        InvalidArgumentError: ``count`` or ``samples`` not positive.
    """
    mu = as_mu(mu)
    if int(count) < 1 or int(samples) < 1:
        raise InvalidArgumentError("count/samples", (count, samples), "positive integers")
    rng = np.random.default_rng(0) if rng is None else rng
    pts, tri = trimesh.sample.sample_surface(
        polyhedron.mesh, 3 * int(samples), seed=int(rng.integers(2**31))
    )
    faces = polyhedron.triangle_faces[np.asarray(tri)]
    triples = np.asarray(pts).reshape(-1, 3, 3)
    face_triples = faces.reshape(-1, 3)
    d = np.linalg.norm(triples[:, [0, 0, 1]] - triples[:, [1, 2, 2]], axis=2)
    keep = (d.min(axis=1) >= finger_spacing(hand)) & (d.max(axis=1) <= span)
    # A thumb opposing two fingers: some contact whose normal is at least 120 deg
    # from the other two normals.
    nrm = polyhedron.normals[face_triples]
    cos = np.einsum("kid,kjd->kij", nrm, nrm)
    others = np.array([[1, 2], [0, 2], [0, 1]])
    opposed = np.stack([cos[:, t, others[t]].max(axis=1) for t in range(3)], axis=1)
    thumb = np.argmin(opposed, axis=1)
    keep &= opposed.min(axis=1) <= -0.5
    # The two fingers facing the thumb sit side by side, as on a human or
    # Allegro hand: their normals within 60 deg and their contacts at most
    # three fingertip spacings apart (fingers are nearly parallel).
    rows = np.arange(len(triples))
    fi, fj = others[thumb, 0], others[thumb, 1]
    keep &= cos[rows, fi, fj] >= 0.5
    keep &= np.linalg.norm(triples[rows, fi] - triples[rows, fj], axis=1) <= 3.0 * ADJACENT_M
    triples, face_triples = triples[keep], face_triples[keep]
    if not len(triples):
        return []
    normals = polyhedron.normals[face_triples]
    idx = np.flatnonzero(force_closure_triples(triples, normals, mu, margin=False).is_force_closure)
    if not len(idx):
        return []
    margins = force_closure_triples(triples[idx], normals[idx], mu).margin
    order = idx[np.argsort(-margins, kind="stable")]
    out: list[np.ndarray] = []
    seen: set[tuple[int, ...]] = set()
    for k in order:
        key = tuple(sorted(face_triples[k].tolist()))
        if key in seen:
            continue
        seen.add(key)
        out.append(triples[k])
        if len(out) >= count:
            break
    return out


# --------------------------------------------------------------------------- #
# Hand-first initial grasps.
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class HandInitial:
    """A four-finger configuration the hand reaches, as an initial FCG plus a P4 hint.

    ``contacts`` are the contacts of the thumb and two other fingers (a
    three-contact FCG, thumb first) and ``fourth`` the contact of the
    remaining finger in the same configuration; ``roles`` are the fingers on
    contacts 0..3 (0..2 the triple, 3 the fourth). ``q`` is the Pinocchio
    configuration (palm free flyer + joints) that the IK's own
    :func:`~handgrasp.ik.pinocchio_backend.evaluate` judged feasible for those
    four contacts, ``margin`` the friction-angle margin of the triple.
    """

    contacts: np.ndarray
    normals: np.ndarray
    faces: tuple[int, int, int]
    fourth: np.ndarray
    fourth_face: int
    roles: tuple[str, str, str, str]
    q: np.ndarray
    margin: float

    @property
    def assignment(self) -> dict[str, int]:
        """Finger role -> contact index (0..2 the triple, 3 the fourth contact)."""
        return {r: i for i, r in enumerate(self.roles)}


def _facing_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """Palm orientations (n, 3, 3): the palm's +x along a random direction, random roll.

    (+x of the Allegro palm frame is the side the fingers close towards.)
    """
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = rng.normal(size=(n, 3))
    v -= np.einsum("nd,nd->n", v, u)[:, None] * u
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return np.stack([u, v, np.cross(u, v)], axis=2)


def _posture_samples(hand: Hand, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The hand's named postures in turn, n times, in the palm frame.

    Returns joints (n, nj) in Pinocchio order, sphere centres and pad axes
    (n, 4, 3), and the joint origins (n, nj, 3).
    """
    import pinocchio as pin

    from handgrasp.ik.pinocchio_backend import PinocchioHandModel

    pm = PinocchioHandModel.for_hand(hand)
    data = pm.model.createData()
    per: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for name in hand.postures:
        q = pm.q_from_joints(pin.SE3.Identity(), hand.posture(name))
        c, a = pm.tip_poses(data, q)
        o = np.array([data.oMi[j].translation for j in range(2, pm.model.njoints)])
        per.append((q[7:].copy(), c, a, o))
    pick = [per[k % len(per)] for k in range(n)]
    return tuple(np.array([p[i] for p in pick]) for i in range(4))  # type: ignore[return-value]


def sample_hand_grasps(
    polyhedron: Polyhedron,
    mu: float,
    hand: Hand,
    rng: np.random.Generator | None = None,
    count: int = 3,
    *,
    samples: int = 800,
    refine: int = 150,
    rounds: int = 12,
) -> list[HandInitial]:
    """Initial FCGs taken from four-finger configurations the hand reaches, best first.

    Hand-first search, for objects where :func:`find_hand_initial_grasps`
    gives triples the hand cannot form (curved objects):

    1. ``samples`` palm placements (seeded): each named posture of the hand in
       turn, the palm's closing side facing a random direction with a random
       roll, the fingertips' centroid at the object's centroid, then backed
       off along the approach until no joint origin or sphere centre is
       inside the object;
    2. the ``refine`` placements whose sphere centres are closest to
       ``P + r n`` (P the closest surface point, pads best aligned) are slid
       onto the surface (:func:`_slide_to_surface`: short IK descents whose
       contacts move to the surface point that best fits each fingertip),
       and kept when the IK's feasibility test (default tolerances,
       hand-object and finger-finger collisions) passes for the final contacts;
    3. of each kept configuration, the thumb with the two other fingers
       whose contacts are exactly force closure with the largest margin is the
       initial grasp, the last finger's contact the P4 hint.

    Stops after ``count`` grasps on distinct face triples; ordered by margin.

    Returns
    -------
    list of HandInitial
        Empty when no placement converged.

    Raises:
        InvalidArgumentError: ``count``, ``samples`` or ``refine`` not positive.
    """
    mu = as_mu(mu)
    if min(int(count), int(samples), int(refine)) < 1:
        raise InvalidArgumentError(
            "count/samples/refine", (count, samples, refine), "positive integers"
        )
    rng = np.random.default_rng(0) if rng is None else rng
    n = int(samples)
    radii = np.array([f.tip_radius for f in hand.fingers])
    roles = hand.roles
    thumb = roles.index("thumb")
    others = [k for k in range(4) if k != thumb]
    joints, centres, axes, origins = _posture_samples(hand, n)
    rot = _facing_rotations(rng, n)
    centre = np.asarray(polyhedron.mesh.centroid)
    trans = centre - np.einsum("nij,nj->ni", rot, centres.mean(axis=1))
    # Back off along the approach until no joint origin nor sphere centre is inside.
    body = np.concatenate([centres, origins], axis=1)
    approach = rot[:, :, 0]
    offset = np.zeros(n)
    todo = np.arange(n)
    for _ in range(BACKOFF_STEPS):
        world = (
            np.einsum("nij,nkj->nki", rot[todo], body[todo])
            + (trans[todo] - offset[todo, None] * approach[todo])[:, None]
        )
        inside = polyhedron.mesh.contains(world.reshape(-1, 3)).reshape(len(todo), -1).any(axis=1)
        todo = todo[inside]
        if not len(todo):
            break
        offset[todo] += BACKOFF_STEP_M
    trans = trans - offset[:, None] * approach
    world_c = np.einsum("nij,nkj->nki", rot, centres) + trans[:, None]
    world_a = np.einsum("nij,nkj->nki", rot, axes)
    closest, faces, _d = polyhedron.locate(world_c.reshape(-1, 3))
    nrm = polyhedron.normals[faces.reshape(n, 4)]
    err = np.linalg.norm(world_c - (closest.reshape(n, 4, 3) + radii[None, :, None] * nrm), axis=2)
    angle = np.arccos(np.clip(np.einsum("nkd,nkd->nk", world_a, -nrm), -1.0, 1.0))
    order = np.argsort(err.max(axis=1) + PAD_FIT_M_PER_RAD * angle.max(axis=1), kind="stable")
    spacing = finger_spacing(hand)
    trip_roles = [(thumb, others[a], others[b]) for a, b in ((0, 1), (1, 2), (0, 2))]
    out: list[HandInitial] = []
    seen: set[tuple[int, ...]] = set()
    for k in order[: int(refine)]:
        found = _slide_to_surface(polyhedron, hand, mu, rot[k], trans[k], joints[k], rounds)
        if found is None:
            continue
        pts4, nrm4, faces4, q = found
        # Move each contact 0.2 mm into its face, so that the closest face (the
        # one the regions snap to) is the face whose normal the IK used.
        for i, f in enumerate(faces4):
            towards = polyhedron.faces[int(f)].centroid() - pts4[i]
            pts4[i] = pts4[i] + CONTACT_INSET_M * towards / max(np.linalg.norm(towards), 1e-12)
        if np.any(polyhedron.locate(pts4)[1] != faces4):
            continue
        tri_pts = np.stack([pts4[list(t)] for t in trip_roles])
        tri_nrm = np.stack([nrm4[list(t)] for t in trip_roles])
        d = np.linalg.norm(tri_pts[:, [0, 0, 1]] - tri_pts[:, [1, 2, 2]], axis=2)
        ok = d.min(axis=1) >= spacing
        ok &= force_closure_triples(tri_pts, tri_nrm, mu, margin=False).is_force_closure
        if not ok.any():
            continue
        margins = np.full(len(trip_roles), -math.inf)
        margins[ok] = force_closure_triples(tri_pts[ok], tri_nrm[ok], mu).margin
        # Prefer the triple whose four-contact grasp promises the most lifts of
        # initial contacts (a P4 there lies in the regions), then the margin.
        lifts = [0] * len(trip_roles)
        for t in np.flatnonzero(ok):
            order4 = [*trip_roles[t], next(i for i in range(4) if i not in trip_roles[t])]
            liftable = proposition1(pts4[order4], nrm4[order4], mu).liftable
            lifts[t] = sum(1 for i in liftable if i < 3)
        j = max(np.flatnonzero(ok), key=lambda t: (lifts[t], margins[t]))
        if lifts[j] < MIN_INITIAL_LIFTS:
            continue
        tri = trip_roles[j]
        key = tuple(sorted(int(faces4[i]) for i in tri))
        if key in seen:
            continue
        seen.add(key)
        fourth = next(i for i in range(4) if i not in tri)
        out.append(
            HandInitial(
                contacts=tri_pts[j].copy(),
                normals=tri_nrm[j].copy(),
                faces=tuple(int(faces4[i]) for i in tri),  # type: ignore[arg-type]
                fourth=pts4[fourth].copy(),
                fourth_face=int(faces4[fourth]),
                roles=tuple(roles[i] for i in (*tri, fourth)),  # type: ignore[arg-type]
                q=q,
                margin=float(margins[j]),
            )
        )
        if len(out) >= int(count):
            break
    out.sort(key=lambda h: -h.margin)
    return out


#: Three-finger stage: finger pairs (facing the thumb) tried for an initial triple.
TRIPLE_FINGER_PAIRS = (
    ("index", "middle"),
    ("middle", "index"),
    ("middle", "ring"),
    ("ring", "middle"),
    ("index", "ring"),
    ("ring", "index"),
)
#: Three-finger stage: geometric triples examined when no initial grasp is given.
TRIPLE_POOL = 16
#: Three-finger stage: assignments solved per triple (best rigid fit first), starts each.
TRIPLE_ASSIGNMENTS = 4
TRIPLE_STARTS = 2
#: Three-finger stage: a triple none of whose first TRIPLE_PROBE pairs holds is dropped.
TRIPLE_PROBE = 2


def _between(hand: Hand, a: str, b: str) -> bool:
    """Whether a third non-thumb finger sits between fingers ``a`` and ``b`` on the hand."""
    order = [r for r in hand.roles if r != "thumb"]
    i, j = sorted((order.index(a), order.index(b)))
    return j - i > 1


def _thumb_first(points: np.ndarray, normals: np.ndarray) -> list[int]:
    """Contact order with the thumb first: the contact whose normal opposes the others most."""
    cos = normals @ normals.T
    others = [[1, 2], [0, 2], [0, 1]]
    thumb = int(np.argmin([cos[t, others[t]].max() for t in range(3)]))
    return [thumb, *others[thumb]]


def reach_initial_grasp(
    polyhedron: Polyhedron,
    mu: float,
    hand: Hand,
    contacts: npt.ArrayLike,
    rng: np.random.Generator | None = None,
) -> HandInitial | None:
    """The first configuration of :func:`hold_initial_grasp`, or None."""
    held = hold_initial_grasp(polyhedron, mu, hand, contacts, rng, count=1)
    return held[0] if held else None


def hold_initial_grasp(
    polyhedron: Polyhedron,
    mu: float,
    hand: Hand,
    contacts: npt.ArrayLike,
    rng: np.random.Generator | None = None,
    *,
    count: int | None = None,
) -> list[HandInitial]:
    """The hand holding a three-contact grasp with thumb and two fingers, one per pair.

    The thumb goes on the contact whose normal opposes the other two most.
    The two others are tried with the finger pairs of
    :data:`TRIPLE_FINGER_PAIRS`; a pair with a finger between them only when
    their contacts leave that finger room (two finger spacings). The
    ``TRIPLE_ASSIGNMENTS`` pairs whose named postures fit best (rigid palm
    fit) are solved with the Pinocchio IK, the fourth finger free (no target;
    kept out of the object and of the other fingers). Each configuration
    that the IK's feasibility test accepts is returned as a
    :class:`HandInitial` whose ``fourth`` is the surface point closest to the
    free fingertip, best fit first, at most ``count`` of them (None: all; the
    search stops early when none of the ``TRIPLE_PROBE`` best-fitting pairs
    holds);
    the configurations then screen and start the P4 candidates' IK. All have
    the same contact order (thumb first), hence the same regions.
    """
    from handgrasp.ik.pinocchio_backend import (
        GraspTargets,
        PinocchioHandModel,
        solve_pinocchio,
        warm_starts,
    )
    from handgrasp.ik.tolerances import IKTolerances

    mu = as_mu(mu)
    rng = np.random.default_rng(0) if rng is None else rng
    snapped = polyhedron.snap(np.asarray(contacts, dtype=float))
    order = _thumb_first(snapped.points, snapped.normals)
    pts, nrm = snapped.points[order], snapped.normals[order]
    faces = tuple(int(f) for f in np.asarray(snapped.faces)[order])
    pm = PinocchioHandModel.for_hand(hand)
    fits = []
    gap = float(np.linalg.norm(pts[1] - pts[2]))
    for a, b in TRIPLE_FINGER_PAIRS:
        if _between(hand, a, b) and gap < 2.0 * finger_spacing(hand):
            continue  # the free finger, between the two, would have no room for P4
        assignment = {"thumb": 0, a: 1, b: 2}
        targets = GraspTargets.build(hand, pts, nrm, mu, assignment)
        fit = warm_starts(pm, targets, rng, len(hand.postures))[0][0]
        fits.append((fit, a, b, targets))
    fits.sort(key=lambda f: f[0])
    out: list[HandInitial] = []
    for tried, (_fit, a, b, targets) in enumerate(fits[:TRIPLE_ASSIGNMENTS]):
        if count is not None and len(out) >= int(count):
            break
        if tried >= TRIPLE_PROBE and not out:
            break  # the best-fitting pairs failed: the triple is not worth more solves
        res = solve_pinocchio(
            hand,
            targets,
            obstacle=polyhedron.mesh,
            tolerances=IKTolerances(),
            rng=rng,
            max_starts=TRIPLE_STARTS,
        )
        if not res.feasible:
            continue
        q = _q_of(pm, res)
        free = next(r for r in hand.roles if r not in ("thumb", a, b))
        tip = pm.tip_poses(pm.data, q)[0][hand.roles.index(free)]
        closest, face, _d = polyhedron.locate(tip[None])
        margin = float(force_closure_triples(pts[None], nrm[None], mu).margin[0])
        held = HandInitial(
            contacts=pts.copy(),
            normals=nrm.copy(),
            faces=faces,  # type: ignore[arg-type]
            fourth=np.asarray(closest)[0].copy(),
            fourth_face=int(np.asarray(face)[0]),
            roles=("thumb", a, b, free),
            q=q,
            margin=margin,
        )
        out.append(held)
    return out


def _pad_fit_points(
    polyhedron: Polyhedron, centres: np.ndarray, axes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per fingertip, the surface point that best fits it, and its face.

    Over the mesh triangles, minimise the distance from the sphere centre to
    the triangle plus ``PAD_FIT_M_PER_RAD`` times the angle between the pad
    axis and the inward normal, so a contact may slide to a face that the pad
    faces. Meshes of more than ``PAD_FIT_MAX_TRIANGLES`` triangles use the
    closest point only.
    """
    mesh = polyhedron.mesh
    if len(mesh.faces) > PAD_FIT_MAX_TRIANGLES:
        closest, faces, _d = polyhedron.locate(centres)
        return closest, faces
    tris = np.asarray(mesh.triangles)
    m, k = len(tris), len(centres)
    pts = trimesh.triangles.closest_point(
        np.tile(tris, (k, 1, 1)), np.repeat(centres, m, axis=0)
    ).reshape(k, m, 3)
    dist = np.linalg.norm(pts - centres[:, None], axis=2)
    tri_faces = polyhedron.triangle_faces
    cos = np.clip(-(axes @ polyhedron.normals[tri_faces].T), -1.0, 1.0)
    best = np.argmin(dist + PAD_FIT_M_PER_RAD * np.arccos(cos), axis=1)
    return pts[np.arange(k), best], tri_faces[best]


def _slide_to_surface(
    polyhedron: Polyhedron,
    hand: Hand,
    mu: float,
    rot: np.ndarray,
    trans: np.ndarray,
    joints: np.ndarray,
    rounds: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """IK with contacts that slide: four fingertips onto the surface, or None.

    Each round takes, for every finger, the surface point that best fits it
    (:func:`_pad_fit_points`) and runs a short damped least-squares descent
    of the Pinocchio backend towards the targets ``P + r n``; the last round
    runs a full descent with collision rows. The final configuration is
    judged by the IK's own :func:`~handgrasp.ik.pinocchio_backend.evaluate`
    (default tolerances, hand-object and finger-finger collisions against the
    object mesh), so returned contacts are ones the hand reaches with ``q``.

    Returns
    -------
    (points, normals, faces, q)
        The four contacts in the hand's finger order and the configuration, or None.
    """
    import pinocchio as pin

    from handgrasp.ik.collision import CollisionChecker
    from handgrasp.ik.pinocchio_backend import (
        GraspTargets,
        PinocchioHandModel,
        _Settings,
        _solve_from,
        _Workspace,
        evaluate,
    )
    from handgrasp.ik.tolerances import IKTolerances

    pm = PinocchioHandModel.for_hand(hand)
    tol = IKTolerances()
    checker = CollisionChecker.for_hand(hand, pm.model, polyhedron.mesh)
    free = _Workspace(pm, None)
    final = _Workspace(pm, checker)
    identity = {r: i for i, r in enumerate(hand.roles)}
    q = pm.q_from_joints(pin.SE3(rot, trans), dict(zip(pm.joint_names, joints, strict=True)))
    rounds = max(1, int(rounds))
    for step in range(rounds):
        pos, axes = pm.tip_poses(pm.data, q)
        closest, faces = _pad_fit_points(polyhedron, pos, axes)
        targets = GraspTargets.build(hand, closest, polyhedron.normals[faces], mu, identity)
        if step < rounds - 1:
            settings = _Settings(max_iterations=SLIDE_ITERATIONS)
            q, _its = _solve_from(pm, q, targets, None, tol, settings, free)
        else:
            settings = _Settings(max_iterations=SLIDE_FINAL_ITERATIONS)
            q, _its = _solve_from(pm, q, targets, checker, tol, settings, final)
    res = evaluate(
        pm,
        q,
        targets,
        checker,
        tol,
        backend="pinocchio",
        iterations=0,
        time_ms=0.0,
        gdata=final.gdata,
    )
    if not res.feasible:
        return None
    return targets.contacts.copy(), -targets.inward, faces, q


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
                held_plan = attempt([_Held(tuple(held))], time.perf_counter() - t0)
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

    def held_grasps(pool: list[np.ndarray]) -> Iterator[_Held]:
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
                yield _Held(tuple(held))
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


def _convex_planes(polyhedron: Polyhedron) -> tuple[np.ndarray, np.ndarray] | None:
    """Face planes (normals, offsets) of a convex polyhedron; None when it is not convex."""
    if not polyhedron.mesh.is_convex:
        return None
    offsets = np.array([f.offset for f in polyhedron.faces])
    return np.asarray(polyhedron.normals, dtype=float), offsets


@dataclass(frozen=True)
class _Held:
    """Configurations holding one initial grasp with different finger pairs."""

    hints: tuple[HandInitial, ...]


class _FreeFinger:
    """The hint's free finger, palm held where the hint's configuration puts it.

    ``accept`` screens P4 points (:meth:`~handgrasp.ik.finger_table.FingerTable.screen`,
    with the three holding fingers' skeletons to keep clear of, and the
    finger spacing to the initial contacts); ``start`` is the hint's
    configuration with the free finger on the best grid point for a P4.
    """

    def __init__(
        self,
        hand: Hand,
        hint: HandInitial,
        mu: float,
        spacing: float,
        planes: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        import pinocchio as pin

        from handgrasp.ik.finger_table import FingerTable

        self.table = FingerTable.for_hand(hand)
        self.hint = hint
        self.role = hint.roles[3]
        palm = pin.XYZQUATToSE3(hint.q[:7])
        self.rot, self.pos = np.asarray(palm.rotation), np.asarray(palm.translation)
        self.alpha = math.atan(mu)
        self.spacing = spacing
        self.planes = planes
        self.avoid = np.vstack(
            [self.table.skeleton(r, hint.q[7 + self.table.q_index(r)]) for r in hint.roles[:3]]
        )

    def _screen(self, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ok, _miss, joints = self.table.screen(
            self.role,
            self.rot,
            self.pos,
            points,
            normals,
            self.alpha,
            avoid=self.avoid,
            planes=self.planes,
        )
        return ok, joints

    def screen(self, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Accepted mask (m,) and the free finger's best grid joints (m, 4), NaN if none."""
        initial = self.hint.contacts
        far = np.linalg.norm(points[:, None] - initial[None], axis=2).min(axis=1) >= self.spacing
        ok = np.zeros(len(points), dtype=bool)
        joints = np.full((len(points), len(self.table.q_index(self.role))), np.nan)
        if far.any():
            ok[far], joints[far] = self._screen(points[far], normals[far])
        return ok, joints

    def accept(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        return self.screen(points, normals)[0]

    def start(
        self, point: np.ndarray, normal: np.ndarray, joints: np.ndarray | None = None
    ) -> np.ndarray:
        """The hint's configuration with the free finger on ``joints`` (default: screened)."""
        if joints is None:
            ok, found = self._screen(point[None], normal[None])
            joints = found[0] if ok[0] else None
        q = self.hint.q.copy()
        if joints is not None and np.all(np.isfinite(joints)):
            q[7 + self.table.q_index(self.role)] = joints
        return q


#: P4 points drawn per region for the free-finger screen.
SCREEN_SAMPLES_PER_REGION = 128
#: Smallest distance between two screened P4 candidates, as a fraction of the
#: object size (half the selection's default: the part of the regions a
#: finger reaches from one initial grasp is often only a few square centimetres).
SCREEN_SPACING = 0.01
#: Settling the free finger: IK rounds, and iterations per round.
SETTLE_ROUNDS = 3
SETTLE_ITERATIONS = 40
#: Settling the free finger: largest number of settled configurations per
#: initial grasp, and the smallest distance [m] between the points settled on.
SETTLE_SPOTS = 3
SETTLE_SPREAD_M = 0.02


def _q_of(pm: Any, res: IKResult) -> np.ndarray:
    """The Pinocchio configuration of an IK result."""
    import pinocchio as pin

    w, x, y, z = res.palm_quaternion_wxyz
    palm = pin.XYZQUATToSE3(np.r_[res.palm_position, x, y, z, w])
    return np.asarray(pm.q_from_joints(palm, dict(res.joints)))


def _settle(
    polyhedron: Polyhedron,
    hand: Hand,
    mu: float,
    hint: HandInitial,
    points: np.ndarray,
    normals: np.ndarray,
    rng: np.random.Generator,
) -> tuple[HandInitial | None, list[np.ndarray]]:
    """Put the hint's free finger on a region point, palm and fingers free to move.

    Each round picks, among ``points`` (P4 points inside the regions), the one
    that best fits the free fingertip where it is (sphere-centre distance plus
    ``PAD_FIT_M_PER_RAD`` times the pad's angle to the inward normal) and runs
    the four-finger IK from the current configuration; the first feasible
    configuration (the IK's own test) is returned as a hint whose ``fourth``
    is that point (None when no round converges), and the points tried.
    """
    from handgrasp.ik.pinocchio_backend import GraspTargets, PinocchioHandModel, solve_pinocchio
    from handgrasp.ik.tolerances import IKTolerances

    if not len(points):
        return None, []
    pm = PinocchioHandModel.for_hand(hand)
    fi = hand.roles.index(hint.roles[3])
    radius = hand.fingers[fi].tip_radius
    q = hint.q
    tried: set[int] = set()
    for _ in range(SETTLE_ROUNDS):
        centres, axes = pm.tip_poses(pm.data, q)
        miss = np.linalg.norm(points + radius * normals - centres[fi], axis=1)
        angle = np.arccos(np.clip(-(normals @ axes[fi]), -1.0, 1.0))
        cost = miss + PAD_FIT_M_PER_RAD * angle
        cost[list(tried)] = np.inf
        k = int(np.argmin(cost))
        if not np.isfinite(cost[k]):
            break
        tried.add(k)
        targets = GraspTargets.build(
            hand,
            np.vstack([hint.contacts, points[k]]),
            np.vstack([hint.normals, normals[k]]),
            mu,
            hint.assignment,
        )
        res = solve_pinocchio(
            hand,
            targets,
            obstacle=polyhedron.mesh,
            tolerances=IKTolerances(),
            rng=rng,
            max_starts=1,
            max_iterations=SETTLE_ITERATIONS,
            start=q,
        )
        q = _q_of(pm, res)
        if res.feasible:
            face = int(polyhedron.locate(points[k][None])[1][0])
            settled = replace(hint, fourth=points[k].copy(), fourth_face=face, q=q)
            return settled, [points[i] for i in tried]
    return None, [points[i] for i in tried]


class _PalmScreens:
    """Free-finger screens from several palm poses, as one ``accept`` filter.

    The first screens hold the palm where the hint and its alternates (the
    same initial grasp held with other finger pairs) put it. While the points
    accepted so far cover fewer than ``2 top`` cells of the selection
    spacing, the free finger is settled (:func:`_settle`, from the last
    settled configuration) on a drawn point at least ``SETTLE_SPREAD_M`` from
    the points tried before, and that configuration adds a screen; at most
    ``SETTLE_SPOTS`` times. A point is
    accepted when one screen accepts it; :meth:`free_for` tells which.
    """

    def __init__(
        self,
        polyhedron: Polyhedron,
        hand: Hand,
        mu: float,
        hint: HandInitial,
        alternates: tuple[HandInitial, ...],
        spacing: float,
        top: int,
        rng: np.random.Generator,
    ) -> None:
        self.polyhedron, self.hand, self.mu, self.hint = polyhedron, hand, mu, hint
        self.spacing, self.top, self.rng = spacing, top, rng
        self.planes = _convex_planes(polyhedron)
        self.frees = [_FreeFinger(hand, h, mu, spacing, self.planes) for h in (hint, *alternates)]
        self.settled: list[HandInitial] = []
        #: Accepted point (its bytes) -> the screen that accepted it first, and its joints.
        self.memo: dict[bytes, tuple[_FreeFinger, np.ndarray]] = {}

    def _add(
        self, free: _FreeFinger, points: np.ndarray, normals: np.ndarray, ok: np.ndarray
    ) -> None:
        """Screen with ``free``; remember it (and the joints) for points it accepts first."""
        got, joints = free.screen(points, normals)
        for k in np.flatnonzero(got & ~ok):
            self.memo[points[k].tobytes()] = (free, joints[k])
        ok |= got

    def accept(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        ok = np.zeros(len(points), dtype=bool)
        for free in self.frees:
            self._add(free, points, normals, ok)
        gap = SCREEN_SPACING * self.polyhedron.size
        far = (
            np.linalg.norm(points[:, None] - self.hint.contacts[None], axis=2).min(axis=1)
            >= self.spacing
        )
        spots: list[np.ndarray] = []
        for _ in range(SETTLE_SPOTS):
            cells = len(np.unique(np.floor(points[ok] / gap), axis=0)) if ok.any() else 0
            if cells >= 2 * self.top:
                break
            free = far.copy()
            for spot in spots:
                free &= np.linalg.norm(points - spot, axis=1) >= SETTLE_SPREAD_M
            if not free.any():
                break
            idx = np.flatnonzero(free)
            # Walk on from the last settled configuration.
            start = self.settled[-1] if self.settled else self.hint
            settled, tried = _settle(
                self.polyhedron, self.hand, self.mu, start, points[idx], normals[idx], self.rng
            )
            spots.extend(tried)
            if settled is None:
                continue
            self.settled.append(settled)
            screen = _FreeFinger(self.hand, settled, self.mu, self.spacing, self.planes)
            self.frees.append(screen)
            self._add(screen, points, normals, ok)
        return ok

    def free_for(
        self, point: np.ndarray, normal: np.ndarray
    ) -> tuple[_FreeFinger, np.ndarray | None]:
        """The first screen that accepted a contact and its grid joints (first screen, None)."""
        hit = self.memo.get(np.asarray(point, dtype=float).tobytes())
        if hit is not None:
            return hit
        for free in self.frees:
            ok, joints = free.screen(point[None], normal[None])
            if ok[0]:
                return free, joints[0]
        return self.frees[0], None


def _hinted_candidates(
    polyhedron: Polyhedron,
    hand: Hand,
    mu: float,
    regions: RegionSet,
    hint: HandInitial,
    alternates: tuple[HandInitial, ...],
    top: int,
    spacing: float,
    gen: np.random.Generator,
) -> tuple[HandInitial, list[tuple[Candidate, tuple[_FreeFinger, np.ndarray | None]]]]:
    """P4 candidates the hint's free finger touches, each with the screen that passed it.

    The region points that one of the :class:`_PalmScreens` accepts are
    chosen by the §II-C score (:func:`~handgrasp.selection.select_candidates`).
    Returns the hint to order the other candidates by: the first settled
    configuration when there is one (its fourth contact is a feasible P4),
    else ``hint``.
    """
    seed = int(gen.integers(2**63))
    screens = _PalmScreens(
        polyhedron, hand, mu, hint, alternates, spacing, top, np.random.default_rng(seed)
    )
    near = select_candidates(
        regions,
        top,
        rng=np.random.default_rng(seed),
        samples_per_region=SCREEN_SAMPLES_PER_REGION,
        min_spacing=SCREEN_SPACING * polyhedron.size,
        accept=screens.accept,
    )
    pairs = [
        (c, screens.free_for(c.point, np.asarray(polyhedron.normals[c.face], dtype=float)))
        for c in near
    ]
    return (screens.settled[0] if screens.settled else hint), pairs


@dataclass
class _Candidates:
    """The P4 candidates chosen for one initial grasp, with what their IK needs."""

    regions: RegionSet
    chosen: list[Candidate]
    hint: HandInitial | None
    free_finger: _FreeFinger | None
    free_of: dict[int, tuple[_FreeFinger, np.ndarray | None]]
    #: Candidates that passed the free-finger screen (the hint's own fourth included).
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
    free_finger: _FreeFinger | None = None
    free_of: dict[int, tuple[_FreeFinger, np.ndarray | None]] = {}
    if hint is not None:
        hint, screened = _hinted_candidates(
            polyhedron, hand_model, mu, regions, hint, alternates, top, spacing, gen
        )
        near = [c for c, _f in screened]
        free_of = {id(c): f for c, f in screened}
        free_finger = _FreeFinger(hand_model, hint, mu, spacing, _convex_planes(polyhedron))
    first = _hint_candidate(regions, hint) if hint is not None else None
    # The unscreened candidates are only needed to fill the list.
    filled = len(near) + (first is not None) >= top
    pool = [] if filled else select_candidates(regions, 4 * top, rng=sel_rng)
    if hint is not None:
        # Then the others, nearest to the hand's fourth finger first (stable: ties
        # keep score order).
        gap = [float(np.linalg.norm(c.point - hint.fourth)) for c in pool]
        pool = [pool[i] for i in np.argsort(gap, kind="stable")]
    pool = [*near, *pool]
    if first is not None:
        pool = [first, *pool]
    chosen = [c for c in pool if np.linalg.norm(init_pts - c.point, axis=1).min() >= spacing]
    # Unscreened candidates miss more often: verify one extra per unscreened
    # candidate in the first ``top`` (the ranking keeps ``top``).
    screened_ids = {id(c) for c in near}
    if first is not None:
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

    Held initial grasps (``_Held``) are instead compared by their number of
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
        if isinstance(initial, _Held):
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
        if not isinstance(initial, _Held):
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
