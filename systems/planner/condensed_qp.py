"""The MPC problem of section II as the paper writes it: the condensed QP (5)-(12).

Decision variables (`CondensedLayout`): the CoM jerks (n), the trunk jerks (n) and the
landing x of the M scheduled steps, z = [jc, jt, F]. The node states are eliminated with
the prediction matrices of the schedule's time grid (`lip_flywheel.node_maps`): the
k-th derivative of c at node k' is S[k][k'] c^ + U[k][k'] jc, and likewise for theta.

The cost and the constraints are those of the sparse form (`sparse_qp.MpcProblem`,
the test oracle, whose docstring lists them), term by term: the cost (21) as squared
residuals |R z + r|^2 weighted by interval length; the CoP (17) in the supports of both
intervals a node joins; (13), (14) the trunk; (15) the reach, for grounded feet and a
landing foot at touch-down; (16) the swing-foot acceleration at PEAK_FRACTIONS; the
swing cost by Gauss-Legendre quadrature; the weight shift (`first_liftoff_waits`).

The build is split by what each part depends on:
- the grid alone: the node quantities (c, c', theta, theta', theta'', the CoP, the
  jerks) over [jerks, initial state] (`GridMaps`, kept per grid);
- the schedule's pattern (its size, supports, steps and their kinds; `_pattern_key`):
  which node quantity, weight, landing columns and constant terms each row has
  (`_Pattern`, kept per pattern);
- the numbers: the intervals' weights sqrt(dt / T), the powers of the swings'
  durations that scale the swing maps, the measured state and the landings.
A QP is then its pattern filled with the numbers in a fixed count of array operations
(`_Pattern.evaluate`: one gather of the grid's rows, one product for the constants,
R'R). Where a node's CoP has the same sole for its rear and front edge, the two bounds
(17) are one two-sided row; so is the reach of two measured soles; a swing-foot bound
(16) that reads 0 whatever the landings is not built. A midpoint row (17) of a short
interval is scaled (`midpoint_row_scale`): the same constraint, in units in which the
solver's tolerance does not swallow it.

The condensed QP's rows are dense over all 2 n jerks: its build and its dense solve
grow as n^2 to n^3. A schedule of more than `SPARSE_ABOVE_INTERVALS` intervals is
built in the sparse form instead (`sparse_qp.MpcProblem`), which `qp_solver` solves
with Clarabel in a time about linear in n.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Optional, Union

import numpy as np
import scipy.sparse as sp

from balance_mpc.models import quintic
from balance_mpc.models.lip_flywheel import cop_coefficients, node_maps
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.planner.sparse_qp import MpcProblem, Qp
from balance_mpc.systems.planner.schedule import Schedule, with_weight_shift
from balance_mpc.systems.planner.supports import (LANDING_FREEZE_S, MeasuredState,
                                                  first_liftoff_waits, stance_foot_of,
                                                  support_direction, supports)

FOOT_REGULARISATION = 1e-4
"""Residual weight on step lengths (m^-1): makes F-bar unique without alpha3."""

EQUALITY = 5
"""daqp's sense of an equality row."""


MIDPOINT_ROW_SCALE_MAX = 1e3
"""The largest factor `midpoint_row_scale` scales a midpoint row by."""


def midpoint_row_scale(dt: np.ndarray, period_s: float) -> np.ndarray:
    """The factor min((T / dt_i)^2, `MIDPOINT_ROW_SCALE_MAX`) (>= 1 for dt_i <= T) by
    which the midpoint CoP row (17) of interval i (dt_i, s) is multiplied, its bounds
    with it: the same constraint, in units of T^2 / dt_i^2 m.

    The CoP (8) is a cubic on the interval with z'' = c'', so its midpoint is the mean
    of its ends less dt_i^2 / 8 times c'' at the midpoint: where the node rows (17) hold
    the ends in the support, the midpoint row adds dt_i^2 / 8 |c''|, micrometres on the
    short interval before a touch-down (3-6 ms). daqp meets a row to its primal
    tolerance (1e-6 in the row's units), so in metres it left such a row violated by
    up to that and returned a cost below the optimum (by up to 8e-7 relative on the
    Fig 5 push's searches); scaled, the row's margin is that of a full period.

    Args:
        dt: (k,) the intervals' lengths (s), > 0.
        period_s: the grid's period T (s).

    Returns:
        (k,) the factors.
    """
    return np.minimum((period_s / dt) ** 2, MIDPOINT_ROW_SCALE_MAX)


class CondensedLayout:
    """Where each quantity sits in z = [jc (n), jt (n), F (M)].

    Args:
        n: intervals of the grid.
        M: scheduled steps.
    """

    def __init__(self, n: int, M: int):
        self.n, self.M = n, M
        self.nx = 2 * n + M

    def jerk(self, interval, k):
        """Index of the jerk of interval(s) `interval`: k = 0 the CoM's, 1 the trunk's."""
        return k * self.n + np.asarray(interval)

    def foot(self, j):
        """Index of step(s) j's landing x."""
        return 2 * self.n + np.asarray(j)


KINDS = ("zero", "Z", "c", "c1", "th", "th1", "th2", "jc", "jt", "Zm")
"""The node quantities a row of the QP can be made of (`GridMaps.W`): none, the CoP
(8), the CoM and its velocity, the trunk angle, rate and acceleration, the jerks, and
the CoP at the midpoint of an interval."""
_KIND = {name: k for k, name in enumerate(KINDS)}


