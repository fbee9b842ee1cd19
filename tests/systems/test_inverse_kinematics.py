"""Tests of the whole-body IK (balance_mpc.systems.whole_body.ik, .ik_system).

Every check of a solution goes through the plant's own forward kinematics, never the
IK's planar model. Two models: the shipped humanoid (AddHumanoid, a PlanarJoint base),
and a fixture built below with the same body and joint names and limits but another
base (prismatic x, prismatic z, revolute y, with the trunk frame 0.3 m off the pitch
axis), which checks that the IK reads any equivalent model through its names.
"""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.multibody.tree import (FixedOffsetFrame, PrismaticJoint, RevoluteJoint,
                                    RotationalInertia, SpatialInertia)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from balance_mpc.models.errors import ParameterError
from balance_mpc.models.humanoid import AddHumanoid, HumanoidPlantConfig
from balance_mpc.systems.whole_body.ik import LEG_JOINT_NAMES, SagittalWholeBodyIk
from balance_mpc.systems.whole_body.ik_system import WholeBodyIk

ANKLE_Z = 0.07          # ankle height of the foot targets (m)
PERIOD = 0.005          # IK update period (s)
MODELS = ("humanoid", "fixture")


def _add_fixture_humanoid(plant: MultibodyPlant):
    """A sagittal humanoid named like models/humanoid (bodies, joints, limits) on a
    prismatic x, prismatic z, revolute y base whose pitch axis is 0.3 m below the
    trunk frame."""
    instance = plant.AddModelInstance("fixture_humanoid")

    def body(name, mass, p_BoBcm, inertia):
        return plant.AddRigidBody(name, instance, SpatialInertia.MakeFromCentralInertia(
            mass, np.asarray(p_BoBcm, float), RotationalInertia(*inertia)))

    trunk = body("trunk", 51.5, [0, 0, 0.0], [2.5, 2.5, 0.5])
    pelvis = plant.AddFrame(FixedOffsetFrame("pelvis", trunk.body_frame(),
                                             RigidTransform([0, 0, -0.30])))
    bx = plant.AddRigidBody("base_x_link", instance, SpatialInertia.Zero())
    bz = plant.AddRigidBody("base_z_link", instance, SpatialInertia.Zero())
    plant.AddJoint(PrismaticJoint("base_x", plant.world_frame(), bx.body_frame(), [1, 0, 0]))
    plant.AddJoint(PrismaticJoint("base_z", bx.body_frame(), bz.body_frame(), [0, 0, 1]))
    plant.AddJoint(RevoluteJoint("base_pitch", bz.body_frame(), pelvis, [0, 1, 0]))
    for side, y in (("left", 0.084), ("right", -0.084)):
        thigh = body(f"thigh_{side}", 7.6, [0, 0, -0.187], [0.12, 0.12, 0.02])
        shank = body(f"shank_{side}", 3.5, [0, 0, -0.187], [0.05, 0.05, 0.005])
        foot = body(f"foot_{side}", 1.1, [0.067, 0, -0.034], [0.004, 0.004, 0.001])
        hip = plant.AddFrame(FixedOffsetFrame(f"hip_{side}_F", pelvis,
                                              RigidTransform([0, y, 0])))
        knee = plant.AddFrame(FixedOffsetFrame(f"knee_{side}_F", thigh.body_frame(),
                                               RigidTransform([0, 0, -0.43])))
        ankle = plant.AddFrame(FixedOffsetFrame(f"ankle_{side}_F", shank.body_frame(),
                                                RigidTransform([0, 0, -0.43])))
        plant.AddJoint(RevoluteJoint(f"hip_{side}", hip, thigh.body_frame(), [0, 1, 0],
                                     -2.1, 1.1))
        plant.AddJoint(RevoluteJoint(f"knee_{side}", knee, shank.body_frame(), [0, 1, 0],
                                     0.0, 2.4))
        plant.AddJoint(RevoluteJoint(f"ankle_{side}", ankle, foot.body_frame(), [0, 1, 0],
                                     -0.35, 0.87))
    return instance


def _make_plant(model: str) -> MultibodyPlant:
    if model == "humanoid":
        plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), DiagramBuilder())
        AddHumanoid(plant)
    else:
        plant = MultibodyPlant(0.0)
        _add_fixture_humanoid(plant)
    plant.Finalize()
    return plant


