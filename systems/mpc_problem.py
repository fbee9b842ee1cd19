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

Constraints, at every node of the horizon:
    (13) theta_min <= theta <= theta_max,  (14) |j theta''| <= tau_max,
    (15) |c - f| <= l_max for every foot on the ground (and for a landing foot at its
         touch-down), (16) |f''| <= the bound, at PEAK_FRACTIONS of every swing,
    (17) the CoP inside the support: the stance foot's sole in single support, the
         hull of both soles when standing; in the double support that follows a
         touch-down, the sole of the foot that has just landed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import scipy.sparse as sp

from balance_mpc.models import quintic
from balance_mpc.models.lip_flywheel import cop_coefficients
from balance_mpc.models.parameters import BodyParameters, CostWeights, MpcParameters
from balance_mpc.systems.mpc_schedule import Schedule

_FOOT_REGULARISATION = 1e-4  # residual weight on step lengths: makes F-bar unique (m^-1)
_PADDING_REGULARISATION = 1e-3  # residual weight on padding variables (in no constraint)
LANDING_FREEZE_S = 0.02
"""A swing with less time left than this (s) is landing: its target and touch-down time
are frozen, so that no re-plan races the swing-foot interpolator at touch-down."""


@dataclass
class MeasuredState:
    """What the planner knows at the plan's start.

    Attributes:
        com: [c, c', c''] (m, m/s, m/s^2).
        trunk: [theta, theta', theta''] (rad, rad/s, rad/s^2).
        feet: (2, 3) [x, x', x''] of the LEFT and RIGHT ankles (m, m/s, m/s^2).
        swing_target_m: the landing x planned last tick for the foot in swing, if any;
            used only when the swing is about to land.
    """

    com: np.ndarray
    trunk: np.ndarray
    feet: np.ndarray
    swing_target_m: Optional[float] = None


@dataclass
class Qp:
    """min 1/2 x'Px + q'x + const  s.t.  l <= A x <= u, with everything to read it back.

    Attributes:
        P, q, const: cost; (1/2 x'Px + q'x + const) equals the cost (21).
        A, l, u: constraints (dense).
        schedule: the schedule it was built for.
        layout: where each quantity sits in x.
        state: the measured state.
        row_names: a label per constraint row group, [(name, start, stop)].
        R, r0: the residual form, cost = |R x + r0|^2.
    """

    P: np.ndarray
    q: np.ndarray
    const: float
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    schedule: Schedule
    layout: "Layout"
    state: MeasuredState
    row_names: list
    R: np.ndarray
    r0: np.ndarray

    @property
    def x_scale(self) -> np.ndarray:
        """Typical magnitudes of the variables, for the solver: jerks ~ 1 / T^2."""
        L = self.layout
        s = np.ones(self.num_variables)
        for k, mag in ((2, 10.0), (5, 10.0), (4, 3.0)):
            s[L.state(np.arange(L.n + 1), k)] = mag
        s[L.jerk(np.arange(L.n), 0)] = s[L.jerk(np.arange(L.n), 1)] = \
            1.0 / self.schedule.dt.mean() ** 2
        return s

    @property
    def num_variables(self) -> int:
        return self.P.shape[0]

    @property
    def num_constraints(self) -> int:
        return self.A.shape[0]

    def cost(self, x: np.ndarray) -> float:
        res = self.R @ x + self.r0
        return float(res @ res)

    def max_violation(self, x: np.ndarray) -> float:
        ax = self.A @ x
        return float(max(0.0, np.max(self.l - ax), np.max(ax - self.u)))


