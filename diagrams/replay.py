"""Meshcat replays: a recorded animation that `Meshcat.StaticHtml()` saves as one file.

`record_reduced_replay` draws the reduced model of a run: the CoM (a sphere) on the
leg(s) of the feet on the ground, the trunk (a box) pitched by theta about the CoM, the
feet (boxes, the swing foot lifted), the CoP (a red disc on the ground) and the push (an
arrow while it acts). The Meshcat is the caller's: the library never creates one.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from balance_mpc.diagrams.scenario import Scenario

_FPS = 50.0


def _segment(a: np.ndarray, b: np.ndarray):
    """Pose and length of a unit cylinder (axis z) stretched from a to b."""
    d = b - a
    length = float(np.linalg.norm(d))
    pitch = math.atan2(d[0], d[2])  # rotation about y taking z to d (x-z plane)
    return RigidTransform(RotationMatrix.MakeYRotation(pitch), (a + b) / 2), length


def record_reduced_replay(result, scenario: Scenario, meshcat: Meshcat) -> str:
    """Records the run in `meshcat` and returns the self-contained HTML replay.

    Args:
        result: a ReducedResult.
        scenario: its scenario.
        meshcat: where to draw (headless is fine).

    Returns:
        The HTML text of meshcat.StaticHtml().
    """
    b = scenario.body
    h = b.com_height_m
    root = "/balance_mpc"
    meshcat.Delete(root)
    meshcat.SetObject(f"{root}/ground", Box(4.0, 1.0, 0.01), Rgba(0.8, 0.8, 0.8, 1))
    meshcat.SetTransform(f"{root}/ground", RigidTransform([0.5, 0, -0.005]))
    meshcat.SetObject(f"{root}/com", Sphere(0.05), Rgba(0.1, 0.1, 0.1, 1))
    meshcat.SetObject(f"{root}/trunk", Box(0.12, 0.25, 0.6), Rgba(0.3, 0.5, 0.8, 0.9))
    meshcat.SetObject(f"{root}/cop", Cylinder(0.03, 0.004), Rgba(0.9, 0.1, 0.1, 1))
    meshcat.SetObject(f"{root}/push", Cylinder(0.015, 1.0), Rgba(1.0, 0.6, 0.0, 1))
    colors = (Rgba(0.2, 0.4, 0.9, 1), Rgba(0.9, 0.3, 0.2, 1))
    for f, name in enumerate(("left", "right")):
        meshcat.SetObject(f"{root}/foot_{name}", Box(b.foot_length_m, 0.1, 0.04),
                          colors[f])
        meshcat.SetObject(f"{root}/leg_{name}", Cylinder(0.03, 1.0), colors[f])
    meshcat.SetCameraPose(np.array([0.6, -3.0, 1.0]), np.array([0.4, 0.0, 0.6]))
    meshcat.StartRecording(frames_per_second=_FPS,
                                       set_visualizations_while_recording=False)
    t = result.times_s
    push_on = np.abs(result.push_force) > 0
    frame_times = np.arange(0.0, t[-1] + 1e-9, 1.0 / _FPS)
    for tf in frame_times:
        k = min(int(np.searchsorted(t, tf)), len(t) - 1)
        c = result.com[k, 0]
        p_com = np.array([c, 0.0, h])
        meshcat.SetTransform(f"{root}/com", RigidTransform(p_com), tf)
        theta = result.trunk[k, 0]
        R = RotationMatrix.MakeYRotation(theta)
        meshcat.SetTransform(f"{root}/trunk",
                             RigidTransform(R, p_com + R.multiply([0, 0, 0.3])), tf)
        meshcat.SetTransform(f"{root}/cop", RigidTransform(
            RotationMatrix(), [result.cop[k], 0.0, 0.004]), tf)
        for f, name in enumerate(("left", "right")):
            x = result.feet[k, 4 * f]
            on = result.feet[k, 4 * f + 3] > 0.5
            lift = 0.0 if on else 0.06
            y = 0.1 if f == 0 else -0.1
            meshcat.SetTransform(f"{root}/foot_{name}", RigidTransform(
                [x + b.sole_center_from_ankle_m, y, 0.02 + lift]), tf)
            X, length = _segment(np.array([x, y, 0.04 + lift]),
                                 np.array([c, y * 0.5, h]))
            meshcat.SetTransform(f"{root}/leg_{name}", X, tf)
            meshcat.SetProperty(f"{root}/leg_{name}", "scale", [1.0, 1.0, length], tf)
        visible = bool(push_on[k])
        X_push = RigidTransform(RotationMatrix.MakeYRotation(math.pi / 2),
                                p_com - np.array([0.55, 0, 0]))
        meshcat.SetTransform(f"{root}/push", X_push, tf)
        meshcat.SetProperty(f"{root}/push", "visible", visible, tf)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return meshcat.StaticHtml()
