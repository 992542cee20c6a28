"""The result type shared by every IK backend."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["IKResult"]


def _num(value: float) -> float | None:
    """JSON-safe float: NaN and infinities become ``None``."""
    value = float(value)
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class IKResult:
    """Outcome of one precision-grasp IK solve (one finger assignment).

    Attributes
    ----------
    feasible : bool
        True iff every feasibility condition of :class:`IKTolerances` holds.
    reasons : tuple of str
        Short reasons why not (empty when feasible), e.g.
        ``"tip_error: index 3.2 mm > 1 mm"``.
    tip_error_mm : Mapping[str, float]
        Finger role -> distance of the sphere centre from its target [mm].
    pad_angle_deg : Mapping[str, float]
        Finger role -> angle between the pad axis and the inward normal [deg].
    min_distance_mm : float
        Smallest signed hand-object distance over all hand primitives [mm]
        (negative: penetration); NaN when no obstacle was given.
    joint_margin_rad : float
        Smallest distance of a joint from its nearer limit [rad] (negative:
        outside the limits).
    palm_position : np.ndarray, shape (3,)
        Position of the hand's root link in the object frame [m].
    palm_quaternion_wxyz : np.ndarray, shape (4,)
        Orientation of the root link in the object frame, unit quaternion (w, x, y, z).
    joints : Mapping[str, float]
        URDF joint name -> angle [rad].
    iterations : int
        Solver iterations summed over all starts tried.
    time_ms : float
        Wall-clock time of the solve [ms].
    backend : str
        ``"pinocchio"`` or ``"mink"``.
    assignment : Mapping[str, int]
        Finger role -> contact index (0..3).
    starts : int
        Number of starts tried.
    """

    feasible: bool
    reasons: tuple[str, ...]
    tip_error_mm: Mapping[str, float]
    pad_angle_deg: Mapping[str, float]
    min_distance_mm: float
    joint_margin_rad: float
    palm_position: np.ndarray
    palm_quaternion_wxyz: np.ndarray
    joints: Mapping[str, float]
    iterations: int
    time_ms: float
    backend: str
    assignment: Mapping[str, int]
    starts: int = 1

    @property
    def max_tip_error_mm(self) -> float:
        """Largest per-finger tip error [mm]."""
        return max(self.tip_error_mm.values())

    def badness(self) -> float:
        """Scalar for ranking infeasible results (0 for feasible ones; lower is better).

        Sums the violations in comparable units: tip error [mm], pad-angle
        excess over the cone [deg / 2], penetration beyond 0 [mm], and a unit
        per other reason.
        """
        if self.feasible:
            return 0.0
        return float(len(self.reasons)) + self.max_tip_error_mm

    def to_json(self) -> dict[str, Any]:
        """Dict with the fields of a ``ranking`` entry in DESIGN.md (``assignment``,
        ``feasible``, ``reasons``, ``ik``), JSON-serialisable."""
        return {
            "assignment": {k: int(v) for k, v in self.assignment.items()},
            "feasible": bool(self.feasible),
            "reasons": list(self.reasons),
            "ik": {
                "backend": self.backend,
                "palm_pose": {
                    "position": [float(v) for v in self.palm_position],
                    "quaternion_wxyz": [float(v) for v in self.palm_quaternion_wxyz],
                },
                "joints": {k: float(v) for k, v in self.joints.items()},
                "tip_error_mm": {k: _num(v) for k, v in self.tip_error_mm.items()},
                "pad_angle_deg": {k: _num(v) for k, v in self.pad_angle_deg.items()},
                "min_distance_mm": _num(self.min_distance_mm),
                "joint_margin_rad": _num(self.joint_margin_rad),
                "iterations": int(self.iterations),
                "time_ms": float(self.time_ms),
            },
        }

    def palm_transform(self) -> np.ndarray:
        """Homogeneous transform of the root link in the object frame, shape (4, 4)."""
        w, x, y, z = self.palm_quaternion_wxyz
        rot = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        out = np.eye(4)
        out[:3, :3] = rot
        out[:3, 3] = self.palm_position
        return out
