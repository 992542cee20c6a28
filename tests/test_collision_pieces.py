"""Convex pieces of non-convex obstacles: flat decomposition pieces are dropped."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from handgrasp import objects
from handgrasp.ik.collision import _solid_hull_points, object_geometry
from handgrasp.polyhedron import Polyhedron
from tests.ik_fixtures import random_configurations


def test_flat_points_have_no_solid_hull():
    rng = np.random.default_rng(0)
    flat = np.c_[rng.uniform(-1, 1, (12, 2)), np.zeros(12)]
    assert _solid_hull_points(flat) is None
    assert _solid_hull_points(flat[:3]) is None  # fewer than four points
    # a sliver 1e-4 of its size thick still counts as flat (volume <= 1e-9 size^3)
    sliver = flat.copy()
    sliver[0, 2] = 1e-10
    assert _solid_hull_points(sliver) is None


def test_solid_hull_keeps_the_hull_vertices_only():
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    inner = np.array([[0.5, 0.5, 0.5], [0.2, 0.3, 0.4]])
    got = _solid_hull_points(np.vstack([cube, inner]))
    assert got is not None
    assert sorted(map(tuple, got)) == sorted(map(tuple, cube))


@pytest.mark.parametrize("scale", [1.0, 1.5])
def test_frame_decomposition_pieces_are_solid(scale):
    # V-HACD returns zero-thickness pieces for the frame; coal's hull builder
    # used to crash (segmentation fault) on them at scale 1.5.
    base = objects.get("frame")
    poly = Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)
    geo = object_geometry(poly.mesh)
    assert not geo.convex and len(geo.pieces) == len(geo.vertices) > 1
    size = float(np.ptp(poly.mesh.vertices, axis=0).max())
    for part in geo.vertices:
        assert ConvexHull(part).volume > 1e-9 * size**3
    # the pieces still cover the object: its volume within the sum of theirs
    total = sum(ConvexHull(p).volume for p in geo.vertices)
    assert total >= 0.95 * poly.mesh.volume


def test_broad_phase_reports_what_measuring_every_pair_reports():
    # distances(gdata, within) measures only the pairs whose bounding spheres
    # come closer than ``within``; the near pairs reported must be those of
    # measuring every pair (one computeDistances call), on a 64-piece V-HACD
    # object, for random hand configurations around it.
    import pinocchio as pin

    from handgrasp.ik.collision import CollisionChecker
    from handgrasp.ik.pinocchio_backend import PinocchioHandModel
    from tests.ik_fixtures import hand

    base = objects.get("frame")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    pm = PinocchioHandModel.for_hand(hand())
    checker = CollisionChecker.for_hand(hand(), pm.model, poly.mesh)
    data = pm.model.createData()
    rng = np.random.default_rng(3)
    culled = 0
    for _ in range(12):
        q = pin.neutral(pm.model)
        q[:3] = np.asarray(poly.mesh.centroid) + rng.uniform(-0.06, 0.06, 3)
        q[3:7] = pin.Quaternion(*rng.normal(size=4)).normalized().coeffs()
        q[7:] = rng.uniform(pm.lower, pm.upper)
        pin.forwardKinematics(pm.model, data, q)
        for margin in (0.0, 2e-3, 0.05):
            every = checker.geometry_model.createData()
            checker.update(pm.model, data, every)
            exact = checker.distances(every).copy()  # within=inf: all pairs, one call
            want = checker.hand_object(every, margin) + checker.finger_finger(every, margin)
            broad = checker.create_data()
            checker.update(pm.model, data, broad)
            got = checker.hand_object(broad, margin) + checker.finger_finger(broad, margin)
            assert [(p.name, p.distance) for p in got] == [(p.name, p.distance) for p in want]
            for p, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(p.point, w.point)
            bounds = checker.lower_bounds(broad)
            assert np.all(bounds <= exact + 1e-9)  # a lower bound of every distance
            culled += int(np.sum(bounds >= margin))
    assert culled > 0  # the broad phase did leave pairs out


def test_the_shared_geometry_data_measures_like_a_new_one_whatever_came_before():
    # create_data hands out one GeometryData per checker with coal's cached GJK
    # guess off: after any other configurations it gives the distances a new
    # GeometryData gives (bit for bit), so solves do not depend on earlier ones.
    import pinocchio as pin

    from handgrasp.ik.collision import CollisionChecker
    from handgrasp.ik.pinocchio_backend import PinocchioHandModel
    from tests.ik_fixtures import hand

    base = objects.get("frame")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    pm = PinocchioHandModel.for_hand(hand())
    checker = CollisionChecker.for_hand(hand(), pm.model, poly.mesh)
    shared = checker.create_data()
    assert checker.create_data() is shared
    data = pm.model.createData()
    rng = np.random.default_rng(5)
    for _ in range(12):
        q = pin.neutral(pm.model)
        q[:3] = np.asarray(poly.mesh.centroid) + rng.uniform(-0.06, 0.06, 3)
        q[3:7] = pin.Quaternion(*rng.normal(size=4)).normalized().coeffs()
        q[7:] = rng.uniform(pm.lower, pm.upper)
        pin.forwardKinematics(pm.model, data, q)
        fresh = checker.geometry_model.createData()
        checker.update(pm.model, data, fresh)
        want = checker.distances(fresh).copy()
        checker.update(pm.model, data, shared)
        np.testing.assert_array_equal(checker.distances(shared), want)


def _l_block():
    base = objects.get("l_block")
    return Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source).mesh


def test_decompositions_are_kept_on_disk_and_reused(tmp_path, monkeypatch):
    from handgrasp.ik import collision

    monkeypatch.setenv(collision.CACHE_ENV, str(tmp_path))
    mesh = _l_block()
    collision._object_geometry_cached.cache_clear()
    first = object_geometry(mesh)
    assert not first.convex
    files = list(tmp_path.glob("pieces-v*.npz"))
    assert len(files) == 1 and first.digest in files[0].name
    # A later process (the in-memory cache cleared) reads the file: no decomposition runs.
    collision._object_geometry_cached.cache_clear()

    def no_decomposition(mesh):
        raise AssertionError("decomposed again")

    monkeypatch.setattr(collision, "_decompose", no_decomposition)
    again = object_geometry(mesh)
    assert len(again.vertices) == len(first.vertices)
    for a, b in zip(again.vertices, first.vertices, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(again.radii, first.radii)
    collision._object_geometry_cached.cache_clear()


def test_a_broken_or_unwritable_cache_only_costs_a_decomposition(tmp_path, monkeypatch):
    from handgrasp.ik import collision

    mesh = _l_block()
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    monkeypatch.setenv(collision.CACHE_ENV, str(blocker / "cache"))
    collision._object_geometry_cached.cache_clear()
    assert len(object_geometry(mesh).pieces) > 1  # nothing could be written: still works
    monkeypatch.setenv(collision.CACHE_ENV, str(tmp_path))
    collision._object_geometry_cached.cache_clear()
    digest = object_geometry(mesh).digest
    path = next(tmp_path.glob(f"pieces-v*-{digest}.npz"))
    path.write_bytes(b"not an npz file")
    collision._object_geometry_cached.cache_clear()
    assert len(object_geometry(mesh).pieces) > 1  # unreadable: decomposed again, rewritten
    assert collision._read_pieces(digest) is not None
    monkeypatch.setenv(collision.CACHE_ENV, "")  # switched off
    assert collision._pieces_file(digest) is None
    collision._object_geometry_cached.cache_clear()


def _frame_checker():
    from handgrasp.ik.collision import CollisionChecker
    from handgrasp.ik.pinocchio_backend import PinocchioHandModel
    from tests.ik_fixtures import hand

    base = objects.get("frame")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    pm = PinocchioHandModel.for_hand(hand())
    return poly, pm, CollisionChecker.for_hand(hand(), pm.model, poly.mesh)


@pytest.mark.parametrize(("jit", "few"), [("1", None), ("0", 0), ("0", None), ("0", 10**9)])
def test_nearest_pieces_and_finger_pairs_match_measuring_every_pair(jit, few, monkeypatch):
    # The oracle: pinocchio.computeDistances on every pair of a new GeometryData
    # (no broad phase, no bounds), nearest piece per hand primitive by
    # np.argmin over all pieces. The queries (which measure only the pairs
    # their answer depends on) must report the same pairs, distances, witness
    # points and directions, bit for bit, with and without skipped primitives;
    # with the plane bounds always (few=0), as by default, and never, on the
    # NumPy path; with the compiled bounds (jit=1, handgrasp.ik._collide_jit). The
    # fingertip spheres are measured against the mesh instead: their oracle is
    # the brute-force signed distance of the centre (tests.mesh_oracle) less the radius.
    import pinocchio as pin

    from handgrasp.ik.collision import CollisionChecker
    from tests import mesh_oracle

    monkeypatch.setenv("HANDGRASP_JIT", jit)
    if few is not None:
        monkeypatch.setattr(CollisionChecker, "FEW_CANDIDATES", few)
    poly, pm, checker = _frame_checker()
    assert checker.mesh_tips == checker.tip_geoms and len(checker.mesh_tips) == 4
    data = pm.model.createData()
    shared = checker.create_data()
    tips = checker.tips_of(["index", "thumb"])
    reported = tips_reported = 0
    for q in random_configurations(pm, poly.mesh.centroid, 11, 16):
        pin.forwardKinematics(pm.model, data, q)
        oracle = checker.geometry_model.createData()
        pin.updateGeometryPlacements(pm.model, data, checker.geometry_model, oracle)
        pin.computeDistances(checker.geometry_model, oracle)
        exact = np.array([r.min_distance for r in oracle.distanceResults])
        centres = {g: np.array(oracle.oMg[g].translation) for g in checker.mesh_tips}
        radius = {g: checker.geometry_model.geometryObjects[g].geometry.radius for g in centres}
        sds = mesh_oracle.signed_distances(poly.mesh, np.array(list(centres.values())))
        tip_sd = dict(zip(centres, sds.tolist(), strict=True))
        checker.update(pm.model, data, shared)
        for margin in (-1e-3, 0.0, 2e-3, 0.05):
            for skip in (frozenset(), tips):
                want = []
                for g in range(checker.n_hand):
                    if g in skip:
                        continue
                    if g in checker.mesh_tips:
                        d = tip_sd[g] - radius[g]
                        if d < margin:
                            want.append((checker.hand_names[g], None, d, g))
                        continue
                    row = exact[checker.object_pairs[g]]
                    k = int(np.argmin(row))
                    if row[k] < margin:
                        pair = int(checker.object_pairs[g, k])
                        want.append((checker.hand_names[g], pair, row[k], g))
                got = checker.hand_object(shared, margin, skip=skip)
                assert [p.name for p in got] == [w[0] for w in want]
                for p, (_, pair, d, g) in zip(got, want, strict=True):
                    if pair is None:  # a fingertip against the mesh
                        assert p.distance == pytest.approx(d, abs=1e-12)
                        c = centres[g]
                        assert np.linalg.norm(p.point - c) == pytest.approx(radius[g], abs=1e-12)
                        assert np.linalg.norm(p.other_point - c) == pytest.approx(
                            abs(tip_sd[g]), abs=1e-12
                        )
                        np.testing.assert_allclose(
                            p.direction, np.sign(tip_sd[g]) * (c - p.other_point) / abs(tip_sd[g])
                        )
                        tips_reported += 1
                        continue
                    res = oracle.distanceResults[pair]
                    assert p.distance == res.min_distance
                    np.testing.assert_array_equal(p.point, np.array(res.getNearestPoint1()))
                    np.testing.assert_array_equal(p.other_point, np.array(res.getNearestPoint2()))
                    normal = -np.array(res.normal)
                    np.testing.assert_array_equal(p.direction, normal / np.linalg.norm(normal))
                reported += len(got)
            pairs = checker.finger_pairs[:, 2]
            want_ff = [int(pair) for pair in pairs if exact[pair] < margin]
            got_ff = checker.finger_finger(shared, margin)
            assert [p.distance for p in got_ff] == [exact[pair] for pair in want_ff]
    assert reported > tips_reported > 0  # some primitives and some tips came within the margins


def test_queries_measure_few_pairs_and_every_bound_is_a_lower_bound(monkeypatch):
    # The plane bounds (hull faces against a primitive's bounding sphere) and the
    # sphere bounds are never above the exact distance, and the nearest-piece
    # query with plane bounds measures fewer pairs than the broad phase alone would.
    import pinocchio as pin

    from handgrasp.ik.collision import CollisionChecker

    monkeypatch.setattr(CollisionChecker, "FEW_CANDIDATES", 0)
    poly, pm, checker = _frame_checker()
    data = pm.model.createData()
    gdata = checker.create_data()
    measured = near = 0
    tighter = 0
    for q in random_configurations(pm, poly.mesh.centroid, 12, 12):
        pin.forwardKinematics(pm.model, data, q)
        checker.update(pm.model, data, gdata)
        checker.hand_object(gdata, 0.05)
        measured += int(checker._have.sum())
        near += int(np.sum(checker.lower_bounds(gdata)[checker.object_pairs] < 0.05))
        exact = checker.distances(gdata).copy()[checker.object_pairs].reshape(-1)
        plane = checker._plane_bounds(gdata, np.arange(checker.n_hand)).reshape(-1)
        sphere = checker.lower_bounds(gdata)[checker.object_pairs].reshape(-1)
        assert np.all(plane <= exact + 1e-9)
        assert np.all(sphere <= exact + 1e-9)
        tighter += int(np.sum(plane > sphere))
    assert 0 < measured < near
    assert tighter > 0


@pytest.mark.parametrize("jit", ["1", "0"])
def test_least_distance_and_deep_entries_are_those_of_the_nearest_piece_query(jit, monkeypatch):
    # hand_object_least must give what evaluate read off hand_object: the least
    # distance of its entries (margin without any) and its entries deeper than
    # ``below``, bit for bit, in its order; the oracle is hand_object on a fresh
    # GeometryData (itself checked against measuring every pair above). It
    # measures fewer pairs than hand_object does.
    import pinocchio as pin

    monkeypatch.setenv("HANDGRASP_JIT", jit)
    poly, pm, checker = _frame_checker()
    data = pm.model.createData()
    fewer = deep_seen = 0
    for q in random_configurations(pm, poly.mesh.centroid, 5, 16):
        pin.forwardKinematics(pm.model, data, q)
        for margin, below in ((0.05, -1e-3), (0.05, 0.0), (2e-3, -5e-4), (0.01, 0.05)):
            ref = checker.geometry_model.createData()
            checker.update(pm.model, data, ref)
            want = checker.hand_object(ref, margin)
            want_measured = int(checker._have.sum())
            fresh = checker.geometry_model.createData()
            checker.update(pm.model, data, fresh)
            least, deep = checker.hand_object_least(fresh, margin, below)
            got_measured = int(checker._have.sum())
            assert least == (min(p.distance for p in want) if want else margin)
            cut = min(below, margin)
            want_deep = [p for p in want if p.distance < cut]
            assert [(p.name, p.distance) for p in deep] == [(p.name, p.distance) for p in want_deep]
            for p, w in zip(deep, want_deep, strict=True):
                np.testing.assert_array_equal(p.point, w.point)
                np.testing.assert_array_equal(p.direction, w.direction)
            deep_seen += len(deep)
            fewer += want_measured - got_measured
    assert deep_seen > 0  # some configurations penetrate
    assert fewer > 0  # and the pairs measured were fewer in all


def _checkers_with_boxes():
    """Checkers on a non-convex object (pieces, mesh tips) and a convex one (one piece)."""
    from handgrasp.ik.collision import CollisionChecker
    from tests.ik_fixtures import box_mesh, hand

    poly, pm, frame = _frame_checker()
    box = box_mesh().apply_scale(2.0)
    return pm, [
        (poly.mesh.centroid, frame),
        (box.centroid, CollisionChecker.for_hand(hand(), pm.model, box)),
    ]


@pytest.mark.parametrize("margin", [2e-3, 0.05])
def test_compiled_bounds_are_lower_bounds_of_every_pair_and_prune_more(margin):
    # handgrasp.ik._collide_jit against coal on a new GeometryData measuring every
    # pair: each finite bound is at most the exact distance (1e-9 for rounding);
    # a hand-object entry is infinite exactly where the primitive is skipped or the
    # NumPy path's sphere bound is not below the margin, a finger pair's exactly
    # where its sphere bound is not; and the bounds are tighter than the NumPy
    # path's (sphere, hull planes against the bounding sphere) on many pairs.
    import pinocchio as pin

    from handgrasp.ik import _collide_jit as kernels

    pm, cases = _checkers_with_boxes()
    data = pm.model.createData()
    tighter = finger_tighter = checked = 0
    for centre, checker in cases:
        gdata = checker.create_data()
        assert (
            checker._shape_half.any() and not checker._shape_half[sorted(checker.tip_geoms)].any()
        )
        skip = checker.tips_of(["thumb"])
        for q in random_configurations(pm, centre, 21, 12):
            pin.forwardKinematics(pm.model, data, q)
            oracle = checker.geometry_model.createData()
            pin.updateGeometryPlacements(pm.model, data, checker.geometry_model, oracle)
            pin.computeDistances(checker.geometry_model, oracle)
            exact = np.array([r.min_distance for r in oracle.distanceResults])
            checker.update(pm.model, data, gdata)
            sphere = checker._hand_object_bounds(gdata)
            bound = checker._tight_bounds(kernels, gdata, margin, skip)
            used = np.array([g not in skip for g in range(checker.n_hand)])
            finite = np.isfinite(bound)
            np.testing.assert_array_equal(finite, used[:, None] & (sphere < margin))
            want = exact[checker.object_pairs]
            assert np.all(bound[finite] <= want[finite] + 1e-9)
            numpy_bound = np.maximum(sphere, checker._plane_bounds(gdata, checker.hand_geoms))
            tighter += int(np.sum(bound[finite] > numpy_bound[finite] + 1e-6))
            ff = np.empty(len(checker.finger_pairs))
            kernels.finger_bounds(
                *(checker.hand_frames(gdata), checker._shape_half, checker._shape_rho),
                *(checker._ff_first, checker._ff_second, checker._ff_radii, margin, ff),
            )
            ff_sphere = checker._finger_bounds(gdata)
            np.testing.assert_array_equal(np.isfinite(ff), ff_sphere < margin)
            near = np.isfinite(ff)
            assert np.all(ff[near] <= exact[checker._ff_pair][near] + 1e-9)
            assert np.all(ff[near] >= ff_sphere[near])
            finger_tighter += int(np.sum(ff[near] > ff_sphere[near] + 1e-6))
            checked += int(finite.sum())
    assert checked > 100
    assert tighter > checked // 10
    assert finger_tighter > 0


def test_compiled_bounds_measure_fewer_pairs_for_the_same_answers(monkeypatch):
    # The IK's query and the verdict's, on both paths at the same configurations:
    # the same arrays and entries bit for bit, fewer pairs measured with the
    # compiled bounds (the NumPy path measures what main measured).
    import pinocchio as pin

    pm, cases = _checkers_with_boxes()
    data = pm.model.createData()
    counts = {"1": 0, "0": 0}
    for centre, checker in cases:
        gdata = checker.create_data()
        skip = checker.tips_of(["index", "middle"])
        for q in random_configurations(pm, centre, 8, 16):
            pin.forwardKinematics(pm.model, data, q)
            got = {}
            for flag in ("1", "0"):
                monkeypatch.setenv("HANDGRASP_JIT", flag)
                checker.update(pm.model, data, gdata)
                near = checker.near_arrays(gdata, 2e-3, skip=skip)
                least, deep = checker.hand_object_least(gdata, 0.05, -1e-3)
                ff = checker.finger_finger(gdata, 5e-4)
                counts[flag] += int(checker._have.sum())
                got[flag] = (near, least, [(p.name, p.distance) for p in deep + ff])
            if got["1"][0] is None:
                assert got["0"][0] is None
            else:
                for a, b in zip(got["1"][0], got["0"][0], strict=True):
                    np.testing.assert_array_equal(a, b)
            assert got["1"][1:] == got["0"][1:]
    assert 0 < counts["1"] < counts["0"]
