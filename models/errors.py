"""The package's exceptions: one base class, specific subclasses."""

import math


class BalanceMpcError(Exception):
    """Base class of every error balance_mpc raises on purpose."""


class ParameterError(BalanceMpcError, ValueError):
    """A parameter (dataclass field, port value, argument) is outside what is allowed.

    The message names the field, the value given and what is allowed.
    """


class ScenarioError(BalanceMpcError, ValueError):
    """A scenario file or dictionary cannot be read into a scenario."""


class SolverError(BalanceMpcError, RuntimeError):
    """An optimisation could not be solved where no fallback exists."""


def finite_number(x) -> bool:
    """Whether x is an int or a float (not a bool) and finite: what `require` checks
    for a number field."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def require(condition: bool, field: str, value, allowed: str) -> None:
    """Raises ParameterError naming `field`, its `value` and what is `allowed`."""
    if not condition:
        raise ParameterError(f"{field} = {value!r} is not allowed: {field} must be {allowed}.")
