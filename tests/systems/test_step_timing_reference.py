"""Tests of the Ipopt reference of the step-timing problem
(balance_mpc.systems.planner.step_timing_reference), and of the production path against it.

The reference solves (21) with the durations as decisions, jointly with the QP's
variables, by Ipopt; the production path (BalanceMpcCore.iterate_durations without a
budget: the converged search) searches one duration at a time with a QP per
evaluation. Each state of a small set is solved by both, each on a fresh planner core
(the production path's result depends on the warm starts its QP workspaces hold),
once per test session.
"""

import math
import time
from dataclasses import dataclass

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

from balance_mpc.models import quintic
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.planner.duration_search import cold_scan
from balance_mpc.systems.planner.core import (DOUBLE_SUPPORT, BalanceMpcCore, Candidate,
                                          GaitState)
from balance_mpc.systems.planner.sparse_qp import MeasuredState
from balance_mpc.systems.plan import RIGHT
from balance_mpc.systems.planner.step_timing_reference import (IpoptReference, _Problem, exact_qp_cost,
                                                        solve_durations_with_ipopt)

BODY = BodyParameters()
MPC = MpcParameters()
DURATION_TOLERANCE_S = 0.01
COST_TOLERANCE = 1e-3          # relative
QP_COST_TOLERANCE = 1e-6       # relative: Ipopt's x against the QP's optimum at its d


def AtRest(speed):
    """Double support, feet together at x = 0, the CoM above mid-foot with the
    post-impact velocity `speed` (m/s)."""
    return MeasuredState(com=np.array([BODY.standing_com_from_ankle_m, speed, 0.0]),
                         trunk=np.zeros(3), feet=np.zeros((2, 3)))


def MidSwing():
    """0.1 s into a 0.3 s step of 0.2 m by the right foot, the CoM moving at 1 m/s:
    (state, gait, t)."""
    coefficients = quintic.quintic_coefficients(0.0, 0.0, 0.0, 0.2, 0.3)
    feet = np.zeros((2, 3))
    feet[RIGHT] = [quintic.evaluate(coefficients, 0.1, k) for k in range(3)]
    state = MeasuredState(com=np.array([BODY.standing_com_from_ankle_m + 0.1, 1.0, 0.0]),
                          trunk=np.zeros(3), feet=feet)
    gait = GaitState(swing_foot=RIGHT, liftoff_time_s=0.0, touchdown_time_s=0.3,
                     target_m=0.2, durations_s=(0.3, 0.3))
    return state, gait, 0.1


# name -> (alpha3, state, gait, t)
CASES = {
    "rest_0.8": (300.0, AtRest(0.8), GaitState(), 0.0),
    "rest_1.0": (300.0, AtRest(1.0), GaitState(), 0.0),
    "rest_1.2": (300.0, AtRest(1.2), GaitState(), 0.0),
    "rest_1.0_table_I": (200.0, AtRest(1.0), GaitState(), 0.0),
    "mid_swing": (300.0, *MidSwing()),
}

@dataclass
class Run:
    """One state solved by both paths."""

    production: Candidate
    production_time_s: float
    reference: IpoptReference
    core: BalanceMpcCore


_RUNS = {}


def Solve(name) -> Run:
    """Both paths on one state, each on a fresh core (cached for the session)."""
    if name not in _RUNS:
        alpha3, state, gait, t = CASES[name]
        weights = CostWeights(alpha3=alpha3)
        core = BalanceMpcCore(BODY, weights, MPC)
        start = time.perf_counter()
        # Centred on the cold scan's first point (D1 the step's total duration, as
        # the search has it), which the search then asks for first: the QPs it
        # solves, in order, are the search's alone.
        (lo1, hi1), b2 = core.duration_bounds(gait, t)
        elapsed = t - gait.liftoff_time_s if gait.swing_foot != DOUBLE_SUPPORT else 0.0
        (first, *_), *_ = cold_scan((lo1 + elapsed, hi1 + elapsed), b2, True)[0]
        production = core.iterate_durations(state, gait, t, RIGHT, core.new_search(
            gait, t, True, first, cold=True))
        production_time = time.perf_counter() - start
        reference = solve_durations_with_ipopt(BalanceMpcCore(BODY, weights, MPC), state,
                                               gait, t, RIGHT)
        _RUNS[name] = Run(production, production_time, reference, core)
    return _RUNS[name]


def Cell(name, d):
    """The cell of durations d of a case (the reference's internals)."""
    alpha3, state, gait, t = CASES[name]
    problem = _Problem(BalanceMpcCore(BODY, CostWeights(alpha3=alpha3), MPC), state, gait,
                       t, RIGHT, True)
    cell, point = problem.cell_near(np.asarray(d, float))
    return problem, cell, point


