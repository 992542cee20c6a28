"""Contact regions for a fourth finger (the paper's section II-B, and its completion).

Given an initial three-contact force-closure grasp P_0, P_1, P_2 (cone axes
``u_a = -n_a``, half-angle ``alpha``), a point X on a face A_l (outward normal
``n_l``) is a good fourth contact with lift set L when, for every ``c`` in L,
the triple ``T_c`` = (the two initial contacts other than ``c``, X) is force
closure: then contact ``c`` can be lifted, and so can X (the initial grasp).

Certificates. Each triple (A, B, X) is certified by a sufficient condition
(the note after the paper's Proposition 1): a pair of its contacts whose
segment lies strictly inside both friction cones (an *antipodal* pair), and
the line of that pair meeting the open cone of the third contact. With
internal force ``f = (pair squeeze) + eps * (edge tensions toward a point y of
the line inside the third cone)`` every force is strictly inside its cone, so
the triple is FC. For ``T = (a, b, X)`` there are three such certificates:

* ``(a, X)`` antipodal, line a-X meets C_b:  X in K_a & O_a & M_ab
* ``(b, X)`` antipodal, line b-X meets C_a:  X in K_b & O_b & M_ba
* ``(a, b)`` antipodal, line a-b meets C_X:  X in Q_ab   (only if a, b antipodal)

with, on the face plane, ``K_a = C_fa`` (X - P_a inside cone a), ``O_a = C_fo``
(X - P_a within alpha of n_l, i.e. P_a inside the cone at X), ``M_ab`` = {X :
line P_a-X meets C_b} and ``Q_ab`` = {X : line P_a-P_b meets the cone at X}.

The paper's R_i is the first certificate used for both triples containing
P_i: ``R_i = A_l & C_fi & C_fo & M_ij & M_ik`` (lift {j, k}). Its step 3 uses the
wedges S_ij (planes through L_ij that cut C_fj); a line meeting C_fj lies in
such a plane, so ``M_ij`` is inside ``S_ij`` and is what the proof of 3.2-3.4
actually needs; with ``L_ij`` inside ``C_fj`` (case 3.1) ``M_ij`` is the whole
plane, exactly as in the paper. The step-1 test (angle between n_l and -n_i
below 2 alpha) prunes faces. Every other combination of certificates is the
*completion* (``source: "completion"``), which covers the C1 pairs inside the
initial grasp that the paper's construction misses.

Construction (:mod:`handgrasp.region_sets` holds the sets). Faces are pruned
for all faces at once (step 1, and the disk ``O_a`` against each face). Each
surviving set is classified on its face by the face's vertices and by bounds:
FULL (it holds the whole face), OUT (it surely misses it) or PART. A face whose
certificates are all FULL or OUT gets its regions without any polygon work
(on fine meshes, nearly every face); only faces crossed by a set boundary are
clipped. Every set is convex; its polygon is built from boundary points in
closed form (conic sections along the cone generators, the tangent planes of
the line sets) and refined until every chord is within ``tolerance`` of the
true boundary, and each vertex is kept only when the exact oracle accepts it,
so a point strictly inside a returned region satisfies its certificates
exactly, whatever the approximation. Regions are then intersected with the
face, which may be non-convex and have holes.

Patches. On curved objects one region spreads over many small faces: regions
with the same lift set on the same or adjacent faces (sharing a mesh edge)
form one *patch* (``Region.patch``, ``RegionSet.patches()``).
"""

from __future__ import annotations

import functools
import gc
import itertools
import math
import time
import weakref
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, TypeAlias

import numpy as np
import numpy.typing as npt
import shapely
import shapely.errors
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from shapely.geometry.base import BaseGeometry

from handgrasp import region_sets as rs_
from handgrasp._fc3 import compiled
from handgrasp._validate import as_mu, as_points, as_positive, readonly
from handgrasp.closure import force_closure
from handgrasp.cones import direction_in_cone
from handgrasp.exceptions import ContactOffSurfaceError, InvalidArgumentError, NotForceClosureError
from handgrasp.polyhedron import Contacts, FaceArrays, Polyhedron, expand_ranges
from handgrasp.region_sets import CHAIN, CONE, FULL, LINE, OUT, PART, RAY

#: Default approximation bound, as a fraction of the object size (bounding-box diagonal).
DEFAULT_TOLERANCE = 1e-3

#: The four lift sets a region can have, and their index in per-face tables.
LIFT_SETS = ((0, 1), (0, 2), (1, 2), (0, 1, 2))
#: The two contacts other than each i.
_OTHERS = ((1, 2), (0, 2), (0, 1))
#: Per lift set, the contacts i whose paper R_i (which lifts the two others) it holds.
_PAPER_IN = tuple(tuple(i for i in range(3) if set(_OTHERS[i]) <= set(lift)) for lift in LIFT_SETS)
#: The lift index of each bit set of triples (-1: fewer than two), and per lift set
#: whether it holds each paper R_i (for the compiled overlay, ``_overlay_jit``).
_LIFT_OF_BITS = np.full(8, -1, dtype=np.int64)
for _k, _lift in enumerate(LIFT_SETS):
    _LIFT_OF_BITS[sum(1 << _c for _c in _lift)] = _k
_PAPER_IN_TABLE = np.array([[i in _PAPER_IN[k] for i in range(3)] for k in range(len(LIFT_SETS))])
#: Largest side of the grid of face samples that look for interior points of chain sets.
_GRID = 12


@dataclass(frozen=True, eq=False)
class Region:
    """A region of one face where a fourth contact keeps its lift promise."""

    #: Face index in the polyhedron.
    face: int
    #: Initial contacts (0..2) each of which may be lifted with P4 anywhere inside.
    lift: tuple[int, ...]
    #: ``"paper"`` (the paper's R_i) or ``"completion"``.
    source: str
    #: The paper's case ("3.1".."3.4") of the contact i whose R_i this is; None
    #: for completion regions.
    case: str | None
    #: The region in the face's 2-D frame (shapely Polygon or MultiPolygon) [m].
    polygon: BaseGeometry
    #: Patch id: regions with the same lift set on the same or adjacent faces share it.
    patch: int = -1

    @property
    def area(self) -> float:
        """Area [m^2]."""
        return float(self.polygon.area)


@dataclass(frozen=True)
class Patch:
    """Regions with one lift set over a connected set of faces."""

    #: Patch id (``Region.patch``), numbered by descending area.
    id: int
    lift: tuple[int, ...]
    #: Faces the patch spans, ascending.
    faces: tuple[int, ...]
    #: Indices into ``RegionSet.regions``.
    regions: tuple[int, ...]
    #: Total area [m^2].
    area: float
    #: Sources of its regions (``"paper"``, ``"completion"``).
    sources: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class RegionSet:
    """All fourth-finger regions for an initial grasp on an object."""

    polyhedron: Polyhedron
    #: The initial contacts, snapped onto the object.
    contacts: Contacts
    mu: float
    #: Approximation bound of the region boundaries [m].
    tolerance: float
    regions: tuple[Region, ...]
    #: Friction-angle margin [rad] of the initial grasp.
    initial_margin: float
    #: Wall time of the construction [s].
    seconds: float = field(default=0.0, compare=False)

    def __len__(self) -> int:
        return len(self.regions)

    @property
    def empty(self) -> bool:
        """True when no face admits a fourth contact with a lift promise."""
        return not self.regions

    @functools.cached_property
    def areas(self) -> list[float]:
        """``[r.area for r in regions]`` [m^2], from one shapely call."""
        polygons = np.empty(len(self.regions), dtype=object)
        polygons[:] = [r.polygon for r in self.regions]
        return [float(a) for a in shapely.area(polygons).tolist()]

    def patches(self) -> list[Patch]:
        """The patches, largest first."""
        groups: dict[int, list[int]] = {}
        for k, r in enumerate(self.regions):
            groups.setdefault(r.patch, []).append(k)
        areas = self.areas
        out = []
        for pid, idx in groups.items():
            regs = [self.regions[k] for k in idx]
            out.append(
                Patch(
                    pid,
                    regs[0].lift,
                    tuple(sorted({r.face for r in regs})),
                    tuple(idx),
                    float(sum(areas[k] for k in idx)),
                    tuple(sorted({r.source for r in regs}, key=lambda s: s != "paper")),
                )
            )
        out.sort(key=lambda p: p.id)
        return out

    def lift_at(self, points: npt.ArrayLike, faces: npt.ArrayLike) -> list[tuple[int, ...]]:
        """The promised lift set at each point (union over the regions holding it).

        Points on the boundary of a region do not count as inside it.
        """
        pts = as_points("points", points)
        face_idx = np.asarray(faces, dtype=int).reshape(-1)
        out: list[set[int]] = [set() for _ in range(len(pts))]
        by_face: dict[int, list[Region]] = {}
        for region in self.regions:
            by_face.setdefault(region.face, []).append(region)
        for f in np.unique(face_idx):
            regs = by_face.get(int(f))
            if not regs:
                continue
            sel = np.flatnonzero(face_idx == f)
            uv = self.polyhedron.faces[int(f)].to_plane(pts[sel])
            for region in regs:
                inside = shapely.contains_xy(region.polygon, uv[:, 0], uv[:, 1])
                for k in sel[inside]:
                    out[k].update(region.lift)
        return [tuple(sorted(s)) for s in out]

    def polygons_3d(self, region: Region) -> list[dict[str, Any]]:
        """The region's polygons as 3-D point lists (regions JSON layout)."""
        face = self.polyhedron.faces[region.face]
        geoms = getattr(region.polygon, "geoms", [region.polygon])
        out = []

        def ring_3d(ring: Any) -> list[list[float]]:
            xyz = face.from_plane(np.asarray(ring.coords)[:-1]).tolist()
            return [p for k, p in enumerate(xyz) if p != xyz[k - 1]]  # as _all_polygons_3d

        for g in geoms:
            if g.is_empty or g.geom_type != "Polygon":
                continue
            exterior = ring_3d(g.exterior)
            if len(exterior) >= 3:
                holes = [h for h in map(ring_3d, g.interiors) if len(h) >= 3]
                out.append({"exterior": exterior, "holes": holes})
        return out

    def _all_polygons_3d(self) -> list[list[dict[str, Any]]]:
        """:meth:`polygons_3d` of every region, in one pass over all their rings."""
        n = len(self.regions)
        if not n:
            return []
        geoms = np.array([r.polygon for r in self.regions], dtype=object)
        parts, region_of = shapely.get_parts(geoms, return_index=True)
        keep = (shapely.get_type_id(parts) == 3) & ~shapely.is_empty(parts)
        parts, region_of = parts[keep], region_of[keep]
        n_holes = shapely.get_num_interior_rings(parts)
        # Rings in order: each part's exterior, then its holes.
        ring_part = np.repeat(np.arange(len(parts)), n_holes + 1)
        ring_k = np.arange(len(ring_part)) - np.repeat(
            np.cumsum(n_holes + 1) - n_holes - 1, n_holes + 1
        )
        rings = np.where(
            ring_k == 0,
            shapely.get_exterior_ring(parts[ring_part]),
            shapely.get_interior_ring(parts[ring_part], np.maximum(ring_k - 1, 0)),
        )
        coords, ring_of = shapely.get_coordinates(rings, return_index=True)
        last = np.r_[ring_of[1:] != ring_of[:-1], True]
        coords, ring_of = coords[~last], ring_of[~last]  # drop the closing points
        faces = np.array([r.face for r in self.regions])[region_of[ring_part[ring_of]]]
        xyz = self.polyhedron.face_arrays.from_plane(faces, coords)
        # Vertices a hair apart in the plane can map onto the same 3-D point: drop
        # a vertex equal to the one before it in its ring (the first is compared
        # with the last), and then rings left with fewer than 3 vertices.
        bounds = np.searchsorted(ring_of, np.arange(len(rings) + 1))
        prev = np.arange(len(xyz)) - 1
        starts = bounds[:-1][bounds[:-1] < bounds[1:]]
        prev[starts] = bounds[1:][bounds[:-1] < bounds[1:]] - 1
        keep = ~np.all(xyz == xyz[prev], axis=1)
        ring_of = ring_of[keep]
        points = xyz[keep].tolist()
        bounds = np.searchsorted(ring_of, np.arange(len(rings) + 1))
        out: list[list[dict[str, Any]]] = [[] for _ in range(n)]
        dropped = False  # the current part's exterior was degenerate
        for k in range(len(rings)):
            ring = points[bounds[k] : bounds[k + 1]]
            region = out[int(region_of[ring_part[k]])]
            if ring_k[k] == 0:
                dropped = len(ring) < 3
                if not dropped:
                    region.append({"exterior": ring, "holes": []})
            elif not dropped and len(ring) >= 3:
                region[-1]["holes"].append(ring)
        return out

    def to_json(self, candidates: Iterable[Any] = ()) -> dict[str, Any]:
        """The ``handgrasp.regions/1`` document (DESIGN.md), with each region's ``patch``."""
        c = self.contacts
        return {
            "schema": "handgrasp.regions/1",
            "object": self.polyhedron.describe(),
            "mu": self.mu,
            "contacts": [
                {"point": p.tolist(), "face": int(f), "normal": n.tolist()}
                for p, f, n in zip(c.points, c.faces, c.normals, strict=True)
            ],
            "regions": [
                {
                    "face": r.face,
                    "lift": list(r.lift),
                    "source": r.source,
                    "case": r.case,
                    "polygons": polys,
                    "area": r.area,
                    "patch": r.patch,
                }
                for r, polys in zip(self.regions, self._all_polygons_3d(), strict=True)
            ],
            "candidates": [cand.to_json() for cand in candidates],
            "tolerance": self.tolerance,
            "initial_margin_rad": self.initial_margin,
        }


# --------------------------------------------------------------------------- #
# Inputs.
# --------------------------------------------------------------------------- #


