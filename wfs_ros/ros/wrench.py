"""The measured hand force: received wrenches and their match to a joint state (pure Python, no rclpy).

The subscription callback calls :meth:`WrenchBuffer.put` with each ``geometry_msgs/WrenchStamped``'s
stamp, frame id and force (its torque is not used: the force is the same at any point of the
hand); the worker calls :meth:`WrenchBuffer.match` with the joint state's stamp.  The match is the
received wrench nearest in time to that stamp, if within ``tolerance_s``; it is then checked, and
any of these gives no force and the reason (the node publishes NaN force fields with it):

* no wrench received yet, or none within the tolerance (the nearest one's distance is given);
* the nearest wrench has a NaN / inf force, a zero stamp, or a stamp more than
  ``future_tolerance_s`` ahead of the node clock when it was received;
* its ``frame_id`` is not one of the frames the node can express it in (``frames``: frame id ->
  3x3 rotation into the model world frame, or a callable giving it for the stamp, which may
  return ``(None, reason)``).

The wrench is the force the human's hand applies (on the robot, the handle or the sensor), as
the WFS's hand force; a sensor that reports the force on the hand needs its sign flipped
upstream.  Memory: the newest ``capacity`` wrenches.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

#: s: default hand_wrench_tolerance (a 100 Hz sensor's period is 0.01 s)
WRENCH_TOLERANCE_S = 0.02

Rotation = np.ndarray | Callable[[int], tuple[np.ndarray | None, str]]


@dataclass(frozen=True)
class Wrench:
    stamp_ns: int
    frame_id: str
    force: tuple[float, float, float]
    recv_clock_ns: int


@dataclass(frozen=True)
class WrenchMatch:
    """``force`` (3,) N in the model world frame, or None with ``reason``; ``wrench`` is the one used."""

    force: np.ndarray | None
    reason: str
    wrench: Wrench | None = None

    @property
    def ok(self) -> bool:
        return self.force is not None


class WrenchBuffer:
    """Received wrenches in stamp order (thread-safe)."""

    def __init__(self, topic: str = "", capacity: int = 2000):
        self.topic = topic
        self.capacity = max(1, int(capacity))
        self._lock = threading.Lock()
        self._stamps: list[int] = []
        self._items: list[Wrench] = []
        self.received = 0

    def put(self, stamp_ns: int, frame_id: str, force: Any, recv_clock_ns: int) -> None:
        f = tuple(float(x) for x in force)
        w = Wrench(int(stamp_ns), str(frame_id), (f[0], f[1], f[2]), int(recv_clock_ns))
        with self._lock:
            self.received += 1
            i = bisect.bisect_right(self._stamps, w.stamp_ns)
            self._stamps.insert(i, w.stamp_ns)
            self._items.insert(i, w)
            if len(self._items) > self.capacity:
                # drop the oldest stamp
                del self._stamps[0]
                del self._items[0]

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

    def nearest(self, stamp_ns: int) -> Wrench | None:
        with self._lock:
            if not self._items:
                return None
            i = bisect.bisect_left(self._stamps, stamp_ns)
            cands = [j for j in (i - 1, i) if 0 <= j < len(self._items)]
            j = min(cands, key=lambda k: abs(self._stamps[k] - stamp_ns))
            return self._items[j]

    def match(
        self,
        stamp_ns: int,
        tolerance_s: float,
        frames: Mapping[str, Rotation],
        future_tolerance_s: float = 1.0,
    ) -> WrenchMatch:
        """The force for the joint state stamped ``stamp_ns`` (see module doc); never raises."""
        try:
            return self._match(int(stamp_ns), float(tolerance_s), frames, float(future_tolerance_s))
        except Exception as exc:  # noqa: BLE001 - a reason, never an exception
            return WrenchMatch(None, f"hand wrench: {type(exc).__name__}: {exc}")

    def _match(self, stamp_ns: int, tol_s: float, frames: Mapping[str, Rotation], future_s: float) -> WrenchMatch:
        w = self.nearest(stamp_ns)
        where = f" on {self.topic}" if self.topic else ""
        if w is None:
            return WrenchMatch(None, f"no hand wrench received{where}")
        dt = (w.stamp_ns - stamp_ns) * 1e-9
        if abs(dt) > tol_s:
            return WrenchMatch(
                None,
                f"no hand wrench within {tol_s:g} s of the joint state (nearest {dt:+.3f} s from it)",
                w,
            )
        if w.stamp_ns <= 0:
            return WrenchMatch(None, "hand wrench with a zero stamp", w)
        ahead = (w.stamp_ns - w.recv_clock_ns) * 1e-9
        if ahead > future_s:
            return WrenchMatch(
                None, f"hand wrench stamp {ahead:.3f} s ahead of the node clock when received (from the future)", w
            )
        if not all(math.isfinite(x) for x in w.force):
            return WrenchMatch(None, f"hand wrench force is not finite: {list(w.force)}", w)
        rot = frames.get(w.frame_id)
        if rot is None:
            known = ", ".join(repr(k) for k in frames) or "none"
            return WrenchMatch(None, f"hand wrench frame_id {w.frame_id!r} is not a known frame ({known})", w)
        if callable(rot):
            R, why = rot(w.stamp_ns)
            if R is None:
                return WrenchMatch(None, f"hand wrench in {w.frame_id!r}: {why}", w)
        else:
            R = rot
        F = np.asarray(R, dtype=float) @ np.asarray(w.force, dtype=float)
        return WrenchMatch(F, "", w)
