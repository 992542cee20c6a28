"""Convex certificate sets on face planes: membership, bounds and inner polygons.

Every set a region certificate uses is convex on its face plane (a plane
section of a convex set of space). Each kind has an exact membership oracle;
the closed forms below only *propose* boundary points, and a proposed vertex
enters a polygon only when the oracle accepts it (pulled inwards by a relative
``_SHRINK``), so every polygon lies inside its set whatever the rounding.

Kinds (``Y = X - apex``, ``K(k)`` the open cone of half-angle alpha about the
unit axis ``k``):

``CONE``
    ``Y in K(axis)``. On a plane: an ellipse, a parabola or one branch of a
    hyperbola (a disk when the axis is the plane normal). Boundary points in
    closed form along the cone's generators ``g(theta)``.
``RAY``
    The ray ``apex + t Y`` (t > 0) meets the far cone ``other + K(axis)``
    (``sense = -1``: the ray ``apex - t Y``). With ``d = other - apex`` outside
    the double cone, ``cone(d) + K`` is the union of ``K`` and the simplicial
    cone spanned by d and the two generators ``g1, g2`` of K that touch the
    planes through d tangent to K: on a plane, a conic section and a polygon of
    three half-planes, whose union is convex.
``LINE``
    The line ``apex + t d`` (``d = other``) meets the cone ``X + K(axis)``:
    ``Y in span(d) - K``, exactly the wedge of the two planes through d tangent
    to ``-K`` (two half-planes on the face plane; the whole plane when d lies
    in the double cone).
``CHAIN``
    Parallel and concurrent force certificates: an interval of a parameter t
    for which three moving points lie in three cones (no closed form; the
    polygon comes from the oracle along rays).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from handgrasp._fc3 import compiled
from handgrasp.cones import direction_in_cone, tangent_basis
from handgrasp.polyhedron import FaceArrays, expand_ranges

CONE, RAY, LINE, CHAIN = 0, 1, 2, 3
_CHAIN_CONES = 3
CHAIN_WIDTH = 11 * _CHAIN_CONES + 2

#: The empty polygon, shared (geometries are immutable; building one parses WKT).
EMPTY = shapely.Polygon()

#: Status of a set on its face: no point of the face, some, or all of it.
OUT, PART, FULL = 0, 1, 2

#: Relative pull of proposed boundary vertices towards their polygon's centre.
_SHRINK = 1e-4
#: Generator angles sampled first on every conic before refinement.
_THETA0 = 24
#: Those angles, and each box corner's successor (counter-clockwise) in :func:`_conic_points`.
_THETA_GRID = np.linspace(0.0, 2.0 * math.pi, _THETA0, endpoint=False)
_NEXT_CORNER = np.array([1, 2, 3, 0])
_REFINE_ROUNDS = 10
#: Rays and search steps of the oracle-only polygons (``CHAIN``).
_RAYS = 20
_SEARCH_ROUNDS = 6
_SPLIT = 8
#: Rounds of chord splitting of the chain polygons (:func:`_refine_rays`).
_RAY_ROUNDS = 4


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products over the last axis (length 3) summed in a fixed order, (x z) first:
    the order of ``_sets_jit._dot3`` (and of NumPy's ``einsum`` on x86-64), so that
    the compiled and NumPy conic points agree bit for bit on any machine."""
    return (a[..., 0] * b[..., 0] + a[..., 2] * b[..., 2]) + a[..., 1] * b[..., 1]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


# --------------------------------------------------------------------------- #
# Membership oracles (rows of parameters against points X, shape (n, 3)).
# --------------------------------------------------------------------------- #


def _cone_line_roots(
    point: np.ndarray, direction: np.ndarray, apex: np.ndarray, axis: np.ndarray, cos2: float
) -> tuple[np.ndarray, ...]:
    """The quadratic of ``point + t d`` (d normalised) against the double cone.

    ``Q(t) = ((w + t d).u)^2 - cos2 |w + t d|^2`` with ``w = point - apex``;
    returns (du, wu, qa, qc, disc, t_lo, t_hi), the roots sorted.
    """
    d = _unit(direction)
    w = point - apex
    du, wu, wd, ww = _dot(d, axis), _dot(w, axis), _dot(w, d), _dot(w, w)
    qa = du * du - cos2
    qb = wu * du - cos2 * wd
    qc = wu * wu - cos2 * ww
    disc = qb * qb - qa * qc
    sq = np.sqrt(np.maximum(disc, 0.0))
    safe = np.where(qa != 0.0, qa, 1.0)
    r1, r2 = (-qb - sq) / safe, (-qb + sq) / safe
    return du, wu, qa, qc, disc, np.minimum(r1, r2), np.maximum(r1, r2)


def ray_meets_cone(
    origin: np.ndarray, direction: np.ndarray, apex: np.ndarray, axis: np.ndarray, cos2: float
) -> np.ndarray:
    """Rays ``origin + t d, t > 0`` meeting open cones (rows; ``cos2 = cos^2 alpha``)."""
    du, wu, qa, qc, disc, t_lo, t_hi = _cone_line_roots(origin, direction, apex, axis, cos2)
    start_inside = (qc > 0.0) & (wu > 0.0)
    # Direction inside the double cone: positive nappe at t -> +inf if du > 0,
    # else at t -> -inf (then the ray reaches it only if the smaller root > 0).
    open_dir = (qa > 0.0) & ((du > 0.0) | (t_lo > 0.0))
    # Bounded interval (t_lo, t_hi) in one nappe, read off at its middle.
    mid = 0.5 * (t_lo + t_hi)
    bounded = (qa < 0.0) & (disc > 0.0) & (t_hi > 0.0) & (wu + mid * du > 0.0)
    return start_inside | open_dir | bounded


def line_meets_cone(
    point: np.ndarray, direction: np.ndarray, apex: np.ndarray, axis: np.ndarray, cos2: float
) -> np.ndarray:
    """Lines meeting open cones: ``ray_meets_cone`` for d or for -d, in one pass.

    Reversing d negates du, wd, qb and the roots (exactly, in floating point),
    so the two ray tests share every intermediate.
    """
    du, wu, qa, qc, disc, t_lo, t_hi = _cone_line_roots(point, direction, apex, axis, cos2)
    start_inside = (qc > 0.0) & (wu > 0.0)
    open_dir = (qa > 0.0) & ((du != 0.0) | (t_lo > 0.0) | (t_hi < 0.0))
    mid = 0.5 * (t_lo + t_hi)
    bounded = (qa < 0.0) & (disc > 0.0) & ((t_hi > 0.0) | (t_lo < 0.0)) & (wu + mid * du > 0.0)
    return start_inside | open_dir | bounded


