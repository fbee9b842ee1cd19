"""Tests of the builders users compose (balance_mpc.diagrams.builders), on the humanoid
and on a second robot (balance_mpc.models.small_biped)."""


import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import LogVectorOutput

from balance_mpc.diagrams import (AddBalancePlanner, AddWholeBodyBalanceController,
                                  InitialPositions, PlannerBody, WholeBodyMpcParameters)
from balance_mpc.diagrams.builders import WHOLE_BODY_MIN_STEP_DURATION_S, StepsTaken
from balance_mpc.diagrams.outcome import REST_TRUNK_RATE_RADPS
from balance_mpc.models.biped_names import BipedNames
from balance_mpc.models.errors import ParameterError
from balance_mpc.models.humanoid import AddHumanoid, HumanoidPlantConfig
from balance_mpc.models.parameters import BodyParameters, MpcParameters, PushParameters
from balance_mpc.models.small_biped import (SMALL_BIPED_NAMES, AddSmallBiped,
                                            SmallBipedBody, SmallBipedParameters)
from balance_mpc.systems.lip_flywheel_plant import LipFlywheelPlant
from balance_mpc.systems.plan import PlannedStep
from balance_mpc.systems.plan_logger import PlanRecord
from balance_mpc.systems.push_source import PushSource

REST_SPEED_MPS = 0.05


def _humanoid(builder, time_step_s=2e-3):
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(time_step_s), builder)
    AddHumanoid(plant)
    plant.Finalize()
    plant.SetDefaultPositions(InitialPositions(plant, BodyParameters()))
    return plant


def test_whole_body_handles_and_defaults():
    """Interface: AddWholeBodyBalanceController adds named systems, returns a state
    input of the plant's [q; v] size and an actuation output of its actuators' size,
    connects them to the plant by default, and plans with the whole body's defaults:
    steps of at least WHOLE_BODY_MIN_STEP_DURATION_S (0.3 s) and PlannerBody(body)."""
    builder = DiagramBuilder()
    plant = _humanoid(builder)
    stack = AddWholeBodyBalanceController(builder, plant)
    diagram = builder.Build()
    names = {s.get_name() for s in diagram.GetSystems()}
    assert {"estimator", "planner", "swing_feet", "controller", "plan_logger",
            "plant_state", "com_for_planner", "trunk_for_planner"} <= names
    assert stack.state_input.size() == plant.num_multibody_states()
    assert stack.actuation_output.size() == plant.num_actuators() == 6
    assert stack.planner.mpc.min_step_duration_s == WHOLE_BODY_MIN_STEP_DURATION_S == 0.3
    assert stack.planner.mpc.step_duration_s >= 0.3
    assert stack.planner.body == PlannerBody(BodyParameters())
    context = diagram.CreateDefaultContext()
    assert plant.get_actuation_input_port().HasValue(plant.GetMyContextFromRoot(context))
    assert stack.state_input.HasValue(
        diagram.GetSubsystemContext(stack.state_input.get_system(), context))
    assert np.array_equal(stack.initial_positions, plant.GetDefaultPositions())
    # The planner starts from the plant's default stance.
    com = stack.planner.get_com_reference_output_port().Eval(
        stack.planner.GetMyContextFromRoot(context))
    assert com[0] == pytest.approx(BodyParameters().standing_com_from_ankle_m, abs=1e-6)


def test_whole_body_mpc_parameters_keep_given_fields():
    """Interface: WholeBodyMpcParameters sets the 0.3 s shortest step only where the
    caller does not, and otherwise is MpcParameters."""
    assert WholeBodyMpcParameters().min_step_duration_s == 0.3
    assert WholeBodyMpcParameters(min_step_duration_s=0.2).min_step_duration_s == 0.2
    assert WholeBodyMpcParameters(horizon_intervals=12).horizon_intervals == 12
    assert WholeBodyMpcParameters().period_s == MpcParameters().period_s


def test_whole_body_builder_refuses_bad_arguments():
    """Bad input: an unfinalized or continuous plant, a controller period that is not
    a whole number of plant steps, nominal positions of the wrong size, or names that
    are not the plant's are refused with the field's name."""
    builder = DiagramBuilder()
    plant = _humanoid(builder)
    with pytest.raises(ParameterError, match="controller_period_s"):
        AddWholeBodyBalanceController(builder, plant, controller_period_s=0.003)
    with pytest.raises(ParameterError, match="nominal_positions"):
        AddWholeBodyBalanceController(builder, plant, nominal_positions=[0.0, 1.0])
    with pytest.raises(ParameterError, match=r"BipedNames\.trunk"):
        AddWholeBodyBalanceController(builder, plant, names=SMALL_BIPED_NAMES)
    with pytest.raises(ParameterError, match=r"BipedNames\.toes\[1\]"):
        AddWholeBodyBalanceController(builder, plant, names=BipedNames(
            toes=("toe_left", "toe_r")))
    other = DiagramBuilder()
    raw, _ = AddMultibodyPlant(HumanoidPlantConfig(2e-3), other)
    AddHumanoid(raw)
    with pytest.raises(ParameterError, match="plant"):
        AddWholeBodyBalanceController(other, raw)


