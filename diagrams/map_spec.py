"""Recovery maps: what to run, as a dataclass loadable from YAML (see recovery_map.py).

A map spec names the axes of a grid of push-recovery runs; a file holds any subset of
the fields below (missing ones keep their defaults) and is checked key by key like a
scenario file. Example (the forward and backward limits of the reduced model, bisected
to 0.02 m/s):

    name: reduced_limits
    models: [reduced]
    directions_deg: [0.0, 180.0]
    bisection: {low_mps: 0.2, high_mps: 1.4, tolerance_mps: 0.02}

Magnitudes are Delta-v = impulse / mass (m/s): a push of F = k m g for d seconds gives
Delta-v = k g d.
"""


import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import List, Optional

import yaml

from balance_mpc.diagrams.scenario import MODELS, _type_problem, load_typed, validate
from balance_mpc.models.errors import (ParameterError, ScenarioError, finite_number,
                                       require)
from balance_mpc.models.parameters import CostWeights

PLANAR_DIRECTIONS_DEG = (0.0, 180.0)
"""The push directions the planar models have (deg): 0 forward (+x), 180 backward."""
STRATEGIES = ("step", "ankle_hip", "ankle")
"""What the planner may do: step (its default), the ankle and hip strategies without
stepping, or the ankle alone (no step, the trunk held upright)."""
ONSET_STANDING = "standing"
ONSET_STEP_PREFIX = "step:"
"""Onsets: "standing" (a push on the body standing still) or "step:F", F in [0, 1]: the
map's push arrives as a second push, at the fraction F of the first recovery step that
`first_push` (alone, from standing) makes the body take, from its lift-off (0) to its
touch-down (1)."""


def onset_step_fraction(onset: str) -> Optional[float]:
    """F of an onset "step:F", None for "standing".

    Raises:
        ParameterError: naming `onsets` if `onset` is neither.
    """
    if onset == ONSET_STANDING:
        return None
    fraction = None
    if isinstance(onset, str) and onset.startswith(ONSET_STEP_PREFIX):
        try:
            fraction = float(onset[len(ONSET_STEP_PREFIX):])
        except ValueError:
            fraction = None
    require(fraction is not None and 0.0 <= fraction <= 1.0, "onsets", onset,
            '"standing" or "step:F" with F a number in [0, 1] (a second push at the '
            "fraction F of the first push's first step)")
    return fraction


@dataclass
class FirstPushSpec:
    """The push that makes the body step before a "step:F" onset's push arrives.

    Attributes:
        delta_v_mps: its Delta-v (m/s), > 0.
        direction_deg: its direction (deg), 0 or 180; None for the map push's.
        duration_s: how long it acts (s), > 0; it starts at the spec's push_start_s.
    """

    delta_v_mps: float = 0.5
    direction_deg: Optional[float] = None
    duration_s: float = 0.05

    def __post_init__(self):
        require(finite_number(self.delta_v_mps) and self.delta_v_mps > 0,
                "FirstPushSpec.delta_v_mps", self.delta_v_mps, "a finite number > 0 (m/s)")
        require(self.direction_deg is None or (
            finite_number(self.direction_deg)
            and float(self.direction_deg) % 360.0 in PLANAR_DIRECTIONS_DEG),
            "FirstPushSpec.direction_deg", self.direction_deg,
            f"one of {PLANAR_DIRECTIONS_DEG} (deg), or None for the map push's")
        require(finite_number(self.duration_s) and self.duration_s > 0,
                "FirstPushSpec.duration_s", self.duration_s, "a finite number > 0 (s)")


