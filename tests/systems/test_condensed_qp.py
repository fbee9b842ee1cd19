"""The condensed QP (5)-(12) is the sparse QP of section II: same optimum, same verdicts."""

import numpy as np
import pytest

from balance_mpc.models.lip_flywheel import integrate
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.planner.core import BalanceMpcCore, GaitState
from balance_mpc.systems.planner.sparse_qp import MeasuredState
from balance_mpc.systems.plan import LEFT, RIGHT
from balance_mpc.systems.planner.condensed_qp import CondensedQpBuilder
from balance_mpc.systems.planner.qp_solver import DenseQpSolver, solve_clarabel
from balance_mpc.systems.planner.step_timing_reference import exact_qp_solution

B = BodyParameters()
X0 = B.standing_com_from_ankle_m
FEET = np.array([0, 0, 0, 1, 0, 0, 0, 1.0])


def state(v, c=X0, feet=None, trunk=(0.0, 0.0, 0.0), acc=0.0):
    return MeasuredState(com=np.array([c, v, acc]), trunk=np.array(trunk, float),
                         feet=np.zeros((2, 3)) if feet is None else np.array(feet, float))


def sparse_in_condensed(core, qp, x):
    """The condensed variables z = [jc, jt, F] of a sparse solution x."""
    L = core.problem.build(qp.state, qp.schedule).layout
    n, M = qp.layout.n, qp.layout.M
    return np.concatenate([x[L.jerk(np.arange(n), 0)], x[L.jerk(np.arange(n), 1)],
                           x[L.foot(np.arange(M))]])


def condensed_in_sparse(sparse, qp, z):
    """The sparse variables of a condensed solution z: node states integrated from the
    jerks (`integrate`, an independent recursion), padding zero."""
    L = sparse.layout
    n, M = qp.layout.n, qp.layout.M
    jc, jt = qp.jerks(z)
    x = np.zeros(sparse.num_variables)
    dt = qp.schedule.dt
    for axis, x0, jerk in ((0, qp.state.com, jc), (1, qp.state.trunk, jt)):
        x[L.state(np.arange(n + 1)[:, None], 3 * axis + np.arange(3))] = \
            integrate(x0, jerk, dt)
        x[L.jerk(np.arange(n), axis)] = jerk
    x[L.foot(np.arange(M))] = z[qp.layout.foot(np.arange(M))]
    return x


def assert_same_qp(core, state_, schedule):
    """The condensed QP of (state, schedule), solved by daqp, against the sparse QP
    (node states as variables) solved by Clarabel: the same verdict; when solvable,
    daqp's optimum meets the condensed constraints to daqp's primal tolerance (1e-6)
    and, mapped into the sparse variables, the sparse ones as closely (to 1e-8), with
    the same cost in both forms (1e-10 relative), no cheaper than
    Clarabel's (to 1e-7, absolute and relative: Clarabel's own tolerance is 1e-8);
    Clarabel's optimum mapped into the condensed variables meets those constraints to
    1e-6; the jerks and landings agree to 2e-3 (relative to max(1, |value|): the
    landings are weakly determined at rest). Returns whether it was solvable."""
    qp = core.builder.build(state_, schedule)
    sparse = core.problem.build(state_, schedule)
    assert sparse.schedule.n == qp.schedule.n  # the same weight-shift decision
    ref_cost, ref_x = exact_qp_solution(sparse)
    sol = DenseQpSolver().solve(qp, schedule.key())
    assert sol.success == (ref_x is not None), (sol.status, ref_cost)
    if not sol.success:
        return False
    x = condensed_in_sparse(sparse, qp, sol.x)
    assert qp.max_violation(sol.x) <= 1e-6
    assert sparse.max_violation(x) <= qp.max_violation(sol.x) + 1e-8
    assert sparse.cost(x) == pytest.approx(sol.cost, rel=1e-10, abs=1e-12)
    assert sol.cost <= ref_cost + 1e-7 * (1.0 + ref_cost)
    assert sol.cost == pytest.approx(ref_cost, rel=1e-7, abs=1e-7)
    z_ref = sparse_in_condensed(core, qp, ref_x)
    assert qp.max_violation(z_ref) < 1e-6
    scale = np.maximum(1.0, np.abs(z_ref))
    assert np.max(np.abs(sol.x - z_ref) / scale) < 2e-3
    return True


