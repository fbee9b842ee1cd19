"""The contact schedule: the double support between the steps of a stepping gait, the
grid around it, a step due to lift off later, and the side of the feet that keeps the
double support's hull linear."""

import numpy as np
import pytest

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.parameters import MpcParameters
from balance_mpc.systems.planner.schedule import build_schedule
from balance_mpc.systems.plan import LEFT, RIGHT
from balance_mpc.systems.planner.gait import GaitState, advance_gait
from balance_mpc.systems.planner.supports import (MeasuredState, support_direction,
                                                  supports)

_T = 0.05


class _Layout:
    """Step j's landing x is QP column 100 + j (only the columns' identity matters)."""

    @staticmethod
    def foot(j):
        return 100 + np.asarray(j)


def _keep_stepping(d1=0.3, d2=0.25, ds=0.03, **kwargs):
    return build_schedule(horizon_intervals=20, period_s=_T, first_swing_foot=RIGHT,
                          d1_s=d1, d2_s=d2, double_support_s=ds, **kwargs)


def _state(com_velocity=0.0, swing_target_m=None, feet_x=(0.0, 0.0)):
    return MeasuredState(com=np.array([0.0, com_velocity, 0.0]), trunk=np.zeros(3),
                         feet=np.array([[feet_x[0], 0, 0], [feet_x[1], 0, 0]], float),
                         swing_target_m=swing_target_m)


@pytest.mark.parametrize("ds", [0.02, 0.03, 0.05, 0.1])
def test_a_stepping_gait_has_a_double_support_after_each_touchdown(ds):
    """Stepping on, each later step lifts off `double_support_s` after the previous
    touch-down and swings D2, so it lands D2 + double_support_s after it; the lift-offs
    and touch-downs inside the horizon are nodes of the grid, and the intervals between
    a touch-down and the next lift-off are double support (no step swings on them)."""
    d1, d2 = 0.27, 0.23
    sch = _keep_stepping(d1, d2, ds)
    assert len(sch.steps) >= 3 and sch.keep_stepping
    assert [s.foot for s in sch.steps[:3]] == [RIGHT, LEFT, RIGHT]
    times = sch.node_times_s
    mids = 0.5 * (times[:-1] + times[1:])
    for j, (a, b) in enumerate(zip(sch.steps[:-1], sch.steps[1:])):
        assert b.liftoff_s == pytest.approx(a.touchdown_s + ds, abs=1e-9)
        assert b.touchdown_s == pytest.approx(d1 + (j + 1) * (d2 + ds), abs=1e-6)
        if a.touchdown_s <= times[-1] - _T:
            assert np.min(np.abs(times - b.liftoff_s)) < 1e-12
            assert np.min(np.abs(times - a.touchdown_s)) < 1e-12
            between = (mids > a.touchdown_s) & (mids < b.liftoff_s)
            assert np.any(between) and np.all(sch.swing_of_interval[between] == -1)
            swinging = (mids > b.liftoff_s) & (mids < b.touchdown_s)
            assert np.all(sch.swing_of_interval[swinging] == j + 1)
    for s, k in zip(sch.steps, sch.touchdown_node):
        if k >= 0:
            assert times[k] == s.touchdown_s
    assert np.all(np.diff(times) > 1e-7) and times[-1] == pytest.approx(20 * _T)


def test_a_step_due_to_lift_off_is_planned_from_the_ground():
    """A step of the gait whose lift-off is still to come (first_elapsed_s < 0: in the
    double support after a touch-down) is not in progress: it lifts off on a node
    -first_elapsed_s from now, both feet in support until then; once past its lift-off
    it swings (in progress) as any other."""
    sch = _keep_stepping(d1=0.28, first_in_progress=True, first_elapsed_s=-0.015)
    first = sch.steps[0]
    assert not first.in_progress and first.liftoff_s == pytest.approx(0.015)
    assert np.min(np.abs(sch.node_times_s - 0.015)) < 1e-12
    assert sch.swing_of_interval[0] == -1 and sch.swing_of_interval[1] == 0
    later = _keep_stepping(d1=0.2, first_in_progress=True, first_elapsed_s=0.1)
    assert later.steps[0].in_progress and later.steps[0].liftoff_s == pytest.approx(-0.1)
    assert later.swing_of_interval[0] == 0


