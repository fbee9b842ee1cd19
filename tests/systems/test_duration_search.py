"""The duration search as generators: scipy's bounded Brent to the last bit, and a
search driven a few points a tick that ends at the converged search's answer."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from balance_mpc.models.parameters import CostWeights, MpcParameters
from balance_mpc.systems.planner.duration_search import ResumableSearch, bounded_brent, cold_search
from balance_mpc.systems.planner.core import DOUBLE_SUPPORT, BalanceMpcCore
from balance_mpc.systems.planner.durations import INFEASIBLE_COST
from balance_mpc.systems.plan import RIGHT

from test_step_timing_reference import BODY, CASES, Solve  # noqa: E402


@pytest.mark.parametrize("f, bounds", [
    (lambda x: (x - 0.3) ** 2, (0.1, 0.6)),
    (lambda x: abs(x - 0.17) + 0.1 * math.sin(40 * x), (0.15, 0.6)),
    (lambda x: -x, (0.15, 0.6)),
    (lambda x: 1.0, (0.15, 0.6)),
])
def test_bounded_brent_is_scipys(f, bounds):
    """bounded_brent asks for the very points scipy's minimize_scalar(method="bounded")
    evaluates, in order, and answers its x and nfev exactly (smooth, kinked, monotone
    and flat functions)."""
    scipy_points = []
    res = minimize_scalar(lambda x: (scipy_points.append(x), f(x))[1], bounds=bounds,
                          method="bounded", options=dict(xatol=0.002))
    points, search = [], bounded_brent(*bounds, 0.002)
    x = next(search)
    with pytest.raises(StopIteration) as done:
        while True:
            points.append(x)
            x = search.send(f(x))
    xf, fx, num = done.value.value
    assert points == scipy_points
    assert (xf, fx, num) == (res.x, res.fun, res.nfev)


def _value(core, state, gait, t, elapsed):
    """The search's value of (D1 total, D2) (s), as the planner computes it: the
    optimal cost of the schedule with D1 - elapsed left, clipped to the bounds."""
    (lo1, hi1), _ = core.duration_bounds(gait, t)
    cache = {}

    def value(d1_total, d2):
        d1 = float(np.clip(d1_total - elapsed, lo1, hi1))
        k = (round(d1, 9), round(d2, 9))
        if k not in cache:
            cache[k] = core.solve_schedule(state, core.schedule_for(gait, t, d1, d2, RIGHT),
                                           d1, d2)
        c = cache[k].cost
        return (c if math.isfinite(c) else INFEASIBLE_COST) + 1e-9 * d1
    return value, cache


@pytest.mark.parametrize("name", list(CASES))
def test_search_driven_a_few_points_a_tick_ends_at_the_converged_answer(name):
    """The cold search driven 6 points a tick (ResumableSearch) on a state that holds
    still ends, after as many QPs as the converged search (iterate_durations without
    a budget) solves, at exactly its durations, which agree with Ipopt's to 0.01 s
    (test_step_timing_reference). Both search D1 as the step's total duration."""
    alpha3, state, gait, t = CASES[name]
    run = Solve(name)
    core = BalanceMpcCore(BODY, CostWeights(alpha3=alpha3), MpcParameters())
    elapsed = t - gait.liftoff_time_s if gait.swing_foot != DOUBLE_SUPPORT else 0.0
    value, cache = _value(core, state, gait, t, elapsed)
    (lo1, hi1), (lo2, hi2) = core.duration_bounds(gait, t)
    search = ResumableSearch(cold_search((lo1 + elapsed, hi1 + elapsed), (lo2, hi2),
                                         core.mpc.duration_tolerance_s, True))
    ticks = 0
    while not search.done:
        before = len(cache)
        search.advance(value, 6)
        ticks += 1
        assert len(cache) - before <= 6
        assert ticks < 40
    assert run.production.search is not None
    assert search.answer == run.production.search.center_s
    assert len(cache) == run.core.stats.qp_solves
    assert abs(search.answer[0] - elapsed - run.reference.d1) <= 0.01
    assert abs(search.answer[1] - run.reference.d2) <= 0.01
