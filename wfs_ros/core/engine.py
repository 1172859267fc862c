"""Per-cycle capacity computation: posture -> matrices -> LP -> (warm) ICHM -> capacities.

What the node, the CLI and the benchmarks call every cycle; keeps the warm-start state between
calls.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..lp import make_backend
from .basis import BasisSet
from .problem import LPData, WFSOptions, build_lp
from .result import OK, WFSResult
from .solve import solve_wfs


@dataclass
class Cycle:
    """One cycle's output."""

    q: np.ndarray
    state: object  # ArmState
    result: WFSResult
    capacities: np.ndarray  # along the configured directions, N
    named: dict[str, float]
    timings: dict[str, float] = field(default_factory=dict)  # s: matrices, constraints, ichm, capacities, total
    force: Any = None  # the measured hand force's ForceAnalysis (core.force_analysis), set by the node


class CapacityEngine:
    """Keeps the model, the options, one LP backend and the warm-start state.  Not thread-safe:
    one engine (and its model) per thread."""

    def __init__(
        self, model, options: WFSOptions | None = None, directions=None, warm: bool = True, max_jump: float = 0.15
    ):
        self.model = model
        self.options = options or WFSOptions()
        d = np.zeros((0, 3)) if directions is None else np.asarray(directions, dtype=float).reshape(-1, 3)
        norms = np.linalg.norm(d, axis=1)
        if np.any(norms <= 0) or not np.all(np.isfinite(d)):
            raise ValueError("output directions must be finite and non-zero")
        self.directions = d / norms[:, None] if len(d) else d
        self.warm = warm
        self.max_jump = max_jump  # rad: a larger posture change between cycles starts cold
        self.backend = make_backend(self.options.lp)
        self.last: Cycle | None = None
        self._q_prev: np.ndarray | None = None
        self._seeds: BasisSet | None = None
        self._V2: np.ndarray | None = None
        self._reserve = 0.0  # s: the last cycle's time after its ICHM loop (assembly, capacities)

    def reset(self) -> None:
        """Forget the warm-start state (next cycle is cold)."""
        self._seeds = None
        self._V2 = None
        self._q_prev = None

    def set_options(self, options: WFSOptions) -> None:
        if options.lp != self.options.lp:
            self.backend = make_backend(options.lp)
        self.options = options
        self.reset()

    def compute(self, q) -> Cycle:
        t0 = time.perf_counter()
        state = self.model.state(q)
        q = state.q
        if self._q_prev is not None and np.max(np.abs(q - self._q_prev)) > self.max_jump:
            self.reset()
        self._q_prev = q
        t1 = time.perf_counter()
        lp = build_lp(state, self.options, previous_V2=self._V2 if self.warm else None)
        self._V2 = lp.V2
        t2 = time.perf_counter()
        deadline = None
        if self.options.time_budget > 0:  # the cycle's budget, less what the answer needs after the ICHM
            deadline = t0 + self.options.time_budget - self._reserve
        res = self._solve(lp, deadline)
        t3 = time.perf_counter()
        caps = res.capacities(self.directions) if len(self.directions) else np.zeros(0)
        named = res.named_capacity()
        t4 = time.perf_counter()
        # from the end of the ICHM's refinement to the end of the cycle (result, GH, capacities)
        after = t4 - t2 - sum(res.phases.values()) + res.phases.get("finish", 0.0)
        self._reserve = min(max(after, 0.0), 0.5 * self.options.time_budget)
        cyc = Cycle(
            q=np.asarray(q, float),
            state=state,
            result=res,
            capacities=caps,
            named=named,
            timings={
                "matrices": t1 - t0,
                "constraints": t2 - t1,
                "ichm": t3 - t2,
                "capacities": t4 - t3,
                "total": t4 - t0,
            },
        )
        self.last = cyc
        return cyc

    def _solve(self, lp: LPData, deadline: float | None = None) -> WFSResult:
        res = solve_wfs(lp, self.options, self.backend, self._seeds if self.warm else None, deadline)
        # a status change or failure: the next cycle starts cold; a cycle cut short by the time
        # budget hands its polytope on, so the next cycle goes on refining it
        go_on = res.ok and (res.status == OK or res.budget_cut)
        self._seeds = res.bases if (go_on and self.warm) else None
        return res
