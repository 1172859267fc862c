"""Quantities of the muscle paths: L = dl/dq by jump-robust finite differences, C_JRF from the
path segments crossing into the distal chain (the method: :mod:`.opensim_model`)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..conventions import N_COORDS

_POS = np.array([-1.5, -0.5, 0.5, 1.5])  # interval mid-points of the samples -2..2 (units of h)


def robust_derivative(l: np.ndarray, h: float, thr: float) -> tuple[np.ndarray, np.ndarray]:
    """Derivative at the middle column of samples l (n x 5) at -2h..2h, jump-robust.

    The four interval slopes of a smooth length vary linearly (curvature); a jump of the
    length in one interval shows as a spike.  Rows whose slopes have second differences
    <= ``thr`` get the fourth-order central stencil.  Otherwise the interval whose removal
    leaves the most linear slopes is taken as the jump and a one-sided stencil on the points
    beyond it is used; if even the best removal leaves a residual > ``thr`` (several jumps)
    the row is marked unreliable and the median slope is returned.
    """
    d = (l[:, 0] - 8 * l[:, 1] + 8 * l[:, 3] - l[:, 4]) / (12 * h)
    slopes = np.diff(l, axis=1) / h
    unreliable = np.zeros(l.shape[0], dtype=bool)
    for i in np.flatnonzero(np.abs(np.diff(slopes, 2, axis=1)).max(axis=1) > thr):
        a, b, c, dd, ee = l[i]
        res = []
        for k in range(4):
            p, v = np.delete(_POS, k), np.delete(slopes[i], k)
            res.append(abs(v[1] - (v[0] + (v[2] - v[0]) * (p[1] - p[0]) / (p[2] - p[0]))))
        k = int(np.argmin(res))
        if res[k] > thr:
            unreliable[i] = True
            d[i] = np.median(slopes[i])
            continue
        d[i] = {
            0: (-2 * b - 3 * c + 6 * dd - ee) / (6 * h),  # jump in [-2h,-h]: points -h..2h
            1: (-3 * c + 4 * dd - ee) / (2 * h),  # jump in [-h,0]: points 0, h, 2h
            2: (3 * c - 4 * b + a) / (2 * h),  # jump in [0,h]: points 0, -h, -2h
            3: (a - 6 * b + 3 * c + 2 * dd) / (6 * h),  # jump in [h,2h]: points -2h..h
        }[k]
    return d, unreliable


def fd_length_jacobian(
    lengths: Callable[[np.ndarray], np.ndarray], q: np.ndarray, ranges: np.ndarray, h: float, thr: float
) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """``(L, unreliable)``: dl/dq (m x 7) of the path lengths ``lengths(q)`` at ``q`` with step ``h``
    (:func:`robust_derivative` inside the range, a one-sided third-order stencil into the range
    within 2h of a bound), and the (muscle, coordinate) entries that fell back to the median slope."""
    lo, hi = ranges[:, 0], ranges[:, 1]
    center = lengths(q)
    L = np.zeros((center.size, N_COORDS))
    unreliable: list[tuple[int, int]] = []
    for j in range(N_COORDS):
        e = np.zeros(N_COORDS)
        e[j] = h
        if lo[j] <= q[j] - 2 * h and q[j] + 2 * h <= hi[j]:
            l = np.column_stack([lengths(q - 2 * e), lengths(q - e), center, lengths(q + e), lengths(q + 2 * e)])
            L[:, j], bad = robust_derivative(l, h, thr)
            unreliable.extend((int(i), j) for i in np.flatnonzero(bad))
            continue
        side = 1.0 if q[j] - 2 * h < lo[j] else -1.0
        l1, l2, l3 = (lengths(q + k * side * e) for k in (1, 2, 3))
        L[:, j] = side * (-11 * center + 18 * l1 - 9 * l2 + 2 * l3) / (6 * h)
    return L, unreliable


def c_jrf_paths(paths, state, distal: frozenset[str], R_world: np.ndarray) -> np.ndarray:
    """C_JRF (3 x m, world frame) at the realized ``state`` from the current path points of
    ``paths`` (GeometryPath per muscle): the net pull per newton on the bodies in ``distal``."""
    C = np.zeros((3, len(paths)))
    for i, gp in enumerate(paths):
        cp = gp.getCurrentPath(state)
        pts, inD = [], []
        for k in range(cp.getSize()):
            pp = cp.get(k)
            v = pp.getLocationInGround(state)
            pts.append(np.array([v.get(0), v.get(1), v.get(2)]))
            inD.append(pp.getParentFrame().findBaseFrame().getName() in distal)
        f = np.zeros(3)
        for k in range(len(pts) - 1):
            if inD[k] == inD[k + 1]:
                continue
            d = pts[k + 1] - pts[k]
            n = np.linalg.norm(d)
            if n < 1e-12:
                continue
            u = d / n
            f += u if inD[k] else -u
        C[:, i] = R_world @ f
    return C
