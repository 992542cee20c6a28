"""Initial three-contact force-closure grasps, for users who give none.

Triples of points are drawn uniformly over the surface (seeded), tested with
the batched exact test, and ranked by friction-angle margin; the best ones on
distinct face triples are kept, and among those, grasps whose fourth-finger
regions are not empty come first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from handgrasp._validate import as_mu
from handgrasp.closure import force_closure_triples
from handgrasp.exceptions import InvalidArgumentError
from handgrasp.polyhedron import Polyhedron


@dataclass(frozen=True)
class InitialGrasp:
    """A three-contact force-closure grasp found on an object."""

    #: Contact points [m], shape (3, 3).
    points: np.ndarray
    #: Face index of each contact, shape (3,).
    faces: np.ndarray
    #: Outward unit normals, shape (3, 3).
    normals: np.ndarray
    #: Friction-angle margin [rad].
    margin: float
    #: Total area [m^2] of the fourth-finger regions (NaN if not computed).
    region_area: float = math.nan
    #: The regions themselves (default tolerance, with the completion) when
    #: ``check_regions`` computed them, so that callers need not compute them again.
    regions: Any = field(default=None, compare=False, repr=False)


def find_initial_grasps(
    polyhedron: Polyhedron,
    mu: float,
    rng: np.random.Generator | None = None,
    count: int = 5,
    *,
    samples: int = 6000,
    edge_clearance: float = 0.1,
    check_regions: bool = True,
) -> list[InitialGrasp]:
    """Find up to ``count`` three-contact FC grasps, best first.

    Parameters
    ----------
    polyhedron : Polyhedron
        The object.
    mu : float
        Friction coefficient.
    rng : numpy.random.Generator, optional
        Source of randomness (default: a generator seeded with 0, so results
        are reproducible).
    count : int
        Number of grasps wanted (fewer are returned if fewer are found).
    samples : int
        Random triples tested.
    edge_clearance : float
        Contacts are kept at least this fraction of the face's inradius-like
        size (sqrt of area) away from the face boundary, since fingertips
        on an edge are fragile.
    check_regions : bool
        Compute the fourth-finger regions of the best candidates and put
        grasps with non-empty regions first.

    Raises:
        InvalidFrictionError: bad ``mu``.
        InvalidArgumentError: ``count`` or ``samples`` not positive.
    """
    mu = as_mu(mu)
    if int(count) < 1:
        raise InvalidArgumentError("count", count, "count must be a positive integer")
    if int(samples) < 1:
        raise InvalidArgumentError("samples", samples, "samples must be a positive integer")
    rng = np.random.default_rng(0) if rng is None else rng
    pts, faces = _sample_points(polyhedron, rng, 3 * int(samples), edge_clearance)
    n = len(pts) // 3
    if n == 0:
        return []
    pts, faces = pts[: 3 * n].reshape(n, 3, 3), faces[: 3 * n].reshape(n, 3)
    nrm = polyhedron.normals[faces]
    fc = force_closure_triples(pts, nrm, mu, margin=False).is_force_closure
    if not fc.any():
        return []
    idx = np.flatnonzero(fc)
    # Ranking needs no more than a micro-radian; the chosen grasps get exact margins below.
    margins = force_closure_triples(pts[idx], nrm[idx], mu, resolution=1e-6).margin
    order = idx[np.argsort(-margins, kind="stable")]
    # Best grasp per set of faces, so that the candidates differ.
    chosen: list[int] = []
    seen: set[tuple[int, ...]] = set()
    for k in order:
        key = tuple(sorted(faces[k].tolist()))
        if key in seen:
            continue
        seen.add(key)
        chosen.append(int(k))
        if len(chosen) >= (3 * count if check_regions else count):
            break
    exact = force_closure_triples(pts[chosen], nrm[chosen], mu).margin
    grasps = [
        InitialGrasp(pts[k], faces[k], nrm[k], float(m)) for k, m in zip(chosen, exact, strict=True)
    ]
    grasps.sort(key=lambda g: -g.margin)
    if check_regions:
        from handgrasp.regions import contact_regions

        # Best margin first among the grasps with regions, then the rest: the
        # regions are computed in margin order only until ``count`` have some.
        with_regions: list[InitialGrasp] = []
        without: list[InitialGrasp] = []
        for g in grasps:
            if len(with_regions) >= count:
                without.append(g)
                continue
            regions = contact_regions(polyhedron, g, mu)
            area = float(sum(regions.areas))
            scored = InitialGrasp(g.points, g.faces, g.normals, g.margin, area, regions)
            (with_regions if area > 0.0 else without).append(scored)
        grasps = with_regions + without
    return grasps[:count]


def _sample_points(
    poly: Polyhedron, rng: np.random.Generator, n: int, clearance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform surface points, keeping those away from their face's boundary."""
    import shapely

    pts, tri = trimesh.sample.sample_surface(poly.mesh, 2 * n, seed=int(rng.integers(2**31)))
    pts = np.asarray(pts)
    faces = poly.triangle_faces[np.asarray(tri)]
    fa = poly.face_arrays
    # Exactly on the face planes.
    normals = fa.normals[faces]
    pts = pts - (np.einsum("ij,ij->i", pts, normals) - fa.offsets[faces])[:, None] * normals
    # Samples lie on their faces; keep those at least the clearance from the face boundary.
    uv = fa.to_plane(faces, pts)
    need = clearance * np.sqrt(fa.areas[faces])
    keep, unsure = _clear_of_triangle_edges(poly, faces, uv, need)
    if unsure.any():
        uniq, inv = np.unique(faces[unsure], return_inverse=True)
        edge = shapely.distance(
            shapely.boundary(fa.polygons[uniq])[inv], shapely.points(uv[unsure])
        )
        keep[unsure] = edge >= need[unsure]
    pts, faces = pts[keep][:n], faces[keep][:n]
    return pts, faces