@pytest.fixture(scope="module")
def converged():
    return BalanceMpcCore(B, CostWeights(alpha3=300.0), MpcParameters(max_qps_per_tick=None))


def test_standing_stepping_stopping_grouping(converged):
    """Standing, stepping on, stopping after a step and the grouping step, from rest to
    a hopeless push, with either foot first and short to long steps: the condensed QP
    has the sparse QP's optimum and its infeasibility verdicts (both kinds met)."""
    c, g = converged, GaitState()
    verdicts = []
    for v in (0.0, 0.4, 0.9, 1.4, 2.2):
        s = state(v)
        for foot in (RIGHT, LEFT):
            for d1, d2 in ((0.17, 0.3), (0.3, 0.3), (0.41, 0.55)):
                verdicts.append(assert_same_qp(c, s, c.schedule_for(g, 0.0, d1, d2, foot)))
                verdicts.append(assert_same_qp(c, s, c.schedule_for(g, 0.0, d1, d2, foot,
                                                                    False)))
        verdicts.append(assert_same_qp(c, s, c.schedule_for(g, 0.0, 1.0, 1.0, None)))
        verdicts.append(assert_same_qp(c, s, c.schedule_for(g, 0.0, 0.3, 0.3, RIGHT, False,
                                                            fixed_landing_m=0.0)))
    assert any(verdicts) and not all(verdicts)


def test_weight_shift_and_swings(converged):
    """A step from double support whose foot carries the CoP (the weight shift), steps
    backwards, a swing in progress (moving foot, landing frozen near touch-down), and
    feet apart: the same optimum in both forms."""
    c = converged
    # The CoP over the right foot, ahead: its lift-off waits.
    loaded = state(0.5, c=0.3, feet=[[0.0, 0, 0], [0.3, 0, 0]])
    sch = c.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT)
    assert c.builder.build(loaded, sch).schedule.steps[0].liftoff_s > 0
    assert assert_same_qp(c, loaded, sch)
    back = state(-0.6, feet=[[0.1, 0, 0], [0.0, 0, 0]])
    assert assert_same_qp(c, back, c.schedule_for(GaitState(), 0.0, 0.3, 0.4, LEFT,
                                                  direction=-1))
    for elapsed, left in ((0.1, 0.2), (0.2, 0.015), (0.05, 0.33)):
        gait = GaitState(swing_foot=RIGHT, liftoff_time_s=0.0,
                         touchdown_time_s=elapsed + left, target_m=0.25)
        swinging = MeasuredState(com=np.array([X0 + 0.05, 0.7, 0.3]),
                                 trunk=np.array([0.02, 0.1, -0.5]),
                                 feet=np.array([[0.0, 0, 0], [0.1, 1.2, 0.5]]),
                                 swing_target_m=0.25)
        for keep in (True, False):
            assert assert_same_qp(c, swinging, c.schedule_for(gait, elapsed, left, 0.35,
                                                              RIGHT, keep))


def test_fig1_short_steps_and_no_hip(converged):
    """Fig 1's 0.1 s swings with 0.02 s double supports (more steps than the sparse
    form's padding) and a core with the trunk locked (no hip strategy): the same
    optimum in both forms."""
    short = BalanceMpcCore(B, CostWeights(alpha3=300.0),
                           MpcParameters(double_support_s=0.02, max_qps_per_tick=None))
    for d in (0.1, 0.12):
        assert assert_same_qp(short, state(1.0), short.schedule_for(GaitState(), 0.0, d, d,
                                                                    RIGHT))
    locked = BalanceMpcCore(B, CostWeights(alpha3=300.0),
                            MpcParameters(hip_strategy=False, max_qps_per_tick=None))
    assert assert_same_qp(locked, state(0.8), locked.schedule_for(GaitState(), 0.0, 0.3,
                                                                  0.3, RIGHT))
    assert assert_same_qp(locked, state(0.1), locked.schedule_for(GaitState(), 0.0, 1.0,
                                                                  1.0, None))