def test_balance_planner_closes_the_reduced_loop():
    """Closed loop: AddBalancePlanner's handles are all a LIP + flywheel needs; with
    its four connections the Fig 4 push (1.5 m g for 0.05 s) is recovered by stepping
    (the CoM ends slower than 0.05 m/s, at least one step logged by the plan logger)."""
    body = BodyParameters()
    builder = DiagramBuilder()
    x0 = body.standing_com_from_ankle_m
    plant = builder.AddSystem(LipFlywheelPlant(body, [x0, 0.0, 0.0, 0.0]))
    stack = AddBalancePlanner(builder, body=body, initial_com_m=x0)
    push = builder.AddSystem(PushSource(PushParameters(), body.mass_kg))
    builder.Connect(push.get_force_output_port(), plant.get_push_force_input_port())
    builder.Connect(stack.cop_reference_output, plant.get_cop_input_port())
    builder.Connect(stack.trunk_torque_reference_output, plant.get_trunk_torque_input_port())
    builder.Connect(plant.get_com_state_output_port(), stack.com_state_input)
    builder.Connect(plant.get_trunk_state_output_port(), stack.trunk_state_input)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(2.0)
    root = simulator.get_context()
    com = plant.get_com_state_output_port().Eval(plant.GetMyContextFromRoot(root))
    assert abs(com[1]) < REST_SPEED_MPS
    steps = StepsTaken(stack.plan_logger.FindRecords(root))
    assert len(steps) >= 1 and steps[0].position_m > 0.1


def test_steps_taken_keeps_begun_steps_once():
    """Hand-checkable: StepsTaken lists a step once (its version in the last record
    during its swing) and leaves out steps that were planned but never begun."""
    a = PlannedStep(1, 0.15, 0.45, 0.40)
    a_replanned = PlannedStep(1, 0.15, 0.44, 0.42)
    later = PlannedStep(0, 0.75, 1.05, 0.42)
    records = [PlanRecord(0.1, 0.1, "ok", 1.0, 0.0, [a, later], ""),
               PlanRecord(0.2, 0.2, "ok", 1.0, 0.0, [a, later], ""),
               PlanRecord(0.3, 0.3, "ok", 1.0, 0.0, [a_replanned], ""),
               PlanRecord(0.5, 0.5, "ok", 1.0, 0.0, [], "")]
    assert StepsTaken(records) == [a_replanned]


class _Outcome:
    """Watches a run: fallen when the trunk frame sinks below 60 % of its initial
    height or a body other than the feet touches the ground."""

    def __init__(self, diagram, plant, names, hip_height_m):
        self.diagram = diagram
        self.plant = plant
        self.trunk = plant.GetBodyByName(names.trunk)
        self.feet = {int(plant.GetBodyByName(n).index()) for n in names.feet}
        self.robot = {int(i) for i in plant.GetBodyIndices(self.trunk.model_instance())}
        self.min_height_m = 0.6 * hip_height_m
        self.fall = ""

    def __call__(self, root):
        context = self.plant.GetMyContextFromRoot(root)
        if self.trunk.EvalPoseInWorld(context).translation()[2] < self.min_height_m:
            self.fall = "trunk low"
        results = self.plant.get_contact_results_output_port().Eval(context)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            for body in (int(info.bodyA_index()), int(info.bodyB_index())):
                if body in self.robot and body not in self.feet:
                    self.fall = "a body other than the feet touched the ground"
        if self.fall:
            return EventStatus.ReachedTermination(self.diagram, self.fall)
        return EventStatus.Succeeded()


