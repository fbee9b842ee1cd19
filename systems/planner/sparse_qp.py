"""The MPC problem of section II as a QP, for one state and one contact schedule.

Decision variables (see `Layout`): the CoM and trunk states at the n + 1 nodes of the
horizon, the CoM and trunk jerks on its n intervals, and the landing x of the M scheduled
steps (F-bar of (19)). Keeping the node states as variables, tied by the dynamics as
equality rows, is the sparse twin of the condensed form (5)-(12): the same QP, with
S_p, U_p, ... eliminated by OSQP's factorisation rather than by us. Its KKT system is
banded, and OSQP solves it about ten times faster than the dense condensed one.

Cost (21), as a sum of squared residuals |R x + r0|^2 (each term weighted by its
interval's length dt_i / T, so that on the paper's uniform grid it is (21) exactly):

    1/a1^2 |C'|^2 + 1/a2^2 |Th'|^2 + 1/a3^2 |F''|^2 + 1/a4^2 |jc|^2 + 1/a5^2 |jt|^2
    + 1/a6^2 |Z - F|^2.

The swing-foot term |F''|^2 is (1/T) times the integral of the squared acceleration over
each whole swing (exact, by Gauss-Legendre quadrature of the quintic of section II-C),
not the acceleration at the horizon's samples: at the samples a rest-to-rest quintic has
zero acceleration at mid-swing and at landing, and the penalty would vanish. The 1/T
makes it the continuous limit of a sum over samples spaced T, like the other terms.

The QP is assembled as (row, column, value) triplets summed into the data arrays of a
sparsity pattern fixed per padded `Layout` (`QpPattern`, every entry any schedule can
fill): the solver's workspace is set up once with it, and each QP only changes values.

Constraints, at every node of the horizon:
    (13) theta_min <= theta <= theta_max,  (14) |j theta''| <= tau_max,
    (15) |c - f| <= l_max for every foot on the ground (and for a landing foot at its
         touch-down), (16) |f''| <= the bound, at PEAK_FRACTIONS of every swing,
    (17) the CoP inside the support: the stance foot's sole in single support, the
         hull of both soles in double support; also at every interval's midpoint, in
         its support, which bounds the cubic's sag between nodes. Each node's CoP lies in the supports
         of both intervals it joins (their intersection: the stance sole where a foot
         lifts off or lands), except at a foot-to-foot transfer, where a swing lands
         as the next lifts off and the two soles have nothing in common.

The CoP is continuous (c'' is: the jerk is piecewise constant), and the measured state
fixes it at the plan's start. A step from double support whose foot still carries it
there (`first_liftoff_waits`) lifts off one interval later: the schedule gets a weight
shift (`schedule.with_weight_shift`), the QP carries that schedule, and so does
the plan made from it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Optional

import numpy as np
import scipy.sparse as sp

from balance_mpc.models import quintic
from balance_mpc.models.lip_flywheel import cop_coefficients
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.planner.schedule import Schedule, with_weight_shift
from balance_mpc.systems.planner.supports import (LANDING_FREEZE_S,  # noqa: F401
                                                  UNLOADED_TOLERANCE_M, MeasuredState,
                                                  first_liftoff_waits, stance_foot_of,
                                                  supports)

_FOOT_REGULARISATION = 1e-4  # residual weight on step lengths: makes F-bar unique (m^-1)
_PADDING_REGULARISATION = 1e-3  # residual weight on padding variables (in no constraint)
class QpPattern:
    """The sparsity of every QP of one padded `Layout`: P's upper triangle and A.

    The entries any schedule can fill (`MpcProblem.structural_masks`), in CSC order (by
    column, then row), with a lookup from (row, column) to the entry's position in the
    data arrays. A QP of that layout is then its data arrays alone: OSQP's workspace is
    set up once with the pattern, and each QP is an update of values.

    Args:
        p_upper: (nx, nx) boolean mask of P's upper triangle (the diagonal included).
        a: (nc, nx) boolean mask of A.
    """

    def __init__(self, p_upper: np.ndarray, a: np.ndarray):
        self.nc, self.nx = a.shape
        self.p_rows, self.p_cols, self.p_indptr, self._p_index = self._csc(p_upper)
        self.a_rows, self.a_cols, self.a_indptr, self._a_index = self._csc(a)
        self.p_diagonal = self._p_index[np.arange(self.nx), np.arange(self.nx)]
        if np.any(self.p_diagonal < 0):
            raise AssertionError("the P pattern must hold the whole diagonal")

    @staticmethod
    def _csc(mask):
        # np.nonzero of the transpose lists entries by column, then row: CSC order.
        cols, rows = np.nonzero(mask.T)
        counts = np.bincount(cols, minlength=mask.shape[1])
        indptr = np.concatenate([[0], np.cumsum(counts)])
        index = np.full(mask.shape, -1, dtype=np.int64)
        index[rows, cols] = np.arange(rows.size)
        return rows, cols, indptr, index

    @property
    def p_nnz(self) -> int:
        return self.p_rows.size

    @property
    def a_nnz(self) -> int:
        return self.a_rows.size

    def a_data(self, rows, cols, values) -> np.ndarray:
        """A's data array from (row, column, value) triplets; repeated entries add."""
        pos = self._a_index[rows, cols]
        if pos.size and pos.min() < 0:
            raise AssertionError("a constraint entry outside the structural pattern")
        return np.bincount(pos, weights=values, minlength=self.a_nnz)

    def p_data(self, rows, cols, values) -> np.ndarray:
        """P's upper data array from upper-triangle triplets; repeated entries add."""
        pos = self._p_index[rows, cols]
        if pos.size and pos.min() < 0:
            raise AssertionError("a cost entry outside the structural pattern")
        return np.bincount(pos, weights=values, minlength=self.p_nnz)

    def csc_p(self, data: np.ndarray) -> sp.csc_matrix:
        """P's upper triangle as a CSC matrix."""
        return sp.csc_matrix((data, self.p_rows, self.p_indptr), shape=(self.nx, self.nx))

    def csc_a(self, data: np.ndarray) -> sp.csc_matrix:
        """A as a CSC matrix."""
        return sp.csc_matrix((data, self.a_rows, self.a_indptr), shape=(self.nc, self.nx))