def test_functions_derivatives_match_finite_differences():
    """The cost and constraint functions' AutoDiffXd derivatives (exact in x, central
    differences of the matrices in d) equal central differences of their float values,
    in d and in x, at a point inside a cell; and the cost equals the QP's (21)."""
    _, state, gait, t = CASES["rest_1.0"]
    problem, cell, point = Cell("rest_1.0", (0.18, 0.205))
    qp = problem.core.problem.build(state, problem.schedule(point))
    rng = np.random.default_rng(0)
    x = rng.normal(size=cell.layout.nx) * cell.x_scale * 0.1
    z = cell.pack(point, x)
    assert math.isclose(cell.cost_function(z), qp.cost(x), rel_tol=1e-7)
    zad = InitializeAutoDiff(z)
    cost_gradient = cell.cost_function(zad).derivatives()
    rows = ExtractValue(cell.constraint_function(zad)).ravel()
    jacobian = ExtractGradient(cell.constraint_function(zad))
    np.testing.assert_allclose(rows, cell.constraint_function(z), atol=1e-12)
    for i in [0, 1] + list(rng.choice(np.arange(2, z.size), 12, replace=False)):
        h = 1e-5 if i < 2 else 1e-4
        e = np.zeros(z.size)
        e[i] = h
        fd = (cell.cost_function(z + e) - cell.cost_function(z - e)) / (2 * h)
        assert math.isclose(cost_gradient[i], fd, rel_tol=1e-4, abs_tol=1e-6), i
        fd = (cell.constraint_function(z + e) - cell.constraint_function(z - e)) / (2 * h)
        np.testing.assert_allclose(jacobian[:, i], fd, rtol=1e-4, atol=1e-6)


def test_cell_polygon_holds_one_qp_shape():
    """Every point of a cell's polygon has the cell's QP shape (its key), and a point
    just across each of the polygon's edges has another: the linear constraints Ipopt
    is given are exactly the cell's."""
    problem, cell, point = Cell("rest_1.0", (0.18, 0.205))
    (lo1, hi1), (lo2, hi2) = problem.box
    inside = 0
    for a in np.linspace(lo1, hi1, 40):
        for b in np.linspace(lo2, hi2, 40):
            d = np.array([a, b])
            if np.all(cell.G @ d <= cell.h):
                inside += 1
                assert problem.key_at(d) == cell.key, d
    assert inside > 0
    crossed = 0
    for g, h in zip(cell.G, cell.h):
        # The Chebyshev centre projected onto the edge's line (rows are unit length),
        # then just beyond it.
        across = cell.center + (h - g @ cell.center + 3 * problem.margin) * g
        if lo1 <= across[0] <= hi1 and lo2 <= across[1] <= hi2:
            crossed += 1
            assert problem.key_at(across) != cell.key, (g, h)
    assert crossed >= 1


def test_cell_rows_are_the_qp_constraints_at_every_point():
    """At points spread over a cell, the cell's rows, those of its constraint function
    (which depend on d) and its linear rows (which do not: fixed at the cell's
    centre), are together the QP's constraints at that point: one row per finite bound
    of the QP, valued A x less the lower bound or the upper bound less A x (to 1e-9),
    as many equalities as the QP has; and the linear rows are at least a third."""
    _, state, gait, t = CASES["rest_1.0"]
    problem, cell, point = Cell("rest_1.0", (0.18, 0.205))
    M, lower, upper = cell.fixed_rows()
    f_lower, f_upper = cell.bounds()
    assert lower.size >= (lower.size + f_lower.size) / 3
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(40):
        d = point + rng.uniform(-0.02, 0.02, 2)
        if not np.all(cell.G @ d <= cell.h):
            continue
        checked += 1
        qp = problem.core.problem.build(state, problem.schedule(d))
        x = rng.normal(size=cell.layout.nx) * cell.x_scale
        ax = qp.constraint_values(x)
        lo, hi = np.isfinite(qp.l), np.isfinite(qp.u) & (qp.l != qp.u)
        expected = np.sort(np.concatenate([ax[lo] - qp.l[lo], qp.u[hi] - ax[hi]]))
        rows = np.concatenate([cell.constraint_function(cell.pack(d, x)),
                               M @ (x / cell.x_scale) - lower])
        np.testing.assert_allclose(np.sort(rows), expected, atol=1e-9, rtol=1e-9)
        assert (np.sum(f_upper == f_lower) + np.sum(upper == lower)
                == np.sum(qp.l == qp.u))
    assert checked >= 5


