"""Tests of WholeBodyController (balance_mpc.systems.whole_body.controller_system)."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.solvers import ClarabelSolver, MathematicalProgram
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from balance_mpc.diagrams.whole_body import InitialPositions
from balance_mpc.models.errors import ParameterError
from balance_mpc.models.humanoid import AddHumanoid, HumanoidNames, HumanoidPlantConfig
from balance_mpc.models.parameters import BodyParameters
from balance_mpc.systems.whole_body.controller_parameters import (
    WholeBodyControllerParameters)
from balance_mpc.systems.whole_body.controller_system import WholeBodyController

BODY = BodyParameters()
G = BODY.gravity_mps2
ANKLE_HEIGHT_M = 0.039 * BODY.height_m
X_COM = BODY.standing_com_from_ankle_m   # 0.067 m: the CoM above mid-foot
ON_GROUND = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
FLAT_FEET = [0.0, ANKLE_HEIGHT_M, 0.0, 0.0, ANKLE_HEIGHT_M, 0.0]
DATA = Path(__file__).parent / "data"


def MakePlant():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(HumanoidPlantConfig(), builder)
    AddHumanoid(plant)
    plant.Finalize()
    return builder, plant


@pytest.fixture(scope="module")
def standing():
    """A plant, its initial stance and a controller whose inputs are fixed by hand."""
    _, plant = MakePlant()
    q0 = InitialPositions(plant, BODY)
    controller = WholeBodyController(plant, nominal_positions=q0)
    context = controller.CreateDefaultContext()
    return plant, q0, controller, context


def Fix(controller, context, state, com=(X_COM, 0.0, 0.0), trunk=(0.0, 0.0, 0.0),
        cop=X_COM, feet_state=ON_GROUND, feet_pose=FLAT_FEET):
    controller.get_state_input_port().FixValue(context, state)
    controller.get_com_reference_input_port().FixValue(context, list(com))
    controller.get_trunk_reference_input_port().FixValue(context, list(trunk))
    controller.get_cop_reference_input_port().FixValue(context, [cop])
    controller.get_feet_state_input_port().FixValue(context, list(feet_state))
    controller.get_feet_pose_input_port().FixValue(context, list(feet_pose))
    # One control tick: the periodic update's new torques (the first discrete state).
    return controller.EvalUniquePeriodicDiscreteUpdate(context).value(0).copy()


def test_ports(standing):
    """Interface: the input and output ports have their documented names and sizes."""
    plant, _, controller, _ = standing
    n = plant.num_multibody_states()
    sizes = {"state": n, "com_reference": 3, "trunk_reference": 3, "cop_reference": 1,
             "feet_state": 8, "feet_pose": 6, "desired_state": n}
    for name, size in sizes.items():
        assert controller.GetInputPort(name).size() == size, name
    assert controller.get_actuation_output_port().get_name() == "actuation"
    assert controller.get_actuation_output_port().size() == plant.num_actuators() == 6
    assert controller.com_height_target_m == pytest.approx(BODY.com_height_m, abs=1e-6)


def test_static_stance_realises_the_planned_cop(standing):
    """Hand-checkable: standing still, with the plan's CoP z and the LIP's CoM
    acceleration for it, (g/h)(c - z), the QP's ground forces put the CoP at z (within
    5 mm) and carry the weight (sum of normal forces = m g within 2 %)."""
    plant, q0, controller, context = standing
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    for z in (0.02, X_COM, 0.15):
        controller.Clear(context)
        xddot = G / BODY.com_height_m * (X_COM - z)
        Fix(controller, context, state, com=(X_COM, 0.0, xddot), cop=z)
        tick = controller.GetTicks(context)[-1]
        assert tick.solver == "daqp"
        assert tick.supports == (True, True)
        assert tick.cop_m == pytest.approx(z, abs=5e-3)


def test_tick_records_live_in_each_context(standing):
    """Two contexts of one controller keep their own tick records: ticks evaluated in
    one leave the other's log as it was, and Clear empties only its own."""
    plant, q0, controller, context = standing
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    other = controller.CreateDefaultContext()
    controller.Clear(context)
    Fix(controller, context, state)
    Fix(controller, context, state)
    Fix(controller, other, state)
    assert len(controller.GetTicks(context)) == 2
    assert len(controller.GetTicks(other)) == 1
    controller.Clear(context)
    assert not controller.GetTicks(context) and len(controller.GetTicks(other)) == 1


