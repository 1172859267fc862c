"""Settings of the ICHM."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ... import conventions as cv

#: the phases of :attr:`~wfs_ros.core.result.WFSResult.phases`
PHASES = ("seed", "start", "bounds", "lps", "insert", "finish")


@dataclass(frozen=True)
class ICHMSettings:
    tol: float = cv.TOL  # N: a face is final when its support exceeds its offset by at most this
    max_lps: int = 20000  # LP budget; a run that would exceed it ends as an iteration-cap polytope
    ring_bounds: bool = True  # faces their vertices' bases cannot settle also try their neighbours' bases
    bases_per_vertex: int = 4
    seed_bases_per_vertex: int = 1  # of which from the previous cycle's seeds
    seed_gap: float = 10.0  # a seed is kept if within this multiple of tol of the support along its direction
    max_lost: float = 0.1  # warm start keeps the previous triangulation unless more vertices are lost
    max_pivots: int = 500  # per compiled LP; beyond it the LP goes to the backend
    max_rebuilds: int = 3  # qhull rebuilds when a known point lies beyond a face
    # s: wall-clock budget of one run, counted from its start (0: none).  Once spent, the run
    # stops with the inner polytope found so far (an iteration-cap result whose tol_reached is
    # the largest rigorous gap bound); LPs then go in batches that fit in the time left, largest
    # bound gap first, and a first batch of at least budget_batch LPs always runs, so warm
    # cycles keep refining
    time_budget: float = 0.0
    budget_batch: int = 24

    def __post_init__(self):
        if not self.tol > 0:
            raise ValueError("tol must be positive (N)")
        if self.max_lps < 1 or self.max_pivots < 1:
            raise ValueError("max_lps and max_pivots must be at least 1")
        if not (self.time_budget >= 0.0 and np.isfinite(self.time_budget)):
            raise ValueError("time_budget must be a finite number of seconds >= 0 (0: no budget)")
        if self.budget_batch < 1:
            raise ValueError("budget_batch must be at least 1")
        if not 1 <= self.seed_bases_per_vertex <= self.bases_per_vertex:
            raise ValueError("need 1 <= seed_bases_per_vertex <= bases_per_vertex")


DEFAULT_SETTINGS = ICHMSettings()
