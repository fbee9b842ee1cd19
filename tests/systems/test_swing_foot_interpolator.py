"""Tests of SwingFootInterpolator: section II-C's quintic swing-foot motion."""

import copy
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from balance_mpc.models.errors import ParameterError
from balance_mpc.systems.plan import LEFT, RIGHT, BalancePlan, PlannedStep
from balance_mpc.systems.swing_foot_interpolator import SwingFootInterpolator, height_bump

ANKLE_M = 0.07
STEP_HEIGHT_M = 0.05
FEET_M = (0.0, 0.1)
# The reference step: the left foot goes 0.3 m forward in 0.3 s.
LIFTOFF_S, TOUCHDOWN_S, TARGET_M = 0.1, 0.4, 0.3
LENGTH_M, DURATION_S = TARGET_M - FEET_M[LEFT], TOUCHDOWN_S - LIFTOFF_S
# Half an update period: enough to cross exactly one update, whatever its rounding.
HALF_TICK_S = 0.0025


def make_plan(steps, start_time_s=0.0) -> BalancePlan:
    """A plan holding `steps`; the CoM and trunk parts are unused here."""
    return BalancePlan(
        start_time_s=start_time_s, node_times_s=np.array([start_time_s, start_time_s + 1]),
        com=np.zeros((2, 3)), trunk=np.zeros((2, 3)), com_jerk=np.zeros(1),
        trunk_jerk=np.zeros(1), cop=np.zeros(2), support_min=np.zeros(2),
        support_max=np.zeros(2), steps=list(steps))


REFERENCE_STEP = PlannedStep(LEFT, LIFTOFF_S, TOUCHDOWN_S, TARGET_M)


class Rig:
    """An interpolator in a Simulator whose `plan` input is a fixed value we change."""

    def __init__(self, plan: BalancePlan, feet_m=FEET_M):
        self.system = SwingFootInterpolator(feet_m, step_height_m=STEP_HEIGHT_M,
                                            ankle_height_m=ANKLE_M)
        self.simulator = Simulator(self.system)
        self.context = self.simulator.get_mutable_context()
        self.set_plan(plan)
        self.simulator.Initialize()

    def set_plan(self, plan: BalancePlan) -> None:
        self.system.get_plan_input_port().FixValue(self.context, plan)

    def outputs_at(self, t: float, context=None):
        """(feet_state, feet_pose) of the current state evaluated at time t."""
        c = (context or self.context).Clone()
        c.SetTime(t)
        return (self.system.get_feet_state_output_port().Eval(c).copy(),
                self.system.get_feet_pose_output_port().Eval(c).copy())

    def advance(self, t: float):
        """Simulates to t; returns (feet_state, feet_pose) at t."""
        self.simulator.AdvanceTo(t)
        return self.outputs_at(t)

    def across_update(self, t: float, plan_before_update: BalancePlan = None):
        """Outputs at the update time t with the states just before and just after it.

        The update is the one at t; `plan_before_update`, if given, is put on the input
        shortly before it, so this update is the first to read it.
        """
        self.simulator.AdvanceTo(max(t - HALF_TICK_S, self.context.get_time()))
        if plan_before_update is not None:
            self.set_plan(plan_before_update)
        before = self.outputs_at(t)
        self.simulator.AdvanceTo(t + HALF_TICK_S)
        return before, self.outputs_at(t)


def foot(feet_state, which):
    return feet_state[4 * which: 4 * which + 4]


