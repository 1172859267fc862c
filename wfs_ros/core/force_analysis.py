"""How close a measured hand force is to the capacity and to GH dislocation.

For a hand force ``F`` (N, model world frame: the force the hand applies, as the WFS's ``F(t)``),
either at a posture's LP data with the exact capacity ``c`` along ``F``'s direction
(:meth:`ForceAnalyzer.analyse_at`, what the node does every cycle):

* ``utilization = |F| / c`` (1 = on the feasible set's boundary) and ``force_margin = c - |F|``
  (N, negative = beyond what the arm produces along that direction), both exact; ``F`` with
  ``|F| > c`` is outside the feasible set;

or against a cycle's polytope (:meth:`ForceAnalyzer.analyse`):

* ``utilization = |F| / c(F/|F|)`` with ``c(u)`` the capacity along ``u`` read from the inner
  polytope (an upper bound of the exact ratio, since the inner polytope lies inside the exact set);
* ``force_margin = min_i (offset_i - n_i . F)`` over the inner polytope's faces (N, negative =
  outside it);

and in both cases
* the minimum-effort muscle tensions producing ``F`` under the LP's constraints (the node's
  constraint mode): ``min sum_i (t_i / t_max,i)^2`` s.t. ``F(t) = F`` (i.e. ``J^T F = -L^T t``,
  with the gravity bias when it is on), ``t_min <= t <= t_max`` and the GH rows ``G t <= h``;
  solved in activations ``a = t / t_max``, warm-started between calls (the previous cycle's
  active set when its KKT conditions hold, else OSQP from its previous iterate:
  :class:`~wfs_ros.lp.qp.OsqpLeastNorm`), with HiGHS' QP as the fallback when OSQP fails or its
  solution misses a constraint.  From them: the GH joint
  reaction force in the glenoid-fossa frame, its ellipse measure (1 = on the non-dislocation
  ellipse of the options' ratios), the compression magnitude ``-F_n`` (N) and the largest
  activation.

Against a polytope, ``F`` beyond the outer bound ``{n_i . F <= support_i}`` (which contains the
exact set) is infeasible without a QP; between the inner and the outer bound the QP decides.  An infeasible or
unsolved QP gives NaN tension quantities and says why; utilization and margin are still given.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from ..lp.qp import HighsLeastNorm, OsqpLeastNorm, QPSolution
from .constraints import ellipse_measure
from .problem import LPData, WFSOptions
from .result import WFSResult


class ForceStatus(StrEnum):
    """Outcome of one force analysis; the value starts the answer's ``force_status_text``."""

    OK = "ok"
    OUTSIDE = "outside"  # no muscle tensions produce the force under the constraints
    NO_CAPACITY = "no_capacity"  # the cycle has no polytope
    BAD_FORCE = "bad_force"  # NaN / inf force
    SOLVER_FAILURE = "solver_failure"  # the minimum-effort QP could not be solved


#: N: a GH reaction smaller than this has no meaningful shear/compression ratio (measure 0)
NO_GH_LOAD_N = 1e-6


def _nan3() -> np.ndarray:
    return np.full(3, np.nan)


@dataclass
class ForceAnalysis:
    """The analysis of one hand force.  Tension quantities are NaN unless ``status`` is ``ForceStatus.OK``."""

    status: ForceStatus
    text: str
    applied_force: np.ndarray = field(default_factory=_nan3)  # (3,) N, model world frame
    utilization: float = math.nan
    force_margin: float = math.nan  # N
    tensions: np.ndarray | None = None  # (m,) N
    gh_jrf_gf: np.ndarray = field(default_factory=_nan3)  # (3,) N, glenoid-fossa frame
    gh_ellipse_measure: float = math.nan
    gh_compression: float = math.nan  # N, -F_n (positive when the head presses into the fossa)
    max_activation: float = math.nan
    solver: str = ""  # what gave the tensions: "active set" (the previous one, verified), "osqp", "highs"
    residual: float = math.nan  # N, |F(t) - F|
    time_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status == ForceStatus.OK