def test_the_qps_of_a_fig5_run():
    """Every QP the planner builds in the Fig 5 closed loop (the production real-time
    iteration: push ticks, swings, stopping, standing) has the sparse QP's optimum or
    its infeasibility verdict."""
    from pydrake.systems.analysis import Simulator

    from balance_mpc.diagrams.reduced_model import MakeReducedModelSimulation
    from balance_mpc.diagrams.scenario import Scenario
    scenario = Scenario()
    sim = MakeReducedModelSimulation(scenario)
    core = sim.planner.core
    built = []
    build = core.builder.build
    core.builder.build = lambda s, sch: built.append((s, sch)) or build(s, sch)
    Simulator(sim.diagram).AdvanceTo(scenario.duration_s)
    assert len(built) >= 100
    rng = np.random.default_rng(5)
    picked = rng.choice(len(built), size=60, replace=False)
    solvable = [assert_same_qp(core, *built[i]) for i in sorted(picked)]
    assert sum(solvable) >= 40


def test_condensed_qp_is_its_residual_form(converged):
    """H = 2 R'R, f = 2 R'r, const = |r|^2, so 1/2 z'Hz + f'z + const = |R z + r|^2 at
    any z; every row has a finite bound, and equality rows have l = u."""
    c = converged
    rng = np.random.default_rng(1)
    for d1, d2, foot in ((0.3, 0.3, RIGHT), (0.17, 0.45, LEFT), (1.0, 1.0, None)):
        qp = c.builder.build(state(0.7), c.schedule_for(GaitState(), 0.0, d1, d2, foot))
        np.testing.assert_allclose(qp.H, 2 * qp.R.T @ qp.R, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(qp.f, 2 * qp.R.T @ qp.r, rtol=1e-12, atol=1e-14)
        z = rng.normal(size=qp.num_variables)
        assert 0.5 * z @ qp.H @ z + qp.f @ z + qp.const == pytest.approx(qp.cost(z),
                                                                          rel=1e-9)
        assert np.all(np.isfinite(qp.l) | np.isfinite(qp.u))
        eq = qp.sense == 5
        np.testing.assert_array_equal(qp.l[eq], qp.u[eq])
        assert qp.num_variables == 2 * qp.layout.n + qp.layout.M


def test_grid_maps_are_kept_per_grid(converged):
    """The maps of a grid are computed once and reused for any state on that grid; a
    new grid gets its own (and the builder keeps at most MAX_GRIDS)."""
    b = CondensedQpBuilder(B, CostWeights(alpha3=300.0), MpcParameters())
    c = converged
    sch = c.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT)
    b.build(state(0.3), sch)
    b.build(state(0.9), sch)
    assert len(b._grids) == 1
    b.build(state(0.3), c.schedule_for(GaitState(), 0.0, 0.27, 0.3, RIGHT))
    assert len(b._grids) == 2
    b.MAX_GRIDS = 2
    b.build(state(0.3), c.schedule_for(GaitState(), 0.0, 0.23, 0.3, RIGHT))
    assert len(b._grids) == 2