@dataclass
class GridMaps:
    """The node quantities of one time grid as rows over the jerks and the state.

    Row `kind * (n + 1) + k` of `W` (kind: its index in `KINDS`) is the quantity at
    node k (for "jc" and "jt": the jerk of interval k, for "Zm" the CoP at the
    midpoint of interval k; zero for k = n), as
    coefficients of [jc (n), jt (n), c^ (3), theta^ (3)]: the jerks and the measured
    CoM and trunk states. Every row of the QP that involves the motion is a weight
    times one of these rows plus landing terms (`CondensedQpBuilder.build`).

    Attributes:
        S: (3, n + 1, 3) maps of an axis' initial state to its k-th derivative.
        U: (3, n + 1, n) maps of its jerks.
        W: (len(KINDS) (n + 1), 2 n + 6) the node quantities' maps.
    """

    S: np.ndarray
    U: np.ndarray
    W: np.ndarray


def grid_quantities(S: np.ndarray, U: np.ndarray, kc: float, kt: float,
                    dt: np.ndarray) -> np.ndarray:
    """`GridMaps.W` of the prediction matrices S, U (`node_maps`) of the grid of
    intervals dt (s) and the CoP coefficients (h/g, j/(m g)) of (8):
    Z = c - kc c'' - kt theta''.

    The CoP at the midpoint of interval k, h = dt_k / 2 after node k, under the
    constant jerks (jc_k, jt_k): c(h) = c + h c' + h^2/2 c'' + h^3/6 jc_k,
    c''(h) = c'' + h jc_k and theta''(h) = theta'' + h jt_k, so
    Zm_k = c + h c' + (h^2/2 - kc) c'' - kt theta'' + (h^3/6 - kc h) jc_k - kt h jt_k.
    """
    n1, n = U.shape[1], U.shape[2]
    SU = np.concatenate([U, S], 2)        # (3, n + 1, n + 3): [jerks | state] per axis
    com = np.r_[0:n, 2 * n:2 * n + 3]     # the CoM's columns of W, then the trunk's
    trunk = np.r_[n:2 * n, 2 * n + 3:2 * n + 6]
    W = np.zeros((len(KINDS), n1, 2 * n + 6))
    W[_KIND["Z"]][:, com] = SU[0] - kc * SU[2]
    W[_KIND["Z"]][:, trunk] = -kt * SU[2]
    W[_KIND["c"]][:, com] = SU[0]
    W[_KIND["c1"]][:, com] = SU[1]
    W[_KIND["th"]][:, trunk] = SU[0]
    W[_KIND["th1"]][:, trunk] = SU[1]
    W[_KIND["th2"]][:, trunk] = SU[2]
    i = np.arange(n)
    W[_KIND["jc"], i, i] = 1.0
    W[_KIND["jt"], i, n + i] = 1.0
    h = (np.asarray(dt, float) / 2.0)[:, None]
    zm = W[_KIND["Zm"]]
    zm[:n, com] = SU[0][:n] + h * SU[1][:n] + (h ** 2 / 2 - kc) * SU[2][:n]
    zm[:n, trunk] = -kt * SU[2][:n]
    zm[i, i] += h[:, 0] ** 3 / 6 - kc * h[:, 0]
    zm[i, n + i] += -kt * h[:, 0]
    return W.reshape(len(KINDS) * n1, 2 * n + 6)


@dataclass(eq=False)
class CondensedQp:
    """min 1/2 z'Hz + f'z + const  s.t.  l <= A z <= u (rows with sense EQUALITY: l = u).

    Attributes:
        H, f, const: the cost; 1/2 z'Hz + f'z + const equals (21) = |R z + r|^2.
        A, l, u, sense: the constraints, dense, every row with a finite bound (the
            midpoint CoP rows scaled by `midpoint_row_scale`).
        R, r: the cost's residual form.
        schedule: the schedule it was built for (with a weight shift if it has one).
        state: the measured state.
        layout: where each quantity sits in z.
        row_names: [(name, start, stop)] per row block.
        support: (rear column, rear offset, front column, front offset) (n,) each: the
            CoP's support on each interval is z[column] plus the offset, the sole's
            heel and toe included (a measured foot's column is nz, read as 0).
    """

    H: np.ndarray
    f: np.ndarray
    const: float
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    sense: np.ndarray
    R: np.ndarray
    r: np.ndarray
    schedule: Schedule
    state: MeasuredState
    layout: CondensedLayout
    row_names: list
    support: tuple

    @property
    def P(self) -> np.ndarray:
        """H, under the name of the QP form min 1/2 x'Px + q'x + const (the sparse
        `sparse_qp.Qp`'s), so that code written for either reads both."""
        return self.H

    @property
    def q(self) -> np.ndarray:
        """f (see `P`)."""
        return self.f

    @property
    def num_variables(self) -> int:
        return self.layout.nx

    @property
    def num_constraints(self) -> int:
        return self.A.shape[0]

    def cost(self, z: np.ndarray) -> float:
        """|R z + r|^2: the cost (21) at z, from the residuals (no cancellation)."""
        res = self.R @ z + self.r
        return float(res @ res)

    def max_violation(self, z: np.ndarray) -> float:
        """The largest violation of l <= A z <= u at z (physical units; the midpoint
        CoP rows' in their scaled units, at least their metres)."""
        az = self.A @ z
        return float(max(0.0, (self.l - az).max(initial=0.0),
                         (az - self.u).max(initial=0.0)))

    def jerks(self, z: np.ndarray):
        """(CoM jerks, trunk jerks) (n,) each (m/s^3, rad/s^3)."""
        n = self.layout.n
        return z[:n], z[n:2 * n]

    def support_bounds(self, z: np.ndarray):
        """(rear, front) (n,) edges of the CoP's support on each interval at z (m)."""
        rc, ro, fc, fo = self.support
        zz = np.append(z, 0.0)   # column -1 reads the 0 appended
        return zz[rc] + ro, zz[fc] + fo

    @functools.cached_property
    def P_upper_csc(self):
        """H's upper triangle as a scipy CSC matrix (for sparse solvers)."""
        return sp.csc_matrix(np.triu(self.H))

    def to_mathematical_program(self):
        """This QP as a Drake MathematicalProgram, for any of Drake's solvers.

        Not a solve path of the planner: a user's view of the tick's QP. Its
        variables are z (named "z"); its cost includes the constant, so that
        `get_optimal_cost()` is the cost (21).

        Returns:
            (prog, z): the program and its decision variables.
        """
        from pydrake.solvers import MathematicalProgram
        prog = MathematicalProgram()
        z = prog.NewContinuousVariables(self.num_variables, "z")
        prog.AddQuadraticCost(self.H, self.f, self.const, z, is_convex=True)
        eq = self.sense == EQUALITY
        if np.any(eq):
            prog.AddLinearEqualityConstraint(self.A[eq], self.l[eq], z)
        if np.any(~eq):
            prog.AddLinearConstraint(self.A[~eq], self.l[~eq], self.u[~eq], z)
        return prog, z


