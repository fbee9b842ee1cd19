"""The CoP stays in the support of the feet in contact at every instant (issue 13, 2).

Sampled every millisecond on the reduced model (the plant's CoP and its feet' contact
flags), not at the planner's nodes, over forward and backward pushes of several sizes
and initial velocities, up to 2 body weights. Not yet at 2.5: when the body keeps
stepping, the next foot lifts off at the previous touch-down (no double support), and
the CoP is then 0.4-0.5 m outside the support (issue 13 stays open for it).
"""

import numpy as np
import pytest

from balance_mpc.diagrams.reduced_model import simulate_reduced
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.models.parameters import BodyParameters, PushParameters

_BODY = BodyParameters()
_TOLERANCE_M = 1e-3  # the bound

# (push in body weights, + forwards / - backwards, 0: none; initial CoM velocity m/s)
_CASES = [(0.0, -0.4), (0.0, -0.5), (-1.0, 0.0), (1.5, 0.0), (2.0, 0.0), (-2.0, 0.0)]


def _run(push_bw: float, velocity_mps: float):
    push = PushParameters(magnitude_body_weights=abs(push_bw) if push_bw else 1.0,
                          direction_W=[1.0 if push_bw >= 0 else -1.0, 0.0, 0.0],
                          start_time_s=0.1 if push_bw else 10.0)
    return simulate_reduced(Scenario(push=push, initial_com_velocity_mps=velocity_mps,
                                     duration_s=2.0), log_period_s=1e-3)


def _outside_m(result, on: np.ndarray) -> np.ndarray:
    """How far the CoP lies outside the soles of the feet flagged in `on` (m), per
    sample; negative inside."""
    x = result.feet[:, [0, 4]]
    lo = np.where(on, x, np.inf).min(axis=1) + _BODY.heel_from_ankle_m
    hi = np.where(on, x, -np.inf).max(axis=1) + _BODY.toe_from_ankle_m
    return np.maximum(lo - result.cop, result.cop - hi)


@pytest.fixture(scope="module")
def runs():
    return {case: _run(*case) for case in _CASES}


def _ids(case):
    return f"push{case[0]:+}bw_v{case[1]:+}"


@pytest.mark.parametrize("case", _CASES, ids=_ids)
def test_a_foot_lifts_only_unloaded(runs, case):
    """At every lift-off (a foot's contact flag falling, sampled every 1 ms) the CoP is
    on the other sole, within 1 mm: no foot lifts while it carries the CoP; and every
    step of the run lifted off so."""
    r = runs[case]
    assert r.recovered, r.verdict
    on = r.feet[:, [3, 7]] > 0.5
    lifts = 0
    for foot in (0, 1):
        other = np.zeros_like(on)
        other[:, 1 - foot] = True
        outside = _outside_m(r, other)
        for k in np.flatnonzero(on[:-1, foot] & ~on[1:, foot]) + 1:
            assert outside[k] <= _TOLERANCE_M, (
                f"foot {foot} lifts at t = {r.times_s[k]:.3f} s with the CoP "
                f"{1e3 * outside[k]:.2f} mm outside the other sole")
            lifts += 1
    assert lifts == len(r.steps)


@pytest.mark.parametrize("case", _CASES, ids=_ids)
def test_cop_within_the_support_at_every_instant(runs, case):
    """Every millisecond the CoP lies within the soles of the feet in contact, to
    1 mm (0.38-0.83 mm measured: the cubic CoP (8) bulges between nodes, where the QP
    does not bound it, by about |c''| T^2 / 8)."""
    r = runs[case]
    outside = _outside_m(r, r.feet[:, [3, 7]] > 0.5)
    k = int(np.argmax(outside))
    assert outside[k] <= _TOLERANCE_M, (
        f"the CoP is {1e3 * outside[k]:.2f} mm outside the support at "
        f"t = {r.times_s[k]:.3f} s")