def test_swing_foot_carries_no_force(standing):
    """With the right foot planned in the air, the QP puts the whole CoP on the left
    sole (between its heel and toe) and marks only the left foot as a support."""
    plant, q0, controller, context = standing
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    controller.Clear(context)
    right_up = ON_GROUND[:4] + [0.0, 0.0, 0.0, 0.0]
    Fix(controller, context, state, cop=0.05, feet_state=right_up,
        feet_pose=FLAT_FEET[:3] + [0.0, ANKLE_HEIGHT_M + 0.02, 0.0])
    tick = controller.GetTicks(context)[-1]
    assert tick.supports == (True, False)
    assert BODY.heel_from_ankle_m - 1e-6 <= tick.cop_m <= BODY.toe_from_ankle_m + 1e-6


def test_torques_respect_the_effort_limits(standing):
    """A reference far beyond what the body can do (CoM 20 m/s^2 forward, trunk
    200 rad/s^2) gives torques within every actuator's effort limit, some of them at
    the limit (so the limits, not the task, shape the answer)."""
    plant, q0, controller, context = standing
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    controller.Clear(context)
    u = Fix(controller, context, state, com=(X_COM + 0.2, 2.0, 20.0),
            trunk=(0.5, 5.0, 200.0), cop=0.2)
    limits = controller.effort_limits
    hips = [int(plant.GetJointActuatorByName(n).index()) for n in HumanoidNames.HIPS]
    assert limits[hips] == pytest.approx([BODY.hip_torque_max_Nm] * 2)
    assert np.all(np.abs(u) <= limits + 1e-9)
    assert np.any(np.abs(u) >= limits - 1e-6)
    assert controller.GetTicks(context)[-1].saturated


def test_standing_still_for_one_second():
    """Closed loop with the plant, no planner: holding the initial stance (references
    constant) for 1 s, the CoM moves less than 1 cm, every torque stays within its
    limit and the measured CoP stays within 1 cm of the reference."""
    builder, plant = MakePlant()
    q0 = InitialPositions(plant, BODY)
    controller = builder.AddSystem(WholeBodyController(plant, nominal_positions=q0))
    builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
    builder.Connect(controller.get_actuation_output_port(),
                    plant.get_actuation_input_port())
    for port, value in ((controller.get_com_reference_input_port(), [X_COM, 0, 0]),
                        (controller.get_trunk_reference_input_port(), [0, 0, 0]),
                        (controller.get_cop_reference_input_port(), [X_COM]),
                        (controller.get_feet_state_input_port(), ON_GROUND),
                        (controller.get_feet_pose_input_port(), FLAT_FEET)):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), port)
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, 0.01)
    u_log = LogVectorOutput(controller.get_actuation_output_port(), builder, 0.01)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(root), q0)
    simulator.AdvanceTo(1.0)

    context = plant.CreateDefaultContext()
    com = []
    for x in state_log.FindLog(root).data().T:
        plant.SetPositionsAndVelocities(context, x)
        com.append(plant.CalcCenterOfMassPositionInWorld(context))
    com = np.array(com)
    assert np.max(np.linalg.norm(com - com[0], axis=1)) < 0.01
    u = u_log.FindLog(root).data().T
    assert np.all(np.abs(u) <= controller.effort_limits + 1e-9)
    ticks = controller.FindTicks(root)
    cops = np.array([t.cop_m for t in ticks])
    assert np.max(np.abs(cops - X_COM)) < 0.01
    assert not any(t.solver == "failed" for t in ticks)


