"""Public entry points of the precision-grasp IK."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt
import trimesh

from handgrasp.exceptions import (
    InvalidArgumentError,
    InvalidFrictionError,
    NonFiniteInputError,
    ShapeError,
)
from handgrasp.hands import Hand
from handgrasp.ik.assignment import enumerate_assignments, validate_assignment
from handgrasp.ik.collision import CollisionChecker
from handgrasp.ik.pinocchio_backend import (
    GraspTargets,
    PinocchioHandModel,
    evaluate,
    solve_pinocchio,
    warm_starts,
)
from handgrasp.ik.reach import ReachBound, reach_violations
from handgrasp.ik.result import IKResult
from handgrasp.ik.tolerances import IKTolerances

__all__ = ["BACKENDS", "solve_grasp_ik", "solve_grasp_ik_all"]

#: Names accepted by the ``backend`` argument.
BACKENDS: tuple[str, ...] = ("pinocchio", "mink")


def _as_points(value: npt.ArrayLike, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(name, np.shape(np.asarray(value, dtype=object)), "(4, 3) numbers") from exc
    if arr.shape != (4, 3):
        raise ShapeError(name, arr.shape, "(4, 3): four 3-D vectors")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise NonFiniteInputError(name, f"{arr[tuple(bad)]} at row {bad[0]}")
    return arr


def _validate(
    hand: Hand,
    contacts: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    backend: str,
    obstacle: trimesh.Trimesh | None,
) -> tuple[np.ndarray, np.ndarray, float]:
    if not isinstance(hand, Hand):
        raise InvalidArgumentError(
            "hand", hand, "must be a Hand; use handgrasp.load_hand(name_or_path) first"
        )
    points = _as_points(contacts, "contacts")
    n = _as_points(normals, "normals")
    norms = np.linalg.norm(n, axis=1)
    if np.any(norms < 1e-9):
        raise InvalidArgumentError("normals", n.tolist(), "every normal must be non-zero")
    n = n / norms[:, None]
    try:
        mu_f = float(mu)
    except (TypeError, ValueError) as exc:
        raise InvalidFrictionError(mu) from exc
    if not (math.isfinite(mu_f) and mu_f > 0.0):
        raise InvalidFrictionError(mu)
    if backend not in BACKENDS:
        raise InvalidArgumentError("backend", backend, f"choose one of {list(BACKENDS)}")
    if obstacle is not None and not isinstance(obstacle, trimesh.Trimesh):
        raise InvalidArgumentError(
            "obstacle", type(obstacle).__name__, "must be a trimesh.Trimesh or None"
        )
    return points, n, mu_f


def _backend(name: str) -> Callable[..., IKResult]:
    if name == "mink":
        from handgrasp.ik.mink_backend import solve_mink

        return solve_mink
    return solve_pinocchio


def _ordered_assignments(
    hand: Hand,
    points: np.ndarray,
    normals: np.ndarray,
    mu: float,
    assignment: Mapping[str, int] | None,
    lp: Sequence[int] | None,
    rng: np.random.Generator,
) -> list[GraspTargets]:
    """Targets per assignment, ordered by how well a start posture fits them."""
    if assignment is not None:
        return [GraspTargets.build(hand, points, normals, mu, validate_assignment(assignment))]
    pm = PinocchioHandModel.for_hand(hand)
    scored = []
    for a in enumerate_assignments(points, normals, lp=lp):
        targets = GraspTargets.build(hand, points, normals, mu, a)
        fit = warm_starts(pm, targets, rng, len(hand.postures))[0][0]
        scored.append((fit, targets))
    scored.sort(key=lambda s: s[0])
    return [t for _, t in scored]


def _run(
    hand: Hand,
    contacts: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    backend: str,
    obstacle: trimesh.Trimesh | None,
    assignment: Mapping[str, int] | None,
    rng: np.random.Generator | None,
    tolerances: IKTolerances | None,
    lp: Sequence[int] | None,
    max_assignments: int | None,
    max_starts: int,
    stop_at_feasible: bool,
    options: dict[str, Any],
) -> list[IKResult]:
    points, n, mu_f = _validate(hand, contacts, normals, mu, backend, obstacle)
    if max_starts < 1:
        raise InvalidArgumentError("max_starts", max_starts, "must be >= 1")
    if max_assignments is not None and max_assignments < 1:
        raise InvalidArgumentError("max_assignments", max_assignments, "must be >= 1 or None")
    gen = np.random.default_rng(0) if rng is None else rng
    tol = IKTolerances() if tolerances is None else tolerances
    solver = _backend(backend)
    candidates = _ordered_assignments(hand, points, n, mu_f, assignment, lp, gen)
    if max_assignments is not None:
        candidates = candidates[:max_assignments]
    results: list[IKResult] = []
    bound = ReachBound.for_hand(hand)
    for targets in candidates:
        out_of_reach = reach_violations(bound, targets.centres, tol.tip_m)
        if out_of_reach:
            results.append(_unreachable(hand, targets, obstacle, tol, gen, backend, out_of_reach))
            continue
        res = solver(
            hand,
            targets,
            obstacle=obstacle,
            tolerances=tol,
            rng=gen,
            max_starts=max_starts,
            **options,
        )
        results.append(res)
        if stop_at_feasible and res.feasible:
            break
    results.sort(key=lambda r: (not r.feasible, r.badness()))
    return results


def _unreachable(
    hand: Hand,
    targets: GraspTargets,
    obstacle: trimesh.Trimesh | None,
    tolerances: IKTolerances,
    rng: np.random.Generator,
    backend: str,
    why: list[str],
) -> IKResult:
    """The verdict for targets that fail the necessary reach test, without IK.

    The best warm start (rigid palm fit of a named posture) is judged by the
    shared :func:`~handgrasp.ik.pinocchio_backend.evaluate`, so the result has
    the usual per-finger numbers; ``why`` is put first among its reasons.
    """
    t0 = time.perf_counter()
    pm = PinocchioHandModel.for_hand(hand)
    checker = CollisionChecker.for_hand(hand, pm.model, obstacle)
    q = warm_starts(pm, targets, rng, 1)[0][1]
    res = evaluate(pm, q, targets, checker, tolerances, backend=backend, iterations=0, time_ms=0.0)
    return replace(
        res,
        feasible=False,
        reasons=tuple(why) + res.reasons,
        time_ms=(time.perf_counter() - t0) * 1e3,
        starts=0,
    )


def solve_grasp_ik(
    hand: Hand,
    contacts: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    backend: str = "pinocchio",
    *,
    obstacle: trimesh.Trimesh | None = None,
    assignment: Mapping[str, int] | None = None,
    rng: np.random.Generator | None = None,
    tolerances: IKTolerances | None = None,
    lp: Sequence[int] | None = None,
    max_assignments: int | None = 4,
    max_starts: int = 6,
    **options: Any,
) -> IKResult:
    """Solve the precision-grasp IK for four contacts; return the best assignment's result.

    The unknowns are the palm pose (free, 6 DoF) and all finger joints. A
    solution is feasible when every fingertip sphere centre is within
    ``tolerances.tip_m`` of ``P_i + r n_i``, every pad axis a_i satisfies
    ``angle(a_i, -n_i) < atan(mu)``, all joints are inside their limits, no hand
    primitive is deeper than ``tolerances.penetration_m`` inside ``obstacle``
    and no two fingers interpenetrate.

    Before any IK, each assignment passes a necessary reach test
    (:mod:`handgrasp.ik.reach`: two sphere-centre targets farther apart than
    the two fingers can ever be); targets that fail it are reported
    infeasible at once, with an ``out_of_reach`` reason first.

    Parameters
    ----------
    hand : Hand
        From :func:`handgrasp.hands.load_hand`.
    contacts : array-like, shape (4, 3)
        Contact points in the object frame [m].
    normals : array-like, shape (4, 3)
        Outward unit normals of the object at the contacts (normalised here).
    mu : float
        Coulomb friction coefficient (> 0); the cone half-angle is atan(mu).
    backend : {"pinocchio", "mink"}
        IK backend.
    obstacle : trimesh.Trimesh, optional
        Watertight object mesh in the object frame; None skips hand-object checks.
    assignment : Mapping[str, int], optional
        Finger role -> contact index. Default: try the human-like assignments
        (:func:`~handgrasp.ik.assignment.enumerate_assignments`), best fitting first,
        stopping at the first feasible one.
    rng : numpy.random.Generator, optional
        Randomness for perturbed starts; default ``np.random.default_rng(0)``
        created per call (results are reproducible).
    tolerances : IKTolerances, optional
        Feasibility tolerances; default :class:`IKTolerances()`.
    lp : pair of int, optional
        Contacts on the line L_p; puts the thumb and the middle finger there.
    max_assignments : int or None
        Assignments tried at most (None: all enumerated).
    max_starts : int
        IK starts per assignment.
    **options
        Passed to the backend (``max_iterations``).

    Returns
    -------
    IKResult
        The first feasible result, or the least bad one.

    Raises
    ------
    ShapeError, NonFiniteInputError
        For contacts or normals that are not four finite 3-vectors.
    InvalidFrictionError
        For mu not positive and finite.
    InvalidArgumentError
        For an unknown backend, a bad assignment, or a non-mesh obstacle.
    """
    results = _run(
        hand,
        contacts,
        normals,
        mu,
        backend,
        obstacle,
        assignment,
        rng,
        tolerances,
        lp,
        max_assignments,
        max_starts,
        True,
        options,
    )
    return results[0]


def solve_grasp_ik_all(
    hand: Hand,
    contacts: npt.ArrayLike,
    normals: npt.ArrayLike,
    mu: float,
    backend: str = "pinocchio",
    *,
    obstacle: trimesh.Trimesh | None = None,
    assignment: Mapping[str, int] | None = None,
    rng: np.random.Generator | None = None,
    tolerances: IKTolerances | None = None,
    lp: Sequence[int] | None = None,
    max_assignments: int | None = None,
    max_starts: int = 6,
    **options: Any,
) -> list[IKResult]:
    """Like :func:`solve_grasp_ik`, but one result per assignment tried, best first.

    Every enumerated assignment (up to ``max_assignments``) is solved; results
    are sorted feasible first, then by :meth:`IKResult.badness`.
    """
    return _run(
        hand,
        contacts,
        normals,
        mu,
        backend,
        obstacle,
        assignment,
        rng,
        tolerances,
        lp,
        max_assignments,
        max_starts,
        False,
        options,
    )
