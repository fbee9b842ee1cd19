"""The planner's plain-Python core: measured state + gait -> QP(s) -> plan.

`BalanceMpcCore.plan()` is one tick of the MPC scheme, testable without a Simulator;
each step is a module of `systems/planner/`:

1. The gait (`planner.gait`): a swing whose touch-down time has passed has landed (if
   the plan stepped on, the next step lifts off there), and the feet_state's
   in_contact flags are read (`read_contacts`): a foot in the air is not support.
2. The decision (`planner.decisions`, one rule for every budget): in single support
   stepping on after the swing is compared with stopping after it; in double support
   a step now with standing, or a grouping step. A step shorter than
   `step_threshold_m`, or that does not lower the cost by `step_cost_margin`, is not
   taken.
3. The durations (`planner.durations`): the time left in the first step (D1) and the
   later steps' duration (D2) are optimised (section III) by one search, a coarse
   scan then Brent's method on each in turn, driven as far as the tick's budget of QP
   solves goes (`MpcParameters.max_qps_per_tick`, 4 by default, a second check
   counting `CLARABEL_QP_COST`) and carried from tick to tick in the gait state; with
   no budget (None) every search ends in its tick: the converged search, which
   `systems/planner/step_timing_reference.py` checks against Ipopt.
4. Each schedule's QP (`planner.candidates`) is the condensed QP (5)-(12), solved by
   daqp, an infeasibility believed only when a second check (a Farkas certificate,
   else Clarabel) agrees, within the budget.
5. The plan (`planner.plan_assembly`) of the chosen candidate; a tick whose QPs all
   fail keeps the last solved plan ("kept_last_plan"), flags it and logs a line, or is
   "unrecoverable" when a bound that holds for every schedule (`planner.feasibility
   .reach_lost`) shows the CoM leaving the legs' reach before a foot can land, or no
   solved plan covers its time.
"""

from __future__ import annotations

import time
from typing import ContextManager, Optional, Tuple

import numpy as np

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.planner.duration_search import DurationSearch
from balance_mpc.systems.planner.sparse_qp import MpcProblem
from balance_mpc.systems.planner.schedule import Schedule
from balance_mpc.systems.plan import STATUS_NOT_STARTED, BalancePlan
from balance_mpc.systems.planner import gait as gait_rules
from balance_mpc.systems.planner.candidates import (Candidate, CandidateSolver, TickStats,
                                                    trunk_bound_unreachable)
from balance_mpc.systems.planner.condensed_qp import CondensedQpBuilder
from balance_mpc.systems.planner.decisions import DecisionRule
from balance_mpc.systems.planner.durations import DurationSearcher, duration_bounds
from balance_mpc.systems.planner.feasibility import reach_lost
from balance_mpc.systems.planner.gait import DOUBLE_SUPPORT, GaitState
from balance_mpc.systems.planner.plan_assembly import (assemble_plan, failed_tick_plan,
                                                       resting_plan)
from balance_mpc.systems.planner.qp_solver import DenseQpSolver
from balance_mpc.systems.planner.supports import MeasuredState

__all__ = ["BalanceMpcCore", "Candidate", "DOUBLE_SUPPORT", "DurationSearch",
           "GaitState", "TickStats"]

