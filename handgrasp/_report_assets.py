"""Helpers of the HTML report: posed hand meshes and the page template.

The hand is drawn from the visual meshes its URDF names. Each mesh file is
loaded once per hand model, simplified by vertex clustering (so a report with
several posed hands stays small), and posed with yourdfpy forward kinematics:

``T_object_mesh = T_object_root @ T_root_link(q) @ T_link_visual``

where ``T_object_root`` is the IK palm pose (the URDF root link in the object
frame), ``T_root_link(q)`` the forward kinematics of the link for the joint
values ``q`` and ``T_link_visual`` the ``<visual><origin>`` of the URDF
(with the mesh ``scale``, when given).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import trimesh
import yourdfpy

from handgrasp.exceptions import HandModelError
from handgrasp.hands import Hand

__all__ = [
    "PAGE_CSS",
    "PAGE_SCRIPT",
    "PosedHand",
    "cluster_decimate",
    "pose_hand",
    "transform_from_pose",
]

#: Edge of the vertex-clustering grid cell [m] for the hand meshes: 1.5 mm
#: keeps the silhouette of a 20 mm wide Allegro phalanx and cuts the
#: triangle count about fourfold.
HAND_MESH_CELL_M = 1.5e-3


@dataclass(frozen=True)
class PosedHand:
    """One hand mesh posed in the object frame (all arrays read-only)."""

    #: Vertices [m], shape (n, 3), of the whole hand merged into one mesh.
    vertices: np.ndarray
    #: Triangles as vertex indices, shape (m, 3).
    faces: np.ndarray
    #: Per-triangle flag: True on fingertip links (drawn in a lighter colour), shape (m,).
    tip_faces: np.ndarray
    #: Finger role -> origin of its tip frame (the fingertip sphere centre) [m], shape (3,).
    tip_centres: Mapping[str, np.ndarray]


def transform_from_pose(position: npt.ArrayLike, quaternion_wxyz: npt.ArrayLike) -> np.ndarray:
    """Homogeneous transform, shape (4, 4), from a position and a unit quaternion (w, x, y, z).

    The quaternion is normalised first.

    Raises
    ------
    ValueError
        If the position is not 3 finite numbers or the quaternion not 4 finite
        numbers with a non-zero norm.
    """
    p = np.asarray(position, dtype=float)
    q = np.asarray(quaternion_wxyz, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"palm position must be 3 finite numbers, got {position!r}")
    norm = float(np.linalg.norm(q)) if q.shape == (4,) else 0.0
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(
            f"palm quaternion_wxyz must be 4 numbers, not all 0, got {quaternion_wxyz!r}"
        )
    w, x, y, z = q / norm
    out = np.eye(4)
    out[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    out[:3, 3] = p
    return out


def cluster_decimate(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, cell: float
) -> tuple[np.ndarray, np.ndarray]:
    """Simplify a triangle mesh by vertex clustering on a cubic grid.

    All vertices in one grid cell of edge ``cell`` [m] merge into their mean;
    triangles that lose a corner by the merge, and duplicates, are dropped.
    Every output vertex is within ``cell * sqrt(3)`` of the input vertices it
    replaces, so the bounding box shrinks by at most that much.

    Parameters
    ----------
    vertices : array-like, shape (n, 3)
    faces : array-like of int, shape (m, 3)
    cell : float
        Grid cell edge [m], > 0.

    Returns
    -------
    vertices : np.ndarray, shape (n', 3)
    faces : np.ndarray of int, shape (m', 3)
    """
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if not cell > 0.0:
        raise ValueError(f"cell must be > 0 [m], got {cell!r}")
    if len(v) == 0 or len(f) == 0:
        return v.copy(), f.copy()
    keys = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, cluster, v)
    new_v = sums / counts[:, None]
    new_f = cluster[f]
    keep = (
        (new_f[:, 0] != new_f[:, 1]) & (new_f[:, 1] != new_f[:, 2]) & (new_f[:, 0] != new_f[:, 2])
    )
    new_f = new_f[keep]
    if len(new_f):
        # the same triangle reached from both sides of a thin wall is kept once per orientation
        _, first = np.unique(np.sort(new_f, axis=1), axis=0, return_index=True)
        new_f = new_f[np.sort(first)]
    used = np.unique(new_f)
    remap = np.full(len(new_v), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return new_v[used], remap[new_f]


@dataclass(frozen=True)
class _VisualPart:
    link: str
    origin: np.ndarray  # (4, 4): link frame -> mesh frame, scale included
    vertices: np.ndarray
    faces: np.ndarray
    is_tip: bool


@dataclass(frozen=True)
class _HandVisuals:
    robot: yourdfpy.URDF
    parts: tuple[_VisualPart, ...]


def _resolve_mesh(filename: str, hand: Hand) -> Path:
    candidates: list[Path] = []
    if filename.startswith("package://"):
        rest = filename[len("package://") :]
        candidates = [Path(d) / rest for d in hand.package_dirs]
    elif filename.startswith("file://"):
        candidates = [Path(filename[len("file://") :])]
    else:
        path = Path(filename)
        candidates = [path] if path.is_absolute() else [hand.urdf.parent / path]
    for c in candidates:
        if c.is_file():
            return c
    raise HandModelError(
        f"visual mesh {filename!r} of {hand.urdf} not found; looked at "
        + ", ".join(str(c) for c in candidates)
    )


def _load_visuals(hand: Hand, cell: float) -> _HandVisuals:
    robot = yourdfpy.URDF.load(
        str(hand.urdf),
        load_meshes=False,
        build_collision_scene_graph=False,
        load_collision_meshes=False,
    )
    tip_links = {f.tip_frame for f in hand.fingers}
    cache: dict[Path, tuple[np.ndarray, np.ndarray]] = {}
    parts: list[_VisualPart] = []
    for link_name, link in robot.link_map.items():
        for visual in link.visuals:
            geometry = visual.geometry
            if geometry is None or geometry.mesh is None:
                continue
            path = _resolve_mesh(geometry.mesh.filename, hand)
            if path not in cache:
                mesh: Any = trimesh.load(path, force="mesh")
                cache[path] = cluster_decimate(mesh.vertices, mesh.faces, cell)
            vertices, faces = cache[path]
            origin = np.eye(4) if visual.origin is None else np.asarray(visual.origin, float)
            if geometry.mesh.scale is not None:
                origin = origin @ np.diag(np.r_[np.broadcast_to(geometry.mesh.scale, 3), 1.0])
            parts.append(_VisualPart(link_name, origin, vertices, faces, link_name in tip_links))
    if not parts:
        raise HandModelError(f"the URDF {hand.urdf} has no visual meshes to draw")
    return _HandVisuals(robot, tuple(parts))


def pose_hand(
    hand: Hand,
    joints: Mapping[str, float],
    position: npt.ArrayLike,
    quaternion_wxyz: npt.ArrayLike,
    *,
    cell: float = HAND_MESH_CELL_M,
) -> PosedHand:
    """The hand's visual meshes posed in the object frame, merged into one mesh.

    Parameters
    ----------
    hand : Hand
        The hand model; its URDF visual meshes are loaded once per hand object.
    joints : Mapping[str, float]
        URDF joint name -> angle [rad]; joints left out stay at 0.
    position : array-like, shape (3,)
        Position of the URDF root link in the object frame [m].
    quaternion_wxyz : array-like, shape (4,)
        Orientation of the root link in the object frame.
    cell : float
        Vertex-clustering cell edge [m] for the mesh simplification.

    Returns
    -------
    PosedHand

    Raises
    ------
    HandModelError
        If a visual mesh file is missing or a joint name is not in the URDF.
    ValueError
        For a malformed palm pose.
    """
    palm = transform_from_pose(position, quaternion_wxyz)
    visuals: _HandVisuals = hand.cached(
        f"report_visuals_{cell:g}", lambda: _load_visuals(hand, cell)
    )
    robot = visuals.robot
    unknown = sorted(set(joints) - set(robot.actuated_joint_names))
    if unknown:
        raise HandModelError(
            f"joints {unknown} are not actuated joints of {hand.urdf}; "
            f"joints: {list(robot.actuated_joint_names)}"
        )
    cfg = {name: float(joints.get(name, 0.0)) for name in robot.actuated_joint_names}
    robot.update_cfg(cfg)

    def link_pose(link: str) -> np.ndarray:
        return palm @ robot.get_transform(frame_to=link, frame_from=hand.root_link)

    all_v: list[np.ndarray] = []
    all_f: list[np.ndarray] = []
    tips: list[np.ndarray] = []
    offset = 0
    for part in visuals.parts:
        T = link_pose(part.link) @ part.origin
        all_v.append(part.vertices @ T[:3, :3].T + T[:3, 3])
        all_f.append(part.faces + offset)
        tips.append(np.full(len(part.faces), part.is_tip))
        offset += len(part.vertices)
    vertices = np.vstack(all_v)
    faces = np.vstack(all_f)
    tip_faces = np.concatenate(tips)
    centres = {f.role: link_pose(f.tip_frame)[:3, 3].copy() for f in hand.fingers}
    for a in (vertices, faces, tip_faces, *centres.values()):
        a.flags.writeable = False
    return PosedHand(vertices, faces, tip_faces, centres)


#: Style sheet of the report page (no external fonts or images).
PAGE_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif;
       margin: 0 auto; max-width: 1500px; padding: 0 1.5em 3em; color: #1d2329; }
h1 { font-size: 1.5em; margin: 0.8em 0 0.2em; }
h2 { font-size: 1.15em; margin: 1.6em 0 0.4em; border-bottom: 1px solid #d5dbe1; }
.meta { color: #56616b; font-size: 0.9em; }
.meta code { background: #f1f3f5; padding: 0 0.3em; border-radius: 3px; }
.notice { background: #fff4e0; border-left: 4px solid #e8a33d;
          padding: 0.6em 1em; margin: 0.8em 0; }
.figure { width: 100%; }
.scene { height: 720px; }
.plot { height: 420px; }
.plots { display: grid; grid-template-columns: 1fr 1fr; gap: 1em; }
table { border-collapse: collapse; font-size: 0.82em; width: 100%; }
th, td { border: 1px solid #d5dbe1; padding: 0.25em 0.45em; text-align: left; vertical-align: top; }
th { background: #eef1f4; position: sticky; top: 0; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.feasible td.verdict { color: #17803d; font-weight: 600; }
tr.infeasible td.verdict { color: #b3261e; font-weight: 600; }
tr.infeasible { color: #4a5158; }
.swatch { display: inline-block; width: 0.9em; height: 0.9em; vertical-align: -0.1em;
          border-radius: 2px; margin-right: 0.35em; border: 1px solid #0003; }
.reasons { max-width: 28em; }
.legend-item { margin-right: 1.2em; white-space: nowrap; }
"""

#: Draws every ``<script type="application/json" class="hg-figure">`` with the
#: inlined plotly.js and marks the target div with ``data-rendered="1"`` once
#: plotted; ``<body data-figures-rendered>`` counts the finished figures.
PAGE_SCRIPT = """
(function () {
  var specs = document.querySelectorAll('script.hg-figure');
  var done = 0;
  document.body.setAttribute('data-figures-total', String(specs.length));
  specs.forEach(function (spec) {
    var div = document.getElementById(spec.getAttribute('data-target'));
    var fig = JSON.parse(spec.textContent);
    var config = {responsive: true, displaylogo: false, showLink: false, plotlyServerURL: ''};
    Plotly.newPlot(div, fig.data, fig.layout, config).then(function () {
      div.setAttribute('data-rendered', '1');
      done += 1;
      document.body.setAttribute('data-figures-rendered', String(done));
    });
  });
})();
"""


def figure_json(fig: Any) -> str:
    """Plotly figure as JSON safe to place inside a ``<script>`` element."""
    import plotly.io as pio

    return pio.to_json(fig, validate=False).replace("</", "<\\/")
