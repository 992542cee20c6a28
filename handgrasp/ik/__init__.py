"""Precision-grasp inverse kinematics for four-finger hands.

``solve_grasp_ik(hand, contacts, normals, mu, backend="pinocchio")`` places the
palm (free 6-DoF pose) and the finger joints so that each fingertip sphere
touches its contact with the pad inside the friction cone, joints inside their
limits, no part of the hand inside the object and no finger through another.
Two backends share one result type: ``pinocchio`` (damped least squares, the
default) and ``mink`` (differential IK on a MuJoCo model with a QP solver).
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported on first use: the CLI parser imports ik.command only
    from handgrasp.ik.assignment import enumerate_assignments
    from handgrasp.ik.result import IKResult
    from handgrasp.ik.solve import BACKENDS, solve_grasp_ik, solve_grasp_ik_all
    from handgrasp.ik.tolerances import IKTolerances

_LAZY = {
    "BACKENDS": "handgrasp.ik.solve",
    "IKResult": "handgrasp.ik.result",
    "IKTolerances": "handgrasp.ik.tolerances",
    "enumerate_assignments": "handgrasp.ik.assignment",
    "solve_grasp_ik": "handgrasp.ik.solve",
    "solve_grasp_ik_all": "handgrasp.ik.solve",
}


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'handgrasp.ik' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)


__all__ = [
    "BACKENDS",
    "IKResult",
    "IKTolerances",
    "enumerate_assignments",
    "solve_grasp_ik",
    "solve_grasp_ik_all",
]
