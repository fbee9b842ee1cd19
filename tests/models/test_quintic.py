"""Tests of the quintic maths of section II-C (models/quintic.py)."""

import numpy as np
import pytest

from balance_mpc.models.quintic import (
    GAUSS_FRACTIONS, GAUSS_WEIGHTS, PEAK_FRACTIONS, acceleration_energy_map,
    acceleration_map, evaluate, evaluate_state, quintic_coefficients)

# (p0, v0, a0, pf, D): a rest-to-rest step, and swings caught mid-flight.
CASES = [
    (0.0, 0.0, 0.0, 0.3, 0.3),
    (0.1, 1.2, -8.0, 0.45, 0.17),
    (-0.2, -0.5, 20.0, -0.1, 0.6),
]


@pytest.mark.parametrize("p0, v0, a0, pf, D", CASES)
def test_boundary_conditions(p0, v0, a0, pf, D):
    """The polynomial starts at (p0, v0, a0) and ends at (pf, 0, 0) at t = D."""
    c = quintic_coefficients(p0, v0, a0, pf, D)
    np.testing.assert_allclose([evaluate(c, 0.0, d) for d in range(3)], [p0, v0, a0],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose([evaluate(c, D, d) for d in range(3)], [pf, 0.0, 0.0],
                               rtol=0, atol=1e-9)


def test_boundary_conditions_with_end_velocity_and_acceleration():
    """With vf and af given, the end state is (pf, vf, af)."""
    c = quintic_coefficients(0.1, 0.2, 0.3, 0.5, 0.4, vf=-0.7, af=2.5)
    np.testing.assert_allclose([evaluate(c, 0.4, d) for d in range(3)], [0.5, -0.7, 2.5],
                               rtol=0, atol=1e-9)


@pytest.mark.parametrize("duration", [0.0, -0.1, float("nan")])
def test_non_positive_duration_is_refused(duration):
    """A duration that is not > 0 raises ValueError."""
    with pytest.raises(ValueError, match="duration"):
        quintic_coefficients(0.0, 0.0, 0.0, 1.0, duration)


@pytest.mark.parametrize("p0, v0, a0, pf, D", CASES)
def test_acceleration_map_matches_finite_difference(p0, v0, a0, pf, D):
    """acceleration_map(s, D) . [p0, v0, a0, pf] equals a central second difference of
    evaluate() at t = s D, over the whole swing."""
    c = quintic_coefficients(p0, v0, a0, pf, D)
    s = np.linspace(0.0, 1.0, 11)
    t, h = s * D, 1e-4 * D
    finite_difference = (evaluate(c, t + h) - 2 * evaluate(c, t)
                         + evaluate(c, t - h)) / h**2
    mapped = acceleration_map(s, D) @ np.array([p0, v0, a0, pf])
    scale = np.max(np.abs(mapped))
    np.testing.assert_allclose(mapped, finite_difference, rtol=0, atol=1e-5 * scale)


def test_acceleration_energy_of_a_rest_to_rest_step():
    """For a rest-to-rest step of length L in D, the energy map gives
    integral x''^2 dt = 120/7 L^2 / D^3."""
    L, D = 0.3, 0.25
    R = acceleration_energy_map(D)
    energy = np.sum((R @ np.array([0.0, 0.0, 0.0, L])) ** 2)
    assert energy == pytest.approx(120 / 7 * L**2 / D**3, rel=1e-12)


@pytest.mark.parametrize("p0, v0, a0, pf, D", CASES)
def test_acceleration_energy_matches_a_fine_integral(p0, v0, a0, pf, D):
    """|R . [p0, v0, a0, pf]|^2 equals integral_0^D x''(t)^2 dt computed by the
    midpoint rule on 20000 intervals of evaluate()'s second derivative."""
    c = quintic_coefficients(p0, v0, a0, pf, D)
    n = 20000
    t = (np.arange(n) + 0.5) * D / n
    integral = np.sum(evaluate(c, t, 2) ** 2) * D / n
    energy = np.sum((acceleration_energy_map(D) @ np.array([p0, v0, a0, pf])) ** 2)
    assert energy == pytest.approx(integral, rel=1e-7)


def test_gauss_rule_is_a_rule_on_the_unit_interval():
    """The Gauss-Legendre fractions lie in (0, 1) and the weights sum to 1."""
    assert np.all((GAUSS_FRACTIONS > 0) & (GAUSS_FRACTIONS < 1))
    assert np.sum(GAUSS_WEIGHTS) == pytest.approx(1.0, rel=1e-14)


def test_peak_fractions_hold_the_true_acceleration_peaks():
    """PEAK_FRACTIONS spans [0, 1] and holds the two fractions where a rest-to-rest
    quintic's |x''| peaks: there the jerk vanishes, and no point of a fine grid has a
    larger |x''|."""
    assert PEAK_FRACTIONS[0] == 0.0 and PEAK_FRACTIONS[-1] == 1.0
    assert np.all(np.diff(PEAK_FRACTIONS) > 0)
    L, D = 0.3, 0.3
    c = quintic_coefficients(0.0, 0.0, 0.0, L, D)
    s_fine = np.linspace(0.0, 1.0, 200001)
    acceleration = evaluate(c, s_fine * D, 2)
    peaks = [s_fine[np.argmax(acceleration)], s_fine[np.argmin(acceleration)]]
    for s_peak in peaks:
        nearest = PEAK_FRACTIONS[np.argmin(np.abs(PEAK_FRACTIONS - s_peak))]
        assert nearest == pytest.approx(s_peak, abs=1e-5)
        assert abs(evaluate(c, nearest * D, 3)) < 1e-9 * L / D**3
        assert abs(evaluate(c, nearest * D, 2)) == pytest.approx(
            np.max(np.abs(acceleration)), rel=1e-9)


def test_evaluate_state_is_evaluate_in_plain_floats():
    """evaluate_state (the swing foot's per-tick path) gives exactly evaluate's numbers
    for the value and the first two derivatives: the same operations in the same
    order, so the closed loop does not depend on which is called."""
    rng = np.random.default_rng(3)
    for _ in range(2000):
        p0, v0, a0, pf = rng.uniform(-1, 1, 4) * [0.5, 2.0, 30.0, 0.5]
        D = rng.uniform(0.05, 0.8)
        c = quintic_coefficients(p0, v0, a0, pf, D)
        t = rng.uniform(0.0, D)
        assert evaluate_state(c, t) == tuple(float(evaluate(c, t, d)) for d in range(3))