@dataclass(eq=False)
class Qp:
    """min 1/2 x'Px + q'x + const  s.t.  l <= A x <= u, with everything to read it back.

    P and A are held as data arrays over the fixed `pattern` of their layout (`P_data`
    is P's upper triangle); `P`, `A` (dense), `P_csc`, `A_csc` and `R` are views built
    on first use.

    Attributes:
        P_data, q, const: cost; (1/2 x'Px + q'x + const) equals the cost (21).
        A_data, l, u: constraints.
        pattern: the sparsity pattern of P's upper triangle and of A.
        schedule: the schedule it was built for.
        layout: where each quantity sits in x.
        state: the measured state.
        row_names: a label per constraint row group, [(name, start, stop)].
        x_scale: typical magnitudes of the variables, for the solver: jerks ~ 1 / T^2.
        residual: (rows, cols, values, r0) of the residual form, cost = |R x + r0|^2.
        support: (rear column, rear offset, front column, front offset) (n,) each: the
            CoP's support on each interval is x[column] plus the offset, the sole's
            heel and toe included (a measured foot's column is nx, read as 0).
    """

    P_data: np.ndarray
    q: np.ndarray
    const: float
    A_data: np.ndarray
    l: np.ndarray
    u: np.ndarray
    pattern: QpPattern
    schedule: Schedule
    layout: "Layout"
    state: MeasuredState
    row_names: list
    x_scale: np.ndarray
    residual: tuple
    support: tuple

    @functools.cached_property
    def P_csc(self) -> sp.csc_matrix:
        """P's upper triangle (CSC)."""
        return self.pattern.csc_p(self.P_data)

    @functools.cached_property
    def A_csc(self) -> sp.csc_matrix:
        return self.pattern.csc_a(self.A_data)

    @functools.cached_property
    def P(self) -> np.ndarray:
        """P, dense and symmetric."""
        U = self.P_csc.toarray()
        return U + np.triu(U, 1).T

    @functools.cached_property
    def A(self) -> np.ndarray:
        """A, dense."""
        return self.A_csc.toarray()

    @functools.cached_property
    def R(self) -> sp.csr_matrix:
        rows, cols, vals, r0 = self.residual
        return sp.csr_matrix((vals, (rows, cols)), shape=(r0.size, self.num_variables))

    @property
    def r0(self) -> np.ndarray:
        return self.residual[3]

    def exact_csc(self):
        """(P's upper triangle, A) as CSC matrices of this schedule's own entries (the
        layout's pattern without the entries this schedule leaves zero): a sparse
        solver's factorisation then grows with the horizon, not with its square."""
        P, A = self.P_csc.copy(), self.A_csc.copy()
        P.eliminate_zeros()
        A.eliminate_zeros()
        return P, A

    def jerks(self, x: np.ndarray):
        """(CoM jerks, trunk jerks) (n,) each (m/s^3, rad/s^3)."""
        i = np.arange(self.schedule.n)
        return x[self.layout.jerk(i, 0)], x[self.layout.jerk(i, 1)]

    def support_bounds(self, x: np.ndarray):
        """(rear, front) (n,) edges of the CoP's support on each interval at x (m)."""
        rc, ro, fc, fo = self.support
        xx = np.append(x, 0.0)   # column nx reads the 0 appended
        return xx[rc] + ro, xx[fc] + fo

    @property
    def num_variables(self) -> int:
        return self.pattern.nx

    @property
    def num_constraints(self) -> int:
        return self.pattern.nc

    def cost(self, x: np.ndarray) -> float:
        """|R x + r0|^2: the cost (21) at x, from the residuals (no cancellation)."""
        rows, cols, vals, r0 = self.residual
        res = np.bincount(rows, weights=vals * x[cols], minlength=r0.size) + r0
        return float(res @ res)

    def constraint_values(self, x: np.ndarray) -> np.ndarray:
        """A x."""
        pat = self.pattern
        return np.bincount(pat.a_rows, weights=self.A_data * x[pat.a_cols],
                           minlength=pat.nc)

    def max_violation(self, x: np.ndarray) -> float:
        """The largest violation of l <= A x <= u at x (physical units)."""
        ax = self.constraint_values(x)
        return float(max(0.0, np.max(self.l - ax), np.max(ax - self.u)))


