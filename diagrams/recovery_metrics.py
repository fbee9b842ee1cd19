"""Measures of a whole-body push recovery read off its logs (a `WholeBodyResult`).

The honesty checks of the whole-body tests, shared with `benchmarks/` so that a
benchmark over many pushes asks what the tests ask: how far a loaded foot slid, and how
far the CoP measured from the contact forces left the support polygon.
"""

from __future__ import annotations

import numpy as np

from balance_mpc.models.parameters import BodyParameters


def loaded_slip_m(result, settle_s: float = 0.03) -> float:
    """The largest range of an ankle's x while its foot carries load (m).

    Args:
        result: a `WholeBodyResult`; its feet columns 4 f (x) and 4 f + 3 (in contact,
            from the contact forces) are read.
        settle_s: each loaded interval is measured from this long after its touch-down
            (s), so that the landing itself does not count; the first interval (the
            feet on the ground from the start) from its beginning.

    Returns:
        The largest max - min of the ankle's x over a loaded interval (m).
    """
    times = np.asarray(result.times_s)
    dt = times[1] - times[0]
    worst = 0.0
    for foot in (0, 1):
        loaded = np.asarray(result.feet[:, 4 * foot + 3]) > 0.5
        loaded[0] = True
        x = np.asarray(result.feet[:, 4 * foot])
        k = 0
        while k < len(loaded):
            if not loaded[k]:
                k += 1
                continue
            j = k
            while j < len(loaded) and loaded[j]:
                j += 1
            first = k if k == 0 else k + int(round(settle_s / dt))
            if j - first > 1:
                worst = max(worst, float(np.ptp(x[first:j])))
            k = j
    return worst


def cop_outside_support_m(result, body: BodyParameters) -> float:
    """The largest distance of the measured CoP outside the support polygon (m).

    The polygon is heel to toe of the feet that carry force (`foot_normal_forces` >
    0), over the samples where the feet carry at least 10 % of m g; inf if at such a
    sample no foot carries force (the body stands on something else).

    Args:
        result: a `WholeBodyResult`.
        body: the body (its mass, gravity and the ankle's place in the foot).
    """
    weight = body.mass_kg * body.gravity_mps2
    worst = 0.0
    for k in range(len(result.times_s)):
        if not np.isfinite(result.cop[k]) or result.ground_normal_force[k] < 0.1 * weight:
            continue
        xs = [result.feet[k, 4 * f] for f in (0, 1) if result.foot_normal_forces[k, f] > 0.0]
        if not xs:
            return np.inf
        lo, hi = min(xs) + body.heel_from_ankle_m, max(xs) + body.toe_from_ankle_m
        worst = max(worst, lo - result.cop[k], result.cop[k] - hi)
    return worst