def test_mathematical_program_gives_daqps_answer(converged):
    """The QP as a MathematicalProgram (`to_mathematical_program`), solved by Drake's
    OsqpSolver, ClarabelSolver and IpoptSolver, has daqp's optimum: cost to 1e-6
    relative (OSQP at tight tolerances and Ipopt: 1e-5), landings to 1e-3 m. (Drake's
    Ipopt approximates the Hessian by limited-memory BFGS, which stalls near 1e-6 in
    dual infeasibility on this QP: it stops at tol = 1e-5.)"""
    from pydrake.solvers import (ClarabelSolver, IpoptSolver, OsqpSolver, SolverOptions)
    c = converged
    for s, sch in ((state(0.9), c.schedule_for(GaitState(), 0.0, 0.3, 0.4, RIGHT)),
                   (state(0.2), c.schedule_for(GaitState(), 0.0, 1.0, 1.0, None))):
        qp = c.builder.build(s, sch)
        sol = DenseQpSolver().solve(qp, sch.key())
        assert sol.success
        prog, z = qp.to_mathematical_program()
        feet = qp.layout.foot(np.arange(qp.layout.M))
        for solver, rel in ((ClarabelSolver(), 1e-6), (IpoptSolver(), 1e-5),
                            (OsqpSolver(), 1e-5)):
            options = SolverOptions()
            if isinstance(solver, IpoptSolver):
                options.SetOption(IpoptSolver.id(), "tol", 1e-5)
                options.SetOption(IpoptSolver.id(), "dual_inf_tol", 1e-4)
            if isinstance(solver, OsqpSolver):
                for k, v in (("eps_abs", 1e-9), ("eps_rel", 1e-9), ("max_iter", 100000),
                             ("polishing", 1)):
                    options.SetOption(OsqpSolver.id(), k, v)
            result = solver.Solve(prog, None, options)
            assert result.is_success(), (solver, result.get_solution_result())
            assert result.get_optimal_cost() == pytest.approx(sol.cost, rel=rel)
            np.testing.assert_allclose(result.GetSolution(z)[feet], sol.x[feet], atol=1e-3)


def test_clarabel_on_the_dense_qp_agrees_with_daqp(converged):
    """Clarabel called directly on the dense QP (the second opinion) has daqp's optimum
    to 1e-7 relative, and on an infeasible QP both say so."""
    c = converged
    for v, d in ((0.3, 0.3), (1.0, 0.23), (1.0, 0.4)):
        sch = c.schedule_for(GaitState(), 0.0, d, d, RIGHT)
        qp = c.builder.build(state(v), sch)
        a, b = DenseQpSolver().solve_daqp(qp), solve_clarabel(qp)
        assert a.success and b.success
        assert b.cost == pytest.approx(a.cost, rel=1e-7)
    hopeless = MeasuredState(com=np.array([1.0, 3.0, 0.0]), trunk=np.zeros(3),
                             feet=np.zeros((2, 3)))
    qp = c.builder.build(hopeless, c.schedule_for(GaitState(), 0.0, 1.0, 1.0, None))
    a, b = DenseQpSolver().solve_daqp(qp), solve_clarabel(qp)
    assert not a.success and a.status == "infeasible" and np.isnan(a.violation)
    assert not b.success and b.status == "PrimalInfeasible"


def test_plan_states_are_the_recursion_of_its_jerks(converged):
    """The plan assembled from a solved QP has, at every node, the CoM and trunk states
    an independent step-by-step integration of its jerks gives (to 1e-12), and its
    support bounds contain its CoP at the nodes (to the solver's 1e-6)."""
    c = converged
    s = state(0.9)
    cand = c.solve_schedule(s, c.schedule_for(GaitState(), 0.0, 0.3, 0.4, RIGHT))
    plan = c.assemble_plan(0.0, cand, s)
    dt = np.diff(plan.node_times_s)
    np.testing.assert_allclose(plan.com, integrate(s.com, plan.com_jerk, dt), atol=1e-12)
    np.testing.assert_allclose(plan.trunk, integrate(s.trunk, plan.trunk_jerk, dt),
                               atol=1e-12)
    assert np.all(plan.cop[1:] >= plan.support_min[1:] - 1e-6)
    assert np.all(plan.cop[1:] <= plan.support_max[1:] + 1e-6)


def test_the_exact_cost_check_reads_the_condensed_qp(converged):
    """The reference's independent check (`exact_qp_solution`: Clarabel through Drake on
    the QP's P, q, A, l, u) solves the condensed QP too, to daqp's cost (1e-7)."""
    c = converged
    sch = c.schedule_for(GaitState(), 0.0, 0.3, 0.4, RIGHT)
    cand = c.solve_schedule(state(0.9), sch)
    cost, x = exact_qp_solution(cand.qp)
    assert x is not None and cost == pytest.approx(cand.cost, rel=1e-7)


