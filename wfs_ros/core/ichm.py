"""Iterative Convex Hull Method (paper Sec. 2.2; Skuric et al.) on a posture's LP data.

Vertices of the WFS are found by LPs ``max c . F(t)`` along the outward normals ``c`` of the
current hull's faces.  A face whose support exceeds its offset by at most ``tol`` newtons is
final; the method stops when every face of the hull is final.  The hull is then an inner
approximation of the true set whose every face lies within ``tol`` of the true boundary, and
``{F : n_f . F <= support_f}`` over the same faces is an outer one.

With a backend that reports simplex bases (HiGHS), each vertex keeps the bases that produced
it.  A face is then first tested without an LP: its vertices' bases give rigorous upper
bounds on its support (:mod:`.basis`); only faces the bounds cannot settle get an LP.
Warm start: the previous cycle's bases (``seeds``), re-evaluated with the new matrices, give
the initial vertices; the guarantee is the same as a cold run's.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..lp.base import INFEASIBLE
from .basis import BasisEvaluator, BasisSet, basis_from_status
from .constraints import ellipse_measure, shear_ratio
from .result import (DEGENERATE, GH_INFEASIBLE, INFEASIBLE as R_INFEASIBLE, ITERATION_CAP, OK,
                     SOLVER_FAILURE, WFSResult)


RING_BOUNDS = True  # faces their own vertices' bases cannot settle try their neighbours' bases
SEED_GAP = 1.0  # seeds kept: within this fraction of tol of the support along their direction


def initial_directions() -> np.ndarray:
    """The 6 axis and 8 diagonal directions (14 unit vectors)."""
    axes = np.vstack([np.eye(3), -np.eye(3)])
    diag = np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], float)
    return np.vstack([axes, diag / np.sqrt(3.0)])


class _Vertices:
    """Points found so far, their tensions, their bases and the LP bookkeeping."""

    def __init__(self, lp, backend, use_bases):
        self.lp, self.backend = lp, backend
        self.use_bases = use_bases
        self.ev = BasisEvaluator(lp) if use_bases else None
        self.points: list[np.ndarray] = []
        self.tensions: list[np.ndarray] = []
        self.vbases: list[list[int]] = []  # vertex -> basis ids
        # bases as rows of arrays (basis id = row): basic indices, tension-at-upper flags, direction
        r = self.ev.r if use_bases else 0
        self._Bb = np.zeros((256, r), np.int64)
        self._Bu = np.zeros((256, lp.m), bool)
        self._Bc = np.zeros((256, 3))
        self.nb = 0
        self.Y: list = []  # basis id -> its dual-table row (r + m, 3), True once in _D, None = to do
        self.lp_count = 0
        self.failure: str | None = None
        self.infeasible = False
        self.scale = 1.0
        self._P = np.empty((256, 3))
        self._D = None
        self._n_tabled = 0  # bases [0, _n_tabled) have their row of _D
        self.n_dropped = 0

    def _grow_bases(self, need: int) -> None:
        while len(self._Bb) < need:
            self._Bb = np.vstack([self._Bb, np.zeros_like(self._Bb)])
            self._Bu = np.vstack([self._Bu, np.zeros_like(self._Bu)])
            self._Bc = np.vstack([self._Bc, np.zeros_like(self._Bc)])

    def _push_basis(self, basis, table=None) -> int:
        self._grow_bases(self.nb + 1)
        i = self.nb
        self._Bb[i], self._Bu[i], self._Bc[i] = basis.basic, basis.upper[: self.lp.m], basis.c
        self.Y.append(table)
        self.nb += 1
        return i

    def basis_set(self, ids) -> BasisSet:
        ids = np.asarray(ids, dtype=np.int64)
        return BasisSet(self._Bb[ids].copy(), self._Bu[ids].copy(), self._Bc[ids].copy())

    def dual_factors(self, ids: np.ndarray) -> np.ndarray:
        """The table of dual maps (:meth:`BasisEvaluator.dual_table`), complete for ``ids``."""
        nb = self.nb
        if self._D is None or len(self._D) < nb:
            cap = max(2 * nb, 256)
            D = np.zeros((cap, self.ev.r + self.lp.m, 3))
            if self._D is not None:
                D[: len(self._D)] = self._D
            self._D = D
        missing = [i for i in range(self._n_tabled, nb) if self.Y[i] is None]
        if missing:
            _, _, Ym = self.ev.evaluate(self.basis_set(missing))
            self._D[missing] = self.ev.dual_table(Ym)
        done = [i for i in range(self._n_tabled, nb) if self.Y[i] is not None]
        for i in done:
            self._D[i] = self.Y[i]
        for i in missing:
            self.Y[i] = True
        self._n_tabled = nb
        return self._D

    def query(self, c):
        """LP along c: returns (support, F, t, basis) or None on failure."""
        self.lp_count += 1
        sol = self.backend.maximize(c, want_basis=self.use_bases)
        if not sol.ok:
            if sol.status == INFEASIBLE:
                self.infeasible = True
            else:
                self.failure = f"LP {sol.status}: {sol.detail}"
            return None
        t = sol.x
        F = self.lp.force(t)
        basis = basis_from_status(*sol.basis, c) if (self.use_bases and sol.basis is not None) else None
        self.scale = max(self.scale, float(np.max(np.abs(F))))
        return float(c @ F), F, t, basis

    def _find(self, F) -> int:
        n = len(self.points)
        if not n:
            return -1
        d = np.abs(self._P[:n] - F).max(axis=1)
        k = int(np.argmin(d))
        return k if d[k] <= 1e-9 * self.scale else -1

    def add(self, F, t, basis=None, Y=None) -> bool:
        """Adds a point (or attaches the basis to an existing equal point).  True if new.
        A basis' dual factors ``Y`` are computed later, in batches, when first needed."""
        k = self._find(F)
        bid = None
        if basis is not None:
            bid = self._push_basis(basis, Y)
        if k >= 0:
            if bid is not None and len(self.vbases[k]) < 4:
                self.vbases[k].append(bid)
            return False
        n = len(self.points)
        if n == len(self._P):
            self._P = np.vstack([self._P, np.empty_like(self._P)])
        self._P[n] = F
        self.points.append(np.asarray(F, float))
        self.tensions.append(np.asarray(t, float))
        self.vbases.append([] if bid is None else [bid])
        return True

    def seed(self, seeds, tol: float) -> None:
        """Re-evaluates previous bases with the current matrices; their primal points seed the hull.

        A seed is kept only if it is still primal feasible and, by its own dual bound, within
        ``tol`` of the true support along the direction that produced it: points that drifted
        inside would only add small faces (the hull would grow from cycle to cycle)."""
        feas, T, Y = self.ev.evaluate(seeds)
        ok = np.flatnonzero(feas)
        if len(ok):
            C = seeds.c[ok]
            F = T[ok] @ self.lp.A_F.T + self.lp.b_F
            D = self.ev.dual_table(Y[ok])
            gap = self.ev.upper_bounds(D, C) - np.einsum("ij,ij->i", C, F)
            near = gap <= SEED_GAP * tol
            ok, F, D = ok[near], F[near], D[near]
        if len(ok):
            self.scale = max(self.scale, float(np.max(np.abs(F))))
            _, first, inverse = np.unique(np.round(F / (1e-9 * self.scale)), axis=0,
                                          return_index=True, return_inverse=True)
            inverse = inverse.reshape(-1)
            base = len(self.points)
            order = np.argsort(first)  # keep the seeds' order
            slot = np.empty(len(first), dtype=np.int64)
            slot[order] = base + np.arange(len(first))
            need = base + len(first)
            while len(self._P) < need:
                self._P = np.vstack([self._P, np.empty_like(self._P)])
            pick = first[order]
            self._P[base:need] = F[pick]
            self.points.extend(F[pick])
            self.tensions.extend(T[ok[pick]])
            self.vbases.extend([] for _ in range(len(pick)))
            # attach at most two bases per vertex, in the seeds' order
            vert = slot[inverse]
            srt = np.argsort(vert, kind="stable")
            vs = vert[srt]
            rank = np.arange(len(vs)) - np.searchsorted(vs, vs)  # position within its vertex group
            keep = np.sort(srt[rank < 2])
            ids = self.nb + np.arange(len(keep))
            self._grow_bases(self.nb + len(keep))
            src = ok[keep]
            self._Bb[ids], self._Bu[ids], self._Bc[ids] = seeds.basic[src], seeds.upper[src], seeds.c[src]
            self.nb += len(keep)
            self.Y.extend(D[keep])
            vb = self.vbases
            for v, i in zip(vert[keep].tolist(), ids.tolist()):
                vb[v].append(i)
        # Bases no longer primal feasible are dropped, not re-solved: the faces over the gap they
        # leave get their LPs in the main loop (measured: fewer LPs than re-solving each one).
        self.n_dropped = int(len(seeds) - len(ok))


