"""Self-contained HTML reports of contact regions and ranked grasps.

:func:`render_plan_html` and :func:`render_regions_html` turn the JSON
documents of DESIGN.md (``handgrasp.plan/1``, ``handgrasp.regions/1``) into
one HTML page that opens offline: plotly.js is inlined once, every figure is
a JSON block drawn by a few lines of glue script, and nothing is loaded from
the network (no CDN, fonts or images by URL).

The page holds

- an interactive 3-D view: the object with its face edges, the contact
  regions coloured by their lift set (the initial contacts that may each be
  lifted with P4 anywhere in the region), the initial contacts P1..P3, the P4
  candidates coloured by their selection score and, for a plan, the posed
  hand meshes of the top grasps (a drop-down chooses which one);
- for a plan: the ranking table, the selection score against the IK outcome,
  and the pad angles against the friction-cone half-angle ``atan(mu)``;
- the regions and candidates tables.

The first lines hold the marker comment :data:`REPORT_MARKER`, by which the
CLI recognises its own output files.
"""

from __future__ import annotations

import html
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import shapely

from handgrasp._report_assets import PAGE_CSS, PAGE_SCRIPT, figure_json, pose_hand
from handgrasp.exceptions import HandModelError, InvalidArgumentError
from handgrasp.hands import Hand, load_hand
from handgrasp.polyhedron import Polyhedron

__all__ = ["REPORT_MARKER", "render_plan_html", "render_regions_html"]

#: Comment on the second line of every report; the CLI looks for it before
#: overwriting a file.
REPORT_MARKER = "<!-- handgrasp.report -->"

#: Number of top-ranked grasps whose posed hand is embedded by default.
DEFAULT_TOP_HANDS = 5

#: Rows shown in the ranking, regions and candidates tables at most.
MAX_TABLE_ROWS = 200

#: Ranked grasps shown in the pad-angle plot at most.
MAX_PAD_PLOT = 60

#: Colour of each lift set (sorted tuple of contact indices), fixed so that
#: reports compare at a glance. Sets with P4 (index 3) only occur in rankings.
_LIFT_COLOURS: dict[tuple[int, ...], str] = {
    (0, 1, 2): "#2ca02c",
    (0, 1): "#1f77b4",
    (0, 2): "#9467bd",
    (1, 2): "#17becf",
    (0,): "#ff7f0e",
    (1,): "#d62728",
    (2,): "#e377c2",
    (): "#8c8c8c",
}
_OBJECT_COLOUR = "#c9ced6"
_HAND_COLOURSCALE = [[0.0, "#3b434c"], [1.0, "#e4e7ea"]]
_FINGER_COLOURS = {
    "thumb": "#d62728",
    "index": "#1f77b4",
    "middle": "#2ca02c",
    "ring": "#9467bd",
}
_FEASIBLE_COLOUR = "#17803d"
_INFEASIBLE_COLOUR = "#b3261e"


# --------------------------------------------------------------------------- #
# public API
# --------------------------------------------------------------------------- #


def render_plan_html(
    plan: Mapping[str, Any],
    polyhedron: Polyhedron,
    *,
    hand: Hand | None = None,
    title: str | None = None,
    top_hands: int = DEFAULT_TOP_HANDS,
) -> str:
    """Render a ``handgrasp.plan/1`` document as one self-contained HTML page.

    Parameters
    ----------
    plan : Mapping
        The plan JSON document of DESIGN.md (as loaded by ``json.load``).
    polyhedron : Polyhedron
        The object the plan was computed on (same frame and units [m]).
    hand : Hand, optional
        The hand model; by default ``load_hand(plan["hand"]["name"])``. If that
        hand cannot be loaded the page says so and shows no hand meshes.
    title : str, optional
        Page title; by default built from the object source.
    top_hands : int
        How many of the top-ranked grasps get a posed hand mesh (>= 0). Each
        adds about 0.15 MB for the Allegro hand.

    Returns
    -------
    str
        The HTML document (UTF-8 text), starting with ``<!DOCTYPE html>`` and
        :data:`REPORT_MARKER`.

    Raises
    ------
    InvalidArgumentError
        If ``plan`` is not a ``handgrasp.plan/1`` document or ``top_hands < 0``.
    """
    _check_schema(plan, "handgrasp.plan/1", "plan")
    if isinstance(top_hands, bool) or not isinstance(top_hands, int) or top_hands < 0:
        raise InvalidArgumentError("top_hands", top_hands, "an integer >= 0")
    hand_doc = plan.get("hand") or {}
    ranking: list[Mapping[str, Any]] = list(plan.get("ranking") or [])
    notices: list[str] = []

    if hand is None and ranking and top_hands > 0:
        try:
            hand = load_hand(str(hand_doc.get("name", "")))
        except HandModelError as exc:
            notices.append(f"The hand meshes are not shown: {exc}")

    hand_views: list[_HandView] = []
    if hand is not None:
        for entry in ranking[:top_hands]:
            ik = entry.get("ik") or {}
            pose = ik.get("palm_pose") or {}
            if not ik.get("joints") or not pose:
                continue
            try:
                posed = pose_hand(hand, ik["joints"], pose["position"], pose["quaternion_wxyz"])
            except (HandModelError, ValueError, KeyError) as exc:
                notices.append(f"No hand mesh for rank {entry.get('rank')}: {exc}")
                continue
            hand_views.append(_HandView(entry, posed))

    title = title or f"handgrasp plan: {plan.get('object', {}).get('source', 'object')}"
    sections = [_header(title, plan, hand_doc.get("name"))]
    sections += [f'<div class="notice">{html.escape(n)}</div>' for n in notices]
    sections.append(_summary(plan, ranking))
    sections.append("<h2>3-D view</h2>")
    scene, shown = _scene_section(plan, polyhedron, hand_views)
    sections += [scene, _lift_legend(shown)]
    sections.append("<h2>Ranked grasps</h2>")
    if ranking:
        sections.append(_plots_section(plan, ranking))
        sections.append(_ranking_table(plan, ranking))
    else:
        sections.append(_no_ranking_message(plan))
    sections.append(_regions_details(plan))
    return _document(title, sections)


