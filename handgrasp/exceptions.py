"""Exceptions raised by handgrasp.

Every error caused by bad input derives from :class:`HandGraspError`; the
command line turns these into one line on stderr and exit code 2. Each
exception keeps the offending input as attributes so that a caller can
inspect it.
"""

from __future__ import annotations

from typing import Any


class HandGraspError(Exception):
    """Root of every handgrasp error caused by bad input."""


class MeshError(HandGraspError):
    """A mesh could not be used as a polyhedral object."""


class MeshLoadError(MeshError):
    """The mesh file is missing, unreadable, not a mesh, or empty."""

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason
        super().__init__(f"cannot load mesh {source!r}: {reason}")


class NonWatertightMeshError(MeshError):
    """The mesh does not enclose a volume (open boundary or bad winding)."""

    def __init__(self, source: str, detail: str, hint: str | None = None) -> None:
        self.source = source
        self.detail = detail
        self.hint = hint
        super().__init__(
            f"mesh {source!r} is not watertight: {detail}; a polyhedral object must be a "
            "closed, consistently oriented surface" + (f" ({hint})" if hint else "")
        )


class DegenerateMeshError(MeshError):
    """The mesh has triangles of (near) zero area or encloses no volume."""

    def __init__(self, source: str, detail: str) -> None:
        self.source = source
        self.detail = detail
        super().__init__(f"mesh {source!r} is degenerate: {detail}")


class UnknownObjectError(HandGraspError):
    """A built-in object name that does not exist."""

    def __init__(self, name: str, available: list[str]) -> None:
        self.name = name
        self.available = available
        super().__init__(
            f"unknown object {name!r}; built-in objects: {', '.join(available)} "
            "(or give a path to a mesh file)"
        )


class InvalidArgumentError(HandGraspError, ValueError):
    """A scalar argument outside its valid range (mu, scale, tolerances, counts)."""

    def __init__(self, name: str, value: Any, valid: str) -> None:
        self.name = name
        self.value = value
        self.valid = valid
        super().__init__(f"invalid {name}: {value!r}; {valid}")


class InvalidFrictionError(InvalidArgumentError):
    """The friction coefficient is not a positive finite number."""

    def __init__(self, value: Any) -> None:
        super().__init__("friction coefficient mu", value, "mu must be a positive finite number")


class NonFiniteInputError(HandGraspError, ValueError):
    """An array input holds NaN or infinity."""

    def __init__(self, name: str, where: str) -> None:
        self.name = name
        self.where = where
        super().__init__(f"{name} must be finite, found {where}")


class ShapeError(HandGraspError, ValueError):
    """An array input has the wrong shape."""

    def __init__(self, name: str, shape: tuple[int, ...], expected: str) -> None:
        self.name = name
        self.shape = shape
        self.expected = expected
        super().__init__(f"{name} has shape {shape}, expected {expected}")


class ContactError(HandGraspError):
    """Contacts that cannot form a grasp as given."""


class ContactOffSurfaceError(ContactError):
    """A contact point is farther from the object surface than the tolerance."""

    def __init__(self, index: int, point: Any, distance: float, tolerance: float) -> None:
        self.index = index
        self.point = point
        self.distance = distance
        self.tolerance = tolerance
        super().__init__(
            f"contact {index} at {_fmt_point(point)} is {distance:.6g} m from the object "
            f"surface; contacts must lie within {tolerance:.3g} m of a face"
        )


class AmbiguousContactError(ContactError):
    """A contact point as close to two faces of different orientation (its normal is unclear).

    This happens on an edge, or where two faces coincide with opposite normals
    (touching bodies that were not merged into one solid).
    """

    def __init__(
        self, index: int, point: Any, faces: tuple[int, int], normals: Any, distance: float
    ) -> None:
        self.index = index
        self.point = point
        self.faces = faces
        self.normals = normals
        self.distance = distance
        a, b = faces
        super().__init__(
            f"contact {index} at {_fmt_point(point)} is ambiguous: it is as close to face {a} "
            f"(normal {_fmt_point(normals[0])}) as to face {b} (normal "
            f"{_fmt_point(normals[1])}), {distance:.3g} m from both; move it onto one face"
        )


class DegenerateContactsError(ContactError):
    """Coincident or collinear contacts, which cannot be force closure."""

    def __init__(self, detail: str) -> None:
        self.detail = detail
        super().__init__(f"degenerate contacts: {detail}")


class NotForceClosureError(ContactError):
    """The initial grasp given by the user is not force closure."""

    def __init__(self, margin: float, mu: float, min_mu: float) -> None:
        self.margin = margin
        self.mu = mu
        self.min_mu = min_mu
        need = (
            "no friction coefficient suffices"
            if min_mu == float("inf")
            else (f"it would need mu > {min_mu:.4g}")
        )
        super().__init__(
            f"the initial grasp is not force closure with mu = {mu:g} ({need}); "
            "give three contacts that are, or use --auto"
        )


class HandModelError(HandGraspError):
    """A hand model name or hand.toml file that cannot be used."""


def _fmt_point(point: Any) -> str:
    try:
        return "(" + ", ".join(f"{float(v):.6g}" for v in point) + ")"
    except (TypeError, ValueError):
        return repr(point)


class KernelCompileWarning(UserWarning):
    """handgrasp's numba kernels are being compiled (once per machine: the compiled code
    is cached on disk), which takes a minute or two.

    Filter it to silence the notice; set ``HANDGRASP_JIT=0`` to use the NumPy paths
    instead of compiling.
    """
