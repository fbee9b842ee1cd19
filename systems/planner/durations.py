"""The step durations: their bounds, and the one duration search over them.

Contract: `duration_bounds` gives the bounds on (D1 left, D2) at a tick (s).
`DurationSearcher.iterate_durations` drives one `DurationSearch` (a coarse scan then
Brent's method on each duration in turn, `duration_search`) as far as the tick's
budget of QP solves goes (`ScheduleSolves`, `MpcParameters.max_qps_per_tick`), each
point it asks for one schedule's QP at the tick's state, and returns the best
candidate evaluated with the search to carry to the next tick. With no budget (None,
or outside a tick) the search ends in one call: the converged search, which
`step_timing_reference` checks against Ipopt (durations to 0.01 s, cost to 1e-3).
With a budget it asks for the same points over several ticks on a state that holds
still, and ends at the same answer. A search's points are in terms of the first
step's total duration from lift-off, so that they stay put while the step runs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional, Protocol, Tuple

import numpy as np

from balance_mpc.models.parameters import MpcParameters
from balance_mpc.systems.planner.duration_search import DurationSearch, ResumableSearch
from balance_mpc.systems.planner.candidates import Candidate, ScheduleSolves
from balance_mpc.systems.planner.gait import DOUBLE_SUPPORT, GaitState, schedule_for
from balance_mpc.systems.planner.supports import LANDING_FREEZE_S, MeasuredState

INFEASIBLE_COST = 1e9  # the search's value of a schedule that has no solution


def duration_bounds(mpc: MpcParameters, gait: GaitState, t: float
                    ) -> Tuple[Tuple[float, float], Tuple[float, float]]:
    """Bounds on (time left in the first step, later steps' duration) (s):
    ((lo1, hi1), (lo2, hi2)). A swing within `LANDING_FREEZE_S` of its touch-down
    keeps its time."""
    m = mpc
    if gait.swing_foot != DOUBLE_SUPPORT:
        elapsed = t - gait.liftoff_time_s
        left = gait.touchdown_time_s - t
        if left < LANDING_FREEZE_S:
            lo1 = hi1 = max(1e-3, left)
        else:
            lo1 = max(LANDING_FREEZE_S, m.min_step_duration_s - elapsed)
            hi1 = max(lo1, m.max_step_duration_s - elapsed)
    else:
        lo1, hi1 = m.min_step_duration_s, m.max_step_duration_s
    return (lo1, hi1), (m.min_step_duration_s, m.max_step_duration_s)


def fixed_time_left(mpc: MpcParameters, gait: GaitState, t: float) -> float:
    """Time left in the first step when durations are not optimised (s)."""
    if gait.swing_foot != DOUBLE_SUPPORT:
        return max(1e-3, gait.touchdown_time_s - t)
    return mpc.step_duration_s


class DurationSearches(Protocol):
    """Makes and drives duration searches (see `DurationSearcher`)."""

    def new_search(self, gait: GaitState, t: float, keep_stepping: bool,
                   center_s: Tuple[float, float], cold: bool = False,
                   direction: int = 1) -> DurationSearch: ...

    def iterate_durations(self, state: MeasuredState, gait: GaitState, t: float,
                          first_foot: int, search: DurationSearch,
                          first: Optional[Candidate] = None,
                          reserve: int = 0) -> Optional[Candidate]: ...


class DurationSearcher:
    """Drives duration searches within the tick's budget, keeping the live search
    generator as a cache of the `DurationSearch` the gait state carries.

    Args:
        solves: solves the schedules' QPs within the tick's budget.
        mpc: MPC options (horizon, duration bounds and tolerance).
    """

    def __init__(self, solves: ScheduleSolves, mpc: MpcParameters):
        self.solves, self.mpc = solves, mpc
        # (a DurationSearch, its live generator): the last one driven.
        self._live: Optional[Tuple[DurationSearch, ResumableSearch]] = None

    def new_search(self, gait: GaitState, t: float, keep_stepping: bool,
                   center_s: Tuple[float, float], cold: bool = False,
                   direction: int = 1) -> DurationSearch:
        """A duration search made at time t: cold (the scan and sweeps of a push) or
        warm (sweeps around `center_s`, which is also its first incumbent), in terms
        of the first step's total duration from its lift-off
        (`GaitState.liftoff_time_s`) and D2 (s)."""
        (lo1, hi1), b2 = duration_bounds(self.mpc, gait, t)
        elapsed = t - gait.liftoff_time_s if gait.swing_foot != DOUBLE_SUPPORT else 0.0
        return DurationSearch(keep_stepping, (float(center_s[0]), float(center_s[1])),
                              ((lo1 + elapsed, hi1 + elapsed), b2), cold=cold,
                              origin_s=(float(center_s[0]), float(center_s[1])),
                              direction=direction)

    def resume(self, search: DurationSearch) -> ResumableSearch:
        """The live generator of `search`: the cached one if it is that search's, else
        a new one replayed to the same point (`DurationSearch.remake`)."""
        if self._live is not None and self._live[0] == search:
            return self._live[1]
        return search.remake(self.mpc.duration_tolerance_s)

    def iterate_durations(self, state: MeasuredState, gait: GaitState, t: float,
                          first_foot: int, search: DurationSearch,
                          first: Optional[Candidate] = None,
                          reserve: int = 0) -> Optional[Candidate]:
        """One tick of the duration search, within the tick's budget of QP solves.

        The search's centre (its best point known) is evaluated (or `first`, the
        caller's evaluation of it, is used); then the search (`DurationSearch`: a cold
        scan and Brent sweeps, or warm Brent sweeps; `duration_search`) goes on from
        where it stopped, each point it asks for solved at this tick's state, while
        the budget lasts. A point daqp does not settle is re-checked by Clarabel;
        when the budget has no room for that, the point waits for the next tick (or,
        if it was this tick's first, and so can never fit, counts as infeasible).
        When the search ends its answer is the next centre, and a warm search around
        it starts (with a budget, in this tick with what is left; without, on the
        next tick), so that the durations keep following a moving state.

        Without a budget (`MpcParameters.max_qps_per_tick = None`, or outside
        `tick()`) the search is so driven to its end in one call: the converged
        search, which `step_timing_reference` checks against Ipopt. With a budget, on
        a state that holds still, it asks for the same points over several ticks and
        ends at the same answer.

        Args:
            state: measured state.
            gait: gait state (after advancing it to t).
            t: time (s).
            first_foot: the foot of the first step.
            search: where the last tick stopped (`new_search` for a new one).
            first: the centre, already solved (saves a QP).
            reserve: QP solves of the budget to leave to the caller.

        Returns:
            The best Candidate evaluated this tick (None if the budget allowed none),
            its `search` the state to carry to the next tick.
        """
        (lo1, hi1), (lo2, hi2) = duration_bounds(self.mpc, gait, t)
        in_swing = gait.swing_foot != DOUBLE_SUPPORT
        elapsed = t - gait.liftoff_time_s if in_swing else 0.0
        keep = search.keep_stepping
        cache = {}

        def clip(p):
            return (float(np.clip(p[0] - elapsed, lo1, hi1)),
                    float(np.clip(p[1], lo2, hi2)) if keep else float(p[1]))

        def key(d1, d2):
            return (round(d1, 9), round(d2, 9) if keep else 0.0)

        def affordable(n=1):
            return self.solves.budget_left() - reserve >= n

        def settled(c: Candidate) -> bool:
            # Solved, turned away unbuilt, or a failure Clarabel has confirmed.
            return c.solution.success or c.qp is None or c.solution.clarabel_solves > 0

        def evaluate(d1, d2, verify: bool = False) -> Optional[Candidate]:
            k = key(d1, d2)
            if k not in cache:
                if not affordable():
                    return None
                sch = schedule_for(self.mpc, gait, t, d1, d2, first_foot, keep,
                                   direction=search.direction)
                cache[k] = self.solves.solve_schedule(state, sch, d1, d2,
                                                          verify_failure=verify)
            elif verify and not settled(cache[k]):
                cache[k] = self.solves.recheck(cache[k])
            return cache[k]

        def value(c: Optional[Candidate]) -> float:
            if c is None or not c.solution.success:
                return math.inf
            # Ties: a swing whose timing does not matter lands sooner.
            return c.cost + 1e-9 * c.d1

        def search_value(c: Candidate) -> float:
            # The search needs a number for a failure.
            cost = c.cost if c.solution.success else INFEASIBLE_COST
            return cost + 1e-9 * c.d1

        center = clip(search.center_s)
        if first is not None:
            cache[key(first.d1, first.d2)] = first
            center = (first.d1, first.d2)
        # The centre is what the tick will most likely execute: a failure daqp did not
        # settle is checked by Clarabel, so that a poorer point of the search does not
        # win by default.
        best = evaluate(center[0], center[1], verify=True)
        if best is None:  # no budget at all: nothing evaluated
            return None
        live = self.resume(search)
        first_point, restarted = True, False
        unbounded = math.isinf(self.solves.budget_left())
        while affordable():
            if live.done:
                # The search has ended: its answer is the centre, and a warm search
                # around it follows the state from here (one a tick: on a state that
                # holds still the next would ask for the same, cached, points; and
                # without a budget not in the tick that converged).
                if restarted or (unbounded and not first_point):
                    break
                restarted = True
                answer = live.answer
                assert answer is not None  # a search that is done has its answer
                search = self.new_search(gait, t, keep, answer, direction=search.direction)
                live = self.resume(search)
            d1, d2 = clip(live.pending)
            c = evaluate(d1, d2, verify=True)
            if c is None:
                break
            if not settled(c) and not first_point:
                break  # no room for Clarabel: the point waits for the next tick
            first_point = False
            live.feed(search_value(c))
            if value(c) < value(best):
                best = c
        if unbounded and live.done and key(*clip(live.answer)) in cache:
            best = cache[key(*clip(live.answer))]  # the converged search's answer
        if not best.solution.success:
            # Nothing solved by daqp: Clarabel checks the centre before the tick fails.
            best = self.solves.recheck(cache[key(*center)])
        next_center = (best.d1 + elapsed, best.d2)
        if live.done and live.answer is not None:
            next_center = live.answer
        carried = dataclasses.replace(search, center_s=next_center,
                                      values=tuple(live.values))
        self._live = (carried, live)
        best.search = carried
        return best
