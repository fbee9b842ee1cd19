"""The whole-body controller's gains, weights and limits, and its per-tick record."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Optional

import numpy as np

from balance_mpc.models.errors import finite_number as _finite
from balance_mpc.models.errors import require


@dataclass
class WholeBodyControllerParameters:
    """Gains (1/s^2 for kp, 1/s for kd), weights (dimensionless) and limits of the QP.

    Each task's residual is an acceleration (m/s^2 or rad/s^2), except the CoP task's, a
    distance (m): sum_i (x_i - z_plan) f_z,i / (m g); forces and limit reactions are
    penalised in units of m g (N) and m g x 1 m (N m). A weight multiplies the square of
    its residual.

    Attributes:
        com_kp, com_kd: PD of the CoM x on the plan.
        com_height_kp, com_height_kd: PD of the CoM height on h.
        trunk_kp, trunk_kd: PD of the trunk pitch on the plan.
        swing_kp, swing_kd: PD of a swing ankle's x on the interpolator's.
        swing_height_kp, swing_height_kd: PD of a swing ankle's height.
        foot_pitch_kp, foot_pitch_kd: PD keeping a swing foot flat.
        support_kd: damping of a support foot's velocity (its acceleration target is
            -support_kd v).
        posture_kp, posture_kd: PD of the joints on the reference posture.
        trunk_limit_deceleration_radps2: a_b, the braking deceleration of the trunk
            pitch barrier (rad/s^2).
        trunk_limit_time_constant_s: tau, how quickly the barrier brings the pitch rate
            back onto its braking curve (s).
        trunk_limit_margin_rad: the barrier's bounds are this far inside the limits
            (rad).
        support_weight: support foot acceleration task.
        com_weight: CoM acceleration task.
        cop_weight: CoP task.
        trunk_weight: trunk angular acceleration task.
        swing_weight: swing foot acceleration task. 50 (five times the CoM's) is
            measured, not derived: with 10 the CoM task wins over the swing foot's
            height while the stance hip saturates and long steps drag the sole
            (0.4-2.0 cm of the interpolator's 5 cm); judged on the whole-body grid
            map (benchmarks/README.md), where 100 slid the Fig 4 run's loaded feet
            more (1.0-1.5 cm).
        posture_weight: joint acceleration towards the posture.
        trunk_limit_weight: slack of the trunk pitch barrier (rad/s^2).
        force_weight: ground forces.
        limit_weight: joint-limit reactions.
        acceleration_weight: all accelerations (regularisation).
        friction_coefficient: mu of the friction cones, a margin below the ground's
            1.0 (the QP's model of the contact is rigid, the plant's compliant). 0.45
            (was 0.6) is measured, not derived: on the pushes of WholeBodyScenario's
            sweep it slid the supports less than 0.6 did; 0.35-0.4 lost a recovery.
        joint_limit_margin_rad: a joint this close to a limit is kept from crossing it
            (rad).
        joint_limit_horizon_s: ... within this time (s).
        support_height_m: a foot the interpolator puts on the ground supports (carries
            force) only when its lower sole point is less than this high (m).
        com_height_trunk_drop: the CoM height target is h - c m_T d_T / m
            (1 - cos theta), c this number (dimensionless): with c = 1 the CoM drops
            as much as the trunk's own bend (mass m_T, its CoM d_T = 0.317 m above
            the hips) lowers it, so the legs keep their height; with c = 0 it stays
            at h and the legs must stretch as the trunk bends (3.8 cm at 0.6 rad),
            which in the Fig 4 grouping step drove the stance knee onto its straight
            limit at 2.5 rad/s and jerked that foot off its heel (a 2 cm slide).
        support_joint_braking_radps2: a_b, the deceleration by which a support leg's
            joint must be able to stop before its limit (rad/s^2); 0 turns the braking
            off. 200 is measured, not derived (with the 1 ms plant of before
            WHOLE_BODY_TIME_STEP_S): on the 95 pushes of the whole-body
            robustness sweep (1.3-1.6 m g, forward and backward; see the README) it
            raised the pushes that meet every Fig 4 criterion from 46 to 58 with the
            converged search and kept them at 58 with the real-time iteration, by
            fewer slips (75 -> 86 and 78 -> 88 pushes without one), for a few more
            feet left 1-2 cm apart (69 -> 63 and 72 -> 63 grouped); 100 recovered
            more pushes (91 and 92 of 95, against 87 and 88) but met every criterion
            on fewer (52, 49). On the Fig 4 push the support knees come to their
            limit at 2.2-3.2 rad/s (6.6-19 rad/s without), with either search; with
            the 2 ms plant at 2.2-2.7 rad/s (9.4 without).
        support_joint_braking_weight: the braking task's weight.
    """

    com_kp: float = 100.0
    com_kd: float = 20.0
    com_height_kp: float = 100.0
    com_height_kd: float = 20.0
    trunk_kp: float = 100.0
    trunk_kd: float = 20.0
    swing_kp: float = 900.0
    swing_kd: float = 60.0
    swing_height_kp: float = 2500.0
    swing_height_kd: float = 100.0
    foot_pitch_kp: float = 900.0
    foot_pitch_kd: float = 60.0
    support_kd: float = 20.0
    posture_kp: float = 25.0
    posture_kd: float = 10.0
    trunk_limit_deceleration_radps2: float = 15.0
    trunk_limit_time_constant_s: float = 0.05
    trunk_limit_margin_rad: float = 0.02
    support_weight: float = 1000.0
    com_weight: float = 10.0
    cop_weight: float = 1000.0
    trunk_weight: float = 1.0
    swing_weight: float = 50.0
    posture_weight: float = 1e-3
    trunk_limit_weight: float = 100.0
    force_weight: float = 1e-3
    limit_weight: float = 1.0
    acceleration_weight: float = 1e-6
    friction_coefficient: float = 0.45
    joint_limit_margin_rad: float = 0.05
    joint_limit_horizon_s: float = 0.02
    support_height_m: float = 0.01
    com_height_trunk_drop: float = 1.0
    support_joint_braking_radps2: float = 200.0
    support_joint_braking_weight: float = 1000.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            require(_finite(v) and v >= 0, f"WholeBodyControllerParameters.{f.name}", v,
                    "a finite number >= 0")
        for name in ("friction_coefficient", "joint_limit_horizon_s", "support_height_m",
                     "support_weight", "com_weight", "trunk_limit_deceleration_radps2",
                     "trunk_limit_time_constant_s"):
            v = getattr(self, name)
            require(v > 0, f"WholeBodyControllerParameters.{name}", v, "a number > 0")


@dataclass
class QpTick:
    """What one controller tick did.

    Attributes:
        time_s: the tick's time (s).
        solve_time_s: wall time of the QP solve(s) (s).
        total_time_s: wall time of the whole tick, dynamics and QP (s).
        solver: "daqp", "clarabel" (daqp failed; see QpWorkspace), or "failed"
            (both failed: the last torques were kept).
        status: the solver's status text.
        supports: (left, right) whether each foot was a support.
        cop_m: the CoP x of the QP's ground forces (m), NaN without support.
        saturated: whether a torque was at its limit.
        trunk_acceleration_radps2: the trunk pitch acceleration of the QP's solution
            (rad/s^2), NaN when it failed.
        braked: the names of the joints that the braking task braked (see
            support_joint_braking_radps2).
        joint_accelerations_radps2: the actuated joints' accelerations of the QP's
            solution, in actuator order (rad/s^2), NaN when it failed.
    """

    time_s: float
    solve_time_s: float
    total_time_s: float
    solver: str
    status: str
    supports: tuple
    cop_m: float
    saturated: bool
    trunk_acceleration_radps2: float = math.nan
    braked: tuple = ()
    joint_accelerations_radps2: Optional[np.ndarray] = None

