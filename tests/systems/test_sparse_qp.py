"""The QP of section II and the planner core: correctness, invariants, failures."""

import logging

import numpy as np
import pytest

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.lip_flywheel import cop
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.planner.core import DOUBLE_SUPPORT, BalanceMpcCore, GaitState
from balance_mpc.systems.planner.sparse_qp import MeasuredState, MpcProblem
from balance_mpc.systems.planner.schedule import build_schedule
from balance_mpc.systems.planner.qp_solver import solve_clarabel
from balance_mpc.systems.plan import (LEFT, RIGHT, STATUS_KEPT_LAST_PLAN, STATUS_OK,
                                      STATUS_UNRECOVERABLE)

B = BodyParameters()
X0 = B.standing_com_from_ankle_m
FEET = np.array([0, 0, 0, 1, 0, 0, 0, 1.0])


def standing_state(v):
    return MeasuredState(com=np.array([X0, v, 0.0]), trunk=np.zeros(3),
                         feet=np.zeros((2, 3)))


def core(alpha3=300.0, **mpc):
    return BalanceMpcCore(B, CostWeights(alpha3=alpha3), MpcParameters(**mpc))


def converged_core(alpha3=300.0, **mpc):
    """A core with the converged search (max_qps_per_tick=None)."""
    return core(alpha3, max_qps_per_tick=None, **mpc)


def sparse_reference(c, state, schedule):
    """The optimal cost of the sparse form of the same QP (`MpcProblem`, node states as
    variables), by Drake's ClarabelSolver at tight tolerances (`exact_qp_solution`):
    an independent formulation and solver."""
    from balance_mpc.systems.planner.step_timing_reference import exact_qp_solution
    cost, x = exact_qp_solution(c.problem.build(state, schedule))
    return x is not None, cost


@pytest.mark.parametrize("v, d", [(0.3, 0.3), (1.0, 0.23), (1.0, 0.4), (0.8, 0.17)])
def test_production_qp_matches_the_sparse_form(v, d):
    """The production path (condensed QP, daqp) and the sparse form of the QP solved by
    Clarabel find the same optimum: cost within 1e-6 relative, constraints met."""
    c = converged_core()
    sch = c.schedule_for(GaitState(), 0.0, d, d, RIGHT)
    cand = c.solve_schedule(standing_state(v), sch)
    ok, cost = sparse_reference(c, standing_state(v), sch)
    assert cand.solution.success and ok and cand.solution.solver == "daqp"
    assert cand.solution.cost == pytest.approx(cost, rel=1e-6)
    assert cand.qp.max_violation(cand.solution.x) < 1e-6


def test_touchdowns_are_on_the_grid():
    """Every touch-down inside the horizon is a node of the time grid, whatever the
    duration (no sawtooth from a uniform grid), and durations are kept exactly."""
    for d in (0.17, 0.23, 0.3, 0.41):
        sch = build_schedule(horizon_intervals=20, period_s=0.05, first_swing_foot=RIGHT,
                             d1_s=d, d2_s=d)
        for s, k in zip(sch.steps, sch.touchdown_node):
            if k >= 0:
                assert sch.node_times_s[k] == pytest.approx(s.touchdown_s, abs=1e-12)
                assert s.touchdown_s - s.liftoff_s == pytest.approx(d, abs=1e-9)
        assert [s.foot for s in sch.steps[:3]] == [RIGHT, LEFT, RIGHT]


def test_fig1_cost_is_continuous_in_duration():
    """Weighting by interval length makes the optimal cost continuous in the step
    duration: 1 ms apart, costs differ by < 1 %, even across grid nodes."""
    c = core()
    costs = []
    for d in np.arange(0.195, 0.306, 0.001):
        sch = c.schedule_for(GaitState(), 0.0, d, d, RIGHT)
        costs.append(c.solve_schedule(standing_state(1.0), sch).cost)
    costs = np.array(costs)
    assert np.max(np.abs(np.diff(costs)) / costs[:-1]) < 0.01


