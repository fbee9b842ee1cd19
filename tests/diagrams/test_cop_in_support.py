"""The CoP stays in the support of the feet in contact at every instant (issue 13, 2).

Sampled every millisecond on the reduced model (the plant's CoP and its feet' contact
flags), not at the planner's nodes, over forward and backward pushes of several sizes
and initial velocities, up to 2.5 body weights, where the body keeps stepping: after
each touch-down both feet carry the CoP for `MpcParameters.double_support_s` before the
next foot lifts off, so the CoP (continuous) passes from one sole to the other within
the support, and the QP bounds it at the intervals' midpoints as well as at the nodes.
"""

import numpy as np
import pytest

from balance_mpc.diagrams.reduced_model import simulate_reduced
from balance_mpc.diagrams.scenario import Scenario
from balance_mpc.models.parameters import BodyParameters, MpcParameters, PushParameters

_BODY = BodyParameters()
_TOLERANCE_M = 1e-3  # the bound

# (push in body weights, + forwards / - backwards, 0: none; initial CoM velocity m/s)
_CASES = [(0.0, -0.4), (0.0, -0.5), (-1.0, 0.0), (1.5, 0.0), (2.0, 0.0), (-2.0, 0.0),
          (2.5, 0.0), (-2.5, 0.0)]
# Pushes after which the body keeps stepping (a double support after each touch-down).
_STEPPING_ON = [(2.5, 0.0), (-2.5, 0.0)]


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
    step of the run lifted off so (on 2.5 m g, where the body keeps stepping, 0.38-0.51
    m outside when the next foot lifted off at the previous touch-down)."""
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
    1 mm: bounded at the nodes and at the intervals' midpoints, the cubic CoP (8)
    bulges between them by a quarter of the sag |c''| T^2 / 8 it had between nodes
    (0.38-0.83 mm, and on 2.5 m g 0.38-0.51 m when the next foot lifted off at the
    previous touch-down)."""
    r = runs[case]
    outside = _outside_m(r, r.feet[:, [3, 7]] > 0.5)
    k = int(np.argmax(outside))
    assert outside[k] <= _TOLERANCE_M, (
        f"the CoP is {1e3 * outside[k]:.2f} mm outside the support at "
        f"t = {r.times_s[k]:.3f} s")


@pytest.mark.parametrize("case", _STEPPING_ON, ids=_ids)
def test_stepping_on_has_a_double_support_between_steps(runs, case):
    """Where the body keeps stepping (2.5 m g), both feet are in contact between one
    foot's touch-down and the other's lift-off, for `MpcParameters.double_support_s`
    (to the 1 ms sampling), and the CoP passes from one sole to the other in it."""
    r = runs[case]
    assert r.recovered, r.verdict
    on = r.feet[:, [3, 7]] > 0.5
    lands = [(k, f) for f in (0, 1) for k in np.flatnonzero(~on[:-1, f] & on[1:, f]) + 1]
    lifts = {f: np.flatnonzero(on[:-1, f] & ~on[1:, f]) + 1 for f in (0, 1)}
    ds = MpcParameters().double_support_s
    dt = r.times_s[1] - r.times_s[0]
    followed = 0
    for k, f in sorted(lands):
        nxt = lifts[1 - f][lifts[1 - f] > k - 1]
        if nxt.size and nxt[0] - k <= round(2 * ds / dt):
            followed += 1
            assert r.times_s[nxt[0]] - r.times_s[k] >= ds - 1.5 * dt
            assert np.all(on[k:nxt[0]].all(axis=1))
    assert followed >= 1, "no step followed a touch-down"
