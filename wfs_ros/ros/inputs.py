"""The node's input layer and bookkeeping, pure Python (no rclpy): testable without ROS.

* :class:`JointMapper` turns a JointState's ``(name, position)`` arrays into the 7 model
  coordinates (order of :data:`~wfs_ros.conventions.COORDINATES`), or rejects them with the
  reason.
* :class:`StampGate` applies the stamp policy (below).
* :class:`LatestSlot` is the hand-off between the subscription callback and the worker: it
  keeps the newest message only; older unprocessed ones are returned as *superseded*.
* :class:`NodeStats` keeps the counts and the rate / latency windows of the diagnostics.

Input policy (what :meth:`JointMapper.map` does), each outcome with a reason string:

========================================  =====================================================
input                                     outcome
========================================  =====================================================
empty ``name`` list                       rejected
``len(position) != len(name)``            rejected
an empty name, a duplicated name          rejected (ambiguous message)
two names mapping to one coordinate       rejected (e.g. ``elv_angle`` and ``elv_angle_r``)
a coordinate without a mapped name        rejected, the missing coordinates are listed
extra (unmapped) joints                   ignored (their values are not read)
NaN / inf in a mapped position            rejected
mapped angle outside the model range      ``out_of_range='clamp'``: clamped to the range, status
                                          :data:`CLAMPED`; ``'reject'``: rejected.  Reported
                                          in both cases (coordinate, value, range in degrees).
========================================  =====================================================

Joint map: by default every coordinate name maps to itself and ``<name>_r`` maps to it as well
(MyoArm / MoBL-ARMS right-arm spelling; ``<name>_l`` instead for a left arm, ``side='left'``).  Explicit entries ``"source=coordinate"`` are added
on top of these defaults and override them for the same source name.

Stamp policy (:class:`StampGate`, per message in arrival order; stamps in integer ns):

* a stamp equal to one already seen (kept: the last ``memory`` stamps, 2**20 by default, i.e.
  2.9 h at 100 Hz: :class:`StampMemory`) is a *duplicate*: it is
  dropped and **not answered again** (its stamp already got its one answer); counted.  The
  first duplicate of a run of them (a run ends with the next accepted stamp) carries
  ``warn=True`` and a reason that says what happened and what to do: this is what a bag
  played a second time with its recorded stamps looks like, and ``wfs_play --restamp`` (current
  stamps, recorded intervals) is the way to replay it.  Further warnings wait at least
  ``warn_interval_s`` of node clock, so stamps resent one by one do not flood the log.
* a stamp older than the newest accepted stamp is *out of order*: dropped and answered once
  with status :data:`STAMP_DROPPED`; when it is more than ``REPLAY_HINT_S`` older, the reason
  carries the same replay hint.
* a zero stamp is rejected (an answer could not be matched to its input).
* a stamp more than ``future_tolerance_s`` ahead of the node clock is *processed* and reported
  (``future=True``, the reason says by how much).  If the newest accepted stamp was such a
  future stamp, a later message that is not in the future re-bases the order (it is accepted,
  with a note) so one bogus stamp cannot lock the node out.

The stamp policy runs *before* the joint mapping: a message whose contents are rejected still
used up its stamp (it got its one answer, ``rejected``), so a resend with the same stamp is a
duplicate.  :class:`InputPipeline` is that whole path (gate, then map) and is what the node
calls; every :class:`Decision` says whether an answer is due, with which status, and why.

Accounting (:class:`NodeStats`): every received message ends as exactly one of *answered*
(one WrenchFeasibleSet with its stamp, whatever the status) or *not answered* (a duplicate
stamp: counted as ``duplicate_not_answered``); ``in_flight = received - answered -
not_answered`` is what the node holds (0 when idle).  Memory is bounded: the slot holds what
arrived during one cycle, the gate remembers ``memory`` stamps (8 bytes each), the windows are fixed-size.
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..conventions import COORDINATES, Status

# input statuses
ACCEPTED = Status.OK
CLAMPED = Status.INPUT_CLAMPED
REJECTED = Status.INPUT_REJECTED
STAMP_DROPPED = Status.STAMP_DROPPED  # out of order: answered once with this status
DUPLICATE = "duplicate"  # a stamp already answered: not answered again
INPUT_STATUSES = (ACCEPTED, CLAMPED, REJECTED, STAMP_DROPPED, DUPLICATE)

OUT_OF_RANGE_POLICIES = ("clamp", "reject")
FUTURE_TOLERANCE_S = 1.0  # default: stamps further ahead of the node clock are reported
REPLAY_HINT_S = 1.0  # an out-of-order stamp this much older than the newest: the replay hint
REPLAY_HINT = "replay a bag with `wfs_play --restamp` (current stamps, recorded intervals) to get answers again"

__all__ = [
    "ACCEPTED",
    "CLAMPED",
    "REJECTED",
    "STAMP_DROPPED",
    "DUPLICATE",
    "INPUT_STATUSES",
    "OUT_OF_RANGE_POLICIES",
    "FUTURE_TOLERANCE_S",
    "REPLAY_HINT",
    "InputResult",
    "StampVerdict",
    "JointMapper",
    "StampGate",
    "StampMemory",
    "LatestSlot",
    "CopyFilter",
    "NodeStats",
    "parse_joint_map",
    "default_joint_map",
    "SIDE_SUFFIX",
    "stamp_to_ns",
    "Decision",
    "InputPipeline",
    "SUPERSEDED",
]

SUPERSEDED = Status.SUPERSEDED  # answered without computation: a newer message arrived first


@dataclass(frozen=True)
class InputResult:
    """Outcome of mapping one message: ``q`` (7,) rad or ``None`` when rejected."""

    q: np.ndarray | None
    status: str
    reason: str
    clamped: bool = False

    @property
    def ok(self) -> bool:
        return self.q is not None


@dataclass(frozen=True)
class StampVerdict:
    """Outcome of the stamp policy for one message."""

    status: str  # ACCEPTED | STAMP_DROPPED | DUPLICATE | REJECTED
    reason: str = ""
    future: bool = False
    warn: bool = False  # a duplicate to report in the log (the first of a run)

    @property
    def accepted(self) -> bool:
        return self.status == ACCEPTED


def stamp_to_ns(sec: Any, nanosec: Any) -> int:
    return int(sec) * 1_000_000_000 + int(nanosec)


#: joint-name suffix of each arm side
SIDE_SUFFIX = {"right": "_r", "left": "_l"}


def default_joint_map(coordinates: Sequence[str] = COORDINATES, side: str = "right") -> dict[str, str]:
    """``{c: c, c + suffix: c}`` for every coordinate; suffix ``_r`` (right) or ``_l`` (left)."""
    if side not in SIDE_SUFFIX:
        raise ValueError(f"side must be one of {list(SIDE_SUFFIX)}, got {side!r}")
    out: dict[str, str] = {}
    for c in coordinates:
        out[c] = c
        out[c + SIDE_SUFFIX[side]] = c
    return out


def parse_joint_map(
    entries: Iterable[str] | Mapping[str, str] | None, coordinates: Sequence[str] = COORDINATES, side: str = "right"
) -> dict[str, str]:
    """Defaults of ``side`` plus explicit ``"source=coordinate"`` entries (or a mapping).  Raises
    ``ValueError`` with the reason for a malformed entry or an unknown coordinate."""
    out = default_joint_map(coordinates, side)
    if entries is None:
        return out
    if isinstance(entries, Mapping):
        pairs = list(entries.items())
    else:
        pairs = []
        for e in entries:
            if not isinstance(e, str) or e.count("=") != 1:
                raise ValueError(f"joint_map entry {e!r} must look like 'source_joint=coordinate'")
            src, dst = (s.strip() for s in e.split("="))
            pairs.append((src, dst))
    for src, dst in pairs:
        if not src:
            raise ValueError(f"joint_map entry {src!r}={dst!r}: empty source joint name")
        if dst not in coordinates:
            raise ValueError(
                f"joint_map entry {src}={dst}: unknown coordinate {dst!r}; coordinates are {list(coordinates)}"
            )
        out[str(src)] = str(dst)
    return out


def _deg(x: float) -> str:
    return f"{math.degrees(x):.3f}"


class JointMapper:
    """Maps JointState ``(names, positions)`` to the model coordinates (see module doc)."""

    def __init__(
        self,
        ranges,
        joint_map: Mapping[str, str] | None = None,
        out_of_range: str = "clamp",
        coordinates: Sequence[str] = COORDINATES,
        range_slack: float = 1e-9,
    ):
        if out_of_range not in OUT_OF_RANGE_POLICIES:
            raise ValueError(f"out_of_range must be one of {OUT_OF_RANGE_POLICIES}, got {out_of_range!r}")
        r = np.asarray(ranges, dtype=float)
        if r.shape != (len(coordinates), 2) or not np.all(np.isfinite(r)) or np.any(r[:, 0] > r[:, 1]):
            raise ValueError(f"ranges must be a finite ({len(coordinates)}, 2) array with lo <= hi")
        self.coordinates = tuple(coordinates)
        self.lo, self.hi = r[:, 0].copy(), r[:, 1].copy()
        self.joint_map = dict(joint_map) if joint_map is not None else default_joint_map(self.coordinates)
        self.out_of_range = out_of_range
        self.slack = float(range_slack)
        self._index = {c: i for i, c in enumerate(self.coordinates)}

    def map(self, names: Any, positions: Any) -> InputResult:
        """Never raises: malformed contents become a rejection with the reason."""
        try:
            return self._map(names, positions)
        except Exception as exc:  # noqa: BLE001 - anything unexpected is a rejection, not a crash
            return InputResult(None, REJECTED, f"malformed joint state: {type(exc).__name__}: {exc}")

    def _map(self, names: Any, positions: Any) -> InputResult:
        names = list(names) if names is not None else []
        if not names:
            return InputResult(None, REJECTED, "empty joint name list")
        if not all(isinstance(n, str) for n in names):
            return InputResult(None, REJECTED, "joint names must be strings")
        pos = np.asarray(list(positions) if positions is not None else [], dtype=float).reshape(-1)
        if pos.size != len(names):
            return InputResult(
                None, REJECTED, f"{pos.size} positions for {len(names)} joint names (lengths must match)"
            )
        empty = [i for i, n in enumerate(names) if n == ""]
        if empty:
            return InputResult(None, REJECTED, f"empty joint name at index {empty[0]}")
        seen: dict[str, int] = {}
        for i, n in enumerate(names):
            if n in seen:
                return InputResult(None, REJECTED, f"duplicate joint name {n!r} (indices {seen[n]} and {i})")
            seen[n] = i
        src_of: dict[str, str] = {}
        q = np.full(len(self.coordinates), np.nan)
        for i, n in enumerate(names):
            c = self.joint_map.get(n)
            if c is None:
                continue  # an extra joint: ignored
            if c in src_of:
                return InputResult(None, REJECTED, f"joints {src_of[c]!r} and {n!r} both map to coordinate {c!r}")
            src_of[c] = n
            q[self._index[c]] = pos[i]
        missing = [c for c in self.coordinates if c not in src_of]
        if missing:
            return InputResult(
                None,
                REJECTED,
                f"missing coordinate(s) {missing} (no joint name maps to them; "
                f"got {names[:12]}{' ...' if len(names) > 12 else ''})",
            )
        bad = [c for c in self.coordinates if not math.isfinite(q[self._index[c]])]
        if bad:
            return InputResult(None, REJECTED, f"non-finite position for {bad} (joints {[src_of[c] for c in bad]})")
        out = np.flatnonzero((q < self.lo - self.slack) | (q > self.hi + self.slack))
        if out.size:
            parts = [
                f"{self.coordinates[i]}={_deg(q[i])} deg outside [{_deg(self.lo[i])}, {_deg(self.hi[i])}]" for i in out
            ]
            if self.out_of_range == "reject":
                return InputResult(None, REJECTED, "out of range: " + "; ".join(parts))
            q = np.clip(q, self.lo, self.hi)
            return InputResult(q, CLAMPED, "clamped to the model range: " + "; ".join(parts), clamped=True)
        return InputResult(np.clip(q, self.lo, self.hi), ACCEPTED, "ok")


class StampMemory:
    """The last ``capacity`` stamps (int ns) added, for ``stamp in memory``.

    Stamps added in increasing order (the accepted ones) go into sorted int64 blocks of
    ``block`` stamps (8 bytes a stamp; the oldest block is forgotten past ``capacity``), looked
    up by bisection; the others (out-of-order stamps, stamps after a re-based order) into a set
    of at most ``side`` stamps, oldest forgotten first."""

    _INT64_MAX = 2**63 - 1

    def __init__(self, capacity: int = 1 << 20, block: int = 4096, side: int = 4096):
        self.block = max(1, int(block))
        self._max_blocks = max(1, int(capacity) // self.block)
        self._blocks: deque[np.ndarray] = deque()  # increasing, disjoint
        self._starts: list[int] = []  # first stamp of each block
        self._tail: list[int] = []  # the block being filled (increasing)
        self._tail_set: set[int] = set()
        self._last: int | None = None  # the largest stamp in the blocks and the tail
        self._block_last = -1  # the largest stamp in the blocks
        self._side: set[int] = set()
        self._side_order: deque[int] = deque()
        self._side_max = max(1, int(side))

    def add(self, s: int) -> None:
        s = int(s)
        if (self._last is None or s > self._last) and s <= self._INT64_MAX:
            self._last = s
            self._tail.append(s)
            self._tail_set.add(s)
            if len(self._tail) >= self.block:
                self._blocks.append(np.array(self._tail, dtype=np.int64))
                self._starts.append(self._tail[0])
                self._block_last = self._tail[-1]
                self._tail, self._tail_set = [], set()
                if len(self._blocks) > self._max_blocks:
                    self._blocks.popleft()
                    del self._starts[0]
            return
        if s not in self._side:
            self._side.add(s)
            self._side_order.append(s)
            while len(self._side_order) > self._side_max:
                self._side.discard(self._side_order.popleft())

    def __contains__(self, s: object) -> bool:
        if s in self._tail_set or s in self._side:
            return True
        if not self._starts or not isinstance(s, int):
            return False
        if s < self._starts[0] or s > self._block_last:  # a new stamp (the usual case) ends here
            return False
        b = self._blocks[bisect.bisect_right(self._starts, s) - 1]
        j = int(np.searchsorted(b, s))
        return j < len(b) and int(b[j]) == s

    def __len__(self) -> int:
        return len(self._blocks) * self.block + len(self._tail) + len(self._side)


class StampGate:
    """The stamp policy of the module doc.  Call :meth:`check` in arrival order."""

    def __init__(self, future_tolerance_s: float = FUTURE_TOLERANCE_S, memory: int = 1 << 20, warn_interval_s=10.0):
        if not (future_tolerance_s >= 0 and math.isfinite(future_tolerance_s)):
            raise ValueError("future_tolerance_s must be finite and >= 0")
        self.future_tol_ns = int(round(future_tolerance_s * 1e9))
        self.warn_interval_ns = int(round(float(warn_interval_s) * 1e9))
        self.duplicates = 0  # all duplicates seen
        self._dup_run = 0  # duplicates since the last accepted stamp
        self._last_warn_ns: int | None = None
        self.newest: int | None = None
        self._newest_future = False
        self._seen = StampMemory(capacity=memory, block=min(4096, max(1, int(memory))))

    def _remember(self, s: int) -> None:
        self._seen.add(s)

    def check(self, stamp_ns: int, now_ns: int) -> StampVerdict:
        try:
            s, now = int(stamp_ns), int(now_ns)
        except Exception as exc:  # noqa: BLE001
            return StampVerdict(REJECTED, f"invalid stamp: {exc}")
        if s <= 0:
            return StampVerdict(
                REJECTED, "header.stamp is zero (or negative): an answer could not be matched to its input"
            )
        if s in self._seen:
            return self._duplicate(s, now)
        future = s - now > self.future_tol_ns
        note = ""
        if self.newest is not None and s < self.newest:
            if self._newest_future and not future:
                note = f"; order re-based: the previous newest stamp {self.newest} ns was ahead of the node clock"
            else:
                self._remember(s)
                back = self.newest - s
                hint = f" (stamps went back in time: {REPLAY_HINT})" if back > REPLAY_HINT_S * 1e9 else ""
                return StampVerdict(
                    STAMP_DROPPED,
                    f"out of order: stamp {s} ns older than the newest accepted {self.newest} ns by "
                    f"{back * 1e-9:.6f} s{hint}",
                )
        self._remember(s)
        self.newest = s
        self._dup_run = 0
        self._newest_future = future
        reason = ""
        if future:
            reason = f"stamp {(s - now) * 1e-9:.3f} s ahead of the node clock (processed)"
        return StampVerdict(ACCEPTED, (reason + note).lstrip("; "), future=future)

    def _duplicate(self, s: int, now: int) -> StampVerdict:
        self.duplicates += 1
        self._dup_run += 1
        first = self._dup_run == 1
        quiet = self._last_warn_ns is not None and 0 <= now - self._last_warn_ns < self.warn_interval_ns
        if first and not quiet:
            self._last_warn_ns = now
            return StampVerdict(
                DUPLICATE,
                f"input stamp {s} ns was already answered, so it is not answered again (each stamp gets one "
                f"answer): if these are recorded stamps played a second time, no answers will follow; "
                f"{REPLAY_HINT} ({self.duplicates} duplicate input(s) so far; counted in the diagnostics as "
                "duplicate_not_answered)",
                warn=True,
            )
        return StampVerdict(DUPLICATE, f"duplicate stamp {s} ns (already answered)")


@dataclass(frozen=True)
class Decision:
    """What the node does with one message (:class:`InputPipeline`)."""

    stamp_ns: int
    status: str  # ACCEPTED | CLAMPED | REJECTED | STAMP_DROPPED | DUPLICATE | SUPERSEDED
    reason: str = ""
    q: np.ndarray | None = None  # the posture to compute (ACCEPTED / CLAMPED only)
    future: bool = False
    warn: bool = False  # a duplicate the node reports in its log (StampVerdict.warn)

    @property
    def answer(self) -> bool:
        """False only for a duplicate stamp (it already got its one answer)."""
        return self.status != DUPLICATE

    @property
    def compute(self) -> bool:
        return self.q is not None


class InputPipeline:
    """Stamp gate then joint mapping, for one message at a time in arrival order; never raises."""

    def __init__(self, mapper: JointMapper, gate: StampGate):
        self.mapper = mapper
        self.gate = gate

    def _gate(self, stamp_ns: Any, now_ns: int) -> tuple[int, StampVerdict]:
        try:
            s = int(stamp_ns)
        except Exception as exc:  # noqa: BLE001
            return 0, StampVerdict(REJECTED, f"invalid stamp: {type(exc).__name__}: {exc}")
        return s, self.gate.check(s, now_ns)

    def decide(self, stamp_ns: Any, now_ns: int, names: Any, positions: Any) -> Decision:
        """The newest message of a cycle: gate, then map.  ``q`` is set when it is to be computed."""
        try:
            s, v = self._gate(stamp_ns, now_ns)
            if not v.accepted:
                return Decision(s, v.status, v.reason, warn=v.warn)
            r = self.mapper.map(names, positions)
            notes = "; ".join(x for x in (v.reason, r.reason if r.clamped else "") if x)
            if not r.ok:
                return Decision(s, REJECTED, "; ".join(x for x in (r.reason, v.reason) if x), future=v.future)
            return Decision(s, r.status, notes, q=r.q, future=v.future)
        except Exception as exc:  # noqa: BLE001 - a decision, never an exception
            return Decision(0, REJECTED, f"malformed message: {type(exc).__name__}: {exc}")

    def supersede(self, stamp_ns: Any, now_ns: int, newer_ns: int) -> Decision:
        """A message replaced by a newer one before its cycle: gate only (its contents are not read)."""
        try:
            s, v = self._gate(stamp_ns, now_ns)
            if not v.accepted:
                return Decision(s, v.status, v.reason, warn=v.warn)
            return Decision(
                s,
                SUPERSEDED,
                f"superseded by a newer joint state (stamp {newer_ns} ns) before it "
                "could be processed" + (f"; {v.reason}" if v.reason else ""),
                future=v.future,
            )
        except Exception as exc:  # noqa: BLE001
            return Decision(0, REJECTED, f"malformed message: {type(exc).__name__}: {exc}")


class LatestSlot:
    """Newest-only hand-off.  :meth:`put` never blocks; :meth:`take` returns
    ``(superseded, latest)``: every item put since the last take, in arrival order, where all
    but the newest were superseded before they could be processed."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._items: list = []
        self._closed = False

    def put(self, item) -> None:
        with self._cv:
            self._items.append(item)
            self._cv.notify()

    def take(self, timeout: float | None = None):
        with self._cv:
            if not self._items and not self._closed:
                self._cv.wait(timeout)
            items, self._items = self._items, []
        if not items:
            return [], None
        return items[:-1], items[-1]

    def take_older(self):
        """``(superseded, newest)``: every item but the newest, which stays in the slot
        (``([], None)`` when it is empty)."""
        with self._cv:
            if not self._items:
                return [], None
            older, self._items = self._items[:-1], self._items[-1:]
            return older, self._items[0]

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def __len__(self) -> int:
        with self._cv:
            return len(self._items)


