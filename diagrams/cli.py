"""The `balance-mpc` command line (also `python -m balance_mpc.diagrams`).

    balance-mpc push --out DIR [--scenario FILE] [--magnitude X] [--push-duration S]
                     [--direction forward|backward] [--alpha3 A | --no-swing-penalty]
                     [--duration S] [--model reduced|whole_body] [--humanoid-replay]
                     [--meshcat]
    balance-mpc figures --out DIR
    balance-mpc map --out DIR [--spec FILE] [--workers N] [--engine local|dask]

`push` runs one push-recovery simulation (default: the paper's Fig 4 push, 1.5 m g
forward for 0.05 s at the CoM, on the whole-body humanoid in Drake's contact physics;
`--model reduced` for the paper's own LIP + flywheel) and writes into DIR:
summary.json, verdict.txt, log.csv, recovery.png (Fig 5-style plots) and replay.html
(a self-contained Meshcat replay). Its exit status is 0 for a recovery, 1 for a
fall and 2 for an error (a one-line message; after a traceback only for a bug).
`figures` regenerates the paper's Figures 1, 2, 3 and 5 as PNG files with
DIR/figures.json. `map` runs a recovery map (diagrams/recovery_map.py; default spec
diagrams/maps/default.yaml) and writes its rows, thresholds, plots and per-row scenarios
into DIR.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import logging
import os
import sys
import traceback
from typing import Any, Dict, List, Optional

import numpy as np

from balance_mpc.diagrams.scenario import Scenario, load_scenario, read_scenario_keys
from balance_mpc.models.errors import BalanceMpcError, ParameterError


def _progress(t: float, total: float) -> None:
    width = 30
    done = int(width * min(1.0, t / total))
    sys.stderr.write(f"\r  simulating [{'#' * done}{'.' * (width - done)}] "
                     f"{t:5.2f} / {total:.2f} s")
    sys.stderr.flush()
    if t >= total - 1e-9:
        sys.stderr.write("\n")


def write_log_csv(path: str, result) -> None:
    """The run's time series as CSV (SI units; header names the columns)."""
    cols = ["t_s", "com_x_m", "com_xdot_mps", "com_xddot_mps2", "trunk_theta_rad",
            "trunk_thetadot_radps", "trunk_thetaddot_radps2", "cop_x_m", "hip_torque_Nm",
            "left_x_m", "left_in_contact", "right_x_m", "right_in_contact", "push_x_N"]
    rows = np.column_stack([result.times_s, result.com, result.trunk, result.cop,
                            result.hip_torque, result.feet[:, 0], result.feet[:, 3],
                            result.feet[:, 4], result.feet[:, 7], result.push_force])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(rows.tolist())


def make_output_dir(path: str, field: str = "output_dir") -> None:
    """Makes the folder `path` (and its parents) unless it exists.

    Raises:
        ParameterError: naming `field`, when `path` is a file, lies under one, or
            cannot be made.
    """
    try:
        os.makedirs(path, exist_ok=True)
    except FileExistsError:
        raise ParameterError(f"{field} {path!r} is a file: it must be a folder, or a "
                             "path where one can be made") from None
    except NotADirectoryError:
        raise ParameterError(f"{field} {path!r} lies under a file: it must be a folder, "
                             "or a path where one can be made") from None
    except OSError as e:
        raise ParameterError(f"{field} {path!r}: the folder cannot be made: "
                             f"{e.strerror}") from None


