"""Simplex bases re-evaluated with new matrices: primal points and rigorous support bounds.

The LP of one posture, in the standard form the HiGHS backend uses, has variables
``z = [t; s]`` (tensions, row activities), constraint ``[A_all, -I] z = 0`` with
``A_all = [A_eq; G]`` and the box ``lo <= z <= hi`` (``s`` of an equality row is fixed, of an
inequality row bounded above by ``h``).  A basis is the set of ``r`` basic variables plus, for
each non-basic one, the bound it sits at.

For a basis and (possibly new) matrices:

* the **primal** basic solution is a vertex of the tension polytope when it lies in the box, so
  ``F = A_F t + b_F`` is then a valid point of the WFS (an inner point, usually a vertex);
* for any direction ``n`` the basis' **duals** ``y`` give, by weak duality, an upper bound
  ``UB(n) >= max n . F(t)``, valid whatever ``y`` is (inequality duals are clipped to >= 0),
  and exact when the basis is optimal for ``n``.

Both are evaluated for many bases and faces at once with batched numpy linear algebra.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BASIC = 1
UPPER = 2


@dataclass
class Basis:
    basic: np.ndarray  # (r,) indices into z = [t; s]
    upper: np.ndarray  # (m + r,) bool: non-basic variable at its upper bound
    c: np.ndarray  # (3,) the direction whose LP produced it


def basis_from_status(col_status: np.ndarray, row_status: np.ndarray, c: np.ndarray) -> Basis | None:
    m = len(col_status)
    basic = np.concatenate([np.flatnonzero(col_status == BASIC), m + np.flatnonzero(row_status == BASIC)])
    if len(basic) != len(row_status):
        return None
    upper = np.concatenate([col_status == UPPER, row_status == UPPER])
    return Basis(basic.astype(np.int64), upper, np.asarray(c, float).copy())


class BasisEvaluator:
    """Evaluates bases against one posture's :class:`~.problem.LPData`."""

    def __init__(self, lp):
        self.lp = lp
        m = lp.m
        self.k_eq = lp.A_eq.shape[0]
        A_all = np.vstack([lp.A_eq, lp.G]) if lp.G.size else lp.A_eq
        self.A_all = A_all
        self.r = A_all.shape[0]
        self.Abar = np.hstack([A_all, -np.eye(self.r)])
        self.zlo = np.concatenate([lp.lb, lp.b_eq, np.full(len(lp.h), -np.inf)])
        self.zhi = np.concatenate([lp.ub, lp.b_eq, lp.h])
        self.C = np.vstack([lp.A_F.T, np.zeros((self.r, 3))])  # objective n -> C n over z
        self.scale = max(1.0, float(np.max(np.abs(lp.ub))))

    def evaluate(self, bases: list[Basis]):
        """Returns ``(feasible (K,), t (K, m), Y (K, r, 3))`` for the bases.

        Only the tight rows and basic tensions form the square system to solve (the basic row
        activities follow), so bases are grouped by their number of basic tensions and each
        group is solved as one batch."""
        K, r, m = len(bases), self.r, self.lp.m
        t = np.zeros((K, m))
        Y = np.zeros((K, r, 3))
        feas = np.zeros(K, bool)
        if K == 0:
            return feas, t, Y
        lp, A = self.lp, self.A_all
        upper = np.stack([b.upper for b in bases])
        col_up = upper[:, :m]
        is_basic = np.zeros((K, m + r), bool)
        np.put_along_axis(is_basic, np.stack([b.basic for b in bases]), True, axis=1)
        basic_cols = is_basic[:, :m]
        nb = basic_cols.sum(axis=1)
        # non-basic tensions at their bounds; tight rows at theirs (inequality rows at h)
        tN = np.where(col_up, lp.ub, lp.lb)
        tN[basic_cols] = 0.0
        row_val = np.concatenate([lp.b_eq, lp.h])
        for size in np.unique(nb):
            ks = np.flatnonzero(nb == size)
            if size == 0:
                t[ks] = tN[ks]
                feas[ks] = True
                continue
            # indices of the basic tensions and of the tight rows, in increasing order
            cols = np.argsort(~basic_cols[ks], axis=1, kind="stable")[:, :size]  # (g, size)
            tight = ~is_basic[ks, m:]
            if np.any(tight.sum(axis=1) != size):
                continue
            rows = np.argsort(~tight, axis=1, kind="stable")[:, :size]  # (g, size)
            Asub = A[rows[:, :, None], cols[:, None, :]]  # (g, size, size)
            rhs = row_val[rows] - np.einsum("gij,gj->gi", A[rows], tN[ks])
            try:
                xb = np.linalg.solve(Asub, rhs[..., None])[..., 0]
                W = np.linalg.solve(np.transpose(Asub, (0, 2, 1)), lp.A_F.T[cols])  # (g, size, 3)
            except np.linalg.LinAlgError:
                continue  # a singular group is simply not used (rare; bases come from the solver)
            tk = tN[ks].copy()
            np.put_along_axis(tk, cols, xb, axis=1)
            t[ks] = tk
            feas[ks] = True
            Yk = np.zeros((len(ks), r, 3))
            np.put_along_axis(Yk, rows[:, :, None], W, axis=1)
            Y[ks] = Yk
        eps = 1e-7 * self.scale
        feas &= np.all(np.isfinite(t), axis=1)
        feas &= np.all(t >= lp.lb - eps, axis=1) & np.all(t <= lp.ub + eps, axis=1)
        t = np.clip(t, lp.lb, lp.ub)
        if self.k_eq:
            feas &= np.max(np.abs(t @ lp.A_eq.T - lp.b_eq), axis=1) <= 1e-9 * self.scale
        if lp.G.size:
            feas &= np.max(t @ lp.G.T - lp.h, axis=1) <= 1e-9 * self.scale
        return feas, t, Y

    def upper_bounds(self, Y: np.ndarray, N: np.ndarray) -> np.ndarray:
        """Rigorous upper bounds of ``max n_p . F`` for pairs (dual factors ``Y[p]``, normal ``N[p]``)."""
        lp = self.lp
        y = np.einsum("prj,pj->pr", Y, N)
        y[:, self.k_eq:] = np.maximum(y[:, self.k_eq:], 0.0)
        rbar = N @ lp.A_F - y @ self.A_all  # (P, m)
        box = np.maximum(rbar * lp.lb, rbar * lp.ub).sum(axis=1)
        rows = y[:, : self.k_eq] @ lp.b_eq + (y[:, self.k_eq:] @ lp.h if lp.G.size else 0.0)
        return N @ lp.b_F + box + rows
