"""A second planar biped: the humanoid with shorter, heavier legs, a lighter trunk and
other names, so that the whole-body stack is exercised on a robot it was not tuned on.

`SmallBipedUrdf(parameters)` writes its URDF from the humanoid's
(`resources/humanoid/planar_humanoid.urdf`): every thigh and shank length (joint
offsets, CoM offsets, capsules) is scaled by `leg_scale`, the legs' and feet's masses
by `leg_mass_scale` and the trunk's by `trunk_mass_scale` (inertias with them: m L^2
about the transverse axes), and every link, joint, actuator and frame is renamed
(`SMALL_BIPED_NAMES`: "torso", "l_hip_pitch", "r_foot", "l_heel", ...). The feet and
the contact spheres are the humanoid's. `SmallBipedBody(parameters)` is the
BodyParameters the planner needs for it, computed from the same numbers.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from balance_mpc.models.biped_names import BipedNames
from balance_mpc.models.errors import finite_number, require
from balance_mpc.models.humanoid import (AddGround, AddSagittalBase, HumanoidParameters,
                                         HumanoidParser)
from balance_mpc.models.parameters import BodyParameters

SMALL_BIPED_MODEL = "small_biped"
SMALL_BIPED_NAMES = BipedNames(
    trunk="torso",
    leg_joints=(("l_hip_pitch", "l_knee_pitch", "l_ankle_pitch"),
                ("r_hip_pitch", "r_knee_pitch", "r_ankle_pitch")),
    feet=("l_foot", "r_foot"), heels=("l_heel", "r_heel"), toes=("l_toe", "r_toe"))
"""The small biped's names (BipedNames)."""

_RENAME = {"trunk": "torso", "thigh": "upper_leg", "shank": "lower_leg",
           "hip": "hip_pitch", "knee": "knee_pitch", "ankle": "ankle_pitch"}
_SIDED = re.compile(r"^([a-z]+)_(left|right)(.*)$")
# The humanoid's numbers the scaling starts from (see its URDF's header).
_ANKLE_HEIGHT_M = 0.06864
_THIGH_M, _SHANK_M = 0.4312, 0.43296          # segment lengths (m)
_THIGH_COM_M, _SHANK_COM_M = 0.18671, 0.187472  # CoM below the proximal joint (m)
_FOOT_COM_Z_M = -0.03432                      # foot CoM below the ankle (m)
_TRUNK_COM_M = 0.317307                       # trunk CoM above the hips (m)
_TRUNK_J_KGM2 = 8.0                           # trunk inertia about the hip axis (kg m^2)
_HEAD_TOP_M = 0.8128                          # top of the head above the hips (m)
_MASSES_KG = {"trunk": 51.528, "thigh": 7.6, "shank": 3.534, "foot": 1.102}
_STANDING_DROP_M = 0.015
"""How much lower than the straight-legged CoM the planner's h is (m), as for the
humanoid (1.027 m straight, h = 1.012 m): the knees bend a little."""


@dataclass(frozen=True)
class SmallBipedParameters:
    """How the small biped differs from the humanoid (dimensionless scales).

    Attributes:
        leg_scale: thigh and shank lengths over the humanoid's, in (0.5, 1.5).
        leg_mass_scale: thigh, shank and foot masses over the humanoid's, in (0.5, 2).
        trunk_mass_scale: trunk mass (and its inertia) over the humanoid's, in (0.5, 2).
    """

    leg_scale: float = 0.85
    leg_mass_scale: float = 1.3
    trunk_mass_scale: float = 0.75

    def __post_init__(self):
        for field, (low, high) in (("leg_scale", (0.5, 1.5)),
                                   ("leg_mass_scale", (0.5, 2.0)),
                                   ("trunk_mass_scale", (0.5, 2.0))):
            v = getattr(self, field)
            require(finite_number(v) and low < v < high, f"SmallBipedParameters.{field}",
                    v, f"a number in ({low}, {high})")

    def segment_masses_kg(self) -> dict:
        """{"trunk", "thigh", "shank", "foot"}: each body's mass (kg)."""
        m = dict(_MASSES_KG)
        m["trunk"] *= self.trunk_mass_scale
        for k in ("thigh", "shank", "foot"):
            m[k] *= self.leg_mass_scale
        return m

    def hip_height_m(self) -> float:
        """Height of the hips above the ground with straight legs (m)."""
        return _ANKLE_HEIGHT_M + self.leg_scale * (_THIGH_M + _SHANK_M)


def _scale_xyz(text: str, z_scale: float) -> str:
    x, y, z = (float(v) for v in text.split())
    return f"{x:.9g} {y:.9g} {z * z_scale:.9g}"


def _rename(name: str) -> str:
    match = _SIDED.match(name)
    if match is None:
        return _RENAME.get(name, name)
    base, side, rest = match.groups()
    return f"{side[0]}_{_RENAME.get(base, base)}{rest}"


def _child(element: ET.Element, tag: str) -> ET.Element:
    """The humanoid URDF's `tag` child of `element` (it has one)."""
    found = element.find(tag)
    if found is None:
        raise ValueError(f"planar_humanoid.urdf: <{element.tag}> has no <{tag}>")
    return found


def _attr(element: ET.Element, name: str) -> str:
    """The humanoid URDF's attribute `name` of `element` (it has it)."""
    value = element.get(name)
    if value is None:
        raise ValueError(f"planar_humanoid.urdf: <{element.tag}> has no {name}=")
    return value


