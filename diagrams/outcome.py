"""Outcome analysis of a push-recovery run, for the reduced and the whole-body models
alike: the steps taken (from the feet log or from the contact forces), the verdict
(`judge_outcome`), and the measures read off a run's logs (slip, the CoP outside the
support, foot moves, the soles' points and heights, RMS errors).

The honesty checks of the whole-body tests, shared with `benchmarks/` and the recovery
maps (`map_outcome`) so that a benchmark or a map over many pushes asks what the tests
ask. Frames: W, x forward, z up. SI units.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Dict, List, Optional

import numpy as np

from balance_mpc.models.humanoid import HumanoidNames
from balance_mpc.models.lip_flywheel import capture_point
from balance_mpc.models.parameters import BodyParameters

REST_TRUNK_RATE_RADPS = 0.2
"""A body at rest also has its trunk turning slower than this (rad/s): after a large
push the trunk straightens up for a while after the CoM has stopped."""


@dataclass
class StepRecord:
    """A step as it happened in simulation."""

    foot: int
    liftoff_time_s: float
    touchdown_time_s: float
    start_m: float
    landing_m: float

    @property
    def length_m(self) -> float:
        return self.landing_m - self.start_m

    @property
    def duration_s(self) -> float:
        return self.touchdown_time_s - self.liftoff_time_s


def steps_from_feet_log(t: np.ndarray, feet: np.ndarray) -> List[StepRecord]:
    """The steps in a log of feet [x, xdot, xddot, in_contact] (left then right, (k, 8)):
    each time a foot's in_contact went from 1 to 0, from its last sample on the ground to
    its first one back (or the log's end), sorted by lift-off."""
    steps = []
    for foot in (0, 1):
        contact = feet[:, 4 * foot + 3] > 0.5
        x = feet[:, 4 * foot]
        k = 1
        while k < len(t):
            if contact[k - 1] and not contact[k]:
                start = k
                while k < len(t) and not contact[k]:
                    k += 1
                land = min(k, len(t) - 1)
                steps.append(StepRecord(foot, float(t[start - 1]), float(t[land]),
                                        float(x[start - 1]), float(x[land])))
            k += 1
    return sorted(steps, key=lambda s: s.liftoff_time_s)


def contact_with_hysteresis(normal_force: np.ndarray, on_N: float,
                             off_N: float) -> np.ndarray:
    """Whether a foot is on the ground, per sample, from its normal force (N): it lands
    when the force exceeds `on_N` and lifts off when it falls below `off_N` < on_N, so
    that a loaded foot whose force flickers around one threshold does not chatter. The
    first sample is on the ground (the initial stance)."""
    contact = np.zeros(len(normal_force), bool)
    state = True
    for k, f in enumerate(normal_force):
        if k > 0:
            state = f > off_N if state else f > on_N
        contact[k] = state
    return contact


def steps_from_contacts(times: np.ndarray, normal_forces: np.ndarray, feet_x: np.ndarray,
                        sole_heights: np.ndarray, planned_contact: np.ndarray, *,
                         on_N: float = 50.0, off_N: float = 5.0, min_air_s: float = 0.03,
                         min_contact_s: float = 0.02, min_lift_m: float = 0.01):
    """The steps in a log of measured feet, and the lifts the plan did not ask for.

    A foot is on the ground by its normal force with hysteresis (lands above `on_N`,
    lifts off below `off_N`, N). A swing is each time a foot left the ground for at
    least `min_air_s` (s) and its sole rose `min_lift_m` (m) meanwhile; a shorter loss
    of contact, or one without a lift (a foot on the ground carrying almost no load),
    is not one; a touch shorter than `min_contact_s` inside a swing (a scuff) does not
    end it. A swing is a step when the plan (the swing-foot interpolator) has that foot
    in the air at some time during it; otherwise it is an unplanned lift (a stance foot
    thrown off the ground), reported apart and not counted as a step.

    Args:
        times: (k,) sample times (s).
        normal_forces: (k, 2) normal force on the left, the right foot (N).
        feet_x: (k, 2) ankle x of the left, the right foot (m).
        sole_heights: (k, 2) height of the lower sole point of each foot (m).
        planned_contact: (k, 2) whether the plan has each foot on the ground.

    Returns:
        (steps, unplanned lifts), each a list of StepRecord sorted by lift-off.
    """
    steps: List[StepRecord] = []
    unplanned: List[StepRecord] = []
    for foot in (0, 1):
        contact = contact_with_hysteresis(normal_forces[:, foot], on_N, off_N)
        x = feet_x[:, foot]
        runs, start = [], 0
        for k in range(1, len(contact) + 1):
            if k == len(contact) or contact[k] != contact[start]:
                runs.append([bool(contact[start]), start, k])
                start = k
        # Merge a scuff into the swing around it, then drop flickers.
        merged: List[list] = []
        for run in runs:
            if merged and run[0] and times[min(run[2], len(times) - 1)] - times[run[1]] \
                    < min_contact_s and run[2] < len(contact):
                run = [False, run[1], run[2]]
            if merged and merged[-1][0] == run[0]:
                merged[-1][2] = run[2]
            else:
                merged.append(run)
        for in_contact, a, b in merged:
            if in_contact or a == 0:
                continue
            land = min(b, len(times) - 1)
            if times[land] - times[a] >= min_air_s and \
                    np.max(sole_heights[a:b, foot]) >= min_lift_m:
                record = StepRecord(foot, float(times[a - 1]), float(times[land]),
                                    float(x[a - 1]), float(x[land]))
                planned = not np.all(planned_contact[a:b, foot])
                (steps if planned else unplanned).append(record)
    order = lambda s: s.liftoff_time_s  # noqa: E731
    return sorted(steps, key=order), sorted(unplanned, key=order)


def judge_outcome(times, com, trunk, feet, steps, body, rest_speed_mps: float,
                  fall_time_s: Optional[float], fall_reason: str):
    """Whether a run recovered, since when it is at rest, and its one-line verdict.

    Recovered: no fall, the CoM speed stays below `rest_speed_mps` from some time on,
    the final capture point lies inside the feet on the ground, and the trunk is still
    (|theta'| < REST_TRUNK_RATE_RADPS). Used by the reduced and the whole-body Diagrams
    alike.

    Returns:
        (recovered, rest_time_s or None, verdict).
    """
    speed = np.abs(com[:, 1])
    moving = np.nonzero(speed >= rest_speed_mps)[0]
    rest_time = None
    if fall_time_s is None:
        if len(moving) == 0:
            rest_time = float(times[0])
        elif moving[-1] < len(times) - 1:
            rest_time = float(times[moving[-1] + 1])
    grounded = [feet[-1, 4 * f] for f in (0, 1) if feet[-1, 4 * f + 3] > 0.5]
    xi = capture_point(com[-1, 0], com[-1, 1], body)
    inside = bool(grounded) and (min(grounded) + body.heel_from_ankle_m - 1e-6 <= xi
                                 <= max(grounded) + body.toe_from_ankle_m + 1e-6)
    recovered = fall_time_s is None and rest_time is not None and inside \
        and abs(trunk[-1, 1]) < REST_TRUNK_RATE_RADPS
    if recovered:
        verdict = (f"recovered: at rest from t = {rest_time:.2f} s after "
                   f"{len(steps)} step(s)")
    elif fall_time_s is not None:
        verdict = f"fell at t = {fall_time_s:.3f} s: {fall_reason}"
    else:
        verdict = (f"not recovered by t = {times[-1]:.2f} s: CoM speed "
                   f"{speed[-1]:.3f} m/s")
    return recovered, rest_time, verdict


@functools.lru_cache(maxsize=2)
def humanoid_plant(body_fields: tuple):
    """A finalized plant of the humanoid with BodyParameters(*body_fields), for
    kinematics (cached: a map's runs share it)."""
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.framework import DiagramBuilder

    from balance_mpc.models.humanoid import (AddHumanoid, HumanoidParameters,
                                             HumanoidPlantConfig)
    body = BodyParameters(*body_fields)
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), DiagramBuilder())
    AddHumanoid(plant, parameters=HumanoidParameters(body=body))
    plant.Finalize()
    return plant


