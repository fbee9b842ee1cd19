"""BalanceMpcPlanner as a Drake system: its ports, values and failure behaviour."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.balance_mpc_planner import BalanceMpcPlanner
from balance_mpc.systems.plan import (LEFT, RIGHT, STATUS_NOT_STARTED, STATUS_OK,
                                      STATUS_UNRECOVERABLE, BalancePlan)
from balance_mpc.systems.lip_flywheel_plant import LipFlywheelPlant

B = BodyParameters()
X0 = B.standing_com_from_ankle_m


def test_ports_are_the_documented_api():
    """Port names and sizes are the documented ones, reachable through getters."""
    p = BalanceMpcPlanner()
    assert [p.get_input_port(i).get_name() for i in range(p.num_input_ports())] == \
        ["com_state", "trunk_state", "feet_state"]
    assert [p.get_input_port(i).size() for i in range(3)] == [3, 3, 8]
    names = [p.get_output_port(i).get_name() for i in range(p.num_output_ports())]
    assert names == ["plan", "com_reference", "trunk_reference", "cop_reference",
                     "trunk_torque_reference"]
    assert p.get_com_reference_output_port().size() == 3
    assert p.get_cop_reference_output_port().size() == 1
    assert p.get_feet_state_input_port().get_name() == "feet_state"
    assert p.get_plan_output_port().get_name() == "plan"


def fixed_context(planner, com, trunk=(0, 0, 0), feet=(0, 0, 0, 1, 0, 0, 0, 1)):
    ctx = planner.CreateDefaultContext()
    planner.get_com_state_input_port().FixValue(ctx, np.asarray(com, float))
    planner.get_trunk_state_input_port().FixValue(ctx, np.asarray(trunk, float))
    planner.get_feet_state_input_port().FixValue(ctx, np.asarray(feet, float))
    return ctx


def initialize(planner, ctx):
    """Runs the planner's initialisation event (its first plan) on ctx."""
    Simulator(planner, ctx).Initialize()


def test_fixvalue_then_eval_standing():
    """Standing at rest: after the initialisation update, the plan is OK, has no step,
    and the references at t = 0 are the measured state (CoP under the CoM, no hip
    torque)."""
    p = BalanceMpcPlanner()
    ctx = fixed_context(p, [X0, 0, 0])
    initialize(p, ctx)
    plan = p.get_plan_output_port().Eval(ctx)
    assert isinstance(plan, BalancePlan) and plan.status == STATUS_OK and not plan.steps
    np.testing.assert_allclose(p.get_com_reference_output_port().Eval(ctx), [X0, 0, 0],
                               atol=1e-9)
    assert p.get_cop_reference_output_port().Eval(ctx)[0] == pytest.approx(X0, abs=1e-6)
    assert p.get_trunk_torque_reference_output_port().Eval(ctx)[0] == \
        pytest.approx(0, abs=1e-6)


def test_pushed_plan_brakes_with_the_toes():
    """With a forward CoM velocity of 0.3 m/s the plan's first CoP moves towards the
    toes (ahead of the CoM) to brake, and the CoM reference slows down."""
    p = BalanceMpcPlanner()
    ctx = fixed_context(p, [X0, 0.3, 0])
    initialize(p, ctx)
    plan = p.get_plan_output_port().Eval(ctx)
    assert plan.cop[1] > X0 + 0.1
    assert plan.com_at(0.5)[1] < 0.3


def test_nan_in_a_port_is_a_clear_error():
    """A NaN on an input port raises ParameterError naming that port."""
    p = BalanceMpcPlanner()
    ctx = fixed_context(p, [X0, 0, 0], trunk=[np.nan, 0, 0])
    with pytest.raises(ParameterError, match="trunk_state"):
        initialize(p, ctx)


def test_plan_before_the_first_tick_is_not_started():
    """The plan of a default context, before the initialisation update (the first
    tick, at t = 0) has run, says so: status "not_started", cost NaN, never "ok"."""
    p = BalanceMpcPlanner(initial_com_m=X0)
    for plan in (p.GetPlan(p.CreateDefaultContext()),
                 p.get_plan_output_port().Eval(p.CreateDefaultContext())):
        assert plan.status == STATUS_NOT_STARTED and np.isnan(plan.cost)


