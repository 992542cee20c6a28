"""Choosing the fourth contact inside the regions (the paper's section II-C).

The paper prefers, without weights, (a) P4 close to the plane of the initial
grasp, (b) equal distances from the line L_p to the two contacts not on it,
(c) a small distance between the projections of those two contacts on L_p.
handgrasp scores a candidate X by the size-normalised cost

    cost = d_plane(X) + 0.5 |d_1 - d_2| + 0.5 |s_1 - s_2|,   score = 1 / (1 + cost / size),

where ``d_plane`` is X's distance to the initial grasp plane, ``d_1, d_2`` are
the distances of the two contacts off L_p to L_p, ``s_1, s_2`` their
projections along L_p, and ``size`` the object's bounding-box diagonal. The
score lies in (0, 1], 1 for a coplanar grasp whose off-line contacts sit
symmetrically about L_p. L_p is the most antipodal pair of the four contacts
(smallest worst angle between the pair's line and the two cone axes), which
is the pair Proposition 1 builds on: (P_i, P4) in the paper's regions.
"""

from __future__ import annotations

import itertools
import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from handgrasp._fc3 import compiled
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.region_sets import ring_arrays
from handgrasp.regions import RegionSet


@dataclass(frozen=True)
class Candidate:
    """A fourth-contact candidate inside a region."""

    #: The point [m], shape (3,).
    point: np.ndarray
    #: Its face.
    face: int
    #: The lift set promised by the regions there (initial contacts 0..2).
    lift: tuple[int, ...]
    #: The §II-C score in (0, 1], higher is better.
    score: float
    #: Index of the region it was drawn from.
    region: int
    #: The pair (indices into the four contacts) taken as L_p.
    lp: tuple[int, int]

    def to_json(self) -> dict[str, Any]:
        """The candidate as in the regions JSON."""
        return {
            "point": self.point.tolist(),
            "face": self.face,
            "lift": [int(i) for i in self.lift],
            "score": float(self.score),
            "lp": [int(i) for i in self.lp],
        }


