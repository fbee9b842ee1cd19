"""Builders that add the balance stack to the user's DiagramBuilder, as Drake's
`AddMultibodyPlant` adds a plant: each adds its systems, wires them, and returns
handles to the systems and to the ports the user connects.

- `AddBalancePlanner(builder, ...)`: the MPC planner of the paper, its swing-foot
  interpolator and a PlanLogger. The user feeds it the CoM and trunk states and applies
  its CoP and hip-torque references (the reduced LIP + flywheel loop,
  `reduced_model.MakeReducedModelSimulation`).
- `AddWholeBodyBalanceController(builder, plant, ...)`: everything a planar biped in a
  MultibodyPlant needs to recover from pushes: the state estimator, the planner (through
  AddBalancePlanner), the swing feet and the whole-body QP controller, with the splice
  that gives the planner measured positions and velocities but its own planned
  accelerations. The user connects the plant's state to `state_input` and
  `actuation_output` to the plant's actuation (or lets the builder do it).

    plant.state --> [state_input] --+--> HumanoidStateEstimator --com, trunk--+
                                    |          | feet_state                  | (x, xdot
                                    |          v                             |  measured,
                                    |   SwingFootInterpolator <--plan--+     |  xddot
                                    |     | feet_state, feet_pose      |     |  planned)
                                    |     v                            |     v
                                    +--> WholeBodyController <--refs-- BalanceMpcPlanner
                                              | actuation --> plant.actuation

Defaults are the whole body's, with which the humanoid recovers from the paper's Fig 4
push: the planner steps no quicker than WHOLE_BODY_MIN_STEP_DURATION_S and plans for
PlannerBody(body). With plain MpcParameters() (the reduced model's 0.15 s shortest step)
the Fig 4 push asks for a first swing faster than the hips can drive, and the humanoid
falls. See docs/whole_body.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort
from pydrake.systems.primitives import Adder, MatrixGain, PassThrough

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.models.errors import SolverError, finite_number, require
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.balance_mpc_planner import BalanceMpcPlanner
from balance_mpc.systems.plan import PlannedStep
from balance_mpc.systems.plan_logger import PlanLogger, PlanRecord
from balance_mpc.systems.swing_foot_interpolator import SwingFootInterpolator
from balance_mpc.systems.whole_body.estimator_system import HumanoidStateEstimator
from balance_mpc.systems.whole_body.ik import SagittalWholeBodyIk
from balance_mpc.systems.whole_body.controller_parameters import (
    WholeBodyControllerParameters)
from balance_mpc.systems.whole_body.controller_system import WholeBodyController

WHOLE_BODY_MIN_STEP_DURATION_S = 0.3
"""The planner's shortest step for the whole body (s), the paper's second step. With
MpcParameters' 0.15 s the Fig 4 push gets a first step of about 0.16 s, whose swing
needs more torque than a hip has (190 N m), and the humanoid falls."""
WHOLE_BODY_TRUNK_MAX_RAD = 0.6
"""The planner's forward trunk bound theta_max for the whole body (rad); Table I's is
pi/2 (see PlannerBody)."""
WHOLE_BODY_PLANNER_HIP_TORQUE_NM = 80.0
"""The planner's hip torque bound tau_max of (14) for the whole body (N m); the
actuators keep Table I's 190 N m (see PlannerBody)."""


def WholeBodyMpcParameters(**fields) -> MpcParameters:
    """MpcParameters for a whole body: `MpcParameters(**fields)` whose steps last at
    least WHOLE_BODY_MIN_STEP_DURATION_S (`min_step_duration_s`, and the first guess
    `step_duration_s` no shorter), unless `fields` sets them."""
    fields.setdefault("min_step_duration_s", WHOLE_BODY_MIN_STEP_DURATION_S)
    fields.setdefault("step_duration_s", max(MpcParameters().step_duration_s,
                                             WHOLE_BODY_MIN_STEP_DURATION_S))
    return MpcParameters(**fields)


