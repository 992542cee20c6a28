"""Self-contained HTML report of a finger gait (``handgrasp.gait/1``).

:func:`render_gait_html` turns the gait JSON document of DESIGN.md into one
HTML page that opens offline, built like the plan report of
:mod:`handgrasp.report` (plotly.js inlined once, figures as JSON blocks, no
network). The page holds

- the goal, whether it was reached and the planner's note, at the top;
- a 3-D view of the object with the hand posed at every *frame* of the gait,
  stepped through with a slider and a play button. The frames are the held
  states in order and, between two states, the waypoints of the move that
  joins them; a waypoint frame poses the hand at the ``from`` state's joints
  with the waypoint's values overriding the moving finger's joints. Each
  frame shows its contacts with finger labels and, for a three-finger state
  (and the waypoints leaving it) whose document has ``regions``, the regions
  where the free finger may be placed, coloured by the fingers that may then
  be lifted;
- the moves table and the states table.

``report.html#frame=N`` opens the page at frame N, ``report.html#play`` plays it.

The hand is drawn as five meshes: the palm, which never moves (the gait has
one palm pose), and one per finger. A frame sends only which posture of each
finger it shows; the vertices of every distinct finger posture are embedded
once, so a gait of many waypoints stays a few megabytes.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from handgrasp._report_assets import pose_hand, transform_from_pose
from handgrasp.exceptions import HandModelError, InvalidArgumentError
from handgrasp.hands import Hand, load_hand
from handgrasp.polyhedron import Polyhedron
from handgrasp.report import (
    _FINGER_COLOURS,
    _HAND_COLOURSCALE,
    _HAND_OPACITY,
    _as_float,
    _camera_eye,
    _check_schema,
    _document,
    _esc,
    _figure,
    _header,
    _lift_colour,
    _num,
    _object_traces,
    _region_meshes,
    _segments,
    _xyz,
    hand_opacity_buttons,
)

__all__ = ["GAIT_SCHEMA", "render_gait_html"]

#: The schema tag of the gait JSON document.
GAIT_SCHEMA = "handgrasp.gait/1"

#: Finger roles of a gait document, in the order the tables list them.
FINGERS = ("thumb", "index", "middle", "ring")

#: Milliseconds the play button shows a state frame, and a waypoint frame.
_STATE_MS = 700
_WAYPOINT_MS = 90

#: Joint-value resolution [rad] below which two finger postures are the same mesh.
_POSE_RESOLUTION = 1e-9

#: Displacement [m] a vertex must make when its finger's joints change, to belong to it.
_MOVES_M = 1e-7


# --------------------------------------------------------------------------- #
# the document, validated once
# --------------------------------------------------------------------------- #


class _Contact(NamedTuple):
    """One finger on the object."""

    #: Finger role.
    finger: str
    #: Contact point [m], shape (3,).
    point: np.ndarray
    #: Outward unit normal of the face, shape (3,).
    normal: np.ndarray
    #: Face index of the polyhedron.
    face: int


@dataclass(frozen=True)
class _State:
    """A held state of the gait."""

    #: The state's ``index`` in the document.
    index: int
    #: Fingers on the object, in document order.
    contacts: tuple[_Contact, ...]
    #: URDF joint name -> angle [rad].
    joints: dict[str, float]
    #: Force-closure margin [rad] (None when absent or not finite).
    margin_rad: float | None
    #: Fingers that may each be lifted from this state.
    lift: tuple[str, ...]
    #: The state's regions as in the document (lift sets of finger names).
    regions: tuple[Mapping[str, Any], ...]

    @property
    def fingers(self) -> tuple[str, ...]:
        return tuple(c.finger for c in self.contacts)

    def contact(self, finger: str) -> _Contact | None:
        return next((c for c in self.contacts if c.finger == finger), None)


class _Move(NamedTuple):
    """One finger placed on or lifted off the object."""

    #: Positions in the states list of the ``from`` and ``to`` states.
    source: int
    target: int
    #: "place" or "lift".
    action: str
    #: The moving finger's role.
    finger: str
    #: Joint values [rad] of the moving finger along the move.
    waypoints: tuple[dict[str, float], ...]
    #: Smallest hand-object distance along the move [mm] (None when absent).
    min_distance_mm: float | None


class _Frame(NamedTuple):
    """One step of the slider."""

    #: Text shown beside the slider.
    label: str
    #: Position in the states list of the state whose regions (and, for a
    #: state frame, contacts) the frame shows.
    state: int
    #: Position in the moves list for a waypoint frame, else None.
    move: int | None
    #: Waypoint number within the move (0-based), else None.
    waypoint: int | None
    #: Joint values [rad] of the whole hand.
    joints: dict[str, float]


def _fail(where: str, value: Any, valid: str) -> InvalidArgumentError:
    if isinstance(value, Mapping | list | tuple) and len(repr(value)) > 80:
        value = f"<{type(value).__name__} of {len(value)} items>"
    return InvalidArgumentError(f"gait document {where}", value, valid)


def _vector(value: Any, where: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise _fail(where, value, "expected 3 finite numbers [x, y, z]")
    return v


def _int(value: Any, where: str, n: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < n:
        raise _fail(where, value, f"expected {what} 0..{n - 1}")
    return value


def _finger(value: Any, where: str) -> str:
    if value not in FINGERS:
        raise _fail(where, value, f"expected one of {', '.join(FINGERS)}")
    return str(value)


def _joint_map(value: Any, where: str, known: Sequence[str] | None) -> dict[str, float]:
    if not isinstance(value, Mapping):
        raise _fail(where, value, "expected an object {urdf_joint_name: radians}")
    out: dict[str, float] = {}
    for name, angle in value.items():
        x = _as_float(angle)
        if x is None:
            raise _fail(f"{where}[{name!r}]", angle, "expected a finite angle [rad]")
        out[str(name)] = x
    if known is not None:
        unknown = sorted(set(out) - set(known))
        if unknown:
            raise _fail(where, unknown, f"joint names of the hand are {', '.join(known)}")
    return out


def _list(doc: Mapping[str, Any], key: str, where: str) -> list[Any]:
    value = doc.get(key)
    if not isinstance(value, list):
        raise _fail(where, value, "expected a list")
    return value


def _parse_state(raw: Any, n: int, polyhedron: Polyhedron, known: Sequence[str] | None) -> _State:
    where = f"states[{n}]"
    if not isinstance(raw, Mapping):
        raise _fail(where, raw, "expected an object with contacts, joints, margin_rad, lift")
    contacts = []
    for k, c in enumerate(_list(raw, "contacts", f"{where}.contacts")):
        cw = f"{where}.contacts[{k}]"
        if not isinstance(c, Mapping):
            raise _fail(cw, c, "expected an object with finger, point, normal, face")
        face = _int(c.get("face"), f"{cw}.face", len(polyhedron.faces), "a face index")
        normal = (
            _vector(c["normal"], f"{cw}.normal")
            if c.get("normal") is not None
            else np.asarray(polyhedron.faces[face].normal, dtype=float)
        )
        contacts.append(
            _Contact(
                _finger(c.get("finger"), f"{cw}.finger"),
                _vector(c.get("point"), f"{cw}.point"),
                normal,
                face,
            )
        )
    fingers = [c.finger for c in contacts]
    if len(set(fingers)) != len(fingers) or not 1 <= len(fingers) <= 4:
        raise _fail(f"{where}.contacts", fingers, "expected 1 to 4 contacts, one per finger")
    regions = raw.get("regions") or []
    if not isinstance(regions, list) or not all(isinstance(r, Mapping) for r in regions):
        raise _fail(f"{where}.regions", regions, "expected a list of region objects")
    lift = tuple(_finger(f, f"{where}.lift") for f in raw.get("lift") or [])
    index = raw.get("index", n)
    if isinstance(index, bool) or not isinstance(index, int):
        raise _fail(f"{where}.index", index, "expected an integer")
    return _State(
        index,
        tuple(contacts),
        _joint_map(raw.get("joints"), f"{where}.joints", known),
        _as_float(raw.get("margin_rad")),
        lift,
        tuple(regions),
    )


def _parse(
    gait: Mapping[str, Any], polyhedron: Polyhedron, known: Sequence[str] | None
) -> tuple[list[_State], list[_Move]]:
    raw_states = gait.get("states")
    if not isinstance(raw_states, list) or not raw_states:
        raise _fail("states", raw_states, "expected a non-empty list of held states")
    states = [_parse_state(s, n, polyhedron, known) for n, s in enumerate(raw_states)]
    position = {s.index: n for n, s in enumerate(states)}
    if len(position) != len(states):
        raise _fail("states[].index", [s.index for s in states], "expected distinct indices")
    raw_moves = gait.get("moves") or []
    if not isinstance(raw_moves, list):
        raise _fail("moves", raw_moves, "expected a list of moves")
    moves: list[_Move] = []
    at = 0  # the state the previous move ended in (the start for the first move)
    for m, raw in enumerate(raw_moves):
        where = f"moves[{m}]"
        if not isinstance(raw, Mapping):
            raise _fail(where, raw, "expected an object with from, to, action, finger, waypoints")
        ends = []
        for key in ("from", "to"):
            value = raw.get(key)
            if isinstance(value, bool) or value not in position:
                raise _fail(
                    f"{where}.{key}", value, f"expected a state index of {sorted(position)}"
                )
            ends.append(position[value])
        source, target = ends
        if source != at:
            raise _fail(
                f"{where}.from",
                raw.get("from"),
                f"expected {states[at].index}, the state the gait is in after "
                + (f"moves[{m - 1}]" if m else "the start"),
            )
        action = raw.get("action")
        if action not in ("place", "lift"):
            raise _fail(f"{where}.action", action, 'expected "place" or "lift"')
        finger = _finger(raw.get("finger"), f"{where}.finger")
        before, after = states[source].fingers, states[target].fingers
        on = (
            (finger not in before and finger in after)
            if action == "place"
            else (finger in before and finger not in after)
        )
        if not on or {f for f in before if f != finger} != {f for f in after if f != finger}:
            raise _fail(
                where,
                f"{action} {finger}: {list(before)} -> {list(after)}",
                "expected the fingers of the to-state to be those of the from-state "
                f"with {finger} {'added' if action == 'place' else 'removed'}",
            )
        waypoints = tuple(
            _joint_map(w, f"{where}.waypoints[{k}]", known)
            for k, w in enumerate(_list(raw, "waypoints", f"{where}.waypoints"))
        )
        moves.append(
            _Move(source, target, action, finger, waypoints, _as_float(raw.get("min_distance_mm")))
        )
        at = target
    return states, moves


def _frames(states: list[_State], moves: list[_Move]) -> list[_Frame]:
    """The slider steps: the start, then each move's waypoints and the state it reaches."""
    frames = [_Frame(_state_label(states, 0), 0, None, None, dict(states[0].joints))]
    for m, move in enumerate(moves):
        base = states[move.source].joints
        for k, waypoint in enumerate(move.waypoints):
            label = (
                f"move {m}: {move.action} {move.finger}, waypoint {k + 1} of {len(move.waypoints)}"
            )
            frames.append(_Frame(label, move.source, m, k, {**base, **waypoint}))
        frames.append(
            _Frame(
                _state_label(states, move.target),
                move.target,
                None,
                None,
                dict(states[move.target].joints),
            )
        )
    return frames


