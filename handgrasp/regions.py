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

Polygons. Every set above is convex (a section of a convex cone, or of a line
plus a cone, by the face plane). Each is approximated from *inside* by the
convex hull of boundary points found along rays from an interior point, with
chords refined until they are within ``tolerance`` of the true boundary (the
boundary radius along a ray is solved in closed form for the cone and line
sets and kept only when the oracle confirms it, else searched with the
oracle); so a
point strictly inside a returned region satisfies the certificates exactly,
whatever the approximation. Regions are then intersected with the face,
which may be non-convex and have holes.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
from shapely.geometry.base import BaseGeometry

from handgrasp._validate import as_mu, as_points, as_positive
from handgrasp.closure import force_closure
from handgrasp.cones import direction_in_cone
from handgrasp.exceptions import NotForceClosureError
from handgrasp.polyhedron import Contacts, Polyhedron

#: Default approximation bound, as a fraction of the object size (bounding-box diagonal).
DEFAULT_TOLERANCE = 1e-3
_RAYS = 20
_BISECTION_STEPS = 15
#: Probes per ray and search round in ``_boundary_radius``: 2**_SPLIT_BITS intervals.
_SPLIT_BITS = 3
_SPLIT = 2**_SPLIT_BITS
#: Relative margin of an analytic boundary radius (confirmed by the oracle).
_ANALYTIC_EPS = 1e-9
_REFINE_ROUNDS = 6

# Kinds of convex set (the oracle each one uses).
_CONE, _RAY_POS, _RAY_NEG, _LINE, _CHAIN = 0, 1, 2, 3, 4
_CHAIN_CONES = 3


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

    @property
    def area(self) -> float:
        """Area [m^2]."""
        return float(self.polygon.area)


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

    def lift_at(self, points: npt.ArrayLike, faces: npt.ArrayLike) -> list[tuple[int, ...]]:
        """The promised lift set at each point (union over the regions holding it).

        Points on the boundary of a region do not count as inside it.
        """
        pts = as_points("points", points)
        face_idx = np.asarray(faces, dtype=int).reshape(-1)
        out: list[set[int]] = [set() for _ in range(len(pts))]
        for region in self.regions:
            sel = np.flatnonzero(face_idx == region.face)
            if not len(sel):
                continue
            uv = self.polyhedron.faces[region.face].to_plane(pts[sel])
            inside = shapely.contains_xy(region.polygon, uv[:, 0], uv[:, 1])
            for k in sel[inside]:
                out[k].update(region.lift)
        return [tuple(sorted(s)) for s in out]

    def polygons_3d(self, region: Region) -> list[dict[str, Any]]:
        """The region's polygons as 3-D point lists (regions JSON layout)."""
        face = self.polyhedron.faces[region.face]
        geoms = getattr(region.polygon, "geoms", [region.polygon])
        out = []
        for g in geoms:
            if g.is_empty or g.geom_type != "Polygon":
                continue
            out.append(
                {
                    "exterior": face.from_plane(np.asarray(g.exterior.coords)[:-1]).tolist(),
                    "holes": [
                        face.from_plane(np.asarray(h.coords)[:-1]).tolist() for h in g.interiors
                    ],
                }
            )
        return out

    def to_json(self, candidates: Iterable[Any] = ()) -> dict[str, Any]:
        """The ``handgrasp.regions/1`` document (DESIGN.md)."""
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
                    "polygons": self.polygons_3d(r),
                    "area": r.area,
                }
                for r in self.regions
            ],
            "candidates": [cand.to_json() for cand in candidates],
            "tolerance": self.tolerance,
            "initial_margin_rad": self.initial_margin,
        }


# --------------------------------------------------------------------------- #
# Oracles: membership of points X (n, 3) in the convex sets, row-wise params.
# --------------------------------------------------------------------------- #


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _cone_line_roots(
    point: np.ndarray, direction: np.ndarray, apex: np.ndarray, axis: np.ndarray, cos2: float
) -> tuple[np.ndarray, ...]:
    """The quadratic of ``point + t d`` (d normalised) against the double cone.

    ``Q(t) = ((w + t d).u)^2 - cos2 |w + t d|^2`` with ``w = point - apex``;
    returns (du, wu, qa, qc, disc, t_lo, t_hi), the roots sorted.
    """
    d = direction / np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-300)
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


