"""Tests of the whole-body humanoid model and its loader (balance_mpc.models.humanoid)."""

import math
import os
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Role, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    DiscreteContactApproximation,
    MultibodyPlant,
)
from pydrake.multibody.tree import PdControllerGains, PlanarJoint
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.humanoid import (
    HumanoidParser,
    AddHumanoid,
    HumanoidNames,
    HumanoidPackageXml,
    HumanoidParameters,
    HumanoidPlantConfig,
    SetTrunkPose,
    StandingPosition,
)
from balance_mpc.models.parameters import BodyParameters, replace

TABLE_I = BodyParameters()






def MakePlant(parameters=None, time_step_s=1e-3):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(HumanoidPlantConfig(time_step_s), builder)
    instance = AddHumanoid(plant, parameters=parameters)
    plant.Finalize()
    return scene_graph, plant, instance


@pytest.fixture(scope="module")
def humanoid():
    """A finalized plant with the planar humanoid (networking denied by conftest)."""
    return MakePlant()


def test_loads_with_networking_denied():
    """The model loads with DRAKE_ALLOW_NETWORK=none, through this package's own
    package.xml, as package://balance_mpc/humanoid/...; it names no other package."""
    assert os.environ["DRAKE_ALLOW_NETWORK"] == "none"
    _, plant, instance = MakePlant()
    assert plant.GetModelInstanceName(instance) == HumanoidNames.MODEL
    assert HumanoidNames.URL == "package://balance_mpc/humanoid/planar_humanoid.urdf"
    package_dir = Path(HumanoidPackageXml()).parent
    urdf = (package_dir / "humanoid" / "planar_humanoid.urdf").read_text()
    assert "package://" not in urdf.replace("package://balance_mpc/", "")
    assert "drake_models" not in urdf
    package_map = Parser(MultibodyPlant(0.0)).package_map()
    package_map.AddPackageXml(HumanoidPackageXml())
    assert Path(package_map.GetPath(HumanoidNames.PACKAGE)).resolve() == package_dir
    # drake_models is only the empty stand-in: nothing of it could have been used.
    assert not any(Path(package_map.GetPath("drake_models")).iterdir())


def test_mass_and_bodies(humanoid):
    """The seven bodies of the brief exist and weigh 76 kg in all (Table I)."""
    _, plant, instance = humanoid
    context = plant.CreateDefaultContext()
    names = {plant.get_body(i).name() for i in plant.GetBodyIndices(instance)}
    assert names == set(HumanoidNames.BODIES)
    assert plant.CalcTotalMass(context, [instance]) == pytest.approx(TABLE_I.mass_kg, rel=1e-9)


def test_standing_straight_com_height(humanoid):
    """In the default context every joint is zero, the soles are on the ground and the
    whole-body CoM is 1.012 m +- 0.02 m high (Table I: h = 0.575 H); the model's own
    value (Winter's fractions) is 1.027 m."""
    _, plant, instance = humanoid
    context = plant.CreateDefaultContext()
    for name in HumanoidNames.JOINTS:
        assert plant.GetJointByName(name).get_angle(context) == 0.0
    for frame in HumanoidNames.HEELS + HumanoidNames.TOES:
        assert plant.GetFrameByName(frame).CalcPoseInWorld(context).translation()[2] == \
            pytest.approx(0.0, abs=1e-12)
    com = plant.CalcCenterOfMassPositionInWorld(context, [instance])
    assert com[2] == pytest.approx(TABLE_I.com_height_m, abs=0.02)
    assert com[2] == pytest.approx(1.027, abs=1e-3)