def _state_label(states: list[_State], n: int) -> str:
    s = states[n]
    margin = f", margin {math.degrees(s.margin_rad):.1f}°" if s.margin_rad is not None else ""
    return f"state {s.index}: {', '.join(s.fingers)} on the object{margin}"


# --------------------------------------------------------------------------- #
# public API
# --------------------------------------------------------------------------- #


def render_gait_html(
    gait: Mapping[str, Any],
    polyhedron: Polyhedron,
    *,
    hand: Hand | None = None,
    title: str | None = None,
) -> str:
    """Render a ``handgrasp.gait/1`` document as one self-contained HTML page.

    Parameters
    ----------
    gait : Mapping
        The gait JSON document of DESIGN.md (as loaded by ``json.load``);
        states may carry the additive ``regions`` key (three-finger states).
    polyhedron : Polyhedron
        The object the gait was planned on (same frame and units [m]).
    hand : Hand, optional
        The hand model; by default ``load_hand(gait["hand"]["name"])``. If that
        hand cannot be loaded the page says so and shows no hand meshes.
    title : str, optional
        Page title; by default built from the object source.

    Returns
    -------
    str
        The HTML document (UTF-8 text), starting with ``<!DOCTYPE html>`` and
        :data:`handgrasp.report.REPORT_MARKER`.

    Raises
    ------
    InvalidArgumentError
        If ``gait`` is not a ``handgrasp.gait/1`` document, lacks ``states`` (an
        empty list, a gait that never started, gives a page with its note), or
        a state, move, contact, face index, joint name or the palm pose is
        malformed (the message names the entry).
    """
    _check_schema(gait, GAIT_SCHEMA, "gait")
    hand_doc = gait.get("hand") or {}
    title = title or f"handgrasp gait: {gait.get('object', {}).get('source', 'object')}"
    if gait.get("states") == []:
        # A gait that never started (no held start): the outcome and its note only.
        if gait.get("moves"):
            raise _fail("moves", gait.get("moves"), "expected no moves in a gait without states")
        return _document(
            title,
            [
                _header(title, gait, hand_doc.get("name")),
                _outcome(gait, [], []),
                '<div class="notice" id="no-states">No held state: the gait never started, '
                "so there is nothing to show in 3-D.</div>",
            ],
        )
    notices: list[str] = []
    if hand is None:
        try:
            hand = load_hand(str(hand_doc.get("name", "")))
        except HandModelError as exc:
            notices.append(f"The hand meshes are not shown: {exc}")
    known = list(hand.joint_names) if hand is not None else None
    states, moves = _parse(gait, polyhedron, known)
    frames = _frames(states, moves)

    hand_view: _HandFrames | None = None
    if hand is not None:
        pose = gait.get("palm_pose")
        shape = "expected {position: [x,y,z], quaternion_wxyz: [w,x,y,z]}"
        if not isinstance(pose, Mapping) or not {"position", "quaternion_wxyz"} <= set(pose):
            raise _fail("palm_pose", pose, shape)
        position, quaternion = pose["position"], pose["quaternion_wxyz"]
        try:
            transform_from_pose(position, quaternion)
        except (TypeError, ValueError) as exc:
            raise _fail("palm_pose", dict(pose), f"{shape}: {exc}") from None
        hand_view = _hand_frames(hand, frames, position, quaternion)

    sections = [_header(title, gait, hand_doc.get("name"))]
    sections.append(_outcome(gait, states, moves))
    sections += [f'<div class="notice">{html.escape(n)}</div>' for n in notices]
    sections.append("<h2>3-D view</h2>")
    sections.append(_scene_section(polyhedron, states, moves, frames, hand_view))
    sections.append(_moves_table(states, moves))
    sections.append(_states_table(states))
    sections.append(f"<style>{_GAIT_CSS}</style>\n<script>{_GAIT_SCRIPT}</script>")
    return _document(title, sections)


