"""The exact three-contact test and its friction-angle threshold, vectorised with NumPy.

This is the reference path; :mod:`handgrasp._fc3_jit` compiles the same
arithmetic per triple with numba, and :mod:`handgrasp.closure` picks one.

Test. Three non-collinear contacts have the internal forces
``f_0 = x e01 + y e02``, ``f_1 = -x e01 + z e12``, ``f_2 = -y e02 - z e12`` (edge
tensions ``c = (x, y, z)``; ``e_ij = p_j - p_i``), all in the grasp plane, where
the open friction cone of half-angle ``alpha`` leaves the open wedge between the
half-planes ``m_i+ . f_i > 0`` and ``m_i- . f_i > 0`` with
``m_i+- = sqrt(sin^2 alpha - sin^2 phi_i) w_i -+ cos(alpha) w_i'`` (``w_i`` the unit
in-plane projection of the inward normal, ``w_i'`` it turned by +90 degrees,
``phi_i`` the angle between the inward normal and the plane; empty when
``phi_i >= alpha``). The grasp is force closure iff these six strict linear
inequalities in ``c`` have a solution. Fourier-Motzkin elimination of ``z``
(only ``f_1`` and ``f_2`` hold it) leaves strict homogeneous inequalities
``g . (x, y) > 0``: the two of ``f_0``, every ``z``-row whose ``z`` coefficient
is zero, and for every two ``z``-rows with coefficients of opposite sign
``sign(c_r) (c_r p_q - c_q p_r)``. Those have a solution iff the vectors ``g``
lie in an open half-plane, i.e. iff the largest angular gap between their
directions exceeds pi. ``slack = largest gap - pi`` is a continuous function
of ``alpha`` that is positive exactly where the grasp is force closure; no
cone is linearised and nothing is sampled.

Threshold. ``alpha* = inf {alpha : slack(alpha) > 0}`` (the verdict is monotone
in ``alpha``: wider cones keep every solution). It is bracketed by
``max_i phi_i`` (below it some wedge is empty) and the half-space, and found by
the ITP method (interpolate, truncate, project; Oliveira & Takahashi, 2021):
as few steps as regula falsi where the slack is smooth, never more than
bisection plus one, and the bracket always keeps a non-FC angle below and an
FC angle above.
"""

from __future__ import annotations

import functools
import importlib
import itertools
import math
import os
from types import ModuleType
from typing import NamedTuple

import numpy as np

#: Environment variable: set to ``0`` to use the NumPy paths even where numba is installed.
JIT_ENV = "HANDGRASP_JIT"


def compiled(module: str) -> ModuleType | None:
    """The numba kernels ``handgrasp.<module>``, or None (numba missing, or ``JIT_ENV=0``).

    The switch is read at every call (setting it mid-process takes effect); the module
    is imported on first use, so that importing handgrasp does not import numba.
    """
    if os.environ.get(JIT_ENV, "1") == "0":
        return None
    return _import_compiled(module)


@functools.cache
def _import_compiled(module: str) -> ModuleType | None:
    try:
        return importlib.import_module(f"handgrasp.{module}")
    except ImportError:
        return None


#: Relative area below which three contacts count as collinear.
COLLINEAR_TOL = 1e-9
#: Largest half-angle tried: a cone of half-angle pi/2 is a half-space.
ALPHA_MAX = 0.5 * math.pi - 1e-12
#: ITP parameters: truncation ``kappa1 (b - a)^2`` with ``kappa1 = 0.2 / (b0 - a0)``;
#: ``ITP_SLACK_STEPS`` steps more than bisection are allowed.
ITP_KAPPA1 = 0.05
ITP_SLACK_STEPS = 2

# The four z-rows: (contact, side); their six pairs.
_Z_PAIRS = tuple(itertools.combinations(range(4), 2))


