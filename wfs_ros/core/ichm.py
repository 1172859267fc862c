"""Iterative Convex Hull Method (paper Sec. 2.2; Skuric et al.) on a posture's LP data.

Vertices of the WFS are found by LPs ``max c . F(t)`` along the outward normals ``c`` of the
current hull's faces.  A face whose support exceeds its offset by at most ``tol`` newtons is
final; the method stops when every face of the hull is final.  The hull is then an inner
approximation of the true set whose every face lies within ``tol`` of the true boundary, and
``{F : n_f . F <= support_f}`` over the same faces is an outer one.

With a backend that reports simplex bases (HiGHS), each vertex keeps the bases that produced
it, and three things follow (:mod:`.basis`, :mod:`.simplex`):

* a face is first tested without an LP: the bases of its vertices (then of their neighbours)
  give rigorous weak-duality upper bounds on its support;
* the LP of a face the bounds cannot settle starts from the basis that bounded it best and is
  solved by a compiled primal simplex (a few pivots); only the first LP of a cold run (which
  needs a phase 1) and any LP the compiled simplex gives up on go to the backend;
* warm start: the previous cycle's bases (``seeds``), re-evaluated with the new matrices, give
  the initial vertices.

The guarantee is the same in every case: inner points are primal feasible tension vectors, and
a face is final only on a rigorous upper bound of its support (or the backend's LP value).
"""
from __future__ import annotations

import time

import numpy as np
from numba import njit
from scipy.spatial import ConvexHull, QhullError

from ..lp.base import INFEASIBLE
from .basis import BasisEvaluator, BasisSet, basis_from_status
from .constraints import ellipse_measure, shear_ratio
from .result import (DEGENERATE, GH_INFEASIBLE, INFEASIBLE as R_INFEASIBLE, ITERATION_CAP, OK,
                     SOLVER_FAILURE, WFSResult)
from .simplex import OPTIMAL as PIVOT_OK
from .simplex import solve_batch

RING_BOUNDS = True  # faces their own vertices' bases cannot settle try their neighbours' bases
SEED_GAP = 1.0  # seeds kept: within this fraction of tol of the support along their direction
WIDTH = 4  # bases kept per vertex
SEED_WIDTH = 2  # of which from the previous cycle's seeds
MAX_PIVOTS = 500  # per compiled LP; beyond it the LP goes to the backend
_KEY = np.int64(1 << 20)  # face key: sorted vertex ids in base 2^20 (fewer than 1M points)


def initial_directions() -> np.ndarray:
    """The 6 axis and 8 diagonal directions (14 unit vectors)."""
    axes = np.vstack([np.eye(3), -np.eye(3)])
    diag = np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], float)
    return np.vstack([axes, diag / np.sqrt(3.0)])


def _grow(a: np.ndarray, need: int, fill=0) -> np.ndarray:
    if len(a) >= need:
        return a
    out = np.full((max(need, 2 * len(a)),) + a.shape[1:], fill, dtype=a.dtype)
    out[: len(a)] = a
    return out