def test_ports_are_named_sized_and_without_feedthrough():
    """Ports: inputs `plan` (abstract) and `measured_feet_state` (8, optional),
    outputs `feet_state` (8) and `feet_pose` (6), reachable by getters, and neither
    output depends directly on an input."""
    system = SwingFootInterpolator()
    assert system.num_input_ports() == 2
    assert system.get_plan_input_port().get_name() == "plan"
    measured = system.get_measured_feet_state_input_port()
    assert measured.get_name() == "measured_feet_state" and measured.size() == 8
    plan_port = system.get_plan_input_port()
    assert system.GetInputPort("plan").get_index() == plan_port.get_index()
    assert system.num_output_ports() == 2
    for name, size, port in (("feet_state", 8, system.get_feet_state_output_port()),
                             ("feet_pose", 6, system.get_feet_pose_output_port())):
        assert port.get_name() == name
        assert port.size() == size
        assert system.GetOutputPort(name).get_index() == port.get_index()
        for input_port in (system.get_plan_input_port(), measured):
            assert not system.HasDirectFeedthrough(input_port.get_index(),
                                                   port.get_index())
    assert system.update_period_s == 0.005


def test_default_context_stands_on_the_initial_positions():
    """Before any update, both feet stand still at the constructor's positions, at the
    ankle height, flat, in contact."""
    system = SwingFootInterpolator((0.2, -0.1), ankle_height_m=ANKLE_M)
    context = system.CreateDefaultContext()
    np.testing.assert_array_equal(system.get_feet_state_output_port().Eval(context),
                                  [0.2, 0, 0, 1, -0.1, 0, 0, 1])
    np.testing.assert_array_equal(system.get_feet_pose_output_port().Eval(context),
                                  [0.2, ANKLE_M, 0, -0.1, ANKLE_M, 0])


def test_no_steps_keep_the_feet_still():
    """A plan with no steps keeps both feet on the ground where SetFootPositions put
    them, at rest, for many updates."""
    rig = Rig(make_plan([]))
    rig.system.SetFootPositions(rig.context, [0.25, -0.05])
    for t in (0.0, 0.0123, 0.1, 0.3):
        state, pose = rig.advance(t)
        np.testing.assert_array_equal(state, [0.25, 0, 0, 1, -0.05, 0, 0, 1])
        np.testing.assert_array_equal(pose, [0.25, ANKLE_M, 0, -0.05, ANKLE_M, 0])


def test_boundary_conditions_and_contact_flags():
    """The left foot leaves its start at rest (x, xdot, xddot = start, 0, 0) at lift-off
    and reaches the target with zero velocity and acceleration at touchdown; in_contact
    is 1 before lift-off, 0 during the swing, 1 at and after touchdown; mid-swing it is
    at the hand-checked L/2 with speed 15/8 L/D; the right foot never moves."""
    rig = Rig(make_plan([REFERENCE_STEP]))
    right_still = [FEET_M[RIGHT], 0, 0, 1]

    state, _ = rig.advance(LIFTOFF_S - 0.001)
    np.testing.assert_array_equal(foot(state, LEFT), [FEET_M[LEFT], 0, 0, 1])
    (before, _), (after, _) = rig.across_update(LIFTOFF_S)
    np.testing.assert_array_equal(foot(before, LEFT), [FEET_M[LEFT], 0, 0, 1])
    np.testing.assert_allclose(foot(after, LEFT), [FEET_M[LEFT], 0, 0, 0], atol=1e-12)

    state, _ = rig.advance(LIFTOFF_S + DURATION_S / 2)
    mid_swing = [FEET_M[LEFT] + LENGTH_M / 2, 15 / 8 * LENGTH_M / DURATION_S, 0, 0]
    np.testing.assert_allclose(foot(state, LEFT), mid_swing, atol=1e-9)

    state, _ = rig.advance(TOUCHDOWN_S - 0.001)
    assert foot(state, LEFT)[3] == 0.0
    # The limit from the left of the touchdown, then the touchdown itself.
    state, _ = rig.outputs_at(TOUCHDOWN_S - 1e-9)
    np.testing.assert_allclose(foot(state, LEFT)[:3], [TARGET_M, 0, 0], atol=1e-6)
    state, _ = rig.advance(TOUCHDOWN_S)
    np.testing.assert_array_equal(foot(state, LEFT), [TARGET_M, 0, 0, 1])
    for t in (TOUCHDOWN_S + 0.001, TOUCHDOWN_S + 0.1):
        state, _ = rig.advance(t)
        np.testing.assert_array_equal(foot(state, LEFT), [TARGET_M, 0, 0, 1])
        np.testing.assert_array_equal(foot(state, RIGHT), right_still)