def _empty(status, lp_count, t0, tol, detail="", warm=False) -> WFSResult:
    return WFSResult(status=status, lp_count=lp_count, time_s=time.perf_counter() - t0, tol=tol,
                     detail=detail, warm=warm)


def ichm(lp, backend, tol: float = 1.0, max_lps: int = 20000, options=None,
         gh_constrained: bool | None = None, seeds: list | None = None) -> WFSResult:
    """ICHM, cold or (with ``seeds`` from :attr:`WFSResult.bases`) warm-started."""
    t0 = time.perf_counter()
    use_bases = bool(getattr(backend, "provides_basis", False))
    backend.load(lp, warm=bool(seeds) and use_bases)
    V = _Vertices(lp, backend, use_bases)
    gh = bool(lp.G.size) if gh_constrained is None else gh_constrained
    warm = bool(seeds) and use_bases
    if warm:
        V.seed(seeds, tol)
    pts = np.asarray(V.points)
    if not warm or len(pts) < 4 or np.linalg.matrix_rank(pts - pts.mean(axis=0), tol=1e-6 * V.scale) < 3:
        for c in initial_directions():
            r = V.query(c)
            if r is None:
                break
            V.add(r[1], r[2], r[3])
    if V.infeasible:
        return _empty(GH_INFEASIBLE if gh else R_INFEASIBLE, V.lp_count, t0, tol,
                      "no muscle tensions satisfy " + ("the GH constraints" if gh else "equilibrium and bounds"))
    if V.failure:
        return _empty(SOLVER_FAILURE, V.lp_count, t0, tol, V.failure)
    pts = np.asarray(V.points)
    if len(pts) < 4 or np.linalg.matrix_rank(pts - pts.mean(axis=0), tol=1e-6 * V.scale) < 3:
        res = _empty(DEGENERATE, V.lp_count, t0, tol, "feasible forces span fewer than 3 dimensions")
        res.vertices, res.tensions = pts, np.asarray(V.tensions)
        return res
    try:
        hull = ConvexHull(pts, incremental=True)
    except QhullError as exc:
        return _empty(DEGENERATE, V.lp_count, t0, tol, f"qhull: {exc}".splitlines()[0])

    final: dict[tuple, float] = {}  # face (sorted vertex ids) -> upper bound of its support
    by_normal: dict[tuple, tuple] = {}  # rounded normal -> LP result
    status = OK
    n_certified = 0
    stale, rebuilds = False, 0
    while True:
        keys = list(map(tuple, np.sort(hull.simplices, axis=1).tolist()))
        todo = [i for i, k in enumerate(keys) if k not in final]
        if not todo:
            break
        eqs = hull.equations[todo]
        normals, offsets = eqs[:, :3], -eqs[:, 3]
        if use_bases:
            ub = _face_bounds(V, hull.simplices[todo], normals)
            settled = ub - offsets <= tol
            if RING_BOUNDS and not settled.all():
                # second chance: the bases of the faces' neighbouring vertices (1-ring)
                rest = np.flatnonzero(~settled)
                ub[rest] = np.minimum(ub[rest], _ring_bounds(V, hull.simplices, np.asarray(todo)[rest],
                                                             normals[rest]))
                settled = ub - offsets <= tol
            for i, u in zip(np.asarray(todo)[settled], ub[settled]):
                final[keys[i]] = float(u)
            n_certified += int(settled.sum())
            todo = list(np.asarray(todo)[~settled])
            normals, offsets = normals[~settled], offsets[~settled]
        added = False
        for i, n, d in zip(todo, normals, offsets):
            nkey = tuple(np.round(n, 9))
            r = by_normal.get(nkey)
            if r is None:
                if V.lp_count >= max_lps:
                    status = ITERATION_CAP
                    break
                r = V.query(n)
                if r is None:
                    return _empty(SOLVER_FAILURE if V.failure else R_INFEASIBLE, V.lp_count, t0, tol,
                                  V.failure or "LP became infeasible", warm)
                by_normal[nkey] = r
                new = V.add(r[1], r[2], r[3])
            else:
                new = False
            s = r[0]
            if s - d <= tol:
                final[keys[i]] = s
            elif new:
                added = True
            else:
                stale = True  # a known point lies beyond this face: qhull dropped it
        if status == ITERATION_CAP:
            break
        if not added:
            if not stale or rebuilds >= 3:
                break
            # rebuild the hull from all points (incremental qhull can skip near-coplanar points)
            rebuilds += 1
            hull.close()
            hull = ConvexHull(np.asarray(V.points), incremental=True)
            final = {}
            stale = False
            continue
        hull.add_points(np.asarray(V.points[hull.points.shape[0]:]))
    hull.close()
    res = finish(lp, hull, final, V, status, t0, tol, options, warm=warm)
    res.detail = f"{n_certified} faces certified by basis bounds" if use_bases else ""
    return res