def test_invariants_over_the_horizon():
    """The plan keeps (13)-(17) at every node: CoP inside the support of that node,
    theta in bounds, |j theta''| <= tau_max, |c - f| <= l_max for grounded feet."""
    c = core()
    plan, gait = c.plan(0.0, [X0, 1.0, 0.0], np.zeros(3), FEET, GaitState())
    assert plan.status == STATUS_OK and plan.steps
    z = cop(plan.com, plan.trunk, B)
    np.testing.assert_allclose(z, plan.cop, atol=1e-9)
    assert np.all(z[1:] >= plan.support_min[1:] - 1e-6)
    assert np.all(z[1:] <= plan.support_max[1:] + 1e-6)
    assert np.all(plan.trunk[:, 0] <= B.theta_max_rad + 1e-6)
    assert np.all(plan.trunk[:, 0] >= B.theta_min_rad - 1e-6)
    assert np.all(np.abs(B.trunk_inertia_kgm2 * plan.trunk[:, 2])
                  <= B.hip_torque_max_Nm + 1e-4)
    for s in plan.steps:  # at touch-down the landing foot is within reach
        if s.touchdown_time_s < plan.end_time_s:
            assert abs(plan.com_at(s.touchdown_time_s)[0] - s.position_m) \
                <= B.leg_reach_max_m + 1e-6


def test_cost_equals_equation_21():
    """The QP's optimal value equals (21) recomputed from the plan by hand: the sums
    over the uniform nodes of c'^2/a1^2 + th'^2/a2^2 + jerks^2/a4^2, a5^2 + (z - F)^2
    /a6^2 (F the stance sole's centre, in double support the mean of both), plus the
    swing term (1/T) int f''^2 / a3^2 = 120/7 L^2 / (T D^3 a3^2) of every swing of
    duration D."""
    w = CostWeights(alpha3=300.0)
    c = BalanceMpcCore(B, w, MpcParameters(double_support_s=0.05))
    # Touch-downs at 0.25, 0.5, 0.75 and lift-offs 0.05 after them: the uniform grid.
    d1, d2 = 0.25, 0.2
    sch = c.schedule_for(GaitState(), 0.0, d1, d2, RIGHT)
    cand = c.solve_schedule(standing_state(0.9), sch)
    plan = c.assemble_plan(0.0, cand, cand.qp.state)
    assert sch.n == 20
    T = 0.05
    total = np.sum(plan.com[1:, 1] ** 2) / w.alpha1 ** 2
    total += np.sum(plan.trunk[1:, 1] ** 2) / w.alpha2 ** 2
    total += np.sum(plan.com_jerk ** 2) / w.alpha4 ** 2
    total += np.sum(plan.trunk_jerk ** 2) / w.alpha5 ** 2
    centre = []
    times = plan.node_times_s
    for i in range(1, 21):
        mid = 0.5 * (times[i - 1] + times[i])
        feet = {LEFT: 0.0, RIGHT: 0.0}
        for s in plan.steps:
            if s.touchdown_time_s <= mid:
                feet[s.foot] = s.position_m
        swinging = [s.foot for s in plan.steps if s.liftoff_time_s < mid < s.touchdown_time_s]
        grounded = [1 - swinging[0]] if swinging else [LEFT, RIGHT]
        centre.append(np.mean([feet[f] for f in grounded]) + B.sole_center_from_ankle_m)
    total += np.sum((plan.cop[1:] - np.array(centre)) ** 2) / w.alpha6 ** 2
    start = {LEFT: 0.0, RIGHT: 0.0}
    for j, s in enumerate(plan.steps):
        L = s.position_m - start[s.foot]
        D = d1 if j == 0 else d2
        total += 120 / 7 * L ** 2 / (T * D ** 3 * w.alpha3 ** 2)
        total += (1e-4 * L) ** 2  # the documented step-length regularisation
        start[s.foot] = s.position_m
    assert cand.cost == pytest.approx(total, rel=1e-6)


def test_no_penalty_prefers_quick_steps():
    """Without the swing penalty (alpha3 none), quicker steps always lower the cost
    (the ill behaviour of section III)."""
    c = core(alpha3=None)
    costs = [c.solve_schedule(standing_state(1.0),
                              c.schedule_for(GaitState(), 0.0, d, d, RIGHT)).cost
             for d in (0.15, 0.2, 0.3, 0.4)]
    assert all(a < b for a, b in zip(costs, costs[1:]))


def test_standing_still_plans_no_step():
    """At rest, standing, the planner takes no step and keeps the CoP under the CoM."""
    plan, gait = core().plan(0.0, [X0, 0.0, 0.0], np.zeros(3), FEET, GaitState())
    assert plan.status == STATUS_OK and not plan.steps
    assert gait.swing_foot == DOUBLE_SUPPORT
    np.testing.assert_allclose(plan.cop, X0, atol=1e-6)


def test_nan_input_names_the_port():
    """A NaN in an input raises ParameterError naming the port."""
    with pytest.raises(ParameterError, match="com_state"):
        core().plan(0.0, [np.nan, 0, 0], np.zeros(3), FEET, GaitState())
    with pytest.raises(ParameterError, match="feet_state"):
        core().plan(0.0, [X0, 0, 0], np.zeros(3), FEET[:5], GaitState())


