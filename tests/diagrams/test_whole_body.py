"""Tests of the whole-body push-recovery Diagram (balance_mpc.diagrams.whole_body)."""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.geometry import Meshcat

from balance_mpc.diagrams.map_outcome import run_outcome
from balance_mpc.diagrams.map_spec import Criteria
from balance_mpc.diagrams.outcome import (cop_outside_support_m, loaded_slip_m,
                                         steps_from_contacts)
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.diagrams.whole_body import (FALL_TRUNK_HEIGHT_M,
                                             WHOLE_BODY_PLANNER_HIP_TORQUE_NM,
                                             WHOLE_BODY_TIME_STEP_S,
                                             WHOLE_BODY_TRUNK_MAX_RAD,
                                             MakePushRecoverySimulation, PlannerBody,
                                             WholeBodyScenario,
                                             simulate_whole_body)
from balance_mpc.models.errors import ParameterError
from balance_mpc.models.humanoid import HumanoidNames
from balance_mpc.models.parameters import PushParameters

NO_PUSH = PushParameters(magnitude_body_weights=0.0)


def test_diagram_parts():
    """Interface: the builder names its systems, wires the push into the plant's
    applied_spatial_force port at the initial CoM height, and its default context
    stands the humanoid with the CoM above mid-foot at the planner's h."""
    sim = MakePushRecoverySimulation(Scenario(model="whole_body"))
    names = {s.get_name() for s in sim.diagram.GetSystems()}
    for name in ("plant", "planner", "swing_feet", "controller", "estimator", "push",
                 "ground_reaction"):
        assert name in names
    assert sim.plant.get_applied_spatial_force_input_port().HasValue(
        sim.plant.GetMyContextFromRoot(sim.diagram.CreateDefaultContext()))
    context = sim.plant.CreateDefaultContext()
    c = sim.plant.CalcCenterOfMassPositionInWorld(context)
    b = sim.scenario.body
    assert c[0] == pytest.approx(b.standing_com_from_ankle_m, abs=1e-6)
    assert c[2] == pytest.approx(b.com_height_m, abs=1e-6)
    p_WQ = sim.plant.GetBodyByName("trunk").EvalPoseInWorld(context) @ sim.push.p_BoBq_B
    assert p_WQ[[0, 2]] == pytest.approx(c[[0, 2]], abs=1e-9)


def test_plant_step_and_controller_period():
    """By default the plant steps every WHOLE_BODY_TIME_STEP_S (2 ms) and the
    controller updates once per plant step, half a step after it; plant_time_step_s
    sets the plant's step; controller_period_s, a whole number of plant steps, the
    controller's period (still half a plant step after a plant step). A period that is
    not a whole number of plant steps, or a step that is not a positive number, is
    refused with the argument's name."""
    def timing(sim):
        data = sim.controller.GetUniquePeriodicDiscreteUpdateAttribute()
        return sim.plant.time_step(), data.period_sec(), data.offset_sec()

    scenario = Scenario(model="whole_body")
    assert WHOLE_BODY_TIME_STEP_S == 2e-3
    assert timing(MakePushRecoverySimulation(scenario)) == pytest.approx(
        (0.002, 0.002, 0.001))
    assert timing(MakePushRecoverySimulation(scenario, controller_period_s=0.004)) \
        == pytest.approx((0.002, 0.004, 0.001))
    assert timing(MakePushRecoverySimulation(scenario, plant_time_step_s=1e-3)) \
        == pytest.approx((0.001, 0.001, 0.0005))
    assert timing(MakePushRecoverySimulation(scenario, plant_time_step_s=1e-3,
                                             controller_period_s=0.002)) \
        == pytest.approx((0.001, 0.002, 0.0005))
    for period in (0.003, 0.001, 0.0, -0.002, math.nan, "2 ms"):
        with pytest.raises(ParameterError, match="controller_period_s"):
            MakePushRecoverySimulation(scenario, controller_period_s=period)
    for step in (0.0, -1e-3, math.inf, "1 ms", True):
        with pytest.raises(ParameterError, match="plant_time_step_s"):
            MakePushRecoverySimulation(scenario, plant_time_step_s=step)


