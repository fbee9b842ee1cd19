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

Everything that depends on the grid alone (the maps of c, c', theta, theta', theta''
and the CoP at the nodes) is computed once per grid and kept (`GridMaps`, a bounded
cache per builder): a duration changes the grid after its touch-down, and the state
only the constants of the bounds and of the residuals. Every residual and row is then
one of those maps, weighted, plus landing terms (`_Rows`), gathered in one indexing.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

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
    """The node quantities of one time grid as rows over the jerks [jc, jt] (2 n).

    Every row of the QP that involves the motion is a weight times one of these rows
    plus landing terms: the QP is gathered from them (`CondensedQpBuilder.build`).
    Sections of `Q` (each over nodes 0..n unless said), at `offset[name]`: "zero" (one
    zero row), "Z" the CoP (8), "c" and "c1" the CoM and its velocity, "th", "th1"
    and "th2" the trunk angle, rate and acceleration, "jc" and "jt" the jerks
    themselves (n rows each).

    Attributes:
        S: (3, n + 1, 3) maps of an axis' initial state to its k-th derivative.
        U: (3, n + 1, n) maps of its jerks.
        Q: (rows, 2 n) the node quantities' maps.
        offset: {section: first row in Q}.
    """

    S: np.ndarray
    U: np.ndarray
    Q: np.ndarray
    offset: dict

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
        `mpc_problem.Qp`'s), so that code written for either reads both."""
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
        self._grids: dict = {}

    def grid_maps(self, node_times_s: np.ndarray, dt: np.ndarray) -> GridMaps:
        """The maps of one grid (`GridMaps`), computed on its first use and kept."""
        key = node_times_s.tobytes()
        found = self._grids.get(key)
        if found is None:
            S, U = node_maps(node_times_s, dt)
            n = dt.size
            zero = np.zeros((n + 1, n))
            eye = np.eye(n)
            sections = (
                ("zero", np.zeros((1, 2 * n))),
                ("Z", np.hstack([U[0] - self.kc * U[2], -self.kt * U[2]])),
                ("c", np.hstack([U[0], zero])), ("c1", np.hstack([U[1], zero])),
                ("th", np.hstack([zero, U[0]])), ("th1", np.hstack([zero, U[1]])),
                ("th2", np.hstack([zero, U[2]])),
                ("jc", np.hstack([eye, eye * 0])), ("jt", np.hstack([eye * 0, eye])))
            offset, start = {}, 0
            for name, rows in sections:
                offset[name] = start
                start += rows.shape[0]
            found = GridMaps(S, U, np.concatenate([r for _, r in sections]), offset)
            if len(self._grids) >= self.MAX_GRIDS:
                del self._grids[next(iter(self._grids))]
            self._grids[key] = found
        return found

    def free_motion(self, g: GridMaps, state: MeasuredState) -> np.ndarray:
        """The node quantities of `g.Q` with zero jerks, from the state (its sections'
        values; zero for "zero", "jc" and "jt")."""
        n = g.U.shape[2]
        c_free = g.S @ np.asarray(state.com, float)
        t_free = g.S @ np.asarray(state.trunk, float)
        return np.concatenate([[0.0], c_free[0] - self.kc * c_free[2] - self.kt * t_free[2],
                               c_free[0], c_free[1], t_free[0], t_free[1], t_free[2],
                               np.zeros(2 * n)])

    def build(self, state: MeasuredState, schedule: Schedule) -> CondensedQp:
        """The condensed QP for `state` under `schedule`.

        Each residual of the cost and each constraint row is a weight times a node
        quantity of the grid (a row of `GridMaps.Q`, its free motion from the state
        moved into the constant or the bounds) plus landing terms; the rows are
        gathered in one indexing of Q.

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
        off = g.offset
        qf = self.free_motion(g, state)
        nodes = np.arange(1, n + 1)
        T = self.mpc.period_s
        cols, consts, single, rear, front = supports(schedule, state, L)
        ii = np.arange(n)
        rear_col, rear_c = cols[ii, rear], consts[ii, rear]
        front_col, front_c = cols[ii, front], consts[ii, front]
        on_ground = np.stack([np.ones(n, bool), ~single], 1)
        share = np.where(on_ground, 1.0 / on_ground.sum(1, keepdims=True), 0.0)
        s_mid = np.sum(share * (consts + b.sole_center_from_ankle_m), 1)
        steps = self._steps(schedule, state, L)

        # ---- Cost residuals (21): w (Q[src] z + qf[src]) + landing terms + r0 ------
        wq = np.sqrt(dt / T)
        res = _Rows()
        res.add("velocity", off["c1"] + nodes, wq / w.alpha1)
        res.add("trunk_rate", off["th1"] + nodes, wq / w.alpha2)
        res.add("com_jerk", off["jc"] + ii, wq / w.alpha4)
        res.add("trunk_jerk", off["jt"] + ii, wq / w.alpha5)
        z6 = wq / w.alpha6            # |Z - F|: the CoP from the support's centre
        k = res.add("cop", off["Z"] + nodes, z6, lo=-z6 * s_mid)
        for slot in (0, 1):
            has = (cols[:, slot] >= 0) & on_ground[:, slot]
            res.feet(k + ii[has], cols[has, slot], -z6[has] * share[has, slot])
        peak = frozen = fixed = None
        if steps is not None:
            col, prev, p0c, v0, a0, D, swing, frozen_target = steps
            has_prev = np.flatnonzero(prev >= 0)
            k = res.add("step_length", np.zeros(M, int), 0.0,
                        lo=-FOOT_REGULARISATION * p0c)
            res.feet(k + np.arange(M), col, np.full(M, FOOT_REGULARISATION))
            res.feet(k + has_prev, prev[has_prev], np.full(has_prev.size,
                                                           -FOOT_REGULARISATION))
            frozen = np.flatnonzero(np.isfinite(frozen_target))
            fixed = [(j, s.fixed_landing_m) for j, s in enumerate(schedule.steps)
                     if s.fixed_landing_m is not None]
            if np.any(swing):
                sw = np.flatnonzero(swing)
                Dc = D[sw, None, None]
                ge = self._energy_map_1s * np.concatenate(
                    [Dc ** -1.5, Dc ** -0.5, Dc ** 0.5, Dc ** -1.5], 2)
                ge = ge / (w.alpha3 * np.sqrt(T))
                k = res.add("swing", np.zeros(ge.shape[0] * ge.shape[1], int), 0.0,
                            lo=(ge[:, :, 0] * p0c[sw, None] + ge[:, :, 1] * v0[sw, None]
                                + ge[:, :, 2] * a0[sw, None]).ravel())
                self._step_feet(res, k, ge, col[sw], prev[sw])
                gp = self._peak_map_1s * np.concatenate(
                    [Dc ** -2, Dc ** -1, np.ones_like(Dc), Dc ** -2], 2)
                peak = (gp, col[sw], prev[sw],
                        (gp[:, :, 0] * p0c[sw, None] + gp[:, :, 1] * v0[sw, None]
                         + gp[:, :, 2] * a0[sw, None]).ravel())
        R, r0, _, _, _ = res.assemble(g.Q, qf, nz)
        r = r0
        H = 2.0 * (R.T @ R)
        f = 2.0 * (R.T @ r)
        const = float(r @ r)

        # ---- Constraints: lo <= Q[src] z + qf[src] + landing terms <= hi -----------
        heel, toe = b.heel_from_ankle_m, b.toe_from_ankle_m
        con = _Rows()
        # (17) the CoP at the intervals' ends, in the interval's support.
        for name, edge, lo, hi in (("cop_rear", rear_col, rear_c + heel, np.inf),
                                   ("cop_front", front_col, -np.inf, front_c + toe)):
            k = con.add(name, off["Z"] + nodes, 1.0, lo, hi)
            has = edge >= 0
            con.feet(k + ii[has], edge[has], -1.0)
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
            i = np.flatnonzero(~free)
            if i.size:
                k = con.add(name, off["Z"] + i, 1.0, -np.inf if lo is None else lo[i],
                            np.inf if hi is None else hi[i])
                has = edge[i] >= 0
                con.feet(k + np.flatnonzero(has), edge[i][has], -1.0)
        after_step = ~single & ((cols[:, 0] >= 0) | (cols[:, 1] >= 0))
        if np.any(after_step):
            last = int(np.flatnonzero(after_step)[-1])
            entries = [(c_, v_) for c_, v_ in ((front_col[last], 1.0), (rear_col[last], -1.0))
                       if c_ >= 0]
            k = con.add("feet_order", np.zeros(1, int), 1.0, rear_c[last] - front_c[last],
                        np.inf)
            con.feet(np.full(len(entries), k), np.array([c_ for c_, _ in entries]),
                     np.array([v_ for _, v_ in entries]))
        if frozen is not None and frozen.size:
            k = con.add("landing_frozen", np.zeros(frozen.size, int), 1.0,
                        frozen_target[frozen], frozen_target[frozen], equality=True)
            con.feet(k + np.arange(frozen.size), col[frozen], 1.0)
        if fixed:
            j = np.array([j for j, _ in fixed])
            x = np.array([x for _, x in fixed], float)
            k = con.add("landing_fixed", np.zeros(j.size, int), 1.0, x, x, equality=True)
            con.feet(k + np.arange(j.size), L.foot(j), 1.0)
        # (13), (14) the trunk.
        if self.mpc.hip_strategy:
            con.add("trunk_angle", off["th"] + nodes, 1.0, b.theta_min_rad,
                    b.theta_max_rad)
            con.add("hip_torque", off["th2"] + nodes, b.trunk_inertia_kgm2,
                    -b.hip_torque_max_Nm, b.hip_torque_max_Nm)
        else:
            con.add("trunk_locked", off["jt"] + ii, 1.0, 0.0, 0.0, equality=True)
        # (15) the reach: grounded feet at the intervals' ends, landing feet at
        # their touch-down.
        r_node = np.repeat(nodes[:, None], 2, 1)[on_ground]
        r_col, r_c = cols[on_ground], consts[on_ground]
        td = [(k_, int(L.foot(j))) for j, k_ in enumerate(schedule.touchdown_node)
              if k_ >= 1]
        if td:
            r_node = np.concatenate([r_node, [k_ for k_, _ in td]])
            r_col = np.concatenate([r_col, [c_ for _, c_ in td]])
            r_c = np.concatenate([r_c, np.zeros(len(td))])
        lmax = b.leg_reach_max_m
        k = con.add("leg_reach", off["c"] + r_node, 1.0, r_c - lmax, r_c + lmax)
        has = r_col >= 0
        con.feet(k + np.flatnonzero(has), r_col[has], -1.0)
        # (16) the swing-foot acceleration.
        if peak is not None:
            gp, pcol, pprev, cc = peak
            amax = b.swing_acceleration_max_mps2
            k = con.add("swing_acceleration", np.zeros(cc.size, int), 1.0, -amax - cc,
                        amax - cc)
            self._step_feet(con, k, gp, pcol, pprev)
        A, _, lo, hi, sense = con.assemble(g.Q, qf, nz)
        support = (np.where(rear_col >= 0, rear_col, nz), rear_c + heel,
                   np.where(front_col >= 0, front_col, nz), front_c + toe)
        return CondensedQp(H=H, f=f, const=const, A=A, l=lo, u=hi, sense=sense, R=R, r=r,
                           schedule=schedule, state=state, layout=L, row_names=con.names,
                           support=support)

    @staticmethod
    def _step_feet(rows: "_Rows", k: int, gmap: np.ndarray, col: np.ndarray,
                   prev: np.ndarray) -> None:
        """The landing terms gmap[:, :, 3] F_j + gmap[:, :, 0] F_prev (none where
        prev < 0) of the rows from k on, steps * points of them."""
        s, m, _ = gmap.shape
        idx = k + np.arange(s * m).reshape(s, m)
        rows.feet(idx.ravel(), np.repeat(col, m), gmap[:, :, 3].ravel())
        has = np.flatnonzero(prev >= 0)
        rows.feet(idx[has].ravel(), np.repeat(prev[has], m), gmap[has, :, 0].ravel())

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
        cols, prevs, p0cs, v0s, a0s, Ds, swings, frozens = (np.array(x) for x in zip(*out))
        return cols.astype(int), prevs.astype(int), p0cs, v0s, a0s, Ds, swings.astype(bool), \
            frozens.astype(float)


class _Rows:
    """Rows weight * (Q[src] z + qf[src]) + landing terms, gathered block by block, with
    bounds lo <= row <= hi (a residual's constant goes in lo)."""

    def __init__(self):
        self.blocks = []   # (src, weight, lo, hi, equality, start): numbers or arrays
        self.names = []
        self.count = 0
        self.f_rows, self.f_cols, self.f_vals = [], [], []

    def add(self, name, src, weight, lo=0.0, hi=np.inf, equality=False) -> int:
        """A block of rows, one per entry of `src`; returns its first row."""
        start = self.count
        self.blocks.append((src, weight, lo, hi, equality, start))
        self.names.append((name, start, start + src.size))
        self.count += src.size
        return start

    def feet(self, rows, cols, vals) -> None:
        """Landing terms: vals at (rows, cols); each (row, column) at most once."""
        rows = np.asarray(rows)
        self.f_rows.append(rows)
        self.f_cols.append(np.asarray(cols))
        self.f_vals.append(vals if isinstance(vals, np.ndarray)
                           else np.full(rows.size, float(vals)))

    def assemble(self, Q: np.ndarray, qf: np.ndarray, nz: int):
        """(A, constant, lo, hi, sense): the rows over z, each row's constant
        weight * qf[src] subtracted from its bounds (lo - constant, hi - constant);
        for residuals, the constant plus lo."""
        m = self.count
        src = np.empty(m, dtype=np.intp)
        wt, lo, hi = np.empty(m), np.empty(m), np.empty(m)
        sense = np.zeros(m, dtype=np.int32)
        for s_, w_, l_, h_, eq, k in self.blocks:
            e = k + s_.size
            src[k:e], wt[k:e], lo[k:e], hi[k:e] = s_, w_, l_, h_
            if eq:
                sense[k:e] = EQUALITY
        A = np.zeros((m, nz))
        A[:, :Q.shape[1]] = wt[:, None] * Q[src]
        if self.f_rows:
            A[np.concatenate(self.f_rows), np.concatenate(self.f_cols)] += \
                np.concatenate(self.f_vals)
        c = wt * qf[src]
        return A, c + lo, lo - c, hi - c, sense