def test_unsolvable_tick_keeps_the_last_plan(caplog):
    """A tick that finds no feasible schedule (standing only, the CoM at 1 m/s) while
    no bound proves every schedule infeasible does not raise: it keeps the last good
    plan, flags it and logs a line; with no solved plan to keep (none, or one that was
    never solved: cost NaN) it is reported unrecoverable. A state that the reach
    bound proves hopeless (the CoM 1 m ahead of the feet, at 3 m/s) is unrecoverable
    at once, even with a good plan to keep, which it carries."""
    c = core(stepping=False)
    good, gait = c.plan(0.0, [X0, 0.1, 0.0], np.zeros(3), FEET, GaitState())
    with caplog.at_level(logging.WARNING, logger="balance_mpc.planner"):
        kept, _ = c.plan(0.05, [X0, 1.0, 0.0], np.zeros(3), FEET, gait, good)
    assert kept.status == STATUS_KEPT_LAST_PLAN and kept.start_time_s == 0.0
    assert "keeping the last good plan" in caplog.text
    for last in (None, c.resting_plan(0.0, [X0, 0, 0], np.zeros(3), [0.0, 0.0])):
        lost, _ = c.plan(0.05, [X0, 1.0, 0.0], np.zeros(3), FEET, gait, last)
        assert lost.status == STATUS_UNRECOVERABLE and np.isnan(lost.cost)
    hopeless, _ = c.plan(0.05, [1.0, 3.0, 0.0], np.zeros(3), FEET, gait, good)
    assert hopeless.status == STATUS_UNRECOVERABLE and hopeless.start_time_s == 0.0
    assert "legs' reach" in hopeless.message


def test_bad_parameters_refused_at_construction():
    """The core refuses objects of the wrong type, naming the argument."""
    with pytest.raises(ParameterError, match="weights"):
        BalanceMpcCore(B, {"alpha1": 1}, MpcParameters())


def test_schedules_beyond_the_padded_shape():
    """A schedule with more steps than the sparse form's padded shape allows (0.1 s
    swings, below min_step_duration_s, as Fig 1 uses, 0.01 s double supports) solves
    exactly: the sparse form's optimal cost (its own layout) to 1e-6 relative."""
    c = converged_core(double_support_s=0.01)
    sch = c.schedule_for(GaitState(), 0.0, 0.1, 0.1, RIGHT)
    assert len(sch.steps) > c.problem.max_steps
    cand = c.solve_schedule(standing_state(1.0), sch)
    ok, cost = sparse_reference(c, standing_state(1.0), sch)
    assert cand.solution.success and ok
    assert cand.solution.cost == pytest.approx(cost, rel=1e-6)