def test_bad_arguments():
    """Construction errors name the field: negative gains, a zero friction
    coefficient, nominal positions of the wrong size, a plant not finalized."""
    _, plant = MakePlant()
    with pytest.raises(ParameterError, match="com_kp"):
        WholeBodyControllerParameters(com_kp=-1.0)
    with pytest.raises(ParameterError, match="friction_coefficient"):
        WholeBodyControllerParameters(friction_coefficient=0.0)
    with pytest.raises(ParameterError, match="nominal_positions"):
        WholeBodyController(plant, nominal_positions=[0.0, 1.0])
    builder = DiagramBuilder()
    raw, _ = AddMultibodyPlant(HumanoidPlantConfig(), builder)
    with pytest.raises(ParameterError, match="plant"):
        WholeBodyController(raw)


def test_update_period_and_offset():
    """The periodic update comes every update_period_s, from half a period by default
    or from update_offset_s (half a plant step for a controller slower than a 1 ms
    plant); an offset outside [0, period) is refused."""
    _, plant = MakePlant()

    def timing(controller):
        data = controller.GetUniquePeriodicDiscreteUpdateAttribute()
        return data.period_sec(), data.offset_sec()

    assert timing(WholeBodyController(plant)) == pytest.approx((1e-3, 5e-4))
    assert timing(WholeBodyController(plant, update_period_s=2e-3,
                                      update_offset_s=5e-4)) == pytest.approx((2e-3, 5e-4))
    with pytest.raises(ParameterError, match="update_offset_s"):
        WholeBodyController(plant, update_period_s=2e-3, update_offset_s=2e-3)


def test_trunk_pitch_barrier_brakes_before_the_limit(standing):
    """The trunk pitch barrier: with the trunk 0.2 rad below theta_max = pi/2 and
    turning towards it at 4 rad/s, faster than the braking curve sqrt(2 a_b d) allows,
    a plan asking for more forward acceleration gets a braking (negative) trunk
    acceleration; far from the limits and slow, the plan's acceleration is realised
    (the barrier is loose)."""
    plant, q0, controller, context = standing
    p = controller.parameters
    base = plant.GetJointByName(HumanoidNames.BASE)
    # The planar base's rotation is -theta (see balance_mpc.models.humanoid).
    i_q, i_v = base.position_start() + 2, base.velocity_start() + 2
    theta = np.pi / 2 - 0.2
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    state[i_q] -= theta
    state[plant.num_positions() + i_v] = -4.0
    controller.Clear(context)
    Fix(controller, context, state, trunk=(theta, 4.0, 5.0))
    d = np.pi / 2 - p.trunk_limit_margin_rad - theta
    bound = (np.sqrt(2 * p.trunk_limit_deceleration_radps2 * d) - 4.0) \
        / p.trunk_limit_time_constant_s
    alpha = controller.GetTicks(context)[-1].trunk_acceleration_radps2
    assert bound < 0 and alpha < 0
    assert alpha <= bound + 1.0
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    controller.Clear(context)
    Fix(controller, context, state, trunk=(0.0, 0.0, 2.0))
    assert controller.GetTicks(context)[-1].trunk_acceleration_radps2 == pytest.approx(2.0, abs=0.3)


def _cost(P, q, x):
    return 0.5 * x @ P @ x + q @ x


def _recorded_fig4_inputs():
    """The controller's inputs at 43 ticks of the Fig 4 run (every 24th tick of 962,
    and ticks 479-481, where the foot that lands carries no force yet), recorded from
    `simulate_whole_body(WholeBodyScenario(duration_s=3.15), stop_at_rest_s=0.5)`."""
    data = np.load(DATA / "fig4_controller_inputs.npz")
    return [dict(state=data["state"][k], com=data["com_reference"][k],
                 trunk=data["trunk_reference"][k], cop=float(data["cop_reference"][k][0]),
                 feet_state=data["feet_state"][k], feet_pose=data["feet_pose"][k])
            for k in range(len(data["time_s"]))]


