"""Polytopes of the variants, read off into the paper's numbers; the grid run and its summaries."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ...conventions import PAPER_POSTURES_DEG
from ...core.constraints import ellipse_measure, jrf_gf_map
from ...core.geometry import rays_through_halfspaces
from ...core.result import WFSResult
from ...core.solve import compute_wfs
from ...lp import GeneralLP, make_backend
from ..analysis import STRICT, TABLE2_COLUMNS, share, table2_entry
from ..rays import sphere_grid
from .choices import (
    HAND_FRAME_BODY,
    MINMAX_READINGS,
    MODES,
    ORIGINS,
    POSTURES,
    READING_DIMS,
    SHARE_TESTS,
    VARIANT_DIMS,
    WITH_READINGS,
    Frame,
    Grid,
    JRFMagnitudeLimit,
    Reading,
    Variant,
    covering_cosine,
    fibonacci_directions,
    frame_R,
    hand_point_xyz,
    polygon_max_ratio,
)
from .scoring import N_NUMBERS, SCORE_KEYS, flatten, number_names, paper_tables, score_vectors, unflatten


# --------------------------------------------------------------------------------------------
# computing polytopes and readings
# --------------------------------------------------------------------------------------------
def volume_centroid(r) -> np.ndarray:
    """Centroid of the volume of the inner hull (tetrahedra from the vertex centroid)."""
    V, F = r.vertices, r.faces
    c0 = V.mean(axis=0)
    a, b, c = V[F[:, 0]] - c0, V[F[:, 1]] - c0, V[F[:, 2]] - c0
    vol = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
    return c0 + (vol[:, None] * (a + b + c) / 4.0).sum(axis=0) / vol.sum()


def _origin(con, origin: str) -> np.ndarray:
    if origin == "vertex_centroid":
        return con.centre()
    if origin == "volume_centroid":
        return volume_centroid(con)
    return np.zeros(3)


def read_pair(none, con, backend, U_sphere: np.ndarray, origins=ORIGINS) -> dict:
    """Table 2 rows of the pair (unconstrained ``none``, constrained ``con``) under every reading:
    ``{origin: {minmax: [min, max, front, ..., left]}}`` (N; NaN where a ray origin lies outside)."""
    nan_row = [float("nan")] * len(TABLE2_COLUMNS)
    if not (none.ok and con.ok):
        return {o: {m: list(nan_row) for m in MINMAX_READINGS} for o in origins}
    out = {}
    z = np.zeros(3)
    kv = int(np.argmin(np.linalg.norm(none.vertices, axis=1)))
    u_minv = none.vertices[kv] / max(float(np.linalg.norm(none.vertices[kv])), 1e-300)
    vmin = float(
        rays_through_halfspaces(none.normals, none.offsets, u_minv[None], z)[0]
        - rays_through_halfspaces(con.normals, con.offsets, u_minv[None], z)[0]
    )
    for o in origins:
        c = _origin(con, o)
        e = table2_entry(none, con, backend, origin=c, exact=False)
        named = [e["hull"][k] for k in TABLE2_COLUMNS[2:]]
        U2 = np.array([e["u_min"], e["u_max"]])
        d_o = rays_through_halfspaces(none.normals, none.offsets, U2, c) - rays_through_halfspaces(
            con.normals, con.offsets, U2, c
        )
        D = rays_through_halfspaces(none.normals, none.offsets, U_sphere, c) - rays_through_halfspaces(
            con.normals, con.offsets, U_sphere, c
        )
        sph = (float(np.nanmin(D)), float(np.nanmax(D))) if np.any(np.isfinite(D)) else (np.nan, np.nan)
        mm = {
            "dir": (e["hull"]["min"], e["hull"]["max"]),
            "dir_origin": (float(d_o[0]), float(d_o[1])),
            "vertex": (vmin, e["hull"]["max"]),
            "set": (e["min_set"], e["max_set"]),
            "sphere": sph,
        }
        out[o] = {m: [float(mm[m][0]), float(mm[m][1]), *map(float, named)] for m in MINMAX_READINGS}
    return out


def dislocating_share(jrf_gf: np.ndarray, ratio_cc: float, ratio_ap: float, threshold: float = STRICT) -> float:
    """% of rows (vertex JRFs, fossa frame) whose ellipse measure exceeds ``threshold``
    (a non-compressive JRF counts as outside)."""
    if len(jrf_gf) == 0:
        return float("nan")
    return float(share(ellipse_measure(jrf_gf, ratio_cc, ratio_ap) > threshold))


def _force_bounds_summary(states_const, states_hill) -> dict:
    out = {}
    for p in POSTURES:
        c, h = states_const[p], states_hill[p]
        out[p] = {
            "constant": {"t_min_sum_N": float(c.t_min.sum()), "t_max_sum_N": float(c.t_max.sum())},
            "hill": {
                "t_min_sum_N": float(h.t_min.sum()),
                "t_min_max_N": float(h.t_min.max()),
                "n_t_min_positive": int(np.sum(h.t_min > 0)),
                "t_max_sum_N": float(h.t_max.sum()),
                "n_t_max_zero": int(np.sum(h.t_max <= 0)),
                "t_max_vs_constant_pct": float(100.0 * h.t_max.sum() / c.t_max.sum()),
            },
        }
    return out


class VariantRunner:
    """Polytopes and readings of variants on one model, each computed once."""

    def __init__(self, key: str, spec: str, tol: float = 1.0, sphere_deg: float = 4.0, tick=None):
        from ...models import load_model

        self.key, self.spec, self.tol = key, spec, tol
        self.backend_kind = "myoarm" if spec == "myoarm" else "opensim"
        self._load_model = load_model
        self._models: dict = {}
        self._states: dict = {}
        self._hill_bounds: dict = {}
        self._poly: dict = {}
        self._max_fn: dict = {}  # disloc key -> largest F_n over the set (N)
        self._reads: dict = {}
        self.backend = make_backend("highs")
        _, _, U = sphere_grid(sphere_deg)
        self.U_sphere = U.reshape(-1, 3)
        self.sphere_deg = sphere_deg
        self.timings = {"states_s": 0.0, "wfs_s": 0.0, "readings_s": 0.0}
        self.counts = {"states": 0, "polytopes": 0, "printed_checks": 0, "printed_binding": 0}
        self.failures: dict = {}
        self.tick = tick or (lambda *a, **k: None)

    # -- states ----------------------------------------------------------------------------
    def _model(self, hand: str, shift: float, forces: str):
        k = (hand, shift, forces)
        if k not in self._models:
            hp = (HAND_FRAME_BODY[self.backend_kind], hand_point_xyz(hand, shift))
            self._models[k] = self._load_model(self.spec, forces=forces, hand_point=hp)
        return self._models[k]

    def _raw_state(self, hand: str, shift: float, forces: str, posture: str):
        k = (hand, shift, forces, posture)
        if k not in self._states:
            t0 = time.perf_counter()
            m = self._model(hand, shift, forces)
            self._states[k] = m.state(m.check_q(np.radians(PAPER_POSTURES_DEG[posture])))
            self.timings["states_s"] += time.perf_counter() - t0
            self.counts["states"] += 1
        return self._states[k]

    def hill_bounds(self, posture: str):
        """(t_min, t_max) of the hill force model at ``posture`` (independent of the hand point)."""
        if posture not in self._hill_bounds:
            s = self._raw_state("mcp3", 0.0, "hill", posture)
            self._hill_bounds[posture] = (s.t_min.copy(), s.t_max.copy())
        return self._hill_bounds[posture]

    def state(self, v: Variant, posture: str, frame: Frame | None = None):
        """The model state of variant ``v`` (its frame unless ``frame`` is given)."""
        s = self._raw_state(v.hand, float(v.hand_shift_mm), "constant", posture)
        kw = {}
        if v.forces != "constant":
            t_min, t_max = self.hill_bounds(posture)
            kw = {"t_min": np.zeros_like(t_min) if v.forces == "hill_tmin0" else t_min, "t_max": t_max}
        fr = v.frame if frame is None else frame
        if fr != Frame():
            kw["R_0_GF"] = frame_R(fr, s.R_0_GF)
        return dataclasses.replace(s, **kw) if kw else s

    def force_bounds_summary(self) -> dict:
        const = {p: self._raw_state("mcp3", 0.0, "constant", p) for p in POSTURES}
        hill = {p: self._raw_state("mcp3", 0.0, "hill", p) for p in POSTURES}
        return _force_bounds_summary(const, hill)

    # -- polytopes -------------------------------------------------------------------------
    def _wfs(self, key, state, options, max_fn: bool = False):
        """The polytope, kept without its tensions, bases and LP data (thousands are cached).
        ``max_fn``: also store the largest F_n over its feasible set (one LP; the 'printed' check)."""
        t0 = time.perf_counter()
        r = compute_wfs(state, options, backend=self.backend)
        self.timings["wfs_s"] += time.perf_counter() - t0
        self.counts["polytopes"] += 1
        if not r.ok:
            self.failures[str(key)] = f"{r.status}: {r.detail}"
        light = WFSResult(
            status=r.status,
            vertices=r.vertices,
            faces=r.faces,
            normals=r.normals,
            offsets=r.offsets,
            support=r.support,
            jrf_world=r.jrf_world,
            jrf_gf=r.jrf_gf,
            tol=r.tol,
            tol_reached=r.tol_reached,
            detail=r.detail,
        )
        if max_fn:
            self._max_fn[key] = self._largest_fn(r.lp) if r.ok else float("inf")
        self.tick()
        return light

    def polytope(self, v: Variant, mode: str, posture: str):
        if mode == "none":
            key = (posture, "none", v.state_key())
            if key not in self._poly:
                st = self.state(v, posture, frame=Frame())
                self._poly[key] = self._wfs(key, st, v.options("none", self.tol))
            return self._poly[key]
        if mode == "disloc":
            key = (posture, "disloc", v.disloc_key())
            if key not in self._poly:
                self._poly[key] = self._wfs(key, self.state(v, posture), v.options("disloc", self.tol), max_fn=True)
            return self._poly[key]
        key = (posture, "disloc+comp", v.comp_key())
        if key not in self._poly:
            if v.compression == "printed":
                dis = self.polytope(v, "disloc", posture)
                self.counts["printed_checks"] += 1
                if dis.ok and self._max_fn[(posture, "disloc", v.disloc_key())] <= v.f_max - 1e-6:
                    self._poly[key] = dis  # the printed inequality holds on the whole disloc set
                    return dis
                self.counts["printed_binding"] += 1
            self._poly[key] = self._wfs(key, self.state(v, posture), v.options("disloc+comp", self.tol))
        return self._poly[key]

    def _largest_fn(self, lp) -> float:
        """Largest F_n (N, fossa frame) over the feasible set of ``lp`` (one LP); inf when the LP
        fails (then the printed limit is treated as binding)."""
        P, p0 = jrf_gf_map(lp)
        sol = self.backend.solve(GeneralLP(P[0], lp.A_eq, lp.b_eq, lp.G, lp.h, lp.lb, lp.ub))
        return float(sol.value + p0[0]) if sol.ok else float("inf")

    def readings(self, v: Variant, mode: str, posture: str, origins=ORIGINS) -> dict:
        none = self.polytope(v, "none", posture)
        con = self.polytope(v, mode, posture)
        key = (id(none), id(con), tuple(origins))
        if key not in self._reads:
            t0 = time.perf_counter()
            self._reads[key] = read_pair(none, con, self.backend, self.U_sphere, origins)
            self.timings["readings_s"] += time.perf_counter() - t0
        return self._reads[key]

    # -- one variant's numbers -----------------------------------------------------------------
    def flat(self, v: Variant, readings: list[Reading]) -> np.ndarray:
        """(len(readings), N_NUMBERS): every paper number of variant ``v`` under each reading
        (layout: :func:`number_names`)."""
        origins = tuple(dict.fromkeys(r.origin for r in readings))
        rows = {(p, m): self.readings(v, m, p, origins) for p in POSTURES for m in MODES}
        meas = {}
        for p in POSTURES:
            none = self.polytope(v, "none", p)
            R = self.state(v, p).R_0_GF
            meas[("none", p)] = (
                ellipse_measure(np.asarray(none.jrf_world) @ R, v.ratio_cc, v.ratio_ap) if none.ok else None
            )
            for w in WITH_READINGS:
                con = self.polytope(v, w, p)
                meas[(w, p)] = ellipse_measure(np.asarray(con.jrf_gf), v.ratio_cc, v.ratio_ap) if con.ok else None

        def pct(e, test):
            return float("nan") if e is None or len(e) == 0 else float(share(e > SHARE_TESTS[test]))

        imax = TABLE2_COLUMNS.index("max")
        out = np.empty((len(readings), N_NUMBERS))
        for i, rd in enumerate(readings):
            t2 = [rows[(p, m)][rd.origin][rd.minmax] for p in POSTURES for m in MODES]
            sh = [pct(meas[("none", p)], rd.share_test) for p in POSTURES]
            sh += [pct(meas[(rd.with_, p)], rd.share_test) for p in POSTURES]
            mx = [rows[(p, "disloc+comp")][rd.origin][rd.minmax][imax] for p in POSTURES]
            out[i] = np.concatenate([np.ravel(t2), sh, mx])
        return out

    def tables(self, v: Variant, readings: list[Reading]) -> dict:
        """``{reading: tables}`` of variant ``v`` (nested dicts, :func:`unflatten`)."""
        return {rd: unflatten(x) for rd, x in zip(readings, self.flat(v, readings))}


# --------------------------------------------------------------------------------------------
# the grid run
# --------------------------------------------------------------------------------------------
@dataclass
class GridResult:
    """Every variant x reading of one model: ``X`` (n_variants, n_readings, N_NUMBERS) and the
    scores (each (n_variants, n_readings))."""

    key: str
    spec: str
    variants: list
    readings: list
    X: np.ndarray
    scores: dict
    timings: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    failures: dict = field(default_factory=dict)
    force_bounds: dict = field(default_factory=dict)
    magnitude: dict = field(default_factory=dict)

    def order(self) -> np.ndarray:
        """Flat row indices (variant * n_readings + reading) by combined score (NaN last), ties by T2 RMS."""
        c = self.scores["combined"].ravel()
        t = self.scores["t2_rms_N"].ravel()
        bad = ~np.isfinite(c)
        return np.lexsort((np.where(np.isfinite(t), t, np.inf), np.where(bad, 0.0, c), bad))

    def row(self, i: int, rank: int | None = None, with_tables: bool = True) -> dict:
        vi, ri = divmod(int(i), len(self.readings))
        v, rd = self.variants[vi], self.readings[ri]
        d = {
            "rank": rank,
            "labels": {**v.labels(), **rd.labels()},
            "scores": {k: float(self.scores[k][vi, ri]) for k in SCORE_KEYS},
            "variant": v,
            "reading": rd,
        }
        if with_tables:
            d["tables"] = unflatten(self.X[vi, ri])
        return d

    def variant_order(self) -> tuple[np.ndarray, np.ndarray]:
        """Variants ranked by their best reading: (variant indices best first, flat row index of
        each variant's best reading, in the same order)."""
        order = self.order()
        seen: dict[int, int] = {}
        for i in order:
            vi = int(i) // len(self.readings)
            if vi not in seen:
                seen[vi] = int(i)
        vis = np.array(list(seen), int)
        return vis, np.array([seen[v] for v in vis], int)

    def index_of(self, v: Variant, rd: Reading) -> int | None:
        try:
            return self.variants.index(v) * len(self.readings) + self.readings.index(rd)
        except ValueError:
            return None

    def labels(self, dim: str) -> np.ndarray:
        """(n_variants, n_readings) array of the option labels of ``dim``."""
        if dim in VARIANT_DIMS:
            lab = np.array([v.labels()[dim] for v in self.variants], dtype=object)
            return np.repeat(lab[:, None], len(self.readings), axis=1)
        lab = np.array([r.labels()[dim] for r in self.readings], dtype=object)
        return np.repeat(lab[None, :], len(self.variants), axis=0)


def magnitude_limit_summary(directions: int = 400) -> dict:
    D = fibonacci_directions(directions)
    cd = covering_cosine(D)
    kept = {}
    for kind, sides in (("inscribed", 16), ("circumscribed", 16), ("circumscribed", 32)):
        a = np.arctan(polygon_max_ratio(0.5, 0.3, sides, kind))
        kept[f"{kind[:4]}-{sides}"] = int(len(JRFMagnitudeLimit(1500.0, directions, float(a)).geometry()[0]))
    return {
        "directions": directions,
        "covering_radius_deg": float(np.degrees(np.arccos(cd))),
        "inner_radius_fraction": cd,
        "rows_kept": kept,
    }


def run_grid(
    key: str, spec: str, grid: Grid, paper: dict, tol: float = 1.0, sphere_deg: float = 4.0, tick=None
) -> tuple[GridResult, VariantRunner]:
    t0, c0 = time.perf_counter(), time.process_time()
    runner = VariantRunner(key, spec, tol=tol, sphere_deg=sphere_deg, tick=tick)
    variants, readings = grid.variants(), grid.readings()
    X = np.stack([runner.flat(v, readings) for v in variants])
    scores = score_vectors(X, flatten(paper_tables(paper)))
    res = GridResult(key, spec, variants, readings, X, scores)
    res.force_bounds = runner.force_bounds_summary()
    res.timings = {**runner.timings, "grid_total_s": time.perf_counter() - t0, "grid_cpu_s": time.process_time() - c0}
    res.counts = {
        **runner.counts,
        "variants": len(variants),
        "readings": len(readings),
        "rows": X.shape[0] * X.shape[1],
    }
    res.failures = dict(runner.failures)
    res.magnitude = magnitude_limit_summary()
    return res, runner


def marginals(res: GridResult) -> dict:
    """Per choice dimension and option: best and median combined score, best rank, rows."""
    order = res.order()
    rank = np.empty(order.size, int)
    rank[order] = np.arange(1, order.size + 1)
    rank = rank.reshape(res.scores["combined"].shape)
    C, T = res.scores["combined"], res.scores["t2_rms_N"]
    out = {}
    for dim in VARIANT_DIMS + READING_DIMS:
        lab = res.labels(dim)
        opts = list(dict.fromkeys(lab.ravel().tolist()))
        if len(opts) < 2:
            continue
        d = {}
        for o in opts:
            m = lab == o
            c = C[m]
            fin = np.isfinite(c)
            d[o] = {
                "rows": int(m.sum()),
                "finite": int(fin.sum()),
                "best_combined": float(np.min(c[fin])) if fin.any() else None,
                "median_combined": float(np.median(c[fin])) if fin.any() else None,
                "best_rank": int(rank[m].min()),
                "best_t2_rms_N": float(np.nanmin(T[m])) if np.any(np.isfinite(T[m])) else None,
            }
        out[dim] = d
    return out


def number_summary(res: GridResult, paper: dict, top_variants: int = 20) -> dict:
    """Per paper number: the best row's value, and the range and the closest value over the
    'plausible' rows = the best ``top_variants`` distinct variants, each under its best reading
    (those that fit the paper's numbers as a whole nearly as well as the best); also the closest
    value over every row."""
    ref = flatten(paper_tables(paper))
    _, best_rows = res.variant_order()
    best_rows = best_rows[np.isfinite(res.scores["combined"].ravel()[best_rows])]
    if best_rows.size == 0:
        return {"top_variants": top_variants, "numbers": []}
    X = res.X.reshape(-1, N_NUMBERS)
    T = X[best_rows[:top_variants]]
    fin = np.isfinite(res.scores["combined"].ravel())
    A = X[fin]
    out = []
    for j, name in enumerate(number_names()):
        et, ea = np.abs(T[:, j] - ref[j]), np.abs(A[:, j] - ref[j])
        out.append(
            {
                "number": name,
                "paper": float(ref[j]),
                "best_row": float(T[0, j]),
                "top_range": [float(np.nanmin(T[:, j])), float(np.nanmax(T[:, j]))],
                "top_closest": float(T[int(np.nanargmin(et)), j]),
                "top_closest_abs_error": float(np.nanmin(et)),
                "all_closest_abs_error": float(np.nanmin(ea)),
            }
        )
    return {"top_variants": int(min(top_variants, best_rows.size)), "numbers": out}
