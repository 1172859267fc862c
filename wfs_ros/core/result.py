"""The WFS result: one object used by the node, the CLI and the study."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..conventions import NAMED_DIRECTIONS, Status
from .geometry import ray_through_halfspaces, rays_through_halfspaces

if TYPE_CHECKING:
    from ..lp.base import LPBackend
    from .basis import BasisSet
    from .problem import LPData, WFSOptions


def _rows(k: int = 3) -> Any:
    return field(default_factory=lambda: np.zeros((0, k)))


def _values() -> Any:
    return field(default_factory=lambda: np.zeros(0))


@dataclass
class WFSResult:
    """A polytope of hand forces (N, model world frame) with the data that certifies it.

    The inner hull (``vertices``, ``faces``; planes ``normals . F <= offsets``) lies inside the
    true set; ``{F : normals . F <= support}`` contains it, and ``support - offsets <= tol`` per
    face when the status is ``ok``."""

    status: Status
    vertices: np.ndarray = _rows()  # (k, 3) N
    faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))  # (f, 3) ccw from outside
    normals: np.ndarray = _rows()  # (f, 3) unit, outward
    offsets: np.ndarray = _values()  # (f,) N: the inner hull is normals . F <= offsets
    # (f,) N: a rigorous upper bound of each face's support (exact for faces settled by an LP,
    # a weak-duality bound for faces settled by basis bounds)
    support: np.ndarray = _values()
    tensions: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (k, m) N, one row per vertex
    jrf_world: np.ndarray = _rows()  # (k, 3) N: GH reaction of each vertex, world frame
    jrf_gf: np.ndarray = _rows()  # (k, 3) N: the same in the glenoid-fossa frame
    ellipse_ratio: np.ndarray = _values()  # (k,) <= 1 inside the shear/compression ellipse
    shear_ratio: np.ndarray = _values()  # (k,) |shear| / |compression|
    tol: float = float("nan")  # requested, N
    tol_reached: float = float("inf")  # max over faces of (support - offset), N
    lp_count: int = 0
    time_s: float = 0.0
    warm: bool = False
    budget_cut: bool = False  # an iteration-cap result cut by its deadline or by a newer input
    preempted: bool = False  # cut because a newer input arrived (preempt)
    detail: str = ""
    options: WFSOptions | None = None
    lp: LPData | None = None  # the LP data used (for exact queries and certification)
    backend: LPBackend | None = None  # the LP backend used (for exact queries)
    bases: BasisSet | None = None  # simplex bases of the vertices (warm-start seeds)
    # seconds per ICHM phase: seed (warm: re-evaluate bases, repair the triangulation), start
    # (initial LPs, fresh hull), bounds (basis-bound certification), lps (face LPs and their
    # bookkeeping), insert (new points into the hull), finish (result assembly)
    phases: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status in (Status.OK, Status.ITERATION_CAP) and len(self.vertices) >= 4

    @property
    def empty(self) -> bool:
        return len(self.vertices) == 0

    # -- capacities ---------------------------------------------------------------
    def capacity(self, u, origin=None) -> float:
        """Fast capacity along ``u`` (N): the ray from ``origin`` (default: zero hand force)
        through the inner hull; a lower bound of the exact value."""
        if not self.ok:
            return float("nan")
        return ray_through_halfspaces(self.normals, self.offsets, u, origin)

    def capacity_exact(self, u, origin=None) -> tuple[float, np.ndarray | None]:
        """Exact capacity along ``u`` by one LP: max ``lam`` with ``F(t) = origin + lam u``.
        Returns ``(lam, tensions)``; ``(nan, None)`` when no such force exists."""
        from .exact import ray_lp

        if self.lp is None:
            return float("nan"), None
        return ray_lp(self.lp, u, origin, backend=self.backend)

    def capacities(self, U, origin=None) -> np.ndarray:
        """Fast capacities along the rows of ``U`` (see :meth:`capacity`)."""
        U = np.atleast_2d(np.asarray(U, dtype=float))
        if not self.ok:
            return np.full(len(U), np.nan)
        return rays_through_halfspaces(self.normals, self.offsets, U, origin)

    def named_capacity(self) -> dict[str, float]:
        vals = self.capacities(np.array(list(NAMED_DIRECTIONS.values())))
        return dict(zip(NAMED_DIRECTIONS, vals.tolist()))

    def support_value(self, c) -> float:
        """Support of the inner hull along ``c`` (max over vertices of c.F)."""
        if self.empty:
            return float("nan")
        return float(np.max(self.vertices @ np.asarray(c, dtype=float)))

    def centre(self) -> np.ndarray:
        """Centroid of the vertices (a point inside a non-empty polytope)."""
        return self.vertices.mean(axis=0) if not self.empty else np.full(3, np.nan)

    def to_json_dict(self) -> dict:
        def arr(a):
            return np.asarray(np.where(np.isfinite(a), a, None)).tolist() if np.size(a) else []

        return {
            "status": self.status,
            "detail": self.detail,
            "vertices": arr(self.vertices),
            "faces": np.asarray(self.faces).tolist(),
            "normals": arr(self.normals),
            "offsets": arr(self.offsets),
            "support": arr(self.support),
            "tensions": arr(self.tensions),
            "jrf_world": arr(self.jrf_world),
            "jrf_gf": arr(self.jrf_gf),
            "ellipse_ratio": arr(self.ellipse_ratio),
            "shear_ratio": arr(self.shear_ratio),
            "named_capacity": {k: (v if np.isfinite(v) else None) for k, v in self.named_capacity().items()},
            "tol": self.tol,
            "tol_reached": self.tol_reached if np.isfinite(self.tol_reached) else None,
            "lp_count": self.lp_count,
            "time_s": self.time_s,
            "warm": self.warm,
            "budget_cut": self.budget_cut,
            "preempted": self.preempted,
        }