class Layout:
    """Where each quantity sits in the decision vector of a QP.

    x = [X (n_max + 1 nodes x 6: c, c', c'', theta, theta', theta''), U (n_max x 2: CoM
    jerk, trunk jerk), F (M_max landing positions)]: blocks at fixed offsets, sized for
    the largest schedule the MPC parameters allow. A schedule uses the first n + 1
    nodes, n intervals and M steps; the rest are padding (lightly regularised, in no
    constraint), so that every QP of a gait has one shape and one warm workspace.
    """

    def __init__(self, n: int, M: int, n_max: Optional[int] = None,
                 M_max: Optional[int] = None):
        self.n, self.M = n, M
        self.n_max = n if n_max is None else max(n, n_max)
        self.M_max = M if M_max is None else max(M, M_max)
        self.nx = 6 * (self.n_max + 1) + 2 * self.n_max + self.M_max

    def state(self, node, k):
        return 6 * np.asarray(node) + k

    def jerk(self, interval, k):
        return 6 * (self.n_max + 1) + 2 * np.asarray(interval) + k

    def foot(self, j):
        return 6 * (self.n_max + 1) + 2 * self.n_max + np.asarray(j)

    def unused(self) -> np.ndarray:
        """Indices of the padding variables."""
        used = np.zeros(self.nx, bool)
        used[:6 * (self.n + 1)] = True
        used[self.jerk(0, 0):self.jerk(self.n, 0)] = True
        used[self.foot(0):self.foot(self.M)] = True
        return np.nonzero(~used)[0]