class _Fk:
    """The plant's forward kinematics of the IK's targets."""

    def __init__(self, plant: MultibodyPlant):
        self.plant = plant
        self.context = plant.CreateDefaultContext()
        self.instance = plant.GetBodyByName("trunk").model_instance()
        self.joints = [[plant.GetJointByName(n) for n in names] for names in LEG_JOINT_NAMES]

    def set(self, q):
        self.plant.SetPositions(self.context, q)

    def com(self):
        return self.plant.CalcCenterOfMassPositionInWorld(
            self.context, [self.instance]).reshape(-1)[[0, 2]]

    def pitch(self, body):
        R = self.plant.EvalBodyPoseInWorld(self.context, body).rotation().matrix()
        return math.atan2(R[0, 2], R[2, 2])

    def trunk_pitch(self):
        return self.pitch(self.plant.GetBodyByName("trunk"))

    def joint_point(self, joint):
        return joint.frame_on_child().CalcPoseInWorld(self.context).translation()[[0, 2]]

    def feet(self):
        out = []
        for _, _, ankle in self.joints:
            out += [*self.joint_point(ankle), self.pitch(ankle.child_body())]
        return np.array(out)

    def standing_com_above_ankle(self):
        """CoM height above the ankles with every joint at zero (straight legs) (m)."""
        self.set(np.zeros(self.plant.num_positions()))
        return self.com()[1] - self.joint_point(self.joints[0][2])[1]


def _targets(plant: MultibodyPlant, case: str):
    """(com_position, trunk_pitch, feet_pose) of a named reachable posture."""
    S = _Fk(plant).standing_com_above_ankle()
    flat = [0.0, ANKLE_Z, 0.0]
    return {
        "standing": ([0.03, ANKLE_Z + S - 0.01], 0.0, flat + flat),
        "crouched": ([-0.02, ANKLE_Z + S - 0.12], 0.5, flat + flat),
        "right_foot_lifted_5cm_forward_30cm": (
            [0.0, ANKLE_Z + S - 0.06], 0.2, flat + [0.30, ANKLE_Z + 0.05, 0.0]),
        "trunk_bent_0.8rad": ([0.0, ANKLE_Z + S - 0.15], 0.8, flat + flat),
    }[case]


def _angle_error(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _system_and_context(plant, targets, **kwargs):
    system = WholeBodyIk(plant, PERIOD, **kwargs)
    context = system.CreateDefaultContext()
    com, pitch, feet = targets
    system.get_com_position_input_port().FixValue(context, com)
    system.get_trunk_pitch_input_port().FixValue(context, [pitch])
    system.get_feet_pose_input_port().FixValue(context, feet)
    return system, context


def _within_limits(plant, q):
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    return bool(np.all(q >= lower - 1e-12) and np.all(q <= upper + 1e-12))


@pytest.mark.parametrize("model", MODELS)
def test_port_names_and_sizes(model):
    """Inputs com_position (2), trunk_pitch (1), feet_pose (6); outputs
    desired_positions (nq) and desired_state (nq + nv); the getters return those ports."""
    plant = _make_plant(model)
    system = WholeBodyIk(plant, PERIOD)
    nq, nv = plant.num_positions(), plant.num_velocities()
    inputs = {system.get_input_port(i).get_name(): system.get_input_port(i).size()
              for i in range(system.num_input_ports())}
    outputs = {system.get_output_port(i).get_name(): system.get_output_port(i).size()
               for i in range(system.num_output_ports())}
    assert inputs == {"com_position": 2, "trunk_pitch": 1, "feet_pose": 6}
    assert outputs == {"desired_positions": nq, "desired_state": nq + nv}
    assert system.get_com_position_input_port().get_name() == "com_position"
    assert system.get_trunk_pitch_input_port().get_name() == "trunk_pitch"
    assert system.get_feet_pose_input_port().get_name() == "feet_pose"
    assert system.get_desired_positions_output_port().get_name() == "desired_positions"
    assert system.get_desired_state_output_port().get_name() == "desired_state"


@pytest.mark.parametrize("case", ["standing", "crouched", "right_foot_lifted_5cm_forward_30cm",
                                  "trunk_bent_0.8rad"])
@pytest.mark.parametrize("model", MODELS)
def test_forward_kinematics_of_the_output_meets_the_targets(model, case):
    """Through the LeafSystem (initialization, then warm-started periodic updates), the
    plant's FK of desired_positions meets the targets: CoM within 1 mm, trunk pitch
    within 1e-4 rad, ankles within 1 mm and foot pitches within 1e-4 rad; the joints are
    within their limits and desired_state starts with the same q."""
    plant = _make_plant(model)
    targets = _targets(plant, case)
    system, context = _system_and_context(plant, targets)
    simulator = Simulator(system, context)
    simulator.Initialize()
    simulator.AdvanceTo(4 * PERIOD)
    q = system.get_desired_positions_output_port().Eval(context)
    fk = _Fk(plant)
    fk.set(q)
    com, pitch, feet = targets
    assert np.max(np.abs(fk.com() - com)) < 1e-3
    assert _angle_error(fk.trunk_pitch(), pitch) < 1e-4
    fk_feet = fk.feet()
    for f in range(2):
        assert np.max(np.abs(fk_feet[3 * f: 3 * f + 2] - feet[3 * f: 3 * f + 2])) < 1e-3
        assert _angle_error(fk_feet[3 * f + 2], feet[3 * f + 2]) < 1e-4
    assert _within_limits(plant, q)
    np.testing.assert_array_equal(
        system.get_desired_state_output_port().Eval(context)[:plant.num_positions()], q)


@pytest.mark.parametrize("where", ["below", "ahead"])
@pytest.mark.parametrize("model", MODELS)
def test_unreachable_foot_gives_a_straight_knee_pointing_at_the_target(model, where):
    """A foot target farther than the leg's length gives finite joints within their
    limits, a straight knee (hip-ankle distance = thigh + shank) and the leg pointing at
    the target (the ankle on the hip-target segment); the other foot, the CoM and the
    trunk pitch still meet their targets."""
    plant = _make_plant(model)
    com, pitch, feet = _targets(plant, "standing")
    feet = list(feet)
    feet[3:5] = [0.0, ANKLE_Z - 0.5] if where == "below" else [1.3, ANKLE_Z]
    ik = SagittalWholeBodyIk(plant)
    solution = ik.Solve(com, pitch, feet, max_iterations=100)
    q = solution.positions
    assert np.all(np.isfinite(q)) and _within_limits(plant, q)
    assert solution.feet_reached == (True, False)
    fk = _Fk(plant)
    fk.set(q)
    hip, knee, ankle = (fk.joint_point(j) for j in fk.joints[1])
    length = np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee)
    assert abs(np.linalg.norm(ankle - hip) - length) < 1e-9
    to_target = np.array(feet[3:5]) - hip
    along = (ankle - hip) @ to_target / np.linalg.norm(to_target)
    r = ankle - hip
    across = abs(r[0] * to_target[1] - r[1] * to_target[0]) / np.linalg.norm(to_target)
    assert along > 0 and across < 1e-6
    assert np.max(np.abs(fk.com() - com)) < 1e-3
    assert _angle_error(fk.trunk_pitch(), pitch) < 1e-4
    assert np.max(np.abs(fk.feet()[0:2] - feet[0:2])) < 1e-3


