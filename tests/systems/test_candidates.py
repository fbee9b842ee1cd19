"""The trunk precheck of `planner.candidates`: its verdict is the extreme motions'."""

import numpy as np

from balance_mpc.models.lip_flywheel import integrate
from balance_mpc.models.parameters import BodyParameters, MpcParameters
from balance_mpc.systems.planner.candidates import trunk_bound_unreachable

B = BodyParameters()
MARGIN_RAD = 1e-4   # the precheck's stated margin


def extreme_motions_fail(trunk, dt) -> bool:
    """Whether one of the two extreme trunk motions (theta'' driven to -a, or +a, by
    the first node and held there), integrated interval by interval
    (`lip_flywheel.integrate`), passes its bound at a node by more than the margin:
    the theta that falls to -a reaches the least theta any motion keeping (14) can
    reach at every node, and likewise +a the most."""
    a = B.hip_torque_max_Nm / B.trunk_inertia_kgm2
    for sign, bound in ((-1.0, B.theta_max_rad), (1.0, B.theta_min_rad)):
        jerks = np.zeros(dt.size)
        jerks[0] = (sign * a - trunk[2]) / dt[0]
        theta = integrate(trunk, jerks, dt)[1:, 0]
        reached = theta.min() if sign > 0 else theta.max()
        if -sign * (reached - bound) > MARGIN_RAD:
            return True
    return False


def test_trunk_precheck_is_the_extreme_motions_verdict():
    """On 3,000 random trunk states (theta within +-1.2 rad, theta' within +-6 rad/s,
    theta'' within the hip torque's +-a) and grids of 10-30 intervals of 1-100 ms, the
    precheck turns a schedule away exactly when an extreme motion, integrated node by
    node, passes its bound, on both sides of the verdict (at least 300 of each)."""
    rng = np.random.default_rng(15)
    mpc = MpcParameters()
    a = B.hip_torque_max_Nm / B.trunk_inertia_kgm2
    turned_away = kept = 0
    for _ in range(3000):
        trunk = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-6.0, 6.0),
                          rng.uniform(-a, a)])
        dt = rng.uniform(1e-3, 0.1, rng.integers(10, 31))
        why = trunk_bound_unreachable(B, mpc, trunk, dt)
        assert bool(why) == extreme_motions_fail(trunk, dt), (trunk, dt, why)
        turned_away += bool(why)
        kept += not why
    assert turned_away >= 300 and kept >= 300, (turned_away, kept)