def PlannerBody(body: BodyParameters) -> BodyParameters:
    """The body the planner plans for on a whole body: `body` with the trunk bound
    theta_max at most WHOLE_BODY_TRUNK_MAX_RAD and the hip torque bound tau_max at most
    WHOLE_BODY_PLANNER_HIP_TORQUE_NM; the plant's actuators and the controller's trunk
    barrier keep `body`'s own limits.

    Why: the reduced model's hip torque is only j thetaddot (1); its flywheel has no
    weight. The humanoid's trunk (51.5 kg, its CoM 0.317 m above the hips) needs
    160 sin(theta) N m from the hips just to be held at theta, all of it from the
    stance hip while the other leg swings. With Table I's bounds the Fig 4 plan bends
    the trunk to 1.35-1.5 rad, where holding it alone takes 155 N m, and both hips
    sit at their 190 N m: the swing foot lags and strikes the ground. With
    theta <= 0.6 rad and j thetaddot <= 80 N m the stance hip needs at most
    160 sin(0.6) + 80 = 170 N m, inside its 190 N m.
    """
    return dataclasses.replace(
        body, theta_max_rad=min(body.theta_max_rad, WHOLE_BODY_TRUNK_MAX_RAD),
        hip_torque_max_Nm=min(body.hip_torque_max_Nm, WHOLE_BODY_PLANNER_HIP_TORQUE_NM))


def InitialPositions(plant: MultibodyPlant, body: BodyParameters, *,
                     names: Optional[BipedNames] = None,
                     initial_guess: Optional[Sequence[float]] = None) -> np.ndarray:
    """The plant's q of a stance to start a push recovery from: the feet flat where
    `initial_guess` has them, the CoM `body.standing_com_from_ankle_m` in front of the
    ankles (above mid-foot) at the planner's height h = `body.com_height_m`, the trunk
    upright (pitch 0), the knees bent to reach h.

    Straight knees are a singularity of the legs: from them no joint acceleration lifts
    a foot, so a foot could not leave the ground quickly for a step; and the LIP the
    planner uses has its CoM at h.

    Args:
        plant: a finalized plant holding the biped on a planar base.
        body: the body (h and the standing CoM offset).
        names: the biped's names; None means BipedNames(), the humanoid's.
        initial_guess: the plant's q with the biped standing, feet flat on the ground
            (the IK's starting point); None means the humanoid's StandingPosition.

    Raises:
        SolverError: if the IK cannot reach that CoM.
    """
    from balance_mpc.models.humanoid import StandingPosition

    names = BipedNames() if names is None else names
    instance = names.FindModelInstance(plant)
    q_guess = StandingPosition(plant, parameters=body) if initial_guess is None \
        else np.asarray(initial_guess, float)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q_guess)
    ankle_height = AnkleHeight(plant, names)
    feet = []
    for name in names.ankles:
        x = plant.GetJointByName(name, instance).frame_on_child().CalcPoseInWorld(context) \
            .translation()[0]
        feet += [x, ankle_height, 0.0]
    ik = SagittalWholeBodyIk(plant, model_instance=instance, trunk_name=names.trunk,
                             leg_joint_names=names.leg_joints)
    com = [float(np.mean(feet[0::3])) + body.standing_com_from_ankle_m, body.com_height_m]
    solution = ik.Solve(com, 0.0, feet, initial_positions=q_guess, max_iterations=100)
    if not (solution.converged and all(solution.feet_reached)):
        raise SolverError(f"InitialPositions: no stance puts the CoM at {com} m with the "
                          f"feet flat at {feet} (CoM error {solution.com_error_m:.2e} m)")
    return solution.positions


def AnkleHeight(plant: MultibodyPlant, names: BipedNames) -> float:
    """The height of the left ankle above its sole (m): minus the z of the heel frame
    in the foot's frame, which is at the ankle."""
    instance = names.FindModelInstance(plant)
    return float(-plant.GetFrameByName(names.heels[0], instance)
                 .GetFixedPoseInBodyFrame().translation()[2])


def StepsTaken(records: Sequence[PlanRecord]) -> List[PlannedStep]:
    """The steps a run took, as the plan last had them before each touched down.

    A step is taken when a record made after its lift-off still lists it (a plan
    lists the step in progress first); of a step's versions the one in the last
    record before its touch-down is kept (its landing time and place are re-planned
    while it swings). Steps planned but never begun are not listed.

    Args:
        records: a PlanLogger's records, oldest first (`GetRecords(context)`).

    Returns:
        The steps, by lift-off time.
    """
    taken = {}
    for record in records:
        for step in record.steps:
            if step.liftoff_time_s <= record.time_s <= step.touchdown_time_s:
                taken[(step.foot, step.liftoff_time_s)] = step
    return sorted(taken.values(), key=lambda s: s.liftoff_time_s)