def _ray_meets_cone(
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


def _line_meets_cone(
    point: np.ndarray, direction: np.ndarray, apex: np.ndarray, axis: np.ndarray, cos2: float
) -> np.ndarray:
    """Lines meeting open cones: ``_ray_meets_cone`` for d or for -d, in one pass.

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


def _chain_member(x: np.ndarray, chain: np.ndarray, cos2: float) -> np.ndarray:
    """``exists t in (t_min, t_max)``: ``w_j(t) = c_j + s_j x + t (d_j + g_j x)`` in cone j.

    ``chain`` rows hold, per cone j: c (3), s (1), d (3), g (1), axis (3); then
    t_min, t_max. This one oracle expresses the parallel-force and concurrent
    certificates.
    """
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


def _chain_row(
    cones: list[tuple[np.ndarray, float, np.ndarray, float, np.ndarray]], t_min: float, t_max: float
) -> np.ndarray:
    """Pack up to three cones (c, s, d, g, axis) of a chain certificate; unused cones are void."""
    row = np.zeros(11 * _CHAIN_CONES + 2)
    for j in range(_CHAIN_CONES):
        blk = row[11 * j : 11 * (j + 1)]
        if j < len(cones):
            c, sc, d, g, k = cones[j]
            blk[0:3], blk[3], blk[4:7], blk[7], blk[8:11] = c, sc, d, g, k
        else:
            # A void cone: w = (0,0,1) static, axis +z: always inside.
            blk[2], blk[10] = 1.0, 1.0
    row[-2], row[-1] = t_min, t_max
    return row


@dataclass
class _SetSpecs:
    """Convex sets on face planes, as parallel arrays (one row per set)."""

    kind: list[int] = field(default_factory=list)
    face: list[int] = field(default_factory=list)
    p: list[np.ndarray] = field(default_factory=list)  # apex / ray origin / line point
    q: list[np.ndarray] = field(default_factory=list)  # cone axis / cone apex / line direction
    r: list[np.ndarray] = field(default_factory=list)  # -, cone axis, cone axis
    hint: list[np.ndarray | None] = field(default_factory=list)  # a likely interior point
    chain: list[np.ndarray | None] = field(default_factory=list)  # _CHAIN parameters

    def add(
        self,
        kind: int,
        face: int,
        p: np.ndarray,
        q: np.ndarray,
        r: np.ndarray | None = None,
        hint: np.ndarray | None = None,
        chain: np.ndarray | None = None,
    ) -> int:
        self.chain.append(chain)
        self.kind.append(kind)
        self.face.append(face)
        self.p.append(p)
        self.q.append(q)
        self.r.append(np.zeros(3) if r is None else r)
        self.hint.append(hint)
        return len(self.kind) - 1


# --------------------------------------------------------------------------- #
# Inner polygons of convex sets by ray casting.
# --------------------------------------------------------------------------- #


class _SetBatch:
    """The convex sets of one construction, with vectorised membership."""

    def __init__(self, poly: Polyhedron, specs: _SetSpecs, alpha: float, tol: float) -> None:
        n = len(specs.kind)
        self.n = n
        self.alpha = alpha
        self.tol = tol
        faces = [poly.faces[f] for f in specs.face]
        self.kind = np.array(specs.kind, dtype=int)
        self.p, self.q, self.r = (np.array(v).reshape(n, 3) for v in (specs.p, specs.q, specs.r))
        width = 11 * _CHAIN_CONES + 2
        self.chain = np.array(
            [c if c is not None else np.zeros(width) for c in specs.chain]
        ).reshape(n, width)
        self.origin = np.array([f.origin for f in faces]).reshape(n, 3)
        self.axes = np.array([f.axes for f in faces]).reshape(n, 2, 3)
        self.normal = np.array([f.normal for f in faces]).reshape(n, 3)
        bounds = np.array([f.polygon.bounds for f in faces]).reshape(n, 4)
        pad = 2.0 * tol
        self.lo_box, self.hi_box = bounds[:, :2] - pad, bounds[:, 2:] + pad
        self.faces = faces
        self.hints = specs.hint
        #: Face samples, computed once per face of this construction.
        self.samples = {f.index: _face_samples(f) for f in {f.index: f for f in faces}.values()}

    def member(self, idx: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """Membership of face-frame points ``uv`` (m, 2) in the sets ``idx`` (m,).

        Dispatched by kind, so that each kind's parameters are gathered only
        for its own rows.
        """
        x = self.origin[idx] + np.einsum("mk,mkj->mj", uv, self.axes[idx])
        kind = self.kind[idx]
        if len(idx) and bool((kind == kind[0]).all()):
            return self._member_kind(int(kind[0]), x, idx)
        out = np.zeros(len(idx), dtype=bool)
        for k in np.unique(kind):
            rows = np.flatnonzero(kind == k)
            out[rows] = self._member_kind(int(k), x[rows], idx[rows])
        return out

    def analytic_radius(self, sets: np.ndarray, c: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Proposed boundary radius along face-frame rays ``c + r e`` (NaN: none).

        For ``_CONE`` the points inside are ``Q(r) > 0`` with Q the cone's
        quadratic form along the ray; for ``_LINE`` (the line P + t q meets the
        cone at X) Q maximised over t is again a quadratic in r. Starting
        inside, the first positive root is the boundary. Only a proposal:
        ``_boundary_radius`` confirms it with the oracle.
        """
        out = np.full(len(sets), np.nan)
        kind = self.kind[sets]
        cos2 = math.cos(self.alpha) ** 2
        x0 = self.origin[sets] + np.einsum("mk,mkj->mj", c, self.axes[sets])
        e3 = np.einsum("mk,mkj->mj", e, self.axes[sets])
        m = kind == _CONE
        if m.any():
            k = self.q[sets[m]]
            w, d = x0[m] - self.p[sets[m]], e3[m]
            kw, kd = _dot(k, w), _dot(k, d)
            qa = kd * kd - cos2 * _dot(d, d)
            qb = 2.0 * (kw * kd - cos2 * _dot(w, d))
            qc = kw * kw - cos2 * _dot(w, w)
            out[m] = _first_positive_root(qa, qb, qc)
        m = kind == _LINE
        if m.any():
            sel = sets[m]
            k = -self.normal[sel] * self.r[sel][:, :1]
            q, w, d = self.q[sel], self.p[sel] - x0[m], e3[m]

            def form(x: np.ndarray, y: np.ndarray) -> np.ndarray:
                return _dot(k, x) * _dot(k, y) - cos2 * _dot(x, y)

            a = form(q, q)
            with np.errstate(divide="ignore", invalid="ignore"):
                b, cq = form(q, d) / a, form(q, w) / a
                # v = w + t q - r d; Q maximised over t (a < 0) at
                # t = (r b - cq) a / a: Q = a t^2 - 2 t (r (qMd) - qMw) + ...
                qa = form(d, d) - b * b * a
                qb = -2.0 * (form(d, w) - b * cq * a)
                qc = form(w, w) - cq * cq * a
                root = _first_positive_root(qa, qb, qc)
            out[m] = np.where(a < 0.0, root, np.nan)
        return out

    def _member_kind(self, k: int, x: np.ndarray, sel: np.ndarray) -> np.ndarray:
        cos2 = math.cos(self.alpha) ** 2
        p = self.p[sel]
        if k == _CONE:
            return direction_in_cone(x - p, self.q[sel], self.alpha)
        if k == _RAY_POS:
            return _ray_meets_cone(p, x - p, self.q[sel], self.r[sel], cos2)
        if k == _RAY_NEG:
            return _ray_meets_cone(p, p - x, self.q[sel], self.r[sel], cos2)
        if k == _LINE:
            axis = -self.normal[sel] * self.r[sel][:, :1]
            return _line_meets_cone(p, self.q[sel], x, axis, cos2)
        if k == _CHAIN:
            return _chain_member(x, self.chain[sel], cos2)
        return np.zeros(len(x), dtype=bool)

    def sample_membership(self) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
        """Membership of each set's face samples, and an interior point per set.

        Returns (inside per set over its face's samples, centre (n, 2), found (n,)).
        """
        n = self.n
        samples = [self.samples[f.index] for f in self.faces]
        counts = np.array([len(s) for s in samples], dtype=int)
        idx = np.repeat(np.arange(n), counts)
        uv = np.vstack(samples) if n else np.zeros((0, 2))
        inside = self.member(idx, uv) if n else np.zeros(0, dtype=bool)
        per_set = np.split(inside, np.cumsum(counts)[:-1]) if n else []
        centre = np.zeros((n, 2))
        found = np.zeros(n, dtype=bool)
        with_hint = np.array([h is not None for h in self.hints], dtype=bool)
        if with_hint.any():
            hi_idx = np.flatnonzero(with_hint)
            hint_xyz = np.array([np.asarray(self.hints[i], dtype=float).reshape(3) for i in hi_idx])
            # Face.to_plane, batched: (x - origin) in the face's (u, v) axes.
            huv = np.einsum("mj,mkj->mk", hint_xyz - self.origin[hi_idx], self.axes[hi_idx])
            in_box = np.all((huv > self.lo_box[hi_idx]) & (huv < self.hi_box[hi_idx]), axis=1)
            ok = self.member(hi_idx, huv) & in_box
            centre[hi_idx[ok]] = huv[ok]
            found[hi_idx[ok]] = True
        sums = np.zeros((n, 2))
        np.add.at(sums, idx[inside], uv[inside])
        hits = np.bincount(idx[inside], minlength=n)
        use = ~found & (hits > 0)
        centre[use] = sums[use] / hits[use, None]
        found |= use
        # The mean of inside samples of a convex set is inside it; check anyway.
        ok_idx = np.flatnonzero(found)
        if len(ok_idx):
            good = self.member(ok_idx, centre[ok_idx])
            found[ok_idx[~good]] = False
        return per_set, centre, found

    def polygons(self, live: np.ndarray, centre: np.ndarray) -> list[BaseGeometry]:
        """Convex inner polygons of the sets ``live`` (others are left empty)."""
        return _ray_cast_polygons(self, live, centre)


def _ray_cast_polygons(
    batch: _SetBatch, live: np.ndarray, centre: np.ndarray
) -> list[BaseGeometry]:
    n, tol = batch.n, batch.tol
    lo_box, hi_box, member = batch.lo_box, batch.hi_box, batch.member
    analytic = batch.analytic_radius
    empty = shapely.Polygon()  # immutable: one shared empty geometry
    result: list[BaseGeometry] = [empty] * n
    if not len(live):
        return result
    theta = np.linspace(0.0, 2.0 * math.pi, _RAYS, endpoint=False)
    ray_set = np.repeat(live, _RAYS)
    ray_ang = np.tile(theta, len(live))
    radius = _boundary_radius(ray_set, ray_ang, centre, lo_box, hi_box, member, analytic)
    # Refine: split every chord whose middle is farther than tol from the
    # boundary. A chord once found good is not checked again; ``checked``
    # holds, per ray, the angle of the successor it was checked against.
    checked = np.full(len(ray_set), np.nan)
    for _ in range(_REFINE_ROUNDS):
        order = np.lexsort((ray_ang, ray_set))
        ray_set, ray_ang, radius = ray_set[order], ray_ang[order], radius[order]
        checked = checked[order]
        nxt = np.arange(len(ray_set)) + 1
        last = np.r_[ray_set[1:] != ray_set[:-1], True]
        first_of = np.searchsorted(ray_set, ray_set, side="left")
        nxt = np.where(last, first_of, nxt)
        a0, a1 = ray_ang, ray_ang[nxt] + np.where(last, 2.0 * math.pi, 0.0)
        todo = np.flatnonzero(~(checked == a1))
        if not len(todo):
            break
        c_todo = centre[ray_set[todo]]
        v0 = c_todo + radius[todo, None] * np.column_stack([np.cos(a0[todo]), np.sin(a0[todo])])
        v1 = c_todo + radius[nxt[todo], None] * np.column_stack(
            [np.cos(a1[todo]), np.sin(a1[todo])]
        )
        d = 0.5 * (v0 + v1) - c_todo
        mid_ang = np.arctan2(d[:, 1], d[:, 0]) % (2.0 * math.pi)
        mid_r = np.linalg.norm(d, axis=1)
        b_r = _boundary_radius(ray_set[todo], mid_ang, centre, lo_box, hi_box, member, analytic)
        bad = b_r - mid_r > tol
        checked[todo[~bad]] = a1[todo[~bad]]
        new_set = ray_set[todo[bad]]
        ray_set = np.r_[ray_set, new_set]
        ray_ang = np.r_[ray_ang, mid_ang[bad]]
        radius = np.r_[radius, b_r[bad]]
        checked = np.r_[checked, np.full(len(new_set), np.nan)]
        if not bad.any():
            break
    order = np.lexsort((ray_ang, ray_set))
    ray_set, ray_ang, radius = ray_set[order], ray_ang[order], radius[order]
    pts = centre[ray_set] + radius[:, None] * np.column_stack([np.cos(ray_ang), np.sin(ray_ang)])
    splits = np.flatnonzero(np.diff(ray_set)) + 1
    for set_id, chunk in zip(ray_set[np.r_[0, splits]], np.split(pts, splits), strict=True):
        hull = shapely.MultiPoint(chunk).convex_hull
        if hull.geom_type == "Polygon" and hull.area > 0.0:
            result[int(set_id)] = hull
    return result


def _boundary_radius(
    ray_set: np.ndarray,
    ang: np.ndarray,
    centre: np.ndarray,
    lo_box: np.ndarray,
    hi_box: np.ndarray,
    member: Any,
    analytic: Any = None,
) -> np.ndarray:
    """Largest radius along each ray that is still inside its set (and its box).

    ``analytic(ray_set, c, e)`` may propose the exact boundary radius (NaN
    where it has none); a proposal r is used as ``r (1 - _ANALYTIC_EPS)`` only
    when the oracle accepts that point and rejects ``r (1 + _ANALYTIC_EPS)``
    (or the box), which by convexity pins the boundary between the two. Rays
    whose proposal the oracle does not confirm are searched as before.
    """
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    c = centre[ray_set]
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(
            e[:, 0] > 0,
            (hi_box[ray_set, 0] - c[:, 0]) / e[:, 0],
            np.where(e[:, 0] < 0, (lo_box[ray_set, 0] - c[:, 0]) / e[:, 0], np.inf),
        )
        ty = np.where(
            e[:, 1] > 0,
            (hi_box[ray_set, 1] - c[:, 1]) / e[:, 1],
            np.where(e[:, 1] < 0, (lo_box[ray_set, 1] - c[:, 1]) / e[:, 1], np.inf),
        )
    r_box = np.maximum(np.minimum(tx, ty), 0.0)
    at_box = member(ray_set, c + r_box[:, None] * e)
    lo = np.zeros(len(ray_set))
    hi = r_box.copy()
    todo = np.flatnonzero(~at_box)
    if analytic is not None and len(todo):
        cand = analytic(ray_set[todo], c[todo], e[todo])
        ok = np.isfinite(cand) & (cand > 0.0) & (cand < r_box[todo])
        if ok.any():
            t_ok = todo[ok]
            r_in = cand[ok] * (1.0 - _ANALYTIC_EPS)
            r_out = np.minimum(cand[ok] * (1.0 + _ANALYTIC_EPS), r_box[t_ok])
            both = member(
                np.r_[ray_set[t_ok], ray_set[t_ok]],
                np.vstack([c[t_ok] + r_in[:, None] * e[t_ok], c[t_ok] + r_out[:, None] * e[t_ok]]),
            )
            good = both[: len(t_ok)] & ~both[len(t_ok) :]
            lo[t_ok[good]] = r_in[good]
            done = np.zeros(len(ray_set), dtype=bool)
            done[t_ok[good]] = True
            todo = todo[~done[todo]]
    # Along a ray from an interior point, membership of a convex set is an
    # interval [0, R): search (lo, hi) with _SPLIT - 1 points per ray and per
    # round (the same resolution as _BISECTION_STEPS halvings, in fewer calls
    # to the oracle); lo is always a point the oracle accepted (or the centre).
    frac = np.arange(1, _SPLIT) / _SPLIT
    if len(todo):
        sets_t, c_t, e_t = ray_set[todo], c[todo], e[todo]
        rep_sets = np.repeat(sets_t, _SPLIT - 1)
        rep_c, rep_e = np.repeat(c_t, _SPLIT - 1, axis=0), np.repeat(e_t, _SPLIT - 1, axis=0)
        lo_t, hi_t = lo[todo], hi[todo]
        for _ in range(-(-_BISECTION_STEPS // _SPLIT_BITS)):
            step = hi_t - lo_t
            probe = lo_t[:, None] + step[:, None] * frac[None, :]
            ins = member(rep_sets, rep_c + probe.reshape(-1, 1) * rep_e).reshape(-1, _SPLIT - 1)
            # Number of accepted probes from the bottom (membership is monotone
            # along the ray; count only the leading run to stay safe).
            n_in = np.cumprod(ins, axis=1).sum(axis=1)
            new_lo = np.where(n_in > 0, probe[np.arange(len(todo)), np.maximum(n_in - 1, 0)], lo_t)
            hi_t = np.where(
                n_in < _SPLIT - 1, probe[np.arange(len(todo)), np.minimum(n_in, _SPLIT - 2)], hi_t
            )
            lo_t = new_lo
        lo[todo] = lo_t
    return np.where(at_box, r_box, lo)


def _first_positive_root(qa: np.ndarray, qb: np.ndarray, qc: np.ndarray) -> np.ndarray:
    """Smallest root r > 0 of ``qa r^2 + qb r + qc`` (inf if none; NaN if degenerate)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = qb * qb - 4.0 * qa * qc
        sq = np.sqrt(np.maximum(disc, 0.0))
        r1 = (-qb - sq) / (2.0 * qa)
        r2 = (-qb + sq) / (2.0 * qa)
        lin = -qc / qb
        big = np.inf
        pos1 = np.where(r1 > 0.0, r1, big)
        pos2 = np.where(r2 > 0.0, r2, big)
        quad = np.where(disc >= 0.0, np.minimum(pos1, pos2), big)
        out = np.where(qa != 0.0, quad, np.where(lin > 0.0, lin, big))
    return np.where(np.isfinite(qa) & np.isfinite(qb) & np.isfinite(qc), out, np.nan)


def _face_samples(face: Any) -> np.ndarray:
    """Points of a face (2-D frame) to look for interior points of sets: a 12 x 12
    grid over its bounding box, kept where inside, and one representative point."""
    minx, miny, maxx, maxy = face.polygon.bounds
    g = np.linspace(0.0, 1.0, 14)[1:-1]
    ga, gb = np.meshgrid(minx + g * (maxx - minx), miny + g * (maxy - miny), indexing="ij")
    grid = np.column_stack([ga.ravel(), gb.ravel()])
    inside = shapely.contains_xy(face.polygon, grid[:, 0], grid[:, 1])
    rep = face.polygon.representative_point()
    return np.vstack([grid[inside], [[rep.x, rep.y]]])


# --------------------------------------------------------------------------- #
# The construction.
# --------------------------------------------------------------------------- #


def contact_regions(
    polyhedron: Polyhedron,
    contacts: npt.ArrayLike,
    mu: float,
    *,
    tolerance: float | None = None,
    completion: bool = True,
) -> RegionSet:
    """Regions of the object's faces for a fourth finger (paper §II-B plus completion).

    Parameters
    ----------
    polyhedron : Polyhedron
        The object.
    contacts : array-like, shape (3, 3)
        The initial three contacts [m]; snapped onto the surface.
    mu : float
        Friction coefficient.
    tolerance : float, optional
        Approximation bound of the conic boundaries [m]; default
        ``DEFAULT_TOLERANCE`` times the object size. Regions always lie inside
        the true sets, so soundness does not depend on it.
    completion : bool
        Also compute the completion regions (C1 pairs inside the initial grasp
        and mixed certificates).

    Raises:
        ContactOffSurfaceError: a contact is not on the surface.
        DegenerateContactsError: coincident or collinear contacts.
        NotForceClosureError: the initial grasp is not force closure.
        InvalidFrictionError, ShapeError, NonFiniteInputError: bad input.
    """
    t0 = time.perf_counter()
    mu = as_mu(mu)
    alpha = math.atan(mu)
    snapped = polyhedron.snap(as_points("contacts", contacts, 3))
    pts, nrm = snapped.points, snapped.normals
    initial = force_closure(pts, nrm, mu)
    if not initial.is_force_closure:
        raise NotForceClosureError(initial.margin, mu, initial.min_mu)
    tol = (
        DEFAULT_TOLERANCE * polyhedron.size
        if tolerance is None
        else as_positive("tolerance", tolerance)
    )
    u = -nrm
    face_normals = polyhedron.normals
    cos_2a = math.cos(min(2.0 * alpha, math.pi))

    # A pair is antipodal when its segment lies inside both cones, pushing the
    # contacts towards each other (+1) or apart (-1, e.g. two fingers spreading
    # inside a hole); either way a small force at a third contact whose cone
    # (or its mirror image through the apex: that force then has the other
    # sign) meets the pair's line completes an FC internal force.
    def orientation(a: int, b: int) -> int:
        d = pts[b] - pts[a]
        if direction_in_cone(d, u[a], alpha) and direction_in_cone(-d, u[b], alpha):
            return 1
        if direction_in_cone(-d, u[a], alpha) and direction_in_cone(d, u[b], alpha):
            return -1
        return 0

    antipodal = {(a, b): orientation(a, b) for a, b in itertools.combinations(range(3), 2)}
    # P_a inside the double cone at P_b: every line through P_a meets it (case 3.1).
    inside = {
        (a, b): bool(
            direction_in_cone(pts[a] - pts[b], u[b], alpha)
            or direction_in_cone(pts[b] - pts[a], u[b], alpha)
        )
        for a in range(3)
        for b in range(3)
        if a != b
    }

    specs = _SetSpecs()
    # Certificate pieces per face: cert[(l, a, b)] for triple (a, b, X) with the
    # compressive pair (a, X) (the paper's); xcert with the pair (a, X) spread
    # apart; qcert[(l, a, b)] with the pair (a, b).
    cert: dict[tuple[int, int, int], list[list[int]]] = {}
    xcert: dict[tuple[int, int, int], list[list[int]]] = {}
    qcert: dict[tuple[int, int, int], list[list[int]]] = {}
    chains: dict[tuple[int, int], list[list[int]]] = {}
    whole = -1  # marker for "no constraint" (every line through P_a meets C_b)
    for l_idx, face in enumerate(polyhedron.faces):
        nl = face_normals[l_idx]
        for a in range(3):
            # Step 1 (gamma test): X - P_a must be within alpha of both u_a and
            # n_l (or of both -u_a and -n_l for a pair spread apart).
            if float(nl @ u[a]) <= cos_2a:
                continue
            if abs(float(nl @ pts[a]) - face.offset) < 1e-12 * polyhedron.size:
                continue  # P_a on this face's plane: X - P_a parallel to it
            # C_fo (X - P_a within alpha of o n_l) cuts the face plane in a disk
            # about the foot of P_a: skip the orientation if it misses the face.
            orients = tuple(
                o
                for o in ((1.0, -1.0) if completion else (1.0,))
                if _disk_meets_face(face, pts[a], o, alpha)
            )
            if not orients:
                continue
            ko = {
                o: (
                    specs.add(
                        _CONE, l_idx, pts[a], o * u[a], hint=_axis_hit(pts[a], o * u[a], face)
                    ),
                    specs.add(_CONE, l_idx, pts[a], o * nl, hint=_axis_hit(pts[a], o * nl, face)),
                )
                for o in orients
            }
            for b in range(3):
                if b == a:
                    continue
                if inside[(a, b)]:
                    m_ids = [whole]
                else:
                    m_ids = []
                    for sb in (1.0, -1.0):
                        far = pts[b] + sb * u[b] * polyhedron.size - pts[a]
                        m_ids += [
                            specs.add(
                                _RAY_POS,
                                l_idx,
                                pts[a],
                                pts[b],
                                sb * u[b],
                                hint=_axis_hit(pts[a], far, face),
                            ),
                            specs.add(
                                _RAY_NEG,
                                l_idx,
                                pts[a],
                                pts[b],
                                sb * u[b],
                                hint=_axis_hit(pts[a], -far, face),
                            ),
                        ]
                for o, (k_id, o_id) in ko.items():
                    target = cert if o > 0 else xcert
                    target[(l_idx, a, b)] = [[k_id, o_id, m] for m in m_ids]
        if completion:
            face_centre = face.centroid()
            for c in range(3):
                a, b = (x for x in range(3) if x != c)
                ids = [
                    specs.add(_CHAIN, l_idx, pts[a], pts[b], chain=row, hint=face_centre[None])
                    for row in _chain_certificates(pts[a], pts[b], u[a], u[b], face, alpha)
                ]
                chains[(l_idx, c)] = [[i] for i in ids]
            for (a, b), orient in antipodal.items():
                if orient:
                    hint = face_centre
                    q_ids = [
                        [
                            specs.add(
                                _LINE,
                                l_idx,
                                pts[a],
                                pts[b] - pts[a],
                                np.array([sx, 0.0, 0.0]),
                                hint=hint,
                            )
                        ]
                        for sx in (1.0, -1.0)
                    ]
                    qcert[(l_idx, a, b)] = q_ids
                    qcert[(l_idx, b, a)] = q_ids
    batch = _SetBatch(polyhedron, specs, alpha, tol)
    sample_in, centre, found = batch.sample_membership()
    needed = _needed_sets(batch, cert, xcert, qcert, chains, sample_in, found, specs.face)
    polys = batch.polygons(np.flatnonzero(needed), centre)

    # Certificates share their leading sets (K_a, O_a): intersections are
    # memoised by the prefix of set ids (the sets of a face are its own).
    prefix: dict[tuple[int, ...], BaseGeometry] = {}

    def geom(ids: list[int], face_poly: BaseGeometry) -> BaseGeometry:
        g = face_poly
        key: tuple[int, ...] = ()
        for i in ids:
            if i == whole:
                continue
            key = (*key, i)
            hit = prefix.get(key)
            if hit is None:
                hit = polys[i] if polys[i].is_empty else g.intersection(polys[i])
                prefix[key] = hit
            g = hit
            if g.is_empty:
                break
        return g

    regions: list[Region] = []
    for l_idx, face in enumerate(polyhedron.faces):
        fp = face.polygon
        # F[c]: pieces certifying the triple without initial contact c, as
        # (geometry, is_paper_for_i) where i is the pair contact of the piece.
        pieces: dict[int, list[tuple[BaseGeometry, int | None]]] = {0: [], 1: [], 2: []}
        for c in range(3):
            a, b = (x for x in range(3) if x != c)
            for first, second in ((a, b), (b, a)):
                for ids in cert.get((l_idx, first, second), []):
                    g = geom(ids, fp)
                    if not g.is_empty:
                        pieces[c].append((g, first))
            others = (
                xcert.get((l_idx, a, b), [])
                + xcert.get((l_idx, b, a), [])
                + qcert.get((l_idx, a, b), [])
                + chains.get((l_idx, c), [])
            )
            for ids in others:
                g = geom(ids, fp)
                if not g.is_empty:
                    pieces[c].append((g, None))
        if sum(len(v) for v in pieces.values()) < 2:
            continue
        regions.extend(_decompose(l_idx, pieces, inside, completion, tol))
    # Deterministic order: face, then lift set, then source.
    regions.sort(key=lambda r: (r.face, len(r.lift), r.lift, r.source != "paper"))
    return RegionSet(
        polyhedron, snapped, mu, tol, tuple(regions), initial.margin, time.perf_counter() - t0
    )


#: Points z = A + t (B - A) from which concurrent-force certificates are built
#: (values outside (0, 1) would make the forces meet outside the triangle; on
#: the built-in objects they certified nothing the others did not).
_CONCURRENT_T = (1 / 4, 1 / 2, 3 / 4)


def _chain_certificates(
    pa: np.ndarray, pb: np.ndarray, ua: np.ndarray, ub: np.ndarray, face: Any, alpha: float
) -> list[np.ndarray]:
    """Chain certificates that the triple (A, B, X) is FC, X on a face with normal n.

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
    Each set is convex; z is sampled.
    """
    n = face.normal
    ux = -n
    zero = np.zeros(3)
    cos_2a = math.cos(min(2.0 * alpha, math.pi))

    def meet(axes: tuple[np.ndarray, ...]) -> bool:
        # Three cones of half-angle alpha share a direction only if every
        # two axes are closer than 2 alpha (a necessary test: it only prunes).
        return all(float(a @ b) > cos_2a for a, b in itertools.combinations(axes, 2))

    rows = []
    # w(t) = X - A + t (A - B), t in (0, 1): X middle; w(k) = X - B + k (B - A),
    # k > 1: A middle; w(k) = X - A + k (A - B), k > 1: B middle.
    for base, step, axes, t0, t1 in (
        (pa, pa - pb, (ua, ub, -ux), 0.0, 1.0),
        (pb, pb - pa, (ub, ux, -ua), 1.0, np.inf),
        (pa, pa - pb, (ua, ux, -ub), 1.0, np.inf),
    ):
        if not meet(axes):
            continue
        for sig in (1.0, -1.0):
            rows.append(_chain_row([(-base, 1.0, step, 0.0, sig * k) for k in axes], t0, t1))
    for t in _CONCURRENT_T:
        z = pa + t * (pb - pa)
        if not _disk_meets_face(face, z, 1.0, alpha):
            continue  # X - z cannot be inside the cone about n on this face
        # Barycentric signs of y = z + tau (X - z), tau in (0, 1): lambda_A has
        # the sign of 1 - t, lambda_B that of t; a negative one means that
        # force points from y back through its contact (A - y inside C_A).
        sa, sb = math.copysign(1.0, 1.0 - t), math.copysign(1.0, t)
        rows.append(
            _chain_row(
                [
                    (-z, 1.0, zero, 0.0, n),  # X - z inside the reversed cone at X
                    (z - pa, 0.0, -z, 1.0, sa * ua),  # sa (y - A) inside C_A
                    (z - pb, 0.0, -z, 1.0, sb * ub),  # sb (y - B) inside C_B
                ],
                0.0,
                1.0,
            )
        )
    return rows


def _needed_sets(
    batch: _SetBatch,
    cert: dict[tuple[int, int, int], list[list[int]]],
    xcert: dict[tuple[int, int, int], list[list[int]]],
    qcert: dict[tuple[int, int, int], list[list[int]]],
    chains: dict[tuple[int, int], list[list[int]]],
    sample_in: list[np.ndarray],
    found: np.ndarray,
    set_face: list[int],
) -> np.ndarray:
    """Sets worth polygonising: those in a certificate that shares face samples
    with a certificate of another triple (a region needs two certified triples).

    Among the completion certificates of one triple, one whose samples the
    certificates kept before it already hold is skipped too. This only skips work: parts
    of regions between samples can be missed (a completeness loss, measured
    by the coverage tests), never a point made unsound.
    """
    needed = np.zeros(len(found), dtype=bool)
    n_samples = {f: len(batch.samples[f]) for f in set(set_face)}
    for l_idx in sorted(n_samples):
        combos: dict[int, list[tuple[list[int], np.ndarray, bool]]] = {0: [], 1: [], 2: []}
        for c in range(3):
            a, b = (x for x in range(3) if x != c)
            paper = cert.get((l_idx, a, b), []) + cert.get((l_idx, b, a), [])
            rest = (
                xcert.get((l_idx, a, b), [])
                + xcert.get((l_idx, b, a), [])
                + qcert.get((l_idx, a, b), [])
                + chains.get((l_idx, c), [])
            )
            for ids, is_paper in [(x, True) for x in paper] + [(x, False) for x in rest]:
                real = [i for i in ids if i >= 0]
                if not all(found[i] for i in real):
                    continue
                m = np.ones(n_samples[l_idx], dtype=bool)
                for i in real:
                    m &= sample_in[i]
                if m.any():
                    combos[c].append((real, m, is_paper))
        union = {c: np.zeros(n_samples[l_idx], dtype=bool) for c in range(3)}
        for c in range(3):
            for _, m, _ in combos[c]:
                union[c] |= m
        for c in range(3):
            others = union[(c + 1) % 3] | union[(c + 2) % 3]
            # Greedy cover of the samples that matter: a certificate is kept
            # if it certifies a sample no kept one of this triple does (the
            # exact ones first, then the parallel and concurrent chains).
            # The paper's own certificates are always kept (each R_i needs its own).
            kept = np.zeros(n_samples[l_idx], dtype=bool)
            for ids, m, is_paper in combos[c]:
                gain = m & others & (~kept if not is_paper else True)
                if gain.any():
                    needed[ids] = True
                    kept |= m
    return needed


def _disk_meets_face(face: Any, apex: np.ndarray, sign: float, alpha: float) -> bool:
    """Whether ``{X on the face plane : X - apex within alpha of sign * n}`` meets the face.

    With the cone axis along the plane normal the section is exactly the open
    disk of radius ``h tan(alpha)`` about the foot of ``apex``, ``h`` the
    signed height of the plane above ``apex`` along ``sign * n``.
    """
    h = sign * (face.offset - float(face.normal @ apex))
    if h <= 0.0:
        return False
    foot = face.to_plane(apex)[0]
    radius = h * math.tan(alpha)
    # The face lies in its bounding box: a disk missing the box misses the face.
    minx, miny, maxx, maxy = face.polygon.bounds
    dx = max(minx - foot[0], 0.0, foot[0] - maxx)
    dy = max(miny - foot[1], 0.0, foot[1] - maxy)
    if dx * dx + dy * dy >= radius * radius:
        return False
    return bool(face.polygon.distance(shapely.Point(foot)) < radius)


def _axis_hit(apex: np.ndarray, direction: np.ndarray, face: Any) -> np.ndarray | None:
    """Where the ray ``apex + t d`` (t > 0) meets the face plane, if it does."""
    denom = float(face.normal @ direction)
    if abs(denom) < 1e-15:
        return None
    t = (face.offset - float(face.normal @ apex)) / denom
    if t <= 0.0:
        return None
    return (apex + t * direction)[None, :]


def _paper_case(i: int, inside: dict[tuple[int, int], bool]) -> str:
    j, k = (x for x in range(3) if x != i)
    in_j, in_k = inside[(i, j)], inside[(i, k)]
    return {(True, True): "3.1", (True, False): "3.2", (False, True): "3.3"}.get(
        (in_j, in_k), "3.4"
    )


def _decompose(
    face: int,
    pieces: dict[int, list[tuple[BaseGeometry, int | None]]],
    inside: dict[tuple[int, int], bool],
    completion: bool,
    tol: float,
) -> list[Region]:
    """Regions of one face: exact lift sets, split into paper and completion parts."""
    min_area = tol * tol
    # Paper R_i: pair (i, X) used for both triples without j and without k.
    paper: dict[int, BaseGeometry] = {}
    for i in range(3):
        j, k = (x for x in range(3) if x != i)
        gk = _union([g for g, first in pieces[k] if first == i])  # triple (i, j, X)
        gj = _union([g for g, first in pieces[j] if first == i])  # triple (i, k, X)
        paper[i] = gk.intersection(gj)
    if completion:
        full = {c: _union([g for g, _ in pieces[c]]) for c in range(3)}
    else:
        # Paper only: lift c is promised inside every R_i with i != c.
        full = {c: _union([paper[i] for i in range(3) if i != c]) for c in range(3)}
    out: list[Region] = []
    for lift in ((0, 1), (0, 2), (1, 2), (0, 1, 2)):
        g = full[lift[0]]
        for c in lift[1:]:
            g = g.intersection(full[c])
        for c in range(3):
            if c not in lift:
                g = g.difference(full[c])
        g = _clean(g, min_area)
        if g.is_empty:
            continue
        covered = shapely.Polygon()
        for i in range(3):
            j, k = (x for x in range(3) if x != i)
            if not {j, k} <= set(lift):
                continue
            part = _clean(g.intersection(paper[i]).difference(covered), min_area)
            if part.is_empty:
                continue
            out.append(Region(face, lift, "paper", _paper_case(i, inside), part))
            covered = covered.union(part)
        rest = _clean(g.difference(covered), min_area)
        if completion and not rest.is_empty:
            out.append(Region(face, lift, "completion", None, rest))
    return out


def _union(geoms: list[BaseGeometry]) -> BaseGeometry:
    if not geoms:
        return shapely.Polygon()
    if len(geoms) == 1:
        return geoms[0]
    return shapely.union_all(geoms)


def _clean(g: BaseGeometry, min_area: float) -> BaseGeometry:
    """Keep the polygonal parts of ``g`` with area above ``min_area``."""
    if g.is_empty:
        return shapely.Polygon()
    parts = [p for p in getattr(g, "geoms", [g]) if p.geom_type == "Polygon" and p.area > min_area]
    if not parts:
        return shapely.Polygon()
    if len(parts) == 1:
        return parts[0]
    return shapely.MultiPolygon(parts)
