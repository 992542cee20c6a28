"""Polyhedra: planar faces from meshes, point queries, file formats and bad meshes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from helpers import random_rotation, sliver_cube

from handgrasp import (
    ContactOffSurfaceError,
    DegenerateMeshError,
    MeshLoadError,
    NonWatertightMeshError,
    Polyhedron,
    UnknownObjectError,
    objects,
)


def test_builtin_objects_face_counts():
    expected = {"box": 6, "prism": 5, "frustum14": 14, "pentakis60": 60, "l_block": 8, "frame": 10}
    assert objects.names() == list(expected)
    for name, n in expected.items():
        poly = objects.get(name)
        assert poly.n_faces == n, name
        assert math.isclose(sum(f.area for f in poly.faces), poly.mesh.area, rel_tol=1e-9)


def test_paper_like_solids_have_non_parallel_faces():
    for name in ("frustum14", "pentakis60"):
        n = objects.get(name).normals
        dots = np.abs(n @ n.T)[np.triu_indices(len(n), 1)]
        assert np.sum(dots < 1 - 1e-6) > len(dots) // 2


def test_faces_are_planar_with_outward_normals_and_frames():
    for name in objects.names():
        poly = objects.get(name)
        centre = poly.mesh.center_mass
        for f in poly.faces:
            verts = poly.mesh.vertices[np.unique(poly.mesh.faces[f.triangles])]
            np.testing.assert_allclose(verts @ f.normal, f.offset, atol=1e-9)
            np.testing.assert_allclose(f.axes @ f.axes.T, np.eye(2), atol=1e-12)
            np.testing.assert_allclose(np.cross(f.axes[0], f.axes[1]), f.normal, atol=1e-12)
            assert math.isclose(f.polygon.area, f.area, rel_tol=1e-9)
            if poly.is_convex:
                assert f.normal @ (f.centroid() - centre) > 0


def test_non_convex_faces_and_holes():
    lb = objects.get("l_block")
    assert not lb.is_convex
    l_faces = [f for f in lb.faces if len(f.polygon.exterior.coords) - 1 == 6]
    assert len(l_faces) == 2 and all(not f.polygon.convex_hull.equals(f.polygon) for f in l_faces)
    fr = objects.get("frame")
    holed = [f for f in fr.faces if len(f.polygon.interiors) == 1]
    assert len(holed) == 2
    assert holed[0].area == pytest.approx(0.08 * 0.07 - 0.04 * 0.03, rel=1e-9)


def test_coplanar_triangles_merge_and_curved_surfaces_do_not():
    # A subdivided box still has 6 faces.
    box = trimesh.creation.box(extents=(1, 2, 3)).subdivide().subdivide()
    assert Polyhedron.from_trimesh(box, scale=0.05).n_faces == 6
    # A fine sphere has small angles between neighbours but no planar faces
    # larger than a triangle.
    sphere = trimesh.creation.icosphere(subdivisions=4)
    poly = Polyhedron.from_trimesh(sphere, scale=0.05)
    assert poly.n_faces == len(sphere.faces)


def test_locate_and_snap():
    box = objects.get("box")
    c = box.snap([[0.04, 0.01, 0.0], [0.0, 0.0, 0.02505], [-0.0401, 0.0, 0.0]])
    np.testing.assert_allclose(c.normals, [[1, 0, 0], [0, 0, 1], [-1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(c.points[1], [0, 0, 0.025], atol=1e-12)
    assert c.distances[1] == pytest.approx(5e-5)
    with pytest.raises(ContactOffSurfaceError, match=r"contact 1 at \(0, 0, 0\) is 0.025 m"):
        box.snap([[0.04, 0, 0], [0, 0, 0]])


def test_rigid_motion_keeps_faces():
    rng = np.random.default_rng(0)
    mesh = objects.get("pentakis60").mesh.copy()
    rot = random_rotation(rng)
    tf = np.eye(4)
    tf[:3, :3] = rot
    tf[:3, 3] = rng.normal(size=3)
    mesh.apply_transform(tf)
    poly = Polyhedron.from_trimesh(mesh)
    assert poly.n_faces == 60
    base = sorted(f.area for f in objects.get("pentakis60").faces)
    np.testing.assert_allclose(sorted(f.area for f in poly.faces), base, rtol=1e-9)


@pytest.mark.parametrize("ext", ["stl", "obj", "ply", "off", "glb"])
def test_file_formats_and_scale(tmp_path, ext):
    mesh = trimesh.creation.box(extents=(80, 60, 50))  # millimetres
    path = tmp_path / f"box.{ext}"
    mesh.export(path)
    poly = Polyhedron.from_file(path, scale=0.001)
    assert poly.n_faces == 6
    np.testing.assert_allclose(poly.mesh.extents, [0.08, 0.06, 0.05], rtol=1e-6)
    assert poly.source == str(path) and poly.scale == 0.001


def test_inverted_mesh_is_reoriented():
    mesh = trimesh.creation.box(extents=(1, 1, 1))
    mesh.invert()
    poly = Polyhedron.from_trimesh(mesh)
    assert poly.mesh.volume > 0
    for f in poly.faces:
        assert f.normal @ f.centroid() > 0


def test_bad_meshes(tmp_path):
    with pytest.raises(MeshLoadError, match="no such file"):
        Polyhedron.from_file(tmp_path / "missing.stl")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(MeshLoadError, match=r"unsupported file type '\.txt'"):
        Polyhedron.from_file(tmp_path / "notes.txt")
    (tmp_path / "garbage.stl").write_bytes(b"\x00\x01 this is not an stl")
    with pytest.raises(MeshLoadError, match=r"garbage\.stl"):
        Polyhedron.from_file(tmp_path / "garbage.stl")
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(MeshLoadError, match="no triangles"):
        Polyhedron.from_file(tmp_path / "empty.obj")
    with pytest.raises(MeshLoadError, match="directory"):
        Polyhedron.from_file(tmp_path)
    open_box = trimesh.creation.box()
    open_box.update_faces(np.arange(len(open_box.faces)) != 0)
    with pytest.raises(NonWatertightMeshError, match="3 edge"):
        Polyhedron.from_trimesh(open_box)
    flat = trimesh.Trimesh(
        vertices=[[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]],
        faces=[[0, 1, 2], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
        process=False,
    )
    with pytest.raises((DegenerateMeshError, NonWatertightMeshError)):
        Polyhedron.from_trimesh(flat)


def test_zero_area_triangle_is_dropped_with_a_note():
    v, f = sliver_cube()
    mesh = trimesh.Trimesh(vertices=np.array(v, float), faces=f, process=False)
    assert mesh.area_faces.min() == 0.0
    poly = Polyhedron.from_trimesh(mesh)
    assert poly.n_faces == 6 and poly.mesh.volume == pytest.approx(1.0)
    assert poly.notes == ("1 triangle(s) of zero area dropped (they add no surface)",)
    assert len(poly.mesh.faces) == len(f) - 1


def test_unknown_object_lists_choices():
    with pytest.raises(UnknownObjectError, match="built-in objects: box, prism, frustum14"):
        objects.get("sphere")


def test_zero_area_sliver_in_a_t_junction_is_removed_without_opening_the_mesh():
    # A box edge p-q gets a midpoint x on one side only (a T-junction), closed by a
    # sliver (p, x, q) of zero area, as CAD exports do.
    box = trimesh.creation.box(extents=(0.06, 0.05, 0.04))
    v, f = np.array(box.vertices), [list(t) for t in np.asarray(box.faces).tolist()]
    a = 0
    p, q, _d = f[a]
    b = next(i for i, t in enumerate(f) if i != a and p in t and q in t)
    e = next(w for w in f[b] if w not in (p, q))
    x = len(v)
    v = np.vstack([v, (v[p] + v[q]) / 2])
    f[b] = [q, x, e]
    f += [[x, p, e], [p, x, q]]
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.area_faces.min() == 0.0
    poly = Polyhedron.from_trimesh(mesh)
    assert poly.notes == ("1 triangle(s) of zero area dropped (they add no surface)",)
    assert poly.n_faces == 6 and poly.mesh.volume == pytest.approx(0.06 * 0.05 * 0.04)
    assert poly.mesh.area_faces.min() > 0.0
