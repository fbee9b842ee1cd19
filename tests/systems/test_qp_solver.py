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
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters())
    sch = core.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT)
    state = MeasuredState(com=np.array([X0, 0.6, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    cand = core.solve_schedule(state, sch)
    assert cand.solution.solver == "osqp" and cand.solution.success
    ws = core.solvers.workspace(sch.key(), cand.qp.pattern)
    stationarity, gap = ws.kkt_residuals(cand.solution.x, ws._last_y)
    assert stationarity <= 1e-8 and abs(gap) <= 1e-8 * max(1.0, cand.solution.cost)
    x = cand.solution.x.copy()
    x[cand.qp.layout.foot(0)] += 1e-3
    assert max(ws.kkt_residuals(x, ws._last_y)[0], ws.scaled_violation(x)) > 1e-6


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


def test_a_turned_away_answer_is_refined_before_clarabel():
    """An OSQP answer turned away after polishing (here: ADMM stopped at a loose 0.1
    tolerance, so the polishing guessed a wrong active set) gets a second OSQP pass
    (`refine_osqp`: ADMM on from its iterate, to 1e-5, and polished again), which is
    judged on the same terms and here accepted, at Clarabel's optimum; the cache's
    `solve(..., refine=True)` does the same without a Clarabel solve, and without
    `refine` goes to Clarabel."""
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters())
    sch = core.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT)
    state = MeasuredState(com=np.array([X0, 0.6, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    qp = core.problem.build(state, sch)
    reference = clarabel_reference(qp)[0]
    cache = QpSolverCache()
    ws = cache.workspace(sch.key(), qp.pattern)
    ws.set_qp(qp)
    ws.solve_osqp()
    ws._osqp.update_settings(eps_abs=0.1, eps_rel=0.1)
    first = ws.solve_osqp(warm_start=np.zeros(qp.num_variables))
    assert not first.success and "not polished" in first.status
    refined = ws.refine_osqp(first)
    assert refined.success and refined.solver == "osqp (refined)"
    assert refined.iterations > first.iterations
    assert refined.cost == pytest.approx(reference, rel=1e-7)
    assert qp.max_violation(refined.x) <= 1e-6
    ws._osqp.update_settings(eps_abs=0.1, eps_rel=0.1)  # refine_osqp restored 1e-3
    sol = cache.solve(qp, sch.key(), warm_start=np.zeros(qp.num_variables), refine=True)
    assert sol.success and sol.solver == "osqp (refined)"
    assert sol.cost == pytest.approx(reference, rel=1e-7)
    # Without `refine` (the converged search) the same answer goes to Clarabel at once
    # (a new cache, brought to the same point as the first).
    cache = QpSolverCache()
    ws = cache.workspace(sch.key(), qp.pattern)
    ws.set_qp(qp)
    ws.solve_osqp()
    ws._osqp.update_settings(eps_abs=0.1, eps_rel=0.1)
    sol = cache.solve(qp, sch.key(), warm_start=np.zeros(qp.num_variables))
    assert sol.success and sol.clarabel_solves == 1 and sol.refine_solves == 0
    assert sol.cost == pytest.approx(reference, rel=1e-7)