def _cone_interval(
    w0: np.ndarray, e: np.ndarray, axis: np.ndarray, cos2: float
) -> tuple[np.ndarray, np.ndarray]:
    """The open interval of t with ``w0 + t e`` strictly inside the cone (apex 0).

    Rows; empty intervals have ``lo >= hi``. A zero ``e`` gives all t or none.
    Directions exactly on the cone surface (a measure-zero case) give an empty
    interval, which can only shrink a region, never make it unsound.
    """
    ek, wk = _dot(e, axis), _dot(w0, axis)
    qa = ek * ek - cos2 * _dot(e, e)
    qb = wk * ek - cos2 * _dot(w0, e)
    qc = wk * wk - cos2 * _dot(w0, w0)
    disc = qb * qb - qa * qc
    sq = np.sqrt(np.maximum(disc, 0.0))
    safe = np.where(qa != 0.0, qa, 1.0)
    r1, r2 = (-qb - sq) / safe, (-qb + sq) / safe
    t_lo, t_hi = np.minimum(r1, r2), np.maximum(r1, r2)
    inf = np.full_like(qa, np.inf)
    lo = np.full_like(qa, np.inf)
    hi = np.full_like(qa, -np.inf)
    static = _dot(e, e) == 0.0
    inside0 = (qc > 0.0) & (wk > 0.0)
    lo = np.where(static & inside0, -inf, lo)
    hi = np.where(static & inside0, inf, hi)
    opened = ~static & (qa > 0.0) & (disc > 0.0)
    lo = np.where(opened & (ek > 0.0), t_hi, lo)
    hi = np.where(opened & (ek > 0.0), inf, hi)
    lo = np.where(opened & (ek < 0.0), -inf, lo)
    hi = np.where(opened & (ek < 0.0), t_lo, hi)
    bounded = ~static & (qa < 0.0) & (disc > 0.0) & (wk + 0.5 * (t_lo + t_hi) * ek > 0.0)
    lo = np.where(bounded, t_lo, lo)
    hi = np.where(bounded, t_hi, hi)
    return lo, hi


def _chain_kernel() -> Any:
    """The compiled :func:`chain_member` (numba), or None (missing, or ``HANDGRASP_JIT=0``)."""
    return compiled("_sets_jit")


