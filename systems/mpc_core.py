"""The planner's plain-Python core: measured state + gait -> QP(s) -> plan.

`BalanceMpcCore.plan()` is one tick of the MPC scheme, testable without a Simulator:

1. The gait state (which foot swings, since when, until when) is advanced: a swing whose
   touch-down time has passed has landed; if the plan stepped on, the next step lifts
   off there.
2. In single support the step in progress continues; stepping on after it is compared
   with stopping after it, and the time it has left (D1) and the duration of the next
   steps (D2) are optimised (section III), or fixed.
3. In double support the planner considers a step now. If the optimal first step is
   shorter than `step_threshold_m`, no step is taken and the standing schedule (both feet
   on the ground) is used instead.
4. One decision rule (`decide`) and one duration search (`iterate_durations`), driven
   by a budget of QP solves per tick (`MpcParameters.max_qps_per_tick`, 4 by default;
   a Clarabel solve counts `CLARABEL_QP_COST`). The search, a coarse scan then
   Brent's method on each duration in turn written as a generator
   (`duration_search`), is carried from tick to tick as data (`DurationSearch` in
   the GaitState: how it was made and the values it has been sent, from which it is
   replayed) and driven as far as the budget goes at each tick's state: a cold search
   from a push, then warm searches around each answer. With no budget (None) every
   search is driven to its end in its tick: the converged search, which
   `systems/step_timing_reference.py` checks against Ipopt on the same nonlinear
   problem; with a budget, on a state that holds still, the search ends at the same
   answer over several ticks.
5. A tick whose QP cannot be solved keeps the last solved plan ("kept_last_plan"),
   flags it and logs a line. It is "unrecoverable" instead when a bound that holds for
   every schedule (`reach_lost`) shows the CoM leaving the legs' reach before a foot can
   land, the tick's QPs agreeing (a daqp failure re-checked by Clarabel as far as the
   budget allows); or when no solved plan covers its time (a plan that was never
   solved, cost NaN, is never kept).

Before step 1 the feet_state's in_contact flags are read (`read_contacts`): a foot in
the air is not support.

Each QP is the condensed QP (5)-(12) (`planner.condensed_qp`), solved by daqp, an
infeasibility believed only when Clarabel agrees (`planner.qp_solver`); nothing is set
up ahead of the first tick.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.lip_flywheel import cop_coefficients, integrate
from balance_mpc.models.parameters import (CLARABEL_QP_COST, BodyParameters, CostWeights,
                                           MpcParameters)
from balance_mpc.systems.duration_search import (ResumableSearch, bracketed_sweeps,
                                                 cold_search)
from balance_mpc.systems.mpc_problem import MpcProblem
from balance_mpc.systems.mpc_schedule import Schedule, build_schedule
from balance_mpc.systems.plan import (LEFT, RIGHT, STATUS_KEPT_LAST_PLAN,
                                      STATUS_NOT_STARTED, STATUS_OK,
                                      STATUS_UNRECOVERABLE, BalancePlan, PlannedStep)
from balance_mpc.systems.planner.condensed_qp import CondensedQp, CondensedQpBuilder
from balance_mpc.systems.planner.qp_solver import DenseQpSolver, QpSolution
from balance_mpc.systems.planner.supports import LANDING_FREEZE_S, MeasuredState

_log = logging.getLogger("balance_mpc.planner")

DOUBLE_SUPPORT = -1
_INFEASIBLE_COST = 1e9
_WARM_BRACKET_S = 0.04  # half-width of the warm duration search around the last optimum
_TRUNK_PRECHECK_MARGIN_RAD = 1e-4  # see BalanceMpcCore.trunk_bound_unreachable
_REACH_MARGIN_M = 1e-4  # see BalanceMpcCore.reach_lost


@dataclass(frozen=True)
class DurationSearch:
    """The duration search, carried from tick to tick as data.

    The search is one of `duration_search`'s generators: a cold search (`cold`: the
    coarse scan and the bracketed Brent sweeps) or a warm one (bracketed Brent sweeps
    around `origin_s`), made in terms of the first step's total duration from its
    lift-off (`GaitState.liftoff_time_s`), so that its points stay put while the step
    runs. What it has been sent so far (`values`) remakes it on any tick
    (`ResumableSearch.replay`); the core keeps the live generator as a cache only.

    Attributes:
        keep_stepping: which schedule's durations are searched: stepping on after the
            first step (D1 and D2), or stopping after it (D1 only).
        center_s: the best (D1 total, D2) (s) known: the first point evaluated next
            tick, and the plan's durations when nothing better turns up.
        bounds_s: ((lo1, hi1), (lo2, hi2)) (s), D1 total, when the search was made.
        cold: a cold search (else warm, around origin_s).
        origin_s: a warm search's start (D1 total, D2) (s).
        values: the values the search has been sent, in order.
        direction: side of a last step (see build_schedule).
        other_s: the other schedule's (D1 total, D2) (s), where a tick in a swing
            evaluates it: the searched schedule's centre when the search switched to
            this one (None: at this one's centre).
    """

    keep_stepping: bool
    center_s: Tuple[float, float]
    bounds_s: Tuple[Tuple[float, float], Tuple[float, float]]
    cold: bool = False
    origin_s: Tuple[float, float] = (0.0, 0.0)
    values: Tuple[float, ...] = ()
    direction: int = 1
    other_s: Optional[Tuple[float, float]] = None


@dataclass
class GaitState:
    """The planner's memory of the gait (kept in the LeafSystem's abstract state).

    Attributes:
        swing_foot: LEFT, RIGHT, or DOUBLE_SUPPORT (-1).
        liftoff_time_s: when the swing in progress began (s).
        touchdown_time_s: when it is planned to land (s).
        target_m: where it is planned to land (m).
        next_swing_foot: the foot that steps first from double support with the feet
            together.
        durations_s: the last optimal (D1, D2) (s), the warm start of the duration
            search: D1 the swing's whole duration from its lift-off
            (`liftoff_time_s`) to its touch-down, D2 a later step's, from its lift-off
            at the previous touch-down to its own.
        keep_stepping: whether the other foot lifts off when this swing lands.
        next_target_m: where that next step is planned to land (m).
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
    grouping: bool = False
    search: Optional[DurationSearch] = None