def selection_score(
    contacts: np.ndarray, normals: np.ndarray, points: np.ndarray, normal4: np.ndarray, size: float
) -> tuple[np.ndarray, np.ndarray]:
    """Scores of fourth contacts ``points`` (m, 3) with outward normals ``normal4`` (m, 3).

    Returns the scores, shape (m,), and the L_p pair of each, shape (m, 2).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    m = len(pts)
    four = np.concatenate([np.broadcast_to(contacts, (m, 3, 3)), pts[:, None, :]], axis=1)
    axes = np.concatenate([np.broadcast_to(-normals, (m, 3, 3)), -normal4[:, None, :]], axis=1)
    # L_p: the pair with the smallest worst pair-line-to-axis angle.
    pairs = list(itertools.combinations(range(4), 2))
    worst = np.empty((m, len(pairs)))
    for k, (a, b) in enumerate(pairs):
        d = four[:, b] - four[:, a]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        ca = np.einsum("ij,ij->i", d, axes[:, a])
        cb = np.einsum("ij,ij->i", -d, axes[:, b])
        worst[:, k] = np.arccos(np.clip(np.minimum(ca, cb), -1.0, 1.0))
    best = np.argmin(worst, axis=1)
    lp = np.array(pairs)[best]
    # (a) distance to the initial grasp plane.
    nu = np.cross(contacts[1] - contacts[0], contacts[2] - contacts[0])
    nu /= np.linalg.norm(nu)
    d_plane = np.abs((pts - contacts[0]) @ nu)
    # (b), (c) about L_p.
    rows = np.arange(m)
    a_pt, b_pt = four[rows, lp[:, 0]], four[rows, lp[:, 1]]
    direction = b_pt - a_pt
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    others = np.array([[k for k in range(4) if k not in p] for p in pairs])[best]
    o1, o2 = four[rows, others[:, 0]], four[rows, others[:, 1]]
    s1 = np.einsum("ij,ij->i", o1 - a_pt, direction)
    s2 = np.einsum("ij,ij->i", o2 - a_pt, direction)
    d1 = np.linalg.norm(o1 - a_pt - s1[:, None] * direction, axis=1)
    d2 = np.linalg.norm(o2 - a_pt - s2[:, None] * direction, axis=1)
    cost = d_plane + 0.5 * np.abs(d1 - d2) + 0.5 * np.abs(s1 - s2)
    return 1.0 / (1.0 + cost / size), lp


def select_candidates(
    regions: RegionSet,
    count: int = 16,
    *,
    rng: np.random.Generator | None = None,
    samples_per_region: int = 64,
    min_spacing: float | None = None,
    accept: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> list[Candidate]:
    """The best-scoring fourth contacts, spread over the regions.

    Points are drawn uniformly inside each region (seeded); each region's
    best point is taken first, regions in order of their best score, then the
    next best of each, and so on, skipping points closer than ``min_spacing``
    (default 2 % of the object size) to one already chosen.

    ``accept(points, normals)``, when given, is a filter applied to all drawn
    points (shape (m, 3) each, object frame, outward normals) before the
    choice; it returns a boolean mask (m,). :func:`handgrasp.plan` uses it to
    keep the points a free finger can touch.

    Raises:
        InvalidArgumentError: ``count`` or ``samples_per_region`` not positive.
    """
    if int(count) < 1:
        raise InvalidArgumentError("count", count, "count must be a positive integer")
    if int(samples_per_region) < 1:
        raise InvalidArgumentError(
            "samples_per_region", samples_per_region, "must be a positive integer"
        )
    rng = np.random.default_rng(0) if rng is None else rng
    poly = regions.polyhedron
    spacing = 0.02 * poly.size if min_spacing is None else float(min_spacing)
    contacts, normals = regions.contacts.points, regions.contacts.normals
    if len(regions.regions) <= _MANY_REGIONS:
        pts_l, reg_l, counts = [], [], []
        setup = _setup(regions)
        inside, usable, area, boxes = setup.inside, setup.usable, setup.area, setup.boxes
        for r_idx, region in enumerate(regions.regions):
            if not usable[r_idx]:
                continue
            uv = _draw(
                boxes[r_idx], float(area[r_idx]), int(samples_per_region), rng, inside, r_idx
            )
            if not len(uv):
                continue
            pts_l.append(poly.faces[region.face].from_plane(uv))
            reg_l.append(r_idx)
            counts.append(len(uv))
        if not pts_l:
            return []
        pts = np.vstack(pts_l)
        reg = np.repeat(np.array(reg_l, dtype=int), counts)
        n4 = setup.normals[reg]
    else:
        pts, n4, reg = _sample_many(regions, int(samples_per_region) * _MANY_REGIONS, rng)
        if not len(pts):
            return []
    if accept is not None:
        keep = np.asarray(accept(pts, n4), dtype=bool).reshape(-1)
        pts, n4, reg = pts[keep], n4[keep], reg[keep]
        if not len(pts):
            return []
    scores, lp = selection_score(contacts, normals, pts, n4, poly.size)
    # Round robin over the regions: rank of each point inside its region (depth),
    # regions ordered by their best score; ties keep the drawing order.
    by_region = np.lexsort((np.arange(len(pts)), -scores, reg))
    depth = np.empty(len(pts), dtype=int)
    starts = np.r_[0, np.flatnonzero(np.diff(reg[by_region])) + 1]
    sizes = np.diff(np.r_[starts, len(pts)])
    depth[by_region] = np.arange(len(pts)) - np.repeat(starts, sizes)
    best = np.full(len(regions.regions), -np.inf)
    np.maximum.at(best, reg, scores)
    region_rank = np.empty(len(regions.regions), dtype=int)
    region_rank[np.argsort(-best, kind="stable")] = np.arange(len(regions.regions))
    visit = np.lexsort((region_rank[reg], depth))
    chosen = _spaced(pts, visit, int(count), spacing)
    chosen.sort(key=lambda k: -scores[k])
    return [
        Candidate(
            pts[k].copy(),
            regions.regions[reg[k]].face,
            regions.regions[reg[k]].lift,
            float(scores[k]),
            int(reg[k]),
            (int(lp[k][0]), int(lp[k][1])),
        )
        for k in chosen
    ]


#: Points of the visiting order tested at once against the points already chosen.
_SPACED_BLOCK = 64


def _spaced(pts: np.ndarray, visit: np.ndarray, count: int, spacing: float) -> list[int]:
    """The first ``count`` points of ``visit`` (indices into ``pts``), in that order,
    each at least ``spacing`` from every one chosen before it (the first is always
    chosen).

    The points are taken one by one as that rule says; a block of
    :data:`_SPACED_BLOCK` of them is first tested at once against the points
    chosen before the block (one distance array instead of one per point), and
    those passing against each other (one more array), then chosen in order
    against the block's own choices. The distances are the same
    ``np.linalg.norm`` of the same differences (chosen minus tested) over
    ``(x, y, z)`` rows, so the choice is the one of testing every point against
    all chosen ones.
    """
    chosen: list[int] = []
    for start in range(0, len(visit), _SPACED_BLOCK):
        block = visit[start : start + _SPACED_BLOCK]
        if chosen:
            ref = pts[chosen]
            gap = np.linalg.norm((ref[None, :, :] - pts[block][:, None, :]).reshape(-1, 3), axis=1)
            block = block[np.all(gap.reshape(len(block), len(chosen)) >= spacing, axis=1)]
        if not len(block):
            continue
        # far[i][j]: block point i (if chosen) does not rule out the later block point j.
        own = pts[block]
        far = (
            (np.linalg.norm((own[:, None, :] - own[None, :, :]).reshape(-1, 3), axis=1) >= spacing)
            .reshape(len(block), len(block))
            .tolist()
        )
        taken: list[int] = []
        for j, k in enumerate(block.tolist()):
            if len(chosen) >= count:
                return chosen
            if all(far[i][j] for i in taken):
                taken.append(j)
                chosen.append(int(k))
    return chosen


#: Above this many regions (fine meshes: one region per small face), the points
#: are drawn over all regions at once, as many in all as for this many regions,
#: each region getting a share by its area.
_MANY_REGIONS = 128


def _sample_many(
    regions: RegionSet, total: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``total`` uniform points over the union of the regions: (points, normals, region).

    The inside test is an :class:`_Inside` of the regions' polygons.
    """
    setup = _setup(regions)
    within, area, bounds = setup.inside, setup.area, setup.bounds
    faces = np.array([r.face for r in regions.regions])
    fa = regions.polyhedron.face_arrays
    box = np.maximum((bounds[:, 2] - bounds[:, 0]) * (bounds[:, 3] - bounds[:, 1]), 1e-300)
    low, width = bounds[:, :2].copy(), bounds[:, 2:] - bounds[:, :2]
    reg_l, uv_l = [], []
    need = total
    # Share of box draws that land inside their region, for regions drawn by area.
    accept = float(np.sum(area * area / box) / np.sum(area))
    share = area / area.sum()
    if not np.all(np.isfinite(share)):
        raise ValueError("the regions have no area to draw points by")
    by_area = _AreaDraw(share)
    for _ in range(8):
        # Draw regions by area, then a point in each drawn region's box; keep those inside.
        k = math.ceil(2 * need / max(accept, 1e-3))
        u = rng.random(k)  # rng.choice(len(geoms), size=k, p=share)'s draws
        unit = rng.random((k, 2))
        # Only the first ``need`` points inside are kept: the draws are placed and
        # tested in slices, in order, up to the slice where they are reached (the
        # regions of the later draws are not looked up).
        step = max(1, math.ceil(1.25 * need / max(accept, 1e-3)))
        for lo in range(0, k, step):
            rs = by_area.regions(u[lo : lo + step])
            uv = low[rs] + unit[lo : lo + step] * width[rs]
            inside = within(rs, uv)
            reg_l.append(rs[inside])
            uv_l.append(uv[inside])
            need -= int(inside.sum())
            if need <= 0:
                break
        if need <= 0:
            break
    reg = np.concatenate(reg_l)[:total]
    uv = np.vstack(uv_l)[:total]
    pts = fa.from_plane(faces[reg], uv)
    return pts, fa.normals[faces[reg]], reg