def test_foot_geometry_and_collision_shapes(humanoid):
    """Each sole is 0.268 m long (0.152 H), the ankle is a quarter of it (0.067 m) in
    front of the heel and 0.039 H above the sole; four contact spheres touch the sole at
    its heel and toe corners; every body has a collision shape."""
    scene_graph, plant, instance = humanoid
    context = plant.CreateDefaultContext()
    for ankle, heel, toe in zip(HumanoidNames.ANKLES, HumanoidNames.HEELS,
                                HumanoidNames.TOES):
        x_heel = plant.GetFrameByName(heel).CalcPoseInWorld(context).translation()[0]
        x_toe = plant.GetFrameByName(toe).CalcPoseInWorld(context).translation()[0]
        x_ankle = plant.GetJointByName(ankle).frame_on_child().CalcPoseInWorld(
            context).translation()[0]
        assert x_toe - x_heel == pytest.approx(TABLE_I.foot_length_m, abs=1e-12)
        assert x_ankle - x_heel == pytest.approx(TABLE_I.ankle_from_heel_m, abs=1e-12)
        assert x_ankle - x_heel == pytest.approx(0.25 * TABLE_I.foot_length_m, abs=1e-12)

    # The feet touch the ground through spheres whose lowest points are the sole's
    # corners; every other body has some collision shape.
    inspector = scene_graph.model_inspector()
    for name in HumanoidNames.BODIES:
        body = plant.GetBodyByName(name)
        ids = inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(body.index()),
                                      Role.kProximity)
        assert ids, f"{name} has no collision geometry"
        if name not in HumanoidNames.FEET:
            continue
        lowest = []
        for geometry in ids:
            sphere = inspector.GetShape(geometry)
            assert isinstance(sphere, Sphere)
            p_FS = inspector.GetPoseInFrame(geometry).translation()
            lowest.append(p_FS - [0.0, 0.0, sphere.radius()])
        lowest = np.array(lowest)
        np.testing.assert_allclose(lowest[:, 2], -0.039 * TABLE_I.height_m, atol=1e-12)
        assert lowest[:, 0].min() == pytest.approx(-TABLE_I.ankle_from_heel_m, abs=1e-12)
        assert lowest[:, 0].max() == pytest.approx(TABLE_I.toe_from_ankle_m, abs=1e-12)
        assert len(ids) == 4


def test_trunk_inertia_about_hip_axis(humanoid):
    """The trunk's inertia about the hips' pitch axis (through the trunk frame's origin,
    along y) is Table I's j = 8 kg m^2 (within 10 %; the model sets it exactly)."""
    _, plant, instance = humanoid
    context = plant.CreateDefaultContext()
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK)
    for hip in HumanoidNames.HIPS:
        joint = plant.GetJointByName(hip)
        assert joint.parent_body().index() == trunk.index()
        p_TH = joint.frame_on_parent().GetFixedPoseInBodyFrame().translation()
        assert p_TH[0] == 0.0 and p_TH[2] == 0.0        # the axis is the trunk's y axis
        np.testing.assert_array_equal(joint.revolute_axis(), [0.0, 1.0, 0.0])
    I_TTo_T = trunk.CalcSpatialInertiaInBodyFrame(context).CalcRotationalInertia()
    j = I_TTo_T.CopyToFullMatrix3()[1, 1]
    assert j == pytest.approx(TABLE_I.trunk_inertia_kgm2, rel=0.10)
    assert j == pytest.approx(TABLE_I.trunk_inertia_kgm2, rel=1e-6)


def test_joints_limits_and_actuators(humanoid):
    """Six revolute joints about +y, each with position limits and an actuator of the
    joint's name whose torque limit is 190 N m at the hips (Table I), 250 N m at the
    knees and 200 N m at the ankles; the hips cover the paper's trunk range."""
    _, plant, instance = humanoid
    efforts = {"hip": TABLE_I.hip_torque_max_Nm, "knee": 250.0, "ankle": 200.0}
    assert plant.num_actuators() == 6
    for name in HumanoidNames.JOINTS:
        joint = plant.GetJointByName(name)
        np.testing.assert_array_equal(joint.revolute_axis(), [0.0, 1.0, 0.0])
        lower, upper = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        assert math.isfinite(lower) and math.isfinite(upper) and lower < upper
        actuator = plant.GetJointActuatorByName(name)
        assert actuator.joint().name() == name
        assert actuator.effort_limit() == efforts[name.split("_")[0]]
    for hip in HumanoidNames.HIPS:
        joint = plant.GetJointByName(hip)
        # trunk pitch = -hip angle with vertical legs
        assert joint.position_lower_limits()[0] <= -TABLE_I.theta_max_rad
        assert joint.position_upper_limits()[0] >= -TABLE_I.theta_min_rad


