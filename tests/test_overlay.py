"""The compiled overlay of convex faces (``handgrasp._overlay_jit``).

The kernel labels the pieces of the face's set polygon edges and links the
boundaries into rings. References: the label of points computed from the set
memberships by the definitions (random faces), and ``regions._decompose``, the
GEOS overlays of the certificates' pieces, on the objects' own faces. They may
differ in ring order and by rounding.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh

from handgrasp import objects
from handgrasp import regions as reg
from handgrasp._fc3 import compiled
from handgrasp.initial import find_initial_grasps
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import contact_regions

MU = 0.36
KERNEL = compiled("_overlay_jit")
pytestmark = pytest.mark.skipif(KERNEL is None, reason="numba is not installed: only GEOS")


def _rings(polys: list[shapely.Polygon]) -> tuple[np.ndarray, np.ndarray]:
    xy = [np.asarray(p.exterior.coords)[:-1] for p in polys]
    start = np.r_[0, np.cumsum([len(x) for x in xy])].astype(np.int64)
    return np.vstack(xy) if xy else np.zeros((0, 2)), start


def _kernel_regions(face, sets, certs, completion, min_area):
    """Run the kernel on one face: {(lift index, source, i): geometry}, and its ``why``."""
    face_xy, face_start = _rings([face])
    set_xy, set_start = _rings(sets)
    cert_sets = np.full((len(certs), 3), -1, dtype=np.int64)
    for k, (_, _, s) in enumerate(certs):
        cert_sets[k, : len(s)] = s
    why, xy, ring_start, ring_poly, p_face, p_code, p_area = KERNEL.convex_face_regions(
        face_xy, face_start, np.zeros(1, dtype=np.int64), set_xy, set_start,
        np.array([0, len(sets)], dtype=np.int64), np.array([0, len(certs)], dtype=np.int64),
        np.array([c[0] for c in certs], dtype=np.int64),
        np.array([c[1] for c in certs], dtype=np.int64), cert_sets, completion, min_area,
        reg._LIFT_OF_BITS, reg._PAPER_IN_TABLE,
    )  # fmt: skip
    out: dict[tuple[int, int, int], list] = {}
    for p in range(len(p_face)):
        rings = [xy[ring_start[r] : ring_start[r + 1]] for r in np.flatnonzero(ring_poly == p)]
        poly = shapely.Polygon(rings[0], rings[1:])
        assert poly.is_valid
        assert poly.area == pytest.approx(p_area[p], rel=1e-9)
        li, i = divmod(int(p_code[p]), 4)
        key = (li, 1, -1) if i == 3 else (li, 0, i)
        out.setdefault(key, []).append(poly)
    return int(why[0]), {k: shapely.union_all(v) for k, v in out.items()}


def _random_case(rng):
    """A convex face, convex sets (arcs, copies, edges on one line, shared corners)
    and certificates over them."""
    face = shapely.MultiPoint(rng.uniform(-1, 1, (int(rng.integers(3, 9)), 2))).convex_hull
    sets = []
    for _ in range(int(rng.integers(2, 7))):
        kind = rng.random()
        if kind < 0.5:  # a sampled ellipse, like a conic set's polygon
            n = int(rng.integers(12, 60))
            t = np.sort(rng.uniform(0, 2 * np.pi, n))
            c, r = rng.uniform(-0.8, 0.8, 2), rng.uniform(0.3, 1.2, 2)
            s = shapely.Polygon(np.c_[c[0] + r[0] * np.cos(t), c[1] + r[1] * np.sin(t)])
            s = s.convex_hull
        else:
            s = shapely.MultiPoint(rng.uniform(-1.3, 1.3, (int(rng.integers(3, 12)), 2)))
            s = s.convex_hull
        if rng.random() < 0.3:  # cut by a line some other set is cut by too
            a = rng.uniform(0, 2 * np.pi)
            half = shapely.affinity.rotate(shapely.box(-5, -5, 5, rng.uniform(-0.5, 0.5)), a,
                                           origin=(0, 0), use_radians=True)  # fmt: skip
            s = s.intersection(half)
            if sets and rng.random() < 0.7:
                sets[-1] = sets[-1].intersection(half) or sets[-1]
        if s.geom_type == "Polygon" and s.area > 1e-3:
            sets.append(shapely.Polygon(s.exterior))
        if sets and rng.random() < 0.2:  # the very same polygon twice
            sets.append(sets[-1])
    sets = [s for s in sets if s.geom_type == "Polygon" and not s.is_empty]
    if rng.random() < 0.2 and sets:  # a set with a corner of the face
        corner = np.asarray(face.exterior.coords)[0]
        pts = np.vstack([np.asarray(sets[0].exterior.coords)[:-1], corner])
        sets[0] = shapely.Polygon(shapely.MultiPoint(pts).convex_hull.exterior)
    certs = []
    for _ in range(int(rng.integers(3, 12))):
        tri = int(rng.integers(0, 3))
        first = int(rng.choice([-1, *[x for x in range(3) if x != tri]]))
        size = int(rng.integers(0, min(3, len(sets)) + 1)) if rng.random() < 0.9 else 0
        s = [int(x) for x in rng.choice(len(sets), size=size, replace=False)] if size else []
        certs.append((tri, first, s))
    return face, sets, certs


def _labels_at(face, sets, certs, completion, pts):
    """The label of each point (key as :func:`_kernel_regions`'s, None: no region),
    straight from the definitions: a certificate holds a point in all its sets; the
    paper's R_i needs one of triple j and one of triple k with the pair (i, X); the
    lift set is the triples held (by any certificate, or without the completion by
    an R_i of a pair in them); its source the first R_i it lies in, else completion."""
    inside = np.array([shapely.contains_xy(s, pts[:, 0], pts[:, 1]) for s in sets])
    out = []
    for n in range(len(pts)):
        held = [all(inside[j, n] for j in s) for _, _, s in certs]
        full = [any(h for h, c in zip(held, certs, strict=True) if c[0] == t) for t in range(3)]
        paper = []
        for i in range(3):
            j, k = (x for x in range(3) if x != i)
            paper.append(
                all(
                    any(h for h, c in zip(held, certs, strict=True) if c[0] == t and c[1] == i)
                    for t in (j, k)
                )
            )
        if not completion:
            full = [any(paper[i] for i in range(3) if i != t) for t in range(3)]
        lift = tuple(t for t in range(3) if full[t])
        if len(lift) < 2:
            out.append(None)
            continue
        li = reg.LIFT_SETS.index(lift)
        src = [i for i in range(3) if paper[i] and set(lift) >= {x for x in range(3) if x != i}]
        out.append((li, 0, src[0]) if src else ((li, 1, -1) if completion else None))
    return out


@pytest.mark.parametrize("completion", [True, False])
def test_random_faces_get_the_regions_of_the_definitions(completion):
    """On random convex faces and sets (sampled arcs, exact copies, edges that share a
    line, a corner shared with the face) every point of the face away from the
    polygons' edges lies in the kernel's region of its label (computed from the set
    memberships directly) and in no other; where the kernel cannot trace a face it
    says so and writes nothing. (GEOS is no reference here: on one of these cases it
    returns points for the intersection of two overlapping, nearly equal polygons.)"""
    rng = np.random.default_rng(20261221)
    traced = checked = labelled = failed = 0
    for _ in range(300):
        face, sets, certs = _random_case(rng)
        if not sets:
            continue
        why, got = _kernel_regions(face, sets, certs, completion, 1e-12 * face.area)
        if why:
            failed += 1
            assert got == {}
            continue
        traced += 1
        x0, y0, x1, y1 = face.bounds
        pts = rng.uniform((x0, y0), (x1, y1), (300, 2))
        pts = pts[shapely.contains_xy(face, pts[:, 0], pts[:, 1])]
        edges = shapely.union_all([face.boundary, *[s.boundary for s in sets]])
        pts = pts[shapely.distance(edges, shapely.points(pts)) > 1e-7]
        want = _labels_at(face, sets, certs, completion, pts)
        for key, g in got.items():
            held = shapely.contains_xy(g, pts[:, 0], pts[:, 1])
            assert all((w == key) == h for w, h in zip(want, held, strict=True))
        unlabelled = [w for w in want if w is not None and w not in got]
        assert not unlabelled
        checked += len(pts)
        labelled += sum(w is not None for w in want)
    assert traced >= 250 and checked >= 20000 and labelled >= 5000
    assert failed <= 30


def test_labels_only_gain_from_more_polygons():
    # The kernel clips a face by all its polygons where the label is -1 without any one
    # of them; that needs label -1 without several too. Every mask of up to six
    # polygons, random certificates: a label other than -1 stays so with a bit more.
    rng = np.random.default_rng(23)
    checked = 0
    for trial in range(300):
        n_poly = int(rng.integers(1, 7))
        n_cert = int(rng.integers(1, 10))
        tri = rng.integers(0, 3, n_cert).astype(np.int64)
        first = np.array([rng.choice([-1, *[x for x in range(3) if x != t]]) for t in tri],
                         dtype=np.int64)  # fmt: skip
        need = rng.integers(0, 1 << n_poly, n_cert) & rng.integers(0, 1 << n_poly, n_cert)
        need = need.astype(np.int64)
        completion = bool(trial % 2)
        args = (need, 0, n_cert, tri, first, completion, reg._LIFT_OF_BITS, reg._PAPER_IN_TABLE)
        labels = [KERNEL._label(mask, *args) for mask in range(1 << n_poly)]
        for mask in range(1 << n_poly):
            for p in range(n_poly):
                if labels[mask] >= 0:
                    assert labels[mask | (1 << p)] >= 0, (trial, mask, p)
                    checked += 1
    assert checked > 5000


@pytest.mark.parametrize("completion", [True, False])
def test_faces_of_one_region_are_the_clipped_face(completion):
    # Certificates that need every set polygon (or one set each, for two triples): the
    # one region is the face cut by all the sets, the convex clip, as GEOS gives it;
    # none where the sets miss each other.
    rng = np.random.default_rng(29)
    clipped = empty = 0
    for _ in range(200):
        face, sets, _ = _random_case(rng)
        sets = [s for s in sets if s.area > 1e-3][:3]  # a certificate has up to three
        if not sets:
            continue
        n = len(sets)
        if rng.random() < 0.5:
            certs = [(t, i, list(range(n))) for t, i in ((0, 2), (1, 2), (0, 1), (2, 1))]
        else:  # two triples, each held in its own set; the paper's pair for R_2
            half = max(1, n // 2)
            certs = [(0, 2, list(range(half))), (1, 2, list(range(half, n)) or [0])]
        why, got = _kernel_regions(face, sets, certs, completion, 1e-12 * face.area)
        assert why == 0
        want = shapely.intersection_all([face, *sets])
        if want.area <= 1e-9 * face.area:
            assert not got
            empty += 1
            continue
        assert len(got) == 1
        (poly,) = got.values()
        assert shapely.get_num_interior_rings(poly) == 0
        assert _difference(poly, want) <= 1e-9 * face.area
        clipped += 1
    assert clipped >= 60 and empty >= 10


def _clip(face_ring, polys):
    rings = [np.asarray(face_ring, float), *[np.asarray(p, float) for p in polys]]
    p_v0 = np.r_[0, np.cumsum([len(r) for r in rings])].astype(np.int64)
    xy = np.vstack(rings)
    sign = np.array([1.0 if shapely.Polygon(r).exterior.is_ccw else -1.0 for r in rings])
    cx, cy, n = KERNEL._clip_face(xy[:, 0].copy(), xy[:, 1].copy(), p_v0, sign, len(rings), 1e-12)
    return n, np.c_[cx[: max(n, 0)], cy[: max(n, 0)]]


def test_clip_is_the_intersection_or_says_it_cannot():
    # Convex rings of either orientation: the clip is shapely's intersection. A ring that
    # crosses a clipping line more than twice (rounding could bend one so) needs more
    # room than a convex one: -1, and the face is traced instead.
    rng = np.random.default_rng(37)
    for _ in range(100):
        hulls = [shapely.MultiPoint(rng.normal(size=(8, 2))).convex_hull for _ in range(3)]
        rings = [np.asarray(h.exterior.coords)[:-1] for h in hulls]
        rings = [r if rng.random() < 0.5 else r[::-1] for r in rings]
        n, got = _clip(rings[0], rings[1:])
        want = shapely.intersection_all(hulls)
        if want.area < 1e-9:
            continue
        assert n >= 3
        assert _difference(shapely.Polygon(got), want) <= 1e-12 * want.area
    zigzag = [(x, 1.0 if x % 2 else -1.0) for x in range(10)] + [(9.0, 5.0), (0.0, 5.0)]
    band = [(-1.0, -0.1), (11.0, -0.1), (11.0, 0.1), (-1.0, 0.1)]
    assert _clip(zigzag, [band])[0] == -1


def test_many_faces_in_one_call_are_each_face_alone():
    # The outputs grow as faces add polygons (the clipped faces', then both kinds): 400
    # random faces in one call give what each face gives alone, in order.
    rng = np.random.default_rng(31)
    cases = []
    while len(cases) < 400:
        face, sets, certs = _random_case(rng)
        if sets:
            if len(cases) < 200 or rng.random() < 0.5:  # the one-region clip
                sets = sets[:3]
                certs = [(0, 2, list(range(len(sets)))), (1, 2, list(range(len(sets))))]
            cases.append((face, sets, certs))
    face_xy, face_start = _rings([c[0] for c in cases])
    set_xy, set_start = _rings([s for c in cases for s in c[1]])
    face_sets = np.r_[0, np.cumsum([len(c[1]) for c in cases])].astype(np.int64)
    cert_start = np.r_[0, np.cumsum([len(c[2]) for c in cases])].astype(np.int64)
    certs = [(t, i, [face_sets[k] + x for x in ss]) for k, c in enumerate(cases)
             for t, i, ss in c[2]]  # fmt: skip
    cert_sets = np.full((len(certs), 3), -1, dtype=np.int64)
    for k, (_, _, ss) in enumerate(certs):
        cert_sets[k, : len(ss)] = ss
    got = KERNEL.convex_face_regions(
        face_xy, face_start, np.arange(len(cases), dtype=np.int64), set_xy, set_start,
        face_sets, cert_start, np.array([c[0] for c in certs], dtype=np.int64),
        np.array([c[1] for c in certs], dtype=np.int64), cert_sets, True, 1e-12,
        reg._LIFT_OF_BITS, reg._PAPER_IN_TABLE,
    )  # fmt: skip
    why, xy, ring_start, ring_poly, p_face, p_code, p_area = got
    assert len(p_face) > 300 and len(ring_start) > 300
    for k, (face, sets, cc) in enumerate(cases):
        w, alone = _kernel_regions(face, sets, cc, True, 1e-12)
        assert why[k] == w
        mine = np.flatnonzero(p_face == k)
        assert sorted({int(c) for c in p_code[mine]}) == sorted(
            4 * li + (3 if src else i) for li, src, i in alone
        )
        for p in mine:
            rings = [xy[ring_start[r] : ring_start[r + 1]] for r in np.flatnonzero(ring_poly == p)]
            assert shapely.Polygon(rings[0], rings[1:]).area == pytest.approx(p_area[p])
        for (li, src, i), g in alone.items():
            code = 4 * li + (3 if src else i)
            area = sum(p_area[p] for p in mine if p_code[p] == code)
            assert area == pytest.approx(g.area, rel=1e-12)


def test_faces_with_too_many_polygons_are_left_to_geos():
    # The labels hold a point's polygons as bits of one int64: a face with more distinct
    # set polygons than that is reported (6) and writes nothing, for GEOS to decompose.
    face = shapely.box(0.0, 0.0, 1.0, 1.0)
    many = [shapely.Point(0.5, 0.5).buffer(0.1 + 0.005 * k, 8) for k in range(70)]
    certs = [(0, 2, [k]) for k in range(len(many))] + [(1, 2, [0])]
    why, got = _kernel_regions(face, many, certs, True, 1e-12)
    assert why == 6 and got == {}
    few = many[: KERNEL._MAX_POLYGONS - 1]  # the face is one more
    why, got = _kernel_regions(face, few, [*certs[: len(few)], (1, 2, [0])], True, 1e-12)
    assert why == 0 and len(got) == 1


def _cases():
    polys = [objects.get(name) for name in objects.names()]
    polys.append(Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=2, radius=0.05)))
    polys.append(
        Polyhedron.from_trimesh(trimesh.creation.capsule(height=0.08, radius=0.02, count=[8, 8]))
    )
    return polys


def test_objects_get_the_geos_regions(monkeypatch):
    """On the built-ins and two curved meshes the regions with the overlay are those the
    GEOS decomposition gives (same keys, same sets to rounding), with most crossed convex
    faces traced by the kernel and the others (failures, non-convex faces) by GEOS."""
    real = KERNEL.convex_face_regions
    whys: list[np.ndarray] = []

    def recorded(*args):
        out = real(*args)
        whys.append(out[0])
        return out

    monkeypatch.setattr(KERNEL, "convex_face_regions", recorded)
    diffs: list[float] = []
    for poly in _cases():
        for g in find_initial_grasps(poly, MU, np.random.default_rng(2), count=2,
                                     check_regions=False):  # fmt: skip
            for completion in (True, False):
                got = contact_regions(poly, g, MU, completion=completion)
                with monkeypatch.context() as m:
                    m.setattr(reg._Assembly, "_convex_face_regions", _no_overlay)
                    want = contact_regions(poly, g, MU, completion=completion)
                assert [_key(r) for r in got.regions] == [_key(r) for r in want.regions]
                areas = poly.face_arrays.areas
                # Parts of a region smaller than tol^2 are dropped; GEOS sometimes joins
                # such a part to a larger one by a strip of no width along a face edge,
                # and keeps it (a corner of an icosphere face: 4e-11 m^2, tol^2 1e-8).
                slack = 4 * got.tolerance**2
                for a, b in zip(got.regions, want.regions, strict=True):
                    diff = _difference(a.polygon, b.polygon)
                    assert diff <= 1e-9 * areas[a.face] + slack
                    diffs.append(diff / areas[a.face])
                assert [r.patch for r in got.regions] == [r.patch for r in want.regions]
    why = np.concatenate(whys)
    assert len(why) >= 200 and (why == 0).mean() > 0.9 and (why != 0).any()
    # Nearly all regions are the same sets to rounding.
    assert np.mean(np.array(diffs) <= 1e-9) > 0.99


def _no_overlay(self, faces, *args):
    """``_Assembly._convex_face_regions`` that leaves every face to GEOS."""
    return reg._NO_BLOCK, faces


def _difference(a, b) -> float:
    """Area of the symmetric difference; 0 for polygons whose boundaries are within
    rounding of each other (GEOS's overlay of two such can return garbage)."""
    x0, y0, x1, y1 = a.bounds
    if a.hausdorff_distance(b) <= 1e-12 * max(x1 - x0, y1 - y0):
        return 0.0
    return float(a.symmetric_difference(b).area)


def _key(r):
    return (r.face, r.lift, r.source, r.case)


def test_kernel_failures_fall_back_to_geos(monkeypatch):
    """A face the kernel reports failed is decomposed by GEOS: with every face failed
    the regions are those of the GEOS path exactly."""
    poly = objects.get("pentakis60")
    g = find_initial_grasps(poly, MU, np.random.default_rng(1), count=1, check_regions=False)[0]
    with monkeypatch.context() as m:
        m.setattr(reg._Assembly, "_convex_face_regions", _no_overlay)
        want = contact_regions(poly, g, MU)
    real = KERNEL.convex_face_regions

    def all_fail(*args):
        out = real(*args)
        return (np.full_like(out[0], 4), *out[1:])

    monkeypatch.setattr(KERNEL, "convex_face_regions", all_fail)
    got = contact_regions(poly, g, MU)
    assert [(_key(r), shapely.to_wkb(r.polygon)) for r in got.regions] == [
        (_key(r), shapely.to_wkb(r.polygon)) for r in want.regions
    ]


def test_small_argsort_is_numbas_argsort():
    """The kernel's sort of a face's few edges gives numba's own np.argsort permutation,
    ties and NaNs included, on both sides of the insertion-sort bound."""
    import numba

    @numba.njit
    def numba_argsort(x):
        return np.argsort(x)

    rng = np.random.default_rng(5)
    for trial in range(600):
        n = trial % 40
        x = rng.integers(0, 4 if trial % 3 else 1000, n).astype(float)  # many ties
        if trial % 5 == 0 and n:
            x[rng.integers(0, n, max(1, n // 4))] = np.nan
        np.testing.assert_array_equal(KERNEL._argsort(x), numba_argsort(x))


def _ragged_reference(xy, ring_start, ring_poly, p_face, p_code):
    """What the kernel's WKB replaced: shapely's ragged-array polygons, grouped per
    (face, label) run into MultiPolygons with ``shapely.multipolygons``."""
    ring_of = np.searchsorted(ring_poly, np.arange(len(p_face) + 1))
    polys = shapely.from_ragged_array(shapely.GeometryType.POLYGON, xy, (ring_start, ring_of))
    new = np.r_[True, (np.diff(p_face) != 0) | (np.diff(p_code) != 0)]
    group = np.flatnonzero(new)
    sizes = np.diff(np.r_[group, len(p_face)])
    geoms = polys[group]
    many = np.flatnonzero(sizes >= 2)
    if len(many):
        which = np.repeat(np.arange(len(group)), sizes)
        sel = np.repeat(sizes >= 2, sizes)
        geoms[many] = shapely.multipolygons(polys[sel], indices=np.searchsorted(many, which[sel]))
    return geoms, group


def test_grouped_wkb_equals_ragged_arrays_and_multipolygons():
    # Random star-shaped rings (some with a hole, some given closed), random runs of
    # (face, label): the WKB geometries equal shapely's own, byte for byte.
    rng = np.random.default_rng(7)
    xy, ring_start, ring_poly = [], [0], []
    n_poly = 40
    for p in range(n_poly):
        for hole in range(1 + (p % 3 == 0)):
            n = int(rng.integers(3, 9))
            ang = np.sort(rng.uniform(0, 2 * np.pi, n))
            rad = (0.3 if hole else 1.0) * rng.uniform(0.5, 1.0, n)
            ring = np.column_stack([np.cos(ang) * rad, np.sin(ang) * rad]) + p
            if hole:
                ring = ring[::-1]
            if p % 5 == 1:
                ring = np.vstack([ring, ring[:1]])  # already closed: not closed again
            xy.append(ring)
            ring_start.append(ring_start[-1] + len(ring))
            ring_poly.append(p)
    xy = np.vstack(xy)
    ring_start = np.array(ring_start, dtype=np.int64)
    ring_poly = np.array(ring_poly, dtype=np.int64)
    p_face = np.repeat(np.arange(10), 4).astype(np.int64)
    p_code = rng.integers(0, 2, n_poly).astype(np.int64)
    raw, at, group, convex = KERNEL.grouped_wkb(xy, ring_start, ring_poly, p_face, p_code)
    raw = raw.tobytes()
    got = shapely.from_wkb([raw[at[g] : at[g + 1]] for g in range(len(group))])
    want, want_group = _ragged_reference(xy, ring_start, ring_poly, p_face, p_code)
    assert list(group) == list(want_group)
    assert len(convex) == len(group) and shapely.is_valid(got[convex]).all()
    assert (shapely.get_type_id(want) == 6).any() and (shapely.get_type_id(want) == 3).any()
    assert list(shapely.to_wkb(got)) == list(shapely.to_wkb(want))


def test_grouped_wkb_of_nothing():
    e = np.zeros(0, dtype=np.int64)
    raw, at, group, convex = KERNEL.grouped_wkb(
        np.zeros((0, 2)), np.zeros(1, dtype=np.int64), e, e, e
    )
    assert len(raw) == 0 and list(at) == [0] and len(group) == 0 and len(convex) == 0


def _one_ring_flags(rings: list[np.ndarray]) -> np.ndarray:
    """grouped_wkb's convexity flags of one-ring polygons, each its own (face, label)."""
    xy = np.vstack(rings)
    ring_start = np.r_[0, np.cumsum([len(r) for r in rings])].astype(np.int64)
    n = np.arange(len(rings), dtype=np.int64)
    return KERNEL.grouped_wkb(xy, ring_start, n, n, np.zeros(len(rings), dtype=np.int64))[3]


def test_strictly_convex_rings_skip_the_validity_test():
    # The flag spares GEOS's validity test, so it must never be set on a polygon GEOS
    # finds invalid; and it is set on plain convex rings of either orientation.
    rng = np.random.default_rng(11)
    convex, other = [], []
    for _ in range(200):
        pts = rng.normal(size=(int(rng.integers(3, 30)), 2))
        hull = np.asarray(shapely.convex_hull(shapely.multipoints(pts)).exterior.coords)
        convex.append(hull[:-1] if rng.random() < 0.5 else hull[::-1])  # open, or closed
        other.append(np.vstack([hull[:-1], hull[:-1].mean(axis=0)]))  # a dent: not convex
    ang = np.linspace(0.0, 4.0 * np.pi, 6)[:-1]
    star = np.column_stack([np.cos(ang), np.sin(ang)])  # turns left at every vertex, twice
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    sliver = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1e-13]])
    twice = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])  # a repeated vertex
    nan = np.array([[0.0, 0.0], [1.0, 0.0], [np.nan, 1.0]])
    flags = _one_ring_flags(convex + other + [star, line, sliver, twice, nan])
    assert flags[: len(convex)].all()
    assert not flags[len(convex) :].any()
    rings = [*convex, *other, star, line, sliver, twice, nan]
    with np.errstate(invalid="ignore"):  # the NaN ring (shapely's linearrings warns)
        polys = np.array([shapely.Polygon(r) for r in rings])
    assert shapely.is_valid(polys[flags]).all()
    assert not shapely.is_valid(polys[len(convex) + len(other)])  # the star: GEOS agrees
    # Several parts of one (face, label), or a hole: no flag (GEOS tests those).
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    xy = np.vstack([sq, sq + 3.0, sq, 0.25 + 0.5 * sq[::-1]])
    ring_start = np.array([0, 4, 8, 12, 16], dtype=np.int64)
    ring_poly = np.array([0, 1, 2, 2], dtype=np.int64)
    p_face = np.array([0, 0, 1], dtype=np.int64)
    got = KERNEL.grouped_wkb(xy, ring_start, ring_poly, p_face, np.zeros(3, dtype=np.int64))
    assert list(got[2]) == [0, 2] and not got[3].any()


