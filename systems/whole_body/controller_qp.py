"""The whole-body controller's QP and its solve: daqp, re-checked by Clarabel.

One dense QP per control tick, min 1/2 x'Px + q'x s.t. l <= Ax <= u (see
`balance_mpc.systems.whole_body.controller` for what x and the rows are). The rows'
units are N, N m and rad/s^2.
"""

from __future__ import annotations

from typing import Optional, Tuple

import clarabel
import daqp
import numpy as np
import scipy.sparse as sp

_DAQP_SETTINGS = dict(primal_tol=1e-6, dual_tol=1e-12, iter_limit=1000)
_DAQP_EQUALITY = 5  # daqp's sense of a row held at l = u
_DAQP_FLAGS = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit",
               -5: "nonconvex", -6: "initial active set infeasible"}
_CLARABEL_SETTINGS = clarabel.DefaultSettings()
_CLARABEL_SETTINGS.verbose = False
FEASIBILITY_TOL = 1e-5
"""Largest violation of a row of the QP in an accepted answer (N, N m or rad/s^2)."""
# A bound this large is no bound (daqp and the test of finite bounds agree).
_INF = 1e30


class QpWorkspace:
    """min 1/2 x'Px + q'x s.t. l <= Ax <= u, whose first nx rows of A are the identity
    (bounds on the variables), solved by daqp.

    daqp (a dual active-set method for dense QPs) takes the identity rows as simple
    bounds and a row with l = u as an equality; its answer is accepted when daqp
    reports it optimal and it meets every row to `FEASIBILITY_TOL` (the rows' units:
    N, N m, rad/s^2). It starts cold each tick. The controller's QP is always feasible
    (see the module docstring), so a daqp failure is not believed alone: Clarabel (an
    interior-point method, the `clarabel` package on the same dense QP) re-checks it,
    and its answer, when it has one that meets the rows, is taken; when both fail the
    tick is reported failed (the controller keeps the last torques).
    """

    def __init__(self, nx: int, nc: int):
        self.nx, self.nc = nx, nc
        self._sense = np.zeros(nc, np.int32)
        self.daqp_status = ""
        self.clarabel_status = ""

    def solve(self, P, q, A, l, u) -> Tuple[Optional[np.ndarray], str, str]:
        """Returns (x or None, solver name: "daqp", "clarabel" or "failed", status)."""
        x = self.solve_daqp(P, q, A, l, u)
        if x is not None:
            return x, "daqp", "optimal"
        x = self.solve_clarabel(P, q, A, l, u)
        if x is not None:
            return x, "clarabel", f"daqp: {self.daqp_status}; clarabel: solved"
        return None, "failed", f"daqp: {self.daqp_status}; clarabel: " \
                               f"{self.clarabel_status}"

    def solve_daqp(self, P, q, A, l, u) -> Optional[np.ndarray]:
        """daqp's minimiser, or None (with `daqp_status` saying why)."""
        sense = self._sense
        np.equal(l, u, out=sense, casting="unsafe")
        sense *= _DAQP_EQUALITY
        x, _, flag, _ = daqp.solve(P, q, A[self.nx:], u, l, sense, **_DAQP_SETTINGS)
        if flag != 1:
            self.daqp_status = _DAQP_FLAGS.get(int(flag), f"exit flag {int(flag)}")
            return None
        violation = _violation(A, l, u, x)
        if not violation <= FEASIBILITY_TOL:  # NaN included
            self.daqp_status = f"optimal, but a row is {violation:.1e} off its bound"
            return None
        return x

    def solve_clarabel(self, P, q, A, l, u) -> Optional[np.ndarray]:
        """Clarabel's minimiser, or None (with `clarabel_status` saying why): A x + s
        = b with s in the zero cone for the rows with l = u, then in the nonnegative
        cone for A x <= u and -A x <= -l (finite bounds only)."""
        eq = l == u
        up = ~eq & (u < _INF)
        lo = ~eq & (l > -_INF)
        A_c = sp.csc_matrix(np.concatenate([A[eq], A[up], -A[lo]]))
        b = np.concatenate([u[eq], u[up], -l[lo]])
        cones = [cone(n) for cone, n in ((clarabel.ZeroConeT, int(eq.sum())),
                                         (clarabel.NonnegativeConeT,
                                          int(up.sum() + lo.sum()))) if n]
        result = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P)), q, A_c, b, cones,
                                        _CLARABEL_SETTINGS).solve()
        self.clarabel_status = str(result.status)
        x = np.asarray(result.x, float)
        if self.clarabel_status not in ("Solved", "AlmostSolved") \
                or not _violation(A, l, u, x) <= FEASIBILITY_TOL:
            return None
        return x


def _violation(A, l, u, x) -> float:
    """The largest distance of A x outside [l, u] (the rows' units)."""
    Ax = A @ x
    return float(max((l - Ax).max(), (Ax - u).max()))

