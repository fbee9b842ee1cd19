"""The support polygon in the plane: single support, the exact double-support hull,
and the load-share rectangle that the planner uses in its place."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.parameters import BodyParameters
from balance_mpc.systems.planner.support_polygon import (Sole, contains, convex_hull,
                                                         exact_double_support,
                                                         linear_load_share,
                                                         load_share_coverage,
                                                         load_share_rows, polygon_area,
                                                         single_support_rows)

B = BodyParameters()
SOLE = Sole.of(B)


def _random_feet(rng, k):
    """k foot pairs: b anywhere within 0.6 m x 0.4 m of a (overlapping feet too)."""
    a = rng.uniform(-0.5, 0.5, size=(k, 2))
    return a, a + np.stack([rng.uniform(-0.6, 0.6, k), rng.uniform(-0.4, 0.4, k)], 1)


def test_sole_of_the_body():
    """The sole spans the foot length about the ankle (heel 0.067 m behind it, toe
    0.201 m ahead) and the foot width, centred in y."""
    assert (SOLE.heel_m, SOLE.toe_m, SOLE.width_m) == (-0.067, 0.201, 0.0968)
    np.testing.assert_allclose(SOLE.corners([1.0, 2.0]),
                               [[0.933, 1.9516], [1.201, 1.9516], [1.201, 2.0484],
                                [0.933, 2.0484]])


def test_single_support_rows_are_the_rectangle():
    """z in R(f) by the rows exactly when heel <= z_x - f_x <= toe and
    |z_y - f_y| <= w / 2, checked on random points and on the four corners."""
    rng = np.random.default_rng(0)
    f = np.array([0.3, -0.084])
    A, b = single_support_rows(SOLE, f)
    z = f + rng.uniform([-0.2, -0.1], [0.3, 0.1], size=(2000, 2))
    q = z - f
    inside = (q[:, 0] >= SOLE.heel_m) & (q[:, 0] <= SOLE.toe_m) & (
        np.abs(q[:, 1]) <= SOLE.width_m / 2)
    assert np.array_equal(contains(A, b, z), inside) and 0 < inside.sum() < len(z)
    assert np.all(contains(A, b, SOLE.corners(f)))


def test_exact_hull_against_scipy_and_the_minkowski_area():
    """The exact double support of random foot pairs has Qhull's vertices, and its
    area is L w + |d_x| w + |d_y| L (the rectangle swept along d = f_a - f_b)."""
    rng = np.random.default_rng(1)
    L, w = SOLE.length_m, SOLE.width_m
    for fa, fb in zip(*_random_feet(rng, 200)):
        pts = np.vstack([SOLE.corners(fa), SOLE.corners(fb)])
        mine, qhull = convex_hull(pts), ConvexHull(pts)
        assert len(mine) == len(qhull.vertices)
        np.testing.assert_allclose(np.sort(mine, 0), np.sort(pts[qhull.vertices], 0),
                                   atol=1e-12)
        d = np.abs(fa - fb)
        assert polygon_area(mine) == pytest.approx(qhull.volume, rel=1e-12)
        assert polygon_area(mine) == pytest.approx(L * w + d[0] * w + d[1] * L, rel=1e-9)


def test_exact_hull_of_feet_on_a_line_is_the_sagittal_box():
    """Feet sharing a y: the hull is [min heel, max toe] x [y - w/2, y + w/2], the
    sagittal planner's double support."""
    A, b = exact_double_support(SOLE, [0.0, 0.0], [0.3, 0.0])
    box = np.array([[-0.067, -0.0484], [0.501, -0.0484], [0.501, 0.0484],
                    [-0.067, 0.0484]])
    assert np.all(contains(A, b, box, tol=1e-12))
    assert not np.any(contains(A, b, box * 1.001, tol=0.0))


