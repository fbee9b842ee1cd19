"""Push recovery of the whole-body humanoid: the planner's plan realised in Drake.

    PushSource --spatial_forces--> MultibodyPlant (2 ms, SAP) --state--+--------------+
                                        ^ actuation   | contact_results |              |
                                        |             v                 v              |
    WholeBodyController <-- refs --  BalanceMpcPlanner <-- HumanoidStateEstimator      |
        ^  ^                            | plan        ^ feet_state                    |
        |  +-- feet_state, feet_pose -- SwingFootInterpolator                          |
        +----------------------------------------------------------------- state -----+

The controller stack (estimator, planner, swing feet, controller) is added by
`builders.AddWholeBodyBalanceController`; this module adds the plant, the pushes, the
loggers, the ground-reaction meter and the fall monitor around it. The planner's CoM
and trunk states take their positions and velocities from the estimator (the plant's
true state) and their accelerations from the plan itself: the controller realises the
planned accelerations, and the measured CoM acceleration (the contact forces over m)
jumps with every impact. The swing-foot interpolator, which
follows the plan's footsteps, gives the planner its feet (as in the reduced model) and
the controller its desired feet. The controller's torques realise the plan's CoM, trunk
and CoP (see `WholeBodyController`). The push acts on the trunk at the point that is at
the CoM in the initial stance.

Initial stance (`InitialPositions`): the feet flat with the ankles at x = 0, the CoM
0.067 m in front of them (above mid-foot, as StandingPosition puts it) but at the
planner's height h = 1.012 m, knees bent, trunk upright: StandingPosition's straight
knees are a singularity from which no joint acceleration lifts a foot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Dict, Optional

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, SceneGraph
from pydrake.multibody.plant import (AddMultibodyPlant, ExternallyAppliedSpatialForceMultiplexer,
                                    MultibodyPlant)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder, EventStatus
from pydrake.systems.primitives import (Adder, DiscreteTimeDelay, LogVectorOutput,
                                        VectorLogSink)

from balance_mpc.diagrams.builders import (  # noqa: F401 (re-exported)
    WHOLE_BODY_MIN_STEP_DURATION_S, WHOLE_BODY_PLANNER_HIP_TORQUE_NM,
    WHOLE_BODY_TRUNK_MAX_RAD, AddWholeBodyBalanceController, InitialPositions,
    PlannerBody, WholeBodyMpcParameters)
from balance_mpc.diagrams.outcome import REST_TRUNK_RATE_RADPS
from balance_mpc.diagrams.reduced_model import advance_with_progress
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.diagrams.whole_body_result import (  # noqa: F401 (re-exported)
    WholeBodyResult, WholeBodyResultFromLogs)
from balance_mpc.models.humanoid import (AddHumanoid, HumanoidNames, HumanoidParameters,
                                         HumanoidPlantConfig)
from balance_mpc.models.errors import finite_number, require
from balance_mpc.models.parameters import BodyParameters
from balance_mpc.systems.balance_mpc_planner import BalanceMpcPlanner
from balance_mpc.systems.plan_logger import PlanLogger
from balance_mpc.systems.push_source import PushSource
from balance_mpc.systems.swing_foot_interpolator import SwingFootInterpolator
from balance_mpc.systems.whole_body.controller_parameters import (
    WholeBodyControllerParameters)
from balance_mpc.systems.whole_body.controller_system import WholeBodyController
from balance_mpc.systems.whole_body.estimator_system import HumanoidStateEstimator
from balance_mpc.systems.whole_body.ground_reaction import (  # noqa: F401 (re-exported)
    GR_COP, GR_FX, GR_FZ, GR_LEFT_N, GR_OTHER, GR_RIGHT_N, GroundReaction)
from balance_mpc.systems.whole_body.overlay import RecoveryOverlay

LOG_PERIOD_S = 0.005
WHOLE_BODY_TIME_STEP_S = 2e-3
"""The whole-body plant's default time step (s), which is also the controller's
default period: one QP per plant step, its update half a plant step after each step,
so that the torques a step applies were computed from the state the step before made.
`plant_time_step_s=1e-3` (MakePushRecoverySimulation, simulate_whole_body; the
benchmarks' `--time-step 0.001`) gives a 1 ms plant and controller. What each costs in
speed and in recoveries: benchmarks/README.md (whole-body real-time factor and
robustness sweep)."""
FALL_TRUNK_HEIGHT_M = 0.6
"""The body has fallen when the trunk frame (the hips) is lower than this (m)."""

def WholeBodyScenario(**fields) -> Scenario:
    """A whole-body Scenario: `Scenario(model="whole_body", **fields)` whose planner
    steps no quicker than WHOLE_BODY_MIN_STEP_DURATION_S (unless `mpc` is given).

    What the whole body does besides, and why (the planner's core is the reduced
    model's, unchanged):

    - the planner plans for PlannerBody(body): theta_max = 0.6 rad instead of pi/2 and
      tau_max = 80 N m instead of 190 N m (the actuators keep 190 N m): the reduced
      model's hip torque j thetaddot knows nothing of the trunk's weight;
    - the swing-foot interpolator reads the measured feet and moves a grounded foot to
      where it really stands, so that the planner's CoP and footsteps are about the
      real feet (a foot lands a few cm off its target);
    - the controller's friction cones use mu = 0.45 (was 0.6), and its CoM height
      target drops with the trunk's bend so that the legs do not stretch onto the
      knee limit (see WholeBodyControllerParameters);
    - a run stopped at rest waits for the trunk too to be still (judge_outcome asks it).

    Why each of these, and what was tried and not kept: docs/whole_body.md; the
    sweeps that chose them: benchmarks/README.md.
    """
    fields.setdefault("mpc", WholeBodyMpcParameters())
    return Scenario(model="whole_body", **fields)


@dataclass
class WholeBodySimulation:
    """What MakePushRecoverySimulation returns: the Diagram and handles to its parts."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    planner: BalanceMpcPlanner
    feet: SwingFootInterpolator
    controller: WholeBodyController
    estimator: HumanoidStateEstimator
    push: PushSource
    ground_reaction: GroundReaction
    plan_logger: PlanLogger
    loggers: Dict[str, VectorLogSink]
    scenario: Scenario
    initial_positions: np.ndarray
    visualizer: Optional[MeshcatVisualizer] = None
    sensing_delay: Optional[DiscreteTimeDelay] = None


def MakePushRecoverySimulation(scenario: Scenario, meshcat=None, *,
                               controller_parameters: Optional[
                                   WholeBodyControllerParameters] = None,
                               log_period_s: float = LOG_PERIOD_S,
                               planner_body: Optional[BodyParameters] = None,
                               plant_time_step_s: float = WHOLE_BODY_TIME_STEP_S,
                               controller_period_s: Optional[float] = None
                               ) -> WholeBodySimulation:
    """Builds the whole-body push-recovery Diagram for `scenario`.

    Args:
        scenario: the scenario (its model field is ignored: this is the whole body).
        meshcat: a Meshcat to draw the humanoid, its CoM, CoP and the push in; None for
            none.
        controller_parameters: the controller's gains and weights; None for defaults.
        log_period_s: the loggers' period (s).
        planner_body: the body the planner plans for; None means
            PlannerBody(scenario.body). The plant is always built from scenario.body.
        plant_time_step_s: the plant's time step (s), > 0 (HumanoidPlantConfig).
        controller_period_s: the controller's period (s), a whole number of plant
            steps; None means one plant step. Its torques are held between its
            updates, which come half a plant step after a plant step.

    Returns:
        The Diagram and handles. Its default context stands the humanoid still
        (StandingPosition: CoM above mid-foot, 0.067 m in front of the ankles).
        `scenario.plant_perturbation`'s ground friction and sensing delay are built
        in (the delay, `sensing_delay`, starts full of the default state); its mass
        and CoM changes are context parameters, set by ApplyPlantPerturbation.
    """
    require(finite_number(plant_time_step_s) and plant_time_step_s > 0,
            "plant_time_step_s", plant_time_step_s, "a finite number of seconds > 0")
    b = scenario.body
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(HumanoidPlantConfig(plant_time_step_s),
                                           builder)
    plant.set_name("plant")
    perturbation = scenario.plant_perturbation
    AddHumanoid(plant, parameters=HumanoidParameters(
        body=b, ground_friction=perturbation.ground_friction))
    plant.Finalize()
    q0 = InitialPositions(plant, b)
    plant.SetDefaultPositions(q0)
    stack = AddWholeBodyBalanceController(
        builder, plant, body=b, weights=scenario.weights, mpc=scenario.mpc,
        planner_body=planner_body, controller_parameters=controller_parameters,
        nominal_positions=q0, controller_period_s=controller_period_s,
        connect_plant=False)
    estimator, planner, feet, controller = (stack.estimator, stack.planner,
                                            stack.swing_feet, stack.controller)
    controller_period_s = controller.GetUniquePeriodicDiscreteUpdateAttribute().period_sec()
    context = plant.CreateDefaultContext()
    instance = plant.GetBodyByName(HumanoidNames.TRUNK).model_instance()
    p_WC = plant.CalcCenterOfMassPositionInWorld(context, [instance])
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK)
    X_TW = trunk.EvalPoseInWorld(context).inverse()
    # Each push's application point on the trunk: at the CoM, or at its height.
    p_TQs = [X_TW @ np.array([p_WC[0], 0.0, p_WC[2] if p.height_m is None else p.height_m])
             for p in scenario.pushes()]

    sources = [builder.AddNamedSystem("push" if k == 0 else f"push_{k}", PushSource(
        p, b.mass_kg, plant=plant, body_index=trunk.index(), p_BoBq_B=p_TQs[k],
        gravity_mps2=b.gravity_mps2)) for k, p in enumerate(scenario.pushes())]
    push = sources[0]
    push_force, push_spatial = (push.get_force_output_port(),
                                push.get_spatial_forces_output_port())
    if len(sources) > 1:  # the pushes' forces summed, their spatial forces listed
        total = builder.AddNamedSystem("push_sum", Adder(len(sources), 3))
        mux = builder.AddNamedSystem("push_spatial_forces",
                                     ExternallyAppliedSpatialForceMultiplexer(len(sources)))
        for k, source in enumerate(sources):
            builder.Connect(source.get_force_output_port(), total.get_input_port(k))
            builder.Connect(source.get_spatial_forces_output_port(), mux.get_input_port(k))
        push_force, push_spatial = total.get_output_port(), mux.get_output_port()
    ground = builder.AddNamedSystem("ground_reaction", GroundReaction(plant))

    # What the estimator and the controller read: the plant's state, or that state
    # sensing_delay_ticks control periods ago.
    sensed_state = plant.get_state_output_port()
    delay = None
    if perturbation.sensing_delay_ticks:
        delay = builder.AddNamedSystem("sensing_delay", DiscreteTimeDelay(
            controller_period_s, perturbation.sensing_delay_ticks,
            plant.num_multibody_states()))
        builder.Connect(plant.get_state_output_port(), delay.get_input_port())
        sensed_state = delay.get_output_port()
    builder.Connect(sensed_state, stack.state_input)
    builder.Connect(stack.actuation_output, plant.get_actuation_input_port())
    builder.Connect(plant.get_contact_results_output_port(),
                    ground.get_contact_results_input_port())
    builder.Connect(push_spatial, plant.get_applied_spatial_force_input_port())

    log_ports = {
        "com": estimator.get_com_state_output_port(),
        "com_height": estimator.get_com_height_output_port(),
        "trunk": estimator.get_trunk_state_output_port(),
        "feet": estimator.get_feet_state_output_port(),
        "feet_plan": feet.get_feet_state_output_port(),
        "com_plan": planner.get_com_reference_output_port(),
        "trunk_plan": planner.get_trunk_reference_output_port(),
        "cop_plan": planner.get_cop_reference_output_port(),
        "hip_torque_plan": planner.get_trunk_torque_reference_output_port(),
        "ground_reaction": ground.get_ground_reaction_output_port(),
        "actuation": controller.get_actuation_output_port(),
        "push_force": push_force,
        "state": plant.get_state_output_port(),
    }
    loggers = {}
    for name, port in log_ports.items():
        loggers[name] = LogVectorOutput(port, builder, log_period_s)
        loggers[name].set_name(f"log_{name}")

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                                    MeshcatVisualizerParams())
        overlay = builder.AddNamedSystem("overlay", RecoveryOverlay(meshcat, plant, sources, p_TQs,
                                                             1 / 32))
        builder.Connect(plant.get_state_output_port(), overlay.get_state_input_port())
        builder.Connect(ground.get_ground_reaction_output_port(),
                        overlay.get_ground_reaction_input_port())
    diagram = builder.Build()
    diagram.set_name("whole_body_push_recovery")
    return WholeBodySimulation(diagram, plant, scene_graph, planner, feet, controller,
                               estimator, push, ground, stack.plan_logger, loggers, scenario,
                               q0, visualizer, delay)