#: Buckets of [0, 1) of :class:`_AreaDraw`'s lookup (a power of two: ``u * B`` is exact).
_AREA_BUCKETS = 4096


class _AreaDraw:
    """``rng.choice(n, size=k, p=share)`` as its draws and their lookup, in parts.

    NumPy's choice with probabilities takes ``k`` doubles ``u`` from ``rng.random``
    and returns ``cdf.searchsorted(u, side="right")`` of ``cdf = share.cumsum()``
    divided by its last value; :meth:`regions` is that lookup for some of the ``u``
    (:func:`_sample_many` needs the regions of the first draws only). The index is
    the number of ``cdf`` values ``<= u``; a bucket ``[b / B, (b + 1) / B)`` of
    ``[0, 1)`` where that number cannot change (none of ``cdf`` inside it) answers
    from a table, the others by ``searchsorted``: the same integers.
    """

    def __init__(self, share: np.ndarray) -> None:
        cdf = np.asarray(share, dtype=float).cumsum()
        cdf /= cdf[-1]
        self.cdf = cdf
        edges = np.arange(_AREA_BUCKETS + 1, dtype=float) / _AREA_BUCKETS
        #: Per bucket: the index at its lower end, and at (just below) its upper end.
        self.low = cdf.searchsorted(edges[:-1], side="right")
        self.high = cdf.searchsorted(edges[1:], side="left")

    def regions(self, u: np.ndarray) -> np.ndarray:
        """``cdf.searchsorted(u, side="right")`` of draws ``u`` in [0, 1)."""
        bucket = (u * _AREA_BUCKETS).astype(np.int64)
        out = self.low[bucket]
        open_ = np.flatnonzero(out != self.high[bucket])
        if len(open_):
            out[open_] = self.cdf.searchsorted(u[open_], side="right")
        return out