def test_the_planner_plans_with_the_whole_body_margins():
    """Interface: the planner plans for PlannerBody(body), theta_max = 0.6 rad and
    tau_max = 80 N m (the reduced model's hip torque j thetaddot leaves the hips a
    budget for the trunk's weight and the swing leg), while the plant's hips keep the
    body's 190 N m and the controller's trunk barrier the body's pi/2; a body with
    tighter limits keeps its own."""
    sim = MakePushRecoverySimulation(WholeBodyScenario())
    b = sim.scenario.body
    assert sim.planner.body.theta_max_rad == WHOLE_BODY_TRUNK_MAX_RAD == 0.6
    assert sim.planner.body.hip_torque_max_Nm == WHOLE_BODY_PLANNER_HIP_TORQUE_NM == 80.0
    assert sim.planner.body.theta_min_rad == b.theta_min_rad
    for hip in ("hip_left", "hip_right"):
        assert sim.plant.GetJointActuatorByName(hip).effort_limit() == b.hip_torque_max_Nm
    assert sim.controller.core.trunk_pitch_limits_rad == (b.theta_min_rad, b.theta_max_rad)
    tight = PlannerBody(dataclasses.replace(b, theta_max_rad=0.4, hip_torque_max_Nm=60.0))
    assert (tight.theta_max_rad, tight.hip_torque_max_Nm) == (0.4, 60.0)


def test_standing_still_with_the_planner():
    """Closed loop, planner in charge, no push, 1 s: the humanoid takes no step, its CoM
    moves less than 1 cm, it counts as recovered (at rest), its torques stay within
    the effort limits, the QP never fails, and once the contacts have loaded (after
    0.05 s) the CoP from the contact forces follows the plan's within 1 cm RMS. (The
    feet start at the ground with no penetration, so the first plant steps load the
    contacts: on drake 1.58 with the 2 ms plant the CoP of the first logged sample,
    5 ms in, is 13 cm off the plan, which alone makes the whole run's RMS 1.01 cm;
    0.04-0.23 cm with drake 1.51.1 or a 1 ms plant. After 0.05 s: 0.005-0.008 cm.)"""
    r = simulate_whole_body(Scenario(model="whole_body", push=NO_PUSH, duration_s=1.0))
    assert r.fall_time_s is None and r.recovered, r.verdict
    assert r.steps == []
    assert np.max(np.abs(r.com[:, 0] - r.com[0, 0])) < 0.01
    assert np.max(np.abs(r.com_height - r.com_height[0])) < 0.01
    assert r.qp_failures == 0
    sim = MakePushRecoverySimulation(Scenario(model="whole_body"))
    assert np.all(np.abs(r.actuation) <= sim.controller.effort_limits + 1e-9)
    loaded = r.times_s >= 0.05
    assert np.all(np.isfinite(r.cop[loaded]))   # the feet carry the body throughout
    assert np.sqrt(np.mean((r.cop - r.cop_plan)[loaded] ** 2)) < 0.01


def test_meshcat_overlay(monkeypatch):
    """With a Meshcat, the humanoid is drawn and the overlay (CoM, CoP, push arrow) is
    added; a short run through the push publishes without error. (Drake's network
    stays denied except for Meshcat's local server.)"""
    monkeypatch.setenv("DRAKE_ALLOW_NETWORK", "meshcat")
    meshcat = Meshcat()
    r = simulate_whole_body(Scenario(model="whole_body", duration_s=0.12), meshcat=meshcat)
    for path in ("overlay/com", "overlay/cop", "overlay/push"):
        assert meshcat.HasPath(path), path
    assert r.times_s[-1] == pytest.approx(0.12, abs=0.006)