def sole_points(plant, states: np.ndarray) -> tuple:
    """(heel_xz, toe_xz), each (k, 2, 2): the soles' heel and toe points [x, z] (m), per
    state [q; v] of the humanoid's `plant` (a MultibodyPlant; see humanoid_plant)."""
    context = plant.CreateDefaultContext()
    frames = [[plant.GetFrameByName(n) for n in (HumanoidNames.HEELS[f],
                                                 HumanoidNames.TOES[f])] for f in (0, 1)]
    heel, toe = np.zeros((len(states), 2, 2)), np.zeros((len(states), 2, 2))
    for k, x in enumerate(states):
        plant.SetPositionsAndVelocities(context, x)
        for f in (0, 1):
            for out, frame in zip((heel, toe), frames[f]):
                p = frame.CalcPoseInWorld(context).translation()
                out[k, f] = p[0], p[2]
    return heel, toe


def sole_heights(plant, states: np.ndarray) -> np.ndarray:
    """(k, 2): per state, the height of the lower of each sole's heel and toe (m)."""
    heel, toe = sole_points(plant, states)
    return np.minimum(heel[..., 1], toe[..., 1])


def rms(x: np.ndarray) -> float:
    """The root mean square of the finite entries of `x`; NaN if there are none."""
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if len(x) else math.nan