def _push_small_biped(magnitude_body_weights: float, direction: float,
                      duration_s: float = 3.0):
    """Runs the small biped under AddWholeBodyBalanceController with a 0.05 s push at
    its CoM; returns (fall reason or "", final CoM state, final trunk state, the
    trunk's largest |pitch|, the steps taken, the feet's final x)."""
    parameters = SmallBipedParameters()
    body = SmallBipedBody(parameters)
    names = SMALL_BIPED_NAMES
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(2e-3), builder)
    AddSmallBiped(plant, parameters=parameters)
    plant.Finalize()
    plant.SetDefaultPositions(InitialPositions(
        plant, body, names=names, initial_guess=plant.GetDefaultPositions()))
    stack = AddWholeBodyBalanceController(builder, plant, body=body, names=names)
    _add_push_at_com(builder, plant, plant.GetBodyByName(names.trunk), PushParameters(
        magnitude_body_weights, 0.05, 0.1, [direction, 0.0, 0.0]), body.mass_kg)
    trunk_log = LogVectorOutput(stack.estimator.get_trunk_state_output_port(), builder,
                                0.01)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    outcome = _Outcome(diagram, plant, names, parameters.hip_height_m())
    simulator.set_monitor(outcome)
    simulator.AdvanceTo(duration_s)
    root = simulator.get_context()
    estimator_context = stack.estimator.GetMyContextFromRoot(root)
    com = stack.estimator.get_com_state_output_port().Eval(estimator_context)
    trunk_now = stack.estimator.get_trunk_state_output_port().Eval(estimator_context)
    feet = stack.estimator.get_feet_state_output_port().Eval(estimator_context)
    return (outcome.fall, com, trunk_now, float(np.max(np.abs(trunk_log.FindLog(root)
                                                               .data()[0]))),
            StepsTaken(stack.plan_logger.FindRecords(root)), (feet[0], feet[4]))


def _add_push_at_com(builder, plant, trunk, push: PushParameters, mass_kg: float):
    """A PushSource applying `push` to `trunk` at the standing CoM, wired to the plant."""
    context = plant.CreateDefaultContext()
    p_TQ = trunk.EvalPoseInWorld(context).inverse() @ \
        plant.CalcCenterOfMassPositionInWorld(context)
    source = builder.AddSystem(PushSource(push, mass_kg, plant=plant,
                                          body_index=trunk.index(), p_BoBq_B=p_TQ))
    builder.Connect(source.get_spatial_forces_output_port(),
                    plant.get_applied_spatial_force_input_port())


def _push_humanoid(mpc=None, duration_s=2.0):
    """The Fig 4 push (1.5 m g, 0.05 s, at the CoM) on the humanoid under
    AddWholeBodyBalanceController(mpc=mpc); returns (fall reason or "", steps, the
    trunk's largest |pitch|)."""
    body = BodyParameters()
    builder = DiagramBuilder()
    plant = _humanoid(builder)
    stack = AddWholeBodyBalanceController(builder, plant, body=body, mpc=mpc)
    trunk = plant.GetBodyByName("trunk")
    context = plant.CreateDefaultContext()
    _add_push_at_com(builder, plant, trunk, PushParameters(), body.mass_kg)
    trunk_log = LogVectorOutput(stack.estimator.get_trunk_state_output_port(), builder,
                                0.01)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    hip_height = trunk.EvalPoseInWorld(context).translation()[2]
    outcome = _Outcome(diagram, plant, BipedNames(), hip_height)
    simulator.set_monitor(outcome)
    simulator.AdvanceTo(duration_s)
    root = simulator.get_context()
    return (outcome.fall, StepsTaken(stack.plan_logger.FindRecords(root)),
            float(np.max(np.abs(trunk_log.FindLog(root).data()[0]))))


def test_whole_body_defaults_are_the_ones_that_recover():
    """Closed loop: with the builder's default MPC settings (WholeBodyMpcParameters)
    the humanoid recovers the Fig 4 push stepping forward (the first step over 0.3 m;
    two or three steps), the trunk within 1.25 rad (the body overshoots the planner's
    0.6 rad bound by up to 0.41 rad around this push: test_whole_body's Fig 4 tests);
    with plain MpcParameters() (the reduced model's 0.15 s shortest step) it does not:
    its first step is short (under 0.25 m) and within 3.2 s it falls or is still
    stepping, at least three steps more than with the defaults. Measured with the
    swing weight 50 (3.2 s): defaults 3 steps, the first 0.47 m (3.11) / 0.43 m
    (3.12); plain, 3.11: a first step of 0.16 m, 6 steps, a fall (the trunk to 2.7
    rad); 3.12: 0.20 m, 9 steps, no fall. Which of fall and endless stepping the
    plain settings end in varies with the library's last digits; that they do not
    recover as the defaults do does not."""
    fall, steps, trunk_peak = _push_humanoid(duration_s=3.2)
    assert fall == ""
    assert len(steps) >= 1 and steps[0].position_m > 0.3
    assert trunk_peak < 1.25
    fall, plain_steps, _ = _push_humanoid(MpcParameters(), duration_s=3.2)
    assert plain_steps[0].position_m < 0.25
    assert fall != "" or len(plain_steps) >= len(steps) + 3, (fall, len(plain_steps))


