"""Solving the planner's QPs: daqp on the condensed QP with Clarabel as the second
opinion, and for long horizons Clarabel on the sparse QP with OSQP as the second.

daqp (a dual active-set method for dense QPs) solves each `CondensedQp` exactly on its
active set: the answer meets every constraint to daqp's primal tolerance (1e-6 here,
physical units; an accepted answer is checked) and is the optimum of that set. It
starts cold: on the 122 QPs of a Fig 5 run's production ticks a cold solve takes a
median of 1 iteration (mean 2.3, at most 42) and 0.038 ms, and a start from the last
active set of the same gait and row layout saved 0.2 iterations on average and cost
0.009 ms more (the active set to pass).

An infeasibility is believed only when a second solver agrees: when daqp reports one
(or fails otherwise), Clarabel (an interior-point method, the `clarabel` package
called directly on the same dense QP) solves it; a Clarabel solution is taken as the
answer. Under the planner's budget of QP solves per tick a Clarabel solve counts
`CLARABEL_QP_COST` and may be left for later (`recheck`): a daqp failure is then a
failure, never a solution.

A long horizon's QP comes in its sparse form (`CondensedQpBuilder.build` chooses by
size; `mpc_problem.Qp`, node states as variables): Clarabel solves it on the
schedule's own entries (`Qp.exact_csc`), whose factorisation grows linearly with the
horizon where the condensed QP's grows as its cube, and OSQP is the second opinion on
its failures, with the same rules and the same budget.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Optional

import clarabel
import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from balance_mpc.models.parameters import CLARABEL_QP_COST
from balance_mpc.systems.mpc_problem import Qp
from balance_mpc.systems.planner.condensed_qp import EQUALITY, CondensedQp, PlannerQp

DAQP_SETTINGS = dict(primal_tol=1e-6, dual_tol=1e-12, iter_limit=1000)
"""daqp's tolerances (its defaults): constraints met to 1e-6, multipliers' signs to
1e-12; an active set is found in a median of ~10 iterations on the Fig 5 run's QPs."""

FEASIBILITY_TOL = 1e-5
"""Largest violation (physical units) of an accepted solution, either solver's."""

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
        clarabel_solves: Clarabel solves it took (0 or 1).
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


class DenseQpSolver:
    """daqp on condensed QPs, Clarabel's check on failures; Clarabel on the sparse QPs
    of long horizons, OSQP's check on failures."""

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
        """Solves `qp` with daqp (a sparse QP: Clarabel); a failure goes to the second
        solver (Clarabel; a sparse QP's: OSQP) when allowed.

        Args:
            qp: the QP, condensed or sparse.
            key: its gait's key (`Schedule.key`; kept in the interface of a solver
                with a state per gait, unused by cold starts).
            verify_failure: re-solve with the second solver when the first reports
                the QP infeasible, before reporting a failure (the first solver's
                other failures always go to the second when it is allowed).
            allow_clarabel: whether the second solver may be called at all; when not,
                a failure is returned as a failure, not re-checked.
            budget: what this solve may cost, in QP solves: the first solver counts 1
                and the second `CLARABEL_QP_COST`; a second solve the budget has no
                room for is left out.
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

    @staticmethod
    def _second(qp: PlannerQp, sol: QpSolution) -> QpSolution:
        second = solve_osqp(qp) if isinstance(qp, Qp) else solve_clarabel(qp)
        second.solve_time_s += sol.solve_time_s
        second.clarabel_solves = 1
        second.violation = sol.violation
        if second.success:
            return second
        return QpSolution(False, None, math.inf, f"{sol.solver}+{second.solver}",
                          f"{sol.solver}: {sol.status}; {second.solver}: {second.status}",
                          sol.iterations, second.solve_time_s, sol.violation, 1)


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
