"""scipy.optimize.linprog (HiGHS inside, rebuilt for every LP): the slow reference."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from .base import GeneralLP, LPBackend, LPSolution, LPStatus, objective


class ScipyBackend(LPBackend):
    name = "scipy"

    def __init__(self):
        self._lp = None

    def load(self, lp, warm: bool = True) -> None:
        self._lp = lp

    def maximize(self, c: np.ndarray, want_basis: bool = False) -> LPSolution:
        lp = self._require(self._lp)
        res = self.solve(GeneralLP(objective(lp, c), lp.A_eq, lp.b_eq, lp.G, lp.h, lp.lb, lp.ub))
        if res.ok:
            res.value += float(np.dot(c, lp.b_F))
        return res

    def solve(self, problem: GeneralLP) -> LPSolution:
        n = len(problem.c)
        res = linprog(
            -np.asarray(problem.c),
            A_ub=problem.G if problem.G.size else None,
            b_ub=problem.h if problem.G.size else None,
            A_eq=problem.A_eq if problem.A_eq.size else None,
            b_eq=problem.b_eq if problem.A_eq.size else None,
            bounds=np.column_stack([problem.lb, problem.ub]) if n else None,
            method="highs",
        )
        if res.status == 0:
            return LPSolution(LPStatus.OPTIMAL, np.asarray(res.x), -float(res.fun))
        if res.status == 2:
            return LPSolution(LPStatus.INFEASIBLE, detail=res.message)
        return LPSolution(LPStatus.FAILED, detail=res.message)
