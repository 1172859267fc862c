"""Least-norm QPs: ``min 1/2 |x|^2`` s.t. ``row_lo <= A x <= row_hi`` and ``lb <= x <= ub``.

:class:`OsqpLeastNorm` keeps one OSQP problem alive: while the shape of ``A`` stays the same,
a new problem only replaces the matrix values and bounds, and OSQP starts from the previous
solution and its multipliers (warm start).  Before OSQP it tries the previous solution's active
set (:func:`solve_on_active_set`): one small linear solve, accepted only when the KKT conditions
hold, in which case it is the exact optimum (the QP is strictly convex); along a smooth motion
the active set rarely changes.  :class:`HighsLeastNorm` solves the same QP with HiGHS' QP
solver (a fallback: exact to its tolerances, no warm start).  ``A`` is dense (every entry is
kept in the sparse pattern, so exact zeros never change it).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
import scipy.sparse as sp


class QPStatus(StrEnum):
    """Outcome of one least-norm QP solve."""

    SOLVED = "solved"
    INFEASIBLE = "infeasible"
    FAILED = "failed"


@dataclass(frozen=True)
class ActiveSet:
    """Rows held at their upper / lower bound (equality rows are always held) and variables fixed
    at their lower / upper bound."""

    rows_hi: np.ndarray  # (r,) bool
    rows_lo: np.ndarray  # (r,) bool
    at_lb: np.ndarray  # (n,) bool
    at_ub: np.ndarray  # (n,) bool


@dataclass
class QPSolution:
    status: QPStatus
    x: np.ndarray | None = None
    detail: str = ""
    iterations: int = 0
    method: str = ""  # "active set" (the previous active set verified) or the solver's name
    active: ActiveSet | None = None  # the held constraints of an "active set" solution

    @property
    def ok(self) -> bool:
        return self.status == QPStatus.SOLVED


def active_set(A, row_lo, row_hi, lb, ub, x, tol: float = 1e-7) -> ActiveSet:
    """The constraints ``x`` meets with equality (within ``tol``, relative to each row's scale)."""
    A, x = np.asarray(A, float), np.asarray(x, float)
    lb, ub = np.asarray(lb, float), np.asarray(ub, float)
    ax = A @ x
    row_scale = 1.0 + np.abs(A).sum(axis=1)
    eq = row_lo == row_hi
    hi = ~eq & np.isfinite(row_hi) & (ax >= row_hi - tol * row_scale)
    lo = ~eq & ~hi & np.isfinite(row_lo) & (ax <= row_lo + tol * row_scale)
    at_lb = x <= lb + tol
    at_ub = ~at_lb & (x >= ub - tol)
    return ActiveSet(hi, lo, at_lb, at_ub)


def solve_on_active_set(
    A, row_lo, row_hi, lb, ub, act: ActiveSet, tol: float = 1e-9, max_changes: int = 0
) -> QPSolution | None:
    """The optimum if ``act`` is (or, with ``max_changes``, is that many constraint changes away
    from) the optimal active set: the least-norm point with the held constraints met with
    equality, returned only when it is feasible and every multiplier has the right sign (the KKT
    conditions, within ``tol``: it is then the optimum).  Between tries, the held constraint
    with the most wrongly signed multiplier is released, else the most violated one is added.
    None when no try meets the conditions (or a held set is degenerate)."""
    A = np.asarray(A, float)
    lb, ub = np.asarray(lb, float), np.asarray(ub, float)
    row_lo, row_hi = np.asarray(row_lo, float), np.asarray(row_hi, float)
    eq = row_lo == row_hi
    slack = tol * (1.0 + np.abs(A).sum(axis=1))
    hi_r, lo_r = act.rows_hi.copy(), act.rows_lo.copy()
    at_lb, at_ub = act.at_lb.copy(), act.at_ub.copy()
    for _ in range(max_changes + 1):
        W = eq | hi_r | lo_r
        fixed = at_lb | at_ub
        free = ~fixed
        x = np.where(at_ub, ub, lb)
        target = np.where(lo_r, row_lo, row_hi)[W]
        AW = A[W]
        M = AW[:, free]
        r = target - AW[:, fixed] @ x[fixed]
        if M.shape[0] > M.shape[1]:
            return None
        if M.shape[0]:
            try:
                y = np.linalg.solve(M @ M.T, r)  # M has full row rank iff M M^T is regular
            except np.linalg.LinAlgError:
                return None
            if not np.isfinite(y).all():
                return None
        else:
            y = np.zeros(0)
        x[free] = M.T @ y
        if M.shape[0] and (np.abs(M @ x[free] - r) > slack[W]).any():
            return None  # the solve lost accuracy
        # multipliers: rows held at hi need y <= 0, rows held at lo y >= 0 (free sign for
        # equalities); bounds: nu >= 0 at ub, <= 0 at lb.  wrong > 0 = wrongly signed.
        wrong_row = np.zeros(len(row_lo))
        yfull = np.zeros(len(row_lo))
        yfull[W] = y
        wrong_row[hi_r] = yfull[hi_r]
        wrong_row[lo_r] = -yfull[lo_r]
        nu = AW.T @ y - x
        wrong_var = np.where(at_ub, -nu, np.where(at_lb, nu, 0.0))
        i_row, i_var = int(np.argmax(wrong_row)), int(np.argmax(wrong_var))
        if wrong_row[i_row] > tol or wrong_var[i_var] > tol:
            if wrong_row[i_row] >= wrong_var[i_var]:
                hi_r[i_row] = lo_r[i_row] = False
            else:
                at_lb[i_var] = at_ub[i_var] = False
            continue
        ax = A @ x
        v_hi, v_lo = ax - row_hi - slack, row_lo - slack - ax
        v_ub, v_lb = x - ub - tol, lb - tol - x
        worst = [float(v.max(initial=-np.inf)) for v in (v_hi, v_lo, v_ub, v_lb)]
        k = int(np.argmax(worst))
        if worst[k] <= 0.0:
            return QPSolution(QPStatus.SOLVED, x, "active set", 0, "active set", ActiveSet(hi_r, lo_r, at_lb, at_ub))
        if k == 0:
            hi_r[int(np.argmax(v_hi))] = True
        elif k == 1:
            lo_r[int(np.argmax(v_lo))] = True
        elif k == 2:
            at_ub[int(np.argmax(v_ub))] = True
        else:
            at_lb[int(np.argmax(v_lb))] = True
    return None


def _dense_plus_identity(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSC arrays (data, indices, indptr) of ``[A; I]`` with every entry of ``A`` stored."""
    r, n = A.shape
    data = np.vstack([A, np.ones((1, n))]).ravel(order="F")
    col_rows = np.concatenate([np.arange(r), [r]])
    indices = (np.tile(col_rows, (n, 1)) + np.c_[np.zeros((n, r), dtype=np.int64), np.arange(n)]).ravel()
    indptr = np.arange(0, (r + 1) * (n + 1), r + 1)
    return data, indices, indptr


OSQP_SETTINGS = dict(
    verbose=False,
    polishing=True,
    warm_starting=True,
    eps_abs=1e-7,
    eps_rel=1e-7,
    max_iter=4000,
    polish_refine_iter=10,
    adaptive_rho=True,
)


class OsqpLeastNorm:
    """OSQP on the least-norm QP, warm-started between calls of the same shape (first the
    previous active set, then OSQP from its previous iterate)."""

    name = "osqp"

    def __init__(self, max_changes: int = 8, **settings):
        import osqp  # a pinned dependency

        self.max_changes = int(max_changes)  # active-set changes tried before OSQP
        self._osqp = osqp
        self.settings = {**OSQP_SETTINGS, **settings}
        self._prob: Any = None
        self._shape: tuple[int, int] | None = None
        self._pattern: tuple[np.ndarray, np.ndarray] | None = None
        self._active: ActiveSet | None = None
        self.last_iterations = 0  # ADMM iterations of the last solve (0: the active set held)

    def reset(self) -> None:
        """Forget the problem, its warm-start iterate and active set."""
        self._prob, self._shape, self._active = None, None, None

    def solve(self, A, row_lo, row_hi, lb, ub) -> QPSolution:
        A = np.asarray(A, dtype=np.float64)
        r, n = A.shape
        row_lo, row_hi = np.asarray(row_lo, float), np.asarray(row_hi, float)
        lb, ub = np.asarray(lb, float), np.asarray(ub, float)
        if self._active is not None and self._shape == (r, n):
            sol = solve_on_active_set(A, row_lo, row_hi, lb, ub, self._active, max_changes=self.max_changes)
            if sol is not None:
                self.last_iterations = 0
                self._active = sol.active
                return sol
        sol = self._osqp_solve(A, row_lo, row_hi, lb, ub)
        self._active = active_set(A, row_lo, row_hi, lb, ub, sol.x) if sol.ok and sol.x is not None else None
        return sol

    def _osqp_solve(self, A, row_lo, row_hi, lb, ub) -> QPSolution:
        r, n = A.shape
        if self._pattern is None or self._shape != (r, n):
            _, indices, indptr = _dense_plus_identity(A)
            self._pattern = (indices, indptr)
        indices, indptr = self._pattern
        data = np.vstack([A, np.ones((1, n))]).ravel(order="F")
        lo = np.concatenate([np.asarray(row_lo, float), np.asarray(lb, float)])
        hi = np.concatenate([np.asarray(row_hi, float), np.asarray(ub, float)])
        prob: Any = self._prob
        if prob is not None and self._shape == (r, n):
            prob.update(Ax=data, l=lo, u=hi)
        else:
            P = sp.identity(n, format="csc")
            Am = sp.csc_matrix((data, indices, indptr), shape=(r + n, n))
            prob = self._prob = self._osqp.OSQP()
            prob.setup(P, np.zeros(n), Am, lo, hi, **self.settings)
            self._shape = (r, n)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            res = prob.solve(raise_error=False)
            c = self._osqp.constant
            status_val, polished = res.info.status_val, res.info.status_polish == 1
            solved = status_val == c("OSQP_SOLVED")
            infeasible = status_val in (c("OSQP_PRIMAL_INFEASIBLE"), c("OSQP_PRIMAL_INFEASIBLE_INACCURATE"))
        it = self.last_iterations = int(res.info.iter)
        if solved:
            return QPSolution(
                QPStatus.SOLVED, np.asarray(res.x).copy(), "polished" if polished else "not polished", it, "osqp"
            )
        if infeasible:
            return QPSolution(QPStatus.INFEASIBLE, None, str(res.info.status), it, "osqp")
        self.reset()  # no iterate of a failed solve seeds the next one
        return QPSolution(QPStatus.FAILED, None, str(res.info.status), it, "osqp")


class HighsLeastNorm:
    """HiGHS' QP solver on the least-norm QP (a new model per call)."""

    name = "highs"

    def solve(self, A, row_lo, row_hi, lb, ub) -> QPSolution:
        import highspy

        from .highs import _quiet_construct

        A = np.asarray(A, dtype=np.float64)
        r, n = A.shape
        inf = highspy.kHighsInf
        h = _quiet_construct()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("threads", 1)
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = n, r
        lp.col_cost_ = np.zeros(n)
        lp.col_lower_ = np.asarray(lb, float)
        lp.col_upper_ = np.asarray(ub, float)
        lp.row_lower_ = np.where(np.isfinite(row_lo), row_lo, -inf).astype(float)
        lp.row_upper_ = np.where(np.isfinite(row_hi), row_hi, inf).astype(float)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = np.arange(0, r * (n + 1), r, dtype=np.int32)
        lp.a_matrix_.index_ = np.tile(np.arange(r, dtype=np.int32), n)
        lp.a_matrix_.value_ = A.ravel(order="F")
        lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = n, r
        h.passModel(lp)
        hess = highspy.HighsHessian()
        hess.dim_ = n
        hess.format_ = highspy.HessianFormat.kTriangular
        hess.start_ = np.arange(n + 1, dtype=np.int32)
        hess.index_ = np.arange(n, dtype=np.int32)
        hess.value_ = np.ones(n)
        h.passHessian(hess)
        h.run()
        st = h.getModelStatus()
        text = h.modelStatusToString(st)
        if st == highspy.HighsModelStatus.kOptimal:
            return QPSolution(QPStatus.SOLVED, np.asarray(h.getSolution().col_value, float), text, method="highs")
        if st in (highspy.HighsModelStatus.kInfeasible, highspy.HighsModelStatus.kUnboundedOrInfeasible):
            return QPSolution(QPStatus.INFEASIBLE, None, text, method="highs")
        return QPSolution(QPStatus.FAILED, None, text, method="highs")
