"""Lower bounds of the collision pairs' distances, compiled with numba.

:class:`handgrasp.ik.collision.CollisionChecker` decides with these bounds
which pairs it measures with coal where numba is installed (and
``HANDGRASP_JIT`` is not ``0``). They are tighter than the NumPy path's
bounding-sphere bounds: each hand primitive is taken as a box (centre ``c``,
unit axes ``R[:, i]``, half extents ``h_i``) grown by a radius ``rho`` (a box:
``rho = 0``; a sphere: ``h = 0``, ``rho`` its radius; any other shape:
``h = 0``, ``rho`` its bounding radius), whose extent along a unit vector
``n`` is ``e(n) = sum_i h_i |n . R[:, i]| + rho``. For two convex sets and any
unit ``n``, the gap between their projections on ``n`` is a lower bound of
their signed distance: apart, the projections are at least that far apart;
overlapping, moving one by minus that along ``n`` separates the projections,
hence the sets, so the penetration depth is at most that. Hence

- a primitive against a piece's face plane ``n . x + o = 0`` (outward unit
  ``n``, the piece inside ``n . x + o <= 0``): ``n . c + o - e(n)``, the
  largest over the piece's faces, at least the sphere bound's plane term;
- a box against a piece along each box axis ``a``: the gap between
  ``[a . c - e(a), a . c + e(a)]`` and the range of ``a . v`` over the
  points ``v`` whose convex hull the piece is;
- two primitives of different fingers: ``|n . (c_a - c_b)| - e_a(n) - e_b(n)``
  for ``n`` each box axis of either.

Each is combined with the bounding-sphere bound (``|c_a - c_b| - r_a - r_b``,
the NumPy path's, the same arithmetic) by the larger of the two. They decide
only which pairs are measured, never a distance reported (see the checker).
Importing this module imports numba; the cache is that of
:mod:`handgrasp._fc3_jit`.
"""

from __future__ import annotations

import math

import numpy as np

from handgrasp._fc3_jit import _jit


@_jit
def _extent(
    frames: np.ndarray, half: np.ndarray, rho: np.ndarray, g: int, nx: float, ny: float, nz: float
) -> float:
    """Half-width of primitive ``g`` along the unit vector ``n``: ``sum_i h_i |n . R_i| + rho``."""
    e = rho[g]
    for i in range(3):
        h = half[g, i]
        if h > 0.0:
            e += h * abs(nx * frames[g, 0, i] + ny * frames[g, 1, i] + nz * frames[g, 2, i])
    return e


@_jit
def object_bounds(
    frames: np.ndarray,
    half: np.ndarray,
    rho: np.ndarray,
    pair_radii: np.ndarray,
    piece_centres: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    counts: np.ndarray,
    vertices: np.ndarray,
    sizes: np.ndarray,
    use: np.ndarray,
    margin: float,
    cut: float,
    bound: np.ndarray,
) -> None:
    """Lower bounds of the hand-object pairs within ``margin`` by their spheres; fills ``bound``.

    ``frames`` (g, 4, 4) are the hand primitives' world placements, ``half``
    (g, 3) and ``rho`` (g,) their shapes (module docstring), ``pair_radii``
    (g, k) minus the two bounding radii of each pair, ``piece_centres`` (k, 3)
    the pieces' sphere centres, ``normals`` (k, f, 3) and ``offsets`` (k, f)
    their hull planes (the first ``counts[j]`` of piece ``j``), ``vertices``
    (k, v, 3) the points whose hull each piece is (the first ``sizes[j]``),
    ``use`` (g,) the primitives to bound.

    ``bound[g, j]`` is infinite where ``g`` is not used or the sphere bound
    (computed as the NumPy path computes it) is not below ``margin``; else the
    largest of the sphere bound, the plane bounds and, for a box, the gaps
    between its and the piece's projections on its three axes, except that
    once a bound reaches ``cut`` the others are not computed (the pair is then
    at least ``cut`` away, which is all a caller asks of it).
    """
    n_geoms, n_pieces = pair_radii.shape
    for g in range(n_geoms):
        for j in range(n_pieces):
            bound[g, j] = math.inf
        if not use[g]:
            continue
        cx, cy, cz = frames[g, 0, 3], frames[g, 1, 3], frames[g, 2, 3]
        box = half[g, 0] > 0.0 or half[g, 1] > 0.0 or half[g, 2] > 0.0
        for j in range(n_pieces):
            dx = cx - piece_centres[j, 0]
            dy = cy - piece_centres[j, 1]
            dz = cz - piece_centres[j, 2]
            sphere = pair_radii[g, j] + math.sqrt(dx * dx + dy * dy + dz * dz)
            if not sphere < margin:
                continue
            best = sphere
            for f in range(counts[j]):
                if best >= cut:
                    break
                nx, ny, nz = normals[j, f, 0], normals[j, f, 1], normals[j, f, 2]
                b = nx * cx + ny * cy + nz * cz + offsets[j, f]
                if b <= best:
                    continue  # the face's bound is at most this (the extent is not negative)
                b -= _extent(frames, half, rho, g, nx, ny, nz)
                if b > best:
                    best = b
            if box:
                for i in range(3):
                    if best >= cut:
                        break
                    ax, ay, az = frames[g, 0, i], frames[g, 1, i], frames[g, 2, i]
                    low = math.inf
                    high = -math.inf
                    for v in range(sizes[j]):
                        t = ax * vertices[j, v, 0] + ay * vertices[j, v, 1] + az * vertices[j, v, 2]
                        low = min(low, t)
                        high = max(high, t)
                    centre = ax * cx + ay * cy + az * cz
                    extent = half[g, i] + rho[g]
                    gap = max(low - (centre + extent), (centre - extent) - high)
                    if gap > best:
                        best = gap
            bound[g, j] = best


