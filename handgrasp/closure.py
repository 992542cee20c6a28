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
empty. Eliminating one tension (Fourier-Motzkin) leaves strict inequalities
in two unknowns, which have a solution iff their normals lie in an open
half-plane: iff the largest angular gap between them exceeds pi
(:mod:`handgrasp._fc3` gives the details). That gap minus pi is a continuous
*slack*, positive exactly where the grasp is FC, and ``alpha*`` is its first
sign change, found by a safeguarded root find (ITP) in a few steps. No cone
is linearised: the verdict is exact up to floating-point rounding, and grasps
with ``|margin| < BOUNDARY_TOL`` are flagged as boundary cases. The test runs
compiled with numba where it is installed (cached on disk after the first
call) and vectorised with NumPy otherwise (or with ``HANDGRASP_JIT=0``).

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

from handgrasp import _fc3
from handgrasp._validate import as_mu, as_points, as_unit_vectors, readonly
from handgrasp.exceptions import DegenerateContactsError, ShapeError

#: Grasps whose friction-angle margin is smaller than this [rad] are boundary cases.
BOUNDARY_TOL = 1e-9
#: Relative distance below which contacts count as coincident or collinear.
DEGENERACY_TOL = _fc3.COLLINEAR_TOL
#: Resolution [rad] of the friction-angle margin of three-contact grasps (the
#: verdict itself does not depend on it).
MARGIN_RESOLUTION = 1e-9

_HALF_PI = 0.5 * math.pi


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

#: Environment variable: set to ``0`` to use the NumPy paths even where numba is installed.
JIT_ENV = _fc3.JIT_ENV


def _jit_kernel() -> object | None:
    """The compiled kernel module, or None (numba missing or switched off by ``JIT_ENV``)."""
    return _fc3.compiled("_fc3_jit")