class BalanceMpcCore:
    """One MPC tick at a time, from measured state to plan.

    The parts, each a `systems/planner/` module: `candidates` (QPs within the tick's
    budget), `searcher` (the duration search), `rule` (the decision rule); the
    methods below delegate to them and to the gait and plan functions, and the
    search and the rule call back through them.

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
        self.solver = DenseQpSolver(sparse_form=self.problem.build)
        self.candidates = CandidateSolver(body, self.builder, self.solver, mpc)
        # The search and the rule solve through this core's methods (ScheduleSolves,
        # DurationSearches), which delegate: one place where a tick's calls pass.
        self.searcher = DurationSearcher(self, mpc)
        self.rule = DecisionRule(self, self, mpc)

    # ---- one tick ---------------------------------------------------------------------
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
        elapsed = time.perf_counter() - start
        if chosen is None or not chosen.solution.success:
            return failed_tick_plan(self.body, self.mpc, t, chosen, last_plan,
                                    self.reach_lost(state, gait, t), com, trunk, f[:, 0],
                                    elapsed), gait
        plan = self.assemble_plan(t, chosen, state)
        plan.solve_time_s = elapsed
        plan.message = ""
        return plan, self.commit(gait, t, chosen)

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

    # ---- the parts, by concept ----------------------------------------------------------
    @property
    def stats(self) -> TickStats:
        """What the last (or current) tick cost (`CandidateSolver.stats`)."""
        return self.candidates.stats

    def tick(self) -> ContextManager[TickStats]:
        """A context: one tick's accounting against the budget (`CandidateSolver.tick`)."""
        return self.candidates.tick()

    def budget_left(self) -> float:
        """QP solves left in this tick's budget (`CandidateSolver.budget_left`)."""
        return self.candidates.budget_left()

    def schedule_for(self, gait: GaitState, t: float, d1: float, d2: float,
                     first_foot: Optional[int], keep_stepping: bool = True,
                     fixed_landing_m: Optional[float] = None,
                     direction: int = 1) -> Schedule:
        """The schedule for the gait at t (`planner.gait.schedule_for`)."""
        return gait_rules.schedule_for(self.mpc, gait, t, d1, d2, first_foot,
                                       keep_stepping, fixed_landing_m, direction)

    def solve_schedule(self, state: MeasuredState, schedule: Schedule, d1: float = 0.0,
                       d2: float = 0.0, verify_failure: bool = True,
                       clarabel: bool = True) -> Candidate:
        """One schedule's QP within the budget (`CandidateSolver.solve_schedule`)."""
        return self.candidates.solve_schedule(state, schedule, d1, d2, verify_failure,
                                              clarabel)

    def recheck(self, cand: Candidate) -> Candidate:
        """A daqp failure given its second check (`CandidateSolver.recheck`)."""
        return self.candidates.recheck(cand)

    def trunk_bound_unreachable(self, trunk, dt) -> str:
        """Why no trunk motion keeps (13)-(14) (`candidates.trunk_bound_unreachable`)."""
        return trunk_bound_unreachable(self.body, self.mpc, trunk, dt)

    def reach_lost(self, state: MeasuredState, gait: GaitState, t: float) -> str:
        """Why no schedule keeps the CoM in reach (`feasibility.reach_lost`)."""
        return reach_lost(self.body, self.mpc, state, gait, t)

    def duration_bounds(self, gait: GaitState, t: float):
        """Bounds on (D1 left, D2) (s) (`durations.duration_bounds`)."""
        return duration_bounds(self.mpc, gait, t)

    def new_search(self, gait: GaitState, t: float, keep_stepping: bool,
                   center_s: Tuple[float, float], cold: bool = False,
                   direction: int = 1) -> DurationSearch:
        """A duration search made at t (`DurationSearcher.new_search`)."""
        return self.searcher.new_search(gait, t, keep_stepping, center_s, cold, direction)

    def iterate_durations(self, state: MeasuredState, gait: GaitState, t: float,
                          first_foot: int, search: DurationSearch,
                          first: Optional[Candidate] = None,
                          reserve: int = 0) -> Optional[Candidate]:
        """One tick of the duration search (`DurationSearcher.iterate_durations`)."""
        return self.searcher.iterate_durations(state, gait, t, first_foot, search,
                                               first, reserve)

    def decide(self, state: MeasuredState, gait: GaitState, t: float, com: np.ndarray,
               feet_x: np.ndarray) -> Optional[Candidate]:
        """This tick's candidate (`DecisionRule.decide`)."""
        return self.rule.decide(state, gait, t, com, feet_x)

    def advance_gait(self, gait: GaitState, t: float) -> GaitState:
        """The gait at time t (`planner.gait.advance_gait`)."""
        return gait_rules.advance_gait(gait, t)

    def read_contacts(self, gait: GaitState, t: float, feet: np.ndarray) -> GaitState:
        """The gait with the in_contact flags read (`planner.gait.read_contacts`)."""
        return gait_rules.read_contacts(gait, t, feet, self.mpc.step_duration_s)

    def choose_swing_foot(self, feet_x: np.ndarray, com: np.ndarray,
                          gait: GaitState) -> int:
        """The foot of a step from double support (`planner.gait.choose_swing_foot`)."""
        return gait_rules.choose_swing_foot(feet_x, com, gait, self.mpc.step_threshold_m)

    def commit(self, gait: GaitState, t: float, chosen: Candidate) -> GaitState:
        """The gait after executing `chosen` from t (`planner.gait.commit`)."""
        return gait_rules.commit(gait, t, chosen)

    def assemble_plan(self, t: float, cand: Candidate, state: MeasuredState) -> BalancePlan:
        """The BalancePlan of a solved candidate (`plan_assembly.assemble_plan`)."""
        return assemble_plan(self.body, self.builder, t, cand, state)

    def resting_plan(self, t: float, com, trunk, feet_x,
                     status: str = STATUS_NOT_STARTED) -> BalancePlan:
        """A plan holding the current state (`plan_assembly.resting_plan`)."""
        return resting_plan(self.body, self.mpc, t, com, trunk, feet_x, status)
