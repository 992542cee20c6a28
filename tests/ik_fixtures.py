"""Known-answer problems for the hand and IK tests (shared, built once per module).

- :func:`reachable_grasps`: contacts made from random in-limit, self-collision-free
  hand configurations (forward kinematics of the fingertip spheres, normals
  along the pads), which the IK must reach.
- :func:`check_independently`: re-checks an IK solution without Pinocchio or
  MuJoCo, through yourdfpy forward kinematics and trimesh signed distances.
- :func:`box_mesh`, :func:`frustum_mesh`: the 6 x 5 x 4 cm box and a 14-face
  convex solid (a 12-sided frustum).
- :func:`random_configurations`: random in-limit hand configurations with the palm
  near a point, for collision queries.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import trimesh
import yourdfpy

from handgrasp.hands import Hand, load_hand
from handgrasp.ik.collision import CollisionChecker
from handgrasp.ik.pinocchio_backend import PinocchioHandModel
from handgrasp.ik.result import IKResult

IDENTITY = {"thumb": 0, "index": 1, "middle": 2, "ring": 3}


@functools.lru_cache(maxsize=2)
def hand(name: str = "allegro_right") -> Hand:
    return load_hand(name)


def box_mesh() -> trimesh.Trimesh:
    return trimesh.creation.box((0.06, 0.05, 0.04))


def random_q(pm: PinocchioHandModel, rng: np.random.Generator) -> np.ndarray:
    """A random in-limit configuration near the origin (unit free-flyer quaternion)."""
    q = pin.neutral(pm.model)
    q[:3] = rng.normal(scale=0.05, size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(pm.lower, pm.upper)
    return q


def frustum_mesh() -> trimesh.Trimesh:
    """12-sided frustum: 12 side faces + top + bottom = 14 planar faces."""
    k = np.arange(12) * 2 * math.pi / 12
    bottom = np.c_[0.035 * np.cos(k), 0.035 * np.sin(k), np.full(12, -0.025)]
    top = np.c_[0.025 * np.cos(k), 0.025 * np.sin(k), np.full(12, 0.025)]
    return trimesh.convex.convex_hull(np.vstack([bottom, top]))


@dataclass(frozen=True)
class Grasp:
    contacts: np.ndarray
    normals: np.ndarray
    q: np.ndarray


def reachable_grasps(h: Hand, count: int, seed: int) -> list[Grasp]:
    """Contacts from random in-limit hand configurations without finger collisions."""
    pm = PinocchioHandModel.for_hand(h)
    checker = CollisionChecker.for_hand(h, pm.model, None)
    rng = np.random.default_rng(seed)
    data = pm.model.createData()
    out: list[Grasp] = []
    while len(out) < count:
        qj = rng.uniform(pm.lower, pm.upper)
        rot = pin.exp3(rng.normal(size=3))
        palm = pin.SE3(rot, rng.uniform(-0.1, 0.1, 3))
        q = np.r_[pin.SE3ToXYZQUAT(palm), qj]
        pos, axes = pm.tip_poses(data, q)
        gdata = checker.create_data()
        checker.update(pm.model, data, gdata)
        if checker.finger_finger(gdata, 0.0):
            continue
        normals = -axes
        out.append(Grasp(pos - pm.radii[:, None] * normals, normals, q))
    return out


@functools.lru_cache(maxsize=2)
def _urdf(path: str) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(
        path, load_meshes=False, build_collision_scene_graph=False, load_collision_meshes=False
    )


@dataclass(frozen=True)
class IndependentCheck:
    tip_error_m: dict[str, float]
    pad_angle_rad: dict[str, float]
    joint_violation_rad: float
    max_depth_m: float
    deepest: str


def _box_points(size: np.ndarray) -> np.ndarray:
    g = np.array([-0.5, 0.0, 0.5])
    grid = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    return grid * size


def check_independently(
    h: Hand,
    result: IKResult,
    contacts: np.ndarray,
    normals: np.ndarray,
    obstacle: trimesh.Trimesh | None = None,
) -> IndependentCheck:
    """Re-check a solution with yourdfpy forward kinematics and trimesh geometry.

    The palm pose comes from the result (root link in the object frame), the
    joints by URDF name. Hand-object depth: for each box primitive the largest
    signed distance (trimesh: positive inside) over its corners, edge and face
    midpoints and centre; for each sphere, radius + signed distance of its centre.
    """
    robot = _urdf(str(h.urdf))
    robot.update_cfg({name: float(v) for name, v in result.joints.items()})
    palm = result.palm_transform()
    tip_err: dict[str, float] = {}
    pad: dict[str, float] = {}
    for f in h.fingers:
        T = palm @ robot.get_transform(frame_to=f.tip_frame, frame_from=robot.base_link)
        k = result.assignment[f.role]
        target = contacts[k] + f.tip_radius * normals[k]
        tip_err[f.role] = float(np.linalg.norm(T[:3, 3] - target))
        axis = T[:3, :3] @ f.pad_axis
        pad[f.role] = float(np.arccos(np.clip(axis @ -normals[k], -1.0, 1.0)))
    violation = 0.0
    for name, (lo, hi) in h.joint_limits.items():
        v = result.joints[name]
        violation = max(violation, lo - v, v - hi)
    depth, deepest = -math.inf, ""
    if obstacle is not None:
        for link_name, link in robot.link_map.items():
            T_link = palm @ robot.get_transform(frame_to=link_name, frame_from=robot.base_link)
            for c in link.collisions:
                T = T_link @ (c.origin if c.origin is not None else np.eye(4))
                if c.geometry.box is not None:
                    local = _box_points(np.asarray(c.geometry.box.size))
                    pts = local @ T[:3, :3].T + T[:3, 3]
                    d = float(np.max(trimesh.proximity.signed_distance(obstacle, pts)))
                elif c.geometry.sphere is not None:
                    sd = trimesh.proximity.signed_distance(obstacle, T[None, :3, 3])
                    d = float(c.geometry.sphere.radius + sd[0])
                else:
                    continue
                if d > depth:
                    depth, deepest = d, link_name
    return IndependentCheck(tip_err, pad, violation, depth, deepest)


def random_configurations(pm: PinocchioHandModel, centre, seed: int, count: int):
    """``count`` random configurations: the palm within 6 cm of ``centre`` (each axis),
    a random orientation, every joint uniform in its limits (fixed ``seed``)."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = pin.neutral(pm.model)
        q[:3] = np.asarray(centre) + rng.uniform(-0.06, 0.06, 3)
        q[3:7] = pin.Quaternion(*rng.normal(size=4)).normalized().coeffs()
        q[7:] = rng.uniform(pm.lower, pm.upper)
        yield q