class CopyFilter:
    """One DDS sample taken through two subscriptions of one topic (a reliable publisher reaches
    the node's reliable and its best-effort subscription) is passed once: :meth:`seen` is True
    for the second take.  A sample is known by the writer's source timestamp and publication
    sequence number (rclpy's message info); without them nothing is filtered.  Remembers the
    last ``memory`` samples taken once (a best-effort publisher's samples are only taken once)."""

    def __init__(self, memory: int = 4096):
        self._seen: set = set()
        self._order: deque = deque()
        self._memory = max(1, int(memory))
        self.copies = 0

    def seen(self, info: Any) -> bool:
        try:
            key = (int(info["source_timestamp"]), int(info["publication_sequence_number"]))
        except (KeyError, TypeError, ValueError):
            return False
        if key in self._seen:
            self._seen.discard(key)  # a sample has at most two takes
            self.copies += 1
            return True
        self._seen.add(key)
        self._order.append(key)
        while len(self._order) > self._memory:
            self._seen.discard(self._order.popleft())
        return False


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
        """A count that is not an answer (e.g. ``future_stamp``, ``recovered``)."""
        with self._lock:
            self.counts[status] = self.counts.get(status, 0) + n

    def on_not_answered(self, reason: str) -> None:
        """A received message that gets no answer (a duplicate stamp)."""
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