@dataclass
class BalancePlannerHandles:
    """What AddBalancePlanner returns: its systems and the ports the user connects.

    Attributes:
        planner: the BalanceMpcPlanner ("planner").
        swing_feet: the SwingFootInterpolator ("swing_feet"), which gives the planner
            its `feet_state` and follows the plan's footsteps.
        plan_logger: the PlanLogger ("plan_logger"): `GetRecords(context)` or
            `FindRecords(root_context)` lists each tick's plan and its steps.
        com_state_input: the planner's `com_state` [x, xdot, xddot] (m, m/s, m/s^2).
        trunk_state_input: the planner's `trunk_state` [theta, thetadot, thetaddot].
        cop_reference_output: the plan's CoP x now (m), `cop_reference`.
        trunk_torque_reference_output: the plan's hip torque j thetaddot (N m).
        plan_output: the plan (BalancePlan), `plan`.
    """

    planner: BalanceMpcPlanner
    swing_feet: SwingFootInterpolator
    plan_logger: PlanLogger
    com_state_input: InputPort
    trunk_state_input: InputPort
    cop_reference_output: OutputPort
    trunk_torque_reference_output: OutputPort
    plan_output: OutputPort


def AddBalancePlanner(builder: DiagramBuilder, *,
                      body: Optional[BodyParameters] = None,
                      weights: Optional[CostWeights] = None,
                      mpc: Optional[MpcParameters] = None,
                      initial_com_m: float = 0.0,
                      initial_feet_m: Sequence[float] = (0.0, 0.0),
                      ankle_height_m: Optional[float] = None) -> BalancePlannerHandles:
    """Adds the MPC planner, its swing-foot interpolator and a plan logger to `builder`.

    Wires the interpolator's `feet_state` into the planner, the plan into the
    interpolator and the logger. Left to the user: the planner's `com_state` and
    `trunk_state` inputs, and what its references drive. The interpolator updates ten
    times per planner period; its optional `measured_feet_state` input is left free.

    Args:
        builder: the user's DiagramBuilder.
        body: the body planned for; None means BodyParameters() (Table I).
        weights: the cost weights; None means CostWeights() (Table I).
        mpc: horizon, gait and solver settings; None means MpcParameters(), the
            paper's reduced model.
        initial_com_m: the CoM x of the default context's resting plan (m).
        initial_feet_m: the ankles' x (left, right) in the default context (m).
        ankle_height_m: the ankles' height above the soles (m), for the interpolator's
            feet_pose; None means its default (0.039 H of Table I's body).

    Returns:
        The handles (BalancePlannerHandles).
    """
    require(isinstance(builder, DiagramBuilder), "builder", builder, "a DiagramBuilder")
    mpc = MpcParameters() if mpc is None else mpc
    planner = builder.AddNamedSystem("planner", BalanceMpcPlanner(
        body, weights, mpc, initial_com_m=initial_com_m, initial_feet_m=initial_feet_m))
    extra = {} if ankle_height_m is None else {"ankle_height_m": ankle_height_m}
    feet = builder.AddNamedSystem("swing_feet", SwingFootInterpolator(
        tuple(initial_feet_m), update_period_s=mpc.period_s / 10, **extra))
    plan_logger = builder.AddNamedSystem("plan_logger", PlanLogger(mpc.period_s))
    builder.Connect(feet.get_feet_state_output_port(), planner.get_feet_state_input_port())
    builder.Connect(planner.get_plan_output_port(), feet.get_plan_input_port())
    builder.Connect(planner.get_plan_output_port(), plan_logger.get_plan_input_port())
    return BalancePlannerHandles(
        planner, feet, plan_logger, planner.get_com_state_input_port(),
        planner.get_trunk_state_input_port(), planner.get_cop_reference_output_port(),
        planner.get_trunk_torque_reference_output_port(), planner.get_plan_output_port())