class _Store:
    """Points found so far, their tensions, their bases and the LP bookkeeping."""

    def __init__(self, lp, backend, use_bases: bool, pivots: bool, warm: bool):
        self.lp, self.backend, self.warm = lp, backend, warm
        self.use_bases = use_bases
        self.pivots = pivots and use_bases
        m = lp.m
        self.P = np.empty((256, 3))
        self.T = np.empty((256, m))
        self.n = 0
        self.scale = 1.0
        self.lp_count = self.backend_lps = self.pivot_count = 0
        self.failure: str | None = None
        self.infeasible = False
        self.loaded = False
        self.n_dropped = 0
        if use_bases:
            self.ev = ev = BasisEvaluator(lp)
            r = ev.r
            self.A = np.ascontiguousarray(ev.A_all)
            self.row_val = np.concatenate([lp.b_eq, lp.h]).astype(float)
            self.ke = ev.k_eq
            self.AF = np.ascontiguousarray(lp.A_F)
            self.Bb = np.zeros((512, r), np.int64)
            self.Bu = np.zeros((512, m), bool)
            self.Bc = np.zeros((512, 3))
            self.D = np.zeros((512, r + m, 3))
            self.nb = 0
            self.VB = np.full((256, WIDTH), -1, np.int64)  # vertex -> basis ids

    # -- storage -----------------------------------------------------------------------------
    def _push_bases(self, basic, upper, c, D) -> np.ndarray:
        k = len(basic)
        need = self.nb + k
        self.Bb, self.Bu, self.Bc, self.D = (_grow(self.Bb, need), _grow(self.Bu, need),
                                             _grow(self.Bc, need), _grow(self.D, need))
        ids = np.arange(self.nb, need)
        self.Bb[ids], self.Bu[ids], self.Bc[ids], self.D[ids] = basic, upper, c, D
        self.nb = need
        return ids

    def add(self, F, T, bids=None, width: int = WIDTH):
        """Adds points (merging equal ones, attaching their bases).  Returns (vertex ids, new mask)."""
        F = np.ascontiguousarray(F, dtype=float).reshape(-1, 3)
        if len(F):
            self.scale = max(self.scale, float(np.max(np.abs(F))))
        self.P = _grow(self.P, self.n + len(F))
        vid, new = _merge_points(self.P, self.n, F, 1e-9 * self.scale)
        k = int(new.sum())
        if k:
            self.T = _grow(self.T, self.n + k)
            self.T[self.n: self.n + k] = np.asarray(T)[new]
            if self.use_bases:
                self.VB = _grow(self.VB, self.n + k, fill=-1)
            self.n += k
        if bids is not None:
            _attach(self.VB, vid, np.asarray(bids, np.int64), width)
        return vid, new

    def basis_set(self, ids) -> BasisSet:
        ids = np.asarray(ids, dtype=np.int64)
        return BasisSet(self.Bb[ids].copy(), self.Bu[ids].copy(), self.Bc[ids].copy())

    # -- LPs ---------------------------------------------------------------------------------
    def _backend_lp(self, c):
        """One LP through the backend: (support, F, t, basis id or -1), or None on failure."""
        if not self.loaded:
            self.backend.load(self.lp, warm=self.warm)
            self.loaded = True
        self.lp_count += 1
        self.backend_lps += 1
        sol = self.backend.maximize(c, want_basis=self.use_bases)
        if not sol.ok:
            if sol.status == INFEASIBLE:
                self.infeasible = True
            else:
                self.failure = f"LP {sol.status}: {sol.detail}"
            return None
        t = np.asarray(sol.x, float)
        F = self.lp.force(t)
        sup, bid = float(c @ F), -1
        basis = basis_from_status(*sol.basis, c) if (self.use_bases and sol.basis is not None) else None
        if basis is not None:
            feas, _, Y = self.ev.evaluate(BasisSet(basis.basic[None], basis.upper[None, : self.lp.m], c[None]))
            if feas[0]:
                D = self.ev.dual_table(Y)
                bid = int(self._push_bases(basis.basic[None], basis.upper[None, : self.lp.m], c[None], D)[0])
                sup = max(sup, float(self.ev.upper_bounds(D, c[None])[0]))
        return sup, F, t, bid

    def solve(self, N: np.ndarray, start: np.ndarray | None):
        """LPs along the rows of N, from the basis ids ``start`` (compiled) or via the backend.
        Returns (support (k,), F (k, 3), t (k, m), basis ids (k,)) or None on failure."""
        k = len(N)
        sup, F, T = np.empty(k), np.empty((k, 3)), np.empty((k, self.lp.m))
        bids = np.full(k, -1, np.int64)
        todo = np.arange(k)
        if self.pivots and start is not None and k:
            lp = self.lp
            feas_tol = 1e-7 * self.ev.scale
            Tn, Bn, Un, Yn, bound, st, piv = solve_batch(
                self.A, self.AF, lp.b_F, lp.lb, lp.ub, self.row_val, self.ke, np.ascontiguousarray(N),
                self.Bb[start], self.Bu[start], MAX_PIVOTS, feas_tol)
            self.pivot_count += int(piv.sum())
            self.lp_count += k
            ok = st == PIVOT_OK
            if ok.any():
                res = 1e-9 * self.ev.scale
                if self.ke:
                    ok &= np.max(np.abs(Tn @ lp.A_eq.T - lp.b_eq), axis=1) <= res
                if lp.G.size:
                    ok &= np.max(Tn @ lp.G.T - lp.h, axis=1) <= res
            i = np.flatnonzero(ok)
            if len(i):
                F[i] = Tn[i] @ lp.A_F.T + lp.b_F
                T[i] = Tn[i]
                sup[i] = np.maximum(bound[i], np.einsum("ij,ij->i", N[i], F[i]))
                bids[i] = self._push_bases(Bn[i], Un[i], N[i], self.ev.dual_table(Yn[i]))
            todo = np.flatnonzero(~ok)
        for i in todo:
            r = self._backend_lp(N[i])
            if r is None:
                return None
            sup[i], F[i], T[i], bids[i] = r
        return sup, F, T, bids

    # -- warm start --------------------------------------------------------------------------
    def seed(self, seeds: BasisSet, tol: float) -> None:
        """Re-evaluates previous bases with the current matrices; their primal points seed the hull.

        A seed is kept only if it is still primal feasible and, by its own dual bound, within
        ``tol`` of the true support along the direction that produced it: points that drifted
        inside would only add small faces (the hull would grow from cycle to cycle).  Bases no
        longer primal feasible are dropped, not re-solved: the faces over the gap they leave get
        their LPs in the main loop (measured: fewer LPs than re-solving each one)."""
        feas, T, Y = self.ev.evaluate(seeds)
        ok = np.flatnonzero(feas)
        if len(ok):
            C = seeds.c[ok]
            F = T[ok] @ self.lp.A_F.T + self.lp.b_F
            D = self.ev.dual_table(Y[ok])
            gap = self.ev.upper_bounds(D, C) - np.einsum("ij,ij->i", C, F)
            near = gap <= SEED_GAP * tol
            ok, F, D = ok[near], F[near], D[near]
            bids = self._push_bases(seeds.basic[ok], seeds.upper[ok], seeds.c[ok], D)
            self.add(F, T[ok], bids, width=SEED_WIDTH)
        self.n_dropped = int(len(seeds) - len(ok))


