"""The node's counters and sliding windows for the diagnostics (thread-safe, no rclpy).

Accounting (:class:`NodeStats`): every received message ends as exactly one of *answered*
(one WrenchFeasibleSet with its stamp, whatever the status) or *not answered* (a duplicate
stamp: counted as :attr:`Count.DUPLICATE_NOT_ANSWERED`; taken by a managed node that is not
active: :attr:`Count.INACTIVE_NOT_ANSWERED`); ``in_flight = received - answered -
not_answered`` is what the node holds (0 when idle).  Memory is bounded: the slot holds what
arrived during one cycle, the gate remembers ``memory`` stamps (8 bytes each), the windows are fixed-size.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..core.force_analysis import ForceStatus


class Count(StrEnum):
    """Names of the :class:`NodeStats` counts that are not answers (answers count under their
    ``Status``); the diagnostics report each as ``count_<name>``."""

    DUPLICATE_NOT_ANSWERED = "duplicate_not_answered"  # inputs whose stamp was answered already
    INACTIVE_NOT_ANSWERED = "inactive_not_answered"  # inputs taken while a managed node was not active
    FUTURE_STAMP = "future_stamp"  # inputs stamped more than future_stamp_tolerance ahead of the node clock
    COLD_RESTART = "cold_restart"  # a failed cycle: the next one starts cold with a new LP backend
    FORCE_NOT_MATCHED = "force_not_matched"  # no hand wrench matched to the cycle's joint state
    FORCE_ERROR = "force_error"  # the force analysis raised
    UNCONSTRAINED_FAILED = "unconstrained_failed"  # the optional unconstrained polytope failed
    POSE_INVALID_RECEIVED = "pose_invalid_received"  # thorax poses rejected on arrival
    POLYTOPE_FINAL = "polytope_final"  # polytopes refined to the tolerance (or failed: their status)
    POLYTOPE_BUDGET_CUT = "polytope_budget_cut"  # polytopes cut by the time budget
    POLYTOPE_PREEMPTED = "polytope_preempted"  # polytopes cut because a newer input was due
    INPUT_STALE_SENT = "input_stale_sent"  # STATUS_INPUT_STALE messages (inputs stopped longer than input_timeout)
    IMPLAUSIBLE_JOINT_SPEED = "implausible_joint_speed"  # computed inputs faster than max_joint_speed
    STATE_REPAIRED = "state_repaired"  # model states with non-physical entries repaired by the guard (models/guard.py)


def force_count(status: ForceStatus) -> str:
    """The count of the force analyses that ended with ``status`` (``force_ok``, ``force_outside``, ...)."""
    return f"force_{status}"


class NodeStats:
    """Counts by status, the accounting of every received message and sliding windows for the
    diagnostics (thread-safe).  See the module doc for ``in_flight``."""

    def __init__(self, window_s: float = 5.0, latency_window: int = 1000):
        self._lock = threading.Lock()
        self.window_s = float(window_s)
        self.received = 0
        self.answered = 0
        self.not_answered = 0
        self.counts: dict[str, int] = {}
        self._rx: deque[float] = deque()
        self._tx: deque[float] = deque()
        self._lat: deque[float] = deque(maxlen=latency_window)
        self._compute: deque[float] = deque(maxlen=latency_window)
        self._stage: dict[str, deque] = {}
        self._maxlen = latency_window

    def _trim(self, dq: deque, now: float) -> None:
        while dq and dq[0] < now - self.window_s:
            dq.popleft()

    def on_receive(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            self.received += 1
            self._rx.append(now)
            self._trim(self._rx, now)

    def count(self, status: str, n: int = 1) -> None:
        """A count that is not an answer (a :class:`Count` or :func:`force_count` name)."""
        with self._lock:
            self.counts[status] = self.counts.get(status, 0) + n

    def on_not_answered(self, reason: str) -> None:
        """A received message that gets no answer (a duplicate stamp, an inactive managed node)."""
        with self._lock:
            self.not_answered += 1
            self.counts[reason] = self.counts.get(reason, 0) + 1

    def on_stage(self, name: str, seconds: float) -> None:
        """Time of one part of a cycle (``overhead``: the cycle's time outside the capacity core)."""
        with self._lock:
            dq = self._stage.get(name)
            if dq is None:
                dq = self._stage[name] = deque(maxlen=self._maxlen)
            dq.append(float(seconds))

    def on_answer(
        self,
        status: str,
        computed: bool,
        latency_s: float | None = None,
        compute_s: float | None = None,
        now: float | None = None,
    ) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            self.answered += 1
            self.counts[status] = self.counts.get(status, 0) + 1
            if computed:
                self._tx.append(now)
                self._trim(self._tx, now)
                if latency_s is not None and math.isfinite(latency_s):
                    self._lat.append(latency_s)
                if compute_s is not None and math.isfinite(compute_s):
                    self._compute.append(compute_s)

    def snapshot(self, now: float | None = None) -> dict:
        now = time.monotonic() if now is None else now
        with self._lock:
            self._trim(self._rx, now)
            self._trim(self._tx, now)
            lat = np.array(self._lat) if self._lat else np.zeros(0)
            comp = np.array(self._compute) if self._compute else np.zeros(0)

            def pct(a, p):
                return float(np.percentile(a, p)) if len(a) else float("nan")

            stages = {k: (pct(np.array(v), 50), pct(np.array(v), 99)) for k, v in self._stage.items()}
            return {
                "received": self.received,
                "answered": self.answered,
                "not_answered": self.not_answered,
                "in_flight": self.received - self.answered - self.not_answered,
                "input_rate_hz": len(self._rx) / self.window_s,
                "output_rate_hz": len(self._tx) / self.window_s,
                "latency_p50_s": pct(lat, 50),
                "latency_p99_s": pct(lat, 99),
                "compute_p50_s": pct(comp, 50),
                "compute_p99_s": pct(comp, 99),
                "stages": stages,
                "counts": dict(self.counts),
            }