# --------------------------------------------------------------------------- #
# the hand at every frame
# --------------------------------------------------------------------------- #


class _HandFrames(NamedTuple):
    """The posed hand split into the palm and one mesh per finger, over all frames."""

    #: Part names: "palm", then the finger roles of the hand.
    parts: tuple[str, ...]
    #: Per part: vertex indices into the merged posed mesh, shape (n_p,).
    vertices: tuple[np.ndarray, ...]
    #: Per part: triangles in the part's own vertex numbering, shape (m_p, 3).
    faces: tuple[np.ndarray, ...]
    #: Per part: per-triangle fingertip flag, shape (m_p,).
    tip_faces: tuple[np.ndarray, ...]
    #: Per part: its distinct postures' vertices [m], each shape (n_p, 3).
    postures: tuple[tuple[np.ndarray, ...], ...]
    #: Per frame, per part: which posture the frame shows.
    posture_of: tuple[tuple[int, ...], ...]
    #: Per frame: finger role -> fingertip centre [m], shape (3,).
    tips: tuple[Mapping[str, np.ndarray], ...]


def _hand_frames(hand: Hand, frames: list[_Frame], position: Any, quaternion: Any) -> _HandFrames:
    """Pose the hand at every frame, the palm once and each finger once per distinct posture.

    Which vertices belong to a finger is found by moving that finger's joints
    alone: every triangle with a vertex that moves belongs to it (the visual
    meshes of different links share no vertex), the others to the palm.
    """
    first = pose_hand(hand, frames[0].joints, position, quaternion)
    owner = np.full(len(first.faces), -1)
    for n, finger in enumerate(hand.fingers):
        bent = {**frames[0].joints}
        for j in finger.joints:
            bent[j] = bent.get(j, 0.0) + 0.3
        moved = (
            np.linalg.norm(
                pose_hand(hand, bent, position, quaternion).vertices - first.vertices, axis=1
            )
            > _MOVES_M
        )
        owner[moved[first.faces].any(axis=1)] = n
    parts = ("palm", *(f.role for f in hand.fingers))
    part_vertices, part_faces, part_tips = [], [], []
    for n in range(-1, len(hand.fingers)):
        faces = first.faces[owner == n]
        used, local = np.unique(faces, return_inverse=True)
        part_vertices.append(used)
        part_faces.append(local.reshape(-1, 3))
        part_tips.append(first.tip_faces[owner == n])

    keys: list[dict[tuple[float, ...], int]] = [{} for _ in parts]
    postures: list[list[np.ndarray]] = [[] for _ in parts]
    posture_of: list[tuple[int, ...]] = []
    tips: list[Mapping[str, np.ndarray]] = []
    for frame in frames:
        posed = pose_hand(hand, frame.joints, position, quaternion)
        tips.append(posed.tip_centres)
        row = []
        for n, used in enumerate(part_vertices):
            joints = hand.fingers[n - 1].joints if n else ()
            key = tuple(
                round(frame.joints.get(j, 0.0) / _POSE_RESOLUTION) * _POSE_RESOLUTION
                for j in joints
            )
            if key not in keys[n]:
                keys[n][key] = len(postures[n])
                postures[n].append(np.array(posed.vertices[used]))
            row.append(keys[n][key])
        posture_of.append(tuple(row))
    return _HandFrames(
        parts,
        tuple(part_vertices),
        tuple(part_faces),
        tuple(part_tips),
        tuple(tuple(p) for p in postures),
        tuple(posture_of),
        tuple(tips),
    )


