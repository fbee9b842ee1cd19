"""The reference solution of the step-timing problem of section III, by Ipopt.

With the durations as decisions the problem (21) becomes nonlinear (section III): the
QP's matrices P, q, A, l, u depend on the time left in the first step, d1, and on the
duration of the later steps, d2. The production path (`BalanceMpcCore
.iterate_durations`, without a budget) searches d1 then d2 then d1 with Brent's
method, a QP per evaluation. This module solves the same problem in one piece, for
checking it:

    min over (d, x)   1/2 x' P(d) x + q(d)' x + const(d)
    s.t.              l(d) <= A(d) x <= u(d),   d in core.duration_bounds(gait, t),

one MathematicalProgram over z = [d / 0.01 s, x / x_scale] (`_Cell.pack`), solved by
Drake's IpoptSolver.
The matrices of a d come from `core.problem.build` on `core.schedule_for`; their
derivatives in d are central finite differences (step `FD_STEP_S`), and those in x are
exact. The cost and constraint functions take float or AutoDiffXd arrays and chain
these derivatives with the input's own. They hold the matrices sparse, and the
constraint rows that do not depend on d in a cell (the initial state, the CoP at the
nodes, the trunk, the reach: most of them) are given to Ipopt as a
linear constraint instead, so that the function Ipopt calls with AutoDiffXd carries
only the rows that depend on d.

The QP's shape (which rows and variables are in use, and their pattern) is a
piecewise-constant function of d: it changes where a node of the time grid appears or
goes, or a touch-down time t_j = d1 + j (d2 + double_support_s) (relative to the
plan's start, step j = 0, 1, ...; d2 a later step's swing, each lifting off
`MpcParameters.double_support_s` after the touch-down before it) crosses a grid node
or the horizon's end. Inside a "cell", where the shape is
constant, the node times are affine in d and everything is smooth. Ipopt is therefore
run one cell at a time, the cell imposed as linear constraints on d (kept a small
margin inside it, so that the finite differences never leave it; see `_Problem`).

The cost has several basins in d (a second step soon, or as late as allowed) and a kink
on many cell edges. So Ipopt starts from the best local minima of a grid scan of d;
from each, it runs on the start's cell and the cells around it (a 3 x 3 block), then,
while the best solution lies on a cell's edge, on the cell across that edge. The best
solution of all is returned, and its x is checked against the QP at its d.

Between iterations Ipopt may step outside its cell's linear constraints. There the
matrices are extended linearly from the cell's edge (along the ray to the cell's
centre), which keeps the functions C^1 and of the cell's shape.
"""

from __future__ import annotations

import logging
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np
import scipy.sparse as sp
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, \
    InitializeAutoDiff
from pydrake.solvers import ClarabelSolver, IpoptSolver, MathematicalProgram, \
    SolverOptions
from scipy.optimize import linprog

from balance_mpc.models.errors import SolverError
from balance_mpc.systems.planner.core import BalanceMpcCore, GaitState
from balance_mpc.systems.planner.sparse_qp import MeasuredState

_log = logging.getLogger("balance_mpc.step_timing_reference")

FD_STEP_S = 1e-6
"""Central finite-difference step of the matrices in d (s)."""

_D_SCALE_S = 0.01    # the program's durations are d / _D_SCALE_S: see `_Cell.pack`
_SNAP_S = 1e-6       # build_schedule snaps a touch-down this close to a node onto it (s)
_CACHE_SIZE = 6      # matrices kept per cell: Ipopt asks for cost and constraints at one z
_MAX_WALK = 12       # cells solved beyond a start's block while its best is on an edge
_SCAN_STEP_S = 0.025  # spacing of the start points' grid scan (s)
_MAX_STARTS = 3      # start points: the best local minima of the scan ...
_BASIN_BAND = 0.01   # ... whose cost is within this fraction of the best

_IPOPT_OPTIONS = (("tol", 1e-10), ("constr_viol_tol", 1e-10), ("acceptable_tol", 1e-8),
                  ("max_iter", 1000), ("limited_memory_max_history", 50),
                  ("bound_push", 1e-8), ("bound_frac", 1e-8), ("print_level", 0))
"""Tight tolerances, because the cost of the x found must match the QP's optimum at its
d to 1e-6 relative. Drake's IpoptSolver approximates the Hessian by limited-memory BFGS:
a long history, and starting points not pushed away from the bounds (the start is
inside its cell already), roughly halve the iterations on this problem."""

_ATTEMPTS = 2  # Ipopt solves per cell: a second one, from the first one's end, if needed


@dataclass
class CellResult:
    """Ipopt's solution in one cell.

    Attributes:
        key: the cell (see `_Problem.key_of`).
        d1, d2: durations found (s).
        cost: the cost at (d, x) (as the program evaluates it).
        x: the QP variables found.
        success: whether Ipopt reported success.
        status: Ipopt's status text.
        on_edge: indices of the cell's constraints active at the solution.
        iterations_time_s: wall time of the solve (s).
    """

    key: tuple
    d1: float
    d2: float
    cost: float
    x: np.ndarray
    success: bool
    status: str
    on_edge: List[int]
    iterations_time_s: float


@dataclass
class IpoptReference:
    """The reference optimum of the durations and the QP variables.

    Attributes:
        d1: time left in the first step (s).
        d2: duration of the later steps (s).
        cost: the optimal cost (21), as Ipopt's solution evaluates it.
        x: the QP variables of the optimum (layout of `core.problem.build`).
        success: whether Ipopt succeeded in the best cell.
        solver_status: Ipopt's status text in the best cell.
        wall_time_s: wall time of the whole reference (s), start-point scan included.
        ipopt_solves: how many Ipopt solves were run (one or two per cell).
        qp_cost: the production QP's optimal cost at (d1, d2) (solve_schedule of a
            fresh core like `core`).
        qp_cost_gap: |cost - qp_cost| / max(1, |qp_cost|), the check of the x part.
        exact_qp_cost: the same QP's optimal cost by Clarabel, a check that does not
            rest on the production path's OSQP.
        exact_qp_cost_gap: |cost - exact_qp_cost| / max(1, |exact_qp_cost|).
        starts: the start points (d1, d2) (s).
        cells: every cell's result, in the order solved.
    """

    d1: float
    d2: float
    cost: float
    x: np.ndarray
    success: bool
    solver_status: str
    wall_time_s: float
    ipopt_solves: int
    qp_cost: float = math.nan
    qp_cost_gap: float = math.nan
    exact_qp_cost: float = math.nan
    exact_qp_cost_gap: float = math.nan
    starts: List[Tuple[float, float]] = field(default_factory=list)
    cells: List[CellResult] = field(default_factory=list)