@pytest.mark.parametrize("name", list(CASES))
def test_reference_x_is_the_qp_optimum_at_its_durations(name):
    """Ipopt succeeds, its durations are within the bounds, and its x is the QP's
    optimum at its durations: its cost equals Clarabel's optimum of that QP and the
    production QP's (core.solve_schedule on a fresh core) to 1e-6 relative, and it
    meets the QP's constraints."""
    run = Solve(name)
    ref = run.reference
    assert ref.success, ref.solver_status
    (lo1, hi1), (lo2, hi2) = run.core.duration_bounds(CASES[name][2], CASES[name][3])
    assert lo1 - 1e-9 <= ref.d1 <= hi1 + 1e-9 and lo2 - 1e-9 <= ref.d2 <= hi2 + 1e-9
    assert ref.exact_qp_cost_gap < QP_COST_TOLERANCE, (ref.cost, ref.exact_qp_cost)
    assert ref.qp_cost_gap < QP_COST_TOLERANCE, (ref.cost, ref.qp_cost)
    alpha3, state, gait, t = CASES[name]
    core = BalanceMpcCore(BODY, CostWeights(alpha3=alpha3), MPC)
    qp = core.problem.build(state, core.schedule_for(gait, t, ref.d1, ref.d2, RIGHT))
    assert qp.max_violation(ref.x) < 1e-7
    assert math.isclose(qp.cost(ref.x), ref.cost, rel_tol=1e-9)


def ExactCost(qp):
    """The optimal cost of a QP by Clarabel, an interior-point method (OSQP's polished
    optima were seen up to 1e-4 relative below it, violating constraints by ~1e-6)."""
    cost = exact_qp_cost(qp)
    assert math.isfinite(cost), "Clarabel did not solve the QP"
    return cost


@pytest.mark.parametrize("name", list(CASES))
def test_reference_is_not_beaten_on_a_grid_of_durations(name):
    """No point of a 0.03 s grid of (D1, D2) over the duration bounds has a lower QP
    optimum than the reference's cost (to 1e-6 relative; the grid's QPs are solved by
    the production path, and those within 1e-3 of the reference again by Clarabel):
    the reference found the best basin, not just a local optimum."""
    ref = Solve(name).reference
    alpha3, state, gait, t = CASES[name]
    core = BalanceMpcCore(BODY, CostWeights(alpha3=alpha3), MPC)
    (lo1, hi1), (lo2, hi2) = core.duration_bounds(gait, t)
    close = []
    for a in np.linspace(lo1, hi1, int(round((hi1 - lo1) / 0.03)) + 1):
        for b in np.linspace(lo2, hi2, int(round((hi2 - lo2) / 0.03)) + 1):
            sch = core.schedule_for(gait, t, float(a), float(b), RIGHT)
            candidate = core.solve_schedule(state, sch, float(a), float(b))
            if candidate.cost < ref.cost * (1 + 1e-3):
                close.append(candidate.qp)
    best = min([ExactCost(qp) for qp in close], default=math.inf)
    assert ref.cost <= best * (1 + 1e-6), (ref.cost, best)


@pytest.mark.parametrize("name", list(CASES))
def test_production_agrees_with_reference(name):
    """The production path (the duration search from a cold scan, without a budget)
    finds the reference's durations to 0.01 s and its optimal cost to 1e-3
    relative."""
    run = Solve(name)
    p, ref = run.production, run.reference
    assert abs(p.d1 - ref.d1) <= DURATION_TOLERANCE_S, (p.d1, ref.d1)
    assert abs(p.d2 - ref.d2) <= DURATION_TOLERANCE_S, (p.d2, ref.d2)
    assert abs(p.cost - ref.cost) <= COST_TOLERANCE * ref.cost, (p.cost, ref.cost)


@pytest.mark.parametrize("name", list(CASES))
def test_wall_time_ratio(name, capsys):
    """Both wall times are measured on the same state, and printed with their ratio
    (and both solutions); the reference, a nonlinear program per cell, is the slower."""
    run = Solve(name)
    p, ref = run.production, run.reference
    ratio = ref.wall_time_s / run.production_time_s
    with capsys.disabled():
        print(f"\n{name}: production D = ({p.d1:.4f}, {p.d2:.4f}) s, cost {p.cost:.6f}, "
              f"{run.production_time_s:.2f} s | Ipopt D = ({ref.d1:.6f}, {ref.d2:.6f}) s, "
              f"cost {ref.cost:.9f}, {ref.wall_time_s:.1f} s ({ref.ipopt_solves} Ipopt "
              f"solves) | dD = ({p.d1 - ref.d1:+.4f}, {p.d2 - ref.d2:+.4f}) s, dcost "
              f"{(p.cost - ref.cost) / ref.cost:+.2e} | time ratio {ratio:.0f}")
    assert math.isfinite(ratio) and ratio > 1.0


