"""The free-finger screen of :mod:`handgrasp.ik.finger_table`, compiled per contact with numba.

The NumPy path asks a k-d tree for the ``k`` grid points nearest each contact
(within the radius), then tests them with array operations. Here the grid's
sphere centres are binned once per finger into cubes of about the radius
(:func:`handgrasp.ik.finger_table._bins`), so a contact's neighbours within the
radius lie in the 27 cubes about its own; the ``k`` nearest are kept sorted,
and they are tested in order of distance until the first that qualifies (the
one the NumPy path's ``argmin`` picks), each grid point's finger and body tests
computed at most once per call.

The answers are the NumPy path's, bit for bit: squared distances summed as
scipy's k-d tree sums them (``((dx dx + dy dy) + dz dz)``, then the square
root). Where a comparison is too close to call for another summation order of
NumPy or BLAS (a pad-axis cosine, a plane height or a squared distance within
a few rounding errors of its threshold), or where the k-d tree's own order is
not defined (two squared distances of the candidates within rounding of each
other, or of the radius), the contact is marked undecided and the caller asks
the NumPy path for it. Importing this module imports numba; the cache is that
of :mod:`handgrasp._fc3_jit`.
"""

from __future__ import annotations

import math

import numpy as np

from handgrasp._fc3_jit import _jit

# States of a grid point's finger test (avoid points) and body test (planes).
_UNKNOWN, _PASS, _FAIL, _UNSURE = 0, 1, 2, 3


@_jit
def _clear_of(skel: np.ndarray, avoid: np.ndarray, c2: float, tie: float) -> int:
    """Whether no skeleton point (s, 3) is within sqrt(c2) of an avoid point (a, 3)."""
    least = math.inf
    for s in range(skel.shape[0]):
        px, py, pz = skel[s, 0], skel[s, 1], skel[s, 2]
        for a in range(avoid.shape[0]):
            dx = avoid[a, 0] - px
            dy = avoid[a, 1] - py
            dz = avoid[a, 2] - pz
            d2 = (dx * dx + dy * dy) + dz * dz
            if d2 < least:
                least = d2
    if not least == least:
        return _UNSURE
    if least < c2 - tie:
        return _FAIL
    if least <= c2 + tie:
        return _UNSURE
    return _PASS


@_jit
def _outside(
    skel: np.ndarray,
    tip_node: int,
    normals: np.ndarray,
    offsets: np.ndarray,
    clearance: float,
    margin: float,
) -> int:
    """Whether every skeleton point but the tip is at least ``clearance`` above the object.

    A point's height is the least over pieces (k, f) of the largest ``n . x - d``
    over the piece's planes; a height within ``margin`` of ``clearance`` is
    too close to call.
    """
    unsure = False
    hi_bar = clearance + margin
    lo_bar = clearance - margin
    for s in range(skel.shape[0]):
        if s == tip_node:
            continue
        px, py, pz = skel[s, 0], skel[s, 1], skel[s, 2]
        for p in range(normals.shape[0]):
            top = -math.inf
            passed = False
            for j in range(normals.shape[1]):
                h = ((px * normals[p, j, 0] + py * normals[p, j, 1]) + pz * normals[p, j, 2]) - (
                    offsets[p, j]
                )
                if not h == h:
                    return _UNSURE
                if h >= hi_bar:
                    passed = True
                    break
                if h > top:
                    top = h
            if passed:
                continue
            if top < lo_bar:
                return _FAIL
            unsure = True
    return _UNSURE if unsure else _PASS


