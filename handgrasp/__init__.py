"""handgrasp: four-finger gaiting grasps on polyhedral objects.

From a three-finger force-closure grasp, compute where a fourth finger can go
so that any of three fingers can be lifted without losing force closure
(Prado & Suarez), then check with inverse kinematics that a real hand reaches
the grasp.
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the names for type checkers; at run time they load on first use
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
        AmbiguousContactError,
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
    from handgrasp.gait import Gait, GaitMove, GaitState, Goal, plan_gait
    from handgrasp.initial import InitialGrasp, find_initial_grasps
    from handgrasp.polyhedron import Contacts, Face, MeshTolerances, Polyhedron
    from handgrasp.regions import Patch, Region, RegionSet, contact_regions
    from handgrasp.selection import Candidate, select_candidates

__version__ = "0.1.0"

# Every public name is imported on first use, so that ``import handgrasp`` (and the
# command line's start-up) does not pay for NumPy, trimesh, Pinocchio or plotly.
_LAZY = {
    "AmbiguousContactError": "handgrasp.exceptions",
    "BatchForceClosure": "handgrasp.closure",
    "Candidate": "handgrasp.selection",
    "ContactError": "handgrasp.exceptions",
    "ContactOffSurfaceError": "handgrasp.exceptions",
    "Contacts": "handgrasp.polyhedron",
    "DegenerateContactsError": "handgrasp.exceptions",
    "DegenerateMeshError": "handgrasp.exceptions",
    "Face": "handgrasp.polyhedron",
    "FingerTable": "handgrasp.ik.finger_table",
    "ForceClosureResult": "handgrasp.closure",
    "Gait": "handgrasp.gait",
    "GaitMove": "handgrasp.gait",
    "GaitState": "handgrasp.gait",
    "Goal": "handgrasp.gait",
    "Hand": "handgrasp.hands",
    "HandGraspError": "handgrasp.exceptions",
    "HandInitial": "handgrasp.hand_grasps",
    "HandModelError": "handgrasp.exceptions",
    "IKResult": "handgrasp.ik",
    "IKTolerances": "handgrasp.ik",
    "InitialGrasp": "handgrasp.initial",
    "InvalidArgumentError": "handgrasp.exceptions",
    "InvalidFrictionError": "handgrasp.exceptions",
    "MeshError": "handgrasp.exceptions",
    "MeshLoadError": "handgrasp.exceptions",
    "MeshTolerances": "handgrasp.polyhedron",
    "NonFiniteInputError": "handgrasp.exceptions",
    "NonWatertightMeshError": "handgrasp.exceptions",
    "NotForceClosureError": "handgrasp.exceptions",
    "Patch": "handgrasp.regions",
    "Plan": "handgrasp.ranking",
    "Polyhedron": "handgrasp.polyhedron",
    "Proposition1Result": "handgrasp.closure",
    "RankedGrasp": "handgrasp.ranking",
    "Region": "handgrasp.regions",
    "RegionSet": "handgrasp.regions",
    "ShapeError": "handgrasp.exceptions",
    "UnknownObjectError": "handgrasp.exceptions",
    "contact_regions": "handgrasp.regions",
    "find_hand_initial_grasps": "handgrasp.hand_grasps",
    "find_initial_grasps": "handgrasp.initial",
    "force_closure": "handgrasp.closure",
    "force_closure_triples": "handgrasp.closure",
    "fourth_contact_lifts": "handgrasp.closure",
    "half_angle": "handgrasp.cones",
    "hand_names": "handgrasp.hands",
    "hold_initial_grasp": "handgrasp.hand_grasps",
    "load_hand": "handgrasp.hands",
    "plan": "handgrasp.planning",
    "plan_gait": "handgrasp.gait",
    "proposition1": "handgrasp.closure",
    "proposition1_batch": "handgrasp.closure",
    "render_gait_html": "handgrasp.gait_report",
    "render_plan_html": "handgrasp.report",
    "render_regions_html": "handgrasp.report",
    "annotate_capacity": "handgrasp.capacity",
    "grasp_capacity": "handgrasp.capacity",
    "load_capacity": "handgrasp.capacity",
    "simulate": "handgrasp.simulate",
    "select_candidates": "handgrasp.selection",
    "solve_grasp_ik": "handgrasp.ik",
    "solve_grasp_ik_all": "handgrasp.ik",
}


def __getattr__(name: str) -> object:
    import importlib

    if name == "objects":
        return importlib.import_module("handgrasp.objects")
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'handgrasp' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


__all__ = [
    "AmbiguousContactError",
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
    "Gait",
    "GaitMove",
    "GaitState",
    "Goal",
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
    "Patch",
    "Plan",
    "Polyhedron",
    "Proposition1Result",
    "RankedGrasp",
    "Region",
    "RegionSet",
    "ShapeError",
    "UnknownObjectError",
    "__version__",
    "annotate_capacity",
    "contact_regions",
    "find_hand_initial_grasps",
    "find_initial_grasps",
    "force_closure",
    "force_closure_triples",
    "fourth_contact_lifts",
    "grasp_capacity",
    "half_angle",
    "hand_names",
    "hold_initial_grasp",
    "load_capacity",
    "load_hand",
    "plan",
    "plan_gait",
    "proposition1",
    "proposition1_batch",
    "render_gait_html",
    "render_plan_html",
    "render_regions_html",
    "select_candidates",
    "simulate",
    "solve_grasp_ik",
    "solve_grasp_ik_all",
]