def test_the_gait_lifts_the_next_foot_after_the_double_support():
    """When a swing whose plan kept stepping lands, the next step's lift-off is the
    plan's double support later and its touch-down D2 after that; its schedule, in
    between, starts with both feet on the ground."""
    gait = GaitState(swing_foot=RIGHT, liftoff_time_s=0.0, touchdown_time_s=0.3,
                     durations_s=(0.3, 0.25), keep_stepping=True, next_target_m=0.2,
                     next_liftoff_delay_s=0.02)
    landed = advance_gait(gait, 0.3)
    assert landed.swing_foot == LEFT
    assert landed.liftoff_time_s == pytest.approx(0.32)
    assert landed.touchdown_time_s == pytest.approx(0.57)
    sch = build_schedule(horizon_intervals=20, period_s=_T, first_swing_foot=LEFT,
                         first_in_progress=True,
                         first_elapsed_s=0.3 - landed.liftoff_time_s,
                         d1_s=landed.touchdown_time_s - 0.3, d2_s=0.25)
    assert not sch.steps[0].in_progress and sch.steps[0].liftoff_s == pytest.approx(0.02)
    assert sch.swing_of_interval[0] == -1


@pytest.mark.parametrize("bad", [0.0, -0.01, float("nan"), float("inf")])
def test_the_double_support_must_be_positive(bad):
    """A double support that is not a finite positive time is refused, by
    MpcParameters with an error naming the field, and by build_schedule."""
    with pytest.raises(ParameterError, match="double_support_s"):
        MpcParameters(double_support_s=bad)
    with pytest.raises(ValueError, match="double_support_s"):
        _keep_stepping(ds=bad)


@pytest.mark.parametrize("sign", [1, -1])
def test_double_supports_between_steps_put_the_foot_landed_last_ahead(sign):
    """Stepping forwards (backwards), the support after each touch-down has the foot
    that landed last in front (behind), whatever `Schedule.direction` says: the side
    follows from the swing's last planned landing, else from the CoM's velocity."""
    sch = _keep_stepping(direction=-sign)
    state = _state(com_velocity=sign * 0.5)
    assert support_direction(sch, state) == sign
    cols, _, single, rear, front = supports(sch, state, _Layout())
    landed_last = np.full(sch.n, -1)
    mids = 0.5 * (sch.node_times_s[:-1] + sch.node_times_s[1:])
    for j, s in enumerate(sch.steps):
        landed_last[mids > s.touchdown_s] = 100 + j
    double_after_step = ~single & (landed_last >= 0)
    assert np.any(double_after_step)
    ii = np.flatnonzero(double_after_step)
    slot = front if sign > 0 else rear
    assert np.all(cols[ii, slot[ii]] == landed_last[ii])
    # In a swing, the side of its planned landing from the stance foot decides, even
    # against the CoM's velocity.
    target = _state(com_velocity=-sign * 0.5, swing_target_m=sign * 0.3)
    assert support_direction(sch, target) == sign


def test_a_schedule_that_stops_keeps_its_direction():
    """A schedule that stops after its first step has its double support on the side
    `Schedule.direction` gives (the landing's side is a decision of the caller)."""
    for d in (1, -1):
        sch = _keep_stepping(keep_stepping=False, direction=d)
        assert not sch.keep_stepping
        assert support_direction(sch, _state(com_velocity=-d * 1.0)) == d


def test_the_schedule_and_the_planner_share_the_default_double_support():
    """build_schedule's default double support is MpcParameters' (one interval,
    0.05 s): the lift-off after a touch-down falls on the grid's node T after it, and
    adds no node."""
    m = MpcParameters()
    assert m.double_support_s == pytest.approx(m.period_s)
    sch = build_schedule(horizon_intervals=m.horizon_intervals, period_s=m.period_s,
                         first_swing_foot=LEFT, d1_s=0.3, d2_s=0.3)
    assert sch.steps[1].liftoff_s == pytest.approx(0.3 + m.double_support_s)
    assert sch.steps[1].touchdown_s == pytest.approx(0.6 + m.double_support_s)
    assert np.allclose(np.diff(sch.node_times_s), m.period_s)
