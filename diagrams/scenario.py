"""Scenarios: what to simulate, as a dataclass loadable from YAML.

A scenario file holds any subset of the fields below; missing ones keep their defaults
(the paper's Fig 4 push; `model` is "reduced" for the Python API, while the command
line runs "whole_body" unless the file or --model says otherwise). Example:

    name: fig4_backward
    push: {magnitude_body_weights: 1.0, direction_W: [-1.0, 0.0, 0.0]}
    weights: {alpha3: 300.0}
    duration_s: 3.0
"""


import dataclasses
import math
import os
import re
import typing
from dataclasses import dataclass, field
from typing import List, Optional

import yaml
from pydrake.common.yaml import yaml_load_typed

from balance_mpc.models.errors import ParameterError, ScenarioError, finite_number, require
from balance_mpc.models.parameters import (BodyParameters, CostWeights, MpcParameters,
                                           PlantPerturbation, PushParameters)

MODELS = ("reduced", "whole_body")


@dataclass
class Scenario:
    """One push-recovery simulation.

    Attributes:
        name: a label for outputs.
        model: "reduced" (the paper's LIP + flywheel) or "whole_body" (the humanoid).
        push: the push (force, duration, start, direction).
        extra_pushes: more pushes, each acting as `push` does, the forces summed
            (e.g. a second push during a recovery step).
        initial_com_velocity_mps: a CoM velocity at t = 0 (m/s), the paper's
            "post-impact velocity" of Figs 2 and 3; 0 for a push scenario.
        body: body parameters.
        weights: cost weights.
        mpc: MPC options.
        duration_s: simulated time (s), > 0.
        rest_speed_mps: CoM speed below which the body counts as at rest (m/s).
        plant_perturbation: how the simulated whole body differs from the model its
            controller uses (whole body only: the defaults on the reduced model).
    """

    name: str = "fig4"
    model: str = "reduced"
    push: PushParameters = field(default_factory=PushParameters)
    extra_pushes: List[PushParameters] = field(default_factory=list)
    initial_com_velocity_mps: float = 0.0
    body: BodyParameters = field(default_factory=BodyParameters)
    weights: CostWeights = field(default_factory=CostWeights)
    mpc: MpcParameters = field(default_factory=MpcParameters)
    duration_s: float = 3.0
    rest_speed_mps: float = 0.05
    plant_perturbation: PlantPerturbation = field(default_factory=PlantPerturbation)

    def pushes(self) -> List[PushParameters]:
        """Every push: `push`, then `extra_pushes`."""
        return [self.push] + list(self.extra_pushes)

    def last_push_end_s(self) -> float:
        """When the last push ends (s)."""
        return max(p.start_time_s + p.duration_s for p in self.pushes())

    def __post_init__(self):
        require(self.model in MODELS, "Scenario.model", self.model, f"one of {MODELS}")
        require(isinstance(self.duration_s, (int, float)) and math.isfinite(self.duration_s)
                and self.duration_s > 0, "Scenario.duration_s", self.duration_s,
                "a finite number > 0")
        require(isinstance(self.initial_com_velocity_mps, (int, float))
                and math.isfinite(self.initial_com_velocity_mps),
                "Scenario.initial_com_velocity_mps", self.initial_com_velocity_mps,
                "a finite number")
        require(finite_number(self.rest_speed_mps) and self.rest_speed_mps > 0,
                "Scenario.rest_speed_mps", self.rest_speed_mps, "a finite number > 0")
        require(isinstance(self.extra_pushes, list) and all(
            isinstance(p, PushParameters) for p in self.extra_pushes),
            "Scenario.extra_pushes", self.extra_pushes, "a list of PushParameters")
        for k, p in enumerate(self.extra_pushes):
            try:
                validate(p)
            except ParameterError as e:
                raise ParameterError(f"extra_pushes[{k}].{e}") from None
        require(self.model == "whole_body" or self.plant_perturbation.is_nominal(),
                "Scenario.plant_perturbation", self.plant_perturbation,
                "the defaults on the reduced model (it has no plant to perturb)")


def validate(obj, path: str = "") -> None:
    """Re-runs the validation of a dataclass and of every dataclass inside it.

    (yaml_load_typed assigns fields on a default instance, so __post_init__ must be
    re-run to check what the file gave.)
    """
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            validate(v, f"{path}{f.name}.")
    try:
        obj.__post_init__()
    except ParameterError as e:
        raise ParameterError(f"{path}{e}" if path else str(e)) from None