def run_push(*, scenario: Scenario, output_dir: str, progress=_progress,
             meshcat=None, humanoid_replay: bool = False) -> dict:
    """Runs one push-recovery scenario and writes its outputs into `output_dir`.

    Args:
        scenario: the scenario.
        output_dir: folder for summary.json, verdict.txt, log.csv, recovery.png and
            replay.html (created if missing). When Meshcat cannot run, summary.json
            says why under "replay" and a replay.html or humanoid_replay.html left
            there by an earlier run is removed.
        progress: progress(t, total) callback, or None.
        meshcat: a Meshcat to also show the replay live in, or None.
        humanoid_replay: for the reduced model, also show its motion on the humanoid
            through the IK, without physics (the paper's Fig 4): fig4_snapshots.png and
            humanoid_replay.html.

    Returns:
        The summary (the content of summary.json).

    Raises:
        ParameterError: when `output_dir` is a file or lies under one.
    """
    from pydrake.geometry import Meshcat

    from balance_mpc.diagrams.figures import plot_fig5, summarize_recovery
    from balance_mpc.diagrams.reduced_model import simulate_reduced
    from balance_mpc.diagrams.replay import record_reduced_replay

    make_output_dir(output_dir)
    replay = "replay.html"
    try:
        meshcat = meshcat or Meshcat()
    except RuntimeError as e:  # e.g. DRAKE_ALLOW_NETWORK forbids Meshcat's server
        meshcat, replay = None, f"skipped: {e}"
        # A replay left by an earlier run into this folder would show another run.
        for name in ("replay.html", "humanoid_replay.html"):
            stale = os.path.join(output_dir, name)
            if os.path.exists(stale):
                os.remove(stale)
    planner_body = None
    result: Any  # a WholeBodyResult or a ReducedResult
    if scenario.model == "whole_body":
        from balance_mpc.diagrams.whole_body import PlannerBody, simulate_whole_body
        planner_body = PlannerBody(scenario.body)
        result = simulate_whole_body(scenario, progress=progress, meshcat=meshcat,
                                     planner_body=planner_body)
        html = meshcat.StaticHtml() if meshcat is not None else None
    else:
        result = simulate_reduced(scenario, progress=progress)
        html = record_reduced_replay(result, scenario, meshcat) if meshcat else None
    f5 = summarize_recovery(result, scenario)
    push = scenario.push
    plot_fig5(f5, scenario.body, os.path.join(output_dir, "recovery.png"), title=(
        f"{push.magnitude_body_weights:g} m g for {push.duration_s:g} s "
        f"{'forward' if push.direction_W[0] >= 0 else 'backward'} at the CoM, "
        f"{scenario.model.replace('_', '-')} model"), planner_body=planner_body)
    write_log_csv(os.path.join(output_dir, "log.csv"), result)
    if html is not None:
        with open(os.path.join(output_dir, "replay.html"), "w", encoding="utf-8") as f:
            f.write(html)
    kinematic = None
    if humanoid_replay and scenario.model == "reduced":
        # The paper's Fig 4: the reduced model's motion on the humanoid, by IK alone.
        from balance_mpc.diagrams.kinematic_replay import (
            fig4_snapshots, kinematic_humanoid_trajectory, record_kinematic_replay)
        trajectory = kinematic_humanoid_trajectory(result, scenario)
        fig4_snapshots(result, scenario, os.path.join(output_dir, "fig4_snapshots.png"),
                       trajectory=trajectory)
        kinematic = "fig4_snapshots.png"
        if meshcat is not None:
            meshcat.Delete()
            with open(os.path.join(output_dir, "humanoid_replay.html"), "w",
                      encoding="utf-8") as f:
                f.write(record_kinematic_replay(result, scenario, meshcat,
                                                trajectory=trajectory))
            kinematic += ", humanoid_replay.html"
    simulated = float(result.times_s[-1])
    summary = {
        "model": scenario.model,
        "scenario": scenario.name,
        "recovered": bool(result.recovered),
        "fall_time_s": result.fall_time_s,
        "rest_time_s": result.rest_time_s,
        "steps": [{"foot": "left" if s.foot == 0 else "right",
                   "liftoff_time_s": s.liftoff_time_s,
                   "touchdown_time_s": s.touchdown_time_s,
                   "duration_s": s.duration_s, "length_m": s.length_m}
                  for s in result.steps],
        "final_trunk_angle_rad": float(result.trunk[-1, 0]),
        "peak_trunk_angle_rad": float(np.max(result.trunk[:, 0])),
        "feet_grouped": f5.feet_grouped,
        "cop_at_toes_fraction": f5.cop_at_toes_fraction,
        "simulated_s": simulated,
        "wall_s": result.wall_time_s,
        "real_time_factor": simulated / result.wall_time_s if result.wall_time_s else None,
        # The whole body's plant time step and control period (s).
        "plant_time_step_s": getattr(result, "plant_time_step_s", None),
        "controller_period_s": getattr(result, "controller_period_s", None),
        "planner_statuses": sorted({r.status for r in result.planner_ticks}),
        "verdict": result.verdict,
        # How closely the simulated robot followed the plan (whole body only).
        "tracking": ({k: float(getattr(result, k)) for k in
                      ("cop_rms_error_m", "com_rms_error_m", "trunk_rms_error_rad")}
                     if scenario.model == "whole_body" else None),
        "replay": replay,
        "humanoid_replay": kinematic,
        "scenario_used": dataclasses.asdict(scenario),
        # On the humanoid the planner plans with tighter trunk and hip bounds than the
        # plant's (whole_body.PlannerBody): what it really used.
        "planner_body": dataclasses.asdict(planner_body) if planner_body else None,
    }
    with open(os.path.join(output_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    with open(os.path.join(output_dir, "verdict.txt"), "w") as f:
        f.write(result.verdict + "\n")
    return summary


def _default_model(args) -> str:
    """The model when --model is not given: the scenario file's `model:` if it has one;
    else the reduced model for --humanoid-replay (its IK replay shows that model's
    motion), else the whole-body humanoid (the main job: Fig 4 in contact)."""
    if args.scenario:
        keys = read_scenario_keys(args.scenario)
        if "model" in keys:
            return keys["model"]
    return "reduced" if args.humanoid_replay else "whole_body"


def _scenario_from_args(args) -> Scenario:
    sc = load_scenario(args.scenario) if args.scenario else Scenario()
    push = sc.push
    if args.magnitude is not None:
        push = dataclasses.replace(push, magnitude_body_weights=args.magnitude)
    if args.push_duration is not None:
        push = dataclasses.replace(push, duration_s=args.push_duration)
    if args.direction is not None:
        push = dataclasses.replace(push, direction_W=[1.0 if args.direction == "forward"
                                                      else -1.0, 0.0, 0.0])
    model = args.model or _default_model(args)
    if model == "whole_body":
        from balance_mpc.diagrams.whole_body import WholeBodyScenario
        from balance_mpc.models.parameters import MpcParameters
        mpc = WholeBodyScenario().mpc if sc.mpc == MpcParameters() else sc.mpc
        sc = dataclasses.replace(sc, model="whole_body", mpc=mpc)
    else:
        sc = dataclasses.replace(sc, model="reduced")
    weights = sc.weights
    if args.alpha3 is not None:
        weights = dataclasses.replace(weights, alpha3=args.alpha3)
    if args.no_swing_penalty:
        weights = dataclasses.replace(weights, alpha3=None)
    changes: Dict[str, Any] = dict(push=push, weights=weights)
    if args.duration is not None:
        changes["duration_s"] = args.duration
    return dataclasses.replace(sc, **changes)


def run_map_command(args) -> int:
    """`balance-mpc map`: loads the spec, runs the map, prints its thresholds."""
    from balance_mpc.diagrams.map_spec import default_map_spec_path, load_map_spec
    from balance_mpc.diagrams.recovery_map import print_progress, run_map
    spec = load_map_spec(args.spec or default_map_spec_path())
    result = run_map(spec, output_dir=args.out, workers=args.workers, engine=args.engine,
                     progress=None if args.quiet else print_progress)
    def mps(x) -> str:
        return "none" if x is None else f"{x:.3f}"
    for t in result.thresholds:
        print(f"{t['criterion']:17s} {t['model']} {t['strategy']} {t['direction_deg']:g} deg:"
              f" T = {mps(t['threshold_mps'])} m/s, band {mps(t['band_mps'])} m/s"
              + ("" if t["no_holes"] else " (holes)"))
    print(f"wrote {args.out}/rows.csv, rows.json, thresholds.json, map.png, scenarios/")
    return 0


def _installed_version() -> str:
    """The installed distribution's version (pyproject.toml's `version`)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("balance-mpc")
    except PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown (not installed)"


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point; returns the exit status (0: recovered / done, 1: fell, 2: error)."""
    parser = argparse.ArgumentParser(
        prog="balance-mpc",
        description="Push recovery with ankle, hip and stepping strategies from one MPC "
                    "scheme (Aftab, Robert, Wieber 2012), on Drake.")
    parser.add_argument("--version", action="version",
                        version=f"%(prog)s {_installed_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    default = Scenario()
    push = default.push
    p = sub.add_parser(
        "push", help="simulate one push and write its outputs",
        description="Simulate one push and write its outputs. Without --scenario it is "
                    "the paper's Fig 4 push; the options change the scenario's values, "
                    "and each default below is the built-in scenario's (or a "
                    "scenario file's value, if it gives one).")
    p.add_argument("--out", required=True, help="output folder (made if missing)")
    p.add_argument("--scenario", help="scenario YAML file (see diagrams/scenarios/); "
                                      "default: the built-in Fig 4 scenario")
    p.add_argument("--magnitude", type=float, help=(
        f"push force in body weights (m g); default {push.magnitude_body_weights:g}"))
    p.add_argument("--push-duration", type=float, help=(
        f"how long the push acts (s), from t = {push.start_time_s:g} s; default "
        f"{push.duration_s:g}; on the whole body at least one plant step"))
    p.add_argument("--direction", choices=["forward", "backward"],
                   help="default: forward")
    p.add_argument("--alpha3", type=float, help=(
        f"swing-foot weight alpha3 (m/s^2); default {default.weights.alpha3:g}, the "
        "paper's Table I value, which its Fig 4 push uses. The README's examples use "
        "300, the value of the paper's Fig 1 example (a 0.23 s step)"))
    p.add_argument("--no-swing-penalty", action="store_true",
                   help="no swing-foot penalty (alpha3 = none); default: off")
    p.add_argument("--duration", type=float,
                   help=f"simulated time (s); default {default.duration_s:g}")
    p.add_argument("--model", choices=["reduced", "whole_body"],
                   help="the whole-body humanoid in contact, with steps of at least "
                        "0.3 s (default), or the paper's reduced model (the default "
                        "with --humanoid-replay; a scenario file's model: key, if any, "
                        "is the default otherwise)")
    p.add_argument("--humanoid-replay", action="store_true",
                   help="reduced model: also show its motion on the humanoid by IK, "
                        "without physics (Fig 4 snapshots); default: off")
    p.add_argument("--meshcat", action="store_true",
                   help="also serve a live Meshcat (its URL is printed) and wait for "
                        "Enter at the end; default: off")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar; default: off")
    f = sub.add_parser("figures", help="regenerate the paper's Figures 1, 2, 3, 5")
    f.add_argument("--out", required=True, help="output folder (made if missing)")
    m = sub.add_parser("map", help="run a recovery map: thresholds per push direction")
    m.add_argument("--out", required=True, help="output folder (made if missing)")
    m.add_argument("--spec", help="map spec YAML file; default: diagrams/maps/default.yaml")
    m.add_argument("--workers", type=int, default=1, help="worker processes; default: 1")
    m.add_argument("--engine", choices=["local", "dask"], default="local",
                   help="local worker processes, or a Dask LocalCluster (the map-cluster "
                        "extra); default: local")
    m.add_argument("--quiet", action="store_true", help="no progress bar; default: off")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(name)s: %(message)s")
    try:
        make_output_dir(args.out, "--out")
        if args.command == "push":
            scenario = _scenario_from_args(args)
            live = None
            if args.meshcat:
                from pydrake.geometry import Meshcat
                try:
                    live = Meshcat()
                except RuntimeError as e:  # DRAKE_ALLOW_NETWORK denies Meshcat
                    raise ParameterError(
                        f"--meshcat: Meshcat cannot start: {e}") from None
                print(f"live Meshcat at {live.web_url()}")
            summary = run_push(scenario=scenario, output_dir=args.out,
                               progress=None if args.quiet else _progress, meshcat=live,
                               humanoid_replay=args.humanoid_replay)
            print(summary["verdict"])
            print(f"wrote {args.out}/summary.json, log.csv, recovery.png"
                  + (", replay.html" if summary["replay"] == "replay.html" else "")
                  + (f", {summary['humanoid_replay']}" if summary["humanoid_replay"]
                     else ""))
            if live is not None and sys.stdin is not None and sys.stdin.isatty():
                input("press Enter to close the live Meshcat ")
            return 0 if summary["recovered"] else 1
        if args.command == "map":
            return run_map_command(args)
        from balance_mpc.diagrams.figures import write_figures
        data = write_figures(args.out, progress=lambda s: print(s, file=sys.stderr))
        for k in ("fig1", "fig2", "fig3", "fig5"):
            print(k, json.dumps({kk: vv for kk, vv in data[k].items()
                                 if not isinstance(vv, dict) or k == "fig3"}))
        return 0
    except BalanceMpcError as e:
        # One line: exit status 1 is kept for "fell", so errors must not look alike.
        print(f"balance-mpc: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except Exception:  # a bug: its traceback, then the status of an error, not of a fall
        traceback.print_exc()
        print("balance-mpc: internal error (the traceback above)", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