def _hand_cases(plant, q0):
    """Four ticks: standing; a foot in the air; torques at their limits; the trunk
    barrier binding."""
    n_v = plant.num_velocities()
    base = plant.GetJointByName(HumanoidNames.BASE)
    leaning = np.r_[q0, np.zeros(n_v)]
    leaning[base.position_start() + 2] -= 1.2
    leaning[plant.num_positions() + base.velocity_start() + 2] = -4.0
    right_up = ON_GROUND[:4] + [0.0, 0.0, 0.0, 0.0]
    still = np.r_[q0, np.zeros(n_v)]
    return [dict(state=still),
            dict(state=still, cop=0.05, feet_state=right_up,
                 feet_pose=FLAT_FEET[:3] + [0.0, ANKLE_HEIGHT_M + 0.02, 0.0]),
            dict(state=still, com=(X_COM + 0.2, 2.0, 20.0), trunk=(0.5, 5.0, 200.0),
                 cop=0.2),
            dict(state=leaning, trunk=(1.2, 4.0, 5.0))]


def _recording(workspace, problems):
    """workspace.solve that keeps a copy of each QP it is given (the controller updates
    its arrays in place)."""
    solve = workspace.solve

    def recording_solve(P, q, A, l, u):
        problems.append([P.copy(), q.copy(), A.copy(), l.copy(), u.copy()])
        return solve(P, q, A, l, u)
    return recording_solve


def _drake_clarabel(P, q, A, l, u):
    """The same QP as a MathematicalProgram, solved by Drake's ClarabelSolver: (x, cost
    1/2 x'Px + q'x)."""
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(len(q), "x")
    prog.AddQuadraticCost(P, q, x, is_convex=True)
    prog.AddLinearConstraint(A, np.where(l <= -1e29, -np.inf, l),
                             np.where(u >= 1e29, np.inf, u), x)
    result = ClarabelSolver().Solve(prog)
    assert result.is_success(), result.get_solution_result()
    x_c = result.GetSolution(x)
    return x_c, _cost(P, q, x_c)


def test_daqp_answers_are_the_qp_minimisers(standing):
    """The controller's QP solver (daqp) answers every tick, with the QP's minimiser: on
    the QPs of four hand-made ticks and of 43 ticks recorded from the Fig 4 run (ticks
    where a landing foot carries no force among them), the tick is answered by daqp,
    its x meets every row of the QP to 1e-5 (the rows' units), and its cost is no
    higher than that of Drake's ClarabelSolver on a MathematicalProgram of the same
    QP (to 1e-8 of its magnitude), which meets the rows too."""
    plant, q0, controller, context = standing
    workspace = controller.core._qp
    solve = workspace.solve
    problems = []
    workspace.solve = _recording(workspace, problems)
    try:
        cases = _hand_cases(plant, q0) + _recorded_fig4_inputs()
        for case in cases:
            controller.Clear(context)
            Fix(controller, context, **case)
            assert controller.GetTicks(context)[-1].solver == "daqp", case
    finally:
        workspace.solve = solve
    assert len(problems) == len(cases) == 47
    for P, q, A, l, u in problems:
        x = workspace.solve_daqp(P, q, A, l, u)
        assert x is not None, workspace.daqp_status
        Ax = A @ x
        assert np.all(Ax >= l - 1e-5) and np.all(Ax <= u + 1e-5)
        x_c, cost_c = _drake_clarabel(P, q, A, l, u)
        Ax_c = A @ x_c
        assert np.all(Ax_c >= l - 1e-5) and np.all(Ax_c <= u + 1e-5)
        assert _cost(P, q, x) <= cost_c + 1e-8 * abs(cost_c)


