"""The MPC problem of section II as the paper writes it: the condensed QP (5)-(12).

Decision variables (`CondensedLayout`): the CoM jerks (n), the trunk jerks (n) and the
landing x of the M scheduled steps, z = [jc, jt, F]. The node states are eliminated with
the prediction matrices of the schedule's time grid (`lip_flywheel.node_maps`): the
k-th derivative of c at node k' is S[k][k'] c^ + U[k][k'] jc, and likewise for theta.

The cost and the constraints are those of the sparse form (`mpc_problem.MpcProblem`,
the test oracle, whose docstring lists them), term by term: the cost (21) as squared
residuals |R z + r|^2 weighted by interval length; the CoP (17) in the supports of both
intervals a node joins; (13), (14) the trunk; (15) the reach, for grounded feet and a
landing foot at touch-down; (16) the swing-foot acceleration at PEAK_FRACTIONS; the
swing cost by Gauss-Legendre quadrature; the weight shift (`first_liftoff_waits`).

Everything that depends on the grid alone (the maps of c, c', c'', theta, theta',
theta'' and the CoP at the nodes) is computed once per grid and kept (`GridMaps`, a
small cache per builder): a duration changes the grid after its touch-down, and the
state only the constants of the bounds and of the residuals.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from balance_mpc.models import quintic
from balance_mpc.models.lip_flywheel import cop_coefficients, node_maps
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.mpc_schedule import Schedule, with_weight_shift
from balance_mpc.systems.planner.supports import (LANDING_FREEZE_S, MeasuredState,
                                                  first_liftoff_waits, supports)

FOOT_REGULARISATION = 1e-4
"""Residual weight on step lengths (m^-1): makes F-bar unique without alpha3."""

EQUALITY = 5
"""daqp's sense of an equality row."""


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


@dataclass
class GridMaps:
    """The affine maps of one time grid, at nodes 0..n, from z = [jc, jt, F].

    Attributes:
        S: (3, n + 1, 3) maps of an axis' initial state to its k-th derivative.
        U: (3, n + 1, n) maps of its jerks.
        Zu: (n + 1, 2 n) map of [jc, jt] to the CoP (8) (kc, kt of `cop_coefficients`).
    """

    S: np.ndarray
    U: np.ndarray
    Zu: np.ndarray


