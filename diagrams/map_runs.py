"""A recovery map's runs as plain data, and the worker that runs one of them.

`expand_grid(spec)` and `bisection_round(...)` turn a `MapSpec` into `MapRun`s (floats,
ints and strings only: Diagrams do not pickle, so workers get these and build their
own); `run_one(run)` builds the run's Scenario, simulates it and returns its row.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from balance_mpc.diagrams.map_outcome import run_outcome
from balance_mpc.diagrams.map_spec import (ONSET_STANDING, Criteria, MapSpec,
                                           PerturbationSpec, bisection_of,
                                           onset_step_fraction)
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.models.errors import require
from balance_mpc.models.parameters import (BodyParameters, CostWeights,
                                           PlantPerturbation, PushParameters)

MAGNITUDE_DIGITS = 6
"""Magnitudes (m/s) are rounded to this many decimals, so that bisection midpoints are
the same numbers on every machine and in every file."""


@dataclass(frozen=True)
class MapRun:
    """One run of a map, as plain data.

    Attributes:
        index: its place in the map's rows.
        model: "reduced" or "whole_body".
        strategy: one of map_spec.STRATEGIES.
        weights_index: which of the spec's weights.
        weights: the CostWeights fields as a tuple (alpha1, ..., alpha6; alpha3 may be
            None).
        direction_deg: push direction (deg), 0 forward, 180 backward.
        onset: when the push arrives ("standing" or "step:F", map_spec).
        push_duration_s: how long the push acts (s).
        delta_v_mps: the nominal Delta-v of the push, impulse / mass (m/s).
        seed: -1 for the nominal run, else the perturbation's number k.
        push_scale: the push force's factor (1 nominal).
        push_start_s: when the push starts (s): the first push's for a "step:F"
            onset, whose map push starts at onset_time_s(run).
        push_height_offset_m: the application point's height above the CoM (m).
        initial_com_velocity_mps: the CoM velocity at t = 0 (m/s).
        plant: the PlantPerturbation fields as (name, value) pairs (whole body; the
            nominal ones on the reduced model).
        criteria: the Criteria fields as (name, value) pairs.
        first_push: (Delta-v m/s, direction deg, duration s) of the push before a
            "step:F" onset's.
        nominal_push_start_s: the spec's push start (s), without the perturbation.
    """

    index: int
    model: str
    strategy: str
    weights_index: int
    weights: Tuple
    direction_deg: float
    onset: str
    push_duration_s: float
    delta_v_mps: float
    seed: int
    push_scale: float
    push_start_s: float
    push_height_offset_m: float
    initial_com_velocity_mps: float
    plant: Tuple
    criteria: Tuple
    first_push: Tuple = (0.5, 0.0, 0.05)
    nominal_push_start_s: float = 0.1


GROUP_FIELDS = ("model", "strategy", "weights_index", "direction_deg", "onset",
                "push_duration_s")
"""The axes a threshold is taken along: all but the magnitude and the seed."""


NOMINAL = {"push_scale": 1.0, "push_start_offset_s": 0.0, "push_height_offset_m": 0.0,
           "initial_com_velocity_mps": 0.0, "mass_fraction": 0.0,
           "trunk_com_fraction": 0.0, "sensing_delay_ticks": 0, "ground_friction": 1.0}
"""The draws of a nominal run."""


def perturbation(p: PerturbationSpec, k: int) -> Dict[str, float]:
    """Perturbation k of `p`: draws from numpy's Generator seeded with [p.seed, k] (the
    whole-body ones are drawn for every model and used on the whole body only)."""
    rng = np.random.default_rng([p.seed, k])
    u = rng.uniform(-1.0, 1.0, size=7)
    return {"push_scale": 1.0 + p.push_scale_fraction * float(u[0]),
            "push_start_offset_s": p.push_start_s * float(u[1]),
            "push_height_offset_m": p.push_height_m * float(u[2]),
            "initial_com_velocity_mps": p.initial_com_velocity_mps * float(u[3]),
            "mass_fraction": p.mass_fraction * float(u[4]),
            "trunk_com_fraction": p.trunk_com_fraction * float(u[5]),
            "sensing_delay_ticks": int(rng.integers(0, p.sensing_delay_ticks + 1)),
            "ground_friction": 1.0 + p.ground_friction_fraction * float(u[6])}


def _seeds(p: PerturbationSpec) -> List[Tuple[int, Dict[str, float]]]:
    return [(-1, NOMINAL)] + [(k, perturbation(p, k)) for k in range(p.count)]


def groups(spec: MapSpec) -> List[Tuple]:
    """Every combination of the axes but magnitude and seed, in the map's order."""
    return list(itertools.product(
        spec.models, spec.strategies, range(len(spec.weights)),
        [float(d) for d in spec.directions_deg], spec.onsets,
        [float(d) for d in spec.push_durations_s]))