@dataclass
class _Matrices:
    """A cell's QP at one d, or a derivative of it: the cost's P, q, const, and the
    rows in use A, b (the constraint function is sign * (A x - b); see `_Cell`). P and
    A are data arrays over their cell's fixed sparse structures (`_Cell.P`, `_Cell.A`).
    """

    P: np.ndarray
    q: np.ndarray
    const: float
    A: np.ndarray
    b: np.ndarray

    def combine(self, other: "_Matrices", a: float, b: float) -> "_Matrices":
        """a self + b other, field by field."""
        return _Matrices(a * self.P + b * other.P, a * self.q + b * other.q,
                         a * self.const + b * other.const, a * self.A + b * other.A,
                         a * self.b + b * other.b)


class _Cell:
    """One cell of d: a fixed QP shape; the QP's matrices and their d-derivatives there.

    The matrices are kept sparse, as data arrays over structures fixed per cell: P
    symmetric (both triangles) from the QP's upper-triangle data, A the rows in use
    with the entries nonzero around the cell's centre. Every build is checked to have
    no nonzero outside them.

    Args:
        problem: the problem.
        key: the cell's key (`_Problem.key_of`).
        G, h: the cell as G d <= h (shrunk by the margin).
        center: a point well inside the cell (s).
    """

    def __init__(self, problem: "_Problem", key: tuple, G: np.ndarray, h: np.ndarray,
                 center: np.ndarray):
        self.problem, self.key, self.G, self.h, self.center = problem, key, G, h, center
        self.builds = 0
        qp = self._build(center)
        self.layout = qp.layout
        self.x_scale = _jacobi_scale(qp)
        self.eq = qp.l == qp.u
        self.lo = np.isfinite(qp.l) & ~self.eq
        self.hi = np.isfinite(qp.u) & ~self.eq
        n_eq, n_lo = int(self.eq.sum()), int(self.lo.sum())
        self._rows_A = np.concatenate([np.flatnonzero(self.eq), np.flatnonzero(self.lo),
                                       np.flatnonzero(self.hi)])
        # b is gathered from [l; u]; the function's rows are sign * (A x - b).
        self._b_gather = np.concatenate([self._rows_A[:n_eq + n_lo],
                                         qp.l.size + np.flatnonzero(self.hi)])
        self._sign = np.concatenate([np.ones(n_eq + n_lo), -np.ones(int(self.hi.sum()))])
        self._is_eq = np.arange(self._rows_A.size) < n_eq
        self._cache: "OrderedDict[tuple, dict]" = OrderedDict()
        # The constraint Jacobian's pattern in x: A's nonzeros around the centre (its
        # zeros are structural: checked at every build).
        pat = qp.pattern
        qps = [qp]
        for k in range(2):
            for sign in (1.0, -1.0):
                e = np.zeros(2)
                e[k] = sign * 10 * FD_STEP_S
                qps.append(self._build(center + e))
        nonzero = np.any([q.A_data != 0 for q in qps], axis=0)
        self.num_varying = self._rows_A.size
        self._structures(pat, nonzero)
        # Rows whose A and b are the same at all these builds (to rounding, `_same`) do
        # not depend on d in the cell (checked at every build: `_matrices`): they go to
        # Ipopt as a linear constraint (`fixed_rows`), with their values at the centre,
        # and the constraint function keeps the others.
        ms = [self._gather(q) for q in qps]
        moved_A = np.any([~_same(m.A, ms[0].A) for m in ms[1:]], axis=0)
        moved = np.any([~_same(m.b, ms[0].b) for m in ms[1:]], axis=0) | (np.bincount(
            self._A_rowof, weights=moved_A, minlength=self._rows_A.size) > 0)
        order = np.concatenate([np.flatnonzero(moved), np.flatnonzero(~moved)])
        self._rows_A, self._sign = self._rows_A[order], self._sign[order]
        self._b_gather, self._is_eq = self._b_gather[order], self._is_eq[order]
        self.num_varying = int(moved.sum())
        self._structures(pat, nonzero)
        m0 = self._gather(qp)
        self._fixed_A = m0.A[self._A_indptr[self.num_varying]:]
        self._fixed_b = m0.b[self.num_varying:]

    def _structures(self, pat, nonzero: np.ndarray) -> None:
        """The sparse structures of P (symmetric) and of the rows in use of A, as
        gathers from the QP's data arrays (`sparse_qp.QpPattern`)."""
        nx = pat.nx
        # P: every upper entry at (r, c), and its mirror (c, r) off the diagonal.
        upper = np.arange(pat.p_nnz)
        off = pat.p_rows != pat.p_cols
        rows = np.concatenate([pat.p_rows, pat.p_cols[off]])
        cols = np.concatenate([pat.p_cols, pat.p_rows[off]])
        src = np.concatenate([upper, upper[off]])
        order = np.lexsort((cols, rows))
        self._P_gather = src[order]
        self._P_indices = cols[order].astype(np.int32)
        self._P_indptr = np.concatenate([[0], np.cumsum(np.bincount(rows,
                                                                    minlength=nx))])
        # A: row k of the rows in use is the QP's row _rows_A[k] (a row bounded on
        # both sides appears twice); its entries those nonzero around the centre.
        by_row = np.lexsort((pat.a_cols, pat.a_rows))
        starts = np.concatenate([[0], np.cumsum(np.bincount(pat.a_rows,
                                                            minlength=pat.nc))])
        gather, outside, counts = [], [], []
        for r in self._rows_A:
            entries = by_row[starts[r]:starts[r + 1]]
            gather.append(entries[nonzero[entries]])
            outside.append(entries[~nonzero[entries]])
            counts.append(gather[-1].size)
        self._A_gather = np.concatenate(gather).astype(np.int64)
        self._A_outside = np.concatenate(outside).astype(np.int64)
        self._A_indices = pat.a_cols[self._A_gather].astype(np.int32)
        self._A_indptr = np.concatenate([[0], np.cumsum(counts)])
        self._A_rowof = np.repeat(np.arange(len(counts)), counts)
        self._shape_A = (self._rows_A.size, nx)
        self.pattern = np.zeros(self._shape_A, bool)
        self.pattern[self._A_rowof, self._A_indices] = True
        # The Jacobian's x part, sign * A * x_scale, entry by entry (varying rows).
        self._nnz_varying = int(self._A_indptr[self.num_varying])
        v = slice(0, self._nnz_varying)
        self._J_rows, self._J_cols = self._A_rowof[v], 2 + self._A_indices[v]
        self._J_factor = self._sign[self._J_rows] * self.x_scale[self._A_indices[v]]

    def P(self, m: _Matrices) -> sp.csr_matrix:
        """The symmetric P of matrices m (CSR)."""
        return sp.csr_matrix((m.P, self._P_indices, self._P_indptr),
                             shape=(self.layout.nx, self.layout.nx))

    def A(self, m: _Matrices) -> sp.csr_matrix:
        """The rows of A of matrices m that depend on d (CSR)."""
        nnz = self._nnz_varying
        return sp.csr_matrix((m.A[:nnz], self._A_indices[:nnz],
                              self._A_indptr[:self.num_varying + 1]),
                             shape=(self.num_varying, self.layout.nx))

    def fixed_rows(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, lower, upper): the rows that do not depend on d in the cell, as
        lower <= M y <= upper in the program's y = x / x_scale (`pack`)."""
        nv, nnz = self.num_varying, self._nnz_varying
        n = self._rows_A.size - nv
        A = sp.csr_matrix((self._fixed_A, self._A_indices[nnz:],
                           self._A_indptr[nv:] - nnz),
                          shape=(n, self.layout.nx)).toarray()
        sign = self._sign[nv:]
        M = sign[:, None] * A * self.x_scale
        lower = sign * self._fixed_b
        return M, lower, np.where(self._is_eq[nv:], lower, np.inf)

    # ---- matrices at one d -------------------------------------------------------------
    def _build(self, d: np.ndarray):
        """The QP at d, checked to be of this cell's shape."""
        sch = self.problem.schedule(d)
        key = self.problem.key_of(sch, d)
        if key != self.key:
            raise SolverError(f"the QP at d = {np.asarray(d).tolist()} s is not of the cell"
                              f" it is evaluated for: the cell margin is too small, or the "
                              f"schedule changes shape within a cell in a way this module "
                              f"does not know of")
        self.builds += 1
        return self.problem.core.problem.build(self.problem.state, sch)

    def _gather(self, qp) -> _Matrices:
        return _Matrices(qp.P_data[self._P_gather], qp.q, qp.const,
                         qp.A_data[self._A_gather],
                         np.concatenate([qp.l, qp.u])[self._b_gather])

    def _matrices(self, d: np.ndarray) -> _Matrices:
        qp = self._build(d)
        m = self._gather(qp)
        nv, nnz = self.num_varying, self._nnz_varying
        if not (np.array_equal(qp.l == qp.u, self.eq)
                and np.array_equal(np.isfinite(qp.l) & ~self.eq, self.lo)
                and np.array_equal(np.isfinite(qp.u) & ~self.eq, self.hi)
                and not np.any(qp.A_data[self._A_outside])
                and np.all(_same(m.A[nnz:], self._fixed_A))
                and np.all(_same(m.b[nv:], self._fixed_b))):
            raise SolverError(f"the QP's rows at d = {np.asarray(d).tolist()} s differ "
                              f"from its cell's")
        return m

    def inside(self, d: np.ndarray) -> Tuple[np.ndarray, bool]:
        """(the point where the segment from the centre to d leaves the cell, True), or
        (d, False) when d is inside."""
        v = d - self.center
        slack = self.h - self.G @ self.center
        rate = self.G @ v
        s = 1.0
        for sl, r in zip(slack, rate):
            if r > sl:
                s = min(s, sl / r)
        return (d, False) if s >= 1.0 else (self.center + s * v, True)

    def at(self, d: np.ndarray, gradients: bool
           ) -> Tuple[_Matrices, Optional[Tuple[_Matrices, _Matrices]]]:
        """(matrices, their derivatives in d1 and in d2 or None) at d, cached per d.

        Outside the cell: the first-order extension from the edge point `inside(d)`.
        The derivatives (4 builds) are made only when asked for or needed.
        """
        d = np.asarray(d, float)
        k = (float(d[0]), float(d[1]))
        entry = self._cache.get(k)
        if entry is None:
            p, moved = self.inside(d)
            entry = {"p": p, "m": self._matrices(p), "grads": None}
            if moved:
                grads = self._gradients(p)
                step = d - p
                entry["m"] = entry["m"].combine(grads[0], 1.0, step[0]).combine(
                    grads[1], 1.0, step[1])
                entry["grads"] = grads
            self._cache[k] = entry
            if len(self._cache) > _CACHE_SIZE:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(k)
        if gradients and entry["grads"] is None:
            entry["grads"] = self._gradients(entry["p"])
        return entry["m"], entry["grads"]

    def _gradients(self, p: np.ndarray) -> Tuple[_Matrices, _Matrices]:
        """Central differences of the matrices in d1 and in d2."""
        grads = []
        for i in range(2):
            e = np.zeros(2)
            e[i] = FD_STEP_S
            grads.append(self._matrices(p + e).combine(self._matrices(p - e),
                                                       0.5 / FD_STEP_S, -0.5 / FD_STEP_S))
        return grads[0], grads[1]

    # ---- the program's functions --------------------------------------------------------
    def pack(self, d, x) -> np.ndarray:
        """The program's variables z = [d / _D_SCALE_S, x / x_scale] of (d, x).

        Both scalings are for Ipopt's limited-memory BFGS, which converges in few
        iterations only on a well-conditioned problem: x / x_scale has unit curvature
        (`_jacobi_scale`), and durations in hundredths of a second took 2 to 5 times
        fewer iterations than in seconds on the hardest cells of the tests.
        """
        return np.concatenate([np.asarray(d, float) / _D_SCALE_S,
                               np.asarray(x, float) / self.x_scale])

    def unpack(self, z) -> Tuple[np.ndarray, np.ndarray]:
        """(d, x) of the program's variables z."""
        z = np.asarray(z, float)
        return _D_SCALE_S * z[:2], self.x_scale * z[2:]

    def cost_function(self, z):
        """1/2 x'Px + q'x + const at z (`pack`); float or AutoDiffXd."""
        zv, dz = _split(z)
        d, x = _D_SCALE_S * zv[:2], self.x_scale * zv[2:]
        m, grads = self.at(d, dz is not None)
        Px = self.P(m) @ x
        value = 0.5 * x @ Px + m.q @ x + m.const
        if dz is None:
            return value
        grad = np.empty(zv.size)
        for i, g in enumerate(grads):
            grad[i] = _D_SCALE_S * (0.5 * x @ (self.P(g) @ x) + g.q @ x + g.const)
        grad[2:] = self.x_scale * (Px + m.q)
        return AutoDiffXd(value, _chain(grad[None, :], dz)[0])

    def constraint_function(self, z):
        """The rows that depend on d, each A_eq x - l_eq (= 0), A_lo x - l_lo (>= 0) or
        u_hi - A_hi x (>= 0) (`bounds`), at z; float or AutoDiffXd."""
        zv, dz = _split(z)
        d, x = _D_SCALE_S * zv[:2], self.x_scale * zv[2:]
        m, grads = self.at(d, dz is not None)
        value = self._rows(m, x)
        if dz is None:
            return value
        J = np.empty((value.size, zv.size))
        for i, g in enumerate(grads):
            J[:, i] = _D_SCALE_S * self._rows(g, x)
        J[:, 2:] = 0.0
        J[self._J_rows, self._J_cols] = self._J_factor * m.A[:self._nnz_varying]
        return InitializeAutoDiff(value[:, None], _chain(J, dz)).ravel()

    def _rows(self, m: _Matrices, x: np.ndarray) -> np.ndarray:
        nv = self.num_varying
        return self._sign[:nv] * (self.A(m) @ x - m.b[:nv])

    def bounds(self) -> Tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of the constraint function's rows: 0 <= row, = 0 for an
        equality."""
        eq = self._is_eq[:self.num_varying]
        return np.zeros(eq.size), np.where(eq, 0.0, np.inf)

    def sparsity(self) -> List[Tuple[int, int]]:
        """(row, variable) pairs of the constraint function's Jacobian that may be
        nonzero."""
        rows, cols = np.nonzero(self.pattern[:self.num_varying])
        pairs = [(int(r), int(c) + 2) for r, c in zip(rows, cols)]
        pairs += [(r, k) for r in range(self.num_varying) for k in (0, 1)]
        return sorted(pairs)


_ROUNDING = 1e-12
"""Relative difference below which two builds' entries are the same number: a constant
entry computed from d differs between builds by rounding alone (an interval's length
d-independent as the difference of two d-dependent node times, ~1e-17), an entry that
depends on d by ~1e-5 between the builds 1e-5 s apart of `_Cell`."""


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Entry by entry: a and b equal to `_ROUNDING` relative (of max(1, |b|))."""
    return np.abs(a - b) <= _ROUNDING * np.maximum(1.0, np.abs(b))