@pytest.mark.parametrize("model", MODELS)
def test_foot_target_at_the_hip_gives_a_bounded_result_within_limits(model):
    """A foot target too close for the leg (at the hip itself, where the leg's direction
    is undefined) still gives finite joints within their limits and a trunk within a
    leg's length of the CoM target."""
    plant = _make_plant(model)
    com, pitch, feet = _targets(plant, "standing")
    ik = SagittalWholeBodyIk(plant)
    standing = ik.Solve(com, pitch, feet, max_iterations=100)
    fk = _Fk(plant)
    fk.set(standing.positions)
    feet = list(feet)
    feet[3:5] = fk.joint_point(fk.joints[1][0])
    solution = ik.Solve(com, pitch, feet, initial_positions=standing.positions,
                        max_iterations=100)
    assert np.all(np.isfinite(solution.positions))
    assert _within_limits(plant, solution.positions)
    fk.set(solution.positions)
    hip = fk.joint_point(fk.joints[1][0])
    assert np.linalg.norm(hip - com) < ik.leg_length_m(1)
    assert math.isfinite(solution.com_error_m)


@pytest.mark.parametrize("model", MODELS)
def test_small_target_change_gives_small_change_of_q(model):
    """Continuity: at every test posture, moving any one of the 9 targets by 1e-5 (m or
    rad) moves q by at most 50 times as much (the worst case, straight-ish standing
    knees, is about 17); and along a 40-tick crouch of 12 cm through the LeafSystem the
    joints move by at most 50 rad per m of CoM motion per tick (no branch flip)."""
    plant = _make_plant(model)
    ik = SagittalWholeBodyIk(plant)
    for case in ("standing", "crouched", "right_foot_lifted_5cm_forward_30cm",
                 "trunk_bent_0.8rad"):
        com, pitch, feet = _targets(plant, case)
        x = np.r_[com, pitch, feet]
        q0 = ik.Solve(x[:2], x[2], x[3:], max_iterations=100).positions
        for i in range(9):
            for delta in (1e-5, -1e-5):
                x1 = x.copy()
                x1[i] += delta
                q1 = ik.Solve(x1[:2], x1[2], x1[3:], initial_positions=q0).positions
                assert np.max(np.abs(q1 - q0)) <= 50 * abs(delta), (case, i)

    start, end = _targets(plant, "standing"), _targets(plant, "crouched")
    system, context = _system_and_context(plant, start)
    simulator = Simulator(system, context)
    simulator.Initialize()
    port = system.get_desired_positions_output_port()
    q_last = port.Eval(context).copy()
    ticks = 40
    for k in range(1, ticks + 1):
        s = k / ticks
        system.get_com_position_input_port().FixValue(
            context, (1 - s) * np.array(start[0]) + s * np.array(end[0]))
        system.get_trunk_pitch_input_port().FixValue(context, [(1 - s) * start[1] + s * end[1]])
        simulator.AdvanceTo(k * PERIOD)
        q = port.Eval(context).copy()
        com_step = np.linalg.norm(np.subtract(end[0], start[0])) / ticks
        assert np.max(np.abs(q - q_last)) <= 50 * com_step
        q_last = q
    fk = _Fk(plant)
    fk.set(q_last)
    assert np.max(np.abs(fk.com() - end[0])) < 1e-3