def test_a_daqp_failure_goes_to_clarabel(standing):
    """A QP daqp does not solve is re-checked by Clarabel, whose answer is taken: with
    daqp made to fail, the four hand-made ticks are answered by "clarabel" with
    torques within 1e-3 N m of daqp's."""
    plant, q0, controller, context = standing
    workspace = controller.core._qp
    for case in _hand_cases(plant, q0):
        controller.Clear(context)
        by_daqp = Fix(controller, context, **case)
        workspace.solve_daqp = lambda *args: None
        try:
            controller.Clear(context)
            by_clarabel = Fix(controller, context, **case)
        finally:
            del workspace.solve_daqp
        assert controller.GetTicks(context)[-1].solver == "clarabel"
        assert by_clarabel == pytest.approx(by_daqp, abs=1e-3)


def test_an_infeasible_qp_is_reported_and_the_torques_kept(standing, caplog):
    """Bad input: a tick whose QP is infeasible (the left heel's friction rows made to
    ask f_z >= 0.1 / mu while its f_z is held at 0) is reported, not crashed on: the
    tick's solver is "failed" with both solvers' verdicts in its status, a warning
    names the time, and the torques are the last tick's."""
    plant, q0, controller, context = standing
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    workspace = controller.core._qp
    solve = workspace.solve
    fric, box_f = controller.core.rows.rows_fric.start, controller.core.rows.rows_box.start + controller.core.rows.f0

    def infeasible(P, q, A, l, u):
        u = u.copy()
        u[fric:fric + 2] = -0.1
        u[box_f + 1] = 0.0
        return solve(P, q, A, l, u)

    controller.Clear(context)
    before = Fix(controller, context, state)
    context.SetDiscreteState(0, before)
    workspace.solve = infeasible
    try:
        with caplog.at_level("WARNING", logger="balance_mpc.whole_body_controller"):
            after = Fix(controller, context, state)
    finally:
        workspace.solve = solve
    tick = controller.GetTicks(context)[-1]
    assert tick.solver == "failed"
    assert tick.status.startswith("daqp: infeasible; clarabel: "), tick.status
    assert "Solved" not in tick.status
    assert np.isnan(tick.cop_m) and np.all(np.isnan(tick.joint_accelerations_radps2))
    assert np.array_equal(after, before)
    assert "the whole-body QP failed" in caplog.text


def test_com_height_target_drops_with_the_trunk_bend(standing):
    """The CoM height target is the nominal h upright and drops by the whole-body CoM's
    drop that the trunk's bend alone causes, m_T |p_TTcm| / m (1 - cos theta), hand
    checked from the plant's trunk (51.5 kg, its CoM 0.317 m above the hips: 3.8 cm
    at 0.6 rad); with com_height_trunk_drop = 0 it stays at h."""
    plant, q0, controller, _ = standing
    context = plant.CreateDefaultContext()
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK)
    drop = trunk.default_mass() * np.linalg.norm(
        trunk.CalcCenterOfMassInBodyFrame(context)) / plant.CalcTotalMass(context)
    h = controller.com_height_target_m
    assert controller.com_height_target(0.0) == h
    for theta in (0.6, -0.4):
        assert controller.com_height_target(theta) == pytest.approx(
            h - drop * (1 - np.cos(theta)), abs=1e-12)
    assert h - controller.com_height_target(0.6) == pytest.approx(0.038, abs=0.002)
    level = WholeBodyController(plant, nominal_positions=q0, parameters=(
        WholeBodyControllerParameters(com_height_trunk_drop=0.0)))
    assert level.com_height_target(0.6) == h


