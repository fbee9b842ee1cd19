"""The paper's Figures 1, 2, 3 and 5, regenerated from the package.

Each `figN()` computes the figure's data (plain Python dataclasses/dicts, used by the
notebooks and tests), `plot_figN()` draws it, and `write_figures(out_dir)` does all of
them, writing PNGs and `figures.json` with our headline numbers beside the paper's.

Slow work (velocity scans, bisections) is shrunk when the environment variable
BALANCE_MPC_TEST_MODE is set (see `test_mode()`): coarser grids, same assertions. The
closed-loop runs of a curve share one Diagram (see `simulate_reduced`), and each figure
reports its progress run by run through an optional `progress(str)` callback.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from balance_mpc.diagrams.reduced_model import (
    MakeReducedModelSimulation, ReducedResult, ReducedSimulation, simulate_reduced)
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.models.parameters import (BodyParameters, CostWeights, MpcParameters,
                                           PushParameters)
from balance_mpc.systems.planner.core import BalanceMpcCore, GaitState
from balance_mpc.systems.planner.sparse_qp import MeasuredState
from balance_mpc.systems.plan import RIGHT

PAPER = {
    "fig1": {"alpha3": 300, "optimal_step_duration_s": 0.23},
    "fig2": {"ankle_only_limit_mps": 0.37, "ankle_hip_limit_mps": 0.55},
    "fig3": {"onset_mps": {
        "none": "smallest push",
        "10": "near the ankle+hip limit (0.55)",
        "300": "between",
        "1000": "below the ankle-only limit (0.37)"}},
    "fig5": {"recovered": True, "step_durations_s": [0.35, 0.30],
             "final_trunk_angle_rad": "close to pi/2 (bent forward)"},
}
"""The paper's numbers, under the keys figures.json uses for ours."""


def test_mode() -> bool:
    """Whether slow work is shrunk (environment variable BALANCE_MPC_TEST_MODE set)."""
    return os.environ.get("BALANCE_MPC_TEST_MODE", "") not in ("", "0", "false", "False")


def _no_push() -> PushParameters:
    return PushParameters(magnitude_body_weights=0.0)


# ---- Fig 1: cost vs fixed step duration ---------------------------------------------
@dataclass
class Fig1:
    """Optimal cost (21) against a fixed step duration, one curve per alpha3.

    Attributes:
        velocity_mps: the post-impact CoM velocity.
        durations_s: the step durations tried (every step of the horizon has it).
        costs: {label: costs}, label "none" or the alpha3 value as text.
        argmin_s: {label: the duration of least cost}.
    """

    velocity_mps: float
    durations_s: np.ndarray
    costs: Dict[str, np.ndarray]
    argmin_s: Dict[str, float]


def label(alpha3: Optional[float]) -> str:
    """"none" for no penalty, else the alpha3 value as text ("300")."""
    return "none" if alpha3 is None else f"{alpha3:g}"


def fig1(alphas: Sequence[Optional[float]] = (None, 1000.0, 300.0, 100.0, 10.0), *,
         velocity_mps: float = 1.0, body: Optional[BodyParameters] = None,
         durations_s: Optional[np.ndarray] = None,
         progress: Optional[Callable[[str], None]] = None) -> Fig1:
    """Fig 1: the optimal cost at t = 0, standing, CoM velocity `velocity_mps`.

    All steps of the horizon last the same fixed duration; the first starts now.
    `progress`, if given, is called with a line per curve.
    """
    body = body or BodyParameters()
    if durations_s is None:
        step = 0.02 if test_mode() else 0.005
        durations_s = np.round(np.arange(0.10, 0.60 + 1e-9, step), 4)
    state = MeasuredState(com=np.array([body.standing_com_from_ankle_m, velocity_mps, 0]),
                          trunk=np.zeros(3), feet=np.zeros((2, 3)))
    costs, argmin = {}, {}
    for i, a3 in enumerate(alphas):
        if progress:
            progress(f"  fig1: alpha3 = {label(a3)} ({i + 1}/{len(alphas)})")
        core = BalanceMpcCore(body, CostWeights(alpha3=a3), MpcParameters())
        c = np.array([core.solve_schedule(state, core.schedule_for(
            GaitState(), 0.0, float(d), float(d), RIGHT), d, d).cost for d in durations_s])
        costs[label(a3)] = c
        argmin[label(a3)] = float(durations_s[int(np.argmin(c))])
    return Fig1(velocity_mps, np.asarray(durations_s), costs, argmin)


