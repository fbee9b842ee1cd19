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
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from balance_mpc.models.errors import require

TRUNK_NAME = "trunk"
"""Default name of the trunk body (the floating base's body)."""

LEG_JOINT_NAMES = (("hip_left", "knee_left", "ankle_left"),
                   ("hip_right", "knee_right", "ankle_right"))
"""Default names of the (hip, knee, ankle) revolute joints of the left and right legs."""

_GEOMETRY_TOLERANCE_M = 1e-9     # how exactly the planar model must reproduce the plant
_SIN_DAMPING = 1e-3              # regularises 1/sin(knee) in dq/du near a straight knee
_NEWTON_DAMPING = 1e-9           # Levenberg term of the 2x2 Newton step (dimensionless)
_MAX_STEP_M = 0.5                # no Newton step moves the trunk farther than this
_LINE_SEARCH_HALVINGS = 6


def _rot(phi: float, x: float, z: float) -> Tuple[float, float]:
    """R_y(phi) applied to the sagittal vector (x, z)."""
    c, s = math.cos(phi), math.sin(phi)
    return x * c + z * s, -x * s + z * c


def _ang(x: float, z: float) -> float:
    """The angle of (x, z) measured from +z towards +x, so ang(R_y(phi) v) = ang(v) + phi."""
    return math.atan2(x, z)


def _grad_ang(x: float, z: float) -> Tuple[float, float]:
    """d ang(x, z) / d(x, z)."""
    n2 = max(x * x + z * z, 1e-24)
    return z / n2, -x / n2


def _wrap_near(angle: float, center: float) -> float:
    """angle + 2 pi k closest to center."""
    return center + (angle - center + math.pi) % (2 * math.pi) - math.pi


def _pitch(R: np.ndarray) -> float:
    """The pitch of a rotation about y, R = R_y(pitch)."""
    return math.atan2(R[0, 2], R[2, 2])


def _require_finite(name: str, value, size: int) -> np.ndarray:
    """`value` as a flat float array, or ParameterError naming `name`."""
    v = np.asarray(value, dtype=float).reshape(-1)
    # One sum is cheaper than isfinite().all() and is finite whenever the values are
    # (short of overflow, which the exact test below then catches).
    if v.size != size or not (math.isfinite(v.sum()) or bool(np.all(np.isfinite(v)))):
        require(False, name, value, f"{size} finite numbers")
    return v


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


class _PlanarBase:
    """The floating base as a map between its 3 coordinates and the trunk's planar pose.

    Any sagittal floating base (prismatic x + prismatic z + revolute y, or a PlanarJoint
    in the x-z plane) satisfies, for its coordinates q_b,

        theta = a . q_b + theta0,     p_WTo = u + R_y(theta) r_T,     u = B q_b + c0,

    where u is the position in W of the trunk's pitch axis (the rotation centre) and r_T
    the trunk origin from that axis, in the trunk frame. The constants are fitted by
    least squares on the plant's forward kinematics and the fit is checked exactly.
    """

    def __init__(self, plant: MultibodyPlant, context: Context, trunk, base_indices,
                 q_default: np.ndarray):
        self.indices = np.asarray(base_indices, dtype=int)
        rng = np.random.default_rng(1)
        samples = [np.zeros(3)] + [rng.uniform(-0.5, 0.5, 3) for _ in range(11)]
        rows_theta, theta, rows_p, p = [], [], [], []
        for qb in samples:
            q = q_default.copy()
            q[self.indices] = qb
            plant.SetPositions(context, q)
            X = plant.EvalBodyPoseInWorld(context, trunk)
            R = X.rotation().matrix()
            require(abs(R[1, 1] - 1.0) < 1e-9, f"the floating base of '{trunk.name()}'",
                    f"rotation {R.tolist()} at base coordinates {qb.tolist()}",
                    "a rotation about y only (a sagittal, planar base)")
            th = _pitch(R)
            rows_theta.append(np.r_[qb, 1.0])
            theta.append(th)
            c, s = math.cos(th), math.sin(th)
            rows_p.append(np.r_[qb, 0, 0, 0, 1, 0, c, s])
            rows_p.append(np.r_[0, 0, 0, qb, 0, 1, -s, c])
            p.extend(X.translation()[[0, 2]])
        w_theta = np.linalg.lstsq(np.array(rows_theta), np.array(theta), rcond=None)[0]
        w_p = np.linalg.lstsq(np.array(rows_p), np.array(p), rcond=None)[0]
        residual = max(np.max(np.abs(np.array(rows_theta) @ w_theta - theta)),
                       np.max(np.abs(np.array(rows_p) @ w_p - p)))
        require(residual < _GEOMETRY_TOLERANCE_M, f"the floating base of '{trunk.name()}'",
                f"a planar-model residual of {residual:.3g}",
                "x, z and pitch of the trunk, affine in the base coordinates")
        self.a = w_theta[:3]
        self.theta0 = float(w_theta[3])
        self.B = np.vstack([w_p[0:3], w_p[3:6]])
        self.c0 = w_p[6:8]
        self.r_T = (float(w_p[8]), float(w_p[9]))
        M = np.vstack([self.B, self.a])
        require(np.linalg.cond(M) < 1e8, f"the floating base of '{trunk.name()}'",
                "a map from its coordinates to (x, z, pitch) that is not invertible",
                "able to place the trunk at any x, z and pitch")
        self.M_inv = np.linalg.inv(M)
        self.dqb_du = self.M_inv[:, :2]

    def coordinates(self, u, theta: float) -> np.ndarray:
        """The base coordinates q_b that put the pitch axis at u (W, m) and pitch theta."""
        return self.M_inv @ np.array([u[0] - self.c0[0], u[1] - self.c0[1],
                                      theta - self.theta0])

    def axis_position(self, q: np.ndarray) -> np.ndarray:
        """u, the pitch axis position in W (m), of the plant positions q."""
        return self.B @ q[self.indices] + self.c0