def render_regions_html(
    regions: Mapping[str, Any], polyhedron: Polyhedron, *, title: str | None = None
) -> str:
    """Render a ``handgrasp.regions/1`` document as one self-contained HTML page.

    Parameters
    ----------
    regions : Mapping
        The regions JSON document of DESIGN.md. A plan document is accepted
        too (it holds everything a regions document does); its ranking is
        ignored.
    polyhedron : Polyhedron
        The object the regions were computed on.
    title : str, optional
        Page title; by default built from the object source.

    Returns
    -------
    str
        The HTML document, starting with ``<!DOCTYPE html>`` and :data:`REPORT_MARKER`.

    Raises
    ------
    InvalidArgumentError
        If ``regions`` is neither a regions nor a plan document.
    """
    _check_schema(regions, ("handgrasp.regions/1", "handgrasp.plan/1"), "regions")
    title = title or f"handgrasp regions: {regions.get('object', {}).get('source', 'object')}"
    sections = [_header(title, regions, None), _summary(regions, None), "<h2>3-D view</h2>"]
    scene, shown = _scene_section(regions, polyhedron, [])
    sections += [scene, _lift_legend(shown)]
    sections.append(_regions_details(regions, open_=True))
    return _document(title, sections)


# --------------------------------------------------------------------------- #
# validation and small formatting helpers
# --------------------------------------------------------------------------- #


def _check_schema(doc: Any, expected: str | tuple[str, ...], name: str) -> None:
    allowed = (expected,) if isinstance(expected, str) else expected
    schema = doc.get("schema") if isinstance(doc, Mapping) else None
    if schema not in allowed:
        raise InvalidArgumentError(
            f"{name} document schema",
            schema if isinstance(doc, Mapping) else type(doc).__name__,
            f'expected a JSON object with "schema": {" or ".join(map(repr, allowed))}',
        )


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _num(value: Any, digits: int = 2) -> str:
    if value is None or isinstance(value, bool):
        return "–" if value is None else str(value)
    try:
        x = float(value)
    except (TypeError, ValueError):
        return _esc(value)
    if not math.isfinite(x):
        return "–"
    return f"{x:.{digits}f}"


def _as_float(value: Any) -> float | None:
    if value is None or isinstance(value, bool):
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _contact_label(index: int) -> str:
    return f"P{index + 1}"


def _lift_key(lift: Sequence[int] | None) -> tuple[int, ...]:
    return tuple(sorted(int(i) for i in (lift or [])))


def _lift_text(lift: Sequence[int] | None) -> str:
    key = _lift_key(lift)
    return ", ".join(_contact_label(i) for i in key) if key else "none"


def _lift_colour(key: tuple[int, ...]) -> str:
    return _LIFT_COLOURS.get(key, "#bcbd22")


def _cone_half_angle_deg(doc: Mapping[str, Any]) -> float | None:
    mu = _as_float(doc.get("mu"))
    return math.degrees(math.atan(mu)) if mu is not None and mu > 0 else None


# --------------------------------------------------------------------------- #
# page skeleton
# --------------------------------------------------------------------------- #


def _document(title: str, sections: list[str]) -> str:
    import plotly.offline

    body = "\n".join(sections)
    return (
        "<!DOCTYPE html>\n"
        f"{REPORT_MARKER}\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{_esc(title)}</title>\n<style>{PAGE_CSS}</style>\n"
        # plotly.js, inlined once for all figures of the page
        f'<script type="text/javascript">{plotly.offline.get_plotlyjs()}</script>\n'
        f"</head>\n<body>\n{body}\n<script>{PAGE_SCRIPT}</script>\n</body>\n</html>\n"
    )


def _figure(fig: Any, div_id: str, css_class: str) -> str:
    return (
        f'<div id="{div_id}" class="figure {css_class}"></div>\n'
        f'<script type="application/json" class="hg-figure" data-target="{div_id}">'
        f"{figure_json(fig)}</script>"
    )


def _header(title: str, doc: Mapping[str, Any], hand_name: Any) -> str:
    obj = doc.get("object") or {}
    parts = [
        f"object <code>{_esc(obj.get('source', '?'))}</code>",
        f"scale {_num(obj.get('scale'), 4)}",
        f"{_esc(obj.get('n_faces', '?'))} faces",
        f"μ = {_num(doc.get('mu'), 3)}",
    ]
    alpha = _cone_half_angle_deg(doc)
    if alpha is not None:
        parts.append(f"cone half-angle atan(μ) = {alpha:.1f}°")
    if hand_name:
        parts.append(f"hand <code>{_esc(hand_name)}</code>")
    return f'<h1>{_esc(title)}</h1>\n<p class="meta">{" · ".join(parts)}</p>'