@dataclass(frozen=True)
class _Setup:
    """What the draws of :func:`select_candidates` read off a region set's polygons."""

    geoms: np.ndarray  # (r,) the regions' polygons (objects)
    inside: _Inside  # their inside test
    usable: np.ndarray  # (r,) bool: not empty, area > 0
    area: np.ndarray  # (r,)
    bounds: np.ndarray  # (r, 4) shapely.bounds
    boxes: list[Any]  # bounds as lists of floats
    normals: np.ndarray  # (r, 3) outward normal of each region's face


#: Per region set, per compiled-or-not (:class:`_Inside` reads the switch when made):
#: its :class:`_Setup`, made once. The screen and the fill-in of an initial grasp
#: draw in the same regions, and a region set lives as long as its plan needs it.
_SETUPS: weakref.WeakKeyDictionary[RegionSet, dict[bool, _Setup]] = weakref.WeakKeyDictionary()


def _setup(regions: RegionSet) -> _Setup:
    """The :class:`_Setup` of ``regions`` (kept while the region set lives)."""
    jit = compiled("_sets_jit") is not None
    per = _SETUPS.setdefault(regions, {})
    hit = per.get(jit)
    if hit is not None:
        return hit
    geoms = np.array([r.polygon for r in regions.regions], dtype=object)
    # Each region's emptiness, area and box from one shapely call each (the
    # values _sample_polygon reads off the polygon one by one).
    usable = ~shapely.is_empty(geoms)
    area = shapely.area(geoms)
    usable[usable] = area[usable] > 0.0
    bounds = shapely.bounds(geoms)
    faces = regions.polyhedron.faces
    normals = np.array(
        [np.asarray(faces[r.face].normal, dtype=float) for r in regions.regions], dtype=float
    ).reshape(-1, 3)
    for a in (usable, area, bounds, normals):
        a.flags.writeable = False
    hit = per[jit] = _Setup(geoms, _Inside(geoms), usable, area, bounds, bounds.tolist(), normals)
    return hit


