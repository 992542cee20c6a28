"""Regions of convex faces by boundary evaluation, compiled.

On a convex face every certificate's piece is the face cut by convex set
polygons, so the label of a point (its lift set and whether the paper's R_i or
the completion promises it) is a function of which of those polygons hold it.
:func:`convex_face_regions` finds, per face, the edges of the polygons (face
ring included) split where they cross, labels both sides of each piece of edge
by that function at its midpoint, and links the pieces whose two sides differ
into rings, each label on its left: outer rings counter-clockwise, holes
clockwise. It is the overlay :func:`handgrasp.regions._decompose` does with
GEOS, without GEOS's noding: the vertices are the polygons' own and their edge
crossings, each computed once. Labels only gain from a polygon more, so where a
point loses its label without any one of the face's polygons the face has one
region, their intersection: those faces are clipped by each polygon in turn
instead.

A face whose edges touch in ways the tracing does not handle (collinear
overlaps, coincident vertices of two polygons, a vertex with unbalanced
boundary edges, a hole outside every outer ring) is reported failed, for the
caller to decompose with GEOS. Cached as :mod:`handgrasp._fc3_jit` caches.
"""

from __future__ import annotations

import math

import numpy as np

from handgrasp._fc3_jit import jit_with
from handgrasp._sets_jit import _before

#: The kernels divide as NumPy does (inf or nan, no ZeroDivisionError): the NumPy
#: paths they equal do the same, and without the raising branches numba's refcount
#: pruning can drop the arrays' atomic reference counts around calls and loops.
_jit = jit_with(error_model="numpy")

#: Crossings within this fraction of an edge's length from its end count as at it.
_END = 1e-9
#: Parallel edges: ``|d1 x d2|`` below this fraction of ``|d1| |d2|``.
_PARALLEL = 1e-12
#: Most polygons (the face and its distinct sets) on one face the kernel traces: the
#: labels take the sets a point lies in as bits of one int64. More are left to GEOS.
_MAX_POLYGONS = 63
#: A strictly convex ring turns by more than this (``|e1 x e2| / (|e1| |e2|)``) at
#: every vertex: far above rounding, so exact predicates see the same turns.
_CONVEX_TURN = 1e-9


