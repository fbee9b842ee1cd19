"""Planner time on the Fig 5 recovery, against a frozen copy of an older package.

    python benchmarks/planner_tick.py [--baseline-commit 08131d7] [--repeats 5]
        [--ipopt-ticks 1] [--horizons 25,50,100,200]

The baseline is `git archive <commit>` of models/, systems/ and diagrams/, its imports
renamed to `balance_mpc_<commit>` so that it runs in this process beside this version
(as `benchmarks/whole_body_rtf.py --baseline` runs an older package, there in a child
process); every measurement alternates the two, so that both see the same load.
Prints, beside the paper's 10 ms, in ms and as ratios this / baseline:

1. The fixed-timing QP (state and grid in, solution out; plan assembly excluded) on
   the schedule of every tick of the Fig 5 run (durations fixed): build and solve,
   medians over the ticks of the median of `--repeats`; and the QP sizes.
2. The production tick (`MpcParameters()`: the real-time iteration, 4 QPs a tick), each
   package replaying its own closed loop's ticks `--repeats` times: median and p95
   over the ticks, and the median over the repeats of each repeat's slowest tick (the
   push ticks are the slowest).
3. The converged search (`max_qps_per_tick=None`) on single-support ticks, against
   the Ipopt reference of the same tick (`step_timing_reference`, this package's).
4. Growth with the number of nodes N (`--horizons`): the production tick's median on
   the first ticks of the run at each N, and the log-log slope fitted to them.
5. Construction of a planner core.

BLAS runs on one thread (OPENBLAS_NUM_THREADS=1 unless set): the planner is one
control loop, and on this 2-core machine shared with other work numpy's threaded
products of the condensed QP's small matrices cost up to 15x their single-thread time.

Not a test: nothing here passes or fails.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")   # before numpy is imported

import argparse  # noqa: E402
import copy  # noqa: E402
import dataclasses  # noqa: E402
import importlib  # noqa: E402
import io  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tarfile  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER_S = 10e-3   # the paper's "less than 10 ms" for the nonlinear scheme


def package(name: str) -> SimpleNamespace:
    """What the benchmark uses of one package (`balance_mpc` or a frozen copy)."""
    def get(*modules):
        # The first of the names that exists: a frozen copy has the older layout
        # (systems.mpc_core, systems.mpc_problem before systems.planner).
        for m in modules:
            try:
                return importlib.import_module(f"{name}.{m}")
            except ModuleNotFoundError:
                continue
        raise ModuleNotFoundError(f"{name}: none of {modules}")
    core = get("systems.planner.core", "systems.mpc_core")
    return SimpleNamespace(
        name=name, core=core.BalanceMpcCore, GaitState=core.GaitState,
        DOUBLE_SUPPORT=core.DOUBLE_SUPPORT, parameters=get("models.parameters"),
        MeasuredState=get("systems.planner.supports", "systems.mpc_problem").MeasuredState,
        Scenario=get("diagrams.scenario").Scenario,
        simulation=get("diagrams.reduced_model").MakeReducedModelSimulation)


def frozen_package(commit: str) -> SimpleNamespace:
    """The package at `commit`, renamed `balance_mpc_<commit>`, imported from a copy."""
    name = f"balance_mpc_{commit}"
    target = Path(tempfile.mkdtemp(prefix="planner_tick_")) / name
    data = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "models", "systems",
                           "diagrams"], check=True, capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(target, filter="data")
    (target / "__init__.py").write_text("")
    for path in target.rglob("*.py"):
        path.write_text(re.sub(r"\bbalance_mpc\.", f"{name}.", path.read_text()))
    sys.path.insert(0, str(target.parent))
    return package(name)


def convert(obj, pkg):
    """A parameter dataclass of this package as the same class of `pkg` (the fields
    both have)."""
    cls = getattr(pkg.parameters, type(obj).__name__)
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in dataclasses.asdict(obj).items() if k in names})


def params(pkg, mpc=None):
    """(body, weights, mpc) of the Fig 5 scenario, as `pkg`'s classes."""
    sc = pkg.Scenario()
    return sc.body, sc.weights, sc.mpc if mpc is None else convert(mpc, pkg)


