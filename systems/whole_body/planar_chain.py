"""The planar chains of the sagittal IK (whole_body.ik): the floating base as a map
between its coordinates and the trunk's planar pose, and a leg as a closed-form 2R
chain (hip, knee) plus the ankle, with its derivative with respect to the trunk
position.

Frames and units: W, x forward, z up; pitches about +y, positive forward. m, rad.
"""

from __future__ import annotations

import math
from typing import Optional, Tuple

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Context

from balance_mpc.models.errors import require

_GEOMETRY_TOLERANCE_M = 1e-9     # how exactly the planar model must reproduce the plant
_SIN_DAMPING = 1e-3              # regularises 1/sin(knee) in dq/du near a straight knee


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


class PlanarBase:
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


class PlanarLeg:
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

