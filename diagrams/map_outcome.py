"""The outcome of one run of a recovery map: fell or recovered, and the human-like
criteria, read off a run's logs (a `ReducedResult` or a `WholeBodyResult`).

Criteria (thresholds in `map_spec.Criteria`):

    no_fall     no fall (the fall monitors: the hips below FALL_TRUNK_HEIGHT_M, a body
                other than the soles on the ground, the CoM out of the legs' reach...);
    at_rest     the package's verdict (no fall, CoM and trunk still, the capture point
                inside the support) reached within `rest_within_s` of the push's end,
                both feet grounded and no foot faster than `still_speed_mps`;
    grouped     at rest the feet are at most `grouped_max_m` apart;
    trunk       the trunk pitch stays within the planner's bounds, plus the margins;
    lift        every step longer than `step_length_m` lifts its sole `lift_min_m`;
    slip        a loaded foot's contact point (heel, toe or the sole between: see
                contact_point_motion) moves less than `slip_max_m` in all;
    soles_only  no body but the soles touches the ground;
    tracking    RMS of the CoM and trunk against the plan below their bounds (and the
                CoP's, when `cop_tracking_max_m` is set);
    cop         the measured CoP leaves the loaded soles by less than
                `cop_outside_max_m`;
    controller  no QP of the whole-body controller failed.

A step is any horizontal move of an unloaded foot (one carrying at most
`loaded_fraction` m g) of `moved_min_m` or more, whatever its height. On the reduced
model the feet are the plan's (they neither slip nor lift, and only the soles exist):
lift, slip, soles_only, tracking, cop and controller do not apply and are None.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Dict, List, Optional

import numpy as np

from balance_mpc.diagrams.map_spec import Criteria
from balance_mpc.diagrams.recovery_metrics import cop_outside_support_m
from balance_mpc.diagrams.scenario import Scenario

CRITERIA = ("no_fall", "at_rest", "grouped", "trunk", "lift", "slip", "soles_only",
            "tracking", "cop", "controller")
"""The criteria of a recovery, in the order rows report them."""
WHOLE_BODY_ONLY = ("lift", "slip", "soles_only", "tracking", "cop", "controller")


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


@functools.lru_cache(maxsize=2)
def _humanoid_plant(body_fields: tuple):
    """A finalized plant of the humanoid with BodyParameters(*body_fields), for
    kinematics (cached: a map's runs share it)."""
    from pydrake.multibody.plant import AddMultibodyPlant
    from pydrake.systems.framework import DiagramBuilder

    from balance_mpc.models.humanoid import (AddHumanoid, HumanoidParameters,
                                             HumanoidPlantConfig)
    from balance_mpc.models.parameters import BodyParameters
    body = BodyParameters(*body_fields)
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(), DiagramBuilder())
    AddHumanoid(plant, parameters=HumanoidParameters(body=body))
    plant.Finalize()
    return plant


def sole_points(states: np.ndarray, body) -> tuple:
    """(heel_xz, toe_xz), each (k, 2, 2): the soles' heel and toe points, per state
    [q; v] of the humanoid with `body` (m)."""
    from balance_mpc.models.humanoid import HumanoidNames
    plant = _humanoid_plant(dataclasses.astuple(body))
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


def _trunk_bounds(scenario: Scenario):
    if scenario.model == "whole_body":
        from balance_mpc.diagrams.whole_body import PlannerBody
        body = PlannerBody(scenario.body)
    else:
        body = scenario.body
    return body.theta_min_rad, body.theta_max_rad