def _triples(
    pts: np.ndarray,
    nrm: np.ndarray,
    alpha: float,
    margin: bool,
    resolution: float,
    *,
    jit: bool | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Verdicts and margins [rad] (NaN unless ``margin``) of validated triples (n, 3, 3).

    ``jit`` None uses the compiled kernel where available; False forces the
    NumPy path, True requires the kernel.
    """
    kernel = _jit_kernel() if jit is not False else None
    if jit and kernel is None:
        raise RuntimeError("the compiled force-closure kernel is unavailable (is numba installed?)")
    if kernel is not None:
        return kernel.triples(  # type: ignore[attr-defined, no-any-return]
            np.ascontiguousarray(pts, dtype=float),
            np.ascontiguousarray(nrm, dtype=float),
            alpha,
            margin,
            resolution,
        )
    frames = _fc3.triple_frames(pts, nrm)
    n = pts.shape[0]
    verdict = _fc3.slack(frames, np.full(n, alpha)) > 0.0
    if not margin:
        return verdict, np.full(n, np.nan)
    margins = alpha - _fc3.alpha_star(frames, resolution, alpha, verdict)
    # Within the resolution the direct verdict decides the sign.
    return verdict, np.where(verdict, np.maximum(margins, 0.0), np.minimum(margins, 0.0))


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
        Also compute the friction-angle margins (to ``resolution``, by a
        safeguarded root find on the test's continuous slack: a few steps
        where it is smooth, never more than bisection).
    resolution : float
        Resolution [rad] of the margins (default ``MARGIN_RESOLUTION``): the
        margin returned is at most this much below the exact one, never above.

    Collinear or coincident triples are simply not force closure here (no
    error), so that a batch of random triples can be tested at once. The test
    runs compiled (numba, one pass per triple) where numba is installed, else
    vectorised with NumPy; both give the same verdicts and margins within the
    resolution.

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
    verdict, margins = _triples(pts, nrm, alpha, margin, resolution)
    return BatchForceClosure(readonly(verdict), readonly(margins))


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
    fast = _single_triple(points, normals, alpha)
    if fast is not None:
        return fast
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
        verdict, margins = _triples(pts[None], nrm[None], alpha, True, MARGIN_RESOLUTION)
        return _result_from_margin(bool(verdict[0]), float(margins[0]), alpha)
    return _force_closure_many(pts, nrm, alpha)


def _single_triple(
    points: npt.ArrayLike, normals: npt.ArrayLike, alpha: float
) -> ForceClosureResult | None:
    """:func:`force_closure` of three contacts in one compiled call, or None.

    The fast path of one triple: the input checks and the test run in the
    compiled kernel's :func:`~handgrasp._fc3_jit.single` (a few microseconds
    instead of the hundred of the validation and batch machinery). None --
    the caller's full path then decides and raises the usual errors -- when the
    kernel is unavailable (numba missing or ``JIT_ENV=0``), the input is not two
    (3, 3) arrays of numbers, or the kernel leaves the triple to the full checks.
    Verdict and margin are those of the batched path.
    """
    kernel = _jit_kernel()
    if kernel is None:
        return None
    try:
        pts = np.asarray(points, dtype=float)
        nrm = np.asarray(normals, dtype=float)
    except (TypeError, ValueError):
        return None
    if pts.shape != (3, 3) or nrm.shape != (3, 3):
        return None
    # A fresh writable C-contiguous (2, 3, 3) block: one compiled signature for every input.
    status, verdict, margin = kernel.single(  # type: ignore[attr-defined]
        np.stack((pts, nrm)), alpha, MARGIN_RESOLUTION
    )
    if status != 0:
        return None
    return _result_from_margin(bool(verdict), float(margin), alpha)


def _check_degenerate(pts: np.ndarray) -> None:
    k = pts.shape[0]
    if k == 3:
        _check_degenerate_three(pts.tolist())
        return
    centred = pts - pts.mean(axis=0)
    size = float(np.max(np.linalg.norm(centred, axis=1))) if k > 1 else 0.0
    for a, b in itertools.combinations(range(k), 2):
        if np.linalg.norm(pts[a] - pts[b]) <= DEGENERACY_TOL * max(size, 1e-300):
            raise _coincident(pts, a, b)
    if k >= 3:
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[1] <= DEGENERACY_TOL * sv[0]:
            raise _collinear(k)


def _check_degenerate_three(p: list[list[float]]) -> None:
    """:func:`_check_degenerate` for three contacts in scalar arithmetic (no SVD).

    The centred points have two singular values with ``s0^2 + s1^2`` the
    squared Frobenius norm and ``s0^2 s1^2 = |e01 x e02|^2 / 3``.
    """
    c = [sum(p[i][d] for i in range(3)) / 3.0 for d in range(3)]
    centred = [[p[i][d] - c[d] for d in range(3)] for i in range(3)]
    sq = [math.fsum(x * x for x in row) for row in centred]
    size = math.sqrt(max(sq))
    for a, b in ((0, 1), (0, 2), (1, 2)):
        if math.dist(p[a], p[b]) <= DEGENERACY_TOL * max(size, 1e-300):
            raise _coincident(np.asarray(p), a, b)
    e1 = [p[1][d] - p[0][d] for d in range(3)]
    e2 = [p[2][d] - p[0][d] for d in range(3)]
    cross = (
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    )
    frob = sum(sq)
    prod = math.fsum(x * x for x in cross) / 3.0
    s0_sq = 0.5 * (frob + math.sqrt(max(frob * frob - 4.0 * prod, 0.0)))
    s1_sq = prod / s0_sq if s0_sq > 0.0 else 0.0
    if s1_sq <= DEGENERACY_TOL * DEGENERACY_TOL * s0_sq:
        raise _collinear(3)


def _coincident(pts: np.ndarray, a: int, b: int) -> DegenerateContactsError:
    return DegenerateContactsError(
        f"contacts {a} and {b} coincide at {pts[a].tolist()}; contacts must be distinct"
    )


def _collinear(k: int) -> DegenerateContactsError:
    return DegenerateContactsError(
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
        # Imported here: only four or more contacts need an LP, and scipy.optimize
        # costs ``import handgrasp.closure`` a third of a second otherwise.
        from scipy.optimize import linprog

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
    verdict, margins = _triples(pts[idx], nrm[idx], alpha, True, MARGIN_RESOLUTION)
    results = tuple(
        _result_from_margin(bool(v), float(m), alpha) for v, m in zip(verdict, margins, strict=True)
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
    verdict, margins = _triples(all_pts, all_nrm, alpha, True, MARGIN_RESOLUTION)
    out = []
    for g in range(len(checked)):
        results = tuple(
            _result_from_margin(bool(verdict[4 * g + s]), float(margins[4 * g + s]), alpha)
            for s in range(4)
        )
        liftable = tuple(lift for lift in range(4) if results[lift])
        out.append(Proposition1Result(subsets, results, liftable))  # type: ignore[arg-type]
    return out