# ---- closed-loop helpers ------------------------------------------------------------
def velocity_scenario(velocity_mps: float, *, weights: CostWeights, mpc: MpcParameters,
                      body: Optional[BodyParameters] = None,
                      duration_s: float = 2.5) -> Scenario:
    """No push: standing with an initial CoM velocity (m/s) for `duration_s` (s)."""
    return Scenario(name=f"v{velocity_mps:.3f}", push=_no_push(),
                    initial_com_velocity_mps=velocity_mps, body=body or BodyParameters(),
                    weights=weights, mpc=mpc, duration_s=duration_s)


def run_velocity(velocity_mps: float, *, weights: CostWeights, mpc: MpcParameters,
                 body: Optional[BodyParameters] = None, duration_s: float = 2.5,
                 simulation: Optional[ReducedSimulation] = None) -> ReducedResult:
    """A closed-loop reduced-model run from standing with an initial CoM velocity,
    on `simulation` if given (see `simulate_reduced`)."""
    return simulate_reduced(velocity_scenario(velocity_mps, weights=weights, mpc=mpc,
                                              body=body, duration_s=duration_s),
                            simulation=simulation)


def velocity_simulation(*, weights: CostWeights, mpc: MpcParameters,
                        body: Optional[BodyParameters] = None,
                        duration_s: float = 2.5) -> ReducedSimulation:
    """One Diagram for all the `run_velocity` runs of a curve."""
    return MakeReducedModelSimulation(velocity_scenario(
        0.0, weights=weights, mpc=mpc, body=body, duration_s=duration_s))


def bisect(predicate: Callable[[float], bool], lo: float, hi: float,
           tol: float) -> float:
    """The boundary where a monotone `predicate` turns from True (at lo) to False."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if predicate(mid):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _reporting(run: Callable[..., ReducedResult],
               progress: Optional[Callable[[str], None]], what: str,
               scan: int) -> Callable[[float], ReducedResult]:
    """`run`, calling progress() with a line before each run: the first `scan` runs
    are the velocity scan (k/scan), later ones a bisection."""
    count = [0]

    def reported(v: float) -> ReducedResult:
        count[0] += 1
        if progress:
            k = count[0]
            where = f"{k}/{scan}" if k <= scan else f"bisection, run {k - scan}"
            progress(f"  {what}: v = {v:.4f} m/s ({where})")
        return run(v)
    return reported


# ---- Fig 2: ankle and hip strategies without stepping -------------------------------
@dataclass
class Fig2:
    """Peak ankle and hip torques vs post-impact velocity, feet kept on the ground.

    Attributes:
        velocities_mps: the velocities of the curves.
        ankle_only: {"recovered", "peak_ankle_Nm", "peak_hip_Nm"} lists, trunk locked.
        ankle_hip: the same with the trunk free.
        ankle_only_limit_mps: largest recoverable velocity, ankle alone.
        ankle_hip_limit_mps: largest recoverable velocity, ankle and hip.
        ankle_torque_limit_Nm: m g times the CoP's reach ahead of the ankle.
    """

    velocities_mps: np.ndarray
    ankle_only: Dict[str, list]
    ankle_hip: Dict[str, list]
    ankle_only_limit_mps: float
    ankle_hip_limit_mps: float
    ankle_torque_limit_Nm: float


def _peaks(r: ReducedResult, body: BodyParameters):
    ankle = r.ankle_torque(body.mass_kg, body.gravity_mps2)
    return float(np.max(np.abs(ankle))), float(np.max(np.abs(r.hip_torque)))


def fig2(*, body: Optional[BodyParameters] = None,
         velocities_mps: Optional[np.ndarray] = None,
         progress: Optional[Callable[[str], None]] = None) -> Fig2:
    """Fig 2: closed-loop runs without stepping, with and without the hip strategy.
    `progress`, if given, is called with a line per run."""
    body = body or BodyParameters()
    w = CostWeights()
    if velocities_mps is None:
        velocities_mps = np.round(np.arange(0.05, 0.66, 0.1 if test_mode() else 0.05), 3)
    tol = 0.01 if test_mode() else 0.0025
    out = {}
    limits = {}
    for key, hip in (("ankle_only", False), ("ankle_hip", True)):
        mpc = MpcParameters(stepping=False, hip_strategy=hip)
        sim = velocity_simulation(weights=w, mpc=mpc, body=body)
        run = _reporting(lambda v, mpc=mpc, sim=sim: run_velocity(
                             v, weights=w, mpc=mpc, body=body, simulation=sim),
                         progress, f"fig2: {key.replace('_', ' ')}", len(velocities_mps))
        curves: Dict[str, list] = {"recovered": [], "peak_ankle_Nm": [], "peak_hip_Nm": []}
        for v in velocities_mps:
            r = run(float(v))
            a, h = _peaks(r, body)
            curves["recovered"].append(bool(r.recovered))
            curves["peak_ankle_Nm"].append(a)
            curves["peak_hip_Nm"].append(h)
        out[key] = curves
        ok = [v for v, rec in zip(velocities_mps, curves["recovered"]) if rec]
        bad = [v for v, rec in zip(velocities_mps, curves["recovered"]) if not rec]
        lo = max(ok) if ok else 0.0
        hi = min([v for v in bad if v > lo], default=lo + 0.5)
        def recovered(v: float, run=run) -> bool:
            return bool(run(v).recovered)
        limits[key] = bisect(recovered, lo, hi, tol)
    reach = body.toe_from_ankle_m
    return Fig2(np.asarray(velocities_mps), out["ankle_only"], out["ankle_hip"],
                limits["ankle_only"], limits["ankle_hip"],
                body.mass_kg * body.gravity_mps2 * reach)


# ---- Fig 3: step length vs velocity, fixed duration 0.3 s ---------------------------
@dataclass
class Fig3:
    """Length of the first step vs post-impact velocity, step duration fixed.

    Attributes:
        velocities_mps: the velocities of the curves.
        step_length_m: {label: first step lengths (0 when no step was taken)}.
        recovered: {label: recovered flags}.
        onset_mps: {label: the smallest velocity at which a step is taken}.
        step_duration_s: the fixed duration.
    """

    velocities_mps: np.ndarray
    step_length_m: Dict[str, list]
    recovered: Dict[str, list]
    onset_mps: Dict[str, float]
    step_duration_s: float


def first_step_length(r: ReducedResult) -> float:
    """Length of the first step taken in a run (m), 0 if none."""
    return abs(r.steps[0].length_m) if r.steps else 0.0


ONSET_LENGTH_M = 0.01
"""Fig 3's onset: the smallest velocity whose first step is at least this long (m)."""