@njit(cache=True, nogil=True)
def _merge_points(P, n, F, tol):  # pragma: no cover - compiled
    """Vertex id of each row of F: an equal point's (within tol, max norm) or a new one appended
    to P after the n existing ones (P has room)."""
    k = F.shape[0]
    vid = np.empty(k, np.int64)
    new = np.zeros(k, np.bool_)
    cnt = n
    for i in range(k):
        found = -1
        for j in range(cnt):
            if (abs(P[j, 0] - F[i, 0]) <= tol and abs(P[j, 1] - F[i, 1]) <= tol
                    and abs(P[j, 2] - F[i, 2]) <= tol):
                found = j
                break
        if found < 0:
            P[cnt, 0], P[cnt, 1], P[cnt, 2] = F[i, 0], F[i, 1], F[i, 2]
            found = cnt
            new[i] = True
            cnt += 1
        vid[i] = found
    return vid, new


@njit(cache=True, nogil=True)
def _attach(VB, vid, bids, width):  # pragma: no cover - compiled
    for i in range(vid.shape[0]):
        b = bids[i]
        if b < 0:
            continue
        row = VB[vid[i]]
        for s in range(width):
            if row[s] < 0:
                row[s] = b
                break


@njit(cache=True, nogil=True)
def _pair_bound(D, k, n0, n1, n2, lb, ub, row_val, A, bF, ke, y, rb):  # pragma: no cover - compiled
    """Weak-duality bound of max n . F from basis k's dual table (see BasisEvaluator.dual_table)."""
    r = y.shape[0]
    m = lb.shape[0]
    for i in range(r):
        y[i] = D[k, i, 0] * n0 + D[k, i, 1] * n1 + D[k, i, 2] * n2
    for j in range(m):
        rb[j] = D[k, r + j, 0] * n0 + D[k, r + j, 1] * n1 + D[k, r + j, 2] * n2
    for i in range(ke, r):  # inequality duals must be >= 0: clip and correct the reduced costs
        v = y[i]
        if v < 0.0:
            for j in range(m):
                rb[j] += v * A[i, j]
            y[i] = 0.0
    tot = bF[0] * n0 + bF[1] * n1 + bF[2] * n2
    for j in range(m):
        a = rb[j] * lb[j]
        b = rb[j] * ub[j]
        tot += a if a > b else b
    for i in range(r):
        tot += y[i] * row_val[i]
    return tot


