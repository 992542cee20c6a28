"""Closed-form set polygons against the exact membership oracles (Monte Carlo)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely

from handgrasp import objects
from handgrasp import region_sets as rs
from handgrasp import regions as reg
from handgrasp.initial import find_initial_grasps
from handgrasp.polyhedron import expand_ranges

MU = 0.36


def _construction_tables():
    """Set tables of real constructions (built-ins, two initial grasps each)."""
    out = []
    real_setup = reg._set_table
    for name in ("box", "pentakis60", "l_block", "frame", "frustum14"):
        poly = objects.get(name)
        for g in find_initial_grasps(
            poly, MU, np.random.default_rng(3), count=2, check_regions=False
        ):
            captured = []

            def spy(*args, captured=captured):
                table, certs, inside = real_setup(*args)
                captured.append(table)
                return table, certs, inside

            reg._set_table = spy
            try:
                reg.contact_regions(poly, g, MU)
            finally:
                reg._set_table = real_setup
            out.append((name, poly, captured[0]))
    return out


TABLES = _construction_tables()


def test_polygons_lie_inside_their_sets_and_cover_them():
    """Points inside each closed-form polygon are inside the set (oracle); the
    polygon's area matches the set's area in the padded face box, estimated with
    the oracle on uniform samples, up to sampling error and the boundary band."""
    rng = np.random.default_rng(0)
    checked = 0
    for name, poly, table in TABLES:
        fa = poly.face_arrays
        tol = reg.DEFAULT_TOLERANCE * poly.size
        rows = np.flatnonzero(table.kind != rs.CHAIN)
        rows = rows[rng.permutation(len(rows))[:120]]
        polys = rs.inner_polygons(table, fa, rows, tol)
        for r, pg in zip(rows, polys, strict=True):
            f = table.face[r]
            lo, hi = fa.bounds[f, :2] - 2 * tol, fa.bounds[f, 2:] + 2 * tol
            uv = lo + rng.random((4000, 2)) * (hi - lo)
            member = table.member(np.full(len(uv), r), fa.from_plane(np.full(len(uv), f), uv))
            inside_poly = shapely.contains_xy(pg, uv[:, 0], uv[:, 1])
            # Sound: nothing inside the polygon is outside the set.
            assert not np.any(inside_poly & ~member), (name, r, int(table.kind[r]))
            box_area = float(np.prod(hi - lo))
            set_area = member.mean() * box_area
            sigma = np.sqrt(max(member.mean() * (1 - member.mean()), 1e-4) / len(uv)) * box_area
            band = 2.0 * tol * (pg.length if not pg.is_empty else 0.0)
            assert pg.area <= set_area + 4 * sigma + 1e-12, (name, r)
            assert pg.area >= set_area - 4 * sigma - band - 1e-12, (name, r, int(table.kind[r]))
            checked += 1
    assert checked >= 500


def test_closed_form_vertices_are_accepted_by_the_oracle():
    """A derivation error would make the oracle reject many proposed vertices."""
    for name, poly, table in TABLES:
        fa = poly.face_arrays
        rows = np.flatnonzero(table.kind != rs.CHAIN)
        polys = rs.inner_polygons(table, fa, rows, reg.DEFAULT_TOLERANCE * poly.size)
        n_vertices = sum(len(p.exterior.coords) - 1 for p in polys if not p.is_empty)
        assert n_vertices > 100, name


@pytest.mark.parametrize("kind", [rs.CONE, rs.RAY, rs.LINE])
def test_classification_agrees_with_the_oracle_at_face_vertices(kind):
    """FULL means every face vertex is inside; OUT means no sampled face point is."""
    rng = np.random.default_rng(1)
    for _name, poly, table in TABLES:
        fa = poly.face_arrays
        rows = np.flatnonzero(table.kind == kind)
        if not len(rows):
            continue
        status = rs.classify(table, fa, rows)
        for r, st in zip(rows[:200], status[:200], strict=True):
            f = table.face[r]
            ring = fa.ring_points[fa.ring_start[f] : fa.ring_start[f + 1]]
            in_ring = table.member(np.full(len(ring), r), ring)
            if st == rs.FULL:
                assert in_ring.all()
            elif st == rs.OUT:
                b = fa.bounds[f]
                uv = b[:2] + rng.random((800, 2)) * (b[2:] - b[:2])
                uv = uv[shapely.contains_xy(fa.polygons[f], uv[:, 0], uv[:, 1])]
                pts = fa.from_plane(np.full(len(uv), f), uv)
                assert not table.member(np.full(len(uv), r), pts).any()


def test_cone_bound_misses_the_ball_and_is_the_angle_test():
    """Where the bound says the cone misses the ball, no sampled point of the ball is in
    the cone; and it is the angle test ``angle - asin(rho) >= alpha`` wherever the two
    sides differ by more than rounding."""
    from handgrasp.cones import point_in_cone

    rng = np.random.default_rng(17)
    n = 4000
    apex = rng.normal(size=(n, 3))
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    centre = apex + rng.normal(size=(n, 3)) * rng.uniform(0.1, 3.0, (n, 1))
    radius = rng.uniform(0.0, 1.5, n)
    alpha = math.atan(MU)
    miss = rs._cone_misses_disk(apex, axis, centre, radius, alpha)
    w = centre - apex
    dist = np.linalg.norm(w, axis=1)
    ang = np.arccos(np.clip(np.sum(w * axis, axis=1) / dist, -1.0, 1.0))
    rho = radius / dist
    spread = np.where(rho < 1.0, np.arcsin(np.minimum(rho, 1.0)), np.pi)
    margin = ang - spread - alpha
    clear = np.abs(margin) > 1e-9
    np.testing.assert_array_equal(miss[clear], margin[clear] >= 0.0)
    assert 0.2 < miss.mean() < 0.8
    for i in np.flatnonzero(miss)[:300]:
        d = rng.normal(size=(300, 3))
        d *= (radius[i] * rng.random(300) ** (1 / 3) / np.linalg.norm(d, axis=1))[:, None]
        assert not point_in_cone(centre[i] + d, apex[i], axis[i], alpha).any()


def test_compiled_classification_equals_the_numpy_path(monkeypatch):
    """classify_rows gives the NumPy bounds' and oracle's status on every exact row
    (all three statuses occur), on triangle meshes (one vertex count: sums in ring
    order) and on faces of several counts (einsum's order), in batches and whole."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    rng = np.random.default_rng(13)
    seen = np.zeros(3, dtype=int)
    counts = set()
    for _name, poly, table in TABLES:
        fa = poly.face_arrays
        rows = np.flatnonzero(table.kind != rs.CHAIN)
        rows = np.concatenate([rows, rng.permutation(rows)[: len(rows) // 2]])
        fast = rs.classify(table, fa, rows)
        with monkeypatch.context() as m:
            m.setattr(rs, "_chain_kernel", lambda: None)
            slow = rs.classify(table, fa, rows)
        np.testing.assert_array_equal(fast, slow)
        seen += np.bincount(slow, minlength=3)
        counts.add(len(set(fa.ring_counts[table.face[rows]].tolist())) > 1)
    assert (seen > 20).all(), seen
    assert counts == {True, False}  # both orders of the polyhedral bound's sums


def test_holds_faces_is_the_vertex_oracle():
    """holds_faces (every outer-ring vertex of the face in the set) agrees with the
    member test of each vertex, for chain and exact rows, both answers occurring."""
    kernel = rs._chain_kernel()
    if kernel is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    rng = np.random.default_rng(17)
    counts = np.zeros(2, dtype=int)
    for _name, poly, table in TABLES:
        fa = poly.face_arrays
        rows = rng.permutation(table.n)[:400]
        faces = table.face[rows]
        got = kernel.holds_faces(
            table.kind, table.apex, table.axis, table.other, table.sense, table.chain,
            table.chain_of, rows, faces, fa.ring_start, fa.ring_points, math.cos(table.alpha),
        )  # fmt: skip
        vrow, vidx = fa.ring_rows(faces)
        inside = table.member(rows[vrow], fa.ring_points[vidx])
        want = np.bincount(vrow[~inside], minlength=len(rows)) == 0
        np.testing.assert_array_equal(got, want)
        counts += np.bincount(want.astype(int), minlength=2)
    assert (counts > 20).all(), counts


def test_compiled_chain_membership_equals_the_numpy_path():
    """The numba chain oracle gives the NumPy oracle's answer on every tested point."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    rng = np.random.default_rng(7)
    checked = inside = 0
    for _name, poly, table in TABLES:
        if not len(table.chain):
            continue
        fa = poly.face_arrays
        rows = np.flatnonzero(table.kind == rs.CHAIN)
        rows = rows[rng.integers(0, len(rows), 3000)]
        f = table.face[rows]
        lo, hi = fa.bounds[f, :2], fa.bounds[f, 2:]
        uv = lo + rng.random((len(rows), 2)) * (hi - lo)
        x = fa.from_plane(f, uv)
        cos2 = float(np.cos(table.alpha) ** 2)
        chain_rows = table.chain_of[rows]
        fast = rs.chain_member(x, table.chain, cos2, chain_rows, jit=True)
        slow = rs.chain_member(x, table.chain, cos2, chain_rows, jit=False)
        np.testing.assert_array_equal(fast, slow)
        checked += len(rows)
        inside += int(slow.sum())
    # Both answers occur often enough to make the comparison mean something.
    assert checked >= 9000 and 0.02 * checked < inside < 0.98 * checked, (checked, inside)


def test_compiled_set_membership_equals_the_numpy_path(monkeypatch):
    """The compiled oracle of every kind gives the NumPy oracle's answer, both on
    uniform points of the padded face boxes and on points next to the set
    boundaries (polygon vertices moved a relative 1e-9 off), where rounding matters."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    rng = np.random.default_rng(11)
    counts = np.zeros((4, 2), dtype=int)  # (kind, inside)
    for _name, poly, table in TABLES:
        fa = poly.face_arrays
        tol = reg.DEFAULT_TOLERANCE * poly.size
        rows = rng.integers(0, table.n, 4000)
        f = table.face[rows]
        lo, hi = fa.bounds[f, :2] - 2 * tol, fa.bounds[f, 2:] + 2 * tol
        uv = lo + rng.random((len(rows), 2)) * (hi - lo)
        exact = np.flatnonzero(table.kind != rs.CHAIN)[:300]
        polys = rs.inner_polygons(table, fa, exact, tol)
        xy, ring = shapely.get_coordinates(shapely.get_exterior_ring(polys), return_index=True)
        near = xy * (1.0 + 1e-9 * rng.standard_normal(xy.shape))
        rows = np.r_[rows, exact[ring]]
        uv = np.vstack([uv, near])
        x = fa.from_plane(table.face[rows], uv)
        monkeypatch.delenv("HANDGRASP_JIT", raising=False)
        fast = table.member(rows, x)
        monkeypatch.setenv("HANDGRASP_JIT", "0")
        slow = table.member(rows, x)
        np.testing.assert_array_equal(fast, slow)
        np.add.at(counts, (table.kind[rows], slow.astype(int)), 1)
    # Every kind is compared with both answers.
    assert (counts >= 100).all(), counts


def _chain_polygon_cases(rng):
    """(poly, table, rows, interior points, box lo, box hi, tol) of chain sets of
    real constructions: the first of 200 random face samples each holds."""
    for _name, poly, table in TABLES:
        fa = poly.face_arrays
        tol = reg.DEFAULT_TOLERANCE * poly.size
        rows = np.flatnonzero(table.kind == rs.CHAIN)
        if not len(rows):
            continue
        # An interior point of each chain set: the first of 200 face samples it holds.
        rows = rows[rng.permutation(len(rows))[:150]]
        f = np.repeat(table.face[rows], 200)
        uv = fa.bounds[f, :2] + rng.random((len(f), 2)) * (fa.bounds[f, 2:] - fa.bounds[f, :2])
        ins = table.member(np.repeat(rows, 200), fa.from_plane(f, uv)).reshape(-1, 200)
        has = ins.any(axis=1)
        centre = uv.reshape(-1, 200, 2)[np.flatnonzero(has), np.argmax(ins[has], axis=1)]
        rows = rows[has]
        pad = 2.0 * tol
        lo, hi = fa.bounds[table.face[rows], :2] - pad, fa.bounds[table.face[rows], 2:] + pad
        yield poly, table, rows, centre, lo, hi, tol


def _by_row(r, uv):
    """Points grouped by row, each row's in its order."""
    o = np.argsort(r, kind="stable")
    return r[o], uv[o]


def test_compiled_chain_rays_equal_the_numpy_search(monkeypatch):
    """The compiled ray search of the chain polygons finds the NumPy search's points
    (up to the rounding of the two membership oracles), each row's in its order."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    compared = 0
    for poly, table, rows, centre, lo, hi, tol in _chain_polygon_cases(np.random.default_rng(5)):
        fa = poly.face_arrays
        monkeypatch.delenv("HANDGRASP_JIT", raising=False)
        fr, fuv = _by_row(*rs._oracle_polygon_points(table, rows, centre, lo, hi, fa, tol))
        monkeypatch.setenv("HANDGRASP_JIT", "0")
        sr, suv = _by_row(*rs._oracle_polygon_points(table, rows, centre, lo, hi, fa, tol))
        np.testing.assert_array_equal(fr, sr)
        np.testing.assert_allclose(fuv, suv, rtol=0, atol=1e-12 * poly.size)
        compared += len(rows)
    assert compared >= 100, compared


def _per_ray_radius(kernel, table, fa, rows, centre, lo, hi, tol):
    """The ray reach of ``_oracle_polygon_points`` by the per-ray kernel ``chain_radii``."""
    crows, faces = table.chain_of[rows], table.face[rows]
    cos2 = math.cos(table.alpha) ** 2

    def radius(sel, ang):
        return kernel.chain_radii(
            table.chain, crows[sel], fa.origins, fa.axes, faces[sel], centre[sel],
            np.ascontiguousarray(ang), lo[sel], hi[sel], cos2, tol, rs._SPLIT, rs._SEARCH_ROUNDS,
        )  # fmt: skip

    return radius


def test_compiled_chain_polygons_are_the_per_ray_kernels_refined_by_numpy():
    """The compiled rays-and-refinement of the chain polygons gives, bit for bit and
    each row in its order, what the per-ray kernel (``chain_radii``) refined by the
    NumPy rounds (``_refine_rays``) gives."""
    kernel = rs._chain_kernel()
    if kernel is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    compared = refined = 0
    for poly, table, rows, centre, lo, hi, tol in _chain_polygon_cases(np.random.default_rng(6)):
        fa = poly.face_arrays
        got_r, got_uv = _by_row(*rs._oracle_polygon_points(table, rows, centre, lo, hi, fa, tol))
        radius = _per_ray_radius(kernel, table, fa, rows, centre, lo, hi, tol)
        width = (hi - lo).max(axis=1)
        n_rays = np.clip(np.ceil(width / (2.0 * tol)), 6, rs._RAYS).astype(int)
        r0 = np.repeat(np.arange(len(rows)), n_rays)
        k = np.arange(len(r0)) - np.repeat(np.cumsum(n_rays) - n_rays, n_rays)
        ang = 2.0 * np.pi * k / n_rays[r0]
        r, a, rad = rs._refine_rays(r0, ang, radius(r0, ang), centre, tol, radius)
        uv = centre[r] + rad[:, None] * np.column_stack([np.cos(a), np.sin(a)])
        want_r, want_uv = _by_row(r, uv)
        np.testing.assert_array_equal(got_r, want_r)
        assert got_uv.tobytes() == want_uv.tobytes()
        compared += len(rows)
        refined += len(r) - len(r0)
    assert compared >= 100 and refined > 0, (compared, refined)


def _holed_geometries(rng: np.random.Generator, count: int) -> list:
    """``count`` random disks with a hole each; every second one also owns a box
    (a multipolygon)."""
    geoms = []
    for k in range(count):
        c = rng.random(2) * 10
        outer = shapely.Point(c).buffer(1.0 + rng.random(), quad_segs=int(rng.integers(1, 9)))
        hole = shapely.Point(c + 0.3 * rng.standard_normal(2)).buffer(0.4)
        other = shapely.box(*(c + 3.0), *(c + 3.5 + rng.random(2)))
        holed = outer.difference(hole)
        geoms.append(shapely.union(holed, other) if k % 2 else holed)
    return geoms


def _points_in(geoms, owner, xy):
    """The compiled even-odd test of ``xy[i]`` against ``geoms[owner[i]]`` (the rings
    ``ring_arrays`` reads, ``points_in_rings``), as the selection runs it."""
    coords, ring_start, geom_ring = rs.ring_arrays(geoms)
    return rs._chain_kernel().points_in_rings(
        coords, ring_start, geom_ring, owner.astype(np.int64), np.ascontiguousarray(xy)
    )


def _hulls(kernel, xy, start):
    """The monotone-chain hull (``_hull_into``) of each run ``xy[start[k]:start[k + 1]]``:
    (vertices, starts)."""
    out = np.empty((2 * len(xy) + 1, 2))
    ends = [0]
    for a, b in zip(start[:-1].tolist(), start[1:].tolist(), strict=True):
        ends.append(ends[-1] + kernel._hull_into(xy, a, b, out, ends[-1]))
    return out[: ends[-1]].copy(), np.array(ends, dtype=np.int64)


def test_compiled_point_in_geometry_equals_geos(monkeypatch):
    """The compiled even-odd test agrees with GEOS's contains_xy on polygons with
    holes and on multipolygons, for points off their boundaries."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the GEOS path exists")
    rng = np.random.default_rng(9)
    geoms = _holed_geometries(rng, 60)
    geoms.append(shapely.Polygon())
    geoms = np.array(geoms, dtype=object)
    owner = rng.integers(0, len(geoms), 20000)
    lo, hi = shapely.bounds(geoms[owner])[:, :2], shapely.bounds(geoms[owner])[:, 2:]
    xy = np.where(np.isnan(lo), 0.0, lo) + rng.random((len(owner), 2)) * np.where(
        np.isnan(hi), 1.0, hi - lo + 1e-3
    )
    far = shapely.distance(shapely.get_exterior_ring(geoms[owner]), shapely.points(xy)) > 1e-9
    far &= shapely.distance(shapely.boundary(geoms[owner]), shapely.points(xy)) > 1e-9
    monkeypatch.delenv("HANDGRASP_JIT", raising=False)
    fast = _points_in(geoms, owner, xy)
    want = shapely.contains_xy(geoms[owner], xy[:, 0], xy[:, 1])
    np.testing.assert_array_equal(fast[far], want[far])
    kinds = shapely.get_type_id(geoms[owner[want]])
    # Points inside and outside, in polygons with holes and in multipolygons.
    assert 0.1 < want.mean() < 0.9 and {3, 6} <= set(kinds.tolist())
    assert (shapely.get_num_interior_rings(shapely.get_parts(geoms)) > 0).sum() > 20


def test_compiled_distances_equal_geos(monkeypatch):
    """The compiled point-to-geometry distance is GEOS's (0 inside) up to rounding,
    on polygons with holes, multipolygons and the face polygons of the built-ins;
    the NumPy path is GEOS's itself."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the GEOS path exists")
    rng = np.random.default_rng(11)
    geoms = _holed_geometries(rng, 40)
    for name in ("frame", "l_block", "pentakis60"):
        geoms.extend(objects.get(name).face_arrays.polygons)
    geoms = np.array(geoms, dtype=object)
    owner = rng.integers(0, len(geoms), 20000)
    lo, hi = shapely.bounds(geoms[owner])[:, :2], shapely.bounds(geoms[owner])[:, 2:]
    span = hi - lo
    xy = lo - 0.5 * span + rng.random((len(owner), 2)) * 2.0 * span
    want = shapely.distance(geoms[owner], shapely.points(xy))
    monkeypatch.delenv("HANDGRASP_JIT", raising=False)
    got = rs.distances(geoms, owner, xy)
    scale = np.abs(span).max(axis=1)
    assert np.all(np.abs(got - want) <= 1e-12 * scale)
    monkeypatch.setenv("HANDGRASP_JIT", "0")
    np.testing.assert_array_equal(rs.distances(geoms, owner, xy), want)
    # Points inside and outside, in geometries with holes and in multipolygons.
    assert 0.1 < (want == 0).mean() < 0.9
    kinds = shapely.get_type_id(geoms[owner[want == 0]])
    assert {3, 6} <= set(kinds.tolist())


def test_compiled_half_plane_vertices_equal_the_numpy_path(monkeypatch):
    """The compiled polygon vertices of the RAY and LINE sets' half-planes are the
    NumPy path's, in the same order."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    compared = 0
    for _name, poly, table in TABLES:
        fa = poly.face_arrays
        tol = reg.DEFAULT_TOLERANCE * poly.size
        rows = np.flatnonzero((table.kind == rs.RAY) | (table.kind == rs.LINE))
        normals, active = rs.half_planes(table, rows)
        f = table.face[rows]
        lines = rs.half_plane_lines(table, fa, rows, normals)
        lo, hi = fa.bounds[f, :2] - 2 * tol, fa.bounds[f, 2:] + 2 * tol
        monkeypatch.delenv("HANDGRASP_JIT", raising=False)
        fr, fuv = rs._half_plane_points(lines, active, lo, hi)
        monkeypatch.setenv("HANDGRASP_JIT", "0")
        sr, suv = rs._half_plane_points(lines, active, lo, hi)
        np.testing.assert_array_equal(fr, sr)
        np.testing.assert_array_equal(fuv, suv)
        compared += len(sr)
    assert compared > 1000, compared


def test_fused_flat_set_points_are_the_numpy_lines_and_points(monkeypatch):
    """flat_set_points (lines in the face frame and their vertices in one pass) gives
    the NumPy path's points, in its order and bit for bit: the lines from _dot3, the
    RAY rows without planes dropped, then _half_plane_points."""
    kernel = rs._chain_kernel()
    if kernel is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    compared = 0
    for _name, poly, table in TABLES:
        fa = poly.face_arrays
        tol = reg.DEFAULT_TOLERANCE * poly.size
        rows = np.flatnonzero((table.kind == rs.RAY) | (table.kind == rs.LINE))
        normals, active = rs.half_planes(table, rows)
        f = table.face[rows]
        lo, hi = fa.bounds[f, :2] - 2 * tol, fa.bounds[f, 2:] + 2 * tol
        lines = rs.half_plane_lines(table, fa, rows, normals)
        has = ~((table.kind[rows] == rs.RAY) & ~active.any(axis=1))
        monkeypatch.setenv("HANDGRASP_JIT", "0")
        sr, suv = rs._half_plane_points(lines[has], active[has], lo[has], hi[has])
        monkeypatch.delenv("HANDGRASP_JIT")
        fr, fuv = kernel.flat_set_points(
            table.kind, table.apex, rows, f, normals, active, np.arange(len(rows)),
            fa.origins, fa.axes, lo, hi,
        )  # fmt: skip
        np.testing.assert_array_equal(fr, np.flatnonzero(has)[sr])
        assert fuv.tobytes() == suv.tobytes()
        compared += len(sr)
    assert compared > 1000, compared


def _conic_rows(table, fa, tol):
    """The arguments of ``rs._conic_points`` for the CONE and RAY rows of a table."""
    rows = np.flatnonzero((table.kind == rs.CONE) | (table.kind == rs.RAY))
    f = table.face[rows]
    sense = np.where(table.kind[rows] == rs.RAY, table.sense[rows], 1.0)
    axis = table.axis[rows] * sense[:, None]
    lo, hi = fa.bounds[f, :2] - 2 * tol, fa.bounds[f, 2:] + 2 * tol
    return (
        table.apex[rows], axis, fa.origins[f], fa.axes[f], fa.normals[f], fa.offsets[f],
        lo, hi, table.alpha, tol,
    )  # fmt: skip


@pytest.mark.parametrize("rounds", [None, 1, 2])
def test_compiled_conic_points_equal_the_numpy_path(monkeypatch, rounds):
    """The compiled conic boundary points are the NumPy path's bit for bit, each
    row's in the same order (the compiled refinement groups the rows; the
    polygons depend on each row's points and their order only, through the
    row's mean): so the regions built from them are the same polygons. With one
    or two rounds the last round's points are still unsorted at the end of rows."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    if rounds is not None:
        monkeypatch.setattr(rs, "_REFINE_ROUNDS", rounds)
    compared = 0
    for _name, poly, table in TABLES:
        args = _conic_rows(table, poly.face_arrays, reg.DEFAULT_TOLERANCE * poly.size)
        monkeypatch.delenv("HANDGRASP_JIT", raising=False)
        fr, fuv = rs._conic_points(*args)
        monkeypatch.setenv("HANDGRASP_JIT", "0")
        sr, suv = rs._conic_points(*args)
        fo, so = np.argsort(fr, kind="stable"), np.argsort(sr, kind="stable")
        np.testing.assert_array_equal(fr[fo], sr[so])
        assert fuv[fo].tobytes() == suv[so].tobytes()
        compared += len(sr)
    assert compared > 1000, compared


def test_compiled_conic_samples_of_parallel_generators_are_rejected():
    """Where a generator is parallel to the plane (n . g = 0) the compiled sample has
    NumPy's IEEE values (inf or NaN) and is rejected, as the NumPy path rejects it."""
    kernel = rs._chain_kernel()
    if kernel is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    rng = np.random.default_rng(7)
    m = 6
    nk, nb1, nb2 = rng.normal(size=(3, m))
    nk[:3] = nb1[:3] = nb2[:3] = 0.0  # n . g = 0 for every angle
    h = rng.normal(size=m)
    h[0] = 0.0  # 0 / 0: NaN
    k2, b12, b22, a2 = rng.normal(size=(4, m, 2))
    lo, hi = np.full((m, 2), -50.0), np.full((m, 2), 50.0)
    r = np.repeat(np.arange(m), 5)
    th = rng.uniform(0.0, 2.0 * np.pi, len(r))
    ca, sa = np.cos(0.3), np.sin(0.3)
    got = [
        kernel._conic_at1(j, t, ca, sa, nk, nb1, nb2, h, k2, b12, b22, a2, lo, hi)
        for j, t in zip(r.tolist(), th.tolist(), strict=True)
    ]
    uv = np.array([(u, v) for u, v, _ in got])
    ok = np.array([k for _, _, k in got])
    c, s = np.cos(th), np.sin(th)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = h[r] / (ca * nk[r] + sa * (c * nb1[r] + s * nb2[r]))
        ref = a2[r] + t[:, None] * (ca * k2[r] + sa * (c[:, None] * b12[r] + s[:, None] * b22[r]))
    ref_ok = (t > 0) & np.isfinite(t) & np.all((ref >= lo[r]) & (ref <= hi[r]), axis=1)
    np.testing.assert_array_equal(uv, ref)  # NaN where NaN
    np.testing.assert_array_equal(ok, ref_ok)
    assert not ok[r < 3].any() and ok[r >= 3].any()


def test_compiled_convex_clipping_equals_geos():
    """The Sutherland-Hodgman kernel gives GEOS's intersection, degenerate cases included."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the GEOS path exists")
    rng = np.random.default_rng(11)
    n = 400

    def hulls(k: int, spread: float) -> np.ndarray:
        pts = rng.random((k, 6, 2)) * spread + rng.random((k, 1, 2)) * (1.0 - spread)
        return shapely.convex_hull(shapely.multipoints(pts))

    subjects = hulls(n, 0.6)
    clips = np.full((n, 3), None, dtype=object)
    for j in range(3):
        use = rng.random(n) < 0.7
        clips[use, j] = hulls(int(use.sum()), 0.5)
    # Degenerate rows: the clip is the subject itself, shares one edge, or is far away.
    box = shapely.box(0.0, 0.0, 1.0, 1.0)
    subjects[:3] = box
    clips[:3] = None
    clips[0, 0] = box
    clips[1, 0] = shapely.box(1.0, 0.0, 2.0, 1.0)
    clips[2, 0] = shapely.box(5.0, 5.0, 6.0, 6.0)
    convex = np.ones(n, dtype=bool)
    fast = rs.clip_by_convex(subjects, clips, convex, jit=True)
    slow = rs.clip_by_convex(subjects, clips, convex, jit=False)
    # The same sets: equal areas and boundaries within rounding of each other
    # (overlays of polygons equal to rounding are unreliable in GEOS itself).
    np.testing.assert_allclose(shapely.area(fast), shapely.area(slow), rtol=1e-9, atol=1e-15)
    both = ~shapely.is_empty(fast) & ~shapely.is_empty(slow)
    assert (shapely.hausdorff_distance(fast[both], slow[both]) <= 1e-9).all()
    assert shapely.equals(fast[0], box) and fast[1].is_empty and fast[2].is_empty
    # Every compiled result is a valid polygon or empty, with area exactly where GEOS has it.
    assert shapely.is_valid(fast).all()
    assert ((shapely.area(slow) > 1e-12) == ~shapely.is_empty(fast)).all()
    assert 0.2 * n < (~shapely.is_empty(fast)).sum() < 0.9 * n
    # Subjects given by their rings (a shuffled table, as the face polygons'):
    # the same results exactly.
    perm = rng.permutation(n)
    table = rs.exterior_rings(subjects[perm])
    ring_of = np.argsort(perm)
    given = rs.clip_by_convex(subjects, clips, convex, jit=True, subject_rings=(*table, ring_of))
    assert all(a.equals_exact(b, 0.0) for a, b in zip(given, fast, strict=True))
    # The scalar form used by the face decomposition: one convex pair at a time.
    met = 0
    for a, b in zip(subjects[3:100], clips[3:100, 0], strict=True):
        if b is None:
            continue
        got = rs.intersect_convex(a, b)
        want = a.intersection(b)
        if got is None:
            assert want.area <= 1e-12
        else:
            met += 1
            assert got.area == pytest.approx(want.area, rel=1e-9)
            assert got.hausdorff_distance(want) <= 1e-9
    assert met >= 10


def test_compiled_convex_hulls_equal_geos():
    """The monotone-chain kernel gives GEOS's hulls (same vertex count and area), with
    duplicate, collinear and single points among the inputs."""
    kernel = rs._chain_kernel()
    if kernel is None:
        pytest.skip("numba is not installed: only the GEOS path exists")
    rng = np.random.default_rng(4)
    xy_l, row_l = [], []
    for r in range(300):
        p = rng.random((int(rng.integers(1, 25)), 2))
        if r % 3 == 0:
            p = np.round(p * 4.0) / 4.0  # duplicates and points on hull edges
        if r % 11 == 0:
            p[:, 1] = 0.5  # all collinear: no polygon
        xy_l.append(p)
        row_l.append(np.full(len(p), r))
    xy, row = np.vstack(xy_l), np.concatenate(row_l)
    order = np.lexsort((xy[:, 0], xy[:, 1], row))
    xy, row = np.ascontiguousarray(xy[order]), row[order]
    hull_xy, start = _hulls(kernel, xy, np.searchsorted(row, np.arange(301)))
    want = shapely.convex_hull(shapely.multipoints(xy, indices=row))
    polygonal = shapely.get_type_id(want) == 3
    counts = np.diff(start)
    np.testing.assert_array_equal(counts >= 3, polygonal)
    assert 200 < polygonal.sum() < 300
    for r in np.flatnonzero(polygonal):
        # GEOS's vertices in GEOS's order (from the lowest point, clockwise).
        np.testing.assert_array_equal(
            hull_xy[start[r] : start[r + 1]], shapely.get_coordinates(want[r].exterior)[:-1]
        )


def test_compiled_half_planes_are_the_numpy_paths_bit_for_bit(monkeypatch):
    """The half-planes of the RAY and LINE rows (tangent planes, the generators' plane,
    which are active) compiled and in NumPy: the same bytes, on real tables and on
    rows with directions inside the double cone or of zero length (fixed seed)."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    rng = np.random.default_rng(31)
    compared = inactive = 0
    for _name, _poly, table in TABLES:
        rows = np.flatnonzero((table.kind == rs.RAY) | (table.kind == rs.LINE))
        t = table
        if len(rows) > 4:  # some directions along the axis (no planes) or of no length
            t = dataclasses.replace(table, other=table.other.copy(), planes=None)
            pick = rng.choice(rows, 4, replace=False)
            t.other[pick[:2]] = t.apex[pick[:2]] + 0.01 * t.axis[pick[:2]]
            t.other[pick[2]] = t.axis[pick[2]]
            t.other[pick[3]] = t.apex[pick[3]]
        monkeypatch.delenv("HANDGRASP_JIT", raising=False)
        fast = rs._half_planes(t, rows)
        monkeypatch.setenv("HANDGRASP_JIT", "0")
        slow = rs._half_planes(t, rows)
        assert fast[0].tobytes() == slow[0].tobytes()
        np.testing.assert_array_equal(fast[1], slow[1])
        compared += len(rows)
        inactive += int((~slow[1][:, 0]).sum())
    assert compared > 500 and inactive > 5, (compared, inactive)


def test_compiled_ring_area_is_zero_where_shapely_finds_no_area():
    """The hull kernel's area test (_ring_area_sum) is zero exactly where shapely's
    polygon of the ring has no area, on random rings, rings with repeated and
    collinear vertices, and thin rings down to a few ulps wide; otherwise twice the
    area to rounding (fixed seed)."""
    kernel = rs._chain_kernel()
    if kernel is None:
        pytest.skip("numba is not installed: only the GEOS path exists")
    rng = np.random.default_rng(12)
    zero = 0
    for trial in range(3000):
        k = int(rng.integers(3, 9))
        xy = rng.normal(size=(k, 2)) * 10.0 ** rng.uniform(-6, 2)
        kind = trial % 4
        if kind == 1:  # all on one line, some points repeated
            t = rng.integers(0, 3, k).astype(float)
            xy = np.column_stack([1.0 + t * 0.1, 2.0 - t * 0.3])
        elif kind == 2:  # a few ulps off one line
            t = rng.uniform(0.0, 1.0, k)
            xy = np.column_stack([0.3 + t, 0.7 + 3.0 * t])
            xy[rng.integers(0, k), 1] += rng.integers(-3, 4) * np.spacing(1.0)
        elif kind == 3:  # repeated vertices
            xy[1] = xy[0]
        got = kernel._ring_area_sum(np.ascontiguousarray(xy), 0, k)
        area = shapely.area(shapely.Polygon(xy))
        assert (got != 0.0) == (area > 0.0), (trial, got, area)
        np.testing.assert_allclose(abs(got) / 2.0, area, rtol=1e-9, atol=1e-300)
        zero += got == 0.0
    assert zero > 300


def test_compiled_inner_hulls_are_the_numpy_steps():
    """The fused kernel of inner_polygons' last steps (pull towards each row's mean,
    the box corners of some rows, the oracle, the (y, x) sort, the hulls) gives, vertex
    for vertex, the NumPy steps followed by the hull kernel: real set tables, random
    points about their faces (rounded so that ties and duplicates occur), some rows with
    no point (fixed seed)."""
    kernel = rs._chain_kernel()
    if kernel is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    rng = np.random.default_rng(8)
    hulls = 0
    for _, poly, table in TABLES:
        fa = poly.face_arrays
        rows = np.flatnonzero(table.kind != rs.CHAIN)
        m = len(rows)
        faces = table.face[rows]
        prow = rng.integers(0, m, 32 * m)
        lo, hi = fa.bounds[faces[prow], :2], fa.bounds[faces[prow], 2:]
        uv = lo + np.round(rng.uniform(-0.2, 1.2, (len(prow), 2)) * 16.0) / 16.0 * (hi - lo)
        box_lo = fa.bounds[faces, :2] - 0.1 * (fa.bounds[faces, 2:] - fa.bounds[faces, :2])
        box_hi = fa.bounds[faces, 2:]
        corners = np.sort(rng.choice(m, m // 2, replace=False))
        got = kernel.inner_hulls(
            prow, uv, corners, box_lo, box_hi, m, 1.0 - rs._SHRINK, rows, faces, fa.origins,
            fa.axes, table.kind, table.apex, table.axis, table.other, table.sense,
            table.chain, table.chain_of, math.cos(table.alpha),
        )  # fmt: skip
        # The NumPy steps: the pulled points, then each corner row's four corners.
        counts = np.bincount(prow, minlength=m)
        sums = np.column_stack([np.bincount(prow, weights=uv[:, k], minlength=m) for k in range(2)])
        mean = sums / np.maximum(counts, 1)[:, None]
        corner_uv = np.stack(
            [box_lo[corners], np.column_stack([box_hi[corners, 0], box_lo[corners, 1]]),
             box_hi[corners], np.column_stack([box_lo[corners, 0], box_hi[corners, 1]])], axis=1,
        ).reshape(-1, 2)  # fmt: skip
        pts = np.vstack([mean[prow] + (1.0 - rs._SHRINK) * (uv - mean[prow]), corner_uv])
        all_rows = np.r_[prow, np.repeat(corners, 4)]
        keep = table.member(rows[all_rows], fa.from_plane(faces[all_rows], pts))
        kp, kuv = all_rows[keep], pts[keep]
        order = np.lexsort((kuv[:, 0], kuv[:, 1], kp))
        kp, kuv = kp[order], np.ascontiguousarray(kuv[order])
        present = np.unique(kp)
        want = _hulls(kernel, kuv, np.searchsorted(kp, np.r_[present, m]))
        np.testing.assert_array_equal(got[0], present)
        np.testing.assert_array_equal(got[1], want[0])
        np.testing.assert_array_equal(got[2], want[1])
        assert 0 < len(present) < m
        assert keep[len(prow) :].any()  # some corners are kept
        hulls += int((np.diff(want[1]) >= 3).sum())
    assert hulls > 200


def test_inner_polygons_of_the_compiled_hull_are_the_numpy_paths(monkeypatch):
    """Inner polygons with the compiled hull and with GEOS's are the same polygons."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the GEOS path exists")
    compared = 0
    for _, poly, table in TABLES:
        fa = poly.face_arrays
        tol = reg.DEFAULT_TOLERANCE * poly.size
        rows = np.flatnonzero(table.kind != rs.CHAIN)
        monkeypatch.delenv("HANDGRASP_JIT", raising=False)
        fast = rs.inner_polygons(table, fa, rows, tol)
        monkeypatch.setenv("HANDGRASP_JIT", "0")
        slow = rs.inner_polygons(table, fa, rows, tol)
        np.testing.assert_array_equal(shapely.is_empty(fast), shapely.is_empty(slow))
        both = ~shapely.is_empty(slow)
        assert shapely.equals(fast[both], slow[both]).all()
        np.testing.assert_allclose(shapely.area(fast), shapely.area(slow), rtol=1e-12)
        compared += int(both.sum())
    assert compared >= 300


def test_half_plane_rejection_by_vertex_blocks_equals_the_vertex_path():
    """The (row, vertex) blocks of faces with one vertex count reject exactly where the
    vertex-by-vertex path does, and both agree with a direct loop over the vertices."""
    checked = direct = 0
    for _name, poly, table in TABLES:
        fa = poly.face_arrays
        rows = np.flatnonzero((table.kind == rs.LINE) | (table.kind == rs.RAY))
        if not len(rows):
            continue
        normals, active = rs.half_planes(table, rows)
        faces, apex = table.face[rows], table.apex[rows]
        general = rs._all_vertices_reject(fa, faces, apex, normals, active, uniform=False)
        counts = fa.ring_counts[faces]
        for k in np.unique(counts):
            sel = counts == k
            blocks = rs._all_vertices_reject(
                fa, faces[sel], apex[sel], normals[sel], active[sel], uniform=True
            )
            np.testing.assert_array_equal(blocks, general[sel])
            checked += int(sel.sum())
        for r in range(0, len(rows), 7):
            ring = fa.ring_points[fa.ring_start[faces[r]] : fa.ring_start[faces[r] + 1]]
            for i in range(3):
                values = [float(np.dot(normals[r, i], v - apex[r])) for v in ring]
                assert general[r, i] == (bool(active[r, i]) and max(values) <= 0.0)
                direct += 1
    assert checked > 500 and direct > 200
    # Both answers occur (the test is not vacuous).
    assert general.any() and not general.all()


def test_ring_tables_of_hole_free_polygons_equal_the_general_path(monkeypatch):
    """Polygons without holes have their ring tables read from their coordinates: the
    same arrays as through their parts and rings; others take the general path."""
    rng = np.random.default_rng(12)
    hulls = [shapely.MultiPoint(rng.random((int(rng.integers(3, 12)), 2))).convex_hull]
    hulls += [shapely.MultiPoint(rng.random((8, 2))).convex_hull for _ in range(40)]
    geoms = np.concatenate(
        [objects.get(n).face_arrays.polygons for n in ("pentakis60", "frustum14", "l_block")]
        + [np.array(hulls, dtype=object)]
    )
    assert rs._simple_polygons(geoms)
    holed = shapely.box(0, 0, 3, 3).difference(shapely.box(1, 1, 2, 2))
    two = shapely.MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(2, 2, 3, 3)])
    for other in (holed, two):
        assert not rs._simple_polygons(np.append(geoms[:3], other))
    assert rs._simple_polygons(np.append(geoms[:3], rs.EMPTY))
    fast = (rs.ring_arrays(geoms), rs.exterior_rings(geoms))
    monkeypatch.setattr(rs, "_simple_polygons", lambda g: False)
    slow = (rs.ring_arrays(geoms), rs.exterior_rings(geoms))
    for got, want in zip(fast, slow, strict=True):
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)


def test_ring_tables_with_empty_polygons_test_points_as_the_general_path(monkeypatch):
    """Empty polygons among hole-free ones take the coordinate path too: there each
    gets one ring of no vertex (the general path: no ring), every other geometry
    the same ring, and the even-odd test and the distances of points are the same
    (no point is inside an empty polygon, none at a finite distance)."""
    rng = np.random.default_rng(21)
    geoms = np.array(
        [
            rs.EMPTY if k % 3 == 1 else shapely.MultiPoint(rng.random((9, 2))).convex_hull
            for k in range(30)
        ],
        dtype=object,
    )
    geoms[0] = rs.EMPTY
    assert rs._simple_polygons(geoms)
    xy_f, start_f, geom_f = rs.ring_arrays(geoms)
    ext_f = rs.exterior_rings(geoms)
    owner = rng.integers(0, len(geoms), 600)
    pts = rng.uniform(-0.2, 1.2, (600, 2))
    fast_in = _points_in(geoms, owner, pts)
    fast_d = rs.distances(geoms, owner, pts)
    monkeypatch.setattr(rs, "_simple_polygons", lambda g: False)
    xy_s, start_s, geom_s = rs.ring_arrays(geoms)
    for a, b in zip(ext_f, rs.exterior_rings(geoms), strict=True):
        np.testing.assert_array_equal(a, b)
    empty = shapely.is_empty(geoms)
    for g in range(len(geoms)):
        rings_f = [xy_f[start_f[k] : start_f[k + 1]] for k in range(geom_f[g], geom_f[g + 1])]
        rings_s = [xy_s[start_s[k] : start_s[k + 1]] for k in range(geom_s[g], geom_s[g + 1])]
        if empty[g]:
            assert [len(r) for r in rings_f] == [0] and rings_s == []
        else:
            assert len(rings_f) == len(rings_s) == 1
            np.testing.assert_array_equal(rings_f[0], rings_s[0])
    np.testing.assert_array_equal(fast_in, _points_in(geoms, owner, pts))
    np.testing.assert_array_equal(fast_d, rs.distances(geoms, owner, pts))
    assert not fast_in[empty[owner]].any() and np.isinf(fast_d[empty[owner]]).all()
    # Against GEOS, away from the boundaries (where the two may differ).
    inside = shapely.contains_xy(geoms[owner], pts[:, 0], pts[:, 1])
    clear = shapely.distance(shapely.boundary(geoms[owner]), shapely.points(pts)) > 1e-9
    np.testing.assert_array_equal(fast_in[clear & ~empty[owner]], inside[clear & ~empty[owner]])


def test_exterior_rings_of_only_empty_polygons_are_empty():
    """No coordinates at all (every polygon empty, with holes or without): no vertex and
    every ring empty, on both paths (this once raised an IndexError)."""
    geoms = np.array([rs.EMPTY, rs.EMPTY], dtype=object)
    for geom in (geoms, np.array([rs.EMPTY, shapely.Polygon()], dtype=object)):
        xy, start = rs.exterior_rings(geom)
        assert xy.shape == (0, 2) and list(start) == [0, 0, 0]
    none = rs.exterior_rings(np.array([], dtype=object))
    assert none[0].shape == (0, 2) and list(none[1]) == [0]


def test_regions_where_every_chain_set_polygon_is_empty(monkeypatch):
    """A prism grasp whose live certificates' set polygons are all empty: no valid
    fourth contact exists (no surface point lifts two fingers, by the exact test on a
    0.5 mm grid), both paths find no region (the compiled one once raised an
    IndexError on the empty rings)."""
    from handgrasp.closure import fourth_contact_lifts

    poly = objects.get("prism")
    points = np.array(
        [
            [-0.011788037779025332, 0.019997038488460545, -0.01649077196887267],
            [0.011717005156395545, 0.020120070599850198, -0.015971025648680304],
            [-0.0011001078837263659, -0.020207259421636915, -0.01702691015700804],
        ]
    )
    faces = [1, 0, 2]
    found = []
    for jit in ("1", "0"):
        monkeypatch.setenv("HANDGRASP_JIT", jit)
        found.append(reg.contact_regions(poly, points, MU, faces=faces).regions)
    assert found == [(), ()]
    fa = poly.face_arrays
    rng = np.random.default_rng(3)
    f = rng.integers(0, poly.n_faces, 20000)
    uv = fa.bounds[f, :2] + rng.random((len(f), 2)) * (fa.bounds[f, 2:] - fa.bounds[f, :2])
    on = shapely.contains_xy(fa.polygons[f], uv[:, 0], uv[:, 1])
    x = fa.from_plane(f[on], uv[on])
    snapped = reg.initial_contacts(poly, points, faces)
    lifts = fourth_contact_lifts(snapped.points, snapped.normals, x, fa.normals[f[on]], MU)
    assert on.sum() > 5000 and lifts.sum(axis=1).max() <= 1


def test_row_cross_products_equal_numpys():
    """The tangent bases' cross products are np.cross's values, signed zeros too."""
    from handgrasp.cones import cross

    rng = np.random.default_rng(5)
    for n in (1, 3, 50):
        a = rng.normal(size=(n, 3))
        b = rng.normal(size=(n, 3))
        a[0, 1], b[0, 2], a[-1] = 0.0, -0.0, (1.0, 0.0, 0.0)
        b[-1] = (0.0, -0.0, 1.0)
        got, want = cross(a, b), np.cross(a, b)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(np.signbit(got), np.signbit(want))
    # Over the last axis of stacked rows too (the epsilon's torques), broadcast.
    a = rng.normal(size=(4, 1, 3))
    b = rng.normal(size=(4, 8, 3))
    got = cross(np.broadcast_to(a, b.shape), b)
    np.testing.assert_array_equal(got, np.cross(a, b))


def _refine_rays_every_arc(rs_, ang, rad, centre, tol, radius, rounds=4):
    """Reference for ``_refine_rays``: every arc of every round goes to ``radius``."""
    for _ in range(rounds):
        order = np.lexsort((ang, rs_))
        rs_, ang, rad = rs_[order], ang[order], rad[order]
        last = np.r_[rs_[1:] != rs_[:-1], True]
        first = np.searchsorted(rs_, rs_, side="left")
        nxt = np.where(last, first, np.arange(1, len(rs_) + 1))
        a1 = ang[nxt] + np.where(last, 2.0 * np.pi, 0.0)
        c = centre[rs_]
        v0 = c + rad[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
        v1 = c + rad[nxt, None] * np.column_stack([np.cos(a1), np.sin(a1)])
        d = 0.5 * (v0 + v1) - c
        mid_ang = rs._libm_atan2(d[:, 1], d[:, 0]) % (2.0 * np.pi)
        mid_r = np.linalg.norm(d, axis=1)
        todo = np.flatnonzero(np.abs(a1 - ang) > 1e-6)
        b_r = radius(rs_[todo], mid_ang[todo])
        bad = b_r - mid_r[todo] > tol
        if not bad.any():
            break
        t = todo[bad]
        rs_, ang, rad = np.r_[rs_, rs_[t]], np.r_[ang, mid_ang[t]], np.r_[rad, b_r[bad]]
    return rs_, ang, rad


@pytest.mark.parametrize("rounds", [1, 2, 4, 8])
def test_ray_refinement_asks_only_new_arcs_and_finds_every_arcs_points(rounds):
    """The chain polygons' ray refinement sends an arc to the oracle only once (an arc
    between the same two points gets the same verdict), and returns the very points
    (bit for bit, in order) of sending every arc in every round. The sets: ellipses
    about random interior points, some rays clipped at a box, and rows whose
    reach is zero in some directions (a corner of the set at the centre)."""
    rng = np.random.default_rng(3)
    n = 40
    axes_ab = rng.uniform(0.2, 3.0, (n, 2))
    turn = rng.uniform(0.0, np.pi, n)
    off = rng.uniform(-0.6, 0.6, (n, 2)) * axes_ab  # the centre's place in the ellipse
    box = rng.uniform(0.5, 4.0, n)
    flat = rng.random(n) < 0.2  # rays into the lower half-plane reach 0 there

    def radius(rows, a):
        # Reach from the centre along angle a inside the ellipse (and the box |u|,|v| <= box).
        e = np.column_stack([np.cos(a - turn[rows]), np.sin(a - turn[rows])]) / axes_ab[rows]
        p = off[rows] / axes_ab[rows]
        qa, qb, qc = (e * e).sum(1), 2 * (e * p).sum(1), (p * p).sum(1) - 1.0
        r = (-qb + np.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
        d = np.abs(np.column_stack([np.cos(a), np.sin(a)]))
        with np.errstate(divide="ignore"):
            r = np.minimum(r, (box[rows, None] / d).min(axis=1))
        return np.where(flat[rows] & (np.sin(a) < -0.3), 0.0, r)

    calls = {"new": 0, "every": 0}

    def counted(key):
        def f(rows, a):
            calls[key] += len(rows)
            return radius(rows, a)

        return f

    n_rays = rng.integers(6, 20, n)
    rows = np.repeat(np.arange(n), n_rays)
    k = np.arange(len(rows)) - np.repeat(np.cumsum(n_rays) - n_rays, n_rays)
    ang = 2.0 * np.pi * k / n_rays[rows]
    rad = radius(rows, ang)
    centre = rng.uniform(-1.0, 1.0, (n, 2))
    tol = 0.01
    got = rs._refine_rays(rows, ang, rad, centre, tol, counted("new"), rounds)
    want = _refine_rays_every_arc(rows, ang, rad, centre, tol, counted("every"), rounds)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    # The rounds did split arcs, and the later rounds asked for fewer rays.
    assert len(got[0]) > len(rows)
    if rounds > 1:
        assert calls["new"] < calls["every"], calls
    else:
        assert calls["new"] == calls["every"], calls


def test_in_convex_rings_is_the_closed_polygon_on_both_paths():
    """in_convex_rings (NumPy, in chunks) and its kernel give the same booleans on
    random convex rings of both orientations, at random points, the rings' vertices
    and points on their edges; and GEOS's answer (``intersects_xy``: the closed
    polygon) wherever a point is not within rounding of the boundary (fixed seed)."""
    rng = np.random.default_rng(29)
    rings, starts = [], [0]
    for _ in range(40):
        pts = rng.normal(size=(rng.integers(3, 30), 2)) * rng.uniform(0.01, 2.0)
        hull = shapely.convex_hull(shapely.multipoints(pts))
        xy = shapely.get_coordinates(hull.exterior)[:-1]
        rings.append(xy if rng.random() < 0.5 else xy[::-1])
        starts.append(starts[-1] + len(xy))
    xy, start = np.vstack(rings), np.array(starts)
    polys = np.array([shapely.Polygon(r) for r in rings], dtype=object)
    ring = rng.integers(0, len(rings), 8000)
    lo, hi = shapely.bounds(polys[ring])[:, :2], shapely.bounds(polys[ring])[:, 2:]
    pts = lo + rng.uniform(-0.1, 1.1, (len(ring), 2)) * (hi - lo)
    # Vertices and edge points of the rings (on the boundary, to rounding).
    v = rng.choice(len(ring), 1000, replace=False)
    k = start[ring[v]] + rng.integers(0, np.diff(start)[ring[v]])
    pts[v[:500]] = xy[k[:500]]
    nxt = np.where(k + 1 == start[ring[v] + 1], start[ring[v]], k + 1)
    t = rng.random(len(v))[:, None]
    pts[v[500:]] = ((1 - t) * xy[k] + t * xy[nxt])[500:]
    got = rs.in_convex_rings(xy, start, ring, pts, chunk=997)
    assert got[v[:500]].mean() > 0.95, got[v[:500]].mean()  # vertices: on the boundary
    near = shapely.distance(shapely.boundary(polys[ring]), shapely.points(pts)) < 1e-9
    want = shapely.intersects_xy(polys[ring], pts[:, 0], pts[:, 1])
    np.testing.assert_array_equal(got[~near], want[~near])
    assert 0.2 < got[~near].mean() < 0.8 and near.sum() >= 1000
    kernel = rs._chain_kernel()
    if kernel is not None:
        one = [
            kernel.in_convex_ring(xy, start, r, x, y) for r, (x, y) in zip(ring, pts, strict=True)
        ]
        np.testing.assert_array_equal(np.array(one), got)
    # One chunk or many: the same.
    np.testing.assert_array_equal(rs.in_convex_rings(xy, start, ring, pts), got)


def test_compiled_chain_sample_tests_equal_the_numpy_path():
    """The compiled (chain, sample) pair tests of the chain selection give the NumPy
    lines' booleans, without and with the chains' disk bounds, on the chain sets of
    real constructions, random samples near their faces and random coverage tables
    (fixed seed)."""
    if rs._chain_kernel() is None:
        pytest.skip("numba is not installed: only the NumPy path exists")
    rng = np.random.default_rng(11)
    compared = inside = useful = 0
    for _name, poly, table in TABLES:
        chains = np.flatnonzero(table.kind == rs.CHAIN)
        if not len(chains):
            continue
        faces, f_of = np.unique(table.face[chains], return_inverse=True)
        tris = rng.integers(0, 3, len(chains))
        # Samples: points of each sampled face's plane near its centroid.
        per = 12
        smp_face = np.repeat(np.arange(len(faces)), per)
        uv = rng.normal(scale=0.3 * poly.size, size=(len(smp_face), 2))
        sxyz = poly.face_arrays.from_plane(faces[smp_face], uv)
        s_start = (per * np.arange(len(faces) + 1)).astype(np.int64)
        # The pairs as the kernel takes them: chain after chain, each sample of its face.
        c_own, c_smp = expand_ranges(s_start[f_of], np.diff(s_start)[f_of])
        cov = rng.random(3 * len(smp_face)) < 0.4
        has_chain = np.zeros(3 * len(faces), dtype=bool)
        has_chain[3 * f_of + tris] = True
        has_chain |= rng.random(len(has_chain)) < 0.3
        slow = reg._chain_sample_tests(
            table, chains, tris, f_of, c_own, c_smp, cov, has_chain, sxyz
        )
        disks = reg._chain_disks(table, poly.face_arrays, chains, faces[f_of])
        for disk in (np.full((len(chains), 3), -1.0), disks):
            # The samples as rows of a larger store (they start at row 5 there).
            store_xyz = np.vstack([np.full((5, 3), np.nan), sxyz])
            store_uv = np.vstack([np.full((5, 2), np.nan), uv])
            off = np.full(len(faces), 5, dtype=np.int64)
            fast = rs._chain_kernel().chain_sample_tests(
                s_start, off, tris, f_of, cov, has_chain, table.chain,
                table.chain_of[chains], store_xyz, math.cos(table.alpha) ** 2, store_uv, disk,
            )  # fmt: skip
            for a, b in zip(fast, slow, strict=True):
                np.testing.assert_array_equal(a, b)
        assert (disks[:, 2] >= 0.0).any()
        # An untested pair is never inside, and a useful pair is inside.
        assert not (fast[1] & ~fast[0]).any() and not (fast[2] & ~fast[1]).any()
        compared += len(c_own)
        inside += int(slow[1].sum())
        useful += int(slow[2].sum())
    assert compared > 1000 and inside > 20 and useful > 5, (compared, inside, useful)


def test_chain_disks_bound_the_chain_sets():
    """Where a chain set has a disk bound (_chain_disks), no point of its face's plane
    outside the disk is in the set: points at random, and on circles about the disk's
    centre at radii within 1e-12 of its radius and within the slack; the bound is
    tight (points just inside are members) and holds for most concurrent chains. The
    compiled disks agree with the NumPy ones; each row is tested with one of them."""
    rng = np.random.default_rng(21)
    bounded = near_in = 0
    for _name, poly, table in TABLES:
        fa = poly.face_arrays
        rows = np.flatnonzero(table.kind == rs.CHAIN)
        if not len(rows):
            continue
        faces = table.face[rows]
        disk = reg._chain_disks(table, fa, rows, faces)
        want = reg._chain_disks_numpy(table, fa, rows, faces)
        # The compiled disks are the NumPy ones up to the rounding the slack absorbs.
        np.testing.assert_array_equal(disk[:, 2] < 0.0, want[:, 2] < 0.0)
        np.testing.assert_allclose(disk, want, rtol=1e-13, atol=1e-18)
        disk = np.where(rng.random((len(rows), 1)) < 0.5, disk, want)
        has = np.flatnonzero(disk[:, 2] >= 0.0)
        bounded += len(has)
        for k in has:
            u, v, r2 = disk[k]
            r = math.sqrt(r2)
            ang = rng.uniform(0.0, 2.0 * math.pi, 64)
            scale = rng.choice([1.0 + 1e-12, 1.0 + 3e-10, 1.0 + 1e-6, 1.5, 4.0], 64)
            uv = np.column_stack([u + r * scale * np.cos(ang), v + r * scale * np.sin(ang)])
            uv = np.vstack([uv, rng.normal([u, v], 3.0 * r + 1e-9, size=(64, 2))])
            out = ((uv - [u, v]) ** 2).sum(axis=1) > r2
            x = fa.from_plane(np.full(len(uv), faces[k]), uv)
            member = table.member(np.full(len(uv), rows[k]), x)
            assert not (member & out).any()
            # Just inside the bound's circle (by 1e-3 of it): members where the rest holds.
            inner = np.column_stack([u + 0.999 * r * np.cos(ang), v + 0.999 * r * np.sin(ang)])
            near_in += int(table.member(np.full(64, rows[k]), fa.from_plane(
                np.full(64, faces[k]), inner)).sum())  # fmt: skip
    assert bounded > 50 and near_in > 0, (bounded, near_in)


def test_libm_atan2_is_math_atan2_element_by_element():
    """The NumPy path's atan2 for the chain rays is the C library's, bit for bit
    (NumPy's own SIMD arctan2 can differ from it by an ulp on AVX-512 processors),
    signed zeros and infinities included; an empty input gives an empty output."""
    rng = np.random.default_rng(11)
    y = np.r_[rng.normal(size=5000) * 10.0 ** rng.integers(-8, 8, 5000), 0.0, -0.0, np.inf, 1.0]
    x = np.r_[rng.normal(size=5000) * 10.0 ** rng.integers(-8, 8, 5000), -0.0, 0.0, 1.0, -np.inf]
    got = rs._libm_atan2(y, x)
    want = np.array([math.atan2(a, b) for a, b in zip(y.tolist(), x.tolist(), strict=True)])
    assert got.dtype == np.float64 and got.tobytes() == want.tobytes()
    assert rs._libm_atan2(np.empty(0), np.empty(0)).shape == (0,)
