"""Polyhedral objects: the planar faces of a closed triangle mesh.

A *face* is a maximal connected planar region of the boundary: adjacent
triangles whose normals agree within ``MeshTolerances.coplanar_angle`` and
whose vertices lie within ``MeshTolerances.coplanar_distance`` of a common
plane are merged; a lone triangle is a face too. Each face carries its
outward unit normal, area, an orthonormal 2-D frame on its plane and its
boundary as a (possibly non-convex, possibly holed) polygon in that frame.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from shapely.geometry.base import BaseGeometry

from handgrasp._validate import as_points, as_positive, readonly
from handgrasp.exceptions import (
    ContactOffSurfaceError,
    DegenerateMeshError,
    MeshLoadError,
    NonWatertightMeshError,
)

#: File suffixes trimesh reads as triangle meshes (case-insensitive).
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".3mf", ".dae")


@dataclass(frozen=True)
class MeshTolerances:
    """Geometric tolerances of a polyhedron; lengths relative to the object size.

    ``size`` is the diagonal of the object's axis-aligned bounding box [m].
    """

    #: Largest angle [rad] between triangle normals merged into one face.
    coplanar_angle: float = 1e-3
    #: Largest distance of a face vertex from the face plane, as a fraction of size.
    coplanar_distance: float = 1e-5
    #: Largest distance of a contact from the surface, as a fraction of size.
    contact_distance: float = 1e-3
    #: Triangles with area below ``(area * size)**2`` count as degenerate.
    degenerate_area: float = 1e-10


@dataclass(frozen=True, eq=False)
class Face:
    """One maximal planar face of a polyhedron."""

    #: Index in ``Polyhedron.faces``.
    index: int
    #: Outward unit normal, shape (3,).
    normal: np.ndarray
    #: Plane offset [m]: points x of the face satisfy ``normal . x = offset``.
    offset: float
    #: Area [m^2].
    area: float
    #: A point on the plane, origin of the 2-D frame, shape (3,).
    origin: np.ndarray
    #: Rows are the in-plane unit axes (u, v), with ``u x v = normal``; shape (2, 3).
    axes: np.ndarray
    #: Boundary in (u, v) coordinates [m]: a shapely Polygon or MultiPolygon.
    polygon: BaseGeometry
    #: Indices of the mesh triangles merged into this face.
    triangles: np.ndarray

    def to_plane(self, points: npt.ArrayLike) -> np.ndarray:
        """Project 3-D points to (u, v) coordinates, shape (n, 2)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return (p - self.origin) @ self.axes.T

    def from_plane(self, uv: npt.ArrayLike) -> np.ndarray:
        """Lift (u, v) coordinates to 3-D points on the plane, shape (n, 3)."""
        q = np.asarray(uv, dtype=float).reshape(-1, 2)
        return self.origin + q @ self.axes

    def centroid(self) -> np.ndarray:
        """Area centroid of the face, shape (3,)."""
        c = self.polygon.centroid
        return self.from_plane([[c.x, c.y]])[0]


@dataclass(frozen=True)
class Contacts:
    """Contact points snapped to an object's faces."""

    #: Points on the surface [m], shape (n, 3).
    points: np.ndarray
    #: Face index of each point, shape (n,).
    faces: np.ndarray
    #: Outward unit normals (the faces' normals), shape (n, 3).
    normals: np.ndarray
    #: Distance [m] each input point was moved to reach the surface, shape (n,).
    distances: np.ndarray


