"""One schedule's QP built and solved within the tick's budget of QP solves.

Contract: `CandidateSolver.solve_schedule(state, schedule)` returns a `Candidate`, the
schedule with its condensed QP (5)-(12) (`CondensedQpBuilder.build`) and its solution
(`DenseQpSolver.solve`: daqp, a failure believed only when a second check, a Farkas
certificate or Clarabel, agrees). Inside `CandidateSolver.tick()` every QP solve
counts against `MpcParameters.max_qps_per_tick` (a second check counting
`CLARABEL_QP_COST`): when the budget is spent a QP is not
even built and the candidate is a failure ("budget spent"); outside a tick, or with
the budget None, there is no limit. A schedule whose trunk bounds no motion can keep
(`trunk_bound_unreachable`) is a failure without a QP. `TickStats` counts a tick's
QPs and their time. `ScheduleSolves` is what the duration search and the decision
rule call: a `CandidateSolver`, or the planner core, which delegates to one (so that
a test may wrap its solves).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Iterator, Optional, Protocol

import numpy as np

from balance_mpc.models.parameters import CLARABEL_QP_COST, BodyParameters, MpcParameters
from balance_mpc.systems.planner.duration_search import DurationSearch
from balance_mpc.systems.planner.schedule import Schedule
from balance_mpc.systems.planner.condensed_qp import CondensedQpBuilder, PlannerQp
from balance_mpc.systems.planner.qp_solver import DenseQpSolver, QpSolution
from balance_mpc.systems.planner.supports import MeasuredState

_TRUNK_PRECHECK_MARGIN_RAD = 1e-4  # see trunk_bound_unreachable


@dataclass
class Candidate:
    """One solved schedule (qp is None when the trunk precheck turned it away
    unbuilt, or the budget was spent; its solution is then a failure).

    Attributes:
        d1: time left in the first step (s).
        d2: duration of the later steps (s).
        schedule: the schedule solved (as built: the build may delay a lift-off).
        qp: its condensed QP.
        solution: the QP's solution.
        search: the duration search to carry to the next tick, when one made it.
    """

    d1: float
    d2: float
    schedule: Schedule
    qp: Optional[PlannerQp]
    solution: QpSolution
    search: Optional[DurationSearch] = None

    @property
    def cost(self) -> float:
        """The optimal cost (21), inf for a failure."""
        return self.solution.cost if self.solution.success else math.inf

    def landing_m(self, j: int) -> float:
        """Where the schedule's step j lands in the solution (m); a solved candidate."""
        assert self.qp is not None and self.solution.x is not None, "not solved"
        return float(self.solution.x[self.qp.layout.foot(j)])


@dataclass
class TickStats:
    """What one tick cost: counts of QPs and their time.

    Attributes:
        qp_solves: QPs built and solved (daqp, then a second check when needed).
        clarabel_solves: how many of them took a second check (a Clarabel solve, or
            a Farkas certificate sought; `QpSolution.clarabel_solves`).
        certificates: how many of those a Farkas certificate settled.
        qp_time_s: solvers' wall time (s).
        build_time_s: QP building wall time (s).
        trunk_prechecks: schedules turned away unbuilt by the trunk bounds.
    """

    qp_solves: int = 0
    clarabel_solves: int = 0
    qp_time_s: float = 0.0
    build_time_s: float = 0.0
    trunk_prechecks: int = 0
    certificates: int = 0

    @property
    def budget_used(self) -> int:
        """The tick's count against `MpcParameters.max_qps_per_tick`."""
        return self.qp_solves + CLARABEL_QP_COST * self.clarabel_solves