def _jacobi_scale(qp) -> np.ndarray:
    """x = x_scale * y with unit curvature of the cost along every y it curves.

    Ipopt (through Drake) approximates the Hessian by limited-memory BFGS, which
    converges in few iterations only on a well-conditioned problem: on this one the
    reduced Hessian's condition number falls from ~1e7 with the QP's own x_scale to ~20.
    Variables the cost does not curve keep the QP's x_scale.
    """
    diag = np.diag(qp.P)
    scale = qp.x_scale.copy()
    curved = diag > 1e-12 * max(1.0, float(np.max(diag)))
    scale[curved] = 1.0 / np.sqrt(diag[curved])
    return scale


def _chain(J: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """J @ dz, skipping the product when dz is the identity (Drake's usual input)."""
    n = dz.shape[0]
    if dz.shape[1] == n and np.count_nonzero(dz) == n and np.all(np.diagonal(dz) == 1.0):
        return J
    return J @ dz


def _split(z):
    """(values, derivatives or None) of a float or AutoDiffXd vector."""
    z = np.asarray(z)
    if z.dtype == object:
        return ExtractValue(z).ravel(), ExtractGradient(z)
    return z.astype(float), None


# ---- cells ------------------------------------------------------------------------------
def _touchdown_coefficients(num_steps: int, double_support_s: float
                            ) -> Tuple[np.ndarray, np.ndarray]:
    """(C, b) with t_j = C_j . d + b_j, the touch-down times of the gait model (19)
    (`schedule`): t_0 = d1, t_j = d1 + j (d2 + double_support_s), d2 being the
    swing of a later step and each lifting off double_support_s after the touch-down
    before it."""
    j = np.arange(num_steps, dtype=float)
    return np.stack([np.ones(num_steps), j], 1).reshape(-1, 2), j * double_support_s


def _events(schedule) -> np.ndarray:
    """The schedule's times: its nodes, then every lift-off, then every touch-down (s)."""
    return np.concatenate([schedule.node_times_s, [s.liftoff_s for s in schedule.steps],
                           [s.touchdown_s for s in schedule.steps]])


def _multiple(value: float, T: float) -> int:
    """The number of whole periods T in value (s), rounding-proof at a multiple."""
    return int(math.floor(value / T + 1e-9))


def _chebyshev_center(G, h, box) -> Tuple[Optional[np.ndarray], float]:
    """The centre and radius of the largest disc in {G d <= h} within the box (a fixed
    duration is held at its value), by an LP."""
    rows, rhs = [np.asarray(G, float).reshape(-1, 2)], [np.asarray(h, float)]
    for k, (lo, hi) in enumerate(box):
        if hi - lo > 1e-12:
            e = np.zeros(2)
            e[k] = 1.0
            rows.append(np.array([e, -e]))
            rhs.append(np.array([hi, -lo]))
    Gb, hb = np.vstack(rows), np.concatenate(rhs)
    norms = np.linalg.norm(Gb, axis=1)
    res = linprog([0, 0, -1], A_ub=np.hstack([Gb, norms[:, None]]), b_ub=hb,
                  bounds=[box[0], box[1], (0, None)], method="highs")
    if res.status != 0:
        return None, -1.0
    return res.x[:2], float(res.x[2])


def _prune(G: np.ndarray, h: np.ndarray, box) -> Tuple[np.ndarray, np.ndarray]:
    """G d <= h without the rows that the box and the other rows imply."""
    norms = np.linalg.norm(G, axis=1)
    G, h = G / norms[:, None], h / norms
    corners = np.array([[a, c] for a in box[0] for c in box[1]])
    keep = np.max(corners @ G.T, axis=0) > h + 1e-12
    G, h = G[keep], h[keep]
    _, first = np.unique(np.round(np.hstack([G, h[:, None]]), 12), axis=0,
                         return_index=True)
    G, h = G[np.sort(first)], h[np.sort(first)]
    r = 0
    while r < len(h) and len(h) > 1:
        others = np.delete(np.arange(len(h)), r)
        res = linprog(-G[r], A_ub=G[others], b_ub=h[others], bounds=list(box),
                      method="highs")
        if res.status == 0 and -res.fun <= h[r] + 1e-12:
            G, h = G[others], h[others]
        else:
            r += 1
    return G, h


class _Problem:
    """The problem of one reference solve, and its cells of d.

    The cells do not assume how `build_schedule` lays out its grid; they only assume
    that it compares times that are multiples of T apart from the plan's start, the
    touch-downs or the horizon's end, and that the step swinging on an interval is the
    one whose swing holds the interval's midpoint. The key of the cell of d therefore
    holds the schedule's shape, the multiple of T below every touch-down time and below
    every interval's length, and the side of every lift-off and touch-down that every
    interval's midpoint lies on. The polygon of a cell keeps all of these as they are
    (each time `margin` from where it would change); its rows come from the node and
    event times as affine functions of d, which are read off schedules at perturbed d.
    Every build in a cell is checked to have the cell's key, and its rows and pattern.
    """

    def __init__(self, core: BalanceMpcCore, state: MeasuredState, gait: GaitState,
                 t: float, first_foot: int, keep_stepping: bool):
        self.core, self.state, self.gait, self.t = core, state, gait, t
        self.first_foot, self.keep_stepping = first_foot, keep_stepping
        self.box = core.duration_bounds(gait, t)
        m = core.mpc
        steps_max = int(math.ceil(m.horizon_s / m.min_step_duration_s)) + 2
        # A finite difference in d2 moves t_j by j h: the margin keeps every compared
        # time +- j h on its side (build_schedule snaps within _SNAP_S).
        self.margin = 2 * _SNAP_S + 1.5 * FD_STEP_S * steps_max
        self.cells: Dict[tuple, Optional[_Cell]] = {}
        self.ipopt_solves = 0

    def schedule(self, d):
        return self.core.schedule_for(self.gait, self.t, float(d[0]), float(d[1]),
                                      self.first_foot, self.keep_stepping)

    def key_of(self, schedule, d) -> tuple:
        """The key of the cell of d (whose schedule is given)."""
        T, N = self.core.mpc.period_s, self.core.mpc.horizon_intervals
        d = np.asarray(d, float)
        bands = []
        C, b = _touchdown_coefficients(len(schedule.steps), self.core.mpc.double_support_s)
        for j, (c, off, s) in enumerate(zip(C, b, schedule.steps)):
            tj = float(c @ d + off)
            if schedule.touchdown_node[j] >= 0 and abs(s.touchdown_s - tj) > 2 * _SNAP_S:
                raise SolverError(f"step {j} touches down at {s.touchdown_s} s, not at "
                                  f"d1 + {j} (d2 + double_support_s) = {tj} s as the "
                                  f"gait model has it")
            bands.append(min(_multiple(tj, T), N))
        lengths = tuple(_multiple(dt, T) for dt in schedule.dt)
        times = schedule.node_times_s
        mids = 0.5 * (times[:-1] + times[1:])
        events = _events(schedule)[times.size:]
        sides = np.sign(mids[:, None] - events[None, :]).astype(int)
        return (schedule.n, len(schedule.steps), schedule.keep_stepping,
                tuple(schedule.touchdown_node), tuple(schedule.swing_of_interval.tolist()),
                tuple(bands), lengths, sides.tobytes())

    def key_at(self, d) -> tuple:
        return self.key_of(self.schedule(d), d)

    def cell_at(self, d) -> Optional[_Cell]:
        """The cell containing d, or None when d is within the margin of its edge or
        the cell is thinner than the margins."""
        d = np.asarray(d, float)
        key = self.key_at(d)
        if key not in self.cells:
            affine = self._affine(d, key)
            if affine is None:
                return None
            G, h = self._polygon(d, key, *affine)
            center, radius = _chebyshev_center(G, h, self.box)
            self.cells[key] = None if center is None or radius <= 0 else \
                _Cell(self, key, G, h, center)
        return self.cells[key]

    def cell_near(self, d) -> Tuple[_Cell, np.ndarray]:
        """A cell at d, or just beside it when d lies on an edge: (cell, a point inside
        its polygon near d)."""
        d = np.asarray(d, float)
        (lo1, hi1), (lo2, hi2) = self.box
        r = 4 * self.margin
        for p in [d] + [d + r * np.array([math.cos(a), math.sin(a)])
                        for a in np.pi / 4 * np.arange(8) + np.pi / 8]:
            p = np.array([np.clip(p[0], lo1, hi1), np.clip(p[1], lo2, hi2)])
            cell = self.cell_at(p)
            if cell is not None:
                p, _ = cell.inside(p)
                return cell, 0.99 * p + 0.01 * cell.center   # strictly inside
        raise SolverError(f"no usable cell of the durations at {d.tolist()} s")

    def _affine(self, d: np.ndarray, key: tuple
                ) -> Optional[Tuple[np.ndarray, np.ndarray]]:
        """(C, b) with events = C d + b inside the cell of d (C is integer), or None
        when d is too close to the cell's edge to tell."""
        e0 = _events(self.schedule(d))
        C = np.zeros((e0.size, 2))
        for k in range(2):
            for eps in (1e-4, -1e-4, 1e-5, -1e-5, 3e-6, -3e-6):
                q = d.copy()
                q[k] += eps
                sch = self.schedule(q)
                if self.key_of(sch, q) == key:
                    rate = (_events(sch) - e0) / eps
                    C[:, k] = np.round(rate)
                    if np.max(np.abs(rate - C[:, k])) > 1e-3:
                        raise SolverError(f"the schedule's times are not affine in d near "
                                          f"d = {d.tolist()} s (rates {rate.tolist()})")
                    break
            else:
                return None
        return C, e0 - C @ d

    def _polygon(self, d: np.ndarray, key: tuple, C: np.ndarray, b: np.ndarray):
        """G d <= h of the cell of d (events = C d + b there), without redundant rows."""
        T, N = self.core.mpc.period_s, self.core.mpc.horizon_intervals
        sch = self.schedule(d)
        n, M, mg = sch.n, len(sch.steps), self.margin
        rows = []                          # (c, b, lo, hi): lo <= c . d + b <= hi

        def band(c, off, value, k_max=None):
            k = _multiple(value, T)
            if k_max is not None and k >= k_max:
                rows.append((c, off, k_max * T + mg, math.inf))
            else:
                rows.append((c, off, max(k * T, 0.0) + mg, (k + 1) * T - mg))

        for c, off in zip(*_touchdown_coefficients(M, self.core.mpc.double_support_s)):
            band(c, off, float(c @ d + off), N)
        nodes = C[:n + 1], b[:n + 1]
        events = C[n + 1:], b[n + 1:]
        for i in range(n):
            c, off = nodes[0][i + 1] - nodes[0][i], nodes[1][i + 1] - nodes[1][i]
            if np.any(c):
                band(c, off, float(c @ d + off))
            mc, moff = 0.5 * (nodes[0][i] + nodes[0][i + 1]), 0.5 * (nodes[1][i]
                                                                     + nodes[1][i + 1])
            for ec, eoff in zip(*events):
                c, off = mc - ec, moff - eoff
                if np.any(c):
                    if c @ d + off > 0:
                        rows.append((c, off, mg, math.inf))
                    else:
                        rows.append((c, off, -math.inf, -mg))
        G, h = [], []
        for c, off, lo, hi in rows:
            if math.isfinite(hi):
                G.append(c)
                h.append(hi - off)
            if math.isfinite(lo):
                G.append(-c)
                h.append(off - lo)
        return _prune(np.array(G, float).reshape(-1, 2), np.array(h, float), self.box)

    def neighbours(self, cell: _Cell, point: np.ndarray, directions) -> List[np.ndarray]:
        """Points of the cells met first along rays from `point` (inside `cell`), one
        per cell not yet known, within the duration bounds."""
        (lo1, hi1), (lo2, hi2) = self.box
        probes, keys = [], []
        for v in directions:
            v = np.asarray(v, float)
            v = v / np.linalg.norm(v)
            rate = cell.G @ v
            slack = cell.h - cell.G @ point
            s = min((sl / r for sl, r in zip(slack, rate) if r > 1e-12), default=math.inf)
            if not math.isfinite(s):
                continue
            probe = point + (max(s, 0.0) + 3 * self.margin) * v
            if not (lo1 <= probe[0] <= hi1 and lo2 <= probe[1] <= hi2):
                continue
            k = self.key_at(probe)
            if k != cell.key and k not in keys:
                keys.append(k)
                probes.append(probe)
        return probes

    def solve_cell(self, cell: _Cell, d_start: np.ndarray,
                   x_start: Optional[np.ndarray] = None) -> CellResult:
        """Ipopt on one cell, from d_start (brought into the cell) and x_start (by
        default the QP's optimum at that d, by Clarabel; the motion with zero jerks
        when that QP has none)."""
        start = time.perf_counter()
        d0, _ = cell.inside(np.asarray(d_start, float))
        d0 = 0.99 * d0 + 0.01 * cell.center      # strictly inside
        nx = cell.layout.nx
        prog = MathematicalProgram()
        d = prog.NewContinuousVariables(2, "d")
        y = prog.NewContinuousVariables(nx, "y")
        z = np.concatenate([d, y])
        (lo1, hi1), (lo2, hi2) = self.box
        prog.AddBoundingBoxConstraint(np.array([lo1, lo2]) / _D_SCALE_S,
                                      np.array([hi1, hi2]) / _D_SCALE_S, d)
        if cell.h.size:
            prog.AddLinearConstraint(cell.G * _D_SCALE_S, np.full(cell.h.size, -np.inf),
                                     cell.h, d)
        prog.AddCost(cell.cost_function, z)
        M, lower, upper = cell.fixed_rows()
        if lower.size:
            prog.AddLinearConstraint(M, lower, upper, y)
        binding = prog.AddConstraint(cell.constraint_function, *cell.bounds(), z)
        binding.evaluator().SetGradientSparsityPattern(cell.sparsity())
        if x_start is None:
            # The QP's optimum at d0 by Clarabel (not the production solver): Ipopt
            # then moves d and x together from a point that is optimal in x, in about
            # a tenth of the evaluations the zero-jerk motion takes (rest_0.8's start
            # cell: 857 against 8527, the same cell optimum to 1e-12).
            _, x_start = exact_qp_solution(self.core.problem.build(
                self.state, self.schedule(d0)))
            if x_start is None:  # no QP optimum at d0: the zero-jerk motion
                x_start = _rest_guess(self, cell, d0)
        prog.SetInitialGuess(z, cell.pack(d0, x_start))
        options = SolverOptions()
        for k, v in _IPOPT_OPTIONS:
            options.SetOption(IpoptSolver.id(), k, v)
        solver = IpoptSolver()
        for attempt in range(_ATTEMPTS):  # noqa: B007 (reported after the loop)
            result = solver.Solve(prog, None, options)
            self.ipopt_solves += 1
            if result.is_success():
                break
            # A stall of the quasi-Newton iterations (an error in the step computation,
            # the iteration limit): start afresh from where it stopped.
            prog.SetInitialGuess(z, result.get_x_val())
        dv, x = cell.unpack(result.GetSolution(z))
        details = result.get_solver_details()
        status = f"{result.get_solution_result()} ({details.ConvertStatusToString()}" \
                 f"{', restarted' if attempt else ''})"
        active = [i for i, r in enumerate(cell.h - cell.G @ dv) if r < 1e-7]
        return CellResult(cell.key, float(dv[0]), float(dv[1]),
                          float(result.get_optimal_cost()), x, result.is_success(), status,
                          active, time.perf_counter() - start)


def _rest_guess(problem: _Problem, cell: _Cell, d: np.ndarray) -> np.ndarray:
    """An initial x that owes nothing to the production QP solver: the motion with zero
    jerks from the measured state (it meets the dynamics rows), the feet where they are.
    """
    sch = problem.schedule(d)
    L = cell.layout
    x = np.zeros(L.nx)
    for axis, s0 in ((0, problem.state.com), (1, problem.state.trunk)):
        p0, v0, a0 = np.asarray(s0, float)
        for i, ti in enumerate(sch.node_times_s):
            x[L.state(i, 3 * axis)] = p0 + v0 * ti + 0.5 * a0 * ti * ti
            x[L.state(i, 3 * axis + 1)] = v0 + a0 * ti
            x[L.state(i, 3 * axis + 2)] = a0
    for j, s in enumerate(sch.steps):
        x[L.foot(j)] = float(problem.state.feet[s.foot, 0])
    return x


def _scan_starts(problem: _Problem) -> List[np.ndarray]:
    """Where Ipopt starts: the local minima of the QP's optimal cost on a grid of
    (d1, d2) (spacing about `_SCAN_STEP_S`) over the duration bounds, the best first,
    those within `_BASIN_BAND` of the best, at most `_MAX_STARTS` (each grid point a QP,
    core.solve_schedule).

    The cost has several basins (a second step soon, or as late as allowed) and a kink
    wherever a node appears or goes, so no one start is enough.
    """
    axes = []
    for k, (lo, hi) in enumerate(problem.box):
        if k == 1 and not problem.keep_stepping:
            axes.append(np.array([0.5 * (lo + hi)]))      # d2 plays no part
        else:
            axes.append(np.linspace(lo, hi, max(1, int(round((hi - lo) / _SCAN_STEP_S))
                                                + 1)))
    cost = np.full((axes[0].size, axes[1].size), math.inf)
    for i, a in enumerate(axes[0]):
        for j, b in enumerate(axes[1]):
            d = (float(a), float(b))
            cost[i, j] = problem.core.solve_schedule(problem.state, problem.schedule(d),
                                                     *d).cost
    if not np.isfinite(cost).any():
        raise SolverError("no point of the duration grid has a feasible QP")
    padded = np.pad(cost, 1, constant_values=math.inf)
    minima = []
    for i in range(cost.shape[0]):
        for j in range(cost.shape[1]):
            around = padded[i:i + 3, j:j + 3]
            if math.isfinite(cost[i, j]) and cost[i, j] <= around.min():
                minima.append((cost[i, j], i, j))
    minima.sort()
    best = minima[0][0]
    return [np.array([axes[0][i], axes[1][j]]) for c, i, j in minima[:_MAX_STARTS]
            if c <= best + _BASIN_BAND * abs(best)]


_BLOCK = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


def _search_basin(problem: _Problem, d0: np.ndarray, results: Dict[tuple, CellResult]
                  ) -> None:
    """Ipopt on the cell of d0 and on the cells first met from d0 in the 8 directions of
    a 3 x 3 block; then, while the best of these lies on a cell's edge, on the cells
    across that edge (at most `_MAX_WALK`). Adds to `results`, by cell key."""
    first, p0 = problem.cell_near(d0)
    directions = _BLOCK if problem.keep_stepping else ((1, 0), (-1, 0))
    # (point, start d, start x): the block starts from the start point; a cell across
    # the best solution's edge starts from that solution.
    queue: List[Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]] = [(p, p0, None) for p in
             [p0] + problem.neighbours(first, first.inside(p0)[0], directions)]
    mine: List[tuple] = []
    walked = 0
    while queue:
        point, d_start, x_start = queue.pop(0)
        cell = problem.cell_at(point)
        if cell is None or cell.key in mine:
            continue
        mine.append(cell.key)
        if cell.key not in results:
            r = results[cell.key] = problem.solve_cell(cell, d_start, x_start)
            _log.debug("cell %d at (%.4f, %.4f) s: (%.5f, %.5f) s, cost %.7f, %s, "
                       "edges %s, %.1f s", len(results), *cell.center, r.d1, r.d2, r.cost,
                       r.status, r.on_edge, r.iterations_time_s)
        if queue:
            continue
        ok = [results[k] for k in mine if results[k].success]
        if not ok or walked >= _MAX_WALK:
            break
        best = min(ok, key=lambda r: r.cost)
        if best.on_edge:
            cell = problem.cells[best.key]
            assert cell is not None  # a cell that was solved
            point, _ = cell.inside(np.array([best.d1, best.d2]))
            normals = [cell.G[i] for i in best.on_edge]
            if len(normals) > 1:
                normals.append(sum(normals))
            fresh = [p for p in problem.neighbours(cell, point, normals)
                     if problem.key_at(p) not in mine]
            walked += len(fresh)
            queue.extend((p, point, best.x) for p in fresh)


