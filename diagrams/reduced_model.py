"""The paper's own simulation: planner + swing feet + LIP/flywheel + push, in a Diagram.

    PushSource --force--> LipFlywheelPlant <--cop_reference, trunk_torque_reference--+
                               |  com_state, trunk_state                             |
                               v                                                     |
    SwingFootInterpolator --feet_state--> BalanceMpcPlanner -------------------------+
            ^                                     | plan
            +-------------------------------------+

The CoP and hip torque the plan asks for are applied to the reduced model as they are:
the paper's simulation. (The whole-body humanoid has to realise them with its joints.)
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, EventStatus
from pydrake.systems.primitives import Adder, LogVectorOutput, VectorLogSink

from balance_mpc.diagrams.builders import AddBalancePlanner
from balance_mpc.diagrams.outcome import StepRecord, judge_outcome, steps_from_feet_log
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.models.errors import finite_number, require
from balance_mpc.systems.balance_mpc_planner import BalanceMpcPlanner
from balance_mpc.systems.lip_flywheel_plant import LipFlywheelPlant
from balance_mpc.systems.plan import STATUS_OK, STATUS_UNRECOVERABLE
from balance_mpc.systems.plan_logger import PlanLogger
from balance_mpc.systems.push_source import PushSource
from balance_mpc.systems.swing_foot_interpolator import SwingFootInterpolator

LOG_PERIOD_S = 0.005

MIN_STEP_S = 1e-12
"""The integrator's shortest step (s). A push's force switches on and off within
PushSource's time round-off (1e-9 s) of the window's edges, inside an integration
step; the error control would shrink the steps there past Drake's floor (1e-14 s) and
throw, for pushes of 1e5 m g and more (3e4 m g did not). A step of 1e-12 s through
the edge errs by at most the push over m, times 1e-12 s, in the CoM velocity."""


@dataclass
class ReducedSimulation:
    """What MakeReducedModelSimulation returns: the Diagram and handles to its parts."""

    diagram: Diagram
    plant: LipFlywheelPlant
    planner: BalanceMpcPlanner
    feet: SwingFootInterpolator
    push: PushSource
    plan_logger: PlanLogger
    loggers: Dict[str, VectorLogSink]
    scenario: Scenario


def MakeReducedModelSimulation(scenario: Scenario, meshcat=None, *,
                               log_period_s: float = LOG_PERIOD_S) -> ReducedSimulation:
    """Builds the reduced-model push-recovery Diagram for `scenario`.

    Args:
        scenario: the scenario (its model field is ignored: this is the reduced model).
        meshcat: unused (the reduced model has no geometry); accepted for symmetry with
            the whole-body builder.
        log_period_s: the loggers' period (s), > 0.

    Returns:
        The Diagram and handles; the initial state is set by `simulate_reduced`.

    Raises:
        ParameterError: log_period_s is not a finite number > 0.
    """
    require(finite_number(log_period_s) and log_period_s > 0, "log_period_s",
            log_period_s, "a finite number > 0 (s)")
    b = scenario.body
    builder = DiagramBuilder()
    x0 = b.standing_com_from_ankle_m
    plant = builder.AddNamedSystem("lip_flywheel", LipFlywheelPlant(
        b, [x0, scenario.initial_com_velocity_mps, 0.0, 0.0]))
    stack = AddBalancePlanner(builder, body=b, weights=scenario.weights, mpc=scenario.mpc,
                              initial_com_m=x0)
    planner, feet = stack.planner, stack.swing_feet
    push = builder.AddNamedSystem("push", PushSource(scenario.push, b.mass_kg))
    push_force = push.get_force_output_port()
    if scenario.extra_pushes:  # the forces of all pushes, summed
        total = builder.AddNamedSystem("push_sum", Adder(1 + len(scenario.extra_pushes), 3))
        builder.Connect(push_force, total.get_input_port(0))
        for k, extra in enumerate(scenario.extra_pushes, 1):
            source = builder.AddNamedSystem(f"push_{k}", PushSource(extra, b.mass_kg))
            builder.Connect(source.get_force_output_port(), total.get_input_port(k))
        push_force = total.get_output_port()
    builder.Connect(push_force, plant.get_push_force_input_port())
    builder.Connect(stack.cop_reference_output, plant.get_cop_input_port())
    builder.Connect(stack.trunk_torque_reference_output, plant.get_trunk_torque_input_port())
    builder.Connect(plant.get_com_state_output_port(), stack.com_state_input)
    builder.Connect(plant.get_trunk_state_output_port(), stack.trunk_state_input)
    ports = {
        "com": plant.get_com_state_output_port(),
        "trunk": plant.get_trunk_state_output_port(),
        "cop": planner.get_cop_reference_output_port(),
        "com_reference": planner.get_com_reference_output_port(),
        "hip_torque": planner.get_trunk_torque_reference_output_port(),
        "feet": feet.get_feet_state_output_port(),
        "ground_force": plant.get_ground_force_output_port(),
        "push_force": push_force,
    }
    loggers = {name: LogVectorOutput(port, builder, log_period_s)
               for name, port in ports.items()}
    for name, logger in loggers.items():
        logger.set_name(f"log_{name}")
    diagram = builder.Build()
    diagram.set_name("reduced_push_recovery")
    return ReducedSimulation(diagram, plant, planner, feet, push, stack.plan_logger, loggers,
                             scenario)


@dataclass
class ReducedResult:
    """What a reduced-model run produced.

    Attributes:
        times_s: log times (s).
        com: (k, 3) CoM [x, xdot, xddot].
        trunk: (k, 3) trunk [theta, thetadot, thetaddot].
        cop: (k,) CoP x applied (m).
        hip_torque: (k,) hip torque applied (N m).
        feet: (k, 8) feet [x, xdot, xddot, contact] left then right.
        ground_force: (k,) horizontal ground force (N).
        push_force: (k,) horizontal push (N).
        com_reference: (k, 3) the plan's CoM [x, xdot, xddot] at the log times.
        steps: the steps taken, from the feet log.
        recovered: whether the body came to rest without falling.
        fall_time_s: when it fell (s), or None.
        rest_time_s: from when on the CoM speed stayed below the rest speed (s), or None.
        planner_ticks: per-tick (time, status, solve time, cost) of the planner.
        wall_time_s: wall time of the simulation (s).
        verdict: one line, "recovered ..." or "fell at t = ... s ...".
    """

    times_s: np.ndarray
    com: np.ndarray
    trunk: np.ndarray
    cop: np.ndarray
    hip_torque: np.ndarray
    feet: np.ndarray
    ground_force: np.ndarray
    push_force: np.ndarray
    com_reference: np.ndarray
    steps: List[StepRecord]
    recovered: bool
    fall_time_s: Optional[float]
    rest_time_s: Optional[float]
    planner_ticks: list
    wall_time_s: float
    verdict: str = ""

    def ankle_torque(self, mass_kg: float, gravity_mps2: float) -> np.ndarray:
        """Ankle torque of the stance foot, m g (z - ankle x) (N m) (single-foot view).

        With both feet on the ground it is the total over both ankles, taken about the
        mean ankle position.
        """
        on = self.feet[:, [3, 7]] > 0.5
        xs = self.feet[:, [0, 4]]
        ankle = np.where(on.all(axis=1), xs.mean(axis=1),
                         np.where(on[:, 0], xs[:, 0], xs[:, 1]))
        return mass_kg * gravity_mps2 * (self.cop - ankle)


class _FallMonitor:
    """Ends a simulation when the reduced body has fallen.

    Fallen: the CoM is farther than l_max from every foot on the ground (no leg can
    reach it), the trunk is past its limits by more than 0.1 rad, or the planner has
    found no feasible schedule for 0.25 s.
    """

    def __init__(self, sim: ReducedSimulation):
        self.sim = sim
        self.fall_time_s: Optional[float] = None
        self.reason = ""
        self._unrecoverable_since: Optional[float] = None

    def __call__(self, root_context) -> EventStatus:
        s = self.sim
        b = s.scenario.body
        t = root_context.get_time()
        com = s.plant.get_com_state_output_port().Eval(
            s.plant.GetMyContextFromRoot(root_context))
        trunk = s.plant.get_trunk_state_output_port().Eval(
            s.plant.GetMyContextFromRoot(root_context))
        feet = s.feet.get_feet_state_output_port().Eval(
            s.feet.GetMyContextFromRoot(root_context))
        plan = s.planner.GetPlan(s.planner.GetMyContextFromRoot(root_context))
        grounded = [feet[4 * f] for f in (0, 1) if feet[4 * f + 3] > 0.5] or \
            [feet[0], feet[4]]
        reason = ""
        if min(abs(com[0] - x) for x in grounded) > b.leg_reach_max_m:
            reason = "the CoM left the reach of the legs"
        elif not (b.theta_min_rad - 0.1 <= trunk[0] <= b.theta_max_rad + 0.1):
            reason = "the trunk went past its limits"
        if plan.status == STATUS_UNRECOVERABLE or (plan.status != STATUS_OK and
                                                   plan.end_time_s <= t):
            self._unrecoverable_since = self._unrecoverable_since or t
            if t - self._unrecoverable_since >= 0.25:
                reason = reason or "no plan can keep the body up"
        elif plan.status == STATUS_OK:
            self._unrecoverable_since = None
        if reason:
            self.fall_time_s, self.reason = t, reason
            return EventStatus.ReachedTermination(self.sim.diagram, f"fell: {reason}")
        return EventStatus.Succeeded()


def advance_with_progress(simulator: Simulator, duration_s: float,
                          progress: Optional[Callable[[float, float], None]]) -> float:
    """Initialises and advances `simulator` to `duration_s` in 0.1 s pieces, calling
    progress(t, duration) after each, and stopping early at a termination (a fall).

    Returns:
        The wall time it took (s).
    """
    start = time.perf_counter()
    simulator.Initialize()
    t = 0.0
    while t < duration_s - 1e-12:
        t = min(duration_s, t + 0.1)
        status = simulator.AdvanceTo(t)
        if progress is not None:
            progress(simulator.get_context().get_time(), duration_s)
        if status.reason() == status.ReturnReason.kReachedTerminationCondition:
            break
    return time.perf_counter() - start


def simulate_reduced(scenario: Scenario, *,
                     progress: Optional[Callable[[float, float], None]] = None,
                     simulation: Optional[ReducedSimulation] = None,
                     log_period_s: float = LOG_PERIOD_S) -> ReducedResult:
    """Runs the reduced-model simulation of `scenario` to its end or to a fall.

    Args:
        scenario: the scenario.
        progress: called as progress(t, duration) about every 0.1 s of simulated time.
        simulation: a ReducedSimulation to run again instead of building one: made by
            MakeReducedModelSimulation for a scenario that differs from `scenario` at
            most in its name and initial_com_velocity_mps. Each run has a new Context,
            so its logs are its own. A sweep over velocities then keeps one Diagram in
            memory instead of one per run (a Diagram of Python systems is never freed).
        log_period_s: the period of the result's samples (s), > 0, for the Diagram
            built here (a given `simulation` keeps its loggers' period).

    Returns:
        The ReducedResult.

    Raises:
        ParameterError: when `simulation` was made for another scenario.
    """
    if simulation is None:
        sim = MakeReducedModelSimulation(scenario, log_period_s=log_period_s)
    else:
        sim = simulation
        require(isinstance(sim, ReducedSimulation) and dataclasses.replace(
            sim.scenario, name=scenario.name,
            initial_com_velocity_mps=scenario.initial_com_velocity_mps) == scenario,
            "simulation", simulation, "a ReducedSimulation made for this scenario, up "
            "to its name and initial_com_velocity_mps")
    simulator = Simulator(sim.diagram)
    plant_context = sim.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    sim.plant.SetState(plant_context, [scenario.body.standing_com_from_ankle_m,
                                       scenario.initial_com_velocity_mps, 0.0, 0.0])
    integrator = simulator.get_mutable_integrator()
    integrator.set_target_accuracy(1e-9)
    integrator.set_maximum_step_size(LOG_PERIOD_S)
    integrator.set_requested_minimum_step_size(MIN_STEP_S)
    integrator.set_throw_on_minimum_step_size_violation(False)
    monitor = _FallMonitor(sim)
    simulator.set_monitor(monitor)
    wall = advance_with_progress(simulator, scenario.duration_s, progress)
    root = simulator.get_context()
    logs = {k: v.FindLog(root) for k, v in sim.loggers.items()}
    times = logs["com"].sample_times()
    com = logs["com"].data().T
    trunk = logs["trunk"].data().T
    feet = logs["feet"].data().T
    steps = steps_from_feet_log(times, feet)
    b = scenario.body
    recovered, rest_time, verdict = judge_outcome(
        times, com, trunk, feet, steps, b, scenario.rest_speed_mps, monitor.fall_time_s,
        monitor.reason)
    return ReducedResult(
        times_s=times, com=com, trunk=trunk, cop=logs["cop"].data()[0],
        hip_torque=logs["hip_torque"].data()[0], feet=feet,
        ground_force=logs["ground_force"].data()[0],
        push_force=logs["push_force"].data()[0],
        com_reference=logs["com_reference"].data().T, steps=steps, recovered=recovered,
        fall_time_s=monitor.fall_time_s, rest_time_s=rest_time,
        planner_ticks=list(sim.plan_logger.FindRecords(root)), wall_time_s=wall, verdict=verdict)
