"""The footstep constraints in x and y: reach polygon, legs' clearance, no cross-over."""

import math

import numpy as np
import pytest

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.parameters import BodyParameters
from balance_mpc.systems.planner.footstep_limits import (LEG_CLEARANCE_M, FootstepLimits,
                                                         footstep_rows, lateral_rows,
                                                         reach_rows)

B = BodyParameters()
LIM = FootstepLimits.of(B)


def _ok(A, b, x, tol=1e-12):
    return np.all(np.atleast_2d(x) @ A.T <= b + tol, axis=-1)


def test_limits_of_the_body():
    """l_max of (15), the hips 0.084 m either side of the CoM, and d_min = foot width +
    the clearance (0.1168 m), with an octagon by default."""
    assert (LIM.reach_m, LIM.hip_offset_m, LIM.reach_polygon_sides) == (0.5, 0.084, 8)
    assert LIM.min_lateral_distance_m == pytest.approx(0.0968 + LEG_CLEARANCE_M)


@pytest.mark.parametrize("side, s", [("left", 1.0), ("right", -1.0)])
@pytest.mark.parametrize("sides", [4, 8, 16])
def test_reach_polygon_is_inside_the_reach_circle(side, s, sides):
    """Every landing the reach rows admit is within l_max of the stepping leg's hip
    (c + s o e_y); straight ahead, behind and to either side of the hip the polygon
    reaches l_max exactly (the sagittal reach (15) along x); and the polygon covers the
    inscribed N-gon's share of the disc, N sin(2 pi / N) / (2 pi)."""
    lim = FootstepLimits(0.5, 0.084, 0.1, sides)
    Af, Ac, b = reach_rows(lim, side)
    rng = np.random.default_rng(sides)
    c = rng.uniform(-1, 1, size=2)
    hip = c + [0.0, s * 0.084]
    f = hip + rng.uniform(-0.6, 0.6, size=(40000, 2))
    ok = _ok(np.hstack([Af, Ac]), b, np.hstack([f, np.tile(c, (len(f), 1))]))
    assert np.all(np.linalg.norm(f[ok] - hip, axis=1) <= 0.5 + 1e-12)
    for e in ([1, 0], [-1, 0], [0, 1], [0, -1]):
        at, beyond = hip + 0.5 * np.array(e), hip + 0.5001 * np.array(e)
        assert _ok(Af, b - Ac @ c, at) and not _ok(Af, b - Ac @ c, beyond)
    share = ok.mean() * 1.2**2 / (math.pi * 0.25)
    assert share == pytest.approx(sides * math.sin(2 * math.pi / sides) / (2 * math.pi),
                                  abs=0.02)


@pytest.mark.parametrize("side, s", [("left", 1.0), ("right", -1.0)])
def test_lateral_row_forbids_cross_over_and_collision(side, s):
    """The stepping foot lands at least d_min on its own side of the other foot: a
    landing at s d_min is admitted, s (d_min - 1 mm) and any crossed landing are not,
    whatever the feet's x."""
    Af, Ag, b = lateral_rows(LIM, side)
    g = np.array([0.2, -0.3])
    A = np.hstack([Af, Ag])
    d = LIM.min_lateral_distance_m
    for fx in (-0.4, 0.2, 0.6):
        assert _ok(A, b, np.r_[fx, g[1] + s * d, g])
        assert not _ok(A, b, np.r_[fx, g[1] + s * (d - 1e-3), g])
        assert not _ok(A, b, np.r_[fx, g[1] - s * 0.2, g])


def test_sagittal_step_keeps_the_sagittal_reach():
    """A foot landing at its hip's y (feet a hip width apart, CoM centred) has the
    sagittal range [c_x - l_max, c_x + l_max] in x: the 3D rows add nothing to (15)
    for a sagittal step."""
    A, b = footstep_rows(LIM, "left")
    c, g = np.array([0.1, 0.0]), np.array([0.0, -0.084])
    for fx, admitted in ((0.6, True), (-0.4, True), (0.6001, False), (-0.4001, False)):
        assert _ok(A, b, np.r_[fx, 0.084, c, g]) == admitted


def test_footstep_rows_stack_both_constraints():
    """`footstep_rows` on [f; c; g] is the reach rows (zero on g) over the lateral row
    (zero on c)."""
    A, b = footstep_rows(LIM, "right")
    Rf, Rc, rb = reach_rows(LIM, "right")
    Lf, Lg, lb = lateral_rows(LIM, "right")
    n = LIM.reach_polygon_sides
    assert A.shape == (n + 1, 6)
    assert np.array_equal(A[:n, :2], Rf) and np.array_equal(A[:n, 2:4], Rc)
    assert not A[:n, 4:].any() and not A[n:, 2:4].any()
    assert np.array_equal(A[n:, :2], Lf) and np.array_equal(A[n:, 4:], Lg)
    assert np.array_equal(b, np.r_[rb, lb])


@pytest.mark.parametrize("make, field", [
    (lambda: FootstepLimits(-0.5, 0.084, 0.1), "reach_m"),
    (lambda: FootstepLimits(0.5, -0.01, 0.1), "hip_offset_m"),
    (lambda: FootstepLimits(0.5, 0.084, -0.1), "min_lateral_distance_m"),
    (lambda: FootstepLimits(0.5, 0.084, 0.6), "min_lateral_distance_m"),
    (lambda: FootstepLimits(0.5, 0.084, 0.1, 6), "reach_polygon_sides"),
    (lambda: FootstepLimits(0.5, 0.084, 0.1, 8.0), "reach_polygon_sides"),
    (lambda: FootstepLimits.of(BodyParameters(hip_width_m=-0.2)), "hip_width_m"),
    (lambda: reach_rows(LIM, "middle"), "side"),
    (lambda: lateral_rows(LIM, "L"), "side"),
])
def test_bad_input_names_the_field(make, field):
    """Bad limits and sides raise ParameterError naming the field and what is
    allowed."""
    with pytest.raises(ParameterError) as e:
        make()
    assert field in str(e.value) and "must be" in str(e.value)
