"""Solving the planner's QPs: daqp on the condensed QP with a Farkas certificate, else
Clarabel, as the second check, and for long horizons Clarabel on the sparse QP with
OSQP as the second.

daqp (a dual active-set method for dense QPs) solves each `CondensedQp` exactly on its
active set: the answer meets every constraint to daqp's primal tolerance (1e-6 here,
physical units; an accepted answer is checked) and is the optimum of that set. It
starts cold: on the 122 QPs of a Fig 5 run's production ticks a cold solve takes a
median of 1 iteration (mean 2.3, at most 42) and 0.038 ms, and a start from the last
active set of the same gait and row layout saved 0.2 iterations on average and cost
0.009 ms more (the active set to pass).

An infeasibility is believed only when a second check agrees: when daqp reports one
(or fails otherwise), a Farkas certificate is sought (`infeasibility_certificate`: a
phase-1 QP by daqp, its multipliers cleaned and then checked in a few array
operations): one that proves every z (|z_i| <= `CERTIFICATE_Z_BOUND`) violates
some constraint by more than `CERTIFIED_VIOLATION`, ten times the violation an
accepted answer may have, settles it, for no answer Clarabel could accept exists.
Else Clarabel (an interior-point method, the `clarabel` package called directly on
the same dense QP) solves it, and a Clarabel solution is taken as the answer. Under
the planner's budget of QP solves per tick the second check, either kind, counts
`CLARABEL_QP_COST` and may be left for later (`recheck`): a daqp failure is then a
failure, never a solution.

Clarabel's factorisation of a condensed QP's dense rows grows as their size cubed:
a condensed QP of more than `SPARSE_CHECK_ABOVE_INTERVALS` intervals is checked by
Clarabel on the same QP in its sparse form (the `sparse_form` a `DenseQpSolver` is
given, `MpcProblem.build` of the QP's state and schedule), whose solution is mapped
back to the condensed variables and checked against the condensed QP's constraints.

A long horizon's QP comes in its sparse form (`CondensedQpBuilder.build` chooses by
size; `sparse_qp.Qp`, node states as variables): Clarabel solves it on the
schedule's own entries (`Qp.exact_csc`), whose factorisation grows linearly with the
horizon where the condensed QP's grows as its cube, and OSQP is the second opinion on
its failures, with the same rules and the same budget.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Callable, Optional

import clarabel
import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from balance_mpc.models.parameters import CLARABEL_QP_COST
from balance_mpc.systems.planner.sparse_qp import Qp
from balance_mpc.systems.planner.schedule import Schedule
from balance_mpc.systems.planner.condensed_qp import EQUALITY, CondensedQp, PlannerQp
from balance_mpc.systems.planner.supports import MeasuredState

DAQP_SETTINGS = dict(primal_tol=1e-6, dual_tol=1e-12, iter_limit=1000)
"""daqp's tolerances (its defaults): constraints met to 1e-6, multipliers' signs to
1e-12; an active set is found in a median of ~10 iterations on the Fig 5 run's QPs."""

FEASIBILITY_TOL = 1e-5
"""Largest violation (physical units) of an accepted solution, either solver's."""

CERTIFIED_VIOLATION = 10 * FEASIBILITY_TOL
"""Least violation (physical units) a Farkas certificate must prove of every z before
an infeasibility is believed without Clarabel."""

CERTIFICATE_Z_BOUND = 1e6
"""Bound on |z_i| (jerks in m/s^3 and rad/s^3, landings in m) under which a
certificate's bound holds: the residual |A'y| of its multipliers (about 1e-15 of
|y|) is charged at this bound; the planner's solutions stay below ~1e3."""

SPARSE_CHECK_ABOVE_INTERVALS = 40
"""Condensed QPs of more intervals get Clarabel's check on their sparse form (when the
solver has one): on the Fig 5 run's first QPs, Clarabel on the dense form and on the
sparse form cross between 25 and 50 intervals (benchmarks/README.md)."""

_PHASE1_REGULARISATION = 1e-8  # on |z|^2 in the phase-1 QP, which daqp needs definite

_NOT_RECHECKED = " (not re-checked: no Clarabel in the budget)"