def test_hip_torque_limit_read_from_body_parameters():
    """The hips' torque limit is BodyParameters.hip_torque_max_Nm, not a second copy."""
    body = replace(TABLE_I, hip_torque_max_Nm=150.0)
    _, plant, _ = MakePlant(HumanoidParameters(body=body))
    for hip in HumanoidNames.HIPS:
        assert plant.GetJointActuatorByName(hip).effort_limit() == 150.0


def test_body_parameters_must_match_the_model():
    """A BodyParameters the shipped model does not match raises ParameterError naming
    the field."""
    for field, value in (("mass_kg", 60.0), ("foot_length_m", 0.25),
                         ("ankle_from_heel_m", 0.05)):
        builder = DiagramBuilder()
        plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), builder)
        with pytest.raises(ParameterError, match=f"HumanoidParameters.body.{field}"):
            AddHumanoid(plant, parameters=HumanoidParameters(
                body=replace(TABLE_I, **{field: value})))


def test_bad_parameters_and_plants():
    """Bad loader options and unusable plants raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match="HumanoidParameters.base"):
        HumanoidParameters(base="wheeled")
    with pytest.raises(ParameterError, match="HumanoidParameters.ground_friction"):
        HumanoidParameters(ground_friction=-1.0)
    with pytest.raises(ParameterError, match="plant"):
        AddHumanoid(MultibodyPlant(1e-3))          # no SceneGraph: no contact
    with pytest.raises(ParameterError, match="time_step_s"):
        HumanoidPlantConfig(0.0)


def test_discrete_sap_plant(humanoid):
    """The plant finalizes as a discrete plant with a 1 ms step and SAP contact."""
    _, plant, _ = humanoid
    assert plant.is_finalized()
    assert plant.time_step() == 1e-3
    assert plant.num_continuous_states() == 0
    assert plant.CreateDefaultContext().num_discrete_state_groups() >= 1
    assert plant.get_discrete_contact_approximation() == DiscreteContactApproximation.kSap


def test_planar_base(humanoid):
    """The base is a PlanarJoint in the world's x-z plane: its coordinates are the
    hips' x and z and minus the trunk pitch, and SetTrunkPose round-trips a pose."""
    _, plant, instance = humanoid
    base = plant.GetJointByName(HumanoidNames.BASE)
    assert isinstance(base, PlanarJoint) and plant.num_positions() == 3 + 6
    context = plant.CreateDefaultContext()
    X_WT = RigidTransform(RotationMatrix.MakeYRotation(0.3), [0.2, 0.0, 0.8])
    SetTrunkPose(plant, context, X_WT)
    np.testing.assert_allclose(base.get_translation(context), [0.2, 0.8], atol=1e-12)
    assert base.get_rotation(context) == pytest.approx(-0.3, abs=1e-12)
    X = plant.GetBodyByName(HumanoidNames.TRUNK).EvalPoseInWorld(context)
    assert X.IsNearlyEqualTo(X_WT, 1e-12)
    # Positive trunk pitch tilts the trunk's top forward (+x).
    assert X.rotation().matrix()[0, 2] > 0