def not_analysed(status: ForceStatus, text: str, force=None) -> ForceAnalysis:
    """An analysis without numbers (``force``, if finite, is still reported as applied)."""
    f = _nan3() if force is None else np.asarray(force, dtype=float).reshape(3)
    return ForceAnalysis(status, text, applied_force=f if np.all(np.isfinite(f)) else _nan3())


def utilization(nF: np.ndarray, offsets: np.ndarray) -> float:
    """``|F| / c(F/|F|)`` from ``n_i . F`` and the offsets: the ray from zero along ``F`` leaves
    the polytope at ``min_{n_i . F > 0} offset_i / (n_i . F)`` times ``F`` (as
    :func:`~.geometry.rays_through_halfspaces`); NaN when zero force is outside the polytope."""
    if len(offsets) == 0 or float(np.min(offsets)) < -1e-6 * max(1.0, float(np.max(np.abs(offsets)))):
        return math.nan
    pos = nF > 0.0
    if not np.any(pos):
        return 0.0
    d = np.maximum(offsets[pos], 0.0)
    with np.errstate(divide="ignore"):
        return float(np.max(nF[pos] / d))


class ForceAnalyzer:
    """Analyses hand forces against a cycle's result; keeps the QP warm start.  Not thread-safe:
    one per thread that computes cycles."""

    def __init__(self, force_tol: float = 1e-3, row_tol: float = 1e-6):
        self.force_tol = float(force_tol)  # N (plus 1e-6 of |F|): F(t) must match F this closely
        self.row_tol = float(row_tol)  # relative to the largest t_max: bounds and GH rows
        self.osqp = OsqpLeastNorm()
        self.highs = HighsLeastNorm()

    def reset(self) -> None:
        self.osqp.reset()

    def analyse(self, result: WFSResult, force) -> ForceAnalysis:
        t0 = time.perf_counter()
        out = self._analyse(result, force)
        out.time_s = time.perf_counter() - t0
        return out

    def analyse_at(self, lp: LPData, force, capacity: float, options: WFSOptions | None = None) -> ForceAnalysis:
        """The analysis of ``force`` at the posture of ``lp``, with ``capacity`` the exact capacity
        (N) along its direction (NaN: none; the tension quantities are still computed)."""
        t0 = time.perf_counter()
        F = np.asarray(force, dtype=float).reshape(-1)
        if F.shape != (3,) or not np.all(np.isfinite(F)):
            out = not_analysed(ForceStatus.BAD_FORCE, f"hand force must be 3 finite numbers, got {F.tolist()}")
        else:
            out = ForceAnalysis(ForceStatus.OK, "", applied_force=F.copy())
            size = float(np.linalg.norm(F))
            if math.isfinite(capacity):
                out.utilization = size / capacity if capacity > 0 else (0.0 if size == 0 else math.inf)
                out.force_margin = float(capacity - size)
            if math.isfinite(capacity) and size > capacity + self.force_tol + 1e-6 * size:
                out.status = ForceStatus.OUTSIDE
                out.text = (
                    f"the force is outside the feasible set: {size - capacity:.3g} N beyond the capacity "
                    "along its direction; no muscle tensions produce it"
                )
            else:
                out = self._tensions(lp, options, F, out)
        out.time_s = time.perf_counter() - t0
        return out

    def _analyse(self, result: WFSResult, force) -> ForceAnalysis:
        F = np.asarray(force, dtype=float).reshape(-1)
        if F.shape != (3,) or not np.all(np.isfinite(F)):
            return not_analysed(ForceStatus.BAD_FORCE, f"hand force must be 3 finite numbers, got {F.tolist()}")
        if not result.ok or result.lp is None:
            return not_analysed(ForceStatus.NO_CAPACITY, f"no capacity in this cycle ({result.status})", F)
        out = ForceAnalysis(ForceStatus.OK, "", applied_force=F.copy())
        N, d = np.asarray(result.normals, float), np.asarray(result.offsets, float)
        nF = N @ F
        out.force_margin = float(np.min(d - nF))
        out.utilization = utilization(nF, d)
        sup = np.asarray(result.support, float)
        if sup.shape == d.shape:
            beyond = np.where(np.isfinite(sup), nF - sup, -np.inf)
            i = int(np.argmax(beyond)) if len(beyond) else -1
            if i >= 0 and beyond[i] > self.force_tol:
                out.status = ForceStatus.OUTSIDE
                out.text = (
                    f"the force is outside the feasible set: {beyond[i]:.3g} N beyond its outer bound "
                    f"(face {i}); no muscle tensions produce it"
                )
                return out
        return self._tensions(result.lp, result.options, F, out)

    def _tensions(self, lp: LPData, opts: WFSOptions | None, F: np.ndarray, out: ForceAnalysis) -> ForceAnalysis:
        s = np.maximum(np.asarray(lp.ub, float), 1e-9)  # a = t / s
        A = np.vstack([lp.A_eq, lp.A_F, lp.G]) * s[None, :]
        rhs_eq = np.concatenate([lp.b_eq, F - lp.b_F])
        lo = np.concatenate([rhs_eq, np.full(len(lp.h), -np.inf)])
        hi = np.concatenate([rhs_eq, lp.h])
        lb, ub = np.asarray(lp.lb, float) / s, np.asarray(lp.ub, float) / s
        notes = []
        sol = self.osqp.solve(A, lo, hi, lb, ub)
        t, why = self._accept(sol, lp, F, s)
        solver = sol.method or "osqp"
        if t is None:
            notes.append(f"osqp: {why}")
            sol = self.highs.solve(A, lo, hi, lb, ub)
            t, why = self._accept(sol, lp, F, s)
            solver = "highs"
            self.osqp.reset()
            if t is None:
                notes.append(f"highs: {why}")
        out.solver = solver
        if t is None:
            infeasible = "infeasible" in why
            out.status = ForceStatus.OUTSIDE if infeasible else ForceStatus.SOLVER_FAILURE
            head = (
                "no muscle tensions produce the force under the constraints"
                if infeasible
                else "the minimum-effort tensions could not be computed"
            )
            out.text = f"{head} ({'; '.join(notes)})"
            return out
        out.tensions = t
        out.residual = float(np.linalg.norm(lp.force(t) - F))
        jrf = lp.jrf_gf(t)
        out.gh_jrf_gf = jrf
        out.gh_compression = float(-jrf[0])
        if float(np.linalg.norm(jrf)) < NO_GH_LOAD_N:
            out.gh_ellipse_measure = 0.0
            out.text = "no GH load (ellipse measure 0)"
        elif opts is not None:
            out.gh_ellipse_measure = float(ellipse_measure(jrf, opts.ratio_cc, opts.ratio_ap)[0])
        else:
            out.gh_ellipse_measure = float(ellipse_measure(jrf)[0])
        act = t / s
        out.max_activation = float(np.max(act)) if len(act) else math.nan
        if solver == "highs":
            out.text = "; ".join(x for x in (out.text, f"tensions by HiGHS ({notes[0]})") if x)
        return out

    def _accept(self, sol: QPSolution, lp, F: np.ndarray, s: np.ndarray) -> tuple[np.ndarray | None, str]:
        """Tensions of a solved QP, clipped to their bounds, if they meet every constraint."""
        if not sol.ok or sol.x is None:
            return None, f"{sol.status} ({sol.detail})"
        t = np.clip(sol.x * s, lp.lb, lp.ub)
        scale = float(np.max(s))
        res_f = float(np.max(np.abs(lp.force(t) - F)))
        if res_f > self.force_tol + 1e-6 * float(np.linalg.norm(F)):
            return None, f"force residual {res_f:.3g} N"
        if lp.A_eq.size:
            res_eq = float(np.max(np.abs(lp.A_eq @ t - lp.b_eq)))
            if res_eq > self.row_tol * scale:
                return None, f"equilibrium residual {res_eq:.3g} N m"
        if lp.G.size:
            over = float(np.max(lp.G @ t - lp.h))
            if over > self.row_tol * scale:
                return None, f"GH constraint violated by {over:.3g} N"
        return t, ""
