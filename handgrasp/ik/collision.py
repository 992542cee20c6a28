"""Hand-object and finger-finger distances with coal through a Pinocchio GeometryModel.

The hand's collision geometry is the URDF's (boxes and spheres for the
Allegro). The object is a watertight ``trimesh.Trimesh`` in the object frame,
which is also the IK world frame. A convex object is one coal ``Convex``; a
non-convex object is split into convex pieces (V-HACD through trimesh and
vhacdx) so that a hand primitive lying *inside* the object is reported with a
negative distance (penetration depth from GJK/EPA) instead of the positive
distance to the nearest surface a plain mesh-to-primitive distance would give.

The pieces may lie millimetres outside the surface (V-HACD: up to 5.8 mm on a
12-hull union), so a fingertip resting on a true contact point would be
"inside" a piece. The fingertip spheres are therefore measured against the
mesh itself in the nearest-piece queries (:meth:`CollisionChecker.hand_object`,
:meth:`~CollisionChecker.hand_object_least`, :meth:`~CollisionChecker.near_arrays`;
:attr:`CollisionChecker.mesh_tips`): the exact signed distance of the sphere's
centre to the surface less its radius (:mod:`handgrasp.ik._surface`), which is
negative exactly when the sphere enters the solid. The other hand primitives
stay checked against the pieces; :meth:`CollisionChecker.distances` keeps
every pair's coal distance (tips against pieces included).

Signed distances are in metres: positive is clearance, negative penetration.
A query measures only the pairs whose bounding spheres come within its margin
(a broad phase): one by one when they are few (a grasp on a 64-piece
decomposition: about 90 of 1 494 pairs within 2 mm), otherwise all pairs in
one C++ call (``pinocchio.computeDistances``). Reading results from Python,
not coal, is much of the cost, so only the near pairs' witness points are read.
The nearest-piece query (:meth:`CollisionChecker.hand_object`) measures fewer
still: per hand primitive, only the pieces whose lower bound (bounding spheres,
then the piece's hull planes against the primitive's bounding sphere) is below
the nearest distance found so far; every pair is measured at most once per
placement update, whichever queries ask.

With numba (``HANDGRASP_JIT`` not ``0``) the nearest-piece queries and the
finger-finger pairs are bounded by compiled kernels
(:mod:`handgrasp.ik._collide_jit`) against each primitive's own shape: a box
by its faces and axes instead of its bounding sphere, against the piece's
hull planes and points, or another finger's box. Those bounds are sound lower
bounds of coal's distances, so they change only which pairs are measured,
never a distance, witness point or pair reported (8 times fewer pairs
measured in the plans on the hip, mug, capsule, scan and pieces objects).
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import math
import os
import tempfile
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin
import trimesh

from handgrasp._fc3 import compiled
from handgrasp.exceptions import MeshError
from handgrasp.hands import Hand
from handgrasp.ik._placements import placement_rows
from handgrasp.ik._surface import Surface, sphere_distances, surface_of

__all__ = [
    "BROAD_PHASE_SHARE",
    "CollisionChecker",
    "ObjectGeometry",
    "Proximity",
    "object_geometry",
    "tip_distances",
]

#: :meth:`CollisionChecker.distances` measures the pairs its broad phase keeps one
#: by one while they are at most this share of all pairs, else all in one C++ call
#: (one pair alone costs about 1.4 times its share of the batched call, read-out
#: included: 2.9 against 2.1 us on a 64-piece mug).
BROAD_PHASE_SHARE = 0.5
#: :meth:`CollisionChecker._collide` has not read the kernels since the last update.
_UNREAD = object()


@dataclass(frozen=True)
class Proximity:
    """A near or penetrating pair of collision primitives.

    Attributes
    ----------
    name : str
        ``"<hand geometry>"`` for hand-object pairs, ``"<finger>/<finger>"`` for
        finger-finger pairs.
    distance : float
        Signed distance [m]; negative means penetration.
    point : np.ndarray, shape (3,)
        Witness point on the (first) hand primitive, world frame [m].
    other_point : np.ndarray, shape (3,)
        Witness point on the object piece or on the second finger [m].
    direction : np.ndarray, shape (3,)
        Unit vector along which moving ``point`` increases the distance.
    joint : int
        Pinocchio joint id carrying the (first) hand primitive.
    other_joint : int
        Pinocchio joint id carrying the second primitive (0 for the object).
    """

    name: str
    distance: float
    point: np.ndarray
    other_point: np.ndarray
    direction: np.ndarray
    joint: int
    other_joint: int


@dataclass(frozen=True)
class ObjectGeometry:
    """Convex pieces of an object mesh, ready for coal.

    Attributes
    ----------
    pieces : tuple of coal.ConvexBase
        Convex pieces in the object frame.
    vertices : tuple of np.ndarray, shape (m_k, 3)
        The points whose convex hull is each piece [m].
    centres : np.ndarray, shape (k, 3)
        Bounding-sphere centres of the pieces [m].
    radii : np.ndarray, shape (k,)
        Bounding-sphere radii [m].
    convex : bool
        True if the mesh was convex (one exact piece).
    digest : str
        Hash of the mesh vertices and faces, used as a cache key.
    planes : tuple of np.ndarray, optional
        The pieces' hull planes, normals (k, f, 3) and offsets (k, f), padded
        to one size (see ``_piece_planes``); computed from ``vertices`` when
        not given.
    surface : Surface, optional
        The mesh itself (:mod:`handgrasp.ik._surface`), against which the
        fingertip spheres are measured (:func:`tip_distances`); None for a
        convex mesh (its one piece is exact) or one whose winding is
        inconsistent (the tips are then measured against the pieces).
    """

    pieces: tuple[Any, ...]
    vertices: tuple[np.ndarray, ...]
    centres: np.ndarray
    radii: np.ndarray
    convex: bool
    digest: str
    planes: tuple[np.ndarray, np.ndarray] | None = None
    surface: Surface | None = None


def _mesh_digest(mesh: trimesh.Trimesh) -> str:
    h = hashlib.sha1(usedforsecurity=False)
    h.update(np.ascontiguousarray(mesh.vertices, dtype=float).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()


class _MeshKey:
    """Hashable wrapper so that :func:`functools.lru_cache` can key on a mesh."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.mesh = mesh
        self.digest = _mesh_digest(mesh)

    def __hash__(self) -> int:
        return hash(self.digest)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _MeshKey) and other.digest == self.digest


def _solid_hull_points(points: np.ndarray) -> np.ndarray | None:
    """The hull vertices of a decomposition piece, or None when the piece is flat.

    V-HACD can return pieces of zero thickness (all points on one plane); they
    hold no volume, so nothing can be inside them, and coal's hull builder
    crashes on them (a segmentation fault, seen on the ``frame`` object).
    """
    from scipy.spatial import ConvexHull, QhullError

    if len(points) < 4:
        return None
    size = float(np.ptp(points, axis=0).max())
    try:
        hull = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    if hull.volume <= 1e-9 * size**3:
        return None
    return np.asarray(points[hull.vertices], dtype=float)


def _convex_from_points(points: np.ndarray) -> Any:
    verts = coal.StdVec_Vec3s()
    for p in np.asarray(points, dtype=float):
        verts.append(np.array(p))
    return coal.Convex.convexHull(verts, False, "")