@dataclass
class QpSolution:
    """Result of one QP solve.

    Attributes:
        success: whether a solution meeting the constraints was found.
        x: the solution (None when not successful).
        cost: the optimal cost (21), the constant included (inf when unsuccessful).
        solver: which solver produced it ("daqp", "clarabel", ...).
        status: the solver's own status text.
        iterations: solver iterations (-1 if unknown).
        solve_time_s: wall time (s).
        violation: the first solver's worst violation at its answer (physical
            units); nan when it had no answer (an infeasibility verdict).
        clarabel_solves: second checks it took (0 or 1): a Clarabel solve, or a
            Farkas certificate sought (`infeasibility_certificate`), each counting
            `CLARABEL_QP_COST` in the tick's budget.
        certified_violation: the least violation (physical units) of every z that a
            Farkas certificate proved (0 when none did).
    """

    success: bool
    x: Optional[np.ndarray]
    cost: float
    solver: str
    status: str
    iterations: int
    solve_time_s: float
    violation: float = float("nan")
    clarabel_solves: int = 0
    certified_violation: float = 0.0


class DenseQpSolver:
    """daqp on condensed QPs, a Farkas certificate then Clarabel as the check on
    failures; Clarabel on the sparse QPs of long horizons, OSQP's check on failures.

    Args:
        sparse_form: the sparse form of a condensed QP's state and schedule
            (`MpcProblem.build`), on which Clarabel checks a condensed QP of more
            than `SPARSE_CHECK_ABOVE_INTERVALS` intervals; None: always the dense
            form.
    """

    def __init__(self, sparse_form: Optional[Callable[[MeasuredState, Schedule], Qp]]
                 = None):
        self.sparse_form = sparse_form

    @staticmethod
    def solve_daqp(qp: CondensedQp) -> QpSolution:
        """daqp on `qp` (a cold start)."""
        start = time.perf_counter()
        x, _, flag, info = daqp.solve(qp.H, qp.f, qp.A, qp.u, qp.l, qp.sense,
                                      **DAQP_SETTINGS)
        elapsed = time.perf_counter() - start
        iterations = int(info["iterations"])
        if flag == 1 and np.all(np.isfinite(x)):
            x = np.asarray(x, float)
            violation = qp.max_violation(x)
            if violation <= FEASIBILITY_TOL:
                return QpSolution(True, x, qp.cost(x), "daqp", "optimal", iterations,
                                  elapsed, violation)
            return QpSolution(False, None, math.inf, "daqp",
                              f"optimal (violation {violation:.1e})", iterations, elapsed,
                              violation)
        # -1: infeasible; anything else (cycling, iteration limit, ...) had an answer
        # daqp could not finish.
        status = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit",
                  -5: "nonconvex", -6: "initial active set infeasible"}.get(
                      int(flag), f"exit flag {int(flag)}")
        return QpSolution(False, None, math.inf, "daqp", status, iterations, elapsed,
                          float("nan") if flag == -1 else math.inf)

    def solve(self, qp: PlannerQp, key: tuple, *, verify_failure: bool = True,
              allow_clarabel: bool = True, budget: float = math.inf) -> QpSolution:
        """Solves `qp` with daqp (a sparse QP: Clarabel); a failure gets the second
        check when allowed: a Farkas certificate (`infeasibility_certificate`), and
        when none proves it infeasible Clarabel (a sparse QP's: OSQP).

        Args:
            qp: the QP, condensed or sparse.
            key: its gait's key (`Schedule.key`; kept in the interface of a solver
                with a state per gait, unused by cold starts).
            verify_failure: re-solve with the second solver when the first reports
                the QP infeasible, before reporting a failure (the first solver's
                other failures always go to the second when it is allowed).
            allow_clarabel: whether the second check may be made at all; when not,
                a failure is returned as a failure, not re-checked.
            budget: what this solve may cost, in QP solves: the first solver counts 1
                and the second check `CLARABEL_QP_COST`; a second check the budget
                has no room for is left out.
        """
        sol = self.solve_sparse(qp) if isinstance(qp, Qp) else self.solve_daqp(qp)
        if sol.success:
            return sol
        if not allow_clarabel or budget - 1 < CLARABEL_QP_COST:
            sol.status = f"{sol.status}{_NOT_RECHECKED}"
            return sol
        if verify_failure or not math.isnan(sol.violation):
            return self._second(qp, sol)
        return sol

    def recheck(self, qp: PlannerQp, key: tuple, sol: QpSolution) -> QpSolution:
        """The second solver on a QP the first (`sol`, from `solve(...,
        allow_clarabel=False)`) did not solve: the check `solve` would have made,
        made later."""
        if sol.success or sol.clarabel_solves:
            return sol
        return self._second(qp, replace(sol, status=sol.status.replace(_NOT_RECHECKED,
                                                                       "")))

    @staticmethod
    def solve_sparse(qp: Qp) -> QpSolution:
        """Clarabel on a sparse QP (the first solver of long horizons)."""
        sol = solve_clarabel(qp)
        if not sol.success:
            sol.violation = float("nan") if sol.status == "PrimalInfeasible" else math.inf
        return sol

    def _second(self, qp: PlannerQp, sol: QpSolution) -> QpSolution:
        if not isinstance(qp, Qp):
            start = time.perf_counter()
            proven = infeasibility_certificate(qp)
            if proven > CERTIFIED_VIOLATION:
                return QpSolution(
                    False, None, math.inf, f"{sol.solver}+certificate",
                    f"{sol.solver}: {sol.status}; certificate: every z violates a "
                    f"constraint by >= {proven:.3g}", sol.iterations,
                    sol.solve_time_s + time.perf_counter() - start, sol.violation, 1,
                    proven)
            sol = replace(sol, solve_time_s=sol.solve_time_s
                          + time.perf_counter() - start)
        if isinstance(qp, Qp):
            second = solve_osqp(qp)
        elif self.sparse_form is not None and qp.layout.n > SPARSE_CHECK_ABOVE_INTERVALS:
            second = self._clarabel_on_sparse_form(qp)
        else:
            second = solve_clarabel(qp)
        second.solve_time_s += sol.solve_time_s
        second.clarabel_solves = 1
        second.violation = sol.violation
        if second.success:
            return second
        return QpSolution(False, None, math.inf, f"{sol.solver}+{second.solver}",
                          f"{sol.solver}: {sol.status}; {second.solver}: {second.status}",
                          sol.iterations, second.solve_time_s, sol.violation, 1)


    def _clarabel_on_sparse_form(self, qp: CondensedQp) -> QpSolution:
        """Clarabel on `qp` in its sparse form; a solution is taken back to the
        condensed variables [jc, jt, F] and accepted when it meets the condensed
        QP's constraints to `FEASIBILITY_TOL` (its cost: the condensed QP's)."""
        assert self.sparse_form is not None
        start = time.perf_counter()
        sparse = self.sparse_form(qp.state, qp.schedule)
        sol = solve_clarabel(sparse)
        sol.solve_time_s = time.perf_counter() - start
        sol.solver = "clarabel (sparse form)"
        if not sol.success or sol.x is None:
            return sol
        jc, jt = sparse.jerks(sol.x)
        M = qp.layout.M
        z = np.concatenate([jc, jt, sol.x[sparse.layout.foot(np.arange(M))]])
        if qp.max_violation(z) > FEASIBILITY_TOL:
            return replace(sol, success=False, x=None, cost=math.inf,
                           status=f"{sol.status} (violation {qp.max_violation(z):.1e} "
                                  "in the condensed form)")
        return replace(sol, x=z, cost=qp.cost(z))


