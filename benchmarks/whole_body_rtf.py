"""Real-time factor of the Fig 4 whole-body push recovery, and where the time goes.

    DRAKE_ALLOW_NETWORK=none python benchmarks/whole_body_rtf.py [--runs 3]
        [--duration 3.0] [--cprofile 0] [--time-step S]
        [--baseline PACKAGE_DIR [--baseline-time-step S]]

Runs the paper's Fig 4 scenario on the whole-body humanoid (`WholeBodyScenario()`:
1.5 m g forward for 0.05 s at the CoM, what `balance-mpc push --model whole_body`
runs, without Meshcat) `--runs` times and prints:

- per run, and as the median of the runs, the real-time factor: simulated seconds
  per wall second of `Simulator.AdvanceTo` (what summary.json reports), and the
  verdict;
- where the wall time of the simulation goes, as shares (ratios of the total wall
  time of the simulation, medians over the runs):
  planner (BalanceMpcPlanner: its re-plans and output ports, the QPs inside),
  swing feet (SwingFootInterpolator), IK (SagittalWholeBodyIk / WholeBodyIk, if the
  Diagram has them), controller (WholeBodyController: dynamics, task set-up, QP),
  estimator (HumanoidStateEstimator), other Python systems (push source, ground
  reaction meter, plan logger, fall monitor), and the rest: the C++ side, i.e. the
  MultibodyPlant's discrete update (SAP contact) and Drake's framework (event
  dispatch, Adders, MatrixGains, loggers, caches). The plant's part of that rest is
  estimated in the same process by replaying logged states of the last run through
  the plant's discrete update (a plant context of its own, the logged torques fixed on
  its actuation port) and multiplying the per-step time by the number of plant steps;
- the controller's own split (QP solve vs the rest of its tick, from its QpTick
  records) and which solver answered its ticks;
- with `--baseline DIR`, another version of the package against this one: DIR holds
  a `balance_mpc` package (say a checkout of an older commit, installed or linked
  there), put first on the PYTHONPATH of a child process. Each run is one child
  process of this script, the baseline's and this version's alternating (each with
  the same instrumentation, applied to its own classes), so that both see the same
  load; then their medians side by side: real-time factor, the same by CPU time
  (simulated seconds per CPU second of the process in AdvanceTo: less moved by other
  jobs on the machine than the wall time), shares, and the wall time per simulated
  second outside the planner (the part that this version's planner does not decide),
  with the ratios, and the ratio of the real-time factors of each alternated pair.

`--time-step S` runs this version's plant and controller every S seconds (default the
Diagram's, WHOLE_BODY_TIME_STEP_S = 2 ms); with `--baseline`, `--baseline-time-step S`
does the same for the baseline's runs, so that `--baseline` this package's own
directory with `--baseline-time-step 0.001` times the 1 ms plant against the 2 ms one.

The Python systems are measured by wrapping their methods (the callbacks the Diagram
calls, and their helpers) with a timer that keeps exclusive time: a callback that
evaluates an input port, and so runs another system's callback, is not charged for
that one. The wrappers are installed on the classes before the Diagram is built and
removed after; their own cost (a few microseconds a call) is printed. `--cprofile K`
also profiles one more run with cProfile and prints its K most expensive functions
(own time). Timings on a shared machine are noisy: read the ratios, not the
milliseconds. Not a test: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import functools
import inspect
import json
import math
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from typing import Dict, List

import numpy as np

from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from balance_mpc.diagrams import whole_body
from balance_mpc.diagrams.whole_body import WholeBodyScenario, simulate_whole_body
from balance_mpc.models.humanoid import AddHumanoid, HumanoidParameters, HumanoidPlantConfig
from balance_mpc.systems.balance_mpc_planner import BalanceMpcPlanner
from balance_mpc.systems.plan_logger import PlanLogger
from balance_mpc.systems.push_source import PushSource
from balance_mpc.systems.swing_foot_interpolator import SwingFootInterpolator
from balance_mpc.systems.whole_body.controller_system import WholeBodyController
from balance_mpc.systems.whole_body.estimator_system import HumanoidStateEstimator
from balance_mpc.systems.whole_body.ground_reaction import GroundReaction
from balance_mpc.systems.whole_body.ik import SagittalWholeBodyIk
from balance_mpc.systems.whole_body.ik_system import WholeBodyIk

CATEGORIES = {
    "planner": [BalanceMpcPlanner],
    "swing feet": [SwingFootInterpolator],
    "IK": [SagittalWholeBodyIk, WholeBodyIk],
    "controller": [WholeBodyController],
    "estimator": [HumanoidStateEstimator],
    "other Python": [PushSource, PlanLogger, GroundReaction,
                     whole_body._FallMonitor],
}


class ExclusiveTimers:
    """Per-category exclusive wall time of wrapped functions (a stack of child times)."""

    def __init__(self):
        self.seconds: Dict[str, float] = defaultdict(float)
        self.calls: Dict[str, int] = defaultdict(int)
        self._children: List[float] = []

    def wrap(self, category: str, fn):
        children = self._children

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            start = time.perf_counter()
            children.append(0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                inner = children.pop()
                self.seconds[category] += elapsed - inner
                self.calls[category] += 1
                if children:
                    children[-1] += elapsed
        return timed

    def reset(self) -> None:
        self.seconds.clear()
        self.calls.clear()


@contextlib.contextmanager
def instrumented(timers: ExclusiveTimers):
    """Wraps the methods of the CATEGORIES' classes (their own, not inherited ones:
    the callbacks and their helpers) for as long as the context lasts."""
    saved = []
    for category, classes in CATEGORIES.items():
        for cls in classes:
            for name, member in list(vars(cls).items()):
                if not inspect.isfunction(member):
                    continue  # properties, static methods, class attributes
                if name.startswith("__") and name != "__call__":
                    continue
                if name.startswith("get_") or name == "__init__":
                    continue
                saved.append((cls, name, member))
                setattr(cls, name, timers.wrap(f"{category}/{cls.__name__}", member))
    try:
        yield
    finally:
        for cls, name, member in saved:
            setattr(cls, name, member)


def wrapper_overhead_s() -> float:
    """Wall time a wrapper adds to one call (s)."""
    timers = ExclusiveTimers()
    f = timers.wrap("x", lambda: None)
    g = lambda: None  # noqa: E731
    n = 200_000
    start = time.perf_counter()
    for _ in range(n):
        f()
    wrapped = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(n):
        g()
    return max(0.0, (wrapped - (time.perf_counter() - start)) / n)


def plant_step_s(result, scenario, time_step_s: float, samples: int = 100,
                 steps: int = 10) -> float:
    """Median wall time of one discrete step of the plant alone (s): a Diagram of just
    the humanoid's MultibodyPlant and its SceneGraph, as MakePushRecoverySimulation
    configures them, advanced `steps` plant steps from each of `samples` logged states
    of `result`, with the torques logged there fixed on its actuation port."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(HumanoidPlantConfig(time_step_s), builder)
    AddHumanoid(plant, parameters=HumanoidParameters(body=scenario.body))
    plant.Finalize()
    actuation = builder.ExportInput(plant.get_actuation_input_port(), "actuation")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    context = plant.GetMyMutableContextFromRoot(root)
    dt = plant.time_step()
    picks = np.linspace(0, len(result.times_s) - 1, min(samples, len(result.times_s)))
    times = []
    for k in picks.astype(int):
        root.SetTime(0.0)
        plant.SetPositionsAndVelocities(context, result.state[k])
        diagram.get_input_port(actuation).FixValue(root, result.actuation[k])
        simulator.Initialize()
        start = time.perf_counter()
        simulator.AdvanceTo(steps * dt)
        times.append((time.perf_counter() - start) / steps)
    return float(np.median(times))