#: Below this fraction of the face's size (sqrt of area) a closed-form distance to
#: the boundary is too close to the clearance (or to zero) to decide: shapely decides.
_UNSURE = 1e-9


def _clear_of_triangle_edges(
    poly: Polyhedron, faces: np.ndarray, uv: np.ndarray, need: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Which points are at least ``need`` from their face's boundary: (keep, unsure).

    On a face that is one triangle the distance from a point inside it to the
    boundary is its smallest distance to the three edge lines, which needs no
    geometry objects. ``unsure`` marks the points this leaves to shapely: those on
    other faces, and those within ``_UNSURE`` of the face size of the clearance,
    of the boundary, or outside it (rounding), so that the result is shapely's.
    """
    import shapely

    fa = poly.face_arrays
    keep = np.zeros(len(faces), dtype=bool)
    simple = (fa.ring_counts == 3) & (shapely.get_type_id(fa.polygons) == 3)
    simple &= shapely.get_num_interior_rings(fa.polygons) == 0
    tri = simple[faces]
    if not tri.any():
        return keep, np.ones(len(faces), dtype=bool)
    rows = np.flatnonzero(tri)
    f = faces[rows]
    # The corners in each face's frame, once per face (several samples share a face).
    once, at = np.unique(f, return_inverse=True)
    corners = fa.ring_start[once][:, None] + np.arange(3)  # (u, 3) vertex indices
    flat_faces = np.repeat(once, 3)
    v = fa.to_plane(flat_faces, fa.ring_points[corners.reshape(-1)]).reshape(-1, 3, 2)
    v = v[at.reshape(-1)]
    e = np.roll(v, -1, axis=1) - v  # edge k runs from vertex k to k + 1
    rel = uv[rows, None, :] - v
    cross = e[..., 0] * rel[..., 1] - e[..., 1] * rel[..., 0]
    orient = np.sign(e[:, 0, 0] * e[:, 1, 1] - e[:, 0, 1] * e[:, 1, 0])  # +1 counter-clockwise
    dist = (orient[:, None] * cross / np.linalg.norm(e, axis=2)).min(axis=1)
    slack = _UNSURE * np.sqrt(fa.areas[f])
    sure = (dist >= slack) & (np.abs(dist - need[rows]) > slack)
    keep[rows[sure]] = dist[sure] >= need[rows[sure]]
    unsure = np.ones(len(faces), dtype=bool)
    unsure[rows[sure]] = False
    return keep, unsure
