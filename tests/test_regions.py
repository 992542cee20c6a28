"""Fourth-finger regions: every promise checked by the exact test; coverage; invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
import shapely.affinity
import shapely.errors
import trimesh
from helpers import (
    exact_lifts,
    random_convex_polyhedron,
    random_nonconvex_polyhedron,
    random_rotation,
    sample_in_regions,
    sample_on_faces,
)
from hypothesis import given, settings
from hypothesis import strategies as st

from handgrasp import NotForceClosureError, objects
from handgrasp.exceptions import ContactOffSurfaceError, InvalidArgumentError
from handgrasp.initial import find_initial_grasps
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import contact_regions, initial_contacts

MU = 0.36


def _cases():
    """(label, polyhedron, initial contacts): built-ins and random polyhedra, seeded."""
    out = []
    for name in objects.names():
        poly = objects.get(name)
        for k, g in enumerate(
            find_initial_grasps(poly, MU, np.random.default_rng(1), count=2, check_regions=False)
        ):
            out.append((f"{name}#{k}", poly, g.points))
    rng = np.random.default_rng(7)
    for j in range(4):
        poly = random_convex_polyhedron(rng) if j < 2 else random_nonconvex_polyhedron(rng)
        grasps = find_initial_grasps(poly, MU, rng, count=1, check_regions=False)
        if grasps:
            out.append((f"random{j}", poly, grasps[0].points))
    return out


CASES = _cases()


@pytest.fixture(scope="module")
def region_sets():
    return {label: (poly, contact_regions(poly, c, MU)) for label, poly, c in CASES}


def test_cases_cover_convex_and_non_convex_objects():
    labels = [label for label, _, _ in CASES]
    assert len(labels) >= 14
    assert any(not poly.is_convex for _, poly, _ in CASES)


def test_every_promise_holds_point_by_point(region_sets):
    rng = np.random.default_rng(0)
    checked = 0
    for label, (_poly, rs) in region_sets.items():
        pts, _faces, nrm, lifts = sample_in_regions(rs, rng, per_region=60)
        if not len(pts):
            continue
        exact = exact_lifts(rs.contacts.points, rs.contacts.normals, pts, nrm, MU)
        for k, lift in enumerate(lifts):
            assert len(lift) >= 2
            for c in lift:
                assert exact[k, c], f"{label}: P4={pts[k].tolist()} promised lift {lift}, {c} fails"
        checked += len(pts)
    assert checked >= 3000


def test_lift_at_agrees_with_region_membership(region_sets):
    _poly, rs = region_sets["box#0"]
    rng = np.random.default_rng(1)
    pts, faces, _, lifts = sample_in_regions(rs, rng, per_region=20)
    got = rs.lift_at(pts, faces)
    for promised, union in zip(lifts, got, strict=True):
        assert set(promised) <= set(union)


def _coverage(poly, rs, seed, n=8000):
    """Share of valid P4 (>= 2 liftable initial contacts) inside some region,
    excluding the band of width 2 * tolerance along region boundaries."""
    pts, faces, nrm = sample_on_faces(poly, np.random.default_rng(seed), n)
    exact = exact_lifts(rs.contacts.points, rs.contacts.normals, pts, nrm, MU)
    valid = exact.sum(axis=1) >= 2
    lifts = rs.lift_at(pts, faces)
    covered = np.array([len(lift) >= 2 for lift in lifts])
    band = np.zeros(len(pts), dtype=bool)
    for k in np.flatnonzero(valid & ~covered):
        face = poly.faces[faces[k]]
        uv = face.to_plane(pts[k])[0]
        for region in rs.regions:
            if (
                region.face == faces[k]
                and region.polygon.distance(shapely.Point(uv)) <= 2 * rs.tolerance
            ):
                band[k] = True
                break
    counted = valid & ~band
    return (covered & counted).sum() / max(counted.sum(), 1), int(counted.sum())


def test_coverage_of_valid_fourth_contacts(region_sets):
    shares, weights = [], []
    lines = []
    for label, (poly, rs) in region_sets.items():
        share, n_valid = _coverage(poly, rs, seed=2)
        paper = contact_regions(poly, rs.contacts.points, MU, completion=False)
        paper_share, _ = _coverage(poly, paper, seed=2)
        lines.append(
            f"{label:14s} valid {n_valid:5d}  paper {paper_share:6.1%}  +completion {share:6.1%}"
        )
        if n_valid:
            shares.append(share)
            weights.append(n_valid)
            # The completion only adds regions.
            assert share >= paper_share - 0.01, label
    print("\n".join(lines))
    overall = float(np.average(shares, weights=weights))
    assert overall >= 0.97, "\n".join(lines)
    assert np.median(shares) >= 0.99, "\n".join(lines)


def test_paper_regions_carry_cases_and_completion_none(region_sets):
    for _, (_, rs) in region_sets.items():
        for r in rs.regions:
            if r.source == "paper":
                assert r.case in {"3.1", "3.2", "3.3", "3.4"}
            else:
                assert r.source == "completion" and r.case is None
            assert r.area > 0 and r.lift in {(0, 1), (0, 2), (1, 2), (0, 1, 2)}


def test_regions_lie_inside_their_faces(region_sets):
    for _, (poly, rs) in region_sets.items():
        for r in rs.regions:
            face_poly = poly.faces[r.face].polygon
            # (Not `difference(face).area`: GEOS mis-computes overlays of a
            # polygon sharing a vertex with, and touching an edge of, the face.)
            assert face_poly.buffer(1e-9 * poly.size).covers(r.polygon)


def test_json_document(region_sets):
    poly, rs = region_sets["frame#0"]
    doc = rs.to_json()
    assert doc["schema"] == "handgrasp.regions/1"
    assert doc["object"] == {"source": "builtin:frame", "scale": 1.0, "n_faces": 10}
    assert len(doc["contacts"]) == 3 and doc["mu"] == MU
    for reg in doc["regions"]:
        face = poly.faces[reg["face"]]
        for pg in reg["polygons"]:
            ext = np.array(pg["exterior"])
            np.testing.assert_allclose(ext @ face.normal, face.offset, atol=1e-9)
        assert reg["area"] > 0


def test_non_force_closure_initial_grasp_is_an_error():
    box = objects.get("box")
    with pytest.raises(NotForceClosureError, match="not force closure"):
        contact_regions(box, [[0.0, 0, 0.025], [0.01, 0, 0.025], [0, 0.01, 0.025]], MU)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(0.2, 5.0))
def test_regions_invariant_under_rigid_motion_and_scaling(seed, scale):
    rng = np.random.default_rng(seed)
    base = objects.get("box")
    grasp = find_initial_grasps(base, MU, rng, count=1, check_regions=False)[0]
    rot, shift = random_rotation(rng), rng.normal(size=3) * 0.1
    mesh = base.mesh.copy()
    tf = np.eye(4)
    tf[:3, :3] = scale * rot
    tf[:3, 3] = shift
    mesh.apply_transform(tf)
    moved = Polyhedron.from_trimesh(mesh)
    r0 = contact_regions(base, grasp.points, MU)
    r1 = contact_regions(moved, scale * grasp.points @ rot.T + shift, MU)

    def areas(rs):
        out: dict[tuple[int, ...], float] = {}
        for r in rs.regions:
            out[r.lift] = out.get(r.lift, 0.0) + r.area
        return out

    a0, a1 = areas(r0), areas(r1)
    total = sum(a0.values())
    # Per lift set the areas agree up to the approximation band (perimeter x tolerance).
    bound = 4 * r0.tolerance * sum(r.polygon.length for r in r0.regions) + 1e-12
    for lift in set(a0) | set(a1):
        assert math.isclose(a1.get(lift, 0.0) / scale**2, a0.get(lift, 0.0), abs_tol=bound), (
            lift,
            a0,
            a1,
            total,
        )


def test_small_paper_region_is_found():
    """A paper region smaller than a coarse face sample grid used to be dropped
    (frustum14, face 7): the oracle says (P1, P0, X) and (P1, P2, X) are FC."""
    poly = objects.get("frustum14")
    grasp = [[0.01303, 0.01362, -0.03], [-0.02118, -0.02188, -0.00681], [0.0123, 0.01008, 0.03]]
    x = np.array([[0.02752781, 0.01060752, 0.0008661]])
    rs = contact_regions(poly, grasp, MU, completion=False)
    exact = exact_lifts(rs.contacts.points, rs.contacts.normals, x, poly.normals[[7]], MU)[0]
    assert exact.tolist() == [True, False, True]
    assert rs.lift_at(x, [7]) == [(0, 2)]


def test_contacts_keep_the_face_they_were_chosen_on():
    box = objects.get("box")
    top = int(np.argmax(box.normals[:, 2]))
    side = int(np.argmax(box.normals[:, 0]))
    bottom = int(np.argmin(box.normals[:, 2]))
    # A point on the edge between the top and the +x side: a bare snap picks one.
    pts = [[0.04, 0.0, 0.025], [-0.01, 0.01, -0.025], [0.0, -0.01, 0.025]]
    given = initial_contacts(box, pts, [side, bottom, top])
    assert given.faces.tolist() == [side, bottom, top]
    np.testing.assert_allclose(given.normals, box.normals[[side, bottom, top]])
    other = initial_contacts(box, pts, [top, bottom, top])
    assert other.faces[0] == top
    with pytest.raises(ContactOffSurfaceError):
        initial_contacts(box, pts, [bottom, bottom, top])  # not on the bottom face
    with pytest.raises(InvalidArgumentError, match="face indices"):
        initial_contacts(box, pts, [0, 1, 99])


def test_contacts_on_given_faces_are_the_same_on_both_paths(monkeypatch):
    """The compiled projection onto given faces is the NumPy one: points and normals bit
    for bit, the distance to the face polygon GEOS's up to rounding; points just off
    their face (in the plane or along the normal, inside the tolerance) pass and points
    beyond it fail, on both paths."""
    rng = np.random.default_rng(5)
    passed = 0
    for name in ("frame", "l_block", "pentakis60"):
        poly = objects.get(name)
        fa = poly.face_arrays
        tol = poly.contact_tolerance
        for trial in range(40):
            faces = rng.integers(0, poly.n_faces, 3)
            pts = np.empty((3, 3))
            for i, f in enumerate(faces):
                ring = fa.ring_points[fa.ring_start[f] : fa.ring_start[f + 1]]
                k = rng.integers(len(ring))
                edge = ring[k] + rng.random() * (ring[(k + 1) % len(ring)] - ring[k])
                side = rng.normal(size=3)
                side -= (side @ fa.normals[f]) * fa.normals[f]  # in the face's plane
                side *= rng.uniform(0.0, 0.6) * tol / np.linalg.norm(side)
                far = 3.0 if trial % 10 == 9 and i == 0 else rng.uniform(-0.6, 0.6)
                pts[i] = edge + side + far * tol * fa.normals[f]  # near the face's edge
            got = []
            for jit in ("1", "0"):
                monkeypatch.setenv("HANDGRASP_JIT", jit)
                try:
                    got.append(initial_contacts(poly, pts, faces))
                except ContactOffSurfaceError as e:
                    got.append((e.index,))
            if trial % 10 == 9:
                assert got[0] == got[1] == (0,)  # contact 0 is 3 tolerances off: refused
                continue
            fast, slow = got
            assert fast.points.tobytes() == slow.points.tobytes()
            assert fast.normals.tobytes() == slow.normals.tobytes()
            assert fast.faces.tolist() == slow.faces.tolist()
            atol = 1e-12 * poly.size
            np.testing.assert_allclose(fast.distances, slow.distances, rtol=0, atol=atol)
            passed += 1
    assert passed == 108


def test_initial_grasps_pass_their_faces_to_the_regions():
    poly = objects.get("l_block")
    grasp = find_initial_grasps(poly, MU, np.random.default_rng(4), count=1, check_regions=False)[0]
    rs = contact_regions(poly, grasp, MU)
    assert rs.contacts.faces.tolist() == grasp.faces.tolist()
    same = contact_regions(poly, grasp.points, MU, faces=grasp.faces)
    assert [(r.face, r.lift, r.area) for r in rs.regions] == [
        (r.face, r.lift, r.area) for r in same.regions
    ]


def test_patches_join_regions_of_adjacent_faces_with_one_lift_set():
    sphere = Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=3, radius=0.06))
    grasp = find_initial_grasps(sphere, MU, np.random.default_rng(0), count=1, check_regions=False)
    rs = contact_regions(sphere, grasp[0], MU)
    patches = rs.patches()
    assert len(rs.regions) > 100 and len(patches) < len(rs.regions) / 10
    adjacent = {tuple(e) for e in sphere.face_arrays.adjacency.tolist()}
    areas = np.array([p.area for p in patches])
    # Largest first (areas equal up to rounding keep the order of their first regions).
    assert np.all(areas[1:] <= areas[:-1] * (1 + 1e-9))
    for p in patches:
        assert {rs.regions[k].lift for k in p.regions} == {p.lift}
        # The patch's faces are connected through shared edges.
        faces = set(p.faces)
        seen, todo = {p.faces[0]}, [p.faces[0]]
        while todo:
            f = todo.pop()
            for g in faces - seen:
                if (min(f, g), max(f, g)) in adjacent:
                    seen.add(g)
                    todo.append(g)
        assert seen == faces
    doc = rs.to_json()
    assert {r["patch"] for r in doc["regions"]} == {p.id for p in patches}


def test_patches_of_equal_area_are_numbered_by_their_first_region_not_by_rounding():
    """Patches are numbered largest first; two whose areas differ by rounding only
    (here a relative 1e-13, as the compiled and NumPy paths can) keep the order of
    their first regions whichever is the larger, while a real difference ranks."""
    from handgrasp import regions as reg

    poly = objects.get("box")
    fa = poly.face_arrays
    adjacent = {tuple(e) for e in fa.adjacency.tolist()}
    a, b = next(
        (i, j) for i in range(poly.n_faces) for j in range(i + 1, poly.n_faces)
        if (i, j) not in adjacent and abs(fa.areas[i] - fa.areas[j]) < 1e-12 * fa.areas[i]
    )  # fmt: skip
    c = next(k for k in range(poly.n_faces) if k not in (a, b) and fa.areas[k] < 0.9 * fa.areas[a])

    def region(face, scale, lift=(0, 1)):
        g = shapely.affinity.scale(fa.polygons[face], scale, scale)
        return reg.Region(face, lift, "completion", None, g)

    for s_a, s_b in ((1.0 + 1e-13, 1.0), (1.0, 1.0 + 1e-13)):
        got = reg._with_patches(fa, [region(a, s_a), region(b, s_b)])
        assert [r.patch for r in got] == [0, 1]
    # A real difference in area ranks the larger first.
    got = reg._with_patches(fa, [region(a, 0.5), region(b, 1.0)])
    assert [r.patch for r in got] == [1, 0]
    got = reg._with_patches(fa, [region(c, 1.0), region(a, 1.0, (0, 2))])
    assert [r.patch for r in got] == [1, 0]


def test_json_polygons_batch_matches_per_region_including_holes(region_sets):
    from dataclasses import replace

    _poly, rs = region_sets["frame#0"]
    ring = shapely.Polygon([(-0.02, -0.02), (0.02, -0.02), (0.02, 0.02), (-0.02, 0.02)])
    holed = ring.difference(shapely.Point(0.0, 0.0).buffer(0.005))
    two = shapely.MultiPolygon([holed, shapely.box(0.03, 0.03, 0.04, 0.04)])
    extra = replace(rs.regions[0], polygon=two)
    rs2 = replace(rs, regions=(*rs.regions, extra))
    batch = rs2.to_json()["regions"]
    assert len(batch) == len(rs2.regions)
    for doc, region in zip(batch, rs2.regions, strict=True):
        single = rs2.polygons_3d(region)
        assert len(doc["polygons"]) == len(single)
        for a, b in zip(doc["polygons"], single, strict=True):
            np.testing.assert_allclose(a["exterior"], b["exterior"], atol=1e-15)
            assert len(a["holes"]) == len(b["holes"])
            for ha, hb in zip(a["holes"], b["holes"], strict=True):
                np.testing.assert_allclose(ha, hb, atol=1e-15)
    assert len(batch[-1]["polygons"]) == 2 and len(batch[-1]["polygons"][0]["holes"]) == 1


def test_json_rings_have_no_repeated_vertex_or_degenerate_ring(region_sets):
    # Vertices a hair apart in the plane can map onto one 3-D point (seen on the three
    # overlapping boxes of test_multibody); repeated ones do. The JSON drops the repeat,
    # and a ring left with fewer than 3 vertices (here a hole, then a whole polygon).
    from dataclasses import replace

    _poly, rs = region_sets["frame#0"]
    outer = [(-0.02, -0.02), (-0.02, -0.02), (0.02, -0.02), (0.02, 0.02), (-0.02, 0.02)]
    sliver = [(0.0, 0.0), (0.001, 0.0), (0.001, 0.0)]
    repeated = shapely.Polygon(outer, [sliver])
    flat = shapely.Polygon([(0.03, 0.03), (0.031, 0.03), (0.031, 0.03)])
    extra = replace(rs.regions[0], polygon=shapely.MultiPolygon([repeated, flat]))
    rs2 = replace(rs, regions=(*rs.regions, extra))
    batch = rs2.to_json()["regions"]
    for doc, region in zip(batch, rs2.regions, strict=True):
        single = rs2.polygons_3d(region)
        assert [len(p["holes"]) for p in doc["polygons"]] == [len(p["holes"]) for p in single]
        for a, b in zip(doc["polygons"], single, strict=True):
            rings_b = [b["exterior"], *b["holes"]]
            for ra, rb in zip([a["exterior"], *a["holes"]], rings_b, strict=True):
                np.testing.assert_allclose(ra, rb, atol=1e-15)
        for piece in doc["polygons"]:
            for ring in [piece["exterior"], *piece["holes"]]:
                xyz = np.asarray(ring)
                assert len(xyz) >= 3
                assert np.linalg.norm(xyz - np.roll(xyz, 1, axis=0), axis=1).min() > 0
    (piece,) = batch[-1]["polygons"]
    assert len(piece["exterior"]) == 4 and piece["holes"] == []


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_regions_of_chosen_faces_are_those_of_all_faces_there(seed):
    """``only=`` computes the same regions on the faces it names, and none elsewhere."""
    base = objects.get("pentakis60")
    poly = Polyhedron.from_trimesh(base.mesh, scale=2.5, source=base.source)
    grasp = find_initial_grasps(poly, 0.36, rng=np.random.default_rng(seed), count=1)[0]
    full = contact_regions(poly, grasp, 0.36)
    rng = np.random.default_rng(seed)
    faces_with = sorted({r.face for r in full.regions})
    chosen = set(rng.choice(faces_with, size=max(1, len(faces_with) // 2), replace=False).tolist())
    chosen |= set(rng.choice(poly.n_faces, size=10, replace=False).tolist())
    part = contact_regions(poly, grasp, 0.36, only=sorted(chosen))
    assert {r.face for r in part.regions} <= chosen

    def by_face_lift(rs):
        out = {}
        for r in rs.regions:
            key = (r.face, r.lift, r.source)
            out[key] = out.get(key, 0.0) + r.area
        return out

    want = {k: v for k, v in by_face_lift(full).items() if k[0] in chosen}
    got = by_face_lift(part)
    assert set(got) == set(want)
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-9, abs=1e-12)
    with pytest.raises(InvalidArgumentError):
        contact_regions(poly, grasp, 0.36, only=[poly.n_faces])


def _no_overlay(self, faces, *args):
    """``_Assembly._convex_face_regions`` that leaves every face to ``_decompose``."""
    from handgrasp import regions as reg

    return reg._NO_BLOCK, faces


def _region_keys(rs):
    return [(r.face, r.lift, r.source, r.case) for r in rs.regions]


def test_compiled_clipping_gives_the_geos_regions_and_geos_redoes_faces_it_rejects(monkeypatch):
    """With the compiled convex clip the regions are GEOS's (to rounding); a face whose
    overlay GEOS rejects is decomposed again from GEOS-clipped pieces alone."""
    from handgrasp import region_sets as rs
    from handgrasp import regions as reg

    if not rs.convex_kernel_available():
        pytest.skip("numba is not installed: only the GEOS path exists")
    poly = objects.get("pentakis60")
    g = find_initial_grasps(poly, MU, np.random.default_rng(1), count=1, check_regions=False)[0]
    fast = contact_regions(poly, g, MU)
    real_clip, real_decompose = rs.clip_by_convex, reg._decompose
    with monkeypatch.context() as m:
        m.setattr(rs, "clip_by_convex", lambda a, b, c, jit=None: real_clip(a, b, c, jit=False))
        m.setattr(rs, "convex_kernel_available", lambda: False)
        geos = contact_regions(poly, g, MU)
    calls = {"quick": 0}

    def refuses_quick(*args):
        if args[-1]:
            calls["quick"] += 1
            raise shapely.errors.GEOSException("TopologyException: found non-noded intersection")
        return real_decompose(*args)

    monkeypatch.setattr(reg, "_decompose", refuses_quick)
    # The compiled overlay of convex faces off: they go to _decompose.
    monkeypatch.setattr(reg._Assembly, "_convex_face_regions", _no_overlay)
    redone = contact_regions(poly, g, MU)
    assert calls["quick"] >= 10
    # Overlays of two polygons equal to rounding are unreliable in GEOS, and equal
    # sets may come as different rings: compare areas and membership of points
    # farther than rounding from either boundary.
    rng = np.random.default_rng(5)
    for got in (fast, redone):
        assert _region_keys(got) == _region_keys(geos)
        _assert_same_polygons(poly, got, geos, rng, 300)


def _assert_same_polygons(poly, got, ref, rng, n: int) -> None:
    """Equal areas, and the same membership of ``n`` random points per region that lie
    farther than rounding from either boundary."""
    fa = poly.face_arrays
    for a, b in zip(got.regions, ref.regions, strict=True):
        assert a.area == pytest.approx(b.area, rel=1e-9)
        lo, hi = fa.bounds[a.face, :2], fa.bounds[a.face, 2:]
        uv = lo + rng.random((n, 2)) * (hi - lo)
        pts = shapely.points(uv)
        clear = np.minimum(
            shapely.distance(a.polygon.boundary, pts), shapely.distance(b.polygon.boundary, pts)
        ) > (1e-9 * poly.size)
        np.testing.assert_array_equal(
            shapely.contains_xy(a.polygon, uv[clear, 0], uv[clear, 1]),
            shapely.contains_xy(b.polygon, uv[clear, 0], uv[clear, 1]),
        )


@pytest.mark.parametrize("jit", ["1", "0"])
@pytest.mark.parametrize("completion", [True, False])
def test_faces_of_two_pieces_done_in_one_batch_match_the_general_decomposition(
    monkeypatch, jit, completion
):
    """Faces whose pieces are two polygons of two triples skip ``_decompose``: the batch
    gives the same regions (faces, lift sets, sources, cases, areas, points inside)."""
    from handgrasp import regions as reg

    monkeypatch.setenv("HANDGRASP_JIT", jit)
    # Both sources on such faces (random0: paper regions with the completion on).
    labels = ("pentakis60#0", "pentakis60#1", "prism#0", "random0", "random1")
    fa_cases = [(p, c) for label, p, c in CASES if label in labels]
    assert len(fa_cases) == len(labels)
    calls = {"pair": 0, "whole": 0}
    real_pairs = reg._Assembly._pair_faces
    # The GEOS path (the compiled overlay takes convex faces, pair faces too, first).
    monkeypatch.setattr(reg._Assembly, "_convex_face_regions", _no_overlay)

    def counted(self, idx, geoms, starts, ends):
        got = real_pairs(self, idx, geoms, starts, ends)
        calls["pair"] += int(got.sum())
        first = idx[starts[got]]
        calls["whole"] += int((self.whole[first] | self.whole[idx[starts[got] + 1]]).sum())
        return got

    for poly, c in fa_cases:
        with monkeypatch.context() as m:
            m.setattr(reg._Assembly, "_pair_faces", counted)
            fast = contact_regions(poly, c, MU, completion=completion)
        with monkeypatch.context() as m:
            m.setattr(
                reg._Assembly,
                "_pair_faces",
                lambda self, idx, geoms, starts, ends: np.zeros(len(starts), dtype=bool),
            )
            slow = contact_regions(poly, c, MU, completion=completion)
        assert _region_keys(fast) == _region_keys(slow)
        assert [r.patch for r in fast.regions] == [r.patch for r in slow.regions]
        _assert_same_polygons(poly, fast, slow, np.random.default_rng(3), 200)
    # The batch did take faces (on pentakis60 most crossed faces have two pieces),
    # with the completion some with one piece the whole face (the region is then
    # the other piece; those pieces are completion certificates).
    assert calls["pair"] >= 10
    if completion:
        assert calls["whole"] >= 5, calls


@pytest.mark.parametrize("jit", ["1", "0"])
def test_small_graph_components_number_like_scipy(monkeypatch, jit):
    """The union-finds used for the patches (compiled, and in Python for few regions)
    label components as scipy's connected_components does (numbered by their
    lowest node)."""
    monkeypatch.setenv("HANDGRASP_JIT", jit)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from handgrasp import regions as reg

    rng = np.random.default_rng(4)
    sizes = set()
    for _ in range(200):
        n = int(rng.integers(1, 60))
        m = int(rng.integers(0, 2 * n))
        s, d = rng.integers(0, n, m), rng.integers(0, n, m)
        want = connected_components(coo_matrix((np.ones(m), (s, d)), shape=(n, n)), directed=False)[
            1
        ]
        np.testing.assert_array_equal(reg._components(n, s, d), want)
        sizes.add(int(want.max()) + 1 if n else 0)
    # Graphs with one component, with many and in between were compared.
    assert 1 in sizes and max(sizes) > 20 and len(sizes) > 20
    for n in (3000, 20000):  # above the Python union-find's size (scipy without numba)
        s, d = rng.integers(0, n, n), rng.integers(0, n, n)
        want = connected_components(coo_matrix((np.ones(n), (s, d)), shape=(n, n)), directed=False)
        np.testing.assert_array_equal(reg._components(n, s, d), want[1])
        assert 10 < want[0] < n


def _same_regions(got, want) -> None:
    """The same regions: keys, patches and the very polygons (coordinates and order)."""
    assert _region_keys(got) == _region_keys(want)
    assert [r.patch for r in got.regions] == [r.patch for r in want.regions]
    for a, b in zip(got.regions, want.regions, strict=True):
        assert a.polygon.geom_type == b.polygon.geom_type
        assert a.polygon.equals_exact(b.polygon, 0.0)


@pytest.mark.parametrize("jit", ["1", "0"])
@pytest.mark.parametrize("completion", [True, False])
def test_batched_decomposition_gives_the_per_face_regions(monkeypatch, jit, completion):
    """Crossed faces decomposed in one batch (``_decompose_batch``) get the very regions
    the per-face ``_decompose`` gives them, convex and non-convex objects."""
    from handgrasp import regions as reg

    monkeypatch.setenv("HANDGRASP_JIT", jit)
    labels = ("pentakis60#0", "pentakis60#1", "frustum14#0", "l_block#1", "random1", "random2")
    cases = [(p, c) for label, p, c in CASES if label in labels]
    assert len(cases) == len(labels)
    real = reg._decompose_batch
    batched = {"faces": 0}

    def counted(wholes, *args):
        batched["faces"] += len(wholes)
        return real(wholes, *args)

    # The GEOS decomposition's two forms (the compiled overlay of convex faces off).
    monkeypatch.setattr(reg._Assembly, "_convex_face_regions", _no_overlay)
    for poly, c in cases:
        with monkeypatch.context() as m:
            m.setattr(reg, "_BATCH_FACES", 1)
            m.setattr(reg, "_decompose_batch", counted)
            batch = contact_regions(poly, c, MU, completion=completion)
        with monkeypatch.context() as m:
            m.setattr(reg, "_BATCH_FACES", 10**9)
            one_by_one = contact_regions(poly, c, MU, completion=completion)
        _same_regions(batch, one_by_one)
    assert batched["faces"] >= 10


def test_a_batch_geos_rejects_is_redone_face_by_face(monkeypatch):
    """When an overlay of the batch fails in GEOS, every face of it is decomposed on its
    own (with its own GEOS fallback): the same regions."""
    from handgrasp import regions as reg

    poly, c = next((p, c) for label, p, c in CASES if label == "pentakis60#0")
    monkeypatch.setattr(reg, "_BATCH_FACES", 1)
    monkeypatch.setattr(reg._Assembly, "_convex_face_regions", _no_overlay)
    want = contact_regions(poly, c, MU)
    calls = {"batch": 0}

    def fails(*args):
        calls["batch"] += 1
        raise shapely.errors.GEOSException("TopologyException: found non-noded intersection")

    monkeypatch.setattr(reg, "_decompose_batch", fails)
    got = contact_regions(poly, c, MU)
    assert calls["batch"] == 1
    _same_regions(got, want)


def test_vectorised_cleaning_equals_the_per_geometry_one():
    """``_clean_all`` keeps what ``_clean`` keeps of each geometry: Polygons above the
    area, the Polygon parts above it of multi-part results, nothing of lines or points."""
    from handgrasp import regions as reg

    rng = np.random.default_rng(11)
    geoms = [shapely.Polygon(), shapely.LineString([(0, 0), (1, 1)]), shapely.Point(0, 0)]
    for _ in range(150):
        x0, y0 = rng.random(2)
        a = shapely.box(x0, y0, x0 + rng.random(), y0 + rng.random())
        x1, y1 = rng.random(2)
        b = shapely.box(x1, y1, x1 + 0.3 * rng.random(), y1 + 0.3 * rng.random())
        edge = shapely.box(a.bounds[2], y0, a.bounds[2] + 0.2, y0 + 0.2)  # touches a
        geoms += [a.difference(b), a.intersection(b), a.intersection(edge)]
        geoms.append(shapely.GeometryCollection([b, shapely.LineString([(0, 0), (x1, y1)])]))
        geoms.append(a.difference(shapely.box(x0 + 0.1, y0 - 1, x0 + 0.1 + 1e-3, y0 + 3)))
    arr = np.array(geoms, dtype=object)
    min_area = float(np.median(shapely.area(arr[shapely.area(arr) > 0]))) / 20
    got = reg._clean_all(arr, min_area)
    kinds = set()
    for g, x in zip(geoms, got, strict=True):
        want = reg._clean(g, min_area)
        assert x.is_empty == want.is_empty
        if not want.is_empty:
            assert x.geom_type == want.geom_type and x.equals_exact(want, 0.0)
            kinds.add(want.geom_type)
    # Kept single Polygons and MultiPolygons, dropped some: every branch ran.
    assert kinds == {"Polygon", "MultiPolygon"}
    assert sum(x.is_empty for x in got) > 20


def _region_rows(rs):
    return [(r.face, r.lift, r.source, r.case, r.patch, shapely.to_wkb(r.polygon)) for r in rs]


@pytest.mark.parametrize("completion", [True, False])
def test_faces_that_cannot_hold_a_region_are_skipped_without_changing_any(monkeypatch, completion):
    """The construction skips the polygons and chains of faces its optimistic test
    (_Assembly._open_faces) rules out; with every face kept open the regions are
    the same polygon for polygon (WKB), on a fine curved mesh and built-ins."""
    from handgrasp import regions as reg

    cases = [
        Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=2, radius=0.05)),
        Polyhedron.from_trimesh(trimesh.creation.capsule(height=0.08, radius=0.02, count=[8, 8])),
        objects.get("pentakis60"),
        objects.get("frame"),
    ]
    skipped = 0
    for poly in cases:
        for g in find_initial_grasps(
            poly, MU, np.random.default_rng(2), count=2, check_regions=False
        ):
            got = contact_regions(poly, g, MU, completion=completion)
            real = reg._Assembly._open_faces
            with monkeypatch.context() as m:

                def every_face(self, real=real):
                    nonlocal skipped
                    skipped += int((~real(self)).sum())
                    return np.ones(len(self.fa.normals), dtype=bool)

                m.setattr(reg._Assembly, "_open_faces", every_face)
                want = contact_regions(poly, g, MU, completion=completion)
            assert _region_rows(got.regions) == _region_rows(want.regions)
            assert got.initial_margin == want.initial_margin
    assert skipped > 0  # the test rules faces out on these cases


def test_status_tables_equal_the_numpy_reductions_they_replace():
    """The certificate and face status tables (least status per certificate, greatest
    per key, the unique faces and their inverse) equal ``min(axis=1)``,
    ``np.maximum.at`` and ``np.unique`` on random statuses, unused slots and
    repeated keys included."""
    from handgrasp import regions as reg
    from handgrasp.region_sets import FULL, OUT, PART

    rng = np.random.default_rng(11)
    seen_unused = seen_empty = 0
    for _ in range(300):
        n_sets, n_certs, n = (int(x) for x in rng.integers(1, 80, 3))
        status = rng.choice([OUT, PART, FULL], n_sets)
        sets = rng.integers(-1, n_sets, (n_certs, 3))
        want = np.where(sets >= 0, status[np.maximum(sets, 0)], FULL).min(axis=1)
        got = reg._least_status(status, sets)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
        seen_unused += int((sets < 0).any())

        key = rng.integers(0, n, n_certs)
        st = rng.choice([OUT, PART, FULL], n_certs)
        want = np.zeros(n, dtype=int)
        np.maximum.at(want, key, st)
        got = reg._greatest_status(n, key, st)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
        seen_empty += int(len(np.unique(key)) < n)

        faces = rng.integers(0, n, int(rng.integers(1, 200)))
        u_want, inv_want = np.unique(faces, return_inverse=True)
        u_got, inv_got = reg._unique_indices(n, faces)
        np.testing.assert_array_equal(u_got, u_want)
        np.testing.assert_array_equal(inv_got, inv_want)
    assert seen_unused > 200 and seen_empty > 100


def test_compiled_chain_tests_give_the_numpy_coverage_and_pair_tests(monkeypatch):
    """The chain selection's coverage and (chain, sample) tests compiled in two kernels
    (``_Assembly._chain_tests_compiled``) give the very booleans of the NumPy steps
    (pair arrays, ``in_convex_rings``, ``_chain_sample_tests``) on built-ins and a curved
    mesh, chains kept or not, and so the same regions, polygon for polygon (WKB)."""
    from handgrasp import regions as reg

    if reg.compiled("_sets_jit") is None:
        pytest.skip("numba is not installed: only the NumPy steps exist")
    cases = [objects.get(name) for name in ("pentakis60", "box", "frame", "l_block")]
    cases.append(
        Polyhedron.from_trimesh(trimesh.creation.capsule(height=0.08, radius=0.02, count=[8, 8]))
    )
    fused: list[tuple[np.ndarray, ...]] = []
    plain: list[tuple[np.ndarray, ...]] = []
    real_fused, real_plain = reg._Assembly._chain_tests_compiled, reg._chain_sample_tests

    def record_fused(self, *args):
        fused.append(real_fused(self, *args))
        return fused[-1]

    def record_plain(*args):
        plain.append(real_plain(*args))
        return plain[-1]

    monkeypatch.setattr(reg._Assembly, "_chain_tests_compiled", record_fused)
    monkeypatch.setattr(reg, "_chain_sample_tests", record_plain)
    # Both runs decompose with GEOS (``compiled`` off also turns the overlay off).
    monkeypatch.setattr(reg._Assembly, "_convex_face_regions", _no_overlay)
    kept = inside = 0
    for poly in cases:
        for g in find_initial_grasps(
            poly, MU, np.random.default_rng(3), count=2, check_regions=False
        ):
            got = contact_regions(poly, g, MU)
            with monkeypatch.context() as m:
                m.setattr(reg, "compiled", lambda name: None)
                want = contact_regions(poly, g, MU)
            assert _region_rows(got.regions) == _region_rows(want.regions)
            kept += sum(r.source == "completion" for r in got.regions)
    assert len(fused) == len(plain) > 5
    for a, b in zip(fused, plain, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
        inside += int(a[1].sum())
    # Pairs inside chains were found (chains kept), and tested pairs that were not.
    assert inside > 0 and kept > 0
