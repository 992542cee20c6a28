"""Built-in polyhedral objects (sizes in metres, hand-sized).

``names()`` lists them, ``get(name)`` builds one as a :class:`Polyhedron`.
The two paper-like solids match the face counts of the paper's examples (14
and 60 faces, not all faces parallel); the non-convex ones have L-shaped and
holed faces for the parts of the method that real meshes exercise.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

from handgrasp.exceptions import UnknownObjectError

if TYPE_CHECKING:
    import shapely
    import trimesh

    from handgrasp.polyhedron import Polyhedron

# NumPy, shapely and trimesh are imported inside the builders, so that listing
# the objects (``handgrasp objects``) starts fast.


def _box() -> trimesh.Trimesh:
    import trimesh

    return trimesh.creation.box(extents=(0.08, 0.06, 0.05))


def _prism() -> trimesh.Trimesh:
    import numpy as np
    import shapely

    # Equilateral triangle of side 7 cm, extruded 5 cm along z.
    side = 0.07
    r = side / math.sqrt(3.0)
    tri = [(r * math.cos(a), r * math.sin(a)) for a in np.radians([90.0, 210.0, 330.0])]
    return _extrude(shapely.Polygon(tri), 0.05)


def _frustum14() -> trimesh.Trimesh:
    import numpy as np
    import trimesh

    # A tapered 12-sided column: 12 slanted sides and two caps. Opposite
    # sides are not parallel (the taper), the caps are.
    k, r_bottom, r_top, height = 12, 0.035, 0.026, 0.06
    ang = 2.0 * math.pi * np.arange(k) / k
    bottom = np.column_stack(
        [r_bottom * np.cos(ang), r_bottom * np.sin(ang), np.full(k, -height / 2)]
    )
    top = np.column_stack([r_top * np.cos(ang), r_top * np.sin(ang), np.full(k, height / 2)])
    return trimesh.convex.convex_hull(np.vstack([bottom, top]))


def _pentakis60() -> trimesh.Trimesh:
    import numpy as np
    import trimesh

    # A pentakis dodecahedron (60 triangles) stretched into an ovoid, so that
    # face sizes and angles vary over the object.
    phi = (1.0 + math.sqrt(5.0)) / 2.0
    dodeca: list[tuple[float, float, float]] = [
        (x, y, z) for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)
    ]
    for a in (-1, 1):
        for b in (-1, 1):
            dodeca += [(0, a / phi, b * phi), (a / phi, b * phi, 0), (a * phi, 0, b / phi)]
    d = np.array(dodeca, dtype=float)
    ico = []
    for a in (-1, 1):
        for b in (-1, 1):
            ico += [(0, a * phi, b), (b, 0, a * phi), (a * phi, b, 0)]
    ic = np.array(ico, dtype=float)
    ic /= np.linalg.norm(ic, axis=1, keepdims=True)
    hull_d = trimesh.convex.convex_hull(d)
    inr = float(np.min(np.abs(np.einsum("ij,ij->i", hull_d.face_normals, hull_d.triangles[:, 0]))))
    pts = np.vstack([d, ic * inr * 1.07])
    pts *= np.array([0.030, 0.025, 0.021]) / math.sqrt(3.0)
    return trimesh.convex.convex_hull(pts)


def _l_block() -> trimesh.Trimesh:
    import shapely

    outline = shapely.Polygon(
        [(0, 0), (0.08, 0), (0.08, 0.03), (0.03, 0.03), (0.03, 0.07), (0, 0.07)]
    )
    mesh = _extrude(outline, 0.04)
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


def _frame() -> trimesh.Trimesh:
    import shapely

    outer = [(-0.04, -0.035), (0.04, -0.035), (0.04, 0.035), (-0.04, 0.035)]
    inner = [(-0.02, -0.015), (-0.02, 0.015), (0.02, 0.015), (0.02, -0.015)]
    mesh = _extrude(shapely.Polygon(outer, [inner]), 0.03)
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


def _extrude(polygon: shapely.Polygon, height: float) -> trimesh.Trimesh:
    import trimesh

    mesh = trimesh.creation.extrude_polygon(polygon, height)
    mesh.apply_translation([0.0, 0.0, -height / 2])
    return mesh


class _Entry(NamedTuple):
    build: Callable[[], trimesh.Trimesh]
    #: Number of maximal planar faces (a test checks it against the built object).
    n_faces: int
    description: str


_BUILDERS: dict[str, _Entry] = {
    "box": _Entry(_box, 6, "8 x 6 x 5 cm box, 6 faces"),
    "prism": _Entry(_prism, 5, "triangular prism, 7 cm sides, 5 cm long, 5 faces"),
    "frustum14": _Entry(_frustum14, 14, "tapered 12-sided column, 14 faces (paper-like, Fig. 11)"),
    "pentakis60": _Entry(
        _pentakis60, 60, "stretched pentakis dodecahedron, 60 faces (paper-like, Fig. 12)"
    ),
    "l_block": _Entry(_l_block, 8, "non-convex L-shaped block, 8 faces (two L-shaped)"),
    "frame": _Entry(_frame, 10, "square frame with a through hole, 10 faces (two with holes)"),
}


def names() -> list[str]:
    """Names of the built-in objects, in a fixed order."""
    return list(_BUILDERS)


def describe(name: str) -> str:
    """One-line description of a built-in object."""
    _check(name)
    return _BUILDERS[name].description


def face_count(name: str) -> int:
    """Number of maximal planar faces of a built-in object (without building it)."""
    _check(name)
    return _BUILDERS[name].n_faces


def get(name: str) -> Polyhedron:
    """Build the built-in object ``name`` (cached; polyhedra are immutable).

    Raises:
        UnknownObjectError: no such built-in object (the message lists them).
    """
    _check(name)
    return _get_cached(name)


@functools.cache
def _get_cached(name: str) -> Polyhedron:
    from handgrasp.polyhedron import Polyhedron

    return Polyhedron.from_trimesh(_BUILDERS[name].build(), source=f"builtin:{name}")


def _check(name: str) -> None:
    if name not in _BUILDERS:
        raise UnknownObjectError(name, names())
