"""Screening P4 candidates by what a hand's free finger can touch.

A :class:`~handgrasp.hand_grasps.HandInitial` holds the initial grasp with
three fingers; its fourth finger is free. With the palm where that
configuration puts it, :class:`FreeFingerScreen` keeps the region points the
free finger touches (the sampled workspace of
:class:`~handgrasp.ik.finger_table.FingerTable`: pad inside the friction
cone, links clear of the holding fingers and of the object), and gives
each an IK start with the free finger on its best workspace sample.
:class:`PalmScreens` combines the screens of every finger pair that holds the
grasp and of configurations where the free finger was settled on a region
point (:func:`settle_free_finger`); :func:`screened_candidates` chooses the
§II-C best of the points they pass. A screen is a filter for the IK, never a
verdict.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import replace

import numpy as np

from handgrasp.hand_grasps import PAD_FIT_M_PER_RAD, HandInitial, configuration_of
from handgrasp.hands import Hand
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import RegionSet
from handgrasp.selection import Candidate, select_candidates

__all__ = [
    "FreeFingerScreen",
    "PalmScreens",
    "body_planes",
    "far_from",
    "screened_candidates",
    "settle_free_finger",
]


def far_from(points: np.ndarray, contacts: np.ndarray, spacing: float) -> np.ndarray:
    """Mask of the points (m, 3) at least ``spacing`` from every contact (k, 3).

    One contact at a time (no (m, k, 3) temporary); the squared distances summed as
    ``np.linalg.norm`` sums them, so the mask is the same.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    least = np.full(len(pts), np.inf)
    for c in np.asarray(contacts, dtype=float).reshape(-1, 3):
        d = pts - c
        np.minimum(least, np.add.reduce(d * d, axis=1), out=least)
    return np.sqrt(least) >= spacing


#: body_planes of convex objects, per polyhedron while it lives (the same list every
#: time, so that the finger table's memo of its stacked planes holds across screens).
_CONVEX_PLANES: weakref.WeakKeyDictionary[Polyhedron, list[tuple[np.ndarray, np.ndarray]]] = (
    weakref.WeakKeyDictionary()
)
#: body_planes of non-convex meshes by decomposition digest (a few meshes per process).
_BODY_PLANES: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
_BODY_PLANES_KEPT = 16


def body_planes(polyhedron: Polyhedron) -> list[tuple[np.ndarray, np.ndarray]]:
    """The object as convex pieces, each as its face planes (normals, offsets).

    A convex object is one piece, its own faces (the same read-only arrays for one
    polyhedron every time); a non-convex one is the
    convex decomposition the collision checks use (computed once per mesh),
    each piece's hull planes from qhull, computed once per decomposition and
    process (the same read-only arrays are returned every time).
    """
    from scipy.spatial import ConvexHull

    from handgrasp.ik.collision import object_geometry

    if polyhedron.mesh.is_convex:
        own = _CONVEX_PLANES.get(polyhedron)
        if own is None:
            normals = np.array(polyhedron.normals, dtype=float)
            offsets = np.array([f.offset for f in polyhedron.faces])
            normals.flags.writeable = offsets.flags.writeable = False
            own = _CONVEX_PLANES[polyhedron] = [(normals, offsets)]
        return own
    geometry = object_geometry(polyhedron.mesh)
    pieces = _BODY_PLANES.get(geometry.digest)
    if pieces is None:
        pieces = []
        for points in geometry.vertices:
            eq = ConvexHull(points).equations  # n . x + c <= 0 inside, n outward unit
            normals, offsets = eq[:, :3].copy(), -eq[:, 3].copy()
            normals.flags.writeable = offsets.flags.writeable = False
            pieces.append((normals, offsets))
        if len(_BODY_PLANES) >= _BODY_PLANES_KEPT:
            _BODY_PLANES.pop(next(iter(_BODY_PLANES)))
        _BODY_PLANES[geometry.digest] = pieces
    return pieces