def test_reference_without_stepping_on():
    """With keep_stepping=False (only D1 is a decision) the reference's D1 and cost
    match the best of a 0.005 s scan of D1 (to one scan step, and 1e-4 relative)."""
    alpha3, state, gait, t = CASES["rest_1.0"]
    core = BalanceMpcCore(BODY, CostWeights(alpha3=alpha3), MPC)
    ref = solve_durations_with_ipopt(core, state, gait, t, RIGHT, keep_stepping=False)
    assert ref.success and ref.exact_qp_cost_gap < QP_COST_TOLERANCE
    (lo1, hi1), _ = core.duration_bounds(gait, t)
    scan = [(core.solve_schedule(state, core.schedule_for(gait, t, a, 0.3, RIGHT, False),
                                 a, 0.3).cost, a)
            for a in np.arange(lo1, hi1 + 1e-9, 0.005)]
    best_cost, best_d1 = min(scan)
    assert ref.cost <= best_cost * (1 + 1e-4)
    assert abs(ref.d1 - best_d1) <= 0.005 + 1e-9


RTI_BUDGET = MpcParameters().max_qps_per_tick  # the production tick's (4)
RTI_TICKS = 60


@pytest.mark.parametrize("name", list(CASES))
def test_real_time_iteration_converges_on_a_frozen_state(name):
    """The real-time iteration (`iterate_durations`, at most RTI_BUDGET QP solves a
    tick, Clarabel counted: the production default), repeated on a frozen state from what the planner's ticks
    start (a cold search from double support, a warm one around the step's durations
    in a swing), reaches the Ipopt reference's durations to 0.01 s and its cost to
    1e-3 relative within RTI_TICKS ticks, and stays there (the last 5 ticks); every
    tick is within its budget; and the search it carries, remade from its data alone
    (no cached generator), is the cached one."""
    ref = Solve(name).reference
    alpha3, state, gait, t = CASES[name]
    core = BalanceMpcCore(BODY, CostWeights(alpha3=alpha3),
                          MpcParameters(max_qps_per_tick=RTI_BUDGET))
    d = core.mpc.step_duration_s
    in_swing = gait.swing_foot != DOUBLE_SUPPORT
    search = core.new_search(gait, t, True, gait.durations_s if in_swing else (d, d),
                             cold=not in_swing)
    close, ends = [], []
    for _ in range(RTI_TICKS):
        with core.tick() as stats:
            c = core.iterate_durations(state, gait, t, RIGHT, search)
        assert stats.budget_used <= RTI_BUDGET
        search = c.search
        ends.append(search.cold)
        close.append(abs(c.d1 - ref.d1) <= DURATION_TOLERANCE_S
                     and abs(c.d2 - ref.d2) <= DURATION_TOLERANCE_S
                     and abs(c.cost - ref.cost) <= COST_TOLERANCE * ref.cost)
    assert not ends[-1], "the cold search has not ended"  # (a warm one follows it)
    assert close[-5:] == [True] * 5, (c.d1, c.d2, c.cost, ref.d1, ref.d2, ref.cost, close)
    cached = core.searcher.resume(search)
    replayed = search.remake(core.mpc.duration_tolerance_s)
    assert replayed is not cached and replayed.values == cached.values
    assert replayed.pending == cached.pending and replayed.done == cached.done


def test_real_time_iteration_with_a_large_budget_ends_each_tick():
    """With a budget larger than a whole search, a tick on a frozen state still ends
    (one warm search after the one that finished, not a loop over cached points) and
    stays at the Ipopt reference."""
    ref = Solve("rest_0.8").reference
    alpha3, state, gait, t = CASES["rest_0.8"]
    core = BalanceMpcCore(BODY, CostWeights(alpha3=alpha3),
                          MpcParameters(max_qps_per_tick=400))
    search = core.new_search(gait, t, True, (0.3, 0.3), cold=True)
    for _ in range(3):
        with core.tick() as stats:
            c = core.iterate_durations(state, gait, t, RIGHT, search)
        search = c.search
        assert not search.cold and stats.budget_used < 400
        assert abs(c.d1 - ref.d1) <= DURATION_TOLERANCE_S
        assert abs(c.cost - ref.cost) <= COST_TOLERANCE * ref.cost
