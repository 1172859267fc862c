"""Joint mapping: a JointState's ``(name, position)`` arrays -> the 7 model coordinates (no rclpy).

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
                                          ``Status.INPUT_CLAMPED``; ``'reject'``: rejected.  Reported
                                          in both cases (coordinate, value, range in degrees).
========================================  =====================================================

Joint map: by default every coordinate name maps to itself and ``<name>_r`` maps to it as well
(MyoArm / MoBL-ARMS right-arm spelling; ``<name>_l`` instead for a left arm, ``side='left'``).  Explicit entries ``"source=coordinate"`` are added
on top of these defaults and override them for the same source name.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..conventions import COORDINATES, Status

OUT_OF_RANGE_POLICIES = ("clamp", "reject")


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
        self.out_of_range = "clamp"
        self.set_out_of_range(out_of_range)
        r = np.asarray(ranges, dtype=float)
        if r.shape != (len(coordinates), 2) or not np.all(np.isfinite(r)) or np.any(r[:, 0] > r[:, 1]):
            raise ValueError(f"ranges must be a finite ({len(coordinates)}, 2) array with lo <= hi")
        self.coordinates = tuple(coordinates)
        self.lo, self.hi = r[:, 0].copy(), r[:, 1].copy()
        self.joint_map = dict(joint_map) if joint_map is not None else default_joint_map(self.coordinates)
        self.slack = float(range_slack)
        self._index = {c: i for i, c in enumerate(self.coordinates)}

    def set_out_of_range(self, out_of_range: str) -> None:
        """The policy for angles outside the model's ranges (module doc)."""
        if out_of_range not in OUT_OF_RANGE_POLICIES:
            raise ValueError(f"out_of_range must be one of {OUT_OF_RANGE_POLICIES}, got {out_of_range!r}")
        self.out_of_range = out_of_range

    def map(self, names: Any, positions: Any) -> InputResult:
        """Never raises: malformed contents become a rejection with the reason."""
        try:
            return self._map(names, positions)
        except Exception as exc:  # noqa: BLE001 - anything unexpected is a rejection, not a crash
            return InputResult(None, Status.INPUT_REJECTED, f"malformed joint state: {type(exc).__name__}: {exc}")

    def _map(self, names: Any, positions: Any) -> InputResult:
        names = list(names) if names is not None else []
        if not names:
            return InputResult(None, Status.INPUT_REJECTED, "empty joint name list")
        if not all(isinstance(n, str) for n in names):
            return InputResult(None, Status.INPUT_REJECTED, "joint names must be strings")
        pos = np.asarray(list(positions) if positions is not None else [], dtype=float).reshape(-1)
        if pos.size != len(names):
            return InputResult(
                None, Status.INPUT_REJECTED, f"{pos.size} positions for {len(names)} joint names (lengths must match)"
            )
        empty = [i for i, n in enumerate(names) if n == ""]
        if empty:
            return InputResult(None, Status.INPUT_REJECTED, f"empty joint name at index {empty[0]}")
        seen: dict[str, int] = {}
        for i, n in enumerate(names):
            if n in seen:
                return InputResult(
                    None, Status.INPUT_REJECTED, f"duplicate joint name {n!r} (indices {seen[n]} and {i})"
                )
            seen[n] = i
        src_of: dict[str, str] = {}
        q = np.full(len(self.coordinates), np.nan)
        for i, n in enumerate(names):
            c = self.joint_map.get(n)
            if c is None:
                continue  # an extra joint: ignored
            if c in src_of:
                return InputResult(
                    None, Status.INPUT_REJECTED, f"joints {src_of[c]!r} and {n!r} both map to coordinate {c!r}"
                )
            src_of[c] = n
            q[self._index[c]] = pos[i]
        missing = [c for c in self.coordinates if c not in src_of]
        if missing:
            return InputResult(
                None,
                Status.INPUT_REJECTED,
                f"missing coordinate(s) {missing} (no joint name maps to them; "
                f"got {names[:12]}{' ...' if len(names) > 12 else ''})",
            )
        bad = [c for c in self.coordinates if not math.isfinite(q[self._index[c]])]
        if bad:
            return InputResult(
                None, Status.INPUT_REJECTED, f"non-finite position for {bad} (joints {[src_of[c] for c in bad]})"
            )
        out = np.flatnonzero((q < self.lo - self.slack) | (q > self.hi + self.slack))
        if out.size:
            parts = [
                f"{self.coordinates[i]}={_deg(q[i])} deg outside [{_deg(self.lo[i])}, {_deg(self.hi[i])}]" for i in out
            ]
            if self.out_of_range == "reject":
                return InputResult(None, Status.INPUT_REJECTED, "out of range: " + "; ".join(parts))
            q = np.clip(q, self.lo, self.hi)
            return InputResult(q, Status.INPUT_CLAMPED, "clamped to the model range: " + "; ".join(parts), clamped=True)
        return InputResult(np.clip(q, self.lo, self.hi), Status.OK, "ok")
