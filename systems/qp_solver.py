"""Solving the planner's QPs: set up once per layout, updated and warm-started per QP.

Every QP of one padded layout has the same sparsity (`mpc_problem.QpPattern`): a
`QpWorkspace` sets a persistent `osqp.OSQP` workspace up once with that pattern, and
each QP is then an `update()` of the data arrays and a warm-started `solve()` (Drake's
OsqpSolver cannot do this: it re-runs OSQP's setup on every Solve). There is one
workspace per gait (the schedule's key), so that each warm start comes from a QP of
the same kind. The real-time iteration's cache (`QpSolverCache(zero_patterns=True)`)
keeps one per zero pattern instead, given only the entries its QPs fill, the
workspaces of a gait sharing its warm start.

OSQP sees a preconditioned copy: variables scaled by the QP's `x_scale` (the jerks by
T^2, which takes OSQP from ~15000 to ~200 iterations on this problem) and constraint
rows normalised to unit length in those variables. Both are O(nonzeros) products on
the data arrays; nothing dense is formed per QP.

A solution of OSQP is accepted only when its polishing (a KKT solve on the guessed
active set) succeeded, it meets every constraint to `FEASIBILITY_TOL` on the scaled
rows, and with OSQP's multipliers it meets the KKT conditions to `KKT_TOL` (a duality
gap that bounds its distance to the optimum). Anything else is re-solved by Clarabel
(interior point, through Drake's MathematicalProgram, built once per workspace and
updated in place), which also checks every OSQP failure before it is believed (OSQP
near the limits of feasibility can report false infeasibility). What that buys is
measured, not assumed: on the QPs of the Fig 5 recovery and of a 0.9 m/s push, an
accepted OSQP solution's cost agrees with Clarabel's to 1.2e-8 (relative; Clarabel's
own tolerance is 1e-8) and it meets every constraint to 4e-9 on the scaled rows (5e-8
in physical units); the polished solutions turned away missed a constraint by 2e-6 or
more and had costs up to 3 % off (tests/systems/test_qp_solver.py checks the
agreement, to 1e-7 in cost and 1e-6 in the constraints).

Under the planner's budget of QP solves per tick (`MpcParameters.max_qps_per_tick`) a
QP OSQP does not settle goes to Clarabel called directly (`solve(..., real_time=True)`:
the `clarabel` package, `QpWorkspace.solve_clarabel`, on the same scaled rows), 3.4x
faster than through Drake, whose ClarabelSolver builds its problem anew on every
Solve; its interior point takes 8-16 iterations whatever the active set. Clarabel may
also be left out (`solve(..., allow_clarabel=False)`, checked later by `recheck`): an
answer OSQP does not accept is then a failure, never a solution.
"""

from __future__ import annotations

import logging
import math
import time
from collections import OrderedDict
from dataclasses import dataclass, replace
from typing import Dict, Optional

import clarabel
import numpy as np
import osqp
import scipy.sparse as sp
from pydrake.solvers import (ClarabelSolver, IpoptSolver, MathematicalProgram,
                             OsqpSolver, SolutionResult, SolverOptions)

from balance_mpc.models.parameters import CLARABEL_QP_COST

_log = logging.getLogger("balance_mpc.planner")

OSQP_ALGEBRA = osqp.default_algebra()
"""The linear-algebra backend every OSQP workspace uses: OSQP's own default, looked up
once. `osqp.OSQP()` without it looks it up on every construction by trying to import
the CUDA and MKL backends, 0.2 ms a workspace (against 4 us with it named), which a
zero-pattern workspace (the real-time iteration's) paid inside a tick."""