# Parameter vector p of a QP's bounds and residual constants (`_Pattern.evaluate`):
# [1, 0, x of the LEFT and RIGHT ankles, frozen landings, fixed landings, the swings'
# free energy residuals, their free peak accelerations].
_P_ONE, _P_ZERO, _P_FOOT_X, _P_FROZEN = 0, 1, 2, 4
# The swing maps' columns [p0, v0, a0, pf] scale as powers of the swing's duration D
# (dimensional analysis of a quintic's x''): these powers, the energy map's columns'
# (its square root integrated over D: [D^-1.5, D^-0.5, D^0.5, D^-1.5]) and the peak's
# ([D^-2, D^-1, 1, D^-2]) as indices into them.
_POWERS = np.array([-2.0, -1.5, -1.0, -0.5, 0.0, 0.5])
_ENERGY_POWERS = np.array([1, 3, 5, 1])
_PEAK_POWERS = np.array([0, 2, 4, 0])


PlannerQp = Union[CondensedQp, Qp]
"""A QP of the planner: condensed, or sparse for a long horizon (`CondensedQpBuilder`)."""


class CondensedQpBuilder:
    """Builds the condensed QP of section II for a state and a schedule (numpy only).

    Args:
        body: the body (Table I and the stated extras).
        weights: alpha_1..alpha_6.
        mpc: horizon, period and the gait options.
    """

    MAX_GRIDS = 256
    """Grids whose maps are kept; the oldest goes first beyond this."""
    MAX_PATTERNS = 256
    """Row patterns kept; the oldest goes first beyond this."""
    SPARSE_ABOVE_INTERVALS = 120
    """Schedules of more intervals are built in the sparse form (`sparse_qp.Qp`):
    the condensed QP's build and daqp's solve grow as n^2 to n^3, Clarabel on the
    sparse form about linearly, and they cross near n = 100 to 120 (see
    benchmarks/README.md, "Planner tick")."""

    def __init__(self, body: BodyParameters, weights: CostWeights, mpc: MpcParameters):
        self.body, self.weights, self.mpc = body, weights, mpc
        self.kc, self.kt = cop_coefficients(body)
        # The swing maps' value at D = 1 s (their columns scale as _POWERS say).
        self._peak_map_1s = quintic.acceleration_map(quintic.PEAK_FRACTIONS, 1.0)
        # Which peak points' x'' reads the landings [p0, pf], and the swing's start
        # [v0, a0] (the others read 0 for a swing from rest: `_Pattern`'s (16)).
        tol = 1e-9 * np.max(np.abs(self._peak_map_1s))
        self._peak_reads_landings = np.abs(self._peak_map_1s[:, [0, 3]]).max(1) > tol
        self._peak_reads_start = np.abs(self._peak_map_1s[:, 1:3]).max(1) > tol
        self._energy_map_1s = quintic.acceleration_energy_map(1.0)
        self._grids: dict = {}
        self._patterns: dict = {}
        self._sparse: Optional[MpcProblem] = None

    def grid_maps(self, node_times_s: np.ndarray, dt: Optional[np.ndarray] = None
                  ) -> GridMaps:
        """The maps of one grid (`GridMaps`), computed on its first use and kept."""
        key = node_times_s.tobytes()
        found = self._grids.get(key)
        if found is None:
            dt = np.diff(node_times_s) if dt is None else dt
            S, U = node_maps(node_times_s, dt)
            found = GridMaps(S, U, grid_quantities(S, U, self.kc, self.kt, dt))
            if len(self._grids) >= self.MAX_GRIDS:
                del self._grids[next(iter(self._grids))]
            self._grids[key] = found
        return found

    def build(self, state: MeasuredState, schedule: Schedule) -> "PlannerQp":
        """The QP for `state` under `schedule`: condensed, or for a schedule of more
        than `SPARSE_ABOVE_INTERVALS` intervals the sparse form (`MpcProblem.build`:
        the same QP with the node states as variables, the same `schedule`, `state`,
        `layout.foot`, `jerks`, `support_bounds`, `cost` and `max_violation`).

        Each residual of the cost and each constraint row is a weight times a node
        quantity of the grid (a row of `GridMaps.W`, over the jerks and the state)
        plus landing terms and a constant. Which quantity, weight, landing columns and
        constant terms each row has is the schedule's row pattern (`_Pattern`, kept
        per pattern); the grid's maps, its intervals' weights, the swings' durations
        and the state then fill it in a fixed number of array operations.

        A step from double support whose foot still carries the CoP gets a weight
        shift (`with_weight_shift`): the QP, and so the plan, carries that schedule.
        """
        if schedule.n > self.SPARSE_ABOVE_INTERVALS:
            if self._sparse is None:
                self._sparse = MpcProblem(self.body, self.weights, self.mpc)
            return self._sparse.build(state, schedule)
        if first_liftoff_waits(self.body, state, schedule):
            schedule = with_weight_shift(schedule)
        key = self._pattern_key(state, schedule)
        pattern = self._patterns.get(key)
        if pattern is None:
            pattern = _Pattern(self, state, schedule, *key[-2:])
            if len(self._patterns) >= self.MAX_PATTERNS:
                del self._patterns[next(iter(self._patterns))]
            self._patterns[key] = pattern
        times = schedule.node_times_s
        dt = np.diff(times)
        return pattern.evaluate(self.grid_maps(times, dt), dt, state, schedule)

    @staticmethod
    def _pattern_key(state: MeasuredState, schedule: Schedule) -> tuple:
        """What fixes a schedule's row pattern: the grid's size, the steps' feet, links
        and kinds, where each step has landed (the interval from which `supports`
        counts it), the swings, the touch-down nodes, the direction, and the order
        of the measured feet (which `supports` and the support changes compare)."""
        steps = schedule.steps
        landed = ()
        if steps:
            t = schedule.node_times_s
            # Step j has landed on interval i when its touch-down <= mid_i + 1e-12
            # (`supports`): counted as the number of mids (+ 1e-12) before it.
            landed = tuple(np.searchsorted(0.5 * (t[:-1] + t[1:]) + 1e-12,
                                           [s.touchdown_s for s in steps]).tolist())
        x_left, x_right = float(state.feet[0, 0]), float(state.feet[1, 0])
        return (schedule.n, landed, schedule.swing_of_interval.tobytes(),
                tuple(schedule.touchdown_node), support_direction(schedule, state),
                tuple((s.foot, s.in_progress, s.previous_step,
                       s.fixed_landing_m is not None, _landing_frozen(s)) for s in steps),
                x_left <= x_right, x_left == x_right)


