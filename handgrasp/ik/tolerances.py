"""Named tolerances of the precision-grasp IK feasibility test."""

from __future__ import annotations

import math
from dataclasses import dataclass

from handgrasp.exceptions import InvalidArgumentError

__all__ = ["IKTolerances"]


@dataclass(frozen=True)
class IKTolerances:
    """Tolerances that decide whether an IK solution is a feasible grasp.

    A solution is feasible when all of these hold:

    - every fingertip sphere centre is within ``tip_m`` of its target
      ``P + r n`` (P the contact, n the outward unit normal, r the tip radius);
    - every pad axis is inside the friction cone, i.e. ``angle(pad, -n) <
      atan(mu) - pad_margin_rad``;
    - every joint is inside its limits, up to ``joint_limit_rad``;
    - no hand collision primitive is deeper than ``penetration_m`` inside the
      object (signed distance > ``-penetration_m``);
    - no two fingers are closer than ``finger_clearance_m`` (a negative value
      allows that much interpenetration).

    Attributes
    ----------
    tip_m : float
        Sphere-centre position tolerance [m]. Default 1 mm.
    penetration_m : float
        Allowed hand-object penetration depth [m]. Default 1 mm.
    finger_clearance_m : float
        Smallest allowed distance between primitives of different fingers [m].
        Default 0 (touching is allowed, interpenetration is not).
    joint_limit_rad : float
        Allowed excursion beyond a joint limit [rad]. Default 1e-6.
    pad_margin_rad : float
        The pad axis must be this far inside the friction cone [rad]. Default 0.
    """

    tip_m: float = 1e-3
    penetration_m: float = 1e-3
    finger_clearance_m: float = 0.0
    joint_limit_rad: float = 1e-6
    pad_margin_rad: float = 0.0

    def __post_init__(self) -> None:
        for name in ("tip_m", "penetration_m", "joint_limit_rad", "pad_margin_rad"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
                raise InvalidArgumentError(name, value, "must be a finite number >= 0")
        if not math.isfinite(self.finger_clearance_m):
            raise InvalidArgumentError(
                "finger_clearance_m", self.finger_clearance_m, "must be finite"
            )