def test_sparse_qp_is_its_residual_form():
    """The QP built into the layout's fixed pattern is the residual form of (21): the
    dense P (from its upper-triangle data) is 2 R'R, q = 2 R'r0, const = |r0|^2, and
    1/2 x'Px + q'x + const = |R x + r0|^2 at any x; every schedule of a gait fills the
    same pattern."""
    c = core()
    rng = np.random.default_rng(1)
    for d1, d2, foot in ((0.3, 0.3, RIGHT), (0.17, 0.45, LEFT), (1.0, 1.0, None)):
        qp = c.problem.build(standing_state(0.7), c.schedule_for(GaitState(), 0.0, d1, d2,
                                                                 foot))
        R = qp.R.toarray()
        np.testing.assert_allclose(qp.P, 2 * R.T @ R, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(qp.q, 2 * R.T @ qp.r0, rtol=1e-12, atol=1e-14)
        assert qp.const == pytest.approx(qp.r0 @ qp.r0, rel=1e-12)
        x = rng.normal(size=qp.num_variables)
        assert 0.5 * x @ qp.P @ x + qp.q @ x + qp.const == pytest.approx(qp.cost(x),
                                                                          rel=1e-9)
        np.testing.assert_allclose(qp.A @ x, qp.constraint_values(x), rtol=1e-12,
                                   atol=1e-12)
        assert qp.pattern is c.problem.shape(c.problem.max_intervals,
                                             c.problem.max_steps)[2]


def test_swing_maps_scale_with_duration():
    """The swing-foot maps the QP uses at any duration D (the maps at D = 1 s, columns
    scaled by [D^-2, D^-1, 1, D^-2]; the energy map by a further sqrt(D)) are the
    quintic's own maps at D."""
    from balance_mpc.models import quintic
    p = core().problem
    for D in (0.02, 0.13, 0.3, 0.77):
        np.testing.assert_allclose(
            p._peak_map_1s * np.array([D ** -2, D ** -1, 1.0, D ** -2]),
            quintic.acceleration_map(quintic.PEAK_FRACTIONS, D), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            p._energy_map_1s * np.array([D ** -1.5, D ** -0.5, D ** 0.5, D ** -1.5]),
            quintic.acceleration_energy_map(D), rtol=1e-12, atol=1e-12)


def test_trunk_precheck_agrees_with_the_solvers():
    """A QP whose trunk bounds cannot be kept (`trunk_bound_unreachable`) is not given
    to a solver. Checked against Clarabel on the whole QP: on trunk states around the
    edge (theta_max 0.6 rad, tau_max 80 N m: a = 10 rad/s^2, as the whole-body planner
    plans), for standing and stepping grids, every state the precheck calls hopeless
    is infeasible for Clarabel too, and the precheck catches the clear cases (stopping
    distance theta'^2 / 2a well past the bound)."""
    body = BodyParameters(theta_max_rad=0.6, hip_torque_max_Nm=80.0)
    c = BalanceMpcCore(body, CostWeights(), MpcParameters())
    a = body.hip_torque_max_Nm / body.trunk_inertia_kgm2
    flagged, caught = 0, 0
    lo = body.theta_min_rad
    for theta, rate, acc in [(0.45, 1.2, 0.0), (0.5, 1.3, 2.0), (0.55, 1.0, -5.0),
                             (0.4, 1.9, 0.0), (0.5, 1.6, 0.0), (0.58, 0.9, 3.0),
                             (0.3, 3.0, 0.0), (0.5, 2.0, 0.0), (0.2, 0.8, 0.0),
                             (0.0, 1.5, 0.0), (lo + 0.1, -2.5, 0.0), (lo + 0.3, -1.0, 0.0)]:
        state = MeasuredState(com=np.array([X0, 0.3, 0.0]),
                              trunk=np.array([theta, rate, acc]), feet=np.zeros((2, 3)))
        for sch in (c.schedule_for(GaitState(), 0.0, 1.0, 1.0, None),
                    c.schedule_for(GaitState(), 0.0, 0.17, 0.3, RIGHT)):
            why = c.trunk_bound_unreachable(state.trunk, sch.dt)
            qp = c.builder.build(state, sch)
            ref = solve_clarabel(qp)
            if why:
                flagged += 1
                assert "trunk bound unreachable" in why
                assert not (ref.success and qp.max_violation(ref.x) < 1e-5), (theta, rate)
                cand = c.solve_schedule(state, sch)
                assert not cand.solution.success and cand.solution.status == why
                assert cand.qp is None  # neither built nor solved
            # The clear cases: the continuous stopping distance well past the bound.
            bound = body.theta_max_rad if rate > 0 else body.theta_min_rad
            stop = rate**2 / (2 * a)
            if acc == 0.0 and abs(bound - theta) < stop - 0.05:
                caught += 1
                assert why, (theta, rate)
            if acc == 0.0 and abs(bound - theta) > stop + 0.05:  # and the clear reverse
                assert not why, (theta, rate)
    assert flagged >= 8 and caught >= 6


def test_trunk_precheck_is_off_without_the_hip_strategy():
    """With the hip strategy off the trunk is locked: nothing to precheck."""
    c = core(hip_strategy=False)
    assert c.trunk_bound_unreachable(np.array([1.5, 5.0, 0.0]), np.full(20, 0.05)) == ""


def test_unsolvable_tick_within_the_budget(caplog):
    """The real-time iteration (`max_qps_per_tick`, stepping allowed) on a state it
    finds no plan for (the CoM at 2 m/s over feet together) stays within its budget
    of QP solves (Clarabel counted), keeps the last good plan and logs it; with no
    plan to keep it reports the state unrecoverable (checked by Clarabel). A state
    the reach bound proves hopeless (the CoM 1 m ahead of the feet, at 3 m/s) is
    unrecoverable on that tick, within the budget, with a good plan to keep."""
    from balance_mpc.models.parameters import CLARABEL_QP_COST
    budget = 4
    c = core(max_qps_per_tick=budget)
    good, gait = c.plan(0.0, [X0, 0.1, 0.0], np.zeros(3), FEET, GaitState())
    assert good.status == STATUS_OK
    with caplog.at_level(logging.WARNING, logger="balance_mpc.planner"):
        kept, _ = c.plan(0.05, [X0, 2.0, 0.0], np.zeros(3), FEET, gait, good)
    assert c.stats.qp_solves + CLARABEL_QP_COST * c.stats.clarabel_solves <= budget
    assert kept.status == STATUS_KEPT_LAST_PLAN and kept.start_time_s == 0.0
    assert "keeping the last good plan" in caplog.text
    lost, _ = c.plan(0.05, [X0, 2.0, 0.0], np.zeros(3), FEET, gait, None)
    assert c.stats.budget_used <= budget and c.stats.clarabel_solves >= 1
    assert lost.status == STATUS_UNRECOVERABLE
    hopeless, _ = c.plan(0.05, [1.0, 3.0, 0.0], np.zeros(3), FEET, gait, good)
    assert c.stats.budget_used <= budget
    assert hopeless.status == STATUS_UNRECOVERABLE and "legs' reach" in hopeless.message


@pytest.mark.parametrize("swing", [False, True])
def test_reach_bound_only_where_every_schedule_fails(swing):
    """`reach_lost` (no schedule keeps the CoM within reach until a foot can land)
    holds only where the converged search, every schedule it tries re-checked by
    Clarabel, finds no feasible plan, on sweeps of CoM speeds from double support
    (0..3.6 m/s) and in a swing 0.05 s old (0..6 m/s, where a foot may land after
    0.1 s); from double support it holds from the issue's state (the CoM at 3 m/s
    over feet together) on. The least CoM motion it takes is, at its
    nodes, the capture-point solution with the CoP on the toe's bound (closed form,
    within 2 cm over 0.15 s: c'' piecewise linear against the exact exponential)."""
    c = converged_core()
    gait, t = GaitState(), 0.0
    if swing:
        gait = GaitState(swing_foot=RIGHT, liftoff_time_s=0.0, touchdown_time_s=0.3)
        t = 0.05
    lost_from = None
    for v in np.arange(0.0, 6.01 if swing else 3.61, 0.3):
        state = standing_state(v)
        why = c.reach_lost(state, gait, t)
        if why:
            lost_from = v if lost_from is None else lost_from
            plan, _ = c.plan(t, state.com, state.trunk, FEET, gait, None)
            assert plan.status == STATUS_UNRECOVERABLE and "legs' reach" in plan.message
        else:
            assert lost_from is None, v   # monotone in the speed
    assert lost_from is not None and (swing or lost_from <= 3.0)
    if not swing:
        assert c.reach_lost(standing_state(3.0), gait, 0.0)
        from balance_mpc.models.lip_flywheel import cop_coefficients
        kc, kt = cop_coefficients(B)
        z = B.toe_from_ankle_m + kt * B.hip_torque_max_Nm / B.trunk_inertia_kgm2
        w, tt = 1.0 / np.sqrt(kc), 0.15
        exact = z + (X0 - z) * np.cosh(w * tt) + 3.0 / w * np.sinh(w * tt)
        reached = float(c.reach_lost(standing_state(3.0), gait, 0.0).split(
            "it is at ")[1].split(" m")[0])
        assert reached == pytest.approx(exact, abs=0.02)


def _record_schedules(c):
    """The (schedule, d1, d2) of every `solve_schedule` call on core c from now on."""
    solved = []
    solve = c.solve_schedule

    def recording(state, schedule, d1=0.0, d2=0.0, **kwargs):
        solved.append((schedule, d1, d2))
        return solve(state, schedule, d1, d2, **kwargs)

    c.solve_schedule = recording
    return solved


def _swinging_core_within_budget(budget=4):
    """A core with a budget, and the gait after a push tick from double support (a
    swing in progress), with the push tick's plan."""
    c = core(max_qps_per_tick=budget)
    plan, gait = c.plan(0.0, [X0, 0.8, 0.0], np.zeros(3), FEET, GaitState())
    assert plan.status == STATUS_OK and gait.swing_foot != DOUBLE_SUPPORT
    return c, plan, gait


def _daqp_unsettled():
    """What `DenseQpSolver.solve` returns for a QP daqp finds infeasible when the
    budget leaves Clarabel out."""
    from balance_mpc.systems.planner.qp_solver import _NOT_RECHECKED, QpSolution
    return QpSolution(False, None, np.inf, "daqp", f"infeasible{_NOT_RECHECKED}", 12, 0.0)


def test_push_tick_probe_within_the_budget_has_the_longest_later_steps():
    """In double support, the real-time iteration's first look at a step is a first
    step of the nominal duration with every later one as long as allowed, and that is
    where its cold search is centred."""
    c = core(max_qps_per_tick=4)
    solved = _record_schedules(c)
    searches = []
    new_search = c.new_search
    c.new_search = lambda *a, **k: searches.append(new_search(*a, **k)) or searches[-1]
    c.plan(0.0, [X0, 0.8, 0.0], np.zeros(3), FEET, GaitState())
    m = c.mpc
    asked = [(len(s.steps), d1, d2) for s, d1, d2 in solved]
    assert asked[0][0] == 0 and asked[1][0] >= 2  # standing, then a step and more
    assert asked[1][1:] == (m.step_duration_s, m.max_step_duration_s)
    cold = [s for s in searches if s.cold]
    assert cold and cold[0].center_s == (m.step_duration_s, m.max_step_duration_s)


def test_single_support_tick_rechecks_the_other_schedule_before_failing():
    """In a swing, within the budget: when daqp settles neither schedule (stepping on,
    stopping after this step) and Clarabel finds the searched one infeasible, Clarabel
    checks the other before the tick is declared infeasible; the plan is then the
    other's, within the budget, and the failure's status no longer says "not
    re-checked"."""
    from balance_mpc.systems.planner.qp_solver import QpSolution
    c, plan, gait = _swinging_core_within_budget()
    real_solve = c.solver.solve

    def daqp_unsettled(qp, key, **kwargs):
        if kwargs.get("allow_clarabel", True):
            return real_solve(qp, key, **kwargs)
        return _daqp_unsettled()

    c.solver.solve = daqp_unsettled
    rechecked = []
    real_recheck = c.recheck

    def first_infeasible(cand):
        rechecked.append((cand.schedule.keep_stepping, cand.solution.status))
        if len(rechecked) == 1:
            c.stats.clarabel_solves += 1  # as a Clarabel solve would count
            return cand.__class__(cand.d1, cand.d2, cand.schedule, cand.qp, QpSolution(
                False, None, np.inf, "daqp+clarabel",
                "daqp: infeasible; clarabel: PrimalInfeasible", 12, 0.0,
                clarabel_solves=1))
        return real_recheck(cand)

    c.recheck = first_infeasible
    new, _ = c.plan(0.05, [X0 + 0.04, 0.75, 0.0], np.zeros(3),
                    np.array([0, 0, 0, 1, 0.02, 0.3, 0, 0.0]), gait, plan)
    assert [k for k, _ in rechecked[:2]] in ([True, False], [False, True]), rechecked
    assert new.status == STATUS_OK, new.status
    assert c.stats.budget_used <= 4


def test_single_support_tick_does_not_let_a_schedule_win_by_default():
    """In a swing, within the budget: when daqp settles the searched schedule but not
    the other (stepping on, or stopping after this step), Clarabel checks the other
    before the two are compared, so that the decision is the one made when daqp
    settles both. On this state stopping wins; left unchecked, stepping on would win
    by default."""
    decisions, rechecked = {}, []
    for daqp_settles_both in (True, False):
        c, plan, gait = _swinging_core_within_budget()
        searched = gait.search.keep_stepping
        real_solve, real_recheck = c.solver.solve, c.recheck

        def solve(qp, key, settles=daqp_settles_both, searched=searched,
                  real_solve=real_solve, **kwargs):
            if not settles and not kwargs.get("allow_clarabel", True) \
                    and qp.schedule.keep_stepping != searched:
                return _daqp_unsettled()
            return real_solve(qp, key, **kwargs)

        def recheck(cand, settles=daqp_settles_both, real_recheck=real_recheck):
            rechecked.append((settles, cand.schedule.keep_stepping))
            return real_recheck(cand)

        c.solver.solve, c.recheck = solve, recheck
        new, g = c.plan(0.15, [X0 + 0.1, 0.5, 0.0], np.zeros(3),
                        np.array([0, 0, 0, 1, 0.02, 0.3, 0, 0.0]), gait, plan)
        assert new.status == STATUS_OK, new.status
        assert c.stats.budget_used <= 4
        decisions[daqp_settles_both] = g.keep_stepping
    assert decisions[True] is False  # the state: stopping after this step wins
    assert decisions[False] is decisions[True], decisions
    assert (False, not searched) in rechecked, rechecked


def test_recheck_drops_the_not_rechecked_note():
    """A daqp failure left for later says so; once Clarabel has checked it, the
    status says what both solvers found, without the note."""
    c = core()
    sch = c.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT)
    cand = c.solve_schedule(standing_state(0.3), sch)
    unsettled = _daqp_unsettled()
    sol = c.solver.recheck(cand.qp, sch.key(), unsettled)
    assert sol.success and sol.clarabel_solves == 1
    # An infeasible QP: the standing schedule 1 m behind the CoM at 3 m/s.
    hopeless = MeasuredState(com=np.array([1.0, 3.0, 0.0]), trunk=np.zeros(3),
                             feet=np.zeros((2, 3)))
    stand = c.schedule_for(GaitState(), 0.0, 1.0, 1.0, None)
    bad = c.solve_schedule(hopeless, stand, clarabel=False, verify_failure=False)
    assert bad.qp is not None and not bad.solution.success, bad.solution.status
    out = c.solver.recheck(bad.qp, stand.key(), unsettled)
    assert not out.success and out.clarabel_solves == 1
    assert "not re-checked" not in out.status and out.status.startswith(
        "daqp: infeasible; clarabel:"), out.status