@dataclass
class BisectionSpec:
    """A bisection of the push magnitude per direction (and every other axis).

    Attributes:
        low_mps: the first magnitude tried (m/s of Delta-v), >= 0.
        high_mps: the second, > low_mps.
        tolerance_mps: bisect until the bracket is at most this wide (m/s), > 0.
    """

    low_mps: float = 0.2
    high_mps: float = 1.4
    tolerance_mps: float = 0.02

    def __post_init__(self):
        require(finite_number(self.low_mps) and self.low_mps >= 0, "BisectionSpec.low_mps",
                self.low_mps, "a finite number >= 0 (m/s)")
        require(finite_number(self.high_mps) and self.high_mps > self.low_mps,
                "BisectionSpec.high_mps", self.high_mps, f"a finite number > low_mps "
                f"({self.low_mps})")
        require(finite_number(self.tolerance_mps) and self.tolerance_mps > 0,
                "BisectionSpec.tolerance_mps", self.tolerance_mps,
                "a finite number > 0 (m/s)")


@dataclass
class PerturbationSpec:
    """The seeded perturbation axis: `count` perturbed runs beside each nominal run.

    Perturbation k (0 <= k < count) draws from numpy's Generator seeded with
    [seed, k], the same draws at every magnitude (common random numbers, so that a
    threshold compares like with like). Each draw is uniform in [-x, x] for the
    half-range x below.

    Attributes:
        seed: the map's seed, >= 0.
        count: perturbed runs per nominal run, >= 0.
        near_threshold_mps: None runs the perturbed runs beside every nominal run;
            a number d >= 0 runs the nominal map first, then the perturbed runs only at
            the magnitudes run within d of each group's nominal threshold (m/s).
        push_scale_fraction: the push force scaled by 1 + U(-x, x), 0 <= x < 1.
        push_start_s: the push's start moved by U(-x, x) (s), 0 <= x <= 0.1.
        push_height_m: the push's application point moved up by U(-x, x) from the
            CoM height (m), 0 <= x <= 0.3 (the whole body; the reduced model has no
            application point).
        initial_com_velocity_mps: an initial CoM velocity U(-x, x) (m/s), x >= 0.
        mass_fraction: the whole body's masses scaled by 1 + U(-x, x), x <= 0.1
            (PlantPerturbation; the controller keeps the nominal model).
        trunk_com_fraction: the trunk's CoM offset scaled by 1 + U(-x, x), x <= 0.1.
        sensing_delay_ticks: a sensing delay of 0..x control periods, drawn
            uniformly, x in {0, 1, 2}.
        ground_friction_fraction: the ground's friction 1.0 scaled by 1 + U(-x, x),
            x < 1.
    """

    seed: int = 0
    count: int = 0
    near_threshold_mps: Optional[float] = None
    push_scale_fraction: float = 0.05
    push_start_s: float = 0.02
    push_height_m: float = 0.05
    initial_com_velocity_mps: float = 0.02
    mass_fraction: float = 0.1
    trunk_com_fraction: float = 0.1
    sensing_delay_ticks: int = 2
    ground_friction_fraction: float = 0.3

    def __post_init__(self):
        require(isinstance(self.seed, int) and self.seed >= 0, "PerturbationSpec.seed",
                self.seed, "an integer >= 0")
        require(isinstance(self.count, int) and self.count >= 0, "PerturbationSpec.count",
                self.count, "an integer >= 0")
        require(self.near_threshold_mps is None or (
            finite_number(self.near_threshold_mps) and self.near_threshold_mps >= 0),
            "PerturbationSpec.near_threshold_mps", self.near_threshold_mps,
            "None, or a finite number >= 0 (m/s)")
        require(self.sensing_delay_ticks in (0, 1, 2) and not isinstance(
            self.sensing_delay_ticks, bool), "PerturbationSpec.sensing_delay_ticks",
            self.sensing_delay_ticks, "0, 1 or 2")
        for name, high in (("push_scale_fraction", 0.999), ("push_start_s", 0.1),
                           ("push_height_m", 0.3), ("initial_com_velocity_mps", math.inf),
                           ("mass_fraction", 0.1), ("trunk_com_fraction", 0.1),
                           ("ground_friction_fraction", 0.9)):
            x = getattr(self, name)
            require(finite_number(x) and 0 <= x <= high, f"PerturbationSpec.{name}", x,
                    f"a finite number in [0, {high:g}]")