class TripleFrames(NamedTuple):
    """Per-triple quantities that do not depend on alpha, in grasp-plane coordinates."""

    #: Edges ``p1 - p0``, ``p2 - p0``, ``p2 - p1`` over the longest edge, shape (n, 3, 2).
    edges: np.ndarray
    #: Unit in-plane projections of the inward normals, shape (n, 3, 2).
    w: np.ndarray
    #: ``sin^2`` of the angle between each inward normal and the plane, shape (n, 3).
    sin_phi2: np.ndarray
    #: False for collinear (or coincident) contacts, shape (n,).
    valid: np.ndarray


def triple_frames(points: np.ndarray, normals: np.ndarray) -> TripleFrames:
    """Frames of n triples.

    Parameters
    ----------
    points : ndarray, shape (n, 3, 3)
        Contact points [m].
    normals : ndarray, shape (n, 3, 3)
        Outward unit normals.
    """
    p0, p1, p2 = points[:, 0], points[:, 1], points[:, 2]
    e01, e02, e12 = p1 - p0, p2 - p0, p2 - p1
    l01 = np.sqrt(np.sum(e01 * e01, axis=1))
    l02 = np.sqrt(np.sum(e02 * e02, axis=1))
    l12 = np.sqrt(np.sum(e12 * e12, axis=1))
    scale = np.maximum(np.maximum(l01, l02), l12)
    scale = np.where(scale > 0.0, scale, 1.0)
    nu = _cross(e01, e02)
    area2 = np.sqrt(np.sum(nu * nu, axis=1))
    valid = area2 > COLLINEAR_TOL * scale * scale
    nu = nu / np.where(area2 > 0.0, area2, 1.0)[:, None]
    b1 = e01 / np.where(l01 > 0.0, l01, 1.0)[:, None]
    b2 = _cross(nu, b1)
    basis = np.stack([b1, b2], axis=2)  # (n, 3, 2)
    edges = np.einsum("nek,nkd->ned", np.stack([e01, e02, e12], axis=1), basis)
    edges /= scale[:, None, None]
    u = -normals
    s = np.einsum("nik,nk->ni", u, nu)
    w = np.einsum("nik,nkd->nid", u, basis)
    cos_phi = np.sqrt(np.sum(w * w, axis=2))
    w /= np.where(cos_phi > 0.0, cos_phi, 1.0)[:, :, None]
    # A normal perpendicular to the plane has no wedge at any alpha < pi/2.
    sin_phi2 = np.where(cos_phi > 0.0, s * s, 1.0)
    return TripleFrames(edges, w, sin_phi2, valid)


def slack(frames: TripleFrames, alpha: np.ndarray) -> np.ndarray:
    """Largest angular gap minus pi of the eliminated constraints, shape (n,).

    Positive iff the triple is force closure at half-angle ``alpha`` (shape
    (n,), [rad]); ``-pi`` where some wedge is empty or the contacts are collinear.
    """
    sa2 = np.sin(alpha) ** 2
    ca = np.cos(alpha)
    k = np.sqrt(np.maximum(sa2[:, None] - frames.sin_phi2, 0.0))  # (n, 3)
    w = frames.w
    wp = np.stack([-w[..., 1], w[..., 0]], axis=-1)
    # m[:, i, side]: side 0 is m_i+, side 1 is m_i-.
    m = k[:, :, None, None] * w[:, :, None, :] + np.stack(
        [-ca[:, None, None] * wp, ca[:, None, None] * wp], axis=2
    )
    e01, e02, e12 = frames.edges[:, 0], frames.edges[:, 1], frames.edges[:, 2]

    def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return a[..., 0] * b[..., None, 0] + a[..., 1] * b[..., None, 1]

    g0 = np.stack([dot(m[:, 0], e01), dot(m[:, 0], e02)], axis=-1)  # (n, 2 sides, 2)
    zero = np.zeros_like(ca)[:, None]
    p1 = np.stack([-dot(m[:, 1], e01), np.broadcast_to(zero, (len(ca), 2))], axis=-1)
    p2 = np.stack([np.broadcast_to(zero, (len(ca), 2)), -dot(m[:, 2], e02)], axis=-1)
    p = np.concatenate([p1, p2], axis=1)  # (n, 4, 2)
    c = np.concatenate([dot(m[:, 1], e12), -dot(m[:, 2], e12)], axis=1)  # (n, 4)
    filler = g0[:, :1]  # a copy of a present vector changes no gap
    rows = [g0, np.where((c == 0.0)[..., None], p, filler)]
    for r, q in _Z_PAIRS:
        cr, cq = c[:, r, None], c[:, q, None]
        combo = np.sign(cr) * (cr * p[:, q] - cq * p[:, r])
        rows.append(np.where((cr * cq < 0.0)[:, None], combo[:, None], filler))
    g = np.concatenate(rows, axis=1)  # (n, 12, 2)
    theta = np.sort(np.arctan2(g[..., 1], g[..., 0]), axis=1)
    gaps = np.diff(theta, axis=1)
    wrap = theta[:, 0] + 2.0 * math.pi - theta[:, -1]
    out = np.maximum(gaps.max(axis=1), wrap) - math.pi
    # A zero constraint (0 > 0) admits nothing; so does an empty wedge.
    null = np.any((g[..., 0] == 0.0) & (g[..., 1] == 0.0), axis=1)
    empty = np.any(frames.sin_phi2 >= sa2[:, None], axis=1) | ~frames.valid
    return np.where(null | empty, -math.pi, out)


