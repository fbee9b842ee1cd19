"""The reduced model's run shown on the humanoid by IK: targets met, replay, Fig 4 PNG."""

import base64
import dataclasses
import math
import re

import numpy as np
import pytest
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from balance_mpc.diagrams.kinematic_replay import (fig4_snapshots,
                                                   kinematic_humanoid_trajectory,
                                                   record_kinematic_replay)
from balance_mpc.diagrams.reduced_model import simulate_reduced
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.models.errors import ParameterError
from balance_mpc.models.humanoid import AddHumanoid, HumanoidNames

SCENARIO = Scenario()
H = SCENARIO.body.com_height_m
PER_SAMPLE = ("times_s", "com", "trunk", "cop", "hip_torque", "feet", "ground_force",
              "push_force", "com_reference")


@pytest.fixture(scope="module")
def fig4():
    return simulate_reduced(SCENARIO)


@pytest.fixture(scope="module")
def trajectory(fig4):
    return kinematic_humanoid_trajectory(fig4, SCENARIO)


@pytest.fixture(scope="module")
def plant():
    """An independent plant with the humanoid, to measure the postures on."""
    plant, _ = AddMultibodyPlantSceneGraph(DiagramBuilder(), 0.0)
    AddHumanoid(plant)
    plant.Finalize()
    return plant


def _pitch(R):
    return math.atan2(R[0, 2], R[2, 2])


def test_ik_meets_the_targets_over_the_fig4_run(fig4, trajectory, plant):
    """Measured on a plant of its own at every log time of the Fig 4 run: the CoM x
    within 5 mm of the run's, the trunk within 0.01 rad of the run's theta, every
    ankle point within 5 mm of its target and the feet on the ground flat (or on
    their toes, for a toe-off) within 0.01 rad; the CoM height within 5 mm of its
    target, which is h or lower by no more than 5 mm past what the trunk's bend alone
    lowers the whole-body CoM at the run's largest pitch, m_T |p_TTcm| / m
    (1 - cos theta_max) (6.0 cm against 7.3 cm when written, the trunk at 0.85 rad);
    the targets' relaxations small (ankle x within 1.5 cm of the feet log, toe-off
    pitch below 0.2 rad). The errors the trajectory reports agree with these
    bounds."""
    context = plant.CreateDefaultContext()
    trunk = plant.GetBodyByName(HumanoidNames.TRUNK)
    bend_drop = trunk.default_mass() * np.linalg.norm(
        trunk.CalcCenterOfMassInBodyFrame(context)) / plant.CalcTotalMass(context) * (
        1.0 - np.cos(np.max(np.abs(fig4.trunk[:, 0]))))
    lowest = bend_drop + 5e-3
    e = trajectory.errors
    assert e.com_m < 5e-3 and e.com_x_m < 5e-3 and e.trunk_rad < 0.01 and e.feet_m < 5e-3
    assert e.grounded_foot_pitch_rad < 0.01
    assert 0.0 <= e.com_lowered_m <= lowest
    assert e.ankle_shift_m <= 0.015 and 0.0 <= e.heel_rise_rad < 0.2
    instance = plant.GetModelInstanceByName(HumanoidNames.MODEL)
    ankles = [plant.GetJointByName(n).frame_on_child() for n in HumanoidNames.ANKLES]
    feet = [plant.GetBodyByName(n) for n in HumanoidNames.FEET]
    z_target = trajectory.com_targets[:, 1]
    assert np.all(z_target <= H + 1e-12) and np.all(z_target >= H - lowest)
    assert z_target[0] == H  # standing, before the push: the LIP's height exactly
    for k, q in enumerate(trajectory.positions):
        plant.SetPositions(context, q)
        p_WC = plant.CalcCenterOfMassPositionInWorld(context, [instance])
        assert abs(p_WC[0] - fig4.com[k, 0]) < 5e-3
        assert abs(p_WC[2] - z_target[k]) < 5e-3
        theta = _pitch(trunk.EvalPoseInWorld(context).rotation().matrix())
        assert abs(theta - fig4.trunk[k, 0]) < 0.01
        for f in (0, 1):
            p = ankles[f].CalcPoseInWorld(context).translation()
            target = trajectory.feet_targets[k, 3 * f: 3 * f + 3]
            assert math.hypot(p[0] - target[0], p[2] - target[1]) < 5e-3
            assert abs(target[0] - fig4.feet[k, 4 * f]) <= 0.015
            if fig4.feet[k, 4 * f + 3] > 0.5:
                pitch = _pitch(feet[f].EvalPoseInWorld(context).rotation().matrix())
                assert abs(pitch - target[2]) < 0.01


