"""Ranking four-finger gaiting grasps: the documented quality, epsilon and order.

The pipeline that produces the grasps is :mod:`handgrasp.planning`
(:func:`plan` is re-exported here for compatibility).

Order. Grasps the hand reaches come first; then gaiting grasps (at least three
liftable contacts) before the others; then by IK badness (0 for reached
grasps), decreasing ``quality`` (below) and candidate index (a stable,
worker-independent tie break). Within that order the ranking prefers spread:
:func:`rank_grasps` takes, one at a time, the first grasp whose group (P4
face, finger assignment, lift set) has been taken least often so far, so the
top of a ranking shows different faces, assignments and lift sets before it
repeats one. A grasp is a **duplicate** of a better one when both have the same
finger assignment and every contact lies closer than :data:`DUPLICATE_DISTANCE_M`
to its counterpart; duplicates follow every distinct grasp, so ``top=K`` gives
K distinct grasps whenever K distinct ones were verified (the planner also
keeps its candidates that far apart).

The quality, in [0, 1], is a weighted mean of normalised margins::

    quality = 0.35 fc + 0.25 score + 0.2 pad + 0.1 clearance + 0.1 joints
    fc        = clip(worst FC margin over the lift subsets / alpha, 0, 1)
    score     = the paper's §II-C selection score (in (0, 1])
    pad       = clip((alpha - largest pad angle) / alpha, 0, 1)
    clearance = clip(1 + hand-object distance / 1 mm, 0, 1)   (1 without a mesh)
    joints    = clip(joint-limit margin / 0.2 rad, 0, 1)

with ``alpha = atan(mu)``. The force-closure margin gets the largest weight
because it is what finger gaiting relies on; the IK terms separate grasps
that are equally good on the object.

Ferrari-Canny epsilon (reported in ``quality``, not weighted). The L1 grasp
wrench space is the convex hull of the primitive wrenches
``(f, (p - c) x f / L)`` of every contact, ``f`` the
:data:`EPSILON_EDGES` edges of the pyramid inscribed in the friction cone
with unit normal component (the contact normal forces sum to at most 1),
``c`` the object's centre of mass and ``L`` the torque length (the largest
distance of an object vertex from ``c``). Epsilon is the radius of the
largest ball about the origin inside that hull (qhull through scipy), 0
when the origin is not strictly inside. ``quality["epsilon"]`` is that of
the four-finger grasp, ``quality["epsilon_without_P<l>"]`` that of each
promised triple (contact ``l``, 1-based, lifted) and
``quality["epsilon_lift_min"]`` the smallest of those (0 without a lift).
They are computed for the grasps the hand reaches (NaN, ``null`` in JSON,
for the others: about 5 ms of qhull per grasp is not spent on grasps that
are not realisable).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from handgrasp.cones import cross
from handgrasp.hand_grasps import (
    HandInitial,
    find_hand_initial_grasps,
    hold_initial_grasp,
    reach_initial_grasp,
    sample_hand_grasps,
)
from handgrasp.hands import Hand
from handgrasp.ik.result import IKResult
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import RegionSet
from handgrasp.selection import Candidate

__all__ = [
    "DEFAULT_TOP",
    "DUPLICATE_DISTANCE_M",
    "EPSILON_EDGES",
    "HandInitial",
    "Plan",
    "RankedGrasp",
    "distinct_reached",
    "duplicate_of",
    "epsilon_l1",
    "find_hand_initial_grasps",
    "grasp_quality",
    "hold_initial_grasp",
    "order_grasps",
    "plan",  # noqa: F822 (lazy, see __getattr__)
    "primitive_wrenches",
    "rank_grasps",
    "reach_initial_grasp",
    "sample_hand_grasps",
    "with_epsilons",
]

#: Kept importable from here for compatibility; lives in :mod:`handgrasp.planning`
#: (imported lazily: the planning module imports this one).
_MOVED = {"plan": "handgrasp.planning"}


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
#: Two grasps with the same finger assignment whose contacts all lie within
#: this distance [m] of each other are the same grasp for the ranking (a few
#: millimetres: less than half the Allegro's 12 mm fingertip radius).
DUPLICATE_DISTANCE_M = 0.005
#: Edges of the pyramid inscribed in each friction cone for the epsilon metric.
EPSILON_EDGES = 8
#: Epsilon values below this are reported as 0 (qhull's joggled input moves
#: points by about 1e-11); also the relative singular value of a flat hull.
EPSILON_FLOOR = 1e-9


def default_workers() -> int:  # also :func:`handgrasp.planning.default_workers`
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

    @staticmethod
    def unranked(
        candidate: int,
        contacts: np.ndarray,
        normals: np.ndarray,
        lift: tuple[int, ...],
        subset_margins: tuple[float, ...],
        ik: IKResult,
        score: float,
        mu: float,
    ) -> RankedGrasp:
        """A grasp before ranking (rank 0), its quality from :func:`grasp_quality`."""
        worst = min((subset_margins[i] for i in lift), default=-math.inf)
        quality = grasp_quality(ik, worst, score, mu)
        return RankedGrasp(0, candidate, contacts, normals, lift, subset_margins, ik, quality)  # type: ignore[arg-type]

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
# Ferrari-Canny epsilon.
# --------------------------------------------------------------------------- #


def primitive_wrenches(
    points: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    centre: npt.ArrayLike,
    length: float,
    edges: int = EPSILON_EDGES,
) -> np.ndarray:
    """Primitive contact wrenches ``(f, (p - c) x f / L)``, shape (k * edges, 6).

    Parameters
    ----------
    points : array-like, shape (k, 3)
        Contact points [m].
    normals : array-like, shape (k, 3)
        Outward unit normals; the forces push along ``-n``.
    mu : float
        Friction coefficient; ``f = -n + mu (cos t u + sin t v)`` for the
        ``edges`` angles ``t = 2 pi j / edges`` (the pyramid inscribed in the
        cone, unit normal component); ``u`` is the tangential direction
        towards ``centre`` (else towards the contacts' centroid), ``v = n x u``.
    centre : array-like, shape (3,)
        Torque reference point ``c`` [m].
    length : float
        Torque length ``L`` [m]: torques are divided by it (dimensionless wrenches).
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    c = np.asarray(centre, dtype=float)
    u = np.zeros_like(n)
    # The first pyramid edge leans towards the centre (else towards the contacts'
    # centroid, else a fixed axis): a choice that moves with the object, so the
    # linearised epsilon is invariant under rigid motions.
    # (The later choices are only formed for contacts the earlier ones left unset.)
    unset = np.ones(len(n), dtype=bool)
    for kind in range(3):
        if kind == 0:
            toward = c - p
        elif kind == 1:
            toward = p.mean(axis=0) - p
        else:
            toward = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        t_part = toward - np.einsum("ij,ij->i", toward, n)[:, None] * n
        size = np.linalg.norm(t_part, axis=1)
        todo = unset & (size > 1e-9 * max(float(length), 1e-12))
        u[todo] = t_part[todo] / size[todo, None]
        unset &= np.linalg.norm(u, axis=1) == 0.0
        if not unset.any():
            break
    v = cross(n, u)
    t = 2.0 * math.pi * np.arange(int(edges)) / int(edges)
    f = -n[:, None] + mu * (
        np.cos(t)[None, :, None] * u[:, None] + np.sin(t)[None, :, None] * v[:, None]
    )
    r = p - np.asarray(centre, dtype=float)
    out = np.empty((*f.shape[:2], 6))
    out[..., :3] = f
    out[..., 3:] = cross(np.broadcast_to(r[:, None], f.shape), f)
    out[..., 3:] /= float(length)
    return out.reshape(-1, 6)


def epsilon_l1(
    points: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    centre: npt.ArrayLike,
    length: float,
    edges: int = EPSILON_EDGES,
) -> float:
    """Ferrari-Canny L1 epsilon: the largest ball about 0 in the hull of the primitive wrenches.

    The hull of :func:`primitive_wrenches` is built by qhull (scipy); each
    facet ``a . w + b <= 0`` (``|a| = 1``) is at distance ``-b`` from the
    origin, and epsilon is the smallest of those. Returns 0 when the origin
    is not strictly inside (no force closure of the linearised cones) or the
    hull is flat (fewer than six independent wrenches), and below
    :data:`EPSILON_FLOOR` (the size of qhull's joggle). Dimensionless
    (forces per unit normal force, torques divided by ``length``).
    """
    w = primitive_wrenches(points, normals, mu, centre, length, edges)
    sv = np.linalg.svd(w, compute_uv=False)
    if len(sv) < 6 or sv[5] <= EPSILON_FLOOR * sv[0]:
        return 0.0  # the wrenches span less than R^6: a flat hull
    equations = _hull_equations(w)
    if equations is None:
        return 0.0
    eps = float(np.min(-equations[:, -1]))
    return eps if eps > EPSILON_FLOOR else 0.0


#: Read only the hull's facet planes from scipy's qhull wrapper (no volume and
#: area, which ``ConvexHull`` also computes at a cost in 6-D);
#: False, or a scipy without that wrapper, builds a ``ConvexHull``. Both run
#: the same qhull on the same points and options, so the planes are the same.
HULL_PLANES_ONLY = True


def _hull_equations(w: np.ndarray) -> np.ndarray | None:
    """The facet planes ``[a, b]`` (``a . x + b <= 0`` inside, ``|a| = 1``) of the
    convex hull of the rows of ``w`` by qhull with joggled input, None on a qhull error.

    Joggled input (QJ): about twice as fast as exact merging in 6-D, and the
    joggle (~1e-11 relative) is far below any difference that matters.
    """
    from scipy.spatial import ConvexHull, QhullError

    points = np.ascontiguousarray(w, dtype=float)
    qhull = _qhull_class() if HULL_PLANES_ONLY else None
    try:
        if qhull is None:
            return ConvexHull(points, qhull_options="QJ").equations  # type: ignore[no-any-return]
        # What ConvexHull(points, qhull_options="QJ") runs; its planes only.
        try:
            run = qhull(b"i", points, b"QJ", required_options=b"Qt")
        except TypeError:  # pragma: no cover - another signature of the private class
            return ConvexHull(points, qhull_options="QJ").equations  # type: ignore[no-any-return]
        try:
            run.triangulate()
            return run.get_simplex_facet_array()[2]  # type: ignore[no-any-return]
        finally:
            run.close()
    except (QhullError, ValueError):
        return None


def _qhull_class() -> Any:
    """scipy's qhull wrapper class behind ``ConvexHull`` (private; None if absent)."""
    try:
        from scipy.spatial._qhull import _Qhull
    except ImportError:  # pragma: no cover - another scipy layout
        return None
    return _Qhull


def torque_length(vertices: npt.ArrayLike, centre: npt.ArrayLike) -> float:
    """The epsilon torque length [m]: the largest distance of a vertex from ``centre``."""
    d = np.asarray(vertices, dtype=float) - np.asarray(centre, dtype=float)
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d))))


