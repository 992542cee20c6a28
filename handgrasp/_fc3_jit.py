"""The three-contact test of :mod:`handgrasp._fc3`, compiled per triple with numba.

Same arithmetic, step for step, as the NumPy reference (frames, eliminated
constraints, largest angular gap, ITP steps), written as scalar loops so that
one triple costs microseconds instead of a hundred NumPy calls. Importing this
module imports numba (an ImportError means: use the NumPy path). Compiled code
is cached on disk (``cache=True``): in ``NUMBA_CACHE_DIR`` when set, else next
to this file when its folder is writable, else in numba's user cache folder
(``~/.cache/numba``); with none of them writable it is compiled once per process.
"""

from __future__ import annotations

import math
import sys
import types
import warnings
from collections.abc import Callable
from typing import Any

import numba
import numba.core.event
import numpy as np

from handgrasp._fc3 import ALPHA_MAX, COLLINEAR_TOL, ITP_KAPPA1, ITP_SLACK_STEPS
from handgrasp.exceptions import KernelCompileWarning

#: Kernels compiled without a disk cache (no writable cache folder): each process compiles them.
_UNCACHED: list[str] = []


def jit_with(**options: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``numba.njit(cache=True, nogil=True, **options)``, uncached where no cache can be written."""

    def wrap(fn: Callable[..., Any]) -> Callable[..., Any]:
        try:
            return numba.njit(cache=True, nogil=True, **options)(fn)  # type: ignore[no-any-return]
        except RuntimeError:
            # No writable cache folder anywhere (read-only install, no user cache,
            # no NUMBA_CACHE_DIR): compile once per process instead.
            _UNCACHED.append(fn.__name__)
            return numba.njit(nogil=True, **options)(fn)  # type: ignore[no-any-return]

    return wrap


def _jit(fn: Callable[..., Any]) -> Callable[..., Any]:
    return jit_with()(fn)


class _FirstCompile(numba.core.event.Listener):
    """Warns once per process when numba starts compiling a handgrasp kernel (a compile
    is a miss of the on-disk cache: loading cached code raises no such event)."""

    told = False

    def on_start(self, event: Any) -> None:
        if self.told:
            return
        data = event.data if isinstance(event.data, dict) else {}
        module = getattr(getattr(data.get("dispatcher"), "py_func", None), "__module__", "")
        if not str(module).startswith("handgrasp."):
            return
        self.told = True
        # Point at the caller's line: the first frame outside numba, handgrasp and the
        # context managers numba triggers its events in.
        level = 1
        frame: types.FrameType | None = sys._getframe(1)
        while frame is not None and str(frame.f_globals.get("__name__", "")).startswith(
            ("numba", "handgrasp", "contextlib")
        ):
            level, frame = level + 1, frame.f_back
        if _UNCACHED:
            how = (
                "in every process, as no cache folder is writable (set NUMBA_CACHE_DIR to a "
                "writable folder to compile them once)"
            )
        else:
            how = "once, as they are cached on disk"
        warnings.warn(
            f"handgrasp is compiling its numba kernels for this machine: {how}, but this "
            "first call can take a minute or two (set HANDGRASP_JIT=0 to use the NumPy "
            "paths instead)",
            KernelCompileWarning,
            stacklevel=level + 1,
        )

    def on_end(self, event: Any) -> None:
        pass


numba.core.event.register("numba:compile", _FirstCompile())


# Frame layout per triple, shape (16,): edges e01, e02, e12 (x, y) at 0..5,
# unit in-plane axes w_0..w_2 (x, y) at 6..11, sin^2 phi_0..2 at 12..14,
# valid flag at 15.
_FRAME = 16


@_jit
def _frame(points: np.ndarray, normals: np.ndarray, out: np.ndarray) -> None:
    e01 = points[1] - points[0]
    e02 = points[2] - points[0]
    e12 = points[2] - points[1]
    l01 = math.sqrt(e01[0] * e01[0] + e01[1] * e01[1] + e01[2] * e01[2])
    l02 = math.sqrt(e02[0] * e02[0] + e02[1] * e02[1] + e02[2] * e02[2])
    l12 = math.sqrt(e12[0] * e12[0] + e12[1] * e12[1] + e12[2] * e12[2])
    scale = max(max(l01, l02), l12)
    if not scale > 0.0:
        scale = 1.0
    nu = np.empty(3)
    nu[0] = e01[1] * e02[2] - e01[2] * e02[1]
    nu[1] = e01[2] * e02[0] - e01[0] * e02[2]
    nu[2] = e01[0] * e02[1] - e01[1] * e02[0]
    area2 = math.sqrt(nu[0] * nu[0] + nu[1] * nu[1] + nu[2] * nu[2])
    out[15] = 1.0 if area2 > COLLINEAR_TOL * scale * scale else 0.0
    div_area = area2 if area2 > 0.0 else 1.0
    for k in range(3):
        nu[k] = nu[k] / div_area
    b1 = e01 / (l01 if l01 > 0.0 else 1.0)
    b2 = np.empty(3)
    b2[0] = nu[1] * b1[2] - nu[2] * b1[1]
    b2[1] = nu[2] * b1[0] - nu[0] * b1[2]
    b2[2] = nu[0] * b1[1] - nu[1] * b1[0]
    for e, edge in enumerate((e01, e02, e12)):
        x = edge[0] * b1[0] + edge[1] * b1[1] + edge[2] * b1[2]
        y = edge[0] * b2[0] + edge[1] * b2[1] + edge[2] * b2[2]
        out[2 * e] = x / scale
        out[2 * e + 1] = y / scale
    for i in range(3):
        u0, u1, u2 = -normals[i, 0], -normals[i, 1], -normals[i, 2]
        s = u0 * nu[0] + u1 * nu[1] + u2 * nu[2]
        wx = u0 * b1[0] + u1 * b1[1] + u2 * b1[2]
        wy = u0 * b2[0] + u1 * b2[1] + u2 * b2[2]
        cos_phi = math.sqrt(wx * wx + wy * wy)
        if cos_phi > 0.0:
            out[6 + 2 * i] = wx / cos_phi
            out[7 + 2 * i] = wy / cos_phi
            out[12 + i] = s * s
        else:
            out[6 + 2 * i] = wx
            out[7 + 2 * i] = wy
            out[12 + i] = 1.0


@_jit
def _slack(f: np.ndarray, alpha: float, g: np.ndarray, theta: np.ndarray) -> float:
    sa = math.sin(alpha)
    sa2 = sa * sa
    ca = math.cos(alpha)
    if f[15] == 0.0 or f[12] >= sa2 or f[13] >= sa2 or f[14] >= sa2:
        return -math.pi
    # m[i, side] . e for the edges each contact uses.
    mx = np.empty((3, 2))
    my = np.empty((3, 2))
    for i in range(3):
        k = math.sqrt(max(sa2 - f[12 + i], 0.0))
        wx, wy = f[6 + 2 * i], f[7 + 2 * i]
        wpx, wpy = -wy, wx
        mx[i, 0] = k * wx + -ca * wpx
        my[i, 0] = k * wy + -ca * wpy
        mx[i, 1] = k * wx + ca * wpx
        my[i, 1] = k * wy + ca * wpy
    e01x, e01y, e02x, e02y, e12x, e12y = f[0], f[1], f[2], f[3], f[4], f[5]
    count = 0
    for side in range(2):
        g[count, 0] = mx[0, side] * e01x + my[0, side] * e01y
        g[count, 1] = mx[0, side] * e02x + my[0, side] * e02y
        count += 1
    px = np.empty(4)
    py = np.empty(4)
    c = np.empty(4)
    for side in range(2):
        px[side] = -(mx[1, side] * e01x + my[1, side] * e01y)
        py[side] = 0.0
        c[side] = mx[1, side] * e12x + my[1, side] * e12y
        px[2 + side] = 0.0
        py[2 + side] = -(mx[2, side] * e02x + my[2, side] * e02y)
        c[2 + side] = -(mx[2, side] * e12x + my[2, side] * e12y)
    for r in range(4):
        if c[r] == 0.0:
            g[count, 0] = px[r]
            g[count, 1] = py[r]
            count += 1
    for r in range(4):
        for q in range(r + 1, 4):
            if c[r] * c[q] < 0.0:
                sg = 1.0 if c[r] > 0.0 else -1.0
                g[count, 0] = sg * (c[r] * px[q] - c[q] * px[r])
                g[count, 1] = sg * (c[r] * py[q] - c[q] * py[r])
                count += 1
    for t in range(count):
        if g[t, 0] == 0.0 and g[t, 1] == 0.0:
            return -math.pi
        theta[t] = math.atan2(g[t, 1], g[t, 0])
    # Insertion sort of at most 12 angles.
    for t in range(1, count):
        v = theta[t]
        s = t - 1
        while s >= 0 and theta[s] > v:
            theta[s + 1] = theta[s]
            s -= 1
        theta[s + 1] = v
    gap = theta[0] + 2.0 * math.pi - theta[count - 1]
    for t in range(1, count):
        gap = max(gap, theta[t] - theta[t - 1])
    return gap - math.pi


@_jit
def _itp_point(
    a: float, b: float, fa: float, fb: float, eps: float, steps_left: float, kappa1: float
) -> float:
    half = 0.5 * (a + b)
    width = b - a
    radius = eps * 2.0**steps_left - 0.5 * width
    delta = kappa1 * width * width
    denom = fb - fa
    x_f = (fb * a - fa * b) / denom if denom > 0.0 else half
    sigma = 1.0 if half >= x_f else -1.0
    x_t = x_f + sigma * delta if delta <= abs(half - x_f) else half
    return x_t if abs(x_t - half) <= radius else half - sigma * radius


@_jit
def _breaks(f: np.ndarray, out: np.ndarray) -> None:
    ex, ey = f[4], f[5]
    for i in range(2):
        wx, wy = f[8 + 2 * i], f[9 + 2 * i]
        a = wx * ex + wy * ey
        b = -wy * ex + wx * ey
        sin2 = (b * b + f[13 + i] * a * a) / max(a * a + b * b, 1e-300)
        out[1 + i] = math.asin(math.sqrt(min(max(sin2, 0.0), 1.0)))
    if out[2] < out[1]:
        out[1], out[2] = out[2], out[1]
    out[0] = math.asin(math.sqrt(min(max(max(max(f[12], f[13]), f[14]), 0.0), 1.0)))


@_jit
def _alpha_star(
    f: np.ndarray,
    alpha: float,
    fc: bool,
    f_at: float,
    resolution: float,
    g: np.ndarray,
    theta: np.ndarray,
    brk: np.ndarray,
) -> float:
    _breaks(f, brk)
    lo = brk[0]
    hi = ALPHA_MAX
    f_hi = _slack(f, hi, g, theta)
    if f_hi <= 0.0:
        return 0.5 * math.pi
    f_lo = -math.pi
    if fc and alpha < hi:
        hi, f_hi = alpha, f_at
    if not fc and alpha > lo:
        lo, f_lo = alpha, f_at
    lo = min(lo, hi)
    eps = 0.5 * resolution
    step = 0.5 * eps
    if hi - lo > 2.0 * eps:
        for col in range(3):
            x = brk[col] + step
            if not (x > lo and x < hi):
                continue
            fx = _slack(f, x, g, theta)
            if fx > 0.0:
                hi, f_hi = x, fx
                y = brk[col] - step
                if y > lo:
                    fy = _slack(f, y, g, theta)
                    if fy > 0.0:
                        hi, f_hi = y, fy
                    else:
                        lo, f_lo = y, fy
                break
            lo, f_lo = x, fx
    width0 = hi - lo
    n_max = math.ceil(math.log2(max(width0, 2.0 * eps) / (2.0 * eps))) + ITP_SLACK_STEPS
    kappa1 = ITP_KAPPA1 / max(width0, 2.0 * eps)
    j = 0.0
    side = 0.0
    while hi - lo > 2.0 * eps:
        x = _itp_point(lo, hi, f_lo, f_hi, eps, n_max - j, kappa1)
        x = min(max(x, np.nextafter(lo, hi)), np.nextafter(hi, lo))
        fx = _slack(f, x, g, theta)
        if fx > 0.0:
            if side == 1.0:
                ratio = 1.0 - fx / f_hi
                f_lo *= ratio if ratio > 0.0 else 0.5
            hi, f_hi, side = x, fx, 1.0
        else:
            if side == -1.0 and f_lo < 0.0:
                ratio = 1.0 - fx / f_lo
                f_hi *= ratio if ratio > 0.0 else 0.5
            lo, f_lo, side = x, fx, -1.0
        j += 1.0
    return hi


@_jit
def triples(
    points: np.ndarray, normals: np.ndarray, alpha: float, margin: bool, resolution: float
) -> tuple[np.ndarray, np.ndarray]:
    """Verdicts and margins ``alpha - alpha*`` [rad] (NaN unless ``margin``) of n triples.

    ``points`` and ``normals`` have shape (n, 3, 3); the margin's sign is the verdict's.
    """
    n = points.shape[0]
    verdict = np.zeros(n, dtype=np.bool_)
    margins = np.full(n, np.nan)
    f = np.empty(_FRAME)
    g = np.empty((12, 2))
    theta = np.empty(12)
    brk = np.empty(3)
    for t in range(n):
        _frame(points[t], normals[t], f)
        f_at = _slack(f, alpha, g, theta)
        fc = f_at > 0.0
        verdict[t] = fc
        if margin:
            m = alpha - _alpha_star(f, alpha, fc, f_at, resolution, g, theta, brk)
            margins[t] = max(m, 0.0) if fc else min(m, 0.0)
    return verdict, margins


#: :func:`single` status: the triple was decided here.
SINGLE_OK = 0
#: :func:`single` status: not decided here (a non-finite value, a normal near zero,
#: contacts near coincident or collinear): the caller's full validation decides.
SINGLE_CHECK = 1


@_jit
def single(both: np.ndarray, alpha: float, resolution: float) -> tuple[int, bool, float]:
    """Verdict and margin of ONE triple, with the input checks done in the same pass.

    ``both`` is (2, 3, 3): the three points, then the three outward normals (not
    yet normalised; they are normalised in place). Returns ``(status, verdict,
    margin)``; with ``status == SINGLE_CHECK`` nothing is decided: some value is
    not finite, a normal is (nearly) zero, or the contacts are (nearly)
    coincident or collinear -- the thresholds of ``handgrasp.closure``'s checks
    are met within a factor of two, so that whenever this returns a result those
    checks (exactly rounded there) pass. The arithmetic after the checks is the
    batched kernel's (:func:`triples`): the same verdict and margin.
    """
    points = both[0]
    normals = both[1]
    for r in range(3):
        for d in range(3):
            if not (math.isfinite(points[r, d]) and math.isfinite(normals[r, d])):
                return SINGLE_CHECK, False, math.nan
    for r in range(3):
        x, y, z = normals[r, 0], normals[r, 1], normals[r, 2]
        norm = math.sqrt(x * x + y * y + z * z)
        if norm < 2e-12:
            return SINGLE_CHECK, False, math.nan
        normals[r, 0] = x / norm
        normals[r, 1] = y / norm
        normals[r, 2] = z / norm
    # Coincident or collinear contacts (handgrasp.closure._check_degenerate_three).
    sq0 = sq1 = sq2 = 0.0
    for d in range(3):
        c = (points[0, d] + points[1, d] + points[2, d]) / 3.0
        sq0 += (points[0, d] - c) ** 2
        sq1 += (points[1, d] - c) ** 2
        sq2 += (points[2, d] - c) ** 2
    reach = 2.0 * COLLINEAR_TOL * max(math.sqrt(max(max(sq0, sq1), sq2)), 1e-300)
    for a in range(2):
        for b in range(a + 1, 3):
            dx = points[a, 0] - points[b, 0]
            dy = points[a, 1] - points[b, 1]
            dz = points[a, 2] - points[b, 2]
            if math.sqrt(dx * dx + dy * dy + dz * dz) <= reach:
                return SINGLE_CHECK, False, math.nan
    e1x, e1y, e1z = (
        points[1, 0] - points[0, 0],
        points[1, 1] - points[0, 1],
        points[1, 2] - points[0, 2],
    )
    e2x, e2y, e2z = (
        points[2, 0] - points[0, 0],
        points[2, 1] - points[0, 1],
        points[2, 2] - points[0, 2],
    )
    cx = e1y * e2z - e1z * e2y
    cy = e1z * e2x - e1x * e2z
    cz = e1x * e2y - e1y * e2x
    frob = sq0 + sq1 + sq2
    prod = (cx * cx + cy * cy + cz * cz) / 3.0
    s0_sq = 0.5 * (frob + math.sqrt(max(frob * frob - 4.0 * prod, 0.0)))
    s1_sq = prod / s0_sq if s0_sq > 0.0 else 0.0
    if s1_sq <= 4.0 * COLLINEAR_TOL * COLLINEAR_TOL * s0_sq:
        return SINGLE_CHECK, False, math.nan
    f = np.empty(_FRAME)
    g = np.empty((12, 2))
    theta = np.empty(12)
    brk = np.empty(3)
    _frame(points, normals, f)
    f_at = _slack(f, alpha, g, theta)
    fc = f_at > 0.0
    m = alpha - _alpha_star(f, alpha, fc, f_at, resolution, g, theta, brk)
    return SINGLE_OK, fc, max(m, 0.0) if fc else min(m, 0.0)