def _summary(doc: Mapping[str, Any], ranking: list[Mapping[str, Any]] | None) -> str:
    regions = doc.get("regions") or []
    candidates = doc.get("candidates") or []
    items = [f"{len(regions)} contact regions", f"{len(candidates)} P4 candidates"]
    if ranking is not None:
        feasible = sum(bool(e.get("feasible")) for e in ranking)
        items.append(f"{len(ranking)} ranked grasps, {feasible} reachable by the hand")
    out = f"<p>{' · '.join(items)}.</p>"
    if not regions:
        out += (
            '<div class="notice" id="no-regions"><strong>No contact region.</strong> '
            "No point of the object surface keeps the required force-closure grasps "
            "when the fourth finger is placed there, given this initial grasp and μ; "
            "there are no P4 candidates. The 3-D view shows the object and the "
            "initial contacts only.</div>"
        )
    return out


def _no_ranking_message(doc: Mapping[str, Any]) -> str:
    why = (
        "there is no contact region, hence no P4 candidate"
        if not doc.get("regions")
        else "no candidate was ranked"
    )
    return (
        f'<div class="notice" id="no-ranking"><strong>No ranked grasp:</strong> {_esc(why)}.</div>'
    )


# --------------------------------------------------------------------------- #
# 3-D view
# --------------------------------------------------------------------------- #


class _HandView:
    """A ranking entry with its posed hand mesh."""

    def __init__(self, entry: Mapping[str, Any], posed: Any) -> None:
        self.entry = entry
        self.posed = posed


def _region_shape(face: Any, polygons: Sequence[Mapping[str, Any]]) -> Any:
    """The region's polygons in the face's (u, v) frame as one shapely geometry."""
    shapes = []
    for poly in polygons:
        exterior = np.asarray(poly.get("exterior") or [], dtype=float).reshape(-1, 3)
        if len(exterior) < 3:
            continue
        holes = [
            face.to_plane(np.asarray(h, dtype=float).reshape(-1, 3))
            for h in poly.get("holes") or []
            if len(h) >= 3
        ]
        shape = shapely.Polygon(face.to_plane(exterior), holes)
        if not shape.is_valid:
            # A polygon that comes back from 3-D with a zero-width spike: keep the areal
            # parts of the repaired geometry (make_valid may nest them, e.g. a
            # MultiPolygon beside the spike's LineString in a GeometryCollection).
            shape = shapely.MultiPolygon(_areal_parts(shapely.make_valid(shape)))
        if not shape.is_empty and shape.area > 0.0:
            shapes.append(shape)
    return shapely.union_all(shapes) if shapes else shapely.Polygon()


def _areal_parts(geometry: Any) -> list[Any]:
    """The polygons of positive area in a geometry, collections and multi-parts flattened."""
    out = []
    for part in shapely.get_parts(geometry):
        if isinstance(part, shapely.Polygon):
            if part.area > 0.0:
                out.append(part)
        elif isinstance(part, shapely.MultiPolygon | shapely.GeometryCollection):
            out.extend(_areal_parts(part))
    return out


def _overlay(pieces: list[tuple[Any, tuple[int, ...]]]) -> dict[tuple[int, ...], Any]:
    """Partition overlapping regions of one face by the union of their lift sets.

    A point in several regions lets P4 there lift every contact any of them
    lists, so the view colours it by the union: the result maps each union of
    lift sets to the part of the face where exactly that union holds.
    """
    cells: list[tuple[Any, frozenset[int]]] = []
    for shape, lift in pieces:
        if shape.is_empty:  # GEOS's overlay fails on an empty operand
            continue
        rest = shape
        split: list[tuple[Any, frozenset[int]]] = []
        for cell, cell_lift in cells:
            both = cell.intersection(shape)
            if both.area > 0.0:
                split.append((both, cell_lift | set(lift)))
                cell = cell.difference(shape)
                rest = rest.difference(both)
            if cell.area > 0.0:
                split.append((cell, cell_lift))
        if rest.area > 0.0:
            split.append((rest, frozenset(lift)))
        cells = split
    out: dict[tuple[int, ...], list[Any]] = {}
    for cell, lift_set in cells:
        out.setdefault(tuple(sorted(lift_set)), []).append(cell)
    return {k: shapely.union_all(v) for k, v in out.items()}