def test_second_robot_model_differs_from_the_humanoid():
    """Interface: the second robot is another robot: other names, legs 15 % shorter,
    its trunk 25 % lighter and its legs 30 % heavier, its CoM height h 19 % lower."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(2e-3), builder)
    instance = AddSmallBiped(plant)
    plant.Finalize()
    assert not plant.HasBodyNamed("trunk") and plant.HasBodyNamed("torso")
    assert SMALL_BIPED_NAMES.FindModelInstance(plant) == instance
    context = plant.CreateDefaultContext()
    body, human = SmallBipedBody(), BodyParameters()
    assert plant.CalcTotalMass(context) == pytest.approx(body.mass_kg, rel=1e-9)
    assert plant.GetBodyByName("torso").default_mass() == pytest.approx(0.75 * 51.528)
    assert plant.GetBodyByName("l_upper_leg").default_mass() == pytest.approx(1.3 * 7.6)
    knee = plant.GetJointByName("l_knee_pitch").frame_on_parent()
    ankle = plant.GetJointByName("l_ankle_pitch").frame_on_parent()
    assert -knee.GetFixedPoseInBodyFrame().translation()[2] == pytest.approx(0.85 * 0.4312)
    assert -ankle.GetFixedPoseInBodyFrame().translation()[2] == pytest.approx(0.85 * 0.43296)
    # h is 15 mm below the straight legs' CoM, as for the humanoid.
    com = plant.CalcCenterOfMassPositionInWorld(context)
    assert body.com_height_m == pytest.approx(com[2] - 0.015, abs=1e-9)
    assert body.com_height_m < 0.85 * human.com_height_m


@pytest.mark.parametrize("magnitude, direction", [(0.6, 1.0), (0.6, -1.0)])
def test_second_robot_recovers_a_small_push_in_place(magnitude, direction):
    """Closed loop: AddWholeBodyBalanceController, given the second robot's plant, body
    and names and nothing tuned for it, recovers a 0.6 m g push (0.05 s at its CoM)
    forward and backward without a step: no fall, both feet within 1 cm of where
    they stood, the trunk within 0.5 rad, at rest at 3 s (CoM slower than 0.05 m/s,
    trunk slower than REST_TRUNK_RATE_RADPS). Scanned on Python 3.11 / drake 1.51.1
    and 3.12 / drake 1.58: 0-0.9 m g forward and 0.6-0.8 m g backward were recovered
    in place (trunk peak 0.21-0.34 rad), the first step comes at 1.0 m g."""
    fall, com, trunk, trunk_peak, steps, feet = _push_small_biped(magnitude, direction)
    assert fall == ""
    assert abs(com[1]) < REST_SPEED_MPS
    assert abs(trunk[1]) < REST_TRUNK_RATE_RADPS
    assert trunk_peak < 0.5
    assert all(abs(x) < 0.01 for x in feet)


@pytest.mark.parametrize("magnitude, direction",
                         [(1.25, 1.0), (1.35, 1.0), (1.15, -1.0), (1.25, -1.0)])
def test_second_robot_recovers_a_push_by_stepping(magnitude, direction):
    """Closed loop: the same stack recovers pushes of 1.25 and 1.35 m g forward and
    1.15 and 1.25 m g backward by stepping: no fall (the trunk frame stays above 60 %
    of its height and only the feet touch the ground), steps taken and both feet 5 cm
    or more forward (backward), the trunk within 0.9 rad, and at 3 s at rest.

    The margins, from scans of 0.05 s pushes at the CoM, 0.05 m g apart, with the
    daqp controller and the one-search planner (every criterion of this test).
    Forward, Python 3.11 / drake 1.51.1: passed 1.15-1.6 m g, not 1.1 (still stepping
    at 3 s); 3.12 / drake 1.58: passed 1.1-1.45 and 1.55-1.6, fallen at 1.5. Backward,
    both: passed 1.1-1.35 m g, not 1.05 (still stepping), and from 1.4 (3.12) or
    1.45 (3.11) still stepping at 3 s. The pushes here lie at least 0.1 m g inside
    the band clean on both; in it the trunk peaked at 0.33-0.65 rad."""
    fall, com, trunk, trunk_peak, steps, feet = _push_small_biped(magnitude, direction)
    assert fall == ""
    assert abs(com[1]) < REST_SPEED_MPS
    assert abs(trunk[1]) < REST_TRUNK_RATE_RADPS
    assert trunk_peak < 0.9
    assert len(steps) >= 1
    assert all(direction * x > 0.05 for x in feet)
    assert direction * steps[0].position_m > 0
