"""Regions on fine meshes: every promise checked point by point, coverage, patches.

A 20 480-face sphere (every face one small triangle, so nearly every face is
decided by the vertex classification) and a 2 048-face torus (non-convex,
curved in two directions).
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh
from helpers import exact_lifts, sample_on_faces

from handgrasp import objects
from handgrasp.initial import find_initial_grasps
from handgrasp.polyhedron import Polyhedron
from handgrasp.regions import contact_regions
from handgrasp.selection import _sample_polygon

MU = 0.36


def _sphere() -> Polyhedron:
    return Polyhedron.from_trimesh(trimesh.creation.icosphere(subdivisions=5, radius=0.06))


def _torus() -> Polyhedron:
    return Polyhedron.from_trimesh(
        trimesh.creation.torus(
            major_radius=0.05, minor_radius=0.02, major_sections=64, minor_sections=32
        )
    )


@pytest.fixture(scope="module", params=["sphere20480", "torus2048"])
def case(request):
    poly = _sphere() if request.param == "sphere20480" else _torus()
    grasp = find_initial_grasps(poly, MU, np.random.default_rng(0), count=1, check_regions=False)
    return request.param, poly, contact_regions(poly, grasp[0], MU)


def test_the_meshes_are_what_they_claim(case):
    label, poly, rs = case
    assert poly.n_faces == (20480 if label == "sphere20480" else 2048)
    assert poly.is_convex == (label == "sphere20480")
    assert len(rs.regions) > 50


def test_every_promise_holds_point_by_point(case):
    _label, poly, rs = case
    rng = np.random.default_rng(1)
    chosen = rng.choice(len(rs.regions), size=min(600, len(rs.regions)), replace=False)
    pts, faces, lifts = [], [], []
    for k in chosen:
        region = rs.regions[k]
        uv = _sample_polygon(region.polygon, 4, rng)
        pts.append(poly.faces[region.face].from_plane(uv))
        faces += [region.face] * len(uv)
        lifts += [region.lift] * len(uv)
    p, f = np.vstack(pts), np.array(faces)
    exact = exact_lifts(rs.contacts.points, rs.contacts.normals, p, poly.normals[f], MU)
    assert len(p) >= 200
    for k, lift in enumerate(lifts):
        for c in lift:
            assert exact[k, c], (p[k].tolist(), lift, c)


#: Share of valid P4 the certificates reach. On the torus they are 73 % (the
#: previous, ray-cast construction reached the same points: see
#: benchmarks/bench_regions_baseline.py; the gap is in the sufficient
#: conditions, not in the polygons).
_COVERAGE = {"sphere20480": 0.97, "torus2048": 0.70}


def test_coverage_of_valid_fourth_contacts(case):
    """Valid P4 (>= 2 liftable initial contacts) inside some region, outside the
    band of 2 tolerances along region boundaries."""
    label, poly, rs = case
    pts, faces, nrm = sample_on_faces(poly, np.random.default_rng(2), 12000)
    exact = exact_lifts(rs.contacts.points, rs.contacts.normals, pts, nrm, MU)
    valid = exact.sum(axis=1) >= 2
    covered = np.array([len(lift) >= 2 for lift in rs.lift_at(pts, faces)])
    by_face: dict[int, list] = {}
    for r in rs.regions:
        by_face.setdefault(r.face, []).append(r.polygon)
    band = np.zeros(len(pts), dtype=bool)
    for k in np.flatnonzero(valid & ~covered):
        face = poly.faces[faces[k]]
        point = shapely.Point(face.to_plane(pts[k])[0])
        band[k] = any(g.distance(point) <= 2 * rs.tolerance for g in by_face.get(faces[k], []))
    counted = valid & ~band
    share = (covered & counted).sum() / max(counted.sum(), 1)
    assert counted.sum() >= 300
    print(f"coverage {share:.1%} of {int(counted.sum())} valid P4")
    assert share >= _COVERAGE[label], share


def test_patches_summarise_the_regions(case):
    _label, _poly, rs = case
    patches = rs.patches()
    assert sum(len(p.regions) for p in patches) == len(rs.regions)
    assert len(patches) <= len(rs.regions) / 5
    assert abs(sum(p.area for p in patches) - sum(r.area for r in rs.regions)) < 1e-12


def test_region_set_areas_are_the_regions_own():
    poly = objects.get("pentakis60")
    grasp = find_initial_grasps(poly, 0.36, np.random.default_rng(1), count=1)[0]
    rs = contact_regions(poly, grasp, 0.36)
    assert len(rs.areas) == len(rs.regions) > 0
    assert rs.areas == [r.polygon.area for r in rs.regions]
    for p in rs.patches():
        assert p.area == sum(rs.regions[k].polygon.area for k in p.regions)
