"""A bound that proves every schedule infeasible: the CoM leaving the legs' reach.

Contract: `reach_lost(body, mpc, state, gait, t)` is a sentence when no schedule, with
any steps and durations, keeps the CoM within the legs' reach (15) until a foot can
land, else "" (not certain). The planner calls it on a tick whose QPs all failed, to
tell "unrecoverable" (a fall no plan can prevent) from "kept_last_plan". Plain
arithmetic on the reduced model; no QP is solved.
"""

from __future__ import annotations

import math

import numpy as np

from balance_mpc.models.lip_flywheel import cop_coefficients
from balance_mpc.models.parameters import BodyParameters, MpcParameters
from balance_mpc.systems.planner.durations import duration_bounds
from balance_mpc.systems.planner.gait import DOUBLE_SUPPORT, GaitState
from balance_mpc.systems.planner.supports import MeasuredState

_REACH_MARGIN_M = 1e-4  # see reach_lost


def reach_lost(body: BodyParameters, mpc: MpcParameters, state: MeasuredState,
               gait: GaitState, t: float) -> str:
    """Why no schedule keeps the CoM within the legs' reach (15) until a foot can
    land, or "" when that is not certain: a bound that holds for every schedule.

    Until the earliest touch-down any schedule allows (D1's lower bound, from
    `duration_bounds`) the nodes k T (k >= 1) are on every schedule's grid and the
    feet on the ground are the measured ones: the stance foot in a swing; from
    double support either foot (a step may lift either), so the farther one.
    There the CoP (8), z = c - kc c'' - kt theta'', is at most the front foot's
    toe Z (17) and theta'' at most a = tau_max / j (14), so

        c''_k >= (c_k - Z - kt a) / kc  at every such node k.

    The jerk is constant between nodes, so c_k grows with every earlier c''_j and
    with c''_k itself (by dt^2 / 6 < kc): taking the bound as an equality node by
    node gives the least c_k any motion reaches. If that is farther than l_max
    ahead of the grounded foot at such a node, (15) fails whatever the steps and
    durations (likewise backwards, with the heel). The trunk angle bound (13) is
    left out, which only weakens the test; the margin is 1e-4 m.

    Args:
        body: body parameters.
        mpc: MPC options.
        state: the measured state of the tick.
        gait: the gait at time t (advanced, its contacts read).
        t: time (s).

    Returns:
        A sentence saying where the CoM goes, or "".
    """
    b, m = body, mpc
    kc, kt = cop_coefficients(b)
    a = b.hip_torque_max_Nm / b.trunk_inertia_kgm2 if m.hip_strategy else 0.0
    feet = np.asarray(state.feet, float)[:, 0]
    T = m.period_s
    if gait.swing_foot != DOUBLE_SUPPORT:
        grounded = feet[[1 - gait.swing_foot]]
        (lo1, _), _ = duration_bounds(mpc, gait, t)
        landing = min(lo1, max(1e-3, gait.touchdown_time_s - t))
    else:
        grounded = feet
        landing = m.min_step_duration_s if m.stepping else m.horizon_intervals * T
    nodes = min(m.horizon_intervals, int(math.floor(landing / T + 1e-6)))
    if nodes < 1 or T * T >= 6.0 * kc:
        return ""
    for sign in (1.0, -1.0):
        # sign +1: forwards, against the toes; -1: backwards, against the heel.
        edge = grounded.max() if sign > 0 else grounded.min()
        z = edge + (b.toe_from_ankle_m if sign > 0 else b.heel_from_ankle_m)
        z += sign * kt * a
        reach = edge + sign * b.leg_reach_max_m
        c, v, acc = (float(x) for x in state.com)
        for k in range(1, nodes + 1):
            jerk = ((c + v * T + acc * T**2 / 2 - z) / kc - acc) / (T - T**3 / (6 * kc))
            c, v, acc = (c + v * T + acc * T**2 / 2 + jerk * T**3 / 6,
                         v + acc * T + jerk * T**2 / 2, acc + jerk * T)
            if sign * (c - reach) > _REACH_MARGIN_M:
                return (f"the CoM leaves the legs' reach: from c = "
                        f"{float(state.com[0]):.3f} m at {float(state.com[1]):.2f} m/s "
                        f"it is at {c:.3f} m at best after {k * T:.2f} s, before a foot "
                        f"can land (reach {reach:.3f} m)")
    return ""