@dataclass(frozen=True)
class FaceArrays:
    """Per-face data of a polyhedron as flat arrays, for whole-mesh vectorised tests.

    Built once per polyhedron (:attr:`Polyhedron.face_arrays`) and read-only.
    """

    #: Outward unit normals, shape (F, 3).
    normals: np.ndarray
    #: Plane offsets [m], shape (F,): ``normal . x = offset`` on the face.
    offsets: np.ndarray
    #: Origins of the 2-D frames, shape (F, 3).
    origins: np.ndarray
    #: In-plane unit axes (u, v) per face, shape (F, 2, 3).
    axes: np.ndarray
    #: 2-D bounding boxes (min u, min v, max u, max v) [m], shape (F, 4).
    bounds: np.ndarray
    #: Areas [m^2], shape (F,).
    areas: np.ndarray
    #: The face polygons (2-D frame) as a shapely geometry array, shape (F,).
    polygons: np.ndarray
    #: Vertices of the faces' outer rings in 3-D [m], concatenated, shape (V, 3).
    #: A convex set holding them holds the whole face.
    ring_points: np.ndarray
    #: ``ring_points[ring_start[f]:ring_start[f + 1]]`` are face f's, shape (F + 1,).
    ring_start: np.ndarray
    #: Centre [m] (3-D) and radius [m] of a circle on each face plane enclosing it.
    centres: np.ndarray
    radii: np.ndarray
    #: Pairs of faces sharing a mesh edge, shape (E, 2), each pair once (i < j).
    adjacency: np.ndarray

    @property
    def ring_counts(self) -> np.ndarray:
        """Outer-ring vertex count per face, shape (F,)."""
        return np.diff(self.ring_start)

    def ring_rows(self, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For a batch of rows on ``faces``: (row of each vertex, vertex index).

        The vertices of ``faces[r]`` appear as rows ``r``, in ring order.
        """
        counts = self.ring_counts[faces]
        rows = np.repeat(np.arange(len(faces)), counts)
        first = np.repeat(self.ring_start[faces] - np.cumsum(counts) + counts, counts)
        return rows, first + np.arange(int(counts.sum()))

    def to_plane(self, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
        """2-D coordinates of ``points[i]`` in the frame of ``faces[i]``, shape (n, 2)."""
        return np.einsum("nj,nkj->nk", points - self.origins[faces], self.axes[faces])

    def from_plane(self, faces: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """3-D points of ``uv[i]`` on ``faces[i]``, shape (n, 3)."""
        return self.origins[faces] + np.einsum("nk,nkj->nj", uv, self.axes[faces])


@dataclass(frozen=True, eq=False)
class Polyhedron:
    """A closed polyhedral object as planar faces with outward normals.

    Build with :meth:`from_file`, :meth:`from_trimesh` or ``objects.get(name)``.
    """

    #: The closed, outward-oriented triangle mesh [m].
    mesh: trimesh.Trimesh
    #: The maximal planar faces.
    faces: tuple[Face, ...]
    #: Face index of each mesh triangle, shape (n_triangles,).
    triangle_faces: np.ndarray
    #: Where the object came from (file path or ``builtin:<name>``).
    source: str
    #: Factor applied to the source's units to get metres.
    scale: float
    tolerances: MeshTolerances = field(default_factory=MeshTolerances)

    # -- construction ------------------------------------------------------ #

    @classmethod
    def from_file(
        cls,
        path: str | os.PathLike[str],
        scale: float = 1.0,
        *,
        tolerances: MeshTolerances | None = None,
    ) -> Polyhedron:
        """Load any mesh file trimesh reads (STL, OBJ, PLY, OFF, GLB, ...).

        Parameters
        ----------
        path : path-like
            The mesh file.
        scale : float
            Factor converting the file's units to metres (e.g. 0.001 for mm).

        Raises:
            MeshLoadError: missing, unreadable, not a mesh, or empty.
            NonWatertightMeshError, DegenerateMeshError: see :meth:`from_trimesh`.
            InvalidArgumentError: ``scale`` not positive and finite.
        """
        scale = as_positive("scale", scale)
        source = str(path)
        p = Path(path)
        if not p.exists():
            raise MeshLoadError(source, "no such file")
        if p.is_dir():
            raise MeshLoadError(source, "it is a directory, not a mesh file")
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise MeshLoadError(
                source,
                f"unsupported file type {p.suffix or '(none)'!r}; "
                f"mesh files are {', '.join(MESH_SUFFIXES)}",
            )
        try:
            loaded = trimesh.load(str(p), force="mesh", process=True)
        except Exception as exc:  # trimesh raises many types for bad files
            raise MeshLoadError(
                source, f"not a readable mesh ({type(exc).__name__}: {exc})"
            ) from None
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise MeshLoadError(source, "the file holds no triangles (not a mesh, or an empty one)")
        return cls.from_trimesh(loaded, scale=scale, source=source, tolerances=tolerances)

    @classmethod
    def from_trimesh(
        cls,
        mesh: trimesh.Trimesh,
        *,
        scale: float = 1.0,
        source: str = "trimesh",
        tolerances: MeshTolerances | None = None,
    ) -> Polyhedron:
        """Build a polyhedron from a closed triangle mesh (copied, not modified).

        Raises:
            MeshLoadError: the mesh is empty.
            DegenerateMeshError: triangles of zero area, or no enclosed volume.
            NonWatertightMeshError: open boundary or inconsistent winding.
        """
        tol = tolerances or MeshTolerances()
        scale = as_positive("scale", scale)
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise MeshLoadError(source, "the mesh holds no triangles")
        m = trimesh.Trimesh(
            vertices=np.asarray(mesh.vertices, dtype=float) * scale,
            faces=np.asarray(mesh.faces),
            process=True,
        )
        if not np.all(np.isfinite(m.vertices)):
            raise MeshLoadError(source, "vertex coordinates include NaN or infinity")
        # Triangles whose vertices merged into one another are artefacts; drop them.
        faces = m.faces
        collapsed = (
            (faces[:, 0] == faces[:, 1])
            | (faces[:, 1] == faces[:, 2])
            | (faces[:, 0] == faces[:, 2])
        )
        if collapsed.any():
            m.update_faces(~collapsed)
            m.remove_unreferenced_vertices()
        if len(m.faces) == 0:
            raise DegenerateMeshError(source, "every triangle has zero area")
        size = float(np.linalg.norm(m.bounds[1] - m.bounds[0]))
        if size <= 0.0:
            raise DegenerateMeshError(source, "all vertices coincide")
        tiny = m.area_faces < (tol.degenerate_area * size) ** 2
        if tiny.any():
            raise DegenerateMeshError(
                source,
                f"{int(tiny.sum())} triangle(s) of zero area (first: triangle "
                f"{int(np.flatnonzero(tiny)[0])}); remove or repair them",
            )
        if not m.is_watertight:
            open_edges = _count_open_edges(m)
            raise NonWatertightMeshError(
                source, f"{open_edges} edge(s) are not shared by two triangles"
            )
        if not m.is_winding_consistent:
            raise NonWatertightMeshError(source, "triangle winding is inconsistent")
        if m.volume < 0.0:
            m.invert()
        if not m.volume > (1e-9 * size) ** 3:
            raise DegenerateMeshError(source, "the mesh encloses no volume")
        faces_out, tri_faces = _merge_planar_faces(m, tol, size)
        return cls(m, faces_out, readonly(tri_faces), source, scale, tol)

    # -- properties ---------------------------------------------------------- #

    @property
    def n_faces(self) -> int:
        """Number of maximal planar faces."""
        return len(self.faces)

    @property
    def size(self) -> float:
        """Diagonal of the axis-aligned bounding box [m]."""
        return float(np.linalg.norm(self.mesh.bounds[1] - self.mesh.bounds[0]))

    @property
    def is_convex(self) -> bool:
        """True when the object is convex."""
        return bool(self.mesh.is_convex)

    @property
    def normals(self) -> np.ndarray:
        """Outward unit normals of the faces, shape (n_faces, 3)."""
        return self.face_arrays.normals

    @functools.cached_property
    def face_arrays(self) -> FaceArrays:
        """The faces as flat read-only arrays (built on first use, then kept)."""
        return _face_arrays(self)

    @property
    def contact_tolerance(self) -> float:
        """Largest distance [m] of an accepted contact from the surface."""
        return self.tolerances.contact_distance * self.size

    # -- queries ------------------------------------------------------------- #

    def locate(self, points: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface point, its face, and the distance, for each point.

        Returns
        -------
        closest : ndarray, shape (n, 3)
        faces : ndarray of int, shape (n,)
        distances : ndarray, shape (n,) [m]
        """
        pts = as_points("points", points)
        closest, dist, tri = trimesh.proximity.closest_point(self.mesh, pts)
        return np.asarray(closest), self.triangle_faces[np.asarray(tri)], np.asarray(dist)

    def snap(self, points: npt.ArrayLike, *, tolerance: float | None = None) -> Contacts:
        """Snap contact points onto the surface and attach their faces' normals.

        Raises:
            ContactOffSurfaceError: a point is farther than ``tolerance`` (default
                :attr:`contact_tolerance`) from the surface.
        """
        pts = as_points("contacts", points)
        tol = self.contact_tolerance if tolerance is None else tolerance
        closest, faces, dist = self.locate(pts)
        for i, d in enumerate(dist):
            if d > tol:
                raise ContactOffSurfaceError(i, pts[i], float(d), tol)
        # Put each point exactly on its face plane.
        normals = self.normals[faces]
        offsets = np.array([self.faces[f].offset for f in faces])
        on_plane = closest - (np.einsum("ij,ij->i", closest, normals) - offsets)[:, None] * normals
        return Contacts(
            readonly(on_plane), readonly(faces.astype(int)), readonly(normals), readonly(dist)
        )

    def describe(self) -> dict[str, Any]:
        """A JSON-ready summary (source, scale, face count)."""
        return {"source": self.source, "scale": self.scale, "n_faces": self.n_faces}


def _face_arrays(poly: Polyhedron) -> FaceArrays:
    faces = poly.faces
    n = len(faces)
    polygons = np.empty(n, dtype=object)
    polygons[:] = [f.polygon for f in faces]
    origins = np.array([f.origin for f in faces]).reshape(n, 3)
    axes = np.array([f.axes for f in faces]).reshape(n, 2, 3)
    parts, part_face = shapely.get_parts(polygons, return_index=True)
    rings = shapely.get_exterior_ring(parts)
    coords, ring_idx = shapely.get_coordinates(rings, return_index=True)
    # Drop each ring's closing point (a repeat of its first).
    last = np.r_[ring_idx[1:] != ring_idx[:-1], True]
    coords, vface = coords[~last], part_face[ring_idx[~last]]
    order = np.argsort(vface, kind="stable")
    coords, vface = coords[order], vface[order]
    ring_start = np.searchsorted(vface, np.arange(n + 1))
    ring_points = origins[vface] + np.einsum("nk,nkj->nj", coords, axes[vface])
    bounds = shapely.bounds(polygons).reshape(n, 4)
    c2 = 0.5 * (bounds[:, :2] + bounds[:, 2:])
    radii = np.zeros(n)
    np.maximum.at(radii, vface, np.linalg.norm(coords - c2[vface], axis=1))
    centres = origins + np.einsum("nk,nkj->nj", c2, axes)
    adj = poly.triangle_faces[np.asarray(poly.mesh.face_adjacency, dtype=int).reshape(-1, 2)]
    adj = np.sort(adj[adj[:, 0] != adj[:, 1]], axis=1)
    adj = np.unique(adj, axis=0) if len(adj) else np.zeros((0, 2), dtype=int)
    return FaceArrays(
        normals=readonly(np.array([f.normal for f in faces]).reshape(n, 3)),
        offsets=readonly(np.array([f.offset for f in faces], dtype=float)),
        origins=readonly(origins),
        axes=readonly(axes),
        bounds=readonly(bounds),
        areas=readonly(np.array([f.area for f in faces], dtype=float)),
        polygons=readonly(polygons),
        ring_points=readonly(ring_points),
        ring_start=readonly(ring_start),
        centres=readonly(centres),
        radii=readonly(radii),
        adjacency=readonly(adj),
    )


def _count_open_edges(m: trimesh.Trimesh) -> int:
    edges = np.sort(m.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int(np.sum(counts != 2))


def _merge_planar_faces(
    m: trimesh.Trimesh, tol: MeshTolerances, size: float
) -> tuple[tuple[Face, ...], np.ndarray]:
    """Group adjacent coplanar triangles into maximal planar faces."""
    normals = np.asarray(m.face_normals)
    tris = np.asarray(m.triangles)
    n_tri = len(tris)
    dist_tol = tol.coplanar_distance * size
    cos_tol = math.cos(tol.coplanar_angle)
    adj = np.asarray(m.face_adjacency)
    if len(adj):
        a, b = adj[:, 0], adj[:, 1]
        same_dir = np.einsum("ij,ij->i", normals[a], normals[b]) > cos_tol
        # The far vertex of b must be on a's plane (and vice versa).
        off_a = np.einsum("ij,ij->i", normals[a], tris[a, 0])
        off_b = np.einsum("ij,ij->i", normals[b], tris[b, 0])
        db = np.abs(np.einsum("ikj,ij->ik", tris[b], normals[a]) - off_a[:, None]).max(axis=1)
        da = np.abs(np.einsum("ikj,ij->ik", tris[a], normals[b]) - off_b[:, None]).max(axis=1)
        keep = same_dir & (db <= dist_tol) & (da <= dist_tol)
        graph = coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(n_tri, n_tri))
        _, labels = connected_components(graph, directed=False)
    else:
        labels = np.arange(n_tri)
    order = np.argsort(labels, kind="stable")
    splits = np.flatnonzero(np.diff(labels[order])) + 1
    comps = np.split(order, splits)
    sizes = np.diff(np.r_[0, splits, n_tri])
    # Lone triangles are flat by definition and get their faces in one batch.
    single = np.flatnonzero(np.bincount(labels)[labels] == 1)
    groups: list[np.ndarray] = [single[k : k + 1] for k in range(len(single))]
    for comp, sz in zip(comps, sizes, strict=True):
        if sz > 1:
            groups.extend(
                _split_until_flat(
                    comp, m, normals, adj_pairs=adj, cos_tol=cos_tol, dist_tol=dist_tol
                )
            )
    # Deterministic order: by descending area, ties by lowest triangle index.
    areas = np.asarray(m.area_faces)
    g_area = np.array([float(areas[g].sum()) if len(g) > 1 else areas[g[0]] for g in groups])
    g_min = np.array([int(g.min()) if len(g) > 1 else int(g[0]) for g in groups])
    rank = np.lexsort((g_min, -g_area))
    groups = [groups[k] for k in rank]
    tri_faces = np.empty(n_tri, dtype=int)
    for idx, g in enumerate(groups):
        tri_faces[g] = idx
    is_single = np.array([len(g) == 1 for g in groups], dtype=bool)
    faces: list[Face | None] = [None] * len(groups)
    lone = np.flatnonzero(is_single)
    if len(lone):
        tri_idx = np.array([groups[k][0] for k in lone], dtype=int)
        for k, face in zip(lone, _lone_faces(lone, tri_idx, m, normals, areas), strict=True):
            faces[k] = face
    for k in np.flatnonzero(~is_single):
        faces[k] = _make_face(int(k), groups[k], m, normals, areas)
    return tuple(f for f in faces if f is not None), tri_faces


def _lone_faces(
    index: np.ndarray,
    tri_idx: np.ndarray,
    m: trimesh.Trimesh,
    normals: np.ndarray,
    areas: np.ndarray,
) -> list[Face]:
    """Faces of single triangles, built together (the frames as in :func:`_make_face`)."""
    k = len(tri_idx)
    tris = np.asarray(m.triangles)[tri_idx]  # (k, 3, 3)
    n = normals[tri_idx]
    offset = np.einsum("kvj,kj->kv", tris, n).mean(axis=1)
    edges = np.roll(tris, -1, axis=1) - tris
    longest = np.argmax(np.linalg.norm(edges, axis=2), axis=1)
    e = edges[np.arange(k), longest]
    u = e - np.einsum("kj,kj->k", e, n)[:, None] * n
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(n, u)
    centre = tris.mean(axis=1)
    origin = centre - (np.einsum("kj,kj->k", centre, n) - offset)[:, None] * n
    axes = np.stack([u, v], axis=1)  # (k, 2, 3)
    uv = np.einsum("kvj,kaj->kva", tris - origin[:, None, :], axes)
    polys = shapely.polygons(uv)
    # Shared read-only blocks; each face holds views of its rows.
    n, origin, axes = readonly(n.copy()), readonly(origin), readonly(axes)
    tri_col = readonly(tri_idx.reshape(-1, 1).copy())
    return [
        Face(
            index=int(index[i]),
            normal=n[i],
            offset=float(offset[i]),
            area=float(areas[tri_idx[i]]),
            origin=origin[i],
            axes=axes[i],
            polygon=polys[i],
            triangles=tri_col[i],
        )
        for i in range(k)
    ]


def _split_until_flat(
    comp: np.ndarray,
    m: trimesh.Trimesh,
    normals: np.ndarray,
    *,
    adj_pairs: np.ndarray,
    cos_tol: float,
    dist_tol: float,
) -> list[np.ndarray]:
    """Return ``comp`` if it is flat, else split it by region growing from seeds.

    Pairwise merging can drift along a finely tessellated curved surface; a
    face must be flat as a whole, so such a component is regrown against the
    plane of its seed triangle.
    """
    verts = np.asarray(m.vertices)[np.unique(np.asarray(m.faces)[comp])]
    n0 = normals[comp].mean(axis=0)
    n0 /= np.linalg.norm(n0)
    spread = np.ptp(verts @ n0) if len(verts) else 0.0
    if spread <= 2.0 * dist_tol and np.all(normals[comp] @ n0 > cos_tol):
        return [comp]
    members = set(comp.tolist())
    neighbours: dict[int, list[int]] = {t: [] for t in members}
    for a, b in adj_pairs:
        if a in members and b in members:
            neighbours[int(a)].append(int(b))
            neighbours[int(b)].append(int(a))
    areas = np.asarray(m.area_faces)
    tris = np.asarray(m.triangles)
    unassigned = set(members)
    out = []
    for seed in sorted(members, key=lambda t: -areas[t]):
        if seed not in unassigned:
            continue
        ns, off = normals[seed], float(normals[seed] @ tris[seed, 0])
        region, stack = [seed], [seed]
        unassigned.discard(seed)
        while stack:
            t = stack.pop()
            for nb in neighbours[t]:
                if (
                    nb in unassigned
                    and normals[nb] @ ns > cos_tol
                    and np.all(np.abs(tris[nb] @ ns - off) <= dist_tol)
                ):
                    unassigned.discard(nb)
                    region.append(nb)
                    stack.append(nb)
        out.append(np.array(sorted(region)))
    return out


def _make_face(
    index: int, tri_idx: np.ndarray, m: trimesh.Trimesh, normals: np.ndarray, areas: np.ndarray
) -> Face:
    w = areas[tri_idx]
    n = (normals[tri_idx] * w[:, None]).sum(axis=0)
    n /= np.linalg.norm(n)
    tris = np.asarray(m.triangles)[tri_idx]  # (k, 3, 3)
    vertex_ids = np.unique(np.asarray(m.faces)[tri_idx])
    verts = np.asarray(m.vertices)[vertex_ids]
    offset = float(np.mean(verts @ n))
    # In-plane frame: u along the longest edge of the largest triangle (stable
    # under rigid motions of the mesh), v = n x u.
    big = tris[int(np.argmax(w))]
    edges = np.roll(big, -1, axis=0) - big
    e = edges[int(np.argmax(np.linalg.norm(edges, axis=1)))]
    u = e - (e @ n) * n
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    centre = verts.mean(axis=0)
    origin = centre - (centre @ n - offset) * n
    axes = np.vstack([u, v])
    uv = (tris - origin) @ axes.T  # (k, 3, 2)
    polys = shapely.polygons(uv)
    poly = shapely.union_all(polys, grid_size=None)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    return Face(
        index=index,
        normal=readonly(n),
        offset=offset,
        area=float(w.sum()),
        origin=readonly(origin),
        axes=readonly(axes),
        polygon=poly,
        triangles=readonly(np.asarray(tri_idx)),
    )