def make_runs(spec: MapSpec, points: Sequence[Tuple[Tuple, float]],
              first_index: int = 0, seeds: str = "all") -> List[MapRun]:
    """The runs of (group, magnitude) points, indexed from `first_index` in the order
    given, each with every seed ("all"), the nominal run only ("nominal") or the
    perturbed runs only ("perturbed")."""
    crit = tuple(dataclasses.astuple(spec.criteria))
    crit = tuple(zip([f.name for f in dataclasses.fields(Criteria)], crit))
    runs: List[MapRun] = []
    for (model, strategy, w, direction, onset, duration), dv in points:
        weights = dataclasses.astuple(spec.weights[w])
        fp = spec.first_push
        first = (float(fp.delta_v_mps), float(direction if fp.direction_deg is None
                                              else fp.direction_deg), float(fp.duration_s))
        for seed, d in _seeds(spec.perturbation):
            if (seeds == "nominal" and seed >= 0) or (seeds == "perturbed" and seed < 0):
                continue
            plant = tuple((k, d[k] if model == "whole_body" else NOMINAL[k]) for k in (
                "mass_fraction", "trunk_com_fraction", "sensing_delay_ticks",
                "ground_friction"))
            runs.append(MapRun(
                index=first_index + len(runs), model=model, strategy=strategy,
                weights_index=w, weights=weights, direction_deg=direction, onset=onset,
                push_duration_s=duration, delta_v_mps=round(float(dv), MAGNITUDE_DIGITS),
                seed=seed, push_scale=d["push_scale"],
                push_start_s=spec.push_start_s + d["push_start_offset_s"],
                push_height_offset_m=d["push_height_offset_m"],
                initial_com_velocity_mps=d["initial_com_velocity_mps"], plant=plant,
                criteria=crit, first_push=first, nominal_push_start_s=spec.push_start_s))
    return runs


def expand_grid(spec: MapSpec, seeds: str = "all") -> List[MapRun]:
    """All runs of a grid map: every group at every magnitude, with `seeds` (see
    make_runs)."""
    return make_runs(spec, [(g, m) for g in groups(spec) for m in spec.magnitudes_mps],
                     seeds=seeds)


def near_threshold_points(spec: MapSpec, rows: Sequence[Dict[str, Any]]
                          ) -> List[Tuple[Tuple, float]]:
    """The (group, magnitude) points at which a map concentrating its perturbations
    near the threshold runs them: per group (in the map's order), the magnitudes of
    `rows` (the nominal runs) within spec.perturbation.near_threshold_mps of the
    group's nominal threshold, ascending; around the lowest magnitude when even that
    is not recovered."""
    window = spec.perturbation.near_threshold_mps
    assert window is not None, "called for a spec that concentrates near the threshold"
    ok = _recovered_by_magnitude(rows)
    points = []
    for g in groups(spec):
        if g not in ok:
            continue
        magnitudes = sorted(ok[g])
        threshold = magnitudes[0]
        for m in magnitudes:
            if not ok[g][m]:
                break
            threshold = m
        points += [(g, m) for m in magnitudes if abs(m - threshold) <= window + 1e-9]
    return points


def direction_W(direction_deg: float) -> List[float]:
    """The unit push direction in the ground plane for an angle (deg) from +x."""
    a = math.radians(direction_deg)
    return [round(math.cos(a), 12) + 0.0, round(math.sin(a), 12) + 0.0, 0.0]