def _triangulate(face: Any, shape: Any, lift: float) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of a face-frame geometry in 3-D, ``lift`` [m] off the face along its normal."""
    polys = [g for g in shapely.get_parts(shape) if isinstance(g, shapely.Polygon) and g.area > 0]
    if not polys:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    triangles = shapely.get_parts(
        shapely.constrained_delaunay_triangles(shapely.MultiPolygon(polys))
    )
    uv = np.array([np.asarray(t.exterior.coords)[:3] for t in triangles]).reshape(-1, 2)
    vertices = face.from_plane(uv) + lift * face.normal
    return vertices, np.arange(len(vertices)).reshape(-1, 3)


def _polyline(loops: list[np.ndarray]) -> np.ndarray:
    """Closed loops as one polyline, loops separated by NaN rows (plotly gaps)."""
    rows: list[np.ndarray] = []
    for loop in loops:
        rows.append(np.vstack([loop, loop[:1]]))
        rows.append(np.full((1, 3), np.nan))
    return np.vstack(rows) if rows else np.zeros((0, 3))


def _face_edges(polyhedron: Polyhedron, lift: float) -> np.ndarray:
    loops: list[np.ndarray] = []
    for face in polyhedron.faces:
        for part in shapely.get_parts(face.polygon):
            rings = [part.exterior, *part.interiors]
            for ring in rings:
                uv = np.asarray(ring.coords)[:-1]
                loops.append(face.from_plane(uv) + lift * face.normal)
    return _polyline(loops)


def _xyz(points: np.ndarray) -> dict[str, np.ndarray]:
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2]}


def _object_traces(polyhedron: Polyhedron, hair: float) -> list[Any]:
    """The object's faces and its face edges (lifted ``hair`` [m] off the faces), as traces."""
    import plotly.graph_objects as go

    mesh = polyhedron.mesh
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces)
    faces = go.Mesh3d(
        **_xyz(v),
        i=f[:, 0],
        j=f[:, 1],
        k=f[:, 2],
        color=_OBJECT_COLOUR,
        flatshading=True,
        lighting={"ambient": 0.55, "diffuse": 0.7, "specular": 0.05, "roughness": 0.9},
        name="object",
        showlegend=True,
        hoverinfo="skip",
    )
    edges = go.Scatter3d(
        **_xyz(_face_edges(polyhedron, 0.5 * hair)),
        mode="lines",
        line={"color": "#5b646e", "width": 2},
        name="face edges",
        hoverinfo="skip",
    )
    return [faces, edges]


def _region_meshes(
    regions: Sequence[Mapping[str, Any]],
    polyhedron: Polyhedron,
    hair: float,
    where: str = "regions",
) -> dict[tuple[int, ...], tuple[np.ndarray, np.ndarray, float]]:
    """Triangles of the regions, overlaid per face, grouped by the union of their lift sets.

    Returns lift key -> (vertices [m] shape (n, 3), triangles shape (m, 3), area [m^2]),
    larger lift sets first, the triangles ``hair`` [m] off their faces. ``where``
    names the regions list in error messages.
    """
    by_face: dict[int, list[tuple[Any, tuple[int, ...]]]] = {}
    for n, region in enumerate(regions):
        face = region.get("face")
        if (
            not isinstance(face, int)
            or isinstance(face, bool)
            or not 0 <= face < len(polyhedron.faces)
        ):
            raise InvalidArgumentError(
                f"{where}[{n}].face",
                face,
                f"a face index 0..{len(polyhedron.faces) - 1} of the polyhedron "
                "(is the document from another object?)",
            )
        by_face.setdefault(face, []).append(
            (
                _region_shape(polyhedron.faces[face], region.get("polygons") or []),
                _lift_key(region.get("lift")),
            )
        )
    by_lift: dict[tuple[int, ...], list[tuple[np.ndarray, np.ndarray]]] = {}
    for face, pieces in sorted(by_face.items()):
        for key, shape in _overlay(pieces).items():
            by_lift.setdefault(key, []).append(_triangulate(polyhedron.faces[face], shape, hair))
    out: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray, float]] = {}
    for key in sorted(by_lift, key=lambda k: (-len(k), k)):
        verts, tris = [], []
        offset = 0
        for rv, rt in by_lift[key]:
            verts.append(rv)
            tris.append(rt + offset)
            offset += len(rv)
        if offset == 0:
            continue
        rv, rt = np.vstack(verts), np.vstack(tris)
        e1, e2 = rv[rt[:, 1]] - rv[rt[:, 0]], rv[rt[:, 2]] - rv[rt[:, 0]]
        out[key] = (rv, rt, float(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum()))
    return out