def _epsilon_cached(
    points: np.ndarray,
    normals: np.ndarray,
    mu: float,
    centre: np.ndarray,
    length: float,
    cache: dict[bytes, float],
) -> float:
    key = np.ascontiguousarray(points).tobytes() + np.ascontiguousarray(normals).tobytes()
    if key not in cache:
        cache[key] = epsilon_l1(points, normals, mu, centre, length)
    return cache[key]


def epsilon_terms(
    g: RankedGrasp,
    mu: float,
    centre: np.ndarray,
    length: float,
    cache: dict[bytes, float] | None = None,
) -> dict[str, float]:
    """The ``epsilon*`` quality keys of a grasp (see the module docstring).

    ``cache`` (contacts -> epsilon) shares the initial triple's value between grasps.
    """
    cache = {} if cache is None else cache
    out = {"epsilon": _epsilon_cached(g.contacts, g.normals, mu, centre, length, cache)}
    lifts = []
    for k in g.lift:
        rest = [i for i in range(4) if i != k]
        e = _epsilon_cached(g.contacts[rest], g.normals[rest], mu, centre, length, cache)
        out[f"epsilon_without_P{k + 1}"] = e
        lifts.append(e)
    out["epsilon_lift_min"] = min(lifts, default=0.0)
    return out


