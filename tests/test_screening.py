"""The object as convex pieces for the free-finger screen (screening.body_planes)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from handgrasp import objects
from handgrasp.polyhedron import Polyhedron
from handgrasp.screening import body_planes


def _height(pieces, x):
    return np.min([(x @ n.T - d).max(axis=1) for n, d in pieces], axis=0)


@pytest.mark.parametrize(("name", "scale"), [("box", 1.0), ("pentakis60", 2.0), ("l_block", 1.5)])
def test_body_planes_height_is_a_signed_distance_bound(name, scale):
    base = objects.get(name)
    poly = Polyhedron.from_trimesh(base.mesh, scale=scale, source=base.source)
    pieces = body_planes(poly)
    assert len(pieces) == 1 if poly.mesh.is_convex else len(pieces) > 1
    for n, _d in pieces:
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    rng = np.random.default_rng(3)
    lo, hi = poly.mesh.bounds
    pad = 0.3 * (hi - lo)
    x = rng.uniform(lo - pad, hi + pad, (4000, 3))
    h = _height(pieces, x)
    inside = poly.mesh.contains(x)
    # Outside points: the height never exceeds the true distance to the surface (the
    # screen may only be stricter than needed, never more lenient).
    dist = np.abs(trimesh.proximity.signed_distance(poly.mesh, x))
    tol = 2e-3 * float(np.linalg.norm(hi - lo))  # decomposition pieces bulge a little
    assert np.all(h[~inside] <= dist[~inside] + 1e-9)
    # Inside points are inside some piece (up to the decomposition's slack).
    assert np.all(h[inside] <= tol)
    # Points well outside are seen as outside.
    far = dist > 3 * tol
    assert np.all(h[~inside & far] > 0)


def test_body_planes_of_a_decomposition_are_computed_once_and_read_only():
    from scipy.spatial import ConvexHull

    from handgrasp.ik.collision import object_geometry

    base = objects.get("l_block")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    again = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    pieces = body_planes(poly)
    assert body_planes(again) is pieces  # the same mesh: kept, not recomputed
    for (n, d), points in zip(pieces, object_geometry(poly.mesh).vertices, strict=True):
        eq = ConvexHull(points).equations
        np.testing.assert_array_equal(n, eq[:, :3])
        np.testing.assert_array_equal(d, -eq[:, 3])
        assert not n.flags.writeable and not d.flags.writeable


def _box_held():
    """The box x1.5, a plan request on it, its first held grasp (seed 0) and its regions."""
    from handgrasp import planning
    from tests.ik_fixtures import hand

    base = objects.get("box")
    poly = Polyhedron.from_trimesh(base.mesh, scale=1.5, source=base.source)
    req = planning.validate_request(
        poly, hand(), 0.36, None, top=8, backend="pinocchio", workers=1, initial_tries=3,
        max_assignments=2, max_starts=4, hand_first=True, hold_initial=True,
        time_budget=None, progress=None, stage_progress=None,
    )  # fmt: skip
    gen = np.random.default_rng(0)
    held = next(
        h
        for t in planning.initial_triples(req, gen)
        if (h := planning.held_grasp(req, t, gen)) is not None
    )
    return poly, req, held, planning.regions_of(req, held)


def test_palm_screens_screen_each_point_until_one_screen_accepts_it():
    # PalmScreens screens with each screen only the points no earlier screen
    # accepted: the result is that of screening every point with every screen
    # (in order), the first accepting screen remembered with its joints. The hold's
    # first configuration is given twice: its second screen accepts the same points.
    from handgrasp.screening import PalmScreens
    from handgrasp.selection import select_candidates

    poly, req, held, regions = _box_held()
    screens = PalmScreens(
        poly, req.hand, req.mu, held.hints[0], (held.hints[0], *held.hints[1:]), req.spacing, 8,
        np.random.default_rng(2),
    )  # fmt: skip
    seen: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def accept(points, normals):
        ok = screens.accept(points, normals)
        seen.append((points, normals, ok.copy()))
        return ok

    select_candidates(regions, 16, rng=np.random.default_rng(1), accept=accept)
    ((points, normals, ok),) = seen
    assert len(screens.frees) >= 2  # the hold's configurations (and any settled one)
    first = np.full(len(points), -1)
    joints = {}
    for s, free in enumerate(screens.frees):
        got, js = free.screen(points, normals)
        for k in np.flatnonzero(got & (first < 0)):
            first[k], joints[k] = s, js[k]
    np.testing.assert_array_equal(ok, first >= 0)
    assert ok.any() and not ok.all()
    for k in np.flatnonzero(ok):
        screen, js = screens.memo[points[k].tobytes()]
        assert screen is screens.frees[first[k]]
        np.testing.assert_array_equal(js, joints[k])


def test_far_from_is_the_least_distance_test():
    """far_from against the least Euclidean distance to the contacts (brute force)."""
    from handgrasp.screening import far_from

    rng = np.random.default_rng(12)
    for k in (1, 3, 4):
        pts = rng.normal(size=(2000, 3)) * 0.05
        contacts = rng.normal(size=(k, 3)) * 0.05
        spacing = float(rng.uniform(0.01, 0.05))
        least = np.array([min(float(np.linalg.norm(p - c)) for c in contacts) for p in pts])
        got = far_from(pts, contacts, spacing)
        np.testing.assert_array_equal(got, least >= spacing)
        assert 0 < got.sum() < len(pts)


@pytest.mark.parametrize(
    ("script", "give_up", "calls"),
    [
        ((False, True, True), True, 1),  # the first spot does not settle: no more
        ((True, False, True), True, 3),  # settled first: every spot is tried
        ((True, True, True), True, 3),  # every spot settles: SETTLE_SPOTS of them
        ((False, False, False), False, 3),  # without the rule every spot is tried
        ((False, True, False), False, 3),
    ],
)
def test_settling_gives_up_when_the_first_spot_does_not_settle(monkeypatch, script, give_up, calls):
    # PalmScreens.accept settles the free finger on up to SETTLE_SPOTS spots while few
    # points are accepted; with SETTLE_GIVE_UP it stops when the finger does not settle
    # on the first spot. settle_free_finger is replaced by a script of outcomes
    # (settled: the hint itself, whose screen adds no new point, so accept goes on).
    from handgrasp import screening
    from handgrasp.screening import PalmScreens
    from handgrasp.selection import select_candidates

    assert screening.SETTLE_SPOTS == 3
    poly, req, held, regions = _box_held()
    seen: list[int] = []

    def scripted(polyhedron, hand_, mu, hint, points, normals, rng):
        seen.append(len(points))
        settled = script[len(seen) - 1]
        return (hint if settled else None), [points[0].copy()]

    monkeypatch.setattr(screening, "settle_free_finger", scripted)
    monkeypatch.setattr(screening, "SETTLE_GIVE_UP", give_up)
    # A large top: the accepted points never cover 2 top cells, so only the rule stops.
    screens = PalmScreens(
        poly, req.hand, req.mu, held.hints[0], held.hints[1:], req.spacing, 10_000,
        np.random.default_rng(2),
    )  # fmt: skip
    select_candidates(regions, 16, rng=np.random.default_rng(1), accept=screens.accept)
    assert len(seen) == calls
    assert all(n > 0 for n in seen)
    assert len(screens.settled) == sum(script[:calls])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cell_count_is_the_number_of_distinct_cube_rows(seed):
    from handgrasp.screening import _cell_count

    rng = np.random.default_rng(seed)
    gap = 0.004
    for m in (0, 1, 7, 300):
        pts = rng.uniform(-0.1, 0.1, (m, 3))
        # Points on cube faces, on both sides of the origin, and repeated points.
        pts[: m // 3] = np.round(pts[: m // 3] / gap) * gap
        pts[m // 3 : m // 2] = pts[: m // 2 - m // 3]
        expected = len(np.unique(np.floor(pts / gap), axis=0)) if m else 0
        assert _cell_count(pts, gap) == expected
    # Cubes too many for one integer key: the row count.
    wide = np.array([[0.0, 0.0, 0.0], [1e20, 1e20, 1e20], [1e20, 1e20, 1e20], [-1.0, 2.0, 3.0]])
    assert _cell_count(wide, gap) == 3


def test_hint_candidate_lift_is_the_region_sets_lift_at():
    # _hint_candidate reads the lift set and the region off the regions in one pass;
    # RegionSet.lift_at (the union over the regions holding the point) is the reference,
    # the region the first one holding it, the point outside every region no candidate.
    from dataclasses import replace

    import shapely

    from handgrasp.planning import _hint_candidate
    from handgrasp.selection import select_candidates

    poly, _req, held, regions = _box_held()
    hint = held.hints[0]
    drawn = select_candidates(regions, 24, rng=np.random.default_rng(4), min_spacing=0.0)
    assert len(drawn) == 24
    outside = replace(hint, fourth=np.asarray(poly.mesh.bounds[1], dtype=float) * 10.0)
    assert _hint_candidate(regions, outside) is None
    for c in drawn:
        moved = replace(hint, fourth=c.point, fourth_face=c.face)
        got = _hint_candidate(regions, moved)
        expected = regions.lift_at(c.point[None], [c.face])[0]
        assert got is not None and got.lift == expected
        uv = poly.faces[c.face].to_plane(c.point[None])
        first = next(
            k
            for k, r in enumerate(regions.regions)
            if r.face == c.face and shapely.contains_xy(r.polygon, uv[0, 0], uv[0, 1])
        )
        assert got.region == first
        np.testing.assert_array_equal(got.point, poly.faces[c.face].from_plane(uv)[0])
