"""Finger assignments: which finger of the hand goes to which contact.

A human precision grasp puts the thumb against the other fingers. The paper
(§II-C) suggests, for an anthropomorphic hand, the thumb and the middle finger
on the line L_p of the pair that satisfies condition C1 (the two contacts whose
connecting line lies inside both friction cones). This module enumerates the
assignments of that kind and orders them by a geometric score; the IK decides
which of them the hand can actually reach.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

import numpy as np

from handgrasp.exceptions import InvalidArgumentError
from handgrasp.hands import FINGER_ROLES

__all__ = ["enumerate_assignments", "opposition_score", "validate_assignment"]


def opposition_score(normals: np.ndarray, thumb: int) -> float:
    """How well the contact ``thumb`` opposes the other three, in [-1, 1].

    The mean of ``-n_thumb . n_k`` over the other contacts k (outward unit
    normals): 1 when every other normal points exactly against the thumb's.
    """
    others = [k for k in range(len(normals)) if k != thumb]
    return float(-np.mean(normals[others] @ normals[thumb]))


def _antipodal_score(points: np.ndarray, normals: np.ndarray, i: int, j: int) -> float:
    """Sum of cosines between the line P_i -> P_j and the inward normals (max 2)."""
    line = points[j] - points[i]
    length = np.linalg.norm(line)
    if length < 1e-12:
        return -2.0
    line = line / length
    return float(-normals[i] @ line + normals[j] @ line)


def enumerate_assignments(
    points: np.ndarray,
    normals: np.ndarray,
    *,
    lp: Sequence[int] | None = None,
    human_like: bool = True,
) -> list[dict[str, int]]:
    """Finger assignments ``role -> contact index``, most plausible first.

    Parameters
    ----------
    points : np.ndarray, shape (4, 3)
        Contact points [m].
    normals : np.ndarray, shape (4, 3)
        Outward unit normals.
    lp : pair of int, optional
        Contacts on the line L_p (the C1 pair of Proposition 1). When given,
        the thumb and the middle finger go on these two contacts (either way).
    human_like : bool
        Keep only assignments where the thumb opposes the other fingers
        (:func:`opposition_score` > 0), unless none does.

    Returns
    -------
    list of dict
        Each dict maps every role in :data:`~handgrasp.hands.FINGER_ROLES`
        to a distinct contact index. Ordered by opposition of the thumb plus
        antipodality of the thumb-middle pair.

    Raises
    ------
    InvalidArgumentError
        If ``lp`` is not two distinct indices in 0..3.
    """
    scored: list[tuple[float, dict[str, int]]] = []
    pairs: list[tuple[int, int]]
    if lp is not None:
        lp_t = tuple(int(v) for v in lp)
        if len(lp_t) != 2 or lp_t[0] == lp_t[1] or not all(0 <= v < 4 for v in lp_t):
            raise InvalidArgumentError("lp", lp, "must be two distinct contact indices in 0..3")
        pairs = [(lp_t[0], lp_t[1]), (lp_t[1], lp_t[0])]
    else:
        pairs = [(t, m) for t in range(4) for m in range(4) if t != m]
    for thumb, middle in pairs:
        rest = [k for k in range(4) if k not in (thumb, middle)]
        score = opposition_score(normals, thumb) + 0.5 * _antipodal_score(
            points, normals, thumb, middle
        )
        for index, ring in itertools.permutations(rest):
            a = {"thumb": thumb, "index": index, "middle": middle, "ring": ring}
            scored.append((score, a))
    if human_like and lp is None:
        kept = [s for s in scored if opposition_score(normals, s[1]["thumb"]) > 0.0]
        scored = kept or scored
    scored.sort(key=lambda s: -s[0])
    return [a for _, a in scored]


def validate_assignment(assignment: Mapping[str, int]) -> dict[str, int]:
    """Check that ``assignment`` maps each finger role to a distinct contact 0..3.

    Raises
    ------
    InvalidArgumentError
        With the offending mapping and what would be valid.
    """
    try:
        out = {str(k): int(v) for k, v in dict(assignment).items()}
    except (TypeError, ValueError) as exc:
        raise InvalidArgumentError(
            "assignment", assignment, "must map finger roles to contact indices"
        ) from exc
    if sorted(out) != sorted(FINGER_ROLES) or sorted(out.values()) != [0, 1, 2, 3]:
        raise InvalidArgumentError(
            "assignment",
            assignment,
            f"must map each of {list(FINGER_ROLES)} to a distinct contact index 0..3",
        )
    return out