# --------------------------------------------------------------------------- #
# Order.
# --------------------------------------------------------------------------- #


def duplicate_of(g: RankedGrasp, others: Sequence[RankedGrasp]) -> int | None:
    """Index in ``others`` of a grasp ``g`` duplicates (see :data:`DUPLICATE_DISTANCE_M`)."""
    for i, h in enumerate(others):
        if dict(g.ik.assignment) != dict(h.ik.assignment):
            continue
        gap = np.linalg.norm(np.asarray(g.contacts) - np.asarray(h.contacts), axis=1)
        if float(gap.max()) < DUPLICATE_DISTANCE_M:
            return i
    return None


def distinct_reached(grasps: Sequence[RankedGrasp]) -> int:
    """How many reached grasps of ``grasps`` are distinct (none duplicates an earlier one)."""
    kept: list[RankedGrasp] = []
    for g in grasps:
        if g.feasible and duplicate_of(g, kept) is None:
            kept.append(g)
    return len(kept)


def rank_grasps(
    grasps: Sequence[RankedGrasp],
    top: int,
    *,
    faces: Sequence[int],
    mu: float,
    centre: npt.ArrayLike,
    length: float,
) -> tuple[RankedGrasp, ...]:
    """The first ``top`` grasps in the documented order, ranked 1.., with their epsilons
    (:func:`order_grasps`, then :func:`with_epsilons`)."""
    return with_epsilons(order_grasps(grasps, top, faces=faces), mu, centre, length)


