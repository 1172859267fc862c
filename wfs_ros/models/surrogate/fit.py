"""Piecewise tensor-product cubic splines: fitting on a grid and evaluation with gradients.

A :class:`GridSpline` interpolates values given on a rectilinear grid (many channels at once) with
a tensor product of cubic B-splines (not-a-knot ends, ``scipy.interpolate.make_interp_spline``
along each axis in turn).  Along an axis it may consist of *pieces* split at breakpoints: each
piece is interpolated from the nodes inside it only, so nothing is smoothed across a kink or
jump, and at a range bound the derivative is the one-sided one of the in-range data.  Evaluation
is a local de Boor step per axis (4 basis values and derivatives) and one small matrix product.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline

#: nodes closer than this (rad) are one node of a piece (the pair around another breakpoint)
_DUP = 1e-5


@dataclass
class GridSpline:
    """Piecewise tensor-product cubic spline of ``C`` channels over ``d`` axes."""

    #: per axis: the pieces' start values (sorted) and knot vectors
    starts: list[list[float]]
    knots: list[list[list[float]]]
    #: per axis and piece: index of the piece's first coefficient
    offsets: list[list[int]]
    coefs: np.ndarray  # (n_0, ..., n_{d-1}, C)

    @property
    def ndim(self) -> int:
        return len(self.starts)

    def evaluate(self, x: Sequence[float]) -> np.ndarray:
        """(d + 1, C): the value and the d partial derivatives at point ``x``."""
        d = self.ndim
        sl, vals, ders = [], [], []
        for a in range(d):
            st = self.starts[a]
            p = bisect.bisect_right(st, x[a]) - 1 if len(st) > 1 else 0
            i, b, db = _basis(self.knots[a][max(p, 0)], float(x[a]))
            j = self.offsets[a][max(p, 0)] + i - 3
            sl.append(slice(j, j + 4))
            vals.append(b)
            ders.append(db)
        sub = self.coefs[tuple(sl)].reshape(4**d, -1)
        if d == 3:
            (b0, b1, b2), (d0, d1, d2) = vals, ders
            r0 = np.array((b0, d0, b0, b0))
            r1 = np.array((b1, b1, d1, b1))
            r2 = np.array((b2, b2, b2, d2))
            W = (r0[:, :, None, None] * r1[:, None, :, None] * r2[:, None, None, :]).reshape(4, 64)
        elif d == 2:
            (b0, b1), (d0, d1) = vals, ders
            r0 = np.array((b0, d0, b0))
            r1 = np.array((b1, b1, d1))
            W = (r0[:, :, None] * r1[:, None, :]).reshape(3, 16)
        else:
            B, D = np.array(vals), np.array(ders)
            W = np.empty((d + 1,) + (4,) * d)
            for o in range(d + 1):
                w = D[0] if o == 1 else B[0]
                for a in range(1, d):
                    w = np.multiply.outer(w, D[a] if o == a + 1 else B[a])
                W[o] = w
            W = W.reshape(d + 1, -1)
        return W @ sub

    # -- storage ---------------------------------------------------------------------------
    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        out = {f"{prefix}coefs": self.coefs}
        for a in range(self.ndim):
            out[f"{prefix}starts{a}"] = np.asarray(self.starts[a])
            out[f"{prefix}offsets{a}"] = np.asarray(self.offsets[a])
            lens = [len(t) for t in self.knots[a]]
            out[f"{prefix}knotlens{a}"] = np.asarray(lens)
            out[f"{prefix}knots{a}"] = np.concatenate([np.asarray(t) for t in self.knots[a]])
        return out

    @classmethod
    def from_arrays(cls, arrays, prefix: str, ndim: int) -> GridSpline:
        starts, knots, offsets = [], [], []
        for a in range(ndim):
            starts.append([float(v) for v in arrays[f"{prefix}starts{a}"]])
            offsets.append([int(v) for v in arrays[f"{prefix}offsets{a}"]])
            flat = np.asarray(arrays[f"{prefix}knots{a}"], dtype=float)
            cuts = np.cumsum(arrays[f"{prefix}knotlens{a}"])[:-1]
            knots.append([t.tolist() for t in np.split(flat, cuts)])
        coefs = np.ascontiguousarray(arrays[f"{prefix}coefs"], dtype=float)
        spl = cls(starts=starts, knots=knots, offsets=offsets, coefs=coefs)
        spl.check()
        return spl

    def check(self) -> None:
        """Raise ValueError if the arrays are not a consistent spline (a damaged cache)."""
        if self.coefs.ndim != self.ndim + 1:
            raise ValueError("spline coefficient array has the wrong rank")
        for a in range(self.ndim):
            n = 0
            if len(self.knots[a]) != len(self.starts[a]) or len(self.offsets[a]) != len(self.starts[a]):
                raise ValueError("spline pieces inconsistent")
            for t, off in zip(self.knots[a], self.offsets[a]):
                if off != n or len(t) < 8 or np.any(np.diff(t) < 0) or not np.all(np.isfinite(t)):
                    raise ValueError("spline knots inconsistent")
                n += len(t) - 4
            if n != self.coefs.shape[a]:
                raise ValueError("spline coefficients do not match the knots")
        if not np.all(np.isfinite(self.coefs)):
            raise ValueError("spline coefficients are not finite")


def _basis(t: list[float], x: float) -> tuple[int, list[float], list[float]]:
    """Knot interval ``i`` (3 <= i <= len(t) - 5) containing x (clamped to the spline's span) and
    the 4 cubic B-spline basis values and derivatives of functions i-3..i there."""
    lo, hi = t[3], t[-4]
    x = lo if x < lo else hi if x > hi else x
    i = bisect.bisect_right(t, x) - 1
    i = 3 if i < 3 else len(t) - 5 if i > len(t) - 5 else i
    left = [0.0] * 4
    right = [0.0] * 4
    N = [1.0, 0.0, 0.0, 0.0]
    N2 = N
    for j in range(1, 4):
        left[j] = x - t[i + 1 - j]
        right[j] = t[i + j] - x
        saved = 0.0
        for r in range(j):
            temp = N[r] / (right[r + 1] + left[j - r])
            N[r] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        N[j] = saved
        if j == 2:
            N2 = N[:3]
    dN = []
    for r in range(4):
        j = i - 3 + r
        a = N2[r - 1] / (t[j + 3] - t[j]) if r >= 1 else 0.0
        b = N2[r] / (t[j + 4] - t[j + 1]) if r <= 2 else 0.0
        dN.append(3.0 * (a - b))
    return i, N, dN


def piece_nodes(x: np.ndarray, breaks: Sequence[float]) -> list[np.ndarray]:
    """Indices of the nodes of each piece of one axis.  A breakpoint b sits between the nodes
    b - eps and b + eps; the pair around a breakpoint that is not this spline's counts once."""
    bounds = sorted(breaks)
    out = []
    edges = [-np.inf, *bounds, np.inf]
    for p in range(len(edges) - 1):
        sel = np.flatnonzero((x > edges[p]) & (x < edges[p + 1]))
        keep = [int(sel[0])] if sel.size else []
        for k in sel[1:]:
            if x[k] - x[keep[-1]] > _DUP:
                keep.append(int(k))
        if len(keep) < 4:
            raise ValueError(f"a spline piece needs 4 nodes, got {len(keep)} in ({edges[p]:.4f}, {edges[p + 1]:.4f})")
        out.append(np.asarray(keep))
    return out


def fit_grid(nodes: Sequence[np.ndarray], values: np.ndarray, breaks: Sequence[Sequence[float]]) -> GridSpline:
    """Interpolate ``values`` (n_0, ..., n_{d-1}, C) given at the grid ``nodes`` (one array per
    axis), split into pieces at ``breaks`` (one list per axis)."""
    c = np.asarray(values, dtype=float)
    starts, knots, offsets = [], [], []
    for a, x in enumerate(nodes):
        x = np.asarray(x, dtype=float)
        chunks, st, kn, off, n = [], [], [], [], 0
        for p, sel in enumerate(piece_nodes(x, breaks[a])):
            spl = make_interp_spline(x[sel], np.take(c, sel, axis=a), k=3, axis=a)
            chunks.append(np.moveaxis(spl.c, 0, a))
            st.append(-np.inf if p == 0 else float(x[sel[0]]))
            kn.append(spl.t.tolist())
            off.append(n)
            n += spl.c.shape[0]
        c = np.concatenate(chunks, axis=a)
        st[0] = float(x[0]) - 1.0
        starts.append(st)
        knots.append(kn)
        offsets.append(off)
    return GridSpline(starts=starts, knots=knots, offsets=offsets, coefs=np.ascontiguousarray(c))


def _poly_design(nodes: Sequence[np.ndarray], degree: int) -> np.ndarray:
    """Chebyshev tensor terms of total degree <= ``degree`` at every grid node (C order)."""
    d = len(nodes)
    mesh = np.meshgrid(*[2 * (np.asarray(x) - x[0]) / (x[-1] - x[0]) - 1 for x in nodes], indexing="ij")
    cheb = [np.polynomial.chebyshev.chebvander(m.ravel(), degree) for m in mesh]
    terms = [t for t in np.ndindex(*(degree + 1,) * d) if sum(t) <= degree]
    return np.column_stack([np.prod([cheb[a][:, t[a]] for a in range(d)], axis=0) for t in terms])


def gross_outliers(
    nodes: Sequence[np.ndarray], values: np.ndarray, threshold, degree: int = 6, rounds: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """Samples farther than ``threshold`` (per channel or scalar; at least 8 robust standard
    deviations of the channel's residuals) from a robust global fit, and that fit: a polynomial of
    total degree ``degree`` in the grid coordinates, refitted without the flagged samples a few
    times.  Finds patches of failed samples that no local test can
    (their neighbours failed too), e.g. MoBL-ARMS' EDCM near deviation = flexion = 0."""
    v = np.asarray(values, dtype=float)
    if v.shape[-1] == 0:
        return np.zeros(v.shape, dtype=bool), np.zeros(v.shape)
    flat = v.reshape(-1, v.shape[-1])
    thr = np.array(np.broadcast_to(np.asarray(threshold, dtype=float), flat.shape[-1:]))
    A = _poly_design(nodes, degree)
    # the fit uses every other node along each axis (the polynomial is smooth; 1/2^d of the cost)
    sub = np.zeros(v.shape[:-1], dtype=bool)
    sub[tuple(slice(None, None, 2) for _ in nodes)] = True
    sub = sub.ravel()
    fin = np.isfinite(flat)
    ok = fin.copy()
    fit = np.zeros(flat.shape)
    todo = list(range(flat.shape[1]))
    for r in range(rounds):
        if not todo:
            break
        groups: dict[bytes, list[int]] = {}
        for c in todo:
            groups.setdefault(np.packbits(ok[:, c]).tobytes(), []).append(c)
        nxt = []
        for cs in groups.values():
            rows = sub & ok[:, cs[0]]
            if rows.sum() <= A.shape[1]:
                continue
            coef = np.linalg.lstsq(A[rows], flat[rows][:, cs], rcond=None)[0]
            fit[:, cs] = A @ coef
            if r == 0:
                res = np.where(fin[:, cs], flat[:, cs] - fit[:, cs], np.nan)
                mad = np.nanmedian(np.abs(res - np.nanmedian(res, axis=0)), axis=0)
                thr[cs] = np.maximum(thr[cs], 8 * 1.4826 * mad)
            for c in cs:
                new_ok = fin[:, c] & (np.abs(flat[:, c] - fit[:, c]) <= thr[c])
                if not np.array_equal(new_ok, ok[:, c]):
                    ok[:, c] = new_ok
                    nxt.append(c)
        todo = nxt
    return (~ok).reshape(v.shape), fit.reshape(v.shape)


def cubic_deviation(nodes: Sequence[np.ndarray], values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest and smallest (over the axes) distance of each sample from the cubic through its
    neighbours (two each side, twins skipped) along an axis; 0 / inf where none can be formed."""
    v = np.asarray(values, dtype=float)
    w = v
    dmax = np.zeros(v.shape)
    dmin = np.full(v.shape, np.inf)
    for a, x in enumerate(nodes):
        x = np.asarray(x, dtype=float)
        left, right = neighbour_index(x)
        idx = np.arange(len(x))
        l2, r2 = left[left], right[right]
        inner = np.flatnonzero((left != idx) & (l2 != left) & (right != idx) & (r2 != right))
        if not inner.size:
            continue
        wm = np.moveaxis(w, a, 0)
        dev = np.full(wm.shape, np.nan)
        for i in inner:
            xs = x[[l2[i], left[i], right[i], r2[i]]]
            lag = [np.prod([(x[i] - xs[m]) / (xs[k] - xs[m]) for m in range(4) if m != k]) for k in range(4)]
            pred = lag[0] * wm[l2[i]] + lag[1] * wm[left[i]] + lag[2] * wm[right[i]] + lag[3] * wm[r2[i]]
            dev[i] = np.abs(wm[i] - pred)
        dev = np.moveaxis(dev, 0, a)
        known = np.isfinite(dev)
        dmax = np.where(known, np.fmax(dmax, dev), dmax)
        dmin = np.where(known, np.fmin(dmin, dev), dmin)
    return dmax, dmin


def repair_spikes(
    nodes: Sequence[np.ndarray], values: np.ndarray, threshold, plausible=None, gross=None
) -> tuple[np.ndarray, int]:
    """Replace bad samples, where OpenSim's wrapping failed (NaN, metre-long or zero paths at single
    postures or small patches): NaN; outside ``plausible`` = (lo, hi) times the channel's median
    (if given); or off the cubic through its neighbours (two each side) by more than ``threshold``
    (per channel or scalar) along some axis and by more than half of it along every axis (a
    smooth function, even with a kink along one axis, follows that cubic closely along the others);
    or, with ``gross``, farther than that from a robust global fit (:func:`gross_outliers`).
    Bad samples are filled from their valid neighbours (the residual from the global fit, when it is
    used), patches from the rim inwards.  Returns the
    repaired copy and the number of samples replaced."""
    v = np.array(values, dtype=float)
    thr = np.broadcast_to(np.asarray(threshold, dtype=float), v.shape[-1:])
    bad = ~np.isfinite(v)
    if plausible is not None:
        med = np.nanmedian(np.where(bad, np.nan, v), axis=tuple(range(v.ndim - 1)))
        with np.errstate(invalid="ignore"):
            bad |= (v < plausible[0] * med) | (v > plausible[1] * med)
    smooth = None
    if gross is not None:
        far, smooth = gross_outliers(nodes, np.where(bad, np.nan, v), gross)
        bad |= far
    dmax, dmin = cubic_deviation(nodes, np.where(bad, np.nan, v))
    bad |= (dmax > thr) & (dmin > thr / 2)
    base = smooth if smooth is not None else np.zeros(v.shape)
    v = v - base  # the residual from the global fit is inpainted (smooth where the fit is good)
    v[bad] = np.nan
    for _ in range(200):
        hole = np.isnan(v)
        if not hole.any():
            break
        acc = np.zeros(v.shape)
        cnt = np.zeros(v.shape)
        for a, x in enumerate(nodes):
            left, right = neighbour_index(np.asarray(x, dtype=float))
            vm = np.moveaxis(v, a, 0)
            for nb in (left, right):
                nv = np.moveaxis(vm[nb], 0, a)
                ok = np.isfinite(nv)
                acc += np.where(ok, nv, 0.0)
                cnt += ok
        fill = np.where(cnt > 0, acc / np.maximum(cnt, 1), np.nan)
        if not np.isfinite(fill[hole]).any():
            break
        v = np.where(hole, fill, v)
    if np.isnan(v).any():
        v = np.where(np.isnan(v), np.nanmedian(v, axis=tuple(range(v.ndim - 1))), v)
    return v + base, int(bad.sum())


def neighbour_index(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest node left and right of each node that is not its twin (closer than
    the duplicate distance); a node's own index where there is none."""
    n = len(x)
    left, right = np.arange(n), np.arange(n)
    for i in range(n):
        j = i - 1
        while j >= 0 and x[i] - x[j] <= _DUP:
            j -= 1
        left[i] = j if j >= 0 else i
        j = i + 1
        while j < n and x[j] - x[i] <= _DUP:
            j += 1
        right[i] = j if j < n else i
    return left, right


def line_derivatives(
    nodes: Sequence[np.ndarray], values: np.ndarray, breaks: Sequence[Sequence[float]], exclude: np.ndarray
) -> np.ndarray:
    """(n_0, ..., n_{d-1}, C, d): the partial derivatives of ``values`` at the grid nodes along
    each axis, from 1-D interpolating cubic splines through the runs of nodes not in ``exclude``
    (same shape as ``values``) within each spline piece (split at ``breaks``); NaN at excluded
    nodes and in runs of fewer than 4 nodes.  No run crosses an excluded node, so a jump of the
    values next to excluded nodes does not reach the derivatives of the others."""
    v = np.asarray(values, dtype=float)
    ex = np.asarray(exclude, dtype=bool)
    out = np.full(v.shape + (len(nodes),), np.nan)
    for a, x in enumerate(nodes):
        x = np.asarray(x, dtype=float)
        n = len(x)
        vm = np.moveaxis(v, a, 0).reshape(n, -1)
        em = np.moveaxis(ex, a, 0).reshape(n, -1)
        dm = np.full(vm.shape, np.nan)
        bounds = [-np.inf, *sorted(breaks[a]), np.inf]
        for p, sel in enumerate(piece_nodes(x, breaks[a])):
            inside = np.flatnonzero((x > bounds[p]) & (x < bounds[p + 1]))
            twins = inside[~np.isin(inside, sel)]
            pat, inv = np.unique(em[sel], axis=1, return_inverse=True)
            inv = np.asarray(inv).reshape(-1)
            for u in range(pat.shape[1]):
                cols = np.flatnonzero(inv == u)
                free = ~pat[:, u]
                # runs of consecutive free nodes of the piece
                edges = np.flatnonzero(np.diff(np.concatenate([[0], free.astype(int), [0]])))
                for s0, s1 in zip(edges[::2], edges[1::2]):
                    if s1 - s0 < 4:
                        continue
                    idx = sel[s0:s1]
                    spl = make_interp_spline(x[idx], vm[np.ix_(idx, cols)], k=3, axis=0)
                    dm[np.ix_(idx, cols)] = spl.derivative()(x[idx])
            for t in twins:
                k = sel[np.argmin(np.abs(x[sel] - x[t]))]
                dm[t] = dm[k]
        out[..., a] = np.moveaxis(dm.reshape((n,) + tuple(np.delete(v.shape, a))), 0, a)
    return out
