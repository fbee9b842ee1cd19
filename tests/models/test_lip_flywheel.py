"""The LIP + flywheel model (1), its CoP (8) and prediction matrices (5)-(12)."""

import numpy as np
import pytest

from balance_mpc.models.lip_flywheel import (PredictionMatrices, capture_point, cop,
                                             cop_matrices, integrate,
                                             lip_com_acceleration)
from balance_mpc.models.parameters import BodyParameters

B = BodyParameters()


@pytest.mark.parametrize("dt", [np.full(20, 0.05),
                                np.array([0.05, 0.03, 0.02, 0.05, 0.0, 0.07, 0.05])])
def test_prediction_matrices_match_recursion(dt):
    """(5)-(7) for uniform and non-uniform (even zero-length) intervals equal an
    independent step-by-step integration of the piecewise-constant jerk."""
    rng = np.random.default_rng(0)
    x0, jerk = rng.normal(size=3), rng.normal(size=dt.size) * 10
    pm = PredictionMatrices.build(dt)
    xs = integrate(x0, jerk, dt)[1:]
    np.testing.assert_allclose(pm.Sp @ x0 + pm.Up @ jerk, xs[:, 0], atol=1e-12)
    np.testing.assert_allclose(pm.Sv @ x0 + pm.Uv @ jerk, xs[:, 1], atol=1e-12)
    np.testing.assert_allclose(pm.Sa @ x0 + pm.Ua @ jerk, xs[:, 2], atol=1e-12)
    assert np.allclose(np.triu(pm.Up, 1), 0)  # causal


def test_integration_against_polynomial():
    """A constant jerk j from rest gives x = j t^3 / 6 (hand-checkable)."""
    xs = integrate([0, 0, 0], [6.0] * 4, [0.25] * 4)
    np.testing.assert_allclose(xs[-1], [1.0, 3.0, 6.0])


def test_cop_matrices_and_dynamics():
    """Z from (10)-(12) equals (8) at the nodes, and (8) satisfies (1):
    m h c'' + j theta'' = m g (c - z)."""
    rng = np.random.default_rng(1)
    dt = np.full(10, 0.05)
    c0, t0 = rng.normal(size=3), rng.normal(size=3)
    jc, jt = rng.normal(size=10), rng.normal(size=10)
    pm = PredictionMatrices.build(dt)
    Sz, Uz = cop_matrices(pm, B)
    Z = Sz @ np.concatenate([c0, t0]) + Uz @ np.concatenate([jc, jt])
    C, Th = integrate(c0, jc, dt)[1:], integrate(t0, jt, dt)[1:]
    z = cop(C, Th, B)
    np.testing.assert_allclose(Z, z, atol=1e-12)
    m, h, g, j = B.mass_kg, B.com_height_m, B.gravity_mps2, B.trunk_inertia_kgm2
    np.testing.assert_allclose(m * h * C[:, 2] + j * Th[:, 2], m * g * (C[:, 0] - z),
                               atol=1e-9)


def test_capture_point_is_the_rest_point():
    """With the CoP held at the capture point c + c'/omega, the LIP comes to rest over
    it: the closed-form solution c(t) - z = (c0 - z) e^{-omega t} (no divergence)."""
    c0, v0 = 0.0, 0.4
    z = capture_point(c0, v0, B)
    w = B.omega
    t = np.linspace(0, 3, 7)
    c = z + (c0 - z) * np.exp(-w * t)
    v = -w * (c0 - z) * np.exp(-w * t)
    assert v[0] == pytest.approx(v0)
    a = np.gradient(v, t[1] - t[0])  # rough; exact check below
    exact = np.array([lip_com_acceleration(ci, z, 0.0, 0.0, B) for ci in c])
    np.testing.assert_allclose(exact, w * w * (c - z), rtol=1e-12)
    assert abs(c[-1] - z) < 1e-4 * z and np.all(np.sign(a[:3]) <= 0)


def test_push_adds_force_over_mass():
    """A horizontal force F at the CoM adds F / m to c'' (moments about the CoP)."""
    base = lip_com_acceleration(0.1, 0.05, 3.0, 0.0, B)
    assert lip_com_acceleration(0.1, 0.05, 3.0, 100.0, B) - base == \
        pytest.approx(100.0 / B.mass_kg)


def test_bad_intervals_are_refused():
    """Negative or empty interval lists raise ValueError naming dt."""
    with pytest.raises(ValueError, match="dt"):
        PredictionMatrices.build([0.05, -0.01])
    with pytest.raises(ValueError, match="dt"):
        PredictionMatrices.build([])
