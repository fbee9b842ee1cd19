"""Whole-body inverse kinematics of the sagittal humanoid: CoM, trunk and feet -> q.

The targets are what the balance planner and the swing-foot interpolator produce, all in
the world frame W (x forward, z up; angles are pitches about y, positive when the top
of a body tilts forward, i.e. R_WB = R_y(pitch)):

- the whole-body CoM position p_WCcm, [x, z] (m), of the humanoid model instance;
- the trunk pitch theta (rad): the pitch of the `trunk` body frame in W;
- each foot's pose: its ankle point [x, z] (m), the origin of the ankle joint's frame on
  the foot, and its pitch (rad), the pitch of the foot body frame in W.

The solution is the plant's generalized positions q (floating base and joints).

Method. A leg is a planar 2R chain (hip, knee) from the hip to the ankle plus the ankle
joint, so given the trunk pose each leg has a closed-form solution: the law of cosines
gives the knee, the direction to the ankle the hip, the foot pitch the ankle. The knee
branch is the one within the knee's joint limits (knee forward if both are). A target
beyond reach gives a straight knee with the leg pointing at the target; joint limits are
enforced by clamping and re-pointing the rest of the chain, so the result is always
finite and within limits. The trunk pitch is a base coordinate. What is left is the
trunk position u (2 unknowns), chosen so that the CoM hits its target (2 equations): a
damped Newton iteration u <- u - G^+ e, where e = p_WCcm(u) - target and

    G = dp_WCcm/du = J_Ccm(q) dq/du,

J_Ccm from `MultibodyPlant.CalcJacobianCenterOfMassTranslationalVelocity` (w.r.t. qdot)
and dq/du from differentiating the closed-form legs. Warm-started from the last
solution it converges in one or two iterations per tick; each iteration costs one CoM
evaluation and (on the first) one CoM Jacobian. No nonlinear program is solved.

The geometry (hip points, link vectors, joint axis signs, how the floating base places
the trunk) is read from the plant by body and joint names and checked against the
plant's forward kinematics at construction, so any equivalent model works.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, ModelInstanceIndex

from balance_mpc.models.errors import require
from balance_mpc.systems.whole_body.planar_chain import (_GEOMETRY_TOLERANCE_M, PlanarBase,
                                                         PlanarLeg, _pitch, _require_finite,
                                                         _rot, _wrap_near)

TRUNK_NAME = "trunk"
"""Default name of the trunk body (the floating base's body)."""

LEG_JOINT_NAMES = (("hip_left", "knee_left", "ankle_left"),
                   ("hip_right", "knee_right", "ankle_right"))
"""Default names of the (hip, knee, ankle) revolute joints of the left and right legs."""

_NEWTON_DAMPING = 1e-9           # Levenberg term of the 2x2 Newton step (dimensionless)
_MAX_STEP_M = 0.5                # no Newton step moves the trunk farther than this
_LINE_SEARCH_HALVINGS = 6


@dataclass
class IkSolution:
    """The result of one `SagittalWholeBodyIk.Solve`.

    Attributes:
        positions: the plant's generalized positions q (floating base and joints).
        com_error_m: |p_WCcm(q) - target| (m).
        iterations: Newton iterations taken (0 if the warm start already met the CoM).
        converged: whether com_error_m <= the solver's tolerance.
        feet_reached: per foot [left, right], whether its ankle position and pitch are
            met exactly (False: beyond reach or against a joint limit).
    """

    positions: np.ndarray
    com_error_m: float
    iterations: int
    converged: bool
    feet_reached: Tuple[bool, bool]


class SagittalWholeBodyIk:
    """Whole-body IK of a sagittal humanoid: CoM, trunk pitch, feet poses -> q.

    Plain Python around a MultibodyPlant; `WholeBodyIk` is its LeafSystem. See the
    module docstring for the method. The object owns a scratch plant context, so one
    instance must not be used from two threads at once.

    Args:
        plant: a finalized MultibodyPlant holding the humanoid.
        model_instance: the humanoid's model instance; None finds it from the trunk.
        trunk_name: name of the trunk body, the floating base's body.
        leg_joint_names: ((hip, knee, ankle) of the left leg, the same of the right),
            revolute joints about y.
        tolerance_m: the CoM error at which the Newton iteration stops (m).

    Raises:
        ParameterError: the plant is not finalized, a name is missing, a joint is not
            a revolute about y, or the base is not a planar (x, z, pitch) base.
    """

    def __init__(self, plant: MultibodyPlant, *,
                 model_instance: Optional[ModelInstanceIndex] = None,
                 trunk_name: str = TRUNK_NAME,
                 leg_joint_names: Sequence[Sequence[str]] = LEG_JOINT_NAMES,
                 tolerance_m: float = 1e-7):
        require(plant.is_finalized(), "SagittalWholeBodyIk.plant", "a plant not finalized",
                "finalized (call plant.Finalize() first)")
        require(isinstance(tolerance_m, (int, float)) and math.isfinite(tolerance_m)
                and tolerance_m > 0, "SagittalWholeBodyIk.tolerance_m", tolerance_m,
                "a finite number > 0")
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self.tolerance_m = float(tolerance_m)
        if model_instance is None:
            require(plant.HasBodyNamed(trunk_name), "SagittalWholeBodyIk.trunk_name",
                    trunk_name, "the name of a body of the plant")
            trunk = plant.GetBodyByName(trunk_name)
            model_instance = trunk.model_instance()
        else:
            require(plant.HasBodyNamed(trunk_name, model_instance),
                    "SagittalWholeBodyIk.trunk_name", trunk_name,
                    "the name of a body of the given model instance")
            trunk = plant.GetBodyByName(trunk_name, model_instance)
        self._trunk = trunk
        self._instances = [model_instance]
        self.q_default = plant.GetPositions(self._context).copy()

        legs_joints = []
        require(len(leg_joint_names) == 2 and all(len(n) == 3 for n in leg_joint_names),
                "SagittalWholeBodyIk.leg_joint_names", leg_joint_names,
                "two triples (hip, knee, ankle)")
        for names in leg_joint_names:
            joints = []
            for name in names:
                require(plant.HasJointNamed(name, model_instance),
                        "SagittalWholeBodyIk.leg_joint_names", name,
                        "the name of a joint of the humanoid")
                joint = plant.GetJointByName(name, model_instance)
                require(joint.type_name() == "revolute", f"joint '{name}'",
                        joint.type_name(), "a revolute joint")
                joints.append(joint)
            legs_joints.append(joints)
        leg_indices = {j.position_start() for joints in legs_joints for j in joints}
        base_indices = sorted(set(self._path_to_world_coordinates(trunk)) - leg_indices)
        require(len(base_indices) == 3, f"the floating base of '{trunk_name}'",
                f"{len(base_indices)} coordinates besides the legs",
                "3 coordinates: x, z and pitch (a planar base, not a quaternion one)")

        plant.SetPositions(self._context, self.q_default)
        self._base = PlanarBase(plant, self._context, trunk, base_indices, self.q_default)
        zero = self.q_default.copy()
        zero[list(leg_indices)] = 0.0
        zero[self._base.indices] = 0.0
        plant.SetPositions(self._context, zero)
        self._legs = [PlanarLeg(plant, self._context, trunk, joints, self._base.r_T,
                                 joints[2].child_body())
                      for joints in legs_joints]
        self._check_geometry()

    def _path_to_world_coordinates(self, body):
        """Position indices of the joints from the world down to `body`."""
        plant = self._plant
        parent_joint = {}
        for joint_index in plant.GetJointIndices():
            joint = plant.get_joint(joint_index)
            parent_joint[int(joint.child_body().index())] = joint
        indices = []
        world = int(plant.world_body().index())
        while int(body.index()) != world and int(body.index()) in parent_joint:
            joint = parent_joint[int(body.index())]
            indices.extend(range(joint.position_start(),
                                 joint.position_start() + joint.num_positions()))
            body = joint.parent_body()
        return indices

    @property
    def plant(self) -> MultibodyPlant:
        """The plant this IK solves for."""
        return self._plant

    def leg_length_m(self, foot: int) -> float:
        """Hip-to-ankle distance of the straight leg `foot` (0 left, 1 right) (m)."""
        leg = self._legs[foot]
        return leg.L1 + leg.L2

    def _check_geometry(self) -> None:
        """The planar model reproduces the plant's kinematics at random configurations."""
        plant, ctx = self._plant, self._context
        rng = np.random.default_rng(2)
        W = plant.world_frame()
        for _ in range(5):
            q = self.q_default.copy()
            q[self._base.indices] = rng.uniform(-0.5, 0.5, 3)
            for leg in self._legs:
                for i, qi in enumerate(leg.q_index):
                    lo = max(leg.lower[i], -1.0)
                    hi = min(leg.upper[i], 1.0)
                    q[qi] = rng.uniform(lo, hi)
            plant.SetPositions(ctx, q)
            u = self._base.axis_position(q)
            theta = float(self._base.a @ q[self._base.indices] + self._base.theta0)
            for leg in self._legs:
                b1, b2, b3 = (s * q[i] for s, i in zip(leg.sigma, leg.q_index))
                ax, az = leg.ankle(b1, b2)
                px, pz = _rot(theta, leg.h[0] + ax, leg.h[1] + az)
                p = plant.CalcRelativeTransform(ctx, W, leg.joints[2].frame_on_child()
                                                ).translation()
                foot = leg.joints[2].child_body()
                pitch = _pitch(plant.EvalBodyPoseInWorld(ctx, foot).rotation().matrix())
                err = max(abs(u[0] + px - p[0]), abs(u[1] + pz - p[2]),
                          abs(_wrap_near(theta + b1 + b2 + b3 + leg.phi0 - pitch, 0.0)))
                require(err < _GEOMETRY_TOLERANCE_M, f"leg '{leg.joints[0].name()}'",
                        f"a planar-model error of {err:.3g}",
                        "a planar chain hip -> knee -> ankle about y (as the IK assumes)")

    def _evaluate(self, u, theta: float, feet, q: np.ndarray, want_derivative: bool):
        """Fills q for the trunk pitch axis at u (W, m); returns the CoM [x, z] (m),
        dq/du (nq x 2, or None) and whether each foot's target is met."""
        base = self._base
        q[base.indices] = base.coordinates(u, theta)
        ux, uz = float(u[0]), float(u[1])
        dq_du: Optional[np.ndarray] = None
        if want_derivative:
            dq_du = np.zeros((q.size, 2))
            dq_du[base.indices] = base.dqb_du
        reached = []
        for f, leg in enumerate(self._legs):
            angles, ok, d = leg.solve(ux, uz, theta, feet[3 * f: 3 * f + 3], want_derivative)
            q[leg.q_index] = angles
            reached.append(ok)
            if dq_du is not None:
                dq_du[leg.q_index] = d
        self._plant.SetPositions(self._context, q)
        com = self._plant.CalcCenterOfMassPositionInWorld(self._context, self._instances)
        com = np.asarray(com).reshape(-1)
        return (float(com[0]), float(com[2])), dq_du, tuple(reached)

    def _com_gain(self, dq_du: np.ndarray) -> np.ndarray:
        """G = dp_WCcm/du = J_Ccm dq/du (2 x 2), at the positions in the plant context."""
        W = self._plant.world_frame()
        J = self._plant.CalcJacobianCenterOfMassTranslationalVelocity(
            self._context, self._instances, JacobianWrtVariable.kQDot, W, W)
        return J[[0, 2], :] @ dq_du

    def Solve(self, com_position, trunk_pitch, feet_pose,
              initial_positions: Optional[np.ndarray] = None,
              max_iterations: int = 20) -> IkSolution:
        """Solves for q; warm-started from `initial_positions`.

        Args:
            com_position: the CoM target p_WCcm [x, z] in W (m).
            trunk_pitch: the trunk pitch target theta (rad), a scalar or a 1-vector.
            feet_pose: [left ankle x, z, pitch, right ankle x, z, pitch] in W (m, rad).
            initial_positions: the plant's q to start from (typically the last
                solution); None starts from the plant's default positions. Coordinates
                of other model instances are copied from it unchanged.
            max_iterations: the most Newton iterations on the trunk position.

        Returns:
            The solution; `positions` is always finite and within the joint limits.

        Raises:
            ParameterError: an argument is not finite or has the wrong size.
        """
        tx, tz = _require_finite("com_position", com_position, 2)
        theta = float(_require_finite("trunk_pitch", trunk_pitch, 1)[0])
        feet = _require_finite("feet_pose", feet_pose, 6)
        nq = self._plant.num_positions()
        if initial_positions is None:
            q = self.q_default.copy()
        else:
            q = _require_finite("initial_positions", initial_positions, nq).copy()

        u = self._base.axis_position(q)
        (cx, cz), dq_du, reached = self._evaluate(u, theta, feet, q, want_derivative=True)
        ex, ez = cx - tx, cz - tz
        norm = math.hypot(ex, ez)
        best_q, best_reached = q.copy(), reached
        G: Optional[np.ndarray] = None
        iterations = 0
        while norm > self.tolerance_m and iterations < max_iterations:
            iterations += 1
            fresh = G is None
            if fresh:
                if dq_du is None:
                    # The last evaluation skipped dq/du: redo it at u (same q).
                    _, dq_du, _ = self._evaluate(u, theta, feet, q, want_derivative=True)
                G = self._com_gain(dq_du)
            # Damped Newton step on the 2x2 system G du = -e, in closed form.
            assert G is not None
            (g00, g01), (g10, g11) = G
            a00 = g00 * g00 + g10 * g10 + _NEWTON_DAMPING
            a01 = g00 * g01 + g10 * g11
            a11 = g01 * g01 + g11 * g11 + _NEWTON_DAMPING
            r0 = -(g00 * ex + g10 * ez)
            r1 = -(g01 * ex + g11 * ez)
            det = a00 * a11 - a01 * a01
            sx, sz = (a11 * r0 - a01 * r1) / det, (a00 * r1 - a01 * r0) / det
            step_norm = math.hypot(sx, sz)
            if step_norm > _MAX_STEP_M:
                sx, sz = sx * _MAX_STEP_M / step_norm, sz * _MAX_STEP_M / step_norm
            improved = False
            for _ in range(_LINE_SEARCH_HALVINGS):
                u_try = np.array((u[0] + sx, u[1] + sz))
                (cx, cz), _, reached = self._evaluate(u_try, theta, feet, q, False)
                ex_try, ez_try = cx - tx, cz - tz
                norm_try = math.hypot(ex_try, ez_try)
                if norm_try < norm:
                    improved = True
                    break
                sx, sz = 0.5 * sx, 0.5 * sz
            if not improved:
                q[:] = best_q
                if fresh:
                    break
                G = None   # a stale chord Jacobian: retry with a fresh one
                continue
            if norm_try > 0.25 * norm:
                G = None   # the chord Jacobian contracts too slowly: refresh it
            u, ex, ez, norm, dq_du = u_try, ex_try, ez_try, norm_try, None
            best_q, best_reached = q.copy(), reached
        return IkSolution(positions=best_q, com_error_m=norm, iterations=iterations,
                          converged=norm <= self.tolerance_m, feet_reached=best_reached)

    def MapQDotToVelocity(self, positions: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """The plant's v for qdot at q = `positions`."""
        self._plant.SetPositions(self._context, positions)
        return self._plant.MapQDotToVelocity(self._context, qdot)

