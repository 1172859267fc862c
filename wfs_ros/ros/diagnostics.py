"""The node's ``/diagnostics`` status: rates, latency, accounting, stage times and counts.

Level: ERROR for a new internal error since the last report or while inputs have stopped for
longer than ``input_timeout``, WARN for any other new problem
answer (:data:`BAD_STATUSES`) or new inputs that were not answered because their stamps had
been answered already (a bag replayed with its recorded stamps: the message says to use
``wfs_play --restamp``), OK otherwise.  A managed node that is not active says so (WARN, with
the inputs it took and did not answer); before it is configured :func:`state_status` says its
lifecycle state (ERROR with the reason after a failed transition).
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..conventions import Status
from .stamps import REPLAY_HINT
from .stats import Count

#: answers that are a problem: a new one since the last report makes the status WARN
#: (ERROR for an internal error)
BAD_STATUSES = (
    Status.INPUT_REJECTED,
    Status.STAMP_DROPPED,
    Status.INTERNAL_ERROR,
    Status.SOLVER_FAILURE,
    Status.INFEASIBLE,
    Status.GH_INFEASIBLE,
    Status.DEGENERATE,
    Status.POSE_STALE,
    Status.POSE_INVALID,
)


def _ms(x: float) -> str:
    return f"{1e3 * x:.2f}" if math.isfinite(x) else "nan"


def _us(x: float) -> str:
    return f"{1e6 * x:.1f}" if math.isfinite(x) else "nan"


class Diagnostics:
    """Builds one DiagnosticArray per call from a :class:`~.stats.NodeStats` snapshot."""

    def __init__(self, name: str, hardware_id: str, stats, rerun=None):
        self.name, self.hardware_id = name, hardware_id
        self.stats, self.rerun = stats, rerun
        self._last: dict = {}

    def status(self, not_answering: str = "", stale_s: float | None = None) -> DiagnosticStatus:
        """``not_answering``: why inputs get no answer now ('' = they do), e.g. 'inactive';
        ``stale_s``: s without inputs when they stopped for longer than ``input_timeout`` (ERROR)."""
        s = self.stats.snapshot()
        counts = s["counts"]
        new_bad = {k: counts.get(k, 0) - self._last.get(k, 0) for k in BAD_STATUSES}
        new_dup = counts.get(Count.DUPLICATE_NOT_ANSWERED, 0) - self._last.get(Count.DUPLICATE_NOT_ANSWERED, 0)
        self._last = dict(counts)
        st = DiagnosticStatus(name=self.name, hardware_id=self.hardware_id)
        if new_bad[Status.INTERNAL_ERROR]:
            st.level = DiagnosticStatus.ERROR
        elif any(new_bad.values()) or new_dup:
            st.level = DiagnosticStatus.WARN
        else:
            st.level = DiagnosticStatus.OK
        st.message = (
            f"in {s['input_rate_hz']:.1f} Hz, out {s['output_rate_hz']:.1f} Hz, latency p50 "
            f"{_ms(s['latency_p50_s'])} ms p99 {_ms(s['latency_p99_s'])} ms"
        )
        if stale_s is not None:
            st.level = DiagnosticStatus.ERROR
            st.message = f"inputs stopped: no joint state for {stale_s:.2f} s (answers are input_stale); " + st.message
        if not_answering:
            st.level = max(st.level, DiagnosticStatus.WARN)
            n = counts.get(Count.INACTIVE_NOT_ANSWERED, 0)
            st.message = f"{not_answering}: inputs are not answered ({n} taken unanswered so far); " + st.message
        if any(new_bad.values()):
            st.message += "; new problems: " + ", ".join(f"{k}={n}" for k, n in new_bad.items() if n)
        if new_dup:
            st.message += (
                f"; {new_dup} new input(s) not answered: their stamps were answered already (a replayed bag?); "
                + REPLAY_HINT
            )
        kv = [
            ("input_rate_hz", f"{s['input_rate_hz']:.3f}"),
            ("output_rate_hz", f"{s['output_rate_hz']:.3f}"),
            ("latency_p50_ms", _ms(s["latency_p50_s"])),
            ("latency_p99_ms", _ms(s["latency_p99_s"])),
            ("compute_p50_ms", _ms(s["compute_p50_s"])),
            ("compute_p99_ms", _ms(s["compute_p99_s"])),
            ("received", str(s["received"])),
            ("answered", str(s["answered"])),
            ("not_answered", str(s["not_answered"])),
            ("in_flight", str(s["in_flight"])),
        ]
        for name, (p50, p99) in sorted(s["stages"].items()):
            kv += [(f"{name}_p50_ms", _ms(p50)), (f"{name}_p99_ms", _ms(p99))]
        if self.rerun is not None:
            t = self.rerun.timing()
            kv += [
                ("rerun_logged", str(self.rerun.logged)),
                ("rerun_skipped", str(self.rerun.skipped)),
                ("rerun_errors", str(self.rerun.errors)),
                ("rerun_submit_p50_us", _us(t["submit_p50_s"])),  # on the cycle thread
                ("rerun_submit_p99_us", _us(t["submit_p99_s"])),
                ("rerun_log_p50_ms", _ms(t["log_p50_s"])),  # on the rerun thread
                ("rerun_log_p99_ms", _ms(t["log_p99_s"])),
            ]
        kv += [(f"count_{k}", str(n)) for k, n in sorted(counts.items())]
        st.values = [KeyValue(key=k, value=v) for k, v in kv]
        return st

    def message(self, stamp, not_answering: str = "", stale_s: float | None = None) -> DiagnosticArray:
        arr = DiagnosticArray(status=[self.status(not_answering, stale_s)])
        arr.header.stamp = stamp
        return arr


def state_status(name: str, stamp, state: str, reason: str = "") -> DiagnosticArray:
    """A managed node's ``/diagnostics`` while it has no model: its lifecycle ``state`` (WARN:
    inputs are not answered), ERROR with ``reason`` when the last transition failed."""
    level = DiagnosticStatus.ERROR if reason else DiagnosticStatus.WARN
    text = f"{state}: inputs are not answered" + (f"; last transition failed: {reason}" if reason else "")
    arr = DiagnosticArray(status=[DiagnosticStatus(name=name, level=level, message=text, hardware_id="")])
    arr.header.stamp = stamp
    return arr