def solve_durations_with_ipopt(core: BalanceMpcCore, state: MeasuredState,
                               gait: GaitState, t: float, first_foot: int, *,
                               keep_stepping: bool = True,
                               d_guess: Optional[Tuple[float, float]] = None
                               ) -> IpoptReference:
    """The durations and QP variables minimising (21) jointly, by Ipopt, cell by cell.

    From each start point (`d_guess`, or the best local minima of a grid scan): Ipopt
    on the start point's cell and on the cells around it, then on the cells across the
    edge the best solution lies on, while it lies on one (see `_search_basin`). The
    best solution of all is returned, and its cost is checked against the QP's at its
    durations.

    Args:
        core: the planner core (its problem, schedule and bounds are used).
        state: measured state.
        gait: gait state (after advancing it to t).
        t: time (s).
        first_foot: the foot of the first step.
        keep_stepping: the schedule keeps stepping after the first step (else d2 plays
            no part).
        d_guess: the one start point (d1 left, d2) (s); by default the local minima of
            a 0.025 s grid scan (`_scan_starts`).

    Returns:
        The best solution found.

    Raises:
        SolverError: when Ipopt succeeds in no cell.
    """
    start = time.perf_counter()
    problem = _Problem(core, state, gait, t, first_foot, keep_stepping)
    (lo1, hi1), (lo2, hi2) = problem.box
    starts = _scan_starts(problem) if d_guess is None else \
        [np.array([np.clip(d_guess[0], lo1, hi1), np.clip(d_guess[1], lo2, hi2)], float)]
    results: Dict[tuple, CellResult] = {}
    for d0 in starts:
        _search_basin(problem, d0, results)
    ok = [r for r in results.values() if r.success]
    if not ok:
        raise SolverError("Ipopt succeeded in no cell: " + "; ".join(
            f"{r.d1:.4f}, {r.d2:.4f}: {r.status}" for r in results.values()))
    best = min(ok, key=lambda r: r.cost)
    schedule = problem.schedule((best.d1, best.d2))
    # The production QP on a fresh core, without the warm starts the scan left (OSQP
    # answers that undercut the optimum by 4e-5 with 2e-6 violations were once accepted;
    # qp_solver's KKT acceptance now sends those to Clarabel).
    fresh = BalanceMpcCore(core.body, core.weights, core.mpc)
    qp_cost = fresh.solve_schedule(state, schedule, best.d1, best.d2).cost
    exact = exact_qp_cost(core.problem.build(state, schedule))
    return IpoptReference(
        d1=best.d1, d2=best.d2, cost=best.cost, x=best.x, success=best.success,
        solver_status=best.status, wall_time_s=time.perf_counter() - start,
        ipopt_solves=problem.ipopt_solves, qp_cost=qp_cost,
        qp_cost_gap=abs(best.cost - qp_cost) / max(1.0, abs(qp_cost)),
        exact_qp_cost=exact,
        exact_qp_cost_gap=abs(best.cost - exact) / max(1.0, abs(exact)),
        starts=[(float(p[0]), float(p[1])) for p in starts],
        cells=list(results.values()))


