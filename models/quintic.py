"""Fifth-degree polynomials between two position/velocity/acceleration states.

Section II-C of the paper interpolates the swing foot with a quintic from its current
position, velocity and acceleration (p0, v0, a0) to its landing point pf with zero
velocity and acceleration, over the time D left in the swing. For fixed D, every
derivative of that polynomial at a time t is linear in (p0, v0, a0, pf). That is what
lets the planner put the swing foot's acceleration into a QP, in the cost (21) and in
the bound (16).
"""

from __future__ import annotations

import numpy as np


def quintic_coefficients(p0: float, v0: float, a0: float, pf: float, duration: float,
                         vf: float = 0.0, af: float = 0.0) -> np.ndarray:
    """Coefficients c[0..5] of x(t) = sum c_i t^i meeting both boundary states.

    Args:
        p0, v0, a0: position (m), velocity (m/s), acceleration (m/s^2) at t = 0.
        pf, vf, af: the same at t = duration.
        duration: D > 0 (s).

    Returns:
        The six coefficients, lowest degree first.
    """
    D = float(duration)
    if not D > 0:
        raise ValueError(f"duration = {duration!r} must be > 0")
    c0, c1, c2 = p0, v0, 0.5 * a0
    # The remaining three solve the end conditions; closed form of the 3x3 system.
    dp = pf - (c0 + c1 * D + c2 * D**2)
    dv = vf - (c1 + 2 * c2 * D)
    da = af - 2 * c2
    c3 = (10 * dp - 4 * dv * D + 0.5 * da * D**2) / D**3
    c4 = (-15 * dp + 7 * dv * D - da * D**2) / D**4
    c5 = (6 * dp - 3 * dv * D + 0.5 * da * D**2) / D**5
    return np.array([c0, c1, c2, c3, c4, c5])


def evaluate(coefficients: np.ndarray, t, derivative: int = 0):
    """The `derivative`-th derivative of the polynomial at t (scalar or array)."""
    c = np.polynomial.polynomial.polyder(np.asarray(coefficients, float), derivative) \
        if derivative else np.asarray(coefficients, float)
    return np.polynomial.polynomial.polyval(t, c)


def evaluate_state(coefficients, t: float):
    """(value, first, second derivative) of the polynomial at one time t, as floats:
    `evaluate(coefficients, t, d)` for d = 0, 1, 2, the same numbers (numpy's polyder
    coefficients and polyval's Horner order, in plain floats), without numpy's
    per-call cost: for a swing foot evaluated at every control tick."""
    c0 = [float(c) for c in coefficients]
    c1 = [j * c0[j] for j in range(1, len(c0))]
    c2 = [j * c1[j] for j in range(1, len(c1))]
    return _horner(c0, t), _horner(c1, t), _horner(c2, t)


def _horner(coefficients, t: float) -> float:
    """The polynomial (coefficients lowest degree first) at t, by Horner's rule in the
    order of numpy.polynomial.polynomial.polyval."""
    value = coefficients[-1]
    for c in coefficients[-2::-1]:
        value = c + value * t
    return float(value)


def acceleration_map(s, duration: float) -> np.ndarray:
    """Rows g(t) with x''(t) = g(t) . [p0, v0, a0, pf] for a rest landing (vf = af = 0).

    Args:
        s: fraction(s) t / D of the swing in [0, 1].
        duration: D > 0 (s).

    Returns:
        Array of shape (len(s), 4).
    """
    s = np.atleast_1d(np.asarray(s, float))
    D = float(duration)
    # x''(sD) of quintic_coefficients, collected by boundary value (closed form):
    # p0 and pf enter through dp = pf - p0 - v0 D - a0 D^2 / 2, v0 through dv, a0 also
    # through 2 c2 and da.
    s2, s3 = s * s, s * s * s
    k_dp = (60 * s - 180 * s2 + 120 * s3) / D**2          # d x'' / d dp
    k_dv = (-24 * s + 84 * s2 - 60 * s3) / D              # d x'' / d dv
    k_da = (3 * s - 12 * s2 + 10 * s3)                    # d x'' / d da
    rows = np.empty((s.size, 4))
    rows[:, 0] = -k_dp
    rows[:, 3] = k_dp
    rows[:, 1] = -k_dp * D - k_dv
    rows[:, 2] = 1.0 - k_dp * D * D / 2 - k_dv * D - k_da
    return rows


# Gauss-Legendre nodes and weights on [0, 1]: 4 points integrate degree 7 exactly, and
# the squared acceleration of a quintic is of degree 6.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)
GAUSS_FRACTIONS = 0.5 * (_GL_X + 1.0)
GAUSS_WEIGHTS = 0.5 * _GL_W


def acceleration_energy_map(duration: float) -> np.ndarray:
    """Rows R with integral_0^D x''(t)^2 dt = |R . [p0, v0, a0, pf]|^2 (rest landing).

    The integral is exact (Gauss-Legendre quadrature of the degree-6 integrand).
    For a rest-to-rest step of length L it equals 120/7 L^2 / D^3.
    """
    g = acceleration_map(GAUSS_FRACTIONS, duration)
    return np.sqrt(GAUSS_WEIGHTS * duration)[:, None] * g


PEAK_FRACTIONS = np.unique(np.concatenate([
    np.linspace(0.0, 1.0, 9), [0.5 - np.sqrt(3) / 6, 0.5 + np.sqrt(3) / 6]]))
"""Fractions of a swing where the bound (16) is imposed: a uniform grid plus the two
acceleration peaks of a rest-to-rest quintic (s = 1/2 -+ sqrt(3)/6)."""
