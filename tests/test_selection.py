"""Fourth-contact selection: candidates inside their regions, order, spacing, filters."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import shapely
from helpers import random_rotation

from handgrasp import objects
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.initial import find_initial_grasps
from handgrasp.regions import contact_regions
from handgrasp.selection import select_candidates, selection_score

MU = 0.36
ALL = 10**6  # a count no region set reaches: every drawn point is visited


@pytest.fixture(scope="module")
def regions():
    poly = objects.get("box")
    grasp = find_initial_grasps(poly, MU, np.random.default_rng(3), count=1)[0]
    rs = contact_regions(poly, grasp.points, MU)
    assert len(rs) >= 3
    return rs


def _points(cands) -> np.ndarray:
    return np.array([c.point for c in cands]).reshape(-1, 3)


def _check_inside(rs, cands) -> None:
    poly = rs.polyhedron
    for c in cands:
        region = rs.regions[c.region]
        face = poly.faces[region.face]
        assert c.face == region.face
        assert c.lift == region.lift
        assert abs(float(face.normal @ c.point) - face.offset) <= 1e-12
        uv = face.to_plane(c.point)
        assert shapely.contains_xy(region.polygon, uv[:, 0], uv[:, 1])[0], (c.region, uv)
        # Strictly inside: off the boundary.
        assert region.polygon.boundary.distance(shapely.Point(uv[0])) > 0.0
        assert 0.0 < c.score <= 1.0
        assert len(set(c.lp)) == 2 and all(0 <= i < 4 for i in c.lp)


def test_candidates_inside_their_regions_sorted_and_scored(regions):
    cands = select_candidates(regions, 16, rng=np.random.default_rng(0))
    assert len(cands) == 16
    _check_inside(regions, cands)
    scores = [c.score for c in cands]
    assert scores == sorted(scores, reverse=True)
    # The score is the published one at that point.
    pts = _points(cands)
    n4 = regions.polyhedron.normals[[c.face for c in cands]]
    expected, lp = selection_score(
        regions.contacts.points, regions.contacts.normals, pts, n4, regions.polyhedron.size
    )
    np.testing.assert_allclose(scores, expected, rtol=0, atol=1e-15)
    assert [c.lp for c in cands] == [tuple(int(i) for i in p) for p in lp]
    # The promised lift set is the regions' own at that point.
    lifts = regions.lift_at(pts, [c.face for c in cands])
    for c, lift in zip(cands, lifts, strict=True):
        assert set(c.lift) <= set(lift)


def test_every_drawn_point_is_inside(regions):
    cands = select_candidates(regions, ALL, rng=np.random.default_rng(1), min_spacing=0.0)
    assert len(cands) > 100
    _check_inside(regions, cands)
    # Each region draws at most samples_per_region points.
    per_region = np.bincount([c.region for c in cands], minlength=len(regions))
    assert per_region.max() <= 64


def test_min_spacing_pairwise_and_maximal(regions):
    spacing = 0.012
    drawn = select_candidates(regions, ALL, rng=np.random.default_rng(2), min_spacing=0.0)
    chosen = select_candidates(regions, ALL, rng=np.random.default_rng(2), min_spacing=spacing)
    assert 3 <= len(chosen) < len(drawn)
    p = _points(chosen)
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
    assert d.min() >= spacing
    # Greedy: every drawn point left out is closer than the spacing to a chosen one.
    q = _points(drawn)
    near = np.linalg.norm(q[:, None] - p[None], axis=2).min(axis=1)
    assert np.all(near < spacing + 1e-15)
    # The chosen points are drawn points.
    assert np.all(np.linalg.norm(p[:, None] - q[None], axis=2).min(axis=1) == 0.0)
    # Default spacing: 2 % of the object size.
    default = select_candidates(regions, 32, rng=np.random.default_rng(2))
    p = _points(default)
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
    assert d.min() >= 0.02 * regions.polyhedron.size


def test_each_region_contributes_its_best_point_first(regions):
    drawn = select_candidates(regions, ALL, rng=np.random.default_rng(4), min_spacing=0.0)
    sampled = sorted({c.region for c in drawn})
    first = select_candidates(regions, len(sampled), rng=np.random.default_rng(4), min_spacing=0.0)
    assert sorted(c.region for c in first) == sampled
    for c in first:
        best = max(d.score for d in drawn if d.region == c.region)
        assert c.score == best


def test_deterministic_for_a_seed(regions):
    a = select_candidates(regions, 12, rng=np.random.default_rng(11))
    b = select_candidates(regions, 12, rng=np.random.default_rng(11))
    assert [c.to_json() for c in a] == [c.to_json() for c in b]
    c = select_candidates(regions, 12, rng=np.random.default_rng(12))
    assert [x.to_json() for x in a] != [x.to_json() for x in c]
    # No generator given: seeded with 0.
    assert [x.to_json() for x in select_candidates(regions, 12)] == [
        x.to_json() for x in select_candidates(regions, 12, rng=np.random.default_rng(0))
    ]


def test_accept_filter_is_honoured(regions):
    seen = []

    def positive_x(points, normals):
        seen.append((points.copy(), normals.copy()))
        return points[:, 0] > 0.0

    drawn = select_candidates(regions, ALL, rng=np.random.default_rng(5), min_spacing=0.0)
    assert any(c.point[0] > 0 for c in drawn) and any(c.point[0] <= 0 for c in drawn)
    got = select_candidates(
        regions, ALL, rng=np.random.default_rng(5), min_spacing=0.0, accept=positive_x
    )
    assert len(seen) == 1
    points, normals = seen[0]
    assert points.shape == normals.shape == (len(drawn), 3)
    # The filter sees the drawn points with their faces' outward normals.
    poly = regions.polyhedron
    offsets = np.array([f.offset for f in poly.faces])
    on_face = np.abs(points @ poly.normals.T - offsets) <= 1e-12
    same_normal = np.all(np.abs(normals[:, None] - poly.normals[None]) <= 1e-15, axis=2)
    assert np.all(np.any(on_face & same_normal, axis=1))
    assert all(c.point[0] > 0 for c in got)
    kept = sorted(tuple(c.point) for c in drawn if c.point[0] > 0)
    assert sorted(tuple(c.point) for c in got) == kept
    # With the default count and spacing too.
    few = select_candidates(regions, 8, rng=np.random.default_rng(5), accept=positive_x)
    assert few and all(c.point[0] > 0 for c in few)
    _check_inside(regions, few)
    assert (
        select_candidates(
            regions, 8, rng=np.random.default_rng(5), accept=lambda p, n: np.zeros(len(p), bool)
        )
        == []
    )


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"count": 0}, "count"),
        ({"count": -3}, "count"),
        ({"count": 4, "samples_per_region": 0}, "samples_per_region"),
        ({"count": 4, "samples_per_region": -1}, "samples_per_region"),
    ],
)
def test_bad_arguments(regions, kwargs, name):
    with pytest.raises(InvalidArgumentError, match=name):
        select_candidates(regions, **kwargs)


# --------------------------------------------------------------------------- #
# selection_score.
# --------------------------------------------------------------------------- #


def _symmetric(a: float = 0.03, b: float = 0.02):
    """Two antipodal pairs crossing at the origin in the z = 0 plane (a rhombus)."""
    contacts = np.array([[-a, 0, 0], [a, 0, 0], [0, b, 0]], dtype=float)
    normals = np.array([[-1.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    return contacts, normals, np.array([[0, -b, 0.0]]), np.array([[0, -1.0, 0]])


def test_score_is_one_for_a_coplanar_symmetric_grasp():
    rng = np.random.default_rng(8)
    for _ in range(10):
        c, n, p4, n4 = _symmetric(*rng.uniform(0.01, 0.05, 2))
        rot, shift = random_rotation(rng), rng.normal(size=3)
        score, lp = selection_score(
            c @ rot.T + shift, n @ rot.T, p4 @ rot.T + shift, n4 @ rot.T, 0.1
        )
        assert score[0] == pytest.approx(1.0, abs=1e-12)
        assert tuple(lp[0]) in {(0, 1), (2, 3)}


def test_score_drops_off_plane_and_off_symmetry():
    c, n, _p4, n4 = _symmetric()
    # Tilted out of the plane keeping its distance to L_p, slid along L_p, pushed out.
    moved = np.array([[0, -np.sqrt(0.02**2 - 0.01**2), 0.01], [0.01, -0.02, 0.0], [0, -0.035, 0]])
    score, _ = selection_score(c, n, moved, np.repeat(n4, 3, axis=0), 0.1)
    assert np.all(score < 1.0 - 1e-6)
    # Off the plane by 1 cm, pair (0, 1) still L_p, s and d balanced: cost = 1 cm;
    # slid by 1 cm along L_p: cost = 0.5 cm; 1.5 cm further off L_p: cost = 0.75 cm.
    assert score[0] == pytest.approx(1.0 / (1.0 + 0.01 / 0.1), rel=1e-12)
    assert score[1] == pytest.approx(1.0 / (1.0 + 0.005 / 0.1), rel=1e-12)
    assert score[2] == pytest.approx(1.0 / (1.0 + 0.0075 / 0.1), rel=1e-12)


def test_score_in_unit_interval_and_invariant_on_random_inputs():
    rng = np.random.default_rng(9)
    m = 500
    for _ in range(20):
        c = rng.normal(size=(3, 3)) * 0.03
        n = rng.normal(size=(3, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        p4 = rng.normal(size=(m, 3)) * 0.03
        n4 = rng.normal(size=(m, 3))
        n4 /= np.linalg.norm(n4, axis=1, keepdims=True)
        size = float(rng.uniform(0.05, 0.3))
        score, lp = selection_score(c, n, p4, n4, size)
        assert score.shape == (m,) and lp.shape == (m, 2)
        assert np.all(np.isfinite(score))
        assert np.all((score > 0.0) & (score <= 1.0))
        assert {tuple(p) for p in lp.tolist()} <= set(itertools.combinations(range(4), 2))
        # Rigid motion and a common scale leave the scores unchanged.
        rot, shift, k = random_rotation(rng), rng.normal(size=3), float(rng.uniform(0.2, 5.0))
        moved, lp2 = selection_score(
            k * c @ rot.T + shift, n @ rot.T, k * p4 @ rot.T + shift, n4 @ rot.T, k * size
        )
        np.testing.assert_allclose(moved, score, rtol=0, atol=1e-9)
        assert np.mean(np.all(lp2 == lp, axis=1)) > 0.99


def test_candidates_on_a_fine_mesh_lie_in_their_regions():
    """Over the many-region threshold points are drawn over all regions at once."""
    import trimesh

    from handgrasp.polyhedron import Polyhedron

    sphere = Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=3, radius=0.06))
    grasp = find_initial_grasps(sphere, MU, np.random.default_rng(0), count=1, check_regions=False)
    rs = contact_regions(sphere, grasp[0], MU)
    assert len(rs.regions) > 128
    cands = select_candidates(rs, 12, rng=np.random.default_rng(5))
    assert len(cands) == 12
    lifts = rs.lift_at(np.array([c.point for c in cands]), [c.face for c in cands])
    for cand, lift in zip(cands, lifts, strict=True):
        assert set(cand.lift) <= set(lift)
        assert rs.regions[cand.region].face == cand.face
    # Reproducible with the same generator.
    again = select_candidates(rs, 12, rng=np.random.default_rng(5))
    assert [c.point.tolist() for c in again] == [c.point.tolist() for c in cands]


def test_inside_test_agrees_with_geos_on_holed_polygons_and_both_paths(monkeypatch):
    """selection._Inside (compiled even-odd counts) against GEOS contains_xy on
    polygons with holes and multipolygons, random points off the boundaries; with
    HANDGRASP_JIT=0 it is GEOS itself; and the candidates drawn on both paths agree."""
    from handgrasp.selection import _Inside

    rng = np.random.default_rng(8)
    geoms = []
    for _ in range(12):
        c = rng.uniform(-1.0, 1.0, 2)
        outer = shapely.Point(c).buffer(rng.uniform(0.3, 0.6), quad_segs=rng.integers(1, 6))
        hole = shapely.Point(c + rng.uniform(-0.1, 0.1, 2)).buffer(0.15, quad_segs=2)
        geom = outer.difference(hole)
        if rng.random() < 0.4:
            geom = shapely.union(geom, shapely.box(*(c + 0.8), *(c + 1.0)))
        geoms.append(geom)
    geoms = np.array(geoms, dtype=object)
    owner = rng.integers(0, len(geoms), 4000)
    box = shapely.bounds(geoms)[owner]
    xy = box[:, :2] + rng.uniform(-0.1, 1.1, (4000, 2)) * (box[:, 2:] - box[:, :2])
    off = shapely.distance(shapely.boundary(geoms[owner]), shapely.points(xy)) > 1e-9
    want = shapely.contains_xy(geoms[owner], xy[:, 0], xy[:, 1])
    assert 200 < want.sum() < 3800  # both answers are exercised
    got = _Inside(geoms)(owner, xy)
    np.testing.assert_array_equal(got[off], want[off])
    poly = objects.get("box")
    grasp = find_initial_grasps(poly, MU, np.random.default_rng(3), count=1)[0]
    rs = contact_regions(poly, grasp.points, MU)
    compiled_path = select_candidates(rs, 16, rng=np.random.default_rng(4))
    monkeypatch.setenv("HANDGRASP_JIT", "0")
    assert _Inside(geoms).rings is None
    np.testing.assert_array_equal(_Inside(geoms)(owner, xy), want)
    numpy_path = select_candidates(rs, 16, rng=np.random.default_rng(4))
    assert [c.point.tolist() for c in numpy_path] == [c.point.tolist() for c in compiled_path]


def _reference_sample(polygon, n, rng):
    """The rejection sampler written out plainly: rounds of k box points (x then y
    from ``rng``), every point tested by GEOS, the points inside kept in order."""
    minx, miny, maxx, maxy = polygon.bounds
    fill = polygon.area / max((maxx - minx) * (maxy - miny), 1e-300)
    k = int(np.ceil(2 * n / max(fill, 1e-3)))
    kept = []
    for _ in range(8):
        xs, ys = rng.uniform(minx, maxx, k), rng.uniform(miny, maxy, k)
        inside = shapely.contains_xy(polygon, xs, ys)
        kept.extend(zip(xs[inside], ys[inside], strict=True))
        if len(kept) >= n:
            break
    return np.array(kept[:n], dtype=float).reshape(-1, 2)


@pytest.mark.parametrize("jit", ["1", "0"])
def test_sample_polygon_matches_plain_rejection_sampler(monkeypatch, jit):
    """_sample_polygon (its compiled inside test stops at the n-th point inside) draws
    the very points of the plain sampler with the same generator, on both paths:
    thin shapes that need several rounds, holes, multipolygons, n = 1."""
    from handgrasp.selection import _sample_polygon

    monkeypatch.setenv("HANDGRASP_JIT", jit)
    rng = np.random.default_rng(21)
    shapes = [
        shapely.box(0.0, 0.0, 1.0, 1.0),
        shapely.Polygon([(0, 0), (1, 0), (1, 1e-3), (0, 0)]),  # fill 1/2 but thin
        shapely.Polygon([(0, 0), (1, 1), (1, 1.0005), (0, 0)]),  # a sliver: several rounds
        shapely.Point(0.3, 0.2).buffer(0.5).difference(shapely.Point(0.3, 0.2).buffer(0.3)),
        shapely.MultiPolygon([shapely.box(0, 0, 0.1, 0.1), shapely.box(0.9, 0.9, 1.0, 1.0)]),
    ]
    for geom, n in itertools.product(shapes, (1, 7, 64)):
        seed = int(rng.integers(2**32))
        got = _sample_polygon(geom, n, np.random.default_rng(seed))
        want = _reference_sample(geom, n, np.random.default_rng(seed))
        assert got.shape == want.shape and len(got) > 0
        np.testing.assert_array_equal(got, want)
        assert shapely.contains_xy(geom, got[:, 0], got[:, 1]).all()
    assert len(_sample_polygon(shapely.Polygon(), 5, rng)) == 0


def test_first_in_rings_stops_at_the_limit_and_agrees_before_it():
    """The compiled early-stopping test: the same answers as points_in_rings up to
    the limit-th point inside, False after it, every point without a limit."""
    from handgrasp import _sets_jit as kernel
    from handgrasp.region_sets import ring_arrays

    rng = np.random.default_rng(5)
    geoms = np.array(
        [shapely.Point(0, 0).buffer(1.0).difference(shapely.Point(0.2, 0).buffer(0.4)),
         shapely.MultiPolygon([shapely.box(0, 0, 1, 1), shapely.box(2, 0, 3, 1)])],
        dtype=object,
    )  # fmt: skip
    coords, ring_start, geom_ring = ring_arrays(geoms)
    for g in range(len(geoms)):
        xy = rng.uniform(-1.2, 3.2, (500, 2))
        full = kernel.points_in_rings(coords, ring_start, geom_ring, np.full(500, g), xy)
        assert 20 < full.sum() < 480
        xs, ys = xy[:, 0].copy(), xy[:, 1].copy()
        for limit in (1, 10, int(full.sum()), 10**6):
            got = kernel.first_in_rings(coords, ring_start, geom_ring, g, xs, ys, limit)
            stop = np.flatnonzero(full)[min(limit, int(full.sum())) - 1] + 1
            np.testing.assert_array_equal(got[:stop], full[:stop])
            assert not got[stop:].any()
            assert got.sum() == min(limit, int(full.sum()))


def _reference_spaced(pts, visit, count, spacing):
    """The spacing rule written out plainly: each visited point against every chosen one."""
    chosen: list[int] = []
    for k in visit:
        if len(chosen) >= count:
            break
        if not chosen or np.min(np.linalg.norm(pts[chosen] - pts[k], axis=1)) >= spacing:
            chosen.append(int(k))
    return chosen


def test_spaced_choice_matches_the_point_by_point_rule():
    """selection._spaced (blocks of points tested at once) chooses exactly the points
    of the plain one-by-one rule: clustered and spread points, repeated points,
    spacings from 0 to more than the spread, counts below and above what fits."""
    from handgrasp.selection import _SPACED_BLOCK, _spaced

    rng = np.random.default_rng(17)
    checked = 0
    for trial in range(60):
        m = int(rng.integers(0, 5 * _SPACED_BLOCK))
        centres = rng.uniform(-0.05, 0.05, (int(rng.integers(1, 6)), 3))
        pts = centres[rng.integers(0, len(centres), m)] + rng.normal(0, 0.01, (m, 3))
        if m > 4 and trial % 3 == 0:
            pts[rng.integers(0, m, m // 4)] = pts[0]  # exact repeats: distance 0
        visit = rng.permutation(m)
        spacing = float(rng.choice([0.0, 1e-3, 5e-3, 0.01, 0.03, 1.0]))
        for count in (1, 7, _SPACED_BLOCK + 3, 10**6):
            want = _reference_spaced(pts, visit, count, spacing)
            got = _spaced(pts, visit, count, spacing)
            assert got == want, (trial, count, spacing)
            checked += len(want) > 1
    assert checked > 100  # choices of several points were compared


def _reference_sample_many(regions, total, rng):
    """_sample_many written out plainly: rounds of area-weighted regions and box
    points, every point tested by GEOS, the first ``total`` inside kept."""
    import math

    geoms = [r.polygon for r in regions.regions]
    area = np.array([g.area for g in geoms])
    bounds = np.array([g.bounds for g in geoms])
    box = np.maximum((bounds[:, 2] - bounds[:, 0]) * (bounds[:, 3] - bounds[:, 1]), 1e-300)
    share = float(np.sum(area * area / box) / np.sum(area))
    regs, uvs = [], []
    need = total
    for _ in range(8):
        k = math.ceil(2 * need / max(share, 1e-3))
        r = rng.choice(len(geoms), size=k, p=area / area.sum())
        uv = bounds[r, :2] + rng.random((k, 2)) * (bounds[r, 2:] - bounds[r, :2])
        inside = np.array([shapely.contains_xy(geoms[j], *p) for j, p in zip(r, uv, strict=True)])
        regs.append(r[inside])
        uvs.append(uv[inside])
        need -= int(inside.sum())
        if need <= 0:
            break
    return np.concatenate(regs)[:total], np.vstack(uvs)[:total]


@pytest.mark.parametrize("jit", ["1", "0"])
def test_sample_many_matches_plain_rounds(monkeypatch, jit):
    """_sample_many (draws placed and tested in slices, stopping where ``total`` are
    inside) gives the points and regions of the plain rounds with the same generator,
    on both paths, and leaves the generator where they leave it."""
    import trimesh

    from handgrasp.polyhedron import Polyhedron
    from handgrasp.selection import _sample_many

    monkeypatch.setenv("HANDGRASP_JIT", jit)
    sphere = Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=3, radius=0.06))
    grasp = find_initial_grasps(sphere, MU, np.random.default_rng(0), count=1, check_regions=False)
    rs = contact_regions(sphere, grasp[0], MU)
    assert len(rs.regions) > 128
    fa = sphere.face_arrays
    for seed, total in ((1, 1), (2, 50), (3, 2000)):
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        pts, normals, reg = _sample_many(rs, total, a)
        want_reg, want_uv = _reference_sample_many(rs, total, b)
        np.testing.assert_array_equal(reg, want_reg)
        faces = np.array([rs.regions[r].face for r in reg])
        np.testing.assert_array_equal(pts, fa.from_plane(faces, want_uv))
        np.testing.assert_array_equal(normals, fa.normals[faces])
        assert len(reg) == total
        assert a.bit_generator.state == b.bit_generator.state


def test_draw_setup_is_kept_per_region_set_and_per_path(monkeypatch, regions):
    """The polygons' arrays are made once per region set and compiled-or-not switch:
    the same object on the same path, the inside test of the path it was made on,
    read-only, and the values shapely gives."""
    from handgrasp._fc3 import compiled
    from handgrasp.selection import _setup

    first = _setup(regions)
    assert _setup(regions) is first
    assert (first.inside.rings is not None) == (compiled("_sets_jit") is not None)
    geoms = np.array([r.polygon for r in regions.regions], dtype=object)
    np.testing.assert_array_equal(first.area, shapely.area(geoms))
    np.testing.assert_array_equal(first.bounds, shapely.bounds(geoms))
    assert first.boxes == shapely.bounds(geoms).tolist()
    faces = regions.polyhedron.faces
    np.testing.assert_array_equal(first.normals, [faces[r.face].normal for r in regions.regions])
    assert not first.area.flags.writeable and not first.normals.flags.writeable
    monkeypatch.setenv("HANDGRASP_JIT", "0")
    other = _setup(regions)
    assert other is not first and other.inside.rings is None and _setup(regions) is other


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_area_draw_is_numpys_choice_by_probabilities(seed):
    """_AreaDraw's lookup of rng.random's draws is rng.choice(n, p=share) bit for bit
    (shares with zeros, tiny and dominant ones; bucket edges drawn exactly), and takes
    the draws choice takes."""
    from handgrasp.selection import _AREA_BUCKETS, _AreaDraw

    rng = np.random.default_rng(seed)
    for n in (1, 2, 7, 300, 5000):
        area = rng.exponential(1.0, n) ** rng.uniform(1, 6)
        area[rng.random(n) < 0.2] = 0.0
        area[0] = max(area[0], 1e-300)
        share = area / area.sum()
        a, b = np.random.default_rng(seed + 10), np.random.default_rng(seed + 10)
        want = a.choice(n, size=4000, p=share)
        u = b.random(4000)
        draw = _AreaDraw(share)
        np.testing.assert_array_equal(draw.regions(u), want)
        assert a.bit_generator.state == b.bit_generator.state
        # Draws on the bucket edges and on the cdf values themselves.
        edges = np.arange(_AREA_BUCKETS) / _AREA_BUCKETS
        for x in (edges, draw.cdf[draw.cdf < 1.0], np.nextafter(draw.cdf[draw.cdf > 0], 0)):
            np.testing.assert_array_equal(draw.regions(x), draw.cdf.searchsorted(x, side="right"))
