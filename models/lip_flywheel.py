"""The LIP + flywheel model (1) and its prediction matrices (5)-(12).

Dynamics (1):  m h c'' + j theta'' = m g (c - z), so the CoP is (8):
    z = c - (h / g) c'' - (j / (m g)) theta''.

On the horizon, c and theta have a piecewise-constant third derivative (jerk) on
intervals of lengths dt_1..dt_n (any lengths: a uniform T as in the paper, or a grid
with the touch-down times inserted). With the state x = [p, p', p''], one interval of
length d and jerk u gives

    x+ = A(d) x + B(d) u,  A = [[1, d, d^2/2], [0, 1, d], [0, 0, 1]],
                            B = [d^3/6, d^2/2, d].

Stacking these gives, at the nodes 1..n, P = S_p x0 + U_p u, V = S_v x0 + U_v u,
Acc = S_a x0 + U_a u: the matrices of (5)-(7). U_* are lower triangular.

In x and y (docs/planner_3d.md), each horizontal axis is (1) with its own flywheel:
the trunk's pitch theta on x (inertia j about the hips' pitch axis) and its lean psi
on y (inertia j_r about the axis along x through the hips' mid-point; psi > 0 moves the
trunk's top to +y, a rotation of -psi about +x):

    j   theta'' = m g (c_x - z_x) - m h c_x'',    j_r psi'' = m g (c_y - z_y) - m h c_y''.

Both axes share the time grid, so one `PredictionMatrices` serves both, and the
per-axis code (`cop_coefficients`, `cop`, `cop_matrices`) takes the axis's flywheel
(`FlywheelAxis`); `cop_matrices_xy` stacks the two axes' blocks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.parameters import BodyParameters


def transition(d: float):
    """A(d) (3x3) and B(d) (3,) of one interval of length d (s) with constant jerk."""
    A = np.array([[1.0, d, d * d / 2], [0.0, 1.0, d], [0.0, 0.0, 1.0]])
    B = np.array([d**3 / 6, d * d / 2, d])
    return A, B


@dataclass
class PredictionMatrices:
    """S_p, U_p, S_v, U_v, S_a, U_a of (5)-(7) for a list of interval lengths.

    Attributes:
        dt: (n,) interval lengths (s).
        Sp, Sv, Sa: (n, 3) maps from the initial state [p, p', p''].
        Up, Uv, Ua: (n, n) maps from the jerks.
    """

    dt: np.ndarray
    Sp: np.ndarray
    Up: np.ndarray
    Sv: np.ndarray
    Uv: np.ndarray
    Sa: np.ndarray
    Ua: np.ndarray

    @staticmethod
    def build(dt) -> "PredictionMatrices":
        """Builds the matrices for intervals `dt` (s), each >= 0 (`node_maps` of
        their node times, nodes 1..n)."""
        dt = np.asarray(dt, dtype=float)
        if dt.ndim != 1 or dt.size < 1 or np.any(dt < 0) or not np.all(np.isfinite(dt)):
            raise ValueError(f"dt must be a non-empty 1-D array of lengths >= 0, got {dt}")
        S, U = node_maps(np.concatenate([[0.0], np.cumsum(dt)]), dt)
        return PredictionMatrices(dt=dt, Sp=S[0, 1:], Up=U[0, 1:], Sv=S[1, 1:],
                                  Uv=U[1, 1:], Sa=S[2, 1:], Ua=U[2, 1:])

    @property
    def n(self) -> int:
        return self.dt.size


def node_maps(node_times_s: np.ndarray, dt: Optional[np.ndarray] = None):
    """The prediction matrices (5)-(7) at every node 0..n of a grid, in closed form.

    With the jerk u_i constant on [tau_i, tau_{i+1}], the k-th derivative at node k'
    is S[k][k'] . x0 + U[k][k'] . u, where, for an interval i ending at or before
    tau_k' (a = tau_k' - tau_i, b = tau_k' - tau_{i+1} >= 0):

        U[0][k', i] = (a^3 - b^3) / 6 = dt_i (a^2 + a b + b^2) / 6,
        U[1][k', i] = (a^2 - b^2) / 2 = dt_i (a + b) / 2,        U[2][k', i] = dt_i,

    zero for a later interval, and S[k][k'] is the row k of A(tau_k') (`transition`).
    One vectorised evaluation, without the recursion of stacking (5)-(7).

    Args:
        node_times_s: (n + 1,) node times from 0 (s), non-decreasing.
        dt: their differences (s), if already at hand.

    Returns:
        S (3, n + 1, 3) and U (3, n + 1, n).
    """
    tau = np.asarray(node_times_s, float)
    if dt is None:
        dt = np.diff(tau)
    a = tau[:, None] - tau[None, :-1]
    b = tau[:, None] - tau[None, 1:]
    done = np.arange(tau.size)[:, None] > np.arange(dt.size)[None, :]  # i ends by k'
    a, b = np.where(done, a, 0.0), np.where(done, np.maximum(b, 0.0), 0.0)
    U = np.empty((3, tau.size, dt.size))
    U[2] = np.where(done, dt, 0.0)
    U[1] = U[2] * (a + b) / 2
    U[0] = U[2] * (a * a + a * b + b * b) / 6
    S = np.zeros((3, tau.size, 3))
    S[0, :, 0] = 1.0
    S[0, :, 1] = S[1, :, 2] = tau
    S[0, :, 2] = tau * tau / 2
    S[1, :, 1] = S[2, :, 2] = 1.0
    return S, U


AXES = ("x", "y")
"""The horizontal axes: x (sagittal, the trunk's pitch) and y (lateral, its lean)."""


@dataclass(frozen=True)
class FlywheelAxis:
    """The flywheel of one horizontal axis: its inertia and the bounds (13)-(14).

    Attributes:
        axis: "x" (the trunk's pitch theta) or "y" (its lean psi).
        inertia_kgm2: the flywheel's inertia (kg m^2): j about the hips' pitch axis, or
            j_r about the lean axis (along x through the hips' mid-point).
        angle_min_rad, angle_max_rad: the angle's bounds (13) (rad).
        torque_max_Nm: the bound (14) on |inertia x angle''| (N m).
    """

    axis: str
    inertia_kgm2: float
    angle_min_rad: float
    angle_max_rad: float
    torque_max_Nm: float

    @staticmethod
    def of(body: BodyParameters, axis: str = "x") -> "FlywheelAxis":
        """The flywheel of `body` on `axis` ("x": Table I's pitch; "y": the lean)."""
        if axis == "x":
            return FlywheelAxis("x", body.trunk_inertia_kgm2, body.theta_min_rad,
                                body.theta_max_rad, body.hip_torque_max_Nm)
        if axis == "y":
            return FlywheelAxis("y", body.trunk_roll_inertia_kgm2,
                                -body.trunk_roll_max_rad, body.trunk_roll_max_rad,
                                body.hip_roll_torque_max_Nm)
        raise ParameterError(f"axis = {axis!r} is not allowed: axis must be one of {AXES}.")


def cop_coefficients(body: BodyParameters, axis: str = "x"):
    """(h / g, j / (m g)) of `axis`: z = c - (h/g) c'' - (j/(m g)) theta''  (8), with
    j the axis's flywheel inertia (`FlywheelAxis.of`)."""
    j = FlywheelAxis.of(body, axis).inertia_kgm2
    return (body.com_height_m / body.gravity_mps2,
            j / (body.mass_kg * body.gravity_mps2))


def cop(com: np.ndarray, trunk: np.ndarray, body: BodyParameters, axis: str = "x"):
    """The CoP (8) on `axis` of CoM state(s) [c, c', c''] and flywheel state(s)
    [th, th', th''] of that axis (m)."""
    kc, kt = cop_coefficients(body, axis)
    com = np.asarray(com, float)
    trunk = np.asarray(trunk, float)
    return com[..., 0] - kc * com[..., 2] - kt * trunk[..., 2]


def cop_matrices(pm: PredictionMatrices, body: BodyParameters, axis: str = "x"):
    """S_z (n x 6) and U_z (n x 2n) of (10)-(12) on `axis`: Z = S_z [c^; th^] +
    U_z [jc; jth], with c and th that axis's CoM and flywheel."""
    kc, kt = cop_coefficients(body, axis)
    Sz = np.hstack([pm.Sp - kc * pm.Sa, -kt * pm.Sa])
    Uz = np.hstack([pm.Up - kc * pm.Ua, -kt * pm.Ua])
    return Sz, Uz


def cop_matrices_xy(pm: PredictionMatrices, body: BodyParameters):
    """S_z (2n x 12) and U_z (2n x 4n) of both axes: [Z_x; Z_y] = S_z x0 + U_z u with
    x0 = [c_x^; th^; c_y^; psi^] (each [p, p', p'']) and u = [jc_x; jth; jc_y; jpsi]
    (each n jerks). Block diagonal: the axes are coupled only through the supports and
    the shared durations, never through (1)."""
    blocks = [cop_matrices(pm, body, a) for a in AXES]
    n = pm.n
    Sz, Uz = np.zeros((2 * n, 12)), np.zeros((2 * n, 4 * n))
    for k, (S, U) in enumerate(blocks):
        Sz[k * n:(k + 1) * n, 6 * k:6 * (k + 1)] = S
        Uz[k * n:(k + 1) * n, 2 * n * k:2 * n * (k + 1)] = U
    return Sz, Uz


def flywheel_torque(trunk: np.ndarray, body: BodyParameters, axis: str = "x"):
    """The hip torque j theta'' (x) or j_r psi'' (y) of flywheel state(s) (N m)."""
    return FlywheelAxis.of(body, axis).inertia_kgm2 * np.asarray(trunk, float)[..., 2]


def integrate(x0: np.ndarray, jerk: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """States at nodes 0..n of the piecewise-constant-jerk motion, by recursion.

    An independent (non-matrix) evaluation, used to check the prediction matrices.
    """
    xs = [np.asarray(x0, float)]
    for u, d in zip(jerk, dt):
        A, B = transition(d)
        xs.append(A @ xs[-1] + B * u)
    return np.array(xs)


def lip_com_acceleration(c: float, z: float, trunk_torque: float, push_force: float,
                         body: BodyParameters) -> float:
    """c'' of (1) with a horizontal force applied at the CoM height (m/s^2).

    Moments about the CoP: m h c'' + tau = m g (c - z) + F h, with tau = j theta''.
    """
    m, h, g = body.mass_kg, body.com_height_m, body.gravity_mps2
    return (m * g * (c - z) - trunk_torque + push_force * h) / (m * h)


def capture_point(c: float, cdot: float, body: BodyParameters) -> float:
    """The instantaneous capture point c + c'/omega of the LIP (m)."""
    return c + cdot / body.omega