@dataclass(eq=False)
class CondensedQp:
    """min 1/2 z'Hz + f'z + const  s.t.  l <= A z <= u (rows with sense EQUALITY: l = u).

    Attributes:
        H, f, const: the cost; 1/2 z'Hz + f'z + const equals (21) = |R z + r|^2.
        A, l, u, sense: the constraints, dense, every row with a finite bound.
        R, r: the cost's residual form.
        schedule: the schedule it was built for (with a weight shift if it has one).
        state: the measured state.
        layout: where each quantity sits in z.
        row_names: [(name, start, stop)] per row block.
        support: (rear column, rear offset, front column, front offset) (n,) each: the
            CoP's support on each interval, x[column] (0 where the column is -1) plus
            the offset, the sole's heel and toe included.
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
        """The largest violation of l <= A z <= u at z (physical units)."""
        az = self.A @ z
        return float(max(0.0, np.max(self.l - az, initial=0.0),
                         np.max(az - self.u, initial=0.0)))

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
        import scipy.sparse as sp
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


class CondensedQpBuilder:
    """Builds the condensed QP of section II for a state and a schedule (numpy only).

    Args:
        body: the body (Table I and the stated extras).
        weights: alpha_1..alpha_6.
        mpc: horizon, period and the gait options.
    """

    MAX_GRIDS = 256
    """Grids whose maps are kept; the oldest goes first beyond this."""

    def __init__(self, body: BodyParameters, weights: CostWeights, mpc: MpcParameters):
        self.body, self.weights, self.mpc = body, weights, mpc
        self.kc, self.kt = cop_coefficients(body)
        # The swing maps' value at D = 1 s; their columns scale as [D^-2, D^-1, 1, D^-2]
        # (x'' of a quintic over p0, v0, a0, pf: dimensional analysis).
        self._peak_map_1s = quintic.acceleration_map(quintic.PEAK_FRACTIONS, 1.0)
        self._energy_map_1s = quintic.acceleration_energy_map(1.0)
        self._grids = {}

    def grid_maps(self, node_times_s: np.ndarray, dt: np.ndarray) -> GridMaps:
        """The maps of one grid (`GridMaps`), computed on its first use and kept."""
        key = node_times_s.tobytes()
        found = self._grids.get(key)
        if found is None:
            S, U = node_maps(node_times_s, dt)
            Zu = np.concatenate([U[0] - self.kc * U[2], -self.kt * U[2]], 1)
            found = GridMaps(S, U, Zu)
            if len(self._grids) >= self.MAX_GRIDS:
                del self._grids[next(iter(self._grids))]
            self._grids[key] = found
        return found

    def build(self, state: MeasuredState, schedule: Schedule) -> CondensedQp:
        """The condensed QP for `state` under `schedule`.

        A step from double support whose foot still carries the CoP gets a weight
        shift (`with_weight_shift`): the QP, and so the plan, carries that schedule.
        """
        b, w = self.body, self.weights
        if first_liftoff_waits(b, state, schedule):
            schedule = with_weight_shift(schedule)
        times = schedule.node_times_s
        dt = np.diff(times)
        n, M = dt.size, len(schedule.steps)
        L = CondensedLayout(n, M)
        nz = L.nx
        g = self.grid_maps(times, dt)
        S, U = g.S, g.U
        com = np.asarray(state.com, float)
        trunk = np.asarray(state.trunk, float)
        # Free motion from the state, at nodes 0..n: k-th derivatives (3, n + 1).
        c_free, t_free = S @ com, S @ trunk
        z_free = c_free[0] - self.kc * c_free[2] - self.kt * t_free[2]
        Z = np.zeros((n + 1, nz))
        Z[:, :2 * n] = g.Zu
        T = self.mpc.period_s
        cols, consts, single, rear, front = supports(schedule, state, L)
        ii = np.arange(n)
        rear_col, rear_c = cols[ii, rear], consts[ii, rear]
        front_col, front_c = cols[ii, front], consts[ii, front]
        on_ground = np.stack([np.ones(n, bool), ~single], 1)
        share = np.where(on_ground, 1.0 / on_ground.sum(1, keepdims=True), 0.0)
        s_mid = np.sum(share * (consts + b.sole_center_from_ankle_m), 1)

        # ---- Cost residuals (21) ---------------------------------------------------
        wq = np.sqrt(dt / T)
        steps = self._steps(schedule, state, L)
        R_rows, r_rows = [], []
        Rv = np.zeros((2 * n, nz))     # c', theta' at nodes 1..n
        Rv[:n, :n] = (wq / w.alpha1)[:, None] * U[1, 1:]
        Rv[n:, n:2 * n] = (wq / w.alpha2)[:, None] * U[1, 1:]
        R_rows.append(Rv)
        r_rows.append(np.concatenate([wq / w.alpha1 * c_free[1, 1:],
                                      wq / w.alpha2 * t_free[1, 1:]]))
        Rj = np.zeros((2 * n, nz))     # the jerks
        Rj[ii, ii] = wq / w.alpha4
        Rj[n + ii, n + ii] = wq / w.alpha5
        R_rows.append(Rj)
        r_rows.append(np.zeros(2 * n))
        z6 = wq / w.alpha6              # |Z - F|: the CoP from the support's centre
        Rz = z6[:, None] * Z[1:]
        for slot in (0, 1):
            has = (cols[:, slot] >= 0) & on_ground[:, slot]
            Rz[ii[has], cols[has, slot]] -= z6[has] * share[has, slot]
        R_rows.append(Rz)
        r_rows.append(z6 * (z_free[1:] - s_mid))
        frozen, fixed = [], []
        if steps is not None:
            col, prev, p0c, v0, a0, D, swing, frozen_target = steps
            has_prev = prev >= 0
            Rf = np.zeros((col.size, nz))   # step lengths, regularised
            Rf[np.arange(col.size), col] = FOOT_REGULARISATION
            Rf[np.flatnonzero(has_prev), prev[has_prev]] = -FOOT_REGULARISATION
            R_rows.append(Rf)
            r_rows.append(-FOOT_REGULARISATION * p0c)
            frozen = [(c_, x_) for c_, x_ in zip(col, frozen_target) if np.isfinite(x_)]
            if np.any(swing):
                sw = np.flatnonzero(swing)
                Dc = D[sw, None, None]
                ge = self._energy_map_1s * np.concatenate(
                    [Dc ** -1.5, Dc ** -0.5, Dc ** 0.5, Dc ** -1.5], 2)
                scale = 1.0 / (w.alpha3 * np.sqrt(T))
                R_rows.append(self._step_rows(scale * ge, col[sw], prev[sw], nz))
                r_rows.append((scale * (ge[:, :, 0] * p0c[sw, None]
                                        + ge[:, :, 1] * v0[sw, None]
                                        + ge[:, :, 2] * a0[sw, None])).ravel())
                gp = self._peak_map_1s * np.concatenate(
                    [Dc ** -2, Dc ** -1, np.ones_like(Dc), Dc ** -2], 2)
                peak = (self._step_rows(gp, col[sw], prev[sw], nz),
                        (gp[:, :, 0] * p0c[sw, None] + gp[:, :, 1] * v0[sw, None]
                         + gp[:, :, 2] * a0[sw, None]).ravel())
            else:
                peak = None
            fixed = [(int(L.foot(j)), s.fixed_landing_m) for j, s in
                     enumerate(schedule.steps) if s.fixed_landing_m is not None]
        else:
            peak = None
        R = np.concatenate(R_rows)
        r = np.concatenate(r_rows)
        H = 2.0 * (R.T @ R)
        f = 2.0 * (R.T @ r)
        const = float(r @ r)

        # ---- Constraints -----------------------------------------------------------
        blocks = []   # (name, rows (k, nz), lo, hi, equality)

        def add(name, rows, lo, hi, equality=False):
            blocks.append((name, rows, np.broadcast_to(lo, rows.shape[:1]),
                           np.broadcast_to(hi, rows.shape[:1]), equality))

        def minus_feet(rows, row_idx, col_):
            has = col_ >= 0
            rows[row_idx[has], col_[has]] -= 1.0
            return rows

        heel, toe = b.heel_from_ankle_m, b.toe_from_ankle_m
        # (17) the CoP at the intervals' ends, in the interval's support.
        add("cop_rear", minus_feet(Z[1:].copy(), ii, rear_col),
            rear_c + heel - z_free[1:], np.inf)
        add("cop_front", minus_feet(Z[1:].copy(), ii, front_col),
            -np.inf, front_c + toe - z_free[1:])
        # ... and at their starts where the support changes (see MpcProblem.build):
        # not at the plan's start (the measured CoP), not at a foot-to-foot transfer,
        # not where the edge is the previous interval's.
        transfer = np.zeros(n, bool)
        transfer[1:] = single[1:] & single[:-1] & ((cols[1:, 0] != cols[:-1, 0])
                                                   | (consts[1:, 0] != consts[:-1, 0]))
        for name, edge, edge_c, lo, hi in (
                ("cop_rear_start", rear_col, rear_c, rear_c + heel, None),
                ("cop_front_start", front_col, front_c, None, front_c + toe)):
            free = transfer.copy()
            free[1:] |= (edge[1:] == edge[:-1]) & (edge_c[1:] == edge_c[:-1])
            free[0] = True
            k = np.flatnonzero(~free)
            if k.size:
                rows = minus_feet(Z[k].copy(), np.arange(k.size), edge[k])
                if lo is not None:
                    add(name, rows, lo[k] - z_free[k], np.inf)
                else:
                    add(name, rows, -np.inf, hi[k] - z_free[k])
        after_step = ~single & ((cols[:, 0] >= 0) | (cols[:, 1] >= 0))
        if np.any(after_step):
            i = int(np.flatnonzero(after_step)[-1])
            row = np.zeros((1, nz))
            if front_col[i] >= 0:
                row[0, front_col[i]] += 1.0
            if rear_col[i] >= 0:
                row[0, rear_col[i]] -= 1.0
            if np.any(row):
                add("feet_order", row, rear_c[i] - front_c[i], np.inf)
        for name, pinned in (("landing_frozen", frozen), ("landing_fixed", fixed)):
            for c_, x_ in pinned:
                row = np.zeros((1, nz))
                row[0, c_] = 1.0
                add(name, row, x_, x_, equality=True)
        # (13), (14) the trunk.
        if self.mpc.hip_strategy:
            rows = np.zeros((n, nz))
            rows[:, n:2 * n] = U[0, 1:]
            add("trunk_angle", rows, b.theta_min_rad - t_free[0, 1:],
                b.theta_max_rad - t_free[0, 1:])
            rows = np.zeros((n, nz))
            rows[:, n:2 * n] = b.trunk_inertia_kgm2 * U[2, 1:]
            torque = b.trunk_inertia_kgm2 * t_free[2, 1:]
            add("hip_torque", rows, -b.hip_torque_max_Nm - torque,
                b.hip_torque_max_Nm - torque)
        else:
            rows = np.zeros((n, nz))
            rows[ii, n + ii] = 1.0
            add("trunk_locked", rows, 0.0, 0.0, equality=True)
        # (15) the reach: grounded feet at the intervals' ends, landing feet at
        # their touch-down.
        nodes = np.repeat(np.arange(1, n + 1)[:, None], 2, 1)
        r_node, r_col, r_c = nodes[on_ground], cols[on_ground], consts[on_ground]
        td = [(k, int(L.foot(j))) for j, k in enumerate(schedule.touchdown_node) if k >= 1]
        if td:
            r_node = np.concatenate([r_node, [k for k, _ in td]])
            r_col = np.concatenate([r_col, [c_ for _, c_ in td]])
            r_c = np.concatenate([r_c, np.zeros(len(td))])
        rows = np.zeros((r_node.size, nz))
        rows[:, :n] = U[0, r_node]
        minus_feet(rows, np.arange(r_node.size), r_col)
        lmax = b.leg_reach_max_m
        add("leg_reach", rows, r_c - lmax - c_free[0, r_node], r_c + lmax - c_free[0, r_node])
        # (16) the swing-foot acceleration.
        if peak is not None:
            amax = b.swing_acceleration_max_mps2
            add("swing_acceleration", peak[0], -amax - peak[1], amax - peak[1])

        names, start = [], 0
        for name, rows, _, _, _ in blocks:
            names.append((name, start, start + rows.shape[0]))
            start += rows.shape[0]
        A = np.concatenate([bl[1] for bl in blocks])
        lo = np.concatenate([bl[2] for bl in blocks])
        hi = np.concatenate([bl[3] for bl in blocks])
        sense = np.concatenate([np.full(bl[1].shape[0], EQUALITY if bl[4] else 0,
                                        dtype=np.int32) for bl in blocks])
        support = (np.where(rear_col >= 0, rear_col, nz), rear_c + heel,
                   np.where(front_col >= 0, front_col, nz), front_c + toe)
        return CondensedQp(H=H, f=f, const=const, A=A, l=lo, u=hi, sense=sense, R=R, r=r,
                           schedule=schedule, state=state, layout=L, row_names=names,
                           support=support)

    @staticmethod
    def _step_rows(gmap: np.ndarray, col: np.ndarray, prev: np.ndarray, nz: int):
        """Rows gmap[:, :, 3] F_j + gmap[:, :, 0] F_prev (no F_prev where prev < 0):
        (steps * k, nz)."""
        s, k, _ = gmap.shape
        rows = np.zeros((s, k, nz))
        rows[np.arange(s), :, col] = gmap[:, :, 3]
        has = np.flatnonzero(prev >= 0)
        rows[has, :, prev[has]] += gmap[has, :, 0]
        return rows.reshape(s * k, nz)

    def _steps(self, schedule: Schedule, state: MeasuredState, L: CondensedLayout):
        """Per step: (column, the previous step's column or -1, swing start p0 (the
        measured x, or 0 where the previous step's column enters), v0, a0, duration D,
        whether the swing has a cost and a bound, the frozen landing x or nan), as
        arrays; None without steps."""
        if not schedule.steps:
            return None
        out = []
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
            frozen = np.nan
            if s.in_progress and D < LANDING_FREEZE_S + 1e-9:
                frozen = state.swing_target_m if state.swing_target_m is not None \
                    else float(state.feet[s.foot, 0])
            swing = np.isnan(frozen) and self.weights.alpha3 is not None
            out.append((col, prev, p0c, v0, a0, D, swing, frozen))
        col, prev, p0c, v0, a0, D, swing, frozen = (np.array(x) for x in zip(*out))
        return col.astype(int), prev.astype(int), p0c, v0, a0, D, swing.astype(bool), \
            frozen.astype(float)
