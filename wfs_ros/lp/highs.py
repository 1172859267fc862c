"""HiGHS via highspy: one model kept alive, only the objective changes between ICHM LPs,
and the simplex basis of the previous solve is reused (HiGHS' own hot start)."""

from __future__ import annotations

import numpy as np

from .base import GeneralLP, LPBackend, LPSolution, LPStatus, objective

try:
    import highspy
except ImportError as exc:  # pragma: no cover - dependency is pinned
    raise ImportError("the 'highs' LP backend needs highspy (pip install highspy)") from exc

_INF = highspy.kHighsInf


_banner_done = False


def _quiet_construct() -> highspy.Highs:
    """HiGHS prints a banner on the process' stdout (C level) when the first instance is made;
    that would corrupt machine-readable output (``wfs ... --json``), so the first construction
    runs with file descriptor 1 pointed at /dev/null."""
    global _banner_done
    if _banner_done:
        return highspy.Highs()
    import os
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            h = highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    _banner_done = True
    return h


def _new_highs() -> highspy.Highs:
    h = _quiet_construct()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("solver", "simplex")
    h.setOptionValue("presolve", "off")  # keeps the basis meaningful between solves
    h.setOptionValue("threads", 1)
    return h


def _highs_lp(c, A_eq, b_eq, G, h, lb, ub, maximize=True):
    n = len(c)
    A = np.vstack([A_eq, G]) if G.size else np.asarray(A_eq)
    if A.size == 0:
        A = np.zeros((0, n))
    row_lo = np.concatenate([b_eq, np.full(len(h), -_INF)])
    row_hi = np.concatenate([b_eq, h])
    lp = highspy.HighsLp()
    lp.num_col_ = n
    lp.num_row_ = A.shape[0]
    lp.col_cost_ = np.asarray(-c if maximize else c, dtype=float)
    lp.col_lower_ = np.asarray(lb, dtype=float)
    lp.col_upper_ = np.asarray(ub, dtype=float)
    lp.row_lower_ = row_lo.astype(float)
    lp.row_upper_ = row_hi.astype(float)
    # column-wise dense -> CSC
    mask = A != 0.0
    counts = mask.sum(axis=0)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    rows, cols = np.nonzero(mask.T)  # iterate column-major
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = start
    lp.a_matrix_.index_ = cols.astype(np.int32)
    lp.a_matrix_.value_ = A.T[rows, cols].astype(float)
    lp.a_matrix_.num_col_ = n
    lp.a_matrix_.num_row_ = A.shape[0]
    return lp


def _result(h: highspy.Highs, want_basis: bool) -> LPSolution:
    st = h.getModelStatus()
    if st == highspy.HighsModelStatus.kOptimal:
        sol = h.getSolution()
        x = np.array(sol.col_value)
        return LPSolution(
            LPStatus.OPTIMAL, x, -h.getInfo().objective_function_value, basis=h.getBasis() if want_basis else None
        )
    if st == highspy.HighsModelStatus.kInfeasible:
        return LPSolution(LPStatus.INFEASIBLE, detail=h.modelStatusToString(st))
    return LPSolution(LPStatus.FAILED, detail=h.modelStatusToString(st))


class HighsBackend(LPBackend):
    name = "highs"

    def __init__(self):
        self._h = _new_highs()
        self._lp = None
        self._shape = None
        self._idx = np.zeros(0, dtype=np.int32)

    def load(self, lp, warm: bool = True) -> None:
        shape = (lp.m, lp.A_eq.shape[0], lp.G.shape[0])
        if not warm:
            self._h = _new_highs()  # no basis, no factorisation: reproducible
        basis = self._h.getBasis() if (warm and self._lp is not None and shape == self._shape) else None
        hl = _highs_lp(np.zeros(lp.m), lp.A_eq, lp.b_eq, lp.G, lp.h, lp.lb, lp.ub)
        self._h.passModel(hl)
        if basis is not None and basis.valid:
            self._h.setBasis(basis)
        self._lp, self._shape = lp, shape
        self._idx = np.arange(lp.m, dtype=np.int32)

    provides_basis = True

    def maximize(self, c: np.ndarray, want_basis: bool = False) -> LPSolution:
        lp = self._require(self._lp)
        cost = -objective(lp, c)
        m = lp.m
        self._h.changeColsCost(m, self._idx if len(self._idx) == m else np.arange(m, dtype=np.int32), cost)
        self._h.run()
        res = _result(self._h, want_basis=False)
        if res.ok:
            res.value += float(np.dot(c, lp.b_F))
            if want_basis:
                b = self._h.getBasis()
                res.basis = (
                    np.fromiter((int(x) for x in b.col_status), np.int8, m),
                    np.fromiter((int(x) for x in b.row_status), np.int8, len(b.row_status)),
                )
        return res

    def get_basis(self):
        b = self._h.getBasis()
        return b if b.valid else None

    def set_basis(self, basis) -> None:
        if basis is not None:
            self._h.setBasis(basis)

    def solve(self, problem: GeneralLP) -> LPSolution:
        h = _new_highs()
        h.passModel(_highs_lp(problem.c, problem.A_eq, problem.b_eq, problem.G, problem.h, problem.lb, problem.ub))
        h.run()
        return _result(h, want_basis=False)
