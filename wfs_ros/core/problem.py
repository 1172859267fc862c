"""The LP data of the GH-constrained WFS at one posture (paper eq. lin_prog_non_disloc_constr).

With ``J^{T+}`` the pseudo-inverse of ``J^T`` and ``V_2`` an orthonormal basis of ker J:

* hand force          ``F(t)      = A_F t + b_F``,  ``A_F = -J^{T+} L^T``,  ``b_F = -J^{T+} tau_b``
* equilibrium         ``V_2^T (L^T t + tau_b) = 0``  (so ``J^T F = -L^T t - tau_b`` exactly)
* GH reaction (world) ``F_H/S(t)  = M t + m0``,      ``M = C_JRF - A_F``, ``m0 = w - b_F``

``tau_b`` (gravity torque, ``ArmState.tau_bias``) and ``w`` (weight of the humerus-and-distal
chain, ``ArmState.weight_distal``, which also loads the GH joint: the chain's statics give
``F_H/S = sum F_M/H + F_EXT + w``) are zero unless ``gravity=True``: the paper neglects segment
weights.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .. import conventions as cv
from ..conventions import CONSTRAINT_MODES, POLYGON_KINDS
from .constraints import CompressionLimit, GHCone, LinearLimit


@dataclass(frozen=True)
class WFSOptions:
    constraints: str = cv.CONSTRAINTS
    ratio_cc: float = cv.RATIO_CC
    ratio_ap: float = cv.RATIO_AP
    sides: int = cv.SIDES
    polygon: str = cv.POLYGON
    f_max: float = cv.F_MAX  # N
    gravity: bool = False
    tol: float = cv.TOL  # N
    # the polytope's tolerance is max(tol, tol_relative x the largest named capacity of the cycle)
    tol_relative: float = 0.0
    max_lps: int = 20000
    lp: str = "highs"
    # s per cycle of CapacityEngine.compute (0: none): once spent, the ICHM answers with the
    # inner polytope found so far (ITERATION_CAP, honest tol_reached) and refines it next cycle
    time_budget: float = 0.0

    def __post_init__(self):
        if self.constraints not in CONSTRAINT_MODES:
            raise ValueError(f"constraints must be one of {CONSTRAINT_MODES}, got {self.constraints!r}")
        if self.polygon not in POLYGON_KINDS:
            raise ValueError(f"polygon must be one of {POLYGON_KINDS}, got {self.polygon!r}")
        if not (self.ratio_cc > 0 and self.ratio_ap > 0):
            raise ValueError("ellipse ratios must be positive")
        if int(self.sides) != self.sides or self.sides < 3:
            raise ValueError("sides must be an integer >= 3")
        if not self.f_max > 0:
            raise ValueError("f_max must be positive (N)")
        if not self.tol > 0:
            raise ValueError("tol must be positive (N)")
        if not (0.0 <= self.tol_relative < 1.0):
            raise ValueError("tol_relative must be in [0, 1) (a fraction of the largest named capacity)")
        if self.max_lps < 10:
            raise ValueError("max_lps must be at least 10")
        if not (self.time_budget >= 0.0 and np.isfinite(self.time_budget)):
            raise ValueError("time_budget must be a finite number of seconds >= 0 (0: no budget)")

    def limits(self) -> list[LinearLimit]:
        """The GH limits (``inequalities(maps) -> (G, h)`` objects) of these options.  ``build_lp``
        takes its inequality rows from this method only: a subclass may override it."""
        out: list[LinearLimit] = []
        if self.constraints in ("disloc", "disloc+comp"):
            out.append(GHCone(self.ratio_cc, self.ratio_ap, int(self.sides), self.polygon))
        if self.constraints == "disloc+comp":
            out.append(CompressionLimit(self.f_max))
        return out

    def with_(self, **kw) -> WFSOptions:
        return replace(self, **kw)


def null_space_basis(J: np.ndarray, rtol: float = 1e-10, previous: np.ndarray | None = None):
    """Orthonormal basis V_2 of ker J and the pseudo-inverse J^{T+}.

    With ``previous`` (an earlier basis of the same dimension), the new basis is rotated to be
    as close as possible to it (orthogonal Procrustes), so that LP rows change smoothly along
    a motion and stored LP bases stay meaningful.
    """
    U, s, Vt = np.linalg.svd(J)
    r = int(np.sum(s > rtol * max(s[0], 1e-300)))
    V2 = Vt[r:].T
    JTpinv = U[:, :r] @ np.diag(1.0 / s[:r]) @ Vt[:r]  # (J^T)^+ = (J^+)^T, shape (3, n)
    if previous is not None and previous.shape == V2.shape and V2.shape[1] > 0:
        W, _, Zt = np.linalg.svd(V2.T @ previous)
        V2 = V2 @ (W @ Zt)
    return V2, JTpinv, r


@dataclass
class LPData:
    """Everything an LP backend needs, plus the maps used to evaluate a solution."""

    A_F: np.ndarray  # (3, m)
    b_F: np.ndarray  # (3,)
    A_eq: np.ndarray  # (k, m)
    b_eq: np.ndarray  # (k,)
    G: np.ndarray  # (p, m)
    h: np.ndarray  # (p,)
    lb: np.ndarray  # (m,)
    ub: np.ndarray  # (m,)
    jrf_M: np.ndarray  # (3, m)
    jrf_m0: np.ndarray  # (3,)
    R_0_GF: np.ndarray  # (3, 3)
    V2: np.ndarray  # (n, n - r)
    rank: int
    limit_names: list = field(default_factory=list)

    @property
    def m(self) -> int:
        return self.A_F.shape[1]

    def force(self, t: np.ndarray) -> np.ndarray:
        return (self.A_F @ np.asarray(t).T).T + self.b_F

    def jrf_world(self, t: np.ndarray) -> np.ndarray:
        return (self.jrf_M @ np.asarray(t).T).T + self.jrf_m0

    def jrf_gf(self, t: np.ndarray) -> np.ndarray:
        return self.jrf_world(t) @ self.R_0_GF

    def violation(self, t: np.ndarray) -> dict:
        """Largest violation of each constraint group at tensions ``t`` (N or N m)."""
        t = np.asarray(t, dtype=float)
        out = {
            "bounds": float(max(np.max(self.lb - t), np.max(t - self.ub), 0.0)),
            "equality": float(np.max(np.abs(self.A_eq @ t - self.b_eq))) if self.A_eq.size else 0.0,
            "inequality": float(max(np.max(self.G @ t - self.h), 0.0)) if self.G.size else 0.0,
        }
        return out


def build_lp(state, options: WFSOptions, previous_V2: np.ndarray | None = None, bounds=None) -> LPData:
    """LP data of ``state`` (an :class:`~wfs_ros.models.base.ArmState`) under ``options``, with
    the tension bounds ``bounds = (t_min, t_max)`` (N) instead of the state's when given."""
    J, L = np.asarray(state.J, float), np.asarray(state.L, float)
    n = J.shape[1]
    m = L.shape[0]
    V2, JTpinv, r = null_space_basis(J, previous=previous_V2)
    tau_b = np.asarray(state.tau_bias, float) if options.gravity else np.zeros(n)
    w = np.asarray(state.weight_distal, float) if options.gravity else np.zeros(3)
    A_F = -JTpinv @ L.T
    b_F = -JTpinv @ tau_b
    A_eq = V2.T @ L.T
    b_eq = -V2.T @ tau_b
    jrf_M = np.asarray(state.C_JRF, float) - A_F
    jrf_m0 = w - b_F
    lp = LPData(
        A_F=A_F,
        b_F=b_F,
        A_eq=A_eq,
        b_eq=b_eq,
        G=np.zeros((0, m)),
        h=np.zeros(0),
        lb=np.asarray(state.t_min if bounds is None else bounds[0], float).copy(),
        ub=np.asarray(state.t_max if bounds is None else bounds[1], float).copy(),
        jrf_M=jrf_M,
        jrf_m0=jrf_m0,
        R_0_GF=np.asarray(state.R_0_GF, float),
        V2=V2,
        rank=r,
    )
    Gs, hs = [], []
    for limit in options.limits():
        G, h = limit.inequalities(lp)
        Gs.append(G)
        hs.append(h)
        lp.limit_names += [limit.name] * len(h)
    if Gs:
        lp.G, lp.h = np.vstack(Gs), np.concatenate(hs)
    return lp