@_jit
def finger_bounds(
    frames: np.ndarray,
    half: np.ndarray,
    rho: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    pair_radii: np.ndarray,
    margin: float,
    bound: np.ndarray,
) -> None:
    """Lower bounds of the finger-finger pairs (``first[i]``, ``second[i]``); fills ``bound``.

    Where the sphere bound ``pair_radii[i] + |c_a - c_b|`` (computed as the
    NumPy path computes it) is below ``margin``, the larger of it and the
    projection gaps on the box axes of either primitive (module docstring);
    infinity elsewhere.
    """
    for i in range(first.shape[0]):
        a, b = first[i], second[i]
        dx = frames[a, 0, 3] - frames[b, 0, 3]
        dy = frames[a, 1, 3] - frames[b, 1, 3]
        dz = frames[a, 2, 3] - frames[b, 2, 3]
        best = pair_radii[i] + math.sqrt(dx * dx + dy * dy + dz * dz)
        if best < margin:
            for owner in (a, b):
                for axis in range(3):
                    if not half[owner, axis] > 0.0:
                        continue  # a sphere's or shapeless axis: the sphere bound covers it
                    nx = frames[owner, 0, axis]
                    ny = frames[owner, 1, axis]
                    nz = frames[owner, 2, axis]
                    gap = abs(nx * dx + ny * dy + nz * dz)
                    gap -= _extent(frames, half, rho, a, nx, ny, nz)
                    gap -= _extent(frames, half, rho, b, nx, ny, nz)
                    if gap > best:
                        best = gap
            bound[i] = best
        else:
            bound[i] = math.inf


@_jit
def first_pieces(
    bound: np.ndarray, pairs: np.ndarray, have: np.ndarray, cut: float, first: np.ndarray
) -> np.ndarray:
    """Per primitive its piece of least bound (the lowest index among equal), or -1 when
    that bound is not below ``cut``; fills ``first`` (g,). Returns the collision-pair ids
    ``pairs[g, first[g]]`` of those pieces not yet measured (``have`` false)."""
    n_geoms, n_pieces = bound.shape
    todo = np.empty(n_geoms, dtype=np.int64)
    count = 0
    for g in range(n_geoms):
        best = 0
        for j in range(1, n_pieces):
            if bound[g, j] < bound[g, best]:
                best = j
        if bound[g, best] < cut:
            first[g] = best
            pair = pairs[g, best]
            if not have[pair]:
                todo[count] = pair
                count += 1
        else:
            first[g] = -1
    return todo[:count]


@_jit
def _limit(exact: np.ndarray, pairs: np.ndarray, g: int, j: int, margin: float) -> float:
    """``min(margin, exact of the first piece)`` as NumPy's ``minimum`` gives it."""
    e = exact[pairs[g, j]]
    if math.isnan(e):
        return e
    return e if e < margin else margin


@_jit
def other_pieces(
    bound: np.ndarray,
    pairs: np.ndarray,
    first: np.ndarray,
    exact: np.ndarray,
    have: np.ndarray,
    margin: float,
    slack: float,
) -> np.ndarray:
    """The pieces besides ``first[g]`` whose bound is below ``min(margin, its distance)``
    plus ``slack`` (``exact`` per collision pair, the first pieces measured): their
    collision-pair ids not yet measured."""
    n_geoms, n_pieces = bound.shape
    todo = np.empty(n_geoms * n_pieces, dtype=np.int64)
    count = 0
    for g in range(n_geoms):
        f = first[g]
        if f < 0:
            continue
        lim = _limit(exact, pairs, g, f, margin) + slack
        for j in range(n_pieces):
            if j != f and bound[g, j] < lim:
                pair = pairs[g, j]
                if not have[pair]:
                    todo[count] = pair
                    count += 1
    return todo[:count]


@_jit
def nearest_pieces(
    bound: np.ndarray,
    pairs: np.ndarray,
    first: np.ndarray,
    exact: np.ndarray,
    margin: float,
    slack: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per primitive with a first piece, the least distance among the pieces measured for it
    (the first and :func:`other_pieces`' ones; the lowest index among equal, a NaN first as
    ``numpy.argmin`` takes it) when below ``margin``: (geometry ids, collision-pair ids)."""
    n_geoms, n_pieces = bound.shape
    geoms = np.empty(n_geoms, dtype=np.int64)
    kept = np.empty(n_geoms, dtype=np.int64)
    count = 0
    for g in range(n_geoms):
        f = first[g]
        if f < 0:
            continue
        lim = _limit(exact, pairs, g, f, margin) + slack
        best = -1
        best_e = math.inf
        for j in range(n_pieces):
            if j != f and not bound[g, j] < lim:
                continue
            e = exact[pairs[g, j]]
            if math.isnan(e):
                best, best_e = j, e
                break
            if best < 0 or e < best_e:
                best, best_e = j, e
        if best_e < margin:
            geoms[count] = g
            kept[count] = pairs[g, best]
            count += 1
    return geoms[:count], kept[:count]