@dataclass
class Criteria:
    """The human-like criteria of a recovery, and their thresholds (SI units).

    Attributes:
        step_length_m: a step longer than this must lift its sole (m).
        lift_min_m: ... by at least this (m).
        moved_min_m: an unloaded foot that moves this far horizontally is a step (m).
        loaded_fraction: a foot carrying more than this fraction of m g is loaded.
        slip_max_m: a loaded foot moves less than this in all (m).
        grouped_max_m: at rest the feet are at most this far apart (m).
        rest_within_s: at rest within this long after the last push ends (s).
        still_speed_mps: at rest no foot moves faster than this (m/s).
        trunk_forward_margin_rad: the trunk may pass its forward bound by this (rad).
        trunk_backward_margin_rad: ... and its backward bound by this (rad).
        com_tracking_max_m: RMS of the CoM x against the plan below this (m).
        trunk_tracking_max_rad: RMS of the trunk pitch against the plan below this.
        cop_tracking_max_m: RMS of the CoP against the plan below this (m); None
            reports it without judging it.
        cop_outside_max_m: the measured CoP leaves the loaded soles by less than this.
    """

    step_length_m: float = 0.05
    lift_min_m: float = 0.02
    moved_min_m: float = 0.01
    loaded_fraction: float = 0.05
    slip_max_m: float = 0.01
    grouped_max_m: float = 0.02
    rest_within_s: float = 3.0
    still_speed_mps: float = 0.01
    trunk_forward_margin_rad: float = 0.1
    trunk_backward_margin_rad: float = 0.05
    com_tracking_max_m: float = 0.01
    trunk_tracking_max_rad: float = 0.05
    cop_tracking_max_m: Optional[float] = None
    cop_outside_max_m: float = 0.01

    def __post_init__(self):
        for f in dataclasses.fields(self):
            x = getattr(self, f.name)
            if x is None and f.name == "cop_tracking_max_m":
                continue
            require(finite_number(x) and x >= 0, f"Criteria.{f.name}", x,
                    "a finite number >= 0")
        require(self.loaded_fraction < 1, "Criteria.loaded_fraction",
                self.loaded_fraction, "< 1")


@dataclass
class MapSpec:
    """A recovery map: every combination of the axes, each a push-recovery run.

    Attributes:
        name: a label for outputs.
        models: "reduced" and/or "whole_body".
        directions_deg: push directions (deg) in the ground plane; 0 forward, 180
            backward (the only two the planar models have).
        magnitudes_mps: a grid of Delta-v (m/s), each >= 0; empty for a bisection.
        bisection: a bisection of the magnitude per combination of the other axes
            (instead of the grid); None with an empty grid means BisectionSpec().
        strategies: what the planner may do, each one of STRATEGIES.
        push_durations_s: how long each push acts (s), each > 0.
        push_start_s: when the push starts (s), >= 0.
        onsets: when the push arrives: "standing", or "step:F" (during the first
            step after `first_push`; see ONSET_STEP_PREFIX).
        first_push: the push before a "step:F" onset's.
        weights: the planner weights to map, one entry per setting.
        perturbation: the seeded perturbation axis.
        criteria: the criteria of a recovery.
    """

    name: str = "map"
    models: List[str] = field(default_factory=lambda: ["reduced"])
    directions_deg: List[float] = field(default_factory=lambda: [0.0, 180.0])
    magnitudes_mps: List[float] = field(default_factory=list)
    bisection: Optional[BisectionSpec] = None
    strategies: List[str] = field(default_factory=lambda: ["step"])
    push_durations_s: List[float] = field(default_factory=lambda: [0.05])
    push_start_s: float = 0.1
    onsets: List[str] = field(default_factory=lambda: ["standing"])
    first_push: FirstPushSpec = field(default_factory=FirstPushSpec)
    weights: List[CostWeights] = field(default_factory=lambda: [CostWeights()])
    perturbation: PerturbationSpec = field(default_factory=PerturbationSpec)
    criteria: Criteria = field(default_factory=Criteria)

    def __post_init__(self):
        require(isinstance(self.name, str) and self.name, "name", self.name,
                "a non-empty string")
        require(self.models and all(m in MODELS for m in self.models), "models",
                self.models, f"a non-empty list of {MODELS}")
        require(self.directions_deg and all(
            finite_number(d) and float(d) % 360.0 in PLANAR_DIRECTIONS_DEG
            for d in self.directions_deg), "directions_deg", self.directions_deg,
            f"a non-empty list of {PLANAR_DIRECTIONS_DEG} (deg): the planar models are "
            "pushed forward or backward")
        require(all(finite_number(v) and v >= 0 for v in self.magnitudes_mps),
                "magnitudes_mps", self.magnitudes_mps, "a list of numbers >= 0 (m/s)")
        require(not (self.magnitudes_mps and self.bisection is not None),
                "magnitudes_mps", self.magnitudes_mps,
                "empty when a bisection is given (a grid or a bisection, not both)")
        require(self.strategies and all(s in STRATEGIES for s in self.strategies),
                "strategies", self.strategies, f"a non-empty list of {STRATEGIES}")
        require(self.push_durations_s and all(
            finite_number(d) and d > 0 for d in self.push_durations_s),
            "push_durations_s", self.push_durations_s,
            "a non-empty list of numbers > 0 (s)")
        require(finite_number(self.push_start_s) and self.push_start_s >= 0,
                "push_start_s", self.push_start_s, "a finite number >= 0 (s)")
        require(bool(self.onsets), "onsets", self.onsets,
                'a non-empty list of "standing" and "step:F" entries')
        for onset in self.onsets:
            onset_step_fraction(onset)
        require(bool(self.weights), "weights", self.weights,
                "a non-empty list of CostWeights mappings")
        for k, w in enumerate(self.weights):
            require(isinstance(w, CostWeights), f"weights[{k}]", w,
                    "a mapping of CostWeights fields")
            try:
                validate(w)
            except ParameterError as e:
                raise ParameterError(f"weights[{k}].{e}") from None


