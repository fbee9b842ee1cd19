"""The contact schedule of one horizon: which foot supports, which swings, and when.

The gait model (section II-B, (19)), in the sagittal plane with two feet:

- The first step of the horizon is either the one in progress (single support, with D1
  left to go), one that starts now from double support (lasting D1), or one due to lift
  off later in the double support after a touch-down (a later step of the last plan,
  whose lift-off time has not come: planned as a step from the ground, its foot at
  rest until its lift-off, a node). A step from double support lifts off now, or, while
  the foot still carries the CoP, one interval later (`with_weight_shift`), its
  touch-down kept.
- After it, either the body keeps stepping (`keep_stepping`): both feet carry the CoP
  for `double_support_s` after each touch-down (the CoP is continuous, the jerks being
  piecewise constant: it needs a double support to pass from one sole to the other),
  then the other foot lifts off and swings for D2, feet alternating, until the
  horizon's end; so the number of steps follows from the durations and nothing
  requires the body to stop in one step. Or it stops: double support on both feet
  until the end.
- D1 and D2 are swing durations, lift-off to touch-down; touch-downs are at
  t_0 = D1 (time left from the plan's start) and t_j = t_{j-1} + double_support_s + D2.
  (19)'s V matrices follow: a sampling time belongs to the step whose swing holds it,
  else to the double support of the feet landed last.
- The "standing" schedule has no step: double support on both known feet all along.
- A "grouping" step is a first step whose landing is fixed beside the other foot, then
  standing: how a recovery ends with the feet side by side.

The time grid has a node every T from the plan's start and again from every touch-down
(a node itself), up to the horizon's end N T: the support switches exactly at a
touch-down whatever its duration (a uniform grid alone gives the cost a +-15 % sawtooth
in the duration, with false optima), and after each touch-down the CoP has a whole T to
move onto the new sole, as on the paper's grid. (Inserting touch-downs into the uniform
grid instead leaves arbitrarily short intervals after them, over which the CoP would
have to jump: the optimal cost then jumps by up to 20 % with the duration.) Lift-offs
within the horizon are nodes too, inserted into that grid: a stepping gait's, each
`double_support_s` after a touch-down, split the interval after it at the same place
whatever the durations, so they add no sliver that moves with them. The cost is
weighted by interval length (dt_i / T), a quadrature of the paper's sums.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

from balance_mpc.models.parameters import MpcParameters
from balance_mpc.systems.plan import LEFT, RIGHT

_SNAP = 1e-6  # touch-downs closer than this to a grid node are put on the node (s)


@dataclass
class ScheduledStep:
    """A step of the schedule, in times relative to the plan's start.

    Attributes:
        foot: LEFT or RIGHT.
        liftoff_s: lift-off time (s), <= 0 for the step in progress.
        touchdown_s: touch-down time (s), > 0.
        in_progress: whether the foot is already swinging at the plan's start.
        previous_step: index of the same foot's previous step in the schedule, or None
            when it starts from the foot's measured position.
        fixed_landing_m: a landing x imposed on the step (grouping), or None (free).
    """

    foot: int
    liftoff_s: float
    touchdown_s: float
    in_progress: bool
    previous_step: Optional[int]
    fixed_landing_m: Optional[float] = None


@dataclass
class Schedule:
    """Steps and grid of one horizon.

    Attributes:
        steps: the steps, in time order; step j's landing x is decision variable j.
        node_times_s: (n + 1,) grid from 0, relative to the plan's start (s).
        swing_of_interval: (n,) index of the step swinging on each interval, or -1.
        touchdown_node: for each step, the node index of its touch-down, or -1 when it
            lands beyond the horizon.
        keep_stepping: whether steps go on after the first.
        direction: +1 or -1, the side towards which the first step may land when the
            body stops after it (the double support's hull is then linear).
    """

    steps: List[ScheduledStep]
    node_times_s: np.ndarray
    swing_of_interval: np.ndarray
    touchdown_node: List[int] = field(default_factory=list)
    keep_stepping: bool = True
    direction: int = 1

    @property
    def dt(self) -> np.ndarray:
        return np.diff(self.node_times_s)

    @property
    def n(self) -> int:
        return self.node_times_s.size - 1

    def key(self):
        """The QP workspace this schedule uses (its shape is fixed by the padding):
        one per gait, keep stepping / stop / grouping / standing."""
        return (self.keep_stepping, bool(self.steps),
                any(s.fixed_landing_m is not None for s in self.steps))

    def latest_landing(self, foot: int, t: float) -> Optional[int]:
        """Index of `foot`'s last step landed at or before t (s), None if none."""
        idx = None
        for j, s in enumerate(self.steps):
            if s.foot == foot and s.touchdown_s <= t + 1e-12:
                idx = j
        return idx


def swing_of_intervals(node_times_s: np.ndarray, steps: List[ScheduledStep]) -> np.ndarray:
    """(n,) index of the step swinging at the mid-point of each interval of the grid,
    or -1.

    Lift-offs and touch-downs within the horizon are nodes (a touch-down within its
    last T is treated as beyond it, and the next lift-off with it), so a swing covers
    whole intervals but for the last one.
    """
    mids = 0.5 * (node_times_s[:-1] + node_times_s[1:])
    swing = -np.ones(mids.size, dtype=int)
    for j, s in enumerate(steps):
        swing[(mids > s.liftoff_s) & (mids < s.touchdown_s)] = j
    return swing


def with_weight_shift(schedule: Schedule) -> Schedule:
    """The schedule with its first step, taken from double support, lifting off at
    the first node after the plan's start instead of at the start.

    The CoP is continuous (the jerk is piecewise constant, so c'' is continuous): a
    foot that carries the CoP now cannot lift off now. The interval before the
    lift-off is then double support, in which the CoP moves onto the stance sole; the
    touch-down time, and so the step's duration counted from the plan's start, stay.
    """
    first = schedule.steps[0]
    if first.in_progress or first.liftoff_s > _SNAP:
        raise AssertionError("only a step from double support starting now waits")
    liftoff = float(schedule.node_times_s[1])
    if liftoff >= first.touchdown_s - _SNAP:
        raise AssertionError("the first interval ends at the touch-down")
    steps = [dataclasses.replace(first, liftoff_s=liftoff)] + [
        dataclasses.replace(s) for s in schedule.steps[1:]]
    return dataclasses.replace(schedule, steps=steps,
                               swing_of_interval=swing_of_intervals(
                                   schedule.node_times_s, steps),
                               touchdown_node=list(schedule.touchdown_node))


_DEFAULT_DOUBLE_SUPPORT_S = MpcParameters().double_support_s


def build_schedule(*, horizon_intervals: int, period_s: float,
                   first_swing_foot: Optional[int], first_in_progress: bool = False,
                   first_elapsed_s: float = 0.0, d1_s: float = 0.3, d2_s: float = 0.3,
                   keep_stepping: bool = True, fixed_landing_m: Optional[float] = None,
                   direction: int = 1,
                   double_support_s: float = _DEFAULT_DOUBLE_SUPPORT_S) -> Schedule:
    """The schedule of one horizon.

    Args:
        horizon_intervals: N.
        period_s: T (s).
        first_swing_foot: the foot of the first step; None gives the standing schedule.
        first_in_progress: whether that step is under way (the gait's swing foot).
        first_elapsed_s: how long ago it lifted off (s), 0 from double support; < 0
            for a step due to lift off -first_elapsed_s from now (in the double support
            after a touch-down): planned as a step from the ground, its foot at rest.
        d1_s: time left until the first step's touch-down (s), > 0.
        d2_s: D2, the swing duration of every later step, lift-off to touch-down (s),
            > 0.
        keep_stepping: steps go on after the first (else: stand after it).
        fixed_landing_m: imposes the first step's landing x (a grouping step).
        direction: +1 (-1) if a last step lands ahead of (behind) the other foot.
        double_support_s: how long both feet carry the CoP after each touch-down
            before the next foot lifts off when the body keeps stepping (s), > 0
            (`MpcParameters.double_support_s`).

    Returns:
        The Schedule.
    """
    N, T = horizon_intervals, period_s
    H = N * T
    if not (np.isfinite(double_support_s) and double_support_s > 0):
        raise ValueError(f"build_schedule: double_support_s = {double_support_s} s must "
                         f"be a finite number > 0")
    steps: List[ScheduledStep] = []
    if first_swing_foot is not None:
        waiting = first_in_progress and first_elapsed_s < -_SNAP
        liftoff = -first_elapsed_s if first_in_progress else 0.0
        steps.append(ScheduledStep(first_swing_foot, liftoff, d1_s,
                                   first_in_progress and not waiting, None,
                                   fixed_landing_m))
        if keep_stepping and fixed_landing_m is None:
            if not (np.isfinite(d2_s) and d2_s > 0):
                raise ValueError(f"build_schedule: d2_s = {d2_s} s must be a finite "
                                 f"number > 0")
            foot = RIGHT if first_swing_foot == LEFT else LEFT
            last_of_foot = {first_swing_foot: 0}
            touchdown = d1_s
            while touchdown + double_support_s < H - _SNAP:
                steps.append(ScheduledStep(foot, touchdown + double_support_s,
                                           touchdown + double_support_s + d2_s, False,
                                           last_of_foot.get(foot)))
                last_of_foot[foot] = len(steps) - 1
                foot = RIGHT if foot == LEFT else LEFT
                touchdown += double_support_s + d2_s
        else:
            keep_stepping = False
    # The grid: nodes every T from the plan's start and again from every touch-down,
    # which is a node itself, so that the grid after a touch-down does not move with
    # its time; only the interval *before* a touch-down may be short. A touch-down
    # within the last T of the horizon is treated as beyond it. Lift-offs are nodes
    # too, inserted into that grid (below).
    landing = [s.touchdown_s for s in steps if s.touchdown_s <= H - T + _SNAP]
    times = [0.0]
    for end in landing + [H]:
        start = times[-1]
        k = 1
        while start + k * T < end - _SNAP:
            times.append(start + k * T)
            k += 1
        if end - times[-1] > _SNAP:
            times.append(end)
    node_times = np.array(times)
    for s in steps:
        if s.touchdown_s <= H - T + _SNAP:
            k = int(np.argmin(np.abs(node_times - s.touchdown_s)))
            s.touchdown_s = float(node_times[k])  # a touch-down snapped onto a node
    # Later steps lift off double_support_s after the one before lands (after any
    # snapping). A lift-off within the horizon is a node, so that the support switches
    # exactly there (one after a touch-down treated as beyond the horizon is beyond
    # it too).
    for a, b in zip(steps[:-1], steps[1:]):
        b.liftoff_s = a.touchdown_s + double_support_s
    for j, s in enumerate(steps):
        beyond = j > 0 and steps[j - 1].touchdown_s > H - T + _SNAP
        if s.in_progress or beyond or not (_SNAP < s.liftoff_s < H - _SNAP):
            continue
        k = int(np.argmin(np.abs(node_times - s.liftoff_s)))
        if abs(node_times[k] - s.liftoff_s) <= _SNAP:
            s.liftoff_s = float(node_times[k])
        else:
            node_times = np.insert(node_times, np.searchsorted(node_times, s.liftoff_s),
                                   s.liftoff_s)
    touchdown_node = [int(np.argmin(np.abs(node_times - s.touchdown_s)))
                      if s.touchdown_s <= H - T + _SNAP else -1 for s in steps]
    return Schedule(steps, node_times, swing_of_intervals(node_times, steps), touchdown_node,
                    keep_stepping=keep_stepping and len(steps) > 1,
                    direction=1 if direction >= 0 else -1)