def breaks(frames: TripleFrames) -> np.ndarray:
    """The half-angles [rad] where the slack may jump, shape (n, 3), ascending.

    Column 0 is ``max_i phi_i`` (the last wedge opens); the others are the
    angles between the inward normals at contacts 1 and 2 and the line
    ``p1 - p2``, where a ``z`` coefficient changes sign and the eliminated
    constraints change. Between breaks the slack is continuous.
    """
    e = frames.edges[:, 2]
    w = frames.w[:, 1:]
    a = w[..., 0] * e[:, None, 0] + w[..., 1] * e[:, None, 1]
    b = -w[..., 1] * e[:, None, 0] + w[..., 0] * e[:, None, 1]
    sin2 = (b * b + frames.sin_phi2[:, 1:] * a * a) / np.maximum(a * a + b * b, 1e-300)
    psi = np.sort(np.arcsin(np.sqrt(np.clip(sin2, 0.0, 1.0))), axis=1)
    phi = np.arcsin(np.sqrt(np.clip(frames.sin_phi2.max(axis=1), 0.0, 1.0)))
    return np.column_stack([phi, psi])


def alpha_star(
    frames: TripleFrames,
    resolution: float,
    alpha: float | None = None,
    verdict: np.ndarray | None = None,
) -> np.ndarray:
    """``alpha*`` per triple [rad], at most ``resolution`` above the exact value.

    The value returned is an angle at which the triple was found FC (``pi/2``
    when no cone narrower than a half-space makes it FC). A known ``verdict``
    at ``alpha`` narrows the starting bracket. Probes just above and below
    each break first find the piece of continuous slack that holds
    ``alpha*`` (or pin it at a break); ITP steps then close the bracket.
    """
    n = frames.valid.shape[0]
    brk = breaks(frames)
    lo = brk[:, 0].copy()
    hi = np.full(n, ALPHA_MAX)
    f_hi = slack(frames, hi)
    never = f_hi <= 0.0
    f_lo = np.full(n, -math.pi)
    if alpha is not None and verdict is not None:
        at = np.full(n, alpha)
        f_at = slack(frames, at)
        fc = verdict & ~never & (at < hi)
        hi = np.where(fc, at, hi)
        f_hi = np.where(fc, f_at, f_hi)
        later = ~verdict & (at > lo)
        lo = np.where(later, at, lo)
        f_lo = np.where(later, f_at, f_lo)
    lo = np.minimum(lo, hi)
    eps = 0.5 * resolution
    step = 0.5 * eps
    done = never | (hi - lo <= 2.0 * eps)
    probing = ~done
    for col in range(brk.shape[1]):
        x = brk[:, col] + step
        idx = np.flatnonzero(probing & (x > lo) & (x < hi))
        fx = slack(_take(frames, idx), x[idx])
        up = fx > 0.0
        hi[idx[up]], f_hi[idx[up]] = x[idx[up]], fx[up]
        lo[idx[~up]], f_lo[idx[~up]] = x[idx[~up]], fx[~up]
        # FC just above the break: alpha* is at the break or below it.
        found = idx[up]
        probing[found] = False
        y = brk[found, col] - step
        below = found[y > lo[found]]
        y = brk[below, col] - step
        fy = slack(_take(frames, below), y)
        up = fy > 0.0
        hi[below[up]], f_hi[below[up]] = y[up], fy[up]
        lo[below[~up]], f_lo[below[~up]] = y[~up], fy[~up]
    width0 = hi - lo
    n_max = np.ceil(np.log2(np.maximum(width0, 2.0 * eps) / (2.0 * eps))) + ITP_SLACK_STEPS
    kappa1 = ITP_KAPPA1 / np.maximum(width0, 2.0 * eps)
    j = np.zeros(n)
    side = np.zeros(n)  # +1: hi moved last, -1: lo moved last
    live = ~never & (hi - lo > 2.0 * eps)
    while np.any(live):
        idx = np.flatnonzero(live)
        a, b, fa, fb = lo[idx], hi[idx], f_lo[idx], f_hi[idx]
        x = _itp_point(a, b, fa, fb, eps, n_max[idx] - j[idx], kappa1[idx])
        # Never the bracket's ends (rounding of a nearly closed bracket).
        x = np.clip(x, np.nextafter(a, b), np.nextafter(b, a))
        fx = slack(_take(frames, idx), x)
        up = fx > 0.0
        # Anderson-Bjorck: an end kept twice has its value scaled down, so that
        # the interpolation does not stall on one side of a curved slack.
        again = side[idx] == np.where(up, 1.0, -1.0)
        ratio_b = 1.0 - fx / np.where(fb > 0.0, fb, 1.0)
        ratio_a = 1.0 - fx / np.where(fa < 0.0, fa, -1.0)
        fa = np.where(up & again, fa * np.where(ratio_b > 0.0, ratio_b, 0.5), fa)
        fb = np.where(~up & again & (fa < 0.0), fb * np.where(ratio_a > 0.0, ratio_a, 0.5), fb)
        hi[idx] = np.where(up, x, b)
        f_hi[idx] = np.where(up, fx, fb)
        lo[idx] = np.where(up, a, x)
        f_lo[idx] = np.where(up, fa, fx)
        side[idx] = np.where(up, 1.0, -1.0)
        j[idx] += 1.0
        live[idx] = hi[idx] - lo[idx] > 2.0 * eps
    return np.where(never, 0.5 * math.pi, hi)


def _take(frames: TripleFrames, idx: np.ndarray) -> TripleFrames:
    return TripleFrames(*(arr[idx] for arr in frames))


def _itp_point(
    a: np.ndarray,
    b: np.ndarray,
    fa: np.ndarray,
    fb: np.ndarray,
    eps: float,
    steps_left: np.ndarray,
    kappa1: np.ndarray,
) -> np.ndarray:
    """Next ITP abscissa in ``(a, b)`` with ``fa <= 0 < fb``."""
    half = 0.5 * (a + b)
    width = b - a
    radius = eps * np.exp2(steps_left) - 0.5 * width
    delta = kappa1 * width * width
    denom = fb - fa
    x_f = np.where(denom > 0.0, (fb * a - fa * b) / np.where(denom > 0.0, denom, 1.0), half)
    sigma = np.where(half >= x_f, 1.0, -1.0)
    x_t = np.where(delta <= np.abs(half - x_f), x_f + sigma * delta, half)
    return np.where(np.abs(x_t - half) <= radius, x_t, half - sigma * radius)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out