@_jit
def _bin_reach(
    local_d: np.ndarray, cos_alpha: float, rho: np.ndarray, axis_max: float
) -> np.ndarray:
    """Per pad-axis bin, the least cosine between its centre and ``u / |u|`` at which one
    of its axes ``a`` may still have ``a . u > cos_alpha``, for every ``u`` of ``local_d``.

    Bin ``b`` holds axes within the angle ``rho_b`` of its centre; ``a . u`` is at
    most ``|a| |u| cos(theta)`` at the angle ``theta`` between them, so only bins
    whose centre is within ``rho_b + beta`` of ``u`` may, with ``beta`` the largest
    ``theta`` that passes (largest for the longest finite ``u`` while
    ``cos_alpha > 0``). 2 where no bin may, -2 where every bin may.
    """
    bar = cos_alpha - 1e-9
    if not bar > 0.0:  # a cone of half-angle pi/2 or more: every bin
        return np.full(rho.shape[0], -2.0)
    longest = 0.0
    for c in range(local_d.shape[0]):
        ux, uy, uz = local_d[c, 0], local_d[c, 1], local_d[c, 2]
        norm = math.sqrt((ux * ux + uy * uy) + uz * uz)
        if norm > longest and norm < math.inf:
            longest = norm
    reach = np.full(rho.shape[0], 2.0)
    ratio = bar / (axis_max * longest) if longest > 0.0 else 2.0
    if ratio > 1.0:
        return reach
    beta = math.acos(max(ratio, -1.0))
    for b in range(rho.shape[0]):
        angle = rho[b] + beta
        reach[b] = math.cos(angle) - 1e-9 if angle < math.pi else -2.0
    return reach


@_jit
def _cosine(
    ax: float, ay: float, az: float, ux: float, uy: float, uz: float, cos_alpha: float
) -> int:
    """``a . u > cos_alpha``: _PASS, _FAIL, or _UNSURE (within rounding of another order)."""
    px, py, pz = ax * ux, ay * uy, az * uz
    cos = (px + py) + pz
    spread = 1e-13 * ((abs(px) + abs(py)) + abs(pz)) + 1e-300
    if cos > cos_alpha + spread:
        return _PASS
    if cos < cos_alpha - spread:
        return _FAIL
    return _UNSURE


#: ``_BIT[2**j % 67] == j``: the index of a one-bit int64 (2**j, j < 63).
_BIT = np.zeros(67, dtype=np.int64)
for _j in range(63):
    _BIT[(1 << _j) % 67] = _j


@_jit
def _hopeful(
    qx: float,
    qy: float,
    qz: float,
    ux: float,
    uy: float,
    uz: float,
    fx: float,
    fy: float,
    fz: float,
    tx: int,
    ty: int,
    tz: int,
    cos_alpha: float,
    bar: float,
    binned: np.ndarray,
    binned_axes: np.ndarray,
    wanted: int,
    cell_mask: np.ndarray,
    bin_start: np.ndarray,
    side2: float,
    dims: np.ndarray,
    visit: np.ndarray,
    visit_lb: np.ndarray,
) -> bool:
    """Whether a grid point within ``sqrt(bar)`` of q may have its pad axis pass.

    False only when none does (the pad-axis bins ``wanted``, those that may pass,
    hold no centre within ``sqrt(bar)``, or each of those centres' cosines fails
    by more than rounding); the contact then does not qualify.
    """
    d0, d1, d2 = dims[0], dims[1], dims[2]
    for v in range(visit.shape[0]):
        if visit_lb[v] * side2 > bar:
            break
        ix, iy, iz = tx + visit[v, 0], ty + visit[v, 1], tz + visit[v, 2]
        if ix < 0 or iy < 0 or iz < 0 or ix >= d0 or iy >= d1 or iz >= d2:
            continue
        cell = (ix * d1 + iy) * d2 + iz
        bits = cell_mask[cell] & wanted
        if bits == 0:
            continue
        gx = max(max(ix - fx, fx - ix - 1.0) - 1e-9, 0.0)
        gy = max(max(iy - fy, fy - iy - 1.0) - 1e-9, 0.0)
        gz = max(max(iz - fz, fz - iz - 1.0) - 1e-9, 0.0)
        if ((gx * gx + gy * gy) + gz * gz) * side2 > bar:
            continue
        while bits:
            low = bits & -bits
            bits ^= low
            b = _BIT[low % 67]
            for p in range(bin_start[cell, b], bin_start[cell, b + 1]):
                dx = binned[p, 0] - qx
                dy = binned[p, 1] - qy
                dz = binned[p, 2] - qz
                if not (dx * dx + dy * dy) + dz * dz < bar:
                    continue
                ax, ay, az = binned_axes[p, 0], binned_axes[p, 1], binned_axes[p, 2]
                if _cosine(ax, ay, az, ux, uy, uz, cos_alpha) != _FAIL:
                    return True
    return False