@pytest.mark.parametrize("budget", [4, None])
def test_hopeless_state_is_unrecoverable_on_its_first_tick(budget):
    """With the CoM at 3 m/s over feet together (no schedule is feasible) the planner
    says "unrecoverable" from its first tick at t = 0 and at every tick after, with
    the real-time iteration's budget (4 QPs a tick) and with the converged search;
    no plan it holds that was never solved (cost NaN) says "ok"."""
    p = BalanceMpcPlanner(mpc=MpcParameters(max_qps_per_tick=budget), initial_com_m=X0)
    ctx = fixed_context(p, [X0, 3.0, 0])
    sim = Simulator(p, ctx)
    sim.Initialize()
    seen = []
    for t in (0.0, 0.05, 0.10, 0.15):
        if t > 0:
            sim.AdvanceTo(t + 1e-6)
        plan = p.GetPlan(ctx)
        seen.append((plan.status, plan.cost))
        assert plan.status == STATUS_UNRECOVERABLE, (t, plan.status, plan.message)
        assert "no schedule is feasible" in plan.message
    assert all(status != STATUS_OK for status, cost in seen if np.isnan(cost))


@pytest.mark.parametrize("budget", [4, None])
@pytest.mark.parametrize("lifted", [LEFT, RIGHT])
def test_a_foot_flagged_in_the_air_is_not_support(lifted, budget):
    """feet_state's in_contact: with both feet at x = 0 and one flagged in the air
    (in_contact = 0), the body at rest, the plan has that foot's swing in progress
    (lifted off by now) and landing within the horizon, the other foot does not lift
    off before it lands, and at every node up to that touch-down the plan's support
    is the grounded foot's sole alone and the CoP lies on it (the whole horizon
    checked, both search modes, either foot)."""
    p = BalanceMpcPlanner(mpc=MpcParameters(max_qps_per_tick=budget), initial_com_m=X0)
    feet = np.array([0, 0, 0, 1.0, 0, 0, 0, 1.0])
    feet[4 * lifted + 3] = 0.0
    ctx = fixed_context(p, [X0, 0, 0], feet=feet)
    initialize(p, ctx)
    plan = p.get_plan_output_port().Eval(ctx)
    assert plan.status == STATUS_OK
    assert plan.steps and plan.steps[0].foot == lifted, plan.steps
    first = plan.steps[0]
    assert first.liftoff_time_s <= 0.0 < first.touchdown_time_s < plan.end_time_s
    assert all(s.liftoff_time_s >= first.touchdown_time_s - 1e-9 for s in plan.steps[1:])
    other = 1 - lifted
    heel, toe = p.body.heel_from_ankle_m, p.body.toe_from_ankle_m
    airborne = plan.node_times_s <= first.touchdown_time_s + 1e-9
    assert airborne.sum() >= 3
    x = feet[4 * other]
    np.testing.assert_allclose(plan.support_min[airborne], x + heel, atol=1e-6)
    np.testing.assert_allclose(plan.support_max[airborne], x + toe, atol=1e-6)
    assert np.all(plan.cop[airborne] >= x + heel - 1e-4)
    assert np.all(plan.cop[airborne] <= x + toe + 1e-4)


def test_a_held_foot_keeps_its_swing_from_tick_to_tick():
    """A foot held in the air over several ticks is one swing: its lift-off stays at
    the first tick that saw it in the air, and its planned touch-down is later than
    the tick."""
    p = BalanceMpcPlanner(initial_com_m=X0)
    ctx = fixed_context(p, [X0, 0, 0], feet=(0, 0, 0, 0, 0, 0, 0, 1))
    sim = Simulator(p, ctx)
    sim.Initialize()
    for t in (0.05, 0.10):
        sim.AdvanceTo(t + 1e-6)
        plan = p.GetPlan(ctx)
        assert plan.steps[0].foot == LEFT and plan.steps[0].liftoff_time_s == 0.0
        assert plan.steps[0].touchdown_time_s > t


def test_bad_parameters_are_refused_at_construction():
    """Bad parameters fail when the planner is made, naming the field."""
    with pytest.raises(ParameterError, match="horizon_intervals"):
        BalanceMpcPlanner(mpc=MpcParameters(horizon_intervals=0))
    with pytest.raises(ParameterError, match="mass_kg"):
        BalanceMpcPlanner(body=BodyParameters(mass_kg=-3))


def test_outputs_have_no_direct_feedthrough():
    """The outputs read only the plan state and time: no algebraic loop when the
    planner's references feed a plant whose outputs feed the planner."""
    p = BalanceMpcPlanner()
    for i in range(p.num_output_ports()):
        for j in range(p.num_input_ports()):
            assert not p.HasDirectFeedthrough(j, i)