def loaded_slip_m(result, settle_s: float = 0.03) -> float:
    """The largest range of an ankle's x while its foot carries load (m).

    Args:
        result: a `WholeBodyResult`; its feet columns 4 f (x) and 4 f + 3 (in contact,
            from the contact forces) are read.
        settle_s: each loaded interval is measured from this long after its touch-down
            (s), so that the landing itself does not count; the first interval (the
            feet on the ground from the start) from its beginning.

    Returns:
        The largest max - min of the ankle's x over a loaded interval (m).
    """
    times = np.asarray(result.times_s)
    dt = times[1] - times[0]
    worst = 0.0
    for foot in (0, 1):
        loaded = np.asarray(result.feet[:, 4 * foot + 3]) > 0.5
        loaded[0] = True
        x = np.asarray(result.feet[:, 4 * foot])
        k = 0
        while k < len(loaded):
            if not loaded[k]:
                k += 1
                continue
            j = k
            while j < len(loaded) and loaded[j]:
                j += 1
            first = k if k == 0 else k + int(round(settle_s / dt))
            if j - first > 1:
                worst = max(worst, float(np.ptp(x[first:j])))
            k = j
    return worst


def cop_outside_support_m(result, body: BodyParameters) -> float:
    """The largest distance of the measured CoP outside the support polygon (m).

    The polygon is heel to toe of the feet that carry force (`foot_normal_forces` >
    0), over the samples where the feet carry at least 10 % of m g; inf if at such a
    sample no foot carries force (the body stands on something else).

    Args:
        result: a `WholeBodyResult`.
        body: the body (its mass, gravity and the ankle's place in the foot).
    """
    weight = body.mass_kg * body.gravity_mps2
    worst = 0.0
    for k in range(len(result.times_s)):
        if not np.isfinite(result.cop[k]) or result.ground_normal_force[k] < 0.1 * weight:
            continue
        xs = [result.feet[k, 4 * f] for f in (0, 1) if result.foot_normal_forces[k, f] > 0.0]
        if not xs:
            return np.inf
        lo, hi = min(xs) + body.heel_from_ankle_m, max(xs) + body.toe_from_ankle_m
        worst = max(worst, lo - result.cop[k], result.cop[k] - hi)
    return worst


