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
def _interval(
    w0x: float,
    w0y: float,
    w0z: float,
    ex: float,
    ey: float,
    ez: float,
    ax: float,
    ay: float,
    az: float,
    cos2: float,
) -> tuple[float, float]:
    ek = ex * ax + ey * ay + ez * az
    wk = w0x * ax + w0y * ay + w0z * az
    ee = ex * ex + ey * ey + ez * ez
    we = w0x * ex + w0y * ey + w0z * ez
    ww = w0x * w0x + w0y * w0y + w0z * w0z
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
    width = chain.shape[1]
    for i in range(n):
        r = rows[i]
        c = chain[r]
        lo = c[width - 2]
        hi = c[width - 1]
        px, py, pz = x[i, 0], x[i, 1], x[i, 2]
        for j in range(_CHAIN_CONES):
            if not lo < hi:
                break
            b = 11 * j
            s, g = c[b + 3], c[b + 7]
            a, t = _interval(
                c[b] + s * px, c[b + 1] + s * py, c[b + 2] + s * pz,
                c[b + 4] + g * px, c[b + 5] + g * py, c[b + 6] + g * pz,
                c[b + 8], c[b + 9], c[b + 10], cos2,
            )  # fmt: skip
            lo = max(lo, a)
            hi = min(hi, t)
        out[i] = lo < hi
    return out