def fig3(alphas: Sequence[Optional[float]] = (None, 10.0, 300.0, 1000.0), *,
         body: Optional[BodyParameters] = None,
         velocities_mps: Optional[np.ndarray] = None,
         step_duration_s: float = 0.3,
         progress: Optional[Callable[[str], None]] = None) -> Fig3:
    """Fig 3: closed-loop runs with steps of fixed duration, one curve per alpha3.

    Run as the paper's experiment: the optimiser alone sets the step length, and every
    step it plans is taken. The product's rule (a step must be >= 2 cm and lower the
    cost by 0.1 %) is switched off: step_threshold_m = step_cost_margin = 0. Lengths
    then grow continuously from zero, and the onset is the first velocity with a step
    of at least ONSET_LENGTH_M, about what shows on the paper's plot. `progress`, if
    given, is called with a line per run.
    """
    body = body or BodyParameters()
    if velocities_mps is None:
        velocities_mps = np.round(np.arange(0.05, 0.86, 0.2 if test_mode() else 0.05), 3)
    tol = 0.01 if test_mode() else 0.0025
    mpc = MpcParameters(optimize_durations=False, step_duration_s=step_duration_s,
                        step_threshold_m=0.0, step_cost_margin=0.0)
    lengths, recovered, onset = {}, {}, {}
    for a3 in alphas:
        w = CostWeights(alpha3=a3)
        sim = velocity_simulation(weights=w, mpc=mpc, body=body, duration_s=2.0)
        run = _reporting(lambda v, w=w, sim=sim: run_velocity(
                             v, weights=w, mpc=mpc, body=body, duration_s=2.0, simulation=sim),
                         progress, f"fig3: alpha3 = {label(a3)}", len(velocities_mps))
        ls, rs = [], []
        for v in velocities_mps:
            r = run(float(v))
            ls.append(first_step_length(r))
            rs.append(bool(r.recovered))
        lengths[label(a3)], recovered[label(a3)] = ls, rs
        def steps(v, run=run):
            return first_step_length(run(v)) >= ONSET_LENGTH_M
        first = next((i for i, l in enumerate(ls) if l >= ONSET_LENGTH_M), None)
        if first is None:
            onset[label(a3)] = math.inf
        elif first == 0:
            onset[label(a3)] = float(velocities_mps[0])
        else:
            def no_step(v: float, steps=steps) -> bool:
                return not steps(v)
            onset[label(a3)] = bisect(no_step, velocities_mps[first - 1],
                                      velocities_mps[first], tol)
    return Fig3(np.asarray(velocities_mps), lengths, recovered, onset, step_duration_s)


