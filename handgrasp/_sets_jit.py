"""Membership of points in chain sets (:func:`handgrasp.region_sets.chain_member`), compiled.

The same arithmetic as the NumPy version, per (point, chain row) pair, so that
the tens of thousands of pairs of one construction cost no array temporaries.
Importing this module imports numba; the cache is the same as for
:mod:`handgrasp._fc3_jit` (``NUMBA_CACHE_DIR``, next to this file, or the user
cache; else compiled once per process).
"""

from __future__ import annotations

import math

import numpy as np

from handgrasp._fc3_jit import _jit

_CHAIN_CONES = 3


@_jit
def _interval(w0: np.ndarray, e: np.ndarray, axis: np.ndarray, cos2: float) -> tuple[float, float]:
    ek = e[0] * axis[0] + e[1] * axis[1] + e[2] * axis[2]
    wk = w0[0] * axis[0] + w0[1] * axis[1] + w0[2] * axis[2]
    ee = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    we = w0[0] * e[0] + w0[1] * e[1] + w0[2] * e[2]
    ww = w0[0] * w0[0] + w0[1] * w0[1] + w0[2] * w0[2]
    qa = ek * ek - cos2 * ee
    qb = wk * ek - cos2 * we
    qc = wk * wk - cos2 * ww
    disc = qb * qb - qa * qc
    sq = math.sqrt(max(disc, 0.0))
    safe = qa if qa != 0.0 else 1.0
    r1, r2 = (-qb - sq) / safe, (-qb + sq) / safe
    t_lo, t_hi = min(r1, r2), max(r1, r2)
    static = ee == 0.0
    if static:
        if qc > 0.0 and wk > 0.0:
            return -math.inf, math.inf
        return math.inf, -math.inf
    if qa > 0.0 and disc > 0.0:
        if ek > 0.0:
            return t_hi, math.inf
        if ek < 0.0:
            return -math.inf, t_lo
    if qa < 0.0 and disc > 0.0 and wk + 0.5 * (t_lo + t_hi) * ek > 0.0:
        return t_lo, t_hi
    return math.inf, -math.inf


@_jit
def chain_member(x: np.ndarray, chain: np.ndarray, rows: np.ndarray, cos2: float) -> np.ndarray:
    """True where ``x[i]`` (n, 3) is in the set ``chain[rows[i]]`` (chain: (m, CHAIN_WIDTH))."""
    n = x.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    w0 = np.empty(3)
    e = np.empty(3)
    width = chain.shape[1]
    for i in range(n):
        r = rows[i]
        lo = chain[r, width - 2]
        hi = chain[r, width - 1]
        for j in range(_CHAIN_CONES):
            if not lo < hi:
                break
            base = 11 * j
            for k in range(3):
                w0[k] = chain[r, base + k] + chain[r, base + 3] * x[i, k]
                e[k] = chain[r, base + 4 + k] + chain[r, base + 7] * x[i, k]
            a, b = _interval(w0, e, chain[r, base + 8 : base + 11], cos2)
            lo = max(lo, a)
            hi = min(hi, b)
        out[i] = lo < hi
    return out