def test_swing_tick_evaluates_the_other_schedule_at_its_own_durations():
    """In a swing, within the budget, the schedule not searched (stepping on, or
    stopping after this step) is evaluated at its own last durations
    (`DurationSearch.other_s`), not at the searched one's, and those durations are
    carried to the next tick."""
    import dataclasses
    c, plan, gait = _swinging_core_within_budget()
    search = gait.search
    assert search is not None and search.other_s is None
    elapsed = 0.05 - gait.liftoff_time_s
    other = (search.center_s[0] + 0.04, 0.45)
    gait = dataclasses.replace(gait, search=dataclasses.replace(search, other_s=other))
    solved = _record_schedules(c)
    new, new_gait = c.plan(0.05, [X0 + 0.04, 0.75, 0.0], np.zeros(3),
                           np.array([0, 0, 0, 1, 0.02, 0.3, 0, 0.0]), gait, plan)
    assert new.status == STATUS_OK
    (lo1, hi1), (lo2, hi2) = c.duration_bounds(gait, 0.05)
    mine = (round(float(np.clip(search.center_s[0] - elapsed, lo1, hi1)), 9),
            round(float(np.clip(search.center_s[1], lo2, hi2)), 9))
    theirs = (round(float(np.clip(other[0] - elapsed, lo1, hi1)), 9),
              round(float(np.clip(other[1], lo2, hi2)), 9))
    assert mine != theirs
    asked = [(s.keep_stepping, round(d1, 9), round(d2, 9)) for s, d1, d2 in solved]
    assert asked[0] == (search.keep_stepping, *mine)
    assert asked[1] == (not search.keep_stepping, *theirs)
    carried = new_gait.search
    if carried.keep_stepping == search.keep_stepping:
        assert carried.other_s == other
    else:
        # The other won: a search of it starts from its own durations, and the old
        # centre is the other schedule's durations from now on.
        assert carried.origin_s == pytest.approx((theirs[0] + elapsed, theirs[1]))
        assert carried.other_s == pytest.approx((mine[0] + elapsed, mine[1]))