def record_ticks(pkg, mpc=None):
    """The planner inputs of every tick of the Fig 5 closed loop with `pkg`."""
    from pydrake.systems.analysis import Simulator
    sc = pkg.Scenario()
    if mpc is not None:
        sc = dataclasses.replace(sc, mpc=convert(mpc, pkg))
    sim = pkg.simulation(sc)
    core, ticks = sim.planner.core, []
    original = core.plan

    def recording(t, com, trunk, feet, gait, last_plan=None):
        ticks.append((t, np.array(com), np.array(trunk), np.array(feet),
                      copy.deepcopy(gait), last_plan))
        return original(t, com, trunk, feet, gait, last_plan)

    core.plan = recording
    simulator = Simulator(sim.diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-9)
    simulator.AdvanceTo(sc.duration_s)
    return ticks


def replay(make_core, ticks):
    """Wall time (s) of each tick replayed on a fresh core."""
    core = make_core()
    out = np.zeros(len(ticks))
    for i, (t, com, trunk, feet, gait, last) in enumerate(ticks):
        start = time.perf_counter()
        core.plan(t, com, trunk, feet, gait, last)
        out[i] = time.perf_counter() - start
    return out


def fixed_timing_qps(pkg, ticks, mpc=None):
    """Per tick: (state, schedule) of the tick's fixed-duration schedule."""
    core = pkg.core(*params(pkg, mpc))
    out = []
    for (t, com, trunk, feet, gait, _) in ticks:
        g = core.advance_gait(gait, t)
        f = feet.reshape(2, 4)
        swinging = g.swing_foot != pkg.DOUBLE_SUPPORT
        st = pkg.MeasuredState(com=com, trunk=trunk, feet=f[:, :3].copy(),
                               swing_target_m=g.target_m if swinging else None)
        foot = g.swing_foot if swinging else core.choose_swing_foot(f[:, 0], com, g)
        d1 = max(1e-3, g.touchdown_time_s - t) if swinging else 0.3
        out.append((st, core.schedule_for(g, t, d1, 0.3, foot)))
    return out


def time_qps(pkg, qps, repeats, keep="run"):
    """(build (s), solve (s), sizes) per QP, medians over repeats; the solver is the
    package's production one. Each repeat starts a fresh core and builds the QPs in
    the run's order, so that what the builder keeps (the condensed builder's grids
    and row patterns) is what a run has kept by then (`keep="run"`); `keep="pattern"`
    drops the grids before each build (a new grid, a known pattern) and
    `keep="nothing"` drops both (the first QP of its kind)."""
    b = np.zeros((repeats, len(qps)))
    s = np.zeros((repeats, len(qps)))
    sizes = []
    for r in range(repeats):
        core = pkg.core(*params(pkg))
        if hasattr(core, "builder"):
            builder = core.builder
            build = builder.build
            solve = lambda qp, key, c=core: c.solver.solve(qp, key)  # noqa: E731
        else:   # the sparse QP, its OSQP cache (the real-time iteration's kind)
            builder = None
            build = core.problem.build
            solve = lambda qp, key, c=core: c.solvers.solve(  # noqa: E731
                qp, key, real_time=True)
        for i, (st, sch) in enumerate(qps):
            if builder is not None and keep != "run":
                builder._grids.clear()
                if keep == "nothing":
                    builder._patterns.clear()
            t0 = time.perf_counter()
            qp = build(st, sch)
            t1 = time.perf_counter()
            solve(qp, sch.key())
            s[r, i] = time.perf_counter() - t1
            b[r, i] = t1 - t0
            if r == 0:
                sizes.append((qp.num_variables, qp.num_constraints))
    return np.median(b, 0), np.median(s, 0), np.array(sizes)


def ms(x) -> str:
    return f"{x * 1e3:8.3f} ms"


