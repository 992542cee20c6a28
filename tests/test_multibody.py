"""Real meshes: several bodies in one file, coincident faces, repairs, ambiguous snaps.

Geometric checks use the boxes' own inequalities (an independent reference),
never the polyhedron under test.
"""

from __future__ import annotations

import importlib.util
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from handgrasp import (
    AmbiguousContactError,
    ContactOffSurfaceError,
    DegenerateMeshError,
    NonWatertightMeshError,
    Polyhedron,
    objects,
)
from handgrasp.cli import main
from handgrasp.closure import force_closure
from handgrasp.polyhedron import MeshScaleWarning

_spec = importlib.util.spec_from_file_location(
    "bench_multibody", Path(__file__).parents[1] / "benchmarks" / "bench_multibody.py"
)
assert _spec is not None and _spec.loader is not None
multibody = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(multibody)


# --------------------------------------------------------------------------- #
# The issue's case: three boxes in one OBJ, overlapping and touching.
# --------------------------------------------------------------------------- #

#: (low corner, high corner) of each box of the issue's OBJ [m].
ISSUE_BOXES = [
    (np.array([-0.04, -0.03, -0.025]), np.array([0.04, 0.03, 0.025])),
    (np.array([0.0, -0.04, -0.02]), np.array([0.06, 0.04, 0.02])),
    (np.array([-0.08, -0.02, -0.02]), np.array([-0.04, 0.02, 0.02])),
]


def issue_obj(path: Path) -> Path:
    """Exactly the reproduction of the issue: trimesh.util.concatenate, exported as OBJ."""
    a = trimesh.creation.box([0.08, 0.06, 0.05])
    b = trimesh.creation.box([0.06, 0.08, 0.04])
    b.apply_translation([0.03, 0, 0])
    c = trimesh.creation.box([0.04, 0.04, 0.04])
    c.apply_translation([-0.06, 0, 0])
    trimesh.util.concatenate([a, b, c]).export(path)
    return path


def depth_inside(points: np.ndarray, boxes) -> np.ndarray:
    """Signed depth of each point in the union of boxes: > 0 inside, 0 on the surface."""
    depth = np.full(len(points), -np.inf)
    for lo, hi in boxes:
        d = np.minimum(points - lo, hi - points).min(axis=1)
        depth = np.maximum(depth, d)
    return depth


def on_outer_surface(points: np.ndarray, normals: np.ndarray, boxes, eps: float = 1e-5):
    """Points on the union's boundary whose outward normal points out of every box."""
    outside = depth_inside(points + eps * normals, boxes) < 0.0
    inside = depth_inside(points - eps * normals, boxes) > 0.0
    on = np.abs(depth_inside(points, boxes)) < 1e-9  # [m]
    return on & outside & inside


def sample_polygon(exterior: list, holes: list, rng: np.random.Generator, n: int) -> np.ndarray:
    """Points strictly inside a planar 3-D polygon (rejection sampling in its plane)."""
    import shapely

    ext = np.asarray(exterior, dtype=float)
    origin = ext[0]
    e1 = ext[1] - origin
    e1 /= np.linalg.norm(e1)
    normal = np.cross(e1, ext[2] - origin)
    for k in range(3, len(ext)):
        if np.linalg.norm(normal) > 1e-12:
            break
        normal = np.cross(e1, ext[k] - origin)
    normal /= np.linalg.norm(normal)
    e2 = np.cross(normal, e1)

    def uv(p):
        q = np.asarray(p, dtype=float) - origin
        return np.column_stack([q @ e1, q @ e2])

    poly = shapely.Polygon(uv(ext), [uv(h) for h in holes])
    minx, miny, maxx, maxy = poly.bounds
    out = []
    while len(out) < n:
        cand = rng.uniform([minx, miny], [maxx, maxy], size=(4 * n, 2))
        keep = shapely.contains_xy(poly, cand[:, 0], cand[:, 1])
        out += [origin + a * e1 + b * e2 for a, b in cand[keep]]
    return np.array(out[:n])