def run_outcome(result, scenario: Scenario, criteria: Criteria,
                push_end_s: float) -> Dict[str, object]:
    """The outcome fields of one run (plain data: floats, ints, bools, str, None).

    Args:
        result: the run's ReducedResult or WholeBodyResult.
        scenario: the scenario it ran.
        criteria: the thresholds.
        push_end_s: when the last push ended (s).

    Returns:
        {field: value}; "recovered" is True when every criterion that applies holds,
        "failed" names those that do not (space-separated, in CRITERIA order).
    """
    c, b = criteria, scenario.body
    whole = scenario.model == "whole_body"
    weight = b.mass_kg * b.gravity_mps2
    feet_x = result.feet[:, [0, 4]]
    if whole:
        loads = result.foot_normal_forces
        sole = result.sole_heights
    else:  # the plan's contacts: a foot on the ground carries the body
        loads = result.feet[:, [3, 7]] * weight
        sole = None
    loaded_N = c.loaded_fraction * weight
    moves = foot_moves(result.times_s, feet_x, loads, sole, loaded_N, c.moved_min_m)
    fell = result.fall_time_s is not None
    rest = result.rest_time_s
    grounded = bool(np.all(loads[-1] > loaded_N))
    still = bool(np.all(np.abs(result.feet[-1, [1, 5]]) < c.still_speed_mps))
    apart = float(abs(feet_x[-1, 0] - feet_x[-1, 1]))
    lo, hi = _trunk_bounds(scenario)
    pitch = result.trunk[:, 0]
    peak_fwd, peak_back = float(np.max(pitch)), float(np.min(pitch))
    out = {
        "fell": fell,
        "fall_time_s": result.fall_time_s,
        "fall_reason": result.fall_reason if whole else result.verdict.partition(": ")[2]
        if fell else "",
        "verdict": result.verdict,
        "recovered_verdict": bool(result.recovered),
        "rest_time_s": rest,
        "rest_after_push_s": None if rest is None else rest - push_end_s,
        "steps": len(moves),
        "step_lengths_m": " ".join(f"{m['length_m']:.3f}" for m in moves),
        "planned_steps": len(result.steps),
        "feet_grounded": grounded,
        "feet_still": still,
        "feet_apart_m": apart,
        "trunk_peak_forward_rad": peak_fwd,
        "trunk_peak_backward_rad": peak_back,
    }
    holds = {
        "no_fall": not fell,
        "at_rest": bool(result.recovered) and rest is not None
        and rest - push_end_s <= c.rest_within_s and grounded and still,
        "grouped": apart <= c.grouped_max_m,
        "trunk": lo - c.trunk_backward_margin_rad <= peak_back
        and peak_fwd <= hi + c.trunk_forward_margin_rad,
    }
    if whole:
        long_lifts = [m["lift_m"] for m in moves if abs(m["length_m"]) > c.step_length_m]
        slip = loaded_path_m(contact_point_motion(*sole_points(result.state, b)), loads,
                             loaded_N)
        cop_out = cop_outside_support_m(result, b)
        other = "other than the feet" in result.fall_reason
        out.update({
            "min_lift_m": min(long_lifts) if long_lifts else None,
            "slip_m": slip,
            "other_contact": other,
            "cop_rms_m": result.cop_rms_error_m,
            "com_rms_m": result.com_rms_error_m,
            "trunk_rms_rad": result.trunk_rms_error_rad,
            "cop_outside_m": cop_out,
            "qp_failures": int(result.qp_failures),
        })
        holds.update({
            "lift": all(h >= c.lift_min_m for h in long_lifts),
            "slip": slip < c.slip_max_m,
            "soles_only": not other,
            "tracking": result.com_rms_error_m < c.com_tracking_max_m
            and result.trunk_rms_error_rad < c.trunk_tracking_max_rad
            and (c.cop_tracking_max_m is None
                 or result.cop_rms_error_m < c.cop_tracking_max_m),
            "cop": cop_out < c.cop_outside_max_m,
            "controller": result.qp_failures == 0,
        })
    else:
        out.update({k: None for k in ("min_lift_m", "slip_m", "other_contact",
                                      "cop_rms_m", "com_rms_m", "trunk_rms_rad",
                                      "cop_outside_m", "qp_failures")})
    for name in CRITERIA:
        out[f"ok_{name}"] = holds.get(name)
    out["failed"] = " ".join(n for n in CRITERIA if holds.get(n) is False)
    out["recovered"] = not out["failed"]
    return out
