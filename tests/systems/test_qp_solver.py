"""The QP workspace: what it accepts from OSQP is the optimum, to stated tolerances."""

import numpy as np
import pytest

from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.mpc_core import BalanceMpcCore, GaitState
from balance_mpc.systems.mpc_problem import MeasuredState
from balance_mpc.systems.plan import RIGHT
from balance_mpc.systems.qp_solver import QpSolverCache
from balance_mpc.systems.step_timing_reference import exact_qp_solution

B = BodyParameters()
X0 = B.standing_com_from_ankle_m
FEET = np.array([0, 0, 0, 1, 0, 0, 0, 1.0])


def clarabel_reference(qp):
    """Clarabel with its default settings on a MathematicalProgram of its own."""
    cost, x = exact_qp_solution(qp)
    assert x is not None, "Clarabel did not solve the QP"
    return cost, x


def planner_qps(core):
    """Every (qp, solution) the planner solves on the first ticks of a push recovery:
    a cold duration search from double support, then warm searches in single support."""
    solved = []
    solve = core.solvers.solve

    def recording(qp, key, **kwargs):
        sol = solve(qp, key, **kwargs)
        solved.append((qp, sol))
        return sol

    core.solvers.solve = recording
    gait, t = GaitState(), 0.0
    com = np.array([X0, 0.9, 0.0])
    for _ in range(3):
        plan, gait = core.plan(t, com, np.zeros(3), FEET, gait)
        t += core.mpc.period_s
        com = plan.com_at(t)
    return solved


def test_accepted_osqp_solutions_are_optimal():
    """Every solution the workspace accepts from OSQP on the planner's QPs (a cold and
    two warm duration searches) has Clarabel's optimal cost to 1e-7 (relative, with
    Clarabel at its default 1e-8 tolerances), meets every constraint to 1e-6 in
    physical units (m, m/s, m/s^2, N m), and is at Clarabel's minimiser to 1e-4 m in
    the step positions. (The converged search, no budget of QPs per tick: it solves
    more QPs of the same kinds than the real-time iteration.)"""
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters(max_qps_per_tick=None))
    solved = planner_qps(core)
    accepted = [(qp, s) for qp, s in solved if s.success and s.solver == "osqp"]
    assert len(accepted) >= 10
    for qp, sol in accepted:
        cost, x = clarabel_reference(qp)
        assert sol.cost == pytest.approx(cost, rel=1e-7, abs=1e-9)
        assert qp.cost(sol.x) == pytest.approx(sol.cost, rel=1e-12)
        assert qp.max_violation(sol.x) <= 1e-6
        feet = qp.layout.foot(np.arange(qp.layout.M))
        np.testing.assert_allclose(sol.x[feet], x[feet], atol=1e-4)