def ApplyPlantPerturbation(sim: WholeBodySimulation, root: Context) -> None:
    """Sets the mass and trunk-CoM changes of `sim.scenario.plant_perturbation` in the
    plant's parameters of `root` (the Diagram's context), and fills the sensing delay
    with the plant's state in it. The controller and the estimator keep the nominal
    model: they evaluate the plant on contexts of their own, made from its defaults.
    """
    p = sim.scenario.plant_perturbation
    plant_context = sim.plant.GetMyMutableContextFromRoot(root)
    instance = sim.plant.GetBodyByName(HumanoidNames.TRUNK).model_instance()
    if p.mass_fraction:
        for index in sim.plant.GetBodyIndices(instance):
            body = sim.plant.get_body(index)
            body.SetMass(plant_context,
                         body.get_mass(plant_context) * (1 + p.mass_fraction))
    if p.trunk_com_fraction:
        trunk = sim.plant.GetBodyByName(HumanoidNames.TRUNK)
        trunk.SetCenterOfMassInBodyFrame(plant_context, (1 + p.trunk_com_fraction)
                                         * trunk.CalcCenterOfMassInBodyFrame(plant_context))
    if sim.sensing_delay is not None:
        x = sim.plant.GetPositionsAndVelocities(plant_context)
        delay_context = sim.sensing_delay.GetMyMutableContextFromRoot(root)
        state = delay_context.get_mutable_discrete_state(0)
        state.SetFromVector(np.tile(x, state.size() // len(x)))


class _FallMonitor:
    """Ends a simulation when the humanoid has fallen, or (optionally) once at rest:
    the CoM slower than the scenario's rest speed and the trunk slower than
    REST_TRUNK_RATE_RADPS, for `stop_at_rest_s`.

    Fallen: the trunk frame (the hips) is lower than FALL_TRUNK_HEIGHT_M, or a body
    other than the feet touches the ground.

    The Simulator calls a monitor after every step: at the plant's steps and at the
    controller's updates half a plant step later. The plant's state (and so its
    contacts) changes only at the plant's steps, so the checks run once per plant
    time step: every plant state is still checked once, a fall is still seen within
    one plant step, and the checks cost half as much.
    """

    def __init__(self, sim: WholeBodySimulation, stop_at_rest_s: Optional[float]):
        self.sim = sim
        self._check_period_s = sim.plant.time_step()
        self._next_check_s = -math.inf
        self.fall_time_s: Optional[float] = None
        self.reason = ""
        self._trunk = sim.plant.GetBodyByName(HumanoidNames.TRUNK)
        self._instance = self._trunk.model_instance()
        self._stop_at_rest_s = stop_at_rest_s
        self._rest_since: Optional[float] = None
        pushed = any(p.magnitude_body_weights > 0 for p in sim.scenario.pushes())
        self._quiet_after_s = sim.scenario.last_push_end_s() if pushed else 0.0

    def __call__(self, root_context) -> EventStatus:
        s = self.sim
        t = root_context.get_time()
        if t < self._next_check_s:
            return EventStatus.Succeeded()
        # The next check one plant step later (skipping the controller's update between;
        # the 0.75 keeps rounding of the step times from skipping a plant step).
        self._next_check_s = t + 0.75 * self._check_period_s
        plant_context = s.plant.GetMyContextFromRoot(root_context)
        z = self._trunk.EvalPoseInWorld(plant_context).translation()[2]
        reason = ""
        if z < FALL_TRUNK_HEIGHT_M:
            reason = f"the hips are {z:.2f} m high (< {FALL_TRUNK_HEIGHT_M} m)"
        elif s.ground_reaction.TouchesOtherBodies(
                s.plant.get_contact_results_output_port().Eval(plant_context)):
            reason = "a body other than the feet touches the ground"
        if reason:
            self.fall_time_s, self.reason = t, reason
            return EventStatus.ReachedTermination(self.sim.diagram, f"fell: {reason}")
        if self._stop_at_rest_s is not None and t > self._quiet_after_s:
            # The estimator's CoM velocity and trunk pitch rate (its com_state[1] and
            # trunk_state[1], by the same plant queries), without its other outputs.
            com_speed = s.plant.CalcCenterOfMassTranslationalVelocityInWorld(
                plant_context, [self._instance])[0]
            trunk_rate = self._trunk.EvalSpatialVelocityInWorld(
                plant_context).rotational()[1]
            if abs(com_speed) < s.scenario.rest_speed_mps \
                    and abs(trunk_rate) < REST_TRUNK_RATE_RADPS:
                self._rest_since = t if self._rest_since is None else self._rest_since
                if t - self._rest_since >= self._stop_at_rest_s:
                    return EventStatus.ReachedTermination(self.sim.diagram, "at rest")
            else:
                self._rest_since = None
        return EventStatus.Succeeded()


def InitialVelocities(plant: MultibodyPlant, positions: np.ndarray,
                      com_velocity_mps: float) -> np.ndarray:
    """Velocities that turn the body above the ankles rigidly about the ankles' axis so
    that the CoM moves forward at `com_velocity_mps` (m/s), the feet at rest.

    The trunk and the legs turn at one rate omega about the ankle point A: the trunk
    frame's origin moves at omega x (p_WTo - p_WA), the hips and knees keep still and
    the ankles turn at -omega, so the feet do not move. omega is scaled to give the CoM
    velocity (the CoM velocity is linear in omega).
    """
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, positions)
    if com_velocity_mps == 0.0:
        return np.zeros(plant.num_velocities())
    base = plant.GetJointByName(HumanoidNames.BASE)
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK)
    p_WA = plant.GetJointByName(HumanoidNames.ANKLES[0]).frame_on_child() \
        .CalcPoseInWorld(context).translation()
    r = trunk.EvalPoseInWorld(context).translation() - p_WA
    v = np.zeros(plant.num_velocities())
    # omega about +y: v = omega (r_z, 0, -r_x); the planar base's (x, y, qz) are the
    # trunk's (x, z, -theta) (see balance_mpc.models.humanoid).
    v[base.velocity_start():base.velocity_start() + 3] = [r[2], -r[0], -1.0]
    for name in HumanoidNames.ANKLES:
        v[plant.GetJointByName(name).velocity_start()] = 1.0
    plant.SetVelocities(context, v)
    instance = trunk.model_instance()
    vc = plant.CalcCenterOfMassTranslationalVelocityInWorld(context, [instance])[0]
    return v * (com_velocity_mps / vc)


