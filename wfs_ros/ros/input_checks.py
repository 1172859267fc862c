"""Checks on the input stream, pure Python (no rclpy): its silence and its joint speeds.

* :class:`InputWatch`: when the newest joint state arrived and its stamp; the node answers
  ``STATUS_INPUT_STALE`` while inputs have stopped for longer than ``input_timeout``.
* :class:`JointSpeed`: the largest joint speed between two computed inputs; above
  ``max_joint_speed`` (no human arm moves that fast: a glitch, a gap, a wrong joint map) the
  answer says so.
"""

from __future__ import annotations

import math
import time

import numpy as np


class InputWatch:
    """The newest input's arrival (monotonic s) and stamp (ns).  Silence counts from the newest
    input, or from :meth:`restart` (creation, a managed node's activation) when none came since."""

    def __init__(self, now: float | None = None):
        self.restart(now)
        self.stamp_ns: int | None = None  # the newest input's stamp

    def restart(self, now: float | None = None) -> None:
        self._since = time.monotonic() if now is None else float(now)

    def on_input(self, stamp_ns: int | None, now: float | None = None) -> None:
        self._since = time.monotonic() if now is None else float(now)
        if stamp_ns is not None:
            self.stamp_ns = int(stamp_ns)

    def silent_for(self, now: float | None = None) -> float:
        """s since the newest input (or the restart)."""
        return (time.monotonic() if now is None else float(now)) - self._since

    def stale(self, timeout_s: float, now: float | None = None) -> bool:
        """Whether inputs stopped for longer than ``timeout_s`` (0: never)."""
        return timeout_s > 0 and self.silent_for(now) > timeout_s

    def input_age(self, clock_ns: int) -> float:
        """s from the newest input's stamp to ``clock_ns`` (the node clock); inf when none came."""
        return math.inf if self.stamp_ns is None else (int(clock_ns) - self.stamp_ns) * 1e-9


class JointSpeed:
    """The largest joint speed (rad/s) from the previous computed input to this one."""

    def __init__(self) -> None:
        self._prev: tuple[int, np.ndarray] | None = None

    def reset(self) -> None:
        self._prev = None

    def update(self, stamp_ns: int, q) -> float:
        """This input's speed; NaN for the first one, or when its stamp is not after the
        previous one's."""
        q = np.asarray(q, float)
        prev, self._prev = self._prev, (int(stamp_ns), q.copy())
        if prev is None or prev[1].shape != q.shape:
            return math.nan
        dt = (int(stamp_ns) - prev[0]) * 1e-9
        if dt <= 0:
            return math.nan
        return float(np.max(np.abs(q - prev[1]))) / dt