OSQP_SETTINGS = dict(
    verbose=False, eps_abs=1e-3, eps_rel=1e-3, eps_prim_inf=1e-7, eps_dual_inf=1e-7,
    max_iter=200, polishing=True, polish_refine_iter=5, scaling=2, adaptive_rho=True,
    check_termination=5,
)
"""ADMM to a moderate tolerance, then OSQP's polishing: a KKT solve on the active set
the ADMM iterates suggest, in a median of ~15 warm-started iterations. Polishing is not
exact: with a wrong guess of the active set the polished point violates a constraint
(measured on the Fig 5 run: from 2e-6 to 1e-2 on the scaled rows) and its cost is off
the optimum (by 9e-5 to 3 %, mostly below it); such a solution fails `FEASIBILITY_TOL`
and is redone by Clarabel, as is a solve whose polishing fails (about 1 in 12). So is a
solve that needs more than `max_iter` iterations (1 in 25 on the Fig 5 run, most of
them infeasible or nearly so, where ADMM can run to 4000 iterations and 70 ms): every
QP accepted on that run took at most 155 iterations, and 200 iterations (~4 ms) plus a
Clarabel solve (~3 ms) beat the iterations beyond. Two rounds of OSQP's own (Ruiz)
scaling on top of ours: its update costs less than with ten, and on the Fig 5 run and
a 0.9 m/s push it settles more QPs (the planner's time per run falls by 10-15 %)."""

FEASIBILITY_TOL = 1e-7
"""Largest constraint violation of an accepted OSQP solution, measured on the rows
OSQP sees (unit-length rows in the scaled variables: a distance, in the variables'
typical magnitudes, from the solution to each constraint). On the Fig 5 run and a 0.9
m/s push a polished solution either meets every row to 4e-9 and has Clarabel's cost to
1.2e-8 (relative), or misses a row by 2e-6 or more; the tolerance sits between the
two."""

KKT_TOL = 1e-8
"""An accepted OSQP solution also meets the KKT conditions with OSQP's multipliers:
stationarity |P x + q + A'y|_inf <= KKT_TOL (scaled problem) and a complementarity
(duality) gap <= KKT_TOL max(1, cost), which bounds how far its cost is above the
optimum. Measured on the accepted solutions of the Fig 5 run and a 0.9 m/s push:
stationarity below 2e-12, gap below 2e-15. (About 1 polished solution in 100 is
optimal but comes with inexact multipliers, stationarity ~1e-3: it goes to Clarabel.)"""

CLARABEL_OPTIONS = {"iterative_refinement_enable": 0}
"""Clarabel without iterative refinement of its Newton steps: 35 % faster on these QPs
(3.4 ms instead of 5.4, median), with the same verdicts and costs to 4e-9 (relative) on
every QP of the Fig 5 run. A solve that does not end in a solution or an infeasibility
certificate is redone with Clarabel's defaults. The direct calls
(`QpWorkspace.solve_clarabel`) use the same setting and fallback: on the Fig 5 run's
233 QPs they give Drake's verdicts, and its costs to 8e-9 (relative)."""


def _clarabel_settings(options: dict):
    """The `clarabel` package's settings: its defaults, quiet, with `options`."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for name, value in options.items():
        setattr(settings, name, type(getattr(settings, name))(value))
    return settings


_CLARABEL_FAST = _clarabel_settings(CLARABEL_OPTIONS)
_CLARABEL_DEFAULT = _clarabel_settings({})

CLARABEL_FEASIBILITY_TOL = 1e-5
"""Largest violation (physical units) of a Clarabel solution taken as a solution."""

_INF = 1e20
# What an OSQP failure's status says while Clarabel has not checked it (`recheck` takes
# it off when it does).
_NOT_RECHECKED = " (not re-checked: no Clarabel in the budget)"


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
        polished: OSQP's polishing succeeded; always True for the interior-point
            solvers.
        violation: OSQP's worst violation on its scaled rows (nan for other solvers).
        clarabel_solves: how many Clarabel solves it took (0, or 1 for a solve that
            went to Clarabel; a re-solve at Clarabel's defaults counts as part of it).
    """

    success: bool
    x: Optional[np.ndarray]
    cost: float
    solver: str
    status: str
    iterations: int
    solve_time_s: float
    polished: bool = True
    violation: float = float("nan")
    clarabel_solves: int = 0


class WarmStart:
    """The last OSQP solution (x in physical units, OSQP's multipliers y) of a gait's
    QPs: a workspace's own, or shared by the workspaces of one gait's zero patterns
    (every QP of a gait has the same padded layout, whatever its zero pattern)."""

    def __init__(self):
        self.x: Optional[np.ndarray] = None
        self.y: Optional[np.ndarray] = None


