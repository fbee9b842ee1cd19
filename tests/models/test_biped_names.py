"""Tests of BipedNames (balance_mpc.models.biped_names)."""

import pytest
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.models.errors import ParameterError
from balance_mpc.models.humanoid import AddHumanoid, HumanoidNames, HumanoidPlantConfig


def test_defaults_are_the_humanoids():
    """Interface: the defaults are HumanoidNames', the ankles the legs' last joints,
    and lists given for pairs compare equal to tuples (frozen values)."""
    names = BipedNames()
    assert names.trunk == HumanoidNames.TRUNK
    assert names.ankles == HumanoidNames.ANKLES
    assert names.leg_joints == (HumanoidNames.JOINTS[:3], HumanoidNames.JOINTS[3:])
    assert names.feet == HumanoidNames.FEET
    assert (names.heels, names.toes) == (HumanoidNames.HEELS, HumanoidNames.TOES)
    assert BipedNames(feet=["foot_left", "foot_right"]) == names


@pytest.mark.parametrize("field, value", [
    ("trunk", ""), ("trunk", 3), ("feet", ("foot_left",)), ("heels", ("a", "")),
    ("toes", "toe_left"), ("leg_joints", (("a", "b", "c"),)),
    ("leg_joints", (("a", "b"), ("c", "d"))), ("leg_joints", (("a", "b", 1), ("c", "d", "e")))])
def test_bad_names_are_refused_with_the_field(field, value):
    """Bad input: an empty or non-str name, or a pair or triple of the wrong length,
    raises ParameterError naming the field."""
    with pytest.raises(ParameterError, match=rf"BipedNames\.{field}"):
        BipedNames(**{field: value})


def test_find_model_instance_names_the_missing_field():
    """Interface: FindModelInstance returns the trunk's instance when every name is
    found, and otherwise names the field (with its index) whose name is missing, or
    whose foot is not its ankle's child."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), builder)
    instance = AddHumanoid(plant)
    plant.Finalize()
    assert BipedNames().FindModelInstance(plant) == instance
    assert BipedNames().FindModelInstance(plant, instance) == instance
    legs = BipedNames().leg_joints
    cases = {r"BipedNames\.trunk": dict(trunk="torso"),
             r"BipedNames\.leg_joints\[1\]\[1\]": dict(
                 leg_joints=(legs[0], ("hip_right", "knee_r", "ankle_right"))),
             r"BipedNames\.feet\[0\]": dict(feet=("foot_right", "foot_left")),
             r"BipedNames\.heels\[1\]": dict(heels=("heel_left", "heel")),
             r"BipedNames\.toes\[0\]": dict(toes=("toe", "toe_right"))}
    for field, change in cases.items():
        with pytest.raises(ParameterError, match=field):
            BipedNames(**change).FindModelInstance(plant)
