"""`WholeBodyControllerCore`: the plan realised by the humanoid's joint torques.

The plain-Python core of `WholeBodyController` (whole_body.controller_system), which
calls it once per control period; the QP's solve is in whole_body.controller_qp.

Every control period (1 ms by default; the push-recovery Diagram runs it once per step
of its 2 ms plant, whole_body.WHOLE_BODY_TIME_STEP_S) one quadratic program
(task-space inverse dynamics) is solved from the plant's measured state. Its decision
variables are

- the generalized accelerations vdot (nv),
- the ground forces f at the heel and the toe of each sole (x and z each; the inner
  and outer contact spheres of a sole corner share one point in the sagittal plane),
- the reactions r of the joint limits (one per joint),

and it holds the plant's dynamics exactly,

    M(q) vdot + C(q, v) v - tau_g(q) = B u + J_c(q)^T f + S^T r,

split into the rows of the unactuated base (equality constraints: what the ground must
provide for vdot) and the actuated rows, which give the torques u. u is therefore not a
variable; its limits |u| <= effort limit are linear inequalities in (vdot, f, r). Hard
constraints, besides the dynamics and the torque limits:

- a point of a foot that is not a support carries no force; a support point's force
  lies in its friction cone |f_x| <= mu f_z, f_z >= 0 (exact in the sagittal plane), so
  the CoP can only be where the support polygon allows it;
- a joint within `joint_limit_margin_rad` of a limit may not accelerate past it
  within `joint_limit_horizon_s`, and only such a joint's limit may push back (r >= 0
  towards the inside), as the plant's own joint-limit constraint does. (A straight knee
  stands on its limit.)

Any torque within the limits with no ground force satisfies all of these, so the QP is
always feasible. The trunk pitch limits of the paper's (13), theta_min <= theta <=
theta_max, are a barrier on the trunk's pitch acceleration: with d the distance to the
bound ahead (less a margin) and a_b a braking deceleration the hips can give, the pitch
rate may not exceed the braking curve sqrt(2 a_b d), which stops the trunk at the bound,

    thetaddot <= (sqrt(2 a_b d) - thetadot) / tau

(and symmetrically towards theta_min), tau a time constant. It binds only when the
trunk approaches a bound too fast to stop with a_b; far from the bounds it is loose. It has a slack s (penalised by
`trunk_limit_weight`, much more than any task but the feet's): the torque limits may
not allow the braking, and the QP must stay feasible. The plan itself respects (13)
but the whole body lags it, and the hips must also hold the trunk's weight, which the
planner's flywheel does not have. Everything else is a weighted least-squares task on accelerations,
each a feed-forward from the plan plus a PD on the plan's position and velocity:

- a support foot does not accelerate (its velocity is damped). This weight is by far
  the largest: the feet stay flat unless the torque limits cannot hold them;
- CoM x: the plan's xddot + kp (x_plan - x) + kd (xdot_plan - xdot); CoM z: a PD that
  keeps the height h (constant, as the paper's LIP assumes), less the drop of the
  whole-body CoM that the trunk's bend alone causes (`com_height_trunk_drop`), so
  that bending the trunk does not stretch the legs;
- CoP: sum_i (x_i - z_plan) f_z,i = 0, the ankle torque the plan asks for, (8);
- trunk pitch: the plan's thetaddot + PD. Together with the CoM and CoP tasks this
  realises the hip torque j thetaddot of the plan (the flywheel of (1));
- a swing foot follows the swing-foot interpolator's x, xdot, xddot plus PD, a PD on
  the interpolator's ankle height, and a PD that keeps it flat;
- posture: a weak PD of the joints towards a reference posture (the IK's desired state
  when connected, else the nominal standing posture), which only resolves redundancy;
- braking of a support leg's joint: one moving towards a limit faster than it could
  stop there decelerating at a_b (`support_joint_braking_radps2`), i.e. with
  qdot^2 > 2 a_b d, d its distance to the limit, is asked for the deceleration
  qdot^2 / (2 d) that stops it at the limit (weight `support_joint_braking_weight`).
  Without it, when the stance hip saturates holding the bent trunk (the Fig 4
  grouping step), the other tasks straightened the stance knee at 19-21 rad/s into
  its limit: the impact tipped the foot onto its toe, unloaded it and slid it;
- small penalties on the forces, the limit reactions and the accelerations.

The QP (a few dozen variables, dense) is solved by daqp, a dual active-set method,
cold each tick: its answer is the exact minimiser of its active set, checked against
the rows. One solver answers every tick, so the control law has no jumps from a
switch between solvers. A daqp failure is re-checked by Clarabel (an interior-point
method) on the same QP, whose answer is then taken; if it fails too, the last good
torques are kept and a log line says so.

Frames and units: W is the world frame, x forward, z up; pitches are rotations about
+y, positive forward. SI units: m, s, N, N m, rad.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, ModelInstanceIndex

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.models.errors import finite_number as _finite
from balance_mpc.models.errors import require
from balance_mpc.models.parameters import BodyParameters
from balance_mpc.systems.whole_body.biped_model import ControlledBiped
from balance_mpc.systems.whole_body.controller_parameters import (
    QpTick, WholeBodyControllerParameters)
from balance_mpc.systems.whole_body.controller_qp import QpWorkspace
from balance_mpc.systems.whole_body.controller_rows import QpRows

_log = logging.getLogger("balance_mpc.whole_body_controller")

# A joint closer than this to its limit is not braked: the joint-limit rows hold it
# there (joint_limit_margin_rad), and v^2 / (2 d) would grow without bound (rad).
_BRAKING_MIN_DISTANCE_RAD = 0.01


class WholeBodyControllerCore:
    """Joint torques that realise the balance plan, one QP a tick (see the module
    docstring): the plant's model, the QP's layout and its per-tick assembly, with no
    ports. It evaluates the plant on a context of its own (`plant_context`).

    Args:
        plant: the finalized plant holding the biped (e.g. the humanoid added by
            AddHumanoid).
        parameters: gains and weights; None means WholeBodyControllerParameters().
        nominal_positions: the plant's q whose CoM height is the target h and whose
            joints are the posture reference when no desired state is given; None
            means StandingPosition(plant) (the humanoid's; give them for another
            biped).
        model_instance: the biped's model instance; None means the one whose body is
            named `names.trunk`.
        names: the names of the biped's trunk, leg joints, feet, heels and toes; None
            means BipedNames(), the humanoid's.
        trunk_pitch_limits_rad: (theta_min, theta_max) of the trunk pitch (rad); None
            means Table I's (BodyParameters().theta_min_rad, .theta_max_rad).

    Raises:
        ParameterError: for an unfinalized plant, a name of `names` that is not in
            the plant (the error names the field), bad parameters, bad trunk limits or
            nominal positions of the wrong size.
    """

    def __init__(self, plant: MultibodyPlant, *,
                 parameters: Optional[WholeBodyControllerParameters] = None,
                 nominal_positions: Optional[ArrayLike] = None,
                 model_instance: Optional[ModelInstanceIndex] = None,
                 names: Optional[BipedNames] = None,
                 trunk_pitch_limits_rad: Optional[Tuple[float, float]] = None):
        require(isinstance(plant, MultibodyPlant) and plant.is_finalized(), "plant", plant,
                "a finalized MultibodyPlant")
        p = WholeBodyControllerParameters() if parameters is None else parameters
        require(isinstance(p, WholeBodyControllerParameters), "parameters", p,
                "a WholeBodyControllerParameters or None")
        p.__post_init__()
        if trunk_pitch_limits_rad is None:
            body = BodyParameters()
            trunk_pitch_limits_rad = (body.theta_min_rad, body.theta_max_rad)
        limits = tuple(trunk_pitch_limits_rad)
        require(len(limits) == 2 and all(_finite(float(v)) for v in limits)
                and limits[0] + 2 * p.trunk_limit_margin_rad < limits[1],
                "trunk_pitch_limits_rad", trunk_pitch_limits_rad,
                "(theta_min, theta_max), finite, more than twice "
                "trunk_limit_margin_rad apart")
        self._trunk_limits = (float(limits[0]), float(limits[1]))
        self._biped = ControlledBiped(plant, names=names, model_instance=model_instance,
                                      nominal_positions=nominal_positions)
        self._p = p
        self._build_qp()

    @property
    def plant(self) -> MultibodyPlant:
        """The plant the controller reads."""
        return self._biped.plant

    @property
    def biped(self) -> ControlledBiped:
        """What the controller read off the plant (frames, actuators, joint limits)."""
        return self._biped

    @property
    def rows(self) -> QpRows:
        """The QP's variable layout and constraint rows."""
        return self._rows

    @property
    def plant_context(self):
        """The controller's own context of the plant (its nominal model)."""
        return self._biped.context

    @property
    def names(self) -> BipedNames:
        """The names the biped's parts were found by."""
        return self._biped.names

    @property
    def num_actuators(self) -> int:
        """The number of torques (plant.num_actuators())."""
        return self._biped.nu

    @property
    def trunk_pitch_limits_rad(self) -> Tuple[float, float]:
        """(theta_min, theta_max) of the trunk pitch barrier (rad)."""
        return self._trunk_limits

    @property
    def parameters(self) -> WholeBodyControllerParameters:
        return self._p

    @property
    def effort_limits(self) -> np.ndarray:
        """The actuators' effort limits (N m), in actuator order."""
        return self._biped.effort.copy()

    @property
    def com_height_target_m(self) -> float:
        """The CoM height h the controller keeps (m): the nominal posture's."""
        return self._biped.h_target

    def com_height_target(self, trunk_pitch_rad: float) -> float:
        """The CoM height the controller keeps with the trunk at this pitch (m):
        h - com_height_trunk_drop m_T d_T / m (1 - cos theta) (see the parameters)."""
        b = self._biped
        return b.h_target - self._p.com_height_trunk_drop * b.trunk_drop_m * (
            1.0 - math.cos(trunk_pitch_rad))

    # ---- the QP -----------------------------------------------------------------------
    def _build_qp(self) -> None:
        """The QP's rows (QpRows), its workspace and the constant parts of its cost."""
        nv, nu = self._biped.nv, self._biped.nu
        self._rows = rows = QpRows(self._biped, self._p, self._trunk_limits)
        nx = rows.nx
        self._qp = QpWorkspace(nx, rows.nc)
        # Constant parts of each tick's QP.
        p = self._p
        self._diag = np.diag_indices(nx)
        self._regularisation = 2.0 * np.r_[
            np.full(nv, p.acceleration_weight), np.full(8, p.force_weight),
            np.full(nu, p.limit_weight), p.trunk_limit_weight]
        self._S = np.zeros((nu, nv))  # the actuated joints' velocities out of v
        self._S[np.arange(nu), self._biped.actuated] = 1.0
        self._saturation = self._biped.effort - 1e-6
        self._minus_effort = -self._biped.effort
        self._zero3 = np.zeros(3)
        self._xz_rows = np.array([0, 2, 3, 5])  # of two points' stacked [x, y, z] rows
        # sqrt of each task's weight, for the stacked rows (see Solve).
        self._root_weights = {name: math.sqrt(getattr(p, name)) for name in (
            "support_weight", "swing_weight", "com_weight", "trunk_weight",
            "posture_weight", "support_joint_braking_weight")}
        self._q_post_nominal = self._biped.q_nominal[self._biped.joint_q]
        self._v_post_nominal = np.zeros(nu)

    def Solve(self, time_s: float, state: np.ndarray, com_reference: np.ndarray,
              trunk_reference: np.ndarray, cop_reference: float, feet_state: np.ndarray,
              feet_pose: np.ndarray, desired_state: Optional[np.ndarray],
              last_torques: np.ndarray) -> Tuple[np.ndarray, QpTick]:
        """One control tick: the torques of the QP at these inputs, and its record.

        Args:
            time_s: the tick's time (s), for its record and log line.
            state: the plant's [q; v].
            com_reference: the plan's CoM [x, xdot, xddot] (m, m/s, m/s^2).
            trunk_reference: the plan's trunk [theta, thetadot, thetaddot] (rad, ...).
            cop_reference: the plan's CoP x (m).
            feet_state: the swing-foot interpolator's [x, xdot, xddot, in_contact] of
                the left then the right ankle (m, m/s, m/s^2, 1 or 0).
            feet_pose: its [x, z, pitch] of the left then the right ankle (m, m, rad).
            desired_state: a full plant state [q; v] whose joint coordinates are the
                posture reference, or None for the nominal posture.
            last_torques: the torques to keep when the QP fails (N m).

        Returns:
            (u, record): the torques (N m, actuator order, within the effort limits)
            and the tick's QpTick.

        It runs at every plant step (500 Hz to 1 kHz): the constant parts of the QP's
        bounds are templates built once (QpRows), each product and index that two
        places need is computed once, and a value is only computed in a different way
        when the result is the same floating-point number (rows copied by a slice rather
        than one by one; the matrices that enter a product are still taken by the
        same indexing, so that the product runs the same kernel on the same layout)."""
        start = time.perf_counter()
        p, plant, ctx, W = self._p, self._biped.plant, self._biped.context, self._biped.W
        rows = self._rows
        nv, nx, f0, r0, s0 = self._biped.nv, rows.nx, rows.f0, rows.r0, rows.s0
        x_state = state
        plant.SetPositionsAndVelocities(ctx, x_state)
        q, v = x_state[:self._biped.nq], x_state[self._biped.nq:]
        com_ref, trunk_ref, cop_ref = com_reference, trunk_reference, cop_reference
        qj, vj = q[self._biped.joint_q], v[self._biped.actuated]
        if desired_state is not None:
            xd = desired_state
            q_post, v_post = xd[self._biped.joint_q], xd[self._biped.nq + self._biped.actuated]
        else:
            q_post, v_post = self._q_post_nominal, self._v_post_nominal

        M = plant.CalcMassMatrix(ctx)
        h = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx)
        kv = JacobianWrtVariable.kV
        zero = self._zero3

        Jc = np.empty((8, nv))
        px, pz = [0.0] * 4, [0.0] * 4
        for side, (foot, p_FQ) in enumerate(self._biped.soles):
            # Rows x and z of the heel's then the toe's translational Jacobian.
            Jc[4 * side:4 * side + 4] = plant.CalcJacobianTranslationalVelocity(
                ctx, kv, foot, p_FQ, W, W)[self._xz_rows]
            p_WQ = plant.CalcPointsPositions(ctx, foot, p_FQ, W)
            px[2 * side:2 * side + 2] = p_WQ[0]
            pz[2 * side:2 * side + 2] = p_WQ[2]
        supports = tuple(bool(feet_state[4 * s + 3] > 0.5
                              and min(pz[2 * s], pz[2 * s + 1]) < p.support_height_m)
                         for s in range(2))

        # The acceleration tasks (all but the CoP's) act on vdot alone: their rows,
        # scaled by sqrt(weight), are stacked so that one product gives their part of
        # the cost, sum_i w_i |J_i vdot - b_i|^2.
        task_rows, task_targets = [], []
        root_weights = self._root_weights

        def task(J_v: np.ndarray, b: np.ndarray, weight: str) -> None:
            root_w = root_weights[weight]
            task_rows.append(root_w * J_v)
            task_targets.append(root_w * b)

        # Feet: rows [w_y, v_x, v_z] of the ankle frame.
        for side, ankle in enumerate(self._biped.ankles):
            J = plant.CalcJacobianSpatialVelocity(ctx, kv, ankle, zero, W, W)[[1, 3, 5]]
            # [w_y, a_x, a_z] of the bias acceleration ([rotational; translational]).
            a0 = plant.CalcBiasSpatialAcceleration(ctx, kv, ankle, zero, W, W) \
                .get_coeffs()[1::2]
            vel = J @ v
            if supports[side]:
                task(J, -p.support_kd * vel - a0, "support_weight")
                continue
            X = ankle.CalcPoseInWorld(ctx)
            R = X.rotation().matrix()
            pitch, (x, _, z) = math.atan2(R[0, 2], R[2, 2]), X.translation()
            xs = feet_state[4 * side:4 * side + 3]
            a_des = np.array([
                p.foot_pitch_kp * (feet_pose[3 * side + 2] - pitch)
                - p.foot_pitch_kd * vel[0],
                xs[2] + p.swing_kp * (xs[0] - x) + p.swing_kd * (xs[1] - vel[1]),
                p.swing_height_kp * (feet_pose[3 * side + 1] - z)
                - p.swing_height_kd * vel[2]])
            task(J, a_des - a0, "swing_weight")
        R = self._biped.trunk.CalcPoseInWorld(ctx).rotation().matrix()
        theta = math.atan2(R[0, 2], R[2, 2])
        # CoM.
        h_target = self.com_height_target(theta)
        Jcom = plant.CalcJacobianCenterOfMassTranslationalVelocity(ctx, kv, W, W)
        acom = plant.CalcBiasCenterOfMassTranslationalAcceleration(ctx, kv, W, W)
        c = plant.CalcCenterOfMassPositionInWorld(ctx, [self._biped.instance])
        cdot = Jcom @ v
        a_des = np.array([
            com_ref[2] + p.com_kp * (com_ref[0] - c[0]) + p.com_kd * (com_ref[1] - cdot[0]),
            p.com_height_kp * (h_target - c[2]) - p.com_height_kd * cdot[2]])
        task(Jcom[::2], a_des - acom[::2], "com_weight")
        # Trunk pitch: the y component of its angular velocity in W.
        Jt = plant.CalcJacobianSpatialVelocity(ctx, kv, self._biped.trunk, zero, W, W)[[1]]
        at_y = plant.CalcBiasSpatialAcceleration(ctx, kv, self._biped.trunk, zero, W, W) \
            .rotational()[1]
        thetadot = float(Jt[0] @ v)
        alpha = trunk_ref[2] + p.trunk_kp * (trunk_ref[0] - theta) \
            + p.trunk_kd * (trunk_ref[1] - thetadot)
        task(Jt, np.array([alpha - at_y]), "trunk_weight")
        # Posture.
        task(self._S, p.posture_kp * (q_post - qj) + p.posture_kd * (v_post - vj),
             "posture_weight")
        # Braking: a support leg's joint that could not stop before its limit at a_b.
        a_brake = p.support_joint_braking_radps2
        braked_names = ()
        # A joint is braked only if qdot^2 > 2 a_b d with d > the minimum distance:
        # the masks are computed only when some joint is that fast.
        if a_brake > 0.0 and (supports[0] or supports[1]) and float(
                np.abs(vj).max())**2 > 2.0 * a_brake * _BRAKING_MIN_DISTANCE_RAD:
            towards_lower = vj < 0.0
            d = np.where(towards_lower, qj - self._biped.q_lower, self._biped.q_upper - qj)
            support_leg = (self._biped.leg_joints[0] & supports[0]) \
                | (self._biped.leg_joints[1] & supports[1])
            braked = support_leg & (d > _BRAKING_MIN_DISTANCE_RAD) \
                & (vj * vj > 2.0 * a_brake * d)
            if braked.any():
                j = np.flatnonzero(braked)
                braked_names = tuple(self._biped.joint_names[i] for i in j)
                # Against the motion: -v |v| / (2 d).
                task(self._S[j], -vj[j] * np.abs(vj[j]) / (2.0 * d[j]),
                     "support_joint_braking_weight")
        J_all, b_all = np.concatenate(task_rows), np.concatenate(task_targets)
        P = np.zeros((nx, nx))
        qv = np.zeros(nx)
        P[:nv, :nv] = 2.0 * J_all.T @ J_all
        qv[:nv] = -2.0 * J_all.T @ b_all
        # CoP: sum_i (x_i - z_plan) f_z,i = 0 over the support points.
        a_cop = np.zeros(8)
        for i in range(4):
            if supports[i // 2]:
                a_cop[2 * i + 1] = px[i] - cop_ref
        P[f0:r0, f0:r0] += 2.0 * p.cop_weight * (a_cop[:, None] * a_cop)
        P[self._diag] += self._regularisation

        mg = self._biped.mg
        ac = self._rows.actuated_rows
        JcT = Jc.T * mg
        M_ac, JcT_ac, h_ac = M[ac], JcT[ac], h[ac]
        A, lo, hi = self._rows.Fill(M, h, JcT, M_ac, JcT_ac, h_ac, Jt[0], theta, thetadot,
                                    at_y, qj, vj, supports)

        solve_start = time.perf_counter()
        x, solver, status = self._qp.solve(P, qv, A, lo, hi)
        solve_time = time.perf_counter() - solve_start
        cop = alpha_qp = math.nan
        if x is not None:
            vdot, f, r = x[:nv], x[f0:r0], x[r0:s0]
            alpha_qp = float(Jt[0] @ vdot + at_y)
            joint_accelerations = self._biped.Ba.T @ vdot[ac]
            tau = M_ac @ vdot + h_ac - JcT_ac @ f - mg * r
            fz = f[1::2]
            fz_sum = fz.sum()
            if fz_sum > 1e-6:
                cop = float(np.array(px) @ fz / fz_sum)
            # np.clip's result, without its per-call overhead.
            u = np.minimum(np.maximum(self._biped.Ba.T @ tau, self._minus_effort),
                           self._biped.effort)
        else:
            u = np.array(last_torques, float)
            joint_accelerations = np.full(self._biped.nu, np.nan)
            _log.warning("t = %.3f s: the whole-body QP failed (%s); keeping the last "
                         "torques", time_s, status)
        saturated = bool((np.abs(u) >= self._saturation).any())
        return u, QpTick(
            time_s, solve_time, time.perf_counter() - start, solver, status,
            supports, cop, saturated, alpha_qp, braked_names, joint_accelerations)
