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
#: Resolution [rad] of the friction-angle margin of three-contact grasps (the
#: verdict itself does not depend on it).
MARGIN_RESOLUTION = 1e-9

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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross is slow on small batches)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


_TRIPLES = np.array(list(itertools.combinations(range(6), 3)))
_PAIR_INDEX = {(int(a), int(b)): k for k, (a, b) in enumerate(_PAIRS)}
# For a triple (p, q, r): the indices of the pairs (q, r), (p, r), (p, q); with
# a_r x a_p = -(a_p x a_r) the Cramer numerator is x_qr - x_pr + x_pq.
_TRIPLE_PAIRS = np.array(
    [[_PAIR_INDEX[(q, r)], _PAIR_INDEX[(p, r)], _PAIR_INDEX[(p, q)]] for p, q, r in _TRIPLES]
)


@dataclass(frozen=True)
class _TripleGeometry:
    """Per-triple quantities that do not depend on alpha."""

    edges: np.ndarray  # (n, 3, 2, 3): for contact i, the two edge vectors used in c-space
    cos_phi: np.ndarray  # (n, 3): cos of the angle between u_i and the grasp plane
    w: np.ndarray  # (n, 3, 3): unit in-plane projection of u_i
    w_perp: np.ndarray  # (n, 3, 3): nu x w
    sin_phi2: np.ndarray  # (n, 3): sin^2 of that angle
    valid: np.ndarray  # (n,): non-collinear


def _triple_geometry(points: np.ndarray, normals: np.ndarray) -> _TripleGeometry:
    p0, p1, p2 = points[:, 0], points[:, 1], points[:, 2]
    e01, e02, e12 = p1 - p0, p2 - p0, p2 - p1
    scale = np.maximum.reduce(
        [np.linalg.norm(e01, axis=1), np.linalg.norm(e02, axis=1), np.linalg.norm(e12, axis=1)]
    )
    scale = np.where(scale > 0.0, scale, 1.0)
    nu = _cross(e01, e02)
    area2 = np.linalg.norm(nu, axis=1)
    valid = area2 > DEGENERACY_TOL * scale * scale
    nu = nu / np.where(area2 > 0.0, area2, 1.0)[:, None]
    u = -normals
    s = np.einsum("nij,nj->ni", u, nu)
    w = u - s[:, :, None] * nu[:, None, :]
    cos_phi = np.linalg.norm(w, axis=2)
    w = w / np.where(cos_phi > 1e-15, cos_phi, 1.0)[:, :, None]
    w_perp = _cross(nu[:, None, :], w)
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
    return _TripleGeometry(edges, cos_phi, w, w_perp, s * s, valid)


# Where each contact's two edge coefficients sit in c = (c01, c02, c12).
_C_SLOTS = ((0, 1), (0, 2), (1, 2))


def _depth(geom: _TripleGeometry, alpha: np.ndarray, *, raw: bool = False) -> np.ndarray:
    """``s*`` of the planar test for half-angles ``alpha`` (shape ``(n,)``); > 0 iff FC.

    With ``raw`` the value is not masked where a wedge is empty: it is then a
    continuous, non-decreasing function of alpha above ``max phi_i`` (the
    feasible set of c grows with the wedges), used for root finding.
    """
    n = geom.valid.shape[0]
    # cos(beta) = cos(alpha)/cos(phi); sin(beta) from sin^2(alpha) - sin^2(phi)
    # keeps full precision for tiny cones.
    safe_cos_phi = np.where(geom.cos_phi > 0.0, geom.cos_phi, 1.0)
    sin_a2 = (np.sin(alpha) ** 2)[:, None]
    open_wedge = geom.sin_phi2 < sin_a2
    cos_b = np.cos(alpha)[:, None] / safe_cos_phi
    sin_b = np.sqrt(np.maximum(sin_a2 - geom.sin_phi2, 0.0)) / safe_cos_phi
    # Inward normals of the two wedge edges, (n, 3, 2, 3).
    m_plus = sin_b[..., None] * geom.w - cos_b[..., None] * geom.w_perp
    m_minus = sin_b[..., None] * geom.w + cos_b[..., None] * geom.w_perp
    m = np.stack([m_plus, m_minus], axis=2)
    grid = np.zeros((n, 3, 2, 3))
    proj = np.einsum("nisk,niek->nise", m, geom.edges)  # (n, contact, side, edge)
    for i, (a, b) in enumerate(_C_SLOTS):
        grid[:, i, :, a] = proj[:, i, :, 0]
        grid[:, i, :, b] = proj[:, i, :, 1]
    rows = grid.reshape(n, 6, 3)
    rows /= np.maximum(np.linalg.norm(rows, axis=2, keepdims=True), 1e-300)
    # Candidates for the max-min direction: rows, bisectors of pairs, and for
    # three rows (a, b, c) the solution of [a; b; c] x = 1, which is
    # (b x c + c x a + a x b) / det (Cramer's rule).
    ra, rb = rows[:, _PAIRS[:, 0]], rows[:, _PAIRS[:, 1]]
    bis = ra + rb
    cross = _cross(ra, rb)  # (n, 15, 3), pair (p, q) -> a_p x a_q
    ta, tb, tc = _TRIPLE_PAIRS.T
    sol = cross[:, ta] - cross[:, tb] + cross[:, tc]
    det = np.einsum("ntk,ntk->nt", rows[:, _TRIPLES[:, 0]], cross[:, ta])
    # Every unit candidate c gives a lower bound min_k a_k.c <= s*, so a
    # spurious candidate (det ~ 0) can never overstate the depth.
    sol *= np.where(det >= 0.0, 1.0, -1.0)[..., None]
    cand = np.concatenate([rows, bis, sol], axis=1)  # (n, 41, 3)
    cand_norm = np.linalg.norm(cand, axis=2)
    cand /= np.maximum(cand_norm, 1e-300)[..., None]
    values = np.einsum("nck,nrk->ncr", cand, rows).min(axis=2)
    # A zero candidate is no direction: leave it out (it would cap s* at 0).
    values = np.where(cand_norm > 1e-300, values, -2.0)
    depth = values.max(axis=1)
    if raw:
        return depth
    feasible = geom.valid & open_wedge.all(axis=1)
    return np.where(feasible, depth, -1.0)


