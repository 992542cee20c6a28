"""The set rows and certificates of one construction (:func:`handgrasp.regions._construct`),
compiled.

The NumPy set-up builds them in some sixty array blocks; here one pass counts the
rows and a second writes them, in the same order and with the same values: every
number is a copy, a sign change or a difference of the inputs, and the tests on
dot products read the products the caller computed (``nu``, ``dots``), so the
table is the NumPy table bit for bit. Cached like :mod:`handgrasp._fc3_jit`.
"""

from __future__ import annotations

import math

import numpy as np

from handgrasp._fc3_jit import jit_with

#: The kernels divide as NumPy does (inf or nan, no ZeroDivisionError): the NumPy
#: paths they equal do the same, and without the raising branches numba's refcount
#: pruning can drop the arrays' atomic reference counts around calls and loops.
_jit = jit_with(error_model="numpy")

# Kinds of :mod:`handgrasp.region_sets` (CONE, RAY, LINE, CHAIN).
_CONE, _RAY, _LINE, _CHAIN = 0, 1, 2, 3
_WIDTH = 35  # region_sets.CHAIN_WIDTH: three cones of 11 numbers, then (t_min, t_max)


# The two writers are inlined where they are called: as calls, passing their many
# arrays cost more than the writes (three times the set-up's time on pentakis60).
@jit_with(inline="always", error_model="numpy")
def _set_row(
    r: int,
    kind: np.ndarray,
    face: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    chain_of: np.ndarray,
    k: int,
    f: int,
    p0: float,
    p1: float,
    p2: float,
    ax0: float,
    ax1: float,
    ax2: float,
    o0: float,
    o1: float,
    o2: float,
    s: float,
    ch: int,
) -> None:
    # Straight-line, no views: inlined (under the caller's ``if fill``), its arrays'
    # reference counts fall in one block, where numba's pruning removes them.
    kind[r], face[r], sense[r], chain_of[r] = k, f, s, ch
    apex[r, 0], apex[r, 1], apex[r, 2] = p0, p1, p2
    axis[r, 0], axis[r, 1], axis[r, 2] = ax0, ax1, ax2
    other[r, 0], other[r, 1], other[r, 2] = o0, o1, o2


@jit_with(inline="always", error_model="numpy")
def _set_cert(
    k: int,
    c_face: np.ndarray,
    c_tri: np.ndarray,
    c_first: np.ndarray,
    c_sets: np.ndarray,
    f: int,
    c: int,
    first: int,
    s0: int,
    s1: int,
    s2: int,
) -> None:
    c_face[k], c_tri[k], c_first[k] = f, c, first
    c_sets[k, 0], c_sets[k, 1], c_sets[k, 2] = s0, s1, s2


@jit_with(inline="always", error_model="numpy")
def _set_chain(
    r: int,
    ch: int,
    f: int,
    row: np.ndarray,
    kind: np.ndarray,
    face: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    chain: np.ndarray,
    chain_of: np.ndarray,
) -> None:
    """The CHAIN row ``r`` on face ``f``, its cones ``row`` copied to chain row ``ch``
    (straight-line, as :func:`_set_row`)."""
    for i in range(_WIDTH):
        chain[ch, i] = row[i]
    _set_row(
        r, kind, face, apex, axis, other, sense, chain_of,
        _CHAIN, f, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, ch,
    )  # fmt: skip


@jit_with(inline="always", error_model="numpy")
def _set_chain_certs(
    k: int,
    start: int,
    stop: int,
    c: int,
    face: np.ndarray,
    c_face: np.ndarray,
    c_tri: np.ndarray,
    c_first: np.ndarray,
    c_sets: np.ndarray,
) -> None:
    """One certificate of triple ``c`` per CHAIN row ``start:stop``, from ``k`` on."""
    for j in range(start, stop):
        _set_cert(k + j - start, c_face, c_tri, c_first, c_sets, face[j], c, -1, j, -1, -1)


