"""Faces of several triangles: the batched construction against the one-face construction.

``_multi_faces`` builds every face of several triangles with one shapely call
per triangle count and cheap per-face arithmetic. The reference here is the
construction it replaced, one face at a time with NumPy's own functions
(``np.linalg.norm``, ``np.cross``, ``np.mean``, ``np.unique``, one shapely
union per face). Every field must be equal bit for bit (the polygons vertex for
vertex), since any rounding difference would change the seeded results that
follow (initial grasps, regions, plans).
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh
from helpers import random_nonconvex_polyhedron

from handgrasp import Polyhedron, objects


def _one_face(tri_idx: np.ndarray, m: trimesh.Trimesh) -> tuple:
    """Normal, offset, area, origin, axes and polygon of one face, NumPy's functions throughout."""
    normals, areas = np.asarray(m.face_normals), np.asarray(m.area_faces)
    w = areas[tri_idx]
    n = (normals[tri_idx] * w[:, None]).sum(axis=0)
    n /= np.linalg.norm(n)
    tris = np.asarray(m.triangles)[tri_idx]
    verts = np.asarray(m.vertices)[np.unique(np.asarray(m.faces)[tri_idx])]
    offset = float(np.mean(verts @ n))
    big = tris[int(np.argmax(w))]
    edges = np.roll(big, -1, axis=0) - big
    e = edges[int(np.argmax(np.linalg.norm(edges, axis=1)))]
    u = e - (e @ n) * n
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    centre = verts.mean(axis=0)
    origin = centre - (centre @ n - offset) * n
    axes = np.vstack([u, v])
    poly = shapely.union_all(shapely.polygons((tris - origin) @ axes.T), grid_size=None)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    return n, offset, float(w.sum()), origin, axes, poly


def _meshes() -> list[Polyhedron]:
    torus = trimesh.creation.torus(0.045, 0.018, major_sections=48, minor_sections=24)
    capsule = trimesh.creation.capsule(height=0.054, radius=0.028, count=[24, 24])
    cylinder = trimesh.creation.cylinder(radius=0.03, height=0.08, sections=40)
    box = trimesh.creation.box((0.04, 0.03, 0.02)).subdivide().subdivide()
    rng = np.random.default_rng(5)
    turned = torus.copy()
    turned.apply_transform(trimesh.transformations.random_rotation_matrix(rng.random(3)))
    turned.apply_translation(rng.normal(size=3) * 0.1)
    return [
        Polyhedron.from_trimesh(torus, source="torus"),  # quads of two triangles
        Polyhedron.from_trimesh(turned, source="turned torus"),  # the same, off the axes
        Polyhedron.from_trimesh(capsule, source="capsule"),
        Polyhedron.from_trimesh(cylinder, source="cylinder"),  # fans of many triangles
        Polyhedron.from_trimesh(box, source="subdivided box"),  # 16 triangles per face
        objects.get("l_block"),  # non-convex faces
        objects.get("frame"),  # faces with holes
        random_nonconvex_polyhedron(np.random.default_rng(3)),
    ]


@pytest.mark.parametrize("poly", _meshes(), ids=lambda p: p.source)
def test_faces_of_several_triangles_equal_the_one_face_construction(poly):
    multi = [f for f in poly.faces if len(f.triangles) > 1]
    assert multi, "the mesh should have faces of several triangles"
    for f in multi:
        n, offset, area, origin, axes, polygon = _one_face(np.asarray(f.triangles), poly.mesh)
        assert np.array_equal(f.normal, n) and f.offset == offset and f.area == area
        assert np.array_equal(f.origin, origin) and np.array_equal(f.axes, axes)
        assert shapely.to_wkb(f.polygon) == shapely.to_wkb(polygon)


def test_two_triangles_without_a_shared_edge_take_the_one_face_path():
    # Two coplanar triangles of a subdivided box face that share one vertex only:
    # the batched two-triangle path needs four vertices and hands them on.
    from handgrasp.polyhedron import _multi_faces, _pair_frames

    poly = Polyhedron.from_trimesh(trimesh.creation.box((0.04, 0.03, 0.02)).subdivide())
    m = poly.mesh
    tris = np.asarray(poly.faces[0].triangles)
    verts = np.asarray(m.faces)[tris]
    a, b = next(
        (i, j)
        for i in range(len(tris))
        for j in range(i + 1, len(tris))
        if len(set(verts[i]) & set(verts[j])) == 1
    )
    group = np.array([tris[a], tris[b]])
    normals, areas = np.asarray(m.face_normals), np.asarray(m.area_faces)
    args = (np.asarray(m.triangles), np.asarray(m.faces), np.asarray(m.vertices), normals, areas)
    assert _pair_frames(group[None], *args) is None
    (face,) = _multi_faces(np.array([0]), [group], m, normals, areas)
    n, offset, area, origin, axes, polygon = _one_face(group, m)
    assert np.array_equal(face.normal, n) and face.offset == offset and face.area == area
    assert np.array_equal(face.origin, origin) and np.array_equal(face.axes, axes)
    assert shapely.to_wkb(face.polygon) == shapely.to_wkb(polygon)