def test_a_foot_on_the_ground_moves_to_the_measured_foot():
    """With measured feet connected, a foot on the ground is put where the measured
    foot stands (the planner then plans about the real foot) at the next update, when
    that is in contact, slower than 0.05 m/s and more than 1 mm away; a landed swing
    too, from its target to the measured landing point; not a foot the measurement
    has in the air or sliding, nor a foot in a swing (the quintic is unchanged)."""
    rig = Rig(make_plan([REFERENCE_STEP]))
    port = rig.system.get_measured_feet_state_input_port()
    # The left foot is 2 cm behind the interpolator's, still and loaded; the right
    # one 0.5 mm off (within the tolerance).
    port.FixValue(rig.context,
                  [FEET_M[LEFT] - 0.02, 0, 0, 1, FEET_M[RIGHT] + 5e-4, 0, 0, 1])
    state, _ = rig.advance(0.05)
    np.testing.assert_array_equal(foot(state, LEFT), [FEET_M[LEFT] - 0.02, 0, 0, 1])
    np.testing.assert_array_equal(foot(state, RIGHT), [FEET_M[RIGHT], 0, 0, 1])
    # In the air, or sliding: left where it is.
    port.FixValue(rig.context, [0.05, 0, 0, 0, 0.15, 0.2, 0, 1])
    state, _ = rig.advance(0.08)
    assert foot(state, LEFT)[0] == FEET_M[LEFT] - 0.02
    assert foot(state, RIGHT)[0] == FEET_M[RIGHT]
    # During the swing the measurement (the foot in the air) changes nothing: the
    # swing starts from the anchored position and lands on the plan's target.
    port.FixValue(rig.context, [0.2, 1.0, 0, 0, FEET_M[RIGHT], 0, 0, 1])
    state, _ = rig.advance(LIFTOFF_S + DURATION_S / 2)
    assert foot(state, LEFT)[0] == pytest.approx(
        (FEET_M[LEFT] - 0.02 + TARGET_M) / 2, abs=1e-9)
    state, _ = rig.advance(TOUCHDOWN_S)
    np.testing.assert_array_equal(foot(state, LEFT), [TARGET_M, 0, 0, 1])
    # Landed 3 cm short and still: the next update moves it there.
    port.FixValue(rig.context, [TARGET_M - 0.03, 0, 0, 1, FEET_M[RIGHT], 0, 0, 1])
    state, _ = rig.advance(TOUCHDOWN_S + 0.01)
    np.testing.assert_array_equal(foot(state, LEFT), [TARGET_M - 0.03, 0, 0, 1])


@pytest.mark.parametrize("new_target_m, new_touchdown_s", [
    (0.42, TOUCHDOWN_S),         # the landing point moves
    (TARGET_M, 0.46),            # the landing is delayed
    (0.22, 0.35),                # both, shorter and sooner
])
def test_retarget_mid_swing_is_c2_continuous(new_target_m, new_touchdown_s):
    """When the plan's target and/or touchdown time change mid-swing, position,
    velocity and acceleration do not jump at the re-targeting update (position < 1e-6 m,
    velocity and acceleration < 1e-9 of the step's L/D and L/D^2) and the height does
    not jump either; the foot then lands on the new target at the new time, at rest."""
    retarget_s = 0.205
    rig = Rig(make_plan([REFERENCE_STEP]))
    new_plan = make_plan([PlannedStep(LEFT, LIFTOFF_S, new_touchdown_s, new_target_m)],
                         start_time_s=0.2)
    (state0, pose0), (state1, pose1) = rig.across_update(retarget_s, new_plan)
    jump = np.abs(foot(state1, LEFT) - foot(state0, LEFT))
    print(f"jumps across the re-target: x {jump[0]:.1e} m, xdot {jump[1]:.1e} m/s, "
          f"xddot {jump[2]:.1e} m/s^2, z {abs(pose1[1] - pose0[1]):.1e} m")
    assert jump[0] < 1e-6
    assert jump[1] < 1e-9 * LENGTH_M / DURATION_S
    assert jump[2] < 1e-9 * LENGTH_M / DURATION_S**2
    assert jump[3] == 0.0 and state1[3] == 0.0
    assert abs(pose1[1] - pose0[1]) < 1e-9 * STEP_HEIGHT_M

    # The update did re-target: the rest of the swing is the new quintic, not the old.
    old = Rig(make_plan([REFERENCE_STEP]))
    state_old, _ = old.advance(0.3)
    state_new, _ = rig.advance(0.3)
    assert abs(state_new[0] - state_old[0]) > 1e-3

    state, pose = rig.advance(new_touchdown_s)
    np.testing.assert_array_equal(foot(state, LEFT), [new_target_m, 0, 0, 1])
    assert pose[1] == ANKLE_M