def line(label, this, base=None, target=None):
    """One measurement: ms, its share of the paper's 10 ms, the ratio to the baseline
    and, if given, issue 15's target (a bound in s) and whether it is met."""
    ratio = f"   x{this / base:6.3f} of baseline ({ms(base).strip()})" if base else ""
    goal = ""
    if target is not None:
        goal = f"   target <= {target * 1e3:g} ms: {'met' if this <= target else 'NOT met'}"
    print(f"  {label:52s} {ms(this)}  ({this / PAPER_S:6.3f} of 10 ms){ratio}{goal}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-commit", default="08131d7")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ipopt-ticks", type=int, default=1)
    ap.add_argument("--horizons", default="25,50,100,200")
    args = ap.parse_args()
    this = package("balance_mpc")
    base = frozen_package(args.baseline_commit)
    pkgs = {"this": this, "baseline": base}
    print(f"this: {ROOT}; baseline: {args.baseline_commit} (frozen copy, same process)")

    # 1. The fixed-timing QP.
    ticks = {k: record_ticks(p) for k, p in pkgs.items()}
    print(f"Fig 5 run: {len(ticks['this'])} ticks (baseline's run: "
          f"{len(ticks['baseline'])})")
    qps = {k: fixed_timing_qps(p, ticks["this"]) for k, p in pkgs.items()}
    res = {k: time_qps(p, qps[k], args.repeats) for k, p in pkgs.items()}
    print("1. Fixed-timing QP on each tick's schedule (medians over the ticks):")
    for i, label in ((0, "build"), (1, "solve")):
        line(label, np.median(res["this"][i]), np.median(res["baseline"][i]))
    line("build + solve", np.median(res["this"][0] + res["this"][1]),
         np.median(res["baseline"][0] + res["baseline"][1]), target=0.1e-3)
    for keep, label in (("pattern", "a new grid, its pattern kept"),
                        ("nothing", "a new grid and a new pattern")):
        b_, s_, _ = time_qps(this, qps["this"], args.repeats, keep=keep)
        line(f"build + solve, {label}", np.median(b_ + s_))
    for k in pkgs:
        sz = res[k][2]
        print(f"  QP size ({k}): {int(np.median(sz[:, 0]))} variables, "
              f"{int(np.median(sz[:, 1]))} constraint rows (median; range "
              f"{sz[:, 0].min()}-{sz[:, 0].max()} / {sz[:, 1].min()}-{sz[:, 1].max()})")

    # 2. The production tick, each package on its own run's ticks.
    per = {k: np.zeros((args.repeats, len(ticks[k]))) for k in pkgs}
    for r in range(args.repeats):
        for k, p in pkgs.items():
            per[k][r] = replay(lambda p=p: p.core(*params(p)), ticks[k])
    print(f"2. Production tick (real-time iteration; per-tick medians of {args.repeats} "
          "replays):")
    med = {k: np.median(v, 0) for k, v in per.items()}
    line("median tick", np.median(med["this"]), np.median(med["baseline"]), target=1e-3)
    line("p95 tick", np.percentile(med["this"], 95), np.percentile(med["baseline"], 95),
         target=3e-3)
    slow = {k: np.median(v.max(1)) for k, v in per.items()}
    line(f"slowest tick of a replay (median of {args.repeats})", slow["this"],
         slow["baseline"], target=5e-3)
    slowest_ticks(this, ticks["this"], per["this"])

    # 3. The converged search against Ipopt.
    if args.ipopt_ticks > 0:
        converged_against_ipopt(this, base, args.ipopt_ticks)
    growth_and_construction(this, base, pkgs, ticks, args)


def slowest_ticks(pkg, ticks, per, count=3):
    """The `count` slowest ticks (per-tick medians of the replays): what each built
    and solved (`BalanceMpcCore.stats`, from one more replay)."""
    core = pkg.core(*params(pkg))
    stats = []
    for (t, com, trunk, feet, gait, last) in ticks:
        core.plan(t, com, trunk, feet, gait, last)
        stats.append(copy.copy(core.stats))
    med = np.median(per, 0)
    for i in np.argsort(med)[::-1][:count]:
        st = stats[i]
        print(f"    tick at t = {ticks[i][0]:.3f} s: {med[i] * 1e3:.2f} ms; "
              f"{st.qp_solves} QPs ({st.clarabel_solves} second checks, "
              f"{getattr(st, 'certificates', 0)} settled by a certificate), "
              f"build {st.build_time_s * 1e3:.2f} ms, solvers {st.qp_time_s * 1e3:.2f} ms")