def SmallBipedUrdf(parameters: Optional[SmallBipedParameters] = None) -> str:
    """The small biped's URDF text (see the module docstring)."""
    p = SmallBipedParameters() if parameters is None else parameters
    require(isinstance(p, SmallBipedParameters), "parameters", p,
            "a SmallBipedParameters or None")
    source = (Path(__file__).resolve().parent / "resources" / "humanoid"
              / "planar_humanoid.urdf").read_text(encoding="utf-8")
    # ElementTree wants the drake: prefix declared; a plain name round-trips it.
    root = ET.fromstring(source.replace("drake:", "drake__"))
    root.set("name", SMALL_BIPED_MODEL)
    s, ms, mt = p.leg_scale, p.leg_mass_scale, p.trunk_mass_scale
    for link in root.iter("link"):
        name = _attr(link, "name")
        sided = _SIDED.match(name)
        kind = sided.group(1) if sided else name
        mass_scale = mt if kind == "trunk" else ms
        length_scale = s if kind in ("thigh", "shank") else 1.0
        inertial = _child(link, "inertial")
        mass = _child(inertial, "mass")
        mass.set("value", f"{float(_attr(mass, 'value')) * mass_scale:.9g}")
        inertia = _child(inertial, "inertia")
        for axis in ("ixx", "iyy"):
            inertia.set(axis,
                        f"{float(_attr(inertia, axis)) * mass_scale * length_scale**2:.9g}")
        inertia.set("izz", f"{float(_attr(inertia, 'izz')) * mass_scale:.9g}")
        if length_scale != 1.0:
            origin = _child(inertial, "origin")
            origin.set("xyz", _scale_xyz(_attr(origin, "xyz"), s))
            for shape in list(link.iter("visual")) + list(link.iter("collision")):
                origin = _child(shape, "origin")
                origin.set("xyz", _scale_xyz(_attr(origin, "xyz"), s))
                capsule = _child(_child(shape, "geometry"), "capsule")
                r, length = float(_attr(capsule, "radius")), float(_attr(capsule, "length"))
                capsule.set("length", f"{s * (length + 2 * r) - 2 * r:.9g}")
    for joint in root.iter("joint"):
        sided = _SIDED.match(_attr(joint, "name"))
        if joint.get("type") == "revolute" and sided and sided.group(1) in ("knee", "ankle"):
            origin = _child(joint, "origin")
            origin.set("xyz", _scale_xyz(_attr(origin, "xyz"), s))
    for element in root.iter():
        for attribute in ("name", "link"):
            value = element.get(attribute)
            if element.tag != "material" and value is not None:
                element.set(attribute, _rename(value))
    header = (f"\n  {SMALL_BIPED_MODEL}.urdf, written by balance_mpc.models.small_biped "
              f"from planar_humanoid.urdf:\n  legs x {s}, leg masses x {ms}, trunk mass "
              f"x {mt}, renamed.\n")
    text = ET.tostring(root, encoding="unicode").replace("drake__", "drake:")
    return f'<?xml version="1.0"?>\n<!--{header}-->\n{text}\n'


def SmallBipedBody(parameters: Optional[SmallBipedParameters] = None) -> BodyParameters:
    """The BodyParameters of the small biped: its mass, CoM height h (the straight
    legs' CoM height less 15 mm, as for the humanoid), trunk inertia j about the hip
    axis, leg reach (0.5 m scaled with the legs) and height; the feet, trunk limits
    and hip torque are the humanoid's (Table I)."""
    p = SmallBipedParameters() if parameters is None else parameters
    m = p.segment_masses_kg()
    s = p.leg_scale
    hip = p.hip_height_m()
    shank_top = _ANKLE_HEIGHT_M + s * _SHANK_M
    heights = {"trunk": hip + _TRUNK_COM_M, "thigh": hip - s * _THIGH_COM_M,
               "shank": shank_top - s * _SHANK_COM_M, "foot": _ANKLE_HEIGHT_M + _FOOT_COM_Z_M}
    mass = m["trunk"] + 2 * (m["thigh"] + m["shank"] + m["foot"])
    z = (m["trunk"] * heights["trunk"]
         + 2 * sum(m[k] * heights[k] for k in ("thigh", "shank", "foot"))) / mass
    default = BodyParameters()
    return BodyParameters(height_m=hip + _HEAD_TOP_M, mass_kg=mass,
                          com_height_m=z - _STANDING_DROP_M,
                          trunk_inertia_kgm2=_TRUNK_J_KGM2 * p.trunk_mass_scale,
                          leg_reach_max_m=default.leg_reach_max_m * s)


def AddSmallBiped(plant: MultibodyPlant, *,
                  parameters: Optional[SmallBipedParameters] = None,
                  ground: Optional[HumanoidParameters] = None) -> ModelInstanceIndex:
    """Adds the small biped on a planar base (standing straight above x = 0, as
    AddHumanoid stands the humanoid) and the ground to `plant` (not finalized,
    registered with a SceneGraph).

    Args:
        plant: the plant.
        parameters: the biped's scales; None means SmallBipedParameters().
        ground: the ground's friction and stiffness (its `ground_*` fields and
            `add_ground`); None means HumanoidParameters()'s.

    Returns:
        The biped's model instance (named SMALL_BIPED_MODEL).
    """
    p = SmallBipedParameters() if parameters is None else parameters
    g = HumanoidParameters() if ground is None else ground
    require(isinstance(g, HumanoidParameters), "ground", g, "a HumanoidParameters or None")
    require(not plant.is_finalized(), "plant", plant, "a MultibodyPlant not yet finalized")
    (instance,) = HumanoidParser(plant).AddModelsFromString(SmallBipedUrdf(p), "urdf")
    AddSagittalBase(plant, plant.GetBodyByName(SMALL_BIPED_NAMES.trunk, instance),
                    p.hip_height_m())
    if g.add_ground:
        AddGround(plant, parameters=g)
    return instance

