"""How robust the whole-body Fig 4 result is: the Fig 4 tests' criteria over nearby pushes.

    DRAKE_ALLOW_NETWORK=none python benchmarks/whole_body_robustness.py
        [--magnitudes 1.40 1.42 ... 1.60] [--backward] [--budget N] [--time-step S]

Runs `WholeBodyScenario` (the paper's Fig 4 push at the CoM for 0.05 s, stopped 0.5 s
after the body comes to rest) once for each push magnitude (in m g; forward, or
backward with `--backward`), and prints for each which of the criteria that
tests/diagrams/test_whole_body.py asserts for Fig 4 hold, with the numbers behind them:

    recovered   no fall, hips above FALL_TRUNK_HEIGHT_M, >= 1 step, at rest within 3 s
                of the push's end, no controller QP failure;
    tracking    RMS of the CoM x against the plan < 1 cm, of the trunk pitch < 0.05 rad;
    cop         the CoP from the contact forces within 1 cm of the loaded soles;
    trunk       the trunk pitch within [theta_min - 0.05, theta_max + 0.1] of the
                planner's body (PlannerBody);
    slip        no loaded ankle ranges over more than 1 cm (diagrams.outcome);
    grouped     the feet end within 1 cm of each other and of where the planner has them;
    steps       every measured step lasts at least 0.15 s.

and then how many pushes pass each criterion and all of them. The tests check one
push (1.5 m g); this says whether the result there is a property of the controller or
a point where it happens to hold, and is the measure to compare a change of the
planner or the controller by (a change that moves the outputs at all moves them at the
centimetre level: the closed loop is sensitive). `--budget N` runs the planner with
`MpcParameters.max_qps_per_tick = N` where this version has it (0: None, the converged
search every tick; without it, the default: the real-time iteration, 4). Deterministic: no
timing is judged. `--time-step S` runs the plant and the controller every S seconds
(default WHOLE_BODY_TIME_STEP_S, 2 ms; 0.001 for the 1 ms plant). Not a test: nothing
here passes or fails.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from balance_mpc.diagrams.outcome import cop_outside_support_m, loaded_slip_m
from balance_mpc.diagrams.whole_body import (FALL_TRUNK_HEIGHT_M, PlannerBody,
                                             WholeBodyScenario, simulate_whole_body)
from balance_mpc.models.parameters import PushParameters

CRITERIA = ("recovered", "tracking", "cop", "trunk", "slip", "grouped", "steps")
PUSH_END_S = 0.15  # WholeBodyScenario's push: from 0.1 s, for 0.05 s


def checks(r, scenario) -> dict:
    """{criterion: (holds, what it measured)} of one run (see the module docstring)."""
    b = PlannerBody(scenario.body)
    slip = loaded_slip_m(r)
    cop = cop_outside_support_m(r, scenario.body)
    apart = abs(r.feet[-1, 0] - r.feet[-1, 4])
    off_plan = float(np.max(np.abs(r.feet[-1, [0, 4]] - r.feet_plan[-1, [0, 4]])))
    peak, low = float(np.max(r.trunk[:, 0])), float(np.min(r.trunk[:, 0]))
    rest = r.rest_time_s
    return {
        "recovered": (r.fall_time_s is None and r.recovered
                      and np.min(r.state[:, 1]) > FALL_TRUNK_HEIGHT_M and len(r.steps) >= 1
                      and rest is not None and rest - PUSH_END_S <= 3.0
                      and r.qp_failures == 0,
                      f"{r.verdict}"),
        "tracking": (r.com_rms_error_m < 0.01 and r.trunk_rms_error_rad < 0.05,
                     f"CoM {100 * r.com_rms_error_m:.2f} cm, trunk "
                     f"{r.trunk_rms_error_rad:.3f} rad RMS"),
        "cop": (cop < 0.01, f"{100 * cop:.2f} cm out"),
        "trunk": (peak <= b.theta_max_rad + 0.1 and low >= b.theta_min_rad - 0.05,
                  f"{low:.3f} to {peak:.3f} rad"),
        "slip": (slip < 0.01, f"{100 * slip:.2f} cm"),
        "grouped": (apart < 0.01 and off_plan < 0.01,
                    f"{100 * apart:.1f} cm apart, {100 * off_plan:.1f} cm off the plan"),
        "steps": (all(s.duration_s >= 0.15 for s in r.steps),
                  " ".join(f"{s.duration_s:.2f}/{s.length_m:.2f}" for s in r.steps)),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--magnitudes", type=float, nargs="+",
                    default=[round(1.40 + 0.02 * k, 2) for k in range(11)],
                    help="push magnitudes (m g)")
    ap.add_argument("--backward", action="store_true", help="push backward")
    ap.add_argument("--budget", type=int, default=None,
                    help="MpcParameters.max_qps_per_tick, where this version has it "
                         "(0: None, the converged search)")
    ap.add_argument("--time-step", type=float, default=None, metavar="S",
                    help="the plant's time step and control period (s); default the "
                         "Diagram's (WHOLE_BODY_TIME_STEP_S)")
    args = ap.parse_args(argv)
    step = {} if args.time_step is None else {"plant_time_step_s": args.time_step}
    if args.budget is not None and "max_qps_per_tick" not in {
            f.name for f in dataclasses.fields(WholeBodyScenario().mpc)}:
        ap.error("--budget: this version's MpcParameters has no max_qps_per_tick "
                 "(the real-time iteration is on the branch wip/rti-budget)")
    direction = [-1.0, 0.0, 0.0] if args.backward else [1.0, 0.0, 0.0]
    passed = {c: 0 for c in CRITERIA}
    passed_all = 0
    for magnitude in args.magnitudes:
        scenario = WholeBodyScenario(duration_s=3.15, push=PushParameters(
            magnitude_body_weights=magnitude, direction_W=direction, duration_s=0.05))
        if args.budget is not None:
            scenario = dataclasses.replace(scenario, mpc=dataclasses.replace(
                scenario.mpc, max_qps_per_tick=args.budget or None))
        start = time.perf_counter()
        result = simulate_whole_body(scenario, stop_at_rest_s=0.5, **step)
        wall = time.perf_counter() - start
        found = checks(result, scenario)
        failed = [c for c in CRITERIA if not found[c][0]]
        for c in CRITERIA:
            passed[c] += bool(found[c][0])
        passed_all += not failed
        print(f"{magnitude:g} m g {'backward' if args.backward else 'forward'}: "
              f"{'all hold' if not failed else 'FAILS ' + ', '.join(failed)} "
              f"({wall:.0f} s wall)", flush=True)
        for c in CRITERIA:
            print(f"    {c:10s} {'ok  ' if found[c][0] else 'FAIL'} {found[c][1]}")
    n = len(args.magnitudes)
    print(f"\nOf {n} pushes: all criteria hold on {passed_all}; by criterion: " +
          ", ".join(f"{c} {passed[c]}" for c in CRITERIA))


if __name__ == "__main__":
    main()
