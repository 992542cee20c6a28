"""Initial three-contact grasps chosen for a hand.

- :func:`find_hand_initial_grasps`: force-closure triples from the object's
  geometry whose contacts a hand can touch together (spacing, span, a thumb
  opposing two side-by-side fingers), by friction-angle margin;
- :func:`hold_initial_grasp`: the hand holding such a triple with the thumb
  and two fingers (a three-finger IK, the fourth finger free), one
  :class:`HandInitial` per finger pair that does;
- :func:`sample_hand_grasps`: hand-first, initial grasps taken from
  four-finger configurations the IK verified on the object (for objects whose
  geometric triples the hand cannot form).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import trimesh

from handgrasp._fc3 import compiled
from handgrasp._nearest import _boxes, first_minimum, measure_pairs
from handgrasp._validate import as_mu
from handgrasp.closure import force_closure_triples, proposition1
from handgrasp.exceptions import DegenerateContactsError, InvalidArgumentError, MeshError
from handgrasp.hands import Hand
from handgrasp.ik.result import IKResult
from handgrasp.polyhedron import Polyhedron

__all__ = [
    "DEFAULT_SPAN_M",
    "TRIPLE_POOL",
    "WIDE_SPAN_M",
    "HandInitial",
    "configuration_of",
    "find_hand_initial_grasps",
    "finger_cosines",
    "finger_spacing",
    "hold_initial_grasp",
    "reach_initial_grasp",
    "rigid_fit_residuals",
    "sample_hand_grasps",
    "touchable_triangles",
]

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
#: Pad fit: triangles with the smallest bounds measured first (their best bounds the rest).
_PAD_FIT_FIRST = 8
#: Pad fit: at most this many (fingertip, triangle) pairs are all measured, without bounds.
_PAD_FIT_ALL = 512
#: Touchability: the sample points of a triangle, barycentric (the centroid and the
#: points halfway from it to each corner).
_TOUCH_SAMPLES = np.array(
    [[1 / 3, 1 / 3, 1 / 3], [2 / 3, 1 / 6, 1 / 6], [1 / 6, 2 / 3, 1 / 6], [1 / 6, 1 / 6, 2 / 3]]
)
#: Hand-first search: the contacts a slide ends on are judged (force-closure triple,
#: a new face triple) before its final descent, which runs only when they would be
#: kept; the grasps found are the same as judging them after it (tested).
SLIDE_PRECHECK = True
#: Hand-first search: a placement whose first pad-fit contacts (before any IK) hold
#: no triple of contacts the finger spacing apart that is force closure with
#: ``SLIDE_SCREEN_MU`` times the friction coefficient is not slid (the IK would
#: slide its contacts towards faces that give no grasp). It still counts as a
#: placement tried (``give_up``, ``more``): the placements slid are slid exactly as
#: without the screen, so the search finds what it finds without it, less the
#: grasps of the placements not slid. In one-off searches on the meshes of
#: ``benchmarks/bench_plan.py`` the screen at 1.5 x mu lost none of the grasps found
#: without it and skipped about half of the placements, where 1.0 x mu lost some
#: (their first contacts closing only with more friction); ``bench_plan_seeds.py``
#: gives the same plans with it. False: every placement tried is slid.
SLIDE_SCREEN = True
SLIDE_SCREEN_MU = 1.5
#: Hand-first search: DLS iterations per sliding round, and of the final round.
SLIDE_ITERATIONS = 8
SLIDE_FINAL_ITERATIONS = 120
#: Hand-first search: a sliding round that leaves the configuration exactly as it
#: was (a fixed point of fit-then-descend: the fit depends only on the configuration
#: and the descent is deterministic) ends the free rounds; the final round runs next.
#: The result is the same as running every round (tested), at a fraction of the cost.
SLIDE_FIXED_POINT = True
#: Hand-first search: back-off step [m] and largest number of steps.
BACKOFF_STEP_M = 0.005
BACKOFF_STEPS = 40
#: Hand-first search: distance [m] a contact is moved into its face's interior.
CONTACT_INSET_M = 2e-4
#: Hand-first search: initial contacts the four-contact grasp must let lift.
MIN_INITIAL_LIFTS = 0


def finger_spacing(hand: Hand) -> float:
    """Smallest distance [m] between two contacts of different fingers: 2.5 tip radii.

    Two fingertip spheres touching a flat face cannot be closer than 2 radii;
    the links behind them are wider (on the Allegro, distal links of adjacent
    fingers collide at 28 mm between their axes), hence the extra half radius.
    The IK's finger-finger collision test has the last word either way.
    """
    return 2.5 * hand.tip_radius


def configuration_of(pm: Any, res: IKResult) -> np.ndarray:
    """The Pinocchio configuration of an IK result."""
    import pinocchio as pin

    w, x, y, z = res.palm_quaternion_wxyz
    palm = pin.XYZQUATToSE3(np.r_[res.palm_position, x, y, z, w])
    return np.asarray(pm.q_from_joints(palm, dict(res.joints)))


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
    with_faces: bool = False,
) -> list[Any]:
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
        Up to ``count`` contact triples [m] (empty when none qualifies); with
        ``with_faces``, :class:`~handgrasp.initial.InitialGrasp` values that also
        carry each contact's face (the one it was sampled on), normals and margin.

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
    spaced = (d.min(axis=1) >= finger_spacing(hand)) & (d.max(axis=1) <= span)
    # The normal tests below only for the spaced triples (the same answers per triple).
    triples, face_triples = triples[spaced], face_triples[spaced]
    # A thumb opposing two fingers: some contact whose normal is at least 120 deg
    # from the other two normals.
    cos, opposed, thumb = _thumb_opposition(polyhedron.normals[face_triples])
    keep = opposed.min(axis=1) <= -0.5
    # The two fingers facing the thumb sit side by side, as on a human or
    # Allegro hand: their normals within 60 deg and their contacts at most
    # three fingertip spacings apart (fingers are nearly parallel).
    rows = np.arange(len(triples))
    fi, fj = _OTHERS[thumb, 0], _OTHERS[thumb, 1]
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
    out: list[Any] = []
    seen: set[tuple[int, ...]] = set()
    margin_of = dict(zip(idx.tolist(), margins.tolist(), strict=True))
    for k in order:
        key = tuple(sorted(face_triples[k].tolist()))
        if key in seen:
            continue
        seen.add(key)
        if with_faces:
            from handgrasp.initial import InitialGrasp

            out.append(InitialGrasp(triples[k], face_triples[k], normals[k], margin_of[int(k)]))
        else:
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
    deadline: float = math.inf,
    progress: Callable[[int, int], None] | None = None,
    give_up: int | None = None,
    more: int | None = None,
    tally: dict[str, int] | None = None,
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
       contacts move to the surface point that best fits each fingertip;
       not those whose first contacts hold no triple that is force closure
       with more friction: :data:`SLIDE_SCREEN`), and kept when the IK's
       feasibility test (default tolerances, hand-object and finger-finger
       collisions) passes for the final contacts
       (a slide whose contacts step 3 would discard, or whose triple's faces
       were found already, ends before its final collision descent:
       :data:`SLIDE_PRECHECK`, the same grasps at a fraction of the cost);
    3. of each kept configuration, the thumb with the two other fingers
       whose contacts are exactly force closure with the largest margin is the
       initial grasp, the last finger's contact the P4 hint.

    Stops after ``count`` grasps on distinct face triples, when
    ``time.perf_counter()`` passes ``deadline``, or (``give_up``, optional)
    when the ``give_up`` best-fitting placements tried gave no grasp at all
    (the placements are tried best fit first, so the rest fit worse), or
    (``more``, optional) when the ``more`` placements tried after the last
    grasp found gave no other; ordered by margin.
    ``progress(done, refine)`` is called after each placement tried.
    With :data:`SLIDE_SCREEN`, a placement whose first contacts (fitted to the
    surface before any IK) hold no spaced triple that is force closure with
    :data:`SLIDE_SCREEN_MU` times ``mu`` is tried without being slid.
    ``tally`` (optional) receives the counts ``tried``, ``slid`` and
    ``screened`` (placements tried but not slid).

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
    if give_up is not None and int(give_up) < 1:
        raise InvalidArgumentError("give_up", give_up, "a positive integer or None")
    if more is not None and int(more) < 1:
        raise InvalidArgumentError("more", more, "a positive integer or None")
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
    offset = _back_off(polyhedron.mesh, rot, trans, body, approach, centres.shape[1])
    trans = trans - offset[:, None] * approach
    world_c = np.einsum("nij,nkj->nki", rot, centres) + trans[:, None]
    world_a = np.einsum("nij,nkj->nki", rot, axes)
    closest, faces = _Surface.of(polyhedron).nearest(world_c.reshape(-1, 3))
    nrm = polyhedron.normals[faces.reshape(n, 4)]
    err = np.linalg.norm(world_c - (closest.reshape(n, 4, 3) + radii[None, :, None] * nrm), axis=2)
    angle = np.arccos(np.clip(np.einsum("nkd,nkd->nk", world_a, -nrm), -1.0, 1.0))
    order = np.argsort(err.max(axis=1) + PAD_FIT_M_PER_RAD * angle.max(axis=1), kind="stable")
    spacing = finger_spacing(hand)
    trip_roles = [(thumb, others[a], others[b]) for a, b in ((0, 1), (1, 2), (0, 2))]
    out: list[HandInitial] = []
    seen: set[tuple[int, ...]] = set()
    chosen: list[Any] = [None]
    last_found = 0  # the slid placement (1-based) that gave the last grasp

    counts = {"tried": 0, "slid": 0, "screened": 0}

    def screen(pts: np.ndarray, nrm: np.ndarray) -> bool:
        # Whether the first contacts of a slide hold a triple closing with more friction.
        tri_pts, tri_nrm = _triples(pts, nrm, trip_roles)
        ok = bool(_closing_triples(SLIDE_SCREEN_MU * mu, tri_pts, tri_nrm, spacing).any())
        counts["screened"] += not ok
        return ok

    def accept(pts: np.ndarray, nrm: np.ndarray, faces: np.ndarray) -> bool:
        # What the loop keeps of a slide's contacts, decided before its final descent
        # (the contacts do not change in it): without a triple, or with one already
        # found, the descent is not run.
        chosen[0] = _choose_triple(polyhedron, mu, pts, nrm, faces, trip_roles, spacing)
        return chosen[0] is not None and chosen[0][3] not in seen

    for done, k in enumerate(order[: int(refine)], start=1):
        if time.perf_counter() >= deadline:
            break
        if give_up is not None and done > give_up and not out:
            break
        if more is not None and out and done > last_found + more:
            break
        if progress is not None:
            progress(done, int(refine))
        counts["tried"] = done
        found = _slide_to_surface(
            polyhedron, hand, mu, rot[k], trans[k], joints[k], rounds,
            accept=accept if SLIDE_PRECHECK else None,
            **({"screen": screen} if SLIDE_SCREEN else {}),
        )  # fmt: skip
        if found is None:
            continue
        slid, nrm4, faces4, q = found
        choice = (
            chosen[0]
            if SLIDE_PRECHECK
            else _choose_triple(polyhedron, mu, slid, nrm4, faces4, trip_roles, spacing)
        )
        if choice is None or choice[3] in seen:
            continue
        pts4, j, margins, key = choice
        seen.add(key)
        last_found = done
        tri = trip_roles[j]
        tri_pts = pts4[list(tri)]
        fourth = next(i for i in range(4) if i not in tri)
        out.append(
            HandInitial(
                contacts=tri_pts.copy(),
                normals=nrm4[list(tri)].copy(),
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
    counts["slid"] = counts["tried"] - counts["screened"]
    if tally is not None:
        tally.update(counts)
    out.sort(key=lambda h: -h.margin)
    return out


#: Hand-first back-off: the sphere centres of a placement are tested for containment
#: first, and its joint origins only when none of its centres is inside (in the same
#: containment call as the next placements' centres, so there are about as many calls
#: as back-off steps). A placement moves when any of its points is inside, and the
#: containment test is per point, so the offsets are those of testing every point at
#: each step (tested); the centres start at the object's centroid, so most placements
#: are decided by their four centres. False: every point tested at each step.
BACKOFF_CENTRES_FIRST = True


def _back_off(
    mesh: trimesh.Trimesh,
    rot: np.ndarray,
    trans: np.ndarray,
    body: np.ndarray,
    approach: np.ndarray,
    first: int,
) -> np.ndarray:
    """Per placement, the offset [m] along ``-approach`` at which none of its ``body``
    points (palm frame, (n, k, 3); the first ``first`` of them tested first, see
    :data:`BACKOFF_CENTRES_FIRST`) is inside ``mesh``: :data:`BACKOFF_STEP_M` steps
    while one is, at most :data:`BACKOFF_STEPS` tests. Shape (n,)."""
    n = len(body)
    offset = np.zeros(n)

    def world(rows: np.ndarray) -> np.ndarray:
        return (
            np.einsum("nij,nkj->nki", rot[rows], body[rows])
            + (trans[rows] - offset[rows, None] * approach[rows])[:, None]
        )

    if not BACKOFF_CENTRES_FIRST:
        todo = np.arange(n)
        for _ in range(BACKOFF_STEPS):
            pts = world(todo)
            todo = todo[mesh.contains(pts.reshape(-1, 3)).reshape(len(todo), -1).any(axis=1)]
            if not len(todo):
                break
            offset[todo] += BACKOFF_STEP_M
        return offset
    tests = np.zeros(n, dtype=int)
    heads = np.arange(n)  # placements whose centres are tested next, at their offset
    tails = np.arange(0)  # placements whose other points are, at the same offset
    while len(heads) or len(tails):
        pts_h = world(heads)[:, :first].reshape(-1, 3)
        pts_t = world(tails)[:, first:].reshape(-1, 3)
        inside = np.asarray(mesh.contains(np.concatenate([pts_h, pts_t])), dtype=bool)
        in_h = inside[: len(pts_h)].reshape(len(heads), first).any(axis=1)
        in_t = inside[len(pts_h) :].reshape(len(tails), -1 if len(tails) else 0).any(axis=1)
        moved = np.sort(np.concatenate([heads[in_h], tails[in_t]]))
        tails = heads[~in_h]
        tests[moved] += 1
        offset[moved] += BACKOFF_STEP_M
        heads = moved[tests[moved] < BACKOFF_STEPS]
    return offset


def _triples(
    pts4: np.ndarray, nrm4: np.ndarray, trip_roles: list[tuple[int, int, int]]
) -> tuple[np.ndarray, np.ndarray]:
    """The contacts and normals of each triple of ``trip_roles``, shape (t, 3, 3) each."""
    tri_pts = np.stack([pts4[list(t)] for t in trip_roles])
    tri_nrm = np.stack([nrm4[list(t)] for t in trip_roles])
    return tri_pts, tri_nrm


def _closing_triples(
    mu: float, tri_pts: np.ndarray, tri_nrm: np.ndarray, spacing: float
) -> np.ndarray:
    """Per triple: its contacts ``spacing`` apart and exactly force closure.

    (Both tests reject; the cheaper one, most often failing, first.)
    """
    d = np.linalg.norm(tri_pts[:, [0, 0, 1]] - tri_pts[:, [1, 2, 2]], axis=2)
    ok: np.ndarray = d.min(axis=1) >= spacing
    if ok.any():
        ok &= force_closure_triples(tri_pts, tri_nrm, mu, margin=False).is_force_closure
    return ok


def _choose_triple(
    polyhedron: Polyhedron,
    mu: float,
    pts4: np.ndarray,
    nrm4: np.ndarray,
    faces4: np.ndarray,
    trip_roles: list[tuple[int, int, int]],
    spacing: float,
) -> tuple[np.ndarray, int, np.ndarray, tuple[int, ...]] | None:
    """The initial triple :func:`sample_hand_grasps` takes of four slid contacts, or None.

    Returns the contacts moved :data:`CONTACT_INSET_M` into their faces, the
    index of the chosen triple in ``trip_roles``, the triples' margins and
    the chosen triple's sorted faces (None when a moved contact leaves its
    face, no triple is force closure with contacts ``spacing`` apart, or the
    chosen one lets fewer than :data:`MIN_INITIAL_LIFTS` initial contacts lift).
    """
    pts4 = np.array(pts4, dtype=float)
    # Move each contact 0.2 mm into its face, so that the closest face (the
    # one the regions snap to) is the face whose normal the IK used.
    surface = _Surface.of(polyhedron)
    for i, f in enumerate(faces4):
        towards = surface.centroid(int(f)) - pts4[i]
        pts4[i] = pts4[i] + CONTACT_INSET_M * towards / max(np.linalg.norm(towards), 1e-12)
    tri_pts, tri_nrm = _triples(pts4, nrm4, trip_roles)
    ok = _closing_triples(mu, tri_pts, tri_nrm, spacing)
    # (Both tests reject; the cheaper one, most often failing, first.)
    if not ok.any() or np.any(surface.nearest(pts4)[1] != faces4):
        return None
    margins = np.full(len(trip_roles), -math.inf)
    margins[ok] = force_closure_triples(tri_pts[ok], tri_nrm[ok], mu).margin
    # Prefer the triple whose four-contact grasp promises the most lifts of
    # initial contacts (a P4 there lies in the regions), then the margin.
    lifts = [0] * len(trip_roles)
    for t in np.flatnonzero(ok):
        order4 = [*trip_roles[t], next(i for i in range(4) if i not in trip_roles[t])]
        try:
            liftable = proposition1(pts4[order4], nrm4[order4], mu).liftable
        except DegenerateContactsError:
            # Two fingers on one point (before a final descent): their spheres
            # would overlap, so the IK's finger-collision test rejects them anyway.
            return None
        lifts[t] = sum(1 for i in liftable if i < 3)
    j = int(max(np.flatnonzero(ok), key=lambda t: (lifts[t], margins[t])))
    if lifts[j] < MIN_INITIAL_LIFTS:
        return None
    key = tuple(sorted(int(faces4[i]) for i in trip_roles[j]))
    return pts4, j, margins, key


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


#: Three-finger stage: the finger pairs of a triple are ordered by their rigid fits
#: computed together (:func:`rigid_fit_residuals`, one batch of 3 x 3 SVDs for every
#: pair and posture) instead of one warm-start call per pair; the same residuals up to
#: rounding, hence the same order (tested). False: one
#: :func:`~handgrasp.ik.pinocchio_backend.warm_starts` call per pair.
SHARED_FITS = True


def rigid_fit_residuals(pm: Any, targets: list[Any]) -> np.ndarray:
    """Per ``GraspTargets``, the smallest rigid-fit RMS residual [m] over the named postures.

    The residual :func:`~handgrasp.ik.pinocchio_backend.warm_starts` sorts its
    starts by (its first start's), for every target set at once: per posture,
    the weighted Kabsch fit of the posture's sphere centres and pad points
    (:meth:`~handgrasp.ik.pinocchio_backend.PinocchioHandModel.fit_sources`)
    onto the targets and points
    :data:`~handgrasp.ik.pinocchio_backend.WARM_START_REACH_M` along the inward normals,
    the RMS distance of all eight points after the fit. Shape (len(targets),).
    """
    from handgrasp.ik.pinocchio_backend import WARM_START_REACH_M as reach

    if not targets:
        return np.zeros(0)
    dst, w, cs, centred_t, src = [], [], [], [], []
    per = 0
    for t in targets:
        d = np.vstack([t.centres, t.centres + reach * t.inward])
        sources = pm.fit_sources(reach, tuple(t.active))
        per = len(sources)
        for _q, fs in sources:
            dst.append(d)
            w.append(fs.w)
            cs.append(fs.cs)
            centred_t.append(fs.centred_t)
            src.append(fs.src)
    d_all, w_all = np.array(dst), np.array(w)
    cd = np.einsum("kr,krd->kd", w_all, d_all)
    h = np.array(centred_t) @ ((d_all - cd[:, None]) * w_all[:, :, None])
    u, _s, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, 1, 2)
    ut = np.swapaxes(u, 1, 2)
    flip = np.ones((len(h), 3))
    flip[:, 2] = np.sign(np.linalg.det(v @ ut))
    rot = (v * flip[:, None, :]) @ ut
    trans = cd - np.einsum("kij,kj->ki", rot, np.array(cs))
    gap = np.array(src) @ np.swapaxes(rot, 1, 2) + trans[:, None] - d_all
    res = np.sqrt(np.einsum("krd,krd->k", gap, gap) / gap.shape[1])
    return np.asarray(res.reshape(len(targets), per).min(axis=1))


def _between(hand: Hand, a: str, b: str) -> bool:
    """Whether a third non-thumb finger sits between fingers ``a`` and ``b`` on the hand."""
    order = [r for r in hand.roles if r != "thumb"]
    i, j = sorted((order.index(a), order.index(b)))
    return j - i > 1


#: For each contact of a triple, the other two.
_OTHERS = np.array([[1, 2], [0, 2], [0, 1]])


def _thumb_opposition(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normal cosines (k, 3, 3), per contact its largest cosine to the other two
    (k, 3), and the thumb (k,): the contact whose normal opposes the others most."""
    cos = np.einsum("kid,kjd->kij", normals, normals)
    opposed = np.stack([cos[:, t, _OTHERS[t]].max(axis=1) for t in range(3)], axis=1)
    return cos, opposed, np.argmin(opposed, axis=1)


def finger_cosines(normals: np.ndarray) -> np.ndarray:
    """Per triple (its contacts' unit normals, (k, 3, 3)), the cosine between the normals
    of its two finger contacts: the two other than the thumb, the contact whose normal
    opposes the others most (:func:`hold_initial_grasp`'s thumb). Shape (k,)."""
    cos, _opposed, thumb = _thumb_opposition(np.asarray(normals, dtype=float))
    rows = np.arange(len(cos))
    return np.asarray(cos[rows, _OTHERS[thumb, 0], _OTHERS[thumb, 1]])


def _thumb_first(normals: np.ndarray) -> list[int]:
    """Contact order of one triple with the thumb first (see :func:`_thumb_opposition`)."""
    thumb = int(_thumb_opposition(np.asarray(normals)[None])[2][0])
    return [thumb, *(int(i) for i in _OTHERS[thumb])]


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
    faces: npt.ArrayLike | None = None,
) -> list[HandInitial]:
    """The hand holding a three-contact grasp with thumb and two fingers, one per pair.

    ``contacts`` may carry their faces (an ``InitialGrasp``, ``Contacts``, or
    ``faces=``): they are then kept; bare points are snapped to the nearest faces.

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
    holds). The configurations then screen and start the P4 candidates' IK.
    All have the same contact order (thumb first), hence the same regions.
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
    from handgrasp.regions import initial_contacts

    snapped = initial_contacts(polyhedron, contacts, faces)
    order = _thumb_first(snapped.normals)
    pts, nrm = snapped.points[order], snapped.normals[order]
    faces = tuple(int(f) for f in np.asarray(snapped.faces)[order])
    pm = PinocchioHandModel.for_hand(hand)
    pairs = []
    gap = float(np.linalg.norm(pts[1] - pts[2]))
    for a, b in TRIPLE_FINGER_PAIRS:
        if _between(hand, a, b) and gap < 2.0 * finger_spacing(hand):
            continue  # the free finger, between the two, would have no room for P4
        assignment = {"thumb": 0, a: 1, b: 2}
        pairs.append((a, b, GraspTargets.build(hand, pts, nrm, mu, assignment)))
    if SHARED_FITS:
        residuals = rigid_fit_residuals(pm, [t for _a, _b, t in pairs])
    else:
        residuals = np.array(
            [warm_starts(pm, t, rng, len(hand.postures))[0][0] for *_p, t in pairs]
        )
    fits = [(float(r), a, b, t) for r, (a, b, t) in zip(residuals, pairs, strict=True)]
    fits.sort(key=lambda f: f[0])
    out: list[HandInitial] = []
    margin: float | None = None  # of the triple, the same for every pair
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
        q = configuration_of(pm, res)
        free = next(r for r in hand.roles if r not in ("thumb", a, b))
        tip = pm.tip_poses(pm.data, q)[0][hand.roles.index(free)]
        closest, face = _Surface.of(polyhedron).nearest(tip[None])  # as polyhedron.locate
        if margin is None:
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


#: :func:`touchable_triangles` per (mesh digest, radius, tolerance), the last few meshes.
_TOUCHABLE: dict[tuple[str, float, float], np.ndarray] = {}
_TOUCHABLE_KEEP = 16


def touchable_triangles(polyhedron: Polyhedron, radius: float, tolerance: float) -> np.ndarray:
    """Per mesh triangle, whether a fingertip sphere can rest on it, shape (m,) bool.

    A sample point ``P`` of a triangle (:data:`_TOUCH_SAMPLES`) is touchable
    when the sphere of ``radius`` centred at ``P + radius n`` (``n`` the
    face's outward normal: a fingertip exactly on its target) enters the
    object by less than ``tolerance``, measured as the IK's feasibility test
    measures a fingertip (:func:`~handgrasp.ik.collision.tip_distances`: against
    the mesh itself on a non-convex object, against its one exact piece on a
    convex one): its signed distance is above ``-tolerance``. A triangle is
    touchable when one of its sample points is. In a concave crease narrower
    than the fingertip, a fingertip on its target penetrates, and the IK's
    test rejects it. Every triangle of a convex mesh is touchable.

    A diagnostic (``benchmarks/bench_plan.py --holds``), not used by the
    search. Computed once per mesh, radius and tolerance (kept for the last
    few); read-only.
    """
    from handgrasp.ik.collision import object_geometry, tip_distances

    try:
        geo = object_geometry(polyhedron.mesh)
    except MeshError:
        geo = None
    key = (
        geo.digest if geo is not None else f"id:{id(polyhedron)}",
        float(radius),
        float(tolerance),
    )
    got = _TOUCHABLE.get(key)
    if got is not None:
        return got
    tris = polyhedron.triangle_index.triangles
    m = len(tris)
    s = len(_TOUCH_SAMPLES)
    clear = np.ones(m * s, dtype=bool)
    if geo is not None and not geo.convex:
        points = np.einsum("sc,mcd->msd", _TOUCH_SAMPLES, tris).reshape(-1, 3)
        normals = np.repeat(polyhedron.normals[polyhedron.triangle_faces], s, axis=0)
        clear = tip_distances(geo, points + radius * normals, radius) > -tolerance
    out: np.ndarray = np.asarray(clear.reshape(m, s).any(axis=1))
    out.flags.writeable = False
    if len(_TOUCHABLE) >= _TOUCHABLE_KEEP:
        _TOUCHABLE.pop(next(iter(_TOUCHABLE)))
    _TOUCHABLE[key] = out
    return out


class _Surface:
    """A polyhedron's closest-point queries for the hand-first search, kept per polyhedron.

    The same answers as :meth:`Polyhedron.locate` and the NumPy pad fit (the
    compiled kernels of :mod:`handgrasp._pad_fit_jit` where numba is
    installed, else those), with what every query of one search shares built
    once: the faces' normals as columns, the triangles' bounding boxes, the
    face centroids asked for and the collision checker of each hand.
    """

    def __init__(self, polyhedron: Polyhedron) -> None:
        self.polyhedron = polyhedron
        self.index = polyhedron.triangle_index
        self.normals_t = np.ascontiguousarray(polyhedron.normals.T)
        self.boxes = _boxes(self.index.triangles)
        #: Rounding allowed in a box bound [m], before the query points' part.
        self.slack = 1e-12 * (1.0 + float(np.abs(self.index.centres).max()))
        self._centroids: dict[int, np.ndarray] = {}
        self._checkers: list[tuple[Hand, Any]] = []

    @classmethod
    def of(cls, polyhedron: Polyhedron) -> _Surface:
        """The queries of ``polyhedron`` (built on first use; the last few kept)."""
        kept = _SURFACES.get(id(polyhedron))
        if kept is None or kept.polyhedron is not polyhedron:
            if len(_SURFACES) >= _SURFACES_KEEP:
                _SURFACES.pop(next(iter(_SURFACES)))
            kept = _SURFACES[id(polyhedron)] = cls(polyhedron)
        return kept

    def nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface point and its face per point, as :meth:`Polyhedron.locate`."""
        kernel = compiled("_pad_fit_jit")
        if kernel is None:
            closest, faces, _d = self.polyhedron.locate(points)
            return closest, faces
        return self.fit(kernel, np.asarray(points, dtype=float).reshape(-1, 3), None)

    def fit(
        self, kernel: Any, points: np.ndarray, terms: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The compiled pad fit (:func:`handgrasp._pad_fit_jit.pad_fit`): per point, the
        closest point and face of the triangle of least distance plus ``terms``."""
        slack = self.slack + 1e-12 * (float(np.abs(points).max()) if len(points) else 0.0)
        closest, picked = kernel.pad_fit(self.index.triangles, self.boxes, points, terms, slack)
        return closest, self.polyhedron.triangle_faces[picked]

    def centroid(self, face: int) -> np.ndarray:
        """The area centroid of a face (:meth:`Face.centroid`), computed once (read-only)."""
        got = self._centroids.get(face)
        if got is None:
            got = self._centroids[face] = self.polyhedron.faces[face].centroid()
            got.flags.writeable = False
        return got

    def checker(self, hand: Hand, model: Any) -> Any:
        """The IK's collision checker of ``hand`` against the object, looked up once per hand."""
        from handgrasp.ik.collision import CollisionChecker

        for known, checker in self._checkers:
            if known is hand:
                return checker
        checker = CollisionChecker.for_hand(hand, model, self.polyhedron.mesh)
        self._checkers.append((hand, checker))
        return checker


#: :class:`_Surface` per polyhedron id (checked against the polyhedron), the last few.
_SURFACES: dict[int, _Surface] = {}
_SURFACES_KEEP = 4


def _pad_fit_points(
    polyhedron: Polyhedron,
    centres: np.ndarray,
    axes: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per fingertip, the surface point that best fits it, and its face.

    Over the mesh triangles, minimise the distance from the sphere centre to
    the triangle plus ``PAD_FIT_M_PER_RAD`` times the angle between the pad
    axis and the inward normal, so a contact may slide to a face that the pad
    faces. Meshes of more than ``PAD_FIT_MAX_TRIANGLES`` triangles use the
    closest point only.

    Exact, without measuring every triangle: a triangle's term is at least a
    lower bound of its distance plus its angle term, so only triangles whose
    bound is within the best term known are measured. The first of equal
    minima in mesh order is taken, as a minimum over all triangles would.
    With numba (:mod:`handgrasp._pad_fit_jit`) every triangle's box bound is
    taken in one compiled loop; without it, the ball bounds
    (:attr:`Polyhedron.triangle_index`) of all and the exact terms of the few
    with the smallest bounds. Both give the same points and faces.
    """
    surface = _Surface.of(polyhedron)
    if len(polyhedron.mesh.faces) > PAD_FIT_MAX_TRIANGLES:
        return surface.nearest(centres)
    tris, mid, radii, _tree = surface.index
    tri_faces = polyhedron.triangle_faces
    k, m = len(centres), len(tris)
    # Per face, then per triangle (the same values as per triangle, fewer arccos).
    cos = np.clip(-(axes @ surface.normals_t), -1.0, 1.0)
    angle = (PAD_FIT_M_PER_RAD * np.arccos(cos))[:, tri_faces]
    kernel = compiled("_pad_fit_jit")
    if kernel is not None:
        return surface.fit(kernel, centres, angle)
    if k * m <= _PAD_FIT_ALL:
        rows, cols = np.divmod(np.arange(k * m), m)
    else:
        lower = np.linalg.norm(mid[None] - centres[:, None], axis=2) - radii
        lower = np.maximum(lower, 0.0) + angle
        first = min(_PAD_FIT_FIRST, m - 1)
        few = np.argpartition(lower, first, axis=1)[:, : first + 1]
        few_rows = np.repeat(np.arange(k), first + 1)
        _closest, dist = measure_pairs(tris, centres, few_rows, few.ravel())
        best = (dist + angle[few_rows, few.ravel()]).reshape(k, first + 1).min(axis=1)
        slack = 1e-12 * max(polyhedron.size, 1.0)
        rows, cols = np.nonzero(lower <= best[:, None] + slack)  # row-major: mesh order per row
    closest, dist = measure_pairs(tris, centres, rows, cols)
    pick = first_minimum(rows, cols, dist + angle[rows, cols], k)
    return closest[pick], tri_faces[cols[pick]]


def _slide_to_surface(
    polyhedron: Polyhedron,
    hand: Hand,
    mu: float,
    rot: np.ndarray,
    trans: np.ndarray,
    joints: np.ndarray,
    rounds: int,
    *,
    accept: Callable[[np.ndarray, np.ndarray, np.ndarray], bool] | None = None,
    screen: Callable[[np.ndarray, np.ndarray], bool] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """IK with contacts that slide: four fingertips onto the surface, or None.

    Each round takes, for every finger, the surface point that best fits it
    (:func:`_pad_fit_points`) and runs a short damped least-squares descent
    of the Pinocchio backend towards the targets ``P + r n``; the last round
    runs a full descent with collision rows. A free round that returns the
    configuration unchanged ends the free rounds (:data:`SLIDE_FIXED_POINT`:
    the later ones would repeat it exactly). The final configuration is
    judged by the IK's own :func:`~handgrasp.ik.pinocchio_backend.evaluate`
    (default tolerances, hand-object and finger-finger collisions against the
    object mesh), so returned contacts are ones the hand reaches with ``q``.
    ``accept(points, normals, faces)`` (optional) is asked about the final
    round's contacts before its descent (which leaves them unchanged); when
    it says no, None is returned without the descent. ``screen(points,
    normals)`` (optional) is asked the same about the first round's contacts,
    before any descent (:data:`SLIDE_SCREEN`).

    Returns
    -------
    (points, normals, faces, q)
        The four contacts in the hand's finger order and the configuration, or None.
    """
    import pinocchio as pin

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
    checker = _Surface.of(polyhedron).checker(hand, pm.model)
    free = _Workspace(pm, None)
    final = _Workspace(pm, checker)
    identity = {r: i for i, r in enumerate(hand.roles)}
    q = pm.q_from_joints(pin.SE3(rot, trans), dict(zip(pm.joint_names, joints, strict=True)))
    rounds = max(1, int(rounds))

    def fit(q: np.ndarray) -> Any:
        pos, axes = pm.tip_poses(pm.data, q)
        closest, faces = _pad_fit_points(polyhedron, pos, axes)
        return GraspTargets.build(hand, closest, polyhedron.normals[faces], mu, identity), faces

    fitted = None
    if screen is not None:
        fitted = fit(q)
        if not screen(fitted[0].contacts, -fitted[0].inward):
            return None  # no closing triple to slide towards: no descent at all
    for _ in range(rounds - 1):
        fitted = fit(q) if fitted is None else fitted
        settings = _Settings(max_iterations=SLIDE_ITERATIONS)
        moved, _its = _solve_from(pm, q, fitted[0], None, tol, settings, free)
        if SLIDE_FIXED_POINT and np.array_equal(moved, q):
            break  # the next rounds would fit the same targets and return q again
        q, fitted = moved, None
    targets, faces = fit(q) if fitted is None else fitted
    if accept is not None and not accept(targets.contacts, -targets.inward, faces):
        return None  # the caller would discard these contacts: no final descent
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
