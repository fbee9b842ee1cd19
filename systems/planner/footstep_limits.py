"""The footstep constraints in x and y, as linear rows on a landing position.

Frame W: x forward, y left (m); a foot is placed by its ankle (`support_polygon`).
The stepping foot lands at f = (f_x, f_y); c is the CoM's horizontal position at the
touch-down and g the other foot's ankle, each a constant or itself linear in the QP's
variables. Rows are A_f f + A_c c + A_g g <= b:

- Leg reach, (15) in the plane: |f - (c + s o e_y)| <= l_max, the distance from the
  stepping leg's hip (s = +1 left, -1 right; o the hips' half distance) to its ankle,
  replaced by the regular polygon of `reach_polygon_sides` sides inscribed in that
  circle with a vertex on +x: inside the circle (never a longer reach), and exactly
  l_max straight ahead, behind and (with a multiple of 4 sides) to either side, so a
  purely sagittal step has the sagittal reach (15). Each edge k is the row
  n_k . (f - c - s o e_y) <= l_max cos(pi / N), n_k at the angle (2k + 1) pi / N.
- No cross-over, with legs that do not collide: s (f_y - g_y) >= d_min, one row: the
  left foot stays at least d_min to the left of the right one. |f_y - g_y| >= d_min
  alone is not convex; keeping each foot on its side makes it linear. A swing whose
  path is a straight line in the plane between two placements that keep the row
  keeps it all the way (the row is convex).

How a push towards the stance foot is answered: docs/planner_3d.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from balance_mpc.models.errors import finite_number, require
from balance_mpc.models.parameters import BodyParameters

SIDES = {"left": 1.0, "right": -1.0}
"""The sign s of each foot's side in y."""

LEG_CLEARANCE_M = 0.02
"""Gap left between the two soles' inner edges by `FootstepLimits.of` (m): the shanks'
collision capsules (radius 0.05 m in the URDF) clear each other once the ankles are
0.1 m apart, about one foot width (0.0968 m)."""


@dataclass(frozen=True)
class FootstepLimits:
    """The footstep constraints' parameters (m).

    Attributes:
        reach_m: l_max, the largest horizontal distance hip -> ankle (m), > 0.
        hip_offset_m: lateral distance from the CoM to each hip joint, half the hip
            width (m), >= 0. 0 measures the reach from the CoM, as (15) does.
        min_lateral_distance_m: d_min, the least lateral distance between the ankles,
            left minus right (m), >= 0 (0: feet on one line allowed, the sagittal
            model's feet).
        reach_polygon_sides: N, the sides of the reach polygon, a multiple of 4, >= 4.
    """

    reach_m: float
    hip_offset_m: float
    min_lateral_distance_m: float
    reach_polygon_sides: int = 8

    def __post_init__(self):
        require(finite_number(self.reach_m) and self.reach_m > 0,
                "FootstepLimits.reach_m", self.reach_m, "a finite number > 0")
        require(finite_number(self.hip_offset_m) and self.hip_offset_m >= 0,
                "FootstepLimits.hip_offset_m", self.hip_offset_m, "a finite number >= 0")
        require(finite_number(self.min_lateral_distance_m)
                and 0 <= self.min_lateral_distance_m < self.reach_m,
                "FootstepLimits.min_lateral_distance_m", self.min_lateral_distance_m,
                f"a finite number in [0, reach_m = {self.reach_m})")
        n = self.reach_polygon_sides
        require(isinstance(n, int) and not isinstance(n, bool) and n >= 4 and n % 4 == 0,
                "FootstepLimits.reach_polygon_sides", n, "an integer multiple of 4, >= 4")

    @staticmethod
    def of(body: BodyParameters, reach_polygon_sides: int = 8) -> "FootstepLimits":
        """The limits of `body`: its l_max, half its hip width, and d_min = its foot
        width + `LEG_CLEARANCE_M`."""
        return FootstepLimits(body.leg_reach_max_m, body.hip_width_m / 2,
                              body.foot_width_m + LEG_CLEARANCE_M, reach_polygon_sides)


def _sign(side: str) -> float:
    require(side in SIDES, "side", side, f"one of {tuple(SIDES)}")
    return SIDES[side]


def reach_rows(limits: FootstepLimits, side: str):
    """The reach polygon of the `side` foot: A_f f + A_c c <= b.

    Returns:
        A_f (N, 2), A_c (N, 2), b (N,).
    """
    s, n = _sign(side), limits.reach_polygon_sides
    ang = (2 * np.arange(n) + 1) * math.pi / n
    N = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    b = limits.reach_m * math.cos(math.pi / n) + s * limits.hip_offset_m * N[:, 1]
    return N, -N, b


def lateral_rows(limits: FootstepLimits, side: str):
    """No cross-over and the legs' clearance for the `side` foot landing at f beside
    the other foot g: s (f_y - g_y) >= d_min as A_f f + A_g g <= b.

    Returns:
        A_f (1, 2), A_g (1, 2), b (1,).
    """
    s = _sign(side)
    return (np.array([[0.0, -s]]), np.array([[0.0, s]]),
            np.array([-limits.min_lateral_distance_m]))


def footstep_rows(limits: FootstepLimits, side: str) -> Tuple[np.ndarray, np.ndarray]:
    """Every footstep row of the `side` foot on x = [f; c; g] (6,): A x <= b."""
    Rf, Rc, rb = reach_rows(limits, side)
    Lf, Lg, lb = lateral_rows(limits, side)
    A = np.vstack([np.hstack([Rf, Rc, np.zeros_like(Rf)]),
                   np.hstack([Lf, np.zeros_like(Lf), Lg])])
    return A, np.concatenate([rb, lb])
