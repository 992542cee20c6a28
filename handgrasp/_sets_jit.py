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

from handgrasp._fc3_jit import jit_with

#: The kernels divide as NumPy does (inf or nan, no ZeroDivisionError): the NumPy
#: paths they equal do the same, and without the raising branches numba's refcount
#: pruning can drop the arrays' atomic reference counts around calls and loops.
_jit = jit_with(error_model="numpy")
#: Small tests inlined where they are called (in numba's IR): a call to a kernel
#: function is checked for an exception on return, and that branch keeps the
#: caller's arrays' reference counts, one atomic pair per array and call.
_inline = jit_with(inline="always", error_model="numpy")

_CHAIN_CONES = 3


@_inline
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


@_inline
def _in_chain(chain: np.ndarray, row: int, px: float, py: float, pz: float, cos2: float) -> bool:
    """Whether the point (px, py, pz) is in the chain set ``chain[row]``.

    The table and a row number, not a row view, and one way out of the loop: a
    view or a second exit costs an atomic reference count per call (numba's
    refcount pruning leaves them), more than the test on a few cones.
    """
    width = chain.shape[1]
    lo = chain[row, width - 2]
    hi = chain[row, width - 1]
    # The last cone first: the first (about the face's normal, the same for every t) is
    # what the callers' disk bounds already test, so it is the least likely to empty the
    # interval; max and min are exact, so the order does not change the answer.
    for jj in range(_CHAIN_CONES):
        j = _CHAIN_CONES - 1 - jj
        if lo < hi:  # once empty, the interval stays empty
            b = 11 * j
            s, g = chain[row, b + 3], chain[row, b + 7]
            a, t = _interval(
                chain[row, b] + s * px, chain[row, b + 1] + s * py, chain[row, b + 2] + s * pz,
                chain[row, b + 4] + g * px, chain[row, b + 5] + g * py,
                chain[row, b + 6] + g * pz, chain[row, b + 8], chain[row, b + 9],
                chain[row, b + 10], cos2,
            )  # fmt: skip
            lo = max(lo, a)
            hi = min(hi, t)
    return lo < hi


@_inline
def _in_chain_uv(
    chain: np.ndarray,
    row: int,
    origins: np.ndarray,
    axes: np.ndarray,
    f: int,
    u: float,
    v: float,
    cos2: float,
) -> bool:
    """:func:`_in_chain` of the point (u, v) of face ``f``'s plane (frame ``origins[f]``,
    ``axes[f]``)."""
    return _in_chain(
        chain, row,
        origins[f, 0] + (u * axes[f, 0, 0] + v * axes[f, 1, 0]),
        origins[f, 1] + (u * axes[f, 0, 1] + v * axes[f, 1, 1]),
        origins[f, 2] + (u * axes[f, 0, 2] + v * axes[f, 1, 2]), cos2,
    )  # fmt: skip


@_jit
def chain_member(x: np.ndarray, chain: np.ndarray, rows: np.ndarray, cos2: float) -> np.ndarray:
    """True where ``x[i]`` (n, 3) is in the set ``chain[rows[i]]`` (chain: (m, CHAIN_WIDTH))."""
    n = x.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        out[i] = _in_chain(chain, rows[i], x[i, 0], x[i, 1], x[i, 2], cos2)
    return out