def test_feet_on_the_ground_stand_where_the_planner_put_them(fig4, trajectory, plant):
    """Every foot the feet log has on the ground touches it: its lowest sole point
    (heel or toe) at z = 0 within 1 mm and none below; a flat foot's ankle at the
    log's x within 1 mm, a foot on its toe with that toe where the flat foot's is."""
    context = plant.CreateDefaultContext()
    heels = [plant.GetFrameByName(n) for n in HumanoidNames.HEELS]
    toes = [plant.GetFrameByName(n) for n in HumanoidNames.TOES]
    ankles = [plant.GetJointByName(n).frame_on_child() for n in HumanoidNames.ANKLES]
    toe_from_ankle = SCENARIO.body.toe_from_ankle_m
    for k, q in enumerate(trajectory.positions):
        plant.SetPositions(context, q)
        for f in (0, 1):
            if fig4.feet[k, 4 * f + 3] < 0.5:
                continue
            heel = heels[f].CalcPoseInWorld(context).translation()
            toe = toes[f].CalcPoseInWorld(context).translation()
            assert min(heel[2], toe[2]) == pytest.approx(0.0, abs=1e-3)
            assert min(heel[2], toe[2]) > -1e-3
            if trajectory.feet_targets[k, 3 * f + 2] == 0.0:
                ankle = ankles[f].CalcPoseInWorld(context).translation()
                assert ankle[0] == pytest.approx(fig4.feet[k, 4 * f], abs=1e-3)
            else:
                assert toe[0] == pytest.approx(fig4.feet[k, 4 * f] + toe_from_ankle,
                                               abs=1e-3)


def test_joint_positions_are_finite_and_within_limits(trajectory, plant):
    """Every posture is finite and within the plant's joint limits; the trajectory
    unpacks as (times, q) with one row of q per log time."""
    times, q = trajectory
    assert q.shape == (len(times), plant.num_positions())
    assert np.all(np.isfinite(q))
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    assert np.all(q >= lower - 1e-9) and np.all(q <= upper + 1e-9)


def _commands(html):
    """The Meshcat commands a StaticHtml page replays, as msgpack bytes."""
    return [base64.b64decode(b) for b in re.findall(
        r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html)]


def test_html_replay_is_self_contained_with_an_animation(fig4, trajectory, allow_meshcat):
    """The replay is one HTML file with the meshcat client inline (no script fetched
    from elsewhere) and a recorded animation that moves the humanoid's bodies, the
    CoP marker and the push arrow."""
    from pydrake.geometry import Meshcat
    meshcat = Meshcat()
    html = record_kinematic_replay(fig4, SCENARIO, meshcat, trajectory=trajectory)
    assert "<html" in html.lower() and "MeshCat" in html
    assert not re.search(r"<script[^>]*\ssrc=", html)
    animations = [c for c in _commands(html) if b"set_animation" in c]
    assert len(animations) == 1
    for path in (b"/planar_humanoid/trunk", b"/planar_humanoid/foot_left",
                 b"/kinematic_replay/cop", b"/kinematic_replay/push"):
        assert path in animations[0]


def test_fig4_png_is_written_and_not_blank(fig4, trajectory, tmp_path):
    """fig4_snapshots writes a PNG whose pixels vary (figures drawn, not a blank
    canvas), by default and at given times."""
    import matplotlib.image as mpimg
    for times in (None, [0.1, 0.3, 0.5]):
        path = fig4_snapshots(fig4, SCENARIO, tmp_path / "fig4.png", times,
                              trajectory=trajectory)
        assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        pixels = mpimg.imread(path)[..., :3]
        assert pixels.ndim == 3 and pixels.shape[1] > pixels.shape[0]
        assert float(np.var(pixels)) > 1e-3


def _first(result, n):
    """The run cut to its first n log samples."""
    return dataclasses.replace(result, **{name: getattr(result, name)[:n]
                                          for name in PER_SAMPLE})


def test_bad_input_gives_a_clear_error(fig4, tmp_path, allow_meshcat):
    """An empty result is refused by all three functions with a ParameterError naming
    result.times_s and asking for a non-empty run; snapshot times outside the run and
    the trajectory of another run are refused too, naming what is wrong."""
    from pydrake.geometry import Meshcat
    empty = _first(fig4, 0)
    calls = (lambda: kinematic_humanoid_trajectory(empty, SCENARIO),
             lambda: record_kinematic_replay(empty, SCENARIO, Meshcat()),
             lambda: fig4_snapshots(empty, SCENARIO, tmp_path / "x.png"))
    for call in calls:
        with pytest.raises(ParameterError, match=r"result\.times_s.*non-empty"):
            call()
    with pytest.raises(ParameterError, match="times .* within the run"):
        fig4_snapshots(fig4, SCENARIO, tmp_path / "x.png", [10.0])
    other = kinematic_humanoid_trajectory(_first(fig4, 20), SCENARIO)
    with pytest.raises(ParameterError, match="trajectory"):
        fig4_snapshots(_first(fig4, 10), SCENARIO, tmp_path / "x.png", trajectory=other)
