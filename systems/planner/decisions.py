"""The planner's one decision rule: which schedule a tick executes.

Contract: `DecisionRule.decide(state, gait, t, com, feet_x)` returns the solved
`Candidate` to execute at time t (or a failure, or None when the budget allowed no
QP), spending at most the tick's budget of QP solves (`MpcParameters
.max_qps_per_tick`; None: no limit, every duration search driven to its end). A step
is taken, or stepping goes on after the swing in progress, only if it is at least
`step_threshold_m` long and lowers the optimal cost (21) by more than the fraction
`step_cost_margin` (`better`), or if not stepping is infeasible. In single support
the schedules compared are stepping on and stopping after this step; in double
support a step now and standing, or a grouping step that ends a recovery with the
feet side by side. The winner's durations are searched (`DurationSearches`); with
fixed durations (`optimize_durations` False) nothing is searched; without `stepping`
the plan stands.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np

from balance_mpc.models.parameters import MpcParameters
from balance_mpc.systems.planner.duration_search import DurationSearch
from balance_mpc.systems.planner.candidates import Candidate, ScheduleSolves
from balance_mpc.systems.planner.durations import (DurationSearches, duration_bounds,
                                                   fixed_time_left)
from balance_mpc.systems.planner.gait import (DOUBLE_SUPPORT, GaitState,
                                              choose_swing_foot, schedule_for)
from balance_mpc.systems.planner.supports import MeasuredState


def first_length(cand: Candidate, feet_x: np.ndarray) -> float:
    """Length of the first step of a solved candidate (m); inf for a failure."""
    if not cand.solution.success or not cand.schedule.steps:
        return math.inf
    foot = cand.schedule.steps[0].foot
    return abs(cand.landing_m(0) - feet_x[foot])


def second_length(cand: Candidate) -> float:
    """Length of the step after the first (m); 0 when the schedule stops, inf for a
    failure."""
    if not cand.solution.success:
        return math.inf
    if len(cand.schedule.steps) < 2 or not cand.schedule.keep_stepping:
        return 0.0
    s1 = cand.schedule.steps[1]
    assert cand.qp is not None
    start = cand.qp.state.feet[s1.foot, 0] if s1.previous_step is None \
        else cand.landing_m(s1.previous_step)
    return abs(cand.landing_m(1) - start)


class DecisionRule:
    """The decision rule, over the tick's candidates and duration searches.

    Args:
        solves: solves the schedules' QPs within the tick's budget.
        searches: makes and drives the duration searches.
        mpc: MPC options.
    """

    def __init__(self, solves: ScheduleSolves, searches: DurationSearches,
                 mpc: MpcParameters):
        self.solves, self.searches, self.mpc = solves, searches, mpc

    def better(self, a: Candidate, b: Candidate) -> bool:
        """Whether a beats b by more than the fraction `step_cost_margin`."""
        return a.solution.success and (not b.solution.success or a.cost < b.cost * (
            1.0 - self.mpc.step_cost_margin))

    def standing(self, state: MeasuredState, gait: GaitState, t: float) -> Candidate:
        """The standing schedule (no step)."""
        return self.solves.solve_schedule(
            state, schedule_for(self.mpc, gait, t, 1.0, 1.0, None))

    def decide(self, state: MeasuredState, gait: GaitState, t: float, com: np.ndarray,
               feet_x: np.ndarray) -> Optional[Candidate]:
        """Chooses and solves this tick's schedule, within the tick's budget of QP
        solves (`MpcParameters.max_qps_per_tick`; None: no limit, each duration
        search driven to its end).

        A step is taken, or stepping goes on after the swing in progress, only if it
        is at least `step_threshold_m` long and lowers the optimal cost by more than
        the fraction `step_cost_margin` (`better`; or if not stepping is infeasible).
        In single support the schedules compared are stepping on and stopping after
        this step (`_decide_in_swing`); in double support a step now and standing, or
        a grouping step (`_decide_in_double_support`). The durations of the schedule
        that wins are searched (`DurationSearcher.iterate_durations`) with what the
        budget leaves; without `optimize_durations` they are fixed
        (`fixed_time_left`, `step_duration_s`) and nothing is searched; without
        `stepping` the plan stands.
        """
        if not self.mpc.stepping:
            return self.standing(state, gait, t)
        if gait.swing_foot != DOUBLE_SUPPORT:
            return self._decide_in_swing(state, gait, t, feet_x)
        return self._decide_in_double_support(state, gait, t, com, feet_x)

    def _decide_in_swing(self, state: MeasuredState, gait: GaitState, t: float,
                         feet_x: np.ndarray) -> Optional[Candidate]:
        """`decide` in single support: the searched schedule (stepping on, or stopping
        after this step) at the search's centre, and the other at its own last
        durations (`DurationSearch.other_s`), both by daqp alone; what daqp does not
        settle is then checked by Clarabel (the searched schedule first), so that
        neither wins by default; the better gets the rest of the budget in
        `iterate_durations` (a warm search of it starts, from its own durations, if
        it was the other)."""
        m = self.mpc
        foot = gait.swing_foot
        stance_x = feet_x[1 - foot]
        if gait.grouping:
            d1 = max(1e-3, gait.touchdown_time_s - t)  # a grouping step keeps its time
            return self.solves.solve_schedule(state, schedule_for(
                m, gait, t, d1, d1, foot, False, fixed_landing_m=float(stance_x)), d1, d1)
        elapsed = t - gait.liftoff_time_s
        if m.optimize_durations:
            search = gait.search or self.searches.new_search(
                gait, t, True, (gait.durations_s[0], gait.durations_s[1]))
            (lo1, hi1), (lo2, hi2) = duration_bounds(self.mpc, gait, t)
            d1 = float(np.clip(search.center_s[0] - elapsed, lo1, hi1))
            d2 = float(np.clip(search.center_s[1], lo2, hi2))
            # The other schedule at its own last durations (at first, the searched one's).
            o1, o2 = (d1, d2) if search.other_s is None else (
                float(np.clip(search.other_s[0] - elapsed, lo1, hi1)),
                float(np.clip(search.other_s[1], lo2, hi2)))
        else:
            search = DurationSearch(True, (0.0, 0.0), ((0.0, 0.0), (0.0, 0.0)))
            d1 = o1 = fixed_time_left(self.mpc, gait, t)
            d2 = o2 = m.step_duration_s
        # daqp alone first; Clarabel checks below what daqp does not settle.
        solve = self.solves.solve_schedule
        searched = solve(state, schedule_for(
            m, gait, t, d1, d2, foot, search.keep_stepping, direction=search.direction),
            d1, d2, clarabel=False)
        keep = searched if search.keep_stepping else solve(
            state, schedule_for(m, gait, t, o1, o2, foot, True), o1, o2, clarabel=False)
        side = search.direction
        if keep.solution.success:
            side = 1 if keep.landing_m(0) >= stance_x else -1
        stop = searched if not search.keep_stepping else solve(
            state, schedule_for(m, gait, t, o1, o2, foot, False, direction=side),
            o1, o2, clarabel=False)
        # Clarabel checks what daqp did not settle, the searched schedule first, as far
        # as the budget has room: the tick fails only if both are infeasible, and
        # neither wins only because the other was not settled (at the Fig 4 push's
        # last swing tick the two cost within 0.1 %). (`recheck` leaves a solved or
        # already checked candidate as it is.)
        if search.keep_stepping:
            keep, stop = self.solves.recheck(keep), self.solves.recheck(stop)
        else:
            stop = self.solves.recheck(stop)
            keep = self.solves.recheck(keep)
        keep_wins = second_length(keep) >= m.step_threshold_m and self.better(keep, stop)
        winner = keep if keep_wins else stop
        if not winner.solution.success:
            return keep if keep.solution.success else stop
        if not m.optimize_durations:
            return winner
        if keep_wins != search.keep_stepping:
            search = dataclasses.replace(self.searches.new_search(
                gait, t, keep_wins, (o1 + elapsed, o2), direction=side),
                other_s=(d1 + elapsed, d2))
        elif not keep_wins:
            search = dataclasses.replace(search, direction=side)
        return self.searches.iterate_durations(state, gait, t, foot, search, first=winner)

    def _decide_in_double_support(self, state: MeasuredState, gait: GaitState,
                                  t: float, com: np.ndarray,
                                  feet_x: np.ndarray) -> Optional[Candidate]:
        """`decide` in double support: standing, and a step of the nominal duration
        followed by the longest allowed (the probe); if the step may pay, a cold
        search starts (`iterate_durations`), the step is taken now if the best point
        evaluated pays, and the search goes on over the following ticks while the
        step runs; if no step pays, a grouping step or standing
        (`grouping_or_standing`)."""
        m = self.mpc
        threshold = m.step_threshold_m
        # Standing's daqp failure is checked by Clarabel, except an infeasibility
        # (no answer in 200 iterations) when a step would be taken anyway: at a push
        # standing is infeasible, and no Clarabel solve is spent on confirming it.
        solve = self.solves.solve_schedule
        stand = solve(state, schedule_for(m, gait, t, 1.0, 1.0, None), clarabel=False)
        foot = choose_swing_foot(feet_x, com, gait, m.step_threshold_m)
        # The probe: a first step of the nominal duration, every later one as long as
        # allowed (a point of the cold scan's second line). A plan whose second step
        # is as quick as the first commits the swing to a quick second step that a
        # few search points a tick do not undo in time; the long one leaves stopping
        # after this step open (the converged answer on the Fig 4 push is
        # D2 = 0.59 s). With fixed durations every step lasts step_duration_s.
        d = m.step_duration_s
        d2 = m.max_step_duration_s if m.optimize_durations else d
        probe = solve(state, schedule_for(m, gait, t, d, d2, foot), d, d2, clarabel=False)
        found_point = not math.isnan(stand.solution.violation)  # daqp had an answer

        def step_pays(c: Candidate) -> bool:
            return c.solution.success and first_length(c, feet_x) >= threshold

        if not stand.solution.success and not found_point and not probe.solution.success:
            # Neither settled in daqp's iterations, standing without even an answer:
            # at a push the step is the likely way out, so Clarabel checks it first.
            probe = self.solves.recheck(probe)
        if not stand.solution.success and (found_point or not step_pays(probe)):
            stand = self.solves.recheck(stand)
        if stand.solution.success:
            # Neither wins by default: a probe daqp did not settle is checked too.
            probe = self.solves.recheck(probe)
        step = probe
        if m.optimize_durations and not (stand.solution.success and (
                first_length(probe, feet_x) < 0.5 * threshold
                or not self.better(probe, stand))):
            search = self.searches.new_search(gait, t, True, (d, d2), cold=True)
            reserve = 1 if self.may_group(com, feet_x) else 0  # for the grouping step
            step = self.searches.iterate_durations(state, gait, t, foot, search,
                                                   first=probe, reserve=reserve) or probe
        if first_length(step, feet_x) >= threshold and self.better(step, stand):
            return step
        return self.grouping_or_standing(state, gait, t, com, feet_x, stand, step)

    def may_group(self, com: np.ndarray, feet_x: np.ndarray) -> bool:
        """Whether a recovery may end here with a grouping step: the feet apart, the
        CoM still."""
        return abs(feet_x[0] - feet_x[1]) >= self.mpc.feet_grouped_m and abs(com[1]) < 0.1

    def grouping_or_standing(self, state: MeasuredState, gait: GaitState, t: float,
                             com: np.ndarray, feet_x: np.ndarray, stand: Candidate,
                             step: Candidate) -> Candidate:
        """In double support when no step pays: the grouping step that ends a recovery
        (the foot farther from the CoM joins the other) if the recovery may end here
        and it solves; else standing, or `step` when standing failed."""
        if self.may_group(com, feet_x):
            mover = int(np.argmax(np.abs(feet_x - com[0])))
            d = self.mpc.step_duration_s
            group = self.solves.solve_schedule(state, schedule_for(
                self.mpc, gait, t, d, d, mover, False,
                fixed_landing_m=float(feet_x[1 - mover])), d, d)
            if group.solution.success:
                return group
        return stand if stand.solution.success else step