def test_accepted_solutions_meet_the_kkt_conditions():
    """An accepted OSQP solution meets the KKT conditions with OSQP's multipliers
    (stationarity and the complementarity gap below 1e-8), and a perturbed one does
    not: the check that turns inexact polished solutions away can tell them apart."""
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters(max_qps_per_tick=None))
    sch = core.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT)
    state = MeasuredState(com=np.array([X0, 0.6, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    cand = core.solve_schedule(state, sch)
    assert cand.solution.solver == "osqp" and cand.solution.success
    ws = core.solvers.workspace(sch.key(), cand.qp.pattern)
    stationarity, gap = ws.kkt_residuals(cand.solution.x, ws.warm.y)
    assert stationarity <= 1e-8 and abs(gap) <= 1e-8 * max(1.0, cand.solution.cost)
    x = cand.solution.x.copy()
    x[cand.qp.layout.foot(0)] += 1e-3
    assert max(ws.kkt_residuals(x, ws.warm.y)[0], ws.scaled_violation(x)) > 1e-6


def test_failures_and_rejections_go_to_clarabel():
    """A QP OSQP cannot settle (here: 3 iterations allowed) is solved by Clarabel, with
    the same optimum; an infeasible one is reported as failed by both."""
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters())
    sch = core.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT)
    state = MeasuredState(com=np.array([X0, 0.6, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    qp = core.problem.build(state, sch)
    cache = QpSolverCache()
    ws = cache.workspace(sch.key(), qp.pattern)
    ws.set_qp(qp)
    ws.solve_osqp()
    ws._osqp.update_settings(max_iter=3)
    sol = cache.solve(qp, sch.key(), warm_start=np.zeros(qp.num_variables))
    assert sol.success and sol.solver == "clarabel"
    assert sol.cost == pytest.approx(clarabel_reference(qp)[0], rel=1e-7)
    far = MeasuredState(com=np.array([1.0, 3.0, 0.0]), trunk=np.zeros(3),
                        feet=np.zeros((2, 3)))
    standing = core.schedule_for(GaitState(), 0.0, 1.0, 1.0, None)
    bad = core.problem.build(far, standing)
    fail = cache.solve(bad, standing.key())
    assert not fail.success and "clarabel" in fail.status


def test_direct_clarabel_agrees_with_drakes():
    """Clarabel called directly (`solve_clarabel`, the real-time iteration's second
    solver) gives the verdicts and optima of Clarabel through Drake (the converged
    search's) on the planner's QPs of a push recovery, and on an infeasible QP."""
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters(max_qps_per_tick=None))
    qps = [qp for qp, _ in planner_qps(core)]
    far = MeasuredState(com=np.array([1.0, 3.0, 0.0]), trunk=np.zeros(3),
                        feet=np.zeros((2, 3)))
    standing = core.schedule_for(GaitState(), 0.0, 1.0, 1.0, None)
    qps.append(core.problem.build(far, standing))
    assert len(qps) >= 20
    cache = QpSolverCache()
    verdicts = []
    for qp in qps:
        ws = cache.workspace(("any",), qp.pattern)
        ws.set_qp(qp)
        direct, drake = ws.solve_clarabel(), ws.solve_drake("clarabel")
        verdicts.append(direct.success)
        assert direct.success == drake.success, (direct.status, drake.status)
        assert direct.solver == "clarabel (direct)"
        if direct.success:
            assert direct.cost == pytest.approx(drake.cost, rel=1e-7, abs=1e-9)
            assert qp.max_violation(direct.x) <= 1e-6
        else:
            assert direct.status == "PrimalInfeasible" and direct.x is None
    assert not verdicts[-1] and sum(verdicts) >= 15


def test_real_time_solves_go_to_clarabel_directly():
    """`solve(..., real_time=True)` (the real-time iteration's) hands a QP OSQP does not
    settle (here: 3 iterations allowed) to Clarabel called directly, at the same
    optimum; without it, to Clarabel through Drake; and with no room for Clarabel in
    the budget the answer is a failure."""
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters())
    sch = core.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT)
    state = MeasuredState(com=np.array([X0, 0.9, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    qp = core.problem.build(state, sch)
    reference = clarabel_reference(qp)[0]
    cold = np.zeros(qp.num_variables)
    cache = QpSolverCache()
    ws = cache.workspace(sch.key(), qp.pattern)
    ws.set_qp(qp)
    ws.solve_osqp()
    ws._osqp.update_settings(max_iter=3)
    direct = cache.solve(qp, sch.key(), warm_start=cold, real_time=True)
    assert direct.success and direct.solver == "clarabel (direct)"
    assert direct.clarabel_solves == 1
    assert direct.cost == pytest.approx(reference, rel=1e-7)
    drake = cache.solve(qp, sch.key(), warm_start=cold)
    assert drake.success and drake.solver == "clarabel"
    assert drake.cost == pytest.approx(reference, rel=1e-7)
    short = cache.solve(qp, sch.key(), warm_start=cold, real_time=True, budget=1)
    assert not short.success and "no Clarabel in the budget" in short.status


def test_zero_pattern_workspaces_are_bounded():
    """`QpSolverCache(zero_patterns=True)` keeps at most MAX_ZERO_PATTERN_WORKSPACES
    workspaces, dropping the least recently used; a QP whose workspace was dropped is
    solved again (in a new workspace) to the same optimum."""
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters())
    cache = QpSolverCache(zero_patterns=True)
    cache.MAX_ZERO_PATTERN_WORKSPACES = 3
    state = MeasuredState(com=np.array([X0, 0.6, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    schedules = [core.schedule_for(GaitState(), 0.0, d, d, RIGHT)
                 for d in (0.2, 0.27, 0.33, 0.41, 0.48)]
    qps = [core.problem.build(state, s) for s in schedules]
    patterns = {np.packbits(qp.A_data != 0).tobytes() for qp in qps}
    assert len(patterns) == len(qps)  # five zero patterns: five workspaces asked for
    first = []
    for qp, s in zip(qps, schedules):
        first.append(cache.solve(qp, s.key()))
        assert first[-1].success and len(cache) <= 3
    kept = cache.workspaces
    again = cache.solve(qps[0], schedules[0].key())  # its workspace was dropped
    assert cache.workspace_for(qps[0], schedules[0].key()) not in kept
    assert again.success and again.cost == pytest.approx(first[0].cost, rel=1e-6)