def _scene_section(
    doc: Mapping[str, Any], polyhedron: Polyhedron, hands: list[_HandView]
) -> tuple[str, dict[tuple[int, ...], float]]:
    """The 3-D view, and the area [m^2] drawn in the colour of each lift set."""
    import plotly.graph_objects as go

    size = float(np.linalg.norm(polyhedron.mesh.extents))
    hair = 2e-3 * size  # lifts regions and edges off the faces against z-fighting
    traces: list[Any] = _object_traces(polyhedron, hair)

    # regions, overlaid per face, one trace per lift set
    shown: dict[tuple[int, ...], float] = {}
    for key, (rv, rt, area) in _region_meshes(doc.get("regions") or [], polyhedron, hair).items():
        shown[key] = area
        label = f"P4 here: lift {_lift_text(key)}"
        traces.append(
            go.Mesh3d(
                **_xyz(rv),
                i=rt[:, 0],
                j=rt[:, 1],
                k=rt[:, 2],
                color=_lift_colour(key),
                opacity=1.0,
                flatshading=True,
                lighting={"ambient": 0.8, "diffuse": 0.3, "specular": 0.0},
                name=label,
                showlegend=True,
                hovertemplate=f"{_esc(label)}<extra></extra>",
                meta={"handgrasp": "regions", "lift": list(key)},
            )
        )

    contacts = doc.get("contacts") or []
    if contacts:
        pts = np.array([c["point"] for c in contacts], dtype=float)
        normals = np.array([c.get("normal", [0, 0, 0]) for c in contacts], dtype=float)
        labels = [_contact_label(i) for i in range(len(pts))]
        traces.append(
            go.Scatter3d(
                **_xyz(pts),
                mode="markers",
                marker={"size": 6, "color": "#111", "symbol": "circle"},
                name="initial contacts P1–P3",
                legendgroup="initial",
                hovertext=[
                    f"{lab}: face {c.get('face')}, "
                    f"({', '.join(f'{x * 1000:.1f}' for x in c['point'])}) mm"
                    for lab, c in zip(labels, contacts, strict=False)
                ],
                hoverinfo="text",
            )
        )
        # the outward normal of each contact, 8 % of the object size long
        traces.append(
            go.Scatter3d(
                **_xyz(_segments(pts, pts + 0.08 * size * normals)),
                mode="lines",
                line={"color": "#111", "width": 4},
                name="contact normals",
                legendgroup="initial",
                hoverinfo="skip",
                showlegend=False,
            )
        )
        # labels at the tips of the normals, where the object does not hide them
        traces.append(
            go.Scatter3d(
                **_xyz(pts + 0.1 * size * normals),
                mode="text",
                text=labels,
                textfont={"size": 15, "color": "#111"},
                name="contact labels",
                legendgroup="initial",
                hoverinfo="skip",
                showlegend=False,
            )
        )

    candidates = doc.get("candidates") or []
    if candidates:
        cp = np.array([c["point"] for c in candidates], dtype=float)
        scores = np.array([_as_float(c.get("score")) or 0.0 for c in candidates])
        traces.append(
            go.Scatter3d(
                **_xyz(cp + hair * np.array([_normal_of(polyhedron, c) for c in candidates])),
                mode="markers",
                marker={
                    "size": 5,
                    "color": scores,
                    "colorscale": "Viridis",
                    "colorbar": {"title": {"text": "P4 score"}, "len": 0.5, "x": 1.0},
                    "line": {"width": 0},
                },
                name=f"P4 candidates ({len(candidates)})",
                hovertext=[
                    f"candidate {i}: face {c.get('face')}, lift {_lift_text(c.get('lift'))}, "
                    f"score {_num(c.get('score'), 3)}"
                    for i, c in enumerate(candidates)
                ],
                hoverinfo="text",
            )
        )

    n_static = len(traces)
    groups: list[list[int]] = []
    for n, view in enumerate(hands):
        start = len(traces)
        traces += _hand_traces(view, visible=(n == 0))
        groups.append(list(range(start, len(traces))))

    layout: dict[str, Any] = {
        "scene": {
            "aspectmode": "data",
            "xaxis": {"title": {"text": "x [m]"}},
            "yaxis": {"title": {"text": "y [m]"}},
            "zaxis": {"title": {"text": "z [m]"}},
        },
        "margin": {"l": 0, "r": 0, "t": 30, "b": 0},
        "legend": {"x": 0.0, "y": 1.0, "bgcolor": "rgba(255,255,255,0.75)"},
        "uirevision": "keep",
    }
    layout["scene"]["camera"] = {"eye": _camera_eye(polyhedron, doc.get("regions") or [])}
    if hands:
        buttons = []
        for n, view in enumerate(hands):
            visible = [True] * n_static + [False] * (len(traces) - n_static)
            for t in groups[n]:
                visible[t] = True
            e = view.entry
            state = "reachable" if e.get("feasible") else "not reachable"
            buttons.append(
                {
                    "label": f"hand of rank {e.get('rank')} ({state})",
                    "method": "restyle",
                    "args": [{"visible": visible}],
                }
            )
        buttons.append(
            {
                "label": "no hand",
                "method": "restyle",
                "args": [{"visible": [True] * n_static + [False] * (len(traces) - n_static)}],
            }
        )
        hand_meshes = [g[0] for g in groups]  # the first trace of each hand is its mesh
        layout["updatemenus"] = [
            {
                "type": "dropdown",
                "buttons": buttons,
                "active": 0,
                "x": 1.0,
                "xanchor": "right",
                "y": 1.0,
                "yanchor": "top",
                "bgcolor": "#ffffff",
            },
            # The hand hides the regions on the faces under it: it starts
            # translucent, and these buttons make it opaque or fainter.
            hand_opacity_buttons(hand_meshes, y=0.92),
        ]
    fig = go.Figure(data=traces, layout=layout)
    return _figure(fig, "hg-scene", "scene"), shown


#: Opacity of the hand meshes when the page opens (the regions show through).
_HAND_OPACITY = 0.4


def hand_opacity_buttons(traces: list[int], *, y: float = 1.0) -> dict[str, Any]:
    """A plotly button row making the hand mesh ``traces`` opaque or translucent.

    The hand starts translucent (``_HAND_OPACITY``) so that the regions on the
    faces under it show; shared by the plan and the gait reports.
    """
    return {
        "type": "buttons",
        "direction": "left",
        "buttons": [
            {
                "label": f"hand {label}",
                "method": "restyle",
                "args": [{"opacity": opacity}, traces],
            }
            for label, opacity in (("opaque", 1.0), ("translucent", _HAND_OPACITY))
        ],
        "active": 1,
        "x": 1.0,
        "xanchor": "right",
        "y": y,
        "yanchor": "top",
        "bgcolor": "#ffffff",
    }