# ---- Fig 5: the Fig 4 push ------------------------------------------------------------
@dataclass
class Fig5:
    """The paper's Fig 4/5 recovery on the reduced model.

    Attributes:
        result: the ReducedResult (or a WholeBodyResult: the same fields, and the
            plan's references).
        step_durations_s: durations of the steps taken, in order.
        step_lengths_m: their lengths.
        grouping: for each step, whether it ended beside the other foot.
        final_trunk_angle_rad: theta at the end.
        cop_at_toes_fraction: share of the braking phase (from the push to rest) with
            the CoP within 1 cm of the front edge of the support.
        feet_grouped: whether the feet end side by side (within 1 cm).
    """

    result: ReducedResult
    step_durations_s: List[float]
    step_lengths_m: List[float]
    grouping: List[bool]
    final_trunk_angle_rad: float
    cop_at_toes_fraction: float
    feet_grouped: bool


def summarize_recovery(r: Any, sc: Scenario) -> Fig5:
    """The Fig 5 numbers of a run: steps, grouping, final trunk angle, CoP at the toes."""
    b = sc.body
    feet_end = r.feet[-1, [0, 4]]
    grouping = []
    for s in r.steps:
        k = min(int(np.searchsorted(r.times_s, s.touchdown_time_s)), len(r.times_s) - 1)
        other = r.feet[k, 4 * (1 - s.foot)]
        grouping.append(bool(abs(s.landing_m - other) < 0.01))
    t0 = sc.push.start_time_s + sc.push.duration_s
    t1 = r.rest_time_s if r.rest_time_s is not None else r.times_s[-1]
    window = (r.times_s >= t0) & (r.times_s <= t1)
    fraction = float("nan")
    if window.any():
        on = r.feet[:, [3, 7]] > 0.5
        front = np.where(on, r.feet[:, [0, 4]], -np.inf).max(axis=1) + b.toe_from_ankle_m
        fraction = float(np.mean(front[window] - r.cop[window] < 0.01))
    return Fig5(r, [s.duration_s for s in r.steps], [s.length_m for s in r.steps],
                grouping, float(r.trunk[-1, 0]), fraction,
                bool(abs(feet_end[0] - feet_end[1]) < 0.01))


def fig5(scenario: Optional[Scenario] = None) -> Fig5:
    """Fig 5: 1.5 m g forward for 0.05 s at the CoM, Table I weights."""
    sc = scenario or Scenario()
    return summarize_recovery(simulate_reduced(sc), sc)


# ---- plots ----------------------------------------------------------------------------
def _figure(figsize):
    """A bare matplotlib Figure: it draws with Agg whatever pyplot's backend, and
    leaves pyplot alone (a notebook keeps its inline backend). Jupyter shows it when it
    is a cell's value or passed to display()."""
    from matplotlib.figure import Figure
    return Figure(figsize=figsize)


def _save(fig, path: Optional[str]):
    """Lays the figure out, writes it to `path` (PNG, 120 dpi) if given, returns it."""
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=120)
    return fig


def _mark_steps(ax, steps) -> None:
    """A vertical line at each step's lift-off (solid) and touch-down (dashed), blue for
    the left foot and red for the right, each kind named once in the legend."""
    named = set()
    for s in steps:
        foot = "right" if s.foot else "left"
        for t, kind, ls in ((s.liftoff_time_s, "lift-off", "-"),
                            (s.touchdown_time_s, "touch-down", "--")):
            name = f"{foot} foot {kind}"
            ax.axvline(t, color="r" if s.foot else "b", lw=0.8, ls=ls,
                       label=None if name in named else name)
            named.add(name)