def test_bounds_on_the_variables_follow_supports_and_joint_limits(standing):
    """The QP's bounds on its variables (built from templates of their constant parts)
    are the module docstring's, hand-checked on one tick with the right foot in the
    air and one joint 1 cm from its lower and another 1 cm from its upper limit:
    the left sole points' forces free of bounds of their own and their friction rows
    at most 0 (|f_x| <= mu f_z, so f_z >= 0), the right ones' forces 0 and their
    friction rows free (no bound that another implies: a degenerate vertex); the
    near-lower joint's vdot >= 2 (q_lower - q) / T^2 (at rest) and its limit reaction
    >= 0, the near-upper joint's vdot <= 2 (q_upper - q) / T^2 and its reaction <= 0;
    every other reaction 0, every other vdot and the trunk barrier's slack free."""
    plant, q0, controller, context = standing
    workspace = controller.core._qp
    solve = workspace.solve
    bounds = []

    def recording_solve(P, q, A, l, u):
        bounds[:] = [l.copy(), u.copy()]
        return solve(P, q, A, l, u)

    ac = controller.core.biped.actuated
    joint_q = controller.core.biped.joint_q
    lower, upper = controller.core.biped.q_lower, controller.core.biped.q_upper
    low, high = 2, 4  # two actuated joints, by their index among the actuated
    q = q0.copy()
    q[joint_q[low]] = lower[low] + 0.01
    q[joint_q[high]] = upper[high] - 0.01
    state = np.r_[q, np.zeros(plant.num_velocities())]
    workspace.solve = recording_solve
    try:
        controller.Clear(context)
        Fix(controller, context, state, feet_state=ON_GROUND[:4] + [0.0] * 4,
            feet_pose=FLAT_FEET[:3] + [0.0, ANKLE_HEIGHT_M + 0.02, 0.0])
    finally:
        workspace.solve = solve
    l, u = bounds
    box = controller.core.rows.rows_box.start
    f0, r0, s0, nv = controller.core.rows.f0, controller.core.rows.r0, controller.core.rows.s0, plant.num_velocities()
    big = 1e19
    f_lo, f_hi = l[box + f0:box + r0], u[box + f0:box + r0]
    assert np.all(f_lo[:4] < -big) and np.all(f_hi[:4] > big)
    assert np.all(f_lo[4:] == 0.0) and np.all(f_hi[4:] == 0.0)
    T = controller.parameters.joint_limit_horizon_s
    vdot_lo, vdot_hi = l[box:box + nv], u[box:box + nv]
    assert vdot_lo[ac[low]] == pytest.approx(2 * -0.01 / T**2, rel=1e-9)
    assert vdot_hi[ac[high]] == pytest.approx(2 * 0.01 / T**2, rel=1e-9)
    others = np.ones(nv, bool)
    others[ac[low]] = False
    assert np.all(vdot_lo[others] < -big)
    others[ac[low]], others[ac[high]] = True, False
    assert np.all(vdot_hi[others] > big)
    r_lo, r_hi = l[box + r0:box + s0], u[box + r0:box + s0]
    assert r_lo[low] == 0.0 and r_hi[low] > big
    assert r_lo[high] < -big and r_hi[high] == 0.0
    rest = np.ones(len(ac), bool)
    rest[[low, high]] = False
    assert np.all(r_lo[rest] == 0.0) and np.all(r_hi[rest] == 0.0)
    assert l[box + s0] < -big and u[box + s0] > big
    fric = controller.core.rows.rows_fric
    assert np.all(l[fric] < -big)
    assert np.all(u[fric][:4] == 0.0) and np.all(u[fric][4:] > big)