def _face_bounds(V: _Vertices, simplices: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Smallest basis bound of each face's support over the bases of its three vertices."""
    nv = len(V.vbases)
    width = max((len(b) for b in V.vbases), default=0)
    ub = np.full(len(simplices), np.inf)
    if width == 0:
        return ub
    table = np.full((nv, width), -1, dtype=np.int64)
    for v, ids in enumerate(V.vbases):
        table[v, : len(ids)] = ids
    cand = table[simplices].reshape(len(simplices), -1)  # (f, 3 * width)
    pf, slot = np.nonzero(cand >= 0)
    if len(pf) == 0:
        return ub
    ids = cand[pf, slot]
    vals = V.ev.upper_bounds(V.dual_factors(ids), normals[pf], ids)
    np.minimum.at(ub, pf, vals)
    return ub


def _ring_bounds(V: _Vertices, simplices: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Like :func:`_face_bounds` over the bases of every vertex sharing a face with the face's
    vertices."""
    own = simplices[faces]  # (R, 3)
    # vertex -> incident faces (CSR over the flattened triangles)
    flat = simplices.ravel()
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], np.arange(len(V.vbases) + 1))
    inc_of = order // 3
    pf, ids = [], []
    vb = V.vbases
    for f, face in enumerate(own.tolist()):
        near = set(simplices[np.concatenate([inc_of[starts[v]:starts[v + 1]] for v in face])].ravel().tolist())
        for v in near:
            for bid in vb[v]:
                pf.append(f)
                ids.append(bid)
    ub = np.full(len(faces), np.inf)
    if not pf:
        return ub
    pf, ids = np.asarray(pf), np.asarray(ids)
    vals = V.ev.upper_bounds(V.dual_factors(ids), normals[pf], ids)
    np.minimum.at(ub, pf, vals)
    return ub


def finish(lp, hull, final, V, status, t0, tol, options=None, warm=False) -> WFSResult:
    pts = np.asarray(V.points)
    tens = np.asarray(V.tensions)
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
    support = np.array([final.get(k, np.nan) for k in map(tuple, np.sort(hull.simplices, axis=1).tolist())])
    gaps = support - offsets
    if np.all(np.isfinite(gaps)):
        tol_reached = float(max(0.0, np.max(gaps)))
    else:
        tol_reached = float("inf")
        status = ITERATION_CAP
    Vx, T = pts[vid], tens[vid]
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
        res.bases = V.basis_set([b for v in vid for b in V.vbases[v]])
    return res