class MpcProblem:
    """Builds the QP of section II for a state and a schedule (plain Python, no Drake).

    Args:
        body: the body (Table I and the stated extras).
        weights: alpha_1..alpha_6.
        mpc: horizon, period and the gait options.
    """

    def __init__(self, body: BodyParameters, weights: CostWeights, mpc: MpcParameters):
        self.body = body
        self.weights = weights
        self.mpc = mpc
        # The largest schedule: steps that fit in the horizon at the shortest duration
        # (plus the one in progress and one crossing the end), each adding a node at
        # its touch-down and one at its lift-off.
        H = mpc.horizon_intervals * mpc.period_s
        self.max_steps = int(np.ceil(H / mpc.min_step_duration_s)) + 2
        self.max_intervals = mpc.horizon_intervals + 2 * self.max_steps
        # Row blocks and patterns per padded layout (see row_layout, shape).
        self._shapes: dict = {}
        self._index_cache: dict = {}
        # The swing maps' value at D = 1 s; their columns scale as [D^-2, D^-1, 1, D^-2]
        # (x'' of a quintic over p0, v0, a0, pf: dimensional analysis), so one
        # evaluation serves every duration.
        self._peak_map_1s = quintic.acceleration_map(quintic.PEAK_FRACTIONS, 1.0)
        self._energy_map_1s = quintic.acceleration_energy_map(1.0)

    @staticmethod
    def row_layout(n: int, M: int):
        """Fixed row blocks for up to n intervals and M steps: ({name: (start, size)},
        total rows). Rows: initial 6, dynamics 6 n, CoP at the intervals' ends 2 n,
        starts 2 n and midpoints 2 n, trunk 2 n, reach 2 n + M,
        swing bound |PEAK_FRACTIONS| M, frozen and fixed landing 2, feet order 1."""
        blocks = (("initial_state", 6), ("dynamics", 6 * n), ("cop_rear", n),
                  ("cop_front", n), ("cop_rear_start", n), ("cop_front_start", n),
                  ("cop_rear_mid", n), ("cop_front_mid", n),
                  ("trunk_angle", n), ("hip_torque", n),
                  ("leg_reach", 2 * n + M),
                  ("swing_acceleration", len(quintic.PEAK_FRACTIONS) * M),
                  ("landing_frozen", 1), ("landing_fixed", 1), ("feet_order", 1))
        layout, start = {}, 0
        for name, size in blocks:
            layout[name] = (start, size)
            start += size
        layout["trunk_locked"] = layout["trunk_angle"]
        return layout, start

    def structural_masks(self, n: Optional[int] = None, M: Optional[int] = None):
        """Boolean masks (P upper triangle, A) of every entry any schedule can fill.

        Args:
            n, M: the padded interval and step counts (default: the largest schedule the
                MPC parameters allow).

        A workspace set up with them never needs a new factorisation pattern: each tick
        is an update of values only.
        """
        if n is None or M is None:
            n, M = self.max_intervals, self.max_steps
        off, max_rows = self.row_layout(n, M)
        L = Layout(n, M, n, M)
        A = np.zeros((max_rows, L.nx), bool)
        feet = L.foot(np.arange(M))
        o, _ = off["initial_state"]
        A[o + np.arange(6), L.state(0, np.arange(6))] = True
        o, _ = off["dynamics"]
        for i in range(n):
            for axis in (0, 1):
                r = o + 6 * i + 3 * axis + np.arange(3)
                cols = np.concatenate([L.state(i, 3 * axis + np.arange(3)),
                                       L.state(i + 1, 3 * axis + np.arange(3)),
                                       [L.jerk(i, axis)]])
                A[np.ix_(r, cols)] = True
        for name in ("cop_rear", "cop_front"):
            o, _ = off[name]
            for i in range(n):
                A[o + i, L.state(i + 1, np.array([0, 2, 5]))] = True
                A[o + i, feet] = True
        for name in ("cop_rear_start", "cop_front_start"):
            o, _ = off[name]
            for i in range(n):
                A[o + i, L.state(i, np.array([0, 2, 5]))] = True
                A[o + i, feet] = True
        for name in ("cop_rear_mid", "cop_front_mid"):
            o, _ = off[name]
            for i in range(n):
                A[o + i, L.state(np.array([i, i + 1])[:, None], np.array([0, 2, 5]))] = True
                A[o + i, feet] = True
        o, _ = off["trunk_angle"]
        for i in range(n):
            A[o + i, [L.state(i + 1, 3), L.jerk(i, 1)]] = True
        o, _ = off["hip_torque"]
        A[o + np.arange(n), L.state(np.arange(1, n + 1), 5)] = True
        o, k = off["leg_reach"]
        rows = o + np.arange(k)
        A[np.ix_(rows, L.state(np.arange(n + 1), 0))] = True
        A[np.ix_(rows, feet)] = True
        for name in ("swing_acceleration", "landing_frozen", "landing_fixed", "feet_order"):
            o, k = off[name]
            A[np.ix_(o + np.arange(k), feet)] = True
        R = np.zeros((n + 2, L.nx), bool)
        for i in range(n):
            R[i, L.state(i + 1, np.array([0, 2, 5]))] = True
            R[i, feet] = True
        R[n, feet] = True
        Rs = sp.csr_matrix(R.astype(float))   # R'R's pattern, by a sparse product
        P = (Rs.T @ Rs).toarray() > 0
        P[np.diag_indices(L.nx)] = True
        return np.triu(P), A

    def _indices(self, L: "Layout") -> dict:
        """The index arrays of the QP of layout L that depend only on its shape (n
        intervals among n_max, M steps among M_max), computed once per shape."""
        key = (L.n, L.M, L.n_max, L.M_max)
        found = self._index_cache.get(key)
        if found is not None:
            return found
        n = L.n
        ii, nodes = np.arange(n), np.arange(1, n + 1)
        # Dynamics rows 6i + 3 axis + (0, 1, 2): the columns of each coefficient, in
        # the order of `_dynamics_values`.
        rows, cols = [], []
        for axis in (0, 1):
            r = 6 * ii + 3 * axis
            p, v, a = (L.state(ii, 3 * axis + k) for k in range(3))
            pn, vn, an = (L.state(ii + 1, 3 * axis + k) for k in range(3))
            u = L.jerk(ii, axis)
            for rr, cc in ((r, (pn, p, v, a, u)), (r + 1, (vn, v, a, u)),
                           (r + 2, (an, a, u))):
                rows += [rr] * len(cc)
                cols += list(cc)
        z_cols = np.stack([L.state(nodes, 0), L.state(nodes, 2), L.state(nodes, 5)], 1)
        unused = L.unused()
        x_scale = np.ones(L.nx)
        for k, mag in ((2, 10.0), (5, 10.0), (4, 3.0)):
            x_scale[L.state(np.arange(n + 1), k)] = mag
        found = self._index_cache[key] = dict(
            ii=ii, nodes=nodes, dyn_rows=np.concatenate(rows),
            dyn_cols=np.concatenate(cols), z_cols=z_cols,
            z_rows=np.repeat(ii, 3), unused=unused,
            single_cols=np.concatenate([L.state(nodes, 1), L.state(nodes, 4),
                                        L.jerk(ii, 0), L.jerk(ii, 1), unused]),
            x_scale=x_scale, jerks=slice(int(L.jerk(0, 0)), int(L.jerk(n, 0))))
        return found

    @staticmethod
    def _dynamics_values(dt: np.ndarray) -> np.ndarray:
        """The coefficients of X_{i+1} - A(dt_i) X_i - B(dt_i) u_i = 0 (`transition`),
        in the column order of `_indices`' dyn_cols."""
        one = np.ones_like(dt)
        d1, d2, d3 = dt, dt * dt / 2, dt ** 3 / 6
        axis = [one, -one, -d1, -d2, -d3, one, -one, -d1, -d2, one, -one, -d1]
        return np.concatenate(axis + axis)

    def shape(self, n_max: int, M_max: int):
        """(row blocks, row count, QpPattern) of the padded layout (n_max, M_max),
        computed once per layout."""
        key = (n_max, M_max)
        if key not in self._shapes:
            blocks, rows = self.row_layout(n_max, M_max)
            self._shapes[key] = (blocks, rows,
                                 QpPattern(*self.structural_masks(n_max, M_max)))
        return self._shapes[key]

    def first_liftoff_waits(self, state: MeasuredState, schedule: Schedule) -> bool:
        """`supports.first_liftoff_waits` for this problem's body."""
        return first_liftoff_waits(self.body, state, schedule)

    supports = staticmethod(supports)

    def build(self, state: MeasuredState, schedule: Schedule) -> Qp:
        """The QP for `state` under `schedule` (sparse form: node states are variables).

        The constraints and the cost residuals are gathered as (row, column, value)
        triplets and summed into the data arrays of the layout's fixed pattern
        (`_Rows`); the cost's P = 2 R'R is summed over the pairs of entries of each
        residual row (`_cost`). One function per concept: the dynamics, the supports,
        the steps, the cost, the CoP, the trunk, the reach, the swing bound.
        """
        if self.first_liftoff_waits(state, schedule):
            schedule = with_weight_shift(schedule)
        n, M = schedule.n, len(schedule.steps)
        L = Layout(n, M, self.max_intervals, self.max_steps)
        # A schedule larger than the padded shape (e.g. Fig 1's steps shorter than
        # min_step_duration_s) gets a layout, and so a workspace, of its own size.
        row_blocks, max_rows, pattern = self.shape(L.n_max, L.M_max)
        dt = schedule.dt
        ix = self._indices(L)
        rows = _Rows(row_blocks, max_rows)
        self._dynamics_rows(rows, ix, state, dt)
        sup = self._support(schedule, state, L, ix)
        steps = self._steps(rows, schedule, state, L)
        P_data, q, const, residual = self._cost(pattern, ix, L, sup, steps, dt)
        self._cop_rows(rows, ix, L, sup, dt)
        for j, s in enumerate(schedule.steps):
            if s.fixed_landing_m is not None:
                rows.add("landing_fixed", 1, [0], [int(L.foot(j))], 1.0,
                         s.fixed_landing_m, s.fixed_landing_m)
        self._trunk_rows(rows, ix, L)
        self._reach_rows(rows, ix, L, sup, schedule)
        if steps.swing is not None:
            self._swing_rows(rows, steps.swing)
        x_scale = ix["x_scale"].copy()
        x_scale[ix["jerks"]] = 1.0 / dt.mean() ** 2
        b = self.body
        support = (np.where(sup.rear_col >= 0, sup.rear_col, L.nx),
                   sup.rear_c + b.heel_from_ankle_m,
                   np.where(sup.front_col >= 0, sup.front_col, L.nx),
                   sup.front_c + b.toe_from_ankle_m)
        return Qp(P_data=P_data, q=q, const=const, A_data=rows.a_data(pattern),
                  l=rows.lo, u=rows.hi, pattern=pattern, schedule=schedule, layout=L,
                  state=state, row_names=rows.names, x_scale=x_scale, residual=residual,
                  support=support)

    @staticmethod
    def _dynamics_rows(rows: "_Rows", ix: dict, state: MeasuredState,
                       dt: np.ndarray) -> None:
        """The initial state and the dynamics X_{i+1} = A(dt_i) X_i + B(dt_i) u_i, per
        axis (rows 6 i + 3 axis + (0, 1, 2) for interval i, A and B of `transition`)."""
        x0 = np.concatenate([np.asarray(state.com, float), np.asarray(state.trunk, float)])
        rows.add("initial_state", 6, np.arange(6), np.arange(6), 1.0, x0, x0)
        rows.add("dynamics", 6 * dt.size, ix["dyn_rows"], ix["dyn_cols"],
                 MpcProblem._dynamics_values(dt), 0.0, 0.0)

    def _support(self, schedule: Schedule, state: MeasuredState, L: "Layout",
                 ix: dict) -> "_Support":
        """The support of each interval (`supports`): its edges, the feet on the
        ground and their weight in its centre, and the feet to keep in order."""
        ii = ix["ii"]
        cols, consts, single, rear, front = self.supports(schedule, state, L)
        # Feet on the ground, per interval: both slots in double support, slot 0 alone
        # in single support; with their weight in the support's centre.
        on_ground = np.stack([np.ones(ii.size, bool), ~single], 1)
        share = np.where(on_ground, 1.0 / on_ground.sum(1, keepdims=True), 0.0)
        return _Support(cols, consts, single, cols[ii, rear], consts[ii, rear],
                        cols[ii, front], consts[ii, front], on_ground, share,
                        np.sum(share * (consts + self.body.sole_center_from_ankle_m), 1))

    def _steps(self, rows: "_Rows", schedule: Schedule, state: MeasuredState,
               L: "Layout") -> "_Steps":
        """Per step: its column, its previous step's (or -1), the swing's start p0, v0,
        a0 (the previous step's landing enters through its column) and the duration
        D; the frozen landing's row; and the swings with a cost and a bound (16)."""
        w = self.weights
        steps = []
        swings = []       # indices into steps of the swings with a cost and a bound
        for j, s in enumerate(schedule.steps):
            col, prev = int(L.foot(j)), -1
            if s.in_progress:
                p0c = float(state.feet[s.foot, 0])
                v0, a0 = float(state.feet[s.foot, 1]), float(state.feet[s.foot, 2])
                D = s.touchdown_s
            else:
                if s.previous_step is None:
                    p0c = float(state.feet[s.foot, 0])
                else:
                    prev, p0c = int(L.foot(s.previous_step)), 0.0
                v0 = a0 = 0.0
                D = s.touchdown_s - s.liftoff_s
            steps.append((col, prev, p0c, v0, a0, D))
            if s.in_progress and D < LANDING_FREEZE_S + 1e-9:
                target = state.swing_target_m if state.swing_target_m is not None \
                    else float(state.feet[s.foot, 0])
                rows.add("landing_frozen", 1, [0], [col], 1.0, target, target)
            elif w.alpha3 is not None:
                swings.append(j)
        if not steps:
            return _Steps(None, None)
        arrays = tuple(np.array(x) for x in zip(*steps))
        if not swings:
            return _Steps(arrays, None)
        sw = np.array(swings)
        s_col, s_prev, s_p0c, s_v0, s_a0, s_D = (x[sw] for x in arrays)
        Dc = s_D[:, None, None]
        g = self._peak_map_1s * np.concatenate(
            [Dc ** -2, Dc ** -1, np.ones_like(Dc), Dc ** -2], 2)
        bound = (s_col, s_prev, g[:, :, 0], g[:, :, 3],
                 g[:, :, 0] * s_p0c[:, None] + g[:, :, 1] * s_v0[:, None]
                 + g[:, :, 2] * s_a0[:, None])
        return _Steps(arrays, bound, sw)

    def _cost(self, pattern: QpPattern, ix: dict, L: "Layout", sup: "_Support",
              steps: "_Steps", dt: np.ndarray):
        """The cost (21) as residuals: (P_data, q, const, residual), P = 2 R'R.

        Rows of one entry (a weight on one variable), and rows of up to five entries
        (padded with zero weights on the row's first column): the CoP from the
        support's centre, the step lengths (tiny: keeps F-bar unique without alpha3)
        and the cost over each whole swing."""
        w, T = self.weights, self.mpc.period_s
        kc, kt = cop_coefficients(self.body)
        wq = np.sqrt(dt / T)
        s_cols = ix["single_cols"]
        s_vals = np.concatenate([wq / w.alpha1, wq / w.alpha2, wq / w.alpha4,
                                 wq / w.alpha5,
                                 np.full(ix["unused"].size, _PADDING_REGULARISATION)])
        z6 = wq / w.alpha6
        z_cols, cols = ix["z_cols"], sup.cols
        m_cols = [np.concatenate([z_cols, np.where(cols >= 0, cols, z_cols[:, :1])], 1)]
        m_vals = [np.concatenate([z6[:, None] * np.array([1.0, -kc, -kt]),
                                  np.where(cols >= 0, -z6[:, None] * sup.share, 0.0)], 1)]
        m_r0 = [-z6 * sup.s_mid]
        if steps.arrays is not None:
            s_col, s_prev, s_p0c, s_v0, s_a0, s_D = steps.arrays
            eps = np.full((s_col.size, 1), _FOOT_REGULARISATION)
            c, v = _step_rows(s_col, s_prev, eps, -eps)
            m_cols.append(c)
            m_vals.append(v)
            m_r0.append(-_FOOT_REGULARISATION * s_p0c)
            if steps.swings is not None:
                sw = steps.swings
                s_col, s_prev, s_p0c = s_col[sw], s_prev[sw], s_p0c[sw]
                s_v0, s_a0, Dc = s_v0[sw], s_a0[sw], s_D[sw][:, None, None]
                g = self._energy_map_1s * np.concatenate(
                    [Dc ** -1.5, Dc ** -0.5, Dc ** 0.5, Dc ** -1.5], 2)
                scale = 1.0 / (w.alpha3 * np.sqrt(T))
                c, v = _step_rows(s_col, s_prev, scale * g[:, :, 3], scale * g[:, :, 0])
                m_cols.append(c)
                m_vals.append(v)
                m_r0.append((scale * (g[:, :, 0] * s_p0c[:, None] + g[:, :, 1] * s_v0[:, None]
                                      + g[:, :, 2] * s_a0[:, None])).ravel())
        mc, mv = np.concatenate(m_cols), np.concatenate(m_vals)
        mr0 = np.concatenate(m_r0)
        # P = 2 R'R: one-entry rows fill the diagonal; the others every pair (k, l) of
        # their entries with col_k <= col_l (the upper triangle; k = l the diagonal).
        ci, cj = mc[:, :, None], mc[:, None, :]
        upper = ci <= cj
        vv = 2.0 * mv[:, :, None] * mv[:, None, :]
        p_rows = np.concatenate([s_cols, np.broadcast_to(ci, upper.shape)[upper]])
        p_cols = np.concatenate([s_cols, np.broadcast_to(cj, upper.shape)[upper]])
        P_data = pattern.p_data(p_rows, p_cols,
                                np.concatenate([2.0 * s_vals ** 2, vv[upper]]))
        # q = 2 R'r0 (the one-entry rows have r0 = 0), const = |r0|^2.
        q = np.bincount(mc.ravel(), weights=(2.0 * mv * mr0[:, None]).ravel(),
                        minlength=L.nx)
        n_s = s_cols.size
        residual = (np.concatenate([np.arange(n_s),
                                    n_s + np.repeat(np.arange(mr0.size), 5)]),
                    np.concatenate([s_cols, mc.ravel()]),
                    np.concatenate([s_vals, mv.ravel()]),
                    np.concatenate([np.zeros(n_s), mr0]))
        return P_data, q, float(mr0 @ mr0), residual

    def _cop_rows(self, rows: "_Rows", ix: dict, L: "Layout", sup: "_Support",
                  dt: np.ndarray) -> None:
        """(17) the CoP (8), z = c - kc c'' - kt theta'', in the support polygon at the
        intervals' ends (Z - rear >= heel, Z - front <= toe), at their midpoints and at
        their starts where the support changes; and the feet kept in order after a
        last step.

        The midpoint rows bound the cubic's sag between nodes. Under constant jerks z
        is a cubic on each interval with z'' = c'' (c = theta = 0), and a
        cubic's midpoint is the mean of its ends less dt^2 / 8 times the mean of its
        second derivatives: z_mid = (z_i + z_{i+1}) / 2 - dt_i^2 / 16 (c''_i + c''_{i+1}).

        At a start where the support changes, each node lies in the supports of both
        intervals it joins (their intersection), so that a foot lifting off at a node
        carries no CoP there; at a lift-off from double support that intersection is
        the stance sole, so the double support's end rows are the stance sole's (the
        rows at the start of the single support would repeat them with the other side
        of the bound). The first interval's start is the measured CoP, which no
        row can move (`first_liftoff_waits` keeps a step from lifting a loaded foot
        there). A foot-to-foot transfer at a node (a swing landing as the next lifts
        off, with no double support between) has no common support: there the CoP is
        constrained at the ends of intervals only, as in the paper. A start row whose
        edge is the last interval's would repeat that interval's end row (a duplicate,
        which OSQP's polishing does not survive), and is left out.
        """
        b = self.body
        kc, kt = cop_coefficients(b)
        heel, toe = b.heel_from_ankle_m, b.toe_from_ankle_m
        ii, z_cols, z_rows = ix["ii"], ix["z_cols"], ix["z_rows"]
        n = ii.size
        z_vals = np.array([1.0, -kc, -kt])
        cols, consts, single = sup.cols, sup.consts, sup.single
        # At a lift-off node (a double support ending on one of its feet) the double
        # support's end rows are the next interval's: the CoP lies on the stance sole.
        liftoff = np.flatnonzero(~single[:-1] & single[1:])
        end = [a.copy() for a in (sup.rear_col, sup.rear_c, sup.front_col, sup.front_c)]
        for a, b_ in zip(end, (sup.rear_col, sup.rear_c, sup.front_col, sup.front_c)):
            a[liftoff] = b_[liftoff + 1]
        end_rear_col, end_rear_c, end_front_col, end_front_c = end
        for name, edge, lo, hi in (("cop_rear", end_rear_col, end_rear_c + heel, np.inf),
                                   ("cop_front", end_front_col, -np.inf,
                                    end_front_c + toe)):
            has = edge >= 0
            rows.add(name, n, np.concatenate([z_rows, ii[has]]),
                     np.concatenate([z_cols.ravel(), edge[has]]),
                     np.concatenate([np.tile(z_vals, n), -np.ones(int(has.sum()))]),
                     lo, hi)
        transfer = np.zeros(n, bool)   # interval i starts with a transfer
        transfer[1:] = single[1:] & single[:-1] & ((cols[1:, 0] != cols[:-1, 0])
                                                   | (consts[1:, 0] != consts[:-1, 0]))
        z_start_cols = L.state(np.repeat(ii, 3), np.tile([0, 2, 5], n))
        for name, edge, edge_c, e_edge, e_c, lo, hi in (
                ("cop_rear_start", sup.rear_col, sup.rear_c, end_rear_col, end_rear_c,
                 sup.rear_c + heel, np.inf),
                ("cop_front_start", sup.front_col, sup.front_c, end_front_col,
                 end_front_c, -np.inf, sup.front_c + toe)):
            free = transfer.copy()
            free[1:] |= (edge[1:] == e_edge[:-1]) & (edge_c[1:] == e_c[:-1])
            free[0] = True
            keep = ~free[z_rows]
            has = (edge >= 0) & ~free
            rows.add(name, n, np.concatenate([z_rows[keep], ii[has]]),
                     np.concatenate([z_start_cols[keep], edge[has]]),
                     np.concatenate([np.tile(z_vals, n)[keep], -np.ones(int(has.sum()))]),
                     np.where(free, -np.inf, lo), np.where(free, np.inf, hi))
        # The CoP is a cubic on each interval with z'' = c'': its midpoint is
        # (z_i + z_{i+1}) / 2 - dt_i^2 / 16 (c''_i + c''_{i+1}), over node states only.
        q = dt ** 2 / 16.0
        m_cols = np.concatenate([L.state(np.repeat(ii, 3), np.tile([0, 2, 5], n)),
                                 L.state(np.repeat(ii + 1, 3), np.tile([0, 2, 5], n))])
        m_vals = np.concatenate([np.stack([np.full(n, 0.5), -0.5 * kc - q,
                                           np.full(n, -0.5 * kt)], 1).ravel()] * 2)
        m_rows = np.concatenate([np.repeat(ii, 3)] * 2)
        for name, edge, lo, hi in (("cop_rear_mid", sup.rear_col, sup.rear_c + heel,
                                    np.inf),
                                   ("cop_front_mid", sup.front_col, -np.inf,
                                    sup.front_c + toe)):
            has = edge >= 0
            rows.add(name, n, np.concatenate([m_rows, ii[has]]),
                     np.concatenate([m_cols, edge[has]]),
                     np.concatenate([m_vals, -np.ones(int(has.sum()))]), lo, hi)
        after_step = ~single & ((cols[:, 0] >= 0) | (cols[:, 1] >= 0))
        if np.any(after_step):
            i = int(np.flatnonzero(after_step)[-1])
            (fcol, fc), (rcol, rc_) = ((int(sup.front_col[i]), float(sup.front_c[i])),
                                       (int(sup.rear_col[i]), float(sup.rear_c[i])))
            entries = [(c_, v_) for c_, v_ in ((fcol, 1.0), (rcol, -1.0)) if c_ >= 0]
            rows.add("feet_order", 1, np.zeros(len(entries), int),
                     [c_ for c_, _ in entries], np.array([v_ for _, v_ in entries]),
                     rc_ - fc, np.inf)

    def _trunk_rows(self, rows: "_Rows", ix: dict, L: "Layout") -> None:
        """(13) and (14) the trunk's angle and hip torque, or a locked trunk."""
        b, ii, nodes = self.body, ix["ii"], ix["nodes"]
        n = ii.size
        if self.mpc.hip_strategy:
            rows.add("trunk_angle", n, ii, L.state(nodes, 3), 1.0, b.theta_min_rad,
                     b.theta_max_rad)
            rows.add("hip_torque", n, ii, L.state(nodes, 5), b.trunk_inertia_kgm2,
                     -b.hip_torque_max_Nm, b.hip_torque_max_Nm)
        else:
            rows.add("trunk_locked", n, ii, L.jerk(ii, 1), 1.0, 0.0, 0.0)

    def _reach_rows(self, rows: "_Rows", ix: dict, L: "Layout", sup: "_Support",
                    schedule: Schedule) -> None:
        """(15) the leg reach, for feet on the ground and for landing feet at their
        touch-down."""
        r_node = [np.repeat(ix["nodes"][:, None], 2, 1)[sup.on_ground]]
        r_col, r_c = [sup.cols[sup.on_ground]], [sup.consts[sup.on_ground]]
        for j, k in enumerate(schedule.touchdown_node):
            if k >= 1:
                r_node.append([k])
                r_col.append([int(L.foot(j))])
                r_c.append([0.0])
        reach_nodes, reach_cols = np.concatenate(r_node), np.concatenate(r_col)
        rc = np.concatenate(r_c)
        k = reach_nodes.size
        has = reach_cols >= 0
        lmax = self.body.leg_reach_max_m
        rows.add("leg_reach", k, np.concatenate([np.arange(k), np.flatnonzero(has)]),
                 np.concatenate([L.state(reach_nodes, 0), reach_cols[has]]),
                 np.concatenate([np.ones(k), -np.ones(int(has.sum()))]),
                 rc - lmax, rc + lmax)

    def _swing_rows(self, rows: "_Rows", bound: tuple) -> None:
        """(16) the swing-foot acceleration at PEAK_FRACTIONS of each swing."""
        amax = self.body.swing_acceleration_max_mps2
        s_col, s_prev, g0, g3, cc = bound
        nf = g0.shape[1]
        r = np.arange(s_col.size * nf)
        has = np.repeat(s_prev >= 0, nf)
        cc = cc.ravel()
        rows.add("swing_acceleration", cc.size, np.concatenate([r, r[has]]),
                 np.concatenate([np.repeat(s_col, nf), np.repeat(s_prev, nf)[has]]),
                 np.concatenate([g3.ravel(), g0.ravel()[has]]), -amax - cc, amax - cc)