@_jit
def _pass(
    fill: bool,
    pts: np.ndarray,
    u: np.ndarray,
    zs: np.ndarray,
    ts: np.ndarray,
    normals: np.ndarray,
    nu: np.ndarray,
    dots: np.ndarray,
    allowed: np.ndarray,
    base: np.ndarray,
    meets: np.ndarray,
    zmask: np.ndarray,
    inside: np.ndarray,
    orient: np.ndarray,
    completion: bool,
    cos_2a: float,
    kind: np.ndarray,
    face: np.ndarray,
    apex: np.ndarray,
    axis: np.ndarray,
    other: np.ndarray,
    sense: np.ndarray,
    chain: np.ndarray,
    chain_of: np.ndarray,
    c_face: np.ndarray,
    c_tri: np.ndarray,
    c_first: np.ndarray,
    c_sets: np.ndarray,
) -> tuple[int, int, int]:
    n_faces = normals.shape[0]
    n_o = 2 if completion else 1
    # The disk tests per (contact, orientation, face), read in the caller's order.
    dok = np.zeros((3, n_o, n_faces), dtype=np.bool_)
    at = 0
    for a in range(3):
        for oi in range(n_o):
            for f in range(n_faces):
                if base[a, f]:
                    dok[a, oi, f] = meets[at]
                    at += 1
    pos = np.zeros(n_faces, dtype=np.int64)
    r = ch = k = 0
    for a in range(3):
        n_of = np.zeros(n_o, dtype=np.int64)
        n_any = 0
        for f in range(n_faces):
            hit = False
            for oi in range(n_o):
                if dok[a, oi, f]:
                    n_of[oi] += 1
                    hit = True
            if hit:
                pos[f] = n_any
                n_any += 1
        if n_any == 0:
            continue
        # M_ab (b not inside): four RAY rows per face, (sb, sense) in order.
        m_at = np.full(3, -1, dtype=np.int64)
        for b in range(3):
            if b == a or inside[a, b]:
                continue
            m_at[b] = r
            for sb in (1.0, -1.0):
                for sn in (1.0, -1.0):
                    for f in range(n_faces):
                        if dok[a, 0, f] or (n_o == 2 and dok[a, 1, f]):
                            if fill:
                                _set_row(
                                    r, kind, face, apex, axis, other, sense, chain_of,
                                    _RAY, f, pts[a, 0], pts[a, 1], pts[a, 2],
                                    sb * u[b, 0], sb * u[b, 1], sb * u[b, 2],
                                    pts[b, 0], pts[b, 1], pts[b, 2], sn, -1,
                                )  # fmt: skip
                            r += 1
        # C_fi and C_fo of every orientation with faces.
        k_at = np.full(n_o, -1, dtype=np.int64)
        for oi in range(n_o):
            if n_of[oi] == 0:
                continue
            o = 1.0 if oi == 0 else -1.0
            k_at[oi] = r
            for f in range(n_faces):
                if dok[a, oi, f]:
                    if fill:
                        _set_row(
                            r, kind, face, apex, axis, other, sense, chain_of,
                            _CONE, f, pts[a, 0], pts[a, 1], pts[a, 2],
                            o * u[a, 0], o * u[a, 1], o * u[a, 2], 0.0, 0.0, 0.0, 1.0, -1,
                        )  # fmt: skip
                    r += 1
            for f in range(n_faces):
                if dok[a, oi, f]:
                    if fill:
                        _set_row(
                            r, kind, face, apex, axis, other, sense, chain_of,
                            _CONE, f, pts[a, 0], pts[a, 1], pts[a, 2],
                            o * normals[f, 0], o * normals[f, 1], o * normals[f, 2],
                            0.0, 0.0, 0.0, 1.0, -1,
                        )  # fmt: skip
                    r += 1
        for oi in range(n_o):
            m = n_of[oi]
            if m == 0:
                continue
            first = a if oi == 0 else -1
            for b in range(3):
                if b == a:
                    continue
                c = 3 - a - b
                reps = 1 if m_at[b] < 0 else 4
                for j in range(reps):
                    p = 0
                    for f in range(n_faces):
                        if dok[a, oi, f]:
                            s2 = -1 if m_at[b] < 0 else m_at[b] + pos[f] + n_any * j
                            if fill:
                                _set_cert(
                                    k, c_face, c_tri, c_first, c_sets, f, c, first,
                                    k_at[oi] + p, k_at[oi] + m + p, s2,
                                )  # fmt: skip
                            k += 1
                            p += 1
    if not completion:
        return r, ch, k
    for a, b in ((0, 1), (0, 2), (1, 2)):
        if orient[a, b] == 0:
            continue
        q = r
        d0, d1, d2 = pts[b, 0] - pts[a, 0], pts[b, 1] - pts[a, 1], pts[b, 2] - pts[a, 2]
        for sx in (1.0, -1.0):
            for f in range(n_faces):
                if allowed[f]:
                    if fill:
                        _set_row(
                            r, kind, face, apex, axis, other, sense, chain_of,
                            _LINE, f, pts[a, 0], pts[a, 1], pts[a, 2],
                            -sx * normals[f, 0], -sx * normals[f, 1], -sx * normals[f, 2],
                            d0, d1, d2, 1.0, -1,
                        )  # fmt: skip
                    r += 1
        for f in range(2 * n_faces):
            if allowed[f % n_faces]:
                if fill:
                    _set_cert(
                        k, c_face, c_tri, c_first, c_sets, f % n_faces, 3 - a - b, -1, q, -1, -1
                    )
                k += 1
                q += 1
    row = np.zeros(_WIDTH)
    for c in range(3):
        a, b = (1, 2) if c == 0 else (0, 2) if c == 1 else (0, 1)
        pa, pb, ua, ub = pts[a], pts[b], u[a], u[b]
        # Parallel forces: X middle (ua, ub, -ux), A middle (ub, ux, -ua), B middle
        # (ua, ux, -ub); the face's axis is sx * u_X = -sx * n, at cone ``at``.
        for v in range(3):
            if v == 0:
                bp, bq, sp, sq_, pq, sx, at, t0, t1 = a, b, 1.0, 1.0, dots[c], -1.0, 2, 0.0, 1.0
            elif v == 1:
                bp, bq, sp, sq_, pq, sx, at, t0, t1 = (
                    b,
                    a,
                    1.0,
                    -1.0,
                    -dots[c],
                    1.0,
                    1,
                    1.0,
                    math.inf,
                )
            else:
                bp, bq, sp, sq_, pq, sx, at, t0, t1 = (
                    a,
                    b,
                    1.0,
                    -1.0,
                    -dots[c],
                    1.0,
                    1,
                    1.0,
                    math.inf,
                )
            if not pq > cos_2a:
                continue
            origin = pa if v != 1 else pb
            far = pb if v != 1 else pa
            # kx @ p with kx = -sx n and p = sp u_bp: signed copies of the caller's n @ u.
            start = r
            for sign in (1.0, -1.0):
                for f in range(n_faces):
                    if not (
                        allowed[f]
                        and (-sx * sp) * nu[f, bp] > cos_2a
                        and (-sx * sq_) * nu[f, bq] > cos_2a
                    ):
                        continue
                    if fill:
                        cone = 0
                        for j in range(3):
                            b0 = 11 * j
                            for i in range(3):
                                row[b0 + i] = -origin[i]
                                row[b0 + 4 + i] = origin[i] - far[i]
                                if j == at:
                                    row[b0 + 8 + i] = sign * (-sx * normals[f, i])
                                elif cone == 0:
                                    row[b0 + 8 + i] = sign * (sp * u[bp, i])
                                else:
                                    row[b0 + 8 + i] = sign * (sq_ * u[bq, i])
                            row[b0 + 3], row[b0 + 7] = 1.0, 0.0
                            if j != at:
                                cone += 1
                        row[33], row[34] = t0, t1
                        _set_chain(
                            r, ch, f, row, kind, face, apex, axis, other, sense, chain, chain_of
                        )
                    r += 1
                    ch += 1
            if fill:
                _set_chain_certs(k, start, r, c, face, c_face, c_tri, c_first, c_sets)
            k += r - start
        # Concurrent forces through z = A + t (B - A).
        start = r
        for kz in range(zs.shape[1]):
            t = ts[kz]
            sa, sb = math.copysign(1.0, 1.0 - t), math.copysign(1.0, t)
            z = zs[c, kz]
            for f in range(n_faces):
                if not zmask[c, kz, f]:
                    continue
                if fill:
                    for i in range(3):
                        row[i] = -z[i]
                        row[4 + i] = 0.0
                        row[8 + i] = normals[f, i]
                        row[11 + i] = z[i] - pa[i]
                        row[22 + i] = z[i] - pb[i]
                        row[15 + i] = -z[i]
                        row[26 + i] = -z[i]
                        row[19 + i] = sa * ua[i]
                        row[30 + i] = sb * ub[i]
                    row[3], row[7], row[14], row[18], row[25], row[29] = (
                        1.0,
                        0.0,
                        0.0,
                        1.0,
                        0.0,
                        1.0,
                    )
                    row[33], row[34] = 0.0, 1.0
                    _set_chain(r, ch, f, row, kind, face, apex, axis, other, sense, chain, chain_of)
                r += 1
                ch += 1
        if fill:
            _set_chain_certs(k, start, r, c, face, c_face, c_tri, c_first, c_sets)
        k += r - start
    return r, ch, k