class Variant:
    """The runs of one version of the Diagram: their results, RTFs and time shares."""

    def __init__(self, name: str, switch):
        self.name, self.switch = name, switch
        self.rtfs: List[float] = []
        self.shares: Dict[str, List[float]] = defaultdict(list)
        self.results, self.simulations = [], []
        self.cpu_s: List[float] = []  # process CPU time of AdvanceTo, per run
        self.calls_by_class: Dict[str, int] = {}
        self.calls = 0

    def run(self, scenario, label: str, time_step_s=None) -> None:
        timers = ExclusiveTimers()
        make = whole_body.MakePushRecoverySimulation

        def keeping(*a, **k):
            self.simulations.append(make(*a, **k))
            timers.reset()  # the build (the initial stance's IK) is not part of the run
            return self.simulations[-1]

        advance = whole_body.advance_with_progress
        cpu = []

        def timed_advance(*a, **k):
            start_cpu = time.process_time()
            try:
                return advance(*a, **k)
            finally:
                cpu.append(time.process_time() - start_cpu)

        whole_body.MakePushRecoverySimulation = keeping
        whole_body.advance_with_progress = timed_advance
        try:
            with self.switch(), instrumented(timers):
                start = time.perf_counter()
                result = simulate_whole_body(scenario, **_time_step(time_step_s))
                build = time.perf_counter() - start - result.wall_time_s
        finally:
            whole_body.MakePushRecoverySimulation = make
            whole_body.advance_with_progress = advance
        self.cpu_s.append(sum(cpu))
        wall = result.wall_time_s
        self.results.append(result)
        self.rtfs.append(result.real_time_factor)
        python = 0.0
        for category, classes in CATEGORIES.items():
            keys = [f"{category}/{cls.__name__}" for cls in classes]
            seconds = sum(timers.seconds.get(k, 0.0) for k in keys)
            self.shares[category].append(seconds / wall)
            python += seconds
            if len(classes) > 1:
                for cls, key in zip(classes, keys):
                    self.shares[f"  {cls.__name__}"].append(
                        timers.seconds.get(key, 0.0) / wall)
        self.shares["C++: plant + framework"].append((wall - python) / wall)
        self.calls = sum(timers.calls.values())
        self.calls_by_class = {k.split("/")[1]: n for k, n in timers.calls.items()}
        print(f"{label}: simulated {float(result.times_s[-1]):.3f} s in {wall:.2f} s "
              f"wall (+{build:.2f} s build and results): real-time factor "
              f"{result.real_time_factor:.3f}; {result.verdict}")

    def report(self, scenario) -> None:
        last = self.results[-1]
        dt = self.simulations[-1].plant.time_step()
        step = plant_step_s(last, scenario, dt)
        steps = round(float(last.times_s[-1]) / dt)
        plant_share = step * steps / last.wall_time_s
        rest = statistics.median(self.shares["C++: plant + framework"]) - plant_share
        print(f"\n[{self.name}, plant step and control period {dt * 1e3:g} ms] "
              f"real-time factor, median of {len(self.rtfs)}: "
              f"{statistics.median(self.rtfs):.3f} (min {min(self.rtfs):.3f}, "
              f"max {max(self.rtfs):.3f})")
        print("where the wall time of AdvanceTo goes (median share over the runs):")
        for category, values in self.shares.items():
            print(f"  {category:24s} {statistics.median(values):6.3f}")
        print(f"    of which the plant's discrete update (replayed, last run): "
              f"{plant_share:.3f} ({step * 1e3:.3f} ms a step x {steps} steps), "
              f"framework and the rest: {rest:.3f}")
        print(f"  calls of the wrapped methods (last run): {self.calls_by_class}")
        overhead = wrapper_overhead_s()
        print(f"  (timer wrappers: {self.calls} calls in the last run, about "
              f"{overhead * self.calls / last.wall_time_s:.3f} of its wall time, charged "
              f"to the categories)")
        solvers = last.qp_solvers
        print(f"controller (last run): mean tick {last.controller_tick_time_s * 1e3:.3f} "
              f"ms, of which the QP solve {last.qp_solve_time_s * 1e3:.3f} ms "
              f"({last.qp_solve_time_s / last.controller_tick_time_s:.2f} of a tick); "
              f"ticks answered by: {dict(solvers)}; planner ticks: "
              f"{len(last.planner_ticks)}")