# ---- pushes ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fig4():
    """The paper's Fig 4 push, 1.5 m g forward for 0.05 s at t = 0.1 s."""
    return simulate_whole_body(WholeBodyScenario(duration_s=3.15), stop_at_rest_s=0.5)


def test_fig4_push_is_recovered(fig4):
    """Closed loop, Fig 4 push: the humanoid does not fall (only its feet touch the
    ground, its hips stay above 0.6 m), takes at least one step, and its CoM is slower
    than 0.05 m/s within 3 s of the push (and stays so for 0.5 s)."""
    r = fig4
    assert r.fall_time_s is None, r.verdict
    assert r.recovered, r.verdict
    assert np.min(r.state[:, 1]) > FALL_TRUNK_HEIGHT_M
    assert len(r.steps) >= 1
    push_end = 0.15
    assert r.rest_time_s is not None and r.rest_time_s - push_end <= 3.0
    assert np.all(np.abs(r.com[r.times_s >= r.rest_time_s, 1]) < 0.05)
    assert r.qp_failures == 0


def test_fig4_com_and_trunk_follow_the_plan(fig4):
    """Fig 4 push: the controller realises the plan's CoM and trunk motion: the RMS
    error of the CoM x against the plan's is below 2 cm and that of the trunk pitch
    below 0.25 rad over the run. The bounds hold with margin around the push: over
    1.3-1.6 m g forward (0.05 m g apart, both Pythons) the errors were 0.16-1.05 cm
    and 0.007-0.151 rad, most runs at the low end and a few, where the trunk
    overshoots, at the high one (benchmarks/README.md; issue 16 tightens them)."""
    assert fig4.com_rms_error_m < 0.02
    assert fig4.trunk_rms_error_rad < 0.25


def test_fig4_cop_inside_the_support(fig4):
    """Fig 4 push: the CoP measured from the contact forces stays inside the support
    polygon of the feet that touch the ground (heel to toe; within 1 cm, the radius of
    the sole's contact spheres, whose contact points move with a tilted foot), so no
    contact other than the soles' carries the body."""
    assert cop_outside_support_m(fig4, WholeBodyScenario().body) < 0.01


def test_fig4_trunk_within_its_limits(fig4):
    """Fig 4 push: the measured trunk pitch stays within Table I's bounds (13),
    -pi/3 <= theta <= pi/2, with margin: at most 1.25 rad forward, and backward
    within 0.05 rad of the planner's theta_min = -pi/3. The planner plans with 0.6
    rad (WHOLE_BODY_TRUNK_MAX_RAD); the body overshoots it: over 1.3-1.6 m g forward
    (both Pythons) the peak was 0.56-1.01 rad, 0.58 in most runs."""
    b = PlannerBody(WholeBodyScenario().body)
    assert np.max(fig4.trunk[:, 0]) <= 1.25
    assert np.min(fig4.trunk[:, 0]) >= b.theta_min_rad - 0.05


def test_fig4_support_feet_do_not_slip(fig4):
    """Fig 4 push: no foot slips by more than 2 cm while it carries load (from 30 ms
    after its touch-down). The Fig 4 push (0.736 m/s) lies above the whole-body grid
    map's forward threshold (0.600 m/s on Python 3.11, 0.575 on 3.12), where the map's
    1 cm slip criterion fails at some pushes (0.60-0.75 m/s on 3.12): measured 0.36 cm
    (3.11 / drake 1.51.1) and 1.14 cm (3.12 / drake 1.58); the 1 cm bound is asserted
    inside the threshold, at 0.475 m/s (test_steps_lift_their_soles_...)."""
    assert loaded_slip_m(fig4) < 0.02