def _camera_eye(polyhedron: Polyhedron, regions: list[Any]) -> dict[str, float]:
    """A plotly camera eye looking at the faces that hold the regions.

    The view direction is the area-weighted mean outward normal of the region
    faces (the largest region's face when they cancel out), tilted by about
    20 deg so that the view stays three-dimensional. Without regions, plotly's
    default eye.
    """
    weighted = np.zeros(3)
    best, best_area = None, 0.0
    for region in regions:
        face = region.get("face")
        area = _as_float(region.get("area")) or 0.0
        if not isinstance(face, int) or not 0 <= face < len(polyhedron.faces) or area <= 0:
            continue
        normal = np.asarray(polyhedron.faces[face].normal, dtype=float)
        weighted += area * normal
        if area > best_area:
            best, best_area = normal, area
    if best is None:
        return {"x": 1.25, "y": 1.25, "z": 1.25}
    d = weighted if np.linalg.norm(weighted) > 0.25 * best_area else best
    d = d / np.linalg.norm(d)
    side = np.cross(d, [0.0, 0.0, 1.0])
    if np.linalg.norm(side) < 0.3:
        side = np.cross(d, [1.0, 0.0, 0.0])
    up = np.cross(side / np.linalg.norm(side), d)
    eye = 2.0 * (d + 0.36 * up) / np.linalg.norm(d + 0.36 * up)
    return {"x": float(eye[0]), "y": float(eye[1]), "z": float(eye[2])}


def _segments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    rows = []
    for p, q in zip(a, b, strict=True):
        rows += [p, q, np.full(3, np.nan)]
    return np.array(rows)


def _normal_of(polyhedron: Polyhedron, item: Mapping[str, Any]) -> np.ndarray:
    face = item.get("face")
    if isinstance(face, int) and 0 <= face < len(polyhedron.faces):
        return np.asarray(polyhedron.faces[face].normal, dtype=float)
    return np.zeros(3)


def _hand_traces(view: _HandView, *, visible: bool) -> list[Any]:
    import plotly.graph_objects as go

    e, posed = view.entry, view.posed
    rank = e.get("rank")
    group = f"hand{rank}"
    ik = e.get("ik") or {}
    v = posed.vertices.astype(np.float32)
    faces = posed.faces.astype(np.uint16 if len(v) < 65536 else np.int32)
    traces = [
        go.Mesh3d(
            x=v[:, 0],
            y=v[:, 1],
            z=v[:, 2],
            i=faces[:, 0],
            j=faces[:, 1],
            k=faces[:, 2],
            intensity=posed.tip_faces.astype(np.uint8),
            intensitymode="cell",
            colorscale=_HAND_COLOURSCALE,
            cmin=0,
            cmax=1,
            showscale=False,
            flatshading=False,
            opacity=_HAND_OPACITY,
            lighting={"ambient": 0.45, "diffuse": 0.8, "specular": 0.25, "roughness": 0.6},
            name=f"hand, rank {rank}",
            legendgroup=group,
            showlegend=True,
            visible=visible,
            hoverinfo="name",
            meta={"handgrasp": "hand-mesh", "rank": rank},
        )
    ]
    roles = list(posed.tip_centres)
    centres = np.array([posed.tip_centres[r] for r in roles])
    tip_err = ik.get("tip_error_mm") or {}
    pad = ik.get("pad_angle_deg") or {}
    traces.append(
        go.Scatter3d(
            **_xyz(centres),
            mode="markers",
            marker={"size": 4, "color": [_FINGER_COLOURS.get(r, "#333") for r in roles]},
            name=f"tip centres, rank {rank}",
            legendgroup=group,
            showlegend=False,
            visible=visible,
            hovertext=[
                f"{r} tip: error {_num(tip_err.get(r))} mm, pad angle {_num(pad.get(r), 1)}°"
                for r in roles
            ],
            hoverinfo="text",
            meta={"handgrasp": "tip-centres", "rank": rank, "roles": roles},
        )
    )
    contacts = np.asarray(e.get("contacts") or np.zeros((0, 3)), dtype=float).reshape(-1, 3)
    assignment = e.get("assignment") or {}
    by_contact = {int(k): role for role, k in assignment.items()}
    if len(contacts):
        labels = [
            f"{_contact_label(k)} {by_contact.get(k, '')}".strip() for k in range(len(contacts))
        ]
        traces.append(
            go.Scatter3d(
                **_xyz(contacts),
                mode="markers+text",
                text=labels,
                textposition="bottom center",
                textfont={"size": 12, "color": "#333"},
                marker={
                    "size": 5,
                    "symbol": "diamond",
                    "color": [
                        _FINGER_COLOURS.get(by_contact.get(k, ""), "#333")
                        for k in range(len(contacts))
                    ],
                },
                name=f"grasp contacts, rank {rank}",
                legendgroup=group,
                showlegend=False,
                visible=visible,
                hoverinfo="text",
            )
        )
    return traces


# --------------------------------------------------------------------------- #
# plots and tables of the ranking
# --------------------------------------------------------------------------- #


def _candidate_score(doc: Mapping[str, Any], entry: Mapping[str, Any]) -> float | None:
    candidates = doc.get("candidates") or []
    c = entry.get("candidate")
    if isinstance(c, int) and not isinstance(c, bool) and 0 <= c < len(candidates):
        return _as_float(candidates[c].get("score"))
    return None


def _max_tip_error(entry: Mapping[str, Any]) -> float | None:
    values = [_as_float(x) for x in ((entry.get("ik") or {}).get("tip_error_mm") or {}).values()]
    finite = [x for x in values if x is not None]
    return max(finite) if finite else None


