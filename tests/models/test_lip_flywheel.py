"""The LIP + flywheel model (1), its CoP (8) and prediction matrices (5)-(12)."""

import numpy as np
import pytest

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.lip_flywheel import (FlywheelAxis, PredictionMatrices,
                                             capture_point, cop, cop_matrices,
                                             cop_matrices_xy, flywheel_torque, integrate,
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


GRIDS_3D = [np.full(12, 0.05), np.array([0.05, 0.03, 0.02, 0.05, 0.0, 0.07, 0.05])]


@pytest.mark.parametrize("dt", GRIDS_3D)
def test_3d_cop_matrices_satisfy_the_momentum_balance(dt):
    """In x and y, Z = S_z x0 + U_z u (`cop_matrices_xy`) at every node equals the CoP
    that makes the flywheels' angular momentum L = (-j_r psi', j theta', 0) change by
    the ground force's moment about the CoM, dL/dt = (z - c) x m (c'' + g e_z), with
    c, theta, psi from a step-by-step integration of the jerks (roll inertia != pitch
    inertia here, so mixing the axes' flywheels fails)."""
    body = BodyParameters(trunk_roll_inertia_kgm2=5.0)
    rng = np.random.default_rng(3)
    n = dt.size
    x0, u = rng.normal(size=12), rng.normal(size=4 * n) * 10
    Sz, Uz = cop_matrices_xy(PredictionMatrices.build(dt), body)
    Z = Sz @ x0 + Uz @ u
    cx, th, cy, psi = (integrate(x0[3 * k:3 * k + 3], u[n * k:n * (k + 1)], dt)[1:]
                       for k in range(4))
    m, h, g = body.mass_kg, body.com_height_m, body.gravity_mps2
    c = np.stack([cx[:, 0], cy[:, 0], np.full(n, h)], axis=1)
    f = m * np.stack([cx[:, 2], cy[:, 2], np.full(n, g)], axis=1)
    z = np.stack([Z[:n], Z[n:], np.zeros(n)], axis=1)
    Ldot = np.stack([-body.trunk_roll_inertia_kgm2 * psi[:, 2],
                     body.trunk_inertia_kgm2 * th[:, 2]], axis=1)
    np.testing.assert_allclose(np.cross(z - c, f)[:, :2], Ldot, atol=1e-8)
    np.testing.assert_allclose(Z[:n], cop(cx, th, body, "x"), atol=1e-12)
    np.testing.assert_allclose(Z[n:], cop(cy, psi, body, "y"), atol=1e-12)


def test_sagittal_input_leaves_y_at_rest():
    """A purely sagittal input (x state and jerks only) gives a lateral CoP of exactly
    zero at every node, and the lateral CoM and lean stay at rest (zero lean torque)."""
    dt = GRIDS_3D[1]
    n = dt.size
    rng = np.random.default_rng(4)
    x0, u = np.zeros(12), np.zeros(4 * n)
    x0[:6], u[:2 * n] = rng.normal(size=6), rng.normal(size=2 * n) * 10
    Sz, Uz = cop_matrices_xy(PredictionMatrices.build(dt), B)
    Z = Sz @ x0 + Uz @ u
    assert np.all(Z[n:] == 0.0) and np.any(Z[:n] != 0.0)
    cy, psi = integrate(x0[6:9], u[2 * n:3 * n], dt), integrate(x0[9:], u[3 * n:], dt)
    assert np.all(cy == 0.0) and np.all(psi == 0.0)
    assert np.all(flywheel_torque(psi, B, "y") == 0.0)


@pytest.mark.parametrize("dt", GRIDS_3D)
def test_sagittal_matrices_are_bit_identical(dt):
    """The x block of the 3D matrices, and `cop_matrices` of a body whose lateral
    fields all differ from the defaults, equal bit for bit the sagittal matrices (10)-
    (12) written out from h, g, j and m: the lateral axis changes no sagittal number."""
    pm = PredictionMatrices.build(dt)
    kc = B.com_height_m / B.gravity_mps2
    kt = B.trunk_inertia_kgm2 / (B.mass_kg * B.gravity_mps2)
    Sz0 = np.hstack([pm.Sp - kc * pm.Sa, -kt * pm.Sa])
    Uz0 = np.hstack([pm.Up - kc * pm.Ua, -kt * pm.Ua])
    other = BodyParameters(foot_width_m=0.12, hip_width_m=0.3, trunk_roll_inertia_kgm2=3.0,
                           trunk_roll_max_rad=0.2, hip_roll_torque_max_Nm=90.0)
    for body in (B, other):
        Sz, Uz = cop_matrices(pm, body)
        assert np.array_equal(Sz, Sz0) and np.array_equal(Uz, Uz0)
        Sxy, Uxy = cop_matrices_xy(pm, body)
        assert np.array_equal(Sxy[:pm.n, :6], Sz0) and np.array_equal(Uxy[:pm.n, :2 * pm.n],
                                                                      Uz0)


def test_lateral_axis_uses_its_own_flywheel():
    """`FlywheelAxis.of` gives x Table I's pitch (j, [theta_min, theta_max], tau_max)
    and y the lean (j_r, [-psi_max, psi_max], tau_r,max); the y block of the matrices
    is the x code run with j_r (the y block of a body with j_r = j equals the x block)."""
    x, y = FlywheelAxis.of(B, "x"), FlywheelAxis.of(B, "y")
    assert (x.inertia_kgm2, x.angle_min_rad, x.angle_max_rad, x.torque_max_Nm) == \
        (8.0, B.theta_min_rad, B.theta_max_rad, 190.0)
    assert (y.inertia_kgm2, y.angle_min_rad, y.angle_max_rad, y.torque_max_Nm) == \
        (8.0, -B.trunk_roll_max_rad, B.trunk_roll_max_rad, 150.0)
    pm = PredictionMatrices.build(np.full(5, 0.05))
    Sxy, Uxy = cop_matrices_xy(pm, B)
    assert np.array_equal(Sxy[5:, 6:], Sxy[:5, :6]) and np.array_equal(Uxy[5:, 10:],
                                                                       Uxy[:5, :10])
    assert not Sxy[:5, 6:].any() and not Sxy[5:, :6].any()
    assert not Uxy[:5, 10:].any() and not Uxy[5:, :10].any()
    light = BodyParameters(trunk_roll_inertia_kgm2=2.0)
    Sy, _ = cop_matrices(pm, light, "y")
    np.testing.assert_allclose(Sy[:, 3:], -2.0 / (B.mass_kg * B.gravity_mps2) * pm.Sa,
                               rtol=1e-15)
    assert flywheel_torque([0.0, 0.0, 3.0], light, "y") == pytest.approx(6.0)


def test_unknown_axis_is_refused():
    """An axis other than "x" or "y" raises ParameterError naming axis."""
    with pytest.raises(ParameterError, match="axis"):
        FlywheelAxis.of(B, "z")
    with pytest.raises(ParameterError, match="axis"):
        cop_matrices(PredictionMatrices.build([0.05]), B, "z")


def test_lean_convention():
    """psi > 0 is a rotation of -psi about +x: it moves the trunk's top (0, 0, 1) to +y,
    and its angular velocity (from R' R^T, a finite difference) is -psi' e_x, so the
    lean's angular momentum is L_x = -j_r psi', the sign `cop_matrices_xy`'s momentum
    balance uses."""
    def R(psi):
        c, s = np.cos(-psi), np.sin(-psi)
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    psi, rate, h = 0.3, 0.7, 1e-6
    assert (R(psi) @ [0, 0, 1])[1] > 0
    W = (R(psi + rate * h) - R(psi - rate * h)) / (2 * h) @ R(psi).T
    np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], [-rate, 0, 0], atol=1e-8)