def object_geometry(mesh: trimesh.Trimesh) -> ObjectGeometry:
    """Convex pieces of a watertight mesh (computed once per distinct mesh).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Watertight object surface in the object frame [m].

    Returns
    -------
    ObjectGeometry

    Raises
    ------
    MeshError
        If the mesh is not a watertight ``trimesh.Trimesh`` or cannot be decomposed.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(f"obstacle must be a non-empty trimesh.Trimesh, got {type(mesh).__name__}")
    if not mesh.is_watertight:
        raise MeshError("obstacle mesh is not watertight; hand-object penetration needs a volume")
    return _object_geometry_cached(_MeshKey(mesh))


#: Environment variable: the folder of the on-disk cache of convex decompositions
#: (default ``$XDG_CACHE_HOME/handgrasp`` or ``~/.cache/handgrasp``; empty: no cache).
CACHE_ENV = "HANDGRASP_CACHE_DIR"
#: Version of the cached decomposition files (bump when the decomposition changes).
_PIECES_VERSION = 1


def _cache_dir() -> Path | None:
    """The folder of the decomposition cache, or None when switched off."""
    given = os.environ.get(CACHE_ENV)
    if given is not None:
        return Path(given) if given else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "handgrasp"


def _pieces_file(digest: str) -> Path | None:
    folder = _cache_dir()
    return None if folder is None else folder / f"pieces-v{_PIECES_VERSION}-{digest}.npz"


def _read_pieces(digest: str) -> list[np.ndarray] | None:
    """The cached decomposition of a mesh (its digest), or None (absent or unreadable)."""
    path = _pieces_file(digest)
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path) as data:
            parts = [np.asarray(data[f"piece_{k}"], dtype=float) for k in range(len(data.files))]
    except (OSError, ValueError, KeyError):
        return None
    ok = parts and all(p.ndim == 2 and p.shape[1] == 3 and len(p) >= 4 for p in parts)
    return parts if ok else None


def _write_pieces(digest: str, parts: list[np.ndarray]) -> None:
    """Keep a decomposition for later processes; any OS error just skips it."""
    path = _pieces_file(digest)
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".pieces-", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as fh:
                arrays: dict[str, Any] = {f"piece_{k}": p for k, p in enumerate(parts)}
                np.savez(fh, **arrays)
            os.replace(tmp, path)  # atomic: a reader sees the old file or the whole new one
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError:
        return


def _decompose(mesh: trimesh.Trimesh) -> list[np.ndarray]:
    """Convex pieces (hull vertices) of a non-convex mesh by V-HACD."""
    try:
        decomposed = mesh.convex_decomposition()
    except Exception as exc:  # vhacdx missing or failing: say so plainly
        raise MeshError(f"convex decomposition of the non-convex obstacle failed: {exc}") from exc
    if isinstance(decomposed, trimesh.Trimesh):
        decomposed = [decomposed]
    parts = [
        hull
        for m in decomposed
        if (hull := _solid_hull_points(np.asarray(m.vertices, dtype=float))) is not None
    ]
    if not parts:
        raise MeshError("convex decomposition of the obstacle returned no pieces")
    return parts


@lru_cache(maxsize=16)
def _object_geometry_cached(key: _MeshKey) -> ObjectGeometry:
    mesh = key.mesh
    convex = bool(mesh.is_convex)
    if convex:
        parts = [np.asarray(mesh.vertices, dtype=float)]
    else:
        cached = _read_pieces(key.digest)
        parts = cached if cached is not None else _decompose(mesh)
        if cached is None:
            _write_pieces(key.digest, parts)
    pieces = tuple(_convex_from_points(p) for p in parts)
    centres = np.array([0.5 * (p.min(axis=0) + p.max(axis=0)) for p in parts])
    radii = np.array(
        [np.linalg.norm(p - c, axis=1).max() for p, c in zip(parts, centres, strict=True)]
    )
    centres.flags.writeable = False
    radii.flags.writeable = False
    planes = _piece_planes(tuple(parts))
    for array in planes:
        array.flags.writeable = False
    surface = None if convex else surface_of(mesh)
    return ObjectGeometry(pieces, tuple(parts), centres, radii, convex, key.digest, planes, surface)


def tip_distances(geometry: ObjectGeometry, centres: np.ndarray, radius: float) -> np.ndarray:
    """Signed distances [m] of fingertip spheres to the object, as the checker measures them.

    Against the mesh itself (``s(centre) - radius``,
    :func:`~handgrasp.ik._surface.sphere_distances`) when ``geometry`` has a
    surface, else the least over the convex pieces (coal, sphere against
    piece; exact for a convex mesh). Negative: the
    sphere is that deep inside. The one definition of a fingertip's distance
    shared by :class:`CollisionChecker` and the diagnostics
    (:func:`~handgrasp.hand_grasps.touchable_triangles`).
    """
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    if geometry.surface is not None:
        return sphere_distances(geometry.surface, c, float(radius))[0]
    sphere = coal.Sphere(float(radius))
    request = coal.DistanceRequest()
    identity = coal.Transform3s()
    out = np.full(len(c), math.inf)
    for i, centre in enumerate(c):
        place = coal.Transform3s(np.eye(3), centre)
        for piece in geometry.pieces:
            d = coal.distance(sphere, place, piece, identity, request, coal.DistanceResult())
            out[i] = min(out[i], d)
    return out


def _piece_planes(parts: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Face planes of the pieces' hulls, padded to one size: normals (k, f, 3), offsets (k, f).

    ``n . x + c <= 0`` inside a piece, ``n`` an outward unit normal, so
    ``max_f n_f . x + c_f`` is at most the signed distance of ``x`` to the
    piece (equal inside it). A piece's short list is padded by repeating its
    first plane (the maximum is unchanged); a piece qhull cannot hull gets
    one plane that bounds nothing (``c = -inf``).
    """
    from scipy.spatial import ConvexHull, QhullError

    planes = []
    for points in parts:
        try:
            planes.append(ConvexHull(points).equations)
        except (QhullError, ValueError):
            planes.append(np.array([[0.0, 0.0, 0.0, -math.inf]]))
    size = max((len(eq) for eq in planes), default=1)
    normals = np.zeros((len(planes), size, 3))
    offsets = np.zeros((len(planes), size))
    for k, eq in enumerate(planes):
        padded = np.vstack([eq, np.repeat(eq[:1], size - len(eq), axis=0)])
        normals[k], offsets[k] = padded[:, :3], padded[:, 3]
    return normals, offsets


