"""Solving the planner's QPs: built once per shape, updated and warm-started per tick.

For each QP shape (interval count, step count, touch-down nodes) a `QpWorkspace` holds
a MathematicalProgram with one QuadraticCost and one LinearConstraint over all the
variables (the problem as Drake states it, for any of Drake's solvers) and a persistent
`osqp.OSQP` workspace set up once from that program's matrices. Each tick only the
coefficients change: `osqp.update()` then a warm-started `solve()`, which Drake's
OsqpSolver cannot do (it re-runs OSQP's setup on every Solve).

A workspace keeps the sparsity pattern it was set up with; new coefficients that fit it
are an `update()`, and a nonzero outside it widens the pattern (the union) with one new
setup, so the pattern settles after a few ticks. OSQP sees a preconditioned copy: variables scaled
by `x_scale` (the planner scales its jerks by T^2, which takes OSQP from ~15000 to ~200
iterations on this problem) and constraint rows normalised to unit length. The program
keeps the physical variables.

OSQP near the limits of feasibility can report false infeasibility with loose
tolerances; a failed OSQP solve is therefore re-checked with Drake's Clarabel (an
interior-point solver) on the same MathematicalProgram before it is believed.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Dict, Optional

import numpy as np
import osqp
import scipy.sparse as sp
from pydrake.solvers import (ClarabelSolver, IpoptSolver, MathematicalProgram,
                             OsqpSolver, SolverOptions)

_log = logging.getLogger("balance_mpc.planner")

OSQP_SETTINGS = dict(
    verbose=False, eps_abs=1e-3, eps_rel=1e-3, eps_prim_inf=1e-7, eps_dual_inf=1e-7,
    max_iter=4000, polishing=True, polish_refine_iter=5, scaling=10, adaptive_rho=True,
    check_termination=5,
)
"""ADMM to a moderate tolerance, then OSQP's polishing: a KKT solve on the active set
that makes the solution exact (3e-9 relative to Clarabel on the planner's QPs) in ~40
iterations instead of ~500 at eps = 1e-7. A solve whose polishing fails (about 1 in 8)
is redone by Clarabel, which costs a few ms where tight OSQP tolerances cost hundreds.
(Loose tolerances without polishing understate the limits.)"""

_INF = 1e20


@dataclass
class QpSolution:
    """Result of one QP solve.

    Attributes:
        success: whether a solution meeting the constraints was found.
        x: the solution (None when not successful).
        cost: the optimal cost, including the constant term (inf when unsuccessful).
        solver: which solver produced it ("osqp", "clarabel", ...).
        status: the solver's own status text.
        iterations: solver iterations (-1 if unknown).
        solve_time_s: wall time (s).
        polished: OSQP's polishing succeeded (the solution is exact); always True for
            the interior-point solvers.
    """

    success: bool
    x: Optional[np.ndarray]
    cost: float
    solver: str
    status: str
    iterations: int
    solve_time_s: float
    polished: bool = True


def _pattern(mask: np.ndarray):
    """(rows, cols) of a boolean mask, in CSC order (by column, then row)."""
    rows, cols = np.nonzero(mask)
    order = np.lexsort((rows, cols))
    return rows[order], cols[order]


class QpWorkspace:
    """One QP shape: its MathematicalProgram and its persistent OSQP workspace."""

    def __init__(self, nx: int, nc: int, masks=None):
        """Args: nx, nc: the QP's size; masks: optional (P upper, A) boolean structural
        patterns to set OSQP up with, so that later coefficients never widen it."""
        self.nx, self.nc = nx, nc
        self.prog = MathematicalProgram()
        self.x = self.prog.NewContinuousVariables(nx, "x")
        self.cost = self.prog.AddQuadraticCost(np.eye(nx), np.zeros(nx), 0.0, self.x,
                                               is_convex=True)
        self.constraint = self.prog.AddLinearConstraint(
            np.zeros((nc, nx)), -np.inf * np.ones(nc), np.inf * np.ones(nc), self.x)
        self._p_mask = np.zeros((nx, nx), bool) if masks is None else masks[0].copy()
        self._a_mask = np.zeros((nc, nx), bool) if masks is None else masks[1].copy()
        self._p_rows = self._p_cols = self._a_rows = self._a_cols = None
        self.setups = 0
        self._osqp: Optional[osqp.OSQP] = None
        self._last_x: Optional[np.ndarray] = None
        self._last_y: Optional[np.ndarray] = None
        self._program_current = False
        self._P = self._q = self._A = self._l = self._u = None
        self._const = 0.0

    def _csc(self, M, rows, cols, shape):
        data = M[rows, cols]
        counts = np.bincount(cols, minlength=shape[1])
        indptr = np.concatenate([[0], np.cumsum(counts)])
        return sp.csc_matrix((data, rows, indptr), shape=shape)

    def set_coefficients(self, P, q, const, A, l, u, x_scale=None) -> None:
        """New cost and constraint coefficients (the program is synced lazily).

        Args:
            P, q, const, A, l, u: the QP in physical variables.
            x_scale: (nx,) positive variable scaling for OSQP (x = x_scale * x_osqp).
        """
        self._P, self._q, self._const = P, q, const
        self._A, self._l, self._u = A, np.clip(l, -_INF, _INF), np.clip(u, -_INF, _INF)
        s = np.ones(self.nx) if x_scale is None else np.asarray(x_scale, float)
        As = A * s[None, :]
        rn = np.linalg.norm(As, axis=1)
        rn[rn == 0] = 1.0
        self._s = s
        self._Ps = P * np.outer(s, s)
        self._qs = q * s
        self._As = As / rn[:, None]
        self._ls = np.clip(l / rn, -_INF, _INF)
        self._us = np.clip(u / rn, -_INF, _INF)
        self._program_current = False

    def sync_program(self) -> MathematicalProgram:
        """Writes the current coefficients into the MathematicalProgram and returns it."""
        if not self._program_current:
            self.cost.evaluator().UpdateCoefficients(
                new_Q=self._P, new_b=self._q, new_c=self._const, is_convex=True)
            lb = np.where(self._l <= -_INF, -np.inf, self._l)
            ub = np.where(self._u >= _INF, np.inf, self._u)
            self.constraint.evaluator().UpdateCoefficients(new_A=self._A, new_lb=lb,
                                                           new_ub=ub)
            self._program_current = True
        return self.prog

    def solve_osqp(self, warm_start: Optional[np.ndarray] = None) -> QpSolution:
        """The fast path: update the persistent OSQP workspace and solve, warm-started."""
        start = time.perf_counter()
        # A nonzero outside the pattern? Counting is enough: the pattern's entries are
        # gathered for the update anyway, and a full boolean scan costs more.
        fits = self._osqp is not None and \
            np.count_nonzero(np.triu(self._Ps)) == \
            np.count_nonzero(self._Ps[self._p_rows, self._p_cols]) and \
            np.count_nonzero(self._As) == \
            np.count_nonzero(self._As[self._a_rows, self._a_cols])
        if not fits:
            self._p_mask |= np.triu(self._Ps != 0.0)
            self._p_mask[np.diag_indices(self.nx)] = True
            self._a_mask |= self._As != 0.0
            self._p_rows, self._p_cols = _pattern(self._p_mask)
            self._a_rows, self._a_cols = _pattern(self._a_mask)
            self.setups += 1
            self._osqp = osqp.OSQP()
            self._osqp.setup(self._csc(self._Ps, self._p_rows, self._p_cols,
                                       (self.nx, self.nx)),
                             self._qs, self._csc(self._As, self._a_rows, self._a_cols,
                                                 (self.nc, self.nx)),
                             self._ls, self._us, **OSQP_SETTINGS)
        else:
            self._osqp.update(Px=self._Ps[self._p_rows, self._p_cols], q=self._qs,
                              Ax=self._As[self._a_rows, self._a_cols], l=self._ls,
                              u=self._us)
        x0 = warm_start if warm_start is not None else self._last_x
        if x0 is not None and x0.shape == (self.nx,):
            if self._last_y is not None:
                self._osqp.warm_start(x=x0 / self._s, y=self._last_y)
            else:
                self._osqp.warm_start(x=x0 / self._s)
        res = self._osqp.solve(raise_error=False)
        status = res.info.status
        ok = res.info.status_val in (1, 2) and res.x is not None \
            and np.all(np.isfinite(res.x))  # solved, solved inaccurate
        x = self._s * np.asarray(res.x, float) if ok else None
        if ok:
            self._last_x, self._last_y = x.copy(), np.asarray(res.y, float).copy()
            viol = max(0.0, np.max(self._l - self._A @ x), np.max(self._A @ x - self._u))
            if viol > 1e-4:
                ok, x = False, None
                status = f"{status} (violation {viol:.2e})"
        cost = float(0.5 * x @ self._P @ x + self._q @ x + self._const) if ok else np.inf
        return QpSolution(ok, x, cost, "osqp", status, int(res.info.iter),
                          time.perf_counter() - start,
                          polished=bool(ok and res.info.status_polish == 1))

    def solve_drake(self, solver_name: str = "clarabel") -> QpSolution:
        """A solve through Drake's MathematicalProgram with another solver.

        Args:
            solver_name: "clarabel" (interior point), "osqp" (Drake's OsqpSolver, which
                sets OSQP up anew), or "ipopt".
        """
        start = time.perf_counter()
        prog = self.sync_program()
        solver = {"clarabel": ClarabelSolver, "osqp": OsqpSolver,
                  "ipopt": IpoptSolver}[solver_name]()
        options = SolverOptions()
        if solver_name == "osqp":
            for k, v in (("eps_abs", 1e-7), ("eps_rel", 1e-7), ("polishing", 1),
                         ("max_iter", 20000)):
                options.SetOption(OsqpSolver.id(), k, v)
        result = solver.Solve(prog, None, options)
        ok = result.is_success()
        x = np.asarray(result.GetSolution(self.x), float) if ok else None
        cost = float(result.get_optimal_cost()) if ok else np.inf
        return QpSolution(ok, x, cost, solver_name, str(result.get_solution_result()),
                          -1, time.perf_counter() - start)


class QpSolverCache:
    """Workspaces by QP shape: a shape seen before reuses its factorised workspace."""

    def __init__(self, masks=None):
        """Args: masks: structural (P upper, A) patterns for workspaces of that size."""
        self._workspaces: Dict[tuple, QpWorkspace] = {}
        self._masks = masks

    def __len__(self) -> int:
        return len(self._workspaces)

    def workspace(self, key: tuple, nx: int, nc: int) -> QpWorkspace:
        full = (key, nx, nc)
        ws = self._workspaces.get(full)
        if ws is None:
            masks = self._masks if self._masks is not None and \
                self._masks[1].shape == (nc, nx) else None
            ws = self._workspaces[full] = QpWorkspace(nx, nc, masks)
        return ws

    def solve(self, qp, key: tuple, *, verify_failure: bool = True,
              warm_start: Optional[np.ndarray] = None) -> QpSolution:
        """Solves a `Qp` (from MpcProblem.build) with OSQP; a failure is re-checked.

        Args:
            qp: the QP.
            key: its shape key.
            verify_failure: re-solve with Clarabel when OSQP fails, before reporting it.
            warm_start: a primal guess (defaults to this shape's last solution).
        """
        ws = self.workspace(key, qp.num_variables, qp.num_constraints)
        ws.set_coefficients(qp.P, qp.q, qp.const, qp.A, qp.l, qp.u, qp.x_scale)
        sol = ws.solve_osqp(warm_start)
        if sol.success and not sol.polished:
            exact = ws.solve_drake("clarabel")
            if exact.success and qp.max_violation(exact.x) < 1e-5:
                exact.solve_time_s += sol.solve_time_s
                return exact
            return sol
        if not sol.success and verify_failure:
            second = ws.solve_drake("clarabel")
            if second.success and qp.max_violation(second.x) < 1e-5:
                _log.debug("OSQP reported %s; Clarabel solved it", sol.status)
                return second
            return QpSolution(False, None, np.inf, "osqp+clarabel",
                              f"osqp: {sol.status}; clarabel: {second.status}",
                              sol.iterations, sol.solve_time_s + second.solve_time_s)
        return sol