@_jit
def construct_rows(
    pts: np.ndarray,
    u: np.ndarray,
    zs: np.ndarray,
    ts: np.ndarray,
    normals: np.ndarray,
    nu: np.ndarray,
    dots: np.ndarray,
    allowed: np.ndarray,
    base: np.ndarray,
    meets: np.ndarray,
    zmask: np.ndarray,
    inside: np.ndarray,
    orient: np.ndarray,
    completion: bool,
    cos_2a: float,
) -> tuple[np.ndarray, ...]:
    """The set table's columns (kind, face, apex, axis, other, sense, chain, chain_of)
    and the certificates (face, triple, first, sets) of one construction.

    ``nu[f, a]`` is ``n_f @ u_a``, ``dots[c]`` ``u_a @ u_b`` of the pair without c;
    ``base[a]`` the faces of contact a's step-1 test, ``meets`` their disk tests in
    (a, orientation, face) order; ``zmask[c, k]`` the faces of the concurrent point
    ``zs[c, k]`` (``ts[k]`` along the pair).
    """
    e2 = np.zeros((0, 3))
    e1 = np.zeros(0)
    i1 = np.zeros(0, dtype=np.int64)
    i2 = np.zeros((0, 3), dtype=np.int64)
    # One compiled _pass for both (a literal True / False would make two).
    fill = pts.shape[0] < 0
    n, m, nc = _pass(
        fill, pts, u, zs, ts, normals, nu, dots, allowed, base, meets, zmask, inside,
        orient, completion, cos_2a, i1, i1, e2, e2, e2, e1, np.zeros((0, _WIDTH)), i1,
        i1, i1, i1, i2,
    )  # fmt: skip
    kind = np.zeros(n, dtype=np.int64)
    face = np.zeros(n, dtype=np.int64)
    apex, axis, other = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    sense = np.ones(n)
    chain = np.zeros((m, _WIDTH))
    chain_of = np.full(n, -1, dtype=np.int64)
    c_face = np.zeros(nc, dtype=np.int64)
    c_tri = np.zeros(nc, dtype=np.int64)
    c_first = np.zeros(nc, dtype=np.int64)
    c_sets = np.full((nc, 3), -1, dtype=np.int64)
    _pass(
        not fill, pts, u, zs, ts, normals, nu, dots, allowed, base, meets, zmask, inside,
        orient, completion, cos_2a, kind, face, apex, axis, other, sense, chain, chain_of,
        c_face, c_tri, c_first, c_sets,
    )  # fmt: skip
    return kind, face, apex, axis, other, sense, chain, chain_of, c_face, c_tri, c_first, c_sets