def test_height_profile_lifts_and_returns_to_the_ground():
    """The ankle height is the standing ankle height at lift-off and touchdown, reaches
    exactly ankle + step height at mid-swing and never exceeds it; after a re-target
    that delays the touchdown it still comes back to the ground, at the new touchdown."""
    rig = Rig(make_plan([REFERENCE_STEP]))
    (_, pose0), (_, pose1) = rig.across_update(LIFTOFF_S)
    assert pose0[1] == ANKLE_M and pose1[1] == ANKLE_M
    heights = []
    for t in np.linspace(LIFTOFF_S + 0.01, TOUCHDOWN_S - 0.01, 29):
        _, pose = rig.advance(t)
        heights.append(pose[1])
        assert pose[2] == 0.0 and pose[4] == ANKLE_M
    assert max(heights) <= ANKLE_M + STEP_HEIGHT_M + 1e-15
    assert min(heights) > ANKLE_M
    _, pose = rig.outputs_at(LIFTOFF_S + DURATION_S / 2)
    assert pose[1] == pytest.approx(ANKLE_M + STEP_HEIGHT_M, abs=1e-12)
    _, pose = rig.advance(TOUCHDOWN_S)
    assert pose[1] == ANKLE_M

    delayed = Rig(make_plan([REFERENCE_STEP]))
    delayed.across_update(0.3, make_plan([PlannedStep(LEFT, LIFTOFF_S, 0.5, TARGET_M)]))
    _, pose = delayed.advance(0.45)
    assert pose[1] > ANKLE_M
    _, pose = delayed.outputs_at(0.5 - 1e-6)
    assert pose[1] == pytest.approx(ANKLE_M, abs=1e-12)
    _, pose = delayed.advance(0.5)
    assert pose[1] == ANKLE_M


def test_height_bump_is_flat_at_both_ends():
    """height_bump is 0 at s = 0 and 1 with zero slope and curvature there, and 1 at
    s = 1/2 (central finite differences)."""
    h = 1e-4
    for s in (0.0, 1.0):
        assert height_bump(s) == 0.0
        slope = (height_bump(s + h) - height_bump(s - h)) / (2 * h)
        curvature = (height_bump(s + h) - 2 * height_bump(s) + height_bump(s - h)) / h**2
        assert abs(slope) < 1e-6 and abs(curvature) < 1e-3
    assert height_bump(0.5) == 1.0


def test_step_dropped_from_the_plan_still_lands():
    """A swing whose step disappears from the plan mid-swing carries on along its
    quintic and lands at its target at its touchdown time."""
    kept = Rig(make_plan([REFERENCE_STEP]))
    dropped = Rig(make_plan([REFERENCE_STEP]))
    dropped.across_update(0.2, make_plan([]))
    for t in (0.25, 0.35):
        np.testing.assert_array_equal(dropped.advance(t)[0], kept.advance(t)[0])
    state, _ = dropped.advance(TOUCHDOWN_S + 0.01)
    np.testing.assert_array_equal(foot(state, LEFT), [TARGET_M, 0, 0, 1])