def trunk_bound_unreachable(body: BodyParameters, mpc: MpcParameters, trunk,
                            dt) -> str:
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

    Args:
        body: body parameters.
        mpc: MPC options (`hip_strategy`).
        trunk: [theta, theta', theta''] (rad, rad/s, rad/s^2).
        dt: the grid's interval lengths (s).

    Returns:
        A sentence saying which bound is out of reach, or "".
    """
    if not mpc.hip_strategy:
        return ""
    a = body.hip_torque_max_Nm / body.trunk_inertia_kgm2
    th0, w0, al0 = float(trunk[0]), float(trunk[1]), float(trunk[2])
    dt = np.asarray(dt, float)
    d0 = float(dt[0])
    span = float(dt.sum()) - d0  # from node 1 to the last node
    for sign, bound in ((-1.0, body.theta_max_rad), (1.0, body.theta_min_rad)):
        jerk = (sign * a - al0) / d0
        th1 = th0 + w0 * d0 + al0 * d0**2 / 2 + jerk * d0**3 / 6
        w1 = w0 + al0 * d0 + jerk * d0**2 / 2
        # The extreme motion's theta is a parabola in the time after node 1; its
        # vertex over the whole span bounds its value at the nodes, so the nodes
        # need evaluating only when the vertex is past the bound.
        vertex = min(max(-w1 / (sign * a), 0.0), span)
        if -sign * (th1 + w1 * vertex + sign * a * vertex**2 / 2 - bound) \
                <= _TRUNK_PRECHECK_MARGIN_RAD:
            continue
        tau = np.cumsum(dt) - d0  # node k >= 1: time after the first node
        extreme = th1 + w1 * tau + sign * a * tau**2 / 2  # at nodes 1..n
        reached = float(extreme.min() if sign > 0 else extreme.max())
        if -sign * (reached - bound) > _TRUNK_PRECHECK_MARGIN_RAD:
            return (f"trunk bound unreachable: from theta = {th0:.3f} rad at "
                    f"{w0:.2f} rad/s, theta reaches {reached:.3f} rad at best "
                    f"(bound {bound:.3f} rad, |theta''| <= {a:.1f} rad/s^2)")
    return ""


class ScheduleSolves(Protocol):
    """Solves schedules within the tick's budget (see `CandidateSolver`)."""

    def solve_schedule(self, state: MeasuredState, schedule: Schedule, d1: float = 0.0,
                       d2: float = 0.0, verify_failure: bool = True,
                       clarabel: bool = True) -> Candidate: ...

    def recheck(self, cand: Candidate) -> Candidate: ...

    def budget_left(self) -> float: ...


class CandidateSolver:
    """Builds and solves schedules' QPs, counting them against the tick's budget.

    Args:
        body: body parameters.
        builder: the condensed QP builder.
        solver: the dense QP solver.
        mpc: MPC options (`max_qps_per_tick`, `hip_strategy`).
    """

    def __init__(self, body: BodyParameters, builder: CondensedQpBuilder,
                 solver: DenseQpSolver, mpc: MpcParameters):
        self.body, self.builder, self.solver, self.mpc = body, builder, solver, mpc
        self.stats = TickStats()
        self._budget: Optional[int] = None

    @contextlib.contextmanager
    def tick(self) -> Iterator[TickStats]:
        """One tick's accounting: `stats` starts afresh and, inside, QP solves count
        against `MpcParameters.max_qps_per_tick` (outside, e.g. in a scan of
        durations for a figure, there is no budget)."""
        self.stats = TickStats()
        self._budget = self.mpc.max_qps_per_tick
        try:
            yield self.stats
        finally:
            self._budget = None

    def budget_left(self) -> float:
        """QP solves left in this tick's budget (inf without a budget)."""
        cap = self._budget
        return math.inf if cap is None else cap - self.stats.budget_used

    def solve_schedule(self, state: MeasuredState, schedule: Schedule, d1: float = 0.0,
                       d2: float = 0.0, verify_failure: bool = True,
                       clarabel: bool = True) -> Candidate:
        """Builds and solves the QP of one schedule, within the tick's budget.

        A schedule whose trunk bounds cannot be kept (`trunk_bound_unreachable`) is
        infeasible whatever the steps: its QP is neither built nor solved (the
        Candidate's qp is None).

        With a budget (`MpcParameters.max_qps_per_tick`) a QP is not even built when
        the budget is spent (the candidate is a failure, "budget spent"), and a daqp
        failure gets its second check (`DenseQpSolver.solve`) only when the budget
        has room for it; else that answer is a failure, never a solution.
        `clarabel=False` leaves that check to a later `recheck`.

        Args:
            state: the measured state.
            schedule: the schedule to solve.
            d1: its time left in the first step (s), recorded in the Candidate.
            d2: its later steps' duration (s), recorded in the Candidate.
            verify_failure: a daqp failure gets the second check (budget allowing).
            clarabel: the second check may be made in this solve at all.

        Returns:
            The Candidate.
        """
        why = trunk_bound_unreachable(self.body, self.mpc, state.trunk, schedule.dt)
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
        self.stats.certificates += sol.certified_violation > 0.0
        self.stats.qp_time_s += sol.solve_time_s
        return Candidate(d1, d2, qp.schedule, qp, sol)  # build may delay a lift-off

    def recheck(self, cand: Candidate) -> Candidate:
        """The candidate with its daqp failure given the second check, if the budget
        allows (else unchanged)."""
        if cand.solution.success or cand.qp is None or cand.solution.clarabel_solves \
                or self.budget_left() < CLARABEL_QP_COST:
            return cand
        sol = self.solver.recheck(cand.qp, cand.schedule.key(), cand.solution)
        self.stats.clarabel_solves += sol.clarabel_solves
        self.stats.certificates += sol.certified_violation > 0.0
        self.stats.qp_time_s += sol.solve_time_s - cand.solution.solve_time_s
        return dataclasses.replace(cand, solution=sol)