def order_grasps(
    grasps: Sequence[RankedGrasp], top: int, *, faces: Sequence[int]
) -> tuple[RankedGrasp, ...]:
    """The first ``top`` grasps in the documented order, ranked 1.., without epsilons.

    Sorted by the order key; within each tier (reached, gaiting) the
    distinct grasps are taken with preference for spread (module
    docstring), then that tier's duplicates in key order.
    ``faces[g.candidate]`` is the face of each grasp's P4. The order does
    not depend on the epsilons, which :func:`with_epsilons` adds.
    """
    ordered = sorted(grasps, key=_sort_key)
    distinct: list[RankedGrasp] = []
    dupes: list[RankedGrasp] = []
    for g in ordered:
        (dupes if duplicate_of(g, distinct) is not None else distinct).append(g)

    def group(g: RankedGrasp) -> tuple[Any, ...]:
        return (int(faces[g.candidate]), tuple(sorted(g.ik.assignment.items())), g.lift)

    kept: list[RankedGrasp] = []
    counts: dict[tuple[Any, ...], int] = {}
    for tier in dict.fromkeys(_sort_key(g)[:2] for g in ordered):
        remaining = [g for g in distinct if _sort_key(g)[:2] == tier]
        while remaining:
            # The first (in key order) of the least used groups.
            pick = min(range(len(remaining)), key=lambda i: counts.get(group(remaining[i]), 0))
            key = group(remaining[pick])
            counts[key] = counts.get(key, 0) + 1
            kept.append(remaining.pop(pick))
        kept.extend(g for g in dupes if _sort_key(g)[:2] == tier)
    return tuple(replace(g, rank=i + 1) for i, g in enumerate(kept[: int(top)]))


def with_epsilons(
    grasps: Sequence[RankedGrasp], mu: float, centre: npt.ArrayLike, length: float
) -> tuple[RankedGrasp, ...]:
    """``grasps`` with their ``epsilon*`` quality keys (NaN for unreached grasps).

    Grasps that already carry them are returned as they are, so a plan's
    epsilons are computed once, for the grasps it returns, not for the
    rankings a planner compares and discards on the way.
    """
    c = np.asarray(centre, dtype=float)
    cache: dict[bytes, float] = {}
    unreached = {"epsilon": math.nan, "epsilon_lift_min": math.nan}
    return tuple(
        g
        if "epsilon" in g.quality
        else replace(
            g,
            quality={
                **g.quality,
                **(epsilon_terms(g, mu, c, length, cache) if g.feasible else unreached),
            },
        )
        for g in grasps
    )
