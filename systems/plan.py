"""The planner's output: a receding-horizon plan, as plain data.

A `BalancePlan` is what `BalanceMpcPlanner` puts on its `plan` output port (an
AbstractValue). Times are absolute simulation times (s); positions are horizontal x in
the world frame W (m), forward positive; the trunk angle is a pitch (rad), forward
positive. Feet are indexed LEFT = 0, RIGHT = 1; a foot's x is its ankle's.
"""

from __future__ import annotations

import bisect
import dataclasses
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np

LEFT = 0
RIGHT = 1
FOOT_NAMES = ("left", "right")

# Plan status strings (also printed in log lines).
STATUS_OK = "ok"
STATUS_KEPT_LAST_PLAN = "kept_last_plan"      # this tick failed; the last good plan, shifted
STATUS_UNRECOVERABLE = "unrecoverable"        # no plan can keep the body up
STATUS_NOT_STARTED = "not_started"            # before the first tick


@dataclass
class PlannedStep:
    """One step: a foot lifts off, swings, and lands at `position_m`.

    Attributes:
        foot: LEFT or RIGHT.
        liftoff_time_s: when the foot left (or leaves) the ground (s).
        touchdown_time_s: when it lands (s).
        position_m: where its ankle lands, x in W (m).
    """

    foot: int
    liftoff_time_s: float
    touchdown_time_s: float
    position_m: float

    @property
    def duration_s(self) -> float:
        return self.touchdown_time_s - self.liftoff_time_s


@dataclass
class BalancePlan:
    """A horizon's CoM, trunk and CoP trajectories and its footsteps.

    The motion has a piecewise-constant jerk between consecutive `node_times_s`.

    Attributes:
        start_time_s: the time the plan was computed for (s) = node_times_s[0].
        node_times_s: (n + 1,) sample times, increasing (s).
        com: (n + 1, 3) CoM [x, xdot, xddot] at the nodes (m, m/s, m/s^2).
        trunk: (n + 1, 3) trunk [theta, thetadot, thetaddot] (rad, rad/s, rad/s^2).
        com_jerk: (n,) CoM jerk on each interval (m/s^3).
        trunk_jerk: (n,) trunk jerk on each interval (rad/s^3).
        cop: (n + 1,) CoP x at the nodes (m).
        support_min: (n + 1,) rear edge of the support polygon at the nodes (m).
        support_max: (n + 1,) front edge (m).
        steps: planned steps in time order, the one in progress first.
        foot_positions_m: [left, right] ankle x the plan started from (m).
        status: one of the STATUS_* strings.
        cost: the optimal value of (21) (dimensionless), NaN if unknown.
        solve_time_s: wall time spent in this tick's optimisation (s).
        message: a human-readable note (why a plan was kept, ...).
    """

    start_time_s: float
    node_times_s: np.ndarray
    com: np.ndarray
    trunk: np.ndarray
    com_jerk: np.ndarray
    trunk_jerk: np.ndarray
    cop: np.ndarray
    support_min: np.ndarray
    support_max: np.ndarray
    steps: List[PlannedStep] = field(default_factory=list)
    foot_positions_m: List[float] = field(default_factory=lambda: [0.0, 0.0])
    status: str = STATUS_OK
    cost: float = float("nan")
    solve_time_s: float = 0.0
    message: str = ""

    @property
    def end_time_s(self) -> float:
        return float(self.node_times_s[-1])

    def _interval(self, t: float):
        """Index i of the interval holding t (clamped), and tau = t - node_times_s[i]."""
        return node_interval(self.node_times_s, t)

    @staticmethod
    def _propagate(x: np.ndarray, jerk: float, tau: float) -> np.ndarray:
        return np.array(propagate(x, jerk, tau))

    def com_at(self, t: float) -> np.ndarray:
        """CoM [x, xdot, xddot] at time t (s); extrapolated past the horizon's end."""
        i, tau = self._interval(t)
        return self._propagate(self.com[i], self.com_jerk[i], tau)

    def trunk_at(self, t: float) -> np.ndarray:
        """Trunk [theta, thetadot, thetaddot] at time t (s)."""
        i, tau = self._interval(t)
        return self._propagate(self.trunk[i], self.trunk_jerk[i], tau)

    def current_step(self, t: float) -> Optional[PlannedStep]:
        """The step whose swing contains t, if any."""
        for s in self.steps:
            if s.liftoff_time_s <= t < s.touchdown_time_s:
                return s
        return None

    def shifted_copy(self, status: str, message: str) -> "BalancePlan":
        """The same plan relabelled (kept for a failed tick): times stay absolute."""
        return dataclasses.replace(self, status=status, message=message)


def node_interval(times, t: float) -> Tuple[int, float]:
    """(i, tau): the interval [times[i], times[i + 1]) holding t, clamped to the first
    and the last interval, and tau = t - times[i] (times increasing)."""
    i = min(max(bisect.bisect_right(times, t) - 1, 0), len(times) - 2)
    return i, t - times[i]


def propagate(x, jerk: float, tau: float) -> List[float]:
    """[p, v, a] after tau (s) of constant jerk from x = [p, v, a]: the piecewise-cubic
    motion between two nodes of a plan (plain floats, for callers at 1 kHz)."""
    p, v, a = x
    return [p + v * tau + a * tau**2 / 2 + jerk * tau**3 / 6,
            v + a * tau + jerk * tau**2 / 2,
            a + jerk * tau]


def empty_plan() -> BalancePlan:
    """A plan with one still interval and no step, status "not_started"."""
    zeros = np.zeros((2, 3))
    return BalancePlan(start_time_s=0.0, node_times_s=np.array([0.0, 1.0]), com=zeros,
                       trunk=zeros.copy(), com_jerk=np.zeros(1), trunk_jerk=np.zeros(1),
                       cop=np.zeros(2), support_min=np.zeros(2), support_max=np.zeros(2),
                       status=STATUS_NOT_STARTED)
