"""OSQP (ADMM) as an LP solver: ``P = 0``, warm-started from the previous solution, with
solution polishing.  ADMM reaches the LP's vertex only to its tolerances; polishing (an
active-set refinement) usually makes it exact.  A solve that OSQP itself reports as not
solved is a failure (never returned as a vertex).  The accuracy actually reached is measured
by tests and the benchmark, not assumed."""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from .base import GeneralLP, LPBackend, LPSolution, LPStatus, objective

try:
    import osqp
except ImportError as exc:  # pragma: no cover
    raise ImportError("the 'osqp' LP backend needs osqp (pip install osqp)") from exc

SETTINGS = dict(
    verbose=False,
    polishing=True,
    warm_starting=True,
    eps_abs=1e-4,
    eps_rel=1e-4,
    max_iter=20000,
    polish_refine_iter=10,
    adaptive_rho=True,
    scaling=10,
)


def _stack(A_eq, b_eq, G, h, lb, ub):
    n = len(lb)
    blocks = [A_eq, G, np.eye(n)]
    A = np.vstack([b for b in blocks if b.size])
    lo = np.concatenate([b_eq, np.full(len(h), -np.inf), lb])
    hi = np.concatenate([b_eq, h, ub])
    return sp.csc_matrix(A), lo, hi


def _run(prob, n_var) -> LPSolution:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        res = prob.solve(raise_error=False)
        return _interpret(res, n_var)


def _interpret(res, n_var) -> LPSolution:
    status = res.info.status
    if res.info.status_val == osqp.constant("OSQP_SOLVED"):
        detail = "polished" if res.info.status_polish == 1 else "not polished"
        return LPSolution(LPStatus.OPTIMAL, np.asarray(res.x[:n_var]).copy(), -res.info.obj_val, detail=detail)
    if res.info.status_val in (
        osqp.constant("OSQP_PRIMAL_INFEASIBLE"),
        osqp.constant("OSQP_PRIMAL_INFEASIBLE_INACCURATE"),
    ):
        return LPSolution(LPStatus.INFEASIBLE, detail=status)
    return LPSolution(LPStatus.FAILED, detail=status)


class OsqpBackend(LPBackend):
    accuracy = 2e-4  # ADMM to eps 1e-4 (polished): points nearer than ~2e-4 of the set's size are one
    name = "osqp"

    def __init__(self, **settings):
        self.settings = {**SETTINGS, **settings}
        self._prob = None
        self._lp = None
        self._pattern = None

    def load(self, lp, warm: bool = True) -> None:
        A, lo, hi = _stack(lp.A_eq, lp.b_eq, lp.G, lp.h, lp.lb, lp.ub)
        P = sp.csc_matrix((lp.m, lp.m))
        pattern = (A.shape, A.indptr.tobytes(), A.indices.tobytes())
        same = warm and self._prob is not None and self._pattern == pattern
        if same and self._prob is not None:
            # keep OSQP's factorisation structure and its warm-start iterate
            self._prob.update(Ax=A.data, l=lo, u=hi)
        else:
            self._prob = osqp.OSQP()
            self._prob.setup(P, np.zeros(lp.m), A, lo, hi, **self.settings)
        self._pattern = pattern
        self._lp = lp

    def maximize(self, c: np.ndarray, want_basis: bool = False) -> LPSolution:
        prob, lp = self._require(self._prob), self._require(self._lp)
        prob.update(q=-objective(lp, c))
        res = _run(prob, lp.m)
        if res.status == LPStatus.FAILED:
            # one retry at 10x looser tolerances; the result says so in its detail
            loose = 10.0 * self.settings["eps_abs"]
            prob.update_settings(eps_abs=loose, eps_rel=loose, max_iter=4 * self.settings["max_iter"])
            res = _run(prob, lp.m)
            prob.update_settings(
                eps_abs=self.settings["eps_abs"], eps_rel=self.settings["eps_rel"], max_iter=self.settings["max_iter"]
            )
            if res.ok:
                res.detail += f" (retry at eps {loose:g})"
        if res.ok:
            res.value += float(np.dot(c, lp.b_F))
        return res

    def solve(self, problem: GeneralLP) -> LPSolution:
        A, lo, hi = _stack(problem.A_eq, problem.b_eq, problem.G, problem.h, problem.lb, problem.ub)
        n = len(problem.c)
        prob = osqp.OSQP()
        prob.setup(sp.csc_matrix((n, n)), -np.asarray(problem.c, float), A, lo, hi, **self.settings)
        return _run(prob, n)