class _Inside:
    """Whether points lie inside polygons of an array ``geoms`` (shapely polygons).

    The compiled even-odd counts of :mod:`handgrasp._sets_jit` over the rings of
    every polygon, read once (:func:`~handgrasp.region_sets.ring_arrays`), where
    numba is installed; else GEOS's ``contains_xy``. The two differ only on the
    boundary, which uniform draws miss.
    """

    def __init__(self, geoms: np.ndarray) -> None:
        self.geoms = geoms
        self.kernel = compiled("_sets_jit")
        self.rings = ring_arrays(geoms) if self.kernel is not None and len(geoms) else None

    def first(self, index: int, xs: np.ndarray, ys: np.ndarray, limit: int) -> np.ndarray:
        """Mask (m,) of the points (``xs[i]``, ``ys[i]``) inside ``geoms[index]``, the
        first ``limit`` of them at least: compiled, the test stops at the
        ``limit``-th point inside (the rest False); GEOS tests them all."""
        if self.rings is None or self.kernel is None:
            return shapely.contains_xy(self.geoms[index], xs, ys)  # type: ignore[no-any-return]
        coords, ring_start, geom_ring = self.rings
        return self.kernel.first_in_rings(  # type: ignore[no-any-return]
            coords, ring_start, geom_ring, int(index), xs, ys, int(limit)
        )

    def __call__(self, owner: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Mask (m,): ``xy[i]`` (m, 2) inside ``geoms[owner[i]]``."""
        if self.rings is None or self.kernel is None or not len(owner):
            return shapely.contains_xy(self.geoms[owner], xy[:, 0], xy[:, 1])  # type: ignore[no-any-return]
        coords, ring_start, geom_ring = self.rings
        return self.kernel.points_in_rings(  # type: ignore[no-any-return]
            coords, ring_start, geom_ring, np.ascontiguousarray(owner, dtype=np.int64),
            np.ascontiguousarray(xy, dtype=float),
        )  # fmt: skip


def _sample_polygon(
    polygon: Any, n: int, rng: np.random.Generator, inside: tuple[_Inside, int] | None = None
) -> np.ndarray:
    """Up to ``n`` uniform points inside a polygon (rejection sampling).

    ``inside`` (optional): an :class:`_Inside` of polygons that holds this one,
    and its index there (default: one made for this polygon).
    """
    if polygon.is_empty or polygon.area <= 0.0:
        return np.zeros((0, 2))
    test, index = (_Inside(np.array([polygon], dtype=object)), 0) if inside is None else inside
    return _draw(polygon.bounds, polygon.area, n, rng, test, index)


def _draw(
    box: Any, area: float, n: int, rng: np.random.Generator, test: _Inside, index: int
) -> np.ndarray:
    """:func:`_sample_polygon` of ``test.geoms[index]`` (area > 0, bounds ``box``).

    Rounds of ``k`` uniform points in the box (x then y from ``rng``), the
    points inside kept in order, until ``n``; only the first ``n`` inside
    are needed, so the inside test of a round may stop there (:meth:`_Inside.first`).
    """
    minx, miny, maxx, maxy = box
    fill = area / max((maxx - minx) * (maxy - miny), 1e-300)
    k = math.ceil(2 * n / max(fill, 1e-3))
    parts: list[np.ndarray] = []
    got = 0
    for _ in range(8):
        xs, ys = rng.uniform(minx, maxx, k), rng.uniform(miny, maxy, k)
        hit = test.first(index, xs, ys, n - got)
        if hit.any():
            parts.append(np.column_stack([xs[hit], ys[hit]]))
            got += len(parts[-1])
        if got >= n:
            break
    if not parts:
        return np.zeros((0, 2))
    return np.vstack(parts)[:n]
