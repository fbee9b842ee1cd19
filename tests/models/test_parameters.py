"""Parameter dataclasses refuse bad input with errors naming the field."""

import math
import xml.etree.ElementTree as ET
from pathlib import Path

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
    (lambda: BodyParameters(foot_width_m=-0.1), "foot_width_m"),
    (lambda: BodyParameters(foot_width_m=0.0), "foot_width_m"),
    (lambda: BodyParameters(hip_width_m=-0.01), "hip_width_m"),
    (lambda: BodyParameters(hip_width_m=float("inf")), "hip_width_m"),
    (lambda: BodyParameters(trunk_roll_inertia_kgm2=0.0), "trunk_roll_inertia_kgm2"),
    (lambda: BodyParameters(trunk_roll_max_rad=-0.5), "trunk_roll_max_rad"),
    (lambda: BodyParameters(hip_roll_torque_max_Nm=float("nan")), "hip_roll_torque_max_Nm"),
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


URDF = (Path(__file__).parents[2] / "models" / "resources" / "humanoid"
        / "planar_humanoid.urdf")


def test_lateral_defaults_from_winter():
    """The lateral fields are Winter's fractions of H: foot width 0.055 H, hip joints
    half the hip width 0.191 H apart; the roll inertia is the HAT's (51.528 kg, CoM
    0.317307 m above the hips) about the lean axis through the hips' mid-point, with
    its transverse inertia about the CoM equal to the pitch one: j_r = j = 8 kg m^2."""
    b = BodyParameters()
    assert b.foot_width_m == pytest.approx(0.055 * b.height_m, abs=1e-4)
    assert b.hip_width_m == pytest.approx(0.191 * b.height_m / 2, abs=1e-3)
    hat_kg, hat_com_m = 0.678 * b.mass_kg, 0.626 * 0.288 * b.height_m
    assert (hat_kg, hat_com_m) == (pytest.approx(51.528), pytest.approx(0.317307, abs=1e-6))
    assert b.trunk_roll_inertia_kgm2 == pytest.approx(2.811969 + hat_kg * hat_com_m**2,
                                                      abs=1e-4)
    assert (b.trunk_roll_max_rad, b.hip_roll_torque_max_Nm) == (math.pi / 6, 150.0)


def test_lateral_defaults_match_the_urdf():
    """The humanoid's URDF agrees: its trunk's ixx about its CoM, moved to the hips'
    mid-point, is the default j_r; its hip joints are hip_width_m apart; its soles'
    corner spheres span foot_width_m in y."""
    # Drake's elements use an undeclared "drake:" prefix, which ElementTree refuses.
    b, root = BodyParameters(), ET.fromstring(URDF.read_text().replace("drake:", "drake_"))
    trunk = root.find("link[@name='trunk']/inertial")
    m = float(trunk.find("mass").get("value"))
    z = float(trunk.find("origin").get("xyz").split()[2])
    ixx = float(trunk.find("inertia").get("ixx"))
    assert ixx + m * z * z == pytest.approx(b.trunk_roll_inertia_kgm2, abs=1e-5)
    hips = [float(root.find(f"joint[@name='{j}']/origin").get("xyz").split()[1])
            for j in ("hip_left", "hip_right")]
    assert hips[0] - hips[1] == pytest.approx(b.hip_width_m, abs=1e-9)
    ys = [float(o.get("xyz").split()[1]) for o in root.iter("origin")
          if len(o.get("xyz", "").split()) == 3 and o.get("xyz").split()[2] == "-0.05864"]
    assert max(ys) - min(ys) == pytest.approx(b.foot_width_m, abs=1e-9)