@_jit
def chain_sample_tests(
    s_start: np.ndarray,
    off: np.ndarray,
    tri: np.ndarray,
    face_of: np.ndarray,
    cov: np.ndarray,
    has_chain: np.ndarray,
    chain: np.ndarray,
    chain_rows: np.ndarray,
    xyz: np.ndarray,
    cos2: float,
    uv: np.ndarray,
    disk: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The chain-sample pair tests of ``regions._Assembly._chains`` in one pass.

    The pairs are chain ``k`` (triple ``tri``, face ``face_of`` among the sampled
    faces, set ``chain[chain_rows]``) with each sample of its face in order
    (``s_start[face_of[k]]:s_start[face_of[k] + 1]``, 3-D ``xyz``), chain after chain,
    as ``regions.expand_ranges`` lists them; sample ``s`` of face position ``p`` is row
    ``s + off[p]`` of ``xyz`` and ``uv`` (the sample store's, not copied); ``cov``
    (3 * samples) and ``has_chain``
    (3 * faces) are the flat (sample, triple) coverage by exact certificates and
    (face, triple) presence of chains. A pair is tested when its (sample, triple) is
    not covered and another triple covers the sample or has a chain on the face; then
    its membership. Returns (tested, inside, useful: inside where another triple
    covers the sample, by an exact certificate or by a chain found inside it) per
    pair, the booleans the NumPy lines compute.

    ``disk[k] = (u, v, r2)`` with ``r2 >= 0`` bounds chain ``k`` by a disk of its
    face (samples' face coordinates ``uv``): a sample farther than ``sqrt(r2)``
    from (u, v) is outside the chain, as its membership would find (see
    ``regions._chain_disks``), and is not evaluated; ``r2 < 0``: no bound (``uv``
    is then not read).
    """
    n_chain = tri.shape[0]
    n = 0
    for k in range(n_chain):
        n += s_start[face_of[k] + 1] - s_start[face_of[k]]
    tested = np.zeros(n, dtype=np.bool_)
    inside = np.zeros(n, dtype=np.bool_)
    useful = np.zeros(n, dtype=np.bool_)
    chain_cov = np.zeros(cov.shape[0], dtype=np.bool_)
    i = 0
    for k in range(n_chain):
        t = tri[k]
        t1, t2 = (t + 1) % 3, (t + 2) % 3
        f3 = 3 * face_of[k]
        other_chain = has_chain[f3 + t1] or has_chain[f3 + t2]
        row = chain_rows[k]
        du0, dv0, r2 = disk[k, 0], disk[k, 1], disk[k, 2]
        o = off[face_of[k]]
        for s in range(s_start[face_of[k]], s_start[face_of[k] + 1]):
            b = 3 * s
            if not cov[b + t] and (other_chain or cov[b + t1] or cov[b + t2]):
                tested[i] = True
                near = True
                g = s + o
                if r2 >= 0.0:
                    du, dv = uv[g, 0] - du0, uv[g, 1] - dv0
                    near = not du * du + dv * dv > r2
                if near and _in_chain(chain, row, xyz[g, 0], xyz[g, 1], xyz[g, 2], cos2):
                    inside[i] = True
                    chain_cov[b + t] = True
            i += 1
    i = 0
    for k in range(n_chain):
        t = tri[k]
        t1, t2 = (t + 1) % 3, (t + 2) % 3
        for s in range(s_start[face_of[k]], s_start[face_of[k] + 1]):
            if inside[i]:
                b = 3 * s
                useful[i] = cov[b + t1] or chain_cov[b + t1] or cov[b + t2] or chain_cov[b + t2]
            i += 1
    return tested, inside, useful


@_jit
def gather_ranges(
    uv: np.ndarray, xyz: np.ndarray, start: np.ndarray, count: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows ``start[p] .. start[p] + count[p] - 1`` of ``uv`` (n, 2) and ``xyz`` (n, 3),
    range after range, and where each range starts in the copies (len(start) + 1)."""
    out_uv, at = gather_rows(uv, start, count)
    out_xyz, _ = gather_rows(xyz, start, count)
    return out_uv, out_xyz, at


@_jit
def gather_rows(
    a: np.ndarray, start: np.ndarray, count: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``start[p] .. start[p] + count[p] - 1`` of ``a`` (n, k), range after range,
    and where each range starts in the copy (len(start) + 1): ``a[idx]`` of
    ``polyhedron.expand_ranges``' indices, and the cumulative counts."""
    at = np.zeros(start.shape[0] + 1, dtype=np.int64)
    for p in range(start.shape[0]):
        at[p + 1] = at[p] + count[p]
    out = np.empty((at[-1], a.shape[1]))
    for p in range(start.shape[0]):
        for q in range(count[p]):
            for c in range(a.shape[1]):
                out[at[p] + q, c] = a[start[p] + q, c]
    return out, at


@_jit
def chain_open_faces(
    s_start: np.ndarray,
    whole_face: np.ndarray,
    whole_tri: np.ndarray,
    chain_face: np.ndarray,
    chain_tri: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The first steps of ``regions._Assembly._chains`` without the (chain, sample) pairs.

    Faces (positions among the sampled ones) own samples ``s_start[f]:s_start[f + 1]``.
    Certificates of whole faces (``whole_face``, ``whole_tri``) cover every sample of
    their face for their triple. Returns (the flat (sample, triple) coverage, 3 *
    samples; per face whether some chain there has a sample its triple leaves
    uncovered), the arrays the NumPy lines make from the pairs.
    """
    n_faces = s_start.shape[0] - 1
    cov = np.zeros(3 * s_start[n_faces], dtype=np.bool_)
    for i in range(whole_face.shape[0]):
        f, t = whole_face[i], whole_tri[i]
        for s in range(s_start[f], s_start[f + 1]):
            cov[3 * s + t] = True
    open_face = np.zeros(n_faces, dtype=np.bool_)
    for k in range(chain_face.shape[0]):
        f, t = chain_face[k], chain_tri[k]
        if open_face[f]:
            continue
        for s in range(s_start[f], s_start[f + 1]):
            if not cov[3 * s + t]:
                open_face[f] = True
                break
    return cov, open_face


@_jit
def in_convex_ring(xy: np.ndarray, start: np.ndarray, r: int, px: float, py: float) -> bool:
    """Whether (px, py) lies in the closed convex ring ``xy[start[r]:start[r + 1]]``:
    :func:`handgrasp.region_sets.in_convex_rings` for one point (no two edges see it
    on opposite sides), with the same arithmetic."""
    lo, hi = start[r], start[r + 1]
    neg = pos = False
    for k in range(lo, hi):
        n = k + 1 if k + 1 < hi else lo
        ax, ay = xy[k, 0], xy[k, 1]
        cross = (xy[n, 0] - ax) * (py - ay) - (xy[n, 1] - ay) * (px - ax)
        if cross < 0.0:
            neg = True
        elif cross > 0.0:
            pos = True
        if neg and pos:
            return False
    return True


@_jit
def chain_cover_tests(
    cov: np.ndarray,
    s_start: np.ndarray,
    off: np.ndarray,
    uv: np.ndarray,
    xyz: np.ndarray,
    cert_face: np.ndarray,
    cert_tri: np.ndarray,
    cert_rings: np.ndarray,
    xy: np.ndarray,
    ring_start: np.ndarray,
    chain_face: np.ndarray,
    chain_tri: np.ndarray,
    chain: np.ndarray,
    chain_rows: np.ndarray,
    cos2: float,
    disk: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The coverage by exact certificates and the pair tests of ``_Assembly._chains``.

    Face position ``p`` owns samples ``s_start[p]:s_start[p + 1]``, rows ``s + off[p]``
    of ``uv`` and ``xyz``. Certificate ``i`` (face position ``cert_face``, triple
    ``cert_tri``) covers the samples of its face that lie in each of its set polygons
    ``cert_rings[i]`` (convex
    rings ``xy, ring_start``; -1: a set holding the whole face), closed, as
    :func:`in_convex_ring` tests them; OR-ed into ``cov`` in place. Then
    :func:`chain_sample_tests` on the pairs (chain ``k``, each sample of its face in
    order), chain after chain: the same (tested, inside, useful) over those pairs
    (``disk``: its bounds of the chains).
    """
    for i in range(cert_face.shape[0]):
        f, t = cert_face[i], cert_tri[i]
        o = off[f]
        for s in range(s_start[f], s_start[f + 1]):
            key = 3 * s + t
            if cov[key]:
                continue
            held = True
            for level in range(cert_rings.shape[1]):
                r = cert_rings[i, level]
                if r >= 0 and not in_convex_ring(xy, ring_start, r, uv[s + o, 0], uv[s + o, 1]):
                    held = False
                    break
            if held:
                cov[key] = True
    n_chain = chain_face.shape[0]
    has_chain = np.zeros(3 * (s_start.shape[0] - 1), dtype=np.bool_)
    for k in range(n_chain):
        has_chain[3 * chain_face[k] + chain_tri[k]] = True
    return chain_sample_tests(
        s_start, off, chain_tri, chain_face, cov, has_chain, chain, chain_rows, xyz, cos2, uv,
        disk,
    )  # fmt: skip


@_jit
def chain_radii(
    chain: np.ndarray,
    rows: np.ndarray,
    origins: np.ndarray,
    axes: np.ndarray,
    faces: np.ndarray,
    centre: np.ndarray,
    ang: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    cos2: float,
    tol: float,
    split: int,
    rounds: int,
) -> np.ndarray:
    """Ray ``i``'s reach inside the chain set ``chain[rows[i]]`` from its interior point.

    The ray leaves ``centre[i]`` (uv on face ``faces[i]``, frame ``origins``,
    ``axes``) at angle ``ang[i]`` and ends on the box ``[lo[i], hi[i]]``. The
    search of the NumPy ``radius`` in :func:`handgrasp.region_sets._oracle_polygon_points`:
    the box end if the oracle accepts it, else up to ``rounds`` rounds of
    ``split - 1`` probes each, stopping once the bracket is ``tol / 4`` wide;
    returns the last accepted radius (0 if none).
    """
    n = rows.shape[0]
    out = np.zeros(n)
    for i in range(n):
        f = faces[i]
        out[i] = _chain_radius(
            chain, rows[i], origins, axes, f, centre[i, 0], centre[i, 1], ang[i],
            lo[i, 0], lo[i, 1], hi[i, 0], hi[i, 1], cos2, tol, split, rounds,
        )  # fmt: skip
    return out


@_jit
def _chain_radius(
    chain: np.ndarray,
    row: int,
    origins: np.ndarray,
    axes: np.ndarray,
    f: int,
    cu: float,
    cv: float,
    ang: float,
    lo_u: float,
    lo_v: float,
    hi_u: float,
    hi_v: float,
    cos2: float,
    tol: float,
    split: int,
    rounds: int,
) -> float:
    """One ray of :func:`chain_radii` (chain ``chain[row]``, on face ``f``).

    Written with one way out (flags where a search would break), as
    :func:`_in_chain` is, so that its arrays cost no reference counts.
    """
    eu, ev = math.cos(ang), math.sin(ang)
    r_box = math.inf
    if eu > 0:
        r_box = min(r_box, (hi_u - cu) / eu)
    elif eu < 0:
        r_box = min(r_box, (lo_u - cu) / eu)
    if ev > 0:
        r_box = min(r_box, (hi_v - cv) / ev)
    elif ev < 0:
        r_box = min(r_box, (lo_v - cv) / ev)
    r_box = max(r_box, 0.0)
    u, v = cu + r_box * eu, cv + r_box * ev
    whole = _in_chain_uv(chain, row, origins, axes, f, u, v, cos2)
    r_lo, r_hi = 0.0, r_box
    if not whole:
        for _ in range(rounds):
            # Once the bracket is narrow it stays as it is: the remaining rounds are idle.
            if r_hi - r_lo > 0.25 * tol:
                width = r_hi - r_lo
                new_lo, new_hi = r_lo, r_hi
                probing = True
                for k in range(1, split):
                    if probing:
                        r = r_lo + width * (k / split)
                        u, v = cu + r * eu, cv + r * ev
                        if _in_chain_uv(chain, row, origins, axes, f, u, v, cos2):
                            new_lo = r
                        else:
                            new_hi = r
                            probing = False
                r_lo, r_hi = new_lo, new_hi
    return r_box if whole else r_lo


@_jit
def chain_polygon_points(
    chain: np.ndarray,
    rows: np.ndarray,
    origins: np.ndarray,
    axes: np.ndarray,
    faces: np.ndarray,
    centre: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    n_rays: np.ndarray,
    cos2: float,
    tol: float,
    split: int,
    search_rounds: int,
    refine_rounds: int,
) -> tuple[np.ndarray, np.ndarray]:
    """``region_sets._oracle_polygon_points`` of chain sets, row by row.

    Row ``j`` is the set ``chain[rows[j]]`` on face ``faces[j]`` with interior
    point ``centre[j]`` and box [lo, hi]: ``n_rays[j]`` evenly spaced rays, then
    ``_refine_rays``' rounds (a stable sort by angle, the middle of every arc
    not yet found within ``tol`` asked of the oracle, the ones it passes by more
    than ``tol`` added), the arithmetic of the NumPy path in the same order.
    Returns (row, uv) grouped by row, each row's points in the NumPy path's
    order: the same values.
    """
    two_pi = 2.0 * math.pi
    m = rows.shape[0]
    total = 0
    for j in range(m):
        total += n_rays[j]
    cap = max(2 * total, 16)
    out_r = np.empty(cap, dtype=np.int64)
    out_uv = np.empty((cap, 2))
    n_out = 0
    for j in range(m):
        row = rows[j]
        f = faces[j]
        c0, c1 = centre[j, 0], centre[j, 1]
        l0, l1, h0, h1 = lo[j, 0], lo[j, 1], hi[j, 0], hi[j, 1]
        k = n_rays[j]
        size = max(4 * k, 16)
        ang = np.empty(size)
        rad = np.empty(size)
        pid = np.empty(size, dtype=np.int64)
        good = np.full(size, -1, dtype=np.int64)
        for q in range(k):
            ang[q] = two_pi * q / k
            rad[q] = _chain_radius(
                chain, row, origins, axes, f, c0, c1, ang[q], l0, l1, h0, h1, cos2, tol, split,
                search_rounds,
            )  # fmt: skip
            pid[q] = q
        n_id = k
        for _ in range(refine_rounds):
            order = np.argsort(ang[:k], kind="mergesort")
            ang[:k], rad[:k], pid[:k] = ang[:k][order], rad[:k][order], pid[:k][order]
            add_a = np.empty(k)
            add_r = np.empty(k)
            added = 0
            for i in range(k):
                last = i == k - 1
                nx = 0 if last else i + 1
                a1 = ang[nx] + (two_pi if last else 0.0)
                v0u = c0 + rad[i] * math.cos(ang[i])
                v0v = c1 + rad[i] * math.sin(ang[i])
                v1u = c0 + rad[nx] * math.cos(a1)
                v1v = c1 + rad[nx] * math.sin(a1)
                du = 0.5 * (v0u + v1u) - c0
                dv = 0.5 * (v0v + v1v) - c1
                arc = 2 * pid[nx] + (1 if last else 0)
                if not (abs(a1 - ang[i]) > 1e-6 and good[pid[i]] != arc):
                    continue
                mid_ang = math.atan2(dv, du) % two_pi
                mid_r = math.sqrt(du * du + dv * dv)
                b_r = _chain_radius(
                    chain, row, origins, axes, f, c0, c1, mid_ang, l0, l1, h0, h1, cos2, tol,
                    split, search_rounds,
                )  # fmt: skip
                if b_r - mid_r > tol:
                    add_a[added], add_r[added] = mid_ang, b_r
                    added += 1
                else:
                    good[pid[i]] = arc
            if added == 0:
                break
            if k + added > size or n_id + added > size:
                size = 2 * (max(k, n_id) + added)
                a2, r2, p2 = np.empty(size), np.empty(size), np.empty(size, dtype=np.int64)
                g2 = np.full(size, -1, dtype=np.int64)
                a2[:k], r2[:k], p2[:k] = ang[:k], rad[:k], pid[:k]
                g2[:n_id] = good[:n_id]
                ang, rad, pid, good = a2, r2, p2, g2
            for q in range(added):
                ang[k + q], rad[k + q], pid[k + q] = add_a[q], add_r[q], n_id + q
            k += added
            n_id += added
        if n_out + k > cap:
            cap = 2 * (n_out + k)
            or2, ou2 = np.empty(cap, dtype=np.int64), np.empty((cap, 2))
            or2[:n_out], ou2[:n_out] = out_r[:n_out], out_uv[:n_out]
            out_r, out_uv = or2, ou2
        for q in range(k):
            out_r[n_out + q] = j
            out_uv[n_out + q, 0] = c0 + rad[q] * math.cos(ang[q])
            out_uv[n_out + q, 1] = c1 + rad[q] * math.sin(ang[q])
        n_out += k
    return out_r[:n_out], out_uv[:n_out]


@_inline
def _before(a: float, b: float) -> bool:
    """The order of numba's float sorts (``lt_floats``): ascending, NaN last."""
    return a < b or (math.isnan(b) and not math.isnan(a))


@_jit
def _sort_three(key: np.ndarray, b: np.ndarray, c: np.ndarray, k: int) -> None:
    """Sort ``key[:k]`` in place, stably, ``b[:k]`` and ``c[:k]`` along: the order of
    ``np.argsort(key[:k], kind="mergesort")`` (a stable sort under numba's float order
    has one result), by insertion, which on the nearly sorted angles of a refinement
    round costs little and needs no arrays."""
    for q in range(1, k):
        kq, bq, cq = key[q], b[q], c[q]
        w = q
        while w > 0 and _before(kq, key[w - 1]):
            key[w], b[w], c[w] = key[w - 1], b[w - 1], c[w - 1]
            w -= 1
        key[w], b[w], c[w] = kq, bq, cq


@_inline
def _conic_at1(
    j: int,
    th: float,
    ca: float,
    sa: float,
    nk: np.ndarray,
    nb1: np.ndarray,
    nb2: np.ndarray,
    h: np.ndarray,
    k2: np.ndarray,
    b12: np.ndarray,
    b22: np.ndarray,
    a2: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[float, float, bool]:
    """The conic point of row ``j`` at generator angle ``th``: (u, v, accepted), the
    arithmetic of the NumPy ``at`` of ``region_sets._conic_points`` in the same order
    (IEEE division: ``t`` is infinite or NaN where the generator is parallel to the
    plane), so the two give the same bits; accepted where t > 0 is finite and (u, v)
    inside the row's box [lo, hi]."""
    c = math.cos(th)
    s = math.sin(th)
    ng = ca * nk[j] + sa * (c * nb1[j] + s * nb2[j])
    t = h[j] / ng
    u = a2[j, 0] + t * (ca * k2[j, 0] + sa * (c * b12[j, 0] + s * b22[j, 0]))
    v = a2[j, 1] + t * (ca * k2[j, 1] + sa * (c * b12[j, 1] + s * b22[j, 1]))
    l0, l1, h0, h1 = lo[j, 0], lo[j, 1], hi[j, 0], hi[j, 1]  # read on every path
    ok = t > 0.0 and math.isfinite(t)
    ok = ok and u >= l0 and u <= h0 and v >= l1 and v <= h1
    return u, v, ok


@_jit
def _dot3(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> float:
    """A 3-term dot product summed in ``region_sets._dot3``'s order: (x z) first."""
    return (ax * bx + az * bz) + ay * by


@jit_with(error_model="numpy")
def conic_setup(
    apex: np.ndarray,
    axis: np.ndarray,
    origin: np.ndarray,
    frame: np.ndarray,
    normal: np.ndarray,
    offset: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    cos2: float,
) -> tuple[np.ndarray, ...]:
    """The set-up of ``region_sets._conic_points`` per row, in its arithmetic.

    Returns the per-row terms of :func:`_conic_at1` (nk, nb1, nb2, h (m,); k2, b12,
    b22, a2 (m, 2)) and the crossings of the conic with the box edges: their rows
    and the two components (along b2, along b1) of each crossing's unit generator,
    whose ``arctan2`` (NumPy's, taken by the caller) is its angle. The tangent basis
    is ``cones.tangent_basis``'s, the box edges and the roots of the edge quadratics
    are the NumPy lines', in the same order (crossings by row, edge, root); dot
    products of three terms are summed as :func:`_dot3`.
    """
    m = apex.shape[0]
    nk, nb1, nb2, h = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    k2, b12, b22, a2 = np.empty((m, 2)), np.empty((m, 2)), np.empty((m, 2)), np.empty((m, 2))
    b1 = np.empty((m, 3))
    b2 = np.empty((m, 3))
    g_row = np.empty(8 * m, dtype=np.int64)
    g_y = np.empty(8 * m)
    g_x = np.empty(8 * m)
    n_g = 0
    corner = np.empty((4, 2))
    w0 = np.empty(3)
    e = np.empty(3)
    for i in range(m):
        a0, a1, a3 = axis[i, 0], axis[i, 1], axis[i, 2]
        # cones.tangent_basis: t1 = a x helper normalised, t2 = a x t1 (np.cross's terms).
        h0, h1, h2 = (1.0, 0.0, 0.0) if abs(a0) < 0.9 else (0.0, 1.0, 0.0)
        t0 = a1 * h2 - a3 * h1
        t1 = a3 * h0 - a0 * h2
        t2 = a0 * h1 - a1 * h0
        norm = math.sqrt((t0 * t0 + t1 * t1) + t2 * t2)
        t0, t1, t2 = t0 / norm, t1 / norm, t2 / norm
        b1[i, 0], b1[i, 1], b1[i, 2] = t0, t1, t2
        b2[i, 0] = a1 * t2 - a3 * t1
        b2[i, 1] = a3 * t0 - a0 * t2
        b2[i, 2] = a0 * t1 - a1 * t0
        nx, ny, nz = normal[i, 0], normal[i, 1], normal[i, 2]
        h[i] = offset[i] - _dot3(nx, ny, nz, apex[i, 0], apex[i, 1], apex[i, 2])
        nk[i] = _dot3(nx, ny, nz, a0, a1, a3)
        nb1[i] = _dot3(nx, ny, nz, b1[i, 0], b1[i, 1], b1[i, 2])
        nb2[i] = _dot3(nx, ny, nz, b2[i, 0], b2[i, 1], b2[i, 2])
        dx, dy, dz = apex[i, 0] - origin[i, 0], apex[i, 1] - origin[i, 1], apex[i, 2] - origin[i, 2]
        for k in range(2):
            fx, fy, fz = frame[i, k, 0], frame[i, k, 1], frame[i, k, 2]
            a2[i, k] = _dot3(dx, dy, dz, fx, fy, fz)
            k2[i, k] = _dot3(a0, a1, a3, fx, fy, fz)
            b12[i, k] = _dot3(b1[i, 0], b1[i, 1], b1[i, 2], fx, fy, fz)
            b22[i, k] = _dot3(b2[i, 0], b2[i, 1], b2[i, 2], fx, fy, fz)
        corner[0, 0], corner[0, 1] = lo[i, 0], lo[i, 1]
        corner[1, 0], corner[1, 1] = hi[i, 0], lo[i, 1]
        corner[2, 0], corner[2, 1] = hi[i, 0], hi[i, 1]
        corner[3, 0], corner[3, 1] = lo[i, 0], hi[i, 1]
        for ed in range(4):
            p0u, p0v = corner[ed, 0], corner[ed, 1]
            du = corner[(ed + 1) % 4, 0] - p0u
            dv = corner[(ed + 1) % 4, 1] - p0v
            for j in range(3):
                w0[j] = (origin[i, j] + (p0u * frame[i, 0, j] + p0v * frame[i, 1, j])) - apex[i, j]
                e[j] = du * frame[i, 0, j] + dv * frame[i, 1, j]
            ke = _dot3(a0, a1, a3, e[0], e[1], e[2])
            kw = _dot3(a0, a1, a3, w0[0], w0[1], w0[2])
            qa = ke * ke - cos2 * _dot3(e[0], e[1], e[2], e[0], e[1], e[2])
            qb = 2.0 * (kw * ke - cos2 * _dot3(w0[0], w0[1], w0[2], e[0], e[1], e[2]))
            qc = kw * kw - cos2 * _dot3(w0[0], w0[1], w0[2], w0[0], w0[1], w0[2])
            disc = qb * qb - 4.0 * qa * qc
            sq = math.sqrt(disc if disc > 0.0 else 0.0)
            valid = qa != 0.0 and disc >= 0.0
            r0 = (-qb - sq) / (2.0 * qa) if valid else math.nan
            r1 = (-qb + sq) / (2.0 * qa) if valid else math.nan
            if math.isnan(r0):
                r0 = -qc / qb if qa == 0.0 else math.nan
            for root in (r0, r1):
                if not (root >= 0.0 and root <= 1.0):
                    continue
                wx, wy, wz = w0[0] + root * e[0], w0[1] + root * e[1], w0[2] + root * e[2]
                if not _dot3(wx, wy, wz, a0, a1, a3) > 0.0:
                    continue
                norm = math.sqrt((wx * wx + wy * wy) + wz * wz)
                norm = max(norm, 1e-300)
                wx, wy, wz = wx / norm, wy / norm, wz / norm
                g_row[n_g] = i
                g_y[n_g] = _dot3(wx, wy, wz, b2[i, 0], b2[i, 1], b2[i, 2])
                g_x[n_g] = _dot3(wx, wy, wz, b1[i, 0], b1[i, 1], b1[i, 2])
                n_g += 1
    return (
        nk, nb1, nb2, h, k2, b12, b22, a2,
        g_row[:n_g].copy(), g_y[:n_g].copy(), g_x[:n_g].copy(),
    )  # fmt: skip


@jit_with(error_model="numpy")
def conic_start(
    theta0: np.ndarray,
    g_row: np.ndarray,
    g_theta: np.ndarray,
    m: int,
    rounds: int,
    tol: float,
    ca: float,
    sa: float,
    nk: np.ndarray,
    nb1: np.ndarray,
    nb2: np.ndarray,
    h: np.ndarray,
    k2: np.ndarray,
    b12: np.ndarray,
    b22: np.ndarray,
    a2: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The first points of ``region_sets._conic_points`` and their refinement.

    The angles ``theta0`` on every row, then the box crossings (rows ``g_row``,
    angles ``g_theta``); the first kept where :func:`_conic_at1` accepts them, the
    crossings as they are; then :func:`conic_refine`.
    """
    n0 = theta0.shape[0]
    n = m * n0 + g_row.shape[0]
    rows = np.empty(n, dtype=np.int64)
    theta = np.empty(n)
    uv = np.empty((n, 2))
    k = 0
    for i in range(n):
        if i < m * n0:
            j, th = i // n0, theta0[i % n0]
        else:
            j, th = g_row[i - m * n0], g_theta[i - m * n0]
        u, v, ok = _conic_at1(j, th, ca, sa, nk, nb1, nb2, h, k2, b12, b22, a2, lo, hi)
        if ok or i >= m * n0:
            rows[k], theta[k], uv[k, 0], uv[k, 1] = j, th, u, v
            k += 1
    return conic_refine(  # type: ignore[no-any-return]
        rows[:k].copy(), theta[:k].copy(), uv[:k].copy(), m, rounds, tol,
        ca, sa, nk, nb1, nb2, h, k2, b12, b22, a2, lo, hi,
    )  # fmt: skip


@jit_with(error_model="numpy")
def conic_refine(
    rows: np.ndarray,
    theta: np.ndarray,
    uv: np.ndarray,
    m: int,
    rounds: int,
    tol: float,
    ca: float,
    sa: float,
    nk: np.ndarray,
    nb1: np.ndarray,
    nb2: np.ndarray,
    h: np.ndarray,
    k2: np.ndarray,
    b12: np.ndarray,
    b22: np.ndarray,
    a2: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The refinement rounds of ``region_sets._conic_points``, row by row.

    Per row the NumPy loop's steps: sort the row's points by angle (stably),
    and add the middle of every arc whose chord it passes by more than
    ``tol / 2``, at most ``rounds`` times, stopping once none is added (a row
    with nothing to add keeps its points in later rounds, sorted). Returns
    (rows, uv) grouped by row (ascending), each row's points in the order the
    NumPy loop leaves them (its interleaving of rows aside): the same values.
    """
    two_pi = 2.0 * math.pi
    n0 = rows.shape[0]
    # The points of each row in their order (a stable counting sort by row).
    count = np.zeros(m + 1, dtype=np.int64)
    for i in range(n0):
        count[rows[i] + 1] += 1
    start = np.cumsum(count)
    pos = start[:-1].copy()
    by_row = np.empty(n0, dtype=np.int64)
    for i in range(n0):
        by_row[pos[rows[i]]] = i
        pos[rows[i]] += 1
    cap = max(2 * n0, 16)
    out_r = np.empty(cap, dtype=np.int64)
    out_uv = np.empty((cap, 2))
    n_out = 0
    for j in range(m):
        k = start[j + 1] - start[j]
        if k == 0:
            continue
        size = max(2 * k, 8)
        th = np.empty(size)
        pu = np.empty(size)
        pv = np.empty(size)
        for q in range(k):
            i = by_row[start[j] + q]
            th[q], pu[q], pv[q] = theta[i], uv[i, 0], uv[i, 1]
        done = False  # a row's rounds end once nothing is added
        for _ in range(rounds):
            if not done:
                _sort_three(th, pu, pv, k)
                if 2 * k > size:  # room for the k arcs' middles after the k points
                    size = 4 * k
                    th2, pu2, pv2 = np.empty(size), np.empty(size), np.empty(size)
                    th2[:k], pu2[:k], pv2[:k] = th[:k], pu[:k], pv[:k]
                    th, pu, pv = th2, pu2, pv2
                added = 0
                for i in range(k):
                    last = i == k - 1
                    nx = 0 if last else i + 1
                    th1 = th[nx] + (two_pi if last else 0.0)
                    mid = 0.5 * (th[i] + th1)
                    mu, mv, mok = _conic_at1(
                        j, mid, ca, sa, nk, nb1, nb2, h, k2, b12, b22, a2, lo, hi
                    )
                    cu, cv = pu[nx] - pu[i], pv[nx] - pv[i]
                    length = math.sqrt(cu * cu + cv * cv)
                    ou, ov = mu - pu[i], mv - pv[i]
                    dev = abs(cu * ov - cv * ou) / max(length, 1e-300)
                    if mok and dev > 0.5 * tol and nx != i:
                        # After the k points: the loop reads only th[:k], pu[:k], pv[:k].
                        th[k + added] = mid % two_pi  # mid >= 0: NumPy's remainder
                        pu[k + added], pv[k + added] = mu, mv
                        added += 1
                done = added == 0
                k += added
        if n_out + k > cap:
            cap = 2 * (n_out + k)
            r2, uv2 = np.empty(cap, dtype=np.int64), np.empty((cap, 2))
            r2[:n_out], uv2[:n_out] = out_r[:n_out], out_uv[:n_out]
            out_r, out_uv = r2, uv2
        for q in range(k):
            out_r[n_out + q] = j
            out_uv[n_out + q, 0], out_uv[n_out + q, 1] = pu[q], pv[q]
        n_out += k
    return out_r[:n_out], out_uv[:n_out]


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
def _hull_into(xy: np.ndarray, lo: int, hi: int, out: np.ndarray, base: int) -> int:
    """The convex hull of ``xy[lo:hi]`` (sorted by (y, x)) written to ``out[base:]``
    (room for ``2 (hi - lo) + 1`` vertices); returns its vertex count.

    Andrew's monotone chain (along y); points on a hull edge (collinear, to rounding)
    are dropped. The hull starts at its lowest point (least y, then least x) and runs
    clockwise, the vertex order of GEOS's hulls; one of fewer than three vertices (all
    points collinear) is empty (count 0)."""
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
    return k


#: Point groups up to this size are sorted by insertion (larger ones by two mergesorts;
#: kept points are never NaN, the oracle rejects those, so plain comparisons agree).
_SMALL_GROUP = 32


@_jit
def inner_hulls(
    prow: np.ndarray,
    uv: np.ndarray,
    corner_rows: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    m: int,
    keep_frac: float,
    rows: np.ndarray,
    faces: np.ndarray,
    origins: np.ndarray,
    axes: np.ndarray,
    kind: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    chain: np.ndarray,
    chain_of: np.ndarray,
    cos_a: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The last steps of ``region_sets.inner_polygons`` in one pass.

    Points ``uv[i]`` belong to row ``prow[i]`` (of ``m``; set ``rows[prow[i]]`` on
    face ``faces[prow[i]]``, frames ``origins``, ``axes``); they are pulled towards
    their row's mean of them, ``mean + keep_frac (uv - mean)``. After them come the
    four corners of the box ``[lo[r], hi[r]]`` of each row ``r`` of ``corner_rows``
    (lo, (hi_u, lo_v), hi, (lo_u, hi_v)), as they are. Points the set's oracle (:func:`set_member`)
    rejects are dropped; each row's points are sorted by (y, x), ties in their
    order (a stable sort, as NumPy's lexsort) and hulled (:func:`_hull_into`);
    a hull of no area (:func:`_ring_area_sum`) is left empty, as a polygon of no
    area is. Returns (the rows with points left, ascending; hull vertices; hull starts).
    """
    n_pulled = prow.shape[0]
    n = n_pulled + 4 * corner_rows.shape[0]
    sums = np.zeros((m, 2))
    counts = np.zeros(m, dtype=np.int64)
    for i in range(n_pulled):
        r = prow[i]
        sums[r, 0] += uv[i, 0]
        sums[r, 1] += uv[i, 1]
        counts[r] += 1
    pts = np.empty((n, 2))
    x3 = np.empty((n, 3))
    sets = np.empty(n, dtype=np.int64)
    row_of = np.empty(n, dtype=np.int64)
    for i in range(n):
        if i < n_pulled:
            r = prow[i]
            c = max(counts[r], 1)
            mu, mv = sums[r, 0] / c, sums[r, 1] / c
            u = mu + keep_frac * (uv[i, 0] - mu)
            v = mv + keep_frac * (uv[i, 1] - mv)
        else:
            r = corner_rows[(i - n_pulled) // 4]
            q = (i - n_pulled) % 4
            u = hi[r, 0] if q == 1 or q == 2 else lo[r, 0]
            v = hi[r, 1] if q >= 2 else lo[r, 1]
        row_of[i] = r
        pts[i, 0], pts[i, 1] = u, v
        f = faces[r]
        for j in range(3):
            x3[i, j] = origins[f, j] + (u * axes[f, 0, j] + v * axes[f, 1, j])
        sets[i] = rows[r]
    keep = set_member(kind, apex, axis, other, sense, chain, chain_of, sets, x3, cos_a)
    # Kept points grouped by row (in order), then each group sorted by x, then by y
    # (two stable passes: by (y, x), ties in order).
    per_row = np.zeros(m + 1, dtype=np.int64)
    for i in range(n):
        if keep[i]:
            per_row[row_of[i] + 1] += 1
    for r in range(m):
        per_row[r + 1] += per_row[r]
    fill = per_row[:-1].copy()
    order = np.empty(per_row[m], dtype=np.int64)
    for i in range(n):
        if keep[i]:
            order[fill[row_of[i]]] = i
            fill[row_of[i]] += 1
    xy = np.empty((per_row[m], 2))
    for r in range(m):
        lo, hi = per_row[r], per_row[r + 1]
        if hi - lo > _SMALL_GROUP:
            grp = order[lo:hi]
            by_x = grp[np.argsort(pts[grp, 0], kind="mergesort")]
            order[lo:hi] = by_x[np.argsort(pts[by_x, 1], kind="mergesort")]
        else:  # the same order by one stable insertion pass, without the sorts' arrays
            for q in range(lo + 1, hi):
                cur = order[q]
                cx, cy = pts[cur, 0], pts[cur, 1]
                w = q
                while w > lo:
                    prev = order[w - 1]
                    px, py = pts[prev, 0], pts[prev, 1]
                    if not (cy < py or (cy == py and cx < px)):
                        break
                    order[w] = prev
                    w -= 1
                order[w] = cur
        for q in range(lo, hi):
            xy[q, 0], xy[q, 1] = pts[order[q], 0], pts[order[q], 1]
    n_present = 0
    for r in range(m):
        if per_row[r + 1] > per_row[r]:
            n_present += 1
    present = np.empty(n_present, dtype=np.int64)
    hull = np.empty((2 * per_row[m] + 1, 2))
    hull_start = np.zeros(n_present + 1, dtype=np.int64)
    used = 0
    p = 0
    for r in range(m):
        if per_row[r + 1] > per_row[r]:
            k = _hull_into(xy, per_row[r], per_row[r + 1], hull, used)
            if k and not _ring_area_sum(hull, used, k) != 0.0:
                k = 0  # no area (GEOS's measure): an empty polygon
            used += k
            present[p] = r
            p += 1
            hull_start[p] = used
    return present, hull[:used].copy(), hull_start


@_jit
def _ring_area_sum(xy: np.ndarray, lo: int, k: int) -> float:
    """Twice the signed area of the ring ``xy[lo:lo + k]`` (not closed), summed as
    GEOS sums it (``Area::ofRingSigned``: x relative to the first vertex, times the
    difference of its neighbours' y): zero exactly where shapely's area is."""
    x0 = xy[lo, 0]
    total = 0.0
    for i in range(1, k):
        nxt = lo + i + 1 if i + 1 < k else lo
        total += (xy[lo + i, 0] - x0) * (xy[lo + i - 1, 1] - xy[nxt, 1])
    return total


@_inline
def _line_cone(
    px: float, py: float, pz: float, dx: float, dy: float, dz: float,
    ax: float, ay: float, az: float, kx: float, ky: float, kz: float,
    cos2: float, ray: bool,
) -> bool:  # fmt: skip
    """The line (or with ``ray`` the ray t > 0) ``p + t d`` meets the open cone (apex a, axis k).

    The arithmetic of ``region_sets._cone_line_roots`` with ``ray_meets_cone`` /
    ``line_meets_cone``.
    """
    nd = max(math.sqrt(dx * dx + dy * dy + dz * dz), 1e-300)
    dx, dy, dz = dx / nd, dy / nd, dz / nd
    wx, wy, wz = px - ax, py - ay, pz - az
    du = dx * kx + dy * ky + dz * kz
    wu = wx * kx + wy * ky + wz * kz
    wd = wx * dx + wy * dy + wz * dz
    ww = wx * wx + wy * wy + wz * wz
    qa = du * du - cos2
    qb = wu * du - cos2 * wd
    qc = wu * wu - cos2 * ww
    disc = qb * qb - qa * qc
    if qc > 0.0 and wu > 0.0:
        return True
    sq = math.sqrt(max(disc, 0.0))
    safe = qa if qa != 0.0 else 1.0
    r1, r2 = (-qb - sq) / safe, (-qb + sq) / safe
    t_lo, t_hi = min(r1, r2), max(r1, r2)
    if ray:
        if qa > 0.0 and (du > 0.0 or t_lo > 0.0):
            return True
        reach = t_hi > 0.0
    else:
        if qa > 0.0 and (du != 0.0 or t_lo > 0.0 or t_hi < 0.0):
            return True
        reach = t_hi > 0.0 or t_lo < 0.0
    mid = 0.5 * (t_lo + t_hi)
    return qa < 0.0 and disc > 0.0 and reach and wu + mid * du > 0.0


@_jit
def set_member(
    kind: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    chain: np.ndarray,
    chain_of: np.ndarray,
    rows: np.ndarray,
    x: np.ndarray,
    cos_a: float,
) -> np.ndarray:
    """Exact membership of ``x[i]`` in the set ``rows[i]`` of a ``SetTable`` (its columns).

    Kinds 0..3 are CONE, RAY, LINE, CHAIN (``region_sets``); the arithmetic of
    ``SetTable.member``'s NumPy path.
    """
    n = rows.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    cos2 = cos_a * cos_a
    for i in range(n):
        out[i] = _member1(
            kind, apex, axis, other, sense, chain, chain_of, rows[i],
            x[i, 0], x[i, 1], x[i, 2], cos_a, cos2,
        )  # fmt: skip
    return out


@_inline  # as a call, its seven arrays cost more than the test
def _member1(
    kind: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    chain: np.ndarray,
    chain_of: np.ndarray,
    r: int,
    px: float,
    py: float,
    pz: float,
    cos_a: float,
    cos2: float,
) -> bool:
    """:func:`set_member` of one point (px, py, pz) and set ``r``.

    The row's columns are read first and there is one return: inlined into a loop,
    an array last read on one of several paths costs an atomic reference count pair
    per point (numba's pruning leaves them), more than the test itself.
    """
    k = kind[r]
    qx, qy, qz = apex[r, 0], apex[r, 1], apex[r, 2]
    kx, ky, kz = axis[r, 0], axis[r, 1], axis[r, 2]
    ox, oy, oz = other[r, 0], other[r, 1], other[r, 2]
    s = sense[r]
    c = chain_of[r]
    if k == 3:
        held = _in_chain(chain, c, px, py, pz, cos2)
    elif k == 0:
        dx, dy, dz = px - qx, py - qy, pz - qz
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        held = (dx * kx + dy * ky + dz * kz > cos_a * norm) and norm > 0.0
    elif k == 1:
        held = _line_cone(
            qx, qy, qz, (px - qx) * s, (py - qy) * s, (pz - qz) * s,
            ox, oy, oz, kx, ky, kz, cos2, True,
        )  # fmt: skip
    else:
        held = _line_cone(qx, qy, qz, ox, oy, oz, px, py, pz, kx, ky, kz, cos2, False)
    return held


@_jit
def holds_faces(
    kind: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    chain: np.ndarray,
    chain_of: np.ndarray,
    rows: np.ndarray,
    faces: np.ndarray,
    ring_start: np.ndarray,
    ring_points: np.ndarray,
    cos_a: float,
) -> np.ndarray:
    """Whether set ``rows[i]`` holds every outer-ring vertex of ``faces[i]`` (the
    :func:`set_member` test of each, stopping at the first vertex outside)."""
    n = rows.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    cos2 = cos_a * cos_a
    for i in range(n):
        f = faces[i]
        out[i] = _holds_ring(
            kind, apex, axis, other, sense, chain, chain_of, rows[i], ring_points,
            ring_start[f], ring_start[f + 1], cos_a, cos2,
        )  # fmt: skip
    return out


@_inline
def _holds_ring(
    kind: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    chain: np.ndarray,
    chain_of: np.ndarray,
    r: int,
    ring_points: np.ndarray,
    v0: int,
    v1: int,
    cos_a: float,
    cos2: float,
) -> bool:
    """Whether set ``r`` holds the points ``ring_points[v0:v1]`` (stops at the first
    out; one way out of the loop, as :func:`_member1` has one return)."""
    held = True
    v = v0
    while held and v < v1:
        held = _member1(
            kind, apex, axis, other, sense, chain, chain_of, r,
            ring_points[v, 0], ring_points[v, 1], ring_points[v, 2], cos_a, cos2,
        )  # fmt: skip
        v += 1
    return held


@_jit
def classify_rows(
    kind: np.ndarray,
    face: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    chain: np.ndarray,
    chain_of: np.ndarray,
    rows: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    normals: np.ndarray,
    active: np.ndarray,
    plane_of: np.ndarray,
    ring_start: np.ndarray,
    ring_points: np.ndarray,
    cos_a: float,
    sin_a: float,
) -> np.ndarray:
    """``region_sets.classify`` of ``rows``: OUT (0) where a bound proves the set misses
    its face, else FULL (2) where every outer-ring vertex of the face is in the set,
    PART (1) otherwise.

    The cone bound of CONE and RAY rows is ``region_sets._cone_misses_disk`` of the
    face's enclosing ball (``centres``, ``radii``), with its arithmetic in its order.

    The polyhedral bound (rows LINE, and RAY where the cone bound holds) reads the
    half-planes ``normals[plane_of[i]], active[plane_of[i]]``; its products are summed
    in ``_all_vertices_reject``'s order: in ring order where every face of those rows
    has one vertex count, else as its einsum (``_dot3``).
    """
    n = rows.shape[0]
    status = np.zeros(n, dtype=np.int64)
    cos2 = cos_a * cos_a
    cone_out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        r = rows[i]
        k = kind[r]
        if k == 0 or k == 1:
            f = face[r]
            sign = sense[r] if k == 1 else 1.0
            w0, w1, w2 = (
                centres[f, 0] - apex[r, 0],
                centres[f, 1] - apex[r, 1],
                centres[f, 2] - apex[r, 2],
            )
            dist = max(math.sqrt(w0 * w0 + w1 * w1 + w2 * w2), 1e-300)
            cosang = (
                w0 * (axis[r, 0] * sign) + w1 * (axis[r, 1] * sign) + w2 * (axis[r, 2] * sign)
            ) / dist
            rho = radii[f] / dist
            edge = cos_a * math.sqrt(max(1.0 - rho * rho, 0.0)) - sin_a * rho
            cone_out[i] = rho < 1.0 and cosang <= edge
    count = -1
    uniform = True
    for i in range(n):
        k = kind[rows[i]]
        if k == 2 or (k == 1 and cone_out[i]):
            f = face[rows[i]]
            c = ring_start[f + 1] - ring_start[f]
            if count < 0:
                count = c
            elif c != count:
                uniform = False
    for i in range(n):
        r = rows[i]
        k = kind[r]
        f = face[r]
        v0, v1 = ring_start[f], ring_start[f + 1]
        out = False
        if k == 0:
            out = cone_out[i]
        elif (k == 1 and cone_out[i]) or k == 2:
            p = plane_of[i]
            any_active = active[p, 0] or active[p, 1] or active[p, 2]
            plane_out = False
            for j in range(3):
                if not active[p, j]:
                    continue
                nx, ny, nz = normals[p, j, 0], normals[p, j, 1], normals[p, j, 2]
                rejects = True
                for v in range(v0, v1):
                    dx = ring_points[v, 0] - apex[r, 0]
                    dy = ring_points[v, 1] - apex[r, 1]
                    dz = ring_points[v, 2] - apex[r, 2]
                    if uniform:
                        val = dx * nx + dy * ny + dz * nz
                    else:
                        val = _dot3(nx, ny, nz, dx, dy, dz)
                    if not val <= 0.0:
                        rejects = False
                        break
                if rejects:
                    plane_out = True
                    break
            out = plane_out or (k == 1 and not any_active)
        if out:
            continue
        full = _holds_ring(
            kind, apex, axis, other, sense, chain, chain_of, r, ring_points, v0, v1, cos_a, cos2
        )
        status[i] = 2 if full else 1
    return status


@_jit
def _crosses(px: float, py: float, x0: float, y0: float, x1: float, y1: float) -> bool:
    """Whether the ray from (px, py) along +x crosses the edge (x0, y0)-(x1, y1), counted
    once per edge that straddles the ray's line (the even-odd rule's step)."""
    if (y0 > py) != (y1 > py):
        return px < x0 + (py - y0) * (x1 - x0) / (y1 - y0)
    return False


@_jit
def _inside(
    xy: np.ndarray, ring_start: np.ndarray, geom_ring: np.ndarray, g: int, px: float, py: float
) -> bool:
    """The even-odd test of (px, py) against the rings of geometry ``g`` (layout as in
    :func:`points_in_rings`): an odd number of ring edges crossed by the ray along +x."""
    odd = False
    for k in range(geom_ring[g], geom_ring[g + 1]):
        for v in range(ring_start[k], ring_start[k + 1] - 1):
            if _crosses(px, py, xy[v, 0], xy[v, 1], xy[v + 1, 0], xy[v + 1, 1]):
                odd = not odd
    return odd


@_jit
def points_in_rings(
    xy: np.ndarray, ring_start: np.ndarray, geom_ring: np.ndarray, geom: np.ndarray, pts: np.ndarray
) -> np.ndarray:
    """Even-odd test of ``pts[i]`` against every ring of geometry ``geom[i]``.

    Ring k is ``xy[ring_start[k]:ring_start[k + 1]]`` (closed: last vertex = first);
    geometry g owns rings ``geom_ring[g]:geom_ring[g + 1]`` (the exteriors and
    holes of its polygons). A point is inside when a ray from it crosses its
    geometry's rings an odd number of times (the boundary itself may go either way).
    """
    n = geom.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        out[i] = _inside(xy, ring_start, geom_ring, geom[i], pts[i, 0], pts[i, 1])
    return out


@_jit
def first_in_rings(
    xy: np.ndarray,
    ring_start: np.ndarray,
    geom_ring: np.ndarray,
    g: int,
    xs: np.ndarray,
    ys: np.ndarray,
    limit: int,
) -> np.ndarray:
    """The even-odd test of :func:`points_in_rings` of the points (``xs[i]``, ``ys[i]``)
    against geometry ``g``, in order, up to the ``limit``-th point inside: the
    points after it are not tested (False). A rejection sampler that keeps the
    first ``limit`` points inside gets the same points as from the full test."""
    n = xs.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    found = 0
    for i in range(n):
        if found >= limit:
            break
        if _inside(xy, ring_start, geom_ring, g, xs[i], ys[i]):
            out[i] = True
            found += 1
    return out


@_jit
def half_plane_points(
    lines: np.ndarray, use: np.ndarray, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pairwise crossings of each row's used lines that satisfy all its used lines.

    ``lines`` (m, k, 3) hold (a_u, a_v, b) for ``a . uv + b >= 0`` (the box
    first), ``use`` (m, k) which of them count, ``scale`` (m,) the box size of
    the slack ``1e-9 scale |a|``. The arithmetic and the order (row, then pair
    (i, j), i < j) of ``region_sets._half_plane_points``. Returns (row, uv).
    """
    m, k = lines.shape[0], lines.shape[1]
    cap = m * (k * (k - 1) // 2)
    rows = np.empty(cap, dtype=np.int64)
    uv = np.empty((cap, 2))
    n = 0
    for r in range(m):
        n = _row_points(lines[r], use[r], scale[r], r, rows, uv, n)
    return rows[:n], uv[:n]


@_jit
def _row_points(
    lines: np.ndarray,
    use: np.ndarray,
    scale: float,
    r: int,
    rows: np.ndarray,
    uv: np.ndarray,
    n: int,
) -> int:
    """:func:`half_plane_points` of one row (lines (k, 3), use (k,)): its points are
    written from ``n`` on as row ``r``; returns the new count."""
    k = lines.shape[0]
    for i in range(k):
        if not use[i]:
            continue
        for j in range(i + 1, k):
            if not use[j]:
                continue
            a0, a1, a2 = lines[i, 0], lines[i, 1], lines[i, 2]
            b0, b1, b2 = lines[j, 0], lines[j, 1], lines[j, 2]
            det = a0 * b1 - a1 * b0
            if not abs(det) > 1e-300:
                continue
            u = (-a2 * b1 + b2 * a1) / det
            v = (-a0 * b2 + b0 * a2) / det
            if not (math.isfinite(u) and math.isfinite(v)):
                continue
            ok = True
            for q in range(k):
                if not use[q]:
                    continue
                c0, c1 = lines[q, 0], lines[q, 1]
                val = (u * c0 + v * c1) + lines[q, 2]
                norm = max(math.sqrt(c0 * c0 + c1 * c1), 1e-300)
                if not val >= -1e-9 * scale * norm:
                    ok = False
                    break
            if ok:
                rows[n] = r
                uv[n, 0] = u
                uv[n, 1] = v
                n += 1
    return n


@_jit
def flat_set_points(
    kind: np.ndarray,
    apex: np.ndarray,
    rows: np.ndarray,
    faces: np.ndarray,
    normals: np.ndarray,
    active: np.ndarray,
    plane_of: np.ndarray,
    origins: np.ndarray,
    axes: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The polyhedral parts' vertices of RAY / LINE ``rows`` on ``faces``, boxed by
    (lo, hi): ``region_sets.inner_polygons``' half-plane lines (the planes in the face
    frame, their products summed as ``_dot3``) and :func:`half_plane_points` row by
    row, the box first. RAY rows with no active plane have none. Returns (position
    in ``rows``, uv)."""
    m = rows.shape[0]
    cap = m * 21
    out_rows = np.empty(cap, dtype=np.int64)
    uv = np.empty((cap, 2))
    lines = np.zeros((7, 3))
    use = np.ones(7, dtype=np.bool_)
    lines[0, 0], lines[1, 0], lines[2, 1], lines[3, 1] = 1.0, -1.0, 1.0, -1.0
    n = 0
    for i in range(m):
        r, f, p = rows[i], faces[i], plane_of[i]
        if kind[r] == 1 and not (active[p, 0] or active[p, 1] or active[p, 2]):
            continue
        lines[0, 2], lines[1, 2] = -lo[i, 0], hi[i, 0]
        lines[2, 2], lines[3, 2] = -lo[i, 1], hi[i, 1]
        dx, dy, dz = (
            origins[f, 0] - apex[r, 0],
            origins[f, 1] - apex[r, 1],
            origins[f, 2] - apex[r, 2],
        )
        for j in range(3):
            nx, ny, nz = normals[p, j, 0], normals[p, j, 1], normals[p, j, 2]
            lines[4 + j, 0] = _dot3(axes[f, 0, 0], axes[f, 0, 1], axes[f, 0, 2], nx, ny, nz)
            lines[4 + j, 1] = _dot3(axes[f, 1, 0], axes[f, 1, 1], axes[f, 1, 2], nx, ny, nz)
            lines[4 + j, 2] = _dot3(nx, ny, nz, dx, dy, dz)
            use[4 + j] = active[p, j]
        scale = _np_max(_np_max(abs(hi[i, 0] - lo[i, 0]), abs(hi[i, 1] - lo[i, 1])), 1e-300)
        n = _row_points(lines, use, scale, i, out_rows, uv, n)
    return out_rows[:n], uv[:n]


@_jit
def distances_to_rings(
    xy: np.ndarray, ring_start: np.ndarray, geom_ring: np.ndarray, geom: np.ndarray, pts: np.ndarray
) -> np.ndarray:
    """Distance from ``pts[i]`` to geometry ``geom[i]`` (0 inside), rings as in
    :func:`points_in_rings`: the least distance to a ring edge, or 0 where the
    even-odd count puts the point inside (as GEOS's distance to a polygon)."""
    n = geom.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = _distance1(xy, ring_start, geom_ring, geom[i], pts[i, 0], pts[i, 1])
    return out


@_jit
def _distance1(
    xy: np.ndarray, ring_start: np.ndarray, geom_ring: np.ndarray, g: int, px: float, py: float
) -> float:
    """:func:`distances_to_rings` of one point (px, py) and geometry ``g``."""
    odd = False
    best = math.inf
    for k in range(geom_ring[g], geom_ring[g + 1]):
        for v in range(ring_start[k], ring_start[k + 1] - 1):
            x0, y0 = xy[v, 0], xy[v, 1]
            x1, y1 = xy[v + 1, 0], xy[v + 1, 1]
            if _crosses(px, py, x0, y0, x1, y1):
                odd = not odd
            ex, ey = x1 - x0, y1 - y0
            dx, dy = px - x0, py - y0
            ee = ex * ex + ey * ey
            t = 0.0
            if ee > 0.0:
                t = min(max((dx * ex + dy * ey) / ee, 0.0), 1.0)
            qx, qy = dx - t * ex, dy - t * ey
            best = min(best, qx * qx + qy * qy)
    return 0.0 if odd else math.sqrt(best)


@_inline
def _in_frame(
    origins: np.ndarray, axes: np.ndarray, f: int, x: float, y: float, z: float
) -> tuple[float, float]:
    """The point (x, y, z) in face ``f``'s frame (``origins[f]``, ``axes[f]``), each
    coordinate summed as ``_dot3``."""
    dx, dy, dz = x - origins[f, 0], y - origins[f, 1], z - origins[f, 2]
    return (
        _dot3(dx, dy, dz, axes[f, 0, 0], axes[f, 0, 1], axes[f, 0, 2]),
        _dot3(dx, dy, dz, axes[f, 1, 0], axes[f, 1, 1], axes[f, 1, 2]),
    )


@_inline
def _disk_meets(
    f: int,
    ax: float,
    ay: float,
    az: float,
    sign: float,
    normals: np.ndarray,
    offsets: np.ndarray,
    origins: np.ndarray,
    axes: np.ndarray,
    bounds: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    tan_a: float,
    xy: np.ndarray,
    ring_start: np.ndarray,
    geom_ring: np.ndarray,
) -> bool:
    """One row of :func:`disks_meet_faces` (inlined, one exit)."""
    h = sign * (offsets[f] - _dot3(normals[f, 0], normals[f, 1], normals[f, 2], ax, ay, az))
    radius = h * tan_a
    fu, fv = _in_frame(origins, axes, f, ax, ay, az)
    gx = _np_max(_np_max(bounds[f, 0] - fu, 0.0), fu - bounds[f, 2])
    gy = _np_max(_np_max(bounds[f, 1] - fv, 0.0), fv - bounds[f, 3])
    out = False
    if h > 0.0 and gx * gx + gy * gy < radius * radius:
        cu, cv = fu - centres[f, 0], fv - centres[f, 1]
        gap = math.sqrt(cu * cu + cv * cv)
        if gap + radii[f] < radius:
            out = True
        elif gap - radii[f] < radius:
            out = _distance1(xy, ring_start, geom_ring, f, fu, fv) < radius
    return out


@_jit
def disks_meet_faces(
    faces: np.ndarray,
    apex: np.ndarray,
    sign: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    origins: np.ndarray,
    axes: np.ndarray,
    bounds: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    tan_a: float,
    xy: np.ndarray,
    ring_start: np.ndarray,
    geom_ring: np.ndarray,
) -> np.ndarray:
    """``regions.disk_meets_faces`` row by row, in its arithmetic: the height ``h`` of
    face ``faces[i]``'s plane above ``apex[i]`` along ``sign[i] n``, the foot in the
    face's frame (sums as ``_dot3``), the box test, the enclosing circle (``centres``
    in the frames, ``radii``) and, where it leaves the answer open, the distance to
    the face's rings (``xy, ring_start, geom_ring`` of every face)."""
    m = faces.shape[0]
    out = np.zeros(m, dtype=np.bool_)
    for i in range(m):
        out[i] = _disk_meets(
            faces[i], apex[i, 0], apex[i, 1], apex[i, 2], sign[i], normals, offsets,
            origins, axes, bounds, centres, radii, tan_a, xy, ring_start, geom_ring,
        )  # fmt: skip
    return out


@_jit
def snap_to_faces(
    pts: np.ndarray,
    faces: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    origins: np.ndarray,
    axes: np.ndarray,
    xy: np.ndarray,
    ring_start: np.ndarray,
    geom_ring: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points ``pts[i]`` projected on the planes of their faces ``faces[i]``, as
    ``regions.initial_contacts`` projects them (the height summed as NumPy's einsum
    sums, x z first): (the projections, the faces' normals, the distance from each
    point to its face polygon: the height and the in-plane distance to the face's
    rings ``xy, ring_start, geom_ring`` (0 inside), GEOS's up to rounding)."""
    m = pts.shape[0]
    on = np.empty((m, 3))
    nrm = np.empty((m, 3))
    dist = np.empty(m)
    for i in range(m):
        f = faces[i]
        n0, n1, n2 = normals[f, 0], normals[f, 1], normals[f, 2]
        h = _dot3(pts[i, 0], pts[i, 1], pts[i, 2], n0, n1, n2) - offsets[f]
        x, y, z = pts[i, 0] - h * n0, pts[i, 1] - h * n1, pts[i, 2] - h * n2
        on[i, 0], on[i, 1], on[i, 2] = x, y, z
        nrm[i, 0], nrm[i, 1], nrm[i, 2] = n0, n1, n2
        fu, fv = _in_frame(origins, axes, f, x, y, z)
        dist[i] = math.hypot(h, _distance1(xy, ring_start, geom_ring, f, fu, fv))
    return on, nrm, dist


@_inline
def _in_cone3(dx: float, dy: float, dz: float, u: np.ndarray, b: int, cos_a: float) -> bool:
    """``cones.direction_in_cone`` of one direction and axis ``u[b]``, in its arithmetic:
    the norm summed in order, the dot product as its einsum sums (x z first)."""
    norm = math.sqrt((dx * dx + dy * dy) + dz * dz)
    return (dx * u[b, 0] + dz * u[b, 2]) + dy * u[b, 1] > cos_a * norm and norm > 0.0


@_jit
def step_one(
    pts: np.ndarray,
    u: np.ndarray,
    nu: np.ndarray,
    npl: np.ndarray,
    allowed: np.ndarray,
    cos_2a: float,
    plane_eps: float,
    cos_a: float,
    completion: bool,
    ts: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    origins: np.ndarray,
    axes: np.ndarray,
    bounds: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    tan_a: float,
    xy: np.ndarray,
    ring_start: np.ndarray,
    geom_ring: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pair tests and step 1 of ``regions._construct`` in one pass, in their
    arithmetic (``nu[f, a] = n_f @ u_a`` and ``npl[f, a] = n_f @ P_a`` as the caller's
    NumPy products).

    Returns (inside (3, 3): P_a in the double cone at P_b; orientation (3, 3), a < b;
    base (3, F): contact a's angle test on the allowed faces; meets: the disk tests of
    those faces, (a, orientation +1 then -1 with the completion, face) in order; the
    concurrent points zs (3, len(ts), 3), P_a + t (P_b - P_a) of the pair without c;
    their faces' disk tests (3, len(ts), F), False off the allowed faces).
    """
    n = nu.shape[0]
    inside = np.zeros((3, 3), dtype=np.bool_)
    orient = np.zeros((3, 3), dtype=np.int64)
    for a in range(3):
        for b in range(3):
            if a != b:
                dx, dy, dz = pts[b, 0] - pts[a, 0], pts[b, 1] - pts[a, 1], pts[b, 2] - pts[a, 2]
                d_b = _in_cone3(dx, dy, dz, u, b, cos_a)
                nd_b = _in_cone3(-dx, -dy, -dz, u, b, cos_a)
                inside[a, b] = nd_b or d_b
                if a < b:
                    d_a = _in_cone3(dx, dy, dz, u, a, cos_a)
                    nd_a = _in_cone3(-dx, -dy, -dz, u, a, cos_a)
                    orient[a, b] = 1 if d_a and nd_b else -1 if nd_a and d_b else 0
    base = np.zeros((3, n), dtype=np.bool_)
    n_base = 0
    for a in range(3):
        for f in range(n):
            if nu[f, a] > cos_2a and abs(offsets[f] - npl[f, a]) >= plane_eps and allowed[f]:
                base[a, f] = True
                n_base += 1
    n_orient = 2 if completion else 1
    meets = np.zeros(n_orient * n_base, dtype=np.bool_)
    i = 0
    for a in range(3):
        for o in range(n_orient):
            sign = 1.0 if o == 0 else -1.0
            for f in range(n):
                if base[a, f]:
                    meets[i] = _disk_meets(
                        f, pts[a, 0], pts[a, 1], pts[a, 2], sign, normals, offsets, origins,
                        axes, bounds, centres, radii, tan_a, xy, ring_start, geom_ring,
                    )  # fmt: skip
                    i += 1
    nt = ts.shape[0] if completion else 0
    zs = np.zeros((3, nt, 3))
    zmask = np.zeros((3, nt, n), dtype=np.bool_)
    for c in range(3):
        a, b = (1, 2) if c == 0 else (0, 2) if c == 1 else (0, 1)
        for k in range(nt):
            for j in range(3):
                zs[c, k, j] = pts[a, j] + ts[k] * (pts[b, j] - pts[a, j])
            for f in range(n):
                if allowed[f]:
                    zmask[c, k, f] = _disk_meets(
                        f, zs[c, k, 0], zs[c, k, 1], zs[c, k, 2], 1.0, normals, offsets,
                        origins, axes, bounds, centres, radii, tan_a, xy, ring_start, geom_ring,
                    )  # fmt: skip
    return inside, orient, base, meets, zs, zmask


@_jit
def _np_max(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN if either is)."""
    if a != a or b != b:
        return math.nan
    return a if a >= b else b


@_jit
def _unit3(x: float, y: float, z: float) -> tuple[float, float, float]:
    """``region_sets._unit`` of one vector: divided by its norm (summed in order) or 1e-300."""
    n = _np_max(math.sqrt((x * x + y * y) + z * z), 1e-300)
    return x / n, y / n, z / n


@_jit
def _tangent_planes1(
    dx: float, dy: float, dz: float, ax: float, ay: float, az: float, sa: float, sa_ok: float
) -> tuple[
    float, float, float, float, float, float, float, float, float, float, float, float, bool
]:
    """``region_sets._tangent_planes`` of one row: (m1, m2, g1, g2, ok), the same arithmetic."""
    dx, dy, dz = _unit3(dx, dy, dz)
    p = _dot3(ax, ay, az, dx, dy, dz)
    kx, ky, kz = ax - p * dx, ay - p * dy, az - p * dz
    kpn = math.sqrt((kx * kx + ky * ky) + kz * kz)
    ok = kpn > sa_ok
    den = _np_max(kpn, 1e-300)
    e1x, e1y, e1z = kx / den, ky / den, kz / den
    e2x, e2y, e2z = dy * e1z - dz * e1y, dz * e1x - dx * e1z, dx * e1y - dy * e1x
    c = sa / den if ok else 1.0
    s = math.sqrt(_np_max(1.0 - c * c, 0.0))
    m1x, m1y, m1z = c * e1x + s * e2x, c * e1y + s * e2y, c * e1z + s * e2z
    m2x, m2y, m2z = c * e1x - s * e2x, c * e1y - s * e2y, c * e1z - s * e2z
    g1x, g1y, g1z = _unit3(ax - sa * m1x, ay - sa * m1y, az - sa * m1z)
    g2x, g2y, g2z = _unit3(ax - sa * m2x, ay - sa * m2y, az - sa * m2z)
    return m1x, m1y, m1z, m2x, m2y, m2z, g1x, g1y, g1z, g2x, g2y, g2z, ok


@_jit
def half_planes(
    kind: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    rows: np.ndarray,
    sa: float,
    sa_ok: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``region_sets._half_planes`` of ``rows`` (kinds 1 RAY, 2 LINE), row by row in
    its arithmetic: (normals (m, 3, 3), active (m, 3))."""
    m = rows.shape[0]
    normals = np.zeros((m, 3, 3))
    active = np.zeros((m, 3), dtype=np.bool_)
    for i in range(m):
        r = rows[i]
        k = kind[r]
        if k == 1:
            dx, dy, dz = (
                other[r, 0] - apex[r, 0],
                other[r, 1] - apex[r, 1],
                other[r, 2] - apex[r, 2],
            )
            m1x, m1y, m1z, m2x, m2y, m2z, g1x, g1y, g1z, g2x, g2y, g2z, ok = _tangent_planes1(
                dx, dy, dz, axis[r, 0], axis[r, 1], axis[r, 2], sa, sa_ok
            )
            nx, ny, nz = g1y * g2z - g1z * g2y, g1z * g2x - g1x * g2z, g1x * g2y - g1y * g2x
            q = _dot3(nx, ny, nz, dx, dy, dz)
            sg = 1.0 if q > 0.0 else (-1.0 if q < 0.0 else (0.0 if q == 0.0 else math.nan))
            nx, ny, nz = nx * sg, ny * sg, nz * sg
            s = sense[r]
            normals[i, 0, 0], normals[i, 0, 1], normals[i, 0, 2] = s * m1x, s * m1y, s * m1z
            normals[i, 1, 0], normals[i, 1, 1], normals[i, 1, 2] = s * m2x, s * m2y, s * m2z
            normals[i, 2, 0], normals[i, 2, 1], normals[i, 2, 2] = s * nx, s * ny, s * nz
            active[i, 0] = active[i, 1] = active[i, 2] = ok
        elif k == 2:
            m1x, m1y, m1z, m2x, m2y, m2z, _, _, _, _, _, _, ok = _tangent_planes1(
                other[r, 0], other[r, 1], other[r, 2], -axis[r, 0], -axis[r, 1], -axis[r, 2],
                sa, sa_ok,
            )  # fmt: skip
            normals[i, 0, 0], normals[i, 0, 1], normals[i, 0, 2] = m1x, m1y, m1z
            normals[i, 1, 0], normals[i, 1, 1], normals[i, 1, 2] = m2x, m2y, m2z
            active[i, 0] = active[i, 1] = ok
    return normals, active


@_jit
def chain_disks(
    chain: np.ndarray,
    chain_rows: np.ndarray,
    faces: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    origins: np.ndarray,
    axes: np.ndarray,
    bounds: np.ndarray,
    cos2: float,
    slack: float,
) -> np.ndarray:
    """``regions._chain_disks``: (u, v, r2) per chain row ``chain[chain_rows[i]]`` on
    ``faces[i]``, ``r2 = -1`` where its first cone is not the static cone about the
    face's normal. The same formulas; the sums may round differently in the last
    bit, which the slack (far above rounding) absorbs."""
    out = np.full((chain_rows.shape[0], 3), -1.0)
    for i in range(chain_rows.shape[0]):
        row = chain[chain_rows[i]]
        f = faces[i]
        n = normals[f]
        if not (
            row[4] == 0.0 and row[5] == 0.0 and row[6] == 0.0 and row[7] == 0.0 and row[3] == 1.0
        ):
            continue
        if not (row[8] == n[0] and row[9] == n[1] and row[10] == n[2]):
            continue
        z0, z1, z2 = -row[0], -row[1], -row[2]
        o = origins[f]
        height = offsets[f] - (n[0] * z0 + n[2] * z2 + n[1] * z1)
        r2 = height * height * (1.0 - cos2) / cos2 if height > 0.0 else 0.0
        e0, e1 = bounds[f, 2] - bounds[f, 0], bounds[f, 3] - bounds[f, 1]
        scale = (z0 * z0 + z2 * z2 + z1 * z1) + (o[0] * o[0] + o[2] * o[2] + o[1] * o[1])
        scale += e0 * e0 + e1 * e1
        d0, d1, d2 = z0 - o[0], z1 - o[1], z2 - o[2]
        out[i, 0] = d0 * axes[f, 0, 0] + d1 * axes[f, 0, 1] + d2 * axes[f, 0, 2]
        out[i, 1] = d0 * axes[f, 1, 0] + d1 * axes[f, 1, 1] + d2 * axes[f, 1, 2]
        out[i, 2] = r2 * (1.0 + slack) + slack * scale
    return out
