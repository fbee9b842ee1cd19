"""Tests of HumanoidStateEstimator (balance_mpc.systems.whole_body.estimator_system)."""

import math

import numpy as np
import pytest
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddRigidHydroelasticProperties,
    Box,
    ProximityProperties,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.humanoid import (
    AddHumanoid,
    HumanoidNames,
    HumanoidPlantConfig,
    SetTrunkPose,
    StandingPosition,
)
from balance_mpc.models.parameters import BodyParameters
from balance_mpc.systems.whole_body.estimator_system import HumanoidStateEstimator

TABLE_I = BodyParameters()
E = HumanoidStateEstimator
THIGH_M = 0.245 * TABLE_I.height_m     # hip -> knee (Winter: 0.245 H)






def MakePlant(contact_model="point"):
    builder = DiagramBuilder()
    config = HumanoidPlantConfig()
    config.contact_model = contact_model
    plant, scene_graph = AddMultibodyPlant(config, builder)
    instance = AddHumanoid(plant)
    return builder, plant, scene_graph, instance


class Estimate:
    """Evaluates an estimator at a plant state, with or without contact results."""

    def __init__(self, plant):
        self.plant = plant
        self.estimator = HumanoidStateEstimator(plant)
        self.context = self.estimator.CreateDefaultContext()

    def __call__(self, plant_context, contact_results=None):
        self.estimator.get_state_input_port().FixValue(
            self.context, self.plant.GetPositionsAndVelocities(plant_context))
        if contact_results is not None:
            self.estimator.get_contact_results_input_port().FixValue(self.context,
                                                                     contact_results)
        e = self.estimator
        return dict(com=e.get_com_state_output_port().Eval(self.context),
                    trunk=e.get_trunk_state_output_port().Eval(self.context),
                    feet=e.get_feet_state_output_port().Eval(self.context),
                    height=e.get_com_height_output_port().Eval(self.context))


@pytest.fixture(scope="module")
def humanoid():
    _, plant, _, instance = MakePlant()
    plant.Finalize()
    return plant, instance


def test_ports(humanoid):
    """Inputs `state` (the plant's [q; v]) and `contact_results`; outputs com_state (3),
    trunk_state (3), feet_state (8) and com_height (1), each by name."""
    plant, _ = humanoid
    e = HumanoidStateEstimator(plant)
    assert e.get_state_input_port().get_name() == "state"
    assert e.get_state_input_port().size() == plant.num_multibody_states()
    assert e.get_contact_results_input_port().get_name() == "contact_results"
    for port, name, size in ((e.get_com_state_output_port(), "com_state", 3),
                             (e.get_trunk_state_output_port(), "trunk_state", 3),
                             (e.get_feet_state_output_port(), "feet_state", 8),
                             (e.get_com_height_output_port(), "com_height", 1)):
        assert port.get_name() == name and port.size() == size
        assert e.GetOutputPort(name).get_index() == port.get_index()
    assert (E.FOOT_X, E.FOOT_XDOT, E.FOOT_XDDOT, E.FOOT_IN_CONTACT) == (0, 1, 2, 3)


def test_standing(humanoid):
    """Standing (StandingPosition, at rest): the CoM x and height are the plant's CoM
    (x 0.067 m in front of the ankles, i.e. above mid-foot), the trunk pitch is the
    ankles' forward lean, the feet x are the ankle frames' x (0), both feet are in
    contact (soles on z = 0) and every rate is 0."""
    plant, instance = humanoid
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, StandingPosition(plant))
    out = Estimate(plant)(context)

    p_WCcm = plant.CalcCenterOfMassPositionInWorld(context, [instance])
    np.testing.assert_allclose(out["com"], [p_WCcm[0], 0.0, 0.0], atol=1e-12)
    assert out["com"][0] == pytest.approx(TABLE_I.standing_com_from_ankle_m, abs=1e-9)
    np.testing.assert_allclose(out["height"], [p_WCcm[2]], atol=1e-12)
    lean = -plant.GetJointByName(HumanoidNames.ANKLES[0]).get_angle(context)
    np.testing.assert_allclose(out["trunk"], [lean, 0.0, 0.0], atol=1e-12)
    for side, ankle in enumerate(HumanoidNames.ANKLES):
        x_ankle = plant.GetJointByName(ankle).frame_on_child().CalcPoseInWorld(
            context).translation()[0]
        np.testing.assert_allclose(out["feet"][4 * side:4 * side + 4], [x_ankle, 0, 0, 1],
                                   atol=1e-12)
        assert x_ankle == pytest.approx(0.0, abs=1e-12)