def clip_by_convex(
    subjects: np.ndarray,
    clips: np.ndarray,
    convex: np.ndarray,
    *,
    jit: bool | None = None,
    subject_rings: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """``subjects[i]`` intersected with the convex polygons ``clips[i, :]`` (None: no clip).

    ``subjects`` (n,) and ``clips`` (n, k) are shapely polygon arrays (the clips
    convex, e.g. :func:`inner_polygons`). Rows with ``convex[i]`` (a convex
    subject without holes) are clipped by the compiled Sutherland-Hodgman
    kernel where numba is installed (``jit=None``); the others, and every row
    with ``jit=False``, by GEOS. Both give the same set up to rounding; results
    of zero area come back empty. ``subject_rings`` (vertices, ring starts as
    :func:`exterior_rings` gives them, and each subject's ring) spares reading
    the subjects' vertices when they are known already.
    """
    out = subjects.copy()
    kernel = _chain_kernel() if jit is not False else None
    fast = np.asarray(convex, dtype=bool) & (kernel is not None)
    for j in range(clips.shape[1]):
        m = ~fast & (clips[:, j] != None)  # noqa: E711 (elementwise on an object array)
        if m.any():
            out[m] = shapely.intersection(out[m], clips[m, j])
    rows = np.flatnonzero(fast)
    if not len(rows):
        return out
    sub = subjects[rows]
    cl = clips[rows]
    has = cl != None  # noqa: E711
    # Each distinct clip (by identity) once.
    flat = cl[has]
    ids = np.fromiter(map(id, flat), dtype=np.uint64, count=len(flat))
    _, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
    uniq_geoms = flat[first]
    clip_of = np.full(cl.shape, -1, dtype=np.int64)
    clip_of[has] = inverse.reshape(-1)

    if subject_rings is None:
        s_xy, s_start = exterior_rings(sub)
        s_of = np.arange(len(rows), dtype=np.int64)
    else:
        s_xy, s_start, ring_of = subject_rings
        s_of = np.ascontiguousarray(ring_of[rows], dtype=np.int64)
    c_xy, c_start = exterior_rings(uniq_geoms)
    xy, start = kernel.clip_convex(  # type: ignore[union-attr]
        s_xy, s_start, s_of, c_xy, c_start, clip_of
    )
    out[rows] = _ring_polygons(xy, start)
    return out


def _simple_polygons(geoms: np.ndarray) -> bool:
    """Whether every geometry is a Polygon without holes (then its coordinates are
    those of its exterior ring, and no ring objects are needed). Empty polygons
    count: they have no coordinates (nor has their exterior ring), so this path
    gives each a ring of no vertex where the general one gives none: either way
    no edge, no point inside and none at a finite distance."""
    return bool(
        np.all(shapely.get_type_id(geoms) == 3)
        and not np.any(shapely.get_num_interior_rings(geoms))
    )


def exterior_rings(geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The polygons' exterior rings, not closed: (vertices (v, 2), starts (n + 1,))."""
    rings = geoms if _simple_polygons(geoms) else shapely.get_exterior_ring(geoms)
    xy, ring = shapely.get_coordinates(rings, return_index=True)
    # The closing points (none when every polygon is empty).
    last = np.r_[ring[1:] != ring[:-1], True][: len(ring)]
    xy, ring = xy[~last], ring[~last]
    return np.ascontiguousarray(xy), np.searchsorted(ring, np.arange(len(geoms) + 1))


def _ring_polygons(xy: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Polygons of the rings ``xy[start[k]:start[k + 1]]`` (not closed; rings of fewer
    than three vertices give no vertex at all), empty where a ring has zero area."""
    counts = np.diff(start)
    res = np.full(len(counts), EMPTY, dtype=object)
    ok = np.flatnonzero(counts >= 3)
    if len(ok):
        # Ragged arrays: the rings of ``ok`` hold every vertex (the others none).
        polys = shapely.from_ragged_array(
            shapely.GeometryType.POLYGON, xy, (np.r_[start[ok], start[-1]], np.arange(len(ok) + 1))
        )
        keep = shapely.area(polys) > 0.0
        res[ok[keep]] = polys[keep]
    return res


def in_convex_rings(
    xy: np.ndarray, start: np.ndarray, ring: np.ndarray, pts: np.ndarray, chunk: int = 1 << 18
) -> np.ndarray:
    """Whether ``pts[i]`` lies in the closed convex polygon ``ring[i]`` (boundary included).

    Ring ``r`` is ``xy[start[r]:start[r + 1]]`` (not closed, either orientation, at
    least three vertices). A point is inside when no two edges see it on opposite
    sides: the signs of the cross products (b - a) x (p - a) over the edges (a, b).
    The arithmetic of ``_sets_jit.in_convex_ring``, so both give the same booleans;
    the (point, edge) pairs are made ``chunk`` at a time.
    """
    out = np.zeros(len(ring), dtype=bool)
    count = np.diff(start)[ring]
    ends = np.cumsum(count)
    lo = 0
    while lo < len(ring):
        base = ends[lo - 1] if lo else 0
        hi = max(int(np.searchsorted(ends, base + chunk, side="right")), lo + 1)
        pair, k = expand_ranges(start[ring[lo:hi]], count[lo:hi])
        first = start[ring[lo:hi]][pair]
        nxt = np.where(k + 1 == first + count[lo:hi][pair], first, k + 1)
        p = pts[lo:hi][pair]
        cross = (xy[nxt, 0] - xy[k, 0]) * (p[:, 1] - xy[k, 1]) - (xy[nxt, 1] - xy[k, 1]) * (
            p[:, 0] - xy[k, 0]
        )
        n = hi - lo
        neg = np.bincount(pair[cross < 0.0], minlength=n) > 0
        pos = np.bincount(pair[cross > 0.0], minlength=n) > 0
        out[lo:hi] = ~(neg & pos)
        lo = hi
    return out


def ring_arrays(geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rings of polygons / multipolygons as flat arrays for the compiled tests:
    (closed ring vertices (v, 2), ring starts (r + 1,), each geometry's first ring (g + 1,))."""
    if _simple_polygons(geoms):  # one ring each: no part or ring objects
        coords, coord_of = shapely.get_coordinates(geoms, return_index=True)
        geom_ring = np.arange(len(geoms) + 1)
        return coords, np.searchsorted(coord_of, geom_ring), geom_ring
    parts, part_of = shapely.get_parts(geoms, return_index=True)
    rings, ring_part = shapely.get_rings(parts, return_index=True)
    coords, coord_ring = shapely.get_coordinates(rings, return_index=True)
    ring_start = np.searchsorted(coord_ring, np.arange(len(rings) + 1))
    geom_ring = np.searchsorted(part_of[ring_part], np.arange(len(geoms) + 1))
    return coords, ring_start, geom_ring


def distances(
    geoms: np.ndarray,
    owner: np.ndarray,
    xy: np.ndarray,
    rings: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Distance from ``xy[i]`` to ``geoms[owner[i]]`` (0 inside), like GEOS's.

    Compiled over the rings (``rings``: :func:`ring_arrays` of ``geoms``, if
    already known) where numba is installed; else GEOS. The two differ by rounding.
    """
    kernel = _chain_kernel()
    if kernel is None or not len(owner):
        return shapely.distance(geoms[owner], shapely.points(xy))  # type: ignore[no-any-return]
    coords, ring_start, geom_ring = ring_arrays(geoms) if rings is None else rings
    return kernel.distances_to_rings(  # type: ignore[no-any-return]
        coords, ring_start, geom_ring, np.ascontiguousarray(owner, dtype=np.int64),
        np.ascontiguousarray(xy, dtype=float),
    )  # fmt: skip


def convex_kernel_available() -> bool:
    """Whether :func:`intersect_convex` can run (numba installed and not switched off)."""
    return _chain_kernel() is not None


_ONE_RING = np.array([0], dtype=np.int64)
_ONE_CLIP = np.zeros((1, 1), dtype=np.int64)


def intersect_convex(a: Any, b: Any) -> Any:
    """The intersection of two convex polygons without holes by the compiled kernel.

    Returns a shapely Polygon, or None when it is empty or of zero area. Needs
    :func:`convex_kernel_available`; the same set as GEOS up to rounding
    (tested against it with :func:`clip_by_convex`).
    """
    kernel = _chain_kernel()
    xa = shapely.get_coordinates(a.exterior)[:-1]
    xb = shapely.get_coordinates(b.exterior)[:-1]
    xy, _ = kernel.clip_convex(  # type: ignore[union-attr]
        xa, np.array([0, len(xa)]), _ONE_RING, xb, np.array([0, len(xb)]), _ONE_CLIP
    )
    if len(xy) < 3:
        return None
    poly = shapely.Polygon(xy)
    return poly if poly.area > 0.0 else None


def chain_member(
    x: np.ndarray,
    chain: np.ndarray,
    cos2: float,
    rows: np.ndarray | None = None,
    *,
    jit: bool | None = None,
) -> np.ndarray:
    """``exists t in (t_min, t_max)``: ``w_j(t) = c_j + s_j x + t (d_j + g_j x)`` in cone j.

    ``chain`` rows hold, per cone j: c (3), s (1), d (3), g (1), axis (3); then
    t_min, t_max. Point ``x[i]`` is tested against ``chain[rows[i]]`` (against
    ``chain[i]`` without ``rows``). This one oracle expresses the
    parallel-force and concurrent certificates. It runs compiled where numba
    is installed (``jit=None``), on the NumPy path with ``jit=False``; both do
    the same arithmetic.
    """
    kernel = _chain_kernel() if jit is not False else None
    if kernel is None:
        return _chain_member_numpy(x, chain if rows is None else chain[rows], cos2)
    idx = np.arange(len(x)) if rows is None else np.asarray(rows, dtype=np.int64)
    return kernel.chain_member(  # type: ignore[no-any-return]
        np.ascontiguousarray(x, dtype=float),
        np.ascontiguousarray(chain, dtype=float),
        np.ascontiguousarray(idx, dtype=np.int64),
        cos2,
    )


def _chain_member_numpy(x: np.ndarray, chain: np.ndarray, cos2: float) -> np.ndarray:
    lo = chain[:, -2].copy()
    hi = chain[:, -1].copy()
    # The interval only shrinks: rows already empty are dropped before the next cone.
    live = np.flatnonzero(lo < hi)
    for j in range(_CHAIN_CONES):
        if not len(live):
            break
        blk = chain[live, 11 * j : 11 * (j + 1)]
        xl = x[live]
        w0 = blk[:, 0:3] + blk[:, 3:4] * xl
        e = blk[:, 4:7] + blk[:, 7:8] * xl
        a, b = _cone_interval(w0, e, blk[:, 8:11], cos2)
        lo_l = np.maximum(lo[live], a)
        hi_l = np.minimum(hi[live], b)
        lo[live], hi[live] = lo_l, hi_l
        live = live[lo_l < hi_l]
    out = np.zeros(len(x), dtype=bool)
    out[live] = True
    return out


def chain_template(
    cones: list[tuple[np.ndarray, float, np.ndarray, float, np.ndarray]],
    t_min: float,
    t_max: float,
) -> np.ndarray:
    """A chain row (CHAIN_WIDTH numbers) of up to three cones (c, s, d, g, axis), 3-vectors
    and scalars: per cone its 11 numbers in that order (``w = c + s X + t (d + g X)``
    in the cone about ``axis``), unused cones void (``w = (0, 0, 1)`` static, axis +z:
    always inside), then the interval (t_min, t_max). The template of blocks whose
    rows differ only in a few columns.
    """
    pieces: list[Any] = []
    for c, sc, d, g, k in cones:
        pieces += [c, (sc,), d, (g,), k]
    pieces += [_VOID_CONE] * (_CHAIN_CONES - len(cones)) + [(t_min, t_max)]
    return np.concatenate(pieces).astype(float, copy=False)


#: :func:`chain_template`'s void cone (``w = (0, 0, 1)`` static, axis +z: always inside).
_VOID_CONE = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
#: Multiplier of chain rows of three (non-void) cones that negates every cone axis
#: and keeps the rest: exactly the rows of the same cones with axes ``-k``.
CHAIN_NEGATE_AXES = np.ones(CHAIN_WIDTH)
for _j in range(_CHAIN_CONES):
    CHAIN_NEGATE_AXES[11 * _j + 8 : 11 * _j + 11] = -1.0
del _j


# --------------------------------------------------------------------------- #
# The table of sets of one construction.
# --------------------------------------------------------------------------- #


@dataclass
class SetTable:
    """Convex sets on face planes, one row each (see the module docstring)."""

    kind: np.ndarray  # (n,) int
    face: np.ndarray  # (n,) int
    apex: np.ndarray  # (n, 3)
    axis: np.ndarray  # (n, 3) unit
    other: np.ndarray  # (n, 3): RAY far apex, LINE direction
    sense: np.ndarray  # (n,) RAY: +1 / -1
    chain: np.ndarray  # (n_chain, CHAIN_WIDTH), rows of CHAIN sets in order
    chain_of: np.ndarray  # (n,) index into ``chain`` (-1 for other kinds)
    alpha: float
    #: :func:`half_planes` of every row, once computed.
    planes: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def n(self) -> int:
        return len(self.kind)

    def member(self, rows: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Exact membership of 3-D points ``x[i]`` in sets ``rows[i]``."""
        out = np.zeros(len(rows), dtype=bool)
        if not len(rows):
            return out
        kernel = _chain_kernel()
        if kernel is not None:
            return kernel.set_member(  # type: ignore[no-any-return]
                self.kind, self.apex, self.axis, self.other, self.sense,
                self.chain, self.chain_of, np.ascontiguousarray(rows, dtype=np.int64),
                np.ascontiguousarray(x, dtype=float), math.cos(self.alpha),
            )  # fmt: skip
        cos2 = math.cos(self.alpha) ** 2
        kind = self.kind[rows]
        kinds = np.unique(kind)
        sel: slice | np.ndarray
        for k in kinds:
            if len(kinds) == 1:  # one kind: no gathers
                sel, r, xs = slice(None), rows, x
            else:
                sel = np.flatnonzero(kind == k)
                r, xs = rows[sel], x[sel]
            if k == CHAIN:
                out[sel] = chain_member(xs, self.chain, cos2, self.chain_of[r])
                continue
            p = self.apex[r]
            if k == CONE:
                out[sel] = direction_in_cone(xs - p, self.axis[r], self.alpha)
            elif k == RAY:
                d = (xs - p) * self.sense[r][:, None]
                out[sel] = ray_meets_cone(p, d, self.other[r], self.axis[r], cos2)
            elif k == LINE:
                out[sel] = line_meets_cone(p, self.other[r], xs, self.axis[r], cos2)
        return out


def build_table(blocks: list[dict[str, Any]], alpha: float) -> SetTable:
    """Concatenate blocks of rows (dicts of arrays with a ``kind`` scalar) into one table."""
    blocks = [b for b in blocks if len(b["face"])]
    sizes = [len(b["face"]) for b in blocks]
    n = sum(sizes)
    kind = np.zeros(n, dtype=int)
    face = np.zeros(n, dtype=int)
    apex, axis, other = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    sense = np.ones(n)
    chain_of = np.full(n, -1)
    chains = []
    lo = n_chain = 0
    for b, m in zip(blocks, sizes, strict=True):
        sl = slice(lo, lo + m)
        kind[sl] = b["kind"]
        face[sl] = b["face"]
        for name, col in (("apex", apex), ("axis", axis), ("other", other), ("sense", sense)):
            if name in b:
                col[sl] = b[name]
        if b["kind"] == CHAIN:
            chains.append(b["chain"])
            chain_of[sl] = np.arange(n_chain, n_chain + m)
            n_chain += m
        lo += m
    return SetTable(
        kind=kind,
        face=face,
        apex=apex,
        axis=axis,
        other=other,
        sense=sense,
        chain=np.vstack(chains) if chains else np.zeros((0, CHAIN_WIDTH)),
        chain_of=chain_of,
        alpha=alpha,
    )


# --------------------------------------------------------------------------- #
# Status of each set on its face: by the face's vertices and by bounds.
# --------------------------------------------------------------------------- #


def _cone_misses_disk(
    apex: np.ndarray, axis: np.ndarray, centre: np.ndarray, radius: np.ndarray, alpha: float
) -> np.ndarray:
    """True where the cone (apex, axis) surely misses the ball (centre, radius).

    The ball subtends at most ``s = asin(rho)``, ``rho = radius / |centre - apex|``,
    from the apex; if its centre is farther than ``alpha + s`` from the axis, no
    point of it is inside. Both angles lie in [0, pi) (alpha < pi / 2, s < pi / 2
    where rho < 1; rho >= 1 puts the apex in the ball), where the cosine decreases,
    so that is ``cos(angle) <= cos(alpha) sqrt(1 - rho^2) - sin(alpha) rho``: no
    inverse cosine, whose NumPy (SIMD) and libm values differ in the last bits,
    and the same products and sums, in order, as ``_sets_jit.classify_rows``.
    """
    w = centre - apex
    w0, w1, w2 = w[:, 0], w[:, 1], w[:, 2]
    dist = np.maximum(np.sqrt(w0 * w0 + w1 * w1 + w2 * w2), 1e-300)
    cosang = (w0 * axis[:, 0] + w1 * axis[:, 1] + w2 * axis[:, 2]) / dist
    rho = radius / dist
    edge = math.cos(alpha) * np.sqrt(np.maximum(1.0 - rho * rho, 0.0)) - math.sin(alpha) * rho
    return (rho < 1.0) & (cosang <= edge)  # type: ignore[no-any-return]


def _tangent_planes(d: np.ndarray, axis: np.ndarray, alpha: float) -> tuple[np.ndarray, ...]:
    """Unit normals m1, m2 of the two planes through direction d tangent to the cone K(axis).

    ``m . axis = sin(alpha) > 0`` (K lies on their positive sides). Rows where d
    lies inside the double cone have no such planes: ``ok`` is False there.
    Returns (m1, m2, g1, g2, ok) with g the generators where the planes touch K.
    """
    d = _unit(d)
    kp = axis - _dot3(axis, d)[:, None] * d
    kpn = np.linalg.norm(kp, axis=1)
    sa = math.sin(alpha)
    ok = kpn > sa * (1.0 + 1e-12)
    e1 = kp / np.maximum(kpn, 1e-300)[:, None]
    e2 = _cross(d, e1)
    c = np.where(ok, sa / np.maximum(kpn, 1e-300), 1.0)
    s = np.sqrt(np.maximum(1.0 - c * c, 0.0))
    m1 = c[:, None] * e1 + s[:, None] * e2
    m2 = c[:, None] * e1 - s[:, None] * e2
    g1 = _unit(axis - sa * m1)
    g2 = _unit(axis - sa * m2)
    return m1, m2, g1, g2, ok


#: Tables up to this many rows keep the half-planes of all their rows (computed
#: once, shared by classification and polygons); larger ones compute them per call,
#: so that memory stays bounded by the callers' batches.
_PLANES_CACHE_ROWS = 20_000


def half_planes(table: SetTable, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_half_planes` of ``rows``; computed once per (small) table for all its rows."""
    if table.n > _PLANES_CACHE_ROWS:
        return _half_planes(table, rows)
    if table.planes is None:
        table.planes = _half_planes(table, np.arange(table.n))
    normals, active = table.planes
    return normals[rows], active[rows]


def half_plane_table(table: SetTable, rows: np.ndarray) -> tuple[np.ndarray, ...]:
    """The half-planes the compiled kernels read for ``rows``: (normals, active, the index
    of each row's in them). On a table small enough to cache, its cached planes of every
    row, indexed by the rows themselves; else the planes of ``rows``, in order."""
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    if table.n <= _PLANES_CACHE_ROWS:
        half_planes(table, rows[:0])  # every row's, once per table
        normals, active = table.planes  # type: ignore[misc]
        return normals, active, rows
    normals, active = _half_planes(table, rows)
    return normals, active, np.arange(len(rows))


def half_plane_lines(
    table: SetTable, fa: FaceArrays, rows: np.ndarray, normals: np.ndarray
) -> np.ndarray:
    """The half-planes ``normals`` (m, 3, 3) of RAY / LINE ``rows`` as lines (a_u, a_v, b)
    of their faces' frames, ``a . uv + b > 0``, (m, 3, 3): m . (origin + uv A - apex) > 0
    is (A m) . uv + m . (origin - apex) > 0, summed as :func:`_dot3`."""
    f = table.face[rows]
    a_uv = _dot3(fa.axes[f][:, None, :, :], normals[:, :, None, :])
    b = _dot3(normals, (fa.origins[f] - table.apex[rows])[:, None, :])
    return np.concatenate([a_uv, b[..., None]], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays (``np.cross`` without its overhead)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _half_planes(table: SetTable, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-spaces ``m . (X - apex) > 0`` of the polyhedral parts of RAY and LINE rows.

    Returns (normals (m, 3, 3), active (m, 3)): RAY rows have three (the two
    tangent planes and the plane of the touching generators), LINE rows two;
    LINE rows whose direction is in the double cone have none (the whole
    plane). RAY rows (never built with d in the double cone) with no tangent
    planes get none active and an empty polyhedral part.
    """
    m = len(rows)
    kernel = _chain_kernel()
    if kernel is not None:  # the lines below row by row, in the same arithmetic
        sa = math.sin(table.alpha)
        return kernel.half_planes(  # type: ignore[no-any-return]
            table.kind, table.apex, table.axis, table.other, table.sense,
            np.ascontiguousarray(rows, dtype=np.int64), sa, sa * (1.0 + 1e-12),
        )  # fmt: skip
    normals = np.zeros((m, 3, 3))
    active = np.zeros((m, 3), dtype=bool)
    kind = table.kind[rows]
    ray = kind == RAY
    line = kind == LINE
    r, q = rows[ray], rows[line]
    n_ray = len(r)
    if not n_ray + len(q):
        return normals, active
    # The tangent planes of both kinds in one pass (row by row, the same arithmetic):
    # RAY through d = other - apex to K(axis); LINE, span(d) - K(k) = span(d) + K(-k),
    # through d = other to K(-axis).
    d = table.other[r] - table.apex[r]
    m1, m2, g1, g2, ok = _tangent_planes(
        np.concatenate([d, table.other[q]]),
        np.concatenate([table.axis[r], -table.axis[q]]),
        table.alpha,
    )
    if n_ray:
        g1r, g2r = g1[:n_ray], g2[:n_ray]
        n3 = _cross(g1r, g2r)
        n3 *= np.sign(_dot3(n3, d))[:, None]
        s = table.sense[r][:, None, None]
        normals[ray] = s * np.stack([m1[:n_ray], m2[:n_ray], n3], axis=1)
        active[ray] = ok[:n_ray, None]
    if len(q):
        normals[line, 0], normals[line, 1] = m1[n_ray:], m2[n_ray:]
        active[line, :2] = ok[n_ray:, None]
    return normals, active


#: Face vertices tested per batch in :func:`classify` (bounds the memory of the oracles).
_CHUNK = 200_000


def classify(table: SetTable, fa: FaceArrays, rows: np.ndarray) -> np.ndarray:
    """OUT / PART / FULL of sets ``rows`` (not CHAIN) on their faces.

    OUT: a bound proves the set misses the face (cone: the face's enclosing
    disk is outside; half-planes: one of them rejects every vertex). FULL: the
    oracle accepts every outer-ring vertex of the face, so by convexity the set
    holds the face. PART otherwise (which may still turn out empty). Bounds
    first, the oracle only on the rows they leave, in batches.
    """
    kernel = _chain_kernel()
    if kernel is not None:
        return _classify_compiled(kernel, table, fa, rows)
    out = np.zeros(len(rows), dtype=bool)
    for lo in range(0, len(rows), _CHUNK // 4):
        sl = slice(lo, lo + _CHUNK // 4)
        out[sl] = _bounded_out(table, fa, rows[sl])
    status = np.full(len(rows), OUT)
    rest = np.flatnonzero(~out)
    counts = fa.ring_counts[table.face[rows[rest]]]
    ends = np.cumsum(counts)
    start = 0
    while start < len(rest):
        stop = int(np.searchsorted(ends, ends[start] - counts[start] + _CHUNK, side="right"))
        stop = max(stop, start + 1)
        part = rest[start:stop]
        vrow, vidx = fa.ring_rows(table.face[rows[part]])
        inside = table.member(rows[part][vrow], fa.ring_points[vidx])
        n_out = np.bincount(vrow[~inside], minlength=len(part))
        status[part] = np.where(n_out == 0, FULL, PART)
        start = stop
    return status


def _classify_compiled(
    kernel: Any, table: SetTable, fa: FaceArrays, rows: np.ndarray
) -> np.ndarray:
    """:func:`classify` by ``_sets_jit.classify_rows``, in the same batches of rows (the
    polyhedral bound's order of sums is decided per batch, as :func:`_all_vertices_reject`
    decides it), with :func:`_cone_bound`'s bound computed there."""
    status = np.empty(len(rows), dtype=int)
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    for lo in range(0, len(rows), _CHUNK // 4):
        r = rows[lo : lo + _CHUNK // 4]
        normals, active, plane_of = half_plane_table(table, r)
        status[lo : lo + len(r)] = kernel.classify_rows(
            table.kind, table.face, table.apex, table.axis, table.other, table.sense,
            table.chain, table.chain_of, r, fa.centres, fa.radii, normals, active,
            plane_of, fa.ring_start, fa.ring_points, math.cos(table.alpha),
            math.sin(table.alpha),
        )  # fmt: skip
    return status


def _all_vertices_reject(
    fa: FaceArrays,
    faces: np.ndarray,
    apex: np.ndarray,
    normals: np.ndarray,
    active: np.ndarray,
    *,
    uniform: bool | None = None,
) -> np.ndarray:
    """Whether the half-space ``normals[r, i] . (X - apex[r]) > 0`` (active ones) rejects
    every outer-ring vertex of ``faces[r]``, shape (m, 3).

    Faces of one vertex count (``uniform``, by default decided from the faces: a
    triangle mesh) are done as (row, vertex) blocks without per-vertex copies of
    the planes; otherwise vertex by vertex. Both do the same arithmetic.
    """
    counts = fa.ring_counts[faces]
    if uniform is None:
        uniform = bool(len(counts)) and bool(np.all(counts == counts[0]))
    if uniform:
        vidx = fa.ring_start[faces][:, None] + np.arange(int(counts[0]))
        d = (fa.ring_points[vidx] - apex[:, None, :])[:, :, None, :]  # (m, v, 1, 3)
        n = normals[:, None, :, :]  # (m, 1, 3, 3)
        # All three planes at once, each value the same products and sums in order.
        vals = d[..., 0] * n[..., 0] + d[..., 1] * n[..., 1] + d[..., 2] * n[..., 2]
        return (vals <= 0.0).all(axis=1) & active  # type: ignore[no-any-return]
    vrow, vidx = fa.ring_rows(faces)
    vals = np.einsum("vij,vj->vi", normals[vrow], fa.ring_points[vidx] - apex[vrow])
    rejects = (vals <= 0.0) & active[vrow]
    # Rows are runs of vrow (every face has vertices).
    return np.logical_and.reduceat(  # type: ignore[no-any-return]
        rejects, np.searchsorted(vrow, np.arange(len(faces))), axis=0
    )


def _cone_bound(table: SetTable, fa: FaceArrays, rows: np.ndarray) -> np.ndarray:
    """CONE and RAY rows whose cone (RAY: oriented by its sense) misses the face's
    enclosing ball (:func:`_cone_misses_disk`); False for the other kinds."""
    faces = table.face[rows]
    kind = table.kind[rows]
    cone_out = np.zeros(len(rows), dtype=bool)
    conic = (kind == CONE) | (kind == RAY)
    if conic.any():
        r, f = rows[conic], faces[conic]
        axis = table.axis[r] * np.where(kind[conic] == RAY, table.sense[r], 1.0)[:, None]
        cone_out[conic] = _cone_misses_disk(
            table.apex[r], axis, fa.centres[f], fa.radii[f], table.alpha
        )
    return cone_out


def _bounded_out(table: SetTable, fa: FaceArrays, rows: np.ndarray) -> np.ndarray:
    """Rows whose set a bound proves to miss the face."""
    faces = table.face[rows]
    kind = table.kind[rows]
    cone_out = _cone_bound(table, fa, rows)
    poly_out = np.zeros(len(rows), dtype=bool)
    flat = np.flatnonzero((kind == LINE) | ((kind == RAY) & cone_out))
    if len(flat):
        normals, active = half_planes(table, rows[flat])
        all_reject = _all_vertices_reject(fa, faces[flat], table.apex[rows[flat]], normals, active)
        one_plane_out = (all_reject & active).any(axis=1)
        ray_empty = (kind[flat] == RAY) & ~active.any(axis=1)
        poly_out[flat] = one_plane_out | ray_empty
    return (
        np.where(kind == CONE, cone_out, False)
        | ((kind == RAY) & cone_out & poly_out)
        | ((kind == LINE) & poly_out)
    )


# --------------------------------------------------------------------------- #
# Inner polygons.
# --------------------------------------------------------------------------- #


def _conic_points(
    apex: np.ndarray,
    axis: np.ndarray,
    origin: np.ndarray,
    frame: np.ndarray,
    normal: np.ndarray,
    offset: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    alpha: float,
    tol: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Points on the boundary of ``plane & (apex + K(axis))`` inside the boxes [lo, hi].

    Rows are (apex, axis) on a plane (origin, frame (2, 3), normal, offset).
    Boundary points ``apex + t g(theta)`` with the generators
    ``g = cos(a) k + sin(a) (cos(theta) b1 + sin(theta) b2)`` and
    ``t = h / (n . g)``, ``h = offset - n . apex``; valid where t > 0. Box
    crossings of the conic are added exactly (roots along the box edges), and
    samples are refined until the middle of every arc between neighbours is
    within ``tol`` of their chord. Returns (row of each point, uv (p, 2)).
    """
    m = len(apex)
    ca, sa = math.cos(alpha), math.sin(alpha)
    kernel = _chain_kernel()
    if kernel is not None:
        # The lines below in two compiled passes (set-up and box crossings; first
        # points and refinement), NumPy's arctan2 of the crossings between them.
        f64 = np.ascontiguousarray
        lo_c, hi_c = f64(lo, dtype=float), f64(hi, dtype=float)
        *terms, g_row, g_y, g_x = kernel.conic_setup(
            f64(apex, dtype=float), f64(axis, dtype=float), f64(origin, dtype=float),
            f64(frame, dtype=float), f64(normal, dtype=float), f64(offset, dtype=float),
            lo_c, hi_c, ca * ca,
        )  # fmt: skip
        g_theta = np.arctan2(g_y, g_x) % (2.0 * math.pi)
        return kernel.conic_start(  # type: ignore[no-any-return]
            _THETA_GRID, g_row, g_theta, m, _REFINE_ROUNDS, tol, ca, sa, *terms, lo_c, hi_c
        )
    b1, b2 = tangent_basis(axis)
    h = offset - _dot3(normal, apex)
    nk, nb1, nb2 = _dot3(normal, axis), _dot3(normal, b1), _dot3(normal, b2)
    a2 = _dot3((apex - origin)[:, None, :], frame)
    k2 = _dot3(axis[:, None, :], frame)
    b12 = _dot3(b1[:, None, :], frame)
    b22 = _dot3(b2[:, None, :], frame)

    def at(r: np.ndarray, th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(th), np.sin(th)
        ng = ca * nk[r] + sa * (c * nb1[r] + s * nb2[r])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = h[r] / ng
        g2 = ca * k2[r] + sa * (c[:, None] * b12[r] + s[:, None] * b22[r])
        uv = a2[r] + t[:, None] * g2
        ok = (t > 0.0) & np.isfinite(t)
        ok &= np.all((uv >= lo[r]) & (uv <= hi[r]), axis=1)
        return uv, ok

    rows = np.repeat(np.arange(m), _THETA0)
    theta = np.tile(_THETA_GRID, m)
    # Box edges: uv = p0 + s (p1 - p0); on the cone surface where
    # (k . w)^2 = cos^2(a) |w|^2, w = X - apex, with k . w > 0.
    corners = np.stack(
        [lo, np.column_stack([hi[:, 0], lo[:, 1]]), hi, np.column_stack([lo[:, 0], hi[:, 1]])],
        axis=1,
    )  # (m, 4, 2)
    p0 = corners
    p1 = corners[:, _NEXT_CORNER]
    w0 = origin[:, None, :] + np.einsum("mek,mkj->mej", p0, frame) - apex[:, None, :]
    e = np.einsum("mek,mkj->mej", p1 - p0, frame)
    kk = axis[:, None, :]
    cos2 = ca * ca
    qa = _dot3(kk, e) ** 2 - cos2 * _dot3(e, e)
    qb = 2.0 * (_dot3(kk, w0) * _dot3(kk, e) - cos2 * _dot3(w0, e))
    qc = _dot3(kk, w0) ** 2 - cos2 * _dot3(w0, w0)
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = qb * qb - 4.0 * qa * qc
        sq = np.sqrt(np.maximum(disc, 0.0))
        roots = np.stack([(-qb - sq) / (2.0 * qa), (-qb + sq) / (2.0 * qa)], axis=-1)
        lin = np.where(qa == 0.0, -qc / qb, np.nan)
    roots = np.where((qa != 0.0)[..., None] & (disc >= 0.0)[..., None], roots, np.nan)
    roots[..., 0] = np.where(np.isnan(roots[..., 0]), lin, roots[..., 0])
    wr = w0[..., None, :] + roots[..., None] * e[..., None, :]  # (m, 4, 2, 3)
    good = (roots >= 0.0) & (roots <= 1.0) & (_dot3(wr, kk[:, :, None, :]) > 0.0)
    gm, ge, gr = np.nonzero(good)
    if len(gm):
        w = _unit(wr[gm, ge, gr])
        th = np.arctan2(_dot3(w, b2[gm]), _dot3(w, b1[gm])) % (2.0 * math.pi)
        rows = np.concatenate([rows, gm])
        theta = np.concatenate([theta, th])
    uv, ok = at(rows, theta)
    # Box crossings are on the box up to rounding: accept them as they are.
    ok[m * _THETA0 :] = True
    rows, theta, uv = rows[ok], theta[ok], uv[ok]
    for _ in range(_REFINE_ROUNDS):
        if not len(rows):
            break
        order = np.lexsort((theta, rows))
        rows, theta, uv = rows[order], theta[order], uv[order]
        nxt = np.arange(1, len(rows) + 1)
        last = np.r_[rows[1:] != rows[:-1], True]
        first = np.searchsorted(rows, rows, side="left")
        nxt = np.where(last, first, nxt)
        th1 = theta[nxt] + np.where(last, 2.0 * math.pi, 0.0)
        mid = 0.5 * (theta + th1)
        muv, mok = at(rows, mid)
        chord = uv[nxt] - uv
        length = np.linalg.norm(chord, axis=1)
        off = muv - uv
        dev = np.abs(chord[:, 0] * off[:, 1] - chord[:, 1] * off[:, 0]) / np.maximum(length, 1e-300)
        bad = mok & (dev > 0.5 * tol) & (nxt != np.arange(len(rows)))
        if not bad.any():
            break
        rows = np.r_[rows, rows[bad]]
        theta = np.r_[theta, mid[bad] % (2.0 * math.pi)]
        uv = np.r_[uv, muv[bad]]
    return rows, uv


def _half_plane_points(
    lines: np.ndarray, active: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of ``box & {a . uv + b >= 0 for each active line}`` per row.

    ``lines`` (m, k, 3) hold (a_u, a_v, b). Vertices are the box corners and
    the pairwise crossings of all the lines that satisfy every constraint.
    Returns (row of each point, uv).
    """
    m = len(lines)
    box = np.zeros((m, 4, 3))
    box[:, 0] = (1.0, 0.0, 0.0)
    box[:, 0, 2] = -lo[:, 0]
    box[:, 1] = (-1.0, 0.0, 0.0)
    box[:, 1, 2] = hi[:, 0]
    box[:, 2] = (0.0, 1.0, 0.0)
    box[:, 2, 2] = -lo[:, 1]
    box[:, 3] = (0.0, -1.0, 0.0)
    box[:, 3, 2] = hi[:, 1]
    all_lines = np.concatenate([box, lines], axis=1)
    use = np.concatenate([np.ones((m, 4), dtype=bool), active], axis=1)
    kernel = _chain_kernel()
    if kernel is not None:
        return kernel.half_plane_points(  # type: ignore[no-any-return]
            all_lines, use, np.maximum(np.abs(hi - lo).max(axis=1), 1e-300)
        )
    k = all_lines.shape[1]
    ii, jj = np.triu_indices(k, 1)
    la, lb = all_lines[:, ii], all_lines[:, jj]
    det = la[..., 0] * lb[..., 1] - la[..., 1] * lb[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (-la[..., 2] * lb[..., 1] + lb[..., 2] * la[..., 1]) / det
        v = (-la[..., 0] * lb[..., 2] + lb[..., 0] * la[..., 2]) / det
    pts = np.stack([u, v], axis=-1)  # (m, pairs, 2)
    valid = (np.abs(det) > 1e-300) & use[:, ii] & use[:, jj] & np.isfinite(pts).all(axis=-1)
    scale = np.maximum(np.abs(hi - lo).max(axis=1), 1e-300)
    vals = np.einsum("mpk,mlk->mpl", pts, all_lines[..., :2]) + all_lines[:, None, :, 2]
    norms = np.linalg.norm(all_lines[..., :2], axis=-1)[:, None, :]
    ok = (vals >= -1e-9 * scale[:, None, None] * np.maximum(norms, 1e-300)) | ~use[:, None, :]
    valid &= ok.all(axis=-1)
    r, p = np.nonzero(valid)
    return r, pts[r, p]


def _oracle_polygon_points(
    table: SetTable,
    rows: np.ndarray,
    centre: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    fa: FaceArrays,
    tol: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Boundary points along rays from interior points (uv) ``centre``, by the oracle alone.

    Along a ray from an interior point a convex set is an interval [0, R):
    each ray's R is bracketed by a multi-point search; chords whose middle is
    farther than ``tol`` from the boundary are split (a few rounds). The
    returned points are ones the oracle accepted (or the box edge when the
    whole ray is inside).
    """
    faces = table.face[rows]
    kernel = _chain_kernel()
    if kernel is not None and not np.all(table.kind[rows] == CHAIN):
        kernel = None
    if kernel is not None:
        crows = np.ascontiguousarray(table.chain_of[rows], dtype=np.int64)
        chain = np.ascontiguousarray(table.chain, dtype=float)
        cos2 = math.cos(table.alpha) ** 2

    def radius(sel: np.ndarray, ang: np.ndarray) -> np.ndarray:
        if kernel is not None:
            # The same search, every ray at once in compiled code.
            return kernel.chain_radii(  # type: ignore[no-any-return]
                chain, crows[sel], fa.origins, fa.axes, faces[sel],
                np.ascontiguousarray(centre[sel]), np.ascontiguousarray(ang, dtype=float),
                np.ascontiguousarray(lo[sel]), np.ascontiguousarray(hi[sel]),
                cos2, tol, _SPLIT, _SEARCH_ROUNDS,
            )  # fmt: skip
        e = np.column_stack([np.cos(ang), np.sin(ang)])
        c = centre[sel]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(e > 0, (hi[sel] - c) / e, np.where(e < 0, (lo[sel] - c) / e, np.inf))
        r_box = np.maximum(t.min(axis=1), 0.0)

        def inside(r: np.ndarray, s: np.ndarray, ee: np.ndarray, cc: np.ndarray) -> np.ndarray:
            uv = cc + r[:, None] * ee
            return table.member(rows[s], fa.from_plane(faces[s], uv))

        at_box = inside(r_box, sel, e, c)
        lo_r = np.zeros(len(sel))
        hi_r = r_box.copy()
        todo = np.flatnonzero(~at_box)
        frac = np.arange(1, _SPLIT) / _SPLIT
        for _ in range(_SEARCH_ROUNDS):
            # Stop once every bracket is a fraction of the tolerance wide.
            todo = todo[hi_r[todo] - lo_r[todo] > 0.25 * tol]
            if not len(todo):
                break
            probe = lo_r[todo, None] + (hi_r[todo] - lo_r[todo])[:, None] * frac
            rep = np.repeat(todo, _SPLIT - 1)
            ins = inside(probe.ravel(), sel[rep], e[rep], c[rep]).reshape(-1, _SPLIT - 1)
            n_in = np.cumprod(ins, axis=1).sum(axis=1)
            k = np.arange(len(todo))
            new_lo = np.where(n_in > 0, probe[k, np.maximum(n_in - 1, 0)], lo_r[todo])
            hi_r[todo] = np.where(
                n_in < _SPLIT - 1, probe[k, np.minimum(n_in, _SPLIT - 2)], hi_r[todo]
            )
            lo_r[todo] = new_lo
        return np.where(at_box, r_box, lo_r)

    # As many first rays as the box is tolerances wide, between 6 and _RAYS.
    width = (hi - lo).max(axis=1)
    n_rays = np.clip(np.ceil(width / (2.0 * tol)), 6, _RAYS).astype(int)
    if kernel is not None:
        # The rays and their refinement row by row in compiled code: each row's
        # points in the order of the lines below (the rows come grouped).
        return kernel.chain_polygon_points(  # type: ignore[no-any-return]
            chain, crows, fa.origins, fa.axes, np.ascontiguousarray(faces, dtype=np.int64),
            np.ascontiguousarray(centre, dtype=float), np.ascontiguousarray(lo, dtype=float),
            np.ascontiguousarray(hi, dtype=float), np.ascontiguousarray(n_rays, dtype=np.int64),
            cos2, tol, _SPLIT, _SEARCH_ROUNDS, _RAY_ROUNDS,
        )  # fmt: skip
    rs = np.repeat(np.arange(len(rows)), n_rays)
    k = np.arange(len(rs)) - np.repeat(np.cumsum(n_rays) - n_rays, n_rays)
    ang = 2.0 * math.pi * k / n_rays[rs]
    rs, ang, rad = _refine_rays(rs, ang, radius(rs, ang), centre, tol, radius)
    uv = centre[rs] + rad[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    return rs, uv


def _libm_atan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``arctan2(y, x)`` element by element through ``math.atan2`` (the C library's).

    NumPy dispatches its float64 ``arctan2`` to its own SIMD code where the
    processor has AVX-512, and those values can differ from the C library's by
    an ulp; the compiled kernels call the C library. Where both paths must give
    the same bits, the NumPy path uses this.
    """
    return np.fromiter(map(math.atan2, y.tolist(), x.tolist()), dtype=float, count=len(y))


def _refine_rays(
    rs: np.ndarray,
    ang: np.ndarray,
    rad: np.ndarray,
    centre: np.ndarray,
    tol: float,
    radius: Callable[[np.ndarray, np.ndarray], np.ndarray],
    rounds: int = _RAY_ROUNDS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split the chords between neighbouring ray ends of each row (``rs``, angles
    ``ang``, reaches ``rad`` from ``centre[rs]``) whose middle the ray ``radius(rows,
    angles)`` passes by more than ``tol``, for up to ``rounds`` rounds.

    Returns the points (row, angle, reach), sorted by (row, angle) unless the last
    round added some.
    """
    # Each point's id, and per id the arc (next point's id, wrap-around) from it that
    # the oracle found within the tolerance: the same two points give the same
    # middle and the same verdict, so only arcs new in a round go to the oracle.
    pid = np.arange(len(rs))
    good_arc = np.full(len(rs), -1)
    for _ in range(rounds):
        order = np.lexsort((ang, rs))
        rs, ang, rad, pid = rs[order], ang[order], rad[order], pid[order]
        last = np.r_[rs[1:] != rs[:-1], True]
        first = np.searchsorted(rs, rs, side="left")
        nxt = np.where(last, first, np.arange(1, len(rs) + 1))
        a1 = ang[nxt] + np.where(last, 2.0 * math.pi, 0.0)
        c = centre[rs]
        v0 = c + rad[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        v1 = c + rad[nxt, None] * np.column_stack([np.cos(a1), np.sin(a1)])
        d = 0.5 * (v0 + v1) - c
        # The C library's atan2, as the compiled twin (_sets_jit.chain_polygon_points)
        # calls it: NumPy's own SIMD arctan2 (AVX-512 processors) can differ by an ulp.
        mid_ang = _libm_atan2(d[:, 1], d[:, 0]) % (2.0 * math.pi)
        mid_r = np.linalg.norm(d, axis=1)
        arc = 2 * pid[nxt] + last
        todo = np.flatnonzero((np.abs(a1 - ang) > 1e-6) & (good_arc[pid] != arc))
        b_r = radius(rs[todo], mid_ang[todo])
        bad = b_r - mid_r[todo] > tol
        fine = todo[~bad]
        good_arc[pid[fine]] = arc[fine]
        if not bad.any():
            break
        t = todo[bad]
        rs, ang, rad = np.r_[rs, rs[t]], np.r_[ang, mid_ang[t]], np.r_[rad, b_r[bad]]
        pid = np.r_[pid, np.arange(len(good_arc), len(good_arc) + len(t))]
        good_arc = np.r_[good_arc, np.full(len(t), -1)]
    return rs, ang, rad


def inner_polygons(
    table: SetTable,
    fa: FaceArrays,
    rows: np.ndarray,
    tol: float,
    centre: np.ndarray | None = None,
    rings: list[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None,
) -> np.ndarray:
    """Convex polygons (face frame) inside sets ``rows`` and their faces' padded boxes.

    Closed forms for CONE, RAY and LINE; CHAIN rows need interior points
    ``centre`` (uv, one per row) and use the oracle along rays. Every vertex
    is accepted by the oracle after a pull of relative size ``_SHRINK``
    towards the row's point mean; rejected vertices are dropped (which can
    only shrink a polygon). Returns a shapely array (empty polygons where
    nothing is left). With ``rings`` (a list) and the compiled hulls, their rings
    are appended to it as (positions in ``rows``, vertices (v, 2), ring starts),
    the polygons' exteriors without the closing vertex, and the polygons are not
    made: None where a ring has an area (``_ring_polygons`` of it gives the polygon).
    """
    m = len(rows)
    out = np.full(m, EMPTY, dtype=object)
    if not m:
        return out
    faces = table.face[rows]
    pad = 2.0 * tol
    lo = fa.bounds[faces, :2] - pad
    hi = fa.bounds[faces, 2:] + pad
    kind = table.kind[rows]
    pr: list[np.ndarray] = []
    puv: list[np.ndarray] = []
    conic = np.flatnonzero((kind == CONE) | (kind == RAY))
    if len(conic):
        r = rows[conic]
        f = faces[conic]
        axis = table.axis[r] * np.where(kind[conic] == RAY, table.sense[r], 1.0)[:, None]
        cr, cuv = _conic_points(
            table.apex[r], axis, fa.origins[f], fa.axes[f], fa.normals[f], fa.offsets[f],
            lo[conic], hi[conic], table.alpha, tol,
        )  # fmt: skip
        pr.append(conic[cr])
        puv.append(cuv)
    flat = np.flatnonzero((kind == RAY) | (kind == LINE))
    kernel = _chain_kernel()
    if len(flat) and kernel is not None:
        # The lines and vertices below, row by row in the same arithmetic.
        normals, active, plane_of = half_plane_table(table, rows[flat])
        hr, huv = kernel.flat_set_points(
            table.kind, table.apex, rows[flat].astype(np.int64), faces[flat].astype(np.int64),
            normals, active, plane_of, fa.origins, fa.axes,
            np.ascontiguousarray(lo[flat]), np.ascontiguousarray(hi[flat]),
        )  # fmt: skip
        pr.append(flat[hr])
        puv.append(huv)
    elif len(flat):
        normals, active = half_planes(table, rows[flat])
        lines = half_plane_lines(table, fa, rows[flat], normals)
        # RAY rows without tangent planes have an empty polyhedral part.
        has = ~((kind[flat] == RAY) & ~active.any(axis=1))
        hr, huv = _half_plane_points(lines[has], active[has], lo[flat][has], hi[flat][has])
        pr.append(flat[np.flatnonzero(has)[hr]])
        puv.append(huv)
    chain = np.flatnonzero(kind == CHAIN)
    if len(chain):
        if centre is None:
            raise ValueError("CHAIN rows need interior points")
        cr, cuv = _oracle_polygon_points(
            table, rows[chain], centre[chain], lo[chain], hi[chain], fa, tol
        )
        pr.append(chain[cr])
        puv.append(cuv)
    prow = np.concatenate(pr) if pr else np.zeros(0, int)
    uv = np.vstack(puv) if puv else np.zeros((0, 2))
    if kernel is not None:
        # The steps below (pull, box corners, oracle, sort, monotone-chain hulls) in one pass.
        if not len(prow) and not len(conic):
            return out
        present, hull_xy, hull_start = kernel.inner_hulls(
            prow.astype(np.int64), np.ascontiguousarray(uv, dtype=float),
            conic.astype(np.int64), np.ascontiguousarray(lo), np.ascontiguousarray(hi), m,
            1.0 - _SHRINK, rows.astype(np.int64), faces.astype(np.int64), fa.origins,
            fa.axes, table.kind, table.apex, table.axis, table.other, table.sense,
            table.chain, table.chain_of, math.cos(table.alpha),
        )  # fmt: skip
        if len(present):
            if rings is None:
                out[present] = _ring_polygons(hull_xy, hull_start)
            else:  # the caller makes the polygons from the rings where it needs them
                out[present[np.diff(hull_start) >= 3]] = None
                rings.append((present, hull_xy, hull_start))
        return out
    # Pull the boundary points towards the mean of their row's (a point of the
    # closed convex set), then keep what the oracle accepts: a vertex it
    # rejects is a rounding casualty, dropped.
    counts = np.bincount(prow, minlength=m)
    sums = np.column_stack([np.bincount(prow, weights=uv[:, k], minlength=m) for k in range(2)])
    mean = sums / np.maximum(counts, 1)[:, None]
    uv = mean[prow] + (1.0 - _SHRINK) * (uv - mean[prow])
    if len(conic):
        # Box corners inside the set (the conic may leave the box): candidates the
        # oracle decides as they are.
        corner_uv = np.stack(
            [lo[conic], np.column_stack([hi[conic, 0], lo[conic, 1]]), hi[conic],
             np.column_stack([lo[conic, 0], hi[conic, 1]])], axis=1,
        ).reshape(-1, 2)  # fmt: skip
        prow = np.concatenate([prow, np.repeat(conic, 4)])
        uv = np.vstack([uv, corner_uv])
    if not len(prow):
        return out
    keep = table.member(rows[prow], fa.from_plane(faces[prow], uv))
    prow, uv = prow[keep], uv[keep]
    if not len(prow):
        return out
    order = np.argsort(prow, kind="stable")
    prow, uv = prow[order], uv[order]
    present = np.unique(prow)
    hulls = shapely.convex_hull(shapely.multipoints(uv, indices=np.searchsorted(present, prow)))
    area = shapely.area(hulls)
    good = (shapely.get_type_id(hulls) == 3) & (area > 0.0)
    out[present[good]] = hulls[good]
    return out