@dataclass
class WholeBodyBalanceControllerHandles:
    """What AddWholeBodyBalanceController returns: its systems and the ports the user
    connects.

    Attributes:
        estimator: the HumanoidStateEstimator ("estimator").
        planner, swing_feet, plan_logger: as in BalancePlannerHandles.
        controller: the WholeBodyController ("controller"); `GetTicks(context)` lists
            its QP ticks.
        state_input: the plant's state [q; v] the estimator and the controller read
            (a PassThrough's input, "plant_state").
        actuation_output: the joint torques u (N m), the controller's `actuation`.
        plan_output: the plan (BalancePlan).
        initial_positions: the nominal q: the controller's posture and CoM height
            reference, where the planner's initial CoM and feet were read.
    """

    estimator: HumanoidStateEstimator
    planner: BalanceMpcPlanner
    swing_feet: SwingFootInterpolator
    plan_logger: PlanLogger
    controller: WholeBodyController
    state_input: InputPort
    actuation_output: OutputPort
    plan_output: OutputPort
    initial_positions: np.ndarray


def AddWholeBodyBalanceController(
        builder: DiagramBuilder, plant: MultibodyPlant, *,
        body: Optional[BodyParameters] = None,
        names: Optional[BipedNames] = None,
        model_instance: Optional[ModelInstanceIndex] = None,
        weights: Optional[CostWeights] = None,
        mpc: Optional[MpcParameters] = None,
        planner_body: Optional[BodyParameters] = None,
        controller_parameters: Optional[WholeBodyControllerParameters] = None,
        nominal_positions: Optional[ArrayLike] = None,
        controller_period_s: Optional[float] = None,
        connect_plant: bool = True) -> WholeBodyBalanceControllerHandles:
    """Adds the whole-body push-recovery stack for the biped in `plant` to `builder`.

    Adds the estimator, the planner with its swing feet and plan logger
    (AddBalancePlanner), the controller, and the splice that feeds the planner the
    estimator's measured CoM and trunk positions and velocities with the plan's own
    accelerations (the controller realises those; the measured CoM acceleration, the
    contact forces over m, jumps at every impact). Wires the plant's contact results
    into the estimator, the estimator's feet into the swing feet (a grounded foot moves
    to where it really stands), the plan's references and the swing feet into the
    controller.

    Args:
        builder: the user's DiagramBuilder, which holds `plant`.
        plant: the finalized, discrete MultibodyPlant holding the biped on a planar
            base, with point contact (HumanoidPlantConfig).
        body: the biped's body (mass, h, feet, limits); None means BodyParameters()
            (Table I, the humanoid's).
        names: the biped's names; None means BipedNames(), the humanoid's.
        model_instance: the biped's model instance; None means the trunk's.
        weights: the planner's cost weights; None means CostWeights().
        mpc: the planner's settings; None means WholeBodyMpcParameters() (steps of
            0.3 s at least: see the module docstring).
        planner_body: the body the planner plans for; None means PlannerBody(body).
        controller_parameters: the controller's gains and weights; None for defaults.
        nominal_positions: the plant's q of the initial stance (feet flat, knees
            bent, e.g. InitialPositions); None means the plant's default positions.
            The planner's initial CoM and feet are read from it.
        controller_period_s: the controller's period (s), a whole number of plant
            steps; None means one plant step. Its updates come half a plant step
            after the plant's steps, so that the torques a step applies were computed
            from the state the step before made.
        connect_plant: connect the plant's state to `state_input` and
            `actuation_output` to the plant's actuation; False leaves both to the user
            (e.g. to put a sensing delay in between).

    Returns:
        The handles (WholeBodyBalanceControllerHandles).

    Raises:
        ParameterError: a bad argument, or a name of `names` not in the plant.
    """
    require(isinstance(builder, DiagramBuilder), "builder", builder, "a DiagramBuilder")
    require(isinstance(plant, MultibodyPlant) and plant.is_finalized()
            and plant.time_step() > 0, "plant", plant,
            "a finalized discrete MultibodyPlant (time_step > 0)")
    body = BodyParameters() if body is None else body
    names = BipedNames() if names is None else names
    require(isinstance(names, BipedNames), "names", names, "a BipedNames or None")
    instance = names.FindModelInstance(plant, model_instance)
    mpc = WholeBodyMpcParameters() if mpc is None else mpc
    plant_step = plant.time_step()
    if controller_period_s is None:
        controller_period_s = plant_step
    period_ok = finite_number(controller_period_s)
    steps_per_tick = round(controller_period_s / plant_step) if period_ok else 0
    require(period_ok and steps_per_tick >= 1
            and abs(steps_per_tick * plant_step - controller_period_s) < 1e-12,
            "controller_period_s", controller_period_s,
            f"a whole number of plant steps ({plant_step} s), or None for one")
    context = plant.CreateDefaultContext()
    q0 = plant.GetPositions(context).copy() if nominal_positions is None \
        else np.asarray(nominal_positions, float)
    require(q0.shape == (plant.num_positions(),) and bool(np.all(np.isfinite(q0))),
            "nominal_positions", nominal_positions,
            f"{plant.num_positions()} finite numbers (the plant's q), or None")
    plant.SetPositions(context, q0)
    p_WC = plant.CalcCenterOfMassPositionInWorld(context, [instance])
    ankles_x = [plant.GetJointByName(n, instance).frame_on_child().CalcPoseInWorld(context)
                .translation()[0] for n in names.ankles]

    estimator = builder.AddNamedSystem("estimator", HumanoidStateEstimator(
        plant, model_instance=instance, names=names))
    stack = AddBalancePlanner(
        builder, body=PlannerBody(body) if planner_body is None else planner_body,
        weights=weights, mpc=mpc, initial_com_m=float(p_WC[0]), initial_feet_m=ankles_x,
        ankle_height_m=AnkleHeight(plant, names))
    planner, feet = stack.planner, stack.swing_feet
    controller = builder.AddNamedSystem("controller", WholeBodyController(
        plant, parameters=controller_parameters, nominal_positions=q0,
        model_instance=instance, names=names, update_period_s=controller_period_s,
        update_offset_s=0.5 * plant_step,
        trunk_pitch_limits_rad=(body.theta_min_rad, body.theta_max_rad)))
    state = builder.AddNamedSystem("plant_state", PassThrough(plant.num_multibody_states()))

    builder.Connect(state.get_output_port(), estimator.get_state_input_port())
    builder.Connect(plant.get_contact_results_output_port(),
                    estimator.get_contact_results_input_port())
    # The planner's state: position and velocity measured, acceleration the plan's own.
    for name, measured, planned, planner_port in (
            ("com", estimator.get_com_state_output_port(),
             planner.get_com_reference_output_port(), planner.get_com_state_input_port()),
            ("trunk", estimator.get_trunk_state_output_port(),
             planner.get_trunk_reference_output_port(),
             planner.get_trunk_state_input_port())):
        keep = builder.AddNamedSystem(f"{name}_measured_part",
                                      MatrixGain(np.diag([1.0, 1.0, 0.0])))
        take = builder.AddNamedSystem(f"{name}_planned_part",
                                      MatrixGain(np.diag([0.0, 0.0, 1.0])))
        adder = builder.AddNamedSystem(f"{name}_for_planner", Adder(2, 3))
        builder.Connect(measured, keep.get_input_port())
        builder.Connect(planned, take.get_input_port())
        builder.Connect(keep.get_output_port(), adder.get_input_port(0))
        builder.Connect(take.get_output_port(), adder.get_input_port(1))
        builder.Connect(adder.get_output_port(), planner_port)
    builder.Connect(state.get_output_port(), controller.get_state_input_port())
    builder.Connect(planner.get_com_reference_output_port(),
                    controller.get_com_reference_input_port())
    builder.Connect(planner.get_trunk_reference_output_port(),
                    controller.get_trunk_reference_input_port())
    builder.Connect(planner.get_cop_reference_output_port(),
                    controller.get_cop_reference_input_port())
    builder.Connect(feet.get_feet_state_output_port(),
                    controller.get_feet_state_input_port())
    builder.Connect(feet.get_feet_pose_output_port(), controller.get_feet_pose_input_port())
    builder.Connect(estimator.get_feet_state_output_port(),
                    feet.get_measured_feet_state_input_port())
    if connect_plant:
        builder.Connect(plant.get_state_output_port(), state.get_input_port())
        builder.Connect(controller.get_actuation_output_port(),
                        plant.get_actuation_input_port())
    return WholeBodyBalanceControllerHandles(
        estimator, planner, feet, stack.plan_logger, controller, state.get_input_port(),
        controller.get_actuation_output_port(), planner.get_plan_output_port(), q0)