class FreeFingerScreen:
    """The hint's free finger, palm held where the hint's configuration puts it.

    ``screen`` screens P4 points (:meth:`~handgrasp.ik.finger_table.FingerTable.screen`,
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
        planes: list[tuple[np.ndarray, np.ndarray]] | None = None,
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

    def screen(
        self, points: np.ndarray, normals: np.ndarray, far: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Accepted mask (m,) and the free finger's best grid joints (m, 4), NaN if none.

        ``far``: the points' :func:`far_from` mask to the hint's contacts when the
        caller has it (the same for every screen of one initial grasp).
        """
        if far is None:
            far = far_from(points, self.hint.contacts, self.spacing)
        ok = np.zeros(len(points), dtype=bool)
        joints = np.full((len(points), len(self.table.q_index(self.role))), np.nan)
        if far.any():
            ok[far], joints[far] = self._screen(points[far], normals[far])
        return ok, joints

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
#: Settling the free finger gives up on a held grasp whose first spot did not
#: settle (no round converged): no other spot is tried. On the benchmark meshes
#: about one settle in thirty converges, and a held grasp whose first spot fails
#: had none of its other spots converge; a failed spot costs ``SETTLE_ROUNDS``
#: IK solves. (After a settled spot the others are tried as before: on prism x2.0
#: a third spot settles after a second one failed.)
SETTLE_GIVE_UP = True