def test_retarget_with_almost_no_time_left_lands_at_once():
    """A re-target with less than min_swing_time_s (1 ms) left puts the foot on the
    ground at the new target at that update, instead of a quintic with huge
    accelerations."""
    rig = Rig(make_plan([REFERENCE_STEP]))
    late = make_plan([PlannedStep(LEFT, LIFTOFF_S, 0.2 + 0.0005, 0.35)])
    (before, _), (after, pose) = rig.across_update(0.2, late)
    assert foot(before, LEFT)[3] == 0.0
    np.testing.assert_array_equal(foot(after, LEFT), [0.35, 0, 0, 1])
    assert pose[1] == ANKLE_M


def test_liftoff_between_updates_starts_at_the_next_update_from_rest():
    """A lift-off time between two updates starts the swing at the next update, from
    rest at the foot's position, and it still lands at the planned time and place."""
    rig = Rig(make_plan([PlannedStep(RIGHT, 0.1012, 0.35, 0.4)]))
    (before, _), (after, _) = rig.across_update(0.105)
    np.testing.assert_array_equal(foot(before, RIGHT), [FEET_M[RIGHT], 0, 0, 1])
    np.testing.assert_allclose(foot(after, RIGHT), [FEET_M[RIGHT], 0, 0, 0], atol=1e-12)
    state, _ = rig.advance(0.35)
    np.testing.assert_array_equal(foot(state, RIGHT), [0.4, 0, 0, 1])


