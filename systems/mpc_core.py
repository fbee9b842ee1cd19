"""The planner's plain-Python core: measured state + gait -> QP(s) -> plan.

`BalanceMpcCore.plan()` is one tick of the MPC scheme, testable without a Simulator:

1. The gait state (which foot swings, since when, until when) is advanced: a swing whose
   touch-down time has passed has landed.
2. In single support the step in progress continues; the time it has left (D1) and the
   duration of the next steps (D2) are optimised (section III), or fixed.
3. In double support the planner considers a step now. If the optimal first step is
   shorter than `step_threshold_m`, no step is taken and the standing schedule (both feet
   on the ground) is used instead.
4. The durations are found by the production path: a bounded 1-D search on each duration
   in turn (Brent's method), each evaluation a warm-started OSQP solve of the QP for
   those durations. `systems/step_timing_reference.py` solves the same nonlinear
   problem with Ipopt, for checking.
5. A tick whose QP cannot be solved keeps the last good plan, flags it and logs a line;
   when no schedule is feasible (checked with a second solver) the state is reported as
   unrecoverable.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
from scipy.optimize import minimize_scalar

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.lip_flywheel import cop_coefficients, integrate
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.mpc_problem import LANDING_FREEZE_S, MeasuredState, MpcProblem, Qp
from balance_mpc.systems.mpc_schedule import Schedule, build_schedule
from balance_mpc.systems.plan import (LEFT, RIGHT, STATUS_KEPT_LAST_PLAN, STATUS_OK,
                                      STATUS_UNRECOVERABLE, BalancePlan, PlannedStep)
from balance_mpc.systems.qp_solver import QpSolution, QpSolverCache

_log = logging.getLogger("balance_mpc.planner")

DOUBLE_SUPPORT = -1
_INFEASIBLE_COST = 1e9
_WARM_BRACKET_S = 0.04  # half-width of the warm duration search around the last optimum
_TRUNK_PRECHECK_MARGIN_RAD = 1e-4  # see BalanceMpcCore.trunk_bound_unreachable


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
        durations_s: the last optimal (D1 as a total step duration, D2) (s), the warm
            start of the duration search.
        keep_stepping: whether the other foot lifts off when this swing lands.
        next_target_m: where that next step is planned to land (m).
        grouping: whether the swing in progress is the final grouping step.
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


@dataclass
class Candidate:
    """One solved schedule (qp is None when the trunk precheck turned it away
    unbuilt; its solution is then a failure)."""

    d1: float
    d2: float
    schedule: Schedule
    qp: Optional[Qp]
    solution: QpSolution

    @property
    def cost(self) -> float:
        return self.solution.cost if self.solution.success else math.inf


@dataclass
class TickStats:
    """What one tick cost: counts of QPs and their time."""

    qp_solves: int = 0
    qp_time_s: float = 0.0
    build_time_s: float = 0.0
    trunk_prechecks: int = 0  # schedules turned away unbuilt by the trunk bounds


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
        self.problem = MpcProblem(body, weights, mpc)
        self.solvers = QpSolverCache()
        self.stats = TickStats()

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

    def solve_schedule(self, state: MeasuredState, schedule: Schedule, d1=0.0, d2=0.0,
                       verify_failure: bool = True) -> Candidate:
        """Builds and solves the QP of one schedule.

        A schedule whose trunk bounds cannot be kept (`trunk_bound_unreachable`) is
        infeasible whatever the steps: its QP is neither built nor solved (the
        Candidate's qp is None)."""
        why = self.trunk_bound_unreachable(state.trunk, schedule.dt)
        if why:
            self.stats.trunk_prechecks += 1
            return Candidate(d1, d2, schedule, None, QpSolution(
                False, None, math.inf, "trunk precheck", why, 0, 0.0))
        start = time.perf_counter()
        qp = self.problem.build(state, schedule)
        self.stats.build_time_s += time.perf_counter() - start
        sol = self.solvers.solve(qp, schedule.key(), verify_failure=verify_failure)
        self.stats.qp_solves += 1
        self.stats.qp_time_s += sol.solve_time_s
        return Candidate(d1, d2, schedule, qp, sol)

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

    def optimize_durations(self, state: MeasuredState, gait: GaitState, t: float,
                           first_foot: int, guess: Optional[Tuple[float, float]] = None,
                           cold_scan: bool = False, keep_stepping: bool = True,
                           direction: int = 1) -> Candidate:
        """The production path: Brent's method on D1 then D2 then D1, warm-started QPs.

        Args:
            state: measured state.
            gait: gait state (after advancing it to t).
            t: time (s).
            first_foot: the foot of the first step.
            guess: starting (d1_left, d2) (s); defaults to the gait's last optimum.
            cold_scan: first scan a coarse grid of equal durations to find the basin
                (used when there is no previous optimum to start from).
            keep_stepping: the schedule keeps stepping after the first step (else D2
                plays no part and only D1 is searched).
            direction: side of a last step (see build_schedule).

        Returns:
            The best Candidate found.
        """
        (lo1, hi1), (lo2, hi2) = self.duration_bounds(gait, t)
        tol = self.mpc.duration_tolerance_s
        cache = {}

        def evaluate(d1, d2) -> Candidate:
            k = (round(d1, 9), round(d2, 9))
            if k not in cache:
                sch = self.schedule_for(gait, t, d1, d2, first_foot, keep_stepping,
                                        direction=direction)
                # A failed OSQP solve is re-checked (Clarabel) even inside the search:
                # taken as infeasible, a spurious failure steers it to a wrong basin.
                # (So the search's answer needs no second check.)
                cache[k] = self.solve_schedule(state, sch, d1, d2, verify_failure=True)
            return cache[k]

        def value(d1, d2) -> float:
            c = evaluate(d1, d2).cost
            # The 1e-9/s term only breaks ties (a swing whose timing does not matter
            # lands sooner); it is far below the QP's accuracy.
            return (c if math.isfinite(c) else _INFEASIBLE_COST) + 1e-9 * d1

        if guess is None:
            elapsed = t - gait.liftoff_time_s if gait.swing_foot != DOUBLE_SUPPORT else 0
            guess = (gait.durations_s[0] - elapsed, gait.durations_s[1])
        d1 = float(np.clip(guess[0], lo1, hi1))
        d2 = float(np.clip(guess[1], lo2, hi2))
        half = _WARM_BRACKET_S
        starts = [(d1, d2)]
        if cold_scan:
            # Two lines of a coarse grid: equal durations, and every later step as long
            # as allowed (a quick first step then slow ones is a basin of its own). The
            # search runs from the best point of each line; the better result wins.
            grid = np.linspace(lo2, hi2, 8)
            lines = [[(float(np.clip(g, lo1, hi1)), float(g)) for g in grid]]
            if keep_stepping:
                lines.append([(float(np.clip(g, lo1, hi1)), float(hi2)) for g in grid])
            starts = [min(line, key=lambda p: value(*p)) for line in lines]
            half = grid[1] - grid[0]  # the basin is within one grid spacing
        else:
            # Warm (real-time iteration): the optimum moves little in one tick, so one
            # Newton step per duration from a 3-point parabola (about 6 QPs) tracks it;
            # the bracketed search below is the fallback when the step is too long.
            stepped = self._newton_durations(value, d1, d2, (lo1, hi1), (lo2, hi2),
                                             keep_stepping)
            if stepped is not None:
                return evaluate(*stepped)
        # Brent in a bracket around each start (a scan's best point, or the last
        # tick's optimum), widened to the whole range when the optimum lands on the
        # bracket's edge; D1, D2 (and D1 again after a scan).
        sweeps = ((0, 1, 0) if cold_scan else (0, 1)) if keep_stepping else (0,)
        results = []
        for d1, d2 in dict.fromkeys(starts):
            for coordinate in sweeps:
                lo, hi = (lo1, hi1) if coordinate == 0 else (lo2, hi2)
                current = d1 if coordinate == 0 else d2
                f = (lambda x: value(x, d2)) if coordinate == 0 else \
                    (lambda x: value(d1, x))
                for width in (half, None):
                    a_, b_ = (lo, hi) if width is None else (max(lo, current - width),
                                                           min(hi, current + width))
                    if b_ - a_ < tol:
                        break
                    res = minimize_scalar(f, bounds=(a_, b_), method="bounded",
                                          options=dict(xatol=tol))
                    # Brent can miss an optimum on a bound: compare with the start.
                    x = float(min([(f(res.x), res.x), (f(current), current)])[1])
                    on_edge = (x - a_ < 2 * tol and a_ > lo) or \
                        (b_ - x < 2 * tol and b_ < hi)
                    current = x
                    if not on_edge:
                        break
                if coordinate == 0:
                    d1 = current
                else:
                    d2 = current
            results.append((value(d1, d2), d1, d2))
        _, d1, d2 = min(results)
        return evaluate(d1, d2)

    @staticmethod
    def _newton_durations(value, d1, d2, b1, b2, both: bool, h: float = 0.01,
                          max_step: float = 0.03):
        """One safeguarded Newton step on each duration, or None to fall back.

        The optimal cost at x - h, x, x + h (clipped to the bounds) defines a parabola;
        where it is convex the step goes to its vertex, projected onto the bounds, else
        to the better neighbour. The best point evaluated is returned; None when the
        step is longer than max_step (the optimum moved far: a bracketed search should
        find it) or a point is infeasible.
        """
        f0 = value(d1, d2)
        if f0 >= _INFEASIBLE_COST:
            return None
        point, best_f = [d1, d2], f0
        for k, (lo, hi) in enumerate((b1, b2) if both else (b1,)):
            x = point[k]
            if hi - lo < 2 * h:
                continue
            # Three points h apart around x, shifted inside the bounds at a bound.
            xm = float(np.clip(x - h, lo, hi - 2 * h))
            xc, xp = xm + h, xm + 2 * h
            args = lambda v: (v, point[1]) if k == 0 else (point[0], v)
            fm, fc, fp = value(*args(xm)), value(*args(xc)), value(*args(xp))
            if max(fm, fc, fp) >= _INFEASIBLE_COST:
                return None
            # The parabola through them: convex -> its vertex, projected onto the
            # bounds; flat or concave -> the best of the three.
            curvature = (fp - 2 * fc + fm) / h**2
            if curvature > 1e-9:
                slope = (fp - fm) / (2 * h)  # at xc
                x_new = float(np.clip(xc - slope / curvature, lo, hi))
                if abs(x_new - x) > max_step:
                    return None  # far, and not against a bound: search instead
            else:
                x_new = min(((fm, xm), (fc, xc), (fp, xp)))[1]
            f_new = value(*args(x_new))
            for xv, fv in ((x_new, f_new), (xm, fm), (xc, fc), (xp, fp)):
                if fv < best_f:
                    best_f, point[k] = fv, xv
        return tuple(point)

    def solve_step(self, state: MeasuredState, gait: GaitState, t: float,
                   first_foot: int, cold: bool, keep_stepping: bool = True,
                   direction: int = 1) -> Candidate:
        """A stepping schedule, with optimised or fixed durations."""
        m = self.mpc
        if m.optimize_durations:
            return self.optimize_durations(state, gait, t, first_foot, cold_scan=cold,
                                           keep_stepping=keep_stepping,
                                           direction=direction)
        d1 = self.fixed_time_left(gait, t)
        sch = self.schedule_for(gait, t, d1, m.step_duration_s, first_foot, keep_stepping,
                                direction=direction)
        return self.solve_schedule(state, sch, d1, m.step_duration_s)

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
        return abs(cand.solution.x[cand.qp.layout.foot(0)] - feet_x[foot])

    def second_length(self, cand: Candidate) -> float:
        """Length of the step after the first (m); 0 when the schedule stops."""
        if not cand.solution.success:
            return math.inf
        if len(cand.schedule.steps) < 2 or not cand.schedule.keep_stepping:
            return 0.0
        L, x = cand.qp.layout, cand.solution.x
        s1 = cand.schedule.steps[1]
        start = cand.qp.state.feet[s1.foot, 0] if s1.previous_step is None \
            else x[L.foot(s1.previous_step)]
        return abs(x[L.foot(1)] - start)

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
                    keep_stepping=False, grouping=False)
            else:
                gait = dataclasses.replace(gait, swing_foot=DOUBLE_SUPPORT,
                                           next_swing_foot=1 - gait.swing_foot,
                                           grouping=False, keep_stepping=False)
        return gait

    def plan(self, t: float, com, trunk, feet, gait: GaitState,
             last_plan: Optional[BalancePlan] = None) -> Tuple[BalancePlan, GaitState]:
        """One tick.

        Args:
            t: time (s).
            com: [c, c', c''] (m, m/s, m/s^2).
            trunk: [theta, theta', theta''] (rad, rad/s, rad/s^2).
            feet: 8 values, [x, x', x'', in_contact] for LEFT then RIGHT (m, m/s, m/s^2).
            gait: the gait state of the previous tick.
            last_plan: the previous plan, kept when this tick fails.

        Returns:
            (plan, gait state to keep).
        """
        self.check_inputs(t, com, trunk, feet)
        start = time.perf_counter()
        self.stats = TickStats()
        com = np.asarray(com, float)
        trunk = np.asarray(trunk, float)
        f = np.asarray(feet, float).reshape(2, 4)
        gait = self.advance_gait(gait, t)
        in_swing = gait.swing_foot != DOUBLE_SUPPORT
        state = MeasuredState(com=com, trunk=trunk, feet=f[:, :3].copy(),
                              swing_target_m=gait.target_m if in_swing else None)
        if not self.mpc.hip_strategy:
            state.trunk = np.zeros(3)
        chosen = self.decide(state, gait, t, com, f[:, 0])
        message = ""
        elapsed = time.perf_counter() - start
        if chosen is None or not chosen.solution.success:
            status = STATUS_UNRECOVERABLE
            why = chosen.solution.status if chosen is not None else "no feasible schedule"
            message = f"t = {t:.3f} s: no schedule is feasible ({why})"
            if last_plan is not None and last_plan.end_time_s > t:
                status = STATUS_KEPT_LAST_PLAN
                message += "; keeping the last good plan"
            _log.warning("planner: %s", message)
            base = last_plan if last_plan is not None else self.resting_plan(t, com, trunk,
                                                                             f[:, 0])
            return (dataclasses.replace(base, status=status, message=message,
                                        solve_time_s=elapsed), gait)
        plan = self.assemble_plan(t, chosen, state)
        plan.solve_time_s = elapsed
        plan.message = message
        new_gait = self.commit(gait, t, chosen)
        return plan, new_gait

    def decide(self, state: MeasuredState, gait: GaitState, t: float, com: np.ndarray,
               feet_x: np.ndarray) -> Optional[Candidate]:
        """Chooses and solves this tick's schedule.

        A step is taken, or stepping goes on after the swing in progress, only if it is
        at least `step_threshold_m` long and lowers the optimal cost by more than the
        fraction `step_cost_margin` (or if not stepping is infeasible).
        """
        m = self.mpc
        threshold, margin = m.step_threshold_m, m.step_cost_margin

        def better(a: Candidate, b: Candidate) -> bool:
            return a.solution.success and (not b.solution.success
                                           or a.cost < b.cost * (1.0 - margin))

        if gait.swing_foot != DOUBLE_SUPPORT:
            stance_x = feet_x[1 - gait.swing_foot]
            if gait.grouping:
                d1 = max(1e-3, gait.touchdown_time_s - t)  # a grouping step keeps its time
                return self.solve_schedule(state, self.schedule_for(
                    gait, t, d1, d1, gait.swing_foot, False,
                    fixed_landing_m=float(stance_x)), d1, d1)
            keep = self.solve_step(state, gait, t, gait.swing_foot, cold=False)
            side = 1
            if keep.solution.success:
                side = 1 if keep.solution.x[keep.qp.layout.foot(0)] >= stance_x else -1
            # Stopping after this step, first at the same landing time: if even that
            # beats stepping on, or stepping on is not worth it, optimise its timing.
            stop = self.solve_schedule(state, self.schedule_for(
                gait, t, keep.d1 or self.fixed_time_left(gait, t), keep.d2 or 0.3,
                gait.swing_foot, False, direction=side), keep.d1, keep.d2)
            if self.second_length(keep) >= threshold and better(keep, stop):
                return keep
            if m.optimize_durations:
                optimised = self.solve_step(state, gait, t, gait.swing_foot, cold=False,
                                            keep_stepping=False, direction=side)
                if optimised.solution.success and (not stop.solution.success
                                                   or optimised.cost <= stop.cost):
                    stop = optimised
            return stop if stop.solution.success else keep
        stand = self.standing(state, gait, t)
        if not m.stepping:
            return stand
        foot = self.choose_swing_foot(feet_x, com, gait)
        step = None
        if m.optimize_durations:
            # A cheap first look with the nominal duration: a step that does not pay
            # then is not searched for.
            d = m.step_duration_s
            probe = self.solve_schedule(state, self.schedule_for(gait, t, d, d, foot), d, d)
            if stand.solution.success and (self.first_length(probe, feet_x)
                                           < 0.5 * threshold or not better(probe, stand)):
                step = probe
        if step is None:
            step = self.solve_step(state, gait, t, foot, cold=True)
        if self.first_length(step, feet_x) >= threshold and better(step, stand):
            return step
        apart = abs(feet_x[0] - feet_x[1]) >= threshold
        if apart and abs(com[1]) < 0.1:
            # The end of a recovery: the foot farther from the CoM joins the other.
            mover = int(np.argmax(np.abs(feet_x - com[0])))
            d = m.step_duration_s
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
        L, x = chosen.qp.layout, chosen.solution.x
        liftoff = gait.liftoff_time_s if in_swing else t
        total1 = t + first.touchdown_s - liftoff
        keep = chosen.schedule.keep_stepping and len(steps) > 1
        return dataclasses.replace(
            gait, swing_foot=first.foot, liftoff_time_s=liftoff,
            touchdown_time_s=t + first.touchdown_s, target_m=float(x[L.foot(0)]),
            # A plan that stops has no D2 of its own: keep the last one as the guess.
            durations_s=(total1, chosen.d2 if keep and chosen.d2 > 0
                         else gait.durations_s[1]),
            keep_stepping=keep, next_target_m=float(x[L.foot(1)]) if keep else 0.0,
            grouping=first.fixed_landing_m is not None)

    # ---- plans ------------------------------------------------------------------------
    def assemble_plan(self, t: float, cand: Candidate, state: MeasuredState) -> BalancePlan:
        """The BalancePlan of a solved schedule, in absolute times."""
        sch, x, L = cand.schedule, cand.solution.x, cand.qp.layout
        n = sch.n
        dt = sch.dt
        jc, jt = x[L.jerk(np.arange(n), 0)], x[L.jerk(np.arange(n), 1)]
        # Re-integrated from the jerks, so that the plan is exactly the piecewise-cubic
        # motion its jerks define (the QP's node states agree to solver accuracy).
        com = integrate(state.com, jc, dt)
        trunk = integrate(state.trunk, jt, dt)
        kc, kt = cop_coefficients(self.body)
        cop = com[:, 0] - kc * com[:, 2] - kt * trunk[:, 2]
        qp = cand.qp
        lo = np.full(n + 1, np.nan)
        hi = np.full(n + 1, np.nan)
        ax = qp.constraint_values(x)
        for name, a, b in qp.row_names:
            if name == "cop_rear":
                lo[1:] = cop[1:] - (ax[a:b] - qp.l[a:b])
            elif name == "cop_front":
                hi[1:] = cop[1:] + (qp.u[a:b] - ax[a:b])
        lo[0], hi[0] = lo[1], hi[1]
        steps = [PlannedStep(s.foot, t + s.liftoff_s, t + s.touchdown_s,
                             float(x[L.foot(j)])) for j, s in enumerate(sch.steps)]
        return BalancePlan(start_time_s=t, node_times_s=t + sch.node_times_s, com=com,
                           trunk=trunk, com_jerk=jc.copy(), trunk_jerk=jt.copy(),
                           cop=cop, support_min=lo, support_max=hi, steps=steps,
                           foot_positions_m=[float(state.feet[0, 0]),
                                             float(state.feet[1, 0])],
                           status=STATUS_OK, cost=float(cand.solution.cost))

    def resting_plan(self, t: float, com, trunk, feet_x) -> BalancePlan:
        """A plan that holds the current state (used before any plan could be made)."""
        n = self.mpc.horizon_intervals
        times = t + self.mpc.period_s * np.arange(n + 1)
        c = integrate(np.asarray(com, float), np.zeros(n), np.diff(times))
        th = integrate(np.asarray(trunk, float), np.zeros(n), np.diff(times))
        kc, kt = cop_coefficients(self.body)
        cop = c[:, 0] - kc * c[:, 2] - kt * th[:, 2]
        lo = np.full(n + 1, min(feet_x) + self.body.heel_from_ankle_m)
        hi = np.full(n + 1, max(feet_x) + self.body.toe_from_ankle_m)
        return BalancePlan(t, times, c, th, np.zeros(n), np.zeros(n), cop, lo, hi, [],
                           [float(feet_x[0]), float(feet_x[1])])