@njit(cache=True, nogil=True)
def _face_bounds(S, faces, N, thr, VB, D, lb, ub, row_val, A, bF, ke, inc_ptr, inc_face, ring):  # pragma: no cover
    """Per face: the smallest basis bound of its support over its vertices' bases and, if that
    does not reach ``thr``, over the bases of its 1-ring; and the basis id giving it."""
    R = faces.shape[0]
    r = D.shape[1] - lb.shape[0]
    y = np.empty(r)
    rb = np.empty(lb.shape[0])
    out = np.full(R, np.inf)
    best = np.full(R, -1, np.int64)
    nv = VB.shape[0]
    stamp = np.full(nv, -1, np.int64)
    W = VB.shape[1]
    for p in range(R):
        f = faces[p]
        n0, n1, n2 = N[p, 0], N[p, 1], N[p, 2]
        u, bi = np.inf, -1
        for a in range(3):
            v = S[f, a]
            stamp[v] = p
            for s in range(W):
                k = VB[v, s]
                if k < 0:
                    break
                val = _pair_bound(D, k, n0, n1, n2, lb, ub, row_val, A, bF, ke, y, rb)
                if val < u:
                    u, bi = val, k
        if ring and u > thr[p]:
            for a in range(3):
                v0 = S[f, a]
                for q in range(inc_ptr[v0], inc_ptr[v0 + 1]):
                    g = inc_face[q]
                    for c in range(3):
                        v = S[g, c]
                        if stamp[v] == p:
                            continue
                        stamp[v] = p
                        for s in range(W):
                            k = VB[v, s]
                            if k < 0:
                                break
                            val = _pair_bound(D, k, n0, n1, n2, lb, ub, row_val, A, bF, ke, y, rb)
                            if val < u:
                                u, bi = val, k
                if u <= thr[p]:
                    break
        out[p] = u
        best[p] = bi
    return out, best


def _empty(status, lp_count, t0, tol, detail="", warm=False) -> WFSResult:
    return WFSResult(status=status, lp_count=lp_count, time_s=time.perf_counter() - t0, tol=tol,
                     detail=detail, warm=warm)


def _keys(S: np.ndarray) -> np.ndarray:
    s = np.sort(S, axis=1).astype(np.int64)
    return (s[:, 0] * _KEY + s[:, 1]) * _KEY + s[:, 2]