@pytest.mark.parametrize("budget", [None, 4])
def test_feet_a_centimetre_and_a_half_apart_are_grouped(budget):
    """A body at rest with its feet 1.5 cm apart (a grouping step that landed short)
    is not grouped (feet_grouped_m = 1 cm, what the Fig 4 and Fig 5 tests ask): the
    tick plans the grouping step, the rear foot onto the front foot's x; with
    feet_grouped_m = 2 cm (the step threshold, as before) it stands. Both with the
    converged search and with the real-time iteration."""
    x_front = 0.015
    com = np.array([0.5 * x_front + X0, 0.0, 0.0])
    feet = np.array([0.0, 0, 0, 1, x_front, 0, 0, 1])
    for grouped_m, steps in ((0.01, True), (0.02, False)):
        c = core(max_qps_per_tick=budget, feet_grouped_m=grouped_m)
        plan, gait = c.plan(1.0, com, np.zeros(3), feet, GaitState())
        assert plan.status == "ok"
        if steps:
            assert gait.grouping and gait.swing_foot == 0
            assert gait.target_m == pytest.approx(x_front, abs=1e-9)
        else:
            assert gait.swing_foot < 0 and not gait.grouping


def test_contact_flags_that_agree_with_the_gait_change_nothing():
    """`read_contacts` returns the gait unchanged when the feet_state's in_contact
    flags agree with it (both feet down in double support, the swing foot up in a
    swing), when the foot that has just landed by the gait's clock is still flagged
    up (within LANDING_FREEZE_S of its touch-down), and when both are flagged up
    (not used); a foot the gait has down but flagged up becomes the swing in
    progress, lifted off now, starting where it is measured."""
    from balance_mpc.systems.planner.sparse_qp import LANDING_FREEZE_S
    c = core()

    def flags(left, right, x=(0.0, 0.0)):
        return np.array([[x[0], 0, 0, left], [x[1], 0, 0, right]], float)

    ds = GaitState()
    swing = GaitState(swing_foot=RIGHT, liftoff_time_s=0.0, touchdown_time_s=0.3)
    landed = c.advance_gait(swing, 0.3)
    assert landed.swing_foot == DOUBLE_SUPPORT
    assert c.read_contacts(ds, 0.1, flags(1, 1)) is ds
    assert c.read_contacts(swing, 0.1, flags(1, 0)) is swing
    assert c.read_contacts(landed, 0.3, flags(1, 0)) is landed
    assert c.read_contacts(landed, 0.3 + 0.5 * LANDING_FREEZE_S, flags(1, 0)) is landed
    assert c.read_contacts(ds, 0.1, flags(0, 0)) is ds
    held = c.read_contacts(landed, 0.3 + 2 * LANDING_FREEZE_S, flags(1, 0))
    assert held.swing_foot == RIGHT and held.liftoff_time_s == 0.3 + 2 * LANDING_FREEZE_S
    up = c.read_contacts(ds, 0.1, flags(0, 1, x=(0.05, 0.0)))
    assert up.swing_foot == LEFT and up.liftoff_time_s == 0.1 and up.target_m == 0.05
    assert up.touchdown_time_s > 0.1 and up.search is None


