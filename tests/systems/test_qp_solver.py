"""The planner's QP solver: daqp's answers are optimal, its failures checked by Clarabel."""

import math

import numpy as np
import pytest

from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.planner.core import BalanceMpcCore, GaitState
from balance_mpc.systems.planner.sparse_qp import MeasuredState
from balance_mpc.systems.plan import RIGHT
from balance_mpc.systems.planner import qp_solver
from balance_mpc.systems.planner.condensed_qp import EQUALITY
from balance_mpc.systems.planner.qp_solver import (CERTIFIED_VIOLATION, DenseQpSolver,
                                                   infeasibility_certificate,
                                                   solve_clarabel)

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
    and is the QP's optimum to 1e-9 in every variable and its cost to 1e-12: the KKT
    point of the active set read off Clarabel's answer at 1e-10 tolerances
    (`kkt_point`), which is the unique optimum (H is positive definite). Clarabel's
    own landings are not that reference: an interior point stays ~sqrt(its gap) off a
    row that is active with a zero multiplier (the feet kept in order when the last
    steps land together), and its landings there stray 1e-6 m at 1e-10 tolerances and
    up to 1e-4 m at its default ones, where the cost is flat."""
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
            assert np.linalg.eigvalsh(qp.H)[0] > 0.0
            exact = kkt_point(qp, tight_clarabel(qp).x)
            np.testing.assert_allclose(sol.x, exact, rtol=0, atol=1e-9)
            assert sol.cost == pytest.approx(qp.cost(exact), rel=1e-12)
        else:
            assert sol.success == ref.success
    assert daqp_solved >= 20


def kkt_point(qp, x):
    """The optimum of `qp` found from a near-optimal `x`: for the first of the slack
    tolerances 1e-7 ... 1e-4 (physical units) whose rows, taken as equalities, give a
    KKT point (the equality-constrained QP solved exactly; it meets every row to 1e-9
    and each multiplier has its bound's sign, to 1e-9 of the largest), that point."""
    import scipy.linalg
    az = qp.A @ x
    nx = qp.num_variables
    for tol in (1e-7, 1e-6, 1e-5, 1e-4):
        lo = np.isfinite(qp.l) & (az - qp.l < tol)
        hi = np.isfinite(qp.u) & (qp.u - az < tol)
        act = np.flatnonzero(lo | hi)
        if act.size:
            # The independent rows of the active set (QR with column pivoting).
            _, R, piv = scipy.linalg.qr(qp.A[act].T, pivoting=True, mode="economic")
            act = np.sort(act[piv[:int(np.sum(np.abs(np.diag(R)) > 1e-9 * abs(R[0, 0])))]])
        Aa = qp.A[act]
        K = np.block([[qp.H, Aa.T], [Aa, np.zeros((act.size, act.size))]])
        rhs = np.concatenate([-qp.f, np.where(hi[act], qp.u[act], qp.l[act])])
        sol = np.linalg.solve(K, rhs)
        z, y = sol[:nx], sol[nx:]
        scale = max(1.0, float(np.abs(y).max(initial=0.0)))
        upper_only = hi[act] & ~lo[act] & (qp.sense[act] != EQUALITY)
        lower_only = lo[act] & ~hi[act] & (qp.sense[act] != EQUALITY)
        if qp.max_violation(z) <= 1e-9 and np.all(y[upper_only] >= -1e-9 * scale) \
                and np.all(y[lower_only] <= 1e-9 * scale):
            return z
    raise AssertionError("no slack tolerance gives a KKT point")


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
    """A daqp infeasibility no certificate proves (this QP's) goes to Clarabel (one
    second check), whose verdict is the answer; without room for Clarabel in the budget it stays a failure that says it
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
    from balance_mpc.systems.planner.sparse_qp import Qp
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


def least_violation(qp) -> float:
    """The least, over z, of the largest violation of l <= A z <= u (physical units):
    the LP min s s.t. A z - s <= u, A z + s >= l, by HiGHS (scipy), a solver neither
    daqp nor the certificate uses."""
    from scipy.optimize import linprog
    up, lo = np.isfinite(qp.u), np.isfinite(qp.l)
    nx = qp.num_variables
    A_ub = np.vstack([np.hstack([qp.A[up], -np.ones((up.sum(), 1))]),
                      np.hstack([-qp.A[lo], -np.ones((lo.sum(), 1))])])
    cost = np.zeros(nx + 1)
    cost[nx] = 1.0
    res = linprog(cost, A_ub=A_ub, b_ub=np.concatenate([qp.u[up], -qp.l[lo]]),
                  bounds=[(None, None)] * nx + [(-1.0, None)], method="highs")
    assert res.status == 0, res.message
    return float(res.x[nx])


def swinging_qps(core, foot_speeds):
    """QPs of a swing in progress (the Fig 5 push's third tick, t = 0.25 s: the right
    foot 0.165 s into a swing, 0.065 s from touch-down) with the swing foot moving at
    each of `foot_speeds` (m/s, decelerating at 24 m/s^2), stepping on and stopping
    after this step: the faster, the further the swing-foot acceleration bound (16)
    is from being met."""
    gait = GaitState(swing_foot=RIGHT, liftoff_time_s=0.15, touchdown_time_s=0.3153,
                     target_m=0.2332, keep_stepping=False)
    t = 0.25
    out = []
    for speed in foot_speeds:
        state = MeasuredState(com=np.array([0.156, 0.65, -1.18]),
                              trunk=np.array([0.015, 0.42, 7.17]),
                              feet=np.array([[0.0, 0.0, 0.0], [0.158, speed, -24.3]]),
                              swing_target_m=0.2332)
        for keep in (True, False):
            sch = core.schedule_for(gait, t, 0.0653, 0.15, RIGHT, keep)
            out.append(core.builder.build(state, sch))
    return out


def test_a_certified_infeasibility_needs_no_clarabel():
    """At the Fig 5 push's third tick (the swing foot at 2.5 m/s, 0.065 s from
    touch-down) daqp finds both schedules infeasible; a Farkas certificate settles
    each without Clarabel, as one second check in the budget (the count a Clarabel
    solve had), and the violation it proves every z has is a true lower bound: at
    most the least violation HiGHS finds, and above `CERTIFIED_VIOLATION`. Clarabel,
    asked anyway, agrees."""
    core = BalanceMpcCore(B, CostWeights(), MpcParameters())
    s = DenseQpSolver()
    for qp in swinging_qps(core, [2.49]):
        sol = s.solve(qp, qp.schedule.key())
        assert not sol.success and sol.solver == "daqp+certificate", sol.status
        assert sol.clarabel_solves == 1
        assert sol.status.startswith("daqp: infeasible; certificate:")
        assert CERTIFIED_VIOLATION < sol.certified_violation
        assert sol.certified_violation <= least_violation(qp) + 1e-9
        assert solve_clarabel(qp).status == "PrimalInfeasible"


def test_the_certificate_never_claims_a_feasible_qp():
    """On QPs from both sides of feasibility (standing and stepping from feet
    together at 0.2-3 m/s, and the swing above at foot speeds 0-3 m/s, finely where it turns infeasible): a QP Clarabel
    solves is never certified infeasible (and its solution is far inside
    `CERTIFICATE_Z_BOUND`), and every certified bound is at most the least violation
    HiGHS finds. (The certificate is a sufficient test, not a
    complete one: what it does not prove goes to Clarabel; here it proves most of the
    swing's infeasibilities.)"""
    core = BalanceMpcCore(B, CostWeights(), MpcParameters())
    qps = swinging_qps(core, np.r_[np.linspace(0.0, 3.0, 13), np.linspace(2.3, 2.5, 9)])
    swings = len(qps)
    for v in np.linspace(0.2, 3.0, 8):
        state = MeasuredState(com=np.array([X0, v, 0.0]), trunk=np.zeros(3),
                              feet=np.zeros((2, 3)))
        for args in ((1.0, 1.0, None), (0.3, 0.3, RIGHT), (0.5, 0.7, RIGHT)):
            qps.append(core.builder.build(state, core.schedule_for(GaitState(), 0.0,
                                                                   *args)))
    solved = certified = swing_infeasible = swing_certified = 0
    for i, qp in enumerate(qps):
        proven = infeasibility_certificate(qp)
        ref = solve_clarabel(qp)
        if ref.success:
            solved += 1
            assert proven == 0.0
            # Far inside the bound under which the certificate's proof holds.
            assert np.abs(ref.x).max() < 1e-3 * qp_solver.CERTIFICATE_Z_BOUND
        if proven > 0.0:
            certified += 1
            assert not ref.success
            assert proven <= least_violation(qp) + 1e-9
        if i < swings and not ref.success:
            swing_infeasible += 1
            swing_certified += proven > CERTIFIED_VIOLATION
    assert solved >= 10 and certified >= 4
    assert swing_certified >= swing_infeasible / 2


def test_a_long_condensed_qp_is_checked_on_its_sparse_form():
    """At 60 intervals (above `SPARSE_CHECK_ABOVE_INTERVALS`) the planner's check of a
    daqp failure is Clarabel on the same QP's sparse form: on a QP daqp cannot finish
    (an iteration limit of 1) its answer, taken back to the condensed variables, has
    daqp's optimal cost (to 1e-6 relative) and meets the condensed constraints; on an
    infeasible one (the standing QP 1 m behind the CoM at 3 m/s) it agrees with
    Clarabel on the dense form. A solver without a sparse form checks on the dense
    form."""
    core = BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters(horizon_intervals=60))
    assert core.solver.sparse_form is not None
    state = MeasuredState(com=np.array([X0, 0.9, 0.0]), trunk=np.zeros(3),
                          feet=np.zeros((2, 3)))
    sch = core.schedule_for(GaitState(), 0.0, 0.3, 0.4, RIGHT)
    qp = core.builder.build(state, sch)
    assert qp.layout.n > qp_solver.SPARSE_CHECK_ABOVE_INTERVALS
    exact = core.solver.solve_daqp(qp)
    saved = dict(qp_solver.DAQP_SETTINGS)
    try:
        qp_solver.DAQP_SETTINGS["iter_limit"] = 1
        sol = core.solver.solve(qp, sch.key(), verify_failure=False)
        dense = DenseQpSolver().solve(qp, sch.key(), verify_failure=False)
    finally:
        qp_solver.DAQP_SETTINGS.clear()
        qp_solver.DAQP_SETTINGS.update(saved)
    assert exact.success
    assert sol.success and sol.solver == "clarabel (sparse form)" and sol.clarabel_solves == 1
    assert sol.x.shape == exact.x.shape and qp.max_violation(sol.x) <= qp_solver.FEASIBILITY_TOL
    assert sol.cost == pytest.approx(exact.cost, rel=1e-6)
    assert dense.success and dense.solver == "clarabel"
    hopeless = MeasuredState(com=np.array([1.0, 3.0, 0.0]), trunk=np.zeros(3),
                             feet=np.zeros((2, 3)))
    stand = core.schedule_for(GaitState(), 0.0, 1.0, 1.0, None)
    bad = core.builder.build(hopeless, stand)
    checked = core.solver.solve(bad, stand.key())
    assert not checked.success and checked.clarabel_solves == 1
    assert "clarabel (sparse form)" in checked.status or "certificate" in checked.status
    assert not solve_clarabel(bad).success