def _typed(values: np.ndarray) -> dict[str, str]:
    """A float32 plotly typed-array spec ``{"dtype", "bdata"}`` of a 1-D array."""
    raw = np.ascontiguousarray(values, dtype="<f4").tobytes()
    return {"dtype": "f4", "bdata": base64.b64encode(raw).decode("ascii")}


# --------------------------------------------------------------------------- #
# 3-D view
# --------------------------------------------------------------------------- #


def _finger_key(state: _State, fingers: Sequence[Any]) -> tuple[int, ...]:
    """A lift set of finger names as positions among the state's fingers (for the colours)."""
    order = sorted(state.fingers, key=FINGERS.index)
    return tuple(sorted(order.index(f) for f in fingers if f in order))


def _frame_contacts(
    states: list[_State], moves: list[_Move], frame: _Frame
) -> tuple[list[_Contact], list[tuple[_Contact, str]]]:
    """Contacts a frame shows: the fingers holding the object, and the moving finger's."""
    if frame.move is None:
        return list(states[frame.state].contacts), []
    move = moves[frame.move]
    held = [c for c in states[move.source].contacts if c.finger != move.finger]
    end = states[move.target if move.action == "place" else move.source].contact(move.finger)
    if end is None:
        return held, []
    what = "placed here" if move.action == "place" else "lifted from here"
    return held, [(end, f"{move.finger} ({what})")]