def _distinct_planes(
    normals: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pieces' planes without repeats (the padding, coplanar hull triangles), first each.

    Returns normals (k, f', 3), offsets (k, f') and the count of each piece's
    distinct planes (k,), which come first in its rows; the maximum over a
    piece's planes, hence any bound taken from them, is unchanged.
    """
    kept = []
    for n, c in zip(normals, offsets, strict=True):
        rows = np.column_stack([n, c])
        _values, first = np.unique(rows, axis=0, return_index=True)
        kept.append(rows[np.sort(first)])
    size = max((len(r) for r in kept), default=1)
    out_n = np.zeros((len(kept), size, 3))
    out_c = np.zeros((len(kept), size))
    for k, rows in enumerate(kept):
        out_n[k, : len(rows)], out_c[k, : len(rows)] = rows[:, :3], rows[:, 3]
    return out_n, out_c, np.array([len(r) for r in kept], dtype=np.int64)


def _padded_points(parts: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The pieces' points padded to one size, (k, v, 3), and each piece's count (k,)."""
    size = max((len(p) for p in parts), default=1)
    out = np.zeros((len(parts), size, 3))
    for k, p in enumerate(parts):
        out[k, : len(p)] = p
    return out, np.array([len(p) for p in parts], dtype=np.int64)


def _bounding_radius(geometry: Any) -> float:
    if isinstance(geometry, coal.Sphere):
        return float(geometry.radius)
    if isinstance(geometry, coal.Box):
        return float(np.linalg.norm(geometry.halfSide))
    aabb = geometry.aabb_local
    return float(np.linalg.norm(np.maximum(np.abs(aabb.min_), np.abs(aabb.max_))))


class CollisionChecker:
    """Distances between the hand primitives, the object pieces and other fingers.

    Build one per (hand, object) with :meth:`for_hand`; it is cached and
    shared. :meth:`create_data` gives the geometry data (one per checker and
    process, shared by its solves); after each :meth:`update` (placements) the
    query methods measure (:meth:`distances`) and read the pairs they need.

    Attributes
    ----------
    geometry_model : pinocchio.GeometryModel
        Hand primitives followed by the object pieces (attached to the universe).
    hand_geoms : np.ndarray, shape (g,)
        Geometry ids of hand primitives.
    tip_geoms : frozenset of int
        Geometry ids of fingertip spheres.
    """

    def __init__(self, hand: Hand, model: Any, obstacle: ObjectGeometry | None) -> None:
        package_dirs = [str(p) for p in hand.package_dirs]
        gm = pin.buildGeomFromUrdf(
            model, str(hand.urdf), pin.GeometryType.COLLISION, package_dirs=package_dirs
        )
        n_hand = len(gm.geometryObjects)
        joint_names = list(model.names)
        finger_of_joint: dict[int, str] = {}
        for finger in hand.fingers:
            for j in finger.joints:
                finger_of_joint[joint_names.index(j)] = finger.role
        tip_frames = {f.tip_frame for f in hand.fingers}
        self.hand_finger: list[str] = []
        self.hand_joint = np.zeros(n_hand, dtype=int)
        tips: set[int] = set()
        tips_by_role: dict[str, set[int]] = {f.role: set() for f in hand.fingers}
        radii = np.zeros(n_hand)
        for gid, go in enumerate(gm.geometryObjects):
            self.hand_joint[gid] = go.parentJoint
            self.hand_finger.append(finger_of_joint.get(go.parentJoint, "palm"))
            if model.frames[go.parentFrame].name in tip_frames:
                tips.add(gid)
                tips_by_role[self.hand_finger[gid]].add(gid)
            radii[gid] = _bounding_radius(go.geometry)
        self.tip_geoms = frozenset(tips)
        # Each primitive's shape for the compiled bounds (handgrasp.ik._collide_jit): a
        # box's half extents, a sphere's radius, else the bounding radius.
        self._shape_half = np.zeros((n_hand, 3))
        self._shape_rho = radii.copy()
        for gid, go in enumerate(gm.geometryObjects):
            if isinstance(go.geometry, coal.Box):
                self._shape_half[gid] = np.asarray(go.geometry.halfSide, dtype=float)
                self._shape_rho[gid] = 0.0
        self._tips_by_role = {r: frozenset(g) for r, g in tips_by_role.items()}
        self.hand_radii = radii
        self.hand_names = [go.name.rsplit("_", 1)[0] for go in gm.geometryObjects]
        self.n_hand = n_hand
        self.hand_geoms = np.arange(n_hand)

        self.object = obstacle
        self.object_pairs = np.zeros((n_hand, 0), dtype=int)
        if obstacle is not None:
            ids = []
            for k, piece in enumerate(obstacle.pieces):
                go = pin.GeometryObject(f"object_{k}", 0, 0, pin.SE3.Identity(), piece)
                ids.append(gm.addGeometryObject(go))
            table = np.zeros((n_hand, len(ids)), dtype=int)
            for g in range(n_hand):
                for k, oid in enumerate(ids):
                    gm.addCollisionPair(pin.CollisionPair(g, oid))
                    table[g, k] = len(gm.collisionPairs) - 1
            self.object_pairs = table

        # Finger-finger pairs: primitives of two different fingers (the palm is
        # excluded: finger bases sit in it by construction).
        ff: list[tuple[int, int, int]] = []
        for a in range(n_hand):
            for b in range(a + 1, n_hand):
                fa, fb = self.hand_finger[a], self.hand_finger[b]
                if fa == "palm" or fb == "palm" or fa == fb:
                    continue
                gm.addCollisionPair(pin.CollisionPair(a, b))
                ff.append((a, b, len(gm.collisionPairs) - 1))
        self.finger_pairs = np.array(ff, dtype=int).reshape(-1, 3)
        self.geometry_model = gm
        self._pairs = list(gm.collisionPairs)
        # Per collision pair: its two bounding spheres (hand geometry ``first``; the
        # second a hand geometry or an object piece) for the broad phase.
        n_pairs = len(self._pairs)
        self._first = np.zeros(n_pairs, dtype=int)
        self._second = np.full(n_pairs, -1, dtype=int)
        self._piece = np.full(n_pairs, -1, dtype=int)
        if obstacle is not None:
            for k in range(len(obstacle.pieces)):
                self._first[self.object_pairs[:, k]] = np.arange(n_hand)
                self._piece[self.object_pairs[:, k]] = k
        for a, b, pair in ff:
            self._first[pair], self._second[pair] = a, b
        self._ff_first = self.finger_pairs[:, 0].copy()
        self._ff_second = self.finger_pairs[:, 1].copy()
        self._ff_pair = self.finger_pairs[:, 2].copy()
        if obstacle is not None:
            self._piece_centres = np.asarray(obstacle.centres, dtype=float)
            self._piece_radii = np.asarray(obstacle.radii, dtype=float)
            planes = obstacle.planes or _piece_planes(obstacle.vertices)
            self._plane_normals, self._plane_offsets = planes
            self._faces = _distinct_planes(*planes)
            self._points = _padded_points(obstacle.vertices)
        else:
            self._piece_centres = np.zeros((0, 3))
            self._piece_radii = np.zeros(0)
            self._plane_normals, self._plane_offsets = np.zeros((0, 1, 3)), np.zeros((0, 1))
            self._faces = (self._plane_normals, self._plane_offsets, np.zeros(0, dtype=np.int64))
            self._points = (np.zeros((0, 1, 3)), np.zeros(0, dtype=np.int64))
        # The bounds' constant terms: minus the two bounding radii of each pair.
        self._object_radii = -self.hand_radii[:, None] - self._piece_radii[None, :]
        self._ff_radii = -self.hand_radii[self._ff_first] - self.hand_radii[self._ff_second]
        # Fingertip spheres measured against the mesh itself (tip_distances) instead
        # of the pieces, whose bulge would put a tip resting on the surface "inside".
        surface = None if obstacle is None else obstacle.surface
        self._surface = surface
        mesh_tips = []
        if surface is not None:
            spheres = (
                g for g in sorted(tips) if isinstance(gm.geometryObjects[g].geometry, coal.Sphere)
            )
            mesh_tips = list(spheres)
        #: Geometry ids of the fingertip spheres the nearest-piece queries measure
        #: against the mesh (every tip sphere of a non-convex object with a surface).
        self.mesh_tips = frozenset(mesh_tips)
        self._tip_ids = np.array(mesh_tips, dtype=int)
        self._tip_radius = np.array(
            [float(gm.geometryObjects[g].geometry.radius) for g in mesh_tips]
        )
        if surface is not None:
            corners = surface.triangles.reshape(-1, 3)
            ball = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
            reach = float(np.sqrt(np.add.reduce((corners - ball) ** 2, axis=1)).max())
            self._ball_centre, self._ball_radius = ball, reach * (1.0 + 1e-12) + 1e-12
        else:
            self._ball_centre, self._ball_radius = np.zeros(3), math.inf
        n_tips = len(mesh_tips)
        #: Per mesh tip at the last update: measured yet, signed distance [m], witness
        #: point on the sphere, closest surface point, unit direction.
        self._tip_have = np.zeros(n_tips, dtype=bool)
        self._tip_d = np.zeros(n_tips)
        self._tip_p = np.zeros((n_tips, 3))
        self._tip_q = np.zeros((n_tips, 3))
        self._tip_u = np.zeros((n_tips, 3))
        #: Per mesh tip, the centre and signed distance of its last measurement (any
        #: update): the distance is 1-Lipschitz in the centre, so ``s - |c - c0| - r``
        #: bounds it from below at a new centre ``c`` (kept across updates; it decides
        #: only what is measured, never an answer).
        self._anchor_c = np.full((n_tips, 3), np.inf)
        self._anchor_s = np.zeros(n_tips)
        self._skip_key: frozenset[int] | None = None
        self._skip_pieces: frozenset[int] = self.mesh_tips
        #: The geometry data of the last :meth:`distances`, the ``within`` it was
        #: measured for and its distances (one solve at a time per process uses a
        #: checker; :meth:`update` clears it).
        self._last: tuple[Any, float, np.ndarray] | None = None
        #: What is known at the last :meth:`update`: for the geometry data
        #: ``_state``, the exact distance of every pair with ``_have`` set
        #: (each pair is measured at most once per update, whichever query
        #: asks), and the lower bounds once computed.
        self._state: Any = None
        self._exact = np.zeros(n_pairs)
        self._have = np.zeros(n_pairs, dtype=bool)
        self._object_bound: np.ndarray | None = None
        self._finger_bound: np.ndarray | None = None
        self._bounds: np.ndarray | None = None
        self._centres: np.ndarray | None = None
        self._frames: np.ndarray | None = None
        #: The compiled nearest-piece query's first piece per primitive (scratch).
        self._first = np.zeros(n_hand, dtype=np.int64)
        #: Per ``skip`` set: the primitives the compiled piece bounds use.
        self._use: dict[frozenset[int], np.ndarray] = {}
        #: Per ``skip`` set last asked: which mesh tips it leaves.
        self._tips_key: frozenset[int] | None = None
        self._tips_left = np.ones(len(mesh_tips), dtype=bool)
        self._no_tips = np.zeros(0, dtype=int)
        #: The geometry data :meth:`create_data` hands out (built on first use).
        self._data: Any = None
        #: ``[R | t]`` of the hand primitives in ``_data`` (n_hand, 3, 4), read in place
        #: (:func:`~handgrasp.ik._placements.placement_rows`), or None.
        self._frame_rows: np.ndarray | None = None
        self._frame_template = np.zeros((n_hand, 4, 4))
        self._frame_template[:, 3, 3] = 1.0
        #: The compiled kernels (or None) as read at the last update (:meth:`_collide`).
        self._kernels: Any = _UNREAD

    @staticmethod
    def for_hand(hand: Hand, model: Any, obstacle: trimesh.Trimesh | None) -> CollisionChecker:
        """Cached checker for a hand and an optional obstacle mesh."""
        geo = None if obstacle is None else object_geometry(obstacle)
        key = "collision:" + ("none" if geo is None else geo.digest)

        def build() -> CollisionChecker:
            return CollisionChecker(hand, model, geo)

        return hand.cached(key, build)

    def create_data(self) -> Any:
        """The checker's ``pinocchio.GeometryData``, built once per checker and process.

        Coal's cached GJK guess is switched off for every pair, so a distance
        depends only on the current placements, not on the configurations
        measured before (with it on, a reused data gave distances up to 1e-6 m
        apart from a new one's): every solve sees what a fresh data would
        give, whichever solves ran before in that process. Building one costs
        3-6 ms on a 64-piece decomposition (1 494 pairs), once instead of per solve.
        Queries read the data of the last :meth:`update` only, so solves in
        one process may share it.
        """
        if self._data is None:
            gdata = self.geometry_model.createData()
            with warnings.catch_warnings():
                # Deprecated in coal in favour of ``gjk_initial_guess`` (already
                # ``DefaultGuess``), but pinocchio sets it and coal still obeys it.
                warnings.simplefilter("ignore", DeprecationWarning)
                for request in gdata.distanceRequests:
                    request.enable_cached_gjk_guess = False
            self._data = gdata
            self._frame_rows = placement_rows(gdata.oMg, self.n_hand, gdata)
        return self._data

    def _pair(
        self, gdata: Any, pair: int, results: Any = None
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Distance, witness points and unit direction of a measured pair.

        ``results`` is ``gdata.distanceResults`` when the caller has it (reading
        that attribute costs more than reading one result).
        """
        res = (gdata.distanceResults if results is None else results)[int(pair)]
        p1 = res.getNearestPoint1()  # copies (eigenpy returns new arrays)
        p2 = res.getNearestPoint2()
        # coal's normal points from the first object to the second; moving the
        # first object against it increases the distance.
        direction = -res.normal  # a new array (the attribute is a view)
        norm = math.sqrt(float(direction @ direction))  # np.linalg.norm's value, without its checks
        if norm > 1e-12:
            direction = direction / norm
        return float(res.min_distance), p1, p2, direction

    def update(self, model: Any, data: Any, gdata: Any) -> None:
        """Refresh placements from the current Pinocchio ``data``.

        Queries after it measure a pair at most once (:meth:`_measure`), and
        only the pairs their answer depends on; witness points are read only
        for the pairs reported.
        """
        pin.updateGeometryPlacements(model, data, self.geometry_model, gdata)
        self._forget(gdata)

    def _forget(self, gdata: Any) -> None:
        """Start afresh: nothing measured or bounded for ``gdata``'s placements."""
        self._last = None
        self._state = gdata
        self._have.fill(False)
        self._tip_have.fill(False)
        self._object_bound = self._finger_bound = self._bounds = None
        self._centres = self._frames = None
        self._kernels = _UNREAD

    def _collide(self, gdata: Any) -> Any:
        """``compiled("ik._collide_jit")``, read once per placement update of ``gdata``
        (:meth:`_forget`): the queries of one update ask it several times, and reading the
        switch costs an environment lookup each time; a change of ``HANDGRASP_JIT`` takes
        effect at the next :meth:`update`."""
        self._known(gdata)
        kernels = self._kernels
        if kernels is _UNREAD:
            kernels = self._kernels = compiled("ik._collide_jit")
        return kernels

    def _known(self, gdata: Any) -> None:
        """Make the per-update memory that of ``gdata`` (a query on other data starts afresh)."""
        if gdata is not self._state:
            self._forget(gdata)

    def _measure(self, gdata: Any, pairs: np.ndarray) -> np.ndarray:
        """Exact signed distances [m] of ``pairs`` (collision-pair ids), each measured once.

        One ``pinocchio.computeDistance`` per pair not yet measured since the
        last :meth:`update`; coal's cached GJK guess is off (:meth:`create_data`),
        so a pair's distance does not depend on which pairs were measured
        before it, nor on whether it was measured alone or in one
        ``computeDistances`` call.
        """
        self._known(gdata)
        need = pairs[~self._have[pairs]]
        if len(need):
            gm = self.geometry_model
            self._exact[need] = [pin.computeDistance(gm, gdata, int(i)).min_distance for i in need]
            self._have[need] = True
        return self._exact[pairs]

    def _fill(self, gdata: Any, need: np.ndarray) -> None:
        """Measure the pairs ``need`` (none measured yet since the update) into ``_exact``."""
        if len(need):
            gm = self.geometry_model
            self._exact[need] = [
                pin.computeDistance(gm, gdata, i).min_distance for i in need.tolist()
            ]
            self._have[need] = True

    def _measure_all(self, gdata: Any) -> None:
        """Every pair at once (one C++ call)."""
        self._known(gdata)
        pin.computeDistances(self.geometry_model, gdata)
        n_pairs = len(self._pairs)
        self._exact[:] = np.fromiter(
            (r.min_distance for r in gdata.distanceResults), float, n_pairs
        )
        self._have.fill(True)

    def hand_centres(self, gdata: Any) -> np.ndarray:
        """World centres of the hand primitives at the last :meth:`update`, shape (g, 3) [m].

        The translations of :meth:`hand_frames` (the placements are read from
        Python once per update, each read costing about as much as a coal
        distance), shared by the bounds; read-only.
        """
        self._known(gdata)
        if self._centres is None:
            self._centres = self.hand_frames(gdata)[:, :3, 3]
        return self._centres

    def hand_frames(self, gdata: Any) -> np.ndarray:
        """World placements of the hand primitives at the last :meth:`update`, (g, 4, 4).

        Read once per update; read-only.
        """
        self._known(gdata)
        if self._frames is None:
            rows = self._frame_rows if gdata is self._data else None
            if rows is not None:  # the same numbers, read in place at once
                frames = self._frame_template.copy()
                frames[:, :3] = rows
            else:
                placements = itertools.islice(gdata.oMg, self.n_hand)
                frames = np.array([m.homogeneous for m in placements])
            frames.flags.writeable = False
            self._frames = frames
        return self._frames

    def _tips_near(self, gdata: Any, margin: float, skip: frozenset[int]) -> np.ndarray:
        """Indices into the mesh tips (``_tip_ids``) not in ``skip`` closer than ``margin``.

        A tip is measured (:func:`~handgrasp.ik._surface.sphere_distances`, once
        per update) unless the object's bounding ball already puts it at least
        ``margin`` away: ``|c - C| - R - r`` is a lower bound of its signed
        distance (outside the ball the mesh is at least ``|c - C| - R`` away;
        inside it, a ray from ``c`` away from ``C`` leaves the solid within
        ``R - |c - C|``), or its last measurement does: ``s0 - |c - c0| - r``
        (``s0`` the centre's signed distance at ``c0``, a 1-Lipschitz function).
        """
        ids = self._tip_ids
        if not len(ids):
            return ids
        if skip is not self._tips_key:
            self._tips_key = skip
            self._tips_left = np.array([g not in skip for g in ids.tolist()])
        left = self._tips_left
        if not left.any():
            return self._no_tips  # every tip skipped: nothing to bound or measure
        centres = self.hand_centres(gdata)[ids]
        gap = centres - self._ball_centre
        ball = np.sqrt(np.add.reduce(gap * gap, axis=1)) - self._ball_radius
        moved = centres - self._anchor_c
        last = self._anchor_s - np.sqrt(np.add.reduce(moved * moved, axis=1))
        bound = np.maximum(ball, last) - self._tip_radius
        live = bound < margin + self.BOUND_SLACK  # rounding in the bounds
        live &= left
        idx = np.flatnonzero(live)
        need = idx[~self._tip_have[idx]]
        if len(need):
            d, p, q, u = sphere_distances(self._surface, centres[need], self._tip_radius[need])  # type: ignore[arg-type]
            self._tip_d[need], self._tip_p[need], self._tip_q[need], self._tip_u[need] = d, p, q, u
            self._tip_have[need] = True
            self._anchor_c[need], self._anchor_s[need] = centres[need], d + self._tip_radius[need]
        return idx[self._tip_d[idx] < margin]

    def mesh_tip_distances(self, gdata: Any, tips: Iterable[int]) -> dict[int, float]:
        """Exact signed distances [m] of the mesh tips ``tips`` (geometry ids in
        :attr:`mesh_tips`) to the mesh at the last update, keyed by geometry id.

        The distances the nearest-piece queries use, for callers that read
        :meth:`distances` (whose tip pairs stay measured against the pieces);
        only those tips are measured.
        """
        self._known(gdata)
        measured = self._tips_near(gdata, math.inf, self.mesh_tips - frozenset(tips))
        return {int(self._tip_ids[i]): float(self._tip_d[i]) for i in measured.tolist()}

    def _piece_skip(self, skip: frozenset[int]) -> frozenset[int]:
        """``skip`` and the mesh tips: the primitives the piece queries leave out."""
        if not self.mesh_tips:
            return skip
        if skip is not self._skip_key:
            self._skip_key, self._skip_pieces = skip, skip | self.mesh_tips
        return self._skip_pieces

    def _tip_proximities(self, tips: np.ndarray) -> list[tuple[int, Proximity]]:
        """The mesh tips ``tips`` (indices, measured) as (geometry id, entry)."""
        out = []
        for i in tips.tolist():
            g = int(self._tip_ids[i])
            entry = Proximity(
                self.hand_names[g],
                float(self._tip_d[i]),
                self._tip_p[i].copy(),
                self._tip_q[i].copy(),
                self._tip_u[i].copy(),
                int(self.hand_joint[g]),
                0,
            )
            out.append((g, entry))
        return out

    def tips_of(self, roles: list[str]) -> frozenset[int]:
        """Geometry ids of the fingertip spheres of the fingers ``roles``."""
        return frozenset().union(*(self._tips_by_role[r] for r in roles))

    def _hand_object_bounds(self, gdata: Any) -> np.ndarray:
        """Lower bounds (n_hand, pieces) [m] of the hand-object pairs (``object_pairs``' layout)."""
        self._known(gdata)
        if self._object_bound is None:
            centres = self.hand_centres(gdata)
            gap = centres[:, None, :] - self._piece_centres[None, :, :]
            # np.linalg.norm(gap, axis=2)'s values, without its Python checks
            self._object_bound = self._object_radii + np.sqrt(np.add.reduce(gap * gap, axis=2))
        return self._object_bound

    def _finger_bounds(self, gdata: Any) -> np.ndarray:
        """Lower bounds [m] of the finger-finger pairs (``finger_pairs``' rows)."""
        self._known(gdata)
        if self._finger_bound is None:
            centres = self.hand_centres(gdata)
            gap = centres.take(self._ff_first, axis=0) - centres.take(self._ff_second, axis=0)
            self._finger_bound = self._ff_radii + np.sqrt(np.add.reduce(gap * gap, axis=1))
        return self._finger_bound

    def lower_bounds(self, gdata: Any) -> np.ndarray:
        """Bounding-sphere lower bounds [m] of every pair's distance at the last update, (n_pairs,).

        ``|c_a - c_b| - r_a - r_b`` for the spheres about the two geometries
        (hand primitives about their frame origin, object pieces about their
        box centre): never more than the signed distance.
        """
        self._known(gdata)
        if self._bounds is None:
            bound = np.empty(len(self._pairs))
            if self.object is not None:
                bound[self.object_pairs] = self._hand_object_bounds(gdata)
            bound[self._ff_pair] = self._finger_bounds(gdata)
            self._bounds = bound
        return self._bounds

    def distances(self, gdata: Any, within: float = math.inf) -> np.ndarray:
        """Signed distances [m] of the collision pairs at the last :meth:`update`, (n_pairs,).

        Exact for every pair whose bounding-sphere lower bound
        (:meth:`lower_bounds`) is below ``within``; the others hold that lower
        bound (at least ``within``, so no query with a margin up to ``within``
        reports them, and a per-geometry nearest piece closer than ``within``
        is the exact one). Few pairs pass on a decomposed object (about 90 of
        1 494 within 2 mm in a grasp on a 64-piece mesh): they are measured one
        by one, otherwise all at once by one ``pinocchio.computeDistances`` call
        (and then every pair holds its exact distance).
        """
        self._known(gdata)
        last = self._last
        if last is not None and last[0] is gdata and last[1] >= within:
            return last[2]
        bound = self.lower_bounds(gdata) if math.isfinite(within) else None
        near = None if bound is None else np.flatnonzero(bound < within)
        if bound is not None and near is not None and len(near) <= BROAD_PHASE_SHARE * len(bound):
            dist = bound.copy()
            dist[near] = self._measure(gdata, near)
        else:
            if not self._have.all():
                self._measure_all(gdata)
            dist = self._exact.copy()
        self._last = (gdata, within, dist)
        return dist

    #: Slack [m] on the lower bounds when a query skips a piece because its bound
    #: exceeds an exact distance already measured or the margin: coal's
    #: GJK/EPA distances err on the safe side (a distance no less, a depth no
    #: more than the true one) but the hull planes and coal's hull are rounded
    #: separately, so a piece is skipped only when its bound is more than this
    #: (1 um) above.
    BOUND_SLACK = 1e-6
    #: :meth:`hand_object` measures every pair within the sphere bound when there
    #: are at most this many (measured one by one with coal they cost about as
    #: much as the plane bounds on 64-piece decompositions at that count).
    FEW_CANDIDATES = 256

    def _plane_bounds(self, gdata: Any, geoms: np.ndarray) -> np.ndarray:
        """Hull-plane lower bounds [m] of hand primitives ``geoms`` to every piece, (m, k).

        A primitive lies within its bounding sphere (centre ``o``, radius
        ``r``); for a face plane ``n . x + c = 0`` of a piece (outward ``n``),
        ``n . o + c - r`` is a lower bound of their signed distance: apart, the
        plane separates them by at least that; overlapping, moving the
        primitive by minus that along ``n`` parts them, so the penetration
        depth is at most that much. The bound is the largest over the piece's
        faces (for a sphere whose centre is inside the piece, its exact signed
        distance). One matrix product over every plane of the object.
        """
        centres = self.hand_centres(gdata)[geoms]  # (m, 3)
        offsets = self._plane_offsets
        height = self._plane_normals.reshape(-1, 3) @ centres.T  # (k f, m)
        height += offsets.reshape(-1, 1)
        face = height.reshape(offsets.shape[0], offsets.shape[1], len(geoms)).max(axis=1)
        return face.T - self.hand_radii[geoms, None]

    def _tight_bounds(
        self, kernels: Any, gdata: Any, margin: float, skip: frozenset[int]
    ) -> np.ndarray:
        """The compiled lower bounds of every hand-object pair, (n_hand, pieces) [m].

        For the primitives not in ``skip`` and the pieces whose bounding-sphere
        bound (:meth:`_hand_object_bounds`' numbers) is below ``margin``: the
        largest of that, the hull planes against the primitive's own shape (a
        box by its faces, not its bounding sphere) and a box's axes against the
        piece's points (:func:`handgrasp.ik._collide_jit.object_bounds`), each a
        lower bound of coal's distance; the computation stops once the bound
        reaches ``margin`` plus :data:`BOUND_SLACK` (no query measures such a
        pair). Infinite elsewhere.
        """
        use = self._use.get(skip)
        if use is None:
            if len(self._use) > 64:
                self._use.clear()
            use = self._use[skip] = np.array([g not in skip for g in range(self.n_hand)])
        bound = np.empty(self._object_radii.shape)
        kernels.object_bounds(
            self.hand_frames(gdata),
            self._shape_half,
            self._shape_rho,
            self._object_radii,
            self._piece_centres,
            *self._faces,
            *self._points,
            use,
            margin,
            margin + self.BOUND_SLACK,
            bound,
        )
        return bound

    def hand_object(
        self,
        gdata: Any,
        margin: float,
        *,
        skip: frozenset[int] = frozenset(),
    ) -> list[Proximity]:
        """Hand-object pairs closer than ``margin`` [m].

        For each hand primitive only its nearest object piece is reported;
        the geometry ids in ``skip`` (e.g. :meth:`tips_of` some fingers) are left out.

        The answer is that of measuring every pair whose bounding-sphere bound
        is below ``margin`` (:meth:`distances`): per primitive the least exact
        distance, the lowest piece index among equal ones. Only the pairs it
        depends on are measured. Per primitive not skipped, each piece whose
        sphere bound is below ``margin`` gets a tighter bound (the larger of
        that and :meth:`_plane_bounds`); the piece of least bound is measured
        first, then the others whose bound is below both its distance and
        ``margin`` (plus :data:`BOUND_SLACK`): a piece farther by a lower bound
        cannot be nearer, nor closer than ``margin``.

        The fingertip spheres of :attr:`mesh_tips` are measured against the
        mesh itself instead (:func:`tip_distances`): their entry is the sphere's
        signed distance to the solid, the witness points on the sphere and the
        surface, the unit direction that increases it. Entries are in
        increasing hand geometry id.
        """
        geoms, pairs = self._hand_object_near(gdata, margin, self._piece_skip(skip))
        tips = self._tips_near(gdata, margin, skip)
        return self._merged(self._hand_object_proximities(gdata, geoms, pairs), tips)

    def _merged(self, pieces: list[tuple[int, Proximity]], tips: np.ndarray) -> list[Proximity]:
        """Piece entries and mesh-tip entries, in increasing hand geometry id."""
        both = pieces + self._tip_proximities(tips) if len(tips) else pieces
        if len(tips) and pieces:
            both.sort(key=lambda entry: entry[0])
        return [entry for _g, entry in both]

    def _hand_object_proximities(
        self, gdata: Any, geoms: np.ndarray, pairs: np.ndarray
    ) -> list[tuple[int, Proximity]]:
        """The measured hand-object pairs (hand geometry ids, collision-pair ids) as
        (geometry id, entry)."""
        out: list[tuple[int, Proximity]] = []
        results = gdata.distanceResults
        for g, pair in zip(geoms.tolist(), pairs.tolist(), strict=True):
            d, p1, p2, direction = self._pair(gdata, pair, results)
            out.append(
                (g, Proximity(self.hand_names[g], d, p1, p2, direction, int(self.hand_joint[g]), 0))
            )
        return out

    def _hand_object_near(
        self, gdata: Any, margin: float, skip: frozenset[int]
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`hand_object`'s answer as (hand geometry ids, collision-pair ids), measured."""
        none = (np.zeros(0, dtype=int), np.zeros(0, dtype=int))
        if self.object is None:
            return none
        slack = self.BOUND_SLACK
        kernels = self._collide(gdata)
        if kernels is not None:
            # The plane bounds against each primitive's own shape, compiled: cheap and
            # tight enough that they pay at any count (see _tight_bounds).
            # The rounds of _nearest_by_bounds, in kernels over the whole table.
            bound = self._tight_bounds(kernels, gdata, margin, skip)
            first = self._first
            todo = kernels.first_pieces(bound, self.object_pairs, self._have, margin + slack, first)
            self._fill(gdata, todo)
            todo = kernels.other_pieces(
                bound, self.object_pairs, first, self._exact, self._have, margin, slack
            )
            self._fill(gdata, todo)
            return kernels.nearest_pieces(  # type: ignore[no-any-return]
                bound, self.object_pairs, first, self._exact, margin, slack
            )
        table = self._hand_object_bounds(gdata)
        live = table.min(axis=1) < margin
        for g in skip:
            live[g] = False
        geoms = np.flatnonzero(live)
        if not len(geoms):
            return none
        sphere = table[geoms]
        near = sphere < margin
        if int(near.sum()) <= self.FEW_CANDIDATES:
            # Few pairs: measuring them all costs less than the plane bounds.
            pairs = self.object_pairs[geoms]
            exact = np.full(sphere.shape, np.inf)
            exact[near] = self._measure(gdata, pairs[near])
            return self._nearest(geoms, pairs, exact, margin)
        bound = np.maximum(sphere, self._plane_bounds(gdata, geoms))
        bound[~near] = np.inf  # never measured (nor by distances(margin))
        first = np.argmin(bound, axis=1)
        reach = bound[np.arange(len(geoms)), first] < margin + slack
        geoms, bound, first = geoms[reach], bound[reach], first[reach]
        if not len(geoms):
            return none
        return self._nearest_by_bounds(gdata, geoms, bound, first, margin)

    def _nearest_by_bounds(
        self, gdata: Any, geoms: np.ndarray, bound: np.ndarray, first: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per primitive ``geoms[i]`` (lower bounds ``bound[i]`` of its pieces, infinite for
        those never measured, ``first[i]`` the least, below ``margin`` plus the slack), its
        nearest piece closer than ``margin``: the piece of least bound is measured, then
        those whose bound is below both its distance and ``margin`` (plus
        :data:`BOUND_SLACK`); the others cannot be nearer, nor closer than ``margin``."""
        slack = self.BOUND_SLACK
        pairs = self.object_pairs[geoms]
        rows = np.arange(len(geoms))
        exact = np.full(bound.shape, np.inf)
        exact[rows, first] = self._measure(gdata, pairs[rows, first])
        maybe = bound < np.minimum(margin, exact[rows, first])[:, None] + slack
        maybe[rows, first] = False
        if maybe.any():
            exact[maybe] = self._measure(gdata, pairs[maybe])
        return self._nearest(geoms, pairs, exact, margin)

    #: :meth:`hand_object_least` measures the pairs of least bound this many at a time.
    LEAST_CHUNK = 4

    def hand_object_least(
        self, gdata: Any, margin: float, below: float
    ) -> tuple[float, list[Proximity]]:
        """:meth:`_least_parts` with its entries as :class:`Proximity` (see there)."""
        least, kept, kept_pairs, tips_kept = self._least_parts(gdata, margin, below)
        return least, self._merged(
            self._hand_object_proximities(gdata, kept, kept_pairs), tips_kept
        )

    def hand_object_least_named(
        self, gdata: Any, margin: float, below: float
    ) -> tuple[float, list[tuple[str, float]]]:
        """:meth:`hand_object_least` with each entry as its (name, distance) only.

        The same least distance and, entry for entry in the same order, the
        same names and distances, without reading the witness points and
        directions from coal (what a verdict's reasons need).
        """
        least, kept, kept_pairs, tips_kept = self._least_parts(gdata, margin, below)
        names, exact = self.hand_names, self._exact
        pieces = [
            (g, (names[g], float(exact[pair])))
            for g, pair in zip(kept.tolist(), kept_pairs.tolist(), strict=True)
        ]
        if not len(tips_kept):
            return least, [entry for _g, entry in pieces]
        tip_ids = self._tip_ids.tolist()
        both = pieces + [
            (tip_ids[i], (names[tip_ids[i]], float(self._tip_d[i]))) for i in tips_kept.tolist()
        ]
        if pieces:
            both.sort(key=lambda entry: entry[0])  # as _merged
        return least, [entry for _g, entry in both]

    def _least_parts(
        self, gdata: Any, margin: float, below: float
    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """What a verdict reads of ``hand_object(gdata, margin)``, measuring fewer pairs.

        Returns the least distance [m] of its entries (``margin`` when it has
        none) and its entries whose distance is below ``below`` (taken no more
        than ``margin``), in its order (here as the primitives, their collision
        pairs and the indices of the mesh tips kept): the same values, bit for bit, as
        reading them off :meth:`hand_object`. That query measures, per
        primitive, every piece that could be its nearest; here, with the same
        bounds (the larger of the sphere and :meth:`_plane_bounds`, slack
        :data:`BOUND_SLACK`), per primitive the pairs :meth:`hand_object` would
        measure with margin ``below`` (its entries below ``below``), then the others in
        increasing bound, :data:`LEAST_CHUNK` at a time, while a bound is below
        the least distance measured so far and ``margin``: a pair farther by a
        lower bound cannot be the least. The :attr:`mesh_tips` are measured
        against the mesh first (as in :meth:`hand_object`); their least distance
        bounds the pieces' search too.
        """
        below = min(below, margin)
        none = np.zeros(0, dtype=int)
        if self.object is None:
            return margin, none, none, none
        tips = self._tips_near(gdata, margin, frozenset())
        tip_least = float(self._tip_d[tips].min()) if len(tips) else math.inf
        tips_kept = tips[self._tip_d[tips] < below]
        kernels = self._collide(gdata)
        if kernels is not None:
            tight = self._tight_bounds(kernels, gdata, margin, self.mesh_tips)
            geoms = (tight.min(axis=1) < math.inf).nonzero()[0]
        else:
            table = self._hand_object_bounds(gdata)
            live = table.min(axis=1) < margin
            if len(self._tip_ids):
                live[self._tip_ids] = False
            geoms = np.flatnonzero(live)
        if not len(geoms):
            least = tip_least if tip_least < margin else margin
            return least, none, none, tips_kept
        slack = self.BOUND_SLACK
        if kernels is not None:
            bound = tight[geoms]
        else:
            sphere = table[geoms]
            bound = np.maximum(sphere, self._plane_bounds(gdata, geoms))
            bound[sphere >= margin] = np.inf  # not among hand_object's pairs
        pairs = self.object_pairs[geoms]
        exact = np.full(bound.shape, np.inf)
        # Per primitive, as hand_object with margin ``below``: the piece of least bound,
        # then the others whose bound is below both its distance and ``below``.
        rows = np.arange(len(geoms))
        first = np.argmin(bound, axis=1)
        take = rows[bound[rows, first] < below + slack]
        if len(take):
            exact[take, first[take]] = self._measure(gdata, pairs[take, first[take]])
        deep = bound < np.minimum(below, exact[rows, first])[:, None] + slack
        deep[take, first[take]] = False
        if deep.any():
            exact[deep] = self._measure(gdata, pairs[deep])
        best = min(float(exact.min()), tip_least)
        flat_bound, flat_exact, flat_pairs = bound.reshape(-1), exact.reshape(-1), pairs.reshape(-1)
        done = np.isfinite(flat_exact)
        rest = np.flatnonzero(~done & (flat_bound < min(best, margin) + slack))
        order = rest[np.argsort(flat_bound[rest], kind="stable")]
        i = 0
        while i < len(order):
            limit = min(best, margin) + slack
            chunk = order[i : i + self.LEAST_CHUNK]
            chunk = chunk[flat_bound[chunk] < limit]
            if not len(chunk):
                break
            measured = self._measure(gdata, flat_pairs[chunk])
            flat_exact[chunk] = measured
            best = min(best, float(measured.min()))
            i += len(chunk)
        least = best if best < margin else margin
        # A primitive closer than ``below``: every piece nearer than its least-bound one was
        # measured (its bound is lower), so its nearest measured piece is its nearest.
        kept, kept_pairs = self._nearest(geoms, pairs, exact, below)
        return least, kept, kept_pairs, tips_kept

    @staticmethod
    def _nearest(
        geoms: np.ndarray, pairs: np.ndarray, exact: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per primitive ``geoms[i]``, its least ``exact[i]`` if below ``margin`` (lowest piece):
        the primitives kept and their pairs."""
        best_piece = np.argmin(exact, axis=1)  # the lowest index among equal distances
        rows = np.arange(len(geoms))
        keep = exact[rows, best_piece] < margin
        return geoms[keep], pairs[rows[keep], best_piece[keep]]

    def finger_finger_named(self, gdata: Any, margin: float) -> list[tuple[str, float]]:
        """:meth:`finger_finger` as (name, distance) per entry, in its order, without the
        witness points and directions (read from coal one by one)."""
        fingers, exact = self.hand_finger, self._exact
        out = []
        for i in self._finger_near(gdata, margin).tolist():
            ga, gb, pair = self.finger_pairs[i].tolist()
            out.append((f"{fingers[ga]}/{fingers[gb]}", float(exact[pair])))
        return out

    def finger_finger(self, gdata: Any, margin: float) -> list[Proximity]:
        """Pairs of primitives on different fingers closer than ``margin`` [m]."""
        out: list[Proximity] = []
        results = gdata.distanceResults
        for i in self._finger_near(gdata, margin).tolist():
            ga, gb, pair = self.finger_pairs[i]
            d, p1, p2, direction = self._pair(gdata, pair, results)
            name = f"{self.hand_finger[ga]}/{self.hand_finger[gb]}"
            out.append(
                Proximity(
                    name, d, p1, p2, direction, int(self.hand_joint[ga]), int(self.hand_joint[gb])
                )
            )
        return out

    def _finger_near(self, gdata: Any, margin: float) -> np.ndarray:
        """Rows of ``finger_pairs`` closer than ``margin`` (measured), in order."""
        if len(self.finger_pairs) == 0:
            return np.zeros(0, dtype=int)
        kernels = self._collide(gdata)
        if kernels is not None:
            # Sphere bound below margin (as below), then the box-axis bound (compiled).
            bound = np.empty(len(self._ff_pair))
            kernels.finger_bounds(
                *(self.hand_frames(gdata), self._shape_half, self._shape_rho),
                *(self._ff_first, self._ff_second, self._ff_radii, margin, bound),
            )
            near = (bound < margin + self.BOUND_SLACK).nonzero()[0]
        else:
            near = np.flatnonzero(self._finger_bounds(gdata) < margin)
        if not len(near):
            return near
        dist = self._measure(gdata, self._ff_pair[near])
        return near[dist < margin]

    def near_arrays(
        self, gdata: Any, margin: float, *, skip: frozenset[int] = frozenset()
    ) -> tuple[np.ndarray, ...] | None:
        """``hand_object(gdata, margin, skip=skip) + finger_finger(gdata, margin)`` as arrays.

        Returns None when nothing is near, else (distance (k,), point (k, 3),
        other_point (k, 3), direction (k, 3), joint (k,), other_joint (k,)),
        row for row the fields of those :class:`Proximity` lists (the IK loop
        needs only these, and builds no objects).
        """
        geoms, ho_pairs = self._hand_object_near(gdata, margin, self._piece_skip(skip))
        tips = self._tips_near(gdata, margin, skip) if len(self._tip_ids) else self._tip_ids
        ff = self._finger_near(gdata, margin)
        n_ho = len(ho_pairs)
        if n_ho + len(tips) + len(ff) == 0:
            return None
        joint = self.hand_joint[geoms]
        other = np.zeros(n_ho, dtype=int)
        pairs = ho_pairs
        if len(ff):
            fp = self.finger_pairs[ff]
            pairs = np.concatenate([ho_pairs, fp[:, 2]])
            joint = np.concatenate([joint, self.hand_joint[fp[:, 0]]])
            other = np.concatenate([other, self.hand_joint[fp[:, 1]]])
        results = gdata.distanceResults
        picked = [results[pair] for pair in pairs.tolist()]
        # Each field for all pairs at once; the direction as in _pair (the unit -normal).
        direction = -np.array([res.normal for res in picked]).reshape(-1, 3)
        norm = np.sqrt(np.add.reduce(direction * direction, 1))
        unit = norm > 1e-12
        direction[unit] /= norm[unit, None]
        fields = (
            self._exact[pairs],  # each measured at this update: the results' min_distance
            np.array([res.getNearestPoint1() for res in picked]).reshape(-1, 3),
            np.array([res.getNearestPoint2() for res in picked]).reshape(-1, 3),
            direction,
            joint,
            other,
        )
        if not len(tips):
            return fields
        # The mesh tips' rows among the hand-object rows, in increasing geometry id.
        tip_geoms = self._tip_ids[tips]
        tip_fields = (
            self._tip_d[tips],
            self._tip_p[tips],
            self._tip_q[tips],
            self._tip_u[tips],
            self.hand_joint[tip_geoms],
            np.zeros(len(tips), dtype=int),
        )
        order = np.argsort(np.concatenate([geoms, tip_geoms]), kind="stable")
        return tuple(
            np.concatenate([np.concatenate([f[:n_ho], t])[order], f[n_ho:]])
            for f, t in zip(fields, tip_fields, strict=True)
        )