class Layout:
    """Where each quantity sits in the decision vector of a QP.

    x = [X (n_max + 1 nodes x 6: c, c', c'', theta, theta', theta''), U (n_max x 2: CoM
    jerk, trunk jerk), F (M_max landing positions)]: blocks at fixed offsets, sized for
    the largest schedule the MPC parameters allow. A schedule uses the first n + 1
    nodes, n intervals and M steps; the rest are padding (lightly regularised, in no
    constraint), so that every QP of a gait has one shape and one warm workspace.
    """

    def __init__(self, n: int, M: int, n_max: int = None, M_max: int = None):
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
        # (plus the one in progress and one crossing the end), each adding a node.
        H = mpc.horizon_intervals * mpc.period_s
        self.max_steps = int(np.ceil(H / mpc.min_step_duration_s)) + 2
        self.max_intervals = mpc.horizon_intervals + self.max_steps
        # Rows: initial 6, dynamics 6 n, CoP 2 n, trunk 2 n, reach 2 n + M, swing
        # bound |PEAK_FRACTIONS| M, fixed/frozen landing 2, feet order 1.
        self.row_blocks, self.max_rows = self.row_layout(self.max_intervals,
                                                         self.max_steps)

    @staticmethod
    def row_layout(n: int, M: int):
        """Fixed row blocks for up to n intervals and M steps: ({name: (start, size)},
        total rows)."""
        blocks = (("initial_state", 6), ("dynamics", 6 * n), ("cop_rear", n),
                  ("cop_front", n), ("trunk_angle", n), ("hip_torque", n),
                  ("leg_reach", 2 * n + M),
                  ("swing_acceleration", len(quintic.PEAK_FRACTIONS) * M),
                  ("landing_frozen", 1), ("landing_fixed", 1), ("feet_order", 1))
        layout, start = {}, 0
        for name, size in blocks:
            layout[name] = (start, size)
            start += size
        layout["trunk_locked"] = layout["trunk_angle"]
        return layout, start

    def structural_masks(self):
        """Boolean masks (P upper triangle, A) of every entry any schedule can fill.

        A workspace set up with them never needs a new factorisation pattern: each tick
        is an update of values only.
        """
        n, M = self.max_intervals, self.max_steps
        L = Layout(n, M, n, M)
        A = np.zeros((self.max_rows, L.nx), bool)
        feet = L.foot(np.arange(M))
        off = self.row_blocks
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
        P = (R.T.astype(int) @ R.astype(int)) > 0
        P[np.diag_indices(L.nx)] = True
        return np.triu(P), A

    def foot_expression(self, schedule: Schedule, state: MeasuredState,
                        layout: Layout, foot: int, t: float):
        """(column or -1, constant) of the foot's ground x at relative time t (s)."""
        j = schedule.latest_landing(foot, t)
        if j is None:
            return -1, float(state.feet[foot, 0])
        return int(layout.foot(j)), 0.0

    def support_at(self, schedule: Schedule, i: int):
        """The feet carrying the CoP on interval i: ([feet], midpoint time (s))."""
        times = schedule.node_times_s
        mid = 0.5 * (times[i] + times[i + 1])
        j = schedule.swing_of_interval[i]
        if j >= 0:
            return [stance_foot_of(schedule.steps[j].foot)], mid
        return [0, 1], mid

    def build(self, state: MeasuredState, schedule: Schedule) -> Qp:
        """The QP for `state` under `schedule` (sparse form: node states are variables)."""
        b, w, mpc = self.body, self.weights, self.mpc
        n, M = schedule.n, len(schedule.steps)
        L = Layout(n, M, self.max_intervals, self.max_steps)
        nx = L.nx
        # A schedule larger than the padded shape (e.g. Fig 1's steps shorter than
        # min_step_duration_s) gets a layout, and so a workspace, of its own size.
        row_blocks, max_rows = (self.row_blocks, self.max_rows) if \
            (L.n_max, L.M_max) == (self.max_intervals, self.max_steps) else \
            self.row_layout(L.n_max, L.M_max)
        dt = schedule.dt
        T = mpc.period_s
        kc, kt = cop_coefficients(b)
        heel, toe = b.heel_from_ankle_m, b.toe_from_ankle_m
        center = b.sole_center_from_ankle_m
        nodes = np.arange(1, n + 1)
        A = np.zeros((max_rows, nx))
        lo_all = np.full(max_rows, -np.inf)
        hi_all = np.full(max_rows, np.inf)
        names = []

        def add_rows(name, Mm, lo, hi):
            """Rows in their fixed block (unused rows of a block stay free)."""
            Mm = np.atleast_2d(Mm)
            start, size = row_blocks[name]
            k = Mm.shape[0]
            if k > size:
                raise AssertionError(f"{name}: {k} rows, block holds {size}")
            A[start:start + k] = Mm
            lo_all[start:start + k] = lo
            hi_all[start:start + k] = hi
            names.append((name, start, start + k))

        def sel(cols, scale):
            cols = np.atleast_1d(cols)
            Mm = np.zeros((cols.size, nx))
            Mm[np.arange(cols.size), cols] = scale
            return Mm

        # Initial state and dynamics: X_{i+1} = A(dt_i) X_i + B(dt_i) u_i, per axis.
        x0 = np.concatenate([np.asarray(state.com, float), np.asarray(state.trunk, float)])
        add_rows("initial_state", sel(L.state(0, np.arange(6)), 1.0), x0, x0)
        # Rows 6i + 3 axis + (0, 1, 2) hold, for interval i (all intervals at once):
        # X_{i+1} - A(dt_i) X_i - B(dt_i) u_i = 0, A and B of `transition`.
        Dyn = np.zeros((6 * n, nx))
        ii = np.arange(n)
        d1, d2, d3 = dt, dt * dt / 2, dt ** 3 / 6
        for axis in (0, 1):
            r0_ = 6 * ii + 3 * axis
            p, v, a = (L.state(ii, 3 * axis + k) for k in range(3))
            pn, vn, an = (L.state(ii + 1, 3 * axis + k) for k in range(3))
            u_ = L.jerk(ii, axis)
            for r, cols, vals in ((r0_, (pn, p, v, a, u_), (1, -1, -d1, -d2, -d3)),
                                  (r0_ + 1, (vn, v, a, u_), (1, -1, -d1, -d2)),
                                  (r0_ + 2, (an, a, u_), (1, -1, -d1))):
                for c_, v_ in zip(cols, vals):
                    Dyn[r, c_] = v_
        add_rows("dynamics", Dyn, 0.0, 0.0)

        # The CoP (8) at nodes 1..n, and the support of the interval ending there.
        rows = np.arange(n)
        Zr = np.zeros((n, nx))
        Zr[rows, L.state(nodes, 0)] = 1.0
        Zr[rows, L.state(nodes, 2)] = -kc
        Zr[rows, L.state(nodes, 5)] = -kt
        # Rear and front edges of the support, and its centre, as (row, constant) with
        # the variable part in S_lo / S_hi / S_mid.
        S_lo, S_hi, S_mid = np.zeros((n, nx)), np.zeros((n, nx)), np.zeros((n, nx))
        s_lo, s_hi, s_mid = np.zeros(n), np.zeros(n), np.zeros(n)
        reach = []               # (node, column, constant) of feet on the ground
        ordering = None          # (front column/const, rear column/const) to keep sorted
        for i in range(n):
            feet, mid = self.support_at(schedule, i)
            exprs = [self.foot_expression(schedule, state, L, f, mid) for f in feet]
            if len(exprs) == 1:
                rear = front = exprs[0]
            elif all(col < 0 for col, _ in exprs):   # standing on known feet
                rear, front = sorted(exprs, key=lambda e: e[1])
            else:
                # Double support after a last step: the step's side is known
                # (schedule.direction), which keeps the hull of both soles linear.
                last = [schedule.latest_landing(f, mid) for f in feet]
                k = int(np.argmax([-1 if x is None else x for x in last]))
                landed, other = exprs[k], exprs[1 - k]
                front, rear = (landed, other) if schedule.direction > 0 else (other, landed)
                ordering = (front, rear)
            for M_, c_, (col, c), off in ((S_lo, s_lo, rear, heel), (S_hi, s_hi, front, toe)):
                if col >= 0:
                    M_[i, col] += 1.0
                c_[i] = c + off
            for col, c in exprs:
                if col >= 0:
                    S_mid[i, col] += 1.0 / len(exprs)
                s_mid[i] += (c + center) / len(exprs)
                reach.append((i + 1, col, c))

        # ---- Cost residuals ------------------------------------------------------------
        wq = np.sqrt(dt / T)
        R_blocks = [sel(L.state(nodes, 1), wq / w.alpha1),
                    sel(L.state(nodes, 4), wq / w.alpha2),
                    sel(L.jerk(rows, 0), wq / w.alpha4),
                    sel(L.jerk(rows, 1), wq / w.alpha5),
                    (wq / w.alpha6)[:, None] * (Zr - S_mid)]
        r_blocks = [np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
                    -(wq / w.alpha6) * s_mid]

        # Swing feet: cost over each whole swing, and the bound (16).
        swing_rows, swing_consts = [], []
        for j, s in enumerate(schedule.steps):
            col = int(L.foot(j))
            p0row = np.zeros(nx)
            if s.in_progress:
                p0c = float(state.feet[s.foot, 0])
                v0, a0 = float(state.feet[s.foot, 1]), float(state.feet[s.foot, 2])
                D = s.touchdown_s
            else:
                if s.previous_step is None:
                    p0c = float(state.feet[s.foot, 0])
                else:
                    p0row[int(L.foot(s.previous_step))] = 1.0
                    p0c = 0.0
                v0 = a0 = 0.0
                D = s.touchdown_s - s.liftoff_s
            e = np.zeros(nx)
            e[col] = 1.0
            # Step-length regularisation (tiny): keeps F-bar unique without alpha3.
            R_blocks.append((_FOOT_REGULARISATION * (e - p0row))[None, :])
            r_blocks.append(np.array([-_FOOT_REGULARISATION * p0c]))
            if s.in_progress and D < LANDING_FREEZE_S + 1e-9:
                target = state.swing_target_m if state.swing_target_m is not None \
                    else float(state.feet[s.foot, 0])
                add_rows("landing_frozen", e, target, target)
                continue
            if w.alpha3 is None:
                continue
            g = quintic.acceleration_energy_map(D)
            scale = 1.0 / (w.alpha3 * np.sqrt(T))
            R_blocks.append(scale * (np.outer(g[:, 0], p0row) + np.outer(g[:, 3], e)))
            r_blocks.append(scale * (g[:, 0] * p0c + g[:, 1] * v0 + g[:, 2] * a0))
            g = quintic.acceleration_map(quintic.PEAK_FRACTIONS, D)
            swing_rows.append(np.outer(g[:, 0], p0row) + np.outer(g[:, 3], e))
            swing_consts.append(g[:, 0] * p0c + g[:, 1] * v0 + g[:, 2] * a0)

        unused = L.unused()
        if unused.size:
            R_blocks.append(sel(unused, _PADDING_REGULARISATION))
            r_blocks.append(np.zeros(unused.size))
        R = np.vstack(R_blocks)
        r0 = np.concatenate(r_blocks)

        # ---- Constraints ---------------------------------------------------------------
        # (17) CoP in the support polygon.
        add_rows("cop_rear", Zr - S_lo, s_lo, np.inf)
        add_rows("cop_front", Zr - S_hi, -np.inf, s_hi)
        if ordering is not None:
            (fcol, fc), (rcol, rc_) = ordering
            row = np.zeros(nx)
            if fcol >= 0:
                row[fcol] += 1.0
            if rcol >= 0:
                row[rcol] -= 1.0
            add_rows("feet_order", row, rc_ - fc, np.inf)
        for j, s in enumerate(schedule.steps):
            if s.fixed_landing_m is not None:
                add_rows("landing_fixed", sel(L.foot(j), 1.0), s.fixed_landing_m,
                         s.fixed_landing_m)
        # (13), (14) trunk.
        if mpc.hip_strategy:
            add_rows("trunk_angle", sel(L.state(nodes, 3), 1.0), b.theta_min_rad,
                     b.theta_max_rad)
            add_rows("hip_torque", sel(L.state(nodes, 5), b.trunk_inertia_kgm2),
                     -b.hip_torque_max_Nm, b.hip_torque_max_Nm)
        else:
            add_rows("trunk_locked", sel(L.jerk(rows, 1), 1.0), 0.0, 0.0)
        # (15) leg reach, for feet on the ground and for landing feet at touch-down.
        for j, k in enumerate(schedule.touchdown_node):
            if k >= 1:
                reach.append((k, int(L.foot(j)), 0.0))
        Rr = np.zeros((len(reach), nx))
        rc = np.zeros(len(reach))
        for r, (node, col, c) in enumerate(reach):
            Rr[r, L.state(node, 0)] = 1.0
            if col >= 0:
                Rr[r, col] = -1.0
            rc[r] = c
        lmax = b.leg_reach_max_m
        add_rows("leg_reach", Rr, rc - lmax, rc + lmax)
        # (16) swing-foot acceleration.
        if swing_rows:
            amax = b.swing_acceleration_max_mps2
            cc = np.concatenate(swing_consts)
            add_rows("swing_acceleration", np.vstack(swing_rows), -amax - cc, amax - cc)

        Rs = sp.csr_matrix(R)  # R is mostly zeros: its Gram matrix is cheap sparse
        return Qp(P=2.0 * (Rs.T @ Rs).toarray(), q=2.0 * (Rs.T @ r0),
                  const=float(r0 @ r0),
                  A=A, l=lo_all, u=hi_all,
                  schedule=schedule, layout=L, state=state, row_names=names, R=R, r0=r0)


def stance_foot_of(swing_foot: int) -> int:
    """The stance foot while `swing_foot` swings."""
    return 1 - swing_foot
