"""Exact force closure for hard-finger frictional point contacts.

Model. Contact i at point ``p_i`` with outward unit normal ``n_i`` can push
with any force in the open Coulomb cone of half-angle ``alpha = atan(mu)``
about the inward normal ``u_i = -n_i``. A grasp is *force closure* (FC) iff the
grasp map G (6 x 3k) is onto R^6 and some internal force (``G f = 0``) has every
``f_i`` strictly inside its cone (Murray, Li & Sastry, ch. 5).

Margin. The margin of a grasp is the *friction-angle margin*

    margin = alpha - alpha*,   alpha* = inf { a in [0, pi/2] : FC with half-angle a },

(``alpha* = pi/2`` when no cone narrower than a half-space makes it FC). It is
the angle by which every friction cone may shrink (margin > 0) or must grow
(margin < 0) before the verdict changes; ``min_mu = tan(alpha*)`` is the
smallest friction coefficient that makes the grasp FC. It is invariant under
rigid motions and scaling, and ``margin > 0`` iff FC.

Three contacts (the exact planar test). Internal forces of three non-collinear
contacts are the edge tensions ``f_i = sum_j c_ij (p_j - p_i)`` with symmetric
``c`` (a 3-dimensional family that spans the null space of G, whose rank is 6).
They lie in the grasp plane, where the open cone leaves the open wedge of
half-angle ``beta_i``, ``cos beta_i = cos alpha / cos phi_i``, about the
projected axis (``phi_i`` is the angle between ``u_i`` and the plane; the wedge is
empty if ``phi_i >= alpha``). Each wedge is two strict linear inequalities in
``c``, so FC iff the open polyhedral cone ``{c : A c > 0}`` (A is 6 x 3) is not
empty. We compute ``s* = max_{|c|<=1} min_k a_k . c`` over unit rows ``a_k``
exactly: the optimum has at most three active rows, so it is among 41
candidates (6 rows, 15 bisectors, 20 three-row solutions). FC iff ``s* > 0``.
No cone is linearised: the verdict is exact up to floating-point rounding, and
grasps with ``|margin| < BOUNDARY_TOL`` are flagged as boundary cases.

More contacts. Any superset of an FC grasp is FC, so a 4-contact grasp with an
FC triple is decided exactly. Otherwise the cones are linearised by m-sided
pyramids: an inscribed pyramid (inside the true cone) proving FC, and a
circumscribed one (containing it) disproving it, with m doubled up to 1024
until the two agree; the remaining band, where the true answer is within a
relative ``1 - cos(pi/1024) ~ 5e-6`` of ``mu``, is reported as a boundary case.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog

from handgrasp._validate import as_mu, as_points, as_unit_vectors, readonly
from handgrasp.exceptions import DegenerateContactsError, ShapeError

#: Grasps whose friction-angle margin is smaller than this [rad] are boundary cases.
BOUNDARY_TOL = 1e-9
#: Relative distance below which contacts count as coincident or collinear.
DEGENERACY_TOL = 1e-9
#: Bisection steps for the margin of a three-contact grasp (pi/2 / 2**40 ~ 1.4e-12 rad).
MARGIN_BISECTION_STEPS = 40

_HALF_PI = 0.5 * math.pi
# Largest half-angle tried: a cone of half-angle pi/2 is a half-space.
_ALPHA_MAX = _HALF_PI - 1e-12


@dataclass(frozen=True)
class ForceClosureResult:
    """Verdict and diagnostics of a force-closure test."""

    #: True iff the grasp is force closure.
    is_force_closure: bool
    #: Friction-angle margin ``alpha - alpha*`` [rad]; positive iff force closure.
    margin: float
    #: Smallest friction coefficient that makes the grasp FC (``inf`` if none does).
    min_mu: float
    #: True when ``|margin|`` is within the boundary tolerance of the method.
    boundary: bool
    #: ``"planar-exact"`` (three contacts, or an FC triple), ``"pyramid-lp"`` or
    #: ``"rank-deficient"`` (fewer than three contacts: never FC).
    method: str

    def __bool__(self) -> bool:
        return self.is_force_closure


@dataclass(frozen=True)
class BatchForceClosure:
    """Force closure of many three-contact grasps at once."""

    #: Verdicts, shape ``(n,)``.
    is_force_closure: np.ndarray
    #: Friction-angle margins [rad], shape ``(n,)`` (NaN if not computed).
    margin: np.ndarray


@dataclass(frozen=True)
class Proposition1Result:
    """The four three-contact subsets of a four-contact grasp (the paper's Prop. 1)."""

    #: ``subsets[l]`` is the triple of contact indices without contact ``l``.
    subsets: tuple[tuple[int, int, int], ...]
    #: ``subset_results[l]``: force closure of ``subsets[l]``.
    subset_results: tuple[ForceClosureResult, ...]
    #: Contacts that may each be lifted (one at a time) keeping force closure.
    liftable: tuple[int, ...]

    @property
    def fc_subsets(self) -> tuple[tuple[int, int, int], ...]:
        """The three-contact subsets that are force closure."""
        return tuple(s for s, r in zip(self.subsets, self.subset_results, strict=True) if r)

    @property
    def gaiting(self) -> bool:
        """At least three of the four subsets are FC (the paper's target grasp)."""
        return len(self.liftable) >= 3

    @property
    def worst_margin(self) -> float:
        """Smallest margin [rad] over the FC subsets (``-inf`` if none)."""
        margins = [r.margin for r in self.subset_results if r]
        return min(margins) if margins else -math.inf


# --------------------------------------------------------------------------- #
# Three contacts: exact planar test, batched.
# --------------------------------------------------------------------------- #

_PAIRS = np.array(list(itertools.combinations(range(6), 2)))
_TRIPLES = np.array(list(itertools.combinations(range(6), 3)))


@dataclass(frozen=True)
class _TripleGeometry:
    """Per-triple quantities that do not depend on alpha."""

    edges: np.ndarray  # (n, 3, 2, 3): for contact i, the two edge vectors used in c-space
    cos_phi: np.ndarray  # (n, 3): cos of the angle between u_i and the grasp plane
    w: np.ndarray  # (n, 3, 3): unit in-plane projection of u_i
    w_perp: np.ndarray  # (n, 3, 3): nu x w
    valid: np.ndarray  # (n,): non-collinear


def _triple_geometry(points: np.ndarray, normals: np.ndarray) -> _TripleGeometry:
    p0, p1, p2 = points[:, 0], points[:, 1], points[:, 2]
    e01, e02, e12 = p1 - p0, p2 - p0, p2 - p1
    scale = np.maximum.reduce(
        [np.linalg.norm(e01, axis=1), np.linalg.norm(e02, axis=1), np.linalg.norm(e12, axis=1)]
    )
    scale = np.where(scale > 0.0, scale, 1.0)
    nu = np.cross(e01, e02)
    area2 = np.linalg.norm(nu, axis=1)
    valid = area2 > DEGENERACY_TOL * scale * scale
    nu = nu / np.where(area2 > 0.0, area2, 1.0)[:, None]
    u = -normals
    s = np.einsum("nij,nj->ni", u, nu)
    w = u - s[:, :, None] * nu[:, None, :]
    cos_phi = np.linalg.norm(w, axis=2)
    w = w / np.where(cos_phi > 1e-15, cos_phi, 1.0)[:, :, None]
    w_perp = np.cross(nu[:, None, :], w)
    # Unit edges (c is then measured in units of force per unit edge; only the
    # sign of the test depends on it, never the verdict).
    inv = 1.0 / scale[:, None]
    edges = np.stack(
        [
            np.stack([e01 * inv, e02 * inv], axis=1),  # f_0 = c01 e01 + c02 e02
            np.stack([-e01 * inv, e12 * inv], axis=1),  # f_1 = c01 e10 + c12 e12
            np.stack([-e02 * inv, -e12 * inv], axis=1),  # f_2 = c02 e20 + c12 e21
        ],
        axis=1,
    )
    return _TripleGeometry(edges, cos_phi, w, w_perp, valid)


# Where each contact's two edge coefficients sit in c = (c01, c02, c12).
_C_SLOTS = ((0, 1), (0, 2), (1, 2))


def _depth(geom: _TripleGeometry, alpha: np.ndarray) -> np.ndarray:
    """``s*`` of the planar test for half-angles ``alpha`` (shape ``(n,)``); > 0 iff FC."""
    n = geom.valid.shape[0]
    cos_b = np.cos(alpha)[:, None] / np.where(geom.cos_phi > 0.0, geom.cos_phi, 1.0)
    open_wedge = (geom.cos_phi > np.cos(alpha)[:, None]) & (cos_b < 1.0)
    cos_b = np.clip(cos_b, -1.0, 1.0)
    sin_b = np.sqrt(1.0 - cos_b * cos_b)
    # Inward normals of the two wedge edges, (n, 3, 2, 3).
    m_plus = sin_b[..., None] * geom.w - cos_b[..., None] * geom.w_perp
    m_minus = sin_b[..., None] * geom.w + cos_b[..., None] * geom.w_perp
    m = np.stack([m_plus, m_minus], axis=2)
    rows = np.zeros((n, 3, 2, 3))
    proj = np.einsum("nisk,niek->nise", m, geom.edges)  # (n, contact, side, edge)
    for i, (a, b) in enumerate(_C_SLOTS):
        rows[:, i, :, a] = proj[:, i, :, 0]
        rows[:, i, :, b] = proj[:, i, :, 1]
    rows = rows.reshape(n, 6, 3)
    rows /= np.maximum(np.linalg.norm(rows, axis=2, keepdims=True), 1e-300)
    # Candidates for the max-min direction.
    bis = rows[:, _PAIRS[:, 0]] + rows[:, _PAIRS[:, 1]]
    bis /= np.maximum(np.linalg.norm(bis, axis=2, keepdims=True), 1e-300)
    mats = rows[:, _TRIPLES]  # (n, 20, 3, 3)
    det = np.linalg.det(mats)
    ok = np.abs(det) > 1e-12
    safe = np.where(ok[..., None, None], mats, np.eye(3))
    sol = np.linalg.solve(safe, np.ones((n, len(_TRIPLES), 3, 1)))[..., 0]
    sol /= np.maximum(np.linalg.norm(sol, axis=2, keepdims=True), 1e-300)
    sol = np.where(ok[..., None], sol, 0.0)
    cand = np.concatenate([rows, bis, sol], axis=1)  # (n, 41, 3)
    values = np.einsum("nck,nrk->ncr", cand, rows).min(axis=2)
    depth = values.max(axis=1)
    feasible = geom.valid & open_wedge.all(axis=1)
    return np.where(feasible, depth, -1.0)


def force_closure_triples(
    points: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    *,
    margin: bool = True,
) -> BatchForceClosure:
    """Exact force closure of many three-contact grasps.

    Parameters
    ----------
    points : array-like, shape (n, 3, 3)
        Contact points [m] of n grasps.
    normals : array-like, shape (n, 3, 3)
        Outward unit normals of the object at those points.
    mu : float
        Coulomb friction coefficient.
    margin : bool
        Also compute the friction-angle margins (40 bisection steps of the
        same vectorised test); the verdicts alone are much faster.

    Collinear or coincident triples are simply not force closure here (no
    error), so that a batch of random triples can be tested at once.

    Raises:
        ShapeError, NonFiniteInputError, InvalidFrictionError: bad input.
    """
    alpha = math.atan(as_mu(mu))
    pts = _as_batch("points", points)
    nrm = _as_batch("normals", normals)
    if pts.shape != nrm.shape:
        raise ShapeError("normals", nrm.shape, f"the shape of points, {pts.shape}")
    lengths = np.linalg.norm(nrm, axis=2, keepdims=True)
    nrm = nrm / np.where(lengths > 0.0, lengths, 1.0)
    geom = _triple_geometry(pts, nrm)
    n = pts.shape[0]
    verdict = _depth(geom, np.full(n, alpha)) > 0.0
    if not margin:
        return BatchForceClosure(readonly(verdict), readonly(np.full(n, np.nan)))
    alpha_star = _bisect_alpha_star(geom)
    return BatchForceClosure(readonly(verdict), readonly(alpha - alpha_star))


def _bisect_alpha_star(geom: _TripleGeometry) -> np.ndarray:
    n = geom.valid.shape[0]
    lo = np.zeros(n)
    hi = np.full(n, _ALPHA_MAX)
    never = _depth(geom, hi) <= 0.0
    for _ in range(MARGIN_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        fc = _depth(geom, mid) > 0.0
        hi = np.where(fc, mid, hi)
        lo = np.where(fc, lo, mid)
    return np.where(never, _HALF_PI, hi)


def _as_batch(name: str, value: npt.ArrayLike) -> np.ndarray:
    from handgrasp._validate import as_array

    return as_array(name, value, (None, 3, 3), "(n, 3, 3): n grasps of three 3-D vectors")


# --------------------------------------------------------------------------- #
# Any number of contacts.
# --------------------------------------------------------------------------- #


def force_closure(points: npt.ArrayLike, normals: npt.ArrayLike, mu: float) -> ForceClosureResult:
    """Exact force closure of a grasp with hard-finger frictional point contacts.

    Parameters
    ----------
    points : array-like, shape (k, 3)
        Contact points [m], k >= 1.
    normals : array-like, shape (k, 3)
        Outward normals of the object at the contacts (normalised here).
    mu : float
        Coulomb friction coefficient, > 0.

    Returns
    -------
    ForceClosureResult
        Verdict, friction-angle margin [rad] and ``min_mu`` (see module docs).

    Raises:
        ShapeError: arrays not of shape (k, 3) or of different lengths.
        NonFiniteInputError: NaN or infinity in the inputs.
        InvalidFrictionError: ``mu`` not a positive finite number.
        DegenerateContactsError: two contacts coincide, or three or more contacts
            are all collinear.
    """
    alpha = math.atan(as_mu(mu))
    pts = as_points("points", points)
    nrm = as_unit_vectors("normals", normals)
    if pts.shape != nrm.shape:
        raise ShapeError("normals", nrm.shape, f"({pts.shape[0]}, 3), one normal per contact")
    k = pts.shape[0]
    if k == 0:
        raise ShapeError("points", pts.shape, "(k, 3) with k >= 1")
    _check_degenerate(pts)
    if k < 3:
        # Forces through at most two points cannot resist a torque about the
        # line through them: G has rank <= 5.
        return ForceClosureResult(False, alpha - _HALF_PI, math.inf, False, "rank-deficient")
    if k == 3:
        batch = force_closure_triples(pts[None], nrm[None], math.tan(alpha))
        return _result_from_margin(bool(batch.is_force_closure[0]), float(batch.margin[0]), alpha)
    return _force_closure_many(pts, nrm, alpha)


def _check_degenerate(pts: np.ndarray) -> None:
    k = pts.shape[0]
    centred = pts - pts.mean(axis=0)
    size = float(np.max(np.linalg.norm(centred, axis=1))) if k > 1 else 0.0
    for a, b in itertools.combinations(range(k), 2):
        if np.linalg.norm(pts[a] - pts[b]) <= DEGENERACY_TOL * max(size, 1e-300):
            raise DegenerateContactsError(
                f"contacts {a} and {b} coincide at {pts[a].tolist()}; contacts must be distinct"
            )
    if k >= 3:
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[1] <= DEGENERACY_TOL * sv[0]:
            raise DegenerateContactsError(
                f"all {k} contacts are collinear; a grasp needs contacts that span a plane"
            )


def _result_from_margin(verdict: bool, margin: float, alpha: float) -> ForceClosureResult:
    alpha_star = alpha - margin
    min_mu = math.inf if alpha_star >= _HALF_PI - 1e-9 else math.tan(max(alpha_star, 0.0))
    return ForceClosureResult(
        verdict, margin, min_mu, abs(margin) < BOUNDARY_TOL, "planar-exact"
    )


def _force_closure_many(pts: np.ndarray, nrm: np.ndarray, alpha: float) -> ForceClosureResult:
    triples = np.array(list(itertools.combinations(range(pts.shape[0]), 3)))
    batch = force_closure_triples(pts[triples], nrm[triples], math.tan(alpha))
    best_triple = float(np.max(batch.margin))
    lp = _PyramidLP(pts, nrm)
    verdict, boundary = lp.decide(math.tan(alpha))
    if np.any(batch.is_force_closure):
        verdict, boundary = True, False
    # alpha* of the whole grasp, bracketed by the pyramids; an FC triple bounds it too.
    t_lo, t_hi = lp.threshold_bracket()
    alpha_star = math.atan(0.5 * (t_lo + t_hi)) if math.isfinite(t_hi) else _HALF_PI
    alpha_star = min(alpha_star, alpha - best_triple)
    margin = alpha - alpha_star
    if verdict and margin <= 0.0:
        margin = 0.0  # inside the bracket: FC proven, margin below resolution
    if not verdict and margin > 0.0:
        margin = 0.0
    min_mu = math.inf if alpha_star >= _HALF_PI - 1e-9 else math.tan(max(alpha_star, 0.0))
    return ForceClosureResult(verdict, margin, min_mu, boundary, "pyramid-lp")


class _PyramidLP:
    """Linearised force-closure test for k contacts (internal forces in pyramids).

    For a polygon of m sides with *inradius* ``r`` (per unit normal force) the
    LP  max s  s.t.  G f = 0,  r (f_i.u_i) - e_k.f_i >= s,  sum_i f_i.u_i = 1
    has ``s* > 0`` iff an internal force lies strictly inside every pyramid.
    The pyramid with inradius ``t = tan(alpha)`` circumscribes the true cone;
    the one with inradius ``t cos(pi/m)`` is inscribed in it.
    """

    def __init__(self, pts: np.ndarray, nrm: np.ndarray) -> None:
        k = pts.shape[0]
        centre = pts.mean(axis=0)
        length = float(np.max(np.linalg.norm(pts - centre, axis=1)))
        rel = (pts - centre) / length
        self.k = k
        self.u = -nrm
        self.t1, self.t2 = _tangents(self.u)
        g = np.zeros((6, 3 * k))
        for i in range(k):
            g[0:3, 3 * i : 3 * i + 3] = np.eye(3)
            g[3:6, 3 * i : 3 * i + 3] = _skew(rel[i])
        self.g = g
        self.rank = int(np.linalg.matrix_rank(g, tol=1e-9))

    def depth(self, inradius: float, m: int) -> float:
        """LP optimum ``s*`` for m-sided pyramids of the given inradius."""
        if self.rank < 6:
            return -1.0
        k = self.k
        theta = (np.arange(m) + 0.5) * (2.0 * math.pi / m)
        nvar = 3 * k + 1
        a_ub = np.zeros((k * m, nvar))
        for i in range(k):
            e = np.cos(theta)[:, None] * self.t1[i] + np.sin(theta)[:, None] * self.t2[i]
            # s - (r u_i - e_k) . f_i <= 0
            a_ub[i * m : (i + 1) * m, 3 * i : 3 * i + 3] = -(inradius * self.u[i] - e)
            a_ub[i * m : (i + 1) * m, -1] = 1.0
        a_eq = np.zeros((7, nvar))
        a_eq[:6, : 3 * k] = self.g
        a_eq[6, : 3 * k] = self.u.reshape(-1)
        b_eq = np.zeros(7)
        b_eq[6] = 1.0
        c = np.zeros(nvar)
        c[-1] = -1.0
        bounds = [(None, None)] * (3 * k) + [(None, 1.0)]
        res = linprog(c, A_ub=a_ub, b_ub=np.zeros(k * m), A_eq=a_eq, b_eq=b_eq, bounds=bounds)
        if res.status != 0:
            return -1.0
        return float(-res.fun)

    def decide(self, t: float) -> tuple[bool, bool]:
        """Verdict at ``tan(alpha) = t``; refine m until inscribed and circumscribed agree."""
        m = 16
        while True:
            if self.depth(t * math.cos(math.pi / m), m) > 1e-10:
                return True, False
            if self.depth(t, m) <= 1e-10:
                return False, False
            if m >= 1024:
                return False, True
            m *= 4

    def threshold_bracket(self, m: int = 32, steps: int = 30) -> tuple[float, float]:
        """Bracket ``[lo, hi]`` on ``tan(alpha*)`` from m-sided pyramids."""
        hi = 1e6
        if self.depth(hi, m) <= 1e-10:
            return math.inf, math.inf
        lo = 0.0
        for _ in range(steps):
            mid = 0.5 * (lo + hi) if hi < 10.0 else math.sqrt(max(lo, 1e-3) * hi)
            if self.depth(mid, m) > 1e-10:
                hi = mid
            else:
                lo = mid
        # Polygon threshold r*: circumscribed pyramid at t FC needs t >= r*, the
        # inscribed one proves FC once t cos(pi/m) > r*.
        return lo, hi / math.cos(math.pi / m)


def _tangents(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from handgrasp.cones import tangent_basis

    return tangent_basis(u)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# --------------------------------------------------------------------------- #
# Proposition 1.
# --------------------------------------------------------------------------- #


def proposition1(points4: npt.ArrayLike, normals4: npt.ArrayLike, mu: float) -> Proposition1Result:
    """Which three-contact subsets of a four-contact grasp are force closure.

    Proposition 1 of the paper characterises four-contact grasps containing at
    least three three-contact FCGs; this evaluates that property exactly:
    ``subsets[l]`` omits contact ``l``, and contact ``l`` may be lifted (one at a
    time) iff ``subsets[l]`` is FC.

    Raises:
        ShapeError, NonFiniteInputError, InvalidFrictionError: bad input.
        DegenerateContactsError: coincident contacts, or all four collinear.
    """
    alpha = math.atan(as_mu(mu))
    pts = as_points("points4", points4, 4)
    nrm = as_unit_vectors("normals4", normals4, 4)
    _check_degenerate(pts)
    subsets = tuple(tuple(j for j in range(4) if j != lift) for lift in range(4))
    idx = np.array(subsets)
    batch = force_closure_triples(pts[idx], nrm[idx], math.tan(alpha))
    results = tuple(
        _result_from_margin(bool(v), float(m), alpha)
        for v, m in zip(batch.is_force_closure, batch.margin, strict=True)
    )
    liftable = tuple(lift for lift in range(4) if results[lift])
    return Proposition1Result(subsets, results, liftable)  # type: ignore[arg-type]