def initial_contacts(
    polyhedron: Polyhedron, contacts: Any, faces: npt.ArrayLike | None = None
) -> Contacts:
    """The initial contacts on their faces.

    ``contacts`` is an array of points, or anything with ``points`` and
    ``faces`` (:class:`~handgrasp.polyhedron.Contacts`, an initial grasp). When
    faces are known (given or carried), each point is projected onto its own
    face, which must be within the contact tolerance: a contact keeps the face
    it was chosen on. Bare points are snapped to the nearest face.

    Raises:
        ContactOffSurfaceError: a point is not on (its) face.
        InvalidArgumentError: a face index out of range.
    """
    if faces is None and hasattr(contacts, "points") and hasattr(contacts, "faces"):
        faces = contacts.faces
    raw = contacts.points if hasattr(contacts, "points") else contacts
    pts = as_points("contacts", raw, 3)
    if faces is None:
        return polyhedron.snap(pts)
    face_idx = np.asarray(faces).reshape(-1)
    n_faces = polyhedron.n_faces
    if face_idx.dtype.kind in "iu":  # integers: only the count and the range to check
        bad = face_idx.shape != (3,) or not bool(((face_idx >= 0) & (face_idx < n_faces)).all())
    else:
        bad = bool(
            face_idx.shape != (3,)
            or not np.all(np.isfinite(face_idx.astype(float)))
            or np.any(face_idx != np.round(face_idx.astype(float)))
            or np.any((face_idx < 0) | (face_idx >= n_faces))
        )
    if bad:
        raise InvalidArgumentError(
            "faces", face_idx.tolist(), f"three face indices in 0..{n_faces - 1}"
        )
    face_idx = face_idx.astype(int)
    fa = polyhedron.face_arrays
    kernel = compiled("_sets_jit")
    if kernel is not None:  # the lines below in one pass (the in-plane distance by rounding)
        on_plane, nrm, dist = kernel.snap_to_faces(
            pts, face_idx.astype(np.int64, copy=False), fa.normals, fa.offsets, fa.origins,
            fa.axes, *_face_rings(fa),
        )  # fmt: skip
    else:
        nrm = fa.normals[face_idx]  # fancy indexing: a copy
        height = np.einsum("ij,ij->i", pts, nrm) - fa.offsets[face_idx]
        on_plane = pts - height[:, None] * nrm
        uv = fa.to_plane(face_idx, on_plane)
        off_face = shapely.distance(fa.polygons[face_idx], shapely.points(uv))
        dist = np.hypot(height, off_face)
    tol = polyhedron.contact_tolerance
    for i in range(3):
        if dist[i] > tol:
            raise ContactOffSurfaceError(i, pts[i], float(dist[i]), tol)
    return Contacts(readonly(on_plane), readonly(face_idx), readonly(nrm), readonly(dist))


# --------------------------------------------------------------------------- #
# Face pruning over whole meshes.
# --------------------------------------------------------------------------- #


def disk_meets_faces(
    fa: FaceArrays,
    faces: np.ndarray,
    apex: np.ndarray,
    sign: float | np.ndarray,
    alpha: float,
) -> np.ndarray:
    """Whether ``{X on face f : X - apex within alpha of sign * n_f}`` meets face f.

    With the cone axis along the plane normal the section is exactly the open
    disk of radius ``h tan(alpha)`` about the foot of ``apex``, ``h`` the
    signed height of the plane above ``apex`` along ``sign * n``. ``apex`` is
    one point (3,) or one per face (m, 3); ``sign`` one value or one per face (m,).
    """
    apex = np.asarray(apex, dtype=float)
    if apex.shape != (len(faces), 3):
        apex = np.broadcast_to(apex, (len(faces), 3))
    kernel = compiled("_sets_jit")
    if kernel is not None and len(faces):
        return kernel.disks_meet_faces(  # type: ignore[no-any-return]
            np.ascontiguousarray(faces, dtype=np.int64), np.ascontiguousarray(apex),
            np.ascontiguousarray(np.broadcast_to(sign, len(faces)), dtype=float), fa.normals,
            fa.offsets, fa.origins, fa.axes, fa.bounds, _face_centres_uv(fa), fa.radii,
            math.tan(alpha), *_face_rings(fa),
        )  # fmt: skip
    nrm = fa.normals[faces]
    h = sign * (fa.offsets[faces] - rs_._dot3(nrm, apex))
    radius = h * math.tan(alpha)
    # The foot in the face's frame, summed as the kernel sums (fa.to_plane's einsum
    # sums in this order on x86-64).
    foot = rs_._dot3((apex - fa.origins[faces])[:, None, :], fa.axes[faces])
    b = fa.bounds[faces]
    # max(lo - x, 0, x - hi) in that order (np.maximum.reduce of the three, without the stack).
    dx = np.maximum(np.maximum(b[:, 0] - foot[:, 0], 0.0), foot[:, 0] - b[:, 2])
    dy = np.maximum(np.maximum(b[:, 1] - foot[:, 1], 0.0), foot[:, 1] - b[:, 3])
    out = (h > 0.0) & (dx * dx + dy * dy < radius * radius)
    # The face's enclosing circle decides most faces: inside the disk, or clear of it.
    centre = _face_centres_uv(fa)[faces]
    gap = np.linalg.norm(foot - centre, axis=1)
    sure_in = out & (gap + fa.radii[faces] < radius)
    out &= gap - fa.radii[faces] < radius
    sel = np.flatnonzero(out & ~sure_in)
    if len(sel):
        rings = _face_rings(fa) if rs_.convex_kernel_available() else None
        d = rs_.distances(fa.polygons, faces[sel], foot[sel], rings)
        out[sel] = d < radius[sel]
    return out


#: Ring arrays of the face polygons per FaceArrays (by id, with a weak reference
#: that drops the entry with the arrays): every ring (:func:`region_sets.ring_arrays`),
#: the open exterior rings (:func:`region_sets.exterior_rings`) and the centres'
#: plane coordinates.
_RINGS: dict[int, tuple[weakref.ref[FaceArrays], dict[str, Any]]] = {}


def _face_ring_cache(fa: FaceArrays) -> dict[str, Any]:
    key = id(fa)
    hit = _RINGS.get(key)
    if hit is None or hit[0]() is not fa:

        def drop(_ref: weakref.ref[FaceArrays]) -> None:
            _RINGS.pop(key, None)

        hit = _RINGS[key] = (weakref.ref(fa, drop), {})
    return hit[1]


