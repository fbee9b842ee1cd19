"""The whole-body humanoid: its model file, how to add it to a plant, how it stands.

The model is `resources/humanoid/planar_humanoid.urdf` beside this module, reached as
`package://balance_mpc/humanoid/planar_humanoid.urdf` through the `package.xml` in
`resources/` (the root of the resource package `balance_mpc`; a folder not named after
this module, so that `balance_mpc.models.humanoid` is one thing to Python and mypy). Its header derives every
number from Winter's anthropometric table for the body of Table I (H = 1.76 m,
m = 76 kg). Nothing in it refers to `drake_models` or any other package, so loading it
needs no network.

Frames: the world W has x forward, y left, z up, and the ground is the plane z = 0. The
trunk frame T (one body: head, arms, trunk and pelvis, "HAT") sits at the middle of the
two hip centres; each leg body's frame sits at its proximal joint. Every joint turns
about +y, and a positive angle pitches the child's top forward relative to its parent,
so the trunk pitch theta (a rotation about +y of T in W) is positive when the trunk
bends forward, as in the paper. With every coordinate at its default the body stands
straight with its soles on the ground and its hips above x = 0.

Base: the URDF has no joint between the world and the trunk; `AddHumanoid` adds one.
`base="planar"` adds a Drake `PlanarJoint` named "base" (one 3-dof mobilizer, no
massless intermediate bodies, damping and default pose built in). Its frame F is fixed
in W with F_x = W_x, F_y = W_z and F_z = -W_y, so the joint's coordinates are
(base_x, base_y, base_qz) = (x of the hips in W, z of the hips in W, -theta): the
sagittal plane as a 2D plot (x right, z up, counter-clockwise positive). Use
`SetTrunkPose` rather than writing the coordinates by hand. `base="floating"` adds a
`QuaternionFloatingJoint` instead: the same bodies, joints and contacts as a 3D model
(which stands in the frontal plane on its two feet); nothing else changes.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.geometry import AddContactMaterial, Box, ProximityProperties
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    Joint,
    ModelInstanceIndex,
    PlanarJoint,
    QuaternionFloatingJoint,
)
from pydrake.systems.framework import Context

from balance_mpc.models.errors import require
from balance_mpc.models.errors import finite_number as _finite
from balance_mpc.models.parameters import BodyParameters


class HumanoidNames:
    """Names of the humanoid's model instance, bodies, joints, actuators and frames.

    Pairs are ordered left then right (index 0 = left, 1 = right), as feet are in
    `balance_mpc.systems.plan`. Each joint's actuator has the joint's name.
    """

    PACKAGE = "balance_mpc"
    URL = "package://balance_mpc/humanoid/planar_humanoid.urdf"
    MODEL = "planar_humanoid"
    BASE = "base"
    GROUND = "ground"

    TRUNK = "trunk"
    THIGHS = ("thigh_left", "thigh_right")
    SHANKS = ("shank_left", "shank_right")
    FEET = ("foot_left", "foot_right")
    BODIES = ("trunk", "thigh_left", "shank_left", "foot_left",
              "thigh_right", "shank_right", "foot_right")

    HIPS = ("hip_left", "hip_right")
    KNEES = ("knee_left", "knee_right")
    ANKLES = ("ankle_left", "ankle_right")
    JOINTS = ("hip_left", "knee_left", "ankle_left", "hip_right", "knee_right", "ankle_right")

    SOLES = ("sole_left", "sole_right")
    """Frames on the feet at the sole, straight below the ankle."""
    HEELS = ("heel_left", "heel_right")
    """Frames on the feet at the back of the sole (mid-width)."""
    TOES = ("toe_left", "toe_right")
    """Frames on the feet at the front of the sole (mid-width)."""


_BASES = ("planar", "floating")
_GROUND_SIZE_M = (100.0, 10.0, 1.0)
"""Length (x), width (y) and depth (z) of the ground box (m): much more than a walk."""


@dataclass
class HumanoidParameters:
    """How `AddHumanoid` adds the humanoid and its ground to a plant.

    The shipped model is built for `body`'s H and m; `AddHumanoid` checks the model's
    mass, foot length and ankle position against `body` and takes the hip torque limit
    from it, so Table I lives in one place (BodyParameters).

    Attributes:
        body: the Table I body the model must match.
        base: "planar" (sagittal plane: x, z, pitch) or "floating" (6 dof).
        add_ground: whether to add the ground, whose top is the plane z = 0.
        ground_friction: Coulomb friction of the ground, static = dynamic (unitless).
            Drake combines it with the model's 1.0 into one coefficient per contact.
        ground_stiffness_Npm: point-contact stiffness of the ground (N/m); Drake puts it
            in series with each contact sphere's 2e5 N/m.
        ground_dissipation_spm: Hunt-Crossley dissipation of the ground (s/m), used by
            the TAMSI, Similar and Lagged approximations.
        ground_relaxation_time_s: dissipation time scale of the ground (s), used by
            the SAP approximation.
    """

    body: BodyParameters = field(default_factory=BodyParameters)
    base: str = "planar"
    add_ground: bool = True
    ground_friction: float = 1.0
    ground_stiffness_Npm: float = 2e6
    ground_dissipation_spm: float = 20.0
    ground_relaxation_time_s: float = 0.01

    def __post_init__(self):
        require(isinstance(self.body, BodyParameters), "HumanoidParameters.body", self.body,
                "a BodyParameters")
        require(self.base in _BASES, "HumanoidParameters.base", self.base,
                f"one of {_BASES}")
        require(isinstance(self.add_ground, bool), "HumanoidParameters.add_ground",
                self.add_ground, "True or False")
        for f in ("ground_friction", "ground_stiffness_Npm"):
            v = getattr(self, f)
            require(_finite(v) and v > 0, f"HumanoidParameters.{f}", v, "a finite number > 0")
        for f in ("ground_dissipation_spm", "ground_relaxation_time_s"):
            v = getattr(self, f)
            require(_finite(v) and v >= 0, f"HumanoidParameters.{f}", v,
                    "a finite number >= 0")


def HumanoidPackageXml() -> str:
    """The absolute path of the `package.xml` of the resource package `balance_mpc`."""
    return str(Path(__file__).resolve().parent / "resources" / "package.xml")


def _network_denied() -> bool:
    """Whether DRAKE_ALLOW_NETWORK denies Drake's package downloads: it lists the
    allowed components ("package_map", "meshcat"); "none" or a list without
    "package_map" denies them (unset or empty allows everything)."""
    allowed = os.environ.get("DRAKE_ALLOW_NETWORK", "")
    return bool(allowed) and "package_map" not in allowed.split(":")


def HumanoidParser(plant: MultibodyPlant) -> Parser:
    """A Parser for `plant` that knows the package `balance_mpc`, and that works offline.

    With DRAKE_ALLOW_NETWORK denying downloads (e.g. "none"), Drake refuses to build
    any Parser unless its remote package `drake_models` is already in the download
    cache, even though this model never uses it. Then the Parser is built with
    downloads briefly allowed (registering a remote downloads nothing) and
    `drake_models` is removed from its package map at once, so any reference to it
    fails at once and nothing is ever fetched.
    """
    if not _network_denied():
        parser = Parser(plant)
    else:
        saved = os.environ["DRAKE_ALLOW_NETWORK"]
        os.environ["DRAKE_ALLOW_NETWORK"] = "package_map"
        try:
            parser = Parser(plant)
        finally:
            os.environ["DRAKE_ALLOW_NETWORK"] = saved
        if parser.package_map().Contains("drake_models"):
            parser.package_map().Remove("drake_models")
    parser.package_map().AddPackageXml(HumanoidPackageXml())
    return parser


def HumanoidPlantConfig(time_step_s: float = 1e-3) -> MultibodyPlantConfig:
    """The plant configuration the humanoid is tuned for.

    A discrete plant stepped every `time_step_s` (s) with Drake's SAP contact solver
    (whose implicit joint PD controllers and joint limits stay stable at 1 ms) and point
    contact (the feet touch the ground through spheres). The push-recovery Diagram
    (diagrams/whole_body.py) steps it every 2 ms (WHOLE_BODY_TIME_STEP_S), for speed.

    Args:
        time_step_s: the plant's time step (s), > 0.

    Returns:
        A MultibodyPlantConfig for `pydrake.multibody.plant.AddMultibodyPlant`.
    """
    require(_finite(time_step_s) and time_step_s > 0, "time_step_s", time_step_s,
            "a finite number > 0")
    return MultibodyPlantConfig(time_step=time_step_s, discrete_contact_approximation="sap",
                                contact_model="point")


def AddHumanoid(plant: MultibodyPlant, *,
                parameters: Optional[HumanoidParameters] = None) -> ModelInstanceIndex:
    """Adds the humanoid, its base joint and (optionally) the ground to `plant`.

    Adds this package's `package.xml` to a Parser's package map, parses
    `HumanoidNames.URL`, checks the model against `parameters.body`, sets the hips'
    torque limits to `parameters.body.hip_torque_max_Nm`, joins the trunk to the world
    by the base joint (its default pose stands the body on the ground) and adds the
    ground: a box whose top face is the plane z = 0, with Coulomb friction.
    Add one humanoid per plant: the names of HumanoidNames are looked up plant-wide.

    Args:
        plant: a MultibodyPlant registered with a SceneGraph (e.g. made by
            AddMultibodyPlant), not finalized.
        parameters: how to add it; None means HumanoidParameters().

    Returns:
        The model instance of the humanoid.

    Raises:
        ParameterError: if the plant is finalized or has no SceneGraph, or if the
            model does not match `parameters.body`.
    """
    p = HumanoidParameters() if parameters is None else parameters
    require(isinstance(p, HumanoidParameters), "parameters", p, "a HumanoidParameters or None")
    require(not plant.is_finalized(), "plant", plant, "a MultibodyPlant not yet finalized")
    require(plant.geometry_source_is_registered(), "plant", plant,
            "a MultibodyPlant registered with a SceneGraph (use AddMultibodyPlant), "
            "so that the feet can touch the ground")

    parser = HumanoidParser(plant)
    (instance,) = parser.AddModels(url=HumanoidNames.URL)

    _CheckModelMatchesBody(plant, instance, p.body)
    for hip in HumanoidNames.HIPS:
        plant.GetJointActuatorByName(hip, instance).set_effort_limit(p.body.hip_torque_max_Nm)

    hip_height = -_PoseInTrunkAtZero(plant, instance, HumanoidNames.SOLES[0]).translation()[2]
    AddSagittalBase(plant, plant.GetBodyByName(HumanoidNames.TRUNK, instance), hip_height,
                    base=p.base)
    if p.add_ground:
        AddGround(plant, parameters=p)
    return instance


def AddSagittalBase(plant: MultibodyPlant, trunk, hip_height_m: float, *,
                    base: str = "planar") -> Joint:
    """Joins `trunk` (a body of a biped standing straight, every joint at zero) to the
    world by the base joint named HumanoidNames.BASE, whose default pose puts the trunk
    frame `hip_height_m` (m) above x = 0 of the ground, upright.

    `base="planar"`: a PlanarJoint whose frame F has F_x = W_x, F_y = W_z, F_z = -W_y
    (its coordinates are x, z of the trunk frame and -theta; see the module
    docstring); `"floating"`: a QuaternionFloatingJoint.

    Returns:
        The base joint.
    """
    require(base in _BASES, "base", base, f"one of {_BASES}")
    instance = trunk.model_instance()
    if base == "planar":
        X_WF = RigidTransform(RotationMatrix.MakeXRotation(math.pi / 2))
        F = plant.AddFrame(FixedOffsetFrame("base_plane", plant.world_frame(), X_WF, instance))
        M = plant.AddFrame(FixedOffsetFrame("base_plane_on_trunk", trunk.body_frame(), X_WF,
                                            instance))
        joint = plant.AddJoint(PlanarJoint(HumanoidNames.BASE, F, M))
        joint.set_default_pose([0.0, hip_height_m], 0.0)
    else:
        joint = plant.AddJoint(QuaternionFloatingJoint(HumanoidNames.BASE,
                                                       plant.world_frame(),
                                                       trunk.body_frame()))
        joint.SetDefaultPose(RigidTransform([0.0, 0.0, hip_height_m]))
    return joint


def AddGround(plant: MultibodyPlant, *, parameters: HumanoidParameters) -> None:
    """Adds the ground to `plant`: a box whose top face is the plane z = 0, with the
    friction, stiffness and dissipation of `parameters`."""
    p = parameters
    properties = ProximityProperties()
    AddContactMaterial(dissipation=p.ground_dissipation_spm,
                       point_stiffness=p.ground_stiffness_Npm,
                       friction=CoulombFriction(p.ground_friction, p.ground_friction),
                       properties=properties)
    properties.AddProperty("material", "relaxation_time", p.ground_relaxation_time_s)
    # A box rather than a HalfSpace: Drake warns that rigid half spaces get no
    # deformable contact, on every plant. Its top face is the plane z = 0.
    world = plant.world_body()
    X_WG = RigidTransform([0.0, 0.0, -0.5 * _GROUND_SIZE_M[2]])
    plant.RegisterCollisionGeometry(world, X_WG, Box(*_GROUND_SIZE_M),
                                    HumanoidNames.GROUND, properties)
    plant.RegisterVisualGeometry(world, X_WG, Box(*_GROUND_SIZE_M), HumanoidNames.GROUND,
                                 np.array([0.85, 0.85, 0.8, 1.0]))


def _PoseInTrunkAtZero(plant: MultibodyPlant, instance: ModelInstanceIndex,
                       frame_name: str) -> RigidTransform:
    """X_TF: pose in the trunk frame of the frame `frame_name` with all joints at zero.

    Walks the kinematic tree from the frame's body up to the trunk using the joints'
    fixed frames, so it works before Finalize().
    """
    frame = plant.GetFrameByName(frame_name, instance)
    X = frame.GetFixedPoseInBodyFrame()
    body = frame.body()
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK, instance)
    while body.index() != trunk.index():
        joint = _InboardJoint(plant, instance, body)
        X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
        X_CM = joint.frame_on_child().GetFixedPoseInBodyFrame()
        X = X_PF @ X_CM.inverse() @ X
        body = joint.parent_body()
    return X


def _InboardJoint(plant: MultibodyPlant, instance: ModelInstanceIndex, body) -> Joint:
    for name in HumanoidNames.JOINTS:
        joint = plant.GetJointByName(name, instance)
        if joint.child_body().index() == body.index():
            return joint
    raise KeyError(f"no humanoid joint has {body.name()} as its child")


def _CheckModelMatchesBody(plant: MultibodyPlant, instance: ModelInstanceIndex,
                           body: BodyParameters) -> None:
    """Raises ParameterError where the parsed model differs from `body` (Table I)."""
    mass = sum(plant.get_body(i).default_mass() for i in plant.GetBodyIndices(instance))
    require(math.isclose(body.mass_kg, mass, rel_tol=1e-6), "HumanoidParameters.body.mass_kg",
            body.mass_kg, f"{mass}, the mass of the shipped model")
    for heel, toe, sole in zip(HumanoidNames.HEELS, HumanoidNames.TOES, HumanoidNames.SOLES):
        x_heel = plant.GetFrameByName(heel, instance).GetFixedPoseInBodyFrame().translation()[0]
        x_toe = plant.GetFrameByName(toe, instance).GetFixedPoseInBodyFrame().translation()[0]
        x_sole = plant.GetFrameByName(sole, instance).GetFixedPoseInBodyFrame().translation()[0]
        require(math.isclose(body.foot_length_m, x_toe - x_heel, abs_tol=1e-9),
                "HumanoidParameters.body.foot_length_m", body.foot_length_m,
                f"{x_toe - x_heel}, the foot length of the shipped model")
        require(math.isclose(body.ankle_from_heel_m, x_sole - x_heel, abs_tol=1e-9),
                "HumanoidParameters.body.ankle_from_heel_m", body.ankle_from_heel_m,
                f"{x_sole - x_heel}, the heel-to-ankle distance of the shipped model")


def SetTrunkPose(plant: MultibodyPlant, context: Context, X_WT: RigidTransform) -> None:
    """Sets the base joint so that the trunk frame T has pose X_WT in the world.

    With the planar base only the sagittal part of X_WT is kept: its x and z, and its
    pitch about y (the y translation and any roll or yaw are dropped).

    Args:
        plant: a finalized plant with the humanoid added by AddHumanoid.
        context: the plant's context to write.
        X_WT: the pose of the trunk frame in the world.
    """
    base = plant.GetJointByName(HumanoidNames.BASE)
    if isinstance(base, PlanarJoint):
        X_WF = base.frame_on_parent().CalcPoseInWorld(context)
        X_TM = base.frame_on_child().GetFixedPoseInBodyFrame()
        X_FM = X_WF.inverse() @ X_WT @ X_TM
        R = X_FM.rotation().matrix()
        base.set_pose(context, X_FM.translation()[:2], math.atan2(R[1, 0], R[0, 0]))
    else:
        base.SetPose(context, X_WT)


def StandingPosition(plant: MultibodyPlant, *,
                     parameters: Optional[BodyParameters] = None) -> np.ndarray:
    """The plant's positions with the humanoid standing, feet flat, CoM above mid-foot.

    Both ankles sit at x = 0 with the soles on the ground; the legs are straight and the
    trunk is in line with them; the whole body above the ankles leans forward by phi
    (a rotation about the ankles' axis) so that the whole-body CoM is
    `parameters.standing_com_from_ankle_m` in front of the ankles. Above the ankles the
    bodies' CoM u (relative to the ankle, upright) rotates to
    x = u_x cos(phi) + u_z sin(phi) while the feet's CoM stays put, so with
    m x_c = m_f f_x + m_u x:  phi = asin(c / |u|) - atan2(u_x, u_z),
    c = (m d - m_f f_x) / m_u, d the wanted CoM offset. The ankles are then at -phi
    (dorsiflexion), the trunk pitch at +phi. For Table I (d = 0.067 m) phi is 3.9 deg.

    Args:
        plant: a finalized plant with the humanoid added by AddHumanoid; other models'
            positions are left at their defaults.
        parameters: where the CoM should be; None means BodyParameters().

    Returns:
        The plant's position vector q (plant.num_positions()).

    Raises:
        ParameterError: if no lean within the ankles' limits puts the CoM there.
    """
    body = BodyParameters() if parameters is None else parameters
    instance = plant.GetModelInstanceByName(HumanoidNames.MODEL)
    context = plant.CreateDefaultContext()
    for name in HumanoidNames.JOINTS:
        plant.GetJointByName(name, instance).set_angle(context, 0.0)
    X_TS = _PoseInTrunkAtZero(plant, instance, HumanoidNames.SOLES[0])
    hip_height = -X_TS.translation()[2]
    x_hip = -X_TS.translation()[0]
    SetTrunkPose(plant, context, RigidTransform([x_hip, 0.0, hip_height]))

    ankle = plant.GetJointByName(HumanoidNames.ANKLES[0], instance)
    p_WA = ankle.frame_on_child().CalcPoseInWorld(context).translation()
    feet = [plant.GetBodyByName(name, instance) for name in HumanoidNames.FEET]
    m_f = sum(f.get_mass(context) for f in feet)
    p_WF = np.sum([f.get_mass(context) * (f.EvalPoseInWorld(context)
                                          @ f.CalcCenterOfMassInBodyFrame(context))
                   for f in feet], axis=0) / m_f
    m = plant.CalcTotalMass(context, [instance])
    m_u = m - m_f
    p_WC = plant.CalcCenterOfMassPositionInWorld(context, [instance])
    f_x = p_WF[0] - p_WA[0]
    u = (m * p_WC - m_f * p_WF) / m_u - p_WA
    c = (m * body.standing_com_from_ankle_m - m_f * f_x) / m_u
    radius = math.hypot(u[0], u[2])
    require(abs(c) < radius, "parameters.com_from_heel_m", body.com_from_heel_m,
            "a CoM position the body can reach by leaning at the ankles")
    phi = math.asin(c / radius) - math.atan2(u[0], u[2])
    lower, upper = ankle.position_lower_limits()[0], ankle.position_upper_limits()[0]
    require(lower <= -phi <= upper, "parameters.com_from_heel_m", body.com_from_heel_m,
            f"a CoM position reached with the ankles within [{lower}, {upper}] rad "
            f"(it needs {-phi:.3f} rad)")

    R_lean = RotationMatrix.MakeYRotation(phi)
    p_WT = p_WA + R_lean @ (np.array([x_hip, 0.0, hip_height]) - p_WA)
    SetTrunkPose(plant, context, RigidTransform(R_lean, p_WT))
    for name in HumanoidNames.ANKLES:
        plant.GetJointByName(name, instance).set_angle(context, -phi)
    return plant.GetPositions(context)
