"""Planner time per tick on the Fig 5 recovery, as ratios measured in one run.

    python benchmarks/planner_tick.py [--repeats 3] [--ipopt-ticks 4] [--baseline DIR]

1. Runs the Fig 5 scenario (1.5 m g forward, 0.05 s) on the reduced model once, and
   records the planner's inputs at every tick.
2. Replays those ticks, each `--repeats` times (medians over the repeats), with:
   - the production tick: durations optimised by the real-time iteration
     (`MpcParameters.max_qps_per_tick`, 4 by default), persistent warm-started OSQP;
   - the fixed-duration tick (durations not optimised: the plain QP path);
   - rebuilding everything every tick (a new core, its construction timed too: new
     MathematicalPrograms and OSQP workspaces, no warm start);
   - per QP, on the QP each tick chose: the persistent OSQP update+solve, Drake's
     OsqpSolver through MathematicalProgram (set up anew each solve), and Clarabel;
   - the Ipopt reference of the durations (systems/step_timing_reference.py) on a few
     stepping ticks;
   - with `--baseline DIR` (another checkout, e.g. `git worktree add /tmp/old HEAD~1`),
     that checkout's planner core (systems/mpc_problem.py, qp_solver.py, mpc_core.py)
     on the same ticks in the same process, repeats interleaved with this one's, and
     the ratios of medians and p95 (this / baseline);
   - the converged search (`MpcParameters.max_qps_per_tick = None`: every tick
     searches the durations to convergence) on its own run's ticks, interleaved
     likewise; `--budget N` sets the production tick's max_qps_per_tick instead of
     the default (0: None, the converged search, and then nothing alongside).
For each: max, p95 and median tick, ticks under the paper's 10 ms, and QP solves per
tick (a Clarabel solve counted CLARABEL_QP_COST). Prints medians and p95 in ms and every figure as a ratio to the production tick's
median measured in the same run. Not a test: nothing here passes or fails.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

from balance_mpc.diagrams.reduced_model import MakeReducedModelSimulation
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.models.parameters import CLARABEL_QP_COST, MpcParameters
from balance_mpc.systems.mpc_core import DOUBLE_SUPPORT, BalanceMpcCore, TickStats
from balance_mpc.systems.mpc_problem import MeasuredState


def record_ticks(scenario: Scenario):
    """The planner inputs of every tick of one closed-loop run."""
    from pydrake.systems.analysis import Simulator
    sim = MakeReducedModelSimulation(scenario)
    core = sim.planner.core
    ticks = []
    original = core.plan

    def recording_plan(t, com, trunk, feet, gait, last_plan=None):
        ticks.append((t, np.array(com), np.array(trunk), np.array(feet),
                      copy.deepcopy(gait), last_plan))
        return original(t, com, trunk, feet, gait, last_plan)

    core.plan = recording_plan
    simulator = Simulator(sim.diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-9)
    simulator.AdvanceTo(scenario.duration_s)
    return ticks


def time_ticks(make_core, ticks, repeats):
    """Median over repeats of each tick's wall time (s), and the last core."""
    medians, cores = time_interleaved({"": make_core}, ticks, repeats)
    return medians[""], cores[""]


def time_interleaved(makers, ticks, repeats):
    """Like `time_ticks` for several cores, their repeats interleaved (so that the
    machine's load drifts alike for all): ({name: per-tick medians (s)}, {name: core})."""
    per = {name: np.zeros((repeats, len(OWN_TICKS.get(name, ticks)))) for name in makers}
    cores = {}
    QPS.clear()
    for r in range(repeats):
        for name, make_core in makers.items():
            core = cores[name] = make_core()
            own = OWN_TICKS.get(name, ticks)
            if per[name].shape[1] != len(own):
                per[name] = np.zeros((repeats, len(own)))
            counts = QPS.setdefault(name, np.zeros(len(own)))
            for i, (t, com, trunk, feet, gait, last) in enumerate(own):
                start = time.perf_counter()
                core.plan(t, com, trunk, feet, gait, last)
                per[name][r, i] = time.perf_counter() - start
                st = core.stats
                counts[i] = st.qp_solves + CLARABEL_QP_COST * getattr(
                    st, "clarabel_solves", 0)
    return {name: np.median(x, axis=0) for name, x in per.items()}, cores


OWN_TICKS = {}
"""{name: ticks recorded in that core's own closed loop} (the real-time iteration
carries its search in the gait state, so it replays its own run's inputs)."""

QPS = {}
"""{name: QP solves of each tick (a Clarabel solve counted CLARABEL_QP_COST), from the
last repeat of `time_interleaved` (a baseline without Clarabel counts: OSQP only)."""


