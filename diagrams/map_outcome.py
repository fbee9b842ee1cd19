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
from typing import Dict

import numpy as np

from balance_mpc.diagrams.map_spec import Criteria
from balance_mpc.diagrams.outcome import (contact_point_motion, cop_outside_support_m,
                                         foot_moves, humanoid_plant, loaded_path_m,
                                         sole_points)
from balance_mpc.diagrams.scenario import Scenario

CRITERIA = ("no_fall", "at_rest", "grouped", "trunk", "lift", "slip", "soles_only",
            "tracking", "cop", "controller")
"""The criteria of a recovery, in the order rows report them."""
WHOLE_BODY_ONLY = ("lift", "slip", "soles_only", "tracking", "cop", "controller")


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
        heel, toe = sole_points(humanoid_plant(dataclasses.astuple(b)), result.state)
        slip = loaded_path_m(contact_point_motion(heel, toe), loads, loaded_N)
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
