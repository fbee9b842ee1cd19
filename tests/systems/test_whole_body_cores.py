"""Tests of the whole-body systems' plain-Python cores (balance_mpc.systems.whole_body):
each on its own, without a LeafSystem, and each shell as a thin caller of its core."""

import math

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from balance_mpc import systems
from balance_mpc.diagrams.builders import InitialPositions
from balance_mpc.models.humanoid import AddHumanoid, HumanoidNames, HumanoidPlantConfig
from balance_mpc.models.parameters import BodyParameters
from balance_mpc.systems.whole_body import (HumanoidStateEstimator,
                                            HumanoidStateEstimatorCore, WholeBodyController,
                                            WholeBodyControllerCore)

BODY = BodyParameters()
G = BODY.gravity_mps2
ANKLE_HEIGHT_M = 0.039 * BODY.height_m
X_COM = BODY.standing_com_from_ankle_m
ON_GROUND = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
FLAT_FEET = np.array([0.0, ANKLE_HEIGHT_M, 0.0, 0.0, ANKLE_HEIGHT_M, 0.0])


@pytest.fixture(scope="module")
def humanoid():
    """A finalized humanoid plant and its initial stance q0 (feet flat, knees bent)."""
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), DiagramBuilder())
    AddHumanoid(plant)
    plant.Finalize()
    return plant, InitialPositions(plant, BODY)


def _solve(core, state, cop, last=None):
    xddot = G / BODY.com_height_m * (X_COM - cop)
    last = np.zeros(core.num_actuators) if last is None else last
    return core.Solve(0.0, state, np.array([X_COM, 0.0, xddot]), np.zeros(3), cop,
                      ON_GROUND, FLAT_FEET, None, last)


def test_controller_core_alone_realises_the_planned_cop(humanoid):
    """Hand-checkable, the core alone: standing still with the LIP's CoM acceleration
    for a CoP z, (g/h)(c - z), one Solve returns torques within the effort limits and a
    record whose QP's CoP is z (within 5 mm) on both supports."""
    plant, q0 = humanoid
    core = WholeBodyControllerCore(plant, nominal_positions=q0)
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    for z in (0.02, X_COM, 0.15):
        u, tick = _solve(core, state, z)
        assert tick.solver == "daqp" and tick.supports == (True, True)
        assert tick.cop_m == pytest.approx(z, abs=5e-3)
        assert u.shape == (plant.num_actuators(),)
        assert np.all(np.abs(u) <= core.effort_limits + 1e-9)


def test_controller_core_keeps_the_last_torques_when_the_qp_fails(humanoid):
    """When the QP fails, Solve returns the last torques it is given, unchanged, and a
    record whose solver is "failed"."""
    plant, q0 = humanoid
    core = WholeBodyControllerCore(plant, nominal_positions=q0)
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    last = np.linspace(-5.0, 5.0, plant.num_actuators())
    core._qp.solve = lambda *args: (None, "failed", "daqp: x; clarabel: y")
    u, tick = _solve(core, state, X_COM, last)
    assert tick.solver == "failed" and math.isnan(tick.cop_m)
    np.testing.assert_array_equal(u, last)


def test_controller_shell_gives_the_core_torques(humanoid):
    """The LeafSystem is a thin shell: its periodic update's torques are, bit for bit,
    those of a core of its own built alike, at the same inputs."""
    plant, q0 = humanoid
    controller = WholeBodyController(plant, nominal_positions=q0)
    context = controller.CreateDefaultContext()
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    cop = 0.05
    xddot = G / BODY.com_height_m * (X_COM - cop)
    controller.get_state_input_port().FixValue(context, state)
    controller.get_com_reference_input_port().FixValue(context, [X_COM, 0.0, xddot])
    controller.get_trunk_reference_input_port().FixValue(context, np.zeros(3))
    controller.get_cop_reference_input_port().FixValue(context, [cop])
    controller.get_feet_state_input_port().FixValue(context, ON_GROUND)
    controller.get_feet_pose_input_port().FixValue(context, FLAT_FEET)
    u_shell = controller.EvalUniquePeriodicDiscreteUpdate(context).value(0).copy()
    u_core, _ = _solve(WholeBodyControllerCore(plant, nominal_positions=q0), state, cop)
    np.testing.assert_array_equal(u_shell, u_core)


