"""The rerun sink on a thread of its own.

:class:`RerunWorker` runs a sink on its own thread, newest-only: the node hands it each
finished cycle (and the unconstrained polytope, which the node computes) and never waits for
rerun; a cycle still pending when the next one arrives is skipped (counted).  The time the
caller spends in :meth:`RerunWorker.submit` is kept (``submit_times``).  The sink only logs:
it never calls a model or an engine.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .rerun_sink import CycleInfo, RerunSink


class RerunWorker:
    """Logs cycles to a :class:`RerunSink` on a thread of its own, newest-only (see module doc).

    ``on_error(exc)`` is called for an exception while logging (the thread keeps running)."""

    def __init__(self, sink: RerunSink, on_error=None, timing_window: int = 1000):
        self.sink = sink
        self.on_error = on_error
        self._cv = threading.Condition()
        self._job = None
        self._closed = False
        self.submitted = 0
        self.logged = 0
        self.skipped = 0
        self.errors = 0
        self.submit_times: deque[float] = deque(maxlen=timing_window)  # s, on the caller's thread
        self.log_times: deque[float] = deque(maxlen=timing_window)  # s, on the rerun thread
        self._thread = threading.Thread(target=self._run, name="wfs_rerun", daemon=True)
        self._thread.start()

    def submit(
        self,
        stamp_s: float,
        cycle,
        unconstrained=None,
        scale_m_per_n: float | None = None,
        jrf_direction=None,
        info: CycleInfo | None = None,
    ) -> None:
        """Queue one finished cycle (``unconstrained``: an optional WFSResult without GH
        constraints at the same posture); replaces a pending one, which is counted as skipped.
        Never blocks on rerun."""
        t0 = time.perf_counter()
        with self._cv:
            if self._closed:
                return
            if self._job is not None:
                self.skipped += 1
            self._job = (float(stamp_s), cycle, unconstrained, scale_m_per_n, jrf_direction, info)
            self.submitted += 1
            self._cv.notify()
            self.submit_times.append(time.perf_counter() - t0)

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._job is None and not self._closed:
                    if not self._cv.wait(self.sink.max_delay_s) and self.sink.due():
                        break  # idle with buffered scalars: send them
                job, self._job = self._job, None
                if job is None and self._closed:
                    return  # closed and drained
            if job is None:
                self._flush()
                continue
            t0 = time.perf_counter()
            try:
                self._log(*job)
                self.logged += 1
            except Exception as exc:  # noqa: BLE001 - a sink problem never stops the node
                self._report(exc)
            with self._cv:
                self.log_times.append(time.perf_counter() - t0)

    def _flush(self) -> None:
        try:
            self.sink.flush()
        except Exception as exc:  # noqa: BLE001 - a sink problem never stops the node
            self._report(exc)

    def _report(self, exc: Exception) -> None:
        self.errors += 1
        if self.on_error is not None:
            try:
                self.on_error(exc)
            except Exception:  # noqa: BLE001 - a failing error handler never stops the logging thread
                pass

    def _log(self, stamp_s, cycle, unconstrained, scale, jrf_direction, info) -> None:
        if scale is not None:
            self.sink.scale = float(scale)
        if jrf_direction is not None:
            self.sink.jrf_direction = np.asarray(jrf_direction, float).reshape(3)
        self.sink.log_cycle(stamp_s, cycle, unconstrained=unconstrained, info=info)

    def timing(self) -> dict[str, float]:
        """p50 / p99 (s) of the submit time on the caller's thread and of the logging time."""

        def pct(dq, p):
            a = np.array(dq)
            return float(np.percentile(a, p)) if a.size else float("nan")

        with self._cv:
            sub, log = list(self.submit_times), list(self.log_times)
        return {
            "submit_p50_s": pct(sub, 50),
            "submit_p99_s": pct(sub, 99),
            "log_p50_s": pct(log, 50),
            "log_p99_s": pct(log, 99),
        }

    @property
    def pending(self) -> bool:
        with self._cv:
            return self._job is not None

    def close(self, timeout: float = 30.0) -> None:
        """Log the pending cycle, stop the thread, close the sink (the .rrd footer is written)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout)
        self.sink.close()
