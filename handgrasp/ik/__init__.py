"""Precision-grasp inverse kinematics for four-finger hands.

``solve_grasp_ik(hand, contacts, normals, mu, backend="pinocchio")`` places the
palm (free 6-DoF pose) and the finger joints so that each fingertip sphere
touches its contact with the pad inside the friction cone, joints inside their
limits, no part of the hand inside the object and no finger through another.
Two backends share one result type: ``pinocchio`` (damped least squares, the
default) and ``mink`` (differential IK on a MuJoCo model with a QP solver).
"""

from handgrasp.ik.assignment import enumerate_assignments
from handgrasp.ik.result import IKResult
from handgrasp.ik.solve import BACKENDS, solve_grasp_ik, solve_grasp_ik_all
from handgrasp.ik.tolerances import IKTolerances

__all__ = [
    "BACKENDS",
    "IKResult",
    "IKTolerances",
    "enumerate_assignments",
    "solve_grasp_ik",
    "solve_grasp_ik_all",
]