def _landing_frozen(step) -> bool:
    """Whether a step's landing is frozen: a swing with less than LANDING_FREEZE_S left."""
    return step.in_progress and step.touchdown_s < LANDING_FREEZE_S + 1e-9


class _Pattern:
    """The rows of the condensed QP of one row pattern, as numbers to fill.

    Rows are stacked residuals (first `mr`) then constraints. Row i's node quantity is
    `GridMaps.W[src[i]]`, its weight wt_i = wcoef_i s[widx_i], its landing terms
    fcoef s[fsidx] at the flat positions `flin` of the stacked matrix, and its
    constant terms c, the sums of c_coef p[c_pidx] into the entries c_row (residual i:
    r_i = wt_i (quantity's free part + c_i); constraint k of mc: lo = c[mr + k], hi =
    c[mr + mc + k], infinite where `lo_inf`, `hi_inf` say), where
    s = [sqrt(dt / T) (n), 1, D_s^_POWERS per swing s] and p is the parameter vector
    of `_P_ONE`... (the state's feet and landings, the swings' free terms).

    Args:
        builder: the builder (body, weights, mpc, swing maps).
        state: a state of the pattern (only its discrete features are read).
        schedule: a schedule of the pattern.
        left_behind: whether the measured LEFT ankle's x <= the RIGHT one's.
        feet_level: whether the two measured ankles have the same x.
    """

    def __init__(self, builder: CondensedQpBuilder, state: MeasuredState,
                 schedule: Schedule, left_behind: bool, feet_level: bool):
        b, w, mpc = builder.body, builder.weights, builder.mpc
        steps = schedule.steps
        n, M = schedule.n, len(steps)
        L = CondensedLayout(n, M)
        self.layout, self.T, self.heel, self.toe = L, mpc.period_s, \
            b.heel_from_ankle_m, b.toe_from_ankle_m
        cols, _, single, rear, front = supports(schedule, state, L)
        # Which foot's measured x each support slot holds where it is not a landing.
        foot_of = np.array([s.foot for s in steps], dtype=int)
        swing_of = np.asarray(schedule.swing_of_interval)
        stance = np.where(single, stance_foot_of(foot_of[np.maximum(swing_of, 0)])
                          if M else 0, 0)
        slot_foot = np.stack([stance, np.ones(n, int)], 1)
        cref = np.where(cols >= 0, _P_ZERO, _P_FOOT_X + slot_foot)

        def same_x(a, c):
            """Whether the support constants p[a], p[c] are equal for any state."""
            return (a == c) | (feet_level & (a >= _P_FOOT_X) & (c >= _P_FOOT_X))

        nodes, ii = np.arange(1, n + 1), np.arange(n)
        rear_col, rear_ref = cols[ii, rear], cref[ii, rear]
        front_col, front_ref = cols[ii, front], cref[ii, front]
        on_ground = np.stack([np.ones(n, bool), ~single], 1)
        share = np.where(on_ground, 1.0 / on_ground.sum(1, keepdims=True), 0.0)

        # The steps: column, previous step's column, swing start measured or not.
        col = L.foot(np.arange(M)).astype(int)
        prev = np.array([-1 if s.in_progress or s.previous_step is None
                         else int(L.foot(s.previous_step)) for s in steps], dtype=int)
        frozen = [j for j, s in enumerate(steps) if _landing_frozen(s)]
        fixed = [j for j, s in enumerate(steps) if s.fixed_landing_m is not None]
        swing = [j for j in range(M) if j not in frozen] if w.alpha3 is not None else []
        self.frozen_feet = [steps[j].foot for j in frozen]
        self.fixed, self.swing = fixed, swing
        self.swing_foot = foot_of[swing]
        self.swing_mask = np.array([[prev[j] < 0, steps[j].in_progress,
                                     steps[j].in_progress] for j in swing], float)
        S = len(swing)
        Em, Pm = builder._energy_map_1s, builder._peak_map_1s
        ge = Em / (w.alpha3 * np.sqrt(self.T)) if S else Em
        p_fixed = _P_FROZEN + len(frozen)
        p_energy = p_fixed + len(fixed)
        p_peak = p_energy + S * Em.shape[0]
        s_one, s_pow = n, n + 1
        self.energy_T, self.peak_T = ge[:, :3].T.copy(), Pm[:, :3].T.copy()

        # ---- Cost residuals (21): wt (quantity + constant) + landing terms -----------
        res = _Rows()
        res.add("velocity", "c1", nodes, 1 / w.alpha1, ii)
        res.add("trunk_rate", "th1", nodes, 1 / w.alpha2, ii)
        res.add("com_jerk", "jc", ii, 1 / w.alpha4, ii)
        res.add("trunk_jerk", "jt", ii, 1 / w.alpha5, ii)
        # |Z - F|: the CoP from the support's centre, the mean of the grounded soles'.
        k = res.add("cop", "Z", nodes, 1 / w.alpha6, ii, lo=[
            (-share.sum(1) * b.sole_center_from_ankle_m, _P_ONE),
            (-share[:, 0], cref[:, 0]), (-share[:, 1], cref[:, 1])])
        for slot in (0, 1):
            has = (cols[:, slot] >= 0) & on_ground[:, slot]
            res.feet(k + ii[has], cols[has, slot], -share[has, slot] / w.alpha6, ii[has])
        if M:
            # F_j - F_prev (or - the measured x): makes the landings unique.
            k = res.add("step_length", "zero", np.zeros(M, int), FOOT_REGULARISATION,
                        s_one, lo=[(-(prev < 0).astype(float), _P_FOOT_X + foot_of)])
            res.feet(k + np.arange(M), col, FOOT_REGULARISATION, s_one)
            has = np.flatnonzero(prev >= 0)
            res.feet(k + has, prev[has], -FOOT_REGULARISATION, s_one)
        if S:
            me = Em.shape[0]
            k = res.add("swing", "zero", np.zeros(S * me, int), 1.0, s_one,
                        lo=[(1.0, p_energy + np.arange(S * me))])
            self._step_feet(res, k, ge, col[swing], prev[swing], s_pow, _ENERGY_POWERS)

        # ---- Constraints: lo <= wt quantity + landing terms <= hi ------------------
        heel, toe = self.heel, self.toe
        con = _Rows()

        # At a lift-off node (a double support ending on one of its feet) the double
        # support's end rows are the next interval's: the CoP lies on the stance sole.
        liftoff = np.flatnonzero(~single[:-1] & single[1:])
        end = [a.copy() for a in (rear_col, rear_ref, front_col, front_ref)]
        for a, b_ in zip(end, (rear_col, rear_ref, front_col, front_ref)):
            a[liftoff] = b_[liftoff + 1]
        end_rear_col, end_rear_ref, end_front_col, end_front_ref = end

        def cop_rows(name, i, node, edges, both=True, kind="Z"):
            """(17) at `node` in the support `edges` (rear column, rear ref, front
            column, front ref) of intervals i (the CoP `kind`: at nodes, or "Zm" at
            the midpoints of intervals `node`); one two-sided row where its rear and
            front edges are the same (the same sole, or measured soles)."""
            rc, rr, fc, fr = edges
            one = rc[i] == fc[i] if both else np.zeros(i.size, bool)
            for label, sel, lo, hi, edge in (
                    (name, one, True, True, rc),
                    (f"{name}_rear", ~one, True, False, rc),
                    (f"{name}_front", ~one, False, True, fc)):
                if not np.any(sel):
                    continue
                j = i[sel]
                k = con.add(label, kind, node[sel], 1.0, s_one,
                            lo=[(1.0, rr[j]), (heel, _P_ONE)] if lo else None,
                            hi=[(1.0, fr[j]), (toe, _P_ONE)] if hi else None)
                has = edge[j] >= 0
                con.feet(k + np.flatnonzero(has), edge[j][has], -1.0, s_one)

        # (17) the CoP at the intervals' ends and midpoints, in the interval's support
        # (the midpoints bound the cubic's sag between nodes) ...
        cop_rows("cop", ii, nodes, end)
        cop_rows("cop_mid", ii, ii, (rear_col, rear_ref, front_col, front_ref),
                 kind="Zm")
        # Where the midpoint rows are and whose interval each is (`midpoint_row_scale`).
        mids = [(start, node) for kind, node, *_, start in con.blocks
                if kind == _KIND["Zm"]]
        self.mid_rows = np.concatenate([start + np.arange(node.size)
                                        for start, node in mids])
        self.mid_interval = np.concatenate([node for _, node in mids])
        # ... and at their starts where the support changes (see MpcProblem.build):
        # not at the plan's start (the measured CoP), not at a foot-to-foot transfer,
        # not where the edge is the previous interval's at its end.
        transfer = np.zeros(n, bool)
        transfer[1:] = single[1:] & single[:-1] & ((cols[1:, 0] != cols[:-1, 0])
                                                   | ~same_x(cref[1:, 0], cref[:-1, 0]))
        starts = []
        for edge, ref, e_edge, e_ref in ((rear_col, rear_ref, end_rear_col, end_rear_ref),
                                         (front_col, front_ref, end_front_col,
                                          end_front_ref)):
            free = transfer.copy()
            free[1:] |= (edge[1:] == e_edge[:-1]) & same_x(ref[1:], e_ref[:-1])
            free[0] = True
            starts.append(~free)
        both = starts[0] & starts[1]
        cop_rows("cop_start", np.flatnonzero(both), np.flatnonzero(both),
                 (rear_col, rear_ref, front_col, front_ref))
        for name, only, lo in (("cop_start_rear", starts[0] & ~both, True),
                               ("cop_start_front", starts[1] & ~both, False)):
            i = np.flatnonzero(only)
            if i.size:
                edge = rear_col if lo else front_col
                k = con.add(name, "Z", i, 1.0, s_one,
                            lo=[(1.0, rear_ref[i]), (heel, _P_ONE)] if lo else None,
                            hi=None if lo else [(1.0, front_ref[i]), (toe, _P_ONE)])
                has = edge[i] >= 0
                con.feet(k + np.flatnonzero(has), edge[i][has], -1.0, s_one)
        after_step = ~single & ((cols[:, 0] >= 0) | (cols[:, 1] >= 0))
        if np.any(after_step):
            last = int(np.flatnonzero(after_step)[-1])
            k = con.add("feet_order", "zero", np.zeros(1, int), 1.0, s_one,
                        lo=[(1.0, rear_ref[last]), (-1.0, front_ref[last])])
            for c_, v_ in ((front_col[last], 1.0), (rear_col[last], -1.0)):
                if c_ >= 0:
                    con.feet(np.array([k]), np.array([c_]), v_, s_one)
        for name, js, p0 in (("landing_frozen", frozen, _P_FROZEN),
                             ("landing_fixed", fixed, p_fixed)):
            if js:
                at = [(1.0, p0 + np.arange(len(js)))]
                k = con.add(name, "zero", np.zeros(len(js), int), 1.0, s_one, lo=at, hi=at,
                            equality=True)
                con.feet(k + np.arange(len(js)), col[js], 1.0, s_one)
        # (13), (14) the trunk.
        if mpc.hip_strategy:
            con.add("trunk_angle", "th", nodes, 1.0, s_one, lo=[(b.theta_min_rad, _P_ONE)],
                    hi=[(b.theta_max_rad, _P_ONE)])
            con.add("hip_torque", "th2", nodes, b.trunk_inertia_kgm2, s_one,
                    lo=[(-b.hip_torque_max_Nm, _P_ONE)], hi=[(b.hip_torque_max_Nm, _P_ONE)])
        else:
            con.add("trunk_locked", "jt", ii, 1.0, s_one, lo=[(0.0, _P_ONE)],
                    hi=[(0.0, _P_ONE)], equality=True)
        # (15) the reach: grounded feet at the intervals' ends, landing feet at
        # their touch-down. On two measured soles the two rows of a node are one, with
        # the nearer bounds: lo from the foot ahead, hi from the one behind.
        level = on_ground[:, 1] & (cols[:, 0] < 0) & (cols[:, 1] < 0)
        ground = on_ground.copy()
        ground[level, 1] = False
        both = np.zeros_like(ground)
        both[level, 0] = True
        both = both[ground]
        r_node = np.repeat(nodes[:, None], 2, 1)[ground]
        r_col, r_lo = cols[ground], cref[ground]
        r_hi = r_lo.copy()
        r_lo[both] = _P_FOOT_X + (1 if left_behind else 0)
        r_hi[both] = _P_FOOT_X + (0 if left_behind else 1)
        td = [(k_, j) for j, k_ in enumerate(schedule.touchdown_node) if k_ >= 1]
        if td:
            r_node = np.concatenate([r_node, [k_ for k_, _ in td]])
            r_col = np.concatenate([r_col, col[[j for _, j in td]]])
            r_lo = np.concatenate([r_lo, np.full(len(td), _P_ZERO)])
            r_hi = np.concatenate([r_hi, np.full(len(td), _P_ZERO)])
        lmax = b.leg_reach_max_m
        k = con.add("leg_reach", "c", r_node, 1.0, s_one, lo=[(1.0, r_lo), (-lmax, _P_ONE)],
                    hi=[(1.0, r_hi), (lmax, _P_ONE)])
        has = r_col >= 0
        con.feet(k + np.flatnonzero(has), r_col[has], -1.0, s_one)
        # (16) the swing-foot acceleration. A point where x'' is zero whatever the
        # landings and the swing's start (for a swing from rest: lift-off, mid-swing,
        # touch-down) reads |0| <= amax, never binding: it is not built.
        if S:
            mp, amax = Pm.shape[0], b.swing_acceleration_max_mps2
            moving = np.array([steps[j].in_progress for j in swing])
            keep = builder._peak_reads_landings[None, :] | (
                moving[:, None] & builder._peak_reads_start[None, :])
            ss, mm = np.nonzero(keep)
            cc = (-1.0, p_peak + ss * mp + mm)
            k = con.add("swing_acceleration", "zero", np.zeros(ss.size, int), 1.0, s_one,
                        lo=[cc, (-amax, _P_ONE)], hi=[cc, (amax, _P_ONE)])
            self._step_feet(con, k, Pm, col[swing], prev[swing], s_pow, _PEAK_POWERS,
                            ss, mm)

        self.mr = res.count
        res_a, con_a = res.arrays(n), con.arrays(n)
        self.src, self.wcoef, self.widx = (np.concatenate([a, c]) for a, c in
                                           zip(res_a[:3], con_a[:3]))
        rf, cf = res_a[-1], con_a[-1]
        self.flin = np.concatenate([rf[0], cf[0] + self.mr]) * L.nx \
            + np.concatenate([rf[1], cf[1]])
        self.fcoef, self.fsidx = np.concatenate([rf[2], cf[2]]), np.concatenate([rf[3], cf[3]])
        # The constant terms coef * p[pidx] of the residuals' rows 0..mr-1, then the
        # constraints' lower bounds (mr + k) and upper bounds (mr + mc + k).
        mc = con.count
        rt, ct = res_a[3], con_a[3]
        # A residual's constant terms are its lower-bound ones: rows < mr.
        self.c_row = np.concatenate([rt[0], ct[0] + self.mr])
        self.c_pidx = np.concatenate([rt[1], ct[1]])
        self.c_coef = np.concatenate([rt[2], ct[2]])
        self.n_c = self.mr + 2 * mc
        self.lo_inf, self.hi_inf, self.sense = con_a[4], con_a[5], con_a[6]
        self.row_names = con.names
        self.rear_col = np.where(rear_col >= 0, rear_col, L.nx)
        self.front_col = np.where(front_col >= 0, front_col, L.nx)
        self.rear_ref, self.front_ref = rear_ref, front_ref

    def evaluate(self, g: GridMaps, dt: np.ndarray, state: MeasuredState,
                 schedule: Schedule) -> CondensedQp:
        """The QP of this pattern on the grid `g` (intervals `dt`, s) from `state`."""
        L, mr = self.layout, self.mr
        nj = 2 * L.n
        feet = np.asarray(state.feet, float)
        steps = schedule.steps
        wq = np.sqrt(dt / self.T)
        if self.swing:
            D = np.array([steps[j].touchdown_s - (0.0 if steps[j].in_progress
                                                  else steps[j].liftoff_s)
                          for j in self.swing])
            pw = D[:, None] ** _POWERS
            s = np.concatenate([wq, [1.0], pw.ravel()])
            x3 = feet[self.swing_foot] * self.swing_mask     # [p0, v0, a0] per swing
            tail: tuple = (((pw[:, _ENERGY_POWERS[:3]] * x3) @ self.energy_T).ravel(),
                           ((pw[:, _PEAK_POWERS[:3]] * x3) @ self.peak_T).ravel())
        else:
            s, tail = np.append(wq, 1.0), ()
        target = state.swing_target_m
        p = np.concatenate([[1.0, 0.0, feet[0, 0], feet[1, 0]],
                            [feet[f, 0] if target is None else target
                             for f in self.frozen_feet],
                            [steps[j].fixed_landing_m for j in self.fixed], *tail])
        wt = self.wcoef * s[self.widx]
        G = g.W.take(self.src, 0)
        rows = np.empty((wt.size, L.nx))
        np.multiply(G[:, :nj], wt[:, None], out=rows[:, :nj])
        rows[:, nj:] = 0.0
        free = (G[:, nj:] @ np.concatenate([state.com, state.trunk])) * wt
        np.put(rows, self.flin, self.fcoef * s[self.fsidx])
        c = np.bincount(self.c_row, self.c_coef * p[self.c_pidx], self.n_c)
        m = wt.size
        R, r = rows[:mr], free[:mr] + wt[:mr] * c[:mr]
        A = rows[mr:]
        lo, hi = c[mr:m] + self.lo_inf - free[mr:], c[m:] + self.hi_inf - free[mr:]
        scale = midpoint_row_scale(dt[self.mid_interval], self.T)
        A[self.mid_rows] *= scale[:, None]
        lo[self.mid_rows] *= scale
        hi[self.mid_rows] *= scale
        return CondensedQp(
            H=2.0 * (R.T @ R), f=2.0 * (R.T @ r), const=float(r @ r), A=A, l=lo, u=hi,
            sense=self.sense.copy(), R=R, r=r, schedule=schedule, state=state, layout=L,
            row_names=self.row_names,
            support=(self.rear_col, p[self.rear_ref] + self.heel, self.front_col,
                     p[self.front_ref] + self.toe))

    @staticmethod
    def _step_feet(rows: "_Rows", k: int, gmap: np.ndarray, col: np.ndarray,
                   prev: np.ndarray, s_pow: int, powers: np.ndarray,
                   ss: Optional[np.ndarray] = None, mm: Optional[np.ndarray] = None) -> None:
        """The landing terms gmap[m, 3] D_s^p3 F_j + gmap[m, 0] D_s^p0 F_prev (none
        where prev < 0) of rows k + i for the pairs (swing ss[i], point mm[i]); all
        pairs, swing by swing, when not given."""
        if ss is None or mm is None:
            ss = np.repeat(np.arange(col.size), gmap.shape[0])
            mm = np.tile(np.arange(gmap.shape[0]), col.size)
        idx = k + np.arange(ss.size)
        sidx = s_pow + _POWERS.size * ss
        rows.feet(idx, col[ss], gmap[mm, 3], sidx + powers[3])
        has = prev[ss] >= 0
        rows.feet(idx[has], prev[ss][has], gmap[mm[has], 0], sidx[has] + powers[0])