def test_face_part_sets_are_the_numpy_lines():
    # Random certificates grouped by face, sets of random statuses: the kernel's local
    # ids, rows and starts are what the NumPy lines it replaced computed.
    rng = np.random.default_rng(3)
    for trial in range(50):
        n_rows = int(rng.integers(1, 40))
        status = rng.integers(0, 3, n_rows).astype(np.int64)
        ring_at = np.where(rng.uniform(size=n_rows) < 0.1, -1, 0).astype(np.int64)
        faces = np.sort(rng.choice(100, int(rng.integers(1, 8)), replace=False)).astype(np.int64)
        per = rng.integers(0, 5, len(faces))
        cert_face = np.repeat(faces, per).astype(np.int64)
        sets = rng.integers(-1, n_rows, (len(cert_face), 3)).astype(np.int64)
        local, rows, face_sets, cert_start, unkept = KERNEL.face_part_sets(
            faces, cert_face, sets, status, ring_at, reg.PART
        )
        pos = np.searchsorted(faces, cert_face)
        part = sets >= 0
        part[part] = status[sets[part]] == reg.PART
        key = np.where(part, pos[:, None] * n_rows + np.maximum(sets, 0), -1)
        uniq = np.unique(key[part])
        want_local = np.where(part, np.searchsorted(uniq, key), -1)
        np.testing.assert_array_equal(local, want_local)
        np.testing.assert_array_equal(rows, uniq % n_rows)
        np.testing.assert_array_equal(
            face_sets, np.searchsorted(uniq // n_rows, np.arange(len(faces) + 1))
        )
        np.testing.assert_array_equal(cert_start, np.searchsorted(pos, np.arange(len(faces) + 1)))
        assert unkept == bool((ring_at[sets[part]] < 0).any()), trial