def _time_step(time_step_s) -> dict:
    """simulate_whole_body's keyword for a plant time step, none for the default (so
    that a baseline package from before the option still runs)."""
    return {} if time_step_s is None else {"plant_time_step_s": time_step_s}


def _child_summary(variant: Variant) -> dict:
    """What a `--json-out` child reports of its runs: per run, the real-time factor,
    the wall and simulated times and the shares."""
    return {"rtf": variant.rtfs,
            "wall_s": [r.wall_time_s for r in variant.results],
            "cpu_s": variant.cpu_s,
            "sim_s": [float(r.times_s[-1]) for r in variant.results],
            "shares": {k: v for k, v in variant.shares.items()},
            "tick_ms": [r.controller_tick_time_s * 1e3 for r in variant.results],
            "qp_ms": [r.qp_solve_time_s * 1e3 for r in variant.results],
            "verdict": [r.verdict for r in variant.results],
            "time_step_s": [sim.plant.time_step() for sim in variant.simulations],
            "package": os.path.dirname(os.path.dirname(os.path.abspath(
                whole_body.__file__)))}


def _against_baseline(args) -> None:
    """Alternates child runs of the baseline package and of this one (see the module
    docstring) and prints their medians side by side."""
    labels = ("baseline", "this version")
    runs = {label: [] for label in labels}
    extra = [] if args.duration is None else ["--duration", str(args.duration)]
    for run in range(args.runs):
        for label in labels:
            env = dict(os.environ)
            step = args.baseline_time_step if label == "baseline" else args.time_step
            step_args = [] if step is None else ["--time-step", str(step)]
            if label == "baseline":
                env["PYTHONPATH"] = os.pathsep.join(
                    [os.path.abspath(args.baseline)]
                    + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
            with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
                out = f.name
            subprocess.run([sys.executable, os.path.abspath(__file__), "--runs", "1",
                            "--json-out", out] + extra + step_args, env=env, check=True,
                           stdout=subprocess.DEVNULL)
            with open(out) as f:
                summary = json.load(f)
            os.unlink(out)
            runs[label].append(summary)
            print(f"run {run + 1} [{label}: {summary['package']}, "
                  f"{summary['time_step_s'][0] * 1e3:g} ms]: real-time factor "
                  f"{summary['rtf'][0]:.3f}; {summary['verdict'][0]}", flush=True)

    def median(label, get):
        return statistics.median(get(s) for s in runs[label])

    def outside_planner(s):  # wall time per simulated second outside the planner
        return (1.0 - s["shares"]["planner"][0]) * s["wall_s"][0] / s["sim_s"][0]

    rows = [("real-time factor", lambda s: s["rtf"][0], "{:.3f}"),
            ("real-time factor by CPU time", lambda s: s["sim_s"][0] / s["cpu_s"][0],
             "{:.3f}"),
            ("wall s per simulated s", lambda s: s["wall_s"][0] / s["sim_s"][0],
             "{:.3f}"),
            ("  outside the planner (s/sim s)", outside_planner, "{:.3f}"),
            ("controller tick (ms)", lambda s: s["tick_ms"][0], "{:.3f}"),
            ("  its QP solve (ms)", lambda s: s["qp_ms"][0], "{:.3f}")]
    for key in runs[labels[1]][0]["shares"]:
        if all(s["shares"].get(key, [0.0])[0] == 0.0 for label in labels
               for s in runs[label]):
            continue  # a category neither version has (the IK)
        rows.append((f"{key.rstrip():28s}  share",
                     lambda s, key=key: s["shares"].get(key, [math.nan])[0], "{:.3f}"))
        rows.append((f"{'':28s}  s/sim s",
                     lambda s, key=key: s["shares"].get(key, [math.nan])[0]
                     * s["wall_s"][0] / s["sim_s"][0], "{:.3f}"))
    print(f"\nmedians of {args.runs} alternated runs each (s/sim s: wall seconds per "
          f"simulated second)")
    print(f"  {'':36s} {labels[0]:>10s} {labels[1]:>13s} {'ratio':>7s}")
    for name, get, fmt in rows:
        a, b = median(labels[0], get), median(labels[1], get)
        ratio = b / a if a else math.nan
        print(f"  {name:36s} {fmt.format(a):>10s} {fmt.format(b):>13s} {ratio:7.2f}")
    pairs = sorted(b["rtf"][0] / a["rtf"][0] for a, b in zip(*runs.values()))
    print(f"  real-time factor ratio of each alternated pair: "
          f"{', '.join(f'{r:.2f}' for r in pairs)}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated time (s); default the scenario's (3 s)")
    parser.add_argument("--cprofile", type=int, default=0, metavar="K",
                        help="also profile one run and print its K costliest functions")
    parser.add_argument("--baseline", metavar="PACKAGE_DIR", default=None,
                        help="a directory holding another balance_mpc package: time it "
                             "against this one, runs alternated (child processes)")
    parser.add_argument("--time-step", type=float, default=None, metavar="S",
                        help="the plant's time step and control period (s); default "
                             "the Diagram's (WHOLE_BODY_TIME_STEP_S)")
    parser.add_argument("--baseline-time-step", type=float, default=None, metavar="S",
                        help="with --baseline: the baseline's plant time step (s); "
                             "default its Diagram's")
    parser.add_argument("--json-out", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.baseline is not None:
        _against_baseline(args)
        return
    fields = {} if args.duration is None else {"duration_s": args.duration}
    scenario = WholeBodyScenario(**fields)

    variants = [Variant("production", contextlib.nullcontext)]
    for run in range(args.runs):
        for variant in variants:
            variant.run(scenario, f"run {run + 1} [{variant.name}]", args.time_step)
    if args.json_out is not None:
        with open(args.json_out, "w") as f:
            json.dump(_child_summary(variants[-1]), f)
        return
    for variant in variants:
        variant.report(scenario)

    if args.cprofile > 0:
        profile = cProfile.Profile()
        profile.enable()
        simulate_whole_body(scenario, **_time_step(args.time_step))
        profile.disable()
        print(f"\ncProfile of one more run, the {args.cprofile} costliest functions by "
              f"own time:")
        pstats.Stats(profile).sort_stats("tottime").print_stats(args.cprofile)


if __name__ == "__main__":
    main()