def test_load_share_rectangle_is_inside_the_exact_hull():
    """Every CoP the load-share rows admit, for random foot pairs and random shares
    w in [0, 1], is inside the exact hull (by its rows and by Qhull's Delaunay test):
    never outside. At one instant it covers L w / (L w + |d_x| w + |d_y| L) of the
    hull's area (Monte Carlo, within 5 binomial standard errors)."""
    rng = np.random.default_rng(2)
    admitted = 0
    for fa, fb in zip(*_random_feet(rng, 300)):
        wa = rng.uniform()
        Az, Aa, Ab, b = load_share_rows(SOLE, wa)
        A_h, b_h = exact_double_support(SOLE, fa, fb)
        hull = Delaunay(np.vstack([SOLE.corners(fa), SOLE.corners(fb)]))
        lo = np.minimum(fa, fb) + [SOLE.heel_m, -SOLE.width_m / 2]
        hi = np.maximum(fa, fb) + [SOLE.toe_m, SOLE.width_m / 2]
        z = rng.uniform(lo, hi, size=(4000, 2))
        ok = contains(Az, b - Aa @ fa - Ab @ fb, z)
        admitted += ok.sum()
        assert np.all(contains(A_h, b_h, z[ok], tol=1e-12))
        assert np.all(hull.find_simplex(z[ok], tol=1e-12) >= 0)
        n_in, p = contains(A_h, b_h, z).sum(), load_share_coverage(SOLE, fa, fb)
        assert ok.sum() / n_in == pytest.approx(p, abs=5 * np.sqrt(p * (1 - p) / n_in))
    assert admitted > 100_000


def test_load_share_rectangle_is_the_weighted_foot():
    """The rows are those of R(w f_a + (1 - w) f_b): single support on a at w = 1 and
    on b at w = 0; a sweep of w over [0, 1] admits every point of the exact hull."""
    fa, fb = np.array([0.0, 0.084]), np.array([0.25, -0.084])
    for wa, f in ((1.0, fa), (0.0, fb), (0.3, 0.3 * fa + 0.7 * fb)):
        Az, Aa, Ab, b = load_share_rows(SOLE, wa)
        A1, b1 = single_support_rows(SOLE, f)
        np.testing.assert_allclose(b - Aa @ fa - Ab @ fb, b1, atol=1e-15)
        assert np.array_equal(Az, A1)
    rng = np.random.default_rng(3)
    A_h, b_h = exact_double_support(SOLE, fa, fb)
    z = rng.uniform([-0.1, -0.15], [0.5, 0.15], size=(3000, 2))
    z = z[contains(A_h, b_h, z, tol=0.0)]
    swept = np.zeros(len(z), bool)
    for wa in np.linspace(0.0, 1.0, 401):
        Az, Aa, Ab, b = load_share_rows(SOLE, wa)
        swept |= contains(Az, b - Aa @ fa - Ab @ fb, z, tol=1e-12)
    assert swept.mean() > 0.995


def test_linear_load_share():
    """w goes from 1 at the double support's start to 0 at its end, clipped outside."""
    np.testing.assert_allclose(linear_load_share([0.0, 0.1, 0.125, 0.15, 0.2], 0.1, 0.05),
                               [1.0, 1.0, 0.5, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("make, field", [
    (lambda: Sole(0.01, 0.2, 0.1), "heel_m"),
    (lambda: Sole(-0.05, -0.06, 0.1), "toe_m"),
    (lambda: Sole(-0.05, 0.2, -0.1), "width_m"),
    (lambda: Sole(-0.05, 0.2, float("nan")), "width_m"),
    (lambda: Sole.of(BodyParameters(foot_width_m=-0.1)), "foot_width_m"),
    (lambda: load_share_rows(SOLE, 1.5), "w"),
    (lambda: linear_load_share([0.0], 0.0, 0.0), "duration_s"),
    (lambda: single_support_rows(SOLE, [0.0, float("inf")]), "f"),
    (lambda: load_share_coverage(SOLE, [0.0], [0.0, 0.0]), "f_a"),
])
def test_bad_input_names_the_field(make, field):
    """Bad soles, shares, durations and foot positions raise ParameterError naming the
    field and what is allowed."""
    with pytest.raises(ParameterError) as e:
        make()
    assert field in str(e.value) and "must be" in str(e.value)
