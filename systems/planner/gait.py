"""The gait: which foot swings, since when and until when, and how a tick moves it on.

Contract: a `GaitState` is the planner's memory between ticks (plain data, kept in the
LeafSystem's abstract state). Each tick, `advance_gait` lands a swing whose touch-down
time has come (the next step, if the last plan kept stepping, lifting off
`MpcParameters.double_support_s` after that touch-down), `read_contacts` lets the
feet_state's in_contact flags override the gait (a foot held in the air is not
support), `schedule_for` turns the gait and a pair of
durations into the horizon's `Schedule`, and `commit` is the gait after executing the
chosen candidate. `choose_swing_foot` picks the foot of a step from double support.
All are functions of their arguments; nothing here solves a QP. Times in s, x in m.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from balance_mpc.models.parameters import MpcParameters
from balance_mpc.systems.planner.duration_search import DurationSearch
from balance_mpc.systems.planner.schedule import Schedule, build_schedule
from balance_mpc.systems.plan import LEFT, RIGHT
from balance_mpc.systems.planner.candidates import Candidate
from balance_mpc.systems.planner.supports import LANDING_FREEZE_S

DOUBLE_SUPPORT = -1


@dataclass
class GaitState:
    """The planner's memory of the gait (kept in the LeafSystem's abstract state).

    Attributes:
        swing_foot: LEFT, RIGHT, or DOUBLE_SUPPORT (-1).
        liftoff_time_s: when the swing in progress began, or, for a step that follows
            a touch-down, when it is due to begin (s): until then its foot is on the
            ground and it is planned as a step from the ground.
        touchdown_time_s: when it is planned to land (s).
        target_m: where it is planned to land (m).
        next_swing_foot: the foot that steps first from double support with the feet
            together.
        durations_s: the last optimal (D1, D2) (s), the warm start of the duration
            search, both swing durations: D1 this step's from its lift-off
            (`liftoff_time_s`) to its touch-down, D2 a later step's, from its lift-off
            `MpcParameters.double_support_s` after the previous touch-down to its own.
        keep_stepping: whether the other foot lifts off after this swing lands.
        next_target_m: where that next step is planned to land (m).
        next_liftoff_delay_s: how long after this touch-down it lifts off (s): the
            last plan's double support.
        grouping: whether the swing in progress is the final grouping step.
        search: the duration search of the swing in progress (None: none yet).
    """

    swing_foot: int = DOUBLE_SUPPORT
    liftoff_time_s: float = 0.0
    touchdown_time_s: float = 0.0
    target_m: float = 0.0
    next_swing_foot: int = RIGHT
    durations_s: Tuple[float, float] = (0.3, 0.3)
    keep_stepping: bool = False
    next_target_m: float = 0.0
    next_liftoff_delay_s: float = 0.0
    grouping: bool = False
    search: Optional[DurationSearch] = None


def schedule_for(mpc: MpcParameters, gait: GaitState, t: float, d1: float, d2: float,
                 first_foot: Optional[int], keep_stepping: bool = True,
                 fixed_landing_m: Optional[float] = None,
                 direction: int = 1) -> Schedule:
    """The schedule for remaining first-step time d1 (to its touch-down) and later
    swing durations d2 (s); `first_foot=None` is the standing schedule. A step of the
    gait whose lift-off time is still to come is planned from the ground, lifting off
    then."""
    in_progress = gait.swing_foot != DOUBLE_SUPPORT
    return build_schedule(
        horizon_intervals=mpc.horizon_intervals, period_s=mpc.period_s,
        first_swing_foot=first_foot, first_in_progress=in_progress,
        first_elapsed_s=(t - gait.liftoff_time_s) if in_progress else 0.0,
        d1_s=d1, d2_s=d2, keep_stepping=keep_stepping,
        fixed_landing_m=fixed_landing_m, direction=direction,
        double_support_s=mpc.double_support_s)


def advance_gait(gait: GaitState, t: float) -> GaitState:
    """The gait at time t: a swing whose touch-down time has come has landed, and
    the next step, if the last plan kept stepping, is under way: its foot lifts off
    `next_liftoff_delay_s` after that touch-down and swings D2."""
    while gait.swing_foot != DOUBLE_SUPPORT and t >= gait.touchdown_time_s - 1e-9:
        if gait.keep_stepping:
            d2 = gait.durations_s[1]
            liftoff = gait.touchdown_time_s + gait.next_liftoff_delay_s
            gait = dataclasses.replace(
                gait, swing_foot=1 - gait.swing_foot, liftoff_time_s=liftoff,
                touchdown_time_s=liftoff + d2,
                target_m=gait.next_target_m, durations_s=(d2, d2),
                keep_stepping=False, grouping=False, search=None)
        else:
            gait = dataclasses.replace(gait, swing_foot=DOUBLE_SUPPORT,
                                       next_swing_foot=1 - gait.swing_foot,
                                       grouping=False, keep_stepping=False,
                                       search=None)
    return gait


def read_contacts(gait: GaitState, t: float, feet: np.ndarray,
                  step_duration_s: float) -> GaitState:
    """The gait with the feet_state's in_contact flags read: a foot flagged in the
    air (in_contact < 0.5) is not support.

    A foot the gait has on the ground but the flags have in the air while the
    other foot is on the ground (a foot the user's controller holds up) becomes
    the swing in progress, lifted off now unless it was already swinging: the
    plan carries the CoP on the other foot and has this one land (when and where
    is optimised as for any swing; its start is the measured [x, x', x'']). A foot
    that has just landed by the gait's clock (within `LANDING_FREEZE_S` of its
    touch-down) and is still flagged in the air is landing, as planned. Flags that
    agree with the gait change nothing; a foot flagged on the ground that the gait
    has in the air follows the gait (it lands at its planned time), and with both
    feet flagged in the air (a flight phase, outside the model) the flags are not
    used.

    Args:
        gait: the gait at time t (advanced).
        t: time (s).
        feet: (2, 4) [x, x', x'', in_contact] of LEFT and RIGHT.
        step_duration_s: the planned duration of a foot found in the air (s).

    Returns:
        The gait to plan with.
    """
    airborne = [bool(feet[k, 3] < 0.5) for k in (LEFT, RIGHT)]
    if airborne[LEFT] == airborne[RIGHT]:
        return gait
    foot = LEFT if airborne[LEFT] else RIGHT
    if gait.swing_foot == foot:
        return gait
    landed_last = gait.swing_foot == DOUBLE_SUPPORT and foot != gait.next_swing_foot \
        and gait.touchdown_time_s > gait.liftoff_time_s  # a swing has landed
    if landed_last and 0.0 <= t - gait.touchdown_time_s < LANDING_FREEZE_S:
        return gait  # the foot that landed last, at its touch-down
    d = step_duration_s
    return dataclasses.replace(
        gait, swing_foot=foot, liftoff_time_s=t, touchdown_time_s=t + d,
        target_m=float(feet[foot, 0]), durations_s=(d, gait.durations_s[1]),
        keep_stepping=False, next_target_m=0.0, grouping=False, search=None)


def choose_swing_foot(feet_x: np.ndarray, com: np.ndarray, gait: GaitState,
                      step_threshold_m: float) -> int:
    """From double support: the trailing foot (against the CoM motion), or the
    gait's next foot when the feet are together."""
    if abs(feet_x[0] - feet_x[1]) < max(step_threshold_m, 1e-3):
        return gait.next_swing_foot
    direction = com[1] if abs(com[1]) > 1e-3 else (com[0] - feet_x.mean())
    rear = LEFT if feet_x[0] < feet_x[1] else RIGHT
    return rear if direction >= 0 else 1 - rear


def commit(gait: GaitState, t: float, chosen: Candidate) -> GaitState:
    """The gait to keep after executing `chosen` from time t."""
    steps = chosen.schedule.steps
    if not steps:
        return gait
    first = steps[0]
    in_swing = gait.swing_foot != DOUBLE_SUPPORT
    liftoff = gait.liftoff_time_s if in_swing else t
    total1 = t + first.touchdown_s - liftoff
    keep = chosen.schedule.keep_stepping and len(steps) > 1
    return dataclasses.replace(
        gait, swing_foot=first.foot, liftoff_time_s=liftoff,
        touchdown_time_s=t + first.touchdown_s, target_m=chosen.landing_m(0),
        # A plan that stops has no D2 of its own: keep the last one as the guess.
        durations_s=(total1, chosen.d2 if keep and chosen.d2 > 0
                     else gait.durations_s[1]),
        keep_stepping=keep, next_target_m=chosen.landing_m(1) if keep else 0.0,
        next_liftoff_delay_s=steps[1].liftoff_s - first.touchdown_s if keep else 0.0,
        grouping=first.fixed_landing_m is not None, search=chosen.search)