def test_in_a_diagram_fed_by_a_plan_source():
    """Wired in a Diagram to a ConstantValueSource of a plan, the interpolator takes the
    planned step: the foot is in the air mid-swing and on its target after touchdown."""
    builder = DiagramBuilder()
    source = builder.AddNamedSystem(
        "plan_source", ConstantValueSource(AbstractValue.Make(make_plan([REFERENCE_STEP]))))
    feet = builder.AddNamedSystem("feet", SwingFootInterpolator(FEET_M))
    builder.Connect(source.get_output_port(), feet.get_plan_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    feet_context = feet.GetMyContextFromRoot(simulator.get_context())
    simulator.AdvanceTo(LIFTOFF_S + DURATION_S / 2)
    assert feet.get_feet_state_output_port().Eval(feet_context)[3] == 0.0
    simulator.AdvanceTo(TOUCHDOWN_S + 0.01)
    np.testing.assert_array_equal(feet.get_feet_state_output_port().Eval(feet_context),
                                  [TARGET_M, 0, 0, 1, FEET_M[RIGHT], 0, 0, 1])


def test_foot_motions_are_shared_not_copied_by_context_clones():
    """The foot motions are immutable values: deepcopy (what Drake's clone of an
    abstract state, at every unrestricted update, calls) returns the motion itself,
    and a cloned context mid-swing holds the same motions and gives the same outputs,
    while an update of the clone leaves the original's motions as they were."""
    rig = Rig(make_plan([REFERENCE_STEP]))
    rig.simulator.AdvanceTo(LIFTOFF_S + DURATION_S / 2)
    system, context = rig.system, rig.context
    motions = [system._motion(context, f) for f in (LEFT, RIGHT)]
    assert type(motions[LEFT]).__name__ == "FootSwing"
    assert type(motions[RIGHT]).__name__ == "FootOnGround"
    for motion in motions:
        assert copy.deepcopy(motion) is motion
    clone = context.Clone()
    assert [system._motion(clone, f) for f in (LEFT, RIGHT)] == motions
    for port in (system.get_feet_state_output_port(), system.get_feet_pose_output_port()):
        np.testing.assert_array_equal(port.Eval(clone), port.Eval(context))
    clone.SetAbstractState(int(system._motion_indices[LEFT]), motions[RIGHT])
    assert system._motion(context, LEFT) is motions[LEFT]


@pytest.mark.parametrize("kwargs, field", [
    (dict(update_period_s=0.0), "update_period_s"),
    (dict(update_period_s=-0.005), "update_period_s"),
    (dict(update_period_s=math.nan), "update_period_s"),
    (dict(update_period_s=True), "update_period_s"),
    (dict(step_height_m=-0.01), "step_height_m"),
    (dict(step_height_m=math.inf), "step_height_m"),
    (dict(ankle_height_m=-0.07), "ankle_height_m"),
    (dict(ankle_height_m="0.07"), "ankle_height_m"),
    (dict(min_swing_time_s=0.0), "min_swing_time_s"),
    (dict(initial_foot_positions_m=(0.0,)), "initial_foot_positions_m"),
    (dict(initial_foot_positions_m=(0.0, math.nan)), "initial_foot_positions_m"),
    (dict(initial_foot_positions_m="ab"), "initial_foot_positions_m"),
])
def test_bad_constructor_input_raises_parameter_error(kwargs, field):
    """Each invalid constructor argument raises ParameterError naming that field."""
    with pytest.raises(ParameterError, match=field):
        SwingFootInterpolator(**kwargs)


def test_bad_foot_positions_raise_parameter_error():
    """SetFootPositions rejects anything but two finite numbers with ParameterError."""
    system = SwingFootInterpolator()
    context = system.CreateDefaultContext()
    with pytest.raises(ParameterError, match="foot_positions_m"):
        system.SetFootPositions(context, [0.0, math.inf])


def test_the_core_alone_gives_the_systems_feet():
    """SwingFeetCore, without Drake, steps a foot through a plan's swing as the
    LeafSystem does: lifted at the lift-off, on the quintic (C2 at the re-target),
    landed at the step's x at the touchdown, and moved to a measured foot standing
    still elsewhere; the shell's outputs are the core's, bit for bit."""
    from balance_mpc.systems.swing_foot_interpolator import (FootOnGround, FootSwing,
                                                             SwingFeetCore)
    core = SwingFeetCore()
    plan = make_plan([PlannedStep(foot=RIGHT, liftoff_time_s=0.0,
                                      touchdown_time_s=0.4, position_m=0.3)])
    motion = core.update(FootOnGround(0.0), plan, RIGHT, 0.0)
    assert isinstance(motion, FootSwing) and motion.target_m == 0.3
    x, v, a, contact = core.foot_state(motion, 0.2)
    assert 0.0 < x < 0.3 and v > 0 and contact == 0.0
    assert core.ankle_height(motion, 0.2) == pytest.approx(
        core.ankle_height_m + core.step_height_m)        # the bump's top at half-swing
    moved = make_plan([PlannedStep(foot=RIGHT, liftoff_time_s=0.0,
                                       touchdown_time_s=0.5, position_m=0.35)])
    retargeted = core.update(motion, moved, RIGHT, 0.2)
    np.testing.assert_allclose(core.foot_state(retargeted, 0.2)[:3],
                               core.foot_state(motion, 0.2)[:3], atol=1e-12)
    landed = core.update(retargeted, moved, RIGHT, 0.5)
    assert landed == FootOnGround(0.35)
    measured = [0.0, 0.0, 0.0, 1.0, 0.36, 0.0, 0.0, 1.0]
    assert core.update(landed, moved, RIGHT, 0.6, measured) == FootOnGround(0.36)
    with pytest.raises(ParameterError, match="SwingFeetCore.step_height_m"):
        SwingFeetCore(step_height_m=-1.0)

    system = SwingFootInterpolator()
    context = system.CreateDefaultContext()
    system.get_plan_input_port().FixValue(context, plan)
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.2)
    state = system.get_feet_state_output_port().Eval(context)
    motion_now = context.get_abstract_state(1).get_value()
    assert tuple(state[4:]) == core.foot_state(motion_now, 0.2)