def default_map_spec_path() -> str:
    """The path of the spec `balance-mpc map` runs without --spec (maps/default.yaml)."""
    return os.path.join(os.path.dirname(__file__), "maps", "default.yaml")


def bisection_of(spec: MapSpec) -> Optional[BisectionSpec]:
    """The spec's bisection, or None for a grid map."""
    if spec.magnitudes_mps:
        return None
    return spec.bisection if spec.bisection is not None else BisectionSpec()


def load_map_spec(path: Optional[str] = None, *, data: Optional[str] = None) -> MapSpec:
    """Reads a MapSpec from a YAML file (or from YAML text in `data`).

    Raises:
        ScenarioError: naming the file and the key that is unknown, of the wrong type,
            or out of range, and what is allowed.
    """
    where = path if path is not None else "<map spec text>"
    if path is not None:
        if not os.path.isfile(path):
            raise ScenarioError(f"{path}: no such map spec file")
        with open(path, encoding="utf-8") as f:
            data = f.read()
    try:
        parsed = yaml.safe_load(data or "{}") or {}
    except yaml.YAMLError as e:
        raise ScenarioError(f"{where}: not valid YAML: {e}") from e
    if not isinstance(parsed, dict):
        raise ScenarioError(f"{where}: a map spec must be a mapping of keys, "
                            f"got {parsed!r}")
    problem = _type_problem(MapSpec, parsed, "")
    if not problem and isinstance(parsed.get("weights"), list):
        for k, w in enumerate(parsed["weights"]):
            problem = (_type_problem(CostWeights, w, f"weights[{k}].")
                       if isinstance(w, dict) else
                       f"'weights[{k}]' must be a mapping of CostWeights fields, got {w!r}")
            if problem:
                break
    if problem:
        raise ScenarioError(f"{where}: {problem}")
    return load_typed(MapSpec, data, where, "BisectionSpec, FirstPushSpec, "
                      "PerturbationSpec, Criteria and CostWeights")


def dump_map_spec(spec: MapSpec) -> str:
    """The spec as YAML text that load_map_spec reads back to an equal spec."""
    return yaml.safe_dump(dataclasses.asdict(spec), sort_keys=False)