def _grouping_candidate(com):
    """The grouping step of the right foot (behind, at -0.12 m) onto the left (at 0),
    solved from `com` at rest in the trunk."""
    c = converged_core()
    state = MeasuredState(com=np.asarray(com, float), trunk=np.zeros(3),
                          feet=np.array([[0.0, 0, 0], [-0.12, 0, 0]]))
    schedule = c.schedule_for(GaitState(), 0.0, 0.3, 0.3, RIGHT, False,
                              fixed_landing_m=0.0)
    cand = c.solve_schedule(state, schedule, 0.3, 0.3)
    assert cand.solution.success
    return c, state, cand


def test_a_loaded_foot_lifts_off_only_after_the_cop_has_left_it():
    """The CoP (8) now under the foot that is to step (z = -0.14 m, behind the other
    foot's heel at -0.067 m, as after a backward step): the step lifts off one
    interval later, and the plan's CoP, sampled every 1 ms, lies in the hull of both
    soles before the lift-off and in the stance sole from the lift-off on (within
    1e-6 m at the nodes, and within 1 mm between them)."""
    kc = B.com_height_m / B.gravity_mps2
    com = [-0.04, 0.0, (-0.04 + 0.14) / kc]
    c, state, cand = _grouping_candidate(com)
    T = c.mpc.period_s
    first = cand.schedule.steps[0]
    assert first.liftoff_s == pytest.approx(T)
    plan = c.assemble_plan(0.0, cand, state)
    assert plan.steps[0].liftoff_time_s == pytest.approx(T)
    heel, toe = B.heel_from_ankle_m, B.toe_from_ankle_m
    assert plan.cop[0] == pytest.approx(-0.14, abs=1e-9)
    for t in np.arange(0.0, first.touchdown_s + 1e-9, 1e-3):
        z = cop(plan.com_at(t), plan.trunk_at(t), B)
        lo, hi = (-0.12 + heel, toe) if t < T else (heel, toe)
        tol = 1e-6 if np.isclose(t % T, 0.0, atol=1e-9) else 1e-3
        assert lo - tol <= z <= hi + tol, (t, z)


