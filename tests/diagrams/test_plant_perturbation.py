"""The whole body's plant perturbations: the plant changes, the controller's model not."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from balance_mpc.diagrams.scenario import Scenario, load_scenario
from balance_mpc.diagrams.whole_body import (ApplyPlantPerturbation,
                                             MakePushRecoverySimulation,
                                             WholeBodyScenario)
from balance_mpc.models.errors import ParameterError, ScenarioError
from balance_mpc.models.humanoid import HumanoidNames
from balance_mpc.models.parameters import PlantPerturbation


def _simulation(**perturbation):
    sim = MakePushRecoverySimulation(WholeBodyScenario(
        plant_perturbation=PlantPerturbation(**perturbation)))
    simulator = Simulator(sim.diagram)
    root = simulator.get_mutable_context()
    ApplyPlantPerturbation(sim, root)
    return sim, simulator, root


def test_mass_and_com_change_the_plant_not_the_controller_model():
    """+10 % mass and -10 % trunk CoM offset change the simulated plant's mass and
    trunk CoM; the controller's model context keeps the nominal 76 kg and CoM."""
    sim, _, root = _simulation(mass_fraction=0.1, trunk_com_fraction=-0.1)
    plant = sim.plant
    instance = plant.GetBodyByName(HumanoidNames.TRUNK).model_instance()
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK)
    pc = plant.GetMyContextFromRoot(root)
    model = sim.controller.core.plant_context  # the controller's own context of the plant
    assert abs(plant.CalcTotalMass(pc, [instance]) - 1.1 * 76.0) < 1e-9
    assert abs(plant.CalcTotalMass(model, [instance]) - 76.0) < 1e-9
    np.testing.assert_allclose(trunk.CalcCenterOfMassInBodyFrame(pc),
                               0.9 * trunk.CalcCenterOfMassInBodyFrame(model), atol=1e-12)


def test_sensing_delay_gives_the_state_two_control_periods_old():
    """With a 2-tick delay the controller and estimator read, at t, the plant's state
    of t - 2 periods (2 ms each), and the delay starts full of the initial state."""
    sim, simulator, root = _simulation(sensing_delay_ticks=2)
    plant, delay = sim.plant, sim.sensing_delay
    x0 = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(root))
    np.testing.assert_array_equal(
        delay.get_output_port().Eval(delay.GetMyContextFromRoot(root)), x0)
    simulator.AdvanceTo(0.021)
    xa = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(root)).copy()
    simulator.AdvanceTo(0.025)
    sensed = delay.get_output_port().Eval(delay.GetMyContextFromRoot(root))
    np.testing.assert_array_equal(sensed, xa)
    assert not np.array_equal(
        sensed, plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(root)))


def test_ground_friction_reaches_the_ground_geometry():
    """PlantPerturbation.ground_friction is the ground's Coulomb friction."""
    sim, _, _ = _simulation(ground_friction=0.6)
    inspector = sim.scene_graph.model_inspector()
    ground = [g for g in sim.plant.GetCollisionGeometriesForBody(sim.plant.world_body())
              if inspector.GetName(g).endswith(HumanoidNames.GROUND)]
    assert len(ground) == 1
    friction = inspector.GetProximityProperties(ground[0]).GetProperty(
        "material", "coulomb_friction")
    assert friction.static_friction() == 0.6 and friction.dynamic_friction() == 0.6


@pytest.mark.parametrize("field, value", [("mass_fraction", 0.2),
                                          ("trunk_com_fraction", -0.15),
                                          ("sensing_delay_ticks", 3),
                                          ("ground_friction", 0.0)])
def test_bad_perturbations_name_the_field(field, value):
    """Out-of-range perturbations raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match=f"PlantPerturbation.{field}"):
        PlantPerturbation(**{field: value})


def test_reduced_model_refuses_a_plant_perturbation():
    """The reduced model has no plant to perturb: a scenario file asking for it fails
    naming the key."""
    with pytest.raises(ScenarioError, match="plant_perturbation"):
        load_scenario(data="model: reduced\nplant_perturbation: {mass_fraction: 0.05}")
    assert load_scenario(data="model: whole_body\nplant_perturbation: "
                              "{sensing_delay_ticks: 1}").plant_perturbation \
        == PlantPerturbation(sensing_delay_ticks=1)
    assert Scenario().plant_perturbation.is_nominal()
