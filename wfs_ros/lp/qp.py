"""Least-norm QPs: ``min 1/2 |x|^2`` s.t. ``row_lo <= A x <= row_hi`` and ``lb <= x <= ub``.

:class:`OsqpLeastNorm` keeps one OSQP problem alive: while the shape of ``A`` stays the same,
a new problem only replaces the matrix values and bounds, and OSQP starts from the previous
solution and its multipliers (warm start).  :class:`HighsLeastNorm` solves the same QP with
HiGHS' active-set QP solver (a fallback: exact to its tolerances, no warm start).  ``A`` is
dense (every entry is kept in the sparse pattern, so exact zeros never change it).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

SOLVED = "solved"
INFEASIBLE = "infeasible"
FAILED = "failed"


@dataclass
class QPSolution:
    status: str
    x: np.ndarray | None = None
    detail: str = ""
    iterations: int = 0

    @property
    def ok(self) -> bool:
        return self.status == SOLVED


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
    """OSQP on the least-norm QP, warm-started between calls of the same shape."""

    name = "osqp"

    def __init__(self, **settings):
        import osqp  # a pinned dependency

        self._osqp = osqp
        self.settings = {**OSQP_SETTINGS, **settings}
        self._prob = None
        self._shape: tuple[int, int] | None = None
        self.last_iterations = 0  # ADMM iterations of the last solve

    def reset(self) -> None:
        """Forget the problem and its warm-start iterate."""
        self._prob, self._shape = None, None

    def solve(self, A, row_lo, row_hi, lb, ub) -> QPSolution:
        A = np.asarray(A, dtype=np.float64)
        r, n = A.shape
        data, indices, indptr = _dense_plus_identity(A)
        lo = np.concatenate([np.asarray(row_lo, float), np.asarray(lb, float)])
        hi = np.concatenate([np.asarray(row_hi, float), np.asarray(ub, float)])
        if self._prob is not None and self._shape == (r, n):
            self._prob.update(Ax=data, l=lo, u=hi)
        else:
            P = sp.identity(n, format="csc")
            Am = sp.csc_matrix((data, indices, indptr), shape=(r + n, n))
            self._prob = self._osqp.OSQP()
            self._prob.setup(P, np.zeros(n), Am, lo, hi, **self.settings)
            self._shape = (r, n)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PendingDeprecationWarning)
            res = self._prob.solve(raise_error=False)
            c = self._osqp.constant
            status_val, polished = res.info.status_val, res.info.status_polish == 1
            solved = status_val == c("OSQP_SOLVED")
            infeasible = status_val in (c("OSQP_PRIMAL_INFEASIBLE"), c("OSQP_PRIMAL_INFEASIBLE_INACCURATE"))
        it = self.last_iterations = int(res.info.iter)
        if solved:
            return QPSolution(SOLVED, np.asarray(res.x).copy(), "polished" if polished else "not polished", it)
        if infeasible:
            return QPSolution(INFEASIBLE, None, str(res.info.status), it)
        self.reset()  # no iterate of a failed solve seeds the next one
        return QPSolution(FAILED, None, str(res.info.status), it)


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
            return QPSolution(SOLVED, np.asarray(h.getSolution().col_value, float), text)
        if st in (highspy.HighsModelStatus.kInfeasible, highspy.HighsModelStatus.kUnboundedOrInfeasible):
            return QPSolution(INFEASIBLE, None, text)
        return QPSolution(FAILED, None, text)
