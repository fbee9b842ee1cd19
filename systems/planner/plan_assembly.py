"""Plan assembly: the BalancePlan a tick outputs, from its solved candidate or without.

Contract: `assemble_plan` turns a solved `Candidate` into the `BalancePlan` of its
schedule, in absolute times: the node states are the piecewise-cubic motion the QP's
jerks define (the grid's prediction matrices, `CondensedQpBuilder.grid_maps`), the
CoP (8) and the support bounds at the nodes, the planned steps. `resting_plan` is a
plan never solved (cost NaN) that holds the current state. `failed_tick_plan` is
the plan of a tick whose QPs failed: the last solved plan kept ("kept_last_plan")
while it covers the tick's time, else "unrecoverable". SI units throughout.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Optional

import numpy as np

from balance_mpc.models.lip_flywheel import cop_coefficients, integrate
from balance_mpc.models.parameters import BodyParameters, MpcParameters
from balance_mpc.systems.plan import (STATUS_KEPT_LAST_PLAN, STATUS_NOT_STARTED,
                                      STATUS_OK, STATUS_UNRECOVERABLE, BalancePlan,
                                      PlannedStep)
from balance_mpc.systems.planner.candidates import Candidate
from balance_mpc.systems.planner.condensed_qp import CondensedQpBuilder
from balance_mpc.systems.planner.supports import MeasuredState

_log = logging.getLogger("balance_mpc.planner")


def assemble_plan(body: BodyParameters, builder: CondensedQpBuilder, t: float,
                  cand: Candidate, state: MeasuredState) -> BalancePlan:
    """The BalancePlan of a solved schedule, in absolute times (`builder`: the one
    that built its QP, which keeps the grid's prediction matrices)."""
    sch, x, qp = cand.schedule, cand.solution.x, cand.qp
    assert qp is not None and x is not None, "assemble_plan needs a solved candidate"
    dt = sch.dt
    jc, jt = qp.jerks(x)
    # The piecewise-cubic motion the jerks define, at the nodes (the grid's
    # prediction matrices, kept by the builder).
    g = builder.grid_maps(sch.node_times_s, dt)
    com = (g.S @ np.asarray(state.com, float) + g.U @ jc).T
    trunk = (g.S @ np.asarray(state.trunk, float) + g.U @ jt).T
    kc, kt = cop_coefficients(body)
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


def resting_plan(body: BodyParameters, mpc: MpcParameters, t: float, com, trunk, feet_x,
                 status: str = STATUS_NOT_STARTED) -> BalancePlan:
    """A plan that holds the current state, never solved (cost NaN): the plan
    before the first tick (status "not_started") and the base of an unrecoverable
    tick's plan when no solved plan covers its time."""
    n = mpc.horizon_intervals
    times = t + mpc.period_s * np.arange(n + 1)
    c = integrate(np.asarray(com, float), np.zeros(n), np.diff(times))
    th = integrate(np.asarray(trunk, float), np.zeros(n), np.diff(times))
    kc, kt = cop_coefficients(body)
    cop = c[:, 0] - kc * c[:, 2] - kt * th[:, 2]
    lo = np.full(n + 1, min(feet_x) + body.heel_from_ankle_m)
    hi = np.full(n + 1, max(feet_x) + body.toe_from_ankle_m)
    return BalancePlan(t, times, c, th, np.zeros(n), np.zeros(n), cop, lo, hi, [],
                       [float(feet_x[0]), float(feet_x[1])], status=status)


def failed_tick_plan(body: BodyParameters, mpc: MpcParameters, t: float,
                     chosen: Optional[Candidate], last_plan: Optional[BalancePlan],
                     lost: str, com, trunk, feet_x, solve_time_s: float) -> BalancePlan:
    """The plan of a tick that solved no schedule, with its status and a log line.

    Only a plan that was solved (finite cost) is kept: the default plan before the
    first tick and the resting plan of an unrecoverable tick, cost NaN, never are.

    Args:
        body: body parameters.
        mpc: MPC options.
        t: time (s).
        chosen: the tick's failed candidate (None: the budget allowed no QP).
        last_plan: the previous plan.
        lost: `feasibility.reach_lost`'s sentence ("" when not certain).
        com, trunk: the measured [x, x', x''] of the CoM (m) and trunk (rad).
        feet_x: the feet's x (m), LEFT then RIGHT.
        solve_time_s: the tick's wall time (s).

    Returns:
        "unrecoverable" when `lost` says so or no solved plan covers t, else
        "kept_last_plan": the last solved plan (even past its end), else a resting
        plan, with the status and a message saying why.
    """
    why = chosen.solution.status if chosen is not None else "no feasible schedule"
    message = f"t = {t:.3f} s: no schedule is feasible ({why})"
    solved = last_plan if last_plan is not None and math.isfinite(last_plan.cost) else None
    status = STATUS_UNRECOVERABLE
    if lost:
        message += f"; {lost}"
    elif solved is not None and solved.end_time_s > t:
        status = STATUS_KEPT_LAST_PLAN
        message += "; keeping the last good plan"
    else:
        message += "; no solved plan covers this time"
    _log.warning("planner: %s", message)
    base = solved if solved is not None else resting_plan(body, mpc, t, com, trunk, feet_x)
    return dataclasses.replace(base, status=status, message=message,
                               solve_time_s=solve_time_s)
