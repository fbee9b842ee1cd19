"""Tests of PushSource (balance_mpc.systems.push_source)."""

import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, PortDataType
from pydrake.systems.primitives import Integrator

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.humanoid import (
    AddHumanoid,
    HumanoidNames,
    HumanoidParameters,
    HumanoidPlantConfig,
)
from balance_mpc.models.parameters import GRAVITY, PushParameters
from balance_mpc.systems.push_source import MIN_DURATION_S, PushSource

MASS = 76.0
PUSH = PushParameters()               # 1.5 m g forward, from 0.1 s for 0.05 s
F_PUSH = 1.5 * MASS * GRAVITY         # 1118.34 N




def MakeHumanoid(gravity=True, add_ground=True):
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), builder)
    instance = AddHumanoid(plant, parameters=HumanoidParameters(add_ground=add_ground))
    if not gravity:
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    plant.Finalize()
    return builder, plant, instance


def ForceAt(source, t):
    context = source.CreateDefaultContext()
    context.SetTime(t)
    return source.get_force_output_port().Eval(context)


def test_ports_without_plant():
    """Without a plant there is one output, `force`, a 3-vector; asking for the
    spatial_forces port raises ParameterError."""
    source = PushSource(PUSH, MASS)
    assert source.num_input_ports() == 0
    assert source.num_output_ports() == 1
    port = source.get_force_output_port()
    assert port.get_name() == "force" and port.size() == 3
    assert port.get_data_type() == PortDataType.kVectorValued
    assert source.GetOutputPort("force").get_index() == port.get_index()
    with pytest.raises(ParameterError, match="plant"):
        source.get_spatial_forces_output_port()


def test_ports_with_plant():
    """With a plant there is also `spatial_forces`, an abstract port holding a list of
    ExternallyAppliedSpatialForce, connectable to the plant's applied_spatial_force."""
    builder, plant, _ = MakeHumanoid()
    source = builder.AddSystem(PushSource(PUSH, MASS, plant=plant))
    assert source.num_output_ports() == 2
    port = source.get_spatial_forces_output_port()
    assert port.get_name() == "spatial_forces"
    assert port.get_data_type() == PortDataType.kAbstractValued
    assert source.body_index == plant.GetBodyByName(HumanoidNames.TRUNK).index()
    builder.Connect(port, plant.get_applied_spatial_force_input_port())
    builder.Build()


def test_force_before_during_after_the_window():
    """The force is zero before 0.1 s, 1.5 m g forward on [0.1, 0.15), zero from 0.15 s
    on; the push direction is normalised."""
    for t, expected in ((0.0, 0.0), (0.0999, 0.0), (0.1, F_PUSH), (0.125, F_PUSH),
                        (0.1499, F_PUSH), (0.15, 0.0), (0.3, 0.0)):
        np.testing.assert_allclose(ForceAt(PushSource(PUSH, MASS), t), [expected, 0, 0],
                                   rtol=1e-12)
    slanted = PushParameters(magnitude_body_weights=1.0, direction_W=[-1.0, 0.0, 1.0],
                             start_time_s=0.0, duration_s=0.2)
    f = ForceAt(PushSource(slanted, 50.0), 0.1)
    np.testing.assert_allclose(f, 50.0 * GRAVITY * np.array([-1.0, 0.0, 1.0]) / math.sqrt(2))
    # Times that are the window's edges up to round-off count as the edges.
    assert ForceAt(PushSource(PUSH, MASS), 0.1 - 1e-13)[0] == F_PUSH
    assert ForceAt(PushSource(PUSH, MASS), 0.15 - 1e-13)[0] == 0.0


def test_spatial_forces_values():
    """spatial_forces holds one force on the trunk at p_BoBq_B, with no torque, whose
    translational part is the `force` output at every time."""
    _, plant, _ = MakeHumanoid()
    source = PushSource(PUSH, MASS, plant=plant)
    context = source.CreateDefaultContext()
    for t in (0.05, 0.12, 0.2):
        context.SetTime(t)
        (force,) = source.get_spatial_forces_output_port().Eval(context)
        assert force.body_index == plant.GetBodyByName(HumanoidNames.TRUNK).index()
        np.testing.assert_array_equal(force.p_BoBq_B, source.p_BoBq_B)
        np.testing.assert_array_equal(force.F_Bq_W.rotational(), np.zeros(3))
        np.testing.assert_array_equal(force.F_Bq_W.translational(),
                                      source.get_force_output_port().Eval(context))
    # The value type is the one the plant's input port takes.
    value = source.get_spatial_forces_output_port().Allocate()
    assert isinstance(value, AbstractValue)


