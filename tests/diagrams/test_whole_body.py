"""Tests of the whole-body push-recovery Diagram (balance_mpc.diagrams.whole_body)."""

import numpy as np
import pytest
from pydrake.geometry import Meshcat

from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.diagrams.whole_body import MakePushRecoverySimulation, simulate_whole_body
from balance_mpc.models.parameters import PushParameters

NO_PUSH = PushParameters(magnitude_body_weights=0.0)


def test_diagram_parts():
    """Interface: the builder names its systems, wires the push into the plant's
    applied_spatial_force port at the initial CoM height, and its default context
    stands the humanoid with the CoM above mid-foot at the planner's h."""
    sim = MakePushRecoverySimulation(Scenario(model="whole_body"))
    names = {s.get_name() for s in sim.diagram.GetSystems()}
    for name in ("plant", "planner", "swing_feet", "controller", "estimator", "push",
                 "ground_reaction"):
        assert name in names
    assert sim.plant.get_applied_spatial_force_input_port().HasValue(
        sim.plant.GetMyContextFromRoot(sim.diagram.CreateDefaultContext()))
    context = sim.plant.CreateDefaultContext()
    c = sim.plant.CalcCenterOfMassPositionInWorld(context)
    b = sim.scenario.body
    assert c[0] == pytest.approx(b.standing_com_from_ankle_m, abs=1e-6)
    assert c[2] == pytest.approx(b.com_height_m, abs=1e-6)
    p_WQ = sim.plant.GetBodyByName("trunk").EvalPoseInWorld(context) @ sim.push.p_BoBq_B
    assert p_WQ[[0, 2]] == pytest.approx(c[[0, 2]], abs=1e-9)


def test_standing_still_with_the_planner():
    """Closed loop, planner in charge, no push, 1 s: the humanoid takes no step, its CoM
    moves less than 1 cm, it counts as recovered (at rest), its torques stay within
    the effort limits and the QP never fails."""
    r = simulate_whole_body(Scenario(model="whole_body", push=NO_PUSH, duration_s=1.0))
    assert r.fall_time_s is None and r.recovered, r.verdict
    assert r.steps == []
    assert np.max(np.abs(r.com[:, 0] - r.com[0, 0])) < 0.01
    assert np.max(np.abs(r.com_height - r.com_height[0])) < 0.01
    assert r.qp_failures == 0
    sim = MakePushRecoverySimulation(Scenario(model="whole_body"))
    assert np.all(np.abs(r.actuation) <= sim.controller.effort_limits + 1e-9)
    assert r.cop_rms_error_m < 0.01


def test_meshcat_overlay(monkeypatch):
    """With a Meshcat, the humanoid is drawn and the overlay (CoM, CoP, push arrow) is
    added; a short run through the push publishes without error. (Drake's network
    stays denied except for Meshcat's local server.)"""
    monkeypatch.setenv("DRAKE_ALLOW_NETWORK", "meshcat")
    meshcat = Meshcat()
    r = simulate_whole_body(Scenario(model="whole_body", duration_s=0.12), meshcat=meshcat)
    for path in ("overlay/com", "overlay/cop", "overlay/push"):
        assert meshcat.HasPath(path), path
    assert r.times_s[-1] == pytest.approx(0.12, abs=0.006)