@_jit
def clip_convex(
    subj: np.ndarray,
    subj_start: np.ndarray,
    subj_of: np.ndarray,
    clip: np.ndarray,
    clip_start: np.ndarray,
    clip_of: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Polygon ``subj_of[i]`` clipped by the convex polygons ``clip_of[i, :]`` (-1: none).

    Rings are vertex runs ``subj[subj_start[k]:subj_start[k + 1]]`` (either
    orientation, not closed); so are the clip rings. Sutherland-Hodgman, one
    clip edge at a time, points on an edge kept; vertices closer to the
    previous one than 1e-9 of the subject's extent dropped. Returns (vertices (V, 2),
    start (n + 1,)) of the results, in the subject's orientation; a result
    with fewer than three vertices is empty.
    """
    n = subj_of.shape[0]
    cap = 0
    for i in range(n):
        s = subj_of[i]
        m = subj_start[s + 1] - subj_start[s]
        for j in range(clip_of.shape[1]):
            c = clip_of[i, j]
            if c >= 0:
                m += clip_start[c + 1] - clip_start[c]
        cap = max(cap, m)
    cur = np.empty((cap + 1, 2))
    nxt = np.empty((cap + 1, 2))
    out = np.empty((n * (cap + 1), 2))
    start = np.zeros(n + 1, dtype=np.int64)
    used = 0
    for i in range(n):
        s = subj_of[i]
        k = 0
        for v in range(subj_start[s], subj_start[s + 1]):
            cur[k, 0] = subj[v, 0]
            cur[k, 1] = subj[v, 1]
            k += 1
        for j in range(clip_of.shape[1]):
            c = clip_of[i, j]
            if c < 0 or k < 3:
                continue
            c0, c1 = clip_start[c], clip_start[c + 1]
            # Orientation of the clip ring (twice its signed area).
            area2 = 0.0
            for e in range(c0, c1):
                f = e + 1 if e + 1 < c1 else c0
                area2 += clip[e, 0] * clip[f, 1] - clip[f, 0] * clip[e, 1]
            sign = 1.0 if area2 > 0.0 else -1.0
            for e in range(c0, c1):
                if k < 3:
                    break
                f = e + 1 if e + 1 < c1 else c0
                ax, ay = clip[e, 0], clip[e, 1]
                dx, dy = clip[f, 0] - ax, clip[f, 1] - ay
                q = 0
                px, py = cur[k - 1, 0], cur[k - 1, 1]
                sp = sign * (dx * (py - ay) - dy * (px - ax))
                for v in range(k):
                    x, y = cur[v, 0], cur[v, 1]
                    sv = sign * (dx * (y - ay) - dy * (x - ax))
                    if sv >= 0.0:
                        if sp < 0.0:
                            t = sp / (sp - sv)
                            nxt[q, 0] = px + t * (x - px)
                            nxt[q, 1] = py + t * (y - py)
                            q += 1
                        nxt[q, 0] = x
                        nxt[q, 1] = y
                        q += 1
                    elif sp > 0.0:
                        t = sp / (sp - sv)
                        nxt[q, 0] = px + t * (x - px)
                        nxt[q, 1] = py + t * (y - py)
                        q += 1
                    px, py, sp = x, y, sv
                cur, nxt = nxt, cur
                k = q
        # Drop vertices within a 1e-9 fraction of the subject's extent of the
        # previous one (an edge through a vertex emits it twice, up to rounding):
        # GEOS overlays fail on such near-zero edges, and dropping a vertex of a
        # convex polygon only shrinks it.
        lo_x, hi_x = math.inf, -math.inf
        lo_y, hi_y = math.inf, -math.inf
        for v in range(subj_start[s], subj_start[s + 1]):
            lo_x, hi_x = min(lo_x, subj[v, 0]), max(hi_x, subj[v, 0])
            lo_y, hi_y = min(lo_y, subj[v, 1]), max(hi_y, subj[v, 1])
        eps = 1e-9 * max(hi_x - lo_x, hi_y - lo_y)
        q = 0
        for v in range(k):
            if q > 0:
                p = used + q - 1
                if abs(cur[v, 0] - out[p, 0]) <= eps and abs(cur[v, 1] - out[p, 1]) <= eps:
                    continue
            out[used + q, 0] = cur[v, 0]
            out[used + q, 1] = cur[v, 1]
            q += 1
        while q > 1:
            p = used + q - 1
            if abs(out[used, 0] - out[p, 0]) > eps or abs(out[used, 1] - out[p, 1]) > eps:
                break
            q -= 1
        if q < 3:
            q = 0
        used += q
        start[i + 1] = used
    return out[:used].copy(), start


@_jit
def convex_hulls(xy: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of each run ``xy[start[k]:start[k + 1]]``, each run sorted by (y, x).

    Andrew's monotone chain (along y); points on a hull edge (collinear, to
    rounding) are dropped. Returns (vertices (V, 2), start (n + 1,)); each hull
    starts at its lowest point (least y, then least x) and runs clockwise, the
    vertex order of GEOS's hulls. A hull of fewer than three vertices (all points
    collinear) is empty.
    """
    n = start.shape[0] - 1
    out = np.empty((2 * xy.shape[0] + 1, 2))
    out_start = np.zeros(n + 1, dtype=np.int64)
    used = 0
    for r in range(n):
        lo, hi = start[r], start[r + 1]
        base = used
        k = 0
        # Lower chain, then upper chain (the last point of each is the first of the other).
        for half in range(2):
            floor = k + 2  # this chain holds at least two points before a pop
            for step in range(hi - lo):
                v = lo + step if half == 0 else hi - 1 - step
                x, y = xy[v, 0], xy[v, 1]
                while k >= floor:
                    ax, ay = out[base + k - 2, 0], out[base + k - 2, 1]
                    bx, by = out[base + k - 1, 0], out[base + k - 1, 1]
                    if (bx - ax) * (y - ay) - (by - ay) * (x - ax) > 0.0:
                        break
                    k -= 1
                out[base + k, 0] = x
                out[base + k, 1] = y
                k += 1
            k -= 1  # the chain's last point starts the next one
        if k < 3:
            k = 0
        # Counter-clockwise from the lowest point: reverse all but that one.
        a, b = base + 1, base + k - 1
        while a < b:
            for c in range(2):
                out[a, c], out[b, c] = out[b, c], out[a, c]
            a += 1
            b -= 1
        used += k
        out_start[r + 1] = used
    return out[:used].copy(), out_start