class _PlanarLeg:
    """One leg as a planar hip-knee-ankle chain, its closed-form IK and dq/du.

    With beta_i = sigma_i q_i the joint rotations about +y (sigma_i = +-1 the axis
    sign), everything in the trunk frame T relative to the base's pitch axis:

        ankle = h + R_y(beta1) k + R_y(beta1 + beta2) a,
        foot pitch = theta + beta1 + beta2 + beta3 + phi0,

    where h is the hip point, k = knee - hip and a = ankle - knee at the zero
    configuration, and phi0 the foot's pitch relative to the trunk there.
    """

    def __init__(self, plant: MultibodyPlant, context: Context, trunk, joints,
                 r_T, foot):
        self.joints = joints
        self.q_index = [j.position_start() for j in joints]
        self.lower = [float(j.position_lower_limits()[0]) for j in joints]
        self.upper = [float(j.position_upper_limits()[0]) for j in joints]
        self.center = [0.5 * (lo + hi) if math.isfinite(lo + hi) else 0.0
                       for lo, hi in zip(self.lower, self.upper)]
        T = trunk.body_frame()
        self.sigma = []
        points = []
        for j in joints:
            axis_T = (plant.CalcRelativeTransform(context, T, j.frame_on_parent()).rotation()
                      .matrix() @ j.revolute_axis())
            require(abs(abs(axis_T[1]) - 1.0) < 1e-9, f"joint '{j.name()}' axis", axis_T.tolist(),
                    "along the trunk's y axis (a sagittal joint)")
            self.sigma.append(1.0 if axis_T[1] > 0 else -1.0)
            p = plant.CalcRelativeTransform(context, T, j.frame_on_child()).translation()
            points.append((float(p[0]), float(p[2])))
        (hx, hz), (kx, kz), (ax, az) = points
        self.h = (hx + r_T[0], hz + r_T[1])
        self.k = (kx - hx, kz - hz)
        self.a = (ax - kx, az - kz)
        self.L1 = math.hypot(*self.k)
        self.L2 = math.hypot(*self.a)
        require(self.L1 > 1e-6 and self.L2 > 1e-6, f"leg '{joints[0].name()}'",
                f"link lengths {self.L1}, {self.L2}", "> 0 (the hip, knee and ankle apart)")
        self.psi_k = _ang(*self.k)
        self.psi_a = _ang(*self.a)
        self.phi0 = _pitch(plant.CalcRelativeTransform(context, T, foot.body_frame())
                           .rotation().matrix())

    def _clamp(self, i: int, q: float) -> Tuple[float, bool]:
        if q < self.lower[i]:
            return self.lower[i], True
        if q > self.upper[i]:
            return self.upper[i], True
        return q, False

    def _wrap(self, i: int, q: float) -> float:
        return _wrap_near(q, self.center[i])

    def ankle(self, beta1: float, beta2: float) -> Tuple[float, float]:
        """The ankle from the hip, in T (m)."""
        k = _rot(beta1, *self.k)
        a = _rot(beta1 + beta2, *self.a)
        return k[0] + a[0], k[1] + a[1]

    def solve(self, ux: float, uz: float, theta: float, target, want_derivative: bool):
        """Joint angles of this leg for the trunk at (u, theta), and their derivative.

        Plain floats throughout: this runs a few times per control tick.

        Args:
            ux, uz: the trunk's pitch axis position u in W (m).
            theta: trunk pitch (rad).
            target: [ankle x, ankle z, foot pitch] in W (m, m, rad).
            want_derivative: whether to return d(q_hip, q_knee, q_ankle)/du.

        Returns:
            ((q_hip, q_knee, q_ankle) in rad, within the joint limits; whether the target
            is met exactly; d(q_hip, q_knee, q_ankle)/du as three (d/dux, d/duz) pairs,
            or None).
        """
        c, s = math.cos(theta), math.sin(theta)
        wx, wz = float(target[0]) - ux, float(target[1]) - uz
        # d: the ankle target from the hip, in T: R_y(-theta) w - h.
        dx = wx * c - wz * s - self.h[0]
        dz = wx * s + wz * c - self.h[1]
        L1, L2, psi_k, psi_a = self.L1, self.L2, self.psi_k, self.psi_a
        sg1, sg2, sg3 = self.sigma
        n2 = dx * dx + dz * dz
        cos_rho = (n2 - L1 * L1 - L2 * L2) / (2 * L1 * L2)
        reach = -1.0 < cos_rho < 1.0
        rho_abs = math.acos(min(1.0, max(-1.0, cos_rho)))
        ang_d = math.atan2(dx, dz)

        # The knee branch (rho = +-|rho|, the shank's angle from the thigh): the one
        # within the knee limits; the knee forward of the hip-ankle line if both are;
        # neither: the nearer one, clamped.
        best: Optional[Tuple[tuple, float]] = None
        for rho in (rho_abs, -rho_abs):
            q2 = self._wrap(1, sg2 * (rho - psi_a + psi_k))
            violation = abs(self._clamp(1, q2)[0] - q2)
            beta1 = ang_d - psi_k - math.atan2(L2 * math.sin(rho), L1 + L2 * math.cos(rho))
            kx, kz = L1 * math.sin(beta1 + psi_k), L1 * math.cos(beta1 + psi_k)
            key = (violation, kz * dx - kx * dz <= 0)
            if best is None or key < best[0]:
                best = (key, q2)
        assert best is not None  # the loop ran over both branches
        q2, knee_clamped = self._clamp(1, best[1])
        rho = sg2 * q2 + psi_a - psi_k
        sin_rho, cos_rho = math.sin(rho), math.cos(rho)
        beta1 = ang_d - psi_k - math.atan2(L2 * sin_rho, L1 + L2 * cos_rho)
        q1, hip_clamped = self._clamp(0, self._wrap(0, sg1 * beta1))
        if hip_clamped:
            # The thigh is stopped: point the shank at the target instead.
            beta1 = sg1 * q1
            rx = dx - L1 * math.sin(beta1 + psi_k)
            rz = dz - L1 * math.cos(beta1 + psi_k)
            q2 = self._wrap(1, sg2 * (math.atan2(rx, rz) - beta1 - psi_a))
            q2, knee_clamped = self._clamp(1, q2)
        beta2 = sg2 * q2
        beta3 = float(target[2]) - theta - beta1 - beta2 - self.phi0
        q3, ankle_clamped = self._clamp(2, self._wrap(2, sg3 * beta3))
        ax = L1 * math.sin(beta1 + psi_k) + L2 * math.sin(beta1 + beta2 + psi_a)
        az = L1 * math.cos(beta1 + psi_k) + L2 * math.cos(beta1 + beta2 + psi_a)
        reached = (not ankle_clamped
                   and math.hypot(ax - dx, az - dz) < 1e3 * _GEOMETRY_TOLERANCE_M)
        if not want_derivative:
            return (q1, q2, q3), reached, None

        # d(beta)/dd, then times dd/du = -R_y(-theta) = [[-c, s], [-s, -c]].
        if hip_clamped:
            b1 = (0.0, 0.0)
            b2 = (0.0, 0.0) if knee_clamped else _grad_ang(rx, rz)
        elif reach and not knee_clamped:
            # rho = +-acos((|d|^2 - L1^2 - L2^2) / (2 L1 L2)): drho/dd = -d / (L1 L2 sin rho),
            # and beta1 = ang(d) - psi_k - atan2(L2 sin rho, L1 + L2 cos rho).
            inv_sin = sin_rho / (sin_rho * sin_rho + _SIN_DAMPING ** 2)
            f = -inv_sin / (L1 * L2)
            b2 = (f * dx, f * dz)
            g = (L1 * L2 * cos_rho + L2 * L2) / max(n2, 1e-24)
            gx, gz = _grad_ang(dx, dz)
            b1 = (gx - g * b2[0], gz - g * b2[1])
        else:
            # Straight (or stopped) knee: a rigid leg pointing at the target.
            b1 = _grad_ang(dx, dz)
            b2 = (0.0, 0.0)
        b3 = (0.0, 0.0) if ankle_clamped else (-b1[0] - b2[0], -b1[1] - b2[1])
        dq_du = tuple((sg * (-bx * c - bz * s), sg * (bx * s - bz * c))
                      for sg, (bx, bz) in zip(self.sigma, (b1, b2, b3)))
        return (q1, q2, q3), reached, dq_du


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
        self._base = _PlanarBase(plant, self._context, trunk, base_indices, self.q_default)
        zero = self.q_default.copy()
        zero[list(leg_indices)] = 0.0
        zero[self._base.indices] = 0.0
        plant.SetPositions(self._context, zero)
        self._legs = [_PlanarLeg(plant, self._context, trunk, joints, self._base.r_T,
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


class WholeBodyIk(LeafSystem):
    """The IK block: CoM, trunk and feet targets in; the plant's desired q and [q; v] out.

    Input ports (W frame, x forward, z up, pitches about y, forward positive):
        com_position (2): the whole-body CoM target [x, z] (m).
        trunk_pitch (1): the trunk pitch target theta (rad).
        feet_pose (6): [left ankle x, z, pitch, right ankle x, z, pitch] (m, m, rad).

    Output ports:
        desired_positions (nq): the plant's generalized positions q (floating base and
            joints), in the plant's order (m for prismatic/planar translations, rad).
        desired_state (nq + nv): the plant's state [q; v], the layout of a full plant
            state (what PidController or InverseDynamicsController take). v is the
            finite difference (q_k - q_{k-1}) / update_period_s of successive solutions,
            mapped to v by the plant (so it lags the targets by one update), or zero
            with `zero_velocities=True`. It is zero at the first solution. The targets
            carry no rates, hence differences rather than J^+ times target rates. The
            plant's own per-instance `desired_state` input wants the actuated
            coordinates only: select them with `plant.MakeStateSelectorMatrix`.

    The state is the last solution [q; v] plus a flag, as discrete state: an
    initialization event solves from the inputs (from the plant's default positions,
    up to `initial_max_iterations` Newton iterations), then a periodic update every
    `update_period_s` re-solves warm-started from the last q (up to
    `max_iterations_per_update`, usually 1 or 2 needed). Outputs only read the state, so
    they are cached and cheap.

    Args:
        plant: a finalized MultibodyPlant holding the humanoid (used for kinematics
            only, through a context of its own).
        update_period_s: period of the re-solve (s), e.g. the control period.
        zero_velocities: output v = 0 instead of differences.
        max_iterations_per_update: Newton iterations per periodic update.
        initial_max_iterations: Newton iterations of the initialization solve.
        ik: a configured `SagittalWholeBodyIk` of `plant` (other names, tolerance);
            None builds one with the defaults.

    Raises:
        ParameterError: a bad argument, or a NaN/inf/wrong-size value on an input port
            when the system updates (the message names the port).
    """

    def __init__(self, plant: MultibodyPlant, update_period_s: float = 0.005, *,
                 zero_velocities: bool = False, max_iterations_per_update: int = 5,
                 initial_max_iterations: int = 100,
                 ik: Optional[SagittalWholeBodyIk] = None):
        super().__init__()
        require(isinstance(update_period_s, (int, float)) and math.isfinite(update_period_s)
                and update_period_s > 0, "WholeBodyIk.update_period_s", update_period_s,
                "a finite number > 0")
        for name, v in (("max_iterations_per_update", max_iterations_per_update),
                        ("initial_max_iterations", initial_max_iterations)):
            require(isinstance(v, int) and v >= 1, f"WholeBodyIk.{name}", v, "an integer >= 1")
        if ik is None:
            ik = SagittalWholeBodyIk(plant)
        require(ik.plant is plant, "WholeBodyIk.ik", ik, "a SagittalWholeBodyIk of `plant`")
        self._ik = ik
        self._period = float(update_period_s)
        self._zero_velocities = bool(zero_velocities)
        self._max_iterations = max_iterations_per_update
        self._initial_max_iterations = initial_max_iterations
        self._nq = plant.num_positions()
        self._nv = plant.num_velocities()

        self._com_position_port = self.DeclareVectorInputPort("com_position", 2)
        self._trunk_pitch_port = self.DeclareVectorInputPort("trunk_pitch", 1)
        self._feet_pose_port = self.DeclareVectorInputPort("feet_pose", 6)
        self._solution_index = self.DeclareDiscreteState(
            BasicVector(np.r_[ik.q_default, np.zeros(self._nv)]))
        self._solved_index = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self._desired_positions_port = self.DeclareVectorOutputPort(
            "desired_positions", self._nq, self._calc_desired_positions,
            prerequisites_of_calc={self.discrete_state_ticket(self._solution_index)})
        self._desired_state_port = self.DeclareStateOutputPort(
            "desired_state", self._solution_index)

    @property
    def ik(self) -> SagittalWholeBodyIk:
        """The plain-Python core."""
        return self._ik

    def get_com_position_input_port(self):
        return self._com_position_port

    def get_trunk_pitch_input_port(self):
        return self._trunk_pitch_port

    def get_feet_pose_input_port(self):
        return self._feet_pose_port

    def get_desired_positions_output_port(self):
        return self._desired_positions_port

    def get_desired_state_output_port(self):
        return self._desired_state_port

    def _targets(self, context: Context):
        targets = []
        for port, size in ((self._com_position_port, 2), (self._trunk_pitch_port, 1),
                           (self._feet_pose_port, 6)):
            value = port.Eval(context)
            _require_finite(f"WholeBodyIk input port '{port.get_name()}'", value, size)
            targets.append(value)
        return targets

    def _solve(self, context: Context, discrete_state, warm: bool, max_iterations: int):
        com, pitch, feet = self._targets(context)
        xd = context.get_discrete_state(self._solution_index).get_value()
        solved = context.get_discrete_state(self._solved_index).get_value()[0] > 0.5
        q_last = xd[:self._nq]
        solution = self._ik.Solve(com, pitch, feet,
                                  initial_positions=q_last if warm else None,
                                  max_iterations=max_iterations)
        q = solution.positions
        if self._zero_velocities or not solved:
            v = np.zeros(self._nv)
        else:
            v = self._ik.MapQDotToVelocity(q, (q - q_last) / self._period)
        discrete_state.set_value(self._solution_index, np.r_[q, v])
        discrete_state.set_value(self._solved_index, [1.0])

    def _initialize(self, context: Context, discrete_state) -> None:
        self._solve(context, discrete_state, warm=False,
                    max_iterations=self._initial_max_iterations)

    def _update(self, context: Context, discrete_state) -> None:
        solved = context.get_discrete_state(self._solved_index).get_value()[0] > 0.5
        self._solve(context, discrete_state, warm=solved,
                    max_iterations=(self._max_iterations if solved
                                    else self._initial_max_iterations))

    def _calc_desired_positions(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(
            context.get_discrete_state(self._solution_index).get_value()[:self._nq])
