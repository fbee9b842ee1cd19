"""BipedNames: the names of a sagittal biped's trunk, leg joints, feet and sole points.

The estimator, the whole-body controller and the IK find the robot's parts in a
MultibodyPlant by these names, so that they work on any planar biped built like the
humanoid (a trunk on a planar base, two legs of three pitch joints, a foot each with a
heel and a toe frame on its sole), whatever its URDF calls them. The defaults are the
humanoid's (`balance_mpc.models.humanoid.HumanoidNames`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from balance_mpc.models.errors import require
from balance_mpc.models.humanoid import HumanoidNames

_SIDES = ("left", "right")


def _is_name(x) -> bool:
    return isinstance(x, str) and len(x) > 0


@dataclass(frozen=True)
class BipedNames:
    """Names of a biped's parts in its model instance; pairs are (left, right).

    Attributes:
        trunk: the trunk body, the planar base's child.
        leg_joints: (hip, knee, ankle) revolute joints about y of the left leg, then the
            same of the right leg. The ankle's frame on the foot is the foot's "ankle".
        feet: the foot bodies (the ankles' children).
        heels: frames on the feet at the back of the sole, at sole height.
        toes: frames on the feet at the front of the sole, at sole height.
    """

    trunk: str = HumanoidNames.TRUNK
    leg_joints: Tuple[Tuple[str, str, str], Tuple[str, str, str]] = (
        (HumanoidNames.HIPS[0], HumanoidNames.KNEES[0], HumanoidNames.ANKLES[0]),
        (HumanoidNames.HIPS[1], HumanoidNames.KNEES[1], HumanoidNames.ANKLES[1]))
    feet: Tuple[str, str] = HumanoidNames.FEET
    heels: Tuple[str, str] = HumanoidNames.HEELS
    toes: Tuple[str, str] = HumanoidNames.TOES

    def __post_init__(self):
        require(_is_name(self.trunk), "BipedNames.trunk", self.trunk, "a non-empty str")
        legs = self.leg_joints
        require(isinstance(legs, (tuple, list)) and len(legs) == 2
                and all(isinstance(leg, (tuple, list)) and len(leg) == 3
                        and all(_is_name(n) for n in leg) for leg in legs),
                "BipedNames.leg_joints", legs,
                "two triples (hip, knee, ankle) of non-empty str, left then right")
        for field in ("feet", "heels", "toes"):
            pair = getattr(self, field)
            require(isinstance(pair, (tuple, list)) and len(pair) == 2
                    and all(_is_name(n) for n in pair), f"BipedNames.{field}", pair,
                    "a pair (left, right) of non-empty str")
        # Frozen: normalise lists to tuples so that names compare and hash as values.
        object.__setattr__(self, "leg_joints", tuple(tuple(leg) for leg in legs))
        for field in ("feet", "heels", "toes"):
            object.__setattr__(self, field, tuple(getattr(self, field)))

    @property
    def ankles(self) -> Tuple[str, str]:
        """The ankle joints (left, right): the last of each leg's joints."""
        return (self.leg_joints[0][2], self.leg_joints[1][2])

    def FindModelInstance(self, plant: MultibodyPlant,
                          model_instance: Optional[ModelInstanceIndex] = None
                          ) -> ModelInstanceIndex:
        """The biped's model instance in `plant` (`model_instance`, or, when None, the
        instance of the body named `trunk`), once every name is checked in it.

        Raises:
            ParameterError: naming the field (e.g. `BipedNames.heels[1]`) whose name is
                not a body, joint or frame of that instance.
        """
        if model_instance is None:
            require(plant.HasBodyNamed(self.trunk), "BipedNames.trunk", self.trunk,
                    "the name of a body of the plant (or give model_instance)")
            model_instance = plant.GetBodyByName(self.trunk).model_instance()
        instance_name = plant.GetModelInstanceName(model_instance)
        where = f"of model instance '{instance_name}'"
        require(plant.HasBodyNamed(self.trunk, model_instance), "BipedNames.trunk",
                self.trunk, f"the name of a body {where}")
        for side, leg in enumerate(self.leg_joints):
            for k, name in enumerate(leg):
                require(plant.HasJointNamed(name, model_instance),
                        f"BipedNames.leg_joints[{side}][{k}]", name,
                        f"the name of a joint {where} ({('hip', 'knee', 'ankle')[k]} of "
                        f"the {_SIDES[side]} leg)")
        for side, name in enumerate(self.feet):
            require(plant.HasBodyNamed(name, model_instance), f"BipedNames.feet[{side}]",
                    name, f"the name of a body {where}")
            ankle = plant.GetJointByName(self.ankles[side], model_instance)
            require(ankle.child_body().name() == name, f"BipedNames.feet[{side}]", name,
                    f"the child body of the ankle '{self.ankles[side]}' "
                    f"('{ankle.child_body().name()}')")
        for field in ("heels", "toes"):
            for side, name in enumerate(getattr(self, field)):
                require(plant.HasFrameNamed(name, model_instance),
                        f"BipedNames.{field}[{side}]", name, f"the name of a frame {where}")
        return model_instance
