"""handgrasp: four-finger gaiting grasps on polyhedral objects.

From a three-finger force-closure grasp, compute where a fourth finger can go
so that any of three fingers can be lifted without losing force closure
(Prado & Suarez), then check with inverse kinematics that a real hand reaches
the grasp.
"""

from handgrasp import objects as objects
from handgrasp.closure import (
    BatchForceClosure,
    ForceClosureResult,
    Proposition1Result,
    force_closure,
    force_closure_triples,
    fourth_contact_lifts,
    proposition1,
    proposition1_batch,
)
from handgrasp.cones import half_angle
from handgrasp.exceptions import (
    ContactError,
    ContactOffSurfaceError,
    DegenerateContactsError,
    DegenerateMeshError,
    HandGraspError,
    HandModelError,
    InvalidArgumentError,
    InvalidFrictionError,
    MeshError,
    MeshLoadError,
    NonFiniteInputError,
    NonWatertightMeshError,
    NotForceClosureError,
    ShapeError,
    UnknownObjectError,
)
from handgrasp.initial import InitialGrasp, find_initial_grasps
from handgrasp.polyhedron import Contacts, Face, MeshTolerances, Polyhedron
from handgrasp.regions import Region, RegionSet, contact_regions
from handgrasp.selection import Candidate, select_candidates

__version__ = "0.1.0"

# Names whose modules pull in Pinocchio, MuJoCo or plotly: imported on first use.
_LAZY = {
    "Hand": "handgrasp.hands",
    "load_hand": "handgrasp.hands",
    "hand_names": "handgrasp.hands",
    "IKResult": "handgrasp.ik",
    "IKTolerances": "handgrasp.ik",
    "solve_grasp_ik": "handgrasp.ik",
    "solve_grasp_ik_all": "handgrasp.ik",
    "FingerTable": "handgrasp.ik.finger_table",
    "HandInitial": "handgrasp.hand_grasps",
    "Plan": "handgrasp.ranking",
    "RankedGrasp": "handgrasp.ranking",
    "find_hand_initial_grasps": "handgrasp.hand_grasps",
    "hold_initial_grasp": "handgrasp.hand_grasps",
    "plan": "handgrasp.planning",
    "render_plan_html": "handgrasp.report",
    "render_regions_html": "handgrasp.report",
}


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'handgrasp' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)


__all__ = [
    "BatchForceClosure",
    "Candidate",
    "ContactError",
    "ContactOffSurfaceError",
    "Contacts",
    "DegenerateContactsError",
    "DegenerateMeshError",
    "Face",
    "FingerTable",
    "ForceClosureResult",
    "Hand",
    "HandGraspError",
    "HandInitial",
    "HandModelError",
    "IKResult",
    "IKTolerances",
    "InitialGrasp",
    "InvalidArgumentError",
    "InvalidFrictionError",
    "MeshError",
    "MeshLoadError",
    "MeshTolerances",
    "NonFiniteInputError",
    "NonWatertightMeshError",
    "NotForceClosureError",
    "Plan",
    "Polyhedron",
    "Proposition1Result",
    "RankedGrasp",
    "Region",
    "RegionSet",
    "ShapeError",
    "UnknownObjectError",
    "__version__",
    "contact_regions",
    "find_hand_initial_grasps",
    "find_initial_grasps",
    "force_closure",
    "force_closure_triples",
    "fourth_contact_lifts",
    "half_angle",
    "hand_names",
    "hold_initial_grasp",
    "load_hand",
    "plan",
    "proposition1",
    "proposition1_batch",
    "render_plan_html",
    "render_regions_html",
    "select_candidates",
    "solve_grasp_ik",
    "solve_grasp_ik_all",
]