@pytest.mark.parametrize("model", MODELS)
def test_warm_started_update_takes_at_most_two_newton_iterations(model):
    """Fast: from the last solution, a 1 mm / 1 mrad change of every target converges
    (CoM within the 1e-7 m tolerance) in at most 2 Newton iterations, each one CoM
    evaluation; no optimisation is solved."""
    plant = _make_plant(model)
    ik = SagittalWholeBodyIk(plant)
    for case in ("standing", "crouched", "right_foot_lifted_5cm_forward_30cm",
                 "trunk_bent_0.8rad"):
        com, pitch, feet = _targets(plant, case)
        q = ik.Solve(com, pitch, feet, max_iterations=100).positions
        solution = ik.Solve(np.add(com, 1e-3), pitch + 1e-3, np.add(feet, 1e-3),
                            initial_positions=q, max_iterations=2)
        assert solution.converged and solution.iterations <= 2, case


@pytest.mark.parametrize("model", MODELS)
def test_desired_state_velocity_is_the_difference_of_successive_solutions(model):
    """desired_state = [q; v]: v = 0 at the first solution, then (q_k - q_{k-1}) / period
    (qdot = v for these joints); with zero_velocities=True, v stays 0."""
    plant = _make_plant(model)
    nq = plant.num_positions()
    com, pitch, feet = _targets(plant, "crouched")
    for zero in (False, True):
        system, context = _system_and_context(plant, (com, pitch, feet), zero_velocities=zero)
        simulator = Simulator(system, context)
        simulator.Initialize()
        state = system.get_desired_state_output_port()
        x0 = state.Eval(context).copy()
        np.testing.assert_array_equal(x0[nq:], 0.0)
        system.get_com_position_input_port().FixValue(context, np.add(com, [0.002, -0.003]))
        simulator.AdvanceTo(0.5 * PERIOD)   # one periodic update, at t = 0
        x1 = state.Eval(context).copy()
        assert np.max(np.abs(x1[:nq] - x0[:nq])) > 1e-4
        expected = np.zeros(nq) if zero else (x1[:nq] - x0[:nq]) / PERIOD
        np.testing.assert_allclose(x1[nq:], expected, atol=1e-12)


@pytest.mark.parametrize("port", ["com_position", "trunk_pitch", "feet_pose"])
def test_nan_on_an_input_port_raises_an_error_naming_the_port(port):
    """A NaN on an input port raises ParameterError naming that port when the system
    updates; the core's Solve names its argument likewise."""
    plant = _make_plant(MODELS[0])
    com, pitch, feet = _targets(plant, "standing")
    values = {"com_position": list(com), "trunk_pitch": [pitch], "feet_pose": list(feet)}
    values[port][-1] = float("nan")
    system, context = _system_and_context(
        plant, (values["com_position"], values["trunk_pitch"][0], values["feet_pose"]))
    with pytest.raises(ParameterError, match=f"input port '{port}'"):
        Simulator(system, context).Initialize()
    with pytest.raises(ParameterError, match=port):
        SagittalWholeBodyIk(plant).Solve(values["com_position"], values["trunk_pitch"],
                                         values["feet_pose"])


def test_missing_name_or_bad_argument_raises_an_error_naming_it():
    """A trunk or joint name absent from the plant, and a non-positive update period,
    raise ParameterError naming the field and the value."""
    plant = _make_plant(MODELS[0])
    with pytest.raises(ParameterError, match="torso"):
        SagittalWholeBodyIk(plant, trunk_name="torso")
    names = (("hip_left", "knee_left", "ankle_left"), ("hip_right", "knee_right", "heel"))
    with pytest.raises(ParameterError, match="heel"):
        SagittalWholeBodyIk(plant, leg_joint_names=names)
    with pytest.raises(ParameterError, match="update_period_s"):
        WholeBodyIk(plant, 0.0)
