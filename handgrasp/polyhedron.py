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
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import shapely
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from shapely.geometry.base import BaseGeometry

from handgrasp._nearest import TriangleIndex, closest_points
from handgrasp._validate import as_points, as_positive, readonly
from handgrasp.exceptions import (
    AmbiguousContactError,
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
    #: So do triangles whose height (twice the area over the longest edge) is below
    #: this fraction of size: collinear vertices to rounding, with a long edge.
    degenerate_height: float = 1e-10
    #: Repair merges vertices closer than this fraction of size.
    repair_merge_distance: float = 1e-5
    #: Repair fills a hole when its area is at most this fraction of the mesh's area.
    repair_hole_area: float = 0.01


#: Edges of a union shorter than this fraction of the size are rounding artefacts
#: (manifold3d computes in single precision through trimesh).
UNION_SHORT_EDGE = 1e-7

#: Union vertices within this fraction of the size of an input vertex or plane are
#: put back on it (single-precision rounding is about 3e-8 of the size).
UNION_RESTORE = 1e-6

#: Sizes [m] (bounding-box diagonal) outside which a mesh is probably not in metres.
PLAUSIBLE_SIZE_M = (0.005, 2.0)


class MeshScaleWarning(UserWarning):
    """The object is far larger or smaller than a hand-held object in metres."""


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


def expand_ranges(start: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``r`` and indices ``start[r] .. start[r] + count[r] - 1``, concatenated.

    Returns (row of each index, the indices), both of length ``count.sum()``.
    """
    rows = np.repeat(np.arange(len(count)), count)
    first = np.repeat(start - np.cumsum(count) + count, count)
    return rows, first + np.arange(int(np.sum(count)))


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
        return expand_ranges(self.ring_start[faces], self.ring_counts[faces])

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
    #: What loading did to the mesh, one line each (bodies merged, triangles dropped,
    #: repairs); empty for a clean single-body mesh.
    notes: tuple[str, ...] = ()

    # -- construction ------------------------------------------------------ #

    @classmethod
    def from_file(
        cls,
        path: str | os.PathLike[str],
        scale: float = 1.0,
        *,
        tolerances: MeshTolerances | None = None,
        repair: bool = False,
    ) -> Polyhedron:
        """Load any mesh file trimesh reads (STL, OBJ, PLY, OFF, GLB, ...).

        Parameters
        ----------
        path : path-like
            The mesh file.
        scale : float
            Factor converting the file's units to metres (e.g. 0.001 for mm).
        repair : bool
            Merge near-duplicate vertices, fill small holes and re-orient
            triangles before the checks (see :meth:`from_trimesh`).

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
            # Unprocessed, so that the bodies the file defines stay apart even where
            # they share vertex positions (from_trimesh merges vertices itself).
            loaded = trimesh.load(str(p), force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types for bad files
            truncated = _truncated_stl(p)
            raise MeshLoadError(
                source, truncated or f"not a readable mesh ({type(exc).__name__}: {exc})"
            ) from None
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise MeshLoadError(
                source,
                _truncated_stl(p) or "the file holds no triangles (not a mesh, or an empty one)",
            )
        return cls.from_trimesh(
            loaded, scale=scale, source=source, tolerances=tolerances, repair=repair
        )

    @classmethod
    def from_trimesh(
        cls,
        mesh: trimesh.Trimesh,
        *,
        scale: float = 1.0,
        source: str = "trimesh",
        tolerances: MeshTolerances | None = None,
        repair: bool = False,
    ) -> Polyhedron:
        """Build a polyhedron from a closed triangle mesh (copied, not modified).

        The mesh becomes the solid it describes: triangles of zero area are
        dropped (they add no surface), and a mesh of several closed bodies --
        a convex decomposition, a CAD assembly, pieces that touch or overlap --
        becomes their boolean union (manifold3d through ``trimesh.boolean``),
        so that faces inside the solid and coincident faces of touching bodies
        never become contact faces. Inward-facing bodies are cavities and are
        subtracted. What was done is listed in :attr:`notes`. A mesh whose
        size (bounding-box diagonal) is outside :data:`PLAUSIBLE_SIZE_M` gets a
        :class:`MeshScaleWarning` naming ``scale``.

        Parameters
        ----------
        mesh : trimesh.Trimesh
            The mesh, in the units ``scale`` converts to metres.
        repair : bool
            First merge vertices closer than
            ``MeshTolerances.repair_merge_distance`` (relative to size), fill
            holes of area up to ``repair_hole_area`` of the mesh's area, and
            make the winding consistent and outward.

        Raises:
            MeshLoadError: the mesh is empty or has non-finite vertices.
            DegenerateMeshError: every triangle has zero area, or no enclosed volume.
            NonWatertightMeshError: a body with an open boundary or inconsistent
                winding (the message suggests ``repair`` when it was off).
        """
        tol = tolerances or MeshTolerances()
        scale = as_positive("scale", scale)
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise MeshLoadError(source, "the mesh holds no triangles")
        vertices = np.asarray(mesh.vertices, dtype=float) * scale
        if not np.all(np.isfinite(vertices)):
            raise MeshLoadError(source, "vertex coordinates include NaN or infinity")
        raw = trimesh.Trimesh(vertices=vertices, faces=np.asarray(mesh.faces), process=False)
        m = raw.copy()
        m.merge_vertices()
        notes: list[str] = []
        _drop_collapsed(m)
        if len(m.faces) == 0:
            raise DegenerateMeshError(source, "every triangle has zero area")
        size = float(np.linalg.norm(m.bounds[1] - m.bounds[0]))
        if size <= 0.0:
            raise DegenerateMeshError(source, "all vertices coincide")
        dropped = _drop_zero_area(m, tol, size)
        if dropped:
            notes.append(f"{dropped} triangle(s) of zero area dropped (they add no surface)")
        if len(m.faces) == 0:
            raise DegenerateMeshError(source, "every triangle has zero area")
        if repair:
            notes += _repair(m, tol, size)
        m, solid_notes = _solid(m, raw, source, tol, size, repair)
        notes += solid_notes
        if m.volume < 0.0:
            # Rebuilt rather than ``invert()``: that keeps stale cached normals.
            m = trimesh.Trimesh(m.vertices, np.fliplr(m.faces), process=False)
        if not m.volume > (1e-9 * size) ** 3:
            raise DegenerateMeshError(source, "the mesh encloses no volume")
        lo, hi = PLAUSIBLE_SIZE_M
        if not lo <= size <= hi:
            warnings.warn(
                f"mesh {source!r} is {size:.4g} m across (bounding-box diagonal), outside "
                f"{lo * 1e3:g} mm to {hi:g} m: are its units metres? give the factor to "
                "metres with --scale (scale= in Python), e.g. --scale 0.001 for millimetres",
                MeshScaleWarning,
                stacklevel=2,
            )
        faces_out, tri_faces = _merge_planar_faces(m, tol, size)
        _check_no_coincident_faces(faces_out, tol, size, source)
        return cls(m, faces_out, readonly(tri_faces), source, scale, tol, tuple(notes))

    # -- properties ---------------------------------------------------------- #

    @property
    def n_faces(self) -> int:
        """Number of maximal planar faces."""
        return len(self.faces)

    @functools.cached_property
    def size(self) -> float:
        """Diagonal of the axis-aligned bounding box [m] (computed once, then kept)."""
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

    @functools.cached_property
    def triangle_index(self) -> TriangleIndex:
        """The mesh triangles with a bounding ball each and a k-d tree of their centres.

        Built on first use, then kept: the distance from a point to a triangle
        is at least its distance to the ball's centre minus the radius, which
        bounds nearest-triangle searches (:meth:`locate`) without measuring
        every triangle.
        """
        return TriangleIndex.build(np.asarray(self.mesh.triangles))

    @property
    def contact_tolerance(self) -> float:
        """Largest distance [m] of an accepted contact from the surface."""
        return self.tolerances.contact_distance * self.size

    # -- queries ------------------------------------------------------------- #

    def locate(self, points: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface point, its face, and the distance, for each point.

        Exact: the nearest of all triangles (the first in mesh order among
        equal distances), found by measuring only the triangles that can be
        nearest (:mod:`handgrasp._nearest`).

        Returns
        -------
        closest : ndarray, shape (n, 3)
        faces : ndarray of int, shape (n,)
        distances : ndarray, shape (n,) [m]
        """
        pts = as_points("points", points)
        closest, tri, dist = closest_points(self.triangle_index, pts)
        return closest, self.triangle_faces[tri], dist

    def snap(self, points: npt.ArrayLike, *, tolerance: float | None = None) -> Contacts:
        """Snap contact points onto the surface and attach their faces' normals.

        Snapping is for points a user gives; contacts the library chooses keep
        the face they were chosen on.

        Raises:
            ContactOffSurfaceError: a point is farther than ``tolerance`` (default
                :attr:`contact_tolerance`) from the surface.
            AmbiguousContactError: a point is as close (within
                ``MeshTolerances.coplanar_distance`` of the size) to a second face
                whose normal differs from the nearest face's: on an edge, or where
                faces coincide with opposite normals. The message names both faces.
        """
        pts = as_points("contacts", points)
        tol = self.contact_tolerance if tolerance is None else tolerance
        closest, faces, dist = self.locate(pts)
        for i, d in enumerate(dist):
            if d > tol:
                raise ContactOffSurfaceError(i, pts[i], float(d), tol)
        self._check_unambiguous(pts, faces, dist)
        # Put each point exactly on its face plane.
        normals = self.normals[faces]
        offsets = np.array([self.faces[f].offset for f in faces])
        on_plane = closest - (np.einsum("ij,ij->i", closest, normals) - offsets)[:, None] * normals
        return Contacts(
            readonly(on_plane), readonly(faces.astype(int)), readonly(normals), readonly(dist)
        )

    def _check_unambiguous(self, pts: np.ndarray, faces: np.ndarray, dist: np.ndarray) -> None:
        """Raise AmbiguousContactError for a point equally near two differently facing faces."""
        slack = self.tolerances.coplanar_distance * self.size
        cos_same = math.cos(self.tolerances.coplanar_angle)
        normals = self.normals
        tree = self.mesh.triangles_tree
        for i, (p, f, d) in enumerate(zip(pts, faces, dist, strict=True)):
            reach = float(d) + slack
            box = np.concatenate([p - reach, p + reach])
            near = np.fromiter(tree.intersection(box), dtype=int)
            if len(near) == 0:
                continue
            other = self.triangle_faces[near]
            differs = normals[other] @ normals[int(f)] < cos_same
            if not differs.any():
                continue
            near, other = near[differs], other[differs]
            q = _closest_on_triangles(self.mesh.triangles[near], p)
            gap = np.linalg.norm(q - p, axis=1)
            k = int(np.argmin(gap))
            if gap[k] <= reach:
                g = int(other[k])
                raise AmbiguousContactError(
                    i,
                    p,
                    (int(f), g),
                    (normals[int(f)], normals[g]),
                    float(d),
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
    # The outer rings' vertices. A polygon without holes gives them directly (no
    # new geometry objects); multi-polygons and holed ones go through their parts.
    simple = (shapely.get_type_id(polygons) == 3) & (shapely.get_num_interior_rings(polygons) == 0)
    plain = np.flatnonzero(simple)
    coords_a, face_a = shapely.get_coordinates(polygons[plain], return_index=True)
    face_a = plain[face_a]
    parts, part_face = shapely.get_parts(polygons[~simple], return_index=True)
    coords_b, ring_b = shapely.get_coordinates(shapely.get_exterior_ring(parts), return_index=True)
    face_b = np.flatnonzero(~simple)[part_face[ring_b]]
    # Drop each ring's closing point (a repeat of its first).
    last_a = np.r_[face_a[1:] != face_a[:-1], True] if len(face_a) else np.zeros(0, dtype=bool)
    last_b = np.r_[ring_b[1:] != ring_b[:-1], True] if len(ring_b) else np.zeros(0, dtype=bool)
    coords = np.concatenate([coords_a[~last_a], coords_b[~last_b]]).reshape(-1, 2)
    vface = np.concatenate([face_a[~last_a], face_b[~last_b]]).astype(int)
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
    adj = _unique_pairs(adj, n)[0] if len(adj) else np.zeros((0, 2), dtype=int)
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


# --------------------------------------------------------------------------- #
# Loading: from a triangle soup of bodies to one closed solid.
# --------------------------------------------------------------------------- #

_REPAIR_HINT = "--repair (repair=True) merges near-duplicate vertices and fills small holes"


def _closest_on_triangles(triangles: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Closest point of each triangle (shape (k, 3, 3)) to one point, shape (k, 3)."""
    q = trimesh.triangles.closest_point(triangles, np.repeat(point[None], len(triangles), 0))
    return np.asarray(q)


def _drop_collapsed(m: trimesh.Trimesh) -> int:
    """Drop triangles two of whose vertices merged into one (artefacts of merging)."""
    f = m.faces
    collapsed = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    if collapsed.any():
        m.update_faces(~collapsed)
        m.remove_unreferenced_vertices()
    return int(collapsed.sum())


def _degenerate(m: trimesh.Trimesh, tol: MeshTolerances, size: float) -> np.ndarray:
    """Triangles of (near) zero area or height, or without a normal, shape (n,) bool."""
    area = np.asarray(m.area_faces)
    tris = np.asarray(m.triangles)
    longest = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2).max(axis=1)
    height = 2.0 * area / np.maximum(longest, 1e-300)
    no_normal = np.linalg.norm(np.asarray(m.face_normals), axis=1) < 0.5
    return (
        (area < (tol.degenerate_area * size) ** 2)
        | (height < tol.degenerate_height * size)
        | no_normal
    )


def _drop_zero_area(m: trimesh.Trimesh, tol: MeshTolerances, size: float) -> int:
    """Remove triangles of (near) zero area without opening the surface (in place).

    A zero-area triangle (p, x, q) has its middle vertex x on its longest edge
    pq. Where another triangle (p, q, d) lies across that edge (a T-junction
    the sliver was filling), that triangle is split at x into (p, x, d) and
    (x, q, d), which keeps every edge shared; otherwise the sliver just goes.
    A split can leave a new sliver (chains of slivers), so this repeats a few
    rounds. Returns the number of degenerate triangles found at first.
    """
    bad = _degenerate(m, tol, size)
    found = int(np.sum(bad))
    for _ in range(8):
        tiny = np.flatnonzero(bad)
        if not len(tiny):
            break
        m.faces = _split_caps(np.asarray(m.faces), np.asarray(m.vertices), tiny)
        _drop_collapsed(m)
        bad = _degenerate(m, tol, size)
    m.remove_unreferenced_vertices()
    return found


def _split_caps(faces_in: np.ndarray, verts: np.ndarray, tiny: np.ndarray) -> np.ndarray:
    """One round of :func:`_drop_zero_area`: the new faces, shape (k, 3)."""
    faces = [list(f) for f in faces_in.tolist()]
    owner = {(f[k], f[(k + 1) % 3]): t for t, f in enumerate(faces) for k in range(3)}
    removed = np.zeros(len(faces) + 2 * len(tiny), dtype=bool)

    def drop(t: int) -> None:
        removed[t] = True
        f = faces[t]
        for k in range(3):
            key = (f[k], f[(k + 1) % 3])
            if owner.get(key) == t:
                del owner[key]

    for t in tiny.tolist():
        if removed[t]:
            continue
        f = faces[t]
        # Rotate to (p, x, q) with pq the longest edge (x opposite to it).
        lengths = [np.linalg.norm(verts[f[(k + 1) % 3]] - verts[f[(k + 2) % 3]]) for k in range(3)]
        k = int(np.argmax(lengths))
        x, q, p = f[k], f[(k + 1) % 3], f[(k + 2) % 3]
        drop(t)
        n = owner.get((p, q))  # the triangle across pq runs p -> q
        if n is None or x in faces[n]:
            continue
        d = next(v for v in faces[n] if v not in (p, q))
        drop(n)
        for new in ([p, x, d], [x, q, d]):
            faces.append(new)
            for j in range(3):
                owner[(new[j], new[(j + 1) % 3])] = len(faces) - 1
    return np.array(faces, dtype=np.int64)[~removed[: len(faces)]]


def _edge_counts(m: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges, shape (k, 2), and how many triangles use each."""
    return _unique_pairs(np.sort(np.asarray(m.edges), axis=1), len(m.vertices))


def _unique_pairs(pairs: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(pairs, axis=0, return_counts=True)`` for integer pairs in ``[0, n)``.

    Each row becomes one integer ``a * n + b`` (same order as the rows sorted
    lexicographically), which a one-dimensional unique sorts several times faster.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if n <= 0 or n > 2**31:  # keys would overflow int64: the generic path
        return np.unique(pairs, axis=0, return_counts=True)  # type: ignore[no-any-return]
    keys, counts = np.unique(pairs[:, 0] * n + pairs[:, 1], return_counts=True)
    return np.column_stack([keys // n, keys % n]), counts


def _repair(m: trimesh.Trimesh, tol: MeshTolerances, size: float) -> list[str]:
    """Merge near-duplicate vertices, fill small holes, fix the winding (in place)."""
    from scipy.spatial import cKDTree

    notes = []
    verts = np.asarray(m.vertices)
    pairs = cKDTree(verts).query_pairs(tol.repair_merge_distance * size, output_type="ndarray")
    if len(pairs):
        n = len(verts)
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        _, label = connected_components(graph, directed=False)
        first = np.full(label.max() + 1, n)
        np.minimum.at(first, label, np.arange(n))  # the lowest index represents its group
        m.faces = first[label][m.faces]
        collapsed = _drop_collapsed(m)
        notes.append(
            f"repair: {n - len(np.unique(first[label]))} near-duplicate vertices merged"
            + (f", {collapsed} triangle(s) collapsed" if collapsed else "")
        )
    filled = _fill_small_holes(m, tol.repair_hole_area * float(m.area))
    if filled:
        notes.append(f"repair: {filled} hole(s) filled")
    before = m.faces.copy()
    trimesh.repair.fix_normals(m, multibody=True)
    flipped = int(np.sum(np.any(before != m.faces, axis=1)))
    if flipped:
        notes.append(f"repair: {flipped} triangle(s) re-oriented")
    return notes


def _fill_small_holes(m: trimesh.Trimesh, max_area: float) -> int:
    """Close each boundary loop of area at most ``max_area`` with a triangle fan."""
    edges, counts = _edge_counts(m)
    open_keys = {tuple(e) for e in edges[counts == 1].tolist()}
    if not open_keys:
        return 0
    nxt: dict[int, int] = {}
    for a, b in np.asarray(m.edges).tolist():  # directed edges as the triangles use them
        if (min(a, b), max(a, b)) in open_keys:
            if a in nxt:
                return 0  # a vertex on two boundary loops: leave it to the user
            nxt[a] = b
    verts = np.asarray(m.vertices)
    new_faces = []
    filled = 0
    seen: set[int] = set()
    for start in list(nxt):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        while nxt.get(loop[-1]) is not None and nxt[loop[-1]] != start:
            loop.append(nxt[loop[-1]])
            if loop[-1] in seen:
                break
            seen.add(loop[-1])
        if nxt.get(loop[-1]) != start or len(loop) < 3:
            continue
        # The hole's triangles run against the boundary's direction.
        fan = [[loop[0], loop[k + 1], loop[k]] for k in range(1, len(loop) - 1)]
        tri = verts[np.array(fan)]
        area = (
            0.5
            * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
        )
        if area <= max_area:
            new_faces += fan
            filled += 1
    if new_faces:
        m.faces = np.vstack([m.faces, np.array(new_faces, dtype=m.faces.dtype)])
    return filled


def _open_detail(m: trimesh.Trimesh) -> str:
    _, counts = _edge_counts(m)
    parts = []
    if np.any(counts == 1):
        parts.append(f"{int(np.sum(counts == 1))} edge(s) are not shared by two triangles")
    if np.any(counts > 2):
        parts.append(f"{int(np.sum(counts > 2))} edge(s) are shared by more than two triangles")
    if not parts and not m.is_winding_consistent:
        parts.append("triangle winding is inconsistent")
    return "; ".join(parts)


def _not_closed(source: str, detail: str, repair: bool) -> NonWatertightMeshError:
    return NonWatertightMeshError(source, detail, hint=None if repair else _REPAIR_HINT)


def _is_closed(m: trimesh.Trimesh) -> bool:
    return bool(m.is_watertight and m.is_winding_consistent)


def _drop_coincident_walls(m: trimesh.Trimesh, tol: MeshTolerances, size: float) -> int:
    """Remove the triangles of walls covered from both sides (in place); return how many.

    Two bodies that touch along a wall whose vertices coincide (merged on
    load) have that wall twice, once from each side, triangulated alike or
    not. Such a wall is inside the solid: on each plane holding triangles of
    both orientations, every triangle lying inside the part covered from both
    sides is removed, which is what the union of the bodies would do.
    """
    normals = np.asarray(m.face_normals)
    tris = np.asarray(m.triangles)
    # One key per plane, whatever the orientation: the normal made to point into
    # the half-space of its first non-zero component, and the offset.
    lead = np.argmax(np.abs(normals) > 1e-6, axis=1)
    sign = np.sign(normals[np.arange(len(normals)), lead])
    canon = normals * sign[:, None]
    offset = np.einsum("ij,ij->i", canon, tris[:, 0])
    keys = np.column_stack(
        [
            np.round(canon / max(tol.coplanar_angle, 1e-12)),
            np.round(offset / max(tol.coplanar_distance * size, 1e-300)),
        ]
    )
    _, plane = np.unique(keys, axis=0, return_inverse=True)
    plane = plane.reshape(-1)
    drop = np.zeros(len(tris), dtype=bool)
    for g in np.unique(plane):
        idx = np.flatnonzero(plane == g)
        if len(idx) < 2 or len(np.unique(sign[idx])) < 2:
            continue
        n = canon[idx[0]]
        u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        axes = np.vstack([u, np.cross(n, u)])
        polys = shapely.polygons((tris[idx] - tris[idx[0], 0]) @ axes.T)
        front = shapely.union_all(polys[sign[idx] > 0])
        back = shapely.union_all(polys[sign[idx] < 0])
        both = shapely.intersection(front, back)
        if both.is_empty:
            continue
        areas = shapely.area(polys)
        covered = shapely.area(shapely.intersection(polys, both))
        drop[idx[covered >= (1.0 - 1e-6) * areas]] = True
    if drop.any():
        m.update_faces(~drop)
        m.remove_unreferenced_vertices()
    return int(drop.sum())


def _split(m: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """The edge-connected pieces of ``m``, as they are (``Trimesh.split`` fills holes)."""
    pieces = trimesh.graph.connected_components(
        m.face_adjacency, nodes=np.arange(len(m.faces)), min_len=1
    )
    if len(pieces) <= 1:
        return [m]
    # append=False gives one mesh per piece
    out = cast(list, m.submesh([np.sort(p) for p in pieces], append=False, repair=False))
    return [b for b in out if len(b.faces)]


def _bodies_of(
    m: trimesh.Trimesh,
    raw: trimesh.Trimesh,
    source: str,
    tol: MeshTolerances,
    size: float,
    repair: bool,
) -> tuple[list[trimesh.Trimesh], list[str]]:
    """The closed bodies of ``m``, with notes; raises if one is not closed."""
    notes: list[str] = []
    _, counts = _edge_counts(m)
    if np.any(counts > 2):
        # Bodies touching at merged vertices. The bodies as the file gave them,
        # when they are closed; else the walls covered from both sides go.
        bodies = _split(raw)
        for b in bodies:
            b.merge_vertices()
        if len(bodies) >= 2 and all(_is_closed(b) for b in bodies):
            return bodies, notes
        detail = _open_detail(m)
        removed = _drop_coincident_walls(m, tol, size)
        if removed:
            notes.append(
                f"{removed} triangle(s) of walls between touching bodies removed "
                "(coincident faces of opposite orientation)"
            )
        _, counts = _edge_counts(m)
        if np.any(counts > 2):
            raise _not_closed(
                source,
                detail + " (bodies that touch along shared vertices: export them "
                "as separate objects, or as one solid)",
                repair,
            )
    bodies = _split(m) if len(m.faces) else []
    if len(bodies) <= 1:
        return [m], notes
    for k, b in enumerate(bodies):
        if not _is_closed(b):
            raise _not_closed(source, f"body {k + 1} of {len(bodies)}: {_open_detail(b)}", repair)
    return bodies, notes


def _solid(
    m: trimesh.Trimesh,
    raw: trimesh.Trimesh,
    source: str,
    tol: MeshTolerances,
    size: float,
    repair: bool,
) -> tuple[trimesh.Trimesh, list[str]]:
    """The closed solid ``m`` describes, with what was done to get it."""
    bodies, notes = _bodies_of(m, raw, source, tol, size, repair)
    if len(bodies) == 1:
        solid = bodies[0]
        if not _is_closed(solid):
            raise _not_closed(source, _open_detail(solid), repair)
        return solid, notes
    if sum(b.volume for b in bodies) < 0.0:  # the whole mesh is inside out
        bodies = [_flipped(b) for b in bodies]
    solids = [b for b in bodies if b.volume > 0.0]
    cavities = [_flipped(b) for b in bodies if b.volume < 0.0]
    try:
        merged = trimesh.boolean.union(solids, engine="manifold") if len(solids) > 1 else solids[0]
        if cavities:
            merged = trimesh.boolean.difference([merged, *cavities], engine="manifold")
    except Exception as exc:  # manifold3d rejects what it cannot make a volume of
        raise MeshLoadError(
            source, f"its {len(bodies)} bodies could not be merged into one solid ({exc})"
        ) from None
    merged = _restore_vertices(merged, bodies, size)
    # No merging of vertices here: manifold3d keeps two vertices at one position
    # apart where parts of the solid touch along an edge, and merging them would
    # make that edge shared by four triangles.
    _clean_union(merged, tol, size)
    if len(merged.faces) == 0:
        raise DegenerateMeshError(source, "the union of its bodies encloses no volume")
    if not _is_closed(merged):
        raise _not_closed(source, "the union of its bodies: " + _open_detail(merged), repair)
    what = f"{len(solids)} bodies merged into one solid"
    if cavities:
        what += f", {len(cavities)} cavity(ies) kept"
    notes.append(what)
    return merged, notes


def _clean_union(m: trimesh.Trimesh, tol: MeshTolerances, size: float) -> None:
    """Remove the needles and caps a single-precision union leaves (in place).

    Edges shorter than ``UNION_SHORT_EDGE`` of the size are collapsed (their
    two triangles go), then zero-area triangles are removed as on load; a few
    rounds, as each can expose the other.
    """
    for _ in range(4):
        collapsed = _collapse_short_edges(m, UNION_SHORT_EDGE * size)
        collapsed += _drop_collapsed(m)
        dropped = _drop_zero_area(m, tol, size)
        if not collapsed and not dropped:
            return


def _collapse_short_edges(m: trimesh.Trimesh, length: float) -> int:
    """Merge the two ends of every edge shorter than ``length`` [m]; return how many."""
    edges = np.asarray(m.edges_unique)
    short = edges[np.asarray(m.edges_unique_length) < length]
    if not len(short):
        return 0
    n = len(m.vertices)
    graph = coo_matrix((np.ones(len(short)), (short[:, 0], short[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    first = np.full(label.max() + 1, n)
    np.minimum.at(first, label, np.arange(n))
    m.faces = first[label][np.asarray(m.faces)]
    return len(short)


def _check_no_coincident_faces(
    faces: tuple[Face, ...], tol: MeshTolerances, size: float, source: str
) -> None:
    """Raise if two faces overlap on one plane with opposite normals.

    Bodies are merged into one solid before this point, so this happens only
    when parts of one body touch each other without sharing vertices; a point
    there would have two opposite normals.
    """
    if len(faces) < 2:
        return
    from scipy.spatial import cKDTree

    normals = np.array([f.normal for f in faces])
    offsets = np.array([f.offset for f in faces])
    cos_tol = math.cos(tol.coplanar_angle)
    dist = tol.coplanar_distance * size
    # Planes as points (size * n, d): face j's plane reversed lands on face i's
    # when the two coincide with opposite normals. A tree finds the candidates
    # without comparing every pair (meshes of 80 000 faces).
    plane = np.column_stack([normals * size, offsets])
    near = cKDTree(plane).query_ball_tree(
        cKDTree(-plane), r=2.0 * max(tol.coplanar_angle * size, dist)
    )
    pairs = sorted({(min(i, j), max(i, j)) for i, js in enumerate(near) for j in js if i != j})
    for i, j in pairs:
        if normals[i] @ normals[j] >= -cos_tol or abs(offsets[i] + offsets[j]) > dist:
            continue
        fi, fj = faces[i], faces[j]
        rings = shapely.get_parts(fj.polygon)
        mapped = shapely.union_all(
            [
                shapely.Polygon(
                    fi.to_plane(fj.from_plane(np.asarray(r.exterior.coords))),
                    [fi.to_plane(fj.from_plane(np.asarray(h.coords))) for h in r.interiors],
                )
                for r in rings
            ]
        )
        overlap = float(shapely.intersection(fi.polygon, shapely.make_valid(mapped)).area)
        if overlap > (10.0 * dist) ** 2:
            raise DegenerateMeshError(
                source,
                f"faces {i} and {j} lie on one plane with opposite normals over "
                f"{overlap:.3g} m^2 (parts of one body touch there without sharing "
                "vertices); export the touching parts as separate bodies, which are "
                "merged into one solid",
            )


def _flipped(m: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(m.vertices, np.fliplr(m.faces), process=False)


def _restore_vertices(
    m: trimesh.Trimesh, bodies: list[trimesh.Trimesh], size: float
) -> trimesh.Trimesh:
    """Undo the single-precision rounding of a union's vertices.

    manifold3d works in single precision through trimesh. A vertex it kept
    from a body goes back to that body's exact position; a new vertex (where
    surfaces cross) goes to the nearest point on the planes of the body
    triangles that pass within ``UNION_RESTORE`` of the size of it -- the
    crossing of those planes when there are three independent ones. Without
    this, faces of the union tilt by ~1e-7 rad.
    """
    from scipy.spatial import cKDTree

    reach = UNION_RESTORE * size
    original = np.vstack([b.vertices for b in bodies])
    verts = np.array(m.vertices, dtype=float)
    dist, idx = cKDTree(original).query(verts)
    kept = dist <= reach
    verts[kept] = original[idx[kept]]
    new = np.flatnonzero(~kept)
    if len(new):
        starts = np.cumsum([0] + [len(b.vertices) for b in bodies[:-1]])
        faces = np.vstack([b.faces + k for b, k in zip(bodies, starts, strict=True)])
        soup = trimesh.Trimesh(vertices=original, faces=faces, process=False)
        normals = np.asarray(soup.face_normals)
        tris = np.asarray(soup.triangles)
        offsets = np.einsum("ij,ij->i", normals, tris[:, 0])
        # Every new vertex's candidate triangles in one bulk query (each vertex's in
        # the order of its own query), their closest points in one call.
        x = verts[new]
        cand, counts = soup.triangles_tree.intersection_v(x - reach, x + reach)
        cand, counts = np.asarray(cand, dtype=int), np.asarray(counts, dtype=int)
        owner = np.repeat(np.arange(len(new)), counts)
        q = trimesh.triangles.closest_point(tris[cand], x[owner])
        close = np.linalg.norm(q - x[owner], axis=1) <= reach
        ends = np.cumsum(counts)
        for k, v in enumerate(new.tolist()):
            rows = slice(int(ends[k] - counts[k]), int(ends[k]))
            near = cand[rows][close[rows]]
            if not len(near):
                continue
            x0 = verts[v]
            a, b = normals[near], offsets[near]
            # Least-norm correction onto the planes' intersection (rank-aware).
            step = np.linalg.lstsq(a, b - a @ x0, rcond=1e-6)[0]
            if np.linalg.norm(step) <= reach:
                verts[v] = x0 + step
    return trimesh.Trimesh(vertices=verts, faces=np.asarray(m.faces), process=False)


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
    # Lone triangles are flat by definition and get their faces in one batch; only
    # the components of several triangles are split into groups one by one.
    counts = np.bincount(labels)
    lone_tri = np.flatnonzero(counts[labels] == 1)
    many = np.flatnonzero(counts[labels] > 1)
    order = many[np.argsort(labels[many], kind="stable")]
    comps = np.split(order, np.flatnonzero(np.diff(labels[order])) + 1) if len(order) else []
    multi: list[np.ndarray] = []
    vertices, triangles = np.asarray(m.vertices), np.asarray(m.faces)
    pairs = [i for i, comp in enumerate(comps) if len(comp) == 2]
    flat = np.zeros(len(comps), dtype=bool)
    if pairs:
        flat[pairs] = _flat_pairs(
            np.stack([comps[i] for i in pairs]), vertices, triangles, normals, cos_tol, dist_tol
        )
    for comp, known_flat in zip(comps, flat.tolist(), strict=True):
        if known_flat:
            multi.append(comp)
            continue
        multi.extend(
            _split_until_flat(
                comp,
                m,
                normals,
                adj_pairs=adj,
                cos_tol=cos_tol,
                dist_tol=dist_tol,
                vertices=vertices,
                triangles=triangles,
            )
        )
    # A split can leave single triangles: lone faces too.
    lone_tri = np.concatenate([lone_tri, [int(g[0]) for g in multi if len(g) == 1]]).astype(int)
    multi = [g for g in multi if len(g) > 1]
    # Deterministic order: by descending area, ties by lowest triangle index
    # (groups numbered lone triangles first, then the others).
    areas = np.asarray(m.area_faces)
    n_lone = len(lone_tri)
    # Per group its area and lowest triangle, one NumPy call per group size (a row's
    # sum is that of the group's own 1-D sum).
    sizes = np.array([len(g) for g in multi], dtype=int)
    multi_area = np.empty(len(multi))
    multi_min = np.empty(len(multi), dtype=int)
    for size in np.unique(sizes).tolist():
        sel = np.flatnonzero(sizes == size)
        stack = np.stack([multi[i] for i in sel.tolist()])
        multi_area[sel] = areas[stack].sum(axis=1)
        multi_min[sel] = stack.min(axis=1)
    g_area = np.concatenate([areas[lone_tri], multi_area])
    g_min = np.concatenate([lone_tri, multi_min]).astype(int)
    rank = np.lexsort((g_min, -g_area))
    position = np.empty(len(rank), dtype=int)
    position[rank] = np.arange(len(rank))
    tri_faces = np.empty(n_tri, dtype=int)
    tri_faces[lone_tri] = position[:n_lone]
    if multi:
        tri_faces[np.concatenate(multi)] = np.repeat(position[n_lone:], sizes)
    faces: list[Face | None] = [None] * len(rank)
    lone = np.flatnonzero(rank < n_lone)
    if len(lone):
        tri_idx = lone_tri[rank[lone]]
        made = _lone_faces(lone, tri_idx, m, normals, areas)
        if len(lone) == len(rank):  # every face one triangle (a curved mesh): in order
            faces = list(made)
        else:
            for at, face in zip(lone.tolist(), made, strict=True):
                faces[at] = face
    rest = np.flatnonzero(rank >= n_lone)
    if len(rest):
        groups = [multi[r - n_lone] for r in rank[rest].tolist()]
        for at, face in zip(
            rest.tolist(), _multi_faces(rest, groups, m, normals, areas), strict=True
        ):
            faces[at] = face
    if faces.count(None):  # every group got its face above
        raise AssertionError("a planar group without a face")
    return cast(tuple[Face, ...], tuple(faces)), tri_faces


def _lone_faces(
    index: np.ndarray,
    tri_idx: np.ndarray,
    m: trimesh.Trimesh,
    normals: np.ndarray,
    areas: np.ndarray,
) -> list[Face]:
    """Faces of single triangles, built together (the frames as in :func:`_group_frame`)."""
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
    # Positional arguments from lists: a tenth of a second less on 80 000 faces.
    return [
        Face(*row)
        for row in zip(
            index.tolist(),
            list(n),
            offset.tolist(),
            areas[tri_idx].tolist(),
            list(origin),
            list(axes),
            polys.tolist(),
            list(tri_col),
            strict=True,
        )
    ]


def _flat_pairs(
    pairs: np.ndarray,
    vertices: np.ndarray,
    triangles: np.ndarray,
    normals: np.ndarray,
    cos_tol: float,
    dist_tol: float,
) -> np.ndarray:
    """:func:`_split_until_flat`'s flat test of many components of two triangles (``pairs``).

    The same arithmetic, its dot products one BLAS call per pair; False for a
    pair that does not have four vertices (the caller tests those one by one).
    """
    g = len(pairs)
    ids = np.sort(triangles[pairs].reshape(g, 6), axis=1)
    first = np.ones(ids.shape, dtype=bool)
    first[:, 1:] = ids[:, 1:] != ids[:, :-1]
    four = first.sum(axis=1) == 4
    out = np.zeros(g, dtype=bool)
    if not four.any():
        return out
    rows = np.flatnonzero(four)
    verts = vertices[ids[rows][first[rows]].reshape(len(rows), 4)]  # (r, 4, 3)
    tri_n = normals[pairs[rows]]  # (r, 2, 3)
    n0 = tri_n.sum(axis=1) / 2
    heights = np.empty((len(rows), 4))
    cosines = np.empty((len(rows), 2))
    for k in range(len(rows)):
        nk = n0[k]
        nk /= math.sqrt(float(nk.dot(nk)))
        heights[k] = verts[k] @ nk
        cosines[k] = tri_n[k] @ nk
    spread = heights.max(axis=1) - heights.min(axis=1)
    out[rows] = (spread <= 2.0 * dist_tol) & (cosines > cos_tol).all(axis=1)
    return out


def _split_until_flat(
    comp: np.ndarray,
    m: trimesh.Trimesh,
    normals: np.ndarray,
    *,
    adj_pairs: np.ndarray,
    cos_tol: float,
    dist_tol: float,
    vertices: np.ndarray,
    triangles: np.ndarray,
) -> list[np.ndarray]:
    """Return ``comp`` if it is flat, else split it by region growing from seeds.

    Pairwise merging can drift along a finely tessellated curved surface; a
    face must be flat as a whole, so such a component is regrown against the
    plane of its seed triangle. ``vertices`` and ``triangles`` are ``m``'s
    arrays (read once by the caller: trimesh's accessors cost more than this test).
    """
    # np.unique, mean, norm and ptp by cheaper calls with the same arithmetic.
    verts = vertices[sorted(set(triangles[comp].ravel().tolist()))]
    n0 = normals[comp].sum(axis=0) / len(comp)
    n0 /= math.sqrt(float(n0.dot(n0)))
    heights = verts @ n0
    spread = float(heights.max() - heights.min()) if len(verts) else 0.0
    if spread <= 2.0 * dist_tol and bool((normals[comp] @ n0 > cos_tol).all()):
        return [comp]
    members = set(comp.tolist())
    neighbours: dict[int, list[int]] = {t: [] for t in members}
    # The adjacent pairs within the component, in their order in ``adj_pairs``.
    inside = np.isin(adj_pairs[:, 0], comp) & np.isin(adj_pairs[:, 1], comp)
    for a, b in adj_pairs[inside].tolist():
        neighbours[a].append(b)
        neighbours[b].append(a)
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


def _multi_faces(
    index: np.ndarray,
    groups: Sequence[np.ndarray],
    m: trimesh.Trimesh,
    normals: np.ndarray,
    areas: np.ndarray,
) -> list[Face]:
    """Faces of several triangles each (``groups[i]`` the triangles of face ``index[i]``).

    Per face: the area-weighted mean of the triangle normals, the offset as
    the mean of ``n . x`` over the face's vertices, the in-plane frame with
    ``u`` along the longest edge of the largest triangle (stable under rigid
    motions of the mesh) and ``v = n x u``, the origin at the vertices'
    centroid projected onto the plane, and the polygon as the union of the
    triangles in that frame (one shapely call per triangle count). Faces of
    two triangles, most of those of a tessellated CAD surface, are computed
    all at once (:func:`_pair_frames`), the others one by one
    (:func:`_group_frame`); tests/test_polyhedron_faces.py checks both against
    a one-face construction with NumPy's own functions, bit for bit.
    """
    tris_all = np.asarray(m.triangles)
    faces_all = np.asarray(m.faces)
    verts_all = np.asarray(m.vertices)
    faces: list[Face | None] = [None] * len(groups)
    by_size: dict[int, list[int]] = {}
    for i, tri_idx in enumerate(groups):
        by_size.setdefault(len(tri_idx), []).append(i)
    for size, members in by_size.items():
        tri = np.stack([groups[i] for i in members])  # (g, size)
        pairs = None
        if size == 2:
            pairs = _pair_frames(tri, tris_all, faces_all, verts_all, normals, areas)
        if pairs is not None:
            # Shared read-only blocks; each face holds views of its rows.
            n, offset, area, origin, axes, uv = pairs
            cols = [list(readonly(x)) for x in (n, origin, axes, tri)]
            normal_of, origin_of, axes_of, tri_of = cols
            offset_of, area_of = offset.tolist(), area.tolist()
        else:
            got = [_group_frame(t, tris_all, faces_all, verts_all, normals, areas) for t in tri]
            normal_of = [readonly(g[0]) for g in got]
            offset_of = [g[1] for g in got]
            area_of = [g[2] for g in got]
            origin_of = [readonly(g[3]) for g in got]
            axes_of = [readonly(g[4]) for g in got]
            tri_of = [readonly(np.asarray(groups[i])) for i in members]
            uv = np.stack([g[5] for g in got])
        united = shapely.union_all(shapely.polygons(uv), grid_size=None, axis=1).tolist()
        polys = [p if p.is_valid else shapely.make_valid(p) for p in united]
        rows = zip(
            index[members].tolist(),
            normal_of,
            offset_of,
            area_of,
            origin_of,
            axes_of,
            polys,
            tri_of,
            strict=True,
        )
        for i, row in zip(members, rows, strict=True):
            faces[i] = Face(*row)
    return cast(list[Face], faces)


def _group_frame(
    tri_idx: np.ndarray,
    tris_all: np.ndarray,
    faces_all: np.ndarray,
    verts_all: np.ndarray,
    normals: np.ndarray,
    areas: np.ndarray,
) -> tuple[np.ndarray, float, float, np.ndarray, np.ndarray, np.ndarray]:
    """Normal, offset, area, origin, axes and triangles in the frame (k, 3, 2) of one face."""
    w = areas[tri_idx]
    n = (normals[tri_idx] * w[:, None]).sum(axis=0)
    n /= math.sqrt(float(n.dot(n)))  # np.linalg.norm's value (it takes sqrt(x.dot(x)))
    tris = tris_all[tri_idx]  # (k, 3, 3)
    verts = verts_all[sorted(set(faces_all[tri_idx].ravel().tolist()))]
    heights = verts @ n
    offset = float(heights.sum()) / len(heights)  # np.mean: the sum over the count
    big = tris[int(np.argmax(w))]
    edges = big[[1, 2, 0]] - big  # np.roll(big, -1, axis=0) - big
    lengths = np.sqrt(np.add.reduce(edges * edges, axis=1))  # np.linalg.norm(axis=1)
    e = edges[int(np.argmax(lengths))]
    u = e - float(e.dot(n)) * n
    u /= math.sqrt(float(u.dot(u)))
    v = _cross(n, u)
    centre = verts.sum(axis=0) / len(verts)  # verts.mean(axis=0)
    origin = centre - (float(centre.dot(n)) - offset) * n
    axes = np.stack([u, v])
    return n, offset, float(w.sum()), origin, axes, (tris - origin) @ axes.T


def _pair_frames(
    tri: np.ndarray,
    tris_all: np.ndarray,
    faces_all: np.ndarray,
    verts_all: np.ndarray,
    normals: np.ndarray,
    areas: np.ndarray,
) -> tuple[np.ndarray, ...] | None:
    """:func:`_group_frame` of many faces of two triangles each (``tri`` (g, 2)).

    The same operations in the same order, on arrays of all the faces: only
    the dot products stay one call per face, since BLAS may round them
    otherwise than an elementwise sum would. None if a face does not have
    four vertices (two triangles sharing an edge).
    """
    g = len(tri)
    rows = np.arange(g)
    w = areas[tri]  # (g, 2)
    n = (normals[tri] * w[..., None]).sum(axis=1)
    tris = tris_all[tri]  # (g, 2, 3, 3)
    ids = np.sort(faces_all[tri].reshape(g, 6), axis=1)
    first = np.ones(ids.shape, dtype=bool)
    first[:, 1:] = ids[:, 1:] != ids[:, :-1]
    if not bool((first.sum(axis=1) == 4).all()):
        return None
    verts = verts_all[ids[first].reshape(g, 4)]  # (g, 4, 3), ascending vertex ids
    big = tris[rows, np.argmax(w, axis=1)]  # (g, 3, 3)
    edges = big[:, [1, 2, 0]] - big
    lengths = np.sqrt(np.add.reduce(edges * edges, axis=2))
    e = edges[rows, np.argmax(lengths, axis=1)]
    heights = np.empty((g, 4))
    along = np.empty(g)
    for k in range(g):
        nk = n[k]
        nk /= math.sqrt(float(nk.dot(nk)))
        heights[k] = verts[k] @ nk
        along[k] = e[k].dot(nk)
    offset = heights.sum(axis=1) / 4
    u = e - along[:, None] * n
    centre = verts.sum(axis=1) / 4
    height = np.empty(g)
    for k in range(g):
        uk = u[k]
        uk /= math.sqrt(float(uk.dot(uk)))
        height[k] = centre[k].dot(n[k])
    v = np.cross(n, u)
    origin = centre - (height - offset)[:, None] * n
    axes = np.stack([u, v], axis=1)  # (g, 2, 3)
    # One stacked product: each face's (2, 3, 3) x (3, 2) product as on its own.
    uv = (tris - origin[:, None, None, :]) @ np.swapaxes(axes, 1, 2)[:, None]
    return n, offset, w.sum(axis=1), origin, axes, uv


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same products and differences, without its overhead."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _truncated_stl(path: Path) -> str | None:
    """Why a binary STL file is cut short, or None if it is not one.

    A binary STL is an 80-byte header, a triangle count n and 50 bytes per triangle;
    a file shorter than that (an interrupted download or copy) reads as holding no
    triangles, which does not tell the user what is wrong.
    """
    if path.suffix.lower() != ".stl":
        return None
    try:
        size = path.stat().st_size
        with path.open("rb") as fh:
            head = fh.read(84)
    except OSError:
        return None
    if len(head) < 84 or head.lstrip().startswith(b"solid"):
        return None  # too short to hold a count, or an ASCII STL
    count = int.from_bytes(head[80:84], "little")
    expected = 84 + 50 * count
    if count == 0 or size >= expected:
        return None
    return (
        f"a truncated binary STL: its header announces {count} triangles "
        f"({expected} bytes) but the file holds {size} bytes ({(size - 84) // 50} whole "
        "triangles); copy or download it again"
    )