def load_baseline_core(checkout: str):
    """`BalanceMpcCore` of another checkout's systems/{mpc_problem, qp_solver,
    mpc_core}.py, imported beside this one's (the rest of the package is shared)."""
    names = ("mpc_problem", "qp_solver", "mpc_core")
    saved = {n: sys.modules.get(f"balance_mpc.systems.{n}") for n in names}
    try:
        for n in names:
            full = f"balance_mpc.systems.{n}"
            spec = importlib.util.spec_from_file_location(
                full, Path(checkout) / "systems" / f"{n}.py")
            module = importlib.util.module_from_spec(spec)
            sys.modules[full] = module   # what the next module's imports bind to
            spec.loader.exec_module(module)
        return module.BalanceMpcCore
    finally:
        for n, m in saved.items():
            sys.modules[f"balance_mpc.systems.{n}"] = m


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ipopt-ticks", type=int, default=4)
    ap.add_argument("--baseline", default=None,
                    help="another checkout whose planner core to time alongside")
    ap.add_argument("--budget", type=int, default=None,
                    help="max_qps_per_tick of the production tick (default: "
                         "MpcParameters' own; 0: None, the converged search)")
    args = ap.parse_args()
    sc = Scenario()
    if args.budget is not None:
        sc = dataclasses.replace(sc, mpc=dataclasses.replace(
            sc.mpc, max_qps_per_tick=args.budget or None))
    budget = sc.mpc.max_qps_per_tick
    converged_mpc = dataclasses.replace(sc.mpc, max_qps_per_tick=None)
    ticks = record_ticks(sc)
    stepping = [i for i, tk in enumerate(ticks) if tk[4].swing_foot != DOUBLE_SUPPORT]
    print(f"Fig 5 run: {len(ticks)} ticks, {len(stepping)} in single support")

    makers = {"this": lambda: BalanceMpcCore(sc.body, sc.weights, sc.mpc)}
    if budget is not None:
        makers["converged"] = lambda: BalanceMpcCore(sc.body, sc.weights, converged_mpc)
        OWN_TICKS["converged"] = record_ticks(dataclasses.replace(sc, mpc=converged_mpc))
    if args.baseline:
        Baseline = load_baseline_core(args.baseline)
        makers["baseline"] = lambda: Baseline(sc.body, sc.weights, sc.mpc)
    medians, _ = time_interleaved(makers, ticks, args.repeats)
    qps = dict(QPS)
    prod = medians["this"]
    fixed_mpc = MpcParameters(optimize_durations=False)
    fixed, _ = time_ticks(lambda: BalanceMpcCore(sc.body, sc.weights, fixed_mpc), ticks,
                          args.repeats)
    # Rebuild every tick: a fresh core (programs, workspaces) for each tick.
    # Timed with the core's construction: with a budget the core sets its first OSQP
    # workspaces up when it is made, which is part of rebuilding.
    rebuild = np.zeros(len(ticks))
    for i, (t, com, trunk, feet, gait, last) in enumerate(ticks):
        start = time.perf_counter()
        fresh = BalanceMpcCore(sc.body, sc.weights, sc.mpc)
        fresh.plan(t, com, trunk, feet, gait, last)
        rebuild[i] = time.perf_counter() - start

    base = np.median(prod)

    def row(name, x, idx=None):
        x = np.asarray(x if idx is None else x[idx])
        med, p95 = np.median(x), np.percentile(x, 95)
        print(f"  {name:58s} median {med * 1e3:8.2f} ms  p95 {p95 * 1e3:8.2f} ms  "
              f"(median x{med / base:6.2f})")

    print("Per tick (all ticks; ratios to the production tick's median):")
    row("production: durations optimised, warm OSQP", prod)
    row("fixed durations (the QP path)", fixed)
    row("rebuild every tick (new programs and workspaces)", rebuild)
    print("Per tick, single-support ticks only:")
    row("production", prod, stepping)
    row("fixed durations", fixed, stepping)
    row("rebuild every tick", rebuild, stepping)
    bound = 10e-3  # the paper's "less than 10 ms" for the nonlinear scheme
    print(f"Production ticks under the paper's 10 ms: {int(np.sum(prod < bound))} of "
          f"{len(prod)}; the slowest: " + ", ".join(
              f"t = {ticks[i][0]:.2f} s {prod[i] * 1e3:.1f} ms (x{prod[i] / base:.0f})"
              for i in np.argsort(-prod)[:5]))
    print("Every tick (max, p95, ticks under 10 ms; QPs per tick, Clarabel counted "
          f"{CLARABEL_QP_COST}):")
    production = "converged search every tick" if budget is None else \
        f"real-time iteration, max_qps_per_tick={budget}"
    for name, label in (("this", f"production ({production})"),
                        ("converged", "converged search every tick (None)"),
                        ("baseline", f"baseline {args.baseline}")):
        if name not in medians:
            continue
        x, q = medians[name], qps[name]
        own = OWN_TICKS.get(name, ticks)
        print(f"  {label:58s} max {x.max() * 1e3:7.2f} ms  p95 "
              f"{np.percentile(x, 95) * 1e3:7.2f} ms  median {np.median(x) * 1e3:6.2f} ms"
              f"  under 10 ms: {int(np.sum(x < bound))} of {len(x)}  QPs/tick median "
              f"{np.median(q):.0f} max {q.max():.0f}")
        if name != "this":
            print(f"    {name} / production: max x{x.max() / prod.max():.3f}, p95 x"
                  f"{np.percentile(x, 95) / np.percentile(prod, 95):.3f}, median x"
                  f"{np.median(x) / np.median(prod):.3f}; slowest: " + ", ".join(
                      f"t = {own[i][0]:.2f} s {x[i] * 1e3:.1f} ms ({q[i]:.0f} QPs)"
                      for i in np.argsort(-x)[:4]))
    if args.baseline:
        old = medians["baseline"]
        print(f"Against the baseline {args.baseline} (same ticks, interleaved repeats):")
        for name, idx in (("all ticks", None), ("single-support ticks", stepping)):
            a = prod if idx is None else prod[idx]
            b = old if idx is None else old[idx]
            row(f"baseline production, {name}", b)
            print(f"    this / baseline, {name}: median x{np.median(a) / np.median(b):.2f},"
                  f" p95 x{np.percentile(a, 95) / np.percentile(b, 95):.2f}")

    # Per-QP comparison on the QP each tick chose.
    build, warm, drake_osqp, clarabel, sizes = [], [], [], [], []
    # The converged search's core: one workspace per gait over the whole pattern.
    qcore = BalanceMpcCore(sc.body, sc.weights, converged_mpc)
    for (t, com, trunk, feet, gait, last) in ticks:
        qcore.plan(t, com, trunk, feet, gait, last)
    for (t, com, trunk, feet, gait, _) in ticks:
        g = qcore.advance_gait(gait, t)
        f = feet.reshape(2, 4)
        st = MeasuredState(com=com, trunk=trunk, feet=f[:, :3].copy(),
                           swing_target_m=g.target_m if g.swing_foot >= 0 else None)
        foot = g.swing_foot if g.swing_foot >= 0 else qcore.choose_swing_foot(
            f[:, 0], com, g)
        d1 = max(1e-3, g.touchdown_time_s - t) if g.swing_foot >= 0 else 0.3
        sch = qcore.schedule_for(g, t, d1, 0.3, foot)
        qcore.stats = TickStats()  # a fresh budget for each QP timed here
        cand = qcore.solve_schedule(st, sch, d1, 0.3)
        ws = qcore.solvers.workspace(sch.key(), cand.qp.pattern)
        sizes.append((cand.qp.num_variables, cand.qp.num_constraints))
        start = time.perf_counter()
        qp = qcore.problem.build(st, sch)
        built = time.perf_counter()
        ws.set_qp(qp)
        ws.solve_osqp()
        warm.append(time.perf_counter() - built)
        build.append(built - start)
        ws.sync_program()
        drake_osqp.append(ws.solve_drake("osqp").solve_time_s)
        clarabel.append(ws.solve_drake("clarabel").solve_time_s)
    nv = np.array(sizes)
    print(f"One QP (the tick's schedule): {int(np.median(nv[:, 0]))} variables, "
          f"{int(np.median(nv[:, 1]))} constraints (median; range "
          f"{nv[:, 0].min()}-{nv[:, 0].max()} / {nv[:, 1].min()}-{nv[:, 1].max()})")
    row("QP: build (MpcProblem.build)", build)
    row("QP: persistent OSQP, update + warm solve", warm)
    row("QP: Drake OsqpSolver via MathematicalProgram (new setup)", drake_osqp)
    row("QP: Drake ClarabelSolver via MathematicalProgram (fallback)", clarabel)

    try:
        from balance_mpc.systems.step_timing_reference import solve_durations_with_ipopt
    except ImportError as e:
        print(f"Ipopt reference not available: {e}")
        return
    ipopt = []
    for i in stepping[:args.ipopt_ticks]:
        t, com, trunk, feet, gait, last = ticks[i]
        g = qcore.advance_gait(gait, t)
        if g.swing_foot < 0:
            continue
        f = feet.reshape(2, 4)
        st = MeasuredState(com=com, trunk=trunk, feet=f[:, :3].copy(),
                           swing_target_m=g.target_m)
        start = time.perf_counter()
        solve_durations_with_ipopt(qcore, st, g, t, g.swing_foot)
        ipopt.append(time.perf_counter() - start)
    if ipopt:
        row(f"Ipopt reference of the durations ({len(ipopt)} ticks)", ipopt)


if __name__ == "__main__":
    main()