def _scene_section(
    polyhedron: Polyhedron,
    states: list[_State],
    moves: list[_Move],
    frames: list[_Frame],
    hand_view: _HandFrames | None,
) -> str:
    import plotly.graph_objects as go

    size = float(np.linalg.norm(polyhedron.mesh.extents))
    hair = 2e-3 * size
    traces: list[Any] = _object_traces(polyhedron, hair)

    # the regions of every state; a frame makes its own state's visible
    region_traces: list[int] = []
    region_state: list[int] = []
    all_regions: list[Mapping[str, Any]] = []
    for n, state in enumerate(states):
        if not state.regions:
            continue
        keyed = [
            {**r, "lift": list(_finger_key(state, r.get("lift") or []))} for r in state.regions
        ]
        all_regions += keyed
        order = sorted(state.fingers, key=FINGERS.index)
        free = [f for f in FINGERS if f not in state.fingers]
        for key, (rv, rt, area) in _region_meshes(
            keyed, polyhedron, hair, f"states[{n}].regions"
        ).items():
            lifted = ", ".join(order[i] for i in key) or "none"
            label = f"state {state.index}: {'/'.join(free) or 'free finger'} here, lift {lifted}"
            region_traces.append(len(traces))
            region_state.append(n)
            traces.append(
                go.Mesh3d(
                    **_xyz(rv),
                    i=rt[:, 0],
                    j=rt[:, 1],
                    k=rt[:, 2],
                    color=_lift_colour(key),
                    flatshading=True,
                    lighting={"ambient": 0.8, "diffuse": 0.3, "specular": 0.0},
                    name=f"{label} ({area * 1e4:.2f} cm²)",
                    showlegend=True,
                    visible=(n == frames[0].state),
                    hovertemplate=f"{_esc(label)}<extra></extra>",
                    meta={"handgrasp": "regions", "state": state.index, "lift": list(key)},
                )
            )

    # hand meshes: the palm and one trace per finger
    part_traces: list[int] = []
    if hand_view is not None:
        for n, part in enumerate(hand_view.parts):
            v = hand_view.postures[n][hand_view.posture_of[0][n]].astype(np.float32)
            f = hand_view.faces[n].astype(np.uint16 if len(v) < 65536 else np.int32)
            part_traces.append(len(traces))
            traces.append(
                go.Mesh3d(
                    **_xyz(v),
                    i=f[:, 0],
                    j=f[:, 1],
                    k=f[:, 2],
                    intensity=hand_view.tip_faces[n].astype(np.uint8),
                    intensitymode="cell",
                    colorscale=_HAND_COLOURSCALE,
                    cmin=0,
                    cmax=1,
                    showscale=False,
                    opacity=_HAND_OPACITY,
                    lighting={"ambient": 0.45, "diffuse": 0.8, "specular": 0.25, "roughness": 0.6},
                    name="hand" if part == "palm" else f"hand: {part}",
                    legendgroup="hand",
                    showlegend=part == "palm",
                    hoverinfo="name",
                    meta={"handgrasp": "hand-mesh", "part": part},
                )
            )

    small = _small_traces(polyhedron, states, moves, frames, hand_view, size)
    small_index: dict[str, int] = {}
    for name, trace in small[0].items():
        small_index[name] = len(traces)
        traces.append(trace)

    layout: dict[str, Any] = {
        "scene": {
            "aspectmode": "data",
            "xaxis": {"title": {"text": "x [m]"}},
            "yaxis": {"title": {"text": "y [m]"}},
            "zaxis": {"title": {"text": "z [m]"}},
            "camera": {"eye": _camera_eye(polyhedron, all_regions)},
        },
        "margin": {"l": 0, "r": 0, "t": 30, "b": 0},
        "legend": {"x": 0.0, "y": 1.0, "bgcolor": "rgba(255,255,255,0.75)"},
        "uirevision": "keep",
    }
    if part_traces:
        layout["updatemenus"] = [hand_opacity_buttons(part_traces)]
    fig = go.Figure(data=traces, layout=layout)

    data = {
        "target": "hg-scene",
        "parts": part_traces,
        "postures": [
            [{axis: _typed(p[:, a]) for a, axis in enumerate("xyz")} for p in postures]
            for postures in (hand_view.postures if hand_view is not None else ())
        ],
        "traces": small_index,
        "regions": region_traces,
        "frames": [
            {
                "label": frame.label,
                "state": states[frame.state].index,
                "move": frame.move,
                "waypoint": frame.waypoint,
                "ms": _STATE_MS if frame.move is None else _WAYPOINT_MS,
                "posture": list(hand_view.posture_of[n]) if hand_view is not None else [],
                "regions": [s == frame.state for s in region_state],
                "update": small[1][n],
            }
            for n, frame in enumerate(frames)
        ],
    }
    controls = (
        '<div class="gait-controls">'
        '<button type="button" id="hg-gait-play">▶ play</button>'
        '<button type="button" id="hg-gait-prev" title="previous frame">◀</button>'
        '<button type="button" id="hg-gait-next" title="next frame">▶</button>'
        f'<input type="range" id="hg-gait-slider" min="0" max="{len(frames) - 1}" '
        'value="0" step="1" aria-label="frame of the gait">'
        f'<span id="hg-gait-label">{_esc(frames[0].label)}</span>'
        f'<span class="meta" id="hg-gait-count">frame 1 of {len(frames)}</span></div>'
    )
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return (
        controls
        + "\n"
        + _figure(fig, "hg-scene", "scene")
        + '\n<script type="application/json" id="hg-gait-frames">'
        + payload
        + "</script>"
    )