def foot_moves(times: np.ndarray, feet_x: np.ndarray, loads_N: np.ndarray,
               sole_heights: Optional[np.ndarray], loaded_N: float,
               moved_min_m: float) -> List[Dict[str, float]]:
    """The steps of a run: each horizontal move of an unloaded foot of `moved_min_m`
    or more (m), whatever its height.

    A foot is unloaded while its normal force is at most `loaded_N` (N). A move runs
    from the last loaded sample before an unloaded stretch to the first loaded sample
    after it (or the log's end).

    Args:
        times: (k,) sample times (s).
        feet_x: (k, 2) x of the left, the right ankle (m).
        loads_N: (k, 2) normal force on each foot (N).
        sole_heights: (k, 2) the lower sole point's height (m), or None.
        loaded_N: the load above which a foot is loaded (N).
        moved_min_m: the move that counts as a step (m).

    Returns:
        The moves sorted by lift-off: {"foot", "liftoff_s", "touchdown_s", "length_m",
        "lift_m"} ("lift_m" NaN without sole heights).
    """
    moves = []
    n = len(times)
    for foot in (0, 1):
        unloaded = loads_N[:, foot] <= loaded_N
        k = 1
        while k < n:
            if not unloaded[k]:
                k += 1
                continue
            a = k
            while k < n and unloaded[k]:
                k += 1
            b = min(k, n - 1)
            length = float(feet_x[b, foot] - feet_x[a - 1, foot])
            if abs(length) >= moved_min_m:
                lift = (float(np.max(sole_heights[a - 1:b + 1, foot]))
                        if sole_heights is not None else math.nan)
                moves.append({"foot": foot, "liftoff_s": float(times[a - 1]),
                              "touchdown_s": float(times[b]), "length_m": length,
                              "lift_m": lift})
    return sorted(moves, key=lambda m: (m["liftoff_s"], m["foot"]))


def loaded_path_m(dx: np.ndarray, loads_N: np.ndarray, loaded_N: float) -> float:
    """The largest cumulative horizontal motion of a foot while it is loaded (m): the
    sum of |dx| over consecutive samples both with more than `loaded_N` (N) on it.

    Args:
        dx: (k - 1, 2) each foot's horizontal motion between consecutive samples (m).
        loads_N: (k, 2) normal force on each foot (N).
        loaded_N: the load above which a foot is loaded (N).
    """
    worst = 0.0
    for foot in (0, 1):
        loaded = loads_N[:, foot] > loaded_N
        both = loaded[1:] & loaded[:-1]
        worst = max(worst, float(np.sum(np.abs(dx[:, foot])[both])))
    return worst


def contact_point_motion(heel_xz: np.ndarray, toe_xz: np.ndarray,
                         level_m: float = 1e-3) -> np.ndarray:
    """(k - 1, 2): each sole's motion on the ground between consecutive samples (m).

    The point that moves is the one the foot stands on at the later sample: the heel
    when it is more than `level_m` lower than the toe, the toe when it is, else the
    sole's middle. A foot rolling onto its toe (the ankle moving forward over a
    toe at rest) then does not count as slipping.

    Args:
        heel_xz, toe_xz: (k, 2, 2) [foot, (x, z)] of each sole's heel and toe (m).
    """
    heel_x, toe_x = heel_xz[..., 0], toe_xz[..., 0]
    dz = heel_xz[..., 1] - toe_xz[..., 1]
    weight_toe = np.where(dz > level_m, 1.0, np.where(dz < -level_m, 0.0, 0.5))[1:]
    point_now = weight_toe * toe_x[1:] + (1 - weight_toe) * heel_x[1:]
    point_before = weight_toe * toe_x[:-1] + (1 - weight_toe) * heel_x[:-1]
    return point_now - point_before
