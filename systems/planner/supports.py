"""Which feet carry the CoP on each interval of a schedule, and when a lift-off waits.

Shared by every form of the QP (the condensed one in production, the sparse one as its
test oracle): the supports follow from the `Schedule` alone (its steps, touch-downs and
grid), whatever gait made it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from balance_mpc.models.lip_flywheel import cop_coefficients
from balance_mpc.models.parameters import BodyParameters
from balance_mpc.systems.planner.schedule import Schedule

UNLOADED_TOLERANCE_M = 5e-4
"""A foot lifts off from double support only when the CoP (8) lies in the other sole
within this (m); else it waits an interval, in which the CoP moves there."""
LANDING_FREEZE_S = 0.02
"""A swing with less time left than this (s) is landing: its target and touch-down time
are frozen, so that no re-plan races the swing-foot interpolator at touch-down."""


@dataclass
class MeasuredState:
    """What the planner knows at the plan's start.

    Attributes:
        com: [c, c', c''] (m, m/s, m/s^2).
        trunk: [theta, theta', theta''] (rad, rad/s, rad/s^2).
        feet: (2, 3) [x, x', x''] of the LEFT and RIGHT ankles (m, m/s, m/s^2).
        swing_target_m: the landing x planned last tick for the foot in swing, if any;
            the landing of a swing about to land, and the side of travel of a
            stepping gait (`support_direction`).
    """

    com: np.ndarray
    trunk: np.ndarray
    feet: np.ndarray
    swing_target_m: Optional[float] = None


def stance_foot_of(swing_foot: int) -> int:
    """The stance foot while `swing_foot` swings."""
    return 1 - swing_foot


def first_liftoff_waits(body: BodyParameters, state: MeasuredState,
                        schedule: Schedule) -> bool:
    """Whether the schedule's first step, taken from double support now, must wait
    one interval before lifting off: the CoP now (8), which the state fixes, lies
    outside the stance sole by more than `UNLOADED_TOLERANCE_M`, so the foot to
    lift still carries it. (A step that lands within the first interval cannot
    wait: it lifts off now.)"""
    if not schedule.steps:
        return False
    first = schedule.steps[0]
    if first.in_progress or first.liftoff_s > 1e-9 or schedule.n < 2 \
            or schedule.node_times_s[1] >= first.touchdown_s - 1e-6:
        return False
    kc, kt = cop_coefficients(body)
    z0 = float(state.com[0] - kc * state.com[2] - kt * state.trunk[2])
    stance_x = float(state.feet[stance_foot_of(first.foot), 0])
    outside = max(stance_x + body.heel_from_ankle_m - z0,
                  z0 - stance_x - body.toe_from_ankle_m)
    return outside > UNLOADED_TOLERANCE_M


def support_direction(schedule: Schedule, state: MeasuredState) -> int:
    """+1 (-1) when, in the schedule's double supports after a step, the foot that
    landed last is in front of (behind) the other: the order that makes the hull of
    both soles linear in the landings.

    A schedule that stops after its first step has one such double support, on the
    side `Schedule.direction` says. A schedule that keeps stepping has one after every
    touch-down (`MpcParameters.double_support_s`), all on the side of travel: in a
    swing, the side of its landing planned last tick (`swing_target_m`) from the
    stance foot; else (or when that landing is beside it) the side of the CoM's
    velocity, or of the CoM from the feet's middle when it is still (the rule by
    which the trailing foot steps first from double support).
    """
    if not schedule.keep_stepping or not schedule.steps:
        return schedule.direction
    feet_x = np.asarray(state.feet, float)[:, 0]
    first = schedule.steps[0]
    if state.swing_target_m is not None:
        ahead = float(state.swing_target_m) - feet_x[stance_foot_of(first.foot)]
        if abs(ahead) > 1e-3:
            return 1 if ahead > 0 else -1
    com = np.asarray(state.com, float)
    motion = com[1] if abs(com[1]) > 1e-3 else com[0] - feet_x.mean()
    return 1 if motion >= 0 else -1


def supports(schedule: Schedule, state: MeasuredState, layout):
    """The feet carrying the CoP on each interval, as (column or -1, constant) of
    their ground x (a landed step's variable, or a foot's measured x).

    Args:
        schedule: the contact schedule.
        state: the measured state (the feet's x).
        layout: where step j's landing x sits in the QP's variables (`layout.foot(j)`).

    Returns:
        cols, consts: (n, 2) arrays: slot 0 and 1 are the two feet in double
            support (LEFT, RIGHT), or the stance foot in slot 0 in single support.
        single: (n,) whether the interval is in single support.
        rear, front: (n,) slot (0 or 1) of the support's rear and front foot.
    """
    times = schedule.node_times_s
    n = times.size - 1
    mid = 0.5 * (times[:-1] + times[1:])
    steps = schedule.steps
    touch = np.array([s.touchdown_s for s in steps])
    foot_of = np.array([s.foot for s in steps], dtype=int)
    # landed[f][i]: the index of foot f's last step landed at or before mid[i], -1.
    landed = np.full((2, n), -1)
    for f in (0, 1):
        idx = np.flatnonzero(foot_of == f)
        if idx.size:
            k = np.searchsorted(touch[idx], mid + 1e-12, side="right")
            landed[f] = np.where(k > 0, idx[np.maximum(k - 1, 0)], -1)
    col = np.where(landed >= 0, layout.foot(np.maximum(landed, 0)), -1)
    const = np.where(landed >= 0, 0.0, np.asarray(state.feet, float)[:, 0:1])
    swing = np.asarray(schedule.swing_of_interval)
    single = swing >= 0
    stance = np.where(single, stance_foot_of(foot_of[np.maximum(swing, 0)])
                      if steps else 0, 0)
    ii = np.arange(n)
    cols = np.stack([np.where(single, col[stance, ii], col[0]), col[1]], axis=1)
    consts = np.stack([np.where(single, const[stance, ii], const[0]), const[1]],
                      axis=1)
    # Double support: on known feet, the rear is the one behind (the left on a tie);
    # after a step, the side of the foot landed last is known (`support_direction`),
    # which keeps the hull of both soles linear.
    known = (landed[0] < 0) & (landed[1] < 0)
    last = (landed[1] > landed[0]).astype(int)   # slot of the foot landed last
    after_step = last if support_direction(schedule, state) > 0 else 1 - last
    behind_first = (const[0] <= const[1]).astype(int)  # front slot on known feet
    front = np.where(single, 0, np.where(known, behind_first, after_step))
    rear = np.where(single, 0, 1 - front)
    return cols, consts, single, rear, front
