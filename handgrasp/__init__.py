"""handgrasp: four-finger gaiting grasps on polyhedral objects.

From a three-finger force-closure grasp, compute where a fourth finger can go
so that any of three fingers can be lifted without losing force closure
(Prado & Suarez), then check with inverse kinematics that a real hand reaches
the grasp.
"""

from handgrasp.closure import (
    BatchForceClosure,
    ForceClosureResult,
    Proposition1Result,
    force_closure,
    force_closure_triples,
    proposition1,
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
from handgrasp.polyhedron import Contacts, Face, MeshTolerances, Polyhedron

__version__ = "0.1.0"

__all__ = [
    "BatchForceClosure",
    "ContactError",
    "ContactOffSurfaceError",
    "Contacts",
    "DegenerateContactsError",
    "DegenerateMeshError",
    "Face",
    "ForceClosureResult",
    "HandGraspError",
    "HandModelError",
    "InvalidArgumentError",
    "InvalidFrictionError",
    "MeshError",
    "MeshLoadError",
    "MeshTolerances",
    "NonFiniteInputError",
    "NonWatertightMeshError",
    "NotForceClosureError",
    "Polyhedron",
    "Proposition1Result",
    "ShapeError",
    "UnknownObjectError",
    "__version__",
    "force_closure",
    "force_closure_triples",
    "half_angle",
    "proposition1",
]