def test_fig4_support_knees_reach_their_limit_slowly(fig4):
    """Fig 4 push: a knee whose foot is on the ground comes to its straight limit
    (within 0.02 rad of it) at less than 5.0 rad/s, braked by the controller
    (support_joint_braking_radps2). Measured with swing_weight 50 and the 2 ms plant,
    towards the limit, the faster knee over pushes of 1.3-1.6 m g (1.3, 1.4, 1.5, 1.55,
    1.6): 2.4-3.9 rad/s on Python 3.11 / drake 1.51.1 (3.94 at Fig 4's 1.5 m g),
    2.4-3.0 on 3.12 / drake 1.58 (with swing_weight 10 4.98 at Fig 4 there); without
    the braking, at Fig 4, 5.9 and 7.5 rad/s (9.4 and, with the 1 ms plant, 6.6-19
    before daqp), which tipped the foot onto its toe and slid it. The speed counted is
    the one towards the limit: a knee at its limit that bends away from it (4.8 rad/s
    in the 2 ms run, the stance leg taking the body's weight as the swing foot lands)
    is not striking it."""
    plant = MakePushRecoverySimulation(WholeBodyScenario()).plant
    nq = plant.num_positions()
    for side, name in enumerate(HumanoidNames.KNEES):
        knee = plant.GetJointByName(name)
        q = fig4.state[:, knee.position_start()]
        v = fig4.state[:, nq + knee.velocity_start()]
        on_ground = fig4.feet[:, 4 * side + 3] > 0.5
        at_limit = on_ground & (q < knee.position_lower_limits()[0] + 0.02)
        assert at_limit.any(), name  # the check is not empty: the knees do straighten
        towards_limit = -v[at_limit]   # the straight limit is the knee's lower one
        assert np.max(towards_limit) < 5.0, name


def test_fig4_recovered_with_the_1ms_plant():
    """plant_time_step_s=1e-3 (the plant and the controller at 1 ms, the default
    before WHOLE_BODY_TIME_STEP_S was 2 ms) still recovers the Fig 4 push with a step,
    the controller ticking every millisecond, its support feet slipping less than
    1 cm and the feet ending grouped (ankles within 2 cm, the recovery criterion: the
    planner groups feet more than MpcParameters.feet_grouped_m = 1 cm apart, so an end
    within 1 cm is its trigger, not a margin). The slip bound is 2 cm, as for the 2 ms
    plant (test_fig4_support_feet_do_not_slip): 0.82 cm on Python 3.11, 1.24 on 3.12."""
    r = simulate_whole_body(WholeBodyScenario(duration_s=3.15), stop_at_rest_s=0.5,
                            plant_time_step_s=1e-3)
    assert r.recovered and r.fall_time_s is None, r.verdict
    assert len(r.steps) >= 1
    assert (r.plant_time_step_s, r.controller_period_s) == (1e-3, 1e-3)
    # One QP per millisecond (and one at initialization) to the end of the run, which
    # the last log sample (every 5 ms) precedes by less than a log period.
    assert 0 <= r.controller_ticks - r.times_s[-1] / 1e-3 <= 1 + 5
    assert loaded_slip_m(r) < 0.02
    assert abs(r.feet[-1, 0] - r.feet[-1, 4]) < 0.02


def test_fig4_feet_end_grouped_where_the_planner_has_them(fig4):
    """Fig 4 push: the feet end side by side (ankles within 2 cm, the recovery
    criterion; 1 cm is the planner's grouping trigger), and where the planner has them
    (the swing-foot interpolator's feet, which it reads) within 1 cm: the interpolator
    moves a grounded foot to the
    measured one, so a landing a few centimetres off its target (it was 8-15 cm off
    at the end) does not leave the planner grouping the feet about a wrong foot."""
    end_measured, end_planned = fig4.feet[-1, [0, 4]], fig4.feet_plan[-1, [0, 4]]
    assert abs(end_measured[0] - end_measured[1]) < 0.02
    assert np.max(np.abs(end_measured - end_planned)) < 0.01