def test_moving_and_pitched(humanoid):
    """Hand-checked motions. Translating the straight body at 0.5 m/s forward: CoM and
    feet xdot are 0.5. A trunk pitched 0.3 rad forward turning at 0.2 rad/s: theta =
    0.3, thetadot = 0.2 (the planar base's angle is minus the pitch)."""
    plant, _ = humanoid
    estimate = Estimate(plant)
    context = plant.CreateDefaultContext()
    base = plant.GetJointByName(HumanoidNames.BASE)
    base.set_translational_velocity(context, [0.5, 0.0])
    out = estimate(context)
    assert out["com"][1] == pytest.approx(0.5, abs=1e-12)
    assert out["feet"][E.FOOT_XDOT] == pytest.approx(0.5, abs=1e-12)
    assert out["feet"][4 + E.FOOT_XDOT] == pytest.approx(0.5, abs=1e-12)

    context = plant.CreateDefaultContext()
    SetTrunkPose(plant, context, RigidTransform(RotationMatrix.MakeYRotation(0.3),
                                                [0.0, 0.0, 1.5]))
    base.set_angular_velocity(context, -0.2)
    out = estimate(context)
    np.testing.assert_allclose(out["trunk"], [0.3, 0.2, 0.0], atol=1e-12)


def test_feet_from_kinematics(humanoid):
    """Without contact results, contact is the sole (heel or toe) lower than 5 mm. The
    right hip flexed by 0.5 rad and its knee by 0.5 rad lift the right foot, flat, and
    move its ankle to x = l_thigh sin(0.5) = 0.207 m; lifting the whole body by 0.1 m
    takes both feet off, and 4 mm of lift keeps them on."""
    plant, _ = humanoid
    estimate = Estimate(plant)
    context = plant.CreateDefaultContext()
    plant.GetJointByName(HumanoidNames.HIPS[1]).set_angle(context, -0.5)
    plant.GetJointByName(HumanoidNames.KNEES[1]).set_angle(context, 0.5)
    feet = estimate(context)["feet"]
    np.testing.assert_allclose(feet[0:4], [0.0, 0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(feet[4:8], [THIGH_M * math.sin(0.5), 0.0, 0.0, 0.0],
                               atol=1e-9)

    for lift, on in ((0.004, 1.0), (0.1, 0.0)):
        context = plant.CreateDefaultContext()
        base = plant.GetJointByName(HumanoidNames.BASE)
        base.set_translation(context, base.get_translation(context) + [0.0, lift])
        feet = estimate(context)["feet"]
        assert feet[E.FOOT_IN_CONTACT] == on and feet[4 + E.FOOT_IN_CONTACT] == on
        assert estimate(context)["com"][2] == 0.0    # no contact results: xddot is 0


def test_with_contact_results_from_a_simulation():
    """With the plant's contact results connected: standing, both feet carry more
    than 20 N; com xddot (the contact forces over m) equals the CoM acceleration of
    the plant's last step, (v_n - v_(n-1)) / h, both while the PD-held body settles
    and while new ankle targets drive it backward; a foot lifted off carries none."""
    builder, plant, _, instance = MakePlant()
    for name in HumanoidNames.JOINTS:
        plant.GetJointActuatorByName(name).set_controller_gains(
            PdControllerGains(p=1e4, d=300.0))
    plant.Finalize()
    estimator = builder.AddSystem(HumanoidStateEstimator(plant))
    builder.Connect(plant.get_state_output_port(), estimator.get_state_input_port())
    builder.Connect(plant.get_contact_results_output_port(),
                    estimator.get_contact_results_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(root)
    estimator_context = estimator.GetMyContextFromRoot(root)
    plant.SetPositions(plant_context, StandingPosition(plant))
    q = np.array([plant.GetJointByName(n).get_angle(plant_context)
                  for n in HumanoidNames.JOINTS])
    desired = plant.get_desired_state_input_port(instance)
    desired.FixValue(plant_context, np.concatenate([q, np.zeros(6)]))
    plant.get_actuation_input_port(instance).FixValue(plant_context, np.zeros(6))
    h = plant.time_step()

    def EstimatedAndStepAcceleration():
        v_prev = plant.CalcCenterOfMassTranslationalVelocityInWorld(plant_context, [instance])
        simulator.AdvanceTo(root.get_time() + h)
        v_now = plant.CalcCenterOfMassTranslationalVelocityInWorld(plant_context, [instance])
        com = estimator.get_com_state_output_port().Eval(estimator_context)
        return com[2], (v_now[0] - v_prev[0]) / h

    simulator.AdvanceTo(0.2)
    feet = estimator.get_feet_state_output_port().Eval(estimator_context)
    assert feet[E.FOOT_IN_CONTACT] == 1.0 and feet[4 + E.FOOT_IN_CONTACT] == 1.0
    estimated, step = EstimatedAndStepAcceleration()
    assert estimated == pytest.approx(step, rel=1e-4, abs=1e-6)

    # Plantar-flex both ankles' targets by 0.05 rad: friction drives the body backward.
    ankles = np.isin(HumanoidNames.JOINTS, HumanoidNames.ANKLES)
    desired.FixValue(plant_context, np.concatenate([q + 0.05 * ankles, np.zeros(6)]))
    simulator.AdvanceTo(root.get_time() + 10 * h)
    estimated, step = EstimatedAndStepAcceleration()
    assert step < -0.5                               # a real acceleration to check
    assert estimated == pytest.approx(step, rel=1e-4)

    # Lift the right foot off the ground: one step later (the plant reports the
    # contact forces of its last step) it carries no force.
    plant.GetJointByName(HumanoidNames.KNEES[1]).set_angle(plant_context, 1.0)
    simulator.AdvanceTo(root.get_time() + h)
    feet = estimator.get_feet_state_output_port().Eval(estimator_context)
    assert feet[E.FOOT_IN_CONTACT] == 1.0 and feet[4 + E.FOOT_IN_CONTACT] == 0.0


def test_hydroelastic_contact_results_are_refused():
    """Contact results holding hydroelastic contacts raise ParameterError naming
    contact_results (the estimator reads point contacts only)."""
    builder, plant, _, instance = MakePlant(contact_model="hydroelastic_with_fallback")
    # A compliant hydroelastic pad under the left foot, pressed into a rigid
    # hydroelastic block: the one hydroelastic contact of the plant.
    pad = ProximityProperties()
    AddCompliantHydroelasticProperties(0.02, 1e6, pad)
    pad.AddProperty("material", "coulomb_friction", CoulombFriction(1.0, 1.0))
    plant.RegisterCollisionGeometry(plant.GetBodyByName(HumanoidNames.FEET[0]),
                                    RigidTransform([0.067, 0.0, -0.06]), Sphere(0.02),
                                    "hydroelastic_pad", pad)
    block = ProximityProperties()
    AddRigidHydroelasticProperties(0.05, block)
    block.AddProperty("material", "coulomb_friction", CoulombFriction(1.0, 1.0))
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.067, 0.084, -0.05]),
                                    Box(0.2, 0.2, 0.1), "hydroelastic_block", block)
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    plant.get_actuation_input_port(instance).FixValue(plant_context, np.zeros(6))
    simulator.AdvanceTo(plant.time_step())
    results = plant.get_contact_results_output_port().Eval(plant_context)
    assert results.num_hydroelastic_contacts() > 0
    estimate = Estimate(plant)
    with pytest.raises(ParameterError, match="contact_results"):
        estimate(plant_context, results)