def plot_fig1(f: Fig1, path: Optional[str] = None):
    """Fig 1's curves; written to `path` (PNG) if given. Returns the Figure."""
    fig = _figure((6, 4))
    ax = fig.subplots()
    for k, c in f.costs.items():
        ax.plot(f.durations_s, c, label=f"alpha3 = {k}" + (
            f" (min at {f.argmin_s[k]:.3f} s)"))
    ax.set_xlabel("fixed step duration (s)")
    ax.set_ylabel("optimal cost (21)")
    ax.set_title(f"Fig 1: post-impact CoM velocity {f.velocity_mps} m/s")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_fig2(f: Fig2, path: Optional[str] = None):
    """Fig 2's curves; written to `path` (PNG) if given. Returns the Figure."""
    fig = _figure((6, 4))
    ax = fig.subplots()
    v = f.velocities_mps
    for key, style, name in (("ankle_only", "--", "ankle only"),
                             ("ankle_hip", "-", "ankle + hip")):
        c = getattr(f, key)
        rec = np.array(c["recovered"])
        ax.plot(v[rec], np.array(c["peak_ankle_Nm"])[rec], "b" + style,
                label=f"peak ankle torque, {name}")
        if key == "ankle_hip":
            ax.plot(v[rec], np.array(c["peak_hip_Nm"])[rec], "r" + style,
                    label="peak hip torque, ankle + hip")
    ax.axvline(f.ankle_only_limit_mps, color="b", ls=":", label=(
        f"ankle-only limit {f.ankle_only_limit_mps:.3f} m/s (paper 0.37)"))
    ax.axvline(f.ankle_hip_limit_mps, color="r", ls=":", label=(
        f"ankle+hip limit {f.ankle_hip_limit_mps:.3f} m/s (paper 0.55)"))
    ax.set_xlabel("post-impact CoM velocity (m/s)")
    ax.set_ylabel("peak torque (N m)")
    ax.set_title("Fig 2: ankle and hip strategies, no stepping")
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_fig3(f: Fig3, path: Optional[str] = None):
    """Fig 3's curves; written to `path` (PNG) if given. Returns the Figure."""
    fig = _figure((6, 4))
    ax = fig.subplots()
    for k, ls in f.step_length_m.items():
        ax.plot(f.velocities_mps, ls, "o-", ms=3,
                label=f"alpha3 = {k} (onset {f.onset_mps[k]:.3f} m/s)")
    ax.set_xlabel("post-impact CoM velocity (m/s)")
    ax.set_ylabel("first step length (m)")
    ax.set_title(f"Fig 3: step duration fixed to {f.step_duration_s} s")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_fig5(f: Fig5, body: Optional[BodyParameters] = None, path: Optional[str] = None,
              title: str = "Fig 5: 1.5 m g for 0.05 s forward at the CoM",
              planner_body: Optional[BodyParameters] = None):
    """The Fig 5 panels of one run: CoM, CoP and support; CoM velocity; trunk angular
    acceleration and angle, with `body`'s theta_max dotted (and the planner's own,
    dashed, when `planner_body` says it planned with another). A whole-body run (a
    result with the plan's references) also shows the plan dashed, and its trunk
    acceleration is the finite difference of the measured trunk rate (the plant does
    not output it). Written to `path` (PNG) if given; returns the Figure."""
    body = body or BodyParameters()
    r: Any = f.result  # a ReducedResult, or a WholeBodyResult with the plan's references
    t = r.times_s
    plan = getattr(r, "cop_plan", None) is not None
    fig = _figure((10, 6))
    axs = fig.subplots(2, 2, sharex=True)
    ax = axs[0, 0]
    ax.plot(t, r.com[:, 0], "k", label="CoM")
    ax.plot(t, r.cop, "b", label="CoP")
    if plan:
        ax.plot(t, r.com_plan[:, 0], "k--", lw=0.8, label="CoM, plan")
        ax.plot(t, r.cop_plan, "b--", lw=0.8, label="CoP, plan")
    on = r.feet[:, [3, 7]] > 0.5
    xs = r.feet[:, [0, 4]]
    lo = np.where(on, xs, np.inf).min(axis=1) + body.heel_from_ankle_m
    hi = np.where(on, xs, -np.inf).max(axis=1) + body.toe_from_ankle_m
    ax.fill_between(t, lo, hi, color="0.85", label="support polygon")
    _mark_steps(ax, r.steps)
    ax.set_ylabel("x (m)")
    ax.legend(fontsize=7)
    axs[1, 0].plot(t, r.com[:, 1], "k")
    if plan:
        axs[1, 0].plot(t, r.com_plan[:, 1], "k--", lw=0.8)
    axs[1, 0].set_ylabel("CoM velocity (m/s)")
    if plan:
        axs[0, 1].plot(t, np.gradient(r.trunk[:, 1], t), "k", label="measured (finite diff.)")
        axs[0, 1].plot(t, r.trunk_plan[:, 2], "k--", lw=0.8, label="plan")
        axs[0, 1].legend(fontsize=8)
    else:
        axs[0, 1].plot(t, r.trunk[:, 2], "k")
    axs[0, 1].set_ylabel("trunk acceleration (rad/s^2)")
    axs[1, 1].plot(t, r.trunk[:, 0], "k")
    if plan:
        axs[1, 1].plot(t, r.trunk_plan[:, 0], "k--", lw=0.8)
    axs[1, 1].axhline(body.theta_max_rad, color="0.5", ls=":", label="theta_max")
    if planner_body is not None and planner_body.theta_max_rad != body.theta_max_rad:
        axs[1, 1].axhline(planner_body.theta_max_rad, color="0.5", ls="--",
                          label="the planner's theta_max")
    axs[1, 1].legend(fontsize=8)
    axs[1, 1].set_ylabel("trunk angle (rad)")
    for a in axs[1]:
        a.set_xlabel("time (s)")
    fig.suptitle(f"{title}; {r.verdict}")
    return _save(fig, path)