def test_estimator_core_alone(humanoid):
    """The estimator core on a plant context of the caller's: the CoM state is the
    plant's CoM and its velocity (xddot 0 without contact forces, f_x / m with them),
    the trunk pitch is the base's pitch coordinate (qz = -theta), and with no contact
    sums the feet, flat on the ground, are in contact at their ankles' x."""
    plant, q0 = humanoid
    core = HumanoidStateEstimatorCore(plant)
    context = plant.CreateDefaultContext()
    q = q0.copy()
    base = plant.GetJointByName(HumanoidNames.BASE)
    q[base.position_start() + 2] = -0.1  # the trunk pitched 0.1 rad forward
    plant.SetPositions(context, q)
    assert core.ContactSums(None) == (None, None)
    p_WC = plant.CalcCenterOfMassPositionInWorld(context)
    com = core.ComState(context, None)
    assert com[0] == pytest.approx(p_WC[0], abs=1e-12) and com[1:] == [0.0, 0.0]
    m = plant.CalcTotalMass(context)
    assert core.ComState(context, np.array([30.0, 0.0, 0.0]))[2] == pytest.approx(30.0 / m)
    assert core.ComHeight(context)[0] == pytest.approx(p_WC[2], abs=1e-12)
    assert core.TrunkState(context) == pytest.approx([0.1, 0.0, 0.0], abs=1e-12)
    plant.SetPositions(context, q0)
    feet = core.FeetState(context, None)
    assert feet[[3, 7]].tolist() == [1.0, 1.0]
    ankles = [plant.GetJointByName(n).frame_on_child().CalcPoseInWorld(context)
              .translation()[0] for n in HumanoidNames.ANKLES]
    assert feet[[0, 4]] == pytest.approx(ankles, abs=1e-12)
    assert core.FeetState(context, [0.0, 100.0])[[3, 7]].tolist() == [0.0, 1.0]


def test_estimator_shell_gives_the_core_outputs(humanoid):
    """The estimator's LeafSystem is a thin shell: each output port equals the core's
    answer at the same state."""
    plant, q0 = humanoid
    estimator = HumanoidStateEstimator(plant)
    context = estimator.CreateDefaultContext()
    v = np.linspace(-0.2, 0.3, plant.num_velocities())
    estimator.get_state_input_port().FixValue(context, np.r_[q0, v])
    plant_context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(plant_context, np.r_[q0, v])
    core = estimator.core
    for port, expected in (
            (estimator.get_com_state_output_port(), core.ComState(plant_context, None)),
            (estimator.get_trunk_state_output_port(), core.TrunkState(plant_context)),
            (estimator.get_feet_state_output_port(), core.FeetState(plant_context, None)),
            (estimator.get_com_height_output_port(), core.ComHeight(plant_context))):
        np.testing.assert_array_equal(port.Eval(context), expected)


def test_package_exports_the_whole_body_names():
    """Users import from the package: balance_mpc.systems re-exports the whole-body
    systems and cores under the names balance_mpc.systems.whole_body gives them, and
    the planner loop's LeafSystems; every exported name exists."""
    from balance_mpc.systems import whole_body
    assert set(whole_body.__all__) <= set(systems.__all__)
    assert {"BalanceMpcPlanner", "SwingFootInterpolator", "PushSource",
            "LipFlywheelPlant", "PlanLogger", "BalancePlan"} <= set(systems.__all__)
    assert all(hasattr(systems, name) for name in systems.__all__)
    for name in whole_body.__all__:
        assert getattr(systems, name) is getattr(whole_body, name), name
