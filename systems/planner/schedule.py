"""The contact schedule of one horizon: which foot supports, which swings, and when.

The gait model (section II-B, (19)), in the sagittal plane with two feet:

- The first step of the horizon is either the one in progress (single support, with D1
  left to go) or one that starts now from double support (lasting D1). A step from
  double support lifts off now, or, while the foot still carries the CoP, one interval
  later (`with_weight_shift`), its touch-down kept.
- After it, either the body keeps stepping (`keep_stepping`): the other foot lifts off
  at the touch-down and every later step lasts D2, feet alternating, until the
  horizon's end; so the number of steps follows from the durations and nothing requires
  the body to stop in one step. Or it stops: double support on both feet until the end.
- The "standing" schedule has no step: double support on both known feet all along.
- A "grouping" step is a first step whose landing is fixed beside the other foot, then
  standing: how a recovery ends with the feet side by side.

The time grid has a node every T from the plan's start and again from every touch-down
(a node itself), up to the horizon's end N T: the support switches exactly at a
touch-down whatever its duration (a uniform grid alone gives the cost a +-15 % sawtooth
in the duration, with false optima), and after each touch-down the CoP has a whole T to
move onto the new sole, as on the paper's grid. (Inserting touch-downs into the uniform
grid instead leaves arbitrarily short intervals after them, over which the CoP would
have to jump: the optimal cost then jumps by up to 20 % with the duration.) The cost is
weighted by interval length (dt_i / T), a quadrature of the paper's sums.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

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


def build_schedule(*, horizon_intervals: int, period_s: float,
                   first_swing_foot: Optional[int], first_in_progress: bool = False,
                   first_elapsed_s: float = 0.0, d1_s: float = 0.3, d2_s: float = 0.3,
                   keep_stepping: bool = True, fixed_landing_m: Optional[float] = None,
                   direction: int = 1) -> Schedule:
    """The schedule of one horizon.

    Args:
        horizon_intervals: N.
        period_s: T (s).
        first_swing_foot: the foot of the first step; None gives the standing schedule.
        first_in_progress: whether that foot is already swinging.
        first_elapsed_s: how long it has been swinging (s), 0 from double support.
        d1_s: time left until the first step's touch-down (s), > 0.
        d2_s: duration of every later step (s), > 0.
        keep_stepping: steps go on after the first (else: stand after it).
        fixed_landing_m: imposes the first step's landing x (a grouping step).
        direction: +1 (-1) if a last step lands ahead of (behind) the other foot.

    Returns:
        The Schedule.
    """
    N, T = horizon_intervals, period_s
    H = N * T
    steps: List[ScheduledStep] = []
    if first_swing_foot is not None:
        steps.append(ScheduledStep(first_swing_foot, -first_elapsed_s, d1_s,
                                   first_in_progress, None, fixed_landing_m))
        if keep_stepping and fixed_landing_m is None:
            foot = RIGHT if first_swing_foot == LEFT else LEFT
            last_of_foot = {first_swing_foot: 0}
            liftoff = d1_s
            while liftoff < H - _SNAP:
                steps.append(ScheduledStep(foot, liftoff, liftoff + d2_s, False,
                                           last_of_foot.get(foot)))
                last_of_foot[foot] = len(steps) - 1
                foot = RIGHT if foot == LEFT else LEFT
                liftoff += d2_s
        else:
            keep_stepping = False
    # The grid: nodes every T from the plan's start and again from every touch-down,
    # which is a node itself. After a touch-down the CoP thus has a whole T to move onto
    # the new sole (its path is continuous: c'' is), as on the paper's uniform grid;
    # only the interval *before* a touch-down may be short. A touch-down within the
    # last T of the horizon is treated as beyond it.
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
    touchdown_node = []
    for s in steps:
        if s.touchdown_s <= H - T + _SNAP:
            k = int(np.argmin(np.abs(node_times - s.touchdown_s)))
            s.touchdown_s = float(node_times[k])  # a touch-down snapped onto a node
            touchdown_node.append(k)
        else:
            touchdown_node.append(-1)
    # Later steps lift off when the one before lands (after any snapping).
    for a, b in zip(steps[:-1], steps[1:]):
        if not b.in_progress:
            b.liftoff_s = a.touchdown_s
    return Schedule(steps, node_times, swing_of_intervals(node_times, steps), touchdown_node,
                    keep_stepping=keep_stepping and len(steps) > 1,
                    direction=1 if direction >= 0 else -1)