def _plots_section(doc: Mapping[str, Any], ranking: list[Mapping[str, Any]]) -> str:
    import plotly.graph_objects as go

    from handgrasp.ik.tolerances import IKTolerances

    # score against the IK outcome
    score_fig = go.Figure()
    for feasible, colour, symbol, name in (
        (True, _FEASIBLE_COLOUR, "circle", "reachable"),
        (False, _INFEASIBLE_COLOUR, "x", "not reachable"),
    ):
        xs, ys, texts = [], [], []
        for e in ranking:
            if bool(e.get("feasible")) != feasible:
                continue
            x, y = _candidate_score(doc, e), _max_tip_error(e)
            if x is None or y is None:
                continue
            xs.append(x)
            ys.append(max(y, 1e-3))
            reasons = "; ".join(str(r) for r in e.get("reasons") or []) or "feasible"
            texts.append(f"rank {e.get('rank')}: {_esc(reasons)}")
        score_fig.add_trace(
            go.Scatter(
                x=xs,
                y=ys,
                mode="markers",
                marker={"color": colour, "symbol": symbol, "size": 8, "opacity": 0.8},
                name=f"{name} ({len(xs)})",
                hovertext=texts,
                hoverinfo="text+x+y",
            )
        )
    tip_tol_mm = IKTolerances().tip_m * 1e3
    score_fig.add_hline(
        y=tip_tol_mm,
        line={"dash": "dash", "color": "#555"},
        annotation_text=f"tip tolerance {tip_tol_mm:g} mm",
    )
    score_fig.update_layout(
        title={"text": "P4 selection score against IK outcome"},
        xaxis={"title": {"text": "P4 selection score (§II-C)"}},
        yaxis={"title": {"text": "largest fingertip error [mm]"}, "type": "log"},
        margin={"l": 60, "r": 20, "t": 50, "b": 50},
    )

    # pad angles against the cone half-angle
    pad_fig = go.Figure()
    shown = ranking[:MAX_PAD_PLOT]
    ranks = [f"#{e.get('rank')}" for e in shown]
    for role, colour in _FINGER_COLOURS.items():
        angles = [
            _as_float(((e.get("ik") or {}).get("pad_angle_deg") or {}).get(role)) for e in shown
        ]
        pad_fig.add_trace(
            go.Scatter(
                x=ranks,
                y=angles,
                mode="markers",
                marker={"color": colour, "size": 8},
                name=role,
            )
        )
    alpha = _cone_half_angle_deg(doc)
    if alpha is not None:
        pad_fig.add_hline(
            y=alpha,
            line={"dash": "dash", "color": "#b3261e"},
            annotation_text=f"cone half-angle atan(μ) = {alpha:.1f}°",
        )
    more = f" (first {MAX_PAD_PLOT} of {len(ranking)})" if len(ranking) > MAX_PAD_PLOT else ""
    pad_fig.update_layout(
        title={"text": f"Pad angle to the inward normal, by rank{more}"},
        xaxis={"title": {"text": "ranked grasp"}, "type": "category"},
        yaxis={"title": {"text": "pad angle [deg]"}, "rangemode": "tozero"},
        margin={"l": 60, "r": 20, "t": 50, "b": 50},
    )
    out = '<div class="plots">\n'
    out += _figure(score_fig, "hg-score-plot", "plot") + "\n"
    out += _figure(pad_fig, "hg-pad-plot", "plot") + "\n</div>"
    if not any(e.get("feasible") for e in ranking):
        out = _no_feasible_message(ranking) + out
    return out


def _no_feasible_message(ranking: list[Mapping[str, Any]]) -> str:
    kinds = Counter(
        str(r).split(":", 1)[0] for e in ranking for r in (e.get("reasons") or ["unknown"])
    )
    common = ", ".join(f"{_esc(k)} ({n})" for k, n in kinds.most_common(4))
    return (
        '<div class="notice" id="no-feasible"><strong>No grasp is reachable by the hand.</strong> '
        f"None of the {len(ranking)} ranked grasps passed the IK checks; most common "
        f"reasons: {common}. The table lists each grasp's reasons.</div>\n"
    )


def _per_finger(values: Mapping[str, Any] | None, digits: int) -> str:
    if not values:
        return "–"
    return "<br>".join(f"{_esc(role[0].upper())} {_num(v, digits)}" for role, v in values.items())


def _reasons_cell(reasons: list[str], shown: int = 3) -> str:
    """Reasons, the first few visible and the rest behind a disclosure."""
    if not reasons:
        return "–"
    head = "<br>".join(_esc(r) for r in reasons[:shown])
    if len(reasons) <= shown:
        return head
    rest = "<br>".join(_esc(r) for r in reasons[shown:])
    return f"{head}<details><summary>{len(reasons) - shown} more</summary>{rest}</details>"