def _push(delta_v_mps: float, direction_deg: float, duration_s: float, start_s: float,
          height_offset_m: float) -> PushParameters:
    body = BodyParameters()
    height = None if height_offset_m == 0.0 else body.com_height_m + height_offset_m
    return PushParameters(
        magnitude_body_weights=delta_v_mps / (body.gravity_mps2 * duration_s),
        duration_s=duration_s, start_time_s=start_s,
        direction_W=direction_W(direction_deg), height_m=height)


@functools.lru_cache(maxsize=64)
def _first_step(reference: MapRun):
    """The first step of a standing run (cached: every run of an onset shares it)."""
    steps = simulate(scenario_for_run(reference)).steps
    return steps[0] if steps else None


def onset_time_s(run: MapRun) -> float:
    """When the map push of a "step:F" run starts (s): at the fraction F of the first
    step the body takes after the first push alone (nominal: unperturbed), from its
    lift-off to its touch-down; the push start for "standing".

    Raises:
        ParameterError: naming first_push if that push alone takes no step.
    """
    fraction = onset_step_fraction(run.onset)
    if fraction is None:
        return run.push_start_s
    reference = dataclasses.replace(
        run, index=-1, onset=ONSET_STANDING, delta_v_mps=run.first_push[0],
        direction_deg=run.first_push[1], push_duration_s=run.first_push[2], seed=-1,
        push_scale=1.0, push_start_s=run.nominal_push_start_s, push_height_offset_m=0.0,
        initial_com_velocity_mps=0.0, plant=tuple((k, NOMINAL[k]) for k, _ in run.plant))
    step = _first_step(reference)
    require(step is not None, "first_push.delta_v_mps", run.first_push[0],
            f"a push after which the {run.model} model ({run.strategy}) steps, for the "
            f"onset {run.onset!r}")
    return round(step.liftoff_time_s + fraction * step.duration_s, MAGNITUDE_DIGITS)


def scenario_for_run(run: MapRun) -> Scenario:
    """The Scenario of one run (the whole body's as WholeBodyScenario makes it). A
    "step:F" run has the first push as its `push` and the map's push as its one extra
    push, at onset_time_s(run)."""
    body = BodyParameters()
    dv = run.delta_v_mps * run.push_scale
    if onset_step_fraction(run.onset) is None:
        push = _push(dv, run.direction_deg, run.push_duration_s, run.push_start_s,
                     run.push_height_offset_m)
        extra = []
    else:
        first_dv, first_direction, first_duration = run.first_push
        push = _push(first_dv, first_direction, first_duration, run.push_start_s,
                     run.push_height_offset_m)
        extra = [_push(dv, run.direction_deg, run.push_duration_s, onset_time_s(run),
                       run.push_height_offset_m)]
    last_end = max(p.start_time_s + p.duration_s for p in [push] + extra)
    criteria = Criteria(**dict(run.criteria))
    fields: Dict[str, Any] = dict(
        name=f"map_run_{run.index}", push=push, extra_pushes=extra, body=body,
        weights=CostWeights(*run.weights),
        initial_com_velocity_mps=run.initial_com_velocity_mps,
        duration_s=last_end + criteria.rest_within_s)
    if run.model == "whole_body":
        from balance_mpc.diagrams.whole_body import WholeBodyScenario
        sc = WholeBodyScenario(plant_perturbation=PlantPerturbation(**dict(run.plant)),
                               **fields)
    else:
        sc = Scenario(model="reduced", **fields)
    if run.strategy != "step":
        sc = dataclasses.replace(sc, mpc=dataclasses.replace(
            sc.mpc, stepping=False, hip_strategy=run.strategy == "ankle_hip"))
    return sc


def run_inputs(run: MapRun) -> Dict[str, Any]:
    """The input fields of a run's row (what it ran, in SI units)."""
    body = BodyParameters()
    dv = run.delta_v_mps * run.push_scale
    w = dict(zip([f.name for f in dataclasses.fields(CostWeights)], run.weights))
    return {
        "index": run.index, "model": run.model, "strategy": run.strategy,
        "weights_index": run.weights_index, **w,
        "direction_deg": run.direction_deg, "onset": run.onset,
        "push_duration_s": run.push_duration_s, "delta_v_mps": run.delta_v_mps,
        "seed": run.seed, "push_scale": run.push_scale,
        "applied_delta_v_mps": dv, "impulse_Ns": dv * body.mass_kg,
        "force_body_weights": dv / (body.gravity_mps2 * run.push_duration_s),
        "impulse_mg_s": dv / body.gravity_mps2,
        "push_start_s": run.push_start_s,
        # The push before the map's, for a "step:F" onset (n/a when standing).
        **{f"first_push_{k}": None if run.onset == ONSET_STANDING else v for k, v in zip(
            ("delta_v_mps", "direction_deg", "duration_s"), run.first_push)},
        "push_height_offset_m": run.push_height_offset_m,
        "initial_com_velocity_mps": run.initial_com_velocity_mps,
        # The plant's perturbation: n/a on the reduced model.
        **{f"plant_{k}": v if run.model == "whole_body" else None for k, v in run.plant},
    }