def test_bad_construction():
    """An unfinalized plant, a plant without the humanoid or bad thresholds raise
    ParameterError naming the argument."""
    with pytest.raises(ParameterError, match="plant"):
        HumanoidStateEstimator(MultibodyPlant(1e-3))
    empty = MultibodyPlant(1e-3)
    empty.Finalize()
    with pytest.raises(ParameterError, match="plant"):
        HumanoidStateEstimator(empty)
    _, plant, _, _ = MakePlant()
    plant.Finalize()
    with pytest.raises(ParameterError, match="contact_force_threshold_N"):
        HumanoidStateEstimator(plant, contact_force_threshold_N=-1.0)
    with pytest.raises(ParameterError, match="sole_height_threshold_m"):
        HumanoidStateEstimator(plant, sole_height_threshold_m=math.nan)


def test_names_of_another_biped():
    """Interface: given BipedNames, the estimator reads another biped (the small biped,
    whose parts have other names): its com_state and com_height are the plant's CoM,
    its feet_state x the ankles' x; the humanoid's default names are refused on it
    with the field's name, and so is a name missing from it."""
    from balance_mpc.models.biped_names import BipedNames
    from balance_mpc.models.small_biped import SMALL_BIPED_NAMES, AddSmallBiped

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), builder)
    AddSmallBiped(plant)
    plant.Finalize()
    with pytest.raises(ParameterError, match=r"BipedNames\.trunk"):
        HumanoidStateEstimator(plant)
    with pytest.raises(ParameterError, match=r"BipedNames\.heels\[0\]"):
        HumanoidStateEstimator(plant, names=BipedNames(
            trunk="torso", leg_joints=SMALL_BIPED_NAMES.leg_joints,
            feet=SMALL_BIPED_NAMES.feet, heels=("heel_left", "r_heel"),
            toes=SMALL_BIPED_NAMES.toes))
    estimator = HumanoidStateEstimator(plant, names=SMALL_BIPED_NAMES)
    assert estimator.names == SMALL_BIPED_NAMES
    plant_context = plant.CreateDefaultContext()
    q = plant.GetPositions(plant_context)
    q[plant.GetJointByName("l_knee_pitch").position_start()] = 0.3
    q[plant.GetJointByName("l_ankle_pitch").position_start()] = -0.3  # the foot flat
    plant.SetPositions(plant_context, q)
    context = estimator.CreateDefaultContext()
    estimator.get_state_input_port().FixValue(
        context, plant.GetPositionsAndVelocities(plant_context))
    p_WC = plant.CalcCenterOfMassPositionInWorld(plant_context)
    assert estimator.get_com_state_output_port().Eval(context)[0] == \
        pytest.approx(p_WC[0], abs=1e-12)
    assert estimator.get_com_height_output_port().Eval(context)[0] == \
        pytest.approx(p_WC[2], abs=1e-12)
    feet = estimator.get_feet_state_output_port().Eval(context)
    for side, name in enumerate(SMALL_BIPED_NAMES.ankles):
        x = plant.GetJointByName(name).frame_on_child().CalcPoseInWorld(plant_context) \
            .translation()[0]
        assert feet[4 * side] == pytest.approx(x, abs=1e-12)
    # The bent left knee lifts the flat left sole 1.6 cm; the right one stands.
    assert feet[3] == 0.0 and feet[7] == 1.0
