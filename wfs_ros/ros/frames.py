"""The output frame of the node's answers: the thorax pose of each joint state and the one conversion.

* :class:`PoseBuffer` keeps the streamed thorax poses (``geometry_msgs/PoseStamped`` on
  ``thorax_pose_topic``, thread-safe, no rclpy) and finds the one of a joint-state stamp: the newest
  pose stamped **at or before** it.  Each lookup ends in exactly one of: a transform; a stale pose
  (``Status.POSE_STALE``: none at or before the stamp, or the newest one older than ``pose_timeout``;
  the text says which and by how much, and mentions poses stamped after the joint state, e.g. from a
  clock that runs ahead); an invalid pose (``Status.POSE_INVALID``: that pose had a non-finite
  position, a non-unit or non-finite quaternion or a ``frame_id`` other than ``base_frame``; the text
  gives the reason).  An invalid pose is never skipped for an older valid one.  A pose with a zero
  stamp cannot be matched and is refused on arrival (the reason is carried by the next stale answer).
* :func:`resolve` gives the :class:`OutputFrame` of one joint state from the configuration:
  the model (thorax) frame when ``base_frame`` is ``''``, the fixed ``thorax_pose``, or the buffer.
* :func:`express` is the one conversion of a computed cycle into the output frame, applied when the
  answer is built: forces and directions (vertices, face normals, GH JRF in the thorax frame,
  Jacobians) are rotated, points (hand, GH centre, skeleton) are transformed, and everything
  frame-independent stays: plane offsets and supports (forces are free vectors), capacities (the
  engine computes them along the output directions taken into the thorax frame,
  :meth:`OutputFrame.to_model`), the named capacities (the subject's directions), muscle tensions and
  the glenoid-frame JRF; the GH JRF of the first direction's capacity (``Cycle.jrf_world``) is
  rotated.  The measured hand force's analysis (``Cycle.force``) has its
  ``applied_force`` rotated; utilization, margin and its GH quantities are frame-independent.
"""

from __future__ import annotations

import bisect
import dataclasses
import threading
from dataclasses import dataclass

import numpy as np

from ..conventions import Status
from ..core.engine import Cycle
from ..core.frames import FrameError, RigidTransform

__all__ = ["OutputFrame", "PoseBuffer", "PoseLookup", "express", "resolve"]


@dataclass(frozen=True)
class OutputFrame:
    """The frame an answer is expressed in: ``frame_id`` and the thorax pose in it (``None`` = the
    thorax frame itself)."""

    frame_id: str
    thorax: RigidTransform | None = None

    def to_model(self, directions) -> np.ndarray:
        """Output-frame directions (rows) in the thorax frame."""
        d = np.asarray(directions, dtype=float)
        return d if self.thorax is None else d @ self.thorax.R

    def from_model(self, vectors) -> np.ndarray:
        """Thorax-frame vectors (rows) in the output frame."""
        v = np.asarray(vectors, dtype=float)
        return v if self.thorax is None else self.thorax.rotate(v)


@dataclass(frozen=True)
class PoseLookup:
    """The outcome of one lookup: ``frame`` or a ``status`` (POSE_STALE / POSE_INVALID) with ``reason``."""

    frame: OutputFrame | None
    status: Status | None = None
    reason: str = ""


def express(cyc: Cycle, frame: OutputFrame) -> Cycle:
    """``cyc`` (thorax frame, as the engine returns it) in ``frame`` (the module doc says what changes).
    The same object when the output frame is the thorax frame."""
    T = frame.thorax
    if T is None or T.is_identity:
        return cyc
    res, st = cyc.result, cyc.state
    result = None
    if res is not None:
        result = dataclasses.replace(
            res,
            vertices=T.rotate(res.vertices),
            normals=T.rotate(res.normals),
            jrf_world=T.rotate(res.jrf_world),
            lp=None,  # thorax-frame LP data: not for queries in the output frame
            backend=None,
            bases=None,
        )
    names = list(st.skeleton)
    points = T.apply(np.vstack([st.hand, st.gh_center, *(st.skeleton[k] for k in names)]))  # one product
    state = dataclasses.replace(
        st,
        J=T.rotate_matrix(st.J),
        C_JRF=T.rotate_matrix(st.C_JRF),
        R_0_GF=T.rotate_matrix(st.R_0_GF),
        hand=points[0],
        gh_center=points[1],
        skeleton=dict(zip(names, points[2:], strict=True)),
        weight_distal=T.rotate(st.weight_distal),
    )
    force = cyc.force
    if force is not None:  # the measured force in the output frame; its GH quantities are frame-free
        force = dataclasses.replace(force, applied_force=T.rotate(force.applied_force))
    return dataclasses.replace(cyc, result=result, state=state, force=force, jrf_world=T.rotate(cyc.jrf_world))