class QpWorkspace:
    """The QPs of one layout and gait: a persistent OSQP workspace (and, for the second
    solver, a MathematicalProgram), both built once.

    With `entries`, OSQP is given only those entries of the pattern: the entries that
    are nonzero in the QPs of one zero pattern (`QpSolverCache(zero_patterns=True)`).
    The layout's pattern is the union over all its schedules, about six times what one
    QP fills, and OSQP's factorisation and every ADMM iteration pay for what they are
    given.

    Args:
        pattern: the layout's `QpPattern`.
        entries: (indices into P's data, indices into A's data) of the entries OSQP
            gets, in the pattern's CSC order; None for all of them.
        warm: the `WarmStart` to read and write (a new one, this workspace's own, if
            None).
    """

    def __init__(self, pattern, entries=None, warm: Optional[WarmStart] = None):
        self.pattern = pattern
        self.nx, self.nc = pattern.nx, pattern.nc
        self._take = entries
        # The (row, column) of the entries this workspace holds, in CSC order: its
        # data arrays (`set_qp`) hold those entries alone. (Leaving out entries that
        # are zero changes no sum: every value computed from them is the same float.)
        self._pr, self._pc = pattern.p_rows, pattern.p_cols
        self._ar, self._ac = pattern.a_rows, pattern.a_cols
        if entries is not None:
            # A subsequence of the pattern's CSC order is still in CSC order.
            cols = np.arange(self.nx + 1)
            p_take, a_take = entries
            self._pr, self._pc = pattern.p_rows[p_take], pattern.p_cols[p_take]
            self._ar, self._ac = pattern.a_rows[a_take], pattern.a_cols[a_take]
            self._p_csc = (self._pr, np.searchsorted(self._pc, cols))
            self._a_csc = (self._ar, np.searchsorted(self._ac, cols))
        self.warm = warm if warm is not None else WarmStart()
        self.setups = 0
        self._osqp: Optional[osqp.OSQP] = None
        self._clarabel_structures: Dict[bytes, tuple] = {}
        self._qp = None
        self._program_current = False
        self._osqp_current = False
        self.prog: Optional[MathematicalProgram] = None

    def set_qp(self, qp) -> None:
        """The next QP to solve (a `Qp` of this workspace's pattern); computes OSQP's
        preconditioned data arrays."""
        if qp.pattern is not self.pattern:
            raise AssertionError("the QP's pattern is not this workspace's")
        s = qp.x_scale
        self._qp, self._s = qp, s
        P_data, A_data = qp.P_data, qp.A_data
        if self._take is not None:
            P_data, A_data = P_data[self._take[0]], A_data[self._take[1]]
        self._Ps = P_data * s[self._pr] * s[self._pc]
        self._qs = qp.q * s
        As = A_data * s[self._ac]
        rn = np.sqrt(np.bincount(self._ar, weights=As * As, minlength=self.nc))
        rn[rn == 0] = 1.0
        self._As = As / rn[self._ar]
        self._ls = np.clip(qp.l / rn, -_INF, _INF)
        self._us = np.clip(qp.u / rn, -_INF, _INF)
        self._program_current = False
        self._osqp_current = False

    def scaled_violation(self, x: np.ndarray) -> float:
        """The worst violation of the current QP's constraints at x, on the rows OSQP
        sees (unit length in the scaled variables)."""
        ax = np.bincount(self._ar, weights=self._As * (x / self._s)[self._ac],
                         minlength=self.nc)
        return float(max(0.0, np.max(self._ls - ax), np.max(ax - self._us)))

    def kkt_residuals(self, x: np.ndarray, y: np.ndarray):
        """(stationarity, gap) of a primal-dual pair of the current QP, in the problem
        OSQP sees (x in physical units, y OSQP's multipliers).

        stationarity = |P x + q + A'y|_inf. gap = sum_i y_i+ (u_i - a_i x) + y_i- (l_i -
        a_i x), the complementarity: with x feasible and stationarity 0 it is the
        duality gap, a bound on how far the cost of x is above the optimum (infinite
        when a multiplier pushes against an infinite bound: a wrong sign).
        """
        pr, pc, ar, ac = self._pr, self._pc, self._ar, self._ac
        xs = x / self._s
        Px = np.bincount(pr, weights=self._Ps * xs[pc], minlength=self.nx)
        off = pr != pc
        Px += np.bincount(pc[off], weights=self._Ps[off] * xs[pr[off]],
                          minlength=self.nx)
        Aty = np.bincount(ac, weights=self._As * y[ar], minlength=self.nx)
        ax = np.bincount(ar, weights=self._As * xs[ac], minlength=self.nc)
        yp, ym = np.maximum(y, 0.0), np.minimum(y, 0.0)
        with np.errstate(invalid="ignore"):
            gap = np.where(yp > 0, yp * (self._us - ax), 0.0) + \
                np.where(ym < 0, ym * (self._ls - ax), 0.0)
        return float(np.max(np.abs(Px + self._qs + Aty))), float(np.sum(gap))

    def sync_program(self) -> MathematicalProgram:
        """Writes the current QP into the MathematicalProgram and returns it."""
        qp = self._qp
        if self.prog is None:
            self.prog = MathematicalProgram()
            self.x = self.prog.NewContinuousVariables(self.nx, "x")
            self.cost = self.prog.AddQuadraticCost(np.eye(self.nx), np.zeros(self.nx),
                                                   0.0, self.x, is_convex=True)
            self.constraint = self.prog.AddLinearConstraint(
                qp.A_csc, np.full(self.nc, -np.inf), np.full(self.nc, np.inf), self.x)
        if not self._program_current:
            self.cost.evaluator().UpdateCoefficients(
                new_Q=qp.P, new_b=qp.q, new_c=qp.const, is_convex=True)
            self.constraint.evaluator().UpdateCoefficients(new_A=qp.A_csc, new_lb=qp.l,
                                                           new_ub=qp.u)
            self._program_current = True
        return self.prog

    def _setup_osqp(self) -> None:
        """OSQP's workspace, set up with the current QP (its entries, with `entries`)."""
        self.setups += 1
        self._osqp = osqp.OSQP(algebra=OSQP_ALGEBRA)
        if self._take is None:
            P, A = self.pattern.csc_p(self._Ps), self.pattern.csc_a(self._As)
        else:
            P = sp.csc_matrix((self._Ps, *self._p_csc), shape=(self.nx, self.nx))
            A = sp.csc_matrix((self._As, *self._a_csc), shape=(self.nc, self.nx))
        self._osqp.setup(P, self._qs, A, self._ls, self._us, **OSQP_SETTINGS)

    def setup(self, program: bool = True) -> None:
        """Sets OSQP's workspace (and, with `program`, the MathematicalProgram) up with
        the current QP, without solving it (so that the first tick does not pay for
        it)."""
        if self._osqp is None:
            self._setup_osqp()
            self._osqp_current = True
        if program:
            self.sync_program()

    def solve_osqp(self, warm_start: Optional[np.ndarray] = None) -> QpSolution:
        """The fast path: update the persistent OSQP workspace and solve, warm-started.

        Successful only when the solution is polished and within `FEASIBILITY_TOL` of
        every (scaled) constraint.

        Args:
            warm_start: a primal guess (defaults to this workspace's last solution).
        """
        start = time.perf_counter()
        if self._osqp is None:
            self._setup_osqp()
        elif self._osqp_current:
            self._osqp_current = False  # set up with this very QP by `setup`
        else:
            self._osqp.update(Px=self._Ps, q=self._qs, Ax=self._As, l=self._ls,
                              u=self._us)
        x0 = warm_start if warm_start is not None else self.warm.x
        if x0 is not None and x0.shape == (self.nx,):
            if self.warm.y is not None:
                self._osqp.warm_start(x=x0 / self._s, y=self.warm.y)
            else:
                self._osqp.warm_start(x=x0 / self._s)
        res = self._osqp.solve(raise_error=False)
        ok, x, cost, status, polished, viol = self._judge(res)
        iterations = int(res.info.iter)
        return QpSolution(ok, x if ok else None, cost, "osqp", status,
                          iterations, time.perf_counter() - start,
                          polished=polished, violation=viol)

    def solve_clarabel(self) -> QpSolution:
        """Clarabel, called directly (the `clarabel` package), on the current QP: the
        scaled rows OSQP sees, split into equalities (l = u) and one-sided
        inequalities, infinite bounds left out. 3.4x as fast as Drake's
        ClarabelSolver, which builds its problem anew on every Solve (the same QPs
        and verdicts, costs to 1e-8: tests/systems/test_qp_solver.py). Successful when
        Clarabel solves it and the solution meets every constraint to
        `CLARABEL_FEASIBILITY_TOL` (physical units)."""
        start = time.perf_counter()
        P, q, A, b, cones = self._clarabel_data()
        sol = clarabel.DefaultSolver(P, q, A, b, cones, _CLARABEL_FAST).solve()
        status = str(sol.status)
        if status not in ("Solved", "PrimalInfeasible"):
            sol = clarabel.DefaultSolver(P, q, A, b, cones, _CLARABEL_DEFAULT).solve()
            status = str(sol.status)
        x = self._s * np.asarray(sol.x, float)
        ok = status in ("Solved", "AlmostSolved") and bool(np.all(np.isfinite(x))) \
            and self._qp.max_violation(x) < CLARABEL_FEASIBILITY_TOL
        return QpSolution(ok, x if ok else None, self._qp.cost(x) if ok else np.inf,
                          "clarabel (direct)", status, int(sol.iterations),
                          time.perf_counter() - start)

    def _clarabel_data(self):
        """(P, q, A, b, cones) of the current scaled QP in Clarabel's form: A x + s = b,
        s in the zero cone (rows with l = u) then the nonnegative cone (A x <= u, then
        -A x <= -l, for the finite bounds). The pattern's entries that are zero in this
        QP are left out: the pattern is the union over a layout's schedules, about
        six times the entries of one QP, and Clarabel factorises what it is given.
        Which rows and entries those are depends on the schedule: their CSC structure
        is computed once per kind and kept (`_clarabel_structure`)."""
        l, u = self._ls, self._us
        finite_l, finite_u = l > -_INF, u < _INF
        eq = finite_l & finite_u & (u == l)
        a_nz, p_nz = self._As != 0.0, self._Ps != 0.0
        signature = np.packbits(np.concatenate([eq, finite_l, finite_u, a_nz, p_nz])
                                ).tobytes()
        st = self._clarabel_structures.get(signature)
        if st is None:
            st = self._clarabel_structures[signature] = self._clarabel_structure(
                eq, finite_l, finite_u, a_nz, p_nz)
        a_take, a_sign, a_indices, a_indptr, n_rows, b_take, b_sign, p_take, \
            p_indices, p_indptr, n_eq = st
        A = sp.csc_matrix((a_sign * self._As[a_take], a_indices, a_indptr),
                          shape=(n_rows, self.nx))
        P = sp.csc_matrix((self._Ps[p_take], p_indices, p_indptr), shape=(self.nx, self.nx))
        bounds = np.concatenate([u, l])
        cones = [clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(n_rows - n_eq)]
        return P, self._qs, A, b_sign * bounds[b_take], cones

    def _clarabel_structure(self, eq, finite_l, finite_u, a_nz, p_nz):
        """Where `_clarabel_data` takes its entries from, for one set of bound and
        nonzero masks: (entries of A's data in CSC order, their signs, CSC indices and
        indptr, number of rows, entries of [u, l] for b and their signs, the same for
        P's upper triangle, number of equality rows)."""
        nc, ar, ac = self.nc, self._ar, self._ac
        blocks = ((eq, 1.0, 0), (finite_u & ~eq, 1.0, 0), (finite_l & ~eq, -1.0, nc))
        take, sign, rows, b_take, b_sign = [], [], [], [], []
        offset = 0
        for mask, s, shift in blocks:
            new_row = np.cumsum(mask) - 1 + offset
            keep = np.flatnonzero(a_nz & mask[ar])
            take.append(keep)
            sign.append(np.full(keep.size, s))
            rows.append(new_row[ar[keep]])
            b_take.append(np.flatnonzero(mask) + shift)
            b_sign.append(np.full(int(mask.sum()), s))
            offset += int(mask.sum())
        take, sign, rows = map(np.concatenate, (take, sign, rows))
        # CSC order: by column (the pattern's order), then row.
        order = np.lexsort((rows, ac[take]))
        take, sign, rows = take[order], sign[order], rows[order]
        indptr = np.searchsorted(ac[take], np.arange(self.nx + 1))
        p_take = np.flatnonzero(p_nz)  # already in CSC order
        p_indptr = np.searchsorted(self._pc[p_take], np.arange(self.nx + 1))
        return (take, sign, rows, indptr, offset, np.concatenate(b_take),
                np.concatenate(b_sign), p_take, self._pr[p_take], p_indptr,
                int(eq.sum()))

    def _judge(self, res):
        """(ok, x, cost, status, polished, violation) of an OSQP result, by the rules
        of `solve_osqp`."""
        status = res.info.status
        ok = res.info.status_val in (1, 2) and res.x is not None \
            and np.all(np.isfinite(res.x))  # solved, solved inaccurate
        polished = bool(ok and res.info.status_polish == 1)
        x, viol = None, float("nan")
        if ok:
            x = self._s * np.asarray(res.x, float)
            self.warm.x, self.warm.y = x.copy(), np.asarray(res.y, float).copy()
            viol = self.scaled_violation(x)
            if not polished:
                ok, status = False, f"{status} (not polished)"
            elif viol > FEASIBILITY_TOL:
                ok, status = False, f"{status} (violation {viol:.1e})"
        cost = self._qp.cost(x) if ok else np.inf
        if ok:
            stationarity, gap = self.kkt_residuals(x, self.warm.y)
            if stationarity > KKT_TOL or not gap <= KKT_TOL * max(1.0, abs(cost)):
                ok, cost = False, np.inf
                status = f"{status} (KKT: stationarity {stationarity:.1e}, gap {gap:.1e})"
        return ok, x, cost, status, polished, viol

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
        if solver_name == "clarabel":
            for k, v in CLARABEL_OPTIONS.items():
                options.SetOption(ClarabelSolver.id(), k, v)
        result = solver.Solve(prog, None, options)
        if solver_name == "clarabel" and not (
                result.is_success() and self._qp.max_violation(result.GetSolution(self.x))
                < CLARABEL_FEASIBILITY_TOL) and \
                result.get_solution_result() != SolutionResult.kInfeasibleConstraints:
            result = solver.Solve(prog, None, SolverOptions())
        ok = result.is_success()
        x = np.asarray(result.GetSolution(self.x), float) if ok else None
        cost = float(result.get_optimal_cost()) if ok else np.inf
        return QpSolution(ok, x, cost, solver_name, str(result.get_solution_result()),
                          -1, time.perf_counter() - start)