def _small_traces(
    polyhedron: Polyhedron,
    states: list[_State],
    moves: list[_Move],
    frames: list[_Frame],
    hand_view: _HandFrames | None,
    size: float,
) -> tuple[dict[str, Any], list[dict[str, dict[str, Any]]]]:
    """Contacts, normals, labels, moving finger and tip centres: traces, and per-frame updates."""
    import plotly.graph_objects as go

    updates: list[dict[str, dict[str, Any]]] = []
    for n, frame in enumerate(frames):
        held, moving = _frame_contacts(states, moves, frame)
        pts = np.array([c.point for c in held]).reshape(-1, 3)
        nrm = np.array([c.normal for c in held]).reshape(-1, 3)
        mpts = np.array([c.point for c, _ in moving]).reshape(-1, 3)
        mnrm = np.array([c.normal for c, _ in moving]).reshape(-1, 3)
        update: dict[str, dict[str, Any]] = {
            "contacts": {
                **_lists(pts),
                "text": [
                    f"{c.finger}: face {c.face}, "
                    f"({', '.join(f'{x * 1000:.1f}' for x in c.point)}) mm"
                    for c in held
                ],
                "marker.color": [_FINGER_COLOURS[c.finger] for c in held],
            },
            "normals": _lists(_segments(pts, pts + 0.08 * size * nrm)),
            "labels": {**_lists(pts + 0.1 * size * nrm), "text": [c.finger for c in held]},
            "moving": {
                **_lists(mpts + 2e-3 * size * mnrm),
                "text": [text for _, text in moving],
                "marker.color": [_FINGER_COLOURS[c.finger] for c, _ in moving],
            },
        }
        if hand_view is not None:
            roles = [r for r in FINGERS if r in hand_view.tips[n]]
            update["tips"] = {
                **_lists(np.array([hand_view.tips[n][r] for r in roles])),
                "marker.color": [_FINGER_COLOURS[r] for r in roles],
            }
        updates.append(update)

    first = updates[0]
    traces: dict[str, Any] = {
        "contacts": go.Scatter3d(
            x=first["contacts"]["x"],
            y=first["contacts"]["y"],
            z=first["contacts"]["z"],
            mode="markers",
            marker={"size": 6, "color": first["contacts"]["marker.color"], "symbol": "circle"},
            name="contacts",
            legendgroup="contacts",
            hovertext=first["contacts"]["text"],
            text=first["contacts"]["text"],
            hoverinfo="text",
            meta={"handgrasp": "contacts"},
        ),
        "normals": go.Scatter3d(
            x=first["normals"]["x"],
            y=first["normals"]["y"],
            z=first["normals"]["z"],
            mode="lines",
            line={"color": "#111", "width": 4},
            name="contact normals",
            legendgroup="contacts",
            showlegend=False,
            hoverinfo="skip",
            meta={"handgrasp": "contact-normals"},
        ),
        "labels": go.Scatter3d(
            x=first["labels"]["x"],
            y=first["labels"]["y"],
            z=first["labels"]["z"],
            mode="text",
            text=first["labels"]["text"],
            textfont={"size": 14, "color": "#111"},
            name="finger labels",
            legendgroup="contacts",
            showlegend=False,
            hoverinfo="skip",
            meta={"handgrasp": "contact-labels"},
        ),
        "moving": go.Scatter3d(
            x=first["moving"]["x"],
            y=first["moving"]["y"],
            z=first["moving"]["z"],
            mode="markers+text",
            text=first["moving"]["text"],
            textposition="bottom center",
            marker={
                "size": 7,
                "symbol": "diamond-open",
                "color": first["moving"]["marker.color"],
                "line": {"width": 2},
            },
            name="moving finger's contact",
            hoverinfo="text",
            meta={"handgrasp": "moving-contact"},
        ),
    }
    if hand_view is not None:
        traces["tips"] = go.Scatter3d(
            x=first["tips"]["x"],
            y=first["tips"]["y"],
            z=first["tips"]["z"],
            mode="markers",
            marker={"size": 4, "color": first["tips"]["marker.color"]},
            name="fingertip centres",
            legendgroup="hand",
            showlegend=False,
            hoverinfo="skip",
            meta={
                "handgrasp": "tip-centres",
                "roles": [r for r in FINGERS if r in hand_view.tips[0]],
            },
        )
    return traces, updates