@_jit
def _grow(a: np.ndarray, need: int) -> np.ndarray:
    """``a``, or a copy with room for at least ``need`` rows (twice its length or more)."""
    if need <= a.shape[0]:
        return a
    out = np.empty((max(need, 2 * a.shape[0]), *a.shape[1:]), dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@jit_with(inline="always", error_model="numpy")
def _room(
    out_xy: np.ndarray,
    out_rs: np.ndarray,
    out_rp: np.ndarray,
    p_face: np.ndarray,
    p_code: np.ndarray,
    p_area: np.ndarray,
    nv_out: int,
    nr_out: int,
    np_out: int,
    n_v: int,
    n_r: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The outputs of :func:`convex_face_regions` (ring vertices, ring starts, ring
    polygons; polygon faces, labels, areas), each grown to hold ``n_v`` vertices and
    ``n_r`` rings and polygons more than written (``nv_out``, ``nr_out``, ``np_out``)."""
    if nv_out + n_v > out_xy.shape[0]:
        out_xy = _grow(out_xy, nv_out + n_v)
    if nr_out + n_r + 1 > out_rs.shape[0]:
        out_rs = _grow(out_rs, nr_out + n_r + 1)
    if nr_out + n_r > out_rp.shape[0]:
        out_rp = _grow(out_rp, nr_out + n_r)
    if np_out + n_r > p_face.shape[0]:
        p_face, p_code = _grow(p_face, np_out + n_r), _grow(p_code, np_out + n_r)
        p_area = _grow(p_area, np_out + n_r)
    return out_xy, out_rs, out_rp, p_face, p_code, p_area


@_jit
def _label(
    inside: int,
    need: np.ndarray,
    c0: int,
    c1: int,
    cert_tri: np.ndarray,
    cert_first: np.ndarray,
    completion: bool,
    lift_of_bits: np.ndarray,
    paper_in: np.ndarray,
) -> int:
    """Label (``4 * lift index + i``, i the paper contact or 3 for the completion;
    -1 none) of a point of the face that lies in the polygons of bit mask ``inside``
    (bit p - 1 for the face's polygon p); certificate k needs those of ``need[k]``.

    A point in more polygons never has label -1 where one in fewer has another: the
    triples held only gain, and so do the paper's R_i (each lifts two triples)."""
    # Bit c set: a certificate of triple c holds the point; per pair contact i, of the
    # certificates with the pair (i, X).
    held = q0 = q1 = q2 = 0
    for k in range(c0, c1):
        if need[k] & ~inside:
            continue
        bit = 1 << cert_tri[k]
        held |= bit
        i = cert_first[k]
        if i == 0:
            q0 |= bit
        elif i == 1:
            q1 |= bit
        elif i == 2:
            q2 |= bit
    # The paper's R_i: the pair (i, X) in both triples without i (bits of the others).
    r0, r1, r2 = (q0 & 6) == 6, (q1 & 5) == 5, (q2 & 3) == 3
    if not completion:  # triple c held by the R_i of the two other i
        held = (6 if r0 else 0) | (5 if r1 else 0) | (3 if r2 else 0)
    li = lift_of_bits[held]
    # The table read once, before the branches: an array last read on several paths
    # costs two atomic reference counts per call (numba's pruning leaves them).
    lj = max(li, 0)
    p0, p1, p2 = paper_in[lj, 0], paper_in[lj, 1], paper_in[lj, 2]
    if li < 0:
        return -1
    if p0 and r0:
        return 4 * li
    if p1 and r1:
        return 4 * li + 1
    if p2 and r2:
        return 4 * li + 2
    return 4 * li + 3 if completion else -1


@_jit
def _in_convex(
    xs: np.ndarray, ys: np.ndarray, r0: int, r1: int, sign: float, px: float, py: float
) -> bool:
    """(px, py) strictly inside the convex ring of vertices ``r0:r1`` (orientation
    ``sign``), by a binary search of the fan about its first vertex."""
    n = r1 - r0
    if n < 3:
        return False
    x0, y0 = xs[r0], ys[r0]
    qx, qy = px - x0, py - y0

    def side(w: int) -> float:  # > 0: the point left of the ray v0 -> v_w (oriented)
        return sign * ((xs[w] - x0) * qy - (ys[w] - y0) * qx)

    if side(r0 + 1) <= 0.0 or side(r1 - 1) >= 0.0:
        return False
    lo, hi = r0 + 1, r1 - 1  # side(lo) > 0 > side(hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if side(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    ex, ey = xs[hi] - xs[lo], ys[hi] - ys[lo]
    return sign * (ex * (py - ys[lo]) - ey * (px - xs[lo])) > 0.0


@_jit
def _ring_area2(xy: np.ndarray, r0: int, r1: int) -> float:
    a = 0.0
    for e in range(r0, r1):
        f = e + 1 if e + 1 < r1 else r0
        a += xy[e, 0] * xy[f, 1] - xy[f, 0] * xy[e, 1]
    return a


@_jit
def _in_ring(
    xs: np.ndarray, ys: np.ndarray, ring: np.ndarray, r0: int, r1: int, px: float, py: float
) -> bool:
    """Even-odd test of (px, py) against the ring of vertex ids ``ring[r0:r1]``."""
    odd = False
    for e in range(r0, r1):
        f = e + 1 if e + 1 < r1 else r0
        x0, y0, x1, y1 = xs[ring[e]], ys[ring[e]], xs[ring[f]], ys[ring[f]]
        if (y0 > py) != (y1 > py):
            if px < x0 + (py - y0) * (x1 - x0) / (y1 - y0):
                odd = not odd
    return odd


@_jit
def _root(parent: np.ndarray, x: int) -> int:
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@_jit
def _join(parent: np.ndarray, x: int, y: int) -> None:
    rx, ry = _root(parent, x), _root(parent, y)
    if rx != ry:
        parent[max(rx, ry)] = min(rx, ry)


@_jit
def graph_components(n: int, s: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Connected components of the undirected graph on ``n`` nodes with edges (s, d):
    the union-find of the carriers (each root the lowest node of its component),
    components numbered in the order of their lowest nodes (as scipy's
    ``connected_components``)."""
    parent = np.arange(n)
    for e in range(s.shape[0]):
        _join(parent, s[e], d[e])
    return _labels(parent)[0]


@_jit
def _labels(parent: np.ndarray) -> tuple[np.ndarray, int]:
    """Component labels of a union-find whose roots are their components' lowest nodes,
    numbered in the order of those nodes; and the number of components."""
    n = parent.shape[0]
    label = np.empty(n, dtype=np.int64)
    n_comp = 0
    for x in range(n):
        r = _root(parent, x)
        if r == x:
            label[x] = n_comp
            n_comp += 1
        else:
            label[x] = label[r]
    return label, n_comp


#: numba's ``np.argsort`` (quicksort) sorts fewer elements than this by insertion.
_SMALL_SORT = 16


@_jit
def _argsort(x: np.ndarray) -> np.ndarray:
    """``np.argsort(x)`` as numba computes it, the same permutation (ties included):
    below ``_SMALL_SORT`` elements its quicksort is one insertion pass, done here
    without its set-up (which costs more than the sort on the few edges of a face)."""
    n = x.shape[0]
    if n >= _SMALL_SORT:
        return np.argsort(x)
    r = np.arange(n)
    for i in range(1, n):
        k = r[i]
        v = x[k]
        j = i
        while j > 0 and _before(v, x[r[j - 1]]):
            r[j] = r[j - 1]
            j -= 1
        r[j] = k
    return r


@_jit
def patch_ids(
    face: np.ndarray,
    lift_id: np.ndarray,
    area: np.ndarray,
    adjacency: np.ndarray,
    n_faces: int,
    n_lifts: int,
    rel_tie: float,
) -> np.ndarray:
    """``regions._patch_ids``: regions (face, lift index, area) joined where they share
    a face or two faces are adjacent (``adjacency`` rows) with the same lift index,
    each patch numbered by its total area, largest first; totals within ``rel_tie`` of
    the previous one keep the order of their first regions. The same steps: the
    totals summed region by region, the sort stable."""
    n = face.shape[0]
    first = np.full((n_faces, n_lifts), -1, dtype=np.int64)
    for k in range(n - 1, -1, -1):
        first[face[k], lift_id[k]] = k
    parent = np.arange(n)
    for k in range(n):
        _join(parent, k, first[face[k], lift_id[k]])
    for lid in range(n_lifts):
        for e in range(adjacency.shape[0]):
            a, b = first[adjacency[e, 0], lid], first[adjacency[e, 1], lid]
            if a >= 0 and b >= 0:
                _join(parent, a, b)
    label, n_comp = _labels(parent)
    total = np.zeros(n_comp)
    for k in range(n):
        total[label[k]] += area[k]
    desc = np.argsort(-total, kind="mergesort")
    # Runs of totals within rel_tie of their predecessor: their first regions' order.
    rank = np.empty(n_comp, dtype=np.int64)
    lo = 0
    while lo < n_comp:
        hi = lo + 1
        while hi < n_comp and not (
            total[desc[hi - 1]] - total[desc[hi]] > rel_tie * abs(total[desc[hi - 1]])
        ):
            hi += 1
        group = np.sort(desc[lo:hi])
        for q in range(hi - lo):
            rank[group[q]] = lo + q
        lo = hi
    out = np.empty(n, dtype=np.int64)
    for k in range(n):
        out[k] = rank[label[k]]
    return out


@_jit
def _boxes(
    xs: np.ndarray, ys: np.ndarray, a: np.ndarray, b: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bounds (x low, x high, y low, y high) of the segments ``a[i]``-``b[i]``."""
    lo_x, hi_x, lo_y, hi_y = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        lo_x[i], hi_x[i] = min(xs[a[i]], xs[b[i]]), max(xs[a[i]], xs[b[i]])
        lo_y[i], hi_y[i] = min(ys[a[i]], ys[b[i]]), max(ys[a[i]], ys[b[i]])
    return lo_x, hi_x, lo_y, hi_y


@_jit
def _near_pairs(
    lo_x: np.ndarray, hi_x: np.ndarray, lo_y: np.ndarray, hi_y: np.ndarray, pad: float
) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (i, j) of boxes that overlap or lie within ``pad`` of each other, by a
    sweep along x: in the sweep's order (i by its low x, then its partners j)."""
    n = lo_x.shape[0]
    order = _argsort(lo_x)
    # Two sweeps, one counting and one writing, rather than arrays grown (reassigned)
    # inside the loops, which would cost reference counts at every step.
    first = np.empty(0, dtype=np.int64)
    second = np.empty(0, dtype=np.int64)
    for sweep in range(2):
        k = 0
        for oi in range(n):
            i = order[oi]
            for oj in range(oi + 1, n):
                j = order[oj]
                if lo_x[j] > hi_x[i] + pad:
                    break
                if lo_y[j] > hi_y[i] + pad or hi_y[j] < lo_y[i] - pad:
                    continue
                if sweep == 1:
                    first[k], second[k] = i, j
                k += 1
        if sweep == 0:
            first = np.empty(k, dtype=np.int64)
            second = np.empty(k, dtype=np.int64)
    return first, second


@_jit
def _carriers(
    xs: np.ndarray,
    ys: np.ndarray,
    seg_p: np.ndarray,
    seg_a: np.ndarray,
    seg_b: np.ndarray,
    ns: int,
    ext: float,
) -> np.ndarray:
    """The carrier of each edge: edges of different polygons that overlap on one
    line (within ``1e-10 ext`` of it, sharing more than an end) share one."""
    parent = np.arange(ns)
    near = 1e-10 * ext
    # The pairs of _near_pairs, tested as the sweep finds them (the joins' order does
    # not matter: each component's root is its lowest edge).
    lo_x, hi_x, lo_y, hi_y = _boxes(xs, ys, seg_a, seg_b, ns)
    order = _argsort(lo_x)
    for oi in range(ns):
        i = order[oi]
        li = -1.0  # edge i's length, once it is needed
        for oj in range(oi + 1, ns):
            j = order[oj]
            if lo_x[j] > hi_x[i] + near:
                break
            if lo_y[j] > hi_y[i] + near or hi_y[j] < lo_y[i] - near:
                continue
            if seg_p[j] != seg_p[i]:
                if li < 0.0:
                    li = math.hypot(xs[seg_b[i]] - xs[seg_a[i]], ys[seg_b[i]] - ys[seg_a[i]])
                if _on_one_line(xs, ys, seg_a, seg_b, i, j, li, near):
                    _join(parent, i, j)
    for i in range(ns):
        parent[i] = _root(parent, i)
    return parent


@jit_with(inline="always", error_model="numpy")
def _on_one_line(
    xs: np.ndarray,
    ys: np.ndarray,
    seg_a: np.ndarray,
    seg_b: np.ndarray,
    i: int,
    j: int,
    li: float,
    near: float,
) -> bool:
    """Whether edge j lies on edge i's line (within ``near``) and they share more than an
    end; ``li`` edge i's length."""
    ax, ay = xs[seg_a[i]], ys[seg_a[i]]
    dx, dy = xs[seg_b[i]] - ax, ys[seg_b[i]] - ay
    bx, by = xs[seg_a[j]], ys[seg_a[j]]
    cx, cy = xs[seg_b[j]], ys[seg_b[j]]
    if abs((bx - ax) * dy - (by - ay) * dx) > near * li:
        return False
    if abs((cx - ax) * dy - (cy - ay) * dx) > near * li:
        return False
    t0 = ((bx - ax) * dx + (by - ay) * dy) / (li * li)
    t1 = ((cx - ax) * dx + (cy - ay) * dy) / (li * li)
    return min(max(t0, t1), 1.0) - max(min(t0, t1), 0.0) > _END


@_jit
def _clip_face(
    xs: np.ndarray, ys: np.ndarray, p_v0: np.ndarray, sign: np.ndarray, m: int, merge: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """Polygon 0 of the vertex table (the face) clipped by the half-plane of every edge
    of polygons ``1:m`` (all convex, orientations ``sign``): its ``n`` vertices, in the
    face's orientation, consecutive ones within ``merge`` of each other merged.

    A half-plane adds at most one vertex to a convex ring, so ``p_v0[m]`` vertices are
    room enough; ``n = -1`` where rounding made the ring cross a line more than twice
    (and it would need more).
    """
    cap = p_v0[m] + 1
    cx, cy = np.empty(cap), np.empty(cap)
    nx, ny = np.empty(cap), np.empty(cap)
    n = p_v0[1] - p_v0[0]
    for w in range(n):
        cx[w], cy[w] = xs[p_v0[0] + w], ys[p_v0[0] + w]
    for p in range(1, m):
        a, b = p_v0[p], p_v0[p + 1]
        for w in range(a, b):
            u = w + 1 if w + 1 < b else a
            ax, ay = xs[w], ys[w]
            dx, dy = xs[u] - ax, ys[u] - ay
            if dx == 0.0 and dy == 0.0:
                continue
            # Keep the side the polygon lies on (left of its edges when counter-clockwise).
            k = 0
            px, py = cx[n - 1], cy[n - 1]
            dp = sign[p] * (dx * (py - ay) - dy * (px - ax))
            for q in range(n):
                qx, qy = cx[q], cy[q]
                dq = sign[p] * (dx * (qy - ay) - dy * (qx - ax))
                if k + 2 > cap:
                    return cx, cy, -1
                if (dp >= 0.0) != (dq >= 0.0):
                    t = dp / (dp - dq)
                    ix, iy = px + t * (qx - px), py + t * (qy - py)
                    if k == 0 or abs(ix - nx[k - 1]) > merge or abs(iy - ny[k - 1]) > merge:
                        nx[k], ny[k] = ix, iy
                        k += 1
                if dq >= 0.0:
                    if k == 0 or abs(qx - nx[k - 1]) > merge or abs(qy - ny[k - 1]) > merge:
                        nx[k], ny[k] = qx, qy
                        k += 1
                px, py, dp = qx, qy, dq
            while k > 1 and abs(nx[k - 1] - nx[0]) <= merge and abs(ny[k - 1] - ny[0]) <= merge:
                k -= 1
            n = k
            if n < 3:
                return cx, cy, 0
            for q in range(n):
                cx[q], cy[q] = nx[q], ny[q]
    return cx, cy, n


@_jit
def convex_face_regions(
    face_xy: np.ndarray,
    face_start: np.ndarray,
    faces: np.ndarray,
    set_xy: np.ndarray,
    set_start: np.ndarray,
    face_sets: np.ndarray,
    cert_start: np.ndarray,
    cert_tri: np.ndarray,
    cert_first: np.ndarray,
    cert_sets: np.ndarray,
    completion: bool,
    min_area: float,
    lift_of_bits: np.ndarray,
    paper_in: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The regions of convex faces ``faces[k]`` (rings ``face_xy[face_start[f]:...]``).

    Face ``k`` owns the set polygons ``face_sets[k]:face_sets[k + 1]`` (rings of
    ``set_xy, set_start``, convex, either orientation, distinct) and the
    certificates ``cert_start[k]:cert_start[k + 1]`` (triple, pair contact or -1,
    up to three set ids, -1 unused: a certificate holds a point in all its
    sets; one with none holds the whole face). ``lift_of_bits[b]`` is the lift
    index of the triples in bit set ``b`` (-1 for fewer than two),
    ``paper_in[li, i]`` whether lift ``li`` holds the paper's R_i. Polygons of
    area at most ``min_area`` are dropped.

    Edges of different polygons on one line share a carrier, split where any
    edge ends or another carrier crosses; vertices closer along a carrier than
    ``_END`` of its length are one. Returns (per face 0, or why it failed: 1
    edges nearly on one line that overlap but share no carrier, 3 a vertex with
    unbalanced boundary edges, 4 rings that cannot be followed, 5 a hole outside
    every outer ring, 6 more than ``_MAX_POLYGONS`` polygons; ring vertices (v, 2),
    ring starts (r + 1), each ring's polygon (outer ring first, then its holes); each polygon's face
    position, label ``4 * li + (i or 3)`` and area), polygons in the order face,
    label. A polygon is dropped when it and the polygons touching it at a vertex
    have an area of at most ``min_area`` together.
    """
    n_f = faces.shape[0]
    why = np.zeros(n_f, dtype=np.int64)
    out_xy = np.empty((256, 2))
    out_rs = np.zeros(65, dtype=np.int64)
    out_rp = np.empty(64, dtype=np.int64)
    p_face = np.empty(32, dtype=np.int64)
    p_code = np.empty(32, dtype=np.int64)
    p_area = np.empty(32)
    nv_out = 0
    nr_out = 0
    np_out = 0
    need = np.zeros(cert_tri.shape[0], dtype=np.int64)
    n_codes = 4 * lift_of_bits.max() + 4
    for k in range(n_f):
        f = faces[k]
        fr0, fr1 = face_start[f], face_start[f + 1]
        s0, s1 = face_sets[k], face_sets[k + 1]
        c0, c1 = cert_start[k], cert_start[k + 1]
        # Sets with the very same ring as an earlier one of the face (a contact's
        # cone about its normal and about the face's, on parallel faces) enter once.
        canon = np.arange(s0, s1)
        for s in range(s0, s1):
            n_s = set_start[s + 1] - set_start[s]
            for t in range(s0, s):
                if canon[t - s0] != t or set_start[t + 1] - set_start[t] != n_s:
                    continue
                same = True
                for w in range(n_s):
                    a, b = set_start[s] + w, set_start[t] + w
                    if set_xy[a, 0] != set_xy[b, 0] or set_xy[a, 1] != set_xy[b, 1]:
                        same = False
                        break
                if same:
                    canon[s - s0] = t
                    break
        m = 1  # polygons: 0 the face, 1.. the distinct sets
        for s in range(s0, s1):
            if canon[s - s0] == s:
                m += 1
        poly_set = np.empty(m, dtype=np.int64)
        poly_set[0] = -1
        p = 1
        for s in range(s0, s1):
            if canon[s - s0] == s:
                poly_set[p] = s
                p += 1
        # Polygon rings as one vertex table (ids), orientation and bounds.
        nvp = fr1 - fr0
        for p in range(1, m):
            nvp += set_start[poly_set[p] + 1] - set_start[poly_set[p]]
        cap = 4 * nvp + 16
        xs = np.empty(cap)
        ys = np.empty(cap)
        p_v0 = np.empty(m + 1, dtype=np.int64)
        sign = np.empty(m)
        v = 0
        for p in range(m):
            p_v0[p] = v
            if p == 0:
                a, b, src = fr0, fr1, face_xy
            else:
                a, b, src = set_start[poly_set[p]], set_start[poly_set[p] + 1], set_xy
            for w in range(a, b):
                xs[v] = src[w, 0]
                ys[v] = src[w, 1]
                v += 1
            sign[p] = 1.0 if _ring_area2(src, a, b) > 0.0 else -1.0
        p_v0[m] = v
        n_poly_v = v
        if m > _MAX_POLYGONS:
            why[k] = 6
            continue
        # Each certificate's polygons as a bit mask (bit p - 1: polygon p).
        for c in range(c0, c1):
            need[c] = 0
            for level in range(3):
                s = cert_sets[c, level]
                if s >= 0:
                    t = canon[s - s0]
                    p = 1
                    while poly_set[p] != t:
                        p += 1
                    need[c] |= 1 << (p - 1)
        fx0, fy0, fx1, fy1 = math.inf, math.inf, -math.inf, -math.inf
        for w in range(p_v0[0], p_v0[1]):
            fx0, fy0 = min(fx0, xs[w]), min(fy0, ys[w])
            fx1, fy1 = max(fx1, xs[w]), max(fy1, ys[w])
        ext = math.hypot(fx1 - fx0, fy1 - fy0)
        pad = 1e-9 * ext
        # A face whose points lose their label when any one polygon leaves them has one
        # region, the face clipped by all its polygons (labels only gain from a polygon
        # more: -1 without one polygon is -1 without any more), or none.
        every = (1 << (m - 1)) - 1
        lab = _label(every, need, c0, c1, cert_tri, cert_first, completion, lift_of_bits,
                     paper_in)  # fmt: skip
        single = True
        if lab >= 0:
            for p in range(1, m):
                if _label(every & ~(1 << (p - 1)), need, c0, c1, cert_tri, cert_first,
                          completion, lift_of_bits, paper_in) >= 0:  # fmt: skip
                    single = False
                    break
        if single:
            if lab < 0:
                continue
            cx, cy, n_c = _clip_face(xs, ys, p_v0, sign, m, _END * ext)
            if n_c >= 0:  # (else rounding bent the clipped ring: traced below)
                a2 = 0.0
                for q in range(n_c):
                    q2 = q + 1 if q + 1 < n_c else 0
                    a2 += cx[q] * cy[q2] - cx[q2] * cy[q]
                if n_c < 3 or 0.5 * abs(a2) <= min_area:
                    continue
                out_xy, out_rs, out_rp, p_face, p_code, p_area = _room(
                    out_xy, out_rs, out_rp, p_face, p_code, p_area, nv_out, nr_out, np_out,
                    n_c, 1,
                )  # fmt: skip
                for q in range(n_c):  # counter-clockwise
                    w = q if a2 > 0.0 else n_c - 1 - q
                    out_xy[nv_out, 0], out_xy[nv_out, 1] = cx[w], cy[w]
                    nv_out += 1
                out_rp[nr_out] = np_out
                nr_out += 1
                out_rs[nr_out] = nv_out
                p_face[np_out], p_code[np_out], p_area[np_out] = k, lab, 0.5 * abs(a2)
                np_out += 1
                continue
        # Each polygon's box, grown by pad: a point outside it is outside the polygon
        # (by far more than rounding), so the labels skip its fan test there.
        box = np.empty((m, 4))
        for p in range(m):
            bx0, by0, bx1, by1 = math.inf, math.inf, -math.inf, -math.inf
            for w in range(p_v0[p], p_v0[p + 1]):
                bx0, by0 = min(bx0, xs[w]), min(by0, ys[w])
                bx1, by1 = max(bx1, xs[w]), max(by1, ys[w])
            box[p, 0], box[p, 1], box[p, 2], box[p, 3] = bx0 - pad, by0 - pad, bx1 + pad, by1 + pad
        # Edges that can reach the face: (owner, start id, end id).
        seg_p = np.empty(n_poly_v, dtype=np.int64)
        seg_a = np.empty(n_poly_v, dtype=np.int64)
        seg_b = np.empty(n_poly_v, dtype=np.int64)
        ns = 0
        for p in range(m):
            a, b = p_v0[p], p_v0[p + 1]
            for w in range(a, b):
                u = w + 1 if w + 1 < b else a
                if xs[w] == xs[u] and ys[w] == ys[u]:
                    continue
                if p > 0 and (
                    max(xs[w], xs[u]) < fx0 - pad or min(xs[w], xs[u]) > fx1 + pad
                    or max(ys[w], ys[u]) < fy0 - pad or min(ys[w], ys[u]) > fy1 + pad
                ):  # fmt: skip
                    continue
                seg_p[ns], seg_a[ns], seg_b[ns] = p, w, u
                ns += 1
        # Carriers: their extreme ends, and each member's ends along them.
        car = _carriers(xs, ys, seg_p, seg_a, seg_b, ns, ext)
        car_id = np.full(ns, -1, dtype=np.int64)
        nc = 0
        for i in range(ns):
            if car[i] == i:
                car_id[i] = nc
                nc += 1
        mem_start = np.zeros(nc + 1, dtype=np.int64)
        for i in range(ns):
            mem_start[car_id[car[i]] + 1] += 1
        for c in range(nc):
            mem_start[c + 1] += mem_start[c]
        mem = np.empty(ns, dtype=np.int64)
        fill = mem_start[:-1].copy()
        for i in range(ns):
            c = car_id[car[i]]
            mem[fill[c]] = i
            fill[c] += 1
        ca = np.empty(nc, dtype=np.int64)
        cb = np.empty(nc, dtype=np.int64)
        mem_t0 = np.empty(ns)
        mem_t1 = np.empty(ns)
        for c in range(nc):
            # Direction of the carrier's first edge; its ends the farthest member ends.
            e0 = mem[mem_start[c]]
            ax, ay = xs[seg_a[e0]], ys[seg_a[e0]]
            dx, dy = xs[seg_b[e0]] - ax, ys[seg_b[e0]] - ay
            lo, hi = math.inf, -math.inf
            for q in range(mem_start[c], mem_start[c + 1]):
                e = mem[q]
                for w in (seg_a[e], seg_b[e]):
                    u = (xs[w] - ax) * dx + (ys[w] - ay) * dy
                    if u < lo:
                        lo, ca[c] = u, w
                    if u > hi:
                        hi, cb[c] = u, w
            span = hi - lo
            for q in range(mem_start[c], mem_start[c + 1]):
                e = mem[q]
                mem_t0[q] = ((xs[seg_a[e]] - ax) * dx + (ys[seg_a[e]] - ay) * dy - lo) / span
                mem_t1[q] = ((xs[seg_b[e]] - ax) * dx + (ys[seg_b[e]] - ay) * dy - lo) / span
        first, second = _near_pairs(*_boxes(xs, ys, ca, cb, nc), pad)
        # Splits of the carriers: (carrier, parameter, vertex id); members' ends first.
        # Each pair adds at most two splits and one vertex: room for all of them, so
        # that no array is reassigned in the loop (that costs reference counts there).
        n_pairs = first.shape[0]
        nsp = 2 * ns
        sp_e = np.empty(nsp + 2 * n_pairs, dtype=np.int64)
        sp_t = np.empty(nsp + 2 * n_pairs)
        sp_v = np.empty(nsp + 2 * n_pairs, dtype=np.int64)
        # The other carrier that meets the carrier there (-1: a member's end).
        sp_o = np.empty(nsp + 2 * n_pairs, dtype=np.int64)
        for c in range(nc):
            for q in range(mem_start[c], mem_start[c + 1]):
                e = mem[q]
                sp_e[2 * q], sp_t[2 * q], sp_v[2 * q] = c, mem_t0[q], seg_a[e]
                sp_e[2 * q + 1], sp_t[2 * q + 1], sp_v[2 * q + 1] = c, mem_t1[q], seg_b[e]
                sp_o[2 * q] = sp_o[2 * q + 1] = -1
        if v + n_pairs > cap:
            cap = v + n_pairs
            xs, ys = _grow(xs, cap), _grow(ys, cap)
        alias = np.arange(cap)
        c_len = np.empty(nc)  # the carriers' lengths
        for c in range(nc):
            c_len[c] = math.hypot(xs[cb[c]] - xs[ca[c]], ys[cb[c]] - ys[ca[c]])
        failed = 0
        for q_pair in range(first.shape[0]):
            i, j = first[q_pair], second[q_pair]
            ax, ay = xs[ca[i]], ys[ca[i]]
            dx, dy = xs[cb[i]] - ax, ys[cb[i]] - ay
            li_ = c_len[i]
            bx, by = xs[ca[j]], ys[ca[j]]
            ex, ey = xs[cb[j]] - bx, ys[cb[j]] - by
            lj = c_len[j]
            den = dx * ey - dy * ex
            qx, qy = bx - ax, by - ay
            if abs(den) <= _PARALLEL * li_ * lj:
                # Parallel: overlaps on one line share a carrier; one left here
                # (nearly on one line, not within the carrier test) is not handled.
                if abs(qx * dy - qy * dx) <= 1e-9 * li_ * ext:
                    t0 = (qx * dx + qy * dy) / (li_ * li_)
                    t1 = ((qx + ex) * dx + (qy + ey) * dy) / (li_ * li_)
                    if min(max(t0, t1), 1.0) - max(min(t0, t1), 0.0) > _END:
                        failed = 1
                        break
                # Ends that meet are one vertex.
                for wi in (ca[i], cb[i]):
                    for wj in (ca[j], cb[j]):
                        if math.hypot(xs[wi] - xs[wj], ys[wi] - ys[wj]) <= _END * min(li_, lj):
                            _join(alias, wi, wj)
                continue
            t = (qx * ey - qy * ex) / den
            s = (qx * dy - qy * dx) / den
            if t < -_END or t > 1.0 + _END or s < -_END or s > 1.0 + _END:
                continue
            t_end = t <= _END or t >= 1.0 - _END
            s_end = s <= _END or s >= 1.0 - _END
            wi = ca[i] if t <= 0.5 else cb[i]
            wj = ca[j] if s <= 0.5 else cb[j]
            if t_end and s_end:
                _join(alias, wi, wj)
                continue
            if t_end:  # an end of carrier i on carrier j
                sp_e[nsp], sp_t[nsp], sp_v[nsp], sp_o[nsp] = j, s, wi, i
                nsp += 1
            elif s_end:  # an end of carrier j on carrier i
                sp_e[nsp], sp_t[nsp], sp_v[nsp], sp_o[nsp] = i, t, wj, j
                nsp += 1
            else:
                xs[v], ys[v] = ax + t * dx, ay + t * dy
                sp_e[nsp], sp_t[nsp], sp_v[nsp], sp_o[nsp] = i, t, v, j
                sp_e[nsp + 1], sp_t[nsp + 1], sp_v[nsp + 1], sp_o[nsp + 1] = j, s, v, i
                nsp += 2
                v += 1
        if failed:
            why[k] = failed
            continue
        n_v = v
        # Splits per carrier, sorted by parameter; ones closer than _END are one vertex.
        cnt = np.zeros(nc + 1, dtype=np.int64)
        for q in range(nsp):
            cnt[sp_e[q] + 1] += 1
        for c in range(nc):
            cnt[c + 1] += cnt[c]
        fill = cnt[:-1].copy()
        order_t = np.empty(nsp)
        order_v = np.empty(nsp, dtype=np.int64)
        order_o = np.empty(nsp, dtype=np.int64)
        for q in range(nsp):
            e = sp_e[q]
            order_t[fill[e]] = sp_t[q]
            order_v[fill[e]] = sp_v[q]
            order_o[fill[e]] = sp_o[q]
            fill[e] += 1
        for c in range(nc):
            for q in range(cnt[c] + 1, cnt[c + 1]):  # insertion sort
                tq, vq, oq = order_t[q], order_v[q], order_o[q]
                r = q - 1
                while r >= cnt[c] and order_t[r] > tq:
                    order_t[r + 1], order_v[r + 1] = order_t[r], order_v[r]
                    order_o[r + 1] = order_o[r]
                    r -= 1
                order_t[r + 1], order_v[r + 1], order_o[r + 1] = tq, vq, oq
            for q in range(cnt[c] + 1, cnt[c + 1]):
                if order_t[q] - order_t[q - 1] <= _END:
                    _join(alias, order_v[q - 1], order_v[q])
        # Vertices where edges of two carriers meet (labels may change there).
        touched = np.zeros(n_v, dtype=np.bool_)
        for q in range(2 * ns, nsp):
            touched[sp_v[q]] = True
        for w in range(n_v):
            alias[w] = _root(alias, w)
            if alias[w] != w:
                touched[w] = touched[alias[w]] = True
        # Pieces of carrier between splits, the labels of their two sides.
        n_sub = nsp
        be_a = np.empty(2 * n_sub, dtype=np.int64)
        be_b = np.empty(2 * n_sub, dtype=np.int64)
        be_c = np.empty(2 * n_sub, dtype=np.int64)
        nb = 0
        side = np.zeros(m, dtype=np.int64)  # +1 / -1: the piece's left / right is inside
        # A whole edge that follows a whole edge of its polygon through a vertex no
        # other edge meets has its labels (nothing changes along a polygon's ring
        # between the crossings).
        last, last_l, last_r = -1, -1, -1
        memo_m0 = memo_m1 = -1  # no mask (masks are >= 0)
        memo_l0 = memo_l1 = -1
        for c in range(nc):
            whole_edge = mem_start[c + 1] - mem_start[c] == 1 and cnt[c + 1] - cnt[c] == 2
            if whole_edge:
                e = mem[mem_start[c]]
                if (
                    last >= 0 and seg_p[e] == seg_p[last] and seg_a[e] == seg_b[last]
                    and not touched[seg_a[e]]
                ):  # fmt: skip
                    last = e
                    if last_l != last_r:
                        if last_l >= 0:
                            be_a[nb], be_b[nb], be_c[nb] = alias[seg_a[e]], alias[seg_b[e]], last_l
                            nb += 1
                        if last_r >= 0:
                            be_a[nb], be_b[nb], be_c[nb] = alias[seg_b[e]], alias[seg_a[e]], last_r
                            nb += 1
                    continue
            last = -1
            # Which polygons hold the last labelled piece's midpoint (``known``; a member
            # there is not strictly inside, nor anywhere on the carrier: a convex
            # polygon's edge line supports it), and the splits since: only a polygon
            # with an edge there can have changed (its boundary meets the carrier only
            # at splits).
            known, z_last = 0, -1
            q = cnt[c]
            while q < cnt[c + 1] - 1:
                prev = alias[order_v[q]]
                r = q + 1
                while r < cnt[c + 1] and alias[order_v[r]] == prev:
                    r += 1
                if r >= cnt[c + 1]:
                    break
                nxt = alias[order_v[r]]
                tm = 0.5 * (order_t[q] + order_t[r])
                q = r
                # The members whose edge holds the piece, and on which side each is inside.
                covered = False
                for g in range(mem_start[c], mem_start[c + 1]):
                    if min(mem_t0[g], mem_t1[g]) < tm < max(mem_t0[g], mem_t1[g]):
                        p = seg_p[mem[g]]
                        side[p] = 1 if (sign[p] > 0.0) == (mem_t1[g] > mem_t0[g]) else -1
                        covered = True
                if not covered:
                    continue
                mx, my = 0.5 * (xs[prev] + xs[nxt]), 0.5 * (ys[prev] + ys[nxt])
                if side[0] != 0:
                    in_face_l, in_face_r = side[0] > 0, side[0] < 0
                else:
                    in_face = _in_convex(xs, ys, p_v0[0], p_v0[1], sign[0], mx, my)
                    in_face_l = in_face_r = in_face
                lab_l = lab_r = -1
                if in_face_l or in_face_r:
                    stale = -1  # every polygon, unless a labelled piece came before
                    if z_last >= 0:
                        stale = 0
                        for z in range(z_last, r):
                            o = order_o[z]
                            if o >= 0:
                                for g in range(mem_start[o], mem_start[o + 1]):
                                    stale |= 1 << seg_p[mem[g]]
                        stale >>= 1  # bit p - 1 for polygon p; the face is tested anyway
                    mask_l = mask_r = 0
                    for q2 in range(1, m):
                        bit = 1 << (q2 - 1)
                        if side[q2] != 0:
                            if side[q2] > 0:
                                mask_l |= bit
                            else:
                                mask_r |= bit
                            known &= ~bit
                            continue
                        if stale & bit:
                            if (
                                box[q2, 0] <= mx <= box[q2, 2] and box[q2, 1] <= my <= box[q2, 3]
                                and _in_convex(xs, ys, p_v0[q2], p_v0[q2 + 1], sign[q2], mx, my)
                            ):  # fmt: skip
                                known |= bit
                            else:
                                known &= ~bit
                        if known & bit:
                            mask_l |= bit
                            mask_r |= bit
                    # The last two masks' labels are kept: neighbouring pieces share them.
                    if in_face_l:
                        if mask_l == memo_m0:
                            lab_l = memo_l0
                        elif mask_l == memo_m1:
                            lab_l = memo_l1
                        else:
                            lab_l = _label(mask_l, need, c0, c1, cert_tri, cert_first,
                                           completion, lift_of_bits, paper_in)  # fmt: skip
                            memo_m1, memo_l1, memo_m0, memo_l0 = memo_m0, memo_l0, mask_l, lab_l
                    if in_face_r:
                        if mask_r == memo_m0:
                            lab_r = memo_l0
                        elif mask_r == memo_m1:
                            lab_r = memo_l1
                        else:
                            lab_r = _label(mask_r, need, c0, c1, cert_tri, cert_first,
                                           completion, lift_of_bits, paper_in)  # fmt: skip
                            memo_m1, memo_l1, memo_m0, memo_l0 = memo_m0, memo_l0, mask_r, lab_r
                    z_last = r
                for g in range(mem_start[c], mem_start[c + 1]):
                    side[seg_p[mem[g]]] = 0
                if whole_edge:
                    last, last_l, last_r = mem[mem_start[c]], lab_l, lab_r
                if lab_l != lab_r:
                    if lab_l >= 0:
                        be_a[nb], be_b[nb], be_c[nb] = prev, nxt, lab_l
                        nb += 1
                    if lab_r >= 0:
                        be_a[nb], be_b[nb], be_c[nb] = nxt, prev, lab_r
                        nb += 1
        # Room for all this face's polygons: each ring vertex starts one boundary edge, so
        # a face adds at most nb vertices, rings and polygons. Grown here, once per face:
        # an array reassigned inside a loop costs reference counts at every iteration.
        out_xy, out_rs, out_rp, p_face, p_code, p_area = _room(
            out_xy, out_rs, out_rp, p_face, p_code, p_area, nv_out, nr_out, np_out, nb, nb
        )
        # Rings per label, region on the left. The work arrays are the face's, sized for
        # every label (a label has at most nb edges and rings), and reset per label.
        ea = np.empty(nb, dtype=np.int64)
        eb = np.empty(nb, dtype=np.int64)
        out_e = np.empty(nb, dtype=np.int64)
        used = np.empty(nb, dtype=np.bool_)
        ring_v = np.empty(nb, dtype=np.int64)
        ring_s = np.empty(nb + 1, dtype=np.int64)
        area = np.empty(nb)
        owner = np.empty(nb, dtype=np.int64)
        net = np.empty(nb)
        lobe = np.empty(nb, dtype=np.int64)
        part_area = np.empty(nb)
        deg = np.empty(n_v, dtype=np.int64)
        seen = np.empty(n_v, dtype=np.int64)
        out_start = np.empty(n_v + 1, dtype=np.int64)
        fill_o = np.empty(n_v, dtype=np.int64)
        for code in range(n_codes):
            ne = 0
            for q in range(nb):
                if be_c[q] == code:
                    ea[ne], eb[ne] = be_a[q], be_b[q]
                    ne += 1
            if ne == 0:
                continue
            for q in range(n_v):
                deg[q] = 0
                out_start[q] = 0
            out_start[n_v] = 0
            for q in range(ne):
                out_start[ea[q] + 1] += 1
                deg[eb[q]] += 1
            for q in range(n_v):
                out_start[q + 1] += out_start[q]
            for q in range(n_v):
                if out_start[q + 1] - out_start[q] != deg[q]:
                    failed = 3
                    break
            if failed:
                break
            for q in range(n_v):
                fill_o[q] = out_start[q]
            for q in range(ne):
                out_e[fill_o[ea[q]]] = q
                fill_o[ea[q]] += 1
            for q in range(ne):
                used[q] = False
            ring_s[0] = 0
            n_ring = 0
            nvr = 0
            for e0 in range(ne):
                if used[e0]:
                    continue
                e = e0
                while True:
                    used[e] = True
                    ring_v[nvr] = ea[e]
                    nvr += 1
                    here = eb[e]
                    if out_start[here + 1] - out_start[here] == 1:
                        # One way on: the turn's angle cannot change the choice.
                        best = out_e[out_start[here]]
                        if best == e0:
                            break
                        if used[best]:
                            failed = 4
                            break
                        e = best
                        continue
                    rx, ry = xs[ea[e]] - xs[here], ys[ea[e]] - ys[here]
                    ref = math.atan2(ry, rx)
                    best, best_turn = -1, math.inf
                    for o in range(out_start[here], out_start[here + 1]):
                        cand = out_e[o]
                        ang = math.atan2(ys[eb[cand]] - ys[here], xs[eb[cand]] - xs[here])
                        turn = ref - ang
                        while turn <= 0.0:
                            turn += 2.0 * math.pi
                        while turn > 2.0 * math.pi:
                            turn -= 2.0 * math.pi
                        if turn < best_turn:
                            best, best_turn = cand, turn
                    if best == e0:
                        break
                    if best < 0 or used[best]:
                        failed = 4
                        break
                    e = best
                if failed:
                    break
                n_ring += 1
                ring_s[n_ring] = nvr
            if failed:
                break
            # Outer rings (counter-clockwise) and holes; each hole in the smallest
            # outer ring holding the midpoint of its first edge.
            for r in range(n_ring):
                a2 = 0.0
                for q in range(ring_s[r], ring_s[r + 1]):
                    q2 = q + 1 if q + 1 < ring_s[r + 1] else ring_s[r]
                    a2 += xs[ring_v[q]] * ys[ring_v[q2]] - xs[ring_v[q2]] * ys[ring_v[q]]
                area[r] = 0.5 * a2
            for r in range(n_ring):
                owner[r] = -1
            for r in range(n_ring):
                if area[r] >= 0.0 or ring_s[r + 1] - ring_s[r] < 3:
                    continue
                va, vb = ring_v[ring_s[r]], ring_v[ring_s[r] + 1]
                mx, my = 0.5 * (xs[va] + xs[vb]), 0.5 * (ys[va] + ys[vb])
                best_a = math.inf
                for r2 in range(n_ring):
                    if area[r2] > 0.0 and area[r2] < best_a:
                        if _in_ring(xs, ys, ring_v, ring_s[r2], ring_s[r2 + 1], mx, my):
                            owner[r], best_a = r2, area[r2]
                if owner[r] < 0:
                    failed = 5
                    break
            if failed:
                break
            # Outer rings that touch at a vertex are one part for the area test (GEOS
            # gives such lobes as one polygon, and the regions keep parts above
            # min_area): each polygon's area with its holes, summed per part.
            for r in range(n_ring):
                net[r] = 0.0
                lobe[r] = r
                part_area[r] = 0.0
            for q in range(n_v):
                seen[q] = -1
            for r in range(n_ring):
                if area[r] <= 0.0 or ring_s[r + 1] - ring_s[r] < 3:
                    continue
                net[r] += area[r]
                for q in range(ring_s[r], ring_s[r + 1]):
                    w = ring_v[q]
                    if seen[w] < 0:
                        seen[w] = r
                    else:
                        _join(lobe, r, seen[w])
            for r in range(n_ring):
                if owner[r] >= 0:
                    net[owner[r]] += area[r]
            for r in range(n_ring):
                part_area[_root(lobe, r)] += net[r]
            for r in range(n_ring):
                if area[r] <= 0.0 or ring_s[r + 1] - ring_s[r] < 3:
                    continue
                total = net[r]
                if part_area[_root(lobe, r)] <= min_area:
                    continue
                for r3 in range(-1, n_ring):  # the outer ring, then its holes
                    r2 = r if r3 < 0 else r3
                    if r3 >= 0 and owner[r3] != r:
                        continue
                    for q in range(ring_s[r2], ring_s[r2 + 1]):
                        out_xy[nv_out, 0] = xs[ring_v[q]]
                        out_xy[nv_out, 1] = ys[ring_v[q]]
                        nv_out += 1
                    out_rp[nr_out] = np_out
                    nr_out += 1
                    out_rs[nr_out] = nv_out
                p_face[np_out], p_code[np_out], p_area[np_out] = k, code, total
                np_out += 1
        if failed:
            why[k] = failed
            # Drop what this face wrote.
            while np_out > 0 and p_face[np_out - 1] == k:
                np_out -= 1
            while nr_out > 0 and out_rp[nr_out - 1] >= np_out:
                nr_out -= 1
            nv_out = out_rs[nr_out]
    return (
        why, out_xy[:nv_out].copy(), out_rs[: nr_out + 1].copy(), out_rp[:nr_out].copy(),
        p_face[:np_out].copy(), p_code[:np_out].copy(), p_area[:np_out].copy(),
    )  # fmt: skip


@jit_with(inline="always", error_model="numpy")
def _put(buf: np.ndarray, at: int, value: float, cell: np.ndarray, cell_bytes: np.ndarray) -> int:
    """``value`` written at ``at`` as the bytes of ``cell`` (a one-element array of the
    WKB field's type, ``cell_bytes`` its uint8 view); returns the position after them."""
    cell[0] = value
    for b in range(cell_bytes.shape[0]):
        buf[at + b] = cell_bytes[b]
    return at + cell_bytes.shape[0]


@jit_with(inline="always", error_model="numpy")
def _ring_points(xy: np.ndarray, r0: int, r1: int) -> int:
    """The ring ``xy[r0:r1]``'s point count in WKB: shapely closes a ring whose last
    vertex is not its first by repeating the first."""
    closed = xy[r1 - 1, 0] == xy[r0, 0] and xy[r1 - 1, 1] == xy[r0, 1]
    return r1 - r0 + (0 if closed else 1)


@jit_with(inline="always", error_model="numpy")
def _polygon_size(xy: np.ndarray, ring_start: np.ndarray, q0: int, q1: int) -> int:
    """Bytes of the little-endian WKB Polygon of rings ``q0:q1``."""
    size = 9
    for q in range(q0, q1):
        size += 4 + 16 * _ring_points(xy, ring_start[q], ring_start[q + 1])
    return size


@jit_with(inline="always", error_model="numpy")
def _polygon_wkb(
    buf: np.ndarray,
    at: int,
    xy: np.ndarray,
    ring_start: np.ndarray,
    q0: int,
    q1: int,
    u4: np.ndarray,
    u4b: np.ndarray,
    f8: np.ndarray,
    f8b: np.ndarray,
) -> int:
    """The WKB Polygon of rings ``q0:q1`` written at ``at``; returns the position after
    it. Straight-line array use (the first vertex read before the closing test), inlined:
    no reference counts per call."""
    buf[at] = 1
    at = _put(buf, at + 1, 3, u4, u4b)
    at = _put(buf, at, q1 - q0, u4, u4b)
    for q in range(q0, q1):
        r0, r1 = ring_start[q], ring_start[q + 1]
        n = _ring_points(xy, r0, r1)
        x0, y0 = xy[r0, 0], xy[r0, 1]
        at = _put(buf, at, n, u4, u4b)
        for w in range(r0, r1):
            at = _put(buf, at, xy[w, 0], f8, f8b)
            at = _put(buf, at, xy[w, 1], f8, f8b)
        if n > r1 - r0:
            at = _put(buf, at, x0, f8, f8b)
            at = _put(buf, at, y0, f8, f8b)
    return at


@jit_with(inline="always", error_model="numpy")
def _strictly_convex(xy: np.ndarray, r0: int, r1: int) -> bool:
    """Whether the ring ``xy[r0:r1]`` (open, or closed by a repeated first vertex) is
    strictly convex: finite, at least three vertices, every turn the same way by more
    than ``_CONVEX_TURN`` (the sine of the angle between neighbouring edges), and its
    edge directions turning once around. Such a ring is simple, so a polygon of it
    alone is valid."""
    n = r1 - r0
    if n >= 2 and xy[r1 - 1, 0] == xy[r0, 0] and xy[r1 - 1, 1] == xy[r0, 1]:
        n -= 1
    ok = n >= 3
    turning = 0.0
    sense = 0.0
    w = 0
    while ok and w < n:
        a, b, c = r0 + (w + n - 1) % n, r0 + w, r0 + (w + 1) % n
        ex, ey = xy[b, 0] - xy[a, 0], xy[b, 1] - xy[a, 1]
        fx, fy = xy[c, 0] - xy[b, 0], xy[c, 1] - xy[b, 1]
        cross = ex * fy - ey * fx
        size = math.sqrt((ex * ex + ey * ey) * (fx * fx + fy * fy))
        if w == 0:
            sense = 1.0 if cross > 0.0 else -1.0
        ok = sense * cross > _CONVEX_TURN * size and size < math.inf
        turning += math.atan2(sense * cross, ex * fx + ey * fy)
        w += 1
    return ok and abs(turning - 2.0 * math.pi) < 1e-6


@_jit
def grouped_wkb(
    xy: np.ndarray,
    ring_start: np.ndarray,
    ring_poly: np.ndarray,
    p_face: np.ndarray,
    p_code: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The polygons of :func:`convex_face_regions` (rings ``xy, ring_start``, ring
    ``r`` of polygon ``ring_poly[r]``, outer ring first) as little-endian WKB, one
    geometry per run of polygons with the same (face, label): a Polygon for one, a
    MultiPolygon of them in order for more; rings closed as shapely's
    ``from_ragged_array`` closes them (the first vertex repeated where the last is
    not it). Returns (the bytes, each geometry's start and end (g + 1), each run's
    first polygon, whether the geometry is one polygon of one strictly convex ring:
    valid, no validity test needed). ``shapely.from_wkb`` of the pieces gives the
    geometries that ``from_ragged_array`` and ``multipolygons`` make, coordinate for
    coordinate.
    """
    n_p = p_face.shape[0]
    p_ring = np.zeros(n_p + 1, dtype=np.int64)
    for r in range(ring_poly.shape[0]):
        p_ring[ring_poly[r] + 1] += 1
    for p in range(n_p):
        p_ring[p + 1] += p_ring[p]
    n_g = 0
    for p in range(n_p):
        if p == 0 or p_face[p] != p_face[p - 1] or p_code[p] != p_code[p - 1]:
            n_g += 1
    first = np.empty(n_g, dtype=np.int64)
    g = 0
    for p in range(n_p):
        if p == 0 or p_face[p] != p_face[p - 1] or p_code[p] != p_code[p - 1]:
            first[g] = p
            g += 1
    u4 = np.empty(1, dtype=np.uint32)
    u4b = u4.view(np.uint8)
    f8 = np.empty(1)
    f8b = f8.view(np.uint8)
    starts = np.zeros(n_g + 1, dtype=np.int64)
    convex = np.zeros(n_g, dtype=np.bool_)
    for g in range(n_g):  # the sizes, then the bytes
        p0 = first[g]
        p1 = first[g + 1] if g + 1 < n_g else n_p
        if p1 - p0 == 1 and p_ring[p0 + 1] - p_ring[p0] == 1:
            q = p_ring[p0]
            convex[g] = _strictly_convex(xy, ring_start[q], ring_start[q + 1])
        size = 0 if p1 - p0 == 1 else 9
        for p in range(p0, p1):
            size += _polygon_size(xy, ring_start, p_ring[p], p_ring[p + 1])
        starts[g + 1] = starts[g] + size
    buf = np.empty(starts[n_g], dtype=np.uint8)
    for g in range(n_g):
        p0 = first[g]
        p1 = first[g + 1] if g + 1 < n_g else n_p
        at = starts[g]
        if p1 - p0 > 1:
            buf[at] = 1
            at = _put(buf, at + 1, 6, u4, u4b)
            at = _put(buf, at, p1 - p0, u4, u4b)
        for p in range(p0, p1):
            at = _polygon_wkb(buf, at, xy, ring_start, p_ring[p], p_ring[p + 1], u4, u4b, f8, f8b)
    return buf, starts, first, convex


@_jit
def face_part_sets(
    faces: np.ndarray,
    cert_face: np.ndarray,
    sets: np.ndarray,
    status: np.ndarray,
    ring_at: np.ndarray,
    part_status: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    """The inputs :func:`convex_face_regions` takes from ``regions._Assembly``: the
    certificates ``cert_face`` (grouped by face, in the order of ``faces``, ascending)
    with their set rows ``sets`` (-1 unused) of statuses ``status``; a set counts where
    its status is ``part_status``. Returns (each certificate's sets as local ids, -1
    where not PART; the rows of the local ids, face after face and ascending within a
    face (a row belongs to one face); where each face's local ids start (len(faces) +
    1); where each face's certificates start (len(faces) + 1); whether some PART set has
    no ring kept (``ring_at`` < 0), for the caller to look at its polygon)."""
    n_f = faces.shape[0]
    n_c = cert_face.shape[0]
    local = np.full((n_c, 3), -1, dtype=np.int64)
    cert_start = np.zeros(n_f + 1, dtype=np.int64)
    face_sets = np.zeros(n_f + 1, dtype=np.int64)
    rows = np.empty(3 * n_c, dtype=np.int64)
    n_rows = 0
    unkept = False
    c = 0
    for k in range(n_f):
        c0 = c
        while c < n_c and cert_face[c] == faces[k]:
            c += 1
        cert_start[k + 1] = c
        r0 = n_rows
        for q in range(c0, c):  # this face's distinct PART rows, sorted by insertion
            for level in range(3):
                s = sets[q, level]
                if s < 0 or status[s] != part_status:
                    continue
                unkept = unkept or ring_at[s] < 0
                w = n_rows
                while w > r0 and rows[w - 1] > s:
                    w -= 1
                if w > r0 and rows[w - 1] == s:
                    continue
                for z in range(n_rows, w, -1):
                    rows[z] = rows[z - 1]
                rows[w] = s
                n_rows += 1
        face_sets[k + 1] = n_rows
        for q in range(c0, c):
            for level in range(3):
                s = sets[q, level]
                if s < 0 or status[s] != part_status:
                    continue
                w = r0
                while rows[w] != s:
                    w += 1
                local[q, level] = w
    return local, rows[:n_rows].copy(), face_sets, cert_start, unkept