@dataclass
class Candidate:
    """One solved schedule (qp is None when the trunk precheck turned it away
    unbuilt; its solution is then a failure)."""

    d1: float
    d2: float
    schedule: Schedule
    qp: Optional[CondensedQp]
    solution: QpSolution
    search: Optional[DurationSearch] = None

    @property
    def cost(self) -> float:
        return self.solution.cost if self.solution.success else math.inf

    def landing_m(self, j: int) -> float:
        """Where the schedule's step j lands in the solution (m); a solved candidate."""
        assert self.qp is not None and self.solution.x is not None, "not solved"
        return float(self.solution.x[self.qp.layout.foot(j)])


@dataclass
class TickStats:
    """What one tick cost: counts of QPs and their time.

    Attributes:
        qp_solves: QPs built and solved (daqp, then Clarabel when needed).
        clarabel_solves: how many of them went to Clarabel.
        qp_time_s: solvers' wall time (s).
        build_time_s: QP building wall time (s).
    """

    qp_solves: int = 0
    clarabel_solves: int = 0
    qp_time_s: float = 0.0
    build_time_s: float = 0.0
    trunk_prechecks: int = 0  # schedules turned away unbuilt by the trunk bounds

    @property
    def budget_used(self) -> int:
        """The tick's count against `MpcParameters.max_qps_per_tick`."""
        return self.qp_solves + CLARABEL_QP_COST * self.clarabel_solves