def settle_free_finger(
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
        q = configuration_of(pm, res)
        if res.feasible:
            face = int(polyhedron.locate(points[k][None])[1][0])
            settled = replace(hint, fourth=points[k].copy(), fourth_face=face, q=q)
            return settled, [points[i] for i in tried]
    return None, [points[i] for i in tried]


def _cell_count(points: np.ndarray, gap: float) -> int:
    """How many cubes of side ``gap`` (a grid from the origin) the points (m, 3) fall in.

    ``len(np.unique(np.floor(points / gap), axis=0))``, counted on one integer key
    per point (the cube's indices from the least one, mixed by the cube counts
    per axis) instead of sorting rows.
    """
    if not len(points):
        return 0
    cube = np.floor(points / gap)
    low = cube.min(axis=0)
    span = cube.max(axis=0) - low + 1.0
    if float(np.prod(span)) >= 2.0**62:  # too many cubes for one int64 key: rows
        return len(np.unique(cube, axis=0))
    idx = (cube - low).astype(np.int64)
    sizes = span.astype(np.int64)
    key = (idx[:, 0] * sizes[1] + idx[:, 1]) * sizes[2] + idx[:, 2]
    return len(np.unique(key))


class PalmScreens:
    """Free-finger screens from several palm poses, as one ``accept`` filter.

    The first screens hold the palm where the hint and its alternates (the
    same initial grasp held with other finger pairs) put it. While the points
    accepted so far cover fewer than ``2 top`` cells of the selection
    spacing, the free finger is settled (:func:`settle_free_finger`, from the
    last settled configuration) on a drawn point at least ``SETTLE_SPREAD_M``
    from the points tried before, and that configuration adds a screen; at
    most ``SETTLE_SPOTS`` times, and no more when the finger did not settle
    on the first spot (:data:`SETTLE_GIVE_UP`). A point is accepted when one screen accepts
    it; :meth:`free_for` tells which.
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
        self.planes = body_planes(polyhedron)
        self.frees = [
            FreeFingerScreen(hand, h, mu, spacing, self.planes) for h in (hint, *alternates)
        ]
        #: Screens of the configurations the free finger was settled in, in order.
        self.settled: list[FreeFingerScreen] = []
        #: Accepted point (its bytes) -> the screen that accepted it first, and its joints.
        self.memo: dict[bytes, tuple[FreeFingerScreen, np.ndarray]] = {}
        #: The last points screened and their far_from masks, by contact set and spacing.
        self._far: tuple[np.ndarray | None, dict[tuple[bytes, float], np.ndarray]] = (None, {})

    def _far_mask(self, free: FreeFingerScreen, points: np.ndarray) -> np.ndarray:
        """``far_from(points, free.hint.contacts, free.spacing)``, once per contact set.

        The hint, its alternates and the settled configurations hold the same
        initial contacts (in some order; the mask does not depend on it), so one
        mask serves every screen of an ``accept`` call.
        """
        kept, masks = self._far
        if kept is not points:
            masks = {}
            self._far = (points, masks)
        contacts = np.asarray(free.hint.contacts, dtype=float).reshape(-1, 3)
        key = (np.unique(contacts, axis=0).tobytes(), float(free.spacing))
        mask = masks.get(key)
        if mask is None:
            mask = masks[key] = far_from(points, contacts, free.spacing)
        return mask

    def _add(
        self, free: FreeFingerScreen, points: np.ndarray, normals: np.ndarray, ok: np.ndarray
    ) -> None:
        """Screen with ``free``; remember it (and the joints) for points it accepts first.

        Only the points no earlier screen accepted are screened (the others
        keep the earlier screen, so screening them again would change nothing).
        """
        todo = np.flatnonzero(~ok)
        if not len(todo):
            return
        got, joints = free.screen(points[todo], normals[todo], self._far_mask(free, points)[todo])
        if got.any():
            # Each accepted point's bytes (its row's tobytes(), taken from one view of
            # the rows) -> this screen and its joints, in the points' order.
            rows = np.ascontiguousarray(points[todo[got]], dtype=float)
            view = rows.view(np.dtype((np.void, rows.itemsize * 3))).reshape(-1)
            keys: list[bytes] = view.tolist()  # type: ignore[assignment]  # void rows: bytes
            self.memo.update(zip(keys, [(free, j) for j in joints[got]], strict=True))
        ok[todo[got]] = True

    def accept(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        ok = np.zeros(len(points), dtype=bool)
        for free in self.frees:
            self._add(free, points, normals, ok)
        gap = SCREEN_SPACING * self.polyhedron.size
        far = self._far_mask(self.frees[0], points)  # the hint's screen: its contacts, spacing
        spots: list[np.ndarray] = []
        for _ in range(SETTLE_SPOTS):
            cells = _cell_count(points[ok], gap)
            if cells >= 2 * self.top:
                break
            pick = far & far_from(points, np.array(spots), SETTLE_SPREAD_M) if spots else far
            if not pick.any():
                break
            idx = np.flatnonzero(pick)
            # Walk on from the last settled configuration.
            start = self.settled[-1].hint if self.settled else self.hint
            settled, tried = settle_free_finger(
                self.polyhedron, self.hand, self.mu, start, points[idx], normals[idx], self.rng
            )
            spots.extend(tried)
            if settled is None:
                if SETTLE_GIVE_UP and not self.settled:
                    break
                continue
            screen = FreeFingerScreen(self.hand, settled, self.mu, self.spacing, self.planes)
            self.settled.append(screen)
            self.frees.append(screen)
            self._add(screen, points, normals, ok)
        return ok

    def free_for(
        self, point: np.ndarray, normal: np.ndarray
    ) -> tuple[FreeFingerScreen, np.ndarray | None]:
        """The first screen that accepted a contact and its grid joints (first screen, None)."""
        hit = self.memo.get(np.asarray(point, dtype=float).tobytes())
        if hit is not None:
            return hit
        for free in self.frees:
            ok, joints = free.screen(point[None], normal[None])
            if ok[0]:
                return free, joints[0]
        return self.frees[0], None


def screened_candidates(
    polyhedron: Polyhedron,
    hand: Hand,
    mu: float,
    regions: RegionSet,
    hint: HandInitial,
    alternates: tuple[HandInitial, ...],
    top: int,
    spacing: float,
    gen: np.random.Generator,
    count: int | None = None,
) -> tuple[FreeFingerScreen, list[tuple[Candidate, tuple[FreeFingerScreen, np.ndarray | None]]]]:
    """P4 candidates the hint's free finger touches, each with the screen that passed it.

    The region points that one of the :class:`PalmScreens` accepts are
    chosen by the §II-C score (:func:`~handgrasp.selection.select_candidates`),
    ``count`` of them (default ``top``; ``top`` also sets how far the screens settle).
    Also returns the screen of the configuration to order the other
    candidates by: the first settled one when there is one (its hint's fourth
    contact is a feasible P4), else that of ``hint``.
    """
    seed = int(gen.integers(2**63))
    screens = PalmScreens(
        polyhedron, hand, mu, hint, alternates, spacing, top, np.random.default_rng(seed)
    )
    near = select_candidates(
        regions,
        top if count is None else int(count),
        rng=np.random.default_rng(seed),
        samples_per_region=SCREEN_SAMPLES_PER_REGION,
        min_spacing=SCREEN_SPACING * polyhedron.size,
        accept=screens.accept,
    )
    pairs = [
        (c, screens.free_for(c.point, np.asarray(polyhedron.normals[c.face], dtype=float)))
        for c in near
    ]
    return (screens.settled[0] if screens.settled else screens.frees[0]), pairs
