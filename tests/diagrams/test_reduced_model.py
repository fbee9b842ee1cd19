"""The reduced-model push-recovery Diagram: physics checks and closed-loop claims."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from balance_mpc.diagrams import figures
from balance_mpc.diagrams.reduced_model import MakeReducedModelSimulation, simulate_reduced
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.models.errors import ParameterError
from balance_mpc.models.lip_flywheel import capture_point
from balance_mpc.models.parameters import BodyParameters, PushParameters

B = BodyParameters()


@pytest.fixture(scope="module")
def fig4():
    return simulate_reduced(Scenario())


def test_builder_returns_named_parts():
    """The builder returns the Diagram with its named systems and loggers."""
    sim = MakeReducedModelSimulation(Scenario())
    names = {sim.diagram.GetSubsystemByName(n).get_name() for n in
             ("planner", "lip_flywheel", "swing_feet", "push", "plan_logger")}
    assert names == {"planner", "lip_flywheel", "swing_feet", "push", "plan_logger"}
    assert {"com", "trunk", "cop", "feet", "ground_force"} <= set(sim.loggers)


def test_two_simulators_keep_their_own_plan_records():
    """Run records live in the Context, not on the system: two Simulators of one
    Diagram, advanced to different times and interleaved, each log only their own
    ticks (one a planner period, from t = 0 to the time advanced to, within a
    period), and the shorter log is the longer one's beginning."""
    sim = MakeReducedModelSimulation(Scenario())
    period = Scenario().mpc.period_s
    a, b = Simulator(sim.diagram), Simulator(sim.diagram)
    a.AdvanceTo(0.2)
    b.AdvanceTo(0.4)
    a.AdvanceTo(0.3)
    records_a = sim.plan_logger.FindRecords(a.get_context())
    records_b = sim.plan_logger.FindRecords(b.get_context())
    times_a = [r.time_s for r in records_a]
    times_b = [r.time_s for r in records_b]
    for times, end in ((times_a, 0.3), (times_b, 0.4)):
        assert times == pytest.approx(period * np.arange(len(times)))
        assert end - period - 1e-9 <= times[-1] <= end + 1e-9
    assert [(r.start_time_s, r.status) for r in records_a] == \
        [(r.start_time_s, r.status) for r in records_b[:len(records_a)]]
    sim.plan_logger.Clear(sim.plan_logger.GetMyContextFromRoot(a.get_context()))
    assert not sim.plan_logger.FindRecords(a.get_context())
    assert len(sim.plan_logger.FindRecords(b.get_context())) == len(times_b)


def test_momentum_balance_across_the_push(fig4):
    """m (v(t1) - v(t0)) equals the impulse of the push plus that of the ground
    (trapezoid over the 5 ms log), over the first second (within 0.5 %)."""
    r = fig4
    t = r.times_s
    k = np.searchsorted(t, 1.0)
    trapezoid = getattr(np, "trapezoid", None) or np.trapz
    impulse = trapezoid(r.ground_force[:k + 1], t[:k + 1]) + \
        1.5 * B.mass_kg * B.gravity_mps2 * 0.05
    dp = B.mass_kg * (r.com[k, 1] - r.com[0, 1])
    assert dp == pytest.approx(impulse, rel=5e-3, abs=0.5)
    # The push alone, 1.5 m g for 0.05 s, would give 0.736 m/s.
    assert np.max(r.com[:, 1]) == pytest.approx(0.736, abs=0.05)


def test_plant_follows_the_plan_between_ticks():
    """Without a push, the integrated plant follows the plan's CoM to 1e-6 m: the
    plan is dynamically consistent with (1) and the integration is exact."""
    r = simulate_reduced(Scenario(push=PushParameters(magnitude_body_weights=0.0),
                                  initial_com_velocity_mps=0.5, duration_s=1.5))
    np.testing.assert_allclose(r.com_reference[:, 0], r.com[:, 0], atol=1e-6)
    np.testing.assert_allclose(r.com_reference[:, 1], r.com[:, 1], atol=1e-5)


def test_fig4_push_is_recovered_by_stepping(fig4):
    """1.5 m g forward for 0.05 s: recovered (at rest within 3 s, capture point in the
    support), at least one step, CoP always inside the support polygon, trunk within
    its bounds and ending bent forward, the feet ending side by side."""
    r = fig4
    assert r.recovered and r.fall_time_s is None, r.verdict
    assert len(r.steps) >= 1 and r.rest_time_s < 3.0
    on = r.feet[:, [3, 7]] > 0.5
    lo = np.where(on, r.feet[:, [0, 4]], np.inf).min(axis=1) + B.heel_from_ankle_m
    hi = np.where(on, r.feet[:, [0, 4]], -np.inf).max(axis=1) + B.toe_from_ankle_m
    assert np.all(r.cop >= lo - 1e-3) and np.all(r.cop <= hi + 1e-3)
    assert np.all(r.trunk[:, 0] <= B.theta_max_rad + 1e-6)
    assert np.all(r.trunk[:, 0] >= B.theta_min_rad - 1e-6)
    assert r.trunk[-1, 0] > 0.3
    assert abs(r.feet[-1, 0] - r.feet[-1, 4]) < 0.01
    xi = capture_point(r.com[-1, 0], r.com[-1, 1], B)
    assert lo[-1] <= xi <= hi[-1]


