"""`WholeBodyResult`: what a whole-body push-recovery run produced, read off the logs of
its Diagram (`whole_body.MakePushRecoverySimulation`)."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Dict, List, Optional

import numpy as np
from pydrake.systems.framework import Context

from balance_mpc.diagrams.outcome import (StepRecord, judge_outcome, rms, sole_heights,
                                         steps_from_contacts)
from balance_mpc.models.humanoid import HumanoidNames
from balance_mpc.systems.whole_body.ground_reaction import (GR_COP, GR_FX, GR_FZ, GR_LEFT_N,
                                                            GR_RIGHT_N)

if TYPE_CHECKING:
    from balance_mpc.diagrams.whole_body import WholeBodySimulation


@dataclass
class WholeBodyResult:
    """What a whole-body run produced (the fields of ReducedResult where they apply).

    Logs are sampled every LOG_PERIOD_S; the plan's references are what the planner
    put out at the same times.

    Attributes:
        times_s: log times (s).
        com: (k, 3) measured CoM [x, xdot, xddot] (xddot from the contact forces).
        com_height: (k,) measured CoM height (m).
        trunk: (k, 3) measured trunk [theta, thetadot, 0].
        cop: (k,) CoP x from the contact forces on the feet (m), NaN in the air.
        hip_torque: (k,) torque of both hips on the trunk about +y (N m).
        feet: (k, 8) measured feet [x, xdot, 0, in_contact] (contact from forces).
        ground_force: (k,) horizontal ground force on the humanoid (N).
        push_force: (k,) horizontal push (N).
        steps: the steps taken: the measured swings (contact from the feet's normal
            forces, with hysteresis) during which the plan had that foot in the air.
        recovered: whether the body came to rest without falling.
        fall_time_s: when it fell (s), or None.
        rest_time_s: from when on the CoM speed stayed below the rest speed (s), or None.
        planner_ticks: per-tick records of the planner.
        wall_time_s: wall time of the simulation (s).
        verdict: one line, "recovered ..." or "fell at t = ... s ...".
        fall_reason: why the body counts as fallen ("" if it did not).
        com_plan, trunk_plan: (k, 3) the plan's CoM and trunk references.
        cop_plan: (k,) the plan's CoP (m).
        hip_torque_plan: (k,) the plan's hip torque j thetaddot (N m).
        feet_plan: (k, 8) the swing-foot interpolator's feet.
        ground_normal_force: (k,) vertical ground force on the humanoid (N).
        foot_normal_forces: (k, 2) vertical ground force on the left, the right foot (N).
        actuation: (k, nu) joint torques (N m).
        cop_rms_error_m: RMS of cop - cop_plan where the feet carry the body (m).
        com_rms_error_m: RMS of the CoM x minus the plan's (m).
        trunk_rms_error_rad: RMS of the trunk pitch minus the plan's (rad).
        qp_solve_time_s: mean wall time of the controller's QP solve (s).
        controller_tick_time_s: mean wall time of a controller tick (s).
        qp_failures: controller ticks whose QP failed.
        real_time_factor: simulated time / wall time.
        state: (k, nq + nv) the plant's state [q; v].
        sole_heights: (k, 2) height of the lower of the heel and toe of each sole (m).
        unplanned_lifts: measured swings of a foot the plan had on the ground all the
            while (a stance foot thrown off the ground), not counted in `steps`.
        plant_time_step_s: the plant's time step (s).
        controller_period_s: the controller's period (s).
        controller_ticks: how many times the controller solved its QP.
        qp_solvers: how many of those ticks each solver answered ("daqp",
            "clarabel", "failed").
    """

    times_s: np.ndarray
    com: np.ndarray
    com_height: np.ndarray
    trunk: np.ndarray
    cop: np.ndarray
    hip_torque: np.ndarray
    feet: np.ndarray
    ground_force: np.ndarray
    push_force: np.ndarray
    steps: List[StepRecord]
    recovered: bool
    fall_time_s: Optional[float]
    rest_time_s: Optional[float]
    planner_ticks: list
    wall_time_s: float
    verdict: str
    fall_reason: str
    com_plan: np.ndarray
    trunk_plan: np.ndarray
    cop_plan: np.ndarray
    hip_torque_plan: np.ndarray
    feet_plan: np.ndarray
    ground_normal_force: np.ndarray
    foot_normal_forces: np.ndarray
    actuation: np.ndarray
    cop_rms_error_m: float
    com_rms_error_m: float
    trunk_rms_error_rad: float
    qp_solve_time_s: float
    controller_tick_time_s: float
    qp_failures: int
    real_time_factor: float
    state: np.ndarray
    sole_heights: np.ndarray
    unplanned_lifts: List[StepRecord]
    plant_time_step_s: float = math.nan
    controller_period_s: float = math.nan
    controller_ticks: int = 0
    qp_solvers: Dict[str, int] = field(default_factory=dict)


def WholeBodyResultFromLogs(sim: WholeBodySimulation, fall_time_s: Optional[float],
                            fall_reason: str, root: Context,
                            wall: float) -> WholeBodyResult:
    """The WholeBodyResult of a run of `sim` read off its loggers and records in the
    Diagram's context `root`.

    Args:
        sim: the simulation that ran.
        fall_time_s, fall_reason: when and why it fell (the fall monitor's), or None
            and "".
        root: the Diagram's context at the run's end.
        wall: the run's wall time (s).
    """
    scenario, b = sim.scenario, sim.scenario.body
    logs = {k: v.FindLog(root) for k, v in sim.loggers.items()}
    times = logs["com"].sample_times()
    com = logs["com"].data().T
    trunk = logs["trunk"].data().T
    feet = logs["feet"].data().T
    ground = logs["ground_reaction"].data().T
    u = logs["actuation"].data().T
    hips = [sim.plant.GetJointActuatorByName(n).index() for n in HumanoidNames.HIPS]
    # A hip's actuator turns the thigh relative to the trunk: the trunk gets -u.
    hip_torque = -(u[:, int(hips[0])] + u[:, int(hips[1])])
    com_plan = logs["com_plan"].data().T
    trunk_plan = logs["trunk_plan"].data().T
    cop_plan = logs["cop_plan"].data()[0]
    cop = ground[:, GR_COP]
    state = logs["state"].data().T
    heights = sole_heights(sim.plant, state)
    feet_plan = logs["feet_plan"].data().T
    steps, unplanned = steps_from_contacts(
        times, ground[:, [GR_LEFT_N, GR_RIGHT_N]], feet[:, [0, 4]], heights,
        feet_plan[:, [3, 7]] > 0.5)
    recovered, rest_time, verdict = judge_outcome(
        times, com, trunk, feet, steps, b, scenario.rest_speed_mps, fall_time_s,
        fall_reason)
    supported = ground[:, GR_FZ] > 0.1 * b.mass_kg * b.gravity_mps2
    ticks = sim.controller.FindTicks(root)
    sim_time = float(root.get_time())
    return WholeBodyResult(
        times_s=times, com=com, com_height=logs["com_height"].data()[0], trunk=trunk,
        cop=cop, hip_torque=hip_torque, feet=feet, ground_force=ground[:, GR_FX],
        push_force=logs["push_force"].data()[0], steps=steps, recovered=recovered,
        fall_time_s=fall_time_s, rest_time_s=rest_time,
        planner_ticks=list(sim.plan_logger.FindRecords(root)), wall_time_s=wall, verdict=verdict,
        fall_reason=fall_reason, com_plan=com_plan, trunk_plan=trunk_plan,
        cop_plan=cop_plan, hip_torque_plan=logs["hip_torque_plan"].data()[0],
        feet_plan=feet_plan, ground_normal_force=ground[:, GR_FZ],
        foot_normal_forces=ground[:, [GR_LEFT_N, GR_RIGHT_N]],
        actuation=u, cop_rms_error_m=rms(np.where(supported, cop - cop_plan, np.nan)),
        com_rms_error_m=rms(com[:, 0] - com_plan[:, 0]),
        trunk_rms_error_rad=rms(trunk[:, 0] - trunk_plan[:, 0]),
        qp_solve_time_s=float(np.mean([k.solve_time_s for k in ticks])) if ticks
        else math.nan,
        controller_tick_time_s=float(np.mean([k.total_time_s for k in ticks])) if ticks
        else math.nan,
        qp_failures=sum(k.solver == "failed" for k in ticks),
        real_time_factor=sim_time / wall if wall > 0 else math.inf,
        state=state, sole_heights=heights, unplanned_lifts=unplanned,
        plant_time_step_s=float(sim.plant.time_step()),
        controller_period_s=float(
            sim.controller.GetUniquePeriodicDiscreteUpdateAttribute().period_sec()),
        controller_ticks=len(ticks),
        qp_solvers=dict(sorted(Counter(k.solver for k in ticks).items())))