class QpSolverCache:
    """Workspaces by gait and layout: a QP of a kind seen before reuses its workspace.

    Args:
        zero_patterns: one OSQP workspace per zero pattern too (the entries a QP fills,
            which its schedule's time grid decides), given only those entries, the
            workspaces of a gait sharing its warm start (`WarmStart`). An ADMM
            iteration then costs about a third, at the price of a setup for each new
            pattern (the real-time iteration's choice). Without (the converged
            search's, and the class's default), one workspace per gait and layout
            over the whole pattern.
    """

    MAX_ZERO_PATTERN_WORKSPACES = 128
    """The zero-pattern workspaces kept (the least recently used go first): a long
    simulation meets new patterns as long as it runs."""

    def __init__(self, zero_patterns: bool = False):
        self.zero_patterns = zero_patterns
        self._workspaces: Dict[tuple, QpWorkspace] = {}
        self._warm: Dict[tuple, WarmStart] = {}
        self._by_zeros: "OrderedDict[tuple, QpWorkspace]" = OrderedDict()

    def __len__(self) -> int:
        return len(self._workspaces) + len(self._by_zeros)

    def workspace(self, key: tuple, pattern) -> QpWorkspace:
        """The workspace of QPs of gait `key` over `pattern` (all its entries)."""
        full = (key, pattern.nx, pattern.nc)
        ws = self._workspaces.get(full)
        if ws is None:
            ws = self._workspaces[full] = QpWorkspace(pattern)
        return ws

    def workspace_for(self, qp, key: tuple) -> QpWorkspace:
        """The workspace that solves `qp` of gait `key`: the gait's, or with
        `zero_patterns` the one of `qp`'s zero pattern."""
        pattern = qp.pattern
        if not self.zero_patterns:
            return self.workspace(key, pattern)
        p_nz, a_nz = qp.P_data != 0.0, qp.A_data != 0.0
        gait = (key, pattern.nx, pattern.nc)
        full = gait + (np.packbits(np.concatenate([p_nz, a_nz])).tobytes(),)
        ws = self._by_zeros.get(full)
        if ws is None:
            ws = self._by_zeros[full] = QpWorkspace(
                pattern, (np.flatnonzero(p_nz), np.flatnonzero(a_nz)),
                self._warm.setdefault(gait, WarmStart()))
            if len(self._by_zeros) > self.MAX_ZERO_PATTERN_WORKSPACES:
                self._by_zeros.popitem(last=False)
        else:
            self._by_zeros.move_to_end(full)
        return ws

    @property
    def workspaces(self) -> list:
        """The workspaces kept."""
        return list(self._workspaces.values()) + list(self._by_zeros.values())

    def prepare(self, qp, key: tuple) -> None:
        """Sets up the workspace of `qp`'s kind (OSQP, and Clarabel's program when
        Drake's Clarabel may be asked: not with `zero_patterns`) ahead of its first
        solve."""
        ws = self.workspace_for(qp, key)
        ws.set_qp(qp)
        ws.setup(program=not self.zero_patterns)

    def solve(self, qp, key: tuple, *, verify_failure: bool = True,
              warm_start: Optional[np.ndarray] = None,
              allow_clarabel: bool = True, budget: float = math.inf,
              real_time: bool = False) -> QpSolution:
        """Solves a `Qp` (from MpcProblem.build) with OSQP, else with Clarabel.

        Args:
            qp: the QP.
            key: its gait's key (`Schedule.key`).
            verify_failure: re-solve with Clarabel when OSQP reports the QP infeasible
                or fails to converge, before reporting a failure. (An OSQP solution
                that is not accepted, unpolished or violating a constraint, is always
                redone by Clarabel.)
            warm_start: a primal guess (defaults to this workspace's last solution).
            allow_clarabel: whether Clarabel may be called at all. When not (the
                planner's budget of QP solves has no room for one), an OSQP answer
                that is not accepted is returned as a failure: never believed as a
                solution, only not re-checked.
            budget: what this solve may cost, in QP solves: the OSQP solve counts 1
                and a Clarabel solve `CLARABEL_QP_COST`; a Clarabel solve the budget
                has no room for is left out (as if `allow_clarabel` were False).
            real_time: the real-time iteration's solve: Clarabel is called directly
                (`QpWorkspace.solve_clarabel`). Without it (the converged search)
                Clarabel goes through Drake's MathematicalProgram, as before the
                budget existed, so that the converged search's answers do not change
                with this option.
        """
        ws = self.workspace_for(qp, key)
        ws.set_qp(qp)
        sol = ws.solve_osqp(warm_start)
        if sol.success:
            return sol
        found_point = not math.isnan(sol.violation)  # polished or not
        if not allow_clarabel or budget - 1 < CLARABEL_QP_COST:
            sol.status = f"{sol.status}{_NOT_RECHECKED}"
            return sol
        if found_point or verify_failure:
            return self._clarabel(ws, qp, sol, direct=real_time)
        return sol

    def recheck(self, qp, key: tuple, sol: QpSolution, real_time: bool = False
                ) -> QpSolution:
        """Clarabel on a QP that OSQP (`sol`, from `solve(..., allow_clarabel=False)`)
        did not settle: the check `solve` would have made, made later."""
        if sol.success or sol.clarabel_solves:
            return sol
        ws = self.workspace_for(qp, key)
        if ws._qp is not qp:  # (the workspace may have solved other QPs since)
            ws.set_qp(qp)
        osqp_status = sol.status.replace(_NOT_RECHECKED, "")  # it is re-checked now
        return self._clarabel(ws, qp, replace(sol, status=osqp_status),
                              direct=real_time)

    @staticmethod
    def _clarabel(ws: QpWorkspace, qp, sol: QpSolution, direct: bool) -> QpSolution:
        """Clarabel on the workspace's QP, after OSQP's `sol`: called directly
        (`QpWorkspace.solve_clarabel`) or through Drake (`solve_drake`)."""
        second = ws.solve_clarabel() if direct else ws.solve_drake("clarabel")
        second.solve_time_s += sol.solve_time_s
        second.clarabel_solves = 1
        # (solve_clarabel has checked the violation already; solve_drake has not.)
        if second.success and (direct or qp.max_violation(second.x)
                               < CLARABEL_FEASIBILITY_TOL):
            _log.debug("OSQP: %s; Clarabel solved it", sol.status)
            return second
        return QpSolution(False, None, np.inf, "osqp+clarabel",
                          f"osqp: {sol.status}; clarabel: {second.status}",
                          sol.iterations, second.solve_time_s, clarabel_solves=1)