# ---- all of them ----------------------------------------------------------------------
def headline(f1: Fig1, f2: Fig2, f3: Fig3, f5: Fig5) -> dict:
    """The figures.json content: our numbers, with the paper's under "paper"."""
    return {
        "fig1": {"alpha3": 300, "optimal_step_duration_s": f1.argmin_s.get("300"),
                 "argmin_s": f1.argmin_s, "velocity_mps": f1.velocity_mps},
        "fig2": {"ankle_only_limit_mps": f2.ankle_only_limit_mps,
                 "ankle_hip_limit_mps": f2.ankle_hip_limit_mps,
                 "ankle_torque_limit_Nm": f2.ankle_torque_limit_Nm},
        "fig3": {"onset_mps": {k: (None if math.isinf(v) else v)
                               for k, v in f3.onset_mps.items()},
                 "step_duration_s": f3.step_duration_s},
        "fig5": {"recovered": bool(f5.result.recovered),
                 "step_durations_s": f5.step_durations_s,
                 "step_lengths_m": f5.step_lengths_m,
                 "grouping_step": f5.grouping,
                 "final_trunk_angle_rad": f5.final_trunk_angle_rad,
                 "cop_at_toes_fraction": f5.cop_at_toes_fraction,
                 "feet_grouped": f5.feet_grouped,
                 "verdict": f5.result.verdict},
        "paper": PAPER,
    }


def write_figures(out_dir: str, *, progress: Callable[[str], None] = print) -> dict:
    """Regenerates Figs 1, 2, 3, 5 into `out_dir` (PNG) with `figures.json`, calling
    progress() with a line per figure and per run (or curve) within it."""
    os.makedirs(out_dir, exist_ok=True)
    progress("fig1: cost vs step duration ...")
    f1 = fig1(progress=progress)
    plot_fig1(f1, os.path.join(out_dir, "fig1_cost_vs_duration.png"))
    progress("fig2: ankle and hip strategies (closed loop, bisection) ...")
    f2 = fig2(progress=progress)
    plot_fig2(f2, os.path.join(out_dir, "fig2_ankle_hip.png"))
    progress("fig3: step length vs velocity ...")
    f3 = fig3(progress=progress)
    plot_fig3(f3, os.path.join(out_dir, "fig3_step_length.png"))
    progress("fig5: the Fig 4 push ...")
    f5 = fig5()
    plot_fig5(f5, path=os.path.join(out_dir, "fig5_recovery.png"))
    data = headline(f1, f2, f3, f5)
    with open(os.path.join(out_dir, "figures.json"), "w") as f:
        json.dump(data, f, indent=2)
    progress(f"wrote {out_dir}/figures.json")
    return data