@pytest.mark.parametrize("base", ["planar", "floating"])
def test_standing_position(base):
    """StandingPosition puts both soles flat on the ground, the ankles at x = 0 and the
    CoM above mid-foot (0.134 m from the heel), for the planar and the floating base."""
    _, plant, instance = MakePlant(HumanoidParameters(base=base))
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, StandingPosition(plant))
    for heel, toe, ankle in zip(HumanoidNames.HEELS, HumanoidNames.TOES,
                                HumanoidNames.ANKLES):
        p_heel = plant.GetFrameByName(heel).CalcPoseInWorld(context).translation()
        p_toe = plant.GetFrameByName(toe).CalcPoseInWorld(context).translation()
        assert p_heel[2] == pytest.approx(0.0, abs=1e-12)
        assert p_toe[2] == pytest.approx(0.0, abs=1e-12)
        p_ankle = plant.GetJointByName(ankle).frame_on_child().CalcPoseInWorld(
            context).translation()
        assert p_ankle[0] == pytest.approx(0.0, abs=1e-12)
        assert p_heel[0] == pytest.approx(-TABLE_I.ankle_from_heel_m, abs=1e-12)
    com = plant.CalcCenterOfMassPositionInWorld(context, [instance])
    assert com[0] == pytest.approx(TABLE_I.com_from_heel_m - TABLE_I.ankle_from_heel_m,
                                   abs=1e-9)
    lean = plant.GetJointByName(HumanoidNames.ANKLES[0]).get_angle(context)
    assert -0.1 < lean < 0.0                    # a slight forward lean (dorsiflexion)


def test_standing_simulation_feet_carry_the_weight():
    """Standing with the joints held by the actuators' PD controllers for 0.3 s, the
    body touches the ground on its feet only: after settling the feet's normal contact
    forces sum to m g within 5 % (each foot carries some), the soles sink less than
    2 mm and the hips stay within 1 cm of their start height."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), builder)
    instance = AddHumanoid(plant)
    for name in HumanoidNames.JOINTS:
        plant.GetJointActuatorByName(name).set_controller_gains(
            PdControllerGains(p=1e4, d=300.0))
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, StandingPosition(plant))
    q_joints = [plant.GetJointByName(n).get_angle(plant_context) for n in HumanoidNames.JOINTS]
    plant.get_desired_state_input_port(instance).FixValue(
        plant_context, np.concatenate([q_joints, np.zeros(6)]))
    plant.get_actuation_input_port(instance).FixValue(plant_context, np.zeros(6))
    hip_height = plant.GetBodyByName(HumanoidNames.TRUNK).EvalPoseInWorld(
        plant_context).translation()[2]

    Simulator(diagram, context).AdvanceTo(0.3)

    results = plant.get_contact_results_output_port().Eval(plant_context)
    feet = {plant.GetBodyByName(n).index(): n for n in HumanoidNames.FEET}
    normal = {n: 0.0 for n in HumanoidNames.FEET}
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        bodies = {info.bodyA_index(), info.bodyB_index()}
        assert bodies & set(feet), "only the feet touch anything"
        foot = feet[(bodies & set(feet)).pop()]
        # contact_force() acts on body B; nhat_BA_W points from B into A.
        normal[foot] += -info.contact_force().dot(info.point_pair().nhat_BA_W)
    weight = TABLE_I.mass_kg * np.linalg.norm(plant.gravity_field().gravity_vector())
    assert sum(normal.values()) == pytest.approx(weight, rel=0.05)
    assert min(normal.values()) > 0.25 * weight
    for frame in HumanoidNames.HEELS + HumanoidNames.TOES:
        z = plant.GetFrameByName(frame).CalcPoseInWorld(plant_context).translation()[2]
        assert -2e-3 < z < 2e-3
    z_hip = plant.GetBodyByName(HumanoidNames.TRUNK).EvalPoseInWorld(
        plant_context).translation()[2]
    assert z_hip == pytest.approx(hip_height, abs=0.01)


def test_loads_offline_without_any_drake_models_cache(tmp_path, monkeypatch):
    """A user's machine with DRAKE_ALLOW_NETWORK=none and an empty download cache: a
    bare Parser refuses to be built (Drake wants drake_models cached), the humanoid's
    still loads, and its package map has no drake_models left to fetch."""
    monkeypatch.setenv("DRAKE_ALLOW_NETWORK", "none")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "empty_cache"))
    with pytest.raises(RuntimeError, match="drake_models"):
        Parser(MultibodyPlant(0.0))
    _, plant, instance = MakePlant()
    assert plant.num_positions(instance) > 0
    parser = HumanoidParser(MultibodyPlant(0.0))
    assert not parser.package_map().Contains("drake_models")
    assert parser.package_map().Contains(HumanoidNames.PACKAGE)
    assert os.environ["DRAKE_ALLOW_NETWORK"] == "none"