def infeasibility_certificate(qp: CondensedQp) -> float:
    """The least violation of l <= A z <= u (physical units) that a Farkas certificate
    proves of every z with |z_i| <= `CERTIFICATE_Z_BOUND`; 0 when none is found.

    A certificate is y (one per row) that is >= 0 only on rows with a finite upper
    bound and <= 0 only on rows with a finite lower bound. For any z violating no
    row by more than v, y'A z <= u'y+ - l'y- + v |y|_1 (y+, y- its positive and
    negative parts), and y'A z >= -|A'y|_1 |z|_inf, so

        v >= (l'y- - u'y+ - |A'y|_1 |z|_inf) / |y|_1,

    which is what is returned (with |z|_inf at its bound) when positive. The
    candidate y comes from the phase-1 QP min 1/2 s^2 + 1/2 eps |z|^2 s.t.
    A z - s <= u, A z + s >= l, solved by daqp: its multipliers are such a y, up to
    the regularisation's eps z in A'y, which is removed by projecting y, on the rows
    it uses, off the range of those rows of A. Whatever the phase-1 QP's accuracy,
    the bound is then checked on y itself: it is never claimed of a feasible QP.
    The cost and H play no part.

    Args:
        qp: the condensed QP.

    Returns:
        The proven least violation, or 0.0.
    """
    A, l, u = qp.A, qp.l, qp.u
    m, nx = A.shape
    up = np.flatnonzero(np.isfinite(u))
    lo = np.flatnonzero(np.isfinite(l))
    k = up.size + lo.size
    rows = np.empty((k, nx + 1))
    rows[:up.size, :nx], rows[:up.size, nx] = A[up], -1.0
    rows[up.size:, :nx], rows[up.size:, nx] = A[lo], 1.0
    H = np.zeros((nx + 1, nx + 1))
    H[np.arange(nx), np.arange(nx)] = _PHASE1_REGULARISATION
    H[nx, nx] = 1.0
    x, _, flag, info = daqp.solve(
        H, np.zeros(nx + 1), rows, np.concatenate([u[up], np.full(lo.size, 1e30)]),
        np.concatenate([np.full(up.size, -1e30), l[lo]]), np.zeros(k, np.int32),
        **DAQP_SETTINGS)
    if flag != 1 or not x[nx] > CERTIFIED_VIOLATION:
        return 0.0
    lam = np.asarray(info["lam"], float)
    y = np.zeros(m)
    np.add.at(y, up, np.maximum(lam[:up.size], 0.0))
    np.add.at(y, lo, np.minimum(lam[up.size:], 0.0))
    used = np.flatnonzero(y)
    if used.size == 0:
        return 0.0
    U, sv, _ = np.linalg.svd(A[used], full_matrices=False)
    basis = U[:, sv > 1e-10 * sv[0]]
    y_used = y[used] - basis @ (basis.T @ y[used])
    y = np.zeros(m)
    y[used] = y_used
    pos, neg = y > 0, y < 0
    if np.any(pos & ~np.isfinite(u)) or np.any(neg & ~np.isfinite(l)):
        return 0.0
    norm = float(np.abs(y).sum())
    if norm == 0.0:
        return 0.0
    gap = float(u[pos] @ y[pos] + l[neg] @ y[neg])  # u'y+ - l'y-
    residual = float(np.abs(A.T @ y).sum())
    return max(0.0, (-gap - residual * CERTIFICATE_Z_BOUND) / norm)


