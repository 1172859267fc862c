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
from numba import njit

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
            act = tN[ks] @ A.T  # (g, r): row activities of the non-basic part
            rhs = row_val[rows] - np.take_along_axis(act, rows, axis=1)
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

    def dual_table(self, Y: np.ndarray) -> np.ndarray:
        """Per basis, the linear maps n -> (duals y, reduced costs) stacked: (K, r + m, 3).

        Reduced costs of the tensions before clipping are ``(A_F^T - A_all^T Y) n``."""
        R = self.lp.A_F.T[None, :, :] - np.matmul(self.A_all.T[None, :, :], Y)
        return np.concatenate([Y, R], axis=1)

    def upper_bounds(self, D: np.ndarray, N: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """Rigorous upper bounds of ``max n_p . F`` for pairs (dual table ``D[ids[p]]``, normal ``N[p]``)."""
        lp = self.lp
        if ids is None:
            ids = np.arange(len(D))
        G = lp.G if lp.G.size else np.zeros((0, lp.m))
        return _bounds_kernel(np.ascontiguousarray(D), np.ascontiguousarray(ids, dtype=np.int64),
                              np.ascontiguousarray(N, dtype=float), lp.lb, lp.ub, lp.b_eq,
                              np.ascontiguousarray(lp.h, dtype=float), np.ascontiguousarray(G),
                              np.ascontiguousarray(lp.b_F, dtype=float), self.k_eq)


@njit(cache=True, nogil=True)
def _bounds_kernel(D, ids, N, lb, ub, beq, h, G, bF, ke):  # pragma: no cover - compiled
    P = ids.shape[0]
    m = lb.shape[0]
    r = D.shape[1] - m
    nin = r - ke
    out = np.empty(P)
    y = np.empty(r)
    rb = np.empty(m)
    for p in range(P):
        k = ids[p]
        n0, n1, n2 = N[p, 0], N[p, 1], N[p, 2]
        for i in range(r):
            y[i] = D[k, i, 0] * n0 + D[k, i, 1] * n1 + D[k, i, 2] * n2
        for j in range(m):
            rb[j] = D[k, r + j, 0] * n0 + D[k, r + j, 1] * n1 + D[k, r + j, 2] * n2
        for i in range(nin):  # inequality duals must be >= 0: clip and correct the reduced costs
            v = y[ke + i]
            if v < 0.0:
                for j in range(m):
                    rb[j] += v * G[i, j]
                y[ke + i] = 0.0
        tot = bF[0] * n0 + bF[1] * n1 + bF[2] * n2
        for j in range(m):
            a = rb[j] * lb[j]
            b = rb[j] * ub[j]
            tot += a if a > b else b
        for i in range(ke):
            tot += y[i] * beq[i]
        for i in range(nin):
            tot += y[ke + i] * h[i]
        out[p] = tot
    return out