def force_closure_triples(
    points: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    *,
    margin: bool = True,
    resolution: float = MARGIN_RESOLUTION,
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
        Also compute the friction-angle margins (to ``MARGIN_RESOLUTION``, by
        bisection with the same vectorised test); the verdicts alone are
        about 30 times faster.
    resolution : float
        Resolution [rad] of the margins (default ``MARGIN_RESOLUTION``); a
        coarser one is cheaper (one bisection step per halving).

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
    margins = alpha - _bisect_alpha_star(geom, alpha, verdict, resolution)
    # Within the bisection resolution the direct verdict decides the sign.
    margins = np.where(verdict, np.maximum(margins, 0.0), np.minimum(margins, 0.0))
    return BatchForceClosure(readonly(verdict), readonly(margins))


def _bisect_alpha_star(
    geom: _TripleGeometry,
    alpha: float | None = None,
    verdict: np.ndarray | None = None,
    resolution: float = MARGIN_RESOLUTION,
) -> np.ndarray:
    """alpha* per triple, by bisection on the (monotone) verdict.

    The depth itself is useless for secant steps: it sits at exactly 0 over
    whole ranges of alpha (whenever two contacts alone are antipodal, c can
    leave the third force at zero), so plain bisection it is. A known verdict
    at ``alpha`` halves the bracket: alpha* <= alpha where FC, >= alpha where not.
    """
    n = geom.valid.shape[0]
    # alpha must exceed every phi_i (the plane must cut every cone): start there.
    lo = np.arcsin(np.sqrt(np.clip(geom.sin_phi2.max(axis=1), 0.0, 1.0)))
    hi = np.full(n, _ALPHA_MAX)
    never = _depth(geom, hi) <= 0.0
    if alpha is not None and verdict is not None:
        hi = np.where(verdict, np.minimum(alpha, hi), hi)
        lo = np.where(verdict, lo, np.maximum(lo, alpha))
    lo = np.minimum(lo, hi)
    # Each triple's own step count (so that a triple gets the same alpha* alone
    # or in any batch).
    steps = np.ceil(np.log2(np.maximum(hi - lo, resolution) / resolution)).astype(int)
    for step in range(int(steps.max()) if n else 0):
        mid = 0.5 * (lo + hi)
        fc = _depth(geom, mid) > 0.0
        live = step < steps
        hi = np.where(live & fc, mid, hi)
        lo = np.where(live & ~fc, mid, lo)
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
    return ForceClosureResult(verdict, margin, min_mu, abs(margin) < BOUNDARY_TOL, "planar-exact")


def _force_closure_many(pts: np.ndarray, nrm: np.ndarray, alpha: float) -> ForceClosureResult:
    triples = np.array(list(itertools.combinations(range(pts.shape[0]), 3)))
    batch = force_closure_triples(pts[triples], nrm[triples], math.tan(alpha))
    lp = _PyramidLP(pts, nrm)
    # An FC triple decides the verdict exactly and bounds alpha* from above.
    triple_star = alpha - float(np.max(batch.margin))
    if np.any(batch.is_force_closure):
        verdict, boundary = True, False
    else:
        verdict, boundary = lp.decide(math.tan(alpha))
    hi = math.tan(triple_star) if triple_star < _HALF_PI - 1e-9 else math.inf
    t_lo, t_hi = lp.threshold_bracket(hi)
    alpha_star = math.atan(0.5 * (t_lo + t_hi)) if math.isfinite(t_hi) else _HALF_PI
    alpha_star = min(alpha_star, triple_star)
    margin = alpha - alpha_star
    # Inside the pyramid bracket the verdict (decided more finely) wins.
    margin = max(margin, 0.0) if verdict else min(margin, 0.0)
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

    def threshold_bracket(
        self, hi: float = math.inf, m: int = 32, steps: int = 20
    ) -> tuple[float, float]:
        """Bracket ``[lo, hi]`` on ``tan(alpha*)`` from m-sided pyramids.

        ``hi`` is a known upper bound on ``tan(alpha*)`` (e.g. from an FC triple).
        """
        if not math.isfinite(hi):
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
        # Polygon threshold r*: the circumscribed pyramid at t is FC only if
        # t > r*; the inscribed one proves FC once t cos(pi/m) > r*.
        return lo, hi / math.cos(math.pi / m)


def _tangents(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from handgrasp.cones import tangent_basis

    return tangent_basis(u)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def fourth_contact_lifts(
    contacts: npt.ArrayLike,
    normals: npt.ArrayLike,
    points: npt.ArrayLike,
    point_normals: npt.ArrayLike,
    mu: float,
) -> np.ndarray:
    """Exactly which initial contacts may be lifted with a fourth contact at each point.

    Parameters
    ----------
    contacts, normals : array-like, shape (3, 3)
        The initial grasp and its outward normals.
    points, point_normals : array-like, shape (m, 3)
        Candidate fourth contacts and their outward normals.
    mu : float
        Friction coefficient.

    Returns
    -------
    ndarray of bool, shape (m, 3)
        Column c is True iff the two initial contacts other than c, with the
        candidate, form an FCG (so c may be lifted). The ground truth that
        every region promise is checked against.
    """
    c3 = as_points("contacts", contacts, 3)
    n3 = as_unit_vectors("normals", normals, 3)
    pts = as_points("points", points)
    pn = as_unit_vectors("point_normals", point_normals, len(pts)) if len(pts) else np.zeros((0, 3))
    m = len(pts)
    cols = []
    for c in range(3):
        a, b = (x for x in range(3) if x != c)
        tri = np.stack([np.broadcast_to(c3[a], (m, 3)), np.broadcast_to(c3[b], (m, 3)), pts], 1)
        nrm = np.stack([np.broadcast_to(n3[a], (m, 3)), np.broadcast_to(n3[b], (m, 3)), pn], 1)
        cols.append(force_closure_triples(tri, nrm, mu, margin=False).is_force_closure)
    return np.column_stack(cols) if m else np.zeros((0, 3), dtype=bool)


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


def proposition1_batch(
    points4: npt.ArrayLike, normals4: npt.ArrayLike, mu: float
) -> list[Proposition1Result]:
    """:func:`proposition1` for many four-contact grasps (n, 4, 3) in one batched test.

    All 4n subsets (and their margins) go through one
    :func:`force_closure_triples` call, so the cost is about that of one
    grasp, not n. Every grasp is checked for degeneracy like in
    :func:`proposition1`.

    Raises:
        ShapeError, NonFiniteInputError, InvalidFrictionError, DegenerateContactsError.
    """
    alpha = math.atan(as_mu(mu))
    pts = np.asarray(points4, dtype=float)
    nrm = np.asarray(normals4, dtype=float)
    if pts.ndim != 3 or pts.shape[1:] != (4, 3):
        raise ShapeError("points4", pts.shape, "(n, 4, 3): n grasps of four 3-D points")
    if nrm.shape != pts.shape:
        raise ShapeError("normals4", nrm.shape, f"the shape of points4, {pts.shape}")
    checked = [
        (as_points("points4", p, 4), as_unit_vectors("normals4", q, 4))
        for p, q in zip(pts, nrm, strict=True)
    ]
    for p, _q in checked:
        _check_degenerate(p)
    subsets = tuple(tuple(j for j in range(4) if j != lift) for lift in range(4))
    idx = np.array(subsets)
    if not checked:
        return []
    all_pts = np.concatenate([p[idx] for p, _q in checked])
    all_nrm = np.concatenate([q[idx] for _p, q in checked])
    batch = force_closure_triples(all_pts, all_nrm, math.tan(alpha))
    out = []
    for g in range(len(checked)):
        results = tuple(
            _result_from_margin(
                bool(batch.is_force_closure[4 * g + s]), float(batch.margin[4 * g + s]), alpha
            )
            for s in range(4)
        )
        liftable = tuple(lift for lift in range(4) if results[lift])
        out.append(Proposition1Result(subsets, results, liftable))  # type: ignore[arg-type]
    return out
