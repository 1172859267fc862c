"""The per-frame bounded Gauss-Newton fit of :mod:`wfs_ros.pose.solve`, compiled (numba).

The same chain as :class:`wfs_ros.pose.kinematics.ArmKinematics` (its arrays are passed in) and
the same residuals: unit directions minus the measured ones (``kind`` 0), or the rotation vector
between the model's and the measured segment frames (``kind`` 1, ~ 0.5 sum_c model_c x meas_c,
whose Jacobian is the segment's angular-velocity Jacobian).  Explicit 3x3 loops: a frame costs
tens of microseconds instead of the numpy version's milliseconds of call overhead.
"""

from __future__ import annotations

import numpy as np
from numba import njit

DIRECTIONS_KIND = 0
FRAMES_KIND = 1


@njit(cache=True)
def _mm(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def _mv(A, v, out):
    for i in range(3):
        out[i] = A[i, 0] * v[0] + A[i, 1] * v[1] + A[i, 2] * v[2]


@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def chain_state(q, coord, sign, K, K2, axes, P, W):
    """Prefix products P (9, 3, 3) and world axes W (8, 3) of the chain at q (in place)."""
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            P[0, i, j] = 1.0 if i == j else 0.0
    for k in range(8):
        th = sign[k] * q[coord[k]]
        s, c = np.sin(th), 1.0 - np.cos(th)
        for i in range(3):
            for j in range(3):
                E[i, j] = (1.0 if i == j else 0.0) + s * K[k, i, j] + c * K2[k, i, j]
        _mv(P[k], axes[k], W[k])
        _mm(P[k], E, P[k + 1])


@njit(cache=True)
def evaluate(kind, q, targets, active, coord, sign, depth, K, K2, axes, vecs, frames0, need_j, r, J, model):
    """Residual r (12,), Jacobian J (12, 7) (when need_j) and the model at q in ``model`` (4, 3, 3):
    the directions in ``model[:, :, 0]`` or the frames in ``model[:3]``.  ``targets`` (4, 3, 3)
    likewise; rows of inactive targets are zero."""
    P = np.empty((9, 3, 3))
    W = np.empty((8, 3))
    chain_state(q, coord, sign, K, K2, axes, P, W)
    r[:] = 0.0
    J[:] = 0.0
    tmp = np.empty(3)
    col = np.empty(3)
    if kind == 0:
        raw = np.empty((4, 3))
        fa2 = np.empty(3)
        _mv(P[4], vecs[0], raw[0])  # upper arm
        _mv(P[5], vecs[1], tmp)
        _mv(P[6], vecs[2], fa2)
        for i in range(3):
            raw[1, i] = tmp[i] + fa2[i]  # forearm
        _mv(P[8], vecs[3], raw[2])  # hand
        _mv(P[8], vecs[4], raw[3])  # knuckles
        for d in range(4):
            n = np.sqrt(raw[d, 0] ** 2 + raw[d, 1] ** 2 + raw[d, 2] ** 2)
            for i in range(3):
                model[d, i, 0] = raw[d, i] / n
            if active[d] == 0.0:
                continue
            for i in range(3):
                r[3 * d + i] = model[d, i, 0] - targets[d, i, 0]
            if not need_j:
                continue
            Jv = np.zeros((3, 7))
            for k in range(depth[d]):
                if d == 1 and k == 5:
                    _cross(W[k], fa2, col)  # pronation turns the radius part only
                else:
                    _cross(W[k], raw[d], col)
                for i in range(3):
                    Jv[i, coord[k]] += sign[k] * col[i]
            for c in range(7):
                dot = model[d, 0, 0] * Jv[0, c] + model[d, 1, 0] * Jv[1, c] + model[d, 2, 0] * Jv[2, c]
                for i in range(3):
                    J[3 * d + i, c] = (Jv[i, c] - model[d, i, 0] * dot) / n
    else:
        for s in range(3):
            _mm(P[depth[s]], frames0[s], model[s])
            if active[s] == 0.0:
                continue
            for c in range(3):
                _cross(model[s, :, c], targets[s, :, c], col)
                for i in range(3):
                    r[3 * s + i] -= 0.5 * col[i]
            if need_j:
                for k in range(depth[s]):
                    for i in range(3):
                        J[3 * s + i, coord[k]] += sign[k] * W[k, i]


@njit(cache=True)
def fit(kind, q, targets, active, prior, w_prior, free, lo, hi, iters, coord, sign, depth, K, K2, axes, vecs, frames0):
    """Bounded Gauss-Newton from q with a pull ``w_prior`` towards ``prior``; ``free`` zeroes the
    columns of held coordinates.  Returns q, the squared residual and the model at q (as in
    :func:`evaluate`)."""
    q = q.copy()
    r = np.empty(12)
    J = np.empty((12, 7))
    model = np.zeros((4, 3, 3))
    w2 = w_prior * w_prior
    for _ in range(iters):
        evaluate(kind, q, targets, active, coord, sign, depth, K, K2, axes, vecs, frames0, True, r, J, model)
        for c in range(7):
            for i in range(12):
                J[i, c] *= free[c]
        A = J.T @ J
        g = J.T @ r
        for c in range(7):
            A[c, c] += w2[c]
            g[c] = -(g[c] + w2[c] * (q[c] - prior[c]))
        step = np.linalg.solve(A, g)
        moved = 0.0
        for c in range(7):
            x = min(max(q[c] + step[c], lo[c]), hi[c])
            moved = max(moved, abs(x - q[c]))
            q[c] = x
        if moved < 2e-4:
            break
    evaluate(kind, q, targets, active, coord, sign, depth, K, K2, axes, vecs, frames0, False, r, J, model)
    return q, float(np.sum(r * r)), model