def test_an_unloaded_foot_lifts_off_now():
    """The CoP (8) now on the stance sole (z = 0.0 m, the CoM still above it): the
    step lifts off at the plan's start."""
    _, _, cand = _grouping_candidate([0.0, 0.0, 0.0])
    assert cand.schedule.steps[0].liftoff_s == 0.0


def test_a_step_landing_within_the_first_interval_does_not_wait():
    """A step from double support that lands before the first node (0.1 s on a grid of
    0.2 s) cannot wait an interval for the CoP to leave its foot: it lifts off now
    (the same loaded state waits on the default grid)."""
    kc = B.com_height_m / B.gravity_mps2
    state = MeasuredState(com=np.array([-0.04, 0.0, (-0.04 + 0.14) / kc]),
                          trunk=np.zeros(3), feet=np.array([[0.0, 0, 0], [-0.12, 0, 0]]))
    problem = MpcProblem(B, CostWeights(), MpcParameters())
    for period, d1, waits in ((0.2, 0.1, False), (0.05, 0.3, True)):
        schedule = build_schedule(horizon_intervals=5, period_s=period,
                                  first_swing_foot=RIGHT, d1_s=d1, keep_stepping=False,
                                  fixed_landing_m=0.0)
        assert problem.first_liftoff_waits(state, schedule) is waits