def simulate_whole_body(scenario: Scenario, *,
                        progress: Optional[Callable[[float, float], None]] = None,
                        meshcat=None, stop_at_rest_s: Optional[float] = None,
                        controller_parameters: Optional[
                            WholeBodyControllerParameters] = None,
                        log_period_s: float = LOG_PERIOD_S,
                        planner_body: Optional[BodyParameters] = None,
                        plant_time_step_s: float = WHOLE_BODY_TIME_STEP_S,
                        controller_period_s: Optional[float] = None
                        ) -> WholeBodyResult:
    """Runs the whole-body simulation of `scenario` to its end, a fall, or rest.

    Args:
        scenario: the scenario.
        progress: called as progress(t, duration) about every 0.1 s of simulated time.
        meshcat: a Meshcat to draw in (and record an animation to); None for none.
        stop_at_rest_s: end once the CoM has been slower than the scenario's rest speed
            (and the trunk than REST_TRUNK_RATE_RADPS) for this long after the push (s);
            None runs to scenario.duration_s.
        controller_parameters: the controller's gains and weights; None for defaults.
        log_period_s: the loggers' period (s).
        planner_body: the body the planner plans for; None means
            PlannerBody(scenario.body).
        plant_time_step_s: the plant's time step (s) (see MakePushRecoverySimulation).
        controller_period_s: the controller's period (s), a whole number of plant
            steps; None means one plant step (see MakePushRecoverySimulation).

    Returns:
        The WholeBodyResult. A fall ends the run early and is reported in it.
    """
    sim = MakePushRecoverySimulation(scenario, meshcat,
                                     controller_parameters=controller_parameters,
                                     log_period_s=log_period_s,
                                     planner_body=planner_body,
                                     plant_time_step_s=plant_time_step_s,
                                     controller_period_s=controller_period_s)
    simulator = Simulator(sim.diagram)
    root = simulator.get_mutable_context()
    plant_context = sim.plant.GetMyMutableContextFromRoot(root)
    sim.plant.SetPositions(plant_context, sim.initial_positions)
    sim.plant.SetVelocities(plant_context, InitialVelocities(
        sim.plant, sim.initial_positions, scenario.initial_com_velocity_mps))
    ApplyPlantPerturbation(sim, root)
    monitor = _FallMonitor(sim, stop_at_rest_s)
    simulator.set_monitor(monitor)
    if sim.visualizer is not None:
        sim.visualizer.StartRecording()
    wall = advance_with_progress(simulator, scenario.duration_s, progress)
    if sim.visualizer is not None:
        sim.visualizer.StopRecording()
        sim.visualizer.PublishRecording()
    return WholeBodyResultFromLogs(sim, monitor.fall_time_s, monitor.reason,
                                    simulator.get_context(), wall)
