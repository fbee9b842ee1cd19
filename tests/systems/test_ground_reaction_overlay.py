"""Tests of GroundReaction and RecoveryOverlay (balance_mpc.systems.whole_body)."""

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.multibody.tree import RevoluteJoint
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from balance_mpc.diagrams.builders import InitialPositions
from balance_mpc.models.humanoid import AddHumanoid, HumanoidNames, HumanoidPlantConfig
from balance_mpc.models.parameters import BodyParameters, PushParameters
from balance_mpc.systems.push_source import PushSource
from balance_mpc.systems.whole_body import (GR_COP, GR_FX, GR_FZ, GR_LEFT_N, GR_OTHER,
                                            GR_RIGHT_N, GroundReaction, RecoveryOverlay)

BODY = BodyParameters()


def test_ground_reaction_of_a_rigid_stance():
    """Static equilibrium, an independent check: the humanoid with its joints locked,
    standing on flat feet for 0.5 s, gets from the ground its weight (f_z = m g within
    1 %, f_x within 1 N), the feet carry it all (left + right = f_z, no other body
    touches) and the CoP is below the CoM (within 2 mm), as the moments demand."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), builder)
    AddHumanoid(plant)
    plant.Finalize()
    meter = builder.AddNamedSystem("ground_reaction", GroundReaction(plant))
    builder.Connect(plant.get_contact_results_output_port(),
                    meter.get_contact_results_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(root)
    plant.SetPositions(plant_context, InitialPositions(plant, BODY))
    for i in plant.GetJointIndices():
        joint = plant.get_joint(i)
        if isinstance(joint, RevoluteJoint):
            joint.Lock(plant_context)
    simulator.AdvanceTo(0.5)
    out = meter.get_ground_reaction_output_port().Eval(meter.GetMyContextFromRoot(root))
    weight = plant.CalcTotalMass(plant_context) * BODY.gravity_mps2
    assert meter.get_ground_reaction_output_port().size() == 6
    assert out[GR_FZ] == pytest.approx(weight, rel=0.01)
    assert abs(out[GR_FX]) < 1.0
    assert out[GR_LEFT_N] + out[GR_RIGHT_N] == pytest.approx(out[GR_FZ], rel=1e-9)
    assert out[GR_OTHER] == 0.0
    assert not meter.TouchesOtherBodies(
        plant.get_contact_results_output_port().Eval(plant_context))
    com_x = plant.CalcCenterOfMassPositionInWorld(plant_context)[0]
    assert out[GR_COP] == pytest.approx(com_x, abs=2e-3)


class _RecordingMeshcat:
    """The Meshcat calls RecoveryOverlay makes, kept: objects, transforms, properties."""

    def __init__(self):
        self.objects, self.transforms, self.properties = {}, {}, {}

    def SetObject(self, path, shape, rgba):
        self.objects[path] = shape

    def SetTransform(self, path, X):
        self.transforms[path] = X

    def SetProperty(self, path, name, value):
        self.properties[(path, name)] = value


def test_overlay_draws_the_com_the_cop_and_the_acting_push():
    """What the overlay draws: the CoM marker at the plant's CoM (in front, y = 0.15),
    the CoP marker at the ground reaction's CoP x, and the push arrow only while the
    push acts, along it and ending at its application point on the trunk."""
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), DiagramBuilder())
    AddHumanoid(plant)
    plant.Finalize()
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK)
    push = PushSource(PushParameters(start_time_s=0.1, duration_s=0.05), BODY.mass_kg,
                      plant=plant, body_index=trunk.index(), p_BoBq_B=[0.0, 0.0, 0.2])
    meshcat = _RecordingMeshcat()
    overlay = RecoveryOverlay(meshcat, plant, [push], [np.array([0.0, 0.0, 0.2])], 0.01)
    assert {"overlay/com", "overlay/cop", "overlay/push"} <= set(meshcat.objects)
    context = overlay.CreateDefaultContext()
    q0 = InitialPositions(plant, BODY)
    overlay.get_state_input_port().FixValue(
        context, np.r_[q0, np.zeros(plant.num_velocities())])
    overlay.get_ground_reaction_input_port().FixValue(context, [0, 0, 0.04, 0, 0, 0])
    simulator = Simulator(overlay, context)
    simulator.Initialize()  # the periodic drawing at t = 0
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, q0)
    c = plant.CalcCenterOfMassPositionInWorld(plant_context)
    np.testing.assert_allclose(meshcat.transforms["overlay/com"].translation(),
                               [c[0], 0.15, c[2]], atol=1e-12)
    assert meshcat.transforms["overlay/cop"].translation()[0] == pytest.approx(0.04)
    assert meshcat.properties[("overlay/push", "visible")] is False
    simulator.AdvanceTo(0.125)  # drawn last at 0.12 s, while the push acts
    assert meshcat.properties[("overlay/push", "visible")] is True
    X = meshcat.transforms["overlay/push"]
    p_WQ = trunk.EvalPoseInWorld(plant_context) @ np.array([0.0, 0.0, 0.2])
    np.testing.assert_allclose(X.rotation().matrix()[:, 2], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(X.translation() + [0.15, 0.0, 0.0], p_WQ, atol=1e-12)