def _lists(points: np.ndarray) -> dict[str, list[float | None]]:
    """x, y, z lists of points [m] rounded to 1 µm, NaN gaps as None (plotly line breaks)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return {
        axis: [None if not math.isfinite(x) else round(float(x), 6) for x in p[:, a]]
        for a, axis in enumerate("xyz")
    }


# --------------------------------------------------------------------------- #
# outcome and tables
# --------------------------------------------------------------------------- #


def _goal_text(goal: Any) -> str:
    if not isinstance(goal, Mapping):
        return "–"
    kind = goal.get("kind", "?")
    rest = ", ".join(f"{k} {v}" for k, v in goal.items() if k != "kind")
    return f"{kind}" + (f" ({rest})" if rest else "")


def _outcome(gait: Mapping[str, Any], states: list[_State], moves: list[_Move]) -> str:
    reached = gait.get("reached")
    verdict = "reached" if reached is True else "not reached"
    css = "reached" if reached is True else "not-reached"
    note = gait.get("note") or ""
    n_waypoints = sum(len(m.waypoints) for m in moves)
    timings = gait.get("timings_s")
    times = ""
    if isinstance(timings, Mapping):
        items = [(k, _as_float(v)) for k, v in timings.items()]
        times = ", ".join(f"{_esc(k)} {v:.2f} s" for k, v in items if v is not None)
    return (
        f'<div class="gait-outcome {css}" id="gait-outcome">'
        f"<p><strong>Goal</strong>: <code>{_esc(_goal_text(gait.get('goal')))}</code> — "
        f'<strong class="verdict">{verdict}</strong></p>'
        + (f'<p class="note">{_esc(note)}</p>' if note else "")
        + f'<p class="meta">{len(states)} held states, {len(moves)} moves, '
        f"{n_waypoints} waypoints; one palm pose for the whole gait."
        + (f" Time: {times}." if times else "")
        + "</p></div>"
    )


def _moves_table(states: list[_State], moves: list[_Move]) -> str:
    if not moves:
        return '<h2>Moves</h2>\n<p id="no-moves">No move: the gait is its start state.</p>'
    rows = []
    for m, move in enumerate(moves):
        margin = states[move.target].margin_rad
        rows.append(
            f'<tr data-move="{m}"><td class="num">{m}</td><td>{_esc(move.action)}</td>'
            f'<td><span class="swatch" style="background:{_FINGER_COLOURS[move.finger]}"></span>'
            f"{_esc(move.finger)}</td>"
            f"<td>{states[move.source].index} → {states[move.target].index}</td>"
            f'<td class="num">{len(move.waypoints)}</td>'
            f'<td class="num">{_num(move.min_distance_mm, 1)}</td>'
            f'<td class="num">{_num(math.degrees(margin) if margin is not None else None, 1)}'
            "</td></tr>"
        )
    return (
        f"<h2>Moves ({len(moves)})</h2>\n"
        '<table id="moves-table"><thead><tr><th>#</th><th>action</th><th>finger</th>'
        "<th>from → to</th><th>waypoints</th><th>clearance [mm]</th>"
        "<th>margin of the state reached [°]</th></tr></thead><tbody>\n"
        + "\n".join(rows)
        + "\n</tbody></table>"
    )


def _states_table(states: list[_State]) -> str:
    rows = []
    for state in states:
        touching = "<br>".join(
            f'<span class="swatch" style="background:{_FINGER_COLOURS[c.finger]}"></span>'
            f"{_esc(c.finger)} on face {c.face}"
            for c in sorted(state.contacts, key=lambda c: FINGERS.index(c.finger))
        )
        margin = state.margin_rad
        lift = ", ".join(sorted(state.lift, key=FINGERS.index)) or "none"
        rows.append(
            f'<tr data-state="{state.index}"><td class="num">{state.index}</td>'
            f"<td>{touching}</td>"
            f'<td class="num">{_num(math.degrees(margin) if margin is not None else None, 1)}</td>'
            f'<td>{_esc(lift)}</td><td class="num">{len(state.regions)}</td></tr>'
        )
    return (
        f"<h2>Held states ({len(states)})</h2>\n"
        '<p class="meta">Margin: the force-closure margin of the fingers on the object '
        "(the angle by which the friction cones could shrink and keep force closure). "
        "Lift: the fingers that may each be lifted from the state.</p>\n"
        '<table id="states-table"><thead><tr><th>state</th><th>fingers on the object</th>'
        "<th>margin [°]</th><th>lift</th><th>regions</th></tr></thead><tbody>\n"
        + "\n".join(rows)
        + "\n</tbody></table>"
    )


_GAIT_CSS = """
.gait-outcome { border-left: 5px solid #8c8c8c; background: #f4f6f8; padding: 0.4em 1em;
                margin: 0.8em 0; font-size: 1.05em; }