def converged_against_ipopt(this, base, count):
    """Section 3: the converged search's tick, this and baseline, against Ipopt."""
    from balance_mpc.systems.planner.step_timing_reference import solve_durations_with_ipopt
    conv_mpc = dataclasses.replace(this.Scenario().mpc, max_qps_per_tick=None)
    conv_ticks = record_ticks(this, conv_mpc)
    stepping = [tk for tk in conv_ticks if tk[4].swing_foot != this.DOUBLE_SUPPORT]
    core = this.core(*params(this, conv_mpc))
    bcore = base.core(*params(base, conv_mpc))
    conv, bconv, ipopt, agree = [], [], [], []
    for (t, com, trunk, feet, gait, last) in stepping[1:1 + count]:
        for c, out in ((core, conv), (bcore, bconv)):
            start = time.perf_counter()
            plan, _ = c.plan(t, com, trunk, feet, gait, last)
            out.append(time.perf_counter() - start)
        g = core.advance_gait(gait, t)
        f = feet.reshape(2, 4)
        st = this.MeasuredState(com=com, trunk=trunk, feet=f[:, :3].copy(),
                                swing_target_m=g.target_m)
        start = time.perf_counter()
        ref = solve_durations_with_ipopt(core, st, g, t, g.swing_foot,
                                         keep_stepping=g.keep_stepping)
        ipopt.append(time.perf_counter() - start)
        agree.append(abs(plan.steps[0].touchdown_time_s - t - ref.d1))
    print(f"3. Converged search on {len(conv)} single-support tick(s), against Ipopt:")
    line("converged search tick", np.median(conv), np.median(bconv))
    line("Ipopt reference (same ticks)", np.median(ipopt))
    met = "met" if np.median(ipopt) >= 50 * np.median(conv) else "NOT met"
    print(f"  Ipopt / converged search: x{np.median(ipopt) / np.median(conv):.0f} "
          f"(baseline x{np.median(ipopt) / np.median(bconv):.0f}; target >= x50: {met}); "
          f"|D1 - Ipopt's D1| "
          f"max {max(agree):.4f} s")


def growth_and_construction(this, base, pkgs, ticks, args):
    """Sections 4 and 5."""
    horizons = [int(x) for x in args.horizons.split(",")]
    first = ticks["this"][:12]
    growth = {k: [] for k in pkgs}
    print("4. Production tick against the horizon N (median over the run's first "
          f"{len(first)} ticks, {args.repeats} replays):")
    for N in horizons:
        mpc_n = dataclasses.replace(this.Scenario().mpc, horizon_intervals=N)
        for k, p in pkgs.items():
            rows = [replay(lambda p=p, m=mpc_n: p.core(*params(p, m)), first)
                    for _ in range(args.repeats)]
            growth[k].append(np.median(np.median(rows, 0)))
        line(f"N = {N} ({qp_size(this, mpc_n, first)})", growth["this"][-1],
             growth["baseline"][-1])
    for k in pkgs:
        slope = np.polyfit(np.log(horizons), np.log(growth[k]), 1)[0]
        tail = np.log(growth[k][-1] / growth[k][-2]) / np.log(horizons[-1] / horizons[-2])
        met = f"; target <= 1.1: {'met' if slope <= 1.1 else 'NOT met'}" \
            if k == "this" else ""
        print(f"  {k}: fitted log-log exponent {slope:.2f} "
              f"(N = {horizons[-2]} to {horizons[-1]}: {tail:.2f}){met}")

    # 5. Construction.
    build = {k: [] for k in pkgs}
    for _ in range(args.repeats):
        for k, p in pkgs.items():
            b, w, m = params(p)
            start = time.perf_counter()
            p.core(b, w, m)
            build[k].append(time.perf_counter() - start)
    print("5. Construction of a planner core (median):")
    line("BalanceMpcCore(...)", np.median(build["this"]), np.median(build["baseline"]),
         target=20e-3)


def qp_size(pkg, mpc, ticks) -> str:
    """The first tick's fixed-timing QP size at horizon `mpc` (variables / rows)."""
    st, sch = fixed_timing_qps(pkg, ticks[:1], mpc)[0]
    qp = pkg.core(*params(pkg, mpc)).builder.build(st, sch)
    return f"{qp.num_variables} / {qp.num_constraints}"


if __name__ == "__main__":
    main()