def test_issue_boxes_load_as_their_union(tmp_path):
    poly = Polyhedron.from_file(issue_obj(tmp_path / "three_boxes.obj"))
    assert poly.notes == ("3 bodies merged into one solid",)
    # Volume of the union by inclusion-exclusion (only A and B overlap); the union's
    # single-precision vertices are restored onto the boxes' planes.
    assert poly.mesh.volume == pytest.approx(
        0.08 * 0.06 * 0.05 + 0.06 * 0.08 * 0.04 - 0.04 * 0.06 * 0.04 + 0.04**3, rel=1e-12
    )
    # every face normal is exactly axis-aligned
    np.testing.assert_allclose(np.abs(poly.normals).max(axis=1), 1.0, atol=1e-12)
    # No face lies inside the solid, none is a coincident wall (a point of each
    # face, which for a non-convex face need not be its centroid).
    inner = [f.polygon.representative_point() for f in poly.faces]
    pts = np.vstack([f.from_plane([[q.x, q.y]]) for f, q in zip(poly.faces, inner, strict=True)])
    assert on_outer_surface(pts, poly.normals, ISSUE_BOXES).all()
    assert math.isclose(sum(f.area for f in poly.faces), poly.mesh.area, rel_tol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_issue_boxes_auto_succeeds_on_the_outer_surface(capsys, tmp_path, seed):
    path = issue_obj(tmp_path / "three_boxes.obj")
    out = tmp_path / "r.json"
    code = main(["regions", str(path), "--auto", "--seed", str(seed), "--json", str(out)])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    assert err == "object: 3 bodies merged into one solid\n"
    assert "FORCE CLOSURE" in stdout and f"wrote {out}" in stdout
    doc = json.loads(out.read_text())
    pts = np.array([c["point"] for c in doc["contacts"]])
    nrm = np.array([c["normal"] for c in doc["contacts"]])
    assert force_closure(pts, nrm, 0.36).is_force_closure
    assert on_outer_surface(pts, nrm, ISSUE_BOXES).all()
    assert doc["regions"]
    rng = np.random.default_rng(seed)
    poly = Polyhedron.from_file(path)
    for region in doc["regions"]:
        n = poly.faces[region["face"]].normal
        for piece in region["polygons"]:
            p = sample_polygon(piece["exterior"], piece["holes"], rng, 20)
            assert on_outer_surface(p, np.repeat(n[None], len(p), 0), ISSUE_BOXES).all()
    cand = np.array([c["point"] for c in doc["candidates"]])
    cn = poly.normals[[c["face"] for c in doc["candidates"]]]
    assert on_outer_surface(cand, cn, ISSUE_BOXES).all()


# --------------------------------------------------------------------------- #
# Coincident opposite faces, cavities, open bodies.
# --------------------------------------------------------------------------- #


def test_stacked_boxes_sharing_a_wall_become_one_box(tmp_path):
    # Same cross-section: the wall's vertices coincide and merge on load, the
    # wall's triangles are there twice with opposite normals.
    bodies = multibody.stacked()
    poly = Polyhedron.from_file(multibody.write_obj(bodies, tmp_path / "stacked.obj"))
    assert poly.n_faces == 6 and poly.mesh.volume == pytest.approx(0.12 * 0.08 * 0.09)
    assert sorted(round(f.area, 9) for f in poly.faces) == sorted(
        round(a, 9) for a in [0.12 * 0.08] * 2 + [0.12 * 0.09] * 2 + [0.08 * 0.09] * 2
    )


def test_coincident_walls_are_removed_from_one_soup(tmp_path):
    # Two cubes as one triangle soup (an STL): merged on load, the shared wall's
    # vertices coincide, its triangles are there from both sides (not triangulated
    # alike), and the bodies cannot be told apart by connectivity.
    a = trimesh.creation.box([0.04, 0.04, 0.04])
    b = a.copy()
    b.apply_translation([0.04, 0, 0])
    soup = trimesh.util.concatenate([a, b])
    soup.merge_vertices()
    assert not soup.is_watertight
    poly = Polyhedron.from_trimesh(soup)
    assert poly.n_faces == 6 and poly.mesh.volume == pytest.approx(0.08 * 0.04 * 0.04)
    assert poly.notes == (
        "4 triangle(s) of walls between touching bodies removed (coincident faces of "
        "opposite orientation)",
    )
    soup.export(tmp_path / "two.stl")
    assert Polyhedron.from_file(tmp_path / "two.stl").n_faces == 6


def test_touching_boxes_snap_is_not_ambiguous_after_the_union(tmp_path):
    # Before the union a point on the shared wall was on a +x and a -x face at once.
    poly = Polyhedron.from_file(issue_obj(tmp_path / "b.obj"))
    with pytest.raises(ContactOffSurfaceError, match=r"0\.02 m from the object surface"):
        poly.snap([[-0.04, 0.0, 0.0]])  # the wall is inside the solid now
    c = poly.snap([[-0.04, 0.025, 0.0]])  # the part of A's -x face left outside
    np.testing.assert_allclose(c.normals[0], [-1, 0, 0], atol=1e-12)


def test_cavity_is_kept():
    outer = trimesh.creation.box([0.08, 0.08, 0.08])
    inner = trimesh.creation.box([0.02, 0.02, 0.02])
    inner.invert()
    poly = Polyhedron.from_trimesh(trimesh.util.concatenate([outer, inner]))
    assert poly.mesh.volume == pytest.approx(0.08**3 - 0.02**3)
    assert poly.n_faces == 12


def test_an_open_body_is_an_error_naming_it_and_suggesting_repair():
    a = trimesh.creation.box([0.04, 0.04, 0.04])
    b = trimesh.creation.box([0.04, 0.04, 0.04])
    b.apply_translation([0.1, 0, 0])
    b.update_faces(np.arange(len(b.faces)) != 0)
    with pytest.raises(NonWatertightMeshError) as err:
        Polyhedron.from_trimesh(trimesh.util.concatenate([a, b]))
    msg = str(err.value)
    assert "body 2 of 2: 3 edge(s) are not shared by two triangles" in msg
    assert "--repair (repair=True)" in msg


# --------------------------------------------------------------------------- #
# Repair.
# --------------------------------------------------------------------------- #


def test_repair_fills_a_missing_triangle_and_says_so():
    box = trimesh.creation.box([0.06, 0.05, 0.04]).subdivide().subdivide()
    box.update_faces(np.arange(len(box.faces)) != 3)
    with pytest.raises(NonWatertightMeshError, match="--repair"):
        Polyhedron.from_trimesh(box)
    poly = Polyhedron.from_trimesh(box, repair=True)
    assert poly.n_faces == 6 and poly.mesh.volume == pytest.approx(0.06 * 0.05 * 0.04)
    assert "repair: 1 hole(s) filled" in poly.notes


def test_repair_closes_a_seam_of_near_duplicate_vertices():
    box = trimesh.creation.box([0.06, 0.05, 0.04])
    v = np.array(box.vertices)
    f = np.array(box.faces)
    # Give triangles 0-5 their own copies of their vertices, 1e-8 m off: an open seam.
    extra = []
    for t in range(6):
        for k in range(3):
            extra.append(v[f[t, k]] + 1e-8)
            f[t, k] = len(v) + len(extra) - 1
    seam = trimesh.Trimesh(np.vstack([v, extra]), f, process=False)
    with pytest.raises(NonWatertightMeshError, match="not shared by two triangles"):
        Polyhedron.from_trimesh(seam)
    poly = Polyhedron.from_trimesh(seam, repair=True)
    assert poly.n_faces == 6 and poly.mesh.volume == pytest.approx(0.06 * 0.05 * 0.04)
    assert any(
        n.startswith("repair:") and "near-duplicate vertices merged" in n for n in poly.notes
    )


def test_repair_reorients_a_flipped_triangle():
    box = trimesh.creation.box([0.06, 0.05, 0.04])
    f = np.array(box.faces)
    f[2] = f[2, ::-1]
    flipped = trimesh.Trimesh(box.vertices, f, process=False)
    with pytest.raises(NonWatertightMeshError):
        Polyhedron.from_trimesh(flipped)
    poly = Polyhedron.from_trimesh(flipped, repair=True)
    assert poly.n_faces == 6 and poly.mesh.volume == pytest.approx(0.06 * 0.05 * 0.04)
    assert any("re-oriented" in n for n in poly.notes)


# --------------------------------------------------------------------------- #
# Snapping and size.
# --------------------------------------------------------------------------- #


def test_ambiguous_snap_names_both_faces():
    box = objects.get("box")
    with pytest.raises(AmbiguousContactError) as err:
        box.snap([[0.0, 0.0, 0.025], [0.04, 0.03, 0.0]])
    e = err.value
    assert e.index == 1
    normals = {tuple(np.round(box.faces[f].normal, 9)) for f in e.faces}
    assert normals == {(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)}
    # Each face is named with its own normal (which of the two is nearest is a tie).
    for f in e.faces:
        x, y, z = (int(v) for v in np.round(box.faces[f].normal))
        assert f"face {f} (normal ({x}, {y}, {z}))" in str(e)
    # Near the edge but clearly on one face: not ambiguous.
    c = box.snap([[0.04, 0.0299, 0.0]])
    np.testing.assert_allclose(c.normals[0], [1, 0, 0])


def test_implausible_sizes_warn_naming_scale():
    box = trimesh.creation.box([80.0, 60.0, 50.0])  # millimetres read as metres
    with pytest.warns(MeshScaleWarning, match=r"--scale .*0\.001 for millimetres"):
        Polyhedron.from_trimesh(box)
    with pytest.warns(MeshScaleWarning, match="111.8 m across"):
        Polyhedron.from_trimesh(box, scale=1.0)
    with pytest.warns(MeshScaleWarning, match=r"0\.001118 m across"):
        Polyhedron.from_trimesh(box, scale=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Polyhedron.from_trimesh(box, scale=1e-3)


# --------------------------------------------------------------------------- #
# The multi-body meshes of benchmarks/bench_multibody.py.
# --------------------------------------------------------------------------- #


@pytest.mark.parametrize("name", list(multibody.MESHES))
def test_regions_auto_on_multibody_meshes(tmp_path, name):
    bodies = multibody.MESHES[name]()
    assert 2 <= len(bodies) <= 20
    path = multibody.write_obj(bodies, tmp_path / f"{name}.obj")
    out = tmp_path / "r.json"
    code, _out, err, _t = multibody.run_cli("regions", str(path), "--auto", "--json", str(out))
    assert code == 0, err
    assert f"object: {len(bodies)} bodies merged into one solid" in err
    doc = json.loads(out.read_text())
    assert doc["regions"] and doc["candidates"]
    pts = np.array([c["point"] for c in doc["contacts"]])
    nrm = np.array([c["normal"] for c in doc["contacts"]])
    assert force_closure(pts, nrm, 0.36).is_force_closure
    # Every contact and candidate is on the union's boundary and outside every body
    # once moved out along its normal (independent of the polyhedron: trimesh's
    # containment test on each body).
    cand = np.array([c["point"] for c in doc["candidates"]])
    poly = Polyhedron.from_file(path)
    cn = poly.normals[[c["face"] for c in doc["candidates"]]]
    probe = np.vstack([pts + 1e-5 * nrm, cand + 1e-5 * cn])
    for body in bodies:
        assert not body.contains(probe).any()
    inner = np.vstack([pts - 1e-5 * nrm, cand - 1e-5 * cn])
    assert np.any([body.contains(inner) for body in bodies], axis=0).all()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["three_boxes", "cross"])
def test_plan_auto_on_multibody_meshes(tmp_path, name):
    path = multibody.write_obj(multibody.MESHES[name](), tmp_path / f"{name}.obj")
    out = tmp_path / "p.json"
    code, stdout, err, _t = multibody.run_cli(
        "plan", str(path), "--auto", "--top", "4", "--workers", "1", "--quiet", "--json", str(out)
    )
    assert code == 0, err
    assert f"wrote {out}" in stdout
    ranking = json.loads(out.read_text())["ranking"]
    assert ranking and any(g["feasible"] for g in ranking)


@pytest.mark.parametrize(("slit", "outcome"), [(1e-7, "error"), (1e-4, 10)])
def test_one_body_touching_itself_is_an_error_not_a_silent_double_normal(slit, outcome):
    # A C-shaped block whose slit is far below the face tolerance: the two slit
    # walls coincide with opposite normals, in one body (no union can help).
    import shapely

    w = slit
    c = shapely.Polygon(
        [
            (0, 0),
            (0.02, 0),
            (0.02, 0.02),
            (0.02 + w, 0.02),
            (0.02 + w, 0),
            (0.04, 0),
            (0.04, 0.04),
            (0, 0.04),
        ]
    )
    mesh = trimesh.creation.extrude_polygon(c, 0.03)
    assert mesh.is_watertight and mesh.body_count == 1
    if outcome == "error":
        with pytest.raises(
            DegenerateMeshError,
            match=r"faces \d+ and \d+ lie on one plane with "
            r"opposite normals over 0\.0006 m\^2",
        ):
            Polyhedron.from_trimesh(mesh)
    else:
        assert Polyhedron.from_trimesh(mesh).n_faces == outcome


def _restored_one_by_one(m, bodies, size):
    """The union's vertices restored one vertex at a time (the construction the bulk
    query replaced: an rtree query and a closest-point call per new vertex)."""
    from scipy.spatial import cKDTree

    from handgrasp.polyhedron import UNION_RESTORE

    reach = UNION_RESTORE * size
    original = np.vstack([b.vertices for b in bodies])
    verts = np.array(m.vertices, dtype=float)
    dist, idx = cKDTree(original).query(verts)
    kept = dist <= reach
    verts[kept] = original[idx[kept]]
    starts = np.cumsum([0] + [len(b.vertices) for b in bodies[:-1]])
    faces = np.vstack([b.faces + k for b, k in zip(bodies, starts, strict=True)])
    soup = trimesh.Trimesh(vertices=original, faces=faces, process=False)
    normals, tris = np.asarray(soup.face_normals), np.asarray(soup.triangles)
    offsets = np.einsum("ij,ij->i", normals, tris[:, 0])
    for v in np.flatnonzero(~kept):
        x0 = verts[v]
        near = np.fromiter(
            soup.triangles_tree.intersection(np.concatenate([x0 - reach, x0 + reach])), int
        )
        if not len(near):
            continue
        q = trimesh.triangles.closest_point(tris[near], np.repeat(x0[None], len(near), 0))
        near = near[np.linalg.norm(q - x0, axis=1) <= reach]
        if not len(near):
            continue
        a, b = normals[near], offsets[near]
        step = np.linalg.lstsq(a, b - a @ x0, rcond=1e-6)[0]
        if np.linalg.norm(step) <= reach:
            verts[v] = x0 + step
    return verts


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_union_vertices_restored_in_bulk_equal_one_by_one(seed):
    from handgrasp.polyhedron import _restore_vertices

    rng = np.random.default_rng(seed)
    bodies = []
    for _ in range(4):
        b = trimesh.creation.box(rng.uniform(0.02, 0.06, 3))
        b.apply_transform(trimesh.transformations.random_rotation_matrix(rng.random(3)))
        b.apply_translation(rng.normal(size=3) * 0.015)
        bodies.append(b)
    bodies.append(trimesh.creation.icosphere(2, 0.02))
    merged = trimesh.boolean.union(bodies, engine="manifold")
    size = float(np.linalg.norm(np.ptp(np.vstack([b.vertices for b in bodies]), axis=0)))
    restored = np.asarray(_restore_vertices(merged, bodies, size).vertices)
    reference = _restored_one_by_one(merged, bodies, size)
    assert not np.array_equal(reference, np.asarray(merged.vertices))  # some vertices moved
    assert np.array_equal(restored, reference)