def _expand(values, sizes, dtype=float) -> np.ndarray:
    """The concatenation of `values`, each a number repeated to its size in `sizes` or
    an array of that size."""
    out = np.empty(int(np.sum(sizes)), dtype)
    start = 0
    for v, size in zip(values, sizes):
        out[start:start + size] = v
        start += size
    return out


def _ranges(starts, sizes) -> np.ndarray:
    """The concatenation of range(start, start + size) over `starts`, `sizes`."""
    sizes = np.asarray(sizes, int)
    offsets = np.cumsum(sizes) - sizes
    return np.repeat(np.asarray(starts, int) - offsets, sizes) + np.arange(sizes.sum())


class _Rows:
    """Rows of a pattern being laid out, block by block: a node quantity (a kind of
    `KINDS` at nodes), a weight wcoef s[widx], constant terms [(coef, p index)] (lo;
    for constraints also hi; None: infinite) and landing terms coef s[sidx] at
    (row, column), each (row, column) at most once. Numbers or arrays of the block's
    size, expanded together (`arrays`)."""

    def __init__(self):
        self.blocks, self.names, self.count = [], [], 0
        self.f = ([], [], [], [], [])   # landing terms: rows, size, columns, coef, sidx

    def add(self, name, kind, node, wcoef, widx, lo=(), hi=None, equality=False) -> int:
        """A block of rows, one per entry of `node`; returns its first row."""
        node = np.asarray(node, int)
        start = self.count
        self.blocks.append((_KIND[kind], node, wcoef, widx, lo, hi, equality, start))
        self.names.append((name, start, start + node.size))
        self.count += node.size
        return start

    def feet(self, rows, cols, coef, sidx) -> None:
        """Landing terms coef s[sidx] at (rows, cols)."""
        rows = np.asarray(rows, int).ravel()
        for out, v in zip(self.f, (rows, rows.size, cols, coef, sidx)):
            out.append(v)

    def arrays(self, n: int):
        """(src, wcoef, widx, (term rows, p indices, coefficients), lo_inf, hi_inf,
        sense, (feet rows, columns, coefficients, scale indices)) of the rows on a grid
        of n intervals; a constant term's row is k for a lower bound (or a residual) of
        row k, count + k for an upper bound."""
        m = self.count
        kinds, nodes, wcoefs, widxs, los, his, eqs, starts = zip(*self.blocks)
        sizes = [v.size for v in nodes]
        src = np.concatenate(nodes) + np.repeat(np.asarray(kinds) * (n + 1), sizes)
        wcoef = _expand(wcoefs, sizes)
        widx = _expand(widxs, sizes, int)
        lo_inf = np.repeat([-np.inf if v is None else 0.0 for v in los], sizes)
        hi_inf = np.repeat([np.inf if v is None else 0.0 for v in his], sizes)
        sense = np.repeat(np.array([EQUALITY if eq else 0 for eq in eqs], np.int32), sizes)
        # The bounds' constant terms coef * p[pidx], summed per (bound, row, pidx).
        which, size_, coefs, pidxs = [], [], [], []
        for w_, bounds in ((0, los), (1, his)):
            for k, size, bound in zip(starts, sizes, bounds):
                for coef, pidx in bound or ():
                    which.append(w_ * m + k)
                    size_.append(size)
                    coefs.append(coef)
                    pidxs.append(pidx)
        if which:
            terms = (_ranges(which, size_), _expand(pidxs, size_, int),
                     _expand(coefs, size_))
        else:
            terms = (np.zeros(0, int), np.zeros(0, int), np.zeros(0))
        rows, fsizes, cols, coef, sidx = self.f
        feet = (np.concatenate(rows), _expand(cols, fsizes, int),
                _expand(coef, fsizes), _expand(sidx, fsizes, int)) if rows else \
            (np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0, int))
        return src, wcoef, widx, terms, lo_inf, hi_inf, sense, feet
