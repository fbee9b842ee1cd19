"""The measures of a whole-body recovery (balance_mpc.diagrams.outcome), on hand-made
logs and states whose answers are known."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from balance_mpc.diagrams.builders import InitialPositions
from balance_mpc.diagrams.outcome import (cop_outside_support_m, humanoid_plant, loaded_slip_m,
                                         sole_heights, sole_points)
from balance_mpc.models.humanoid import HumanoidNames
from balance_mpc.models.parameters import BodyParameters

DT = 0.005


def _log(n=200):
    """200 samples: the left foot loaded at x = 0 throughout; the right foot loaded at
    0, in the air from sample 50 to 99, landing at 0.3 m at sample 100."""
    t = DT * np.arange(n)
    feet = np.zeros((n, 8))
    feet[:, 3] = 1.0
    feet[:, 7] = 1.0
    feet[50:100, 7] = 0.0
    feet[50:100, 4] = np.linspace(0.0, 0.3, 50)
    feet[100:, 4] = 0.3
    return SimpleNamespace(times_s=t, feet=feet)


def test_slip_is_the_largest_range_of_a_loaded_ankle_after_it_settles():
    """A loaded ankle that creeps 4 mm has slipped 4 mm; the swing (unloaded) does not
    count, nor does motion in the first 30 ms after a touch-down, but a slide of 2 cm
    after that does."""
    r = _log()
    r.feet[:, 0] = np.linspace(0.0, 0.004, len(r.times_s))
    assert loaded_slip_m(r) == pytest.approx(0.004)
    r.feet[100:105, 4] = 0.29  # settling within 25 ms of the landing: not a slip
    assert loaded_slip_m(r) == pytest.approx(0.004)
    r.feet[150:, 4] = 0.32  # 2 cm off where it stood, 250 ms after landing
    assert loaded_slip_m(r) == pytest.approx(0.02)


def test_cop_outside_support_is_measured_from_the_loaded_soles():
    """With both feet loaded at 0 and 0.3 m, a CoP at the front foot's toe is inside
    (0); 1 cm past it is 1 cm outside; a sample where the feet carry less than 10 % of
    m g is not judged; a loaded sample with no foot carrying force is inf."""
    body = BodyParameters()
    feet = np.zeros((3, 8))
    feet[:, 4] = 0.3
    r = SimpleNamespace(times_s=DT * np.arange(3), feet=feet)
    weight = body.mass_kg * body.gravity_mps2
    r.ground_normal_force = np.full(3, weight)
    r.foot_normal_forces = np.full((3, 2), weight / 2)
    toe = 0.3 + body.toe_from_ankle_m
    r.cop = np.array([toe, toe, 0.1])
    assert cop_outside_support_m(r, body) == pytest.approx(0.0, abs=1e-12)
    r.cop[1] = toe + 0.01
    assert cop_outside_support_m(r, body) == pytest.approx(0.01)
    r.ground_normal_force[1] = 0.05 * weight
    assert cop_outside_support_m(r, body) == pytest.approx(0.0, abs=1e-12)
    r.foot_normal_forces[2] = 0.0
    assert cop_outside_support_m(r, body) == np.inf


def test_sole_heights_are_the_lower_sole_points():
    """sole_heights is the lower of sole_points' heel and toe heights, per state and
    foot: in the initial stance both soles lie on the ground (|z| < 1 mm), and a state
    with the base raised 5 cm lifts both by 5 cm."""
    body = BodyParameters()
    plant = humanoid_plant(dataclasses.astuple(body))
    q0 = InitialPositions(plant, body)
    raised = q0.copy()
    raised[plant.GetJointByName(HumanoidNames.BASE).position_start() + 1] += 0.05
    states = np.array([np.r_[q, np.zeros(plant.num_velocities())] for q in (q0, raised)])
    heights = sole_heights(plant, states)
    heel, toe = sole_points(plant, states)
    np.testing.assert_array_equal(heights, np.minimum(heel[..., 1], toe[..., 1]))
    assert np.all(np.abs(heights[0]) < 1e-3)
    np.testing.assert_allclose(heights[1] - heights[0], 0.05, atol=1e-12)