_CLARABEL_SETTINGS = clarabel.DefaultSettings()
_CLARABEL_SETTINGS.verbose = False


def solve_clarabel(qp: PlannerQp) -> QpSolution:
    """Clarabel (the `clarabel` package) on the QP: A z + s = b with s in the zero
    cone for the equality rows, then in the nonnegative cone for A z <= u and
    -A z <= -l (finite bounds only); a sparse QP on its own entries (`Qp.exact_csc`).
    Successful when Clarabel solves it and the solution meets every constraint to
    `FEASIBILITY_TOL`."""
    start = time.perf_counter()
    if isinstance(qp, Qp):
        P, A_all = qp.exact_csc()
        eq = np.isfinite(qp.l) & (qp.l == qp.u)
        rows = lambda mask: A_all[np.flatnonzero(mask)]  # noqa: E731
    else:
        P, A_all = qp.P_upper_csc, qp.A
        eq = qp.sense == EQUALITY
        rows = lambda mask: sp.csr_matrix(A_all[mask])  # noqa: E731
    up = ~eq & np.isfinite(qp.u)
    lo = ~eq & np.isfinite(qp.l)
    A = sp.vstack([rows(eq), rows(up), -rows(lo)], format="csc")
    b = np.concatenate([qp.u[eq], qp.u[up], -qp.l[lo]])
    cones = [cone for cone, size in ((clarabel.ZeroConeT, int(eq.sum())),
                                     (clarabel.NonnegativeConeT, int(up.sum() + lo.sum())))
             for cone in ([cone(size)] if size else [])]
    result = clarabel.DefaultSolver(P, qp.q, A, b, cones, _CLARABEL_SETTINGS).solve()
    status = str(result.status)
    x = np.asarray(result.x, float)
    ok = status in ("Solved", "AlmostSolved") and bool(np.all(np.isfinite(x))) \
        and qp.max_violation(x) <= FEASIBILITY_TOL
    return QpSolution(ok, x if ok else None, qp.cost(x) if ok else math.inf, "clarabel",
                      status, int(result.iterations), time.perf_counter() - start)


def solve_osqp(qp: Qp) -> QpSolution:
    """OSQP (the `osqp` package, a fresh workspace, polished, tolerances 1e-7) on a
    sparse QP's own entries: the second opinion on a Clarabel failure there.
    Successful when OSQP solves it and the solution meets every constraint to
    `FEASIBILITY_TOL`."""
    start = time.perf_counter()
    P, A = qp.exact_csc()
    solver = osqp.OSQP()
    solver.setup(P, qp.q, A, qp.l, qp.u, verbose=False, eps_abs=1e-7, eps_rel=1e-7,
                 polishing=True, max_iter=20000)
    result = solver.solve(raise_error=False)
    status = str(result.info.status)
    x = np.full(qp.num_variables, np.nan) if result.x is None \
        else np.asarray(result.x, float)
    ok = bool(np.all(np.isfinite(x))) and qp.max_violation(x) <= FEASIBILITY_TOL
    return QpSolution(ok, x if ok else None, qp.cost(x) if ok else math.inf, "osqp",
                      status, int(result.info.iter), time.perf_counter() - start)
