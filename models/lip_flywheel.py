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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
        """Builds the matrices for intervals `dt` (s), each >= 0."""
        dt = np.asarray(dt, dtype=float)
        if dt.ndim != 1 or dt.size < 1 or np.any(dt < 0) or not np.all(np.isfinite(dt)):
            raise ValueError(f"dt must be a non-empty 1-D array of lengths >= 0, got {dt}")
        n = dt.size
        S = np.zeros((n, 3, 3))   # S[i] maps x0 to x_{i+1}
        U = np.zeros((n, 3, n))   # U[i] maps u to x_{i+1}
        Phi = np.eye(3)
        Gam = np.zeros((3, n))
        for i, d in enumerate(dt):
            A, B = transition(d)
            Phi = A @ Phi
            Gam = A @ Gam
            Gam[:, i] += B
            S[i], U[i] = Phi, Gam
        return PredictionMatrices(dt=dt, Sp=S[:, 0, :], Up=U[:, 0, :], Sv=S[:, 1, :],
                                  Uv=U[:, 1, :], Sa=S[:, 2, :], Ua=U[:, 2, :])

    @property
    def n(self) -> int:
        return self.dt.size


def cop_coefficients(body: BodyParameters):
    """(h / g, j / (m g)): z = c - (h/g) c'' - (j/(m g)) theta''  (8)."""
    return (body.com_height_m / body.gravity_mps2,
            body.trunk_inertia_kgm2 / (body.mass_kg * body.gravity_mps2))


def cop(com: np.ndarray, trunk: np.ndarray, body: BodyParameters):
    """The CoP (8) of CoM state(s) [c, c', c''] and trunk state(s) [th, th', th''] (m)."""
    kc, kt = cop_coefficients(body)
    com = np.asarray(com, float)
    trunk = np.asarray(trunk, float)
    return com[..., 0] - kc * com[..., 2] - kt * trunk[..., 2]


def cop_matrices(pm: PredictionMatrices, body: BodyParameters):
    """S_z (n x 6) and U_z (n x 2n) of (10)-(12): Z = S_z [c^; th^] + U_z [jc; jth]."""
    kc, kt = cop_coefficients(body)
    Sz = np.hstack([pm.Sp - kc * pm.Sa, -kt * pm.Sa])
    Uz = np.hstack([pm.Up - kc * pm.Ua, -kt * pm.Ua])
    return Sz, Uz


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