def _type_problem(schema, data, path: str) -> Optional[str]:
    """The first key of `data` whose value does not fit `schema`, described."""
    if not isinstance(data, dict):
        return None
    hints = typing.get_type_hints(schema)
    for key, value in data.items():
        if key not in hints:
            return None  # unknown keys are reported by yaml_load_typed itself
        tp = hints[key]
        name = f"{path}{key}"
        origin = typing.get_origin(tp)
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if origin is typing.Union and len(args) == 1:
            if value is None:
                continue
            tp, origin = args[0], typing.get_origin(args[0])
        if dataclasses.is_dataclass(tp):
            if not isinstance(value, dict):
                return f"'{name}' must be a mapping of {getattr(tp, '__name__', tp)} fields, " \
                       f"got {value!r}"
            inner = _type_problem(tp, value, name + ".")
            if inner:
                return inner
        elif tp is float and (isinstance(value, bool) or not isinstance(value, (int, float))):
            return f"'{name}' must be a number, got {value!r}"
        elif tp is int and (isinstance(value, bool) or not isinstance(value, int)):
            return f"'{name}' must be an integer, got {value!r}"
        elif tp is bool and not isinstance(value, bool):
            return f"'{name}' must be true or false, got {value!r}"
        elif tp is str and not isinstance(value, str):
            return f"'{name}' must be a string, got {value!r}"
        elif origin in (list, typing.List) and not isinstance(value, list):
            return f"'{name}' must be a list, got {value!r}"
    return None


class _Yaml12FloatLoader(yaml.SafeLoader):
    """PyYAML's safe loader, with floats as YAML 1.2 writes them.

    YAML 1.1 (PyYAML) wants a dot and a signed exponent, so it reads `1e6`, `5e-2` and
    `1.0e0` as strings, where Drake's yaml_load_typed reads them as numbers; the key by
    key check must see what Drake will load.
    """


_Yaml12FloatLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$"),
    list("-+.0123456789"))


def _read_text(path: str) -> str:
    if not os.path.isfile(path):
        raise ScenarioError(f"{path}: no such scenario file")
    try:
        with open(path, encoding="utf-8") as f:
            return f.read()
    except UnicodeDecodeError as e:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {e.start} is "
                            f"{e.object[e.start:e.start + 1]!r})") from None
    except OSError as e:
        raise ScenarioError(f"{path}: cannot be read: {e.strerror}") from None


def _parse(data: Optional[str], where: str) -> dict:
    try:
        parsed = yaml.load(data or "{}", Loader=_Yaml12FloatLoader) or {}
    except yaml.YAMLError as e:
        raise ScenarioError(f"{where}: not valid YAML: {e}") from e
    if not isinstance(parsed, dict):
        raise ScenarioError(f"{where}: a scenario must be a mapping of keys, got {parsed!r}")
    return parsed


def read_scenario_keys(path: str) -> dict:
    """The top-level mapping of a scenario file, its values not checked.

    Raises:
        ScenarioError: naming the file, when it is missing, unreadable, not UTF-8, not
            YAML or not a mapping.
    """
    return _parse(_read_text(path), path)


def load_scenario(path: Optional[str] = None, *, data: Optional[str] = None) -> Scenario:
    """Reads a Scenario from a YAML file (or from YAML text in `data`).

    Raises:
        ScenarioError: naming the file and the key that is unknown, of the wrong type,
            or out of range, and what is allowed; or saying that the file is missing,
            unreadable, not UTF-8 or not YAML.
    """
    where = path if path is not None else "<scenario text>"
    if path is not None:
        data = _read_text(path)
    parsed = _parse(data, where)
    problem = _type_problem(Scenario, parsed, "")
    if problem:
        raise ScenarioError(f"{where}: {problem}")
    return load_typed(Scenario, data, where, "PushParameters, BodyParameters, "
                      "CostWeights, MpcParameters and PlantPerturbation")


def load_typed(schema, data: Optional[str], where: str, nested: str):
    """Drake's typed loader for `schema` on YAML text whose keys and types were checked,
    then `validate`.

    Args:
        schema: the dataclass to load.
        data: the YAML text.
        where: the file (or "<... text>") that errors name.
        nested: the dataclasses whose fields the nested keys are, for the message.

    Raises:
        ScenarioError: naming `where`, for a value out of range or a key the schema
            does not know (listing the allowed top-level keys).
    """
    try:
        obj = yaml_load_typed(schema=schema, data=data or "{}")
        validate(obj)
        return obj
    except ParameterError as e:
        raise ScenarioError(f"{where}: {e}") from e
    except (RuntimeError, ValueError, TypeError) as e:
        msg = str(e)
        if "unknown to the schema" in msg:
            fields = ", ".join(f.name for f in dataclasses.fields(schema))
            msg += (f". Allowed top-level keys: {fields}; nested keys are the fields of "
                    f"{nested}")
        raise ScenarioError(f"{where}: {msg}") from e