@_jit
def screen(
    local_c: np.ndarray,
    local_d: np.ndarray,
    cos_alpha: float,
    r2: float,
    k: int,
    ball_centre: np.ndarray,
    ball_bound: float,
    binned: np.ndarray,
    binned_axes: np.ndarray,
    binned_bin: np.ndarray,
    order: np.ndarray,
    cell_start: np.ndarray,
    cell_mask: np.ndarray,
    near_mask: np.ndarray,
    bin_start: np.ndarray,
    origin: np.ndarray,
    inv_side: float,
    side2: float,
    dims: np.ndarray,
    visit: np.ndarray,
    visit_lb: np.ndarray,
    present: np.ndarray,
    bin_centres: np.ndarray,
    rho: np.ndarray,
    axis_max: float,
    axes: np.ndarray,
    skeleton: np.ndarray,
    tip_node: int,
    avoid: np.ndarray,
    c2: float,
    normals: np.ndarray,
    offsets: np.ndarray,
    body_clearance: float,
    plane_margin: float,
    tie_rel: float,
    ok: np.ndarray,
    miss: np.ndarray,
    best: np.ndarray,
    undecided: np.ndarray,
) -> None:
    """Screen contacts (m, 3) in the palm frame; fill ``ok``, ``miss``, ``best``, ``undecided``.

    The sphere centres are binned into cubes (:func:`handgrasp.ik.finger_table._bins`):
    ``binned`` (n, 3) in cube order, with their pad axes and pad-axis bins,
    ``order`` (n,) their grid indices, ``cell_start`` (cells + 1,) where each
    cube's run begins, ``cell_mask`` the pad-axis bins present in each cube.
    ``avoid`` (a, 3) may be empty (no finger test) and ``normals`` (k, f, 3)
    too (no body test). ``best`` is the grid index of the qualifying grid
    point (-1 if none).

    A contact is first looked at for any grid point within the radius whose pad
    axis may pass (cubes and points of the pad-axis bins that may, only); most
    have none and do not qualify. For the others, the ``k`` nearest are found
    and tested in order as the NumPy path tests them.
    """
    n = axes.shape[0]
    finger = np.zeros(n, dtype=np.int8)
    body = np.zeros(n, dtype=np.int8)
    use_avoid = avoid.shape[0] > 0
    use_planes = normals.shape[0] > 0
    tie = tie_rel * r2
    tie_c = tie_rel * c2
    cap = k + 1
    near_d2 = np.empty(cap)
    near_i = np.empty(cap, dtype=np.int64)
    d0, d1, d2_ = dims[0], dims[1], dims[2]
    bar = r2 + tie
    reach = _bin_reach(local_d, cos_alpha, rho, axis_max)
    every = (1 << 62) - 1
    for c in range(local_c.shape[0]):
        ok[c] = False
        miss[c] = math.inf
        best[c] = -1
        undecided[c] = False
        qx, qy, qz = local_c[c, 0], local_c[c, 1], local_c[c, 2]
        ux, uy, uz = local_d[c, 0], local_d[c, 1], local_d[c, 2]
        # The NumPy path's bounding-ball test (its norm, summed in some order).
        bx, by, bz = qx - ball_centre[0], qy - ball_centre[1], qz - ball_centre[2]
        gap = math.sqrt((bx * bx + by * by) + bz * bz)
        slack = 1e-12 * (ball_bound + gap)
        if not gap <= ball_bound + slack:
            if not gap == gap:
                undecided[c] = True
            continue
        if gap >= ball_bound - slack:
            undecided[c] = True
            continue
        fx = (qx - origin[0]) * inv_side
        fy = (qy - origin[1]) * inv_side
        fz = (qz - origin[2]) * inv_side
        tx, ty, tz = math.floor(fx), math.floor(fy), math.floor(fz)
        # Cubes within the radius (and a rounding error), in order of their least
        # possible distance; a cube farther than the bound (the radius, or the
        # (k+1)-th nearest once as many are known) is skipped.
        # The pad-axis bins that may pass, of those near q (a bin only when its
        # centre is within reach of u; every bin when u has no direction).
        inside = 0 <= tx < d0 and 0 <= ty < d1 and 0 <= tz < d2_
        near = near_mask[(tx * d1 + ty) * d2_ + tz] if inside else every
        if near == 0:
            continue
        norm = math.sqrt((ux * ux + uy * uy) + uz * uz)
        if norm > 1e-12 and norm < math.inf:
            wanted = 0
            for i in range(present.shape[0]):
                b = present[i]
                if near >> b & 1 and (
                    (bin_centres[b, 0] * ux + bin_centres[b, 1] * uy) + bin_centres[b, 2] * uz
                    >= reach[b] * norm
                ):
                    wanted |= 1 << b
        else:
            wanted = near
        if wanted == 0:
            continue
        hopeful = _hopeful(
            qx, qy, qz, ux, uy, uz, fx, fy, fz, tx, ty, tz, cos_alpha, bar + tie, binned,
            binned_axes, wanted, cell_mask, bin_start, side2, dims, visit, visit_lb,
        )  # fmt: skip
        if not hopeful:
            continue  # no pad axis within the radius passes: the contact does not qualify
        count = 0
        limit = bar
        for v in range(visit.shape[0]):
            if visit_lb[v] * side2 > limit + tie:
                break
            ix, iy, iz = tx + visit[v, 0], ty + visit[v, 1], tz + visit[v, 2]
            if ix < 0 or iy < 0 or iz < 0 or ix >= d0 or iy >= d1 or iz >= d2_:
                continue
            gx = max(max(ix - fx, fx - ix - 1.0) - 1e-9, 0.0)
            gy = max(max(iy - fy, fy - iy - 1.0) - 1e-9, 0.0)
            gz = max(max(iz - fz, fz - iz - 1.0) - 1e-9, 0.0)
            if ((gx * gx + gy * gy) + gz * gz) * side2 > limit + tie:
                continue
            cell = (ix * d1 + iy) * d2_ + iz
            for p in range(cell_start[cell], cell_start[cell + 1]):
                dx = binned[p, 0] - qx
                dy = binned[p, 1] - qy
                dz = binned[p, 2] - qz
                dd = (dx * dx + dy * dy) + dz * dz
                if not dd < limit:
                    if not (dd == limit and count == cap):
                        continue
                gi = order[p]
                if count == cap:
                    last = count - 1
                    if dd == near_d2[last] and gi > near_i[last]:
                        continue
                    count -= 1
                # Insert keeping (d2, index) ascending.
                j = count
                while j > 0 and (
                    near_d2[j - 1] > dd or (near_d2[j - 1] == dd and near_i[j - 1] > gi)
                ):
                    near_d2[j] = near_d2[j - 1]
                    near_i[j] = near_i[j - 1]
                    j -= 1
                near_d2[j] = dd
                near_i[j] = gi
                count += 1
                if count == cap:
                    limit = near_d2[cap - 1]
        used = min(count, k)
        unsure = False
        for j in range(used):
            if near_d2[j] >= r2 - tie:
                unsure = True
        for j in range(count - 1):
            if near_d2[j + 1] - near_d2[j] <= tie:
                unsure = True
        if unsure:
            undecided[c] = True
            continue
        for j in range(used):
            g = near_i[j]
            verdict = _cosine(axes[g, 0], axes[g, 1], axes[g, 2], ux, uy, uz, cos_alpha)
            if verdict == _FAIL:
                continue
            if verdict == _UNSURE:
                unsure = True
                break
            if use_avoid:
                if finger[g] == _UNKNOWN:
                    finger[g] = _clear_of(skeleton[g], avoid, c2, tie_c)
                if finger[g] == _FAIL:
                    continue
                if finger[g] == _UNSURE:
                    unsure = True
                    break
            if use_planes:
                if body[g] == _UNKNOWN:
                    body[g] = _outside(
                        skeleton[g], tip_node, normals, offsets, body_clearance, plane_margin
                    )
                if body[g] == _FAIL:
                    continue
                if body[g] == _UNSURE:
                    unsure = True
                    break
            ok[c] = True
            miss[c] = math.sqrt(near_d2[j])
            best[c] = g
            break
        if unsure:
            ok[c] = False
            miss[c] = math.inf
            best[c] = -1
            undecided[c] = True
