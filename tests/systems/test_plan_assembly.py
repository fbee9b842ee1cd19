"""The planner's plan assembly and gait functions, called on their own (no tick)."""

import dataclasses
import math

import numpy as np

from balance_mpc.models.parameters import BodyParameters, MpcParameters
from balance_mpc.systems.plan import (LEFT, RIGHT, STATUS_KEPT_LAST_PLAN, STATUS_NOT_STARTED,
                                      STATUS_UNRECOVERABLE)
from balance_mpc.systems.planner.gait import (DOUBLE_SUPPORT, GaitState, advance_gait,
                                              schedule_for)
from balance_mpc.systems.planner.plan_assembly import failed_tick_plan, resting_plan

B = BodyParameters()
M = MpcParameters()
COM = np.array([B.standing_com_from_ankle_m, 0.2, 0.0])
FEET_X = np.array([0.0, 0.1])


def _solved_plan(start_time_s: float):
    """A plan with a finite cost (as a solved one has), starting at start_time_s."""
    return dataclasses.replace(resting_plan(B, M, start_time_s, COM, np.zeros(3), FEET_X),
                               cost=1.0)


def test_a_failed_tick_keeps_a_solved_plan_while_it_covers_the_tick():
    """A tick that solved nothing keeps the last solved plan ("kept_last_plan"), with
    its own solve time and a message saying why, while that plan covers its time; past
    the plan's end, or with a resting plan (cost NaN) as the last one, it is
    "unrecoverable" on a resting plan of the tick's state; and a `reach_lost`
    sentence makes it "unrecoverable" even with a plan to keep, the sentence in the
    message."""
    last = _solved_plan(0.0)
    t = 0.5 * last.end_time_s
    kept = failed_tick_plan(B, M, t, None, last, "", COM, np.zeros(3), FEET_X, 0.004)
    assert kept.status == STATUS_KEPT_LAST_PLAN and kept.start_time_s == 0.0
    assert kept.solve_time_s == 0.004 and "keeping the last good plan" in kept.message

    late = failed_tick_plan(B, M, last.end_time_s + 0.1, None, last, "", COM,
                            np.zeros(3), FEET_X, 0.0)
    assert late.status == STATUS_UNRECOVERABLE and late.start_time_s == 0.0
    assert "no solved plan covers this time" in late.message

    never = failed_tick_plan(B, M, t, None, resting_plan(B, M, 0.0, COM, np.zeros(3),
                                                         FEET_X), "", COM, np.zeros(3),
                             FEET_X, 0.0)
    assert never.status == STATUS_UNRECOVERABLE and never.start_time_s == t
    assert math.isnan(never.cost)

    lost = failed_tick_plan(B, M, t, None, last, "the CoM leaves the legs' reach", COM,
                            np.zeros(3), FEET_X, 0.0)
    assert lost.status == STATUS_UNRECOVERABLE and "legs' reach" in lost.message


def test_resting_plan_holds_the_state_with_both_soles_as_support():
    """The resting plan is never solved (cost NaN, status "not_started" by default),
    spans the horizon N T from t, keeps the CoM velocity constant (zero jerk and
    acceleration) and supports the CoP on the hull of both soles."""
    p = resting_plan(B, M, 1.0, COM, np.zeros(3), FEET_X)
    assert p.status == STATUS_NOT_STARTED and math.isnan(p.cost)
    assert p.start_time_s == 1.0
    assert math.isclose(p.end_time_s, 1.0 + M.horizon_intervals * M.period_s)
    np.testing.assert_allclose(p.com[:, 1], COM[1])
    np.testing.assert_allclose(np.diff(p.com[:, 0]), COM[1] * M.period_s)
    assert np.all(p.support_min == FEET_X.min() + B.heel_from_ankle_m)
    assert np.all(p.support_max == FEET_X.max() + B.toe_from_ankle_m)


def test_advance_gait_lands_a_swing_and_lifts_the_next_foot_at_its_touchdown():
    """At its touch-down time a swing that keeps stepping hands over to the other foot,
    which lifts off at that touch-down and lands D2 later, at the planned next target;
    one that stops leaves double support with the other foot next. Before the
    touch-down nothing changes, and the schedule of the new swing has its lift-off
    that far in the past (s)."""
    swing = GaitState(swing_foot=RIGHT, liftoff_time_s=0.0, touchdown_time_s=0.3,
                      target_m=0.2, durations_s=(0.3, 0.25), keep_stepping=True,
                      next_target_m=0.45)
    assert advance_gait(swing, 0.29) == swing
    on = advance_gait(swing, 0.3)
    assert (on.swing_foot, on.liftoff_time_s, on.target_m) == (LEFT, 0.3, 0.45)
    assert math.isclose(on.touchdown_time_s, 0.55) and not on.keep_stepping
    sch = schedule_for(M, on, 0.35, 0.2, 0.25, on.swing_foot, keep_stepping=False)
    assert sch.steps[0].in_progress and math.isclose(sch.steps[0].liftoff_s, -0.05)
    stop = advance_gait(dataclasses.replace(swing, keep_stepping=False), 0.3)
    assert stop.swing_foot == DOUBLE_SUPPORT and stop.next_swing_foot == LEFT