.gait-outcome.reached { border-color: #17803d; }
.gait-outcome.reached .verdict { color: #17803d; }
.gait-outcome.not-reached { border-color: #b3261e; background: #fdf0ef; }
.gait-outcome.not-reached .verdict { color: #b3261e; }
.gait-outcome p { margin: 0.3em 0; }
.gait-controls { display: flex; align-items: center; gap: 0.6em; margin: 0.4em 0; }
.gait-controls input[type=range] { flex: 1; }
#hg-gait-label { min-width: 22em; font-weight: 600; }
tr.current td { background: #fff3c4; }
"""

#: Steps the 3-D view through the gait's frames: the slider and buttons pick a
#: frame, whose finger postures, contacts and region visibility are applied
#: with one ``Plotly.react``; ``data-frame`` on the scene div tells which
#: frame is shown.
_GAIT_SCRIPT = """
(function () {
  var spec = document.getElementById('hg-gait-frames');
  if (!spec) { return; }
  var g = JSON.parse(spec.textContent);
  var div = document.getElementById(g.target);
  var slider = document.getElementById('hg-gait-slider');
  var label = document.getElementById('hg-gait-label');
  var count = document.getElementById('hg-gait-count');
  var play = document.getElementById('hg-gait-play');
  var shown = 0, wanted = 0, busy = false, playing = false, timer = null;

  function highlight(f) {
    document.querySelectorAll('tr.current').forEach(function (r) {
      r.classList.remove('current');
    });
    var row = f.move === null
      ? document.querySelector('#states-table tr[data-state="' + f.state + '"]')
      : document.querySelector('#moves-table tr[data-move="' + f.move + '"]');
    if (row) { row.classList.add('current'); }
  }

  function build(n) {
    var f = g.frames[n];
    var data = div.data.map(function (t) { return Object.assign({}, t); });
    g.parts.forEach(function (t, k) {
      var p = g.postures[k][f.posture[k]];
      data[t].x = p.x; data[t].y = p.y; data[t].z = p.z;
    });
    Object.keys(g.traces).forEach(function (key) {
      var t = data[g.traces[key]], u = f.update[key];
      if (!u) { return; }
      t.x = u.x; t.y = u.y; t.z = u.z;
      if (u.text) { t.text = u.text; if (t.hovertext) { t.hovertext = u.text; } }
      if (u['marker.color']) { t.marker = Object.assign({}, t.marker, {color: u['marker.color']}); }
    });
    g.regions.forEach(function (t, k) { data[t].visible = f.regions[k]; });
    return data;
  }

  function show(n) {
    wanted = n;
    slider.value = String(n);
    label.textContent = g.frames[n].label;
    count.textContent = 'frame ' + (n + 1) + ' of ' + g.frames.length;
    highlight(g.frames[n]);
    if (busy) { return; }
    busy = true;
    Plotly.react(div, build(n), div.layout).then(function () {
      busy = false;
      shown = n;
      div.setAttribute('data-frame', String(n));
      if (wanted !== shown) { show(wanted); } else if (playing) { schedule(); }
    });
  }

  function schedule() {
    if (shown >= g.frames.length - 1) { stop(); return; }
    timer = setTimeout(function () { show(shown + 1); }, g.frames[shown].ms);
  }

  function stop() {
    playing = false;
    if (timer) { clearTimeout(timer); timer = null; }
    play.textContent = '\\u25b6 play';
  }

  function start() {
    if (wanted >= g.frames.length - 1) { show(0); }
    playing = true;
    play.textContent = '\\u275a\\u275a pause';
    if (!busy) { schedule(); }
  }

  function ready() {
    div.setAttribute('data-frame', '0');
    highlight(g.frames[0]);
    slider.addEventListener('input', function () { stop(); show(parseInt(slider.value, 10)); });
    play.addEventListener('click', function () { if (playing) { stop(); } else { start(); } });
    document.getElementById('hg-gait-prev').addEventListener('click', function () {
      stop(); show(Math.max(0, wanted - 1));
    });
    document.getElementById('hg-gait-next').addEventListener('click', function () {
      stop(); show(Math.min(g.frames.length - 1, wanted + 1));
    });
    // links: report.html#frame=N opens at frame N, report.html#play plays the gait
    var m = /^#frame=(\\d+)$/.exec(window.location.hash);
    if (m) { show(Math.min(g.frames.length - 1, parseInt(m[1], 10))); }
    if (window.location.hash === '#play') { start(); }
    document.body.setAttribute('data-gait-ready', '1');
  }

  // the page script draws the figures after this one runs: wait for the scene
  (function wait() {
    if (div.getAttribute('data-rendered') === '1') { ready(); } else { setTimeout(wait, 50); }
  })();
})();
"""