def test_fig4_steps_are_planned_swings_of_at_least_0p15_s(fig4):
    """Fig 4 push: every step found in the measured contacts is one the plan asked for
    and lasts at least the planner's shortest step for the paper, 0.15 s (no flicker
    of a contact counts as a step)."""
    assert len(fig4.steps) >= 1
    for step in fig4.steps:
        assert step.duration_s >= 0.15, step


def test_step_extraction_debounces_contacts():
    """Hand-made logs (5 ms): a loaded foot whose normal force flickers around the
    estimator's 20 N threshold takes no step (hysteresis: it lifts off only below
    5 N); a swing the plan asks for, 0.2 s long and 3 cm high, is one step with its
    times and positions; the same lift of a foot the plan keeps on the ground is an
    unplanned lift, not a step; a 0.01 s touch inside a swing does not split it."""
    t = np.arange(0.0, 1.0, 0.005)
    k = len(t)
    force = np.full((k, 2), 400.0)
    force[40:60, 0] = np.where(np.arange(20) % 2 == 0, 15.0, 30.0)  # chatter, left
    x = np.zeros((k, 2))
    heights = np.zeros((k, 2))
    planned = np.ones((k, 2), bool)
    swing = slice(100, 140)  # right foot in the air 0.5 .. 0.7 s
    force[swing, 1] = 0.0
    force[118:120, 1] = 60.0  # a 10 ms scuff
    heights[swing, 1] = 0.03
    x[100:, 1] = np.linspace(0.0, 0.3, k - 100)
    x[140:, 1] = x[140, 1]
    planned[swing, 1] = False
    steps, unplanned = steps_from_contacts(t, force, x, heights, planned)
    assert len(steps) == 1 and unplanned == []
    s = steps[0]
    assert s.foot == 1
    assert s.liftoff_time_s == pytest.approx(0.495) and s.touchdown_time_s == \
        pytest.approx(0.7)
    assert s.landing_m == pytest.approx(x[140, 1])
    planned[:] = True
    steps, unplanned = steps_from_contacts(t, force, x, heights, planned)
    assert steps == [] and len(unplanned) == 1 and unplanned[0].foot == 1


@pytest.mark.parametrize("magnitude", [1.3, 1.4, 1.55, 1.6])
def test_forward_pushes_around_fig4_are_recovered(magnitude):
    """Pushes of 1.3 .. 1.6 m g forward for 0.05 s (about Fig 4's 1.5): the humanoid
    does not fall, steps, comes to rest within 3 s of the push (CoM and trunk), and
    the controller's QP never fails. (With the planner given Table I's bounds,
    1.55 m g was still moving at 3.15 s.)"""
    scenario = WholeBodyScenario(push=PushParameters(magnitude_body_weights=magnitude),
                                 duration_s=3.15)
    r = simulate_whole_body(scenario, stop_at_rest_s=0.5)
    assert r.fall_time_s is None and r.recovered, r.verdict
    assert len(r.steps) >= 1 and r.steps[0].length_m > 0
    assert r.rest_time_s - 0.15 <= 3.0
    assert r.qp_failures == 0


def test_small_push_recovered_without_a_step():
    """A push of 0.3 m g for 0.05 s is absorbed by the ankle (and hip) strategy: no
    step, no slip of the feet over 1 cm, at rest again, CoP inside the feet (1 cm)."""
    scenario = WholeBodyScenario(push=PushParameters(magnitude_body_weights=0.3),
                                 duration_s=1.5)
    r = simulate_whole_body(scenario, stop_at_rest_s=0.5)
    assert r.recovered, r.verdict
    assert r.steps == []
    assert loaded_slip_m(r) < 0.01
    assert cop_outside_support_m(r, scenario.body) < 0.01