def _face_rings(fa: FaceArrays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ring arrays of every face polygon of ``fa``, built once."""
    cache = _face_ring_cache(fa)
    if "all" not in cache:
        cache["all"] = rs_.ring_arrays(fa.polygons)
    return cache["all"]  # type: ignore[no-any-return]


def _face_centres_uv(fa: FaceArrays) -> np.ndarray:
    """The centres of the faces' enclosing circles in their frames (F, 2), built once."""
    cache = _face_ring_cache(fa)
    if "centre_uv" not in cache:
        cache["centre_uv"] = fa.to_plane(np.arange(len(fa.centres)), fa.centres)
    return cache["centre_uv"]  # type: ignore[no-any-return]


def _face_exteriors(fa: FaceArrays) -> tuple[np.ndarray, np.ndarray]:
    """Open exterior rings of every face polygon of ``fa``, built once."""
    cache = _face_ring_cache(fa)
    if "exterior" not in cache:
        cache["exterior"] = rs_.exterior_rings(fa.polygons)
    return cache["exterior"]  # type: ignore[no-any-return]


# --------------------------------------------------------------------------- #
# The construction.
# --------------------------------------------------------------------------- #


class _Rows:
    """Blocks of set rows, numbered as they are added."""

    def __init__(self) -> None:
        self.blocks: list[dict[str, Any]] = []
        self.n = 0

    def add(self, kind: int, face: np.ndarray, **params: Any) -> np.ndarray:
        ids = np.arange(self.n, self.n + len(face))
        self.n += len(face)
        self.blocks.append({"kind": kind, "face": face, **params})
        return ids


class _Certs:
    """Certificates: (face, triple c, pair contact or -1, up to three set rows)."""

    def __init__(self) -> None:
        # Blocks as given; the arrays are built once, in :meth:`arrays`.
        self.parts: list[tuple[np.ndarray, int, int, tuple[np.ndarray | int, ...]]] = []

    def add(self, face: np.ndarray, c: int, first: int, *sets: np.ndarray | int) -> None:
        self.parts.append((face, c, first, sets))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if not self.parts:
            z = np.zeros(0, dtype=int)
            return z, z, z, np.zeros((0, 3), dtype=int)
        sizes = [len(p[0]) for p in self.parts]
        face = np.concatenate([p[0] for p in self.parts])
        c = np.repeat(np.array([p[1] for p in self.parts], dtype=int), sizes)
        first = np.repeat(np.array([p[2] for p in self.parts], dtype=int), sizes)
        sets = np.full((len(face), 3), -1)
        lo = 0
        for (_, _, _, cols), m in zip(self.parts, sizes, strict=True):
            for j, col in enumerate(cols):
                sets[lo : lo + m, j] = col
            lo += m
        return face, c, first, sets


#: Largest (point, face) batch of the concurrent certificates' disk tests done at once.
_BATCH_DISKS = 50_000

#: Fewest faces to decompose in one batch (:func:`_decompose_batch`); fewer go one
#: by one (:func:`_decompose`), which then costs less than the batch's fixed overhead.
_BATCH_FACES = 24

#: Points z = A + t (B - A) from which concurrent-force certificates are built
#: (values outside (0, 1) would make the forces meet outside the triangle; on
#: the built-in objects they certified nothing the others did not).
_CONCURRENT_T = (1 / 4, 1 / 2, 3 / 4)


def contact_regions(
    polyhedron: Polyhedron,
    contacts: Any,
    mu: float,
    *,
    faces: npt.ArrayLike | None = None,
    tolerance: float | None = None,
    completion: bool = True,
    only: npt.ArrayLike | None = None,
) -> RegionSet:
    """Regions of the object's faces for a fourth finger (paper §II-B plus completion).

    Parameters
    ----------
    polyhedron : Polyhedron
        The object.
    contacts : array-like, shape (3, 3), or Contacts / InitialGrasp
        The initial three contacts [m]. Objects carrying ``faces`` keep them.
    mu : float
        Friction coefficient.
    faces : array-like of int, shape (3,), optional
        The face of each contact (from where it was chosen). Without it bare
        points are snapped to the nearest face.
    tolerance : float, optional
        Approximation bound of the conic boundaries [m]; default
        ``DEFAULT_TOLERANCE`` times the object size. Regions always lie inside
        the true sets, so soundness does not depend on it.
    completion : bool
        Also compute the completion regions (C1 pairs inside the initial grasp
        and mixed certificates).
    only : array-like of int, optional
        Compute the regions of these faces only (e.g. the faces a finger can
        reach); the other faces get none. Default: every face.

    Raises:
        ContactOffSurfaceError: a contact is not on the surface (or its face).
        DegenerateContactsError: coincident or collinear contacts.
        NotForceClosureError: the initial grasp is not force closure.
        InvalidFrictionError, ShapeError, NonFiniteInputError: bad input.
    """
    t0 = time.perf_counter()
    mu = as_mu(mu)
    alpha = math.atan(mu)
    snapped = initial_contacts(polyhedron, contacts, faces)
    pts, nrm = snapped.points, snapped.normals
    initial = force_closure(pts, nrm, mu)
    if not initial.is_force_closure:
        raise NotForceClosureError(initial.margin, mu, initial.min_mu)
    tol = (
        DEFAULT_TOLERANCE * polyhedron.size
        if tolerance is None
        else as_positive("tolerance", tolerance)
    )
    allowed = None
    if only is not None:
        allowed = np.zeros(polyhedron.n_faces, dtype=bool)
        idx = np.asarray(only, dtype=int).reshape(-1)
        if len(idx) and (idx.min() < 0 or idx.max() >= polyhedron.n_faces):
            raise InvalidArgumentError(
                "only", idx.tolist(), f"face indices in 0..{polyhedron.n_faces - 1}"
            )
        allowed[idx] = True
    regions = _construct(polyhedron, pts, -nrm, alpha, tol, completion, allowed)
    return RegionSet(
        polyhedron, snapped, mu, tol, regions, initial.margin, time.perf_counter() - t0
    )


def _pair_tests(
    pts: np.ndarray, u: np.ndarray, alpha: float
) -> tuple[dict[tuple[int, int], bool], dict[tuple[int, int], int]]:
    """The cone tests of the contact pairs, in one batch: (inside, orientation).

    ``inside[(a, b)]``: P_a lies inside the double cone at P_b, so every line
    through P_a meets it (case 3.1). ``orientation[(a, b)]`` (a < b): +1 when
    the pair is antipodal pushing together, -1 pushing apart, else 0; either
    way a small force at a third contact whose cone (or its mirror image
    through the apex: that force then has the other sign) meets the pair's
    line completes an FC internal force.
    """
    pairs = [(a, b) for a in range(3) for b in range(3) if a != b]
    first, second = [a for a, _ in pairs], [b for _, b in pairs]
    d = pts[second] - pts[first]  # P_b - P_a; its negation is exactly P_a - P_b
    ok = direction_in_cone(
        np.concatenate([d, -d, d, -d]), u[second + second + first + first], alpha
    ).reshape(4, len(pairs))
    inside, orientation = {}, {}
    for (a, b), (d_b, nd_b, d_a, nd_a) in zip(pairs, ok.T.tolist(), strict=True):
        inside[(a, b)] = nd_b or d_b
        if a < b:
            orientation[(a, b)] = 1 if d_a and nd_b else -1 if nd_a and d_b else 0
    return inside, orientation


#: Certificates of a construction: (face, triple, pair contact or -1, three set rows).
_CertArrays: TypeAlias = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _construct(
    poly: Polyhedron,
    pts: np.ndarray,
    u: np.ndarray,
    alpha: float,
    tol: float,
    completion: bool,
    allowed: np.ndarray | None = None,
) -> tuple[Region, ...]:
    if allowed is None:
        allowed = np.ones(poly.n_faces, dtype=bool)
    table, certs, inside = _set_table(poly, pts, u, alpha, completion, allowed)
    return _Assembly(poly, table, certs, tol).regions(inside, completion)


def _set_table(
    poly: Polyhedron,
    pts: np.ndarray,
    u: np.ndarray,
    alpha: float,
    completion: bool,
    allowed: np.ndarray,
) -> tuple[rs_.SetTable, _CertArrays, dict[tuple[int, int], bool]]:
    """The set table, the certificates (face, triple, pair contact or -1, three set rows)
    and the pair tests' ``inside`` of one construction: by two compiled passes where
    numba is installed (:func:`_setup_compiled`), else in NumPy blocks
    (:func:`_set_table_numpy`); the two give the same arrays bit for bit."""
    setup_kernel, sets_kernel = compiled("_setup_jit"), compiled("_sets_jit")
    if setup_kernel is not None and sets_kernel is not None:
        return _setup_compiled(setup_kernel, sets_kernel, poly, pts, u, alpha, completion, allowed)
    return _set_table_numpy(poly, pts, u, alpha, completion, allowed)


def _set_table_numpy(
    poly: Polyhedron,
    pts: np.ndarray,
    u: np.ndarray,
    alpha: float,
    completion: bool,
    allowed: np.ndarray,
) -> tuple[rs_.SetTable, _CertArrays, dict[tuple[int, int], bool]]:
    """:func:`_set_table` in NumPy: the pair tests, step 1 (:func:`_step1`) and
    :func:`_setup_numpy`."""
    inside, orient = _pair_tests(pts, u, alpha)
    step1 = _step1(poly, pts, u, alpha, completion, allowed)
    table, certs = _setup_numpy(
        poly.face_arrays, pts, u, alpha, completion, allowed, step1, inside, orient
    )
    return table, certs, inside


def _step1(
    poly: Polyhedron,
    pts: np.ndarray,
    u: np.ndarray,
    alpha: float,
    completion: bool,
    allowed: np.ndarray,
) -> _Step1:
    """The step-1 tests of one construction in NumPy (``_sets_jit.step_one`` compiled)."""
    fa = poly.face_arrays
    n_faces = poly.n_faces
    all_faces = np.flatnonzero(allowed)
    size = poly.size
    cos_2a = math.cos(min(2.0 * alpha, math.pi))
    orients = (1.0, -1.0) if completion else (1.0,)
    # Step 1 (gamma test): X - P_a must be within alpha of both u_a and n_l (or
    # of both -u_a and -n_l for a pair spread apart). C_fo (X - P_a within
    # alpha of o n_l) cuts the face plane in a disk about the foot of P_a:
    # skip the orientation on faces it misses. All (a, o) in one batch, with
    # the concurrent certificates' disk tests of every pair's points z on small
    # objects (on large ones, one pair at a time bounds the memory).
    nu = [fa.normals @ u[a] for a in range(3)]
    bases = [
        np.flatnonzero(
            (nu[a] > cos_2a) & (np.abs(fa.offsets - fa.normals @ pts[a]) >= 1e-12 * size) & allowed
        )
        for a in range(3)
    ]
    keys = [(a, o) for a in range(3) for o in orients]
    b_faces = [bases[a] for a, _ in keys]
    b_len = [len(f) for f in b_faces]
    b_apex = np.repeat(pts[[a for a, _ in keys]], b_len, axis=0)
    b_sign = np.repeat([o for _, o in keys], b_len)
    nt = len(_CONCURRENT_T)
    zs = [
        pts[a] + np.asarray(_CONCURRENT_T)[:, None] * (pts[b] - pts[a])
        for a, b in (((1, 2), (0, 2), (0, 1)) if completion else ())
    ]
    z_batch = completion and 3 * nt * len(all_faces) <= _BATCH_DISKS
    n_z = 0
    if z_batch:
        z_all = np.vstack(zs)
        n_z = len(z_all) * len(all_faces)
        b_faces.append(np.tile(all_faces, len(z_all)))
        b_apex = np.concatenate([b_apex, np.repeat(z_all, len(all_faces), axis=0)])
        b_sign = np.concatenate([b_sign, np.ones(n_z)])
    meets = disk_meets_faces(fa, np.concatenate(b_faces), b_apex, b_sign, alpha)
    z_ok = None
    if z_batch:
        z_ok = np.zeros((3 * nt, n_faces), dtype=bool)
        z_ok[:, all_faces] = meets[len(meets) - n_z :].reshape(3 * nt, len(all_faces))
    return _Step1(nu, bases, meets, zs, z_ok)


def _setup_compiled(
    setup_kernel: Any,
    sets_kernel: Any,
    poly: Polyhedron,
    pts: np.ndarray,
    u: np.ndarray,
    alpha: float,
    completion: bool,
    allowed: np.ndarray,
) -> tuple[rs_.SetTable, _CertArrays, dict[tuple[int, int], bool]]:
    """:func:`_construct`'s pair tests, step 1 and set-up by two compiled passes
    (``_sets_jit.step_one``, ``_setup_jit.construct_rows``): the set table, the
    certificates and the pair tests' ``inside``, as the NumPy blocks give them, bit for
    bit. The products with the face normals are NumPy's (BLAS), as there."""
    fa = poly.face_arrays
    nu = np.column_stack([fa.normals @ u[a] for a in range(3)])
    npl = np.column_stack([fa.normals @ pts[a] for a in range(3)])
    cos_2a = math.cos(min(2.0 * alpha, math.pi))
    ts = np.asarray(_CONCURRENT_T, dtype=float)
    ins, ori, base, meets, zs, zmask = sets_kernel.step_one(
        pts, u, nu, npl, allowed, cos_2a, 1e-12 * poly.size, math.cos(alpha), completion, ts,
        fa.normals, fa.offsets, fa.origins, fa.axes, fa.bounds, _face_centres_uv(fa), fa.radii,
        math.tan(alpha), *_face_rings(fa),
    )  # fmt: skip
    # u_a @ u_b of the pair without c, as the NumPy set-up's ``p @ q`` (ua @ ub).
    dots = np.array([float(u[a] @ u[b]) for a, b in ((1, 2), (0, 2), (0, 1))])
    kind, face, apex, axis, other, sense, chain, chain_of, *certs = setup_kernel.construct_rows(
        pts, u, zs, ts, fa.normals, nu, dots, allowed, base, meets, zmask, ins, ori,
        completion, cos_2a,
    )  # fmt: skip
    table = rs_.SetTable(kind, face, apex, axis, other, sense, chain, chain_of, alpha)
    inside = {(a, b): bool(ins[a, b]) for a in range(3) for b in range(3) if a != b}
    c_face, c_tri, c_first, c_sets = certs
    return table, (c_face, c_tri, c_first, c_sets), inside


class _Step1(NamedTuple):
    """The step-1 tests of one construction, shared by both set-ups.

    ``nu[a]``: the face normals' dot products with u_a; ``bases[a]``: the faces
    passing contact a's angle test; ``meets``: their disk tests, (a, orientation)
    after (a, orientation), then (on small objects) those of the concurrent points
    ``zs`` as ``z_ok`` (3 * len(_CONCURRENT_T), n_faces), else None.
    """

    nu: list[np.ndarray]
    bases: list[np.ndarray]
    meets: np.ndarray
    zs: list[np.ndarray]
    z_ok: np.ndarray | None


def _z_faces(fa: FaceArrays, zs: np.ndarray, alpha: float, allowed: np.ndarray) -> np.ndarray:
    """Whether X - z can lie in the cone about n_f on face f, (len(zs), n_faces)."""
    n_faces = len(fa.normals)
    z_ok = disk_meets_faces(
        fa, np.tile(np.arange(n_faces), len(zs)), np.repeat(zs, n_faces, axis=0), 1.0, alpha
    ).reshape(len(zs), n_faces)
    return z_ok & allowed  # type: ignore[no-any-return]


def _setup_numpy(
    fa: FaceArrays,
    pts: np.ndarray,
    u: np.ndarray,
    alpha: float,
    completion: bool,
    allowed: np.ndarray,
    step1: _Step1,
    inside: dict[tuple[int, int], bool],
    orient: dict[tuple[int, int], int],
) -> tuple[rs_.SetTable, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`_setup` in NumPy blocks."""
    rows, certs = _Rows(), _Certs()
    orients = (1.0, -1.0) if completion else (1.0,)
    all_faces = np.flatnonzero(allowed)
    bases, meets = step1.bases, step1.meets
    keys = [(a, o) for a in range(3) for o in orients]
    b_len = [len(bases[a]) for a, _ in keys]
    ends = np.cumsum(b_len).tolist()
    disk_ok = {k: meets[e - m : e] for k, m, e in zip(keys, b_len, ends, strict=True)}

    for a in range(3):
        base = bases[a]
        per_o = {o: base[disk_ok[(a, o)]] for o in orients}
        per_o = {o: f for o, f in per_o.items() if len(f)}
        if not per_o:
            continue
        # The faces of either orientation: a subset of the ascending base, as np.unique gives it.
        f_any = base[np.logical_or.reduce([disk_ok[(a, o)] for o in orients])]
        n_any = len(f_any)
        # M_ab (b not inside): four RAY rows per face, (sb, sense) in order, one block.
        far = [b for b in range(3) if b != a and not inside[(a, b)]]
        m_at: dict[int, int] = {}
        if far:
            m_at = {b: rows.n + 4 * i * n_any for i, b in enumerate(far)}
            rows.add(
                RAY,
                np.tile(f_any, 4 * len(far)),
                apex=pts[a],
                other=np.repeat(pts[far], 4 * n_any, axis=0),
                axis=np.repeat(
                    np.array([sb * u[b] for b in far for sb in (1.0, -1.0) for _ in range(2)]),
                    n_any,
                    axis=0,
                ),
                sense=np.repeat(np.tile([1.0, -1.0], 2 * len(far)), n_any),
            )
        # C_fi and C_fo of every orientation: one block, (o, cone) in order.
        k_at: dict[float, int] = {}
        faces: list[np.ndarray] = []
        axes: list[np.ndarray] = []
        for o, f in per_o.items():
            k_at[o] = rows.n + sum(len(g) for g in faces)
            faces += [f, f]
            axes += [np.broadcast_to(o * u[a], (len(f), 3)), o * fa.normals[f]]
        rows.add(CONE, np.concatenate(faces), apex=pts[a], axis=np.concatenate(axes))
        for o, f in per_o.items():
            k_id = k_at[o] + np.arange(len(f))
            o_id = k_id + len(f)
            pos = np.searchsorted(f_any, f)
            first = a if o > 0 else -1
            for b in range(3):
                if b == a:
                    continue
                c = 3 - a - b
                if b not in m_at:
                    certs.add(f, c, first, k_id, o_id)
                else:
                    m_id = m_at[b] + pos + n_any * np.arange(4)[:, None]
                    certs.add(
                        np.tile(f, 4), c, first, np.tile(k_id, 4), np.tile(o_id, 4), m_id.ravel()
                    )
    if completion:
        nrm_all = fa.normals[all_faces]
        for a, b in itertools.combinations(range(3), 2):
            if not orient[(a, b)]:
                continue
            q = rows.add(
                LINE,
                np.tile(all_faces, 2),
                apex=pts[a],
                other=pts[b] - pts[a],
                axis=np.concatenate([-sx * nrm_all for sx in (1.0, -1.0)]),
            )
            certs.add(np.tile(all_faces, 2), 3 - a - b, -1, q)
        nt = len(_CONCURRENT_T)
        z_faces: list[list[np.ndarray] | None] = [None, None, None]
        if step1.z_ok is not None:
            z_faces = [
                [np.flatnonzero(ok) for ok in step1.z_ok[c * nt : (c + 1) * nt]] for c in range(3)
            ]
        for c in range(3):
            a, b = (x for x in range(3) if x != c)
            f, chain = _chain_rows(
                fa, pts[a], pts[b], u[a], u[b], alpha, allowed, step1.zs[c], z_faces[c]
            )
            if len(f):
                certs.add(f, c, -1, rows.add(CHAIN, f, chain=chain))
    return rs_.build_table(rows.blocks, alpha), certs.arrays()


def _chain_rows(
    fa: FaceArrays,
    pa: np.ndarray,
    pb: np.ndarray,
    ua: np.ndarray,
    ub: np.ndarray,
    alpha: float,
    allowed: np.ndarray | None = None,
    zs: np.ndarray | None = None,
    z_faces: list[np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Chain certificates that the triple (A, B, X) is FC, X on face f, for all faces.

    Parallel forces (the paper's Fig. 2, case 2), for each middle contact and
    sense sigma, with v the common direction:

    * X middle: X - y in sigma V for some y in the open segment (A, B), with
      V = C_A & C_B & (-C_X) as directions;
    * A middle: X - B - k (A - B) in sigma (C_B & C_X & -C_A) for some k > 1;
    * B middle: the same with A and B swapped.

    Concurrent forces meeting at y (Fig. 2, case 1): for z on the line AB,
    X - z in the cone of X reversed (so y - X is in it) and the segment z-X
    meets C_A & C_B at y (for z outside the segment AB the force of the far
    contact points back through it: y meets the mirror image of its cone).
    Each set is convex; z is sampled (``zs``, the points ``_CONCURRENT_T`` of
    AB, and ``z_faces``, the faces whose disk test each passes, may be given
    precomputed). Returns (faces, rows), the blocks in the order above.
    """
    n = fa.normals
    n_faces = len(n)
    cos_2a = math.cos(min(2.0 * alpha, math.pi))
    faces: list[np.ndarray] = []
    blocks: list[np.ndarray] = []
    ok0 = np.ones(n_faces, dtype=bool) if allowed is None else allowed
    # w(t) = X - A + t (A - B), t in (0, 1): X middle; w(k) = X - B + k (B - A),
    # k > 1: A middle; w(k) = X - A + k (A - B), k > 1: B middle. Each has two
    # fixed cone axes p, q and one per face, ``sx * u_X`` with u_X = -n.
    placeholder = np.zeros(3)
    for base, step, p, q, sx, at, t0, t1 in (
        (pa, pa - pb, ua, ub, -1.0, 2, 0.0, 1.0),  # (ua, ub, -ux)
        (pb, pb - pa, ub, -ua, 1.0, 1, 1.0, np.inf),  # (ub, ux, -ua)
        (pa, pa - pb, ua, -ub, 1.0, 1, 1.0, np.inf),  # (ua, ux, -ub)
    ):
        # Three cones of half-angle alpha share a direction only if every
        # two axes are closer than 2 alpha (a necessary test: it only prunes).
        if not float(p @ q) > cos_2a:
            continue
        kx = -sx * n  # the face's axis sx * u_X
        meet = ok0 & (kx @ p > cos_2a) & (kx @ q > cos_2a)
        f = np.flatnonzero(meet)
        if not len(f):
            continue
        # Sense +1 from one template row and the face's axes; sense -1 is the
        # same rows with every axis negated (exactly sig * axis).
        axes = [p, q]
        axes.insert(at, placeholder)
        template = rs_.chain_template([(-base, 1.0, step, 0.0, k) for k in axes], t0, t1)
        plus = np.empty((len(f), rs_.CHAIN_WIDTH))
        plus[:] = template
        plus[:, 11 * at + 8 : 11 * at + 11] = kx[f]
        faces += [f, f]
        blocks += [plus, plus * rs_.CHAIN_NEGATE_AXES]
    # X - z must be inside the cone about n on this face (all z in one batch).
    if zs is None or z_faces is None:
        zs = pa + np.asarray(_CONCURRENT_T)[:, None] * (pb - pa)
        z_faces = [np.flatnonzero(ok) for ok in _z_faces(fa, zs, alpha, ok0)]
    live = [k for k, f in enumerate(z_faces) if len(f)]
    if live:
        # One row per point z, then one per face:
        # X - z inside the reversed cone at X (axis n_f), sa (y - A) inside C_A and
        # sb (y - B) inside C_B. Barycentric signs of y = z + tau (X - z), tau in
        # (0, 1): lambda_A has the sign of 1 - t, lambda_B that of t; a negative one
        # means that force points from y back through its contact (A - y inside C_A).
        zero = np.zeros(3)
        templates = []
        for k in live:
            z, t = zs[k], _CONCURRENT_T[k]
            sa, sb = math.copysign(1.0, 1.0 - t), math.copysign(1.0, t)
            cones = [
                (-z, 1.0, zero, 0.0, zero),  # its axis, n_f, is set per face below
                (z - pa, 0.0, -z, 1.0, sa * ua),
                (z - pb, 0.0, -z, 1.0, sb * ub),
            ]
            templates.append(rs_.chain_template(cones, 0.0, 1.0))
        rows = np.array(templates)
        fz = [z_faces[k] for k in live]
        block = np.repeat(rows, [len(f) for f in fz], axis=0)
        f = np.concatenate(fz)
        block[:, 8:11] = n[f]
        faces.append(f)
        blocks.append(block)
    if not faces:
        return np.zeros(0, dtype=int), np.zeros((0, rs_.CHAIN_WIDTH))
    return np.concatenate(faces), np.concatenate(blocks)


def _face_samples(fa: FaceArrays, faces: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Points inside each face (2-D frame) to look for interior points of chain sets.

    A grid over the face's box (up to _GRID x _GRID, coarser on faces only a few
    tolerances wide) kept where inside, and a point on the surface of every
    face. Returns (row of each sample, uv).
    """
    b = fa.bounds[faces]
    width = np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1])
    g = np.clip(np.ceil(width / (8.0 * tol)), 1, _GRID).astype(int)
    rows_l, uv_l = [], []
    for k in np.unique(g):
        sel = np.flatnonzero(g == k)
        s = (np.arange(k) + 0.5) / k
        ga, gb = np.meshgrid(s, s, indexing="ij")
        frac = np.column_stack([ga.ravel(), gb.ravel()])
        uv = b[sel, None, :2] + frac[None] * (b[sel, None, 2:] - b[sel, None, :2])
        r = np.repeat(sel, len(frac))
        uv = uv.reshape(-1, 2)
        ok = shapely.contains_xy(fa.polygons[faces[r]], uv[:, 0], uv[:, 1])
        rows_l.append(r[ok])
        uv_l.append(uv[ok])
    rep = shapely.get_coordinates(shapely.point_on_surface(fa.polygons[faces]))
    rows_l.append(np.arange(len(faces)))
    uv_l.append(rep)
    return np.concatenate(rows_l), np.vstack(uv_l)


class _SampleStore:
    """The :func:`_face_samples` of one object and tolerance, computed once per face."""

    def __init__(self, n_faces: int) -> None:
        self.start = np.full(n_faces, -1)
        self.count = np.zeros(n_faces, dtype=int)
        self.uv = np.zeros((0, 2))
        self.xyz = np.zeros((0, 3))

    def get(
        self, fa: FaceArrays, faces: np.ndarray, tol: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples of ``faces`` (unique), grouped by face in the order of ``faces``.

        Returns (row of each sample in ``faces``, uv (n, 2), the same points in 3-D (n, 3)).
        """
        self.ensure(fa, faces, tol)
        rows, idx = expand_ranges(self.start[faces], self.count[faces])
        return rows, self.uv[idx], self.xyz[idx]

    def ensure(self, fa: FaceArrays, faces: np.ndarray, tol: float) -> None:
        """Compute the samples of those of ``faces`` (unique) not yet known."""
        missing = faces[self.start[faces] < 0]
        if len(missing):
            srow, suv = _face_samples(fa, missing, tol)
            order = np.argsort(srow, kind="stable")
            srow, suv = srow[order], suv[order]
            self.start[missing] = len(self.uv) + np.searchsorted(srow, np.arange(len(missing)))
            self.count[missing] = np.bincount(srow, minlength=len(missing))
            self.uv = np.vstack([self.uv, suv])
            self.xyz = np.vstack([self.xyz, fa.from_plane(missing[srow], suv)])


#: Per object (weakly held) and face: 1 convex without holes, 0 not, -1 not yet known.
_CONVEX: weakref.WeakKeyDictionary[Polyhedron, np.ndarray] = weakref.WeakKeyDictionary()


def _convex_faces(poly: Polyhedron, faces: np.ndarray) -> np.ndarray:
    """Whether each face polygon is convex (its hull's area within 1e-9) without holes.

    Decided on first request per face and kept; False for every face without the
    compiled clip (which is all it is for).
    """
    faces = np.asarray(faces, dtype=int)
    if not rs_.convex_kernel_available():
        return np.zeros(len(faces), dtype=bool)
    known = _CONVEX.get(poly)
    if known is None:
        known = _CONVEX[poly] = np.full(poly.n_faces, -1, dtype=np.int8)
    unknown = known[faces] < 0
    if unknown.any():
        todo = np.unique(faces[unknown])
        polys = poly.face_arrays.polygons[todo]
        hull = shapely.area(shapely.convex_hull(polys))
        known[todo] = (shapely.get_num_interior_rings(polys) == 0) & (
            shapely.area(polys) >= (1.0 - 1e-9) * hull
        )
    return known[faces] == 1


#: Face samples per object (weakly held) and tolerance.
_SAMPLES: weakref.WeakKeyDictionary[Polyhedron, dict[float, _SampleStore]] = (
    weakref.WeakKeyDictionary()
)


def _sample_store(poly: Polyhedron, tol: float) -> _SampleStore:
    """The object's :class:`_SampleStore` of tolerance ``tol`` (the last four kept)."""
    per_tol = _SAMPLES.setdefault(poly, {})
    if tol not in per_tol:
        if len(per_tol) >= 4:
            per_tol.pop(next(iter(per_tol)))
        per_tol[tol] = _SampleStore(poly.n_faces)
    return per_tol[tol]


def _cached_face_samples(
    poly: Polyhedron, faces: np.ndarray, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_face_samples` of ``faces`` (unique), sorted by row, computed once per object."""
    return _sample_store(poly, tol).get(poly.face_arrays, faces, tol)


class _Assembly:
    """Statuses, polygons and certificate geometries of one construction.

    A certificate's status is the least of its sets' (OUT < PART < FULL); a
    triple's on a face the greatest of its certificates'. Polygons are built
    only for PART sets, and certificate geometries only on faces where some
    status is PART.
    """

    def __init__(
        self,
        poly: Polyhedron,
        table: rs_.SetTable,
        certs: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        tol: float,
    ) -> None:
        self.poly, self.fa, self.table, self.tol = poly, poly.face_arrays, table, tol
        self.face, self.tri, self.first, self.sets = certs
        n = table.n
        self.status = np.full(n, OUT)
        self.polys = np.full(n, None, dtype=object)
        self.centre = np.zeros((n, 2))
        # Rings of the polygons (see _polygonise): where each starts in ring_xy (-1: none).
        self.ring_at = np.full(n, -1)
        self.ring_count = np.zeros(n, dtype=int)
        self.ring_xy = np.zeros((0, 2))
        exact = np.flatnonzero(table.kind != CHAIN)
        self.status[exact] = rs_.classify(table, self.fa, exact)
        valid = self.sets >= 0
        chain = np.where(valid, table.kind[np.maximum(self.sets, 0)], -1) == CHAIN
        self.is_chain = chain[:, 0] | chain[:, 1] | chain[:, 2]
        # Only faces that can still hold a region need polygons and chains.
        self.open = self._open_faces()
        part = exact[self.status[exact] == PART]
        self._polygonise(part[self.open[table.face[part]]])
        self.geoms = np.full(len(self.face), None, dtype=object)
        self.has_geom = np.zeros(len(self.face), dtype=bool)
        # Certificates whose geometry is the face polygon itself (no PART set).
        self.whole = np.zeros(len(self.face), dtype=bool)
        self._chains()

    def _open_faces(self) -> np.ndarray:
        """Faces that may hold a region: :meth:`regions`' ``candidate`` test (two live
        certificates, two triples above OUT) with every chain set counted PART.

        Statuses only go down from here (a polygon found empty makes its set
        OUT; chain sets start OUT and become FULL or PART at most), and the
        test is monotone in them, so a face failing it now fails it in
        :meth:`regions` whatever its sets' polygons and its chains are: they
        are neither built nor sampled there. (The paper-only statuses lie below
        these: a region needs it too.) Rows and certificates are per face, so
        every other face gets the very polygons and chains it got before.
        """
        n_faces = len(self.fa.normals)
        st = np.where(self.table.kind == CHAIN, PART, self.status)
        cstat = _least_status(st, self.sets)
        live = cstat > OUT
        f_stat = _greatest_status(3 * n_faces, 3 * self.face[live] + self.tri[live], cstat[live])
        f_stat = f_stat.reshape(n_faces, 3)
        n_pieces = np.bincount(self.face[live], minlength=n_faces)
        return (n_pieces >= 2) & ((f_stat > OUT).sum(axis=1) >= 2)  # type: ignore[no-any-return]

    def _polygonise(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        rings: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.polys[rows] = rs_.inner_polygons(
            self.table, self.fa, rows, self.tol, self.centre[rows], rings
        )
        self.status[rows[shapely.is_empty(self.polys[rows])]] = OUT
        for at, xy, start in rings:  # the polygons' rings, kept for the compiled overlay
            self.ring_at[rows[at]] = start[:-1] + len(self.ring_xy)
            self.ring_count[rows[at]] = np.diff(start)
            self.ring_xy = np.vstack([self.ring_xy, xy]) if len(self.ring_xy) else xy

    def set_polygons(self, rows: np.ndarray) -> np.ndarray:
        """The polygons of the sets ``rows``, made from their rings where not yet made
        (:meth:`_polygonise` keeps the compiled hulls' rings only)."""
        todo = rows[(self.polys[rows] == None) & (self.ring_at[rows] >= 0)]  # noqa: E711
        if len(todo):
            todo = np.unique(todo)
            self.polys[todo] = rs_._ring_polygons(*self.set_rings(todo))
        return self.polys[rows]  # type: ignore[no-any-return]

    def set_rings(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The exterior rings of the set polygons ``rows`` (vertices, starts), as
        :func:`region_sets.exterior_rings` gives them: kept from their hulls where
        known, else read from the polygons."""
        if not len(rows) or (self.ring_at[rows] < 0).any():
            return rs_.exterior_rings(self.polys[rows])
        kernel = compiled("_sets_jit")
        if kernel is not None:  # the same copy in one compiled pass
            return kernel.gather_rows(  # type: ignore[no-any-return]
                self.ring_xy, self.ring_at[rows], self.ring_count[rows]
            )
        _, idx = expand_ranges(self.ring_at[rows], self.ring_count[rows])
        return self.ring_xy[idx], np.r_[0, np.cumsum(self.ring_count[rows])]

    def _part_rings(self, certs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The PART set polygons of each certificate as rings: (ring of each of its three
        sets, -1 where a set is FULL or absent, (c, 3); the rings' vertices; their starts),
        :meth:`set_rings` of the distinct sets."""
        sets = self.sets[certs]
        part = sets >= 0
        part[part] = self.status[sets[part]] == PART
        rows, inv = _unique_indices(self.table.n, sets[part])
        cert_rings = np.full(sets.shape, -1, dtype=np.int64)
        cert_rings[part] = inv.ravel()
        xy, start = self.set_rings(rows)
        return cert_rings, xy, start

    def cert_status(self) -> np.ndarray:
        return _least_status(self.status, self.sets)

    def _clip(self, certs: np.ndarray, jit: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Face polygon clipped by the PART sets of each certificate, and whether none is."""
        clips = np.full((len(certs), 3), None, dtype=object)
        for level in range(3):
            s = self.sets[certs, level]
            m = s >= 0
            m[m] = self.status[s[m]] == PART
            clips[m, level] = self.set_polygons(s[m])
        whole = (clips == None).all(axis=1)  # noqa: E711 (elementwise)
        f = self.face[certs]
        convex = _convex_faces(self.poly, f) & ~whole
        extra: dict[str, Any] = {}
        if convex.any() and jit is not False and rs_.convex_kernel_available():
            # The subjects are the face polygons: their rings from the table.
            extra["subject_rings"] = (*_face_exteriors(self.fa), f)
        geoms = rs_.clip_by_convex(self.fa.polygons[f], clips, convex, jit=jit, **extra)
        return geoms, whole

    def _geometries(self, certs: np.ndarray) -> np.ndarray:
        """:meth:`_clip` of each certificate, memoised."""
        todo = certs[~self.has_geom[certs]]
        if len(todo):
            self.has_geom[todo] = True
            self.geoms[todo], self.whole[todo] = self._clip(todo)
        return self.geoms[certs]

    def _pieces(
        self, certs: np.ndarray, geoms: np.ndarray
    ) -> dict[int, list[tuple[BaseGeometry, int | None]]]:
        """The (geometry, pair contact or None) of each certificate, by triple."""
        pieces: dict[int, list[tuple[BaseGeometry, int | None]]] = {0: [], 1: [], 2: []}
        for c, first, g in zip(
            self.tri[certs].tolist(), self.first[certs].tolist(), geoms, strict=True
        ):
            pieces[c].append((g, first if first >= 0 else None))
        return pieces

    def _pair_faces(
        self, idx: np.ndarray, geoms: np.ndarray, starts: np.ndarray, ends: np.ndarray
    ) -> np.ndarray:
        """Faces whose pieces are two polygons of two triples.

        There the only region is their intersection (one convex clip, or the
        other piece where one is the whole face), with the one lift set of the
        two triples: :meth:`_pair_regions` does them all at once instead of
        one :func:`_decompose` each.
        """
        two = np.flatnonzero(ends - starts == 2)
        ok = np.zeros(len(starts), dtype=bool)
        if not len(two):
            return ok
        a, b = starts[two], starts[two] + 1
        ok[two] = (
            (self.tri[idx[a]] != self.tri[idx[b]])
            & (shapely.get_type_id(geoms[a]) == 3)
            & (shapely.get_type_id(geoms[b]) == 3)
        )
        return ok

    def _pair_regions(
        self,
        faces: np.ndarray,
        ca: np.ndarray,
        cb: np.ndarray,
        ga: np.ndarray,
        gb: np.ndarray,
        quick: np.ndarray,
        completion: bool,
    ) -> _Block:
        """The regions of :meth:`_pair_faces` (certificates ``ca``, ``cb``, pieces ``ga``, ``gb``).

        The same sets as :func:`_decompose` gives them: with one certificate
        of triples j < k and none of the third, i, the face's only lift set is
        (j, k), on ``ga & gb``; it is the paper's R_i when both certificates
        are the pair (i, X) (the first certificate of both triples with i),
        else completion (dropped without it). Where a piece is the whole face
        the region is the other piece itself (as :func:`_decompose` takes it);
        else the convex clip. Pieces smaller than tol^2 go.
        """
        if not len(faces):
            return _NO_BLOCK
        ta, tb = self.tri[ca], self.tri[cb]
        swap = ta > tb  # subject: the lower triple's piece, as _decompose clips
        lo_g, hi_g = np.where(swap, gb, ga), np.where(swap, ga, gb)
        i = 3 - ta - tb
        paper = (self.first[ca] == i) & (self.first[cb] == i)
        keep = paper | completion
        if not keep.any():
            return _NO_BLOCK
        faces, i, paper, quick = faces[keep], i[keep], paper[keep], quick[keep]
        lo_g, hi_g = lo_g[keep], hi_g[keep]
        j, k = np.minimum(ta, tb)[keep], np.maximum(ta, tb)[keep]
        wa, wb = self.whole[ca][keep], self.whole[cb][keep]
        got = np.where(wa, gb[keep], ga[keep])  # a whole face: b (the face too if b is)
        clip = ~wa & ~wb
        if clip.any():
            got[clip] = rs_.clip_by_convex(lo_g[clip], hi_g[clip][:, None], quick[clip])
        got = _clean_all(got, self.tol * self.tol)
        ok = ~shapely.is_empty(got)
        lift = np.array([LIFT_SETS.index((a, b)) for a, b in zip(j, k, strict=True)], dtype=int)
        return (faces[ok], lift[ok], (~paper[ok]).astype(int), np.where(paper, i, -1)[ok], got[ok])

    def _batch_regions(
        self,
        geo_faces: np.ndarray,
        rest: np.ndarray,
        starts: np.ndarray,
        ends: np.ndarray,
        idx: np.ndarray,
        geoms: np.ndarray,
        convex: np.ndarray,
        is_poly: np.ndarray,
        completion: bool,
    ) -> _Block:
        """:func:`_decompose` of the faces ``geo_faces[rest]`` (pieces
        ``idx[starts:ends]``, ``geoms``) in one :func:`_decompose_batch`."""
        if not len(rest):
            return _NO_BLOCK
        pos, k = expand_ranges(starts[rest], ends[rest] - starts[rest])
        certs = idx[k]
        faces = geo_faces[rest]
        blocks = _decompose_batch(
            self.fa.polygons[faces], pos, self.tri[certs], self.first[certs], geoms[k],
            convex[rest][pos] & is_poly[k], completion, self.tol,
        )  # fmt: skip
        if not blocks:
            return _NO_BLOCK
        at = np.concatenate([b[0] for b in blocks])
        sizes = [len(b[0]) for b in blocks]
        li, src, i = (np.repeat([b[n] for b in blocks], sizes) for n in (1, 2, 3))
        polys = np.concatenate([b[4] for b in blocks])
        order = np.lexsort((i, src, li, at))
        return faces[at[order]], li[order], src[order], i[order], polys[order]

    def _convex_face_regions(
        self, faces: np.ndarray, certs: np.ndarray, completion: bool
    ) -> tuple[_Block, np.ndarray]:
        """The regions of the convex faces ``faces`` (ascending) by the compiled
        boundary evaluation (:func:`handgrasp._overlay_jit.convex_face_regions`) of
        their PART set polygons and live certificates ``certs`` (grouped by face, in
        the order of ``faces``).

        Returns the regions' block and the faces left to :func:`_decompose`: those the
        kernel reports failed or whose polygons GEOS finds invalid (all of them where
        the kernel is missing).
        """
        kernel = compiled("_overlay_jit")
        if kernel is None or not len(faces):
            return _NO_BLOCK, faces
        # Each face's PART sets (rows are per face), numbered face after face.
        faces = faces.astype(np.int64, copy=False)
        local, rows, face_sets, cert_start, unkept = kernel.face_part_sets(
            faces, self.face[certs].astype(np.int64, copy=False),
            self.sets[certs].astype(np.int64, copy=False),
            self.status.astype(np.int64, copy=False), self.ring_at.astype(np.int64, copy=False),
            PART,
        )  # fmt: skip
        if unkept and (self.polys[rows[self.ring_at[rows] < 0]] == None).any():  # noqa: E711
            return _NO_BLOCK, faces
        set_xy, set_start = self.set_rings(rows)
        face_xy, face_start = _face_exteriors(self.fa)
        why, xy, ring_start, ring_poly, p_face, p_code, _ = kernel.convex_face_regions(
            face_xy, face_start.astype(np.int64), faces, set_xy,
            set_start.astype(np.int64), face_sets, cert_start,
            self.tri[certs].astype(np.int64), self.first[certs].astype(np.int64), local,
            completion, self.tol * self.tol, _LIFT_OF_BITS, _PAPER_IN_TABLE,
        )  # fmt: skip
        ok = why == 0
        block = _NO_BLOCK
        if len(p_face):
            # Parts of one (face, label): one polygon, or a MultiPolygon of them in order,
            # written as WKB by the kernel (rings closed, outer ring, then holes).
            raw, at, group, convex = kernel.grouped_wkb(xy, ring_start, ring_poly, p_face, p_code)
            raw = raw.tobytes()
            geoms = shapely.from_wkb([raw[at[g] : at[g + 1]] for g in range(len(group))])
            g_face, g_code = p_face[group], p_code[group]
            bad = np.zeros(len(faces), dtype=bool)
            # GEOS tests the rest; one strictly convex ring is simple, so valid.
            test = np.flatnonzero(~convex)
            bad[g_face[test[~shapely.is_valid(geoms[test])]]] = True
            ok &= ~bad
            keep = ok[g_face]
            g_face, g_code, geoms = g_face[keep], g_code[keep], geoms[keep]
            li, i = g_code // 4, g_code % 4
            block = (faces[g_face], li, (i == 3).astype(int), np.where(i == 3, -1, i), geoms)
        return block, faces[~ok]

    def _chains(self) -> None:
        """Keep the chain sets that certify face samples the exact certificates do not.

        A sample counts for a chain of triple c when no exact certificate of c
        holds it and some certificate of another triple does (a region needs
        two certified triples); chains are kept greedily, per face and triple,
        while they add such samples. Parts of chain sets between samples can
        be missed (a completeness loss, measured by the coverage tests), never
        a point made unsound.
        """
        table, fa = self.table, self.fa
        n_faces = len(fa.normals)
        cstat = self.cert_status()
        exact_full = np.zeros(3 * n_faces, dtype=bool)  # (face, triple), flat
        at = 3 * self.face + self.tri
        exact_full[at[~self.is_chain & (cstat == FULL)]] = True
        ch = np.flatnonzero(self.is_chain & ~exact_full[at] & self.open[self.face])
        if not len(ch):
            return
        rows, faces, tris = self.sets[ch, 0], self.face[ch], self.tri[ch]
        kernel = compiled("_sets_jit")
        if kernel is not None:
            all_in = kernel.holds_faces(
                table.kind, table.apex, table.axis, table.other, table.sense, table.chain,
                table.chain_of, rows.astype(np.int64), faces.astype(np.int64), fa.ring_start,
                fa.ring_points, math.cos(table.alpha),
            )  # fmt: skip
        else:
            vrow, vidx = fa.ring_rows(faces)
            ins = table.member(rows[vrow], fa.ring_points[vidx])
            all_in = np.bincount(vrow[~ins], minlength=len(ch)) == 0
        self.status[rows[all_in]] = FULL
        rows, faces, tris = rows[~all_in], faces[~all_in], tris[~all_in]
        if not len(rows):
            return
        # Samples once per face (cached per object); pairs (chain, sample of its face).
        uface, f_of = _unique_indices(n_faces, faces)
        if kernel is not None:  # the store's rows read in place (copied below if needed)
            store = _sample_store(self.poly, self.tol)
            store.ensure(fa, uface, self.tol)
            s_start = np.zeros(len(uface) + 1, dtype=np.int64)
            np.cumsum(store.count[uface], out=s_start[1:])
            s_off = (store.start[uface] - s_start[:-1]).astype(np.int64)

            def store_samples() -> tuple[np.ndarray, np.ndarray]:
                """The sampled faces' samples copied, face after face (uv, xyz)."""
                suv, sxyz, _ = kernel.gather_ranges(
                    store.uv, store.xyz, store.start[uface], store.count[uface]
                )
                return suv, sxyz
        else:
            srow, suv, sxyz = _cached_face_samples(self.poly, uface, self.tol)
            s_start = np.searchsorted(srow, np.arange(len(uface) + 1))

        def pairs(owner_face: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return expand_ranges(s_start[owner_face], np.diff(s_start)[owner_face])

        sampled = np.zeros(n_faces, dtype=bool)
        sampled[uface] = True
        live = np.flatnonzero(~self.is_chain & (cstat > OUT) & sampled[self.face])
        if kernel is not None and bool(np.all(table.kind[rows] == CHAIN)):
            # The same steps compiled, without the (chain, sample) and (certificate,
            # sample) pair arrays, on the store's samples in place: the pairs and the
            # samples' copies are made below only when some chain holds a sample.
            tested, c_in, useful = self._chain_tests_compiled(
                kernel, live, cstat, uface, f_of, s_start, s_off, store, rows, tris
            )
            if not c_in.any():
                return
            c_own, c_smp = pairs(f_of)
            suv, sxyz = store_samples()
        else:
            if kernel is not None:
                suv, sxyz = store_samples()
            c_own, c_smp = pairs(f_of)
            # Coverage of each sample per triple by the exact certificates first:
            # a chain is tested only on the samples its triple's exact ones miss.
            # (The (sample, triple) tables are indexed flat, 3 * sample + triple:
            # NumPy's 2-D fancy indexing costs several times more on these sizes.)
            cov = np.zeros(3 * len(suv), dtype=bool)
            if len(live):
                # Certificates of whole faces cover every sample without a geometry.
                whole = cstat[live] == FULL
                e_own, e_smp = pairs(np.searchsorted(uface, self.face[live[whole]]))
                cov[3 * e_smp + self.tri[live[whole]][e_own]] = True
                live = live[~whole]
            need = ~cov[3 * c_smp + tris[c_own]]  # each pair's (sample, triple) still open
            if len(live):
                # Only faces where some chain sample is still open need the clipped geometries.
                open_face = np.zeros(len(uface), dtype=bool)
                open_face[f_of[c_own[need]]] = True
                live = live[open_face[np.searchsorted(uface, self.face[live])]]
            if len(live):
                # A sample (inside its face) is covered where it lies in each PART set
                # polygon of a certificate (the closed polygons, as the kernel tests).
                cert_rings, xy, start = self._part_rings(live)
                e_own, e_smp = pairs(np.searchsorted(uface, self.face[live]))
                key = 3 * e_smp + self.tri[live][e_own]
                held = np.ones(len(e_own), dtype=bool)
                for level in range(3):
                    ring = cert_rings[e_own, level]
                    at = np.flatnonzero(held & (ring >= 0))
                    held[at] = rs_.in_convex_rings(xy, start, ring[at], suv[e_smp[at]])
                cov[key[held]] = True
            # A chain's sample is useful only where another triple covers it too: by an
            # exact certificate (``cov``) or by some chain of that triple on the face.
            # Where neither can, its membership is not needed (``useful`` is False
            # there whatever it is, and no other chain's ``others`` reads it).
            has_chain = np.zeros(3 * len(uface), dtype=bool)
            has_chain[3 * f_of + tris] = True
            tested, c_in, useful = _chain_sample_tests(
                table, rows, tris, f_of, c_own, c_smp, cov, has_chain, sxyz
            )
        if not c_in.any():
            return
        kept: list[int] = []
        claimed = np.zeros((len(suv), 3), dtype=bool)
        u_own, u_smp = c_own[useful], c_smp[useful]
        order = np.argsort(u_own, kind="stable")
        u_own, u_smp = u_own[order], u_smp[order]
        cuts: list[int] = []
        if len(u_own):
            cuts = np.flatnonzero(np.r_[True, u_own[1:] != u_own[:-1], True]).tolist()
        for lo, hi in itertools.pairwise(cuts):
            r = int(u_own[lo])
            m = u_smp[lo:hi]
            if (~claimed[m, tris[r]]).any():
                claimed[m, tris[r]] = True
                kept.append(r)
        if not kept:
            return
        kr = np.array(kept)
        # Centres: the mean of every sample inside a kept chain (the untested too).
        at_kr = np.zeros(len(rows), dtype=bool)
        at_kr[kr] = True
        t = np.flatnonzero(at_kr[c_own] & ~tested)
        c_in[t] = table.member(rows[c_own[t]], sxyz[c_smp[t]])
        in_own, in_uv = c_own[c_in], suv[c_smp[c_in]]
        sums = np.column_stack(
            [np.bincount(in_own, weights=in_uv[:, k], minlength=len(rows)) for k in range(2)]
        )
        cnt = np.bincount(c_own[c_in], minlength=len(rows))
        self.centre[rows[kr]] = sums[kr] / np.maximum(cnt[kr], 1)[:, None]
        self.status[rows[kr]] = PART
        self._polygonise(rows[kr])

    def _chain_tests_compiled(
        self,
        kernel: Any,
        live: np.ndarray,
        cstat: np.ndarray,
        uface: np.ndarray,
        f_of: np.ndarray,
        s_start: np.ndarray,
        s_off: np.ndarray,
        store: Any,
        rows: np.ndarray,
        tris: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_chains`' coverage and pair tests by the compiled kernels
        (``_sets_jit.chain_open_faces``, ``chain_cover_tests``): the same live
        certificates get their geometries, and the same (tested, inside, useful)
        come back over the pairs ``expand_ranges`` makes (chain after chain, each
        sample of its face in order)."""
        s_start = np.ascontiguousarray(s_start, dtype=np.int64)
        f_of = np.ascontiguousarray(f_of, dtype=np.int64)
        tris = np.ascontiguousarray(tris, dtype=np.int64)
        pos = np.searchsorted(uface, self.face[live]).astype(np.int64)
        whole = cstat[live] == FULL
        cov, open_face = kernel.chain_open_faces(
            s_start, pos[whole], self.tri[live[whole]].astype(np.int64), f_of, tris
        )
        live, pos = live[~whole], pos[~whole]
        keep = open_face[pos]
        live, pos = live[keep], pos[keep]
        cert_rings, xy, start = self._part_rings(live)
        return kernel.chain_cover_tests(  # type: ignore[no-any-return]
            cov, s_start, s_off, store.uv, store.xyz, pos, self.tri[live].astype(np.int64),
            cert_rings, np.ascontiguousarray(xy, dtype=float), start.astype(np.int64),
            f_of, tris, self.table.chain,
            np.ascontiguousarray(self.table.chain_of[rows], dtype=np.int64),
            math.cos(self.table.alpha) ** 2, _chain_disks(self.table, self.fa, rows, uface[f_of]),
        )  # fmt: skip

    def _decisions(
        self, live: np.ndarray, cstat: np.ndarray, completion: bool, min_area: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`regions`' decisions in NumPy (``_setup_jit.face_decisions`` compiled):
        the faces decided whole with their lift bits and paper contact (or -1), and the
        faces left to clip."""
        fa = self.fa
        n_faces = len(fa.normals)
        face, tri, first, st = self.face[live], self.tri[live], self.first[live], cstat[live]
        f_stat = _greatest_status(3 * n_faces, 3 * face + tri, st).reshape(n_faces, 3)
        paper = first >= 0
        p_stat = _greatest_status(  # (face, pair contact i, triple c)
            9 * n_faces, 9 * face[paper] + 3 * first[paper] + tri[paper], st[paper]
        ).reshape(n_faces, 3, 3)
        paper_stat = np.zeros((n_faces, 3), dtype=int)
        for i in range(3):
            j, k = (x for x in range(3) if x != i)
            paper_stat[:, i] = np.minimum(p_stat[:, i, k], p_stat[:, i, j])
        if completion:
            full_stat = f_stat
        else:
            full_stat = np.stack(
                [paper_stat[:, [i for i in range(3) if i != c]].max(axis=1) for c in range(3)],
                axis=1,
            )
        n_pieces = np.bincount(face, minlength=n_faces)
        candidate = (n_pieces >= 2) & ((full_stat > OUT).sum(axis=1) >= 2)
        decided = ~(full_stat == PART).any(axis=1) & ~(paper_stat == PART).any(axis=1)
        # Faces whose statuses are all decided: the whole face, one lift set.
        fast = np.flatnonzero(candidate & decided & (fa.areas > min_area))
        lifted = full_stat[fast] == FULL
        fast, lifted = fast[lifted.sum(axis=1) >= 2], lifted[lifted.sum(axis=1) >= 2]
        # The first i whose R_i is the whole face and promises the lift of both others.
        paper_ok = np.stack(
            [
                (paper_stat[fast, i] == FULL) & lifted[:, [x for x in range(3) if x != i]].all(1)
                for i in range(3)
            ],
            axis=1,
        )
        i_paper = np.where(paper_ok.any(axis=1), np.argmax(paper_ok, axis=1), -1)
        code = lifted @ np.array([1, 2, 4])
        keep = (i_paper >= 0) | completion
        fast, code, i_paper = fast[keep], code[keep], i_paper[keep]
        return fast, code, i_paper, np.flatnonzero(candidate & ~decided)

    def regions(self, inside: dict[tuple[int, int], bool], completion: bool) -> tuple[Region, ...]:
        """Whole faces where every status is decided, clipping where some set crosses."""
        fa, tol = self.fa, self.tol
        n_faces = len(fa.normals)
        out = _Found(inside)
        min_area = tol * tol
        kernel = compiled("_setup_jit")
        if kernel is not None:
            # The decisions of _decisions in one compiled pass.
            cstat, fast, code, i_paper, geo_faces = kernel.face_decisions(
                self.status, self.sets, self.face, self.tri, self.first, n_faces,
                completion, fa.areas, min_area,
            )  # fmt: skip
            live = np.flatnonzero(cstat > OUT)
        else:
            cstat = self.cert_status()
            live = np.flatnonzero(cstat > OUT)
            fast, code, i_paper, geo_faces = self._decisions(live, cstat, completion, min_area)
        face = self.face[live]
        out.add(fast, _LIFT_OF_BITS[code], (i_paper < 0).astype(int), i_paper, fa.polygons[fast])
        # The rest: clip the certificates' sets to the face.
        if len(geo_faces) and rs_.convex_kernel_available():
            # Convex faces by the compiled overlay of their sets (no pieces needed);
            # the faces it leaves, and the non-convex ones, by GEOS below.
            conv = _convex_faces(self.poly, geo_faces)
            at_conv = np.zeros(n_faces, dtype=bool)
            at_conv[geo_faces[conv]] = True
            ov = live[at_conv[face]]
            ov = ov[np.argsort(self.face[ov], kind="stable")]
            block, left = self._convex_face_regions(geo_faces[conv], ov, completion)
            out.add(*block)
            geo_faces, _ = _unique_indices(n_faces, np.concatenate([geo_faces[~conv], left]))
        if len(geo_faces):
            at_geo = np.zeros(n_faces, dtype=bool)
            at_geo[geo_faces] = True
            idx = live[at_geo[face]]
            geoms = self._geometries(idx)
            nonempty = ~shapely.is_empty(geoms)
            idx, geoms = idx[nonempty], geoms[nonempty]
            order = np.argsort(self.face[idx], kind="stable")
            idx, geoms = idx[order], geoms[order]
            starts = np.searchsorted(self.face[idx], geo_faces)
            ends = np.r_[starts[1:], len(idx)]
            convex = _convex_faces(self.poly, geo_faces)
            pair = self._pair_faces(idx, geoms, starts, ends)
            out.add(
                *self._pair_regions(
                    geo_faces[pair],
                    idx[starts[pair]],
                    idx[starts[pair] + 1],
                    geoms[starts[pair]],
                    geoms[starts[pair] + 1],
                    convex[pair],
                    completion,
                )
            )
            rest = np.flatnonzero(~pair & (ends - starts >= 2))
            is_poly = shapely.get_type_id(geoms) == 3
            if len(rest) >= _BATCH_FACES:
                try:
                    out.add(
                        *self._batch_regions(
                            geo_faces, rest, starts, ends, idx, geoms, convex, is_poly, completion
                        )
                    )
                    rest = rest[:0]
                except shapely.errors.GEOSException:
                    pass  # some face's overlay failed: every face on its own, as below
            for f, lo, hi, quick in zip(
                geo_faces[rest], starts[rest], ends[rest], convex[rest].tolist(), strict=True
            ):
                pieces = self._pieces(idx[lo:hi], geoms[lo:hi])
                polys = list(geoms[lo:hi][is_poly[lo:hi]])
                try:
                    found = _decompose(pieces, completion, tol, fa.polygons[f], quick, polys)
                except shapely.errors.GEOSException:
                    if not quick:
                        raise
                    # A compiled clip left an edge GEOS cannot node: this face by GEOS alone.
                    redo = self._clip(idx[lo:hi], jit=False)[0]
                    keep = ~shapely.is_empty(redo)
                    pieces = self._pieces(idx[lo:hi][keep], redo[keep])
                    found = _decompose(pieces, completion, tol, fa.polygons[f], False)
                out.add_regions(int(f), found)
        return out.regions(fa)


def _least_status(status: np.ndarray, sets: np.ndarray) -> np.ndarray:
    """Each certificate's status: the least of its sets' (``sets`` (n, 3), -1 unused).

    The minimum of the three columns, which NumPy takes much faster than a
    reduction along the short axis (``min(axis=1)``); the same integers.
    """
    st = np.where(sets >= 0, status[np.maximum(sets, 0)], FULL)
    return np.minimum(np.minimum(st[:, 0], st[:, 1]), st[:, 2])  # type: ignore[no-any-return]


def _greatest_status(n: int, key: np.ndarray, status: np.ndarray) -> np.ndarray:
    """``out[k]`` the greatest ``status[i]`` with ``key[i] == k`` (OUT where none), shape (n,).

    ``np.maximum.at`` from zeros for statuses OUT < PART < FULL (OUT is 0): the
    PART keys set first, then the FULL ones over them.
    """
    out = np.zeros(n, dtype=int)
    out[key[status == PART]] = PART
    out[key[status == FULL]] = FULL
    return out


def _unique_indices(n: int, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(idx, return_inverse=True)`` for indices in ``[0, n)`` (faces, set
    rows), by a mask over them instead of a sort."""
    seen = np.zeros(n, dtype=bool)
    seen[idx] = True
    return np.flatnonzero(seen), (np.cumsum(seen) - 1)[idx]


#: Relative slack of the chains' disk bounds (:func:`_chain_disks`): far above the
#: rounding of the membership test, far below any distance that matters.
_DISK_SLACK = 1e-9


def _chain_disks(
    table: rs_.SetTable, fa: FaceArrays, rows: np.ndarray, faces: np.ndarray
) -> np.ndarray:
    """Disks of the faces bounding the chain sets ``rows`` (on ``faces``) where one cone
    of the chain is static: (u, v, r2) per row, ``r2 = -1`` where there is none.

    A concurrent chain (:func:`_chain_rows`) holds X only where X - z lies in the
    cone of half-angle alpha about the face's normal n (its first cone, the same for
    every t). For X on the face's plane, with H = n . (X - z) the same for all X and
    rho the distance from X to the foot of z, that is H > 0 and rho^2 < H^2 tan^2
    alpha: a disk about the foot. The bound is taken larger, by ``_DISK_SLACK`` of
    its radius squared and of the squared magnitude of the points' coordinates (z,
    the face's origin and extent, which bound every distance involved), than the
    rounding of the membership test (relative 1e-15 of those squares) and of the
    samples' face coordinates: a sample outside it is outside the chain, as the
    membership test finds it, and needs no test.
    """
    kernel = compiled("_sets_jit")
    if kernel is not None:
        return kernel.chain_disks(  # type: ignore[no-any-return]
            table.chain, np.ascontiguousarray(table.chain_of[rows], dtype=np.int64),
            np.ascontiguousarray(faces, dtype=np.int64), fa.normals, fa.offsets, fa.origins,
            fa.axes, fa.bounds, math.cos(table.alpha) ** 2, _DISK_SLACK,
        )  # fmt: skip
    return _chain_disks_numpy(table, fa, rows, faces)


def _chain_disks_numpy(
    table: rs_.SetTable, fa: FaceArrays, rows: np.ndarray, faces: np.ndarray
) -> np.ndarray:
    """:func:`_chain_disks` in NumPy."""
    out = np.full((len(rows), 3), -1.0)
    blk = table.chain[table.chain_of[rows]]
    normal = fa.normals[faces]
    static = (blk[:, 4:8] == 0.0).all(axis=1) & (blk[:, 3] == 1.0)
    static &= (blk[:, 8:11] == normal).all(axis=1)
    k = np.flatnonzero(static)
    if not len(k):
        return out
    z, f = -blk[k, 0:3], faces[k]
    origin = fa.origins[f]
    height = fa.offsets[f] - np.einsum("ij,ij->i", normal[k], z)
    cos2 = math.cos(table.alpha) ** 2
    r2 = np.where(height > 0.0, height * height * (1.0 - cos2) / cos2, 0.0)
    ext = fa.bounds[f, 2:] - fa.bounds[f, :2]
    scale = (
        np.einsum("ij,ij->i", z, z)
        + np.einsum("ij,ij->i", origin, origin)
        + np.einsum("ij,ij->i", ext, ext)
    )
    out[k, :2] = fa.to_plane(f, z)
    out[k, 2] = r2 * (1.0 + _DISK_SLACK) + _DISK_SLACK * scale
    return out


def _chain_sample_tests(
    table: rs_.SetTable,
    rows: np.ndarray,
    tris: np.ndarray,
    f_of: np.ndarray,
    c_own: np.ndarray,
    c_smp: np.ndarray,
    cov: np.ndarray,
    has_chain: np.ndarray,
    sxyz: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:meth:`_Assembly._chains`' tests of the (chain, sample) pairs.

    Chain ``k`` is the set ``rows[k]`` of triple ``tris[k]`` on sampled face
    ``f_of[k]``; pair ``i`` is chain ``c_own[i]`` and sample ``c_smp[i]`` (3-D
    ``sxyz``). ``cov`` (3 * samples) is the (sample, triple) coverage by exact
    certificates, ``has_chain`` (3 * faces) where a triple has a chain. A pair is
    tested where its own triple is not covered and another triple is or has a
    chain on the face. Returns (tested, inside (tested pairs only), useful: inside
    where another triple covers the sample, exactly or by a chain found inside it).
    The NumPy path (:meth:`_Assembly._chain_tests_compiled` runs the kernels, which
    give the same booleans: ``_sets_jit.chain_sample_tests``).
    """
    tri_p = tris[c_own]
    at_p = 3 * c_smp + tri_p
    base = 3 * c_smp
    f3 = 3 * f_of[c_own]
    t1, t2 = (tri_p + 1) % 3, (tri_p + 2) % 3
    can = cov[base + t1] | cov[base + t2] | has_chain[f3 + t1] | has_chain[f3 + t2]
    tested = ~cov[at_p] & can
    c_in = np.zeros(len(c_own), dtype=bool)
    t = np.flatnonzero(tested)
    c_in[t] = table.member(rows[c_own[t]], sxyz[c_smp[t]])
    # Samples whose triple an exact certificate covers are not tested: the
    # chain coverage matters only where ``cov`` is False, as before.
    chain_cov = np.zeros_like(cov)
    chain_cov[at_p[c_in]] = True
    other = cov | chain_cov
    return tested, c_in, c_in & (other[base + t1] | other[base + t2])


#: Regions found by one path, as arrays: (faces, lift index into LIFT_SETS,
#: 0 paper / 1 completion, paper contact i or -1, polygons).
_Block = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
_NO_BLOCK: _Block = (
    np.zeros(0, dtype=int),
    np.zeros(0, dtype=int),
    np.zeros(0, dtype=int),
    np.zeros(0, dtype=int),
    np.zeros(0, dtype=object),
)
_SOURCES = ("paper", "completion")
#: A region of one face as :func:`_decompose` finds it: (lift index into LIFT_SETS,
#: 0 paper / 1 completion, paper contact i or -1, polygon).
_FoundRow = tuple[int, int, int, BaseGeometry]


class _Found:
    """The regions of one construction as they are found, in array blocks (face,
    lift index, 0 paper / 1 completion, case, polygon); the :class:`Region`
    objects are made once, sorted and with their patches."""

    def __init__(self, inside: dict[tuple[int, int], bool]) -> None:
        # The case of each paper contact i (index -1: none, completion regions).
        self.cases = np.array([*(_paper_case(x, inside) for x in range(3)), None], dtype=object)
        self.blocks: list[_Block] = []

    def add(
        self, face: np.ndarray, lift: np.ndarray, src: np.ndarray, i: np.ndarray, polys: Any
    ) -> None:
        """Regions by arrays; ``i`` the paper contact (-1 for completion regions)."""
        self._add(face, lift, src, self.cases[i], polys)

    def add_regions(self, face: int, found: list[_FoundRow]) -> None:
        """Regions of one face made by :func:`_decompose`."""
        if found:
            lift, src, i, polys = zip(*found, strict=True)
            self.add(np.full(len(found), face), np.array(lift), np.array(src), np.array(i), polys)

    def _add(
        self, face: np.ndarray, lift: np.ndarray, src: np.ndarray, case: Any, polys: Any
    ) -> None:
        if len(face):
            g, c = np.empty(len(face), dtype=object), np.empty(len(face), dtype=object)
            g[:], c[:] = list(polys), list(case)
            self.blocks.append((face, lift, src, c, g))

    def regions(self, fa: FaceArrays) -> tuple[Region, ...]:
        """Deterministic order (face, then lift set, then source; stable within), patches."""
        if not self.blocks:
            return ()
        face, lift, src, case, polys = (
            np.concatenate(col) for col in zip(*self.blocks, strict=True)
        )
        order = np.lexsort((src, lift, face))
        face, lift, src, case, polys = (x[order] for x in (face, lift, src, case, polys))
        patch = _patch_ids(fa, face, lift, shapely.area(polys))
        # Tens of thousands of small objects without cycles: the cyclic collector,
        # which the allocations would trigger over every live object (numba's
        # too), is held off while they are made.
        collect = gc.isenabled()
        gc.disable()
        try:
            made = zip(
                face.tolist(), lift.tolist(), src.tolist(), case, polys, patch.tolist(), strict=True
            )
            return tuple(
                _make_region(f, LIFT_SETS[k], _SOURCES[s], c, g, p) for f, k, s, c, g, p in made
            )
        finally:
            if collect:
                gc.enable()


_new = object.__new__


def _make_region(
    face: int, lift: tuple[int, ...], source: str, case: str | None, polygon: Any, patch: int
) -> Region:
    """A :class:`Region`, filled in directly (the frozen dataclass's ``__init__`` sets
    each field through ``object.__setattr__``: on fine meshes tens of thousands of them)."""
    r: Region = _new(Region)
    r.__dict__.update(face=face, lift=lift, source=source, case=case, polygon=polygon, patch=patch)
    return r


def _clean_all(geoms: np.ndarray, min_area: float) -> np.ndarray:
    """:func:`_clean` of each geometry (none None), vectorised: Polygons are kept as
    they are or dropped; of the others the Polygon parts above ``min_area`` are kept
    (one part as itself, more as a MultiPolygon)."""
    out = geoms.copy()
    poly = shapely.get_type_id(geoms) == 3
    out[poly & ~(shapely.area(geoms) > min_area)] = rs_.EMPTY
    multi = np.flatnonzero(~poly)
    if len(multi):
        parts, of = shapely.get_parts(geoms[multi], return_index=True)
        keep = (shapely.get_type_id(parts) == 3) & (shapely.area(parts) > min_area)
        parts, of = parts[keep], of[keep]
        count = np.bincount(of, minlength=len(multi))
        got = np.full(len(multi), rs_.EMPTY, dtype=object)
        one = count[of] == 1
        got[of[one]] = parts[one]
        many = np.flatnonzero(count >= 2)
        if len(many):
            sel = count[of] >= 2
            got[many] = shapely.multipolygons(parts[sel], indices=np.searchsorted(many, of[sel]))
        out[multi] = got
    return out


def _with_patches(fa: FaceArrays, regions: list[Region]) -> tuple[Region, ...]:
    """Number the patches: same lift set on the same or adjacent faces, largest first."""
    if not regions:
        return ()
    face = np.array([r.face for r in regions])
    lift_id = np.array([LIFT_SETS.index(r.lift) for r in regions])
    area = shapely.area(np.array([r.polygon for r in regions], dtype=object))
    patch = _patch_ids(fa, face, lift_id, area).tolist()
    return tuple(
        Region(r.face, r.lift, r.source, r.case, r.polygon, p)
        for r, p in zip(regions, patch, strict=True)
    )


#: Patch totals within this fraction of the previous (larger) one count as equal.
_PATCH_TIE = 1e-9


def _patch_ids(
    fa: FaceArrays, face: np.ndarray, lift_id: np.ndarray, area: np.ndarray
) -> np.ndarray:
    """Patch id of each region (its face, lift index and area): same lift set on the
    same or adjacent faces, numbered largest first."""
    n = len(face)
    n_faces = len(fa.normals)
    kernel = compiled("_overlay_jit")
    if kernel is not None:
        return kernel.patch_ids(  # type: ignore[no-any-return]
            np.ascontiguousarray(face, dtype=np.int64),
            np.ascontiguousarray(lift_id, dtype=np.int64), np.ascontiguousarray(area, dtype=float),
            np.ascontiguousarray(fa.adjacency, dtype=np.int64), n_faces, len(LIFT_SETS),
            _PATCH_TIE,
        )  # fmt: skip
    first = np.full((n_faces, len(LIFT_SETS)), -1)
    # The first region of each (face, lift) stands for the others there.
    ks = np.arange(n)[::-1]
    first[face[ks], lift_id[ks]] = ks
    src, dst = [np.arange(n)], [first[face, lift_id]]
    adj = fa.adjacency
    for lid in range(len(LIFT_SETS)):
        a, b = first[adj[:, 0], lid], first[adj[:, 1], lid]
        both = (a >= 0) & (b >= 0)
        src.append(a[both])
        dst.append(b[both])
    s, d = np.concatenate(src), np.concatenate(dst)
    label = _components(n, s, d)
    total = np.bincount(label, weights=area)
    # Largest first; areas equal up to rounding (1e-9 relative: symmetric faces)
    # in the order of their first regions, so that rounding (the compiled and
    # NumPy paths differ there) cannot swap their numbers.
    desc = np.lexsort((np.arange(len(total)), -total))
    t = total[desc]
    tie_group = np.cumsum(np.r_[True, t[:-1] - t[1:] > _PATCH_TIE * np.abs(t[:-1])])
    rank = np.empty(len(total), dtype=int)
    rank[desc[np.lexsort((desc, tie_group))]] = np.arange(len(total))
    return rank[label]  # type: ignore[no-any-return]


#: Without the compiled kernels, graphs up to this many edges get their components
#: by a union-find in Python (scipy's set-up costs more on the few regions of small
#: objects).
_SMALL_GRAPH = 2000


def _components(n: int, s: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Connected components of the undirected graph on n nodes with edges (s, d).

    Labels are numbered by each component's lowest node (as scipy numbers them).
    """
    kernel = compiled("_overlay_jit")
    if kernel is not None:
        return kernel.graph_components(  # type: ignore[no-any-return]
            n, np.ascontiguousarray(s, dtype=np.int64), np.ascontiguousarray(d, dtype=np.int64)
        )
    if len(s) > _SMALL_GRAPH:
        graph = coo_matrix((np.ones(len(s)), (s, d)), shape=(n, n))
        return connected_components(graph, directed=False)[1]  # type: ignore[no-any-return]
    parent = list(range(n))

    def root(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    link = s != d  # a self-loop joins nothing
    for a, b in zip(s[link].tolist(), d[link].tolist(), strict=True):
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    seen: dict[int, int] = {}
    return np.array([seen.setdefault(root(x), len(seen)) for x in range(n)], dtype=int)


def _paper_case(i: int, inside: dict[tuple[int, int], bool]) -> str:
    j, k = (x for x in range(3) if x != i)
    in_j, in_k = inside[(i, j)], inside[(i, k)]
    return {(True, True): "3.1", (True, False): "3.2", (False, True): "3.3"}.get(
        (in_j, in_k), "3.4"
    )


class _FaceAlgebra:
    """Boolean operations on the geometries of one face with two shortcuts:
    ``None`` is the empty set and the face polygon itself (by identity) the
    whole face, so that faces crossed by one set boundary cost few overlays."""

    def __init__(
        self, whole: BaseGeometry, min_area: float, convex: Iterable[BaseGeometry] = ()
    ) -> None:
        self.whole, self.min_area = whole, min_area
        # Geometries known to be convex polygons (by id; the dict keeps them
        # alive): their intersections go to the compiled convex clip.
        self.convex = {id(g): g for g in convex}
        # Unions by the ids of their inputs, in order (kept with the result, so
        # no id is reused): a triple's certificates often all share one pair
        # contact, and then its union with and without that condition is one overlay.
        self.unions: dict[tuple[int, ...], tuple[list[BaseGeometry], BaseGeometry | None]] = {}
        self.inters: dict[
            tuple[int, int], tuple[BaseGeometry, BaseGeometry, BaseGeometry | None]
        ] = {}

    def union(self, geoms: list[BaseGeometry | None]) -> BaseGeometry | None:
        real = [g for g in geoms if g is not None]
        if any(g is self.whole for g in real):
            return self.whole
        if not real:
            return None
        if len(real) == 1:
            return real[0]
        key = tuple(id(g) for g in real)
        if key not in self.unions:
            self.unions[key] = (real, self._nonempty(shapely.union_all(real)))
        return self.unions[key][1]

    def inter(self, a: BaseGeometry | None, b: BaseGeometry | None) -> BaseGeometry | None:
        if a is None or b is None:
            return None
        if a is self.whole:
            return b
        if b is self.whole:
            return a
        key = (id(a), id(b))
        if key in self.inters:  # the three-triple lift set starts from the (0, 1) one
            return self.inters[key][2]
        if id(a) in self.convex and id(b) in self.convex:
            g = rs_.intersect_convex(a, b)
            if g is not None:
                self.convex[id(g)] = g
        else:
            g = self._nonempty(a.intersection(b))
        self.inters[key] = (a, b, g)
        return g

    def minus(self, a: BaseGeometry | None, b: BaseGeometry | None) -> BaseGeometry | None:
        if a is None or b is None:
            return a
        if b is self.whole:
            return None
        return self._nonempty(a.difference(b))

    def clean(self, g: BaseGeometry | None) -> BaseGeometry | None:
        if g is None or g is self.whole:
            return g if g is None or g.area > self.min_area else None
        return self._nonempty(_clean(g, self.min_area))

    @staticmethod
    def _nonempty(g: BaseGeometry) -> BaseGeometry | None:
        return None if g.is_empty else g


def _decompose(
    pieces: dict[int, list[tuple[BaseGeometry, int | None]]],
    completion: bool,
    tol: float,
    whole: BaseGeometry,
    convex_pieces: bool = False,
    polygons: list[BaseGeometry] | None = None,
) -> list[_FoundRow]:
    """Regions of one face: exact lift sets, split into paper and completion parts.

    Returns them in order as (lift index into LIFT_SETS, 0 paper / 1 completion,
    paper contact i or -1, polygon) (the face and the cases are :class:`_Found`'s).
    ``whole`` is the face polygon; pieces that are that very object cover the
    face. With ``convex_pieces`` (a convex face, the compiled kernel present)
    the pieces are convex polygons and their intersections skip GEOS;
    ``polygons``, when given, are the pieces that are Polygons (known to the caller).
    """
    convex: list[BaseGeometry] = []
    if convex_pieces:
        convex = (
            [g for v in pieces.values() for g, _ in v if g.geom_type == "Polygon"]
            if polygons is None
            else polygons
        )
    alg = _FaceAlgebra(whole, tol * tol, convex)
    # Paper R_i: pair (i, X) used for both triples without j and without k.
    paper: dict[int, BaseGeometry | None] = {}
    for i in range(3):
        j, k = _OTHERS[i]
        gk = alg.union([g for g, first in pieces[k] if first == i])  # triple (i, j, X)
        gj = alg.union([g for g, first in pieces[j] if first == i])  # triple (i, k, X)
        paper[i] = alg.inter(gk, gj)
    if completion:
        full = {c: alg.union([g for g, _ in pieces[c]]) for c in range(3)}
    else:
        # Paper only: lift c is promised inside every R_i with i != c.
        full = {c: alg.union([paper[i] for i in range(3) if i != c]) for c in range(3)}
    out: list[_FoundRow] = []
    for li, lift in enumerate(LIFT_SETS):
        g = full[lift[0]]
        for c in lift[1:]:
            g = alg.inter(g, full[c])
        for c in range(3):
            if c not in lift:
                g = alg.minus(g, full[c])
        g = alg.clean(g)
        if g is None:
            continue
        covered: BaseGeometry | None = None
        for i in _PAPER_IN[li]:
            part = alg.clean(alg.minus(alg.inter(g, paper[i]), covered))
            if part is None:
                continue
            out.append((li, 0, i, part))
            covered = part if covered is None else alg.union([covered, part])
        # The rest is completion. The parts lie inside g: when their area leaves
        # at most min_area of it, every piece of the rest is below min_area and
        # ``clean`` would drop it.
        if not completion or (covered is not None and g.area - covered.area <= alg.min_area):
            continue
        rest = alg.clean(alg.minus(g, covered))
        if rest is not None:
            out.append((li, 1, -1, rest))
    return out


#: States of a set in :class:`_FaceSets`: empty, the whole face (its polygon), a geometry.
_NONE, _WHOLE, _GEOM = 0, 1, 2


@dataclass
class _FaceSets:
    """One set per face of a batch (the batch form of :class:`_FaceAlgebra`'s values).

    ``st`` is the state per face; ``g`` the geometry where ``st`` is ``_GEOM``
    and the face polygon where it is ``_WHOLE``; ``cv`` marks convex polygons
    whose intersections go to the compiled clip.
    """

    st: np.ndarray
    g: np.ndarray
    cv: np.ndarray


class _BatchAlgebra:
    """:class:`_FaceAlgebra` over many faces at once: each operation is one
    vectorised shapely (or compiled clip) call over the faces that need it, with
    the same shortcuts (empty, whole face) and the same GEOS operations in the
    same order per face, so each face gets the very geometries :func:`_decompose`
    gives it."""

    def __init__(self, wholes: np.ndarray, min_area: float) -> None:
        self.wholes, self.min_area, self.n = wholes, min_area, len(wholes)
        self.whole_area = shapely.area(wholes)

    def empty(self) -> _FaceSets:
        n = self.n
        return _FaceSets(
            np.zeros(n, dtype=np.int8), np.full(n, None, dtype=object), np.zeros(n, dtype=bool)
        )

    def _set_whole(self, out: _FaceSets, m: np.ndarray) -> None:
        out.st[m], out.g[m], out.cv[m] = _WHOLE, self.wholes[m], False

    def _set_geoms(self, out: _FaceSets, rows: np.ndarray, geoms: np.ndarray, cv: bool) -> None:
        """Results of an overlay at ``rows``: empty ones are the empty set."""
        ok = ~shapely.is_empty(geoms)
        out.st[rows] = np.where(ok, _GEOM, _NONE)
        g = geoms.copy()
        g[~ok] = None
        out.g[rows] = g
        out.cv[rows] = ok & cv

    def _union_rows(self, out: _FaceSets, rows: np.ndarray, table: np.ndarray) -> None:
        """``out`` at ``rows`` the union of each row of ``table`` (None entries ignored)."""
        if len(rows):
            self._set_geoms(out, rows, shapely.union_all(table, axis=1), False)

    def pieces_union(
        self, pos: np.ndarray, geoms: np.ndarray, whole: np.ndarray, cv: np.ndarray
    ) -> _FaceSets:
        """The union per face of pieces (``pos`` ascending: the face of each, in order)."""
        n = self.n
        out = self.empty()
        n_real = np.bincount(pos, minlength=n)
        has_whole = np.bincount(pos[whole], minlength=n) > 0
        self._set_whole(out, has_whole)
        first = np.searchsorted(pos, np.arange(n))
        one = np.flatnonzero((n_real == 1) & ~has_whole)
        out.st[one], out.g[one], out.cv[one] = _GEOM, geoms[first[one]], cv[first[one]]
        many = (n_real >= 2) & ~has_whole
        if many.any():
            rows = np.flatnonzero(many)
            row_of = np.cumsum(many) - 1
            sel = many[pos]
            p = pos[sel]
            table = np.full((len(rows), int(n_real[rows].max())), None, dtype=object)
            table[row_of[p], np.flatnonzero(sel) - first[p]] = geoms[sel]
            self._union_rows(out, rows, table)
        return out

    def union(self, sets: list[_FaceSets]) -> _FaceSets:
        """The union per face of ``sets`` (in this order)."""
        out = self.empty()
        st = np.stack([s.st for s in sets])
        has_whole = (st == _WHOLE).any(axis=0)
        self._set_whole(out, has_whole)
        n_geom = (st == _GEOM).sum(axis=0)
        for s in sets:
            one = (n_geom == 1) & ~has_whole & (s.st == _GEOM)
            out.st[one], out.g[one], out.cv[one] = _GEOM, s.g[one], s.cv[one]
        rows = np.flatnonzero((n_geom >= 2) & ~has_whole)
        if len(rows):
            # No row here has a WHOLE set, and empty sets hold None (union_all skips it).
            table = np.column_stack([s.g[rows] for s in sets])
            self._union_rows(out, rows, table)
        return out

    def inter(self, a: _FaceSets, b: _FaceSets) -> _FaceSets:
        out = self.empty()
        a_w, b_w = a.st == _WHOLE, b.st == _WHOLE
        take_b = a_w & (b.st != _NONE)
        take_a = b_w & (a.st == _GEOM)
        for m, s in ((take_b, b), (take_a, a)):
            out.st[m], out.g[m], out.cv[m] = s.st[m], s.g[m], s.cv[m]
        both = (a.st == _GEOM) & (b.st == _GEOM)
        fast = np.flatnonzero(both & a.cv & b.cv)
        if len(fast):
            got = rs_.clip_by_convex(a.g[fast], b.g[fast][:, None], np.ones(len(fast), bool))
            self._set_geoms(out, fast, got, True)
        slow = np.flatnonzero(both & ~(a.cv & b.cv))
        if len(slow):
            self._set_geoms(out, slow, shapely.intersection(a.g[slow], b.g[slow]), False)
        return out

    def minus(self, a: _FaceSets, b: _FaceSets) -> _FaceSets:
        out = _FaceSets(a.st.copy(), a.g.copy(), a.cv.copy())
        out.st[b.st == _WHOLE] = _NONE
        out.g[b.st == _WHOLE] = None
        rows = np.flatnonzero((a.st != _NONE) & (b.st == _GEOM))
        if len(rows):
            self._set_geoms(out, rows, shapely.difference(a.g[rows], b.g[rows]), False)
        return out

    def clean(self, a: _FaceSets) -> _FaceSets:
        """:func:`_clean` per face: polygonal parts above ``min_area``."""
        out = _FaceSets(a.st.copy(), a.g.copy(), a.cv.copy())
        drop = (a.st == _WHOLE) & (self.whole_area <= self.min_area)
        geom = np.flatnonzero(a.st == _GEOM)
        if len(geom):
            g = _clean_all(a.g[geom], self.min_area)
            drop[geom[shapely.is_empty(g)]] = True
            # Polygons stay themselves; the others are made anew (no convex piece).
            out.g[geom], out.cv[geom[shapely.get_type_id(a.g[geom]) != 3]] = g, False
        out.st[drop], out.g[drop], out.cv[drop] = _NONE, None, False
        return out

    def area(self, a: _FaceSets) -> np.ndarray:
        out = np.zeros(self.n)
        m = a.st != _NONE
        out[m] = shapely.area(a.g[m])
        return out


def _decompose_batch(
    wholes: np.ndarray,
    pos: np.ndarray,
    tri: np.ndarray,
    first: np.ndarray,
    geoms: np.ndarray,
    convex: np.ndarray,
    completion: bool,
    tol: float,
) -> list[tuple[np.ndarray, int, int, int, np.ndarray]]:
    """:func:`_decompose` of many faces at once.

    ``wholes`` are the face polygons; each piece has its face's position ``pos``
    (ascending), triple ``tri``, pair contact ``first`` (-1: none), geometry
    and whether the compiled clip may take it (``convex``: a Polygon on a convex
    face). Returns blocks (positions, lift index into LIFT_SETS, 0 paper / 1
    completion, paper contact i (-1), polygons), in :func:`_decompose`'s order
    per face once sorted by (position, lift, source, i).
    """
    alg = _BatchAlgebra(wholes, tol * tol)
    is_whole = np.fromiter(
        (g is w for g, w in zip(geoms, wholes[pos], strict=True)), dtype=bool, count=len(pos)
    )

    def pieces(sel: np.ndarray) -> _FaceSets:
        return alg.pieces_union(pos[sel], geoms[sel], is_whole[sel], convex[sel])

    paper = {}
    for i in range(3):
        j, k = (x for x in range(3) if x != i)
        gk = pieces((tri == k) & (first == i))  # triple (i, j, X)
        gj = pieces((tri == j) & (first == i))  # triple (i, k, X)
        paper[i] = alg.inter(gk, gj)
    if completion:
        full = {c: pieces(tri == c) for c in range(3)}
    else:
        full = {c: alg.union([paper[i] for i in range(3) if i != c]) for c in range(3)}
    out: list[tuple[np.ndarray, int, int, int, np.ndarray]] = []

    def emit(s: _FaceSets, li: int, src: int, i: int) -> None:
        m = np.flatnonzero(s.st != _NONE)
        if len(m):
            out.append((m, li, src, i, s.g[m]))

    g01 = alg.inter(full[0], full[1])
    for li, lift in enumerate(LIFT_SETS):
        g = g01 if lift[:2] == (0, 1) else alg.inter(full[lift[0]], full[lift[1]])
        for c in lift[2:]:
            g = alg.inter(g, full[c])
        for c in range(3):
            if c not in lift:
                g = alg.minus(g, full[c])
        g = alg.clean(g)
        if not (g.st != _NONE).any():
            continue
        covered = alg.empty()
        for i in range(3):
            j, k = (x for x in range(3) if x != i)
            if not {j, k} <= set(lift):
                continue
            part = alg.clean(alg.minus(alg.inter(g, paper[i]), covered))
            emit(part, li, 0, i)
            covered = alg.union([covered, part])
        if not completion:
            continue
        # As _decompose: no rest where the paper parts leave at most min_area of g.
        skip = (covered.st != _NONE) & (alg.area(g) - alg.area(covered) <= alg.min_area)
        g.st[skip], g.g[skip] = _NONE, None
        emit(alg.clean(alg.minus(g, covered)), li, 1, -1)
    return out


def _clean(g: BaseGeometry, min_area: float) -> BaseGeometry:
    """Keep the polygonal parts of ``g`` with area above ``min_area``."""
    if isinstance(g, shapely.Polygon):  # the common case, without the parts
        return g if not g.is_empty and g.area > min_area else rs_.EMPTY
    if g.is_empty:
        return rs_.EMPTY
    parts = [p for p in getattr(g, "geoms", [g]) if p.geom_type == "Polygon" and p.area > min_area]
    if not parts:
        return rs_.EMPTY
    if len(parts) == 1:
        return parts[0]
    return shapely.MultiPolygon(parts)