def _lookup(keys_sorted: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Index into keys_sorted of each key, -1 where absent."""
    if not len(keys_sorted):
        return np.full(len(keys), -1, np.int64)
    i = np.minimum(np.searchsorted(keys_sorted, keys), len(keys_sorted) - 1)
    return np.where(keys_sorted[i] == keys, i, -1)


def _hull(points: np.ndarray) -> ConvexHull:
    """Incremental qhull of the points; near-degenerate inputs (thin sets with many coplanar
    points) retry with wide merges allowed."""
    try:
        return ConvexHull(points, incremental=True)
    except QhullError:
        return ConvexHull(points, incremental=True, qhull_options="Qt Q12")


def _add_points(hull: ConvexHull, points: np.ndarray) -> ConvexHull:
    """Adds the points after the hull's own to it, or rebuilds it from all of them when qhull's
    incremental update fails on a precision error."""
    try:
        hull.add_points(points[hull.points.shape[0]:])
        return hull
    except QhullError:
        hull.close()
        return _hull(points)


def _full_rank(V: _Store) -> bool:
    pts = V.P[: V.n]
    return len(pts) >= 4 and np.linalg.matrix_rank(pts - pts.mean(axis=0), tol=1e-6 * V.scale) >= 3


def ichm(lp, backend, tol: float = 1.0, max_lps: int = 20000, options=None,
         gh_constrained: bool | None = None, seeds: BasisSet | None = None) -> WFSResult:
    """ICHM, cold or (with ``seeds`` from :attr:`WFSResult.bases`) warm-started."""
    t0 = time.perf_counter()
    use_bases = bool(getattr(backend, "provides_basis", False))
    warm = seeds is not None and len(seeds) > 0 and use_bases
    V = _Store(lp, backend, use_bases, pivots=getattr(backend, "allow_pivots", True), warm=warm)
    gh = bool(lp.G.size) if gh_constrained is None else gh_constrained
    if warm:
        V.seed(seeds, tol)
    if not warm or not _full_rank(V):
        D0 = initial_directions()
        first = V.solve(D0[:1], None)  # phase 1 by the backend
        if first is not None and V.use_bases and first[3][0] >= 0:
            rest = V.solve(D0[1:], np.full(len(D0) - 1, first[3][0]))
        elif first is not None:
            rest = V.solve(D0[1:], None)
        else:
            rest = None
        for r in (first, rest):
            if r is not None:
                V.add(r[1], r[2], r[3] if use_bases else None)
    if V.infeasible:
        return _empty(GH_INFEASIBLE if gh else R_INFEASIBLE, V.lp_count, t0, tol,
                      "no muscle tensions satisfy " + ("the GH constraints" if gh else "equilibrium and bounds"))
    if V.failure:
        return _empty(SOLVER_FAILURE, V.lp_count, t0, tol, V.failure)
    if not _full_rank(V):
        res = _empty(DEGENERATE, V.lp_count, t0, tol, "feasible forces span fewer than 3 dimensions")
        res.vertices, res.tensions = V.P[: V.n].copy(), V.T[: V.n].copy()
        return res
    try:
        hull = _hull(V.P[: V.n])
    except QhullError as exc:
        return _empty(DEGENERATE, V.lp_count, t0, tol, f"qhull: {exc}".splitlines()[0])

    fkeys, fsup = np.zeros(0, np.int64), np.zeros(0)  # final faces (sorted keys) and support bounds
    memo: dict[bytes, float] = {}  # rounded normal -> support found by its LP
    status = OK
    n_certified = 0
    rebuilds = 0
    lb_, ub_ = lp.lb, lp.ub
    while True:
        S = hull.simplices
        keys = _keys(S)
        todo = np.flatnonzero(_lookup(fkeys, keys) < 0)
        if not len(todo):
            break
        eqs = hull.equations[todo]
        normals, offsets = np.ascontiguousarray(eqs[:, :3]), -eqs[:, 3]
        new_keys, new_sup = [], []
        start = None
        if use_bases:
            order = np.argsort(S.ravel(), kind="stable")
            inc_ptr = np.searchsorted(S.ravel()[order], np.arange(V.n + 1))
            inc_face = order // 3
            ub, best = _face_bounds(S, todo, normals, offsets + tol, V.VB[: V.n], V.D, lb_, ub_,
                                    V.row_val, V.A, lp.b_F, V.ke, inc_ptr, inc_face, RING_BOUNDS)
            settled = ub - offsets <= tol
            new_keys.append(keys[todo[settled]])
            new_sup.append(ub[settled])
            n_certified += int(settled.sum())
            todo, normals, offsets, start = todo[~settled], normals[~settled], offsets[~settled], best[~settled]
        added = stale = False
        if len(todo):
            rn = np.round(normals, 9)
            _, first, inv = np.unique(rn, axis=0, return_index=True, return_inverse=True)
            inv = inv.reshape(-1)
            # one LP per distinct normal, and none for a normal already solved in this run
            known = np.array([memo.get(rn[i].tobytes(), np.nan) for i in first])
            ask = np.flatnonzero(np.isnan(known))
            if V.lp_count + len(ask) > max_lps:
                status = ITERATION_CAP
                break
            sup_u = known.copy()
            new_u = np.zeros(len(first), bool)
            if len(ask):
                st = start[first[ask]] if start is not None else None
                if st is not None and np.any(st < 0):
                    st = None if not V.nb else np.where(st < 0, 0, st)
                r = V.solve(normals[first[ask]], st)
                if r is None:
                    return _empty(SOLVER_FAILURE if V.failure else R_INFEASIBLE, V.lp_count, t0, tol,
                                  V.failure or "LP became infeasible", warm)
                sup, F, T, bids = r
                _, new = V.add(F, T, bids if use_bases else None)
                sup_u[ask], new_u[ask] = sup, new
                for i, v in zip(first[ask].tolist(), sup.tolist()):
                    memo[rn[i].tobytes()] = v
            s = sup_u[inv]
            fin = s - offsets <= tol
            new_keys.append(keys[todo[fin]])
            new_sup.append(s[fin])
            added = bool(new_u.any())
            stale = bool(np.any(~fin & ~new_u[inv]))  # a known point lies beyond a face: qhull dropped it
        ak = np.concatenate([fkeys] + new_keys)
        asup = np.concatenate([fsup] + new_sup)
        o = np.argsort(ak, kind="stable")
        fkeys, fsup = ak[o], asup[o]
        if not added:
            if not stale or rebuilds >= 3:
                break
            # rebuild the hull from all points (incremental qhull can skip near-coplanar points)
            rebuilds += 1
            hull.close()
            try:
                hull = _hull(V.P[: V.n])
            except QhullError as exc:
                return _empty(DEGENERATE, V.lp_count, t0, tol, f"qhull: {exc}".splitlines()[0], warm)
            fkeys, fsup = np.zeros(0, np.int64), np.zeros(0)
            continue
        try:
            hull = _add_points(hull, V.P[: V.n])
        except QhullError as exc:
            return _empty(DEGENERATE, V.lp_count, t0, tol, f"qhull: {exc}".splitlines()[0], warm)
    hull.close()
    idx = _lookup(fkeys, _keys(hull.simplices))
    support = np.full(len(idx), np.nan)
    support[idx >= 0] = fsup[idx[idx >= 0]]
    res = finish(lp, hull, support, V, status, t0, tol, options, warm=warm)
    if use_bases:
        res.detail = (f"{n_certified} faces certified by basis bounds; {V.lp_count} LPs "
                      f"({V.backend_lps} by {getattr(backend, 'name', 'the backend')}, "
                      f"{V.lp_count - V.backend_lps} by compiled pivots: {V.pivot_count})")
    return res


def finish(lp, hull, support, V: _Store, status, t0, tol, options=None, warm=False) -> WFSResult:
    pts, tens = V.P[: V.n], V.T[: V.n]
    vid = hull.vertices
    remap = -np.ones(len(pts), dtype=np.int64)
    remap[vid] = np.arange(len(vid))
    faces = remap[hull.simplices]
    normals = hull.equations[:, :3].copy()
    # orient every triangle counter-clockwise seen from outside (right-hand rule = outward normal)
    p0, p1, p2 = (pts[hull.simplices[:, i]] for i in range(3))
    flip = np.einsum("ij,ij->i", np.cross(p1 - p0, p2 - p0), normals) < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    offsets = -hull.equations[:, 3].copy()
    gaps = support - offsets
    if np.all(np.isfinite(gaps)):
        tol_reached = float(max(0.0, np.max(gaps)))
    else:
        tol_reached = float("inf")
        status = ITERATION_CAP
    Vx, T = pts[vid].copy(), tens[vid].copy()
    jw = lp.jrf_world(T)
    jg = jw @ lp.R_0_GF
    ra = (options.ratio_cc, options.ratio_ap) if options is not None else (0.5, 0.3)
    res = WFSResult(
        status=status, vertices=Vx, faces=faces, normals=normals, offsets=offsets, support=support,
        tensions=T, jrf_world=jw, jrf_gf=jg, ellipse_ratio=ellipse_measure(jg, *ra),
        shear_ratio=shear_ratio(jg), tol=tol, tol_reached=tol_reached, lp_count=V.lp_count,
        time_s=time.perf_counter() - t0, warm=warm, options=options, lp=lp,
    )
    if V.use_bases:
        b = V.VB[vid].ravel()
        res.bases = V.basis_set(b[b >= 0])
    return res