def test_drops_into_a_users_diagram():
    """The README's example: the planner wired to a LIP plant in a user's Diagram."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(LipFlywheelPlant(B, [X0, 0.2, 0, 0]))
    planner = builder.AddSystem(BalanceMpcPlanner(B, CostWeights(), MpcParameters(
        stepping=False), initial_com_m=X0))
    builder.Connect(plant.get_com_state_output_port(), planner.get_com_state_input_port())
    builder.Connect(plant.get_trunk_state_output_port(),
                    planner.get_trunk_state_input_port())
    builder.Connect(planner.get_cop_reference_output_port(), plant.get_cop_input_port())
    builder.Connect(planner.get_trunk_torque_reference_output_port(),
                    plant.get_trunk_torque_input_port())
    builder.ExportInput(planner.get_feet_state_input_port(), "feet")
    diagram = builder.Build()
    sim = Simulator(diagram)
    diagram.get_input_port(0).FixValue(sim.get_mutable_context(),
                                       np.array([0, 0, 0, 1, 0, 0, 0, 1.0]))
    sim.AdvanceTo(2.0)
    com = plant.get_com_state_output_port().Eval(
        plant.GetMyContextFromRoot(sim.get_context()))
    assert abs(com[1]) < 0.01 and com[0] < B.toe_from_ankle_m


def test_references_are_the_plans_values_bit_for_bit():
    """The reference ports (which evaluate the plan from plain floats, at every
    controller tick) equal the plan's own com_at / trunk_at and the CoP (8) and hip
    torque j thetaddot computed from them, exactly (np.array_equal), at times inside
    the horizon, on its nodes, before its start and past its end; and they follow
    the plan when the plan state changes (the plan table is a cache entry of the
    plan)."""
    p = BalanceMpcPlanner()
    ctx = fixed_context(p, [X0, 0.3, 0])
    initialize(p, ctx)
    rng = np.random.default_rng(0)
    n = 30
    times = np.cumsum(np.r_[0.2, rng.uniform(0.01, 0.1, n)])
    made_up = BalancePlan(
        start_time_s=float(times[0]), node_times_s=times, com=rng.normal(size=(n + 1, 3)),
        trunk=rng.normal(size=(n + 1, 3)), com_jerk=50 * rng.normal(size=n),
        trunk_jerk=50 * rng.normal(size=n), cop=np.zeros(n + 1),
        support_min=np.zeros(n + 1), support_max=np.zeros(n + 1))
    kc, kt = p._kc, p._kt
    j = p.body.trunk_inertia_kgm2
    for plan in (p.GetPlan(ctx), made_up):
        ctx.SetAbstractState(int(p._plan_index), plan)
        probe = np.r_[plan.node_times_s, rng.uniform(plan.node_times_s[0] - 0.5,
                                                      plan.end_time_s + 0.5, 200)]
        for t in probe:
            ctx.SetTime(float(t))
            c, th = plan.com_at(float(t)), plan.trunk_at(float(t))
            assert np.array_equal(p.get_com_reference_output_port().Eval(ctx), c)
            assert np.array_equal(p.get_trunk_reference_output_port().Eval(ctx), th)
            assert p.get_cop_reference_output_port().Eval(ctx)[0] == \
                c[0] - kc * c[2] - kt * th[2]
            assert p.get_trunk_torque_reference_output_port().Eval(ctx)[0] == j * th[2]


RTI_BUDGET = 4


def test_real_time_iteration_respects_its_budget_on_fig5():
    """With `max_qps_per_tick`, every tick of the Fig 5 recovery (reduced model, 1.5 m g
    for 0.05 s) solves at most that many QPs, a second check counting as
    CLARABEL_QP_COST (counts from TickStats, no timing); the push is recovered. The
    tick that finds no schedule (the swing foot too fast to land within its bound on
    acceleration) settles both of its daqp infeasibilities by Farkas certificates,
    without Clarabel."""
    from balance_mpc.diagrams.reduced_model import MakeReducedModelSimulation
    from balance_mpc.diagrams.scenario import Scenario
    from balance_mpc.models.parameters import CLARABEL_QP_COST
    sc = Scenario(mpc=MpcParameters(max_qps_per_tick=RTI_BUDGET))
    sim = MakeReducedModelSimulation(sc)
    core = sim.planner.core
    used, plans, checks = [], [], []
    plan = core.plan

    def counting(*args, **kwargs):
        out = plan(*args, **kwargs)
        used.append(core.stats.qp_solves + CLARABEL_QP_COST * core.stats.clarabel_solves)
        plans.append(out[0])
        checks.append((core.stats.clarabel_solves, core.stats.certificates))
        return out

    core.plan = counting
    simulator = Simulator(sim.diagram)
    simulator.AdvanceTo(sc.duration_s)
    assert len(used) >= 60
    assert max(used) <= RTI_BUDGET, used
    assert any(p.steps for p in plans)       # it stepped
    assert plans[-1].status == STATUS_OK and abs(plans[-1].com[0, 1]) < 0.05
    failed = [c for p, c in zip(plans, checks) if p.status != STATUS_OK]
    assert failed and all(second >= 2 and certified == second
                          for second, certified in failed), failed