class PoseBuffer:
    """Streamed thorax poses in ``base_frame`` by stamp (module doc).  A lookup drops the poses
    more than ``retain_s`` older than its joint state (the newest of them stays, for the stale
    answer's text); at most ``max_poses`` are kept (the oldest go).  Poses stamped ahead of the
    joint states are kept until the joint states reach them: they never evict the current ones."""

    def __init__(self, base_frame: str, topic: str = "", retain_s: float = 5.0, max_poses: int = 20000):
        self.base_frame, self.topic = str(base_frame), str(topic)
        self.retain_ns = int(retain_s * 1e9)
        self.max_poses = int(max_poses)
        self._lock = threading.Lock()
        self._stamps: list[int] = []
        self._entries: list[tuple[RigidTransform | None, str]] = []  # (transform, '') or (None, reason)
        self.received = 0
        self.invalid = 0
        self.refused = 0
        self.last_refused = ""

    def __len__(self) -> int:
        with self._lock:
            return len(self._stamps)

    def add_msg(self, msg) -> str:
        """Store a ``geometry_msgs/PoseStamped``; returns the reason it is invalid or refused ('' = valid).
        Never raises."""
        try:
            st = msg.header.stamp
            stamp = int(st.sec) * 1_000_000_000 + int(st.nanosec)
            p, o = msg.pose.position, msg.pose.orientation
            xyz, quat = (p.x, p.y, p.z), (o.x, o.y, o.z, o.w)
            frame_id = str(msg.header.frame_id)
        except Exception as exc:  # noqa: BLE001 - a malformed message is refused, never a crash
            return self._refuse(f"malformed thorax pose: {type(exc).__name__}: {exc}")
        return self.add(stamp, xyz, quat, frame_id)

    def add(self, stamp_ns: int, xyz, quaternion, frame_id: str) -> str:
        """Store one pose (see :meth:`add_msg`)."""
        if stamp_ns <= 0:
            return self._refuse(f"thorax pose with a zero stamp ({stamp_ns} ns) cannot be matched to a joint state")
        reason = ""
        transform = None
        if frame_id != self.base_frame:
            reason = f"thorax pose frame_id {frame_id!r} is not base_frame {self.base_frame!r}"
        else:
            try:
                transform = RigidTransform.from_pose(xyz, quaternion)
            except FrameError as exc:
                reason = f"invalid thorax pose: {exc}"
        with self._lock:
            self.received += 1
            self.invalid += bool(reason)
            i = bisect.bisect_left(self._stamps, stamp_ns)
            entry = (transform, reason)
            if i < len(self._stamps) and self._stamps[i] == stamp_ns:
                self._entries[i] = entry  # the newer message for a stamp wins
            else:
                self._stamps.insert(i, stamp_ns)
                self._entries.insert(i, entry)
            if len(self._stamps) > self.max_poses:
                self._drop(len(self._stamps) - self.max_poses)
        return reason

    def _refuse(self, reason: str) -> str:
        with self._lock:
            self.refused += 1
            self.last_refused = reason
        return reason

    def _drop(self, n: int) -> None:
        if n > 0:
            del self._stamps[:n]
            del self._entries[:n]

    def lookup(self, stamp_ns: int, timeout_s: float) -> PoseLookup:
        """The pose of a joint state stamped ``stamp_ns`` (module doc)."""
        with self._lock:
            self._drop(bisect.bisect_right(self._stamps, stamp_ns - self.retain_ns) - 1)
            i = bisect.bisect_right(self._stamps, stamp_ns) - 1
            later = len(self._stamps) - (i + 1)
            first_later = self._stamps[i + 1] if later else None
            hit = (self._stamps[i], *self._entries[i]) if i >= 0 else None
            refused = self.last_refused
        src = f" on {self.topic}" if self.topic else ""
        tail = ""
        if first_later is not None:
            tail += (
                f"; {later} pose(s) stamped after the joint state (the first {1e-9 * (first_later - stamp_ns):.3f} s "
                "later: a pose clock ahead of the joint states'?)"
            )
        if refused:
            tail += f"; last refused pose: {refused}"
        if hit is None:
            return PoseLookup(
                None, Status.POSE_STALE, f"no thorax pose{src} stamped at or before the joint state {stamp_ns} ns{tail}"
            )
        p_stamp, transform, reason = hit
        age = 1e-9 * (stamp_ns - p_stamp)
        if transform is None:
            return PoseLookup(
                None, Status.POSE_INVALID, f"{reason} (the pose stamped {age:.3f} s before the joint state{src})"
            )
        if age > timeout_s:
            return PoseLookup(
                None,
                Status.POSE_STALE,
                f"newest thorax pose{src} at or before the joint state is {age:.3f} s older than it "
                f"(pose_timeout {timeout_s:g} s){tail}",
            )
        return PoseLookup(OutputFrame(self.base_frame, transform))


def resolve(stamp_ns: int, cfg, buffer: PoseBuffer | None) -> PoseLookup:
    """The output frame of a joint state stamped ``stamp_ns`` under the node configuration ``cfg``
    (``base_frame``, ``frame_id``, ``thorax_pose``, ``pose_timeout_s``); ``buffer`` when the thorax
    pose is streamed."""
    if not cfg.base_frame:
        return PoseLookup(OutputFrame(cfg.frame_id))
    if buffer is None:
        return PoseLookup(OutputFrame(cfg.base_frame, cfg.thorax_pose))
    return buffer.lookup(int(stamp_ns), cfg.pose_timeout_s)
