"""A cheap necessary reach test, run before any IK.

For a serial finger, the distance between two consecutive joint origins is
fixed whatever the joint angles (the child joint's origin is rigidly attached
to the parent joint's frame, whose origin lies on the parent's axis), and so
is the distance from the last joint to the tip frame. By the triangle
inequality the fingertip sphere centre of finger ``i`` therefore always lies
in the ball ``B(b_i, L_i)``, with ``b_i`` the origin of the finger's first
joint (fixed in the palm) and ``L_i`` the sum of those segment lengths. For two
fingers ``i, j`` on the same palm, in any configuration,

    |c_i - c_j| <= |b_i - b_j| + L_i + L_j =: span_ij.

A feasible solution puts each sphere centre within ``tip_m`` of its target
``t = P + r n``, so a feasible grasp satisfies, for every pair of fingers,

    |t_i - t_j| <= span_ij + 2 tip_m.

A grasp that violates this for some pair is unreachable whatever the palm
pose, the joint angles, the friction or the object: the test never rejects a
reachable grasp (it is necessary, not sufficient), and it ignores joint
limits, so it is loose (for the Allegro ``span`` is 0.27 to 0.37 m, while the
largest distances seen over 2000 random in-limit configurations are 0.20 to
0.30 m). It exists to turn hopeless targets (objects far larger than the
hand, wrong units) into an immediate verdict instead of every start running
to its iteration limit.

No cheap necessary test on the pad directions is used: flexion alone turns a
finger pad through more than 180 deg about its flexion axis, so the relative
pad directions of two fingers are not restricted in a way a pairwise test
could use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handgrasp.hands import Hand

__all__ = ["ReachBound", "reach_violations"]


@dataclass(frozen=True)
class ReachBound:
    """Upper bounds of the distances between fingertip sphere centres of a hand.

    Attributes
    ----------
    roles : tuple of str
        Finger roles, in the order of ``hand.fingers``.
    bases : np.ndarray, shape (4, 3)
        Origins of the first joint of each finger in the palm frame [m].
    lengths : np.ndarray, shape (4,)
        Sum of the fixed segment lengths from that origin to the tip frame [m].
    span : np.ndarray, shape (4, 4)
        ``span[i, j] = |b_i - b_j| + L_i + L_j`` [m] (0 on the diagonal).
    """

    roles: tuple[str, ...]
    bases: np.ndarray
    lengths: np.ndarray
    span: np.ndarray

    @staticmethod
    def for_hand(hand: Hand) -> ReachBound:
        """The bound of ``hand`` (computed once per hand from its Pinocchio model)."""

        def build() -> ReachBound:
            from handgrasp.ik.pinocchio_backend import PinocchioHandModel

            return ReachBound.from_model(PinocchioHandModel.for_hand(hand))

        return hand.cached("reach-bound", build)

    @staticmethod
    def from_model(pm: object) -> ReachBound:
        """Bound from a :class:`~handgrasp.ik.pinocchio_backend.PinocchioHandModel`.

        The chain is walked from each tip frame up to the joint attached to
        the palm (the free flyer, joint 1), accumulating the translation norms
        of the joint placements and of the tip frame's placement.
        """
        model = pm.model  # type: ignore[attr-defined]
        bases = []
        lengths = []
        for fid in pm.tip_frames:  # type: ignore[attr-defined]
            frame = model.frames[fid]
            joint = int(frame.parentJoint)
            if joint <= 1:  # the tip frame hangs from the palm itself
                bases.append(np.array(frame.placement.translation, dtype=float))
                lengths.append(0.0)
                continue
            length = float(np.linalg.norm(frame.placement.translation))
            while int(model.parents[joint]) > 1:
                length += float(np.linalg.norm(model.jointPlacements[joint].translation))
                joint = int(model.parents[joint])
            base = np.array(model.jointPlacements[joint].translation, dtype=float)
            bases.append(base)
            lengths.append(length)
        b = np.array(bases)
        lens = np.array(lengths)
        span = np.linalg.norm(b[:, None] - b[None], axis=2) + lens[:, None] + lens[None, :]
        np.fill_diagonal(span, 0.0)
        for arr in (b, lens, span):
            arr.flags.writeable = False
        return ReachBound(tuple(pm.roles), b, lens, span)  # type: ignore[attr-defined]


def reach_violations(bound: ReachBound, centres: np.ndarray, tip_m: float) -> list[str]:
    """Finger pairs whose sphere-centre targets are farther apart than the hand spans.

    Parameters
    ----------
    bound : ReachBound
    centres : np.ndarray, shape (4, 3)
        Sphere-centre targets ``P + r n`` in the order of ``bound.roles`` [m].
    tip_m : float
        Tip tolerance [m]; each centre may miss its target by that much.

    Returns
    -------
    list of str
        ``"out_of_reach: thumb/index 400 mm > 372 mm span"`` per violating pair;
        empty when the test passes (which does not mean the grasp is reachable).
    """
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    limit = bound.span + 2.0 * tip_m
    out = []
    n = len(bound.roles)
    for i in range(n):
        for j in range(i + 1, n):
            if d[i, j] > limit[i, j]:
                out.append(
                    f"out_of_reach: {bound.roles[i]}/{bound.roles[j]} {d[i, j] * 1e3:.0f} mm"
                    f" > {bound.span[i, j] * 1e3:.0f} mm span"
                )
    return out