def test_default_application_point_is_at_the_standing_com():
    """By default the push acts on the trunk at the point that, standing straight in
    the default context, coincides with the whole-body CoM (1.027 m high); with
    `height_m` it is straight above or below the CoM at that height."""
    _, plant, instance = MakeHumanoid()
    context = plant.CreateDefaultContext()
    p_WCcm = plant.CalcCenterOfMassPositionInWorld(context, [instance])
    X_WT = plant.GetBodyByName(HumanoidNames.TRUNK).EvalPoseInWorld(context)

    source = PushSource(PUSH, MASS, plant=plant)
    np.testing.assert_allclose(X_WT @ source.p_BoBq_B, p_WCcm, atol=1e-12)
    assert p_WCcm[2] == pytest.approx(1.027, abs=1e-3)

    high = PushSource(PushParameters(height_m=1.3), MASS, plant=plant)
    np.testing.assert_allclose(X_WT @ high.p_BoBq_B, [p_WCcm[0], p_WCcm[1], 1.3], atol=1e-12)

    given = PushSource(PUSH, MASS, plant=plant, p_BoBq_B=[0.1, 0.0, 0.4])
    np.testing.assert_array_equal(given.p_BoBq_B, [0.1, 0.0, 0.4])


def test_floating_humanoid_velocity_jump_is_impulse_over_mass():
    """The humanoid floating in zero gravity (planar base, no ground, joints free),
    pushed at the default point for 0.05 s by the 1 ms SAP plant, gains a CoM velocity
    of impulse / mass = 1.5 g 0.05 s = 0.736 m/s within 2 %; nothing moves before the
    push. One plant step is 2 % of this impulse, so a 0.1 % check also shows that
    exactly 50 steps applied it (what is left is the O(h) momentum drift of the
    time-stepping of the articulated body, whose legs swing during the push)."""
    builder, plant, instance = MakeHumanoid(gravity=False, add_ground=False)
    source = builder.AddSystem(PushSource(PUSH, MASS, plant=plant))
    builder.Connect(source.get_spatial_forces_output_port(),
                    plant.get_applied_spatial_force_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    plant.get_actuation_input_port(instance).FixValue(plant_context, np.zeros(6))

    simulator.AdvanceTo(PUSH.start_time_s)
    v_before = plant.CalcCenterOfMassTranslationalVelocityInWorld(plant_context, [instance])
    np.testing.assert_allclose(v_before, np.zeros(3), atol=1e-12)
    simulator.AdvanceTo(PUSH.start_time_s + PUSH.duration_s + 0.001)
    v_after = plant.CalcCenterOfMassTranslationalVelocityInWorld(plant_context, [instance])

    expected = F_PUSH * PUSH.duration_s / MASS
    assert v_after[0] - v_before[0] == pytest.approx(expected, rel=0.02)
    assert v_after[0] - v_before[0] == pytest.approx(expected, rel=1e-3)
    assert abs(v_after[2]) < 1e-3


def test_variable_step_integrator_does_not_step_over_the_push():
    """A continuous plant under a variable-step integrator allowed 1 s steps: a free
    5 kg body still gets impulse / mass within 2 % (the window's events end steps at
    its edges; with no force before, the integrator would otherwise step over it)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    body = plant.AddRigidBody("box", SpatialInertia(5.0, np.zeros(3),
                                                    UnitInertia.SolidBox(0.2, 0.2, 0.2)))
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    plant.Finalize()
    source = builder.AddSystem(PushSource(PUSH, MASS, plant=plant, body_index=body.index()))
    np.testing.assert_array_equal(source.p_BoBq_B, np.zeros(3))   # the body's CoM
    builder.Connect(source.get_spatial_forces_output_port(),
                    plant.get_applied_spatial_force_input_port())
    simulator = Simulator(builder.Build())
    simulator.get_mutable_integrator().set_maximum_step_size(1.0)
    simulator.AdvanceTo(0.5)
    v = plant.GetVelocities(plant.GetMyContextFromRoot(simulator.get_context()))
    assert v[3] == pytest.approx(F_PUSH * PUSH.duration_s / 5.0, rel=0.02)


def _IntegratePush(push: PushParameters, end_time_s: float):
    """(impulse x (N s), integration steps taken) of the push's force integrated to
    `end_time_s` by Drake's variable-step RK3 at the reduced model's accuracy."""
    builder = DiagramBuilder()
    source = builder.AddSystem(PushSource(push, MASS))
    impulse = builder.AddSystem(Integrator(3))
    builder.Connect(source.get_force_output_port(), impulse.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.get_mutable_integrator().set_target_accuracy(1e-9)
    simulator.AdvanceTo(end_time_s)
    J = impulse.get_output_port().Eval(impulse.GetMyContextFromRoot(
        simulator.get_context()))
    return J[0], simulator.get_num_steps_taken()


def test_the_steps_do_not_multiply_as_the_push_shortens():
    """A push of 1e-7 s (the shortest allowed) under a variable-step integrator gives
    its impulse within 1e-4, in at most twice the integration steps of the default
    0.05 s push over the same time (the window's events are at its two edges, not one
    every duration_s: 1e4 steps in 1 ms)."""
    short = PushParameters(duration_s=MIN_DURATION_S)
    end = short.start_time_s + 1e-3
    J, steps = _IntegratePush(short, end)
    assert J == pytest.approx(F_PUSH * MIN_DURATION_S, rel=1e-4)
    assert steps <= 2 * _IntegratePush(PUSH, end)[1]


def test_a_push_too_short_to_resolve_is_refused():
    """A push shorter than 1e-7 s, or than the time step of the discrete plant it
    pushes, raises ParameterError naming push.duration_s and the least allowed."""
    with pytest.raises(ParameterError, match=r"push.duration_s .* at least 1e-07 s"):
        PushSource(PushParameters(duration_s=5e-8), MASS)
    _, plant, _ = MakeHumanoid()
    step = plant.time_step()
    with pytest.raises(ParameterError, match=rf"push.duration_s .* at least the plant's "
                                             rf"time step, {step:g} s"):
        PushSource(PushParameters(duration_s=0.5 * step), MASS, plant=plant)
    PushSource(PushParameters(duration_s=step), MASS, plant=plant)


def test_bad_input_raises_parameter_error_naming_the_field():
    """Bad pushes, masses, bodies and points raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match="PushParameters.duration_s"):
        PushParameters(duration_s=-0.05)
    changed = PushParameters()
    changed.duration_s = -0.05                 # a plain dataclass: re-validated on use
    with pytest.raises(ParameterError, match="PushParameters.duration_s"):
        PushSource(changed, MASS)
    changed = PushParameters()
    changed.start_time_s = -1.0
    with pytest.raises(ParameterError, match="PushParameters.start_time_s"):
        PushSource(changed, MASS)
    with pytest.raises(ParameterError, match="push"):
        PushSource({"duration_s": 0.05}, MASS)
    for mass in (0.0, -76.0, math.nan):
        with pytest.raises(ParameterError, match="mass_kg"):
            PushSource(PUSH, mass)
    with pytest.raises(ParameterError, match="gravity_mps2"):
        PushSource(PUSH, MASS, gravity_mps2=0.0)

    _, plant, _ = MakeHumanoid()
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK).index()
    with pytest.raises(ParameterError, match="body_index"):
        PushSource(PUSH, MASS, body_index=trunk)
    with pytest.raises(ParameterError, match="p_BoBq_B"):
        PushSource(PUSH, MASS, p_BoBq_B=[0.0, 0.0, 1.0])
    with pytest.raises(ParameterError, match="body_index"):
        PushSource(PUSH, MASS, plant=plant, body_index=plant.world_body().index())
    with pytest.raises(ParameterError, match="p_BoBq_B"):
        PushSource(PUSH, MASS, plant=plant, p_BoBq_B=[0.0, math.inf, 1.0])
    with pytest.raises(ParameterError, match="plant"):
        PushSource(PUSH, MASS, plant=MultibodyPlant(1e-3))      # not finalized
    no_trunk = MultibodyPlant(1e-3)
    no_trunk.Finalize()
    with pytest.raises(ParameterError, match="body_index"):
        PushSource(PUSH, MASS, plant=no_trunk)