def simulate(scenario: Scenario):
    """Runs a scenario on its model, as `balance-mpc push` does (without outputs)."""
    if scenario.model == "whole_body":
        from balance_mpc.diagrams.whole_body import PlannerBody, simulate_whole_body
        return simulate_whole_body(scenario, planner_body=PlannerBody(scenario.body))
    from balance_mpc.diagrams.reduced_model import simulate_reduced
    return simulate_reduced(scenario)


def run_one(run: MapRun) -> Dict[str, Any]:
    """Builds the run's Scenario, simulates it and returns its row (plain data: the
    inputs of `run_inputs`, then the outcome of `map_outcome.run_outcome`)."""
    scenario = scenario_for_run(run)
    result = simulate(scenario)
    row = run_inputs(run)
    row["map_push_start_s"] = scenario.pushes()[-1].start_time_s
    row.update(run_outcome(result, scenario, Criteria(**dict(run.criteria)),
                           scenario.last_push_end_s()))
    return row


@dataclass
class Bracket:
    """A group's bisection state: recovered at `low`, not at `high` (m/s); `pending`
    is the magnitude being run, None before the first round's outcomes."""

    low: float
    high: float
    pending: Optional[float] = None
    done: bool = False


def bisection_round(spec: MapSpec, brackets: Optional[Dict[Tuple, Bracket]],
                    rows: List[Dict[str, Any]]
                    ) -> Tuple[Dict[Tuple, Bracket], List[Tuple[Tuple, float]]]:
    """The next round of a bisection map: the (group, magnitude) points to run.

    Round one runs every group at low and high; each later round runs each open group
    at its bracket's midpoint. A magnitude counts as recovered when every run of it
    (every seed) is; a group closes when low fails, high recovers, or the bracket is
    within the tolerance. Sequential per group, so the points depend only on the
    outcomes, never on the order workers finish in.

    Args:
        spec: the map spec (with a bisection).
        brackets: the state returned by the previous round, or None for the first.
        rows: every row so far.

    Returns:
        (the new state, the points to run next; empty when every group is closed).
    """
    b = bisection_of(spec)
    assert b is not None, "called for a bisection map"
    if brackets is None:
        low = round(b.low_mps, MAGNITUDE_DIGITS)
        high = round(b.high_mps, MAGNITUDE_DIGITS)
        brackets = {g: Bracket(low, high) for g in groups(spec)}
        return brackets, [(g, m) for g in brackets for m in (low, high)]
    ok = _recovered_by_magnitude(rows)
    points = []
    for g, br in brackets.items():
        if br.done:
            continue
        if br.pending is None:
            if not ok[g][br.low] or ok[g][br.high]:
                br.done = True  # the smallest push falls, or the largest is recovered
                continue
        elif ok[g][br.pending]:
            br.low = br.pending
        else:
            br.high = br.pending
        if br.high - br.low <= b.tolerance_mps + 1e-9:
            br.done, br.pending = True, None
            continue
        br.pending = round(0.5 * (br.low + br.high), MAGNITUDE_DIGITS)
        points.append((g, br.pending))
    return brackets, points


def _recovered_by_magnitude(rows) -> Dict[Tuple, Dict[float, bool]]:
    out: Dict[Tuple, Dict[float, bool]] = {}
    for r in rows:
        g = tuple(r[k] for k in GROUP_FIELDS)
        d = out.setdefault(g, {})
        d[r["delta_v_mps"]] = d.get(r["delta_v_mps"], True) and bool(r["recovered"])
    return out