@_jit
def face_decisions(
    status: np.ndarray,
    sets: np.ndarray,
    face: np.ndarray,
    tri: np.ndarray,
    first: np.ndarray,
    n_faces: int,
    completion: bool,
    areas: np.ndarray,
    min_area: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``regions._Assembly.regions``' decisions from the set statuses (OUT 0 < PART 1 <
    FULL 2), in its integer steps.

    A certificate's status is the least of its sets' (FULL where unused); per face
    and triple the greatest of its live (above OUT) certificates', and per face, pair
    contact i and triple that of the certificates with the pair (i, X); the paper's
    R_i the least over i's two triples. Returns (certificate statuses; the faces
    decided whole, ascending, with two lifted triples and, without the completion, a
    paper R_i: their lift bits (bit c: triple c FULL) and paper contact i or -1; the
    candidate faces some status left PART).
    """
    n = face.shape[0]
    cstat = np.empty(n, dtype=np.int64)
    f_stat = np.zeros((n_faces, 3), dtype=np.int64)
    p_stat = np.zeros((n_faces, 3, 3), dtype=np.int64)
    n_pieces = np.zeros(n_faces, dtype=np.int64)
    for k in range(n):
        st = 2
        for j in range(3):
            s = sets[k, j]
            if s >= 0 and status[s] < st:
                st = status[s]
        cstat[k] = st
        if st == 0:
            continue
        f = face[k]
        n_pieces[f] += 1
        f_stat[f, tri[k]] = max(f_stat[f, tri[k]], st)
        if first[k] >= 0:
            p_stat[f, first[k], tri[k]] = max(p_stat[f, first[k], tri[k]], st)
    fast = np.empty(n_faces, dtype=np.int64)
    code = np.empty(n_faces, dtype=np.int64)
    i_paper = np.empty(n_faces, dtype=np.int64)
    geo = np.empty(n_faces, dtype=np.int64)
    n_fast = n_geo = 0
    paper = np.empty(3, dtype=np.int64)
    full = np.empty(3, dtype=np.int64)
    for f in range(n_faces):
        for i in range(3):
            j, k = (1, 2) if i == 0 else (0, 2) if i == 1 else (0, 1)
            paper[i] = min(p_stat[f, i, k], p_stat[f, i, j])
        for c in range(3):
            if completion:
                full[c] = f_stat[f, c]
            else:
                a, b = (1, 2) if c == 0 else (0, 2) if c == 1 else (0, 1)
                full[c] = max(paper[a], paper[b])
        above = (full[0] > 0) + (full[1] > 0) + (full[2] > 0)
        if not (n_pieces[f] >= 2 and above >= 2):
            continue
        if (
            full[0] == 1
            or full[1] == 1
            or full[2] == 1
            or paper[0] == 1
            or paper[1] == 1
            or paper[2] == 1
        ):
            geo[n_geo] = f
            n_geo += 1
            continue
        if not areas[f] > min_area:
            continue
        bits = (1 if full[0] == 2 else 0) | (2 if full[1] == 2 else 0) | (4 if full[2] == 2 else 0)
        if (full[0] == 2) + (full[1] == 2) + (full[2] == 2) < 2:
            continue
        ip = -1
        for i in range(3):
            others = 7 & ~(1 << i)
            if paper[i] == 2 and (bits & others) == others:
                ip = i
                break
        if ip < 0 and not completion:
            continue
        fast[n_fast], code[n_fast], i_paper[n_fast] = f, bits, ip
        n_fast += 1
    return cstat, fast[:n_fast], code[:n_fast], i_paper[:n_fast], geo[:n_geo]