@dataclass
class _Support:
    """The supports of a schedule's intervals (`supports`, `MpcProblem._support`):
    columns and constants of the feet (n, 2), single support, the rear and front
    edges' columns and constants, the feet on the ground, their share of the
    support's centre and that centre s_mid (m)."""

    cols: np.ndarray
    consts: np.ndarray
    single: np.ndarray
    rear_col: np.ndarray
    rear_c: np.ndarray
    front_col: np.ndarray
    front_c: np.ndarray
    on_ground: np.ndarray
    share: np.ndarray
    s_mid: np.ndarray


@dataclass
class _Steps:
    """The steps of a schedule (`MpcProblem._steps`): (column, previous column, p0,
    v0, a0, D) arrays or None without steps; the swing bound's (column, previous
    column, maps of p0 and of the landing, free acceleration) or None; the indices of
    the swings with a cost."""

    arrays: Optional[tuple]
    swing: Optional[tuple]
    swings: Optional[np.ndarray] = None


class _Rows:
    """The constraint rows of one QP in their layout's fixed blocks: (row, column,
    value) triplets and the bounds; unused rows of a block stay free.

    Args:
        blocks: {name: (first row, size)} (`MpcProblem.row_layout`).
        count: the layout's row count.
    """

    def __init__(self, blocks: dict, count: int):
        self.blocks = blocks
        self.lo, self.hi = np.full(count, -np.inf), np.full(count, np.inf)
        self.names: list = []
        self.ar: list = []
        self.ac: list = []
        self.av: list = []

    def add(self, name, k, rows, cols, vals, lo, hi) -> None:
        """k rows in their block; the entries are (block row, column, value), rows and
        columns as arrays, vals an array or one value for all."""
        start, size = self.blocks[name]
        if k > size:
            raise AssertionError(f"{name}: {k} rows, block holds {size}")
        rows = np.asarray(rows)
        self.ar.append(start + rows)
        self.ac.append(np.asarray(cols))
        self.av.append(np.full(rows.size, vals) if np.ndim(vals) == 0 else vals)
        self.lo[start:start + k] = lo
        self.hi[start:start + k] = hi
        self.names.append((name, start, start + k))

    def a_data(self, pattern: QpPattern) -> np.ndarray:
        """A's data over `pattern`."""
        return pattern.a_data(np.concatenate(self.ar), np.concatenate(self.ac),
                              np.concatenate(self.av))


def _step_rows(col, prev, v_col, v_prev):
    """Residual rows (k per step) over each step's column and its previous step's,
    padded to five entries: (cols, vals) of shape (steps * k, 5)."""
    k = v_col.shape[1]
    c = np.repeat(col[:, None], 5, 1)
    c[:, 1] = np.where(prev >= 0, prev, col)
    c = np.repeat(c, k, 0)
    v = np.zeros((c.shape[0], 5))
    v[:, 0] = v_col.ravel()
    v[:, 1] = np.where(prev >= 0, 1.0, 0.0).repeat(k) * v_prev.ravel()
    return c, v