def test_small_push_needs_no_step():
    """0.3 m g for 0.05 s (0.15 m/s, well inside the ankle-only limit) is recovered
    without a step."""
    r = simulate_reduced(Scenario(push=PushParameters(magnitude_body_weights=0.3),
                                  duration_s=2.0))
    assert r.recovered and not r.steps, r.verdict


def test_backward_push_is_recovered():
    """1.0 m g backward for 0.05 s is recovered, stepping backwards."""
    r = simulate_reduced(Scenario(push=PushParameters(magnitude_body_weights=1.0,
                                                      direction_W=[-1.0, 0.0, 0.0])))
    assert r.recovered, r.verdict
    assert r.steps and r.steps[0].length_m < 0


def test_huge_push_is_a_reported_fall():
    """4 m g for 0.1 s cannot be recovered: the run ends early with a reported fall
    time and reason, without an exception."""
    r = simulate_reduced(Scenario(push=PushParameters(magnitude_body_weights=4.0,
                                                      duration_s=0.1)))
    assert not r.recovered and r.fall_time_s is not None
    assert 0.1 < r.fall_time_s < 3.0 and r.times_s[-1] < 3.0
    assert r.verdict.startswith("fell at t = ")


def _support_and_liftoffs(r):
    """(distance of the CoP outside the support of the feet in contact, per sample;
    [(time, distance of the CoP outside the remaining sole)] at each lift-off from
    double support, the CoP taken at the foot's last sample on the ground) (m)."""
    heel, toe = B.heel_from_ankle_m, B.toe_from_ankle_m
    on = r.feet[:, [3, 7]] > 0.5
    x = r.feet[:, [0, 4]]
    lo = np.where(on, x, np.inf).min(axis=1) + heel
    hi = np.where(on, x, -np.inf).max(axis=1) + toe
    outside = np.maximum(lo - r.cop, r.cop - hi)
    liftoffs = []
    for foot in (0, 1):
        other = 1 - foot
        for k in np.flatnonzero(on[:-1, foot] & ~on[1:, foot] & on[:-1, other]):
            xo = x[k, other]
            liftoffs.append((r.times_s[k + 1], max(xo + heel - r.cop[k],
                                                   r.cop[k] - xo - toe, 0.0)))
    return outside, liftoffs


@pytest.mark.parametrize("magnitude, velocity", [
    (1.0, 0.0), (1.5, 0.0), (-1.0, 0.0), (-1.5, 0.0), (0.0, -0.4), (0.0, -0.5)])
def test_cop_stays_in_the_support_of_the_feet_in_contact_every_millisecond(
        magnitude, velocity):
    """Sampled every 1 ms (not at the planner's nodes), the CoP the plan applies lies
    in the support of the feet in contact at that instant within 1 mm, and a foot
    lifts off only when the CoP lies on the other foot's sole (within 1 mm): forward
    and backward pushes of 1.0 and 1.5 m g for 0.05 s, and the post-impact CoM
    velocities -0.4 and -0.5 m/s, after whose backward step the grouping step lifted
    the foot that carried the CoP. Each run steps and groups its feet."""
    push = PushParameters(magnitude_body_weights=abs(magnitude),
                          direction_W=[1.0 if magnitude >= 0 else -1.0, 0.0, 0.0])
    r = simulate_reduced(Scenario(push=push, initial_com_velocity_mps=velocity,
                                  duration_s=1.5 if figures.test_mode() else 3.0),
                         log_period_s=1e-3)
    assert np.allclose(np.diff(r.times_s), 1e-3)
    outside, liftoffs = _support_and_liftoffs(r)
    k = int(np.argmax(outside))
    assert outside[k] <= 1e-3, f"CoP {1e3 * outside[k]:.2f} mm outside at {r.times_s[k]}"
    assert len(r.steps) >= 2 and liftoffs  # a step, then the grouping from apart
    for t, d in liftoffs:
        assert d <= 1e-3, f"a foot lifted off at {t:.3f} s under a CoP {1e3 * d:.1f} mm" \
                          " outside the other sole"


def test_log_period_is_validated():
    """A log period that is not a finite number > 0 is refused, naming the field."""
    for bad in (0.0, -1e-3, float("nan"), "1e-3"):
        with pytest.raises(ParameterError, match="log_period_s"):
            MakeReducedModelSimulation(Scenario(), log_period_s=bad)
