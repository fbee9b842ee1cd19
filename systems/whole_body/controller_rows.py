"""`QpRows`: the whole-body controller QP's variables and constraint rows.

x = [vdot (nv), f (8: x, z of heel L, toe L, heel R, toe R, over m g), r (nu:
joint-limit reactions over m g x 1 m), s (1: the trunk barrier's slack, rad/s^2)]. Rows
of A: the identity (bounds on every variable), base dynamics (equalities), joint
torques (their limits), friction cones (2 per point), then the trunk barrier (see
whole_body.controller for what each holds). The constant entries of A and the bounds'
templates are built once; `Fill` sets each tick's.
"""

from __future__ import annotations

import math
from typing import Tuple

import numpy as np

from balance_mpc.systems.whole_body.biped_model import ControlledBiped
from balance_mpc.systems.whole_body.controller_parameters import (
    WholeBodyControllerParameters)
from balance_mpc.systems.whole_body.controller_qp import _INF


class QpRows:
    """The variable layout, the rows l <= A x <= u and their per-tick values.

    Attributes:
        nx, nc: the numbers of variables and rows.
        f0, r0, s0: where f, r and s start in x.
        rows_box, rows_dyn, rows_tau, rows_fric: the rows' slices; row_trunk the
            barrier's row.
        unactuated_rows, actuated_rows: the base's and the joints' rows of M, h, J^T
            (slices when each set of velocities is contiguous, else index arrays).

    Args:
        biped: the controlled biped.
        parameters: the controller's parameters (friction, limits, the barrier's).
        trunk_pitch_limits_rad: (theta_min, theta_max) of the barrier (rad).
    """

    def __init__(self, biped: ControlledBiped, parameters: WholeBodyControllerParameters,
                 trunk_pitch_limits_rad: Tuple[float, float]):
        self._biped, self._p, self._trunk_limits = biped, parameters, trunk_pitch_limits_rad
        nv, nu = self._biped.nv, self._biped.nu
        self.f0 = nv
        self.r0 = nv + 8
        self.s0 = nv + 8 + nu
        self.nx = nx = nv + 8 + nu + 1
        nb, na = len(self._biped.unactuated), nu
        self.rows_box = slice(0, nx)
        self.rows_dyn = slice(nx, nx + nb)
        self.rows_tau = slice(nx + nb, nx + nb + na)
        self.rows_fric = slice(nx + nb + na, nx + nb + na + 8)
        self.row_trunk = nx + nb + na + 8
        nc = nx + nb + na + 9
        self._A = np.zeros((nc, nx))
        self._A[self.rows_box, :] = np.eye(nx)
        self._A[self.rows_tau, self.r0:self.s0] = -self._biped.mg * np.eye(nu)
        self._A[self.row_trunk, self.s0] = 1.0
        mu = self._p.friction_coefficient
        for i in range(4):
            r, c = self.rows_fric.start + 2 * i, self.f0 + 2 * i
            self._A[r, c:c + 2] = [1.0, -mu]
            self._A[r + 1, c:c + 2] = [-1.0, -mu]
        self.nc = nc
        self.nv = nv
        self._tau_max = np.abs(self._biped.Ba) @ self._biped.effort
        # The base's and the joints' rows of M, h, J^T: slices (views) when each set of
        # velocities is contiguous, as in the humanoid, else index arrays.
        self.unactuated_rows, self.actuated_rows = (
            slice(int(i[0]), int(i[-1]) + 1) if np.array_equal(i, np.arange(i[0], i[-1] + 1))
            else i for i in (self._biped.unactuated, self._biped.actuated))
        # Templates of the bounds l <= A x <= u: the rows and columns that no tick
        # changes (friction cones, the base's accelerations, the barrier's slack),
        # and what the others are when no joint is near a limit and every sole point
        # carries force (each tick then sets its own).
        lo, hi = np.full(nc, -_INF), np.full(nc, _INF)
        lo[self.rows_fric], hi[self.rows_fric] = -_INF, 0.0
        box = self.rows_box.start
        self._box_vdot_ac = box + self._biped.actuated
        self._box_r = np.arange(box + self.r0, box + self.s0)
        self._box_f0 = box + self.f0
        lo[self._box_r] = hi[self._box_r] = 0.0
        self._lo_template, self._hi_template = lo, hi

    def Fill(self, M: np.ndarray, h: np.ndarray, JcT: np.ndarray, M_ac: np.ndarray,
             JcT_ac: np.ndarray, h_ac: np.ndarray, Jt: np.ndarray, theta: float,
             thetadot: float, at_y: float, qj: np.ndarray, vj: np.ndarray,
             supports: Tuple[bool, ...]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, l, u) of one tick: A's dynamics, torque and barrier rows, and the bounds.

        Args:
            M, h: the mass matrix and the bias less gravity, M vdot + h = tau (N, N m).
            JcT: the sole points' [x, z] Jacobians, transposed, times m g; M_ac, JcT_ac,
                h_ac: their actuated rows.
            Jt: the trunk pitch rate's row of the Jacobian, at_y its bias (rad/s^2).
            theta, thetadot: the trunk pitch (rad) and rate (rad/s).
            qj, vj: the actuated joints' positions (rad) and velocities (rad/s).
            supports: (left, right) whether each foot supports.

        Returns:
            A (this object's matrix, overwritten by the next Fill), l, u.
        """
        p, nv, f0, r0 = self._p, self.nv, self.f0, self.r0
        A = self._A
        ub = self.unactuated_rows
        A[self.rows_dyn, :nv], A[self.rows_dyn, f0:r0] = M[ub], -JcT[ub]
        A[self.rows_tau, :nv], A[self.rows_tau, f0:r0] = M_ac, -JcT_ac
        A[self.row_trunk, :nv] = Jt
        # The bounds: constant rows and columns from the templates.
        lo, hi = self._lo_template.copy(), self._hi_template.copy()
        # The trunk barrier: thetaddot = Jt vdot + at between the braking curves'.
        a_b, tau = p.trunk_limit_deceleration_radps2, p.trunk_limit_time_constant_s
        d_hi = self._trunk_limits[1] - p.trunk_limit_margin_rad - theta
        d_lo = theta - self._trunk_limits[0] - p.trunk_limit_margin_rad
        rate_hi = math.copysign(math.sqrt(2.0 * a_b * abs(d_hi)), d_hi)
        rate_lo = -math.copysign(math.sqrt(2.0 * a_b * abs(d_lo)), d_lo)
        lo[self.row_trunk] = (rate_lo - thetadot) / tau - at_y
        hi[self.row_trunk] = (rate_hi - thetadot) / tau - at_y
        lo[self.rows_dyn] = hi[self.rows_dyn] = -h[ub]
        tau_max = self._tau_max
        lo[self.rows_tau], hi[self.rows_tau] = -tau_max - h_ac, tau_max - h_ac
        T = p.joint_limit_horizon_s
        near_lower = qj - self._biped.q_lower < p.joint_limit_margin_rad
        near_upper = self._biped.q_upper - qj < p.joint_limit_margin_rad
        if near_lower.any():
            vdot_lower = 2.0 * (self._biped.q_lower - qj - vj * T) / T**2
            lo[self._box_vdot_ac] = np.where(near_lower, vdot_lower, -_INF)
            hi[self._box_r] = np.where(near_lower, _INF, 0.0)
        if near_upper.any():
            vdot_upper = 2.0 * (self._biped.q_upper - qj - vj * T) / T**2
            hi[self._box_vdot_ac] = np.where(near_upper, vdot_upper, _INF)
            lo[self._box_r] = np.where(near_upper, -_INF, 0.0)
        # A support point's f_z >= 0 is its two friction rows' sum, and a point that
        # is no support has f = 0 and no friction rows: a bound that another row
        # implies would make the vertex f = 0 degenerate (three rows through one
        # point of the plane), which daqp can take for an infeasibility.
        fric = self.rows_fric.start
        for side in range(2):
            if not supports[side]:
                col = self._box_f0 + 4 * side
                lo[col:col + 4] = hi[col:col + 4] = 0.0
                hi[fric + 4 * side:fric + 4 * side + 4] = _INF
        return A, lo, hi