def test_backward_push_recovered():
    """A push of 1.15 m g for 0.05 s backward: the humanoid steps back, does not fall,
    comes to rest within 3 s, and no foot slips by more than 1 cm while it carries
    load (from 30 ms after its touch-down). 1.1 and 1.2 m g recover so on both
    Pythons (2-3 steps, at rest by 1.0 s); 0.6-0.8 m g recover without a step; 0.9
    and 1.0 m g are a hole (many short steps, not at rest in 3 s: issue 16)."""
    scenario = WholeBodyScenario(push=PushParameters(magnitude_body_weights=1.15,
                                                     direction_W=[-1.0, 0.0, 0.0]),
                                 duration_s=3.15)
    r = simulate_whole_body(scenario, stop_at_rest_s=0.5)
    assert r.fall_time_s is None and r.recovered, r.verdict
    assert len(r.steps) >= 1 and all(s.length_m < 0 for s in r.steps[:1])
    assert r.rest_time_s - 0.15 <= 3.0
    assert loaded_slip_m(r) < 0.01
    assert cop_outside_support_m(r, scenario.body) < 0.01


def test_momentum_balance_across_the_push():
    """Newton for the whole body across the Fig 4 push (logged every plant step):
    m (v(0.25 s) - v(0.09 s)) equals the impulse of the push plus the horizontal
    ground force, within 2 % of the push's impulse (m g 1.5 x 0.05 s = 55.9 N s)."""
    scenario = WholeBodyScenario(duration_s=0.3)
    r = simulate_whole_body(scenario, log_period_s=0.001)
    t, dt = r.times_s, 0.001
    a, b = (int(np.argmin(np.abs(t - x))) for x in (0.09, 0.25))
    momentum_change = scenario.body.mass_kg * (r.com[b, 1] - r.com[a, 1])
    # Forces logged at t_k act over the step that ends at t_k: samples a+1 .. b.
    impulse = np.sum(r.push_force[a + 1:b + 1] + r.ground_force[a + 1:b + 1]) * dt
    push = np.sum(r.push_force) * dt
    assert push == pytest.approx(1.5 * scenario.body.mass_kg * 9.81 * 0.05, rel=1e-3)
    assert abs(momentum_change - impulse) < 0.02 * push


def test_huge_push_ends_in_a_reported_fall():
    """A push of 4 m g for 0.1 s cannot be recovered: the run ends early with a fall
    and its time (after the push), not with an exception."""
    scenario = WholeBodyScenario(push=PushParameters(magnitude_body_weights=4.0,
                                                     duration_s=0.1), duration_s=2.0)
    r = simulate_whole_body(scenario)
    assert r.fall_time_s is not None and 0.1 < r.fall_time_s < 2.0
    assert not r.recovered
    assert r.verdict.startswith("fell at t =")
    assert r.times_s[-1] <= r.fall_time_s + 0.01


def test_steps_lift_their_soles_at_a_push_inside_the_threshold():
    """Closed loop, a forward push of Delta-v = 0.475 m/s (0.968 m g for 0.05 s; the
    grid map's forward threshold is 0.600 m/s on Python 3.11, 0.575 on 3.12): the
    humanoid recovers by every criterion of the recovery maps (diagrams/map_outcome.py),
    and every step longer than 5 cm lifts its sole at least 2 cm (the map's lift
    criterion; over 0.45-0.5 m/s 2.4-2.8 cm on the Python 3.11 grid map and 2.4-3.1
    on 3.12's, 1.3-2.0 cm on 3.11 with swing_weight = 10, when
    the swing foot's height task lost to the CoM's and the foot was dragged); no
    loaded foot slips 1 cm (from 30 ms after its touch-down)."""
    body = WholeBodyScenario().body
    push = PushParameters(magnitude_body_weights=0.475 / (body.gravity_mps2 * 0.05))
    scenario = WholeBodyScenario(push=push, duration_s=3.15)
    r = simulate_whole_body(scenario)
    criteria = Criteria()
    out = run_outcome(r, scenario, criteria, scenario.last_push_end_s())
    assert out["steps"] >= 1
    assert out["min_lift_m"] is not None and out["min_lift_m"] >= criteria.lift_min_m, out
    assert out["recovered"], out["failed"]
    assert loaded_slip_m(r) < 0.01
