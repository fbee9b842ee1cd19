"""One decision rule and one duration search, with or without a budget of QP solves."""

import numpy as np
import pytest

from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.planner.core import DOUBLE_SUPPORT, BalanceMpcCore, GaitState
from balance_mpc.systems.planner.supports import MeasuredState
from balance_mpc.systems.plan import STATUS_OK

B = BodyParameters()
W = CostWeights(alpha3=300.0)


def _pushed(speed: float):
    """Feet together at x = 0, the CoM above mid-foot at `speed` (m/s): (MeasuredState,
    the planner's feet_state input)."""
    state = MeasuredState(com=np.array([B.standing_com_from_ankle_m, speed, 0.0]),
                          trunk=np.zeros(3), feet=np.zeros((2, 3)))
    feet = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    return state, feet


@pytest.mark.parametrize("speed", [0.8, 1.0])
def test_without_a_budget_a_push_tick_ends_its_search(speed):
    """Without a budget (max_qps_per_tick = None) a push tick from double support runs
    the same rule as with one, its duration search driven to its end: it steps, with
    the durations of that search driven alone on the same state (to 0.01 s), and it
    carries the ended search in its gait state (remade from its values alone, the
    search is done), from which the next tick's warm search starts."""
    state, feet = _pushed(speed)
    core = BalanceMpcCore(B, W, MpcParameters(max_qps_per_tick=None))
    plan, gait = core.plan(0.0, state.com, state.trunk, feet, GaitState())
    assert plan.status == STATUS_OK and plan.steps
    assert gait.swing_foot != DOUBLE_SUPPORT and gait.search is not None
    assert gait.search.remake(core.mpc.duration_tolerance_s).done
    alone = BalanceMpcCore(B, W, MpcParameters(max_qps_per_tick=None))
    m = alone.mpc
    search = alone.new_search(GaitState(), 0.0, True,
                              (m.step_duration_s, m.max_step_duration_s), cold=True)
    answer = alone.iterate_durations(state, GaitState(), 0.0, gait.swing_foot, search)
    assert abs(gait.durations_s[0] - answer.d1) <= 0.01
    assert abs(gait.durations_s[1] - answer.d2) <= 0.01


@pytest.mark.parametrize("budget", [4, 8])
def test_a_budget_bounds_every_tick_of_the_same_rule(budget):
    """With a budget the push tick and the swing ticks after it (the state frozen)
    spend at most the budget (`TickStats.budget_used`), and the swing ticks carry the
    search from tick to tick until it ends at the answer of the search without a
    budget (to 0.01 s)."""
    state, feet = _pushed(0.8)
    core = BalanceMpcCore(B, W, MpcParameters(max_qps_per_tick=budget))
    _, gait = core.plan(0.0, state.com, state.trunk, feet, GaitState())
    assert core.stats.budget_used <= budget
    assert gait.search is not None and gait.search.cold
    for _ in range(100):
        with core.tick() as stats:
            cand = core.iterate_durations(state, GaitState(), 0.0, gait.swing_foot,
                                          gait.search)
        assert stats.budget_used <= budget
        gait.search = cand.search
        if not gait.search.cold:
            break
    assert not gait.search.cold, "the cold search has not ended in 100 ticks"
    unbounded = BalanceMpcCore(B, W, MpcParameters(max_qps_per_tick=None))
    m = unbounded.mpc
    answer = unbounded.iterate_durations(state, GaitState(), 0.0, gait.swing_foot,
                                         unbounded.new_search(
                                             GaitState(), 0.0, True,
                                             (m.step_duration_s, m.max_step_duration_s),
                                             cold=True))
    assert abs(gait.search.center_s[0] - answer.d1) <= 0.01
    assert abs(gait.search.center_s[1] - answer.d2) <= 0.01