def test_row_patterns_are_kept_and_filled_per_build(converged):
    """A schedule's row pattern is laid out once and filled for any grid and state of
    that pattern: a second duration and another state reuse it (one pattern kept),
    and the QP so filled is the one a fresh builder lays out anew (to 1e-15
    relative); a schedule of another pattern (stopping) gets its own."""
    c = converged
    b = CondensedQpBuilder(B, CostWeights(alpha3=300.0), MpcParameters())
    first = c.schedule_for(GaitState(), 0.0, 0.28, 0.3, RIGHT)
    second = c.schedule_for(GaitState(), 0.0, 0.29, 0.3, RIGHT)
    assert first.node_times_s.size == second.node_times_s.size
    b.build(state(0.3, feet=[[0.0, 0, 0], [0.02, 0, 0]]), first)
    qp = b.build(state(0.9, feet=[[0.01, 0, 0], [0.04, 0, 0]]), second)
    assert len(b._patterns) == 1
    fresh = CondensedQpBuilder(B, CostWeights(alpha3=300.0), MpcParameters()).build(
        qp.state, second)
    for name in ("H", "f", "A", "l", "u", "R", "r"):
        a, e = getattr(qp, name), getattr(fresh, name)
        finite = np.isfinite(e)
        np.testing.assert_array_equal(np.isfinite(a), finite)
        np.testing.assert_allclose(a[finite], e[finite], rtol=1e-15, atol=1e-15)
    b.build(state(0.3), c.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT, False))
    assert len(b._patterns) == 2


def test_no_row_copies_another_or_never_binds(converged):
    """No constraint row repeats another's coefficients with the other side of the
    bound (the CoP's rear and front edge on one sole, the reach of two measured
    soles: one two-sided row each), and no row reads 0 whatever the landings and the
    state (a swing from rest at lift-off, mid-swing and touch-down): on standing,
    stepping and swinging QPs."""
    c = converged
    swinging = MeasuredState(com=np.array([X0 + 0.05, 0.7, 0.3]), trunk=np.zeros(3),
                             feet=np.array([[0.0, 0, 0], [0.1, 1.2, 0.5]]),
                             swing_target_m=0.25)
    gait = GaitState(swing_foot=RIGHT, liftoff_time_s=0.0, touchdown_time_s=0.3,
                     target_m=0.25)
    for s, sch in ((state(0.4), c.schedule_for(GaitState(), 0.0, 1.0, 1.0, None)),
                   (state(0.9), c.schedule_for(GaitState(), 0.0, 0.3, 0.4, RIGHT)),
                   (swinging, c.schedule_for(gait, 0.1, 0.2, 0.35, RIGHT))):
        qp = c.builder.build(s, sch)
        lower_only = np.isfinite(qp.l) & ~np.isfinite(qp.u)
        upper_only = ~np.isfinite(qp.l) & np.isfinite(qp.u)
        for i in np.flatnonzero(lower_only):
            same = np.all(np.abs(qp.A - qp.A[i]) <= 1e-12, axis=1)
            assert not np.any(same & upper_only), qp.row_names
        reach = next((a, e) for name, a, e in qp.row_names if name == "leg_reach")
        rows = qp.A[reach[0]:reach[1]]
        assert np.unique(np.round(rows, 12), axis=0).shape[0] == rows.shape[0]
        zero = np.all(qp.A == 0.0, axis=1)
        assert not np.any(zero & (qp.l <= 0.0) & (qp.u >= 0.0) & (qp.sense != 5)
                          & ~np.isin(np.arange(qp.A.shape[0]), _in_progress_rows(qp)))


def _in_progress_rows(qp):
    """Rows of (16) of a swing in progress: their constant (the measured swing foot's
    velocity and acceleration) may bind, so they stay even where A's row is zero."""
    if not any(s.in_progress for s in qp.schedule.steps):
        return np.zeros(0, int)
    a, e = next((a, e) for name, a, e in qp.row_names if name == "swing_acceleration")
    return np.arange(a, e)