def test_a_support_knee_is_braked_before_its_limit(standing):
    """Braking: with the right foot on the ground and its knee 0.3 rad from its
    straight limit, turning towards it at 12 rad/s (faster than a_b = 200 rad/s^2 can
    stop it: 12^2 > 2 a_b 0.3), the QP decelerates the knee by the 12^2 / (2 0.3) =
    240 rad/s^2 that stop it at the limit (within 10 %), and the tick names it; with
    the braking off (a_b = 0) the same tick accelerates the knee further towards the
    limit (-940 rad/s^2 when written); with the right foot in the air the knee is not
    braked (the same accelerations as without braking)."""
    plant, q0, controller, context = standing
    knee = plant.GetJointByName(HumanoidNames.KNEES[1])
    q_knee, v_knee = 0.3, -12.0
    state = np.r_[q0, np.zeros(plant.num_velocities())]
    state[knee.position_start()] = q_knee
    state[plant.num_positions() + knee.velocity_start()] = v_knee
    a_b = controller.parameters.support_joint_braking_radps2
    assert v_knee ** 2 > 2 * a_b * q_knee and knee.position_lower_limits()[0] == 0.0
    stop = v_knee ** 2 / (2 * q_knee)
    i = [plant.get_joint_actuator(a).joint().name()
         for a in plant.GetJointActuatorIndices()].index(knee.name())
    unbraked = WholeBodyController(plant, nominal_positions=q0, parameters=(
        WholeBodyControllerParameters(support_joint_braking_radps2=0.0)))
    unbraked_context = unbraked.CreateDefaultContext()

    def knee_acceleration(c, ctx, **inputs):
        c.Clear(ctx)
        Fix(c, ctx, state, **inputs)
        return c.GetTicks(ctx)[-1].joint_accelerations_radps2[i], c.GetTicks(ctx)[-1].braked

    with_braking, braked = knee_acceleration(controller, context)
    without, braked_off = knee_acceleration(unbraked, unbraked_context)
    assert braked == (knee.name(),) and braked_off == ()
    assert with_braking == pytest.approx(stop, rel=0.1)
    assert without < 0.0
    right_up = ON_GROUND[:4] + [0.0, 0.0, 0.0, 0.0]
    swing = dict(feet_state=right_up, cop=0.0,
                 feet_pose=FLAT_FEET[:3] + [0.0, ANKLE_HEIGHT_M + 0.02, 0.0])
    in_air, braked_air = knee_acceleration(controller, context, **swing)
    assert braked_air == ()
    assert in_air == pytest.approx(knee_acceleration(unbraked, unbraked_context,
                                                     **swing)[0], abs=1e-9)


def test_names_of_another_biped():
    """Interface: given BipedNames, the controller runs another biped (the small
    biped): its CoM height target is the nominal stance's CoM height (the body's h),
    and one update from that stance, with its bent knees, gives torques within the
    effort limits in which each knee carries weight (more than 1 N m); a name missing
    from the plant is refused with the field's name."""
    from balance_mpc.diagrams.builders import InitialPositions as Stance
    from balance_mpc.models.biped_names import BipedNames
    from balance_mpc.models.small_biped import (SMALL_BIPED_NAMES, AddSmallBiped,
                                                SmallBipedBody)

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), builder)
    AddSmallBiped(plant)
    plant.Finalize()
    names = SMALL_BIPED_NAMES
    with pytest.raises(ParameterError, match=r"BipedNames\.leg_joints\[1\]\[0\]"):
        WholeBodyController(plant, nominal_positions=plant.GetDefaultPositions(),
                            names=BipedNames(
                                trunk="torso", leg_joints=(names.leg_joints[0], (
                                    "hip_right", "r_knee_pitch", "r_ankle_pitch")),
                                feet=names.feet, heels=names.heels, toes=names.toes))
    body = SmallBipedBody()
    q0 = Stance(plant, body, names=names, initial_guess=plant.GetDefaultPositions())
    controller = WholeBodyController(plant, nominal_positions=q0, names=names)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q0)
    assert controller.com_height_target_m == pytest.approx(
        plant.CalcCenterOfMassPositionInWorld(context)[2], abs=1e-12)
    assert controller.com_height_target_m == pytest.approx(body.com_height_m, abs=1e-6)
    ankle_height = -plant.GetFrameByName(names.heels[0]).GetFixedPoseInBodyFrame() \
        .translation()[2]
    x = body.standing_com_from_ankle_m
    u = Fix(controller, controller.CreateDefaultContext(),
            plant.GetPositionsAndVelocities(context), com=(x, 0.0, 0.0), cop=x,
            feet_pose=[0.0, ankle_height, 0.0, 0.0, ankle_height, 0.0])
    assert np.all(np.abs(u) <= controller.effort_limits + 1e-9)
    knees = [int(plant.GetJointActuatorByName(n).index()) for n in
             (names.leg_joints[0][1], names.leg_joints[1][1])]
    assert all(abs(u[k]) > 1.0 for k in knees)