class BalanceMpcCore:
    """One MPC tick at a time, from measured state to plan.

    Args:
        body: body parameters.
        weights: cost weights alpha_1..alpha_6.
        mpc: horizon and gait options.
    """

    def __init__(self, body: BodyParameters, weights: CostWeights, mpc: MpcParameters):
        if not isinstance(body, BodyParameters):
            raise ParameterError(f"body = {body!r} must be a BodyParameters")
        if not isinstance(weights, CostWeights):
            raise ParameterError(f"weights = {weights!r} must be a CostWeights")
        if not isinstance(mpc, MpcParameters):
            raise ParameterError(f"mpc = {mpc!r} must be a MpcParameters")
        self.body, self.weights, self.mpc = body, weights, mpc
        # The sparse form of the same QP: the Ipopt reference's and the tests' oracle.
        self.problem = MpcProblem(body, weights, mpc)
        self.builder = CondensedQpBuilder(body, weights, mpc)
        self.solver = DenseQpSolver()
        self.stats = TickStats()
        self._budget: Optional[int] = None
        # The real-time iteration's live search generator, a cache of the one the
        # gait state's DurationSearch describes: (that DurationSearch, its generator).
        self._live: Optional[Tuple[DurationSearch, ResumableSearch]] = None

    # ---- one QP -----------------------------------------------------------------------
    def schedule_for(self, gait: GaitState, t: float, d1: float, d2: float,
                     first_foot: Optional[int], keep_stepping: bool = True,
                     fixed_landing_m: Optional[float] = None,
                     direction: int = 1) -> Schedule:
        """The schedule for remaining first-step time d1 and later durations d2 (s);
        `first_foot=None` is the standing schedule."""
        in_progress = gait.swing_foot != DOUBLE_SUPPORT
        return build_schedule(
            horizon_intervals=self.mpc.horizon_intervals, period_s=self.mpc.period_s,
            first_swing_foot=first_foot, first_in_progress=in_progress,
            first_elapsed_s=(t - gait.liftoff_time_s) if in_progress else 0.0,
            d1_s=d1, d2_s=d2, keep_stepping=keep_stepping,
            fixed_landing_m=fixed_landing_m, direction=direction)

    def standing(self, state: MeasuredState, gait: GaitState, t: float) -> Candidate:
        """The standing schedule (no step)."""
        return self.solve_schedule(state, self.schedule_for(gait, t, 1.0, 1.0, None))

    @contextlib.contextmanager
    def tick(self):
        """One tick's accounting: `stats` starts afresh and, inside, QP solves count
        against `MpcParameters.max_qps_per_tick` (outside, e.g. in a scan of
        durations for a figure, there is no budget)."""
        self.stats = TickStats()
        self._budget = self.mpc.max_qps_per_tick
        try:
            yield self.stats
        finally:
            self._budget = None

    @property
    def in_budgeted_tick(self) -> bool:
        """Inside a tick of the real-time iteration (`tick()` with a budget): its QPs
        re-check daqp failures with Clarabel only as far as the budget allows."""
        return self._budget is not None

    def budget_left(self) -> float:
        """QP solves left in this tick's budget (inf without a budget)."""
        cap = self._budget
        return math.inf if cap is None else cap - self.stats.budget_used

    def solve_schedule(self, state: MeasuredState, schedule: Schedule, d1=0.0, d2=0.0,
                       verify_failure: bool = True, clarabel: bool = True) -> Candidate:
        """Builds and solves the QP of one schedule, within the tick's budget.

        A schedule whose trunk bounds cannot be kept (`trunk_bound_unreachable`) is
        infeasible whatever the steps: its QP is neither built nor solved (the
        Candidate's qp is None).

        With a budget (`MpcParameters.max_qps_per_tick`) a QP is not even built when
        the budget is spent (the candidate is a failure, "budget spent"), and Clarabel
        re-checks a daqp failure only when the budget has room for it; else that
        answer is a failure, never a solution. `clarabel=False` leaves that check to
        a later `recheck`.
        """
        why = self.trunk_bound_unreachable(state.trunk, schedule.dt)
        if why:
            self.stats.trunk_prechecks += 1
            return Candidate(d1, d2, schedule, None, QpSolution(
                False, None, math.inf, "trunk precheck", why, 0, 0.0))
        if self.budget_left() < 1:
            return Candidate(d1, d2, schedule, None, QpSolution(
                False, None, math.inf, "none", "budget spent", 0, 0.0))
        start = time.perf_counter()
        qp = self.builder.build(state, schedule)
        self.stats.build_time_s += time.perf_counter() - start
        sol = self.solver.solve(qp, schedule.key(), verify_failure=verify_failure,
                                allow_clarabel=clarabel, budget=self.budget_left())
        self.stats.qp_solves += 1
        self.stats.clarabel_solves += sol.clarabel_solves
        self.stats.qp_time_s += sol.solve_time_s
        return Candidate(d1, d2, qp.schedule, qp, sol)  # build may delay a lift-off

    def trunk_bound_unreachable(self, trunk, dt) -> str:
        """Why no trunk motion on the grid `dt` (s) keeps the bounds (13) and (14) from
        the state `trunk` = [theta, theta', theta''], or "" when that is not certain.

        theta'' is piecewise linear (the jerk is constant on each interval), starts at
        the measured theta'' and is bounded by (14) at the nodes, |theta''| <= a =
        tau_max / j; so theta'' is at least its value when it falls to -a by the first
        node and stays there, and the theta of that motion is, at every node, the
        least any motion reaches. If it still passes theta_max at a node (or, with
        +a, the most any motion reaches stays below theta_min), the QP is infeasible,
        with any steps and durations. The margin (1e-4 rad) is far above what the
        solvers accept as feasible (`CLARABEL_FEASIBILITY_TOL`), so nothing they would
        solve is turned away. With the hip strategy off the trunk is locked: "".
        """
        if not self.mpc.hip_strategy:
            return ""
        b = self.body
        a = b.hip_torque_max_Nm / b.trunk_inertia_kgm2
        th0, w0, al0 = float(trunk[0]), float(trunk[1]), float(trunk[2])
        dt = np.asarray(dt, float)
        d0 = dt[0]
        tau = np.cumsum(dt) - d0  # node k >= 1: time after the first node
        for sign, bound in ((-1.0, b.theta_max_rad), (1.0, b.theta_min_rad)):
            jerk = (sign * a - al0) / d0
            th1 = th0 + w0 * d0 + al0 * d0**2 / 2 + jerk * d0**3 / 6
            w1 = w0 + al0 * d0 + jerk * d0**2 / 2
            extreme = th1 + w1 * tau + sign * a * tau**2 / 2  # at nodes 1..n
            reached = float(extreme.min() if sign > 0 else extreme.max())
            if -sign * (reached - bound) > _TRUNK_PRECHECK_MARGIN_RAD:
                return (f"trunk bound unreachable: from theta = {th0:.3f} rad at "
                        f"{w0:.2f} rad/s, theta reaches {reached:.3f} rad at best "
                        f"(bound {bound:.3f} rad, |theta''| <= {a:.1f} rad/s^2)")
        return ""

    def reach_lost(self, state: MeasuredState, gait: GaitState, t: float) -> str:
        """Why no schedule keeps the CoM within the legs' reach (15) until a foot can
        land, or "" when that is not certain: a bound that holds for every schedule.

        Until the earliest touch-down any schedule allows (D1's lower bound, from
        `duration_bounds`) the nodes k T (k >= 1) are on every schedule's grid and the
        feet on the ground are the measured ones: the stance foot in a swing; from
        double support either foot (a step may lift either), so the farther one.
        There the CoP (8), z = c - kc c'' - kt theta'', is at most the front foot's
        toe Z (17) and theta'' at most a = tau_max / j (14), so

            c''_k >= (c_k - Z - kt a) / kc  at every such node k.

        The jerk is constant between nodes, so c_k grows with every earlier c''_j and
        with c''_k itself (by dt^2 / 6 < kc): taking the bound as an equality node by
        node gives the least c_k any motion reaches. If that is farther than l_max
        ahead of the grounded foot at such a node, (15) fails whatever the steps and
        durations (likewise backwards, with the heel). The trunk angle bound (13) is
        left out, which only weakens the test; the margin is 1e-4 m.

        Args:
            state: the measured state of the tick.
            gait: the gait at time t (advanced, its contacts read).
            t: time (s).

        Returns:
            A sentence saying where the CoM goes, or "".
        """
        b, m = self.body, self.mpc
        kc, kt = cop_coefficients(b)
        a = b.hip_torque_max_Nm / b.trunk_inertia_kgm2 if m.hip_strategy else 0.0
        feet = np.asarray(state.feet, float)[:, 0]
        T = m.period_s
        if gait.swing_foot != DOUBLE_SUPPORT:
            grounded = feet[[1 - gait.swing_foot]]
            (lo1, _), _ = self.duration_bounds(gait, t)
            landing = min(lo1, max(1e-3, gait.touchdown_time_s - t))
        else:
            grounded = feet
            landing = m.min_step_duration_s if m.stepping else m.horizon_intervals * T
        nodes = min(m.horizon_intervals, int(math.floor(landing / T + 1e-6)))
        if nodes < 1 or T * T >= 6.0 * kc:
            return ""
        for sign in (1.0, -1.0):
            # sign +1: forwards, against the toes; -1: backwards, against the heel.
            edge = grounded.max() if sign > 0 else grounded.min()
            z = edge + (b.toe_from_ankle_m if sign > 0 else b.heel_from_ankle_m)
            z += sign * kt * a
            reach = edge + sign * b.leg_reach_max_m
            c, v, acc = (float(x) for x in state.com)
            for k in range(1, nodes + 1):
                jerk = ((c + v * T + acc * T**2 / 2 - z) / kc - acc) / (T - T**3 / (6 * kc))
                c, v, acc = (c + v * T + acc * T**2 / 2 + jerk * T**3 / 6,
                             v + acc * T + jerk * T**2 / 2, acc + jerk * T)
                if sign * (c - reach) > _REACH_MARGIN_M:
                    return (f"the CoM leaves the legs' reach: from c = "
                            f"{float(state.com[0]):.3f} m at {float(state.com[1]):.2f} m/s "
                            f"it is at {c:.3f} m at best after {k * T:.2f} s, before a foot "
                            f"can land (reach {reach:.3f} m)")
        return ""

    def recheck(self, cand: Candidate) -> Candidate:
        """The candidate with its daqp failure checked by Clarabel, if the budget
        allows (else unchanged)."""
        if cand.solution.success or cand.qp is None or cand.solution.clarabel_solves \
                or self.budget_left() < CLARABEL_QP_COST:
            return cand
        sol = self.solver.recheck(cand.qp, cand.schedule.key(), cand.solution)
        self.stats.clarabel_solves += sol.clarabel_solves
        self.stats.qp_time_s += sol.solve_time_s - cand.solution.solve_time_s
        return dataclasses.replace(cand, solution=sol)

    # ---- durations --------------------------------------------------------------------
    def duration_bounds(self, gait: GaitState, t: float):
        """Bounds on (time left in the first step, later steps' duration) (s)."""
        m = self.mpc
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

    # ---- the duration search ---------------------------------------------------------
    def new_search(self, gait: GaitState, t: float, keep_stepping: bool,
                   center_s: Tuple[float, float], cold: bool = False,
                   direction: int = 1) -> DurationSearch:
        """A duration search made at time t: cold (the scan and sweeps of a push) or
        warm (sweeps around `center_s`, which is also its first incumbent), in terms
        of the first step's total duration from its lift-off (`GaitState.liftoff_time_s`)
        and D2 (s)."""
        (lo1, hi1), b2 = self.duration_bounds(gait, t)
        elapsed = t - gait.liftoff_time_s if gait.swing_foot != DOUBLE_SUPPORT else 0.0
        return DurationSearch(keep_stepping, (float(center_s[0]), float(center_s[1])),
                              ((lo1 + elapsed, hi1 + elapsed), b2), cold=cold,
                              origin_s=(float(center_s[0]), float(center_s[1])),
                              direction=direction)

    def _resume(self, search: DurationSearch) -> ResumableSearch:
        """The live generator of `search`: the cached one if it is that search's, else
        a new one replayed to the same point."""
        if self._live is not None and self._live[0] == search:
            return self._live[1]
        tol = self.mpc.duration_tolerance_s
        b1, b2 = search.bounds_s
        if search.cold:
            gen = cold_search(b1, b2, tol, search.keep_stepping)
        else:
            gen = bracketed_sweeps([search.origin_s], b1, b2, tol, _WARM_BRACKET_S,
                                   (0, 1) if search.keep_stepping else (0,))
        return ResumableSearch.replay(gen, search.values)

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
        (lo1, hi1), (lo2, hi2) = self.duration_bounds(gait, t)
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
            return self.budget_left() - reserve >= n

        def settled(c: Candidate) -> bool:
            # Solved, turned away unbuilt, or a failure Clarabel has confirmed.
            return c.solution.success or c.qp is None or c.solution.clarabel_solves > 0

        def evaluate(d1, d2, verify: bool = False) -> Optional[Candidate]:
            k = key(d1, d2)
            if k not in cache:
                if not affordable():
                    return None
                sch = self.schedule_for(gait, t, d1, d2, first_foot, keep,
                                        direction=search.direction)
                cache[k] = self.solve_schedule(state, sch, d1, d2, verify_failure=verify)
            elif verify and not settled(cache[k]):
                cache[k] = self.recheck(cache[k])
            return cache[k]

        def value(c: Optional[Candidate]) -> float:
            if c is None or not c.solution.success:
                return math.inf
            # Ties: a swing whose timing does not matter lands sooner.
            return c.cost + 1e-9 * c.d1

        def search_value(c: Candidate) -> float:
            # The search needs a number for a failure.
            cost = c.cost if c.solution.success else _INFEASIBLE_COST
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
        live = self._resume(search)
        first_point, restarted = True, False
        unbounded = math.isinf(self.budget_left())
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
                live = self._resume(search)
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
            best = self.recheck(cache[key(*center)])
        next_center = (best.d1 + elapsed, best.d2)
        if live.done and live.answer is not None:
            next_center = live.answer
        carried = dataclasses.replace(search, center_s=next_center,
                                      values=tuple(live.values))
        self._live = (carried, live)
        best.search = carried
        return best

    def fixed_time_left(self, gait: GaitState, t: float) -> float:
        """Time left in the first step when durations are not optimised (s)."""
        if gait.swing_foot != DOUBLE_SUPPORT:
            return max(1e-3, gait.touchdown_time_s - t)
        return self.mpc.step_duration_s

    def first_length(self, cand: Candidate, feet_x: np.ndarray) -> float:
        """Length of the first step of a solved candidate (m)."""
        if not cand.solution.success or not cand.schedule.steps:
            return math.inf
        foot = cand.schedule.steps[0].foot
        return abs(cand.landing_m(0) - feet_x[foot])

    def second_length(self, cand: Candidate) -> float:
        """Length of the step after the first (m); 0 when the schedule stops."""
        if not cand.solution.success:
            return math.inf
        if len(cand.schedule.steps) < 2 or not cand.schedule.keep_stepping:
            return 0.0
        s1 = cand.schedule.steps[1]
        assert cand.qp is not None
        start = cand.qp.state.feet[s1.foot, 0] if s1.previous_step is None \
            else cand.landing_m(s1.previous_step)
        return abs(cand.landing_m(1) - start)

    # ---- one tick ---------------------------------------------------------------------
    @staticmethod
    def check_inputs(t, com, trunk, feet) -> None:
        """Raises ParameterError naming the port when an input is not finite."""
        for name, v, size in (("com_state", com, 3), ("trunk_state", trunk, 3),
                              ("feet_state", feet, 8)):
            a = np.asarray(v, float).ravel()
            if a.size != size:
                raise ParameterError(f"{name} has {a.size} elements; it must have {size}")
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"{name} = {a.tolist()} is not allowed: every "
                                     f"element of {name} must be finite (no NaN or inf)")

    def choose_swing_foot(self, feet_x: np.ndarray, com: np.ndarray,
                          gait: GaitState) -> int:
        """From double support: the trailing foot (against the CoM motion), or the
        gait's next foot when the feet are together."""
        if abs(feet_x[0] - feet_x[1]) < max(self.mpc.step_threshold_m, 1e-3):
            return gait.next_swing_foot
        direction = com[1] if abs(com[1]) > 1e-3 else (com[0] - feet_x.mean())
        rear = LEFT if feet_x[0] < feet_x[1] else RIGHT
        return rear if direction >= 0 else 1 - rear

    def advance_gait(self, gait: GaitState, t: float) -> GaitState:
        """The gait at time t: a swing whose touch-down time has come has landed, and
        the next step, if the last plan kept stepping, lifted off at that touch-down."""
        while gait.swing_foot != DOUBLE_SUPPORT and t >= gait.touchdown_time_s - 1e-9:
            if gait.keep_stepping:
                d2 = gait.durations_s[1]
                gait = dataclasses.replace(
                    gait, swing_foot=1 - gait.swing_foot,
                    liftoff_time_s=gait.touchdown_time_s,
                    touchdown_time_s=gait.touchdown_time_s + d2,
                    target_m=gait.next_target_m, durations_s=(d2, d2),
                    keep_stepping=False, grouping=False, search=None)
            else:
                gait = dataclasses.replace(gait, swing_foot=DOUBLE_SUPPORT,
                                           next_swing_foot=1 - gait.swing_foot,
                                           grouping=False, keep_stepping=False,
                                           search=None)
        return gait

    def read_contacts(self, gait: GaitState, t: float, feet: np.ndarray) -> GaitState:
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
        d = self.mpc.step_duration_s
        return dataclasses.replace(
            gait, swing_foot=foot, liftoff_time_s=t, touchdown_time_s=t + d,
            target_m=float(feet[foot, 0]), durations_s=(d, gait.durations_s[1]),
            keep_stepping=False, next_target_m=0.0, grouping=False, search=None)

    def plan(self, t: float, com, trunk, feet, gait: GaitState,
             last_plan: Optional[BalancePlan] = None) -> Tuple[BalancePlan, GaitState]:
        """One tick.

        Args:
            t: time (s).
            com: [c, c', c''] (m, m/s, m/s^2).
            trunk: [theta, theta', theta''] (rad, rad/s, rad/s^2).
            feet: 8 values, [x, x', x'', in_contact] for LEFT then RIGHT (m, m/s, m/s^2).
            gait: the gait state of the previous tick.
            last_plan: the previous plan, kept when this tick fails if it was
                solved (finite cost).

        Returns:
            (plan, gait state to keep). The plan's status is "ok" when this tick
            solved a schedule. Otherwise it is "unrecoverable" when `reach_lost`
            proves every schedule infeasible or no solved plan covers t, and
            "kept_last_plan" otherwise; a failed tick's plan is the last solved one
            (even past its end), else a resting plan.
        """
        self.check_inputs(t, com, trunk, feet)
        with self.tick():
            return self._plan(t, com, trunk, feet, gait, last_plan)

    def _plan(self, t, com, trunk, feet, gait, last_plan):
        start = time.perf_counter()
        com = np.asarray(com, float)
        trunk = np.asarray(trunk, float)
        f = np.asarray(feet, float).reshape(2, 4)
        gait = self.read_contacts(self.advance_gait(gait, t), t, f)
        in_swing = gait.swing_foot != DOUBLE_SUPPORT
        state = MeasuredState(com=com, trunk=trunk, feet=f[:, :3].copy(),
                              swing_target_m=gait.target_m if in_swing else None)
        if not self.mpc.hip_strategy:
            state.trunk = np.zeros(3)
        chosen = self.decide(state, gait, t, com, f[:, 0])
        message = ""
        elapsed = time.perf_counter() - start
        if chosen is None or not chosen.solution.success:
            why = chosen.solution.status if chosen is not None else "no feasible schedule"
            message = f"t = {t:.3f} s: no schedule is feasible ({why})"
            # Only a plan that was solved is kept (the default plan before the first
            # tick, and the resting plan of an unrecoverable tick, have cost NaN).
            solved = last_plan if last_plan is not None and math.isfinite(
                last_plan.cost) else None
            lost = self.reach_lost(state, gait, t)
            status = STATUS_UNRECOVERABLE
            if lost:
                message += f"; {lost}"
            elif solved is not None and solved.end_time_s > t:
                status = STATUS_KEPT_LAST_PLAN
                message += "; keeping the last good plan"
            else:
                message += "; no solved plan covers this time"
            _log.warning("planner: %s", message)
            base = solved if solved is not None else self.resting_plan(t, com, trunk,
                                                                       f[:, 0])
            return (dataclasses.replace(base, status=status, message=message,
                                        solve_time_s=elapsed), gait)
        plan = self.assemble_plan(t, chosen, state)
        plan.solve_time_s = elapsed
        plan.message = message
        new_gait = self.commit(gait, t, chosen)
        return plan, new_gait

    def better(self, a: Candidate, b: Candidate) -> bool:
        """Whether a beats b by more than the fraction `step_cost_margin`."""
        return a.solution.success and (not b.solution.success or a.cost < b.cost * (
            1.0 - self.mpc.step_cost_margin))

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
        that wins are searched (`iterate_durations`) with what the budget leaves;
        without `optimize_durations` they are fixed (`fixed_time_left`,
        `step_duration_s`) and nothing is searched; without `stepping` the plan
        stands.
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
            return self.solve_schedule(state, self.schedule_for(
                gait, t, d1, d1, foot, False, fixed_landing_m=float(stance_x)), d1, d1)
        elapsed = t - gait.liftoff_time_s
        if m.optimize_durations:
            search = gait.search or self.new_search(
                gait, t, True, (gait.durations_s[0], gait.durations_s[1]))
            (lo1, hi1), (lo2, hi2) = self.duration_bounds(gait, t)
            d1 = float(np.clip(search.center_s[0] - elapsed, lo1, hi1))
            d2 = float(np.clip(search.center_s[1], lo2, hi2))
            # The other schedule at its own last durations (at first, the searched one's).
            o1, o2 = (d1, d2) if search.other_s is None else (
                float(np.clip(search.other_s[0] - elapsed, lo1, hi1)),
                float(np.clip(search.other_s[1], lo2, hi2)))
        else:
            search = DurationSearch(True, (0.0, 0.0), ((0.0, 0.0), (0.0, 0.0)))
            d1 = o1 = self.fixed_time_left(gait, t)
            d2 = o2 = m.step_duration_s
        # daqp alone first; Clarabel checks below what daqp does not settle.
        searched = self.solve_schedule(state, self.schedule_for(
            gait, t, d1, d2, foot, search.keep_stepping, direction=search.direction),
            d1, d2, clarabel=False)
        keep = searched if search.keep_stepping else self.solve_schedule(
            state, self.schedule_for(gait, t, o1, o2, foot, True),
            o1, o2, clarabel=False)
        side = search.direction
        if keep.solution.success:
            side = 1 if keep.landing_m(0) >= stance_x else -1
        stop = searched if not search.keep_stepping else self.solve_schedule(
            state, self.schedule_for(gait, t, o1, o2, foot, False, direction=side),
            o1, o2, clarabel=False)
        # Clarabel checks what daqp did not settle, the searched schedule first, as far
        # as the budget has room: the tick fails only if both are infeasible, and
        # neither wins only because the other was not settled (at the Fig 4 push's
        # last swing tick the two cost within 0.1 %). (`recheck` leaves a solved or
        # already checked candidate as it is.)
        if search.keep_stepping:
            keep, stop = self.recheck(keep), self.recheck(stop)
        else:
            stop = self.recheck(stop)
            keep = self.recheck(keep)
        keep_wins = self.second_length(keep) >= m.step_threshold_m and self.better(
            keep, stop)
        winner = keep if keep_wins else stop
        if not winner.solution.success:
            return keep if keep.solution.success else stop
        if not m.optimize_durations:
            return winner
        if keep_wins != search.keep_stepping:
            search = dataclasses.replace(self.new_search(
                gait, t, keep_wins, (o1 + elapsed, o2), direction=side),
                other_s=(d1 + elapsed, d2))
        elif not keep_wins:
            search = dataclasses.replace(search, direction=side)
        return self.iterate_durations(state, gait, t, foot, search, first=winner)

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
        stand = self.solve_schedule(state, self.schedule_for(gait, t, 1.0, 1.0, None),
                                    clarabel=False)
        foot = self.choose_swing_foot(feet_x, com, gait)
        # The probe: a first step of the nominal duration, every later one as long as
        # allowed (a point of the cold scan's second line). A plan whose second step
        # is as quick as the first commits the swing to a quick second step that a
        # few search points a tick do not undo in time; the long one leaves stopping
        # after this step open (the converged answer on the Fig 4 push is
        # D2 = 0.59 s). With fixed durations every step lasts step_duration_s.
        d = m.step_duration_s
        d2 = m.max_step_duration_s if m.optimize_durations else d
        probe = self.solve_schedule(state, self.schedule_for(gait, t, d, d2, foot), d, d2,
                                    clarabel=False)
        found_point = not math.isnan(stand.solution.violation)  # daqp had an answer

        def step_pays(c: Candidate) -> bool:
            return c.solution.success and self.first_length(c, feet_x) >= threshold

        if not stand.solution.success and not found_point and not probe.solution.success:
            # Neither settled in daqp's iterations, standing without even an answer:
            # at a push the step is the likely way out, so Clarabel checks it first.
            probe = self.recheck(probe)
        if not stand.solution.success and (found_point or not step_pays(probe)):
            stand = self.recheck(stand)
        if stand.solution.success:
            # Neither wins by default: a probe daqp did not settle is checked too.
            probe = self.recheck(probe)
        step = probe
        if m.optimize_durations and not (stand.solution.success and (
                self.first_length(probe, feet_x) < 0.5 * threshold
                or not self.better(probe, stand))):
            search = self.new_search(gait, t, True, (d, d2), cold=True)
            reserve = 1 if self.may_group(com, feet_x) else 0  # for the grouping step
            step = self.iterate_durations(state, gait, t, foot, search, first=probe,
                                          reserve=reserve) or probe
        if self.first_length(step, feet_x) >= threshold and self.better(step, stand):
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
            group = self.solve_schedule(state, self.schedule_for(
                gait, t, d, d, mover, False, fixed_landing_m=float(feet_x[1 - mover])),
                d, d)
            if group.solution.success:
                return group
        return stand if stand.solution.success else step

    def commit(self, gait: GaitState, t: float, chosen: Candidate) -> GaitState:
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
            grouping=first.fixed_landing_m is not None, search=chosen.search)

    # ---- plans ------------------------------------------------------------------------
    def assemble_plan(self, t: float, cand: Candidate, state: MeasuredState) -> BalancePlan:
        """The BalancePlan of a solved schedule, in absolute times."""
        sch, x, qp = cand.schedule, cand.solution.x, cand.qp
        assert qp is not None and x is not None, "assemble_plan needs a solved candidate"
        dt = sch.dt
        jc, jt = qp.jerks(x)
        # The piecewise-cubic motion the jerks define, at the nodes (the grid's
        # prediction matrices, kept by the builder).
        g = self.builder.grid_maps(sch.node_times_s, dt)
        com = (g.S @ np.asarray(state.com, float) + g.U @ jc).T
        trunk = (g.S @ np.asarray(state.trunk, float) + g.U @ jt).T
        kc, kt = cop_coefficients(self.body)
        cop = com[:, 0] - kc * com[:, 2] - kt * trunk[:, 2]
        rear, front = qp.support_bounds(x)
        lo = np.concatenate([rear[:1], rear])   # node k's support: its interval's
        hi = np.concatenate([front[:1], front])
        L = qp.layout
        steps = [PlannedStep(s.foot, t + s.liftoff_s, t + s.touchdown_s,
                             float(x[L.foot(j)])) for j, s in enumerate(sch.steps)]
        return BalancePlan(start_time_s=t, node_times_s=t + sch.node_times_s, com=com,
                           trunk=trunk, com_jerk=jc.copy(), trunk_jerk=jt.copy(),
                           cop=cop, support_min=lo, support_max=hi, steps=steps,
                           foot_positions_m=[float(state.feet[0, 0]),
                                             float(state.feet[1, 0])],
                           status=STATUS_OK, cost=float(cand.solution.cost))

    def resting_plan(self, t: float, com, trunk, feet_x,
                     status: str = STATUS_NOT_STARTED) -> BalancePlan:
        """A plan that holds the current state, never solved (cost NaN): the plan
        before the first tick (status "not_started") and the base of an unrecoverable
        tick's plan when no solved plan covers its time."""
        n = self.mpc.horizon_intervals
        times = t + self.mpc.period_s * np.arange(n + 1)
        c = integrate(np.asarray(com, float), np.zeros(n), np.diff(times))
        th = integrate(np.asarray(trunk, float), np.zeros(n), np.diff(times))
        kc, kt = cop_coefficients(self.body)
        cop = c[:, 0] - kc * c[:, 2] - kt * th[:, 2]
        lo = np.full(n + 1, min(feet_x) + self.body.heel_from_ankle_m)
        hi = np.full(n + 1, max(feet_x) + self.body.toe_from_ankle_m)
        return BalancePlan(t, times, c, th, np.zeros(n), np.zeros(n), cop, lo, hi, [],
                           [float(feet_x[0]), float(feet_x[1])], status=status)