def test_long_horizons_are_built_sparse_with_the_same_optimum():
    """Beyond SPARSE_ABOVE_INTERVALS the builder gives the sparse form (node states as
    variables), which Clarabel solves; at horizons where both run (N = 20 and 60,
    the sparse form forced) the two forms have the same verdicts and optimal cost (to
    1e-6 relative) on standing, stepping, stopping, grouping, swinging and hopeless
    QPs, and the same landings: to 1e-5 m with Clarabel at tight tolerances
    (`exact_qp_solution`), to 3e-4 m with the production solve's defaults (at 0.3
    m/s the later landings enter the cost through the 1e-4 step-length
    regularisation only, and a 1e-8 relative cost tolerance leaves them 1e-4 m
    loose)."""
    from balance_mpc.systems.planner.sparse_qp import Qp
    for N in (20, 60):
        core = BalanceMpcCore(B, CostWeights(alpha3=300.0),
                              MpcParameters(horizon_intervals=N, max_qps_per_tick=None))
        dense = core.builder
        sparse = CondensedQpBuilder(core.body, core.weights, core.mpc)
        sparse.SPARSE_ABOVE_INTERVALS = 0
        gait = GaitState(swing_foot=RIGHT, liftoff_time_s=0.0, touchdown_time_s=0.3,
                         target_m=0.25)
        swinging = MeasuredState(com=np.array([X0 + 0.05, 0.7, 0.3]), trunk=np.zeros(3),
                                 feet=np.array([[0.0, 0, 0], [0.1, 1.2, 0.5]]),
                                 swing_target_m=0.25)
        cases = [(state(v), core.schedule_for(GaitState(), 0.0, d1, d2, foot, keep))
                 for v in (0.3, 1.0, 2.5) for d1, d2, foot, keep in (
                     (1.0, 1.0, None, True), (0.3, 0.35, RIGHT, True),
                     (0.25, 0.3, LEFT, False))]
        cases += [(state(0.6), core.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT, False,
                                                 fixed_landing_m=0.0)),
                  (swinging, core.schedule_for(gait, 0.1, 0.2, 0.35, RIGHT))]
        verdicts = []
        for s, sch in cases:
            a, b = dense.build(s, sch), sparse.build(s, sch)
            assert isinstance(b, Qp) and not isinstance(a, Qp)
            sa, sb = DenseQpSolver().solve(a, sch.key()), DenseQpSolver().solve(b, sch.key())
            assert sa.success == sb.success, (sa.status, sb.status)
            verdicts.append(sa.success)
            if sa.success:
                assert sb.solver == "clarabel"
                assert sb.cost == pytest.approx(sa.cost, rel=1e-6)
                feet = np.arange(a.layout.M)
                np.testing.assert_allclose(sb.x[b.layout.foot(feet)], sa.x[a.layout.foot(feet)],
                                           atol=3e-4)
                _, x_tight = exact_qp_solution(b)
                np.testing.assert_allclose(x_tight[b.layout.foot(feet)],
                                           sa.x[a.layout.foot(feet)], atol=1e-5)
        assert any(verdicts) and not all(verdicts)
    long = BalanceMpcCore(B, CostWeights(), MpcParameters(horizon_intervals=130))
    qp = long.builder.build(state(0.5), long.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT))
    assert isinstance(qp, Qp) and qp.schedule.n > CondensedQpBuilder.SPARSE_ABOVE_INTERVALS


def test_a_long_horizon_plans_a_push():
    """At N = 130 (the sparse form) the planner's first ticks after a 0.9 m/s push give
    solved plans whose CoP at the nodes lies in their support bounds (to 1e-5), whose
    states are the recursion of their jerks (1e-9) and whose first step lands ahead."""
    core = BalanceMpcCore(B, CostWeights(), MpcParameters(horizon_intervals=130))
    gait, t = GaitState(), 0.0
    com = np.array([X0, 0.9, 0.0])
    for _ in range(2):
        plan, gait = core.plan(t, com, np.zeros(3), FEET, gait)
        assert plan.status == "ok"
        assert np.all(plan.cop[1:] >= plan.support_min[1:] - 1e-5)
        assert np.all(plan.cop[1:] <= plan.support_max[1:] + 1e-5)
        dt = np.diff(plan.node_times_s)
        np.testing.assert_allclose(plan.com, integrate(com, plan.com_jerk, dt), atol=1e-9)
        assert plan.steps and plan.steps[0].position_m > 0.05
        t += core.mpc.period_s
        com = plan.com_at(t)

