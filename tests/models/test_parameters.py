"""Parameter dataclasses refuse bad input with errors naming the field."""

import math

import pytest

from balance_mpc.models.errors import BalanceMpcError, ParameterError
from balance_mpc.models.parameters import (BodyParameters, CostWeights, MpcParameters,
                                           PushParameters)


def test_table_one_defaults():
    """The defaults are Table I's values (and h = 0.575 H, foot = 0.152 H)."""
    b, w = BodyParameters(), CostWeights()
    assert (b.height_m, b.mass_kg, b.trunk_inertia_kgm2, b.hip_torque_max_Nm) == \
        (1.76, 76.0, 8.0, 190.0)
    assert b.com_height_m == pytest.approx(0.575 * b.height_m, abs=1e-3)
    assert b.foot_length_m == pytest.approx(0.152 * b.height_m, abs=1e-3)
    assert (b.theta_max_rad, b.theta_min_rad) == (math.pi / 2, -math.pi / 3)
    assert (w.alpha1, w.alpha2, w.alpha3, w.alpha4, w.alpha5, w.alpha6) == \
        (1.0, 10.0, 200.0, 100.0, 300.0, 100.0)


@pytest.mark.parametrize("make, field", [
    (lambda: BodyParameters(mass_kg=-1.0), "mass_kg"),
    (lambda: BodyParameters(theta_min_rad=-0.5, theta_max_rad=-0.6), "theta"),
    (lambda: BodyParameters(theta_min_rad=0.2), "theta_min_rad"),
    (lambda: BodyParameters(ankle_from_heel_m=0.5), "ankle_from_heel_m"),
    (lambda: BodyParameters(com_height_m=float("nan")), "com_height_m"),
    (lambda: MpcParameters(horizon_intervals=0), "horizon_intervals"),
    (lambda: MpcParameters(period_s=0.0), "period_s"),
    (lambda: MpcParameters(period_s=-0.05), "period_s"),
    (lambda: MpcParameters(min_step_duration_s=0.7), "min_step_duration_s"),
    (lambda: MpcParameters(max_qps_per_tick=1), "max_qps_per_tick"),
    (lambda: MpcParameters(max_qps_per_tick=4.0), "max_qps_per_tick"),
    (lambda: MpcParameters(max_qps_per_tick=True), "max_qps_per_tick"),
    (lambda: MpcParameters(feet_grouped_m=0.0), "feet_grouped_m"),
    (lambda: MpcParameters(feet_grouped_m=float("nan")), "feet_grouped_m"),
    (lambda: CostWeights(alpha1=0.0), "alpha1"),
    (lambda: CostWeights(alpha3=-5.0), "alpha3"),
    (lambda: PushParameters(duration_s=-0.1), "duration_s"),
    (lambda: PushParameters(direction_W=[0.0, 0.0, 0.0]), "direction_W"),
])
def test_bad_values_name_the_field(make, field):
    """Each bad value raises ParameterError (a ValueError and a BalanceMpcError) whose
    message names the field and says what is allowed."""
    with pytest.raises(ParameterError) as e:
        make()
    assert field in str(e.value) and "must be" in str(e.value)
    assert isinstance(e.value, ValueError) and isinstance(e.value, BalanceMpcError)


def test_derived_geometry():
    """Sole edges and standing CoM, relative to the ankle, from the stated choices."""
    b = BodyParameters()
    assert b.heel_from_ankle_m == pytest.approx(-0.067)
    assert b.toe_from_ankle_m == pytest.approx(0.201)
    assert b.standing_com_from_ankle_m == pytest.approx(0.067)
    assert b.omega == pytest.approx(math.sqrt(9.81 / 1.012))


def test_push_force_vector():
    """1.5 body weights forward for a 76 kg body is 1118.4 N along +x."""
    p = PushParameters(magnitude_body_weights=1.5, direction_W=[2.0, 0.0, 0.0])
    assert p.force_N(76.0) == pytest.approx([1.5 * 76 * 9.81, 0, 0])
    assert p.is_active(0.1) and p.is_active(0.149) and not p.is_active(0.151) \
        and not p.is_active(0.099)
