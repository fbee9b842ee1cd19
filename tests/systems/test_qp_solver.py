"""The planner's QP solver: daqp's answers are optimal, its failures checked by Clarabel."""

import math

import numpy as np
import pytest

from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.mpc_core import BalanceMpcCore, GaitState
from balance_mpc.systems.mpc_problem import MeasuredState
from balance_mpc.systems.plan import RIGHT
from balance_mpc.systems.planner import qp_solver
from balance_mpc.systems.planner.qp_solver import DenseQpSolver, solve_clarabel

B = BodyParameters()
X0 = B.standing_com_from_ankle_m
FEET = np.array([0, 0, 0, 1, 0, 0, 0, 1.0])


def planner_qps(core):
    """Every (qp, key, solution) the planner solves on the first ticks of a push
    recovery: a cold duration search from double support, then warm searches in
    single support."""
    solved = []
    solve = core.solver.solve

    def recording(qp, key, **kwargs):
        sol = solve(qp, key, **kwargs)
        solved.append((qp, key, sol))
        return sol

    core.solver.solve = recording
    gait, t = GaitState(), 0.0
    com = np.array([X0, 0.9, 0.0])
    for _ in range(3):
        plan, gait = core.plan(t, com, np.zeros(3), FEET, gait)
        t += core.mpc.period_s
        com = plan.com_at(t)
    return solved


@pytest.fixture(scope="module")
def solved():
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters(max_qps_per_tick=None))
    return planner_qps(core)


def test_daqp_solutions_are_clarabels(solved):
    """Every QP of a cold and two warm duration searches: daqp's verdict is Clarabel's,
    and a daqp solution has Clarabel's optimal cost to 1e-7 (relative, with Clarabel
    at its default 1e-8 tolerances), meets every constraint to 1e-6 in physical units
    and is at the landings of Clarabel at 1e-10 tolerances to 1e-6 m. (At its default
    tolerances Clarabel's landings far in the horizon, where the cost is flat, stray
    up to 1e-4 m.)"""
    assert len(solved) >= 20
    daqp_solved = 0
    for qp, _, sol in solved:
        ref = solve_clarabel(qp)
        if sol.solver == "daqp" and sol.success:
            daqp_solved += 1
            assert ref.success
            assert sol.cost == pytest.approx(ref.cost, rel=1e-7, abs=1e-9)
            assert qp.cost(sol.x) == pytest.approx(sol.cost, rel=1e-12)
            assert qp.max_violation(sol.x) <= 1e-6
            feet = qp.layout.foot(np.arange(qp.layout.M))
            np.testing.assert_allclose(sol.x[feet], tight_clarabel(qp).x[feet], atol=1e-6)
        else:
            assert sol.success == ref.success
    assert daqp_solved >= 20


def tight_clarabel(qp):
    """Clarabel on `qp` at feasibility and gap tolerances of 1e-10."""
    settings = qp_solver.clarabel.DefaultSettings()
    settings.verbose = False
    for name in ("tol_feas", "tol_gap_abs", "tol_gap_rel"):
        setattr(settings, name, 1e-10)
    saved = qp_solver._CLARABEL_SETTINGS
    try:
        qp_solver._CLARABEL_SETTINGS = settings
        sol = solve_clarabel(qp)
    finally:
        qp_solver._CLARABEL_SETTINGS = saved
    assert sol.success, sol.status
    return sol


def hopeless_qp():
    """The standing QP 1 m behind the CoM at 3 m/s: infeasible."""
    core = BalanceMpcCore(B, CostWeights(), MpcParameters())
    state = MeasuredState(com=np.array([1.0, 3.0, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    sch = core.schedule_for(GaitState(), 0.0, 1.0, 1.0, None)
    return core.builder.build(state, sch), sch.key()


def test_infeasibility_is_believed_when_clarabel_agrees():
    """A daqp infeasibility goes to Clarabel (one Clarabel solve), whose verdict is the
    answer; without room for Clarabel in the budget it stays a failure that says it
    was not re-checked, and `recheck` later makes the same check and drops the note."""
    qp, key = hopeless_qp()
    s = DenseQpSolver()
    checked = s.solve(qp, key)
    assert not checked.success and checked.clarabel_solves == 1
    assert checked.status.startswith("daqp: infeasible; clarabel: PrimalInfeasible")
    assert math.isnan(checked.violation)   # daqp had no answer
    for kwargs in ({"allow_clarabel": False}, {"budget": 1.5}):
        left = s.solve(qp, key, **kwargs)
        assert not left.success and left.clarabel_solves == 0
        assert "not re-checked" in left.status
        later = s.recheck(qp, key, left)
        assert later.clarabel_solves == 1 and "not re-checked" not in later.status
    # Without verify_failure an infeasibility is believed from daqp alone.
    assert s.solve(qp, key, verify_failure=False).clarabel_solves == 0


def test_clarabel_answers_a_qp_daqp_does_not_finish():
    """A QP daqp cannot finish (an iteration limit of 1 here) is solved by Clarabel,
    whose solution is then the answer, with Clarabel's cost."""
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters())
    state = MeasuredState(com=np.array([X0, 0.9, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    sch = core.schedule_for(GaitState(), 0.0, 0.3, 0.4, RIGHT)
    qp = core.builder.build(state, sch)
    saved = dict(qp_solver.DAQP_SETTINGS)
    try:
        qp_solver.DAQP_SETTINGS["iter_limit"] = 1
        sol = DenseQpSolver().solve(qp, sch.key(), verify_failure=False)
    finally:
        qp_solver.DAQP_SETTINGS.clear()
        qp_solver.DAQP_SETTINGS.update(saved)
    assert sol.success and sol.solver == "clarabel" and sol.clarabel_solves == 1
    assert sol.cost == pytest.approx(DenseQpSolver().solve_daqp(qp).cost, rel=1e-7)


def test_a_sparse_qps_infeasibility_is_believed_when_osqp_agrees():
    """The sparse form of a long horizon (forced here) is solved by Clarabel; its
    infeasibility goes to OSQP, whose verdict is the answer (one second solve), and
    without room for it in the budget it stays a failure that says it was not
    re-checked, until `recheck`."""
    from balance_mpc.systems.mpc_problem import Qp
    core = BalanceMpcCore(B, CostWeights(), MpcParameters())
    core.builder.SPARSE_ABOVE_INTERVALS = 0
    state = MeasuredState(com=np.array([1.0, 3.0, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    sch = core.schedule_for(GaitState(), 0.0, 1.0, 1.0, None)
    qp = core.builder.build(state, sch)
    assert isinstance(qp, Qp)
    s = DenseQpSolver()
    checked = s.solve(qp, sch.key())
    assert not checked.success and checked.clarabel_solves == 1
    assert checked.status.startswith("clarabel: PrimalInfeasible; osqp: primal infeasible")
    left = s.solve(qp, sch.key(), budget=1.5)
    assert not left.success and "not re-checked" in left.status
    assert s.recheck(qp, sch.key(), left).clarabel_solves == 1
    fine = MeasuredState(com=np.array([X0, 0.3, 0.0]), trunk=np.zeros(3),
                         feet=np.zeros((2, 3)))
    sol = s.solve(core.builder.build(fine, sch), sch.key())
    assert sol.success and sol.solver == "clarabel" and sol.clarabel_solves == 0