_EXACT_TOLERANCE = 1e-10
"""Clarabel's feasibility and gap tolerances in `exact_qp_solution`. Its defaults
(1e-8) leave up to 7e-6 m of violation on the sparse QP of a long schedule (Fig 1's
0.1 s steps: the CoP rows at the nodes and at the midpoints between them are nearly
parallel), and a cost below the true optimum by 7e-6 relative."""


def exact_qp_solution(qp):
    """A QP solved by Clarabel (an interior-point method, through Drake) on a
    MathematicalProgram of its own, to `_EXACT_TOLERANCE`: a check that does not rest
    on the production path's solvers. Returns (optimal cost, x), or (inf, None) when
    Clarabel does not succeed."""
    prog = MathematicalProgram()
    x = prog.NewContinuousVariables(qp.num_variables, "x")
    prog.AddQuadraticCost(qp.P, qp.q, qp.const, x, is_convex=True)
    rows = np.isfinite(qp.l) | np.isfinite(qp.u)
    prog.AddLinearConstraint(qp.A[rows], qp.l[rows], qp.u[rows], x)
    options = SolverOptions()
    for name in ("tol_feas", "tol_gap_abs", "tol_gap_rel"):
        options.SetOption(ClarabelSolver.id(), name, _EXACT_TOLERANCE)
    result = ClarabelSolver().Solve(prog, None, options)
    if not result.is_success():
        return math.inf, None
    return float(result.get_optimal_cost()), np.asarray(result.GetSolution(x), float)


def exact_qp_cost(qp) -> float:
    """The optimal cost of a QP by Clarabel (see exact_qp_solution), inf on failure."""
    return exact_qp_solution(qp)[0]