def _ranking_table(doc: Mapping[str, Any], ranking: list[Mapping[str, Any]]) -> str:
    contacts = doc.get("contacts") or []
    candidates = doc.get("candidates") or []
    quality_keys: list[str] = []
    for e in ranking:
        for k, val in (e.get("quality") or {}).items():
            if k not in quality_keys and _as_float(val) is not None:
                quality_keys.append(k)
    head = [
        "rank",
        "faces P1–P4",
        "assignment",
        "lift",
        "reachable",
        "reasons",
        "tip error [mm]",
        "pad angle [°]",
        "clearance [mm]",
        "joint margin [rad]",
        "P4 score",
        *quality_keys,
    ]
    rows = []
    for e in ranking[:MAX_TABLE_ROWS]:
        faces = [c.get("face") for c in contacts[:3]]
        cand = e.get("candidate")
        if isinstance(cand, int) and 0 <= cand < len(candidates):
            faces.append(candidates[cand].get("face"))
        ik = e.get("ik") or {}
        assignment = ", ".join(
            f"{_esc(role)} {_contact_label(int(k))}"
            for role, k in (e.get("assignment") or {}).items()
        )
        key = _lift_key(e.get("lift"))
        feasible = bool(e.get("feasible"))
        quality = e.get("quality") or {}
        reasons = _reasons_cell([str(r) for r in e.get("reasons") or []])
        cells = [
            f'<td class="num">{_esc(e.get("rank"))}</td>',
            f"<td>{_esc(', '.join(str(x) for x in faces))}</td>",
            f"<td>{assignment}</td>",
            f"<td>{_esc(_lift_text(key))}</td>",
            f'<td class="verdict">{"yes" if feasible else "no"}</td>',
            f'<td class="reasons">{reasons}</td>',
            f'<td class="num">{_per_finger(ik.get("tip_error_mm"), 2)}</td>',
            f'<td class="num">{_per_finger(ik.get("pad_angle_deg"), 1)}</td>',
            f'<td class="num">{_num(ik.get("min_distance_mm"), 1)}</td>',
            f'<td class="num">{_num(ik.get("joint_margin_rad"), 3)}</td>',
            f'<td class="num">{_num(_candidate_score(doc, e), 3)}</td>',
            *(f'<td class="num">{_num(quality.get(k), 4)}</td>' for k in quality_keys),
        ]
        css = "feasible" if feasible else "infeasible"
        rows.append(f'<tr class="{css}" data-rank="{_esc(e.get("rank"))}">{"".join(cells)}</tr>')
    more = ""
    if len(ranking) > MAX_TABLE_ROWS:
        more = f'<p class="meta">First {MAX_TABLE_ROWS} of {len(ranking)} ranked grasps.</p>'
    return (
        '<p class="meta">Fingers: T thumb, I index, M middle, R ring. Contacts P1–P3 are the '
        "initial grasp, P4 the candidate; lift lists the contacts that may each be lifted "
        "with the other three staying in force closure.</p>\n"
        '<table id="ranking-table">\n<thead><tr>'
        + "".join(f"<th>{_esc(h)}</th>" for h in head)
        + "</tr></thead>\n<tbody>\n"
        + "\n".join(rows)
        + "\n</tbody></table>\n"
        + more
    )


def _lift_legend(shown: Mapping[tuple[int, ...], float]) -> str:
    """Colour legend of the 3-D view: lift set -> area [m^2] shown in that colour."""
    if not shown:
        return ""
    items = "".join(
        f'<span class="legend-item"><span class="swatch" '
        f'style="background:{_lift_colour(k)}"></span>lift {_esc(_lift_text(k))} '
        f"({area * 1e4:.2f} cm²)</span>"
        for k, area in shown.items()
    )
    return (
        '<p id="lift-legend"><strong>Colours of the regions</strong>: the initial contacts '
        "that may each be lifted, one at a time, while P4 is at that point (where regions "
        f"overlap, the union of their lift sets): {items}</p>"
    )


def _regions_details(doc: Mapping[str, Any], *, open_: bool = False) -> str:
    regions = doc.get("regions") or []
    candidates = doc.get("candidates") or []
    if not regions:
        return ""
    rows = []
    for n, r in enumerate(regions[:MAX_TABLE_ROWS]):
        key = _lift_key(r.get("lift"))
        area = _as_float(r.get("area"))
        rows.append(
            f'<tr><td class="num">{n}</td><td class="num">{_esc(r.get("face"))}</td>'
            f'<td><span class="swatch" style="background:{_lift_colour(key)}"></span>'
            f"{_esc(_lift_text(key))}</td><td>{_esc(r.get('source'))}</td>"
            f"<td>{_esc(r.get('case') if r.get('case') is not None else '–')}</td>"
            f'<td class="num">{_num(area * 1e4 if area is not None else None, 3)}</td></tr>'
        )
    out = (
        f'<details{" open" if open_ else ""}><summary><h2 style="display:inline">'
        f"Contact regions ({len(regions)})</h2></summary>\n"
        '<table id="regions-table"><thead><tr><th>#</th><th>face</th><th>lift</th>'
        "<th>source</th><th>case</th><th>area [cm²]</th></tr></thead><tbody>\n"
        + "\n".join(rows)
        + "\n</tbody></table>\n"
    )
    if candidates:
        order = sorted(
            range(len(candidates)),
            key=lambda i: -(_as_float(candidates[i].get("score")) or -math.inf),
        )
        crow = [
            f'<tr><td class="num">{i}</td><td class="num">{_esc(candidates[i].get("face"))}</td>'
            f"<td>{_esc(_lift_text(candidates[i].get('lift')))}</td>"
            f'<td class="num">{_num(candidates[i].get("score"), 4)}</td>'
            f"<td>{_esc(', '.join(f'{x * 1000:.1f}' for x in candidates[i].get('point', [])))}"
            "</td></tr>"
            for i in order[:MAX_TABLE_ROWS]
        ]
        out += (
            f"<h2>P4 candidates ({len(candidates)}, best score first)</h2>\n"
            '<table id="candidates-table"><thead><tr><th>#</th><th>face</th><th>lift</th>'
            "<th>score</th><th>point [mm]</th></tr></thead><tbody>\n"
            + "\n".join(crow)
            + "\n</tbody></table>\n"
        )
    return out + "</details>"
